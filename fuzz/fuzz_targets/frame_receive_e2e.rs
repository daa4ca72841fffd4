//! Arbitrary frames (standard and extended IDs, any length) through the
//! gateway's receive path: ID lookup, length and E2E check, decoding into
//! channel values. Never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    gateway::fuzz_harness::frame_receive_e2e(data);
});
