//! Simulation: one run's definition, the lockstep runner on a simulated
//! clock, the paper's sweep, and the metrics computed from a flight.

pub mod lockstep;
pub mod metrics;
pub mod replay;
pub mod scenario;
pub mod smoothness;
pub mod sweep;
