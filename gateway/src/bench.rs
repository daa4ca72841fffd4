//! The two real-time processes of the bench: `hil gateway` (the autopilot
//! in a SCHED_FIFO thread on absolute deadlines, talking SocketCAN) and
//! `hil plant` (the plant as CAN nodes at 1 kHz). Both run the same
//! control path and plant node as the lockstep runner; only the clock and
//! the transport differ.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use controller::{AutopilotParams, Ne, Telemetry};
use plant_sim::{Fault, Plant, PlantConfig, WindConfig};
use serde::Serialize;

use crate::can_bus::CanPort;
use crate::can_bus::RxFrame;
use crate::control_path::{ControlPath, PlantReport};
use crate::error::GatewayError;
use crate::lockstep::{Sample, bench_bus};
use crate::metrics::{MetricAccumulator, RunMetrics};
use crate::plant_node::PlantNode;
use crate::realtime::{LoopReport, LoopStats, PeriodicTimer, RtSetup, setup_current_thread};
use crate::scenario::{RunSpec, paper_mission_with_loiter};
use crate::socketcan_port::{BusErrors, BusState, SocketCanPort, monotonic};
use crate::supervisor::SupervisorState;

/// Set by SIGINT/SIGTERM.
pub static STOP: AtomicBool = AtomicBool::new(false);

/// The signal that set [`STOP`] (0: none).
static STOP_SIGNAL: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    STOP_SIGNAL.store(sig, Ordering::SeqCst);
    STOP.store(true, Ordering::SeqCst);
}

/// The signal (SIGINT 2, SIGTERM 15) that stopped the run, if any.
pub fn stop_signal() -> Option<i32> {
    match STOP_SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// Installs the SIGINT/SIGTERM/SIGHUP handler that sets [`STOP`].
pub fn install_stop_handler() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGHUP, on_signal as *const () as libc::sighandler_t);
    }
}

/// Opening a CAN interface, with a hint when it does not exist.
fn can_open_error(iface: &str, e: std::io::Error) -> GatewayError {
    let hint = if e.raw_os_error() == Some(libc::ENODEV) {
        format!(
            ": there is no interface `{iface}`; create virtual ones with \
             `sudo ./vcan-setup.sh` (see the README), or name a real one with --can"
        )
    } else {
        String::new()
    };
    GatewayError::Output {
        path: format!("CAN interface {iface}"),
        message: format!("{e}{hint}"),
    }
}

/// `hil gateway` options.
#[derive(Debug, Clone)]
pub struct GatewayOptions {
    /// CAN interface.
    pub can: String,
    /// Autopilot parameters.
    pub params: AutopilotParams,
    /// Loiter time (s); the paper's 60, shorter for tests.
    pub loiter_seconds: f64,
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// SCHED_FIFO priority.
    pub priority: i32,
    /// CPU to pin the loop to.
    pub cpu: Option<usize>,
    /// Give up after this long (s).
    pub max_time: f64,
    /// Give up if not armed after this long (s).
    pub arm_timeout: f64,
    /// Output directory.
    pub out: PathBuf,
    /// Print progress once a second.
    pub progress: bool,
    /// zenoh telemetry (None: off).
    pub telemetry: Option<crate::telemetry::TelemetryConfig>,
}

/// One control cycle, handed from the real-time thread to the logger.
#[derive(Debug, Clone, Copy)]
struct Record {
    t: f64,
    tel: Telemetry,
    pos: Ne,
    altitude: f64,
    va: f64,
    surfaces: [f64; 4],
    sup: SupervisorState,
    plant: PlantReport,
    bus: BusState,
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
    /// Loop timing.
    pub timing: LoopReport,
    /// Real-time set-up.
    pub rt: RtSetup,
    /// Receive counters.
    pub rx: crate::bus_codec::RxStats,
    /// Transport counters.
    pub tx: crate::can_bus::TransportStats,
    /// SocketCAN error counters.
    pub bus_errors: BusErrors,
    /// Final supervisor state.
    pub supervisor: SupervisorState,
    /// Telemetry records dropped because the queue was full.
    pub telemetry_dropped: u64,
    /// Frames not logged because the logger's queue was full.
    pub log_frames_dropped: u64,
}

