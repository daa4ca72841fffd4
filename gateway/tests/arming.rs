//! Explicit arming and disarming on the in-memory bus, through the same
//! frames as on SocketCAN: with the example airframe's profile nothing is
//! commanded before the arm request (here its safety switch), and a
//! disarm leaves the surfaces at trim and the ESC disarmed at zero, then
//! silence.

use controller::{Autopilot, AutopilotParams};
use dbc::{Channel, Surface};
use gateway::bus::mem_bus::{End, MemBus};
use gateway::node::control_path::ControlPath;
use gateway::node::plant_node::PlantNode;
use gateway::profile::Profile;
use plant_sim::{Plant, PlantConfig};

#[allow(clippy::expect_used)] // a test helper: a failed set-up fails the test
fn example() -> Profile {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../profiles/example-airframe/profile.toml");
    Profile::load(&p).expect("example profile")
}

/// One 4 ms control cycle and four physics ticks, on the plant's clock
/// as in the lockstep runner (it stands still until launch).
fn cycle(ctl: &mut ControlPath, node: &mut PlantNode, bus: &mut MemBus) {
    let now = node.plant().time();
    ctl.step_bus(&mut bus.port(End::A), now, 0.004);
    for _ in 0..4 {
        node.tick(&mut bus.port(End::B));
    }
}

#[allow(clippy::expect_used)] // a test helper: a frame that does not decode fails the test
fn command_values(p: &Profile, bus: &MemBus, c: Channel) -> Vec<f64> {
    let d = p.dbc().expect("a DBC profile");
    let r = d.map.route(c).expect("routed");
    let m = &d.db.messages[r.message];
    bus.captured()
        .iter()
        .filter(|f| f.frame.id == m.id)
        .map(|f| {
            let mut v = vec![0.0; m.signals.len()];
            m.decode(f.frame.payload(), &mut v).expect("decode");
            r.to_si(v[r.signal])
        })
        .collect()
}

/// A switch held (or stuck) from power-up is not a press: it arms only
/// after it has been seen released.
#[test]
fn a_switch_held_at_power_up_does_not_arm_until_released_and_pressed() {
    let p = example();
    let ap = Autopilot::new(AutopilotParams::default(), p.mission).expect("autopilot");
    let mut ctl = ControlPath::new(ap, &p).expect("control path");
    let mut node = PlantNode::new(Plant::new(PlantConfig::aerosonde(1)).expect("plant"), &p);
    let mut bus = MemBus::new(256);
    node.set_safety_switch(true);
    for _ in 0..500 {
        cycle(&mut ctl, &mut node, &mut bus);
    }
    assert!(ctl.supervisor().ready_to_arm && !ctl.supervisor().armed);
    node.set_safety_switch(false);
    for _ in 0..100 {
        cycle(&mut ctl, &mut node, &mut bus);
    }
    assert!(!ctl.supervisor().armed, "a release does not arm");
    node.set_safety_switch(true);
    for _ in 0..100 {
        cycle(&mut ctl, &mut node, &mut bus);
    }
    assert!(ctl.supervisor().armed, "released, then pressed: armed");
}

#[test]
fn nothing_moves_before_the_safety_switch_and_a_disarm_leaves_trim() {
    let p = example();
    let ap = Autopilot::new(AutopilotParams::default(), p.mission).expect("autopilot");
    let mut ctl = ControlPath::new(ap, &p).expect("control path");
    let mut node = PlantNode::new(Plant::new(PlantConfig::aerosonde(1)).expect("plant"), &p);
    let mut bus = MemBus::new(256);
    bus.capture(true);
    // 2 s: every servo answers, but nobody asked to arm
    for _ in 0..500 {
        cycle(&mut ctl, &mut node, &mut bus);
    }
    assert!(ctl.supervisor().ready_to_arm, "{:?}", ctl.supervisor());
    assert!(!ctl.supervisor().armed);
    assert!(
        command_values(&p, &bus, Channel::CmdThrottle).is_empty(),
        "no ESC command"
    );
    for s in Surface::ALL {
        assert!(
            command_values(&p, &bus, s.command()).is_empty(),
            "{s} commanded"
        );
    }
    assert!(!node.launched(), "the catapult waits");
    // the safety switch asks to arm
    node.set_safety_switch(true);
    for _ in 0..100 {
        cycle(&mut ctl, &mut node, &mut bus);
    }
    assert!(ctl.supervisor().armed, "{:?}", ctl.supervisor());
    assert!(node.launched(), "armed ESC command: the catapult fired");
    let arm = command_values(&p, &bus, Channel::CmdEscArm);
    assert!(arm.len() > 50 && arm.iter().all(|v| *v == 1.0));
    // disarm: one cycle of trim and a disarmed ESC at zero, then nothing
    bus.clear_captured();
    let t = node.plant().time();
    assert!(ctl.disarm(&mut bus.port(End::A), t));
    for _ in 0..50 {
        cycle(&mut ctl, &mut node, &mut bus);
    }
    assert_eq!(command_values(&p, &bus, Channel::CmdEscArm), vec![0.0]);
    assert_eq!(command_values(&p, &bus, Channel::CmdThrottle), vec![0.0]);
    for s in Surface::ALL {
        let v = command_values(&p, &bus, s.command());
        let trim = p.calibration[s.index()].to_servo(0.0);
        assert_eq!(v.len(), 1, "{s}: one disarm command, then silence");
        assert!(
            (v[0] - trim).abs() < 0.06f64.to_radians(),
            "{s}: {} vs trim {trim}",
            v[0]
        );
    }
    assert!(!node.esc_armed(), "the ESC follows the disarm");
    assert!(
        !ctl.disarm(&mut bus.port(End::A), t),
        "disarming twice sends nothing"
    );
}
