//! The DroneCAN node table on the in-memory bus, through the same frames
//! as on SocketCAN: the gateway hears every emulated node, learns its
//! name by GetNodeInfo, and flags the surfaces of a servo node whose
//! heartbeat stops (and only those), 3 s after its last NodeStatus.

#![allow(clippy::expect_used)] // test set-up

use controller::{Autopilot, AutopilotParams};
use gateway::bus::mem_bus::{End, MemBus};
use gateway::node::control_path::ControlPath;
use gateway::node::plant_node::PlantNode;
use gateway::profile::Profile;
use plant_sim::{Plant, PlantConfig};

fn profile() -> Profile {
    let p =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../profiles/dronecan-bench.toml");
    Profile::load(&p).expect("dronecan-bench profile")
}

#[test]
fn silent_servo_node_flags_its_surfaces() {
    let p = profile();
    let ap = Autopilot::new(AutopilotParams::default(), p.mission).expect("autopilot");
    let mut ctl = ControlPath::new(ap, &p).expect("control path");
    let plant = Plant::new(PlantConfig::aerosonde(1)).expect("plant");
    let mut node = PlantNode::new(plant, &p);
    let mut bus = MemBus::new(4096);
    let mut t = 0.0;
    // one 4 ms control cycle and four physics ticks, on the plant's clock
    // as in the lockstep runner (it stands still until launch)
    let mut run = |ctl: &mut ControlPath, node: &mut PlantNode, secs: f64, t: &mut f64| {
        let end = *t + secs;
        while *t < end {
            ctl.step_bus(&mut bus.port(End::A), node.plant().time(), 0.004);
            for _ in 0..4 {
                node.tick(&mut bus.port(End::B));
            }
            *t += 0.004;
        }
    };
    run(&mut ctl, &mut node, 3.0, &mut t);
    assert!(ctl.supervisor().armed, "armed once every servo answered");
    let l = ctl.dronecan().expect("DroneCAN");
    let ids: Vec<u8> = l.nodes().iter().map(|e| e.id).collect();
    assert_eq!(ids, [20, 21, 30, 40], "every emulated node heard");
    let names: Vec<String> = l
        .summary()
        .as_slice()
        .iter()
        .map(|n| format!("{:?}", n.name))
        .collect();
    assert_eq!(
        names,
        [
            "\"org.hil.plant.servo020\"",
            "\"org.hil.plant.servo021\"",
            "\"org.hil.plant.esc\"",
            "\"org.hil.plant.sensors\""
        ]
    );
    assert_eq!(ctl.supervisor().faulty, 0);
    assert!(node.set_heartbeat(21, false));
    // its last NodeStatus was at most 1 s ago: not offline within 1.9 s
    run(&mut ctl, &mut node, 1.9, &mut t);
    assert_eq!(ctl.supervisor().faulty, 0, "not yet: 3 s offline timeout");
    run(&mut ctl, &mut node, 2.2, &mut t);
    assert_eq!(
        ctl.supervisor().faulty,
        0b1100,
        "elevator and rudder (node 21)"
    );
    let s = ctl.dronecan().expect("DroneCAN").summary();
    let n21 = s.as_slice().iter().find(|n| n.id == 21).expect("node 21");
    assert!(!n21.ok && n21.age_s > 3.0, "{n21:?}");
    assert_eq!(
        ctl.dronecan()
            .expect("DroneCAN")
            .dronecan_stats()
            .rx
            .crc_errors,
        0
    );
}

/// Before launch the simulated time stands still; the emulated nodes must
/// keep talking all the same, or a gateway that starts after the plant
/// never hears a servo and never arms.
#[test]
fn plant_nodes_talk_before_launch() {
    let p = profile();
    let plant = Plant::new(PlantConfig::aerosonde(1)).expect("plant");
    let mut node = PlantNode::new(plant, &p);
    let mut bus = MemBus::new(1 << 16);
    for _ in 0..1000 {
        node.tick(&mut bus.port(End::B));
    }
    let first = bus.stats(End::B).sent;
    for _ in 0..1000 {
        node.tick(&mut bus.port(End::B));
    }
    let second = bus.stats(End::B).sent - first;
    assert_eq!(node.plant().time(), 0.0, "not launched");
    // 1 s of AHRS (250 × 5 frames), servo status (4 × 25 × 2), heartbeats…
    assert!(
        second > 1400,
        "{second} frames in the second second before launch"
    );
}
