//! `hil monitor`: a terminal dashboard fed by zenoh telemetry. It shows
//! bank and elevation against their setpoints, the RCAC gains, each
//! surface commanded against measured, loop timing, bus and E2E counters,
//! active faults and sequence gaps, and says plainly when nothing arrives.

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use ratatui::Frame;
use ratatui::layout::{Constraint, Direction, Layout};
use ratatui::style::{Color, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Paragraph, Sparkline};
use serde_json::Value;
use zenoh::Wait;

use super::session::zenoh_config;
use crate::error::GatewayError;

const HISTORY: usize = 240;

/// What the dashboard knows.
#[derive(Debug, Default)]
pub struct MonitorState {
    /// Vehicle id.
    pub vehicle: String,
    latest: BTreeMap<String, Value>,
    last_seq: BTreeMap<String, u64>,
    /// Samples missing according to the sequence numbers, per topic.
    pub gaps: BTreeMap<String, u64>,
    /// Samples received.
    pub received: u64,
    last_rx: Option<Instant>,
    hist: BTreeMap<&'static str, VecDeque<f64>>,
}

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        match x.get(p) {
            Some(y) => x = y,
            None => return f64::NAN,
        }
    }
    x.as_f64().unwrap_or(f64::NAN)
}

impl MonitorState {
    /// A dashboard for `vehicle`.
    pub fn new(vehicle: &str) -> Self {
        Self {
            vehicle: vehicle.into(),
            ..Default::default()
        }
    }

    /// Takes one sample of `topic`.
    pub fn update(&mut self, topic: &str, v: Value, now: Instant) {
        self.received += 1;
        self.last_rx = Some(now);
        if let Some(seq) = v.get("seq").and_then(Value::as_u64) {
            if let Some(prev) = self.last_seq.get(topic)
                && seq > prev + 1
            {
                *self.gaps.entry(topic.to_string()).or_default() += seq - prev - 1;
            }
            self.last_seq.insert(topic.to_string(), seq);
        }
        let push = |h: &mut BTreeMap<&'static str, VecDeque<f64>>, k: &'static str, x: f64| {
            let q = h.entry(k).or_default();
            if q.len() >= HISTORY {
                q.pop_front();
            }
            q.push_back(x);
        };
        match topic {
            "state" => {
                push(&mut self.hist, "roll", num(&v, &["roll"]).to_degrees());
                push(&mut self.hist, "pitch", num(&v, &["pitch"]).to_degrees());
            }
            "setpoints" => {
                push(
                    &mut self.hist,
                    "roll_sp",
                    num(&v, &["roll_sp"]).to_degrees(),
                );
                push(
                    &mut self.hist,
                    "pitch_sp",
                    num(&v, &["pitch_sp"]).to_degrees(),
                );
            }
            _ => {}
        }
        self.latest.insert(topic.to_string(), v);
    }

    /// Seconds since the last sample (None: never).
    pub fn silence(&self, now: Instant) -> Option<f64> {
        self.last_rx.map(|t| now.duration_since(t).as_secs_f64())
    }

    fn get(&self, topic: &str) -> &Value {
        static NULL: Value = Value::Null;
        self.latest.get(topic).unwrap_or(&NULL)
    }
}

fn spark<'a>(title: String, data: &'a [u64], color: Color) -> Sparkline<'a> {
    Sparkline::default()
        .block(Block::default().borders(Borders::ALL).title(title))
        .data(data)
        .style(Style::default().fg(color))
}

/// Both series on one scale (min to max of the two over the window),
/// so a measurement and its setpoint can be compared by eye.
fn scaled_pair(a: Option<&VecDeque<f64>>, b: Option<&VecDeque<f64>>) -> (Vec<u64>, Vec<u64>) {
    let all = a
        .into_iter()
        .chain(b)
        .flat_map(|q| q.iter().copied())
        .filter(|x| x.is_finite());
    let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
        (l.min(x), h.max(x))
    });
    let span = (hi - lo).max(1.0);
    let f = |q: Option<&VecDeque<f64>>| {
        q.map(|q| {
            q.iter()
                .map(|x| {
                    if x.is_finite() {
                        (1.0 + 99.0 * (x - lo) / span) as u64
                    } else {
                        0
                    }
                })
                .collect()
        })
        .unwrap_or_default()
    };
    (f(a), f(b))
}

/// A number, or a dash when it is missing.
fn show(x: f64, decimals: usize) -> String {
    if x.is_finite() {
        format!("{x:.decimals$}")
    } else {
        "—".into()
    }
}

