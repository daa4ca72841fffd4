//! End-to-end protection in the style of AUTOSAR E2E Profile 11: a 4-bit
//! alive counter (0..14, +1 per transmission modulo 15) and a CRC-8
//! (SAE J1850, polynomial 0x1D) over the 16-bit data ID of the message
//! (low byte, then high byte: "both" mode, implicit) followed by every
//! payload byte except the CRC byte.
//!
//! CRC variant (pinned for this project): the AUTOSAR CRC library's
//! `Crc_CalculateCRC8` (init 0xFF, final XOR 0xFF, check value for
//! "123456789" = 0x4B). Some Profile 11 implementations run the same
//! polynomial with init 0x00 and no final XOR (check 0x37); select
//! [`Crc8Variant::ZeroInit`] to talk to such an ECU.

use serde::Serialize;

/// Which CRC-8/0x1D parameters to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub enum Crc8Variant {
    /// Init 0xFF, xorout 0xFF (catalogue CRC-8/SAE-J1850; check 0x4B).
    #[default]
    SaeJ1850,
    /// Init 0x00, xorout 0x00 (check 0x37).
    ZeroInit,
}

const fn table() -> [u8; 256] {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut k = 0;
        while k < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ 0x1D
            } else {
                c << 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}

static TABLE: [u8; 256] = table();

/// CRC-8/0x1D of `parts` concatenated, with the chosen variant.
pub fn crc8(variant: Crc8Variant, parts: &[&[u8]]) -> u8 {
    let (init, xorout) = match variant {
        Crc8Variant::SaeJ1850 => (0xFF, 0xFF),
        Crc8Variant::ZeroInit => (0x00, 0x00),
    };
    let mut c: u8 = init;
    for p in parts {
        for &b in *p {
            c = TABLE[(c ^ b) as usize];
        }
    }
    c ^ xorout
}

/// Where the E2E fields sit in a message and its data ID.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct E2eLayout {
    /// 16-bit data ID (implicit, only in the CRC).
    pub data_id: u16,
    /// Index of the CRC byte.
    pub crc_byte: usize,
    /// Index of the counter signal in the message.
    pub counter_signal: usize,
    /// Index of the CRC signal in the message.
    pub crc_signal: usize,
}

impl E2eLayout {
    /// The CRC over data ID and payload (CRC byte excluded).
    #[inline]
    pub fn crc(&self, variant: Crc8Variant, payload: &[u8]) -> u8 {
        let (init, xorout) = match variant {
            Crc8Variant::SaeJ1850 => (0xFF, 0xFF),
            Crc8Variant::ZeroInit => (0x00, 0x00),
        };
        let [lo, hi] = self.data_id.to_le_bytes();
        let mut c: u8 = TABLE[(init ^ lo) as usize];
        c = TABLE[(c ^ hi) as usize];
        for (i, &b) in payload.iter().enumerate() {
            if i != self.crc_byte {
                c = TABLE[(c ^ b) as usize];
            }
        }
        c ^ xorout
    }
}

/// The receiver's verdict on one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum E2eStatus {
    /// Counter advanced by one (or the first frame): accept.
    Ok,
    /// Same counter as the last frame: stale, discard.
    Repeated,
    /// Counter advanced by 2..=MaxDeltaCounter: accept, frames were lost.
    OkSomeLost {
        /// How many frames were lost.
        lost: u8,
    },
    /// Counter jumped beyond MaxDeltaCounter (or is 15): discard, resync.
    WrongSequence,
    /// CRC mismatch: discard.
    CrcError,
}

impl E2eStatus {
    /// Whether the frame's data may be used.
    pub fn accepted(self) -> bool {
        matches!(self, E2eStatus::Ok | E2eStatus::OkSomeLost { .. })
    }
}

/// Counts of every verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct E2eCounts {
    /// Accepted in sequence.
    pub ok: u64,
    /// Stale repeats.
    pub repeated: u64,
    /// Accepted after losses.
    pub ok_some_lost: u64,
    /// Frames lost (sum of the gaps).
    pub lost_frames: u64,
    /// Sequence errors.
    pub wrong_sequence: u64,
    /// CRC errors.
    pub crc_error: u64,
}

impl E2eCounts {
    /// Frames discarded for any E2E reason.
    pub fn errors(&self) -> u64 {
        self.repeated + self.wrong_sequence + self.crc_error
    }
}

/// Per-message receiver state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct E2eChecker {
    last: Option<u8>,
    max_delta: u8,
    counts: E2eCounts,
}

impl E2eChecker {
    /// A checker accepting gaps of up to `max_delta` (≥ 1) counts.
    pub fn new(max_delta: u8) -> Self {
        Self {
            last: None,
            max_delta: max_delta.clamp(1, 14),
            counts: E2eCounts::default(),
        }
    }

