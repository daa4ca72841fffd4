//! candump -L lines through the line parser and the replay (E2E check,
//! metrics, smoothness): never a panic, whatever the log holds.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    gateway::fuzz_harness::candump_replay(data);
});
