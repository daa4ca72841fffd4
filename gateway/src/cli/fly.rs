//! `hil fly`: one lockstep mission, its logs, metrics and plots.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use gateway::bus::port::RxFrame;
use gateway::out::flight_logs::{FlightLogs, prepare_out_dir};
use gateway::out::report;
use gateway::out::ulog::UlogMeta;
use gateway::record::FlightRecord;
use gateway::sim::lockstep::{
    CONTROL_HZ, Exchange, FlightSink, RunnerOptions, fly_with, normalise_by_reference,
};
use gateway::sim::scenario::RunSpec;
use gateway::telemetry::mavlink::{MavlinkConfig, MavlinkTelemetry};
use gateway::telemetry::publisher::{StatsView, TelemetryPublisher};
use plant_sim::{Fault, WindConfig};

use super::{AdaptArgs, ExchangeArg, ParamsArg, ProfileArgs, ZenohArgs};

/// `hil fly` options.
#[derive(clap::Args, Debug)]
pub struct FlyArgs {
    #[command(flatten)]
    adapt: AdaptArgs,
    /// Actuator fault, CHANNEL:KIND[:VALUE][@T], e.g. left_aileron:stuck:5 (grammar in the README; a bad spec prints it).
    #[arg(long)]
    fault: Option<String>,
    /// Wind: none | SPEED@FROM | SPEED@FROM,light|moderate | light | moderate.
    #[arg(long, default_value = "none")]
    wind: String,
    /// Seed of every random process of the plant.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    params: ParamsArg,
    #[command(flatten)]
    profile: ProfileArgs,
    /// Loiter time on the circle (s) instead of the mission's.
    #[arg(long, value_parser = super::parse_seconds)]
    loiter_seconds: Option<f64>,
    /// Output directory (metrics.json, timeseries.csv, plots).
    #[arg(long, default_value = "out/fly")]
    out: PathBuf,
    /// Skip the PNG plots.
    #[arg(long)]
    no_plots: bool,
    /// Rate of timeseries.csv and the flight log's topics (Hz, 1..250; 250 = every control step).
    #[arg(long, default_value_t = 50.0)]
    record_hz: f64,
    /// How controller and plant exchange values: CAN frames through the profile's protocol (DBC and bus map, or DroneCAN), or direct calls (no bus: no flight.candump).
    #[arg(long, value_enum, default_value_t = ExchangeArg::Frames)]
    exchange: ExchangeArg,
    /// Fly at wall-clock speed and publish zenoh telemetry (for `hil monitor`).
    #[arg(long)]
    realtime: bool,
    /// Fly the control steps after this physics step (0..3) of each 4 ms control period instead of after its last (3). On the bench DBC the plant sends the gyro after step 0 and the attitude after step 1, so 1 is where `hil gateway --trigger sensors` steps; other DBCs place their frames by their message order. The real-time path's delays in lockstep (ARCHITECTURE: "Lockstep and real time").
    #[arg(long, value_name = "STEP", value_parser = clap::value_parser!(u64).range(0..=3))]
    control_phase: Option<u64>,
    /// Fly with the catapult firing on this tick of the plant's transmit schedule, taken modulo the schedule's period (what `hil plant --out` reports as `launch_tick` in its metrics.json), so that lockstep flies a real-time flight's phase of the GNSS fixes against the launch. The control phase follows from it: the launch falls one physics step after a control step, so the control steps run after physics step (TICK − 1) mod 4.
    #[arg(long, value_name = "TICK", conflicts_with = "control_phase")]
    launch_tick: Option<u64>,
    /// The devices flown as hardware (on `hil servos`' stand-ins, in lockstep), overriding the profile's `[hil] hardware`: left_aileron, right_aileron, elevator, rudder, esc, all, or none (a HIL profile flown all-emulated, to compare).
    #[arg(long, value_name = "LIST")]
    hardware: Option<gateway::profile::hardware::Hardware>,
    /// A HIL profile: a command typed into the stand-in servos at sim time T (s, from the launch: T = 0 acts during the pre-arm servo check too), as into `hil servos`, e.g. `40:stuck left_aileron 10`, `40:silent elevator`, `41:resume elevator` (at most 4; hardware surfaces only).
    #[arg(long = "servo-event", value_name = "T:COMMAND", value_parser = parse_servo_event)]
    servo_events: Vec<(f64, gateway::node::servo_node::ServoCommand)>,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// With --realtime: MAVLink telemetry for a ground station, udpout:HOST:PORT (e.g. udpout:127.0.0.1:14550, where QGroundControl listens) or udpin:HOST:PORT. Read-only: commands are refused.
    #[arg(long, value_name = "URL", requires = "realtime", value_parser = super::parse_mavlink_url)]
    mavlink: Option<String>,
}

