//! The plant as CAN nodes: receives servo and ESC commands, emits sensor
//! frames and servo/ESC feedback at the DBC's cycle times. One call of
//! [`PlantNode::tick`] is one physics step.
//!
//! On a HIL bench (the profile's hardware devices) the plant emulates
//! nothing of a hardware servo: it sends no feedback for it, ignores its
//! commands, and flies on the deflection the real servo reports
//! ([`crate::node::hardware_feedback`]). A hardware ESC's motor is
//! simulated on the throttle the gateway sends in `GW_SETPOINTS`, and runs
//! while `GW_STATUS` says the gateway is armed. On DroneCAN the plant
//! sends no `NodeStatus` and answers no `GetNodeInfo` for a node whose
//! actuators are all hardware, takes each hardware servo's
//! `actuator.Status` from its own node by actuator ID, and flies the
//! simulated motor on the gateway's `ArrayCommand` entry of actuator ID
//! `sim_throttle_actuator_id` (−1 once the gateway disarms).

use controller::{MapProjection, Ne};
use dbc::{Channel, GnssLayout, Surface};

use crate::bus::frames::{self, Layout, PlantStatus};
use crate::node::hardware_feedback::{FeedbackEvent, HardwareFeedback, HoldMode, MAX_TRAVEL};
use crate::profile::calibration::Calibration;
use crate::profile::hardware::Hardware;
use crate::profile::{Bus, Profile};
use plant_sim::{Plant, SurfaceCommands};

use crate::bus::codec::{ChannelValues, RxOutcome, is_command};
use crate::bus::port::CanPort;
use crate::node::dronecan_link::{Emulation, Role};
use crate::node::link::Link;
use dronecan_codec::DsdlType;
use dronecan_codec::dsdl::{actuator, esc, safety};

fn lcm(a: u64, b: u64) -> u64 {
    fn gcd(a: u64, b: u64) -> u64 {
        if b == 0 { a } else { gcd(b, a % b) }
    }
    if a == 0 || b == 0 {
        a.max(b)
    } else {
        a / gcd(a, b) * b
    }
}

/// A periodic transmission, sent at the physics ticks `phase + k·period_ticks`.
#[derive(Debug, Clone, Copy)]
struct TxSlot {
    message: usize,
    period_ticks: u64,
    /// The surface whose servo this message reports, if it is feedback.
    servo: Option<Surface>,
    /// The next tick at which the message is due (starts at its phase,
    /// then advances by its period: no division per tick).
    next: u64,
}

impl TxSlot {
    /// Whether the message is sent at physics tick `tick`.
    fn due(&self, tick: u64) -> bool {
        self.next == tick
    }
}

/// The transmit schedule: the slots, and the earliest tick any is due.
#[derive(Debug, Clone)]
struct TxSchedule {
    slots: Vec<TxSlot>,
    /// The smallest `next` of the slots (`u64::MAX` without slots).
    next: u64,
}

impl Default for TxSchedule {
    fn default() -> Self {
        Self {
            slots: Vec::new(),
            next: u64::MAX,
        }
    }
}

impl TxSchedule {
    /// Adds a slot first due at `phase` (< `period_ticks`).
    fn push(&mut self, message: usize, period_ticks: u64, servo: Option<Surface>, phase: u64) {
        self.slots.push(TxSlot {
            message,
            period_ticks,
            servo,
            next: phase,
        });
        self.next = self.slots.iter().map(|s| s.next).min().unwrap_or(u64::MAX);
    }

    /// Whether anything is due at `tick`.
    fn any_due(&self, tick: u64) -> bool {
        self.next == tick
    }

    /// Moves every slot due at `tick` to its next period (called once per
    /// tick at which something was due).
    fn advance(&mut self, tick: u64) {
        let mut next = u64::MAX;
        for s in &mut self.slots {
            if s.next == tick {
                s.next += s.period_ticks;
            }
            next = next.min(s.next);
        }
        self.next = next;
    }
}

