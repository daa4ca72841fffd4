//! Attitude P loops, the coordinated-turn yaw rate, the Euler-rate →
//! body-rate transform (PX4's signs) and the body-rate setpoint clamps.

use crate::G;
use crate::limit::Limit;
use crate::params::{AttitudeParams, RateParams};

/// Euler-angle rates (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EulerRates {
    /// Φ̇ (bank rate).
    pub roll: f64,
    /// Θ̇ (elevation rate).
    pub pitch: f64,
    /// Ψ̇ (heading rate).
    pub yaw: f64,
}

/// Body rates p, q, r (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct BodyRates {
    /// Roll rate p.
    pub p: f64,
    /// Pitch rate q.
    pub q: f64,
    /// Yaw rate r.
    pub r: f64,
}

/// P loop on an angle: k·(setpoint − measured).
pub fn angle_p(k: f64, setpoint: f64, measured: f64) -> f64 {
    k * (setpoint - measured)
}

/// Coordinated-turn heading rate, PX4 code form:
/// Ψ̇ = g·tan(Φ_c)·cos(Θ_m)/max(V_IAS, V_min), with Φ_c the measured bank
/// clamped to ±80° and then to ±|Φ_s|. Inverted flight (|Φ_m| > 90°)
/// commands no yaw rate.
pub fn coordinated_turn_rate(
    roll_sp: f64,
    roll: f64,
    pitch: f64,
    ias: f64,
    airspeed_min: f64,
) -> f64 {
    if roll.abs() > std::f64::consts::FRAC_PI_2 {
        return 0.0;
    }
    let lim = 80f64.to_radians().min(roll_sp.abs());
    let phi_c = roll
        .limit(-80f64.to_radians(), 80f64.to_radians())
        .limit(-lim, lim);
    G * phi_c.tan() * pitch.cos() / ias.max(airspeed_min)
}

/// ω_s = S(Θ, Φ)·[Φ̇, Θ̇, Ψ̇]ᵀ with p = Φ̇ − sinΘ·Ψ̇ (the paper's S prints
/// +sinΘ: a sign error), q = cosΦ·Θ̇ + sinΦ·cosΘ·Ψ̇,
/// r = −sinΦ·Θ̇ + cosΦ·cosΘ·Ψ̇.
pub fn euler_to_body(rates: EulerRates, roll: f64, pitch: f64) -> BodyRates {
    let (sp, cp) = roll.sin_cos();
    let (st, ct) = pitch.sin_cos();
    BodyRates {
        p: rates.roll - st * rates.yaw,
        q: cp * rates.pitch + sp * ct * rates.yaw,
        r: -sp * rates.pitch + cp * ct * rates.yaw,
    }
}

/// Clamps a body-rate setpoint to FW_R_RMAX, FW_P_RMAX_POS/NEG, FW_Y_RMAX.
pub fn clamp_body_rates(w: BodyRates, a: &AttitudeParams) -> BodyRates {
    BodyRates {
        p: w.p.limit(-a.roll_rate_max, a.roll_rate_max),
        q: w.q.limit(-a.pitch_rate_max_neg, a.pitch_rate_max_pos),
        r: w.r.limit(-a.yaw_rate_max, a.yaw_rate_max),
    }
}

/// Airspeed scaler s = V_trim / clamp(V_IAS, V_min, V_max) (1 when scaling
/// is off; V_trim when the airspeed is not valid).
pub fn airspeed_scaler(ias: f64, r: &RateParams) -> f64 {
    if !r.airspeed_scaling {
        return 1.0;
    }
    let v = if ias.is_finite() {
        ias
    } else {
        r.airspeed_trim
    };
    r.airspeed_trim / v.limit(r.airspeed_min, r.airspeed_max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_flight_transform_is_identity() {
        let e = EulerRates {
            roll: 0.1,
            pitch: 0.2,
            yaw: 0.3,
        };
        let w = euler_to_body(e, 0.0, 0.0);
        assert!(
            (w.p - 0.1).abs() < 1e-15 && (w.q - 0.2).abs() < 1e-15 && (w.r - 0.3).abs() < 1e-15
        );
    }

    #[test]
    fn transform_at_known_attitude_uses_px4_signs() {
        // Φ = 30°, Θ = 10°, Ψ̇ = 0.2 only.
        let (phi, theta) = (30f64.to_radians(), 10f64.to_radians());
        let w = euler_to_body(
            EulerRates {
                roll: 0.0,
                pitch: 0.0,
                yaw: 0.2,
            },
            phi,
            theta,
        );
        assert!((w.p - (-theta.sin() * 0.2)).abs() < 1e-15);
        assert!(w.p < 0.0, "p must be −sinΘ·Ψ̇");
        assert!((w.q - phi.sin() * theta.cos() * 0.2).abs() < 1e-15);
        assert!((w.r - phi.cos() * theta.cos() * 0.2).abs() < 1e-15);
        // Θ̇ only
        let w = euler_to_body(
            EulerRates {
                roll: 0.0,
                pitch: 0.1,
                yaw: 0.0,
            },
            phi,
            theta,
        );
        assert!((w.q - phi.cos() * 0.1).abs() < 1e-15 && (w.r + phi.sin() * 0.1).abs() < 1e-15);
    }

    #[test]
    fn coordinated_turn_rate_matches_formula() {
        let r = coordinated_turn_rate(0.5, 0.5, 0.1, 22.0, 15.0);
        assert!((r - G * 0.5f64.tan() * 0.1f64.cos() / 22.0).abs() < 1e-12);
        // measured bank beyond the setpoint is clamped to |Φ_s|
        let r2 = coordinated_turn_rate(0.3, 0.5, 0.0, 22.0, 15.0);
        assert!((r2 - G * 0.3f64.tan() / 22.0).abs() < 1e-12);
        // low airspeed uses FW_AIRSPD_MIN
        let r3 = coordinated_turn_rate(0.5, 0.5, 0.0, 5.0, 15.0);
        assert!((r3 - G * 0.5f64.tan() / 15.0).abs() < 1e-12);
        assert_eq!(coordinated_turn_rate(0.5, 2.0, 0.0, 22.0, 15.0), 0.0);
    }

    #[test]
    fn clamps_apply_per_axis() {
        let a = AttitudeParams::default();
        let w = clamp_body_rates(
            BodyRates {
                p: 10.0,
                q: -10.0,
                r: 10.0,
            },
            &a,
        );
        assert_eq!(w.p, a.roll_rate_max);
        assert_eq!(w.q, -a.pitch_rate_max_neg);
        assert_eq!(w.r, a.yaw_rate_max);
    }

    #[test]
    fn airspeed_scaler_follows_ias() {
        let r = RateParams::default();
        assert!((airspeed_scaler(r.airspeed_trim, &r) - 1.0).abs() < 1e-15);
        assert!((airspeed_scaler(r.airspeed_trim * 2.0 / 1.5, &r) - 0.75).abs() < 1e-12);
        assert_eq!(airspeed_scaler(1.0, &r), r.airspeed_trim / r.airspeed_min);
        assert_eq!(airspeed_scaler(f64::NAN, &r), 1.0);
    }
}
