//! Section 3.3, "Trajectory tracking": the quadrotor starts upside down at p(0) = [-5 10 -10]
//! (phi = pi) and must track the lemniscate (32) at h = -1.5 m, with m = 0.1 kg,
//! Ixx = Iyy = 1e-3, Izz = 2e-3 and k1 = 0.5, k2 = 1.5, k3 = 10, k4 = 0.5, kz = 1, K = 5.
//! What must hold: the vehicle rights itself, the position error is below 1 cm after 20 s, and
//! V4 (68) does not increase along the run beyond the integration error stated below.

use echelon_core::paths::PathConfig;
use echelon_core::quadrotor::{ActuatorInput, Quadrotor, QuadrotorParams, QuadrotorState};
use echelon_core::tracking::{TrackingController, TrackingGains};
use nalgebra::Vector3;

#[test]
fn section_3_3_tracking_from_upside_down() {
    let params = QuadrotorParams::default();
    let ctrl = TrackingController::new(TrackingGains::default(), params).unwrap();
    // The lemniscate (32) at h = -1.5 m, with its analytic derivatives.
    let path = PathConfig::Lemniscate32 {
        height_m: -1.5,
        center_m: [0.0, 0.0],
    }
    .build()
    .expect("valid path");
    let lemniscate32 = |t: f64| path.sample(t);
    let start = QuadrotorState::in_air(
        Vector3::new(-5.0, 10.0, -10.0),
        std::f64::consts::PI,
        0.0,
        0.0,
    );
    let mut quad = Quadrotor::new(params, start).unwrap();
    // The paper's simulation has no floor; the vehicle falls about 12 m while it rights itself.
    quad.floor_enabled = false;
    let dt = 1e-3;
    let mut t = 0.0;
    let mut v_prev = f64::INFINITY;
    let mut worst_increase: f64 = 0.0;
    let mut err_after_20 = 0.0_f64;
    let steps = 30_000;
    for k in 0..steps {
        let t0 = t;
        let out = ctrl.compute(&quad.state, &lemniscate32(t0));
        if out.v4 > v_prev {
            worst_increase = worst_increase.max(out.v4 - v_prev);
        }
        v_prev = out.v4;
        if t0 >= 20.0 {
            err_after_20 = err_after_20.max(out.e1_m.norm());
        }
        // Continuous-time closed loop: the controller is evaluated at every RK stage.
        let mut stage = 0;
        quad.step_with(dt, |s| {
            let ts = t0 + [0.0, 0.5, 0.5, 1.0][stage.min(3)] * dt;
            stage += 1;
            let o = ctrl.compute(s, &lemniscate32(ts));
            ActuatorInput {
                thrust_n: o.thrust_n,
                torque_body_nm: o.torque_body_nm,
            }
        });
        t += dt;
        if k % 1000 == 0 {
            eprintln!(
                "t={t0:5.1} e1={:.4} V4={:.5} r3z={:.3}",
                out.e1_m.norm(),
                out.v4,
                quad.state.body_z().z
            );
        }
    }
    eprintln!(
        "worst V4 increase per step {worst_increase:e}, max |e1| after 20 s {err_after_20:e}"
    );
    assert!(
        err_after_20 < 0.01,
        "position error after 20 s: {err_after_20} m"
    );
    // V4 (68) must not increase beyond the integration error. RK4 at 1 kHz has a local error of
    // O(dt^5) times the loop's fifth derivatives; V4 falls by up to 5 per step at the start, and
    // we allow 1e-9 per step (measured: 0, V4 decreases at every step).
    assert!(worst_increase < 1e-9, "V4 increased by {worst_increase}");
    assert!(quad.state.body_z().z > 0.99, "vehicle did not right itself");
}
