//! Logical channels ↔ CAN frames through the DBC and the bus map, with
//! E2E protection. Both the plant node and the gateway's control path use
//! it; tables are built once, coding a frame allocates nothing.

use dbc::busmap::Route;
use dbc::e2e::{E2eChecker, E2eCounts, next_counter};
use dbc::{BusMap, Channel, Crc8Variant, Database, Frame};

use crate::bus::port::RxFrame;

/// Number of logical channels.
pub const N_CHANNELS: usize = Channel::ALL.len();

/// The latest value of every channel (SI units) and when it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelValues {
    /// Values, indexed by `Channel as usize`.
    pub v: [f64; N_CHANNELS],
    /// Receive time of each value (s); −∞ before the first.
    pub t: [f64; N_CHANNELS],
}

impl Default for ChannelValues {
    fn default() -> Self {
        Self {
            v: [0.0; N_CHANNELS],
            t: [f64::NEG_INFINITY; N_CHANNELS],
        }
    }
}

impl ChannelValues {
    /// Value of a channel.
    #[inline]
    pub fn get(&self, c: Channel) -> f64 {
        self.v[c as usize]
    }
    /// Sets a channel (time-stamped).
    #[inline]
    pub fn set(&mut self, c: Channel, v: f64, t: f64) {
        self.v[c as usize] = v;
        self.t[c as usize] = t;
    }
    /// When the channel last arrived.
    #[inline]
    pub fn time(&self, c: Channel) -> f64 {
        self.t[c as usize]
    }
}

/// Receive-side counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct RxStats {
    /// Frames read from the port, whatever became of them.
    pub frames: u64,
    /// Frames accepted into the channel values.
    pub accepted: u64,
    /// Frames with an ID the database does not know.
    pub unknown_id: u64,
    /// Frames whose length does not match the DLC.
    pub wrong_length: u64,
    /// Frames of a message this node does not listen to.
    pub ignored: u64,
    /// E2E verdicts, summed over messages.
    pub e2e: E2eCounts,
    /// Receive cycles that stopped at their frame budget with frames still
    /// waiting (a flood): those frames are left to the next cycle or to the
    /// kernel's queue.
    pub budget_exhausted: u64,
}

/// How many frames one receive cycle of `period` seconds drains at most:
/// 32 × the frames the DBC's cycle times put into a period, and at least
/// 256 (at 250 Hz: 64 000 frames/s, eight times what a 1 Mbit/s bus can
/// carry). It bounds the cycle's compute time under a flood.
pub fn rx_budget(expected_rate: f64, period: f64) -> usize {
    let per_cycle = (expected_rate * period).max(0.0);
    ((per_cycle * 32.0).ceil() as usize).max(256)
}

/// What happened to one received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RxOutcome {
    /// Decoded into the channel values (message index).
    Accepted(usize),
    /// Known message, not routed to this node (message index).
    Ignored(usize),
    /// An ID the database does not know.
    UnknownId,
    /// A length other than the message's DLC (rejected before decoding).
    WrongLength,
    /// Rejected by the E2E checker (DBC), or its transfer dropped for a
    /// bad CRC, toggle bit, start frame or repeated transfer ID (DroneCAN).
    E2eRejected,
    /// A frame of a DroneCAN transfer that is not complete yet.
    Partial,
}

#[derive(Debug, Clone)]
struct MessageRoutes {
    routes: Vec<(usize, Channel, Route)>,
    scratch: Vec<f64>,
    checker: E2eChecker,
    tx_counter: u8,
}

/// The channel ↔ frame codec of one node.
#[derive(Debug, Clone)]
pub struct BusCodec {
    db: Database,
    msgs: Vec<MessageRoutes>,
    listen: Vec<bool>,
    stats: RxStats,
    variant: Crc8Variant,
    expected_rate: f64,
}

