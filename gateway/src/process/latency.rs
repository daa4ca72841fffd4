//! `hil latency`: the gateway's real-time loop without CAN hardware, for
//! a latency comparison with `cyclictest` run side by side. Same set-up,
//! same periodic loop and the same control-path work, on the in-memory
//! bus with a plant node feeding it; optionally with zenoh telemetry
//! published from another thread, as the gateway does.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use controller::AutopilotParams;
use plant_sim::{Plant, PlantConfig};

use crate::bus::mem_bus::{End, MemBus};
use crate::error::GatewayError;
use crate::node::control_path::ControlPath;
use crate::node::plant_node::PlantNode;
use crate::record::{FlightRecord, StateView};
use crate::rt::cycle;
use crate::rt::histogram::LoopReport;
use crate::rt::record_queue::record_queue;
use crate::rt::sched::{RtSetup, setup_current_thread};
use crate::telemetry::publisher::{StatsView, TelemetryConfig, TelemetryPublisher};

/// `hil latency` options.
#[derive(Debug, Clone)]
pub struct LatencyOptions {
    /// How long to run (s).
    pub seconds: f64,
    /// Loop rate (Hz).
    pub rate_hz: f64,
    /// SCHED_FIFO priority (1..99).
    pub priority: i32,
    /// CPU to pin the loop to.
    pub cpu: Option<usize>,
    /// Also publish zenoh telemetry from a separate thread.
    pub telemetry: Option<TelemetryConfig>,
    /// Set to stop the run after the current cycle.
    pub stop: Arc<AtomicBool>,
}

/// Runs the loop for `o.seconds` (or until `o.stop`); returns what the
/// real-time set-up obtained and the timing report. Compute time covers
/// the control path only, not the plant ticks that stand in for the bus.
pub fn run_latency(o: &LatencyOptions) -> Result<(RtSetup, LoopReport), GatewayError> {
    let profile = crate::profile::Profile::bench()?;
    let params = AutopilotParams {
        adaptive: controller::params::AdaptiveParams {
            enabled: true,
            ..Default::default()
        },
        ..Default::default()
    };
    let ap = controller::Autopilot::new(params, profile.mission)?;
    let mut ctl = ControlPath::new(ap, &profile)?;
    let mut node = PlantNode::new(Plant::new(PlantConfig::aerosonde(1))?, &profile);
    let mut bus = MemBus::new(256);
    let ticks = ((1.0 / o.rate_hz) / node.plant().dt()).round().max(1.0) as usize;
    let (mut samples, mut published) = record_queue::<FlightRecord>(4096);
    let publishing = o.telemetry.is_some();
    let done = AtomicBool::new(false);
    std::thread::scope(|s| {
        let publisher = o.telemetry.clone().map(|cfg| {
            s.spawn(|| -> Result<(), GatewayError> {
                let mut tp = TelemetryPublisher::open(cfg)?;
                let stats = StatsView::default();
                while !done.load(Ordering::Acquire) {
                    while let Ok(s) = published.pop() {
                        tp.publish(&s, &stats);
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Ok(())
            })
        });
        let control = s.spawn(|| {
            let _done = super::SetOnDrop(&done);
            let setup = setup_current_thread(o.priority, o.cpu);
            let cycles = (o.seconds * o.rate_hz) as u64;
            let mut n = 0u64;
            let (stats, _) = cycle::run(1.0 / o.rate_hz, &o.stop, |tick| {
                let now = node.plant().time();
                ctl.step_bus(&mut bus.port(End::A), now, 1.0 / o.rate_hz);
                if publishing {
                    let truth = node.plant().truth();
                    samples.push(FlightRecord {
                        t: truth.time,
                        telemetry: *ctl.autopilot().telemetry(),
                        measured: ctl.measured_state(),
                        truth: Some(StateView::of_truth(truth)),
                        path_error: 0.0,
                        status: ctl.record_status(),
                        power: *ctl.power(),
                    });
                }
                tick.end_compute();
                for _ in 0..ticks {
                    node.tick(&mut bus.port(End::B));
                }
                n += 1;
                if n >= cycles {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            });
            (setup, stats.report())
        });
        let report = control
            .join()
            .map_err(|p| GatewayError::panicked("latency loop", p.as_ref()));
        if let Some(p) = publisher {
            p.join()
                .map_err(|p| GatewayError::panicked("telemetry", p.as_ref()))??;
        }
        report
    })
}
