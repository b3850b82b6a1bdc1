//! The plant firmware of `echelon_core::firmware`, in-process: what a vehicle does on its own
//! when its brain's commands stop (the README's "its plant's failsafe levels, descends and lands
//! after `failsafe.command_timeout_s`"), and the commands it honours.

#![allow(
    clippy::unwrap_used,
    reason = "test code: a failed unwrap is a failed test"
)]

use echelon_core::firmware::{FailsafeConfig, FirmwareCommand, FirmwareState};
use echelon_core::plant::Plant;
use echelon_core::quadrotor::{QuadrotorParams, QuadrotorState};
use nalgebra::Vector3;

const PLANT_RATE_HZ: f64 = 1000.0;
const FRAME_S: f64 = 0.02;

/// Advances one 50 Hz frame at the plant rate.
fn frame(p: &mut Plant) {
    p.advance(FRAME_S, (FRAME_S * PLANT_RATE_HZ) as u32);
}

fn hover_thrust_n(p: &Plant) -> f64 {
    let q = p.quad.params();
    q.mass_kg * q.gravity_mps2
}

/// A vehicle 1.5 m up, tilted 20° in roll and 10° in pitch, hovering on commands for 1 s, then
/// abandoned by its brain: it keeps the last command for `command_timeout_s` (0.5 s), then the
/// failsafe levels it (tilt below 2° within 1.5 s of taking over), descends at the configured
/// 0.5 m/s (within 0.05 m/s once settled), touches the floor and cuts its motors; on the floor it
/// stays put.
#[test]
fn without_commands_the_failsafe_levels_descends_and_lands() {
    let config = FailsafeConfig::default();
    let mut p = Plant::new(
        QuadrotorParams::default(),
        config,
        QuadrotorState::in_air(Vector3::new(0.0, 0.0, -1.5), 0.0, 0.0, 0.0),
    )
    .unwrap();
    // One second of level hover on body-rate commands.
    for _ in 0..50 {
        p.command(FirmwareCommand::BodyRate {
            thrust_n: hover_thrust_n(&p),
            body_rate_radps: Vector3::zeros(),
        });
        frame(&mut p);
    }
    assert_eq!(p.firmware_state(), FirmwareState::Commanded);
    // The brain dies with the vehicle tilted.
    p.quad.state.attitude = nalgebra::UnitQuaternion::from_euler_angles(0.35, 0.17, 0.0);
    let last_command_s = p.time_s - FRAME_S;
    let mut took_over_s = None;
    let mut levelled_s = None;
    let mut settled_descent = Vec::new();
    let mut landed_s = None;
    for _ in 0..(20.0 / FRAME_S) as usize {
        frame(&mut p);
        let s = &p.quad.state;
        if took_over_s.is_none() && p.firmware_state() == FirmwareState::Failsafe {
            took_over_s = Some(p.time_s);
        }
        let tilt_rad = s.body_z().angle(&Vector3::z());
        if took_over_s.is_some() && levelled_s.is_none() && tilt_rad < 2f64.to_radians() {
            levelled_s = Some(p.time_s);
        }
        if levelled_s.is_some_and(|t| p.time_s > t + 1.5) && !s.on_ground {
            settled_descent.push(s.velocity_mps.z);
        }
        if p.firmware_state() == FirmwareState::MotorsOff {
            landed_s = Some(p.time_s);
            break;
        }
    }
    let took_over_s = took_over_s.expect("the failsafe never took over");
    let waited_s = took_over_s - last_command_s;
    assert!(
        waited_s > config.command_timeout_s && waited_s <= config.command_timeout_s + FRAME_S,
        "took over {waited_s} s after the last command (timeout {} s)",
        config.command_timeout_s
    );
    let levelled_s = levelled_s.expect("never levelled");
    assert!(
        levelled_s - took_over_s < 1.5,
        "levelled {} s after taking over",
        levelled_s - took_over_s
    );
    assert!(
        settled_descent.len() > 25,
        "too short a descent to judge: {} frames",
        settled_descent.len()
    );
    for vz in &settled_descent {
        assert!(
            (vz - config.descent_speed_mps).abs() < 0.05,
            "descending at {vz} m/s, not {}",
            config.descent_speed_mps
        );
    }
    let landed_s = landed_s.expect("never landed");
    eprintln!(
        "failsafe after {waited_s:.3} s, level after {:.2} s more, {} frames of settled descent, \
         landed {:.2} s after taking over",
        levelled_s - took_over_s,
        settled_descent.len(),
        landed_s - took_over_s
    );
    let s = p.quad.state;
    assert!(s.on_ground, "motors off in the air");
    assert!(
        s.position_m.z.abs() < 1e-6,
        "landed at z = {}",
        s.position_m.z
    );
    assert!(
        landed_s - took_over_s < 1.5 + 1.5 / config.descent_speed_mps + 1.0,
        "landing took {} s",
        landed_s - took_over_s
    );
    // Motors off on the floor: it stays there.
    let at = s.position_m;
    for _ in 0..50 {
        frame(&mut p);
    }
    assert_eq!(p.firmware_state(), FirmwareState::MotorsOff);
    assert!((p.quad.state.position_m - at).norm() < 1e-9);
    assert_eq!(p.last_input.thrust_n, 0.0);
}