/// Draws the dashboard: a header line, the attitude charts, and the
/// RCAC, surface and loop/bus panels.
pub fn render(f: &mut Frame, s: &MonitorState, now: Instant) {
    let area = f.area();
    let rows = Layout::default()
        .direction(Direction::Vertical)
        .constraints([
            Constraint::Length(3),
            Constraint::Length(10),
            Constraint::Min(8),
        ])
        .split(area);
    f.render_widget(
        Paragraph::new(header(s, now)).block(Block::default().borders(Borders::ALL)),
        rows[0],
    );
    render_charts(f, s, rows[1]);
    let bottom = Layout::default()
        .direction(Direction::Horizontal)
        .constraints([
            Constraint::Percentage(34),
            Constraint::Percentage(33),
            Constraint::Percentage(33),
        ])
        .split(rows[2]);
    let panel = |lines: Vec<Line<'static>>, title: &'static str| {
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(title))
    };
    f.render_widget(panel(rcac_lines(s), "RCAC"), bottom[0]);
    f.render_widget(panel(surface_lines(s), "surfaces"), bottom[1]);
    f.render_widget(panel(loop_bus_lines(s), "loop / bus"), bottom[2]);
}

/// The header: who is flying what, or that nothing arrives.
fn header(s: &MonitorState, now: Instant) -> Line<'static> {
    let status = s.get("status");
    let sp = s.get("setpoints");
    match s.silence(now) {
        None => Line::styled(
            format!(
                "hil monitor — vehicle `{}`: NO TELEMETRY RECEIVED (is a gateway or `hil fly --realtime` running? endpoint reachable?)",
                s.vehicle
            ),
            Style::default().fg(Color::Red),
        ),
        Some(t) if t > 2.0 => Line::styled(
            format!(
                "hil monitor — vehicle `{}`: nothing received for {t:.0} s",
                s.vehicle
            ),
            Style::default().fg(Color::Red),
        ),
        Some(_) => Line::raw(format!(
            "hil monitor — vehicle `{}` | t = {:.1} s | mode {} phase {} leg {} | armed {} failsafe {} | samples {} gaps {}",
            s.vehicle,
            num(s.get("state"), &["sim_time"]),
            sp.get("mode").map(Value::to_string).unwrap_or_default(),
            sp.get("phase").map(Value::to_string).unwrap_or_default(),
            sp.get("leg").map(Value::to_string).unwrap_or_default(),
            status
                .get("armed")
                .map(Value::to_string)
                .unwrap_or_else(|| "?".into()),
            status
                .get("failsafe")
                .map(Value::to_string)
                .unwrap_or_else(|| "?".into()),
            s.received,
            s.gaps.values().sum::<u64>()
        )),
    }
}

/// Bank and elevation, measured and setpoint, as sparklines.
fn render_charts(f: &mut Frame, s: &MonitorState, area: ratatui::layout::Rect) {
    let sp = s.get("setpoints");
    let charts = Layout::default()
        .direction(Direction::Horizontal)
        .constraints([Constraint::Percentage(25); 4])
        .split(area);
    let st = s.get("state");
    let (roll, roll_sp) = scaled_pair(s.hist.get("roll"), s.hist.get("roll_sp"));
    let (pitch, pitch_sp) = scaled_pair(s.hist.get("pitch"), s.hist.get("pitch_sp"));
    f.render_widget(
        spark(
            format!("bank {:.1}°", num(st, &["roll"]).to_degrees()),
            &roll,
            Color::Cyan,
        ),
        charts[0],
    );
    f.render_widget(
        spark(
            format!("bank setpoint {:.1}°", num(sp, &["roll_sp"]).to_degrees()),
            &roll_sp,
            Color::Yellow,
        ),
        charts[1],
    );
    f.render_widget(
        spark(
            format!("elevation {:.1}°", num(st, &["pitch"]).to_degrees()),
            &pitch,
            Color::Cyan,
        ),
        charts[2],
    );
    f.render_widget(
        spark(
            format!("elev. setpoint {:.1}°", num(sp, &["pitch_sp"]).to_degrees()),
            &pitch_sp,
            Color::Yellow,
        ),
        charts[3],
    );
}

