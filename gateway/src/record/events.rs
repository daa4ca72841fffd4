//! What changed between two flight records, as the messages a pilot
//! reads: arming, mode and phase changes, the failsafe, flagged surfaces
//! and plant faults. The ULog writes them as logged messages, MAVLink as
//! STATUSTEXT; both use the syslog severities (0 emergency … 7 debug)
//! that ULog and MAVLink share.

use controller::{FlightPhase, Mode};

use super::{FlightRecord, RecordStatus};

/// Severities (MAV_SEVERITY, ULog log levels as numbers).
pub mod severity {
    /// Action required now.
    pub const CRITICAL: u8 = 2;
    /// An error.
    pub const ERROR: u8 = 3;
    /// A warning.
    pub const WARNING: u8 = 4;
    /// Normal but significant.
    pub const NOTICE: u8 = 5;
    /// Informational.
    pub const INFO: u8 = 6;
}

/// One message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Event {
    /// Syslog severity (see [`severity`]).
    pub severity: u8,
    /// The text (ASCII, at most a line).
    pub text: String,
}

fn ev(severity: u8, text: impl Into<String>) -> Event {
    Event {
        severity,
        text: text.into(),
    }
}

/// The names (underscores as spaces) of the bits set in `mask`, bit i
/// naming `names[i]`.
fn names_in(mask: u8, names: impl Iterator<Item = &'static str>) -> String {
    let v: Vec<String> = names
        .enumerate()
        .filter(|(i, _)| mask & (1 << i) != 0)
        .map(|(_, n)| n.replace('_', " "))
        .collect();
    v.join(", ")
}

/// The surfaces set in `mask` (bus order), by name.
pub fn surface_names(mask: u8) -> String {
    names_in(mask, dbc::Surface::ALL.iter().map(|s| s.name()))
}

fn plant_channel_names(mask: u8) -> String {
    names_in(mask, plant_sim::Channel::ALL.iter().map(|c| c.name()))
}

/// Compares each record with the previous one.
///
/// Until every sensor has been heard once the supervisor holds its
/// failsafe (nothing measured yet): that start-up wait is one NOTICE
/// ("waiting for sensor data", then "sensors live"), not a CRITICAL
/// failsafe and its mode changes.
#[derive(Debug, Clone, Default)]
pub struct EventTracker {
    prev: Option<(RecordStatus, Mode, FlightPhase)>,
    sensors_live: bool,
    waiting_said: bool,
}

impl EventTracker {
    /// Whether every sensor has been heard once (the start-up wait is
    /// over): a failsafe from now on is a real one.
    pub fn sensors_live(&self) -> bool {
        self.sensors_live
    }
}

impl EventTracker {
    /// The events of `s` against the previous record (the first record
    /// is compared with a disarmed, healthy mission start).
    pub fn update(&mut self, s: &FlightRecord) -> Vec<Event> {
        let (st, mode, phase) = (s.status, s.telemetry.mode, s.telemetry.phase);
        let (mut pst, mut pmode, pphase) =
            self.prev
                .unwrap_or((RecordStatus::default(), Mode::Mission, phase));
        self.prev = Some((st, mode, phase));
        let mut out = Vec::new();
        if !self.sensors_live {
            if st.failsafe {
                if !self.waiting_said {
                    self.waiting_said = true;
                    out.push(ev(severity::NOTICE, "Waiting for sensor data"));
                }
                if st.armed != pst.armed {
                    out.push(ev(
                        severity::NOTICE,
                        if st.armed { "Armed" } else { "Disarmed" },
                    ));
                }
                return out;
            }
            // The start-up wait is over: its failsafe and the mode it
            // forced are not events.
            self.sensors_live = true;
            if self.waiting_said {
                out.push(ev(severity::NOTICE, "Sensors live"));
            }
            pst.failsafe = false;
            pmode = mode;
        }
        if st.armed != pst.armed {
            out.push(ev(
                severity::NOTICE,
                if st.armed { "Armed" } else { "Disarmed" },
            ));
        }
        if mode != pmode {
            let sev = if mode == Mode::Failsafe {
                severity::CRITICAL
            } else {
                severity::NOTICE
            };
            out.push(ev(sev, format!("Mode: {pmode:?} -> {mode:?}")));
        }
        if phase != pphase {
            out.push(ev(
                severity::INFO,
                format!("Phase: {pphase:?} -> {phase:?}"),
            ));
        }
        if st.failsafe != pst.failsafe {
            out.push(if st.failsafe {
                ev(severity::CRITICAL, "Failsafe: a sensor message timed out")
            } else {
                ev(severity::NOTICE, "Failsafe cleared: sensors back")
            });
        }
        let changes = [
            (
                st.faulty & !pst.faulty,
                severity::ERROR,
                "Surface flagged faulty",
            ),
            (
                pst.faulty & !st.faulty,
                severity::NOTICE,
                "Surface no longer flagged",
            ),
            (
                st.hw_silent & !pst.hw_silent,
                severity::CRITICAL,
                "Hardware servo silent (the plant holds it)",
            ),
            (
                pst.hw_silent & !st.hw_silent,
                severity::NOTICE,
                "Hardware servo answers again",
            ),
        ];
        for (mask, sev, what) in changes {
            if mask != 0 {
                out.push(ev(sev, format!("{what}: {}", surface_names(mask))));
            }
        }
        let newp = st.plant_faults & !pst.plant_faults;
        if newp != 0 {
            let names = plant_channel_names(newp);
            out.push(ev(
                severity::WARNING,
                format!("Plant fault injected on: {names}"),
            ));
        }
        out
    }
}
