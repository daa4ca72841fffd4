//! One full autopilot step (mission, L1, TECS, attitude, rate loops,
//! allocation) with every RCAC law active.
#![allow(clippy::expect_used)] // a benchmark whose set-up fails has nothing to measure

use controller::{Autopilot, AutopilotParams, BodyRates, Leg, Measurements, Mission, Ne};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut params = AutopilotParams::default();
    params.adaptive.enabled = true;
    params.adaptive.yaw_rate.enabled = true;
    let mission = Mission::new(
        Ne::new(0.0, 0.0),
        22.0,
        &[
            Leg::Takeoff {
                target: Ne::new(250.0, 0.0),
                altitude: 20.0,
            },
            Leg::Loiter {
                center: Ne::new(450.0, 65.0),
                radius: 65.0,
                direction: 1.0,
                duration: 1e9,
                altitude: 20.0,
            },
            Leg::Land {
                approach: Ne::new(500.0, -80.0),
                touchdown: Ne::new(100.0, -80.0),
            },
        ],
    )
    .expect("valid mission");
    let mut ap = Autopilot::new(params, mission).expect("valid params");
    let mut k = 0u64;
    let mut m = Measurements {
        roll: 0.6,
        pitch: 0.08,
        yaw: 1.0,
        rates: BodyRates {
            p: 0.01,
            q: 0.2,
            r: 0.27,
        },
        ias: 22.4,
        tas: 22.0,
        accel_x: 0.1,
        position: Ne::new(460.0, 0.0),
        altitude: 20.0,
        velocity: Ne::new(5.0, 21.0),
        climb_rate: 0.0,
    };
    c.bench_function("autopilot_step_all_rcac", |b| {
        b.iter(|| {
            k += 1;
            m.roll = 0.6 + 0.01 * ((k % 100) as f64 - 50.0) / 50.0;
            black_box(ap.step(black_box(&m), 0.004))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
