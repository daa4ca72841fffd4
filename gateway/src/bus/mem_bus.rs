//! The in-memory bus of the lockstep runner: two ends (gateway, plant),
//! or three on a HIL bench (the servo nodes too), bounded queues, no local
//! loopback: every frame reaches every other end. Frames still go through
//! the DBC codec, so quantisation and rates are those of the bench.

use std::collections::VecDeque;

use dbc::Frame;

use super::port::{CanPort, RxFrame, TransportStats};

/// A bounded, allocation-free-after-construction queue of frames.
#[derive(Debug, Clone)]
struct Queue {
    q: VecDeque<RxFrame>,
    cap: usize,
}

impl Queue {
    fn new(cap: usize) -> Self {
        Self {
            q: VecDeque::with_capacity(cap),
            cap,
        }
    }
    /// Pushes; drops the oldest when full. Returns whether it dropped.
    fn push(&mut self, f: RxFrame) -> bool {
        let dropped = if self.q.len() >= self.cap {
            self.q.pop_front();
            true
        } else {
            false
        };
        self.q.push_back(f);
        dropped
    }
}

/// An in-memory bus between nodes A and B, and C where there is one
/// (each receives what the others send, as on a real bus without local
/// loopback).
#[derive(Debug, Clone)]
pub struct MemBus {
    /// The receive queue of each end.
    queues: [Queue; 3],
    /// How many ends there are (2 or 3).
    ends: usize,
    stats: [TransportStats; 3],
    capture: Option<Vec<RxFrame>>,
}

/// Which end of a [`MemBus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// Node A (the gateway).
    A,
    /// Node B (the plant).
    B,
    /// Node C (a HIL bench's servo nodes), on a bus made with
    /// [`MemBus::with_third_end`].
    C,
}

impl MemBus {
    /// A bus whose receive queues hold `cap` frames each.
    pub fn new(cap: usize) -> Self {
        Self {
            queues: [Queue::new(cap), Queue::new(cap), Queue::new(0)],
            ends: 2,
            stats: [TransportStats::default(); 3],
            capture: None,
        }
    }

    /// A bus with a third end, C, whose queue holds `cap` frames too.
    pub fn with_third_end(cap: usize) -> Self {
        let mut b = Self::new(cap);
        b.queues[2] = Queue::new(cap);
        b.ends = 3;
        b
    }

    /// Records every frame sent on the bus (for a candump log). Not for
    /// the real-time path: the record grows.
    pub fn capture(&mut self, on: bool) {
        self.capture = if on { Some(Vec::new()) } else { None };
    }

    /// Forgets the recorded frames (keeps the buffer).
    pub fn clear_captured(&mut self) {
        if let Some(c) = self.capture.as_mut() {
            c.clear();
        }
    }

    /// The recorded frames, in send order.
    pub fn captured(&self) -> &[RxFrame] {
        self.capture.as_deref().unwrap_or(&[])
    }

    /// The port of one end.
    pub fn port(&mut self, end: End) -> MemPort<'_> {
        MemPort { bus: self, end }
    }

    /// Counters of one end.
    pub fn stats(&self, end: End) -> TransportStats {
        self.stats[end as usize]
    }
}

/// A borrowed port of a [`MemBus`].
pub struct MemPort<'a> {
    bus: &'a mut MemBus,
    end: End,
}

impl CanPort for MemPort<'_> {
    fn send(&mut self, f: &Frame, time: f64) {
        let rx = RxFrame { frame: *f, time };
        if let Some(c) = self.bus.capture.as_mut() {
            c.push(rx);
        }
        let me = self.end as usize;
        for other in (0..self.bus.ends).filter(|e| *e != me) {
            if self.bus.queues[other].push(rx) {
                self.bus.stats[other].dropped += 1;
            }
        }
        self.bus.stats[me].sent += 1;
    }

    fn recv(&mut self) -> Option<RxFrame> {
        let f = self.bus.queues[self.end as usize].q.pop_front();
        if f.is_some() {
            self.bus.stats[self.end as usize].received += 1;
        }
        f
    }

    fn stats(&self) -> TransportStats {
        self.bus.stats[self.end as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_cross_and_a_full_queue_drops_the_oldest() {
        let mut bus = MemBus::new(2);
        for i in 0..3u8 {
            bus.port(End::A).send(&Frame::new(0x100, false, &[i]), 0.0);
        }
        let mut b = bus.port(End::B);
        assert_eq!(b.recv().map(|r| r.frame.data[0]), Some(1));
        assert_eq!(b.recv().map(|r| r.frame.data[0]), Some(2));
        assert!(b.recv().is_none());
        assert_eq!(bus.stats(End::B).dropped, 1);
        assert!(bus.port(End::A).recv().is_none(), "no local loopback");
    }

    #[test]
    fn a_third_end_hears_both_and_is_heard_by_both() {
        let mut bus = MemBus::with_third_end(8);
        bus.port(End::A).send(&Frame::new(0x100, false, &[1]), 0.0);
        bus.port(End::C).send(&Frame::new(0x120, false, &[2]), 0.0);
        let got = |bus: &mut MemBus, e| {
            let mut p = bus.port(e);
            std::iter::from_fn(|| p.recv().map(|r| r.frame.data[0])).collect::<Vec<_>>()
        };
        assert_eq!(got(&mut bus, End::B), [1, 2]);
        assert_eq!(got(&mut bus, End::C), [1]);
        assert_eq!(got(&mut bus, End::A), [2]);
    }
}
