//! `hil gateway`: the autopilot as the bench's real-time CAN node. The
//! control thread runs [`ControlPath::step_bus`] on a SocketCAN port
//! through the one periodic loop ([`crate::rt::cycle`]); each cycle's
//! record and every frame go through bounded lock-free queues to the
//! logger thread ([`super::logger`]). The lockstep runner runs the same
//! control path on the in-memory bus: only the clock and the port differ.

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use controller::{AutopilotParams, Telemetry};
use serde::Serialize;

use super::logger::{LoggerEnd, LoggerInput};
use super::{SetOnDrop, gateway_rx_ids, open_can};
use crate::bus::codec::RxStats;
use crate::bus::frames::PlantStatus;
use crate::bus::port::{CanPort, RxFrame, TransportStats};
use crate::bus::socketcan::{BusErrors, BusState, SocketCanPort};
use crate::bus::tee::TeePort;
use crate::error::{GatewayError, panic_message};
use crate::node::actuator_output::OutputSaturation;
use crate::node::control_path::ControlPath;
use crate::node::supervisor::{SupervisorState, not_armed_reason};
use crate::out::flight_logs::{FlightLogs, prepare_out_dir};
use crate::out::ulog::UlogMeta;
use crate::profile::Profile;
use crate::record::StateView;
use crate::rt::cycle::{self, LoopEnd, Tick, Woke};
use crate::rt::histogram::{Histogram, LoopReport, LoopStats, Percentiles};
use crate::rt::record_queue::{RecordSink, record_queue};
use crate::rt::sched::{RtSetup, setup_current_thread};
use crate::sim::metrics::{MetricAccumulator, RunMetrics};
use crate::sim::scenario::RunSpec;
use crate::telemetry::mavlink::{MavlinkConfig, MavlinkStats, MavlinkTelemetry};

/// `hil gateway` options.
#[derive(Debug, Clone)]
pub struct GatewayOptions {
    /// CAN interface, e.g. `vcan0` or `can0`.
    pub can: String,
    /// Autopilot parameters (α_d and `adaptive.enabled` included).
    pub params: AutopilotParams,
    /// The airframe: DBC, bus map, calibration, arming policy, home and
    /// mission.
    pub profile: Profile,
    /// Set (by a thread reading `arm` on standard input, say) to request
    /// arming; the control thread takes the request.
    pub arm_request: Arc<AtomicBool>,
    /// Control rate (Hz): the timer's, or the sensors' expected rate.
    pub rate_hz: f64,
    /// What starts a control cycle.
    pub trigger: Trigger,
    /// SCHED_FIFO priority of the control thread (1..99).
    pub priority: i32,
    /// CPU to pin the control thread to.
    pub cpu: Option<usize>,
    /// End the run this many seconds after arming (0: never).
    pub max_time: f64,
    /// Give up if the servos' feedback is not live after this many seconds.
    pub arm_timeout: f64,
    /// Output directory for the logs and run objects.
    pub out: PathBuf,
    /// Print a progress line once a second (stderr).
    pub progress: bool,
    /// zenoh telemetry (None: off).
    pub telemetry: Option<crate::telemetry::publisher::TelemetryConfig>,
    /// MAVLink telemetry endpoint for a ground station, e.g.
    /// `udpout:127.0.0.1:14550` (None: off).
    pub mavlink: Option<String>,
    /// Set (by a signal handler, say) to stop the run: the loop ends after
    /// its current cycle and the logs are flushed.
    pub stop: Arc<AtomicBool>,
}

