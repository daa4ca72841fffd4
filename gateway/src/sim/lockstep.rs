//! The lockstep runner: controller and plant in one process on a simulated
//! clock, as fast as the CPU allows. The plant steps at its physics rate;
//! every `physics_hz / control_hz` steps the control path runs once. By
//! default every value crosses an in-memory CAN bus as frames coded with
//! the profile's DBC (the plant node sends sensor and feedback frames at their
//! cycle times; the control path sends command frames each cycle).

use controller::{ActuatorCommands, Autopilot, AutopilotParams};
use plant_sim::{Plant, SurfaceCommands};

use crate::bus::codec::RxStats;
use crate::bus::mem_bus::{End, MemBus};
use crate::bus::port::TransportStats;
use crate::node::control_path::ControlPath;
use crate::node::estimator::SensorSample;
use crate::node::plant_node::PlantNode;

use crate::error::GatewayError;
use crate::profile::Profile;
use crate::record::{FlightRecord, StateView};
use crate::sim::metrics::{MetricAccumulator, RunMetrics};
use crate::sim::scenario::RunSpec;
use crate::sim::starvation::{Deaf, Stalls, Starvation};

/// Most samples a flight keeps in memory for its plots (at 50 Hz, 2.8 h).
pub const MAX_KEPT: usize = 500_000;

/// `why_ended` of a flight the stop flag ended.
pub const INTERRUPTED: &str = "interrupted by a signal";

/// Control rate (Hz): PX4's 250 Hz lockstep.
pub const CONTROL_HZ: f64 = 250.0;

/// How long (s of controller time) the lockstep runner waits for the plant
/// to be armed (every servo's feedback live) before it gives up.
pub const ARM_TIMEOUT: f64 = 10.0;

/// The outcome of one flight.
#[derive(Debug, Clone)]
pub struct FlightResult {
    /// The run's definition (α_d, RCAC, fault, wind, seed).
    pub spec: RunSpec,
    /// Metrics (not yet normalised).
    pub metrics: RunMetrics,
    /// Time series at `record_hz`.
    pub samples: Vec<FlightRecord>,
    /// Simulated seconds flown.
    pub sim_time: f64,
    /// Frames received and sent by each node on the in-memory bus.
    pub bus: BusReport,
    /// Every frame on the bus, if captured.
    pub frames: Vec<crate::bus::port::RxFrame>,
    /// The mission flown (local frame about home).
    pub mission: controller::Mission,
    /// What simulated starvation did (zero without it).
    pub starvation: StarvationReport,
    /// The gateway supervisor's final state (failsafe entries and
    /// recoveries, flagged surfaces; default with direct calls).
    pub supervisor: crate::node::supervisor::SupervisorState,
    /// The battery at the end: the plant's truth and the gateway's
    /// estimate.
    pub battery: BatteryReport,
    /// HIL: the age of each hardware servo's report the plant flew on
    /// (None for an emulated servo).
    pub feedback_ages: [Option<crate::rt::histogram::Percentiles>; 4],
    /// The metrics as the plant node judges them from its truth at each of
    /// the gateway's setpoint frames (what `hil plant --out` writes).
    pub plant_judged: crate::node::plant_node::TruthMetrics,
    /// The plant's tick at which the catapult fired, and its transmit
    /// schedule's period (ticks).
    pub launch_tick: Option<(u64, u64)>,
    /// The physics step of each control period after which the control
    /// step ran (0..3 at 1 kHz and 250 Hz; the last, 3, by default).
    pub control_after_tick: u64,
}

/// The flight battery at the end of a flight.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BatteryReport {
    /// The plant's state of charge (truth, 0..1).
    pub true_soc: f64,
    /// The plant's terminal voltage (truth, V).
    pub true_voltage: f64,
    /// Charge the plant's pack gave (truth, mAh).
    pub true_drawn_mah: f64,
    /// The gateway's estimate (unknown with direct calls).
    pub estimate: crate::node::battery_monitor::PowerView,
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

