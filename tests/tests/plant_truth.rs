//! The plant judges a flight from its truth as lockstep does (issue R):
//! at each of the gateway's setpoint frames (50 Hz), the bank and
//! elevation setpoints against the true attitude and the true distance to
//! the leg's path, over the mission window. In lockstep, where both are
//! known, the two judgements agree; over vcan `hil plant --out` writes it.

use controller::AutopilotParams;
use gateway::sim::lockstep::{RunnerOptions, fly};
use gateway::sim::scenario::RunSpec;

#[test]
fn the_plant_judges_the_flight_as_lockstep_does() {
    for adaptive in [false, true] {
        let spec = RunSpec {
            adaptive,
            ..RunSpec::nominal(1)
        };
        let r = fly(
            &spec,
            &AutopilotParams::default(),
            RunnerOptions {
                record_hz: 0.0,
                ..RunnerOptions::default()
            },
        )
        .unwrap_or_else(|e| panic!("flight: {e}"));
        let m = &r.metrics;
        let p = r.plant_judged;
        println!(
            "adaptive {adaptive}: lockstep J_traj {:.3} m J_phi {:.4} J_theta {:.4}; plant {:.3} m {:.4} {:.4} over {} frames",
            m.j_traj, m.j_phi, m.j_theta, p.j_traj, p.j_phi, p.j_theta, p.window_samples
        );
        // 50 Hz samples of the same window, the setpoints a frame old
        assert!(p.window_samples as f64 > 0.18 * m.window_samples as f64);
        assert!(
            (p.j_traj / m.j_traj - 1.0).abs() < 0.03,
            "{p:?} against {m:?}"
        );
        assert!(
            (p.j_phi / m.j_phi - 1.0).abs() < 0.10,
            "{p:?} against {m:?}"
        );
        assert!(
            (p.j_theta / m.j_theta - 1.0).abs() < 0.15,
            "{p:?} against {m:?}"
        );
    }
}
