//! Actuator faults, injectable per channel from the start or at a time, and
//! the fault-spec grammar of the command line.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::PlantError;

/// The fault-spec grammar, shown with every parse error.
pub const FAULT_GRAMMAR: &str = "fault spec grammar: CHANNEL:KIND[:VALUE][@T]
  CHANNEL  left_aileron | right_aileron | elevator | rudder | throttle
  KIND     stuck:DEG            surface frozen at DEG degrees (throttle: fraction 0..1)
           hardover:+|-         driven to its + or - deflection limit
           slew:FACTOR          slew rate multiplied by FACTOR (0 < FACTOR < 1)
           effectiveness:FACTOR aerodynamic effect multiplied by FACTOR (0..1)
           frozen_feedback      moves, but reports the position it had at onset
           dropout              no motion and no feedback
  @T       onset time in seconds (default 0)
  examples left_aileron:stuck:5   left_aileron:stuck:-8@30   elevator:effectiveness:0.5@10";

/// An actuator channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    /// Left aileron servo.
    LeftAileron,
    /// Right aileron servo.
    RightAileron,
    /// Elevator servo.
    Elevator,
    /// Rudder servo.
    Rudder,
    /// Throttle / ESC.
    Throttle,
}

impl Channel {
    /// All channels, surfaces first (index = servo index for surfaces).
    pub const ALL: [Channel; 5] = [
        Channel::LeftAileron,
        Channel::RightAileron,
        Channel::Elevator,
        Channel::Rudder,
        Channel::Throttle,
    ];

    /// The channel's name in specs and logs.
    pub fn name(self) -> &'static str {
        match self {
            Channel::LeftAileron => "left_aileron",
            Channel::RightAileron => "right_aileron",
            Channel::Elevator => "elevator",
            Channel::Rudder => "rudder",
            Channel::Throttle => "throttle",
        }
    }

    /// Index into per-channel arrays.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum FaultKind {
    /// Frozen at an angle (rad; throttle: fraction), unknown to the controller.
    Stuck {
        /// The held value.
        value: f64,
    },
    /// Driven to a deflection limit (+1 or −1).
    HardOver {
        /// Direction.
        direction: f64,
    },
    /// Slew rate multiplied by `factor`.
    SlewLoss {
        /// Remaining fraction.
        factor: f64,
    },
    /// Aerodynamic effect multiplied by `factor`.
    LossOfEffectiveness {
        /// Remaining fraction.
        factor: f64,
    },
    /// Feedback frozen at the onset value; the surface still moves.
    FrozenFeedback,
    /// No motion, no feedback.
    Dropout,
}

/// A fault on a channel with its onset time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// Affected channel.
    pub channel: Channel,
    /// Kind.
    pub kind: FaultKind,
    /// Onset (s of sim time).
    pub at: f64,
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let ch = self.channel.name();
        match self.kind {
            FaultKind::Stuck { value } if self.channel == Channel::Throttle => {
                write!(f, "{ch}:stuck:{value}")?
            }
            FaultKind::Stuck { value } => write!(f, "{ch}:stuck:{}", fmt_num(value.to_degrees()))?,
            FaultKind::HardOver { direction } => write!(
                f,
                "{ch}:hardover:{}",
                if direction > 0.0 { "+" } else { "-" }
            )?,
            FaultKind::SlewLoss { factor } => write!(f, "{ch}:slew:{factor}")?,
            FaultKind::LossOfEffectiveness { factor } => write!(f, "{ch}:effectiveness:{factor}")?,
            FaultKind::FrozenFeedback => write!(f, "{ch}:frozen_feedback")?,
            FaultKind::Dropout => write!(f, "{ch}:dropout")?,
        }
        if self.at > 0.0 {
            write!(f, "@{}", fmt_num(self.at))?;
        }
        Ok(())
    }
}

fn fmt_num(v: f64) -> String {
    let r = (v * 1e6).round() / 1e6;
    format!("{r}")
}

