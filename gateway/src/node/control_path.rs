//! The control path shared by the lockstep runner and the real-time
//! gateway: received frames → channel values → state estimate →
//! autopilot step → command frames. Only the clock and the transport
//! differ between the two.

use controller::{ActuatorCommands, Autopilot, MapProjection, Measurements, Mode};
use dbc::{Channel, GnssLayout, Surface};

use crate::bus::codec::{ChannelValues, RxOutcome, RxStats, is_command};
use crate::bus::frames::{self, GatewaySetpoints, GatewayStatus, Layout, PlantStatus};
use crate::bus::port::CanPort;
use crate::node::actuator_output::{ActuatorOutput, OutputSaturation, ServoCommands};
use crate::node::battery_monitor::{BatteryConfig, BatteryMonitor, PowerView};
use crate::node::dronecan_link::Role;
use crate::node::estimator::{Estimator, SensorSample};
use crate::node::link::Link;
use crate::node::supervisor::{
    FailsafeCause, N_WATCHED, Supervisor, SupervisorConfig, SupervisorState, SurfaceView,
    watched_channels, watched_cycle_times, watched_for,
};
use crate::profile::{Bus, Profile};

/// How the GNSS position arrives: geodetic (projected about home) or in
/// local metres (bench DBC 1.0).
#[derive(Debug, Clone, Copy)]
enum GnssFrame {
    Geodetic { proj: MapProjection, home_alt: f64 },
    Local,
}

/// The channels whose fresh samples start a sensor-triggered control
/// cycle (`hil gateway --trigger sensors`): the rate loop's gyro and the
/// attitude loop's attitude (one frame or transfer each carries all three
/// axes). The accelerometer, used only by TECS, does not wait.
pub const TRIGGER_CHANNELS: [Channel; 2] = [Channel::GyroP, Channel::AttRoll];

/// How long a safety-switch reading stays valid (s).
const SWITCH_TIMEOUT: f64 = 0.5;

/// The gateway's side of the loop.
pub struct ControlPath {
    ap: Autopilot,
    est: Estimator,
    codec: Link,
    rx: ChannelValues,
    tx: ChannelValues,
    cmd_msgs: Vec<usize>,
    last_gnss: f64,
    sup: Supervisor,
    resume_mode: Mode,
    gw_status_layout: Option<Layout<8>>,
    gw_setpoints_layout: Option<Layout<4>>,
    plant_status_layout: Option<Layout<5>>,
    scratch: Vec<f64>,
    cycles: u64,
    loop_overruns: u64,
    plant: PlantStatus,
    measured: Measurements,
    output: ActuatorOutput,
    gnss: GnssFrame,
    safety_switch: Option<f64>,
    switch_was_on: bool,
    arm_requested: bool,
    disarmed: bool,
    dt: f64,
    /// The latest geodetic fix projected about home, and the arrival
    /// times of its latitude, longitude and altitude.
    gnss_local: ([f64; 3], [f64; 3]),
    battery: BatteryMonitor,
    /// HIL: the signals of the status frames that carry the autopilot's
    /// throttle and the plant's silent hardware servos.
    sim_throttle_layout: Option<Layout<1>>,
    hw_silent_layout: Option<Layout<1>>,
    plant_hil_layout: Option<Layout<1>>,
    /// This gateway runs a HIL bench (the profile's hardware devices).
    hil: bool,
    /// HIL with a hardware ESC: the highest throttle it is sent.
    esc_hold: Option<f64>,
    /// The throttle of the last command, after the output stage (what the
    /// simulated motor of a HIL bench flies on).
    sim_throttle: f64,
    /// The autopilot's commands have gone out once (DroneCAN: the first
    /// goes out whole, whatever the schedule).
    sent_armed: bool,
    /// The sum of the bus steps' periods (s): the servo check's clock.
    uptime: f64,
    /// The pre-arm servo check's commands are being sent (not the
    /// autopilot's: the simulated motor stays disarmed).
    checking: bool,
    /// The arrival of each trigger channel's sample the last step used.
    trigger_seen: [f64; 2],
    /// Attitude samples received since the last step, the arrival of the
    /// newest, and how many the last step took in.
    attitude_samples: (u32, f64, u32),
}

