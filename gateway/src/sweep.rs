//! The paper's matrix, flown in parallel: α_d ∈ {1, 0.75, 0.5, 0.25, 0} ×
//! {nominal, adaptive} on a healthy aircraft, plus the left aileron stuck
//! at two angles of opposite sign × {nominal, adaptive} at α_d = 1.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use controller::AutopilotParams;
use indicatif::{ProgressBar, ProgressStyle};
use plant_sim::{Channel, Fault, FaultKind};

use crate::error::GatewayError;
use crate::lockstep::{Exchange, FlightResult, RunnerOptions, fly};
use crate::metrics::RunMetrics;
use crate::scenario::RunSpec;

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

/// Flies the matrix on `jobs` threads with a progress bar.
pub fn run(
    base: &AutopilotParams,
    seed: u64,
    jobs: usize,
    exchange: Exchange,
) -> Result<SweepResults, GatewayError> {
    run_specs(base, matrix(seed), jobs, true, exchange)
}

/// Flies `specs` (the first must be the healthy nominal) on `jobs` threads.
pub fn run_specs(
    base: &AutopilotParams,
    specs: Vec<RunSpec>,
    jobs: usize,
    progress: bool,
    exchange: Exchange,
) -> Result<SweepResults, GatewayError> {
    let t0 = Instant::now();
    let bar = if progress {
        ProgressBar::new(specs.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let next = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<Result<FlightResult, GatewayError>>>> =
        Mutex::new((0..specs.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1).min(specs.len().max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(spec) = specs.get(i) else { break };
                    let r = fly(
                        spec,
                        base,
                        RunnerOptions {
                            exchange,
                            ..RunnerOptions::default()
                        },
                    );
                    bar.set_message(spec.label());
                    bar.inc(1);
                    if let Ok(mut g) = slots.lock() {
                        g[i] = Some(r);
                    }
                }
            });
        }
    });
    bar.finish_and_clear();
    let slots = slots.into_inner().map_err(|_| GatewayError::Output {
        path: "sweep".into(),
        message: "a worker panicked".into(),
    })?;
    let mut flights = Vec::with_capacity(slots.len());
    for s in slots {
        match s {
            Some(r) => flights.push(r?),
            None => {
                return Err(GatewayError::Output {
                    path: "sweep".into(),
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