/// `BODY@T` → (BODY, T); no `@`: onset at 0. The onset must be a finite,
/// non-negative number of seconds.
fn split_onset(spec: &str) -> Result<(&str, f64), String> {
    match spec.split_once('@') {
        Some((b, t)) => {
            let t: f64 = t
                .trim()
                .parse()
                .map_err(|_| format!("onset time `{t}` is not a number"))?;
            if !t.is_finite() {
                return Err("onset time must be a finite number of seconds".into());
            }
            if t < 0.0 {
                return Err("onset time must be ≥ 0".into());
            }
            Ok((b, t))
        }
        None => Ok((spec, 0.0)),
    }
}

/// The channel a fault spec names.
fn channel_named(name: &str) -> Option<Channel> {
    Some(match name {
        "left_aileron" => Channel::LeftAileron,
        "right_aileron" => Channel::RightAileron,
        "elevator" => Channel::Elevator,
        "rudder" => Channel::Rudder,
        "throttle" => Channel::Throttle,
        _ => return None,
    })
}

impl FromStr for Fault {
    type Err = PlantError;

    fn from_str(spec: &str) -> Result<Self, PlantError> {
        let bad = |reason: &str| PlantError::FaultSpec {
            spec: spec.to_string(),
            reason: reason.to_string(),
        };
        let (body, at) = split_onset(spec).map_err(|r| bad(&r))?;
        let parts: Vec<&str> = body.trim().split(':').collect();
        let channel = match parts.first().copied() {
            Some(name) => {
                channel_named(name).ok_or_else(|| bad(&format!("unknown channel `{name}`")))?
            }
            None => return Err(bad("empty spec")),
        };
        let value = |i: usize, what: &str| -> Result<f64, PlantError> {
            let s = parts
                .get(i)
                .ok_or_else(|| bad(&format!("missing {what}")))?;
            let v: f64 = s
                .parse()
                .map_err(|_| bad(&format!("{what} `{s}` is not a number")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(&format!("{what} must be finite")))
            }
        };
        let expect_len = |n: usize| -> Result<(), PlantError> {
            if parts.len() == n {
                Ok(())
            } else {
                Err(bad(&format!(
                    "expected {} fields separated by `:`, got {}",
                    n,
                    parts.len()
                )))
            }
        };
        let kind = match parts.get(1).copied() {
            Some("stuck") => {
                expect_len(3)?;
                let v = value(2, "angle")?;
                if channel == Channel::Throttle {
                    if !(0.0..=1.0).contains(&v) {
                        return Err(bad("a stuck throttle takes a fraction 0..1"));
                    }
                    FaultKind::Stuck { value: v }
                } else {
                    if v.abs() > 90.0 {
                        return Err(bad("stuck angle must be within ±90 degrees"));
                    }
                    FaultKind::Stuck {
                        value: v.to_radians(),
                    }
                }
            }
            Some("hardover") => {
                expect_len(3)?;
                let direction = match parts[2] {
                    "+" => 1.0,
                    "-" => -1.0,
                    other => {
                        return Err(bad(&format!("hardover direction `{other}` must be + or -")));
                    }
                };
                FaultKind::HardOver { direction }
            }
            Some("slew") => {
                expect_len(3)?;
                let f = value(2, "factor")?;
                if !(f > 0.0 && f < 1.0) {
                    return Err(bad("slew factor must be in (0, 1)"));
                }
                FaultKind::SlewLoss { factor: f }
            }
            Some("effectiveness") => {
                expect_len(3)?;
                let f = value(2, "factor")?;
                if !(0.0..=1.0).contains(&f) {
                    return Err(bad("effectiveness factor must be in [0, 1]"));
                }
                FaultKind::LossOfEffectiveness { factor: f }
            }
            Some("frozen_feedback") => {
                expect_len(2)?;
                FaultKind::FrozenFeedback
            }
            Some("dropout") => {
                expect_len(2)?;
                FaultKind::Dropout
            }
            Some(other) => return Err(bad(&format!("unknown fault kind `{other}`"))),
            None => return Err(bad("missing fault kind")),
        };
        if channel == Channel::Throttle
            && matches!(kind, FaultKind::FrozenFeedback | FaultKind::HardOver { .. })
        {
            return Err(bad(
                "throttle supports stuck, slew, effectiveness and dropout",
            ));
        }
        Ok(Fault { channel, kind, at })
    }
}

