//! Trim solver: wings-level, constant-altitude flight at a given airspeed
//! (γ = 0, β = 0). Newton iteration on (α, δe, δt, δa, δr) so that
//! u̇ = ẇ = ṗ = q̇ = ṙ = 0.

use crate::aerodynamics::Surfaces;
use crate::airframe::Airframe;
use crate::error::PlantError;
use crate::rigid_body::{Gammas, NX, StateVec, WindInput, derivative, loads, quat_from_euler};

/// A trim point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trim {
    /// Angle of attack = pitch (rad).
    pub alpha: f64,
    /// Elevator (rad).
    pub elevator: f64,
    /// Throttle (0..1).
    pub throttle: f64,
    /// Roll-effective aileron δa (rad).
    pub aileron: f64,
    /// Rudder (rad).
    pub rudder: f64,
    /// The trimmed state at altitude `altitude`, heading north.
    pub state: StateVec,
}

impl Trim {
    /// The surfaces of this trim (δ_L = +δa, δ_R = −δa).
    pub fn surfaces(&self) -> Surfaces {
        Surfaces {
            left_aileron: self.aileron,
            right_aileron: -self.aileron,
            elevator: self.elevator,
            rudder: self.rudder,
        }
    }
}

fn build(va: f64, altitude: f64, z: &[f64; 5]) -> (StateVec, Surfaces, f64) {
    let [alpha, de, dt, da, dr] = *z;
    let mut x = [0.0; NX];
    x[2] = -altitude;
    x[3] = va * alpha.cos();
    x[5] = va * alpha.sin();
    x[6..10].copy_from_slice(&quat_from_euler(0.0, alpha, 0.0));
    (
        x,
        Surfaces {
            left_aileron: da,
            right_aileron: -da,
            elevator: de,
            rudder: dr,
        },
        dt,
    )
}

fn residual(af: &Airframe, gm: &Gammas, va: f64, z: &[f64; 5]) -> [f64; 5] {
    let (x, s, dt) = build(va, 100.0, z);
    let l = loads(af, &x, &WindInput::default(), &s, dt);
    let xd = derivative(af.mass.mass, gm, &x, l.force, l.moment);
    [xd[3], xd[5], xd[10], xd[11], xd[12]]
}

/// Trims `af` at airspeed `va` (m/s), placing the state at `altitude`.
pub fn trim_level(af: &Airframe, va: f64, altitude: f64) -> Result<Trim, PlantError> {
    if !(va.is_finite() && va > 1.0) {
        return Err(PlantError::Trim(format!("airspeed {va} must be > 1 m/s")));
    }
    let gm = Gammas::new(af);
    let mut z = [0.05, -0.1, 0.5, 0.0, 0.0];
    for _ in 0..50 {
        let r = residual(af, &gm, va, &z);
        let norm: f64 = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < 1e-12 {
            let (state, _, _) = build(va, altitude, &z);
            if !(0.0..=1.0).contains(&z[2]) {
                return Err(PlantError::Trim(format!(
                    "needs throttle {:.3}, outside 0..1",
                    z[2]
                )));
            }
            return Ok(Trim {
                alpha: z[0],
                elevator: z[1],
                throttle: z[2],
                aileron: z[3],
                rudder: z[4],
                state,
            });
        }
        let mut jac = [[0.0; 5]; 5];
        for j in 0..5 {
            let h = 1e-7;
            let mut zp = z;
            zp[j] += h;
            let rp = residual(af, &gm, va, &zp);
            for i in 0..5 {
                jac[i][j] = (rp[i] - r[i]) / h;
            }
        }
        let step = solve5(jac, r).ok_or_else(|| PlantError::Trim("singular Jacobian".into()))?;
        for i in 0..5 {
            z[i] -= step[i];
        }
    }
    Err(PlantError::Trim(format!("no convergence at {va} m/s")))
}

fn solve5(mut a: [[f64; 5]; 5], mut b: [f64; 5]) -> Option<[f64; 5]> {
    for c in 0..5 {
        let piv = (c..5).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[piv][c].abs() < 1e-14 {
            return None;
        }
        a.swap(c, piv);
        b.swap(c, piv);
        for r in (c + 1)..5 {
            let f = a[r][c] / a[c][c];
            for k in c..5 {
                a[r][k] -= f * a[c][k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = [0.0; 5];
    for r in (0..5).rev() {
        let mut s = b[r];
        for k in (r + 1)..5 {
            s -= a[r][k] * x[k];
        }
        x[r] = s / a[r][r];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{Plant, PlantConfig};
    use crate::sensors::SensorParams;

    /// Beard & McLain chapter 5 trim at V_a = 25 m/s (tight re-solve).
    #[test]
    fn trim_at_25_matches_reference() {
        let af = Airframe::aerosonde_reference();
        let t = trim_level(&af, 25.0, 100.0).expect("trim");
        assert!((t.alpha - 0.050107).abs() < 1e-3, "α {}", t.alpha);
        assert!((t.elevator - (-0.125044)).abs() < 1e-3, "δe {}", t.elevator);
        assert!((t.throttle - 0.676775).abs() < 1e-3, "δt {}", t.throttle);
        assert!((t.aileron - 0.001837).abs() < 1e-4, "δa {}", t.aileron);
        assert!((t.rudder - (-0.000303)).abs() < 1e-4, "δr {}", t.rudder);
    }

    /// Open-loop from trim: altitude held within 0.5 m for 10 s (the full
    /// plant: 1 kHz RK4, servos holding the trim deflections, no wind).
    #[test]
    fn open_loop_trim_holds_altitude_for_10_s() {
        let mut cfg = PlantConfig::aerosonde(3);
        cfg.airframe = Airframe::aerosonde_reference();
        cfg.sensors = SensorParams::noiseless();
        cfg.command_timeout = 100.0;
        let t = trim_level(&cfg.airframe, 25.0, 100.0).expect("trim");
        let mut p = Plant::new_in_flight(cfg, t.state, t.surfaces(), t.throttle).expect("plant");
        let h0 = -p.truth().pos[2];
        let mut worst: f64 = 0.0;
        for _ in 0..10_000 {
            p.step();
            worst = worst.max((-p.truth().pos[2] - h0).abs());
        }
        assert!(worst < 0.5, "altitude deviated by {worst} m");
        assert!((p.truth().va - 25.0).abs() < 0.05, "Va {}", p.truth().va);
    }
}