impl ControlPath {
    /// The control path around `ap` for the airframe of `profile`: its
    /// DBC and bus map, calibration, arming policy, home and GNSS latency.
    /// The supervisor's receive timeouts come from the DBC's cycle times.
    pub fn new(ap: Autopilot, profile: &Profile) -> Result<Self, dbc::DbcError> {
        Self::with_supervisor(ap, profile, SupervisorConfig::default())
    }

    /// As [`ControlPath::new`] with supervisor settings.
    pub fn with_supervisor(
        ap: Autopilot,
        profile: &Profile,
        sup: SupervisorConfig,
    ) -> Result<Self, dbc::DbcError> {
        let (watched, cycle_times, layouts, gnss_layout) = match &profile.bus {
            Bus::Dbc(d) => (
                watched_channels(&d.map),
                watched_cycle_times(&d.db, &d.map)?,
                (
                    GatewayStatus::layout(&d.db).ok(),
                    GatewaySetpoints::layout(&d.db).ok(),
                    PlantStatus::layout(&d.db).ok(),
                    d.db.widest_message(),
                ),
                d.map.gnss_layout(),
            ),
            Bus::DroneCan(dc) => {
                let watched = watched_for(Some(GnssLayout::Geodetic));
                let mut cycle_times = [0.0; N_WATCHED];
                for (t, c) in cycle_times.iter_mut().zip(watched) {
                    *t = dc.period_of(c).ok_or_else(|| dbc::DbcError::Invalid {
                        file: profile.file.clone(),
                        message: format!(
                            "no DroneCAN transfer carries the watched channel `{}`",
                            c.name()
                        ),
                    })?;
                }
                (
                    watched,
                    cycle_times,
                    (None, None, None, 8),
                    Some(GnssLayout::Geodetic),
                )
            }
        };
        let (gw_status_layout, gw_setpoints_layout, plant_status_layout, longest) = layouts;
        let (sim_throttle_layout, hw_silent_layout, plant_hil_layout) = match &profile.bus {
            Bus::Dbc(d) => (
                frames::hil::layout(&d.db, frames::hil::SIM_THROTTLE),
                frames::hil::layout(&d.db, frames::hil::HW_SILENT),
                frames::hil::layout(&d.db, frames::hil::PLANT_HIL),
            ),
            Bus::DroneCan(_) => (None, None, None),
        };
        // servo feedback is lost after 2.5 of its periods (at least the
        // configured timeout)
        let mut sup = sup;
        if let Bus::DroneCan(dc) = &profile.bus {
            sup.feedback_timeout = sup.feedback_timeout.max(2.5 / dc.rates.servo_status);
        }
        let codec = Link::new(profile, Role::Gateway, |c| !is_command(c));
        let cmd_msgs = match &codec {
            Link::Dbc(c) => c.messages_with(is_command),
            Link::DroneCan(_) => Vec::new(),
        };
        let gnss = match gnss_layout {
            Some(GnssLayout::Local) => GnssFrame::Local,
            _ => GnssFrame::Geodetic {
                proj: MapProjection::new(profile.home.lat, profile.home.lon),
                home_alt: profile.home.alt_amsl,
            },
        };
        Ok(Self {
            ap,
            est: Estimator::new(profile.gnss_delay()),
            codec,
            rx: ChannelValues::default(),
            tx: ChannelValues::default(),
            cmd_msgs,
            last_gnss: f64::NEG_INFINITY,
            sup: supervisor_for(profile, sup, watched, cycle_times),
            resume_mode: Mode::Mission,
            gw_status_layout,
            gw_setpoints_layout,
            plant_status_layout,
            scratch: vec![0.0; longest],
            cycles: 0,
            loop_overruns: 0,
            plant: PlantStatus::default(),
            measured: Measurements::default(),
            output: ActuatorOutput::new(profile.calibration, profile.spec.esc.max_throttle),
            gnss,
            safety_switch: profile.safety_switch,
            switch_was_on: true,
            arm_requested: false,
            disarmed: false,
            dt: 0.004,
            gnss_local: ([f64::NEG_INFINITY; 3], [0.0; 3]),
            battery: BatteryMonitor::new(BatteryConfig::of_profile(profile)),
            sim_throttle_layout,
            hw_silent_layout,
            plant_hil_layout,
            hil: profile.hardware.any(),
            // in any HIL session the real ESC is held: a servo-only bench
            // may still have the airframe's ESC on the bus
            esc_hold: profile
                .hardware
                .any()
                .then_some(profile.spec.hil.esc_bench_throttle),
            sim_throttle: 0.0,
            checking: false,
            sent_armed: false,
            uptime: 0.0,
            trigger_seen: [f64::NEG_INFINITY; 2],
            attitude_samples: (0, f64::NEG_INFINITY, 0),
        })
    }

