//! CPU starvation on the simulated clock (issue N): the gateway's cycles
//! skipped and delayed, the plant's bus exchange stalled, as a busy host
//! does to the two real-time processes. Starvation must lead to failsafe
//! and recovery, never to a healthy surface flagged faulty; a stuck aileron
//! is still flagged within 1 s.

use controller::AutopilotParams;
use gateway::sim::lockstep::{FlightResult, RunnerOptions, fly};
use gateway::sim::scenario::RunSpec;
use gateway::sim::starvation::Starvation;

fn flight(spec: &RunSpec, starvation: Option<Starvation>) -> FlightResult {
    let opts = RunnerOptions {
        record_hz: 0.0,
        starvation,
        ..RunnerOptions::default()
    };
    fly(spec, &AutopilotParams::default(), opts).unwrap_or_else(|e| panic!("flight: {e}"))
}

fn healthy(adaptive: bool, seed: u64) -> RunSpec {
    RunSpec {
        adaptive,
        ..RunSpec::nominal(seed)
    }
}

#[test]
fn a_starved_healthy_flight_fails_safe_and_recovers_and_flags_nothing() {
    for (adaptive, seed) in [(true, 1), (false, 2), (true, 3)] {
        let r = flight(&healthy(adaptive, seed), Some(Starvation::busy_host(seed)));
        let m = &r.metrics;
        let sup = r.supervisor;
        let report = format!(
            "adaptive {adaptive} seed {seed}: {:?}, failsafe entries {} recoveries {}, monitor {:?}",
            r.starvation, sup.failsafe_entries, sup.recoveries, m.why_ended
        );
        // the starvation bit: both processes stalled, the sensors timed out
        assert!(r.starvation.gateway_stalls > 100, "{report}");
        assert!(r.starvation.skipped_cycles > 500, "{report}");
        assert!(r.starvation.plant_stalls > 10, "{report}");
        assert!(sup.failsafe_entries >= 5, "{report}");
        assert!(sup.recoveries + 1 >= sup.failsafe_entries, "{report}");
        assert!(m.completed, "{report}");
        assert_eq!(sup.faulty, 0, "{report}");
        assert!(
            m.surface_flagged_at.to_array().iter().all(Option::is_none),
            "{report}: {:?}",
            m.surface_flagged_at
        );
    }
}

#[test]
fn a_stuck_aileron_is_flagged_within_a_second_starved_or_not() {
    for starvation in [None, Some(Starvation::busy_host(11))] {
        for angle in ["10", "-10"] {
            let spec = RunSpec {
                adaptive: true,
                fault: Some(
                    format!("left_aileron:stuck:{angle}")
                        .parse()
                        .unwrap_or_else(|e| panic!("fault: {e}")),
                ),
                ..RunSpec::nominal(1)
            };
            let r = flight(&spec, starvation);
            let flagged = r.metrics.surface_flagged_at.to_array();
            let at = flagged[0].unwrap_or(f64::INFINITY);
            assert!(
                at < 1.0,
                "stuck {angle}°, starved {}: flagged at {at} s ({:?})",
                starvation.is_some(),
                r.starvation
            );
            assert!(
                flagged[1..].iter().all(Option::is_none),
                "only the stuck aileron: {flagged:?}"
            );
        }
    }
}

#[test]
fn the_stall_schedule_is_deterministic_for_a_seed() {
    let spec = healthy(true, 1);
    let a = flight(&spec, Some(Starvation::busy_host(5)));
    let b = flight(&spec, Some(Starvation::busy_host(5)));
    assert_eq!(a.starvation, b.starvation);
    assert_eq!(a.metrics.j_traj, b.metrics.j_traj);
    let c = flight(&spec, Some(Starvation::busy_host(6)));
    assert_ne!(a.starvation, c.starvation);
}
