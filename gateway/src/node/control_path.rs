//! The control path shared by the lockstep runner and the real-time
//! gateway: received frames → channel values → state estimate →
//! autopilot step → command frames. Only the clock and the transport
//! differ between the two.

use controller::{ActuatorCommands, Autopilot, Measurements};
use dbc::{BusMap, Channel, Database, Surface};

use controller::Mode;

use crate::bus::codec::{BusCodec, ChannelValues, RxOutcome, RxStats, is_command};
use crate::bus::frames::{GatewaySetpoints, GatewayStatus, Layout, PlantStatus};
use crate::bus::port::CanPort;
use crate::node::estimator::{Estimator, SensorSample};
use crate::node::supervisor::{
    FailsafeCause, Supervisor, SupervisorConfig, SupervisorState, watched_cycle_times,
};

/// The gateway's side of the loop.
pub struct ControlPath {
    ap: Autopilot,
    est: Estimator,
    codec: BusCodec,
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
}

/// Sensor samples from the latest channel values (SI units).
/// Sensor samples from the latest channel values (SI units); the GNSS
/// freshness is decided by the caller.
pub fn sensors_from_channels(v: &ChannelValues) -> SensorSample {
    use Channel::*;
    SensorSample {
        attitude: [v.get(AttRoll), v.get(AttPitch), v.get(AttYaw)],
        rates: [v.get(GyroP), v.get(GyroQ), v.get(GyroR)],
        accel: [v.get(AccelX), v.get(AccelY), v.get(AccelZ)],
        ias: v.get(AirIas),
        tas: v.get(AirTas),
        baro_altitude: v.get(BaroAlt),
        gnss_pos: [v.get(GnssNorth), v.get(GnssEast), v.get(GnssDown)],
        gnss_vel: [v.get(GnssVelN), v.get(GnssVelE), v.get(GnssVelD)],
        gnss_fresh: false,
    }
}

impl ControlPath {
    /// The control path around `ap`, with GNSS latency `gnss_delay` (s).
    /// The supervisor's receive timeouts come from the DBC's cycle times.
    pub fn new(
        ap: Autopilot,
        gnss_delay: f64,
        db: Database,
        map: &BusMap,
    ) -> Result<Self, dbc::DbcError> {
        Self::with_supervisor(ap, gnss_delay, db, map, SupervisorConfig::default())
    }

    /// As [`ControlPath::new`] with supervisor settings.
    pub fn with_supervisor(
        ap: Autopilot,
        gnss_delay: f64,
        db: Database,
        map: &BusMap,
        sup: SupervisorConfig,
    ) -> Result<Self, dbc::DbcError> {
        let cycle_times = watched_cycle_times(&db, map)?;
        let gw_status_layout = GatewayStatus::layout(&db).ok();
        let gw_setpoints_layout = GatewaySetpoints::layout(&db).ok();
        let plant_status_layout = PlantStatus::layout(&db).ok();
        let longest = db.widest_message();
        let codec = BusCodec::new(db, map, |c| !is_command(c));
        let cmd_msgs = codec.messages_with(is_command);
        Ok(Self {
            ap,
            est: Estimator::new(gnss_delay),
            codec,
            rx: ChannelValues::default(),
            tx: ChannelValues::default(),
            cmd_msgs,
            last_gnss: f64::NEG_INFINITY,
            sup: Supervisor::new(sup, cycle_times),
            resume_mode: Mode::Mission,
            gw_status_layout,
            gw_setpoints_layout,
            plant_status_layout,
            scratch: vec![0.0; longest],
            cycles: 0,
            loop_overruns: 0,
            plant: PlantStatus::default(),
            measured: Measurements::default(),
        })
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

    /// The latest received channel values.
    pub fn channels(&self) -> &ChannelValues {
        &self.rx
    }

    /// The estimator and the autopilot on given sensor samples.
    pub fn step_with_sensors(&mut self, s: &SensorSample, dt: f64) -> ActuatorCommands {
        self.measured = self.est.update(s, dt);
        self.ap.step(&self.measured, dt)
    }

    /// The state estimate of the last step (what the autopilot flew on).
    pub fn measurements(&self) -> &Measurements {
        &self.measured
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
        crate::record::StateView {
            pos: [rx(GnssNorth), rx(GnssEast), rx(BaroAlt)],
            airspeed: rx(AirTas),
            roll: m.roll,
            pitch: m.pitch,
            rates: [m.rates.p, m.rates.q, m.rates.r],
            surfaces: Surface::ALL.map(|s| rx(s.position())),
        }
    }

    /// One cycle on a CAN port: drain and decode, supervise, step, encode
    /// and send. Returns `None` while disarmed (nothing is commanded then).
    pub fn step_bus(
        &mut self,
        port: &mut impl CanPort,
        now: f64,
        dt: f64,
    ) -> Option<ActuatorCommands> {
        let budget = crate::bus::codec::rx_budget(self.codec.expected_rx_rate(), dt);
        for n in 0.. {
            if n == budget {
                self.codec.note_budget_exhausted();
                break;
            }
            let Some(f) = port.recv() else { break };
            if let RxOutcome::Ignored(i) = self.codec.receive(&f, &mut self.rx)
                && let Some(ps) = self.plant_status_layout
                && i == ps.message
                && self.codec.decode_values(&f, &mut self.scratch).is_some()
            {
                self.plant = PlantStatus::from_values(ps.read(&self.scratch));
            }
        }
        self.cycles += 1;
        let st = *self.sup.update(now, dt, &self.rx, &self.tx);
        if self.cycles.is_multiple_of(25) {
            self.send_status(port, now);
        }
        if !st.armed {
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
        let mut s = sensors_from_channels(&self.rx);
        let g = self.rx.time(Channel::GnssNorth);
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

    fn send_setpoints(&mut self, port: &mut impl CanPort, now: f64) {
        let Some(layout) = self.gw_setpoints_layout else {
            return;
        };
        let t = self.ap.telemetry();
        let sp = GatewaySetpoints {
            roll_sp: t.roll_sp,
            pitch_sp: t.pitch_sp,
            leg: t.leg,
            phase: t.phase as u8,
        };
        layout.fill(&mut self.scratch, sp.values());
        if let Some(f) = self.codec.encode_values(layout.message, &self.scratch) {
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
            armed: st.armed,
            failsafe_cause: st.failsafe as u8,
            rcac_enabled: rcac,
            phase: t.phase as u8,
            faulty_surfaces: st.faulty,
            loop_overruns: self.loop_overruns,
            e2e_errors: self.codec.stats().e2e.errors(),
        };
        layout.fill(&mut self.scratch, status.values());
        if let Some(f) = self.codec.encode_values(layout.message, &self.scratch) {
            port.send(&f, now);
        }
    }

    /// Encodes and sends the actuator commands.
    pub fn send_commands(&mut self, port: &mut impl CanPort, act: &ActuatorCommands, now: f64) {
        let t = &mut self.tx;
        for (s, v) in Surface::ALL.into_iter().zip(act.deflections()) {
            t.set(s.command(), v, now);
        }
        t.set(Channel::CmdThrottle, act.throttle, now);
        t.set(Channel::CmdEscArm, 1.0, now);
        for k in 0..self.cmd_msgs.len() {
            if let Some(f) = self.codec.encode(self.cmd_msgs[k], &self.tx) {
                port.send(&f, now);
            }
        }
    }
}
