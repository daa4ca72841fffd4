//! `hil mission show FILE`: a mission file's legs, resolved about its home
//! (local and geodetic), and a PNG of the plan.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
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
        /// Where to draw the plan (a .png file; an existing one is replaced, a symlink there removed, not followed) [default: STEM-plan.png in the current directory].
        #[arg(long)]
        png: Option<PathBuf>,
    },
}

/// Runs `hil mission`.
pub fn run(a: MissionCmd) -> Result<()> {
    match a.cmd {
        MissionSub::Show { file, png } => {
            let label = file.display().to_string();
            let text = gateway::profile::read_text(&file, "cannot read the mission")?;
            let mf = MissionFile::parse(&text, &label)?;
            let resolved = mf.resolve(&label, mf.home)?;
            if !mf.name.is_empty() {
                println!("mission {}", mf.name);
            }
            for l in describe(&resolved) {
                println!("{l}");
            }
            let png = match png {
                Some(p) => p,
                None => {
                    let stem = file
                        .file_stem()
                        .map_or("mission".into(), |s| s.to_string_lossy());
                    PathBuf::from(format!("{stem}-plan.png"))
                }
            };
            check_png(&png, &file)?;
            gateway::out::plots::mission_plan(&png, &resolved.mission, &mf.name)
                .context("drawing the plan")?;
            println!("wrote {}", png.display());
            Ok(())
        }
    }
}

/// The plan's path: a `.png` in an existing directory, not the mission
/// file itself; a symlink there is removed rather than followed.
fn check_png(png: &std::path::Path, mission: &std::path::Path) -> Result<()> {
    if !png
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        bail!(
            "--png {}: the plan is a PNG image; name a .png file",
            png.display()
        );
    }
    let parent = png.parent().filter(|p| !p.as_os_str().is_empty());
    if let Some(dir) = parent
        && !dir.is_dir()
    {
        bail!(
            "--png {}: the directory {} does not exist",
            png.display(),
            dir.display()
        );
    }
    if let (Ok(a), Ok(b)) = (png.canonicalize(), mission.canonicalize())
        && a == b
    {
        bail!("--png {}: that is the mission file itself", png.display());
    }
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(a), Ok(b)) = (std::fs::metadata(png), std::fs::metadata(mission))
            && a.dev() == b.dev()
            && a.ino() == b.ino()
        {
            bail!(
                "--png {}: that is the mission file itself (a hard link)",
                png.display()
            );
        }
    }
    match std::fs::symlink_metadata(png) {
        Ok(m) if m.file_type().is_symlink() => std::fs::remove_file(png)
            .with_context(|| format!("--png {}: removing the symlink there", png.display()))?,
        Ok(m) if m.is_dir() => bail!("--png {}: that is a directory", png.display()),
        _ => {}
    }
    // A file that cannot be created is said now, in words.
    std::fs::File::create(png)
        .with_context(|| format!("--png {}: cannot create it", png.display()))?;
    Ok(())
}
