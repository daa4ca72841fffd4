//! MAVLink telemetry on a real UDP socket on loopback, during a
//! `hil fly --realtime --mavlink udpout:…` flight: the test plays
//! QGroundControl's connection sequence (its heartbeat, AUTOPILOT_VERSION
//! request, parameter list, mission, geofence and rally downloads) and
//! then tries to command the aircraft (arm, parameter write, mission
//! upload), which must be refused. Every message is parsed with the
//! `mavlink` crate; pymavlink parses the same stream in
//! `mavlink_pymavlink_parses_the_stream`.

#![allow(clippy::expect_used, clippy::unwrap_used)] // a test: panics are its failures

use std::collections::BTreeMap;
use std::net::{SocketAddr, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{self as mc, MavMessage};
use mavlink::{MavHeader, MavlinkVersion};

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("hil-mavlink-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// `hil fly --realtime` sending MAVLink to `port` on loopback.
fn fly_to(port: u16, out: &std::path::Path) -> Child {
    let listen = format!("tcp/127.0.0.1:{}", free_port());
    Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "fly",
            "--realtime",
            "--adaptive",
            "--no-plots",
            "--zenoh-listen",
            &listen,
            "--mavlink",
            &format!("udpout:127.0.0.1:{port}"),
            "--out",
            &out.to_string_lossy(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hil")
}

/// Interrupts the flight and returns its standard error.
fn stop(mut child: Child) -> String {
    // SAFETY: kill(2) on our own child's pid.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let _ = child.wait();
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        use std::io::Read as _;
        let _ = e.read_to_string(&mut err);
    }
    err
}

struct Gcs {
    sock: UdpSocket,
    vehicle: Option<SocketAddr>,
    seq: u8,
    /// Every message received, with its header, in order.
    got: Vec<(MavHeader, MavMessage)>,
}

impl Gcs {
    fn new() -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
        sock.set_read_timeout(Some(Duration::from_millis(100)))
            .expect("timeout");
        Self {
            sock,
            vehicle: None,
            seq: 0,
            got: Vec::new(),
        }
    }

    fn port(&self) -> u16 {
        self.sock.local_addr().expect("addr").port()
    }

    fn send(&mut self, m: &MavMessage) {
        let Some(to) = self.vehicle else { return };
        let h = MavHeader {
            system_id: 255,
            component_id: 190, // MAV_COMP_ID_MISSIONPLANNER, as QGroundControl
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut buf = Vec::new();
        mavlink::write_versioned_msg(&mut buf, MavlinkVersion::V2, h, m).expect("encode");
        self.sock.send_to(&buf, to).expect("send");
    }

    /// Reads for up to `timeout`, until `done` says so; returns whether it did.
    fn until(&mut self, timeout: Duration, mut done: impl FnMut(&MavMessage) -> bool) -> bool {
        let end = Instant::now() + timeout;
        let mut buf = [0u8; 2048];
        while Instant::now() < end {
            let Ok((n, from)) = self.sock.recv_from(&mut buf) else {
                continue;
            };
            self.vehicle = Some(from);
            let mut r = mavlink::MavlinkReader::new(&buf[..n]);
            let mut hit = false;
            while let Ok((h, m)) = r.read_any_message::<MavMessage>() {
                hit |= done(&m);
                self.got.push((h, m));
            }
            if hit {
                return true;
            }
        }
        false
    }
}

fn request_list(t: mc::MavMissionType) -> MavMessage {
    MavMessage::MISSION_REQUEST_LIST(mc::MISSION_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: t,
    })
}

fn command(cmd: mc::MavCmd, p1: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(mc::COMMAND_LONG_DATA {
        command: cmd,
        param1: p1,
        target_system: 1,
        target_component: 1,
        ..mc::COMMAND_LONG_DATA::DEFAULT
    })
}

#[test]
fn qgroundcontrol_connection_sequence_and_read_only_commands() {
    let mut g = Gcs::new();
    let out = tmp("qgc");
    let child = fly_to(g.port(), &out);

    // 1. The vehicle's heartbeat, then ours.
    assert!(
        g.until(Duration::from_secs(60), |m| matches!(
            m,
            MavMessage::HEARTBEAT(_)
        )),
        "no HEARTBEAT from the vehicle"
    );
    g.send(&MavMessage::HEARTBEAT(mc::HEARTBEAT_DATA {
        mavtype: mc::MavType::MAV_TYPE_GCS,
        autopilot: mc::MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..mc::HEARTBEAT_DATA::DEFAULT
    }));

    // 2. AUTOPILOT_VERSION, as QGroundControl asks on connect.
    g.send(&command(mc::MavCmd::MAV_CMD_REQUEST_MESSAGE, 148.0));
    assert!(
        g.until(Duration::from_secs(5), |m| matches!(
            m,
            MavMessage::AUTOPILOT_VERSION(_)
        )),
        "no AUTOPILOT_VERSION"
    );

    // 3. The parameter list, complete.
    g.send(&MavMessage::PARAM_REQUEST_LIST(
        mc::PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        },
    ));
    let mut params: BTreeMap<u16, (String, f32)> = BTreeMap::new();
    let mut count = u16::MAX;
    assert!(
        g.until(Duration::from_secs(5), |m| {
            if let MavMessage::PARAM_VALUE(p) = m {
                count = p.param_count;
                let name = p.param_id.to_str().unwrap_or("").to_string();
                params.insert(p.param_index, (name, p.param_value));
            }
            params.len() == usize::from(count)
        }),
        "parameter list incomplete: {} of {count}",
        params.len()
    );
    let fw_rr_p = params
        .values()
        .find(|(n, _)| n == "FW_RR_P")
        .map(|p| p.1)
        .expect("FW_RR_P in the list");

    mission_fence_and_rally(&mut g);

    information_requests(&mut g);

    // 6. Read-only: arming denied, a parameter write answered with the
    // unchanged value, a mission upload denied.
    g.send(&command(mc::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0));
    let mut ack = None;
    assert!(g.until(Duration::from_secs(5), |m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == mc::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
            ack = Some(a.result);
            true
        }
        _ => false,
    }));
    assert_eq!(ack, Some(mc::MavResult::MAV_RESULT_DENIED));
    g.send(&MavMessage::PARAM_SET(mc::PARAM_SET_DATA {
        param_value: 9.9,
        target_system: 1,
        target_component: 1,
        param_id: "FW_RR_P".into(),
        param_type: mc::MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let mut after = None;
    assert!(g.until(Duration::from_secs(5), |m| match m {
        MavMessage::PARAM_VALUE(p) if p.param_id.to_str().ok() == Some("FW_RR_P") => {
            after = Some(p.param_value);
            true
        }
        _ => false,
    }));
    assert_eq!(after, Some(fw_rr_p), "PARAM_SET must not change FW_RR_P");
    g.send(&MavMessage::MISSION_COUNT(mc::MISSION_COUNT_DATA {
        count: 1,
        target_system: 1,
        target_component: 1,
        ..mc::MISSION_COUNT_DATA::DEFAULT
    }));
    let mut mack = None;
    assert!(g.until(Duration::from_secs(5), |m| match m {
        MavMessage::MISSION_ACK(a) => {
            mack = Some(a.mavtype);
            true
        }
        _ => false,
    }));
    assert_eq!(mack, Some(mc::MavMissionResult::MAV_MISSION_DENIED));

    // A command number the dialect does not know: refused on stderr.
    send_unknown_command(&mut g, 31337);

    // 7. A few seconds of streams while flying.
    let t0 = g.got.len();
    g.until(Duration::from_secs(3), |_| false);
    let err = stop(child);
    streams_while_flying(&g, t0, &err);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_bad_mavlink_endpoint_is_refused_before_flying() {
    let out = tmp("bad");
    let o = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "fly",
            "--realtime",
            "--mavlink",
            "tcp:1.2.3.4:5760",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("udpout:HOST:PORT"), "{err}");
    assert!(!out.exists(), "--out touched");
    let o = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["fly", "--mavlink", "udpout:127.0.0.1:14550", "--out"])
        .arg(&out)
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2), "--mavlink without --realtime");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--realtime"), "{err}");
}

