//! The `hil` command line as a user meets it: bad input gives a clear
//! error and a non-zero exit, never a panic, a hang or a Debug dump.

use std::io::Read;
use std::process::{Command, Stdio};

fn hil() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hil"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("hil-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Runs `hil args` and returns (exit code, stderr).
fn run(args: &[&str]) -> (Option<i32>, String) {
    match hil().args(args).output() {
        Ok(o) => (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        ),
        Err(e) => panic!("running hil: {e}"),
    }
}

fn no_panic(err: &str) {
    assert!(!err.contains("panicked"), "panic: {err}");
    assert!(!err.contains("Some("), "Debug dump: {err}");
}

/// A servo that never answers used to hang the lockstep runner (the
/// unarmed plant never advanced its clock) while memory grew without
/// bound; now the run ends after the arming timeout and says why.
#[test]
fn a_servo_that_never_answers_ends_the_run_with_the_reason() {
    let out = tmp("dropout");
    let o = out.to_string_lossy().into_owned();
    let (code, err) = run(&[
        "fly",
        "--fault",
        "rudder:dropout",
        "--no-plots",
        "--out",
        &o,
    ]);
    no_panic(&err);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("not armed after 10 s: no servo feedback from rudder"),
        "{err}"
    );
    let m: serde_json::Value = match std::fs::read_to_string(out.join("metrics.json")) {
        Ok(t) => serde_json::from_str(&t).unwrap_or_default(),
        Err(e) => panic!("metrics.json: {e}"),
    };
    assert_eq!(m["completed"], false);
    let rows = std::fs::read_to_string(out.join("timeseries.csv"))
        .map(|t| t.lines().count())
        .unwrap_or(0);
    assert!(rows <= 10 * 50 + 2, "{rows} rows recorded while waiting");
}

/// A mission that does not complete (no thrust) exits non-zero.
#[test]
fn an_incomplete_mission_exits_non_zero_with_the_reason() {
    let o = tmp("thr").to_string_lossy().into_owned();
    let (code, err) = run(&[
        "fly",
        "--fault",
        "throttle:dropout",
        "--no-plots",
        "--out",
        &o,
    ]);
    no_panic(&err);
    assert_ne!(code, Some(0));
    assert!(
        err.contains("not completed") || err.contains("crashed"),
        "{err}"
    );
}

/// `pitch_limit_max` below the take-off pitch used to pass validation and
/// then panic in TECS's clamp.
#[test]
fn inverted_limits_in_a_parameter_file_are_rejected_by_name() {
    let dir = tmp("params");
    let _ = std::fs::create_dir_all(&dir);
    let p = dir.join("p.toml");
    let _ = std::fs::write(&p, "[attitude]\npitch_limit_max = 0.1\n");
    let p = p.to_string_lossy().into_owned();
    for cmd in [vec!["fly", "--params", &p], vec!["sweep", "--params", &p]] {
        let (code, err) = run(&cmd);
        no_panic(&err);
        assert_eq!(code, Some(1), "{err}");
        assert!(err.contains("landing.takeoff_pitch"), "{err}");
        assert!(!err.contains("parameter file: parameter file"), "{err}");
    }
}

