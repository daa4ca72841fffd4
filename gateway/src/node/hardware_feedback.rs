//! A hardware servo's measured deflection, as the plant of a HIL bench
//! flies on it. The servo reports at its own rate (50 Hz is typical),
//! the physics steps at 1 kHz: between two reports the plant holds the
//! last one ([`HoldMode::Hold`]) or extends the line through the last two
//! ([`HoldMode::Extrapolate`], at most one report period ahead, never past
//! the surface's travel). The age of the report in use is recorded at every
//! step. A servo silent for longer than its timeout is held where it was
//! last seen and reported once; its next report ends that.
//!
//! Why hold by default: a report is a noisy, quantised sample of a surface
//! that has already moved on by the report's latency; extrapolating from
//! two such samples doubles their noise for the sake of half a period
//! (10 ms at 50 Hz) that the servo's own lag dwarfs. The lockstep tests
//! fly both and measure the difference in J.

use crate::rt::histogram::{Histogram, Percentiles};

/// The most any surface deflects (rad): ±60°.
pub const MAX_TRAVEL: f64 = std::f64::consts::FRAC_PI_3;

/// How the value between two reports is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub enum HoldMode {
    /// The last report (zero-order hold).
    #[default]
    Hold,
    /// The line through the last two reports, at most one report period
    /// past the last.
    Extrapolate,
}

/// What changed about a hardware servo's reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FeedbackEvent {
    /// No report for longer than the timeout: held at `held` (rad) since
    /// the last report at `since` (s).
    Silent {
        /// The time of the last report (s).
        since: f64,
        /// The deflection it is held at (rad).
        held: f64,
    },
    /// Reports again after `silent_for` seconds.
    Resumed {
        /// How long it was silent (s).
        silent_for: f64,
    },
}

/// One hardware servo's reports.
#[derive(Debug, Clone)]
pub struct HardwareFeedback {
    mode: HoldMode,
    timeout: f64,
    travel: (f64, f64),
    last: Option<(f64, f64)>,
    prev: Option<(f64, f64)>,
    silent: bool,
    ages: Histogram,
}

impl HardwareFeedback {
    /// A servo whose reports go silent after `timeout` seconds, whose
    /// surface travels over `travel` (min, max; rad).
    pub fn new(mode: HoldMode, timeout: f64, travel: (f64, f64)) -> Self {
        Self {
            mode,
            timeout,
            travel,
            last: None,
            prev: None,
            silent: false,
            ages: Histogram::default(),
        }
    }

    /// Changes how the value between two reports is formed.
    pub fn set_mode(&mut self, mode: HoldMode) {
        self.mode = mode;
    }

    /// A report of deflection `v` (rad) at `t` (s). Returns
    /// [`FeedbackEvent::Resumed`] if the servo had gone silent.
    pub fn report(&mut self, t: f64, v: f64) -> Option<FeedbackEvent> {
        if !v.is_finite() {
            return None;
        }
        // no surface travels beyond ±60°: a report past it is a wrong unit
        // or scale in the bus map, not a deflection to fly on
        let v = v.clamp(-MAX_TRAVEL, MAX_TRAVEL);
        let resumed = self.silent.then(|| FeedbackEvent::Resumed {
            silent_for: self.last.map_or(0.0, |(t0, _)| t - t0),
        });
        // no line across a silence
        self.prev = if self.silent { None } else { self.last };
        self.silent = false;
        self.last = Some((t, v));
        resumed
    }

    /// The deflection to fly on at `t` (None before the first report),
    /// recording the age of the report in use.
    pub fn value(&mut self, t: f64) -> Option<f64> {
        let (t1, v1) = self.last?;
        let age = (t - t1).max(0.0);
        self.ages.record((age * 1e9) as i64);
        if self.silent {
            return Some(v1);
        }
        match (self.mode, self.prev) {
            (HoldMode::Extrapolate, Some((t0, v0))) if t1 > t0 => {
                let period = t1 - t0;
                let ahead = age.min(period);
                Some((v1 + (v1 - v0) / period * ahead).clamp(self.travel.0, self.travel.1))
            }
            _ => Some(v1),
        }
    }

    /// Whether the servo has just gone silent at `t` (reported once).
    pub fn check(&mut self, t: f64) -> Option<FeedbackEvent> {
        let (t1, v1) = self.last?;
        if self.silent || t - t1 <= self.timeout {
            return None;
        }
        self.silent = true;
        Some(FeedbackEvent::Silent {
            since: t1,
            held: v1,
        })
    }

    /// Whether the servo is silent now.
    pub fn is_silent(&self) -> bool {
        self.silent
    }

    /// Whether any report has arrived.
    pub fn heard(&self) -> bool {
        self.last.is_some()
    }

    /// The age of the report in use, over every step so far.
    pub fn ages(&self) -> Percentiles {
        self.ages.percentiles()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holding_keeps_the_last_report_and_records_its_age() {
        let mut f = HardwareFeedback::new(HoldMode::Hold, 0.05, (-0.5, 0.5));
        assert_eq!(f.value(0.0), None, "nothing before the first report");
        assert!(!f.heard());
        f.report(0.0, 0.1);
        f.report(0.02, 0.2);
        for k in 0..20 {
            assert_eq!(f.value(0.02 + k as f64 * 0.001), Some(0.2));
        }
        let a = f.ages();
        assert_eq!(a.n, 20);
        assert!((a.max_us - 19_000.0).abs() < 20.0, "{a:?}");
        assert!((a.p50_us - 9_000.0).abs() < 1_100.0, "{a:?}");
    }

    #[test]
    fn extrapolation_follows_the_line_for_one_period_and_stays_in_travel() {
        let mut f = HardwareFeedback::new(HoldMode::Extrapolate, 0.05, (-0.25, 0.25));
        f.report(0.0, 0.1);
        assert_eq!(f.value(0.01), Some(0.1), "one report: held");
        f.report(0.02, 0.2);
        let v = f.value(0.03).expect("value");
        assert!((v - 0.25).abs() < 1e-9, "halfway through the period: {v}");
        f.report(0.04, 0.22);
        // at most one period ahead: 0.22 + 0.02 · 1
        let v = f.value(0.07).expect("value");
        assert!((v - 0.24).abs() < 1e-9, "{v}");
        f.report(0.06, 0.24);
        assert_eq!(f.value(0.08), Some(0.25), "clamped to the travel");
    }

    #[test]
    fn a_silent_servo_is_reported_once_held_and_its_return_noticed() {
        let mut f = HardwareFeedback::new(HoldMode::Extrapolate, 0.05, (-0.5, 0.5));
        assert_eq!(f.check(1.0), None, "never heard: not silent");
        f.report(0.0, 0.0);
        f.report(0.02, 0.1);
        assert_eq!(f.check(0.06), None);
        assert_eq!(
            f.check(0.08),
            Some(FeedbackEvent::Silent {
                since: 0.02,
                held: 0.1
            })
        );
        assert_eq!(f.check(0.5), None, "once");
        assert!(f.is_silent());
        assert_eq!(f.value(0.5), Some(0.1), "held, not extrapolated");
        assert_eq!(
            f.report(0.52, 0.05),
            Some(FeedbackEvent::Resumed { silent_for: 0.5 })
        );
        assert!(!f.is_silent());
        assert_eq!(f.report(0.54, f64::NAN), None, "a NaN report is ignored");
        assert_eq!(f.value(0.53), Some(0.05), "no line across the silence");
    }
}
