//! Closed-loop regression tests: the paper's matrix flown in lockstep with
//! fixed seeds, asserting the results issue B asks for. One sweep is
//! shared by every test (it takes about a second in the optimised test
//! profile).

use std::sync::OnceLock;

use controller::AutopilotParams;
use gateway::sim::metrics::RunMetrics;
use gateway::sim::sweep;

fn runs() -> &'static [RunMetrics] {
    static RUNS: OnceLock<Vec<RunMetrics>> = OnceLock::new();
    RUNS.get_or_init(|| {
        match sweep::run_specs(
            &AutopilotParams::default(),
            sweep::matrix(1),
            sweep::SweepOptions {
                jobs: 2,
                ..sweep::SweepOptions::default()
            },
        ) {
            Ok(r) => r.runs,
            Err(e) => panic!("sweep failed: {e}"),
        }
    })
}

fn find(alpha: f64, adaptive: bool, fault: Option<&str>) -> &'static RunMetrics {
    runs()
        .iter()
        .find(|m| m.alpha_d == alpha && m.adaptive == adaptive && m.fault.as_deref() == fault)
        .unwrap_or_else(|| panic!("run α_d={alpha} adaptive={adaptive} fault={fault:?} missing"))
}

fn traj(m: &RunMetrics) -> f64 {
    m.j_traj_norm.unwrap_or(f64::INFINITY)
}

#[test]
fn healthy_nominal_flies_the_whole_mission_and_lands() {
    let m = find(1.0, false, None);
    assert!(m.completed && !m.crashed, "{m:?}");
    assert!(m.j_traj < 2.0, "nominal J_traj {} m", m.j_traj);
    assert!(m.window_samples > 250 * 60, "the window covers the loiter");
}

#[test]
fn degraded_nominal_gets_worse_as_alpha_falls() {
    let a1 = traj(find(1.0, false, None));
    let a075 = traj(find(0.75, false, None));
    let a05 = traj(find(0.5, false, None));
    assert!(
        a075 > a1 && a05 > 1.5 * a075,
        "J_traj_norm 1: {a1}, 0.75: {a075}, 0.5: {a05}"
    );
    let a025 = find(0.25, false, None);
    assert!(a025.crashed || traj(a025) > a05, "0.25: {a025:?}");
    assert!(
        !find(0.0, false, None).completed,
        "the cold-start nominal has no attitude control"
    );
}

#[test]
fn adaptive_recovers_nominal_performance() {
    let a1 = find(1.0, true, None);
    assert!(a1.completed && traj(a1) <= 1.0, "α_d = 1: {}", traj(a1));
    for alpha in [0.75, 0.5, 0.25] {
        let m = find(alpha, true, None);
        assert!(m.completed, "α_d = {alpha} did not complete: {m:?}");
        assert!(traj(m) <= 1.1, "α_d = {alpha}: J_traj_norm {}", traj(m));
    }
}

#[test]
fn adaptive_cold_start_completes_and_lands() {
    let m = find(0.0, true, None);
    assert!(m.completed && !m.crashed, "{m:?}");
}

#[test]
fn adaptive_gains_grow_as_alpha_falls() {
    let thetas: Vec<f64> = [1.0, 0.75, 0.5, 0.25, 0.0]
        .iter()
        .map(|&a| find(a, true, None).theta_roll)
        .collect();
    assert!(
        thetas.windows(2).all(|w| w[1] > w[0]),
        "θ_Φ by α_d: {thetas:?}"
    );
    let thetas: Vec<f64> = [1.0, 0.75, 0.5, 0.25, 0.0]
        .iter()
        .map(|&a| find(a, true, None).theta_pitch)
        .collect();
    assert!(
        thetas.windows(2).all(|w| w[1] > w[0]),
        "θ_Θ by α_d: {thetas:?}"
    );
}

#[test]
fn adaptive_restores_tracking_with_a_stuck_aileron() {
    for f in ["left_aileron:stuck:10", "left_aileron:stuck:-10"] {
        let nominal = find(1.0, false, Some(f));
        let adaptive = find(1.0, true, Some(f));
        assert!(adaptive.completed, "{f}: {adaptive:?}");
        assert!(
            traj(adaptive) < traj(nominal),
            "{f}: adaptive {} vs nominal {}",
            traj(adaptive),
            traj(nominal)
        );
        assert!(traj(adaptive) <= 1.2, "{f}: adaptive {}", traj(adaptive));
        assert!(
            traj(nominal) > 1.5,
            "{f}: the fault must matter to the nominal ({})",
            traj(nominal)
        );
    }
}

