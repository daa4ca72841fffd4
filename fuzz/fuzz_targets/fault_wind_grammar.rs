//! The `--fault` and `--wind` grammars: an error naming the grammar, or a
//! valid configuration, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    gateway::fuzz_harness::fault_wind_grammar(data);
});