/// The gateway's sensor sample from the simulator's sensors (the direct
/// exchange); `fresh` holds the freshness bits gathered since the last
/// control step.
pub fn sensor_sample(s: &plant_sim::sensors::SensorOutputs, fresh: u8) -> SensorSample {
    SensorSample {
        attitude: s.ahrs.euler,
        rates: s.ahrs.rates,
        accel: s.imu.accel,
        ias: s.air.ias,
        tas: s.air.tas,
        baro_altitude: s.baro_altitude,
        gnss_pos: s.gnss.pos,
        gnss_vel: s.gnss.vel,
        gnss_fresh: fresh & plant_sim::sensors::fresh::GNSS != 0,
    }
}

/// How the controller and the plant exchange values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Exchange {
    /// CAN frames on an in-memory bus, coded with the profile's DBC and bus map
    /// (the quantisation and rates of the real bench).
    #[default]
    Frames,
    /// Direct function calls (no quantisation; every sensor sample).
    Direct,
}

/// What a flight hands out while it flies: every control step's sample,
/// and (with [`RunnerOptions::stream_frames`]) the bus frames as they pass.
/// A closure `|s: &FlightRecord| …` is a sink that takes the samples only.
pub trait FlightSink {
    /// One control step.
    fn sample(&mut self, s: &FlightRecord);
    /// Frames that crossed the bus since the last call.
    fn frames(&mut self, _frames: &[crate::bus::port::RxFrame]) {}
}

impl<F: FnMut(&FlightRecord)> FlightSink for F {
    fn sample(&mut self, s: &FlightRecord) {
        self(s)
    }
}

/// Options of the runner.
#[derive(Debug, Clone, Copy)]
pub struct RunnerOptions<'a> {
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
    pub stop: Option<&'a std::sync::atomic::AtomicBool>,
    /// The airframe profile (DBC, bus map, calibration, arming, home,
    /// mission); `None` is the built-in bench profile. With explicit
    /// arming, the runner requests arming once every servo answers (a
    /// pilot who presses arm as soon as the checks pass).
    pub profile: Option<&'a Profile>,
    /// CPU starvation simulated on the sim clock (through frames only):
    /// the gateway's cycles and the plant's bus exchange stall as on a busy
    /// host ([`Starvation`]).
    pub starvation: Option<Starvation>,
    /// A HIL bench on the simulated clock (through frames only): the
    /// profile's hardware servos are `hil servos`' nodes, with their own
    /// model, on a third end of the bus, and the plant flies on their
    /// reports.
    pub hil: Option<HilBench>,
    /// Where in each sensor period the control step runs (through frames
    /// only; `None`: after the period's last physics step, as lockstep
    /// always has): the phase a real-time gateway steps at.
    pub control_phase: Option<ControlPhase>,
}

/// Where a lockstep control step falls in the plant's sensor period, so
/// that a lockstep flight has the real-time path's delays.
///
/// The plant runs its physics at 1 kHz and sends its IMU burst on three
/// consecutive physics steps of each 4 ms period: `IMU_RATES` (gyro)
/// after step 0, `ATTITUDE` after step 1, `IMU_ACCEL` after step 2. By
/// default a lockstep control step runs after step 3, so it flies on a
/// gyro sample 3 ms old and an attitude 2 ms old, and its commands act
/// from the next physics step. A real-time gateway's step falls wherever
/// its own timer puts it (`--trigger timer`: a random phase per run), or
/// just after the attitude's arrival (`--trigger sensors`: after step 1,
/// gyro 1 ms old, attitude fresh). Commands that reach the plant within
/// a millisecond act from its next physics step in both; the frames'
/// transmission times (about 0.13 ms per 8-byte frame at 1 Mbit/s) stay
/// within that step and are not modelled.
///
/// What does move J is where the launch falls in the plant's schedule: the
/// GNSS fixes come at 10 Hz, and their phase against the catapult's shot
/// decides when the gateway sees a leg's acceptance radius crossed. In
/// real time that phase is whatever the arming made it; `hil plant --out`
/// reports it (`launch_tick`), and `launch_tick` here flies lockstep with
/// the launch on that tick of the schedule (the control phase then
/// follows from it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControlPhase {
    /// The physics step of the period (0..3) after which the control step
    /// runs; 3 is lockstep's default.
    pub after_tick: u64,
    /// The plant's tick at which the catapult fires, modulo the transmit
    /// schedule's period (as `hil plant --out` reports it); `None`: where
    /// lockstep's own arming puts it.
    pub launch_tick: Option<u64>,
}

