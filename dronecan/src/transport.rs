//! DroneCAN's CAN transport: the 29-bit identifier, the tail byte, and
//! splitting a payload into frames (the transfer CRC first when it takes
//! more than one). See the DroneCAN specification §4.1.

use crate::crc::TransferCrc;
use crate::error::DroneCanError;

/// A classic CAN data frame with a 29-bit identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CanFrame {
    /// The 29-bit identifier.
    pub id: u32,
    /// Data length (0–8).
    pub len: u8,
    /// Data; bytes past `len` are zero.
    pub data: [u8; 8],
}

impl CanFrame {
    /// A frame of `data` (at most 8 bytes; more are cut).
    pub fn new(id: u32, data: &[u8]) -> Self {
        let n = data.len().min(8);
        let mut d = [0; 8];
        d[..n].copy_from_slice(&data[..n]);
        Self {
            id: id & 0x1FFF_FFFF,
            len: n as u8,
            data: d,
        }
    }

    /// The data bytes.
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len.min(8))]
    }
}

/// What a transfer is: a broadcast message, or one half of a service call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TransferKind {
    /// A broadcast message.
    Message,
    /// An anonymous message (source node 0; discriminator in the ID).
    Anonymous {
        /// The 14-bit discriminator.
        discriminator: u16,
    },
    /// A service request to `dest`.
    Request {
        /// Destination node ID.
        dest: u8,
    },
    /// A service response to `dest`.
    Response {
        /// Destination node ID.
        dest: u8,
    },
}

impl TransferKind {
    /// Whether this is a service transfer.
    pub fn is_service(self) -> bool {
        matches!(self, Self::Request { .. } | Self::Response { .. })
    }
}

/// Everything the identifier of a transfer's frames says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TransferHeader {
    /// Priority, 0 (highest) to 31.
    pub priority: u8,
    /// Data type ID (16 bits for messages, 8 for services; for anonymous
    /// messages only the low 2 bits are on the wire).
    pub data_type_id: u16,
    /// Message or service.
    pub kind: TransferKind,
    /// Source node ID (1–127; 0 for anonymous).
    pub source_node: u8,
}

impl TransferHeader {
    /// A broadcast message from `source_node`.
    pub fn message(
        priority: u8,
        data_type_id: u16,
        source_node: u8,
    ) -> Result<Self, DroneCanError> {
        let h = Self {
            priority,
            data_type_id,
            kind: TransferKind::Message,
            source_node,
        };
        h.check()?;
        Ok(h)
    }

    /// Checks every field's range.
    pub fn check(&self) -> Result<(), DroneCanError> {
        let bad = |m: String| Err(DroneCanError::Header(m));
        if self.priority > 31 {
            return bad(format!("priority {} is not in 0..=31", self.priority));
        }
        if self.source_node > 127 {
            return bad(format!("node ID {} is not in 1..=127", self.source_node));
        }
        match self.kind {
            TransferKind::Message if self.source_node == 0 => {
                bad("node ID 0 is anonymous: give a node ID in 1..=127".into())
            }
            TransferKind::Request { dest } | TransferKind::Response { dest }
                if !(1..=127).contains(&dest) =>
            {
                bad(format!("destination node ID {dest} is not in 1..=127"))
            }
            TransferKind::Request { .. } | TransferKind::Response { .. }
                if self.data_type_id > 255 =>
            {
                bad(format!(
                    "service type ID {} is not in 0..=255",
                    self.data_type_id
                ))
            }
            TransferKind::Request { .. } | TransferKind::Response { .. }
                if self.source_node == 0 =>
            {
                bad("a service call needs a source node ID in 1..=127".into())
            }
            TransferKind::Anonymous { discriminator } if discriminator > 0x3FFF => {
                bad(format!("discriminator {discriminator} exceeds 14 bits"))
            }
            _ => Ok(()),
        }
    }

    /// The 29-bit CAN identifier.
    pub fn can_id(&self) -> u32 {
        let common = (u32::from(self.priority & 0x1F) << 24) | u32::from(self.source_node & 0x7F);
        match self.kind {
            TransferKind::Message => common | (u32::from(self.data_type_id) << 8),
            TransferKind::Anonymous { discriminator } => {
                common
                    | (u32::from(discriminator & 0x3FFF) << 10)
                    | (u32::from(self.data_type_id & 0x3) << 8)
            }
            TransferKind::Request { dest } | TransferKind::Response { dest } => {
                let request = matches!(self.kind, TransferKind::Request { .. });
                common
                    | (1 << 7)
                    | (u32::from(self.data_type_id & 0xFF) << 16)
                    | (u32::from(request) << 15)
                    | (u32::from(dest & 0x7F) << 8)
            }
        }
    }

