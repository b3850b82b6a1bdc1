//! The emulated motion-capture system: what a VICON-like system reports of each rigid body, and
//! the two measurement models the paper uses.
//!
//! - [`MeasurementModel::Pose`] (Section 4): the cameras give position and attitude only, at
//!   50 Hz; velocity and acceleration are estimated by the brains ([`crate::estimator`]).
//! - [`MeasurementModel::FullState`] (Section 3.3): "noise was added to the state measurement of
//!   each quadrotor": white Gaussian noise of 0.2 m on position, 0.1 m/s on linear velocity,
//!   0.01 m/s² on acceleration, 0.02 °/s on angular velocity and 0.02 ° on attitude.
//!
//! Noise is drawn from a ChaCha8 stream per rigid body, seeded from the run's seed and the body's
//! name (FNV-1a), so a run is reproducible whatever the order in which bodies appear, and a body
//! that joins late does not change the noise of the others. Latency holds each body's samples for
//! a whole number of frames; a dropout marks a frame untracked (the last tracked values are
//! repeated, as a VICON does with its occlusion flag).

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardUniform};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

const DEG: f64 = std::f64::consts::PI / 180.0;

/// What the motion-capture system measures, and with what noise (standard deviations).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum MeasurementModel {
    /// Position and attitude only (Section 4). Defaults: 0.5 mm, 0.1 °, a lab VICON.
    Pose {
        /// Standard deviation of each position coordinate's noise, m (default 0.0005).
        #[serde(default = "default_pose_position_sigma")]
        position_sigma_m: f64,
        /// Standard deviation of each component of the attitude noise, a body-frame rotation
        /// vector applied after the true attitude, rad (default 0.1°).
        #[serde(default = "default_pose_attitude_sigma")]
        attitude_sigma_rad: f64,
    },
    /// The whole state (Section 3.3), with the paper's noise as defaults.
    FullState {
        /// Standard deviation of each position coordinate's noise, m (default 0.2, Section 3.3).
        #[serde(default = "default_full_position_sigma")]
        position_sigma_m: f64,
        /// Standard deviation of each velocity component's noise, m/s (default 0.1).
        #[serde(default = "default_full_velocity_sigma")]
        velocity_sigma_mps: f64,
        /// Standard deviation of each acceleration component's noise, m/s² (default 0.01).
        #[serde(default = "default_full_acceleration_sigma")]
        acceleration_sigma_mps2: f64,
        /// Standard deviation of each body angular-velocity component's noise, rad/s (default
        /// 0.02°/s).
        #[serde(default = "default_full_rate_sigma")]
        angular_velocity_sigma_radps: f64,
        /// Standard deviation of each component of the attitude noise, a body-frame rotation
        /// vector applied after the true attitude, rad (default 0.02°).
        #[serde(default = "default_full_attitude_sigma")]
        attitude_sigma_rad: f64,
    },
}

fn default_pose_position_sigma() -> f64 {
    0.0005
}
fn default_pose_attitude_sigma() -> f64 {
    0.1 * DEG
}
fn default_full_position_sigma() -> f64 {
    0.2
}
fn default_full_velocity_sigma() -> f64 {
    0.1
}
fn default_full_acceleration_sigma() -> f64 {
    0.01
}
fn default_full_rate_sigma() -> f64 {
    0.02 * DEG
}
fn default_full_attitude_sigma() -> f64 {
    0.02 * DEG
}

impl Default for MeasurementModel {
    fn default() -> Self {
        Self::pose()
    }
}

impl MeasurementModel {
    /// Section 4's model with its defaults.
    pub fn pose() -> Self {
        Self::Pose {
            position_sigma_m: default_pose_position_sigma(),
            attitude_sigma_rad: default_pose_attitude_sigma(),
        }
    }

    /// Section 3.3's model with the paper's noise.
    pub fn full_state() -> Self {
        Self::FullState {
            position_sigma_m: default_full_position_sigma(),
            velocity_sigma_mps: default_full_velocity_sigma(),
            acceleration_sigma_mps2: default_full_acceleration_sigma(),
            angular_velocity_sigma_radps: default_full_rate_sigma(),
            attitude_sigma_rad: default_full_attitude_sigma(),
        }
    }

    /// The same model without noise.
    pub fn noiseless(&self) -> Self {
        match self {
            Self::Pose { .. } => Self::Pose {
                position_sigma_m: 0.0,
                attitude_sigma_rad: 0.0,
            },
            Self::FullState { .. } => Self::FullState {
                position_sigma_m: 0.0,
                velocity_sigma_mps: 0.0,
                acceleration_sigma_mps2: 0.0,
                angular_velocity_sigma_radps: 0.0,
                attitude_sigma_rad: 0.0,
            },
        }
    }

