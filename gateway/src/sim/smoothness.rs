//! Actuator-activity and smoothness metrics: what the servos and the
//! airframe feel, which the paper's J figures cannot see.
//!
//! Over the same mission window as J_Φ, J_Θ and J_traj (phase `Cruise`),
//! from the surface commands and body rates of every control step:
//!
//! - per surface: the RMS command rate (deg/s, from the difference of
//!   consecutive commands divided by their time step), the fraction of
//!   the window the command sits at its deflection limit, and the total
//!   variation per second (Σ|Δcmd| / window duration, deg/s);
//! - body-rate roughness: the RMS of the sample-to-sample change of p, q
//!   and r (rad/s) at the control rate (250 Hz, one sample every 4 ms;
//!   `sample_dt` records the interval). In lockstep flights these are the
//!   true body rates; in `hil replay` and the real-time gateway the
//!   measured ones (which carry gyro noise).
//!
//! [`SmoothnessNorm`] holds the same figures divided by the healthy
//! nominal run of the same seed and wind, and [`SmoothnessBounds`] the
//! acceptance bounds of issue F (≤ 1 % at a limit, command rate ≤ 3×,
//! roughness ≤ 2× the nominal's).

use serde::{Deserialize, Serialize};

/// A value per control surface, in the bus order (left aileron, right
/// aileron, elevator, rudder).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PerSurface<T> {
    /// Left aileron.
    pub left_aileron: T,
    /// Right aileron.
    pub right_aileron: T,
    /// Elevator.
    pub elevator: T,
    /// Rudder.
    pub rudder: T,
}

impl<T: Copy> PerSurface<T> {
    /// From an array in bus order.
    pub fn from_array(a: [T; 4]) -> Self {
        Self {
            left_aileron: a[0],
            right_aileron: a[1],
            elevator: a[2],
            rudder: a[3],
        }
    }

    /// As an array in bus order.
    pub fn to_array(&self) -> [T; 4] {
        [
            self.left_aileron,
            self.right_aileron,
            self.elevator,
            self.rudder,
        ]
    }
}

/// The activity of one surface over the window.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SurfaceActivity {
    /// RMS command rate (deg/s).
    pub rate_rms_dps: f64,
    /// Fraction of the window samples with the command at its deflection
    /// limit (0..1).
    pub at_limit_frac: f64,
    /// Total variation of the command per second of window (deg/s).
    pub tv_dps: f64,
}

/// RMS sample-to-sample change of the body rates (rad/s per sample).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RateRoughness {
    /// Roll rate p.
    pub p: f64,
    /// Pitch rate q.
    pub q: f64,
    /// Yaw rate r.
    pub r: f64,
}

impl RateRoughness {
    fn to_array(self) -> [f64; 3] {
        [self.p, self.q, self.r]
    }
}

/// Actuator activity and body-rate roughness of one run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Smoothness {
    /// Per surface.
    pub surfaces: PerSurface<SurfaceActivity>,
    /// Body-rate roughness.
    pub rate_roughness: RateRoughness,
    /// Mean interval between the samples the differences are taken over (s).
    pub sample_dt: f64,
}

/// The figures of [`Smoothness`] divided by the healthy nominal's
/// (`None` where the reference is zero or either value is not finite).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SmoothnessNorm {
    /// RMS command rate / nominal's, per surface.
    pub rate_rms: PerSurface<Option<f64>>,
    /// Total variation / nominal's, per surface.
    pub tv: PerSurface<Option<f64>>,
    /// Fraction at a limit minus the nominal's, per surface (an absolute
    /// difference: the nominal's fraction is usually 0).
    pub at_limit_excess: PerSurface<f64>,
    /// Roughness of p / nominal's.
    pub roughness_p: Option<f64>,
    /// Roughness of q / nominal's.
    pub roughness_q: Option<f64>,
    /// Roughness of r / nominal's.
    pub roughness_r: Option<f64>,
}

