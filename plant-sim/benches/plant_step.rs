//! The plant alone: one physics step (servos, ESC, wind, four RK4 stages,
//! the truth's loads, sensors) in trimmed level flight, and one
//! derivative evaluation of the kind RK4 makes four times per step (the
//! 6-DOF loads: air data, aerodynamics, gravity, held propeller; then the
//! kinematics and the equations of motion).
#![allow(clippy::expect_used)] // a benchmark whose set-up fails has nothing to measure

use criterion::{Criterion, criterion_group, criterion_main};
use plant_sim::aerodynamics::AeroConstants;
use plant_sim::propulsion::propeller;
use plant_sim::rigid_body::{Gammas, WindInput, derivative, loads_with_prop};
use plant_sim::trim::trim_level;
use plant_sim::{Plant, PlantConfig, SurfaceCommands};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let cfg = PlantConfig::aerosonde(1);
    let af = cfg.airframe;
    let trim = trim_level(&af, 25.0, 100.0).expect("trim");
    let surfaces = trim.surfaces();

    let fresh =
        Plant::new_in_flight(cfg, trim.state, surfaces, trim.throttle).expect("plant in flight");
    let mut plant = fresh.clone();
    let cmd = SurfaceCommands {
        left_aileron: surfaces.left_aileron,
        right_aileron: surfaces.right_aileron,
        elevator: surfaces.elevator,
        rudder: surfaces.rudder,
        throttle: trim.throttle,
    };
    c.bench_function("plant_step_level_flight", |b| {
        b.iter(|| {
            // 20 s of open-loop flight, then again from the trim (the
            // clone is amortised over 20 000 steps)
            if plant.time() > 20.0 {
                plant = fresh.clone();
            }
            plant.set_commands(black_box(&cmd));
            plant.step();
            black_box(plant.truth().va)
        })
    });

    let k = AeroConstants::new(&af);
    let gm = Gammas::new(&af);
    let wind = WindInput::default();
    let prop = propeller(&af.propulsion, af.geometry.rho, 25.0, trim.throttle);
    let x = trim.state;
    c.bench_function("derivative_one_rk4_stage", |b| {
        b.iter(|| {
            let x = black_box(&x);
            let l = loads_with_prop(&af, &k, x, &wind, &surfaces, prop);
            black_box(derivative(af.mass.mass, &gm, x, l.force, l.moment))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