/// One control cycle, handed from the real-time thread to the logger.
/// Everything here is what the gateway measured: it has no truth.
#[derive(Debug, Clone, Copy)]
pub struct CycleRecord {
    /// Seconds since the loop started.
    pub t: f64,
    /// The autopilot's snapshot of this cycle.
    pub tel: Telemetry,
    /// What the gateway measured (GNSS, baro, air data, servo feedback).
    pub measured: StateView,
    /// The supervisor's state.
    pub sup: SupervisorState,
    /// What the plant reports about itself (sim time, crash, faults).
    pub plant: PlantStatus,
    /// The CAN controller's state.
    pub bus: BusState,
    /// How often the output stage's limits acted.
    pub saturation: OutputSaturation,
    /// DroneCAN: the nodes heard (empty on a DBC bus).
    pub nodes: crate::node::dronecan_link::NodeSummary,
    /// The flight battery.
    pub power: crate::node::battery_monitor::PowerView,
    /// The plant's HIL set-up differs from the gateway's (arming refused).
    pub hil_mismatch: bool,
    /// This step's end-to-end latency (zero when nothing was commanded).
    pub latency: CycleLatency,
    /// What started this cycle.
    pub woke: Woke,
    /// Periods the loop has missed so far.
    pub overruns: u64,
}

/// The end of a gateway run.
#[derive(Debug, Clone, Serialize)]
pub struct GatewayOutcome {
    /// The mission landed and stopped.
    pub completed: bool,
    /// Why the run ended.
    pub reason: String,
    /// Metrics from the gateway's own measurements (no simulator truth).
    pub metrics: RunMetrics,
    /// Wake-up latency, compute time, cycle interval, overruns and (with
    /// `--trigger sensors`) watchdog cycles of the control loop.
    pub timing: LoopReport,
    /// End-to-end latency of the commanded steps.
    pub latency: LatencyReport,
    /// Real-time set-up obtained.
    pub rt: RtSetup,
    /// Receive counters of the codec.
    pub rx: RxStats,
    /// Transport counters of the socket.
    pub tx: TransportStats,
    /// SocketCAN error counters.
    pub bus_errors: BusErrors,
    /// Final supervisor state.
    pub supervisor: SupervisorState,
    /// Cycle records dropped because the logger's queue was full.
    pub telemetry_dropped: u64,
    /// Frames not logged because the logger's queue was full.
    pub log_frames_dropped: u64,
    /// How often the output stage's limits acted.
    pub saturation: OutputSaturation,
    /// How the actuators were left: disarmed (surfaces to trim, ESC to
    /// zero) or never armed.
    pub disarm: String,
    /// DroneCAN only: the reassembler's counters and the node table.
    pub dronecan: Option<DroneCanReport>,
    /// MAVLink only: what the ground-station link sent, received and
    /// refused.
    pub mavlink: Option<MavlinkStats>,
}

/// What a DroneCAN gateway saw of the bus.
#[derive(Debug, Clone, Serialize)]
pub struct DroneCanReport {
    /// Frames, transfers, and every transfer dropped by why.
    pub counters: crate::node::dronecan_link::DroneCanStats,
    /// Every node heard (`last_seen` on the gateway's clock).
    pub nodes: Vec<crate::node::dronecan_link::NodeEntry>,
    /// Every node heard, with its age at the end of the run.
    pub summary: crate::node::dronecan_link::NodeSummary,
}

/// What the control thread hands back when its loop ends.
struct ControlEnd {
    setup: RtSetup,
    stats: LoopStats,
    latency: LatencyReport,
    completed: bool,
    reason: String,
    records_dropped: u64,
    disarmed: bool,
}

