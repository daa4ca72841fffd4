//! The airframe profile: one TOML file that names everything the gateway
//! and the plant need to know about an airframe: the protocol, the DBC and
//! bus-map files (loaded at run time), each surface's calibration, the
//! ESC, the arming policy, the sensors, home and the mission. Paths are
//! relative to the profile file. Validated at start-up: every error names
//! the file and the field.
//!
//! `profiles/bench.toml` is the bench (the embedded default, today's
//! behaviour); `profiles/example-airframe/` is an example of a real
//! airframe with its own servo DBC.

pub mod calibration;
pub mod dronecan;
pub mod hardware;
pub mod mission_file;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use controller::{GeoPoint, Leg, Mission};
use dbc::busmap::RouteSpec;
use dbc::{BusMap, Channel, Database, Surface};
use serde::{Deserialize, Serialize};

use crate::error::GatewayError;
use calibration::{Calibration, SurfaceCalibration, SurfaceSpec};
use mission_file::MissionFile;

/// The bench profile, `profiles/bench.toml`, embedded.
pub const BENCH_PROFILE: &str = include_str!("../../../profiles/bench.toml");

/// A profile or mission file that cannot be used: which file, which field
/// (empty when the file as a whole is wrong) and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {}{message}", if field.is_empty() { String::new() } else { format!("{field}: ") })]
pub struct ProfileError {
    /// The file.
    pub file: String,
    /// The field, e.g. `surfaces.elevator.max_deg`.
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

impl ProfileError {
    /// An error of `field` in `file`.
    pub fn new(file: &str, field: &str, message: String) -> Self {
        Self {
            file: file.into(),
            field: field.into(),
            message,
        }
    }
}

/// The bus protocol of an airframe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// Frames described by a DBC file and a bus map.
    Dbc,
    /// DroneCAN (UAVCAN v0): node and actuator IDs in `[dronecan]`.
    Dronecan,
}

/// When the gateway may move the surfaces and spin the motor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmingPolicy {
    /// As soon as every servo's feedback is live (the bench and tests).
    Auto,
    /// Every servo's feedback live **and** an arm request: `arm` on
    /// standard input or the safety switch.
    Explicit,
}

/// A safety switch on the bus: arming is requested while the signal holds
/// `armed_value`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetySwitchSpec {
    /// DBC message name.
    pub message: String,
    /// DBC signal name.
    pub signal: String,
    /// The value that means "arm" (default 1).
    #[serde(default = "one")]
    pub armed_value: f64,
}

fn one() -> f64 {
    1.0
}

/// `[arming]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmingSpec {
    /// The policy.
    pub policy: ArmingPolicy,
    /// The safety switch, if the airframe has one on the bus.
    #[serde(default)]
    pub safety_switch: Option<SafetySwitchSpec>,
}

/// `[esc]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EscSpec {
    /// Highest throttle the gateway commands (0..1].
    #[serde(default = "one")]
    pub max_throttle: f64,
}

impl Default for EscSpec {
    fn default() -> Self {
        Self { max_throttle: 1.0 }
    }
}

/// `[sensors]`: the sensors' sources are the bus map's channels; this is
/// what the map cannot say.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsSpec {
    /// Latency of the GNSS fixes (s), compensated by the estimator.
    #[serde(default = "gnss_delay")]
    pub gnss_delay_s: f64,
}

fn gnss_delay() -> f64 {
    0.1
}

impl Default for SensorsSpec {
    fn default() -> Self {
        Self {
            gnss_delay_s: gnss_delay(),
        }
    }
}

/// The profile file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileFile {
    /// Name of the airframe.
    pub name: String,
    /// One line about it.
    #[serde(default)]
    pub description: String,
    /// An example to copy, not an airframe to fly.
    #[serde(default)]
    pub example: bool,
    /// The bus protocol.
    pub protocol: Protocol,
    /// The DBC file (protocol `dbc`).
    #[serde(default)]
    pub dbc: Option<PathBuf>,
    /// The bus-map file (protocol `dbc`).
    #[serde(default)]
    pub busmap: Option<PathBuf>,
    /// `[dronecan]` (protocol `dronecan`).
    #[serde(default)]
    pub dronecan: Option<dronecan::DroneCanSpec>,
    /// The mission file.
    pub mission: PathBuf,
    /// Home, if not the mission file's.
    #[serde(default)]
    pub home: Option<GeoPoint>,
    /// `[arming]`.
    pub arming: ArmingSpec,
    /// `[esc]`.
    #[serde(default)]
    pub esc: EscSpec,
    /// `[sensors]`.
    #[serde(default)]
    pub sensors: SensorsSpec,
    /// `[battery]`: the flight battery. The plant emulates this pack and
    /// the gateway estimates its charge from it (PX4's `BAT1_*`); the
    /// default is the bench's 12-cell 16 Ah pack.
    #[serde(default)]
    pub battery: plant_sim::battery::BatteryParams,
    /// `[hil]`: the devices that are real hardware on a HIL bench.
    #[serde(default)]
    pub hil: hardware::HilSpec,
    /// `[surfaces.NAME]`, one per surface.
    pub surfaces: BTreeMap<String, SurfaceSpec>,
}

/// A loaded and validated profile.
#[derive(Debug, Clone)]
pub struct Profile {
    /// The profile file (as given, or `profiles/bench.toml (built in)`).
    pub file: String,
    /// What the file says, paths as written.
    pub spec: ProfileFile,
    /// What is on the wire.
    pub bus: Bus,
    /// The mission file as resolved.
    pub mission_file: String,
    /// Each surface's calibration, in bus order.
    pub calibration: Calibration,
    /// The safety switch's "arm" value, if there is a switch.
    pub safety_switch: Option<f64>,
    /// Home.
    pub home: GeoPoint,
    /// The mission, local about home.
    pub mission: Mission,
    /// The devices that are hardware (`[hil] hardware`, or `--hardware`).
    pub hardware: hardware::Hardware,
}