    /// Judges one frame: CRC first, then the counter delta modulo 15.
    pub fn check(&mut self, counter: u8, crc_ok: bool) -> E2eStatus {
        let s = self.judge(counter, crc_ok);
        match s {
            E2eStatus::Ok => self.counts.ok += 1,
            E2eStatus::Repeated => self.counts.repeated += 1,
            E2eStatus::OkSomeLost { lost } => {
                self.counts.ok_some_lost += 1;
                self.counts.lost_frames += u64::from(lost);
            }
            E2eStatus::WrongSequence => self.counts.wrong_sequence += 1,
            E2eStatus::CrcError => self.counts.crc_error += 1,
        }
        s
    }

    fn judge(&mut self, counter: u8, crc_ok: bool) -> E2eStatus {
        if !crc_ok {
            return E2eStatus::CrcError;
        }
        if counter > 14 {
            return E2eStatus::WrongSequence;
        }
        let Some(last) = self.last else {
            self.last = Some(counter);
            return E2eStatus::Ok;
        };
        let d = (counter + 15 - last) % 15;
        match d {
            0 => E2eStatus::Repeated,
            1 => {
                self.last = Some(counter);
                E2eStatus::Ok
            }
            d if d <= self.max_delta => {
                self.last = Some(counter);
                E2eStatus::OkSomeLost { lost: d - 1 }
            }
            _ => {
                // resynchronise on the new counter, discard this frame
                self.last = Some(counter);
                E2eStatus::WrongSequence
            }
        }
    }

    /// Forgets the sequence (after a timeout or a bus restart).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Counts so far.
    pub fn counts(&self) -> &E2eCounts {
        &self.counts
    }
}

/// Next alive counter after `c` (0..=14, wraps to 0).
pub fn next_counter(c: u8) -> u8 {
    (c + 1) % 15
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_values() {
        assert_eq!(crc8(Crc8Variant::SaeJ1850, &[b"123456789"]), 0x4B);
        assert_eq!(crc8(Crc8Variant::ZeroInit, &[b"123456789"]), 0x37);
    }

    /// The check values published in AUTOSAR's CRC library specification
    /// for the 8-bit SAE J1850 CRC.
    #[test]
    fn autosar_published_sae_j1850_values() {
        let cases: [(&[u8], u8); 7] = [
            (&[0x00, 0x00, 0x00, 0x00], 0x59),
            (&[0xF2, 0x01, 0x83], 0x37),
            (&[0x0F, 0xAA, 0x00, 0x55], 0x79),
            (&[0x00, 0xFF, 0x55, 0x11], 0xB8),
            (
                &[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF],
                0xCB,
            ),
            (&[0x92, 0x6B, 0x55], 0x8C),
            (&[0xFF, 0xFF, 0xFF, 0xFF], 0x74),
        ];
        for (data, want) in cases {
            assert_eq!(crc8(Crc8Variant::SaeJ1850, &[data]), want, "{data:02X?}");
        }
    }

    #[test]
    fn crc_skips_its_own_byte_and_covers_the_data_id() {
        let l = E2eLayout {
            data_id: 0x1100,
            crc_byte: 0,
            counter_signal: 1,
            crc_signal: 0,
        };
        let a = l.crc(Crc8Variant::SaeJ1850, &[0x00, 0x01, 0x02, 0x03]);
        let b = l.crc(Crc8Variant::SaeJ1850, &[0xFF, 0x01, 0x02, 0x03]);
        assert_eq!(a, b, "the CRC byte itself is not covered");
        let other = E2eLayout {
            data_id: 0x1101,
            ..l
        };
        assert_ne!(
            a,
            other.crc(Crc8Variant::SaeJ1850, &[0x00, 0x01, 0x02, 0x03]),
            "the data ID is covered"
        );
        assert_eq!(
            a,
            crc8(Crc8Variant::SaeJ1850, &[&[0x00, 0x11], &[0x01, 0x02, 0x03]])
        );
    }

    #[test]
    fn checker_state_machine() {
        let mut c = E2eChecker::new(3);
        assert_eq!(c.check(5, true), E2eStatus::Ok); // first frame
        assert_eq!(c.check(6, true), E2eStatus::Ok);
        assert_eq!(c.check(6, true), E2eStatus::Repeated);
        assert_eq!(c.check(8, true), E2eStatus::OkSomeLost { lost: 1 });
        assert_eq!(c.check(9, false), E2eStatus::CrcError);
        assert_eq!(
            c.check(9, true),
            E2eStatus::Ok,
            "a CRC error does not advance the counter"
        );
        assert_eq!(c.check(14, true), E2eStatus::WrongSequence); // delta 5 > 3
        assert_eq!(
            c.check(0, true),
            E2eStatus::Ok,
            "resynchronised; 14 → 0 wraps"
        );
        assert_eq!(c.check(15, true), E2eStatus::WrongSequence, "15 is invalid");
        let n = c.counts();
        assert_eq!(
            (
                n.ok,
                n.repeated,
                n.ok_some_lost,
                n.lost_frames,
                n.crc_error,
                n.wrong_sequence
            ),
            (4, 1, 1, 1, 1, 2)
        );
        assert_eq!(n.errors(), 4);
        assert_eq!(next_counter(14), 0);
    }
}
