//! The real-time control path (drain and decode frames, supervise,
//! estimate, autopilot step, encode and send) allocates nothing: a counting
//! allocator over 10 000 cycles on the in-memory bus, after warm-up, with
//! the plant node feeding real frames.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use controller::{Autopilot, AutopilotParams};
use gateway::bus::mem_bus::{End, MemBus};
use gateway::node::control_path::ControlPath;
use gateway::node::plant_node::PlantNode;
use gateway::profile::Profile;
use plant_sim::{Plant, PlantConfig};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
std::thread_local! {
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

// SAFETY: every method forwards to the system allocator with the caller's
// arguments unchanged; counting touches only a thread-local and an atomic.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded as received; the caller upholds GlobalAlloc's contract.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: forwarded as received; the caller upholds GlobalAlloc's contract.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded as received; the caller upholds GlobalAlloc's contract.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn control_path_cycles_allocate_nothing() {
    cycles_allocate_nothing(&Profile::bench().expect("bench profile"), false);
}

/// The example airframe: geodetic GNSS, calibration with reversed servos,
/// explicit arming by its safety switch.
#[test]
fn control_path_cycles_of_the_example_airframe_allocate_nothing() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../profiles/example-airframe/profile.toml");
    cycles_allocate_nothing(&Profile::load(&path).expect("example profile"), true);
}

/// DroneCAN: multi-frame transfers reassembled, the node table, the
/// heartbeats and the node-information service, all without allocation.
#[test]
fn control_path_cycles_over_dronecan_allocate_nothing() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../profiles/dronecan-bench.toml");
    cycles_allocate_nothing(&Profile::load(&path).expect("DroneCAN profile"), false);
}

#[allow(clippy::expect_used)] // a test helper: a failed set-up fails the test
fn cycles_allocate_nothing(profile: &Profile, switch: bool) {
    let mut params = AutopilotParams::default();
    params.adaptive.enabled = true;
    let ap = Autopilot::new(params, profile.mission).expect("autopilot");
    let mut ctl = ControlPath::new(ap, profile).expect("control path");
    let mut node = PlantNode::new(
        Plant::new(PlantConfig::aerosonde(3)).expect("plant"),
        profile,
    );
    let mut bus = MemBus::new(256);
    let cycle = |ctl: &mut ControlPath, node: &mut PlantNode, bus: &mut MemBus, count: bool| {
        let now = node.plant().time();
        COUNTING.with(|c| c.set(count));
        let out = ctl.step_bus(&mut bus.port(End::A), now, 0.004);
        COUNTING.with(|c| c.set(false));
        for _ in 0..4 {
            node.tick(&mut bus.port(End::B));
        }
        out
    };
    for k in 0..2000 {
        // the safety switch (if the airframe has one) pressed after 0.4 s
        node.set_safety_switch(switch && k >= 100);
        cycle(&mut ctl, &mut node, &mut bus, false);
    }
    assert!(ctl.supervisor().armed, "armed during warm-up");
    let before = ALLOCS.load(Ordering::Relaxed);
    let mut commanded = 0;
    for _ in 0..10_000 {
        if cycle(&mut ctl, &mut node, &mut bus, true).is_some() {
            commanded += 1;
        }
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    assert_eq!(commanded, 10_000);
    assert!(
        ctl.rx_stats().accepted > 10_000,
        "frames flowed: {:?}",
        ctl.rx_stats()
    );
    assert_eq!(
        after - before,
        0,
        "the control path allocated {} times",
        after - before
    );
}
