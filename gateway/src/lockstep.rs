//! The lockstep runner: controller and plant in one process on a simulated
//! clock, as fast as the CPU allows. The plant steps at its physics rate;
//! every `physics_hz / control_hz` steps the control path runs once. By
//! default every value crosses an in-memory CAN bus as frames coded with
//! the bench DBC (the plant node sends sensor and feedback frames at their
//! cycle times; the control path sends command frames each cycle).

use controller::{ActuatorCommands, Autopilot, AutopilotParams, FlightPhase, Telemetry};
use plant_sim::{Plant, SurfaceCommands};

use crate::bus_codec::RxStats;
use crate::can_bus::{End, MemBus, TransportStats};
use crate::control_path::ControlPath;
use crate::plant_node::PlantNode;
use serde::{Deserialize, Serialize};

use crate::error::GatewayError;
use crate::metrics::{MetricAccumulator, RunMetrics};
use crate::scenario::{RunSpec, paper_mission};

/// Control rate (Hz): PX4's 250 Hz lockstep.
pub const CONTROL_HZ: f64 = 250.0;

/// How long (s of controller time) the lockstep runner waits for the plant
/// to be armed (every servo's feedback live) before it gives up.
pub const ARM_TIMEOUT: f64 = 10.0;

/// One row of the recorded time series.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Sim time (s).
    pub t: f64,
    /// Phase of flight.
    pub phase: FlightPhase,
    /// Mission leg.
    pub leg: u8,
    /// True position north, east (m) and altitude (m).
    pub pos: [f64; 3],
    /// True airspeed (m/s).
    pub va: f64,
    /// True bank, elevation (rad).
    pub roll: f64,
    /// True elevation (rad).
    pub pitch: f64,
    /// The autopilot's snapshot.
    pub telemetry: Telemetry,
    /// Measured surface positions (rad): left, right aileron, elevator, rudder.
    pub surfaces: [f64; 4],
    /// True body rates p, q, r (rad/s); NaN where no truth exists (the
    /// real-time gateway).
    pub true_rates: [f64; 3],
    /// Distance to the desired path (m).
    pub path_error: f64,
}

impl Sample {
    /// The sample of one control step: the true state, the autopilot's
    /// snapshot and the distance to the path.
    pub fn of(truth: &plant_sim::Truth, telemetry: Telemetry, path_error: f64) -> Self {
        Self {
            t: truth.time,
            phase: telemetry.phase,
            leg: telemetry.leg,
            pos: [truth.pos[0], truth.pos[1], -truth.pos[2]],
            va: truth.va,
            roll: truth.euler[0],
            pitch: truth.euler[1],
            telemetry,
            surfaces: [
                truth.surfaces.left_aileron,
                truth.surfaces.right_aileron,
                truth.surfaces.elevator,
                truth.surfaces.rudder,
            ],
            true_rates: truth.rates,
            path_error,
        }
    }
}

/// The outcome of one flight.
#[derive(Debug, Clone)]
pub struct FlightResult {
    /// What was flown.
    pub spec: RunSpec,
    /// Metrics (not yet normalised).
    pub metrics: RunMetrics,
    /// Time series at `record_hz`.
    pub samples: Vec<Sample>,
    /// Simulated seconds flown.
    pub sim_time: f64,
    /// Bus counters.
    pub bus: BusReport,
    /// Every frame on the bus, if captured.
    pub frames: Vec<crate::can_bus::RxFrame>,
}

/// Maps the autopilot's outputs to the plant's inputs (same units).
pub fn to_plant(a: &ActuatorCommands) -> SurfaceCommands {
    SurfaceCommands {
        left_aileron: a.left_aileron,
        right_aileron: a.right_aileron,
        elevator: a.elevator,
        rudder: a.rudder,
        throttle: a.throttle,
    }
}

/// How the controller and the plant exchange values.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum Exchange {
    /// CAN frames on an in-memory bus, coded with the bench DBC and bus map
    /// (the quantisation and rates of the real bench).
    #[default]
    Frames,
    /// Direct function calls (no quantisation; every sensor sample).
    Direct,
}

