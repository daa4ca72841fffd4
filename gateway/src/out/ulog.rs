//! PX4 ULog files of a flight, written from the public ULog specification
//! (little endian) under PX4's own topic names and field names, so that
//! Flight Review, PlotJuggler's PX4 layouts and pyulog find what they
//! look for.
//!
//! The file: the 16-byte header (magic `ULog` 0x01 0x12 0x35, version 1,
//! start timestamp in µs), the flag-bits message `B`, `I` info messages
//! (`sys_name`, `ver_data_format` 2, `ver_sw` the git commit, `ver_sw_release`,
//! `ver_hw`, `time_ref_utc`), `P` parameters under their PX4 names
//! ([`controller::param_table`], and `MAV_TYPE` 1, `SYS_AUTOSTART` 2100,
//! `SYS_HITL` 1, the battery's `BAT1_*`), one `F` format per nested type and per topic and one `A`
//! subscription per topic, then `D` data and `L` logged messages
//! (arming, mode and phase changes, failsafes, flagged surfaces, plant
//! faults) in time order.
//!
//! Topics, each as PX4 v1.16's message definition has it (field names,
//! types, units; what this bench does not know is NaN), `timestamp` in µs
//! first, at three rates ([`Rate`]):
//! - every control step (250 Hz, where the caller streams every step):
//!   `vehicle_angular_velocity`, `vehicle_rates_setpoint`,
//!   `vehicle_torque_setpoint`, `vehicle_thrust_setpoint`, `actuator_servos`
//!   (normalised to each surface's limit: left, right aileron, elevator,
//!   rudder), `actuator_motors`, `sensor_combined` (the IMU samples);
//! - every recorded sample (50 Hz): `vehicle_attitude` (`q[4]`, w first),
//!   `vehicle_attitude_setpoint`, `vehicle_local_position` (NED about home,
//!   `dist_bottom` the height above the flat field), `vehicle_global_position`,
//!   `vehicle_gps_position` (these three from the first fix on),
//!   `airspeed_validated`, `airspeed`, `tecs_status`, `battery_status`
//!   (from the first battery sample on, where the bus carries one: the
//!   gateway's [`crate::node::battery_monitor`]), and where a simulator
//!   runs in the same process `vehicle_attitude_groundtruth` and
//!   `vehicle_local_position_groundtruth`;
//! - at 1 Hz and on every change of status, mode, phase or leg:
//!   `vehicle_status`, `failsafe_flags`, `position_setpoint_triplet` (the
//!   legs as PX4 position setpoints), `vehicle_imu_status` (rates, means,
//!   variances and PX4's vibration metrics of the IMU samples), `cpuload`
//!   (this process's CPU load and RAM share);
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
    /// The mission flown (`position_setpoint_triplet`), if known.
    pub mission: Option<controller::Mission>,
    /// The battery the gateway estimates (its `BAT1_*` parameters), if the
    /// profile is known.
    pub battery: Option<crate::node::battery_monitor::BatteryConfig>,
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
            mission: None,
            battery: None,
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
    fn i32(&mut self, n: &str, v: i32) {
        self.0.field("int32_t", None, n, &v.to_le_bytes());
    }
    fn u32s<const N: usize>(&mut self, n: &str, v: [u32; N]) {
        let mut b = [0u8; 64];
        for (i, x) in v.iter().enumerate() {
            b[4 * i..4 * i + 4].copy_from_slice(&x.to_le_bytes());
        }
        self.0.field("uint32_t", Some(N), n, &b[..4 * N]);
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
    /// The IMU samples' statistics since the last `vehicle_imu_status`.
    imu: ImuSummary,
    /// The process's CPU load and RAM share (0..1).
    cpu: (f64, f64),
    /// The time of the first position fix (µs): the local frame's
    /// reference time.
    ref_ts: u64,
    /// Time since the previous IMU row (µs): `sensor_combined`'s
    /// integration intervals.
    imu_dt_us: u32,
}

impl Ctx<'_> {
    /// The record's body rates (rad/s).
    fn rates(&self) -> [f64; 3] {
        let r = &self.r.telemetry.rates;
        [r.p, r.q, r.r]
    }
}

/// What `vehicle_imu_status` reports of the IMU samples of one interval.
#[derive(Debug, Clone, Copy, Default)]
struct ImuSummary {
    rate_hz: f64,
    mean_accel: [f64; 3],
    var_accel: [f64; 3],
    mean_gyro: [f64; 3],
    var_gyro: [f64; 3],
    accel_vibration: f64,
    gyro_vibration: f64,
}

/// Running sums of the IMU samples (the sensor_combined rows), and PX4's
/// vibration metrics: low-passed (0.99/0.01 per sample) |Δaccel| and
/// |Δgyro| between consecutive samples.
#[derive(Debug, Clone, Copy, Default)]
struct ImuAccumulator {
    n: u64,
    since_us: u64,
    sum: [f64; 6],
    sum_sq: [f64; 6],
    last: Option<[f64; 6]>,
    accel_vibration: f64,
    gyro_vibration: f64,
}

