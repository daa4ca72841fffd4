//! CAN traffic logs in `candump -L` format (`(sec.usec) iface ID#DATA`,
//! replayable with `canplayer -I FILE`), and `hil replay`: a log decoded
//! through the DBC to recompute the flight's metrics.

use std::fmt::Write as _;
use std::path::Path;

use controller::{FlightPhase, Ne};
use dbc::{Database, Frame};

use crate::can_bus::RxFrame;
use crate::error::GatewayError;
use crate::scenario::paper_mission_with_loiter;

/// Writes frames as a candump log on interface `iface`.
pub fn write(path: &Path, frames: &[RxFrame], iface: &str) -> Result<(), GatewayError> {
    let mut s = String::with_capacity(frames.len() * 40);
    for f in frames {
        let t = f.time.max(0.0);
        let sec = t.floor() as u64;
        let usec = ((t - t.floor()) * 1e6).round().min(999_999.0) as u64;
        let _ = writeln!(s, "({sec:010}.{usec:06}) {iface} {}", f.frame);
    }
    std::fs::write(path, s).map_err(|e| GatewayError::Output {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// Parses a candump log; an unparseable line is an error naming it.
pub fn parse(text: &str, file: &str) -> Result<Vec<RxFrame>, GatewayError> {
    let mut v = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let bad = |m: String| GatewayError::Output {
            path: format!("{file}:{}", n + 1),
            message: m,
        };
        let t = l
            .strip_prefix('(')
            .and_then(|r| r.split_once(')'))
            .and_then(|(ts, _)| ts.parse::<f64>().ok())
            .ok_or_else(|| bad(format!("expected `(sec.usec) iface ID#DATA`, got `{l}`")))?;
        let frame = Frame::parse(l).map_err(|e| bad(e.to_string()))?;
        v.push(RxFrame { frame, time: t });
    }
    Ok(v)
}

/// Metrics recomputed from a log.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct ReplayMetrics {
    /// Frames in the log.
    pub frames: usize,
    /// Frames the DBC does not know.
    pub unknown: usize,
    /// Setpoint samples in the mission window.
    pub window_samples: usize,
    /// RMS bank setpoint error (rad), setpoints against the logged attitude.
    #[serde(rename = "J_phi")]
    pub j_phi: f64,
    /// RMS elevation setpoint error (rad).
    #[serde(rename = "J_theta")]
    pub j_theta: f64,
    /// RMS distance of the logged GNSS position to the path (m).
    #[serde(rename = "J_traj")]
    pub j_traj: f64,
    /// The gateway reported the landed phase.
    pub landed: bool,
    /// The plant reported a crash.
    pub crashed: bool,
    /// Actuator activity (from the SERVO_CMD_* frames) and body-rate
    /// roughness (from IMU_RATES, measured rates) over the window; not
    /// normalised (a log holds one flight).
    pub smoothness: crate::smoothness::Smoothness,
}

/// Replays `frames` through `db` and recomputes the metrics of the flight
/// (mission with `loiter_seconds` of loiter, as flown).
pub fn replay(
    db: &Database,
    frames: &[RxFrame],
    loiter_seconds: f64,
) -> Result<ReplayMetrics, GatewayError> {
    let mission = paper_mission_with_loiter(loiter_seconds)?;
    let idx = |m: &str, s: &str| -> Result<(usize, usize), GatewayError> {
        let mi = db
            .index_of_name(m)
            .ok_or_else(|| GatewayError::Dbc(dbc::DbcError::UnknownMessage(m.into())))?;
        let si = db.messages[mi].signal_index(s).ok_or_else(|| {
            GatewayError::Dbc(dbc::DbcError::UnknownSignal {
                message: m.into(),
                signal: s.into(),
            })
        })?;
        Ok((mi, si))
    };
    let roll = idx("ATTITUDE", "ATT_Roll")?;
    let pitch = idx("ATTITUDE", "ATT_Pitch")?;
    let north = idx("GNSS_POS", "GPS_North")?;
    let east = idx("GNSS_POS", "GPS_East")?;
    let rsp = idx("GW_SETPOINTS", "GWS_RollSp")?;
    let psp = idx("GW_SETPOINTS", "GWS_PitchSp")?;
    let leg = idx("GW_SETPOINTS", "GWS_Leg")?;
    let phase = idx("GW_SETPOINTS", "GWS_Phase")?;
    let crashed = idx("PLANT_STATUS", "PS_Crashed")?;
    let cmds = [
        idx("SERVO_CMD_LA", "LA_PosCmd")?,
        idx("SERVO_CMD_RA", "RA_PosCmd")?,
        idx("SERVO_CMD_EL", "EL_PosCmd")?,
        idx("SERVO_CMD_RU", "RU_PosCmd")?,
    ];
    // The deflection limits are the command signals' ranges.
    let limits = cmds.map(|(mi, si)| {
        let sig = &db.messages[mi].signals[si];
        sig.max
            .unwrap_or(30.0)
            .abs()
            .min(sig.min.unwrap_or(-30.0).abs())
            .to_radians()
    });
    let gyro = [
        idx("IMU_RATES", "IMU_P")?,
        idx("IMU_RATES", "IMU_Q")?,
        idx("IMU_RATES", "IMU_R")?,
    ];
    let mut smooth = crate::smoothness::SmoothnessAccumulator::default();
    let mut cmd = [f64::NAN; 4];
    let mut rates = [f64::NAN; 3];
    let mut in_window = false;
    let mut m = ReplayMetrics {
        frames: frames.len(),
        ..Default::default()
    };
    let (mut r, mut p, mut pos) = (f64::NAN, f64::NAN, Ne::new(f64::NAN, f64::NAN));
    let (mut s_phi, mut s_theta, mut s_traj) = (0.0, 0.0, 0.0);
    let mut vals = vec![
        0.0;
        db.messages
            .iter()
            .map(|m| m.signals.len())
            .max()
            .unwrap_or(0)
    ];
    for f in frames {
        let Some(mi) = db.index_of_id(f.frame.id, f.frame.extended) else {
            m.unknown += 1;
            continue;
        };
        let msg = &db.messages[mi];
        if msg
            .decode(f.frame.payload(), &mut vals[..msg.signals.len()])
            .is_err()
        {
            continue;
        }
        if let Some(i) = cmds.iter().position(|c| c.0 == mi) {
            cmd[i] = vals[cmds[i].1].to_radians();
            // The rudder command closes each cycle's burst of commands.
            if i == 3 {
                smooth.add(in_window, f.time, cmd, limits, rates);
            }
        } else if mi == gyro[0].0 {
            rates = gyro.map(|g| vals[g.1]);
        } else if mi == roll.0 {
            r = vals[roll.1];
            p = vals[pitch.1];
        } else if mi == north.0 {
            pos = Ne::new(vals[north.1], vals[east.1]);
        } else if mi == crashed.0 {
            m.crashed |= vals[crashed.1] > 0.5;
        } else if mi == rsp.0 {
            let ph = vals[phase.1] as u8;
            in_window = ph == FlightPhase::Cruise as u8;
            if ph == FlightPhase::Landed as u8 {
                m.landed = true;
            }
            if ph == FlightPhase::Cruise as u8 && r.is_finite() && pos.n.is_finite() {
                m.window_samples += 1;
                s_phi += (vals[rsp.1] - r).powi(2);
                s_theta += (vals[psp.1] - p).powi(2);
                s_traj += mission.path_error(vals[leg.1] as usize, pos).powi(2);
            }
        }
    }
    if m.window_samples == 0 {
        return Err(GatewayError::Output {
            path: "replay".into(),
            message: format!(
                "no setpoint samples in the mission window among {} frames \
                 ({} unknown): not a flight log, or the flight never reached point T",
                m.frames, m.unknown
            ),
        });
    }
    let n = m.window_samples as f64;
    m.j_phi = (s_phi / n).sqrt();
    m.j_theta = (s_theta / n).sqrt();
    m.j_traj = (s_traj / n).sqrt();
    m.smoothness = smooth.finish();
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_without_a_mission_window_is_an_error_not_a_perfect_flight() {
        let db = match dbc::bench_database() {
            Ok(db) => db,
            Err(e) => panic!("{e}"),
        };
        let e = replay(&db, &[], 60.0).expect_err("empty log");
        assert!(e.to_string().contains("no setpoint samples"), "{e}");
    }

    #[test]
    fn log_round_trips() {
        let frames = vec![
            RxFrame {
                frame: Frame::new(0x110, false, &[1, 2, 3, 4, 5, 6, 7, 8]),
                time: 12.345678,
            },
            RxFrame {
                frame: Frame::new(0x1ABC_DEF0, true, &[0xFF]),
                time: 13.0,
            },
        ];
        let dir = std::env::temp_dir().join(format!("hil-candump-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let path = dir.join("t.candump");
        write(&path, &frames, "vcan0").expect("write");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(
            text.lines().next(),
            Some("(0000000012.345678) vcan0 110#0102030405060708")
        );
        let back = parse(&text, "t.candump").expect("parse");
        assert_eq!(back.len(), 2);
        assert_eq!(back[0].frame, frames[0].frame);
        assert_eq!(back[1].frame, frames[1].frame);
        assert!((back[0].time - 12.345678).abs() < 1e-9);
        let e = parse("(1.0) vcan0 123#0\n", "x")
            .expect_err("odd hex")
            .to_string();
        assert!(e.contains("x:1"), "{e}");
    }
}
