//! The CAN layer: the transport trait and its two implementations, the
//! DBC codec that turns channel values into frames and back, and the
//! candump text format. Nothing here knows the autopilot or the plant.

pub mod candump;
pub mod codec;
pub mod dbc_tool;
pub mod dronecan_tool;
pub mod frames;
pub mod mem_bus;
pub mod port;
pub mod socketcan;
pub mod tee;