impl BusCodec {
    /// Builds the tables. `listens` decides which messages this node
    /// decodes (by the channels they carry).
    pub fn new(db: Database, map: &BusMap, listens: impl Fn(Channel) -> bool) -> Self {
        let mut msgs: Vec<MessageRoutes> = db
            .messages
            .iter()
            .map(|m| MessageRoutes {
                routes: Vec::new(),
                scratch: vec![0.0; m.signals.len()],
                checker: E2eChecker::new(3),
                tx_counter: 0,
            })
            .collect();
        for (ch, r) in map.routes() {
            if let Some(m) = msgs.get_mut(r.message) {
                m.routes.push((r.signal, ch, *r));
            }
        }
        let listen: Vec<bool> = msgs
            .iter()
            .map(|m| m.routes.iter().any(|(_, c, _)| listens(*c)))
            .collect();
        let expected_rate = db
            .messages
            .iter()
            .zip(&listen)
            .filter(|(_, l)| **l)
            .map(|(m, _)| m.cycle_ms.filter(|c| *c > 0.0).map_or(10.0, |c| 1000.0 / c))
            .sum();
        Self {
            db,
            msgs,
            listen,
            stats: RxStats::default(),
            variant: Crc8Variant::SaeJ1850,
            expected_rate,
        }
    }

    /// The DBC the codec was built from.
    pub fn database(&self) -> &Database {
        &self.db
    }

    /// What was received, accepted and rejected so far.
    pub fn stats(&self) -> &RxStats {
        &self.stats
    }

    /// Indices of the messages that carry any channel for which `pred` holds.
    pub fn messages_with(&self, pred: impl Fn(Channel) -> bool) -> Vec<usize> {
        (0..self.msgs.len())
            .filter(|&i| self.msgs[i].routes.iter().any(|(_, c, _)| pred(*c)))
            .collect()
    }

    /// Frames per second this codec expects to receive: the sum of the
    /// DBC cycle rates of the messages it listens to (a message without a
    /// cycle time counts as 10 Hz).
    pub fn expected_rx_rate(&self) -> f64 {
        self.expected_rate
    }

    /// Counts a receive cycle that hit its frame budget.
    pub fn note_budget_exhausted(&mut self) {
        self.stats.budget_exhausted += 1;
    }

    /// Decodes one frame into `out` (E2E-checked).
    pub fn receive(&mut self, rx: &RxFrame, out: &mut ChannelValues) -> RxOutcome {
        self.stats.frames += 1;
        let f = &rx.frame;
        let Some(i) = self.db.index_of_id(f.id, f.extended) else {
            self.stats.unknown_id += 1;
            return RxOutcome::UnknownId;
        };
        if !self.listen[i] {
            self.stats.ignored += 1;
            return RxOutcome::Ignored(i);
        }
        let m = &self.db.messages[i];
        let mr = &mut self.msgs[i];
        // Cheap rejections first (length, then counter and CRC): a flood of
        // bad frames never pays for decoding their signals.
        if f.payload().len() != m.dlc {
            self.stats.wrong_length += 1;
            return RxOutcome::WrongLength;
        }
        if let Some((counter, crc_ok)) = m.e2e_fields(f.payload(), self.variant) {
            let before = *mr.checker.counts();
            let status = mr.checker.check(counter, crc_ok);
            let after = *mr.checker.counts();
            let e = &mut self.stats.e2e;
            e.ok += after.ok - before.ok;
            e.repeated += after.repeated - before.repeated;
            e.ok_some_lost += after.ok_some_lost - before.ok_some_lost;
            e.lost_frames += after.lost_frames - before.lost_frames;
            e.wrong_sequence += after.wrong_sequence - before.wrong_sequence;
            e.crc_error += after.crc_error - before.crc_error;
            if !status.accepted() {
                return RxOutcome::E2eRejected;
            }
        }
        if m.decode(f.payload(), &mut mr.scratch).is_err() {
            self.stats.wrong_length += 1;
            return RxOutcome::WrongLength;
        }
        for (sig, ch, route) in &mr.routes {
            let v = mr.scratch[*sig];
            if v.is_finite() {
                out.set(*ch, route.to_si(v), rx.time);
            }
        }
        self.stats.accepted += 1;
        RxOutcome::Accepted(i)
    }

