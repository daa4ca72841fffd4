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
    /// Do not read `fault SPEC`, `safety on|off` and (DroneCAN) `heartbeat NODE_ID on|off` commands from standard input.
    #[arg(long)]
    no_stdin: bool,
    /// Hardware in the loop: the devices that are real on the bench (left_aileron, right_aileron, elevator, rudder, esc, all, or none), overriding the profile's `[hil] hardware`. The plant stops emulating them and flies on the servos' measured positions; needs the explicit arming policy.
    #[arg(long, value_name = "LIST")]
    hardware: Option<gateway::profile::hardware::Hardware>,
    /// Write the truth here: timeseries.csv (the true state at 50 Hz) and metrics.json (J_Φ, J_Θ, J_traj and J_xtrack judged from the truth at each of the gateway's setpoint frames, as lockstep judges, DBC buses; the commands' age; `launch_tick`, the schedule tick the catapult fired on, for `hil fly --launch-tick`).
    #[arg(long)]
    out: Option<std::path::PathBuf>,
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
    let profile = match a.hardware {
        Some(hw) => profile.with_hardware(hw).context("--hardware")?,
        None => profile,
    };
    if let Some(f) = faults.iter().find(|f| {
        f.channel != plant_sim::Channel::Throttle
            && profile.hardware.surfaces & (1 << f.channel.index()) != 0
    }) {
        bail!(
            "--fault {f}: that surface is hardware in the loop, its faults are the hardware's (`hil servos`: stuck SURFACE DEG, silent SURFACE)"
        );
    }
    if profile.hardware.any() {
        eprintln!(
            "plant: hardware in the loop: {} (not emulated; the plant flies on their reports)",
            profile.hardware.describe()
        );
    }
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
        out: a.out,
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
    if let Some(t) = r.launch_tick {
        println!(
            "plant: launched on tick {t} of its schedule (`hil fly --launch-tick {t}` flies this launch in lockstep)"
        );
    }
    if r.command_age.n > 0 {
        println!(
            "plant: command age (kernel receive stamps) p50 {:.0} µs p99 {:.0} µs max {:.0} µs over {} physics cycles",
            r.command_age.p50_us, r.command_age.p99_us, r.command_age.max_us, r.command_age.n
        );
    }
    if r.truth.window_samples > 0 {
        println!(
            "plant: judged from the truth over {} setpoint frames: J_phi {:.4} rad, J_theta {:.4} rad, J_traj {:.3} m, J_xtrack {:.3} m",
            r.truth.window_samples,
            r.truth.j_phi,
            r.truth.j_theta,
            r.truth.j_traj,
            r.truth.j_xtrack
        );
    }
    for h in &r.hardware {
        println!(
            "plant: hardware {}: feedback age p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms over {} steps; silent {} time(s)",
            h.surface,
            h.age.p50_us / 1e3,
            h.age.p99_us / 1e3,
            h.age.max_us / 1e3,
            h.age.n,
            h.silences
        );
    }
    if r.crashed {
        bail!("the aircraft crashed");
    }
    Ok(())
}
