//! `uavcan.equipment.actuator`: servo commands and feedback.

use serde::{Deserialize, Serialize};

use super::{DsdlField, DsdlType};
use crate::bits::{BitReader, BitWriter, sat_u};
use crate::bounded::BoundedVec;
use crate::error::DroneCanError;

/// `uavcan.equipment.actuator.Command`: one actuator's setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Command {
    /// Which actuator.
    pub actuator_id: u8,
    /// `COMMAND_TYPE_*`.
    pub command_type: u8,
    /// The setpoint in the unit of `command_type` (float16).
    pub command_value: f32,
}

impl Command {
    /// Unitless, −1 to 1.
    pub const COMMAND_TYPE_UNITLESS: u8 = 0;
    /// Position: metres or radians.
    pub const COMMAND_TYPE_POSITION: u8 = 1;
    /// Force: newtons or newton-metres.
    pub const COMMAND_TYPE_FORCE: u8 = 2;
    /// Speed: m/s or rad/s.
    pub const COMMAND_TYPE_SPEED: u8 = 3;
    /// PWM pulse width, µs.
    pub const COMMAND_TYPE_PWM: u8 = 4;
}

impl DsdlField for Command {
    const MIN_BITS: usize = 32;
    fn write(&self, w: &mut BitWriter, _tao: bool) {
        w.write(u64::from(self.actuator_id), 8);
        w.write(u64::from(self.command_type), 8);
        w.write_f16(self.command_value);
    }
    fn read(r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            actuator_id: r.read(8)? as u8,
            command_type: r.read(8)? as u8,
            command_value: r.read_f16()?,
        })
    }
}

/// `uavcan.equipment.actuator.ArrayCommand` (1010): setpoints for up to
/// 15 actuators; each actuator picks its own by ID.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArrayCommand {
    /// The setpoints.
    pub commands: BoundedVec<Command, 15>,
}

impl DsdlType for ArrayCommand {
    const NAME: &'static str = "uavcan.equipment.actuator.ArrayCommand";
    const ID: u16 = 1010;
    const SIGNATURE: u64 = 0xD8A7_4862_38EC_3AF3;
    fn write(&self, w: &mut BitWriter, tao: bool) {
        super::write_array(w, &self.commands, tao, Command::MIN_BITS, |w, c, t| {
            c.write(w, t);
        });
    }
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            commands: super::read_array(r, tao, Command::MIN_BITS, "commands", |r, t| {
                Command::read(r, t)
            })?,
        })
    }
}

/// `uavcan.equipment.actuator.Status` (1011): one actuator's feedback.
/// Unknown quantities are NaN.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Status {
    /// Which actuator.
    pub actuator_id: u8,
    /// Metres or radians (float16).
    pub position: f32,
    /// Newtons or newton-metres (float16).
    pub force: f32,
    /// m/s or rad/s (float16).
    pub speed: f32,
    /// Load, 0–100 % (7 bits; 127: unknown).
    pub power_rating_pct: u8,
}

impl Status {
    /// The load is not known.
    pub const POWER_RATING_PCT_UNKNOWN: u8 = 127;
}

impl DsdlType for Status {
    const NAME: &'static str = "uavcan.equipment.actuator.Status";
    const ID: u16 = 1011;
    const SIGNATURE: u64 = 0x5E9B_BA44_FAF1_EA04;
    fn write(&self, w: &mut BitWriter, _tao: bool) {
        w.write(u64::from(self.actuator_id), 8);
        w.write_f16(self.position);
        w.write_f16(self.force);
        w.write_f16(self.speed);
        w.write(0, 1);
        w.write(sat_u(u64::from(self.power_rating_pct), 7), 7);
    }
    fn read(r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        let actuator_id = r.read(8)? as u8;
        let position = r.read_f16()?;
        let force = r.read_f16()?;
        let speed = r.read_f16()?;
        r.skip(1)?;
        Ok(Self {
            actuator_id,
            position,
            force,
            speed,
            power_rating_pct: r.read(7)? as u8,
        })
    }
}
