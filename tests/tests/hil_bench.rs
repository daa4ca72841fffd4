//! Hardware in the loop on the simulated clock (issue M): the plant flies
//! on the reports of servos that are not its own model (`hil servos`'
//! nodes, on a third end of the in-memory bus, through the same DBC or
//! DroneCAN codec as every frame). The mission completes; J_traj stays
//! within 10 % of the all-emulated flight's launched on the same tick of
//! the plant's schedule; a servo stuck on the "hardware" is flagged; a
//! silent one is held, reported and flagged, and its return noticed.

use controller::AutopilotParams;
use dbc::Surface;
use gateway::node::hardware_feedback::HoldMode;
use gateway::node::servo_node::{ServoCommand, ServoModel};
use gateway::profile::hardware::Hardware;
use gateway::profile::{ArmingPolicy, Profile};
use gateway::record::FlightRecord;
use gateway::sim::lockstep::{ControlPhase, FlightResult, HilBench, RunnerOptions, fly, fly_with};
use gateway::sim::scenario::RunSpec;

#[allow(clippy::expect_used)] // a test helper: the bench profile must load
fn hil_profile(hw: Hardware) -> Profile {
    let mut p = Profile::bench().expect("bench profile");
    p.spec.arming.policy = ArmingPolicy::Explicit;
    p.with_hardware(hw).expect("a HIL profile")
}

fn bench(hold: HoldMode, events: [Option<(f64, ServoCommand)>; 4]) -> HilBench {
    HilBench {
        model: ServoModel::default(),
        hold,
        seed: 7,
        events,
        feedback_gain: [1.0; 4],
    }
}

/// The adaptive mission on the stand-ins with `events` typed into them,
/// each record handed to `sink`.
fn adaptive_with_events(
    p: &Profile,
    events: [Option<(f64, ServoCommand)>; 4],
    sink: impl FnMut(&FlightRecord),
) -> Result<FlightResult, gateway::error::GatewayError> {
    let opts = RunnerOptions {
        record_hz: 0.0,
        profile: Some(p),
        hil: Some(bench(HoldMode::Hold, events)),
        ..RunnerOptions::default()
    };
    fly_with(&spec(true), &AutopilotParams::default(), opts, sink)
}

fn spec(adaptive: bool) -> RunSpec {
    RunSpec {
        adaptive,
        ..RunSpec::nominal(1)
    }
}

fn flight(
    profile: &Profile,
    spec: &RunSpec,
    hil: Option<HilBench>,
    launch_tick: Option<u64>,
) -> FlightResult {
    let opts = RunnerOptions {
        record_hz: 0.0,
        profile: Some(profile),
        hil,
        control_phase: launch_tick.map(|t| ControlPhase {
            after_tick: 3,
            launch_tick: Some(t),
        }),
        ..RunnerOptions::default()
    };
    fly(spec, &AutopilotParams::default(), opts).unwrap_or_else(|e| panic!("flight: {e}"))
}

/// Where `r`'s catapult fired in its plant's transmit schedule.
fn launch_of(r: &FlightResult) -> Option<u64> {
    r.launch_tick.map(|(t, period)| t % period)
}

/// J_traj of `adaptive`, and of the nominal in the same set-up, per seed,
/// the launch on `launch_tick` of the plant's schedule (or where the
/// arming put it).
fn j_traj(
    profile: &Profile,
    hil: Option<HilBench>,
    seed: u64,
    launch_tick: Option<u64>,
) -> (f64, f64, FlightResult) {
    let spec = |adaptive| RunSpec {
        adaptive,
        ..RunSpec::nominal(seed)
    };
    let a = flight(profile, &spec(true), hil, launch_tick);
    let n = flight(profile, &spec(false), hil, launch_tick);
    assert!(a.metrics.completed, "{hil:?}: {}", a.metrics.why_ended);
    assert!(n.metrics.completed, "{hil:?}: {}", n.metrics.why_ended);
    assert_eq!(a.supervisor.faulty, 0, "{hil:?}: a healthy servo flagged");
    assert_eq!(n.supervisor.faulty, 0, "{hil:?}: a healthy servo flagged");
    (a.metrics.j_traj, n.metrics.j_traj, a)
}

