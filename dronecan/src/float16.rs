//! IEEE 754 half precision, converted the way libuavcan and pydronecan do
//! (Fabian Giesen's branch-light algorithm: the 13 dropped mantissa bits
//! are rounded by adding half an ulp after masking), so encoded frames
//! agree bit for bit with the reference implementation.

/// The largest finite half-precision value.
pub const F16_MAX: f32 = 65504.0;

/// Half-precision bits of `x`. Finite values beyond ±65504 are saturated
/// first (DSDL's default `saturated` cast mode); NaN stays NaN.
pub fn f16_from_f32(x: f32) -> u16 {
    let x = x.clamp(-F16_MAX, F16_MAX);
    let bits = x.to_bits();
    let sign = bits & 0x8000_0000;
    let magnitude = bits ^ sign;
    let out = if magnitude >= 0x7F80_0000 {
        // NaN (infinities were saturated above)
        if magnitude > 0x7F80_0000 {
            0x7FFF
        } else {
            0x7C00
        }
    } else {
        // rescale the exponent by 2^-112, then round the dropped bits
        let scaled = f32::from_bits(magnitude & !0xFFF) * f32::from_bits(15 << 23);
        let rounded = scaled.to_bits().wrapping_add(0x1000).min(31 << 23);
        (rounded >> 13) & 0xFFFF
    };
    (out | (sign >> 16)) as u16
}

/// The value of half-precision bits.
pub fn f32_from_f16(h: u16) -> f32 {
    let h = u32::from(h);
    let mut v = f32::from_bits((h & 0x7FFF) << 13) * f32::from_bits((254 - 15) << 23);
    if v >= f32::from_bits((127 + 16) << 23) {
        // exponent all ones: infinity or NaN survives
        v = f32::from_bits(v.to_bits() | (255 << 23));
    }
    f32::from_bits(v.to_bits() | ((h & 0x8000) << 16))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        assert_eq!(f16_from_f32(1.0), 0x3C00);
        assert_eq!(f16_from_f32(-2.0), 0xC000);
        assert_eq!(f16_from_f32(0.0), 0x0000);
        assert_eq!(f16_from_f32(65504.0), 0x7BFF);
        assert_eq!(f16_from_f32(1e9), 0x7BFF, "saturated, not infinite");
        assert_eq!(f16_from_f32(f32::INFINITY), 0x7BFF);
        assert_eq!(f16_from_f32(f32::NAN), 0x7FFF);
        assert_eq!(f32_from_f16(0x3C00), 1.0);
        assert_eq!(f32_from_f16(0x7C00), f32::INFINITY);
        assert!(f32_from_f16(0x7FFF).is_nan());
        assert_eq!(f32_from_f16(0x0001), 2f32.powi(-24), "smallest subnormal");
    }

    /// Every finite half survives f16 → f32 → f16.
    #[test]
    fn every_half_round_trips() {
        for h in 0..=u16::MAX {
            let v = f32_from_f16(h);
            if v.is_finite() {
                assert_eq!(f16_from_f32(v), h, "{h:#06x}");
            }
        }
    }

    /// The conversion rounds to the nearest half (within half an ulp).
    #[test]
    fn rounding_error_is_half_an_ulp() {
        for i in 0..20_000 {
            let x = (i as f32 - 10_000.0) * 0.731;
            let back = f32_from_f16(f16_from_f32(x));
            let ulp = f32_from_f16(f16_from_f32(x.abs()) + 1) - f32_from_f16(f16_from_f32(x.abs()));
            assert!((back - x).abs() <= ulp * 0.5 + 1e-12, "{x} → {back}");
        }
    }
}
