//! `hil replay`: a candump log decoded through the DBC, frame by frame in
//! constant memory, to recompute the flight's metrics (J_Φ, J_Θ, J_traj
//! from the logged setpoints, attitude and GNSS position; actuator
//! activity from the command frames). E2E is checked as the gateway
//! checks it.

use std::path::Path;

use controller::{FlightPhase, Ne};
use dbc::Database;

use crate::bus::candump::{LogLine, parse_line};
use crate::bus::frames::{GatewaySetpoints, Layout, PlantStatus};
use crate::bus::port::RxFrame;
use crate::error::GatewayError;
use crate::sim::metrics::TrackingErrors;
use crate::sim::scenario::paper_mission_with_loiter;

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

/// The replay state: frames in, metrics out; constant memory whatever the
/// length of the log.
pub struct Replayer<'a> {
    db: &'a Database,
    mission: controller::Mission,
    m: ReplayMetrics,
    checkers: Vec<dbc::E2eChecker>,
    vals: Vec<f64>,
    attitude: Layout<2>,
    position: Layout<2>,
    setpoints: Layout<4>,
    plant_status: Layout<5>,
    cmds: [Layout<1>; 4],
    gyro: Layout<3>,
    limits: [f64; 4],
    smooth: crate::sim::smoothness::SmoothnessAccumulator,
    cmd: [f64; 4],
    rates: [f64; 3],
    in_window: bool,
    att: (f64, f64),
    pos: Ne,
    errors: TrackingErrors,
}

impl<'a> Replayer<'a> {
    /// A replay of a flight of the paper's mission with `loiter_seconds`
    /// of loiter, through `db`.
    pub fn new(db: &'a Database, loiter_seconds: f64) -> Result<Self, GatewayError> {
        let mission = paper_mission_with_loiter(loiter_seconds)?;
        let cmds = [
            Layout::find(db, "SERVO_CMD_LA", ["LA_PosCmd"])?,
            Layout::find(db, "SERVO_CMD_RA", ["RA_PosCmd"])?,
            Layout::find(db, "SERVO_CMD_EL", ["EL_PosCmd"])?,
            Layout::find(db, "SERVO_CMD_RU", ["RU_PosCmd"])?,
        ];
        // The deflection limits are the command signals' ranges.
        let limits = cmds.map(|l| {
            let sig = &db.messages[l.message].signals[l.signals[0]];
            sig.max
                .unwrap_or(30.0)
                .abs()
                .min(sig.min.unwrap_or(-30.0).abs())
                .to_radians()
        });
        let width = db.widest_message();
        Ok(Self {
            db,
            mission,
            m: ReplayMetrics::default(),
            checkers: vec![dbc::E2eChecker::new(3); db.messages.len()],
            vals: vec![0.0; width],
            attitude: Layout::find(db, "ATTITUDE", ["ATT_Roll", "ATT_Pitch"])?,
            position: Layout::find(db, "GNSS_POS", ["GPS_North", "GPS_East"])?,
            setpoints: GatewaySetpoints::layout(db)?,
            plant_status: PlantStatus::layout(db)?,
            cmds,
            gyro: Layout::find(db, "IMU_RATES", ["IMU_P", "IMU_Q", "IMU_R"])?,
            limits,
            smooth: crate::sim::smoothness::SmoothnessAccumulator::default(),
            cmd: [f64::NAN; 4],
            rates: [f64::NAN; 3],
            in_window: false,
            att: (f64::NAN, f64::NAN),
            pos: Ne::new(f64::NAN, f64::NAN),
            errors: TrackingErrors::default(),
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
        if let Some(i) = self.cmds.iter().position(|c| c.message == mi) {
            self.cmd[i] = self.cmds[i].read(vals)[0].to_radians();
            // The rudder command closes each cycle's burst of commands.
            if i == 3 {
                self.smooth
                    .add(self.in_window, f.time, self.cmd, self.limits, self.rates);
            }
        } else if mi == self.gyro.message {
            self.rates = self.gyro.read(vals);
        } else if mi == self.attitude.message {
            let [roll, pitch] = self.attitude.read(vals);
            self.att = (roll, pitch);
        } else if mi == self.position.message {
            let [n, e] = self.position.read(vals);
            self.pos = Ne::new(n, e);
        } else if mi == self.plant_status.message {
            self.m.crashed |= PlantStatus::from_values(self.plant_status.read(vals)).crashed;
        } else if mi == self.setpoints.message {
            let sp = GatewaySetpoints::from_values(self.setpoints.read(vals));
            self.in_window = sp.phase == FlightPhase::Cruise as u8;
            if sp.phase == FlightPhase::Landed as u8 {
                self.m.landed = true;
            }
            if self.in_window && self.att.0.is_finite() && self.pos.n.is_finite() {
                self.m.window_samples += 1;
                let path_error = self.mission.path_error(usize::from(sp.leg), self.pos);
                self.errors.add(
                    sp.roll_sp - self.att.0,
                    sp.pitch_sp - self.att.1,
                    path_error,
                );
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
        (m.j_phi, m.j_theta, m.j_traj) = self.errors.rms();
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
    let ioerr = |e: std::io::Error| GatewayError::io(path, "cannot read it", e);
    let file =
        std::fs::File::open(path).map_err(|e| GatewayError::io(path, "cannot open it", e))?;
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
}
