//! CLOCK_MONOTONIC, the one clock of the real-time processes (received
//! frames are stamped with it too), and the periodic timer that sleeps to
//! absolute deadlines on it (`clock_nanosleep(TIMER_ABSTIME)`).

use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

/// Now on CLOCK_MONOTONIC (ns).
#[allow(clippy::useless_conversion)] // time_t and c_long are not i64 on every target
pub fn now_ns() -> i64 {
    // CLOCK_MONOTONIC always exists on Linux; should the call ever fail,
    // time stands still rather than the process panicking.
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        i64::from(t.tv_sec()) * 1_000_000_000 + i64::from(t.tv_nsec())
    })
}

/// Now on CLOCK_MONOTONIC (s).
pub fn monotonic() -> f64 {
    now_ns() as f64 * 1e-9
}

/// Sleeps until `deadline_ns` on CLOCK_MONOTONIC (at once if it has
/// passed; an interrupted sleep returns early).
pub fn sleep_until(deadline_ns: i64) {
    let deadline = TimeSpec::new(deadline_ns / 1_000_000_000, deadline_ns % 1_000_000_000);
    let _ = clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &deadline,
    );
}

/// A periodic timer on absolute deadlines: a late wake-up does not shift
/// the schedule, and missed periods are skipped and counted.
#[derive(Debug, Clone, Copy)]
pub struct PeriodicTimer {
    next_ns: i64,
    period_ns: i64,
}

impl PeriodicTimer {
    /// A timer of `period_s` seconds whose first deadline is one period
    /// from now.
    pub fn new(period_s: f64) -> Self {
        let period_ns = (period_s * 1e9).round().max(1.0) as i64;
        Self {
            next_ns: now_ns() + period_ns,
            period_ns,
        }
    }

    /// Sleeps until the next deadline; returns the wake-up latency (ns)
    /// and how many deadlines were missed (the schedule then skips ahead,
    /// counting one overrun per missed period).
    pub fn wait(&mut self) -> (i64, u64) {
        // An interrupted sleep (EINTR) returns early; the latency and the
        // schedule below are computed from the clock, so it is harmless.
        sleep_until(self.next_ns);
        let now = now_ns();
        let latency = now - self.next_ns;
        self.next_ns += self.period_ns;
        let mut missed = 0;
        while self.next_ns <= now {
            self.next_ns += self.period_ns;
            missed += 1;
        }
        (latency, missed)
    }
}

/// The wall clock as µs since 1970 (0 if the clock is before it): for
/// log timestamps only, never for scheduling.
pub fn utc_now_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_is_monotonic_and_the_timer_keeps_its_schedule() {
        let a = now_ns();
        let mut t = PeriodicTimer::new(0.001);
        let (lat, _) = t.wait();
        assert!(now_ns() >= a + 1_000_000, "slept at least one period");
        assert!(lat >= 0, "woke after the deadline: {lat}");
    }
}
