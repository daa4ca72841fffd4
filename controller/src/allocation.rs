//! Control allocation: normalised roll, pitch and yaw commands and throttle
//! to physical surface deflections (radians, trailing edge down positive).
//!
//! PX4's SITL mixer writes `ch0 = −δ_roll` for the left aileron because the
//! left servo is mounted mirrored. In physical terms a positive (right-wing-
//! down) roll command puts the left trailing edge down and the right one up:
//! left = +δ_roll·max, right = −δ_roll·max, so δa = ½(δ_L − δ_R) = δ_roll·max.
//! Pitch up needs trailing edge up (the Aerosonde's C_mδe < 0), yaw right
//! needs trailing edge left (C_nδr < 0), hence the minus signs below.

use crate::limit::Limit;
use crate::params::AllocationParams;

/// Normalised axis commands after clamping and trim.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct AxisCommands {
    /// Roll (−1..1 plus trim).
    pub roll: f64,
    /// Pitch.
    pub pitch: f64,
    /// Yaw.
    pub yaw: f64,
    /// Throttle (0..1).
    pub throttle: f64,
}

/// The actuator outputs, one per surface.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ActuatorCommands {
    /// Left aileron deflection (rad, TE down positive).
    pub left_aileron: f64,
    /// Right aileron deflection (rad, TE down positive).
    pub right_aileron: f64,
    /// Elevator deflection (rad, TE down positive).
    pub elevator: f64,
    /// Rudder deflection (rad, TE left positive).
    pub rudder: f64,
    /// Throttle (0..1).
    pub throttle: f64,
}

impl ActuatorCommands {
    /// The four deflections in bus order: left, right aileron, elevator,
    /// rudder (rad).
    pub fn deflections(&self) -> [f64; 4] {
        [
            self.left_aileron,
            self.right_aileron,
            self.elevator,
            self.rudder,
        ]
    }
}

/// Mixes axis commands to surfaces, each limited to its maximum.
pub fn allocate(c: &AxisCommands, p: &AllocationParams) -> ActuatorCommands {
    let sat = |v: f64, m: f64| if v.is_finite() { v.limit(-m, m) } else { 0.0 };
    ActuatorCommands {
        left_aileron: sat(c.roll * p.aileron_max, p.aileron_max),
        right_aileron: sat(-c.roll * p.aileron_max, p.aileron_max),
        elevator: sat(-c.pitch * p.elevator_max, p.elevator_max),
        rudder: sat(-c.yaw * p.rudder_max, p.rudder_max),
        throttle: if c.throttle.is_finite() {
            c.throttle.limit(0.0, 1.0)
        } else {
            0.0
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roll_is_antisymmetric_and_limited() {
        let p = AllocationParams::default();
        let a = allocate(
            &AxisCommands {
                roll: 0.5,
                pitch: 0.2,
                yaw: 0.1,
                throttle: 0.6,
            },
            &p,
        );
        assert!((a.left_aileron - 0.5 * p.aileron_max).abs() < 1e-15);
        assert_eq!(a.left_aileron, -a.right_aileron);
        assert!(a.elevator < 0.0 && a.rudder < 0.0);
        let b = allocate(
            &AxisCommands {
                roll: 3.0,
                pitch: f64::NAN,
                yaw: 0.0,
                throttle: 2.0,
            },
            &p,
        );
        assert_eq!(b.left_aileron, p.aileron_max);
        assert_eq!(b.elevator, 0.0);
        assert_eq!(b.throttle, 1.0);
    }
}
