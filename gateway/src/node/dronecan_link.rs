//! Logical channels ↔ DroneCAN transfers, for the gateway and for the
//! plant's emulated nodes: the DroneCAN counterpart of [`crate::bus::codec`].
//! The control path and the plant node see the same channel values
//! whichever protocol is on the wire. Built once; a frame in or out
//! allocates nothing.

use dbc::{Channel, Surface};
use dronecan_codec::dsdl::{actuator, ahrs, air_data, debug, esc, gnss, protocol, safety};
use dronecan_codec::{
    BitWriter, BoundedText, BoundedVec, CanFrame, DsdlType, MAX_PAYLOAD, Reassembler, RxCounters,
    TransferHeader, TransferKind, for_each_frame,
};
use serde::Serialize;

use crate::bus::codec::{ChannelValues, RxOutcome, RxStats};
use crate::bus::frames::GatewaySetpoints;
use crate::bus::port::{CanPort, RxFrame};
use crate::profile::dronecan::{
    ARMING_STATUS_HZ, DroneCanSetup, NODE_STATUS_HZ, SIM_THROTTLE_LINE,
};
use crate::profile::hardware::Hardware;

/// The transfers the gateway sends (by traffic line).
const GATEWAY_SENDS: [&str; 5] = [
    actuator::ArrayCommand::NAME,
    esc::RawCommand::NAME,
    safety::ArmingStatus::NAME,
    SIM_THROTTLE_LINE,
    debug::KeyValue::NAME,
];

/// The keys of the gateway's setpoint values, in the order sent: phase ·
/// 256 + leg (when it changes, and every [`SETPOINT_CODE_EVERY`]th set),
/// then the bank and elevation setpoints (rad).
pub const SETPOINT_KEYS: [&str; 3] = ["lgp", "rsp", "psp"];

/// The leg-and-phase code goes with every this many setpoint sets.
pub const SETPOINT_CODE_EVERY: u32 = 10;

/// Priorities (0 highest): commands, sensors, status, heartbeats.
const PRIO_COMMAND: u8 = 8;
const PRIO_SENSOR: u8 = 12;
const PRIO_STATUS: u8 = 20;
/// A HIL session's simulated throttle (an `ArrayCommand` no node acts on).
pub const PRIO_SIM_THROTTLE: u8 = 16;
const PRIO_NODE: u8 = 24;
const PRIO_SERVICE: u8 = 28;

/// ISA: static pressure ↔ pressure altitude.
const P0: f64 = 101_325.0;
const ISA_K: f64 = 2.255_77e-5;
const ISA_N: f64 = 5.255_88;

/// Static pressure (Pa) at pressure altitude `h` (m).
pub fn pressure_of_altitude(h: f64) -> f64 {
    P0 * (1.0 - ISA_K * h).max(1e-6).powf(ISA_N)
}

/// Pressure altitude (m) of static pressure `p` (Pa).
pub fn altitude_of_pressure(p: f64) -> f64 {
    (1.0 - (p.max(1.0) / P0).powf(1.0 / ISA_N)) / ISA_K
}

/// One node as the gateway last heard it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NodeEntry {
    /// Node ID.
    pub id: u8,
    /// Name from its GetNodeInfo response (empty until it answers).
    pub name: BoundedText<80>,
    /// `NodeStatus.health` (0 OK … 3 critical).
    pub health: u8,
    /// `NodeStatus.mode` (0 operational …).
    pub mode: u8,
    /// `NodeStatus.uptime_sec`.
    pub uptime_sec: u32,
    /// When its NodeStatus last arrived (s).
    pub last_seen: f64,
    /// Whether its GetNodeInfo was asked.
    #[serde(skip)]
    asked: bool,
}

/// One node in a cycle's summary (telemetry, `hil monitor`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct NodeBrief {
    /// Node ID.
    pub id: u8,
    /// Its name (GetNodeInfo), cut to 32 bytes.
    pub name: BoundedText<32>,
    /// `NodeStatus.health`.
    pub health: u8,
    /// `NodeStatus.mode`.
    pub mode: u8,
    /// `NodeStatus.uptime_sec`.
    pub uptime_sec: u32,
    /// Seconds since its NodeStatus last arrived.
    pub age_s: f32,
    /// Online (heard within the offline timeout), healthy and operational.
    pub ok: bool,
}

/// The first nodes heard, for telemetry (copied every cycle: no allocation).
pub type NodeSummary = BoundedVec<NodeBrief, 8>;

/// The nodes heard on the bus (at most 127, a fixed table).
#[derive(Debug, Clone)]
pub struct NodeTable {
    entries: Box<[Option<NodeEntry>; 128]>,
}

impl Default for NodeTable {
    fn default() -> Self {
        Self {
            entries: Box::new([None; 128]),
        }
    }
}

impl NodeTable {
    /// A node's entry.
    pub fn get(&self, id: u8) -> Option<&NodeEntry> {
        self.entries.get(usize::from(id)).and_then(|e| e.as_ref())
    }

    /// Every node heard, by ID.
    pub fn iter(&self) -> impl Iterator<Item = &NodeEntry> {
        self.entries.iter().flatten()
    }

    /// Whether node `id` is online and healthy at `now`: its NodeStatus
    /// heard within the offline timeout, health OK and mode operational.
    pub fn healthy(&self, id: u8, now: f64) -> bool {
        self.get(id).is_some_and(|e| {
            now - e.last_seen <= protocol::NodeStatus::OFFLINE_TIMEOUT
                && e.health == protocol::NodeStatus::HEALTH_OK
                && e.mode == protocol::NodeStatus::MODE_OPERATIONAL
        })
    }

    fn update(&mut self, id: u8, st: &protocol::NodeStatus, now: f64) {
        if let Some(slot) = self.entries.get_mut(usize::from(id)) {
            let e = slot.get_or_insert(NodeEntry {
                id,
                name: BoundedText::default(),
                health: 0,
                mode: 0,
                uptime_sec: 0,
                last_seen: now,
                asked: false,
            });
            e.health = st.health;
            e.mode = st.mode;
            e.uptime_sec = st.uptime_sec;
            e.last_seen = now;
        }
    }
}

/// Which end of the bus this link is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The gateway: commands out, sensors and feedback in.
    Gateway,
    /// The plant: the airframe's servo, ESC and sensor nodes.
    Plant,
}

/// What a plant-side link emulates of the airframe's nodes, and which
/// hardware it listens to: the whole airframe ([`Emulation::ALL`]), the
/// plant of a HIL bench (everything but the hardware, whose reports it
/// hears), or `hil servos`' stand-ins (some servos, nothing else).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emulation {
    /// The servos emulated (bit = bus order).
    pub surfaces: u8,
    /// The ESC is emulated.
    pub esc: bool,
    /// The sensor nodes are emulated.
    pub sensors: bool,
    /// The hardware whose `actuator.Status` and `esc.Status` are taken in.
    pub heard: Hardware,
}

impl Emulation {
    /// Every node: the all-emulated plant.
    pub const ALL: Emulation = Emulation {
        surfaces: 0b1111,
        esc: true,
        sensors: true,
        heard: Hardware::NONE,
    };

    /// The plant of a HIL bench whose devices `hw` are hardware.
    pub fn plant(hw: Hardware) -> Self {
        Self {
            surfaces: !hw.surfaces & 0b1111,
            esc: !hw.esc,
            sensors: true,
            heard: hw,
        }
    }

    /// `hil servos`: the servos of `surfaces` and nothing else.
    pub fn servos(surfaces: u8) -> Self {
        Self {
            surfaces: surfaces & 0b1111,
            esc: false,
            sensors: false,
            heard: Hardware::NONE,
        }
    }
}

