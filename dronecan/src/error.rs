//! The crate's single error type.

use thiserror::Error;

/// What can go wrong coding a DroneCAN transfer.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum DroneCanError {
    /// The payload ends before the type's fields do.
    #[error("{type_name}: payload too short ({bytes} bytes)")]
    Truncated {
        /// Full DSDL name of the type.
        type_name: &'static str,
        /// Payload length.
        bytes: usize,
    },
    /// A dynamic array's length prefix exceeds the array's capacity.
    #[error("{type_name}: array `{field}` holds at most {max} items, the length prefix says {len}")]
    ArrayTooLong {
        /// Full DSDL name of the type.
        type_name: &'static str,
        /// The array field.
        field: &'static str,
        /// Its capacity.
        max: usize,
        /// What the prefix says.
        len: usize,
    },
    /// No type of that name is known.
    #[error("unknown DroneCAN type `{0}` (known: {known})", known = crate::dsdl::known_names())]
    UnknownType(String),
    /// No type with that data type ID (and kind) is known.
    #[error("unknown DroneCAN {kind} type ID {id}")]
    UnknownTypeId {
        /// `message` or `service`.
        kind: &'static str,
        /// The data type ID.
        id: u16,
    },
    /// A header field is out of range (node ID, priority, type ID).
    #[error("{0}")]
    Header(String),
}