impl ImuAccumulator {
    fn add(&mut self, accel: [f64; 3], gyro: [f64; 3]) {
        let v = [accel[0], accel[1], accel[2], gyro[0], gyro[1], gyro[2]];
        if v.iter().any(|x| !x.is_finite()) {
            return;
        }
        if let Some(l) = self.last {
            let da = ((v[0] - l[0]).powi(2) + (v[1] - l[1]).powi(2) + (v[2] - l[2]).powi(2)).sqrt();
            let dg = ((v[3] - l[3]).powi(2) + (v[4] - l[4]).powi(2) + (v[5] - l[5]).powi(2)).sqrt();
            self.accel_vibration = 0.99 * self.accel_vibration + 0.01 * da;
            self.gyro_vibration = 0.99 * self.gyro_vibration + 0.01 * dg;
        }
        self.last = Some(v);
        self.n += 1;
        for ((sum, sq), x) in self.sum.iter_mut().zip(&mut self.sum_sq).zip(v) {
            *sum += x;
            *sq += x * x;
        }
    }

    /// The interval's summary up to `now_us`; starts the next interval.
    fn take(&mut self, now_us: u64) -> ImuSummary {
        let n = self.n.max(1) as f64;
        let mean = |i: usize| self.sum[i] / n;
        let var = |i: usize| (self.sum_sq[i] / n - mean(i).powi(2)).max(0.0);
        let dt = now_us.saturating_sub(self.since_us) as f64 * 1e-6;
        let out = ImuSummary {
            rate_hz: if dt > 0.0 { self.n as f64 / dt } else { 0.0 },
            mean_accel: [mean(0), mean(1), mean(2)],
            var_accel: [var(0), var(1), var(2)],
            mean_gyro: [mean(3), mean(4), mean(5)],
            var_gyro: [var(3), var(4), var(5)],
            accel_vibration: self.accel_vibration,
            gyro_vibration: self.gyro_vibration,
        };
        *self = Self {
            since_us: now_us,
            last: self.last,
            accel_vibration: self.accel_vibration,
            gyro_vibration: self.gyro_vibration,
            ..Self::default()
        };
        out
    }
}

/// This process's CPU load (CPU time over wall time since the previous
/// reading) and resident memory as a share of the machine's, read at most
/// twice a second of wall time.
#[derive(Debug, Clone, Copy)]
struct CpuMeter {
    last: Option<(std::time::Instant, f64)>,
    value: (f64, f64),
}

impl CpuMeter {
    fn new() -> Self {
        Self {
            last: None,
            value: (0.0, 0.0),
        }
    }

    fn read(&mut self) -> (f64, f64) {
        let now = std::time::Instant::now();
        if self
            .last
            .is_some_and(|(t, _)| now.duration_since(t).as_secs_f64() < 0.5)
        {
            return self.value;
        }
        let cpu = process_cpu_seconds();
        if let Some((t, c)) = self.last {
            let wall = now.duration_since(t).as_secs_f64();
            let cores = std::thread::available_parallelism().map_or(1.0, |n| n.get() as f64);
            self.value.0 = ((cpu - c) / wall / cores).clamp(0.0, 1.0);
        }
        self.value.1 = ram_share();
        self.last = Some((now, cpu));
        self.value
    }
}

/// User and system CPU time of this process (s).
fn process_cpu_seconds() -> f64 {
    // SAFETY: getrusage fills the zeroed struct it is given and reads nothing else.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: a valid pointer to an owned rusage.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return 0.0;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// This process's resident set as a share of the machine's memory.
fn ram_share() -> f64 {
    let rss_pages = std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .nth(1)
                .and_then(|v| v.parse::<f64>().ok())
        });
    let total_kb = std::fs::read_to_string("/proc/meminfo").ok().and_then(|s| {
        s.lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
    });
    match (rss_pages, total_kb) {
        (Some(p), Some(t)) if t > 0.0 => {
            // SAFETY: sysconf reads a constant of the system.
            let page_kb = unsafe { libc::sysconf(libc::_SC_PAGESIZE) }.max(1) as f64 / 1024.0;
            (p * page_kb / t).clamp(0.0, 1.0)
        }
        _ => 0.0,
    }
}