/// The plant behind its CAN interface.
pub struct PlantNode {
    plant: Plant,
    codec: Link,
    rx: ChannelValues,
    out: ChannelValues,
    tx: TxSchedule,
    tick: u64,
    cmd: SurfaceCommands,
    /// The ESC is armed by the latest command.
    armed: bool,
    /// The ESC has been armed once (the catapult fired).
    launched: bool,
    /// The physics tick at which the catapult fired.
    launch_tick: Option<u64>,
    require_arm: bool,
    status: Option<Layout<5>>,
    scratch: Vec<f64>,
    /// The airframe's servos as they really are.
    cal: Calibration,
    /// Home, when the GNSS position goes out geodetic.
    geodetic: Option<(MapProjection, f64)>,
    /// The last GNSS position converted, and its lat/lon (rad).
    gnss_cache: ([f64; 2], [f64; 2]),
    /// The safety switch: its "arm" value, if the airframe has one, and
    /// whether it is held.
    safety: Option<(f64, bool)>,
    /// HIL: the devices that are hardware, each hardware servo's reports
    /// and when its position channel last arrived.
    hil: Hil,
    /// The messages that carry commands (DBC; empty on DroneCAN, whose
    /// plant link accepts nothing else).
    command_msgs: Vec<usize>,
    /// The paper's metrics judged from the truth: at each of the gateway's
    /// setpoint frames, its bank and elevation setpoints against the true
    /// attitude and the true distance to its leg's path, over the mission
    /// window (phase cruise), as lockstep judges.
    truth: TruthJudge,
}

/// The truth-judged metrics' state.
#[derive(Debug, Clone)]
struct TruthJudge {
    layout: Option<Layout<4>>,
    mission: controller::Mission,
    errors: crate::sim::metrics::TrackingErrors,
}

/// J_Φ, J_Θ (rad) and J_traj (m) from the plant's truth, over the samples
/// of the mission window.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TruthMetrics {
    /// RMS bank setpoint error (rad).
    #[serde(rename = "J_phi")]
    pub j_phi: f64,
    /// RMS elevation setpoint error (rad).
    #[serde(rename = "J_theta")]
    pub j_theta: f64,
    /// RMS distance to the path (m).
    #[serde(rename = "J_traj")]
    pub j_traj: f64,
    /// RMS cross-track error (m): J_traj without its along-track part.
    #[serde(rename = "J_xtrack")]
    pub j_xtrack: f64,
    /// Setpoint frames in the window.
    pub window_samples: u64,
}

/// What the plant node keeps of a HIL bench.
struct Hil {
    hardware: Hardware,
    feedback: [Option<HardwareFeedback>; 4],
    seen: [f64; 4],
    /// `GW_SETPOINTS.GWS_Throttle`, `GW_STATUS.GW_Armed`,
    /// `PLANT_STATUS.PS_HwSilent`.
    throttle_layout: Option<Layout<1>>,
    armed_layout: Option<Layout<1>>,
    silent_layout: Option<Layout<1>>,
    /// `PLANT_STATUS.PS_Hil`.
    hil_layout: Option<Layout<1>>,
    /// The gateway's throttle and arming, as its status frames say, and
    /// when each last arrived (the tick clock, s).
    sim_throttle: f64,
    gw_armed: bool,
    throttle_seen: f64,
    armed_seen: f64,
    /// DroneCAN: how many simulated-throttle entries were taken.
    dronecan_seen: u64,
    /// The profile's `esc_bench_throttle`, and whether the real ESC was
    /// commanded above it (reported once).
    bench_throttle: f64,
    esc_warned: bool,
    /// Events for the process to print, oldest first (a fixed ring: the
    /// physics loop does not print).
    events: [Option<HilEvent>; 16],
    head: usize,
}

/// How long the gateway's status frames stay valid for the simulated
/// motor (s): five periods of `GW_STATUS`.
const GATEWAY_STATUS_TIMEOUT: f64 = 0.5;

/// Something a HIL bench's operator must be told.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HilEvent {
    /// A hardware servo's feedback changed (silent, resumed).
    Feedback(Surface, FeedbackEvent),
    /// The gateway commands (or arms) the real ESC above the profile's
    /// bench throttle: it does not run the HIL profile.
    EscCommanded(f64),
}

/// A HIL event in words, for the operator (stderr).
pub fn describe_hil_event(e: &HilEvent) -> String {
    match e {
        HilEvent::Feedback(s, FeedbackEvent::Silent { since, held }) => format!(
            "hardware {} is silent: no feedback since t={since:.2} s (bench clock); held at {:.2}° until it answers",
            s.name(),
            held.to_degrees()
        ),
        HilEvent::Feedback(s, FeedbackEvent::NeverHeard { since }) => format!(
            "hardware {} has not reported since t={since:.2} s (bench clock): is it powered, and does its feedback ID match the bus map? It sits at neutral until it answers",
            s.name()
        ),
        HilEvent::Feedback(
            s,
            FeedbackEvent::Resumed {
                silent_for,
                first: true,
            },
        ) => format!(
            "hardware {} reports for the first time, {silent_for:.2} s after the plant started listening",
            s.name()
        ),
        HilEvent::Feedback(
            s,
            FeedbackEvent::Resumed {
                silent_for,
                first: false,
            },
        ) => format!(
            "hardware {} answers again after {silent_for:.2} s of silence",
            s.name()
        ),
        HilEvent::EscCommanded(v) => format!(
            "WARNING: the gateway commands the real ESC at {:.0} %, above the profile's esc_bench_throttle: it is not running the HIL profile (start it with the same profile and the same `--hardware`)",
            v * 100.0
        ),
    }
}

