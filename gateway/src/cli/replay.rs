//! `hil replay`: a candump log decoded through the DBC, the flight's
//! metrics recomputed from it.

use std::path::PathBuf;

use anyhow::{Context, Result};

/// `hil replay` options.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The candump -L log (e.g. out/fly/flight.candump).
    log: PathBuf,
    /// DBC file (default: the bench database).
    #[arg(long)]
    dbc: Option<PathBuf>,
    /// Loiter time of the mission flown (s). The metrics do not depend on
    /// it (the window comes from the logged phase, the path from the
    /// mission's geometry); accepted so a gateway's options can be reused.
    #[arg(long, default_value_t = 60.0, value_parser = super::parse_seconds)]
    loiter_seconds: f64,
}

/// Runs `hil replay`: prints the metrics as JSON.
pub fn run(a: ReplayArgs) -> Result<()> {
    let db = gateway::bus::dbc_tool::open(a.dbc.as_deref()).context("loading the DBC")?;
    let m = gateway::sim::replay::replay_file(&db, &a.log, a.loiter_seconds)?;
    if m.truncated_last_line {
        eprintln!(
            "warning: the last line of {} is cut short; skipped",
            a.log.display()
        );
    }
    println!("{}", serde_json::to_string_pretty(&m)?);
    Ok(())
}
