//! The paper's mission scaled to the Aerosonde, and the run options that
//! define one flight of the sweep.
//!
//! Geometry (local north/east, metres, origin at the catapult):
//! catapult launch heading north → point T (250, 0) at 20 m → waypoint
//! (450, 0), where the line from T meets the loiter circle tangentially →
//! loiter around point 2 (450, 65), radius 65 m, clockwise, 60 s on the
//! circle →
//! final approach from (500, −80) south to the touch-down point (100, −80),
//! 5° glide slope, flare at 3 m.
//!
//! Scaling: the paper's Gazebo plane loiters at 15 m/s on a 30 m radius,
//! a steady bank of atan(15²/(9.81·30)) = 37°. The Aerosonde cruises at
//! 22 m/s; R = 65 m gives atan(22²/(9.81·65)) = 37.2°.

use controller::{AutopilotParams, Leg, Mission, Ne};
use plant_sim::{Fault, PlantConfig, WindConfig};
use serde::{Deserialize, Serialize};

/// Cruise airspeed (m/s).
pub const CRUISE_AIRSPEED: f64 = 22.0;
/// Loiter radius (m).
pub const LOITER_RADIUS: f64 = 65.0;
/// Mission altitude (m).
pub const MISSION_ALTITUDE: f64 = 20.0;

/// The paper's mission for the Aerosonde.
pub fn paper_mission() -> Result<Mission, controller::ControllerError> {
    paper_mission_with_loiter(60.0)
}

/// The paper's mission with another loiter time (shorter for bench tests).
pub fn paper_mission_with_loiter(
    loiter_seconds: f64,
) -> Result<Mission, controller::ControllerError> {
    Mission::new(
        Ne::new(0.0, 0.0),
        CRUISE_AIRSPEED,
        &[
            Leg::Takeoff {
                target: Ne::new(250.0, 0.0),
                altitude: MISSION_ALTITUDE,
            },
            Leg::Waypoint {
                target: Ne::new(450.0, 0.0),
                altitude: MISSION_ALTITUDE,
            },
            Leg::Loiter {
                center: Ne::new(450.0, LOITER_RADIUS),
                radius: LOITER_RADIUS,
                direction: 1.0,
                duration: loiter_seconds,
                altitude: MISSION_ALTITUDE,
            },
            Leg::Land {
                approach: Ne::new(500.0, -80.0),
                touchdown: Ne::new(100.0, -80.0),
            },
        ],
    )
}

/// One flight's definition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    /// Degradation factor α_d.
    pub alpha_d: f64,
    /// Fly with the RCAC augmentation.
    pub adaptive: bool,
    /// The actuator fault injected, if any.
    pub fault: Option<Fault>,
    /// Steady wind and Dryden turbulence.
    pub wind: WindConfig,
    /// Seed of the plant's random processes.
    pub seed: u64,
    /// Longest flight (s of sim time) before it is declared incomplete.
    pub max_time: f64,
}

impl RunSpec {
    /// A healthy nominal run.
    pub fn nominal(seed: u64) -> Self {
        Self {
            alpha_d: 1.0,
            adaptive: false,
            fault: None,
            wind: WindConfig::calm(),
            seed,
            max_time: 400.0,
        }
    }

    /// The autopilot parameters for this run (one set of RCAC
    /// hyperparameters for every run).
    pub fn autopilot_params(&self, base: &AutopilotParams) -> AutopilotParams {
        let mut p = *base;
        p.alpha_d = self.alpha_d;
        p.adaptive.enabled = self.adaptive;
        p
    }

    /// The plant configuration for this run.
    pub fn plant_config(&self) -> PlantConfig {
        let mut c = PlantConfig::aerosonde(self.seed);
        c.wind = self.wind;
        c.faults = self.fault.iter().copied().collect();
        c
    }

    /// The run every metric of this one is normalised by: the healthy
    /// nominal autopilot (α_d = 1, no RCAC, no fault) with the same seed,
    /// wind and time limit.
    pub fn reference(&self) -> Self {
        Self {
            alpha_d: 1.0,
            adaptive: false,
            fault: None,
            ..self.clone()
        }
    }

    /// Whether this run is its own reference.
    pub fn is_reference(&self) -> bool {
        *self == self.reference()
    }

    /// A short label, e.g. `a0.50-adaptive-left_aileron:stuck:8`.
    pub fn label(&self) -> String {
        let mode = if self.adaptive { "adaptive" } else { "nominal" };
        match &self.fault {
            Some(f) => format!("a{:.2}-{mode}-{f}", self.alpha_d),
            None => format!("a{:.2}-{mode}", self.alpha_d),
        }
    }
}
