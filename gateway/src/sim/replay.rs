//! `hil replay`: a candump log decoded through the profile's DBC and bus
//! map, frame by frame in constant memory, to recompute the flight's
//! metrics (J_Φ, J_Θ, J_traj from the logged setpoints, attitude and GNSS
//! position; actuator activity from the command frames). E2E is checked
//! as the gateway checks it.
//!
//! Logs of both bench layouts replay: the 2.0 DBC carries the GNSS
//! position geodetically (`GNSS_LAT`, `GNSS_LON`), the 1.0 DBC in local
//! metres (`GNSS_POS`, 0x140, which 2.0 no longer uses); every other
//! message is the same. A `GNSS_POS` frame is decoded with the embedded
//! 1.0 definition.

use std::path::Path;

use controller::{FlightPhase, MapProjection, Ne};
use dbc::busmap::Route;
use dbc::{Channel, Database, Message, Surface};

use crate::bus::candump::{LogLine, parse_line};
use crate::bus::frames::{GatewaySetpoints, Layout, PlantStatus};
use crate::bus::port::RxFrame;
use crate::error::GatewayError;
use crate::profile::Profile;
use crate::profile::calibration::Calibration;
use crate::sim::metrics::TrackingErrors;

/// Where a channel sits: its message, its signal and the unit conversion.
#[derive(Debug, Clone, Copy)]
struct Tap {
    message: usize,
    signal: usize,
    route: Route,
}

impl Tap {
    fn of(profile: &Profile, c: Channel) -> Result<Self, GatewayError> {
        let d = profile.dbc()?;
        let route = d.map.route(c).ok_or_else(|| {
            GatewayError::Dbc(dbc::DbcError::Invalid {
                file: d.busmap_file.clone(),
                message: format!("replay needs the channel `{}`", c.name()),
            })
        })?;
        Ok(Self {
            message: route.message,
            signal: route.signal,
            route: *route,
        })
    }

    fn read(&self, vals: &[f64]) -> f64 {
        self.route.to_si(vals[self.signal])
    }
}

