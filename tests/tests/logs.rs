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
    let bytes = ulog::encode(&r.samples, "test");
    let f = ulog::parse(&bytes).expect("parses");
    assert_eq!(f.info.get("sys_name").map(String::as_str), Some("test"));
    let att = f.data.get("hil_attitude").expect("hil_attitude");
    assert_eq!(att.len(), r.samples.len());
    let fields = &f.formats["hil_attitude"];
    assert_eq!(fields[0], ("uint64_t".to_string(), "timestamp".to_string()));
    let roll = fields.iter().position(|(_, n)| n == "roll").expect("roll");
    for (row, s) in att.iter().zip(&r.samples).step_by(97) {
        assert_eq!(row[0], (s.t * 1e6).round());
        assert!((row[roll] - s.state().roll).abs() < 1e-6);
    }
    for t in gateway::record::fields::ULOG_TOPICS {
        assert_eq!(f.data.get(t).map(Vec::len), Some(r.samples.len()), "{t}");
    }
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
