//! The mission planner: a fixed-capacity leg list (catapult take-off and
//! climb-out, waypoints, a timed loiter, a landing approach with flare) and
//! the navigator that turns the active leg into guidance demands.

use crate::limit::Limit;
use serde::{Deserialize, Serialize};

use crate::error::ControllerError;
use std::ops::Sub;

use crate::l1_guidance::{L1Guidance, L1Output, Ne};
use crate::params::AutopilotParams;

/// Most legs a mission can hold (fixed so that a step never allocates).
pub const MAX_LEGS: usize = 16;

/// One mission leg. Altitudes are above the field (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Leg {
    /// Catapult launch and climb-out along the line home → `target`.
    Takeoff {
        /// Point T.
        target: Ne,
        /// Climb-out altitude.
        altitude: f64,
    },
    /// Fly the line from the previous leg's end to `target`.
    Waypoint {
        /// Leg end.
        target: Ne,
        /// Altitude.
        altitude: f64,
    },
    /// Circle `center` for `duration` seconds once on the circle.
    Loiter {
        /// Centre.
        center: Ne,
        /// Radius (m).
        radius: f64,
        /// +1 clockwise (right turns), −1 counter-clockwise.
        direction: f64,
        /// Time on the circle (s).
        duration: f64,
        /// Altitude.
        altitude: f64,
    },
    /// Glide-slope approach along the strip `approach` → `touchdown`, flare,
    /// touch-down and roll-out along the same line.
    Land {
        /// Start of the final approach (flown at the previous altitude).
        approach: Ne,
        /// Touch-down point.
        touchdown: Ne,
    },
}

impl Leg {
    /// The kind of leg, as mission files name it.
    pub fn kind(&self) -> &'static str {
        match self {
            Leg::Takeoff { .. } => "takeoff",
            Leg::Waypoint { .. } => "waypoint",
            Leg::Loiter { .. } => "loiter",
            Leg::Land { .. } => "land",
        }
    }
}

/// What is wrong with a leg's values, if anything.
fn leg_problem(l: &Leg) -> Option<String> {
    let alt = |a: f64| {
        (!(a.is_finite() && a > 0.0)).then(|| format!("altitude {a} m must be above the field"))
    };
    let point = |p: Ne, what: &str| {
        (!finite_ne(p)).then(|| format!("{what} ({}, {}) must be finite", p.n, p.e))
    };
    match *l {
        Leg::Takeoff { target, altitude } | Leg::Waypoint { target, altitude } => {
            point(target, "the target").or_else(|| alt(altitude))
        }
        Leg::Loiter {
            center,
            radius,
            direction,
            duration,
            altitude,
        } => point(center, "the centre")
            .or_else(|| {
                (!(radius.is_finite() && radius > 5.0))
                    .then(|| format!("radius {radius} m must be more than 5 m"))
            })
            .or_else(|| {
                (!(direction == 1.0 || direction == -1.0))
                    .then(|| format!("direction {direction} must be 1 (clockwise) or -1"))
            })
            .or_else(|| {
                (!(duration.is_finite() && duration >= 0.0))
                    .then(|| format!("duration {duration} s must be ≥ 0"))
            })
            .or_else(|| alt(altitude)),
        Leg::Land {
            approach,
            touchdown,
        } => point(approach, "the approach point")
            .or_else(|| point(touchdown, "the touch-down point"))
            .or_else(|| {
                let d = approach.sub(touchdown).norm();
                (d <= 10.0).then(|| {
                    format!("the approach starts {d:.1} m from the touch-down point: it needs more than 10 m")
                })
            }),
    }
}

/// A mission: legs plus the cruise airspeed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mission {
    legs: [Option<Leg>; MAX_LEGS],
    len: usize,
    /// Launch point.
    pub home: Ne,
    /// Cruise true-airspeed setpoint (m/s).
    pub cruise_airspeed: f64,
}