/// The DBC side of a profile.
#[derive(Debug, Clone)]
pub struct DbcBus {
    /// The DBC file as resolved.
    pub dbc_file: String,
    /// The bus-map file as resolved.
    pub busmap_file: String,
    /// The compiled DBC.
    pub db: Database,
    /// The bus map, the safety switch's route added.
    pub map: BusMap,
}

/// What is on the wire: DBC frames or DroneCAN transfers.
#[derive(Debug, Clone)]
pub enum Bus {
    /// Frames of a DBC, through a bus map.
    Dbc(DbcBus),
    /// DroneCAN nodes.
    DroneCan(dronecan::DroneCanSetup),
}

/// The largest profile, DBC, bus-map or mission file read (bytes).
pub const MAX_FILE: u64 = 16 << 20;

/// Reads a text file of at most [`MAX_FILE`] bytes that is a regular file
/// (not a FIFO, a device or a directory, which could block or never end).
pub fn read_text(path: &Path, what: &'static str) -> Result<String, GatewayError> {
    let meta = std::fs::metadata(path).map_err(|e| GatewayError::io(path, what, e))?;
    if !meta.is_file() {
        return Err(GatewayError::io(
            path,
            "not a regular file (a directory, FIFO or device)",
            std::io::ErrorKind::InvalidInput.into(),
        ));
    }
    if meta.len() > MAX_FILE {
        return Err(GatewayError::io(
            path,
            "larger than 16 MiB: not a profile, DBC, bus map or mission",
            std::io::ErrorKind::InvalidData.into(),
        ));
    }
    std::fs::read_to_string(path).map_err(|e| GatewayError::io(path, what, e))
}

/// Where a profile's files come from: the disk, or the embedded bench.
type Reader<'a> = &'a dyn Fn(&Path) -> Result<String, GatewayError>;

impl Profile {
    /// Loads and validates the profile at `path`.
    pub fn load(path: &Path) -> Result<Self, GatewayError> {
        let text = read_text(path, "cannot read the profile")?;
        let base = path.parent().unwrap_or(Path::new(""));
        let read = |p: &Path| read_text(p, "cannot read this file the profile names");
        Self::from_text(&text, &path.display().to_string(), base, &read)
    }

    /// The bench profile (`profiles/bench.toml` and its files, embedded).
    pub fn bench() -> Result<Self, GatewayError> {
        Self::from_text(
            BENCH_PROFILE,
            "profiles/bench.toml (built in)",
            Path::new("profiles"),
            &Self::bench_file,
        )
    }

    /// A file of the built-in bench profile, by its resolved path.
    fn bench_file(p: &Path) -> Result<String, GatewayError> {
        let text = match p.to_str() {
            Some("profiles/../dbc/hil.dbc") => dbc::BENCH_DBC,
            Some("profiles/../dbc/busmap.toml") => dbc::busmap::BENCH_BUSMAP,
            Some("profiles/../missions/paper.toml") => mission_file::PAPER_MISSION,
            _ => {
                return Err(GatewayError::io(
                    p,
                    "not a file of the built-in bench profile",
                    std::io::ErrorKind::NotFound.into(),
                ));
            }
        };
        Ok(text.to_string())
    }

    /// The profile at `path`, or the bench's without one.
    pub fn load_or_bench(path: Option<&Path>) -> Result<Self, GatewayError> {
        match path {
            Some(p) => Self::load(p),
            None => Self::bench(),
        }
    }

    fn from_text(text: &str, file: &str, base: &Path, read: Reader) -> Result<Self, GatewayError> {
        let err = |field: &str, m: String| GatewayError::Profile(ProfileError::new(file, field, m));
        let spec: ProfileFile = toml::from_str(text).map_err(|e| err("", e.to_string()))?;
        let resolve = |p: &Path| base.join(p);
        let mission_path = resolve(&spec.mission);
        let (bus, calibration, safety_switch) = match spec.protocol {
            Protocol::Dbc => Self::dbc_bus(&spec, file, base, read)?,
            Protocol::Dronecan => {
                for (field, set) in [
                    ("dbc", spec.dbc.is_some()),
                    ("busmap", spec.busmap.is_some()),
                ] {
                    if set {
                        return Err(err(
                            field,
                            "a DroneCAN profile names no DBC or bus map (its types are DroneCAN's)"
                                .into(),
                        ));
                    }
                }
                let Some(dc) = &spec.dronecan else {
                    return Err(err("dronecan", "protocol `dronecan` needs a `[dronecan]` table: the gateway's node ID, each servo's node and actuator IDs, the ESC's and the sensor node's".into()));
                };
                let setup = dronecan::DroneCanSetup::from_spec(dc).map_err(|(f, m)| err(&f, m))?;
                let load = setup.bus_load(setup.bitrate);
                if load > 1.0 {
                    return Err(err(
                        "dronecan.rates",
                        format!(
                            "these rates need {:.0} % of a {} kbit/s bus: lower them or raise `dronecan.bitrate` (`hil profile check` prints the load)",
                            load * 100.0,
                            setup.bitrate / 1000
                        ),
                    ));
                }
                if spec.arming.safety_switch.is_some() {
                    return Err(err("arming.safety_switch", "a safety switch is a DBC signal; over DroneCAN arm with `arm` on standard input".into()));
                }
                let calibration = calibration_of(&spec, None, file)?;
                (Bus::DroneCan(setup), calibration, None)
            }
        };
        if !(spec.esc.max_throttle > 0.0 && spec.esc.max_throttle <= 1.0) {
            return Err(err(
                "esc.max_throttle",
                format!("must be within (0, 1], got {}", spec.esc.max_throttle),
            ));
        }
        check_battery(&spec, file)?;
        if !(0.0..=1.0).contains(&spec.sensors.gnss_delay_s) {
            return Err(err(
                "sensors.gnss_delay_s",
                format!("must be within 0..1 s, got {}", spec.sensors.gnss_delay_s),
            ));
        }
        if let Some(h) = spec.home
            && !h.is_valid()
        {
            return Err(err(
                "home",
                format!(
                    "lat {} / lon {} / alt_amsl {} is not a position (lat within ±90°, lon within ±180°)",
                    h.lat, h.lon, h.alt_amsl
                ),
            ));
        }
        let mission_label = mission_path.display().to_string();
        let mf = MissionFile::parse(&read(&mission_path)?, &mission_label)?;
        let home = spec.home.unwrap_or(mf.home);
        let resolved = mf.resolve(&mission_label, home)?;
        if let Bus::Dbc(d) = &bus {
            check_ranges(
                &d.db,
                &d.map,
                &calibration,
                &resolved,
                spec.esc.max_throttle,
                file,
            )?;
        }
        let hw = check_hil(&spec, file)?;
        let p = Self {
            file: file.to_string(),
            bus,
            mission_file: mission_label,
            spec,
            calibration,
            safety_switch,
            home,
            mission: resolved.mission,
            hardware: hardware::Hardware::NONE,
        };
        p.with_hardware(hw)
    }

