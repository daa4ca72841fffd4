//! A port that copies every frame it receives or sends into a bounded
//! lock-free queue for a logger thread (never blocks; drops and counts
//! when the queue is full), so the real-time loop can be logged whole.

use super::port::{CanPort, RxFrame, TransportStats};
use crate::rt::record_queue::RecordSink;

/// A [`CanPort`] wrapper that tees its traffic into a record queue.
pub struct TeePort<P> {
    inner: P,
    tee: RecordSink<RxFrame>,
}

impl<P: CanPort> TeePort<P> {
    /// Wraps `inner`; its frames go to `tee`.
    pub fn new(inner: P, tee: RecordSink<RxFrame>) -> Self {
        Self { inner, tee }
    }

    /// The wrapped port.
    pub fn inner(&self) -> &P {
        &self.inner
    }

    /// Frames not copied because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.tee.dropped()
    }
}

impl<P: CanPort> CanPort for TeePort<P> {
    fn send(&mut self, f: &dbc::Frame, time: f64) {
        self.inner.send(f, time);
        self.tee.push(RxFrame { frame: *f, time });
    }

    fn recv(&mut self) -> Option<RxFrame> {
        let f = self.inner.recv()?;
        self.tee.push(f);
        Some(f)
    }

    fn stats(&self) -> TransportStats {
        self.inner.stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::mem_bus::{End, MemBus};
    use crate::rt::record_queue::record_queue;

    #[test]
    fn every_frame_sent_and_received_is_copied() {
        let mut bus = MemBus::new(8);
        let (sink, mut log) = record_queue(8);
        bus.port(End::B)
            .send(&dbc::Frame::new(0x10, false, &[1]), 0.5);
        {
            let mut tee = TeePort::new(bus.port(End::A), sink);
            tee.send(&dbc::Frame::new(0x20, false, &[2]), 1.0);
            assert_eq!(tee.recv().map(|f| f.frame.id), Some(0x10));
            assert_eq!(tee.dropped(), 0);
        }
        let ids: Vec<u32> = std::iter::from_fn(|| log.pop().ok())
            .map(|f| f.frame.id)
            .collect();
        assert_eq!(ids, [0x20, 0x10]);
    }
}
