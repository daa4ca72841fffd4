//! PX4 ULog files of a flight, written from the public ULog specification
//! (little endian) under PX4's own topic names and field names, so that
//! Flight Review, PlotJuggler's PX4 layouts and pyulog find what they
//! look for.
//!
//! The file: the 16-byte header (magic `ULog` 0x01 0x12 0x35, version 1,
//! start timestamp in µs), the flag-bits message `B`, `I` info messages
//! (`sys_name`, `ver_sw`, `ver_hw`, `time_ref_utc`, `sys_uuid`), `P`
//! parameters under their PX4 names ([`controller::param_table`]), one
//! `F` format and one `A` subscription per topic, then `D` data and `L`
//! logged messages (arming, mode and phase changes, failsafes, flagged
//! surfaces, plant faults) in time order.
//!
//! Topics, each with `timestamp` in µs first:
//! - PX4's: `vehicle_attitude` (`q[4]`, w first), `vehicle_attitude_setpoint`
//!   (`q_d[4]`, `thrust_body[3]`), `vehicle_angular_velocity` (`xyz[3]`),
//!   `vehicle_rates_setpoint`, `vehicle_local_position` (NED about home),
//!   `vehicle_global_position`, `vehicle_gps_position`, `airspeed_validated`,
//!   `actuator_servos` (normalised to each surface's limit: left, right
//!   aileron, elevator, rudder), `actuator_motors`, `vehicle_status` (at
//!   1 Hz and on every change), and, where a simulator runs in the same
//!   process, `vehicle_attitude_groundtruth` and
//!   `vehicle_local_position_groundtruth`;
//! - this project's: `rcac_status` (the adaptive laws), `hil_status`
//!   (phase, leg, path error) and `hil_servos` (commands and feedback in
//!   rad), from the one field table [`fields`].
//!
//! The PX4 topics carry the autopilot's estimate (what it flew on), as
//! PX4's do; the truth goes into the groundtruth topics. A reader of the
//! same specification ([`parse`]) checks what the writer produced.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use controller::param_table::{Param, ParamValue};
use controller::{AutopilotParams, GeoPoint, MapProjection, Mode, Ne, Telemetry};

use crate::error::GatewayError;
use crate::record::events::{EventTracker, severity};
use crate::record::{FlightRecord, RecordStatus, StateView, fields};

const MAGIC: [u8; 7] = [0x55, 0x4C, 0x6F, 0x67, 0x01, 0x12, 0x35];

/// What the ULog says about the flight besides its samples.
#[derive(Debug, Clone)]
pub struct UlogMeta {
    /// `sys_name` (e.g. `hil-lockstep`, `hil-gateway`).
    pub sys_name: String,
    /// Home: the origin of the local position and its geodetic reference.
    pub home: GeoPoint,
    /// The autopilot's parameters (written under their PX4 names).
    pub params: AutopilotParams,
    /// Whether records carry the simulator's truth (groundtruth topics).
    pub has_truth: bool,
    /// UTC time of the log's timestamp 0 (µs since 1970; 0 if unknown).
    pub start_utc_us: u64,
    /// Lines logged at the start as INFO messages (profile, mission,
    /// fault, wind...).
    pub notes: Vec<String>,
}

impl UlogMeta {
    /// A log about `home` with default parameters, no truth and no notes.
    pub fn new(sys_name: &str, home: GeoPoint, params: AutopilotParams) -> Self {
        Self {
            sys_name: sys_name.into(),
            home,
            params,
            has_truth: false,
            start_utc_us: 0,
            notes: Vec::new(),
        }
    }
}

/// PX4's `vehicle_status` navigation states used here.
pub mod nav_state {
    /// NAVIGATION_STATE_AUTO_MISSION.
    pub const AUTO_MISSION: u8 = 3;
    /// NAVIGATION_STATE_DESCEND (wings level, no position control: the
    /// failsafe's behaviour).
    pub const DESCEND: u8 = 12;
    /// NAVIGATION_STATE_STAB.
    pub const STAB: u8 = 15;
    /// NAVIGATION_STATE_AUTO_TAKEOFF.
    pub const AUTO_TAKEOFF: u8 = 17;
    /// NAVIGATION_STATE_AUTO_LAND.
    pub const AUTO_LAND: u8 = 18;
}

/// The PX4 navigation state of a step: the mode, and within a mission its
/// phase (catapult leg = take-off, approach and flare = land).
pub fn nav_state_of(t: &Telemetry) -> u8 {
    use controller::FlightPhase::*;
    match t.mode {
        Mode::Failsafe => nav_state::DESCEND,
        Mode::Stabilized => nav_state::STAB,
        Mode::Mission => match t.phase {
            Takeoff => nav_state::AUTO_TAKEOFF,
            Cruise => nav_state::AUTO_MISSION,
            Approach | Flare | Landed => nav_state::AUTO_LAND,
        },
    }
}