/// What a flight hands out while it flies: every control step's sample,
/// and (with [`RunnerOptions::stream_frames`]) the bus frames as they pass.
/// A closure `|s: &Sample| …` is a sink that takes the samples only.
pub trait FlightSink {
    /// One control step.
    fn sample(&mut self, s: &Sample);
    /// Frames that crossed the bus since the last call.
    fn frames(&mut self, _frames: &[crate::can_bus::RxFrame]) {}
}

impl<F: FnMut(&Sample)> FlightSink for F {
    fn sample(&mut self, s: &Sample) {
        self(s)
    }
}

/// Options of the runner.
#[derive(Debug, Clone, Copy)]
pub struct RunnerOptions {
    /// Time-series recording rate (Hz); 0 records nothing.
    pub record_hz: f64,
    /// Frames or direct calls.
    pub exchange: Exchange,
    /// Keep every bus frame (for a candump log).
    pub capture_frames: bool,
    /// Pace the simulation at wall-clock speed (for live dashboards).
    pub realtime: bool,
    /// Hand the bus frames to the sink as they pass instead of keeping
    /// them for [`FlightResult::frames`] (implies capturing them).
    pub stream_frames: bool,
    /// Ends the flight early (not completed) when set, e.g. by a signal
    /// handler of the binary.
    pub stop: Option<&'static std::sync::atomic::AtomicBool>,
}

impl Default for RunnerOptions {
    fn default() -> Self {
        Self {
            record_hz: 50.0,
            exchange: Exchange::Frames,
            capture_frames: false,
            realtime: false,
            stream_frames: false,
            stop: None,
        }
    }
}

/// The bench database and bus map (embedded copies of `dbc/hil.dbc` and
/// `dbc/busmap.toml`).
pub fn bench_bus() -> Result<(dbc::Database, dbc::BusMap), GatewayError> {
    let db = dbc::bench_database()?;
    let map = dbc::BusMap::from_str_named(dbc::busmap::BENCH_BUSMAP, "dbc/busmap.toml", &db)?;
    Ok((db, map))
}

/// Flies `spec` with the autopilot parameters `base` in lockstep.
pub fn fly(
    spec: &RunSpec,
    base: &AutopilotParams,
    opts: RunnerOptions,
) -> Result<FlightResult, GatewayError> {
    fly_with(spec, base, opts, |_: &Sample| {})
}

