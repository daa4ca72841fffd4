//! One node's codec, whichever protocol the profile puts on the wire: the
//! DBC codec ([`crate::bus::codec`]) or DroneCAN ([`super::dronecan_link`]).
//! Both turn frames into the same logical channel values, so the control
//! path and the plant node do not know which protocol they speak.

use dbc::Channel;

use crate::bus::codec::{BusCodec, ChannelValues, RxOutcome, RxStats, rx_budget};
use crate::bus::port::{CanPort, RxFrame};
use crate::node::dronecan_link::{DroneCanLink, Role};
use crate::profile::{Bus, Profile};

/// A node's codec, built once per node (the DBC codec inline: it is on
/// every frame's path).
#[allow(clippy::large_enum_variant)]
pub enum Link {
    /// DBC frames.
    Dbc(BusCodec),
    /// DroneCAN transfers.
    DroneCan(Box<DroneCanLink>),
}

impl Link {
    /// The codec of `role` for `profile`; a DBC node decodes the messages
    /// that carry a channel for which `listens` holds.
    pub fn new(profile: &Profile, role: Role, listens: impl Fn(Channel) -> bool) -> Self {
        match &profile.bus {
            Bus::Dbc(d) => Self::Dbc(BusCodec::new(d.db.clone(), &d.map, listens)),
            Bus::DroneCan(s) => {
                Self::DroneCan(Box::new(DroneCanLink::new(role, *s, profile.home.alt_amsl)))
            }
        }
    }

    /// Decodes one frame into `out`.
    pub fn receive(&mut self, rx: &RxFrame, out: &mut ChannelValues) -> RxOutcome {
        match self {
            Self::Dbc(c) => c.receive(rx, out),
            Self::DroneCan(l) => l.receive(rx, out),
        }
    }

    /// What was received, accepted and rejected so far.
    pub fn stats(&self) -> &RxStats {
        match self {
            Self::Dbc(c) => c.stats(),
            Self::DroneCan(l) => l.stats(),
        }
    }

    /// Frames per second this node expects to receive.
    pub fn expected_rx_rate(&self) -> f64 {
        match self {
            Self::Dbc(c) => c.expected_rx_rate(),
            Self::DroneCan(l) => l.expected_rx_rate(),
        }
    }

    /// Receives what `port` holds into `rx`, at most one cycle's budget of
    /// frames for a cycle of `period` seconds (a flood is left to the next
    /// cycle, and counted), handing each frame and what became of it to
    /// `each` with the codec (to decode a message this node does not listen
    /// to, if it wants) and the channel values as that frame left them.
    /// Returns whether any frame was accepted.
    pub fn drain(
        &mut self,
        port: &mut impl CanPort,
        rx: &mut ChannelValues,
        period: f64,
        mut each: impl FnMut(&mut Self, RxOutcome, &RxFrame, &ChannelValues),
    ) -> bool {
        let budget = rx_budget(self.expected_rx_rate(), period);
        let mut accepted = false;
        for n in 0.. {
            if n == budget {
                self.note_budget_exhausted();
                break;
            }
            let Some(f) = port.recv() else { break };
            let outcome = self.receive(&f, rx);
            accepted |= matches!(outcome, RxOutcome::Accepted(_));
            each(self, outcome, &f, rx);
        }
        accepted
    }

    /// Counts a receive cycle that hit its frame budget.
    pub fn note_budget_exhausted(&mut self) {
        match self {
            Self::Dbc(c) => c.note_budget_exhausted(),
            Self::DroneCan(l) => l.note_budget_exhausted(),
        }
    }

    /// The DroneCAN link, if that is the protocol.
    pub fn dronecan(&self) -> Option<&DroneCanLink> {
        match self {
            Self::DroneCan(l) => Some(l),
            Self::Dbc(_) => None,
        }
    }
}
