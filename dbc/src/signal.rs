//! One signal's precomputed bit layout and its physical conversion.
//!
//! Intel (little-endian) signals are read from the frame as a
//! little-endian u64: `raw = (word >> start) & mask`. Motorola
//! (big-endian) signals use the DBC's "sawtooth" numbering: the start bit
//! is the MSB, at bit `start % 8` of byte `start / 8`. In a big-endian u64
//! (byte 0 first) that MSB is at index `8·(start/8) + 7 − start%8` counted
//! from the most significant bit, so `raw = (word_be >> shift) & mask` with
//! `shift = 63 − (msb_index + size − 1)`.

use serde::Serialize;

/// Byte order of a signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum ByteOrder {
    /// Intel.
    LittleEndian,
    /// Motorola.
    BigEndian,
}

/// How the raw bits are interpreted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum ValueKind {
    /// Unsigned integer.
    Unsigned,
    /// Two's-complement integer.
    Signed,
    /// IEEE 754 single (32 bits, `SIG_VALTYPE_ 1`).
    Float32,
    /// IEEE 754 double (64 bits, `SIG_VALTYPE_ 2`).
    Float64,
}

/// Multiplexing role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Mux {
    /// Always present.
    Plain,
    /// The multiplexor switch.
    Switch,
    /// Present when the switch has this value.
    When(u64),
}

/// A compiled signal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Signal {
    /// Name.
    pub name: String,
    /// DBC start bit.
    pub start: u16,
    /// Width in bits.
    pub size: u16,
    /// Byte order.
    pub byte_order: ByteOrder,
    /// Interpretation.
    pub kind: ValueKind,
    /// Physical = raw·factor + offset.
    pub factor: f64,
    /// Offset.
    pub offset: f64,
    /// Physical minimum (None when the DBC gives [0|0]).
    pub min: Option<f64>,
    /// Physical maximum.
    pub max: Option<f64>,
    /// Unit.
    pub unit: String,
    /// Multiplexing.
    pub mux: Mux,
    /// Value table (`VAL_`).
    pub values: Vec<(i64, String)>,
    /// Comment (`CM_ SG_`).
    pub comment: String,
    pub(crate) shift: u32,
    pub(crate) mask: u64,
    pub(crate) inv_factor: f64,
    /// Clamp range (±∞ when the DBC gives none).
    pub(crate) lo: f64,
    pub(crate) hi: f64,
}

impl Signal {
    /// Bits this signal occupies, as a mask over Intel bit indices
    /// (bit `i` = bit `i % 8` of byte `i / 8`).
    pub fn occupancy(&self) -> u64 {
        match self.byte_order {
            ByteOrder::LittleEndian => self.mask << self.shift,
            ByteOrder::BigEndian => {
                // BE word bit p (0 = LSB) is byte 7 − p/8, bit p%8.
                let be = self.mask << self.shift;
                let mut m = 0u64;
                for p in 0..64 {
                    if be >> p & 1 == 1 {
                        m |= 1 << ((7 - p / 8) * 8 + p % 8);
                    }
                }
                m
            }
        }
    }

    /// Extracts the raw bits from the frame read as little-endian (`le`)
    /// and big-endian (`be`) words.
    #[inline]
    pub(crate) fn raw_from_words(&self, le: u64, be: u64) -> u64 {
        let w = match self.byte_order {
            ByteOrder::LittleEndian => le,
            ByteOrder::BigEndian => be,
        };
        (w >> self.shift) & self.mask
    }

    /// ORs the raw bits into the little-endian or big-endian word.
    #[inline]
    pub(crate) fn or_into_words(&self, raw: u64, le: &mut u64, be: &mut u64) {
        let v = (raw & self.mask) << self.shift;
        match self.byte_order {
            ByteOrder::LittleEndian => *le |= v,
            ByteOrder::BigEndian => *be |= v,
        }
    }

    /// Extracts the raw bits from an 8-byte buffer.
    #[inline]
    pub fn raw(&self, data: &[u8; 8]) -> u64 {
        let word = match self.byte_order {
            ByteOrder::LittleEndian => u64::from_le_bytes(*data),
            ByteOrder::BigEndian => u64::from_be_bytes(*data),
        };
        (word >> self.shift) & self.mask
    }