impl Mission {
    /// Builds and validates a mission. The first leg must be a take-off and
    /// the last a landing.
    pub fn new(home: Ne, cruise_airspeed: f64, legs: &[Leg]) -> Result<Self, ControllerError> {
        let err = |m: String| Err(ControllerError::Mission(m));
        if legs.is_empty() || legs.len() > MAX_LEGS {
            return err(format!("needs 1..={MAX_LEGS} legs, got {}", legs.len()));
        }
        if !matches!(legs[0], Leg::Takeoff { .. }) {
            return err("the first leg must be a take-off".into());
        }
        if !matches!(legs[legs.len() - 1], Leg::Land { .. }) {
            return err("the last leg must be a landing".into());
        }
        if !(cruise_airspeed.is_finite() && cruise_airspeed > 0.0) {
            return err(format!("cruise airspeed {cruise_airspeed} must be > 0"));
        }
        let mut arr = [None; MAX_LEGS];
        for (i, l) in legs.iter().enumerate() {
            if let Some(why) = leg_problem(l) {
                return err(format!("leg {i} ({}): {why}", l.kind()));
            }
            if i > 0 && matches!(l, Leg::Takeoff { .. }) {
                return err(format!("leg {i}: only the first leg may be a take-off"));
            }
            arr[i] = Some(*l);
        }
        Ok(Self {
            legs: arr,
            len: legs.len(),
            home,
            cruise_airspeed,
        })
    }

    /// Number of legs.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the mission has no legs (never true for a validated one).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Leg `i`.
    pub fn leg(&self, i: usize) -> Option<Leg> {
        self.legs.get(i).copied().flatten()
    }

    /// The start point of leg `i` (the previous leg's end; home for leg 0).
    pub fn leg_start(&self, i: usize) -> Ne {
        if i == 0 {
            return self.home;
        }
        match self.leg(i - 1) {
            Some(Leg::Takeoff { target, .. }) | Some(Leg::Waypoint { target, .. }) => target,
            Some(Leg::Loiter { center, .. }) => center,
            Some(Leg::Land { touchdown, .. }) => touchdown,
            None => self.home,
        }
    }

    /// The distance from `pos` to the desired path of leg `i`: the distance
    /// to the segment for lines, |r − R| for a loiter. Used for J_traj.
    pub fn path_error(&self, i: usize, pos: Ne) -> f64 {
        match self.leg(i) {
            Some(Leg::Takeoff { target, .. }) | Some(Leg::Waypoint { target, .. }) => {
                segment_distance(self.leg_start(i), target, pos)
            }
            Some(Leg::Loiter { center, radius, .. }) => (pos.sub(center).norm() - radius).abs(),
            Some(Leg::Land {
                approach,
                touchdown,
            }) => line_distance(approach, touchdown, pos),
            None => 0.0,
        }
    }
}

fn finite_ne(p: Ne) -> bool {
    p.n.is_finite() && p.e.is_finite()
}

fn segment_distance(a: Ne, b: Ne, p: Ne) -> f64 {
    let ab = b.sub(a);
    let l2 = ab.dot(ab);
    if l2 < 1e-9 {
        return p.sub(a).norm();
    }
    let t = (p.sub(a).dot(ab) / l2).limit(0.0, 1.0);
    p.sub(Ne::new(a.n + ab.n * t, a.e + ab.e * t)).norm()
}

fn line_distance(a: Ne, b: Ne, p: Ne) -> f64 {
    p.sub(a).cross(b.sub(a).unit()).abs()
}

/// The phase of flight, as reported in telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FlightPhase {
    /// Catapult launch and climb-out.
    #[default]
    Takeoff,
    /// Waypoint and loiter legs (the metrics' evaluation window).
    Cruise,
    /// The landing leg: alignment with the strip, then the glide slope.
    Approach,
    /// Flare below FW_LND_FLALT.
    Flare,
    /// On the ground after touch-down.
    Landed,
}

