//! The gateway's logger thread: drains the control thread's cycle
//! records and frames, computes the metrics, publishes zenoh telemetry,
//! prints progress and streams the flight logs. It runs at normal
//! priority and may allocate, block and log; the control thread never
//! waits for it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use super::gateway::{CycleRecord, GatewayOptions};
use crate::bus::port::RxFrame;
use crate::error::GatewayError;
use crate::out::flight_logs::FlightLogs;
use crate::record::FlightRecord;
use crate::sim::metrics::MetricAccumulator;
use crate::telemetry::mavlink::{MavlinkStats, MavlinkTelemetry};
use crate::telemetry::publisher::{StatsView, TelemetryPublisher};

/// Records kept for the flight logs: one in this many (250 Hz → 50 Hz).
const LOG_EVERY: u64 = 5;

/// What the logger drains and writes.
pub struct LoggerInput<'a> {
    /// The streaming flight logs.
    pub logs: FlightLogs,
    /// Every frame the control thread received or sent.
    pub frames: rtrb::Consumer<RxFrame>,
    /// One record per control cycle.
    pub records: rtrb::Consumer<CycleRecord>,
    /// The run's options.
    pub opts: &'a GatewayOptions,
    /// The mission flown (a copy of the autopilot's), for the path error.
    pub mission: controller::Mission,
    /// The ground-station link, fed from this thread (None: off).
    pub mavlink: Option<MavlinkTelemetry>,
    /// Set when the control thread has ended: drain, then stop.
    pub done: &'a AtomicBool,
}

/// What the logger hands back.
pub struct LoggerEnd {
    /// The metrics accumulated from the gateway's measurements.
    pub metrics: MetricAccumulator,
    /// Time of the last record (s since the loop started).
    pub last_t: f64,
    /// What the ground-station link did (None: off, or its thread failed,
    /// which is then said on stderr).
    pub mavlink: Option<MavlinkStats>,
    /// Whether every log was written and flushed.
    pub result: Result<(), GatewayError>,
}

/// The logger's state while it drains.
struct Logger<'a> {
    opts: &'a GatewayOptions,
    logs: FlightLogs,
    telemetry: Option<TelemetryPublisher>,
    mavlink: Option<MavlinkTelemetry>,
    mission: controller::Mission,
    metrics: MetricAccumulator,
    last_t: f64,
    last_print: f64,
    error: Option<GatewayError>,
    k: u64,
    /// What was last said about arming: (ready, armed, refusals).
    arming: (bool, bool, u32),
    /// The HIL mismatch was reported.
    hil_mismatch_told: bool,
    /// The servo check's phase last told.
    check_told: crate::node::servo_check::CheckPhase,
    /// The latency figures of the zenoh `loop` topic, since the start.
    latency: LiveLatency,
}

/// What the logger keeps of the control steps' latency for the zenoh
/// `loop` topic (the control thread keeps its own for `gateway.json`).
#[derive(Default)]
struct LiveLatency {
    sample_age: crate::rt::histogram::Histogram,
    sensor_to_command: crate::rt::histogram::Histogram,
    watchdog: u64,
    /// The topic's payload, refreshed at 10 Hz (the topic's rate).
    view: serde_json::Value,
    /// What starts the control cycles (`--trigger`).
    trigger: super::gateway::Trigger,
}

impl LiveLatency {
    fn add(&mut self, r: &CycleRecord) {
        if r.latency != super::gateway::CycleLatency::default() {
            self.sample_age
                .record((f64::from(r.latency.sample_age_us) * 1e3) as i64);
            self.sensor_to_command
                .record((f64::from(r.latency.sensor_to_command_us) * 1e3) as i64);
        }
        self.watchdog += u64::from(r.woke == crate::rt::cycle::Woke::Watchdog);
    }

