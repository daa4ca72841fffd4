//! candump -L lines through the line parser and the replay (E2E check,
//! metrics, smoothness): never a panic, whatever the log holds.
#![no_main]
use gateway::candump_log::{Replayer, parse_line};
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
    let Ok(mut r) = Replayer::new(db, 60.0) else { return };
    for (n, line) in text.lines().enumerate() {
        if let Ok(l) = parse_line(line, "fuzz", n + 1) {
            r.skip(&l);
        }
    }
    let _ = r.finish();
});
