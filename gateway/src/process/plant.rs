//! `hil plant`: the simulated aircraft as the bench's CAN nodes, in real
//! time. The 1 kHz physics runs through the one periodic loop
//! ([`crate::rt::cycle`]); late wake-ups are caught up by extra physics
//! steps (at most 50). A standard-input thread queues `fault SPEC` and
//! `safety on|off` commands to the loop through a bounded lock-free queue.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use plant_sim::{Fault, Plant, PlantConfig, WindConfig};
use serde::Serialize;

use super::{open_can, plant_rx_ids};
use crate::bus::codec::RxStats;
use crate::error::GatewayError;
use crate::node::plant_node::PlantNode;
use crate::profile::Profile;
use crate::rt::cycle::{self, LoopEnd};
use crate::rt::sched::{RtSetup, setup_current_thread};

/// Most physics steps one cycle catches up after a late wake-up.
const MAX_CATCH_UP: u64 = 50;

/// `hil plant` options.
#[derive(Debug, Clone)]
pub struct PlantOptions {
    /// CAN interface, e.g. `vcan0`.
    pub can: String,
    /// The airframe emulated: its DBC and bus map, servo calibration,
    /// home and safety switch.
    pub profile: Profile,
    /// Faults at start or at a time.
    pub faults: Vec<Fault>,
    /// Wind and turbulence.
    pub wind: WindConfig,
    /// Seed of every random process of the plant.
    pub seed: u64,
    /// Stop after this many seconds of wall time.
    pub duration: f64,
    /// SCHED_FIFO priority of the physics loop (1..99).
    pub priority: i32,
    /// Read `fault SPEC` and `safety on|off` lines from standard input
    /// while running.
    pub stdin_commands: bool,
    /// Set to stop the run after the current physics step.
    pub stop: Arc<AtomicBool>,
    /// Where to write the truth (`timeseries.csv` at 50 Hz) and the
    /// metrics judged from it (`metrics.json`).
    pub out: Option<std::path::PathBuf>,
}

/// The end of a plant run.
#[derive(Debug, Clone, Serialize)]
pub struct PlantOutcome {
    /// Why it ended.
    pub reason: String,
    /// Sim time reached (s).
    pub sim_time: f64,
    /// The aircraft crashed.
    pub crashed: bool,
    /// The aircraft landed and stopped.
    pub landed: bool,
    /// Physics steps that had to be caught up after late wake-ups.
    pub caught_up: u64,
    /// Receive counters of the command frames.
    pub rx: RxStats,
    /// Real-time set-up obtained.
    pub rt: RtSetup,
    /// HIL: each hardware servo's report age and silences.
    pub hardware: Vec<HardwareReport>,
    /// The age of the newest command each physics cycle flew on, from its
    /// kernel receive stamp, once launched (µs).
    pub command_age: crate::rt::histogram::Percentiles,
    /// The physics tick the catapult fired on, if it did.
    pub launch_tick: Option<u64>,
    /// The paper's metrics judged from the truth, as lockstep judges.
    pub truth: crate::node::plant_node::TruthMetrics,
}

/// A hardware servo over a HIL run.
#[derive(Debug, Clone, Serialize)]
pub struct HardwareReport {
    /// The surface.
    pub surface: &'static str,
    /// The age of the report the physics flew on, every step (µs).
    pub age: crate::rt::histogram::Percentiles,
    /// How often its feedback went silent.
    pub silences: u32,
}

