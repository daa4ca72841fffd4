//! Real-time scaffolding for the controller thread: SCHED_FIFO, mlockall,
//! CPU affinity, a periodic wake-up on absolute deadlines
//! (`clock_nanosleep(TIMER_ABSTIME)` on CLOCK_MONOTONIC), and fixed-size
//! latency histograms. Nothing here allocates after set-up.

use serde::Serialize;

/// What real-time set-up obtained.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize)]
pub struct RtSetup {
    /// SCHED_FIFO obtained.
    pub sched_fifo: bool,
    /// Memory locked.
    pub mlockall: bool,
    /// Pinned to a CPU.
    pub pinned: bool,
    /// Warnings for what could not be obtained.
    pub warnings: Vec<String>,
}

/// Number of CPUs configured on this machine.
pub fn online_cpus() -> usize {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    usize::try_from(n).unwrap_or(1).max(1)
}

/// Whether `cpu` names a CPU of this machine (and fits a `cpu_set_t`).
pub fn cpu_is_valid(cpu: usize) -> bool {
    cpu < online_cpus() && cpu < libc::CPU_SETSIZE as usize
}

/// Asks for SCHED_FIFO at `priority`, locks memory, pins to `cpu`. Call
/// from the thread that will run the loop. Missing privileges give
/// warnings, not errors: the loop then runs without them.
pub fn setup_current_thread(priority: i32, cpu: Option<usize>) -> RtSetup {
    let mut r = RtSetup::default();
    // SAFETY: plain libc calls on the current thread/process with valid arguments.
    unsafe {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
            r.sched_fifo = true;
        } else {
            r.warnings.push(format!(
                "SCHED_FIFO priority {priority} refused ({}): running without real-time priority; run as root, grant CAP_SYS_NICE (setcap cap_sys_nice+ep) or raise `ulimit -r`",
                std::io::Error::last_os_error()
            ));
        }
        if libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 {
            r.mlockall = true;
        } else {
            r.warnings.push(format!(
                "mlockall refused ({}): page faults may delay the loop",
                std::io::Error::last_os_error()
            ));
        }
        if let Some(c) = cpu.filter(|c| !cpu_is_valid(*c)) {
            r.warnings.push(format!(
                "CPU {c} does not exist on this machine (0..{}): not pinned",
                online_cpus()
            ));
        }
        if let Some(c) = cpu.filter(|c| cpu_is_valid(*c)) {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(c, &mut set);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
                r.pinned = true;
            } else {
                r.warnings.push(format!(
                    "CPU affinity to core {c} refused ({})",
                    std::io::Error::last_os_error()
                ));
            }
        }
    }
    r
}

fn now_ts() -> libc::timespec {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts
}

#[allow(clippy::unnecessary_cast)] // time_t and c_long are not i64 on every target
fn ts_ns(t: &libc::timespec) -> i64 {
    t.tv_sec as i64 * 1_000_000_000 + t.tv_nsec as i64
}

/// A periodic timer on absolute deadlines.
#[derive(Debug, Clone, Copy)]
pub struct PeriodicTimer {
    next_ns: i64,
    period_ns: i64,
}

impl PeriodicTimer {
    /// First deadline one period from now.
    pub fn new(period_s: f64) -> Self {
        let period_ns = (period_s * 1e9).round().max(1.0) as i64;
        Self {
            next_ns: ts_ns(&now_ts()) + period_ns,
            period_ns,
        }
    }