fn ratio(a: f64, b: f64) -> Option<f64> {
    (a.is_finite() && b.is_finite() && b > 0.0).then(|| a / b)
}

impl Smoothness {
    /// Normalises by the healthy nominal `reference`.
    pub fn normalise(&self, reference: &Smoothness) -> SmoothnessNorm {
        let s = self.surfaces.to_array();
        let r = reference.surfaces.to_array();
        let per = |f: &dyn Fn(&SurfaceActivity, &SurfaceActivity) -> Option<f64>| {
            PerSurface::from_array([0, 1, 2, 3].map(|i| f(&s[i], &r[i])))
        };
        let rr = reference.rate_roughness.to_array();
        let sr = self.rate_roughness.to_array();
        SmoothnessNorm {
            rate_rms: per(&|a, b| ratio(a.rate_rms_dps, b.rate_rms_dps)),
            tv: per(&|a, b| ratio(a.tv_dps, b.tv_dps)),
            at_limit_excess: PerSurface::from_array(
                [0, 1, 2, 3].map(|i| s[i].at_limit_frac - r[i].at_limit_frac),
            ),
            roughness_p: ratio(sr[0], rr[0]),
            roughness_q: ratio(sr[1], rr[1]),
            roughness_r: ratio(sr[2], rr[2]),
        }
    }
}

/// Whether a command sits at its deflection limit.
fn at_limit(command: f64, limit: f64) -> bool {
    command.abs() >= limit * (1.0 - 1e-6)
}

/// Whether one step's time, commands and rates are all finite.
fn finite_step(t: f64, commands: &[f64; 4], rates: &[f64; 3]) -> bool {
    t.is_finite() && commands.iter().all(|v| v.is_finite()) && rates.iter().all(|v| v.is_finite())
}

/// Running sums of the window; one [`SmoothnessAccumulator::add`] per
/// control step. Plain data, no allocation.
#[derive(Debug, Clone, Copy, Default)]
pub struct SmoothnessAccumulator {
    n: u64,
    n_diff: u64,
    prev: Option<(f64, [f64; 4], [f64; 3])>,
    duration: f64,
    s_rate2: [f64; 4],
    tv: [f64; 4],
    at_limit: [u64; 4],
    s_drate2: [f64; 3],
}

impl SmoothnessAccumulator {
    /// Adds one control step at time `t` (s): the surface commands and
    /// their deflection limits (rad), and the body rates (rad/s).
    /// Steps outside the window (`in_window` false) break the chain of
    /// differences and are not counted.
    pub fn add(
        &mut self,
        in_window: bool,
        t: f64,
        commands: [f64; 4],
        limits: [f64; 4],
        rates: [f64; 3],
    ) {
        if !in_window || !finite_step(t, &commands, &rates) {
            self.prev = None;
            return;
        }
        self.n += 1;
        for i in 0..4 {
            if at_limit(commands[i], limits[i]) {
                self.at_limit[i] += 1;
            }
        }
        if let Some((t0, c0, w0)) = self.prev {
            let dt = t - t0;
            if dt > 0.0 {
                self.n_diff += 1;
                self.duration += dt;
                for i in 0..4 {
                    let d = (commands[i] - c0[i]).to_degrees();
                    self.s_rate2[i] += (d / dt).powi(2);
                    self.tv[i] += d.abs();
                }
                for i in 0..3 {
                    self.s_drate2[i] += (rates[i] - w0[i]).powi(2);
                }
            }
        }
        self.prev = Some((t, commands, rates));
    }

