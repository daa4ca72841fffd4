//! `hil`: the command line of the HIL gateway.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use controller::AutopilotParams;
use gateway::lockstep::{Exchange, RunnerOptions, fly};
use gateway::scenario::RunSpec;
use gateway::{report, sweep};
use plant_sim::{Fault, WindConfig};

#[derive(Parser)]
#[command(
    name = "hil",
    version,
    about = "Hardware-in-the-loop gateway for an adaptive (RCAC) fixed-wing autopilot"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Fly one lockstep mission (controller and plant on a simulated clock).
    Fly {
        /// Degradation factor α_d ∈ [0, 1] applied to all 11 fixed gains (0 = cold start) [default: the parameter file's, else 1].
        #[arg(long, value_parser = parse_alpha)]
        alpha_d: Option<f64>,
        /// Enable the RCAC augmentation (u_Θ, u_Φ, u_ω) [default: the parameter file's `adaptive.enabled`, else off].
        #[arg(long, conflicts_with = "no_adaptive")]
        adaptive: bool,
        /// Fly the nominal autopilot even if the parameter file enables RCAC.
        #[arg(long)]
        no_adaptive: bool,
        /// Actuator fault, CHANNEL:KIND[:VALUE][@T], e.g. left_aileron:stuck:5 (grammar in the README; a bad spec prints it).
        #[arg(long)]
        fault: Option<String>,
        /// Wind: none | SPEED@FROM | SPEED@FROM,light|moderate | light | moderate.
        #[arg(long, default_value = "none")]
        wind: String,
        /// Seed of every random process of the plant.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Autopilot parameter file (TOML; missing fields take the defaults).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Output directory (metrics.json, timeseries.csv, plots).
        #[arg(long, default_value = "out/fly")]
        out: PathBuf,
        /// Skip the PNG plots.
        #[arg(long)]
        no_plots: bool,
        /// Rate of timeseries.csv and the flight log's topics (Hz, 1..250; 250 = every control step).
        #[arg(long, default_value_t = 50.0)]
        record_hz: f64,
        /// How controller and plant exchange values: CAN frames through the bench DBC, or direct calls.
        #[arg(long, value_enum, default_value_t = Exchange::Frames)]
        exchange: Exchange,
        /// Fly at wall-clock speed and publish zenoh telemetry (for `hil monitor`).
        #[arg(long)]
        realtime: bool,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Fly the paper's matrix in parallel and write results.json, report.md and plots.
    Sweep {
        /// Output directory.
        #[arg(long, default_value = "out/sweep")]
        out: PathBuf,
        /// Parallel jobs (default: available cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// Seed of every run.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Autopilot parameter file (TOML).
        #[arg(long)]
        params: Option<PathBuf>,
        /// How controller and plant exchange values.
        #[arg(long, value_enum, default_value_t = Exchange::Frames)]
        exchange: Exchange,
    },
    /// Run the autopilot as the real-time CAN gateway (SCHED_FIFO thread, absolute deadlines).
    Gateway {
        /// CAN interface (e.g. vcan0, can0).
        #[arg(long)]
        can: String,
        /// Autopilot parameter file (TOML; `--params` as in `fly` and `sweep`).
        #[arg(long, visible_alias = "params")]
        config: Option<PathBuf>,
        /// Degradation factor α_d ∈ [0, 1] [default: the parameter file's, else 1].
        #[arg(long, value_parser = parse_alpha)]
        alpha_d: Option<f64>,
        /// Enable RCAC [default: the parameter file's `adaptive.enabled`, else off].
        #[arg(long, conflicts_with = "no_adaptive")]
        adaptive: bool,
        /// Fly the nominal autopilot even if the parameter file enables RCAC.
        #[arg(long)]
        no_adaptive: bool,
        /// Loiter time in seconds (the paper's 60; shorter for bench tests).
        #[arg(long, default_value_t = 60.0)]
        loiter_seconds: f64,
        /// Control rate (Hz).
        #[arg(long, default_value_t = 250.0)]
        rate: f64,
        /// SCHED_FIFO priority of the control thread (1..99).
        #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(1..=99))]
        priority: i32,
        /// Pin the control thread to this CPU.
        #[arg(long)]
        #[arg(value_parser = parse_cpu)]
        cpu: Option<usize>,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 600.0)]
        max_time: f64,
        /// Give up if the actuator path is not live after this many seconds.
        #[arg(long, default_value_t = 10.0)]
        arm_timeout: f64,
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
    },
    /// Run the plant as CAN nodes in real time (1 kHz physics; sensors and servo feedback at the DBC's rates).
    Plant {
        /// CAN interface.
        #[arg(long)]
        can: String,
        /// Fault spec (repeatable), CHANNEL:KIND[:VALUE][@T]; more can be typed on stdin as `fault SPEC`.
        #[arg(long)]
        fault: Vec<String>,
        /// Wind spec.
        #[arg(long, default_value = "none")]
        wind: String,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Stop after this many seconds.
        #[arg(long, default_value_t = 600.0)]
        duration: f64,
        /// SCHED_FIFO priority (1..99).
        #[arg(long, default_value_t = 70)]
        priority: i32,
        /// Do not read `fault SPEC` commands from standard input.
        #[arg(long)]
        no_stdin: bool,
    },
    /// Measure the real-time loop's wake-up latency and compute time without CAN (compare with cyclictest).
    Latency {
        /// Duration (s).
        #[arg(long, default_value_t = 30.0)]
        seconds: f64,
        /// Loop rate (Hz).
        #[arg(long, default_value_t = 250.0)]
        rate: f64,
        /// SCHED_FIFO priority.
        #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(1..=99))]
        priority: i32,
        /// Pin to this CPU.
        #[arg(long)]
        #[arg(value_parser = parse_cpu)]
        cpu: Option<usize>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        /// Also publish zenoh telemetry from a separate thread (as the gateway does).
        #[arg(long)]
        telemetry: bool,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Decode a candump log through the DBC and recompute the flight's metrics.
    Replay {
        /// The candump -L log (e.g. out/fly/flight.candump).
        log: PathBuf,
        /// DBC file (default: the bench database).
        #[arg(long)]
        dbc: Option<PathBuf>,
        /// Loiter time of the mission flown (s).
        #[arg(long, default_value_t = 60.0)]
        loiter_seconds: f64,
    },
    /// Terminal dashboard of a live flight, fed by zenoh telemetry (q to quit).
    Monitor {
        /// Vehicle id.
        #[arg(long, default_value = "sim")]
        vehicle: String,
        /// Endpoint of the publisher or a router (default tcp/127.0.0.1:7447); repeatable.
        #[arg(long)]
        zenoh_connect: Vec<String>,
        /// Also listen on this endpoint (for publishers that connect to the dashboard); by default the dashboard only connects and listens nowhere.
        #[arg(long, value_parser = parse_endpoint)]
        zenoh_listen: Option<String>,
        /// zenoh configuration file (JSON5); multicast scouting stays off.
        #[arg(long)]
        zenoh_config: Option<PathBuf>,
    },
    /// Print the default autopilot parameters as TOML (a starting point for --params).
    Params,
    /// Inspect the CAN database, decode and encode frames, compute the bus load.
    Dbc {
        /// DBC file (default: the bench database dbc/hil.dbc, embedded).
        #[arg(long, global = true)]
        dbc: Option<PathBuf>,
        #[command(subcommand)]
        cmd: DbcCmd,
    },
}

