//! The plant as CAN nodes: receives servo and ESC commands, emits sensor
//! frames and servo/ESC feedback at the DBC's cycle times. One call of
//! [`PlantNode::tick`] is one physics step.

use controller::{MapProjection, Ne};
use dbc::{Channel, GnssLayout, Surface};

use crate::bus::frames::{Layout, PlantStatus};
use crate::profile::calibration::Calibration;
use crate::profile::{Bus, Profile};
use plant_sim::{Plant, SurfaceCommands};

use crate::bus::codec::{ChannelValues, RxOutcome, is_command};
use crate::bus::port::CanPort;
use crate::node::dronecan_link::Role;
use crate::node::link::Link;

/// A periodic transmission, sent at the physics ticks `phase + k·period_ticks`.
#[derive(Debug, Clone, Copy)]
struct TxSlot {
    message: usize,
    period_ticks: u64,
    /// The surface whose servo this message reports, if it is feedback.
    servo: Option<Surface>,
    /// The next tick at which the message is due (starts at its phase,
    /// then advances by its period: no division per tick).
    next: u64,
}

impl TxSlot {
    /// Whether the message is sent at physics tick `tick`.
    fn due(&self, tick: u64) -> bool {
        self.next == tick
    }
}

/// The transmit schedule: the slots, and the earliest tick any is due.
#[derive(Debug, Clone)]
struct TxSchedule {
    slots: Vec<TxSlot>,
    /// The smallest `next` of the slots (`u64::MAX` without slots).
    next: u64,
}

impl Default for TxSchedule {
    fn default() -> Self {
        Self {
            slots: Vec::new(),
            next: u64::MAX,
        }
    }
}

impl TxSchedule {
    /// Adds a slot first due at `phase` (< `period_ticks`).
    fn push(&mut self, message: usize, period_ticks: u64, servo: Option<Surface>, phase: u64) {
        self.slots.push(TxSlot {
            message,
            period_ticks,
            servo,
            next: phase,
        });
        self.next = self.slots.iter().map(|s| s.next).min().unwrap_or(u64::MAX);
    }

    /// Whether anything is due at `tick`.
    fn any_due(&self, tick: u64) -> bool {
        self.next == tick
    }

    /// Moves every slot due at `tick` to its next period (called once per
    /// tick at which something was due).
    fn advance(&mut self, tick: u64) {
        let mut next = u64::MAX;
        for s in &mut self.slots {
            if s.next == tick {
                s.next += s.period_ticks;
            }
            next = next.min(s.next);
        }
        self.next = next;
    }
}

/// The plant behind its CAN interface.
pub struct PlantNode {
    plant: Plant,
    codec: Link,
    rx: ChannelValues,
    out: ChannelValues,
    tx: TxSchedule,
    tick: u64,
    cmd: SurfaceCommands,
    /// The ESC is armed by the latest command.
    armed: bool,
    /// The ESC has been armed once (the catapult fired).
    launched: bool,
    require_arm: bool,
    status: Option<Layout<5>>,
    scratch: Vec<f64>,
    /// The airframe's servos as they really are.
    cal: Calibration,
    /// Home, when the GNSS position goes out geodetic.
    geodetic: Option<(MapProjection, f64)>,
    /// The last GNSS position converted, and its lat/lon (rad).
    gnss_cache: ([f64; 2], [f64; 2]),
    /// The safety switch: its "arm" value, if the airframe has one, and
    /// whether it is held.
    safety: Option<(f64, bool)>,
}

/// The plant's active faults as the `PLANT_STATUS` mask: one bit per
/// channel in [`plant_sim::Channel::ALL`] order.
pub fn faults_mask(a: &plant_sim::faults::ActiveFaults) -> u8 {
    plant_sim::Channel::ALL
        .iter()
        .enumerate()
        .fold(0u8, |m, (i, c)| m | (u8::from(a.on_channel(*c)) << i))
}

