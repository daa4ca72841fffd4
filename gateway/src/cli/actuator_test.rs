//! `hil actuator-test`: move each surface of a real airframe in slow ramps
//! and report, per surface, live feedback, direction, range and lag.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use dbc::Surface;
use gateway::process::actuator_test::{ActuatorTestOptions, run_actuator_test};

/// `hil actuator-test` options.
#[derive(clap::Args, Debug)]
pub struct ActuatorTestArgs {
    /// CAN interface (e.g. can0, vcan0).
    #[arg(long, value_parser = super::parse_iface)]
    can: String,
    /// The airframe profile (its DBC, bus map and calibration: the limits the test stays inside).
    #[arg(long)]
    profile: PathBuf,
    /// Test only this surface (left_aileron, right_aileron, elevator, rudder); repeatable.
    #[arg(long)]
    surface: Vec<String>,
    /// Move the one --surface to this deflection (deg, inside its limits) and back, instead of the sweep to both limits.
    #[arg(long, allow_hyphen_values = true)]
    deg: Option<f64>,
    /// Ramp rate (deg/s), capped by each surface's max_rate_dps.
    #[arg(long, default_value_t = 30.0)]
    rate: f64,
    /// Share of each limit the sweep reaches (0.1..1).
    #[arg(long, default_value_t = 0.8)]
    fraction: f64,
    /// Also write the report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Runs `hil actuator-test`; fails if a surface is reversed, does not
/// move, or has no live feedback.
pub fn run(a: ActuatorTestArgs) -> Result<()> {
    let profile = gateway::profile::Profile::load(&a.profile)
        .with_context(|| format!("loading profile {}", a.profile.display()))?;
    let surfaces = a
        .surface
        .iter()
        .map(|s| {
            Surface::from_name(s).with_context(|| {
                format!(
                    "--surface {s}: not a surface (left_aileron, right_aileron, elevator, rudder)"
                )
            })
        })
        .collect::<Result<Vec<_>>>()?;
    if !(a.rate.is_finite() && a.rate > 0.0 && a.rate <= 200.0) {
        bail!("--rate must be within 0..200 °/s, got {}", a.rate);
    }
    if !(0.1..=1.0).contains(&a.fraction) {
        bail!("--fraction must be within 0.1..1, got {}", a.fraction);
    }
    let target = match (a.deg, surfaces.as_slice()) {
        (None, _) => None,
        (Some(d), [s]) => {
            let c = profile.calibration[s.index()];
            let r = d.to_radians();
            if !(d.is_finite() && r >= c.min && r <= c.max) {
                bail!(
                    "--deg {d}: outside {s}'s limits {:.1}..{:.1}° in {}",
                    c.min.to_degrees(),
                    c.max.to_degrees(),
                    a.profile.display()
                );
            }
            Some(r)
        }
        (Some(_), _) => bail!("--deg needs exactly one --surface"),
    };
    preflight(&a, &profile)?;
    if profile.spec.example {
        eprintln!(
            "note: {} is an EXAMPLE profile: its limits are not your airframe's",
            a.profile.display()
        );
    }
    eprintln!(
        "actuator test on {}: surfaces move one at a time inside their limits; keep clear of the control surfaces and the propeller; Ctrl-C returns them to trim",
        a.can
    );
    let o = ActuatorTestOptions {
        can: a.can,
        profile,
        surfaces,
        target,
        ramp_rate: a.rate.to_radians(),
        fraction: a.fraction,
        stop: super::signals::stop_flag(),
    };
    let r = run_actuator_test(&o).context("actuator test")?;
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    print_report(&r);
    if let Some(path) = &a.json {
        gateway::out::report::write_json(path, &r)?;
    }
    if r.stopped {
        bail!("stopped: surfaces returned to trim");
    }
    let bad: Vec<&str> = r
        .surfaces
        .iter()
        .filter(|s| !s.ok())
        .map(|s| s.surface.as_str())
        .collect();
    if !bad.is_empty() {
        bail!(
            "check {}: a reversed surface needs its `direction` (and `feedback_direction`) flipped in the profile, one without feedback its wiring, node and bus map",
            bad.join(", ")
        );
    }
    println!("every surface tested follows its command");
    Ok(())
}

/// The per-surface table.
fn print_report(r: &gateway::process::actuator_test::ActuatorTestReport) {
    println!(
        "{:<14} {:>9} {:>11} {:>17} {:>17} {:>7} {:>9}",
        "surface", "feedback", "direction", "commanded °", "reached °", "lag ms", "rms err °"
    );
    for s in &r.surfaces {
        println!(
            "{:<14} {:>8.0}% {:>11} {:>8.1}..{:<8.1} {:>8.1}..{:<8.1} {:>7} {:>9}",
            s.surface,
            s.feedback_live * 100.0,
            format!("{:?}", s.direction).to_lowercase(),
            s.commanded_deg[0],
            s.commanded_deg[1],
            s.reached_deg[0],
            s.reached_deg[1],
            s.lag_ms.map_or("—".into(), |l| format!("{l:.0}")),
            s.rms_error_deg.map_or("—".into(), |e| format!("{e:.2}")),
        );
    }
}

/// What is checked before anything moves: the report's path, and whether
/// the ESC can be watched at all.
fn preflight(a: &ActuatorTestArgs, profile: &gateway::profile::Profile) -> Result<()> {
    if let Some(path) = &a.json {
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
        let same = |a: &std::path::Path, b: &std::path::Path| matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y);
        if same(path, &a.profile) {
            bail!("--json {}: that is the profile itself", path.display());
        }
        if path.is_dir() || dir.is_some_and(|d| !d.is_dir()) {
            bail!(
                "--json {}: not a file in an existing directory",
                path.display()
            );
        }
    }
    let d = profile.dbc().context(
        "hil actuator-test moves DBC servos only; with a DroneCAN airframe use `hil dronecan encode` and cansend",
    )?;
    if d.map.route(dbc::Channel::EscStatus).is_none() && d.map.route(dbc::Channel::EscRpm).is_none()
    {
        eprintln!(
            "warning: the bus map routes neither esc.status nor esc.rpm: the test cannot see whether the ESC is armed; remove the propeller"
        );
    }
    Ok(())
}
