//! Latency histograms and the loop statistics built on them, allocated
//! once up front: recording allocates nothing.

use serde::Serialize;

/// A latency histogram (HdrHistogram, 3 significant digits from 1 ns to
/// 100 s), allocated once up front: recording allocates nothing, and a p99
/// beyond any fixed bucket range is still reported as measured.
#[derive(Debug, Clone)]
pub struct Histogram {
    h: hdrhistogram::Histogram<u64>,
    min_ns: i64,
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
        Self {
            h,
            min_ns: i64::MAX,
            max_ns: 0,
        }
    }
}

/// Minimum, p50, p99 and max of a histogram (µs).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Percentiles {
    /// Number of values recorded.
    pub n: u64,
    /// Minimum (µs, exact; 0 when nothing was recorded).
    pub min_us: f64,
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
        self.min_ns = self.min_ns.min(ns);
        self.max_ns = self.max_ns.max(ns);
    }

    fn quantile_us(&self, q: f64) -> f64 {
        if self.h.is_empty() {
            return 0.0;
        }
        self.h.value_at_quantile(q) as f64 / 1e3
    }

    /// p50, p99 and maximum of what was recorded.
    pub fn percentiles(&self) -> Percentiles {
        // A quantile is its bucket's upper edge, which can pass the exact
        // maximum by the histogram's resolution: capped at the maximum.
        let max_us = self.max_ns as f64 / 1e3;
        Percentiles {
            n: self.h.len(),
            min_us: if self.h.is_empty() {
                0.0
            } else {
                self.min_ns as f64 / 1e3
            },
            p50_us: self.quantile_us(0.5).min(max_us),
            p99_us: self.quantile_us(0.99).min(max_us),
            max_us,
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
    /// Time from each cycle's start to the next one's (its jitter is the
    /// spread about the period).
    pub interval: Histogram,
    /// Missed periods.
    pub overruns: u64,
    /// Triggered loops: cycles the watchdog started (no trigger in time).
    pub watchdog: u64,
    /// Triggered loops: cycles that started less than half a period after
    /// the previous one (a late trigger just after a watchdog cycle, or a
    /// backlog of triggers after a stall).
    pub early: u64,
}

/// The report of [`LoopStats`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LoopReport {
    /// Wake-up latency.
    pub wake: Percentiles,
    /// Compute time.
    pub compute: Percentiles,
    /// Time between cycle starts.
    pub interval: Percentiles,
    /// Missed periods.
    pub overruns: u64,
    /// Triggered loops: cycles the watchdog started.
    pub watchdog: u64,
    /// Triggered loops: cycles less than half a period after the previous.
    pub early: u64,
}

impl LoopStats {
    /// Percentiles of wake-up latency and compute time, and the overruns.
    pub fn report(&self) -> LoopReport {
        LoopReport {
            wake: self.wake.percentiles(),
            compute: self.compute.percentiles(),
            interval: self.interval.percentiles(),
            overruns: self.overruns,
            watchdog: self.watchdog,
            early: self.early,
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
        assert_eq!(p.min_us, 0.0);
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
