//! Every input surface of the bench as fuzzing sees it: one function per
//! surface, taking arbitrary bytes, that must never panic. The cargo-fuzz
//! targets in `fuzz/` call these, and `tests/tests/fuzz_corpora.rs`
//! replays the committed corpora through them on every test run.

use std::sync::OnceLock;

use controller::{Autopilot, AutopilotParams, BodyRates, Measurements, Ne};

use crate::bus::candump::parse_line;
use crate::bus::codec::{BusCodec, ChannelValues};
use crate::bus::port::RxFrame;
use crate::sim::replay::Replayer;

/// The bench database, parsed once per process.
fn bench_db() -> Option<&'static dbc::Database> {
    static DB: OnceLock<Option<dbc::Database>> = OnceLock::new();
    DB.get_or_init(|| dbc::bench_database().ok()).as_ref()
}

/// The bench profile, loaded once per process.
fn bench_profile() -> Option<&'static crate::profile::Profile> {
    static P: OnceLock<Option<crate::profile::Profile>> = OnceLock::new();
    P.get_or_init(|| crate::profile::Profile::bench().ok())
        .as_ref()
}

/// candump lines through the line parser and the replay.
pub fn candump_replay(data: &[u8]) {
    let Some(p) = bench_profile() else { return };
    let text = String::from_utf8_lossy(data);
    let Ok(mut r) = Replayer::new(p) else {
        return;
    };
    for (n, line) in text.lines().enumerate() {
        if let Ok(l) = parse_line(line, "fuzz", n + 1) {
            r.skip(&l);
        }
    }
    let _ = r.finish();
}

/// Bytes into the ULog reader.
pub fn ulog_reader(data: &[u8]) {
    let _ = crate::out::ulog::parse(data);
}

/// A parameter file (up to the first NUL byte), then one second of
/// autopilot steps (250 at 4 ms) on measurements drawn from the rest.
/// Returns whether the file was valid (and so flown). Panics if a step
/// commands anything non-finite.
pub fn params_autopilot(data: &[u8]) -> bool {
    let split = data.iter().position(|b| *b == 0).unwrap_or(data.len());
    let (toml, rest) = data.split_at(split);
    let Ok(text) = std::str::from_utf8(toml) else {
        return false;
    };
    let Ok(params) = AutopilotParams::from_toml_str(text) else {
        return false;
    };
    let Ok(mission) = crate::sim::scenario::paper_mission() else {
        return false;
    };
    let Ok(mut ap) = Autopilot::new(params, mission) else {
        return false;
    };
    let byte = |i: usize| f64::from(rest.get(i % rest.len().max(1)).copied().unwrap_or(0));
    for k in 0..250usize {
        let x = |j: usize| (byte(k * 7 + j) - 128.0) / 64.0;
        let m = Measurements {
            roll: x(0),
            pitch: x(1),
            yaw: x(2),
            rates: BodyRates {
                p: x(3),
                q: x(4),
                r: x(5),
            },
            ias: 22.0 + 10.0 * x(6),
            tas: 22.0 + 10.0 * x(6),
            accel_x: x(7),
            position: Ne::new(100.0 * x(8), 100.0 * x(9)),
            altitude: 20.0 + 10.0 * x(10),
            velocity: Ne::new(22.0, x(11)),
            climb_rate: x(12),
        };
        let a = ap.step(&m, 0.004);
        assert!(
            a.left_aileron.is_finite() && a.throttle.is_finite(),
            "non-finite command"
        );
    }
    true
}

/// The `--fault` and `--wind` grammars.
pub fn fault_wind_grammar(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let _ = text.parse::<plant_sim::Fault>();
    if let Ok(w) = text.parse::<plant_sim::WindConfig>() {
        assert!(w.steady_ned.iter().all(|v| v.is_finite()), "wind {w:?}");
    }
}

/// A bus map against the bench DBC.
pub fn busmap(data: &[u8]) {
    let Some(db) = bench_db() else { return };
    let text = String::from_utf8_lossy(data);
    let _ = dbc::BusMap::from_str_named(&text, "fuzz.toml", db);
}

/// Frames in 13-byte records (flags, ID little endian, up to 8 data bytes;
/// standard or extended IDs) through the gateway's receive path.
pub fn frame_receive_e2e(data: &[u8]) {
    static CODEC: OnceLock<Option<BusCodec>> = OnceLock::new();
    let Some(codec) = CODEC
        .get_or_init(|| {
            let db = bench_db()?.clone();
            let map = dbc::BusMap::from_str_named(dbc::busmap::BENCH_BUSMAP, "busmap", &db).ok()?;
            Some(BusCodec::new(db, &map, |_| true))
        })
        .as_ref()
    else {
        return;
    };
    let mut c = codec.clone();
    let mut out = ChannelValues::default();
    for chunk in data.chunks(13) {
        if chunk.len() < 5 {
            break;
        }
        let extended = chunk[0] & 1 == 1;
        let raw = u32::from_le_bytes([chunk[1], chunk[2], chunk[3], chunk[4]]);
        let id = if extended {
            raw & 0x1FFF_FFFF
        } else {
            raw & 0x7FF
        };
        let f = RxFrame {
            frame: dbc::Frame::new(id, extended, &chunk[5..]),
            time: 1.0,
        };
        let _ = c.receive(&f, &mut out);
    }
}
