//! The body-rate loop of one axis: feed-forward + PI with airspeed scaling
//! (s for FF, s² for P and I), PX4's anti-windup and IMAX.

use crate::limit::Limit;
use crate::params::{AxisGains, DegradationForm};

/// One axis of the rate controller.
#[derive(Debug, Clone, Copy, Default)]
pub struct RateAxis {
    integrator: f64,
    last_output: f64,
}

/// What one rate-axis step needs.
#[derive(Debug, Clone, Copy)]
pub struct RateInput {
    /// Rate setpoint ω_s (rad/s).
    pub setpoint: f64,
    /// Measured rate ω_m (rad/s).
    pub measured: f64,
    /// Airspeed scaler s.
    pub scaler: f64,
    /// Step (s).
    pub dt: f64,
    /// Integrator locked (dt too large, on the ground, …).
    pub lock_integrator: bool,
}

impl RateAxis {
    /// The fixed-gain output (unclamped): FF·s·ω_s + P·s²·e + I, with the
    /// gains degraded by α_d per `form`.
    pub fn update(
        &mut self,
        g: &AxisGains,
        alpha_d: f64,
        form: DegradationForm,
        x: &RateInput,
    ) -> f64 {
        let (kff, kp, ki) = match form {
            DegradationForm::Gains => (g.ff * alpha_d, g.p * alpha_d, g.i * alpha_d),
            DegradationForm::Output => (g.ff, g.p, g.i),
        };
        let e = x.setpoint - x.measured;
        let e = if e.is_finite() { e } else { 0.0 };
        if !x.lock_integrator && ki > 0.0 {
            let mut delta = e * x.dt * x.scaler * x.scaler;
            if self.last_output < -1.0 {
                delta = delta.max(0.0);
            } else if self.last_output > 1.0 {
                delta = delta.min(0.0);
            }
            self.integrator = (self.integrator + ki * delta).limit(-g.imax, g.imax);
        }
        let sp = if x.setpoint.is_finite() {
            x.setpoint
        } else {
            0.0
        };
        let out = kff * x.scaler * sp + kp * x.scaler * x.scaler * e + self.integrator;
        match form {
            DegradationForm::Gains => out,
            DegradationForm::Output => alpha_d * out,
        }
    }

    /// Records the total unclamped command (fixed + adaptive) for the
    /// anti-windup test of the next step.
    pub fn set_last_output(&mut self, total_unclamped: f64) {
        self.last_output = total_unclamped;
    }

    /// The last unclamped command.
    pub fn last_output(&self) -> f64 {
        self.last_output
    }

    /// The integrator state.
    pub fn integrator(&self) -> f64 {
        self.integrator
    }

    /// Zeroes the integrator (on the ground, mode changes).
    pub fn reset_integrator(&mut self) {
        self.integrator = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: AxisGains = AxisGains {
        ff: 0.5,
        p: 0.1,
        i: 0.2,
        imax: 0.3,
    };

    fn input(sp: f64, m: f64, s: f64) -> RateInput {
        RateInput {
            setpoint: sp,
            measured: m,
            scaler: s,
            dt: 0.004,
            lock_integrator: false,
        }
    }

    #[test]
    fn output_is_ff_plus_pi_with_airspeed_scaling() {
        let mut a = RateAxis::default();
        let s = 0.8;
        let out = a.update(&G, 1.0, DegradationForm::Gains, &input(0.2, 0.1, s));
        let i = 0.2 * 0.1 * 0.004 * s * s;
        assert!((out - (0.5 * s * 0.2 + 0.1 * s * s * 0.1 + i)).abs() < 1e-15);
    }

    #[test]
    fn integrator_does_not_grow_while_saturated() {
        let mut a = RateAxis::default();
        for _ in 0..100 {
            a.update(&G, 1.0, DegradationForm::Gains, &input(0.5, 0.0, 1.0));
        }
        let before = a.integrator();
        assert!(before > 0.0);
        a.set_last_output(1.5);
        for _ in 0..100 {
            a.update(&G, 1.0, DegradationForm::Gains, &input(0.5, 0.0, 1.0));
            a.set_last_output(1.5);
        }
        assert_eq!(a.integrator(), before);
        // but it may unwind
        a.update(&G, 1.0, DegradationForm::Gains, &input(-0.5, 0.0, 1.0));
        assert!(a.integrator() < before);
    }

    #[test]
    fn integrator_is_limited_by_imax() {
        let mut a = RateAxis::default();
        for _ in 0..100_000 {
            a.update(&G, 1.0, DegradationForm::Gains, &input(1.0, 0.0, 1.0));
        }
        assert_eq!(a.integrator(), G.imax);
    }

    #[test]
    fn alpha_zero_gives_zero_fixed_gain_output() {
        for form in [DegradationForm::Gains, DegradationForm::Output] {
            let mut a = RateAxis::default();
            for _ in 0..1000 {
                let out = a.update(&G, 0.0, form, &input(0.7, -0.3, 1.2));
                assert_eq!(out, 0.0);
            }
        }
    }

    #[test]
    fn locked_integrator_holds() {
        let mut a = RateAxis::default();
        let mut x = input(0.5, 0.0, 1.0);
        x.lock_integrator = true;
        a.update(&G, 1.0, DegradationForm::Gains, &x);
        assert_eq!(a.integrator(), 0.0);
    }
}