#[test]
fn the_mission_flies_on_the_hardware_servos_reports() {
    let emulated = hil_profile(Hardware::NONE);
    let hil = hil_profile(Hardware::ALL);
    let mut sums = [0.0; 6];
    for seed in 1..=3 {
        let (ha, hn, r) = j_traj(&hil, Some(bench(HoldMode::Hold, [None; 4])), seed, None);
        // the all-emulated flight with its launch on the HIL flight's
        // tick: the launch's phase against the 10 Hz GNSS fixes alone
        // moves J_traj by 30 % (issue R)
        let (ea, en, _) = j_traj(&emulated, None, seed, launch_of(&r));
        let (xa, xn, _) = j_traj(
            &hil,
            Some(bench(HoldMode::Extrapolate, [None; 4])),
            seed,
            None,
        );
        let ages = r.feedback_ages.map(|a| a.expect("every servo is hardware"));
        for a in ages {
            // 50 Hz reports: at most one period plus a step old
            assert!(a.max_us <= 21_500.0 && a.p50_us > 5_000.0, "{a:?}");
        }
        println!(
            "seed {seed}: J_traj adaptive/nominal (m): emulated {ea:.3}/{en:.3}, HIL hold {ha:.3}/{hn:.3}, HIL extrapolate {xa:.3}/{xn:.3}; report age p50 {:.1} p99 {:.1} ms",
            ages[0].p50_us / 1e3,
            ages[0].p99_us / 1e3
        );
        for (k, v) in [ea, en, ha, hn, xa, xn].into_iter().enumerate() {
            sums[k] += v / 3.0;
        }
    }
    let [ea, en, ha, hn, xa, _] = sums;
    println!(
        "means over seeds 1-3: emulated {ea:.3}/{en:.3} m, HIL hold {ha:.3}/{hn:.3} m, extrapolate {xa:.3} m"
    );
    // Holding costs nothing against extrapolating (the servos' own lag
    // dwarfs half a report period): the default stays the simpler hold.
    assert!((xa / ha - 1.0).abs() < 0.03, "hold {ha} extrapolate {xa}");
    // The adaptive autopilot beats the nominal on the real servos too.
    assert!(ha < hn, "HIL adaptive {ha} nominal {hn}");
    // Against the all-emulated flight launched on the same tick of the
    // plant's schedule, the HIL flight is within 10 % (the bound;
    // about 1 % measured): the stand-ins' own dynamics and 50 Hz reports
    // cost that little.
    assert!((ha / ea - 1.0).abs() < 0.10, "HIL {ha} emulated {ea}");
}

#[allow(clippy::expect_used)] // a test helper: a flight that fails fails the test
/// The left aileron stuck at 10° on the bench at 40 s: flagged within a
/// second, only it, and the adaptive autopilot beats the nominal.
fn stuck_aileron_is_flagged_and_the_adaptive_autopilot_tracks(p: &Profile, what: &str) {
    let stuck = [
        Some((
            40.0,
            ServoCommand::Stuck(Surface::LeftAileron, 10f64.to_radians()),
        )),
        None,
        None,
        None,
    ];
    let mut flagged_at = None;
    let opts = || RunnerOptions {
        record_hz: 0.0,
        profile: Some(p),
        hil: Some(bench(HoldMode::Hold, stuck)),
        ..RunnerOptions::default()
    };
    let adaptive = fly_with(
        &spec(true),
        &AutopilotParams::default(),
        opts(),
        |s: &FlightRecord| {
            if flagged_at.is_none() && s.status.faulty & 1 != 0 {
                flagged_at = Some(s.t);
            }
        },
    )
    .expect("flight");
    let nominal = fly(&spec(false), &AutopilotParams::default(), opts()).expect("flight");
    let at = flagged_at.expect("the stuck aileron is flagged");
    println!(
        "{what}: stuck left aileron flagged at {at:.2} s; J_traj adaptive {:.3} m, nominal {:.3} m",
        adaptive.metrics.j_traj, nominal.metrics.j_traj
    );
    assert!((40.0..41.0).contains(&at), "flagged at {at}");
    assert_eq!(adaptive.supervisor.faulty, 0b0001, "only the stuck one");
    assert!(adaptive.metrics.completed, "{}", adaptive.metrics.why_ended);
    assert!(adaptive.metrics.j_traj < nominal.metrics.j_traj);
}

