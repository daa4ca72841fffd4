//! Retrospective Cost Adaptive Control: a SISO RCAC instance with a
//! compile-time number of parameters `N` (lθ), learned online by recursive
//! least squares in the "weight block on" form.
//!
//! One call of [`Rcac::step`] per control step:
//!
//! 1. inputs: the performance variable z_k (setpoint − measurement) and the
//!    regressor φ_k; u_(k−1), u_(k−2) … are this instance's own previous
//!    outputs (after its own bound `u_max`, i.e. what it actually added to
//!    the loop);
//! 2. once enough history exists the RLS update runs on the retrospective
//!    performance ẑ_k(θ) = z_k + G_f(q)[φ_k θ − u_k], with the FIR filter
//!    G_f(q) = Σ_(i=1..n) h_i q^(−i): φ_f = Σ h_i φ_(k−i), u_f = Σ h_i u_(k−i);
//! 3. u_k = φ_k θ_k, then k ← k + 1.
//!
//! The paper's filter is G_f = σ/q (one tap h_1 = σ, [`FilterDelay::One`]);
//! [`FilterDelay::Two`] is σ/q² (the pairing of the PX4 library). A longer
//! filter ([`RcacConfig::filter`]) holds the Markov parameters of the loop
//! from u to z when its delay and lag span several steps.
//!
//! The update (Φ̄ = [φ_f; φ_k], R̄ = diag(R_z, R_u)):
//!
//! ```text
//! P_k = λ⁻¹ [P − P Φ̄ᵀ (λ R̄⁻¹ + Φ̄ P Φ̄ᵀ)⁻¹ Φ̄ P]
//! θ_k = θ − P_k Φ̄ᵀ R̄ ē,   ē = [z + φ_f θ − u_f ; φ θ]
//! ```
//!
//! With R_u = 0 the scalar "weight block off" form is used instead (with
//! R_z honoured: Γ = λ/R_z + φ_f P φ_fᵀ).
//!
//! Guards that the paper does not have: a non-finite z or φ skips the update
//! (counted in [`Rcac::skipped_updates`]) and yields u = 0; an update that
//! would produce a non-finite θ or P is discarded (counted as well); P is
//! symmetrised after every update, and an update that would leave P not
//! positive definite (numerical loss under extreme regressors) resets P to
//! P0 instead ([`Rcac::p_resets`]); θ and u can be bounded. When adaptation
//! pauses ([`Rcac::pause`]) the regressor and input histories are cleared,
//! so the first updates after resuming never pair z with stale values.
//! Nothing non-finite ever leaves the module.

use nalgebra::{Matrix2, SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::error::ControllerError;
use crate::params::{check_finite, check_positive, check_range};

/// Longest FIR filter G_f (taps h_1 … h_n).
pub const MAX_FILTER_TAPS: usize = 32;

/// The paper's one-tap filter timing, used when [`RcacConfig::filter`] is
/// empty: G_f = σ/q or σ/q².
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FilterDelay {
    /// G_f = σ/q: z_k with φ_(k−1), u_(k−1) (the paper's filter).
    #[default]
    One,
    /// G_f = σ/q²: z_k with φ_(k−2), u_(k−2), the pairing that the public
    /// PX4 library `RCAC.h` uses (same pairing, not bit-identical results:
    /// that library computes in float32).
    Two,
}

/// The taps h_1 … h_n of an FIR filter G_f(q) = Σ h_i q^(−i) (at most
/// [`MAX_FILTER_TAPS`]); written as a TOML array, e.g. `filter = [0.0, -0.2]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FilterTaps {
    len: usize,
    h: [f64; MAX_FILTER_TAPS],
}

impl FilterTaps {
    /// The taps in `h` (None if more than [`MAX_FILTER_TAPS`]).
    pub fn new(h: &[f64]) -> Option<Self> {
        if h.len() > MAX_FILTER_TAPS {
            return None;
        }
        let mut t = Self {
            len: h.len(),
            h: [0.0; MAX_FILTER_TAPS],
        };
        t.h[..h.len()].copy_from_slice(h);
        Some(t)
    }

    /// The taps h_1 … h_n.
    pub fn as_slice(&self) -> &[f64] {
        &self.h[..self.len]
    }

    /// No taps (the one-tap σ form applies).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl Serialize for FilterTaps {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.as_slice().serialize(s)
    }
}

