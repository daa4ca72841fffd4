//! `hil profile check FILE`: an airframe profile validated and printed
//! resolved (files, arming, home, mission legs, calibration), with the
//! bus load of its DBC.

use std::path::PathBuf;

use anyhow::{Context, Result};
use gateway::profile::Profile;

/// `hil profile` commands.
#[derive(clap::Args, Debug)]
pub struct ProfileCmd {
    #[command(subcommand)]
    cmd: ProfileSub,
}

#[derive(clap::Subcommand, Debug)]
enum ProfileSub {
    /// Validate a profile (every error names the file and the field) and print it resolved, with the bus load.
    Check {
        /// The profile file.
        file: PathBuf,
        /// Bit rate for the bus load (bit/s).
        #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u32).range(10_000..=1_000_000))]
        bitrate: u32,
    },
}

/// Runs `hil profile`.
pub fn run(a: ProfileCmd) -> Result<()> {
    match a.cmd {
        ProfileSub::Check { file, bitrate } => {
            let p = Profile::load(&file)
                .with_context(|| format!("profile {} is not valid", file.display()))?;
            print!("{}", p.describe());
            println!();
            print!("{}", gateway::bus::dbc_tool::busload(&p.db, bitrate));
            println!("profile {} is valid", file.display());
            Ok(())
        }
    }
}
