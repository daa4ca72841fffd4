//! The state estimate handed to the autopilot, built from the latest sensor
//! samples: AHRS attitude and rates, air data, baro altitude, and GNSS
//! position propagated over its delay and between fixes with the GNSS
//! velocity (a minimal stand-in for PX4's EKF).

use controller::{BodyRates, Measurements, Ne};
use plant_sim::sensors::{SensorOutputs, fresh};

/// Builds [`Measurements`] from sensor samples.
#[derive(Debug, Clone, Copy)]
pub struct Estimator {
    gnss_delay: f64,
    pos: Ne,
    initialised: bool,
}

impl Estimator {
    /// An estimator for a GNSS with `gnss_delay` seconds of latency.
    pub fn new(gnss_delay: f64) -> Self {
        Self { gnss_delay, pos: Ne::default(), initialised: false }
    }

    /// One estimate; `dt` is the time since the previous call.
    pub fn update(&mut self, s: &SensorOutputs, dt: f64) -> Measurements {
        let g = &s.gnss;
        let vel = Ne::new(g.vel[0], g.vel[1]);
        if s.fresh & fresh::GNSS != 0 || !self.initialised {
            self.pos = Ne::new(g.pos[0] + g.vel[0] * self.gnss_delay, g.pos[1] + g.vel[1] * self.gnss_delay);
            self.initialised = true;
        } else {
            self.pos = Ne::new(self.pos.n + vel.n * dt, self.pos.e + vel.e * dt);
        }
        Measurements {
            roll: s.ahrs.euler[0],
            pitch: s.ahrs.euler[1],
            yaw: s.ahrs.euler[2],
            rates: BodyRates { p: s.ahrs.rates[0], q: s.ahrs.rates[1], r: s.ahrs.rates[2] },
            ias: s.air.ias,
            tas: s.air.tas,
            accel_x: s.imu.accel[0],
            position: self.pos,
            altitude: s.baro_altitude,
            velocity: vel,
            climb_rate: -g.vel[2],
        }
    }
}
