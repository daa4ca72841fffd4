//! Flight logs: the ULog file of a flight parsed back by a reader written
//! from the specification, and the candump log round-tripped and replayed
//! through the DBC to recompute the metrics.

use controller::AutopilotParams;
use gateway::bus::candump as candump_log;
use gateway::out::ulog;
use gateway::sim::lockstep::{RunnerOptions, fly};
use gateway::sim::scenario::RunSpec;

fn flight() -> gateway::sim::lockstep::FlightResult {
    let spec = RunSpec {
        adaptive: true,
        ..RunSpec::nominal(2)
    };
    match fly(
        &spec,
        &AutopilotParams::default(),
        RunnerOptions {
            capture_frames: true,
            ..RunnerOptions::default()
        },
    ) {
        Ok(r) => r,
        Err(e) => panic!("flight: {e}"),
    }
}

#[test]
fn ulog_of_a_flight_parses_back() {
    let r = flight();
    let profile = gateway::profile::Profile::bench().expect("bench profile");
    let meta = ulog::UlogMeta {
        has_truth: true,
        ..ulog::UlogMeta::new("test", profile.home, AutopilotParams::default())
    };
    let bytes = ulog::encode(&r.samples, meta);
    let f = ulog::parse(&bytes).expect("parses");
    assert_eq!(f.info.get("sys_name").map(String::as_str), Some("test"));
    let att = f.data.get("vehicle_attitude").expect("vehicle_attitude");
    assert_eq!(att.len(), r.samples.len());
    let fields = &f.formats["vehicle_attitude"];
    assert_eq!(fields[0], ("uint64_t".to_string(), "timestamp".to_string()));
    let q = |n: &str| fields.iter().position(|(_, f)| f == n).expect("q");
    let (q0, q1, q2, q3) = (q("q[0]"), q("q[1]"), q("q[2]"), q("q[3]"));
    for (row, s) in att.iter().zip(&r.samples).step_by(97) {
        assert_eq!(row[0], (s.t * 1e6).round());
        let roll = (2.0 * (row[q0] * row[q1] + row[q2] * row[q3]))
            .atan2(1.0 - 2.0 * (row[q1] * row[q1] + row[q2] * row[q2]));
        assert!(
            (roll - s.measured.roll).abs() < 1e-5,
            "{roll} vs {}",
            s.measured.roll
        );
    }
    // the truth in the groundtruth topic
    let gt = f
        .column("vehicle_local_position_groundtruth", "x")
        .expect("gt");
    for (x, s) in gt.iter().zip(&r.samples).step_by(101) {
        assert!((x - s.state().pos[0]).abs() < 1e-3);
    }
    // the position topics start with the first fix
    let positioned = r
        .samples
        .iter()
        .filter(|s| s.measured.pos[0].is_finite() && s.measured.pos[1].is_finite())
        .count();
    for t in ulog::topic_names(true) {
        let n = f.data.get(t).map_or(0, Vec::len);
        match t {
            // at 1 Hz and on every change
            "vehicle_status"
            | "failsafe_flags"
            | "position_setpoint_triplet"
            | "cpuload"
            | "vehicle_imu_status" => {
                assert!(n > 10 && n < r.samples.len(), "{t}: {n}");
            }
            "vehicle_local_position" | "vehicle_global_position" | "vehicle_gps_position" => {
                assert!(positioned > 1000, "{positioned} samples with a position");
                assert_eq!(n, positioned, "{t}");
            }
            // one row per power-module sample (10 Hz), from the first on
            "battery_status" => {
                let mut heard: Vec<f64> = r
                    .samples
                    .iter()
                    .filter(|s| s.power.connected)
                    .map(|s| s.power.sample_t)
                    .collect();
                heard.dedup();
                let expect = r.sim_time * 10.0;
                assert!(
                    (heard.len() as f64 - expect).abs() < 0.05 * expect,
                    "{} battery samples in {} s",
                    heard.len(),
                    r.sim_time
                );
                assert_eq!(n, heard.len(), "{t}");
            }
            _ => assert_eq!(n, r.samples.len(), "{t}"),
        }
    }
    // the battery: the charge drawn only grows, the charge left stays in
    // 0..1 and falls, the pack's voltage is a 12-cell LiPo's
    let drawn = f.column("battery_status", "discharged_mah").expect("drawn");
    assert!(
        drawn.windows(2).all(|w| w[1] >= w[0]),
        "discharged_mah falls"
    );
    assert!(
        drawn.last().copied().unwrap_or(0.0) > 100.0,
        "{:?}",
        drawn.last()
    );
    let left = f.column("battery_status", "remaining").expect("remaining");
    assert!(left.iter().all(|v| (0.0..=1.0).contains(v)));
    assert!(
        left.last() < left.first(),
        "{:?} .. {:?}",
        left.first(),
        left.last()
    );
    let volts = f.column("battery_status", "voltage_v").expect("voltage");
    assert!(volts.iter().all(|v| (12.0 * 3.6..=12.0 * 4.2).contains(v)));
    // corrupt the magic: rejected
    let mut bad = bytes.clone();
    bad[0] = b'X';
    assert!(ulog::parse(&bad).is_err());
}

