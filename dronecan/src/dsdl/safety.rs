//! `uavcan.equipment.safety`.

use serde::{Deserialize, Serialize};

use super::DsdlType;
use crate::bits::{BitReader, BitWriter};
use crate::error::DroneCanError;

/// `uavcan.equipment.safety.ArmingStatus` (1100): whether the system is
/// armed (the ESCs and servos may act).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmingStatus {
    /// `STATUS_DISARMED` (0) or `STATUS_FULLY_ARMED` (255).
    pub status: u8,
}

impl ArmingStatus {
    /// Disarmed.
    pub const STATUS_DISARMED: u8 = 0;
    /// Fully armed.
    pub const STATUS_FULLY_ARMED: u8 = 255;
}

impl DsdlType for ArmingStatus {
    const NAME: &'static str = "uavcan.equipment.safety.ArmingStatus";
    const ID: u16 = 1100;
    const SIGNATURE: u64 = 0x8700_F375_556A_8003;
    fn write(&self, w: &mut BitWriter, _tao: bool) {
        w.write(u64::from(self.status), 8);
    }
    fn read(r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            status: r.read(8)? as u8,
        })
    }
}