/// A command after the failsafe took over gives the brain the vehicle back at once.
#[test]
fn a_command_after_the_failsafe_took_over_is_honoured() {
    let mut p = Plant::new(
        QuadrotorParams::default(),
        FailsafeConfig::default(),
        QuadrotorState::in_air(Vector3::new(0.0, 0.0, -2.0), 0.0, 0.0, 0.0),
    )
    .unwrap();
    p.command(FirmwareCommand::BodyRate {
        thrust_n: hover_thrust_n(&p),
        body_rate_radps: Vector3::zeros(),
    });
    for _ in 0..30 {
        frame(&mut p);
    }
    assert_eq!(p.firmware_state(), FirmwareState::Failsafe);
    p.command(FirmwareCommand::BodyRate {
        thrust_n: 2.0 * hover_thrust_n(&p),
        body_rate_radps: Vector3::zeros(),
    });
    frame(&mut p);
    assert_eq!(p.firmware_state(), FirmwareState::Commanded);
    assert!((p.last_input.thrust_n - 2.0 * hover_thrust_n(&p)).abs() < 1e-12);
}

/// A command with a non-finite number is ignored: it neither reaches the rotors nor resets the
/// command timeout. A disarm stops the motors at once, in the air too.
#[test]
fn non_finite_commands_are_ignored_and_disarm_is_immediate() {
    let mut p = Plant::new(
        QuadrotorParams::default(),
        FailsafeConfig::default(),
        QuadrotorState::in_air(Vector3::new(0.0, 0.0, -2.0), 0.0, 0.0, 0.0),
    )
    .unwrap();
    let hover = hover_thrust_n(&p);
    p.command(FirmwareCommand::BodyRate {
        thrust_n: hover,
        body_rate_radps: Vector3::zeros(),
    });
    frame(&mut p);
    for bad in [f64::NAN, f64::INFINITY] {
        p.command(FirmwareCommand::Torque {
            thrust_n: bad,
            torque_body_nm: Vector3::zeros(),
        });
        p.command(FirmwareCommand::BodyRate {
            thrust_n: hover,
            body_rate_radps: Vector3::new(0.0, bad, 0.0),
        });
    }
    frame(&mut p);
    assert!(
        (p.last_input.thrust_n - hover).abs() < 1e-12,
        "a bad command reached the rotors"
    );
    // The bad commands did not refresh the timeout: 0.5 s after the last good one, failsafe.
    for _ in 0..25 {
        p.command(FirmwareCommand::BodyRate {
            thrust_n: f64::NAN,
            body_rate_radps: Vector3::zeros(),
        });
        frame(&mut p);
    }
    assert_eq!(p.firmware_state(), FirmwareState::Failsafe);
    p.command(FirmwareCommand::Disarm);
    frame(&mut p);
    assert_eq!(p.firmware_state(), FirmwareState::MotorsOff);
    assert_eq!(p.last_input.thrust_n, 0.0);
}