    /// The profile with `hw` as its hardware devices (`--hardware`
    /// overrides `[hil] hardware`). A HIL session needs explicit arming
    /// (the real servos must not move before the user says so) and, on a
    /// DBC bus, the status signals that carry the simulated motor's
    /// throttle.
    pub fn with_hardware(mut self, hw: hardware::Hardware) -> Result<Self, GatewayError> {
        let err =
            |field: &str, m: String| GatewayError::Profile(ProfileError::new(&self.file, field, m));
        if hw.any() {
            if !self.explicit_arming() {
                return Err(err(
                    "arming.policy",
                    format!(
                        "hardware in the loop ({}) needs `policy = \"explicit\"`: real servos must not move until the user arms",
                        hw.describe()
                    ),
                ));
            }
            match &self.bus {
                Bus::DroneCan(_) => {}
                Bus::Dbc(d) => {
                    // the simulated motor's throttle and arming, the plant's
                    // HIL flag and silent servos travel in the status frames
                    if let Some((m, sig)) = crate::bus::frames::hil::ALL
                        .into_iter()
                        .find(|s| crate::bus::frames::hil::layout(&d.db, *s).is_none())
                    {
                        return Err(err(
                            "dbc",
                            format!(
                                "hardware in the loop needs {m}.{sig} in the DBC (bench DBC 2.1 has it; {} does not)",
                                d.dbc_file
                            ),
                        ));
                    }
                }
            }
        }
        // the simulated motor's throttle travels in an ArrayCommand entry
        // of its own (DroneCanSetup::hil)
        if let Bus::DroneCan(s) = &mut self.bus {
            s.hil = hw.any();
        }
        self.hardware = hw;
        Ok(self)
    }

    /// The DBC, bus map, calibration and safety switch of a DBC profile.
    fn dbc_bus(
        spec: &ProfileFile,
        file: &str,
        base: &Path,
        read: Reader,
    ) -> Result<(Bus, Calibration, Option<f64>), GatewayError> {
        let err = |field: &str, m: String| GatewayError::Profile(ProfileError::new(file, field, m));
        if spec.dronecan.is_some() {
            return Err(err(
                "dronecan",
                "a `[dronecan]` table needs `protocol = \"dronecan\"`".into(),
            ));
        }
        let (Some(dbc_rel), Some(busmap_rel)) = (&spec.dbc, &spec.busmap) else {
            return Err(err(
                if spec.dbc.is_none() { "dbc" } else { "busmap" },
                "protocol `dbc` needs both `dbc` (the DBC file) and `busmap` (the bus map)".into(),
            ));
        };
        let (dbc_path, busmap_path) = (base.join(dbc_rel), base.join(busmap_rel));
        let db = Database::from_str_named(&read(&dbc_path)?, &dbc_path.display().to_string())?;
        let mut map = BusMap::from_str_named(
            &read(&busmap_path)?,
            &busmap_path.display().to_string(),
            &db,
        )?;
        check_bus(&db, &map, file)?;
        let calibration = calibration_of(spec, Some((&db, &map)), file)?;
        let safety_switch = match &spec.arming.safety_switch {
            None => None,
            Some(_) if spec.arming.policy == ArmingPolicy::Auto => {
                return Err(err(
                    "arming.safety_switch",
                    "a safety switch needs `policy = \"explicit\"` (automatic arming would not wait for it)".into(),
                ));
            }
            Some(sw) => {
                add_safety_switch(sw, &db, &mut map).map_err(|m| err("arming.safety_switch", m))?;
                Some(sw.armed_value)
            }
        };
        let bus = Bus::Dbc(DbcBus {
            dbc_file: dbc_path.display().to_string(),
            busmap_file: busmap_path.display().to_string(),
            db,
            map,
        });
        Ok((bus, calibration, safety_switch))
    }

    /// The DBC side, for the commands that speak only DBC frames.
    pub fn dbc(&self) -> Result<&DbcBus, GatewayError> {
        match &self.bus {
            Bus::Dbc(d) => Ok(d),
            Bus::DroneCan(_) => Err(GatewayError::Profile(ProfileError::new(
                &self.file,
                "protocol",
                "this command speaks DBC frames only; the profile is DroneCAN".into(),
            ))),
        }
    }