impl<'de> Deserialize<'de> for FilterTaps {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        Self::new(&v).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "at most {MAX_FILTER_TAPS} filter taps, got {}",
                v.len()
            ))
        })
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
    /// Filter gain σ of the one-tap filter: the sign (and size) of the
    /// first Markov parameter from u to z. Used when `filter` is empty.
    pub sigma: f64,
    /// Forgetting factor λ ∈ (0, 1].
    pub lambda: f64,
    /// Initial value of every entry of θ.
    pub theta0: f64,
    /// Timing of the one-tap filter (σ/q or σ/q²). Used when `filter` is
    /// empty.
    pub filter_delay: FilterDelay,
    /// An FIR filter G_f = Σ h_i q^(−i) (taps h_1 … h_n, at most 32): the
    /// Markov parameters of the loop from u to z. When non-empty it
    /// replaces `sigma` and `filter_delay`.
    pub filter: FilterTaps,
    /// Optional bound |θ_i| ≤ theta_max (∞ = unbounded, the paper's setting).
    pub theta_max: f64,
    /// Optional bound |u| ≤ u_max (∞ = unbounded, the paper's setting). The
    /// bounded u is what the instance outputs and what it remembers as
    /// u_(k−1) (the contribution that entered the loop).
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
            filter: FilterTaps::default(),
            theta_max: f64::INFINITY,
            u_max: f64::INFINITY,
            trace_p_max: f64::INFINITY,
        }
    }
}

impl RcacConfig {
    /// The filter in force: `filter`, or the one-tap σ form.
    pub fn taps(&self) -> FilterTaps {
        if !self.filter.is_empty() {
            return self.filter;
        }
        let mut t = FilterTaps::default();
        match self.filter_delay {
            FilterDelay::One => {
                t.len = 1;
                t.h[0] = self.sigma;
            }
            FilterDelay::Two => {
                t.len = 2;
                t.h[1] = self.sigma;
            }
        }
        t
    }

    /// Checks every field; `prefix` names the configuration path in errors.
    pub fn validate(&self, prefix: &str) -> Result<(), ControllerError> {
        check_positive(&format!("{prefix}.p0"), self.p0)?;
        check_range(&format!("{prefix}.p0"), self.p0, 0.0, 1e6)?;
        check_positive(&format!("{prefix}.rz"), self.rz)?;
        check_range(&format!("{prefix}.ru"), self.ru, 0.0, f64::MAX)?;
        check_finite(&format!("{prefix}.sigma"), self.sigma)?;
        if self.filter.is_empty() && self.sigma == 0.0 {
            return Err(ControllerError::InvalidParam {
                field: format!("{prefix}.sigma"),
                value: self.sigma,
                reason: "must be non-zero (it carries the sign of the plant's first Markov parameter)",
            });
        }
        for (i, h) in self.filter.as_slice().iter().enumerate() {
            check_range(&format!("{prefix}.filter[{i}]"), *h, -1e3, 1e3)?;
        }
        if !self.filter.is_empty() && self.filter.as_slice().iter().all(|h| *h == 0.0) {
            return Err(ControllerError::InvalidParam {
                field: format!("{prefix}.filter"),
                value: 0.0,
                reason: "needs at least one non-zero tap (the loop's Markov parameters)",
            });
        }
        check_range(&format!("{prefix}.lambda"), self.lambda, 1e-6, 1.0)?;
        check_finite(&format!("{prefix}.theta0"), self.theta0)?;
        for (name, v) in [
            ("theta_max", self.theta_max),
            ("trace_p_max", self.trace_p_max),
            ("u_max", self.u_max),
        ] {
            if v.is_nan() || v <= 0.0 {
                return Err(ControllerError::InvalidParam {
                    field: format!("{prefix}.{name}"),
                    value: v,
                    reason: "must be > 0 (use inf for unbounded)",
                });
            }
        }
        Ok(())
    }
}

/// A SISO RCAC instance with `N` parameters. Fixed size, no heap.
#[derive(Debug, Clone)]
pub struct Rcac<const N: usize> {
    cfg: RcacConfig,
    taps: FilterTaps,
    enabled: bool,
    k: u64,
    /// Steps with valid history since the last reset or resume.
    fill: u64,
    theta: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    /// Ring of φ_(k−1) … φ_(k−MAX_FILTER_TAPS): φ_(k−1−i) is at
    /// `(head + i) % MAX_FILTER_TAPS`.
    phi_hist: [SVector<f64, N>; MAX_FILTER_TAPS],
    /// Ring of u_(k−1) … u_(k−MAX_FILTER_TAPS), indexed as `phi_hist`.
    u_hist: [f64; MAX_FILTER_TAPS],
    head: usize,
    u: f64,
    skipped: u64,
    rejected: u64,
    p_resets: u64,
}