/// The plant side's subscriptions, by node ID (bit per node).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct Subscriptions {
    /// Nodes whose GetNodeInfo requests are answered (emulated here).
    emulated: u128,
    /// Hardware servo nodes whose `actuator.Status` is taken.
    servo_status: u128,
    /// The hardware ESC's node, whose `esc.Status` is taken.
    esc_status: u128,
    /// The gateway's setpoints are taken (the plant, not `hil servos`).
    setpoints: bool,
}

/// Node `id`'s bit in a set of nodes (bit per node ID).
fn node_bit(id: u8) -> u128 {
    1u128 << (id & 0x7F)
}

/// The frames per second a link of `role` that emulates and hears what
/// `e` says expects in: the plant (and `hil servos`) the gateway's
/// transfers and the hardware's reports, the gateway everything else.
fn expected_rx_rate(role: Role, setup: &DroneCanSetup, e: &Emulation) -> f64 {
    setup.frames_per_s(|name| {
        name == protocol::NodeStatus::NAME
            || match role {
                Role::Gateway => !GATEWAY_SENDS.contains(&name),
                Role::Plant => {
                    GATEWAY_SENDS.contains(&name)
                        || (e.heard.surfaces != 0 && name == actuator::Status::NAME)
                        || (e.heard.esc && name == esc::Status::NAME)
                }
            }
    })
}

impl Subscriptions {
    fn of(setup: &DroneCanSetup, e: &Emulation) -> Self {
        let bit = node_bit;
        let mut s = Self::default();
        for surf in Surface::ALL {
            let id = setup.servos[surf.index()].node_id;
            if e.surfaces & (1 << surf.index()) != 0 {
                s.emulated |= bit(id);
            }
            if e.heard.surface(surf) {
                s.servo_status |= bit(id);
            }
        }
        if e.esc {
            s.emulated |= bit(setup.esc.node_id);
        }
        if e.heard.esc {
            s.esc_status |= bit(setup.esc.node_id);
        }
        if e.sensors {
            s.setpoints = true;
            let n = setup.sensors;
            for id in [n.node_id, n.gnss(), n.air_data()] {
                s.emulated |= bit(id);
            }
        }
        s
    }

    fn has(mask: u128, id: u8) -> bool {
        mask & node_bit(id) != 0
    }
}

/// A transmit schedule slot.
#[derive(Debug, Clone, Copy)]
struct Due {
    next: f64,
    period: f64,
}

impl Due {
    fn new(rate: f64, phase: f64) -> Self {
        Self {
            next: phase,
            period: 1.0 / rate,
        }
    }
    /// Whether it is due at `now` (then schedules the next one).
    fn take(&mut self, now: f64) -> bool {
        if now + 1e-9 < self.next {
            return false;
        }
        self.next += self.period;
        if self.next < now {
            self.next = now + self.period;
        }
        true
    }
}

/// Transfer-ID counters, one per (source node, data type).
#[derive(Debug, Clone, Default)]
struct TransferIds {
    ids: Vec<(u8, u16, u8)>,
}

impl TransferIds {
    fn with_capacity(n: usize) -> Self {
        Self {
            ids: Vec::with_capacity(n),
        }
    }
    fn next(&mut self, node: u8, type_id: u16) -> u8 {
        if let Some(e) = self.ids.iter_mut().find(|e| e.0 == node && e.1 == type_id) {
            e.2 = (e.2 + 1) & 0x1F;
            return e.2;
        }
        if self.ids.len() < self.ids.capacity() {
            self.ids.push((node, type_id, 0));
        }
        0
    }
}

/// A GetNodeInfo request waiting for its response.
#[derive(Debug, Clone, Copy, Default)]
struct Pending {
    /// Who asked.
    from: u8,
    /// Which of our nodes was asked.
    to: u8,
    transfer_id: u8,
}

/// What this link counts beyond [`RxStats`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct DroneCanStats {
    /// The reassembler's counters.
    pub rx: RxCounters,
    /// Transfers that did not decode as their type.
    pub decode_errors: u64,
    /// Command entries for no known actuator, or not of type POSITION.
    pub foreign_commands: u64,
    /// GetNodeInfo requests answered.
    pub node_info_served: u64,
    /// Measurements dropped for a NaN or infinite value (or an attitude
    /// quaternion far from unit length): the whole transfer is not taken.
    pub non_finite: u64,
    /// Servo status for a configured actuator from another node than its
    /// servo's (a wrong node ID in the profile, or a second servo).
    pub foreign_source: u64,
}

/// The node a measurement type must come from (gateway side).
fn source_of(setup: &DroneCanSetup, t: u16) -> Option<u8> {
    match t {
        ahrs::Solution::ID => Some(setup.sensors.node_id),
        gnss::Fix2::ID => Some(setup.sensors.gnss()),
        air_data::TrueAirspeed::ID
        | air_data::IndicatedAirspeed::ID
        | air_data::StaticPressure::ID => Some(setup.sensors.air_data()),
        esc::Status::ID => Some(setup.esc.node_id),
        _ => None,
    }
}

/// Which transfers a node of `role` decodes, by their signature.
fn subscribed(
    role: Role,
    setup: &DroneCanSetup,
    subs: &Subscriptions,
    h: &TransferHeader,
) -> Option<u64> {
    use TransferKind::*;
    let t = h.data_type_id;
    let plant_node = |id: u8| Subscriptions::has(subs.emulated, id);
    let info = t == protocol::GetNodeInfoRequest::ID;
    match (role, h.kind) {
        (_, Message) if t == protocol::NodeStatus::ID => Some(protocol::NodeStatus::SIGNATURE),
        // sensors and ESC telemetry only from their own nodes: another
        // node's air data must not steer the aircraft
        (Role::Gateway, Message) if source_of(setup, t).is_some_and(|n| n != h.source_node) => None,
        (Role::Gateway, Message) => match t {
            ahrs::Solution::ID => Some(ahrs::Solution::SIGNATURE),
            gnss::Fix2::ID => Some(gnss::Fix2::SIGNATURE),
            air_data::TrueAirspeed::ID => Some(air_data::TrueAirspeed::SIGNATURE),
            air_data::IndicatedAirspeed::ID => Some(air_data::IndicatedAirspeed::SIGNATURE),
            air_data::StaticPressure::ID => Some(air_data::StaticPressure::SIGNATURE),
            actuator::Status::ID => Some(actuator::Status::SIGNATURE),
            esc::Status::ID => Some(esc::Status::SIGNATURE),
            _ => None,
        },
        (Role::Plant, Message) => match t {
            actuator::ArrayCommand::ID => Some(actuator::ArrayCommand::SIGNATURE),
            // the gateway's setpoints, for the plant's truth judge
            debug::KeyValue::ID if h.source_node == setup.node_id && subs.setpoints => {
                Some(debug::KeyValue::SIGNATURE)
            }
            // a HIL bench's hardware reports, from its own nodes only
            actuator::Status::ID if Subscriptions::has(subs.servo_status, h.source_node) => {
                Some(actuator::Status::SIGNATURE)
            }
            esc::Status::ID if Subscriptions::has(subs.esc_status, h.source_node) => {
                Some(esc::Status::SIGNATURE)
            }
            esc::RawCommand::ID => Some(esc::RawCommand::SIGNATURE),
            safety::ArmingStatus::ID => Some(safety::ArmingStatus::SIGNATURE),
            _ => None,
        },
        (Role::Gateway, Request { dest } | Response { dest }) if info && dest == setup.node_id => {
            Some(protocol::GetNodeInfoRequest::SIGNATURE)
        }
        (Role::Plant, Request { dest }) if info && plant_node(dest) => {
            Some(protocol::GetNodeInfoRequest::SIGNATURE)
        }
        _ => None,
    }
}