    /// The figures of the window (NaN, written as null, for a window
    /// without two consecutive samples).
    pub fn finish(&self) -> Smoothness {
        if self.n_diff == 0 {
            let nan = SurfaceActivity {
                rate_rms_dps: f64::NAN,
                at_limit_frac: f64::NAN,
                tv_dps: f64::NAN,
            };
            return Smoothness {
                surfaces: PerSurface::from_array([nan; 4]),
                rate_roughness: RateRoughness {
                    p: f64::NAN,
                    q: f64::NAN,
                    r: f64::NAN,
                },
                sample_dt: f64::NAN,
            };
        }
        // n ≥ n_diff ≥ 1 and duration > 0 from here on.
        let nd = self.n_diff as f64;
        let n = self.n as f64;
        let dur = self.duration;
        let act = |i: usize| SurfaceActivity {
            rate_rms_dps: (self.s_rate2[i] / nd).sqrt(),
            at_limit_frac: self.at_limit[i] as f64 / n,
            tv_dps: self.tv[i] / dur,
        };
        Smoothness {
            surfaces: PerSurface::from_array([0, 1, 2, 3].map(act)),
            rate_roughness: RateRoughness {
                p: (self.s_drate2[0] / nd).sqrt(),
                q: (self.s_drate2[1] / nd).sqrt(),
                r: (self.s_drate2[2] / nd).sqrt(),
            },
            sample_dt: self.duration / nd,
        }
    }
}

/// The same figures over a sliding exponential window (time constant
/// `tau` seconds), for live telemetry: one [`RunningSmoothness::update`]
/// per control step.
#[derive(Debug, Clone, Copy)]
pub struct RunningSmoothness {
    tau: f64,
    prev: Option<(f64, [f64; 4], [f64; 3])>,
    rate2: [f64; 4],
    abs_rate: [f64; 4],
    at_limit: [f64; 4],
    drate2: [f64; 3],
    dt: f64,
}

impl RunningSmoothness {
    /// A window of time constant `tau` (s).
    pub fn new(tau: f64) -> Self {
        Self {
            tau: tau.max(1e-3),
            prev: None,
            rate2: [0.0; 4],
            abs_rate: [0.0; 4],
            at_limit: [0.0; 4],
            drate2: [0.0; 3],
            dt: 0.0,
        }
    }

    /// Adds one step (same arguments as [`SmoothnessAccumulator::add`]).
    pub fn update(&mut self, t: f64, commands: [f64; 4], limits: [f64; 4], rates: [f64; 3]) {
        if !finite_step(t, &commands, &rates) {
            self.prev = None;
            return;
        }
        if let Some((t0, c0, w0)) = self.prev {
            let dt = t - t0;
            if dt > 0.0 {
                let a = (dt / self.tau).min(1.0);
                let mix = |y: &mut f64, x: f64| *y += a * (x - *y);
                for i in 0..4 {
                    let r = (commands[i] - c0[i]).to_degrees() / dt;
                    mix(&mut self.rate2[i], r * r);
                    mix(&mut self.abs_rate[i], r.abs());
                    let lim = f64::from(u8::from(at_limit(commands[i], limits[i])));
                    mix(&mut self.at_limit[i], lim);
                }
                for i in 0..3 {
                    mix(&mut self.drate2[i], (rates[i] - w0[i]).powi(2));
                }
                mix(&mut self.dt, dt);
            }
        }
        self.prev = Some((t, commands, rates));
    }

    /// The figures of the window.
    pub fn snapshot(&self) -> Smoothness {
        let act = |i: usize| SurfaceActivity {
            rate_rms_dps: self.rate2[i].sqrt(),
            at_limit_frac: self.at_limit[i],
            tv_dps: self.abs_rate[i],
        };
        Smoothness {
            surfaces: PerSurface::from_array([0, 1, 2, 3].map(act)),
            rate_roughness: RateRoughness {
                p: self.drate2[0].sqrt(),
                q: self.drate2[1].sqrt(),
                r: self.drate2[2].sqrt(),
            },
            sample_dt: self.dt,
        }
    }
}

/// Acceptance bounds on smoothness, relative to the healthy nominal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothnessBounds {
    /// Largest fraction of the window at a deflection limit.
    pub at_limit_max: f64,
    /// Largest RMS command rate / nominal's.
    pub rate_ratio_max: f64,
    /// Largest body-rate roughness / nominal's.
    pub roughness_ratio_max: f64,
}

