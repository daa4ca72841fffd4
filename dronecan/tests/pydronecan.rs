//! Interoperability with the reference implementation, pydronecan (PyPI
//! `dronecan`), through `tests/interop/dronecan_ref.py`: for every
//! supported type, the frames this crate encodes equal pydronecan's for the
//! same values, this crate decodes pydronecan's frames to the values
//! pydronecan itself decodes, and pydronecan decodes this crate's frames.
//!
//! The Python interpreter is `$HIL_PYTHON`, else `target/pyenv/bin/python`
//! (`./test.sh` creates it with `pip install dronecan`).

#![allow(clippy::expect_used, clippy::unwrap_used)] // test helpers panic on a broken oracle

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use dronecan_codec::dsdl::{TYPES, TypeKind, decode_any, info_by_name};
use dronecan_codec::{
    AnyValue, BitWriter, CanFrame, Part, Reassembler, TransferHeader, TransferKind, for_each_frame,
};
use serde_json::{Value, json};

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

struct Oracle {
    _child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Oracle {
    fn start() -> Self {
        let python = std::env::var_os("HIL_PYTHON")
            .map(PathBuf::from)
            .unwrap_or_else(|| workspace().join("target/pyenv/bin/python"));
        assert!(
            python.exists(),
            "pydronecan is needed: {} does not exist. Run ./test.sh, or \
             python3 -m venv target/pyenv && target/pyenv/bin/pip install dronecan, \
             or set HIL_PYTHON to a Python with `dronecan` installed",
            python.display()
        );
        let mut child = Command::new(&python)
            .arg(workspace().join("tests/interop/dronecan_ref.py"))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("start the pydronecan oracle");
        let stdin = child.stdin.take().expect("stdin");
        let stdout = BufReader::new(child.stdout.take().expect("stdout"));
        Self {
            _child: child,
            stdin,
            stdout,
        }
    }

    fn ask(&mut self, q: &Value) -> Value {
        writeln!(self.stdin, "{q}").expect("write to the oracle");
        self.stdin.flush().expect("flush");
        let mut line = String::new();
        self.stdout.read_line(&mut line).expect("read the oracle");
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("oracle said {line:?}: {e}"))
    }
}

fn frame_text(f: &CanFrame) -> String {
    let data: String = f.payload().iter().map(|b| format!("{b:02X}")).collect();
    format!("{:08X}#{data}", f.id)
}

fn parse_frame(s: &str) -> CanFrame {
    let (id, data) = s.split_once('#').expect("ID#DATA");
    let bytes: Vec<u8> = (0..data.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&data[i..i + 2], 16).expect("hex"))
        .collect();
    CanFrame::new(u32::from_str_radix(id, 16).expect("hex id"), &bytes)
}

/// Numbers compared as f32 where either side is fractional (float16 and
/// float32 fields), exactly otherwise; null is NaN.
fn same(a: &Value, b: &Value, path: &str) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(x.len(), y.len(), "{path}: {a} vs {b}");
            for (k, v) in x {
                same(v, y.get(k).unwrap_or(&Value::Null), &format!("{path}.{k}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{path}: {a} vs {b}");
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                same(u, v, &format!("{path}[{i}]"));
            }
        }
        (Value::Number(x), Value::Number(y)) if x.is_f64() || y.is_f64() => {
            let (u, v) = (
                x.as_f64().unwrap_or(f64::NAN) as f32,
                y.as_f64().unwrap_or(f64::NAN) as f32,
            );
            assert_eq!(u, v, "{path}: {a} vs {b}");
        }
        _ => assert_eq!(a, b, "{path}"),
    }
}

struct Case {
    ty: &'static str,
    part: Part,
    fields: Value,
}

fn case(ty: &'static str, fields: Value) -> Case {
    Case {
        ty,
        part: Part::Message,
        fields,
    }
}

/// A deterministic generator for the random cases.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn int(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() * (hi - lo + 1) as f64) as i64
    }
}

