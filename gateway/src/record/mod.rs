//! One flight record per control step, shared by every output: the
//! autopilot's snapshot, what the gateway measured and, where a
//! simulator runs, the true state, kept apart. [`fields`] is the one
//! table of what is logged and published, and how.

pub mod events;
pub mod fields;

use controller::Telemetry;
use serde::{Deserialize, Serialize};

/// The aircraft's state as one source sees it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateView {
    /// Position north, east of the field origin and altitude above it (m).
    pub pos: [f64; 3],
    /// True airspeed (m/s).
    pub airspeed: f64,
    /// Indicated airspeed (m/s; NaN where not measured, as in the truth).
    pub ias: f64,
    /// Bank Φ (rad).
    pub roll: f64,
    /// Elevation Θ (rad).
    pub pitch: f64,
    /// Yaw Ψ (rad, from north, −π..π).
    pub yaw: f64,
    /// Velocity north, east, down (m/s).
    pub vel: [f64; 3],
    /// Body rates p, q, r (rad/s).
    pub rates: [f64; 3],
    /// Specific force (accelerometer, m/s², body; NaN where not measured,
    /// as in the truth).
    #[serde(default = "nan3")]
    pub accel: [f64; 3],
    /// Surface deflections (rad, bus order: left, right aileron, elevator,
    /// rudder).
    pub surfaces: [f64; 4],
}

fn nan3() -> [f64; 3] {
    [f64::NAN; 3]
}

impl StateView {
    /// Nothing known: every value NaN.
    pub const UNKNOWN: StateView = StateView {
        pos: [f64::NAN; 3],
        airspeed: f64::NAN,
        ias: f64::NAN,
        roll: f64::NAN,
        pitch: f64::NAN,
        yaw: f64::NAN,
        vel: [f64::NAN; 3],
        rates: [f64::NAN; 3],
        accel: [f64::NAN; 3],
        surfaces: [f64::NAN; 4],
    };

    /// The simulator's true state.
    pub fn of_truth(t: &plant_sim::Truth) -> Self {
        Self {
            pos: [t.pos[0], t.pos[1], -t.pos[2]],
            airspeed: t.va,
            ias: f64::NAN,
            roll: t.euler[0],
            pitch: t.euler[1],
            yaw: t.euler[2],
            vel: t.vel,
            rates: t.rates,
            accel: [f64::NAN; 3],
            surfaces: [
                t.surfaces.left_aileron,
                t.surfaces.right_aileron,
                t.surfaces.elevator,
                t.surfaces.rudder,
            ],
        }
    }
}

/// One control step of a flight.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlightRecord {
    /// Time (s): sim time in lockstep, time since the loop started in
    /// real time.
    pub t: f64,
    /// The autopilot's snapshot (setpoints, RCAC, commands, and the
    /// attitude and rates it flew on).
    pub telemetry: Telemetry,
    /// What the gateway measured: the autopilot's estimate of position,
    /// altitude and airspeed, its attitude and rates, the servos'
    /// feedback positions.
    pub measured: StateView,
    /// The true state, where a simulator runs in the same process (the
    /// lockstep runner); `None` in the real-time gateway.
    pub truth: Option<StateView>,
    /// Distance to the desired path (m), from the best state available.
    pub path_error: f64,
    /// Arming, failsafe and faults as the gateway saw them.
    pub status: RecordStatus,
    /// The flight battery as the gateway estimates it (unknown without a
    /// power module on the bus).
    #[serde(default)]
    pub power: crate::node::battery_monitor::PowerView,
}

/// The vehicle's status in one record: what the ULog's `vehicle_status`,
/// its logged messages and MAVLink's HEARTBEAT report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RecordStatus {
    /// The gateway commands the surfaces and the motor.
    pub armed: bool,
    /// The supervisor's failsafe is active (a sensor timed out).
    pub failsafe: bool,
    /// Surfaces the supervisor flags (bit = bus order: left, right
    /// aileron, elevator, rudder).
    pub faulty: u8,
    /// Faults the plant reports active (its fault mask; 0 without a plant
    /// status).
    pub plant_faults: u8,
    /// HIL: hardware servos whose feedback the plant reports silent (bit =
    /// bus order; 0 without hardware).
    #[serde(default)]
    pub hw_silent: u8,
}

impl FlightRecord {
    /// The best state available: the truth where there is one, else the
    /// measurements. What the logs' state columns hold.
    pub fn state(&self) -> &StateView {
        self.truth.as_ref().unwrap_or(&self.measured)
    }

    /// The true body rates, NaN without a simulator.
    pub fn true_rates(&self) -> [f64; 3] {
        self.truth.map_or([f64::NAN; 3], |t| t.rates)
    }
}