/// Runs `hil gateway` until the mission ends, [`STOP`] is set or a limit
/// is reached.
pub fn run_gateway(o: &GatewayOptions) -> Result<GatewayOutcome, GatewayError> {
    let (db, map) = bench_bus()?;
    let mission = paper_mission_with_loiter(o.loiter_seconds)?;
    let spec = RunSpec {
        adaptive: o.params.adaptive.enabled,
        alpha_d: o.params.alpha_d,
        ..RunSpec::nominal(0)
    };
    let ap = controller::Autopilot::new(o.params, mission)?;
    let ids: Vec<(u32, bool)> = db
        .messages
        .iter()
        .filter(|m| m.transmitter.as_deref() != Some("GATEWAY"))
        .map(|m| (m.id, m.extended))
        .collect();
    let mut ctl = ControlPath::new(ap, PlantConfig::aerosonde(0).sensors.gnss_delay, db, &map);
    // The interface first, so a missing one leaves --out untouched; then
    // --out, checked before flying: a bad one must not cost a flight.
    let inner = SocketCanPort::open(&o.can, &ids).map_err(|e| can_open_error(&o.can, e))?;
    let _out_lock = crate::flight_logs::prepare_out_dir(&o.out)?;
    let mut logs = crate::flight_logs::FlightLogs::create(&o.out, "hil-gateway", Some(&o.can))?;
    // Every frame received or sent is copied to the logger through a
    // bounded lock-free queue (dropped and counted when full).
    let (fprod, mut fcons) = rtrb::RingBuffer::<RxFrame>::new(1 << 16);
    let mut port = TeePort {
        inner,
        tee: fprod,
        dropped: 0,
    };
    let (mut prod, mut cons) = rtrb::RingBuffer::<Record>::new(8192);
    let done = AtomicBool::new(false);
    // Fault injection for the shutdown test: a panic of the real-time
    // thread after this many seconds.
    let inject_panic_after: Option<f64> = std::env::var("HIL_INJECT_RT_PANIC_AFTER")
        .ok()
        .and_then(|v| v.parse().ok());
    let opts = o.clone();
    let (rt_result, log_result) = std::thread::scope(|s| {
        let logger = s.spawn(|| {
            // Telemetry is published from this (non-real-time) thread; a
            // failure to open it never stops the flight.
            let mut telemetry = opts.telemetry.clone().and_then(|c| match crate::telemetry::TelemetryPublisher::open(c) {
                Ok(p) => Some(p),
                Err(e) => {
                    eprintln!("warning: telemetry disabled: {e}");
                    None
                }
            });
            // the mission flown, built once for the path-error metric
            let path_mission = paper_mission_with_loiter(opts.loiter_seconds).ok();
            let mut acc = MetricAccumulator::new(MetricAccumulator::limits_of(&opts.params));
            let mut last_t = 0.0;
            let mut log_error: Option<GatewayError> = None;
            let mut frame_buf: Vec<RxFrame> = Vec::with_capacity(4096);
            let mut last_print = 0.0;
            let mut k = 0u64;
            loop {
                let finished = done.load(Ordering::Acquire);
                frame_buf.clear();
                while let Ok(f) = fcons.pop() {
                    frame_buf.push(f);
                }
                if log_error.is_none()
                    && let Err(e) = logs.frames(&frame_buf)
                {
                    log_error = Some(e);
                }
                while let Ok(r) = cons.pop() {
                    let path_error = path_mission.as_ref().map(|m| m.path_error(r.tel.leg as usize, r.pos)).unwrap_or(f64::NAN);
                    acc.add(&r.tel, [r.tel.roll, r.tel.pitch], [r.tel.rates.p, r.tel.rates.q, r.tel.rates.r], path_error, r.sup.faulty);
                    let sample = Sample { t: r.t, phase: r.tel.phase, leg: r.tel.leg, pos: [r.pos.n, r.pos.e, r.altitude], va: r.va, roll: r.tel.roll, pitch: r.tel.pitch, telemetry: r.tel, surfaces: r.surfaces, true_rates: [f64::NAN; 3], path_error };
                    if let Some(tp) = telemetry.as_mut() {
                        let stats = crate::telemetry::StatsView {
                            status: serde_json::json!({"armed": r.sup.armed, "failsafe": r.sup.failsafe, "lost_channel": r.sup.lost_channel, "missing_feedback": r.sup.missing_feedback, "bus_state": r.bus, "plant_sim_time": r.plant.sim_time}),
                            faults: serde_json::json!({"active": r.plant.active_faults, "faulty_surfaces": r.sup.faulty, "crashed": r.plant.crashed}),
                            ..Default::default()
                        };
                        tp.publish(&sample, &stats);
                    }
                    last_t = r.t;
                    if k.is_multiple_of(5)
                        && log_error.is_none()
                        && let Err(e) = logs.sample(&sample)
                    {
                        log_error = Some(e);
                    }
                    k += 1;
                    if opts.progress && r.t - last_print >= 1.0 {
                        last_print = r.t;
                        eprintln!(
                            "t={:6.1}s {:?} {:?} leg {} alt {:5.1} m bank {:5.1}° armed={} failsafe={:?} faulty={:04b} bus={:?} plant t={:.1}",
                            r.t, r.tel.mode, r.tel.phase, r.tel.leg, r.altitude, r.tel.roll.to_degrees(), r.sup.armed, r.sup.failsafe, r.sup.faulty, r.bus, r.plant.sim_time
                        );
                    }
                }
                if finished && fcons.is_empty() && cons.is_empty() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let finished = logs.finish();
            (acc, last_t, log_error.map_or(finished, Err))
        });
        let rt = s.spawn(|| {
            // Ends the logger however this thread ends, a panic included.
            let _done = SetOnDrop(&done);
            let setup = setup_current_thread(opts.priority, opts.cpu);
            let period = 1.0 / opts.rate_hz;
            let mut timer = PeriodicTimer::new(period);
            let mut stats = LoopStats::default();
            let t0 = monotonic();
            let mut last = t0;
            let mut dropped = 0u64;
            let reason;
            let mut completed = false;
            loop {
                let (latency, missed) = timer.wait();
                let start = PeriodicTimer::now_ns();
                let now = monotonic();
                let dt = (now - last).clamp(0.002, 0.04);
                last = now;
                stats.wake.record(latency);
                stats.overruns += missed;
                ctl.set_loop_overruns(stats.overruns);
                // one clock: received frames are stamped with CLOCK_MONOTONIC too
                let act = ctl.step_bus(&mut port, now, dt);
                let sup = *ctl.supervisor();
                let ap = ctl.autopilot();
                let ch = ctl.channels();
                use dbc::Channel::*;
                let rec = Record {
                    t: now - t0,
                    tel: *ap.telemetry(),
                    pos: Ne::new(ch.get(GnssNorth), ch.get(GnssEast)),
                    altitude: ch.get(BaroAlt),
                    va: ch.get(AirTas),
                    surfaces: [
                        ch.get(FbLeftAileronPos),
                        ch.get(FbRightAileronPos),
                        ch.get(FbElevatorPos),
                        ch.get(FbRudderPos),
                    ],
                    sup,
                    plant: *ctl.plant_report(),
                    bus: port.bus_state(),
                };
                if prod.push(rec).is_err() {
                    dropped += 1;
                }
                stats.compute.record(PeriodicTimer::now_ns() - start);
                let _ = act;
                if ap.mission_complete() {
                    completed = true;
                    reason = "mission complete: landed and stopped".to_string();
                    break;
                }
                if ctl.plant_report().crashed {
                    reason = "the plant reports a crash".to_string();
                    break;
                }
                if !sup.armed && now - t0 > opts.arm_timeout {
                    reason =
                        crate::supervisor::not_armed_reason(sup.missing_feedback, opts.arm_timeout);
                    break;
                }
                if now - t0 > opts.max_time {
                    reason = format!("gave up after {:.0} s", opts.max_time);
                    break;
                }
                if STOP.load(Ordering::Relaxed) {
                    reason = "stopped by signal".to_string();
                    break;
                }
                if inject_panic_after.is_some_and(|t| now - t0 > t) {
                    panic!("injected panic (HIL_INJECT_RT_PANIC_AFTER)");
                }
            }
            (
                setup,
                stats,
                completed,
                reason,
                dropped,
                *ctl.rx_stats(),
                *ctl.supervisor(),
                port.stats(),
                *port.errors(),
            )
        });
        (rt.join(), logger.join())
    });
    let (acc, last_t, logged) = log_result.map_err(|_| GatewayError::Output {
        path: "logger thread".into(),
        message: "panicked".into(),
    })?;
    // A panic of the real-time thread still ends in written, flushed logs
    // and a run object that says why.
    let (rt, stats, completed, reason, dropped, rx, sup, tx, bus_errors, panicked) = match rt_result
    {
        Ok((rt, stats, completed, reason, dropped, rx, sup, tx, bus_errors)) => (
            rt, stats, completed, reason, dropped, rx, sup, tx, bus_errors, None,
        ),
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            (
                RtSetup::default(),
                LoopStats::default(),
                false,
                format!("the real-time thread panicked: {msg}"),
                0,
                *ctl.rx_stats(),
                *ctl.supervisor(),
                port.stats(),
                *port.inner.errors(),
                Some(msg),
            )
        }
    };
    let mut metrics = acc.finish(&spec, completed, None, last_t);
    metrics.why_ended.clone_from(&reason);
    let outcome = GatewayOutcome {
        completed,
        reason,
        metrics,
        timing: stats.report(),
        rt,
        rx,
        tx,
        bus_errors,
        supervisor: sup,
        telemetry_dropped: dropped,
        log_frames_dropped: port.dropped,
    };
    crate::report::write_json(&o.out.join("metrics.json"), &outcome.metrics)?;
    crate::report::write_json(&o.out.join("gateway.json"), &outcome)?;
    logged?;
    if let Some(msg) = panicked {
        return Err(GatewayError::Output {
            path: "real-time thread".into(),
            message: format!(
                "panicked ({msg}); logs flushed and the run object written to {}",
                o.out.display()
            ),
        });
    }
    Ok(outcome)
}

