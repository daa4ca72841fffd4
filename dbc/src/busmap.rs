//! The bus map: which DBC message and signal carries each logical channel
//! of the controller and the plant, with its unit. A user with a real
//! servo's own DBC edits this TOML file instead of code. Validated at
//! start-up: an unknown message or signal, a unit that does not match the
//! DBC or the channel's quantity, or a missing channel is named.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::database::Database;
use crate::error::DbcError;

/// Physical quantity of a channel (decides which units are acceptable).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Quantity {
    /// rad internally.
    Angle,
    /// rad/s.
    AngularRate,
    /// m/s².
    Acceleration,
    /// m/s.
    Speed,
    /// m.
    Length,
    /// 0..1.
    Fraction,
    /// A.
    Current,
    /// V.
    Voltage,
    /// °C.
    Temperature,
    /// rpm.
    Rotation,
    /// Bits or counts (no unit).
    Count,
    /// s.
    Time,
}

impl Quantity {
    /// The quantity in words, e.g. "an angle".
    pub fn describe(self) -> &'static str {
        match self {
            Quantity::Angle => "an angle (deg, rad)",
            Quantity::AngularRate => "an angular rate (deg/s, rad/s)",
            Quantity::Acceleration => "an acceleration (m/s2, g)",
            Quantity::Speed => "a speed (m/s, km/h, kn)",
            Quantity::Length => "a length (m, ft)",
            Quantity::Fraction => "a fraction (%, 1)",
            Quantity::Current => "a current (A, mA)",
            Quantity::Voltage => "a voltage (V, mV)",
            Quantity::Temperature => "a temperature (degC, K)",
            Quantity::Rotation => "a rotation speed (rpm)",
            Quantity::Count => "a count (no unit)",
            Quantity::Time => "a time (s, ms)",
        }
    }
}

/// A unit's quantity and conversion to the internal (SI) unit:
/// `si = value · scale + offset`.
pub fn unit_info(unit: &str) -> Option<(Quantity, f64, f64)> {
    use Quantity::*;
    let d2r = std::f64::consts::PI / 180.0;
    Some(match unit {
        "rad" => (Angle, 1.0, 0.0),
        "deg" | "°" => (Angle, d2r, 0.0),
        "rad/s" => (AngularRate, 1.0, 0.0),
        "deg/s" | "°/s" => (AngularRate, d2r, 0.0),
        "m/s2" | "m/s^2" | "m/s²" => (Acceleration, 1.0, 0.0),
        "g" => (Acceleration, 9.80665, 0.0),
        "m/s" => (Speed, 1.0, 0.0),
        "km/h" => (Speed, 1.0 / 3.6, 0.0),
        "kn" => (Speed, 0.514_444, 0.0),
        "m" => (Length, 1.0, 0.0),
        "ft" => (Length, 0.3048, 0.0),
        "%" => (Fraction, 0.01, 0.0),
        "1" => (Fraction, 1.0, 0.0),
        "A" => (Current, 1.0, 0.0),
        "mA" => (Current, 0.001, 0.0),
        "V" => (Voltage, 1.0, 0.0),
        "mV" => (Voltage, 0.001, 0.0),
        "degC" | "°C" => (Temperature, 1.0, 0.0),
        "K" => (Temperature, 1.0, -273.15),
        "rpm" => (Rotation, 1.0, 0.0),
        "s" => (Time, 1.0, 0.0),
        "ms" => (Time, 0.001, 0.0),
        "" | "-" => (Count, 1.0, 0.0),
        _ => return None,
    })
}

macro_rules! channels {
    ($($variant:ident = $name:literal, $q:ident, $required:literal;)*) => {
        /// A logical channel of the controller or the plant.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
        #[allow(missing_docs)]
        pub enum Channel { $($variant,)* }

        impl Channel {
            /// Every channel.
            pub const ALL: &'static [Channel] = &[$(Channel::$variant,)*];
            /// Its name in the bus map.
            pub fn name(self) -> &'static str { match self { $(Channel::$variant => $name,)* } }
            /// Its quantity.
            pub fn quantity(self) -> Quantity { match self { $(Channel::$variant => Quantity::$q,)* } }
            /// Whether the bus map must route it.
            pub fn required(self) -> bool { match self { $(Channel::$variant => $required,)* } }
            /// The channel with this name.
            pub fn from_name(s: &str) -> Option<Channel> { match s { $($name => Some(Channel::$variant),)* _ => None } }
        }
    };
}

