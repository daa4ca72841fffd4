//! `uavcan.equipment.esc`: motor commands and telemetry.

use serde::{Deserialize, Serialize};

use super::DsdlType;
use crate::bits::{BitReader, BitWriter, sat_i, sat_u};
use crate::bounded::BoundedVec;
use crate::error::DroneCanError;

/// `uavcan.equipment.esc.RawCommand` (1030): one command per ESC index,
/// −8192 to 8191 (negative: reverse, where supported).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RawCommand {
    /// Commands (int14), by ESC index.
    pub cmd: BoundedVec<i16, 20>,
}

impl RawCommand {
    /// Full forward command.
    pub const MAX: i16 = 8191;
}

impl DsdlType for RawCommand {
    const NAME: &'static str = "uavcan.equipment.esc.RawCommand";
    const ID: u16 = 1030;
    const SIGNATURE: u64 = 0x217F_5C87_D7EC_951D;
    fn write(&self, w: &mut BitWriter, tao: bool) {
        super::write_array(w, &self.cmd, tao, 14, |w, c, _| {
            w.write_signed(sat_i(i64::from(*c), 14), 14);
        });
    }
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            cmd: super::read_array(r, tao, 14, "cmd", |r, _| Ok(r.read_signed(14)? as i16))?,
        })
    }
}

/// `uavcan.equipment.esc.Status` (1034): one ESC's telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Status {
    /// Errors since the motor started.
    pub error_count: u32,
    /// V (float16).
    pub voltage: f32,
    /// A (float16).
    pub current: f32,
    /// K (float16).
    pub temperature: f32,
    /// rev/min (int18).
    pub rpm: i32,
    /// Demand, % of maximum power (7 bits).
    pub power_rating_pct: u8,
    /// Index into `RawCommand.cmd` (5 bits).
    pub esc_index: u8,
}

impl DsdlType for Status {
    const NAME: &'static str = "uavcan.equipment.esc.Status";
    const ID: u16 = 1034;
    const SIGNATURE: u64 = 0xA9AF_28AE_A2FB_B254;
    fn write(&self, w: &mut BitWriter, _tao: bool) {
        w.write(u64::from(self.error_count), 32);
        w.write_f16(self.voltage);
        w.write_f16(self.current);
        w.write_f16(self.temperature);
        w.write_signed(sat_i(i64::from(self.rpm), 18), 18);
        w.write(sat_u(u64::from(self.power_rating_pct), 7), 7);
        w.write(sat_u(u64::from(self.esc_index), 5), 5);
    }
    fn read(r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            error_count: r.read(32)? as u32,
            voltage: r.read_f16()?,
            current: r.read_f16()?,
            temperature: r.read_f16()?,
            rpm: r.read_signed(18)? as i32,
            power_rating_pct: r.read(7)? as u8,
            esc_index: r.read(5)? as u8,
        })
    }
}
