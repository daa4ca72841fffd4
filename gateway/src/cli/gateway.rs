//! `hil gateway`: the autopilot as the real-time CAN node.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use gateway::process::gateway::{GatewayOptions, GatewayOutcome, Trigger, run_gateway};

use super::{AdaptArgs, ParamsArg, ProfileArgs, RtArgs, ZenohArgs};

/// `hil gateway` options.
#[derive(clap::Args, Debug)]
pub struct GatewayArgs {
    /// CAN interface (e.g. vcan0, can0).
    #[arg(long, value_parser = super::parse_iface)]
    can: String,
    #[command(flatten)]
    params: ParamsArg,
    #[command(flatten)]
    adapt: AdaptArgs,
    #[command(flatten)]
    profile: ProfileArgs,
    /// Loiter time on the circle in seconds instead of the mission's (shorter for bench tests).
    #[arg(long, value_parser = super::parse_seconds)]
    loiter_seconds: Option<f64>,
    /// Control rate (Hz, 10..2000). With `--trigger sensors`, the rate the sensors are expected at (the watchdog's period).
    #[arg(long, default_value_t = 250.0)]
    rate: f64,
    /// What starts a control step: `timer` (the gateway's own periodic timer at --rate) or `sensors` (each new gyro and attitude sample, as PX4 runs its rate loop; a watchdog steps on time, counted, if a sample is 1.5 periods late).
    #[arg(long, value_enum, default_value_t = Trigger::default())]
    trigger: Trigger,
    #[command(flatten)]
    rt: RtArgs,
    /// End the run this many seconds after arming (it disarms: surfaces to trim, ESC to zero; mind it on a real airframe) [default: from the mission: twice its still-air duration plus 2 min, at least 400 s; 0: no limit].
    #[arg(long, value_parser = super::parse_seconds)]
    max_time: Option<f64>,
    /// Give up if not armed after this many seconds [default: 10 with automatic arming, 600 with explicit arming].
    #[arg(long, value_parser = super::parse_seconds)]
    arm_timeout: Option<f64>,
    /// Output directory (metrics.json, gateway.json, timeseries.csv).
    #[arg(long, default_value = "out/gateway")]
    out: PathBuf,
    /// No progress lines.
    #[arg(long)]
    quiet: bool,
    /// Do not publish zenoh telemetry.
    #[arg(long)]
    no_telemetry: bool,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// MAVLink telemetry for a ground station: udpout:HOST:PORT (e.g. udpout:127.0.0.1:14550, where QGroundControl listens) or udpin:HOST:PORT. Read-only: commands are refused.
    #[arg(long, value_name = "URL", value_parser = super::parse_mavlink_url)]
    mavlink: Option<String>,
    /// Hardware in the loop: the devices that are real on the bench (as `hil plant --hardware`), overriding the profile's `[hil] hardware`. In any HIL session the real ESC is held at the profile's `esc_bench_throttle` (0: not even armed; DroneCAN: a RawCommand of 0) while the simulated motor flies on the autopilot's throttle; `esc` among them means the ESC on the bus is real.
    #[arg(long, value_name = "LIST")]
    hardware: Option<gateway::profile::hardware::Hardware>,
}

/// Runs `hil gateway` and prints its summary.
pub fn run(a: GatewayArgs) -> Result<()> {
    if !(a.rate.is_finite() && (10.0..=2000.0).contains(&a.rate)) {
        bail!("--rate must be within 10..2000 Hz, got {}", a.rate);
    }
    let mut profile = a.profile.load()?;
    if a.trigger == Trigger::Sensors
        && let Some(period) = sensor_period(&profile)
        && (a.rate * period - 1.0).abs() > 0.01
    {
        bail!(
            "--trigger sensors steps on each gyro and attitude sample, which this profile sends every {:.1} ms: give --rate {:.0} (the watchdog's and the skipped-period count's period), not {}",
            period * 1e3,
            1.0 / period,
            a.rate
        );
    }
    if let Some(t) = a.loiter_seconds {
        profile = profile.with_loiter_seconds(t)?;
    }
    if let Some(hw) = a.hardware {
        profile = profile.with_hardware(hw).context("--hardware")?;
    }
    if profile.hardware.any() {
        eprintln!(
            "hardware in the loop: {}; the real ESC is held at {:.0} % throttle{}",
            profile.hardware.describe(),
            profile.spec.hil.esc_bench_throttle * 100.0,
            if profile.spec.hil.esc_bench_throttle > 0.0 {
                " (the profile's esc_bench_throttle: mind the propeller)"
            } else {
                " and disarmed"
            }
        );
    }
    let explicit = profile.explicit_arming();
    if profile.spec.example {
        eprintln!(
            "note: {} is an EXAMPLE profile: its calibration and limits are not your airframe's",
            profile.file
        );
    }
    let arm_timeout = a.arm_timeout.unwrap_or(if explicit { 600.0 } else { 10.0 });
    let arm_request = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    if explicit {
        let flag = arm_request.clone();
        std::thread::spawn(move || read_arm_commands(&flag));
        eprintln!(
            "profile {}: explicit arming; surfaces stay still and the ESC at zero until every servo answers and `arm` is typed{}",
            profile.spec.name,
            if profile.safety_switch.is_some() {
                " or the safety switch is pressed"
            } else {
                ""
            }
        );
    }
    let profile_mission = profile.mission;
    let o = GatewayOptions {
        can: a.can,
        params: a.adapt.apply(a.params.load()?),
        profile,
        arm_request,
        rate_hz: a.rate,
        trigger: a.trigger,
        priority: a.rt.priority,
        cpu: a.rt.cpu,
        max_time: a
            .max_time
            .unwrap_or_else(|| gateway::profile::mission_file::time_limit(&profile_mission)),
        arm_timeout,
        out: a.out.clone(),
        progress: !a.quiet,
        telemetry: (!a.no_telemetry).then(|| a.zenoh.telemetry()),
        mavlink: a.mavlink.clone(),
        stop: super::signals::stop_flag(),
    };
    let r = run_gateway(&o).context("gateway")?;
    print_summary(&r);
    println!("{}; {} — wrote {}", r.reason, r.disarm, a.out.display());
    if !r.completed {
        bail!("mission not completed: {}", r.reason);
    }
    Ok(())
}

