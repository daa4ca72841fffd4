//! The last stage before the bus: each surface's deflection limits and
//! rate limit from the profile's calibration, applied after allocation,
//! then the calibration to servo commands. Saturation is counted per
//! surface. Fixed-size state, no allocation.

use controller::ActuatorCommands;
use dbc::surface::SURFACES;
use serde::{Deserialize, Serialize};

use crate::profile::calibration::Calibration;

/// How often the limits acted, per surface (bus order), in control cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct OutputSaturation {
    /// Cycles commanded (armed).
    pub cycles: u64,
    /// Cycles at a deflection limit (the allocation asked for at least
    /// the limit).
    pub at_limit: [u64; SURFACES],
    /// Cycles whose change was cut by the rate limit.
    pub rate_limited: [u64; SURFACES],
}

impl OutputSaturation {
    /// The share of commanded cycles the most-saturated surface spent at a
    /// deflection limit.
    pub fn worst_at_limit_share(&self) -> f64 {
        let worst = self.at_limit.iter().copied().max().unwrap_or(0);
        if self.cycles == 0 {
            0.0
        } else {
            worst as f64 / self.cycles as f64
        }
    }
}

/// Limits, rate limits and calibration between the allocation and the bus.
#[derive(Debug, Clone, Copy)]
pub struct ActuatorOutput {
    cal: Calibration,
    max_throttle: f64,
    last: [f64; SURFACES],
    started: bool,
    sat: OutputSaturation,
}

/// What goes on the bus in one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoCommands {
    /// The deflections after the limits (rad, bus order).
    pub deflections: [f64; SURFACES],
    /// The servo commands (rad in the servo's frame, bus order).
    pub servo: [f64; SURFACES],
    /// Throttle (0..1).
    pub throttle: f64,
}

impl ActuatorOutput {
    /// The output stage of an airframe with this calibration.
    pub fn new(cal: Calibration, max_throttle: f64) -> Self {
        Self {
            cal,
            max_throttle,
            last: [0.0; SURFACES],
            started: false,
            sat: OutputSaturation::default(),
        }
    }

    /// The calibration.
    pub fn calibration(&self) -> &Calibration {
        &self.cal
    }

    /// Saturation so far.
    pub fn saturation(&self) -> &OutputSaturation {
        &self.sat
    }

    /// One cycle: the allocation's commands limited, rate-limited over
    /// `dt` seconds and calibrated. The first cycle is not rate-limited
    /// (the servo starts wherever it is).
    pub fn apply(&mut self, act: &ActuatorCommands, dt: f64) -> ServoCommands {
        let mut deflections = [0.0; SURFACES];
        let mut servo = [0.0; SURFACES];
        self.sat.cycles += 1;
        for (i, want) in act.deflections().into_iter().enumerate() {
            let c = &self.cal[i];
            let want = if want.is_finite() { want } else { 0.0 };
            let mut d = want.clamp(c.min, c.max);
            if want >= c.max || want <= c.min {
                self.sat.at_limit[i] += 1;
            }
            if self.started {
                let step = c.max_rate * dt;
                let prev = self.last[i];
                if (d - prev).abs() > step {
                    d = prev + (d - prev).clamp(-step, step);
                    self.sat.rate_limited[i] += 1;
                }
            }
            self.last[i] = d;
            deflections[i] = d;
            servo[i] = c.to_servo(d);
        }
        self.started = true;
        let throttle = if act.throttle.is_finite() {
            act.throttle.clamp(0.0, self.max_throttle)
        } else {
            0.0
        };
        ServoCommands {
            deflections,
            servo,
            throttle,
        }
    }

    /// Surfaces at trim (neutral) and the ESC at zero: what is sent on
    /// disarming.
    pub fn neutral(&self) -> ServoCommands {
        ServoCommands {
            deflections: [0.0; SURFACES],
            servo: self.cal.map(|c| c.to_servo(0.0)),
            throttle: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::calibration::{BENCH_CALIBRATION, SurfaceCalibration};

    fn cmds(d: f64) -> ActuatorCommands {
        ActuatorCommands {
            left_aileron: d,
            right_aileron: -d,
            elevator: d,
            rudder: 0.0,
            throttle: 1.0,
        }
    }

    #[test]
    fn limits_then_rate_limits_then_calibrates() {
        let mut cal = BENCH_CALIBRATION;
        cal[0] = SurfaceCalibration {
            direction: -1.0,
            trim: 0.02,
            max: 0.2,
            max_rate: 1.0,
            ..cal[0]
        };
        let mut out = ActuatorOutput::new(cal, 0.8);
        let first = out.apply(&cmds(0.0), 0.004);
        assert_eq!(first.deflections[0], 0.0);
        assert!((first.servo[0] - 0.02).abs() < 1e-12, "trim");
        let second = out.apply(&cmds(0.5), 0.004);
        // 1 rad/s over 4 ms
        assert!((second.deflections[0] - 0.004).abs() < 1e-12);
        assert!((second.servo[0] - (0.02 - 0.004)).abs() < 1e-12, "reversed");
        assert_eq!(second.throttle, 0.8);
        for _ in 0..100 {
            out.apply(&cmds(0.5), 0.004);
        }
        let s = out.saturation();
        assert_eq!(s.cycles, 102);
        assert_eq!(s.at_limit[0], 101, "0.5 rad is beyond the 0.2 rad limit");
        // 0.2 rad at 4 mrad a cycle: 49 steps cut, the 50th lands on the limit
        assert_eq!(s.rate_limited[0], 49);
        assert_eq!(s.at_limit[3], 0);
        assert!((out.neutral().servo[0] - 0.02).abs() < 1e-12);
        assert!(out.neutral().throttle == 0.0);
    }
}
