//! The control surfaces of the bench airframe and their bus channels: the
//! one per-surface vocabulary every layer uses instead of its own table.

use crate::busmap::Channel;

/// A control surface, in bus order (the order of every per-surface array).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Surface {
    /// Left aileron.
    LeftAileron,
    /// Right aileron.
    RightAileron,
    /// Elevator.
    Elevator,
    /// Rudder.
    Rudder,
}

/// Number of surfaces.
pub const SURFACES: usize = 4;

impl Surface {
    /// Every surface, in bus order.
    pub const ALL: [Surface; SURFACES] = [
        Surface::LeftAileron,
        Surface::RightAileron,
        Surface::Elevator,
        Surface::Rudder,
    ];

    /// Its index in per-surface arrays (bus order).
    pub fn index(self) -> usize {
        self as usize
    }

    /// Its name in logs, telemetry and reports, e.g. `left_aileron`.
    pub fn name(self) -> &'static str {
        match self {
            Surface::LeftAileron => "left_aileron",
            Surface::RightAileron => "right_aileron",
            Surface::Elevator => "elevator",
            Surface::Rudder => "rudder",
        }
    }

    /// The surface with this name.
    pub fn from_name(name: &str) -> Option<Surface> {
        Surface::ALL.into_iter().find(|s| s.name() == name)
    }

    /// The channels of this surface: command, then the servo's feedback of
    /// position, current, temperature and status.
    fn channels(self) -> [Channel; 5] {
        use Channel::*;
        match self {
            Surface::LeftAileron => [
                CmdLeftAileron,
                FbLeftAileronPos,
                FbLeftAileronCurrent,
                FbLeftAileronTemp,
                FbLeftAileronStatus,
            ],
            Surface::RightAileron => [
                CmdRightAileron,
                FbRightAileronPos,
                FbRightAileronCurrent,
                FbRightAileronTemp,
                FbRightAileronStatus,
            ],
            Surface::Elevator => [
                CmdElevator,
                FbElevatorPos,
                FbElevatorCurrent,
                FbElevatorTemp,
                FbElevatorStatus,
            ],
            Surface::Rudder => [
                CmdRudder,
                FbRudderPos,
                FbRudderCurrent,
                FbRudderTemp,
                FbRudderStatus,
            ],
        }
    }

    /// The commanded deflection (rad).
    pub fn command(self) -> Channel {
        self.channels()[0]
    }

    /// The servo's measured position (rad).
    pub fn position(self) -> Channel {
        self.channels()[1]
    }

    /// The servo's current (A).
    pub fn current(self) -> Channel {
        self.channels()[2]
    }

    /// The servo's temperature (°C).
    pub fn temperature(self) -> Channel {
        self.channels()[3]
    }

    /// The servo's status word.
    pub fn status(self) -> Channel {
        self.channels()[4]
    }

    /// The surface whose servo reports on feedback channel `c`.
    pub fn of_feedback(c: Channel) -> Option<Surface> {
        Surface::ALL
            .into_iter()
            .find(|s| s.channels()[1..].contains(&c))
    }

    /// The surface that command channel `c` moves.
    pub fn of_command(c: Channel) -> Option<Surface> {
        Surface::ALL.into_iter().find(|s| s.command() == c)
    }
}

impl std::fmt::Display for Surface {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_surface_owns_its_channels_and_no_other() {
        for s in Surface::ALL {
            assert_eq!(Surface::ALL[s.index()], s);
            assert_eq!(Surface::from_name(s.name()), Some(s));
            assert_eq!(Surface::of_command(s.command()), Some(s));
            for c in [s.position(), s.current(), s.temperature(), s.status()] {
                assert_eq!(Surface::of_feedback(c), Some(s), "{c:?}");
                assert!(c.name().contains(s.name()), "{c:?} of {s}");
            }
        }
        assert_eq!(Surface::of_feedback(Channel::GyroP), None);
        assert_eq!(Surface::of_command(Channel::CmdThrottle), None);
    }
}
