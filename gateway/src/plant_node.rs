//! The plant as CAN nodes: receives servo and ESC commands, emits sensor
//! frames and servo/ESC feedback at the DBC's cycle times. One call of
//! [`PlantNode::tick`] is one physics step.

use dbc::{BusMap, Channel, Database};
use plant_sim::{Plant, SurfaceCommands};

use crate::bus_codec::{BusCodec, ChannelValues, RxOutcome, is_command};
use crate::can_bus::CanPort;

/// A periodic transmission.
#[derive(Debug, Clone, Copy)]
struct TxSlot {
    message: usize,
    period_ticks: u64,
    /// Servo index (0..4) if this is a servo-feedback message.
    servo: Option<usize>,
    phase: u64,
}

/// The plant behind its CAN interface.
pub struct PlantNode {
    plant: Plant,
    codec: BusCodec,
    rx: ChannelValues,
    out: ChannelValues,
    tx: Vec<TxSlot>,
    tick: u64,
    cmd: SurfaceCommands,
}

fn servo_of(c: Channel) -> Option<usize> {
    use Channel::*;
    match c {
        FbLeftAileronPos | FbLeftAileronCurrent | FbLeftAileronTemp | FbLeftAileronStatus => {
            Some(0)
        }
        FbRightAileronPos | FbRightAileronCurrent | FbRightAileronTemp | FbRightAileronStatus => {
            Some(1)
        }
        FbElevatorPos | FbElevatorCurrent | FbElevatorTemp | FbElevatorStatus => Some(2),
        FbRudderPos | FbRudderCurrent | FbRudderTemp | FbRudderStatus => Some(3),
        _ => None,
    }
}

impl PlantNode {
    /// Wraps `plant`; frames are coded with `db` and `map`.
    pub fn new(plant: Plant, db: Database, map: &BusMap) -> Self {
        let codec = BusCodec::new(db, map, is_command);
        let dt_ms = plant.dt() * 1000.0;
        let mut tx = Vec::new();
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
                .find_map(servo_of);
            // spread the slow messages over the ticks of their period
            let phase = (tx.len() as u64) % period_ticks;
            tx.push(TxSlot {
                message: i,
                period_ticks,
                servo,
                phase,
            });
        }
        Self {
            plant,
            codec,
            rx: ChannelValues::default(),
            out: ChannelValues::default(),
            tx,
            tick: 0,
            cmd: SurfaceCommands::default(),
        }
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The plant, mutable (fault injection while running).
    pub fn plant_mut(&mut self) -> &mut Plant {
        &mut self.plant
    }

    /// Receive counters.
    pub fn rx_stats(&self) -> &crate::bus_codec::RxStats {
        self.codec.stats()
    }

    /// One physics step: take commands, step, send what is due.
    pub fn tick(&mut self, port: &mut impl CanPort) {
        let now = self.plant.time();
        let mut got = false;
        while let Some(f) = port.recv() {
            if let RxOutcome::Accepted(_) = self.codec.receive(&f, &mut self.rx) {
                got = true;
            }
        }
        if got {
            let r = &self.rx;
            self.cmd = SurfaceCommands {
                left_aileron: r.get(Channel::CmdLeftAileron),
                right_aileron: r.get(Channel::CmdRightAileron),
                elevator: r.get(Channel::CmdElevator),
                rudder: r.get(Channel::CmdRudder),
                throttle: r.get(Channel::CmdThrottle),
            };
            self.plant.set_commands(&self.cmd);
        }
        self.plant.step();
        self.publish(port, now);
        self.tick += 1;
    }

    fn publish(&mut self, port: &mut impl CanPort, now: f64) {
        let due_any = self
            .tx
            .iter()
            .any(|s| self.tick % s.period_ticks == s.phase);
        if !due_any {
            return;
        }
        self.fill_sensors(now);
        let fb = self.plant.servo_feedback();
        for k in 0..self.tx.len() {
            let s = self.tx[k];
            if self.tick % s.period_ticks != s.phase {
                continue;
            }
            if let Some(i) = s.servo {
                let f = fb[i];
                if !f.valid {
                    continue; // dropout: the servo is silent
                }
                let (pos, cur, temp, st) = [
                    (
                        Channel::FbLeftAileronPos,
                        Channel::FbLeftAileronCurrent,
                        Channel::FbLeftAileronTemp,
                        Channel::FbLeftAileronStatus,
                    ),
                    (
                        Channel::FbRightAileronPos,
                        Channel::FbRightAileronCurrent,
                        Channel::FbRightAileronTemp,
                        Channel::FbRightAileronStatus,
                    ),
                    (
                        Channel::FbElevatorPos,
                        Channel::FbElevatorCurrent,
                        Channel::FbElevatorTemp,
                        Channel::FbElevatorStatus,
                    ),
                    (
                        Channel::FbRudderPos,
                        Channel::FbRudderCurrent,
                        Channel::FbRudderTemp,
                        Channel::FbRudderStatus,
                    ),
                ][i];
                self.out.set(pos, f.position, now);
                self.out.set(cur, f.current, now);
                self.out.set(temp, f.temperature, now);
                self.out.set(st, f64::from(f.status), now);
            }
            if let Some(frame) = self.codec.encode(s.message, &self.out) {
                port.send(&frame, now);
            }
        }
    }

    fn fill_sensors(&mut self, now: f64) {
        let s = *self.plant.sensors();
        let t = *self.plant.truth();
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
            (GnssVelN, s.gnss.vel[0]),
            (GnssVelE, s.gnss.vel[1]),
            (GnssVelD, s.gnss.vel[2]),
            (EscRpm, t.motor_omega * 60.0 / std::f64::consts::TAU),
            (EscCurrent, t.motor_current),
        ] {
            o.set(c, v, now);
        }
    }
}