/// Runs `hil gateway` until the mission ends, `o.stop` is set or a limit
/// is reached. A panic of the control thread still ends in flushed logs
/// and a run object that says why.
pub fn run_gateway(o: &GatewayOptions) -> Result<GatewayOutcome, GatewayError> {
    let profile = &o.profile;
    let ap = controller::Autopilot::new(o.params, profile.mission)?;
    // The interface first, so a missing one leaves --out untouched; then
    // --out, checked before flying: a bad one must not cost a flight.
    let socket = open_can(&o.can, &gateway_rx_ids(profile))?;
    let mut ctl = ControlPath::new(ap, profile)?;
    let mission = *ctl.autopilot().mission();
    // The ground-station link's socket before --out is touched: a bad
    // endpoint (a port in use, say) must not cost a flight or its logs.
    let mavlink = match &o.mavlink {
        Some(url) => Some(MavlinkTelemetry::spawn(MavlinkConfig {
            url: url.clone(),
            system_id: 1,
            home: profile.home,
            mission,
            params: o.params,
        })?),
        None => None,
    };
    let _out_lock = prepare_out_dir(&o.out)?;
    let ulog_meta = UlogMeta {
        start_utc_us: crate::rt::clock::utc_now_us(),
        notes: vec![
            format!(
                "profile {}, mission {}, interface {}",
                profile.file, profile.mission_file, o.can
            ),
            format!(
                "RCAC {}, alpha_d {}",
                if o.params.adaptive.enabled {
                    "on"
                } else {
                    "off"
                },
                o.params.alpha_d
            ),
        ],
        mission: Some(profile.mission),
        battery: Some(crate::node::battery_monitor::BatteryConfig::of_profile(
            profile,
        )),
        ..UlogMeta::new("hil-gateway", profile.home, o.params)
    };
    let logs = FlightLogs::create(&o.out, ulog_meta, Some(&o.can))?;
    let (frame_sink, frames) = record_queue::<RxFrame>(1 << 16);
    let mut port = TeePort::new(socket, frame_sink);
    let (mut record_sink, records) = record_queue::<CycleRecord>(8192);
    let done = AtomicBool::new(false);
    let (control, logged) = std::thread::scope(|s| {
        let logger = s.spawn(|| {
            super::logger::run(LoggerInput {
                logs,
                frames,
                records,
                opts: o,
                mission,
                mavlink,
                done: &done,
            })
        });
        let control = s.spawn(|| {
            // Ends the logger however this thread ends, a panic included.
            let _done = SetOnDrop(&done);
            control_thread(&mut ctl, &mut port, &mut record_sink, o)
        });
        (control.join(), logger.join())
    });
    let logged = logged.map_err(|p| GatewayError::panicked("logger", p.as_ref()))?;
    let (control, panicked) = match control {
        Ok(c) => (c, None),
        Err(payload) => {
            let msg = panic_message(payload.as_ref());
            let c = ControlEnd {
                setup: RtSetup::default(),
                stats: LoopStats::default(),
                latency: LatencyReport::default(),
                completed: false,
                reason: format!("the real-time thread panicked: {msg}"),
                records_dropped: 0,
                // the thread died before it could: disarmed here (unlogged)
                disarmed: ctl.disarm(&mut port, crate::rt::clock::monotonic()),
            };
            (c, Some(msg))
        }
    };
    let LoggerEnd {
        metrics,
        last_t,
        mavlink,
        result: logged,
    } = logged;
    let mut outcome = outcome(o, control, metrics, last_t, &ctl, &port);
    outcome.mavlink = mavlink;
    crate::out::report::write_json(&o.out.join("metrics.json"), &outcome.metrics)?;
    crate::out::report::write_json(&o.out.join("gateway.json"), &outcome)?;
    logged?;
    if let Some(message) = panicked {
        return Err(GatewayError::RealTimePanic {
            message,
            out: o.out.clone(),
        });
    }
    Ok(outcome)
}

/// The run object, from the control thread's end, the logger's metrics
/// and the final counters of the control path and the port.
fn outcome(
    o: &GatewayOptions,
    c: ControlEnd,
    metrics: MetricAccumulator,
    last_t: f64,
    ctl: &ControlPath,
    port: &TeePort<SocketCanPort>,
) -> GatewayOutcome {
    let spec = RunSpec {
        adaptive: o.params.adaptive.enabled,
        alpha_d: o.params.alpha_d,
        ..RunSpec::nominal(0)
    };
    let mut metrics = metrics.finish(&spec, c.completed, None, last_t);
    metrics.why_ended.clone_from(&c.reason);
    // The wind is the plant's; this process cannot know it.
    metrics.wind = "unknown".into();
    metrics.output_saturation = *ctl.output_saturation();
    let disarm = if c.disarmed {
        "disarmed: surfaces to trim, ESC to zero and disarmed, then no more commands".to_string()
    } else if ctl.supervisor().armed {
        "already disarmed".to_string()
    } else {
        "never armed: no surface moved, the ESC was never armed".to_string()
    };
    GatewayOutcome {
        completed: c.completed,
        metrics,
        reason: c.reason,
        timing: c.stats.report(),
        latency: c.latency,
        rt: c.setup,
        rx: *ctl.rx_stats(),
        tx: port.stats(),
        bus_errors: *port.inner().errors(),
        supervisor: *ctl.supervisor(),
        telemetry_dropped: c.records_dropped,
        log_frames_dropped: port.dropped(),
        saturation: *ctl.output_saturation(),
        disarm,
        dronecan: ctl.dronecan().map(|l| DroneCanReport {
            counters: *l.dronecan_stats(),
            nodes: l.nodes().iter().copied().collect(),
            summary: l.summary(),
        }),
        mavlink: None,
    }
}

