//! The plant judges a flight from its truth as lockstep does (issue R):
//! at each of the gateway's setpoint frames (50 Hz), the bank and
//! elevation setpoints against the true attitude and the true distance to
//! the leg's path, over the mission window. In lockstep, where both are
//! known, the two judgements agree; over vcan `hil plant --out` writes it.

use controller::AutopilotParams;
use gateway::sim::lockstep::{ControlPhase, RunnerOptions, fly};
use gateway::sim::scenario::RunSpec;

#[test]
fn the_plant_judges_the_flight_as_lockstep_does() {
    // the bench DBC (GW_SETPOINTS) and DroneCAN (the gateway's
    // debug.KeyValue setpoints)
    let dronecan = gateway::profile::Profile::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../profiles/dronecan-bench.toml"),
    )
    .unwrap_or_else(|e| panic!("profile: {e}"));
    for (bus, profile) in [("DBC", None), ("DroneCAN", Some(&dronecan))] {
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
                    profile,
                    ..RunnerOptions::default()
                },
            )
            .unwrap_or_else(|e| panic!("flight: {e}"));
            let m = &r.metrics;
            let p = r.plant_judged;
            println!(
                "{bus}, adaptive {adaptive}: lockstep J_traj {:.3} m J_phi {:.4} J_theta {:.4}; plant {:.3} m {:.4} {:.4} over {} frames",
                m.j_traj, m.j_phi, m.j_theta, p.j_traj, p.j_phi, p.j_theta, p.window_samples
            );
            // 50 Hz samples of the same window, the setpoints a frame old
            assert!(p.window_samples as f64 > 0.18 * m.window_samples as f64);
            assert!(
                (p.j_traj / m.j_traj - 1.0).abs() < 0.03,
                "{bus}: {p:?} against {m:?}"
            );
            assert!(
                (p.j_phi / m.j_phi - 1.0).abs() < 0.10,
                "{bus}: {p:?} against {m:?}"
            );
            assert!(
                (p.j_theta / m.j_theta - 1.0).abs() < 0.15,
                "{bus}: {p:?} against {m:?}"
            );
        }
    }
}

/// The vcan suite's mission (5 s of loiter, adaptive) of `seed` in
/// lockstep at `phase`.
fn short_mission(seed: u64, phase: ControlPhase) -> gateway::sim::lockstep::FlightResult {
    let profile = gateway::profile::Profile::bench()
        .and_then(|p| p.with_loiter_seconds(5.0))
        .unwrap_or_else(|e| panic!("profile: {e}"));
    let spec = RunSpec {
        adaptive: true,
        ..RunSpec::nominal(seed)
    };
    let opts = RunnerOptions {
        record_hz: 0.0,
        profile: Some(&profile),
        control_phase: Some(phase),
        ..RunnerOptions::default()
    };
    fly(&spec, &AutopilotParams::default(), opts).unwrap_or_else(|e| panic!("flight: {e}"))
}

/// The real-time path's delays in lockstep (issue R): wherever the
/// control step falls in the plant's 4 ms sensor period (`hil fly
/// --control-phase`, 0..3; 1 is `--trigger sensors`, 3 lockstep's own),
/// the vcan suite's mission (5 s of loiter, adaptive, seeds 1 and 2)
/// flies to J_Φ, J_Θ and J_xtrack within 8 % of each other (measured:
/// 2 %, 6 % and 6 % at most): a real-time gateway's random timer phase is
/// not what sets its J apart from lockstep's. The plant's judgement
/// agrees with lockstep's at every phase, J_xtrack included.
#[test]
fn the_control_step_phase_in_the_sensor_period_barely_moves_j() {
    for seed in [1, 2] {
        let mut js = Vec::new();
        for after_tick in 0..4 {
            let r = short_mission(
                seed,
                ControlPhase {
                    after_tick,
                    launch_tick: None,
                },
            );
            let (m, p) = (&r.metrics, r.plant_judged);
            println!(
                "seed {seed}, control after physics step {after_tick}: J_phi {:.4} J_theta {:.4} J_xtrack {:.3} J_traj {:.3}; judged J_xtrack {:.3}",
                m.j_phi, m.j_theta, m.j_xtrack, m.j_traj, p.j_xtrack
            );
            assert!(m.completed, "{m:?}");
            assert!(
                (p.j_xtrack / m.j_xtrack - 1.0).abs() < 0.03,
                "{p:?} against {m:?}"
            );
            js.push([m.j_phi, m.j_theta, m.j_xtrack]);
        }
        for k in 0..3 {
            let (lo, hi) = js.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), j| {
                (lo.min(j[k]), hi.max(j[k]))
            });
            assert!(
                hi / lo - 1.0 < 0.08,
                "seed {seed}: figure {k} spreads {lo}..{hi} over the phases"
            );
        }
    }
}

