//! The control path shared by the lockstep runner and the real-time
//! gateway: received frames → channel values → state estimate →
//! autopilot step → command frames. Only the clock and the transport
//! differ between the two.

use controller::{ActuatorCommands, Autopilot};
use dbc::{BusMap, Channel, Database};
use plant_sim::sensors::{SensorOutputs, fresh};

use crate::bus_codec::{BusCodec, ChannelValues, RxStats, is_command};
use crate::can_bus::CanPort;
use crate::estimator::Estimator;

/// The gateway's side of the loop.
pub struct ControlPath {
    ap: Autopilot,
    est: Estimator,
    codec: BusCodec,
    rx: ChannelValues,
    tx: ChannelValues,
    cmd_msgs: Vec<usize>,
    last_gnss: f64,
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
        }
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

    /// One cycle on a CAN port: drain and decode, step, encode and send.
    pub fn step_bus(&mut self, port: &mut impl CanPort, now: f64, dt: f64) -> ActuatorCommands {
        while let Some(f) = port.recv() {
            self.codec.receive(&f, &mut self.rx);
        }
        let mut s = sensors_from_channels(&self.rx);
        let g = self.rx.time(Channel::GnssNorth);
        if g > self.last_gnss {
            s.fresh |= fresh::GNSS;
            self.last_gnss = g;
        }
        let act = self.step_with_sensors(&s, dt);
        self.send_commands(port, &act, now);
        act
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
