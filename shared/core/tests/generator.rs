//! Section 2.4: the generator alone. The leader flies the lemniscate (32), known exactly; two
//! virtual followers with d1 = [0.35 0.35], d2 = [0.35 -0.35] start from the paper's states
//! (F1: p = [3 3], u = 0.5, r = -0.5, psi = 3 pi/2; F2: p = [3 1], u = 0, r = 0.5, psi = 0) with
//! k1 = 0.2, k2 = 2, k3 = 0, K = 5. What must hold after 100 s: |e1| < 1e-3 m for both, equal
//! headings and yaw rates to within 1e-3 (Section 2.3: they do not depend on d_y), and the
//! distance between the followers 0.7 m to within 5 mm.

#![allow(
    clippy::unwrap_used,
    reason = "test code: a failed unwrap is a failed test"
)]

use echelon_core::generator::{
    FormationOffset, GeneratorGains, GeneratorWarning, LeaderMotion, TrajectoryGenerator,
    check_conditions, lyapunov_v3, trigger, wrap_angle,
};
use echelon_core::virtual_vehicle::VirtualVehicle;
use nalgebra::{Vector2, Vector3};
use std::f64::consts::PI;

fn leader32(t: f64) -> LeaderMotion {
    let (sa, ca) = (0.25 * t).sin_cos();
    let (sb, cb) = (0.5 * t).sin_cos();
    LeaderMotion {
        position_m: Vector3::new(2.0 * ca, sb, 0.0),
        velocity_mps: Vector3::new(-0.5 * sa, 0.5 * cb, 0.0),
        acceleration_mps2: Vector3::new(-0.125 * ca, -0.25 * sb, 0.0),
    }
}

fn follower(d: [f64; 2], p: [f64; 2], u: f64, r: f64, psi: f64) -> TrajectoryGenerator {
    let mut g = TrajectoryGenerator::new(
        GeneratorGains::section_2_4(),
        FormationOffset {
            dx_m: d[0],
            dy_m: d[1],
            dz_m: 0.0,
        },
    )
    .unwrap();
    g.set_vehicle(VirtualVehicle {
        position_xy_m: Vector2::new(p[0], p[1]),
        z_m: 0.0,
        heading_rad: psi,
        speed_mps: u,
        yaw_rate_radps: r,
        vz_mps: 0.0,
    });
    g
}

#[test]
fn section_2_4_two_followers_converge_to_a_rigid_formation() {
    let mut f1 = follower([0.35, 0.35], [3.0, 3.0], 0.5, -0.5, 3.0 * PI / 2.0);
    let mut f2 = follower([0.35, -0.35], [3.0, 1.0], 0.0, 0.5, 0.0);
    let dt = 0.02;
    let steps = (100.0 / dt) as usize;
    for k in 0..steps {
        let l = leader32(k as f64 * dt);
        assert!(f1.step(&l, dt) && f2.step(&l, dt));
    }
    let l = leader32(steps as f64 * dt);
    let (e1, e2) = (f1.errors(&l), f2.errors(&l));
    let (v1, v2) = (f1.vehicle(), f2.vehicle());
    let heading_gap = wrap_angle(v1.heading_rad - v2.heading_rad).abs();
    let rate_gap = (v1.yaw_rate_radps - v2.yaw_rate_radps).abs();
    let distance = (v1.position_xy_m - v2.position_xy_m).norm();
    eprintln!(
        "|e1| = {:.2e}, {:.2e}; heading gap {heading_gap:.2e} rad; yaw-rate gap {rate_gap:.2e} rad/s; \
         distance {distance:.5} m",
        e1.e1_m.norm(),
        e2.e1_m.norm()
    );
    assert!(e1.e1_m.norm() < 1e-3 && e2.e1_m.norm() < 1e-3);
    assert!(heading_gap < 1e-3, "heading gap {heading_gap}");
    assert!(rate_gap < 1e-3, "yaw-rate gap {rate_gap}");
    assert!((distance - 0.7).abs() < 5e-3, "distance {distance}");
}

