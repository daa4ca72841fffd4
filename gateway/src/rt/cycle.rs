//! The real-time loops of the bench. `hil gateway`, `hil plant` and `hil
//! latency` all run their cycles through [`run`]: it sleeps to absolute
//! deadlines, measures wake-up latency and compute time, counts overruns
//! and honours the stop flag, and the caller's cycle body does the work.
//! `hil gateway --trigger sensors` runs [`run_triggered`] instead: a
//! cycle starts when the body's trigger (the period's IMU and attitude
//! frames) has arrived, with an absolute deadline as the watchdog.
//! Nothing here allocates, locks or logs.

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
    /// What started this cycle.
    pub woke: Woke,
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

/// What started a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Woke {
    /// The periodic timer ([`run`]).
    Timer,
    /// The trigger arrived ([`run_triggered`]).
    Trigger,
    /// No trigger by the watchdog's deadline ([`run_triggered`]): the
    /// cycle runs on time with the data it has.
    Watchdog,
}

/// A cycle body whose cycles are started by an event ([`run_triggered`]).
pub trait TriggeredBody {
    /// What the body breaks out with.
    type Out;
    /// Waits (receiving as it goes) until the trigger has arrived, then
    /// returns its arrival on CLOCK_MONOTONIC (ns); or returns `None` once
    /// `deadline_ns` has passed without it.
    fn wait_trigger(&mut self, deadline_ns: i64) -> Option<i64>;
    /// One cycle.
    fn cycle(&mut self, tick: &mut Tick) -> ControlFlow<Self::Out>;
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
    let mut last_start = None;
    loop {
        let (latency, missed) = timer.wait();
        let start = now_ns();
        stats.wake.record(latency);
        stats.overruns += missed;
        let end = one_cycle(
            &mut stats,
            &mut last_start,
            start,
            t0,
            missed,
            Woke::Timer,
            &mut body,
        );
        if let Some(end) = end.or_else(|| stopped(stop)) {
            return (stats, end);
        }
    }
}

/// The watchdog's margin past one period after the last trigger, as a
/// fraction of the period: a trigger that is late by less than this still
/// starts its cycle, and a lost one costs at most 1.5 periods.
pub const WATCHDOG_MARGIN: f64 = 0.5;

/// Runs `body` once per trigger until it breaks or `stop` is set. Each
/// cycle starts when [`TriggeredBody::wait_trigger`] reports the trigger;
/// if none has come 1.5 periods after the last one (the watchdog's
/// absolute deadline), the cycle runs on time without it (counted in
/// [`LoopStats::watchdog`]) and the watchdog keeps the period from there
/// until the trigger returns. The wake-up latency recorded is the time
/// from the trigger's arrival (or the watchdog's deadline) to the cycle's
/// start.
pub fn run_triggered<B: TriggeredBody>(
    period_s: f64,
    stop: &AtomicBool,
    body: &mut B,
) -> (LoopStats, LoopEnd<B::Out>) {
    let period_ns = (period_s * 1e9).round().max(1.0) as i64;
    let margin_ns = (period_ns as f64 * WATCHDOG_MARGIN) as i64;
    let mut stats = LoopStats::default();
    let t0 = monotonic();
    let mut deadline = now_ns() + period_ns + margin_ns;
    let mut last_start = None;
    loop {
        let trigger = body.wait_trigger(deadline);
        let start = now_ns();
        let (woke, missed) = match trigger {
            Some(arrival) => {
                stats.wake.record(start - arrival);
                deadline = arrival.max(start - period_ns) + period_ns + margin_ns;
                (Woke::Trigger, 0)
            }
            None => {
                stats.wake.record(start - deadline);
                stats.watchdog += 1;
                // a late wake-up skips (and counts) the deadlines it missed
                deadline += period_ns;
                let mut missed = 0;
                while deadline <= start {
                    deadline += period_ns;
                    missed += 1;
                }
                (Woke::Watchdog, missed)
            }
        };
        stats.overruns += missed;
        if last_start.is_some_and(|l| start - l < period_ns / 2) {
            stats.early += 1;
        }
        let end = one_cycle(
            &mut stats,
            &mut last_start,
            start,
            t0,
            missed,
            woke,
            &mut |t: &mut Tick| body.cycle(t),
        );
        if let Some(end) = end.or_else(|| stopped(stop)) {
            return (stats, end);
        }
    }
}

/// Runs one cycle that started at `start` (ns) and records its compute
/// time and its interval since the previous one.
fn one_cycle<R>(
    stats: &mut LoopStats,
    last_start: &mut Option<i64>,
    start: i64,
    t0: f64,
    missed: u64,
    woke: Woke,
    body: &mut impl FnMut(&mut Tick) -> ControlFlow<R>,
) -> Option<LoopEnd<R>> {
    if let Some(l) = last_start.replace(start) {
        stats.interval.record(start - l);
    }
    let now = start as f64 * 1e-9;
    let mut tick = Tick {
        now,
        elapsed: now - t0,
        missed,
        overruns: stats.overruns,
        woke,
        compute_end_ns: None,
    };
    let flow = body(&mut tick);
    stats
        .compute
        .record(tick.compute_end_ns.unwrap_or_else(now_ns) - start);
    match flow {
        ControlFlow::Break(r) => Some(LoopEnd::Done(r)),
        ControlFlow::Continue(()) => None,
    }
}

fn stopped<R>(stop: &AtomicBool) -> Option<LoopEnd<R>> {
    stop.load(Ordering::Relaxed).then_some(LoopEnd::Stopped)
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

    /// A trigger every `every` waits, arriving at the moment it is asked
    /// for; the cycles it starts, and those the watchdog starts.
    struct Every {
        every: u32,
        waits: u32,
        cycles: Vec<Woke>,
        n: usize,
    }

    impl Every {
        fn new(every: u32, n: usize) -> Self {
            Self {
                every,
                waits: 0,
                cycles: Vec::new(),
                n,
            }
        }
    }

    impl TriggeredBody for Every {
        type Out = ();
        fn wait_trigger(&mut self, deadline_ns: i64) -> Option<i64> {
            self.waits += 1;
            if self.every > 0 && self.waits.is_multiple_of(self.every) {
                return Some(now_ns());
            }
            // no trigger: sleep to the watchdog's deadline
            crate::rt::clock::sleep_until(deadline_ns);
            None
        }
        fn cycle(&mut self, t: &mut Tick) -> ControlFlow<()> {
            self.cycles.push(t.woke);
            if self.cycles.len() == self.n {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        }
    }

    #[test]
    fn a_trigger_starts_each_cycle_and_the_watchdog_one_without_it() {
        let stop = AtomicBool::new(false);
        let mut b = Every::new(1, 5);
        let (stats, end) = run_triggered(0.002, &stop, &mut b);
        assert_eq!(end, LoopEnd::Done(()));
        assert_eq!(b.cycles, vec![Woke::Trigger; 5]);
        assert_eq!(stats.watchdog, 0);
        assert_eq!(stats.interval.percentiles().n, 4);
        // a trigger on every other wait: the watchdog runs the others
        let mut b = Every::new(2, 6);
        let (stats, _) = run_triggered(0.002, &stop, &mut b);
        assert_eq!(
            b.cycles,
            [Woke::Watchdog, Woke::Trigger].repeat(3),
            "watchdog, then trigger, alternately"
        );
        assert_eq!(stats.watchdog, 3);
        // the watchdog waited 1.5 periods after a trigger: 3 ms
        let p = stats.interval.percentiles();
        assert!(p.max_us >= 2_900.0, "{p:?}");
    }
}
