//! The paper's metrics over the mission window (phase `Cruise`: from point
//! T to the start of the final approach): J_Φ, J_Θ (RMS setpoint error,
//! rad) and J_traj (RMS distance to the desired path, m), and the run
//! object written to `metrics.json` / `results.json`. J_xtrack is J_traj
//! without its along-track part: the RMS perpendicular distance to each
//! leg's line (the window opens when the take-off leg is accepted, some
//! 14 m short of the next leg's start, so J_traj's first half second
//! counts that distance; with a short loiter it dominates J_traj).

use controller::{FlightPhase, PathErrors, Telemetry};
use plant_sim::Crash;
use serde::{Deserialize, Serialize};

use crate::sim::scenario::RunSpec;
use crate::sim::smoothness::{
    Smoothness, SmoothnessAccumulator, SmoothnessNorm, SmoothnessSummary,
};

/// The paper's tracking errors as running sums: J_Φ, J_Θ and J_traj are
/// the RMS of the bank and elevation setpoint errors and of the distance
/// to the path over the samples added. The lockstep runner, the gateway
/// and `hil replay` all compute their J's with it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrackingErrors {
    n: u64,
    s_phi: f64,
    s_theta: f64,
    s_traj: f64,
    s_xtrack: f64,
}

impl TrackingErrors {
    /// Adds one sample: bank and elevation setpoint errors (rad) and the
    /// distances to the path (m).
    pub fn add(&mut self, e_roll: f64, e_pitch: f64, path: PathErrors) {
        self.n += 1;
        self.s_phi += e_roll.powi(2);
        self.s_theta += e_pitch.powi(2);
        self.s_traj += path.to_path * path.to_path;
        self.s_xtrack += path.cross_track * path.cross_track;
    }

    /// J_xtrack (m): the RMS cross-track error; NaN without samples.
    pub fn cross_track_rms(&self) -> f64 {
        if self.n > 0 {
            (self.s_xtrack / self.n as f64).sqrt()
        } else {
            f64::NAN
        }
    }

    /// Samples added.
    pub fn samples(&self) -> u64 {
        self.n
    }

    /// (J_Φ, J_Θ, J_traj); NaN without samples.
    pub fn rms(&self) -> (f64, f64, f64) {
        let rms = |s: f64| {
            if self.n > 0 {
                (s / self.n as f64).sqrt()
            } else {
                f64::NAN
            }
        };
        (rms(self.s_phi), rms(self.s_theta), rms(self.s_traj))
    }
}

/// Running sums over the evaluation window.
#[derive(Debug, Clone, Copy, Default)]
pub struct MetricAccumulator {
    errors: TrackingErrors,
    last: Telemetry,
    limits: [f64; 4],
    smooth: SmoothnessAccumulator,
    faulty: [Option<f64>; 4],
}

impl MetricAccumulator {
    /// An empty accumulator for surfaces whose deflection limits (rad, bus
    /// order) are `limits` (the autopilot's allocation limits).
    pub fn new(limits: [f64; 4]) -> Self {
        Self {
            limits,
            ..Self::default()
        }
    }

    /// The deflection limits of the autopilot parameters `p` (bus order).
    pub fn limits_of(p: &controller::AutopilotParams) -> [f64; 4] {
        let a = &p.allocation;
        [a.aileron_max, a.aileron_max, a.elevator_max, a.rudder_max]
    }

    /// Adds one control step: the autopilot's setpoints against the
    /// attitude, the distances to the path, the body rates `rates` (rad/s)
    /// for the roughness figures, and the supervisor's faulty-surface mask
    /// (bit per surface, bus order).
    pub fn add(
        &mut self,
        t: &Telemetry,
        attitude: [f64; 2],
        rates: [f64; 3],
        path: PathErrors,
        faulty: u8,
    ) {
        for (i, f) in self.faulty.iter_mut().enumerate() {
            if f.is_none() && faulty & (1 << i) != 0 {
                *f = Some(t.time);
            }
        }
        let in_window = t.phase == FlightPhase::Cruise;
        let a = &t.actuators;
        self.smooth
            .add(in_window, t.time, a.deflections(), self.limits, rates);
        if in_window {
            self.errors
                .add(t.roll_sp - attitude[0], t.pitch_sp - attitude[1], path);
            self.last = *t;
        }
    }