    /// Encodes message `i` from `values` (SI), advancing its alive counter.
    /// Unrouted signals are 0. Returns `None` for an unknown index or a
    /// non-finite value (which is not sent).
    pub fn encode(&mut self, i: usize, values: &ChannelValues) -> Option<Frame> {
        let m = self.db.messages.get(i)?;
        let mr = self.msgs.get_mut(i)?;
        mr.scratch.iter_mut().for_each(|x| *x = 0.0);
        for (sig, ch, route) in &mr.routes {
            mr.scratch[*sig] = route.from_si(values.get(*ch));
        }
        let counter = mr.tx_counter;
        mr.tx_counter = next_counter(counter);
        m.encode(&mr.scratch, counter, self.variant)
            .ok()
            .map(|(f, _)| f)
    }

    /// Encodes message `i` from raw physical signal values (for messages
    /// outside the bus map, such as the status frames), advancing its
    /// alive counter.
    pub fn encode_values(&mut self, i: usize, values: &[f64]) -> Option<Frame> {
        let m = self.db.messages.get(i)?;
        let mr = self.msgs.get_mut(i)?;
        let counter = mr.tx_counter;
        mr.tx_counter = next_counter(counter);
        m.encode(values, counter, self.variant).ok().map(|(f, _)| f)
    }

    /// Decodes message `i` of a frame that `receive` reported as
    /// [`RxOutcome::Ignored`] or accepted, into `out` (physical values);
    /// E2E-checked. Returns whether the frame was valid.
    pub fn decode_values(&mut self, rx: &RxFrame, out: &mut [f64]) -> Option<usize> {
        let f = &rx.frame;
        let i = self.db.index_of_id(f.id, f.extended)?;
        let m = &self.db.messages[i];
        m.decode(f.payload(), out).ok()?;
        match m.e2e_fields(f.payload(), self.variant) {
            Some((_, true)) | None => Some(i),
            Some((_, false)) => None,
        }
    }

    /// Forgets every receive sequence (after a restart of the peer).
    pub fn reset_sequences(&mut self) {
        for m in &mut self.msgs {
            m.checker.reset();
        }
    }
}

/// Whether a channel is an actuator command (sent by the gateway).
pub fn is_command(c: Channel) -> bool {
    matches!(
        c,
        Channel::CmdLeftAileron
            | Channel::CmdRightAileron
            | Channel::CmdElevator
            | Channel::CmdRudder
            | Channel::CmdThrottle
            | Channel::CmdEscArm
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flood of frames with a listened ID and a bad CRC is rejected on
    /// its CRC before any signal is decoded, and counted.
    #[test]
    fn bad_crc_frames_are_rejected_before_decoding() {
        let db = dbc::bench_database().expect("db");
        let map = BusMap::from_str_named(dbc::busmap::BENCH_BUSMAP, "busmap", &db).expect("map");
        let mut c = BusCodec::new(db, &map, |_| true);
        let mut out = ChannelValues::default();
        let f = RxFrame {
            frame: Frame::new(0x110, false, &[0x00, 0x01, 0x10, 0x27, 0, 0, 0, 0]),
            time: 1.0,
        };
        assert_eq!(c.receive(&f, &mut out), RxOutcome::E2eRejected);
        assert_eq!(out.get(Channel::GyroP), 0.0, "nothing decoded");
        assert_eq!(c.stats().e2e.crc_error, 1);
        assert!(c.expected_rx_rate() > 250.0);
        assert!(rx_budget(c.expected_rx_rate(), 0.004) >= 256);
        assert_eq!(rx_budget(250.0, 0.004), 256);
    }
}