    /// The DroneCAN setup, if the profile is DroneCAN.
    pub fn dronecan(&self) -> Option<&dronecan::DroneCanSetup> {
        match &self.bus {
            Bus::DroneCan(d) => Some(d),
            Bus::Dbc(_) => None,
        }
    }

    /// Whether arming waits for an explicit request.
    pub fn explicit_arming(&self) -> bool {
        self.spec.arming.policy == ArmingPolicy::Explicit
    }

    /// Latency of the GNSS fixes (s).
    pub fn gnss_delay(&self) -> f64 {
        self.spec.sensors.gnss_delay_s
    }

    /// The profile with another mission file (`--mission`), home kept
    /// unless the profile leaves it to the mission.
    pub fn with_mission_file(mut self, path: &Path) -> Result<Self, GatewayError> {
        let text = read_text(path, "cannot read the mission")?;
        let label = path.display().to_string();
        let mf = MissionFile::parse(&text, &label)?;
        self.home = self.spec.home.unwrap_or(mf.home);
        self.mission = mf.resolve(&label, self.home)?.mission;
        self.mission_file = label;
        Ok(self)
    }

    /// The profile with every loiter shortened or lengthened to `seconds`
    /// on the circle (bench tests).
    pub fn with_loiter_seconds(mut self, seconds: f64) -> Result<Self, GatewayError> {
        let legs: Vec<Leg> = (0..self.mission.len())
            .filter_map(|i| self.mission.leg(i))
            .map(|l| match l {
                Leg::Loiter {
                    center,
                    radius,
                    direction,
                    altitude,
                    ..
                } => Leg::Loiter {
                    center,
                    radius,
                    direction,
                    duration: seconds,
                    altitude,
                },
                other => other,
            })
            .collect();
        self.mission = Mission::new(self.mission.home, self.mission.cruise_airspeed, &legs)?;
        Ok(self)
    }

    /// The bus lines of [`Profile::describe`]: DBC and bus map, or the
    /// DroneCAN nodes.
    fn describe_bus(&self) -> String {
        use std::fmt::Write;
        let mut o = String::new();
        match &self.bus {
            Bus::Dbc(d) => {
                let _ = writeln!(
                    o,
                    "dbc       {} ({} messages, version {:?})",
                    d.dbc_file,
                    d.db.messages.len(),
                    d.db.version
                );
                let _ = writeln!(o, "bus map   {}", d.busmap_file);
            }
            Bus::DroneCan(d) => {
                let _ = writeln!(
                    o,
                    "dronecan  gateway node {}, {} kbit/s",
                    d.node_id,
                    d.bitrate / 1000
                );
                for s in Surface::ALL {
                    let sv = d.servos[s.index()];
                    let _ = writeln!(
                        o,
                        "          {:<14} node {:>3}, actuator {:>3}",
                        s.name(),
                        sv.node_id,
                        sv.actuator_id
                    );
                }
                let _ = writeln!(
                    o,
                    "          esc            node {:>3}, index {:>3}",
                    d.esc.node_id, d.esc.index
                );
                let sn = d.sensors;
                let _ = writeln!(o, "          ahrs           node {:>3}", sn.node_id);
                let _ = writeln!(o, "          gnss           node {:>3}", sn.gnss());
                let _ = writeln!(o, "          air data       node {:>3}", sn.air_data());
            }
        }
        o
    }

    /// The `[hil]` line of [`Profile::describe`], on a HIL bench.
    fn describe_hil(&self) -> Option<String> {
        self.hardware.any().then(|| {
            // in any HIL session the real ESC is held
            format!(
                "hil       hardware in the loop: {}; the real ESC held at {:.0} % throttle (esc_bench_throttle){}",
                self.hardware.describe(),
                self.spec.hil.esc_bench_throttle * 100.0,
                match &self.bus {
                    Bus::DroneCan(d) => format!(
                        "; the simulated throttle in ArrayCommand entry {} (sim_throttle_actuator_id)",
                        d.sim_throttle_actuator_id
                    ),
                    Bus::Dbc(_) => "; the simulated throttle in GW_SETPOINTS.GWS_Throttle".into(),
                }
            )
        })
    }

    /// The `[battery]` line of [`Profile::describe`].
    fn describe_battery(&self) -> String {
        let b = &self.spec.battery;
        format!(
            "battery   {}S {:.0} mAh, {:.1} mΩ per cell, {:.0} % charged at power-up, avionics {:.1} A{}",
            b.cells,
            b.capacity_mah,
            b.r_internal * 1000.0,
            b.initial_soc * 100.0,
            b.avionics_current,
            match &self.bus {
                Bus::Dbc(d) if d.map.route(Channel::BatteryVoltage).is_none() =>
                    " (the bus map routes no battery.voltage: no battery_status)",
                Bus::Dbc(_) => "",
                Bus::DroneCan(_) =>
                    " (voltage and current from the ESC's status: the servos and avionics go uncounted)",
            }
        )
    }

