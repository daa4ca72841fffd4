//! `hil`: the command line of the HIL gateway. This file only parses and
//! dispatches; each command lives in `cli/<command>.rs`, and the signal
//! handling in `cli/signals.rs`.

mod cli;

use clap::{Parser, Subcommand};

/// `hil --version`: the version and how the binary was optimised.
const VERSION: &str = if cfg!(debug_assertions) {
    concat!(
        env!("CARGO_PKG_VERSION"),
        " (opt-level ",
        env!("HIL_OPT_LEVEL"),
        ", debug assertions on)"
    )
} else {
    concat!(
        env!("CARGO_PKG_VERSION"),
        " (opt-level ",
        env!("HIL_OPT_LEVEL"),
        ", debug assertions off)"
    )
};

#[derive(Parser)]
#[command(
    name = "hil",
    version = VERSION,
    about = "Hardware-in-the-loop gateway for an adaptive (RCAC) fixed-wing autopilot"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Fly one lockstep mission (controller and plant on a simulated clock).
    Fly(cli::fly::FlyArgs),
    /// Fly the paper's matrix in parallel and write results.json, report.md and plots.
    Sweep(cli::sweep::SweepArgs),
    /// Fly a Monte Carlo campaign (cases × runs with drawn wind, faults and airframes); resumable, shardable; `merge` joins shards.
    Montecarlo(cli::montecarlo::MonteCarloArgs),
    /// Run the autopilot as the real-time CAN gateway (SCHED_FIFO thread, absolute deadlines).
    Gateway(cli::gateway::GatewayArgs),
    /// Run the plant as CAN nodes in real time (1 kHz physics; sensors and servo feedback at the profile's rates, DBC frames or DroneCAN nodes).
    Plant(cli::plant::PlantArgs),
    /// Emulate the profile's servos as independent CAN nodes with their own dynamics (a stand-in for vendor servos on a HIL bench); stuck/free/silent/resume on stdin.
    Servos(cli::servos::ServosArgs),
    /// Measure the real-time loop's wake-up latency and compute time without CAN (compare with cyclictest).
    Latency(cli::latency::LatencyArgs),
    /// Decode a candump log through the DBC and recompute the flight's metrics.
    Replay(cli::replay::ReplayArgs),
    /// Terminal dashboard of a live flight, fed by zenoh telemetry (q to quit).
    Monitor(cli::monitor::MonitorArgs),
    /// Print the default autopilot parameters as TOML (a starting point for --params).
    Params,
    /// Inspect the CAN database, decode and encode frames, compute the bus load.
    Dbc(cli::dbc::DbcArgs),
    /// Decode DroneCAN frames into transfers (JSON) and encode transfers into frames.
    Dronecan(cli::dronecan::DroneCanArgs),
    /// Check an airframe profile: print it resolved, with the bus load.
    Profile(cli::profile::ProfileCmd),
    /// Print a mission file's legs and draw its plan.
    Mission(cli::mission::MissionCmd),
    /// Move each surface of a real airframe in slow ramps and report direction, range, lag and feedback.
    ActuatorTest(cli::actuator_test::ActuatorTestArgs),
}

fn main() -> std::process::ExitCode {
    cli::signals::restore_sigpipe();
    let r = match Cli::parse().cmd {
        Cmd::Fly(a) => cli::fly::run(a),
        Cmd::Sweep(a) => cli::sweep::run(a),
        Cmd::Montecarlo(a) => cli::montecarlo::run(a),
        Cmd::Gateway(a) => cli::gateway::run(a),
        Cmd::Plant(a) => cli::plant::run(a),
        Cmd::Servos(a) => cli::servos::run(a),
        Cmd::Latency(a) => cli::latency::run(a),
        Cmd::Replay(a) => cli::replay::run(a),
        Cmd::Monitor(a) => cli::monitor::run(a),
        Cmd::Params => cli::params::run(),
        Cmd::Dbc(a) => cli::dbc::run(a),
        Cmd::Dronecan(a) => cli::dronecan::run(a),
        Cmd::Profile(a) => cli::profile::run(a),
        Cmd::Mission(a) => cli::mission::run(a),
        Cmd::ActuatorTest(a) => cli::actuator_test::run(a),
    };
    // Stopped by a signal: 128 + the signal, as shells expect.
    let interrupted = cli::signals::stop_signal()
        .map(|sig| std::process::ExitCode::from(128u8.saturating_add(sig as u8)));
    match r {
        Ok(()) => interrupted.unwrap_or(std::process::ExitCode::SUCCESS),
        Err(e) => {
            eprintln!("error: {e:#}");
            let code = if e
                .downcast_ref::<cli::montecarlo::IncompleteMerge>()
                .is_some()
            {
                std::process::ExitCode::from(cli::montecarlo::IncompleteMerge::EXIT)
            } else {
                std::process::ExitCode::FAILURE
            };
            interrupted.unwrap_or(code)
        }
    }
}
