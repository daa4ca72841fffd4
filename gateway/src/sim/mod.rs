//! Simulation: one run's definition, the lockstep runner on a simulated
//! clock, the paper's sweep, Monte Carlo campaigns, and the metrics
//! computed from a flight.

pub mod campaign;
pub mod lockstep;
pub mod metrics;
pub mod montecarlo;
pub mod replay;
pub mod scenario;
pub mod smoothness;
pub mod starvation;
pub mod sweep;
