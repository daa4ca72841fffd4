//! The `hil` commands, one file each, and what they share: the parameter
//! file, the α_d/RCAC switches, the zenoh options and the value parsers.

pub mod actuator_test;
pub mod dbc;
pub mod dronecan;
pub mod fly;
pub mod gateway;
pub mod latency;
pub mod mission;
pub mod monitor;
pub mod montecarlo;
pub mod params;
pub mod plant;
pub mod profile;
pub mod replay;
pub mod servos;
pub mod signals;
pub mod sweep;

use std::path::{Path, PathBuf};

use ::gateway::telemetry::DEFAULT_ENDPOINT;
use ::gateway::telemetry::publisher::TelemetryConfig;
use anyhow::{Context, Result};
use controller::AutopilotParams;

/// The autopilot parameter file, shared by every command that flies.
#[derive(clap::Args, Clone, Debug)]
pub struct ParamsArg {
    /// Autopilot parameter file (TOML; missing fields take the defaults; `hil params` prints them).
    #[arg(long, visible_alias = "config")]
    pub params: Option<PathBuf>,
}

impl ParamsArg {
    /// The parameters: the defaults, overlaid by the file if given.
    pub fn load(&self) -> Result<AutopilotParams> {
        load_params(self.params.as_deref())
    }
}

/// The airframe profile and mission, shared by every command that flies
/// or talks to an airframe.
#[derive(clap::Args, Clone, Debug)]
pub struct ProfileArgs {
    /// Airframe profile (TOML: protocol (DBC and bus map, or DroneCAN node IDs), calibration, arming, home, mission) [default: the built-in profiles/bench.toml]; `hil profile check FILE` validates one.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Mission file (TOML) instead of the profile's; `hil mission show FILE` prints one.
    #[arg(long)]
    pub mission: Option<PathBuf>,
}

impl ProfileArgs {
    /// The profile, validated, with `--mission` applied.
    pub fn load(&self) -> Result<::gateway::profile::Profile> {
        let what = match (&self.profile, &self.mission) {
            (Some(p), None) => format!("profile {}", p.display()),
            (Some(p), Some(m)) => format!("profile {} with mission {}", p.display(), m.display()),
            (None, Some(m)) => format!("mission {} (on the built-in bench profile)", m.display()),
            (None, None) => "the built-in bench profile".to_string(),
        };
        ::gateway::profile::load_profile(self.profile.as_deref(), self.mission.as_deref())
            .with_context(|| format!("loading {what}"))
    }
}

/// The degradation and adaptation switches of `fly` and `gateway`.
#[derive(clap::Args, Clone, Debug)]
pub struct AdaptArgs {
    /// Degradation factor α_d ∈ [0, 1] applied to all 11 fixed gains (0 = cold start) [default: the parameter file's, else 1].
    #[arg(long, value_parser = parse_alpha)]
    pub alpha_d: Option<f64>,
    /// Enable the RCAC augmentation (u_Θ, u_Φ, u_ω) [default: the parameter file's `adaptive.enabled`, else off].
    #[arg(long, conflicts_with = "no_adaptive")]
    pub adaptive: bool,
    /// Fly the nominal autopilot even if the parameter file enables RCAC.
    #[arg(long)]
    pub no_adaptive: bool,
}

impl AdaptArgs {
    /// `base` with the command line's α_d and RCAC switch applied where
    /// given.
    pub fn apply(&self, mut base: AutopilotParams) -> AutopilotParams {
        base.alpha_d = self.alpha_d.unwrap_or(base.alpha_d);
        base.adaptive.enabled = !self.no_adaptive && (self.adaptive || base.adaptive.enabled);
        base
    }
}

/// Real-time scheduling of the loop thread, shared by `gateway` and
/// `latency` (so a latency run measures the gateway's set-up).
#[derive(clap::Args, Clone, Debug)]
pub struct RtArgs {
    /// SCHED_FIFO priority of the real-time thread (1..99).
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub priority: i32,
    /// Pin the real-time thread to this CPU.
    #[arg(long, value_parser = parse_cpu)]
    pub cpu: Option<usize>,
}

/// How controller and plant exchange values (`--exchange`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ExchangeArg {
    /// CAN frames on an in-memory bus, coded as the profile says (DBC and bus map, or DroneCAN).
    #[default]
    Frames,
    /// Direct function calls (no quantisation; every sensor sample).
    Direct,
}

