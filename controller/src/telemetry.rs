//! The plain-data telemetry snapshot of one control step: `Copy`,
//! serde-serialisable, filled without allocation.

use serde::{Deserialize, Serialize};

use crate::allocation::{ActuatorCommands, AxisCommands};
use crate::attitude::BodyRates;
use crate::autopilot::Mode;
use crate::mission::FlightPhase;
use crate::rcac::Rcac;

/// The state of one RCAC instance.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RcacSnapshot {
    /// Whether the law is switched on.
    pub enabled: bool,
    /// θ (unused entries 0).
    pub theta: [f64; 2],
    /// The output u applied this step.
    pub u: f64,
    /// trace(P).
    pub trace_p: f64,
    /// Steps since (re)start.
    pub steps: u64,
    /// Updates skipped or rejected by the guards.
    pub guarded: u64,
    /// Covariance resets to P0 after a loss of positive definiteness.
    pub p_resets: u64,
}

impl RcacSnapshot {
    /// Snapshot of `r` with the output `u` actually applied this step.
    pub fn of<const N: usize>(r: &Rcac<N>, u: f64) -> Self {
        let mut theta = [0.0; 2];
        for (dst, src) in theta.iter_mut().zip(r.theta()) {
            *dst = src;
        }
        Self {
            enabled: r.enabled(),
            theta,
            u,
            trace_p: r.trace_p(),
            steps: r.step_count(),
            guarded: r.skipped_updates() + r.rejected_updates(),
            p_resets: r.p_resets(),
        }
    }
}

/// Everything one control step decided, for logs, plots and dashboards.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Telemetry {
    /// Controller time (s), the sum of the steps' dt.
    pub time: f64,
    /// Setpoint source.
    pub mode: Mode,
    /// Phase of flight.
    pub phase: FlightPhase,
    /// Active mission leg.
    pub leg: u8,
    /// Bank setpoint Φ_s (rad).
    pub roll_sp: f64,
    /// Elevation setpoint Θ_s (rad).
    pub pitch_sp: f64,
    /// Measured bank (rad).
    pub roll: f64,
    /// Measured elevation (rad).
    pub pitch: f64,
    /// Body-rate setpoint after the clamps (rad/s).
    pub rate_sp: BodyRates,
    /// Measured body rates (rad/s).
    pub rates: BodyRates,
    /// Guidance cross-track error (m).
    pub crosstrack: f64,
    /// Altitude setpoint (m).
    pub altitude_sp: f64,
    /// Airspeed setpoint (m/s).
    pub airspeed_sp: f64,
    /// TECS height-rate setpoint (m/s, up; NaN when TECS is not flying).
    pub climb_rate_sp: f64,
    /// Effective k_φ = α_d/FW_R_TC.
    pub k_roll: f64,
    /// Effective k_θ = α_d/FW_P_TC.
    pub k_pitch: f64,
    /// Effective rate gains α_d·(FF, P, I) for roll, pitch, yaw.
    pub fixed_gains: [f64; 9],
    /// u_Θ law.
    pub rcac_pitch: RcacSnapshot,
    /// u_Φ law.
    pub rcac_roll: RcacSnapshot,
    /// u_ω laws (p, q, r).
    pub rcac_rate: [RcacSnapshot; 3],
    /// Normalised axis commands (after clamp and trim).
    pub axis: AxisCommands,
    /// Surface commands.
    pub actuators: ActuatorCommands,
    /// Landed and stopped.
    pub mission_complete: bool,
}
