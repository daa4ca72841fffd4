//! CAN traffic logs in `candump -L` format (`(sec.usec) iface ID#DATA`,
//! replayable with `canplayer -I FILE`), and `hil replay`: a log decoded
//! through the DBC to recompute the flight's metrics.

use std::fmt::Write as _;
use std::path::Path;

use controller::{FlightPhase, Ne};
use dbc::{Database, Frame};

use crate::bus::port::RxFrame;
use crate::error::GatewayError;
use crate::sim::scenario::paper_mission_with_loiter;

/// Appends one `candump -L` line for `f` on interface `iface`.
pub fn append_line(s: &mut String, f: &RxFrame, iface: &str) {
    let t = f.time.max(0.0);
    let sec = t.floor() as u64;
    let usec = ((t - t.floor()) * 1e6).round().min(999_999.0) as u64;
    let _ = writeln!(s, "({sec:010}.{usec:06}) {iface} {}", f.frame);
}

/// Writes frames as a candump log on interface `iface`.
pub fn write(path: &Path, frames: &[RxFrame], iface: &str) -> Result<(), GatewayError> {
    let mut s = String::with_capacity(frames.len() * 40);
    for f in frames {
        append_line(&mut s, f, iface);
    }
    std::fs::write(path, s).map_err(|e| GatewayError::io(path, "write", e))
}

/// How one candump line was read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LogLine {
    /// A classic data frame.
    Frame(RxFrame),
    /// A line without a frame (blank or a comment).
    Nothing,
    /// An error frame (`candump -e`: the ID carries CAN_ERR_FLAG).
    ErrorFrame,
    /// A CAN FD frame (`ID##FLAGS DATA`).
    FdFrame,
    /// A remote frame (`ID#R`).
    RemoteFrame,
}

/// Reads one candump line (`n` is its 1-based number, for errors).
pub fn parse_line(line: &str, file: &str, n: usize) -> Result<LogLine, GatewayError> {
    let l = line.trim();
    if l.is_empty() || l.starts_with('#') {
        return Ok(LogLine::Nothing);
    }
    let bad = |message: String| GatewayError::LogSyntax {
        file: file.to_string(),
        line: n,
        message,
    };
    let t = l
        .strip_prefix('(')
        .and_then(|r| r.split_once(')'))
        .and_then(|(ts, _)| ts.parse::<f64>().ok())
        .filter(|t| t.is_finite())
        .ok_or_else(|| bad(format!("expected `(sec.usec) iface ID#DATA`, got `{l}`")))?;
    if let Some((id, data)) = l.split_whitespace().find_map(|t| t.split_once('#')) {
        if data.starts_with('#') {
            return Ok(LogLine::FdFrame);
        }
        if data.starts_with(['R', 'r']) {
            return Ok(LogLine::RemoteFrame);
        }
        // CAN_ERR_FLAG (0x20000000) in an 8-digit ID marks an error frame.
        if id.len() == 8 && u32::from_str_radix(id, 16).is_ok_and(|v| v & 0x2000_0000 != 0) {
            return Ok(LogLine::ErrorFrame);
        }
    }
    let frame = Frame::parse(l).map_err(|e| bad(e.to_string()))?;
    Ok(LogLine::Frame(RxFrame { frame, time: t }))
}

/// Parses a whole candump log; an unparseable line is an error naming it.
/// Error, CAN FD and remote frames are left out.
pub fn parse(text: &str, file: &str) -> Result<Vec<RxFrame>, GatewayError> {
    let mut v = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if let LogLine::Frame(f) = parse_line(line, file, n + 1)? {
            v.push(f);
        }
    }
    Ok(v)
}