fn python() -> std::path::PathBuf {
    let workspace = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace")
        .to_path_buf();
    let p = std::env::var_os("HIL_PYTHON")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| workspace.join("target/pyenv/bin/python"));
    assert!(
        p.exists(),
        "pymavlink is needed: {} does not exist. Run ./test.sh, or \
         python3 -m venv target/pyenv && target/pyenv/bin/pip install pymavlink, \
         or set HIL_PYTHON to a Python with `pymavlink` installed",
        p.display()
    );
    p
}

/// The reference implementation parses the stream: pymavlink as a ground
/// station on loopback.
#[test]
fn mavlink_pymavlink_parses_the_stream() {
    use std::io::BufRead as _;
    let port = {
        let s = UdpSocket::bind("127.0.0.1:0").expect("bind");
        s.local_addr().expect("addr").port()
    };
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/interop/mavlink_gcs.py");
    let mut py = Command::new(python())
        .arg(&script)
        .arg(port.to_string())
        .arg("4")
        .stdout(Stdio::piped())
        .spawn()
        .expect("python");
    let mut lines = std::io::BufReader::new(py.stdout.take().expect("stdout")).lines();
    assert_eq!(lines.next().and_then(Result::ok).as_deref(), Some("ready"));
    let out = tmp("pymavlink");
    let child = fly_to(port, &out);
    let report = lines.next().and_then(Result::ok).unwrap_or_default();
    let _ = py.wait();
    let err = stop(child);
    let v: serde_json::Value =
        serde_json::from_str(&report).unwrap_or_else(|e| panic!("{e}: {report}\n{err}"));
    assert_eq!(v["bad"], 0, "{v}");
    assert_eq!(v["heartbeat_type"], 1, "MAV_TYPE_FIXED_WING: {v}");
    let n = |k: &str| v["counts"][k].as_u64().unwrap_or(0);
    assert!(n("HEARTBEAT") >= 3, "{v}");
    assert!(n("ATTITUDE") >= 40 && n("GLOBAL_POSITION_INT") >= 40, "{v}");
    assert!(n("SYS_STATUS") >= 4 && n("VFR_HUD") >= 20, "{v}");
    assert!(v["mission_count"].as_u64().unwrap_or(0) >= 4, "{v}");
    assert!(v["params"]["FW_RR_P"].is_number(), "{v}");
    assert!(v["params"]["NPFG_PERIOD"].is_number(), "{v}");
    // the bench's 12-cell pack, as the power module's frames carry it
    let b = &v["battery"];
    let mv = b["voltage_mv"].as_u64().unwrap_or(0);
    assert!((43_200..=50_400).contains(&mv), "battery voltage: {v}");
    let pct = b["remaining_pct"].as_i64().unwrap_or(-1);
    assert!((90..=100).contains(&pct), "battery remaining: {v}");
    // centiamperes: the Aerosonde draws a few to a few tens of amperes
    let ca = b["current_ca"].as_i64().unwrap_or(-1);
    assert!((100..=6_000).contains(&ca), "battery current: {v}");
    // BATTERY_STATUS, what QGroundControl shows: the pack in cell 0, the
    // charge drawn so far (a few seconds of flight: under 100 mAh)
    let cell0 = b["status_cell0_mv"].as_u64().unwrap_or(0);
    assert!((43_200..=50_400).contains(&cell0), "BATTERY_STATUS: {v}");
    let used = b["status_consumed_mah"].as_i64().unwrap_or(-1);
    assert!((0..100).contains(&used), "BATTERY_STATUS consumed: {v}");
    assert!(n("BATTERY_STATUS") >= 2, "{v}");
    let seqs: Vec<u64> = v["seqs"]
        .as_array()
        .expect("seqs")
        .iter()
        .filter_map(serde_json::Value::as_u64)
        .collect();
    let consecutive = seqs.windows(2).filter(|w| w[1] == (w[0] + 1) % 256).count();
    assert!(
        consecutive * 100 >= (seqs.len() - 1) * 99,
        "{consecutive} of {}",
        seqs.len() - 1
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// QGroundControl's mission download, then the empty geofence and rally
/// lists.
fn mission_fence_and_rally(g: &mut Gcs) {
    // 4. The mission: count, every item on request, our ack.
    g.send(&request_list(mc::MavMissionType::MAV_MISSION_TYPE_MISSION));
    let mut n = 0;
    assert!(g.until(Duration::from_secs(5), |m| match m {
        MavMessage::MISSION_COUNT(c)
            if c.mission_type == mc::MavMissionType::MAV_MISSION_TYPE_MISSION =>
        {
            n = c.count;
            true
        }
        _ => false,
    }));
    assert!(n >= 4, "{n} mission items");
    let mut items = Vec::new();
    for seq in 0..n {
        g.send(&MavMessage::MISSION_REQUEST_INT(
            mc::MISSION_REQUEST_INT_DATA {
                seq,
                target_system: 1,
                target_component: 1,
                mission_type: mc::MavMissionType::MAV_MISSION_TYPE_MISSION,
            },
        ));
        assert!(
            g.until(Duration::from_secs(5), |m| match m {
                MavMessage::MISSION_ITEM_INT(i) if i.seq == seq => {
                    items.push(i.clone());
                    true
                }
                _ => false,
            }),
            "no mission item {seq}"
        );
    }
    g.send(&MavMessage::MISSION_ACK(mc::MISSION_ACK_DATA {
        target_system: 1,
        target_component: 1,
        mavtype: mc::MavMissionResult::MAV_MISSION_ACCEPTED,
        ..mc::MISSION_ACK_DATA::DEFAULT
    }));
    assert_eq!(items[0].command, mc::MavCmd::MAV_CMD_NAV_TAKEOFF);
    assert_eq!(
        items.last().map(|i| i.command),
        Some(mc::MavCmd::MAV_CMD_NAV_LAND)
    );

    // 5. Geofence and rally point lists: empty, not the mission again.
    for t in [
        mc::MavMissionType::MAV_MISSION_TYPE_FENCE,
        mc::MavMissionType::MAV_MISSION_TYPE_RALLY,
    ] {
        g.send(&request_list(t));
        let mut got = None;
        assert!(g.until(Duration::from_secs(5), |m| match m {
            MavMessage::MISSION_COUNT(c) if c.mission_type == t => {
                got = Some(c.count);
                true
            }
            _ => false,
        }));
        assert_eq!(got, Some(0), "{t:?}");
    }
}

/// HEARTBEAT, ATTITUDE and the other streams, with their sequence numbers;
/// the refusals on stderr.
fn streams_while_flying(g: &Gcs, t0: usize, err: &str) {
    let stream = &g.got[t0..];
    let attitude: Vec<(u8, u32, f32)> = stream
        .iter()
        .filter_map(|(h, m)| match m {
            MavMessage::ATTITUDE(a) => Some((h.sequence, a.time_boot_ms, a.pitch)),
            _ => None,
        })
        .collect();
    assert!(attitude.len() >= 30, "{} ATTITUDE in 3 s", attitude.len());
    assert!(
        attitude.windows(2).all(|w| w[1].1 > w[0].1),
        "time_boot_ms increases"
    );
    assert!(attitude.iter().any(|a| a.2 != 0.0), "attitude all zero");
    // Sequence numbers: one per message sent, increasing (mod 256).
    let seqs: Vec<u8> = g.got.iter().map(|(h, _)| h.sequence).collect();
    let steps_ok = seqs
        .windows(2)
        .filter(|w| w[1] == w[0].wrapping_add(1))
        .count();
    assert!(
        steps_ok * 100 >= (seqs.len() - 1) * 99,
        "{steps_ok} of {} consecutive",
        seqs.len() - 1
    );
    let beats: Vec<&mc::HEARTBEAT_DATA> = stream
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::HEARTBEAT(h) => Some(h),
            _ => None,
        })
        .collect();
    assert!(beats.len() >= 2, "{} HEARTBEAT in 3 s", beats.len());
    assert!(
        beats
            .iter()
            .all(|h| h.mavtype == mc::MavType::MAV_TYPE_FIXED_WING)
    );
    assert!(beats.iter().any(|h| {
        h.base_mode
            .contains(mc::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    }));
    let kinds: std::collections::BTreeSet<&str> = stream
        .iter()
        .map(|(_, m)| mavlink::Message::message_name(m))
        .collect();
    for k in [
        "SYS_STATUS",
        "GLOBAL_POSITION_INT",
        "VFR_HUD",
        "SERVO_OUTPUT_RAW",
        "NAMED_VALUE_FLOAT",
        "MISSION_CURRENT",
    ] {
        assert!(kinds.contains(k), "no {k} in {kinds:?}");
    }
    assert!(
        g.got
            .iter()
            .any(|(_, m)| matches!(m, MavMessage::STATUSTEXT(_))),
        "no STATUSTEXT"
    );
    assert!(
        g.got
            .iter()
            .any(|(_, m)| matches!(m, MavMessage::HOME_POSITION(_))),
        "no HOME_POSITION"
    );
    // The refusals are said on stderr and counted.
    assert!(
        err.contains("refused command MAV_CMD_COMPONENT_ARM_DISARM"),
        "{err}"
    );
    assert!(err.contains("refused PARAM_SET FW_RR_P"), "{err}");
    assert!(err.contains("refused unknown command 31337"), "{err}");
    assert!(err.contains("4 requests refused"), "{err}");
}

/// A MAVLink 1 COMMAND_LONG with command number `cmd`, which no dialect
/// enumeration has (the frame is built by hand, CRC included).
fn send_unknown_command(g: &mut Gcs, cmd: u16) {
    let data = mc::COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        ..mc::COMMAND_LONG_DATA::DEFAULT
    };
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let mut buf = Vec::new();
    mavlink::write_versioned_msg(
        &mut buf,
        MavlinkVersion::V1,
        h,
        &MavMessage::COMMAND_LONG(data),
    )
    .expect("encode");
    // MAVLink 1: STX, len, seq, sys, comp, msgid, payload, CRC; the
    // command is at payload byte 28.
    buf[6 + 28..6 + 30].copy_from_slice(&cmd.to_le_bytes());
    let n = buf.len();
    let crc = mavlink::calculate_crc(&buf[1..n - 2], 152); // COMMAND_LONG's CRC extra
    buf[n - 2..].copy_from_slice(&crc.to_le_bytes());
    if let Some(to) = g.vehicle {
        g.sock.send_to(&buf, to).expect("send");
    }
}

/// Information requests QGroundControl makes on connect: served
/// (GET_HOME_POSITION) or unsupported, never a refusal.
#[allow(deprecated)] // QGroundControl still sends GET_HOME_POSITION and REQUEST_PROTOCOL_VERSION
fn information_requests(g: &mut Gcs) {
    g.send(&command(mc::MavCmd::MAV_CMD_GET_HOME_POSITION, 0.0));
    assert!(
        g.until(Duration::from_secs(5), |m| matches!(
            m,
            MavMessage::HOME_POSITION(_)
        )),
        "GET_HOME_POSITION unanswered"
    );
    g.send(&command(mc::MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION, 1.0));
    let mut proto = None;
    assert!(g.until(Duration::from_secs(5), |m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == mc::MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION => {
            proto = Some(a.result);
            true
        }
        _ => false,
    }));
    assert_eq!(proto, Some(mc::MavResult::MAV_RESULT_UNSUPPORTED));
}