/// `hil fly`'s sink: streams the recorded samples and the bus frames to
/// the flight logs and, with `--realtime`, publishes telemetry.
struct FlySink {
    logs: FlightLogs,
    every: u64,
    k: u64,
    telemetry: Option<(TelemetryPublisher, StatsView)>,
    mavlink: Option<MavlinkTelemetry>,
    /// The status last published (the zenoh status and faults follow it).
    status: Option<gateway::record::RecordStatus>,
    error: Option<gateway::GatewayError>,
}

/// The zenoh `status` and `faults` of a lockstep flight, from its record.
fn lockstep_stats(stats: &mut StatsView, st: &gateway::record::RecordStatus) {
    stats.status["armed"] = st.armed.into();
    stats.status["failsafe"] = (if st.failsafe {
        "sensor_timeout"
    } else {
        "none"
    })
    .into();
    stats.faults["faulty_surfaces"] = st.faulty.into();
    stats.faults["plant_faults"] = st.plant_faults.into();
    stats.faults["hardware_silent"] = st.hw_silent.into();
}

impl FlightSink for &mut FlySink {
    fn sample(&mut self, s: &FlightRecord) {
        if let Some((tp, stats)) = self.telemetry.as_mut() {
            if self.status != Some(s.status) {
                self.status = Some(s.status);
                lockstep_stats(stats, &s.status);
            }
            tp.publish(s, stats);
        }
        if let Some(m) = self.mavlink.as_mut() {
            m.push(s);
        }
        if self.error.is_none()
            && let Err(e) = self.logs.step(s, self.k.is_multiple_of(self.every))
        {
            self.error = Some(e);
        }
        self.k += 1;
    }

    fn frames(&mut self, frames: &[RxFrame]) {
        if self.error.is_none()
            && let Err(e) = self.logs.frames(frames)
        {
            self.error = Some(e);
        }
    }
}

/// Opens the zenoh publisher of `--realtime` (before anything is flown).
fn open_telemetry(a: &FlyArgs, spec: &RunSpec) -> Result<Option<(TelemetryPublisher, StatsView)>> {
    if !a.realtime {
        return Ok(None);
    }
    let tp = TelemetryPublisher::open(a.zenoh.telemetry())?;
    let stats = StatsView {
        status: serde_json::json!({"armed": true, "failsafe": "none", "source": "lockstep"}),
        faults: serde_json::json!({"active": spec.fault.map(|f| f.to_string())}),
        ..Default::default()
    };
    Ok(Some((tp, stats)))
}

