//! `hil montecarlo`: a campaign file flown (or resumed) into a directory,
//! on `--jobs` workers, optionally one shard of it; `hil montecarlo merge`
//! joins shard directories.

use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use gateway::GatewayError;
use gateway::out::{campaign_dir, campaign_report};
use gateway::sim::campaign::Campaign;
use gateway::sim::montecarlo::{self, CampaignOptions, RunRecord, Shard, Summary};
use indicatif::{ProgressBar, ProgressStyle};

use super::{ParamsArg, ProfileArgs};

/// `hil montecarlo` options.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct MonteCarloArgs {
    #[command(subcommand)]
    cmd: Option<MonteCarloCmd>,
    /// Campaign file (TOML: cases, runs per case, random variables, claims); see campaigns/.
    #[arg(long, required = true)]
    campaign: Option<PathBuf>,
    /// Output directory: runs.jsonl, summary.json, report.md, figures. An interrupted campaign resumes here (runs already in runs.jsonl are skipped).
    #[arg(long, default_value = "out/montecarlo")]
    out: PathBuf,
    /// Parallel jobs (default: available cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// The part flown here: I/N (0-based: run indices i with i mod N = I), or `auto` from a Kubernetes Indexed Job (JOB_COMPLETION_INDEX) or a Slurm job array (the shard index is SLURM_ARRAY_TASK_ID: submit --array=0-(N-1)).
    #[arg(long, default_value = "0/1")]
    shard: String,
    /// Shard count for `--shard auto` [default: the campaign's `shards`; under Slurm, else the count of the shards already in --out's parent directory, else SLURM_ARRAY_TASK_COUNT of a whole array 0-(N-1)].
    #[arg(long)]
    shards: Option<usize>,
    /// Exit with status 1 if a claim of the campaign does not hold.
    #[arg(long)]
    require_claims: bool,
    /// Also write every run's time series at this rate (Hz, 1..250) to timeseries/CASE/run-INDEX.csv (off by default: a campaign keeps no time series).
    #[arg(long, value_name = "HZ")]
    timeseries: Option<f64>,
    #[command(flatten)]
    params: ParamsArg,
    #[command(flatten)]
    profile: ProfileArgs,
}

#[derive(clap::Subcommand, Debug)]
enum MonteCarloCmd {
    /// Merge shard directories of one campaign into one (runs.jsonl, summary.json, report.md).
    Merge(MergeArgs),
}

#[derive(clap::Args, Debug)]
struct MergeArgs {
    /// Shard directories (each written by `hil montecarlo --shard I/N`).
    #[arg(required = true, num_args = 1..)]
    dirs: Vec<PathBuf>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Exit with status 1 if a claim does not hold.
    #[arg(long)]
    require_claims: bool,
    /// Exit with status 0 although runs are missing (a partial result, said
    /// so on stderr and in report.md); without it a merge with runs missing
    /// exits with status 3.
    #[arg(long)]
    allow_incomplete: bool,
}

/// A merge with runs missing (without `--allow-incomplete`): `hil` exits
/// with [`IncompleteMerge::EXIT`], not 1 (an error or a failed claim).
#[derive(Debug, thiserror::Error)]
#[error(
    "the merge is incomplete: {missing} of {expected} runs missing; fly or resume the missing shards and merge again (or pass --allow-incomplete)"
)]
pub struct IncompleteMerge {
    /// Runs missing.
    pub missing: usize,
    /// Runs the campaign has.
    pub expected: usize,
}

impl IncompleteMerge {
    /// The exit status.
    pub const EXIT: u8 = 3;
}

/// `I/N`, or `auto` from the scheduler's environment.
fn parse_shard(
    s: &str,
    campaign: &Campaign,
    shards: Option<usize>,
    out: &std::path::Path,
) -> Result<Shard> {
    if shards == Some(0) {
        bail!("--shards 0: a campaign has at least one shard");
    }
    if s == "auto" {
        return auto_shard(campaign, shards, out);
    }
    if shards.is_some() {
        bail!(
            "--shards N goes with --shard auto (a Kubernetes Indexed Job or a Slurm array); --shard {s} says the count itself"
        );
    }
    let bad = || anyhow::anyhow!("--shard `{s}`: expected I/N with 0 ≤ I < N (e.g. 0/4), or auto");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let index: usize = i.trim().parse().map_err(|_| bad())?;
    let count: usize = n.trim().parse().map_err(|_| bad())?;
    if count == 0 || index >= count {
        return Err(bad());
    }
    Ok(Shard { index, count })
}

