//! Mission files (TOML): a home position and legs whose points are given
//! either geodetically (`lat`, `lon`) or in metres from home (`north`,
//! `east`), altitudes above home (`alt`) or above mean sea level
//! (`alt_amsl`). Resolved into the autopilot's [`Mission`] in the local
//! frame about home with PX4's projection ([`MapProjection`]).
//!
//! ```toml
//! cruise_airspeed = 22.0
//! [home]
//! lat = 47.397742
//! lon = 8.545594
//! alt_amsl = 488.0
//! [[legs]]
//! kind = "takeoff"
//! north = 250.0
//! east = 0.0
//! alt = 20.0
//! [[legs]]
//! kind = "loiter"
//! lat = 47.40176
//! lon = 8.54646
//! radius = 65.0
//! direction = "clockwise"
//! turns = 2
//! alt = 20.0
//! [[legs]]
//! kind = "land"
//! approach = { north = 500.0, east = -80.0 }
//! touchdown = { north = 100.0, east = -80.0 }
//! ```

use controller::{GeoPoint, Leg, MapProjection, Mission, Ne};
use serde::Deserialize;

use super::ProfileError;

/// How far from home a mission's point may be (m).
pub const MAX_RANGE: f64 = 50_000.0;
/// How high above home a leg may fly (m).
pub const MAX_HEIGHT: f64 = 3_000.0;
/// The longest loiter (s on the circle).
pub const MAX_LOITER: f64 = 86_400.0;

/// The paper's mission, `missions/paper.toml`, embedded (the default).
pub const PAPER_MISSION: &str = include_str!("../../../missions/paper.toml");

/// A point of a leg: geodetic or north/east of home, never both.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct PointSpec {
    /// Metres north of home.
    pub north: Option<f64>,
    /// Metres east of home.
    pub east: Option<f64>,
    /// Latitude (deg).
    pub lat: Option<f64>,
    /// Longitude (deg).
    pub lon: Option<f64>,
}

/// Loiter direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Right turns.
    Clockwise,
    /// Left turns.
    CounterClockwise,
}

/// The point and altitude of a take-off or waypoint leg.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointLeg {
    /// Metres north of home.
    pub north: Option<f64>,
    /// Metres east of home.
    pub east: Option<f64>,
    /// Latitude (deg).
    pub lat: Option<f64>,
    /// Longitude (deg).
    pub lon: Option<f64>,
    /// Altitude above home (m).
    pub alt: Option<f64>,
    /// Altitude above mean sea level (m).
    pub alt_amsl: Option<f64>,
}

/// A loiter leg: its centre and altitude, radius, direction, and how long.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoiterLeg {
    /// Metres north of home (centre).
    pub north: Option<f64>,
    /// Metres east of home (centre).
    pub east: Option<f64>,
    /// Latitude of the centre (deg).
    pub lat: Option<f64>,
    /// Longitude of the centre (deg).
    pub lon: Option<f64>,
    /// Altitude above home (m).
    pub alt: Option<f64>,
    /// Altitude above mean sea level (m).
    pub alt_amsl: Option<f64>,
    /// Radius (m), more than 5.
    pub radius: f64,
    /// Turn direction.
    pub direction: Direction,
    /// Seconds on the circle.
    pub duration: Option<f64>,
    /// Turns on the circle (converted to a duration at the cruise airspeed
    /// in still air).
    pub turns: Option<f64>,
}

/// A landing leg.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandLeg {
    /// Start of the final approach (flown at the previous altitude).
    pub approach: PointSpec,
    /// Touch-down point (on the field, at home's altitude).
    pub touchdown: PointSpec,
}

/// One leg as written in the file.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LegSpec {
    /// Catapult launch and climb-out towards the point.
    Takeoff(PointLeg),
    /// Fly the line from the previous leg's end to the point.
    Waypoint(PointLeg),
    /// Circle the point for a duration or a number of turns.
    Loiter(LoiterLeg),
    /// Glide-slope approach from `approach` to `touchdown`, flare,
    /// touch-down and roll-out.
    Land(LandLeg),
}

impl PointLeg {
    fn point(&self) -> PointSpec {
        PointSpec {
            north: self.north,
            east: self.east,
            lat: self.lat,
            lon: self.lon,
        }
    }
}