impl TruthJudge {
    /// Whether message `i` is the gateway's setpoint frame.
    fn wants(&self, i: usize) -> bool {
        self.layout.is_some_and(|l| l.message == i)
    }

    /// A setpoint frame of the gateway's: judged against the truth, in the
    /// mission window.
    fn setpoints(&mut self, message: usize, decoded: &[f64], truth: &plant_sim::Truth) {
        let Some(l) = self.layout.filter(|l| l.message == message) else {
            return;
        };
        let sp = frames::GatewaySetpoints::from_values(l.read(decoded));
        self.judge(&sp, truth);
    }

    /// The gateway's setpoints `sp`, judged against the truth in the
    /// mission window.
    fn judge(&mut self, sp: &frames::GatewaySetpoints, truth: &plant_sim::Truth) {
        if sp.phase != controller::FlightPhase::Cruise as u8 {
            return;
        }
        let pos = Ne::new(truth.pos[0], truth.pos[1]);
        self.errors.add(
            sp.roll_sp - truth.euler[0],
            sp.pitch_sp - truth.euler[1],
            self.mission.path_errors(usize::from(sp.leg), pos),
        );
    }
}

impl Hil {
    /// Whether message `i` carries the simulated motor's throttle or
    /// arming (on a HIL bench).
    fn wants(&self, i: usize) -> bool {
        self.hardware.any()
            && [self.throttle_layout, self.armed_layout]
                .iter()
                .flatten()
                .any(|l| l.message == i)
    }

    /// Nothing heard yet of `profile`'s hardware.
    fn new(profile: &Profile) -> Self {
        Self {
            hardware: profile.hardware,
            feedback: [None, None, None, None],
            seen: [f64::NEG_INFINITY; 4],
            throttle_layout: None,
            armed_layout: None,
            silent_layout: None,
            hil_layout: None,
            sim_throttle: 0.0,
            gw_armed: false,
            throttle_seen: f64::NEG_INFINITY,
            armed_seen: f64::NEG_INFINITY,
            dronecan_seen: 0,
            bench_throttle: profile.spec.hil.esc_bench_throttle,
            esc_warned: false,
            events: [None; 16],
            head: 0,
        }
    }

    /// The status frames' HIL signals in `db`, and a report holder for
    /// every hardware servo whose feedback frame has no cycle time (silent
    /// after 0.2 s).
    fn complete(&mut self, db: &dbc::Database) {
        for s in Surface::ALL {
            if self.hardware.surface(s) && self.feedback[s.index()].is_none() {
                self.feedback[s.index()] = Some(HardwareFeedback::new(
                    HoldMode::Hold,
                    0.2,
                    (-MAX_TRAVEL, MAX_TRAVEL),
                ));
            }
        }
        self.throttle_layout = frames::hil::layout(db, frames::hil::SIM_THROTTLE);
        self.armed_layout = frames::hil::layout(db, frames::hil::GW_ARMED);
        self.silent_layout = frames::hil::layout(db, frames::hil::HW_SILENT);
        self.hil_layout = frames::hil::layout(db, frames::hil::PLANT_HIL);
    }

    /// A status frame of the gateway's (`GW_SETPOINTS`, `GW_STATUS`) at
    /// `clock`: the throttle and arming the simulated motor runs on.
    fn status_frame(&mut self, message: usize, decoded: &[f64], clock: f64) {
        for (layout, is_throttle) in [(self.throttle_layout, true), (self.armed_layout, false)] {
            let Some(l) = layout.filter(|l| l.message == message) else {
                continue;
            };
            let v = l.read(decoded)[0];
            if is_throttle {
                self.sim_throttle = if v.is_finite() {
                    v.clamp(0.0, 1.0)
                } else {
                    0.0
                };
                self.throttle_seen = clock;
            } else {
                self.gw_armed = v > 0.5;
                self.armed_seen = clock;
            }
        }
    }

