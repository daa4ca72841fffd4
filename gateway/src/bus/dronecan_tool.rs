//! `hil dronecan`: DroneCAN frames → one JSON object per completed
//! transfer, and a JSON value → the frames of its transfer. The frames go
//! through the same reassembler and codec as the gateway's.

use dronecan_codec::dsdl::{decode_any, info_by_id, info_by_name};
use dronecan_codec::{
    AnyValue, BitWriter, CanFrame, Part, Reassembler, RxCounters, TransferHeader, TransferKind,
    for_each_frame,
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

    /// One frame (`extended`: a 29-bit ID) received at `time` (s); the
    /// JSON object of the transfer it completes, if any, or the error of a
    /// transfer that does not decode as its type.
    pub fn push(&mut self, f: &dbc::Frame, time: f64) -> Option<Result<Value, String>> {
        let frame = CanFrame::new(f.id, f.payload());
        let t = self.reasm.push(&frame, f.extended, time, |h| {
            info_by_id(h.kind, h.data_type_id).map(|i| i.signature)
        })?;
        let h = t.header;
        let (name, service) = match h.kind {
            TransferKind::Request { dest } => (true, json!({"dest_node": dest, "request": true})),
            TransferKind::Response { dest } => (true, json!({"dest_node": dest, "request": false})),
            _ => (false, Value::Null),
        };
        let _ = name;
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
}

/// A summary of what was skipped, or `None` when nothing was.
pub fn skipped_summary(c: &RxCounters, decode_errors: u64) -> Option<String> {
    let parts: Vec<String> = [
        (c.crc_errors, "bad transfer CRC"),
        (c.toggle_errors, "wrong toggle bit"),
        (c.missing_start, "no start frame"),
        (c.repeated_transfer_id, "repeated transfer ID"),
        (c.incomplete, "incomplete"),
        (c.too_long, "too long"),
        (decode_errors, "payload does not decode"),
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

/// Which half of a service an encode is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServicePart {
    /// A request to `dest`.
    Request(u8),
    /// A response to `dest`.
    Response(u8),
}

/// The frames (`ID#DATA`, 8-digit IDs) of a transfer of `type_name`
/// holding `fields` (JSON; missing fields are zero, unknown ones refused).
pub fn encode(
    type_name: &str,
    fields: &str,
    node_id: u8,
    transfer_id: u8,
    priority: u8,
    service: Option<ServicePart>,
) -> Result<Vec<String>, String> {
    let info = info_by_name(type_name).ok_or_else(|| {
        format!(
            "unknown DroneCAN type `{type_name}` (known: {})",
            dronecan_codec::dsdl::known_names()
        )
    })?;
    let (kind, part) = match (info.kind, service) {
        (dronecan_codec::TypeKind::Message, None) => (TransferKind::Message, Part::Message),
        (dronecan_codec::TypeKind::Message, Some(_)) => {
            return Err(format!(
                "{type_name} is a message: --request/--response are for services"
            ));
        }
        (dronecan_codec::TypeKind::Service, Some(ServicePart::Request(dest))) => {
            (TransferKind::Request { dest }, Part::Request)
        }
        (dronecan_codec::TypeKind::Service, Some(ServicePart::Response(dest))) => {
            (TransferKind::Response { dest }, Part::Response)
        }
        (dronecan_codec::TypeKind::Service, None) => {
            return Err(format!(
                "{type_name} is a service: give --request DEST or --response DEST (the destination node ID)"
            ));
        }
    };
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
    let mut de = serde_json::Deserializer::from_str(fields);
    let value = AnyValue::from_json_named(type_name, part, &mut de)
        .map_err(|e| e.to_string())?
        .map_err(|e| format!("{type_name}: {e}"))?;
    de.end().map_err(|e| format!("{type_name}: {e}"))?;
    let mut w = BitWriter::new();
    value.encode(&mut w);
    let mut out = Vec::new();
    for_each_frame(&h, transfer_id, w.bytes(), info.signature, |f| {
        let data: String = f.payload().iter().map(|b| format!("{b:02X}")).collect();
        out.push(format!("{:08X}#{data}", f.id));
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference frames of pydronecan for a 4-actuator ArrayCommand
    /// from node 10, transfer 3, priority 20.
    #[test]
    fn encode_matches_the_reference_and_decodes_back() {
        let frames = encode(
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
            frames,
            [
                "1403F20A#60C9010100340283",
                "1403F20A#0100B80301662E23",
                "1403F20A#0401000043"
            ]
        );
        let mut d = Decoder::new();
        let mut out = Vec::new();
        for f in &frames {
            if let Some(r) = d.push(&dbc::Frame::parse(f).expect("frame"), 0.0) {
                out.push(r.expect("decodes"));
            }
        }
        assert_eq!(out.len(), 1);
        assert_eq!(out[0]["type_id"], 1010);
        assert_eq!(out[0]["fields"]["commands"][1]["command_value"], -0.5);
        assert!(encode("uavcan.protocol.GetNodeInfo", "{}", 10, 0, 30, None).is_err());
        assert!(
            encode(
                "uavcan.equipment.safety.ArmingStatus",
                r#"{"stat":1}"#,
                10,
                0,
                30,
                None
            )
            .is_err()
        );
        assert!(encode("no.such.Type", "{}", 10, 0, 30, None).is_err());
        assert!(encode("uavcan.equipment.safety.ArmingStatus", "{}", 0, 0, 30, None).is_err());
    }
}
