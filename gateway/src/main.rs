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
        /// Degradation factor α_d applied to all 11 fixed gains (0 = cold start).
        #[arg(long, default_value_t = 1.0)]
        alpha_d: f64,
        /// Enable the RCAC augmentation (u_Θ, u_Φ, u_ω).
        #[arg(long)]
        adaptive: bool,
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
        /// How controller and plant exchange values: CAN frames through the bench DBC, or direct calls.
        #[arg(long, value_enum, default_value_t = Exchange::Frames)]
        exchange: Exchange,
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

#[derive(Subcommand)]
enum DbcCmd {
    /// Messages, signals, cycle times and bus load.
    Show,
    /// Decode ID#HEX (e.g. 123#DEADBEEF, extended IDs with 8 digits) or a candump -L line; prints JSON.
    Decode {
        /// The frame.
        frame: String,
    },
    /// Encode MESSAGE SIGNAL=VALUE ...; prints ID#HEX (unset signals 0; counter and CRC filled in unless given).
    Encode {
        /// Message name.
        message: String,
        /// SIGNAL=VALUE assignments (a value may be a value-table name).
        assignments: Vec<String>,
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

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Fly {
            alpha_d,
            adaptive,
            fault,
            wind,
            seed,
            params,
            out,
            no_plots,
            exchange,
        } => {
            if !(0.0..=1.0).contains(&alpha_d) {
                bail!("--alpha-d must be within 0..1, got {alpha_d}");
            }
            let fault: Option<Fault> = fault.map(|f| f.parse()).transpose().context("--fault")?;
            let wind: WindConfig = wind.parse().context("--wind")?;
            let base = load_params(params.as_deref())?;
            let mut spec = RunSpec {
                alpha_d,
                adaptive,
                fault,
                wind,
                ..RunSpec::nominal(seed)
            };
            let result = fly(
                &spec,
                &base,
                RunnerOptions {
                    exchange,
                    ..RunnerOptions::default()
                },
            )
            .context("flight")?;
            let mut metrics = result.metrics.clone();
            // Normalise by the healthy nominal with the same seed and wind.
            let reference = if !adaptive && alpha_d == 1.0 && fault.is_none() {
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
                    },
                )
                .context("reference flight")?
                .metrics
            };
            metrics.normalise(&reference);
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            report::write_json(&out.join("metrics.json"), &metrics)?;
            report::write_timeseries(&out.join("timeseries.csv"), &result.samples)?;
            if !no_plots {
                gateway::plots::flight_plots(&out, &result, &base).context("plots")?;
            }
            println!("{}", report::metrics_line(&metrics));
            println!("wrote {}", out.display());
            if metrics.crashed {
                bail!("the aircraft crashed: {:?}", metrics.crash);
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
                DbcCmd::Decode { frame } => println!("{}", gateway::dbc_tool::decode(&db, &frame)?),
                DbcCmd::Encode {
                    message,
                    assignments,
                } => println!(
                    "{}",
                    gateway::dbc_tool::encode(&db, &message, &assignments)?
                ),
                DbcCmd::Busload { bitrate } => {
                    print!("{}", gateway::dbc_tool::busload(&db, bitrate))
                }
            }
            Ok(())
        }
        Cmd::Params => {
            print!("{}", AutopilotParams::default().to_toml_string()?);
            Ok(())
        }
    }
}