/// The attitude quaternion (w, x, y, z; Hamilton, body to NED) of Euler
/// angles roll, pitch, yaw (rad, ZYX), as PX4's `q` fields hold it.
pub fn quaternion(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    plant_sim::rigid_body::quat_from_euler(roll, pitch, yaw)
}

/// Where a topic's fields go: their format, or their bytes.
trait Sink {
    /// A field of type `ty` (an array of `len` of them if `len` is given).
    fn field(&mut self, ty: &str, len: Option<usize>, name: &str, bytes: &[u8]);
}

struct FormatSink(String);

impl Sink for FormatSink {
    fn field(&mut self, ty: &str, len: Option<usize>, name: &str, _: &[u8]) {
        self.0.push_str(ty);
        if let Some(n) = len {
            let _ = write!(self.0, "[{n}]");
        }
        self.0.push(' ');
        self.0.push_str(name);
        self.0.push(';');
    }
}

struct DataSink<'a>(&'a mut Vec<u8>);

impl Sink for DataSink<'_> {
    fn field(&mut self, _: &str, _: Option<usize>, _: &str, bytes: &[u8]) {
        self.0.extend_from_slice(bytes);
    }
}

/// Typed field writers over a [`Sink`].
struct Row<'a>(&'a mut dyn Sink);

impl Row<'_> {
    fn u64(&mut self, n: &str, v: u64) {
        self.0.field("uint64_t", None, n, &v.to_le_bytes());
    }
    fn u32(&mut self, n: &str, v: u32) {
        self.0.field("uint32_t", None, n, &v.to_le_bytes());
    }
    fn u16(&mut self, n: &str, v: u16) {
        self.0.field("uint16_t", None, n, &v.to_le_bytes());
    }
    fn u8(&mut self, n: &str, v: u8) {
        self.0.field("uint8_t", None, n, &[v]);
    }
    fn i8(&mut self, n: &str, v: i8) {
        self.0.field("int8_t", None, n, &v.to_le_bytes());
    }
    fn bool(&mut self, n: &str, v: bool) {
        self.0.field("bool", None, n, &[u8::from(v)]);
    }
    fn f32(&mut self, n: &str, v: f64) {
        self.0.field("float", None, n, &(v as f32).to_le_bytes());
    }
    fn f64(&mut self, n: &str, v: f64) {
        self.0.field("double", None, n, &v.to_le_bytes());
    }
    fn f32s<const N: usize>(&mut self, n: &str, v: [f64; N]) {
        let mut b = [0u8; 64];
        for (i, x) in v.iter().enumerate() {
            b[4 * i..4 * i + 4].copy_from_slice(&(*x as f32).to_le_bytes());
        }
        self.0.field("float", Some(N), n, &b[..4 * N]);
    }
}

/// What a topic's writer sees of one step.
struct Ctx<'a> {
    r: &'a FlightRecord,
    ts: u64,
    meta: &'a Derived,
    /// Angular acceleration (rad/s², body), from the previous sample.
    rate_derivative: [f64; 3],
    /// When the current navigation state began (µs).
    nav_since: u64,
    /// UTC of this sample (µs since 1970; 0 if the start is unknown).
    utc_us: u64,
}

/// Values derived once from [`UlogMeta`].
#[derive(Debug, Clone)]
struct Derived {
    proj: MapProjection,
    home: GeoPoint,
    surface_max: [f64; 4],
}

fn fin(v: f64) -> bool {
    v.is_finite()
}

fn attitude(w: &mut Row, c: &Ctx, s: &StateView) {
    w.u64("timestamp", c.ts);
    w.u64("timestamp_sample", c.ts);
    w.f32s("q", quaternion(s.roll, s.pitch, s.yaw));
    w.f32s("delta_q_reset", [0.0; 4]);
    w.u8("quat_reset_counter", 0);
}

fn local_position(w: &mut Row, c: &Ctx, s: &StateView) {
    let h = &c.meta.home;
    let xy = fin(s.pos[0]) && fin(s.pos[1]);
    let z = fin(s.pos[2]);
    let vxy = fin(s.vel[0]) && fin(s.vel[1]);
    let vz = fin(s.vel[2]);
    w.u64("timestamp", c.ts);
    w.u64("timestamp_sample", c.ts);
    w.bool("xy_valid", xy);
    w.bool("z_valid", z);
    w.bool("v_xy_valid", vxy);
    w.bool("v_z_valid", vz);
    w.f32("x", s.pos[0]);
    w.f32("y", s.pos[1]);
    w.f32("z", -s.pos[2]);
    w.f32s("delta_xy", [0.0; 2]);
    w.u8("xy_reset_counter", 0);
    w.f32("delta_z", 0.0);
    w.u8("z_reset_counter", 0);
    w.f32("vx", s.vel[0]);
    w.f32("vy", s.vel[1]);
    w.f32("vz", s.vel[2]);
    w.f32("z_deriv", s.vel[2]);
    w.f32s("delta_vxy", [0.0; 2]);
    w.u8("vxy_reset_counter", 0);
    w.f32("delta_vz", 0.0);
    w.u8("vz_reset_counter", 0);
    w.f32("heading", s.yaw);
    w.bool("heading_good_for_control", fin(s.yaw));
    w.bool("xy_global", true);
    w.bool("z_global", true);
    w.u64("ref_timestamp", 0);
    w.f64("ref_lat", h.lat);
    w.f64("ref_lon", h.lon);
    w.f32("ref_alt", h.alt_amsl);
}

