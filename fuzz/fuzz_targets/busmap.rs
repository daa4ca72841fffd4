//! A bus map (TOML) against the bench DBC: an error naming the entry, or a
//! map, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    gateway::fuzz_harness::busmap(data);
});
