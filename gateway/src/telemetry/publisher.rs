//! zenoh telemetry: a non-real-time publisher of `hil/<vehicle>/<topic>`
//! JSON samples (schema version, sequence number, sim and wall time),
//! rate-limited per topic, with congestion control "drop" so a slow
//! subscriber never slows the sender. Telemetry is read-only: nothing
//! received over zenoh reaches the controller.

use std::path::PathBuf;
use std::time::{SystemTime, UNIX_EPOCH};

use dbc::Surface;
use serde_json::{Map, Value, json};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;

use crate::error::GatewayError;
use crate::record::{FlightRecord, fields};

/// Schema version of every payload.
pub const SCHEMA_VERSION: u32 = 1;

/// The topics, in publishing order.
pub const TOPICS: [&str; 9] = [
    "state",
    "setpoints",
    "rcac",
    "actuators",
    "servos",
    "faults",
    "loop",
    "bus",
    "status",
];

/// Where and how to publish.
#[derive(Debug, Clone)]
pub struct TelemetryConfig {
    /// Vehicle id in the key expressions.
    pub vehicle: String,
    /// Endpoints to connect to (routers, remote dashboards).
    pub connect: Vec<String>,
    /// Endpoints to listen on (default tcp/127.0.0.1:7447, for `hil monitor`).
    pub listen: Vec<String>,
    /// A zenoh configuration file (JSON5), applied before the options above.
    pub config_file: Option<PathBuf>,
    /// Rate of state, setpoints, rcac, actuators, servos (Hz).
    pub state_hz: f64,
    /// Rate of faults, loop, bus, status (Hz).
    pub stats_hz: f64,
    /// Deflection limits of the surfaces (rad, bus order), for the
    /// live actuator-activity figures of the `actuators` topic.
    pub surface_limits: [f64; 4],
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            vehicle: "sim".into(),
            connect: Vec::new(),
            listen: vec![super::DEFAULT_ENDPOINT.into()],
            config_file: None,
            state_hz: 50.0,
            stats_hz: 10.0,
            surface_limits: [30f64.to_radians(); 4],
        }
    }
}

/// The telemetry publisher.
pub struct TelemetryPublisher {
    _session: zenoh::Session,
    pubs: Vec<zenoh::pubsub::Publisher<'static>>,
    seq: [u64; TOPICS.len()],
    next: [f64; TOPICS.len()],
    cfg: TelemetryConfig,
    activity: crate::sim::smoothness::RunningSmoothness,
    /// Samples that could not be handed to zenoh.
    pub failed: u64,
}

/// Extra data (not in the flight record) for the stats topics.
#[derive(Debug, Clone, Default)]
pub struct StatsView {
    /// `loop` payload.
    pub loop_stats: Value,
    /// `bus` payload.
    pub bus: Value,
    /// `status` payload.
    pub status: Value,
    /// `faults` payload.
    pub faults: Value,
}

impl TelemetryPublisher {
    /// Opens a session and declares one publisher per topic.
    pub fn open(cfg: TelemetryConfig) -> Result<Self, GatewayError> {
        let session = zenoh::open(super::session::zenoh_config(
            cfg.config_file.as_deref(),
            &cfg.listen,
            &cfg.connect,
        )?)
        .wait()
        .map_err(|e| {
            let text = e.to_string();
            if text.contains("in use") || text.contains("os error 98") {
                GatewayError::zenoh(
                    format!("listen on {}", cfg.listen.join(", ")),
                    e,
                    " (the endpoint is taken: is another flight, gateway or latency \
                     run publishing there? choose another with --zenoh-listen)",
                )
            } else {
                GatewayError::zenoh("open", e, "")
            }
        })?;
        let mut pubs = Vec::new();
        for t in TOPICS {
            let p = session
                .declare_publisher(format!("hil/{}/{t}", cfg.vehicle))
                .congestion_control(CongestionControl::Drop)
                .encoding(Encoding::APPLICATION_JSON)
                .wait()
                .map_err(|e| {
                    GatewayError::zenoh(format!("publisher hil/{}/{t}", cfg.vehicle), e, "")
                })?;
            pubs.push(p);
        }
        Ok(Self {
            _session: session,
            pubs,
            seq: [0; TOPICS.len()],
            next: [0.0; TOPICS.len()],
            cfg,
            activity: crate::sim::smoothness::RunningSmoothness::new(1.0),
            failed: 0,
        })
    }

    fn put(&mut self, i: usize, sim_time: f64, mut body: Value) {
        let wall = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        if let Value::Object(m) = &mut body {
            m.insert("schema".into(), json!(SCHEMA_VERSION));
            m.insert("seq".into(), json!(self.seq[i]));
            m.insert("sim_time".into(), json!(sim_time));
            m.insert("wall_time".into(), json!(wall));
        }
        self.seq[i] += 1;
        if self.pubs[i].put(body.to_string()).wait().is_err() {
            self.failed += 1;
        }
    }

    /// Publishes whatever is due at `s.t` (rate-limited per topic).
    pub fn publish(&mut self, s: &FlightRecord, stats: &StatsView) {
        let t = s.t;
        let a = &s.telemetry.actuators;
        let r = &s.telemetry.rates;
        self.activity.update(
            s.telemetry.time,
            a.deflections(),
            self.cfg.surface_limits,
            [r.p, r.q, r.r],
        );
        let state_dt = 1.0 / self.cfg.state_hz.max(0.1);
        let stats_dt = 1.0 / self.cfg.stats_hz.max(0.1);
        for (i, topic) in TOPICS.iter().enumerate() {
            if t + 1e-9 < self.next[i] {
                continue;
            }
            let fast = i < 5;
            self.next[i] = t + if fast { state_dt } else { stats_dt };
            let mut body = topic_body(topic, s, stats);
            if *topic == "actuators"
                && let Value::Object(m) = &mut body
            {
                // Actuator activity over the last ≈1 s (exponential window).
                m.insert("activity".into(), json!(self.activity.snapshot()));
            }
            self.put(i, t, body);
        }
    }
}

/// The JSON body of one topic (documented in the README).
pub fn topic_body(topic: &str, s: &FlightRecord, stats: &StatsView) -> Value {
    let tel = &s.telemetry;
    let st = s.state();
    match topic {
        "state" | "setpoints" => Value::Object(fields::zenoh_body(topic, s)),
        "rcac" => json!({
            "k_roll": tel.k_roll, "k_pitch": tel.k_pitch,
            "roll_angle": tel.rcac_roll, "pitch_angle": tel.rcac_pitch,
            "roll_rate": tel.rcac_rate[0], "pitch_rate": tel.rcac_rate[1], "yaw_rate": tel.rcac_rate[2],
        }),
        "actuators" => {
            let measured: Map<String, Value> = Surface::ALL
                .into_iter()
                .map(|sf| (sf.name().to_string(), json!(st.surfaces[sf.index()])))
                .collect();
            json!({"commanded": tel.actuators, "measured": measured})
        }
        "servos" => {
            let cmd = tel.actuators.deflections();
            let servos: Map<String, Value> = Surface::ALL
                .into_iter()
                .map(|sf| {
                    let i = sf.index();
                    let v = json!({"cmd": cmd[i], "pos": st.surfaces[i]});
                    (sf.name().to_string(), v)
                })
                .collect();
            Value::Object(servos)
        }
        "faults" => stats.faults.clone(),
        "loop" => stats.loop_stats.clone(),
        "bus" => stats.bus.clone(),
        "status" => stats.status.clone(),
        _ => json!({}),
    }
    .as_object()
    .map(|o| Value::Object(o.clone()))
    .unwrap_or_else(|| json!({}))
}