/// Channel values ↔ DroneCAN transfers for one role.
pub struct DroneCanLink {
    role: Role,
    setup: DroneCanSetup,
    reasm: Reassembler,
    w: BitWriter,
    payload: Box<[u8; MAX_PAYLOAD]>,
    tids: TransferIds,
    nodes: NodeTable,
    stats: RxStats,
    dc: DroneCanStats,
    pending: BoundedVec<Pending, 8>,
    /// Gateway: command, ESC command, arming status, node status.
    /// Plant: servo status, ESC status, AHRS, GNSS, air data, node status.
    due: [Due; 6],
    armed_sent: Option<bool>,
    /// Plant: nodes whose heartbeat is silenced (bit per node ID).
    silent: u128,
    expected_rate: f64,
    /// When the link first ran (s, its clock): uptimes count from here.
    started: Option<f64>,
    /// Plant: home's altitude AMSL, where the static pressure is the ISA's.
    home_alt_amsl: f64,
    /// Gateway: the ground's pressure altitude (sum and count of the first
    /// readings); the barometric altitude is above it.
    baro_ground: (f64, u32),
    /// The latest time it ran.
    last_now: f64,
    /// Plant: the transmit schedule's clock (physics ticks × dt: it runs
    /// before launch too, when the simulated time stands still).
    clock: f64,
    /// Plant: what it emulates and hears ([`Emulation`]).
    emulation: Emulation,
    subs: Subscriptions,
    /// Plant of a HIL bench: the simulated motor's throttle from the
    /// gateway's entry (−1: disarmed) and how many entries came.
    sim_throttle: (f64, u64),
    /// Plant: the gateway's bank setpoint and leg-and-phase code as they
    /// arrive, and the complete set once the elevation setpoint came
    /// (taken once). Gateway: the code last sent, and sets since.
    setpoints: (f64, f64, Option<GatewaySetpoints>),
    setpoint_code: (f64, u32),
}

impl DroneCanLink {
    /// The link of `role` for `setup`.
    pub fn new(role: Role, setup: DroneCanSetup, home_alt_amsl: f64) -> Self {
        let r = setup.rates;
        let due = match role {
            Role::Gateway => [
                Due::new(r.command, 0.0),
                Due::new(r.esc_command, 0.0),
                Due::new(ARMING_STATUS_HZ, 0.0),
                Due::new(NODE_STATUS_HZ, 0.0),
                Due::new(1.0, 0.0),
                Due::new(1.0, 0.0),
            ],
            Role::Plant => [
                // first transmissions spread over the ticks (ms), as the
                // DBC plant spreads its messages: AHRS 1 ms after the
                // tick the control cycle starts on, then feedback, air
                // data and GNSS
                Due::new(r.servo_status, 0.003),
                Due::new(r.esc_status, 0.007),
                Due::new(r.ahrs, 0.001),
                Due::new(r.gnss, 0.010),
                Due::new(r.air_data, 0.008),
                Due::new(NODE_STATUS_HZ, 0.0),
            ],
        };
        let expected_rate = expected_rx_rate(role, &setup, &Emulation::ALL);
        Self {
            role,
            setup,
            reasm: Reassembler::new(),
            w: BitWriter::new(),
            payload: Box::new([0; MAX_PAYLOAD]),
            tids: TransferIds::with_capacity(64),
            nodes: NodeTable::default(),
            stats: RxStats::default(),
            dc: DroneCanStats::default(),
            pending: BoundedVec::new(),
            due,
            armed_sent: None,
            silent: 0,
            expected_rate,
            started: None,
            last_now: 0.0,
            clock: 0.0,
            home_alt_amsl,
            baro_ground: (0.0, 0),
            emulation: Emulation::ALL,
            subs: Subscriptions::of(&setup, &Emulation::ALL),
            sim_throttle: (-1.0, 0),
            setpoints: (f64::NAN, f64::NAN, None),
            setpoint_code: (f64::NAN, 0),
        }
    }

    /// Plant: the gateway's latest complete setpoints, once.
    pub fn take_setpoints(&mut self) -> Option<GatewaySetpoints> {
        self.setpoints.2.take()
    }

    /// Plant: emulates only what `e` says, and hears the hardware it
    /// names (a HIL bench's plant, or `hil servos`).
    pub fn set_emulation(&mut self, e: Emulation) {
        self.emulation = e;
        self.subs = Subscriptions::of(&self.setup, &e);
        self.expected_rate = expected_rx_rate(self.role, &self.setup, &e);
    }

    /// Plant of a HIL bench: the simulated motor's throttle as the
    /// gateway's latest entry said (−1: the gateway disarmed), and how many
    /// entries have come (a new one is a new count, whatever its stamp).
    pub fn sim_throttle(&self) -> (f64, u64) {
        self.sim_throttle
    }

    /// The setup.
    pub fn setup(&self) -> &DroneCanSetup {
        &self.setup
    }

    /// Receive statistics in the DBC codec's terms: CRC errors as E2E CRC
    /// errors, repeated transfer IDs as repeated counters, toggle errors,
    /// missing start frames and abandoned transfers as wrong sequences.
    pub fn stats(&self) -> &RxStats {
        &self.stats
    }

    /// DroneCAN's own counters.
    pub fn dronecan_stats(&self) -> &DroneCanStats {
        &self.dc
    }

    /// The nodes heard.
    pub fn nodes(&self) -> &NodeTable {
        &self.nodes
    }

    /// Frames per second expected in.
    pub fn expected_rx_rate(&self) -> f64 {
        self.expected_rate
    }

    /// Counts a receive cycle that hit its frame budget.
    pub fn note_budget_exhausted(&mut self) {
        self.stats.budget_exhausted += 1;
    }

    /// Plant: silences (or restores) node `id`'s heartbeat.
    pub fn set_heartbeat(&mut self, id: u8, on: bool) {
        let bit = node_bit(id);
        if on {
            self.silent &= !bit;
        } else {
            self.silent |= bit;
        }
    }

    fn is_silent(&self, id: u8) -> bool {
        Subscriptions::has(self.silent, id)
    }

    /// Whether the ESC's node is online, healthy and operational (gateway).
    pub fn esc_ok(&self, now: f64) -> bool {
        self.nodes.healthy(self.setup.esc.node_id, now)
    }

    /// Bit per surface whose servo node is offline, unhealthy or not
    /// operational (gateway).
    pub fn node_faults(&self, now: f64) -> u8 {
        Surface::ALL.iter().fold(0u8, |m, s| {
            let id = self.setup.servos[s.index()].node_id;
            m | (u8::from(!self.nodes.healthy(id, now)) << s.index())
        })
    }