/// Runs `hil plant` until the aircraft has landed and stopped, crashed,
/// `o.stop` is set or `o.duration` has passed.
pub fn run_plant(o: &PlantOptions) -> Result<PlantOutcome, GatewayError> {
    let mut cfg = PlantConfig::aerosonde(o.seed);
    cfg.wind = o.wind;
    cfg.faults = o.faults.clone();
    cfg.sensors.gnss_delay = o.profile.gnss_delay();
    cfg.battery = o.profile.spec.battery;
    let plant = Plant::new(cfg)?;
    // the truth's time series: its own thread writes what the physics loop
    // queues (50 Hz), so the loop never touches a file
    let _out_lock = match &o.out {
        Some(d) => Some(crate::out::flight_logs::prepare_out_dir(d)?),
        None => None,
    };
    let (mut truth_sink, truth_rows) = crate::rt::record_queue::record_queue::<TruthRow>(1024);
    let truth_writer = match &o.out {
        Some(d) => Some(truth_writer(d, truth_rows)?),
        None => None,
    };
    let mut port = open_can(&o.can, &plant_rx_ids(&o.profile))?;
    let mut node = PlantNode::new(plant, &o.profile);
    let (command_sink, mut commands) = crate::rt::record_queue::record_queue::<PlantCommand>(16);
    if o.stdin_commands {
        std::thread::spawn(move || read_commands(command_sink));
    }
    // HIL events leave the physics loop through a bounded queue and are
    // printed by a thread of their own
    let (mut hil_sink, hil_events) =
        crate::rt::record_queue::record_queue::<crate::node::plant_node::HilEvent>(64);
    let hil_printer = node.hardware().any().then(|| hil_printer(hil_events));
    let rt = setup_current_thread(o.priority, None);
    for w in &rt.warnings {
        eprintln!("plant: warning: {w}");
    }
    let mut caught_up = 0u64;
    let (mut ticks, mut last_row) = (0u64, f64::NEG_INFINITY);
    let mut stopped_since: Option<f64> = None;
    let mut command_age = crate::rt::histogram::Histogram::default();
    let (_, end) = cycle::run(node.plant().dt(), &o.stop, |tick| {
        while let Ok(c) = commands.pop() {
            match c {
                PlantCommand::Fault(f) => {
                    if let Err(e) = node.plant_mut().inject(f) {
                        eprintln!("plant: {e}");
                    }
                }
                PlantCommand::Safety(held) => node.set_safety_switch(held),
                PlantCommand::Heartbeat(id, on) => {
                    node.set_heartbeat(id, on);
                }
            }
        }
        let n = 1 + tick.missed.min(MAX_CATCH_UP);
        caught_up += n - 1;
        for _ in 0..n {
            node.tick(&mut port);
            ticks += 1;
            let t = node.plant().time();
            if o.out.is_some() && ticks.is_multiple_of(TRUTH_EVERY) && t > last_row {
                last_row = t;
                truth_sink.push(TruthRow::of(node.plant().truth(), node.hardware_esc()));
            }
        }
        let arrival = node.command_arrival();
        if node.launched() && arrival.is_finite() {
            command_age.record(((tick.now - arrival) * 1e9) as i64);
        }
        while let Some(e) = node.pop_hil_event() {
            hil_sink.push(e);
        }
        end_of_run(&node, tick.elapsed, &mut stopped_since, o.duration)
    });
    let reason = match end {
        LoopEnd::Done(r) => r,
        LoopEnd::Stopped => "stopped by signal".to_string(),
    };
    drop(hil_sink);
    drop(truth_sink);
    let rows_written = match truth_writer {
        Some(h) => Some(h.join().map_err(|_| GatewayError::ThreadPanicked {
            thread: "plant truth writer",
            message: "the truth's time series is incomplete".into(),
        })??),
        None => None,
    };
    let silences = hil_printer.and_then(|h| h.join().ok()).unwrap_or_default();
    let hardware = hardware_reports(&node, silences);
    let st = *node.plant().status();
    if let (Some(d), Some(rows)) = (&o.out, rows_written) {
        write_truth_metrics(d, &node, rows, command_age.percentiles())?;
    }
    Ok(PlantOutcome {
        reason,
        sim_time: node.plant().time(),
        crashed: st.crash.is_some(),
        landed: st.on_ground && st.crash.is_none() && st.has_flown,
        caught_up,
        rx: *node.rx_stats(),
        rt,
        hardware,
        command_age: command_age.percentiles(),
        launch_tick: node.launch_tick(),
        truth: node.truth_metrics(),
    })
}

