//! Received frames → complete transfers. One session per transfer
//! descriptor (data type, kind, source, destination), in a fixed table:
//! no allocation per frame. Every frame that does not make a transfer is
//! counted by why, never an error that stops the caller.

use serde::Serialize;

use crate::bits::MAX_PAYLOAD;
use crate::crc::TransferCrc;
use crate::transport::{CanFrame, Tail, TransferHeader, TransferKind};

/// A transfer whose frames stop arriving is abandoned after this long (s).
pub const TRANSFER_TIMEOUT: f64 = 2.0;

/// Sessions a reassembler tracks at once (the least recently used is
/// reused when a new one appears).
pub const SESSIONS: usize = 32;

/// Why frames did not make a transfer, and how many did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct RxCounters {
    /// Frames offered.
    pub frames: u64,
    /// Transfers completed and handed over.
    pub transfers: u64,
    /// Frames that cannot be DroneCAN: an 11-bit ID, or no tail byte.
    pub not_dronecan: u64,
    /// Frames of a type this node does not decode (ignored, no session).
    pub unknown_type: u64,
    /// Multi-frame transfers whose CRC did not match (dropped).
    pub crc_errors: u64,
    /// Frames with the wrong toggle bit (their transfer is dropped).
    pub toggle_errors: u64,
    /// Frames of no transfer in progress (its start frame was missed, or
    /// a different transfer ID).
    pub missing_start: u64,
    /// Transfers whose ID repeats the previous one of the same session
    /// (a retransmission or a duplicate; dropped).
    pub repeated_transfer_id: u64,
    /// Transfers abandoned unfinished (a new start or a timeout).
    pub incomplete: u64,
    /// Transfers longer than the largest supported payload.
    pub too_long: u64,
}

impl RxCounters {
    /// Transfers lost to a bad CRC, a toggle error, a missing start frame,
    /// a repeated transfer ID or an overlong payload.
    pub fn errors(&self) -> u64 {
        self.crc_errors
            + self.toggle_errors
            + self.missing_start
            + self.repeated_transfer_id
            + self.too_long
            + self.incomplete
    }
}

/// A complete transfer (its payload borrows the reassembler).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transfer<'a> {
    /// What the identifier says.
    pub header: TransferHeader,
    /// Transfer ID (5 bits).
    pub transfer_id: u8,
    /// The payload (without the transfer CRC).
    pub payload: &'a [u8],
    /// When its first frame arrived (s).
    pub time: f64,
}

/// The descriptor a session is keyed by: the identifier without its
/// priority (and, for anonymous messages, without the discriminator).
fn session_key(id: u32, h: &TransferHeader) -> u32 {
    match h.kind {
        TransferKind::Anonymous { .. } => id & 0x0000_03FF,
        _ => id & 0x00FF_FFFF,
    }
}

#[derive(Clone)]
struct Session {
    key: Option<u32>,
    buf: [u8; MAX_PAYLOAD + 2],
    len: usize,
    in_progress: bool,
    toggle: bool,
    transfer_id: u8,
    started: f64,
    /// The transfer ID and time of the last completed (or refused as
    /// repeated) transfer.
    last: Option<(u8, f64)>,
    /// Frames of a refused transfer with this ID are swallowed.
    skipping: Option<u8>,
    used: f64,
}

impl Default for Session {
    fn default() -> Self {
        Self {
            key: None,
            buf: [0; MAX_PAYLOAD + 2],
            len: 0,
            in_progress: false,
            toggle: false,
            transfer_id: 0,
            started: 0.0,
            last: None,
            skipping: None,
            used: f64::NEG_INFINITY,
        }
    }
}

/// Frames in, transfers out.
pub struct Reassembler {
    sessions: Box<[Session]>,
    counters: RxCounters,
}

impl Default for Reassembler {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for Reassembler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reassembler")
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl Reassembler {
    /// An empty table (allocated once, here).
    pub fn new() -> Self {
        Self {
            sessions: vec![Session::default(); SESSIONS].into_boxed_slice(),
            counters: RxCounters::default(),
        }
    }

    /// What was received so far.
    pub fn counters(&self) -> &RxCounters {
        &self.counters
    }

    /// Transfers begun and not finished (their end frame not seen yet).
    pub fn in_progress(&self) -> usize {
        self.sessions
            .iter()
            .filter(|s| s.key.is_some() && s.in_progress)
            .count()
    }

    /// Forgets every session (a peer restarted).
    pub fn reset(&mut self) {
        for s in self.sessions.iter_mut() {
            *s = Session::default();
        }
    }

    /// Offers one frame received at `time` (s). `signature` gives the data
    /// type signature of the types this node decodes (`None`: ignored).
    /// Returns the transfer this frame completes, if any.
    pub fn push(
        &mut self,
        frame: &CanFrame,
        extended: bool,
        time: f64,
        signature: impl Fn(&TransferHeader) -> Option<u64>,
    ) -> Option<Transfer<'_>> {
        let c = &mut self.counters;
        c.frames += 1;
        let data = frame.payload();
        let Some((&tail, body)) = data.split_last().filter(|_| extended) else {
            c.not_dronecan += 1;
            return None;
        };
        let tail = Tail(tail);
        let header = TransferHeader::from_can_id(frame.id);
        let Some(sig) = signature(&header) else {
            c.unknown_type += 1;
            return None;
        };
        let key = session_key(frame.id, &header);
        let idx = self.session_for(key, tail.start());
        let c = &mut self.counters;
        let Some(idx) = idx else {
            c.missing_start += 1;
            return None;
        };
        let s = &mut self.sessions[idx];
        s.used = time;
        if s.in_progress && time - s.started > TRANSFER_TIMEOUT {
            s.in_progress = false;
            c.incomplete += 1;
        }
        if tail.start() {
            if s.in_progress {
                c.incomplete += 1;
                s.in_progress = false;
            }
            s.skipping = None;
            if tail.toggle() {
                c.toggle_errors += 1;
                return None;
            }
            if let Some((tid, t)) = s.last
                && tid == tail.transfer_id()
                && time - t < TRANSFER_TIMEOUT
            {
                c.repeated_transfer_id += 1;
                s.last = Some((tid, time));
                if !tail.end() {
                    s.skipping = Some(tid);
                }
                return None;
            }
            s.in_progress = true;
            s.toggle = false;
            s.transfer_id = tail.transfer_id();
            s.started = time;
            s.len = 0;
        } else {
            if s.skipping == Some(tail.transfer_id()) {
                if tail.end() {
                    s.skipping = None;
                }
                return None;
            }
            if !s.in_progress || s.transfer_id != tail.transfer_id() {
                c.missing_start += 1;
                return None;
            }
            if tail.toggle() == s.toggle {
                c.toggle_errors += 1;
                s.in_progress = false;
                return None;
            }
            s.toggle = tail.toggle();
        }
        if s.len + body.len() > s.buf.len() {
            c.too_long += 1;
            s.in_progress = false;
            return None;
        }
        s.buf[s.len..s.len + body.len()].copy_from_slice(body);
        s.len += body.len();
        if !tail.end() {
            return None;
        }
        finish(s, c, sig, header, time, !tail.start())
    }

