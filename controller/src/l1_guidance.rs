//! L1 lateral guidance (Park, Deyst & How 2004, as in PX4's
//! `ECL_L1_Pos_Controller`): waypoint legs and loiter circles to a lateral
//! acceleration, then to a bank setpoint.
//!
//! Positions are local north/east (m); velocities are ground velocities.
//! A positive lateral acceleration turns right (positive bank).

use crate::limit::Limit;
use std::ops::Sub;

use crate::params::L1Params;

/// A 2-D north/east vector.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Ne {
    /// North (m or m/s).
    pub n: f64,
    /// East (m or m/s).
    pub e: f64,
}

impl Sub for Ne {
    type Output = Ne;
    /// Component-wise difference.
    fn sub(self, o: Ne) -> Ne {
        Ne::new(self.n - o.n, self.e - o.e)
    }
}

impl Ne {
    /// A new vector.
    pub const fn new(n: f64, e: f64) -> Self {
        Self { n, e }
    }
    /// Dot product.
    pub fn dot(self, o: Ne) -> f64 {
        self.n * o.n + self.e * o.e
    }
    /// 2-D cross product self × o (n·o.e − e·o.n).
    pub fn cross(self, o: Ne) -> f64 {
        self.n * o.e - self.e * o.n
    }
    /// Euclidean length.
    pub fn norm(self) -> f64 {
        self.n.hypot(self.e)
    }
    /// Unit vector (zero stays zero).
    pub fn unit(self) -> Ne {
        let l = self.norm();
        if l > 1e-9 {
            Ne::new(self.n / l, self.e / l)
        } else {
            Ne::default()
        }
    }
    /// Scaled by k.
    pub fn scale(self, k: f64) -> Ne {
        Ne::new(self.n * k, self.e * k)
    }
}

/// The result of one guidance evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct L1Output {
    /// Lateral acceleration demand (m/s², positive right).
    pub lateral_accel: f64,
    /// Signed cross-track error (m): distance from the leg's line, or r − R
    /// on a circle.
    pub crosstrack: f64,
    /// The L1 distance used (m).
    pub l1_distance: f64,
}

/// L1 guidance with its bank-setpoint slew state.
#[derive(Debug, Clone, Copy)]
pub struct L1Guidance {
    params: L1Params,
    roll_sp: f64,
}

impl L1Guidance {
    /// A new controller.
    pub fn new(params: L1Params) -> Self {
        Self {
            params,
            roll_sp: 0.0,
        }
    }

    fn ratio(&self) -> f64 {
        self.params.damping * self.params.period / std::f64::consts::PI
    }

    fn gain(&self) -> f64 {
        4.0 * self.params.damping * self.params.damping
    }

    /// The L1 distance at ground speed `vg`.
    pub fn l1_distance(&self, vg: f64) -> f64 {
        self.ratio() * vg.max(0.1)
    }

    /// Acceptance radius for a waypoint: min(NAV_ACC_RAD, L1).
    pub fn acceptance_radius(&self, vg: f64) -> f64 {
        self.params.acceptance_radius.min(self.l1_distance(vg))
    }