/// The thread that prints the HIL events the physics loop queues; it
/// returns how often each hardware servo went silent.
fn hil_printer(
    mut events: rtrb::Consumer<crate::node::plant_node::HilEvent>,
) -> std::thread::JoinHandle<[u32; 4]> {
    std::thread::spawn(move || {
        use crate::node::hardware_feedback::FeedbackEvent;
        use crate::node::plant_node::{HilEvent, describe_hil_event};
        let mut silences = [0u32; 4];
        loop {
            let abandoned = events.is_abandoned();
            while let Ok(e) = events.pop() {
                if let HilEvent::Feedback(
                    s,
                    FeedbackEvent::Silent { .. } | FeedbackEvent::NeverHeard { .. },
                ) = e
                {
                    silences[s.index()] += 1;
                }
                eprintln!("plant: {}", describe_hil_event(&e));
            }
            if abandoned {
                return silences;
            }
            // the physics loop queues few events: polled as the logger
            // polls its queues
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    })
}

/// Each hardware servo's report age and silences.
fn hardware_reports(node: &PlantNode, silences: [u32; 4]) -> Vec<HardwareReport> {
    dbc::Surface::ALL
        .into_iter()
        .zip(node.hardware_feedback_ages())
        .filter_map(|(s, a)| {
            a.map(|age| HardwareReport {
                surface: s.name(),
                age,
                silences: silences[s.index()],
            })
        })
        .collect()
}

/// `dir/metrics.json`: the metrics judged from the truth.
fn write_truth_metrics(
    dir: &std::path::Path,
    node: &PlantNode,
    rows: u64,
    command_age: crate::rt::histogram::Percentiles,
) -> Result<(), GatewayError> {
    let st = node.plant().status();
    let v = serde_json::json!({
        "source": "hil plant: the truth at each of the gateway's GW_SETPOINTS frames (50 Hz) in the mission window (phase cruise), J as lockstep defines it",
        "metrics": node.truth_metrics(),
        "sim_time": node.plant().time(),
        "crashed": st.crash.is_some(),
        "landed": st.on_ground && st.crash.is_none() && st.has_flown,
        "truth_rows": rows,
        "command_age": command_age,
        "launch_tick": node.launch_tick(),
        "schedule_period": node.schedule_period(),
    });
    crate::out::report::write_json(&dir.join("metrics.json"), &v)
}

/// The truth is queued every this many physics steps (50 Hz at 1 kHz).
const TRUTH_EVERY: u64 = 20;

/// One row of the truth's time series.
#[derive(Debug, Clone, Copy)]
struct TruthRow {
    t: f64,
    pos: [f64; 3],
    va: f64,
    euler: [f64; 3],
    rates: [f64; 3],
    surfaces: [f64; 4],
    throttle: f64,
    /// The simulated motor's ESC: rpm and current (A).
    esc: [f64; 2],
    /// A hardware ESC's report beside it (NaN without one).
    hw_esc: [f64; 2],
}

impl TruthRow {
    fn of(t: &plant_sim::Truth, hw_esc: Option<(f64, f64)>) -> Self {
        Self {
            t: t.time,
            pos: [t.pos[0], t.pos[1], -t.pos[2]],
            va: t.va,
            euler: t.euler,
            rates: t.rates,
            surfaces: [
                t.surfaces.left_aileron,
                t.surfaces.right_aileron,
                t.surfaces.elevator,
                t.surfaces.rudder,
            ],
            throttle: t.throttle,
            esc: [t.motor_omega * 60.0 / std::f64::consts::TAU, t.esc_current],
            hw_esc: hw_esc.map_or([f64::NAN; 2], |(rpm, a)| [rpm, a]),
        }
    }
}

/// Starts the thread that writes `dir/timeseries.csv` from `rows` until
/// the loop drops its end; it returns the rows written.
fn truth_writer(
    dir: &std::path::Path,
    mut rows: rtrb::Consumer<TruthRow>,
) -> Result<std::thread::JoinHandle<Result<u64, GatewayError>>, GatewayError> {
    use std::io::Write as _;
    let path = dir.join("timeseries.csv");
    let io = |what: &'static str, path: &std::path::Path| {
        let path = path.to_path_buf();
        move |source| GatewayError::Io {
            path: path.clone(),
            what,
            source,
        }
    };
    let file = std::fs::File::create(&path).map_err(io("cannot create it", &path))?;
    Ok(std::thread::spawn(move || {
        let mut w = std::io::BufWriter::new(file);
        let write_err = io("cannot write it", &path);
        writeln!(
            w,
            "t_s,north_m,east_m,alt_m,va_m_s,roll_rad,pitch_rad,yaw_rad,p_rad_s,q_rad_s,r_rad_s,la_rad,ra_rad,el_rad,ru_rad,throttle,esc_rpm,esc_current_a,hw_esc_rpm,hw_esc_current_a"
        )
        .map_err(&write_err)?;
        let mut n = 0u64;
        loop {
            let abandoned = rows.is_abandoned();
            while let Ok(r) = rows.pop() {
                let mut line = format!("{:.3}", r.t);
                for v in r
                    .pos
                    .iter()
                    .chain([r.va].iter())
                    .chain(&r.euler)
                    .chain(&r.rates)
                    .chain(&r.surfaces)
                    .chain([r.throttle].iter())
                    .chain(&r.esc)
                    .chain(&r.hw_esc)
                {
                    line.push_str(&format!(",{v:.5}"));
                }
                writeln!(w, "{line}").map_err(&write_err)?;
                n += 1;
            }
            if abandoned {
                w.flush().map_err(&write_err)?;
                return Ok(n);
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }))
}

/// Whether the plant run ends after this step, and why. A crash is kept
/// on the bus for half a second so the gateway sees it; a landing ends
/// the run after two seconds standing still.
fn end_of_run(
    node: &PlantNode,
    now: f64,
    stopped_since: &mut Option<f64>,
    duration: f64,
) -> ControlFlow<String> {
    let st = node.plant().status();
    if st.crash.is_some() {
        let since = *stopped_since.get_or_insert(now);
        if now - since > 0.5 {
            return ControlFlow::Break(format!("crashed: {:?}", st.crash));
        }
        return ControlFlow::Continue(());
    }
    let v = node.plant().truth().vel;
    let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
    if st.on_ground && st.has_flown && node.plant().time() > 5.0 && speed < 0.5 {
        let since = *stopped_since.get_or_insert(now);
        if now - since > 2.0 {
            return ControlFlow::Break("landed and stopped".to_string());
        }
    }
    if now > duration {
        return ControlFlow::Break(format!("duration of {duration:.0} s reached"));
    }
    ControlFlow::Continue(())
}

/// A command typed on the plant's standard input.
#[derive(Debug, Clone, Copy)]
enum PlantCommand {
    /// Inject a fault.
    Fault(Fault),
    /// Hold (true) or release the airframe's safety switch.
    Safety(bool),
    /// Stop (false) or restart a DroneCAN node's heartbeat.
    Heartbeat(u8, bool),
}

/// Reads `fault SPEC` and `safety on|off` lines from standard input and
/// queues them for the physics loop; anything else is answered with the
/// grammar.
fn read_commands(mut sink: crate::rt::record_queue::RecordSink<PlantCommand>) {
    super::each_stdin_line(|l| {
        if let Some(spec) = l.strip_prefix("fault ") {
            match spec.parse::<Fault>() {
                Ok(f) => {
                    if sink.push(PlantCommand::Fault(f)) {
                        eprintln!("plant: fault {f} queued");
                    }
                }
                Err(e) => eprintln!("plant: {e}"),
            }
        } else if l == "safety on" || l == "safety off" {
            if sink.push(PlantCommand::Safety(l == "safety on")) {
                eprintln!(
                    "plant: safety switch {}",
                    if l == "safety on" { "held" } else { "released" }
                );
            }
        } else if let Some(rest) = l.strip_prefix("heartbeat ") {
            let mut it = rest.split_whitespace();
            match (
                it.next().and_then(|n| n.parse::<u8>().ok()),
                it.next(),
                it.next(),
            ) {
                (Some(id @ 1..=127), Some(state @ ("on" | "off")), None) => {
                    if sink.push(PlantCommand::Heartbeat(id, state == "on")) {
                        eprintln!("plant: node {id} heartbeat {state} (DroneCAN profiles only)");
                    }
                }
                _ => eprintln!("plant: expected `heartbeat NODE_ID on|off` (node ID 1..=127)"),
            }
        } else if !l.is_empty() {
            eprintln!(
                "plant: unknown command `{l}` (expected: fault CHANNEL:KIND[:VALUE][@T], safety on, safety off, heartbeat NODE_ID on|off)"
            );
        }
    });
}