/// As [`fly`], handing every control step's sample (and, if asked, the
/// bus frames) to `sink`.
pub fn fly_with(
    spec: &RunSpec,
    base: &AutopilotParams,
    opts: RunnerOptions,
    mut sink: impl FlightSink,
) -> Result<FlightResult, GatewayError> {
    let wall0 = std::time::Instant::now();
    let mission = paper_mission()?;
    let params = spec.autopilot_params(base);
    let ap = Autopilot::new(params, mission)?;
    let cfg = spec.plant_config();
    let gnss_delay = cfg.sensors.gnss_delay;
    let plant = Plant::new(cfg)?;
    let (db, map) = bench_bus()?;
    let mut ctl = ControlPath::new(ap, gnss_delay, db.clone(), &map);
    let mut node = PlantNode::new(plant, db, &map);
    let mut bus = MemBus::new(256);
    bus.capture(opts.capture_frames || opts.stream_frames);
    let ticks_per_control = (node.plant().config().physics_hz / CONTROL_HZ)
        .round()
        .max(1.0) as u64;
    let dt_control = ticks_per_control as f64 * node.plant().dt();
    let record_every = if opts.record_hz > 0.0 {
        ((CONTROL_HZ / opts.record_hz).round() as u64).max(1)
    } else {
        u64::MAX
    };
    let mut acc = MetricAccumulator::new(MetricAccumulator::limits_of(&params));
    let mut samples = Vec::with_capacity(if opts.record_hz > 0.0 {
        (spec.max_time * opts.record_hz) as usize + 1
    } else {
        0
    });
    let mut fresh = node.plant().sensors().fresh;
    let mut k: u64 = 0;
    let mut ended: Option<String> = None;
    loop {
        // Control path.
        let now = node.plant().time();
        match opts.exchange {
            Exchange::Frames => {
                ctl.step_bus(&mut bus.port(End::A), now, dt_control);
            }
            Exchange::Direct => {
                let mut sensors = *node.plant().sensors();
                sensors.fresh = fresh;
                fresh = 0;
                let act = ctl.step_with_sensors(&sensors, dt_control);
                node.plant_mut().set_commands(&to_plant(&act));
            }
        }
        let ap = ctl.autopilot();
        let tel = *ap.telemetry();
        let truth = *node.plant().truth();
        let pos = controller::Ne::new(truth.pos[0], truth.pos[1]);
        let path_error = ap.mission().path_error(tel.leg as usize, pos);
        acc.add(
            &tel,
            [truth.euler[0], truth.euler[1]],
            truth.rates,
            path_error,
            ctl.supervisor().faulty,
        );
        let sample = Sample::of(&truth, tel, path_error);
        sink.sample(&sample);
        if opts.stream_frames {
            sink.frames(bus.captured());
            bus.clear_captured();
        }
        if opts.realtime {
            let ahead = truth.time - wall0.elapsed().as_secs_f64();
            if ahead > 0.0 {
                std::thread::sleep(std::time::Duration::from_secs_f64(ahead));
            }
        }
        if k.is_multiple_of(record_every) {
            samples.push(sample);
        }
        k += 1;
        // Every run is bounded: by the mission, a crash, the plant's clock,
        // and (through frames) an arming timeout on the controller's clock,
        // since an unarmed plant never advances its own.
        let controller_time = k as f64 * dt_control;
        if ap.mission_complete() {
            ended = Some("mission completed".into());
        } else if opts
            .stop
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed))
        {
            ended = Some("interrupted by a signal".into());
        } else if let Some(c) = node.plant().status().crash {
            ended = Some(format!("crashed: it {c}"));
        } else if node.plant().time() >= spec.max_time {
            ended = Some(format!(
                "time limit: {:.0} s of flight without completing the mission",
                spec.max_time
            ));
        } else if opts.exchange == Exchange::Frames
            && !node.armed()
            && controller_time >= ARM_TIMEOUT
        {
            ended = Some(crate::supervisor::not_armed_reason(
                ctl.supervisor().missing_feedback,
                ARM_TIMEOUT,
            ));
        } else if controller_time >= spec.max_time + ARM_TIMEOUT {
            ended = Some(format!(
                "time limit: {:.0} s of controller time",
                spec.max_time + ARM_TIMEOUT
            ));
        }
        if ended.is_some() {
            break;
        }
        // Plant physics until the next control step.
        for _ in 0..ticks_per_control {
            match opts.exchange {
                Exchange::Frames => node.tick(&mut bus.port(End::B)),
                Exchange::Direct => {
                    node.plant_mut().step();
                    fresh |= node.plant().sensors().fresh;
                }
            }
        }
    }
    let status = *node.plant().status();
    let complete = ctl.autopilot().mission_complete();
    let mut metrics = acc.finish(
        spec,
        complete && status.crash.is_none(),
        status.crash,
        node.plant().time(),
    );
    metrics.why_ended = ended.unwrap_or_default();
    Ok(FlightResult {
        spec: spec.clone(),
        metrics,
        samples,
        sim_time: node.plant().time(),
        bus: BusReport {
            gateway_rx: *ctl.rx_stats(),
            plant_rx: *node.rx_stats(),
            gateway_tx: bus.stats(End::A),
            plant_tx: bus.stats(End::B),
        },
        frames: bus.captured().to_vec(),
    })
}

/// Bus counters of a flight (all zero for the direct exchange).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct BusReport {
    /// What the gateway received.
    pub gateway_rx: RxStats,
    /// What the plant received.
    pub plant_rx: RxStats,
    /// Gateway port counters.
    pub gateway_tx: TransportStats,
    /// Plant port counters.
    pub plant_tx: TransportStats,
}