    /// DroneCAN: the gateway's simulated-throttle entry (`(value, count)`,
    /// value −1 when it disarms), if new, at `clock`.
    fn dronecan_throttle(&mut self, (v, n): (f64, u64), clock: f64) {
        if n == self.dronecan_seen {
            return;
        }
        self.dronecan_seen = n;
        self.gw_armed = v >= 0.0;
        self.sim_throttle = v.clamp(0.0, 1.0);
        self.throttle_seen = clock;
        self.armed_seen = clock;
    }

    /// A gateway not heard for [`GATEWAY_STATUS_TIMEOUT`] neither arms the
    /// simulated motor nor throttles it.
    fn age_gateway_status(&mut self, clock: f64) {
        if clock - self.armed_seen > GATEWAY_STATUS_TIMEOUT {
            self.gw_armed = false;
        }
        if clock - self.throttle_seen > GATEWAY_STATUS_TIMEOUT {
            self.sim_throttle = 0.0;
        }
    }

    fn push(&mut self, e: HilEvent) {
        let n = self.events.len();
        // a full ring drops the oldest
        let slot = (self.head + self.events.iter().filter(|e| e.is_some()).count()) % n;
        if self.events[slot].is_some() {
            self.head = (self.head + 1) % n;
        }
        self.events[slot] = Some(e);
    }

    fn pop(&mut self) -> Option<HilEvent> {
        let e = self.events[self.head].take()?;
        self.head = (self.head + 1) % self.events.len();
        Some(e)
    }
}

/// DroneCAN: the plant emulates every node but the hardware's and hears
/// the hardware's reports into `hil`; returns the transfers that are
/// commands (the hardware's reports are not: the command timeout must
/// still see a silent gateway).
fn dronecan_hil(l: &mut crate::node::dronecan_link::DroneCanLink, hil: &mut Hil) -> Vec<usize> {
    let hw = hil.hardware;
    l.set_emulation(Emulation::plant(hw));
    // silent after 2.5 report periods, at least 0.2 s, as on DBC
    let timeout = (2.5 / l.setup().rates.servo_status).max(0.2);
    for s in Surface::ALL.into_iter().filter(|s| hw.surface(*s)) {
        hil.feedback[s.index()] = Some(HardwareFeedback::new(
            HoldMode::Hold,
            timeout,
            (-MAX_TRAVEL, MAX_TRAVEL),
        ));
    }
    [
        actuator::ArrayCommand::ID,
        esc::RawCommand::ID,
        safety::ArmingStatus::ID,
    ]
    .map(usize::from)
    .to_vec()
}

/// The plant's active faults as the `PLANT_STATUS` mask: one bit per
/// channel in [`plant_sim::Channel::ALL`] order.
pub fn faults_mask(a: &plant_sim::faults::ActiveFaults) -> u8 {
    plant_sim::Channel::ALL
        .iter()
        .enumerate()
        .fold(0u8, |m, (i, c)| m | (u8::from(a.on_channel(*c)) << i))
}