/// Metrics recomputed from a log.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct ReplayMetrics {
    /// Data frames in the log.
    pub frames: usize,
    /// Frames the DBC does not know.
    pub unknown: usize,
    /// Error frames (`candump -e`), skipped.
    pub error_frames: usize,
    /// CAN FD and remote frames, skipped.
    pub fd_or_remote_frames: usize,
    /// Frames rejected by the E2E check (bad CRC, repeated, out of
    /// sequence), as the gateway rejects them; not used.
    pub e2e_rejected: usize,
    /// Frames with the wrong length for their message; not used.
    pub wrong_length: usize,
    /// A last line cut short (a log still being written or a crash), skipped.
    pub truncated_last_line: bool,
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
    pub smoothness: crate::sim::smoothness::Smoothness,
}

type SignalAt = (usize, usize);

/// The replay state: frames in, metrics out; constant memory whatever the
/// length of the log.
pub struct Replayer<'a> {
    db: &'a Database,
    mission: controller::Mission,
    m: ReplayMetrics,
    checkers: Vec<dbc::E2eChecker>,
    vals: Vec<f64>,
    roll: SignalAt,
    pitch: SignalAt,
    north: SignalAt,
    east: SignalAt,
    rsp: SignalAt,
    psp: SignalAt,
    leg: SignalAt,
    phase: SignalAt,
    crashed: SignalAt,
    cmds: [SignalAt; 4],
    gyro: [SignalAt; 3],
    limits: [f64; 4],
    smooth: crate::sim::smoothness::SmoothnessAccumulator,
    cmd: [f64; 4],
    rates: [f64; 3],
    in_window: bool,
    att: (f64, f64),
    pos: Ne,
    sums: [f64; 3],
}

