//! Vendor servos as independent CAN nodes, the stand-in for real hardware
//! that `hil servos` runs: each follows its own command frames with its
//! own dynamics ([`ServoModel`], deliberately not the plant's servo model)
//! and reports its shaft position at its own rate, as the profile's DBC and
//! bus map say (or, on DroneCAN, as the profile's servo nodes: each
//! actuator's `actuator.Status` and its node's heartbeat). A servo can be stuck, freed, silenced and resumed while it
//! runs: a stuck aileron is then a property of the hardware, not a plant
//! fault flag. One call of [`ServoNode::tick`] is one step of the servos'
//! clock; it allocates nothing.
//!
//! The dynamics of one servo, in servo-shaft angle: the command takes
//! effect after `latency_ms`; a `deadband_deg` around the last target
//! ignores smaller changes; the motor follows the target as a first-order
//! lag of `bandwidth_hz`, never faster than `rate_limit_dps`; the output
//! shaft follows the motor through `backlash_deg` of play; the report is
//! the shaft angle plus Gaussian noise, quantised to `quantisation_deg`,
//! sent every feedback period.

use std::path::Path;

use dbc::Surface;
use serde::{Deserialize, Serialize};

use crate::bus::codec::ChannelValues;
use crate::bus::port::CanPort;
use crate::node::dronecan_link::{Emulation, Role};
use crate::node::link::Link;
use crate::profile::calibration::Calibration;
use crate::profile::{Bus, Profile};

/// A servo model file (TOML), every field optional.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServoModel {
    /// No-load speed (°/s of shaft).
    pub rate_limit_dps: f64,
    /// Bandwidth of the position loop (Hz): a first-order lag.
    pub bandwidth_hz: f64,
    /// Command changes smaller than this are ignored (° of shaft).
    pub deadband_deg: f64,
    /// Play between motor and output shaft (°).
    pub backlash_deg: f64,
    /// Feedback rate (Hz); 0: the DBC's cycle time of the feedback frame.
    pub feedback_hz: f64,
    /// Resolution of the reported position (°).
    pub quantisation_deg: f64,
    /// From command frame to motion (ms).
    pub latency_ms: f64,
    /// Standard deviation of the reported position (°).
    pub noise_deg: f64,
}

impl Default for ServoModel {
    /// A typical digital servo on CAN: 0.15 s per 60° (400 °/s), an 8 Hz
    /// position loop, 0.2° deadband, 0.3° of gear play, 12-bit feedback
    /// (0.088°) at the DBC's rate with 0.05° of noise, 3 ms of latency.
    fn default() -> Self {
        Self {
            rate_limit_dps: 400.0,
            bandwidth_hz: 8.0,
            deadband_deg: 0.2,
            backlash_deg: 0.3,
            feedback_hz: 0.0,
            quantisation_deg: 0.088,
            latency_ms: 3.0,
            noise_deg: 0.05,
        }
    }
}

impl ServoModel {
    /// Reads a servo model file; what it omits keeps the default.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read servo model {}: {e}", path.display()))?;
        let m: ServoModel =
            toml::from_str(&text).map_err(|e| format!("servo model {}: {e}", path.display()))?;
        m.validate()
            .map_err(|e| format!("servo model {}: {e}", path.display()))?;
        Ok(m)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            (
                "rate_limit_dps",
                self.rate_limit_dps,
                self.rate_limit_dps > 0.0,
            ),
            (
                "bandwidth_hz",
                self.bandwidth_hz,
                self.bandwidth_hz > 0.0 && self.bandwidth_hz <= 100.0,
            ),
            (
                "deadband_deg",
                self.deadband_deg,
                (0.0..10.0).contains(&self.deadband_deg),
            ),
            (
                "backlash_deg",
                self.backlash_deg,
                (0.0..10.0).contains(&self.backlash_deg),
            ),
            (
                "feedback_hz",
                self.feedback_hz,
                (0.0..=1000.0).contains(&self.feedback_hz),
            ),
            (
                "quantisation_deg",
                self.quantisation_deg,
                (0.0..5.0).contains(&self.quantisation_deg),
            ),
            (
                "latency_ms",
                self.latency_ms,
                // the commands waiting out the latency fit the ring at 250 Hz
                (0.0..200.0).contains(&self.latency_ms),
            ),
            (
                "noise_deg",
                self.noise_deg,
                (0.0..5.0).contains(&self.noise_deg),
            ),
        ];
        for (name, v, ok) in checks {
            if !(v.is_finite() && ok) {
                return Err(format!("`{name}` = {v} is out of range"));
            }
        }
        Ok(())
    }
}