impl PlantNode {
    /// Wraps `plant` as the airframe of `profile`: its DBC and bus map, its
    /// servos' calibration (the plant's truth: a profile that differs from
    /// the gateway's is a mis-configured airframe), home and safety switch.
    pub fn new(plant: Plant, profile: &Profile) -> Self {
        let hw = profile.hardware;
        // a hardware servo's position is heard, not emulated
        let mut codec = Link::new(profile, Role::Plant, |c| {
            is_command(c)
                || Surface::ALL
                    .iter()
                    .any(|s| hw.surface(*s) && c == s.position())
                || (hw.esc && matches!(c, Channel::EscRpm | Channel::EscCurrent))
        });
        let mut hil = Hil::new(profile);
        let command_msgs = match &mut codec {
            Link::Dbc(c) => c.messages_with(is_command),
            Link::DroneCan(l) => dronecan_hil(l, &mut hil),
        };
        let dt_ms = plant.dt() * 1000.0;
        let mut tx = TxSchedule::default();
        let mut status = None;
        let mut longest = 8;
        let mut gnss_layout = Some(GnssLayout::Geodetic);
        if let (Link::Dbc(codec), Bus::Dbc(d)) = (&codec, &profile.bus) {
            let map = &d.map;
            for i in codec.messages_with(|c| !is_command(c)) {
                let m = &codec.database().messages[i];
                let Some(cyc) = m.cycle_ms else { continue };
                let period_ticks = ((cyc / dt_ms).round() as u64).max(1);
                let routed: Vec<Channel> = m
                    .signals
                    .iter()
                    .filter_map(|s| {
                        map.routes()
                            .find(|(_, r)| r.message == i && m.signals[r.signal].name == s.name)
                            .map(|(c, _)| c)
                    })
                    .collect();
                let servo = routed.iter().copied().find_map(Surface::of_feedback);
                let esc = routed.iter().any(|c| {
                    matches!(
                        c,
                        Channel::EscRpm | Channel::EscCurrent | Channel::EscStatus
                    )
                });
                if servo.is_some_and(|s| hw.surface(s)) || (esc && hw.esc) {
                    // the hardware reports for itself
                    if let Some(s) = servo {
                        // silent after 2.5 report periods, at least 0.2 s
                        // (as the gateway counts a servo's feedback lost)
                        let timeout = (2.5e-3 * cyc).max(0.2);
                        hil.feedback[s.index()] = Some(HardwareFeedback::new(
                            HoldMode::Hold,
                            timeout,
                            (-MAX_TRAVEL, MAX_TRAVEL),
                        ));
                    }
                    continue;
                }
                // spread the slow messages over the ticks of their period
                let phase = (tx.slots.len() as u64) % period_ticks;
                tx.push(i, period_ticks, servo, phase);
            }
            hil.complete(codec.database());
            status = PlantStatus::layout(codec.database()).ok();
            longest = codec.database().widest_message();
            gnss_layout = map.gnss_layout();
        }
        Self {
            plant,
            codec,
            rx: ChannelValues::default(),
            out: ChannelValues::default(),
            tx,
            tick: 0,
            cmd: SurfaceCommands::default(),
            armed: false,
            launched: false,
            launch_tick: None,
            require_arm: true,
            status,
            scratch: vec![0.0; longest],
            cal: profile.calibration,
            geodetic: match gnss_layout {
                Some(GnssLayout::Local) => None,
                _ => Some((
                    MapProjection::new(profile.home.lat, profile.home.lon),
                    profile.home.alt_amsl,
                )),
            },
            gnss_cache: ([f64::NAN; 2], [0.0; 2]),
            safety: profile.safety_switch.map(|v| (v, false)),
            hil,
            command_msgs,
            truth: TruthJudge {
                layout: match &profile.bus {
                    Bus::Dbc(d) => frames::GatewaySetpoints::layout(&d.db).ok(),
                    Bus::DroneCan(_) => None,
                },
                mission: profile.mission,
                errors: crate::sim::metrics::TrackingErrors::default(),
            },
        }
    }

    /// Holds or releases the airframe's safety switch (if it has one).
    pub fn set_safety_switch(&mut self, held: bool) {
        if let Some((_, h)) = self.safety.as_mut() {
            *h = held;
        }
    }

    /// Whether the plant waits for an armed ESC command before it starts
    /// (the catapult fires on arming). Default true.
    pub fn set_require_arm(&mut self, on: bool) {
        self.require_arm = on;
    }

    /// Whether the gateway has armed the plant once (the catapult fired).
    pub fn launched(&self) -> bool {
        self.launched
    }