    /// Writes raw bits into an 8-byte buffer, leaving other bits untouched.
    #[inline]
    pub fn put_raw(&self, data: &mut [u8; 8], raw: u64) {
        let m = self.mask << self.shift;
        let v = (raw & self.mask) << self.shift;
        match self.byte_order {
            ByteOrder::LittleEndian => {
                let w = (u64::from_le_bytes(*data) & !m) | v;
                *data = w.to_le_bytes();
            }
            ByteOrder::BigEndian => {
                let w = (u64::from_be_bytes(*data) & !m) | v;
                *data = w.to_be_bytes();
            }
        }
    }

    /// Raw bits → physical value.
    #[inline]
    pub fn to_physical(&self, raw: u64) -> f64 {
        let v = match self.kind {
            ValueKind::Unsigned => raw as f64,
            ValueKind::Signed => {
                let s = 64 - u32::from(self.size);
                (((raw << s) as i64) >> s) as f64
            }
            ValueKind::Float32 => f64::from(f32::from_bits(raw as u32)),
            ValueKind::Float64 => f64::from_bits(raw),
        };
        v * self.factor + self.offset
    }

    /// Physical value → raw bits, clamped to the signal's [min, max] and to
    /// what its bits can hold. Returns the raw bits and whether it clamped.
    /// The caller has checked that `phys` is finite.
    #[inline]
    pub fn to_raw(&self, phys: f64) -> (u64, bool) {
        let mut clamped = false;
        let mut p = phys;
        if p < self.lo {
            p = self.lo;
            clamped = true;
        } else if p > self.hi {
            p = self.hi;
            clamped = true;
        }
        let x = (p - self.offset) * self.inv_factor;
        let raw = match self.kind {
            ValueKind::Float32 => u64::from((x as f32).to_bits()),
            ValueKind::Float64 => x.to_bits(),
            ValueKind::Unsigned => {
                let r = round_half_away(x);
                let hi = self.mask as i128;
                if r < 0 {
                    clamped = true;
                    0
                } else if i128::from(r) > hi {
                    clamped = true;
                    self.mask
                } else {
                    r as u64
                }
            }
            ValueKind::Signed => {
                let r = round_half_away(x);
                let half = 1i64 << (self.size - 1).min(62);
                let r = if r < -half {
                    clamped = true;
                    -half
                } else if r > half - 1 {
                    clamped = true;
                    half - 1
                } else {
                    r
                };
                (r as u64) & self.mask
            }
        };
        (raw, clamped)
    }

    /// The physical values the signal can carry: its bits' range, within
    /// the declared `[min|max]` when the DBC declares one.
    pub fn physical_range(&self) -> (f64, f64) {
        let (r0, r1) = match self.kind {
            ValueKind::Unsigned => (0.0, self.mask as f64),
            ValueKind::Signed => {
                let half = (1u64 << (self.size - 1).min(62)) as f64;
                (-half, half - 1.0)
            }
            ValueKind::Float32 | ValueKind::Float64 => (f64::NEG_INFINITY, f64::INFINITY),
        };
        let (a, b) = (
            r0 * self.factor + self.offset,
            r1 * self.factor + self.offset,
        );
        let (mut lo, mut hi) = (a.min(b), a.max(b));
        if let (Some(min), Some(max)) = (self.min, self.max)
            && min < max
        {
            lo = lo.max(min);
            hi = hi.min(max);
        }
        (lo, hi)
    }

    /// The quantisation step (one raw count) in physical units.
    pub fn resolution(&self) -> f64 {
        self.factor.abs()
    }
}

/// Rounds half away from zero with a truncating cast (no libm call);
/// saturates at the i64 range.
#[inline]
fn round_half_away(x: f64) -> i64 {
    if x >= 0.0 {
        (x + 0.5) as i64
    } else {
        (x - 0.5) as i64
    }
}