/// Values derived once from [`UlogMeta`].
#[derive(Debug, Clone)]
struct Derived {
    proj: MapProjection,
    home: GeoPoint,
    surface_max: [f64; 4],
    mission: Option<controller::Mission>,
    /// FW_T_ALT_TC (s) and FW_THR_CRUISE, for `tecs_status`.
    tecs_alt_tc: f64,
    throttle_trim: f64,
    /// The battery's cells and capacity, for `battery_status`.
    battery: Option<crate::node::battery_monitor::BatteryConfig>,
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

/// PX4's `battery_status` of the power module (SOURCE_POWER_MODULE, id 1):
/// what the gateway measures and estimates; PX4's invalid markers (−1)
/// where the bus carries no current; the smart-battery fields unknown.
fn battery_status(w: &mut Row, c: &Ctx) {
    let p = &c.r.power;
    let or_invalid = |v: f64| if fin(v) { v } else { -1.0 };
    let (cells, capacity) = c
        .meta
        .battery
        .map_or((0, 0.0), |b| (b.cells, b.capacity_mah));
    w.u64("timestamp", c.ts);
    w.bool("connected", p.connected);
    w.f32(
        "voltage_v",
        if fin(p.voltage_v) { p.voltage_v } else { 0.0 },
    );
    w.f32("current_a", or_invalid(p.current_a));
    w.f32("current_average_a", or_invalid(p.current_average_a));
    w.f32("discharged_mah", or_invalid(p.discharged_mah));
    w.f32("remaining", or_invalid(p.remaining));
    w.f32("scale", -1.0);
    w.f32("time_remaining_s", p.time_remaining_s);
    w.f32("temperature", f64::NAN);
    w.u8("cell_count", cells);
    w.u8("source", c.meta.battery.map_or(0, |b| b.source.px4()));
    w.u8("priority", 0);
    w.u16("capacity", capacity.round().clamp(0.0, 65_535.0) as u16);
    for f in [
        "cycle_count",
        "average_time_to_empty",
        "serial_number",
        "manufacture_date",
        "state_of_health",
        "max_error",
    ] {
        w.u16(f, 0);
    }
    w.u8("id", 1);
    w.u16("interface_error", 0);
    // a power module measures the pack, not its cells: PX4 then reports
    // the pack voltage shared evenly over the cells
    let n = usize::from(cells).min(14);
    let per_cell = if n > 0 && fin(p.voltage_v) {
        p.voltage_v / n as f64
    } else {
        0.0
    };
    w.f32s::<14>(
        "voltage_cell_v",
        std::array::from_fn(|i| if i < n { per_cell } else { 0.0 }),
    );
    w.f32("max_cell_voltage_delta", 0.0);
    w.bool("is_powering_off", false);
    w.bool("is_required", false);
    w.u8("warning", p.warning);
    w.u16("faults", 0);
    w.f32("full_charge_capacity_wh", f64::NAN);
    w.f32("remaining_capacity_wh", f64::NAN);
    w.u16("over_discharge_count", 0);
    w.f32(
        "nominal_voltage",
        if cells > 0 {
            f64::from(cells) * plant_sim::battery::NOMINAL_CELL_VOLTAGE
        } else {
            f64::NAN
        },
    );
    for f in [
        "internal_resistance_estimate",
        "ocv_estimate",
        "ocv_estimate_filtered",
        "volt_based_soc_estimate",
        "voltage_prediction",
        "prediction_error",
        "estimation_covariance_norm",
    ] {
        w.f32(f, f64::NAN);
    }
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
    w.f32("ax", f64::NAN);
    w.f32("ay", f64::NAN);
    w.f32("az", f64::NAN);
    w.f32("heading", s.yaw);
    w.f32("heading_var", f64::NAN);
    w.f32("unaided_heading", f64::NAN);
    w.f32("delta_heading", 0.0);
    w.u8("heading_reset_counter", 0);
    w.bool("heading_good_for_control", fin(s.yaw));
    w.f32("tilt_var", f64::NAN);
    w.bool("xy_global", true);
    w.bool("z_global", true);
    w.u64("ref_timestamp", c.ref_ts);
    w.f64("ref_lat", h.lat);
    w.f64("ref_lon", h.lon);
    w.f32("ref_alt", h.alt_amsl);
    // The field is flat at home's altitude: the height above it is the
    // distance to the ground (no range sensor: the bitfield is 0).
    w.bool("dist_bottom_valid", z);
    w.f32("dist_bottom", s.pos[2]);
    w.f32("dist_bottom_var", f64::NAN);
    w.f32("delta_dist_bottom", 0.0);
    w.u8("dist_bottom_reset_counter", 0);
    w.u8("dist_bottom_sensor_bitfield", 0);
    w.f32("eph", 1.0);
    w.f32("epv", 1.5);
    w.f32("evh", 0.3);
    w.f32("evv", 0.3);
    w.bool("dead_reckoning", false);
    w.f32("vxy_max", f64::INFINITY);
    w.f32("vz_max", f64::INFINITY);
    w.f32("hagl_min", f64::INFINITY);
    w.f32("hagl_max_z", f64::INFINITY);
    w.f32("hagl_max_xy", f64::INFINITY);
}

/// The nested formats some topics use, written before the topics'.
const NESTED_FORMATS: &[(&str, Writer)] =
    &[("position_setpoint", |w, c| position_setpoint(w, c, None))];

/// The format of a topic with nested fields, which its writer cannot
/// describe by itself.
fn nested_format(topic: &str) -> Option<&'static str> {
    (topic == "position_setpoint_triplet").then_some(
        "position_setpoint_triplet:uint64_t timestamp;position_setpoint previous;position_setpoint current;position_setpoint next;",
    )
}

