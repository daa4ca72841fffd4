//! A counting global allocator shows that `Autopilot::step` allocates
//! nothing: 10 000 steps after warm-up with every adaptive law active.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use controller::{Autopilot, AutopilotParams, BodyRates, Leg, Measurements, Mission, Mode, Ne};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

std::thread_local! {
    // Only the measuring thread counts: the test harness's own threads may
    // allocate at any time.
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTING.with(|c| c.get()) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every method forwards to the system allocator with the caller's
// arguments unchanged; counting touches only a thread-local and an atomic.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded as received; the caller upholds GlobalAlloc's contract.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: forwarded as received; the caller upholds GlobalAlloc's contract.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded as received; the caller upholds GlobalAlloc's contract.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn measurements(k: usize) -> Measurements {
    let t = k as f64 * 0.004;
    Measurements {
        roll: 0.3 * (0.5 * t).sin(),
        pitch: 0.05 + 0.02 * (0.7 * t).cos(),
        yaw: 0.1 * t,
        rates: BodyRates {
            p: 0.1 * (0.5 * t).cos(),
            q: 0.01 * (0.7 * t).sin(),
            r: 0.05,
        },
        ias: 22.0,
        tas: 21.6,
        accel_x: 0.1,
        position: Ne::new(100.0 + 22.0 * t, 3.0 * (0.1 * t).sin()),
        altitude: 20.0 + (0.2 * t).sin(),
        velocity: Ne::new(22.0, 0.3 * (0.1 * t).cos()),
        climb_rate: 0.2 * (0.2 * t).cos(),
    }
}

#[test]
fn the_counter_sees_allocations() {
    let before = ALLOCS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    let v: Vec<u64> = std::hint::black_box((0..100).collect());
    COUNTING.with(|c| c.set(false));
    assert_eq!(v.len(), 100);
    assert!(ALLOCS.load(Ordering::Relaxed) > before);
}

#[test]
fn ten_thousand_steps_allocate_nothing() {
    let mut params = AutopilotParams::default();
    params.adaptive.enabled = true;
    params.adaptive.yaw_rate.enabled = true;
    let mission = Mission::new(
        Ne::new(0.0, 0.0),
        22.0,
        &[
            Leg::Takeoff {
                target: Ne::new(250.0, 0.0),
                altitude: 20.0,
            },
            Leg::Loiter {
                center: Ne::new(450.0, 65.0),
                radius: 65.0,
                direction: 1.0,
                duration: 60.0,
                altitude: 20.0,
            },
            Leg::Land {
                approach: Ne::new(500.0, -80.0),
                touchdown: Ne::new(100.0, -80.0),
            },
        ],
    )
    .expect("valid mission");
    let mut ap = Autopilot::new(params, mission).expect("valid params");
    for k in 0..1000 {
        ap.step(&measurements(k), 0.004);
    }
    let before = ALLOCS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    let mut sink = 0.0;
    for k in 1000..11_000 {
        if k == 5000 {
            ap.set_mode(Mode::Stabilized);
            ap.set_stabilized(0.2, 0.05, 0.6);
        }
        let c = ap.step(&measurements(k), 0.004);
        sink += c.elevator;
    }
    COUNTING.with(|c| c.set(false));
    let after = ALLOCS.load(Ordering::Relaxed);
    assert!(sink.is_finite());
    assert!(
        ap.telemetry().rcac_roll.steps > 1000,
        "the adaptive laws ran"
    );
    assert_eq!(
        after - before,
        0,
        "Autopilot::step allocated {} times",
        after - before
    );
}