    /// Offers one received frame; a completed transfer updates `out`.
    pub fn receive(&mut self, rx: &RxFrame, out: &mut ChannelValues) -> RxOutcome {
        self.stats.frames += 1;
        let f = CanFrame::new(rx.frame.id, rx.frame.payload());
        let before = *self.reasm.counters();
        let (role, setup, subs) = (self.role, self.setup, self.subs);
        let done = self
            .reasm
            .push(&f, rx.frame.extended, rx.time, |h| {
                subscribed(role, &setup, &subs, h)
            })
            .map(|t| {
                let n = t.payload.len().min(MAX_PAYLOAD);
                self.payload[..n].copy_from_slice(&t.payload[..n]);
                (t.header, t.transfer_id, n)
            });
        let after = *self.reasm.counters();
        self.dc.rx = after;
        let e = &mut self.stats.e2e;
        e.crc_error += after.crc_errors - before.crc_errors;
        e.repeated += after.repeated_transfer_id - before.repeated_transfer_id;
        e.wrong_sequence += (after.toggle_errors - before.toggle_errors)
            + (after.missing_start - before.missing_start)
            + (after.incomplete - before.incomplete)
            + (after.too_long - before.too_long);
        if after.unknown_type > before.unknown_type || after.not_dronecan > before.not_dronecan {
            self.stats.ignored += 1;
            return RxOutcome::Ignored(0);
        }
        let Some((header, transfer_id, n)) = done else {
            return if after.errors() > before.errors() {
                RxOutcome::E2eRejected
            } else {
                RxOutcome::Partial
            };
        };
        let ok = self.apply(&header, transfer_id, n, rx.time, out);
        if ok {
            self.stats.accepted += 1;
            // heartbeats and node information carry no channel
            if header.kind.is_service() || header.data_type_id == protocol::NodeStatus::ID {
                return RxOutcome::Ignored(0);
            }
            RxOutcome::Accepted(usize::from(header.data_type_id))
        } else {
            self.dc.decode_errors += 1;
            self.stats.wrong_length += 1;
            RxOutcome::WrongLength
        }
    }

    /// A completed transfer into channel values (or the node table).
    /// Non-finite values (DSDL's "unknown") are not taken: the channel
    /// keeps its last value and its age, so a sensor that reports NaN
    /// times out like a silent one.
    fn apply(
        &mut self,
        h: &TransferHeader,
        transfer_id: u8,
        n: usize,
        now: f64,
        out: &mut ChannelValues,
    ) -> bool {
        if h.kind.is_service() {
            return self.apply_service(h, transfer_id, n);
        }
        let t = h.data_type_id;
        if t == protocol::NodeStatus::ID {
            return match protocol::NodeStatus::decode(&self.payload[..n]) {
                Ok(st) => {
                    self.nodes.update(h.source_node, &st, now);
                    true
                }
                Err(_) => false,
            };
        }
        match self.role {
            Role::Gateway => self.apply_measurement(h, n, now, out),
            // a HIL bench's hardware reports (the subscriptions took them
            // only from the hardware's nodes)
            Role::Plant if t == actuator::Status::ID || t == esc::Status::ID => {
                self.apply_measurement(h, n, now, out)
            }
            Role::Plant if t == debug::KeyValue::ID => self.apply_setpoint(n),
            Role::Plant => self.apply_command(t, n, now, out),
        }
    }

    /// GetNodeInfo: a request to answer, or a response naming a node.
    fn apply_service(&mut self, h: &TransferHeader, transfer_id: u8, n: usize) -> bool {
        let p = &self.payload[..n];
        match h.kind {
            TransferKind::Request { dest } => {
                if protocol::GetNodeInfoRequest::decode(p).is_err() {
                    return false;
                }
                if h.source_node == 0 {
                    return true; // anonymous nodes make no service calls
                }
                self.pending.push(Pending {
                    from: h.source_node,
                    to: dest,
                    transfer_id,
                });
                true
            }
            _ => match protocol::GetNodeInfoResponse::decode(p) {
                Ok(r) => {
                    if let Some(Some(e)) = self.nodes.entries.get_mut(usize::from(h.source_node)) {
                        e.name = r.name;
                    }
                    true
                }
                Err(_) => false,
            },
        }
    }

    /// The gateway's side: sensors, servo and ESC feedback. A transfer
    /// with a NaN or infinite measurement (or a quaternion that is no
    /// attitude) is not taken at all, so its channels age and time out.
    fn apply_measurement(
        &mut self,
        h: &TransferHeader,
        n: usize,
        now: f64,
        out: &mut ChannelValues,
    ) -> bool {
        use Channel::*;
        let p = &self.payload[..n];
        macro_rules! dec {
            ($ty:ty) => {
                match <$ty>::decode(p) {
                    Ok(v) => v,
                    Err(_) => return false,
                }
            };
        }
        let ok = match h.data_type_id {
            ahrs::Solution::ID => take_solution(&dec!(ahrs::Solution), now, out),
            gnss::Fix2::ID => {
                let g = dec!(gnss::Fix2);
                if g.status < gnss::Fix2::STATUS_3D_FIX {
                    return true; // no fix: nothing to take
                }
                take_fix(&g, now, out)
            }
            air_data::TrueAirspeed::ID => {
                let v = dec!(air_data::TrueAirspeed).true_airspeed;
                v.is_finite() && {
                    out.set(AirTas, f64::from(v), now);
                    true
                }
            }
            air_data::IndicatedAirspeed::ID => {
                let v = dec!(air_data::IndicatedAirspeed).indicated_airspeed;
                v.is_finite() && {
                    out.set(AirIas, f64::from(v), now);
                    true
                }
            }
            air_data::StaticPressure::ID => {
                let v = f64::from(dec!(air_data::StaticPressure).static_pressure);
                v.is_finite() && v > 0.0 && {
                    let alt = self.baro_altitude(v);
                    out.set(BaroAlt, alt, now);
                    true
                }
            }
            actuator::Status::ID => {
                let s = dec!(actuator::Status);
                match self.actuator_index(s.actuator_id) {
                    Some(i) if self.setup.servos[i].node_id != h.source_node => {
                        self.dc.foreign_source += 1;
                        true
                    }
                    Some(i) => {
                        s.position.is_finite() && {
                            out.set(Surface::ALL[i].position(), f64::from(s.position), now);
                            true
                        }
                    }
                    None => true,
                }
            }
            esc::Status::ID => {
                let s = dec!(esc::Status);
                if s.esc_index == self.setup.esc.index {
                    out.set(EscRpm, f64::from(s.rpm), now);
                    if s.current.is_finite() {
                        out.set(EscCurrent, f64::from(s.current), now);
                    }
                    // an ESC reports its supply: the battery's voltage
                    if s.voltage.is_finite() && s.voltage > 0.0 {
                        out.set(BatteryVoltage, f64::from(s.voltage), now);
                    }
                }
                true
            }
            _ => return false,
        };
        if !ok {
            self.dc.non_finite += 1;
        }
        true
    }

    /// The barometric altitude above home of a static pressure: the ISA
    /// pressure altitude less the ground's, averaged over the first
    /// readings (the aircraft stands at home when the gateway starts, as
    /// PX4 and ArduPilot zero the baro at power-up), or, with
    /// `baro_reference = "isa"`, less home's altitude AMSL.
    fn baro_altitude(&mut self, p: f64) -> f64 {
        const GROUND_SAMPLES: u32 = 10;
        let h = altitude_of_pressure(p);
        if self.setup.sensors.baro_reference == crate::profile::dronecan::BaroReference::Isa {
            return h - self.home_alt_amsl;
        }
        let (sum, n) = &mut self.baro_ground;
        if *n < GROUND_SAMPLES {
            *sum += h;
            *n += 1;
        }
        h - *sum / f64::from(*n)
    }

    /// The plant's side: one of the gateway's setpoint values
    /// ([`SETPOINT_KEYS`]); the last of a set completes it.
    fn apply_setpoint(&mut self, n: usize) -> bool {
        let Ok(kv) = debug::KeyValue::decode(&self.payload[..n]) else {
            return false;
        };
        let v = f64::from(kv.value);
        match kv.key.0.as_slice() {
            b"rsp" => self.setpoints.0 = v,
            b"lgp" if v.is_finite() && v >= 0.0 => self.setpoints.1 = v,
            // the elevation setpoint completes a set, once a leg is known
            b"psp" if self.setpoints.1.is_finite() => {
                let code = self.setpoints.1 as u32;
                self.setpoints.2 = Some(GatewaySetpoints {
                    roll_sp: self.setpoints.0,
                    pitch_sp: v,
                    leg: (code & 0xFF) as u8,
                    phase: ((code >> 8) & 0xFF) as u8,
                });
            }
            _ => {}
        }
        true
    }

