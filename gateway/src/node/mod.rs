//! The logic of the bench's CAN nodes, shared by the lockstep runner and
//! the real-time processes: the gateway's control path (with its
//! estimator, supervisor and battery monitor), the plant node (with the
//! hardware servos' feedback of a HIL bench), the vendor-servo stand-in of
//! `hil servos` (`servo_node.rs`), and the codec each speaks as its
//! profile says (`link.rs`: the DBC codec of `bus/`, or `dronecan_link.rs`:
//! DroneCAN transfers, node table, emulated nodes).

pub mod actuator_monitor;
pub mod actuator_output;
pub mod battery_monitor;
pub mod control_path;
pub mod dronecan_link;
pub mod estimator;
pub mod hardware_feedback;
pub mod link;
pub mod plant_node;
pub mod servo_check;
pub mod servo_node;
pub mod supervisor;