/// Runs `hil fly`.
pub fn run(a: FlyArgs) -> Result<()> {
    if !(1.0..=250.0).contains(&a.record_hz) {
        bail!("--record-hz must be within 1..250 Hz, got {}", a.record_hz);
    }
    // One sample every n control steps (250 Hz / n).
    let every = (CONTROL_HZ / a.record_hz).round().max(1.0);
    let fault: Option<Fault> = a
        .fault
        .as_deref()
        .map(str::parse)
        .transpose()
        .context("--fault")?;
    let wind: WindConfig = a.wind.parse().context("--wind")?;
    let base = a.adapt.apply(a.params.load()?);
    let mut profile = a.profile.load()?;
    if let Some(hw) = a.hardware {
        profile = profile.with_hardware(hw).context("--hardware")?;
    }
    if let Some(t) = a.loiter_seconds {
        profile = profile.with_loiter_seconds(t)?;
    }
    let exchange = Exchange::from(a.exchange);
    if (a.control_phase.is_some() || a.launch_tick.is_some()) && exchange == Exchange::Direct {
        bail!(
            "--control-phase and --launch-tick place the flight against the plant's sensor frames: --exchange direct has no sensor frames"
        );
    }
    let control_phase = match (a.control_phase, a.launch_tick) {
        (None, None) => None,
        (phase, launch_tick) => Some(gateway::sim::lockstep::ControlPhase {
            after_tick: phase.unwrap_or(3),
            launch_tick,
        }),
    };
    let spec = RunSpec {
        alpha_d: base.alpha_d,
        adaptive: base.adaptive.enabled,
        fault,
        wind,
        max_time: gateway::profile::mission_file::time_limit(&profile.mission),
        ..RunSpec::nominal(a.seed)
    };
    // The parameters against the mission, the telemetry endpoint and then
    // --out are checked before anything is touched or flown.
    controller::Autopilot::new(spec.autopilot_params(&base), profile.mission)
        .context("the autopilot parameters and the mission")?;
    let telemetry = open_telemetry(&a, &spec)?;
    let mavlink = match &a.mavlink {
        Some(url) => Some(
            MavlinkTelemetry::spawn(MavlinkConfig {
                url: url.clone(),
                system_id: 1,
                home: profile.home,
                mission: profile.mission,
                params: spec.autopilot_params(&base),
            })
            .context("--mavlink")?,
        ),
        None => None,
    };
    if let Some(m) = &mavlink {
        eprintln!(
            "MAVLink to {} from {} (read-only); connect QGroundControl there",
            a.mavlink.as_deref().unwrap_or(""),
            m.local_addr()
        );
    }
    let _out_lock = prepare_out_dir(&a.out)?;
    if telemetry.is_some() {
        let z = &a.zenoh;
        eprintln!(
            "publishing hil/{}/* on {} (congestion control: drop); watch with `hil monitor --vehicle {} --zenoh-connect {}`",
            z.vehicle, z.zenoh_listen, z.vehicle, z.zenoh_listen
        );
    }
    let frames = exchange == Exchange::Frames;
    let ulog_meta = UlogMeta {
        has_truth: true,
        start_utc_us: gateway::rt::clock::utc_now_us(),
        notes: vec![
            format!("profile {}, mission {}", profile.file, profile.mission_file),
            format!(
                "RCAC {}, alpha_d {}, seed {}, exchange {exchange:?}",
                if spec.adaptive { "on" } else { "off" },
                spec.alpha_d,
                spec.seed
            ),
            format!(
                "fault {}, wind {}",
                spec.fault.map_or("none".to_string(), |f| f.to_string()),
                a.wind
            ),
        ],
        mission: Some(profile.mission),
        battery: Some(gateway::node::battery_monitor::BatteryConfig::of_profile(
            &profile,
        )),
        ..UlogMeta::new("hil-lockstep", profile.home, spec.autopilot_params(&base))
    };
    let logs = FlightLogs::create(&a.out, ulog_meta, frames.then_some("vcan0"))?;
    let stop = super::signals::stop_flag();
    let mut hil = gateway::sim::lockstep::HilBench::for_profile(Some(&profile), spec.seed);
    if !a.servo_events.is_empty() {
        let Some(h) = hil.as_mut() else {
            bail!(
                "--servo-event needs a HIL profile: no servo of {} is hardware ([hil] hardware, or --hardware)",
                profile.file
            );
        };
        if a.servo_events.len() > h.events.len() {
            bail!("--servo-event: at most {} events", h.events.len());
        }
        for (slot, e) in h.events.iter_mut().zip(&a.servo_events) {
            if !profile.hardware.surface(e.1.surface()) {
                bail!(
                    "--servo-event: {} is not hardware here (the plant emulates it): the stand-ins are {}",
                    e.1.surface().name(),
                    gateway::profile::hardware::Hardware {
                        surfaces: profile.hardware.surfaces,
                        esc: false
                    }
                    .describe()
                );
            }
            *slot = Some(*e);
        }
    }
    let opts = RunnerOptions {
        exchange,
        realtime: a.realtime,
        record_hz: CONTROL_HZ / every,
        stream_frames: frames,
        stop: Some(&stop),
        profile: Some(&profile),
        // a HIL profile's hardware servos are `hil servos`' stand-ins here,
        // on the simulated bus: the HIL bench rehearsed in lockstep
        hil,
        control_phase,
        ..RunnerOptions::default()
    };
    if opts.hil.is_some() {
        eprintln!(
            "hardware in the loop, in lockstep: {} flown on `hil servos`' stand-ins (their default model){}",
            gateway::profile::hardware::Hardware {
                surfaces: profile.hardware.surfaces,
                esc: false
            }
            .describe(),
            if profile.hardware.esc {
                "; the ESC is hardware: nothing emulates its feedback"
            } else {
                ""
            }
        );
    }
    let mut sink = FlySink {
        logs,
        every: every as u64,
        k: 0,
        telemetry,
        mavlink,
        status: None,
        error: None,
    };
    let result = fly_with(&spec, &base, opts, &mut sink).context("flight")?;
    let FlySink {
        logs,
        error,
        mavlink,
        ..
    } = sink;
    if let Some(m) = mavlink {
        eprintln!("{}", super::mavlink_summary(&m.finish()?));
    }
    logs.finish().context("flight logs")?;
    if let Some(e) = error {
        return Err(e).context("flight logs");
    }
    let mut metrics = result.metrics.clone();
    if let Some(sig) = super::signals::stop_signal() {
        metrics.normalise(&result.metrics);
        report::write_json(&a.out.join("metrics.json"), &metrics)?;
        println!("{}", report::metrics_line(&metrics));
        println!("wrote {} (interrupted)", a.out.display());
        bail!(
            "interrupted by {}: the flight was stopped, its logs and run object written (completed: false)",
            super::signals::name(sig)
        );
    }
    // Normalised by the healthy nominal with the same seed and wind.
    normalise_by_reference(
        &mut metrics,
        &spec,
        &base,
        exchange,
        Some(&profile),
        control_phase,
    )
    .context("reference flight")?;
    report::write_json(&a.out.join("metrics.json"), &metrics)?;
    if !a.no_plots {
        gateway::out::plots::flight_plots(&a.out, &result, &base).context("plots")?;
    }
    println!("{}", report::metrics_line(&metrics));
    {
        use gateway::node::servo_check::CheckPhase;
        let check = &result.supervisor.servo_check;
        match check.phase {
            CheckPhase::Passed => eprintln!("servo check passed: {}", check.describe()),
            CheckPhase::Failed => eprintln!("servo check failed: {}", check.describe()),
            _ => {}
        }
    }
    if let Some((tick, period)) = result.launch_tick {
        println!(
            "launch on tick {} of the plant's {period}-tick schedule (tick {tick} of this flight){}; control steps after physics step {} of each control period",
            tick % period,
            a.launch_tick
                .map(|t| format!(", asked {} ({t} modulo {period})", t % period))
                .unwrap_or_default(),
            result.control_after_tick
        );
    }
    println!("wrote {}", a.out.display());
    if let Some(c) = metrics.crash {
        bail!("the aircraft crashed: it {c}");
    }
    if !metrics.completed {
        bail!("the mission was not completed: {}", metrics.why_ended);
    }
    Ok(())
}

/// `T:COMMAND` of `--servo-event`: a sim time (s) and a `hil servos` command.
fn parse_servo_event(s: &str) -> Result<(f64, gateway::node::servo_node::ServoCommand), String> {
    let (t, c) = s
        .split_once(':')
        .ok_or_else(|| format!("`{s}`: expected T:COMMAND, e.g. `40:stuck left_aileron 10`"))?;
    let t: f64 = t
        .trim()
        .parse()
        .ok()
        .filter(|t: &f64| t.is_finite() && *t >= 0.0)
        .ok_or_else(|| format!("`{t}` is not a time in seconds"))?;
    Ok((t, c.parse()?))
}