    /// The same model with the position noise `sigma_m`, m.
    pub fn with_position_sigma(mut self, sigma_m: f64) -> Self {
        match &mut self {
            Self::Pose {
                position_sigma_m, ..
            }
            | Self::FullState {
                position_sigma_m, ..
            } => *position_sigma_m = sigma_m,
        }
        self
    }

    /// Whether velocity, acceleration and angular velocity are measured.
    pub fn measures_rates(&self) -> bool {
        matches!(self, Self::FullState { .. })
    }

    /// Every standard deviation with its field name.
    pub fn sigmas(&self) -> Vec<(&'static str, f64)> {
        match *self {
            Self::Pose {
                position_sigma_m,
                attitude_sigma_rad,
            } => vec![
                ("position_sigma_m", position_sigma_m),
                ("attitude_sigma_rad", attitude_sigma_rad),
            ],
            Self::FullState {
                position_sigma_m,
                velocity_sigma_mps,
                acceleration_sigma_mps2,
                angular_velocity_sigma_radps,
                attitude_sigma_rad,
            } => vec![
                ("position_sigma_m", position_sigma_m),
                ("velocity_sigma_mps", velocity_sigma_mps),
                ("acceleration_sigma_mps2", acceleration_sigma_mps2),
                ("angular_velocity_sigma_radps", angular_velocity_sigma_radps),
                ("attitude_sigma_rad", attitude_sigma_rad),
            ],
        }
    }
}

/// Settings of the motion-capture emulator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MocapConfig {
    /// Frame rate, Hz. Default 50 (the paper's VICON).
    pub rate_hz: f64,
    /// What is measured and with what noise.
    pub model: MeasurementModel,
    /// Latency, whole frames. Default 0.
    pub latency_frames: u32,
    /// Probability that a body is not tracked in a frame, in [0, 1). Default 0.
    pub dropout_probability: f64,
}

impl Default for MocapConfig {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            model: MeasurementModel::default(),
            latency_frames: 0,
            dropout_probability: 0.0,
        }
    }
}

/// The true state of a rigid body, as a plant reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyTruth {
    /// NED, m.
    pub position_m: Vector3<f64>,
    /// NED, m/s.
    pub velocity_mps: Vector3<f64>,
    /// NED, m/s².
    pub acceleration_mps2: Vector3<f64>,
    /// Body → NED.
    pub attitude: UnitQuaternion<f64>,
    /// Body frame, rad/s.
    pub angular_velocity_radps: Vector3<f64>,
}

/// One motion-capture measurement of one body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Motion-capture frame number.
    pub frame: u64,
    /// Time of the frame, s.
    pub time_s: f64,
    /// Whether the body was seen in this frame; if not, the other fields repeat the last
    /// tracked values.
    pub tracked: bool,
    /// NED, m.
    pub position_m: Vector3<f64>,
    /// Body → NED.
    pub attitude: UnitQuaternion<f64>,
    /// NED, m/s ([`MeasurementModel::FullState`] only).
    pub velocity_mps: Option<Vector3<f64>>,
    /// NED, m/s² ([`MeasurementModel::FullState`] only).
    pub acceleration_mps2: Option<Vector3<f64>>,
    /// Body frame, rad/s ([`MeasurementModel::FullState`] only).
    pub angular_velocity_radps: Option<Vector3<f64>>,
}

/// FNV-1a of a name: a stable per-body seed component.
pub fn name_hash(name: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// A noise level the emulator cannot draw from: a standard deviation that is negative or not
/// finite (validated scenarios never have one: [`crate::scenario::Scenario::validate`] refuses
/// it at `mocap.model.<name>`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BadSigma {
    /// The field of [`MeasurementModel`], e.g. `position_sigma_m`.
    pub name: &'static str,
    /// Its value.
    pub sigma: f64,
}

impl std::fmt::Display for BadSigma {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} = {}: a standard deviation must be finite and >= 0",
            self.name, self.sigma
        )
    }
}

impl std::error::Error for BadSigma {}

/// Gaussian noise of one standard deviation: none at 0 (no number is drawn).
#[derive(Debug, Clone, Copy)]
struct Noise(Option<Normal<f64>>);

impl Noise {
    fn new(name: &'static str, sigma: f64) -> Result<Self, BadSigma> {
        if sigma == 0.0 {
            return Ok(Self(None));
        }
        match Normal::new(0.0, sigma) {
            Ok(n) if sigma > 0.0 => Ok(Self(Some(n))),
            _ => Err(BadSigma { name, sigma }),
        }
    }

    fn sample(&self, rng: &mut ChaCha8Rng) -> Vector3<f64> {
        match &self.0 {
            None => Vector3::zeros(),
            Some(n) => Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng)),
        }
    }
}

/// The noise of every measured quantity of a [`MeasurementModel`].
#[derive(Debug, Clone, Copy)]
struct ModelNoise {
    position: Noise,
    attitude: Noise,
    velocity: Noise,
    acceleration: Noise,
    angular_velocity: Noise,
}