/// The set of faults active at one instant, one bit per channel and kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ActiveFaults {
    /// Bit `channel·8 + kind`, kinds in declaration order of [`FaultKind`].
    pub bits: u64,
}

impl ActiveFaults {
    /// Marks `f` active.
    pub fn insert(&mut self, f: &Fault) {
        self.bits |= 1 << (f.channel.index() * 8 + kind_index(&f.kind));
    }
    /// True when no fault is active.
    pub fn is_empty(&self) -> bool {
        self.bits == 0
    }
    /// Whether any fault is active on `c`.
    pub fn on_channel(&self, c: Channel) -> bool {
        (self.bits >> (c.index() * 8)) & 0xFF != 0
    }
}

fn kind_index(k: &FaultKind) -> usize {
    match k {
        FaultKind::Stuck { .. } => 0,
        FaultKind::HardOver { .. } => 1,
        FaultKind::SlewLoss { .. } => 2,
        FaultKind::LossOfEffectiveness { .. } => 3,
        FaultKind::FrozenFeedback => 4,
        FaultKind::Dropout => 5,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_examples_and_round_trips() {
        let f: Fault = "left_aileron:stuck:5".parse().expect("valid");
        assert_eq!(f.channel, Channel::LeftAileron);
        assert!(
            matches!(f.kind, FaultKind::Stuck { value } if (value - 5f64.to_radians()).abs() < 1e-12)
        );
        assert_eq!(f.at, 0.0);
        for s in [
            "left_aileron:stuck:-8@30",
            "elevator:effectiveness:0.5@10",
            "rudder:hardover:+",
            "right_aileron:dropout@2.5",
            "elevator:frozen_feedback",
            "elevator:slew:0.25",
            "throttle:stuck:0.3",
        ] {
            let f: Fault = s.parse().unwrap_or_else(|e| panic!("{s}: {e}"));
            assert_eq!(f.to_string(), s);
        }
    }

    #[test]
    fn malformed_specs_show_the_grammar() {
        for s in [
            "",
            "wing:stuck:5",
            "left_aileron",
            "left_aileron:stuck",
            "left_aileron:stuck:abc",
            "left_aileron:stuck:5@x",
            "left_aileron:stuck:5:6",
            "elevator:slew:2",
            "rudder:hardover:up",
            "left_aileron:melted",
            "left_aileron:stuck:nan",
            "throttle:frozen_feedback",
        ] {
            let e = s.parse::<Fault>().expect_err(s).to_string();
            assert!(e.contains("CHANNEL:KIND[:VALUE][@T]"), "{s}: {e}");
        }
    }

    #[test]
    fn onset_times_must_be_finite_and_not_negative() {
        let inf = "rudder:dropout@inf"
            .parse::<Fault>()
            .expect_err("inf")
            .to_string();
        assert!(inf.contains("finite"), "{inf}");
        let neg = "rudder:dropout@-1"
            .parse::<Fault>()
            .expect_err("neg")
            .to_string();
        assert!(neg.contains("≥ 0"), "{neg}");
    }

    #[test]
    fn active_set_tracks_channels() {
        let mut a = ActiveFaults::default();
        assert!(a.is_empty());
        a.insert(&"left_aileron:stuck:5".parse().expect("valid"));
        assert!(a.on_channel(Channel::LeftAileron) && !a.on_channel(Channel::RightAileron));
    }
}
