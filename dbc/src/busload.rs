//! Worst-case bus load from the messages' cycle times, with bit stuffing
//! (Davis et al. 2007): a classic frame with n data bytes takes at most
//! 47 + 8n + ⌊(33 + 8n)/4⌋ bits with an 11-bit ID and
//! 67 + 8n + ⌊(53 + 8n)/4⌋ bits with a 29-bit ID (interframe space included).

use serde::Serialize;

use crate::database::Database;

/// Worst-case length of a frame in bits.
pub fn worst_case_bits(dlc: usize, extended: bool) -> u32 {
    let n = dlc.min(8) as u32;
    if extended {
        67 + 8 * n + (53 + 8 * n) / 4
    } else {
        47 + 8 * n + (33 + 8 * n) / 4
    }
}

/// One message's share.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MessageLoad {
    /// Message.
    pub name: String,
    /// Frames per second.
    pub rate_hz: f64,
    /// Worst-case bits per frame.
    pub bits: u32,
    /// Bits per second.
    pub bits_per_s: f64,
}

/// The bus load of a database.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BusLoad {
    /// Bit rate (bit/s).
    pub bitrate: u32,
    /// Per message, periodic ones only.
    pub messages: Vec<MessageLoad>,
    /// Messages without a cycle time (not counted).
    pub event_messages: Vec<String>,
    /// Total worst-case load, fraction of the bit rate.
    pub load: f64,
}

/// Worst-case load of `db` at `bitrate`.
pub fn bus_load(db: &Database, bitrate: u32) -> BusLoad {
    let mut messages = Vec::new();
    let mut event_messages = Vec::new();
    let mut total = 0.0;
    for m in &db.messages {
        match m.cycle_ms {
            Some(c) => {
                let rate = 1000.0 / c;
                let bits = worst_case_bits(m.dlc, m.extended);
                let bps = rate * f64::from(bits);
                total += bps;
                messages.push(MessageLoad {
                    name: m.name.clone(),
                    rate_hz: rate,
                    bits,
                    bits_per_s: bps,
                });
            }
            None => event_messages.push(m.name.clone()),
        }
    }
    BusLoad {
        bitrate,
        messages,
        event_messages,
        load: total / f64::from(bitrate.max(1)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference table: n = 0, 4, 8 → 55, 95, 135 (base), 80, 120, 160 (extended).
    #[test]
    fn worst_case_frame_lengths() {
        assert_eq!([0, 4, 8].map(|n| worst_case_bits(n, false)), [55, 95, 135]);
        assert_eq!([0, 4, 8].map(|n| worst_case_bits(n, true)), [80, 120, 160]);
    }
}