impl ControlPhase {
    /// The phase of `hil gateway --trigger sensors`: just after the
    /// attitude frame (physics step 1).
    pub const SENSOR_TRIGGERED: Self = Self {
        after_tick: 1,
        launch_tick: None,
    };

    /// The physics ticks to shift the plant's schedule by before the
    /// first control step, for a flight of `ticks_per_control` physics
    /// steps per control step.
    fn shift(
        &self,
        spec: &RunSpec,
        base: &AutopilotParams,
        opts: RunnerOptions<'_>,
        ticks_per_control: u64,
    ) -> Result<u64, GatewayError> {
        let Some(want) = self.launch_tick else {
            return Ok((self.after_tick + 1) % ticks_per_control);
        };
        // the launch's tick moves with the shift: probe where it falls and
        // correct (the arming's control step can move by one)
        let mut shift = 0;
        for _ in 0..4 {
            let (tick, period) = probe_launch(spec, base, opts, shift)?;
            let off = (want % period + period - tick % period) % period;
            if off == 0 {
                return Ok(shift);
            }
            shift += off;
        }
        let (tick, period) = probe_launch(spec, base, opts, shift)?;
        Err(GatewayError::Refused(format!(
            "cannot place the launch on tick {want} of the plant's {period}-tick schedule ({} asked for): the arming moved with every shift, the last launch fell on tick {}",
            want % period,
            tick % period
        )))
    }
}

/// Where a lockstep flight's launch falls with the schedule shifted by
/// `shift` ticks, and the schedule's period: the flight flown up to its
/// launch only.
fn probe_launch(
    spec: &RunSpec,
    base: &AutopilotParams,
    opts: RunnerOptions<'_>,
    shift: u64,
) -> Result<(u64, u64), GatewayError> {
    let opts = RunnerOptions {
        record_hz: 0.0,
        capture_frames: false,
        stream_frames: false,
        realtime: false,
        control_phase: None,
        ..opts
    };
    let mut run = Lockstep::new(spec, base, opts)?;
    run.shift_schedule(shift);
    for k in 1.. {
        run.control_step();
        if let Some(t) = run.node.launch_tick() {
            return Ok((t, run.node.schedule_period()));
        }
        if run.why_ended(k as f64 * run.dt_control).is_some() {
            break;
        }
        run.physics();
    }
    Err(GatewayError::Refused(
        "the flight never launched: no launch tick to place".into(),
    ))
}

/// A HIL bench flown in lockstep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HilBench {
    /// The emulated servos' dynamics.
    pub model: crate::node::servo_node::ServoModel,
    /// How the plant forms the deflection between two reports.
    pub hold: crate::node::hardware_feedback::HoldMode,
    /// Seed of the servos' feedback noise.
    pub seed: u64,
    /// Commands to the servos at sim times (s): what a user types into
    /// `hil servos` (stuck, free, silent, resume).
    pub events: [Option<(f64, crate::node::servo_node::ServoCommand)>; 4],
    /// Each stand-in reports its deflection times this (bus order; 1: as
    /// the profile says): −1 is a feedback of the wrong sign, 0.5 a wrong
    /// scale, a profile that does not describe the servos on the bench.
    pub feedback_gain: [f64; 4],
}

impl HilBench {
    /// `hil servos`' stand-ins with their default model, holding reports,
    /// no commands typed: the bench a HIL profile flies in lockstep.
    pub fn stand_ins(seed: u64) -> Self {
        Self {
            model: crate::node::servo_node::ServoModel::default(),
            hold: crate::node::hardware_feedback::HoldMode::Hold,
            seed,
            events: [None; 4],
            feedback_gain: [1.0; 4],
        }
    }

    /// The stand-ins for `profile`'s hardware servos, if it has any.
    pub fn for_profile(profile: Option<&Profile>, seed: u64) -> Option<Self> {
        profile
            .filter(|p| p.hardware.surfaces != 0)
            .map(|_| Self::stand_ins(seed))
    }
}