/// A `position_setpoint`: leg `i`'s target, if it exists (PX4's
/// PositionSetpoint.msg; the altitude AMSL, the loiter radius and
/// direction; what the mission does not say is NaN).
fn position_setpoint(w: &mut Row, c: &Ctx, i: Option<usize>) {
    let leg = i.and_then(|i| c.meta.mission.and_then(|m| m.leg(i)));
    let home_alt = c.meta.home.alt_amsl;
    // (type, point, altitude above the field, loiter radius, direction)
    let (ty, p, alt, radius, ccw) = match leg {
        Some(controller::Leg::Takeoff { target, altitude }) => (3, target, altitude, 0.0, false),
        Some(controller::Leg::Waypoint { target, altitude }) => (0, target, altitude, 0.0, false),
        Some(controller::Leg::Loiter {
            center,
            radius,
            direction,
            altitude,
            ..
        }) => (2, center, altitude, radius, direction < 0.0),
        Some(controller::Leg::Land { touchdown, .. }) => (4, touchdown, 0.0, 0.0, false),
        None => (0, Ne::new(f64::NAN, f64::NAN), f64::NAN, 0.0, false),
    };
    let (lat, lon) = c.meta.proj.reproject(p);
    w.u64("timestamp", c.ts);
    w.bool("valid", leg.is_some());
    w.u8("type", ty);
    w.f32("vx", f64::NAN);
    w.f32("vy", f64::NAN);
    w.f32("vz", f64::NAN);
    w.f64("lat", lat);
    w.f64("lon", lon);
    w.f32("alt", home_alt + alt);
    w.f32("yaw", f64::NAN);
    w.f32("loiter_radius", radius);
    w.f32("loiter_minor_radius", f64::NAN);
    w.bool("loiter_direction_counter_clockwise", ccw);
    w.f32("loiter_orientation", 0.0);
    w.u8("loiter_pattern", 0);
    w.f32("acceptance_radius", f64::NAN);
    w.f32("alt_acceptance_radius", f64::NAN);
    w.f32(
        "cruising_speed",
        c.meta.mission.map_or(f64::NAN, |m| m.cruise_airspeed),
    );
    w.bool("gliding_enabled", false);
    w.f32("cruising_throttle", f64::NAN);
}

/// The PX4 topics, then this project's, in the order of their msg_id.
type Writer = fn(&mut Row, &Ctx);

/// How often a topic is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Rate {
    /// Every control step (250 Hz) where the caller streams every step
    /// ([`UlogWriter::step`]): the rates, their setpoints and the
    /// actuator outputs, whose FFT and PSD Flight Review draws only above
    /// 100 Hz.
    Control,
    /// Every recorded sample (50 Hz by default).
    Sample,
    /// At 1 Hz and whenever the record's status, mode, phase or leg change.
    Status,
}

struct Topic {
    name: &'static str,
    write: Writer,
    /// Only where records carry the truth.
    truth_only: bool,
    rate: Rate,
}

