//! The gateway: everything that touches the world, in layers.
//!
//! | layer | what it holds |
//! |---|---|
//! | [`bus`] | the `CanPort` transport trait, the in-memory bus, the SocketCAN port, the DBC codec with E2E, candump logs, `hil dbc` |
//! | [`profile`] | the airframe profile (DBC, bus map, surface calibration, arming, home, mission) and mission files |
//! | [`node`] | the two CAN nodes' logic: the control path (frames → estimate → autopilot → frames) with its estimator and supervisor, and the plant node |
//! | [`rt`] | real-time scheduling, the periodic timer and clock, latency histograms, the one periodic loop |
//! | [`process`] | the real-time processes built on `rt`: `hil gateway`, `hil plant`, `hil latency` |
//! | [`sim`] | the lockstep runner, scenarios, the paper's sweep, the metrics |
//! | [`record`] | the flight record (snapshot, measurements, truth apart) and the one field table of CSV, ULog and zenoh |
//! | [`out`] | what is written: JSON and Markdown reports, plots, ULog, streaming flight logs |
//! | [`telemetry`] | zenoh publishing and the `hil monitor` dashboard |
//!
//! The `hil` binary (`src/main.rs`, `src/cli/`) parses the command line,
//! installs the signal handler and draws progress bars; the library takes
//! a stop flag and a progress callback instead.
#![deny(missing_docs)]

pub mod bus;
pub mod error;
pub mod fuzz_harness;
pub mod node;
pub mod out;
pub mod process;
pub mod profile;
pub mod record;
pub mod rt;
pub mod sim;
pub mod telemetry;

pub use error::GatewayError;