impl LoiterLeg {
    fn point(&self) -> PointSpec {
        PointSpec {
            north: self.north,
            east: self.east,
            lat: self.lat,
            lon: self.lon,
        }
    }
}

/// A mission file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionFile {
    /// A name for reports.
    #[serde(default)]
    pub name: String,
    /// Cruise true airspeed (m/s).
    pub cruise_airspeed: f64,
    /// Home: the launch point and the origin of the local frame.
    pub home: GeoPoint,
    /// The legs, a take-off first and a landing last.
    pub legs: Vec<LegSpec>,
}

/// A mission resolved into the local frame about its home.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResolvedMission {
    /// The autopilot's mission (north/east metres, altitudes above home).
    pub mission: Mission,
    /// Home (geodetic).
    pub home: GeoPoint,
}

impl MissionFile {
    /// Parses a mission file; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, ProfileError> {
        toml::from_str(text).map_err(|e| ProfileError::new(file, "", e.to_string()))
    }

    /// Resolves the legs about `home` (the file's own home unless a
    /// profile overrides it).
    pub fn resolve(&self, file: &str, home: GeoPoint) -> Result<ResolvedMission, ProfileError> {
        if !home.is_valid() {
            return Err(ProfileError::new(
                file,
                "home",
                format!(
                    "lat {} / lon {} / alt_amsl {} is not a position (lat within ±90°, lon within ±180°)",
                    home.lat, home.lon, home.alt_amsl
                ),
            ));
        }
        let r = Resolver {
            file,
            home,
            proj: MapProjection::new(home.lat, home.lon),
            cruise: self.cruise_airspeed,
        };
        let legs = self
            .legs
            .iter()
            .enumerate()
            .map(|(i, l)| r.leg(i, l))
            .collect::<Result<Vec<_>, _>>()?;
        let mission = Mission::new(Ne::new(0.0, 0.0), self.cruise_airspeed, &legs)
            .map_err(|e| ProfileError::new(file, "legs", e.to_string()))?;
        Ok(ResolvedMission { mission, home })
    }
}

/// Turns the legs of a file into the autopilot's, about home.
struct Resolver<'a> {
    file: &'a str,
    home: GeoPoint,
    proj: MapProjection,
    cruise: f64,
}

