//! The CAN layer: the transport trait and its two implementations, the
//! DBC codec that turns channel values into frames and back, and the
//! candump text format. Nothing here knows the autopilot or the plant.

pub mod candump;
pub mod codec;
pub mod dbc_tool;
pub mod frames;
pub mod mem_bus;
pub mod port;
pub mod socketcan;
pub mod tee;

use crate::error::GatewayError;

/// The bench database and bus map (embedded copies of `dbc/hil.dbc` and
/// `dbc/busmap.toml`).
pub fn bench_bus() -> Result<(dbc::Database, dbc::BusMap), GatewayError> {
    let db = dbc::bench_database()?;
    let map = dbc::BusMap::from_str_named(dbc::busmap::BENCH_BUSMAP, "dbc/busmap.toml", &db)?;
    Ok((db, map))
}
