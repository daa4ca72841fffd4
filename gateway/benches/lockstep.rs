//! The lockstep loop: one whole healthy nominal and one adaptive mission
//! (catapult to touch-down) on one core. Throughput is in physics steps
//! (1 ms of simulated time each), so "Kelem/s" reads as simulated seconds
//! per wall second.
#![allow(clippy::expect_used)] // a benchmark whose set-up fails has nothing to measure

use controller::AutopilotParams;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use gateway::sim::lockstep::{RunnerOptions, fly};
use gateway::sim::scenario::RunSpec;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let base = AutopilotParams::default();
    let mut g = c.benchmark_group("lockstep_mission");
    g.sample_size(20);
    for adaptive in [false, true] {
        let spec = RunSpec {
            adaptive,
            ..RunSpec::nominal(1)
        };
        let probe = fly(
            &spec,
            &base,
            RunnerOptions {
                record_hz: 0.0,
                ..RunnerOptions::default()
            },
        )
        .expect("flight");
        g.throughput(Throughput::Elements(
            (probe.sim_time * 1000.0).round() as u64
        ));
        g.bench_function(if adaptive { "adaptive" } else { "nominal" }, |b| {
            b.iter(|| {
                black_box(
                    fly(
                        black_box(&spec),
                        &base,
                        RunnerOptions {
                            record_hz: 0.0,
                            ..RunnerOptions::default()
                        },
                    )
                    .expect("flight")
                    .metrics
                    .j_traj,
                )
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
