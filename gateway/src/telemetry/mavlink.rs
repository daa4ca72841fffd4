//! MAVLink 2 telemetry for QGroundControl and other ground stations,
//! on a thread of its own, outside the control loop. Messages are coded
//! by the `mavlink` crate (common dialect); the transport is a plain UDP
//! socket.
//!
//! Sent, from the newest flight record: HEARTBEAT (1 Hz; fixed wing,
//! armed and mode in `base_mode`, PX4's navigation state in
//! `custom_mode`), SYS_STATUS (2 Hz, with the battery's voltage, current and
//! charge left when the bus carries one), BATTERY_STATUS (1 Hz, with a
//! battery: what QGroundControl's battery display reads), ATTITUDE and GLOBAL_POSITION_INT
//! (20 Hz), VFR_HUD and SERVO_OUTPUT_RAW (10 Hz), NAMED_VALUE_FLOAT with
//! the RCAC gains (2 Hz), MISSION_CURRENT (1 Hz), HOME_POSITION (every
//! 5 s and on request), and STATUSTEXT for every event of
//! [`crate::record::events`] (faults, failsafes, mode changes).
//!
//! Answered, so that a ground station's connection sequence completes:
//! the mission download (MISSION_REQUEST_LIST → MISSION_COUNT, then
//! MISSION_ITEM_INT per request; geofence and rally lists are empty), the
//! parameter list (PARAM_REQUEST_LIST, PARAM_REQUEST_READ: every PARAM_VALUE
//! of [`controller::param_table`]), and the information requests
//! MAV_CMD_REQUEST_MESSAGE (AUTOPILOT_VERSION, HOME_POSITION) and
//! MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES.
//!
//! Read-only, like zenoh: every other command is refused with COMMAND_ACK
//! MAV_RESULT_DENIED, a mission upload with MISSION_ACK MAV_MISSION_DENIED,
//! PARAM_SET with the unchanged PARAM_VALUE; each refusal is printed on
//! stderr and sent as a STATUSTEXT. Nothing received reaches the
//! controller: the thread only reads flight records from a bounded queue.

use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use controller::param_table::{Param, parameters};
use controller::{AutopilotParams, GeoPoint, Leg, MapProjection, Mission, Mode, Ne};
use mavlink::dialects::common::{self as mc, MavMessage};
use mavlink::{MavHeader, MavlinkVersion};
use serde::Serialize;

use crate::error::GatewayError;
use crate::out::ulog::{nav_state, nav_state_of};
use crate::record::events::EventTracker;
use crate::record::{FlightRecord, StateView};
use crate::rt::record_queue::{RecordSink, record_queue};

/// Where the MAVLink stream goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    /// `udpout:HOST:PORT`: send to a ground station listening there
    /// (QGroundControl listens on 14550); its replies come back to our
    /// port.
    UdpOut(SocketAddr),
    /// `udpin:HOST:PORT`: listen there; send to whoever last sent to us.
    UdpIn(SocketAddr),
}

impl Endpoint {
    /// Parses `udpout:HOST:PORT` or `udpin:HOST:PORT`.
    pub fn parse(url: &str) -> Result<Self, GatewayError> {
        let bad = |what: String| GatewayError::Mavlink {
            url: url.into(),
            what,
            source: None,
        };
        let (kind, addr) = url.split_once(':').ok_or_else(|| {
            bad("expected udpout:HOST:PORT (e.g. udpout:127.0.0.1:14550) or udpin:HOST:PORT".into())
        })?;
        if !matches!(kind, "udpout" | "udpin") {
            return Err(bad(format!(
                "unknown transport `{kind}`: use udpout:HOST:PORT or udpin:HOST:PORT"
            )));
        }
        let resolved = addr
            .to_socket_addrs()
            .map_err(|e| GatewayError::Mavlink {
                url: url.into(),
                what: format!("`{addr}` is not HOST:PORT"),
                source: Some(e),
            })?
            .next()
            .ok_or_else(|| bad(format!("`{addr}` resolves to no address")))?;
        if resolved.port() == 0 {
            return Err(bad("port 0 is not a ground station's port".into()));
        }
        Ok(if kind == "udpout" {
            Endpoint::UdpOut(resolved)
        } else {
            Endpoint::UdpIn(resolved)
        })
    }
}

/// What the MAVLink thread describes.
#[derive(Debug, Clone)]
pub struct MavlinkConfig {
    /// The endpoint, as given (`udpout:127.0.0.1:14550`).
    pub url: String,
    /// Our MAVLink system ID (1 unless several vehicles share a link).
    pub system_id: u8,
    /// Home (HOME_POSITION, the mission's reference).
    pub home: GeoPoint,
    /// The flight's mission (sent as the mission list).
    pub mission: Mission,
    /// The autopilot's parameters (sent as the parameter list).
    pub params: AutopilotParams,
}

/// What the MAVLink thread did, for the run's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct MavlinkStats {
    /// Messages sent.
    pub sent: u64,
    /// Messages received and parsed.
    pub received: u64,
    /// Datagrams with bytes that are not a MAVLink message.
    pub unparsed: u64,
    /// Commands, uploads and parameter writes refused.
    pub refused: u64,
    /// Flight records the queue had no room for (the thread fell behind).
    pub records_dropped: u64,
    /// Sends the socket failed (no ground station listening, say).
    pub send_errors: u64,
}