/// What starts a control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    /// The gateway's own periodic timer (`--rate`), whatever the phase of
    /// the sensor frames: the age of the data a step uses is a random
    /// constant per run, anywhere within one period.
    #[default]
    Timer,
    /// The arrival of the period's gyro and attitude samples, as PX4 runs
    /// its rate controller on each new gyro sample; a watchdog steps on
    /// time (counted) 1.5 periods after the last sample if none comes.
    Sensors,
}

/// The control thread's cycle: the control path on the port, the cycle
/// records, and what the thread measures of each step.
struct GatewayCycle<'a> {
    ctl: &'a mut ControlPath,
    port: &'a mut TeePort<SocketCanPort>,
    records: &'a mut RecordSink<CycleRecord>,
    o: &'a GatewayOptions,
    /// Fault injection for the shutdown test: a panic of the real-time
    /// thread after this many seconds.
    inject_panic_after: Option<f64>,
    last: Option<f64>,
    armed_at: Option<f64>,
    latency: StepLatency,
}

impl GatewayCycle<'_> {
    fn period(&self) -> f64 {
        1.0 / self.o.rate_hz
    }

    fn step(&mut self, tick: &mut Tick) -> ControlFlow<(bool, String)> {
        let now = tick.now;
        let period = self.period();
        let dt = self.last.map_or(period, |l| now - l).clamp(0.002, 0.04);
        self.last = Some(now);
        let ctl = &mut *self.ctl;
        // sensor-triggered, a stall shows as sensor periods no step flew on
        let skipped = match self.o.trigger {
            Trigger::Sensors => self.latency.skipped_periods,
            Trigger::Timer => 0,
        };
        ctl.set_loop_overruns(tick.overruns + skipped);
        if self
            .o
            .arm_request
            .swap(false, std::sync::atomic::Ordering::Relaxed)
        {
            ctl.request_arm();
        }
        // One clock: received frames are stamped with CLOCK_MONOTONIC too.
        let commanded = ctl.step_bus(self.port, now, dt).is_some();
        let cycle = if commanded {
            self.latency.record(
                now,
                ctl.newest_sample(),
                crate::rt::clock::now_ns(),
                ctl.step_samples(),
            )
        } else {
            CycleLatency::default()
        };
        self.records.push(cycle_record(ctl, self.port, tick, cycle));
        if self.inject_panic_after.is_some_and(|t| tick.elapsed > t) {
            panic!("injected panic (HIL_INJECT_RT_PANIC_AFTER)");
        }
        if self.armed_at.is_none() && ctl.supervisor().armed {
            self.armed_at = Some(tick.elapsed);
        }
        end_of_run(
            ctl,
            tick.elapsed,
            self.armed_at.map(|t| tick.elapsed - t),
            self.o,
        )
    }
}

impl cycle::TriggeredBody for GatewayCycle<'_> {
    type Out = (bool, String);

    fn wait_trigger(&mut self, deadline_ns: i64) -> Option<i64> {
        let period = self.period();
        loop {
            self.ctl.receive(self.port, period);
            if self.ctl.trigger_ready() {
                return Some((self.ctl.newest_sample() * 1e9) as i64);
            }
            if crate::rt::clock::now_ns() >= deadline_ns {
                return None;
            }
            self.port.inner().wait_readable(deadline_ns);
        }
    }

    fn cycle(&mut self, tick: &mut Tick) -> ControlFlow<(bool, String)> {
        self.step(tick)
    }
}

/// The latency of one commanded step (µs), for the cycle record.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CycleLatency {
    /// Age of the newest gyro or attitude sample when the step began.
    pub sample_age_us: f32,
    /// From that sample's arrival to the command frames' `send`.
    pub sensor_to_command_us: f32,
}