/// The bench 1.0 `GNSS_POS` message and its north and east signals.
fn v1_gnss_pos() -> Option<(Message, usize, usize)> {
    let db = Database::from_str_named(dbc::BENCH_DBC_V1, "dbc/hil-v1.dbc").ok()?;
    let m = db.by_name("GNSS_POS")?.clone();
    let (n, e) = (m.signal_index("GPS_North")?, m.signal_index("GPS_East")?);
    Some((m, n, e))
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
    /// RMS cross-track error (m): J_traj without its along-track part.
    #[serde(rename = "J_xtrack")]
    pub j_xtrack: f64,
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
    attitude: [Tap; 2],
    /// Latitude and longitude (2.0 layout), and the projection about home.
    geodetic: Option<([Tap; 2], MapProjection)>,
    /// North and east (a profile of the 1.0 layout).
    local: Option<[Tap; 2]>,
    /// The 1.0 `GNSS_POS` definition and its checker, for 1.0 logs.
    v1: Option<(Message, usize, usize, dbc::E2eChecker)>,
    /// A fix's latitude waiting for its longitude.
    lat: f64,
    setpoints: Layout<4>,
    plant_status: Layout<5>,
    cmds: [Tap; 4],
    cal: Calibration,
    gyro: [Tap; 3],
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
    /// A replay of a flight of `profile`'s airframe and mission.
    pub fn new(profile: &'a Profile) -> Result<Self, GatewayError> {
        let d = profile.dbc()?;
        let db = &d.db;
        let tap = |c| Tap::of(profile, c);
        let geodetic = match (d.map.route(Channel::GnssLat), d.map.route(Channel::GnssLon)) {
            (Some(_), Some(_)) => Some((
                [tap(Channel::GnssLat)?, tap(Channel::GnssLon)?],
                MapProjection::new(profile.home.lat, profile.home.lon),
            )),
            _ => None,
        };
        let local = match (
            d.map.route(Channel::GnssNorth),
            d.map.route(Channel::GnssEast),
        ) {
            (Some(_), Some(_)) => Some([tap(Channel::GnssNorth)?, tap(Channel::GnssEast)?]),
            _ => None,
        };
        // The deflection limits are the calibration's.
        let limits = profile.calibration.map(|c| c.max.min(-c.min));
        let width = db.widest_message();
        Ok(Self {
            db,
            mission: profile.mission,
            m: ReplayMetrics::default(),
            checkers: vec![dbc::E2eChecker::new(3); db.messages.len()],
            vals: vec![0.0; width],
            attitude: [tap(Channel::AttRoll)?, tap(Channel::AttPitch)?],
            geodetic,
            local,
            v1: v1_gnss_pos().map(|(m, n, e)| (m, n, e, dbc::E2eChecker::new(3))),
            lat: f64::NAN,
            setpoints: GatewaySetpoints::layout(db)?,
            plant_status: PlantStatus::layout(db)?,
            cmds: [
                tap(Surface::LeftAileron.command())?,
                tap(Surface::RightAileron.command())?,
                tap(Surface::Elevator.command())?,
                tap(Surface::Rudder.command())?,
            ],
            cal: profile.calibration,
            gyro: [
                tap(Channel::GyroP)?,
                tap(Channel::GyroQ)?,
                tap(Channel::GyroR)?,
            ],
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

    /// A frame of the 1.0 layout's `GNSS_POS`, if this is one.
    fn push_v1_position(&mut self, f: &RxFrame) -> bool {
        let Some((m, n, e, checker)) = self.v1.as_mut() else {
            return false;
        };
        if f.frame.id != m.id || f.frame.extended != m.extended {
            return false;
        }
        let vals = &mut self.vals[..m.signals.len()];
        if m.decode(f.frame.payload(), vals).is_err() {
            self.m.wrong_length += 1;
        } else if let Some((counter, crc_ok)) =
            m.e2e_fields(f.frame.payload(), dbc::Crc8Variant::SaeJ1850)
            && !checker.check(counter, crc_ok).accepted()
        {
            self.m.e2e_rejected += 1;
        } else {
            self.pos = Ne::new(vals[*n], vals[*e]);
        }
        true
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
            if !self.push_v1_position(f) {
                self.m.unknown += 1;
            }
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
        if self.cmds.iter().any(|c| c.message == mi) {
            // A message may carry several surfaces' commands.
            for (k, c) in self.cmds.iter().enumerate() {
                if c.message == mi {
                    self.cmd[k] = self.cal[k].servo_to_surface(c.read(vals));
                }
            }
            // The rudder's command closes each cycle's burst.
            if self.cmds[3].message == mi {
                self.smooth
                    .add(self.in_window, f.time, self.cmd, self.limits, self.rates);
            }
        } else if mi == self.gyro[0].message {
            self.rates = self.gyro.map(|g| g.read(vals));
        } else if mi == self.attitude[0].message {
            self.att = (self.attitude[0].read(vals), self.attitude[1].read(vals));
        } else if let Some(([lat, lon], proj)) = self.geodetic
            && (mi == lat.message || mi == lon.message)
        {
            if mi == lat.message {
                self.lat = lat.read(vals);
            }
            if mi == lon.message && self.lat.is_finite() {
                self.pos = proj.project(self.lat.to_degrees(), lon.read(vals).to_degrees());
            }
        } else if let Some([n, e]) = self.local
            && mi == n.message
        {
            self.pos = Ne::new(n.read(vals), e.read(vals));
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
                self.errors.add(
                    sp.roll_sp - self.att.0,
                    sp.pitch_sp - self.att.1,
                    self.mission.path_errors(usize::from(sp.leg), self.pos),
                );
            }
        }
    }

    /// The metrics; an error when the log held no mission window (an empty
    /// log is not a perfect flight).
    pub fn finish(mut self) -> Result<ReplayMetrics, GatewayError> {
        let m = &mut self.m;
        if m.window_samples == 0 && m.frames > 0 && m.unknown == m.frames {
            return Err(GatewayError::NotAFlight(format!(
                "none of the {} frames is a message of the profile's DBC: was the flight made with another airframe (`--profile`)?",
                m.frames
            )));
        }
        if m.window_samples == 0 {
            return Err(GatewayError::NotAFlight(format!(
                "no setpoint samples in the mission window among {} frames \
                 ({} unknown): not a flight log, or the flight never reached point T",
                m.frames, m.unknown
            )));
        }
        (m.j_phi, m.j_theta, m.j_traj) = self.errors.rms();
        m.j_xtrack = self.errors.cross_track_rms();
        m.smoothness = self.smooth.finish();
        Ok(self.m)
    }
}

/// Replays `frames` of a flight of `profile` and recomputes its metrics.
pub fn replay(profile: &Profile, frames: &[RxFrame]) -> Result<ReplayMetrics, GatewayError> {
    let mut r = Replayer::new(profile)?;
    for f in frames {
        r.push(f);
    }
    r.finish()
}

/// The longest line a candump log may have (bytes).
const MAX_LINE: usize = 4096;

/// Replays a candump log file line by line (constant memory). Error, CAN
/// FD and remote frames are skipped and counted, so is a last line cut
/// short (with a warning in the result); any other malformed line is an
/// error naming it.
pub fn replay_file(profile: &Profile, path: &Path) -> Result<ReplayMetrics, GatewayError> {
    use std::io::{BufRead, Read};
    let name = path.display().to_string();
    let ioerr = |e: std::io::Error| GatewayError::io(path, "cannot read it", e);
    let file =
        std::fs::File::open(path).map_err(|e| GatewayError::io(path, "cannot open it", e))?;
    let mut reader = std::io::BufReader::new(file);
    let mut r = Replayer::new(profile)?;
    let mut line = String::new();
    let mut n = 0usize;
    loop {
        line.clear();
        let mut bytes = Vec::new();
        // A candump line is under 100 bytes: a longer one is not a log,
        // and reading it whole could take any amount of memory.
        let got = (&mut reader)
            .take(MAX_LINE as u64 + 1)
            .read_until(b'\n', &mut bytes)
            .map_err(ioerr)?;
        if got == 0 {
            break;
        }
        n += 1;
        if bytes.len() > MAX_LINE {
            return Err(GatewayError::LogSyntax {
                file: name,
                line: n,
                message: format!("longer than {MAX_LINE} bytes: not a candump -L log"),
            });
        }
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
        let p = Profile::bench().expect("bench profile");
        let e = replay(&p, &[]).expect_err("empty log");
        assert!(e.to_string().contains("no setpoint samples"), "{e}");
    }

    /// The gateway discards frames that fail the E2E check; so does replay.
    #[test]
    fn replay_rejects_frames_with_a_bad_crc() {
        let p = Profile::bench().expect("bench profile");
        let db = &p.dbc().expect("dbc").db;
        let mi = db.index_of_name("ATTITUDE").unwrap_or(0);
        let m = &db.messages[mi];
        let mut vals = vec![0.0; m.signals.len()];
        vals[m.signal_index("ATT_Roll").unwrap_or(0)] = 0.1;
        let (mut f, _) = match m.encode(&vals, 1, dbc::Crc8Variant::SaeJ1850) {
            Ok(x) => x,
            Err(e) => panic!("{e}"),
        };
        f.data[2] ^= 0x55; // corrupt the payload, keep the CRC
        let mut r = Replayer::new(&p).expect("replayer");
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
        let p = Profile::bench().expect("bench profile");
        let cut = dir.join("cut.candump");
        let _ = std::fs::write(&cut, "(1.0) vcan0 110#00\n(1.1) vcan0 110#6C00FC");
        // no mission window in it, but the cut line is not the error
        let e = replay_file(&p, &cut).expect_err("no window").to_string();
        assert!(e.contains("no setpoint samples"), "{e}");
        let mid = dir.join("mid.candump");
        let _ = std::fs::write(&mid, "(1.0) vcan0 1#00\n(1.1) vcan0 110#00\n");
        let e = replay_file(&p, &mid).expect_err("bad line").to_string();
        assert!(e.contains("mid.candump:1"), "{e}");
    }
}
