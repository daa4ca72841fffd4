//! `[hil]`: which of the airframe's devices are real hardware on a HIL
//! bench. A hardware servo moves on its own: the plant stops emulating it
//! and flies on its measured position. A hardware ESC is held at
//! `esc_bench_throttle` by the gateway (0 unless the user raises it: the
//! propeller is off on a bench), while the simulation flies on the
//! throttle the autopilot asked for, sent in `GW_SETPOINTS`.

use serde::{Deserialize, Serialize};

use dbc::Surface;

/// `[hil]` as written.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HilSpec {
    /// The devices that are hardware: surface names (`left_aileron`,
    /// `right_aileron`, `elevator`, `rudder`) and `esc`, or `all`.
    #[serde(default)]
    pub hardware: Vec<String>,
    /// The highest throttle (0..1) the gateway sends a hardware ESC.
    #[serde(default)]
    pub esc_bench_throttle: f64,
}

/// The hardware devices, resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Hardware {
    /// Hardware surfaces (bit = bus order).
    pub surfaces: u8,
    /// The ESC is hardware.
    pub esc: bool,
}

/// The device names `[hil] hardware` and `--hardware` accept.
pub const DEVICE_NAMES: &str =
    "left_aileron, right_aileron, elevator, rudder, esc, or all (none for no hardware)";

impl Hardware {
    /// Nothing is hardware: the plant emulates every node.
    pub const NONE: Hardware = Hardware {
        surfaces: 0,
        esc: false,
    };
    /// Every servo and the ESC.
    pub const ALL: Hardware = Hardware {
        surfaces: 0b1111,
        esc: true,
    };

    /// From device names (`all`, `none`, or surface names and `esc`);
    /// an unknown name is an error that lists the accepted ones.
    pub fn from_names<S: AsRef<str>>(names: &[S]) -> Result<Self, String> {
        let mut h = Hardware::NONE;
        for n in names {
            let n = n.as_ref().trim();
            match n {
                "all" => h = Hardware::ALL,
                "none" => {}
                "esc" => h.esc = true,
                _ => match Surface::from_name(n) {
                    Some(s) => h.surfaces |= 1 << s.index(),
                    None => {
                        return Err(format!("unknown device `{n}`: expected {DEVICE_NAMES}"));
                    }
                },
            }
        }
        Ok(h)
    }

    /// From a comma-separated list (`--hardware left_aileron,esc`).
    pub fn parse(list: &str) -> Result<Self, String> {
        if list.trim().is_empty() {
            return Err(format!("an empty device list: expected {DEVICE_NAMES}"));
        }
        Self::from_names(&list.split(',').collect::<Vec<_>>())
    }

    /// Whether surface `s` is hardware.
    pub fn surface(&self, s: Surface) -> bool {
        self.surfaces & (1 << s.index()) != 0
    }

    /// Whether anything is hardware (a HIL session).
    pub fn any(&self) -> bool {
        self.surfaces != 0 || self.esc
    }

    /// The devices in words (`left_aileron, esc`, or `none`).
    pub fn describe(&self) -> String {
        let mut v: Vec<&str> = Surface::ALL
            .into_iter()
            .filter(|s| self.surface(*s))
            .map(Surface::name)
            .collect();
        if self.esc {
            v.push("esc");
        }
        if v.is_empty() {
            "none".into()
        } else {
            v.join(", ")
        }
    }
}

impl std::str::FromStr for Hardware {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::parse(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_lists_resolve_and_unknown_names_are_refused() {
        assert_eq!(Hardware::parse("all"), Ok(Hardware::ALL));
        assert_eq!(Hardware::parse("none"), Ok(Hardware::NONE));
        let h = Hardware::parse("left_aileron, esc").expect("valid");
        assert_eq!(h.surfaces, 0b0001);
        assert!(h.esc && h.any());
        assert!(h.surface(Surface::LeftAileron) && !h.surface(Surface::Rudder));
        assert_eq!(h.describe(), "left_aileron, esc");
        assert_eq!(Hardware::NONE.describe(), "none");
        let e = Hardware::parse("left_aileron,flap").expect_err("flap");
        assert!(e.contains("`flap`") && e.contains("esc"), "{e}");
        assert!(Hardware::parse(" ").is_err());
    }
}