    /// The run object (normalised fields unset).
    pub fn finish(
        &self,
        spec: &RunSpec,
        completed: bool,
        crash: Option<Crash>,
        sim_time: f64,
    ) -> RunMetrics {
        let (j_phi, j_theta, j_traj) = self.errors.rms();
        RunMetrics {
            label: spec.label(),
            alpha_d: spec.alpha_d,
            adaptive: spec.adaptive,
            fault: spec.fault.map(|f| f.to_string()),
            wind: spec.wind.to_string(),
            seed: spec.seed,
            completed,
            crashed: crash.is_some(),
            crash,
            sim_time,
            why_ended: String::new(),
            window_samples: self.errors.samples(),
            j_phi,
            j_theta,
            j_traj,
            j_xtrack: self.errors.cross_track_rms(),
            j_phi_norm: None,
            j_theta_norm: None,
            j_traj_norm: None,
            j_xtrack_norm: None,
            smoothness: self.smooth.finish(),
            smoothness_norm: None,
            smoothness_summary: SmoothnessSummary::default(),
            surface_flagged_at: crate::sim::smoothness::PerSurface::from_array(self.faulty),
            rcac_guards: RcacGuards::of(&self.last),
            theta_roll: self.last.rcac_roll.theta[0],
            theta_pitch: self.last.rcac_pitch.theta[0],
            k_roll: self.last.k_roll,
            k_pitch: self.last.k_pitch,
            output_saturation: Default::default(),
            launch_tick: None,
        }
    }
}

/// Control surfaces (the per-surface figures' length).
const SURFACE_COUNT: usize = 4;

/// What the guards of one RCAC law did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LawGuards {
    /// Updates skipped (non-finite input) or rejected (non-finite result);
    /// a law whose updates are all rejected never adapts.
    pub guarded: u64,
    /// Covariance resets to P0 after a loss of positive definiteness.
    pub p_resets: u64,
}

/// [`LawGuards`] of the five RCAC laws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RcacGuards {
    /// u_Φ.
    pub roll_angle: LawGuards,
    /// u_Θ.
    pub pitch_angle: LawGuards,
    /// u_ω,p.
    pub roll_rate: LawGuards,
    /// u_ω,q.
    pub pitch_rate: LawGuards,
    /// u_ω,r.
    pub yaw_rate: LawGuards,
}

impl RcacGuards {
    /// From a telemetry snapshot.
    pub fn of(t: &Telemetry) -> Self {
        let g = |r: &controller::RcacSnapshot| LawGuards {
            guarded: r.guarded,
            p_resets: r.p_resets,
        };
        Self {
            roll_angle: g(&t.rcac_roll),
            pitch_angle: g(&t.rcac_pitch),
            roll_rate: g(&t.rcac_rate[0]),
            pitch_rate: g(&t.rcac_rate[1]),
            yaw_rate: g(&t.rcac_rate[2]),
        }
    }
}

