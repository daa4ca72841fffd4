//! Aerodynamic forces and moments of the Beard & McLain model: sigmoid
//! stall blend on C_L, quadratic drag polar, linear pitching moment, the
//! lateral derivatives, plus the symmetric ("flap") aileron terms.

use crate::airframe::Airframe;

/// Physical surface deflections (rad, trailing edge down positive; rudder
/// trailing edge left positive).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Surfaces {
    /// Left aileron.
    pub left_aileron: f64,
    /// Right aileron.
    pub right_aileron: f64,
    /// Elevator.
    pub elevator: f64,
    /// Rudder.
    pub rudder: f64,
}

impl Surfaces {
    /// Roll-effective aileron δa = ½(δ_L − δ_R).
    pub fn delta_a(&self) -> f64 {
        0.5 * (self.left_aileron - self.right_aileron)
    }
    /// Symmetric ("flap") part δf = ½(δ_L + δ_R).
    pub fn delta_f(&self) -> f64 {
        0.5 * (self.left_aileron + self.right_aileron)
    }
}

/// Air data relative to the airframe.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AirData {
    /// Airspeed V_a (m/s).
    pub va: f64,
    /// Angle of attack α (rad).
    pub alpha: f64,
    /// Sideslip β (rad).
    pub beta: f64,
    /// sin α, from the air-relative velocity (w_r / √(u_r² + w_r²)): the
    /// loads need it, and a division is cheaper than `sin_cos(α)`.
    pub sin_alpha: f64,
    /// cos α (u_r / √(u_r² + w_r²)).
    pub cos_alpha: f64,
}

impl AirData {
    /// From the air-relative body velocity.
    pub fn from_body(ur: f64, vr: f64, wr: f64) -> Self {
        let va = (ur * ur + vr * vr + wr * wr).sqrt();
        if va < 1e-6 {
            return Self {
                cos_alpha: 1.0,
                ..Self::default()
            };
        }
        let h = (ur * ur + wr * wr).sqrt();
        let (sin_alpha, cos_alpha) = if h > 0.0 {
            (wr / h, ur / h)
        } else {
            (0.0, 1.0)
        };
        Self {
            va,
            alpha: wr.atan2(ur),
            beta: (vr / va).clamp(-1.0, 1.0).asin(),
            sin_alpha,
            cos_alpha,
        }
    }
}

/// Aerodynamic force (body axes, N) and moment (N·m), gravity and thrust excluded.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AeroLoads {
    /// Force along x, y, z.
    pub force: [f64; 3],
    /// Moment l, m, n.
    pub moment: [f64; 3],
}

/// The stall blend σ(α).
pub fn stall_blend(alpha: f64, m: f64, alpha0: f64) -> f64 {
    let a = (-m * (alpha - alpha0)).exp();
    let b = (m * (alpha + alpha0)).exp();
    (1.0 + a + b) / ((1.0 + a) * (1.0 + b))
}

/// [`stall_blend`] with one exponential: a·b = e^(2Mα₀) is a constant of
/// the airframe (`exp_2m_alpha0`), so b = e^(2Mα₀)/a. Equal to it within
/// rounding; an `a` beyond f64's range (|α| ≫ 10 rad) falls back to it.
pub fn stall_blend_with(alpha: f64, m: f64, alpha0: f64, exp_2m_alpha0: f64) -> f64 {
    let a = (-m * (alpha - alpha0)).exp();
    if !(a.is_normal() && a < 1e300) {
        return stall_blend(alpha, m, alpha0);
    }
    let b = exp_2m_alpha0 / a;
    (1.0 + a + b) / ((1.0 + a) * (1.0 + b))
}

/// The airframe's constants of [`aero_loads`], computed once per plant
/// instead of in every one of the RK4 stages.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AeroConstants {
    /// e^(2Mα₀) of the stall blend.
    exp_2m_alpha0: f64,
    /// π·e·AR of the induced drag.
    induced_drag_denominator: f64,
}

impl AeroConstants {
    /// From the airframe.
    pub fn new(af: &Airframe) -> Self {
        let lo = &af.longitudinal;
        Self {
            exp_2m_alpha0: (2.0 * lo.m * lo.alpha0).exp(),
            induced_drag_denominator: std::f64::consts::PI * af.geometry.e * af.aspect_ratio(),
        }
    }
}

/// Aerodynamic loads for air data `ad`, body rates `pqr` and surfaces `d`.
pub fn aero_loads(af: &Airframe, ad: &AirData, pqr: [f64; 3], d: &Surfaces) -> AeroLoads {
    aero_loads_with(af, &AeroConstants::new(af), ad, pqr, d)
}

/// [`aero_loads`] with the airframe's constants `k` computed beforehand.
pub fn aero_loads_with(
    af: &Airframe,
    k: &AeroConstants,
    ad: &AirData,
    pqr: [f64; 3],
    d: &Surfaces,
) -> AeroLoads {
    let va = ad.va;
    if va < 0.1 {
        return AeroLoads::default();
    }
    let g = &af.geometry;
    let lo = &af.longitudinal;
    let la = &af.lateral;
    let (alpha, beta) = (ad.alpha, ad.beta);
    let [p, q, r] = pqr;
    let qbar = 0.5 * g.rho * va * va;
    let (de, da, dr, df) = (d.elevator, d.delta_a(), d.rudder, d.delta_f());

    let sig = stall_blend_with(alpha, lo.m, lo.alpha0, k.exp_2m_alpha0);
    let (sa, ca) = (ad.sin_alpha, ad.cos_alpha);
    let cl_lin = lo.c_l_0 + lo.c_l_alpha * alpha;
    let cl_alpha = (1.0 - sig) * cl_lin + sig * 2.0 * alpha.signum() * sa * sa * ca;
    let cd_alpha = lo.c_d_p + cl_lin * cl_lin / k.induced_drag_denominator;
    let c_half = g.c / (2.0 * va);
    let b_half = g.b / (2.0 * va);
    let lift = qbar
        * g.s
        * (cl_alpha + lo.c_l_q * c_half * q + lo.c_l_delta_e * de + af.flap.c_l_delta_f * df);
    let drag = qbar * g.s * (cd_alpha + lo.c_d_q * c_half * q + lo.c_d_delta_e * de);
    let fx = -ca * drag + sa * lift;
    let fz = -sa * drag - ca * lift;
    let fy = qbar
        * g.s
        * (la.c_y_0
            + la.c_y_beta * beta
            + la.c_y_p * b_half * p
            + la.c_y_r * b_half * r
            + la.c_y_delta_a * da
            + la.c_y_delta_r * dr);
    let l = qbar
        * g.s
        * g.b
        * (la.c_ell_0
            + la.c_ell_beta * beta
            + la.c_ell_p * b_half * p
            + la.c_ell_r * b_half * r
            + la.c_ell_delta_a * da
            + la.c_ell_delta_r * dr);
    let m = qbar
        * g.s
        * g.c
        * (lo.c_m_0
            + lo.c_m_alpha * alpha
            + lo.c_m_q * c_half * q
            + lo.c_m_delta_e * de
            + af.flap.c_m_delta_f * df);
    let n = qbar
        * g.s
        * g.b
        * (la.c_n_0
            + la.c_n_beta * beta
            + la.c_n_p * b_half * p
            + la.c_n_r * b_half * r
            + la.c_n_delta_a * da
            + la.c_n_delta_r * dr);
    AeroLoads {
        force: [fx, fy, fz],
        moment: [l, m, n],
    }
}
