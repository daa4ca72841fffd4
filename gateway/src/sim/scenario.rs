//! The run options that define one flight of the sweep, and the paper's
//! mission (`missions/paper.toml`, embedded, see
//! [`crate::profile::mission_file`]).

use controller::{AutopilotParams, Mission};
use plant_sim::{Fault, PlantConfig, WindConfig};
use serde::{Deserialize, Serialize};

use crate::error::GatewayError;
use crate::profile::mission_file;

/// The paper's mission for the Aerosonde (`missions/paper.toml`).
pub fn paper_mission() -> Result<Mission, GatewayError> {
    Ok(mission_file::paper_mission(None)?.mission)
}

/// The paper's mission with another loiter time (shorter for bench tests).
pub fn paper_mission_with_loiter(loiter_seconds: f64) -> Result<Mission, GatewayError> {
    Ok(mission_file::paper_mission(Some(loiter_seconds))?.mission)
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
    /// How the airframe flown differs from the nominal model.
    #[serde(default)]
    pub uncertainty: plant_sim::Uncertainty,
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
            uncertainty: plant_sim::Uncertainty::default(),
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
        self.uncertainty.apply(&mut c);
        c
    }

    /// The run every metric of this one is normalised by: the healthy
    /// nominal autopilot (α_d = 1, no RCAC, no fault) with the same seed,
    /// wind, airframe and time limit.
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