    /// Gateway: its bank and elevation setpoints (rad), mission leg and
    /// phase, as `debug.KeyValue` of one frame each ([`SETPOINT_KEYS`]):
    /// the DroneCAN counterpart of `GW_SETPOINTS`, from which the bench's
    /// plant judges J from its truth. The leg and phase go first, when
    /// they change and every tenth set (they change a few times a flight);
    /// the elevation setpoint last completes the set.
    pub fn send_setpoints(&mut self, sp: &GatewaySetpoints, port: &mut impl CanPort, now: f64) {
        let code = f64::from(u32::from(sp.phase) << 8 | u32::from(sp.leg));
        let (last, sets) = self.setpoint_code;
        let with_code = code != last || sets.is_multiple_of(SETPOINT_CODE_EVERY);
        self.setpoint_code = (code, sets.wrapping_add(1));
        let values = [code, sp.roll_sp, sp.pitch_sp];
        for (k, (key, value)) in SETPOINT_KEYS.into_iter().zip(values).enumerate() {
            if k == 0 && !with_code {
                continue;
            }
            let kv = debug::KeyValue {
                value: value as f32,
                key: BoundedText::new(key),
            };
            self.send(
                &kv,
                TransferKind::Message,
                PRIO_STATUS,
                self.setup.node_id,
                port,
                now,
            );
        }
    }

    /// The plant's side: servo and ESC commands, arming.
    fn apply_command(&mut self, t: u16, n: usize, now: f64, out: &mut ChannelValues) -> bool {
        use Channel::*;
        let p = &self.payload[..n];
        match t {
            actuator::ArrayCommand::ID => {
                let Ok(a) = actuator::ArrayCommand::decode(p) else {
                    return false;
                };
                for c in a.commands.as_slice() {
                    let emulated = |i: usize| self.emulation.surfaces & (1 << i) != 0;
                    match self.actuator_index(c.actuator_id) {
                        Some(i)
                            if emulated(i)
                                && c.command_type == actuator::Command::COMMAND_TYPE_POSITION
                                && c.command_value.is_finite() =>
                        {
                            out.set(Surface::ALL[i].command(), f64::from(c.command_value), now);
                        }
                        // another node's servo (a HIL bench's hardware)
                        Some(i) if !emulated(i) => {}
                        None if c.actuator_id == self.setup.sim_throttle_actuator_id
                            && self.setup.hil
                            && c.command_type == actuator::Command::COMMAND_TYPE_UNITLESS
                            && c.command_value.is_finite() =>
                        {
                            self.sim_throttle = (
                                f64::from(c.command_value).clamp(-1.0, 1.0),
                                self.sim_throttle.1 + 1,
                            );
                        }
                        _ => self.dc.foreign_commands += 1,
                    }
                }
            }
            esc::RawCommand::ID => {
                let Ok(r) = esc::RawCommand::decode(p) else {
                    return false;
                };
                if let Some(&c) = r.cmd.as_slice().get(usize::from(self.setup.esc.index)) {
                    let v = f64::from(c.max(0)) / f64::from(esc::RawCommand::MAX);
                    out.set(CmdThrottle, v, now);
                }
            }
            safety::ArmingStatus::ID => {
                let Ok(a) = safety::ArmingStatus::decode(p) else {
                    return false;
                };
                let armed = a.status == safety::ArmingStatus::STATUS_FULLY_ARMED;
                out.set(CmdEscArm, f64::from(u8::from(armed)), now);
            }
            _ => return false,
        }
        true
    }

    fn actuator_index(&self, id: u8) -> Option<usize> {
        self.setup.servos.iter().position(|s| s.actuator_id == id)
    }

    fn send<T: DsdlType>(
        &mut self,
        v: &T,
        kind: TransferKind,
        prio: u8,
        src: u8,
        port: &mut impl CanPort,
        now: f64,
    ) {
        let tid = match kind {
            TransferKind::Response { .. } => 0,
            _ => self.tids.next(src, T::ID),
        };
        self.send_tid(v, kind, prio, src, tid, port, now);
    }

    #[allow(clippy::too_many_arguments)]
    fn send_tid<T: DsdlType>(
        &mut self,
        v: &T,
        kind: TransferKind,
        prio: u8,
        src: u8,
        tid: u8,
        port: &mut impl CanPort,
        now: f64,
    ) {
        let h = TransferHeader {
            priority: prio,
            data_type_id: T::ID,
            kind,
            source_node: src,
        };
        v.encode(&mut self.w);
        for_each_frame(&h, tid, self.w.bytes(), T::SIGNATURE, |f| {
            port.send(&dbc::Frame::new(f.id, true, f.payload()), now);
        });
    }

    /// The nodes heard, as of the latest cycle (the first 8 by ID).
    pub fn summary(&self) -> NodeSummary {
        let mut v = NodeSummary::new();
        for e in self.nodes.iter() {
            v.push(NodeBrief {
                id: e.id,
                name: BoundedText(BoundedVec::from_slice(e.name.0.as_slice())),
                health: e.health,
                mode: e.mode,
                uptime_sec: e.uptime_sec,
                age_s: (self.last_now - e.last_seen) as f32,
                ok: self.nodes.healthy(e.id, self.last_now),
            });
        }
        v
    }

    fn node_status(&self, now: f64, health: u8, mode: u8, code: u16) -> protocol::NodeStatus {
        protocol::NodeStatus {
            uptime_sec: (now - self.started.unwrap_or(now)).max(0.0) as u32,
            health,
            mode,
            sub_mode: 0,
            vendor_specific_status_code: code,
        }
    }

    fn serve_node_info(&mut self, port: &mut impl CanPort, now: f64, health: u8, mode: u8) {
        for k in 0..self.pending.len() {
            let p = self.pending.as_slice()[k];
            let mut name = BoundedText::<80>::new(match (self.role, p.to) {
                (Role::Gateway, _) => "org.hil.gateway",
                // `hil servos`' stand-ins for a HIL bench's servo nodes
                (Role::Plant, _) if !self.emulation.sensors => "org.hil.servos.node",
                (Role::Plant, id) if self.setup.servos.iter().any(|s| s.node_id == id) => {
                    "org.hil.plant.servo"
                }
                (Role::Plant, id) if id == self.setup.esc.node_id => "org.hil.plant.esc",
                (Role::Plant, id) if id == self.setup.sensors.node_id => "org.hil.plant.sensors",
                (Role::Plant, id) if id == self.setup.sensors.gnss() => "org.hil.plant.gnss",
                (Role::Plant, _) => "org.hil.plant.air_data",
            });
            if self.role == Role::Plant && self.setup.servos.iter().any(|s| s.node_id == p.to) {
                for d in [p.to / 100, (p.to / 10) % 10, p.to % 10] {
                    name.0.push(b'0' + d);
                }
            }
            let r = protocol::GetNodeInfoResponse {
                status: self.node_status(now, health, mode, 0),
                software_version: protocol::SoftwareVersion {
                    major: 0,
                    minor: 1,
                    ..Default::default()
                },
                hardware_version: protocol::HardwareVersion {
                    unique_id: [p.to; 16],
                    ..Default::default()
                },
                name,
            };
            let kind = TransferKind::Response { dest: p.from };
            self.send_tid(&r, kind, PRIO_SERVICE, p.to, p.transfer_id, port, now);
            self.dc.node_info_served += 1;
        }
        self.pending.clear();
    }

