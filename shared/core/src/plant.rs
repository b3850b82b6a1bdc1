//! One airframe as a plant process runs it: the model of [`crate::quadrotor`] behind the firmware of
//! [`crate::firmware`], integrated at the plant rate over each motion-capture frame.

use crate::firmware::{FailsafeConfig, Firmware, FirmwareCommand, FirmwareState};
use crate::mocap::BodyTruth;
use crate::quadrotor::{
    ActuatorInput, Quadrotor, QuadrotorParams, QuadrotorParamsError, QuadrotorState, u3,
};
use nalgebra::Vector3;

/// What an airframe needs to start, from
/// [`ValidScenario::plant_config`](crate::scenario::ValidScenario::plant_config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantConfig {
    /// The airframe.
    pub params: QuadrotorParams,
    /// Its firmware's rate loop and failsafe.
    pub failsafe: FailsafeConfig,
    /// Where and how it starts.
    pub initial: QuadrotorState,
    /// Integration rate, Hz; a whole multiple of the mocap rate.
    pub plant_rate_hz: f64,
    /// Motion-capture rate, Hz: the lockstep frame length.
    pub mocap_rate_hz: f64,
}

impl PlantConfig {
    /// Integration steps per motion-capture frame.
    pub fn substeps(&self) -> u32 {
        (self.plant_rate_hz / self.mocap_rate_hz).round().max(1.0) as u32
    }

    /// The airframe at its initial state, time 0.
    pub fn build(&self) -> Result<Plant, QuadrotorParamsError> {
        Plant::new(self.params, self.failsafe, self.initial)
    }
}

/// An airframe with its firmware.
#[derive(Debug, Clone)]
pub struct Plant {
    /// The rigid body.
    pub quad: Quadrotor,
    /// The firmware.
    pub firmware: Firmware,
    /// The rotor input applied in the last sub-step.
    pub last_input: ActuatorInput,
    /// Simulation time, s.
    pub time_s: f64,
}

impl Plant {
    /// An airframe in `state` at time 0.
    pub fn new(
        params: QuadrotorParams,
        failsafe: FailsafeConfig,
        state: QuadrotorState,
    ) -> Result<Self, QuadrotorParamsError> {
        Ok(Self {
            quad: Quadrotor::new(params, state)?,
            firmware: Firmware::new(failsafe),
            last_input: ActuatorInput::default(),
            time_s: 0.0,
        })
    }

    /// Hands a command to the firmware.
    pub fn command(&mut self, command: FirmwareCommand) {
        self.firmware.command(self.time_s, command);
    }

    /// Integrates `duration_s` in `substeps` equal steps, the firmware evaluated at each.
    pub fn advance(&mut self, duration_s: f64, substeps: u32) {
        let n = substeps.max(1);
        let h = duration_s / f64::from(n);
        for _ in 0..n {
            let input = self.firmware.actuate(self.time_s, &self.quad);
            self.last_input = self.quad.saturate(&input);
            self.quad.step(&self.last_input, h);
            self.time_s += h;
        }
    }

    /// Whether the firmware's failsafe is active or the motors are off.
    pub fn firmware_state(&self) -> FirmwareState {
        self.firmware.state()
    }

    /// The inertial acceleration under the last input, NED, m/s² (zero on the floor).
    pub fn acceleration_mps2(&self) -> Vector3<f64> {
        let s = &self.quad.state;
        if s.on_ground {
            return Vector3::zeros();
        }
        let p = self.quad.params();
        -s.body_z() * (self.last_input.thrust_n / p.mass_kg) + u3() * p.gravity_mps2
    }

    /// What the motion capture sees, and the gyro.
    pub fn truth(&self) -> BodyTruth {
        let s = &self.quad.state;
        BodyTruth {
            position_m: s.position_m,
            velocity_mps: s.velocity_mps,
            acceleration_mps2: self.acceleration_mps2(),
            attitude: s.attitude,
            angular_velocity_radps: s.angular_velocity_radps,
        }
    }
}
