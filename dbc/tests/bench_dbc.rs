//! Tests against the real bench database `dbc/hil.dbc` and bus map.

use dbc::busload::bus_load;
use dbc::busmap::{BENCH_BUSMAP, BusMap, Channel};
use dbc::e2e::{Crc8Variant, E2eChecker, E2eStatus, next_counter};
use dbc::signal::{Mux, ValueKind};
use dbc::{Database, DbcError, Frame, bench_database};
use proptest::prelude::*;

fn db() -> Database {
    match bench_database() {
        Ok(d) => d,
        Err(e) => panic!("hil.dbc does not compile: {e}"),
    }
}

#[test]
fn the_file_on_disk_is_the_embedded_one_and_compiles() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("hil.dbc");
    let from_disk = Database::load(&path).expect("loads from disk");
    assert_eq!(from_disk.messages.len(), db().messages.len());
}

#[test]
fn every_message_and_signal_is_documented_and_periodic() {
    let db = db();
    assert!(db.messages.len() >= 17);
    assert!(
        db.comment.contains("bus load"),
        "the file states its bus load"
    );
    for m in &db.messages {
        assert!(!m.comment.is_empty(), "{} has no comment", m.name);
        assert!(m.cycle_ms.is_some(), "{} has no GenMsgCycleTime", m.name);
        for s in &m.signals {
            assert!(
                !s.comment.is_empty(),
                "{}.{} has no comment",
                m.name,
                s.name
            );
        }
    }
}

#[test]
fn commands_and_sensors_are_e2e_protected_and_ids_follow_priority() {
    let db = db();
    for m in &db.messages {
        assert!(m.e2e.is_some(), "{} lacks E2E", m.name);
    }
    let max_cmd = db
        .messages
        .iter()
        .filter(|m| m.name.ends_with("_CMD") || m.name.starts_with("SERVO_CMD"))
        .map(|m| m.id)
        .max();
    let min_other = db
        .messages
        .iter()
        .filter(|m| !(m.name.ends_with("_CMD") || m.name.starts_with("SERVO_CMD")))
        .map(|m| m.id)
        .min();
    assert!(
        max_cmd < min_other,
        "actuator commands have the highest priority (lowest IDs)"
    );
    for name in [
        "SERVO_CMD_LA",
        "SERVO_CMD_RA",
        "SERVO_CMD_EL",
        "SERVO_CMD_RU",
        "ESC_CMD",
        "IMU_RATES",
    ] {
        assert_eq!(
            db.by_name(name).and_then(|m| m.cycle_ms),
            Some(4.0),
            "{name} at 250 Hz"
        );
    }
}

#[test]
fn worst_case_bus_load_is_within_forty_percent() {
    let l = bus_load(&db(), 1_000_000);
    assert!(l.load <= 0.40, "load {}", l.load);
    assert!(
        l.load > 0.20,
        "the commands and sensors at 250 Hz alone exceed 20 %: {}",
        l.load
    );
    assert!(l.event_messages.is_empty());
    // the figure stated in the file matches the computation
    let stated = format!("{:.1} % at 1 Mbit/s", l.load * 100.0);
    assert!(
        db().comment.contains(&stated),
        "comment should say {stated}"
    );
}

#[test]
fn e2e_frames_pass_the_checker_and_corruption_is_caught() {
    let db = db();
    let m = db.by_name("IMU_RATES").expect("IMU_RATES");
    let mut checker = E2eChecker::new(3);
    let mut counter = 0;
    for k in 0..40 {
        let (f, _) = m
            .encode(
                &[0.0, 0.0, 0.1, -0.2, k as f64 * 0.01],
                counter,
                Crc8Variant::SaeJ1850,
            )
            .expect("encode");
        let (c, ok) = m
            .e2e_fields(f.payload(), Crc8Variant::SaeJ1850)
            .expect("e2e");
        assert_eq!(c, counter);
        assert_eq!(checker.check(c, ok), E2eStatus::Ok);
        counter = next_counter(counter);
    }
    let (mut f, _) = m
        .encode(&[0.0, 0.0, 0.1, -0.2, 0.3], counter, Crc8Variant::SaeJ1850)
        .expect("encode");
    f.data[4] ^= 0x01;
    let (c, ok) = m
        .e2e_fields(f.payload(), Crc8Variant::SaeJ1850)
        .expect("e2e");
    assert!(!ok);
    assert_eq!(checker.check(c, ok), E2eStatus::CrcError);
    // the same payload under another message's data ID fails the CRC
    let other = db.by_name("ATTITUDE").expect("ATTITUDE");
    let (g, _) = m
        .encode(&[0.0, 0.0, 0.1, -0.2, 0.3], 0, Crc8Variant::SaeJ1850)
        .expect("encode");
    assert_eq!(
        other
            .e2e_fields(g.payload(), Crc8Variant::SaeJ1850)
            .map(|x| x.1),
        Some(false)
    );
}

#[test]
fn decode_of_known_frame() {
    let db = db();
    let m = db.by_name("SERVO_CMD_LA").expect("SERVO_CMD_LA");
    // 5.00 deg = 500 = 0x01F4 at bytes 2..3 (Intel)
    let (f, _) = m
        .encode(&[0.0, 0.0, 5.0], 3, Crc8Variant::SaeJ1850)
        .expect("encode");
    assert_eq!(f.id, 0x100);
    assert_eq!(&f.payload()[1..], &[0x03, 0xF4, 0x01]);
    let (_, v) = db
        .decode_frame(&Frame::parse(&f.to_string()).expect("parse"))
        .expect("decode");
    assert_eq!(v[2], 5.0);
    assert_eq!(v[1], 3.0);
}

