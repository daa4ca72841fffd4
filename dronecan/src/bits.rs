//! DSDL's bit stream (UAVCAN v0): fields are packed back to back, most
//! significant bit of each byte first; a value wider than 8 bits is cut
//! into bytes least significant first, the last (most significant) piece
//! holding the remaining bits. Payloads are padded with zeros to a byte.

use crate::error::DroneCanError;

/// The largest payload of any supported type (bytes):
/// `uavcan.protocol.GetNodeInfo` responses are at most 377.
pub const MAX_PAYLOAD: usize = 384;

/// Writes fields into a fixed buffer.
#[derive(Debug, Clone)]
pub struct BitWriter {
    buf: [u8; MAX_PAYLOAD],
    bit: usize,
}

impl Default for BitWriter {
    fn default() -> Self {
        Self {
            buf: [0; MAX_PAYLOAD],
            bit: 0,
        }
    }
}

impl BitWriter {
    /// An empty stream.
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts over.
    pub fn clear(&mut self) {
        self.buf.fill(0);
        self.bit = 0;
    }

    /// Appends the low `len` bits of `value` (`len` ≤ 64). Bits beyond the
    /// buffer are dropped: the types' bounded arrays keep every payload
    /// inside [`MAX_PAYLOAD`].
    pub fn write(&mut self, value: u64, len: u32) {
        let mut k = 0;
        while k < len {
            let piece = (len - k).min(8);
            let v = (value >> k) & ((1u64 << piece) - 1);
            for b in (0..piece).rev() {
                self.push_bit((v >> b) & 1 == 1);
            }
            k += piece;
        }
    }

    fn push_bit(&mut self, one: bool) {
        let byte = self.bit / 8;
        if let Some(b) = self.buf.get_mut(byte) {
            if one {
                *b |= 0x80 >> (self.bit % 8);
            }
            self.bit += 1;
        }
    }

    /// Appends a signed value as `len`-bit two's complement.
    pub fn write_signed(&mut self, value: i64, len: u32) {
        self.write(value as u64, len);
    }

    /// Appends a float16 field.
    pub fn write_f16(&mut self, value: f32) {
        self.write(u64::from(crate::float16::f16_from_f32(value)), 16);
    }

    /// Appends a float32 field, infinities saturated to ±f32::MAX
    /// (DSDL's default `saturated` cast mode; NaN stays NaN).
    pub fn write_f32(&mut self, value: f32) {
        let v = value.clamp(-f32::MAX, f32::MAX);
        self.write(u64::from(v.to_bits()), 32);
    }

    /// Bits written.
    pub fn bit_len(&self) -> usize {
        self.bit
    }

    /// The payload, padded to whole bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.buf[..self.bit.div_ceil(8)]
    }
}

/// Reads fields from a payload.
#[derive(Debug, Clone, Copy)]
pub struct BitReader<'a> {
    data: &'a [u8],
    bit: usize,
    type_name: &'static str,
}

impl<'a> BitReader<'a> {
    /// A reader over `data`, for a type called `type_name` (for errors).
    pub fn new(data: &'a [u8], type_name: &'static str) -> Self {
        Self {
            data,
            bit: 0,
            type_name,
        }
    }

    /// Bits not read yet.
    pub fn remaining(&self) -> usize {
        (self.data.len() * 8).saturating_sub(self.bit)
    }

    /// The type being read (for errors).
    pub fn type_name(&self) -> &'static str {
        self.type_name
    }

    /// The error of a payload that ends too early.
    pub fn truncated(&self) -> DroneCanError {
        DroneCanError::Truncated {
            type_name: self.type_name,
            bytes: self.data.len(),
        }
    }

    /// Reads a `len`-bit unsigned field (`len` ≤ 64).
    pub fn read(&mut self, len: u32) -> Result<u64, DroneCanError> {
        if self.remaining() < len as usize {
            return Err(self.truncated());
        }
        let mut value = 0u64;
        let mut k = 0;
        while k < len {
            let piece = (len - k).min(8);
            let mut v = 0u64;
            for _ in 0..piece {
                let byte = self.data[self.bit / 8];
                v = (v << 1) | u64::from((byte >> (7 - self.bit % 8)) & 1);
                self.bit += 1;
            }
            value |= v << k;
            k += piece;
        }
        Ok(value)
    }

    /// Reads a `len`-bit two's-complement field.
    pub fn read_signed(&mut self, len: u32) -> Result<i64, DroneCanError> {
        let raw = self.read(len)?;
        let shift = 64 - len;
        Ok(((raw << shift) as i64) >> shift)
    }

    /// Reads a float16 field.
    pub fn read_f16(&mut self) -> Result<f32, DroneCanError> {
        Ok(crate::float16::f32_from_f16(self.read(16)? as u16))
    }

    /// Reads a float32 field.
    pub fn read_f32(&mut self) -> Result<f32, DroneCanError> {
        Ok(f32::from_bits(self.read(32)? as u32))
    }

    /// Skips `len` void bits.
    pub fn skip(&mut self, len: u32) -> Result<(), DroneCanError> {
        self.read(len).map(|_| ())
    }
}

/// Width of a dynamic array's length prefix: ⌈log2(max + 1)⌉ bits.
pub const fn length_bits(max: usize) -> u32 {
    usize::BITS - max.leading_zeros()
}

/// Saturates `v` to an unsigned `len`-bit field.
pub fn sat_u(v: u64, len: u32) -> u64 {
    v.min(if len >= 64 { u64::MAX } else { (1 << len) - 1 })
}

/// Saturates `v` to a signed `len`-bit field.
pub fn sat_i(v: i64, len: u32) -> i64 {
    let max = (1i64 << (len - 1)) - 1;
    v.clamp(-max - 1, max)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 14-bit value: its low byte first, then its top 6 bits.
    #[test]
    fn wide_values_go_low_byte_first() {
        let mut w = BitWriter::new();
        w.write(0x2ABC, 14);
        w.write(0b11, 2);
        assert_eq!(w.bytes(), &[0xBC, 0b1010_1011]);
        let mut r = BitReader::new(w.bytes(), "t");
        assert_eq!(r.read(14).ok(), Some(0x2ABC));
        assert_eq!(r.read(2).ok(), Some(0b11));
        assert!(r.read(1).is_err());
    }

    #[test]
    fn signed_and_prefix_widths() {
        let mut w = BitWriter::new();
        w.write_signed(-3, 5);
        w.write_signed(-8192, 14);
        let mut r = BitReader::new(w.bytes(), "t");
        assert_eq!(r.read_signed(5).ok(), Some(-3));
        assert_eq!(r.read_signed(14).ok(), Some(-8192));
        assert_eq!(length_bits(15), 4);
        assert_eq!(length_bits(16), 5);
        assert_eq!(length_bits(1), 1);
        assert_eq!(length_bits(80), 7);
        assert_eq!(length_bits(255), 8);
        assert_eq!(sat_i(9000, 14), 8191);
        assert_eq!(sat_u(200, 7), 127);
    }
}
