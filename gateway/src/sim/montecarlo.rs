//! Monte Carlo campaigns: every case of a [`Campaign`] flown `runs` times
//! with the draws of each run index, each run normalised by the healthy
//! nominal flown with the same draws (a paired comparison), then
//! summarised as percentiles and checked against the campaign's claims.
//!
//! The unit of work is a run index: a worker flies every case of that
//! index, and the reference (healthy nominal, same draws) once for all of
//! them. Indices are split between shards (`index % count == shard`) and
//! pulled by `--jobs` workers; each run is deterministic for its draws, so
//! neither changes a result. Nothing of a flight is kept but its
//! [`RunRecord`], handed to the caller's sink as soon as it lands.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use controller::AutopilotParams;
use serde::{Deserialize, Serialize};

use crate::error::GatewayError;
use crate::profile::Profile;
use crate::sim::campaign::{Campaign, Case, Claim, matches};
use crate::sim::lockstep::{INTERRUPTED, RunnerOptions, fly};
use crate::sim::metrics::RunMetrics;
use crate::sim::scenario::RunSpec;

/// One line of `runs.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The case's name.
    pub case: String,
    /// Run index within the case (its draws' index).
    pub index: usize,
    /// The plant seed and every variable, as flown (case values included).
    pub draws: serde_json::Value,
    /// The fault flown, in the `--fault` grammar.
    pub fault: Option<String>,
    /// Flown to touch-down and stopped, without a crash.
    pub completed: bool,
    /// The plant judged a ground contact a crash.
    pub crashed: bool,
    /// Why the flight ended, in words.
    pub why_ended: String,
    /// Simulated seconds flown.
    pub sim_time: f64,
    /// J_Φ (rad); null when the window was empty.
    #[serde(rename = "J_phi")]
    pub j_phi: Option<f64>,
    /// J_Θ (rad).
    #[serde(rename = "J_theta")]
    pub j_theta: Option<f64>,
    /// J_traj (m).
    #[serde(rename = "J_traj")]
    pub j_traj: Option<f64>,
    /// J_Φ / the paired reference's.
    #[serde(rename = "J_phi_norm")]
    pub j_phi_norm: Option<f64>,
    /// J_Θ / the paired reference's.
    #[serde(rename = "J_theta_norm")]
    pub j_theta_norm: Option<f64>,
    /// J_traj / the paired reference's.
    #[serde(rename = "J_traj_norm")]
    pub j_traj_norm: Option<f64>,
    /// Largest fraction of the window a healthy surface spent at a limit.
    pub at_limit_max: Option<f64>,
    /// Largest surface command-rate RMS / the reference's (healthy surfaces).
    pub rate_ratio_max: Option<f64>,
    /// Largest body-rate roughness / the reference's.
    pub roughness_ratio_max: Option<f64>,
    /// The paired reference (healthy nominal, same draws) completed; when
    /// it did not, the normalised metrics are left out of the percentiles.
    pub reference_completed: bool,
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl RunRecord {
    fn of(
        case: &Case,
        index: usize,
        draws: serde_json::Value,
        m: &RunMetrics,
        reference_completed: bool,
    ) -> Self {
        let s = &m.smoothness_summary;
        Self {
            case: case.name.clone(),
            index,
            draws,
            fault: m.fault.clone(),
            completed: m.completed,
            crashed: m.crashed,
            why_ended: m.why_ended.clone(),
            sim_time: m.sim_time,
            j_phi: finite(m.j_phi),
            j_theta: finite(m.j_theta),
            j_traj: finite(m.j_traj),
            j_phi_norm: m.j_phi_norm.and_then(finite),
            j_theta_norm: m.j_theta_norm.and_then(finite),
            j_traj_norm: m.j_traj_norm.and_then(finite),
            at_limit_max: finite(s.at_limit_max),
            rate_ratio_max: s.rate_ratio_max.and_then(finite),
            roughness_ratio_max: s.roughness_ratio_max.and_then(finite),
            reference_completed,
        }
    }

    /// The value of `metric` for the percentiles: an incomplete run counts
    /// as +∞ (worse than any flown); normalised figures of a run whose
    /// reference did not complete are left out (`None`).
    pub fn metric(&self, metric: &str) -> Option<f64> {
        let normalised = metric.ends_with("_norm") || metric.ends_with("_ratio_max");
        if normalised && !self.reference_completed {
            return None;
        }
        if !self.completed {
            return Some(f64::INFINITY);
        }
        let v = match metric {
            "J_phi" => self.j_phi,
            "J_theta" => self.j_theta,
            "J_traj" => self.j_traj,
            "J_phi_norm" => self.j_phi_norm,
            "J_theta_norm" => self.j_theta_norm,
            "J_traj_norm" => self.j_traj_norm,
            "at_limit_max" => self.at_limit_max,
            "rate_ratio_max" => self.rate_ratio_max,
            "roughness_ratio_max" => self.roughness_ratio_max,
            _ => None,
        };
        Some(v.unwrap_or(f64::INFINITY))
    }
}

