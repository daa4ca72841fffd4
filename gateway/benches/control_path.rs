//! Frame-in to frame-out latency on the in-memory bus: one control cycle
//! of `ControlPath::step_bus` (drain and decode the sensor and feedback
//! frames of one 4 ms period, supervise, estimate, autopilot step with all
//! RCAC laws, encode and send five command frames), over the bench DBC and
//! over DroneCAN (`profiles/dronecan-bench.toml`). The plant node that
//! produces the frames runs outside the timed section.
#![allow(clippy::expect_used)] // a benchmark whose set-up fails has nothing to measure

use std::time::{Duration, Instant};

use controller::{Autopilot, AutopilotParams};
use criterion::{Criterion, criterion_group, criterion_main};
use gateway::bus::mem_bus::{End, MemBus};
use gateway::node::control_path::ControlPath;
use gateway::node::plant_node::PlantNode;
use gateway::profile::Profile;
use plant_sim::{Plant, PlantConfig};

fn bench_profile(c: &mut Criterion, name: &str, profile: &Profile) {
    let mut params = AutopilotParams::default();
    params.adaptive.enabled = true;
    let ap = Autopilot::new(params, profile.mission).expect("autopilot");
    let mut ctl = ControlPath::new(ap, profile).expect("control path");
    let mut node = PlantNode::new(
        Plant::new(PlantConfig::aerosonde(5)).expect("plant"),
        profile,
    );
    let mut bus = MemBus::new(256);
    for _ in 0..3000 {
        let now = node.plant().time();
        ctl.step_bus(&mut bus.port(End::A), now, 0.004);
        for _ in 0..4 {
            node.tick(&mut bus.port(End::B));
        }
    }
    c.bench_function(name, |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                for _ in 0..4 {
                    node.tick(&mut bus.port(End::B));
                }
                let now = node.plant().time();
                let t0 = Instant::now();
                std::hint::black_box(ctl.step_bus(&mut bus.port(End::A), now, 0.004));
                total += t0.elapsed();
            }
            total
        })
    });
}

fn bench(c: &mut Criterion) {
    let bench = Profile::bench().expect("bench profile");
    bench_profile(c, "frame_in_to_frame_out_in_memory", &bench);
    // DroneCAN: a period's AHRS, GNSS, air-data and servo transfers
    // reassembled (about 30 frames), ArrayCommand (3 frames) and RawCommand out
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../profiles/dronecan-bench.toml");
    let dc = Profile::load(&path).expect("DroneCAN profile");
    bench_profile(c, "frame_in_to_frame_out_in_memory_dronecan", &dc);
}

criterion_group!(benches, bench);
criterion_main!(benches);