#[test]
fn a_servo_stuck_on_the_bench_is_flagged_and_the_adaptive_autopilot_still_tracks() {
    stuck_aileron_is_flagged_and_the_adaptive_autopilot_tracks(
        &hil_profile(Hardware::ALL),
        "bench DBC",
    );
}

#[test]
fn a_silent_servo_is_held_reported_and_noticed_when_it_answers() {
    let p = hil_profile(Hardware::ALL);
    let events = [
        Some((40.0, ServoCommand::Silent(Surface::Elevator))),
        Some((41.0, ServoCommand::Resume(Surface::Elevator))),
        None,
        None,
    ];
    let mut silent = Vec::new();
    let r = adaptive_with_events(&p, events, |s: &FlightRecord| {
        let on = s.status.hw_silent & 0b0100 != 0;
        if silent.last().map(|(_, o)| *o) != Some(on) {
            silent.push((s.t, on));
        }
    })
    .expect("flight");
    println!("elevator silent: {silent:?}; supervisor {:?}", r.supervisor);
    // the plant says so within its timeout (0.2 s) plus one PLANT_STATUS
    // period (100 ms), and says when it answers again
    assert_eq!(silent.len(), 3, "{silent:?}");
    assert!(
        silent[1].1 && (40.2..40.35).contains(&silent[1].0),
        "{silent:?}"
    );
    assert!(
        !silent[2].1 && (41.0..41.2).contains(&silent[2].0),
        "{silent:?}"
    );
    // the gateway flags the surface it no longer hears (and keeps it
    // flagged: a servo that dropped out is suspect), and flies on
    assert_eq!(r.supervisor.faulty, 0b0100, "{:?}", r.supervisor);
    assert!(r.metrics.completed, "{}", r.metrics.why_ended);
}

#[test]
fn a_hil_profile_needs_explicit_arming() {
    for bench in [
        Profile::bench().expect("bench"),
        dronecan_hil()
            .with_hardware(Hardware::NONE)
            .expect("no HIL"),
    ] {
        let mut bench = bench;
        bench.spec.arming.policy = ArmingPolicy::Auto;
        let e = bench
            .clone()
            .with_hardware(Hardware::ALL)
            .expect_err("auto arming")
            .to_string();
        assert!(e.contains("explicit"), "{e}");
        assert!(
            bench.with_hardware(Hardware::NONE).is_ok(),
            "no hardware: no HIL"
        );
    }
}

#[test]
fn the_example_airframe_flies_on_its_hardware_servos_through_its_calibration() {
    // reversed right-aileron and rudder servos, ratios and trims that are
    // not 1 and 0: the servo node and the plant undo them as the profile says
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../profiles/example-airframe/profile.toml");
    let example = Profile::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let hil = example
        .clone()
        .with_hardware(Hardware::ALL)
        .unwrap_or_else(|e| panic!("{e}"));
    let (ha, hn, r) = j_traj(&hil, Some(bench(HoldMode::Hold, [None; 4])), 1, None);
    let (ea, en, _) = j_traj(&example, None, 1, launch_of(&r));
    println!(
        "example airframe, J_traj adaptive/nominal: emulated {ea:.3}/{en:.3} m, HIL {ha:.3}/{hn:.3} m (launch tick {:?})",
        launch_of(&r)
    );
    assert!(r.feedback_ages.iter().all(Option::is_some));
    assert!((ha / ea - 1.0).abs() < 0.10, "HIL {ha} emulated {ea}");
}

