//! `hil dronecan`: DroneCAN frames → one JSON object per completed
//! transfer, and a JSON value → the frames of its transfer. The frames go
//! through the same reassembler and codec as the gateway's.
//!
//! JSON conventions: DSDL field names; nested types are objects, arrays
//! lists; a float that is NaN or infinite is `null` (on input `null`,
//! `"nan"`, `"inf"` and `"-inf"` are accepted; float16 saturates
//! infinities to ±65504 as DSDL says).

use dronecan_codec::dsdl::{decode_any, info_by_id, info_by_name};
use dronecan_codec::{
    AnyValue, BitWriter, CanFrame, Part, Reassembler, RxCounters, TransferHeader, TransferKind,
    TypeKind, for_each_frame,
};
use serde::de::{
    self, DeserializeSeed, Deserializer, IntoDeserializer, MapAccess, SeqAccess, Visitor,
};
use serde_json::{Value, json};

/// Frames in, JSON transfers out.
#[derive(Debug, Default)]
pub struct Decoder {
    reasm: Reassembler,
    decode_errors: u64,
}

impl Decoder {
    /// A decoder with no transfer in progress.
    pub fn new() -> Self {
        Self::default()
    }

    /// One frame received at `time` (s); the JSON object of the transfer
    /// it completes, if any, or the error of a transfer that does not
    /// decode as its type.
    pub fn push(&mut self, f: &dbc::Frame, time: f64) -> Option<Result<Value, String>> {
        let frame = CanFrame::new(f.id, f.payload());
        let t = self.reasm.push(&frame, f.extended, time, |h| {
            info_by_id(h.kind, h.data_type_id).map(|i| i.signature)
        })?;
        let h = t.header;
        let service = match h.kind {
            TransferKind::Request { dest } => json!({"dest_node": dest, "request": true}),
            TransferKind::Response { dest } => json!({"dest_node": dest, "request": false}),
            _ => Value::Null,
        };
        let info = info_by_id(h.kind, h.data_type_id)?;
        match decode_any(h.kind, h.data_type_id, t.payload) {
            Ok(v) => Some(Ok(json!({
                "type": info.name,
                "type_id": h.data_type_id,
                "service": service,
                "source_node": h.source_node,
                "transfer_id": t.transfer_id,
                "priority": h.priority,
                "fields": serde_json::to_value(&v).unwrap_or(Value::Null),
            }))),
            Err(e) => {
                self.decode_errors += 1;
                Some(Err(e.to_string()))
            }
        }
    }

    /// What the reassembler counted.
    pub fn counters(&self) -> &RxCounters {
        self.reasm.counters()
    }

    /// Transfers that did not decode as their type.
    pub fn decode_errors(&self) -> u64 {
        self.decode_errors
    }

    /// What was skipped, or `None` when nothing was (transfers still
    /// unfinished at the end of the input included).
    pub fn skipped_summary(&self) -> Option<String> {
        let c = self.counters();
        let parts: Vec<String> = [
            (c.crc_errors, "bad transfer CRC"),
            (c.toggle_errors, "wrong toggle bit"),
            (c.missing_start, "no start frame"),
            (c.repeated_transfer_id, "repeated transfer ID"),
            (c.incomplete, "incomplete"),
            (
                self.reasm.in_progress() as u64,
                "unfinished at the end of the input",
            ),
            (c.too_long, "too long"),
            (self.decode_errors, "payload does not decode"),
            (c.unknown_type, "frames of an unsupported type"),
            (
                c.not_dronecan,
                "frames that are not DroneCAN (11-bit ID or empty)",
            ),
        ]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
        (!parts.is_empty()).then(|| parts.join(", "))
    }
}

/// Which half of a service an encode is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServicePart {
    /// A request to `dest`.
    Request(u8),
    /// A response to `dest`.
    Response(u8),
}

/// The frames of one encoded transfer and what was changed on the way.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoded {
    /// `ID#DATA`, 8-digit IDs, in order.
    pub frames: Vec<String>,
    /// Fields the wire format could not carry as given (saturated).
    pub saturated: Vec<String>,
}