#[allow(clippy::too_many_lines)] // a table of cases
fn cases() -> Vec<Case> {
    let mut v = vec![
        case(
            "uavcan.protocol.NodeStatus",
            json!({"uptime_sec": 5, "health": 0, "mode": 0, "sub_mode": 0, "vendor_specific_status_code": 0}),
        ),
        case(
            "uavcan.protocol.NodeStatus",
            json!({"uptime_sec": 4_000_000_000u64, "health": 3, "mode": 7, "sub_mode": 5, "vendor_specific_status_code": 65535}),
        ),
        Case {
            ty: "uavcan.protocol.GetNodeInfo",
            part: Part::Request,
            fields: json!({}),
        },
        Case {
            ty: "uavcan.protocol.GetNodeInfo",
            part: Part::Response,
            fields: json!({
                "status": {"uptime_sec": 77, "health": 1, "mode": 0, "sub_mode": 0, "vendor_specific_status_code": 513},
                "software_version": {"major": 0, "minor": 1, "optional_field_flags": 1, "vcs_commit": 0xDEADBEEFu32, "image_crc": 0},
                "hardware_version": {"major": 2, "minor": 3, "unique_id": (0..16).collect::<Vec<u8>>(), "certificate_of_authenticity": [1, 2, 3]},
                "name": "org.hil.gateway"
            }),
        },
        case(
            "uavcan.equipment.actuator.ArrayCommand",
            json!({"commands": [
            {"actuator_id": 1, "command_type": 1, "command_value": 0.25},
            {"actuator_id": 2, "command_type": 1, "command_value": -0.5},
            {"actuator_id": 3, "command_type": 1, "command_value": 0.1},
            {"actuator_id": 4, "command_type": 1, "command_value": 0.0}]}),
        ),
        case(
            "uavcan.equipment.actuator.ArrayCommand",
            json!({"commands": [{"actuator_id": 1, "command_type": 1, "command_value": 0.25}]}),
        ),
        case(
            "uavcan.equipment.actuator.ArrayCommand",
            json!({"commands": []}),
        ),
        case(
            "uavcan.equipment.actuator.Status",
            json!({"actuator_id": 3, "position": -0.3, "force": 1.5, "speed": 100000.0, "power_rating_pct": 127}),
        ),
        case(
            "uavcan.equipment.esc.RawCommand",
            json!({"cmd": [8191, -8192, 0, 4000]}),
        ),
        case("uavcan.equipment.esc.RawCommand", json!({"cmd": [9000]})),
        case(
            "uavcan.equipment.esc.Status",
            json!({"error_count": 7, "voltage": 16.8, "current": -3.25, "temperature": 300.0, "rpm": -131072, "power_rating_pct": 55, "esc_index": 31}),
        ),
        case(
            "uavcan.equipment.ahrs.Solution",
            json!({
            "timestamp": {"usec": 123456789},
            "orientation_xyzw": [0.01, -0.02, 0.7, 0.71],
            "orientation_covariance": [],
            "angular_velocity": [0.1, -0.2, 0.3],
            "angular_velocity_covariance": [0.001],
            "linear_acceleration": [0.5, -0.1, -9.81],
            "linear_acceleration_covariance": [0.1, 0.2, 0.3]}),
        ),
        case(
            "uavcan.equipment.ahrs.RawIMU",
            json!({
            "timestamp": {"usec": 1}, "integration_interval": 0.004,
            "rate_gyro_latest": [0.1, 0.2, 0.3], "rate_gyro_integral": [1e-3, 2e-3, -3e-3],
            "accelerometer_latest": [0.0, 0.0, -9.8], "accelerometer_integral": [0.0, 0.001, -0.04],
            "covariance": [1.0, 2.0]}),
        ),
        case(
            "uavcan.equipment.gnss.Fix2",
            json!({
            "timestamp": {"usec": 5_000_000}, "gnss_timestamp": {"usec": 1_700_000_000_000_000u64},
            "gnss_time_standard": 2, "num_leap_seconds": 18,
            "longitude_deg_1e8": 854_559_400i64, "latitude_deg_1e8": 4_739_774_200i64,
            "height_ellipsoid_mm": 535_000, "height_msl_mm": 488_000,
            "ned_velocity": [20.5, -3.25, 0.5], "sats_used": 12, "status": 3, "mode": 0, "sub_mode": 0,
            "covariance": [1.0, 1.0, 2.0, 0.1, 0.1, 0.2], "pdop": 1.2,
            "ecef_position_velocity": [{"velocity_xyz": [1.0, 2.0, 3.0], "position_xyz_mm": [4_000_000_000i64, -500_000_000i64, 34_359_738_367i64], "covariance": [0.5]}]}),
        ),
        case(
            "uavcan.equipment.gnss.Fix2",
            json!({"longitude_deg_1e8": -17_999_999_999i64, "latitude_deg_1e8": -8_999_999_999i64, "height_msl_mm": -67_108_864}),
        ),
        case(
            "uavcan.equipment.air_data.TrueAirspeed",
            json!({"true_airspeed": 25.3, "true_airspeed_variance": 0.04}),
        ),
        case(
            "uavcan.equipment.air_data.IndicatedAirspeed",
            json!({"indicated_airspeed": 24.1, "indicated_airspeed_variance": 0.5}),
        ),
        case(
            "uavcan.equipment.air_data.StaticPressure",
            json!({"static_pressure": 95461.5, "static_pressure_variance": 4.0}),
        ),
        case(
            "uavcan.equipment.safety.ArmingStatus",
            json!({"status": 255}),
        ),
        case("uavcan.equipment.safety.ArmingStatus", json!({"status": 0})),
        case(
            "uavcan.protocol.debug.KeyValue",
            json!({"key": "rsp", "value": -0.125}),
        ),
        case(
            "uavcan.protocol.debug.KeyValue",
            json!({"key": "a longer key, two frames", "value": 12345.5}),
        ),
    ];
    let mut g = Lcg(1);
    for _ in 0..40 {
        let n = g.int(0, 15) as usize;
        let commands: Vec<Value> = (0..n)
            .map(|_| json!({"actuator_id": g.int(0, 255), "command_type": g.int(0, 4), "command_value": g.range(-4.0, 4.0)}))
            .collect();
        v.push(case(
            "uavcan.equipment.actuator.ArrayCommand",
            json!({ "commands": commands }),
        ));
        let cmd: Vec<i64> = (0..g.int(0, 20)).map(|_| g.int(-8192, 8191)).collect();
        v.push(case(
            "uavcan.equipment.esc.RawCommand",
            json!({ "cmd": cmd }),
        ));
        v.push(case("uavcan.equipment.actuator.Status", json!({"actuator_id": g.int(0, 255), "position": g.range(-1.0, 1.0), "force": g.range(-50.0, 50.0), "speed": g.range(-10.0, 10.0), "power_rating_pct": g.int(0, 127)})));
        v.push(case("uavcan.equipment.gnss.Fix2", json!({
            "longitude_deg_1e8": g.int(-18_000_000_000, 18_000_000_000), "latitude_deg_1e8": g.int(-9_000_000_000, 9_000_000_000),
            "height_msl_mm": g.int(-1_000_000, 9_000_000), "ned_velocity": [g.range(-30.0, 30.0), g.range(-30.0, 30.0), g.range(-5.0, 5.0)],
            "sats_used": g.int(0, 63), "status": g.int(0, 3), "pdop": g.range(0.5, 10.0),
            "covariance": (0..g.int(0, 36)).map(|_| g.range(0.0, 10.0)).collect::<Vec<f64>>()})));
        let q = [
            g.range(-1.0, 1.0),
            g.range(-1.0, 1.0),
            g.range(-1.0, 1.0),
            g.range(-1.0, 1.0),
        ];
        v.push(case("uavcan.equipment.ahrs.Solution", json!({
            "timestamp": {"usec": g.int(0, 1 << 50)}, "orientation_xyzw": q,
            "angular_velocity": [g.range(-3.0, 3.0), g.range(-3.0, 3.0), g.range(-3.0, 3.0)],
            "linear_acceleration": [g.range(-20.0, 20.0), g.range(-20.0, 20.0), g.range(-20.0, 20.0)],
            "orientation_covariance": (0..g.int(0, 9)).map(|_| g.range(0.0, 1.0)).collect::<Vec<f64>>(),
            "linear_acceleration_covariance": (0..g.int(0, 9)).map(|_| g.range(0.0, 1.0)).collect::<Vec<f64>>()})));
    }
    v
}

