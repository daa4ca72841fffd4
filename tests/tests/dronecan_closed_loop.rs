//! The mission over DroneCAN in lockstep: every frame through the DroneCAN
//! link of the gateway and of the plant's emulated nodes, and the same
//! tracking figures as over the bench DBC (within 2 %).

#![allow(clippy::expect_used, clippy::unwrap_used)] // test helpers

use controller::AutopilotParams;
use gateway::profile::Profile;
use gateway::sim::lockstep::{RunnerOptions, fly};
use gateway::sim::scenario::RunSpec;

fn dronecan_profile() -> Profile {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../profiles/dronecan-bench.toml");
    Profile::load(&path).expect("profiles/dronecan-bench.toml")
}

#[test]
fn dronecan_flights_match_the_dbc_bench_within_two_percent() {
    let dc = dronecan_profile();
    assert!(dc.dronecan().is_some());
    let base = AutopilotParams::default();
    let stuck = RunSpec {
        adaptive: true,
        fault: Some(plant_sim::Fault {
            channel: plant_sim::Channel::LeftAileron,
            kind: plant_sim::FaultKind::Stuck {
                value: 10f64.to_radians(),
            },
            at: 0.0,
        }),
        ..RunSpec::nominal(1)
    };
    for spec in [RunSpec::nominal(1), stuck] {
        let opts = |profile| RunnerOptions {
            record_hz: 0.0,
            profile,
            ..Default::default()
        };
        let a = fly(&spec, &base, opts(Some(&dc))).expect("DroneCAN flight");
        let b = fly(&spec, &base, opts(None)).expect("DBC flight");
        assert!(a.metrics.completed, "{}", a.metrics.why_ended);
        for (name, x, y) in [
            ("J_phi", a.metrics.j_phi, b.metrics.j_phi),
            ("J_theta", a.metrics.j_theta, b.metrics.j_theta),
            ("J_traj", a.metrics.j_traj, b.metrics.j_traj),
        ] {
            let d = (x - y).abs() / y;
            println!(
                "{} {name}: DroneCAN {x:.5}, DBC {y:.5} ({:+.2} %)",
                spec.label(),
                100.0 * (x - y) / y
            );
            assert!(d < 0.02, "{name}: {x} over DroneCAN, {y} over the DBC");
        }
    }
}