/// The PX4 topics, then this project's, in the order of their msg_id.
type Writer = fn(&mut Row, &Ctx);

struct Topic {
    name: &'static str,
    write: Writer,
    /// Only where records carry the truth.
    truth_only: bool,
}

const PX4_TOPICS: &[Topic] = &[
    Topic {
        name: "vehicle_attitude",
        write: |w, c| attitude(w, c, &c.r.measured),
        truth_only: false,
    },
    Topic {
        name: "vehicle_attitude_setpoint",
        write: |w, c| {
            let t = &c.r.telemetry;
            w.u64("timestamp", c.ts);
            w.f32("yaw_sp_move_rate", 0.0);
            // A fixed wing has no yaw setpoint: PX4 fills the current yaw.
            w.f32s("q_d", quaternion(t.roll_sp, t.pitch_sp, c.r.measured.yaw));
            w.f32s("thrust_body", [t.actuators.throttle, 0.0, 0.0]);
            w.bool("reset_integral", false);
            w.bool("fw_control_yaw_wheel", false);
        },
        truth_only: false,
    },
    Topic {
        name: "vehicle_angular_velocity",
        write: |w, c| {
            let r = &c.r.telemetry.rates;
            w.u64("timestamp", c.ts);
            w.u64("timestamp_sample", c.ts);
            w.f32s("xyz", [r.p, r.q, r.r]);
            w.f32s("xyz_derivative", c.rate_derivative);
        },
        truth_only: false,
    },
    Topic {
        name: "vehicle_rates_setpoint",
        write: |w, c| {
            let t = &c.r.telemetry;
            w.u64("timestamp", c.ts);
            w.f32("roll", t.rate_sp.p);
            w.f32("pitch", t.rate_sp.q);
            w.f32("yaw", t.rate_sp.r);
            w.f32s("thrust_body", [t.actuators.throttle, 0.0, 0.0]);
            w.bool("reset_integral", false);
        },
        truth_only: false,
    },
    Topic {
        name: "vehicle_local_position",
        write: |w, c| local_position(w, c, &c.r.measured),
        truth_only: false,
    },
    Topic {
        name: "vehicle_global_position",
        write: |w, c| {
            let s = &c.r.measured;
            let (lat, lon) = c.meta.proj.reproject(Ne::new(s.pos[0], s.pos[1]));
            let alt = c.meta.home.alt_amsl + s.pos[2];
            w.u64("timestamp", c.ts);
            w.u64("timestamp_sample", c.ts);
            w.f64("lat", lat);
            w.f64("lon", lon);
            w.f32("alt", alt);
            w.f32("alt_ellipsoid", alt);
            w.bool("lat_lon_valid", fin(lat) && fin(lon));
            w.bool("alt_valid", fin(alt));
            w.f32("delta_alt", 0.0);
            w.f32("delta_terrain", 0.0);
            w.u8("lat_lon_reset_counter", 0);
            w.u8("alt_reset_counter", 0);
            w.u8("terrain_reset_counter", 0);
            w.f32("eph", 1.0);
            w.f32("epv", 1.5);
            w.f32("terrain_alt", c.meta.home.alt_amsl);
            w.bool("terrain_alt_valid", true);
            w.bool("dead_reckoning", false);
        },
        truth_only: false,
    },
    Topic {
        name: "vehicle_gps_position",
        write: |w, c| {
            let s = &c.r.measured;
            let (lat, lon) = c.meta.proj.reproject(Ne::new(s.pos[0], s.pos[1]));
            let fix = fin(lat) && fin(lon);
            let alt = c.meta.home.alt_amsl + s.pos[2];
            w.u64("timestamp", c.ts);
            w.u64("timestamp_sample", c.ts);
            w.u32("device_id", 0);
            w.f64("latitude_deg", lat);
            w.f64("longitude_deg", lon);
            w.f64("altitude_msl_m", alt);
            w.f64("altitude_ellipsoid_m", alt);
            w.f32("eph", 1.0);
            w.f32("epv", 1.5);
            w.f32("vel_m_s", s.vel[0].hypot(s.vel[1]));
            w.f32("vel_n_m_s", s.vel[0]);
            w.f32("vel_e_m_s", s.vel[1]);
            w.f32("vel_d_m_s", s.vel[2]);
            w.f32("cog_rad", s.vel[1].atan2(s.vel[0]));
            w.bool("vel_ned_valid", fin(s.vel[0]) && fin(s.vel[1]));
            w.u8("fix_type", if fix { 3 } else { 0 });
            w.u8("satellites_used", if fix { 12 } else { 0 });
            w.u64("time_utc_usec", if fix { c.utc_us } else { 0 });
        },
        truth_only: false,
    },
    Topic {
        name: "airspeed_validated",
        write: |w, c| {
            let v = c.r.measured.airspeed;
            let ias = c.r.measured.ias;
            w.u64("timestamp", c.ts);
            // No instrument error is modelled: calibrated = indicated.
            w.f32("indicated_airspeed_m_s", ias);
            w.f32("calibrated_airspeed_m_s", ias);
            w.f32("true_airspeed_m_s", v);
            w.f32("calibrated_ground_minus_wind_m_s", f64::NAN);
            w.f32("true_ground_minus_wind_m_s", f64::NAN);
            w.bool("airspeed_sensor_measurement_valid", fin(v));
            w.i8("airspeed_source", if fin(v) { 1 } else { -1 });
        },
        truth_only: false,
    },
    Topic {
        name: "actuator_servos",
        write: |w, c| {
            let a = &c.r.telemetry.actuators;
            let m = &c.meta.surface_max;
            let mut v = [f64::NAN; 15];
            for (i, x) in [a.left_aileron, a.right_aileron, a.elevator, a.rudder]
                .into_iter()
                .enumerate()
            {
                v[i] = if c.r.status.armed && m[i] > 0.0 {
                    (x / m[i]).clamp(-1.0, 1.0)
                } else {
                    f64::NAN
                };
            }
            w.u64("timestamp", c.ts);
            w.u64("timestamp_sample", c.ts);
            w.f32s("control", v);
        },
        truth_only: false,
    },
    Topic {
        name: "actuator_motors",
        write: |w, c| {
            let mut v = [f64::NAN; 12];
            if c.r.status.armed {
                v[0] = c.r.telemetry.actuators.throttle.clamp(0.0, 1.0);
            }
            w.u64("timestamp", c.ts);
            w.u64("timestamp_sample", c.ts);
            w.u16("reversible_flags", 0);
            w.f32s("control", v);
        },
        truth_only: false,
    },
    Topic {
        name: "vehicle_status",
        write: |w, c| {
            let st = &c.r.status;
            let nav = nav_state_of(&c.r.telemetry);
            w.u64("timestamp", c.ts);
            w.u64("armed_time", 0);
            w.u64("takeoff_time", 0);
            w.u8("arming_state", if st.armed { 2 } else { 1 });
            w.u8("latest_arming_reason", 3);
            w.u8("latest_disarming_reason", 3);
            w.u64("nav_state_timestamp", c.nav_since);
            w.u8("nav_state_user_intention", nav_state::AUTO_MISSION);
            w.u8("nav_state", nav);
            w.u16("failure_detector_status", 0);
            w.u8("hil_state", 1);
            w.u8("vehicle_type", 2);
            w.bool(
                "failsafe",
                st.failsafe || c.r.telemetry.mode == Mode::Failsafe,
            );
            w.bool("is_vtol", false);
            w.bool("is_vtol_tailsitter", false);
            w.bool("in_transition_mode", false);
            w.bool("in_transition_to_fw", false);
            w.u8("system_type", 1);
            w.u8("system_id", 1);
            w.u8("component_id", 1);
            w.bool("pre_flight_checks_pass", true);
        },
        truth_only: false,
    },
    Topic {
        name: "vehicle_attitude_groundtruth",
        write: |w, c| attitude(w, c, c.r.truth.as_ref().unwrap_or(&StateView::UNKNOWN)),
        truth_only: true,
    },
    Topic {
        name: "vehicle_local_position_groundtruth",
        write: |w, c| local_position(w, c, c.r.truth.as_ref().unwrap_or(&StateView::UNKNOWN)),
        truth_only: true,
    },
];