/// A command to the running servos (typed on `hil servos`' standard input).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ServoCommand {
    /// The surface is held at this deflection (rad) whatever is commanded.
    Stuck(Surface, f64),
    /// A stuck surface moves again.
    Free(Surface),
    /// The servo stops reporting (its feedback frames stop).
    Silent(Surface),
    /// The servo reports again.
    Resume(Surface),
}

impl ServoCommand {
    /// The surface it acts on.
    pub fn surface(&self) -> Surface {
        match *self {
            ServoCommand::Stuck(s, _)
            | ServoCommand::Free(s)
            | ServoCommand::Silent(s)
            | ServoCommand::Resume(s) => s,
        }
    }
}

impl std::str::FromStr for ServoCommand {
    type Err = String;
    fn from_str(line: &str) -> Result<Self, String> {
        let grammar = "expected `stuck SURFACE DEG`, `free SURFACE`, `silent SURFACE` or `resume SURFACE` (SURFACE: left_aileron, right_aileron, elevator, rudder)";
        let mut it = line.split_whitespace();
        let (verb, name) = (it.next(), it.next());
        let surface = match name.map(|n| (n, Surface::from_name(n))) {
            Some((_, Some(s))) => s,
            Some((n, None)) if matches!(verb, Some("stuck" | "free" | "silent" | "resume")) => {
                return Err(format!("`{n}` is not a surface: {grammar}"));
            }
            _ => return Err(format!("`{line}`: {grammar}")),
        };
        let c = match (verb, it.next()) {
            (Some("stuck"), Some(deg)) => {
                let d: f64 = deg
                    .parse()
                    .ok()
                    .filter(|d: &f64| d.is_finite() && d.abs() <= 90.0)
                    .ok_or_else(|| format!("`{deg}` is not an angle in degrees (±90)"))?;
                ServoCommand::Stuck(surface, d.to_radians())
            }
            (Some("free"), None) => ServoCommand::Free(surface),
            (Some("silent"), None) => ServoCommand::Silent(surface),
            (Some("resume"), None) => ServoCommand::Resume(surface),
            _ => return Err(format!("`{line}`: {grammar}")),
        };
        if it.next().is_some() {
            return Err(format!("`{line}`: {grammar}"));
        }
        Ok(c)
    }
}

/// Commands held back by the latency: a fixed ring.
const PENDING: usize = 64;

/// One emulated servo.
#[derive(Debug, Clone)]
struct Servo {
    surface: Surface,
    /// Feedback message index and period (s).
    message: usize,
    period: f64,
    next_report: f64,
    /// (arrival time, shaft command rad), oldest first.
    pending: [(f64, f64); PENDING],
    head: usize,
    len: usize,
    target: f64,
    motor: f64,
    shaft: f64,
    rate: f64,
    stuck: Option<f64>,
    silent: bool,
    rng: plant_sim::rng::Rng,
    /// The reported deflection is this times the real one (1: as the
    /// profile says).
    gain: f64,
}

/// The servos of one `hil servos` process.
pub struct ServoNode {
    model: ServoModel,
    codec: Link,
    cal: Calibration,
    rx: ChannelValues,
    out: ChannelValues,
    servos: Vec<Servo>,
}

