//! `hil actuator-test`: like PX4's actuator test and ArduPilot's servo
//! test, on a real airframe's CAN bus. One surface at a time moves in
//! slow ramps inside its calibrated limits (the others held at trim, the
//! ESC held disarmed at zero); its feedback is read back through the
//! profile's calibration, and each surface is reported: is its feedback
//! live, does it follow the command's sign, what range it reached, and
//! how far it lags. It refuses to start while the ESC reports armed or
//! another node is commanding the servos.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use dbc::{Channel, Surface};
use serde::Serialize;

use super::{ids_of, open_can};
use crate::bus::codec::{BusCodec, ChannelValues, RxOutcome, is_command};
use crate::bus::port::CanPort;
use crate::error::GatewayError;
use crate::profile::Profile;
use crate::rt::cycle::{self, LoopEnd};

/// The test's cycle (s): 200 Hz, 5 ms resolution of the lag.
const PERIOD: f64 = 0.005;
/// How long the bus is watched before anything moves (s).
const LISTEN: f64 = 0.6;
/// Hold at each end of a ramp (s).
const HOLD: f64 = 0.4;
/// Feedback older than this is not live (s).
const FEEDBACK_TIMEOUT: f64 = 0.2;
/// Longest lag searched (s).
const MAX_LAG: f64 = 0.5;

/// What to move.
#[derive(Debug, Clone)]
pub struct ActuatorTestOptions {
    /// CAN interface.
    pub can: String,
    /// The airframe.
    pub profile: Profile,
    /// The surfaces to test, in order (empty: all four).
    pub surfaces: Vec<Surface>,
    /// Move to this deflection (rad) and back instead of the full sweep
    /// (with one surface).
    pub target: Option<f64>,
    /// Ramp rate (rad/s), capped by each surface's rate limit.
    pub ramp_rate: f64,
    /// Share of each limit the sweep reaches (0..1].
    pub fraction: f64,
    /// Set to stop: surfaces back to trim, then the test ends.
    pub stop: Arc<AtomicBool>,
}

/// Whether the feedback follows the command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DirectionVerdict {
    /// Feedback moves with the command's sign.
    Follows,
    /// Feedback moves against it: reversed servo, calibration or DBC sign.
    Reversed,
    /// Feedback did not move (less than a tenth of the command).
    NoMotion,
    /// No feedback arrived.
    NoFeedback,
}

/// One surface's result.
#[derive(Debug, Clone, Serialize)]
pub struct SurfaceReport {
    /// The surface.
    pub surface: String,
    /// Share of the test's cycles with live feedback.
    pub feedback_live: f64,
    /// Does the feedback follow the command's sign.
    pub direction: DirectionVerdict,
    /// Deflections commanded, lowest and highest (deg).
    pub commanded_deg: [f64; 2],
    /// Deflections the feedback reported, lowest and highest (deg).
    pub reached_deg: [f64; 2],
    /// Delay that best aligns the feedback with the command (ms).
    pub lag_ms: Option<f64>,
    /// RMS of feedback − command after removing the lag (deg).
    pub rms_error_deg: Option<f64>,
}

impl SurfaceReport {
    /// Whether this surface passed: live feedback that follows.
    pub fn ok(&self) -> bool {
        self.direction == DirectionVerdict::Follows && self.feedback_live >= 0.9
    }
}

/// The whole test.
#[derive(Debug, Clone, Serialize)]
pub struct ActuatorTestReport {
    /// Per surface, in test order.
    pub surfaces: Vec<SurfaceReport>,
    /// The test was stopped before the end.
    pub stopped: bool,
    /// What the test could not check, e.g. no ESC telemetry heard.
    pub warnings: Vec<String>,
}

