//! One step of each model and law, and a simulated minute of the Section 3.3 formation.
//!
//! Run: `cargo bench -p echelon-core --bench steps` (the README has the figures).

#![allow(
    clippy::unwrap_used,
    reason = "benchmark set-up on fixed, valid inputs: a failed unwrap stops the benchmark"
)]

use echelon_core::generator::{FormationOffset, GeneratorGains, LeaderMotion, TrajectoryGenerator};
use echelon_core::paths::PathConfig;
use echelon_core::quadrotor::{ActuatorInput, Quadrotor, QuadrotorParams, QuadrotorState};
use echelon_core::scenario::Scenario;
use echelon_core::sim::Simulation;
use echelon_core::tracking::{TrackingController, TrackingGains};
use nalgebra::Vector3;

fn main() {
    divan::main();
}

/// One 50 Hz step of the trajectory generator (20), (34): 4 RK4 sub-steps.
#[divan::bench]
fn generator_step(b: divan::Bencher) {
    let mut g = TrajectoryGenerator::new(
        GeneratorGains::section_3_3(),
        FormationOffset {
            dx_m: 0.35,
            dy_m: 0.35,
            dz_m: -0.3,
        },
    )
    .unwrap();
    g.initialise(&Vector3::new(2.0, 0.0, -1.5), std::f64::consts::FRAC_PI_2);
    let mut t: f64 = 0.0;
    b.bench_local(|| {
        let (s, c) = (0.25 * t).sin_cos();
        let l = LeaderMotion {
            position_m: Vector3::new(2.0 * c, (0.5 * t).sin(), -1.5),
            velocity_mps: Vector3::new(-0.5 * s, 0.5, 0.0),
            acceleration_mps2: Vector3::zeros(),
        };
        t += 0.02;
        divan::black_box(g.step(&l, 0.02))
    });
}

/// One evaluation of the tracking controller (43)-(72), with omega_d_dot.
#[divan::bench]
fn controller_step(b: divan::Bencher) {
    let params = QuadrotorParams::default();
    let ctrl = TrackingController::new(TrackingGains::default(), params).unwrap();
    let path = PathConfig::default().build().unwrap();
    let state = QuadrotorState::in_air(Vector3::new(0.3, -0.2, -1.4), 0.1, -0.05, 0.2);
    let mut t = 0.0;
    b.bench_local(|| {
        t += 0.02;
        divan::black_box(ctrl.compute(&state, &path.sample(t)))
    });
}

/// One 1 ms RKMK4 step of the quadrotor model (36)-(42).
#[divan::bench]
fn plant_step(b: divan::Bencher) {
    let mut q = Quadrotor::new(
        QuadrotorParams::default(),
        QuadrotorState::in_air(Vector3::new(0.0, 0.0, -1e6), 0.1, 0.0, 0.0),
    )
    .unwrap();
    q.floor_enabled = false;
    let input = ActuatorInput {
        thrust_n: 0.981,
        torque_body_nm: Vector3::new(1e-4, -1e-4, 0.0),
    };
    b.bench_local(|| q.step(divan::black_box(&input), 1e-3));
}

/// A simulated minute of the Section 3.3 formation (3 vehicles, 500 Hz mocap, 1 kHz plants).
#[divan::bench(sample_count = 5)]
fn section_3_3_simulated_minute(b: divan::Bencher) {
    let scenario = Scenario::builtin("section-3-3").unwrap();
    b.bench_local(|| {
        let mut sim = Simulation::new(&scenario).unwrap();
        sim.run(60.0, |_| {});
        divan::black_box(sim.frame())
    });
}
