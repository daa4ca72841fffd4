//! Measures the Markov parameters of the loop that each u_ω law sees: from
//! a normalised rate-loop command (one control step of 4 ms) to the
//! measured body rate, through the servo model (transport delay, lag, slew)
//! and the sensors, at the 250 Hz control rate.
//!
//! Two open-loop flights from the same trim with the same seed are flown;
//! one gets a pulse of `AMPLITUDE` on one axis at step `K0`. Their
//! difference (sensor noise cancels exactly) divided by the amplitude is
//! the impulse response h_i = Δω_(k0+i)/Δu_(k0); from u to z = ω_s − ω_m
//! it is −h_i. It also prints the frequency response of the measured loop
//! and of candidate filters G_f, because RCAC needs the phase of G_f to
//! stay within ±90° of the loop's where the loop has gain.
//!
//! ```sh
//! cargo run --release -p gateway --example loop_markov_parameters
//! ```

use plant_sim::plant::PlantConfig;
use plant_sim::sensors::SensorParams;
use plant_sim::trim::trim_level;
use plant_sim::{Plant, SurfaceCommands};

const AMPLITUDE: f64 = 0.05;
const K0: usize = 50;
const STEPS: usize = 450;
const TICKS_PER_CONTROL: usize = 4;

fn run(axis: Option<usize>) -> Vec<[f64; 3]> {
    let mut cfg = PlantConfig::aerosonde(1);
    cfg.sensors = SensorParams::noiseless();
    cfg.command_timeout = 100.0;
    let max = 30f64.to_radians();
    let trim = match trim_level(&cfg.airframe, 22.0, 100.0) {
        Ok(t) => t,
        Err(e) => panic!("trim: {e}"),
    };
    let mut p = match Plant::new_in_flight(cfg, trim.state, trim.surfaces(), trim.throttle) {
        Ok(p) => p,
        Err(e) => panic!("plant: {e}"),
    };
    let s = trim.surfaces();
    let base = SurfaceCommands {
        left_aileron: s.left_aileron,
        right_aileron: s.right_aileron,
        elevator: s.elevator,
        rudder: s.rudder,
        throttle: trim.throttle,
    };
    let mut out = Vec::with_capacity(STEPS);
    for k in 0..STEPS {
        out.push(p.sensors().ahrs.rates);
        let mut c = base;
        if k == K0 {
            let a = AMPLITUDE * max;
            match axis {
                Some(0) => {
                    c.left_aileron += a;
                    c.right_aileron -= a;
                }
                Some(1) => c.elevator -= a,
                Some(2) => c.rudder -= a,
                _ => {}
            }
        }
        p.set_commands(&c);
        for _ in 0..TICKS_PER_CONTROL {
            p.step();
        }
    }
    out
}

fn response(h: &[f64], w: f64) -> (f64, f64) {
    // H(e^{jw}) = Σ h_i e^{-j w i}, i from 1
    let (mut re, mut im) = (0.0, 0.0);
    for (i, v) in h.iter().enumerate() {
        let a = w * (i + 1) as f64;
        re += v * a.cos();
        im -= v * a.sin();
    }
    ((re * re + im * im).sqrt(), im.atan2(re).to_degrees())
}

fn main() {
    let reference = run(None);
    let names = ["roll (p)", "pitch (q)", "yaw (r)"];
    for (axis, name) in names.iter().enumerate() {
        let pulsed = run(Some(axis));
        // Markov parameters from u (at K0) to z = ω_s − ω_m: −Δω/Δu.
        let h: Vec<f64> = (K0 + 1..STEPS)
            .map(|k| -(pulsed[k][axis] - reference[k][axis]) / AMPLITUDE)
            .collect();
        println!("{name}: Markov parameters u → z, H_1 … H_32 (per unit command):");
        let line: Vec<String> = h.iter().take(32).map(|v| format!("{v:.4}")).collect();
        println!("  [{}]", line.join(", "));
        let sum: f64 = h.iter().sum();
        println!("  sum over {} steps: {sum:+.3}", h.len());
        println!(
            "  frequency response of the loop ({} steps) and of candidate filters:",
            h.len()
        );
        println!(
            "     f (Hz) | loop |H| phase | σ/q σ=-1 phase | 8 taps |H| phase | 32 taps |H| phase"
        );
        for f in [0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0] {
            let w = 2.0 * std::f64::consts::PI * f * 0.004;
            let (g, ph) = response(&h, w);
            let (_, ph1) = response(&[-1.0], w);
            let (g8, ph8) = response(&h[..8], w);
            let (g32, ph32) = response(&h[..32], w);
            println!(
                "     {f:6.1} | {g:7.3} {ph:7.1}° | {ph1:7.1}° | {g8:6.3} {ph8:7.1}° | {g32:6.3} {ph32:7.1}°"
            );
        }
    }
}
