//! Airframe uncertainty: the aircraft flown is not the aircraft the gains
//! were tuned for. Mass, centre of gravity, the main aerodynamic
//! derivatives and servo lag are scaled or shifted from the nominal model,
//! as a Monte Carlo campaign draws them.

use serde::{Deserialize, Serialize};

use crate::error::{PlantError, check};
use crate::plant::PlantConfig;

/// Deviations of one airframe from the nominal model. The default is the
/// nominal aircraft (every scale 1, no shift).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Uncertainty {
    /// Mass scale; the inertias scale with it (same geometry, denser).
    pub mass: f64,
    /// Centre-of-gravity shift aft of the reference, as a fraction of the
    /// mean chord: C_m gains C_L × shift (less static margin when aft).
    pub cg: f64,
    /// Scale of the lift-curve slope C_L_α.
    pub c_l_alpha: f64,
    /// Scale of the pitch stiffness C_m_α.
    pub c_m_alpha: f64,
    /// Scale of the parasitic drag C_D_0 (and C_D_p).
    pub c_d_0: f64,
    /// Scale of every control derivative (aileron, elevator, rudder).
    pub control: f64,
    /// Scale of every servo's lag: time constant and transport delay.
    pub servo_lag: f64,
}

impl Default for Uncertainty {
    fn default() -> Self {
        Self {
            mass: 1.0,
            cg: 0.0,
            c_l_alpha: 1.0,
            c_m_alpha: 1.0,
            c_d_0: 1.0,
            control: 1.0,
            servo_lag: 1.0,
        }
    }
}

impl Uncertainty {
    /// Whether this is the nominal aircraft.
    pub fn is_nominal(&self) -> bool {
        *self == Self::default()
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), PlantError> {
        let scale = |field: &str, v: f64, lo: f64, hi: f64| {
            check(
                field,
                v,
                v.is_finite() && (lo..=hi).contains(&v),
                "out of the range the model stays meaningful in",
            )
        };
        scale("uncertainty.mass", self.mass, 0.5, 2.0)?;
        scale("uncertainty.cg", self.cg, -0.3, 0.3)?;
        scale("uncertainty.c_l_alpha", self.c_l_alpha, 0.5, 1.5)?;
        scale("uncertainty.c_m_alpha", self.c_m_alpha, 0.25, 2.0)?;
        scale("uncertainty.c_d_0", self.c_d_0, 0.5, 3.0)?;
        scale("uncertainty.control", self.control, 0.25, 1.5)?;
        scale("uncertainty.servo_lag", self.servo_lag, 0.1, 10.0)
    }

    /// Applies the deviations to `c` (then validate `c` as usual: a long
    /// servo delay can exceed what the servo model holds).
    pub fn apply(&self, c: &mut PlantConfig) {
        let m = &mut c.airframe.mass;
        m.mass *= self.mass;
        m.jx *= self.mass;
        m.jy *= self.mass;
        m.jz *= self.mass;
        m.jxz *= self.mass;
        let lon = &mut c.airframe.longitudinal;
        lon.c_l_alpha *= self.c_l_alpha;
        lon.c_m_alpha *= self.c_m_alpha;
        // The CG moves aft by `cg` chords: the lift acts that far ahead of
        // it, C_m += C_L × cg (after the stiffness scale, on the scaled lift).
        lon.c_m_0 += lon.c_l_0 * self.cg;
        lon.c_m_alpha += lon.c_l_alpha * self.cg;
        lon.c_d_0 *= self.c_d_0;
        lon.c_d_p *= self.c_d_0;
        lon.c_m_delta_e *= self.control;
        lon.c_l_delta_e *= self.control;
        let lat = &mut c.airframe.lateral;
        lat.c_ell_delta_a *= self.control;
        lat.c_n_delta_a *= self.control;
        lat.c_y_delta_r *= self.control;
        lat.c_ell_delta_r *= self.control;
        lat.c_n_delta_r *= self.control;
        for s in &mut c.servos {
            s.tau *= self.servo_lag;
            s.delay *= self.servo_lag;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_changes_nothing() {
        let mut c = PlantConfig::aerosonde(1);
        Uncertainty::default().apply(&mut c);
        assert_eq!(c, PlantConfig::aerosonde(1));
    }

    #[test]
    fn an_aft_cg_reduces_the_static_margin() {
        let mut c = PlantConfig::aerosonde(1);
        let before = c.airframe.longitudinal.c_m_alpha;
        Uncertainty {
            cg: 0.1,
            ..Uncertainty::default()
        }
        .apply(&mut c);
        // C_m_α is negative (stable); an aft CG makes it less so.
        assert!(c.airframe.longitudinal.c_m_alpha > before, "{before}");
        assert!(c.validate().is_ok());
    }

    #[test]
    fn out_of_range_fields_are_named() {
        let u = Uncertainty {
            mass: 3.0,
            ..Uncertainty::default()
        };
        let e = u
            .validate()
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("uncertainty.mass"), "{e}");
    }
}
