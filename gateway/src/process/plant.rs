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
    let mut port = open_can(&o.can, &plant_rx_ids(&o.profile))?;
    let mut node = PlantNode::new(plant, &o.profile);
    let (command_sink, mut commands) = crate::rt::record_queue::record_queue::<PlantCommand>(16);
    if o.stdin_commands {
        std::thread::spawn(move || read_commands(command_sink));
    }
    // HIL events leave the physics loop through a bounded queue and are
    // printed by a thread of their own
    let (mut hil_sink, mut hil_events) =
        crate::rt::record_queue::record_queue::<crate::node::plant_node::HilEvent>(64);
    let hil_printer = node.hardware().any().then(|| {
        std::thread::spawn(move || {
            use crate::node::hardware_feedback::FeedbackEvent;
            use crate::node::plant_node::{HilEvent, describe_hil_event};
            let mut silences = [0u32; 4];
            loop {
                let abandoned = hil_events.is_abandoned();
                while let Ok(e) = hil_events.pop() {
                    if let HilEvent::Feedback(s, FeedbackEvent::Silent { .. }) = e {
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
    });
    let rt = setup_current_thread(o.priority, None);
    for w in &rt.warnings {
        eprintln!("plant: warning: {w}");
    }
    let mut caught_up = 0u64;
    let mut stopped_since: Option<f64> = None;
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
    let silences = hil_printer.and_then(|h| h.join().ok()).unwrap_or_default();
    let hardware = dbc::Surface::ALL
        .into_iter()
        .zip(node.hardware_feedback_ages())
        .filter_map(|(s, a)| {
            a.map(|age| HardwareReport {
                surface: s.name(),
                age,
                silences: silences[s.index()],
            })
        })
        .collect();
    let st = *node.plant().status();
    Ok(PlantOutcome {
        reason,
        sim_time: node.plant().time(),
        crashed: st.crash.is_some(),
        landed: st.on_ground && st.crash.is_none() && st.has_flown,
        caught_up,
        rx: *node.rx_stats(),
        rt,
        hardware,
    })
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
        line.clear();
    }
}