    /// Whether the latest command frame arms the ESC.
    pub fn esc_armed(&self) -> bool {
        self.armed
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The plant, mutable (fault injection while running).
    pub fn plant_mut(&mut self) -> &mut Plant {
        &mut self.plant
    }

    /// What the plant node received of the command frames.
    pub fn rx_stats(&self) -> &crate::bus::codec::RxStats {
        self.codec.stats()
    }

    /// Silences (or restores) the heartbeat of DroneCAN node `id`, as if
    /// it had stopped; `false` on a DBC bus, which has no heartbeats.
    pub fn set_heartbeat(&mut self, id: u8, on: bool) -> bool {
        match &mut self.codec {
            Link::DroneCan(l) => {
                l.set_heartbeat(id, on);
                true
            }
            Link::Dbc(_) => false,
        }
    }

    /// One physics step: take commands, step, send what is due. Frames
    /// go out stamped with the node's clock ([`PlantNode::clock`]), which
    /// runs before the launch too.
    pub fn tick(&mut self, port: &mut impl CanPort) {
        let clock = self.clock();
        let now = clock;
        let (hil, scratch, commands) = (&mut self.hil, &mut self.scratch, &self.command_msgs);
        let (judge, truth) = (&mut self.truth, self.plant.truth());
        let mut got = false;
        self.codec.drain(
            port,
            &mut self.rx,
            self.plant.dt(),
            |link, outcome, f, _| {
                match outcome {
                    // a command (a hardware servo's feedback is not one:
                    // the plant's command timeout must still see a silent
                    // gateway)
                    RxOutcome::Accepted(i) => {
                        got |= commands.is_empty() || commands.contains(&i);
                        // DroneCAN: the gateway's setpoints, once complete
                        if let Link::DroneCan(l) = link
                            && let Some(sp) = l.take_setpoints()
                        {
                            judge.judge(&sp, truth);
                        }
                    }
                    // the gateway's setpoints and status, decoded once for
                    // the truth judge and the HIL bench
                    RxOutcome::Ignored(i) if judge.wants(i) || hil.wants(i) => {
                        if let Link::Dbc(codec) = link
                            && codec.decode_values(f, scratch).is_some()
                        {
                            judge.setpoints(i, scratch, truth);
                            if hil.hardware.any() {
                                hil.status_frame(i, scratch, clock);
                            }
                        }
                    }
                    _ => {}
                }
            },
        );
        if self.hil.hardware.any() {
            if let Link::DroneCan(l) = &self.codec {
                self.hil.dronecan_throttle(l.sim_throttle(), clock);
            }
            self.hil_feedback();
            self.hil.age_gateway_status(clock);
        }
        if got {
            self.take_commands();
        }
        if self.launched || !self.require_arm {
            self.plant.step();
        } else {
            self.plant.step_servos_on_catapult();
        }
        self.publish(port, now);
        if let Some(layout) = self.status
            && self.tick.is_multiple_of(100)
        {
            let st = *self.plant.status();
            let status = PlantStatus {
                sim_time: self.plant.time(),
                active_faults: faults_mask(&st.active_faults),
                crashed: st.crash.is_some(),
                on_ground: st.on_ground,
                standby: st.standby,
                hw_silent: self.hardware_silent(),
                hil: Some(self.hil.hardware.any()),
            };
            layout.fill(&mut self.scratch, status.values());
            if let Some(l) = self.hil.silent_layout
                && l.message == layout.message
            {
                self.scratch[l.signals[0]] = f64::from(status.hw_silent);
            }
            if let Some(l) = self.hil.hil_layout
                && l.message == layout.message
            {
                self.scratch[l.signals[0]] = f64::from(u8::from(self.hil.hardware.any()));
            }
            if let Link::Dbc(codec) = &mut self.codec
                && let Some(f) = codec.encode_values(layout.message, &self.scratch)
            {
                port.send(&f, now);
            }
        }
        self.tick += 1;
    }

    /// The latest commands: the surfaces (as the calibration maps the
    /// servo commands; a servo never commanded holds), the ESC's arming
    /// and throttle (on a HIL bench the simulated motor's, from the
    /// gateway's status frames).
    fn take_commands(&mut self) {
        let r = &self.rx;
        let cal = &self.cal;
        // a servo never commanded holds where it is (a DroneCAN
        // ArmingStatus can come before the first ArrayCommand)
        let held = [
            self.cmd.left_aileron,
            self.cmd.right_aileron,
            self.cmd.elevator,
            self.cmd.rudder,
        ];
        let [left_aileron, right_aileron, elevator, rudder] = Surface::ALL.map(|s| {
            if r.time(s.command()) == f64::NEG_INFINITY {
                held[s.index()]
            } else {
                cal[s.index()].servo_to_surface(r.get(s.command()))
            }
        });
        let esc_cmd = r.get(Channel::CmdThrottle);
        let esc_arm = r.get(Channel::CmdEscArm) > 0.5;
        let throttle = if self.hil.hardware.any() {
            // a HIL session: the real ESC's command is the bench's; the
            // simulated motor runs on the autopilot's throttle while the
            // gateway is armed
            self.armed = self.hil.gw_armed;
            // (DroneCAN's ArmingStatus is the vehicle's: armed it is no
            // command to the ESC)
            let dbc = matches!(self.codec, Link::Dbc(_));
            let over = esc_cmd > self.hil.bench_throttle + 0.01
                || (dbc && esc_arm && self.hil.bench_throttle == 0.0);
            if over && !self.hil.esc_warned {
                self.hil.esc_warned = true;
                self.hil.push(HilEvent::EscCommanded(esc_cmd));
            }
            self.hil.sim_throttle
        } else {
            self.armed = esc_arm;
            esc_cmd
        };
        if self.armed && !self.launched {
            self.launched = true;
            self.launch_tick = Some(self.tick);
        }
        self.cmd = SurfaceCommands {
            left_aileron,
            right_aileron,
            elevator,
            rudder,
            // a disarmed ESC does not spin the motor
            throttle: if self.armed || !self.require_arm {
                throttle
            } else {
                0.0
            },
        };
        self.plant.set_commands(&self.cmd);
    }

    /// HIL: each hardware servo's fresh report, silence and return, and
    /// the deflection the physics flies on this step.
    fn hil_feedback(&mut self) {
        let clock = self.tick as f64 * self.plant.dt();
        for s in Surface::ALL {
            let i = s.index();
            let Some(fb) = self.hil.feedback[i].as_mut() else {
                continue;
            };
            let t = self.rx.time(s.position());
            let mut events = [None, None];
            if t > self.hil.seen[i] {
                self.hil.seen[i] = t;
                let v = self.cal[i].surface_of_feedback(self.rx.get(s.position()));
                events[0] = fb.report(clock, v);
            }
            events[1] = fb.check(clock);
            // before its first report a hardware surface sits at neutral
            let v = fb.value(clock).unwrap_or(0.0);
            self.plant.set_external_surface(i, Some(v));
            for e in events.into_iter().flatten() {
                self.hil.push(HilEvent::Feedback(s, e));
            }
        }
    }

    /// The paper's metrics judged from the plant's truth (NaN before the
    /// mission window) at the gateway's setpoints (DBC: `GW_SETPOINTS`;
    /// DroneCAN: its `debug.KeyValue` setpoints).
    pub fn truth_metrics(&self) -> TruthMetrics {
        let (j_phi, j_theta, j_traj) = self.truth.errors.rms();
        TruthMetrics {
            j_phi,
            j_theta,
            j_traj,
            j_xtrack: self.truth.errors.cross_track_rms(),
            window_samples: self.truth.errors.samples(),
        }
    }

    /// Hardware servos whose feedback stopped (bit = bus order).
    pub fn hardware_silent(&self) -> u8 {
        self.hil.feedback.iter().enumerate().fold(0, |m, (i, f)| {
            m | (u8::from(f.as_ref().is_some_and(HardwareFeedback::is_silent)) << i)
        })
    }

    /// The oldest HIL event not yet taken (for the process to print).
    pub fn pop_hil_event(&mut self) -> Option<HilEvent> {
        self.hil.pop()
    }

    /// How the hardware servos' deflection is formed between two reports
    /// (default [`HoldMode::Hold`]).
    pub fn set_hold_mode(&mut self, mode: HoldMode) {
        for f in self.hil.feedback.iter_mut().flatten() {
            f.set_mode(mode);
        }
    }

    /// The devices that are hardware.
    pub fn hardware(&self) -> Hardware {
        self.hil.hardware
    }

    /// The physics tick at which the catapult fired (the ESC's first
    /// arming), counted from the node's start: where the flight falls in
    /// the transmit schedule, modulo [`PlantNode::schedule_period`].
    pub fn launch_tick(&self) -> Option<u64> {
        self.launch_tick
    }

    /// The node's clock (s): its physics ticks × dt since it started. It
    /// runs before the launch too, when the simulated time stands still:
    /// the clock of its frames, and in lockstep the gateway's and the
    /// stand-in servos' (one clock for every node on the bus).
    pub fn clock(&self) -> f64 {
        self.tick as f64 * self.plant.dt()
    }

    /// The transmit schedule's period (physics ticks): every message's
    /// period divides it (DBC buses: their least common multiple; DroneCAN,
    /// whose rates are in Hz: one second).
    pub fn schedule_period(&self) -> u64 {
        if matches!(self.codec, Link::DroneCan(_)) {
            return (1.0 / self.plant.dt()).round().max(1.0) as u64;
        }
        self.tx.slots.iter().fold(1, |l, s| lcm(l, s.period_ticks))
    }

    /// The arrival (s, on the port's clock) of the newest command the
    /// physics flies on: the surfaces' and the ESC's; −∞ before the first.
    pub fn command_arrival(&self) -> f64 {
        Surface::ALL
            .iter()
            .map(|s| self.rx.time(s.command()))
            .fold(self.rx.time(Channel::CmdThrottle), f64::max)
    }

    /// A hardware ESC's latest report (rpm, current in A): what the real
    /// ESC says beside the simulated motor's (None without a hardware ESC,
    /// or before its first report).
    pub fn hardware_esc(&self) -> Option<(f64, f64)> {
        (self.hil.hardware.esc && self.rx.time(Channel::EscRpm) > f64::NEG_INFINITY).then(|| {
            (
                self.rx.get(Channel::EscRpm),
                self.rx.get(Channel::EscCurrent),
            )
        })
    }

    /// Each hardware servo's report age over the run (p50/p99/max).
    pub fn hardware_feedback_ages(&self) -> [Option<crate::rt::histogram::Percentiles>; 4] {
        [0, 1, 2, 3].map(|i| self.hil.feedback[i].as_ref().map(HardwareFeedback::ages))
    }

    fn publish(&mut self, port: &mut impl CanPort, now: f64) {
        if let Link::DroneCan(l) = &self.codec {
            // the schedule runs on ticks: before launch the simulated
            // time stands still, and the nodes must still talk
            let clock = self.tick as f64 * self.plant.dt();
            if !l.anything_due(clock) {
                return;
            }
            let fb_due = l.feedback_due(clock);
            self.fill_sensors(now);
            let mut valid = 0u8;
            if fb_due {
                let fb = self.plant.servo_feedback();
                for s in Surface::ALL {
                    let f = fb[s.index()];
                    if f.valid {
                        valid |= 1 << s.index();
                        let v = self.cal[s.index()].feedback_of(f.position);
                        self.out.set(s.position(), v, now);
                    }
                }
            }
            if let Link::DroneCan(l) = &mut self.codec {
                l.publish_plant(&self.out, valid, port, now, clock);
            }
            return;
        }
        let tick = self.tick;
        if !self.tx.any_due(tick) {
            return;
        }
        self.fill_sensors(now);
        // servo feedback draws noise: sample it only when a feedback frame is due
        let fb_due = self
            .tx
            .slots
            .iter()
            .any(|s| s.servo.is_some() && s.due(tick));
        let fb = if fb_due {
            self.plant.servo_feedback()
        } else {
            [plant_sim::servo::ServoFeedback::default(); 4]
        };
        for k in 0..self.tx.slots.len() {
            let s = self.tx.slots[k];
            if !s.due(tick) {
                continue;
            }
            if let Some(surface) = s.servo {
                let f = fb[surface.index()];
                if !f.valid {
                    continue; // dropout: the servo is silent
                }
                let fb = self.cal[surface.index()].feedback_of(f.position);
                self.out.set(surface.position(), fb, now);
                self.out.set(surface.current(), f.current, now);
                self.out.set(surface.temperature(), f.temperature, now);
                self.out.set(surface.status(), f64::from(f.status), now);
            }
            if let Link::Dbc(codec) = &mut self.codec
                && let Some(frame) = codec.encode(s.message, &self.out)
            {
                port.send(&frame, now);
            }
        }
        self.tx.advance(tick);
    }

    fn fill_sensors(&mut self, now: f64) {
        let s = self.plant.sensors();
        let t = self.plant.truth();
        let o = &mut self.out;
        use Channel::*;
        for (c, v) in [
            (GyroP, s.ahrs.rates[0]),
            (GyroQ, s.ahrs.rates[1]),
            (GyroR, s.ahrs.rates[2]),
            (AttRoll, s.ahrs.euler[0]),
            (AttPitch, s.ahrs.euler[1]),
            (AttYaw, s.ahrs.euler[2]),
            (AccelX, s.imu.accel[0]),
            (AccelY, s.imu.accel[1]),
            (AccelZ, s.imu.accel[2]),
            (AirIas, s.air.ias),
            (AirTas, s.air.tas),
            (BaroAlt, s.baro_altitude),
            (GnssNorth, s.gnss.pos[0]),
            (GnssEast, s.gnss.pos[1]),
            (GnssDown, s.gnss.pos[2]),
            (EscStatus, f64::from(u8::from(self.armed))),
            (GnssVelN, s.gnss.vel[0]),
            (GnssVelE, s.gnss.vel[1]),
            (GnssVelD, s.gnss.vel[2]),
            (EscRpm, t.motor_omega * 60.0 / std::f64::consts::TAU),
            (EscCurrent, t.esc_current),
            (BatteryVoltage, t.battery_voltage),
            (BatteryCurrent, t.battery_current),
        ] {
            o.set(c, v, now);
        }
        if let Some((proj, home_alt)) = self.geodetic {
            let pos = [s.gnss.pos[0], s.gnss.pos[1]];
            if pos != self.gnss_cache.0 {
                let (lat, lon) = proj.reproject(Ne::new(pos[0], pos[1]));
                self.gnss_cache = (pos, [lat.to_radians(), lon.to_radians()]);
            }
            let [lat, lon] = self.gnss_cache.1;
            o.set(GnssLat, lat, now);
            o.set(GnssLon, lon, now);
            o.set(GnssAltAmsl, home_alt - s.gnss.pos[2], now);
        }
        if let Some((armed_value, held)) = self.safety {
            o.set(SafetySwitch, if held { armed_value } else { 0.0 }, now);
        }
    }
}