const PX4_TOPICS: &[Topic] = &[
    Topic {
        name: "vehicle_attitude",
        write: |w, c| attitude(w, c, &c.r.measured),
        truth_only: false,
        rate: Rate::Sample,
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
        rate: Rate::Sample,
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
        rate: Rate::Control,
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
        rate: Rate::Control,
    },
    Topic {
        name: "vehicle_local_position",
        write: |w, c| local_position(w, c, &c.r.measured),
        truth_only: false,
        rate: Rate::Sample,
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
        rate: Rate::Sample,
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
            // Nominal accuracy figures, fixed (not measured): the bus
            // carries no accuracy from the receiver, and the simulated one
            // has no RF front end (no noise floor, AGC or jamming).
            w.f32("s_variance_m_s", 0.3);
            w.f32("c_variance_rad", 0.05);
            w.u8("fix_type", if fix { 3 } else { 0 });
            w.f32("eph", 1.0);
            w.f32("epv", 1.5);
            w.f32("hdop", 0.8);
            w.f32("vdop", 1.2);
            w.i32("noise_per_ms", 0);
            w.u16("automatic_gain_control", 0);
            w.u8("jamming_state", 0);
            w.i32("jamming_indicator", 0);
            w.u8("spoofing_state", 0);
            w.f32("vel_m_s", s.vel[0].hypot(s.vel[1]));
            w.f32("vel_n_m_s", s.vel[0]);
            w.f32("vel_e_m_s", s.vel[1]);
            w.f32("vel_d_m_s", s.vel[2]);
            w.f32("cog_rad", s.vel[1].atan2(s.vel[0]));
            w.bool("vel_ned_valid", fin(s.vel[0]) && fin(s.vel[1]));
            w.i32("timestamp_time_relative", 0);
            w.u64("time_utc_usec", if fix { c.utc_us } else { 0 });
            w.u8("satellites_used", if fix { 12 } else { 0 });
            w.f32("heading", f64::NAN);
            w.f32("heading_offset", 0.0);
            w.f32("heading_accuracy", f64::NAN);
            w.f32("rtcm_injection_rate", 0.0);
            w.u8("selected_rtcm_instance", 0);
            w.bool("rtcm_crc_failed", false);
            w.u8("rtcm_msg_used", 0);
        },
        truth_only: false,
        rate: Rate::Sample,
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
            w.i8("selected_airspeed_index", if fin(v) { 1 } else { -1 });
            w.f32("airspeed_derivative_filtered", f64::NAN);
            w.f32("throttle_filtered", c.r.telemetry.axis.throttle);
            w.f32("pitch_filtered", c.r.measured.pitch);
        },
        truth_only: false,
        rate: Rate::Sample,
    },
    Topic {
        name: "actuator_servos",
        write: |w, c| {
            let a = &c.r.telemetry.actuators;
            let m = &c.meta.surface_max;
            let mut v = [f64::NAN; 8];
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
        rate: Rate::Control,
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
        rate: Rate::Control,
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
            w.u8("executor_in_charge", 0);
            w.u32("valid_nav_states_mask", 0);
            w.u32("can_set_nav_states_mask", 0);
            // PX4's failure detector has no bit for a servo that does not
            // follow (the flagged surface is a logged message instead)
            w.u16("failure_detector_status", 0);
            w.u8("hil_state", 1);
            w.u8("vehicle_type", 2);
            w.bool(
                "failsafe",
                st.failsafe || c.r.telemetry.mode == Mode::Failsafe,
            );
            // nobody takes over from the bench's autopilot
            w.bool("failsafe_and_user_took_over", false);
            w.u8("failsafe_defer_state", 0);
            w.bool("gcs_connection_lost", false);
            w.u8("gcs_connection_lost_counter", 0);
            w.bool("high_latency_data_link_lost", false);
            w.bool("is_vtol", false);
            w.bool("is_vtol_tailsitter", false);
            w.bool("in_transition_mode", false);
            w.bool("in_transition_to_fw", false);
            w.u8("system_type", 1);
            w.u8("system_id", 1);
            w.u8("component_id", 1);
            w.bool("safety_button_available", false);
            w.bool("safety_off", st.armed);
            w.bool("power_input_valid", true);
            w.bool("usb_connected", false);
            w.bool("open_drone_id_system_present", false);
            w.bool("open_drone_id_system_healthy", false);
            w.bool("parachute_system_present", false);
            w.bool("parachute_system_healthy", false);
            w.bool("rc_calibration_in_progress", false);
            w.bool("calibration_enabled", false);
            w.bool("pre_flight_checks_pass", true);
        },
        truth_only: false,
        rate: Rate::Status,
    },
    Topic {
        name: "battery_status",
        write: battery_status,
        truth_only: false,
        rate: Rate::Sample,
    },
    Topic {
        name: "airspeed",
        write: |w, c| {
            let s = &c.r.measured;
            w.u64("timestamp", c.ts);
            w.u64("timestamp_sample", c.ts);
            w.f32("indicated_airspeed_m_s", s.ias);
            w.f32("true_airspeed_m_s", s.airspeed);
            w.f32("confidence", if fin(s.airspeed) { 1.0 } else { 0.0 });
        },
        truth_only: false,
        rate: Rate::Sample,
    },
    Topic {
        name: "tecs_status",
        write: |w, c| {
            let t = &c.r.telemetry;
            let s = &c.r.measured;
            let alt_sp = c.meta.home.alt_amsl + t.altitude_sp;
            w.u64("timestamp", c.ts);
            w.f32("altitude_sp", alt_sp);
            w.f32("altitude_reference", alt_sp);
            w.f32("altitude_time_constant", c.meta.tecs_alt_tc);
            w.f32("height_rate_reference", t.climb_rate_sp);
            w.f32("height_rate_direct", f64::NAN);
            w.f32("height_rate_setpoint", t.climb_rate_sp);
            w.f32("height_rate", -s.vel[2]);
            w.f32("equivalent_airspeed_sp", t.airspeed_sp);
            w.f32("true_airspeed_sp", t.airspeed_sp);
            w.f32("true_airspeed_filtered", s.airspeed);
            for f in [
                "true_airspeed_derivative_sp",
                "true_airspeed_derivative",
                "true_airspeed_derivative_raw",
                "total_energy_rate_sp",
                "total_energy_rate",
                "total_energy_balance_rate_sp",
                "total_energy_balance_rate",
                "throttle_integ",
                "pitch_integ",
            ] {
                w.f32(f, f64::NAN);
            }
            w.f32("throttle_sp", t.axis.throttle);
            w.f32("pitch_sp_rad", t.pitch_sp);
            w.f32("throttle_trim", c.meta.throttle_trim);
            w.f32("underspeed_ratio", 0.0);
            w.f32("fast_descend_ratio", 0.0);
        },
        truth_only: false,
        rate: Rate::Sample,
    },
    Topic {
        name: "vehicle_torque_setpoint",
        write: |w, c| {
            let a = &c.r.telemetry.axis;
            w.u64("timestamp", c.ts);
            w.u64("timestamp_sample", c.ts);
            w.f32s("xyz", [a.roll, a.pitch, a.yaw]);
        },
        truth_only: false,
        rate: Rate::Control,
    },
    Topic {
        name: "vehicle_thrust_setpoint",
        write: |w, c| {
            w.u64("timestamp", c.ts);
            w.u64("timestamp_sample", c.ts);
            w.f32s("xyz", [c.r.telemetry.axis.throttle, 0.0, 0.0]);
        },
        truth_only: false,
        rate: Rate::Control,
    },
    Topic {
        name: "sensor_combined",
        write: |w, c| {
            let s = &c.r.measured;
            w.u64("timestamp", c.ts);
            w.f32s("gyro_rad", s.rates);
            w.u32("gyro_integral_dt", c.imu_dt_us);
            w.i32("accelerometer_timestamp_relative", 0);
            w.f32s("accelerometer_m_s2", s.accel);
            w.u32("accelerometer_integral_dt", c.imu_dt_us);
            w.u8("accelerometer_clipping", 0);
            w.u8("gyro_clipping", 0);
            w.u8("accel_calibration_count", 0);
            w.u8("gyro_calibration_count", 0);
        },
        truth_only: false,
        rate: Rate::Control,
    },
    Topic {
        name: "vehicle_imu_status",
        write: |w, c| {
            let m = &c.imu;
            w.u64("timestamp", c.ts);
            w.u32("accel_device_id", 0);
            w.u32("gyro_device_id", 0);
            w.u32s("accel_clipping", [0; 3]);
            w.u32s("gyro_clipping", [0; 3]);
            w.u32("accel_error_count", 0);
            w.u32("gyro_error_count", 0);
            w.f32("accel_rate_hz", m.rate_hz);
            w.f32("gyro_rate_hz", m.rate_hz);
            w.f32("accel_raw_rate_hz", m.rate_hz);
            w.f32("gyro_raw_rate_hz", m.rate_hz);
            w.f32("accel_vibration_metric", m.accel_vibration);
            w.f32("gyro_vibration_metric", m.gyro_vibration);
            w.f32("delta_angle_coning_metric", 0.0);
            w.f32s("mean_accel", m.mean_accel);
            w.f32s("mean_gyro", m.mean_gyro);
            w.f32s("var_accel", m.var_accel);
            w.f32s("var_gyro", m.var_gyro);
            w.f32("temperature_accel", f64::NAN);
            w.f32("temperature_gyro", f64::NAN);
        },
        truth_only: false,
        rate: Rate::Status,
    },
    Topic {
        name: "failsafe_flags",
        write: |w, c| {
            let s = &c.r.measured;
            w.u64("timestamp", c.ts);
            for f in [
                "mode_req_angular_velocity",
                "mode_req_attitude",
                "mode_req_local_alt",
                "mode_req_local_position",
                "mode_req_local_position_relaxed",
                "mode_req_global_position",
                "mode_req_mission",
                "mode_req_offboard_signal",
                "mode_req_home_position",
                "mode_req_wind_and_flight_time_compliance",
                "mode_req_prevent_arming",
                "mode_req_manual_control",
                "mode_req_other",
            ] {
                w.u32(f, 0);
            }
            let xy = fin(s.pos[0]) && fin(s.pos[1]);
            w.bool("angular_velocity_invalid", !s.rates.iter().all(|v| fin(*v)));
            w.bool(
                "attitude_invalid",
                !(fin(s.roll) && fin(s.pitch) && fin(s.yaw)),
            );
            w.bool("local_altitude_invalid", !fin(s.pos[2]));
            w.bool("local_position_invalid", !xy);
            w.bool("local_position_invalid_relaxed", !xy);
            w.bool("local_velocity_invalid", !(fin(s.vel[0]) && fin(s.vel[1])));
            w.bool("global_position_invalid", !xy);
            w.bool("auto_mission_missing", c.meta.mission.is_none());
            w.bool("offboard_control_signal_lost", false);
            w.bool("home_position_invalid", false);
            // no RC on the bench: the mission flies without one
            w.bool("manual_control_signal_lost", false);
            w.bool("gcs_connection_lost", false);
            w.u8("battery_warning", 0);
            w.bool("battery_low_remaining_time", false);
            w.bool("battery_unhealthy", false);
            w.bool("geofence_breached", false);
            w.bool("mission_failure", false);
            w.bool("vtol_fixed_wing_system_failure", false);
            w.bool("wind_limit_exceeded", false);
            w.bool("flight_time_limit_exceeded", false);
            w.bool("local_position_accuracy_low", false);
            w.bool("navigator_failure", false);
            // attitude limits exceeded: not monitored by this autopilot
            w.bool("fd_critical_failure", false);
            w.bool("fd_esc_arming_failure", false);
            w.bool("fd_imbalanced_prop", false);
            w.bool("fd_motor_failure", false);
        },
        truth_only: false,
        rate: Rate::Status,
    },
    Topic {
        name: "position_setpoint_triplet",
        write: |w, c| {
            let leg = c.r.telemetry.leg as usize;
            w.u64("timestamp", c.ts);
            position_setpoint(w, c, leg.checked_sub(1));
            position_setpoint(w, c, Some(leg));
            position_setpoint(w, c, Some(leg + 1));
        },
        truth_only: false,
        rate: Rate::Status,
    },
    Topic {
        name: "cpuload",
        write: |w, c| {
            w.u64("timestamp", c.ts);
            w.f32("load", c.cpu.0);
            w.f32("ram_usage", c.cpu.1);
        },
        truth_only: false,
        rate: Rate::Status,
    },
    Topic {
        name: "vehicle_attitude_groundtruth",
        write: |w, c| attitude(w, c, c.r.truth.as_ref().unwrap_or(&StateView::UNKNOWN)),
        truth_only: true,
        rate: Rate::Sample,
    },
    Topic {
        name: "vehicle_local_position_groundtruth",
        write: |w, c| local_position(w, c, c.r.truth.as_ref().unwrap_or(&StateView::UNKNOWN)),
        truth_only: true,
        rate: Rate::Sample,
    },
];