    /// Sensor samples from the latest channel values (SI units); the GNSS
    /// freshness is decided by the caller.
    pub fn sensors(&self) -> SensorSample {
        use Channel::*;
        let v = &self.rx;
        SensorSample {
            attitude: [v.get(AttRoll), v.get(AttPitch), v.get(AttYaw)],
            rates: [v.get(GyroP), v.get(GyroQ), v.get(GyroR)],
            accel: [v.get(AccelX), v.get(AccelY), v.get(AccelZ)],
            ias: v.get(AirIas),
            tas: v.get(AirTas),
            baro_altitude: v.get(BaroAlt),
            gnss_pos: self.gnss_position(),
            gnss_vel: [v.get(GnssVelN), v.get(GnssVelE), v.get(GnssVelD)],
            gnss_fresh: false,
        }
    }

    /// The received GNSS position, north, east, down of home (m).
    fn gnss_position(&self) -> [f64; 3] {
        use Channel::*;
        let v = &self.rx;
        match self.gnss {
            GnssFrame::Geodetic { .. } => self.gnss_local.1,
            GnssFrame::Local => [v.get(GnssNorth), v.get(GnssEast), v.get(GnssDown)],
        }
    }

    /// Projects a new geodetic fix about home (once per fix, not per
    /// cycle: the fixes come at 10 Hz).
    fn project_gnss(&mut self) {
        use Channel::*;
        let GnssFrame::Geodetic { proj, home_alt } = self.gnss else {
            return;
        };
        let v = &self.rx;
        let key = [v.time(GnssLat), v.time(GnssLon), v.time(GnssAltAmsl)];
        if key != self.gnss_local.0 {
            let p = proj.project(v.get(GnssLat).to_degrees(), v.get(GnssLon).to_degrees());
            self.gnss_local = (key, [p.n, p.e, home_alt - v.get(GnssAltAmsl)]);
        }
    }

    /// When the latest complete GNSS fix arrived (both halves of a
    /// geodetic one).
    fn gnss_time(&self) -> f64 {
        match self.gnss {
            GnssFrame::Geodetic { .. } => self
                .rx
                .time(Channel::GnssLat)
                .min(self.rx.time(Channel::GnssLon)),
            GnssFrame::Local => self.rx.time(Channel::GnssNorth),
        }
    }

    /// Each surface's deflection as its servo's feedback reports it (rad,
    /// surface frame, calibration applied).
    pub fn surface_feedback(&self) -> [f64; 4] {
        let cal = self.output.calibration();
        Surface::ALL.map(|s| cal[s.index()].surface_of_feedback(self.rx.get(s.position())))
    }

    /// Asks to arm (the `arm` command; the safety switch asks by itself).
    /// Refused and counted if a servo's feedback is not live.
    pub fn request_arm(&mut self) {
        self.arm_requested = true;
    }

    /// Whether the gateway has disarmed (after [`ControlPath::disarm`]).
    pub fn disarmed(&self) -> bool {
        self.disarmed
    }

    /// How often the output stage's limits acted.
    pub fn output_saturation(&self) -> &OutputSaturation {
        self.output.saturation()
    }

    /// Disarms: surfaces to trim and the ESC to zero and disarmed, sent
    /// once if the path was armed; from then on nothing is commanded.
    /// Returns whether the disarm frames were sent.
    pub fn disarm(&mut self, port: &mut impl CanPort, now: f64) -> bool {
        let was_armed = self.sup.state().armed && !self.disarmed;
        self.disarmed = true;
        if was_armed {
            let neutral = self.output.neutral();
            self.send_servo(port, &neutral, 0.0, now);
        }
        was_armed
    }

    /// The supervisor's latest decision.
    pub fn supervisor(&self) -> &SupervisorState {
        self.sup.state()
    }