impl Resolver<'_> {
    fn err(&self, field: String, m: String) -> ProfileError {
        ProfileError::new(self.file, &field, m)
    }

    /// A point of leg `i` (`name`: the field, empty for the leg's own).
    fn point(&self, i: usize, name: &str, p: PointSpec) -> Result<Ne, ProfileError> {
        let field = if name.is_empty() {
            format!("legs[{i}]")
        } else {
            format!("legs[{i}].{name}")
        };
        match (p.north, p.east, p.lat, p.lon) {
            (Some(n), Some(e), None, None) => {
                if !(n.is_finite() && e.is_finite()) {
                    return Err(self.err(field, format!("north {n} / east {e} must be finite")));
                }
                self.near_home(field, Ne::new(n, e))
            }
            (None, None, Some(lat), Some(lon)) => {
                let g = GeoPoint {
                    lat,
                    lon,
                    alt_amsl: 0.0,
                };
                if !g.is_valid() {
                    return Err(self.err(field, format!("lat {lat} / lon {lon} is not a position")));
                }
                self.near_home(field, self.proj.project(lat, lon))
            }
            _ => Err(self.err(
                field,
                "give the point as `north` and `east` (m from home) or as `lat` and `lon` (deg), not both and not one of a pair".into(),
            )),
        }
    }

    /// A point no further than [`MAX_RANGE`] from home (a point further
    /// away is a typing error, or a home that does not belong to the
    /// mission).
    fn near_home(&self, field: String, p: Ne) -> Result<Ne, ProfileError> {
        let d = p.norm();
        if d > MAX_RANGE {
            return Err(self.err(
                field,
                format!(
                    "{:.1} km from home ({:.6}°, {:.6}°): more than {:.0} km; a typing error, or a home that is not this mission's?",
                    d / 1000.0,
                    self.home.lat,
                    self.home.lon,
                    MAX_RANGE / 1000.0
                ),
            ));
        }
        Ok(p)
    }

    /// The altitude above home of leg `i`.
    fn altitude(&self, i: usize, alt: Option<f64>, amsl: Option<f64>) -> Result<f64, ProfileError> {
        let a = match (alt, amsl) {
            (Some(a), None) => a,
            (None, Some(a)) => a - self.home.alt_amsl,
            _ => {
                return Err(self.err(
                    format!("legs[{i}]"),
                    "give the altitude as `alt` (m above home) or `alt_amsl`, one of them".into(),
                ));
            }
        };
        if !(a.is_finite() && a > 0.0 && a <= MAX_HEIGHT) {
            return Err(self.err(
                format!("legs[{i}]"),
                format!(
                    "{a} m above home ({:.1} m AMSL): must be above home and at most {MAX_HEIGHT:.0} m above it",
                    a + self.home.alt_amsl
                ),
            ));
        }
        Ok(a)
    }

    fn loiter_time(
        &self,
        i: usize,
        radius: f64,
        duration: Option<f64>,
        turns: Option<f64>,
    ) -> Result<f64, ProfileError> {
        let field = format!("legs[{i}]");
        if !(radius.is_finite() && radius > 5.0 && radius <= 5000.0) {
            return Err(self.err(field, format!("radius {radius} m must be within 5..5000 m")));
        }
        let t = match (duration, turns) {
            (Some(d), None) => d,
            (None, Some(t)) => {
                if !(t.is_finite() && t >= 0.0) {
                    return Err(self.err(field, format!("turns {t} must be ≥ 0")));
                }
                t * std::f64::consts::TAU * radius / self.cruise
            }
            (Some(_), Some(_)) => {
                return Err(self.err(
                    field,
                    "a loiter takes `duration` (s) or `turns`, not both".into(),
                ));
            }
            (None, None) => {
                return Err(self.err(field, "a loiter needs `duration` (s) or `turns`".into()));
            }
        };
        if !(t.is_finite() && (0.0..=MAX_LOITER).contains(&t)) {
            return Err(self.err(
                field,
                format!("{t:.0} s on the circle: must be within 0..{MAX_LOITER:.0} s"),
            ));
        }
        Ok(t)
    }

    fn leg(&self, i: usize, l: &LegSpec) -> Result<Leg, ProfileError> {
        Ok(match l {
            LegSpec::Takeoff(p) => Leg::Takeoff {
                target: self.point(i, "", p.point())?,
                altitude: self.altitude(i, p.alt, p.alt_amsl)?,
            },
            LegSpec::Waypoint(p) => Leg::Waypoint {
                target: self.point(i, "", p.point())?,
                altitude: self.altitude(i, p.alt, p.alt_amsl)?,
            },
            LegSpec::Loiter(o) => Leg::Loiter {
                center: self.point(i, "", o.point())?,
                radius: o.radius,
                direction: match o.direction {
                    Direction::Clockwise => 1.0,
                    Direction::CounterClockwise => -1.0,
                },
                duration: self.loiter_time(i, o.radius, o.duration, o.turns)?,
                altitude: self.altitude(i, o.alt, o.alt_amsl)?,
            },
            LegSpec::Land(l) => Leg::Land {
                approach: self.point(i, "approach", l.approach)?,
                touchdown: self.point(i, "touchdown", l.touchdown)?,
            },
        })
    }
}

/// The paper's mission (`missions/paper.toml`) with another loiter time.
pub fn paper_mission(loiter_seconds: Option<f64>) -> Result<ResolvedMission, ProfileError> {
    let mut f = MissionFile::parse(PAPER_MISSION, "missions/paper.toml")?;
    if let Some(t) = loiter_seconds {
        for l in &mut f.legs {
            if let LegSpec::Loiter(o) = l {
                o.duration = Some(t);
                o.turns = None;
            }
        }
    }
    let home = f.home;
    f.resolve("missions/paper.toml", home)
}

/// How long a flight of `m` may take before it counts as not completed
/// (s of sim time): twice the mission at its cruise airspeed in still air
/// (legs, loiters with the turn onto the circle, the final and roll-out)
/// plus two minutes, and never less than the 400 s the paper's runs have.
pub fn time_limit(m: &Mission) -> f64 {
    let t: f64 = (0..m.len()).map(|i| leg_time(m, i)).sum();
    (2.0 * t + 120.0).max(400.0)
}

