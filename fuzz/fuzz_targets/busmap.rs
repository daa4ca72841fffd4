//! A bus map (TOML) against the bench DBC: an error naming the entry, or a
//! map, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

/// The bench database, parsed once (not per run).
fn db() -> Option<&'static dbc::Database> {
    static DB: OnceLock<Option<dbc::Database>> = OnceLock::new();
    DB.get_or_init(|| dbc::bench_database().ok()).as_ref()
}

fuzz_target!(|data: &[u8]| {
    let Some(db) = db() else { return };
    let text = String::from_utf8_lossy(data);
    let _ = dbc::BusMap::from_str_named(&text, "fuzz.toml", db);
});