#[test]
fn out_of_range_options_are_refused() {
    for (args, needle) in [
        (vec!["latency", "--cpu", "1024"], "does not exist"),
        (vec!["fly", "--wind", "5@400"], "0..360"),
        (vec!["fly", "--alpha-d", "1.5"], "0..1"),
        (
            vec!["gateway", "--zenoh-listen", ""],
            "not a zenoh endpoint",
        ),
        (vec!["gateway", "--can", "vcan9"], "vcan-setup.sh"),
        (vec!["gateway", "--can", "nosuchcan0"], "ip link set"),
        (
            vec![
                "gateway",
                "--can",
                "vcan0",
                "--trigger",
                "sensors",
                "--rate",
                "500",
            ],
            "give --rate 250",
        ),
        (vec!["fly", "--control-phase", "4"], "0..=3"),
        (
            vec!["fly", "--exchange", "direct", "--launch-tick", "3"],
            "no sensor frames",
        ),
    ] {
        let (code, err) = run(&args);
        no_panic(&err);
        assert_ne!(code, Some(0), "{args:?}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// `hil … | head` used to panic on EPIPE.
#[test]
fn a_closed_pipe_ends_quietly() {
    let mut child = match hil()
        .args(["params"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
    {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    };
    drop(child.stdout.take()); // the reader goes away at once
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut err);
    }
    let _ = child.wait();
    no_panic(&err);
    assert!(err.is_empty(), "{err}");
}

/// A parameter file's α_d and `[adaptive] enabled` hold unless the
/// command line says otherwise.
#[test]
fn the_command_line_overrides_a_parameter_file_only_where_given() {
    let dir = tmp("override");
    let _ = std::fs::create_dir_all(&dir);
    let p = dir.join("p.toml");
    let _ = std::fs::write(
        &p,
        "alpha_d = 0.5\n[adaptive]\nenabled = true\n[rate.roll]\nff = 0.4\n",
    );
    let p = p.to_string_lossy().into_owned();
    let out = dir.join("out");
    let o = out.to_string_lossy().into_owned();
    let (code, err) = run(&["fly", "--params", &p, "--no-plots", "--out", &o]);
    assert_eq!(code, Some(0), "{err}");
    let m: serde_json::Value = std::fs::read_to_string(out.join("metrics.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    assert_eq!(m["alpha_d"], 0.5);
    assert_eq!(m["adaptive"], true);
}

/// A free TCP port on loopback for the telemetry listener.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or(17447)
}

/// The last complete row's time in a growing timeseries.csv.
fn last_logged_time(csv: &std::path::Path) -> f64 {
    let text = std::fs::read_to_string(csv).unwrap_or_default();
    let complete = match text.rfind('\n') {
        Some(i) => &text[..i],
        None => return f64::NAN,
    };
    complete
        .lines()
        .skip(1)
        .last()
        .and_then(|l| l.split(',').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or(f64::NAN)
}

/// Ctrl-C (SIGINT) or SIGTERM during `hil fly --realtime` used to leave no
/// output directory at all. Now the logs stream while flying: interrupted
/// after 3 s, the flight's ULog and candump logs open with their readers,
/// the run object says `completed: false`, and the exit code is 128 + the
/// signal.
#[test]
fn an_interrupted_realtime_flight_keeps_its_logs() {
    for (sig, code) in [(libc::SIGINT, 130), (libc::SIGTERM, 143)] {
        let out = tmp(&format!("int{sig}"));
        let o = out.to_string_lossy().into_owned();
        let listen = format!("tcp/127.0.0.1:{}", free_port());
        let mut child = match hil()
            .args([
                "fly",
                "--realtime",
                "--no-plots",
                "--zenoh-listen",
                &listen,
                "--out",
                &o,
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
        {
            Ok(c) => c,
            Err(e) => panic!("{e}"),
        };
        // Wait for the event: the streamed CSV has reached 3 s of flight.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while last_logged_time(&out.join("timeseries.csv")).is_nan()
            || last_logged_time(&out.join("timeseries.csv")) < 3.0
        {
            assert!(std::time::Instant::now() < deadline, "no 3 s of log");
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(child.id() as libc::pid_t, sig);
        }
        let status = child.wait().map(|s| s.code());
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        assert_eq!(status.ok().flatten(), Some(code), "{err}");
        assert!(err.contains("interrupted"), "{err}");
        let m: serde_json::Value = std::fs::read_to_string(out.join("metrics.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default();
        assert_eq!(m["completed"], false, "{m}");
        let ulg = std::fs::read(out.join("flight.ulg")).unwrap_or_default();
        let log = match gateway::out::ulog::parse(&ulg) {
            Ok(l) => l,
            Err(e) => panic!("ULog: {e}"),
        };
        let rows = log.data.get("vehicle_attitude").map(Vec::len).unwrap_or(0);
        assert!(rows >= 3 * 50, "{rows} attitude rows in the ULog");
        let text = std::fs::read_to_string(out.join("flight.candump")).unwrap_or_default();
        let frames = match gateway::bus::candump::parse(&text, "flight.candump") {
            Ok(f) => f,
            Err(e) => panic!("candump: {e}"),
        };
        assert!(frames.len() > 1000, "{} frames", frames.len());
    }
}

/// `hil dbc decode` with no frame reads candump lines from standard input,
/// as the README's `candump -L vcan0 | hil dbc decode` needs.
#[test]
fn dbc_decode_reads_standard_input() {
    use std::io::Write as _;
    let mut child = match hil()
        .args(["dbc", "decode"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
    {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    };
    if let Some(mut i) = child.stdin.take() {
        let _ = writeln!(i, "(1436509052.249713) vcan0 100#3500B80B");
        let _ = writeln!(i, "100#00");
        let _ = writeln!(i, "101#1C00E803");
    }
    let o = match child.wait_with_output() {
        Ok(o) => o,
        Err(e) => panic!("{e}"),
    };
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    no_panic(&err);
    assert_eq!(out.lines().count(), 2, "{out}");
    assert!(
        out.contains("SERVO_CMD_LA") && out.contains("SERVO_CMD_RA"),
        "{out}"
    );
    assert!(err.contains("stdin:2"), "{err}");
    assert_ne!(
        o.status.code(),
        Some(0),
        "a bad line makes the exit non-zero"
    );
}

/// A crash is told in words, not as a Debug dump.
#[test]
fn a_crash_is_reported_in_words() {
    let o = tmp("crash").to_string_lossy().into_owned();
    let (code, err) = run(&["fly", "--alpha-d", "0", "--no-plots", "--out", &o]);
    assert_eq!(code, Some(1), "{err}");
    no_panic(&err);
    assert!(err.contains("the aircraft crashed: it "), "{err}");
}

fn repo() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs `hil args` and returns (exit code, stdout, stderr).
fn run_out(args: &[&str]) -> (Option<i32>, String, String) {
    match hil().args(args).output() {
        Ok(o) => (
            o.status.code(),
            String::from_utf8_lossy(&o.stdout).into_owned(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        ),
        Err(e) => panic!("running hil: {e}"),
    }
}

/// `hil profile check` prints the resolved profile and the bus load; a
/// bad profile is refused with the file and the field.
#[test]
fn profile_check_prints_the_profile_and_names_bad_fields() {
    let example = repo().join("profiles/example-airframe/profile.toml");
    let e = example.to_string_lossy().into_owned();
    let (code, out, err) = run_out(&["profile", "check", &e]);
    assert_eq!(code, Some(0), "{err}");
    for want in [
        "EXAMPLE",
        "explicit",
        "SAFETY_SWITCH.SAFETY_State",
        "right_aileron",
        "worst-case bus load at 1000000 bit/s",
        "is valid",
    ] {
        assert!(out.contains(want), "`{want}` missing:\n{out}");
    }
    let dir = tmp("bad-profile");
    let _ = std::fs::create_dir_all(&dir);
    let text = std::fs::read_to_string(&example).unwrap_or_default();
    let abs = |f: &str| format!("{:?}", example.with_file_name(f).to_string_lossy());
    let bad = text
        .replace("\"airframe.dbc\"", &abs("airframe.dbc"))
        .replace("\"busmap.toml\"", &abs("busmap.toml"))
        .replace("\"mission.toml\"", &abs("mission.toml"))
        .replace("max_rate_dps = 300.0", "max_rate_dps = -3.0");
    let path = dir.join("bad.toml");
    let _ = std::fs::write(&path, bad);
    let p = path.to_string_lossy().into_owned();
    let (code, _, err) = run_out(&["profile", "check", &p]);
    no_panic(&err);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("bad.toml") && err.contains(".max_rate_dps: must be within"),
        "{err}"
    );
    let (code, _, err) = run_out(&[
        "fly",
        "--profile",
        &p,
        "--no-plots",
        "--out",
        &dir.join("o").to_string_lossy(),
    ]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("max_rate_dps"), "fly refuses it too: {err}");
}

/// `hil mission show` prints every leg, local and geodetic, and draws
/// the plan.
#[test]
fn mission_show_prints_the_legs_and_draws_the_plan() {
    let dir = tmp("mission");
    let _ = std::fs::create_dir_all(&dir);
    let png = dir.join("plan.png");
    let m = repo().join("profiles/example-airframe/mission.toml");
    let (code, out, err) = run_out(&[
        "mission",
        "show",
        &m.to_string_lossy(),
        "--png",
        &png.to_string_lossy(),
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        out.contains("home 48.1000000°, 11.2000000°, 560.0 m AMSL"),
        "{out}"
    );
    for leg in [
        "leg 0: takeoff",
        "leg 1: waypoint",
        "leg 2: loiter",
        "leg 3: land",
    ] {
        assert!(out.contains(leg), "`{leg}` missing:\n{out}");
    }
    // the take-off point written as lat/lon lands 250 m north of home
    assert!(out.contains("N   250.0 m E     0.0 m"), "{out}");
    let bytes = std::fs::read(&png).unwrap_or_default();
    assert!(
        bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000,
        "{} bytes",
        bytes.len()
    );
    let bad = dir.join("bad.toml");
    let _ = std::fs::write(
        &bad,
        "cruise_airspeed = 22.0\nhome = { lat = 95.0, lon = 0.0, alt_amsl = 0.0 }\nlegs = []\n",
    );
    let (code, _, err) = run_out(&["mission", "show", &bad.to_string_lossy()]);
    no_panic(&err);
    assert_eq!(code, Some(1));
    assert!(err.contains("bad.toml: home:"), "{err}");
    // a home without its altitude is refused, not taken as sea level
    let _ = std::fs::write(
        &bad,
        "cruise_airspeed = 22.0\nhome = { lat = 47.0, lon = 8.0 }\nlegs = []\n",
    );
    let (code, _, err) = run_out(&["mission", "show", &bad.to_string_lossy()]);
    assert_eq!(code, Some(1));
    assert!(err.contains("line 2") && err.contains("alt_amsl"), "{err}");
    // the plan never overwrites the mission
    let ms = m.to_string_lossy();
    let (code, _, err) = run_out(&["mission", "show", &ms, "--png", &ms]);
    assert_eq!(code, Some(1));
    assert!(err.contains("PNG"), "{err}");
}

/// The example airframe (its own DBC, calibration with a reversed servo,
/// explicit arming, a geodetic mission) flies a whole mission in lockstep:
/// the runner arms it once every servo answers.
#[test]
fn the_example_airframe_flies_its_mission_in_lockstep() {
    let out = tmp("example-fly");
    let p = repo().join("profiles/example-airframe/profile.toml");
    let (code, stdout, err) = run_out(&[
        "fly",
        "--profile",
        &p.to_string_lossy(),
        "--no-plots",
        "--out",
        &out.to_string_lossy(),
    ]);
    assert_eq!(code, Some(0), "{stdout}{err}");
    let m: serde_json::Value = std::fs::read_to_string(out.join("metrics.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    assert_eq!(m["completed"], true, "{m}");
    assert!(m["J_traj"].as_f64().unwrap_or(99.0) < 3.0, "{m}");
    assert!(
        m["output_saturation"]["cycles"].as_u64().unwrap_or(0) > 10_000,
        "{m}"
    );
}

/// A HIL profile flown by `hil fly`: its hardware servos are `hil servos`'
/// stand-ins on the simulated bus (issue M), normalised by the nominal
/// flown the same way; `--exchange direct` has no bus for them.
#[test]
fn a_hil_profile_flies_in_lockstep_on_the_servo_stand_ins() {
    let profile = concat!(env!("CARGO_MANIFEST_DIR"), "/../profiles/hil-bench.toml");
    let out = tmp("hilfly");
    let o = out.to_string_lossy().into_owned();
    let (code, err) = run(&[
        "fly",
        "--adaptive",
        "--profile",
        profile,
        "--no-plots",
        "--out",
        &o,
    ]);
    no_panic(&err);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("hardware in the loop, in lockstep"), "{err}");
    let m: serde_json::Value = match std::fs::read_to_string(out.join("metrics.json")) {
        Ok(t) => serde_json::from_str(&t).unwrap_or_default(),
        Err(e) => panic!("metrics.json: {e}"),
    };
    assert_eq!(m["completed"], true, "{m}");
    assert!(m["J_traj_norm"].as_f64().is_some_and(f64::is_finite), "{m}");
    let (code, err) = run(&[
        "fly",
        "--profile",
        profile,
        "--exchange",
        "direct",
        "--no-plots",
        "--out",
        &o,
    ]);
    no_panic(&err);
    assert_ne!(code, Some(0));
    assert!(err.contains("frames exchange"), "{err}");
}