impl<const N: usize> Rcac<N> {
    /// A new, enabled instance at θ = θ0, P = P0.
    pub fn new(cfg: RcacConfig) -> Self {
        let mut r = Self {
            cfg,
            taps: cfg.taps(),
            enabled: true,
            k: 0,
            fill: 0,
            theta: SVector::zeros(),
            p: SMatrix::zeros(),
            phi_hist: [SVector::zeros(); MAX_FILTER_TAPS],
            u_hist: [0.0; MAX_FILTER_TAPS],
            head: 0,
            u: 0.0,
            skipped: 0,
            rejected: 0,
            p_resets: 0,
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
        self.pause();
    }

    /// Pauses adaptation (landed, too slow to adapt …): u = 0 and the
    /// regressor and input histories are cleared, while θ and P are kept.
    /// The next [`Rcac::step`] resumes; updates restart once the filter's
    /// history has refilled, so z is never paired with a stale φ or u.
    pub fn pause(&mut self) {
        self.fill = 0;
        self.phi_hist = [SVector::zeros(); MAX_FILTER_TAPS];
        self.u_hist = [0.0; MAX_FILTER_TAPS];
        self.u = 0.0;
    }

    /// Switches the instance on or off. Switching off makes u = 0 and resets
    /// k to 0, so switching back on restarts learning from θ0 and P0.
    pub fn set_enabled(&mut self, on: bool) {
        if on != self.enabled || !on {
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
            self.fill += 1;
            return 0.0;
        }
        let taps = self.taps.as_slice();
        if self.fill > 3 && self.fill >= taps.len() as u64 {
            let mut phi_f = SVector::<f64, N>::zeros();
            let mut u_f = 0.0;
            for (i, &h) in taps.iter().enumerate() {
                if h != 0.0 {
                    let j = (self.head + i) % MAX_FILTER_TAPS;
                    phi_f += self.phi_hist[j] * h;
                    u_f += self.u_hist[j] * h;
                }
            }
            match self.rls_update(z, &phi, &phi_f, u_f) {
                Update::Accepted(theta, p) => {
                    self.theta = theta.map(|t| t.clamp(-self.cfg.theta_max, self.cfg.theta_max));
                    self.p = p;
                }
                Update::NotFinite => self.rejected += 1,
                Update::LostDefiniteness => {
                    self.p = SMatrix::identity() * self.cfg.p0;
                    self.p_resets += 1;
                }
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
        self.fill += 1;
        u
    }

    fn push_history(&mut self, phi: SVector<f64, N>, u: f64) {
        self.head = (self.head + MAX_FILTER_TAPS - 1) % MAX_FILTER_TAPS;
        self.phi_hist[self.head] = phi;
        self.u_hist[self.head] = u;
    }

    /// The RLS update.
    fn rls_update(
        &self,
        z: f64,
        phi: &SVector<f64, N>,
        phi_f: &SVector<f64, N>,
        u_f: f64,
    ) -> Update<N> {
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
            let Some(s_inv) = invert_2x2(&s) else {
                return Update::NotFinite;
            };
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
            // Weight block off: P⁻¹ ← λP⁻¹ + R_z φ_fᵀφ_f.
            let pf = p * phi_f;
            let gamma = lambda / rz + phi_f.dot(&pf);
            if !(gamma.is_finite() && gamma > 0.0) {
                return Update::NotFinite;
            }
            let mut p_new = (p - pf * pf.transpose() / gamma) / lambda;
            p_new = (p_new + p_new.transpose()) * 0.5;
            let theta_new = theta - p_new * phi_f * (rz * zhat);
            (p_new, theta_new)
        };
        let finite = p_new.iter().all(|v| v.is_finite()) && theta_new.iter().all(|v| v.is_finite());
        if !finite {
            Update::NotFinite
        } else if !positive_definite(&p_new) {
            Update::LostDefiniteness
        } else {
            Update::Accepted(theta_new, p_new)
        }
    }

    /// The current parameter vector θ_k.
    pub fn theta(&self) -> [f64; N] {
        self.theta.into()
    }

    /// The last output u_k (0 while disabled or paused).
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

    /// Times P was reset to P0 because an update would have left it not
    /// positive definite.
    pub fn p_resets(&self) -> u64 {
        self.p_resets
    }

    /// The hyperparameters.
    pub fn config(&self) -> &RcacConfig {
        &self.cfg
    }
}

/// The outcome of one RLS update.
enum Update<const N: usize> {
    Accepted(SVector<f64, N>, SMatrix<f64, N, N>),
    NotFinite,
    LostDefiniteness,
}

/// Cholesky test on the stack (static size, no allocation).
fn positive_definite<const N: usize>(p: &SMatrix<f64, N, N>) -> bool {
    p.cholesky().is_some() && (0..N).all(|i| p[(i, i)] > 0.0)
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

    /// R_u = 0 ("weight block off") honours R_z: Γ = λ/R_z + φ_f P φ_fᵀ,
    /// θ ← θ − P φ_fᵀ R_z ẑ.
    #[test]
    fn weight_block_off_honours_rz() {
        let cfg = RcacConfig {
            ru: 0.0,
            rz: 2.0,
            ..RcacConfig::default()
        };
        let mut r = Rcac::<1>::new(cfg);
        for _ in 0..4 {
            r.step(0.5, [0.5]);
        }
        r.step(0.4, [0.4]);
        // φ_f = −0.05, ẑ = 0.4; Γ = 1/2 + 0.0025 = 0.5025
        let p = 1.0 - 0.0025 / 0.5025;
        assert!(approx(r.covariance()[(0, 0)], p, 1e-12));
        assert!(approx(r.theta()[0], p * 0.05 * 2.0 * 0.4, 1e-12));
        // and it differs from R_z = 1
        let mut one = Rcac::<1>::new(RcacConfig { rz: 1.0, ..cfg });
        for _ in 0..4 {
            one.step(0.5, [0.5]);
        }
        one.step(0.4, [0.4]);
        assert!((one.theta()[0] - r.theta()[0]).abs() > 1e-3);
    }

    /// With a bound u_max, the bounded u (the contribution that entered
    /// the loop) is what the next update uses as u_(k−1).
    #[test]
    fn bounded_output_is_remembered_as_applied() {
        let cfg = RcacConfig {
            ru: 0.0,
            theta0: 1.0,
            u_max: 0.1,
            ..RcacConfig::default()
        };
        let mut r = Rcac::<1>::new(cfg);
        for _ in 0..4 {
            assert_eq!(r.step(0.5, [0.5]), 0.1, "φθ0 = 0.5 is bounded to 0.1");
        }
        r.step(0.4, [0.4]);
        // φ_f = σφ_3 = −0.05, u_f = σ·0.1 = −0.01 (not σ·0.5):
        // ẑ = 0.4 + (−0.05)(1) − (−0.01) = 0.36
        let gamma = 1.0 + 0.0025;
        let p = 1.0 - 0.0025 / gamma;
        let theta = 1.0 - p * (-0.05) * 0.36;
        assert!(approx(r.theta()[0], theta, 1e-12), "θ = {}", r.theta()[0]);
    }

    /// Extreme, nearly collinear regressors with λ = 0.9 and a tiny R_u
    /// make the update lose positive definiteness numerically: P is reset
    /// to P0 (counted) and learning goes on instead of freezing.
    #[test]
    fn lost_positive_definiteness_resets_p_and_learning_continues() {
        let cfg = RcacConfig {
            lambda: 0.9,
            ru: 1e-9,
            ..RcacConfig::default()
        };
        let mut r = Rcac::<2>::new(cfg);
        for k in 0..400 {
            let x = 1e9 * (1.0 + (k as f64 * 0.1).sin() * 1e-9);
            r.step(1e-3, [x, x * (1.0 + 1e-12)]);
            let p = r.covariance();
            assert!(
                p.cholesky().is_some(),
                "step {k}: P not positive definite: {p}"
            );
        }
        assert!(r.p_resets() > 0, "the scenario must hit the guard");
        let before = r.theta();
        for k in 0..200 {
            let x = (k as f64 * 0.3).sin();
            r.step(0.2 * x, [x, 0.5 * x.cos()]);
        }
        assert_ne!(r.theta(), before, "θ froze");
        assert!(r.covariance().cholesky().is_some());
    }

    /// After a pause the first updates wait until the history has refilled:
    /// θ does not move for four steps, then learning resumes; θ and P
    /// survive the pause.
    #[test]
    fn pause_clears_history_and_keeps_theta() {
        let mut r = Rcac::<1>::new(RcacConfig::default());
        for _ in 0..20 {
            r.step(1.0, [1.0]);
        }
        let theta = r.theta();
        let trace = r.trace_p();
        r.pause();
        assert_eq!(r.theta(), theta);
        assert_eq!(r.trace_p(), trace);
        for _ in 0..4 {
            r.step(0.7, [0.7]);
            assert_eq!(r.theta(), theta, "updated with a stale history");
        }
        r.step(0.7, [0.7]);
        assert_ne!(r.theta(), theta);
    }

    /// The FIR form with taps [0, σ] is exactly σ/q² (filter_delay two).
    #[test]
    fn fir_taps_generalise_the_one_tap_filters() {
        let two = RcacConfig {
            filter_delay: FilterDelay::Two,
            ..RcacConfig::default()
        };
        let fir = RcacConfig {
            filter: FilterTaps::new(&[0.0, -0.1]).unwrap_or_default(),
            sigma: 5.0, // ignored when taps are given
            ..RcacConfig::default()
        };
        let mut a = Rcac::<2>::new(two);
        let mut b = Rcac::<2>::new(fir);
        for k in 0..300 {
            let x = k as f64 * 0.17;
            let ua = a.step(x.sin(), [x.cos(), 0.3 * x.sin()]);
            let ub = b.step(x.sin(), [x.cos(), 0.3 * x.sin()]);
            assert_eq!(ua, ub);
        }
        assert_eq!(a.theta(), b.theta());
    }

    /// A plant whose input acts three steps late and through a lag: σ/q
    /// (wrong delay) destabilises it into a limit cycle at the output
    /// bound, while G_f = its Markov parameters regulates smoothly.
    #[test]
    fn matched_markov_filter_regulates_a_delayed_plant() {
        // y_(k+1) = 0.9 y_k + 0.1 v_k, v_k = u_(k−2): H = [0, 0, 0.1, 0.09, …]
        // from u to y; from u to z = −y they are negated.
        let h: Vec<f64> = (1..=8)
            .map(|i| {
                if i < 3 {
                    0.0
                } else {
                    -0.1 * 0.9f64.powi(i - 3)
                }
            })
            .collect();
        let run = |cfg: RcacConfig| {
            let mut r = Rcac::<1>::new(cfg);
            let (mut y, mut buf) = (1.0, [0.0f64; 3]);
            let mut late = 0.0f64;
            for k in 0..3000 {
                let e = -y;
                let u = r.step(e, [e]);
                buf = [u, buf[0], buf[1]];
                y = 0.9 * y + 0.1 * buf[2] + 0.02;
                if k >= 2000 {
                    late = late.max((-y).abs());
                }
            }
            late
        };
        let bound = RcacConfig {
            u_max: 1.0,
            p0: 10.0,
            ..RcacConfig::default()
        };
        let matched = run(RcacConfig {
            filter: FilterTaps::new(&h).unwrap_or_default(),
            ..bound
        });
        let one_step = run(RcacConfig {
            sigma: -1.0,
            ..bound
        });
        assert!(matched < 0.1, "matched filter: |e| up to {matched}");
        assert!(one_step > matched, "σ/q {one_step} vs matched {matched}");
    }

    #[test]
    fn filter_taps_are_bounded_and_validated() {
        let long = format!(
            "filter = [{}]",
            vec!["-0.1"; MAX_FILTER_TAPS + 1].join(", ")
        );
        assert!(toml::from_str::<RcacConfig>(&long).is_err());
        let ok: RcacConfig = toml::from_str("filter = [0.0, -0.2]").unwrap_or_default();
        assert_eq!(ok.taps().as_slice(), &[0.0, -0.2]);
        let huge = RcacConfig {
            p0: 1e300,
            ..RcacConfig::default()
        };
        assert!(huge.validate("x").is_err());
        let zeros = RcacConfig {
            filter: FilterTaps::new(&[0.0, 0.0]).unwrap_or_default(),
            ..RcacConfig::default()
        };
        assert!(zeros.validate("x").is_err());
        let nan = RcacConfig {
            filter: FilterTaps::new(&[f64::NAN]).unwrap_or_default(),
            ..RcacConfig::default()
        };
        assert!(nan.validate("x").is_err());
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
