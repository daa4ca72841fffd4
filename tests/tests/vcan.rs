//! The vcan suite: real `hil plant` and `hil gateway` processes over a real
//! SocketCAN interface. Needs an interface that exists and is up
//! (`VCAN_IFACE`, default `vcan0`) and the `hil` binary (`HIL_BIN`).
//! `./test.sh` runs this binary natively where vcan0 exists and inside a
//! QEMU guest otherwise (scripts/vcan-guest.sh); plain `cargo nextest`
//! excludes it.

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dbc::{Crc8Variant, Frame, bench_database};
use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Frame as _, Socket, StandardId};

fn iface() -> String {
    std::env::var("VCAN_IFACE").unwrap_or_else(|_| "vcan0".into())
}

fn hil() -> PathBuf {
    match std::env::var("HIL_BIN") {
        Ok(p) => PathBuf::from(p),
        Err(_) => panic!("set HIL_BIN to the hil binary (./test.sh does)"),
    }
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-vcan-{name}-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&d);
    d
}

struct Proc {
    child: Child,
    lines: Arc<Mutex<Vec<(Instant, String)>>>,
}

impl Proc {
    fn spawn(args: &[&str], stdin: bool) -> Proc {
        Self::spawn_env(args, stdin, &[])
    }

    fn spawn_env(args: &[&str], stdin: bool, env: &[(&str, &str)]) -> Proc {
        Self::spawn_program(&hil(), args, stdin, env)
    }

    fn spawn_program(
        program: &std::path::Path,
        args: &[&str],
        stdin: bool,
        env: &[(&str, &str)],
    ) -> Proc {
        let mut cmd = Command::new(program);
        cmd.envs(env.iter().copied());
        cmd.args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
        cmd.stdin(if stdin { Stdio::piped() } else { Stdio::null() });
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {program:?} {args:?}: {e}"));
        let lines = Arc::new(Mutex::new(Vec::new()));
        for r in [
            child
                .stdout
                .take()
                .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
            child
                .stderr
                .take()
                .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
        ]
        .into_iter()
        .flatten()
        {
            let l = lines.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(r).lines().map_while(Result::ok) {
                    if let Ok(mut g) = l.lock() {
                        g.push((Instant::now(), line));
                    }
                }
            });
        }
        Proc { child, lines }
    }

    fn wait(&mut self, limit: Duration) -> Option<i32> {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s.code().unwrap_or(-1));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }

    fn terminate(&mut self) -> Option<i32> {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let r = self.wait(Duration::from_secs(10));
        if r.is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        r
    }

    fn output(&self) -> String {
        self.lines
            .lock()
            .map(|g| {
                g.iter()
                    .map(|(_, l)| l.as_str())
                    .collect::<Vec<_>>()
                    .join("\n")
            })
            .unwrap_or_default()
    }

    fn send_line(&mut self, s: &str) {
        if let Some(i) = self.child.stdin.as_mut() {
            let _ = writeln!(i, "{s}");
            let _ = i.flush();
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn gateway(out: &std::path::Path, extra: &[&str]) -> Proc {
    let i = iface();
    let mut a = vec![
        "gateway",
        "--can",
        &i,
        "--out",
        out.to_str().unwrap_or("/tmp"),
        "--loiter-seconds",
        "5",
        "--max-time",
        "240",
    ];
    a.extend_from_slice(extra);
    Proc::spawn(&a, false)
}

fn plant(extra: &[&str], stdin: bool) -> Proc {
    let i = iface();
    let mut a: Vec<&str> = vec!["plant", "--can", &i, "--duration", "300"];
    a.extend_from_slice(extra);
    if !stdin {
        a.push("--no-stdin");
    }
    Proc::spawn(&a, stdin)
}

fn json(path: &std::path::Path) -> serde_json::Value {
    let s = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&s).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Captures frames on the interface from a socket of our own.
fn capture(limit: Duration) -> Vec<(Instant, Frame)> {
    let s = CanSocket::open(&iface()).unwrap_or_else(|e| panic!("open {}: {e}", iface()));
    let _ = s.set_read_timeout(Duration::from_millis(50));
    let t0 = Instant::now();
    let mut v = Vec::new();
    while t0.elapsed() < limit {
        if let Ok(CanFrame::Data(d)) = s.read_frame() {
            v.push((
                Instant::now(),
                Frame::new(d.raw_id(), d.is_extended(), d.data()),
            ));
        }
    }
    v
}

fn send_raw(s: &CanSocket, id: u16, data: &[u8]) -> bool {
    let Some(f) = StandardId::new(id).and_then(|sid| CanFrame::new(sid, data)) else {
        return false;
    };
    // vcan's queue is short (ENOBUFS): retry briefly rather than lose the frame
    for _ in 0..200 {
        if s.write_frame(&f).is_ok() {
            return true;
        }
        std::thread::sleep(Duration::from_micros(50));
    }
    false
}

/// The binary under test is optimised (issue N): an unoptimised control
/// step needed most of the 4 ms period under QEMU's emulation, so any host
/// load overran it.
#[test]
fn vcan_the_hil_under_test_is_an_optimised_build() {
    let o = Command::new(hil())
        .arg("--version")
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", hil().display()));
    let v = String::from_utf8_lossy(&o.stdout);
    println!("hil under test: {}", v.trim());
    assert!(
        v.contains("opt-level 3"),
        "the real-time suite needs the optimised test-profile build (./test.sh picks it): {v}"
    );
}

#[test]
fn vcan_mission_completes_in_real_time_with_metrics_in_bounds() {
    let out = out_dir("mission");
    let truth = out.join("plant");
    let truth_dir = truth.to_str().unwrap_or("/tmp").to_string();
    let mut p = plant(&["--out", &truth_dir], false);
    // A ground station's socket on loopback for the MAVLink telemetry.
    let gcs = std::net::UdpSocket::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("udp: {e}"));
    let url = format!(
        "udpout:127.0.0.1:{}",
        gcs.local_addr().map(|a| a.port()).unwrap_or(0)
    );
    let mut g = gateway(&out, &["--adaptive", "--mavlink", &url]);
    let code = g.wait(Duration::from_secs(260));
    p.terminate();
    assert_eq!(
        code,
        Some(0),
        "gateway output:\n{}\nplant output:\n{}",
        g.output(),
        p.output()
    );
    let m = json(&out.join("metrics.json"));
    assert_eq!(m["completed"], true);
    // Bounds on the gateway-measured metrics. Inside the QEMU guest (TCG)
    // wake-ups are late by milliseconds with stalls of tens of ms, so the
    // flight is rougher there than on a real host.
    let guest = std::env::var("VCAN_GUEST").is_ok();
    let (traj_max, phi_max) = if guest { (30.0, 0.3) } else { (6.0, 0.15) };
    let j = m["J_traj"].as_f64().unwrap_or(f64::NAN);
    let phi = m["J_phi"].as_f64().unwrap_or(f64::NAN);
    println!(
        "bench DBC over vcan (adaptive): J_traj {j:.3} m, J_phi {phi:.4} rad, J_theta {:.4} rad",
        m["J_theta"].as_f64().unwrap_or(f64::NAN)
    );
    let report = format!(
        "{}\n{}",
        g.output()
            .lines()
            .rev()
            .take(4)
            .collect::<Vec<_>>()
            .join("\n"),
        p.output()
    );
    assert!(
        j < traj_max,
        "J_traj {j} m (gateway-measured), bound {traj_max}\n{report}"
    );
    assert!(phi < phi_max, "J_phi {phi} rad, bound {phi_max}\n{report}");
    assert_truth_judged(&truth, traj_max);
    assert_agrees_with_lockstep(&truth, "timer", &json(&out.join("gateway.json")));
    // A healthy adaptive flight: no surface flagged faulty (issue F).
    let flagged = &m["surface_flagged_at"];
    for s in ["left_aileron", "right_aileron", "elevator", "rudder"] {
        assert!(
            flagged[s].is_null(),
            "{s} flagged at {}\n{report}",
            flagged[s]
        );
    }
    let gw = json(&out.join("gateway.json"));
    assert!(gw["timing"]["wake"]["n"].as_u64().unwrap_or(0) > 1000);
    print_loop(&gw);
    // MAVLink went out from the gateway's logger side, parsed here.
    assert!(
        gw["mavlink"]["sent"].as_u64().unwrap_or(0) > 1000,
        "{}",
        gw["mavlink"]
    );
    let _ = gcs.set_nonblocking(true);
    let mut buf = [0u8; 2048];
    let n = gcs.recv(&mut buf).unwrap_or(0);
    let mut r = mavlink::MavlinkReader::new(&buf[..n]);
    let first = r.read_any_message::<mavlink::dialects::common::MavMessage>();
    assert!(
        first.is_ok(),
        "a MAVLink datagram from the gateway: {first:?}"
    );
    // The gateway logs a bench flight as `hil fly` does: ULog and candump.
    let ulg = std::fs::read(out.join("flight.ulg")).unwrap_or_default();
    let log = gateway::out::ulog::parse(&ulg).unwrap_or_else(|e| panic!("ULog: {e}"));
    assert!(log.data.get("vehicle_attitude").map(Vec::len).unwrap_or(0) > 1000);
    // PX4's topics from the gateway's measurements: armed and disarmed
    // in vehicle_status and the logged messages, servo outputs in range.
    let arming = log
        .column("vehicle_status", "arming_state")
        .unwrap_or_default();
    assert!(arming.contains(&2.0), "never armed: {arming:?}");
    assert!(
        log.messages.iter().any(|m| m.2 == "Armed"),
        "{:?}",
        log.messages
    );
    let la = log
        .column("actuator_servos", "control[0]")
        .unwrap_or_default();
    assert!(la.iter().any(|v| v.is_finite() && *v != 0.0));
    assert!(la.iter().filter(|v| v.is_finite()).all(|v| v.abs() <= 1.0));
    assert!(log.params.contains_key("FW_RR_P"));
    let text = std::fs::read_to_string(out.join("flight.candump")).unwrap_or_default();
    let frames = gateway::bus::candump::parse(&text, "flight.candump")
        .unwrap_or_else(|e| panic!("candump: {e}"));
    assert!(frames.len() > 10_000, "{} frames logged", frames.len());
    export(&ulg);
}

/// `--trigger sensors`: the control step runs on each period's gyro and
/// attitude samples. From the gateway's own frame log, every sensor
/// period while armed holds exactly one step's commands, but for the
/// periods the watchdog stepped in (counted); the latency figures are
/// recorded from the kernel's receive stamps, and the truth judges the
/// flight as lockstep would.
#[test]
fn vcan_sensor_triggered_steps_once_per_sensor_period_with_its_latency_recorded() {
    let out = out_dir("triggered");
    let truth = out.join("plant");
    let truth_dir = truth.to_str().unwrap_or("/tmp").to_string();
    let mut p = plant(&["--out", &truth_dir], false);
    let mut g = gateway(&out, &["--adaptive", "--trigger", "sensors"]);
    let code = g.wait(Duration::from_secs(260));
    p.terminate();
    let report = format!("gateway:\n{}\nplant:\n{}", g.output(), p.output());
    assert_eq!(code, Some(0), "{report}");
    let gw = json(&out.join("gateway.json"));
    let (t, lat) = (&gw["timing"], &gw["latency"]);
    assert_eq!(lat["trigger"], "sensors", "{gw}");
    let steps = lat["sensor_to_command"]["n"].as_u64().unwrap_or(0);
    assert!(steps > 10_000, "{steps} commanded steps measured: {lat}");
    let watchdog = t["watchdog"].as_u64().unwrap_or(u64::MAX);
    let early = t["early"].as_u64().unwrap_or(u64::MAX);
    let overruns = t["overruns"].as_u64().unwrap_or(u64::MAX);
    // Each sensor period, from one ATTITUDE frame to the next, while the
    // gateway commands: how many steps (elevator command frames) it holds.
    let profile = gateway::profile::Profile::bench().unwrap_or_else(|e| panic!("{e}"));
    let gateway::profile::Bus::Dbc(d) = &profile.bus else {
        panic!("the bench is a DBC bus")
    };
    let id = |name: &str| {
        d.db.messages
            .iter()
            .find(|m| m.name == name)
            .map(|m| m.id)
            .unwrap_or_else(|| panic!("{name} in the DBC"))
    };
    let (att, el) = (id("ATTITUDE"), id("SERVO_CMD_EL"));
    let text = std::fs::read_to_string(out.join("flight.candump")).unwrap_or_default();
    let frames = gateway::bus::candump::parse(&text, "flight.candump")
        .unwrap_or_else(|e| panic!("candump: {e}"));
    let (mut per_period, mut open, mut in_period) = ([0u64; 3], false, 0u64);
    for f in &frames {
        if f.frame.id == att {
            if open && in_period <= 2 {
                per_period[in_period as usize] += 1;
            } else if open {
                per_period[2] += 1;
            }
            open = true;
            in_period = 0;
        } else if f.frame.id == el {
            in_period += 1;
        }
    }
    // before arming no commands go out: count the periods from the first
    let [none, one, more] = per_period;
    println!(
        "triggered over vcan: {one} periods with one step, {none} with none, {more} with two or more; watchdog steps {watchdog}, early steps {early}, overruns {overruns}; skipped periods {}, stale steps {}",
        lat["skipped_periods"], lat["stale_steps"]
    );
    // most periods hold one step even in a loaded guest (80 % with the
    // whole suite running beside it); the rest are counted just below
    assert!(
        one > 8000 && 2 * one > none + one + more,
        "{one} periods with one step\n{report}"
    );
    assert!(
        more <= watchdog + early,
        "{more} periods with more than one step, {watchdog} watchdog and {early} early steps\n{report}"
    );
    // periods without a step: before arming (no commands yet), and those a
    // stall swallowed
    let before_arming = frames
        .iter()
        .take_while(|f| f.frame.id != el)
        .filter(|f| f.frame.id == att)
        .count() as u64;
    // a stall that drains several periods' samples at once steps once for
    // them: the gateway counts each sample a step took in beyond the first,
    // and those are exactly the log's periods without a step (both ways)
    let skipped = lat["skipped_periods"].as_u64().unwrap_or(0);
    assert!(
        none <= before_arming + skipped + 2 && skipped <= none + 2,
        "{none} periods without a step ({before_arming} before arming), {skipped} periods counted as skipped, {watchdog} watchdog steps, {overruns} overruns\n{report}"
    );
    let guest = std::env::var("VCAN_GUEST").is_ok();
    let s2c_p50 = lat["sensor_to_command"]["p50_us"]
        .as_f64()
        .unwrap_or(f64::NAN);
    assert!(
        s2c_p50 > 0.0 && s2c_p50 < if guest { 4000.0 } else { 1000.0 },
        "sensor to command p50 {s2c_p50} µs"
    );
    assert_truth_judged(&truth, if guest { 30.0 } else { 6.0 });
    assert_agrees_with_lockstep(&truth, "sensors", &gw);
    print_loop(&gw);
}

/// The real-time flight judged from the plant's truth against the same
/// mission flown in lockstep (seed 1, no wind, 5 s loiter, adaptive) with
/// the real-time flight's launch tick (`hil fly --launch-tick`: the phase
/// of the 10 Hz GNSS fixes against the catapult's shot, which moves a
/// short mission's J_traj by 20 %): J_Φ, J_Θ, J_xtrack and J_traj within
/// 15 % in the QEMU guest, 5 % natively (issue R). A flight the guest
/// stalled into failsafe (a sensor timeout: wings levelled, pitch held)
/// is not the flight lockstep flies, and is reported, not compared.
fn assert_agrees_with_lockstep(truth: &std::path::Path, trigger: &str, gw: &serde_json::Value) {
    let rt = json(&truth.join("metrics.json"));
    let launch = rt["launch_tick"]
        .as_u64()
        .unwrap_or_else(|| panic!("no launch tick from the plant: {rt}"));
    let launch = launch.to_string();
    let out = out_dir(&format!("lockstep-{trigger}"));
    let a = vec![
        "fly",
        "--adaptive",
        "--loiter-seconds",
        "5",
        "--no-plots",
        "--record-hz",
        "1",
        "--launch-tick",
        &launch,
        "--out",
        out.to_str().unwrap_or("/tmp"),
    ];
    let mut f = Proc::spawn(&a, false);
    let code = f.wait(Duration::from_secs(300));
    assert_eq!(code, Some(0), "hil fly: {}", f.output());
    let ls = json(&out.join("metrics.json"));
    let rt = &rt["metrics"];
    let bound = if std::env::var("VCAN_GUEST").is_ok() {
        0.15
    } else {
        0.05
    };
    let mut table = String::new();
    let mut worst = ("none", 0.0f64);
    for j in ["J_phi", "J_theta", "J_xtrack", "J_traj"] {
        let (l, r) = (
            ls[j].as_f64().unwrap_or(f64::NAN),
            rt[j].as_f64().unwrap_or(f64::NAN),
        );
        // a figure missing counts as out of any bound
        let d = if (r / l).is_finite() {
            r / l - 1.0
        } else {
            f64::INFINITY
        };
        table.push_str(&format!(
            "{j}: lockstep {l:.4}, real time {r:.4} ({:+.1} %); ",
            100.0 * d
        ));
        if d.abs() > worst.1.abs() {
            worst = (j, d);
        }
    }
    println!(
        "lockstep (launch on the plant's tick {launch}) against --trigger {trigger}, both judged from the truth: {table}"
    );
    let failsafes = gw["supervisor"]["failsafe_entries"].as_u64().unwrap_or(0);
    if failsafes > 0 {
        println!(
            "not compared: the guest stalled the real-time flight into failsafe {failsafes} time(s)"
        );
        return;
    }
    assert!(
        worst.1.abs() <= bound,
        "{} differs by {:.1} %, beyond {:.0} %: {table}",
        worst.0,
        100.0 * worst.1,
        100.0 * bound
    );
}

/// The gateway's loop timing and failsafe counts, for the record of a run.
fn print_loop(gw: &serde_json::Value) {
    let (t, sup, lat) = (&gw["timing"], &gw["supervisor"], &gw["latency"]);
    println!(
        "bench DBC over vcan ({} trigger): sample age p50 {} p99 {} max {} µs, sensor to command p50 {} p99 {} max {} µs, interval p50 {} max {} µs, watchdog steps {}",
        lat["trigger"],
        lat["sample_age"]["p50_us"],
        lat["sample_age"]["p99_us"],
        lat["sample_age"]["max_us"],
        lat["sensor_to_command"]["p50_us"],
        lat["sensor_to_command"]["p99_us"],
        lat["sensor_to_command"]["max_us"],
        t["interval"]["p50_us"],
        t["interval"]["max_us"],
        t["watchdog"]
    );
    println!(
        "bench DBC over vcan: loop wake p50 {} p99 {} max {} µs, compute p50 {} p99 {} µs, overruns {}; failsafe entries {} recoveries {}, faulty {}",
        t["wake"]["p50_us"],
        t["wake"]["p99_us"],
        t["wake"]["max_us"],
        t["compute"]["p50_us"],
        t["compute"]["p99_us"],
        t["overruns"],
        sup["failsafe_entries"],
        sup["recoveries"],
        sup["faulty"]
    );
}

/// Hands `bytes` to the host through `VCAN_EXPORT` (the guest's export
/// disk, or a file natively) as an 8-byte little-endian length and the
/// bytes: test.sh runs Flight Review on the gateway's ULog afterwards.
fn export(bytes: &[u8]) {
    let Some(path) = std::env::var_os("VCAN_EXPORT") else {
        return;
    };
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.to_string_lossy()));
    f.write_all(&(bytes.len() as u64).to_le_bytes())
        .and_then(|()| f.write_all(bytes))
        .and_then(|()| f.sync_all())
        .unwrap_or_else(|e| panic!("export: {e}"));
    println!("exported the gateway's ULog ({} bytes)", bytes.len());
}