#[test]
fn section_2_6_initialisation_is_an_equilibrium_for_a_leader_at_rest() {
    let mut g = TrajectoryGenerator::new(
        GeneratorGains::section_4(),
        FormationOffset {
            dx_m: 0.35,
            dy_m: -0.35,
            dz_m: -0.3,
        },
    )
    .unwrap();
    let leader = LeaderMotion {
        position_m: Vector3::new(-1.0, 0.48, -1.6),
        ..Default::default()
    };
    g.initialise(&leader.position_m, PI / 4.0);
    let start = *g.vehicle();
    for _ in 0..500 {
        g.step(&leader, 0.02);
    }
    let e = g.errors(&leader);
    assert!(e.e1_m.norm() < 1e-12 && e.e_z_m.abs() < 1e-12);
    assert!((g.vehicle().position_m() - start.position_m()).norm() < 1e-12);
    // The leader is seen at d in the follower's frame, and 0.3 m above it.
    assert!((g.vehicle().z_m - (-1.3)).abs() < 1e-12);
}

#[test]
fn zero_dx_is_an_error_and_conditions_are_reported() {
    let err = TrajectoryGenerator::new(
        GeneratorGains::default(),
        FormationOffset {
            dx_m: 0.0,
            dy_m: 0.3,
            dz_m: 0.0,
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("d_x = 0"), "{err}");
    let d = FormationOffset {
        dx_m: 0.35,
        dy_m: 0.35,
        dz_m: 0.0,
    };
    assert!(check_conditions(&d, 1.0).is_empty());
    assert!(matches!(
        check_conditions(&d, 3.0)[..],
        [GeneratorWarning::CurvatureTooHigh { .. }]
    ));
    // asin(0.35 * 2.5) = 1.065 rad > atan2(0.35, 0.35) = 0.785 rad.
    assert!(matches!(
        check_conditions(&d, 2.5)[..],
        [GeneratorWarning::InversionPossible { .. }]
    ));
    assert!(trigger([0.01, 0.02], 0.05));
    assert!(!trigger([0.01, 0.2], 0.05));
}

#[test]
fn non_finite_leader_motion_is_refused_without_touching_the_state() {
    let mut g = follower([0.35, 0.35], [3.0, 3.0], 0.5, -0.5, 0.0);
    let before = *g.vehicle();
    let mut bad = leader32(0.0);
    bad.velocity_mps.x = f64::NAN;
    assert!(!g.step(&bad, 0.02));
    assert_eq!(*g.vehicle(), before);
}

/// Theorem 1: V3 (18) does not increase once |e2| <= (sqrt 2 / 2) K. From the Section 2.4 start
/// of follower 1 with the Section 4 gains (k3 > 0, so the integral state counts), V3 is sampled
/// every 20 ms over 100 s; where the bound on e2 holds, no sample exceeds the previous one by
/// more than 1e-6. That tolerance is the integration error: within each 20 ms step the generator
/// sees the leader extrapolated at constant acceleration, which misses (32) by up to
/// |p_L'''| dt^3 / 6 = 5e-8 m (measured worst increase: 7e-8).
#[test]
fn v3_does_not_increase_once_e2_is_within_its_bound() {
    let mut g = follower([0.35, 0.35], [3.0, 3.0], 0.5, -0.5, 3.0 * PI / 2.0);
    let gains = GeneratorGains::section_4();
    let mut g4 = TrajectoryGenerator::new(gains, *g.offset()).unwrap();
    g4.set_vehicle(*g.vehicle());
    g = g4;
    let bound = std::f64::consts::FRAC_1_SQRT_2 * gains.saturation_limit;
    let dt = 0.02;
    let mut prev: Option<f64> = None;
    let (mut worst, mut checked) = (0.0_f64, 0);
    for k in 0..5000 {
        let l = leader32(k as f64 * dt);
        let e = g.errors(&l);
        let v = lyapunov_v3(&e, &g.integral_state(), &gains);
        if let Some(p) = prev
            && e.e2.norm() <= bound
        {
            worst = worst.max(v - p);
            checked += 1;
        }
        prev = Some(v);
        g.step(&l, dt);
    }
    eprintln!("V3: worst increase {worst:e} over {checked} steps");
    assert!(checked > 4000);
    assert!(worst <= 1e-6, "V3 increased by {worst}");
}
