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

    /// The cross-track error of `pos` on leg `i`: the perpendicular
    /// distance to the leg's line (through its start and its target), |r −
    /// R| for a loiter. Unlike [`Mission::path_error`] it holds no
    /// along-track part: an aircraft short of a leg's start (the previous
    /// leg is accepted within the acceptance radius, some 14 m out) is on
    /// its line, not 14 m off its path.
    pub fn cross_track_error(&self, i: usize, pos: Ne) -> f64 {
        match self.leg(i) {
            Some(Leg::Takeoff { target, .. }) | Some(Leg::Waypoint { target, .. }) => {
                let start = self.leg_start(i);
                if target.sub(start).norm() < 1e-9 {
                    pos.sub(start).norm()
                } else {
                    line_distance(start, target, pos)
                }
            }
            _ => self.path_error(i, pos),
        }
    }

    /// Both distances of `pos` to leg `i`'s path (J_traj's and J_xtrack's).
    pub fn path_errors(&self, i: usize, pos: Ne) -> PathErrors {
        PathErrors {
            to_path: self.path_error(i, pos),
            cross_track: self.cross_track_error(i, pos),
        }
    }
}

/// How far a position is from a leg's path (m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PathErrors {
    /// To the path ([`Mission::path_error`]): J_traj.
    pub to_path: f64,
    /// Across the path ([`Mission::cross_track_error`]): J_xtrack.
    pub cross_track: f64,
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
    /// Maximum pitch setpoint (rad).
    pub pitch_max: f64,
    /// Maximum throttle (0..1).
    pub throttle_max: f64,
    /// Height-rate setpoint for TECS (m/s), bypassing its altitude loop
    /// (the flare).
    pub height_rate: Option<f64>,
    /// Rate of the altitude setpoint (m/s): the glide slope's sink.
    pub height_rate_ff: f64,
    /// FW_THRTC_SC on this step (1 outside the landing).
    pub alt_tc_scale: f64,
    /// FW_T_SPDWEIGHT on this step, if not the parameter's.
    pub speed_weight: Option<f64>,
    /// FW_T_PTCH_DAMP on this step, if not the parameter's.
    pub pitch_damp: Option<f64>,
    /// Sink-rate limit on this step (m/s), if not FW_T_SINK_MAX.
    pub sink_max: Option<f64>,
    /// Weight of the TECS throttle against the throttle held from the
    /// flare's start (1 outside the flare; ramps 0 → 1 over FW_LND_FL_TIME).
    pub throttle_blend: f64,
    /// Override: fixed pitch setpoint and throttle (landed).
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
    /// Time since the flare started (s).
    flare_time: f64,
    /// Height rate when the flare started (m/s).
    flare_hdot0: f64,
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
            flare_time: 0.0,
            flare_hdot0: 0.0,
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
            pitch_max: p.attitude.pitch_limit_max,
            throttle_max: p.tecs.thr_max,
            height_rate: None,
            height_rate_ff: 0.0,
            alt_tc_scale: 1.0,
            speed_weight: None,
            pitch_damp: None,
            sink_max: None,
            throttle_blend: 1.0,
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
            } => self.land(g, p, x, approach, touchdown, cruise, dt),
        }
    }

    /// The landing leg as PX4's `control_auto_landing_straight`: the glide
    /// slope at FW_LND_AIRSPD_SC × FW_AIRSPD_MIN with its sink fed forward
    /// and FW_T_ALT_TC scaled by FW_THRTC_SC; the flare from
    /// max(FW_LND_FL_TIME × sink rate, FW_LND_FLALT), where over
    /// FW_LND_FL_TIME (with √ of the elapsed fraction, as PX4) the
    /// height-rate setpoint goes from the sink at the flare's start to
    /// −FW_LND_FL_SINK, the pitch limits to FW_LND_FL_PMIN/PMAX and the
    /// throttle limit to idle, the throttle blended from its value at the
    /// flare's start; on the ground, pitch 0 and throttle idle.
    #[allow(clippy::too_many_arguments)]
    fn land(
        &mut self,
        g: &L1Guidance,
        p: &AutopilotParams,
        x: &NavInput,
        approach: Ne,
        touchdown: Ne,
        cruise: f64,
        dt: f64,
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
        let lnd = &p.landing;
        let tan_glide = lnd.glide_angle.tan();
        let slope_alt = (to_go.max(0.0) * tan_glide).min(start_alt);
        let approach_len = approach.sub(touchdown).norm();
        let on_final = to_go < approach_len;
        let on_slope = on_final && to_go > 0.0 && to_go * tan_glide < start_alt;
        let sink = -x.climb_rate;
        // phase transitions (monotonic)
        if self.phase != FlightPhase::Flare && self.phase != FlightPhase::Landed {
            self.phase = FlightPhase::Approach;
        }
        // PX4 flares at FW_LND_FL_TIME × the sink rate (or FW_LND_FLALT);
        // the sink is taken at most at the approach's sink limit, so a gust
        // that drops the aircraft for a moment does not start the flare
        // (throttle to idle) metres too high, where it would float and stall.
        let sink_limit = (lnd.approach_airspeed * lnd.glide_angle.sin()).max(lnd.sink_rate_target);
        let flare_alt = (lnd.flare_time * sink.min(sink_limit)).max(lnd.flare_alt);
        if self.phase == FlightPhase::Approach && x.altitude < flare_alt {
            self.phase = FlightPhase::Flare;
            self.flare_time = 0.0;
            self.flare_hdot0 = x.climb_rate;
        }
        if self.phase == FlightPhase::Flare && x.altitude < 0.3 && x.climb_rate.abs() < 0.5 {
            self.phase = FlightPhase::Landed;
        }
        if self.phase == FlightPhase::Landed && x.vel.norm() < 1.0 {
            self.complete = true;
        }
        let a = &p.attitude;
        let base = NavDemand {
            l1,
            altitude: if on_final { slope_alt } else { start_alt },
            airspeed: if on_final {
                lnd.approach_airspeed
            } else {
                cruise
            },
            roll_limit: a.roll_limit,
            climbout: false,
            pitch_min: a.pitch_limit_min,
            pitch_max: a.pitch_limit_max,
            throttle_max: p.tecs.thr_max,
            height_rate: None,
            height_rate_ff: if on_slope {
                -x.vel.dot(dir).max(0.0) * tan_glide
            } else {
                0.0
            },
            alt_tc_scale: if on_final { lnd.alt_tc_scale } else { 1.0 },
            speed_weight: on_final.then_some(lnd.approach_speed_weight),
            pitch_damp: on_final.then_some(lnd.pitch_damp),
            // PX4: the sink limit opened to the glide slope's sink (at the
            // landing airspeed) or FW_T_SINK_R_SP, whichever is more.
            sink_max: on_final.then_some(sink_limit),
            throttle_blend: 1.0,
            pitch_throttle_override: None,
            phase: self.phase,
            leg: self.leg,
        };
        match self.phase {
            FlightPhase::Flare => {
                let k = (self.flare_time / lnd.flare_time).limit(0.0, 1.0);
                self.flare_time += dt;
                let ks = k.sqrt();
                let mix = |to: f64, from: f64| ks * to + (1.0 - ks) * from;
                NavDemand {
                    roll_limit: lnd.roll_limit_ground,
                    height_rate: Some(mix(-lnd.flare_sink, self.flare_hdot0)),
                    height_rate_ff: 0.0,
                    pitch_min: mix(lnd.flare_pitch_min, a.pitch_limit_min),
                    pitch_max: mix(lnd.flare_pitch_max, a.pitch_limit_max),
                    throttle_max: mix(p.tecs.thr_min, p.tecs.thr_max),
                    speed_weight: Some(lnd.flare_speed_weight),
                    pitch_damp: Some(lnd.pitch_damp),
                    sink_max: None,
                    throttle_blend: k,
                    ..base
                }
            }
            FlightPhase::Landed => NavDemand {
                roll_limit: lnd.roll_limit_ground,
                pitch_throttle_override: Some((0.0, p.tecs.thr_min)),
                ..base
            },
            FlightPhase::Approach => NavDemand {
                roll_limit: if x.altitude < 8.0 {
                    lnd.roll_limit_ground
                } else {
                    a.roll_limit
                },
                ..base
            },
            _ => base,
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
        // 10 m short of leg 0's start (home) and 2 m to its side: √104 m
        // from the segment, 2 m across its line
        let short = m.path_errors(0, Ne::new(-10.0, 2.0));
        assert!((short.to_path - 104f64.sqrt()).abs() < 1e-9, "{short:?}");
        assert!((short.cross_track - 2.0).abs() < 1e-9, "{short:?}");
        // beside the segment both agree, and a loiter's are the same
        let on = m.path_errors(0, Ne::new(100.0, 7.0));
        assert_eq!(on.to_path, on.cross_track);
        let lo = m.path_errors(1, Ne::new(400.0, 150.0 + 70.0));
        assert_eq!(lo.to_path, lo.cross_track);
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

    #[test]
    fn flare_starts_at_flare_time_times_the_capped_sink_and_ramps_to_its_sink_rate() {
        let m = mission();
        let mut nav = Navigator::new(m);
        let g = L1Guidance::new(Default::default());
        let p = AutopilotParams::default();
        nav.advance();
        nav.advance();
        let at = |alt: f64, climb: f64| NavInput {
            pos: Ne::new(50.0, -100.0),
            vel: Ne::new(-19.0, 0.0),
            altitude: alt,
            climb_rate: climb,
        };
        // 3.5 m sinking at 4 m/s: below 1 s × 4 m/s, but the sink counts
        // only up to the approach's limit (2 m/s): a gust's sink does not
        // start the flare above FW_LND_FLALT.
        let d = nav.update(&g, &p, &at(3.5, -4.0), 0.004);
        assert_eq!(d.phase, FlightPhase::Approach);
        let d = nav.update(&g, &p, &at(2.9, -4.0), 0.004);
        assert_eq!(d.phase, FlightPhase::Flare);
        assert_eq!(d.height_rate, Some(-4.0));
        let mut d = d;
        for _ in 0..(1.1 / 0.004) as usize {
            d = nav.update(&g, &p, &at(2.0, -1.0), 0.004);
        }
        assert_eq!(d.height_rate, Some(-p.landing.flare_sink));
        assert!((d.pitch_min - p.landing.flare_pitch_min).abs() < 1e-12);
        assert!((d.throttle_max - p.tecs.thr_min).abs() < 1e-12);
        assert!((d.throttle_blend - 1.0).abs() < 1e-12);
    }
}