/// One run of the matrix (the "run object").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMetrics {
    /// The run's label, e.g. `a0.50-adaptive-left_aileron:stuck:10`.
    pub label: String,
    /// Degradation factor α_d applied to every fixed gain (1 nominal, 0 cold start).
    pub alpha_d: f64,
    /// Whether the RCAC augmentation (u_Θ, u_Φ, u_ω) flew.
    pub adaptive: bool,
    /// The fault injected, in the `--fault` grammar; null when healthy.
    pub fault: Option<String>,
    /// The wind flown, in the `--wind` grammar (`none`, `5@270,light`, …);
    /// `unknown` for `hil gateway`, which does not know the plant's wind;
    /// empty in files written before it was recorded.
    #[serde(default)]
    pub wind: String,
    /// Seed of the plant's random processes (sensor noise, turbulence).
    pub seed: u64,
    /// Flown to touch-down and stopped.
    pub completed: bool,
    /// The plant judged a ground contact a crash.
    pub crashed: bool,
    /// How it crashed (sink rate, bank or pitch at touch-down, divergence).
    pub crash: Option<Crash>,
    /// Sim time at the end (s).
    pub sim_time: f64,
    /// Why the run ended, in words ("mission completed", "crashed: …",
    /// "not armed after 10 s: no servo feedback from rudder", …).
    pub why_ended: String,
    /// Control steps in the evaluation window.
    pub window_samples: u64,
    /// J_Φ (rad).
    #[serde(rename = "J_phi")]
    pub j_phi: f64,
    /// J_Θ (rad).
    #[serde(rename = "J_theta")]
    pub j_theta: f64,
    /// J_traj (m).
    #[serde(rename = "J_traj")]
    pub j_traj: f64,
    /// J_xtrack (m): the RMS perpendicular distance to each leg's line,
    /// J_traj without its along-track part at the window's start.
    #[serde(rename = "J_xtrack", default = "nan", deserialize_with = "nan_if_null")]
    pub j_xtrack: f64,
    /// J_Φ / J_Φ of the healthy nominal.
    #[serde(rename = "J_phi_norm")]
    pub j_phi_norm: Option<f64>,
    /// J_Θ / J_Θ of the healthy nominal.
    #[serde(rename = "J_theta_norm")]
    pub j_theta_norm: Option<f64>,
    /// J_traj / J_traj of the healthy nominal.
    #[serde(rename = "J_traj_norm")]
    pub j_traj_norm: Option<f64>,
    /// J_xtrack / J_xtrack of the healthy nominal.
    #[serde(rename = "J_xtrack_norm", default)]
    pub j_xtrack_norm: Option<f64>,
    /// Actuator activity and body-rate roughness over the window.
    pub smoothness: Smoothness,
    /// The same figures normalised by the healthy nominal.
    pub smoothness_norm: Option<SmoothnessNorm>,
    /// The worst normalised figures, the faulty surface left out.
    pub smoothness_summary: SmoothnessSummary,
    /// Sim time (s) at which the supervisor first flagged each surface as
    /// faulty (commanded and measured positions disagreeing), if it did.
    pub surface_flagged_at: crate::sim::smoothness::PerSurface<Option<f64>>,
    /// What the RCAC guards did, per law, up to the end of the window.
    pub rcac_guards: RcacGuards,
    /// θ_Φ at the end of the window.
    pub theta_roll: f64,
    /// θ_Θ at the end of the window.
    pub theta_pitch: f64,
    /// Fixed k_φ (α_d/FW_R_TC).
    pub k_roll: f64,
    /// Fixed k_θ.
    pub k_pitch: f64,
    /// How often the gateway's output stage (the profile's deflection and
    /// rate limits, after allocation) acted, over the whole flight.
    #[serde(default)]
    pub output_saturation: crate::node::actuator_output::OutputSaturation,
    /// Lockstep: the tick of the plant's transmit schedule the catapult
    /// fired on (modulo the schedule's period), which sets the phase of
    /// the GNSS fixes against the flight (`hil fly --launch-tick`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub launch_tick: Option<u64>,
}

/// J_xtrack of a run object written before it existed: unknown.
fn nan() -> f64 {
    f64::NAN
}

/// A NaN is written as `null` (JSON has no NaN): read back as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Option::<f64>::deserialize(d).map(|v| v.unwrap_or(f64::NAN))
}

impl RunMetrics {
    /// Fills the normalised fields from the healthy nominal `reference`.
    pub fn normalise(&mut self, reference: &RunMetrics) {
        let n = |a: f64, b: f64| {
            if b > 0.0 && a.is_finite() {
                Some(a / b)
            } else {
                None
            }
        };
        self.j_phi_norm = n(self.j_phi, reference.j_phi);
        self.j_theta_norm = n(self.j_theta, reference.j_theta);
        self.j_traj_norm = n(self.j_traj, reference.j_traj);
        self.j_xtrack_norm = n(self.j_xtrack, reference.j_xtrack);
        let norm = self.smoothness.normalise(&reference.smoothness);
        self.smoothness_summary =
            SmoothnessSummary::of(&self.smoothness, Some(&norm), self.faulty_surface());
        self.smoothness_norm = Some(norm);
    }

    /// Bus index of the surface with an injected fault, if any (parsed
    /// from the fault spec's channel).
    pub fn faulty_surface(&self) -> Option<usize> {
        let f: plant_sim::Fault = self.fault.as_deref()?.parse().ok()?;
        // The plant's channel order is the bus order, throttle last.
        Some(f.channel.index()).filter(|i| *i < SURFACE_COUNT)
    }
}
