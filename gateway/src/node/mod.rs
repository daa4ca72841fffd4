//! The logic of the bench's two CAN nodes, shared by the lockstep runner
//! and the real-time processes: the gateway's control path (with its
//! estimator and supervisor) and the plant node.

pub mod actuator_output;
pub mod control_path;
pub mod estimator;
pub mod plant_node;
pub mod supervisor;
