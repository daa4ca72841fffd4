//! CPU starvation on the simulated clock: what a busy host does to the two
//! real-time processes, reproduced deterministically in lockstep.
//!
//! - **The gateway stalls:** its control cycles are skipped for a while
//!   (the plant flies on with the last commands); the first cycle after a
//!   stall runs with the elapsed time as its `dt`, clamped as
//!   `hil gateway` clamps it.
//! - **The plant stalls:** it neither reads nor sends frames for a while
//!   (the gateway's sensors go quiet, its commands wait in the queue), then
//!   takes the latest command, as `hil plant` does after a late wake-up.
//!   Its physics keeps the simulated clock (the real plant catches up).
//!
//! Stalls start as a Poisson process and last a uniformly drawn time, from
//! a seed of their own: the same seed stalls the same cycles.

use plant_sim::rng::Rng;

use crate::bus::port::{CanPort, RxFrame, TransportStats};

/// How often and how long each process stalls.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Starvation {
    /// Seed of the stall schedule.
    pub seed: u64,
    /// Mean time between gateway stalls (s); 0 for none.
    pub gateway_every: f64,
    /// Gateway stalls last up to this (s).
    pub gateway_max: f64,
    /// Mean time between plant stalls (s); 0 for none.
    pub plant_every: f64,
    /// Plant stalls last up to this (s).
    pub plant_max: f64,
}

impl Starvation {
    /// A host as busy as the one that failed the vcan suite (issue N: wake
    /// p99 11 ms, 1 443 overruns and 17 sensor timeouts in one mission):
    /// the gateway stalls for up to 40 ms about four times a second, the
    /// plant for up to 150 ms every 3 s.
    pub fn busy_host(seed: u64) -> Self {
        Self {
            seed,
            gateway_every: 0.25,
            gateway_max: 0.040,
            plant_every: 3.0,
            plant_max: 0.150,
        }
    }
}

/// One process's stall schedule.
#[derive(Debug, Clone)]
pub struct Stalls {
    rng: Rng,
    every: f64,
    max: f64,
    /// The next stall's start and end (s).
    next: (f64, f64),
    /// The current stall has been counted.
    begun: bool,
    /// Stalls that held the process at least once.
    pub count: u64,
}

impl Stalls {
    /// A schedule with stalls every `every` s on average, each up to `max` s.
    pub fn new(seed: u64, every: f64, max: f64) -> Self {
        let mut s = Self {
            rng: Rng::new(seed),
            every,
            max,
            next: (f64::INFINITY, f64::INFINITY),
            begun: false,
            count: 0,
        };
        s.schedule(0.0);
        s
    }

    fn schedule(&mut self, after: f64) {
        if self.every <= 0.0 || self.max <= 0.0 {
            self.next = (f64::INFINITY, f64::INFINITY);
            return;
        }
        let gap = -self.every * (1.0 - self.rng.uniform()).ln();
        let start = after + gap;
        self.next = (start, start + self.max * self.rng.uniform());
    }

    /// Whether the process is stalled at time `t` (called with increasing `t`).
    pub fn stalled(&mut self, t: f64) -> bool {
        while t >= self.next.1 {
            let end = self.next.1;
            self.schedule(end);
            self.begun = false;
        }
        if t < self.next.0 {
            return false;
        }
        if !self.begun {
            self.begun = true;
            self.count += 1;
        }
        true
    }
}

/// A port that neither receives nor sends: a stalled node's view of the
/// bus (its queued frames stay queued).
#[derive(Debug, Default)]
pub struct Deaf;

impl CanPort for Deaf {
    fn send(&mut self, _f: &dbc::Frame, _time: f64) {}
    fn recv(&mut self) -> Option<RxFrame> {
        None
    }
    fn stats(&self) -> TransportStats {
        TransportStats::default()
    }
}
