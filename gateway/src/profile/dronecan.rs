//! `[dronecan]`: an airframe whose servos, ESC and sensors speak DroneCAN
//! (UAVCAN v0). Node IDs, actuator IDs and rates; the bus load of those
//! rates, computed frame by frame as `hil dbc busload` does.

use std::collections::BTreeMap;

use dbc::Surface;
use dbc::busload::worst_case_bits;
use dronecan_codec::dsdl::{actuator, ahrs, air_data, debug, esc, gnss, protocol, safety};
use dronecan_codec::{BitWriter, DsdlType, frame_count};
use serde::{Deserialize, Serialize};

/// One servo: the node that carries it and its actuator ID.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoNode {
    /// The servo's node ID (1–127; several servos may share a node).
    pub node_id: u8,
    /// The actuator ID in `ArrayCommand` and `actuator.Status` (0–255).
    pub actuator_id: u8,
}

/// The ESC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EscNode {
    /// The ESC's node ID.
    pub node_id: u8,
    /// Its index in `RawCommand.cmd` (0–19).
    #[serde(default)]
    pub index: u8,
}

/// The nodes that send attitude, GNSS and air data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorNode {
    /// The AHRS's node ID (`ahrs.Solution`), and the others' by default.
    pub node_id: u8,
    /// The GNSS receiver's (`gnss.Fix2`), if not `node_id`.
    #[serde(default)]
    pub gnss_node_id: Option<u8>,
    /// The air-data unit's (airspeeds, static pressure), if not `node_id`.
    #[serde(default)]
    pub air_data_node_id: Option<u8>,
    /// What the barometric altitude is measured from.
    #[serde(default)]
    pub baro_reference: BaroReference,
}

/// Where the barometric altitude (from `StaticPressure`) counts from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaroReference {
    /// The ground where the gateway starts (the mean of the first
    /// readings), as PX4 and ArduPilot zero the baro at power-up: right
    /// whatever the day's sea-level pressure, with the aircraft at home.
    #[default]
    Ground,
    /// The standard atmosphere: ISA pressure altitude less home's altitude
    /// AMSL. Only where the sea-level pressure is 1013.25 hPa (the
    /// simulated bench); 10 hPa off is 80 m off.
    Isa,
}

impl SensorNode {
    /// The GNSS receiver's node ID.
    pub fn gnss(&self) -> u8 {
        self.gnss_node_id.unwrap_or(self.node_id)
    }
    /// The air-data unit's node ID.
    pub fn air_data(&self) -> u8 {
        self.air_data_node_id.unwrap_or(self.node_id)
    }
}

/// Transmission rates (Hz).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rates {
    /// `actuator.ArrayCommand`, from the gateway (at most the control rate, 250 Hz).
    pub command: f64,
    /// `esc.RawCommand`, from the gateway.
    pub esc_command: f64,
    /// `actuator.Status`, per servo.
    pub servo_status: f64,
    /// `esc.Status`.
    pub esc_status: f64,
    /// `ahrs.Solution` (attitude, rates, acceleration).
    pub ahrs: f64,
    /// `gnss.Fix2`.
    pub gnss: f64,
    /// `air_data.TrueAirspeed`, `IndicatedAirspeed` and `StaticPressure`.
    pub air_data: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            command: 250.0,
            esc_command: 50.0,
            servo_status: 25.0,
            esc_status: 20.0,
            ahrs: 250.0,
            gnss: 10.0,
            air_data: 50.0,
        }
    }
}

/// The traffic line of a HIL session's simulated throttle (an
/// `ArrayCommand` of one entry from the gateway).
pub const SIM_THROTTLE_LINE: &str = "uavcan.equipment.actuator.ArrayCommand (HIL throttle)";

/// The gateway's setpoints (`debug.KeyValue`): every fifth control step.
pub const SETPOINTS_HZ: f64 = 50.0;

/// `NodeStatus` every second; `ArmingStatus` twice a second (and at once
/// when it changes).
pub const NODE_STATUS_HZ: f64 = 1.0;
/// See [`NODE_STATUS_HZ`].
pub const ARMING_STATUS_HZ: f64 = 2.0;

/// `[dronecan]` as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DroneCanSpec {
    /// The gateway's node ID.
    pub node_id: u8,
    /// Bus bit rate (bit/s), for the bus load.
    #[serde(default = "default_bitrate")]
    pub bitrate: u32,
    /// Rates.
    #[serde(default)]
    pub rates: Rates,
    /// `[dronecan.servos]`: one entry per surface.
    pub servos: BTreeMap<String, ServoNode>,
    /// `[dronecan.esc]`.
    pub esc: EscNode,
    /// `[dronecan.sensors]`.
    pub sensors: SensorNode,
    /// HIL: the actuator ID of the entry of `actuator.ArrayCommand` that
    /// carries the simulated motor's throttle to the plant (no real
    /// actuator may have it).
    #[serde(default = "default_sim_throttle_id")]
    pub sim_throttle_actuator_id: u8,
}