/// Index of `vehicle_status` in [`PX4_TOPICS`] (written at 1 Hz and on
/// change, not every sample).
fn is_status(name: &str) -> bool {
    name == "vehicle_status"
}

/// The topics of a log, PX4's first, then this project's ([`fields::ULOG_TOPICS`]).
pub fn topic_names(has_truth: bool) -> Vec<&'static str> {
    PX4_TOPICS
        .iter()
        .filter(|t| has_truth || !t.truth_only)
        .map(|t| t.name)
        .chain(fields::ULOG_TOPICS)
        .collect()
}

/// `ver_sw_release` as PX4 encodes it: 0xMMmmpp followed by the type
/// byte (255 = release).
pub fn version_release() -> u32 {
    let n = |s: &str| s.parse::<u32>().unwrap_or(0) & 0xff;
    (n(env!("CARGO_PKG_VERSION_MAJOR")) << 24)
        | (n(env!("CARGO_PKG_VERSION_MINOR")) << 16)
        | (n(env!("CARGO_PKG_VERSION_PATCH")) << 8)
        | 0xff
}

fn msg(out: &mut Vec<u8>, kind: u8, payload: &[u8]) {
    out.extend_from_slice(&(payload.len().min(u16::MAX as usize) as u16).to_le_bytes());
    out.push(kind);
    out.extend_from_slice(&payload[..payload.len().min(u16::MAX as usize)]);
}