/// The adaptive gains against the fixed ones.
fn rcac_lines(s: &MonitorState) -> Vec<Line<'static>> {
    let r = s.get("rcac");
    vec![
        Line::raw(format!(
            "k_φ fixed {:.2}  θ_Φ {:.3}",
            num(r, &["k_roll"]),
            r.pointer("/roll_angle/theta/0")
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN)
        )),
        Line::raw(format!(
            "k_θ fixed {:.2}  θ_Θ {:.3}",
            num(r, &["k_pitch"]),
            r.pointer("/pitch_angle/theta/0")
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN)
        )),
        Line::raw(format!(
            "u_ω p {:.3} q {:.3} r {:.3}",
            num(r, &["roll_rate", "u"]),
            num(r, &["pitch_rate", "u"]),
            num(r, &["yaw_rate", "u"])
        )),
        Line::raw(format!(
            "trace P (Φ) {:.3}",
            num(r, &["roll_angle", "trace_p"])
        )),
    ]
}

/// Each surface's command and position, and the faults.
fn surface_lines(s: &MonitorState) -> Vec<Line<'static>> {
    let sv = s.get("servos");
    let mut lines = Vec::new();
    for name in dbc::Surface::ALL.map(dbc::Surface::name) {
        lines.push(Line::raw(format!(
            "{name:<14} cmd {:6.1}° pos {:6.1}°",
            num(sv, &[name, "cmd"]).to_degrees(),
            num(sv, &[name, "pos"]).to_degrees()
        )));
    }
    let faults = s.get("faults");
    let active = faults
        .get("active")
        .filter(|v| !v.is_null())
        .map(Value::to_string)
        .unwrap_or_else(|| "none".into());
    let flagged = faults
        .get("faulty_surfaces")
        .map(Value::to_string)
        .unwrap_or_else(|| "—".into());
    lines.push(Line::raw(format!(
        "active faults: {active}  flagged: {flagged}"
    )));
    lines
}

/// The real-time loop's timing and the bus counters.
fn loop_bus_lines(s: &MonitorState) -> Vec<Line<'static>> {
    let lp = s.get("loop");
    let bus = s.get("bus");
    vec![
        Line::raw(format!(
            "wake p50 {} µs p99 {} µs",
            show(num(lp, &["wake", "p50_us"]), 0),
            show(num(lp, &["wake", "p99_us"]), 0)
        )),
        Line::raw(format!(
            "compute p99 {} µs overruns {}",
            show(num(lp, &["compute", "p99_us"]), 0),
            show(num(lp, &["overruns"]), 0)
        )),
        Line::raw(format!(
            "sensor→command p50 {} µs p99 {} µs",
            show(num(lp, &["sensor_to_command", "p50_us"]), 0),
            show(num(lp, &["sensor_to_command", "p99_us"]), 0)
        )),
        Line::raw(format!(
            "bus rx {} accepted {}",
            show(num(bus, &["frames"]), 0),
            show(num(bus, &["accepted"]), 0)
        )),
        Line::raw(format!(
            "E2E crc {} repeated {} wrong-seq {} lost {}",
            show(num(bus, &["e2e", "crc_error"]), 0),
            show(num(bus, &["e2e", "repeated"]), 0),
            show(num(bus, &["e2e", "wrong_sequence"]), 0),
            show(num(bus, &["e2e", "lost_frames"]), 0)
        )),
        Line::raw(format!("telemetry gaps {:?}", s.gaps)),
        Line::raw(node_line(s.get("status"))),
    ]
}

/// The DroneCAN node table of the `status` topic: `id name ok|FAULT age`.
fn node_line(status: &Value) -> String {
    let Some(nodes) = status
        .get("nodes")
        .and_then(Value::as_array)
        .filter(|n| !n.is_empty())
    else {
        return String::new();
    };
    let parts: Vec<String> = nodes
        .iter()
        .map(|n| {
            let ok = n.get("ok").and_then(Value::as_bool).unwrap_or(false);
            format!(
                "{} {} {} {:.1}s",
                n.get("id").map(Value::to_string).unwrap_or_default(),
                n.get("name").and_then(Value::as_str).unwrap_or(""),
                if ok { "ok" } else { "FAULT" },
                n.get("age_s").and_then(Value::as_f64).unwrap_or(f64::NAN)
            )
        })
        .collect();
    format!("nodes {}", parts.join(" | "))
}

