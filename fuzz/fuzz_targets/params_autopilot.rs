//! A parameter file, then one second of autopilot steps (250 at 4 ms) on
//! measurements drawn from the same input: validation must reject every
//! file that could make a control step panic (an inverted clamp, …).
#![no_main]
use controller::{Autopilot, AutopilotParams, Measurements, Ne};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let split = data.iter().position(|b| *b == 0).unwrap_or(data.len());
    let (toml, rest) = data.split_at(split);
    let Ok(text) = std::str::from_utf8(toml) else { return };
    let Ok(params) = AutopilotParams::from_toml_str(text) else { return };
    let Ok(mission) = gateway::scenario::paper_mission() else { return };
    let Ok(mut ap) = Autopilot::new(params, mission) else { return };
    let byte = |i: usize| rest.get(i % rest.len().max(1)).copied().unwrap_or(0) as f64;
    for k in 0..250usize {
        let x = |j: usize| (byte(k * 7 + j) - 128.0) / 64.0;
        let m = Measurements {
            roll: x(0),
            pitch: x(1),
            yaw: x(2),
            rates: controller::BodyRates {
                p: x(3),
                q: x(4),
                r: x(5),
            },
            ias: 22.0 + 10.0 * x(6),
            tas: 22.0 + 10.0 * x(6),
            accel_x: x(7),
            position: Ne::new(100.0 * x(8), 100.0 * x(9)),
            altitude: 20.0 + 10.0 * x(10),
            velocity: Ne::new(22.0, x(11)),
            climb_rate: x(12),
        };
        let a = ap.step(&m, 0.004);
        assert!(a.left_aileron.is_finite() && a.throttle.is_finite());
    }
});
