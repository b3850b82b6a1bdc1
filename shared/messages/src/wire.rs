//! Conversions between the core's types and the bus payloads of this crate ([`crate`]), in one
//! place, so that the processes and the recorder agree on what every field means.

use crate::{
    BrainState, Command, CommandMode, Pose, Reference, Role, Status, Truth, arr3, quat_to_wxyz,
    vec3,
};
use echelon_core::brain::{BrainOutput, BrainStatus, PeerStatus};
use echelon_core::firmware::FirmwareCommand;
use echelon_core::firmware::FirmwareState;
use echelon_core::mocap::{BodyTruth, Measurement};
use echelon_core::plant::Plant;

/// A plant's truth payload for frame `frame` at time `time_s`.
pub fn truth_of(plant: &Plant, frame: u64, time_s: f64, command_frame: u64) -> Truth {
    let t = plant.truth();
    let s = &plant.quad.state;
    let mut flags = 0;
    if s.on_ground {
        flags |= Truth::ON_GROUND;
    }
    match plant.firmware_state() {
        FirmwareState::Commanded => flags |= Truth::ARMED,
        FirmwareState::Failsafe => flags |= Truth::ARMED | Truth::FAILSAFE | Truth::COMMAND_STALE,
        FirmwareState::MotorsOff => {
            if s.on_ground {
                flags |= Truth::LANDED;
            }
        }
    }
    Truth {
        frame,
        time_s,
        stamp_wall_ns: 0,
        position_ned_m: arr3(&t.position_m),
        velocity_ned_mps: arr3(&t.velocity_mps),
        attitude_wxyz: quat_to_wxyz(&t.attitude),
        angular_velocity_body_radps: arr3(&t.angular_velocity_radps),
        acceleration_ned_mps2: arr3(&t.acceleration_mps2),
        thrust_n: plant.last_input.thrust_n,
        command_frame,
        flags,
        reserved: [0; 4],
    }
}

/// What the motion capture sees in a truth payload.
pub fn body_truth(t: &Truth) -> BodyTruth {
    BodyTruth {
        position_m: t.position(),
        velocity_mps: t.velocity(),
        acceleration_mps2: vec3(t.acceleration_ned_mps2),
        attitude: t.attitude(),
        angular_velocity_radps: t.angular_velocity(),
    }
}

/// The pose payload of a measurement.
pub fn pose_of(m: &Measurement) -> Pose {
    let rates = m.velocity_mps.is_some();
    let z = nalgebra::Vector3::zeros();
    Pose {
        frame: m.frame,
        time_s: m.time_s,
        stamp_wall_ns: 0,
        position_ned_m: arr3(&m.position_m),
        attitude_wxyz: quat_to_wxyz(&m.attitude),
        velocity_ned_mps: arr3(&m.velocity_mps.unwrap_or(z)),
        acceleration_ned_mps2: arr3(&m.acceleration_mps2.unwrap_or(z)),
        angular_velocity_body_radps: arr3(&m.angular_velocity_radps.unwrap_or(z)),
        tracked: u8::from(m.tracked),
        rates_valid: u8::from(rates),
        reserved: [0; 6],
    }
}

/// The measurement in a pose payload.
pub fn measurement_of(p: &Pose) -> Measurement {
    let rates = p.has_rates();
    Measurement {
        frame: p.frame,
        time_s: p.time_s,
        tracked: p.is_tracked(),
        position_m: vec3(p.position_ned_m),
        attitude: crate::quat_from_wxyz(p.attitude_wxyz),
        velocity_mps: rates.then(|| vec3(p.velocity_ned_mps)),
        acceleration_mps2: rates.then(|| vec3(p.acceleration_ned_mps2)),
        angular_velocity_radps: rates.then(|| vec3(p.angular_velocity_body_radps)),
    }
}