    fn view(&mut self, r: &CycleRecord, refresh: bool) -> serde_json::Value {
        if !refresh && !self.view.is_null() {
            return self.view.clone();
        }
        self.view = serde_json::json!({
            "trigger": self.trigger,
            "woke": r.woke,
            "overruns": r.overruns,
            "watchdog": self.watchdog,
            "sample_age": self.sample_age.percentiles(),
            "sensor_to_command": self.sensor_to_command.percentiles(),
            "last": r.latency,
        });
        self.view.clone()
    }
}

/// Runs until the control thread is done and both queues are drained.
pub fn run(mut input: LoggerInput<'_>) -> LoggerEnd {
    let opts = input.opts;
    // Telemetry is published from this (non-real-time) thread; a failure
    // to open it never stops the flight.
    let telemetry = opts
        .telemetry
        .clone()
        .and_then(|c| match TelemetryPublisher::open(c) {
            Ok(p) => Some(p),
            Err(e) => {
                eprintln!("warning: telemetry disabled: {}", crate::error::chain(&e));
                None
            }
        });
    let mut l = Logger {
        opts,
        logs: input.logs,
        telemetry,
        mavlink: input.mavlink,
        mission: input.mission,
        metrics: MetricAccumulator::new(MetricAccumulator::limits_of(&opts.params)),
        last_t: 0.0,
        last_print: 0.0,
        error: None,
        k: 0,
        arming: (false, false, 0),
        hil_mismatch_told: false,
        check_told: crate::node::servo_check::CheckPhase::Idle,
        latency: LiveLatency {
            trigger: opts.trigger,
            ..LiveLatency::default()
        },
    };
    let mut frame_buf: Vec<RxFrame> = Vec::with_capacity(4096);
    loop {
        let finished = input.done.load(Ordering::Acquire);
        frame_buf.clear();
        while let Ok(f) = input.frames.pop() {
            frame_buf.push(f);
        }
        l.frames(&frame_buf);
        while let Ok(r) = input.records.pop() {
            l.record(&r);
        }
        if finished && input.frames.is_empty() && input.records.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let finished = l.logs.finish();
    let mavlink = l.mavlink.map(MavlinkTelemetry::finish).and_then(|r| {
        r.map_err(|e| eprintln!("warning: MAVLink: {}", crate::error::chain(&e)))
            .ok()
    });
    LoggerEnd {
        metrics: l.metrics,
        last_t: l.last_t,
        mavlink,
        result: l.error.map_or(finished, Err),
    }
}

impl Logger<'_> {
    fn frames(&mut self, frames: &[RxFrame]) {
        if self.error.is_none()
            && let Err(e) = self.logs.frames(frames)
        {
            self.error = Some(e);
        }
    }

    /// Tells the operator what arming waits for: said once per change,
    /// always (not only with progress lines), on standard error.
    fn arming(&mut self, r: &CycleRecord) {
        if r.hil_mismatch && !self.hil_mismatch_told {
            self.hil_mismatch_told = true;
            eprintln!(
                "not arming: the plant {} a HIL bench and this gateway {}: start both with the same profile and the same --hardware",
                if self.opts.profile.hardware.any() {
                    "does not run"
                } else {
                    "runs"
                },
                if self.opts.profile.hardware.any() {
                    "does"
                } else {
                    "does not"
                }
            );
        }
        {
            use crate::node::servo_check::{AMPLITUDE, CheckPhase, HALF};
            let phase = r.sup.servo_check.phase;
            let started = matches!(phase, CheckPhase::Running(_))
                && !matches!(self.check_told, CheckPhase::Running(_));
            if started {
                eprintln!(
                    "servo check: each surface {:.0}° one way, then the other, {:.1} s each (up to {:.1} s for a servo still moving): its feedback must follow",
                    AMPLITUDE.to_degrees(),
                    HALF,
                    crate::node::servo_check::MAX_HALF
                );
            } else if phase == CheckPhase::Passed && self.check_told != phase {
                eprintln!("servo check passed: {}", r.sup.servo_check.describe());
            }
            self.check_told = phase;
        }
        let now = (r.sup.ready_to_arm, r.sup.armed, r.sup.arm_refusals);
        if now == self.arming {
            return;
        }
        let explicit = self.opts.profile.explicit_arming();
        if r.sup.arm_refusals > self.arming.2 {
            eprintln!(
                "arm refused: {}",
                crate::node::supervisor::arm_refusal(&r.sup)
            );
        }
        if r.sup.armed && !self.arming.1 {
            eprintln!("armed at t={:.1} s: surfaces and ESC live", r.t);
        } else if explicit && !r.sup.armed && r.sup.ready_to_arm && !self.arming.0 {
            let how = if self.opts.profile.safety_switch.is_some() {
                "type `arm` and Enter, or press the safety switch"
            } else {
                "type `arm` and Enter"
            };
            eprintln!("ready to arm: every servo's feedback is live; {how}");
        }
        self.arming = now;
    }

    fn record(&mut self, r: &CycleRecord) {
        self.arming(r);
        let pos = controller::Ne::new(r.measured.pos[0], r.measured.pos[1]);
        let path = self.mission.path_errors(r.tel.leg as usize, pos);
        let path_error = path.to_path;
        self.metrics.add(
            &r.tel,
            [r.tel.roll, r.tel.pitch],
            [r.tel.rates.p, r.tel.rates.q, r.tel.rates.r],
            path,
            r.sup.faulty,
        );
        let sample = FlightRecord {
            t: r.t,
            telemetry: r.tel,
            measured: r.measured,
            truth: None,
            path_error,
            status: crate::record::RecordStatus {
                armed: r.sup.armed,
                failsafe: r.sup.failsafe != crate::node::supervisor::FailsafeCause::None,
                faulty: r.sup.faulty,
                plant_faults: r.plant.active_faults,
                hw_silent: r.plant.hw_silent,
            },
            power: r.power,
        };
        self.latency.add(r);
        if let Some(tp) = self.telemetry.as_mut() {
            let mut stats = stats_view(r);
            stats.loop_stats = self.latency.view(r, self.k.is_multiple_of(25));
            tp.publish(&sample, &stats);
        }
        if let Some(m) = self.mavlink.as_mut() {
            m.push(&sample);
        }
        self.last_t = r.t;
        if self.error.is_none()
            && let Err(e) = self.logs.step(&sample, self.k.is_multiple_of(LOG_EVERY))
        {
            self.error = Some(e);
        }
        self.k += 1;
        if self.opts.progress && r.t - self.last_print >= 1.0 {
            self.last_print = r.t;
            eprintln!(
                "t={:6.1}s {:?} {:?} leg {} alt {:5.1} m bank {:5.1}° armed={} failsafe={:?} faulty={:04b} bus={:?} plant t={:.1}",
                r.t,
                r.tel.mode,
                r.tel.phase,
                r.tel.leg,
                r.measured.pos[2],
                r.tel.roll.to_degrees(),
                r.sup.armed,
                r.sup.failsafe,
                r.sup.faulty,
                r.bus,
                r.plant.sim_time
            );
        }
    }
}

/// The status and fault topics of one cycle.
fn stats_view(r: &CycleRecord) -> StatsView {
    StatsView {
        status: serde_json::json!({
            "armed": r.sup.armed,
            "failsafe": r.sup.failsafe,
            "lost_channel": r.sup.lost_channel,
            "missing_feedback": r.sup.missing_feedback,
            "ready_to_arm": r.sup.ready_to_arm,
            "arm_refusals": r.sup.arm_refusals,
            "output_saturation": r.saturation,
            "bus_state": r.bus,
            "plant_sim_time": r.plant.sim_time,
            "nodes": r.nodes,
        }),
        faults: serde_json::json!({
            "active": r.plant.active_faults,
            "faulty_surfaces": r.sup.faulty,
            "crashed": r.plant.crashed,
            "hardware_silent": r.plant.hw_silent,
        }),
        ..Default::default()
    }
}
