//! `hil mission show FILE`: a mission file's legs, resolved about its home
//! (local and geodetic), and a PNG of the plan.

use std::path::PathBuf;

use anyhow::{Context, Result};
use gateway::profile::mission_file::{MissionFile, describe};

/// `hil mission` commands.
#[derive(clap::Args, Debug)]
pub struct MissionCmd {
    #[command(subcommand)]
    cmd: MissionSub,
}

#[derive(clap::Subcommand, Debug)]
enum MissionSub {
    /// Print the legs (north/east of home and lat/lon, altitudes, lengths) and write a PNG of the plan.
    Show {
        /// The mission file.
        file: PathBuf,
        /// Where to draw the plan [default: FILE with the extension .png].
        #[arg(long)]
        png: Option<PathBuf>,
    },
}

/// Runs `hil mission`.
pub fn run(a: MissionCmd) -> Result<()> {
    match a.cmd {
        MissionSub::Show { file, png } => {
            let label = file.display().to_string();
            let text = std::fs::read_to_string(&file)
                .with_context(|| format!("reading mission file {label}"))?;
            let mf = MissionFile::parse(&text, &label)?;
            let resolved = mf.resolve(&label, mf.home)?;
            if !mf.name.is_empty() {
                println!("mission {}", mf.name);
            }
            for l in describe(&resolved) {
                println!("{l}");
            }
            let png = png.unwrap_or_else(|| file.with_extension("png"));
            gateway::out::plots::mission_plan(&png, &resolved.mission, &mf.name)
                .context("drawing the plan")?;
            println!("wrote {}", png.display());
            Ok(())
        }
    }
}
