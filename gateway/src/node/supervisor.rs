//! Safety supervision of the control path, on the node's own clock:
//! per-message receive timeouts (sensor loss → failsafe, and recovery),
//! arming only when every servo's feedback is live, and actuator fault
//! detection (the [`ActuatorMonitor`]: fresh feedback against the commands
//! the servo could be following). Fixed-size state, no allocation after
//! construction.

use serde::{Deserialize, Serialize};

use crate::bus::codec::ChannelValues;
use crate::node::actuator_monitor::{ActuatorMonitor, MonitorConfig, MonitorCounts};
use crate::node::servo_check::{CheckPhase, CheckReport, ServoCheck};
use dbc::{Channel, Surface};

/// Supervisor settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorConfig {
    /// A sensor channel older than `timeout_cycles` × its message's cycle
    /// time (and at least `min_timeout`) counts as lost.
    pub timeout_cycles: f64,
    /// Lower bound of every timeout (s): absorbs scheduling jitter.
    pub min_timeout: f64,
    /// Time every sensor must be back before leaving failsafe (s).
    pub recovery_time: f64,
    /// Servo feedback older than this is "not live" (s).
    pub feedback_timeout: f64,
    /// A servo whose feedback is missing this long while armed, with the
    /// sensors still arriving, is flagged (s): a silent servo, not a
    /// stalled bus or plant (then the failsafe acts). Longer than a
    /// starved host's stalls.
    pub silent_time: f64,
    /// A healthy servo reaches a command within this time (s): the
    /// actuator monitor judges each feedback sample against the commands
    /// of this long before it (see [`ActuatorMonitor`]).
    pub follow_time: f64,
    /// Measured position outside the commands' range by more than this
    /// (rad, low-passed) …
    pub fault_threshold: f64,
    /// … for this long (of feedback) flags the surface as faulty (s).
    pub fault_time: f64,
    /// Time constant of the error low-pass (s).
    pub fault_filter_tau: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            timeout_cycles: 2.0,
            min_timeout: 0.020,
            recovery_time: 0.2,
            feedback_timeout: 0.2,
            silent_time: 0.5,
            follow_time: 0.15,
            fault_threshold: 4f64.to_radians(),
            fault_time: 0.4,
            fault_filter_tau: 0.1,
        }
    }
}

/// Why the failsafe is active (the `GW_FailsafeCause` values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FailsafeCause {
    /// Not in failsafe.
    #[default]
    None = 0,
    /// A sensor message timed out.
    SensorTimeout = 1,
}

/// How many sensor channels are watched for loss (one per sensor message).
pub const N_WATCHED: usize = 8;

/// The sensor channels watched for loss: rates, attitude, acceleration,
/// both airspeeds, the barometric altitude, the GNSS position (its
/// latitude, or its north for a bus map of the bench DBC 1.0) and the
/// GNSS velocity: every measurement the autopilot flies on, so that none
/// can freeze unnoticed whichever messages carry them.
pub fn watched_channels(map: &dbc::BusMap) -> [Channel; N_WATCHED] {
    watched_for(map.gnss_layout())
}

/// [`watched_channels`] for a GNSS position carried as `layout` says
/// (`None`: geodetic, as on DroneCAN).
pub fn watched_for(layout: Option<dbc::GnssLayout>) -> [Channel; N_WATCHED] {
    let gnss = match layout {
        Some(dbc::GnssLayout::Local) => Channel::GnssNorth,
        _ => Channel::GnssLat,
    };
    [
        Channel::GyroP,
        Channel::AttRoll,
        Channel::AccelX,
        Channel::AirIas,
        Channel::AirTas,
        Channel::BaroAlt,
        gnss,
        Channel::GnssVelN,
    ]
}

/// The cycle time (s) of the message that carries each watched channel
/// ([`watched_channels`]), from the DBC's `GenMsgCycleTime` through the
/// bus map. A channel the map does not route, or a message without a
/// cycle time, is an error naming it: its timeout would be a guess.
pub fn watched_cycle_times(
    db: &dbc::Database,
    map: &dbc::BusMap,
) -> Result<[f64; N_WATCHED], dbc::DbcError> {
    let mut out = [0.0; N_WATCHED];
    for (slot, ch) in out.iter_mut().zip(watched_channels(map)) {
        let route = map.route(ch).ok_or_else(|| dbc::DbcError::Invalid {
            file: "bus map".into(),
            message: format!(
                "the supervisor watches `{}`, which the bus map does not route",
                ch.name()
            ),
        })?;
        let m = &db.messages[route.message];
        *slot = m.cycle_ms.map(|ms| ms / 1000.0).ok_or_else(|| dbc::DbcError::Invalid {
            file: "DBC".into(),
            message: format!(
                "message {} carries the watched channel `{}` but has no GenMsgCycleTime: its receive timeout cannot be derived",
                m.name,
                ch.name()
            ),
        })?;
    }
    Ok(out)
}