/// A panic in the gateway's real-time thread used to leave the process
/// hanging (the logger waited for a flag only the normal path set). Now
/// the logger ends, the logs are flushed and the exit is non-zero with the
/// reason.
#[test]
fn vcan_a_panic_in_the_real_time_thread_ends_cleanly_with_logs() {
    let out = out_dir("panic");
    let mut p = plant(&[], false);
    let i = iface();
    let o = out.to_str().unwrap_or("/tmp").to_string();
    let mut g = Proc::spawn_env(
        &["gateway", "--can", &i, "--out", &o, "--max-time", "120"],
        false,
        &[("HIL_INJECT_RT_PANIC_AFTER", "4")],
    );
    let code = g.wait(Duration::from_secs(60));
    p.terminate();
    assert!(
        matches!(code, Some(c) if c != 0),
        "exit {code:?}\n{}",
        g.output()
    );
    let text = g.output();
    assert!(text.contains("panicked"), "{text}");
    let m = json(&out.join("metrics.json"));
    assert_eq!(m["completed"], false);
    assert!(
        m["why_ended"].as_str().unwrap_or("").contains("panicked"),
        "{m}"
    );
    let ulg = std::fs::read(out.join("flight.ulg")).unwrap_or_default();
    gateway::out::ulog::parse(&ulg).unwrap_or_else(|e| panic!("ULog after a panic: {e}"));
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap_or_default();
    assert!(csv.lines().count() > 50, "{} CSV rows", csv.lines().count());
}

