//! A flight's ULog, loaded by pyulog with only the topics PX4 Flight
//! Review loads (its `load_ulog_file` list, kept in
//! `tests/interop/flight_review_load.py`), yields attitude, position and
//! actuator data, the parameters and the logged messages; our reader of
//! the ULog specification finds the same.
//!
//! The Python interpreter is `$HIL_PYTHON`, else `target/pyenv/bin/python`
//! (`./test.sh` creates it with `pip install pyulog`).

#![allow(clippy::expect_used, clippy::unwrap_used)] // test helpers panic on a broken oracle

use std::path::{Path, PathBuf};
use std::process::Command;

use controller::AutopilotParams;
use gateway::out::ulog::{self, UlogMeta};
use gateway::sim::lockstep::{RunnerOptions, fly};
use gateway::sim::scenario::RunSpec;
use serde_json::Value;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace")
        .to_path_buf()
}

fn python() -> PathBuf {
    let p = std::env::var_os("HIL_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("target/pyenv/bin/python"));
    assert!(
        p.exists(),
        "pyulog is needed: {} does not exist. Run ./test.sh, or \
         python3 -m venv target/pyenv && target/pyenv/bin/pip install pyulog, \
         or set HIL_PYTHON to a Python with `pyulog` installed",
        p.display()
    );
    p
}

/// Sum of the finite values of `topic.field` in our reading.
fn our_sum(f: &ulog::ULogFile, topic: &str, field: &str) -> f64 {
    f.column(topic, field)
        .unwrap_or_else(|| panic!("{topic}.{field} missing"))
        .iter()
        .filter(|v| v.is_finite())
        .sum()
}

#[test]
fn flight_review_loads_attitude_position_actuators_params_and_messages() {
    let base = AutopilotParams::default();
    let spec = RunSpec {
        adaptive: true,
        fault: Some("left_aileron:stuck:10@40".parse().expect("fault")),
        ..RunSpec::nominal(3)
    };
    let r = fly(&spec, &base, RunnerOptions::default()).expect("flight");
    assert!(r.metrics.completed, "{:?}", r.metrics.why_ended);
    let profile = gateway::profile::Profile::bench().expect("bench profile");
    let meta = UlogMeta {
        has_truth: true,
        notes: vec!["flight review test".into()],
        ..UlogMeta::new("hil-test", profile.home, spec.autopilot_params(&base))
    };
    let bytes = ulog::encode(&r.samples, meta);
    let ours = ulog::parse(&bytes).expect("our reader");
    let dir = std::env::temp_dir().join(format!("hil-flight-review-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("flight.ulg");
    std::fs::write(&path, &bytes).expect("write");

    let out = Command::new(python())
        .arg(workspace().join("tests/interop/flight_review_load.py"))
        .arg(&path)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "pyulog failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fr: Value = serde_json::from_slice(&out.stdout).expect("json");
    let topics = fr["topics"].as_object().expect("topics");

    // What Flight Review plots is there, with every row we wrote.
    for t in [
        "vehicle_attitude",
        "vehicle_attitude_setpoint",
        "vehicle_angular_velocity",
        "vehicle_rates_setpoint",
        "vehicle_local_position",
        "vehicle_global_position",
        "vehicle_gps_position",
        "airspeed_validated",
        "actuator_servos",
        "actuator_motors",
        "vehicle_status",
        "vehicle_attitude_groundtruth",
        "vehicle_local_position_groundtruth",
    ] {
        let n = topics
            .get(t)
            .and_then(|v| v["n"].as_u64())
            .unwrap_or_else(|| panic!("Flight Review finds no `{t}`"));
        let ours_n = ours.data.get(t).map_or(0, Vec::len) as u64;
        assert_eq!(n, ours_n, "{t}: pyulog {n} rows, our reader {ours_n}");
    }
    assert!(topics["vehicle_attitude"]["n"].as_u64() == Some(r.samples.len() as u64));
    // Our own topics are not in Flight Review's list: filtered out.
    assert!(!topics.contains_key("rcac_status"));
    assert!(ours.data.contains_key("rcac_status"));

    // The same numbers: attitude, position, actuators.
    for (t, f) in [
        ("vehicle_attitude", "q[0]"),
        ("vehicle_attitude", "q[1]"),
        ("vehicle_attitude_setpoint", "q_d[1]"),
        ("vehicle_local_position", "x"),
        ("vehicle_local_position", "z"),
        ("vehicle_global_position", "lat"),
        ("vehicle_gps_position", "longitude_deg"),
        ("actuator_servos", "control[0]"),
        ("actuator_servos", "control[2]"),
        ("actuator_motors", "control[0]"),
        ("airspeed_validated", "true_airspeed_m_s"),
    ] {
        let theirs = topics[t]["sums"][f]
            .as_f64()
            .unwrap_or_else(|| panic!("{t}.{f} missing in pyulog"));
        let mine = our_sum(&ours, t, f);
        assert!(
            (theirs - mine).abs() <= 1e-6 * mine.abs().max(1.0),
            "{t}.{f}: pyulog {theirs}, ours {mine}"
        );
        assert!(mine != 0.0, "{t}.{f} all zero");
    }
    // Roll from the quaternions (as Flight Review derives it) is the
    // autopilot's estimate of roll.
    let max_roll = r
        .samples
        .iter()
        .map(|s| s.measured.roll.abs().to_degrees())
        .fold(0.0, f64::max);
    let fr_roll = topics["vehicle_attitude"]["max_abs_roll_deg"]
        .as_f64()
        .expect("roll");
    assert!(
        (fr_roll - max_roll).abs() < 0.01 && max_roll > 10.0,
        "{fr_roll} vs {max_roll}"
    );
    // Servo outputs normalised into [-1, 1], NaN (disarmed) in unused slots.
    let la = ours.column("actuator_servos", "control[0]").expect("la");
    assert!(la.iter().filter(|v| v.is_finite()).all(|v| v.abs() <= 1.0));
    let unused = ours
        .column("actuator_servos", "control[4]")
        .expect("slot 5");
    assert!(unused.iter().all(|v| v.is_nan()));

    params_messages_and_modes(&fr, &ours, &base);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Parameters, logged messages and navigation states: the same in pyulog
/// and our reader.
fn params_messages_and_modes(fr: &Value, ours: &ulog::ULogFile, base: &AutopilotParams) {
    // Parameters under PX4 names, equal in both readers.
    let params = fr["params"].as_object().expect("params");
    assert_eq!(params.len(), ours.params.len());
    for (k, v) in &ours.params {
        let theirs = params[k].as_f64().expect("param");
        assert!((theirs - v).abs() <= 1e-6 * v.abs().max(1.0), "{k}");
    }
    assert!((params["FW_RR_P"].as_f64().expect("FW_RR_P") - base.rate.roll.p).abs() < 1e-6);

    // Logged messages: the same in both, with arming, the mode/phase
    // changes and the fault.
    let msgs = fr["messages"].as_array().expect("messages");
    assert_eq!(msgs.len(), ours.messages.len());
    for (m, o) in msgs.iter().zip(&ours.messages) {
        assert_eq!(m[2].as_str(), Some(o.2.as_str()));
        assert_eq!(m[1].as_u64(), Some(o.1));
    }
    let texts: Vec<&str> = ours.messages.iter().map(|m| m.2.as_str()).collect();
    // The supervisor's wait for the first sensor frames is a notice, not a
    // CRITICAL failsafe: a healthy-sensor flight has none.
    assert!(
        !ours.messages.iter().any(|m| m.0 <= b'2'),
        "{:?}",
        ours.messages
    );
    for want in [
        "flight review test",
        "Waiting for sensor data",
        "Sensors live",
        "Armed",
        "Phase: Takeoff -> Cruise",
        "Plant fault injected on: left aileron",
    ] {
        assert!(
            texts.iter().any(|t| t.starts_with(want)),
            "{want} in {texts:?}"
        );
    }

    // Navigation states as Flight Review lists them: take-off, mission, land.
    let nav: Vec<u64> = fr["nav_state_changes"]
        .as_array()
        .expect("nav")
        .iter()
        .filter_map(|c| c[1].as_u64())
        .collect();
    // (Before the first sensor frames arrive the supervisor is in its
    // failsafe, DESCEND = 12, for a few control steps.)
    let takeoff = nav.iter().position(|n| *n == 17).expect("take-off");
    let mission = nav.iter().position(|n| *n == 3).expect("mission");
    assert!(takeoff < mission, "{nav:?}");
    assert_eq!(nav.last(), Some(&18), "{nav:?}");
    assert_eq!(fr["info"]["sys_name"], "hil-test");
    let v = fr["version"].as_str().unwrap_or_default();
    assert!(
        v.starts_with(&format!("v{}", env!("CARGO_PKG_VERSION"))),
        "{v}"
    );
}

/// Flight Review's own plotting code (issue S), run headless by
/// `tests/interop/flight_review_plots.py` on the ULog of a lockstep flight
/// streamed as `hil fly` streams it (the control-rate topics at 250 Hz):
/// no exception, at least 30 figures with data, among them the airspeed,
/// TECS, actuator-controls, power (the battery) and PID-analysis plots.
#[test]
fn flight_review_draws_the_fixed_wing_plots_from_a_lockstep_flight() {
    let base = AutopilotParams::default();
    let spec = RunSpec {
        adaptive: true,
        fault: Some("left_aileron:stuck:10@40".parse().expect("fault")),
        ..RunSpec::nominal(1)
    };
    let profile = gateway::profile::Profile::bench().expect("bench profile");
    let dir = std::env::temp_dir().join(format!("hil-flight-review-plots-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let meta = UlogMeta {
        has_truth: true,
        mission: Some(profile.mission),
        battery: Some(gateway::node::battery_monitor::BatteryConfig::of_profile(
            &profile,
        )),
        ..UlogMeta::new("hil-lockstep", profile.home, spec.autopilot_params(&base))
    };
    let mut logs = gateway::out::flight_logs::FlightLogs::create(&dir, meta, None).expect("logs");
    let mut k = 0u64;
    let r = gateway::sim::lockstep::fly_with(
        &spec,
        &base,
        RunnerOptions {
            record_hz: 0.0,
            ..RunnerOptions::default()
        },
        |s: &gateway::record::FlightRecord| {
            logs.step(s, k.is_multiple_of(5)).expect("log");
            k += 1;
        },
    )
    .expect("flight");
    logs.finish().expect("finish");
    assert!(r.metrics.completed, "{:?}", r.metrics.why_ended);
    let report = flight_review_plots(&dir.join("flight.ulg"));
    assert_fixed_wing_plots(&report);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Flight Review on the real-time gateway's ULog of the vcan suite's
/// mission (`./test.sh` runs this after the suite, which exports the log,
/// with `HIL_GATEWAY_ULOG` naming it).
#[test]
fn flight_review_draws_the_fixed_wing_plots_from_the_gateway_over_vcan() {
    let path = std::env::var_os("HIL_GATEWAY_ULOG").map(PathBuf::from).expect(
        "HIL_GATEWAY_ULOG names the gateway's ULog that the vcan suite exported (./test.sh runs this test after the suite)",
    );
    assert!(
        path.is_file(),
        "{} does not exist: the vcan suite's mission test exports the gateway's flight.ulg there",
        path.display()
    );
    let report = flight_review_plots(&path);
    assert_fixed_wing_plots(&report);
}

/// Where Flight Review's source is expected: the steering repository's
/// `shared/reference/flight_review/app`, beside this checkout (or
/// `$HIL_FLIGHT_REVIEW`).
pub fn flight_review_app() -> PathBuf {
    let p = std::env::var_os("HIL_FLIGHT_REVIEW").map_or_else(
        || {
            workspace()
                .parent()
                .expect("parent")
                .join("shared/reference/flight_review/app")
        },
        PathBuf::from,
    );
    assert!(
        p.join("plot_app/configured_plots.py").is_file(),
        "PX4 Flight Review's source is expected at {} (the shared reference copy beside this checkout: shared/reference/flight_review/app), or set HIL_FLIGHT_REVIEW to its app/ directory",
        p.display()
    );
    p
}

/// Flight Review's report on `log`: its JSON (see flight_review_plots.py).
fn flight_review_plots(log: &Path) -> Value {
    let out = Command::new(python())
        .arg(workspace().join("tests/interop/flight_review_plots.py"))
        .arg(flight_review_app())
        .arg(log)
        .output()
        .expect("run python");
    let report: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "Flight Review's harness printed no report ({e}): {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    assert!(
        out.status.success() && report.get("exception").is_none(),
        "Flight Review raised {}\n{}",
        report["exception"],
        report["traceback"].as_str().unwrap_or("")
    );
    report
}

/// What a fixed-wing log must draw in Flight Review.
fn assert_fixed_wing_plots(report: &Value) {
    let titles = |k: &str| -> Vec<String> {
        report[k]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter(|f| f["data"].as_bool() == Some(true))
                    .map(|f| f["title"].as_str().unwrap_or("").to_string())
                    .collect()
            })
            .unwrap_or_default()
    };
    let plots = titles("plots");
    let pid = titles("pid_analysis");
    println!(
        "Flight Review: {} figures with data ({}), PID analysis {} ({}); {}",
        plots.len(),
        plots.join(" | "),
        pid.len(),
        pid.join(" | "),
        report["mav_type"]
    );
    assert!(
        plots.len() >= 30,
        "{} figures with data: {plots:?}",
        plots.len()
    );
    for want in ["Airspeed", "TECS", "Actuator Controls", "Power"] {
        assert!(
            plots.iter().any(|t| t.contains(want)),
            "no `{want}` plot with data: {plots:?}"
        );
    }
    assert!(!pid.is_empty(), "the PID analysis page draws nothing");
    assert_eq!(report["mav_type"], "Fixed Wing");
}
