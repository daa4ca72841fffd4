//! `uavcan.Timestamp`.

use serde::{Deserialize, Serialize};

use super::DsdlField;
use crate::bits::{BitReader, BitWriter};
use crate::error::DroneCanError;

/// `uavcan.Timestamp`: microseconds (truncated to 56 bits; 0: unknown).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Timestamp {
    /// µs.
    pub usec: u64,
}

impl DsdlField for Timestamp {
    const MIN_BITS: usize = 56;
    fn write(&self, w: &mut BitWriter, _tao: bool) {
        // `truncated uint56`: the high bits are dropped, not saturated
        w.write(self.usec & ((1 << 56) - 1), 56);
    }
    fn read(r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self { usec: r.read(56)? })
    }
}