impl<'a> Replayer<'a> {
    /// A replay of a flight of the paper's mission with `loiter_seconds`
    /// of loiter, through `db`.
    pub fn new(db: &'a Database, loiter_seconds: f64) -> Result<Self, GatewayError> {
        let mission = paper_mission_with_loiter(loiter_seconds)?;
        let idx = |m: &str, s: &str| -> Result<SignalAt, GatewayError> {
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
        let width = db
            .messages
            .iter()
            .map(|m| m.signals.len())
            .max()
            .unwrap_or(0);
        Ok(Self {
            db,
            mission,
            m: ReplayMetrics::default(),
            checkers: vec![dbc::E2eChecker::new(3); db.messages.len()],
            vals: vec![0.0; width],
            roll: idx("ATTITUDE", "ATT_Roll")?,
            pitch: idx("ATTITUDE", "ATT_Pitch")?,
            north: idx("GNSS_POS", "GPS_North")?,
            east: idx("GNSS_POS", "GPS_East")?,
            rsp: idx("GW_SETPOINTS", "GWS_RollSp")?,
            psp: idx("GW_SETPOINTS", "GWS_PitchSp")?,
            leg: idx("GW_SETPOINTS", "GWS_Leg")?,
            phase: idx("GW_SETPOINTS", "GWS_Phase")?,
            crashed: idx("PLANT_STATUS", "PS_Crashed")?,
            cmds,
            gyro: [
                idx("IMU_RATES", "IMU_P")?,
                idx("IMU_RATES", "IMU_Q")?,
                idx("IMU_RATES", "IMU_R")?,
            ],
            limits,
            smooth: crate::sim::smoothness::SmoothnessAccumulator::default(),
            cmd: [f64::NAN; 4],
            rates: [f64::NAN; 3],
            in_window: false,
            att: (f64::NAN, f64::NAN),
            pos: Ne::new(f64::NAN, f64::NAN),
            sums: [0.0; 3],
        })
    }

    /// Counts a line that carried no data frame.
    pub fn skip(&mut self, line: &LogLine) {
        match line {
            LogLine::ErrorFrame => self.m.error_frames += 1,
            LogLine::FdFrame | LogLine::RemoteFrame => self.m.fd_or_remote_frames += 1,
            LogLine::Frame(f) => self.push(f),
            LogLine::Nothing => {}
        }
    }

    /// One frame of the log.
    pub fn push(&mut self, f: &RxFrame) {
        self.m.frames += 1;
        let Some(mi) = self.db.index_of_id(f.frame.id, f.frame.extended) else {
            self.m.unknown += 1;
            return;
        };
        let msg = &self.db.messages[mi];
        let vals = &mut self.vals[..msg.signals.len()];
        if msg.decode(f.frame.payload(), vals).is_err() {
            self.m.wrong_length += 1;
            return;
        }
        if let Some((counter, crc_ok)) =
            msg.e2e_fields(f.frame.payload(), dbc::Crc8Variant::SaeJ1850)
            && !self.checkers[mi].check(counter, crc_ok).accepted()
        {
            self.m.e2e_rejected += 1;
            return;
        }
        let vals = &self.vals;
        if let Some(i) = self.cmds.iter().position(|c| c.0 == mi) {
            self.cmd[i] = vals[self.cmds[i].1].to_radians();
            // The rudder command closes each cycle's burst of commands.
            if i == 3 {
                self.smooth
                    .add(self.in_window, f.time, self.cmd, self.limits, self.rates);
            }
        } else if mi == self.gyro[0].0 {
            self.rates = self.gyro.map(|g| vals[g.1]);
        } else if mi == self.roll.0 {
            self.att = (vals[self.roll.1], vals[self.pitch.1]);
        } else if mi == self.north.0 {
            self.pos = Ne::new(vals[self.north.1], vals[self.east.1]);
        } else if mi == self.crashed.0 {
            self.m.crashed |= vals[self.crashed.1] > 0.5;
        } else if mi == self.rsp.0 {
            let ph = vals[self.phase.1] as u8;
            self.in_window = ph == FlightPhase::Cruise as u8;
            if ph == FlightPhase::Landed as u8 {
                self.m.landed = true;
            }
            if self.in_window && self.att.0.is_finite() && self.pos.n.is_finite() {
                self.m.window_samples += 1;
                self.sums[0] += (vals[self.rsp.1] - self.att.0).powi(2);
                self.sums[1] += (vals[self.psp.1] - self.att.1).powi(2);
                self.sums[2] += self
                    .mission
                    .path_error(vals[self.leg.1] as usize, self.pos)
                    .powi(2);
            }
        }
    }

    /// The metrics; an error when the log held no mission window (an empty
    /// log is not a perfect flight).
    pub fn finish(mut self) -> Result<ReplayMetrics, GatewayError> {
        let m = &mut self.m;
        if m.window_samples == 0 {
            return Err(GatewayError::NotAFlight(format!(
                "no setpoint samples in the mission window among {} frames \
                 ({} unknown): not a flight log, or the flight never reached point T",
                m.frames, m.unknown
            )));
        }
        let n = m.window_samples as f64;
        m.j_phi = (self.sums[0] / n).sqrt();
        m.j_theta = (self.sums[1] / n).sqrt();
        m.j_traj = (self.sums[2] / n).sqrt();
        m.smoothness = self.smooth.finish();
        Ok(self.m)
    }
}

/// Replays `frames` through `db` and recomputes the metrics of the flight
/// (mission with `loiter_seconds` of loiter, as flown).
pub fn replay(
    db: &Database,
    frames: &[RxFrame],
    loiter_seconds: f64,
) -> Result<ReplayMetrics, GatewayError> {
    let mut r = Replayer::new(db, loiter_seconds)?;
    for f in frames {
        r.push(f);
    }
    r.finish()
}

/// Replays a candump log file line by line (constant memory). Error, CAN
/// FD and remote frames are skipped and counted, so is a last line cut
/// short (with a warning in the result); any other malformed line is an
/// error naming it.
pub fn replay_file(
    db: &Database,
    path: &Path,
    loiter_seconds: f64,
) -> Result<ReplayMetrics, GatewayError> {
    use std::io::BufRead;
    let name = path.display().to_string();
    let ioerr = |e: std::io::Error| GatewayError::io(path, "read", e);
    let file = std::fs::File::open(path).map_err(ioerr)?;
    let mut reader = std::io::BufReader::new(file);
    let mut r = Replayer::new(db, loiter_seconds)?;
    let mut line = String::new();
    let mut n = 0usize;
    loop {
        line.clear();
        let mut bytes = Vec::new();
        if reader.read_until(b'\n', &mut bytes).map_err(ioerr)? == 0 {
            break;
        }
        n += 1;
        match String::from_utf8(bytes) {
            Ok(s) => line = s,
            Err(_) => {
                return Err(GatewayError::LogSyntax {
                    file: name,
                    line: n,
                    message: "not text (invalid UTF-8): not a candump -L log".into(),
                });
            }
        }
        // A last line without its newline was cut short (a log still being
        // written, or a crash): even when it parses, its data may be cut.
        if !line.ends_with('\n') {
            if !line.trim().is_empty() {
                r.m.truncated_last_line = true;
            }
            break;
        }
        r.skip(&parse_line(&line, &name, n)?);
    }
    r.finish()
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
    fn error_fd_and_remote_lines_are_classified_not_fatal() {
        let l = |s: &str| parse_line(s, "t", 1).expect(s);
        assert_eq!(
            l("(1.0) vcan0 20000004#0000000000000000"),
            LogLine::ErrorFrame
        );
        assert_eq!(l("(1.0) vcan0 123##1DEADBEEF"), LogLine::FdFrame);
        assert_eq!(l("(1.0) vcan0 123#R"), LogLine::RemoteFrame);
        assert_eq!(l("  "), LogLine::Nothing);
        assert!(matches!(l("(1.0) vcan0 123#DEAD"), LogLine::Frame(_)));
        assert!(parse_line("(1.0) vcan0 12#00", "t", 7).is_err());
        assert!(parse_line("(nan) vcan0 123#00", "t", 7).is_err());
    }

    /// The gateway discards frames that fail the E2E check; so does replay.
    #[test]
    fn replay_rejects_frames_with_a_bad_crc() {
        let db = match dbc::bench_database() {
            Ok(db) => db,
            Err(e) => panic!("{e}"),
        };
        let mi = db.index_of_name("ATTITUDE").unwrap_or(0);
        let m = &db.messages[mi];
        let mut vals = vec![0.0; m.signals.len()];
        vals[m.signal_index("ATT_Roll").unwrap_or(0)] = 0.1;
        let (mut f, _) = match m.encode(&vals, 1, dbc::Crc8Variant::SaeJ1850) {
            Ok(x) => x,
            Err(e) => panic!("{e}"),
        };
        f.data[2] ^= 0x55; // corrupt the payload, keep the CRC
        let mut r = match Replayer::new(&db, 60.0) {
            Ok(r) => r,
            Err(e) => panic!("{e}"),
        };
        r.push(&RxFrame {
            frame: f,
            time: 1.0,
        });
        assert_eq!(r.m.e2e_rejected, 1);
        assert!(r.att.0.is_nan(), "a rejected frame's values are not used");
    }

    #[test]
    fn a_truncated_last_line_is_skipped_and_other_bad_lines_are_errors() {
        let dir = std::env::temp_dir().join(format!("hil-replay-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let db = match dbc::bench_database() {
            Ok(db) => db,
            Err(e) => panic!("{e}"),
        };
        let cut = dir.join("cut.candump");
        let _ = std::fs::write(&cut, "(1.0) vcan0 110#00\n(1.1) vcan0 110#6C00FC");
        // no mission window in it, but the cut line is not the error
        let e = replay_file(&db, &cut, 60.0)
            .expect_err("no window")
            .to_string();
        assert!(e.contains("no setpoint samples"), "{e}");
        let mid = dir.join("mid.candump");
        let _ = std::fs::write(&mid, "(1.0) vcan0 1#00\n(1.1) vcan0 110#00\n");
        let e = replay_file(&db, &mid, 60.0)
            .expect_err("bad line")
            .to_string();
        assert!(e.contains("mid.candump:1"), "{e}");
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
