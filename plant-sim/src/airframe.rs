//! The airframe as data: every parameter of the Beard & McLain model,
//! loaded from TOML (`airframes/aerosonde.toml`) and validated.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{PlantError, check};

/// Mass and inertia.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassProps {
    /// Mass (kg).
    pub mass: f64,
    /// J_x (kg·m²).
    pub jx: f64,
    /// J_y (kg·m²).
    pub jy: f64,
    /// J_z (kg·m²).
    pub jz: f64,
    /// J_xz (kg·m²).
    pub jxz: f64,
}

/// Wing geometry and environment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Wing area S (m²).
    pub s: f64,
    /// Span b (m).
    pub b: f64,
    /// Mean chord c (m).
    pub c: f64,
    /// Oswald efficiency e.
    pub e: f64,
    /// Air density ρ (kg/m³).
    pub rho: f64,
    /// Gravity g (m/s²).
    pub g: f64,
}

/// Longitudinal coefficients (per rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Longitudinal {
    /// C_L0.
    pub c_l_0: f64,
    /// C_Lα.
    pub c_l_alpha: f64,
    /// C_Lq.
    pub c_l_q: f64,
    /// C_Lδe.
    pub c_l_delta_e: f64,
    /// C_D0 (kept for reference: the drag polar below uses C_Dp).
    pub c_d_0: f64,
    /// C_Dα (kept for reference).
    pub c_d_alpha: f64,
    /// C_Dq.
    pub c_d_q: f64,
    /// C_Dδe.
    pub c_d_delta_e: f64,
    /// C_Dp, parasitic drag of the quadratic polar.
    pub c_d_p: f64,
    /// C_m0.
    pub c_m_0: f64,
    /// C_mα.
    pub c_m_alpha: f64,
    /// C_mq.
    pub c_m_q: f64,
    /// C_mδe.
    pub c_m_delta_e: f64,
    /// Stall-blend sharpness M.
    pub m: f64,
    /// Stall angle α0 (rad).
    pub alpha0: f64,
}

/// Lateral coefficients (per rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lateral {
    /// C_Y0.
    pub c_y_0: f64,
    /// C_Yβ.
    pub c_y_beta: f64,
    /// C_Yp.
    pub c_y_p: f64,
    /// C_Yr.
    pub c_y_r: f64,
    /// C_Yδa.
    pub c_y_delta_a: f64,
    /// C_Yδr.
    pub c_y_delta_r: f64,
    /// C_l0.
    pub c_ell_0: f64,
    /// C_lβ.
    pub c_ell_beta: f64,
    /// C_lp.
    pub c_ell_p: f64,
    /// C_lr.
    pub c_ell_r: f64,
    /// C_lδa.
    pub c_ell_delta_a: f64,
    /// C_lδr.
    pub c_ell_delta_r: f64,
    /// C_n0.
    pub c_n_0: f64,
    /// C_nβ.
    pub c_n_beta: f64,
    /// C_np.
    pub c_n_p: f64,
    /// C_nr.
    pub c_n_r: f64,
    /// C_nδa.
    pub c_n_delta_a: f64,
    /// C_nδr.
    pub c_n_delta_r: f64,
}

/// The symmetric ("flap") part of the two ailerons, ½(δ_L + δ_R).
/// The Beard model has no such term; these two coefficients are this
/// project's estimate (see the airframe file's comments).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Flap {
    /// ΔC_L per rad of symmetric aileron deflection.
    pub c_l_delta_f: f64,
    /// ΔC_m per rad of symmetric aileron deflection.
    pub c_m_delta_f: f64,
}

/// Propeller and motor (McLain's propeller addendum).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Propulsion {
    /// Propeller diameter D (m).
    pub d_prop: f64,
    /// Motor velocity constant K_V (V·s/rad).
    pub k_v: f64,
    /// Motor torque constant K_Q (N·m/A).
    pub k_q: f64,
    /// Winding resistance R (Ω).
    pub r_motor: f64,
    /// No-load current i_0 (A).
    pub i0: f64,
    /// Supply voltage at full throttle (V).
    pub v_max: f64,
    /// C_Q2.
    pub c_q2: f64,
    /// C_Q1.
    pub c_q1: f64,
    /// C_Q0.
    pub c_q0: f64,
    /// C_T2.
    pub c_t2: f64,
    /// C_T1.
    pub c_t1: f64,
    /// C_T0.
    pub c_t0: f64,
}

/// A complete airframe.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Airframe {
    /// Mass and inertia.
    pub mass: MassProps,
    /// Geometry and environment.
    pub geometry: Geometry,
    /// Longitudinal aerodynamics.
    pub longitudinal: Longitudinal,
    /// Lateral aerodynamics.
    pub lateral: Lateral,
    /// Symmetric aileron (flap) effect.
    pub flap: Flap,
    /// Propulsion.
    pub propulsion: Propulsion,
}