/// The frames of a transfer of `type_name` holding `fields` (JSON;
/// missing fields are zero, unknown ones refused).
pub fn encode(
    type_name: &str,
    fields: &str,
    node_id: u8,
    transfer_id: u8,
    priority: u8,
    service: Option<ServicePart>,
) -> Result<Encoded, String> {
    let info = info_by_name(type_name).ok_or_else(|| {
        format!(
            "unknown DroneCAN type `{type_name}` (known: {})",
            dronecan_codec::dsdl::known_names()
        )
    })?;
    let (kind, part) = match (info.kind, service) {
        (TypeKind::Message, None) => (TransferKind::Message, Part::Message),
        (TypeKind::Message, Some(_)) => {
            return Err(format!(
                "{type_name} is a message: --request/--response are for services"
            ));
        }
        (TypeKind::Service, Some(ServicePart::Request(dest))) => {
            (TransferKind::Request { dest }, Part::Request)
        }
        (TypeKind::Service, Some(ServicePart::Response(dest))) => {
            (TransferKind::Response { dest }, Part::Response)
        }
        (TypeKind::Service, None) => {
            return Err(format!(
                "{type_name} is a service: give --request DEST or --response DEST (the destination node ID)"
            ));
        }
    };
    if let TransferKind::Request { dest } | TransferKind::Response { dest } = kind
        && dest == node_id
    {
        return Err(format!(
            "node {node_id} cannot call itself: the destination must be another node"
        ));
    }
    if transfer_id > 31 {
        return Err(format!("transfer ID {transfer_id} is not in 0..=31"));
    }
    let h = TransferHeader {
        priority,
        data_type_id: info.id,
        kind,
        source_node: node_id,
    };
    h.check().map_err(|e| e.to_string())?;
    let input: Value = serde_json::from_str(fields)
        .map_err(|e| format!("{type_name}: the fields are not JSON: {e}"))?;
    if !input.is_object() {
        return Err(format!(
            "{type_name}: the fields must be a JSON object of DSDL field names, e.g. {{}} (got {})",
            kind_of(&input)
        ));
    }
    let value = AnyValue::from_json_named(type_name, part, Lenient(&input))
        .map_err(|e| e.to_string())?
        .map_err(|e| format!("{type_name}: {e}"))?;
    let mut w = BitWriter::new();
    value.encode(&mut w);
    let back = AnyValue::decode_named(type_name, part, w.bytes())
        .map_err(|e| format!("{type_name}: {e}"))?;
    let mut saturated = Vec::new();
    changed(
        &input,
        &serde_json::to_value(&back).unwrap_or(Value::Null),
        "",
        &mut saturated,
    );
    let mut frames = Vec::new();
    for_each_frame(&h, transfer_id, w.bytes(), info.signature, |f| {
        let data: String = f.payload().iter().map(|b| format!("{b:02X}")).collect();
        frames.push(format!("{:08X}#{data}", f.id));
    });
    Ok(Encoded { frames, saturated })
}

fn kind_of(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "an object",
    }
}

/// Fields of `input` that came back different from the wire: integers
/// saturated to their bit width, floats beyond float16's rounding.
fn changed(input: &Value, back: &Value, path: &str, out: &mut Vec<String>) {
    match (input, back) {
        (Value::Object(a), Value::Object(b)) => {
            for (k, v) in a {
                if let Some(w) = b.get(k) {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    changed(v, w, &p, out);
                }
            }
        }
        (Value::Array(a), Value::Array(b)) => {
            for (i, (v, w)) in a.iter().zip(b).enumerate() {
                changed(v, w, &format!("{path}[{i}]"), out);
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (u, v) = (
                x.as_f64().unwrap_or(f64::NAN),
                y.as_f64().unwrap_or(f64::NAN),
            );
            let differs = if x.is_f64() || y.is_f64() {
                (u - v).abs() > 1e-3 * u.abs().max(1e-3)
            } else {
                x != y
            };
            if differs {
                out.push(format!("{path}: {x} does not fit, sent as {y}"));
            }
        }
        (Value::Number(x), Value::Null) => {
            out.push(format!("{path}: {x} does not fit, sent as infinity"));
        }
        (Value::String(t), Value::Number(y))
            if special_float(input).is_some_and(f64::is_infinite) =>
        {
            out.push(format!("{path}: {t} does not fit, sent as {y}"));
        }
        _ => {}
    }
}

/// A JSON value read for a DSDL type: as serde_json reads it, except that
/// a float may be `null` or `"nan"` (NaN), `"inf"` or `"-inf"`.
struct Lenient<'a>(&'a Value);

fn special_float(v: &Value) -> Option<f64> {
    match v {
        Value::Null => Some(f64::NAN),
        Value::String(s) => match s.to_ascii_lowercase().as_str() {
            "nan" => Some(f64::NAN),
            "inf" | "+inf" | "infinity" => Some(f64::INFINITY),
            "-inf" | "-infinity" => Some(f64::NEG_INFINITY),
            _ => None,
        },
        _ => None,
    }
}