/// PX4's `BAT1_*` and `BAT_*_THR` parameters of the battery estimate.
fn battery_params(b: &crate::node::battery_monitor::BatteryConfig) -> [Param; 8] {
    let f = |name, v: f64| Param {
        name,
        value: ParamValue::Float(v as f32),
    };
    [
        Param {
            name: "BAT1_N_CELLS",
            value: ParamValue::Int(i32::from(b.cells)),
        },
        f("BAT1_CAPACITY", b.capacity_mah),
        f("BAT1_R_INTERNAL", b.r_internal),
        f("BAT1_V_EMPTY", b.v_empty),
        f("BAT1_V_CHARGED", b.v_charged),
        f("BAT_LOW_THR", b.thresholds[0]),
        f("BAT_CRIT_THR", b.thresholds[1]),
        f("BAT_EMERGEN_THR", b.thresholds[2]),
    ]
}

/// The measured-position topics (written once the position is known).
fn is_position(name: &str) -> bool {
    matches!(
        name,
        "vehicle_local_position" | "vehicle_global_position" | "vehicle_gps_position"
    )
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
    /// Each of `names`' index in [`PX4_TOPICS`] (`None` for this project's), looked up
    /// once rather than per topic and step.
    px4: Vec<Option<usize>>,
    /// `battery_status`' msg_id, and the battery sample last written (its
    /// arrival time): one row per sample of the power module.
    battery_id: Option<usize>,
    battery_written: f64,
    prev: Option<(
        f64,
        [f64; 3],
        RecordStatus,
        Mode,
        controller::FlightPhase,
        u8,
    )>,
    tracker: EventTracker,
    last_status_us: Option<u64>,
    notes_done: bool,
    /// The current navigation state and when it began (µs).
    nav: Option<(u8, u64)>,
    imu: ImuAccumulator,
    imu_summary: ImuSummary,
    cpu: CpuMeter,
    /// The previous step's time (s) and rates, for the angular
    /// acceleration at the rate it is written.
    prev_rates: Option<(f64, [f64; 3])>,
    /// The first position fix (µs).
    first_fix_us: Option<u64>,
}