    /// Gateway, every cycle: NodeStatus (1 Hz, `health` and `mode`, the
    /// vendor code carrying `code`), ArmingStatus (2 Hz), GetNodeInfo
    /// answers, and one GetNodeInfo request to a node not asked yet.
    pub fn tick_gateway(
        &mut self,
        port: &mut impl CanPort,
        now: f64,
        health: u8,
        mode: u8,
        code: u16,
    ) {
        self.started.get_or_insert(now);
        self.last_now = now;
        if self.due[3].take(now) {
            let st = self.node_status(now, health, mode, code);
            self.send(
                &st,
                TransferKind::Message,
                PRIO_NODE,
                self.setup.node_id,
                port,
                now,
            );
        }
        if self.due[2].take(now) {
            let armed = self.armed_sent.unwrap_or(false);
            self.send_arming(armed, port, now);
        }
        self.serve_node_info(port, now, health, mode);
        let ask = self.nodes.iter().find(|e| !e.asked).map(|e| e.id);
        if let Some(id) = ask {
            if let Some(Some(e)) = self.nodes.entries.get_mut(usize::from(id)) {
                e.asked = true;
            }
            let req = protocol::GetNodeInfoRequest {};
            self.send(
                &req,
                TransferKind::Request { dest: id },
                PRIO_SERVICE,
                self.setup.node_id,
                port,
                now,
            );
        }
    }

    fn send_arming(&mut self, armed: bool, port: &mut impl CanPort, now: f64) {
        let a = safety::ArmingStatus {
            status: if armed {
                safety::ArmingStatus::STATUS_FULLY_ARMED
            } else {
                safety::ArmingStatus::STATUS_DISARMED
            },
        };
        self.armed_sent = Some(armed);
        self.send(
            &a,
            TransferKind::Message,
            PRIO_STATUS,
            self.setup.node_id,
            port,
            now,
        );
    }

    /// Gateway: the servo commands (`cmd.*` channels, rad) as one
    /// ArrayCommand, the throttle as RawCommand, each at its rate, and
    /// ArmingStatus at once when `cmd.esc_arm` changes. `now_all`: send
    /// everything now (the disarm). In a HIL session the simulated motor's
    /// `sim_throttle` (0..1; negative: the gateway is disarmed) goes with the RawCommand as an
    /// ArrayCommand of one UNITLESS entry, actuator ID
    /// `sim_throttle_actuator_id`: standard types, and no real node acts
    /// on an ID no actuator has.
    pub fn send_commands(
        &mut self,
        v: &ChannelValues,
        sim_throttle: f64,
        port: &mut impl CanPort,
        now: f64,
        now_all: bool,
    ) {
        let armed = v.get(Channel::CmdEscArm) > 0.5;
        if self.armed_sent != Some(armed) || now_all {
            self.send_arming(armed, port, now);
        }
        let cmd_due = self.due[0].take(now);
        if cmd_due || now_all {
            let mut a = actuator::ArrayCommand::default();
            for s in Surface::ALL {
                a.commands.push(actuator::Command {
                    actuator_id: self.setup.servos[s.index()].actuator_id,
                    command_type: actuator::Command::COMMAND_TYPE_POSITION,
                    command_value: v.get(s.command()) as f32,
                });
            }
            self.send(
                &a,
                TransferKind::Message,
                PRIO_COMMAND,
                self.setup.node_id,
                port,
                now,
            );
        }
        let esc_due = self.due[1].take(now);
        if esc_due || now_all {
            let mut r = esc::RawCommand::default();
            let throttle = if armed {
                v.get(Channel::CmdThrottle)
            } else {
                0.0
            };
            let raw = (throttle.clamp(0.0, 1.0) * f64::from(esc::RawCommand::MAX)).round() as i16;
            for i in 0..=self.setup.esc.index {
                r.cmd.push(if i == self.setup.esc.index { raw } else { 0 });
            }
            self.send(
                &r,
                TransferKind::Message,
                PRIO_COMMAND,
                self.setup.node_id,
                port,
                now,
            );
            if self.setup.hil {
                let mut a = actuator::ArrayCommand::default();
                a.commands.push(actuator::Command {
                    actuator_id: self.setup.sim_throttle_actuator_id,
                    command_type: actuator::Command::COMMAND_TYPE_UNITLESS,
                    command_value: if sim_throttle < 0.0 {
                        -1.0
                    } else {
                        sim_throttle.min(1.0) as f32
                    },
                });
                // bench traffic, not a command to any node: below the
                // commands' priority (a servo node may filter on it)
                self.send(
                    &a,
                    TransferKind::Message,
                    PRIO_SIM_THROTTLE,
                    self.setup.node_id,
                    port,
                    now,
                );
            }
        }
    }

    /// Plant: whether servo feedback goes out at schedule time `clock`
    /// (sample it first).
    pub fn feedback_due(&self, clock: f64) -> bool {
        clock + 1e-9 >= self.due[0].next
    }

    /// Plant: whether anything goes out at schedule time `clock`.
    pub fn anything_due(&self, clock: f64) -> bool {
        self.due.iter().any(|d| clock + 1e-9 >= d.next) || !self.pending.is_empty()
    }

    /// Plant, every physics step: what is due at schedule time `clock` of
    /// the emulated nodes' transfers from the channel values in `v`
    /// (sensors in SI, servo feedback positions in rad; a servo whose
    /// `valid` bit is clear stays silent), their heartbeats, and
    /// GetNodeInfo answers, stamped `now`. `feedback_due` tells the caller
    /// whether to sample servo feedback before the call.
    pub fn publish_plant(
        &mut self,
        v: &ChannelValues,
        valid: u8,
        port: &mut impl CanPort,
        now: f64,
        clock: f64,
    ) {
        self.clock = clock;
        self.publish_feedback(v, valid, port, now, clock);
        if self.emulation.sensors {
            self.publish_sensors(v, port, now);
        }
        self.tick_nodes(port, now, clock);
    }

    /// Plant or `hil servos`, every step: the emulated nodes' heartbeats
    /// (when due at schedule time `clock`) and GetNodeInfo answers.
    pub fn tick_nodes(&mut self, port: &mut impl CanPort, now: f64, clock: f64) {
        self.started.get_or_insert(now);
        self.last_now = now;
        self.clock = clock;
        let (ok, op) = (
            protocol::NodeStatus::HEALTH_OK,
            protocol::NodeStatus::MODE_OPERATIONAL,
        );
        if self.due[5].take(self.clock) {
            let nodes = self.setup.plant_nodes();
            for &id in nodes.as_slice() {
                if Subscriptions::has(self.subs.emulated, id) && !self.is_silent(id) {
                    let st = self.node_status(now, ok, op, 0);
                    self.send(&st, TransferKind::Message, PRIO_NODE, id, port, now);
                }
            }
        }
        self.serve_node_info(port, now, ok, op);
    }

    /// `hil servos`: surface `s`'s servo reports `position` (as its
    /// feedback channel: rad after the profile's calibration), moving at
    /// `speed` (rad/s), at `power_pct` of its rating, from its own node.
    pub fn send_servo_status(
        &mut self,
        s: Surface,
        position: f64,
        speed: f64,
        power_pct: u8,
        port: &mut impl CanPort,
        now: f64,
    ) {
        let servo = self.setup.servos[s.index()];
        let st = actuator::Status {
            actuator_id: servo.actuator_id,
            position: position as f32,
            force: f32::NAN,
            speed: speed as f32,
            power_rating_pct: power_pct.min(100),
        };
        self.send(
            &st,
            TransferKind::Message,
            PRIO_STATUS,
            servo.node_id,
            port,
            now,
        );
    }

