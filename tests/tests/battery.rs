//! The flight battery (issue S): the plant drains its pack by the current
//! the airframe draws, the power module's frames carry voltage and current
//! over the bus (the bench DBC's BATT_STATUS, through the same codec as
//! every frame), and the gateway's estimate of the charge drawn and left
//! agrees with the plant's truth.

use controller::AutopilotParams;
use gateway::profile::Profile;
use gateway::sim::lockstep::{FlightResult, RunnerOptions, fly};
use gateway::sim::scenario::RunSpec;

fn flight(profile: &Profile) -> FlightResult {
    let opts = RunnerOptions {
        record_hz: 0.0,
        profile: Some(profile),
        ..RunnerOptions::default()
    };
    let spec = RunSpec {
        adaptive: true,
        ..RunSpec::nominal(1)
    };
    fly(&spec, &AutopilotParams::default(), opts).unwrap_or_else(|e| panic!("flight: {e}"))
}

#[test]
fn the_gateway_counts_the_charge_the_plant_drew() {
    let profile = Profile::bench().expect("bench profile");
    let r = flight(&profile);
    assert!(r.metrics.completed, "{}", r.metrics.why_ended);
    let b = r.battery;
    let e = b.estimate;
    println!(
        "battery after {:.0} s: truth drew {:.1} mAh, soc {:.4}, {:.2} V; gateway: {:.1} mAh, remaining {:.4}, {:.2} V, average {:.1} A",
        r.sim_time,
        b.true_drawn_mah,
        b.true_soc,
        b.true_voltage,
        e.discharged_mah,
        e.remaining,
        e.voltage_v,
        e.current_average_a
    );
    assert!(e.connected, "{e:?}");
    assert!(b.true_drawn_mah > 100.0, "a mission draws charge: {b:?}");
    let rel = (e.discharged_mah - b.true_drawn_mah).abs() / b.true_drawn_mah;
    assert!(rel < 0.02, "counted {e:?} against {b:?}: {rel}");
    assert!(
        (e.remaining - b.true_soc).abs() < 0.01,
        "{e:?} against {b:?}"
    );
    // 12 cells: the pack sits between 3.6 and 4.2 V per cell
    assert!(
        e.voltage_v > 12.0 * 3.6 && e.voltage_v < 12.0 * 4.2,
        "{e:?}"
    );
}

#[test]
fn a_half_charged_pack_is_judged_by_its_voltage_at_power_up() {
    let mut profile = Profile::bench().expect("bench profile");
    profile.spec.battery.initial_soc = 0.5;
    let r = flight(&profile);
    let b = r.battery;
    let e = b.estimate;
    // PX4's linear 3.6..4.05 V estimate of a LiPo at half charge (3.82 V
    // resting) is within a few percent of the truth; the charge counted
    // afterwards does not drift from it
    let start_error = e.remaining + e.discharged_mah / profile.spec.battery.capacity_mah - 0.5;
    assert!(
        start_error.abs() < 0.05,
        "{e:?}: start off by {start_error}"
    );
    assert!(
        (e.remaining - b.true_soc).abs() < 0.05,
        "{e:?} against {b:?}"
    );
}