impl PlantNode {
    /// Wraps `plant` as the airframe of `profile`: its DBC and bus map, its
    /// servos' calibration (the plant's truth: a profile that differs from
    /// the gateway's is a mis-configured airframe), home and safety switch.
    pub fn new(plant: Plant, profile: &Profile) -> Self {
        let codec = Link::new(profile, Role::Plant, is_command);
        let dt_ms = plant.dt() * 1000.0;
        let mut tx = TxSchedule::default();
        let mut status = None;
        let mut longest = 8;
        let mut gnss_layout = Some(GnssLayout::Geodetic);
        if let (Link::Dbc(codec), Bus::Dbc(d)) = (&codec, &profile.bus) {
            let map = &d.map;
            for i in codec.messages_with(|c| !is_command(c)) {
                let m = &codec.database().messages[i];
                let Some(cyc) = m.cycle_ms else { continue };
                let period_ticks = ((cyc / dt_ms).round() as u64).max(1);
                let servo = m
                    .signals
                    .iter()
                    .filter_map(|s| {
                        map.routes()
                            .find(|(_, r)| r.message == i && m.signals[r.signal].name == s.name)
                            .map(|(c, _)| c)
                    })
                    .find_map(Surface::of_feedback);
                // spread the slow messages over the ticks of their period
                let phase = (tx.slots.len() as u64) % period_ticks;
                tx.push(i, period_ticks, servo, phase);
            }
            status = PlantStatus::layout(codec.database()).ok();
            longest = codec.database().widest_message();
            gnss_layout = map.gnss_layout();
        }
        Self {
            plant,
            codec,
            rx: ChannelValues::default(),
            out: ChannelValues::default(),
            tx,
            tick: 0,
            cmd: SurfaceCommands::default(),
            armed: false,
            launched: false,
            require_arm: true,
            status,
            scratch: vec![0.0; longest],
            cal: profile.calibration,
            geodetic: match gnss_layout {
                Some(GnssLayout::Local) => None,
                _ => Some((
                    MapProjection::new(profile.home.lat, profile.home.lon),
                    profile.home.alt_amsl,
                )),
            },
            gnss_cache: ([f64::NAN; 2], [0.0; 2]),
            safety: profile.safety_switch.map(|v| (v, false)),
        }
    }

    /// Holds or releases the airframe's safety switch (if it has one).
    pub fn set_safety_switch(&mut self, held: bool) {
        if let Some((_, h)) = self.safety.as_mut() {
            *h = held;
        }
    }

    /// Whether the plant waits for an armed ESC command before it starts
    /// (the catapult fires on arming). Default true.
    pub fn set_require_arm(&mut self, on: bool) {
        self.require_arm = on;
    }

    /// Whether the gateway has armed the plant once (the catapult fired).
    pub fn launched(&self) -> bool {
        self.launched
    }