fn header_of(c: &Case, k: usize) -> (TransferHeader, Value) {
    let info = info_by_name(c.ty).expect("known type");
    let tid = (k % 32) as u8;
    let prio = (k % 32) as u8;
    let (kind, service) = match c.part {
        Part::Message => (TransferKind::Message, Value::Null),
        Part::Request => (
            TransferKind::Request { dest: 42 },
            json!({"dest_node": 42, "request": true}),
        ),
        Part::Response => (
            TransferKind::Response { dest: 42 },
            json!({"dest_node": 42, "request": false}),
        ),
    };
    let h = TransferHeader {
        priority: prio,
        data_type_id: info.id,
        kind,
        source_node: 1 + (k % 127) as u8,
    };
    let _ = tid;
    (h, service)
}

/// Every type, both directions, frame for frame.
#[test]
fn frames_and_values_agree_with_pydronecan() {
    let mut py = Oracle::start();
    let cases = cases();
    let mut covered = std::collections::BTreeSet::new();
    let mut w = BitWriter::new();
    for (k, c) in cases.iter().enumerate() {
        let (h, service) = header_of(c, k);
        let tid = (k % 32) as u8;
        let value = AnyValue::from_json_named(c.ty, c.part, &c.fields)
            .expect("known type")
            .unwrap_or_else(|e| panic!("{}: {e}", c.ty));
        value.encode(&mut w);
        let mut ours = Vec::new();
        for_each_frame(&h, tid, w.bytes(), value.info().signature, |f| ours.push(f));
        let reply = py.ask(&json!({
            "op": "encode", "type": c.ty, "fields": c.fields, "source_node": h.source_node,
            "transfer_id": tid, "priority": h.priority, "service": service}));
        let theirs: Vec<String> = serde_json::from_value(reply["frames"].clone())
            .unwrap_or_else(|_| panic!("{}: oracle said {reply}", c.ty));
        let ours_text: Vec<String> = ours.iter().map(frame_text).collect();
        assert_eq!(ours_text, theirs, "{} {}: frames differ", c.ty, c.fields);

        // pydronecan's frames, reassembled and decoded here
        let mut r = Reassembler::new();
        let mut got = None;
        for f in theirs.iter().map(|s| parse_frame(s)) {
            if let Some(t) = r.push(&f, true, 0.0, |h| {
                dronecan_codec::dsdl::info_by_id(h.kind, h.data_type_id).map(|i| i.signature)
            }) {
                assert_eq!(t.header, h);
                assert_eq!(t.transfer_id, tid);
                got = Some(
                    decode_any(t.header.kind, t.header.data_type_id, t.payload).expect("decode"),
                );
            }
        }
        let got = got.unwrap_or_else(|| panic!("{}: no transfer from {theirs:?}", c.ty));
        same(
            &serde_json::to_value(&got).expect("json"),
            &reply["decoded"],
            c.ty,
        );

        // and ours decoded by pydronecan
        let back = py.ask(&json!({"op": "decode", "frames": ours_text}));
        assert_eq!(back["type"], c.ty, "{back}");
        assert_eq!(back["transfer_id"], tid);
        assert_eq!(back["source_node"], h.source_node);
        same(
            &serde_json::to_value(&got).expect("json"),
            &back["fields"],
            c.ty,
        );
        covered.insert((c.ty, c.part == Part::Response));
    }
    for t in TYPES {
        assert!(covered.contains(&(t.name, false)), "{} not covered", t.name);
        if t.kind == TypeKind::Service {
            assert!(
                covered.contains(&(t.name, true)),
                "{} response not covered",
                t.name
            );
        }
        let sig = py.ask(&json!({"op": "signature", "type": t.name}));
        assert_eq!(sig["data_type_id"], t.id, "{}", t.name);
        assert_eq!(
            sig["signature"],
            format!("0x{:016X}", t.signature),
            "{}",
            t.name
        );
    }
}