    /// What `hil profile check` prints: the resolved profile.
    pub fn describe(&self) -> String {
        use std::fmt::Write;
        let s = &self.spec;
        let mut o = String::new();
        let _ = writeln!(o, "profile   {} ({})", s.name, self.file);
        if s.example {
            let _ = writeln!(
                o,
                "          EXAMPLE: a template to copy and adapt, not a calibrated airframe"
            );
        }
        if !s.description.is_empty() {
            let _ = writeln!(o, "          {}", s.description);
        }
        let _ = writeln!(
            o,
            "protocol  {}",
            format!("{:?}", s.protocol).to_lowercase()
        );
        o.push_str(&self.describe_bus());
        let _ = writeln!(
            o,
            "arming    {}{}",
            format!("{:?}", s.arming.policy).to_lowercase(),
            match &s.arming.safety_switch {
                Some(sw) => format!(
                    ", safety switch {}.{} = {}",
                    sw.message, sw.signal, sw.armed_value
                ),
                None if self.explicit_arming() => ", `arm` on standard input".into(),
                None => String::new(),
            }
        );
        let _ = writeln!(
            o,
            "esc       max throttle {:.0} %",
            s.esc.max_throttle * 100.0
        );
        let _ = writeln!(o, "sensors   GNSS delay {:.3} s", s.sensors.gnss_delay_s);
        let _ = writeln!(o, "{}", self.describe_battery());
        if let Some(l) = self.describe_hil() {
            let _ = writeln!(o, "{l}");
        }
        let _ = writeln!(o, "mission   {}", self.mission_file);
        let resolved = mission_file::ResolvedMission {
            mission: self.mission,
            home: self.home,
        };
        for l in mission_file::describe(&resolved) {
            let _ = writeln!(o, "          {l}");
        }
        let _ = writeln!(
            o,
            "surfaces  {:<14} {:>4} {:>4} {:>6} {:>7} {:>7} {:>6} {:>5}  servo command ({})",
            "",
            "dir",
            "fb",
            "ratio",
            "trim°",
            "min°",
            "max°",
            "°/s",
            match self.bus {
                Bus::Dbc(_) => "DBC range",
                Bus::DroneCan(_) => "ArrayCommand position",
            }
        );
        for surface in Surface::ALL {
            let c = &self.calibration[surface.index()];
            let (lo, hi) = c.servo_range();
            let range = match &self.bus {
                Bus::Dbc(d) => command_range(&d.db, &d.map, surface)
                    .map(|(a, b, unit)| format!("{a} .. {b} {unit}"))
                    .unwrap_or_default(),
                Bus::DroneCan(_) => "float16 rad".into(),
            };
            let _ = writeln!(
                o,
                "          {:<14} {:>4} {:>4} {:>6.2} {:>7.2} {:>7.1} {:>6.1} {:>5.0}  {:.2}..{:.2}° ({range})",
                surface.name(),
                c.direction,
                c.feedback_direction,
                c.ratio,
                c.trim.to_degrees(),
                c.min.to_degrees(),
                c.max.to_degrees(),
                c.max_rate.to_degrees(),
                lo.to_degrees(),
                hi.to_degrees(),
            );
        }
        o
    }
}

/// The range a surface's command signal can carry (its bits, within its
/// declared range), in its own unit.
fn command_range(db: &Database, map: &BusMap, s: Surface) -> Option<(f64, f64, String)> {
    let r = map.route(s.command())?;
    let sig = &db.messages[r.message].signals[r.signal];
    let (lo, hi) = sig.physical_range();
    Some((lo, hi, sig.unit.clone()))
}

/// What the DBC and bus map must hold beyond what the bus map checks: the
/// ESC's arm signal, and a cycle time for every message the gateway
/// receives (its receive timeouts and the plant's transmit schedule come
/// from them).
fn check_bus(db: &Database, map: &BusMap, file: &str) -> Result<(), GatewayError> {
    let err = |field: &str, m: String| GatewayError::Profile(ProfileError::new(file, field, m));
    if map.route(Channel::CmdEscArm).is_none() {
        return Err(err(
            "busmap",
            "route `cmd.esc_arm`, the ESC's arm signal: the gateway arms the ESC with it, and the plant's catapult fires on it".into(),
        ));
    }
    let is_cmd = crate::bus::codec::is_command;
    for (c, r) in map.routes() {
        if let Some((other, _)) = map
            .routes()
            .find(|(o, q)| q.message == r.message && is_cmd(*o) != is_cmd(c))
        {
            let (cmd, meas) = if is_cmd(c) { (c, other) } else { (other, c) };
            return Err(err(
                "busmap",
                format!(
                    "message {} carries both a command (`{}`) and a measurement (`{}`): the gateway sends one and receives the other",
                    db.messages[r.message].name,
                    cmd.name(),
                    meas.name()
                ),
            ));
        }
        if is_cmd(c) || c == Channel::SafetySwitch {
            continue;
        }
        let m = &db.messages[r.message];
        if !m.cycle_ms.is_some_and(|ms| ms > 0.0) {
            return Err(err(
                "dbc",
                format!(
                    "message {} carries `{}` but has no GenMsgCycleTime (> 0): the gateway's receive timeout comes from it",
                    m.name,
                    c.name()
                ),
            ));
        }
    }
    Ok(())
}

/// The SI range a channel's signal can carry, if routed.
fn si_range(db: &Database, map: &BusMap, c: Channel) -> Option<(f64, f64)> {
    let r = map.route(c)?;
    let (lo, hi) = db.messages[r.message].signals[r.signal].physical_range();
    let (a, b) = (r.to_si(lo), r.to_si(hi));
    Some((a.min(b), a.max(b)))
}