/// About when the landing leg starts (s after launch, at cruise speed):
/// the end of the metric window.
pub fn time_to_landing(m: &Mission) -> f64 {
    (0..m.len())
        .filter(|i| !matches!(m.leg(*i), Some(Leg::Land { .. })))
        .map(|i| leg_time(m, i))
        .sum()
}

/// Leg `i`'s duration at cruise speed (s).
fn leg_time(m: &Mission, i: usize) -> f64 {
    let v = m.cruise_airspeed.max(1.0);
    let start = m.leg_start(i);
    match m.leg(i) {
        Some(Leg::Takeoff { target, .. } | Leg::Waypoint { target, .. }) => {
            (target - start).norm() / v
        }
        Some(Leg::Loiter {
            center,
            radius,
            duration,
            ..
        }) => ((center - start).norm() + std::f64::consts::TAU * radius) / v + duration,
        Some(Leg::Land {
            approach,
            touchdown,
        }) => ((approach - start).norm() + (approach - touchdown).norm() + 300.0) / v,
        None => 0.0,
    }
}

/// The legs of a mission, one line each, for `hil mission show`.
pub fn describe(m: &ResolvedMission) -> Vec<String> {
    let proj = MapProjection::new(m.home.lat, m.home.lon);
    let geo = |p: Ne| {
        let (lat, lon) = proj.reproject(p);
        format!("N {:7.1} m E {:7.1} m ({lat:.7}°, {lon:.7}°)", p.n, p.e)
    };
    let amsl = |a: f64| format!("{a:.1} m above home ({:.1} m AMSL)", a + m.home.alt_amsl);
    let mut out = vec![format!(
        "home {:.7}°, {:.7}°, {:.1} m AMSL; cruise {:.1} m/s",
        m.home.lat, m.home.lon, m.home.alt_amsl, m.mission.cruise_airspeed
    )];
    for i in 0..m.mission.len() {
        let start = m.mission.leg_start(i);
        let line = match m.mission.leg(i) {
            Some(Leg::Takeoff { target, altitude }) => format!(
                "takeoff  catapult, climb out to {} at {} ({:.0} m)",
                geo(target),
                amsl(altitude),
                (target - start).norm()
            ),
            Some(Leg::Waypoint { target, altitude }) => format!(
                "waypoint {} at {} ({:.0} m)",
                geo(target),
                amsl(altitude),
                (target - start).norm()
            ),
            Some(Leg::Loiter {
                center,
                radius,
                direction,
                duration,
                altitude,
            }) => format!(
                "loiter   {} radius {radius:.0} m {}, {duration:.0} s on the circle, at {}",
                geo(center),
                if direction > 0.0 {
                    "clockwise"
                } else {
                    "counter-clockwise"
                },
                amsl(altitude)
            ),
            Some(Leg::Land {
                approach,
                touchdown,
            }) => format!(
                "land     approach from {} to touch-down at {} ({:.0} m of final)",
                geo(approach),
                geo(touchdown),
                (approach - touchdown).norm()
            ),
            None => continue,
        };
        out.push(format!("leg {i}: {line}"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `missions/paper.toml` is the paper's mission as it was in code:
    /// the same legs to the millimetre, home at PX4's SITL default.
    #[test]
    fn the_paper_mission_file_is_the_papers_mission() {
        let m = paper_mission(None).expect("paper mission");
        let legs: Vec<Leg> = (0..m.mission.len())
            .filter_map(|i| m.mission.leg(i))
            .collect();
        assert_eq!(legs.len(), 4);
        let close = |a: Ne, n: f64, e: f64| (a.n - n).abs() < 1e-3 && (a.e - e).abs() < 1e-3;
        match legs[0] {
            Leg::Takeoff { target, altitude } => {
                assert!(close(target, 250.0, 0.0) && altitude == 20.0, "{target:?}")
            }
            ref l => panic!("{l:?}"),
        }
        match legs[2] {
            Leg::Loiter {
                center,
                radius,
                direction,
                duration,
                altitude,
            } => {
                assert!(close(center, 450.0, 65.0));
                assert_eq!(
                    (radius, direction, duration, altitude),
                    (65.0, 1.0, 60.0, 20.0)
                );
            }
            ref l => panic!("{l:?}"),
        }
        match legs[3] {
            Leg::Land {
                approach,
                touchdown,
            } => assert!(close(approach, 500.0, -80.0) && close(touchdown, 100.0, -80.0)),
            ref l => panic!("{l:?}"),
        }
        assert_eq!(m.mission.cruise_airspeed, 22.0);
        let short = paper_mission(Some(5.0)).expect("short");
        assert!(
            matches!(short.mission.leg(2), Some(Leg::Loiter { duration, .. }) if duration == 5.0)
        );
    }

    #[test]
    fn geodetic_points_and_turns_resolve_about_home() {
        let text = r#"
            cruise_airspeed = 20.0
            home = { lat = 47.397742, lon = 8.545594, alt_amsl = 488.0 }
            [[legs]]
            kind = "takeoff"
            north = 200.0
            east = 0.0
            alt_amsl = 518.0
            [[legs]]
            kind = "loiter"
            lat = 47.4
            lon = 8.5456
            radius = 80.0
            direction = "counter_clockwise"
            turns = 2
            alt = 30.0
            [[legs]]
            kind = "land"
            approach = { north = 400.0, east = -100.0 }
            touchdown = { lat = 47.397742, lon = 8.5443 }
        "#;
        let f = MissionFile::parse(text, "m.toml").expect("parse");
        let m = f.resolve("m.toml", f.home).expect("resolve");
        match m.mission.leg(0) {
            Some(Leg::Takeoff { altitude, .. }) => assert!((altitude - 30.0).abs() < 1e-9),
            l => panic!("{l:?}"),
        }
        match m.mission.leg(1) {
            Some(Leg::Loiter {
                center,
                duration,
                direction,
                ..
            }) => {
                // 0.002258° of latitude north of home ≈ 251 m
                assert!((center.n - 251.08).abs() < 0.05, "{center:?}");
                assert!((duration - 2.0 * std::f64::consts::TAU * 80.0 / 20.0).abs() < 1e-9);
                assert_eq!(direction, -1.0);
            }
            l => panic!("{l:?}"),
        }
    }

    #[test]
    fn errors_name_the_file_and_the_leg() {
        let base = r#"
            cruise_airspeed = 22.0
            home = { lat = 47.0, lon = 8.0, alt_amsl = 400.0 }
            [[legs]]
            kind = "takeoff"
            north = 200.0
            east = 0.0
            lat = 47.1
            alt = 20.0
            [[legs]]
            kind = "land"
            approach = { north = 400.0, east = -100.0 }
            touchdown = { north = 0.0, east = -100.0 }
        "#;
        let f = MissionFile::parse(base, "bad.toml").expect("parse");
        let e = f
            .resolve("bad.toml", f.home)
            .expect_err("both forms")
            .to_string();
        assert!(
            e.contains("bad.toml") && e.contains("legs[0]") && e.contains("not both"),
            "{e}"
        );
        let e = MissionFile::parse(
            &base.replace("kind = \"land\"", "kind = \"lnad\""),
            "bad.toml",
        )
        .expect_err("unknown kind")
        .to_string();
        assert!(e.contains("bad.toml") && e.contains("lnad"), "{e}");
        let e = MissionFile::parse(&base.replace("alt = 20.0", "altitude = 20.0"), "bad.toml")
            .expect_err("unknown field")
            .to_string();
        assert!(e.contains("altitude"), "{e}");
        let no_landing = base.replace("kind = \"land\"", "kind = \"waypoint\"");
        assert!(MissionFile::parse(&no_landing, "bad.toml").is_err());
        // a geodetic point far from home: a typing error, or another field's home
        let far = base.replace(
            "north = 200.0\n            east = 0.0\n            lat = 47.1",
            "lat = 47.1\n            lon = 9.0",
        );
        let f = MissionFile::parse(&far, "far.toml").expect("parse");
        let e = f.resolve("far.toml", f.home).expect_err("far").to_string();
        assert!(
            e.contains("far.toml: legs[0]") && e.contains("km from home"),
            "{e}"
        );
        // values are named in words, not dumped
        let neg = base
            .replace("alt = 20.0", "alt = -20.0")
            .replace("lat = 47.1\n", "");
        let f = MissionFile::parse(&neg, "neg.toml").expect("parse");
        let e = f
            .resolve("neg.toml", f.home)
            .expect_err("negative")
            .to_string();
        assert!(
            e.contains("legs[0]") && e.contains("must be above home") && !e.contains("Ne {"),
            "{e}"
        );
    }
}
