//! Propeller and motor: McLain's propeller addendum. The motor speed Ω is
//! the positive root of the torque balance; thrust and torque follow.

use crate::airframe::Propulsion;

/// Propeller thrust and torque.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PropOutput {
    /// Thrust T_p (N), along body x.
    pub thrust: f64,
    /// Propeller torque Q_p (N·m).
    pub torque: f64,
    /// Shaft speed Ω (rad/s).
    pub omega: f64,
    /// Motor current (A).
    pub current: f64,
}

/// Thrust and torque for throttle `delta_t` ∈ [0, 1] at airspeed `va`.
pub fn propeller(p: &Propulsion, rho: f64, va: f64, delta_t: f64) -> PropOutput {
    let d = p.d_prop;
    let two_pi = 2.0 * std::f64::consts::PI;
    let v_in = p.v_max * delta_t.clamp(0.0, 1.0);
    let a = rho * d.powi(5) * p.c_q0 / (two_pi * two_pi);
    let b = rho * d.powi(4) * p.c_q1 * va / two_pi + p.k_q * p.k_q / p.r_motor;
    let c = rho * d.powi(3) * p.c_q2 * va * va - p.k_q * v_in / p.r_motor + p.k_q * p.i0;
    let disc = (b * b - 4.0 * a * c).max(0.0);
    let omega = (-b + disc.sqrt()) / (2.0 * a);
    let j_term = va * omega / two_pi;
    let thrust = rho * d.powi(4) * p.c_t0 * omega * omega / (two_pi * two_pi)
        + rho * d.powi(3) * p.c_t1 * j_term
        + rho * d * d * p.c_t2 * va * va;
    let torque = rho * d.powi(5) * p.c_q0 * omega * omega / (two_pi * two_pi)
        + rho * d.powi(4) * p.c_q1 * j_term
        + rho * d.powi(3) * p.c_q2 * va * va;
    let current = ((v_in - p.k_v * omega) / p.r_motor).max(0.0);
    PropOutput {
        thrust,
        torque,
        omega,
        current,
    }
}