channels! {
    CmdLeftAileron = "cmd.left_aileron", Angle, true;
    CmdRightAileron = "cmd.right_aileron", Angle, true;
    CmdElevator = "cmd.elevator", Angle, true;
    CmdRudder = "cmd.rudder", Angle, true;
    CmdThrottle = "cmd.throttle", Fraction, true;
    CmdEscArm = "cmd.esc_arm", Count, false;
    FbLeftAileronPos = "fb.left_aileron.position", Angle, true;
    FbRightAileronPos = "fb.right_aileron.position", Angle, true;
    FbElevatorPos = "fb.elevator.position", Angle, true;
    FbRudderPos = "fb.rudder.position", Angle, true;
    FbLeftAileronCurrent = "fb.left_aileron.current", Current, false;
    FbRightAileronCurrent = "fb.right_aileron.current", Current, false;
    FbElevatorCurrent = "fb.elevator.current", Current, false;
    FbRudderCurrent = "fb.rudder.current", Current, false;
    FbLeftAileronTemp = "fb.left_aileron.temperature", Temperature, false;
    FbRightAileronTemp = "fb.right_aileron.temperature", Temperature, false;
    FbElevatorTemp = "fb.elevator.temperature", Temperature, false;
    FbRudderTemp = "fb.rudder.temperature", Temperature, false;
    FbLeftAileronStatus = "fb.left_aileron.status", Count, false;
    FbRightAileronStatus = "fb.right_aileron.status", Count, false;
    FbElevatorStatus = "fb.elevator.status", Count, false;
    FbRudderStatus = "fb.rudder.status", Count, false;
    EscRpm = "esc.rpm", Rotation, false;
    EscCurrent = "esc.current", Current, false;
    EscStatus = "esc.status", Count, false;
    BatteryVoltage = "battery.voltage", Voltage, false;
    BatteryCurrent = "battery.current", Current, false;
    SafetySwitch = "safety.switch", Count, false;
    GyroP = "imu.p", AngularRate, true;
    GyroQ = "imu.q", AngularRate, true;
    GyroR = "imu.r", AngularRate, true;
    AttRoll = "att.roll", Angle, true;
    AttPitch = "att.pitch", Angle, true;
    AttYaw = "att.yaw", Angle, true;
    AccelX = "imu.ax", Acceleration, true;
    AccelY = "imu.ay", Acceleration, false;
    AccelZ = "imu.az", Acceleration, false;
    AirIas = "air.ias", Speed, true;
    AirTas = "air.tas", Speed, true;
    BaroAlt = "air.baro_alt", Length, true;
    GnssLat = "gnss.lat", Angle, false;
    GnssLon = "gnss.lon", Angle, false;
    GnssAltAmsl = "gnss.alt_amsl", Length, false;
    GnssNorth = "gnss.north", Length, false;
    GnssEast = "gnss.east", Length, false;
    GnssDown = "gnss.down", Length, false;
    GnssVelN = "gnss.vn", Speed, true;
    GnssVelE = "gnss.ve", Speed, true;
    GnssVelD = "gnss.vd", Speed, true;
}

/// One entry of the bus-map file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouteSpec {
    /// DBC message name.
    pub message: String,
    /// DBC signal name.
    pub signal: String,
    /// Unit of the signal's physical value.
    pub unit: String,
}

/// The bus-map file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusMapFile {
    /// Channel name → route.
    pub channels: BTreeMap<String, RouteSpec>,
}

/// A validated route: message and signal indices and the unit conversion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Route {
    /// Index into `Database::messages`.
    pub message: usize,
    /// Index into the message's signals.
    pub signal: usize,
    /// si = physical · scale + offset.
    pub scale: f64,
    /// Offset of the conversion.
    pub offset: f64,
}

impl Route {
    /// Signal value → internal unit.
    #[inline]
    pub fn to_si(&self, v: f64) -> f64 {
        v * self.scale + self.offset
    }
    /// Internal unit → signal value.
    #[inline]
    pub fn from_si(&self, v: f64) -> f64 {
        (v - self.offset) / self.scale
    }
}

/// How the GNSS position travels on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum GnssLayout {
    /// Latitude, longitude (1e-7 deg) and altitude AMSL, as PX4 and
    /// DroneCAN carry them (bench DBC 2.0).
    Geodetic,
    /// North, east, down of the field origin in metres (bench DBC 1.0).
    Local,
}

/// A bus map validated against a database.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BusMap {
    routes: BTreeMap<Channel, Route>,
}