impl Default for RunnerOptions<'_> {
    fn default() -> Self {
        Self {
            record_hz: 50.0,
            exchange: Exchange::Frames,
            capture_frames: false,
            realtime: false,
            stream_frames: false,
            stop: None,
            profile: None,
            starvation: None,
            hil: None,
            control_phase: None,
        }
    }
}

/// Flies `spec` with the autopilot parameters `base` in lockstep.
pub fn fly(
    spec: &RunSpec,
    base: &AutopilotParams,
    opts: RunnerOptions<'_>,
) -> Result<FlightResult, GatewayError> {
    fly_with(spec, base, opts, |_: &FlightRecord| {})
}

/// Normalises `metrics` of a flight of `spec` by its reference flight
/// ([`RunSpec::reference`]: the healthy nominal with the same seed and
/// wind), flown here without recording unless `spec` is its own
/// reference.
pub fn normalise_by_reference(
    metrics: &mut RunMetrics,
    spec: &RunSpec,
    base: &AutopilotParams,
    exchange: Exchange,
    profile: Option<&Profile>,
    control_phase: Option<ControlPhase>,
) -> Result<(), GatewayError> {
    let reference = if spec.is_reference() {
        metrics.clone()
    } else {
        let opts = RunnerOptions {
            record_hz: 0.0,
            exchange,
            profile,
            hil: HilBench::for_profile(profile, spec.seed),
            control_phase,
            ..RunnerOptions::default()
        };
        fly(&spec.reference(), base, opts)?.metrics
    };
    metrics.normalise(&reference);
    Ok(())
}

/// As [`fly`], handing every control step's sample (and, if asked, the
/// bus frames) to `sink`.
pub fn fly_with(
    spec: &RunSpec,
    base: &AutopilotParams,
    opts: RunnerOptions<'_>,
    mut sink: impl FlightSink,
) -> Result<FlightResult, GatewayError> {
    let mut run = Lockstep::new(spec, base, opts)?;
    let shift = match opts.control_phase {
        Some(p) if opts.exchange == Exchange::Frames => {
            p.shift(spec, base, opts, run.ticks_per_control)?
        }
        _ => 0,
    };
    // shift the plant's transmit schedule against the control steps once:
    // the steps then fall after physics step `after_tick`, or the launch
    // on the tick asked for
    run.shift_schedule(shift);
    let mut k: u64 = 0;
    let ended = loop {
        run.control_step();
        let sample = run.sample();
        let truth = sample.state();
        let path = controller::PathErrors {
            to_path: sample.path_error,
            cross_track: run.ctl.autopilot().mission().cross_track_error(
                sample.telemetry.leg as usize,
                controller::Ne::new(truth.pos[0], truth.pos[1]),
            ),
        };
        run.metrics.add(
            &sample.telemetry,
            [truth.roll, truth.pitch],
            truth.rates,
            path,
            run.ctl.supervisor().faulty,
        );
        sink.sample(&sample);
        if opts.stream_frames {
            sink.frames(run.bus.captured());
            run.bus.clear_captured();
        }
        if opts.realtime {
            run.pace(sample.t);
        }
        if k.is_multiple_of(run.record_every) {
            run.keep(sample);
        }
        k += 1;
        if let Some(why) = run.why_ended(k as f64 * run.dt_control) {
            break why;
        }
        run.physics();
    };
    Ok(run.finish(ended))
}

/// One lockstep flight in progress: the two nodes, the bus between them
/// and what is recorded.
struct Lockstep<'a> {
    /// Physics steps the plant's schedule was shifted by before the first
    /// control step.
    shift: u64,
    spec: &'a RunSpec,
    opts: RunnerOptions<'a>,
    ctl: ControlPath,
    node: PlantNode,
    bus: MemBus,
    /// HIL: the servo nodes on the bus's third end, their clock (s) and
    /// which of the bench's events have been applied (bits).
    servos: Option<(crate::node::servo_node::ServoNode, f64, u8)>,
    /// Physics steps per control step.
    ticks_per_control: u64,
    /// Control period (s).
    dt_control: f64,
    /// Record one sample every this many control steps.
    record_every: u64,
    metrics: MetricAccumulator,
    samples: Vec<FlightRecord>,
    /// Sensor-freshness bits gathered since the last direct exchange.
    fresh: u8,
    wall0: std::time::Instant,
    /// The gateway's and the plant's stall schedules, if starved.
    stalls: Option<(Stalls, Stalls)>,
    /// Control periods skipped since the gateway last ran, and in all.
    skipped: u64,
    skipped_total: u64,
}