impl Default for SmoothnessBounds {
    /// Issue F's bounds: 1 %, 3×, 2×.
    fn default() -> Self {
        Self {
            at_limit_max: 0.01,
            rate_ratio_max: 3.0,
            roughness_ratio_max: 2.0,
        }
    }
}

/// The worst figures of a run, with the faulty surface (bus index) left
/// out of the surface figures (NaN / None when the window was empty).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SmoothnessSummary {
    /// Largest fraction at a limit over the healthy surfaces.
    pub at_limit_max: f64,
    /// Largest command-rate ratio over the healthy surfaces.
    pub rate_ratio_max: Option<f64>,
    /// Largest body-rate roughness ratio.
    pub roughness_ratio_max: Option<f64>,
}

impl SmoothnessSummary {
    /// Summarises `s` and its normalisation `n`, excluding the surface
    /// `exclude` (bus index of a faulty surface) from the surface figures.
    pub fn of(s: &Smoothness, n: Option<&SmoothnessNorm>, exclude: Option<usize>) -> Self {
        let keep = |i: &usize| Some(*i) != exclude;
        let surf = s.surfaces.to_array();
        let at_limit_max = (0..4)
            .filter(keep)
            .map(|i| surf[i].at_limit_frac)
            .fold(f64::NAN, f64::max);
        fn max_opt(it: impl Iterator<Item = Option<f64>>) -> Option<f64> {
            let mut it = it;
            it.try_fold(0.0f64, |acc, v| v.map(|b| acc.max(b)))
        }
        let (rate_ratio_max, roughness_ratio_max) = match n {
            Some(n) => {
                let r = n.rate_rms.to_array();
                (
                    max_opt((0..4).filter(keep).map(|i| r[i])),
                    max_opt([n.roughness_p, n.roughness_q, n.roughness_r].into_iter()),
                )
            }
            None => (None, None),
        };
        Self {
            at_limit_max,
            rate_ratio_max,
            roughness_ratio_max,
        }
    }