/// pydronecan refuses what the reassembler counts as a CRC error.
#[test]
fn corrupted_frames_are_refused_by_both() {
    let mut py = Oracle::start();
    let c = case(
        "uavcan.equipment.actuator.ArrayCommand",
        json!({"commands": [
        {"actuator_id": 1, "command_type": 1, "command_value": 0.25},
        {"actuator_id": 2, "command_type": 1, "command_value": -0.5}]}),
    );
    let reply = py.ask(
        &json!({"op": "encode", "type": c.ty, "fields": c.fields, "source_node": 10,
        "transfer_id": 3, "priority": 20, "service": null}),
    );
    let mut frames: Vec<CanFrame> = reply["frames"]
        .as_array()
        .expect("frames")
        .iter()
        .map(|s| parse_frame(s.as_str().expect("text")))
        .collect();
    frames[1].data[0] ^= 0x01;
    let text: Vec<String> = frames.iter().map(frame_text).collect();
    assert!(py.ask(&json!({"op": "decode", "frames": text}))["error"].is_string());
    let mut r = Reassembler::new();
    for f in &frames {
        assert!(
            r.push(f, true, 0.0, |_| Some(0xD8A7_4862_38EC_3AF3))
                .is_none()
        );
    }
    assert_eq!(r.counters().crc_errors, 1);
}
