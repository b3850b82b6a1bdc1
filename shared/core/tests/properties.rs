//! Properties of the models: the saturation satisfies Definition 1, attitudes stay rotations over
//! long runs, a vehicle at rest on the floor with no thrust stays there, and the analytic
//! derivative of omega_d (66) matches a finite difference along a closed-loop run.

use echelon_core::paths::PathConfig;
use echelon_core::quadrotor::{ActuatorInput, Quadrotor, QuadrotorParams, QuadrotorState};
use echelon_core::saturation::Saturation;
use echelon_core::tracking::{TrackingController, TrackingGains};
use nalgebra::Vector3;
use proptest::prelude::*;

proptest! {
    /// Definition 1: sigma(0) = 0, s sigma(s) > 0 for s != 0, |sigma| < K, increasing, and
    /// sigma tends to +-K (within 1e-9 K at |s| = 20 K).
    #[test]
    fn saturation_satisfies_definition_1(k in 0.01f64..100.0, s in -1e6f64..1e6, ds in 1e-6f64..10.0) {
        let sat = Saturation::new(k).unwrap();
        prop_assert_eq!(sat.value(0.0), 0.0);
        if s != 0.0 {
            prop_assert!(s * sat.value(s) > 0.0);
        }
        prop_assert!(sat.value(s).abs() <= k);
        prop_assert!(sat.value(s + ds) >= sat.value(s));
        prop_assert!(sat.slope(s) >= 0.0 && sat.slope(s) <= 1.0);
        prop_assert!((sat.value(20.0 * k) - k).abs() < 1e-9 * k);
        prop_assert!((sat.value(-20.0 * k) + k).abs() < 1e-9 * k);
        prop_assert!(sat.integral(s) >= 0.0 && sat.integral(s).is_finite());
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4))]

    /// A million 1 ms steps under arbitrary bounded torques: the attitude quaternion keeps unit
    /// norm to 1e-12 and its rotation matrix stays orthonormal to 1e-9.
    #[test]
    fn attitude_stays_a_rotation(tx in -0.02f64..0.02, ty in -0.02f64..0.02, tz in -0.02f64..0.02) {
        let mut q = Quadrotor::new(QuadrotorParams::default(), QuadrotorState::in_air(Vector3::new(0.0, 0.0, -1e6), 0.3, -0.2, 1.0)).unwrap();
        q.floor_enabled = false;
        let input = ActuatorInput { thrust_n: 0.5, torque_body_nm: Vector3::new(tx, ty, tz) };
        for k in 0..1_000_000 {
            // Reverse the torque every second so the rates stay bounded.
            let sign = if (k / 1000) % 2 == 0 { 1.0 } else { -1.0 };
            q.step(&ActuatorInput { torque_body_nm: input.torque_body_nm * sign, ..input }, 1e-3);
        }
        let norm = q.state.attitude.coords.norm();
        prop_assert!((norm - 1.0).abs() < 1e-12, "quaternion norm {}", norm);
        let r = q.state.rotation();
        prop_assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-9);
        prop_assert!((r.determinant() - 1.0).abs() < 1e-9);
    }
}

#[test]
fn a_vehicle_at_rest_on_the_floor_with_no_thrust_stays_there() {
    let start = QuadrotorState::at_rest_on_floor(Vector3::new(1.0, -2.0, 0.0), 0.7);
    let mut q = Quadrotor::new(QuadrotorParams::default(), start).unwrap();
    for thrust in [0.0, 0.5, 0.98] {
        for _ in 0..10_000 {
            q.step(
                &ActuatorInput {
                    thrust_n: thrust,
                    torque_body_nm: Vector3::new(0.01, 0.0, 0.0),
                },
                1e-3,
            );
        }
        assert_eq!(
            q.state, start,
            "thrust {thrust} N below the weight 0.981 N moved the vehicle"
        );
    }
    // More thrust than weight lifts it off; cutting thrust lands it again, level, same yaw.
    for _ in 0..500 {
        q.step(
            &ActuatorInput {
                thrust_n: 1.2,
                torque_body_nm: Vector3::zeros(),
            },
            1e-3,
        );
    }
    assert!(!q.state.on_ground && q.state.position_m.z < -0.01);
    for _ in 0..5000 {
        q.step(&ActuatorInput::default(), 1e-3);
    }
    assert!(q.state.on_ground && q.state.position_m.z == 0.0);
    let (r, p, y) = q.state.attitude.euler_angles();
    assert!(r.abs() < 1e-12 && p.abs() < 1e-12 && (y - 0.7).abs() < 1e-9);
}

/// omega_d_dot is computed analytically; along a closed-loop run from a large error it matches
/// the central difference of omega_d to 1e-4 relative (plus 1e-5 rad/s^2).
#[test]
fn omega_d_rate_matches_a_finite_difference() {
    let params = QuadrotorParams::default();
    let ctrl = TrackingController::new(TrackingGains::default(), params).unwrap();
    let path = PathConfig::default().build().unwrap();
    let mut q = Quadrotor::new(
        params,
        QuadrotorState::in_air(Vector3::new(1.0, -1.0, -3.0), 0.4, 0.2, 0.0),
    )
    .unwrap();
    q.floor_enabled = false;
    let dt = 1e-4;
    let control = |s: &QuadrotorState, t: f64| {
        let o = ctrl.compute(s, &path.sample(t));
        ActuatorInput {
            thrust_n: o.thrust_n,
            torque_body_nm: o.torque_body_nm,
        }
    };
    let mut t = 0.0;
    let mut checked = 0;
    for k in 0..30_000 {
        let before = ctrl.compute(&q.state, &path.sample(t));
        let mut stage = 0;
        let t0 = t;
        q.step_with(dt, |s| {
            let ts = t0 + [0.0, 0.5, 0.5, 1.0][stage.min(3)] * dt;
            stage += 1;
            control(s, ts)
        });
        t += dt;
        let after = ctrl.compute(&q.state, &path.sample(t));
        if k % 1000 == 0 {
            let fd = (after.omega_d_radps - before.omega_d_radps) / dt;
            let an = (after.omega_d_rate_radps2 + before.omega_d_rate_radps2) * 0.5;
            assert!(
                (fd - an).norm() < 1e-4 * an.norm() + 1e-5,
                "t = {t}: fd {fd:?} analytic {an:?}"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 30);
}
