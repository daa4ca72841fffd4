//! The CAN transport both nodes talk through: [`CanPort`], implemented by
//! the in-memory bus ([`super::mem_bus`]), the SocketCAN port
//! ([`super::socketcan`]) and the logging tee ([`super::tee`]).

use dbc::Frame;

/// A received frame with its receive time (s, on the node's clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RxFrame {
    /// The frame.
    pub frame: Frame,
    /// Receive timestamp (s, on the node's clock).
    pub time: f64,
}

/// The kernel's receive timestamp of the last frame a SocketCAN port read
/// (SO_TIMESTAMPNS, wall clock, s); NaN where the transport has none.
pub type KernelStamp = f64;

/// What a transport counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct TransportStats {
    /// Frames sent.
    pub sent: u64,
    /// Frames received.
    pub received: u64,
    /// Frames dropped because a queue was full.
    pub dropped: u64,
}

/// One node's port on a CAN bus.
pub trait CanPort {
    /// Queues a frame for transmission; never blocks. A full transmit
    /// queue drops (and counts) rather than waits. `time` (s, on the
    /// sender's clock) stamps the frame where the transport itself has no
    /// clock: the in-memory bus and the logging tee.
    fn send(&mut self, f: &Frame, time: f64);
    /// The next received frame, if any; never blocks.
    fn recv(&mut self) -> Option<RxFrame>;
    /// Frames sent, received and dropped by this port so far.
    fn stats(&self) -> TransportStats;
}
