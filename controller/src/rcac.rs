//! Retrospective Cost Adaptive Control: a SISO RCAC instance with a
//! compile-time number of parameters `N` (lθ), learned online by recursive
//! least squares in the "weight block on" form.
//!
//! One call of [`Rcac::step`] per control step:
//!
//! 1. inputs: the performance variable z_k (setpoint − measurement) and the
//!    regressor φ_k; u_(k−1) is this instance's own previous output;
//! 2. for k > 3 the RLS update runs on the retrospective performance
//!    ẑ_k(θ) = z_k + σ(φ_(k−d) θ − u_(k−d)) with d = [`FilterDelay`];
//! 3. u_k = φ_k θ_k, then k ← k + 1.
//!
//! The update (Φ̄ = [σφ_(k−d); φ_k], R̄ = diag(R_z, R_u)):
//!
//! ```text
//! P_k = λ⁻¹ [P − P Φ̄ᵀ (λ R̄⁻¹ + Φ̄ P Φ̄ᵀ)⁻¹ Φ̄ P]
//! θ_k = θ − P_k Φ̄ᵀ R̄ ē,   ē = [z + φ_f θ − u_f ; φ θ]
//! ```
//!
//! With R_u = 0 the scalar "weight block off" form is used instead.
//!
//! Guards that the paper does not have: a non-finite z or φ skips the update
//! (counted in [`Rcac::skipped_updates`]) and yields u = 0; an update that
//! would produce a non-finite θ or P is discarded (counted as well); P is
//! symmetrised after every update; θ and u can be bounded. Nothing
//! non-finite ever leaves the module.

use nalgebra::{Matrix2, SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::error::ControllerError;
use crate::params::{check_finite, check_positive, check_range};

/// Which past regressor and input z_k is paired with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FilterDelay {
    /// G_f = σ/q: z_k with φ_(k−1), u_(k−1) (the paper's filter).
    #[default]
    One,
    /// The PX4 library's pairing: z_k with φ_(k−2), u_(k−2) (bit-compatible
    /// with `RCAC.h`).
    Two,
}

impl FilterDelay {
    fn steps(self) -> usize {
        match self {
            FilterDelay::One => 1,
            FilterDelay::Two => 2,
        }
    }
}

/// Hyperparameters of one RCAC instance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RcacConfig {
    /// Initial covariance P_0 = p0·I (> 0; with 0 nothing is learned).
    pub p0: f64,
    /// Weight R_z on the retrospective performance (> 0).
    pub rz: f64,
    /// Penalty R_u on the adaptive signal (≥ 0; 0 selects "weight block off").
    pub ru: f64,
    /// Filter gain σ: sign of the first Markov parameter from u to z.
    pub sigma: f64,
    /// Forgetting factor λ ∈ (0, 1].
    pub lambda: f64,
    /// Initial value of every entry of θ.
    pub theta0: f64,
    /// Filter pairing (1 = paper, 2 = PX4 library).
    pub filter_delay: FilterDelay,
    /// Optional bound |θ_i| ≤ theta_max (∞ = unbounded, the paper's setting).
    pub theta_max: f64,
    /// Optional bound |u| ≤ u_max (∞ = unbounded, the paper's setting).
    pub u_max: f64,
    /// Covariance wind-up guard: while trace(P) ≥ this bound the step runs
    /// with λ = 1 (no forgetting), so P cannot grow without excitation.
    /// ∞ disables the guard.
    pub trace_p_max: f64,
}

impl Default for RcacConfig {
    /// The paper's SITL hyperparameters for θ_Θ and θ_Φ.
    fn default() -> Self {
        Self {
            p0: 1.0,
            rz: 1.0,
            ru: 0.001,
            sigma: -0.1,
            lambda: 1.0,
            theta0: 0.0,
            filter_delay: FilterDelay::One,
            theta_max: f64::INFINITY,
            u_max: f64::INFINITY,
            trace_p_max: f64::INFINITY,
        }
    }
}