/// The running MAVLink thread: push records to it, then [`finish`](Self::finish).
#[derive(Debug)]
pub struct MavlinkTelemetry {
    sink: RecordSink<FlightRecord>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<MavlinkStats>>,
    local: SocketAddr,
}

impl MavlinkTelemetry {
    /// Opens the socket (errors now, before any flying) and starts the
    /// thread.
    pub fn spawn(cfg: MavlinkConfig) -> Result<Self, GatewayError> {
        let endpoint = Endpoint::parse(&cfg.url)?;
        let url = cfg.url.clone();
        let sock_err = |what: &str, e: std::io::Error| GatewayError::Mavlink {
            url: url.clone(),
            what: what.into(),
            source: Some(e),
        };
        let (socket, peer) = match endpoint {
            Endpoint::UdpOut(to) => {
                let any: SocketAddr = if to.is_ipv4() {
                    ([0, 0, 0, 0], 0).into()
                } else {
                    (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
                };
                (
                    UdpSocket::bind(any).map_err(|e| sock_err("cannot open a UDP socket", e))?,
                    Some(to),
                )
            }
            Endpoint::UdpIn(at) => (
                UdpSocket::bind(at).map_err(|e| {
                    sock_err(
                        "cannot listen there (in use? another gateway or ground station?)",
                        e,
                    )
                })?,
                None,
            ),
        };
        socket
            .set_read_timeout(Some(Duration::from_millis(5)))
            .map_err(|e| sock_err("cannot set the socket's timeout", e))?;
        let local = socket
            .local_addr()
            .map_err(|e| sock_err("cannot read the socket's address", e))?;
        let (sink, records) = record_queue::<FlightRecord>(1024);
        let stop = Arc::new(AtomicBool::new(false));
        let stop2 = Arc::clone(&stop);
        let mut link = Link::new(cfg, socket, peer, endpoint);
        let thread = std::thread::Builder::new()
            .name("mavlink".into())
            .spawn(move || {
                let mut records = records;
                link.run(&mut records, &stop2);
                link.stats
            })
            .map_err(|e| sock_err("cannot start its thread", e))?;
        Ok(Self {
            sink,
            stop,
            thread: Some(thread),
            local,
        })
    }

    /// The local address of the socket (for `udpout`, the port a ground
    /// station's replies come to).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Hands a record to the thread; never blocks (a full queue drops it).
    pub fn push(&mut self, r: &FlightRecord) {
        self.sink.push(*r);
    }

    /// Stops the thread and returns what it did.
    pub fn finish(mut self) -> Result<MavlinkStats, GatewayError> {
        self.stop.store(true, Ordering::Release);
        let dropped = self.sink.dropped();
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(mut s)) => {
                s.records_dropped = dropped;
                Ok(s)
            }
            Some(Err(p)) => Err(GatewayError::panicked("MAVLink", p.as_ref())),
            None => Ok(MavlinkStats::default()),
        }
    }
}