/// Validates one route of channel `ch` against `db`.
fn route_of(ch: Channel, r: &RouteSpec, db: &Database) -> Result<Route, String> {
    let name = ch.name();
    let mi = db
        .index_of_name(&r.message)
        .ok_or_else(|| format!("channel {name}: unknown message `{}`", r.message))?;
    let m = &db.messages[mi];
    let si = m.signal_index(&r.signal).ok_or_else(|| {
        format!(
            "channel {name}: message {} has no signal `{}`",
            r.message, r.signal
        )
    })?;
    let dbc_unit = m.signals[si].unit.as_str();
    if !dbc_unit.is_empty() && dbc_unit != r.unit {
        return Err(format!(
            "channel {name}: unit mismatch: the bus map says `{}`, the DBC signal {}.{} is in `{dbc_unit}`",
            r.unit, r.message, r.signal
        ));
    }
    let (q, scale, offset) =
        unit_info(&r.unit).ok_or_else(|| format!("channel {name}: unknown unit `{}`", r.unit))?;
    let want = ch.quantity();
    let compatible = q == want
        || (want == Quantity::Fraction && q == Quantity::Count)
        || (want == Quantity::Count && q == Quantity::Fraction);
    if !compatible {
        return Err(format!(
            "channel {name}: unit `{}` is {}, the channel needs {}",
            r.unit,
            q.describe(),
            want.describe()
        ));
    }
    Ok(Route {
        message: mi,
        signal: si,
        scale,
        offset,
    })
}

/// The bench's default bus map (for `dbc/hil.dbc`).
pub const BENCH_BUSMAP: &str = include_str!("../busmap.toml");

impl BusMap {
    /// Parses and validates bus-map TOML against `db`; `file` names it in errors.
    pub fn from_str_named(text: &str, file: &str, db: &Database) -> Result<Self, DbcError> {
        let err = |m: String| DbcError::BusMap {
            file: file.into(),
            message: m,
        };
        let spec: BusMapFile = toml::from_str(text).map_err(|e| err(e.to_string()))?;
        let mut routes = BTreeMap::new();
        for (name, r) in &spec.channels {
            let ch =
                Channel::from_name(name).ok_or_else(|| err(format!("unknown channel `{name}`")))?;
            routes.insert(ch, route_of(ch, r, db).map_err(err)?);
        }
        for ch in Channel::ALL {
            if ch.required() && !routes.contains_key(ch) {
                return Err(err(format!("missing channel `{}`", ch.name())));
            }
        }
        let mut seen: BTreeMap<(usize, usize), Channel> = BTreeMap::new();
        for (c, r) in &routes {
            if let Some(first) = seen.insert((r.message, r.signal), *c) {
                let m = &db.messages[r.message];
                return Err(err(format!(
                    "`{}` and `{}` are both routed to {}.{}: each channel needs a signal of its own",
                    first.name(),
                    c.name(),
                    m.name,
                    m.signals[r.signal].name
                )));
            }
        }
        let map = Self { routes };
        if map.gnss_layout().is_none() {
            return Err(err(
                "the GNSS position needs either `gnss.lat`, `gnss.lon` and `gnss.alt_amsl` \
                 (geodetic, bench DBC 2.0) or `gnss.north`, `gnss.east` and `gnss.down` \
                 (local, bench DBC 1.0)"
                    .into(),
            ));
        }
        Ok(map)
    }

    /// Loads and validates a bus-map file.
    pub fn load(path: &Path, db: &Database) -> Result<Self, DbcError> {
        let bytes = crate::database::read_bounded(path)?;
        let text = String::from_utf8(bytes).map_err(|_| DbcError::BusMap {
            file: path.display().to_string(),
            message: "not text (invalid UTF-8)".into(),
        })?;
        Self::from_str_named(&text, &path.display().to_string(), db)
    }

    /// The route of a channel, if mapped.
    pub fn route(&self, ch: Channel) -> Option<&Route> {
        self.routes.get(&ch)
    }

    /// How this map carries the GNSS position: geodetic if it routes
    /// latitude, longitude and altitude, local if it routes north, east and
    /// down, `None` if neither set is complete.
    pub fn gnss_layout(&self) -> Option<GnssLayout> {
        use Channel::*;
        let all = |cs: [Channel; 3]| cs.iter().all(|c| self.routes.contains_key(c));
        if all([GnssLat, GnssLon, GnssAltAmsl]) {
            Some(GnssLayout::Geodetic)
        } else if all([GnssNorth, GnssEast, GnssDown]) {
            Some(GnssLayout::Local)
        } else {
            None
        }
    }

    /// Adds a route for `ch` (checked as a bus-map entry), e.g. the safety
    /// switch a profile names; `file` names the source in errors.
    pub fn add_route(
        &mut self,
        ch: Channel,
        spec: &RouteSpec,
        file: &str,
        db: &Database,
    ) -> Result<(), DbcError> {
        let route = route_of(ch, spec, db).map_err(|m| DbcError::BusMap {
            file: file.into(),
            message: m,
        })?;
        self.routes.insert(ch, route);
        Ok(())
    }

    /// Every mapped channel.
    pub fn routes(&self) -> impl Iterator<Item = (Channel, &Route)> {
        self.routes.iter().map(|(c, r)| (*c, r))
    }
}
