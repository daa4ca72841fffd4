//! The fuzz corpora (`fuzz/corpus/<target>/`) replayed through the same
//! input surfaces as the fuzz targets, on every test run: a smoke run of
//! each target without libFuzzer, so an input that once found a bug, or
//! covered a path, keeps being checked in CI.

use std::path::PathBuf;

fn corpus(target: &str) -> Vec<Vec<u8>> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    let v: Vec<Vec<u8>> = files.iter().filter_map(|p| std::fs::read(p).ok()).collect();
    assert!(!v.is_empty(), "empty corpus {}", dir.display());
    v
}

#[test]
fn candump_replay_corpus() {
    let db = dbc::bench_database().expect("bench db");
    for data in corpus("candump_replay") {
        let text = String::from_utf8_lossy(&data);
        let mut r = gateway::candump_log::Replayer::new(&db, 60.0).expect("replayer");
        for (n, line) in text.lines().enumerate() {
            if let Ok(l) = gateway::candump_log::parse_line(line, "corpus", n + 1) {
                r.skip(&l);
            }
        }
        let _ = r.finish();
    }
}

#[test]
fn ulog_reader_corpus() {
    for data in corpus("ulog_reader") {
        let _ = gateway::ulog::parse(&data);
    }
}

#[test]
fn params_autopilot_corpus() {
    use controller::{Autopilot, AutopilotParams, Measurements, Ne};
    let mut flown = 0;
    for data in corpus("params_autopilot") {
        let split = data.iter().position(|b| *b == 0).unwrap_or(data.len());
        let (toml, rest) = data.split_at(split);
        let Ok(text) = std::str::from_utf8(toml) else {
            continue;
        };
        let Ok(params) = AutopilotParams::from_toml_str(text) else {
            continue;
        };
        let mission = gateway::scenario::paper_mission().expect("mission");
        let Ok(mut ap) = Autopilot::new(params, mission) else {
            continue;
        };
        let byte = |i: usize| rest.get(i % rest.len().max(1)).copied().unwrap_or(0) as f64;
        for k in 0..250usize {
            let x = |j: usize| (byte(k * 7 + j) - 128.0) / 64.0;
            let m = Measurements {
                roll: x(0),
                pitch: x(1),
                yaw: x(2),
                rates: controller::BodyRates {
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
            assert!(a.left_aileron.is_finite() && a.throttle.is_finite());
        }
        flown += 1;
    }
    assert!(flown > 0, "no valid parameter file in the corpus");
}

#[test]
fn fault_wind_grammar_corpus() {
    for data in corpus("fault_wind_grammar") {
        let text = String::from_utf8_lossy(&data);
        let _ = text.parse::<plant_sim::Fault>();
        if let Ok(w) = text.parse::<plant_sim::WindConfig>() {
            assert!(w.steady_ned.iter().all(|v| v.is_finite()));
        }
    }
}

#[test]
fn busmap_corpus() {
    let db = dbc::bench_database().expect("bench db");
    for data in corpus("busmap") {
        let text = String::from_utf8_lossy(&data);
        let _ = dbc::BusMap::from_str_named(&text, "corpus.toml", &db);
    }
}

#[test]
fn frame_receive_e2e_corpus() {
    use gateway::bus_codec::{BusCodec, ChannelValues};
    let db = dbc::bench_database().expect("bench db");
    let map = dbc::BusMap::from_str_named(dbc::busmap::BENCH_BUSMAP, "busmap", &db).expect("map");
    let codec = BusCodec::new(db, &map, |_| true);
    for data in corpus("frame_receive_e2e") {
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
            let f = gateway::can_bus::RxFrame {
                frame: dbc::Frame::new(id, extended, &chunk[5..]),
                time: 1.0,
            };
            let _ = c.receive(&f, &mut out);
        }
    }
}