fn info(out: &mut Vec<u8>, key: &str, ty: &str, value: &[u8]) {
    let k = format!("{ty} {key}");
    let mut p = vec![k.len() as u8];
    p.extend_from_slice(k.as_bytes());
    p.extend_from_slice(value);
    msg(out, b'I', &p);
}

fn info_str(out: &mut Vec<u8>, key: &str, value: &str) {
    info(
        out,
        key,
        &format!("char[{}]", value.len()),
        value.as_bytes(),
    );
}

fn param(out: &mut Vec<u8>, p: &Param) {
    let (ty, bytes) = match p.value {
        ParamValue::Float(v) => ("float", v.to_le_bytes()),
        ParamValue::Int(v) => ("int32_t", v.to_le_bytes()),
    };
    let k = format!("{ty} {}", p.name);
    let mut b = vec![k.len() as u8];
    b.extend_from_slice(k.as_bytes());
    b.extend_from_slice(&bytes);
    msg(out, b'P', &b);
}

fn logged(out: &mut Vec<u8>, level: u8, ts: u64, text: &str) {
    let mut p = Vec::with_capacity(9 + text.len());
    p.push(level);
    p.extend_from_slice(&ts.to_le_bytes());
    p.extend_from_slice(text.as_bytes());
    msg(out, b'L', &p);
}

/// Streams a flight into ULog bytes: [`UlogWriter::header`] once, then
/// [`UlogWriter::append`] per record.
#[derive(Debug, Clone)]
pub struct UlogWriter {
    meta: UlogMeta,
    derived: Derived,
    /// msg_id of each topic written, in [`topic_names`] order.
    names: Vec<&'static str>,
    prev: Option<(f64, [f64; 3], RecordStatus, Mode, controller::FlightPhase)>,
    tracker: EventTracker,
    last_status_us: Option<u64>,
    notes_done: bool,
    /// The current navigation state and when it began (µs).
    nav: Option<(u8, u64)>,
}

impl UlogWriter {
    /// A writer for the flight `meta` describes.
    pub fn new(meta: UlogMeta) -> Self {
        let derived = Derived {
            proj: MapProjection::new(meta.home.lat, meta.home.lon),
            home: meta.home,
            surface_max: crate::sim::metrics::MetricAccumulator::limits_of(&meta.params),
        };
        let names = topic_names(meta.has_truth);
        Self {
            meta,
            derived,
            names,
            prev: None,
            tracker: EventTracker::default(),
            last_status_us: None,
            notes_done: false,
            nav: None,
        }
    }

    /// Everything before the first data message: header, flags, info,
    /// parameters, formats and subscriptions.
    pub fn header(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(8192);
        out.extend_from_slice(&MAGIC);
        out.push(1);
        out.extend_from_slice(&0u64.to_le_bytes());
        msg(&mut out, b'B', &[0u8; 40]);
        info_str(&mut out, "sys_name", &self.meta.sys_name);
        info_str(&mut out, "ver_sw", env!("CARGO_PKG_VERSION"));
        info(
            &mut out,
            "ver_sw_release",
            "uint32_t",
            &version_release().to_le_bytes(),
        );
        info_str(
            &mut out,
            "ver_hw",
            if self.meta.has_truth {
                "SITL"
            } else {
                "HIL_GATEWAY"
            },
        );
        info(&mut out, "time_ref_utc", "int32_t", &0i32.to_le_bytes());
        for p in controller::param_table::parameters(&self.meta.params) {
            param(&mut out, &p);
        }
        let dummy = FlightRecord {
            t: 0.0,
            telemetry: Telemetry::default(),
            measured: StateView::UNKNOWN,
            truth: None,
            path_error: f64::NAN,
            status: RecordStatus::default(),
        };
        let ctx = Ctx {
            r: &dummy,
            ts: 0,
            meta: &self.derived,
            rate_derivative: [0.0; 3],
            nav_since: 0,
            utc_us: 0,
        };
        for name in &self.names {
            let mut f = FormatSink(format!("{name}:"));
            if let Some(t) = PX4_TOPICS.iter().find(|t| t.name == *name) {
                (t.write)(&mut Row(&mut f), &ctx);
            } else {
                f.0.push_str("uint64_t timestamp;");
                for (key, _) in fields::ulog_fields(name) {
                    f.0.push_str(&format!("float {key};"));
                }
            }
            msg(&mut out, b'F', f.0.as_bytes());
        }
        for (id, t) in self.names.iter().enumerate() {
            let mut p = vec![0u8];
            p.extend_from_slice(&(id as u16).to_le_bytes());
            p.extend_from_slice(t.as_bytes());
            msg(&mut out, b'A', &p);
        }
        out
    }