/// The command payload of a firmware command.
pub fn command_of(c: &FirmwareCommand, frame: u64, time_s: f64) -> Command {
    let mut out = Command {
        frame,
        time_s,
        ..Command::default()
    };
    match *c {
        FirmwareCommand::Torque {
            thrust_n,
            torque_body_nm,
        } => {
            out.mode = CommandMode::ThrustTorque as u8;
            out.thrust_n = thrust_n;
            out.torque_body_nm = arr3(&torque_body_nm);
        }
        FirmwareCommand::BodyRate {
            thrust_n,
            body_rate_radps,
        } => {
            out.mode = CommandMode::ThrustBodyRates as u8;
            out.thrust_n = thrust_n;
            out.body_rate_body_radps = arr3(&body_rate_radps);
        }
        FirmwareCommand::Disarm => out.mode = CommandMode::Disarm as u8,
    }
    out
}

/// The firmware command in a command payload (`None` for an unknown mode).
pub fn firmware_command_of(c: &Command) -> Option<FirmwareCommand> {
    Some(match CommandMode::try_from(c.mode).ok()? {
        CommandMode::ThrustTorque => FirmwareCommand::Torque {
            thrust_n: c.thrust_n,
            torque_body_nm: vec3(c.torque_body_nm),
        },
        CommandMode::ThrustBodyRates => FirmwareCommand::BodyRate {
            thrust_n: c.thrust_n,
            body_rate_radps: vec3(c.body_rate_body_radps),
        },
        CommandMode::Disarm => FirmwareCommand::Disarm,
    })
}

/// The status payload of a brain's status.
pub fn status_of(s: &BrainStatus, frame: u64, time_s: f64) -> Status {
    Status {
        frame,
        time_s,
        stamp_wall_ns: 0,
        start_error_m: s.start_error_m,
        tracking_error_m: s.tracking_error_m,
        formation_error_m: s.formation_error_m,
        state: s.state as u8,
        role: if s.is_leader {
            Role::Leader as u8
        } else {
            Role::Follower as u8
        },
        formation_started: u8::from(s.formation_started),
        start_position_ned_m: arr3(&s.start_position_m.unwrap_or_default()),
        start_heading_rad: s.start_heading_rad,
        heading_rad: s.heading_rad,
        has_start: u8::from(s.start_position_m.is_some()),
        ..Status::default()
    }
}

/// What another brain reads of a status payload.
pub fn peer_of(s: &Status) -> PeerStatus {
    PeerStatus {
        frame: s.frame,
        state: BrainState::try_from(s.state).unwrap_or(BrainState::Failed),
        formation_started: s.formation_has_started(),
        start_position_m: s
            .has_start_reference()
            .then(|| vec3(s.start_position_ned_m)),
        start_heading_rad: s.start_heading_rad,
        heading_rad: s.heading_rad,
    }
}

/// The reference payload of a brain's output: the reference handed to its tracking controller
/// and, for followers, the virtual vehicle and the generator's errors (zero for a leader).
pub fn reference_of(out: &BrainOutput, frame: u64, time_s: f64) -> Reference {
    let mut r = Reference {
        frame,
        time_s,
        ref_position_ned_m: arr3(&out.reference.position),
        ref_velocity_ned_mps: arr3(&out.reference.velocity),
        ref_acceleration_ned_mps2: arr3(&out.reference.acceleration),
        ..Reference::default()
    };
    match out.generator {
        Some(g) => {
            let v = &g.vehicle;
            r.position_ned_m = arr3(&v.position_m());
            r.heading_rad = v.heading_rad;
            r.speed_mps = v.speed_mps;
            r.yaw_rate_radps = v.yaw_rate_radps;
            r.vertical_velocity_mps = v.vz_mps;
            r.e1_m = [g.errors.e1_m.x, g.errors.e1_m.y];
            r.e2 = [g.errors.e2.x, g.errors.e2.y];
            r.xi = [g.xi.x, g.xi.y];
            r.psi_r_rad = g.errors.psi_r_rad;
            r.e_z_m = g.errors.e_z_m;
            r.generator_on = u8::from(g.on);
        }
        None => {
            // A leader: its "virtual vehicle" is its reference itself.
            r.position_ned_m = r.ref_position_ned_m;
            r.heading_rad = out.status.heading_rad;
        }
    }
    r
}
