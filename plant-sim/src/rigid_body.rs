//! 6-DOF rigid-body equations of motion: NED flat earth, body-frame
//! velocity, scalar-first quaternion, fixed-step RK4.
//!
//! State x = [p_n p_e p_d u v w e0 e1 e2 e3 p q r].

use crate::aerodynamics::{AeroConstants, AirData, Surfaces, aero_loads_with};
use crate::airframe::Airframe;
use crate::propulsion::{PropOutput, propeller};

/// Length of the state vector.
pub const NX: usize = 13;
/// The state vector.
pub type StateVec = [f64; NX];

/// Inertia constants Γ1…Γ8 of Beard & McLain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gammas {
    g: [f64; 8],
    jy: f64,
}

impl Gammas {
    /// From the airframe's inertia.
    pub fn new(af: &Airframe) -> Self {
        let m = &af.mass;
        let (jx, jy, jz, jxz) = (m.jx, m.jy, m.jz, m.jxz);
        let gam = jx * jz - jxz * jxz;
        Self {
            g: [
                jxz * (jx - jy + jz) / gam,
                (jz * (jz - jy) + jxz * jxz) / gam,
                jz / gam,
                jxz / gam,
                (jz - jx) / jy,
                jxz / jy,
                ((jx - jy) * jx + jxz * jxz) / gam,
                jx / gam,
            ],
            jy,
        }
    }
}

/// Body → NED rotation matrix of a unit quaternion.
pub fn rotation(e: [f64; 4]) -> [[f64; 3]; 3] {
    let [e0, e1, e2, e3] = e;
    [
        [
            e1 * e1 + e0 * e0 - e2 * e2 - e3 * e3,
            2.0 * (e1 * e2 - e3 * e0),
            2.0 * (e1 * e3 + e2 * e0),
        ],
        [
            2.0 * (e1 * e2 + e3 * e0),
            e2 * e2 + e0 * e0 - e1 * e1 - e3 * e3,
            2.0 * (e2 * e3 - e1 * e0),
        ],
        [
            2.0 * (e1 * e3 - e2 * e0),
            2.0 * (e2 * e3 + e1 * e0),
            e3 * e3 + e0 * e0 - e1 * e1 - e2 * e2,
        ],
    ]
}

/// R·v.
pub fn mul(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    ]
}

/// Rᵀ·v.
pub fn mul_t(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    ]
}

/// Euler angles (roll φ, pitch θ, yaw ψ; 3-2-1) of a quaternion.
pub fn euler(e: [f64; 4]) -> [f64; 3] {
    let [e0, e1, e2, e3] = e;
    let phi = (2.0 * (e0 * e1 + e2 * e3)).atan2(e0 * e0 + e3 * e3 - e1 * e1 - e2 * e2);
    let theta = (2.0 * (e0 * e2 - e1 * e3)).clamp(-1.0, 1.0).asin();
    let psi = (2.0 * (e0 * e3 + e1 * e2)).atan2(e0 * e0 + e1 * e1 - e2 * e2 - e3 * e3);
    [phi, theta, psi]
}

/// Quaternion of Euler angles (3-2-1).
pub fn quat_from_euler(phi: f64, theta: f64, psi: f64) -> [f64; 4] {
    let (sp, cp) = (phi / 2.0).sin_cos();
    let (st, ct) = (theta / 2.0).sin_cos();
    let (ss, cs) = (psi / 2.0).sin_cos();
    [
        cs * ct * cp + ss * st * sp,
        cs * ct * sp - ss * st * cp,
        cs * st * cp + ss * ct * sp,
        ss * ct * cp - cs * st * sp,
    ]
}

/// Wind acting on the airframe.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WindInput {
    /// Steady wind (NED, m/s).
    pub steady_ned: [f64; 3],
    /// Gust (body axes, m/s).
    pub gust_body: [f64; 3],
}

/// Everything acting on the body, for one state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Loads {
    /// Total force (body, N), gravity and thrust included.
    pub force: [f64; 3],
    /// Total moment (body, N·m).
    pub moment: [f64; 3],
    /// Air data.
    pub air: AirData,
    /// Propeller.
    pub prop: PropOutput,
}

/// Forces and moments of the airframe (aerodynamics, propeller, gravity).
pub fn loads(af: &Airframe, x: &StateVec, wind: &WindInput, d: &Surfaces, throttle: f64) -> Loads {
    loads_inner(
        af,
        &AeroConstants::new(af),
        x,
        wind,
        d,
        PropInput::Throttle(throttle),
    )
}

/// The propeller for [`loads_with_prop`]: solved from the throttle, or held.
#[derive(Debug, Clone, Copy)]
enum PropInput {
    Throttle(f64),
    Held(PropOutput),
}

/// Like [`loads`], with the propeller's thrust and torque held at `prop`
/// (the plant solves the motor once per physics step and holds it over the
/// RK4 stages: Ω follows the airspeed, which changes negligibly in 1 ms).
/// `k` holds the airframe's aerodynamic constants.
pub fn loads_with_prop(
    af: &Airframe,
    k: &AeroConstants,
    x: &StateVec,
    wind: &WindInput,
    d: &Surfaces,
    prop: PropOutput,
) -> Loads {
    loads_inner(af, k, x, wind, d, PropInput::Held(prop))
}