impl From<ExchangeArg> for ::gateway::sim::lockstep::Exchange {
    fn from(e: ExchangeArg) -> Self {
        match e {
            ExchangeArg::Frames => Self::Frames,
            ExchangeArg::Direct => Self::Direct,
        }
    }
}

/// zenoh options shared by the publishing commands.
#[derive(clap::Args, Clone, Debug)]
pub struct ZenohArgs {
    /// Vehicle id in the key expressions hil/<vehicle>/<topic>.
    #[arg(long, default_value = "sim")]
    pub vehicle: String,
    /// Endpoint to connect to (a router or a remote peer), e.g. tcp/192.0.2.1:7447; repeatable.
    #[arg(long)]
    pub zenoh_connect: Vec<String>,
    /// Endpoint to listen on for dashboards (publishers only; loopback by default).
    #[arg(long, default_value = DEFAULT_ENDPOINT, value_parser = parse_endpoint)]
    pub zenoh_listen: String,
    /// zenoh configuration file (JSON5), e.g. for TLS and access control; multicast scouting stays off.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
}

impl ZenohArgs {
    /// The publisher's configuration.
    pub fn telemetry(&self) -> TelemetryConfig {
        TelemetryConfig {
            vehicle: self.vehicle.clone(),
            connect: self.zenoh_connect.clone(),
            listen: vec![self.zenoh_listen.clone()],
            config_file: self.zenoh_config.clone(),
            ..Default::default()
        }
    }
}

/// Reads a parameter file (None: the defaults).
pub fn load_params(path: Option<&Path>) -> Result<AutopilotParams> {
    match path {
        None => Ok(AutopilotParams::default()),
        Some(p) => {
            let s = ::gateway::profile::read_text(p, "cannot read the parameter file")?;
            AutopilotParams::from_toml_str(&s)
                .with_context(|| format!("parameter file {}", p.display()))
        }
    }
}

/// A zenoh endpoint such as `tcp/127.0.0.1:7447` (an empty one would make
/// zenoh listen on every interface).
pub fn parse_endpoint(s: &str) -> std::result::Result<String, String> {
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

/// `--alpha-d`: a degradation factor in [0, 1].
pub fn parse_alpha(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(a) if (0.0..=1.0).contains(&a) => Ok(a),
        Ok(a) => Err(format!("α_d must be within 0..1, got {a}")),
        Err(_) => Err(format!("`{s}` is not a number")),
    }
}

/// A duration in seconds: finite and ≥ 0 (a NaN limit would never end a
/// run).
pub fn parse_seconds(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(t) if t.is_finite() && t >= 0.0 => Ok(t),
        Ok(t) => Err(format!("must be a finite number of seconds ≥ 0, got {t}")),
        Err(_) => Err(format!("`{s}` is not a number of seconds")),
    }
}

/// `--can`: a network interface name (1 to 15 characters, no spaces or
/// slashes, as Linux allows).
pub fn parse_iface(s: &str) -> std::result::Result<String, String> {
    if s.is_empty() || s.len() > 15 || s.contains(|c: char| c.is_whitespace() || c == '/') {
        Err(format!(
            "`{s}` is not a network interface name (1 to 15 characters, e.g. vcan0 or can0)"
        ))
    } else {
        Ok(s.to_string())
    }
}

/// `--cpu`: a CPU of this machine.
pub fn parse_cpu(s: &str) -> std::result::Result<usize, String> {
    let c: usize = s
        .parse()
        .map_err(|_| format!("`{s}` is not a CPU number"))?;
    if ::gateway::rt::sched::cpu_is_valid(c) {
        Ok(c)
    } else {
        Err(format!(
            "CPU {c} does not exist: this machine has CPUs 0..{}",
            ::gateway::rt::sched::online_cpus() - 1
        ))
    }
}

/// `--mavlink URL`: checked before anything is opened or flown.
pub(crate) fn parse_mavlink_url(s: &str) -> Result<String, String> {
    ::gateway::telemetry::mavlink::Endpoint::parse(s)
        .map(|_| s.to_string())
        .map_err(|e| ::gateway::error::chain(&e))
}

/// One line on what the MAVLink link did.
pub(crate) fn mavlink_summary(m: &::gateway::telemetry::mavlink::MavlinkStats) -> String {
    format!(
        "MAVLink: {} messages sent ({} send errors), {} received ({} unparsed datagrams), {} requests refused, {} records dropped",
        m.sent, m.send_errors, m.received, m.unparsed, m.refused, m.records_dropped
    )
}
