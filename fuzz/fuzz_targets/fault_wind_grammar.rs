//! The `--fault` and `--wind` grammars: an error naming the grammar, or a
//! valid configuration, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = text.parse::<plant_sim::Fault>();
    if let Ok(w) = text.parse::<plant_sim::WindConfig>() {
        assert!(w.steady_ned.iter().all(|v| v.is_finite()));
    }
});