/// The Aerosonde airframe file shipped with the crate.
pub const AEROSONDE_TOML: &str = include_str!("../airframes/aerosonde.toml");

impl Airframe {
    /// The shipped Aerosonde (C_Dp = 0.043 for closed-loop energy balance).
    pub fn aerosonde() -> Self {
        // The shipped file is validated by a unit test; fall back to nothing.
        match Self::from_toml_str(AEROSONDE_TOML, "airframes/aerosonde.toml") {
            Ok(a) => a,
            Err(e) => unreachable_airframe(e),
        }
    }

    /// The Aerosonde exactly as the published test vectors were generated
    /// (C_Dp = 0, no flap terms).
    pub fn aerosonde_reference() -> Self {
        let mut a = Self::aerosonde();
        a.longitudinal.c_d_p = 0.0;
        a.flap = Flap {
            c_l_delta_f: 0.0,
            c_m_delta_f: 0.0,
        };
        a
    }

    /// Parses and validates a TOML airframe; `path` names it in errors.
    pub fn from_toml_str(s: &str, path: &str) -> Result<Self, PlantError> {
        let a: Self = toml::from_str(s).map_err(|e| PlantError::Toml {
            path: path.into(),
            message: e.to_string(),
        })?;
        a.validate()?;
        Ok(a)
    }

    /// Loads and validates an airframe file.
    pub fn load(path: &Path) -> Result<Self, PlantError> {
        let s = std::fs::read_to_string(path).map_err(|e| PlantError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&s, &path.display().to_string())
    }

    /// Rejects non-physical values, naming the field.
    pub fn validate(&self) -> Result<(), PlantError> {
        self.validate_mass_and_geometry()?;
        self.validate_longitudinal()?;
        self.validate_lateral()?;
        self.validate_propulsion()
    }

    fn validate_mass_and_geometry(&self) -> Result<(), PlantError> {
        let m = &self.mass;
        check("mass.mass", m.mass, m.mass > 0.0, "must be > 0")?;
        check("mass.jx", m.jx, m.jx > 0.0, "must be > 0")?;
        check("mass.jy", m.jy, m.jy > 0.0, "must be > 0")?;
        check("mass.jz", m.jz, m.jz > 0.0, "must be > 0")?;
        check(
            "mass.jxz",
            m.jxz,
            m.jx * m.jz - m.jxz * m.jxz > 0.0,
            "J_x·J_z − J_xz² must be > 0",
        )?;
        let g = &self.geometry;
        check("geometry.s", g.s, g.s > 0.0, "must be > 0")?;
        check("geometry.b", g.b, g.b > 0.0, "must be > 0")?;
        check("geometry.c", g.c, g.c > 0.0, "must be > 0")?;
        check(
            "geometry.e",
            g.e,
            g.e > 0.0 && g.e <= 1.0,
            "must be in (0, 1]",
        )?;
        check("geometry.rho", g.rho, g.rho > 0.0, "must be > 0")?;
        check("geometry.g", g.g, g.g > 0.0, "must be > 0")?;
        Ok(())
    }

    fn validate_longitudinal(&self) -> Result<(), PlantError> {
        let l = &self.longitudinal;
        for (f, v) in [
            ("longitudinal.c_l_0", l.c_l_0),
            ("longitudinal.c_l_q", l.c_l_q),
            ("longitudinal.c_l_delta_e", l.c_l_delta_e),
            ("longitudinal.c_d_0", l.c_d_0),
            ("longitudinal.c_d_alpha", l.c_d_alpha),
            ("longitudinal.c_d_q", l.c_d_q),
            ("longitudinal.c_d_delta_e", l.c_d_delta_e),
            ("longitudinal.c_m_0", l.c_m_0),
            ("longitudinal.c_m_delta_e", l.c_m_delta_e),
        ] {
            check(f, v, true, "must be finite")?;
        }
        check(
            "longitudinal.c_l_alpha",
            l.c_l_alpha,
            l.c_l_alpha > 0.0,
            "lift slope must be > 0",
        )?;
        check("longitudinal.c_d_p", l.c_d_p, l.c_d_p >= 0.0, "must be ≥ 0")?;
        check(
            "longitudinal.c_m_alpha",
            l.c_m_alpha,
            l.c_m_alpha < 0.0,
            "must be < 0 (static stability)",
        )?;
        check(
            "longitudinal.c_m_q",
            l.c_m_q,
            l.c_m_q <= 0.0,
            "pitch damping must be ≤ 0",
        )?;
        check("longitudinal.m", l.m, l.m > 0.0, "must be > 0")?;
        check(
            "longitudinal.alpha0",
            l.alpha0,
            l.alpha0 > 0.0 && l.alpha0 < 1.5,
            "must be in (0, 1.5) rad",
        )?;
        Ok(())
    }