/// zenoh options shared by the publishing and subscribing commands.
#[derive(clap::Args, Clone)]
struct ZenohArgs {
    /// Vehicle id in the key expressions hil/<vehicle>/<topic>.
    #[arg(long, default_value = "sim")]
    vehicle: String,
    /// Endpoint to connect to (a router or a remote peer), e.g. tcp/192.0.2.1:7447; repeatable.
    #[arg(long)]
    zenoh_connect: Vec<String>,
    /// Endpoint to listen on for dashboards (publishers only; loopback by default).
    #[arg(long, default_value = "tcp/127.0.0.1:7447", value_parser = parse_endpoint)]
    zenoh_listen: String,
    /// zenoh configuration file (JSON5), e.g. for TLS and access control; multicast scouting stays off.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
}

impl ZenohArgs {
    fn telemetry(&self) -> gateway::telemetry::TelemetryConfig {
        gateway::telemetry::TelemetryConfig {
            vehicle: self.vehicle.clone(),
            connect: self.zenoh_connect.clone(),
            listen: vec![self.zenoh_listen.clone()],
            config_file: self.zenoh_config.clone(),
            ..Default::default()
        }
    }
}

#[derive(Subcommand)]
enum DbcCmd {
    /// Messages, signals, cycle times and bus load.
    Show,
    /// Decode ID#HEX (e.g. 123#DEADBEEF, extended IDs with 8 digits) or candump -L lines; prints one JSON object per frame. With no FRAME, reads lines from standard input (`candump -L vcan0 | hil dbc decode`).
    Decode {
        /// The frames; none: read standard input.
        frames: Vec<String>,
    },
    /// Encode MESSAGE SIGNAL=VALUE ...; prints ID#HEX (unset signals 0; counter and CRC filled in unless given). Values outside a signal's range are clamped and reported on stderr.
    Encode {
        /// Message name.
        message: String,
        /// SIGNAL=VALUE assignments (a value may be a value-table name).
        assignments: Vec<String>,
        /// Refuse values outside a signal's range instead of clamping them.
        #[arg(long)]
        strict: bool,
    },
    /// Worst-case bus load from the cycle times, with bit stuffing.
    Busload {
        /// Bit rate in bit/s (classic CAN: 10 000 to 1 000 000; typical 500000 or 1000000).
        #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u32).range(10_000..=1_000_000))]
        bitrate: u32,
    },
}