    /// Plant: each servo's and the ESC's status, when due.
    fn publish_feedback(
        &mut self,
        v: &ChannelValues,
        valid: u8,
        port: &mut impl CanPort,
        now: f64,
        clock: f64,
    ) {
        use Channel::*;
        let setup = self.setup;
        // a hardware servo reports for itself
        let valid = valid & self.emulation.surfaces;
        if self.due[0].take(clock) {
            for s in Surface::ALL {
                if valid & (1 << s.index()) == 0 {
                    continue;
                }
                let st = actuator::Status {
                    actuator_id: setup.servos[s.index()].actuator_id,
                    position: v.get(s.position()) as f32,
                    force: f32::NAN,
                    speed: f32::NAN,
                    power_rating_pct: actuator::Status::POWER_RATING_PCT_UNKNOWN,
                };
                let node = setup.servos[s.index()].node_id;
                self.send(&st, TransferKind::Message, PRIO_STATUS, node, port, now);
            }
        }
        if self.due[1].take(clock) && self.emulation.esc {
            let st = esc::Status {
                error_count: 0,
                voltage: v.get(BatteryVoltage) as f32,
                current: v.get(EscCurrent) as f32,
                temperature: f32::NAN,
                rpm: v.get(EscRpm).round() as i32,
                power_rating_pct: 0,
                esc_index: setup.esc.index,
            };
            self.send(
                &st,
                TransferKind::Message,
                PRIO_STATUS,
                setup.esc.node_id,
                port,
                now,
            );
        }
    }

    /// Plant: the AHRS, GNSS and air-data transfers, when due.
    fn publish_sensors(&mut self, v: &ChannelValues, port: &mut impl CanPort, now: f64) {
        use Channel::*;
        let sn = self.setup.sensors;
        let usec = (now.max(0.0) * 1e6) as u64;
        let stamp = dronecan_codec::dsdl::timestamp::Timestamp { usec };
        if self.due[2].take(self.clock) {
            let s = ahrs::Solution {
                timestamp: stamp,
                orientation_xyzw: quaternion_xyzw(v.get(AttRoll), v.get(AttPitch), v.get(AttYaw)),
                angular_velocity: [GyroP, GyroQ, GyroR].map(|c| v.get(c) as f32),
                linear_acceleration: [AccelX, AccelY, AccelZ].map(|c| v.get(c) as f32),
                ..Default::default()
            };
            self.send(
                &s,
                TransferKind::Message,
                PRIO_SENSOR,
                sn.node_id,
                port,
                now,
            );
        }
        if self.due[3].take(self.clock) {
            let g = gnss::Fix2 {
                timestamp: stamp,
                latitude_deg_1e8: (v.get(GnssLat).to_degrees() * 1e8).round() as i64,
                longitude_deg_1e8: (v.get(GnssLon).to_degrees() * 1e8).round() as i64,
                height_msl_mm: (v.get(GnssAltAmsl) * 1e3).round() as i32,
                height_ellipsoid_mm: (v.get(GnssAltAmsl) * 1e3).round() as i32,
                ned_velocity: [GnssVelN, GnssVelE, GnssVelD].map(|c| v.get(c) as f32),
                sats_used: 12,
                status: gnss::Fix2::STATUS_3D_FIX,
                pdop: 1.0,
                ..Default::default()
            };
            self.send(&g, TransferKind::Message, PRIO_SENSOR, sn.gnss(), port, now);
        }
        if self.due[4].take(self.clock) {
            let node = sn.air_data();
            let tas = air_data::TrueAirspeed {
                true_airspeed: v.get(AirTas) as f32,
                true_airspeed_variance: 0.0,
            };
            self.send(&tas, TransferKind::Message, PRIO_SENSOR, node, port, now);
            let ias = air_data::IndicatedAirspeed {
                indicated_airspeed: v.get(AirIas) as f32,
                indicated_airspeed_variance: 0.0,
            };
            self.send(&ias, TransferKind::Message, PRIO_SENSOR, node, port, now);
            let sp = air_data::StaticPressure {
                static_pressure: pressure_of_altitude(self.home_alt_amsl + v.get(BaroAlt)) as f32,
                static_pressure_variance: 0.0,
            };
            self.send(&sp, TransferKind::Message, PRIO_SENSOR, node, port, now);
        }
    }
}

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Attitude, rates and acceleration of an AHRS solution into `out`, if
/// every value is finite and the quaternion is an attitude.
fn take_solution(s: &ahrs::Solution, now: f64, out: &mut ChannelValues) -> bool {
    use Channel::*;
    let att = euler_of(s.orientation_xyzw)
        .filter(|_| finite(&s.angular_velocity) && finite(&s.linear_acceleration));
    let Some([roll, pitch, yaw]) = att else {
        return false;
    };
    for (c, v) in [(AttRoll, roll), (AttPitch, pitch), (AttYaw, yaw)] {
        out.set(c, v, now);
    }
    for (c, v) in [GyroP, GyroQ, GyroR].into_iter().zip(s.angular_velocity) {
        out.set(c, f64::from(v), now);
    }
    for (c, v) in [AccelX, AccelY, AccelZ]
        .into_iter()
        .zip(s.linear_acceleration)
    {
        out.set(c, f64::from(v), now);
    }
    true
}

/// Position and velocity of a 3D fix into `out`, if the velocity is finite.
fn take_fix(g: &gnss::Fix2, now: f64, out: &mut ChannelValues) -> bool {
    use Channel::*;
    if !finite(&g.ned_velocity) {
        return false;
    }
    out.set(
        GnssLat,
        (g.latitude_deg_1e8 as f64 * 1e-8).to_radians(),
        now,
    );
    out.set(
        GnssLon,
        (g.longitude_deg_1e8 as f64 * 1e-8).to_radians(),
        now,
    );
    out.set(GnssAltAmsl, f64::from(g.height_msl_mm) * 1e-3, now);
    for (c, v) in [GnssVelN, GnssVelE, GnssVelD]
        .into_iter()
        .zip(g.ned_velocity)
    {
        out.set(c, f64::from(v), now);
    }
    true
}

/// The attitude quaternion (x, y, z, w) of roll, pitch and yaw (ZYX).
pub fn quaternion_xyzw(roll: f64, pitch: f64, yaw: f64) -> [f32; 4] {
    let (sr, cr) = (roll * 0.5).sin_cos();
    let (sp, cp) = (pitch * 0.5).sin_cos();
    let (sy, cy) = (yaw * 0.5).sin_cos();
    [
        (sr * cp * cy - cr * sp * sy) as f32,
        (cr * sp * cy + sr * cp * sy) as f32,
        (cr * cp * sy - sr * sp * cy) as f32,
        (cr * cp * cy + sr * sp * sy) as f32,
    ]
}