#[test]
fn candump_log_round_trips_and_replays_to_the_flight_metrics() {
    let r = flight();
    assert!(r.frames.len() > 100_000, "{} frames", r.frames.len());
    let dir = std::env::temp_dir().join(format!("hil-logs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("flight.candump");
    candump_log::write(&path, &r.frames, "vcan0").expect("write");
    let text = std::fs::read_to_string(&path).expect("read");
    let back = candump_log::parse(&text, "flight.candump").expect("parse");
    assert_eq!(back.len(), r.frames.len());
    assert!(
        back.iter()
            .zip(&r.frames)
            .all(|(a, b)| a.frame == b.frame && (a.time - b.time).abs() < 1e-6)
    );
    let profile = gateway::profile::Profile::bench().expect("bench profile");
    let m = gateway::sim::replay::replay(&profile, &back).expect("replay");
    assert_eq!(m.unknown, 0);
    assert!(m.landed && !m.crashed);
    // the replay uses the logged (measured) attitude and GNSS position, the
    // lockstep metrics the true state: close, not equal
    let j = &r.metrics;
    assert!(
        (m.j_phi / j.j_phi - 1.0).abs() < 0.25,
        "J_phi replay {} vs {}",
        m.j_phi,
        j.j_phi
    );
    assert!(
        (m.j_traj / j.j_traj - 1.0).abs() < 0.6,
        "J_traj replay {} vs {}",
        m.j_traj,
        j.j_traj
    );
    assert!(
        m.window_samples > 50 * 60,
        "the 50 Hz setpoints cover the loiter"
    );
}

/// A log of the bench DBC 1.0 (GNSS position in metres from the field,
/// `GNSS_POS` 0x140) still replays. The flight's geodetic frames are
/// rewritten into the 1.0 layout (north/east about home, encoded with the
/// embedded 1.0 DBC, E2E counters in sequence) and both logs replay to
/// the same metrics within the two layouts' quantisation.
#[test]
fn a_log_of_the_1_0_layout_replays_like_the_2_0_log() {
    let r = flight();
    let profile = gateway::profile::Profile::bench().expect("bench profile");
    let db = &profile.dbc().expect("dbc").db;
    let v1 = dbc::Database::from_str_named(dbc::BENCH_DBC_V1, "hil-v1.dbc").expect("1.0 DBC");
    let (lat_m, lon_m) = (
        db.by_name("GNSS_LAT").expect("GNSS_LAT"),
        db.by_name("GNSS_LON").expect("GNSS_LON"),
    );
    let pos_m = v1.by_name("GNSS_POS").expect("GNSS_POS");
    let proj = controller::MapProjection::new(profile.home.lat, profile.home.lon);
    let mut lat = f64::NAN;
    let mut counter = 0u8;
    let mut old = Vec::with_capacity(r.frames.len());
    for f in &r.frames {
        let id = f.frame.id;
        if id == lat_m.id {
            let mut v = vec![0.0; lat_m.signals.len()];
            lat_m.decode(f.frame.payload(), &mut v).expect("lat");
            lat = v[lat_m.signal_index("GLA_Lat").expect("GLA_Lat")];
        } else if id == lon_m.id {
            let mut v = vec![0.0; lon_m.signals.len()];
            lon_m.decode(f.frame.payload(), &mut v).expect("lon");
            let lon = v[lon_m.signal_index("GLO_Lon").expect("GLO_Lon")];
            let alt = v[lon_m.signal_index("GLO_AltAmsl").expect("alt")];
            let ne = proj.project(lat, lon);
            let mut w = vec![0.0; pos_m.signals.len()];
            w[pos_m.signal_index("GPS_North").expect("n")] = ne.n;
            w[pos_m.signal_index("GPS_East").expect("e")] = ne.e;
            w[pos_m.signal_index("GPS_Down").expect("d")] = profile.home.alt_amsl - alt;
            let (frame, _) = pos_m
                .encode(&w, counter, dbc::Crc8Variant::SaeJ1850)
                .expect("encode 1.0");
            counter = (counter + 1) % 15;
            old.push(gateway::bus::port::RxFrame {
                frame,
                time: f.time,
            });
        } else {
            old.push(*f);
        }
    }
    assert!(
        old.iter().any(|f| f.frame.id == 0x140),
        "1.0 frames written"
    );
    assert!(!old.iter().any(|f| f.frame.id == lat_m.id));
    let new = gateway::sim::replay::replay(&profile, &r.frames).expect("2.0 log");
    let was = gateway::sim::replay::replay(&profile, &old).expect("1.0 log");
    assert_eq!(was.unknown, 0, "every 1.0 frame is known");
    assert_eq!(was.e2e_rejected, 0);
    assert!(was.landed && new.landed);
    assert_eq!(was.window_samples, new.window_samples);
    assert!(
        (was.j_phi - new.j_phi).abs() < 1e-9,
        "attitude frames are the same"
    );
    assert!(
        (was.j_traj / new.j_traj - 1.0).abs() < 0.02,
        "J_traj 1.0 {} vs 2.0 {}",
        was.j_traj,
        new.j_traj
    );
}
