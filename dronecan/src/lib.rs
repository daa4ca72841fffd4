//! DroneCAN (UAVCAN v0) on classic CAN, without a driver.
//!
//! | module | what |
//! |---|---|
//! | [`transport`] | the 29-bit identifier, the tail byte, a transfer cut into frames |
//! | [`reassembler`] | frames → transfers, per session, every rejected frame counted |
//! | [`crc`] | the transfer CRC (CRC-16-CCITT-FALSE seeded with the type signature) |
//! | [`bits`] | DSDL's bit stream |
//! | [`float16`] | half precision, rounded as the reference implementation does |
//! | [`bounded`] | DSDL dynamic arrays without allocation |
//! | [`dsdl`] | the types: NodeStatus, GetNodeInfo, actuator, ESC, AHRS, GNSS, air data, arming |
//!
//! Like the DBC codec, it is pure: the gateway owns the sockets, and
//! everything here is tested without a bus. Its frames are checked bit for
//! bit against pydronecan, the reference implementation
//! (`tests/pydronecan.rs`).
//!
//! Why not the `dronecan` crate (0.2, transport only)? We evaluated it:
//! it reassembles one transfer per `Transfer` object with no session
//! table, so repeated transfer IDs and per-source sessions would be ours
//! to add; it has no transmit side (no frame splitting, no CRC on send);
//! it reports each bad frame as an error and resets, and a start frame
//! arriving while a transfer is in progress fails *and* discards the new
//! transfer, so one lost end frame costs two transfers; it has no DSDL
//! types; and it is MPL-2.0 where this project is MIT/Apache-2.0. What we
//! needed from it (the identifier layout, the tail byte, the CRC) is a few
//! dozen lines, so the transport is written here, with counters for every
//! way a frame can fail. Coding a transfer allocates
//! nothing; a [`reassembler::Reassembler`] allocates its session table
//! once, when it is made.
#![deny(missing_docs)]

pub mod bits;
pub mod bounded;
pub mod crc;
pub mod dsdl;
pub mod error;
pub mod float16;
pub mod reassembler;
pub mod transport;

pub use bits::{BitReader, BitWriter, MAX_PAYLOAD};
pub use bounded::{BoundedText, BoundedVec};
pub use dsdl::{AnyValue, DsdlType, Part, TypeInfo, TypeKind};
pub use error::DroneCanError;
pub use reassembler::{Reassembler, RxCounters, Transfer};
pub use transport::{CanFrame, Tail, TransferHeader, TransferKind, for_each_frame, frame_count};

/// Encodes `value` and cuts it into frames, calling `emit` for each.
pub fn send<T: DsdlType>(
    value: &T,
    header: &TransferHeader,
    transfer_id: u8,
    scratch: &mut BitWriter,
    emit: impl FnMut(CanFrame),
) {
    value.encode(scratch);
    for_each_frame(header, transfer_id, scratch.bytes(), T::SIGNATURE, emit);
}
