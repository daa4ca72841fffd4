//! Hardware in the loop on the simulated clock (issue M): the plant flies
//! on the reports of servos that are not its own model (`hil servos`'
//! nodes, on a third end of the in-memory bus, through the same DBC codec
//! as every frame). The mission completes; J_traj stays near the
//! all-emulated flight's; a servo stuck on the "hardware" is flagged; a
//! silent one is held, reported and flagged, and its return noticed.

use controller::AutopilotParams;
use dbc::Surface;
use gateway::node::hardware_feedback::HoldMode;
use gateway::node::servo_node::{ServoCommand, ServoModel};
use gateway::profile::hardware::Hardware;
use gateway::profile::{ArmingPolicy, Profile};
use gateway::record::FlightRecord;
use gateway::sim::lockstep::{FlightResult, HilBench, RunnerOptions, fly, fly_with};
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

fn flight(profile: &Profile, spec: &RunSpec, hil: Option<HilBench>) -> FlightResult {
    let opts = RunnerOptions {
        record_hz: 0.0,
        profile: Some(profile),
        hil,
        ..RunnerOptions::default()
    };
    fly(spec, &AutopilotParams::default(), opts).unwrap_or_else(|e| panic!("flight: {e}"))
}

/// J_traj of `adaptive`, and of the nominal in the same set-up, per seed.
fn j_traj(profile: &Profile, hil: Option<HilBench>, seed: u64) -> (f64, f64, FlightResult) {
    let spec = |adaptive| RunSpec {
        adaptive,
        ..RunSpec::nominal(seed)
    };
    let a = flight(profile, &spec(true), hil);
    let n = flight(profile, &spec(false), hil);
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
        let (ea, en, _) = j_traj(&emulated, None, seed);
        let (ha, hn, r) = j_traj(&hil, Some(bench(HoldMode::Hold, [None; 4])), seed);
        let (xa, xn, _) = j_traj(&hil, Some(bench(HoldMode::Extrapolate, [None; 4])), seed);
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
    // Against the all-emulated flight the HIL flight is within 30 %: the
    // two differ by more than their servos, by the phase of the sensor
    // frames against the control step (issue R), which alone moves the
    // emulated J_traj from 0.92 m (automatic arming) to 1.17 m (explicit).
    assert!((ha / ea - 1.0).abs() < 0.30, "HIL {ha} emulated {ea}");
}

#[test]
fn a_servo_stuck_on_the_bench_is_flagged_and_the_adaptive_autopilot_still_tracks() {
    let p = hil_profile(Hardware::ALL);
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
        profile: Some(&p),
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
        "stuck left aileron flagged at {at:.2} s; J_traj adaptive {:.3} m, nominal {:.3} m",
        adaptive.metrics.j_traj, nominal.metrics.j_traj
    );
    assert!((40.0..41.0).contains(&at), "flagged at {at}");
    assert_eq!(adaptive.supervisor.faulty, 0b0001, "only the stuck one");
    assert!(adaptive.metrics.completed, "{}", adaptive.metrics.why_ended);
    assert!(adaptive.metrics.j_traj < nominal.metrics.j_traj);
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
fn a_hil_profile_needs_explicit_arming_and_a_dbc_bus() {
    let bench = Profile::bench().expect("bench");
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
    let (ha, hn, r) = j_traj(&hil, Some(bench(HoldMode::Hold, [None; 4])), 1);
    let (ea, en, _) = j_traj(&example, None, 1);
    println!(
        "example airframe, J_traj adaptive/nominal: emulated {ea:.3}/{en:.3} m, HIL {ha:.3}/{hn:.3} m"
    );
    assert!(r.feedback_ages.iter().all(Option::is_some));
    assert!((ha / ea - 1.0).abs() < 0.30, "HIL {ha} emulated {ea}");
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