impl Drop for MavlinkTelemetry {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One mission item as MAVLink carries it.
#[derive(Debug, Clone, Copy)]
struct Item {
    command: mc::MavCmd,
    lat: f64,
    lon: f64,
    alt: f64,
    params: [f32; 4],
    /// The mission leg it belongs to.
    leg: usize,
}

/// The mission's legs as MAVLink mission items (altitudes relative to
/// home): take-off, waypoints, loiter-time circles, and the landing as
/// the approach point and a NAV_LAND at touch-down.
fn mission_items(m: &Mission, proj: &MapProjection, takeoff_pitch_deg: f32) -> Vec<Item> {
    let mut v = Vec::new();
    let mut alt = 0.0;
    let at = |p: Ne| proj.reproject(p);
    let mut i = 0;
    while let Some(leg) = m.leg(i) {
        match leg {
            Leg::Takeoff { target, altitude } => {
                alt = altitude;
                let (lat, lon) = at(target);
                let params = [takeoff_pitch_deg, 0.0, 0.0, f32::NAN];
                v.push(Item {
                    command: mc::MavCmd::MAV_CMD_NAV_TAKEOFF,
                    lat,
                    lon,
                    alt,
                    params,
                    leg: i,
                });
            }
            Leg::Waypoint { target, altitude } => {
                alt = altitude;
                let (lat, lon) = at(target);
                let params = [0.0, 0.0, 0.0, f32::NAN];
                v.push(Item {
                    command: mc::MavCmd::MAV_CMD_NAV_WAYPOINT,
                    lat,
                    lon,
                    alt,
                    params,
                    leg: i,
                });
            }
            Leg::Loiter {
                center,
                radius,
                direction,
                duration,
                altitude,
            } => {
                alt = altitude;
                let (lat, lon) = at(center);
                // LOITER_TIME: param1 time (s), param3 radius (> 0 clockwise).
                let r = (radius * direction.signum()) as f32;
                let params = [duration as f32, 0.0, r, 0.0];
                v.push(Item {
                    command: mc::MavCmd::MAV_CMD_NAV_LOITER_TIME,
                    lat,
                    lon,
                    alt,
                    params,
                    leg: i,
                });
            }
            Leg::Land {
                approach,
                touchdown,
            } => {
                let (lat, lon) = at(approach);
                let params = [0.0, 0.0, 0.0, f32::NAN];
                v.push(Item {
                    command: mc::MavCmd::MAV_CMD_NAV_WAYPOINT,
                    lat,
                    lon,
                    alt,
                    params,
                    leg: i,
                });
                let (lat, lon) = at(touchdown);
                let params = [0.0, 0.0, 0.0, f32::NAN];
                v.push(Item {
                    command: mc::MavCmd::MAV_CMD_NAV_LAND,
                    lat,
                    lon,
                    alt: 0.0,
                    params,
                    leg: i,
                });
            }
        }
        i += 1;
    }
    v
}

fn deg7(v: f64) -> i32 {
    if v.is_finite() {
        (v * 1e7).round() as i32
    } else {
        0
    }
}

fn or0(v: f64) -> f32 {
    if v.is_finite() { v as f32 } else { 0.0 }
}

fn severity(s: u8) -> mc::MavSeverity {
    use mc::MavSeverity::*;
    match s {
        0 => MAV_SEVERITY_EMERGENCY,
        1 => MAV_SEVERITY_ALERT,
        2 => MAV_SEVERITY_CRITICAL,
        3 => MAV_SEVERITY_ERROR,
        4 => MAV_SEVERITY_WARNING,
        5 => MAV_SEVERITY_NOTICE,
        6 => MAV_SEVERITY_INFO,
        _ => MAV_SEVERITY_DEBUG,
    }
}

fn sys_status(r: &FlightRecord) -> MavMessage {
    use mc::MavSysStatusSensor as S;
    let sensors = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | S::MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
        | S::MAV_SYS_STATUS_SENSOR_GPS
        | S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
    let health = if r.status.failsafe || r.status.faulty != 0 {
        sensors - S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    } else {
        sensors
    };
    // the battery as MAVLink encodes it: mV, cA, percent; "unknown" as
    // UINT16_MAX and -1
    let p = &r.power;
    let (sensors, health) = if p.connected {
        let b = S::MAV_SYS_STATUS_SENSOR_BATTERY;
        let ok = p.warning == crate::node::battery_monitor::warning::NONE;
        (sensors | b, if ok { health | b } else { health })
    } else {
        (sensors, health)
    };
    let scaled = |v: f64, k: f64, max: f64| (v.is_finite() && v >= 0.0).then(|| (v * k).min(max));
    MavMessage::SYS_STATUS(mc::SYS_STATUS_DATA {
        onboard_control_sensors_present: sensors,
        onboard_control_sensors_enabled: sensors,
        onboard_control_sensors_health: health,
        voltage_battery: scaled(p.voltage_v, 1000.0, 65_534.0).map_or(u16::MAX, |v| v as u16),
        current_battery: scaled(p.current_a, 100.0, 32_767.0).map_or(-1, |v| v as i16),
        battery_remaining: scaled(p.remaining, 100.0, 100.0).map_or(-1, |v| v.round() as i8),
        ..mc::SYS_STATUS_DATA::DEFAULT
    })
}

/// BATTERY_STATUS, what QGroundControl's battery display reads: the pack
/// voltage in the first cell slot (a power module measures no cells), the
/// current, the charge drawn and left, the time to empty; `None` without a
/// battery.
fn battery_status(r: &FlightRecord) -> Option<MavMessage> {
    let p = &r.power;
    if !p.connected {
        return None;
    }
    let ok = |v: f64| v.is_finite() && v >= 0.0;
    let mut voltages = [u16::MAX; 10];
    voltages[0] = (p.voltage_v * 1000.0).clamp(0.0, 65_534.0) as u16;
    use crate::node::battery_monitor::warning as w;
    Some(MavMessage::BATTERY_STATUS(mc::BATTERY_STATUS_DATA {
        id: 0,
        battery_function: mc::MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
        mavtype: mc::MavBatteryType::MAV_BATTERY_TYPE_LIPO,
        temperature: i16::MAX,
        voltages,
        current_battery: if ok(p.current_a) {
            (p.current_a * 100.0).min(32_767.0) as i16
        } else {
            -1
        },
        current_consumed: if ok(p.discharged_mah) {
            p.discharged_mah.round().min(f64::from(i32::MAX)) as i32
        } else {
            -1
        },
        energy_consumed: -1,
        battery_remaining: if ok(p.remaining) {
            (p.remaining * 100.0).round().min(100.0) as i8
        } else {
            -1
        },
        time_remaining: if ok(p.time_remaining_s) {
            p.time_remaining_s.round().min(f64::from(i32::MAX)) as i32
        } else {
            0
        },
        charge_state: match p.warning {
            w::NONE => mc::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
            w::LOW => mc::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW,
            w::CRITICAL => mc::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL,
            _ => mc::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_EMERGENCY,
        },
        ..mc::BATTERY_STATUS_DATA::DEFAULT
    }))
}

fn servo_outputs(r: &FlightRecord, m: [f64; 4], ms: u32) -> MavMessage {
    let a = &r.telemetry.actuators;
    let pwm = |v: f64, max: f64| -> u16 {
        if !r.status.armed || max.is_nan() || max <= 0.0 || !v.is_finite() {
            return 0;
        }
        (1500.0 + 500.0 * (v / max).clamp(-1.0, 1.0)) as u16
    };
    MavMessage::SERVO_OUTPUT_RAW(mc::SERVO_OUTPUT_RAW_DATA {
        time_usec: (ms as u64 * 1000) as u32,
        servo1_raw: pwm(a.left_aileron, m[0]),
        servo2_raw: pwm(a.right_aileron, m[1]),
        servo3_raw: pwm(a.elevator, m[2]),
        servo4_raw: pwm(a.rudder, m[3]),
        servo5_raw: if r.status.armed {
            (1000.0 + 1000.0 * a.throttle.clamp(0.0, 1.0)) as u16
        } else {
            0
        },
        ..mc::SERVO_OUTPUT_RAW_DATA::DEFAULT
    })
}

/// A command that asks for information (or a message rate), changing
/// nothing aboard: `MAV_CMD_REQUEST_*`, `GET_*`, `SET_MESSAGE_INTERVAL`.
fn is_information_request(c: mc::MavCmd) -> bool {
    let name = format!("{c:?}");
    name.starts_with("MAV_CMD_REQUEST_")
        || name.starts_with("MAV_CMD_GET_")
        || c == mc::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
}

/// PX4's `custom_mode` of a navigation state: main mode in bits 16–23,
/// sub mode in bits 24–31 (AUTO = 4 with TAKEOFF 2, MISSION 4, LAND 6;
/// STABILIZED = 7), as PX4's commander packs it; the failsafe (DESCEND)
/// is AUTO/LAND there too.
pub fn px4_custom_mode(nav: u8) -> u32 {
    let (main, sub): (u32, u32) = match nav {
        nav_state::AUTO_TAKEOFF => (4, 2),
        nav_state::AUTO_MISSION => (4, 4),
        nav_state::AUTO_LAND | nav_state::DESCEND => (4, 6),
        nav_state::STAB => (7, 0),
        _ => (0, 0),
    };
    (main << 16) | (sub << 24)
}

/// Commands addressed to every component (0) or to the autopilot (1).
fn for_autopilot(component: u8) -> bool {
    component == 0 || component == 1
}

/// Rates of the periodic messages (period in ms).
const STREAMS: [(Stream, u64); 10] = [
    (Stream::Heartbeat, 1000),
    (Stream::SysStatus, 500),
    (Stream::Battery, 1000),
    (Stream::Attitude, 50),
    (Stream::GlobalPosition, 50),
    (Stream::VfrHud, 100),
    (Stream::Servos, 100),
    (Stream::Gains, 500),
    (Stream::MissionCurrent, 1000),
    (Stream::Home, 5000),
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stream {
    Heartbeat,
    SysStatus,
    Battery,
    Attitude,
    GlobalPosition,
    VfrHud,
    Servos,
    Gains,
    MissionCurrent,
    Home,
}

/// The thread's state.
struct Link {
    cfg: MavlinkConfig,
    socket: UdpSocket,
    peer: Option<SocketAddr>,
    endpoint: Endpoint,
    seq: u8,
    t0: Instant,
    next_due: [u64; STREAMS.len()],
    last: Option<FlightRecord>,
    events: EventTracker,
    proj: MapProjection,
    items: Vec<Item>,
    params: Vec<Param>,
    surface_max: [f64; 4],
    gcs_seen: bool,
    stats: MavlinkStats,
}

impl Link {
    fn new(
        cfg: MavlinkConfig,
        socket: UdpSocket,
        peer: Option<SocketAddr>,
        endpoint: Endpoint,
    ) -> Self {
        let proj = MapProjection::new(cfg.home.lat, cfg.home.lon);
        let takeoff_pitch = cfg.params.landing.takeoff_pitch.to_degrees() as f32;
        let items = mission_items(&cfg.mission, &proj, takeoff_pitch);
        let params = parameters(&cfg.params);
        let surface_max = crate::sim::metrics::MetricAccumulator::limits_of(&cfg.params);
        Self {
            cfg,
            socket,
            peer,
            endpoint,
            seq: 0,
            t0: Instant::now(),
            next_due: [0; STREAMS.len()],
            last: None,
            events: EventTracker::default(),
            proj,
            items,
            params,
            surface_max,
            gcs_seen: false,
            stats: MavlinkStats::default(),
        }
    }

    fn ms(&self) -> u64 {
        self.t0.elapsed().as_millis() as u64
    }

    fn run(&mut self, records: &mut rtrb::Consumer<FlightRecord>, stop: &AtomicBool) {
        let mut buf = [0u8; 2048];
        loop {
            let stopping = stop.load(Ordering::Acquire);
            while let Ok(r) = records.pop() {
                for e in self.events.update(&r) {
                    self.statustext(e.severity, &e.text);
                }
                self.last = Some(r);
            }
            let now = self.ms();
            for (i, (stream, period)) in STREAMS.iter().enumerate() {
                // Before the first record only the heartbeat goes out; the
                // others start with the first record.
                if self.last.is_none() && *stream != Stream::Heartbeat {
                    continue;
                }
                if now >= self.next_due[i] {
                    // On a fixed grid, so the rate holds whatever the
                    // loop's wake-up jitter; a late loop skips, never bursts.
                    let next = self.next_due[i] + period;
                    self.next_due[i] = if next > now { next } else { now + period };
                    self.stream(*stream);
                }
            }
            if stopping {
                return;
            }
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) => self.datagram(&buf[..n], from),
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                // ICMP port unreachable (no ground station yet) and the like:
                // keep sending.
                Err(_) => {}
            }
        }
    }