/// Sets a flag when dropped (also while unwinding from a panic).
struct SetOnDrop<'a>(&'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// A port that copies every received and sent frame into a bounded
/// lock-free queue for the logger (never blocks; drops when full).
struct TeePort {
    inner: SocketCanPort,
    tee: rtrb::Producer<RxFrame>,
    dropped: u64,
}

impl TeePort {
    fn copy(&mut self, f: RxFrame) {
        if self.tee.push(f).is_err() {
            self.dropped += 1;
        }
    }

    fn bus_state(&self) -> crate::socketcan_port::BusState {
        self.inner.bus_state()
    }

    fn errors(&self) -> &BusErrors {
        self.inner.errors()
    }
}

impl CanPort for TeePort {
    fn send(&mut self, f: &dbc::Frame, time: f64) {
        self.inner.send(f, time);
        self.copy(RxFrame { frame: *f, time });
    }

    fn recv(&mut self) -> Option<RxFrame> {
        let f = self.inner.recv()?;
        self.copy(f);
        Some(f)
    }

    fn stats(&self) -> crate::can_bus::TransportStats {
        self.inner.stats()
    }
}

/// `hil plant` options.
#[derive(Debug, Clone)]
pub struct PlantOptions {
    /// CAN interface.
    pub can: String,
    /// Faults at start or at a time.
    pub faults: Vec<Fault>,
    /// Wind.
    pub wind: WindConfig,
    /// Seed.
    pub seed: u64,
    /// Stop after this long (s of wall time).
    pub duration: f64,
    /// SCHED_FIFO priority.
    pub priority: i32,
    /// Read `fault SPEC` lines from standard input while running.
    pub stdin_commands: bool,
}

