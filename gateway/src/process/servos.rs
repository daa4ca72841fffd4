//! `hil servos`: the profile's servos (a chosen subset) as independent CAN
//! nodes in real time, a stand-in for the vendor's servos on a HIL bench
//! ([`crate::node::servo_node`]). The servos step at 500 Hz through the one
//! periodic loop ([`crate::rt::cycle`]); a standard-input thread queues
//! `stuck`, `free`, `silent` and `resume` commands to the loop through a
//! bounded lock-free queue.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde::Serialize;

use super::{open_can, servo_rx_ids};
use crate::bus::codec::RxStats;
use crate::error::GatewayError;
use crate::node::servo_node::{ServoCommand, ServoModel, ServoNode};
use crate::profile::Profile;
use crate::rt::cycle::{self, LoopEnd};
use crate::rt::record_queue::{RecordSink, record_queue};
use crate::rt::sched::{RtSetup, setup_current_thread};

/// The servos' step (s): 500 Hz, fine for a servo whose reports come at tens of hertz.
const DT: f64 = 0.002;

/// `hil servos` options.
#[derive(Debug, Clone)]
pub struct ServosOptions {
    /// CAN interface, e.g. `vcan0`.
    pub can: String,
    /// The airframe whose servos are emulated.
    pub profile: Profile,
    /// The surfaces emulated (bit = bus order).
    pub surfaces: u8,
    /// Their dynamics.
    pub model: ServoModel,
    /// Seed of the feedback noise.
    pub seed: u64,
    /// Stop after this many seconds.
    pub duration: f64,
    /// SCHED_FIFO priority of the loop (1..99).
    pub priority: i32,
    /// Read commands from standard input.
    pub stdin_commands: bool,
    /// Set to stop.
    pub stop: Arc<AtomicBool>,
}

/// The end of a `hil servos` run.
#[derive(Debug, Clone, Serialize)]
pub struct ServosOutcome {
    /// Why it ended.
    pub reason: String,
    /// Seconds run.
    pub seconds: f64,
    /// Command frames received.
    pub rx: RxStats,
    /// Real-time set-up obtained.
    pub rt: RtSetup,
}

/// Runs the servos until `o.stop` is set or `o.duration` has passed.
pub fn run_servos(o: &ServosOptions) -> Result<ServosOutcome, GatewayError> {
    let mut node =
        ServoNode::new(&o.profile, o.surfaces, o.model, o.seed).map_err(GatewayError::Refused)?;
    let mut port = open_can(&o.can, &servo_rx_ids(&o.profile, o.surfaces))?;
    let (sink, mut commands) = record_queue::<ServoCommand>(16);
    if o.stdin_commands {
        let surfaces = node.surfaces();
        std::thread::spawn(move || read_commands(sink, surfaces));
    }
    let rt = setup_current_thread(o.priority, None);
    for w in &rt.warnings {
        eprintln!("servos: warning: {w}");
    }
    let mut t = 0.0;
    let (_, end) = cycle::run(DT, &o.stop, |tick| {
        while let Ok(c) = commands.pop() {
            node.command(c);
        }
        // a late wake-up is caught up step by step (at most 50)
        for _ in 0..=tick.missed.min(50) {
            t += DT;
            node.tick(&mut port, t, DT);
        }
        if tick.elapsed > o.duration {
            std::ops::ControlFlow::Break(format!("duration of {:.0} s reached", o.duration))
        } else {
            std::ops::ControlFlow::Continue(())
        }
    });
    Ok(ServosOutcome {
        reason: match end {
            LoopEnd::Done(r) => r,
            LoopEnd::Stopped => "stopped by signal".into(),
        },
        seconds: t,
        rx: *node.rx_stats(),
        rt,
    })
}

/// Reads servo commands from standard input and queues them for the loop;
/// anything else is answered with the grammar.
fn read_commands(mut sink: RecordSink<ServoCommand>, surfaces: u8) {
    super::each_stdin_line(|l| {
        if !l.is_empty() {
            match l.parse::<ServoCommand>() {
                Ok(c) if surfaces & (1 << c.surface().index()) == 0 => {
                    eprintln!(
                        "servos: {} is not emulated by this process",
                        c.surface().name()
                    );
                }
                Ok(c) => {
                    if sink.push(c) {
                        eprintln!("servos: {l}");
                    }
                }
                Err(e) => eprintln!("servos: {e}"),
            }
        }
    });
}
