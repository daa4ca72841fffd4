//! The control path shared by the lockstep runner and the real-time
//! gateway: received frames → channel values → state estimate →
//! autopilot step → command frames. Only the clock and the transport
//! differ between the two.

use controller::{ActuatorCommands, Autopilot};
use dbc::{BusMap, Channel, Database};
use plant_sim::sensors::{SensorOutputs, fresh};

use controller::Mode;

use crate::bus::codec::{BusCodec, ChannelValues, RxOutcome, RxStats, is_command};
use crate::bus::port::CanPort;
use crate::node::estimator::Estimator;
use crate::node::supervisor::{FailsafeCause, Supervisor, SupervisorConfig, SupervisorState};

/// What the gateway learns from the plant's status frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct PlantReport {
    /// Plant sim time (s).
    pub sim_time: f64,
    /// Channels with an active fault (bits).
    pub active_faults: u8,
    /// The plant reports a crash.
    pub crashed: bool,
    /// In ground contact.
    pub on_ground: bool,
    /// When the last status frame arrived (node clock, s).
    pub received_at: f64,
}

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
    gw_status: Option<(usize, [usize; 8])>,
    gw_setpoints: Option<(usize, [usize; 4])>,
    plant_status: Option<(usize, [usize; 5])>,
    scratch: Vec<f64>,
    cycles: u64,
    loop_overruns: u64,
    plant: PlantReport,
}

/// Sensor samples from the latest channel values (SI units).
pub fn sensors_from_channels(v: &ChannelValues) -> SensorOutputs {
    use Channel::*;
    let mut s = SensorOutputs::default();
    s.ahrs.rates = [v.get(GyroP), v.get(GyroQ), v.get(GyroR)];
    s.ahrs.euler = [v.get(AttRoll), v.get(AttPitch), v.get(AttYaw)];
    s.imu.gyro = s.ahrs.rates;
    s.imu.accel = [v.get(AccelX), v.get(AccelY), v.get(AccelZ)];
    s.air.ias = v.get(AirIas);
    s.air.tas = v.get(AirTas);
    s.baro_altitude = v.get(BaroAlt);
    s.gnss.pos = [v.get(GnssNorth), v.get(GnssEast), v.get(GnssDown)];
    s.gnss.vel = [v.get(GnssVelN), v.get(GnssVelE), v.get(GnssVelD)];
    s
}

impl ControlPath {
    /// The control path around `ap`, with GNSS latency `gnss_delay` (s).
    pub fn new(ap: Autopilot, gnss_delay: f64, db: Database, map: &BusMap) -> Self {
        Self::with_supervisor(ap, gnss_delay, db, map, SupervisorConfig::default())
    }

    /// As [`ControlPath::new`] with supervisor settings.
    pub fn with_supervisor(
        ap: Autopilot,
        gnss_delay: f64,
        db: Database,
        map: &BusMap,
        sup: SupervisorConfig,
    ) -> Self {
        let sig = |m: usize, n: &str| db.messages[m].signal_index(n);
        let gw_status = db.index_of_name("GW_STATUS").and_then(|m| {
            let names = [
                "GW_Mode",
                "GW_Armed",
                "GW_FailsafeCause",
                "GW_RcacEnabled",
                "GW_Phase",
                "GW_FaultySurfaces",
                "GW_LoopOverruns",
                "GW_E2eErrors",
            ];
            let mut idx = [0usize; 8];
            for (k, n) in names.iter().enumerate() {
                idx[k] = sig(m, n)?;
            }
            Some((m, idx))
        });
        let gw_setpoints = db.index_of_name("GW_SETPOINTS").and_then(|m| {
            let names = ["GWS_RollSp", "GWS_PitchSp", "GWS_Leg", "GWS_Phase"];
            let mut idx = [0usize; 4];
            for (k, n) in names.iter().enumerate() {
                idx[k] = sig(m, n)?;
            }
            Some((m, idx))
        });
        let plant_status = db.index_of_name("PLANT_STATUS").and_then(|m| {
            let names = [
                "PS_SimTime",
                "PS_ActiveFaults",
                "PS_Crashed",
                "PS_OnGround",
                "PS_Standby",
            ];
            let mut idx = [0usize; 5];
            for (k, n) in names.iter().enumerate() {
                idx[k] = sig(m, n)?;
            }
            Some((m, idx))
        });
        let longest = db
            .messages
            .iter()
            .map(|m| m.signals.len())
            .max()
            .unwrap_or(0);
        let codec = BusCodec::new(db, map, |c| !is_command(c));
        let cmd_msgs = codec.messages_with(is_command);
        Self {
            ap,
            est: Estimator::new(gnss_delay),
            codec,
            rx: ChannelValues::default(),
            tx: ChannelValues::default(),
            cmd_msgs,
            last_gnss: f64::NEG_INFINITY,
            sup: Supervisor::new(sup),
            resume_mode: Mode::Mission,
            gw_status,
            gw_setpoints,
            plant_status,
            scratch: vec![0.0; longest],
            cycles: 0,
            loop_overruns: 0,
            plant: PlantReport::default(),
        }
    }

