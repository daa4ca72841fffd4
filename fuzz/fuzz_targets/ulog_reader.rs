//! The ULog reader on arbitrary bytes: an error or a parse, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    gateway::fuzz_harness::ulog_reader(data);
});
