//! The DSDL data types the gateway speaks, from the public definitions
//! (`dronecan/DSDL`, `uavcan/`), with their data type IDs and signatures
//! as the reference implementation (pydronecan) computes them. One module
//! per namespace; field names are DSDL's, in JSON too.

pub mod actuator;
pub mod ahrs;
pub mod air_data;
pub mod debug;
pub mod esc;
pub mod gnss;
pub mod protocol;
pub mod safety;
pub mod timestamp;

use serde::{Deserialize, Serialize};

use crate::bits::{BitReader, BitWriter};
use crate::error::DroneCanError;
use crate::transport::TransferKind;

/// A DSDL type: its identity and its serialisation.
pub trait DsdlType: Sized {
    /// Full name, e.g. `uavcan.equipment.actuator.ArrayCommand`.
    const NAME: &'static str;
    /// Default data type ID.
    const ID: u16;
    /// Data type signature (seeds the transfer CRC).
    const SIGNATURE: u64;
    /// Writes the fields; `tao`: the value is the last of its transfer
    /// (its trailing dynamic array carries no length prefix).
    fn write(&self, w: &mut BitWriter, tao: bool);
    /// Reads the fields.
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError>;

    /// The payload of a transfer of this value.
    fn encode(&self, w: &mut BitWriter) {
        w.clear();
        self.write(w, true);
    }

    /// A value from a transfer's payload.
    fn decode(payload: &[u8]) -> Result<Self, DroneCanError> {
        Self::read(&mut BitReader::new(payload, Self::NAME), true)
    }
}

/// A nested (non-transfer) DSDL type.
pub trait DsdlField: Sized {
    /// Writes the fields.
    fn write(&self, w: &mut BitWriter, tao: bool);
    /// Reads the fields.
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError>;
    /// The fewest bits it takes (decides the tail-array optimisation).
    const MIN_BITS: usize;
}

/// Message or service, as the type table says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TypeKind {
    /// A broadcast message type.
    Message,
    /// A service type (request and response).
    Service,
}

/// One row of the type table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TypeInfo {
    /// Full DSDL name.
    pub name: &'static str,
    /// Default data type ID.
    pub id: u16,
    /// Data type signature.
    pub signature: u64,
    /// Message or service.
    pub kind: TypeKind,
}

/// Which half of a service call, for a service type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// A message type.
    Message,
    /// A service request.
    Request,
    /// A service response.
    Response,
}

impl Part {
    /// The part a transfer of `kind` carries.
    pub fn of(kind: TransferKind) -> Self {
        match kind {
            TransferKind::Request { .. } => Self::Request,
            TransferKind::Response { .. } => Self::Response,
            _ => Self::Message,
        }
    }
}

macro_rules! types {
    ($($variant:ident => $ty:ty;)*) => {
        /// Every supported type.
        pub const TYPES: &[TypeInfo] = &[
            TypeInfo {
                name: protocol::GetNodeInfoRequest::NAME,
                id: protocol::GetNodeInfoRequest::ID,
                signature: protocol::GetNodeInfoRequest::SIGNATURE,
                kind: TypeKind::Service,
            },
            $(TypeInfo {
                name: <$ty as DsdlType>::NAME,
                id: <$ty as DsdlType>::ID,
                signature: <$ty as DsdlType>::SIGNATURE,
                kind: TypeKind::Message,
            },)*
        ];

        /// A decoded transfer payload of any supported type.
        #[derive(Debug, Clone, PartialEq, Serialize)]
        #[serde(untagged)]
        #[allow(missing_docs)]
        pub enum AnyValue {
            GetNodeInfoRequest(protocol::GetNodeInfoRequest),
            GetNodeInfoResponse(protocol::GetNodeInfoResponse),
            $($variant($ty),)*
        }

        impl AnyValue {
            /// Decodes `payload` as the type called `name` (`part`: which
            /// half of a service).
            pub fn decode_named(name: &str, part: Part, payload: &[u8]) -> Result<Self, DroneCanError> {
                match (name, part) {
                    (protocol::GetNodeInfoRequest::NAME, Part::Request) => Ok(Self::GetNodeInfoRequest(
                        protocol::GetNodeInfoRequest::decode(payload)?,
                    )),
                    (protocol::GetNodeInfoResponse::NAME, Part::Response) => Ok(Self::GetNodeInfoResponse(
                        protocol::GetNodeInfoResponse::decode(payload)?,
                    )),
                    $((<$ty as DsdlType>::NAME, Part::Message) => Ok(Self::$variant(<$ty>::decode(payload)?)),)*
                    _ => Err(DroneCanError::UnknownType(name.into())),
                }
            }

            /// Reads the JSON fields of the type called `name` (missing
            /// fields are zero or empty; unknown ones are refused).
            pub fn from_json_named<'de, D: serde::Deserializer<'de>>(
                name: &str,
                part: Part,
                fields: D,
            ) -> Result<Result<Self, D::Error>, DroneCanError> {
                match (name, part) {
                    (protocol::GetNodeInfoRequest::NAME, Part::Request) => Ok(
                        protocol::GetNodeInfoRequest::deserialize(fields).map(Self::GetNodeInfoRequest),
                    ),
                    (protocol::GetNodeInfoResponse::NAME, Part::Response) => Ok(
                        protocol::GetNodeInfoResponse::deserialize(fields).map(Self::GetNodeInfoResponse),
                    ),
                    $((<$ty as DsdlType>::NAME, Part::Message) => Ok(<$ty>::deserialize(fields).map(Self::$variant)),)*
                    _ => Err(DroneCanError::UnknownType(name.into())),
                }
            }

            /// The payload of this value.
            pub fn encode(&self, w: &mut BitWriter) {
                match self {
                    Self::GetNodeInfoRequest(v) => v.encode(w),
                    Self::GetNodeInfoResponse(v) => v.encode(w),
                    $(Self::$variant(v) => v.encode(w),)*
                }
            }

            /// The type's identity.
            pub fn info(&self) -> TypeInfo {
                match self {
                    Self::GetNodeInfoRequest(_) | Self::GetNodeInfoResponse(_) => TYPES[0],
                    $(Self::$variant(_) => TypeInfo {
                        name: <$ty as DsdlType>::NAME,
                        id: <$ty as DsdlType>::ID,
                        signature: <$ty as DsdlType>::SIGNATURE,
                        kind: TypeKind::Message,
                    },)*
                }
            }
        }
    };
}

