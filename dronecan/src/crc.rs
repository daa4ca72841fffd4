//! The transfer CRC: CRC-16-CCITT-FALSE (polynomial 0x1021, initial value
//! 0xFFFF, no reflection, no final XOR), seeded with the data type
//! signature (64 bits, little-endian) and then run over the payload
//! (DroneCAN specification §4.1, "Transfer payload").

/// CRC-16-CCITT-FALSE state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TransferCrc(u16);

impl Default for TransferCrc {
    fn default() -> Self {
        Self(0xFFFF)
    }
}

impl TransferCrc {
    /// The CRC after the data type signature: where every transfer of the
    /// type starts.
    pub const fn seeded(signature: u64) -> Self {
        let bytes = signature.to_le_bytes();
        let mut crc = Self(0xFFFF);
        let mut i = 0;
        while i < 8 {
            crc = crc.byte(bytes[i]);
            i += 1;
        }
        crc
    }

    /// One more byte.
    pub const fn byte(self, b: u8) -> Self {
        let mut c = self.0 ^ ((b as u16) << 8);
        let mut k = 0;
        while k < 8 {
            c = if c & 0x8000 != 0 {
                (c << 1) ^ 0x1021
            } else {
                c << 1
            };
            k += 1;
        }
        Self(c)
    }

    /// More bytes.
    pub fn bytes(mut self, data: &[u8]) -> Self {
        for &b in data {
            self = self.byte(b);
        }
        self
    }

    /// The CRC value.
    pub const fn value(self) -> u16 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The catalogue check value of CRC-16/CCITT-FALSE.
    #[test]
    fn check_value() {
        assert_eq!(TransferCrc::default().bytes(b"123456789").value(), 0x29B1);
    }

    /// pydronecan's `base_crc` of uavcan.protocol.NodeStatus and of
    /// uavcan.equipment.actuator.ArrayCommand.
    #[test]
    fn seeded_with_signatures() {
        assert_eq!(TransferCrc::seeded(0x0f08_68d0_c1a7_c6f1).value(), 0xbe5f);
        assert_eq!(TransferCrc::seeded(0xd8a7_4862_38ec_3af3).value(), 0x5e37);
    }
}
