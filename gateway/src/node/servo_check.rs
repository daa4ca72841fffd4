//! The pre-arm servo check of a HIL bench: when arming is requested, each
//! surface in turn is commanded [`AMPLITUDE`] one way and then the other
//! ([`HALF`] each, longer for a servo still moving then: until two
//! reports in a row agree within [`SETTLED_STEP`], at most [`MAX_HALF`]),
//! and its feedback, as the profile's calibration reads it, must follow: the measured swing over the commanded swing is the
//! servo loop's gain, which a correctly calibrated servo holds near 1. A
//! gain near −1 is a feedback read with the wrong sign, one far from 1 a
//! wrong ratio or feedback scale, none a servo that does not move (not
//! powered, or the commands of another). On a HIL bench the plant flies on
//! that feedback, so each of these would fly a different aircraft from the
//! one the autopilot commands: arming is refused and the surface named.
//!
//! What it cannot see is a linkage that turns the surface the wrong way
//! while the servo's own feedback follows: no sensor on the bus measures
//! the surface. That is the actuator test's, with a person watching
//! (README, the bench checklist).
//!
//! Fixed-size state; one call per control cycle; no allocation.

use serde::Serialize;

use dbc::Surface;

/// The deflection each surface is commanded each way (rad): 5°.
pub const AMPLITUDE: f64 = 0.087_266_462_599_716_48;
/// How long each half (one way) lasts at least (s).
pub const HALF: f64 = 0.3;
/// How long a half waits at most for a slow servo to settle (s).
pub const MAX_HALF: f64 = 1.0;
/// Two reports in a row this close (rad, 0.2°) are a settled servo …
pub const SETTLED_STEP: f64 = 0.003_490_658_503_988_659;
/// … once it has moved this far (rad, 1°) from where the half began.
pub const MOVED: f64 = 0.017_453_292_519_943_295;
/// Gains inside this range pass.
pub const GAIN_OK: (f64, f64) = (0.7, 1.4);

/// The check's progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CheckPhase {
    /// Not run (or not needed).
    #[default]
    Idle,
    /// Running: the surface being moved (bus order).
    Running(u8),
    /// Every servo followed.
    Passed,
    /// At least one did not.
    Failed,
}

/// One servo's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Not judged yet.
    Pending,
    /// It followed (gain in [`GAIN_OK`]).
    Follows,
    /// It moved the other way: the feedback's sign is wrong.
    Reversed,
    /// It moved by the wrong amount: a ratio or feedback scale is wrong.
    WrongScale,
    /// It did not move (or sent no feedback while commanded).
    NoMotion,
}

/// What the check found, for the operator and the logs (gains in
/// thousandths, so the state stays `Eq`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct CheckReport {
    /// Progress.
    pub phase: CheckPhase,
    /// Each surface's verdict.
    pub verdicts: [Verdict; 4],
    /// Each surface's measured swing over its commanded swing (‰).
    pub gain_permille: [i16; 4],
}

impl Default for CheckReport {
    fn default() -> Self {
        Self {
            phase: CheckPhase::Idle,
            verdicts: [Verdict::Pending; 4],
            gain_permille: [0; 4],
        }
    }
}

impl CheckReport {
    /// The verdicts in words: every surface's gain, and what a failed one
    /// means for the profile.
    pub fn describe(&self) -> String {
        let mut out = Vec::new();
        for s in Surface::ALL {
            let i = s.index();
            let g = f64::from(self.gain_permille[i]) / 1000.0;
            let name = s.name();
            out.push(match self.verdicts[i] {
                Verdict::Follows | Verdict::Pending => format!("{name} ×{g:.2}"),
                Verdict::Reversed => format!(
                    "{name} moves the wrong way (×{g:.2}): the feedback's sign is reversed (feedback_direction in [surfaces.{name}])"
                ),
                Verdict::WrongScale => format!(
                    "{name} moves ×{g:.2} of the command: its ratio or feedback scale is wrong ([surfaces.{name}])"
                ),
                Verdict::NoMotion => format!(
                    "{name} does not move (×{g:.2}): not powered, or its command or feedback ID belongs to another servo"
                ),
            });
        }
        out.join("; ")
    }
}