impl ModelNoise {
    fn new(model: &MeasurementModel) -> Result<Self, BadSigma> {
        let sigma = |name: &'static str| {
            let s = model
                .sigmas()
                .into_iter()
                .find(|(n, _)| *n == name)
                .map_or(0.0, |(_, s)| s);
            Noise::new(name, s)
        };
        Ok(Self {
            position: sigma("position_sigma_m")?,
            attitude: sigma("attitude_sigma_rad")?,
            velocity: sigma("velocity_sigma_mps")?,
            acceleration: sigma("acceleration_sigma_mps2")?,
            angular_velocity: sigma("angular_velocity_sigma_radps")?,
        })
    }
}

/// The measurement channel of one rigid body: its noise stream, latency line and last value.
#[derive(Debug, Clone)]
pub struct BodyTracker {
    config: MocapConfig,
    noise: ModelNoise,
    rng: ChaCha8Rng,
    pipeline: VecDeque<Measurement>,
    last_tracked: Option<Measurement>,
}

impl BodyTracker {
    /// A tracker for body `name` in a run seeded with `seed`; refuses a standard deviation that
    /// is negative or not finite (there is no noise to draw in its place).
    pub fn new(config: MocapConfig, seed: u64, name: &str) -> Result<Self, BadSigma> {
        Ok(Self {
            config,
            noise: ModelNoise::new(&config.model)?,
            rng: ChaCha8Rng::seed_from_u64(seed ^ name_hash(name)),
            pipeline: VecDeque::with_capacity(config.latency_frames as usize + 1),
            last_tracked: None,
        })
    }

    /// Measures `truth` at frame `frame`, time `time_s`, and returns what the system outputs
    /// this frame (the measurement of `latency_frames` frames ago), or `None` while the latency
    /// line fills.
    pub fn measure(&mut self, frame: u64, time_s: f64, truth: &BodyTruth) -> Option<Measurement> {
        let dropped = self.config.dropout_probability > 0.0 && {
            let u: f64 = StandardUniform.sample(&mut self.rng);
            u < self.config.dropout_probability
        };
        let m = if dropped {
            match self.last_tracked {
                Some(last) => Measurement {
                    frame,
                    time_s,
                    tracked: false,
                    ..last
                },
                None => Measurement {
                    frame,
                    time_s,
                    tracked: false,
                    position_m: Vector3::zeros(),
                    attitude: UnitQuaternion::identity(),
                    velocity_mps: None,
                    acceleration_mps2: None,
                    angular_velocity_radps: None,
                },
            }
        } else {
            let rng = &mut self.rng;
            let n = &self.noise;
            // Drawn in the same order as ever: position, attitude, then the rates.
            let position_m = truth.position_m + n.position.sample(rng);
            let attitude =
                truth.attitude * UnitQuaternion::from_scaled_axis(n.attitude.sample(rng));
            let m = match self.config.model {
                MeasurementModel::Pose { .. } => Measurement {
                    frame,
                    time_s,
                    tracked: true,
                    position_m,
                    attitude,
                    velocity_mps: None,
                    acceleration_mps2: None,
                    angular_velocity_radps: None,
                },
                MeasurementModel::FullState { .. } => Measurement {
                    frame,
                    time_s,
                    tracked: true,
                    position_m,
                    attitude,
                    velocity_mps: Some(truth.velocity_mps + n.velocity.sample(rng)),
                    acceleration_mps2: Some(truth.acceleration_mps2 + n.acceleration.sample(rng)),
                    angular_velocity_radps: Some(
                        truth.angular_velocity_radps + n.angular_velocity.sample(rng),
                    ),
                },
            };
            self.last_tracked = Some(m);
            m
        };
        self.pipeline.push_back(m);
        if self.pipeline.len() > self.config.latency_frames as usize {
            self.pipeline.pop_front().map(|mut out| {
                // Reported with the frame it is delivered in; its content is older.
                out.frame = frame;
                out.time_s = time_s;
                out
            })
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{BodyTracker, MeasurementModel, MocapConfig};

    /// A standard deviation the generator cannot draw from is refused, not replaced.
    #[test]
    fn a_bad_sigma_is_refused_not_replaced() {
        for sigma in [f64::NAN, f64::INFINITY, -0.1] {
            let config = MocapConfig {
                model: MeasurementModel::pose().with_position_sigma(sigma),
                ..MocapConfig::default()
            };
            let e = BodyTracker::new(config, 1, "a").expect_err("refused");
            assert_eq!(e.name, "position_sigma_m");
            assert!(e.sigma.is_nan() || e.sigma == sigma, "{e:?}");
        }
        let noiseless = MocapConfig {
            model: MeasurementModel::full_state().noiseless(),
            ..MocapConfig::default()
        };
        assert!(BodyTracker::new(noiseless, 1, "a").is_ok());
    }
}
