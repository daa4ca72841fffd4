//! A parameter file, then one second of autopilot steps on measurements
//! drawn from the same input: validation must reject every file that could
//! make a control step panic (an inverted clamp, …).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = gateway::fuzz_harness::params_autopilot(data);
});
