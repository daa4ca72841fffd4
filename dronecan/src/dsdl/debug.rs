//! `uavcan.protocol.debug`.

use serde::{Deserialize, Serialize};

use super::DsdlType;
use crate::bits::{BitReader, BitWriter};
use crate::bounded::BoundedText;
use crate::error::DroneCanError;

/// `uavcan.protocol.debug.KeyValue` (16370): a named value. With a key of
/// at most 3 bytes the transfer fits one CAN frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeyValue {
    /// The value (float32).
    pub value: f32,
    /// The key (at most 58 bytes).
    pub key: BoundedText<58>,
}

impl DsdlType for KeyValue {
    const NAME: &'static str = "uavcan.protocol.debug.KeyValue";
    const ID: u16 = 16370;
    const SIGNATURE: u64 = 0xE02F_25D6_E0C9_8AE0;
    fn write(&self, w: &mut BitWriter, tao: bool) {
        w.write_f32(self.value);
        super::write_array(w, &self.key.0, tao, 8, |w, b, _| w.write(u64::from(*b), 8));
    }
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            value: r.read_f32()?,
            key: BoundedText(super::read_array(r, tao, 8, "key", |r, _| {
                Ok(r.read(8)? as u8)
            })?),
        })
    }
}