impl UlogWriter {
    /// A writer for the flight `meta` describes.
    pub fn new(meta: UlogMeta) -> Self {
        let derived = Derived {
            proj: MapProjection::new(meta.home.lat, meta.home.lon),
            home: meta.home,
            surface_max: crate::sim::metrics::MetricAccumulator::limits_of(&meta.params),
            mission: meta.mission,
            tecs_alt_tc: meta.params.tecs.alt_tc,
            throttle_trim: meta.params.tecs.thr_cruise,
            battery: meta.battery,
        };
        let names = topic_names(meta.has_truth);
        let battery_id = names.iter().position(|n| *n == "battery_status");
        let px4 = names
            .iter()
            .map(|n| PX4_TOPICS.iter().position(|t| t.name == *n))
            .collect();
        Self {
            meta,
            derived,
            names,
            battery_id,
            battery_written: f64::NEG_INFINITY,
            px4,
            prev: None,
            tracker: EventTracker::default(),
            last_status_us: None,
            notes_done: false,
            nav: None,
            imu: ImuAccumulator::default(),
            imu_summary: ImuSummary::default(),
            cpu: CpuMeter::new(),
            prev_rates: None,
            first_fix_us: None,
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
        // PX4's data format 2: vehicle_gps_position's fields in degrees and
        // metres (latitude_deg, altitude_msl_m); Flight Review reads the
        // pre-2023 names without it.
        info(&mut out, "ver_data_format", "uint32_t", &2u32.to_le_bytes());
        // ver_sw is the firmware's git commit (40 hex digits), as PX4 writes it
        info_str(&mut out, "ver_sw", env!("HIL_GIT_COMMIT"));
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
        // What PX4 says of the vehicle: a fixed wing (MAV_TYPE 1), the
        // generic standard plane airframe (SYS_AUTOSTART 2100), on HIL.
        for (name, v) in [("MAV_TYPE", 1), ("SYS_AUTOSTART", 2100), ("SYS_HITL", 1)] {
            param(
                &mut out,
                &Param {
                    name,
                    value: ParamValue::Int(v),
                },
            );
        }
        if let Some(b) = &self.meta.battery {
            for p in battery_params(b) {
                param(&mut out, &p);
            }
        }
        let dummy = FlightRecord {
            t: 0.0,
            telemetry: Telemetry::default(),
            measured: StateView::UNKNOWN,
            truth: None,
            path_error: f64::NAN,
            status: RecordStatus::default(),
            power: Default::default(),
        };
        let ctx = Ctx {
            r: &dummy,
            ts: 0,
            meta: &self.derived,
            rate_derivative: [0.0; 3],
            nav_since: 0,
            utc_us: 0,
            imu: ImuSummary::default(),
            cpu: (0.0, 0.0),
            ref_ts: 0,
            imu_dt_us: 0,
        };
        for (name, write) in NESTED_FORMATS {
            let mut f = FormatSink(format!("{name}:"));
            write(&mut Row(&mut f), &ctx);
            msg(&mut out, b'F', f.0.as_bytes());
        }
        for name in &self.names {
            let mut f = FormatSink(format!("{name}:"));
            if let Some(n) = nested_format(name) {
                f.0 = n.to_string();
            } else if let Some(t) = PX4_TOPICS.iter().find(|t| t.name == *name) {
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

    /// Appends one record's data messages, every topic at this record's
    /// time (a recorded flight, one call per sample), and the logged
    /// messages of what changed since the previous record.
    pub fn append(&mut self, out: &mut Vec<u8>, s: &FlightRecord) {
        self.step(out, s, true);
    }

    /// One control step of a flight streamed at the control rate: the
    /// control-rate topics ([`Rate::Control`]) every step, the others only
    /// when `sample` is set (the record rate), the status topics at 1 Hz
    /// and on change.
    pub fn step(&mut self, out: &mut Vec<u8>, s: &FlightRecord, sample: bool) {
        let ts = (s.t * 1e6).round().max(0.0) as u64;
        self.imu.add(s.measured.accel, s.measured.rates);
        if self.first_fix_us.is_none() && fin(s.measured.pos[0]) && fin(s.measured.pos[1]) {
            self.first_fix_us = Some(ts);
        }
        if !sample {
            let ctx = self.context(s, ts, self.cpu.value);
            self.write_topics(out, &ctx, |r| r == Rate::Control, false);
            self.prev_rates = Some((s.t, ctx.rates()));
            return;
        }
        self.events(out, ts, s);
        let status_changed = self.prev.is_none_or(|p| {
            p.2 != s.status
                || p.3 != s.telemetry.mode
                || p.4 != s.telemetry.phase
                || p.5 != s.telemetry.leg
        });
        let status_due = status_changed
            || self
                .last_status_us
                .is_none_or(|t| ts.saturating_sub(t) >= 1_000_000);
        let nav = nav_state_of(&s.telemetry);
        if self.nav.is_none_or(|(n, _)| n != nav) {
            self.nav = Some((nav, ts));
        }
        if status_due {
            self.imu_summary = self.imu.take(ts);
        }
        let cpu = if status_due {
            self.cpu.read()
        } else {
            self.cpu.value
        };
        let battery_due = s.power.connected && s.power.sample_t > self.battery_written;
        if battery_due {
            self.battery_written = s.power.sample_t;
        }
        let ctx = self.context(s, ts, cpu);
        self.write_topics(out, &ctx, |r| r != Rate::Status || status_due, battery_due);
        if status_due {
            self.last_status_us = Some(ts);
        }
        let r = &s.telemetry.rates;
        self.prev_rates = Some((s.t, [r.p, r.q, r.r]));
        self.prev = Some((
            s.t,
            [r.p, r.q, r.r],
            s.status,
            s.telemetry.mode,
            s.telemetry.phase,
            s.telemetry.leg,
        ));
    }

    /// What the topic writers see of record `s` at `ts` (µs).
    fn context<'a>(&'a self, s: &'a FlightRecord, ts: u64, cpu: (f64, f64)) -> Ctx<'a> {
        let r = &s.telemetry.rates;
        let rates = [r.p, r.q, r.r];
        let (rate_derivative, imu_dt_us) = match self.prev_rates {
            Some((t0, r0)) if s.t > t0 => {
                let dt = s.t - t0;
                (
                    [0, 1, 2].map(|i| (rates[i] - r0[i]) / dt),
                    (dt * 1e6).round() as u32,
                )
            }
            _ => ([0.0; 3], 0),
        };
        Ctx {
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
            imu: self.imu_summary,
            cpu,
            ref_ts: self.first_fix_us.unwrap_or(ts),
            imu_dt_us,
        }
    }

    /// The data messages of the topics whose rate `due` accepts; the
    /// position topics only once the position is known (no NaN rows
    /// before the first fix).
    fn write_topics(
        &self,
        out: &mut Vec<u8>,
        ctx: &Ctx,
        due: impl Fn(Rate) -> bool,
        battery_due: bool,
    ) {
        let s = ctx.r;
        let positioned = fin(s.measured.pos[0]) && fin(s.measured.pos[1]);
        for (id, name) in self.names.iter().enumerate() {
            let mut p = Vec::with_capacity(256);
            p.extend_from_slice(&(id as u16).to_le_bytes());
            if let Some(t) = self.px4[id].map(|i| &PX4_TOPICS[i]) {
                if !due(t.rate)
                    || (!positioned && is_position(name))
                    || (Some(id) == self.battery_id && !battery_due)
                {
                    continue;
                }
                (t.write)(&mut Row(&mut DataSink(&mut p)), ctx);
            } else {
                if !due(Rate::Sample) {
                    continue;
                }
                p.extend_from_slice(&ctx.ts.to_le_bytes());
                for (_, f) in fields::ulog_fields(name) {
                    p.extend_from_slice(&((f.get)(s) as f32).to_le_bytes());
                }
            }
            msg(out, b'D', &p);
        }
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
/// A format message: its name and flat fields (type, name); a field whose
/// type is a format defined before (a nested message, as PX4's
/// `position_setpoint` in `position_setpoint_triplet`) is expanded into
/// that format's fields under `name.` (or `name[k].`).
fn parse_format(
    p: &[u8],
    known: &BTreeMap<String, Vec<(String, String)>>,
) -> Result<(String, Vec<(String, String)>), String> {
    let s = std::str::from_utf8(p).map_err(|e| e.to_string())?;
    let (name, rest) = s.split_once(':').ok_or("format without ':'")?;
    let mut fields = Vec::new();
    for fd in rest.split(';').filter(|x| !x.is_empty()) {
        let (t, n) = fd
            .split_once(' ')
            .ok_or_else(|| format!("bad field `{fd}`"))?;
        let (base, count) = split_array(t)?;
        if let Some(nested) = known.get(base) {
            for k in 0..count {
                let prefix = if t.contains('[') {
                    format!("{n}[{k}].")
                } else {
                    format!("{n}.")
                };
                for (ft, fname) in nested {
                    fields.push((ft.clone(), format!("{prefix}{fname}")));
                }
            }
            continue;
        }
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
                let (name, fields) = parse_format(p, &f.formats)?;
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
            power: crate::node::battery_monitor::PowerView {
                connected: true,
                voltage_v: 48.0,
                sample_t: 1.0,
                ..Default::default()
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
