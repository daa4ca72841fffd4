//! Property tests: every type survives decode → encode → decode, and no
//! sequence of frames panics the reassembler or the decoders.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test helpers panic on a broken oracle

use dronecan_codec::dsdl::{TYPES, TypeKind, decode_any, info_by_id};
use dronecan_codec::{
    AnyValue, BitWriter, CanFrame, Part, Reassembler, TransferHeader, TransferKind, for_each_frame,
};
use proptest::prelude::*;

fn parts() -> Vec<(&'static str, Part)> {
    let mut v = Vec::new();
    for t in TYPES {
        match t.kind {
            TypeKind::Message => v.push((t.name, Part::Message)),
            TypeKind::Service => {
                v.push((t.name, Part::Request));
                v.push((t.name, Part::Response));
            }
        }
    }
    v
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Whatever bytes decode as a type encode to a payload that decodes to
    /// the same value and encodes to the same bytes again. A float16 or
    /// float32 infinity is the exception of the first pass: encoding
    /// saturates it to the largest finite value (as DSDL's saturated cast
    /// and pydronecan do), so from then on the value is fixed.
    #[test]
    fn every_type_round_trips(bytes in proptest::collection::vec(any::<u8>(), 0..400), pick in any::<usize>()) {
        let all = parts();
        let (name, part) = all[pick % all.len()];
        if let Ok(v1) = AnyValue::decode_named(name, part, &bytes) {
            let mut w = BitWriter::new();
            v1.encode(&mut w);
            let p1 = w.bytes().to_vec();
            let v2 = AnyValue::decode_named(name, part, &p1).expect("our own payload decodes");
            v2.encode(&mut w);
            prop_assert_eq!(&p1, &w.bytes().to_vec());
            let (j1, j2) = (serde_json::to_string(&v1).ok(), serde_json::to_string(&v2).ok());
            let v3 = AnyValue::decode_named(name, part, &p1).expect("decodes again");
            prop_assert_eq!(&j2, &serde_json::to_string(&v3).ok());
            // Non-finite values print as null; only those may change.
            let saturated = j1.as_deref().is_some_and(|j| j.contains("null"));
            prop_assert!(j1 == j2 || saturated, "{:?} != {:?}", j1, j2);
        }
    }

    /// Encoded into frames and reassembled, a payload comes back unchanged.
    #[test]
    fn transfers_survive_the_transport(payload in proptest::collection::vec(any::<u8>(), 0..300),
                                       tid in 0u8..32, prio in 0u8..32, node in 1u8..128) {
        let h = TransferHeader { priority: prio, data_type_id: 1063, kind: TransferKind::Message, source_node: node };
        let mut frames = Vec::new();
        for_each_frame(&h, tid, &payload, 0xCA41_E700_0F37_435F, |f| frames.push(f));
        let mut r = Reassembler::new();
        let mut out = None;
        for f in &frames {
            if let Some(t) = r.push(f, true, 0.0, |_| Some(0xCA41_E700_0F37_435F)) {
                out = Some((t.header, t.transfer_id, t.payload.to_vec()));
            }
        }
        prop_assert_eq!(out, Some((h, tid, payload)));
    }

    /// Arbitrary frames (IDs, lengths, tails, standard or extended) never
    /// panic; every frame is counted once.
    #[test]
    fn arbitrary_frames_never_panic(frames in proptest::collection::vec(
        (any::<u32>(), any::<bool>(), proptest::collection::vec(any::<u8>(), 0..=8)), 0..200)) {
        let mut r = Reassembler::new();
        for (k, (id, ext, data)) in frames.iter().enumerate() {
            // few IDs, so that frames meet in the same sessions
            let id = if k % 2 == 0 { id & 0x1F03_F20A } else { *id };
            let f = CanFrame::new(id, data);
            if let Some(t) = r.push(&f, *ext, k as f64 * 0.01, |h| info_by_id(h.kind, h.data_type_id).map(|i| i.signature)) {
                let _ = decode_any(t.header.kind, t.header.data_type_id, t.payload);
            }
        }
        prop_assert_eq!(r.counters().frames, frames.len() as u64);
    }
}
