//! The brain's view of its own vehicle: the own-state filter fed with its tracked poses and the
//! acceleration its last command gives, and the count of frames it has not seen itself (for
//! [`super::transition::own_pose`]).

use super::config::BrainConfig;
use super::transition::OwnPoseFrame;
use crate::firmware::FirmwareCommand;
use crate::mocap::Measurement;
use crate::own_state::OwnStateFilter;
use crate::quadrotor::{QuadrotorParams, QuadrotorState};
use nalgebra::Vector3;

/// The vehicle's own pose and motion as its brain tracks them.
#[derive(Debug)]
pub(super) struct OwnPose {
    filter: OwnStateFilter,
    /// The thrust of the last command, clamped to the airframe's range, N.
    last_thrust_n: f64,
    /// Consecutive frames without a tracked own pose.
    missing_frames: u32,
    /// Its pose has been tracked at least once.
    ever_seen: bool,
}

impl OwnPose {
    /// The filter for `config`'s measurement model.
    pub(super) fn new(config: &BrainConfig) -> Self {
        let sigma = |name: &str| {
            config
                .measurement
                .sigmas()
                .into_iter()
                .find(|(n, _)| *n == name)
                .map(|(_, s)| s)
        };
        Self {
            filter: OwnStateFilter::new(
                config.own_state,
                sigma("position_sigma_m").unwrap_or(0.0),
                sigma("velocity_sigma_mps"),
            ),
            last_thrust_n: 0.0,
            missing_frames: 0,
            ever_seen: false,
        }
    }

    /// Takes this frame's own measurement (untracked ones count as missing) and returns the
    /// vehicle's state as the controller sees it, if it was seen: measured position and
    /// attitude filtered with the acceleration the last command gives under (38), (40) (none on
    /// the floor), measured or estimated velocity, gyro or measured angular velocity.
    pub(super) fn observe(
        &mut self,
        own: Option<&Measurement>,
        gyro_radps: Option<Vector3<f64>>,
        params: &QuadrotorParams,
    ) -> Option<QuadrotorState> {
        let Some(m) = own.filter(|m| m.tracked) else {
            self.missing_frames = self.missing_frames.saturating_add(1);
            return None;
        };
        self.missing_frames = 0;
        self.ever_seen = true;
        let r3 = m.attitude * Vector3::z();
        let on_floor = m.position_m.z > -0.02
            && self.last_thrust_n * r3.z <= params.mass_kg * params.gravity_mps2;
        let accel = if on_floor {
            Vector3::zeros()
        } else {
            -r3 * (self.last_thrust_n / params.mass_kg) + Vector3::z() * params.gravity_mps2
        };
        let (position, velocity) =
            self.filter
                .update(m.time_s, &accel, &m.position_m, m.velocity_mps.as_ref());
        Some(QuadrotorState {
            position_m: position,
            velocity_mps: velocity,
            attitude: m.attitude,
            angular_velocity_radps: gyro_radps
                .or(m.angular_velocity_radps)
                .unwrap_or_else(Vector3::zeros),
            on_ground: false,
        })
    }

    /// What the own-pose transition needs to know of this frame.
    pub(super) fn frame(&self, seen: bool) -> OwnPoseFrame {
        OwnPoseFrame {
            seen,
            missing_frames: self.missing_frames,
            ever_seen: self.ever_seen,
        }
    }

    /// Remembers the thrust of the command sent this frame (for the next frame's filter).
    pub(super) fn commanded(&mut self, command: &FirmwareCommand, params: &QuadrotorParams) {
        self.last_thrust_n = match command {
            FirmwareCommand::Torque { thrust_n, .. }
            | FirmwareCommand::BodyRate { thrust_n, .. } => {
                thrust_n.clamp(0.0, params.max_thrust_n)
            }
            FirmwareCommand::Disarm => 0.0,
        };
    }
}
