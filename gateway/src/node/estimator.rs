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
use plant_sim::sensors::{SensorOutputs, fresh};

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
    pub fn update(&mut self, s: &SensorOutputs, dt: f64) -> Measurements {
        let g = &s.gnss;
        let [phi, theta, _] = s.ahrs.euler;
        let [_, q, r] = s.ahrs.rates;
        let psi_dot = (q * phi.sin() + r * phi.cos()) / theta.cos().max(0.1);
        if s.fresh & fresh::GNSS != 0 || !self.initialised {
            let v = Ne::new(g.vel[0], g.vel[1]);
            let turn = psi_dot * self.gnss_delay;
            self.vel = rotate(v, turn);
            let v_mid = rotate(v, 0.5 * turn);
            self.pos = Ne::new(
                g.pos[0] + v_mid.n * self.gnss_delay,
                g.pos[1] + v_mid.e * self.gnss_delay,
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
            yaw: s.ahrs.euler[2],
            rates: BodyRates {
                p: s.ahrs.rates[0],
                q,
                r,
            },
            ias: s.air.ias,
            tas: s.air.tas,
            accel_x: s.imu.accel[0],
            position: self.pos,
            altitude: s.baro_altitude,
            velocity: self.vel,
            climb_rate: -g.vel[2],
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
        let mut s = SensorOutputs::default();
        s.ahrs.rates = [0.0, 0.0, 0.5]; // ψ̇ = 0.5 rad/s, wings level
        s.gnss.vel = [20.0, 0.0, 0.0];
        s.fresh = fresh::GNSS;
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