/// What the control thread measures of every commanded step, on the
/// kernel's receive timestamps (allocated once; recording allocates
/// nothing).
#[derive(Debug, Clone, Default)]
struct StepLatency {
    sample_age: Histogram,
    sensor_to_command: Histogram,
    /// Steps whose newest sample had no arrival time (never received).
    unstamped: u64,
    /// Sensor periods no step flew on: attitude samples a step took in
    /// beyond the first (a stall drained several periods at once).
    skipped_periods: u64,
    /// Steps that took in no new attitude sample (a watchdog step, or a
    /// timer faster than the sensors).
    stale_steps: u64,
}

impl StepLatency {
    /// One step that began at `start` (s) on samples the newest of which
    /// arrived at `arrival` (s), and sent its commands at `sent_ns`,
    /// having taken in `samples` new attitude samples.
    fn record(&mut self, start: f64, arrival: f64, sent_ns: i64, samples: u32) -> CycleLatency {
        match samples {
            0 => self.stale_steps += 1,
            n => self.skipped_periods += u64::from(n - 1),
        }
        if !arrival.is_finite() {
            self.unstamped += 1;
            return CycleLatency::default();
        }
        let arrival_ns = (arrival * 1e9) as i64;
        let start_ns = (start * 1e9) as i64;
        // a sample that arrived while the step was draining is 0 old at
        // its start
        let age = (start_ns - arrival_ns).max(0);
        let s2c = sent_ns - arrival_ns;
        self.sample_age.record(age);
        self.sensor_to_command.record(s2c);
        CycleLatency {
            sample_age_us: age as f32 * 1e-3,
            sensor_to_command_us: s2c as f32 * 1e-3,
        }
    }

    fn report(&self, trigger: Trigger) -> LatencyReport {
        LatencyReport {
            trigger,
            sample_age: self.sample_age.percentiles(),
            sensor_to_command: self.sensor_to_command.percentiles(),
            unstamped: self.unstamped,
            skipped_periods: self.skipped_periods,
            stale_steps: self.stale_steps,
        }
    }
}

/// End-to-end latency of the commanded steps, from the kernel's receive
/// timestamp of the newest gyro or attitude sample a step used.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LatencyReport {
    /// What started the cycles.
    pub trigger: Trigger,
    /// The sample's age when the step began.
    pub sample_age: Percentiles,
    /// From the sample's arrival to the command frames' `send`.
    pub sensor_to_command: Percentiles,
    /// Commanded steps without a stamped sample (not in the figures).
    pub unstamped: u64,
    /// Sensor periods no step flew on: a stall drained several periods'
    /// attitude samples at once (each one beyond the first counts).
    pub skipped_periods: u64,
    /// Steps that took in no new attitude sample (the watchdog's, on old
    /// data; or a timer faster than the sensors).
    pub stale_steps: u64,
}

/// The control thread: real-time set-up, then one control-path step per
/// cycle (on the timer or on the sensors' arrival, as `o.trigger` says)
/// until the mission ends, a limit is reached or the stop flag is set.
/// Allocates nothing, takes no locks and does not log.
fn control_thread(
    ctl: &mut ControlPath,
    port: &mut TeePort<SocketCanPort>,
    records: &mut RecordSink<CycleRecord>,
    o: &GatewayOptions,
) -> ControlEnd {
    let setup = setup_current_thread(o.priority, o.cpu);
    let mut body = GatewayCycle {
        ctl,
        port,
        records,
        o,
        inject_panic_after: std::env::var("HIL_INJECT_RT_PANIC_AFTER")
            .ok()
            .and_then(|v| v.parse().ok()),
        last: None,
        armed_at: None,
        latency: StepLatency::default(),
    };
    let period = body.period();
    let (stats, end) = match o.trigger {
        Trigger::Timer => cycle::run(period, &o.stop, |tick| body.step(tick)),
        Trigger::Sensors => cycle::run_triggered(period, &o.stop, &mut body),
    };
    let (completed, reason) = match end {
        LoopEnd::Done(end) => end,
        LoopEnd::Stopped => (false, "stopped by signal".to_string()),
    };
    let latency = body.latency.report(o.trigger);
    let records_dropped = body.records.dropped();
    // However the loop ended: surfaces to trim, ESC to zero, then silence
    // (the frames still reach the flight log through the tee).
    let disarmed = body.ctl.disarm(body.port, crate::rt::clock::monotonic());
    ControlEnd {
        setup,
        stats,
        latency,
        completed,
        reason,
        records_dropped,
        disarmed,
    }
}

