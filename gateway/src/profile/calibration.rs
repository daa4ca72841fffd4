//! Per-surface calibration of an airframe's servos: how a surface
//! deflection becomes a servo command and a servo's feedback becomes a
//! surface deflection, and the limits the gateway enforces after
//! allocation. Angles are radians here (degrees in the profile file).
//!
//! ```text
//! servo command  = trim + direction          · ratio · δ
//! δ measured     = feedback_direction · (feedback − trim) / ratio
//! ```
//!
//! `direction` is −1 when a positive servo command moves the surface the
//! negative way (trailing edge up; rudder: right). `feedback_direction`
//! is the same by default: the servo reports its own position. A servo
//! whose feedback has the other sign (a servo reversed in its own
//! configuration, a sign slip in a DBC) is what `hil actuator-test`
//! reports as reversed.

use dbc::surface::SURFACES;
use serde::{Deserialize, Serialize};

/// One surface's servo, as written in a profile (degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceSpec {
    /// +1, or −1 for a reversed servo.
    #[serde(default = "one_i8")]
    pub direction: i8,
    /// Sign of the feedback against the surface (default: `direction`).
    #[serde(default)]
    pub feedback_direction: Option<i8>,
    /// Servo degrees per surface degree (linkage ratio), > 0.
    #[serde(default = "one")]
    pub ratio: f64,
    /// Servo command (deg) that puts the surface at neutral.
    #[serde(default)]
    pub trim_deg: f64,
    /// Most negative deflection the gateway commands (deg).
    pub min_deg: f64,
    /// Most positive deflection the gateway commands (deg).
    pub max_deg: f64,
    /// Fastest deflection rate the gateway commands (deg/s).
    pub max_rate_dps: f64,
}

fn one() -> f64 {
    1.0
}

fn one_i8() -> i8 {
    1
}

/// One surface's calibration, validated, in radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SurfaceCalibration {
    /// +1 or −1.
    pub direction: f64,
    /// +1 or −1.
    pub feedback_direction: f64,
    /// Servo angle per surface angle.
    pub ratio: f64,
    /// Servo command at neutral (rad).
    pub trim: f64,
    /// Lower deflection limit (rad).
    pub min: f64,
    /// Upper deflection limit (rad).
    pub max: f64,
    /// Rate limit (rad/s).
    pub max_rate: f64,
}

impl SurfaceCalibration {
    /// The bench's servo: straight through, ±30° (the DBC's command
    /// range), 600 °/s (the servo model's own slew limit).
    pub const BENCH: SurfaceCalibration = SurfaceCalibration {
        direction: 1.0,
        feedback_direction: 1.0,
        ratio: 1.0,
        trim: 0.0,
        min: -30.0 * std::f64::consts::PI / 180.0,
        max: 30.0 * std::f64::consts::PI / 180.0,
        max_rate: 600.0 * std::f64::consts::PI / 180.0,
    };