types! {
    NodeStatus => protocol::NodeStatus;
    ArrayCommand => actuator::ArrayCommand;
    ActuatorStatus => actuator::Status;
    RawCommand => esc::RawCommand;
    EscStatus => esc::Status;
    AhrsSolution => ahrs::Solution;
    RawImu => ahrs::RawImu;
    Fix2 => gnss::Fix2;
    TrueAirspeed => air_data::TrueAirspeed;
    IndicatedAirspeed => air_data::IndicatedAirspeed;
    StaticPressure => air_data::StaticPressure;
    ArmingStatus => safety::ArmingStatus;
    KeyValue => debug::KeyValue;
}

/// Names of the supported types, comma-separated (for error messages).
pub fn known_names() -> String {
    let mut names: Vec<&str> = TYPES.iter().map(|t| t.name).collect();
    names.dedup();
    names.join(", ")
}

/// The type of a name.
pub fn info_by_name(name: &str) -> Option<&'static TypeInfo> {
    TYPES.iter().find(|t| t.name == name)
}

/// The type a transfer of `kind` with data type ID `id` carries.
pub fn info_by_id(kind: TransferKind, id: u16) -> Option<&'static TypeInfo> {
    let want = if kind.is_service() {
        TypeKind::Service
    } else {
        TypeKind::Message
    };
    TYPES.iter().find(|t| t.id == id && t.kind == want)
}

/// Decodes a transfer's payload by its kind and data type ID.
pub fn decode_any(kind: TransferKind, id: u16, payload: &[u8]) -> Result<AnyValue, DroneCanError> {
    let info = info_by_id(kind, id).ok_or(DroneCanError::UnknownTypeId {
        kind: if kind.is_service() {
            "service"
        } else {
            "message"
        },
        id,
    })?;
    AnyValue::decode_named(info.name, Part::of(kind), payload)
}

// ---- field helpers shared by the namespaces ----

/// Writes a static array of float16.
pub(crate) fn write_f16s(w: &mut BitWriter, v: &[f32]) {
    for &x in v {
        w.write_f16(x);
    }
}

/// Reads a static array of float16.
pub(crate) fn read_f16s<const N: usize>(r: &mut BitReader<'_>) -> Result<[f32; N], DroneCanError> {
    let mut v = [0.0; N];
    for x in &mut v {
        *x = r.read_f16()?;
    }
    Ok(v)
}

/// Writes a static array of float32.
pub(crate) fn write_f32s(w: &mut BitWriter, v: &[f32]) {
    for &x in v {
        w.write_f32(x);
    }
}

/// Reads a static array of float32.
pub(crate) fn read_f32s<const N: usize>(r: &mut BitReader<'_>) -> Result<[f32; N], DroneCanError> {
    let mut v = [0.0; N];
    for x in &mut v {
        *x = r.read_f32()?;
    }
    Ok(v)
}

/// Writes a dynamic array: its length prefix unless `tao` applies (the
/// array ends the transfer and its items take at least a byte).
pub(crate) fn write_array<T: Copy + Default, const N: usize>(
    w: &mut BitWriter,
    v: &crate::BoundedVec<T, N>,
    tao: bool,
    item_min_bits: usize,
    mut item: impl FnMut(&mut BitWriter, &T, bool),
) {
    let n = v.len();
    if tao && item_min_bits >= 8 {
        for x in v.as_slice() {
            item(w, x, false);
        }
    } else {
        w.write(n as u64, crate::bits::length_bits(N));
        for (k, x) in v.as_slice().iter().enumerate() {
            item(w, x, tao && k + 1 == n);
        }
    }
}

/// Reads a dynamic array (see [`write_array`]).
pub(crate) fn read_array<T: Copy + Default, const N: usize>(
    r: &mut BitReader<'_>,
    tao: bool,
    item_min_bits: usize,
    field: &'static str,
    mut item: impl FnMut(&mut BitReader<'_>, bool) -> Result<T, DroneCanError>,
) -> Result<crate::BoundedVec<T, N>, DroneCanError> {
    let mut v = crate::BoundedVec::new();
    let type_name = r.type_name();
    let too_long = |len| DroneCanError::ArrayTooLong {
        type_name,
        field,
        max: N,
        len,
    };
    if tao && item_min_bits >= 8 {
        while r.remaining() >= 8 {
            let x = item(r, false)?;
            if !v.push(x) {
                return Err(too_long(N + 1));
            }
        }
    } else {
        let n = r.read(crate::bits::length_bits(N))? as usize;
        if n > N {
            return Err(too_long(n));
        }
        for k in 0..n {
            v.push(item(r, tao && k + 1 == n)?);
        }
    }
    Ok(v)
}