/// What the logger needs of one cycle (plain data, no allocation).
fn cycle_record(
    ctl: &ControlPath,
    port: &TeePort<SocketCanPort>,
    tick: &Tick,
    latency: CycleLatency,
) -> CycleRecord {
    CycleRecord {
        t: tick.elapsed,
        latency,
        woke: tick.woke,
        overruns: tick.overruns,
        tel: *ctl.autopilot().telemetry(),
        measured: ctl.measured_state(),
        sup: *ctl.supervisor(),
        plant: *ctl.plant_status(),
        bus: port.inner().bus_state(),
        saturation: *ctl.output_saturation(),
        nodes: ctl.dronecan().map(|l| l.summary()).unwrap_or_default(),
        power: *ctl.power(),
        hil_mismatch: ctl.hil_mismatch(),
    }
}

/// Whether the run ends after this cycle: (completed, why). `elapsed`
/// counts from the start, `flying` from arming.
fn end_of_run(
    ctl: &ControlPath,
    elapsed: f64,
    flying: Option<f64>,
    o: &GatewayOptions,
) -> ControlFlow<(bool, String)> {
    let sup = ctl.supervisor();
    if ctl.autopilot().mission_complete() {
        ControlFlow::Break((true, "mission complete: landed and stopped".into()))
    } else if ctl.plant_status().crashed {
        ControlFlow::Break((false, "the plant reports a crash".into()))
    } else if !sup.armed && elapsed > o.arm_timeout {
        let why = if sup.ready_to_arm {
            format!(
                "not armed after {:.0} s: every servo answered, but arming was never requested (type `arm`{})",
                o.arm_timeout,
                if o.profile.safety_switch.is_some() {
                    " or press the safety switch"
                } else {
                    ""
                }
            )
        } else {
            not_armed_reason(sup, o.arm_timeout)
        };
        ControlFlow::Break((false, why))
    } else if o.max_time > 0.0 && flying.is_some_and(|t| t > o.max_time) {
        ControlFlow::Break((
            false,
            format!("gave up {:.0} s after arming (--max-time)", o.max_time),
        ))
    } else {
        ControlFlow::Continue(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_periods_without_a_step_are_counted_from_the_samples_taken_in() {
        let mut l = StepLatency::default();
        let step = |l: &mut StepLatency, arrival: f64, samples| {
            l.record(
                arrival + 0.0002,
                arrival,
                ((arrival + 0.0003) * 1e9) as i64,
                samples,
            )
        };
        for k in 0..3 {
            step(&mut l, 10.0 + k as f64 * 0.004, 1);
        }
        assert_eq!((l.skipped_periods, l.stale_steps), (0, 0));
        // a stall: one step takes in three periods' samples
        step(&mut l, 10.02, 3);
        assert_eq!((l.skipped_periods, l.stale_steps), (2, 0));
        // the watchdog steps on the old sample, then the late one comes
        let c = step(&mut l, 10.02, 0);
        assert_eq!((l.skipped_periods, l.stale_steps), (2, 1));
        step(&mut l, 10.027, 1);
        assert_eq!((l.skipped_periods, l.stale_steps), (2, 1));
        // the figures: 0.2 ms old at the step's start, 0.3 ms to the send
        assert!((c.sample_age_us - 200.0).abs() < 1.0, "{c:?}");
        assert!((c.sensor_to_command_us - 300.0).abs() < 1.0, "{c:?}");
        let r = l.report(Trigger::Sensors);
        assert_eq!(r.sample_age.n, 6);
        assert_eq!(r.unstamped, 0);
        step(&mut l, f64::NEG_INFINITY, 0);
        assert_eq!(l.report(Trigger::Timer).unstamped, 1);
    }
}