/// What the navigator asks of the inner loops for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavDemand {
    /// L1 result for the active leg.
    pub l1: L1Output,
    /// Altitude setpoint (m).
    pub altitude: f64,
    /// True-airspeed setpoint (m/s).
    pub airspeed: f64,
    /// Bank limit this step (rad).
    pub roll_limit: f64,
    /// Climb-out (throttle max, speed on pitch).
    pub climbout: bool,
    /// Minimum pitch setpoint (rad).
    pub pitch_min: f64,
    /// Override: fixed pitch setpoint and throttle (flare, landed).
    pub pitch_throttle_override: Option<(f64, f64)>,
    /// Phase.
    pub phase: FlightPhase,
    /// The leg this demand was computed for (the navigator may already have
    /// advanced to the next one).
    pub leg: usize,
}

/// Navigator state: the active leg and its timers.
#[derive(Debug, Clone, Copy)]
pub struct Navigator {
    mission: Mission,
    leg: usize,
    loiter_time: f64,
    on_circle: bool,
    phase: FlightPhase,
    complete: bool,
}

/// The vehicle state the navigator needs.
#[derive(Debug, Clone, Copy)]
pub struct NavInput {
    /// Position (north/east, m).
    pub pos: Ne,
    /// Ground velocity (m/s).
    pub vel: Ne,
    /// Altitude above the field (m).
    pub altitude: f64,
    /// Climb rate (m/s).
    pub climb_rate: f64,
}

impl Navigator {
    /// Starts at leg 0.
    pub fn new(mission: Mission) -> Self {
        Self {
            mission,
            leg: 0,
            loiter_time: 0.0,
            on_circle: false,
            phase: FlightPhase::Takeoff,
            complete: false,
        }
    }

    /// The mission.
    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    /// Active leg index.
    pub fn leg_index(&self) -> usize {
        self.leg
    }

    /// Current phase.
    pub fn phase(&self) -> FlightPhase {
        self.phase
    }

    /// True once landed and stopped.
    pub fn complete(&self) -> bool {
        self.complete
    }

    fn advance(&mut self) {
        if self.leg + 1 < self.mission.len() {
            self.leg += 1;
            self.loiter_time = 0.0;
            self.on_circle = false;
        }
    }

    /// One navigator step.
    pub fn update(
        &mut self,
        g: &L1Guidance,
        p: &AutopilotParams,
        x: &NavInput,
        dt: f64,
    ) -> NavDemand {
        let leg = self.leg;
        NavDemand {
            leg,
            ..self.update_leg(g, p, x, dt)
        }
    }