fn load_params(path: Option<&Path>) -> Result<AutopilotParams> {
    match path {
        None => Ok(AutopilotParams::default()),
        Some(p) => {
            let s = std::fs::read_to_string(p)
                .with_context(|| format!("reading parameter file {}", p.display()))?;
            AutopilotParams::from_toml_str(&s)
                .with_context(|| format!("parameter file {}", p.display()))
        }
    }
}

/// A zenoh endpoint such as `tcp/127.0.0.1:7447` (an empty one would make
/// zenoh listen on every interface).
fn parse_endpoint(s: &str) -> std::result::Result<String, String> {
    let bad = || {
        format!("`{s}` is not a zenoh endpoint (PROTOCOL/ADDRESS:PORT, e.g. tcp/127.0.0.1:7447)")
    };
    match s.split_once('/') {
        Some((proto, addr)) if !proto.is_empty() && !addr.is_empty() => {
            if let Some((host, port)) = addr.rsplit_once(':')
                && (host.is_empty() || port.parse::<u16>().is_err())
            {
                return Err(format!("{}: the port must be 0..65535", bad()));
            }
            Ok(s.to_string())
        }
        _ => Err(bad()),
    }
}

/// `hil fly`'s sink: streams the recorded samples and the bus frames to
/// the flight logs and, with `--realtime`, publishes telemetry.
struct FlySink {
    logs: gateway::flight_logs::FlightLogs,
    every: u64,
    k: u64,
    telemetry: Option<(
        gateway::telemetry::TelemetryPublisher,
        gateway::telemetry::StatsView,
    )>,
    error: Option<gateway::GatewayError>,
}

impl gateway::lockstep::FlightSink for &mut FlySink {
    fn sample(&mut self, s: &gateway::lockstep::Sample) {
        if let Some((tp, stats)) = self.telemetry.as_mut() {
            tp.publish(s, stats);
        }
        if self.k.is_multiple_of(self.every)
            && self.error.is_none()
            && let Err(e) = self.logs.sample(s)
        {
            self.error = Some(e);
        }
        self.k += 1;
    }

    fn frames(&mut self, frames: &[gateway::can_bus::RxFrame]) {
        if self.error.is_none()
            && let Err(e) = self.logs.frames(frames)
        {
            self.error = Some(e);
        }
    }
}

/// `--alpha-d`: a degradation factor in [0, 1].
fn parse_alpha(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(a) if (0.0..=1.0).contains(&a) => Ok(a),
        Ok(a) => Err(format!("α_d must be within 0..1, got {a}")),
        Err(_) => Err(format!("`{s}` is not a number")),
    }
}

/// `--cpu`: a CPU of this machine.
fn parse_cpu(s: &str) -> std::result::Result<usize, String> {
    let c: usize = s
        .parse()
        .map_err(|_| format!("`{s}` is not a CPU number"))?;
    if gateway::realtime::cpu_is_valid(c) {
        Ok(c)
    } else {
        Err(format!(
            "CPU {c} does not exist: this machine has CPUs 0..{}",
            gateway::realtime::online_cpus() - 1
        ))
    }
}

