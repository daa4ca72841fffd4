//! `hil profile check FILE`: an airframe profile validated and printed
//! resolved (files, arming, home, mission legs, calibration), with the
//! bus load of its DBC.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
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
        /// Bit rate for the bus load (bit/s; default: the profile's `dronecan.bitrate`, or 1 000 000 for a DBC profile).
        #[arg(long, value_parser = clap::value_parser!(u32).range(10_000..=1_000_000))]
        bitrate: Option<u32>,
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
            let bitrate = bitrate
                .or(p.dronecan().map(|d| d.bitrate))
                .unwrap_or(1_000_000);
            let (load, warn_at) = match (p.dbc(), p.dronecan()) {
                (_, Some(dc)) => {
                    print!("{}", dc.busload_table(bitrate));
                    (dc.bus_load(bitrate), 0.4)
                }
                (Ok(d), None) => {
                    print!("{}", gateway::bus::dbc_tool::busload(&d.db, bitrate));
                    (dbc::busload::bus_load(&d.db, bitrate).load, 0.5)
                }
                (Err(e), None) => return Err(e.into()),
            };
            if load > 1.0 {
                bail!(
                    "profile {}: the bus cannot carry these messages at {bitrate} bit/s ({:.1} % load); lower the cycle rates or raise the bit rate",
                    file.display(),
                    load * 100.0
                );
            }
            if load > warn_at {
                eprintln!(
                    "warning: {:.1} % worst-case bus load at {bitrate} bit/s: above {:.0} % the lowest-priority frames wait (keep it under 40 %, see README)",
                    load * 100.0,
                    warn_at * 100.0
                );
            }
            println!("profile {} is valid", file.display());
            Ok(())
        }
    }
}