impl ServoNode {
    /// The servos of `surfaces` (bit = bus order) of `profile`'s airframe,
    /// with `model`'s dynamics; `seed` seeds the feedback noise. On a DBC
    /// bus each reports in its feedback frame (an error if the bus map
    /// gives it none); on DroneCAN each is its profile node's actuator,
    /// sending `actuator.Status` (at the profile's `servo_status` rate
    /// unless the model says otherwise) and its node's `NodeStatus`, and
    /// answering `GetNodeInfo`.
    pub fn new(
        profile: &Profile,
        surfaces: u8,
        model: ServoModel,
        seed: u64,
    ) -> Result<Self, String> {
        model.validate()?;
        let chosen = |s: Surface| surfaces & (1 << s.index()) != 0;
        let mut codec = Link::new(profile, Role::Plant, |c| {
            Surface::ALL.iter().any(|s| chosen(*s) && c == s.command())
        });
        if let Link::DroneCan(l) = &mut codec {
            l.set_emulation(Emulation::servos(surfaces));
        }
        let mut rng = plant_sim::rng::Rng::new(seed);
        let mut servos = Vec::new();
        for s in Surface::ALL.into_iter().filter(|s| chosen(*s)) {
            let (message, native_period) = match &profile.bus {
                Bus::Dbc(d) => {
                    let r = d.map.route(s.position()).ok_or_else(|| {
                        format!(
                            "the bus map routes no `{}`: {} has no feedback frame to send",
                            s.position().name(),
                            s.name()
                        )
                    })?;
                    let cyc = d.db.messages[r.message].cycle_ms.unwrap_or(20.0);
                    (r.message, cyc / 1000.0)
                }
                Bus::DroneCan(d) => (0, 1.0 / d.rates.servo_status),
            };
            let period = if model.feedback_hz > 0.0 {
                1.0 / model.feedback_hz
            } else {
                native_period
            };
            // the servo rests at the profile's neutral: its trim
            let neutral = profile.calibration[s.index()].trim;
            servos.push(Servo {
                surface: s,
                message,
                period,
                next_report: period * (s.index() as f64 + 1.0) / 5.0,
                pending: [(0.0, 0.0); PENDING],
                head: 0,
                len: 0,
                target: neutral,
                motor: neutral,
                shaft: neutral,
                rate: 0.0,
                stuck: None,
                silent: false,
                rng: rng.fork(),
                gain: 1.0,
            });
        }
        if servos.is_empty() {
            return Err("no servo to emulate".into());
        }
        Ok(Self {
            model,
            codec,
            cal: profile.calibration,
            rx: ChannelValues::default(),
            out: ChannelValues::default(),
            servos,
        })
    }

    /// Surface `s`'s servo reports `k` times its deflection (as a servo
    /// whose profile has the wrong feedback sign or scale would); `false`
    /// if that surface is not emulated here.
    pub fn set_feedback_gain(&mut self, s: Surface, k: f64) -> bool {
        let Some(v) = self.servos.iter_mut().find(|v| v.surface == s) else {
            return false;
        };
        v.gain = k;
        true
    }

    /// Applies a command; `false` if that surface is not emulated here.
    pub fn command(&mut self, c: ServoCommand) -> bool {
        let s = c.surface();
        let cal = self.cal[s.index()];
        let Some(v) = self.servos.iter_mut().find(|v| v.surface == s) else {
            return false;
        };
        match c {
            ServoCommand::Stuck(_, delta) => v.stuck = Some(cal.to_servo(delta)),
            ServoCommand::Free(_) => v.stuck = None,
            ServoCommand::Silent(_) => v.silent = true,
            ServoCommand::Resume(_) => v.silent = false,
        }
        true
    }

    /// One step of `dt` seconds at `now` (s, the servos' clock): commands
    /// in, dynamics, feedback out when due.
    pub fn tick(&mut self, port: &mut impl CanPort, now: f64, dt: f64) {
        // a new command is a new frame, whatever its stamp says (the
        // lockstep gateway's clock stands still before the launch)
        let fresh = self.codec.drain(port, &mut self.rx, dt, |_, _, _, _| {});
        let m = self.model;
        let latency = m.latency_ms / 1000.0;
        let deadband = m.deadband_deg.to_radians();
        let play = m.backlash_deg.to_radians() / 2.0;
        let rate_max = m.rate_limit_dps.to_radians();
        let omega = std::f64::consts::TAU * m.bandwidth_hz;
        for v in &mut self.servos {
            let c = v.surface.command();
            let t = self.rx.time(c);
            if fresh && t > f64::NEG_INFINITY {
                if v.len == PENDING {
                    // full: the oldest takes effect early rather than never
                    let cmd = v.pending[v.head].1;
                    v.head = (v.head + 1) % PENDING;
                    v.len -= 1;
                    if cmd.is_finite() && (cmd - v.target).abs() > deadband {
                        v.target = cmd;
                    }
                }
                let slot = (v.head + v.len) % PENDING;
                v.pending[slot] = (now, self.rx.get(c));
                v.len += 1;
            }
            // the newest command older than the latency takes effect
            while v.len > 0 && v.pending[v.head].0 <= now - latency {
                let cmd = v.pending[v.head].1;
                v.head = (v.head + 1) % PENDING;
                v.len -= 1;
                if cmd.is_finite() && (cmd - v.target).abs() > deadband {
                    v.target = cmd;
                }
            }
            let before = v.shaft;
            match v.stuck {
                Some(at) => {
                    v.shaft = at;
                    v.motor = at;
                }
                None => {
                    // the exact step of the first-order lag (stable at any
                    // bandwidth), then the rate limit
                    let step = (v.target - v.motor) * (1.0 - (-omega * dt).exp());
                    v.motor += step.clamp(-rate_max * dt, rate_max * dt);
                    if v.motor - v.shaft > play {
                        v.shaft = v.motor - play;
                    } else if v.shaft - v.motor > play {
                        v.shaft = v.motor + play;
                    }
                }
            }
            v.rate = (v.shaft - before) / dt.max(1e-9);
        }
        self.report(port, now);
        if let Link::DroneCan(l) = &mut self.codec {
            l.tick_nodes(port, now, now);
        }
    }

