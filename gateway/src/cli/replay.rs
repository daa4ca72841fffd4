//! `hil replay`: a candump log decoded through the profile's DBC and bus
//! map, the flight's metrics recomputed from it.

use std::path::PathBuf;

use anyhow::Result;

use super::ProfileArgs;

/// `hil replay` options.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The candump -L log (e.g. out/fly/flight.candump); logs of the bench DBC 1.0 and 2.0 both replay.
    log: PathBuf,
    #[command(flatten)]
    profile: ProfileArgs,
}

/// Runs `hil replay`: prints the metrics as JSON.
pub fn run(a: ReplayArgs) -> Result<()> {
    let profile = a.profile.load()?;
    let m = gateway::sim::replay::replay_file(&profile, &a.log)?;
    if m.truncated_last_line {
        eprintln!(
            "warning: the last line of {} is cut short; skipped",
            a.log.display()
        );
    }
    println!("{}", serde_json::to_string_pretty(&m)?);
    Ok(())
}
