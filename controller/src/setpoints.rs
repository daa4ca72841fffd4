//! The setpoints handed from one stage of the cascade to the next, as
//! PX4 hands uORB topics between its modules.

use crate::mission::FlightPhase;

/// The outer loop's output (PX4's `vehicle_attitude_setpoint`): bank and
/// elevation for the attitude loops, throttle for the allocation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeSetpoint {
    /// Bank setpoint Φ_s (rad).
    pub roll: f64,
    /// Elevation setpoint Θ_s (rad).
    pub pitch: f64,
    /// Throttle (0..1).
    pub throttle: f64,
}

/// Where the navigator stands (for the telemetry and the adaptation
/// gate): phase of flight, cross-track error and mission leg.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidanceStatus {
    /// Phase of flight.
    pub phase: FlightPhase,
    /// L1 cross-track error (m); 0 outside mission mode.
    pub crosstrack: f64,
    /// Index of the active mission leg.
    pub leg: usize,
}