/// The metrics summarised per case, in `summary.json` and the report.
pub const METRICS: [&str; 9] = crate::sim::campaign::CLAIM_METRICS;

/// What a summary keeps of a run (about 100 bytes, whatever the run
/// object holds): its case, index, outcome and the value of each metric
/// of [`METRICS`] for the percentiles (NaN: left out).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunStats {
    /// Case index in the campaign.
    pub case: usize,
    /// Run index.
    pub index: usize,
    /// Completed and landed.
    pub completed: bool,
    /// Crashed.
    pub crashed: bool,
    /// Its paired reference completed.
    pub reference_completed: bool,
    /// Why it ended, as an index into the reader's list of reasons.
    pub why: usize,
    /// [`RunRecord::metric`] of each of [`METRICS`] (NaN for `None`).
    pub values: [f64; METRICS.len()],
}

impl RunStats {
    /// The stats of `r`, case `case`, reason number `why`.
    pub fn of(r: &RunRecord, case: usize, why: usize) -> Self {
        Self {
            case,
            index: r.index,
            completed: r.completed,
            crashed: r.crashed,
            reference_completed: r.reference_completed,
            why,
            values: METRICS.map(|m| r.metric(m).unwrap_or(f64::NAN)),
        }
    }

    /// The value of metric number `k` of [`METRICS`] (`None`: left out).
    pub fn value(&self, k: usize) -> Option<f64> {
        self.values.get(k).copied().filter(|x| !x.is_nan())
    }
}

/// Why a run ended, shortened to its kind ("crashed", "time limit", …).
pub fn reason_kind(why: &str) -> &str {
    why.split(':').next().unwrap_or(why).trim()
}

/// Which part of the campaign this process flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// 0-based shard index.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
}

impl Shard {
    /// The whole campaign.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Whether run index `i` is this shard's.
    pub fn owns(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// How a campaign is flown.
pub struct CampaignOptions<'a> {
    /// Worker threads (at least 1).
    pub jobs: usize,
    /// The part of the campaign flown here.
    pub shard: Shard,
    /// Runs already in `runs.jsonl` (case index, run index): skipped.
    pub done: &'a (dyn Fn(usize, usize) -> bool + Sync),
    /// After each run: (runs flown, runs to fly, the case's name).
    pub progress: &'a (dyn Fn(usize, usize, &str) + Sync),
    /// When set, flights stop and no new one starts.
    pub stop: Option<&'a AtomicBool>,
    /// The airframe profile and mission.
    pub profile: &'a Profile,
    /// Takes each finished run, as it lands (from any worker).
    pub sink: &'a (dyn Fn(RunRecord) -> Result<(), GatewayError> + Sync),
    /// When set, every run is recorded at this rate (Hz) and its samples
    /// handed here with its case and index before its record reaches the
    /// sink (only the flights of one run index are held at a time).
    pub timeseries: Option<(f64, &'a TimeseriesSink<'a>)>,
}

/// Takes a run's recorded samples: (case, run index, samples).
pub type TimeseriesSink<'a> =
    dyn Fn(&str, usize, &[crate::record::FlightRecord]) -> Result<(), GatewayError> + Sync + 'a;

/// What a campaign invocation flew.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CampaignStats {
    /// Runs written.
    pub runs: usize,
    /// Flights flown for them: each run, and each distinct paired
    /// reference that is not itself a run of the campaign.
    pub flights: usize,
    /// Simulated seconds, references included.
    pub sim_seconds: f64,
}