fn value_strategy(s: &dbc::signal::Signal) -> BoxedStrategy<f64> {
    let (lo, hi) = match (s.min, s.max) {
        (Some(lo), Some(hi)) if lo < hi => (lo, hi),
        _ => (-1000.0, 1000.0),
    };
    match s.kind {
        ValueKind::Float32 | ValueKind::Float64 => (lo..=hi).boxed(),
        _ => (lo..=hi).boxed(),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Encode → decode for every message of hil.dbc returns every signal
    /// within one quantisation step (counter and CRC excepted: the codec
    /// owns them).
    #[test]
    fn round_trip_every_message(msg_idx in 0usize..18, seed in any::<u64>()) {
        let db = db();
        let m = &db.messages[msg_idx % db.messages.len()];
        let mut runner = proptest::test_runner::TestRunner::new_with_rng(
            ProptestConfig::default(),
            proptest::test_runner::TestRng::from_seed(proptest::test_runner::RngAlgorithm::ChaCha, &{
                let mut b = [0u8; 32];
                b[..8].copy_from_slice(&seed.to_le_bytes());
                b
            }),
        );
        let values: Vec<f64> = m.signals.iter().map(|s| {
            value_strategy(s).new_tree(&mut runner).map(|t| t.current()).unwrap_or(0.0)
        }).collect();
        let (f, report) = m.encode(&values, 7, Crc8Variant::SaeJ1850).expect("encode");
        let e2e = m.e2e.expect("e2e");
        prop_assert_eq!(report.clamped, 0);
        let mut out = vec![0.0; m.signals.len()];
        m.decode(f.payload(), &mut out).expect("decode");
        for (i, s) in m.signals.iter().enumerate() {
            if i == e2e.crc_signal || i == e2e.counter_signal || s.mux != Mux::Plain {
                continue;
            }
            prop_assert!((out[i] - values[i]).abs() <= s.resolution() * 0.5 + 1e-9,
                "{}.{}: {} → {}", m.name, s.name, values[i], out[i]);
        }
        let (c, ok) = m.e2e_fields(f.payload(), Crc8Variant::SaeJ1850).expect("e2e");
        prop_assert_eq!(c, 7);
        prop_assert!(ok);
    }

    /// Arbitrary bytes never make the decoder panic, whatever their length.
    #[test]
    fn decoding_arbitrary_bytes_never_panics(id in 0u32..0x800, bytes in proptest::collection::vec(any::<u8>(), 0..10)) {
        let db = db();
        let f = Frame::new(id, false, &bytes);
        match db.decode_frame(&f) {
            Ok((_, v)) => prop_assert!(v.iter().all(|x| x.is_finite())),
            Err(DbcError::UnknownId { .. }) | Err(DbcError::WrongLength { .. }) => {}
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }
}

#[test]
fn bench_busmap_validates() {
    let db = db();
    let map = BusMap::from_str_named(BENCH_BUSMAP, "busmap.toml", &db).expect("valid bus map");
    let r = map.route(Channel::CmdLeftAileron).expect("routed");
    assert_eq!(db.messages[r.message].name, "SERVO_CMD_LA");
    assert!((r.to_si(30.0) - 30f64.to_radians()).abs() < 1e-12);
    assert!((map.route(Channel::CmdThrottle).expect("routed").to_si(50.0) - 0.5).abs() < 1e-12);
}

#[test]
fn busmap_errors_name_the_problem() {
    let db = db();
    let cases = [
        (
            BENCH_BUSMAP.replace(
                "message = \"ATTITUDE\", signal = \"ATT_Roll\"",
                "message = \"ATTITUDEX\", signal = \"ATT_Roll\"",
            ),
            "unknown message `ATTITUDEX`",
        ),
        (
            BENCH_BUSMAP.replace("signal = \"ATT_Roll\"", "signal = \"ATT_Rol\""),
            "has no signal `ATT_Rol`",
        ),
        (
            BENCH_BUSMAP.replace(
                "signal = \"ATT_Roll\", unit = \"rad\"",
                "signal = \"ATT_Roll\", unit = \"deg\"",
            ),
            "unit mismatch",
        ),
        (
            BENCH_BUSMAP.replace("\"gnss.vd\"", "#\"gnss.vd\""),
            "missing channel `gnss.vd`",
        ),
        (
            BENCH_BUSMAP.replace("\"imu.p\"", "\"imu.pp\""),
            "unknown channel `imu.pp`",
        ),
    ];
    for (text, want) in cases {
        let e = BusMap::from_str_named(&text, "busmap.toml", &db)
            .expect_err(want)
            .to_string();
        assert!(e.contains(want), "{e}");
        assert!(e.contains("busmap.toml"), "{e}");
    }
    // a quantity mismatch: a position channel on a current signal
    let text = BENCH_BUSMAP.replace(
        "\"fb.elevator.position\" = { message = \"SERVO_FB_EL\", signal = \"FBEL_Pos\", unit = \"deg\" }",
        "\"fb.elevator.position\" = { message = \"SERVO_FB_EL\", signal = \"FBEL_Current\", unit = \"A\" }",
    );
    let e = BusMap::from_str_named(&text, "busmap.toml", &db)
        .expect_err("quantity")
        .to_string();
    assert!(
        e.contains("fb.elevator.position") && e.contains("needs an angle"),
        "{e}"
    );
}
