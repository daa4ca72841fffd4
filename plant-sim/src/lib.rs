//! A 6-DOF fixed-wing plant for hardware-in-the-loop testing: the Aerosonde
//! airframe (Beard & McLain) with per-surface servos, fault injection,
//! sensors at their own rates and Dryden wind. Pure and deterministic for a
//! given seed: no I/O (beyond loading an airframe file), no clock.
//!
//! | module | what |
//! |---|---|
//! | [`airframe`] | parameters as data (TOML), validated |
//! | [`aerodynamics`] | forces and moments |
//! | [`propulsion`] | propeller and motor |
//! | [`battery`] | the flight battery the airframe drains |
//! | [`rigid_body`] | equations of motion, RK4 |
//! | [`servo`] | servo model and feedback |
//! | [`faults`] | fault kinds and the fault-spec grammar |
//! | [`sensors`] | IMU, AHRS, air data, baro, GNSS |
//! | [`wind`] | steady wind and Dryden gusts |
//! | [`trim`] | trim solver |
//! | [`uncertainty`] | airframe deviations from the nominal model |
//! | [`plant`] | everything together, with catapult and ground |
#![deny(missing_docs)]
// Numeric kernels index several fixed-size arrays in lock step; indices read clearer there.
#![allow(clippy::needless_range_loop)]

pub mod aerodynamics;
pub mod airframe;
pub mod battery;
pub mod error;
pub mod faults;
pub mod plant;
pub mod propulsion;
pub mod rigid_body;
pub mod rng;
pub mod sensors;
pub mod servo;
pub mod trim;
pub mod uncertainty;
pub mod wind;

pub use aerodynamics::Surfaces;
pub use airframe::Airframe;
pub use error::PlantError;
pub use faults::{Channel, Fault, FaultKind};
pub use plant::{Crash, Plant, PlantConfig, PlantStatus, SurfaceCommands, Truth};
pub use uncertainty::Uncertainty;
pub use wind::WindConfig;
