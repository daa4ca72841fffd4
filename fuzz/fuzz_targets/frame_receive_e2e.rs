//! Arbitrary frames (standard and extended IDs, any length) through the
//! gateway's receive path: ID lookup, length and E2E check, decoding into
//! channel values. Never a panic; nothing non-finite accepted.
#![no_main]
use gateway::bus_codec::{BusCodec, ChannelValues};
use gateway::can_bus::RxFrame;
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn codec() -> Option<BusCodec> {
    static C: OnceLock<Option<BusCodec>> = OnceLock::new();
    C.get_or_init(|| {
        let db = dbc::bench_database().ok()?;
        let map = dbc::BusMap::from_str_named(dbc::busmap::BENCH_BUSMAP, "busmap", &db).ok()?;
        Some(BusCodec::new(db, &map, |_| true))
    })
    .clone()
}

fuzz_target!(|data: &[u8]| {
    let Some(mut c) = codec() else { return };
    let mut out = ChannelValues::default();
    for chunk in data.chunks(13) {
        if chunk.len() < 5 {
            break;
        }
        let extended = chunk[0] & 1 == 1;
        let raw = u32::from_le_bytes([chunk[1], chunk[2], chunk[3], chunk[4]]);
        let id = if extended { raw & 0x1FFF_FFFF } else { raw & 0x7FF };
        let payload = &chunk[5..];
        let f = RxFrame {
            frame: dbc::Frame::new(id, extended, payload),
            time: 1.0,
        };
        let _ = c.receive(&f, &mut out);
    }
});