impl<'de> Deserializer<'de> for Lenient<'_> {
    type Error = serde_json::Error;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Array(a) => visitor.visit_seq(Items(a.iter())),
            Value::Object(m) => visitor.visit_map(Fields(m.iter(), None)),
            other => other.clone().into_deserializer().deserialize_any(visitor),
        }
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match special_float(self.0) {
            Some(x) => visitor.visit_f32(x as f32),
            None => self.deserialize_any(visitor),
        }
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match special_float(self.0) {
            Some(x) => visitor.visit_f64(x),
            None => self.deserialize_any(visitor),
        }
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 char str string bytes byte_buf
        option unit unit_struct newtype_struct seq tuple tuple_struct map struct enum
        identifier ignored_any
    }
}

struct Items<'a>(std::slice::Iter<'a, Value>);

impl<'de> SeqAccess<'de> for Items<'_> {
    type Error = serde_json::Error;
    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, Self::Error> {
        self.0
            .next()
            .map(|v| seed.deserialize(Lenient(v)))
            .transpose()
    }
}

struct Fields<'a>(serde_json::map::Iter<'a>, Option<&'a Value>);

impl<'de> MapAccess<'de> for Fields<'_> {
    type Error = serde_json::Error;
    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, Self::Error> {
        match self.0.next() {
            Some((k, v)) => {
                self.1 = Some(v);
                seed.deserialize(de::value::StrDeserializer::<serde_json::Error>::new(k))
                    .map(Some)
            }
            None => Ok(None),
        }
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(
        &mut self,
        seed: V,
    ) -> Result<V::Value, Self::Error> {
        match self.1.take() {
            Some(v) => seed.deserialize(Lenient(v)),
            None => Err(de::Error::custom("a value without a key")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference frames of pydronecan for a 4-actuator ArrayCommand
    /// from node 10, transfer 3, priority 20.
    #[test]
    fn encode_matches_the_reference_and_decodes_back() {
        let e = encode(
            "uavcan.equipment.actuator.ArrayCommand",
            r#"{"commands":[{"actuator_id":1,"command_type":1,"command_value":0.25},
               {"actuator_id":2,"command_type":1,"command_value":-0.5},
               {"actuator_id":3,"command_type":1,"command_value":0.1},
               {"actuator_id":4,"command_type":1,"command_value":0.0}]}"#,
            10,
            3,
            20,
            None,
        )
        .expect("encode");
        assert_eq!(
            e.frames,
            [
                "1403F20A#60C9010100340283",
                "1403F20A#0100B80301662E23",
                "1403F20A#0401000043"
            ]
        );
        assert!(e.saturated.is_empty(), "{:?}", e.saturated);
        let mut d = Decoder::new();
        let mut out = Vec::new();
        for f in &e.frames {
            if let Some(r) = d.push(&dbc::Frame::parse(f).expect("frame"), 0.0) {
                out.push(r.expect("decodes"));
            }
        }
        assert_eq!(out.len(), 1);
        assert_eq!(out[0]["type_id"], 1010);
        assert_eq!(out[0]["fields"]["commands"][1]["command_value"], -0.5);
        assert!(d.skipped_summary().is_none());
        // a start frame alone: reported as unfinished
        d.push(&dbc::Frame::parse(&e.frames[0]).expect("frame"), 10.0);
        assert!(
            d.skipped_summary()
                .is_some_and(|s| s.contains("unfinished"))
        );
    }

    #[test]
    fn bad_requests_are_refused_and_saturation_reported() {
        let arm = "uavcan.equipment.safety.ArmingStatus";
        assert!(encode("uavcan.protocol.GetNodeInfo", "{}", 10, 0, 30, None).is_err());
        assert!(
            encode(
                "uavcan.protocol.GetNodeInfo",
                "{}",
                10,
                0,
                30,
                Some(ServicePart::Request(10))
            )
            .is_err()
        );
        assert!(encode(arm, r#"{"stat":1}"#, 10, 0, 30, None).is_err());
        assert!(encode("no.such.Type", "{}", 10, 0, 30, None).is_err());
        assert!(encode(arm, "{}", 0, 0, 30, None).is_err());
        assert!(
            encode(arm, "[255]", 10, 0, 30, None).is_err(),
            "an object, not a list"
        );
        let e = encode(
            "uavcan.protocol.NodeStatus",
            r#"{"health":4,"mode":8}"#,
            10,
            0,
            16,
            None,
        )
        .expect("encodes, saturated");
        assert_eq!(e.saturated.len(), 2, "{:?}", e.saturated);
        assert!(e.saturated[0].starts_with("health: 4"), "{:?}", e.saturated);
        // NaN as null, and floats that float16 cannot carry
        let e = encode(
            "uavcan.equipment.actuator.Status",
            r#"{"actuator_id":1,"position":0.1,"force":null,"speed":1e9}"#,
            10,
            0,
            16,
            None,
        )
        .expect("encodes");
        assert_eq!(e.saturated.len(), 1, "{:?}", e.saturated);
        assert!(e.saturated[0].starts_with("speed"), "{:?}", e.saturated);
    }
}