    /// What the plant last reported in its status frame.
    pub fn plant_status(&self) -> &PlantStatus {
        &self.plant
    }

    /// Overruns counted by the real-time loop (reported in GW_STATUS).
    pub fn set_loop_overruns(&mut self, n: u64) {
        self.loop_overruns = n;
    }

    /// The autopilot.
    pub fn autopilot(&self) -> &Autopilot {
        &self.ap
    }

    /// The autopilot, mutable (mode changes).
    pub fn autopilot_mut(&mut self) -> &mut Autopilot {
        &mut self.ap
    }

    /// What the gateway received, accepted and rejected so far.
    pub fn rx_stats(&self) -> &RxStats {
        self.codec.stats()
    }

    /// The DroneCAN link (node table, counters), if that is the protocol.
    pub fn dronecan(&self) -> Option<&crate::node::dronecan_link::DroneCanLink> {
        self.codec.dronecan()
    }

    /// The latest received channel values.
    pub fn channels(&self) -> &ChannelValues {
        &self.rx
    }

    /// The estimator and the autopilot on given sensor samples (the direct
    /// exchange; the output stage is not involved).
    pub fn step_with_sensors(&mut self, s: &SensorSample, dt: f64) -> ActuatorCommands {
        self.measured = self.est.update(s, dt);
        self.ap.step(&self.measured, dt)
    }

    /// The output stage alone (the direct exchange): the profile's limits
    /// and rate limits applied to `act`, in the surface frame.
    pub fn limit_outputs(&mut self, act: &ActuatorCommands, dt: f64) -> ActuatorCommands {
        let out = self.output.apply(act, dt);
        let [left_aileron, right_aileron, elevator, rudder] = out.deflections;
        ActuatorCommands {
            left_aileron,
            right_aileron,
            elevator,
            rudder,
            throttle: out.throttle,
        }
    }

    /// The state estimate of the last step (what the autopilot flew on).
    pub fn measurements(&self) -> &Measurements {
        &self.measured
    }

    /// Whether the plant says it runs a HIL bench and this gateway does
    /// not, or the other way round: then arming is refused (a gateway not
    /// in HIL mode would command a bench's real ESC; a plant not in HIL
    /// mode would fly its own servo model against real servos).
    pub fn hil_mismatch(&self) -> bool {
        self.plant.hil.is_some_and(|h| h != self.hil)
    }

    /// The flight battery as the gateway estimates it.
    pub fn power(&self) -> &PowerView {
        self.battery.view()
    }

    /// What the gateway measured, as received: GNSS position, barometric
    /// altitude, air-data airspeed and servo feedback from the bus (NaN for
    /// a channel never received, as with direct calls), attitude and rates
    /// as the autopilot's last step used them.
    pub fn measured_state(&self) -> crate::record::StateView {
        use Channel::*;
        let rx = |c: Channel| {
            if self.rx.time(c) == f64::NEG_INFINITY {
                f64::NAN
            } else {
                self.rx.get(c)
            }
        };
        let m = &self.measured;
        let gnss = self.gnss_position();
        let pos = if self.gnss_time() == f64::NEG_INFINITY {
            [f64::NAN; 2]
        } else {
            [gnss[0], gnss[1]]
        };
        let fb = self.surface_feedback();
        crate::record::StateView {
            pos: [pos[0], pos[1], rx(BaroAlt)],
            airspeed: rx(AirTas),
            ias: rx(AirIas),
            roll: m.roll,
            pitch: m.pitch,
            yaw: m.yaw,
            vel: [m.velocity.n, m.velocity.e, -m.climb_rate],
            rates: [m.rates.p, m.rates.q, m.rates.r],
            accel: [rx(AccelX), rx(AccelY), rx(AccelZ)],
            surfaces: Surface::ALL.map(|s| {
                if self.rx.time(s.position()) == f64::NEG_INFINITY {
                    f64::NAN
                } else {
                    fb[s.index()]
                }
            }),
        }
    }

    /// Arming, failsafe and faults as this path sees them, for the flight
    /// record.
    pub fn record_status(&self) -> crate::record::RecordStatus {
        let sup = self.supervisor();
        crate::record::RecordStatus {
            armed: sup.armed,
            failsafe: sup.failsafe != FailsafeCause::None,
            faulty: sup.faulty,
            plant_faults: self.plant_status().active_faults,
            hw_silent: self.plant_status().hw_silent,
        }
    }