#[test]
fn vcan_frames_on_the_wire_decode_with_the_dbc() {
    let db = bench_database().expect("bench db");
    let mut p = plant(&[], false);
    std::thread::sleep(Duration::from_millis(300));
    let frames = capture(Duration::from_secs(2));
    p.terminate();
    assert!(frames.len() > 200, "only {} frames in 2 s", frames.len());
    let mut imu = 0;
    for (_, f) in &frames {
        let (m, values) = db.decode_frame(f).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(
            values.iter().all(|v| v.is_finite()),
            "{}: {values:?}",
            m.name
        );
        let (_, crc_ok) = m
            .e2e_fields(f.payload(), Crc8Variant::SaeJ1850)
            .expect("e2e message");
        assert!(crc_ok, "{} {f}: bad CRC", m.name);
        if m.name == "IMU_RATES" {
            imu += 1;
        }
    }
    // 250 Hz nominal; the guest's timers are coarse, so only a loose bound
    assert!(imu > 100, "IMU_RATES frames in 2 s: {imu}");
    for name in [
        "ATTITUDE",
        "AIR_DATA",
        "GNSS_LAT",
        "GNSS_LON",
        "SERVO_FB_LA",
        "PLANT_STATUS",
    ] {
        let id = db.by_name(name).map(|m| m.id).unwrap_or(0);
        assert!(
            frames.iter().any(|(_, f)| f.id == id),
            "no {name} on the wire"
        );
    }
    // Geodetic GNSS (bench DBC 2.0): the aircraft waits on its catapult at
    // home, PX4's SITL field of missions/paper.toml.
    let lat = db.by_name("GNSS_LAT").expect("GNSS_LAT");
    let f = frames
        .iter()
        .find(|(_, f)| f.id == lat.id)
        .map(|(_, f)| f)
        .expect("a GNSS_LAT frame");
    let mut v = vec![0.0; lat.signals.len()];
    lat.decode(f.payload(), &mut v).expect("decode");
    let deg = v[lat.signal_index("GLA_Lat").expect("GLA_Lat")];
    assert!((deg - 47.397742).abs() < 1e-4, "latitude {deg}");
}

#[test]
fn vcan_bad_input_is_counted_and_the_gateway_keeps_flying() {
    let out = out_dir("badinput");
    let db = bench_database().expect("bench db");
    let mut p = plant(&[], false);
    let mut g = gateway(&out, &[]);
    std::thread::sleep(Duration::from_secs(4));
    let s = CanSocket::open(&iface()).expect("socket");
    let _ = s.set_nonblocking(true);
    let imu = db.by_name("IMU_RATES").expect("IMU_RATES");
    // wrong DLC
    for _ in 0..20 {
        send_raw(&s, imu.id as u16, &[1, 2, 3]);
    }
    // bad CRC: a valid frame with one bit flipped
    let (mut f, _) = imu
        .encode(&[0.0, 0.0, 0.0, 0.0, 0.0], 3, Crc8Variant::SaeJ1850)
        .expect("encode");
    f.data[5] ^= 0x40;
    for _ in 0..20 {
        send_raw(&s, f.id as u16, f.payload());
    }
    // stale counter: the same valid frame repeated
    let (f, _) = imu
        .encode(&[0.0, 0.0, 0.0, 0.0, 0.0], 9, Crc8Variant::SaeJ1850)
        .expect("encode");
    for _ in 0..20 {
        send_raw(&s, f.id as u16, f.payload());
    }
    // unknown IDs: a flood of 20 000 junk frames at up to 10 000 frames/s,
    // paced by elapsed time so a coarse sleep (in the guest) still gives
    // 10 000/s. The count is fixed, not the duration: on a loaded CI host the
    // emulated sender may not keep the pace, and the flood must still be whole.
    const FLOOD: u64 = 20_000;
    let flood = CanSocket::open(&iface()).expect("socket");
    let t0 = Instant::now();
    let mut n = 0u64;
    while n < FLOOD && t0.elapsed() < Duration::from_secs(20) {
        let due = ((t0.elapsed().as_secs_f64() * 10_000.0) as u64).min(FLOOD);
        while n < due {
            if !send_raw(&flood, 0x600 + (n % 16) as u16, &[0xAA; 8]) {
                break;
            }
            n += 1;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    let flood_s = t0.elapsed().as_secs_f64();
    println!(
        "junk flood: {n} frames in {flood_s:.2} s ({:.0}/s)",
        n as f64 / flood_s
    );
    std::thread::sleep(Duration::from_secs(2));
    assert!(
        g.child.try_wait().map(|s| s.is_none()).unwrap_or(false),
        "the gateway died:\n{}",
        g.output()
    );
    g.terminate();
    p.terminate();
    let gw = json(&out.join("gateway.json"));
    let rx = &gw["rx"];
    assert!(rx["wrong_length"].as_u64().unwrap_or(0) >= 1, "{rx}");
    assert!(rx["e2e"]["crc_error"].as_u64().unwrap_or(0) >= 1, "{rx}");
    assert!(
        rx["e2e"]["repeated"].as_u64().unwrap_or(0)
            + rx["e2e"]["wrong_sequence"].as_u64().unwrap_or(0)
            >= 1,
        "{rx}"
    );
    // the kernel filter keeps unknown IDs away from the gateway socket; the
    // flood must not have stopped the loop
    assert!(
        gw["timing"]["wake"]["n"].as_u64().unwrap_or(0) > 500,
        "{}",
        gw["timing"]
    );
    assert_eq!(
        n, FLOOD,
        "the flood stopped after {n} frames in {flood_s:.1} s"
    );
}

#[test]
fn vcan_plant_killed_gives_failsafe_and_restart_recovers() {
    let out = out_dir("kill");
    let mut p = plant(&[], false);
    let mut g = gateway(&out, &[]);
    std::thread::sleep(Duration::from_secs(6));
    let _ = p.child.kill();
    let _ = p.child.wait();
    std::thread::sleep(Duration::from_secs(2));
    let mut p2 = plant(&[], false);
    std::thread::sleep(Duration::from_secs(4));
    g.terminate();
    p2.terminate();
    let gw = json(&out.join("gateway.json"));
    let sup = &gw["supervisor"];
    assert!(
        sup["failsafe_entries"].as_u64().unwrap_or(0) >= 1,
        "{sup}\n{}",
        g.output()
    );
    assert!(
        sup["recoveries"].as_u64().unwrap_or(0) >= 1,
        "{sup}\n{}",
        g.output()
    );
    assert!(
        g.output().contains("Failsafe")
            || g.output().contains("sensor_timeout")
            || g.output().contains("SensorTimeout"),
        "{}",
        g.output()
    );
}

#[test]
fn vcan_stuck_aileron_is_flagged_within_one_second() {
    let out = out_dir("stuck");
    let db = bench_database().expect("bench db");
    let gw_status = db.by_name("GW_STATUS").expect("GW_STATUS").clone();
    let ps = db.by_name("PLANT_STATUS").expect("PLANT_STATUS").clone();
    let mut p = plant(&[], true);
    let mut g = gateway(&out, &[]);
    std::thread::sleep(Duration::from_secs(8));
    let listener = std::thread::spawn(capture_for_stuck);
    std::thread::sleep(Duration::from_millis(300));
    p.send_line("fault left_aileron:stuck:10");
    let frames = listener.join().unwrap_or_default();
    g.terminate();
    p.terminate();
    let first = |m: &dbc::Message, sig: &str| -> Option<Instant> {
        let i = m.signal_index(sig)?;
        frames.iter().find_map(|(t, f)| {
            if f.id != m.id {
                return None;
            }
            let mut v = vec![0.0; m.signals.len()];
            m.decode(f.payload(), &mut v).ok()?;
            (v[i] as u32 & 1 == 1).then_some(*t)
        })
    };
    let injected = first(&ps, "PS_ActiveFaults")
        .unwrap_or_else(|| panic!("the plant never reported the fault\n{}", p.output()));
    let flagged = first(&gw_status, "GW_FaultySurfaces")
        .unwrap_or_else(|| panic!("the gateway never flagged the left aileron\n{}", g.output()));
    let dt = flagged.saturating_duration_since(injected);
    // status frames are 10 Hz: allow their 0.1 s period on top of the 1 s
    assert!(
        dt < Duration::from_millis(1100),
        "flagged {dt:?} after the plant reported the fault"
    );
    let _ = out;
}

fn capture_for_stuck() -> Vec<(Instant, Frame)> {
    capture(Duration::from_secs(4))
}

fn ip_link(state: &str) {
    let i = iface();
    let ok = ["ip", "/sbin/ip", "/usr/sbin/ip"].iter().any(|ip| {
        Command::new(ip)
            .args(["link", "set", "dev", &i, state])
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    });
    assert!(ok, "`ip link set dev {i} {state}` failed (needs root)");
}

#[test]
fn vcan_interface_down_and_up_is_survived() {
    let out = out_dir("ifdown");
    let mut p = plant(&[], false);
    let mut g = gateway(&out, &[]);
    std::thread::sleep(Duration::from_secs(5));
    ip_link("down");
    std::thread::sleep(Duration::from_secs(1));
    ip_link("up");
    std::thread::sleep(Duration::from_secs(5));
    let gateway_alive = g.child.try_wait().map(|s| s.is_none()).unwrap_or(false);
    let plant_alive = p.child.try_wait().map(|s| s.is_none()).unwrap_or(false);
    g.terminate();
    p.terminate();
    assert!(gateway_alive, "the gateway died:\n{}", g.output());
    assert!(plant_alive, "the plant died:\n{}", p.output());
    let gw = json(&out.join("gateway.json"));
    let sup = &gw["supervisor"];
    assert!(
        sup["failsafe_entries"].as_u64().unwrap_or(0) >= 1,
        "sensor loss while down: {sup}"
    );
    assert!(
        sup["recoveries"].as_u64().unwrap_or(0) >= 1,
        "recovery after up: {sup}\n{}",
        g.output()
    );
    let errs = &gw["bus_errors"];
    assert!(
        errs["io_errors"].as_u64().unwrap_or(0) + errs["reopened"].as_u64().unwrap_or(0) >= 1,
        "the socket noticed: {errs}"
    );
}

/// A whole mission while a flood of frames with a listened ID (IMU_RATES)
/// and a bad CRC hits the bus at `rate` frames/s. Such frames pass the
/// kernel's ID filter; they used to cost a full decode each, and the
/// receive loops had no per-cycle bound. Returns the frames sent and the
/// gateway's compute p99 (µs).
#[allow(clippy::expect_used)] // a test helper: a failed set-up fails the test
fn flood_mission(name: &str, rate: f64) -> (u64, f64) {
    let out = out_dir(name);
    let db = bench_database().expect("bench db");
    let imu = db.by_name("IMU_RATES").expect("IMU_RATES");
    let (mut junk, _) = imu
        .encode(&[0.0, 0.0, 0.0, 0.0, 0.0], 1, Crc8Variant::SaeJ1850)
        .expect("encode");
    junk.data[0] ^= 0xFF; // the CRC byte: every junk frame fails E2E
    let mut p = plant(&[], false);
    let mut g = gateway(&out, &[]);
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flooder = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let s = CanSocket::open(&iface()).expect("socket");
            let _ = s.set_nonblocking(true);
            let t0 = Instant::now();
            let mut n = 0u64;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let due = (t0.elapsed().as_secs_f64() * rate) as u64;
                while n < due && send_raw(&s, junk.id as u16, junk.payload()) {
                    n += 1;
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            (n, t0.elapsed().as_secs_f64())
        })
    };
    let code = g.wait(Duration::from_secs(260));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (sent, secs) = flooder.join().unwrap_or((0, 1.0));
    p.terminate();
    assert_eq!(code, Some(0), "{}\n{}", g.output(), p.output());
    let m = json(&out.join("metrics.json"));
    assert_eq!(m["completed"], true, "{m}");
    let gw = json(&out.join("gateway.json"));
    let crc = gw["rx"]["e2e"]["crc_error"].as_u64().unwrap_or(0);
    assert!(crc > 1000, "bad-CRC frames counted: {crc}");
    let p99 = gw["timing"]["compute"]["p99_us"]
        .as_f64()
        .unwrap_or(f64::NAN);
    eprintln!(
        "flood {name}: {sent} frames in {secs:.1} s ({:.0}/s), crc errors {crc}, compute p99 {p99} µs, budget hits {}",
        sent as f64 / secs,
        gw["rx"]["budget_exhausted"]
    );
    (sent, p99 / 1.0)
}