/// The signals must carry what this airframe and mission will put on
/// them: altitudes and airspeeds the mission flies, the throttle the ESC
/// may get, and each servo's feedback over its limits. A narrower signal
/// saturates silently in flight.
fn check_ranges(
    db: &Database,
    map: &BusMap,
    cal: &Calibration,
    m: &mission_file::ResolvedMission,
    max_throttle: f64,
    file: &str,
) -> Result<(), GatewayError> {
    let err = |field: &str, msg: String| GatewayError::Profile(ProfileError::new(file, field, msg));
    let name = |c: Channel| {
        map.route(c).map_or(String::new(), |r| {
            let msg = &db.messages[r.message];
            format!("{}.{}", msg.name, msg.signals[r.signal].name)
        })
    };
    let top = (0..m.mission.len())
        .filter_map(|i| match m.mission.leg(i) {
            Some(
                Leg::Takeoff { altitude, .. }
                | Leg::Waypoint { altitude, .. }
                | Leg::Loiter { altitude, .. },
            ) => Some(altitude),
            _ => None,
        })
        .fold(0.0, f64::max);
    let needs = [
        (
            Channel::BaroAlt,
            -10.0,
            top + 50.0,
            "mission",
            "the altitudes the mission flies above home",
        ),
        (
            Channel::GnssAltAmsl,
            m.home.alt_amsl - 10.0,
            m.home.alt_amsl + top + 50.0,
            "mission",
            "the altitudes AMSL the mission flies",
        ),
        (
            Channel::AirTas,
            0.0,
            1.5 * m.mission.cruise_airspeed,
            "mission",
            "1.5 × the cruise airspeed",
        ),
        (
            Channel::AirIas,
            0.0,
            1.5 * m.mission.cruise_airspeed,
            "mission",
            "1.5 × the cruise airspeed",
        ),
        (
            Channel::CmdThrottle,
            0.0,
            max_throttle,
            "esc.max_throttle",
            "the throttle the ESC may get",
        ),
    ];
    for (c, lo, hi, field, what) in needs {
        if let Some((a, b)) = si_range(db, map, c)
            && (a > lo + 1e-9 || b < hi - 1e-9)
        {
            return Err(err(
                field,
                format!(
                    "`{}` ({}) carries {a:.2}..{b:.2}, but {what} need {lo:.2}..{hi:.2} (SI units): it would saturate in flight",
                    c.name(),
                    name(c)
                ),
            ));
        }
    }
    for s in Surface::ALL {
        let k = &cal[s.index()];
        let (f0, f1) = (k.feedback_of(k.min), k.feedback_of(k.max));
        if let Some((a, b)) = si_range(db, map, s.position())
            && (a > f0.min(f1) + 1e-9 || b < f0.max(f1) - 1e-9)
        {
            return Err(err(
                &format!("surfaces.{}", s.name()),
                format!(
                    "its feedback {} carries {:.2}..{:.2}°, but the limits need {:.2}..{:.2}°",
                    name(s.position()),
                    a.to_degrees(),
                    b.to_degrees(),
                    f0.min(f1).to_degrees(),
                    f0.max(f1).to_degrees()
                ),
            ));
        }
    }
    Ok(())
}

/// Routes the safety switch a profile names, if it is a signal of its
/// own: a message that carries no other channel, and an "arm" value the
/// signal can hold.
fn add_safety_switch(sw: &SafetySwitchSpec, db: &Database, map: &mut BusMap) -> Result<(), String> {
    let mi = db
        .index_of_name(&sw.message)
        .ok_or_else(|| format!("the DBC has no message `{}`", sw.message))?;
    let m = &db.messages[mi];
    let si = m
        .signal_index(&sw.signal)
        .ok_or_else(|| format!("message {} has no signal `{}`", sw.message, sw.signal))?;
    if [
        crate::bus::frames::GatewayStatus::MESSAGE,
        crate::bus::frames::GatewaySetpoints::MESSAGE,
    ]
    .contains(&sw.message.as_str())
    {
        return Err(format!(
            "{} is a message the gateway sends itself: it cannot be a switch",
            sw.message
        ));
    }
    if let Some((c, _)) = map.routes().find(|(_, r)| r.message == mi) {
        return Err(format!(
            "message {} also carries `{}`: a safety switch needs a message of its own",
            sw.message,
            c.name()
        ));
    }
    if !m.cycle_ms.is_some_and(|ms| ms > 0.0 && ms <= 250.0) {
        return Err(format!(
            "message {} needs a GenMsgCycleTime of at most 250 ms: a switch reading older than 0.5 s does not count",
            sw.message
        ));
    }
    let sig = &m.signals[si];
    let (lo, hi) = sig.physical_range();
    let steps = (sw.armed_value - sig.offset) / sig.factor;
    if !(sw.armed_value >= lo && sw.armed_value <= hi && (steps - steps.round()).abs() < 1e-9) {
        return Err(format!(
            "armed_value {} is not a value {}.{} can take ({lo}..{hi} in steps of {})",
            sw.armed_value, sw.message, sw.signal, sig.factor
        ));
    }
    let route = RouteSpec {
        message: sw.message.clone(),
        signal: sw.signal.clone(),
        unit: sig.unit.clone(),
    };
    map.add_route(Channel::SafetySwitch, &route, "", db)
        .map_err(|e| match e {
            dbc::DbcError::BusMap { message, .. } => message,
            other => other.to_string(),
        })
}

/// Every surface's calibration, checked against the DBC's command ranges.
fn calibration_of(
    spec: &ProfileFile,
    dbc: Option<(&Database, &BusMap)>,
    file: &str,
) -> Result<Calibration, GatewayError> {
    let err = |field: String, m: String| GatewayError::Profile(ProfileError::new(file, &field, m));
    if let Some(unknown) = spec
        .surfaces
        .keys()
        .find(|k| Surface::from_name(k).is_none())
    {
        return Err(err(
            format!("surfaces.{unknown}"),
            format!(
                "unknown surface (the surfaces are {})",
                Surface::ALL.map(Surface::name).join(", ")
            ),
        ));
    }
    let mut out = [SurfaceCalibration::BENCH; dbc::surface::SURFACES];
    for s in Surface::ALL {
        let entry = spec.surfaces.get(s.name()).ok_or_else(|| {
            err(
                format!("surfaces.{}", s.name()),
                "missing: every surface needs its calibration".into(),
            )
        })?;
        let c = SurfaceCalibration::from_spec(entry)
            .map_err(|(field, m)| err(format!("surfaces.{}.{field}", s.name()), m))?;
        // The commands the limits allow must fit the servo's DBC signal.
        if let Some((db, map)) = dbc
            && let (Some(route), Some((lo, hi, unit))) =
                (map.route(s.command()), command_range(db, map, s))
        {
            let (a, b) = c.servo_range();
            let (a, b) = (route.from_si(a), route.from_si(b));
            let (a, b) = (a.min(b), a.max(b));
            if a < lo - 1e-9 || b > hi + 1e-9 {
                return Err(err(
                    format!("surfaces.{}", s.name()),
                    format!(
                        "the limits and trim ask for servo commands {a:.2}..{b:.2} {unit}, outside the DBC signal's range {lo}..{hi} {unit}"
                    ),
                ));
            }
        }
        out[s.index()] = c;
    }
    Ok(out)
}

