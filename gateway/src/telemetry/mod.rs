//! Telemetry off the real-time path: the zenoh session set-up, the
//! publisher of `hil/<vehicle>/<topic>` samples, the `hil monitor`
//! dashboard that subscribes to them, and MAVLink for ground stations.

pub mod mavlink;
pub mod monitor;
pub mod publisher;
pub mod session;

/// The endpoint publishers listen on and the dashboard connects to by
/// default (loopback only).
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";