/// The check's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoCheck {
    report: CheckReport,
    /// When the running half began (s).
    started: f64,
    /// The running half: surface × 2 + (0: up, 1: down).
    half: usize,
    /// Per half of the running surface: where it settled (the mean of its
    /// last two reports) and how many reports came.
    sums: [(f64, u32); 2],
    /// The running half's last report (rad), NaN before one, and its
    /// first.
    last: f64,
    from: f64,
    /// The arrival of the last sample taken, per surface.
    seen: [f64; 4],
}

impl ServoCheck {
    /// Starts the check at `now`.
    pub fn start(&mut self, now: f64) {
        *self = Self {
            report: CheckReport {
                phase: CheckPhase::Running(0),
                ..CheckReport::default()
            },
            started: now,
            seen: [f64::NEG_INFINITY; 4],
            last: f64::NAN,
            from: f64::NAN,
            ..Self::default()
        };
    }

    /// Whether it is running.
    pub fn running(&self) -> bool {
        matches!(self.report.phase, CheckPhase::Running(_))
    }

    /// The longest it takes (s): every half waiting for a slow servo.
    pub const MAX_TIME: f64 = 8.0 * MAX_HALF;

    /// What it found so far.
    pub fn report(&self) -> &CheckReport {
        &self.report
    }

    /// Forgets a verdict (a new arming request runs it again).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The deflections to command now (rad, bus order): the moving
    /// surface's, the others at neutral; `None` when not running.
    pub fn deflections(&self) -> Option<[f64; 4]> {
        if !self.running() {
            return None;
        }
        let mut d = [0.0; 4];
        d[self.half / 2] = if self.half.is_multiple_of(2) {
            AMPLITUDE
        } else {
            -AMPLITUDE
        };
        Some(d)
    }

    /// One cycle at `now`: each surface's measured deflection (rad, after
    /// calibration) and its arrival time. Returns the phase.
    pub fn update(&mut self, now: f64, measured: &[f64; 4], arrived: &[f64; 4]) -> CheckPhase {
        if !self.running() {
            return self.report.phase;
        }
        let s = self.half / 2;
        let into = now - self.started;
        let mut settled = false;
        if arrived[s] > self.seen[s] && measured[s].is_finite() {
            self.seen[s] = arrived[s];
            let m = measured[s];
            if self.from.is_nan() {
                self.from = m;
            }
            settled = (m - self.last).abs() < SETTLED_STEP && (m - self.from).abs() > MOVED;
            let at = if self.last.is_finite() {
                (m + self.last) / 2.0
            } else {
                m
            };
            let h = &mut self.sums[self.half % 2];
            *h = (at, h.1 + 1);
            self.last = m;
        }
        if into < HALF || (!settled && into < MAX_HALF) {
            return self.report.phase;
        }
        // the half is over
        self.half += 1;
        self.started = now;
        self.last = f64::NAN;
        self.from = f64::NAN;
        if self.half.is_multiple_of(2) {
            self.judge(s);
            self.sums = [(0.0, 0); 2];
        }
        self.report.phase = if self.half == 8 {
            if self.report.verdicts.iter().all(|v| *v == Verdict::Follows) {
                CheckPhase::Passed
            } else {
                CheckPhase::Failed
            }
        } else {
            CheckPhase::Running((self.half / 2) as u8)
        };
        self.report.phase
    }