    fn update_leg(
        &mut self,
        g: &L1Guidance,
        p: &AutopilotParams,
        x: &NavInput,
        dt: f64,
    ) -> NavDemand {
        let cruise = self.mission.cruise_airspeed;
        let roll_limit = p.attitude.roll_limit;
        let vg = x.vel.norm();
        let a = self.mission.leg_start(self.leg);
        let base = |l1: L1Output, altitude: f64, phase: FlightPhase| NavDemand {
            l1,
            altitude,
            airspeed: cruise,
            roll_limit,
            climbout: false,
            pitch_min: p.attitude.pitch_limit_min,
            pitch_throttle_override: None,
            phase,
            leg: 0, // filled in by `update`
        };
        let Some(leg) = self.mission.leg(self.leg) else {
            return base(L1Output::default(), x.altitude, self.phase);
        };
        let accepted = |target: Ne| -> bool {
            let d = x.pos.sub(target);
            let ab = target.sub(a);
            d.norm() < g.acceptance_radius(vg) || (ab.norm() > 1.0 && d.dot(ab) > 0.0)
        };
        match leg {
            Leg::Takeoff { target, altitude } => {
                self.phase = FlightPhase::Takeoff;
                let l1 = g.waypoint(a, target, x.pos, x.vel);
                let low = x.altitude < 0.5 * altitude;
                if accepted(target) && !low {
                    self.phase = FlightPhase::Cruise;
                    self.advance();
                }
                NavDemand {
                    roll_limit: if x.altitude < 8.0 {
                        p.landing.roll_limit_ground
                    } else {
                        roll_limit
                    },
                    climbout: low,
                    pitch_min: if low {
                        p.landing.takeoff_pitch
                    } else {
                        p.attitude.pitch_limit_min
                    },
                    ..base(l1, altitude, FlightPhase::Takeoff)
                }
            }
            Leg::Waypoint { target, altitude } => {
                self.phase = FlightPhase::Cruise;
                let l1 = g.waypoint(a, target, x.pos, x.vel);
                if accepted(target) {
                    self.advance();
                }
                base(l1, altitude, FlightPhase::Cruise)
            }
            Leg::Loiter {
                center,
                radius,
                direction,
                duration,
                altitude,
            } => {
                self.phase = FlightPhase::Cruise;
                let l1 = g.loiter(center, radius, direction, x.pos, x.vel);
                if (x.pos.sub(center).norm() - radius).abs() < 10.0 {
                    self.on_circle = true;
                }
                if self.on_circle {
                    self.loiter_time += dt;
                    if self.loiter_time >= duration {
                        self.advance();
                    }
                }
                base(l1, altitude, FlightPhase::Cruise)
            }
            Leg::Land {
                approach,
                touchdown,
            } => self.land(g, p, x, approach, touchdown, cruise),
        }
    }