/// The period (s) of the profile's slower trigger channel (gyro or
/// attitude), if the profile gives one.
fn sensor_period(profile: &gateway::profile::Profile) -> Option<f64> {
    use gateway::node::control_path::TRIGGER_CHANNELS;
    use gateway::profile::Bus;
    match &profile.bus {
        Bus::Dbc(d) => TRIGGER_CHANNELS
            .iter()
            .filter_map(|c| d.map.route(*c))
            .filter_map(|r| d.db.messages.get(r.message)?.cycle_ms)
            .map(|ms| ms * 1e-3)
            .reduce(f64::max),
        Bus::DroneCan(dc) => TRIGGER_CHANNELS
            .iter()
            .filter_map(|c| dc.period_of(*c))
            .reduce(f64::max),
    }
}

/// Reads `arm` lines from standard input and raises the arm request; the
/// control thread takes it (refused while a servo's feedback is not live).
fn read_arm_commands(flag: &std::sync::atomic::AtomicBool) {
    gateway::process::each_stdin_line(|l| match l {
        "arm" => flag.store(true, std::sync::atomic::Ordering::Relaxed),
        "" => {}
        other => {
            eprintln!("unknown command `{other}` (expected: arm; Ctrl-C disarms and stops)")
        }
    });
}

fn print_summary(r: &GatewayOutcome) {
    if let Some(m) = &r.mavlink {
        eprintln!("{}", super::mavlink_summary(m));
    }
    for w in &r.rt.warnings {
        eprintln!("warning: {w}");
    }
    println!("{}", gateway::out::report::metrics_line(&r.metrics));
    let (w, c, i) = (&r.timing.wake, &r.timing.compute, &r.timing.interval);
    println!(
        "loop ({:?} trigger): wake p50 {:.0} µs p99 {:.0} µs max {:.0} µs; compute p50 {:.0} µs p99 {:.0} µs; interval {:.0}..{:.0} µs; overruns {}; watchdog steps {}; telemetry dropped {}",
        r.latency.trigger,
        w.p50_us,
        w.p99_us,
        w.max_us,
        c.p50_us,
        c.p99_us,
        i.min_us,
        i.max_us,
        r.timing.overruns,
        r.timing.watchdog,
        r.telemetry_dropped
    );
    let (a, s2c) = (&r.latency.sample_age, &r.latency.sensor_to_command);
    println!(
        "latency (kernel receive stamps): sample age p50 {:.0} µs p99 {:.0} µs max {:.0} µs; sensor to command p50 {:.0} µs p99 {:.0} µs max {:.0} µs",
        a.p50_us, a.p99_us, a.max_us, s2c.p50_us, s2c.p99_us, s2c.max_us
    );
    let (rx, e2e, sup) = (&r.rx, &r.rx.e2e, &r.supervisor);
    println!(
        "bus: rx {} accepted {} unknown-id {} wrong-length {} e2e crc {} repeated {} wrong-sequence {} lost {}; failsafe entries {} recoveries {}; faulty surfaces {:04b}",
        rx.frames,
        rx.accepted,
        rx.unknown_id,
        rx.wrong_length,
        e2e.crc_error,
        e2e.repeated,
        e2e.wrong_sequence,
        e2e.lost_frames,
        sup.failsafe_entries,
        sup.recoveries,
        sup.faulty
    );
    let s = &r.saturation;
    println!(
        "output: {} commanded cycles; at a deflection limit {:?}, rate-limited {:?} (cycles per surface: LA RA EL RU)",
        s.cycles, s.at_limit, s.rate_limited
    );
}
