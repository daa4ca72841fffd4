//! The logic of the bench's two CAN nodes, shared by the lockstep runner
//! and the real-time processes: the gateway's control path (with its
//! estimator, supervisor and battery monitor) and the plant node, and the codec each speaks
//! as its profile says (`link.rs`: the DBC codec of `bus/`, or
//! `dronecan_link.rs`: DroneCAN transfers, node table, emulated nodes).

pub mod actuator_monitor;
pub mod actuator_output;
pub mod battery_monitor;
pub mod control_path;
pub mod dronecan_link;
pub mod estimator;
pub mod link;
pub mod plant_node;
pub mod supervisor;