    /// Track the leg A → B.
    pub fn waypoint(&self, a: Ne, b: Ne, pos: Ne, vel: Ne) -> L1Output {
        let vg = vel.norm();
        let l1 = self.l1_distance(vg);
        let ab = b.sub(a);
        if ab.norm() < 1e-3 {
            return self.steer_to_point(b, pos, vel, l1);
        }
        let ab_u = ab.unit();
        let a_to_p = pos.sub(a);
        let along = a_to_p.dot(ab_u);
        let b_to_p_u = pos.sub(b).unit();
        let ab_to_bp = b_to_p_u.cross(ab_u).atan2(b_to_p_u.dot(ab_u));
        let dist_a = a_to_p.norm();
        let crosstrack = a_to_p.cross(ab_u);
        let eta = if dist_a > l1 && along / dist_a.max(1.0) < -std::f64::consts::FRAC_1_SQRT_2 {
            // behind A: fly to A
            let u = a_to_p.unit();
            u.cross(vel).atan2(vel.dot(u.scale(-1.0)))
        } else if ab_to_bp.abs() < 100f64.to_radians() {
            // past B: fly back to B
            b_to_p_u.cross(vel).atan2(vel.dot(b_to_p_u.scale(-1.0)))
        } else {
            let eta2 = vel.cross(ab_u).atan2(vel.dot(ab_u));
            let s = (crosstrack / l1.max(0.1)).limit(
                -std::f64::consts::FRAC_1_SQRT_2,
                std::f64::consts::FRAC_1_SQRT_2,
            );
            s.asin() + eta2
        };
        let eta = eta.limit(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
        L1Output {
            lateral_accel: self.gain() * vg * vg / l1 * eta.sin(),
            crosstrack,
            l1_distance: l1,
        }
    }

    fn steer_to_point(&self, target: Ne, pos: Ne, vel: Ne, l1: f64) -> L1Output {
        let vg = vel.norm();
        let u = pos.sub(target).unit();
        let eta = u
            .cross(vel)
            .atan2(vel.dot(u.scale(-1.0)))
            .limit(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
        L1Output {
            lateral_accel: self.gain() * vg * vg / l1 * eta.sin(),
            crosstrack: pos.sub(target).norm(),
            l1_distance: l1,
        }
    }

    /// Loiter around `center` with `radius`; `dir` = +1 clockwise (right
    /// turns), −1 counter-clockwise.
    pub fn loiter(&self, center: Ne, radius: f64, dir: f64, pos: Ne, vel: Ne) -> L1Output {
        let vg = vel.norm();
        let omega = 2.0 * std::f64::consts::PI / self.params.period;
        let k_x = omega * omega;
        let k_v = 2.0 * self.params.damping * omega;
        let l1 = self.l1_distance(vg);
        let c_to_p = pos.sub(center);
        let dist = c_to_p.norm();
        let u = c_to_p.unit();
        let xtrack_vel_center = u.cross(vel);
        let ltrack_vel_center = -vel.dot(u);
        let eta = xtrack_vel_center
            .atan2(ltrack_vel_center)
            .limit(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
        let accel_center = self.gain() * vg * vg / l1 * eta.sin();
        let xtrack_vel_circle = -ltrack_vel_center;
        let xtrack_err = dist - radius;
        let mut pd = xtrack_err * k_x + xtrack_vel_circle * k_v;
        let tangent_vel = xtrack_vel_center * dir;
        if tangent_vel < 0.0 {
            pd = pd.max(0.0);
        }
        let centripetal = tangent_vel * tangent_vel / (0.5 * radius).max(radius + xtrack_err);
        let accel_circle = dir * (pd + centripetal);
        let lateral_accel = if xtrack_err > 0.0 && dir * accel_center < dir * accel_circle {
            accel_center
        } else {
            accel_circle
        };
        L1Output {
            lateral_accel,
            crosstrack: xtrack_err,
            l1_distance: l1,
        }
    }

    /// Bank setpoint from a lateral acceleration: atan(a/g), limited to
    /// ±`roll_limit` and slewed at FW_L1_R_SLEW_MAX.
    pub fn roll_setpoint(&mut self, lateral_accel: f64, roll_limit: f64, dt: f64) -> f64 {
        let target = (lateral_accel / crate::G)
            .atan()
            .limit(-roll_limit, roll_limit);
        let target = if target.is_finite() { target } else { 0.0 };
        let max_step = self.params.roll_slew_max * dt;
        self.roll_sp += (target - self.roll_sp).limit(-max_step, max_step);
        self.roll_sp
    }

    /// Resets the slew state to `roll`.
    pub fn reset(&mut self, roll: f64) {
        self.roll_sp = roll;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn l1() -> L1Guidance {
        L1Guidance::new(L1Params {
            period: 20.0,
            damping: 0.75,
            ..L1Params::default()
        })
    }

    /// Known geometry: leg due north, aircraft 10 m east of it, flying north
    /// at 20 m/s. L1 = 0.75·20/π·20 = 95.49 m; η1 = asin(−10/95.49);
    /// a = 4·0.75²·400/95.49·sin η1 = −0.9855 m/s² (turn left, toward the leg).
    #[test]
    fn lateral_accel_for_known_geometry() {
        let g = l1();
        let out = g.waypoint(
            Ne::new(0.0, 0.0),
            Ne::new(1000.0, 0.0),
            Ne::new(100.0, 10.0),
            Ne::new(20.0, 0.0),
        );
        let l1d = 0.75 * 20.0 / std::f64::consts::PI * 20.0;
        assert!((out.l1_distance - l1d).abs() < 1e-9);
        let expected = 4.0 * 0.5625 * 400.0 / l1d * (-10.0 / l1d);
        assert!(
            (out.lateral_accel - expected).abs() < 1e-9,
            "{} vs {expected}",
            out.lateral_accel
        );
        assert!(out.lateral_accel < 0.0);
        assert!((out.crosstrack + 10.0).abs() < 1e-9);
    }

    #[test]
    fn on_track_aligned_gives_zero() {
        let g = l1();
        let out = g.waypoint(
            Ne::new(0.0, 0.0),
            Ne::new(0.0, 500.0),
            Ne::new(0.0, 100.0),
            Ne::new(0.0, 20.0),
        );
        assert!(out.lateral_accel.abs() < 1e-12);
    }

    #[test]
    fn heading_error_turns_toward_track() {
        let g = l1();
        // on the line, flying north-east on a north leg: must turn left
        let out = g.waypoint(
            Ne::new(0.0, 0.0),
            Ne::new(1000.0, 0.0),
            Ne::new(100.0, 0.0),
            Ne::new(14.0, 14.0),
        );
        assert!(out.lateral_accel < 0.0);
    }

    #[test]
    fn loiter_on_circle_gives_centripetal_accel() {
        let g = l1();
        // clockwise: north of centre flying east
        let out = g.loiter(
            Ne::new(0.0, 0.0),
            60.0,
            1.0,
            Ne::new(60.0, 0.0),
            Ne::new(0.0, 20.0),
        );
        assert!((out.lateral_accel - 400.0 / 60.0).abs() < 1e-9);
        assert!(out.crosstrack.abs() < 1e-12);
        let ccw = g.loiter(
            Ne::new(0.0, 0.0),
            60.0,
            -1.0,
            Ne::new(60.0, 0.0),
            Ne::new(0.0, -20.0),
        );
        assert!((ccw.lateral_accel + 400.0 / 60.0).abs() < 1e-9);
    }

    #[test]
    fn roll_setpoint_is_limited_and_slewed() {
        let mut g = l1();
        let dt = 0.004;
        let r = g.roll_setpoint(100.0, 0.6, dt);
        assert!((r - 90f64.to_radians() * dt).abs() < 1e-12);
        for _ in 0..1000 {
            g.roll_setpoint(100.0, 0.6, dt);
        }
        assert!((g.roll_setpoint(100.0, 0.6, dt) - 0.6).abs() < 1e-12);
    }
}