/// Runs the dashboard until `q` or Ctrl-C.
///
/// The dashboard connects to `connect` (default the local publisher) and
/// listens only on `listen` (none by default), so no other host can feed
/// it telemetry unless asked.
pub fn run(
    vehicle: &str,
    connect: &[String],
    listen: &[String],
    config_file: Option<&std::path::Path>,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<(), GatewayError> {
    let connect = if connect.is_empty() {
        vec![super::DEFAULT_ENDPOINT.to_string()]
    } else {
        connect.to_vec()
    };
    let session = zenoh::open(zenoh_config(config_file, listen, &connect)?)
        .wait()
        .map_err(|e| GatewayError::zenoh("open", e, ""))?;
    let sub = session
        .declare_subscriber(format!("hil/{vehicle}/**"))
        .with(zenoh::handlers::RingChannel::new(4096))
        .wait()
        .map_err(|e| GatewayError::zenoh(format!("subscriber hil/{vehicle}/**"), e, ""))?;
    let mut state = MonitorState::new(vehicle);
    {
        use std::io::IsTerminal as _;
        if !std::io::stdout().is_terminal() || !std::io::stdin().is_terminal() {
            return Err(GatewayError::NotATerminal);
        }
    }
    let mut term = ratatui::init();
    let result = (|| -> Result<(), GatewayError> {
        loop {
            while let Ok(Some(sample)) = sub.try_recv() {
                let key = sample.key_expr().as_str().to_string();
                let topic = key.rsplit('/').next().unwrap_or("").to_string();
                if let Ok(text) = sample.payload().try_to_string()
                    && let Ok(v) = serde_json::from_str::<Value>(&text)
                {
                    state.update(&topic, v, Instant::now());
                }
            }
            term.draw(|f| render(f, &state, Instant::now()))
                .map_err(|source| GatewayError::Terminal { source })?;
            if ratatui::crossterm::event::poll(Duration::from_millis(100)).unwrap_or(false)
                && let Ok(ratatui::crossterm::event::Event::Key(k)) =
                    ratatui::crossterm::event::read()
                && (k.code == ratatui::crossterm::event::KeyCode::Char('q')
                    || (k.code == ratatui::crossterm::event::KeyCode::Char('c')
                        && k.modifiers
                            .contains(ratatui::crossterm::event::KeyModifiers::CONTROL)))
            {
                return Ok(());
            }
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                return Ok(());
            }
        }
    })();
    ratatui::restore();
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;

    fn text(t: &Terminal<TestBackend>) -> String {
        let b = t.backend().buffer();
        let mut s = String::new();
        for y in 0..b.area.height {
            for x in 0..b.area.width {
                s.push_str(b[(x, y)].symbol());
            }
            s.push('\n');
        }
        s
    }

    #[test]
    fn says_when_nothing_is_received_and_shows_data_and_gaps() {
        let mut t = Terminal::new(TestBackend::new(160, 30)).expect("terminal");
        let mut s = MonitorState::new("sim");
        let now = Instant::now();
        t.draw(|f| render(f, &s, now)).expect("draw");
        assert!(text(&t).contains("NO TELEMETRY RECEIVED"));
        s.update(
            "state",
            serde_json::json!({"seq": 0, "roll": 0.5, "pitch": 0.1, "sim_time": 12.0}),
            now,
        );
        s.update(
            "state",
            serde_json::json!({"seq": 3, "roll": 0.5, "pitch": 0.1, "sim_time": 12.1}),
            now,
        );
        s.update("setpoints", serde_json::json!({"seq": 0, "roll_sp": 0.6, "pitch_sp": 0.1, "mode": "mission", "phase": "cruise", "leg": 2}), now);
        s.update(
            "servos",
            serde_json::json!({"seq": 0, "elevator": {"cmd": -0.2, "pos": -0.19}}),
            now,
        );
        t.draw(|f| render(f, &s, now)).expect("draw");
        let out = text(&t);
        assert!(out.contains("bank 28.6°"), "{out}");
        assert!(out.contains("bank setpoint 34.4°"), "{out}");
        assert!(out.contains("gaps 2"), "{out}");
        assert!(out.contains("elevator") && out.contains("-11.5°"), "{out}");
    }

    /// The DroneCAN node table of the status topic, as the monitor prints it.
    #[test]
    fn node_table_line() {
        let st = serde_json::json!({"nodes": [
            {"id": 20, "name": "org.hil.plant.servo020", "health": 0, "mode": 0, "uptime_sec": 12, "age_s": 0.4, "ok": true},
            {"id": 21, "name": "", "health": 0, "mode": 0, "uptime_sec": 9, "age_s": 4.2, "ok": false}
        ]});
        assert_eq!(
            node_line(&st),
            "nodes 20 org.hil.plant.servo020 ok 0.4s | 21  FAULT 4.2s"
        );
        assert_eq!(
            node_line(&serde_json::json!({})),
            "",
            "a DBC bus has no nodes"
        );
    }
}