/// A plant on a HIL bench and a gateway that is not (or the other way
/// round) never arm: the gateway would command the bench's real ESC, or
/// the plant fly its own servo model against real servos.
#[test]
fn a_gateway_and_plant_that_disagree_about_hil_never_arm() {
    use gateway::bus::mem_bus::{End, MemBus};
    use gateway::node::control_path::ControlPath;
    use gateway::node::plant_node::PlantNode;
    use gateway::node::servo_node::ServoNode;
    let hil = hil_profile(Hardware::ALL);
    let plain = hil_profile(Hardware::NONE);
    for (gw_profile, plant_profile) in [(&plain, &hil), (&hil, &plain)] {
        let spec = spec(false);
        let ap = controller::Autopilot::new(
            spec.autopilot_params(&AutopilotParams::default()),
            gw_profile.mission,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let mut ctl = ControlPath::new(ap, gw_profile).unwrap_or_else(|e| panic!("{e}"));
        let plant = plant_sim::Plant::new(spec.plant_config()).unwrap_or_else(|e| panic!("{e}"));
        let mut node = PlantNode::new(plant, plant_profile);
        let mut servos = ServoNode::new(&hil, 0b1111, ServoModel::default(), 1)
            .unwrap_or_else(|e| panic!("{e}"));
        let mut bus = MemBus::with_third_end(256);
        let mut clock = 0.0;
        for _ in 0..1000 {
            ctl.request_arm();
            ctl.step_bus(&mut bus.port(End::A), clock, 0.004);
            for _ in 0..4 {
                clock += 0.001;
                if plant_profile.hardware.any() {
                    servos.tick(&mut bus.port(End::C), clock, 0.001);
                }
                node.tick(&mut bus.port(End::B));
            }
        }
        assert!(ctl.hil_mismatch(), "the mismatch is seen");
        assert!(!ctl.supervisor().armed, "armed despite the mismatch");
        assert!(!node.launched(), "the catapult fired");
    }
}

/// A hardware servo the plant never hears from (a wrong feedback ID, a
/// servo not powered): after its timeout and the start-up grace the plant
/// reports it silent in `PLANT_STATUS`, the gateway refuses to arm and
/// names it, and nothing flies.
#[test]
fn a_servo_never_heard_from_is_reported_silent_and_the_gateway_does_not_arm() {
    let p = hil_profile(Hardware::ALL);
    let events = [
        Some((0.0, ServoCommand::Silent(Surface::Elevator))),
        None,
        None,
        None,
    ];
    let mut first_silent = None;
    let r = adaptive_with_events(&p, events, |s: &FlightRecord| {
        if first_silent.is_none() && s.status.hw_silent == 0b0100 {
            first_silent = Some(s.status);
        }
    })
    .unwrap_or_else(|e| panic!("flight: {e}"));
    println!(
        "{}; first silent status {first_silent:?}",
        r.metrics.why_ended
    );
    assert!(first_silent.is_some(), "the elevator never reported silent");
    assert!(!r.metrics.completed);
    assert!(
        r.metrics.why_ended.contains("elevator"),
        "{}",
        r.metrics.why_ended
    );
    assert!(!r.supervisor.armed, "armed without the elevator");
}

#[allow(clippy::expect_used)] // a test helper: the shipped profile must load
fn dronecan_hil() -> Profile {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../profiles/dronecan-hil-bench.toml");
    Profile::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// The DroneCAN bench with its servo nodes as hardware (`hil servos`'
/// stand-ins as nodes 20 and 21 on the third end of the bus): the plant
/// flies on their `actuator.Status` at 25 Hz, the simulated motor on the
/// gateway's throttle entry, and the mission completes near the
/// all-emulated flight.
#[test]
fn the_dronecan_bench_flies_on_its_hardware_servo_nodes() {
    let hil = dronecan_hil();
    assert_eq!(hil.hardware.surfaces, 0b1111);
    let emulated = hil.clone().with_hardware(Hardware::NONE).expect("no HIL");
    let (ha, hn, r) = j_traj(&hil, Some(bench(HoldMode::Hold, [None; 4])), 1, None);
    let (ea, en, _) = j_traj(&emulated, None, 1, launch_of(&r));
    let ages = r.feedback_ages.map(|a| a.expect("every servo is hardware"));
    println!(
        "DroneCAN bench, J_traj adaptive/nominal: emulated {ea:.3}/{en:.3} m, HIL {ha:.3}/{hn:.3} m; report age p50 {:.1} p99 {:.1} max {:.1} ms",
        ages[0].p50_us / 1e3,
        ages[0].p99_us / 1e3,
        ages[0].max_us / 1e3
    );
    for a in ages {
        // 25 Hz reports: at most one period plus a step old
        assert!(a.max_us <= 41_500.0 && a.p50_us > 15_000.0, "{a:?}");
    }
    assert!(ha < hn, "HIL adaptive {ha} nominal {hn}");
    // launched on the same tick of the plant's schedule
    assert!((ha / ea - 1.0).abs() < 0.10, "HIL {ha} emulated {ea}");
}

/// On DroneCAN too, a servo stuck on the bench is flagged within a second
/// and the adaptive autopilot beats the nominal.
#[test]
fn a_dronecan_servo_stuck_on_the_bench_is_flagged_and_the_adaptive_autopilot_still_tracks() {
    stuck_aileron_is_flagged_and_the_adaptive_autopilot_tracks(&dronecan_hil(), "DroneCAN");
}

/// The pre-arm servo check: a HIL profile that does not describe the
/// servos on the bench (the elevator's feedback read with the wrong sign,
/// the rudder's at half its scale) is caught before arming, the surfaces
/// named, and nothing flies; a profile that does passes and arms after the
/// check's 2.4 s.
#[test]
fn a_miscalibrated_servo_is_caught_by_the_pre_arm_check_and_nothing_arms() {
    use gateway::node::servo_check::{CheckPhase, Verdict};
    let p = hil_profile(Hardware::ALL);
    let mut hil = bench(HoldMode::Hold, [None; 4]);
    hil.feedback_gain = [1.0, 1.0, -1.0, 0.5];
    let opts = RunnerOptions {
        record_hz: 0.0,
        profile: Some(&p),
        hil: Some(hil),
        ..RunnerOptions::default()
    };
    let r = fly(&spec(true), &AutopilotParams::default(), opts)
        .unwrap_or_else(|e| panic!("flight: {e}"));
    let report = r.supervisor.servo_check;
    assert_eq!(report.phase, CheckPhase::Failed, "{report:?}");
    println!("{}\n{}", r.metrics.why_ended, report.describe());
    assert_eq!(
        report.verdicts,
        [
            Verdict::Follows,
            Verdict::Follows,
            Verdict::Reversed,
            Verdict::WrongScale
        ]
    );
    assert!(!r.supervisor.armed && !r.metrics.completed);
    assert!(
        r.metrics.why_ended.contains("elevator moves the wrong way")
            && r.metrics.why_ended.contains("rudder moves ×0.4"),
        "{}",
        r.metrics.why_ended
    );
    // the profile that does describe them passes
    let ok = adaptive_with_events(&p, [None; 4], |_| {}).expect("flight");
    assert!(ok.metrics.completed, "{}", ok.metrics.why_ended);
    assert_eq!(ok.supervisor.servo_check.phase, CheckPhase::Passed);
    println!("passed: {}", ok.supervisor.servo_check.describe());
}

/// A hardware ESC's own report (`ESC_FB`) reaches the plant, which logs
/// it beside the simulated motor's (`hil plant --out`'s timeseries.csv),
/// and emulates no ESC feedback of its own.
#[test]
fn a_hardware_esc_report_is_heard_beside_the_simulated_motor() {
    use gateway::bus::codec::{BusCodec, ChannelValues};
    use gateway::bus::mem_bus::{End, MemBus};
    use gateway::bus::port::CanPort;
    use gateway::node::plant_node::PlantNode;
    let p = hil_profile(Hardware::parse("esc").expect("devices"));
    let d = p.dbc().expect("a DBC profile");
    let esc_fb = d.map.route(dbc::Channel::EscRpm).expect("routed").message;
    let mut real_esc = BusCodec::new(d.db.clone(), &d.map, |_| false);
    let spec = spec(false);
    let plant = plant_sim::Plant::new(spec.plant_config()).unwrap_or_else(|e| panic!("{e}"));
    let mut node = PlantNode::new(plant, &p);
    let mut bus = MemBus::new(256);
    bus.capture(true);
    assert_eq!(node.hardware_esc(), None, "nothing heard yet");
    let mut v = ChannelValues::default();
    v.set(dbc::Channel::EscRpm, 1234.0, 0.0);
    v.set(dbc::Channel::EscCurrent, 0.5, 0.0);
    v.set(dbc::Channel::EscStatus, 0.0, 0.0);
    for k in 0..100 {
        if k % 20 == 0 {
            let f = real_esc.encode(esc_fb, &v).expect("ESC_FB");
            bus.port(End::A).send(&f, k as f64 * 0.001);
        }
        node.tick(&mut bus.port(End::B));
    }
    let (rpm, amps) = node.hardware_esc().expect("the real ESC heard");
    assert!(
        (rpm - 1234.0).abs() < 10.0 && (amps - 0.5).abs() < 0.2,
        "{rpm} {amps}"
    );
    let from_plant = bus
        .captured()
        .iter()
        .filter(|f| f.frame.id == d.db.messages[esc_fb].id)
        .count();
    // the five frames the real ESC sent are all: the plant sends none
    assert_eq!(from_plant, 5, "ESC_FB frames on the bus");
}