    /// The lateral coefficients and the flap's.
    fn validate_lateral(&self) -> Result<(), PlantError> {
        let t = &self.lateral;
        for (f, v) in [
            ("lateral.c_y_0", t.c_y_0),
            ("lateral.c_y_beta", t.c_y_beta),
            ("lateral.c_y_p", t.c_y_p),
            ("lateral.c_y_r", t.c_y_r),
            ("lateral.c_y_delta_a", t.c_y_delta_a),
            ("lateral.c_y_delta_r", t.c_y_delta_r),
            ("lateral.c_ell_0", t.c_ell_0),
            ("lateral.c_ell_beta", t.c_ell_beta),
            ("lateral.c_ell_r", t.c_ell_r),
            ("lateral.c_ell_delta_a", t.c_ell_delta_a),
            ("lateral.c_ell_delta_r", t.c_ell_delta_r),
            ("lateral.c_n_0", t.c_n_0),
            ("lateral.c_n_beta", t.c_n_beta),
            ("lateral.c_n_p", t.c_n_p),
            ("lateral.c_n_delta_a", t.c_n_delta_a),
            ("lateral.c_n_delta_r", t.c_n_delta_r),
        ] {
            check(f, v, true, "must be finite")?;
        }
        check(
            "lateral.c_ell_p",
            t.c_ell_p,
            t.c_ell_p < 0.0,
            "roll damping must be < 0",
        )?;
        check(
            "lateral.c_n_r",
            t.c_n_r,
            t.c_n_r < 0.0,
            "yaw damping must be < 0",
        )?;
        check(
            "flap.c_l_delta_f",
            self.flap.c_l_delta_f,
            true,
            "must be finite",
        )?;
        check(
            "flap.c_m_delta_f",
            self.flap.c_m_delta_f,
            true,
            "must be finite",
        )?;
        Ok(())
    }

    fn validate_propulsion(&self) -> Result<(), PlantError> {
        let p = &self.propulsion;
        check("propulsion.d_prop", p.d_prop, p.d_prop > 0.0, "must be > 0")?;
        check("propulsion.k_v", p.k_v, p.k_v > 0.0, "must be > 0")?;
        check("propulsion.k_q", p.k_q, p.k_q > 0.0, "must be > 0")?;
        check(
            "propulsion.r_motor",
            p.r_motor,
            p.r_motor > 0.0,
            "must be > 0",
        )?;
        check("propulsion.i0", p.i0, p.i0 >= 0.0, "must be ≥ 0")?;
        check("propulsion.v_max", p.v_max, p.v_max > 0.0, "must be > 0")?;
        check(
            "propulsion.c_q0",
            p.c_q0,
            p.c_q0 > 0.0,
            "must be > 0 (the quadratic for Ω needs a > 0)",
        )?;
        for (f, v) in [
            ("propulsion.c_q1", p.c_q1),
            ("propulsion.c_q2", p.c_q2),
            ("propulsion.c_t0", p.c_t0),
            ("propulsion.c_t1", p.c_t1),
            ("propulsion.c_t2", p.c_t2),
        ] {
            check(f, v, true, "must be finite")?;
        }
        Ok(())
    }

    /// Aspect ratio b²/S.
    pub fn aspect_ratio(&self) -> f64 {
        self.geometry.b * self.geometry.b / self.geometry.s
    }
}

#[cold]
fn unreachable_airframe(e: PlantError) -> Airframe {
    // The shipped file is covered by `shipped_airframe_is_valid`; reaching this
    // means the crate was built from a corrupted source tree.
    panic!("the shipped aerosonde.toml is invalid: {e}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_airframe_is_valid() {
        Airframe::from_toml_str(AEROSONDE_TOML, "aerosonde.toml").expect("valid");
        assert!((Airframe::aerosonde().aspect_ratio() - 15.245).abs() < 1e-3);
    }

    #[test]
    fn missing_field_is_named() {
        let s = AEROSONDE_TOML.replace("jy = 1.135", "");
        let e = Airframe::from_toml_str(&s, "x.toml").unwrap_err();
        assert!(e.to_string().contains("jy"), "{e}");
    }

    #[test]
    fn non_physical_value_is_named() {
        let s = AEROSONDE_TOML.replace("mass = 11.0", "mass = -1.0");
        match Airframe::from_toml_str(&s, "x.toml") {
            Err(PlantError::InvalidParam { field, .. }) => assert_eq!(field, "mass.mass"),
            other => panic!("{other:?}"),
        }
        let s = AEROSONDE_TOML.replace("c_m_alpha = -2.74", "c_m_alpha = 2.74");
        match Airframe::from_toml_str(&s, "x.toml") {
            Err(PlantError::InvalidParam { field, .. }) => {
                assert_eq!(field, "longitudinal.c_m_alpha")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn unreadable_file_is_an_error() {
        assert!(matches!(
            Airframe::load(Path::new("/nonexistent/a.toml")),
            Err(PlantError::Io { .. })
        ));
    }
}