fn loads_inner(
    af: &Airframe,
    k: &AeroConstants,
    x: &StateVec,
    wind: &WindInput,
    d: &Surfaces,
    prop: PropInput,
) -> Loads {
    let e = [x[6], x[7], x[8], x[9]];
    let r = rotation(e);
    let w_body = mul_t(&r, wind.steady_ned);
    let air = AirData::from_body(
        x[3] - w_body[0] - wind.gust_body[0],
        x[4] - w_body[1] - wind.gust_body[1],
        x[5] - w_body[2] - wind.gust_body[2],
    );
    let aero = aero_loads_with(af, k, &air, [x[10], x[11], x[12]], d);
    let prop = match prop {
        PropInput::Throttle(t) => propeller(&af.propulsion, af.geometry.rho, air.va, t),
        PropInput::Held(p) => p,
    };
    let fg = mul_t(&r, [0.0, 0.0, af.mass.mass * af.geometry.g]);
    Loads {
        force: [
            aero.force[0] + fg[0] + prop.thrust,
            aero.force[1] + fg[1],
            aero.force[2] + fg[2],
        ],
        moment: [aero.moment[0] - prop.torque, aero.moment[1], aero.moment[2]],
        air,
        prop,
    }
}

/// ẋ for the state `x` under body force `f` and moment `m`.
pub fn derivative(mass: f64, gm: &Gammas, x: &StateVec, f: [f64; 3], m: [f64; 3]) -> StateVec {
    let [u, v, w] = [x[3], x[4], x[5]];
    let e = [x[6], x[7], x[8], x[9]];
    let [p, q, r] = [x[10], x[11], x[12]];
    let pos_dot = mul(&rotation(e), [u, v, w]);
    let g = &gm.g;
    let [e0, e1, e2, e3] = e;
    [
        pos_dot[0],
        pos_dot[1],
        pos_dot[2],
        r * v - q * w + f[0] / mass,
        p * w - r * u + f[1] / mass,
        q * u - p * v + f[2] / mass,
        -0.5 * (p * e1 + q * e2 + r * e3),
        0.5 * (p * e0 + r * e2 - q * e3),
        0.5 * (q * e0 - r * e1 + p * e3),
        0.5 * (r * e0 + q * e1 - p * e2),
        g[0] * p * q - g[1] * q * r + g[2] * m[0] + g[3] * m[2],
        g[4] * p * r - g[5] * (p * p - r * r) + m[1] / gm.jy,
        g[6] * p * q - g[0] * q * r + g[3] * m[0] + g[7] * m[2],
    ]
}

fn axpy(x: &StateVec, k: &StateVec, h: f64) -> StateVec {
    let mut out = *x;
    for i in 0..NX {
        out[i] += h * k[i];
    }
    out
}

/// One classical RK4 step of ẋ = f(x); the quaternion is renormalised.
pub fn rk4(x: &StateVec, dt: f64, mut f: impl FnMut(&StateVec) -> StateVec) -> StateVec {
    let k1 = f(x);
    let k2 = f(&axpy(x, &k1, dt / 2.0));
    let k3 = f(&axpy(x, &k2, dt / 2.0));
    let k4 = f(&axpy(x, &k3, dt));
    let mut out = *x;
    for i in 0..NX {
        out[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    let n = (out[6] * out[6] + out[7] * out[7] + out[8] * out[8] + out[9] * out[9]).sqrt();
    if n > 1e-9 {
        for v in &mut out[6..10] {
            *v /= n;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(1e-12)
    }

    /// Beard & McLain chapter 4 check (mavsim_python chap4_check.py), Case 1.
    #[test]
    fn forces_and_moments_match_test_vector_case_1() {
        let af = Airframe::aerosonde_reference();
        let mut x = [0.0; NX];
        x[2] = -100.0;
        x[3] = 25.0;
        x[6] = 1.0;
        let d = Surfaces {
            left_aileron: 0.0,
            right_aileron: 0.0,
            elevator: -0.2,
            rudder: 0.005,
        };
        let l = loads(&af, &x, &WindInput::default(), &d, 0.5);
        let tol = 1e-4;
        for (got, want, name) in [
            (l.prop.thrust, -12.43073, "T_p"),
            (l.prop.torque, -0.49880, "Q_p"),
            (l.force[0], -12.10972, "f_x"),
            (l.force[1], 0.20707, "f_y"),
            (l.force[2], 63.44374, "f_z"),
            (l.moment[0], 0.50637, "l"),
            (l.moment[1], 8.75643, "m"),
            (l.moment[2], -0.21775, "n"),
        ] {
            assert!(rel(got, want) < tol, "{name}: {got} vs {want}");
        }
        let xd = derivative(af.mass.mass, &Gammas::new(&af), &x, l.force, l.moment);
        for (got, want, name) in [
            (xd[3], -1.10088, "u̇"),
            (xd[4], 0.01882, "v̇"),
            (xd[5], 5.76761, "ẇ"),
            (xd[10], 0.60217, "ṗ"),
            (xd[11], 7.71492, "q̇"),
            (xd[12], -0.08257, "ṙ"),
        ] {
            assert!(
                rel(got, want) < 2e-4 || (got - want).abs() < 1e-5,
                "{name}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn full_throttle_thrust_matches_reference() {
        let af = Airframe::aerosonde_reference();
        let p = propeller(&af.propulsion, af.geometry.rho, 25.0, 1.0);
        assert!(rel(p.thrust, 37.77948) < 1e-4, "{}", p.thrust);
    }

    #[test]
    fn euler_quaternion_round_trip() {
        let (phi, th, psi) = (0.3, -0.2, 2.0);
        let e = euler(quat_from_euler(phi, th, psi));
        assert!(
            (e[0] - phi).abs() < 1e-12 && (e[1] - th).abs() < 1e-12 && (e[2] - psi).abs() < 1e-12
        );
    }
}