    /// The bounds violated, in words (empty when all hold).
    pub fn violations(&self, b: &SmoothnessBounds) -> Vec<String> {
        let mut v = Vec::new();
        if self.at_limit_max.is_nan() {
            v.push("no smoothness figures: the window was empty".into());
        } else if self.at_limit_max > b.at_limit_max {
            v.push(format!(
                "a surface at its limit for {:.1} % of the window (bound {:.1} %)",
                100.0 * self.at_limit_max,
                100.0 * b.at_limit_max
            ));
        }
        match self.rate_ratio_max {
            Some(r) if r > b.rate_ratio_max => v.push(format!(
                "surface command rate {r:.2}× the nominal's (bound {:.1}×)",
                b.rate_ratio_max
            )),
            None => v.push("surface command rate not normalised".into()),
            _ => {}
        }
        match self.roughness_ratio_max {
            Some(r) if r > b.roughness_ratio_max => v.push(format!(
                "body-rate roughness {r:.2}× the nominal's (bound {:.1}×)",
                b.roughness_ratio_max
            )),
            None => v.push("body-rate roughness not normalised".into()),
            _ => {}
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIM: [f64; 4] = [0.5; 4];

    #[test]
    fn a_ramp_has_its_slope_as_rate_and_total_variation() {
        let mut a = SmoothnessAccumulator::default();
        // left aileron ramps at 10 °/s for 2 s at 250 Hz; others still.
        for k in 0..=500 {
            let t = k as f64 * 0.004;
            let c = (10.0 * t).to_radians();
            a.add(true, t, [c, 0.0, 0.0, 0.0], LIM, [0.0; 3]);
        }
        let s = a.finish();
        assert!((s.surfaces.left_aileron.rate_rms_dps - 10.0).abs() < 1e-9);
        assert!((s.surfaces.left_aileron.tv_dps - 10.0).abs() < 1e-9);
        assert_eq!(s.surfaces.elevator.rate_rms_dps, 0.0);
        assert!((s.sample_dt - 0.004).abs() < 1e-12);
    }

    #[test]
    fn bang_bang_is_at_the_limit_and_rough() {
        let mut a = SmoothnessAccumulator::default();
        for k in 0..1000 {
            let t = k as f64 * 0.004;
            let sgn = if k % 2 == 0 { 1.0 } else { -1.0 };
            a.add(
                true,
                t,
                [sgn * 0.5, 0.0, 0.0, 0.0],
                LIM,
                [sgn * 0.1, 0.0, 0.0],
            );
        }
        let s = a.finish();
        assert_eq!(s.surfaces.left_aileron.at_limit_frac, 1.0);
        // |Δ| = 1 rad every 4 ms.
        let expect = 1f64.to_degrees() / 0.004;
        assert!((s.surfaces.left_aileron.rate_rms_dps - expect).abs() < 1e-6);
        assert!((s.rate_roughness.p - 0.2).abs() < 1e-12);
    }

    #[test]
    fn running_window_tracks_a_ramp() {
        let mut r = RunningSmoothness::new(1.0);
        for k in 0..2500 {
            let t = k as f64 * 0.004;
            let c = (20.0 * t).to_radians();
            r.update(t, [c, -c, 0.0, 0.0], [10.0; 4], [0.0; 3]);
        }
        let s = r.snapshot();
        assert!((s.surfaces.left_aileron.rate_rms_dps - 20.0).abs() < 0.1);
        assert!((s.surfaces.right_aileron.tv_dps - 20.0).abs() < 0.1);
        assert_eq!(s.surfaces.rudder.rate_rms_dps, 0.0);
    }

    #[test]
    fn outside_the_window_nothing_counts_and_the_chain_breaks() {
        let mut a = SmoothnessAccumulator::default();
        a.add(true, 0.0, [0.0; 4], LIM, [0.0; 3]);
        a.add(false, 0.004, [0.4; 4], LIM, [1.0; 3]);
        a.add(true, 0.008, [0.4; 4], LIM, [1.0; 3]);
        a.add(true, 0.012, [0.4; 4], LIM, [1.0; 3]);
        let s = a.finish();
        assert_eq!(s.surfaces.rudder.rate_rms_dps, 0.0);
        assert_eq!(s.rate_roughness.q, 0.0);
    }

    #[test]
    fn an_empty_window_is_not_a_perfect_one() {
        let s = SmoothnessAccumulator::default().finish();
        assert!(s.surfaces.left_aileron.rate_rms_dps.is_nan());
        assert!(s.rate_roughness.p.is_nan());
        let sum = SmoothnessSummary::of(&s, Some(&s.normalise(&s)), None);
        assert!(!sum.violations(&SmoothnessBounds::default()).is_empty());
    }

    #[test]
    fn summary_excludes_the_faulty_surface_and_checks_bounds() {
        let mut a = SmoothnessAccumulator::default();
        let mut b = SmoothnessAccumulator::default();
        for k in 0..100 {
            let t = k as f64 * 0.004;
            let w = (t * 3.0).sin() * 0.1;
            a.add(true, t, [0.5, w, w, w], LIM, [w, w, w]);
            b.add(true, t, [w, w, w, w], LIM, [w, w, w]);
        }
        let (s, r) = (a.finish(), b.finish());
        let n = s.normalise(&r);
        let with = SmoothnessSummary::of(&s, Some(&n), None);
        let without = SmoothnessSummary::of(&s, Some(&n), Some(0));
        assert_eq!(with.at_limit_max, 1.0);
        assert_eq!(without.at_limit_max, 0.0);
        assert!(!with.violations(&SmoothnessBounds::default()).is_empty());
        assert!(without.violations(&SmoothnessBounds::default()).is_empty());
        assert!((without.rate_ratio_max.unwrap_or(0.0) - 1.0).abs() < 1e-12);
    }
}