/// Why arming is refused now: the surfaces whose feedback is not live, or
/// what the servo check found (empty when neither).
pub fn arm_refusal(st: &SupervisorState) -> String {
    let names: Vec<&str> = Surface::ALL
        .into_iter()
        .filter(|s| st.missing_feedback & (1 << s.index()) != 0)
        .map(Surface::name)
        .collect();
    if !names.is_empty() {
        format!("no servo feedback from {}", names.join(", "))
    } else if st.servo_check.phase == CheckPhase::Failed {
        format!("the servo check failed: {}", st.servo_check.describe())
    } else {
        String::new()
    }
}

/// Why a run gave up waiting to arm after `timeout` seconds: the surfaces
/// whose feedback never came, or the servo check that failed.
pub fn not_armed_reason(st: &SupervisorState, timeout: f64) -> String {
    let why = arm_refusal(st);
    if why.is_empty() {
        format!("not armed after {timeout:.0} s")
    } else {
        format!("not armed after {timeout:.0} s: {why}")
    }
}

/// What the supervisor decided this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct SupervisorState {
    /// Actuator path live and arming allowed (latched once armed).
    pub armed: bool,
    /// Every servo's feedback is live: arming may be requested.
    pub ready_to_arm: bool,
    /// Arm requests refused because a servo's feedback was not live.
    pub arm_refusals: u32,
    /// Surfaces whose feedback is not live (bit per surface).
    pub missing_feedback: u8,
    /// Why the failsafe is active (none when flying normally).
    pub failsafe: FailsafeCause,
    /// The first lost channel (index into [`watched_channels`]) while in
    /// failsafe.
    pub lost_channel: Option<u8>,
    /// Surfaces flagged faulty (bit per surface).
    pub faulty: u8,
    /// Number of failsafe entries.
    pub failsafe_entries: u32,
    /// Number of recoveries.
    pub recoveries: u32,
    /// The pre-arm servo check of a HIL bench ([`ServoCheck`]).
    pub servo_check: CheckReport,
}

/// The safety supervisor of the control path: receive timeouts and
/// failsafe, arming, the actuator monitor.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    state: SupervisorState,
    healthy_since: f64,
    monitor: ActuatorMonitor,
    /// The watched sensor channels.
    watched: [Channel; N_WATCHED],
    /// Cycle time (s) of each watched channel's message.
    cycle_times: [f64; N_WATCHED],
    /// Arming waits for an arm request.
    explicit: bool,
    /// A HIL bench: an arm request first runs the servo check.
    check: Option<ServoCheck>,
}

/// Each surface's measured deflection (rad, bus order), in the surface's
/// frame (after calibration); the commands reach the supervisor through
/// [`Supervisor::commanded`] as they are sent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SurfaceView {
    /// What the servos' latest feedback says (its arrival times are the
    /// received channels' times).
    pub measured: [f64; 4],
    /// Surfaces whose servo node reports trouble (DroneCAN: its
    /// NodeStatus stopped, or its health is not OK): flagged faulty like a
    /// stuck surface, and not ready to arm (bit per surface).
    pub node_faults: u8,
    /// Arming is not allowed for a reason outside the servos (a plant whose
    /// HIL set-up differs from the gateway's).
    pub arm_inhibit: bool,
    /// The control path's uptime (s, the sum of its steps): the servo
    /// check's clock, which runs in lockstep before the launch too, when
    /// the plant's time stands still.
    pub uptime: f64,
}

