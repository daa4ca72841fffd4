//! The actuator monitor: flags a surface whose servo does not follow its
//! commands (stuck, jammed, disconnected linkage), and only that.
//!
//! A servo can only answer commands it has received, and needs time to
//! reach them. So the monitor judges a surface **only on a fresh feedback
//! sample** (one whose arrival time it has not judged before), and judges
//! that sample against **the commands the servo could be following when it
//! reported**: every command sent before the sample arrived, back to
//! `follow_time` before the previous judged sample, together with the
//! command that was in force at the start of that window. A healthy servo
//! (lag, slew limit, transport delay all shorter than `follow_time`) is
//! somewhere between those commands; its error is the distance from the
//! measured position to their range (zero inside it).
//!
//! This is what makes CPU starvation harmless. When the plant (or the bus)
//! stalls, no fresh feedback arrives and nothing is judged, however far the
//! commands move meanwhile (a failsafe, say). When feedback resumes, the
//! window reaches back over the whole gap to the last sample the monitor
//! judged, so a servo that is still on its way from the old commands to the
//! new ones is inside the range. A stuck servo stays outside it whatever the
//! timing and is flagged after `fault_time` of feedback.
//!
//! Fixed-size state (a ring of the last [`HISTORY`] commands), no
//! allocation.

/// Commands kept (one per control cycle: 1 s at 250 Hz). A feedback gap
/// longer than the ring reaches back leaves that sample unjudged.
pub const HISTORY: usize = 256;

/// The monitor's thresholds (see [`super::supervisor::SupervisorConfig`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorConfig {
    /// A healthy servo reaches a command within this time (s).
    pub follow_time: f64,
    /// Error beyond this (rad, low-passed) …
    pub threshold: f64,
    /// … for this long (s, on the feedback's arrival times) flags the surface.
    pub fault_time: f64,
    /// Time constant of the error low-pass (s).
    pub filter_tau: f64,
}

/// What the monitor has judged so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct MonitorCounts {
    /// Fresh feedback samples judged.
    pub judged: u64,
    /// Fresh samples left unjudged: no command yet covers their window
    /// (just armed, or a feedback gap longer than the command history).
    pub unjudged: u64,
}

/// The actuator monitor of the four surfaces (bus order).
#[derive(Debug, Clone)]
pub struct ActuatorMonitor {
    cfg: MonitorConfig,
    /// Send times of the commands in the ring.
    sent_at: [f64; HISTORY],
    /// The deflections commanded (rad, surface frame, after limits).
    sent: [[f64; 4]; HISTORY],
    /// Next slot to write.
    head: usize,
    /// Commands in the ring (≤ [`HISTORY`]).
    len: usize,
    /// Arrival time of the last judged feedback sample per surface.
    judged_at: [f64; 4],
    err_f: [f64; 4],
    over_since: [f64; 4],
    faulty: u8,
    counts: MonitorCounts,
}

impl ActuatorMonitor {
    /// A monitor with nothing commanded yet.
    pub fn new(cfg: MonitorConfig) -> Self {
        Self {
            cfg,
            sent_at: [f64::NEG_INFINITY; HISTORY],
            sent: [[0.0; 4]; HISTORY],
            head: 0,
            len: 0,
            judged_at: [f64::NEG_INFINITY; 4],
            err_f: [0.0; 4],
            over_since: [f64::INFINITY; 4],
            faulty: 0,
            counts: MonitorCounts::default(),
        }
    }

    /// Records the deflections sent to the servos at time `t`.
    pub fn commanded(&mut self, t: f64, deflections: &[f64; 4]) {
        self.sent_at[self.head] = t;
        self.sent[self.head] = *deflections;
        self.head = (self.head + 1) % HISTORY;
        self.len = (self.len + 1).min(HISTORY);
    }

    /// Surfaces flagged so far (bit per surface; latched).
    pub fn faulty(&self) -> u8 {
        self.faulty
    }

    /// Samples judged and left unjudged.
    pub fn counts(&self) -> MonitorCounts {
        self.counts
    }

    /// The low-passed error of each surface (rad).
    pub fn filtered_error(&self) -> [f64; 4] {
        self.err_f
    }

    /// Judges surface `i`'s feedback `measured` (rad, surface frame) that
    /// arrived at `arrived`; a sample already judged is ignored. Returns
    /// the surfaces flagged so far.
    pub fn feedback(&mut self, i: usize, arrived: f64, measured: f64) -> u8 {
        if i >= 4 || arrived <= self.judged_at[i] || !measured.is_finite() {
            return self.faulty;
        }
        let previous = self.judged_at[i];
        let from = if previous.is_finite() {
            previous
        } else {
            arrived
        } - self.cfg.follow_time;
        let Some((lo, hi)) = self.range(i, from, arrived) else {
            self.counts.unjudged += 1;
            self.judged_at[i] = arrived;
            return self.faulty;
        };
        self.counts.judged += 1;
        let e = (lo - measured).max(measured - hi).max(0.0);
        // the low-pass steps by the time between judged samples
        let step = if previous.is_finite() {
            (arrived - previous).min(self.cfg.fault_time)
        } else {
            0.0
        };
        let a = (step / (step + self.cfg.filter_tau)).clamp(0.0, 1.0);
        self.err_f[i] += a * (e - self.err_f[i]);
        if self.err_f[i] > self.cfg.threshold {
            if self.over_since[i] == f64::INFINITY {
                self.over_since[i] = arrived;
            }
            if arrived - self.over_since[i] >= self.cfg.fault_time {
                self.faulty |= 1 << i;
            }
        } else {
            self.over_since[i] = f64::INFINITY;
        }
        self.judged_at[i] = arrived;
        self.faulty
    }