    /// Appends one record's data messages, and the logged messages of
    /// what changed since the previous record.
    pub fn append(&mut self, out: &mut Vec<u8>, s: &FlightRecord) {
        let ts = (s.t * 1e6).round().max(0.0) as u64;
        self.events(out, ts, s);
        let r = &s.telemetry.rates;
        let rates = [r.p, r.q, r.r];
        let rate_derivative = match self.prev {
            Some((t0, r0, ..)) if s.t > t0 => {
                let dt = s.t - t0;
                [0, 1, 2].map(|i| (rates[i] - r0[i]) / dt)
            }
            _ => [0.0; 3],
        };
        let status_changed = self
            .prev
            .is_none_or(|p| p.2 != s.status || p.3 != s.telemetry.mode || p.4 != s.telemetry.phase);
        let status_due = status_changed
            || self
                .last_status_us
                .is_none_or(|t| ts.saturating_sub(t) >= 1_000_000);
        let nav = nav_state_of(&s.telemetry);
        if self.nav.is_none_or(|(n, _)| n != nav) {
            self.nav = Some((nav, ts));
        }
        let ctx = Ctx {
            r: s,
            ts,
            meta: &self.derived,
            rate_derivative,
            nav_since: self.nav.map_or(ts, |(_, t)| t),
            utc_us: if self.meta.start_utc_us > 0 {
                self.meta.start_utc_us + ts
            } else {
                0
            },
        };
        for (id, name) in self.names.iter().enumerate() {
            let mut p = Vec::with_capacity(256);
            p.extend_from_slice(&(id as u16).to_le_bytes());
            if let Some(t) = PX4_TOPICS.iter().find(|t| t.name == *name) {
                if is_status(name) && !status_due {
                    continue;
                }
                (t.write)(&mut Row(&mut DataSink(&mut p)), &ctx);
            } else {
                p.extend_from_slice(&ts.to_le_bytes());
                for (_, f) in fields::ulog_fields(name) {
                    p.extend_from_slice(&((f.get)(s) as f32).to_le_bytes());
                }
            }
            msg(out, b'D', &p);
        }
        if status_due {
            self.last_status_us = Some(ts);
        }
        self.prev = Some((s.t, rates, s.status, s.telemetry.mode, s.telemetry.phase));
    }

    /// `L` messages: the notes once, then what changed
    /// ([`EventTracker`]), each at its ASCII log level as PX4 writes it.
    fn events(&mut self, out: &mut Vec<u8>, ts: u64, s: &FlightRecord) {
        if !self.notes_done {
            self.notes_done = true;
            for n in &self.meta.notes {
                logged(out, b'0' + severity::INFO, ts, n);
            }
        }
        for e in self.tracker.update(s) {
            logged(out, b'0' + e.severity, ts, &e.text);
        }
    }
}

/// Encodes a flight as ULog bytes.
pub fn encode(samples: &[FlightRecord], meta: UlogMeta) -> Vec<u8> {
    let mut w = UlogWriter::new(meta);
    let mut out = w.header();
    out.reserve(samples.len() * 1200);
    for s in samples {
        w.append(&mut out, s);
    }
    out
}

/// Writes a flight's ULog file.
pub fn write(path: &Path, samples: &[FlightRecord], meta: UlogMeta) -> Result<(), GatewayError> {
    std::fs::write(path, encode(samples, meta)).map_err(|e| GatewayError::io(path, "write", e))
}

/// A parsed ULog file (what the reader understood).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ULogFile {
    /// Header timestamp (µs).
    pub start_us: u64,
    /// `I` messages: key → value (text; numbers in decimal).
    pub info: BTreeMap<String, String>,
    /// `P` parameters: name → value.
    pub params: BTreeMap<String, f64>,
    /// Formats: name → fields (type, name), arrays expanded to `name[i]`
    /// as pyulog names them.
    pub formats: BTreeMap<String, Vec<(String, String)>>,
    /// Data per message name: rows of field values (timestamp first).
    pub data: BTreeMap<String, Vec<Vec<f64>>>,
    /// `L` logged messages: (level digit, timestamp µs, text).
    pub messages: Vec<(u8, u64, String)>,
}

impl ULogFile {
    /// The column `field` of topic `topic` (None if either is missing).
    pub fn column(&self, topic: &str, field: &str) -> Option<Vec<f64>> {
        let i = self
            .formats
            .get(topic)?
            .iter()
            .position(|(_, n)| n == field)?;
        Some(self.data.get(topic)?.iter().map(|r| r[i]).collect())
    }
}

fn type_size(t: &str) -> Option<usize> {
    Some(match t {
        "int8_t" | "uint8_t" | "bool" | "char" => 1,
        "int16_t" | "uint16_t" => 2,
        "int32_t" | "uint32_t" | "float" => 4,
        "int64_t" | "uint64_t" | "double" => 8,
        _ => return None,
    })
}