impl Supervisor {
    /// A new supervisor (disarmed, no failsafe) watching the sensor
    /// channels `watched` of messages with these cycle times (see
    /// [`watched_channels`], [`watched_cycle_times`]); with `explicit`,
    /// arming also needs an arm request.
    pub fn new(
        cfg: SupervisorConfig,
        watched: [Channel; N_WATCHED],
        cycle_times: [f64; N_WATCHED],
        explicit: bool,
    ) -> Self {
        Self {
            watched,
            cycle_times,
            explicit,
            check: None,
            cfg,
            state: SupervisorState::default(),
            healthy_since: f64::NEG_INFINITY,
            monitor: ActuatorMonitor::new(MonitorConfig {
                follow_time: cfg.follow_time,
                threshold: cfg.fault_threshold,
                fault_time: cfg.fault_time,
                filter_tau: cfg.fault_filter_tau,
            }),
        }
    }

    /// An arm request first runs the pre-arm servo check, and arms only
    /// if every servo follows ([`crate::node::servo_check`]): a HIL bench.
    pub fn with_servo_check(mut self) -> Self {
        self.check = Some(ServoCheck::default());
        self
    }

    /// While the servo check runs: the deflections to command (rad, bus
    /// order, surface frame).
    pub fn check_deflections(&self) -> Option<[f64; 4]> {
        self.check.as_ref().and_then(ServoCheck::deflections)
    }

    /// Records the deflections (rad, surface frame, after limits) sent to
    /// the servos at `t`, for the actuator monitor.
    pub fn commanded(&mut self, t: f64, deflections: &[f64; 4]) {
        self.monitor.commanded(t, deflections);
    }

    /// Feedback samples the actuator monitor judged, and left unjudged.
    pub fn monitor_counts(&self) -> MonitorCounts {
        self.monitor.counts()
    }

    /// The latest decision.
    pub fn state(&self) -> &SupervisorState {
        &self.state
    }