/// The command of one surface over time: 0 → `hi` → `lo` → 0 at `rate`,
/// holding `HOLD` at each end; `None` once done.
fn waveform(t: f64, lo: f64, hi: f64, rate: f64) -> Option<f64> {
    let legs = [
        (0.0, hi),
        (hi, hi),
        (hi, lo),
        (lo, lo),
        (lo, 0.0),
        (0.0, 0.0),
    ];
    let mut t0 = 0.0;
    for (a, b) in legs {
        let d = if a == b { HOLD } else { (b - a).abs() / rate };
        if t < t0 + d {
            let f = if d > 0.0 { (t - t0) / d } else { 1.0 };
            return Some(a + (b - a) * f);
        }
        t0 += d;
    }
    None
}

/// One recorded cycle of the surface under test.
#[derive(Debug, Clone, Copy)]
struct Sample {
    cmd: f64,
    fb: f64,
    live: bool,
}

/// Runs the test; surfaces are left at trim and the ESC disarmed however
/// it ends.
pub fn run_actuator_test(o: &ActuatorTestOptions) -> Result<ActuatorTestReport, GatewayError> {
    let p = &o.profile;
    let surfaces = if o.surfaces.is_empty() {
        Surface::ALL.to_vec()
    } else {
        o.surfaces.clone()
    };
    // Listen to everything: feedback, ESC status, and anyone else's commands.
    let mut ids = ids_of(p, false);
    ids.extend(ids_of(p, true));
    let mut port = open_can(&o.can, &ids)?;
    let d = p.dbc()?;
    let mut codec = BusCodec::new(d.db.clone(), &d.map, |c| !is_command(c));
    let cmd_msgs = codec.messages_with(is_command);
    let mut rx = ChannelValues::default();
    let mut tx = ChannelValues::default();
    let cal = p.calibration;
    let mut foreign_commands = 0u64;
    let mut samples: Vec<Sample> = Vec::with_capacity(8192);
    let mut reports = Vec::new();
    let mut phase = 0usize; // 0: listen; 1..=n: surface i−1; n+1: back to trim
    let mut phase_t0 = 0.0;
    let n = surfaces.len();
    let mut refusal: Option<String> = None;
    let mut warnings = Vec::new();
    let (_, end) = cycle::run(PERIOD, &o.stop, |tick| {
        let now = tick.now;
        while let Some(f) = port.recv() {
            if let RxOutcome::Ignored(i) = codec.receive(&f, &mut rx)
                && cmd_msgs.contains(&i)
            {
                foreign_commands += 1;
            }
        }
        let t = tick.elapsed - phase_t0;
        // Every cycle commands every surface: the one under test, the
        // others at trim; the ESC at zero and disarmed.
        let mut deflection = [0.0; 4];
        if phase == 0 {
            if t >= LISTEN {
                if let Some(why) = refuse(&rx, now, foreign_commands, p) {
                    refusal = Some(why);
                    return ControlFlow::Break(());
                }
                warnings.extend(esc_unheard(&rx, p));
                phase = 1;
                phase_t0 = tick.elapsed;
                samples.clear();
            }
            // nothing is commanded while listening
            return ControlFlow::Continue(());
        }
        if phase <= n {
            let s = surfaces[phase - 1];
            let c = &cal[s.index()];
            let rate = o.ramp_rate.min(c.max_rate);
            let (lo, hi) = match o.target {
                Some(d) if d >= 0.0 => (0.0, d),
                Some(d) => (d, 0.0),
                None => (c.min * o.fraction, c.max * o.fraction),
            };
            match waveform(t, lo, hi, rate) {
                Some(d) => {
                    deflection[s.index()] = d;
                    let age = now - rx.time(s.position());
                    samples.push(Sample {
                        cmd: d,
                        fb: c.surface_of_feedback(rx.get(s.position())),
                        live: age <= FEEDBACK_TIMEOUT,
                    });
                }
                None => {
                    reports.push(report(s, &samples));
                    samples.clear();
                    phase += 1;
                    phase_t0 = tick.elapsed;
                }
            }
        } else if t > HOLD {
            return ControlFlow::Break(());
        }
        send(
            &mut port, &mut codec, &cmd_msgs, &mut tx, &cal, deflection, now,
        );
        ControlFlow::Continue(())
    });
    // Stopped or done: surfaces at trim, ESC at zero, disarmed.
    let now = crate::rt::clock::monotonic();
    if phase > 0 {
        for _ in 0..3 {
            send(
                &mut port, &mut codec, &cmd_msgs, &mut tx, &cal, [0.0; 4], now,
            );
        }
    }
    if let Some(why) = refusal {
        return Err(GatewayError::Refused(why));
    }
    Ok(ActuatorTestReport {
        surfaces: reports,
        stopped: matches!(end, LoopEnd::Stopped),
        warnings,
    })
}