    /// The session of `key`; a start frame takes the least recently used
    /// one when the key is new.
    fn session_for(&mut self, key: u32, start: bool) -> Option<usize> {
        if let Some(i) = self.sessions.iter().position(|s| s.key == Some(key)) {
            return Some(i);
        }
        if !start {
            return None;
        }
        let i = self
            .sessions
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.used.total_cmp(&b.1.used))
            .map(|(i, _)| i)?;
        self.sessions[i] = Session {
            key: Some(key),
            ..Session::default()
        };
        Some(i)
    }
}

/// The end frame of a transfer arrived: checks the CRC of a multi-frame one.
fn finish<'a>(
    s: &'a mut Session,
    c: &mut RxCounters,
    sig: u64,
    header: TransferHeader,
    time: f64,
    multi: bool,
) -> Option<Transfer<'a>> {
    s.in_progress = false;
    s.last = Some((s.transfer_id, time));
    let payload = if multi {
        if s.len < 2 {
            c.crc_errors += 1;
            return None;
        }
        let want = u16::from_le_bytes([s.buf[0], s.buf[1]]);
        if TransferCrc::seeded(sig).bytes(&s.buf[2..s.len]).value() != want {
            c.crc_errors += 1;
            return None;
        }
        &s.buf[2..s.len]
    } else {
        &s.buf[..s.len]
    };
    c.transfers += 1;
    Some(Transfer {
        header,
        transfer_id: s.transfer_id,
        payload,
        time: s.started,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::for_each_frame;

    fn frames(tid: u8, payload: &[u8]) -> Vec<CanFrame> {
        let h = TransferHeader::message(16, 1010, 10).expect("header");
        let mut v = Vec::new();
        for_each_frame(&h, tid, payload, 0x1234, |f| v.push(f));
        v
    }

    fn feed(r: &mut Reassembler, fs: &[CanFrame], t: f64) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        for f in fs {
            if let Some(x) = r.push(f, true, t, |_| Some(0x1234)) {
                out.push(x.payload.to_vec());
            }
        }
        out
    }

    #[test]
    fn multi_frame_round_trip_and_counted_errors() {
        let payload: Vec<u8> = (0..30).collect();
        let mut r = Reassembler::new();
        assert_eq!(
            feed(&mut r, &frames(0, &payload), 0.0),
            vec![payload.clone()]
        );
        // the same transfer ID again: refused as repeated, frames swallowed
        assert!(feed(&mut r, &frames(0, &payload), 0.01).is_empty());
        assert_eq!(r.counters().repeated_transfer_id, 1);
        assert_eq!(r.counters().missing_start, 0);
        // a corrupted byte: CRC error
        let mut bad = frames(1, &payload);
        bad[1].data[0] ^= 0xFF;
        assert!(feed(&mut r, &bad, 0.02).is_empty());
        assert_eq!(r.counters().crc_errors, 1);
        // a wrong toggle bit
        let mut bad = frames(2, &payload);
        let last = usize::from(bad[2].len) - 1;
        bad[2].data[last] ^= 0x20;
        assert!(feed(&mut r, &bad, 0.03).is_empty());
        assert_eq!(r.counters().toggle_errors, 1);
        // the start frame lost
        let lost = frames(3, &payload);
        assert!(feed(&mut r, &lost[1..], 0.04).is_empty());
        assert!(r.counters().missing_start >= 1);
        // and the next transfer still gets through
        assert_eq!(feed(&mut r, &frames(4, &payload), 0.05), vec![payload]);
        assert_eq!(r.counters().transfers, 2);
    }

    #[test]
    fn standard_ids_and_unknown_types_are_not_sessions() {
        let mut r = Reassembler::new();
        let f = CanFrame::new(0x123, &[1, 0xC0]);
        assert!(r.push(&f, false, 0.0, |_| Some(1)).is_none());
        assert!(r.push(&f, true, 0.0, |_| None).is_none());
        assert_eq!(r.counters().not_dronecan, 1);
        assert_eq!(r.counters().unknown_type, 1);
    }
}