/// Compute p99 bounds (µs) under a flood: 2 ms natively; the QEMU/TCG guest
/// emulates the CPU, so 15 ms there.
fn flood_p99_bound() -> f64 {
    if std::env::var("VCAN_GUEST").is_ok() {
        15_000.0
    } else {
        2_000.0
    }
}

/// A flood at the physical limit of a 1 Mbit/s bus (≈ 8 000 frames/s).
#[test]
fn vcan_mission_completes_under_a_flood_at_the_bus_limit() {
    let (sent, p99) = flood_mission("flood8k", 8_000.0);
    assert!(sent > 100_000, "flood sent only {sent} frames");
    assert!(p99 < flood_p99_bound(), "compute p99 {p99} µs");
}

/// Five times that, which only a virtual bus can carry.
#[test]
fn vcan_mission_completes_under_a_flood_of_five_times_the_bus_limit() {
    let (sent, p99) = flood_mission("flood40k", 40_000.0);
    assert!(sent > 200_000, "flood sent only {sent} frames");
    assert!(p99 < flood_p99_bound(), "compute p99 {p99} µs");
}

/// The repository (profiles, missions, DBC files): `HIL_REPO` in the
/// guest, the source tree otherwise.
fn repo() -> PathBuf {
    std::env::var("HIL_REPO").map_or_else(
        |_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".."),
        PathBuf::from,
    )
}

fn example_profile() -> PathBuf {
    repo().join("profiles/example-airframe/profile.toml")
}

impl Proc {
    /// Waits until a line containing `needle` has been printed, or fails
    /// the test with what the process printed.
    fn expect_line(&mut self, needle: &str, limit: Duration) {
        assert!(
            self.wait_for_line(needle, limit),
            "no `{needle}` within {limit:?}:\n{}",
            self.output()
        );
    }