fn default_bitrate() -> u32 {
    1_000_000
}

fn default_sim_throttle_id() -> u8 {
    255
}

/// The validated setup, surfaces in bus order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DroneCanSetup {
    /// The gateway's node ID.
    pub node_id: u8,
    /// Bit rate.
    pub bitrate: u32,
    /// Rates.
    pub rates: Rates,
    /// Each surface's servo, in [`Surface::ALL`] order.
    pub servos: [ServoNode; 4],
    /// The ESC.
    pub esc: EscNode,
    /// The sensor node.
    pub sensors: SensorNode,
    /// The actuator ID of the simulated throttle's entry (HIL).
    pub sim_throttle_actuator_id: u8,
    /// A HIL session: the gateway sends the simulated motor's throttle as
    /// an `ArrayCommand` entry of its own, at the ESC command rate, beside
    /// the real ESC's held `RawCommand`.
    pub hil: bool,
}

impl DroneCanSetup {
    /// Checks `spec`; errors name the field.
    pub fn from_spec(spec: &DroneCanSpec) -> Result<Self, (String, String)> {
        let servos = check_servos(spec)?;
        check_nodes(spec, &servos)?;
        check_rates(spec)?;
        if servos
            .iter()
            .any(|s| s.actuator_id == spec.sim_throttle_actuator_id)
        {
            return bad(
                "sim_throttle_actuator_id",
                format!(
                    "actuator ID {} is a servo's: the simulated throttle of a HIL session needs an ID no actuator has",
                    spec.sim_throttle_actuator_id
                ),
            );
        }
        Ok(Self {
            node_id: spec.node_id,
            bitrate: spec.bitrate,
            rates: spec.rates,
            servos,
            esc: spec.esc,
            sensors: spec.sensors,
            sim_throttle_actuator_id: spec.sim_throttle_actuator_id,
            hil: false,
        })
    }

    /// The period (s) of the transfer that carries measurement channel
    /// `c` to the gateway, if one does.
    pub fn period_of(&self, c: dbc::Channel) -> Option<f64> {
        use dbc::Channel::*;
        let r = self.rates;
        let rate = match c {
            GyroP | GyroQ | GyroR | AttRoll | AttPitch | AttYaw | AccelX | AccelY | AccelZ => {
                r.ahrs
            }
            AirIas | AirTas | BaroAlt => r.air_data,
            GnssLat | GnssLon | GnssAltAmsl | GnssVelN | GnssVelE | GnssVelD => r.gnss,
            EscRpm | EscCurrent => r.esc_status,
            _ if Surface::ALL.iter().any(|s| s.position() == c) => r.servo_status,
            _ => return None,
        };
        Some(1.0 / rate)
    }

    /// The distinct node IDs of the airframe's nodes (servos, ESC,
    /// sensors), in that order: what the plant emulates.
    pub fn plant_nodes(&self) -> dronecan_codec::BoundedVec<u8, 8> {
        let mut v = dronecan_codec::BoundedVec::new();
        let s = self.sensors;
        for id in self.servos.iter().map(|s| s.node_id).chain([
            self.esc.node_id,
            s.node_id,
            s.gnss(),
            s.air_data(),
        ]) {
            if !v.as_slice().contains(&id) {
                v.push(id);
            }
        }
        v
    }