/// What starvation did to a flight (all zero without it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct StarvationReport {
    /// Gateway stalls.
    pub gateway_stalls: u64,
    /// Control cycles skipped.
    pub skipped_cycles: u64,
    /// Plant stalls (no frames in or out).
    pub plant_stalls: u64,
}

impl<'a> Lockstep<'a> {
    fn new(
        spec: &'a RunSpec,
        base: &AutopilotParams,
        opts: RunnerOptions<'a>,
    ) -> Result<Self, GatewayError> {
        let params = spec.autopilot_params(base);
        let bench;
        let profile = match opts.profile {
            Some(p) => p,
            None => {
                bench = Profile::bench()?;
                &bench
            }
        };
        let ap = Autopilot::new(params, profile.mission)?;
        let mut cfg = spec.plant_config();
        cfg.battery = profile.spec.battery;
        let plant = Plant::new(cfg)?;
        let ctl = ControlPath::new(ap, profile)?;
        let mut node = PlantNode::new(plant, profile);
        let servos = match opts.hil {
            Some(h) if opts.exchange == Exchange::Frames => {
                if profile.hardware.surfaces == 0 {
                    return Err(GatewayError::Refused(
                        "a HIL bench in lockstep needs a profile whose servos are hardware (Profile::with_hardware)".into(),
                    ));
                }
                node.set_hold_mode(h.hold);
                let n = crate::node::servo_node::ServoNode::new(
                    profile,
                    profile.hardware.surfaces,
                    h.model,
                    h.seed,
                )
                .map_err(GatewayError::Refused)?;
                let mut n = n;
                for (s, k) in dbc::Surface::ALL.into_iter().zip(h.feedback_gain) {
                    n.set_feedback_gain(s, k);
                }
                Some((n, 0.0, 0))
            }
            Some(_) => {
                return Err(GatewayError::Refused(
                    "a HIL profile flies in lockstep only over the frames exchange (`--exchange frames`, the default): its servos' stand-ins answer on the bus".into(),
                ));
            }
            None => None,
        };
        let mut bus = if servos.is_some() {
            MemBus::with_third_end(256)
        } else {
            MemBus::new(256)
        };
        bus.capture(opts.capture_frames || opts.stream_frames);
        let ticks_per_control = (node.plant().config().physics_hz / CONTROL_HZ)
            .round()
            .max(1.0) as u64;
        let recording = opts.record_hz > 0.0;
        Ok(Self {
            dt_control: ticks_per_control as f64 * node.plant().dt(),
            ticks_per_control,
            record_every: if recording {
                ((CONTROL_HZ / opts.record_hz).round() as u64).max(1)
            } else {
                u64::MAX
            },
            metrics: MetricAccumulator::new(MetricAccumulator::limits_of(&params)),
            samples: Vec::with_capacity(if recording {
                ((spec.max_time * opts.record_hz) as usize + 1).min(MAX_KEPT)
            } else {
                0
            }),
            fresh: node.plant().sensors().fresh,
            wall0: std::time::Instant::now(),
            stalls: opts.starvation.map(|s| {
                (
                    Stalls::new(s.seed, s.gateway_every, s.gateway_max),
                    Stalls::new(s.seed ^ 0x5157_4C4C, s.plant_every, s.plant_max),
                )
            }),
            skipped: 0,
            skipped_total: 0,
            spec,
            opts,
            ctl,
            node,
            bus,
            servos,
            shift: 0,
        })
    }

    /// Keeps a recorded sample; past [`MAX_KEPT`] every other one is
    /// dropped and the rate halved, so a long flight's memory stays
    /// bounded (the logs stream every sample regardless).
    fn keep(&mut self, sample: FlightRecord) {
        if self.samples.len() >= MAX_KEPT {
            let mut i = 0;
            self.samples.retain(|_| {
                i += 1;
                i % 2 == 1
            });
            self.record_every *= 2;
        }
        self.samples.push(sample);
    }