fn env_usize(name: &str) -> Result<Option<usize>> {
    match std::env::var(name) {
        Ok(v) => v
            .trim()
            .parse()
            .map(Some)
            .with_context(|| format!("{name}=`{v}` is not a non-negative integer")),
        Err(_) => Ok(None),
    }
}

/// The shard count of a Slurm array task, from what a partial
/// resubmission (`sbatch --array=1,3`) does not change: `--shards`, the
/// campaign's `shards`, or the shards already in the results directory;
/// the array's own size only when it is the whole array 0-(N-1) and no
/// results exist yet. Sources that exist must agree.
fn slurm_shard_count(
    campaign: &Campaign,
    shards: Option<usize>,
    out: &std::path::Path,
) -> Result<usize> {
    let existing = campaign_dir::existing_shard_count(out)?;
    let explicit = shards
        .map(|n| (n, "--shards"))
        .or(campaign.shards.map(|n| (n, "the campaign's `shards`")));
    match (explicit, &existing) {
        (Some((n, what)), Some((m, file))) if n != *m => bail!(
            "{what} says {n} shards, but {} holds a shard of {m}: resubmit with the first submission's count",
            file.display()
        ),
        (Some((n, _)), _) => return Ok(n),
        (None, Some((m, _))) => return Ok(*m),
        (None, None) => {}
    }
    let count = env_usize("SLURM_ARRAY_TASK_COUNT")?
        .context("SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not")?;
    let min = env_usize("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
    let max = env_usize("SLURM_ARRAY_TASK_MAX")?.unwrap_or(count.saturating_sub(1));
    if min != 0 || max + 1 != count {
        bail!(
            "this Slurm array (tasks {min}-{max}, {count} of them) is not the whole array 0-(N-1), so it cannot tell the shard count, and {} has no shards yet: pass --shards N (SHARDS=N for deploy/montecarlo.sbatch), set `shards` in the campaign, or resubmit into the first submission's results directory (RESULTS=…)",
            out.parent()
                .map_or_else(|| ".".into(), |p| p.display().to_string())
        );
    }
    Ok(count)
}

/// The shard of a Kubernetes Indexed Job or a Slurm job array.
fn auto_shard(campaign: &Campaign, shards: Option<usize>, out: &std::path::Path) -> Result<Shard> {
    if std::env::var_os("SLURM_ARRAY_TASK_ID").is_some()
        && std::env::var_os("JOB_COMPLETION_INDEX").is_some()
    {
        bail!(
            "--shard auto: both SLURM_ARRAY_TASK_ID and JOB_COMPLETION_INDEX are set; pass --shard I/N"
        );
    }
    if let Some(index) = env_usize("SLURM_ARRAY_TASK_ID")? {
        let count = slurm_shard_count(campaign, shards, out)?;
        if count == 0 || index >= count {
            bail!(
                "Slurm array task {index} is not a shard of {count}: the task IDs are the shard indices, submit --array=0-{}",
                count.saturating_sub(1)
            );
        }
        return Ok(Shard { index, count });
    }
    if let Some(index) = env_usize("JOB_COMPLETION_INDEX")? {
        let count = shards.or(campaign.shards).context(
            "JOB_COMPLETION_INDEX is set, but not the shard count: pass --shards N (the Job's completions) or set `shards` in the campaign",
        )?;
        if count == 0 || index >= count {
            bail!("JOB_COMPLETION_INDEX {index} is not below the shard count {count}");
        }
        return Ok(Shard { index, count });
    }
    bail!(
        "--shard auto: neither a Kubernetes Indexed Job (JOB_COMPLETION_INDEX) nor a Slurm job array (SLURM_ARRAY_TASK_ID) is in the environment; pass --shard I/N"
    )
}

/// Says what is about to be flown; returns the progress bar.
fn announce(
    campaign: &Campaign,
    shard: Shard,
    todo: usize,
    done: usize,
    jobs: usize,
    dir: &std::path::Path,
) -> ProgressBar {
    let shard_total = montecarlo::shard_indices(campaign, shard).count() * campaign.cases.len();
    eprintln!(
        "campaign `{}`: {} cases × {} runs{}; {todo} to fly{}, {jobs} jobs, into {}",
        campaign.name,
        campaign.cases.len(),
        campaign.runs,
        if shard.count > 1 {
            format!(", shard {shard} ({shard_total} runs)")
        } else {
            String::new()
        },
        if done == 0 {
            String::new()
        } else {
            format!(" ({} already in runs.jsonl)", done)
        },
        dir.display()
    );
    let bar = ProgressBar::new(todo as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} runs, ETA {eta} {wide_msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar
}

/// The campaign, the parameters and the profile (the campaign's loiter
/// applied), checked against each other.
fn load(
    a: &MonteCarloArgs,
) -> Result<(
    Campaign,
    controller::AutopilotParams,
    gateway::profile::Profile,
)> {
    let Some(file) = &a.campaign else {
        bail!("--campaign FILE is required");
    };
    if let Some(hz) = a.timeseries
        && !(1.0..=250.0).contains(&hz)
    {
        bail!("--timeseries must be within 1..250 Hz, got {hz}");
    }
    let campaign = Campaign::load(file).context("loading the campaign")?;
    let base = a.params.load()?;
    let mut profile = a.profile.load()?;
    if let Some(t) = campaign.loiter_seconds {
        profile = profile
            .with_loiter_seconds(t)
            .context("the campaign's loiter_seconds")?;
    }
    controller::Autopilot::new(base, profile.mission)
        .context("the autopilot parameters and the mission")?;
    let landing = gateway::profile::mission_file::time_to_landing(&profile.mission);
    if let Some(t) = campaign.latest_fault_onset()
        && t >= landing
    {
        eprintln!(
            "warning: a fault may strike {t:.0} s after launch, but the mission reaches its landing leg (the end of the metric window) after about {landing:.0} s: such runs fly healthy through the window"
        );
    }
    Ok((campaign, base, profile))
}

/// Runs `hil montecarlo`.
pub fn run(a: MonteCarloArgs) -> Result<()> {
    if let Some(MonteCarloCmd::Merge(m)) = a.cmd {
        return merge(m);
    }
    let (campaign, base, profile) = load(&a)?;
    let shard = parse_shard(&a.shard, &campaign, a.shards, &a.out)?;
    let setup = campaign_dir::setup_of(&profile, &base);
    let (dir, done) = campaign_dir::CampaignDir::open(&a.out, &campaign, shard, &setup)?;
    let done_set = done.keys();
    let is_done = |k: usize, i: usize| done_set.contains(&(k, i));
    let todo = montecarlo::pending_count(&campaign, shard, &is_done);
    if a.jobs == Some(0) {
        bail!("--jobs 0: at least one job");
    }
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let bar = announce(&campaign, shard, todo, done.stats.len(), jobs, dir.path());
    let stop = super::signals::stop_flag();
    // Without a terminal (a pod's or a Slurm task's log) the bar is
    // hidden: a plain line every 30 s instead.
    let t0 = Instant::now();
    let plain = !std::io::stderr().is_terminal();
    let last_line = std::sync::Mutex::new(Instant::now());
    let progress = |n: usize, total: usize, case: &str| {
        bar.set_message(case.to_string());
        bar.set_position(n as u64);
        if plain
            && let Ok(mut last) = last_line.lock()
            && (last.elapsed().as_secs() >= 30 || n == total)
        {
            *last = Instant::now();
            let t = t0.elapsed().as_secs_f64();
            let eta = t / n.max(1) as f64 * total.saturating_sub(n) as f64;
            eprintln!(
                "montecarlo: {n}/{total} runs ({:.0} %), {t:.0} s, ETA {eta:.0} s",
                100.0 * n as f64 / total.max(1) as f64
            );
        }
    };
    let sink = |r: RunRecord| dir.append(&r);
    let ts_dir = a.out.join("timeseries");
    let write_ts = |case: &str, index: usize, samples: &[gateway::record::FlightRecord]| {
        let d = ts_dir.join(case.replace('/', "_"));
        std::fs::create_dir_all(&d).map_err(|e| GatewayError::io(&d, "cannot create it", e))?;
        gateway::out::report::write_timeseries(&d.join(format!("run-{index}.csv")), samples)
    };
    let result = montecarlo::run(
        &campaign,
        &base,
        &CampaignOptions {
            jobs,
            shard,
            done: &is_done,
            progress: &progress,
            stop: Some(&stop),
            profile: &profile,
            sink: &sink,
            timeseries: a
                .timeseries
                .map(|hz| (hz, &write_ts as &montecarlo::TimeseriesSink)),
        },
    );
    bar.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let stats = match result {
        Err(GatewayError::Stopped { done: n, total }) => bail!(
            "interrupted by {} after {n} of {total} runs; every finished run is in {}/runs.jsonl: run the same command again to resume",
            super::signals::stop_signal().map_or("a signal", super::signals::name),
            a.out.display()
        ),
        r => r?,
    };
    let line = if stats.runs == 0 {
        "nothing left to fly: every run of this shard is in runs.jsonl".to_string()
    } else {
        format!(
            "flew {} runs ({} flights with the paired references, {:.0} s simulated) in {wall:.1} s: {:.0}× real time on {jobs} jobs",
            stats.runs,
            stats.flights,
            stats.sim_seconds,
            if wall > 0.0 {
                stats.sim_seconds / wall
            } else {
                0.0
            }
        )
    };
    write_outputs(&a.out, &campaign, &line, a.require_claims)
}

/// Rewrites runs.jsonl in order, writes summary.json and report.md, and
/// prints the claims.
fn write_outputs(
    out: &std::path::Path,
    campaign: &Campaign,
    line: &str,
    require_claims: bool,
) -> Result<()> {
    let (summary, runs) = campaign_dir::finish(out, campaign)?;
    campaign_report::write_report(out, campaign, &summary, &runs)?;
    print_claims(&summary);
    eprintln!("{line}");
    println!(
        "wrote {}/runs.jsonl ({} runs), summary.json and report.md",
        out.display(),
        runs.stats.len()
    );
    check_claims(&summary, require_claims)
}

fn merge(m: MergeArgs) -> Result<()> {
    let (campaign, summary, runs) = campaign_dir::merge(&m.dirs, &m.out)?;
    campaign_report::write_report(&m.out, &campaign, &summary, &runs)?;
    print_claims(&summary);
    println!(
        "merged {} directories: {} of {} runs of `{}` into {}",
        m.dirs.len(),
        summary.runs,
        summary.expected,
        campaign.name,
        m.out.display()
    );
    if summary.runs < summary.expected {
        let missing = summary.expected - summary.runs;
        if m.allow_incomplete {
            eprintln!(
                "warning: {missing} runs missing (--allow-incomplete): the summary covers {} of {} runs",
                summary.runs, summary.expected
            );
        } else {
            return Err(IncompleteMerge {
                missing,
                expected: summary.expected,
            }
            .into());
        }
    }
    check_claims(&summary, m.require_claims)
}

fn print_claims(s: &Summary) {
    for k in &s.claims {
        let v = match k.value {
            Some(v) if k.claim.metric == "completed" => format!("{:.1} %", 100.0 * v),
            Some(v) => format!("{v:.3}"),
            None => "∞".into(),
        };
        println!(
            "{} {} [{}]: {v} (n = {})",
            if k.holds { "holds " } else { "FAILS " },
            k.claim.text,
            k.case,
            k.n
        );
    }
}

fn check_claims(s: &Summary, require: bool) -> Result<()> {
    let failed = s.claims.iter().filter(|k| !k.holds).count();
    if require && failed > 0 {
        bail!(
            "{failed} of {} claims do not hold (see report.md)",
            s.claims.len()
        );
    }
    Ok(())
}
