//! The one periodic real-time loop of the bench. `hil gateway`, `hil
//! plant` and `hil latency` all run their cycles through [`run`]: it
//! sleeps to absolute deadlines, measures wake-up latency and compute
//! time, counts overruns and honours the stop flag, and the caller's
//! cycle body does the work. Nothing here allocates, locks or logs.

use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};

use super::clock::{PeriodicTimer, monotonic, now_ns};
use super::histogram::LoopStats;

/// What one cycle knows of the schedule.
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    /// CLOCK_MONOTONIC at the wake-up (s).
    pub now: f64,
    /// Seconds since the loop started.
    pub elapsed: f64,
    /// Periods missed just before this cycle (0 when on time).
    pub missed: u64,
    /// Periods missed since the loop started.
    pub overruns: u64,
    /// Where the cycle's compute time ends (ns), if the body marked it
    /// (see [`Tick::end_compute`]); otherwise at the end of the body.
    compute_end_ns: Option<i64>,
}

impl Tick {
    /// Ends the measured compute time here: work after this call (for
    /// example `hil latency`'s plant ticks, which stand in for the
    /// bus) is not counted.
    pub fn end_compute(&mut self) {
        self.compute_end_ns = Some(now_ns());
    }
}

/// How the loop ended.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopEnd<R> {
    /// The cycle body broke out with this value.
    Done(R),
    /// The stop flag was set.
    Stopped,
}

/// Runs `body` every `period_s` seconds on absolute deadlines until it
/// breaks or `stop` is set (checked after each cycle). Returns the loop's
/// timing statistics and how it ended.
pub fn run<R>(
    period_s: f64,
    stop: &AtomicBool,
    mut body: impl FnMut(&mut Tick) -> ControlFlow<R>,
) -> (LoopStats, LoopEnd<R>) {
    let mut timer = PeriodicTimer::new(period_s);
    let mut stats = LoopStats::default();
    let t0 = monotonic();
    loop {
        let (latency, missed) = timer.wait();
        let start = now_ns();
        stats.wake.record(latency);
        stats.overruns += missed;
        let now = start as f64 * 1e-9;
        let mut tick = Tick {
            now,
            elapsed: now - t0,
            missed,
            overruns: stats.overruns,
            compute_end_ns: None,
        };
        let flow = body(&mut tick);
        stats
            .compute
            .record(tick.compute_end_ns.unwrap_or_else(now_ns) - start);
        if let ControlFlow::Break(r) = flow {
            return (stats, LoopEnd::Done(r));
        }
        if stop.load(Ordering::Relaxed) {
            return (stats, LoopEnd::Stopped);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_body_breaks_out_and_every_cycle_is_measured() {
        let stop = AtomicBool::new(false);
        let mut n = 0;
        let (stats, end) = run(0.001, &stop, |t| {
            n += 1;
            assert!(t.elapsed >= 0.0);
            if n == 5 {
                ControlFlow::Break(n)
            } else {
                ControlFlow::Continue(())
            }
        });
        assert_eq!(end, LoopEnd::Done(5));
        assert_eq!(stats.wake.percentiles().n, 5);
        assert_eq!(stats.compute.percentiles().n, 5);
    }

    #[test]
    fn the_stop_flag_ends_the_loop_after_the_cycle() {
        let stop = AtomicBool::new(false);
        let mut n = 0;
        let (_, end) = run(0.001, &stop, |_| -> ControlFlow<()> {
            n += 1;
            stop.store(true, Ordering::Relaxed);
            ControlFlow::Continue(())
        });
        assert_eq!(end, LoopEnd::Stopped);
        assert_eq!(n, 1);
    }
}