    /// One step of the control path, through the bus or by direct calls;
    /// a starved gateway skips it (and steps the elapsed time, clamped as
    /// `hil gateway` clamps it, when it runs again).
    fn control_step(&mut self) {
        // the bus's one clock, running before the launch too
        let now = self.node.clock();
        match self.opts.exchange {
            Exchange::Frames => {
                if let Some((gateway, _)) = &mut self.stalls
                    && gateway.stalled(now)
                {
                    self.skipped += 1;
                    self.skipped_total += 1;
                    return;
                }
                let dt = if self.skipped == 0 {
                    self.dt_control
                } else {
                    ((self.skipped + 1) as f64 * self.dt_control).clamp(0.002, 0.04)
                };
                self.skipped = 0;
                let sup = self.ctl.supervisor();
                // a failed servo check is the verdict: not asked again
                let failed = sup.servo_check.phase == crate::node::servo_check::CheckPhase::Failed;
                if sup.ready_to_arm && !sup.armed && !failed {
                    self.ctl.request_arm();
                }
                self.ctl.step_bus(&mut self.bus.port(End::A), now, dt);
            }
            Exchange::Direct => {
                let sensors = sensor_sample(self.node.plant().sensors(), self.fresh);
                self.fresh = 0;
                let act = self.ctl.step_with_sensors(&sensors, self.dt_control);
                let act = self.ctl.limit_outputs(&act, self.dt_control);
                self.node.plant_mut().set_commands(&to_plant(&act));
            }
        }
    }

    /// This step's record: the autopilot's snapshot, the gateway's
    /// measurements and the true state (the path error from the truth).
    fn sample(&self) -> FlightRecord {
        let ap = self.ctl.autopilot();
        let tel = *ap.telemetry();
        let truth = self.node.plant().truth();
        let pos = controller::Ne::new(truth.pos[0], truth.pos[1]);
        FlightRecord {
            t: truth.time,
            telemetry: tel,
            measured: self.ctl.measured_state(),
            truth: Some(StateView::of_truth(truth)),
            path_error: ap.mission().path_error(tel.leg as usize, pos),
            status: self.status(),
            power: *self.ctl.power(),
        }
    }

    /// The record's status: the gateway's over frames; with direct
    /// exchange (no supervisor runs) armed from launch, faults from the
    /// plant itself.
    fn status(&self) -> crate::record::RecordStatus {
        match self.opts.exchange {
            Exchange::Frames => self.ctl.record_status(),
            Exchange::Direct => crate::record::RecordStatus {
                armed: true,
                failsafe: false,
                faulty: 0,
                plant_faults: crate::node::plant_node::faults_mask(
                    &self.node.plant().status().active_faults,
                ),
                hw_silent: self.node.hardware_silent(),
            },
        }
    }

    /// Sleeps until the wall clock catches up with sim time `t`.
    fn pace(&self, t: f64) {
        let ahead = t - self.wall0.elapsed().as_secs_f64();
        if ahead > 0.0 {
            std::thread::sleep(std::time::Duration::from_secs_f64(ahead));
        }
    }

