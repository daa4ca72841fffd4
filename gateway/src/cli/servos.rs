//! `hil servos`: the profile's servos as independent CAN nodes, a stand-in
//! for vendor servos on a HIL bench.

use anyhow::{Context, Result, bail};
use gateway::node::servo_node::ServoModel;
use gateway::process::servos::{ServosOptions, run_servos};
use gateway::profile::hardware::Hardware;

use super::ProfileArgs;

/// `hil servos` options.
#[derive(clap::Args, Debug)]
pub struct ServosArgs {
    /// CAN interface (e.g. vcan0).
    #[arg(long, value_parser = super::parse_iface)]
    can: String,
    /// The airframe whose servos to emulate (its DBC, bus map and servo calibration) [default: the bench].
    #[arg(long)]
    profile: Option<std::path::PathBuf>,
    /// The servos to emulate: surface names separated by commas, or all [default: the profile's `[hil] hardware` servos].
    #[arg(long, value_name = "LIST")]
    surfaces: Option<Hardware>,
    /// Servo model file (TOML: rate_limit_dps, bandwidth_hz, deadband_deg, backlash_deg, feedback_hz, quantisation_deg, latency_ms, noise_deg; omitted fields keep a typical digital servo's values).
    #[arg(long)]
    model: Option<std::path::PathBuf>,
    /// Seed of the feedback noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stop after this many seconds.
    #[arg(long, default_value_t = 600.0, value_parser = super::parse_seconds)]
    duration: f64,
    /// SCHED_FIFO priority (1..99).
    #[arg(long, default_value_t = 70, value_parser = clap::value_parser!(i32).range(1..=99))]
    priority: i32,
    /// Do not read `stuck SURFACE DEG`, `free SURFACE`, `silent SURFACE`, `resume SURFACE` from standard input.
    #[arg(long)]
    no_stdin: bool,
}

/// Runs `hil servos` and prints how it ended.
pub fn run(a: ServosArgs) -> Result<()> {
    let model = match &a.model {
        Some(p) => ServoModel::load(p).map_err(anyhow::Error::msg)?,
        None => ServoModel::default(),
    };
    let profile = ProfileArgs {
        profile: a.profile,
        mission: None,
    }
    .load()?;
    let surfaces = a.surfaces.unwrap_or(profile.hardware).surfaces;
    if surfaces == 0 {
        bail!(
            "no servo to emulate: {} (give --surfaces LIST: left_aileron, right_aileron, elevator, rudder, or all; the ESC is not emulated by `hil servos`)",
            if a.surfaces.is_some() {
                "--surfaces names no servo"
            } else {
                "the profile names no hardware servo ([hil] hardware)"
            }
        );
    }
    let extra = surfaces & !profile.hardware.surfaces;
    if extra != 0 {
        eprintln!(
            "servos: warning: {} not hardware in {}: the plant emulates {} as well, so two nodes will answer (give `hil plant --hardware` the same list)",
            Hardware {
                surfaces: extra,
                esc: false
            }
            .describe(),
            profile.file,
            if extra.count_ones() == 1 {
                "it"
            } else {
                "them"
            }
        );
    }
    eprintln!(
        "servos: emulating {} of {} ({:.0} °/s, {:.0} Hz, deadband {:.2}°, play {:.2}°, latency {:.1} ms); type `stuck SURFACE DEG`, `free SURFACE`, `silent SURFACE`, `resume SURFACE`",
        Hardware {
            surfaces,
            esc: false
        }
        .describe(),
        profile.spec.name,
        model.rate_limit_dps,
        model.bandwidth_hz,
        model.deadband_deg,
        model.backlash_deg,
        model.latency_ms
    );
    let o = ServosOptions {
        can: a.can,
        profile,
        surfaces,
        model,
        seed: a.seed,
        duration: a.duration,
        priority: a.priority,
        stdin_commands: !a.no_stdin,
        stop: super::signals::stop_flag(),
    };
    let r = run_servos(&o).context("servos")?;
    println!(
        "servos: {} after {:.1} s; commands rx {} accepted {} e2e errors {}",
        r.reason,
        r.seconds,
        r.rx.frames,
        r.rx.accepted,
        r.rx.e2e.errors()
    );
    Ok(())
}