/// The end of a plant run.
#[derive(Debug, Clone, Serialize)]
pub struct PlantOutcome {
    /// Why it ended.
    pub reason: String,
    /// Sim time reached (s).
    pub sim_time: f64,
    /// Crashed.
    pub crashed: bool,
    /// Landed and stopped.
    pub landed: bool,
    /// Physics steps that had to be caught up after late wake-ups.
    pub caught_up: u64,
    /// Receive counters.
    pub rx: crate::bus_codec::RxStats,
    /// Real-time set-up.
    pub rt: RtSetup,
}

/// Runs `hil plant` until the aircraft has landed and stopped, crashed,
/// [`STOP`] is set or `duration` has passed.
pub fn run_plant(o: &PlantOptions) -> Result<PlantOutcome, GatewayError> {
    let (db, map) = bench_bus()?;
    let mut cfg = PlantConfig::aerosonde(o.seed);
    cfg.wind = o.wind;
    cfg.faults = o.faults.clone();
    let plant = Plant::new(cfg)?;
    let ids: Vec<(u32, bool)> = db
        .messages
        .iter()
        .filter(|m| m.transmitter.as_deref() == Some("GATEWAY"))
        .map(|m| (m.id, m.extended))
        .collect();
    let mut node = PlantNode::new(plant, db, &map);
    let mut port = SocketCanPort::open(&o.can, &ids).map_err(|e| can_open_error(&o.can, e))?;
    let (mut fprod, mut fcons) = rtrb::RingBuffer::<Fault>::new(16);
    if o.stdin_commands {
        std::thread::spawn(move || {
            let mut line = String::new();
            while std::io::stdin()
                .read_line(&mut line)
                .map(|n| n > 0)
                .unwrap_or(false)
            {
                let l = line.trim();
                if let Some(spec) = l.strip_prefix("fault ") {
                    match spec.parse::<Fault>() {
                        Ok(f) => {
                            if fprod.push(f).is_ok() {
                                eprintln!("plant: fault {f} queued");
                            }
                        }
                        Err(e) => eprintln!("plant: {e}"),
                    }
                } else if !l.is_empty() {
                    eprintln!(
                        "plant: unknown command `{l}` (expected: fault CHANNEL:KIND[:VALUE][@T])"
                    );
                }
                line.clear();
            }
        });
    }
    let rt = setup_current_thread(o.priority, None);
    for w in &rt.warnings {
        eprintln!("plant: warning: {w}");
    }
    let dt = node.plant().dt();
    let mut timer = PeriodicTimer::new(dt);
    let start = monotonic();
    let mut caught_up = 0u64;
    let mut stopped_since: Option<f64> = None;
    let reason = loop {
        let (_, missed) = timer.wait();
        while let Ok(f) = fcons.pop() {
            if let Err(e) = node.plant_mut().inject(f) {
                eprintln!("plant: {e}");
            }
        }
        let n = 1 + missed.min(50);
        caught_up += n - 1;
        for _ in 0..n {
            node.tick(&mut port);
        }
        let st = *node.plant().status();
        let now = monotonic() - start;
        if st.crash.is_some() {
            // keep reporting the crash for a moment so the gateway sees it
            if stopped_since.is_none() {
                stopped_since = Some(now);
            }
            if now - stopped_since.unwrap_or(now) > 0.5 {
                break format!("crashed: {:?}", st.crash);
            }
            continue;
        }
        let v = node.plant().truth().vel;
        let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
        if st.on_ground && st.has_flown && node.plant().time() > 5.0 && speed < 0.5 {
            let since = *stopped_since.get_or_insert(now);
            if now - since > 2.0 {
                break "landed and stopped".to_string();
            }
        }
        if now > o.duration {
            break format!("duration of {:.0} s reached", o.duration);
        }
        if STOP.load(Ordering::Relaxed) {
            break "stopped by signal".to_string();
        }
    };
    let st = *node.plant().status();
    Ok(PlantOutcome {
        reason,
        sim_time: node.plant().time(),
        crashed: st.crash.is_some(),
        landed: st.on_ground && st.crash.is_none() && st.has_flown,
        caught_up,
        rx: *node.rx_stats(),
        rt,
    })
}