    /// Why the flight ends after this step, if it does. Every run is
    /// bounded: by the mission, a crash, the plant's clock, and (through
    /// frames) an arming timeout on the controller's clock, since an
    /// unarmed plant never advances its own.
    fn why_ended(&self, controller_time: f64) -> Option<String> {
        let plant = self.node.plant();
        let max_time = self.spec.max_time;
        if self.ctl.autopilot().mission_complete() {
            Some("mission completed".into())
        } else if self
            .opts
            .stop
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed))
        {
            Some(INTERRUPTED.into())
        } else if let Some(c) = plant.status().crash {
            Some(format!("crashed: it {c}"))
        } else if plant.time() >= max_time {
            Some(format!(
                "time limit: {max_time:.0} s of flight without completing the mission"
            ))
        } else if self.opts.exchange == Exchange::Frames
            && !self.node.launched()
            && controller_time >= ARM_TIMEOUT
        {
            Some(crate::node::supervisor::not_armed_reason(
                self.ctl.supervisor(),
                ARM_TIMEOUT,
            ))
        } else if controller_time >= max_time + ARM_TIMEOUT {
            Some(format!(
                "time limit: {:.0} s of controller time",
                max_time + ARM_TIMEOUT
            ))
        } else {
            None
        }
    }

    /// Plant physics until the next control step.
    fn physics(&mut self) {
        self.physics_ticks(self.ticks_per_control);
    }

    /// Shifts the plant's schedule `n` physics steps against the control
    /// steps before the first: the gateway receives (but does not step)
    /// every control period meanwhile, as a real-time gateway listens
    /// before it flies, so no frame of a long shift is lost off the bus.
    fn shift_schedule(&mut self, n: u64) {
        self.shift += n;
        let whole = n / self.ticks_per_control;
        for _ in 0..whole {
            self.physics_ticks(self.ticks_per_control);
            if self.opts.exchange == Exchange::Frames {
                self.ctl
                    .receive(&mut self.bus.port(End::A), self.dt_control);
            }
        }
        self.physics_ticks(n % self.ticks_per_control);
    }

    /// `n` physics steps.
    fn physics_ticks(&mut self, n: u64) {
        for _ in 0..n {
            match self.opts.exchange {
                Exchange::Frames => {
                    let now = self.node.plant().time();
                    if let Some((s, clock, applied)) = &mut self.servos {
                        let dt = self.node.plant().dt();
                        // the bus's one clock
                        *clock = self.node.clock();
                        let events = self.opts.hil.map(|h| h.events).unwrap_or_default();
                        for (k, e) in events.iter().enumerate() {
                            if let Some((at, c)) = e
                                && *applied & (1 << k) == 0
                                && now >= *at
                            {
                                *applied |= 1 << k;
                                s.command(*c);
                            }
                        }
                        s.tick(&mut self.bus.port(End::C), *clock, dt);
                    }
                    if let Some((_, plant)) = &mut self.stalls
                        && plant.stalled(now)
                    {
                        self.node.tick(&mut Deaf);
                    } else {
                        self.node.tick(&mut self.bus.port(End::B));
                    }
                }
                Exchange::Direct => {
                    self.node.plant_mut().step();
                    self.fresh |= self.node.plant().sensors().fresh;
                }
            }
        }
    }

    /// The flight's result, its metrics finished.
    fn finish(self, ended: String) -> FlightResult {
        let status = *self.node.plant().status();
        let complete = self.ctl.autopilot().mission_complete();
        let mut metrics = self.metrics.finish(
            self.spec,
            complete && status.crash.is_none(),
            status.crash,
            self.node.plant().time(),
        );
        metrics.why_ended = ended;
        metrics.output_saturation = *self.ctl.output_saturation();
        metrics.launch_tick = self
            .node
            .launch_tick()
            .map(|t| t % self.node.schedule_period());
        let starvation = self
            .stalls
            .as_ref()
            .map_or_else(StarvationReport::default, |(g, p)| StarvationReport {
                gateway_stalls: g.count,
                skipped_cycles: self.skipped_total,
                plant_stalls: p.count,
            });
        FlightResult {
            spec: self.spec.clone(),
            metrics,
            samples: self.samples,
            sim_time: self.node.plant().time(),
            bus: BusReport {
                gateway_rx: *self.ctl.rx_stats(),
                plant_rx: *self.node.rx_stats(),
                gateway_tx: self.bus.stats(End::A),
                plant_tx: self.bus.stats(End::B),
            },
            frames: self.bus.captured().to_vec(),
            mission: *self.ctl.autopilot().mission(),
            starvation,
            supervisor: *self.ctl.supervisor(),
            battery: {
                let t = self.node.plant().truth();
                let pack = self.node.plant().config().battery;
                BatteryReport {
                    true_soc: t.battery_soc,
                    true_voltage: t.battery_voltage,
                    true_drawn_mah: (pack.initial_soc - t.battery_soc) * pack.capacity_mah,
                    estimate: *self.ctl.power(),
                }
            },
            feedback_ages: self.node.hardware_feedback_ages(),
            plant_judged: self.node.truth_metrics(),
            launch_tick: self
                .node
                .launch_tick()
                .map(|t| (t, self.node.schedule_period())),
            control_after_tick: (self.shift + self.ticks_per_control - 1) % self.ticks_per_control,
        }
    }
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
