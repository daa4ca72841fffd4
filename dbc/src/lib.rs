//! The bench's CAN database and a runtime DBC codec.
//!
//! | module | what |
//! |---|---|
//! | [`database`] | load any DBC at run time, compile it, encode/decode frames |
//! | [`signal`] | one signal's precomputed bit layout and scaling |
//! | [`e2e`] | AUTOSAR E2E Profile 11-style counter and CRC-8, receiver checker |
//! | [`busload`] | worst-case bus load with bit stuffing |
//! | [`busmap`] | logical channels → DBC message/signal, unit-checked |
//! | [`frame`] | a classic CAN frame and its candump text form |
//! | [`surface`] | the control surfaces and their command and feedback channels |
//!
//! The codec is independent of any CAN driver, so it is tested without a bus.
#![deny(missing_docs)]

pub mod busload;
pub mod busmap;
pub mod database;
pub mod e2e;
pub mod error;
pub mod frame;
mod id_index;
pub mod signal;
pub mod surface;

pub use busmap::{BusMap, Channel, GnssLayout};
pub use database::{Database, EncodeReport, Message};
pub use e2e::{Crc8Variant, E2eChecker, E2eStatus};
pub use error::DbcError;
pub use frame::Frame;
pub use surface::Surface;

/// The bench database `dbc/hil.dbc`, embedded.
pub const BENCH_DBC: &str = include_str!("../hil.dbc");

/// Version 1.0 of the bench database (`dbc/hil-v1.dbc`, GNSS position in
/// local metres as `GNSS_POS` 0x140), kept so that logs of that layout
/// can still be replayed.
pub const BENCH_DBC_V1: &str = include_str!("../hil-v1.dbc");

/// The embedded bench database, compiled.
pub fn bench_database() -> Result<Database, DbcError> {
    Database::from_str_named(BENCH_DBC, "dbc/hil.dbc")
}