#[test]
fn flights_are_deterministic_for_a_seed() {
    let spec = gateway::sim::scenario::RunSpec {
        adaptive: true,
        alpha_d: 0.5,
        ..gateway::sim::scenario::RunSpec::nominal(7)
    };
    let base = AutopilotParams::default();
    let opts = gateway::sim::lockstep::RunnerOptions {
        record_hz: 0.0,
        ..Default::default()
    };
    let a = gateway::sim::lockstep::fly(&spec, &base, opts).map(|r| r.metrics);
    let b = gateway::sim::lockstep::fly(&spec, &base, opts).map(|r| r.metrics);
    match (a, b) {
        (Ok(a), Ok(b)) => assert_eq!(a, b),
        (a, b) => panic!("{a:?} {b:?}"),
    }
}

/// Issue F: smooth surfaces in every adaptive case of the matrix (the
/// stuck surface itself excepted): no healthy surface at a deflection
/// limit for more than 1 % of the window, per-surface RMS command rate at
/// most 3× the healthy nominal's, body-rate roughness at most 2×.
#[test]
fn adaptive_control_is_smooth_in_every_case() {
    let bounds = gateway::sim::smoothness::SmoothnessBounds::default();
    for m in runs().iter().filter(|m| m.adaptive) {
        let v = m.smoothness_summary.violations(&bounds);
        assert!(v.is_empty(), "{}: {}", m.label, v.join("; "));
    }
}

/// No surface is flagged faulty in a healthy flight, adaptive or nominal;
/// the stuck aileron (and only it) is flagged within 1 s of the fault.
#[test]
fn fault_detector_flags_only_the_stuck_aileron() {
    for m in runs() {
        let flagged = m.surface_flagged_at.to_array();
        match m.faulty_surface() {
            None => assert!(
                flagged.iter().all(Option::is_none),
                "{}: healthy surfaces flagged {:?}",
                m.label,
                m.surface_flagged_at
            ),
            Some(i) => {
                let at = flagged[i].unwrap_or(f64::INFINITY);
                assert!(at < 1.0, "{}: stuck surface flagged at {at} s", m.label);
                for (j, f) in flagged.iter().enumerate() {
                    assert!(j == i || f.is_none(), "{}: surface {j} flagged", m.label);
                }
            }
        }
    }
}

/// The smoothness metrics see chatter: the earlier u_ω defaults (G_f = σ/q
/// with σ = −1, P0 = 3, no regressor low-pass) bang the ailerons, and the
/// run object says so although J_traj looks fine.
#[test]
fn smoothness_metrics_catch_the_old_chattering_defaults() {
    let mut p = AutopilotParams::default();
    for (law, p0) in [
        (&mut p.adaptive.roll_rate, 3.0),
        (&mut p.adaptive.pitch_rate, 3.0),
        (&mut p.adaptive.yaw_rate, 1.0),
    ] {
        law.regressor_lpf_hz = 0.0;
        law.rcac.filter = controller::rcac::FilterTaps::default();
        law.rcac.sigma = -1.0;
        law.rcac.p0 = p0;
        law.rcac.lambda = 0.9997;
        law.rcac.trace_p_max = 20.0 * p0;
        law.rcac.theta_max = f64::INFINITY;
    }
    for law in [&mut p.adaptive.roll_angle, &mut p.adaptive.pitch_angle] {
        law.regressor_lpf_hz = 0.0;
    }
    let spec = gateway::sim::scenario::RunSpec {
        adaptive: true,
        ..gateway::sim::scenario::RunSpec::nominal(1)
    };
    let opts = gateway::sim::lockstep::RunnerOptions {
        record_hz: 0.0,
        ..Default::default()
    };
    let mut m = match gateway::sim::lockstep::fly(&spec, &p, opts) {
        Ok(r) => r.metrics,
        Err(e) => panic!("{e}"),
    };
    m.normalise(find(1.0, false, None));
    let s = m.smoothness_summary;
    // The bench profile's 600 °/s rate limit (the servo's own) cuts the
    // chattering's steps; J_traj still hardly shows it.
    let cut: u64 = m.output_saturation.rate_limited.iter().sum();
    assert!(
        cut > 1000,
        "the output stage's rate limit acted {cut} times"
    );
    assert!(traj(&m) < 1.1, "J_traj alone cannot see it: {}", traj(&m));
    assert!(s.at_limit_max > 0.2, "at limit {}", s.at_limit_max);
    assert!(s.rate_ratio_max.unwrap_or(0.0) > 10.0, "{s:?}");
    assert!(
        !s.violations(&gateway::sim::smoothness::SmoothnessBounds::default())
            .is_empty()
    );
}