impl RcacConfig {
    /// Checks every field; `prefix` names the configuration path in errors.
    pub fn validate(&self, prefix: &str) -> Result<(), ControllerError> {
        check_positive(&format!("{prefix}.p0"), self.p0)?;
        check_positive(&format!("{prefix}.rz"), self.rz)?;
        check_range(&format!("{prefix}.ru"), self.ru, 0.0, f64::MAX)?;
        check_finite(&format!("{prefix}.sigma"), self.sigma)?;
        if self.sigma == 0.0 {
            return Err(ControllerError::InvalidParam {
                field: format!("{prefix}.sigma"),
                value: self.sigma,
                reason: "must be non-zero (it carries the sign of the plant's first Markov parameter)",
            });
        }
        check_range(&format!("{prefix}.lambda"), self.lambda, 1e-6, 1.0)?;
        check_finite(&format!("{prefix}.theta0"), self.theta0)?;
        if self.theta_max.is_nan() || self.theta_max <= 0.0 {
            return Err(ControllerError::InvalidParam {
                field: format!("{prefix}.theta_max"),
                value: self.theta_max,
                reason: "must be > 0 (use inf for unbounded)",
            });
        }
        if self.trace_p_max.is_nan() || self.trace_p_max <= 0.0 {
            return Err(ControllerError::InvalidParam {
                field: format!("{prefix}.trace_p_max"),
                value: self.trace_p_max,
                reason: "must be > 0 (use inf for unbounded)",
            });
        }
        if self.u_max.is_nan() || self.u_max <= 0.0 {
            return Err(ControllerError::InvalidParam {
                field: format!("{prefix}.u_max"),
                value: self.u_max,
                reason: "must be > 0 (use inf for unbounded)",
            });
        }
        Ok(())
    }
}

/// A SISO RCAC instance with `N` parameters. Fixed size, no heap.
#[derive(Debug, Clone)]
pub struct Rcac<const N: usize> {
    cfg: RcacConfig,
    enabled: bool,
    k: u64,
    theta: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    /// φ_(k−1), φ_(k−2).
    phi_hist: [SVector<f64, N>; 2],
    /// u_(k−1), u_(k−2).
    u_hist: [f64; 2],
    u: f64,
    skipped: u64,
    rejected: u64,
}

impl<const N: usize> Rcac<N> {
    /// A new, enabled instance at θ = θ0, P = P0.
    pub fn new(cfg: RcacConfig) -> Self {
        let mut r = Self {
            cfg,
            enabled: true,
            k: 0,
            theta: SVector::zeros(),
            p: SMatrix::zeros(),
            phi_hist: [SVector::zeros(); 2],
            u_hist: [0.0; 2],
            u: 0.0,
            skipped: 0,
            rejected: 0,
        };
        r.reset();
        r
    }

    /// Restarts learning: θ = θ0, P = P0, histories and u zeroed, k = 0.
    /// The guard counters are kept (they are diagnostics of the whole run).
    pub fn reset(&mut self) {
        self.k = 0;
        self.theta = SVector::repeat(self.cfg.theta0);
        self.p = SMatrix::identity() * self.cfg.p0;
        self.phi_hist = [SVector::zeros(); 2];
        self.u_hist = [0.0; 2];
        self.u = 0.0;
    }

    /// Switches the instance on or off. Switching off makes u = 0 and resets
    /// k to 0, so switching back on restarts learning from θ0 and P0.
    pub fn set_enabled(&mut self, on: bool) {
        if on && !self.enabled {
            self.reset();
        }
        if !on {
            self.reset();
        }
        self.enabled = on;
    }

    /// Whether the instance is adapting and producing output.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// One control step: returns u_k. `z` is setpoint − measurement.
    pub fn step(&mut self, z: f64, phi: [f64; N]) -> f64 {
        if !self.enabled {
            self.u = 0.0;
            return 0.0;
        }
        let phi = SVector::<f64, N>::from(phi);
        let inputs_finite = z.is_finite() && phi.iter().all(|v| v.is_finite());
        if !inputs_finite {
            self.skipped += 1;
            // Keep the histories consistent: this step contributes nothing.
            self.push_history(SVector::zeros(), 0.0);
            self.u = 0.0;
            self.k += 1;
            return 0.0;
        }
        if self.k > 3 {
            let d = self.cfg.filter_delay.steps() - 1;
            let phi_f = self.phi_hist[d] * self.cfg.sigma;
            let u_f = self.u_hist[d] * self.cfg.sigma;
            if let Some((theta, p)) = self.rls_update(z, &phi, &phi_f, u_f) {
                self.theta = theta.map(|t| t.clamp(-self.cfg.theta_max, self.cfg.theta_max));
                self.p = p;
            } else {
                self.rejected += 1;
            }
        }
        let u = (phi.transpose() * self.theta)[0];
        let u = if u.is_finite() {
            u.clamp(-self.cfg.u_max, self.cfg.u_max)
        } else {
            0.0
        };
        self.push_history(phi, u);
        self.u = u;
        self.k += 1;
        u
    }