    /// Waits until a line containing `needle` has been printed.
    fn wait_for_line(&mut self, needle: &str, limit: Duration) -> bool {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if self.output().contains(needle) {
                return true;
            }
            if let Ok(Some(_)) = self.child.try_wait() {
                return self.output().contains(needle);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }
}

/// The command frames of `profile` (servos and ESC) in a capture.
#[allow(clippy::expect_used)] // a test helper: the example profile is DBC
fn command_frames(profile: &gateway::profile::Profile, frames: &[(Instant, Frame)]) -> usize {
    let d = profile.dbc().expect("a DBC profile");
    let ids: Vec<u32> = d
        .map
        .routes()
        .filter(|(c, _)| gateway::bus::codec::is_command(*c))
        .map(|(_, r)| d.db.messages[r.message].id)
        .collect();
    frames.iter().filter(|(_, f)| ids.contains(&f.id)).count()
}

/// Issues H and M: the example airframe (its own DBC: other IDs,
/// big-endian servo signals, a reversed servo, geodetic mission) flies a
/// whole mission over vcan as a HIL bench: its four servos are hardware,
/// `hil servos` standing in for them through the profile's calibration,
/// `hil plant` emulating the rest of the airframe. Nothing is commanded
/// until every servo answers and `arm` is typed; at the end the gateway
/// disarms (surfaces to trim, ESC to zero and disarmed). An actuator test
/// while it flies is refused (the ESC is armed). No healthy surface is
/// flagged, and J_traj (the plant's truth) is within 10 % of the
/// all-emulated flight's.
#[test]
fn vcan_example_airframe_flies_a_whole_mission_after_an_explicit_arm() {
    let out = out_dir("example");
    let truth = out_dir("example-truth");
    let profile_path = example_profile();
    let profile = gateway::profile::Profile::load(&profile_path).expect("example profile");
    let prof = profile_path.to_str().unwrap_or_default().to_string();
    let servos = "left_aileron,right_aileron,elevator,rudder";
    let t = truth.to_str().unwrap_or("/tmp").to_string();
    let mut p = plant(
        &["--profile", &prof, "--hardware", servos, "--out", &t],
        false,
    );
    let i = iface();
    let mut s = servos_of(&prof, servos);
    let o = out.to_str().unwrap_or("/tmp").to_string();
    let mut g = Proc::spawn(
        &[
            "gateway",
            "--can",
            &i,
            "--out",
            &o,
            "--profile",
            &prof,
            "--hardware",
            servos,
            "--adaptive",
            "--loiter-seconds",
            "5",
            "--max-time",
            "240",
        ],
        true,
    );
    assert!(
        g.wait_for_line("ready to arm", Duration::from_secs(20)),
        "never ready to arm:\n{}\nplant:\n{}",
        g.output(),
        p.output()
    );
    // Ready but not armed: no servo or ESC command on the bus.
    let quiet = capture(Duration::from_millis(600));
    assert!(quiet.len() > 100, "the plant's frames are on the bus");
    assert_eq!(
        command_frames(&profile, &quiet),
        0,
        "commands before arming:\n{}",
        g.output()
    );
    g.send_line("arm");
    assert!(
        g.wait_for_line("armed at", Duration::from_secs(5)),
        "{}",
        g.output()
    );
    let flying = capture(Duration::from_millis(300));
    assert!(
        command_frames(&profile, &flying) > 100,
        "commands once armed"
    );
    // An actuator test now is refused: the ESC reports armed.
    let mut t = Proc::spawn(&["actuator-test", "--can", &i, "--profile", &prof], false);
    let code = t.wait(Duration::from_secs(20));
    assert!(matches!(code, Some(c) if c != 0), "{}", t.output());
    assert!(t.output().contains("ESC reports armed"), "{}", t.output());
    let (fps, load) = bus_figures(&capture(Duration::from_secs(2)));
    let code = g.wait(Duration::from_secs(260));
    s.terminate();
    p.terminate();
    assert_eq!(
        code,
        Some(0),
        "gateway:\n{}\nplant:\n{}",
        g.output(),
        p.output()
    );
    let m = json(&out.join("metrics.json"));
    assert_eq!(m["completed"], true, "{m}");
    println!(
        "example airframe, HIL over vcan: {fps:.0} frames/s, worst-case load {:.1} % at 1 Mbit/s\n{}",
        100.0 * load,
        feedback_ages(&p.output())
    );
    let gw = json(&out.join("gateway.json"));
    assert_hil_within_ten_percent(&truth, &prof, "example airframe", &gw);
    let guest = std::env::var("VCAN_GUEST").is_ok();
    let traj_max = if guest { 30.0 } else { 6.0 };
    let j = m["J_traj"].as_f64().unwrap_or(f64::NAN);
    println!(
        "example airframe over vcan: J_traj {j:.2} m, J_phi {:.4} rad, output saturation {}",
        m["J_phi"], m["output_saturation"]
    );
    assert!(j < traj_max, "J_traj {j} m\n{}", g.output());
    assert!(
        m["output_saturation"]["cycles"].as_u64().unwrap_or(0) > 1000,
        "the output stage's counts reach metrics.json: {m}"
    );
    let disarm = gw["disarm"].as_str().unwrap_or_default();
    assert!(disarm.starts_with("disarmed"), "{gw}");
    assert_eq!(gw["supervisor"]["faulty"], 0, "{}", gw["supervisor"]);
    assert_last_commands_are_trim(&profile, &out);
}

/// Waits for the gateway `g` to end its mission, stops the stand-ins `s`
/// and the plant `p`, and checks the mission completed; returns the
/// plant's output and the gateway's `gateway.json` (in `out`).
fn finish_flight(
    g: &mut Proc,
    s: &mut Proc,
    p: &mut Proc,
    out: &std::path::Path,
) -> (String, serde_json::Value) {
    let code = g.wait(Duration::from_secs(260));
    s.terminate();
    p.terminate();
    let plant_out = p.output();
    assert_eq!(
        code,
        Some(0),
        "gateway:\n{}\nplant:\n{plant_out}",
        g.output()
    );
    let m = json(&out.join("metrics.json"));
    assert_eq!(m["completed"], true, "{m}");
    (plant_out, json(&out.join("gateway.json")))
}

/// `hil servos` standing in for `surfaces` of `profile`.
fn servos_of(profile: &str, surfaces: &str) -> Proc {
    let i = iface();
    Proc::spawn(
        &[
            "servos",
            "--can",
            &i,
            "--profile",
            profile,
            "--surfaces",
            surfaces,
        ],
        true,
    )
}

/// The last commands in a flight log: surfaces at trim, ESC off.
#[allow(clippy::expect_used)] // a test helper: a log that does not parse fails the test
fn assert_last_commands_are_trim(profile: &gateway::profile::Profile, out: &std::path::Path) {
    let text = std::fs::read_to_string(out.join("flight.candump")).unwrap_or_default();
    let frames = gateway::bus::candump::parse(&text, "flight.candump").expect("candump");
    let last = |c: dbc::Channel| {
        let d = profile.dbc().expect("a DBC profile");
        let r = d.map.route(c).expect("routed");
        let m = &d.db.messages[r.message];
        let f = frames
            .iter()
            .rev()
            .find(|f| f.frame.id == m.id)
            .unwrap_or_else(|| panic!("no {} in the log", m.name));
        let mut vals = vec![0.0; m.signals.len()];
        m.decode(f.frame.payload(), &mut vals).expect("decode");
        r.to_si(vals[r.signal])
    };
    assert_eq!(last(dbc::Channel::CmdEscArm), 0.0);
    assert_eq!(last(dbc::Channel::CmdThrottle), 0.0);
    for s in dbc::Surface::ALL {
        let trim = profile.calibration[s.index()].to_servo(0.0);
        let v = last(s.command());
        assert!(
            (v - trim).abs() < 0.1f64.to_radians(),
            "{s}: {v} vs trim {trim}"
        );
    }
}

/// Issue H: `hil actuator-test` against `hil plant` emulating an airframe
/// whose elevator servo is reversed (its feedback not): the elevator is
/// reported reversed, the aileron as following, each with live feedback
/// and a lag; the exit status says the check failed.
#[test]
fn vcan_actuator_test_reports_a_reversed_servo() {
    let out = out_dir("actuator-test");
    let example = example_profile();
    let dir = example
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap_or_default();
    let text = std::fs::read_to_string(&example).expect("example profile");
    let abs = |f: &str| dir.join(f).to_string_lossy().into_owned();
    let reversed = text
        .replace("\"airframe.dbc\"", &format!("{:?}", abs("airframe.dbc")))
        .replace("\"busmap.toml\"", &format!("{:?}", abs("busmap.toml")))
        .replace("\"mission.toml\"", &format!("{:?}", abs("mission.toml")))
        .replace(
            "[surfaces.elevator]\ndirection = 1\n",
            "[surfaces.elevator]\ndirection = -1\nfeedback_direction = 1\n",
        );
    assert!(reversed.contains("feedback_direction = 1"));
    let plant_profile = out.join("plant-reversed-elevator.toml");
    std::fs::write(&plant_profile, reversed).expect("write profile");
    let pp = plant_profile.to_str().unwrap_or_default().to_string();
    let mut p = plant(&["--profile", &pp], false);
    let i = iface();
    let report = out.join("actuator-test.json");
    let r = report.to_str().unwrap_or_default().to_string();
    let ex = example.to_str().unwrap_or_default().to_string();
    let mut t = Proc::spawn(
        &[
            "actuator-test",
            "--can",
            &i,
            "--profile",
            &ex,
            "--surface",
            "left_aileron",
            "--surface",
            "elevator",
            "--json",
            &r,
        ],
        false,
    );
    let code = t.wait(Duration::from_secs(60));
    p.terminate();
    println!("actuator test:\n{}", t.output());
    assert_eq!(code, Some(1), "{}\nplant:\n{}", t.output(), p.output());
    assert!(t.output().contains("check elevator"), "{}", t.output());
    let j = json(&report);
    let surfaces = j["surfaces"].as_array().cloned().unwrap_or_default();
    assert_eq!(surfaces.len(), 2, "{j}");
    for (s, want) in surfaces.iter().zip(["follows", "reversed"]) {
        assert_eq!(s["direction"], want, "{s}");
        assert!(s["feedback_live"].as_f64().unwrap_or(0.0) > 0.9, "{s}");
        let lag = s["lag_ms"].as_f64().unwrap_or(-1.0);
        assert!((0.0..300.0).contains(&lag), "lag {lag} ms: {s}");
        // 80 % of ±25° reached, within a degree
        let reached = s["reached_deg"].as_array().cloned().unwrap_or_default();
        let hi = reached
            .get(1)
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(0.0);
        let lo = reached
            .first()
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(0.0);
        let span = if want == "reversed" { -lo } else { hi };
        assert!((span - 20.0).abs() < 1.5, "range {lo}..{hi}: {s}");
    }
}

/// Issue H: SIGTERM disarms: the gateway's last commands put the surfaces
/// at trim and the ESC at zero and disarmed, and the exit says so.
#[test]
fn vcan_sigterm_disarms_before_the_gateway_stops() {
    let out = out_dir("disarm");
    let mut p = plant(&[], false);
    let mut g = gateway(&out, &[]);
    assert!(
        g.wait_for_line("armed at", Duration::from_secs(20)),
        "{}",
        g.output()
    );
    // fly a little: the catapult and the climb-out command real deflections
    let t0 = Instant::now();
    let flown = |out: &str| {
        out.lines().any(|l| {
            l.strip_prefix("t=")
                .and_then(|r| r.split('s').next())
                .and_then(|t| t.trim().parse::<f64>().ok())
                .is_some_and(|t| t >= 3.0)
        })
    };
    while !flown(&g.output()) && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(flown(&g.output()), "{}", g.output());
    let code = g.terminate();
    p.terminate();
    assert_eq!(code, Some(143), "{}", g.output());
    assert!(
        g.output().contains("disarmed: surfaces to trim"),
        "{}",
        g.output()
    );
    let profile = gateway::profile::Profile::bench().expect("bench");
    let text = std::fs::read_to_string(out.join("flight.candump")).unwrap_or_default();
    let frames = gateway::bus::candump::parse(&text, "flight.candump").expect("candump");
    let esc = profile
        .dbc()
        .expect("dbc")
        .db
        .by_name("ESC_CMD")
        .expect("ESC_CMD");
    let last = frames
        .iter()
        .rev()
        .find(|f| f.frame.id == esc.id)
        .expect("an ESC command");
    let mut vals = vec![0.0; esc.signals.len()];
    esc.decode(last.frame.payload(), &mut vals).expect("decode");
    let arm = esc.signal_index("ESC_Arm").expect("ESC_Arm");
    let thr = esc.signal_index("ESC_ThrottleCmd").expect("throttle");
    assert_eq!(
        (vals[arm], vals[thr]),
        (0.0, 0.0),
        "last ESC command {vals:?}"
    );
}

fn dronecan_profile() -> PathBuf {
    repo().join("profiles/dronecan-bench.toml")
}

/// Sends an extended frame (retrying briefly on a full vcan queue).
fn send_ext(s: &CanSocket, id: u32, data: &[u8]) -> bool {
    let Some(f) = socketcan::ExtendedId::new(id).and_then(|eid| CanFrame::new(eid, data)) else {
        return false;
    };
    for _ in 0..200 {
        if s.write_frame(&f).is_ok() {
            return true;
        }
        std::thread::sleep(Duration::from_micros(50));
    }
    false
}

/// The frames of one transfer from the sensor node (40), as the codec cuts it.
#[allow(clippy::expect_used)] // a constant, valid header
fn sensor_transfer<T: dronecan_codec::DsdlType>(v: &T, tid: u8) -> Vec<dronecan_codec::CanFrame> {
    let h = dronecan_codec::TransferHeader::message(12, T::ID, 40).expect("header");
    let mut w = dronecan_codec::BitWriter::new();
    let mut out = Vec::new();
    dronecan_codec::send(v, &h, tid, &mut w, |f| out.push(f));
    out
}

#[test]
fn vcan_dronecan_mission_completes_with_bad_transfers_counted() {
    let out = out_dir("dronecan");
    let prof = dronecan_profile().to_str().unwrap_or_default().to_string();
    let mut p = plant(&["--profile", &prof], false);
    let mut g = gateway(&out, &["--profile", &prof, "--adaptive"]);
    assert!(
        g.wait_for_line("armed at", Duration::from_secs(20)),
        "never armed:\n{}\nplant:\n{}",
        g.output(),
        p.output()
    );
    // On the wire: extended IDs only, ArrayCommand from the gateway (node 10).
    let frames = capture(Duration::from_millis(400));
    assert!(
        frames.iter().all(|(_, f)| f.extended),
        "DroneCAN frames only"
    );
    let cmds = frames
        .iter()
        .filter(|(_, f)| f.id & 0x00FF_FF7F == (1010 << 8) | 10)
        .count();
    assert!(cmds > 100, "ArrayCommand frames from node 10: {cmds}");
    // Bad transfers from the sensor node while the aircraft flies: a
    // corrupted CRC, a wrong toggle bit, a repeated transfer ID.
    let s = CanSocket::open(&iface()).expect("socket");
    let solution = dronecan_codec::dsdl::ahrs::Solution {
        orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        ..Default::default()
    };
    for k in 0..10u8 {
        let mut bad_crc = sensor_transfer(&solution, 2 * k);
        bad_crc[0].data[0] ^= 0xFF;
        let mut bad_toggle = sensor_transfer(&solution, 2 * k + 1);
        let last = usize::from(bad_toggle[1].len) - 1;
        bad_toggle[1].data[last] ^= 0x20;
        for f in bad_crc.iter().chain(&bad_toggle) {
            send_ext(&s, f.id, f.payload());
        }
        let tas = dronecan_codec::dsdl::air_data::TrueAirspeed {
            true_airspeed: 25.0,
            true_airspeed_variance: 0.0,
        };
        let once = sensor_transfer(&tas, 7 + k);
        for _ in 0..2 {
            send_ext(&s, once[0].id, once[0].payload());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let code = g.wait(Duration::from_secs(260));
    p.terminate();
    assert_eq!(
        code,
        Some(0),
        "gateway:\n{}\nplant:\n{}",
        g.output(),
        p.output()
    );
    let m = json(&out.join("metrics.json"));
    assert_eq!(m["completed"], true, "{m}");
    let j = m["J_traj"].as_f64().unwrap_or(f64::NAN);
    println!(
        "DroneCAN over vcan (adaptive): J_traj {j:.3} m, J_phi {:.4} rad, J_theta {:.4} rad",
        m["J_phi"].as_f64().unwrap_or(f64::NAN),
        m["J_theta"].as_f64().unwrap_or(f64::NAN)
    );
    let traj_max = if std::env::var("VCAN_GUEST").is_ok() {
        30.0
    } else {
        6.0
    };
    assert!(j < traj_max, "J_traj {j} m\n{}", g.output());
    let gw = json(&out.join("gateway.json"));
    let c = &gw["dronecan"]["counters"]["rx"];
    println!("DroneCAN receive counters: {c}");
    assert!(c["crc_errors"].as_u64().unwrap_or(0) >= 1, "{c}");
    assert!(c["toggle_errors"].as_u64().unwrap_or(0) >= 1, "{c}");
    assert!(c["repeated_transfer_id"].as_u64().unwrap_or(0) >= 1, "{c}");
    assert!(c["transfers"].as_u64().unwrap_or(0) > 10_000, "{c}");
    // The node table: the gateway heard every emulated node and its name.
    let nodes = gw["dronecan"]["nodes"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let ids: Vec<u64> = nodes.iter().filter_map(|n| n["id"].as_u64()).collect();
    for id in [20, 21, 30, 40] {
        assert!(ids.contains(&id), "node {id} missing from {nodes:?}");
    }
    assert!(
        nodes.iter().any(|n| n["name"] == "org.hil.plant.sensors"),
        "GetNodeInfo answered: {nodes:?}"
    );
    assert_eq!(gw["supervisor"]["faulty"], 0, "{}", gw["supervisor"]);
}

#[test]
fn vcan_dronecan_servo_node_without_heartbeat_is_flagged() {
    let out = out_dir("dronecan-heartbeat");
    let prof = dronecan_profile().to_str().unwrap_or_default().to_string();
    let mut p = plant(&["--profile", &prof], true);
    let mut g = gateway(&out, &["--profile", &prof]);
    assert!(
        g.wait_for_line("armed at", Duration::from_secs(20)),
        "never armed:\n{}\nplant:\n{}",
        g.output(),
        p.output()
    );
    // node 21 carries the elevator and the rudder
    p.send_line("heartbeat 21 off");
    assert!(
        p.wait_for_line("node 21 heartbeat off", Duration::from_secs(5)),
        "{}",
        p.output()
    );
    // offline after 3 s without NodeStatus; give it 6
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(6) {
        std::thread::sleep(Duration::from_millis(200));
    }
    g.terminate();
    p.terminate();
    let gw = json(&out.join("gateway.json"));
    let faulty = gw["supervisor"]["faulty"].as_u64().unwrap_or(0);
    assert_eq!(
        faulty, 0b1100,
        "elevator and rudder flagged: {}",
        gw["supervisor"]
    );
    let nodes = gw["dronecan"]["nodes"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let n21 = nodes.iter().find(|n| n["id"] == 21).expect("node 21 heard");
    let n20 = nodes.iter().find(|n| n["id"] == 20).expect("node 20 heard");
    assert!(
        n20["last_seen"].as_f64().unwrap_or(0.0) - n21["last_seen"].as_f64().unwrap_or(0.0) > 3.0,
        "{nodes:?}"
    );
}

fn hil_bench_profile() -> PathBuf {
    repo().join("profiles/hil-bench.toml")
}

/// Every value of `channel` in `frames` (decoded through `profile`).
fn values(
    profile: &gateway::profile::Profile,
    frames: &[(Instant, Frame)],
    channel: dbc::Channel,
) -> Vec<f64> {
    let Ok(d) = profile.dbc() else {
        return Vec::new();
    };
    let Some(r) = d.map.route(channel) else {
        return Vec::new();
    };
    let m = &d.db.messages[r.message];
    frames
        .iter()
        .filter(|(_, f)| f.id == m.id)
        .filter_map(|(_, f)| {
            let mut v = vec![0.0; m.signals.len()];
            m.decode(f.payload(), &mut v).ok()?;
            Some(r.to_si(v[r.signal]))
        })
        .collect()
}

/// Every ESC command in `frames` holds the real ESC: zero throttle,
/// disarmed (and there were commands: the gateway is flying).
fn assert_esc_frames_held(profile: &gateway::profile::Profile, frames: &[(Instant, Frame)]) {
    for (c, what) in [
        (dbc::Channel::CmdThrottle, "throttle"),
        (dbc::Channel::CmdEscArm, "arm"),
    ] {
        let v = values(profile, frames, c);
        // 250 Hz: 150 in the shortest window, fewer on a starved host
        assert!(v.len() > 50, "{} ESC {what} commands", v.len());
        assert!(v.iter().all(|x| *x == 0.0), "the real ESC's {what}: {v:?}");
    }
}

/// Issue M: hardware in the loop, three processes. `hil plant --hardware
/// all` emulates no servo and no ESC; `hil servos` stands in for the
/// vendor's servos (its own dynamics); the gateway holds the real ESC at
/// zero, disarmed, while the simulated motor flies on GW_SETPOINTS'
/// throttle. A servo stuck on the "hardware" at 40 s of sim time (typed
/// into `hil servos`) is flagged within a second, the adaptive mission
/// completes, and its J_traj (the plant's truth) is below the nominal
/// autopilot's in the same set-up: the same stand-ins, the aileron stuck
/// at the same sim time, the launch on the same tick (lockstep).
#[test]
fn vcan_hil_bench_flies_on_hil_servos_and_a_stuck_servo_is_flagged() {
    let out = out_dir("hil");
    let truth = out_dir("hil-truth");
    let path = hil_bench_profile();
    let prof = path.to_str().unwrap_or_default().to_string();
    let profile = gateway::profile::Profile::load(&path).expect("hil-bench profile");
    let i = iface();
    let o = out.to_str().unwrap_or("/tmp").to_string();
    let t = truth.to_str().unwrap_or("/tmp").to_string();
    let mut p = plant(
        &["--profile", &prof, "--hardware", "all", "--out", &t],
        false,
    );
    let mut s = Proc::spawn(&["servos", "--can", &i, "--profile", &prof], true);
    let mut g = Proc::spawn(
        &[
            "gateway",
            "--can",
            &i,
            "--out",
            &o,
            "--profile",
            &prof,
            "--hardware",
            "all",
            "--adaptive",
            "--loiter-seconds",
            "5",
            "--max-time",
            "240",
        ],
        true,
    );
    assert!(
        g.wait_for_line("ready to arm", Duration::from_secs(20)),
        "never ready to arm:\n{}\nplant:\n{}\nservos:\n{}",
        g.output(),
        p.output(),
        s.output()
    );
    g.send_line("arm");
    assert!(
        g.wait_for_line("armed at", Duration::from_secs(5)),
        "{}",
        g.output()
    );
    assert_esc_held(&profile);
    // 40 s of sim time into the flight: the left aileron's servo sticks at 10°
    wait_for_sim_time(39.8, &p);
    let listener = std::thread::spawn(capture_for_stuck);
    std::thread::sleep(Duration::from_millis(300));
    let typed = Instant::now();
    s.send_line("stuck left_aileron 10");
    let frames = listener.join().unwrap_or_default();
    let stuck_at = sim_time_after(&frames, typed);
    assert_esc_frames_held(&profile, &frames);
    let flagged = first_flagged(&frames, 0b0001)
        .unwrap_or_else(|| panic!("never flagged:\n{}\nservos:\n{}", g.output(), s.output()));
    let dt = flagged.saturating_duration_since(typed);
    let code = g.wait(Duration::from_secs(260));
    s.terminate();
    p.terminate();
    let plant_out = p.output();
    println!(
        "HIL over vcan: stuck left aileron flagged {dt:?} after typing\n{}",
        plant_out
            .lines()
            .filter(|l| l.contains("hardware"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    assert!(
        dt < Duration::from_millis(1000),
        "flagged {dt:?} after the servo stuck"
    );
    assert_eq!(
        code,
        Some(0),
        "gateway:\n{}\nplant:\n{plant_out}",
        g.output()
    );
    let m = json(&out.join("metrics.json"));
    assert_eq!(m["completed"], true, "{m}");
    println!(
        "HIL over vcan: J_traj {:.2} m, J_phi {:.4} rad (the gateway's estimate)",
        m["J_traj"].as_f64().unwrap_or(f64::NAN),
        m["J_phi"].as_f64().unwrap_or(f64::NAN)
    );
    let gw = json(&out.join("gateway.json"));
    assert_eq!(
        gw["supervisor"]["faulty"], 1,
        "only the stuck aileron: {gw}"
    );
    // the plant reports each hardware servo's feedback age
    for surface in ["left_aileron", "right_aileron", "elevator", "rudder"] {
        assert!(
            plant_out.contains(&format!("hardware {surface}: feedback age p50")),
            "{plant_out}"
        );
    }
    assert_adaptive_beats_nominal_in_the_same_setup(&truth, &prof, stuck_at);
}

/// Waits until the plant's sim time (PLANT_STATUS) reaches `t` (s).
fn wait_for_sim_time(t: f64, plant: &Proc) {
    let t0 = Instant::now();
    while plant_sim_time(&capture(Duration::from_millis(250))) < t {
        assert!(
            t0.elapsed() < Duration::from_secs(90),
            "the plant's sim time never reached {t} s:\n{}",
            plant.output()
        );
    }
}

/// The left aileron stuck at 10° from `stuck_at` (s) on a HIL bench: the
/// adaptive autopilot, judged from the plant's truth, tracks the path
/// better than the nominal in the same set-up (lockstep, the stand-ins
/// stuck at the sim time it was typed, the launch on the same tick). On
/// this short mission the cross-track error says it: J_traj is mostly its
/// along-track part at the window's start (issue R), alike for both
/// autopilots (measured 0.1 to 1 % apart, less than real time and lockstep
/// differ), while J_xtrack is 10 to 15 % apart.
fn assert_adaptive_beats_nominal_in_the_same_setup(
    truth: &std::path::Path,
    prof: &str,
    stuck_at: f64,
) {
    let event = format!("{stuck_at:.2}:stuck left_aileron 10");
    let rt = &json(&truth.join("metrics.json"))["metrics"];
    let nominal = lockstep_of(truth, prof, "all", false, &[&event]);
    let adaptive = lockstep_of(truth, prof, "all", true, &[&event]);
    let j = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    println!(
        "HIL over vcan, left aileron stuck at 10° from {stuck_at:.2} s, adaptive, the plant's truth: J_xtrack {:.3} m, J_traj {:.3} m; the same set-up in lockstep: adaptive {:.3} / {:.3} m, nominal {:.3} / {:.3} m",
        j(rt, "J_xtrack"),
        j(rt, "J_traj"),
        j(&adaptive, "J_xtrack"),
        j(&adaptive, "J_traj"),
        j(&nominal, "J_xtrack"),
        j(&nominal, "J_traj")
    );
    let (a, n) = (j(rt, "J_xtrack"), j(&nominal, "J_xtrack"));
    assert!(a < n, "J_xtrack adaptive {a} m, nominal {n} m");
}

/// The plant's sim time (PLANT_STATUS) in the first status frame after
/// `at` (s), NaN without one.
#[allow(clippy::expect_used)] // a test helper: the bench DBC must load
fn sim_time_after(frames: &[(Instant, Frame)], at: Instant) -> f64 {
    let db = bench_database().expect("bench db");
    let ps = db.by_name("PLANT_STATUS").expect("PLANT_STATUS");
    let i = ps.signal_index("PS_SimTime").expect("PS_SimTime");
    frames
        .iter()
        .filter(|(t, f)| *t >= at && f.id == ps.id)
        .find_map(|(_, f)| {
            let mut v = vec![0.0; ps.signals.len()];
            ps.decode(f.payload(), &mut v).ok().map(|()| v[i])
        })
        .unwrap_or(f64::NAN)
}

/// Issue M: a hardware servo that stops answering (`silent elevator`):
/// the plant says so at once and holds it, the gateway flags it, and when
/// it answers again (`resume elevator`) the plant says that too.
#[test]
fn vcan_hil_silent_servo_is_reported_flagged_and_noticed_when_it_resumes() {
    let out = out_dir("hil-silent");
    let path = hil_bench_profile();
    let prof = path.to_str().unwrap_or_default().to_string();
    let i = iface();
    let o = out.to_str().unwrap_or("/tmp").to_string();
    let mut p = plant(&["--profile", &prof], false);
    let mut s = Proc::spawn(&["servos", "--can", &i, "--profile", &prof], true);
    let mut g = Proc::spawn(
        &[
            "gateway",
            "--can",
            &i,
            "--out",
            &o,
            "--profile",
            &prof,
            "--max-time",
            "60",
        ],
        true,
    );
    g.expect_line("ready to arm", Duration::from_secs(20));
    g.send_line("arm");
    g.expect_line("armed at", Duration::from_secs(5));
    std::thread::sleep(Duration::from_secs(6));
    // the aircraft flies: the simulated motor got the gateway's arming and
    // throttle although the ESC is not among the hardware
    let sim = plant_sim_time(&capture(Duration::from_millis(300)));
    assert!(sim > 3.0, "plant sim time {sim} s 6 s after arming");
    s.send_line("silent elevator");
    p.expect_line("hardware elevator is silent", Duration::from_secs(1));
    std::thread::sleep(Duration::from_secs(1));
    s.send_line("resume elevator");
    p.expect_line("hardware elevator answers again", Duration::from_secs(1));
    std::thread::sleep(Duration::from_millis(500));
    g.terminate();
    s.terminate();
    p.terminate();
    let gw = json(&out.join("gateway.json"));
    assert_eq!(gw["supervisor"]["faulty"], 0b0100, "the elevator: {gw}");
    // the elevator's silence of a second, as the plant reported it (a
    // starved guest may add short ones of its own)
    let plant_out = p.output();
    let back = plant_out
        .lines()
        .filter_map(|l| {
            l.strip_prefix("plant: hardware elevator answers again after ")?
                .strip_suffix(" s of silence")?
                .parse::<f64>()
                .ok()
        })
        .fold(0.0f64, f64::max);
    assert!((0.9..3.0).contains(&back), "{plant_out}");
}

/// HIL with a hardware ESC: the real ESC is held at zero and disarmed,
/// while the simulation gets the autopilot's throttle (full on the
/// catapult and in the climb) in GW_SETPOINTS.
#[allow(clippy::expect_used)] // a test helper: the bench DBC must load
fn assert_esc_held(profile: &gateway::profile::Profile) {
    let flying = capture(Duration::from_millis(600));
    let db = bench_database().expect("bench db");
    let gws = db.by_name("GW_SETPOINTS").expect("GW_SETPOINTS");
    let thr_i = gws.signal_index("GWS_Throttle").expect("GWS_Throttle");
    let sim_throttle = flying
        .iter()
        .filter(|(_, f)| f.id == gws.id)
        .filter_map(|(_, f)| {
            let mut v = vec![0.0; gws.signals.len()];
            gws.decode(f.payload(), &mut v).ok().map(|()| v[thr_i])
        })
        .fold(0.0f64, f64::max);
    assert!(
        sim_throttle > 0.3,
        "the simulated motor's throttle {sim_throttle}"
    );
    assert_esc_frames_held(profile, &flying);
}

/// When GW_STATUS first flags a surface of `mask`.
#[allow(clippy::expect_used)] // a test helper: the bench DBC must load
fn first_flagged(frames: &[(Instant, Frame)], mask: u32) -> Option<Instant> {
    let db = bench_database().expect("bench db");
    let gw = db.by_name("GW_STATUS").expect("GW_STATUS");
    let fi = gw.signal_index("GW_FaultySurfaces").expect("signal");
    frames.iter().find_map(|(t, f)| {
        if f.id != gw.id {
            return None;
        }
        let mut v = vec![0.0; gw.signals.len()];
        gw.decode(f.payload(), &mut v).ok()?;
        (v[fi] as u32 & mask != 0).then_some(*t)
    })
}

/// The plant's latest sim time in `frames` (PLANT_STATUS), 0 without one.
#[allow(clippy::expect_used)] // a test helper: the bench DBC must load
fn plant_sim_time(frames: &[(Instant, Frame)]) -> f64 {
    let db = bench_database().expect("bench db");
    let ps = db.by_name("PLANT_STATUS").expect("PLANT_STATUS");
    let i = ps.signal_index("PS_SimTime").expect("PS_SimTime");
    frames
        .iter()
        .rev()
        .find(|(_, f)| f.id == ps.id)
        .and_then(|(_, f)| {
            let mut v = vec![0.0; ps.signals.len()];
            ps.decode(f.payload(), &mut v).ok().map(|()| v[i])
        })
        .unwrap_or(0.0)
}

/// The flight judged from the plant's truth (`hil plant --out`), as
/// lockstep judges (issue R): lockstep flies this seed to J_traj 0.92 m.
fn assert_truth_judged(truth: &std::path::Path, traj_max: f64) {
    let t = json(&truth.join("metrics.json"));
    let tm = &t["metrics"];
    let tj = tm["J_traj"].as_f64().unwrap_or(f64::NAN);
    println!(
        "bench DBC over vcan, judged from the plant's truth: J_traj {tj:.3} m, J_phi {:.4} rad, J_theta {:.4} rad over {} setpoint frames; {} truth rows",
        tm["J_phi"].as_f64().unwrap_or(f64::NAN),
        tm["J_theta"].as_f64().unwrap_or(f64::NAN),
        tm["window_samples"],
        t["truth_rows"]
    );
    let ca = &t["command_age"];
    println!(
        "the plant's command age (kernel receive stamps): p50 {} p99 {} max {} µs over {} physics cycles",
        ca["p50_us"], ca["p99_us"], ca["max_us"], ca["n"]
    );
    assert!(ca["n"].as_u64().unwrap_or(0) > 10_000, "{t}");
    assert!(tj.is_finite() && tj < traj_max, "truth J_traj {tj}: {t}");
    assert!(tm["window_samples"].as_u64().unwrap_or(0) > 500, "{t}");
    let rows = std::fs::read_to_string(truth.join("timeseries.csv"))
        .map(|s| s.lines().count())
        .unwrap_or(0);
    assert!(rows > 2000, "{rows} rows of truth");
}

/// The all-emulated flight of a HIL bench's real-time flight: lockstep
/// (`hil fly --hardware none`, or the stand-ins with `hardware` and
/// `events`), the same seed and mission, the launch on the tick the
/// plant reported in `truth` (issue R: lockstep so launched agrees with
/// real time within 2 %; the launch's phase alone moves J_traj by 30 %).
/// Returns its metrics.json.
fn lockstep_of(
    truth: &std::path::Path,
    profile: &str,
    hardware: &str,
    adaptive: bool,
    events: &[&str],
) -> serde_json::Value {
    let rt = json(&truth.join("metrics.json"));
    let launch = rt["launch_tick"]
        .as_u64()
        .unwrap_or_else(|| panic!("no launch tick from the plant: {rt}"))
        .to_string();
    let out = out_dir(&format!(
        "lockstep-{}-{hardware}-{adaptive}-{}",
        std::path::Path::new(profile)
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("profile"),
        events.len()
    ));
    let mut a = vec![
        "fly",
        "--profile",
        profile,
        "--hardware",
        hardware,
        "--loiter-seconds",
        "5",
        "--no-plots",
        "--record-hz",
        "1",
        "--launch-tick",
        &launch,
        "--out",
        out.to_str().unwrap_or("/tmp"),
    ];
    if adaptive {
        a.push("--adaptive");
    }
    for e in events {
        a.extend(["--servo-event", e]);
    }
    let mut f = Proc::spawn(&a, false);
    let code = f.wait(Duration::from_secs(300));
    assert_eq!(code, Some(0), "hil fly {a:?}: {}", f.output());
    json(&out.join("metrics.json"))
}

/// A HIL bench's real-time flight, judged from the plant's truth, against
/// the all-emulated flight in lockstep launched on the same tick: J_traj
/// within 10 % (the bound). Returns (real time, all-emulated)
/// J_traj.
fn assert_hil_within_ten_percent(
    truth: &std::path::Path,
    profile: &str,
    what: &str,
    gw: &serde_json::Value,
) -> (f64, f64) {
    let rt = json(&truth.join("metrics.json"));
    let (sup, timing) = (&gw["supervisor"], &gw["timing"]);
    println!(
        "{what}: the gateway's failsafe entries {}, loop overruns {}, compute p99 {} µs, interval max {} µs; plant command age {}",
        sup["failsafe_entries"],
        timing["overruns"],
        timing["compute"]["p99_us"],
        timing["interval"]["max_us"],
        rt["command_age"]
    );
    let ls = lockstep_of(truth, profile, "none", true, &[]);
    let get = |v: &serde_json::Value, j: &str| v[j].as_f64().unwrap_or(f64::NAN);
    let (r, l) = (get(&rt["metrics"], "J_traj"), get(&ls, "J_traj"));
    println!(
        "{what}: HIL over vcan J_traj {r:.3} m, J_xtrack {:.3} m, J_phi {:.4} rad (the plant's truth, launch tick {}); all-emulated (lockstep, same launch) J_traj {l:.3} m, J_xtrack {:.3} m, J_phi {:.4} rad: {:+.1} %",
        get(&rt["metrics"], "J_xtrack"),
        get(&rt["metrics"], "J_phi"),
        rt["launch_tick"],
        get(&ls, "J_xtrack"),
        get(&ls, "J_phi"),
        100.0 * (r / l - 1.0)
    );
    assert!(
        (r / l - 1.0).abs() <= 0.10,
        "{what}: HIL J_traj {r} against all-emulated {l}"
    );
    (r, l)
}

/// Frames per second and worst-case load (at 1 Mbit/s, every frame
/// bit-stuffed) of a capture.
fn bus_figures(frames: &[(Instant, Frame)]) -> (f64, f64) {
    let (Some(a), Some(b)) = (frames.first(), frames.last()) else {
        return (0.0, 0.0);
    };
    let secs = b.0.duration_since(a.0).as_secs_f64().max(1e-3);
    let bits: u64 = frames
        .iter()
        .map(|(_, f)| u64::from(dbc::busload::worst_case_bits(f.payload().len(), f.extended)))
        .sum();
    (frames.len() as f64 / secs, bits as f64 / secs / 1e6)
}

/// The plant's feedback-age lines (`hil plant` prints one per hardware
/// servo at the end).
fn feedback_ages(plant_out: &str) -> String {
    plant_out
        .lines()
        .filter(|l| l.contains("feedback age"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Issue M: the bench DBC as a HIL bench, three processes (`hil plant`
/// with the profile's four hardware servos, `hil servos` standing in for
/// them, `hil gateway`): the adaptive mission completes and lands with no
/// healthy surface flagged, and its J_traj, judged from the plant's
/// truth, is within 10 % of the all-emulated flight's.
#[test]
fn vcan_hil_bench_flies_within_ten_percent_of_the_all_emulated_flight() {
    let out = out_dir("hil-healthy");
    let truth = out_dir("hil-healthy-truth");
    let prof = hil_bench_profile().to_str().unwrap_or_default().to_string();
    let i = iface();
    let t = truth.to_str().unwrap_or("/tmp").to_string();
    let mut p = plant(&["--profile", &prof, "--out", &t], false);
    let mut s = Proc::spawn(&["servos", "--can", &i, "--profile", &prof], true);
    let o = out.to_str().unwrap_or("/tmp").to_string();
    let mut g = Proc::spawn(
        &[
            "gateway",
            "--can",
            &i,
            "--out",
            &o,
            "--profile",
            &prof,
            "--adaptive",
            "--loiter-seconds",
            "5",
            "--max-time",
            "240",
        ],
        true,
    );
    g.expect_line("ready to arm", Duration::from_secs(20));
    g.send_line("arm");
    g.expect_line("armed at", Duration::from_secs(5));
    let (fps, load) = bus_figures(&capture(Duration::from_secs(2)));
    let (plant_out, gw) = finish_flight(&mut g, &mut s, &mut p, &out);
    assert_eq!(gw["supervisor"]["faulty"], 0, "{}", gw["supervisor"]);
    println!(
        "bench DBC, HIL over vcan: {fps:.0} frames/s, worst-case load {:.1} % at 1 Mbit/s\n{}",
        100.0 * load,
        feedback_ages(&plant_out)
    );
    assert_hil_within_ten_percent(&truth, &prof, "bench DBC", &gw);
}

/// The DroneCAN HIL profile.
fn dronecan_hil_profile() -> PathBuf {
    repo().join("profiles/dronecan-hil-bench.toml")
}

/// The ESC commands (`esc.RawCommand`, raw) and the simulated throttle
/// entries (`ArrayCommand` entries of actuator ID 255) of a DroneCAN
/// capture.
fn dronecan_throttles(frames: &[(Instant, Frame)]) -> (Vec<i16>, Vec<f32>) {
    use dronecan_codec::dsdl::{actuator, esc};
    use dronecan_codec::{CanFrame as DcFrame, DsdlType, Reassembler};
    let mut r = Reassembler::new();
    let (mut raw, mut sim) = (Vec::new(), Vec::new());
    for (k, (_, f)) in frames.iter().enumerate() {
        let c = DcFrame::new(f.id, f.payload());
        let sig = |h: &dronecan_codec::TransferHeader| match h.data_type_id {
            esc::RawCommand::ID => Some(esc::RawCommand::SIGNATURE),
            actuator::ArrayCommand::ID => Some(actuator::ArrayCommand::SIGNATURE),
            _ => None,
        };
        let Some(t) = r.push(&c, f.extended, k as f64 * 1e-4, sig) else {
            continue;
        };
        match t.header.data_type_id {
            esc::RawCommand::ID => {
                if let Ok(v) = esc::RawCommand::decode(t.payload) {
                    raw.extend(v.cmd.as_slice().iter().copied());
                }
            }
            _ => {
                if let Ok(v) = actuator::ArrayCommand::decode(t.payload) {
                    sim.extend(
                        v.commands
                            .as_slice()
                            .iter()
                            .filter(|c| c.actuator_id == 255)
                            .map(|c| c.command_value),
                    );
                }
            }
        }
    }
    (raw, sim)
}

/// Starts `hil plant --out TRUTH`, `hil servos --surfaces SERVOS` and
/// `hil gateway --adaptive` on the DroneCAN HIL `profile`, and arms once
/// the gateway is ready (the servo check first).
fn dronecan_hil_bench(
    profile: &str,
    servos: &str,
    out: &std::path::Path,
    truth: &std::path::Path,
    max_time: &str,
) -> (Proc, Proc, Proc) {
    let i = iface();
    let t = truth.to_str().unwrap_or("/tmp").to_string();
    let p = plant(&["--profile", profile, "--out", &t], false);
    let s = Proc::spawn(
        &[
            "servos",
            "--can",
            &i,
            "--profile",
            profile,
            "--surfaces",
            servos,
        ],
        true,
    );
    let o = out.to_str().unwrap_or("/tmp").to_string();
    let mut g = Proc::spawn(
        &[
            "gateway",
            "--can",
            &i,
            "--out",
            &o,
            "--profile",
            profile,
            "--adaptive",
            "--loiter-seconds",
            "5",
            "--max-time",
            max_time,
        ],
        true,
    );
    assert!(
        g.wait_for_line("ready to arm", Duration::from_secs(30)),
        "never ready to arm:\n{}\nplant:\n{}\nservos:\n{}",
        g.output(),
        p.output(),
        s.output()
    );
    g.send_line("arm");
    (p, s, g)
}

/// The name each DroneCAN node gave the gateway (GetNodeInfo).
fn node_name(gw: &serde_json::Value, id: u64) -> String {
    gw["dronecan"]["nodes"]
        .as_array()
        .and_then(|v| v.iter().find(|n| n["id"] == id))
        .map(|n| n["name"].as_str().unwrap_or_default().to_string())
        .unwrap_or_default()
}

/// Issue M on DroneCAN: the DroneCAN bench as a HIL bench, three
/// processes, `hil servos` as the servo nodes 20 and 21. The plant answers
/// for neither node; the gateway holds the real ESC at a RawCommand of 0
/// while the simulated motor flies on the throttle entry; the adaptive
/// mission completes with no healthy surface flagged, its J_traj (the
/// plant's truth, at the gateway's debug.KeyValue setpoints) within 10 %
/// of the all-emulated flight's.
#[test]
fn vcan_dronecan_hil_flies_on_hil_servos_within_ten_percent() {
    let out = out_dir("dronecan-hil");
    let truth = out_dir("dronecan-hil-truth");
    let prof = dronecan_hil_profile()
        .to_str()
        .unwrap_or_default()
        .to_string();
    let (mut p, mut s, mut g) = dronecan_hil_bench(&prof, "all", &out, &truth, "240");
    assert!(
        g.wait_for_line("armed at", Duration::from_secs(15)),
        "not armed:\n{}\nservos:\n{}",
        g.output(),
        s.output()
    );
    // the climb: the simulated motor at full throttle, the real ESC held
    std::thread::sleep(Duration::from_secs(2));
    let flying = capture(Duration::from_secs(2));
    let (fps, load) = bus_figures(&flying);
    let (raw, sim) = dronecan_throttles(&flying);
    assert!(raw.len() > 20, "{} ESC commands", raw.len());
    assert!(
        raw.iter().all(|r| *r == 0),
        "the real ESC's RawCommand: {raw:?}"
    );
    assert!(
        sim.iter().any(|v| *v > 0.3),
        "the simulated throttle entries: {sim:?}"
    );
    let (plant_out, gw) = finish_flight(&mut g, &mut s, &mut p, &out);
    println!(
        "DroneCAN, HIL over vcan: {fps:.0} frames/s, worst-case load {:.1} % at 1 Mbit/s; servo check {}\n{}",
        100.0 * load,
        gw["supervisor"]["servo_check"],
        feedback_ages(&plant_out)
    );
    // the servo nodes answered for themselves, not the plant
    assert_eq!(node_name(&gw, 20), "org.hil.servos.node020", "{gw}");
    assert_eq!(node_name(&gw, 21), "org.hil.servos.node021", "{gw}");
    assert_eq!(gw["supervisor"]["faulty"], 0, "{}", gw["supervisor"]);
    assert_hil_within_ten_percent(&truth, &prof, "DroneCAN bench", &gw);
}

/// Issue M, interop: a servo node built on pydronecan, a DroneCAN
/// implementation that is not ours (tests/interop/dronecan_servo.py),
/// flies the rudder of the DroneCAN HIL bench (moved to a node of its own,
/// 22); `hil servos` is the other servos. The servo check at `arm` judges
/// the pydronecan servo from its own actuator.Status, the plant flies on
/// its reports, the gateway names it from its GetNodeInfo. Python under
/// the guest's emulated CPU decodes only a few dozen transfers a second
/// and answers up to about 0.5 s late; at a real-time priority it starved
/// the kernel's delivery of every node's frames (the whole bench's J_phi
/// doubled), so it runs at normal priority, and the flight is cut short:
/// flight quality with such a servo is not this test's.
#[test]
fn vcan_dronecan_hil_a_pydronecan_servo_node_flies_the_rudder() {
    let python = std::env::var("HIL_PYTHON").unwrap_or_else(|_| {
        panic!("set HIL_PYTHON to a Python with pydronecan (`dronecan`) installed: ./test.sh does")
    });
    let out = out_dir("dronecan-pydronecan");
    let truth = out_dir("dronecan-pydronecan-truth");
    // the DroneCAN HIL bench, its rudder moved to node 22
    let text = std::fs::read_to_string(dronecan_hil_profile()).expect("the profile");
    let mission = repo().join("missions/paper.toml");
    let text = text
        .replace(
            "rudder = { node_id = 21, actuator_id = 4 }",
            "rudder = { node_id = 22, actuator_id = 4 }",
        )
        .replace(
            "mission = \"../missions/paper.toml\"",
            &format!("mission = {:?}", mission.to_str().unwrap_or_default()),
        );
    assert!(
        text.contains("node_id = 22"),
        "the profile's rudder line moved"
    );
    let path = out.join("dronecan-hil-rudder22.toml");
    std::fs::write(&path, text).expect("write the profile");
    let prof = path.to_str().unwrap_or_default().to_string();
    let script = repo().join("tests/interop/dronecan_servo.py");
    let script = script.to_str().unwrap_or_default().to_string();
    let i = iface();
    let mut py = Proc::spawn_program(
        std::path::Path::new(&python),
        &[&script, &i, "22", "4", "300"],
        false,
        &[],
    );
    py.expect_line("servo: ready", Duration::from_secs(60));
    let (mut p, mut s, mut g) = dronecan_hil_bench(
        &prof,
        "left_aileron,right_aileron,elevator",
        &out,
        &truth,
        "20",
    );
    assert!(
        g.wait_for_line("armed at", Duration::from_secs(20)),
        "not armed:\n{}\npydronecan:\n{}",
        g.output(),
        py.output()
    );
    // 20 s of flight on its reports (--max-time), then the gateway stops
    let code = g.wait(Duration::from_secs(60));
    s.terminate();
    p.terminate();
    py.terminate();
    let (plant_out, py_out) = (p.output(), py.output());
    assert!(code.is_some(), "the gateway did not stop:\n{}", g.output());
    let gw = json(&out.join("gateway.json"));
    let waits: Vec<&str> = py_out
        .lines()
        .filter_map(|l| l.split("longest wait ").nth(1))
        .collect();
    println!(
        "pydronecan rudder: servo check {}; supervisor faulty {}\n{}\npydronecan's longest wait for a command, per second: {}",
        gw["supervisor"]["servo_check"],
        gw["supervisor"]["faulty"],
        feedback_ages(&plant_out),
        waits.join(", ")
    );
    assert_eq!(node_name(&gw, 22), "org.pydronecan.servo", "{gw}");
    assert_eq!(node_name(&gw, 21), "org.hil.servos.node021", "{gw}");
    // the servo check judged the pydronecan servo from its own reports
    let check = &gw["supervisor"]["servo_check"];
    assert_eq!(check["phase"], "passed", "{check}");
    let gain = check["gain_permille"][3].as_i64().unwrap_or(0);
    assert!((700..=1400).contains(&gain), "rudder gain {gain} ‰");
    // the plant flew on its reports, and never lost them
    assert!(
        plant_out.contains("hardware rudder: feedback age p50"),
        "{plant_out}"
    );
    assert!(
        !plant_out.contains("hardware rudder is silent"),
        "{plant_out}"
    );
    assert!(
        !plant_out.contains("hardware rudder has not reported"),
        "{plant_out}"
    );
    let flown = json(&truth.join("metrics.json"))["sim_time"]
        .as_f64()
        .unwrap_or(0.0);
    assert!(flown > 12.0, "{flown} s of sim time\n{plant_out}");
    // the other servos are never flagged; natively the pydronecan rudder
    // keeps up and must not be either
    let faulty = gw["supervisor"]["faulty"].as_u64().unwrap_or(u64::MAX);
    let allowed = if std::env::var("VCAN_GUEST").is_ok() {
        0b1000
    } else {
        0
    };
    assert_eq!(faulty & !allowed, 0, "{}", gw["supervisor"]);
}