fn read_value(t: &str, b: &[u8]) -> f64 {
    let a = |n: usize| -> [u8; 8] {
        let mut x = [0u8; 8];
        x[..n].copy_from_slice(&b[..n]);
        x
    };
    match t {
        "int8_t" => f64::from(b[0] as i8),
        "uint8_t" | "bool" | "char" => f64::from(b[0]),
        "int16_t" => f64::from(i16::from_le_bytes([b[0], b[1]])),
        "uint16_t" => f64::from(u16::from_le_bytes([b[0], b[1]])),
        "int32_t" => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        "uint32_t" => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        "float" => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        "int64_t" => i64::from_le_bytes(a(8)) as f64,
        "uint64_t" => u64::from_le_bytes(a(8)) as f64,
        "double" => f64::from_le_bytes(a(8)),
        _ => f64::NAN,
    }
}

/// `float[4]` → ("float", 4); `float` → ("float", 1).
fn split_array(t: &str) -> Result<(&str, usize), String> {
    match t.split_once('[') {
        None => Ok((t, 1)),
        Some((base, rest)) => {
            let n = rest
                .strip_suffix(']')
                .and_then(|n| n.parse::<usize>().ok())
                .filter(|n| *n > 0 && *n <= 4096)
                .ok_or_else(|| format!("bad array type `{t}`"))?;
            Ok((base, n))
        }
    }
}

/// Why ULog bytes could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("ULog: {message}")]
pub struct UlogError {
    /// What is wrong, e.g. "not a ULog file (bad magic)".
    pub message: String,
}

/// Parses ULog bytes (scalar and array fields of basic types; nested
/// types are rejected).
pub fn parse(bytes: &[u8]) -> Result<ULogFile, UlogError> {
    parse_messages(bytes).map_err(|message| UlogError { message })
}

/// A key `type name` and its value bytes as text or a number.
fn key_value(p: &[u8], what: &str) -> Result<(String, String, f64), String> {
    let kl = *p.first().ok_or_else(|| format!("empty {what}"))? as usize;
    let key = std::str::from_utf8(
        p.get(1..1 + kl)
            .ok_or_else(|| format!("short {what} key"))?,
    )
    .map_err(|e| e.to_string())?;
    let (ty, name) = key.split_once(' ').unwrap_or(("", key));
    let v = &p[1 + kl..];
    let (base, _) = split_array(ty)?;
    let num = match type_size(base) {
        Some(n) if base != "char" && v.len() >= n => read_value(base, v),
        _ => f64::NAN,
    };
    let text = if base == "char" || !num.is_finite() {
        String::from_utf8_lossy(v).into_owned()
    } else {
        format!("{num}")
    };
    Ok((name.to_string(), text, num))
}

/// An `F` message: the topic's name and its fields, arrays expanded.
fn parse_format(p: &[u8]) -> Result<(String, Vec<(String, String)>), String> {
    let s = std::str::from_utf8(p).map_err(|e| e.to_string())?;
    let (name, rest) = s.split_once(':').ok_or("format without ':'")?;
    let mut fields = Vec::new();
    for fd in rest.split(';').filter(|x| !x.is_empty()) {
        let (t, n) = fd
            .split_once(' ')
            .ok_or_else(|| format!("bad field `{fd}`"))?;
        let (base, count) = split_array(t)?;
        if type_size(base).is_none() {
            return Err(format!("unsupported type `{t}`"));
        }
        if t.contains('[') {
            for k in 0..count {
                fields.push((base.to_string(), format!("{n}[{k}]")));
            }
        } else {
            fields.push((base.to_string(), n.to_string()));
        }
    }
    if fields.first().map(|x| (x.0.as_str(), x.1.as_str())) != Some(("uint64_t", "timestamp")) {
        return Err(format!(
            "{name}: the first field must be uint64_t timestamp"
        ));
    }
    Ok((name.to_string(), fields))
}