/// Computes shift and mask; `None` if the layout leaves the 64-bit frame.
pub(crate) fn layout(start: u16, size: u16, order: ByteOrder) -> Option<(u32, u64)> {
    if size == 0 || size > 64 {
        return None;
    }
    let mask = if size == 64 {
        u64::MAX
    } else {
        (1u64 << size) - 1
    };
    match order {
        ByteOrder::LittleEndian => {
            if u32::from(start) + u32::from(size) > 64 {
                return None;
            }
            Some((u32::from(start), mask))
        }
        ByteOrder::BigEndian => {
            if start > 63 {
                return None;
            }
            let msb = u32::from(start / 8) * 8 + 7 - u32::from(start % 8);
            let lsb = msb + u32::from(size) - 1;
            if lsb > 63 {
                return None;
            }
            Some((63 - lsb, mask))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sig(start: u16, size: u16, order: ByteOrder, kind: ValueKind) -> Signal {
        let (shift, mask) = layout(start, size, order).expect("fits");
        Signal {
            name: "S".into(),
            start,
            size,
            byte_order: order,
            kind,
            factor: 1.0,
            offset: 0.0,
            min: None,
            max: None,
            unit: String::new(),
            mux: Mux::Plain,
            values: Vec::new(),
            comment: String::new(),
            shift,
            mask,
            inv_factor: 1.0,
            lo: f64::NEG_INFINITY,
            hi: f64::INFINITY,
        }
    }

    /// Intel, 12 bits from bit 4: bytes [0xA0, 0x5B] → raw 0x5BA.
    #[test]
    fn intel_known_answer() {
        let s = sig(4, 12, ByteOrder::LittleEndian, ValueKind::Unsigned);
        let mut d = [0u8; 8];
        d[0] = 0xA0;
        d[1] = 0x5B;
        assert_eq!(s.raw(&d), 0x5BA);
        let mut e = [0u8; 8];
        s.put_raw(&mut e, 0x5BA);
        assert_eq!(e, d);
        assert_eq!(s.occupancy(), 0xFFF0);
    }

    /// Motorola, start bit 7 (MSB of byte 0), 16 bits: bytes [0x12, 0x34] → 0x1234.
    /// Motorola, start bit 11 (bit 3 of byte 1), 12 bits: MSB nibble in the
    /// low nibble of byte 1, then byte 2: bytes [_, 0x0A, 0xBC] → 0xABC.
    #[test]
    fn motorola_known_answer() {
        let s = sig(7, 16, ByteOrder::BigEndian, ValueKind::Unsigned);
        let mut d = [0u8; 8];
        d[0] = 0x12;
        d[1] = 0x34;
        assert_eq!(s.raw(&d), 0x1234);
        assert_eq!(s.occupancy(), 0xFFFF);
        let s = sig(11, 12, ByteOrder::BigEndian, ValueKind::Unsigned);
        let mut d = [0u8; 8];
        d[1] = 0x0A;
        d[2] = 0xBC;
        assert_eq!(s.raw(&d), 0xABC);
        let mut e = [0u8; 8];
        s.put_raw(&mut e, 0xABC);
        assert_eq!(e, d);
        assert_eq!(s.occupancy(), 0x00FF_0F00);
    }

    #[test]
    fn signed_and_float_interpretation() {
        let s = sig(0, 16, ByteOrder::LittleEndian, ValueKind::Signed);
        assert_eq!(s.to_physical(0xFFFF), -1.0);
        assert_eq!(s.to_physical(0x8000), -32768.0);
        assert_eq!(s.to_raw(-2.0).0, 0xFFFE);
        let f = sig(0, 32, ByteOrder::LittleEndian, ValueKind::Float32);
        let (r, c) = f.to_raw(1.5);
        assert!(!c);
        assert_eq!(f.to_physical(r), 1.5);
    }

    #[test]
    fn clamps_to_range_and_bits() {
        let mut s = sig(0, 8, ByteOrder::LittleEndian, ValueKind::Unsigned);
        assert_eq!(s.to_raw(300.0), (255, true));
        assert_eq!(s.to_raw(-1.0), (0, true));
        s.min = Some(10.0);
        s.max = Some(20.0);
        (s.lo, s.hi) = (10.0, 20.0);
        assert_eq!(s.to_raw(25.0), (20, true));
        assert_eq!(s.to_raw(15.0), (15, false));
    }

    #[test]
    fn layouts_beyond_the_frame_are_rejected() {
        assert!(layout(60, 8, ByteOrder::LittleEndian).is_none());
        assert!(layout(56, 8, ByteOrder::LittleEndian).is_some());
        assert!(layout(63, 2, ByteOrder::BigEndian).is_some()); // bits 7 and 6 of byte 7
        assert!(layout(57, 10, ByteOrder::BigEndian).is_none());
        assert!(layout(0, 0, ByteOrder::LittleEndian).is_none());
    }
}