/// `hil latency`: the gateway's real-time loop (same set-up, timer and
/// control-path work on the in-memory bus with a plant node feeding it)
/// without CAN hardware, for a latency comparison with `cyclictest` run
/// side by side. Returns the timing report.
pub fn run_latency(
    seconds: f64,
    rate_hz: f64,
    priority: i32,
    cpu: Option<usize>,
    telemetry: Option<crate::telemetry::TelemetryConfig>,
) -> Result<(RtSetup, LoopReport), GatewayError> {
    // Optional telemetry: the loop hands a sample per cycle to a publisher
    // thread through a bounded SPSC queue, exactly as `hil gateway` does.
    let (mut prod, mut cons) = rtrb::RingBuffer::<Sample>::new(4096);
    let publishing = telemetry.is_some();
    let done = std::sync::Arc::new(AtomicBool::new(false));
    let done2 = done.clone();
    let publisher = telemetry.map(|cfg| {
        std::thread::spawn(move || -> Result<u64, GatewayError> {
            let mut tp = crate::telemetry::TelemetryPublisher::open(cfg)?;
            let stats = crate::telemetry::StatsView::default();
            let mut n = 0;
            while !done2.load(Ordering::Acquire) {
                while let Ok(s) = cons.pop() {
                    tp.publish(&s, &stats);
                    n += 1;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            Ok(n)
        })
    });
    let (db, map) = bench_bus()?;
    let ap = controller::Autopilot::new(
        AutopilotParams {
            adaptive: controller::params::AdaptiveParams {
                enabled: true,
                ..Default::default()
            },
            ..Default::default()
        },
        crate::scenario::paper_mission()?,
    )?;
    let mut ctl = ControlPath::new(ap, 0.1, db.clone(), &map);
    let mut node = PlantNode::new(Plant::new(PlantConfig::aerosonde(1))?, db, &map);
    let mut bus = crate::can_bus::MemBus::new(256);
    let ticks = ((1.0 / rate_hz) / node.plant().dt()).round().max(1.0) as usize;
    let handle = std::thread::spawn(move || {
        let setup = setup_current_thread(priority, cpu);
        let mut timer = PeriodicTimer::new(1.0 / rate_hz);
        let mut stats = LoopStats::default();
        let n = (seconds * rate_hz) as u64;
        for _ in 0..n {
            let (lat, missed) = timer.wait();
            let start = PeriodicTimer::now_ns();
            stats.wake.record(lat);
            stats.overruns += missed;
            let now = node.plant().time();
            let _ = ctl.step_bus(&mut bus.port(crate::can_bus::End::A), now, 1.0 / rate_hz);
            if publishing {
                let t = node.plant().truth();
                let tel = *ctl.autopilot().telemetry();
                let _ = prod.push(Sample::of(t, tel, 0.0));
            }
            stats.compute.record(PeriodicTimer::now_ns() - start);
            for _ in 0..ticks {
                node.tick(&mut bus.port(crate::can_bus::End::B));
            }
            if STOP.load(Ordering::Relaxed) {
                break;
            }
        }
        (setup, stats.report())
    });
    let r = handle.join().map_err(|_| GatewayError::Output {
        path: "latency thread".into(),
        message: "panicked".into(),
    });
    done.store(true, Ordering::Release);
    if let Some(p) = publisher {
        p.join().map_err(|_| GatewayError::Output {
            path: "telemetry thread".into(),
            message: "panicked".into(),
        })??;
    }
    r
}