/// A warning when the bus map routes ESC telemetry but none was heard.
fn esc_unheard(rx: &ChannelValues, p: &Profile) -> Option<String> {
    let esc = [Channel::EscStatus, Channel::EscRpm];
    (esc
        .iter()
        .any(|c| p.dbc().is_ok_and(|d| d.map.route(*c).is_some()))
        && esc.iter().all(|c| rx.time(*c) == f64::NEG_INFINITY))
    .then(|| {
        format!(
            "no ESC telemetry heard in {LISTEN} s: the test cannot confirm the ESC is disarmed (is it powered?)"
        )
    })
}

/// Why the test may not move anything, if it may not.
fn refuse(rx: &ChannelValues, now: f64, foreign: u64, p: &Profile) -> Option<String> {
    let fresh = |c: Channel| now - rx.time(c) <= FEEDBACK_TIMEOUT;
    if p.dbc()
        .is_ok_and(|d| d.map.route(Channel::EscStatus).is_some())
        && fresh(Channel::EscStatus)
        && (rx.get(Channel::EscStatus) as u32) & 1 != 0
    {
        return Some(
            "the ESC reports armed: disarm it (stop the gateway) before an actuator test".into(),
        );
    }
    if fresh(Channel::EscRpm) && rx.get(Channel::EscRpm) > 100.0 {
        return Some(format!(
            "the motor turns at {:.0} rpm: stop it before an actuator test",
            rx.get(Channel::EscRpm)
        ));
    }
    if foreign > 0 {
        return Some(format!(
            "another node is commanding the servos ({foreign} command frames in {LISTEN} s): stop it (a running `hil gateway`?) before an actuator test"
        ));
    }
    None
}

/// Sends one cycle's commands: `deflection` per surface (rad), ESC at
/// zero and disarmed.
fn send(
    port: &mut impl CanPort,
    codec: &mut BusCodec,
    cmd_msgs: &[usize],
    tx: &mut ChannelValues,
    cal: &crate::profile::calibration::Calibration,
    deflection: [f64; 4],
    now: f64,
) {
    for s in Surface::ALL {
        tx.set(
            s.command(),
            cal[s.index()].to_servo(deflection[s.index()]),
            now,
        );
    }
    tx.set(Channel::CmdThrottle, 0.0, now);
    tx.set(Channel::CmdEscArm, 0.0, now);
    for &m in cmd_msgs {
        if let Some(f) = codec.encode(m, tx) {
            port.send(&f, now);
        }
    }
}