/// This shard's run indices, in order.
pub fn shard_indices(c: &Campaign, shard: Shard) -> impl Iterator<Item = usize> + '_ {
    (shard.index..c.runs).step_by(shard.count.max(1))
}

/// Runs this shard still has to fly (counted, not listed: a campaign of
/// a million runs costs no memory here).
pub fn pending_count(c: &Campaign, shard: Shard, done: &dyn Fn(usize, usize) -> bool) -> usize {
    shard_indices(c, shard)
        .map(|i| (0..c.cases.len()).filter(|k| !done(*k, i)).count())
        .sum()
}

/// Flies this shard's pending runs of `c`.
pub fn run(
    c: &Campaign,
    base: &AutopilotParams,
    o: &CampaignOptions<'_>,
) -> Result<CampaignStats, GatewayError> {
    let total = pending_count(c, o.shard, o.done);
    let max_time = crate::profile::mission_file::time_limit(&o.profile.mission);
    let next = AtomicUsize::new(0);
    let flown = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let first_error: Mutex<Option<GatewayError>> = Mutex::new(None);
    let stats = Mutex::new(CampaignStats::default());
    let stopped =
        || o.stop.is_some_and(|f| f.load(Ordering::Relaxed)) || failed.load(Ordering::Relaxed);
    std::thread::scope(|s| {
        for _ in 0..o.jobs.max(1).min(total.max(1)) {
            s.spawn(|| {
                while !stopped() {
                    // The k-th index of this shard; runs already flown are skipped.
                    let index =
                        o.shard.index + next.fetch_add(1, Ordering::Relaxed) * o.shard.count;
                    if index >= c.runs {
                        break;
                    }
                    let cases: Vec<usize> = (0..c.cases.len())
                        .filter(|k| !(o.done)(*k, index))
                        .collect();
                    if cases.is_empty() {
                        continue;
                    }
                    let r = fly_index(c, base, o, index, &cases, max_time, &stopped, &|label| {
                        let n = flown.fetch_add(1, Ordering::Relaxed) + 1;
                        (o.progress)(n, total, label);
                    });
                    match r {
                        Ok(st) => {
                            if let Ok(mut g) = stats.lock() {
                                g.runs += st.runs;
                                g.flights += st.flights;
                                g.sim_seconds += st.sim_seconds;
                            }
                        }
                        Err(e) => {
                            failed.store(true, Ordering::Relaxed);
                            if let Ok(mut g) = first_error.lock()
                                && g.is_none()
                            {
                                *g = Some(e);
                            }
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().ok().flatten() {
        return Err(e);
    }
    let stats = stats.into_inner().unwrap_or_default();
    if stats.runs < total {
        return Err(GatewayError::Stopped {
            done: stats.runs,
            total,
        });
    }
    Ok(stats)
}

/// A flight of one run index: its spec, metrics and recorded samples.
type Flown = (RunSpec, RunMetrics, Vec<crate::record::FlightRecord>);

/// The flight of `spec` among this index's `flown`, flown if it is not
/// yet: a reference flown for one case serves the others, and a case
/// identical to its reference is not flown twice.
fn fly_memo(
    flown: &mut Vec<Flown>,
    spec: &RunSpec,
    base: &AutopilotParams,
    opts: RunnerOptions<'_>,
    st: &mut CampaignStats,
) -> Result<usize, GatewayError> {
    if let Some(i) = flown.iter().position(|(s, _, _)| s == spec) {
        return Ok(i);
    }
    let f = fly(spec, base, opts)?;
    st.flights += 1;
    st.sim_seconds += f.sim_time;
    flown.push((spec.clone(), f.metrics, f.samples));
    Ok(flown.len() - 1)
}

/// Flies the cases `cases` of run `index`, each reference once.
#[allow(clippy::too_many_arguments)]
fn fly_index(
    c: &Campaign,
    base: &AutopilotParams,
    o: &CampaignOptions<'_>,
    index: usize,
    cases: &[usize],
    max_time: f64,
    stopped: &dyn Fn() -> bool,
    landed: &dyn Fn(&str),
) -> Result<CampaignStats, GatewayError> {
    let mut st = CampaignStats::default();
    let mut flown: Vec<Flown> = Vec::new();
    let opts = RunnerOptions {
        record_hz: o.timeseries.map_or(0.0, |(hz, _)| hz),
        exchange: c.exchange,
        stop: o.stop,
        profile: Some(o.profile),
        ..RunnerOptions::default()
    };
    for &k in cases {
        if stopped() {
            break;
        }
        let case = &c.cases[k];
        let draws = c.case_draws(case, index);
        let mut spec = c.spec_of(case, &draws);
        spec.max_time = max_time;
        let r = fly_memo(&mut flown, &spec.reference(), base, opts, &mut st)?;
        let k = fly_memo(&mut flown, &spec, base, opts, &mut st)?;
        let (reference, mut m) = (&flown[r].1, flown[k].1.clone());
        if [&m, reference].iter().any(|x| x.why_ended == INTERRUPTED) {
            break;
        }
        m.normalise(reference);
        if let Some((_, write)) = o.timeseries {
            write(&case.name, index, &flown[k].2)?;
        }
        (o.sink)(RunRecord::of(
            case,
            index,
            draws.to_json(),
            &m,
            reference.completed,
        ))?;
        st.runs += 1;
        landed(&case.name);
    }
    Ok(st)
}

/// A metric's percentiles over a case's runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Runs counted (normalised metrics leave out runs whose reference
    /// did not complete).
    pub n: usize,
    /// Median; null when it falls on an incomplete run (+∞).
    pub p50: Option<f64>,
    /// 90th percentile.
    pub p90: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
}

/// The `q`-th percentile (0..100) of sorted `v`, linear between order
/// statistics (NumPy's default); +∞ entries are incomplete runs.
pub fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let h = (sorted.len() - 1) as f64 * q / 100.0;
    let lo = h.floor() as usize;
    let hi = h.ceil() as usize;
    let w = h - lo as f64;
    let (a, b) = (sorted[lo], sorted[hi.min(sorted.len() - 1)]);
    let p = if w == 0.0 || a == b {
        a
    } else {
        a + (b - a) * w
    };
    Some(p)
}

/// One case in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseSummary {
    /// The case's name.
    pub case: String,
    /// α_d.
    pub alpha_d: f64,
    /// RCAC on.
    pub adaptive: bool,
    /// The fault as the case writes it.
    pub fault: Option<String>,
    /// Runs in the summary.
    pub n: usize,
    /// Runs the campaign asks for.
    pub expected: usize,
    /// Runs completed and landed.
    pub completed: usize,
    /// Runs that crashed.
    pub crashed: usize,
    /// Runs whose paired reference did not complete.
    pub reference_incomplete: usize,
    /// Percentiles of every metric of [`METRICS`], by name.
    pub metrics: serde_json::Map<String, serde_json::Value>,
}

/// A claim's verdict on one case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClaimResult {
    /// The claim.
    pub claim: Claim,
    /// The case it was checked on.
    pub case: String,
    /// The value at the percentile (or the completed fraction); null when
    /// it falls on an incomplete run or no run counts.
    pub value: Option<f64>,
    /// Runs counted.
    pub n: usize,
    /// It holds.
    pub holds: bool,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Campaign name.
    pub campaign: String,
    /// Campaign seed.
    pub seed: u64,
    /// Runs per case.
    pub runs_per_case: usize,
    /// Runs in the summary.
    pub runs: usize,
    /// Runs the campaign asks for.
    pub expected: usize,
    /// How percentiles treat incomplete runs.
    pub notes: String,
    /// Per case, in campaign order.
    pub cases: Vec<CaseSummary>,
    /// Every claim on every case it names.
    pub claims: Vec<ClaimResult>,
}

/// The sorted values of each metric of each case, from `runs`.
pub fn sorted_values(c: &Campaign, runs: &[RunStats]) -> Vec<[Vec<f64>; METRICS.len()]> {
    let mut per_case: Vec<[Vec<f64>; METRICS.len()]> =
        (0..c.cases.len()).map(|_| Default::default()).collect();
    for r in runs {
        if let Some(slot) = per_case.get_mut(r.case) {
            for (k, v) in slot.iter_mut().enumerate() {
                if let Some(x) = r.value(k) {
                    v.push(x);
                }
            }
        }
    }
    for slot in &mut per_case {
        for v in slot.iter_mut() {
            v.sort_by(f64::total_cmp);
        }
    }
    per_case
}

/// Summarises `runs` (any order) of campaign `c`.
pub fn summarise(c: &Campaign, runs: &[RunStats]) -> Summary {
    let sorted = sorted_values(c, runs);
    let mut cases = Vec::with_capacity(c.cases.len());
    for (k, case) in c.cases.iter().enumerate() {
        let mine = || runs.iter().filter(move |r| r.case == k);
        let mut metrics = serde_json::Map::new();
        for (m, name) in METRICS.iter().enumerate() {
            let v = &sorted[k][m];
            let p = |q| percentile(v, q).filter(|x| x.is_finite());
            let pc = Percentiles {
                n: v.len(),
                p50: p(50.0),
                p90: p(90.0),
                p99: p(99.0),
            };
            metrics.insert(
                name.to_string(),
                serde_json::to_value(pc).unwrap_or_default(),
            );
        }
        cases.push(CaseSummary {
            case: case.name.clone(),
            alpha_d: case.alpha_d,
            adaptive: case.adaptive,
            fault: case.fault.as_ref().map(|f| f.spec.clone()),
            n: mine().count(),
            expected: c.runs,
            completed: mine().filter(|r| r.completed).count(),
            crashed: mine().filter(|r| r.crashed).count(),
            reference_incomplete: mine().filter(|r| !r.reference_completed).count(),
            metrics,
        });
    }
    let mut claims = Vec::new();
    for claim in &c.claims {
        for (k, cs) in cases
            .iter()
            .enumerate()
            .filter(|(_, s)| matches(&claim.case, &s.case))
        {
            let (value, n) = if claim.metric == "completed" {
                let v = (cs.n > 0).then(|| cs.completed as f64 / cs.n as f64);
                (v, cs.n)
            } else {
                let m = METRICS.iter().position(|x| *x == claim.metric).unwrap_or(0);
                let v = &sorted[k][m];
                (percentile(v, claim.percentile), v.len())
            };
            let holds = value.is_some_and(|x| {
                claim.max.is_none_or(|m| x <= m) && claim.min.is_none_or(|m| x >= m)
            });
            claims.push(ClaimResult {
                claim: claim.clone(),
                case: cs.case.clone(),
                value: value.filter(|x| x.is_finite()),
                n,
                holds,
            });
        }
    }
    Summary {
        campaign: c.name.clone(),
        seed: c.seed,
        runs_per_case: c.runs,
        runs: cases.iter().map(|s| s.n).sum(),
        expected: c.total_runs(),
        notes: "Percentiles are linear between order statistics. A run that did not complete counts as +inf (worse than any flown run); a percentile that falls on one is null. Normalised metrics (_norm, _ratio_max) leave out runs whose paired reference did not complete.".into(),
        cases,
        claims,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_interpolate_and_respect_incomplete_runs() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(percentile(&v, 50.0), Some(3.0));
        assert_eq!(percentile(&v, 90.0), Some(4.6));
        let v = [1.0, 2.0, f64::INFINITY];
        assert_eq!(percentile(&v, 50.0), Some(2.0));
        assert_eq!(percentile(&v, 90.0), Some(f64::INFINITY));
        assert_eq!(percentile(&[], 90.0), None);
    }

    #[test]
    fn shards_partition_the_run_indices() {
        let shards: Vec<Shard> = (0..3).map(|index| Shard { index, count: 3 }).collect();
        for i in 0..30 {
            assert_eq!(shards.iter().filter(|s| s.owns(i)).count(), 1);
        }
    }
}