fn parse_messages(bytes: &[u8]) -> Result<ULogFile, String> {
    if bytes.len() < 16 || bytes[..7] != MAGIC {
        return Err("not a ULog file (bad magic)".into());
    }
    let mut f = ULogFile {
        start_us: u64::from_le_bytes(bytes[8..16].try_into().map_err(|_| "short header")?),
        ..Default::default()
    };
    let mut subs: BTreeMap<u16, String> = BTreeMap::new();
    let mut i = 16;
    let mut first = true;
    while i + 3 <= bytes.len() {
        let size = u16::from_le_bytes([bytes[i], bytes[i + 1]]) as usize;
        let kind = bytes[i + 2];
        let p = bytes
            .get(i + 3..i + 3 + size)
            .ok_or_else(|| format!("message at byte {i} runs past the end"))?;
        if first && kind != b'B' {
            return Err("the flag-bits message must follow the header".into());
        }
        first = false;
        match kind {
            b'B' => {
                if p.len() < 40 {
                    return Err("short flag bits".into());
                }
                if p[8..16].iter().any(|b| *b != 0) {
                    return Err("unknown incompatible flags".into());
                }
            }
            b'I' => {
                let (name, text, _) = key_value(p, "info")?;
                f.info.insert(name, text);
            }
            b'P' => {
                let (name, _, v) = key_value(p, "parameter")?;
                f.params.insert(name, v);
            }
            b'L' => {
                if p.len() < 9 {
                    return Err("short logged message".into());
                }
                let ts = u64::from_le_bytes(p[1..9].try_into().map_err(|_| "short logged")?);
                f.messages
                    .push((p[0], ts, String::from_utf8_lossy(&p[9..]).into_owned()));
            }
            b'F' => {
                let (name, fields) = parse_format(p)?;
                f.formats.insert(name, fields);
            }
            b'A' => {
                let id = u16::from_le_bytes([
                    *p.get(1).ok_or("short add")?,
                    *p.get(2).ok_or("short add")?,
                ]);
                let name = String::from_utf8_lossy(&p[3..]).into_owned();
                if !f.formats.contains_key(&name) {
                    return Err(format!("subscription to `{name}` without a format"));
                }
                subs.insert(id, name);
            }
            b'D' => {
                let id = u16::from_le_bytes([
                    *p.first().ok_or("short data")?,
                    *p.get(1).ok_or("short data")?,
                ]);
                let name = subs
                    .get(&id)
                    .ok_or_else(|| format!("data for unknown msg_id {id}"))?;
                let fields = &f.formats[name];
                let mut row = Vec::with_capacity(fields.len());
                let mut o = 2;
                for (t, _) in fields {
                    let n = type_size(t).unwrap_or(0);
                    let b = p
                        .get(o..o + n)
                        .ok_or_else(|| format!("{name}: data shorter than its format"))?;
                    row.push(read_value(t, b));
                    o += n;
                }
                f.data.entry(name.clone()).or_default().push(row);
            }
            _ => {} // other message types are skipped, as the spec allows
        }
        i += 3 + size;
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_of_known_attitudes() {
        let q = quaternion(0.0, 0.0, 0.0);
        assert_eq!(q, [1.0, 0.0, 0.0, 0.0]);
        // 90° yaw: rotation about z
        let q = quaternion(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((q[0] - h).abs() < 1e-12 && (q[3] - h).abs() < 1e-12);
        // roll back out of a general quaternion (as Flight Review does)
        let (r, p, y) = (0.3, -0.2, 2.0);
        let [w, x, yq, z] = quaternion(r, p, y);
        let roll = (2.0 * (w * x + yq * z)).atan2(1.0 - 2.0 * (x * x + yq * yq));
        let pitch = (2.0 * (w * yq - z * x)).asin();
        let yaw = (2.0 * (w * z + x * yq)).atan2(1.0 - 2.0 * (yq * yq + z * z));
        assert!((roll - r).abs() < 1e-12 && (pitch - p).abs() < 1e-12 && (yaw - y).abs() < 1e-12);
    }

    #[test]
    fn every_format_matches_its_data_size() {
        let meta = UlogMeta {
            has_truth: true,
            ..UlogMeta::new(
                "t",
                GeoPoint {
                    lat: 47.0,
                    lon: 8.0,
                    alt_amsl: 400.0,
                },
                AutopilotParams::default(),
            )
        };
        let mut r = FlightRecord {
            t: 1.5,
            telemetry: Telemetry::default(),
            measured: StateView::UNKNOWN,
            truth: Some(StateView::UNKNOWN),
            path_error: 0.0,
            status: RecordStatus {
                armed: true,
                ..RecordStatus::default()
            },
        };
        r.measured.pos = [10.0, 20.0, 30.0];
        let bytes = encode(&[r, r], meta);
        let f = parse(&bytes).expect("parses");
        for name in topic_names(true) {
            assert!(f.formats.contains_key(name), "{name}");
            assert!(
                !f.data.get(name).is_none_or(Vec::is_empty),
                "{name} has data"
            );
        }
        assert_eq!(
            f.data["vehicle_status"].len(),
            1,
            "status on change or at 1 Hz only"
        );
        assert!(f.params.contains_key("FW_RR_P"));
        assert_eq!(f.info.get("sys_name").map(String::as_str), Some("t"));
        assert_eq!(f.info.get("time_ref_utc").map(String::as_str), Some("0"));
        assert!(f.messages.iter().any(|m| m.2 == "Armed"));
        let lat = f.column("vehicle_global_position", "lat").expect("lat");
        assert!((lat[0] - 47.0).abs() < 1e-3 && lat[0] > 47.0);
        let x = f.column("vehicle_local_position", "x").expect("x");
        assert_eq!(x[0], 10.0);
        let z = f.column("vehicle_local_position", "z").expect("z");
        assert_eq!(z[0], -30.0);
    }
}