    fn land(
        &mut self,
        g: &L1Guidance,
        p: &AutopilotParams,
        x: &NavInput,
        approach: Ne,
        touchdown: Ne,
        cruise: f64,
    ) -> NavDemand {
        let dir = touchdown.sub(approach).unit();
        let far = Ne::new(touchdown.n + dir.n * 1000.0, touchdown.e + dir.e * 1000.0);
        let l1 = g.waypoint(approach, far, x.pos, x.vel);
        let to_go = touchdown.sub(x.pos).dot(dir);
        let start_alt = match self.mission.leg(self.leg.saturating_sub(1)) {
            Some(Leg::Waypoint { altitude, .. })
            | Some(Leg::Loiter { altitude, .. })
            | Some(Leg::Takeoff { altitude, .. }) => altitude,
            _ => 20.0,
        };
        let slope_alt = (to_go.max(0.0) * p.landing.glide_angle.tan()).min(start_alt);
        let approach_len = approach.sub(touchdown).norm();
        let on_final = to_go < approach_len;
        let lnd = &p.landing;
        // phase transitions (monotonic)
        if self.phase != FlightPhase::Flare && self.phase != FlightPhase::Landed {
            self.phase = FlightPhase::Approach;
        }
        if self.phase == FlightPhase::Approach && x.altitude < lnd.flare_alt {
            self.phase = FlightPhase::Flare;
        }
        if self.phase == FlightPhase::Flare && x.altitude < 0.3 && x.climb_rate.abs() < 0.5 {
            self.phase = FlightPhase::Landed;
        }
        if self.phase == FlightPhase::Landed && x.vel.norm() < 1.0 {
            self.complete = true;
        }
        let base = NavDemand {
            l1,
            altitude: if on_final { slope_alt } else { start_alt },
            airspeed: if on_final {
                lnd.approach_airspeed
            } else {
                cruise
            },
            roll_limit: p.attitude.roll_limit,
            climbout: false,
            pitch_min: p.attitude.pitch_limit_min,
            pitch_throttle_override: None,
            phase: self.phase,
            leg: self.leg,
        };
        match self.phase {
            FlightPhase::Flare => NavDemand {
                roll_limit: lnd.roll_limit_ground,
                pitch_throttle_override: Some((lnd.flare_pitch, 0.0)),
                ..base
            },
            FlightPhase::Landed => NavDemand {
                roll_limit: lnd.roll_limit_ground,
                pitch_throttle_override: Some((0.0, 0.0)),
                ..base
            },
            FlightPhase::Approach => NavDemand {
                roll_limit: if x.altitude < 8.0 {
                    lnd.roll_limit_ground
                } else {
                    p.attitude.roll_limit
                },
                ..base
            },
            _ => {
                let _ = g;
                base
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mission() -> Mission {
        Mission::new(
            Ne::new(0.0, 0.0),
            22.0,
            &[
                Leg::Takeoff {
                    target: Ne::new(300.0, 0.0),
                    altitude: 20.0,
                },
                Leg::Loiter {
                    center: Ne::new(400.0, 150.0),
                    radius: 65.0,
                    direction: 1.0,
                    duration: 60.0,
                    altitude: 20.0,
                },
                Leg::Land {
                    approach: Ne::new(300.0, -100.0),
                    touchdown: Ne::new(0.0, -100.0),
                },
            ],
        )
        .expect("valid mission")
    }

    #[test]
    fn validation_rejects_bad_missions() {
        let land = Leg::Land {
            approach: Ne::new(300.0, 0.0),
            touchdown: Ne::new(0.0, 0.0),
        };
        let tko = Leg::Takeoff {
            target: Ne::new(100.0, 0.0),
            altitude: 20.0,
        };
        assert!(Mission::new(Ne::default(), 22.0, &[]).is_err());
        assert!(Mission::new(Ne::default(), 22.0, &[land]).is_err());
        assert!(Mission::new(Ne::default(), 22.0, &[tko]).is_err());
        assert!(Mission::new(Ne::default(), f64::NAN, &[tko, land]).is_err());
        let bad_loiter = Leg::Loiter {
            center: Ne::default(),
            radius: 1.0,
            direction: 1.0,
            duration: 1.0,
            altitude: 20.0,
        };
        assert!(Mission::new(Ne::default(), 22.0, &[tko, bad_loiter, land]).is_err());
        assert!(Mission::new(Ne::default(), 22.0, &[tko, land]).is_ok());
    }

    #[test]
    fn path_error_is_distance_to_segment_and_circle() {
        let m = mission();
        assert!((m.path_error(0, Ne::new(100.0, 7.0)) - 7.0).abs() < 1e-12);
        assert!((m.path_error(1, Ne::new(400.0, 150.0 + 70.0)) - 5.0).abs() < 1e-12);
        assert!((m.path_error(2, Ne::new(100.0, -103.0)) - 3.0).abs() < 1e-12);
    }

    #[test]
    fn takeoff_advances_at_target() {
        let m = mission();
        let mut nav = Navigator::new(m);
        let g = L1Guidance::new(Default::default());
        let p = AutopilotParams::default();
        let x = NavInput {
            pos: Ne::new(295.0, 0.0),
            vel: Ne::new(22.0, 0.0),
            altitude: 20.0,
            climb_rate: 0.0,
        };
        nav.update(&g, &p, &x, 0.004);
        assert_eq!(nav.leg_index(), 1);
        assert_eq!(nav.phase(), FlightPhase::Cruise);
    }

    #[test]
    fn loiter_times_out_after_duration_on_circle() {
        let m = mission();
        let mut nav = Navigator::new(m);
        let g = L1Guidance::new(Default::default());
        let p = AutopilotParams::default();
        nav.advance();
        let x = NavInput {
            pos: Ne::new(465.0, 150.0),
            vel: Ne::new(0.0, 22.0),
            altitude: 20.0,
            climb_rate: 0.0,
        };
        for _ in 0..(59.0 / 0.004) as usize {
            nav.update(&g, &p, &x, 0.004);
        }
        assert_eq!(nav.leg_index(), 1);
        for _ in 0..(2.0 / 0.004) as usize {
            nav.update(&g, &p, &x, 0.004);
        }
        assert_eq!(nav.leg_index(), 2);
    }
}
