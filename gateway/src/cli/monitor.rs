//! `hil monitor`: the terminal dashboard of a live flight.

use std::path::PathBuf;

use anyhow::Result;

/// `hil monitor` options.
#[derive(clap::Args, Debug)]
pub struct MonitorArgs {
    /// Vehicle id.
    #[arg(long, default_value = "sim")]
    vehicle: String,
    /// Endpoint of the publisher or a router (default tcp/127.0.0.1:7447); repeatable.
    #[arg(long)]
    zenoh_connect: Vec<String>,
    /// Also listen on this endpoint (for publishers that connect to the dashboard); by default the dashboard only connects and listens nowhere.
    #[arg(long, value_parser = super::parse_endpoint)]
    zenoh_listen: Option<String>,
    /// zenoh configuration file (JSON5); multicast scouting stays off.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
}

/// Runs the dashboard until `q`, Ctrl-C, SIGINT, SIGTERM or SIGHUP (the
/// terminal is restored in every case).
pub fn run(a: MonitorArgs) -> Result<()> {
    let stop = super::signals::stop_flag();
    gateway::telemetry::monitor::run(
        &a.vehicle,
        &a.zenoh_connect,
        a.zenoh_listen.as_slice(),
        a.zenoh_config.as_deref(),
        &stop,
    )?;
    Ok(())
}
