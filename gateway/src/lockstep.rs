//! The lockstep runner: controller and plant in one process on a simulated
//! clock, as fast as the CPU allows. The plant steps at its physics rate;
//! every `physics_hz / control_hz` steps the control path runs once:
//! sensors → estimator → autopilot → actuator commands.

use controller::{ActuatorCommands, Autopilot, AutopilotParams, FlightPhase, Telemetry};
use plant_sim::{Plant, SurfaceCommands};
use serde::{Deserialize, Serialize};

use crate::error::GatewayError;
use crate::estimator::Estimator;
use crate::metrics::{MetricAccumulator, RunMetrics};
use crate::scenario::{RunSpec, paper_mission};

/// Control rate (Hz): PX4's 250 Hz lockstep.
pub const CONTROL_HZ: f64 = 250.0;

/// One row of the recorded time series.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Sim time (s).
    pub t: f64,
    /// Phase of flight.
    pub phase: FlightPhase,
    /// Mission leg.
    pub leg: u8,
    /// True position north, east (m) and altitude (m).
    pub pos: [f64; 3],
    /// True airspeed (m/s).
    pub va: f64,
    /// True bank, elevation (rad).
    pub roll: f64,
    /// True elevation (rad).
    pub pitch: f64,
    /// The autopilot's snapshot.
    pub telemetry: Telemetry,
    /// Measured surface positions (rad): left, right aileron, elevator, rudder.
    pub surfaces: [f64; 4],
    /// Distance to the desired path (m).
    pub path_error: f64,
}

/// The outcome of one flight.
#[derive(Debug, Clone)]
pub struct FlightResult {
    /// What was flown.
    pub spec: RunSpec,
    /// Metrics (not yet normalised).
    pub metrics: RunMetrics,
    /// Time series at `record_hz`.
    pub samples: Vec<Sample>,
    /// Simulated seconds flown.
    pub sim_time: f64,
}

/// Maps the autopilot's outputs to the plant's inputs (same units).
pub fn to_plant(a: &ActuatorCommands) -> SurfaceCommands {
    SurfaceCommands {
        left_aileron: a.left_aileron,
        right_aileron: a.right_aileron,
        elevator: a.elevator,
        rudder: a.rudder,
        throttle: a.throttle,
    }
}

/// Options of the runner.
#[derive(Debug, Clone, Copy)]
pub struct RunnerOptions {
    /// Time-series recording rate (Hz); 0 records nothing.
    pub record_hz: f64,
}

impl Default for RunnerOptions {
    fn default() -> Self {
        Self { record_hz: 50.0 }
    }
}

/// Flies `spec` with the autopilot parameters `base` in lockstep.
pub fn fly(
    spec: &RunSpec,
    base: &AutopilotParams,
    opts: RunnerOptions,
) -> Result<FlightResult, GatewayError> {
    let mission = paper_mission()?;
    let params = spec.autopilot_params(base);
    let mut ap = Autopilot::new(params, mission)?;
    let cfg = spec.plant_config();
    let gnss_delay = cfg.sensors.gnss_delay;
    let mut plant = Plant::new(cfg)?;
    let ticks_per_control = (plant.config().physics_hz / CONTROL_HZ).round().max(1.0) as u64;
    let dt_control = ticks_per_control as f64 * plant.dt();
    let record_every = if opts.record_hz > 0.0 {
        ((CONTROL_HZ / opts.record_hz).round() as u64).max(1)
    } else {
        u64::MAX
    };
    let mut est = Estimator::new(gnss_delay);
    let mut acc = MetricAccumulator::default();
    let mut samples = Vec::with_capacity(if opts.record_hz > 0.0 {
        (spec.max_time * opts.record_hz) as usize + 1
    } else {
        0
    });
    let mut fresh = plant.sensors().fresh;
    let mut k: u64 = 0;
    loop {
        // Control path.
        let mut sensors = *plant.sensors();
        sensors.fresh = fresh;
        fresh = 0;
        let m = est.update(&sensors, dt_control);
        let act = ap.step(&m, dt_control);
        plant.set_commands(&to_plant(&act));
        let tel = *ap.telemetry();
        let truth = *plant.truth();
        let pos = controller::Ne::new(truth.pos[0], truth.pos[1]);
        let path_error = ap.mission().path_error(tel.leg as usize, pos);
        acc.add(&tel, truth.euler[0], truth.euler[1], path_error);
        if k.is_multiple_of(record_every) {
            samples.push(Sample {
                t: truth.time,
                phase: tel.phase,
                leg: tel.leg,
                pos: [truth.pos[0], truth.pos[1], -truth.pos[2]],
                va: truth.va,
                roll: truth.euler[0],
                pitch: truth.euler[1],
                telemetry: tel,
                surfaces: [
                    truth.surfaces.left_aileron,
                    truth.surfaces.right_aileron,
                    truth.surfaces.elevator,
                    truth.surfaces.rudder,
                ],
                path_error,
            });
        }
        k += 1;
        if ap.mission_complete() || plant.status().crash.is_some() || plant.time() >= spec.max_time
        {
            break;
        }
        // Plant physics until the next control step.
        for _ in 0..ticks_per_control {
            plant.step();
            fresh |= plant.sensors().fresh;
        }
    }
    let status = *plant.status();
    let metrics = acc.finish(
        spec,
        ap.mission_complete() && status.crash.is_none(),
        status.crash,
        plant.time(),
    );
    Ok(FlightResult {
        spec: spec.clone(),
        metrics,
        samples,
        sim_time: plant.time(),
    })
}