    fn send(&mut self, msg: &MavMessage) {
        let Some(to) = self.peer else { return };
        let header = MavHeader {
            system_id: u32::from(self.cfg.system_id),
            component_id: 1, // MAV_COMP_ID_AUTOPILOT1
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut out = Vec::with_capacity(300);
        if mavlink::write_versioned_msg(&mut out, MavlinkVersion::V2, header, msg).is_err() {
            self.stats.send_errors += 1;
            return;
        }
        match self.socket.send_to(&out, to) {
            Ok(_) => self.stats.sent += 1,
            Err(_) => self.stats.send_errors += 1,
        }
    }

    fn statustext(&mut self, sev: u8, text: &str) {
        let mut t = text.as_bytes().to_vec();
        t.truncate(50);
        let mut arr = [0u8; 50];
        arr[..t.len()].copy_from_slice(&t);
        self.send(&MavMessage::STATUSTEXT(mc::STATUSTEXT_DATA {
            severity: severity(sev),
            text: arr.into(),
            ..mc::STATUSTEXT_DATA::DEFAULT
        }));
    }

    fn state(&self) -> StateView {
        self.last.map_or(StateView::UNKNOWN, |r| r.measured)
    }

    fn stream(&mut self, s: Stream) {
        let Some(r) = self.last else {
            return self.heartbeat();
        };
        let st = self.state();
        let ms = self.ms() as u32;
        let msg = match s {
            Stream::Heartbeat => return self.heartbeat(),
            Stream::SysStatus => sys_status(&r),
            Stream::Battery => match battery_status(&r) {
                Some(m) => m,
                None => return,
            },
            Stream::Attitude => {
                let rates = r.telemetry.rates;
                MavMessage::ATTITUDE(mc::ATTITUDE_DATA {
                    time_boot_ms: ms,
                    roll: or0(st.roll),
                    pitch: or0(st.pitch),
                    yaw: or0(st.yaw),
                    rollspeed: or0(rates.p),
                    pitchspeed: or0(rates.q),
                    yawspeed: or0(rates.r),
                })
            }
            Stream::GlobalPosition => {
                let (lat, lon) = self.proj.reproject(Ne::new(st.pos[0], st.pos[1]));
                let cm = |v: f64| (or0(v) * 100.0).clamp(-32767.0, 32767.0) as i16;
                let hdg = if st.yaw.is_finite() {
                    (st.yaw.to_degrees().rem_euclid(360.0) * 100.0) as u16
                } else {
                    u16::MAX
                };
                MavMessage::GLOBAL_POSITION_INT(mc::GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat: deg7(lat),
                    lon: deg7(lon),
                    alt: ((self.cfg.home.alt_amsl + or0(st.pos[2]) as f64) * 1000.0) as i32,
                    relative_alt: (or0(st.pos[2]) * 1000.0) as i32,
                    vx: cm(st.vel[0]),
                    vy: cm(st.vel[1]),
                    vz: cm(st.vel[2]),
                    hdg,
                })
            }
            Stream::VfrHud => MavMessage::VFR_HUD(mc::VFR_HUD_DATA {
                airspeed: or0(st.airspeed),
                groundspeed: or0(st.vel[0].hypot(st.vel[1])),
                alt: or0(self.cfg.home.alt_amsl + st.pos[2]),
                climb: or0(-st.vel[2]),
                heading: if st.yaw.is_finite() {
                    st.yaw.to_degrees().rem_euclid(360.0) as i16
                } else {
                    0
                },
                throttle: (r.telemetry.actuators.throttle.clamp(0.0, 1.0) * 100.0) as u16,
            }),
            Stream::Servos => servo_outputs(&r, self.surface_max, ms),
            Stream::Gains => {
                let t = &r.telemetry;
                let values = [
                    ("th_roll", t.rcac_roll.theta[0]),
                    ("th_pitch", t.rcac_pitch.theta[0]),
                    ("u_roll", t.rcac_roll.u),
                    ("u_pitch", t.rcac_pitch.u),
                    ("k_roll", t.k_roll),
                    ("k_pitch", t.k_pitch),
                    ("th_p_e", t.rcac_rate[0].theta[0]),
                    ("th_q_e", t.rcac_rate[1].theta[0]),
                ];
                for (name, v) in values {
                    self.send(&MavMessage::NAMED_VALUE_FLOAT(mc::NAMED_VALUE_FLOAT_DATA {
                        time_boot_ms: ms,
                        value: or0(v),
                        name: name.into(),
                    }));
                }
                return;
            }
            Stream::MissionCurrent => {
                let leg = r.telemetry.leg as usize;
                let seq = self.items.iter().position(|i| i.leg >= leg).unwrap_or(0);
                MavMessage::MISSION_CURRENT(mc::MISSION_CURRENT_DATA {
                    seq: seq as u16,
                    total: self.items.len() as u16,
                    mission_state: if r.telemetry.mission_complete {
                        mc::MissionState::MISSION_STATE_COMPLETE
                    } else {
                        mc::MissionState::MISSION_STATE_ACTIVE
                    },
                    ..mc::MISSION_CURRENT_DATA::DEFAULT
                })
            }
            Stream::Home => return self.home(),
        };
        self.send(&msg);
    }