    /// Every transfer on the bus, with its rate and frames.
    pub fn traffic(&self) -> Vec<TrafficLine> {
        let r = self.rates;
        let mut w = BitWriter::new();
        let line = |name: &str, count: usize, rate: f64, bytes: usize| TrafficLine {
            name: name.to_string(),
            transfers_per_s: rate * count as f64,
            frames: frame_count(bytes),
            bits: transfer_bits(bytes),
        };
        let cmd = actuator::ArrayCommand {
            commands: dronecan_codec::BoundedVec::from_slice(&[actuator::Command::default(); 4]),
        };
        let size = |w: &mut BitWriter, f: &dyn Fn(&mut BitWriter)| {
            f(w);
            w.bytes().len()
        };
        let n_nodes = self.plant_nodes().len() + 1;
        let mut lines = vec![
            line(
                actuator::ArrayCommand::NAME,
                1,
                r.command,
                size(&mut w, &|w| cmd.encode(w)),
            ),
            line(
                esc::RawCommand::NAME,
                1,
                r.esc_command,
                size(&mut w, &|w| {
                    esc::RawCommand {
                        cmd: dronecan_codec::BoundedVec::from_slice(&vec![
                            0;
                            usize::from(
                                self.esc.index
                            ) + 1
                        ]),
                    }
                    .encode(w)
                }),
            ),
            line(
                actuator::Status::NAME,
                4,
                r.servo_status,
                size(&mut w, &|w| actuator::Status::default().encode(w)),
            ),
            line(
                esc::Status::NAME,
                1,
                r.esc_status,
                size(&mut w, &|w| esc::Status::default().encode(w)),
            ),
            line(
                ahrs::Solution::NAME,
                1,
                r.ahrs,
                size(&mut w, &|w| ahrs::Solution::default().encode(w)),
            ),
            line(
                gnss::Fix2::NAME,
                1,
                r.gnss,
                size(&mut w, &|w| gnss::Fix2::default().encode(w)),
            ),
            line(
                air_data::TrueAirspeed::NAME,
                1,
                r.air_data,
                size(&mut w, &|w| air_data::TrueAirspeed::default().encode(w)),
            ),
            line(
                air_data::IndicatedAirspeed::NAME,
                1,
                r.air_data,
                size(&mut w, &|w| {
                    air_data::IndicatedAirspeed::default().encode(w)
                }),
            ),
            line(
                air_data::StaticPressure::NAME,
                1,
                r.air_data,
                size(&mut w, &|w| air_data::StaticPressure::default().encode(w)),
            ),
            line(
                safety::ArmingStatus::NAME,
                1,
                ARMING_STATUS_HZ,
                size(&mut w, &|w| safety::ArmingStatus::default().encode(w)),
            ),
            line(
                protocol::NodeStatus::NAME,
                n_nodes,
                NODE_STATUS_HZ,
                size(&mut w, &|w| protocol::NodeStatus::default().encode(w)),
            ),
        ];
        lines.extend(self.bench_traffic());
        lines
    }

    /// The bench's own transfers: the gateway's setpoints at 50 Hz, two of
    /// one frame each, and the leg and phase at a tenth of that (and when
    /// they change); in a HIL session the simulated throttle's entry.
    fn bench_traffic(&self) -> Vec<TrafficLine> {
        let line = |name: &str, rate: f64, bytes: usize| TrafficLine {
            name: name.to_string(),
            transfers_per_s: rate,
            frames: frame_count(bytes),
            bits: transfer_bits(bytes),
        };
        let mut w = BitWriter::new();
        debug::KeyValue {
            value: 0.0,
            key: dronecan_codec::BoundedText::new("rsp"),
        }
        .encode(&mut w);
        let mut v = vec![line(
            debug::KeyValue::NAME,
            2.1 * SETPOINTS_HZ,
            w.bytes().len(),
        )];
        if self.hil {
            actuator::ArrayCommand {
                commands: dronecan_codec::BoundedVec::from_slice(
                    &[actuator::Command::default(); 1],
                ),
            }
            .encode(&mut w);
            v.push(line(
                SIM_THROTTLE_LINE,
                self.rates.esc_command,
                w.bytes().len(),
            ));
        }
        v
    }

    /// Frames per second of the transfers whose type `pick` selects.
    pub fn frames_per_s(&self, pick: impl Fn(&str) -> bool) -> f64 {
        self.traffic()
            .iter()
            .filter(|l| pick(&l.name))
            .map(|l| l.transfers_per_s * l.frames as f64)
            .sum()
    }

    /// Worst-case load of [`DroneCanSetup::traffic`] at `bitrate` (fraction).
    pub fn bus_load(&self, bitrate: u32) -> f64 {
        self.traffic()
            .iter()
            .map(|l| l.transfers_per_s * f64::from(l.bits))
            .sum::<f64>()
            / f64::from(bitrate.max(1))
    }

    /// The table `hil profile check` prints.
    pub fn busload_table(&self, bitrate: u32) -> String {
        use std::fmt::Write;
        let mut o = String::new();
        let _ = writeln!(
            o,
            "{:<52} {:>9} {:>7} {:>10} {:>12}",
            "DroneCAN transfer", "per s", "frames", "bits", "bit/s"
        );
        for l in self.traffic() {
            let _ = writeln!(
                o,
                "{:<52} {:>9.1} {:>7} {:>10} {:>12.0}",
                l.name,
                l.transfers_per_s,
                l.frames,
                l.bits,
                l.transfers_per_s * f64::from(l.bits)
            );
        }
        let _ = writeln!(
            o,
            "worst-case load at {} kbit/s: {:.1} %",
            bitrate / 1000,
            self.bus_load(bitrate) * 100.0
        );
        o
    }
}

fn node_ok(n: u8) -> bool {
    (1..=127).contains(&n)
}

fn bad<T>(field: &str, m: String) -> Result<T, (String, String)> {
    Err((format!("dronecan.{field}"), m))
}

