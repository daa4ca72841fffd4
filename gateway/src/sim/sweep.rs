//! The paper's matrix, flown in parallel: α_d ∈ {1, 0.75, 0.5, 0.25, 0} ×
//! {nominal, adaptive} on a healthy aircraft, plus the left aileron stuck
//! at two angles of opposite sign × {nominal, adaptive} at α_d = 1.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use controller::AutopilotParams;
use plant_sim::{Channel, Fault, FaultKind};

use crate::error::GatewayError;
use crate::sim::lockstep::{Exchange, FlightResult, INTERRUPTED, RunnerOptions, fly};
use crate::sim::metrics::RunMetrics;
use crate::sim::scenario::RunSpec;

/// Degradation factors of the matrix.
pub const ALPHAS: [f64; 5] = [1.0, 0.75, 0.5, 0.25, 0.0];

/// Stuck-aileron angles (degrees): beyond what the nominal roll integrator
/// can trim (FW_RR_IMAX 0.2 × 30° = 6° of differential aileron), within
/// the authority of the healthy aileron, one of each sign.
pub const STUCK_ANGLES_DEG: [f64; 2] = [10.0, -10.0];

/// The matrix, healthy nominal first.
pub fn matrix(seed: u64) -> Vec<RunSpec> {
    let mut v = Vec::new();
    for &a in &ALPHAS {
        for adaptive in [false, true] {
            v.push(RunSpec {
                alpha_d: a,
                adaptive,
                ..RunSpec::nominal(seed)
            });
        }
    }
    for &deg in &STUCK_ANGLES_DEG {
        for adaptive in [false, true] {
            let fault = Fault {
                channel: Channel::LeftAileron,
                kind: FaultKind::Stuck {
                    value: deg.to_radians(),
                },
                at: 0.0,
            };
            v.push(RunSpec {
                adaptive,
                fault: Some(fault),
                ..RunSpec::nominal(seed)
            });
        }
    }
    v
}

/// Everything a sweep produced.
pub struct SweepResults {
    /// Run objects, normalised, in matrix order.
    pub runs: Vec<RunMetrics>,
    /// The flights (time series for the plots), in matrix order.
    pub flights: Vec<FlightResult>,
    /// Wall time of the sweep (s).
    pub wall_seconds: f64,
}

/// How a sweep is flown.
#[derive(Clone, Copy)]
pub struct SweepOptions<'a> {
    /// Worker threads (at least 1).
    pub jobs: usize,
    /// Frames or direct calls between controller and plant.
    pub exchange: Exchange,
    /// Called from a worker after each run: (runs done, runs in all, the
    /// run just finished). The binary draws its progress bar with it.
    pub progress: &'a (dyn Fn(usize, usize, &RunSpec) + Sync),
    /// When set, runs in flight stop early and no new run starts; the
    /// sweep then returns what it has as an error.
    pub stop: Option<&'a AtomicBool>,
    /// The airframe profile of every run (`None`: the built-in bench).
    pub profile: Option<&'a crate::profile::Profile>,
}

impl Default for SweepOptions<'_> {
    fn default() -> Self {
        Self {
            jobs: 1,
            exchange: Exchange::Frames,
            progress: &|_, _, _| {},
            stop: None,
            profile: None,
        }
    }
}

/// Flies the paper's matrix for `seed`.
pub fn run(
    base: &AutopilotParams,
    seed: u64,
    opts: SweepOptions<'_>,
) -> Result<SweepResults, GatewayError> {
    let mut specs = matrix(seed);
    if let Some(p) = opts.profile {
        let limit = crate::profile::mission_file::time_limit(&p.mission);
        specs.iter_mut().for_each(|s| s.max_time = limit);
    }
    run_specs(base, specs, opts)
}

/// Flies `specs` (the first must be the healthy nominal) on `opts.jobs`
/// threads and normalises every run by the first.
pub fn run_specs(
    base: &AutopilotParams,
    specs: Vec<RunSpec>,
    opts: SweepOptions<'_>,
) -> Result<SweepResults, GatewayError> {
    let t0 = Instant::now();
    let done = AtomicUsize::new(0);
    let next = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<Result<FlightResult, GatewayError>>>> =
        Mutex::new((0..specs.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..opts.jobs.max(1).min(specs.len().max(1)) {
            s.spawn(|| {
                loop {
                    if opts.stop.is_some_and(|f| f.load(Ordering::Relaxed)) {
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(spec) = specs.get(i) else { break };
                    let r = fly(
                        spec,
                        base,
                        RunnerOptions {
                            exchange: opts.exchange,
                            stop: opts.stop,
                            profile: opts.profile,
                            ..RunnerOptions::default()
                        },
                    );
                    let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                    (opts.progress)(n, specs.len(), spec);
                    if let Ok(mut g) = slots.lock() {
                        g[i] = Some(r);
                    }
                }
            });
        }
    });
    // A worker that panicked while holding the lock poisons it.
    let slots = slots
        .into_inner()
        .map_err(|_| GatewayError::ThreadPanicked {
            thread: "sweep worker",
            message: "a run panicked".into(),
        })?;
    // Stopped: runs that never started or were cut short. (A stop that
    // came after the last run ended loses nothing.)
    let total = slots.len();
    let complete = slots
        .iter()
        .filter(|s| matches!(s, Some(Ok(f)) if f.metrics.why_ended != INTERRUPTED))
        .count();
    if opts.stop.is_some_and(|f| f.load(Ordering::Relaxed)) && complete < total {
        return Err(GatewayError::Stopped {
            done: complete,
            total,
        });
    }
    let mut flights = Vec::with_capacity(total);
    for s in slots {
        match s {
            Some(r) => flights.push(r?),
            None => {
                return Err(GatewayError::ThreadPanicked {
                    thread: "sweep worker",
                    message: "a run did not finish".into(),
                });
            }
        }
    }
    let reference = flights.first().map(|f| f.metrics.clone());
    let mut runs: Vec<RunMetrics> = flights.iter().map(|f| f.metrics.clone()).collect();
    if let Some(r) = reference {
        for m in &mut runs {
            m.normalise(&r);
        }
    }
    Ok(SweepResults {
        runs,
        flights,
        wall_seconds: t0.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stop before the first run loses nothing silently: the sweep says
    /// how far it got instead of returning partial results.
    #[test]
    fn a_stopped_sweep_says_how_many_runs_it_flew() {
        let stop = AtomicBool::new(true);
        let opts = SweepOptions {
            jobs: 2,
            stop: Some(&stop),
            ..SweepOptions::default()
        };
        match run_specs(&AutopilotParams::default(), matrix(1), opts) {
            Err(GatewayError::Stopped { done, total }) => {
                assert_eq!((done, total), (0, matrix(1).len()));
            }
            Err(e) => panic!("expected Stopped, got {e}"),
            Ok(_) => panic!("a stopped sweep returned results"),
        }
    }
}
