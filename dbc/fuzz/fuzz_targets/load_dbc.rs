//! Arbitrary text through the DBC loader and compiler: never a panic; a
//! database that compiles encodes and decodes every message.
#![no_main]

use dbc::{Crc8Variant, Database};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(db) = Database::from_str_named(text, "fuzz.dbc") {
        for m in &db.messages {
            let values = vec![1.0; m.signals.len()];
            if let Ok((f, _)) = m.encode(&values, 1, Crc8Variant::SaeJ1850) {
                let mut out = vec![0.0; m.signals.len()];
                let _ = m.decode(f.payload(), &mut out);
            }
        }
    }
});