fn main() -> std::process::ExitCode {
    // A closed pipe (`hil … | head`) ends the process quietly, as for any
    // Unix filter, instead of a panic in println!.
    // SAFETY: restoring the default disposition of SIGPIPE at start-up,
    // before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let r = run(Cli::parse());
    // Stopped by SIGINT or SIGTERM: 128 + the signal, as shells expect.
    let interrupted = gateway::bench::stop_signal()
        .map(|sig| std::process::ExitCode::from(128u8.saturating_add(sig as u8)));
    match r {
        Ok(()) => interrupted.unwrap_or(std::process::ExitCode::SUCCESS),
        Err(e) => {
            eprintln!("error: {e:#}");
            interrupted.unwrap_or(std::process::ExitCode::FAILURE)
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Fly {
            alpha_d,
            adaptive,
            no_adaptive,
            fault,
            wind,
            seed,
            params,
            out,
            no_plots,
            record_hz,
            exchange,
            realtime,
            zenoh,
        } => {
            if !(1.0..=250.0).contains(&record_hz) {
                bail!("--record-hz must be within 1..250 Hz, got {record_hz}");
            }
            // One sample every n control steps (250 Hz / n).
            let every = (gateway::lockstep::CONTROL_HZ / record_hz).round().max(1.0);
            let record_hz = gateway::lockstep::CONTROL_HZ / every;
            let fault: Option<Fault> = fault.map(|f| f.parse()).transpose().context("--fault")?;
            let wind: WindConfig = wind.parse().context("--wind")?;
            let base = load_params(params.as_deref())?;
            // The command line overrides the parameter file only where given.
            let alpha_d = alpha_d.unwrap_or(base.alpha_d);
            let adaptive = !no_adaptive && (adaptive || base.adaptive.enabled);
            let mut spec = RunSpec {
                alpha_d,
                adaptive,
                fault,
                wind,
                ..RunSpec::nominal(seed)
            };
            // The telemetry endpoint and then --out are checked before
            // anything is touched or flown.
            let telemetry = if realtime {
                let tp = gateway::telemetry::TelemetryPublisher::open(zenoh.telemetry())
                    .context("zenoh telemetry")?;
                eprintln!(
                    "publishing hil/{}/* on {} (congestion control: drop); watch with `hil monitor --vehicle {} --zenoh-connect {}`",
                    zenoh.vehicle, zenoh.zenoh_listen, zenoh.vehicle, zenoh.zenoh_listen
                );
                let stats = gateway::telemetry::StatsView {
                    status: serde_json::json!({"armed": true, "failsafe": "none", "source": "lockstep"}),
                    faults: serde_json::json!({"active": spec.fault.map(|f| f.to_string())}),
                    ..Default::default()
                };
                Some((tp, stats))
            } else {
                None
            };
            let _out_lock = gateway::flight_logs::prepare_out_dir(&out)?;
            let frames = exchange == Exchange::Frames;
            let logs = gateway::flight_logs::FlightLogs::create(
                &out,
                "hil-lockstep",
                frames.then_some("vcan0"),
            )?;
            gateway::bench::install_stop_handler();
            let opts = RunnerOptions {
                exchange,
                realtime,
                record_hz,
                stream_frames: frames,
                stop: Some(&gateway::bench::STOP),
                ..RunnerOptions::default()
            };
            let mut sink = FlySink {
                logs,
                every: every as u64,
                k: 0,
                telemetry,
                error: None,
            };
            let result =
                gateway::lockstep::fly_with(&spec, &base, opts, &mut sink).context("flight")?;
            let FlySink { logs, error, .. } = sink;
            logs.finish().context("flight logs")?;
            if let Some(e) = error {
                return Err(e).context("flight logs");
            }
            let mut metrics = result.metrics.clone();
            // Normalise by the healthy nominal with the same seed and wind.
            let reference = if (!adaptive && alpha_d == 1.0 && fault.is_none())
                || gateway::bench::stop_signal().is_some()
            {
                metrics.clone()
            } else {
                spec = RunSpec {
                    alpha_d: 1.0,
                    adaptive: false,
                    fault: None,
                    ..spec
                };
                fly(
                    &spec,
                    &base,
                    RunnerOptions {
                        record_hz: 0.0,
                        exchange,
                        ..RunnerOptions::default()
                    },
                )
                .context("reference flight")?
                .metrics
            };
            metrics.normalise(&reference);
            report::write_json(&out.join("metrics.json"), &metrics)?;
            if let Some(sig) = gateway::bench::stop_signal() {
                println!("{}", report::metrics_line(&metrics));
                println!("wrote {} (interrupted)", out.display());
                bail!(
                    "interrupted by signal {sig}: the flight was stopped, its logs and run object written (completed: false)"
                );
            }
            if !no_plots {
                gateway::plots::flight_plots(&out, &result, &base).context("plots")?;
            }
            println!("{}", report::metrics_line(&metrics));
            println!("wrote {}", out.display());
            if let Some(c) = metrics.crash {
                bail!("the aircraft crashed: it {c}");
            }
            if !metrics.completed {
                bail!("the mission was not completed: {}", metrics.why_ended);
            }
            Ok(())
        }
        Cmd::Sweep {
            out,
            jobs,
            seed,
            params,
            exchange,
        } => {
            let base = load_params(params.as_deref())?;
            let jobs = jobs
                .unwrap_or_else(|| {
                    std::thread::available_parallelism()
                        .map(|n| n.get())
                        .unwrap_or(1)
                })
                .max(1);
            let results = sweep::run(&base, seed, jobs, exchange)?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            report::write_json(&out.join("results.json"), &results.runs)?;
            report::write_sweep_report(&out, &results, &base)?;
            println!("{}", report::table(&results.runs));
            println!(
                "wrote {}/results.json, report.md and plots in {:.1} s",
                out.display(),
                results.wall_seconds
            );
            Ok(())
        }
        Cmd::Dbc { dbc, cmd } => {
            let db = gateway::dbc_tool::open(dbc.as_deref()).with_context(|| match &dbc {
                Some(p) => format!("loading {}", p.display()),
                None => "loading the bench database".into(),
            })?;
            match cmd {
                DbcCmd::Show => print!("{}", gateway::dbc_tool::show(&db)),
                DbcCmd::Decode { frames } if frames.is_empty() => {
                    // Lines from standard input: a bad line is reported and
                    // skipped, and the exit status says whether any was bad.
                    let mut bad = 0usize;
                    for (n, line) in std::io::stdin().lines().enumerate() {
                        let line = line.context("reading standard input")?;
                        if line.trim().is_empty() || line.trim_start().starts_with('#') {
                            continue;
                        }
                        use gateway::candump_log::LogLine;
                        if let Ok(LogLine::ErrorFrame | LogLine::FdFrame | LogLine::RemoteFrame) =
                            gateway::candump_log::parse_line(&line, "stdin", n + 1)
                        {
                            eprintln!(
                                "stdin:{}: not a classic data frame (error, CAN FD or remote frame); skipped",
                                n + 1
                            );
                            continue;
                        }
                        match gateway::dbc_tool::decode(&db, &line) {
                            Ok(json) => println!("{json}"),
                            Err(e) => {
                                bad += 1;
                                eprintln!("stdin:{}: {e}", n + 1);
                            }
                        }
                    }
                    if bad > 0 {
                        bail!("{bad} line(s) could not be decoded");
                    }
                }
                DbcCmd::Decode { frames } => {
                    for f in &frames {
                        println!("{}", gateway::dbc_tool::decode(&db, f)?);
                    }
                }
                DbcCmd::Encode {
                    message,
                    assignments,
                    strict,
                } => {
                    let (frame, clamped) =
                        gateway::dbc_tool::encode(&db, &message, &assignments, strict)?;
                    for s in clamped {
                        eprintln!("warning: {s} was clamped to its range");
                    }
                    println!("{frame}");
                }
                DbcCmd::Busload { bitrate } => {
                    print!("{}", gateway::dbc_tool::busload(&db, bitrate))
                }
            }
            Ok(())
        }
        Cmd::Gateway {
            can,
            config,
            alpha_d,
            adaptive,
            no_adaptive,
            loiter_seconds,
            rate,
            priority,
            cpu,
            max_time,
            arm_timeout,
            out,
            quiet,
            no_telemetry,
            zenoh,
        } => {
            if !(rate.is_finite() && (10.0..=2000.0).contains(&rate)) {
                bail!("--rate must be within 10..2000 Hz, got {rate}");
            }
            let mut params = load_params(config.as_deref())?;
            params.alpha_d = alpha_d.unwrap_or(params.alpha_d);
            params.adaptive.enabled = !no_adaptive && (params.adaptive.enabled || adaptive);
            gateway::bench::install_stop_handler();
            let o = gateway::bench::GatewayOptions {
                can,
                params,
                loiter_seconds,
                rate_hz: rate,
                priority,
                cpu,
                max_time,
                arm_timeout,
                out: out.clone(),
                progress: !quiet,
                telemetry: if no_telemetry {
                    None
                } else {
                    Some(zenoh.telemetry())
                },
            };
            let r = gateway::bench::run_gateway(&o).context("gateway")?;
            for w in &r.rt.warnings {
                eprintln!("warning: {w}");
            }
            println!("{}", gateway::report::metrics_line(&r.metrics));
            println!(
                "loop: wake p50 {:.0} µs p99 {:.0} µs max {:.0} µs; compute p50 {:.0} µs p99 {:.0} µs; overruns {}; telemetry dropped {}",
                r.timing.wake.p50_us,
                r.timing.wake.p99_us,
                r.timing.wake.max_us,
                r.timing.compute.p50_us,
                r.timing.compute.p99_us,
                r.timing.overruns,
                r.telemetry_dropped
            );
            println!(
                "bus: rx {} accepted {} unknown-id {} wrong-length {} e2e crc {} repeated {} wrong-sequence {} lost {}; failsafe entries {} recoveries {}; faulty surfaces {:04b}",
                r.rx.frames,
                r.rx.accepted,
                r.rx.unknown_id,
                r.rx.wrong_length,
                r.rx.e2e.crc_error,
                r.rx.e2e.repeated,
                r.rx.e2e.wrong_sequence,
                r.rx.e2e.lost_frames,
                r.supervisor.failsafe_entries,
                r.supervisor.recoveries,
                r.supervisor.faulty
            );
            println!("{} — wrote {}", r.reason, out.display());
            if !r.completed {
                bail!("mission not completed: {}", r.reason);
            }
            Ok(())
        }
        Cmd::Plant {
            can,
            fault,
            wind,
            seed,
            duration,
            priority,
            no_stdin,
        } => {
            let faults = fault
                .iter()
                .map(|f| f.parse::<Fault>())
                .collect::<Result<Vec<_>, _>>()
                .context("--fault")?;
            let wind: WindConfig = wind.parse().context("--wind")?;
            gateway::bench::install_stop_handler();
            let o = gateway::bench::PlantOptions {
                can,
                faults,
                wind,
                seed,
                duration,
                priority,
                stdin_commands: !no_stdin,
            };
            let r = gateway::bench::run_plant(&o).context("plant")?;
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
        Cmd::Latency {
            seconds,
            rate,
            priority,
            cpu,
            json,
            telemetry,
            zenoh,
        } => {
            if !(seconds.is_finite() && (0.1..=86_400.0).contains(&seconds)) {
                bail!("--seconds must be within 0.1..86400 s, got {seconds}");
            }
            if !(10.0..=10_000.0).contains(&rate) {
                bail!("--rate must be within 10..10000 Hz, got {rate}");
            }
            gateway::bench::install_stop_handler();
            let (setup, r) = gateway::bench::run_latency(
                seconds,
                rate,
                priority,
                cpu,
                telemetry.then(|| zenoh.telemetry()),
            )
            .context("latency loop")?;
            for w in &setup.warnings {
                eprintln!("warning: {w}");
            }
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "{} cycles at {rate} Hz: wake-up latency p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; compute p50 {:.0} µs, p99 {:.0} µs; overruns {}",
                    r.wake.n,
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
        Cmd::Replay {
            log,
            dbc,
            loiter_seconds,
        } => {
            let db = gateway::dbc_tool::open(dbc.as_deref()).context("loading the DBC")?;
            let m = gateway::candump_log::replay_file(&db, &log, loiter_seconds)?;
            if m.truncated_last_line {
                eprintln!(
                    "warning: the last line of {} is cut short; skipped",
                    log.display()
                );
            }
            println!("{}", serde_json::to_string_pretty(&m)?);
            Ok(())
        }
        Cmd::Monitor {
            vehicle,
            zenoh_connect,
            zenoh_listen,
            zenoh_config,
        } => gateway::monitor::run(
            &vehicle,
            &zenoh_connect,
            zenoh_listen.as_slice(),
            zenoh_config.as_deref(),
        )
        .context("monitor"),
        Cmd::Params => {
            print!("{}", AutopilotParams::default().to_toml_string()?);
            Ok(())
        }
    }
}