/// Roll, pitch and yaw (ZYX) of a quaternion (x, y, z, w), normalised; `None`
/// for one that is not finite or far from unit length (not an attitude).
pub fn euler_of(q: [f32; 4]) -> Option<[f64; 3]> {
    let [x, y, z, w] = q.map(f64::from);
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > 0.1 {
        return None;
    }
    let [x, y, z, w] = [x / norm, y / norm, z / norm, w / norm];
    Some([
        (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y)),
        (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin(),
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::mem_bus::{End, MemBus};
    use crate::profile::dronecan::{BaroReference, DroneCanSpec};

    fn setup(baro: BaroReference) -> DroneCanSetup {
        let text = include_str!("../../../profiles/dronecan-bench.toml");
        let file: crate::profile::ProfileFile = toml::from_str(text).expect("profile");
        let mut spec: DroneCanSpec = file.dronecan.expect("[dronecan]");
        spec.sensors.baro_reference = baro;
        DroneCanSetup::from_spec(&spec).expect("setup")
    }

    /// Static pressure out of the plant at home's altitude AMSL plus the
    /// baro altitude, back in the gateway as altitude above home: zeroed on
    /// the ground by default, the ISA's less home's AMSL when asked.
    #[test]
    fn barometric_altitude_references() {
        for (baro, want) in [(BaroReference::Ground, 0.0), (BaroReference::Isa, 1.0)] {
            let mut plant = DroneCanLink::new(Role::Plant, setup(baro), 488.0);
            let mut gw = DroneCanLink::new(Role::Gateway, setup(baro), 488.0);
            let mut bus = MemBus::new(4096);
            let mut v = ChannelValues::default();
            v.set(Channel::BaroAlt, 1.0, 0.0);
            let mut rx = ChannelValues::default();
            for k in 0..100 {
                let t = f64::from(k) * 0.001;
                plant.publish_plant(&v, 0, &mut bus.port(End::B), t, t);
                while let Some(f) = bus.port(End::A).recv() {
                    gw.receive(&f, &mut rx);
                }
            }
            let h = rx.get(Channel::BaroAlt);
            assert!((h - want).abs() < 0.01, "{baro:?}: {h} m, want {want}");
        }
        let p = pressure_of_altitude(488.0);
        assert!((p - 95_598.0).abs() < 20.0, "{p} Pa at 488 m");
        assert!((altitude_of_pressure(p) - 488.0).abs() < 1e-6);
    }

    /// The source nodes of every NodeStatus in `frames`.
    fn heartbeat_sources(frames: &[RxFrame]) -> Vec<u8> {
        let mut v: Vec<u8> = frames
            .iter()
            .filter_map(|f| {
                let h = TransferHeader::from_can_id(f.frame.id);
                (h.kind == TransferKind::Message && h.data_type_id == protocol::NodeStatus::ID)
                    .then_some(h.source_node)
            })
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// A HIL bench on DroneCAN: the plant emulates no servo node whose
    /// actuators are all hardware (no heartbeat, no status, no answer),
    /// ignores their commands, takes their `actuator.Status` from their
    /// own node only, and hears the simulated throttle in the gateway's
    /// entry of its own; `hil servos`' link is the servo nodes and
    /// nothing else.
    #[test]
    fn a_hil_plant_emulates_no_hardware_servo_node_and_hears_the_hardware() {
        let mut setup = setup(BaroReference::Isa);
        setup.hil = true;
        let hw = Hardware::parse("left_aileron,right_aileron").expect("devices");
        let mut plant = DroneCanLink::new(Role::Plant, setup, 488.0);
        plant.set_emulation(Emulation::plant(hw));
        let mut servos = DroneCanLink::new(Role::Plant, setup, 488.0);
        servos.set_emulation(Emulation::servos(hw.surfaces));
        let mut gw = DroneCanLink::new(Role::Gateway, setup, 488.0);
        let mut bus = MemBus::with_third_end(4096);
        bus.capture(true);
        let mut v = ChannelValues::default();
        for s in Surface::ALL {
            v.set(s.command(), 0.1, 0.0);
            v.set(s.position(), 0.05, 0.0);
        }
        v.set(Channel::CmdEscArm, 1.0, 0.0);
        let (mut prx, mut grx) = (ChannelValues::default(), ChannelValues::default());
        for k in 0..1100 {
            let t = k as f64 * 0.001;
            gw.send_commands(&v, 0.6, &mut bus.port(End::A), t, false);
            plant.publish_plant(&v, 0b1111, &mut bus.port(End::B), t, t);
            servos.tick_nodes(&mut bus.port(End::C), t, t);
            if k % 40 == 0 {
                for s in [Surface::LeftAileron, Surface::RightAileron] {
                    servos.send_servo_status(s, -0.2, 0.0, 5, &mut bus.port(End::C), t);
                }
            }
            while let Some(f) = bus.port(End::B).recv() {
                plant.receive(&f, &mut prx);
            }
            while let Some(f) = bus.port(End::A).recv() {
                gw.receive(&f, &mut grx);
            }
        }
        let frames = bus.captured().to_vec();
        // node 20 (both ailerons) is `hil servos`'; 21 (elevator and
        // rudder), the ESC's and the sensors' are the plant's: each beats
        // once, from one end only
        assert_eq!(heartbeat_sources(&frames), vec![20, 21, 30, 40]);
        let beats = |node: u8| {
            frames
                .iter()
                .filter(|f| {
                    let h = TransferHeader::from_can_id(f.frame.id);
                    h.data_type_id == protocol::NodeStatus::ID && h.source_node == node
                })
                .count()
        };
        assert_eq!((beats(20), beats(21)), (2, 2), "two seconds, one node each");
        let status_from = |node: u8| {
            frames.iter().any(|f| {
                let h = TransferHeader::from_can_id(f.frame.id);
                h.kind == TransferKind::Message
                    && h.data_type_id == actuator::Status::ID
                    && h.source_node == node
            })
        };
        assert!(status_from(20) && status_from(21));
        // the plant flies on the hardware's reports, not on its commands
        assert!((prx.get(Surface::LeftAileron.position()) + 0.2).abs() < 1e-3);
        assert!(prx.time(Surface::LeftAileron.command()) == f64::NEG_INFINITY);
        assert!((prx.get(Surface::Elevator.command()) - 0.1).abs() < 1e-3);
        assert_eq!(plant.dronecan_stats().foreign_commands, 0);
        let (thr, n) = plant.sim_throttle();
        assert!((thr - 0.6).abs() < 1e-3 && n > 50, "{thr}, {n} entries");
        // the gateway hears both servo nodes and the elevator's status
        assert!(gw.nodes().get(20).is_some() && gw.nodes().get(21).is_some());
        assert!((grx.get(Surface::LeftAileron.position()) + 0.2).abs() < 1e-3);
        // the disarm says -1
        gw.send_commands(&v, -1.0, &mut bus.port(End::A), 1.2, true);
        while let Some(f) = bus.port(End::B).recv() {
            plant.receive(&f, &mut prx);
        }
        assert_eq!(plant.sim_throttle().0, -1.0);
        // another node's report of a hardware servo is not taken
        let before = prx.time(Surface::LeftAileron.position());
        let mut rogue = DroneCanLink::new(Role::Plant, setup, 488.0);
        let mut st = setup;
        st.servos[0].node_id = 99;
        rogue.setup = st;
        rogue.send_servo_status(
            Surface::LeftAileron,
            0.4,
            0.0,
            0,
            &mut bus.port(End::C),
            1.3,
        );
        while let Some(f) = bus.port(End::B).recv() {
            plant.receive(&f, &mut prx);
        }
        assert_eq!(prx.time(Surface::LeftAileron.position()), before);
    }

    /// A quaternion far from unit length is no attitude.
    #[test]
    fn quaternions_round_trip_and_bad_ones_are_refused() {
        let q = quaternion_xyzw(0.3, -0.2, 2.0);
        let e = euler_of(q).expect("attitude");
        for (a, b) in e.iter().zip([0.3, -0.2, 2.0]) {
            assert!((a - b).abs() < 1e-5, "{e:?}");
        }
        assert!(euler_of([0.0, 0.0, 0.0, 0.5]).is_none());
        assert!(euler_of([f32::NAN, 0.0, 0.0, 1.0]).is_none());
    }
}
