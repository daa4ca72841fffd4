//! A hardware servo's measured deflection, as the plant of a HIL bench
//! flies on it. The servo reports at its own rate (50 Hz is typical),
//! the physics steps at 1 kHz: between two reports the plant holds the
//! last one ([`HoldMode::Hold`]) or extends the line through the last two
//! ([`HoldMode::Extrapolate`], at most one report period ahead, never past
//! the surface's travel). The age of the report in use is recorded at every
//! step. A servo silent for longer than its timeout is held where it was
//! last seen and reported once; its next report ends that. A servo never
//! heard from at all is reported once [`NEVER_HEARD_GRACE`] past its
//! timeout (the surface sits at neutral meanwhile): a wrong feedback ID in
//! the bus map, or a servo not powered, is said, not flown on silently.
//!
//! Why hold by default: a report is a noisy, quantised sample of a surface
//! that has already moved on by the report's latency; extrapolating from
//! two such samples doubles their noise for the sake of half a period
//! (10 ms at 50 Hz) that the servo's own lag dwarfs. The lockstep tests
//! fly both and measure the difference in J.

use crate::rt::histogram::{Histogram, Percentiles};

/// The most any surface deflects (rad): ±60°.
pub const MAX_TRAVEL: f64 = std::f64::consts::FRAC_PI_3;

/// How long past its timeout a servo may take to send its first report
/// (s): `hil servos` or the real servos may start after the plant.
pub const NEVER_HEARD_GRACE: f64 = 2.0;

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
    /// No report at all since the first check at `since` (s), for
    /// longer than the timeout and [`NEVER_HEARD_GRACE`].
    NeverHeard {
        /// The first check (s).
        since: f64,
    },
    /// Reports again after `silent_for` seconds (after a silence, or its
    /// first report after [`FeedbackEvent::NeverHeard`]).
    Resumed {
        /// How long it was silent (s).
        silent_for: f64,
        /// This is its first report.
        first: bool,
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
    /// The first check's time, until the first report.
    waiting_since: Option<f64>,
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
            waiting_since: None,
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
            silent_for: self
                .last
                .map(|(t0, _)| t0)
                .or(self.waiting_since)
                .map_or(0.0, |t0| t - t0),
            first: self.last.is_none(),
        });
        self.waiting_since = None;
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

    /// Whether the servo has just gone silent at `t`, or is still not
    /// heard from past its grace (reported once).
    pub fn check(&mut self, t: f64) -> Option<FeedbackEvent> {
        let Some((t1, v1)) = self.last else {
            let since = *self.waiting_since.get_or_insert(t);
            if self.silent || t - since <= self.timeout + NEVER_HEARD_GRACE {
                return None;
            }
            self.silent = true;
            return Some(FeedbackEvent::NeverHeard { since });
        };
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
            Some(FeedbackEvent::Resumed {
                silent_for: 0.5,
                first: false
            })
        );
        assert!(!f.is_silent());
        assert_eq!(f.report(0.54, f64::NAN), None, "a NaN report is ignored");
        assert_eq!(f.value(0.53), Some(0.05), "no line across the silence");
    }

    #[test]
    fn a_servo_never_heard_from_is_reported_after_its_grace_and_its_first_report_noticed() {
        let mut f = HardwareFeedback::new(HoldMode::Hold, 0.2, (-0.5, 0.5));
        assert_eq!(f.check(1.0), None, "the first check starts the wait");
        assert_eq!(f.check(1.0 + 0.2 + NEVER_HEARD_GRACE - 0.01), None);
        assert_eq!(
            f.check(1.0 + 0.2 + NEVER_HEARD_GRACE + 0.01),
            Some(FeedbackEvent::NeverHeard { since: 1.0 })
        );
        assert!(f.is_silent());
        assert_eq!(f.check(10.0), None, "once");
        assert_eq!(f.value(10.0), None, "nothing to fly on: neutral");
        assert_eq!(
            f.report(11.0, 0.1),
            Some(FeedbackEvent::Resumed {
                silent_for: 10.0,
                first: true
            })
        );
        assert!(!f.is_silent());
        // a servo that answers in time is never reported
        let mut g = HardwareFeedback::new(HoldMode::Hold, 0.2, (-0.5, 0.5));
        assert_eq!(g.check(0.0), None);
        assert_eq!(g.report(1.5, 0.0), None);
        assert_eq!(g.check(1.6), None);
    }
}