/// What does move a short mission's J between two flights of the same
/// seed: where the launch falls against the plant's 10 Hz GNSS fixes
/// (issue R). `ControlPhase::launch_tick` places the catapult's shot on
/// the tick asked for; over the schedule's 100 ticks J_xtrack spans
/// 0.34–0.44 m and J_traj 1.56–1.96 m, while J_Φ stays within 2 % and J_Θ
/// within 6 % (a real-time flight's launch falls wherever its arming puts it; `hil
/// plant --out` reports the tick, and `hil fly --launch-tick` flies it).
#[test]
fn the_launch_against_the_gnss_fixes_moves_the_trajectory_figures() {
    let mut js = Vec::new();
    for want in (0..100).step_by(20) {
        let r = short_mission(
            1,
            ControlPhase {
                after_tick: 3,
                launch_tick: Some(want),
            },
        );
        let (tick, period) = r.launch_tick.unwrap_or_else(|| panic!("never launched"));
        let m = &r.metrics;
        println!(
            "launch on tick {tick} (asked {want}, schedule {period}): J_phi {:.4} J_theta {:.4} J_xtrack {:.3} J_traj {:.3}",
            m.j_phi, m.j_theta, m.j_xtrack, m.j_traj
        );
        assert_eq!(tick % period, want, "the launch placed where asked");
        js.push([m.j_phi, m.j_theta, m.j_xtrack, m.j_traj]);
    }
    let spread = |k: usize| {
        let (lo, hi) = js.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), j| {
            (lo.min(j[k]), hi.max(j[k]))
        });
        hi / lo - 1.0
    };
    assert!(spread(0) < 0.05 && spread(1) < 0.08, "{js:?}");
    assert!(spread(2) > 0.10, "J_xtrack barely moves: {js:?}");
    assert!(spread(3) > 0.10, "J_traj barely moves: {js:?}");
}

/// DroneCAN's schedule runs a whole second (its node status at 1 Hz): a
/// launch far from lockstep's own needs a shift of hundreds of physics
/// steps, during which the gateway listens, so the once-a-second node
/// status is not pushed off the bus and the launch still lands where
/// asked.
#[test]
fn a_launch_tick_far_into_a_dronecan_schedule_is_placed() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../profiles/dronecan-bench.toml");
    let profile = gateway::profile::Profile::load(&path)
        .and_then(|p| p.with_loiter_seconds(5.0))
        .unwrap_or_else(|e| panic!("profile: {e}"));
    for want in [537, 999] {
        let r = fly(
            &RunSpec {
                adaptive: true,
                ..RunSpec::nominal(1)
            },
            &AutopilotParams::default(),
            RunnerOptions {
                record_hz: 0.0,
                profile: Some(&profile),
                control_phase: Some(ControlPhase {
                    after_tick: 3,
                    launch_tick: Some(want),
                }),
                ..RunnerOptions::default()
            },
        )
        .unwrap_or_else(|e| panic!("launch tick {want}: {e}"));
        let (tick, period) = r.launch_tick.unwrap_or_else(|| panic!("never launched"));
        assert_eq!((tick % period, period), (want, 1000));
        assert!(r.metrics.completed, "{}", r.metrics.why_ended);
    }
}
