//! `hil plant`: the simulated aircraft as the bench's CAN nodes.

use anyhow::{Context, Result, bail};
use gateway::process::plant::{PlantOptions, run_plant};
use plant_sim::{Fault, WindConfig};

use super::ProfileArgs;

/// `hil plant` options.
#[derive(clap::Args, Debug)]
pub struct PlantArgs {
    /// CAN interface (e.g. vcan0).
    #[arg(long, value_parser = super::parse_iface)]
    can: String,
    /// The airframe to emulate (its DBC and bus map or DroneCAN nodes, servos, home, safety switch) [default: the bench].
    #[arg(long)]
    profile: Option<std::path::PathBuf>,
    /// Fault spec (repeatable), CHANNEL:KIND[:VALUE][@T]; more can be typed on stdin as `fault SPEC`.
    #[arg(long)]
    fault: Vec<String>,
    /// Wind spec.
    #[arg(long, default_value = "none")]
    wind: String,
    /// Seed of every random process of the plant.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stop after this many seconds.
    #[arg(long, default_value_t = 600.0, value_parser = super::parse_seconds)]
    duration: f64,
    /// SCHED_FIFO priority (1..99).
    #[arg(long, default_value_t = 70, value_parser = clap::value_parser!(i32).range(1..=99))]
    priority: i32,
    /// Do not read `fault SPEC` and `safety on|off` commands from standard input.
    #[arg(long)]
    no_stdin: bool,
}

/// Runs `hil plant` and prints how it ended.
pub fn run(a: PlantArgs) -> Result<()> {
    let faults = a
        .fault
        .iter()
        .map(|f| f.parse::<Fault>())
        .collect::<Result<Vec<_>, _>>()
        .context("--fault")?;
    let wind: WindConfig = a.wind.parse().context("--wind")?;
    let profile = ProfileArgs {
        profile: a.profile,
        mission: None,
    }
    .load()?;
    let o = PlantOptions {
        can: a.can,
        profile,
        faults,
        wind,
        seed: a.seed,
        duration: a.duration,
        priority: a.priority,
        stdin_commands: !a.no_stdin,
        stop: super::signals::stop_flag(),
    };
    let r = run_plant(&o).context("plant")?;
    println!(
        "plant: {} at sim time {:.1} s; commands rx {} accepted {} e2e errors {}; caught-up steps {}",
        r.reason,
        r.sim_time,
        r.rx.frames,
        r.rx.accepted,
        r.rx.e2e.errors(),
        r.caught_up
    );
    if r.crashed {
        bail!("the aircraft crashed");
    }
    Ok(())
}