    fn judge(&mut self, s: usize) {
        let [(up, nu), (down, nd)] = self.sums;
        let (verdict, gain) = if nu == 0 || nd == 0 {
            (Verdict::NoMotion, 0.0)
        } else {
            let g = (up - down) / (2.0 * AMPLITUDE);
            let v = if (GAIN_OK.0..=GAIN_OK.1).contains(&g) {
                Verdict::Follows
            } else if g.abs() < 0.3 {
                Verdict::NoMotion
            } else if g <= -0.5 {
                Verdict::Reversed
            } else {
                Verdict::WrongScale
            };
            (v, g)
        };
        self.report.verdicts[s] = verdict;
        self.report.gain_permille[s] = (gain * 1000.0).round().clamp(-32_000.0, 32_000.0) as i16;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs the check against servos whose feedback is `gain` × the
    /// command after a first-order lag, reported at 50 Hz.
    fn run(gains: [f64; 4]) -> CheckReport {
        let mut c = ServoCheck::default();
        c.start(0.0);
        let (mut pos, mut arrived) = ([0.0; 4], [f64::NEG_INFINITY; 4]);
        let mut shaft = [0.0; 4];
        let dt = 0.004;
        for k in 1..2000 {
            let t = k as f64 * dt;
            if let Some(d) = c.deflections() {
                for i in 0..4 {
                    shaft[i] += (d[i] - shaft[i]) * 0.2;
                }
            }
            if k % 5 == 0 {
                for i in 0..4 {
                    pos[i] = gains[i] * shaft[i];
                    arrived[i] = t;
                }
            }
            if matches!(
                c.update(t, &pos, &arrived),
                CheckPhase::Passed | CheckPhase::Failed
            ) {
                break;
            }
        }
        *c.report()
    }

    #[test]
    fn servos_that_follow_pass_and_each_miscalibration_is_named() {
        let ok = run([1.0, 1.0, 1.0, 1.0]);
        assert_eq!(ok.phase, CheckPhase::Passed, "{ok:?}");
        assert!(
            ok.gain_permille.iter().all(|g| (950..=1010).contains(g)),
            "{ok:?}"
        );
        let bad = run([1.0, -1.0, 0.5, 0.0]);
        assert_eq!(bad.phase, CheckPhase::Failed);
        assert_eq!(
            bad.verdicts,
            [
                Verdict::Follows,
                Verdict::Reversed,
                Verdict::WrongScale,
                Verdict::NoMotion
            ]
        );
        let words = bad.describe();
        assert!(
            words.contains("right_aileron moves the wrong way"),
            "{words}"
        );
        assert!(words.contains("elevator moves ×0.50"), "{words}");
        assert!(words.contains("rudder does not move"), "{words}");
    }

    #[test]
    fn a_slow_servo_is_waited_for_and_a_lagging_one_still_judged() {
        // a servo 0.45 s late (Python on an emulated CPU): each half waits
        // until its reports agree, and it passes
        let mut c = ServoCheck::default();
        c.start(0.0);
        let mut cmds: Vec<(f64, [f64; 4])> = Vec::new();
        let (mut pos, mut arrived) = ([0.0; 4], [f64::NEG_INFINITY; 4]);
        let mut t = 0.0;
        while t < ServoCheck::MAX_TIME + 1.0 {
            t += 0.004;
            cmds.push((t, c.deflections().unwrap_or([0.0; 4])));
            if (t * 1000.0).round() as i64 % 40 == 0 {
                // the command of 0.45 s ago
                let late = cmds.iter().rev().find(|(ct, _)| *ct <= t - 0.45);
                pos = late.map_or([0.0; 4], |(_, d)| *d);
                arrived = [t; 4];
            }
            if matches!(
                c.update(t, &pos, &arrived),
                CheckPhase::Passed | CheckPhase::Failed
            ) {
                break;
            }
        }
        assert_eq!(c.report().phase, CheckPhase::Passed, "{:?}", c.report());
        assert!(t < ServoCheck::MAX_TIME, "{t}");
    }

    #[test]
    fn it_moves_one_surface_at_a_time_both_ways_then_stops() {
        let mut c = ServoCheck::default();
        assert_eq!(c.deflections(), None, "idle");
        c.start(1.0);
        assert_eq!(c.deflections(), Some([AMPLITUDE, 0.0, 0.0, 0.0]));
        c.update(1.0 + HALF, &[0.0; 4], &[0.0; 4]);
        assert_eq!(c.deflections(), Some([AMPLITUDE, 0.0, 0.0, 0.0]), "waits");
        c.update(1.0 + MAX_HALF, &[0.0; 4], &[0.0; 4]);
        assert_eq!(c.deflections(), Some([-AMPLITUDE, 0.0, 0.0, 0.0]));
        c.update(1.0 + 2.0 * MAX_HALF, &[0.0; 4], &[0.0; 4]);
        assert_eq!(c.report().phase, CheckPhase::Running(1));
        assert_eq!(c.report().verdicts[0], Verdict::NoMotion, "no feedback");
        assert_eq!(c.deflections(), Some([0.0, AMPLITUDE, 0.0, 0.0]));
    }
}