    fn push_history(&mut self, phi: SVector<f64, N>, u: f64) {
        self.phi_hist[1] = self.phi_hist[0];
        self.phi_hist[0] = phi;
        self.u_hist[1] = self.u_hist[0];
        self.u_hist[0] = u;
    }

    /// The RLS update; `None` if it would produce anything non-finite.
    fn rls_update(
        &self,
        z: f64,
        phi: &SVector<f64, N>,
        phi_f: &SVector<f64, N>,
        u_f: f64,
    ) -> Option<(SVector<f64, N>, SMatrix<f64, N, N>)> {
        let RcacConfig {
            rz,
            ru,
            lambda,
            trace_p_max,
            ..
        } = self.cfg;
        let p = &self.p;
        let lambda = if p.trace() >= trace_p_max {
            1.0
        } else {
            lambda
        };
        let theta = &self.theta;
        let zhat = z + phi_f.dot(theta) - u_f;
        let (p_new, theta_new) = if ru > 0.0 {
            // Φ̄ is 2×N: rows φ_f and φ.
            let pf = p * phi_f; // P φ_fᵀ (N)
            let pp = p * phi; // P φᵀ (N)
            let s = Matrix2::new(
                lambda / rz + phi_f.dot(&pf),
                phi_f.dot(&pp),
                phi.dot(&pf),
                lambda / ru + phi.dot(&pp),
            );
            let s_inv = invert_2x2(&s)?;
            // P Φ̄ᵀ = [pf pp] (N×2)
            let mut pb = SMatrix::<f64, N, 2>::zeros();
            pb.set_column(0, &pf);
            pb.set_column(1, &pp);
            let mut p_new = (p - pb * s_inv * pb.transpose()) / lambda;
            p_new = (p_new + p_new.transpose()) * 0.5;
            let e0 = rz * zhat;
            let e1 = ru * phi.dot(theta);
            let theta_new = theta - p_new * (phi_f * e0 + phi * e1);
            (p_new, theta_new)
        } else {
            let pf = p * phi_f;
            let gamma = lambda + phi_f.dot(&pf);
            if !(gamma.is_finite() && gamma > 0.0) {
                return None;
            }
            let mut p_new = (p - pf * pf.transpose() / gamma) / lambda;
            p_new = (p_new + p_new.transpose()) * 0.5;
            let theta_new = theta - p_new * phi_f * zhat;
            (p_new, theta_new)
        };
        let finite = p_new.iter().all(|v| v.is_finite()) && theta_new.iter().all(|v| v.is_finite());
        finite.then_some((theta_new, p_new))
    }

    /// The current parameter vector θ_k.
    pub fn theta(&self) -> [f64; N] {
        self.theta.into()
    }

    /// The last output u_k (0 while disabled).
    pub fn u(&self) -> f64 {
        self.u
    }

    /// trace(P_k).
    pub fn trace_p(&self) -> f64 {
        self.p.trace()
    }

    /// The covariance P_k.
    pub fn covariance(&self) -> SMatrix<f64, N, N> {
        self.p
    }

    /// Number of steps taken since the last (re)start.
    pub fn step_count(&self) -> u64 {
        self.k
    }

    /// Steps whose update was skipped because z or φ was not finite.
    pub fn skipped_updates(&self) -> u64 {
        self.skipped
    }

    /// Updates discarded because they would have produced a non-finite θ or P.
    pub fn rejected_updates(&self) -> u64 {
        self.rejected
    }

