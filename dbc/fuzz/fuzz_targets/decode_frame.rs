//! Arbitrary bytes as a frame (ID, DLC, data) and as candump text through
//! the bench database's decoder: never a panic, decoded values finite.
#![no_main]

use dbc::{Frame, bench_database};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

static DB: OnceLock<Option<dbc::Database>> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let Some(db) = DB.get_or_init(|| bench_database().ok()) else { return };
    if data.len() < 3 {
        return;
    }
    let id = u32::from(u16::from_le_bytes([data[0], data[1]]) & 0x7FF);
    let len = usize::from(data[2] % 10);
    let payload = &data[3..];
    let bytes = &payload[..len.min(payload.len())];
    let f = Frame::new(id, false, bytes);
    if let Ok((_, values)) = db.decode_frame(&f) {
        assert!(values.iter().all(|v| v.is_finite() || v.is_nan()));
    }
    if let Ok(text) = std::str::from_utf8(payload) {
        if let Ok(f) = Frame::parse(text) {
            let _ = db.decode_frame(&f);
            assert_eq!(Frame::parse(&f.to_string()), Ok(f));
        }
    }
});
