//! `hil latency`: the real-time loop's wake-up latency without CAN.

use anyhow::{Context, Result, bail};
use gateway::process::latency::{LatencyOptions, run_latency};

use super::{RtArgs, ZenohArgs};

/// `hil latency` options.
#[derive(clap::Args, Debug)]
pub struct LatencyArgs {
    /// Duration (s).
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Loop rate (Hz, 10..10000).
    #[arg(long, default_value_t = 250.0)]
    rate: f64,
    #[command(flatten)]
    rt: RtArgs,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Also publish zenoh telemetry from a separate thread (as the gateway does).
    #[arg(long)]
    telemetry: bool,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// Runs `hil latency` and prints the report.
pub fn run(a: LatencyArgs) -> Result<()> {
    if !(a.seconds.is_finite() && (0.1..=86_400.0).contains(&a.seconds)) {
        bail!("--seconds must be within 0.1..86400 s, got {}", a.seconds);
    }
    if !(10.0..=10_000.0).contains(&a.rate) {
        bail!("--rate must be within 10..10000 Hz, got {}", a.rate);
    }
    let o = LatencyOptions {
        seconds: a.seconds,
        rate_hz: a.rate,
        priority: a.rt.priority,
        cpu: a.rt.cpu,
        telemetry: a.telemetry.then(|| a.zenoh.telemetry()),
        stop: super::signals::stop_flag(),
    };
    let (setup, r) = run_latency(&o).context("latency loop")?;
    if let Some(sig) = super::signals::stop_signal() {
        eprintln!(
            "stopped by {} after {} cycles",
            super::signals::name(sig),
            r.wake.n
        );
    }
    for w in &setup.warnings {
        eprintln!("warning: {w}");
    }
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "{} cycles at {} Hz: wake-up latency p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; compute p50 {:.0} µs, p99 {:.0} µs; overruns {}",
            r.wake.n,
            a.rate,
            r.wake.p50_us,
            r.wake.p99_us,
            r.wake.max_us,
            r.compute.p50_us,
            r.compute.p99_us,
            r.overruns
        );
    }
    Ok(())
}