    fn heartbeat(&mut self) {
        use mc::MavModeFlag as F;
        // The supervisor's start-up wait for the first sensor frames is not
        // a failsafe a pilot should be alarmed by.
        let live = self.events.sensors_live();
        let (armed, failsafe, nav) = match &self.last {
            Some(r) => (
                r.status.armed,
                live && (r.status.failsafe || r.telemetry.mode == Mode::Failsafe),
                nav_state_of(&r.telemetry),
            ),
            None => (false, false, 0),
        };
        // The standard flags say what a generic ground station can show:
        // auto (mission) or stabilized (stabilized mode and the failsafe's
        // wings-level hold).
        let auto = matches!(
            nav,
            nav_state::AUTO_MISSION | nav_state::AUTO_TAKEOFF | nav_state::AUTO_LAND
        );
        let mut base = F::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | F::MAV_MODE_FLAG_STABILIZE_ENABLED
            | F::MAV_MODE_FLAG_HIL_ENABLED;
        if auto {
            base |= F::MAV_MODE_FLAG_AUTO_ENABLED | F::MAV_MODE_FLAG_GUIDED_ENABLED;
        }
        if armed {
            base |= F::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        let state = match (self.last.is_some(), armed, failsafe) {
            (false, _, _) => mc::MavState::MAV_STATE_BOOT,
            (_, _, true) => mc::MavState::MAV_STATE_CRITICAL,
            (_, true, _) => mc::MavState::MAV_STATE_ACTIVE,
            _ => mc::MavState::MAV_STATE_STANDBY,
        };
        self.send(&MavMessage::HEARTBEAT(mc::HEARTBEAT_DATA {
            custom_mode: px4_custom_mode(nav),
            mavtype: mc::MavType::MAV_TYPE_FIXED_WING,
            autopilot: mc::MavAutopilot::MAV_AUTOPILOT_GENERIC,
            base_mode: base,
            system_status: state,
            mavlink_version: 3,
        }));
    }

    fn home(&mut self) {
        let h = self.cfg.home;
        self.send(&MavMessage::HOME_POSITION(mc::HOME_POSITION_DATA {
            latitude: deg7(h.lat),
            longitude: deg7(h.lon),
            altitude: (h.alt_amsl * 1000.0) as i32,
            q: [1.0, 0.0, 0.0, 0.0],
            approach_x: f32::NAN,
            approach_y: f32::NAN,
            approach_z: f32::NAN,
            ..mc::HOME_POSITION_DATA::DEFAULT
        }));
    }

    fn autopilot_version(&mut self) {
        use mc::MavProtocolCapability as C;
        let version = crate::out::ulog::version_release();
        self.send(&MavMessage::AUTOPILOT_VERSION(mc::AUTOPILOT_VERSION_DATA {
            capabilities: C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
            flight_sw_version: version,
            ..mc::AUTOPILOT_VERSION_DATA::DEFAULT
        }));
    }

    fn param_value(&mut self, index: usize) {
        let Some(p) = self.params.get(index).copied() else {
            return;
        };
        self.send(&MavMessage::PARAM_VALUE(mc::PARAM_VALUE_DATA {
            param_value: p.value.as_f32(),
            param_count: self.params.len() as u16,
            param_index: index as u16,
            param_id: p.name.into(),
            param_type: mc::MavParamType::MAV_PARAM_TYPE_REAL32,
        }));
    }

    fn refuse(&mut self, what: &str) {
        self.stats.refused += 1;
        eprintln!("mavlink: refused {what} (telemetry is read-only)");
        let text = format!("read-only, refused: {}", what.replace("MAV_CMD_", ""));
        self.statustext(crate::record::events::severity::WARNING, &text);
    }

    fn for_us(&self, target: u8) -> bool {
        target == 0 || target == self.cfg.system_id
    }

    fn datagram(&mut self, bytes: &[u8], from: SocketAddr) {
        match self.endpoint {
            Endpoint::UdpIn(_) => self.peer = Some(from),
            // udpout talks to one ground station: anything else on our
            // port is ignored (and counted), never answered.
            Endpoint::UdpOut(to) if from != to => {
                self.stats.unparsed += 1;
                return;
            }
            Endpoint::UdpOut(_) => {}
        }
        let mut reader = mavlink::MavlinkReader::new(bytes);
        let mut any = false;
        while let Ok(raw) = reader.read_any_raw_message::<MavMessage>() {
            let header = MavHeader {
                system_id: raw.system_id(),
                component_id: raw.component_id(),
                sequence: raw.sequence(),
            };
            match <MavMessage as mavlink::Message>::parse(
                raw.version(),
                raw.message_id(),
                raw.payload(),
            ) {
                Ok(msg) => {
                    any = true;
                    self.stats.received += 1;
                    self.handle(header, msg);
                }
                Err(_) => self.unknown(header, raw.message_id(), raw.payload()),
            }
        }
        if !any {
            self.stats.unparsed += 1;
        }
    }

    /// A message the dialect cannot decode: a command with a number the
    /// crate does not know is refused here (the crate's COMMAND_ACK
    /// cannot carry an unknown command number, so the refusal is said on
    /// stderr and in a STATUSTEXT only).
    fn unknown(&mut self, header: MavHeader, msgid: u32, payload: &[u8]) {
        // COMMAND_INT (75): command at byte 28; COMMAND_LONG (76): also 28.
        if matches!(msgid, 75 | 76) {
            let mut b = [0u8; 32];
            let n = payload.len().min(32);
            b[..n].copy_from_slice(&payload[..n]);
            if self.for_us(b[30]) {
                let cmd = u16::from_le_bytes([b[28], b[29]]);
                self.refuse(&format!("unknown command {cmd}"));
            }
        }
        let _ = header; // kept for a future per-system refusal log
    }

    // Ground stations still send the deprecated MISSION_REQUEST, SET_MODE
    // and MISSION_SET_CURRENT: they are answered or refused like the rest.
    #[allow(deprecated)]
    fn handle(&mut self, header: MavHeader, msg: MavMessage) {
        use MavMessage as M;
        match msg {
            M::HEARTBEAT(h) if !self.gcs_seen && h.mavtype == mc::MavType::MAV_TYPE_GCS => {
                self.gcs_seen = true;
                eprintln!(
                    "mavlink: ground station system {} connected",
                    header.system_id
                );
            }
            M::PARAM_REQUEST_LIST(d) if self.for_us(d.target_system) => {
                for i in 0..self.params.len() {
                    self.param_value(i);
                }
            }
            M::PARAM_REQUEST_READ(d) if self.for_us(d.target_system) => {
                let index = if d.param_index >= 0 {
                    Some(d.param_index as usize)
                } else {
                    let name = d.param_id.to_str().unwrap_or("");
                    self.params.iter().position(|p| p.name == name)
                };
                if let Some(i) = index {
                    self.param_value(i);
                }
            }
            M::PARAM_SET(d) if self.for_us(d.target_system) => {
                let name = d.param_id.to_str().unwrap_or("?").to_string();
                self.refuse(&format!("PARAM_SET {name}"));
                if let Some(i) = self.params.iter().position(|p| p.name == name) {
                    self.param_value(i);
                }
            }
            M::MISSION_REQUEST_LIST(d) if self.for_us(d.target_system) => {
                let count = if d.mission_type == mc::MavMissionType::MAV_MISSION_TYPE_MISSION {
                    self.items.len() as u16
                } else {
                    0
                };
                self.send(&M::MISSION_COUNT(mc::MISSION_COUNT_DATA {
                    count,
                    target_system: header.system_id as u8,
                    target_component: header.component_id,
                    mission_type: d.mission_type,
                    ..mc::MISSION_COUNT_DATA::DEFAULT
                }));
            }
            M::MISSION_REQUEST_INT(d) if self.for_us(d.target_system) => {
                self.mission_item(header, d.seq, d.mission_type);
            }
            M::MISSION_REQUEST(d) if self.for_us(d.target_system) => {
                self.mission_item(header, d.seq, d.mission_type);
            }
            M::MISSION_COUNT(d) if self.for_us(d.target_system) => {
                self.deny_mission(header, d.mission_type, "mission upload");
            }
            M::MISSION_WRITE_PARTIAL_LIST(d) if self.for_us(d.target_system) => {
                self.deny_mission(header, d.mission_type, "mission upload (partial)");
            }
            M::MISSION_CLEAR_ALL(d) if self.for_us(d.target_system) => {
                self.deny_mission(header, d.mission_type, "MISSION_CLEAR_ALL");
            }
            M::MISSION_SET_CURRENT(d) if self.for_us(d.target_system) => {
                self.refuse("MISSION_SET_CURRENT");
            }
            M::COMMAND_LONG(d)
                if self.for_us(d.target_system) && for_autopilot(d.target_component) =>
            {
                self.command(header, d.command, d.param1);
            }
            M::COMMAND_INT(d)
                if self.for_us(d.target_system) && for_autopilot(d.target_component) =>
            {
                self.command(header, d.command, d.param1);
            }
            M::SET_MODE(_) => self.refuse("SET_MODE"),
            M::MANUAL_CONTROL(_) => self.refuse("MANUAL_CONTROL"),
            M::RC_CHANNELS_OVERRIDE(_) => self.refuse("RC_CHANNELS_OVERRIDE"),
            M::SET_ATTITUDE_TARGET(_) => self.refuse("SET_ATTITUDE_TARGET"),
            M::SET_POSITION_TARGET_GLOBAL_INT(_) | M::SET_POSITION_TARGET_LOCAL_NED(_) => {
                self.refuse("SET_POSITION_TARGET");
            }
            _ => {} // acknowledgements, TIMESYNC, other systems' traffic
        }
    }

    /// Refuses a change to the mission (`what`) with MISSION_ACK DENIED.
    fn deny_mission(&mut self, to: MavHeader, mission_type: mc::MavMissionType, what: &str) {
        self.refuse(what);
        self.mission_ack(to, mission_type, mc::MavMissionResult::MAV_MISSION_DENIED);
    }

    fn mission_ack(
        &mut self,
        to: MavHeader,
        mission_type: mc::MavMissionType,
        r: mc::MavMissionResult,
    ) {
        self.send(&MavMessage::MISSION_ACK(mc::MISSION_ACK_DATA {
            target_system: to.system_id as u8,
            target_component: to.component_id,
            mavtype: r,
            mission_type,
            ..mc::MISSION_ACK_DATA::DEFAULT
        }));
    }

    fn mission_item(&mut self, to: MavHeader, seq: u16, mission_type: mc::MavMissionType) {
        let item = (mission_type == mc::MavMissionType::MAV_MISSION_TYPE_MISSION)
            .then(|| self.items.get(seq as usize).copied())
            .flatten();
        let Some(it) = item else {
            self.mission_ack(
                to,
                mission_type,
                mc::MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            );
            return;
        };
        let current = self.last.map_or(0, |r| r.telemetry.leg as usize);
        self.send(&MavMessage::MISSION_ITEM_INT(mc::MISSION_ITEM_INT_DATA {
            param1: it.params[0],
            param2: it.params[1],
            param3: it.params[2],
            param4: it.params[3],
            x: deg7(it.lat),
            y: deg7(it.lon),
            z: it.alt as f32,
            seq,
            command: it.command,
            target_system: to.system_id as u8,
            target_component: to.component_id,
            frame: mc::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: u8::from(
                it.leg == current
                    && self.items.iter().position(|i| i.leg == current) == Some(seq as usize),
            ),
            autocontinue: 1,
            mission_type,
        }));
    }

    // MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES is superseded but still sent.
    #[allow(deprecated)]
    fn command(&mut self, to: MavHeader, command: mc::MavCmd, param1: f32) {
        use mc::MavCmd as C;
        let served = match command {
            C::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => Some(148),
            C::MAV_CMD_GET_HOME_POSITION => Some(242),
            C::MAV_CMD_REQUEST_MESSAGE => match param1 as u32 {
                148 => Some(148),
                242 => Some(242),
                _ => None,
            },
            _ => None,
        };
        let result = if served.is_some() {
            mc::MavResult::MAV_RESULT_ACCEPTED
        } else if is_information_request(command) {
            // Asked on connect by ground stations (protocol version,
            // component metadata, message intervals): not an attempt at
            // control, so no warning; unsupported, as MAVLink expects.
            mc::MavResult::MAV_RESULT_UNSUPPORTED
        } else {
            self.refuse(&format!("command {command:?}"));
            mc::MavResult::MAV_RESULT_DENIED
        };
        self.send(&MavMessage::COMMAND_ACK(mc::COMMAND_ACK_DATA {
            command,
            result,
            target_system: to.system_id as u8,
            target_component: to.component_id,
            ..mc::COMMAND_ACK_DATA::DEFAULT
        }));
        match served {
            Some(148) => self.autopilot_version(),
            Some(242) => self.home(),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_parse_and_bad_ones_say_what_is_accepted() {
        assert_eq!(
            Endpoint::parse("udpout:127.0.0.1:14550").ok(),
            Some(Endpoint::UdpOut(([127, 0, 0, 1], 14550).into()))
        );
        assert!(matches!(
            Endpoint::parse("udpin:0.0.0.0:14551"),
            Ok(Endpoint::UdpIn(_))
        ));
        for bad in [
            "127.0.0.1:14550",
            "tcp:127.0.0.1:5760",
            "udpout:nohost",
            "udpout:1.2.3.4:99999",
        ] {
            let e = Endpoint::parse(bad).expect_err(bad).to_string();
            assert!(e.contains(bad), "{e}");
        }
        let e = Endpoint::parse("tcp:127.0.0.1:5760")
            .expect_err("tcp")
            .to_string();
        assert!(e.contains("udpout:HOST:PORT"), "{e}");
    }

    #[test]
    fn the_paper_mission_becomes_items_about_home() {
        let p = crate::profile::Profile::bench().expect("bench");
        let proj = MapProjection::new(p.home.lat, p.home.lon);
        let items = mission_items(&p.mission, &proj, 10.0);
        assert!(items.len() >= 4, "{items:?}");
        assert_eq!(items[0].command, mc::MavCmd::MAV_CMD_NAV_TAKEOFF);
        assert_eq!(
            items.last().map(|i| i.command),
            Some(mc::MavCmd::MAV_CMD_NAV_LAND)
        );
        for i in &items {
            assert!((i.lat - p.home.lat).abs() < 0.05 && (i.lon - p.home.lon).abs() < 0.05);
        }
    }
}