    /// Validates a profile entry; the error says which field and why.
    pub fn from_spec(s: &SurfaceSpec) -> Result<Self, (&'static str, String)> {
        let sign = |v: i8, f: &'static str| match v {
            1 => Ok(1.0),
            -1 => Ok(-1.0),
            _ => Err((f, format!("must be 1 or -1, got {v}"))),
        };
        let direction = sign(s.direction, "direction")?;
        let feedback_direction = sign(
            s.feedback_direction.unwrap_or(s.direction),
            "feedback_direction",
        )?;
        if !(s.ratio.is_finite() && s.ratio > 0.05 && s.ratio < 20.0) {
            return Err(("ratio", format!("must be within 0.05..20, got {}", s.ratio)));
        }
        if !(s.trim_deg.is_finite() && s.trim_deg.abs() <= 45.0) {
            return Err((
                "trim_deg",
                format!("must be within ±45°, got {}", s.trim_deg),
            ));
        }
        if !(s.min_deg.is_finite() && s.min_deg < 0.0 && s.min_deg >= -60.0) {
            return Err((
                "min_deg",
                format!("must be below 0° and at least -60°, got {}", s.min_deg),
            ));
        }
        if !(s.max_deg.is_finite() && s.max_deg > 0.0 && s.max_deg <= 60.0) {
            return Err((
                "max_deg",
                format!("must be above 0° and at most 60°, got {}", s.max_deg),
            ));
        }
        if !(s.max_rate_dps.is_finite() && s.max_rate_dps >= 5.0 && s.max_rate_dps <= 2000.0) {
            return Err((
                "max_rate_dps",
                format!("must be within 5..2000 °/s, got {}", s.max_rate_dps),
            ));
        }
        Ok(Self {
            direction,
            feedback_direction,
            ratio: s.ratio,
            trim: s.trim_deg.to_radians(),
            min: s.min_deg.to_radians(),
            max: s.max_deg.to_radians(),
            max_rate: s.max_rate_dps.to_radians(),
        })
    }

    /// The servo command for deflection `delta` (rad).
    #[inline]
    pub fn to_servo(&self, delta: f64) -> f64 {
        self.trim + self.direction * self.ratio * delta
    }

    /// The deflection a servo command `cmd` produces (the plant's view).
    #[inline]
    pub fn servo_to_surface(&self, cmd: f64) -> f64 {
        self.direction * (cmd - self.trim) / self.ratio
    }

    /// The feedback a servo reports at deflection `delta` (the plant's view).
    #[inline]
    pub fn feedback_of(&self, delta: f64) -> f64 {
        self.trim + self.feedback_direction * self.ratio * delta
    }

    /// The deflection a feedback value `fb` means (the gateway's view).
    #[inline]
    pub fn surface_of_feedback(&self, fb: f64) -> f64 {
        self.feedback_direction * (fb - self.trim) / self.ratio
    }

    /// The servo commands the limits can produce, lowest first (rad).
    pub fn servo_range(&self) -> (f64, f64) {
        let (a, b) = (self.to_servo(self.min), self.to_servo(self.max));
        (a.min(b), a.max(b))
    }
}

/// The calibration of every surface, in bus order.
pub type Calibration = [SurfaceCalibration; SURFACES];

/// The bench calibration of every surface.
pub const BENCH_CALIBRATION: Calibration = [SurfaceCalibration::BENCH; SURFACES];

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> SurfaceSpec {
        SurfaceSpec {
            direction: -1,
            feedback_direction: None,
            ratio: 1.5,
            trim_deg: 2.0,
            min_deg: -20.0,
            max_deg: 25.0,
            max_rate_dps: 200.0,
        }
    }

    #[test]
    fn a_consistent_pair_round_trips_and_a_reversed_feedback_flips() {
        let c = SurfaceCalibration::from_spec(&spec()).expect("valid");
        for d in [-0.3, 0.0, 0.1, 0.4] {
            let cmd = c.to_servo(d);
            assert!((c.servo_to_surface(cmd) - d).abs() < 1e-12);
            assert!((c.surface_of_feedback(c.feedback_of(d)) - d).abs() < 1e-12);
        }
        // a servo reversed on the plant side only, its feedback not
        let plant = SurfaceCalibration {
            direction: 1.0,
            feedback_direction: -1.0,
            ..c
        };
        let d = 0.2;
        let actual = plant.servo_to_surface(c.to_servo(d));
        assert!((actual + d).abs() < 1e-12);
        assert!((c.surface_of_feedback(plant.feedback_of(actual)) + d).abs() < 1e-12);
        let (lo, hi) = c.servo_range();
        assert!(lo < hi && (hi - c.to_servo(c.min)).abs() < 1e-12);
    }

    #[test]
    fn bad_entries_name_their_field() {
        for (f, bad) in [
            (
                "direction",
                SurfaceSpec {
                    direction: 2,
                    ..spec()
                },
            ),
            (
                "ratio",
                SurfaceSpec {
                    ratio: 0.0,
                    ..spec()
                },
            ),
            (
                "min_deg",
                SurfaceSpec {
                    min_deg: 5.0,
                    ..spec()
                },
            ),
            (
                "max_deg",
                SurfaceSpec {
                    max_deg: f64::NAN,
                    ..spec()
                },
            ),
            (
                "max_rate_dps",
                SurfaceSpec {
                    max_rate_dps: 0.0,
                    ..spec()
                },
            ),
            (
                "trim_deg",
                SurfaceSpec {
                    trim_deg: 90.0,
                    ..spec()
                },
            ),
        ] {
            let (field, _) = SurfaceCalibration::from_spec(&bad).expect_err(f);
            assert_eq!(field, f);
        }
    }
}
