//! One control period of the lockstep (4 ms: four 1 kHz physics steps and
//! one control step), two ways:
//! - `control_period_frames`: the plant node's ticks (physics, sensor and
//!   feedback frames encoded at their DBC cycle times, command frames
//!   decoded) and `ControlPath::step_bus` (the period's frames decoded,
//!   supervisor, estimator, autopilot with every RCAC law, five command
//!   frames encoded) on the in-memory bus;
//! - `control_period_direct`: the same physics and control step with the
//!   values handed over by function calls (`--exchange direct`).
//!
//! The difference is the frame round trip: everything the bus coding
//! costs per control period, both nodes included.
#![allow(clippy::expect_used)] // a benchmark whose set-up fails has nothing to measure

use controller::{Autopilot, AutopilotParams};
use criterion::{Criterion, criterion_group, criterion_main};
use gateway::bus::mem_bus::{End, MemBus};
use gateway::node::control_path::ControlPath;
use gateway::node::plant_node::PlantNode;
use gateway::profile::Profile;
use gateway::sim::lockstep::{sensor_sample, to_plant};
use plant_sim::{Plant, PlantConfig};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Physics steps per control step (1 kHz / 250 Hz).
const TICKS: usize = 4;
/// Control period (s).
const DT: f64 = 0.004;
/// Control periods flown before measuring (the catapult launch is over).
const WARM_UP: usize = 3000;
/// Control periods after which the flight starts again from its warm-up
/// state (about 40 s of the mission: it never ends or lands while timed).
const RESTART: u64 = 10_000;

/// One flight over frames: the two nodes and the bus between them.
struct OverFrames {
    ctl: ControlPath,
    node: PlantNode,
    bus: MemBus,
}

impl OverFrames {
    fn new(profile: &Profile, params: AutopilotParams) -> Self {
        let ap = Autopilot::new(params, profile.mission).expect("autopilot");
        let mut s = Self {
            ctl: ControlPath::new(ap, profile).expect("control path"),
            node: PlantNode::new(
                Plant::new(PlantConfig::aerosonde(5)).expect("plant"),
                profile,
            ),
            bus: MemBus::new(256),
        };
        for _ in 0..WARM_UP {
            s.period();
        }
        s
    }

    fn period(&mut self) {
        let now = self.node.plant().time();
        let sup = self.ctl.supervisor();
        if sup.ready_to_arm && !sup.armed {
            self.ctl.request_arm();
        }
        black_box(self.ctl.step_bus(&mut self.bus.port(End::A), now, DT));
        for _ in 0..TICKS {
            self.node.tick(&mut self.bus.port(End::B));
        }
    }
}

/// One flight by direct calls.
struct Direct {
    ctl: ControlPath,
    plant: Plant,
    fresh: u8,
}

impl Direct {
    fn new(profile: &Profile, params: AutopilotParams) -> Self {
        let ap = Autopilot::new(params, profile.mission).expect("autopilot");
        let plant = Plant::new(PlantConfig::aerosonde(5)).expect("plant");
        let mut s = Self {
            ctl: ControlPath::new(ap, profile).expect("control path"),
            fresh: plant.sensors().fresh,
            plant,
        };
        for _ in 0..WARM_UP {
            s.period();
        }
        s
    }

    fn period(&mut self) {
        let s = sensor_sample(self.plant.sensors(), self.fresh);
        self.fresh = 0;
        let act = self.ctl.step_with_sensors(&s, DT);
        let act = self.ctl.limit_outputs(&act, DT);
        self.plant.set_commands(&to_plant(&act));
        for _ in 0..TICKS {
            self.plant.step();
            self.fresh |= self.plant.sensors().fresh;
        }
        black_box(self.plant.truth().va);
    }
}

fn bench(c: &mut Criterion) {
    let profile = Profile::bench().expect("bench profile");
    let mut params = AutopilotParams::default();
    params.adaptive.enabled = true;

    let mut f = OverFrames::new(&profile, params);
    let mut n = 0u64;
    c.bench_function("control_period_frames", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                n += 1;
                if n.is_multiple_of(RESTART) {
                    f = OverFrames::new(&profile, params);
                }
                let t0 = Instant::now();
                f.period();
                total += t0.elapsed();
            }
            total
        })
    });

    let mut d = Direct::new(&profile, params);
    let mut n = 0u64;
    c.bench_function("control_period_direct", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                n += 1;
                if n.is_multiple_of(RESTART) {
                    d = Direct::new(&profile, params);
                }
                let t0 = Instant::now();
                d.period();
                total += t0.elapsed();
            }
            total
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
