//! A clamp that cannot panic: `f64::clamp` aborts when its bounds are
//! inverted (min > max), which a bad parameter file or a demand computed
//! from one can cause. Every parameter-derived clamp on the control path
//! uses [`Limit::limit`] instead.

/// Clamping that never panics.
pub trait Limit {
    /// `self` clamped to `[lo, hi]`. Equal to `f64::clamp` when lo ≤ hi;
    /// with inverted bounds it returns `hi` instead of panicking. NaN stays
    /// NaN, as with `f64::clamp`.
    fn limit(self, lo: f64, hi: f64) -> f64;
}

impl Limit for f64 {
    #[inline]
    fn limit(self, lo: f64, hi: f64) -> f64 {
        if self.is_nan() {
            self
        } else {
            self.max(lo).min(hi)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Limit;

    #[test]
    fn equals_clamp_for_ordered_bounds_and_never_panics() {
        for v in [
            -3.0,
            -1.0,
            0.0,
            0.5,
            1.0,
            7.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            assert_eq!(v.limit(-1.0, 1.0), v.clamp(-1.0, 1.0));
        }
        assert!(f64::NAN.limit(0.0, 1.0).is_nan());
        assert_eq!(0.3.limit(0.5, 0.1), 0.1, "inverted bounds do not panic");
    }
}