/// The verdict on one surface from its recorded cycles.
fn report(s: Surface, samples: &[Sample]) -> SurfaceReport {
    let n = samples.len().max(1) as f64;
    let live = samples.iter().filter(|x| x.live).count() as f64 / n;
    let deg = f64::to_degrees;
    let minmax = |f: &dyn Fn(&Sample) -> f64| {
        samples
            .iter()
            .filter(|x| x.live)
            .map(f)
            .fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], v| {
                [lo.min(deg(v)), hi.max(deg(v))]
            })
    };
    let commanded = minmax(&|x| x.cmd);
    let reached = minmax(&|x| x.fb);
    let cmd_span = samples.iter().map(|x| x.cmd.abs()).fold(0.0, f64::max);
    let fb_span = samples
        .iter()
        .filter(|x| x.live)
        .map(|x| x.fb.abs())
        .fold(0.0, f64::max);
    let dot: f64 = samples
        .iter()
        .filter(|x| x.live)
        .map(|x| x.cmd * x.fb)
        .sum();
    let direction = if live == 0.0 {
        DirectionVerdict::NoFeedback
    } else if fb_span < 0.1 * cmd_span {
        DirectionVerdict::NoMotion
    } else if dot > 0.0 {
        DirectionVerdict::Follows
    } else {
        DirectionVerdict::Reversed
    };
    let sign = if direction == DirectionVerdict::Reversed {
        -1.0
    } else {
        1.0
    };
    // The lag: the delay k·PERIOD that best aligns fb(t) with cmd(t − k·PERIOD).
    let (lag_ms, rms) = if matches!(
        direction,
        DirectionVerdict::Follows | DirectionVerdict::Reversed
    ) {
        let max_k = (MAX_LAG / PERIOD) as usize;
        (0..=max_k.min(samples.len().saturating_sub(2)))
            .filter_map(|k| {
                let pairs = samples[k..]
                    .iter()
                    .zip(samples)
                    .filter(|(fb, _)| fb.live)
                    .map(|(fb, cmd)| (sign * fb.fb - cmd.cmd).powi(2));
                let (sum, count) = pairs.fold((0.0, 0usize), |(s, c), e| (s + e, c + 1));
                (count > 0).then(|| (k, (sum / count as f64).sqrt()))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or((None, None), |(k, e)| {
                (Some(k as f64 * PERIOD * 1000.0), Some(deg(e)))
            })
    } else {
        (None, None)
    };
    SurfaceReport {
        surface: s.name().to_string(),
        feedback_live: live,
        direction,
        commanded_deg: commanded,
        reached_deg: reached,
        lag_ms,
        rms_error_deg: rms,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_waveform_ramps_to_each_limit_and_back() {
        let (lo, hi, rate) = (-0.2, 0.3, 0.5);
        assert_eq!(waveform(0.0, lo, hi, rate), Some(0.0));
        let top = 0.3 / 0.5;
        assert!((waveform(top, lo, hi, rate).expect("on") - hi).abs() < 1e-9);
        let bottom = top + HOLD + 0.5 / 0.5 + HOLD * 0.5;
        assert!((waveform(bottom, lo, hi, rate).expect("on") - lo).abs() < 1e-9);
        let total = top + HOLD + 1.0 + HOLD + 0.4 + HOLD;
        assert!(waveform(total + 1e-6, lo, hi, rate).is_none());
        let max = (0..2000)
            .filter_map(|k| waveform(k as f64 * 0.005, lo, hi, rate))
            .fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(max <= 0.3 + 1e-12, "inside the limits");
    }

    fn track(sign: f64, delay: usize, moves: bool) -> Vec<Sample> {
        let cmds: Vec<f64> = (0..800)
            .filter_map(|k| waveform(k as f64 * PERIOD, -0.3, 0.3, 0.5))
            .collect();
        (0..cmds.len())
            .map(|k| Sample {
                cmd: cmds[k],
                fb: if moves {
                    sign * cmds[k.saturating_sub(delay)]
                } else {
                    0.001
                },
                live: true,
            })
            .collect()
    }

    #[test]
    fn direction_range_and_lag_are_measured() {
        let r = report(Surface::Elevator, &track(1.0, 8, true));
        assert_eq!(r.direction, DirectionVerdict::Follows);
        assert_eq!(r.lag_ms, Some(40.0));
        assert!((r.reached_deg[1] - 0.3f64.to_degrees()).abs() < 0.01);
        assert!(r.ok());
        let r = report(Surface::Elevator, &track(-1.0, 4, true));
        assert_eq!(r.direction, DirectionVerdict::Reversed);
        assert_eq!(r.lag_ms, Some(20.0));
        assert!(!r.ok());
        let r = report(Surface::Rudder, &track(1.0, 0, false));
        assert_eq!(r.direction, DirectionVerdict::NoMotion);
        let mut dead = track(1.0, 0, true);
        dead.iter_mut().for_each(|s| s.live = false);
        assert_eq!(
            report(Surface::Rudder, &dead).direction,
            DirectionVerdict::NoFeedback
        );
    }
}