    /// The range of surface `i`'s commands sent before `before` and not
    /// before `from`, with the one in force at `from`; `None` if the ring
    /// does not reach back to `from`.
    fn range(&self, i: usize, from: f64, before: f64) -> Option<(f64, f64)> {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 1..=self.len {
            let slot = (self.head + HISTORY - k) % HISTORY;
            let t = self.sent_at[slot];
            if t >= before {
                continue; // sent after the sample: the servo had not seen it
            }
            let c = self.sent[slot][i];
            lo = lo.min(c);
            hi = hi.max(c);
            if t < from {
                return Some((lo, hi)); // the command in force at `from`
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CFG: MonitorConfig = MonitorConfig {
        follow_time: 0.15,
        threshold: 0.0698, // 4°
        fault_time: 0.4,
        filter_tau: 0.1,
    };

    /// A first-order servo (τ = 20 ms) on a 250 Hz command, 50 Hz feedback.
    struct Bench {
        m: ActuatorMonitor,
        pos: f64,
        t: f64,
    }

    impl Bench {
        fn new() -> Self {
            Self {
                m: ActuatorMonitor::new(CFG),
                pos: 0.0,
                t: 0.0,
            }
        }

        /// One 4 ms cycle: the servo moves toward `servo_cmd` (what it
        /// received), the gateway sends `cmd`, feedback every 5th cycle
        /// unless `silent`.
        fn cycle(&mut self, k: u64, cmd: f64, servo_cmd: f64, silent: bool) -> u8 {
            self.t += 0.004;
            self.pos += (servo_cmd - self.pos) * (0.004 / 0.02f64).min(1.0);
            let f = if k.is_multiple_of(5) && !silent {
                self.m.feedback(0, self.t, self.pos)
            } else {
                self.m.faulty()
            };
            self.m.commanded(self.t, &[cmd, 0.0, 0.0, 0.0]);
            f
        }
    }

    #[test]
    fn a_servo_that_tracks_is_never_flagged() {
        let mut b = Bench::new();
        for k in 0..2000 {
            let c = 0.3 * ((k as f64) * 0.02).sin();
            assert_eq!(b.cycle(k, c, c, false), 0, "cycle {k}");
        }
        assert!(b.m.counts().judged > 300);
    }

    #[test]
    fn a_stall_with_a_large_command_step_is_not_a_fault() {
        // The plant stalls for 300 ms (no feedback, the servo receives
        // nothing) while the gateway steps its command by 20° (failsafe);
        // then the servo gets the new command and slews to it.
        let mut b = Bench::new();
        let mut servo_cmd = 0.0;
        for k in 0..3000 {
            let stalled = (500..575).contains(&(k % 1000));
            let cmd = if (500..900).contains(&(k % 1000)) {
                0.35
            } else {
                0.0
            };
            if !stalled {
                servo_cmd = cmd;
            }
            assert_eq!(b.cycle(k, cmd, servo_cmd, stalled), 0, "cycle {k}");
        }
    }

    #[test]
    fn a_stuck_servo_is_flagged_within_a_second() {
        let mut b = Bench::new();
        let mut flagged = None;
        for k in 0..1000u64 {
            let c = 0.05 * ((k as f64) * 0.05).sin() - 0.15;
            // stuck at +10° from cycle 250 (t = 1 s)
            let stuck = k >= 250;
            if stuck {
                b.pos = 10f64.to_radians();
            }
            let servo = if stuck { b.pos } else { c };
            if b.cycle(k, c, servo, false) & 1 != 0 && flagged.is_none() {
                flagged = Some(b.t - 1.0);
            }
        }
        let f = flagged.expect("stuck servo flagged");
        assert!(f < 1.0, "flagged after {f} s");
    }

    #[test]
    fn a_sample_is_judged_once_and_a_gap_beyond_the_history_is_not_judged() {
        let mut m = ActuatorMonitor::new(CFG);
        for k in 0..10 {
            m.commanded(k as f64 * 0.004, &[0.0; 4]);
        }
        m.feedback(0, 0.02, 0.0);
        m.feedback(0, 0.02, 1.0); // same arrival: ignored
        assert_eq!(
            m.counts(),
            MonitorCounts {
                judged: 0,
                unjudged: 1
            }
        );
        for k in 10..(10 + HISTORY as u64 + 5) {
            m.commanded(k as f64 * 0.004, &[0.0; 4]);
        }
        // the last judged sample is older than the ring reaches
        m.feedback(0, 0.004 * (10 + HISTORY) as f64, 1.0);
        assert_eq!(m.counts().judged, 0);
        m.feedback(0, 0.004 * (12 + HISTORY) as f64, 0.0);
        assert_eq!(m.counts().judged, 1);
        assert_eq!(m.faulty(), 0);
    }
}
