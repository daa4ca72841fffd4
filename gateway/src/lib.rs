//! The gateway: everything that touches the world. The shared control
//! path and plant node, their transports (in-memory bus, SocketCAN), the
//! lockstep runner and the paper's sweep, the real-time `hil gateway` and
//! `hil plant`, the supervisor, zenoh telemetry and the `hil monitor`
//! dashboard, ULog and candump logs, reports and plots, and the `hil`
//! command line.
#![deny(missing_docs)]

pub mod error;
pub mod estimator;
pub mod flight_logs;
pub mod fuzz_harness;
pub mod lockstep;
pub mod metrics;
pub mod scenario;
pub mod smoothness;

pub use error::GatewayError;
pub mod bench;
pub mod bus_codec;
pub mod can_bus;
pub mod candump_log;
pub mod control_path;
pub mod dbc_tool;
pub mod monitor;
pub mod plant_node;
pub mod plots;
pub mod realtime;
pub mod report;
pub mod socketcan_port;
pub mod supervisor;
pub mod sweep;
pub mod telemetry;
pub mod ulog;
