//! The autopilot: the PX4 fixed-wing cascade (mission → L1 + TECS →
//! attitude P loops → body-rate FF+PI loops → control allocation) with
//! Retrospective Cost Adaptive Control augmentation (u_Θ, u_Φ, u_ω).
//!
//! Pure and deterministic: no I/O, no threads, no clock, and no heap
//! allocation inside [`Autopilot::step`].
//!
//! | module | box of the cascade |
//! |---|---|
//! | [`mission`] | mission planner and navigator |
//! | [`geo`] | latitude/longitude ↔ local north/east (PX4's projection) |
//! | [`l1_guidance`] | L1 lateral guidance → bank setpoint |
//! | [`tecs`] | TECS → elevation setpoint and throttle |
//! | [`attitude`] | attitude P loops, coordinated turn, Euler→body, clamps |
//! | [`rate_loop`] | body-rate FF + PI per axis |
//! | [`allocation`] | axis commands → surfaces |
//! | [`rcac`] | the RCAC update (RLS) |
//! | [`setpoints`] | the setpoint structs between the stages |
//! | [`low_pass`] | the regressor low-pass filters |
//! | [`autopilot`] | the whole step, stage by stage, with the adaptive terms |
#![deny(missing_docs)]

pub mod allocation;
pub mod attitude;
pub mod autopilot;
pub mod error;
pub mod geo;
pub mod l1_guidance;
pub mod limit;
pub mod low_pass;
pub mod mission;
pub mod param_table;
pub mod params;
pub mod rate_loop;
pub mod rcac;
pub mod setpoints;
pub mod tecs;
pub mod telemetry;

pub use allocation::{ActuatorCommands, AxisCommands};
pub use attitude::BodyRates;
pub use autopilot::{Autopilot, Measurements, Mode};
pub use error::ControllerError;
pub use geo::{GeoPoint, MapProjection};
pub use l1_guidance::Ne;
pub use mission::{FlightPhase, Leg, Mission, PathErrors};
pub use params::AutopilotParams;
pub use telemetry::{RcacSnapshot, Telemetry};

/// Standard gravity (m/s²), as in the airframe model.
pub const G: f64 = 9.81;