    /// One cycle at time `now` with the received channels `rx` (for their
    /// arrival times), the surfaces' measured deflections, and whether
    /// arming was requested this cycle.
    pub fn update(
        &mut self,
        now: f64,
        rx: &ChannelValues,
        surfaces: &SurfaceView,
        arm_request: bool,
    ) -> &SupervisorState {
        let c = self.cfg;
        // Arming: feedback of every surface live (and, explicit, a request).
        let mut missing = 0u8;
        for s in Surface::ALL {
            if now - rx.time(s.position()) > c.feedback_timeout {
                missing |= 1 << s.index();
            }
        }
        self.state.missing_feedback = missing;
        if self.state.armed {
            self.state.faulty |= surfaces.node_faults;
        }
        let ready = missing == 0 && surfaces.node_faults == 0 && !surfaces.arm_inhibit;
        self.state.ready_to_arm = ready;
        if !self.state.armed {
            match self.check.as_mut() {
                // a request while it runs is the same request
                Some(chk) if chk.running() => {
                    let arrived = Surface::ALL.map(|s| rx.time(s.position()));
                    match chk.update(surfaces.uptime, &surfaces.measured, &arrived) {
                        CheckPhase::Passed if ready => self.state.armed = true,
                        CheckPhase::Passed | CheckPhase::Failed => {
                            self.state.arm_refusals += 1;
                        }
                        _ => {}
                    }
                }
                Some(chk) if ready && (arm_request || !self.explicit) => {
                    chk.start(surfaces.uptime);
                }
                _ if ready && (arm_request || !self.explicit) => self.state.armed = true,
                _ if arm_request => self.state.arm_refusals += 1,
                _ => {}
            }
            if let Some(chk) = &self.check {
                self.state.servo_check = *chk.report();
            }
        }
        // Sensor timeouts → failsafe; recovery after `recovery_time`.
        let lost = self
            .watched
            .iter()
            .zip(self.cycle_times)
            .position(|(ch, cyc)| now - rx.time(*ch) > (c.timeout_cycles * cyc).max(c.min_timeout));
        match (lost, self.state.failsafe) {
            (Some(i), FailsafeCause::None) => {
                self.state.failsafe = FailsafeCause::SensorTimeout;
                self.state.lost_channel = Some(i as u8);
                self.state.failsafe_entries += 1;
                self.healthy_since = f64::INFINITY;
            }
            (Some(_), _) => self.healthy_since = f64::INFINITY,
            (None, FailsafeCause::SensorTimeout) => {
                if self.healthy_since == f64::INFINITY {
                    self.healthy_since = now;
                }
                if now - self.healthy_since >= c.recovery_time {
                    self.state.failsafe = FailsafeCause::None;
                    self.state.lost_channel = None;
                    self.state.recoveries += 1;
                }
            }
            (None, FailsafeCause::None) => {}
        }
        // Actuator monitor (only with live feedback and while armed), on
        // fresh samples only.
        if self.state.armed {
            // A servo silent while the sensors still arrive has failed (its
            // surface is where nobody knows); when everything stops (a
            // stalled bus or plant) the failsafe acts and nothing is
            // flagged.
            if self.state.failsafe == FailsafeCause::None {
                for s in Surface::ALL {
                    if now - rx.time(s.position()) > c.silent_time.max(c.feedback_timeout) {
                        self.state.faulty |= 1 << s.index();
                    }
                }
            }
            for s in Surface::ALL {
                let i = s.index();
                if missing & (1 << i) == 0 {
                    let f = self
                        .monitor
                        .feedback(i, rx.time(s.position()), surfaces.measured[i]);
                    self.state.faulty |= f;
                }
            }
        }
        &self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bench_cycle_times() -> [f64; N_WATCHED] {
        let db = dbc::bench_database().expect("bench db");
        let map = dbc::BusMap::from_str_named(dbc::busmap::BENCH_BUSMAP, "busmap", &db)
            .expect("bench bus map");
        watched_cycle_times(&db, &map).expect("cycle times")
    }

    fn bench_supervisor(explicit: bool) -> Supervisor {
        let db = dbc::bench_database().expect("bench db");
        let map = dbc::BusMap::from_str_named(dbc::busmap::BENCH_BUSMAP, "busmap", &db)
            .expect("bench bus map");
        Supervisor::new(
            SupervisorConfig::default(),
            watched_channels(&map),
            bench_cycle_times(),
            explicit,
        )
    }

    const NONE: SurfaceView = SurfaceView {
        measured: [0.0; 4],
        node_faults: 0,
        arm_inhibit: false,
        uptime: 0.0,
    };

    #[test]
    fn explicit_arming_needs_live_feedback_and_a_request() {
        let mut s = bench_supervisor(true);
        let mut rx = all_fresh(0.0);
        rx.t[Channel::FbRudderPos as usize] = f64::NEG_INFINITY;
        // a request before every servo answers is refused, not remembered
        let st = *s.update(0.01, &rx, &NONE, true);
        assert!(!st.armed && !st.ready_to_arm);
        assert_eq!(st.arm_refusals, 1);
        rx.set(Channel::FbRudderPos, 0.0, 0.012);
        let st = *s.update(0.012, &rx, &NONE, false);
        assert!(st.ready_to_arm && !st.armed, "no request, no arming");
        assert!(s.update(0.016, &rx, &NONE, true).armed);
    }

    /// The timeouts come from the DBC: the bench's 4, 4, 4, 20 and 100 ms.
    #[test]
    fn receive_timeouts_are_the_dbc_cycle_times() {
        assert_eq!(
            bench_cycle_times(),
            [0.004, 0.004, 0.004, 0.020, 0.020, 0.020, 0.100, 0.100]
        );
    }

    fn all_fresh(t: f64) -> ChannelValues {
        let mut v = ChannelValues::default();
        for ch in Channel::ALL {
            v.set(*ch, 0.0, t);
        }
        v
    }

    #[test]
    fn arms_only_with_every_surface_live_and_names_the_missing_one() {
        let mut s = bench_supervisor(false);
        let mut rx = all_fresh(0.0);
        rx.t[Channel::FbElevatorPos as usize] = f64::NEG_INFINITY;
        let st = *s.update(0.01, &rx, &NONE, false);
        assert!(!st.armed);
        assert_eq!(st.missing_feedback, 0b0100);
        assert_eq!(
            Surface::ALL[st.missing_feedback.trailing_zeros() as usize],
            Surface::Elevator
        );
        rx.set(Channel::FbElevatorPos, 0.0, 0.01);
        assert!(s.update(0.012, &rx, &NONE, false).armed);
    }

    #[test]
    fn sensor_loss_enters_failsafe_within_two_periods_and_recovers() {
        let mut s = bench_supervisor(false);
        let mut t = 0.0;
        // healthy for a while
        for _ in 0..50 {
            t += 0.004;
            let rx = all_fresh(t);
            assert_eq!(s.update(t, &rx, &NONE, false).failsafe, FailsafeCause::None);
        }
        // IMU_RATES stops at t_stop
        let t_stop = t;
        let mut entered = None;
        for _ in 0..50 {
            t += 0.004;
            let mut rx = all_fresh(t);
            rx.t[Channel::GyroP as usize] = t_stop;
            if s.update(t, &rx, &NONE, false).failsafe == FailsafeCause::SensorTimeout
                && entered.is_none()
            {
                entered = Some(t - t_stop);
            }
        }
        let latency = entered.expect("failsafe entered");
        let timeout = SupervisorConfig::default().min_timeout;
        assert!(
            latency <= timeout + 2.0 * 0.004 + 1e-9,
            "entered after {latency} s"
        );
        assert_eq!(s.state().lost_channel, Some(0));
        // back: recovery after recovery_time
        let back = t;
        let mut recovered = None;
        for _ in 0..100 {
            t += 0.004;
            let rx = all_fresh(t);
            if s.update(t, &rx, &NONE, false).failsafe == FailsafeCause::None && recovered.is_none()
            {
                recovered = Some(t - back);
            }
        }
        let r = recovered.expect("recovered");
        assert!((0.2 - 1e-9..0.25).contains(&r), "recovered after {r}");
        assert_eq!((s.state().failsafe_entries, s.state().recoveries), (1, 1));
    }

    #[test]
    fn a_servo_silent_while_the_sensors_arrive_is_flagged_but_not_when_all_stop() {
        let silent = SupervisorConfig::default().silent_time;
        // the elevator stops answering; the sensors go on
        let mut s = bench_supervisor(false);
        let mut t = 0.0;
        let mut flagged_at = None;
        for _ in 0..300 {
            t += 0.004;
            let mut rx = all_fresh(t);
            if t > 0.2 {
                rx.t[Channel::FbElevatorPos as usize] = 0.2;
            }
            let st = *s.update(t, &rx, &NONE, false);
            if st.faulty != 0 && flagged_at.is_none() {
                flagged_at = Some(t);
                assert_eq!(st.faulty, 0b0100, "only the elevator");
            }
        }
        let at = flagged_at.expect("the silent elevator is flagged");
        assert!(
            (silent..silent + 0.005).contains(&(at - 0.2)),
            "flagged {} s after",
            at - 0.2
        );
        // everything stops (a stalled plant or bus): failsafe, no flag
        let mut s = bench_supervisor(false);
        let mut t = 0.0;
        for _ in 0..50 {
            t += 0.004;
            s.update(t, &all_fresh(t), &NONE, false);
        }
        let stop = all_fresh(t);
        for _ in 0..200 {
            t += 0.004;
            let st = *s.update(t, &stop, &NONE, false);
            assert_eq!(st.faulty, 0, "flagged at {t} though everything stopped");
        }
        assert_eq!(s.state().failsafe, FailsafeCause::SensorTimeout);
    }

    #[test]
    fn a_stuck_surface_is_flagged_and_a_tracking_one_is_not() {
        let mut s = bench_supervisor(false);
        let mut t = 0.0;
        let mut flagged_at = None;
        let mut measured = [0.0; 4];
        for k in 0..500 {
            t += 0.004;
            let mut rx = all_fresh(t);
            let c = 0.1 * ((k as f64) * 0.05).sin();
            // feedback at 50 Hz, tracking within 0.6°
            if k % 5 == 0 {
                measured = [c - 0.01; 4];
            }
            // left aileron stuck at +10° from t = 0.4 s
            if t >= 0.4 {
                measured[0] = 10f64.to_radians();
            }
            for surface in Surface::ALL {
                rx.t[surface.position() as usize] = t - 0.004 * (k % 5) as f64;
            }
            let view = SurfaceView {
                measured,
                node_faults: 0,
                arm_inhibit: false,
                uptime: t,
            };
            if s.update(t, &rx, &view, false).faulty & 1 != 0 && flagged_at.is_none() {
                flagged_at = Some(t - 0.4);
            }
            let mut cmd = [c; 4];
            if t >= 0.4 {
                cmd[0] = -0.15;
            }
            s.commanded(t, &cmd);
        }
        let f = flagged_at.expect("stuck aileron flagged");
        assert!(f < 1.0, "flagged after {f} s");
        assert_eq!(s.state().faulty, 0b0001, "only the stuck surface");
        assert!(s.monitor_counts().judged > 300, "{:?}", s.monitor_counts());
    }
}