    /// Whether every trigger channel has a sample the last step did not
    /// use: the sensor-triggered loop's cue to step.
    pub fn trigger_ready(&self) -> bool {
        TRIGGER_CHANNELS
            .iter()
            .zip(self.trigger_seen)
            .all(|(c, seen)| self.rx.time(*c) > seen)
    }

    /// The attitude samples the last [`ControlPath::step_bus`] took in
    /// (received since the step before it): 1 in a steady loop, 0 for a
    /// step on the previous sample, more after a stall (the periods
    /// between flown by no step).
    pub fn step_samples(&self) -> u32 {
        self.attitude_samples.2
    }

    /// The arrival (s, on the port's clock) of the newest trigger-channel
    /// sample received: the newest IMU or attitude sample a step uses.
    pub fn newest_sample(&self) -> f64 {
        TRIGGER_CHANNELS
            .iter()
            .map(|c| self.rx.time(*c))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Receives and decodes what `port` holds (at most one cycle's budget
    /// of frames for a cycle of `dt` seconds). [`ControlPath::step_bus`]
    /// calls it first; the sensor-triggered loop also calls it while it
    /// waits for its trigger.
    pub fn receive(&mut self, port: &mut impl CanPort, dt: f64) {
        let (ps, silent, hil) = (
            self.plant_status_layout,
            self.hw_silent_layout,
            self.plant_hil_layout,
        );
        let (plant, scratch) = (&mut self.plant, &mut self.scratch);
        let samples = &mut self.attitude_samples;
        self.codec
            .drain(port, &mut self.rx, dt, |link, outcome, f, rx| {
                // every attitude sample, however many one drain takes in
                let t = rx.time(Channel::AttRoll);
                if t > samples.1 {
                    samples.1 = t;
                    samples.0 += 1;
                }
                if let RxOutcome::Ignored(i) = outcome
                    && let Some(ps) = ps
                    && i == ps.message
                    && let Link::Dbc(codec) = link
                    && codec.decode_values(f, scratch).is_some()
                {
                    *plant = PlantStatus::from_values(ps.read(scratch));
                    if let Some(l) = silent
                        && l.message == ps.message
                    {
                        plant.hw_silent = l.read(scratch)[0] as u8;
                    }
                    if let Some(l) = hil
                        && l.message == ps.message
                    {
                        plant.hil = Some(l.read(scratch)[0] > 0.5);
                    }
                }
            });
    }

    /// One cycle on a CAN port: drain and decode, supervise, step, encode
    /// and send. Returns `None` while disarmed (nothing is commanded then).
    pub fn step_bus(
        &mut self,
        port: &mut impl CanPort,
        now: f64,
        dt: f64,
    ) -> Option<ActuatorCommands> {
        self.receive(port, dt);
        self.trigger_seen = TRIGGER_CHANNELS.map(|c| self.rx.time(c));
        self.attitude_samples.2 = std::mem::take(&mut self.attitude_samples.0);
        self.cycles += 1;
        self.dt = dt;
        self.uptime += dt;
        self.project_gnss();
        self.battery.update(&self.rx, now);
        let request = std::mem::take(&mut self.arm_requested) | self.switch_pressed(now);
        let view = SurfaceView {
            measured: self.surface_feedback(),
            node_faults: self.codec.dronecan().map_or(0, |l| l.node_faults(now)),
            arm_inhibit: self.hil_mismatch(),
            uptime: self.uptime,
        };
        let st = *self.sup.update(now, &self.rx, &view, request);
        if let Link::DroneCan(_) = self.codec {
            self.send_node_status(port, now);
        } else if self.cycles.is_multiple_of(25) {
            self.send_status(port, now);
        }
        self.checking = false;
        if !st.armed
            && !self.disarmed
            && let Some(d) = self.sup.check_deflections()
        {
            self.send_check(port, &d, now);
            return None;
        }
        if !st.armed || self.disarmed {
            return None;
        }
        match (st.failsafe, self.ap.mode()) {
            (FailsafeCause::SensorTimeout, Mode::Failsafe)
            | (FailsafeCause::None, Mode::Mission | Mode::Stabilized) => {}
            (FailsafeCause::SensorTimeout, m) => {
                self.resume_mode = m;
                self.ap.set_mode(Mode::Failsafe);
            }
            (FailsafeCause::None, Mode::Failsafe) => self.ap.set_mode(self.resume_mode),
        }
        let mut s = self.sensors();
        let g = self.gnss_time();
        if g > self.last_gnss {
            s.gnss_fresh = true;
            self.last_gnss = g;
        }
        let act = self.step_with_sensors(&s, dt);
        self.send_commands(port, &act, now);
        if self.cycles.is_multiple_of(5) {
            self.send_setpoints(port, now);
        }
        Some(act)
    }

    /// Whether the safety switch was just pressed: its fresh reading at the
    /// "arm" value after a reading that was not. A switch already held (or
    /// stuck) at power-up counts only once it has been released.
    fn switch_pressed(&mut self, now: f64) -> bool {
        let Some(armed_value) = self.safety_switch else {
            return false;
        };
        if now - self.rx.time(Channel::SafetySwitch) >= SWITCH_TIMEOUT {
            // no fresh reading: neither a press nor a release
            return false;
        }
        let on = (self.rx.get(Channel::SafetySwitch) - armed_value).abs() < 0.5;
        let pressed = on && !self.switch_was_on;
        self.switch_was_on = on;
        pressed
    }

    /// DroneCAN: the gateway's NodeStatus (health: OK, WARNING in
    /// failsafe, with a faulty surface or with the ESC's node offline or
    /// unhealthy; mode: INITIALIZATION until armed;
    /// the vendor code: the mission phase and leg), ArmingStatus and the
    /// node-information service.
    fn send_node_status(&mut self, port: &mut impl CanPort, now: f64) {
        use dronecan_codec::dsdl::protocol::NodeStatus as Ns;
        let st = *self.sup.state();
        let t = self.ap.telemetry();
        let esc_ok = self.codec.dronecan().is_none_or(|l| l.esc_ok(now));
        let health = if st.failsafe != FailsafeCause::None || st.faulty != 0 || !esc_ok {
            Ns::HEALTH_WARNING
        } else {
            Ns::HEALTH_OK
        };
        let mode = if st.armed && !self.disarmed {
            Ns::MODE_OPERATIONAL
        } else {
            Ns::MODE_INITIALIZATION
        };
        let code = (u16::from(t.phase as u8) << 8) | u16::from(t.leg);
        if let Link::DroneCan(l) = &mut self.codec {
            l.tick_gateway(port, now, health, mode, code);
        }
    }

    fn send_setpoints(&mut self, port: &mut impl CanPort, now: f64) {
        let t = self.ap.telemetry();
        let sp = GatewaySetpoints {
            roll_sp: t.roll_sp,
            pitch_sp: t.pitch_sp,
            leg: t.leg,
            phase: t.phase as u8,
        };
        if let Link::DroneCan(l) = &mut self.codec {
            l.send_setpoints(&sp, port, now);
            return;
        }
        let Some(layout) = self.gw_setpoints_layout else {
            return;
        };
        let Link::Dbc(codec) = &mut self.codec else {
            return;
        };
        layout.fill(&mut self.scratch, sp.values());
        if let Some(l) = self.sim_throttle_layout
            && l.message == layout.message
        {
            self.scratch[l.signals[0]] = self.sim_throttle;
        }
        if let Some(f) = codec.encode_values(layout.message, &self.scratch) {
            port.send(&f, now);
        }
    }

    fn send_status(&mut self, port: &mut impl CanPort, now: f64) {
        let Some(layout) = self.gw_status_layout else {
            return;
        };
        let st = *self.sup.state();
        let t = self.ap.telemetry();
        let rcac = [
            t.rcac_pitch.enabled,
            t.rcac_roll.enabled,
            t.rcac_rate[0].enabled,
            t.rcac_rate[1].enabled,
            t.rcac_rate[2].enabled,
        ]
        .iter()
        .enumerate()
        .fold(0u8, |a, (i, on)| a | (u8::from(*on) << i));
        let status = GatewayStatus {
            mode: match self.ap.mode() {
                Mode::Mission => 0,
                Mode::Stabilized => 1,
                Mode::Failsafe => 2,
            },
            armed: st.armed && !self.disarmed,
            failsafe_cause: st.failsafe as u8,
            rcac_enabled: rcac,
            phase: t.phase as u8,
            faulty_surfaces: st.faulty,
            loop_overruns: self.loop_overruns,
            e2e_errors: self.codec.stats().e2e.errors(),
        };
        layout.fill(&mut self.scratch, status.values());
        let Link::Dbc(codec) = &mut self.codec else {
            return;
        };
        if let Some(f) = codec.encode_values(layout.message, &self.scratch) {
            port.send(&f, now);
        }
    }

    /// The pre-arm servo check's deflections (rad, surface frame), sent as
    /// servo commands through the calibration: the real ESC at zero, the
    /// simulated motor disarmed (DroneCAN's ArmingStatus armed: servos may
    /// need it to move).
    fn send_check(&mut self, port: &mut impl CanPort, d: &[f64; 4], now: f64) {
        let cal = *self.output.calibration();
        let out = ServoCommands {
            deflections: *d,
            servo: [0, 1, 2, 3].map(|i| cal[i].to_servo(d[i])),
            throttle: 0.0,
        };
        self.checking = true;
        let arm = if matches!(self.codec, Link::DroneCan(_)) {
            1.0
        } else {
            0.0
        };
        self.send_servo(port, &out, arm, now);
    }

    /// Limits, calibrates, encodes and sends the actuator commands.
    pub fn send_commands(&mut self, port: &mut impl CanPort, act: &ActuatorCommands, now: f64) {
        let out = self.output.apply(act, self.dt);
        self.sup.commanded(now, &out.deflections);
        self.send_servo(port, &out, 1.0, now);
    }

    fn send_servo(&mut self, port: &mut impl CanPort, out: &ServoCommands, arm: f64, now: f64) {
        let t = &mut self.tx;
        for (s, v) in Surface::ALL.into_iter().zip(out.servo) {
            t.set(s.command(), v, now);
        }
        self.sim_throttle = out.throttle;
        match self.esc_hold {
            // HIL: the bench's real ESC gets at most its bench throttle, and
            // on DBC is not armed at all while that is zero (an armed ESC may
            // idle-spin); the simulated motor flies on GW_SETPOINTS' throttle
            // (DroneCAN: its ArrayCommand entry). DroneCAN's ArmingStatus is
            // the vehicle's, which servos may need to move at all: it
            // follows the arming, and the ESC is held by a RawCommand of 0,
            // its stop.
            Some(limit) => {
                t.set(Channel::CmdThrottle, out.throttle.min(limit), now);
                let vehicle_wide = matches!(self.codec, Link::DroneCan(_));
                let esc_arm = if limit > 0.0 || vehicle_wide {
                    arm
                } else {
                    0.0
                };
                t.set(Channel::CmdEscArm, esc_arm, now);
            }
            None => {
                t.set(Channel::CmdThrottle, out.throttle, now);
                t.set(Channel::CmdEscArm, arm, now);
            }
        }
        match &mut self.codec {
            Link::Dbc(codec) => {
                for k in 0..self.cmd_msgs.len() {
                    if let Some(f) = codec.encode(self.cmd_msgs[k], &self.tx) {
                        port.send(&f, now);
                    }
                }
            }
            Link::DroneCan(l) => {
                // a HIL session's simulated motor: the autopilot's
                // throttle while armed, −1 on the disarm
                let sim = if arm == 0.0 || self.checking {
                    -1.0
                } else {
                    out.throttle
                };
                // the arming sends everything at once: the simulated motor
                // starts on the first step, not on the next ESC period
                let arming = arm > 0.0 && !self.checking && !self.sent_armed;
                self.sent_armed |= arming;
                let now_all = arm == 0.0 || arming;
                l.send_commands(&self.tx, sim, port, now, now_all)
            }
        }
    }
}

/// The supervisor of `profile`'s airframe. A HIL bench flies on the
/// servos' feedback: it must follow the commands before anything arms.
fn supervisor_for(
    profile: &Profile,
    cfg: SupervisorConfig,
    watched: [Channel; N_WATCHED],
    cycle_times: [f64; N_WATCHED],
) -> Supervisor {
    let s = Supervisor::new(cfg, watched, cycle_times, profile.explicit_arming());
    if profile.hardware.surfaces != 0 {
        s.with_servo_check()
    } else {
        s
    }
}
