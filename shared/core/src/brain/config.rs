//! What a brain is built from ([`BrainConfig`], its [`Role`]) and why building one can fail
//! ([`BrainError`]).

use crate::estimator::{EstimatorConfig, EstimatorError};
use crate::firmware::ActuationMode;
use crate::generator::{FormationOffset, GeneratorError, GeneratorGains};
use crate::handover::Handover;
use crate::hold::HoldLimits;
use crate::mocap::MeasurementModel;
use crate::own_state::OwnStateConfig;
use crate::paths::{PathConfig, PathError};
use crate::quadrotor::{QuadrotorParams, QuadrotorParamsError};
use crate::tracking::{TrackingGains, TrackingGainsError};

/// What a brain is.
#[derive(Debug, Clone, PartialEq)]
pub enum Role {
    /// Flies `path`, unknown to the followers.
    Leader {
        /// The reference path.
        path: PathConfig,
    },
    /// Follows `leader` at offset `d` with the generator of Section 2.
    Follower {
        /// The leader's vehicle name.
        leader: String,
        /// `d` (2), (33), m, in the virtual follower's frame.
        offset: FormationOffset,
        /// Gains of (20) and (34).
        generator: GeneratorGains,
        /// The estimator of the leader's velocity and acceleration.
        estimator: EstimatorConfig,
        /// Its part when its leader is lost for good ([`crate::handover`]); `None`: it holds
        /// and waits for the same leader.
        handover: Option<Handover>,
    },
}

/// Everything a brain needs to be built.
#[derive(Debug, Clone, PartialEq)]
pub struct BrainConfig {
    /// The vehicle's name.
    pub name: String,
    /// Leader or follower.
    pub role: Role,
    /// The airframe, as the controller models it.
    pub params: QuadrotorParams,
    /// Tracking gains (Section 3.2).
    pub tracking: TrackingGains,
    /// Torque or body-rate actuation.
    pub actuation: ActuationMode,
    /// Filter of the vehicle's own position and velocity ([`crate::own_state`]).
    pub own_state: OwnStateConfig,
    /// What the motion capture measures, and its noise (the own-state filter's measurement model).
    pub measurement: MeasurementModel,
    /// `e_max` of the trigger (35), m.
    pub trigger_e_max_m: f64,
    /// Frames without a tracked leader pose after which the leader is lost.
    pub leader_lost_frames: u32,
    /// A leader status older than this many frames is stale.
    pub status_stale_frames: u32,
    /// Frames of a healthy leader before rejoining.
    pub rejoin_frames: u32,
    /// Frames without a tracked own pose after which the brain has failed.
    pub own_lost_frames: u32,
    /// A failed leader back within this distance of its path's current reference goes on with
    /// the path, farther it starts the path over, m.
    pub path_resume_max_m: f64,
    /// Bounds of the braking reference of the hold ([`crate::hold`]).
    pub hold: HoldLimits,
}

/// Why a brain could not be built: the part of its configuration that is invalid, with the
/// typed error of that part as its [`std::error::Error::source`].
#[derive(Debug, Clone, PartialEq)]
pub enum BrainError {
    /// The leader's path is invalid.
    Path(PathError),
    /// The leader estimator's settings are invalid.
    Estimator(EstimatorError),
    /// The generator's settings are invalid.
    Generator(GeneratorError),
    /// The generator with the hand-over offset ([`Handover::Rejoin`]) is invalid.
    HandoverGenerator(GeneratorError),
    /// The tracking gains are invalid.
    Tracking(TrackingGainsError),
    /// The vehicle parameters are invalid.
    Params(QuadrotorParamsError),
    /// The hold's limits are invalid: what [`HoldLimits::validate`] says.
    Hold(crate::hold::HoldLimitsError),
}

impl std::fmt::Display for BrainError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Path(e) => write!(f, "path: {e}"),
            Self::Estimator(e) => write!(f, "estimator: {e}"),
            Self::Generator(e) => write!(f, "generator: {e}"),
            Self::HandoverGenerator(e) => write!(f, "generator: hand-over offset: {e}"),
            Self::Tracking(e) => write!(f, "tracking: {e}"),
            Self::Params(e) => write!(f, "vehicle: {e}"),
            Self::Hold(e) => write!(f, "vehicle: hold: {e}"),
        }
    }
}

impl std::error::Error for BrainError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Path(e) => Some(e),
            Self::Estimator(e) => Some(e),
            Self::Generator(e) | Self::HandoverGenerator(e) => Some(e),
            Self::Tracking(e) => Some(e),
            Self::Params(e) => Some(e),
            Self::Hold(e) => Some(e),
        }
    }
}