/// The default for every command that flies: `--profile FILE` or the
/// bench, and `--mission FILE` on top.
pub fn load_profile(
    profile: Option<&Path>,
    mission: Option<&Path>,
) -> Result<Profile, GatewayError> {
    let p = Profile::load_or_bench(profile)?;
    match mission {
        Some(m) => p.with_mission_file(m),
        None => Ok(p),
    }
}

/// `[battery]` checked as the plant will use it; an error names the field.
fn check_battery(spec: &ProfileFile, file: &str) -> Result<(), GatewayError> {
    let err = |field: &str, m: String| GatewayError::Profile(ProfileError::new(file, field, m));
    // as the plant will check it: the pack, and that it suits the motor
    let mut plant = plant_sim::PlantConfig::aerosonde(0);
    plant.battery = spec.battery;
    if let Err(e) = plant.validate() {
        // the plant's message names the field (`battery.cells`, ...)
        return Err(match &e {
            plant_sim::PlantError::InvalidParam {
                field,
                value,
                reason,
            } => err(field, format!("got {value}: {reason}")),
            _ => err("battery", e.to_string()),
        });
    }
    Ok(())
}

/// `[hil]`: the hardware devices named and the bench throttle in range.
fn check_hil(spec: &ProfileFile, file: &str) -> Result<hardware::Hardware, GatewayError> {
    let err = |field: &str, m: String| GatewayError::Profile(ProfileError::new(file, field, m));
    let hw =
        hardware::Hardware::from_names(&spec.hil.hardware).map_err(|m| err("hil.hardware", m))?;
    if !(0.0..=spec.esc.max_throttle).contains(&spec.hil.esc_bench_throttle) {
        return Err(err(
            "hil.esc_bench_throttle",
            format!(
                "must be within 0..esc.max_throttle ({}), got {}",
                spec.esc.max_throttle, spec.hil.esc_bench_throttle
            ),
        ));
    }
    Ok(hw)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_bench_is_profiles_bench_toml() {
        let built_in = Profile::bench().expect("bench");
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let on_disk =
            Profile::load(&root.join("profiles/bench.toml")).expect("profiles/bench.toml");
        assert_eq!(built_in.spec, on_disk.spec);
        let (a, b) = (built_in.dbc().expect("dbc"), on_disk.dbc().expect("dbc"));
        assert_eq!(a.db, b.db);
        assert_eq!(a.map, b.map);
        assert_eq!(built_in.calibration, on_disk.calibration);
        assert_eq!(built_in.mission, on_disk.mission);
        assert_eq!(built_in.calibration, calibration::BENCH_CALIBRATION);
        assert!(!built_in.explicit_arming());
    }

    #[test]
    fn the_example_airframe_loads_and_differs_from_the_bench() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let p = Profile::load(&root.join("profiles/example-airframe/profile.toml"))
            .expect("example profile");
        assert!(p.spec.example && p.explicit_arming() && p.safety_switch.is_some());
        assert!(p.calibration.iter().any(|c| c.direction < 0.0));
        let bench = Profile::bench().expect("bench");
        let id = |p: &Profile, c: Channel| {
            let d = p.dbc().expect("dbc");
            d.db.messages[d.map.route(c).expect("routed").message].id
        };
        assert_ne!(
            id(&p, Channel::CmdElevator),
            id(&bench, Channel::CmdElevator)
        );
        assert!(p.describe().contains("EXAMPLE"));
    }

    /// The DroneCAN bench profile loads; its mistakes name their field.
    #[test]
    fn dronecan_profiles_are_checked_field_by_field() {
        let text = include_str!("../../../profiles/dronecan-bench.toml");
        let load =
            |t: &str| Profile::from_text(t, "dc.toml", Path::new("profiles"), &Profile::bench_file);
        let p = load(text).expect("dronecan-bench");
        let dc = p.dronecan().expect("DroneCAN");
        assert_eq!(dc.servos[2].actuator_id, 3);
        let load_bus = dc.bus_load(1_000_000);
        assert!(load_bus > 0.3 && load_bus <= 0.40, "{load_bus}");
        assert!(p.dbc().is_err());
        for (from, to, field, says) in [
            (
                "node_id = 10 ",
                "node_id = 0 ",
                "dronecan.node_id",
                "not a node ID",
            ),
            (
                "node_id = 40",
                "node_id = 10",
                "dronecan.sensors.node_id",
                "the gateway's",
            ),
            (
                "node_id = 10 ",
                "node_id = 20 ",
                "dronecan.node_id",
                "also a servo's",
            ),
            (
                "node_id = 40",
                "node_id = 40\ngnss_node_id = 128",
                "dronecan.sensors.gnss_node_id",
                "not a node ID",
            ),
            (
                "actuator_id = 4",
                "actuator_id = 3",
                "dronecan.servos.rudder.actuator_id",
                "two surfaces",
            ),
            ("index = 0 ", "index = 20 ", "dronecan.esc.index", "0..=19"),
            (
                "ahrs = 250",
                "ahrs = 0",
                "dronecan.rates.ahrs",
                "not within",
            ),
            (
                "rudder = { node_id = 21, actuator_id = 4 }",
                "",
                "dronecan.servos.rudder",
                "missing",
            ),
            (
                "[dronecan]",
                "[dronecan]\nflaps = 1",
                "",
                "unknown field `flaps`",
            ),
            (
                "protocol = \"dronecan\"",
                "protocol = \"dbc\"",
                "dronecan",
                "needs `protocol",
            ),
        ] {
            assert!(text.contains(from), "{from}");
            let e = load(&text.replacen(from, to, 1)).expect_err(to).to_string();
            assert!(
                e.contains(&format!("dc.toml: {field}")) && e.contains(says),
                "{to}: {e}"
            );
        }
    }

    #[test]
    fn errors_name_the_file_and_the_field() {
        let bench = BENCH_PROFILE;
        let load = |text: &str| {
            Profile::from_text(text, "p.toml", Path::new("profiles"), &Profile::bench_file)
                .expect_err("must be refused")
                .to_string()
        };
        let e = load(&bench.replace("max_deg = 30.0", "max_deg = 45.0"));
        assert!(
            e.starts_with("p.toml: surfaces.") && e.contains("outside the DBC signal's range"),
            "{e}"
        );
        let e = load(&bench.replace("direction = 1", "direction = 0"));
        assert!(
            e.contains("p.toml: surfaces.") && e.contains(".direction: must be 1 or -1"),
            "{e}"
        );
        let e = load(&bench.replace("[surfaces.rudder]", "[surfaces.ruder]"));
        assert!(
            e.contains("surfaces.ruder") && e.contains("unknown surface"),
            "{e}"
        );
        let e = load(&bench.replace("protocol = \"dbc\"", "protocol = \"dronecan\""));
        assert!(
            e.contains("p.toml: dbc:") && e.contains("names no DBC"),
            "{e}"
        );
        let e = load(&bench.replace("policy = \"auto\"", "policy = \"sometimes\""));
        assert!(e.contains("p.toml") && e.contains("sometimes"), "{e}");
        let e = load(&bench.replace("gnss_delay_s = 0.1", "gnss_delay_s = 3.0"));
        assert!(e.contains("sensors.gnss_delay_s"), "{e}");
        let e = load(&bench.replace("../dbc/hil.dbc", "../dbc/nothere.dbc"));
        assert!(e.contains("nothere.dbc"), "{e}");
        let e = load(&bench.replace(
            "policy = \"auto\"",
            "policy = \"explicit\"\nsafety_switch = { message = \"IMU_RATES\", signal = \"IMU_Counter\" }",
        ));
        assert!(
            e.contains("p.toml: arming.safety_switch:") && e.contains("imu."),
            "{e}"
        );
    }

    /// Files a profile names, with one of them edited.
    fn load_edited(file: &'static str, edit: impl Fn(&str) -> String) -> String {
        let read = move |p: &Path| {
            let text = Profile::bench_file(p)?;
            Ok(if p.ends_with(file) { edit(&text) } else { text })
        };
        Profile::from_text(BENCH_PROFILE, "p.toml", Path::new("profiles"), &read)
            .expect_err("must be refused")
            .to_string()
    }

    #[test]
    fn the_bus_it_names_is_checked_as_the_gateway_will_use_it() {
        let e = load_edited("busmap.toml", |t| {
            t.lines()
                .filter(|l| !l.starts_with("\"cmd.esc_arm\""))
                .collect::<Vec<_>>()
                .join("\n")
        });
        assert!(
            e.contains("p.toml: busmap:") && e.contains("cmd.esc_arm"),
            "{e}"
        );
        let e = load_edited("hil.dbc", |t| {
            t.replace("BA_ \"GenMsgCycleTime\" BO_ 272 4;", "")
        });
        assert!(e.contains("p.toml: dbc:") && e.contains("IMU_RATES"), "{e}");
        let e = load_edited("busmap.toml", |t| {
            t.replace(
                "\"cmd.rudder\" = { message = \"SERVO_CMD_RU\", signal = \"RU_PosCmd\"",
                "\"cmd.rudder\" = { message = \"SERVO_CMD_EL\", signal = \"EL_PosCmd\"",
            )
        });
        assert!(
            e.contains("cmd.elevator")
                && e.contains("cmd.rudder")
                && e.contains("signal of its own"),
            "{e}"
        );
        // a mission higher than the barometric signal can say
        let e = load_edited("paper.toml", |t| t.replace("alt = 20.0", "alt = 400.0"));
        assert!(
            e.contains("p.toml: mission:") && e.contains("AIR_DATA.ADS_BaroAlt"),
            "{e}"
        );
        // a command routed into a message the gateway receives
        let e = load_edited("busmap.toml", |t| {
            t.replace(
                "\"cmd.elevator\" = { message = \"SERVO_CMD_EL\", signal = \"EL_PosCmd\"",
                "\"cmd.elevator\" = { message = \"SERVO_FB_EL\", signal = \"FBEL_Pos\"",
            )
            .replace(
                "\"fb.elevator.position\" = { message = \"SERVO_FB_EL\", signal = \"FBEL_Pos\"",
                "\"fb.elevator.position\" = { message = \"SERVO_CMD_EL\", signal = \"EL_PosCmd\"",
            )
        });
        assert!(e.contains("carries both a command"), "{e}");
        // a command signal narrower than the limits (8 bits of 0.01°: ±1.27°)
        let e = load_edited("hil.dbc", |t| {
            t.replace(
                "SG_ EL_PosCmd : 16|16@1- (0.01,0) [-30|30]",
                "SG_ EL_PosCmd : 16|8@1- (0.01,0) [-30|30]",
            )
        });
        assert!(
            e.contains("surfaces.elevator")
                && e.contains("outside the DBC signal's range -1.28..1.27"),
            "{e}"
        );
    }
}