/// Every surface's servo: a valid node ID, an actuator ID of its own.
fn check_servos(spec: &DroneCanSpec) -> Result<[ServoNode; 4], (String, String)> {
    for name in spec.servos.keys() {
        if Surface::from_name(name).is_none() {
            return bad(
                &format!("servos.{name}"),
                "not a surface (left_aileron, right_aileron, elevator, rudder)".into(),
            );
        }
    }
    let mut servos = [ServoNode {
        node_id: 0,
        actuator_id: 0,
    }; 4];
    for s in Surface::ALL {
        let Some(sv) = spec.servos.get(s.name()) else {
            return bad(
                &format!("servos.{}", s.name()),
                "missing: every surface needs its servo's node ID and actuator ID".into(),
            );
        };
        if !node_ok(sv.node_id) {
            return bad(
                &format!("servos.{}.node_id", s.name()),
                format!("{} is not a node ID (1..=127)", sv.node_id),
            );
        }
        if servos[..s.index()]
            .iter()
            .any(|b| b.actuator_id == sv.actuator_id)
        {
            return bad(
                &format!("servos.{}.actuator_id", s.name()),
                format!("actuator ID {} is used by two surfaces", sv.actuator_id),
            );
        }
        servos[s.index()] = *sv;
    }
    Ok(servos)
}

/// Node IDs in range; the gateway's own differs from every other node's
/// (one airframe node may carry several functions: servos and the ESC, or
/// the AHRS, GNSS and air data).
fn check_nodes(spec: &DroneCanSpec, servos: &[ServoNode; 4]) -> Result<(), (String, String)> {
    let sn = spec.sensors;
    let nodes = [
        ("node_id", Some(spec.node_id)),
        ("esc.node_id", Some(spec.esc.node_id)),
        ("sensors.node_id", Some(sn.node_id)),
        ("sensors.gnss_node_id", sn.gnss_node_id),
        ("sensors.air_data_node_id", sn.air_data_node_id),
    ];
    for (field, id) in nodes {
        if let Some(id) = id.filter(|&id| !node_ok(id)) {
            return bad(field, format!("{id} is not a node ID (1..=127)"));
        }
    }
    if spec.esc.index > 19 {
        return bad(
            "esc.index",
            format!(
                "{} exceeds RawCommand's 20 entries (0..=19)",
                spec.esc.index
            ),
        );
    }
    let gw = spec.node_id;
    if servos.iter().any(|s| s.node_id == gw) {
        return bad(
            "node_id",
            format!("node ID {gw} is also a servo's: the gateway needs its own"),
        );
    }
    if let Some((field, _)) = nodes[1..].iter().find(|(_, id)| *id == Some(gw)) {
        return bad(
            field,
            format!("node ID {gw} is the gateway's: give this node its own"),
        );
    }
    Ok(())
}

/// Every rate within its range.
fn check_rates(spec: &DroneCanSpec) -> Result<(), (String, String)> {
    let r = spec.rates;
    // The lower bounds are what the 250 Hz autopilot needs: commands and
    // attitude at least every 20 ms, air data and servo feedback every
    // 100 ms (the actuator monitor flags a stuck surface within 1 s).
    for (name, v, min, max) in [
        ("command", r.command, 50.0, 250.0),
        ("esc_command", r.esc_command, 10.0, 250.0),
        ("servo_status", r.servo_status, 10.0, 1000.0),
        ("esc_status", r.esc_status, 1.0, 1000.0),
        ("ahrs", r.ahrs, 50.0, 1000.0),
        ("gnss", r.gnss, 1.0, 100.0),
        ("air_data", r.air_data, 10.0, 1000.0),
    ] {
        if !(v.is_finite() && (min..=max).contains(&v)) {
            return bad(
                &format!("rates.{name}"),
                format!("{v} Hz is not within {min}..={max} Hz"),
            );
        }
    }
    if !(10_000..=1_000_000).contains(&spec.bitrate) {
        return bad(
            "bitrate",
            format!(
                "{} bit/s is not a classic CAN bit rate (10 k .. 1 M)",
                spec.bitrate
            ),
        );
    }
    Ok(())
}

/// One kind of transfer on the bus.
#[derive(Debug, Clone, PartialEq)]
pub struct TrafficLine {
    /// The DSDL type.
    pub name: String,
    /// Transfers per second (all senders).
    pub transfers_per_s: f64,
    /// Frames per transfer.
    pub frames: usize,
    /// Worst-case bits per transfer (every frame stuffed, 29-bit IDs).
    pub bits: u32,
}

/// Worst-case bits of one transfer of `payload` bytes: its frames, each
/// as `hil dbc busload` counts a 29-bit frame.
pub fn transfer_bits(payload: usize) -> u32 {
    let n = frame_count(payload);
    let total = if n == 1 { payload + 1 } else { payload + 2 + n };
    let full = total / 8;
    let rest = total % 8;
    (full as u32) * worst_case_bits(8, true)
        + if rest > 0 {
            worst_case_bits(rest, true)
        } else {
            0
        }
}