    /// The supervisor's latest decision.
    pub fn supervisor(&self) -> &SupervisorState {
        self.sup.state()
    }

    /// What the plant last reported.
    pub fn plant_report(&self) -> &PlantReport {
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

    /// Receive counters.
    pub fn rx_stats(&self) -> &RxStats {
        self.codec.stats()
    }

    /// The latest received channel values.
    pub fn channels(&self) -> &ChannelValues {
        &self.rx
    }

    /// The estimator and the autopilot on given sensor samples.
    pub fn step_with_sensors(&mut self, s: &SensorOutputs, dt: f64) -> ActuatorCommands {
        let m = self.est.update(s, dt);
        self.ap.step(&m, dt)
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
                && let Some((ps, idx)) = self.plant_status
                && i == ps
                && self.codec.decode_values(&f, &mut self.scratch).is_some()
            {
                let v = &self.scratch;
                self.plant = PlantReport {
                    sim_time: v[idx[0]],
                    active_faults: v[idx[1]] as u8,
                    crashed: v[idx[2]] > 0.5,
                    on_ground: v[idx[3]] > 0.5,
                    received_at: now,
                };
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
            s.fresh |= fresh::GNSS;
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
        let Some((m, idx)) = self.gw_setpoints else {
            return;
        };
        let t = self.ap.telemetry();
        let v = &mut self.scratch;
        v.iter_mut().for_each(|x| *x = 0.0);
        v[idx[0]] = t.roll_sp;
        v[idx[1]] = t.pitch_sp;
        v[idx[2]] = f64::from(t.leg.min(15));
        v[idx[3]] = t.phase as u8 as f64;
        if let Some(f) = self.codec.encode_values(m, &self.scratch) {
            port.send(&f, now);
        }
    }

    fn send_status(&mut self, port: &mut impl CanPort, now: f64) {
        let Some((m, idx)) = self.gw_status else {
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
        .fold(0u32, |a, (i, on)| a | (u32::from(*on) << i));
        let v = &mut self.scratch;
        v.iter_mut().for_each(|x| *x = 0.0);
        v[idx[0]] = match self.ap.mode() {
            Mode::Mission => 0.0,
            Mode::Stabilized => 1.0,
            Mode::Failsafe => 2.0,
        };
        v[idx[1]] = f64::from(u8::from(st.armed));
        v[idx[2]] = st.failsafe as u8 as f64;
        v[idx[3]] = f64::from(rcac);
        v[idx[4]] = t.phase as u8 as f64;
        v[idx[5]] = f64::from(st.faulty);
        v[idx[6]] = self.loop_overruns.min(65_535) as f64;
        v[idx[7]] = self.codec.stats().e2e.errors().min(65_535) as f64;
        if let Some(f) = self.codec.encode_values(m, &self.scratch) {
            port.send(&f, now);
        }
    }

    /// Encodes and sends the actuator commands.
    pub fn send_commands(&mut self, port: &mut impl CanPort, act: &ActuatorCommands, now: f64) {
        let t = &mut self.tx;
        t.set(Channel::CmdLeftAileron, act.left_aileron, now);
        t.set(Channel::CmdRightAileron, act.right_aileron, now);
        t.set(Channel::CmdElevator, act.elevator, now);
        t.set(Channel::CmdRudder, act.rudder, now);
        t.set(Channel::CmdThrottle, act.throttle, now);
        t.set(Channel::CmdEscArm, 1.0, now);
        for k in 0..self.cmd_msgs.len() {
            if let Some(f) = self.codec.encode(self.cmd_msgs[k], &self.tx) {
                port.send(&f, now);
            }
        }
    }
}