    fn report(&mut self, port: &mut impl CanPort, now: f64) {
        let m = self.model;
        let q = m.quantisation_deg.to_radians();
        let noise = m.noise_deg.to_radians();
        for k in 0..self.servos.len() {
            let v = &mut self.servos[k];
            if now < v.next_report {
                continue;
            }
            v.next_report += v.period;
            if v.next_report < now {
                v.next_report = now + v.period; // after a stall: no burst
            }
            if v.silent {
                continue;
            }
            let s = v.surface;
            let cal = self.cal[s.index()];
            let measured = v.shaft + noise * v.rng.normal();
            let measured = if q > 0.0 {
                (measured / q).round() * q
            } else {
                measured
            };
            // what the servo reports of its shaft, as the profile says
            // this airframe's servos report
            let fb = cal.feedback_of(v.gain * cal.servo_to_surface(measured));
            // a stuck servo fights its load: stall current, and the
            // overload bit (1) of the bench's status byte
            let loaded = v.stuck.is_some_and(|at| (v.target - at).abs() > 0.02);
            let current = 0.1 + 0.2 * v.rate.abs() + if loaded { 2.5 } else { 0.0 };
            let o = &mut self.out;
            o.set(s.position(), fb, now);
            o.set(s.current(), current, now);
            o.set(s.temperature(), 30.0, now);
            o.set(s.status(), if loaded { 2.0 } else { 0.0 }, now);
            let (message, rate) = (v.message, v.rate);
            match &mut self.codec {
                Link::Dbc(codec) => {
                    if let Some(f) = codec.encode(message, &self.out) {
                        port.send(&f, now);
                    }
                }
                // DroneCAN's status has no current: a loaded servo says so
                // in its power rating
                Link::DroneCan(l) => {
                    let power = if loaded { 100 } else { (current * 10.0) as u8 };
                    l.send_servo_status(s, fb, rate, power, port, now);
                }
            }
        }
    }

    /// The surfaces emulated (bit = bus order).
    pub fn surfaces(&self) -> u8 {
        self.servos
            .iter()
            .fold(0, |m, v| m | (1 << v.surface.index()))
    }

    /// Each emulated servo's shaft angle (rad), for tests.
    pub fn shafts(&self) -> impl Iterator<Item = (Surface, f64)> + '_ {
        self.servos.iter().map(|v| (v.surface, v.shaft))
    }

    /// What was received of the command frames.
    pub fn rx_stats(&self) -> &crate::bus::codec::RxStats {
        self.codec.stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_parse_and_bad_ones_say_the_grammar() {
        assert_eq!(
            "stuck left_aileron 10".parse(),
            Ok(ServoCommand::Stuck(
                Surface::LeftAileron,
                10f64.to_radians()
            ))
        );
        assert_eq!(
            "free rudder".parse(),
            Ok(ServoCommand::Free(Surface::Rudder))
        );
        assert_eq!(
            "silent elevator".parse(),
            Ok(ServoCommand::Silent(Surface::Elevator))
        );
        assert_eq!(
            " resume  elevator ".parse(),
            Ok(ServoCommand::Resume(Surface::Elevator))
        );
        for bad in [
            "stuck left_aileron",
            "stuck flap 3",
            "stuck left_aileron ten",
            "stuck left_aileron 200",
            "free rudder now",
            "wiggle rudder",
            "",
        ] {
            let e = bad.parse::<ServoCommand>().expect_err(bad);
            assert!(e.contains("expected") || e.contains("angle"), "{bad}: {e}");
        }
    }

    #[test]
    fn a_model_out_of_range_is_refused_by_field() {
        assert!(ServoModel::default().validate().is_ok());
        let bad = ServoModel {
            bandwidth_hz: 0.0,
            ..ServoModel::default()
        };
        assert!(bad.validate().expect_err("0 Hz").contains("bandwidth_hz"));
        let bad = ServoModel {
            latency_ms: f64::NAN,
            ..ServoModel::default()
        };
        assert!(bad.validate().expect_err("NaN").contains("latency_ms"));
    }
}