    /// Whether the latest command frame arms the ESC.
    pub fn esc_armed(&self) -> bool {
        self.armed
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The plant, mutable (fault injection while running).
    pub fn plant_mut(&mut self) -> &mut Plant {
        &mut self.plant
    }

    /// What the plant node received of the command frames.
    pub fn rx_stats(&self) -> &crate::bus::codec::RxStats {
        self.codec.stats()
    }

    /// Silences (or restores) the heartbeat of DroneCAN node `id`, as if
    /// it had stopped; `false` on a DBC bus, which has no heartbeats.
    pub fn set_heartbeat(&mut self, id: u8, on: bool) -> bool {
        match &mut self.codec {
            Link::DroneCan(l) => {
                l.set_heartbeat(id, on);
                true
            }
            Link::Dbc(_) => false,
        }
    }

    /// One physics step: take commands, step, send what is due.
    pub fn tick(&mut self, port: &mut impl CanPort) {
        let now = self.plant.time();
        let mut got = false;
        let budget = crate::bus::codec::rx_budget(self.codec.expected_rx_rate(), self.plant.dt());
        for n in 0.. {
            if n == budget {
                self.codec.note_budget_exhausted();
                break;
            }
            let Some(f) = port.recv() else { break };
            if let RxOutcome::Accepted(_) = self.codec.receive(&f, &mut self.rx) {
                got = true;
            }
        }
        if got {
            let r = &self.rx;
            let cal = &self.cal;
            // a servo never commanded holds where it is (a DroneCAN
            // ArmingStatus can come before the first ArrayCommand)
            let held = [
                self.cmd.left_aileron,
                self.cmd.right_aileron,
                self.cmd.elevator,
                self.cmd.rudder,
            ];
            let [left_aileron, right_aileron, elevator, rudder] = Surface::ALL.map(|s| {
                if r.time(s.command()) == f64::NEG_INFINITY {
                    held[s.index()]
                } else {
                    cal[s.index()].servo_to_surface(r.get(s.command()))
                }
            });
            self.armed = r.get(Channel::CmdEscArm) > 0.5;
            self.launched |= self.armed;
            self.cmd = SurfaceCommands {
                left_aileron,
                right_aileron,
                elevator,
                rudder,
                // a disarmed ESC does not spin the motor
                throttle: if self.armed || !self.require_arm {
                    r.get(Channel::CmdThrottle)
                } else {
                    0.0
                },
            };
            self.plant.set_commands(&self.cmd);
        }
        if self.launched || !self.require_arm {
            self.plant.step();
        } else {
            self.plant.step_servos_on_catapult();
        }
        self.publish(port, now);
        if let Some(layout) = self.status
            && self.tick.is_multiple_of(100)
        {
            let st = *self.plant.status();
            let status = PlantStatus {
                sim_time: self.plant.time(),
                active_faults: faults_mask(&st.active_faults),
                crashed: st.crash.is_some(),
                on_ground: st.on_ground,
                standby: st.standby,
            };
            layout.fill(&mut self.scratch, status.values());
            if let Link::Dbc(codec) = &mut self.codec
                && let Some(f) = codec.encode_values(layout.message, &self.scratch)
            {
                port.send(&f, now);
            }
        }
        self.tick += 1;
    }

    fn publish(&mut self, port: &mut impl CanPort, now: f64) {
        if let Link::DroneCan(l) = &self.codec {
            // the schedule runs on ticks: before launch the simulated
            // time stands still, and the nodes must still talk
            let clock = self.tick as f64 * self.plant.dt();
            if !l.anything_due(clock) {
                return;
            }
            let fb_due = l.feedback_due(clock);
            self.fill_sensors(now);
            let mut valid = 0u8;
            if fb_due {
                let fb = self.plant.servo_feedback();
                for s in Surface::ALL {
                    let f = fb[s.index()];
                    if f.valid {
                        valid |= 1 << s.index();
                        let v = self.cal[s.index()].feedback_of(f.position);
                        self.out.set(s.position(), v, now);
                    }
                }
            }
            if let Link::DroneCan(l) = &mut self.codec {
                l.publish_plant(&self.out, valid, port, now, clock);
            }
            return;
        }
        let tick = self.tick;
        if !self.tx.any_due(tick) {
            return;
        }
        self.fill_sensors(now);
        // servo feedback draws noise: sample it only when a feedback frame is due
        let fb_due = self
            .tx
            .slots
            .iter()
            .any(|s| s.servo.is_some() && s.due(tick));
        let fb = if fb_due {
            self.plant.servo_feedback()
        } else {
            [plant_sim::servo::ServoFeedback::default(); 4]
        };
        for k in 0..self.tx.slots.len() {
            let s = self.tx.slots[k];
            if !s.due(tick) {
                continue;
            }
            if let Some(surface) = s.servo {
                let f = fb[surface.index()];
                if !f.valid {
                    continue; // dropout: the servo is silent
                }
                let fb = self.cal[surface.index()].feedback_of(f.position);
                self.out.set(surface.position(), fb, now);
                self.out.set(surface.current(), f.current, now);
                self.out.set(surface.temperature(), f.temperature, now);
                self.out.set(surface.status(), f64::from(f.status), now);
            }
            if let Link::Dbc(codec) = &mut self.codec
                && let Some(frame) = codec.encode(s.message, &self.out)
            {
                port.send(&frame, now);
            }
        }
        self.tx.advance(tick);
    }

    fn fill_sensors(&mut self, now: f64) {
        let s = self.plant.sensors();
        let t = self.plant.truth();
        let o = &mut self.out;
        use Channel::*;
        for (c, v) in [
            (GyroP, s.ahrs.rates[0]),
            (GyroQ, s.ahrs.rates[1]),
            (GyroR, s.ahrs.rates[2]),
            (AttRoll, s.ahrs.euler[0]),
            (AttPitch, s.ahrs.euler[1]),
            (AttYaw, s.ahrs.euler[2]),
            (AccelX, s.imu.accel[0]),
            (AccelY, s.imu.accel[1]),
            (AccelZ, s.imu.accel[2]),
            (AirIas, s.air.ias),
            (AirTas, s.air.tas),
            (BaroAlt, s.baro_altitude),
            (GnssNorth, s.gnss.pos[0]),
            (GnssEast, s.gnss.pos[1]),
            (GnssDown, s.gnss.pos[2]),
            (EscStatus, f64::from(u8::from(self.armed))),
            (GnssVelN, s.gnss.vel[0]),
            (GnssVelE, s.gnss.vel[1]),
            (GnssVelD, s.gnss.vel[2]),
            (EscRpm, t.motor_omega * 60.0 / std::f64::consts::TAU),
            (EscCurrent, t.esc_current),
            (BatteryVoltage, t.battery_voltage),
            (BatteryCurrent, t.battery_current),
        ] {
            o.set(c, v, now);
        }
        if let Some((proj, home_alt)) = self.geodetic {
            let pos = [s.gnss.pos[0], s.gnss.pos[1]];
            if pos != self.gnss_cache.0 {
                let (lat, lon) = proj.reproject(Ne::new(pos[0], pos[1]));
                self.gnss_cache = (pos, [lat.to_radians(), lon.to_radians()]);
            }
            let [lat, lon] = self.gnss_cache.1;
            o.set(GnssLat, lat, now);
            o.set(GnssLon, lon, now);
            o.set(GnssAltAmsl, home_alt - s.gnss.pos[2], now);
        }
        if let Some((armed_value, held)) = self.safety {
            o.set(SafetySwitch, if held { armed_value } else { 0.0 }, now);
        }
    }
}
