//! The state estimate handed to the autopilot, built from the latest sensor
//! samples: AHRS attitude and rates, air data, baro altitude, and GNSS
//! position and velocity brought forward over the receiver's delay and
//! between fixes (a minimal stand-in for PX4's EKF).
//!
//! In a turn the delayed GNSS velocity points outward by ψ̇·delay; fed to
//! L1 unchanged it makes the loiter fly several metres inside the circle.
//! The estimator therefore rotates the velocity by the heading change over
//! the delay (ψ̇ from the AHRS rates) and integrates the position with it.

use controller::{BodyRates, Measurements, Ne};

/// The latest sample of every sensor, as the gateway received it (SI
/// units, NED and body axes). The estimator's own input type: the bus
/// decodes into it, and the lockstep runner's direct exchange fills it
/// from the simulator's sensors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorSample {
    /// AHRS attitude: bank, elevation, heading (rad).
    pub attitude: [f64; 3],
    /// Gyro rates p, q, r (rad/s).
    pub rates: [f64; 3],
    /// Specific force along the body axes (m/s²).
    pub accel: [f64; 3],
    /// Indicated airspeed (m/s).
    pub ias: f64,
    /// True airspeed (m/s).
    pub tas: f64,
    /// Barometric altitude above the field (m).
    pub baro_altitude: f64,
    /// GNSS position north, east, down of the field origin (m), delayed.
    pub gnss_pos: [f64; 3],
    /// GNSS velocity north, east, down (m/s), delayed.
    pub gnss_vel: [f64; 3],
    /// A new GNSS fix arrived since the previous sample.
    pub gnss_fresh: bool,
}

/// Builds [`Measurements`] from sensor samples.
#[derive(Debug, Clone, Copy)]
pub struct Estimator {
    gnss_delay: f64,
    pos: Ne,
    vel: Ne,
    initialised: bool,
}

fn rotate(v: Ne, angle: f64) -> Ne {
    let (s, c) = angle.sin_cos();
    Ne::new(c * v.n - s * v.e, s * v.n + c * v.e)
}

impl Estimator {
    /// An estimator for a GNSS with `gnss_delay` seconds of latency.
    pub fn new(gnss_delay: f64) -> Self {
        Self {
            gnss_delay,
            pos: Ne::default(),
            vel: Ne::default(),
            initialised: false,
        }
    }

    /// One estimate; `dt` is the time since the previous call.
    pub fn update(&mut self, s: &SensorSample, dt: f64) -> Measurements {
        let [phi, theta, _] = s.attitude;
        let [_, q, r] = s.rates;
        let psi_dot = (q * phi.sin() + r * phi.cos()) / theta.cos().max(0.1);
        if s.gnss_fresh || !self.initialised {
            let v = Ne::new(s.gnss_vel[0], s.gnss_vel[1]);
            let turn = psi_dot * self.gnss_delay;
            self.vel = rotate(v, turn);
            let v_mid = rotate(v, 0.5 * turn);
            self.pos = Ne::new(
                s.gnss_pos[0] + v_mid.n * self.gnss_delay,
                s.gnss_pos[1] + v_mid.e * self.gnss_delay,
            );
            self.initialised = true;
        } else {
            let v_mid = rotate(self.vel, 0.5 * psi_dot * dt);
            self.pos = Ne::new(self.pos.n + v_mid.n * dt, self.pos.e + v_mid.e * dt);
            self.vel = rotate(self.vel, psi_dot * dt);
        }
        Measurements {
            roll: phi,
            pitch: theta,
            yaw: s.attitude[2],
            rates: BodyRates {
                p: s.rates[0],
                q,
                r,
            },
            ias: s.ias,
            tas: s.tas,
            accel_x: s.accel[0],
            position: self.pos,
            altitude: s.baro_altitude,
            velocity: self.vel,
            climb_rate: -s.gnss_vel[2],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A steady turn: the delayed GNSS velocity is rotated to the present.
    #[test]
    fn delayed_velocity_is_rotated_by_the_turn() {
        let mut e = Estimator::new(0.1);
        let s = SensorSample {
            rates: [0.0, 0.0, 0.5], // ψ̇ = 0.5 rad/s, wings level
            gnss_vel: [20.0, 0.0, 0.0],
            gnss_fresh: true,
            ..SensorSample::default()
        };
        let m = e.update(&s, 0.004);
        let expected = rotate(Ne::new(20.0, 0.0), 0.05);
        assert!(
            (m.velocity.n - expected.n).abs() < 1e-12 && (m.velocity.e - expected.e).abs() < 1e-12
        );
        assert!(
            m.velocity.e > 0.9,
            "turning right rotates north velocity toward east"
        );
        assert!(
            (m.position.n - 2.0).abs() < 0.01,
            "position brought forward by ~v·delay"
        );
    }
}