    /// The hyperparameters.
    pub fn config(&self) -> &RcacConfig {
        &self.cfg
    }
}

fn invert_2x2(m: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    if !(det.is_finite() && det.abs() > f64::MIN_POSITIVE) {
        return None;
    }
    Some(Matrix2::new(m[(1, 1)], -m[(0, 1)], -m[(1, 0)], m[(0, 0)]) / det)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn approx(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn first_four_steps_do_not_update() {
        let mut r = Rcac::<1>::new(RcacConfig::default());
        for _ in 0..4 {
            assert_eq!(r.step(1.0, [1.0]), 0.0);
        }
        assert_eq!(r.theta(), [0.0]);
        assert_eq!(r.step_count(), 4);
    }

    /// One update against numbers computed by hand.
    ///
    /// P0 = 1, Rz = 1, Ru = 0.001, σ = −0.1, λ = 1, θ0 = 0, delay 1.
    /// Calls 0..3 with z = 0.5, φ = 0.5 leave θ = 0, u = 0. Call 4 with
    /// z = 0.4, φ = 0.4: φ_f = σ·φ_3 = −0.05, u_f = 0.
    ///   S = [[1 + 0.0025, −0.02], [−0.02, 1000 + 0.16]]
    ///   det = 1.0025·1000.16 − 0.0004 = 1002.6600
    ///   S⁻¹ = [[1000.16, 0.02], [0.02, 1.0025]] / det
    ///   P Φ̄ᵀ = [−0.05, 0.4]
    ///   q = [−0.05, 0.4] S⁻¹ [−0.05, 0.4]ᵀ
    ///     = (0.0025·1000.16 + 2·(−0.05)(0.4)(0.02) + 0.16·1.0025)/det
    ///     = (2.5004 − 0.0008 + 0.1604)/1002.66 = 2.66/1002.66 = 0.00265294
    ///   P_4 = 1 − 0.00265294 = 0.99734706
    ///   ẑ = 0.4 + (−0.05)(0) − 0 = 0.4;  φθ = 0
    ///   θ_4 = 0 − 0.99734706·(−0.05·1·0.4 + 0.4·0.001·0) = 0.019946941
    ///   u_4 = 0.4·θ_4 = 0.0079787765
    #[test]
    fn one_update_matches_hand_computation() {
        let mut r = Rcac::<1>::new(RcacConfig::default());
        for _ in 0..4 {
            r.step(0.5, [0.5]);
        }
        let u = r.step(0.4, [0.4]);
        assert!(
            approx(r.covariance()[(0, 0)], 0.997_347_06, 1e-8),
            "P = {}",
            r.covariance()[(0, 0)]
        );
        assert!(
            approx(r.theta()[0], 0.019_946_941, 1e-8),
            "θ = {}",
            r.theta()[0]
        );
        assert!(approx(u, 0.007_978_776_5, 1e-9), "u = {u}");
    }

    /// The "weight block off" special case (R_u = 0) uses the scalar form.
    #[test]
    fn weight_block_off_matches_scalar_form() {
        let cfg = RcacConfig {
            ru: 0.0,
            ..RcacConfig::default()
        };
        let mut r = Rcac::<1>::new(cfg);
        for _ in 0..4 {
            r.step(0.5, [0.5]);
        }
        r.step(0.4, [0.4]);
        // Γ = 1 + 0.0025; P = 1 − 0.0025/1.0025; θ = −P·(−0.05)·0.4
        let p = 1.0 - 0.0025 / 1.0025;
        assert!(approx(r.covariance()[(0, 0)], p, 1e-12));
        assert!(approx(r.theta()[0], p * 0.02, 1e-12));
    }

    #[test]
    fn zero_error_leaves_theta_at_theta0() {
        let cfg = RcacConfig {
            theta0: 0.3,
            ..RcacConfig::default()
        };
        let mut r = Rcac::<2>::new(cfg);
        for i in 0..1000 {
            r.step(0.0, [0.0, (i as f64 * 0.1).sin() * 0.0]);
        }
        assert_eq!(r.theta(), [0.3, 0.3]);
    }

    /// RCAC-P regulating an unknown first-order plant
    /// y_(k+1) = a y_k + b (u_k + d) to a setpoint, starting from θ = 0.
    /// Plant a = 0.95, b = 0.5 (first Markov parameter +0.5, so from u to
    /// z = r − y it is −0.5: σ = −0.5 has the right sign).
    #[test]
    fn rcac_pi_regulates_unknown_first_order_plant() {
        let cfg = RcacConfig {
            p0: 1.0,
            ru: 0.01,
            sigma: -0.5,
            ..RcacConfig::default()
        };
        let mut r = Rcac::<2>::new(cfg);
        let (a, b, d) = (0.95, 0.5, 0.2);
        let setpoint = 1.0;
        let mut y = 0.0;
        let mut integ = 0.0;
        let e0 = setpoint - y;
        let mut settled_at = None;
        for k in 0..400 {
            let e = setpoint - y;
            integ += e;
            let u = r.step(e, [e, integ]);
            y = a * y + b * (u - d);
            if settled_at.is_none() && k > 10 && (setpoint - y).abs() < 0.05 * e0 {
                settled_at = Some(k);
            }
        }
        let k = settled_at.expect("never settled");
        assert!(k < 150, "took {k} steps");
        assert!(
            (setpoint - y).abs() < 0.05 * e0,
            "final error {}",
            setpoint - y
        );
    }

    /// RCAC with one parameter (pure P) on y_(k+1) = a y_k + b u_k: the error
    /// falls below 5 % of its initial value within 200 steps and stays there.
    #[test]
    fn rcac_p_regulates_unknown_first_order_plant() {
        let cfg = RcacConfig {
            p0: 1.0,
            ru: 0.001,
            sigma: -0.2,
            ..RcacConfig::default()
        };
        let mut r = Rcac::<1>::new(cfg);
        let (a, b) = (1.02, 0.2); // open-loop unstable
        let mut y = 1.0; // regulate to 0 from 1
        for _ in 0..200 {
            let e = 0.0 - y;
            let u = r.step(e, [e]);
            y = a * y + b * u;
        }
        assert!(y.abs() < 0.05, "|y| = {}", y.abs());
        for _ in 0..200 {
            let e = -y;
            let u = r.step(e, [e]);
            y = a * y + b * u;
            assert!(y.abs() < 0.05);
        }
    }

    /// 10⁶ steps of random input: P stays symmetric positive definite and
    /// everything finite.
    #[test]
    fn million_random_steps_keep_p_spd_and_finite() {
        let cfg = RcacConfig {
            lambda: 0.9999,
            ..RcacConfig::default()
        };
        let mut r = Rcac::<2>::new(cfg);
        let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..1_000_000 {
            let z = rnd() * 10.0;
            let u = r.step(z, [rnd() * 5.0, rnd() * 100.0]);
            assert!(u.is_finite());
        }
        let p = r.covariance();
        assert!(p.iter().all(|v| v.is_finite()));
        assert_eq!(p[(0, 1)], p[(1, 0)]);
        assert!(p[(0, 0)] > 0.0 && p.determinant() > 0.0, "P = {p}");
        assert!(r.theta().iter().all(|v| v.is_finite()));
    }

    /// With λ < 1 and no excitation P grows as λ⁻ᵏ; the trace guard stops it.
    #[test]
    fn trace_guard_stops_covariance_windup() {
        let free = RcacConfig {
            lambda: 0.999,
            ..RcacConfig::default()
        };
        let guarded = RcacConfig {
            trace_p_max: 5.0,
            ..free
        };
        let mut a = Rcac::<2>::new(free);
        let mut b = Rcac::<2>::new(guarded);
        for _ in 0..10_000 {
            a.step(0.0, [0.0, 0.0]);
            b.step(0.0, [0.0, 0.0]);
        }
        assert!(a.trace_p() > 1e3, "unguarded P winds up: {}", a.trace_p());
        assert!(
            b.trace_p() <= 5.0 / 0.999 + 1e-9,
            "guarded trace {}",
            b.trace_p()
        );
    }

    #[test]
    fn non_finite_inputs_skip_update_and_are_counted() {
        let mut r = Rcac::<2>::new(RcacConfig::default());
        for _ in 0..10 {
            r.step(0.5, [0.5, 0.1]);
        }
        let theta = r.theta();
        assert_eq!(r.step(f64::NAN, [0.5, 0.1]), 0.0);
        assert_eq!(r.step(0.5, [f64::INFINITY, 0.1]), 0.0);
        assert_eq!(r.theta(), theta);
        assert_eq!(r.skipped_updates(), 2);
        // and it keeps learning afterwards
        r.step(0.5, [0.5, 0.1]);
        r.step(0.5, [0.5, 0.1]);
        assert_ne!(r.theta(), theta);
    }

    #[test]
    fn huge_inputs_never_produce_non_finite_output() {
        let mut r = Rcac::<1>::new(RcacConfig::default());
        for _ in 0..20 {
            let u = r.step(1e300, [1e300]);
            assert!(u.is_finite());
            assert!(r.theta()[0].is_finite());
            assert!(r.trace_p().is_finite());
        }
        assert!(r.rejected_updates() > 0 || r.theta()[0].is_finite());
    }

    #[test]
    fn bounds_limit_theta_and_u() {
        let cfg = RcacConfig {
            theta_max: 0.05,
            u_max: 0.01,
            ..RcacConfig::default()
        };
        let mut r = Rcac::<1>::new(cfg);
        for _ in 0..200 {
            let u = r.step(1.0, [1.0]);
            assert!(u.abs() <= 0.01);
            assert!(r.theta()[0].abs() <= 0.05);
        }
        assert_eq!(r.theta()[0], 0.05);
    }

    #[test]
    fn symmetric_p_after_update() {
        let mut r = Rcac::<2>::new(RcacConfig::default());
        for k in 0..50 {
            let x = k as f64 * 0.37;
            r.step(x.sin(), [x.cos(), x.sin() * 3.0]);
            let p = r.covariance();
            assert_eq!(p[(0, 1)], p[(1, 0)]);
        }
    }

    #[test]
    fn disable_outputs_zero_and_reenable_restarts() {
        let mut r = Rcac::<1>::new(RcacConfig::default());
        for _ in 0..20 {
            r.step(1.0, [1.0]);
        }
        assert!(r.theta()[0] != 0.0);
        r.set_enabled(false);
        assert_eq!(r.step(1.0, [1.0]), 0.0);
        assert_eq!(r.step_count(), 0);
        r.set_enabled(true);
        assert_eq!(r.theta(), [0.0]);
        assert_eq!(r.trace_p(), 1.0);
        assert_eq!(r.step(1.0, [1.0]), 0.0);
    }

    #[test]
    fn filter_delay_two_pairs_with_older_regressor() {
        let cfg1 = RcacConfig::default();
        let cfg2 = RcacConfig {
            filter_delay: FilterDelay::Two,
            ..RcacConfig::default()
        };
        let mut r1 = Rcac::<1>::new(cfg1);
        let mut r2 = Rcac::<1>::new(cfg2);
        // φ_3 = 0.3, φ_2 = 0.2: the first update sees σφ_3 vs σφ_2.
        for (i, phi) in [0.0, 0.1, 0.2, 0.3].iter().enumerate() {
            let _ = i;
            r1.step(0.1, [*phi]);
            r2.step(0.1, [*phi]);
        }
        r1.step(0.5, [0.4]);
        r2.step(0.5, [0.4]);
        // First-order estimate: θ ≈ −P·σφ_(k−d)·z; both positive, r1 larger.
        assert!(r1.theta()[0] > r2.theta()[0] && r2.theta()[0] > 0.0);
    }

    #[test]
    fn config_validation_names_field() {
        let bad = RcacConfig {
            p0: -1.0,
            ..RcacConfig::default()
        };
        match bad.validate("adaptive.phi") {
            Err(ControllerError::InvalidParam { field, .. }) => {
                assert_eq!(field, "adaptive.phi.p0")
            }
            other => panic!("{other:?}"),
        }
        let bad = RcacConfig {
            sigma: 0.0,
            ..RcacConfig::default()
        };
        assert!(bad.validate("x").is_err());
        let bad = RcacConfig {
            lambda: f64::NAN,
            ..RcacConfig::default()
        };
        assert!(bad.validate("x").is_err());
    }
}
