//! The vehicle-side "firmware" of a plant: what turns a brain's command into rotor thrust and
//! torque, and what the vehicle does on its own when commands stop.
//!
//! - **Torque mode** (Section 3.2): the command is `T` and `m_ext` (41); passed through, clipped.
//! - **Body-rate mode** (Section 4): the command is `T` and a body angular velocity; an inner
//!   angular-velocity loop, as on the Blade mQX, turns it into torque by feedback linearisation of
//!   (39): `m_ext = J k_ω (ω_cmd - ω) + ω × J ω`, i.e. `ω̇ = k_ω (ω_cmd - ω)` with bandwidth `k_ω`.
//! - **Failsafe** (like PX4's offboard-loss action): with no command for
//!   [`FailsafeConfig::command_timeout_s`], the vehicle levels itself (body rate
//!   `ω = k_level Rᵀ(r₃ × u₃)`, which turns `r₃` towards `u₃` along the great circle), stops
//!   yawing, descends at [`FailsafeConfig::descent_speed_mps`] with the thrust
//!   `T = m (g + k_v (v_z - v_descent)) / r₃,z`, and cuts its motors once on the floor.
//! - **Disarm**: a command to stop the motors, honoured at once.

use crate::quadrotor::{ActuatorInput, Quadrotor, u3};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// How a brain actuates its vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ActuationMode {
    /// Thrust and body torque (Section 3.2).
    Torque,
    /// Thrust and body angular velocity, tracked by the vehicle's inner loop (Section 4).
    #[default]
    BodyRate,
}

/// A brain's command as the firmware sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FirmwareCommand {
    /// Thrust (N) and body torque (N m).
    Torque {
        /// `T` (40): collective thrust along the body's -z axis, N.
        thrust_n: f64,
        /// `m_ext` (41): external moment in the body frame (x forward, y right, z down), N m.
        torque_body_nm: Vector3<f64>,
    },
    /// Thrust (N) and body angular velocity (rad/s).
    BodyRate {
        /// `T` (40): collective thrust along the body's -z axis, N.
        thrust_n: f64,
        /// `ω_cmd`: the angular velocity the inner rate loop tracks, body frame, rad/s.
        body_rate_radps: Vector3<f64>,
    },
    /// Motors off.
    Disarm,
}

/// Settings of the inner rate loop and the failsafe.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FailsafeConfig {
    /// Time without a command after which the failsafe takes over, s. Default 0.5 (PX4's
    /// `COM_OF_LOSS_T` is 1 s; 25 mocap frames here).
    pub command_timeout_s: f64,
    /// Descent speed while the failsafe lands the vehicle, m/s. Default 0.5.
    pub descent_speed_mps: f64,
    /// Levelling gain `k_level`, 1/s. Default 4.
    pub level_gain_per_s: f64,
    /// Vertical-speed gain `k_v`, 1/s. Default 2.
    pub vertical_speed_gain_per_s: f64,
    /// Inner angular-velocity loop bandwidth `k_ω`, 1/s. Default 30.
    pub rate_loop_gain_per_s: f64,
}

impl Default for FailsafeConfig {
    fn default() -> Self {
        Self {
            command_timeout_s: 0.5,
            descent_speed_mps: 0.5,
            level_gain_per_s: 4.0,
            vertical_speed_gain_per_s: 2.0,
            rate_loop_gain_per_s: 30.0,
        }
    }
}

/// What the firmware is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FirmwareState {
    /// Following the brain's commands.
    Commanded,
    /// No command for too long: levelling, descending, landing.
    Failsafe,
    /// Motors off (disarmed, or landed by the failsafe).
    MotorsOff,
}

/// The firmware of one plant.
#[derive(Debug, Clone)]
pub struct Firmware {
    config: FailsafeConfig,
    last_command: Option<FirmwareCommand>,
    last_command_time_s: f64,
    state: FirmwareState,
}

impl Firmware {
    /// Firmware with the given settings; motors off until the first command.
    pub fn new(config: FailsafeConfig) -> Self {
        Self {
            config,
            last_command: None,
            last_command_time_s: f64::NEG_INFINITY,
            state: FirmwareState::MotorsOff,
        }
    }

    /// The current state.
    pub fn state(&self) -> FirmwareState {
        self.state
    }

    /// A command arrived at time `t_s`. A command with a non-finite number is ignored.
    pub fn command(&mut self, t_s: f64, command: FirmwareCommand) {
        let finite = match command {
            FirmwareCommand::Torque {
                thrust_n,
                torque_body_nm,
            } => thrust_n.is_finite() && torque_body_nm.iter().all(|x| x.is_finite()),
            FirmwareCommand::BodyRate {
                thrust_n,
                body_rate_radps,
            } => thrust_n.is_finite() && body_rate_radps.iter().all(|x| x.is_finite()),
            FirmwareCommand::Disarm => true,
        };
        if !finite {
            return;
        }
        self.last_command = Some(command);
        self.last_command_time_s = t_s;
        self.state = match command {
            FirmwareCommand::Disarm => FirmwareState::MotorsOff,
            _ => FirmwareState::Commanded,
        };
    }

    /// The rotor input for the vehicle at time `t_s`, updating the failsafe.
    pub fn actuate(&mut self, t_s: f64, quad: &Quadrotor) -> ActuatorInput {
        if self.state == FirmwareState::Commanded
            && t_s - self.last_command_time_s > self.config.command_timeout_s
        {
            self.state = FirmwareState::Failsafe;
        }
        match self.state {
            FirmwareState::MotorsOff => ActuatorInput::default(),
            FirmwareState::Commanded => match self.last_command {
                Some(FirmwareCommand::Torque {
                    thrust_n,
                    torque_body_nm,
                }) => ActuatorInput {
                    thrust_n,
                    torque_body_nm,
                },
                Some(FirmwareCommand::BodyRate {
                    thrust_n,
                    body_rate_radps,
                }) => ActuatorInput {
                    thrust_n,
                    torque_body_nm: self.rate_loop(quad, &body_rate_radps),
                },
                Some(FirmwareCommand::Disarm) | None => ActuatorInput::default(),
            },
            FirmwareState::Failsafe => {
                if quad.state.on_ground {
                    self.state = FirmwareState::MotorsOff;
                    return ActuatorInput::default();
                }
                let s = &quad.state;
                let r3 = s.body_z();
                let c = &self.config;
                let mut rate = s.attitude.inverse() * (r3.cross(&u3()) * c.level_gain_per_s);
                rate.z = 0.0;
                let p = quad.params();
                let thrust = p.mass_kg
                    * (p.gravity_mps2
                        + c.vertical_speed_gain_per_s * (s.velocity_mps.z - c.descent_speed_mps))
                    / r3.z.max(0.5);
                ActuatorInput {
                    thrust_n: thrust,
                    torque_body_nm: self.rate_loop(quad, &rate),
                }
            }
        }
    }

    /// `m_ext = J k_ω (ω_cmd - ω) + ω × J ω`.
    fn rate_loop(&self, quad: &Quadrotor, body_rate_radps: &Vector3<f64>) -> Vector3<f64> {
        let w = quad.state.angular_velocity_radps;
        let accel = (body_rate_radps - w) * self.config.rate_loop_gain_per_s;
        quad.torque_for_angular_acceleration(&accel, &w)
    }
}
