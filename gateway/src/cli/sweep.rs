//! `hil sweep`: the paper's matrix in parallel, with a progress bar.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use gateway::GatewayError;
use gateway::out::report;
use gateway::sim::sweep::{self, SweepOptions};
use indicatif::{ProgressBar, ProgressStyle};

use super::{ExchangeArg, ParamsArg, ProfileArgs};

/// `hil sweep` options.
#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    /// Output directory.
    #[arg(long, default_value = "out/sweep")]
    out: PathBuf,
    /// Parallel jobs (default: available cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Seed of every run.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    params: ParamsArg,
    #[command(flatten)]
    profile: ProfileArgs,
    /// How controller and plant exchange values.
    #[arg(long, value_enum, default_value_t = ExchangeArg::Frames)]
    exchange: ExchangeArg,
}

/// Runs `hil sweep`.
pub fn run(a: SweepArgs) -> Result<()> {
    let base = a.params.load()?;
    let profile = a.profile.load()?;
    controller::Autopilot::new(base, profile.mission)
        .context("the autopilot parameters and the mission")?;
    // --out is checked (and locked against a second run) before flying.
    let _out_lock = gateway::out::flight_logs::prepare_out_dir(&a.out)?;
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let bar = ProgressBar::new(sweep::matrix(a.seed).len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let stop = super::signals::stop_flag();
    let progress = |done: usize, _total: usize, spec: &gateway::sim::scenario::RunSpec| {
        bar.set_message(spec.label());
        bar.set_position(done as u64);
    };
    let opts = SweepOptions {
        jobs,
        exchange: a.exchange.into(),
        progress: &progress,
        stop: Some(&stop),
        profile: Some(&profile),
    };
    let results = sweep::run(&base, a.seed, opts);
    bar.finish_and_clear();
    let results = match results {
        Err(GatewayError::Stopped { done, total }) => bail!(
            "interrupted by {} after {done} of {total} runs: nothing written (a sweep is normalised as a whole)",
            super::signals::stop_signal().map_or("a signal", super::signals::name),
        ),
        r => r?,
    };
    report::write_json(&a.out.join("results.json"), &results.runs)?;
    let figures = gateway::out::plots::sweep_plots(&a.out, &results, &base)?;
    report::write_sweep_report(&a.out, &results, &figures)?;
    println!("{}", report::table(&results.runs));
    println!(
        "wrote {}/results.json, report.md and {} figures in {:.1} s",
        a.out.display(),
        figures.len(),
        results.wall_seconds
    );
    Ok(())
}