    /// Reads an identifier.
    pub fn from_can_id(id: u32) -> Self {
        let priority = ((id >> 24) & 0x1F) as u8;
        let source_node = (id & 0x7F) as u8;
        if id & 0x80 != 0 {
            let dest = ((id >> 8) & 0x7F) as u8;
            let kind = if id & 0x8000 != 0 {
                TransferKind::Request { dest }
            } else {
                TransferKind::Response { dest }
            };
            Self {
                priority,
                data_type_id: ((id >> 16) & 0xFF) as u16,
                kind,
                source_node,
            }
        } else if source_node == 0 {
            Self {
                priority,
                data_type_id: ((id >> 8) & 0x3) as u16,
                kind: TransferKind::Anonymous {
                    discriminator: ((id >> 10) & 0x3FFF) as u16,
                },
                source_node,
            }
        } else {
            Self {
                priority,
                data_type_id: ((id >> 8) & 0xFFFF) as u16,
                kind: TransferKind::Message,
                source_node,
            }
        }
    }
}

/// The last byte of every frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tail(pub u8);

impl Tail {
    /// A tail byte.
    pub fn new(start: bool, end: bool, toggle: bool, transfer_id: u8) -> Self {
        Self(
            (u8::from(start) << 7)
                | (u8::from(end) << 6)
                | (u8::from(toggle) << 5)
                | (transfer_id & 0x1F),
        )
    }
    /// Start of transfer.
    pub fn start(self) -> bool {
        self.0 & 0x80 != 0
    }
    /// End of transfer.
    pub fn end(self) -> bool {
        self.0 & 0x40 != 0
    }
    /// Toggle bit (0 in a transfer's first frame, alternating after).
    pub fn toggle(self) -> bool {
        self.0 & 0x20 != 0
    }
    /// Transfer ID (5 bits).
    pub fn transfer_id(self) -> u8 {
        self.0 & 0x1F
    }
}

/// Frames a transfer of `payload` takes: 1 up to 7 bytes, otherwise
/// ⌈(payload + 2 CRC bytes) / 7⌉.
pub fn frame_count(payload_len: usize) -> usize {
    if payload_len <= 7 {
        1
    } else {
        (payload_len + 2).div_ceil(7)
    }
}

/// Cuts a transfer into frames, calling `emit` for each in order. A
/// multi-frame transfer starts with its CRC (seeded with `signature`),
/// low byte first; the first frame's toggle bit is 0.
pub fn for_each_frame(
    header: &TransferHeader,
    transfer_id: u8,
    payload: &[u8],
    signature: u64,
    mut emit: impl FnMut(CanFrame),
) {
    let id = header.can_id();
    if payload.len() <= 7 {
        let mut d = [0u8; 8];
        d[..payload.len()].copy_from_slice(payload);
        d[payload.len()] = Tail::new(true, true, false, transfer_id).0;
        emit(CanFrame::new(id, &d[..=payload.len()]));
        return;
    }
    let crc = TransferCrc::seeded(signature).bytes(payload).value();
    let total = payload.len() + 2;
    let byte_at = |i: usize| {
        if i < 2 {
            crc.to_le_bytes()[i]
        } else {
            payload[i - 2]
        }
    };
    let mut offset = 0;
    let mut toggle = false;
    while offset < total {
        let n = (total - offset).min(7);
        let mut d = [0u8; 8];
        for (k, b) in d.iter_mut().enumerate().take(n) {
            *b = byte_at(offset + k);
        }
        let end = offset + n == total;
        d[n] = Tail::new(offset == 0, end, toggle, transfer_id).0;
        emit(CanFrame::new(id, &d[..=n]));
        toggle = !toggle;
        offset += n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference's identifier of an ArrayCommand (type 1010 = 0x3F2)
    /// from node 10 at priority 20, and of a GetNodeInfo request.
    #[test]
    fn identifiers() {
        let h = TransferHeader::message(20, 1010, 10).expect("header");
        assert_eq!(h.can_id(), 0x1403_F20A);
        assert_eq!(TransferHeader::from_can_id(h.can_id()), h);
        let s = TransferHeader {
            priority: 30,
            data_type_id: 1,
            kind: TransferKind::Request { dest: 42 },
            source_node: 10,
        };
        assert_eq!(s.can_id(), 0x1E01_AA8A);
        assert_eq!(TransferHeader::from_can_id(s.can_id()), s);
        assert!(TransferHeader::message(32, 1, 1).is_err());
        assert!(TransferHeader::message(1, 1, 0).is_err());
    }

    #[test]
    fn frame_counts() {
        for (len, frames) in [
            (0, 1),
            (7, 1),
            (8, 2),
            (12, 2),
            (13, 3),
            (16, 3),
            (19, 3),
            (20, 4),
        ] {
            let mut n = 0;
            let h = TransferHeader::message(1, 1, 1).expect("header");
            for_each_frame(&h, 0, &vec![0u8; len], 0, |_| n += 1);
            assert_eq!(n, frames, "{len} bytes");
            assert_eq!(frame_count(len), frames);
        }
    }
}