    /// Sleeps until the next deadline; returns the wake-up latency (ns)
    /// and whether deadlines were missed (the schedule then skips ahead,
    /// counting one overrun per missed period).
    pub fn wait(&mut self) -> (i64, u64) {
        let t = libc::timespec {
            tv_sec: (self.next_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (self.next_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: absolute sleep on CLOCK_MONOTONIC with a valid timespec; EINTR just returns early.
        unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &t,
                std::ptr::null_mut(),
            )
        };
        let now = ts_ns(&now_ts());
        let latency = now - self.next_ns;
        self.next_ns += self.period_ns;
        let mut missed = 0;
        while self.next_ns <= now {
            self.next_ns += self.period_ns;
            missed += 1;
        }
        (latency, missed)
    }

    /// Now on CLOCK_MONOTONIC (ns).
    pub fn now_ns() -> i64 {
        ts_ns(&now_ts())
    }
}

/// A latency histogram (HdrHistogram, 3 significant digits from 1 ns to
/// 100 s), allocated once up front: recording allocates nothing, and a p99
/// beyond any fixed bucket range is still reported as measured.
#[derive(Debug, Clone)]
pub struct Histogram {
    h: hdrhistogram::Histogram<u64>,
    max_ns: i64,
}

/// Longest value the histogram resolves (ns); longer ones count as this.
const HIST_MAX_NS: u64 = 100_000_000_000;

impl Default for Histogram {
    fn default() -> Self {
        // Constant, valid bounds (1 ≤ low, high ≥ 2·low, 3 digits): this
        // cannot fail.
        #[allow(clippy::expect_used)]
        let h = hdrhistogram::Histogram::new_with_bounds(1, HIST_MAX_NS, 3)
            .expect("constant histogram bounds are valid");
        Self { h, max_ns: 0 }
    }
}

/// p50, p99 and max of a histogram (µs).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Percentiles {
    /// Samples.
    pub n: u64,
    /// Median (µs, within 0.1 %).
    pub p50_us: f64,
    /// 99th percentile (µs, within 0.1 %).
    pub p99_us: f64,
    /// Maximum (µs, exact).
    pub max_us: f64,
}

impl Histogram {
    /// Records one value (ns).
    #[inline]
    pub fn record(&mut self, ns: i64) {
        let v = u64::try_from(ns.max(1)).unwrap_or(1).min(HIST_MAX_NS);
        self.h.saturating_record(v);
        self.max_ns = self.max_ns.max(ns);
    }

    fn quantile_us(&self, q: f64) -> f64 {
        if self.h.is_empty() {
            return 0.0;
        }
        self.h.value_at_quantile(q) as f64 / 1e3
    }

    /// Summary.
    pub fn percentiles(&self) -> Percentiles {
        Percentiles {
            n: self.h.len(),
            p50_us: self.quantile_us(0.5),
            p99_us: self.quantile_us(0.99),
            max_us: self.max_ns as f64 / 1e3,
        }
    }
}

/// Loop timing statistics.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    /// Wake-up latency after each deadline.
    pub wake: Histogram,
    /// Compute time of each cycle.
    pub compute: Histogram,
    /// Missed periods.
    pub overruns: u64,
}

/// The report of [`LoopStats`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LoopReport {
    /// Wake-up latency.
    pub wake: Percentiles,
    /// Compute time.
    pub compute: Percentiles,
    /// Missed periods.
    pub overruns: u64,
}

impl LoopStats {
    /// Summary.
    pub fn report(&self) -> LoopReport {
        LoopReport {
            wake: self.wake.percentiles(),
            compute: self.compute.percentiles(),
            overruns: self.overruns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_percentiles() {
        let mut h = Histogram::default();
        for k in 0..100 {
            h.record(k * 1000); // 0..99 µs
        }
        let p = h.percentiles();
        assert_eq!(p.n, 100);
        assert!((p.p50_us - 49.0).abs() < 0.1, "{p:?}");
        assert!((p.p99_us - 98.0).abs() < 0.1, "{p:?}");
        assert_eq!(p.max_us, 99.0);
        h.record(50_000_000);
        assert_eq!(h.percentiles().max_us, 50_000.0);
    }

    /// The old 10 µs-bucket histogram ended at 10 ms and reported any p99
    /// beyond it as the maximum; the p99 of a slow loop is now measured.
    #[test]
    fn a_p99_beyond_ten_milliseconds_is_measured_not_the_maximum() {
        let mut h = Histogram::default();
        for _ in 0..980 {
            h.record(1_000_000); // 1 ms
        }
        for _ in 0..19 {
            h.record(25_000_000); // 25 ms
        }
        h.record(900_000_000); // one 0.9 s stall
        let p = h.percentiles();
        assert!((p.p99_us - 25_000.0).abs() < 30.0, "{p:?}");
        assert_eq!(p.max_us, 900_000.0);
    }
}
