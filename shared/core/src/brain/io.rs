//! One frame in and out of a brain: its inputs ([`BrainInput`], with the [`PeerStatus`] it reads
//! of other brains) and its outputs ([`BrainOutput`]: the command, the [`BrainStatus`] it
//! publishes, the reference and the generator's [`GeneratorReport`]).

use crate::brain_state::BrainState;
use crate::firmware::FirmwareCommand;
use crate::generator::GeneratorErrors;
use crate::mocap::Measurement;
use crate::paths::PathSample;
use crate::tracking::TrackingOutput;
use crate::virtual_vehicle::VirtualVehicle;
use nalgebra::{Vector2, Vector3};

/// The start error reported before the start reference is known, m: finite (it travels on the
/// bus) and never below any trigger threshold.
pub const UNKNOWN_START_ERROR_M: f64 = 1e9;

/// What a brain reads of another brain's status.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PeerStatus {
    /// Frame the status was published for.
    pub frame: u64,
    /// Its state.
    pub state: BrainState,
    /// Its formation is flying: a leader's path has started, a follower's generator is on.
    pub formation_started: bool,
    /// Where its reference starts (path start, or virtual vehicle's initial position), NED, m.
    pub start_position_m: Option<Vector3<f64>>,
    /// Heading of its reference at the start, rad.
    pub start_heading_rad: f64,
    /// Heading of its reference now, rad.
    pub heading_rad: f64,
}

/// One frame's inputs.
#[derive(Debug, Clone, Copy)]
pub struct BrainInput<'a> {
    /// Motion-capture frame number.
    pub frame: u64,
    /// Frame time, s.
    pub time_s: f64,
    /// Time since the previous frame, s.
    pub dt_s: f64,
    /// This vehicle's own measurement this frame.
    pub own: Option<&'a Measurement>,
    /// This vehicle's gyro (from its plant), body, rad/s: needed in torque mode with the pose
    /// measurement model.
    pub gyro_radps: Option<Vector3<f64>>,
    /// The leader's measurement this frame (followers).
    pub leader: Option<&'a Measurement>,
    /// The leader's latest status from an earlier frame (followers).
    pub leader_status: Option<&'a PeerStatus>,
    /// The successor's measurement this frame (followers with [`crate::handover::Handover::Rejoin`]).
    pub successor: Option<&'a Measurement>,
    /// The successor's latest status from an earlier frame (followers with
    /// [`crate::handover::Handover::Rejoin`]).
    pub successor_status: Option<&'a PeerStatus>,
    /// Every other brain of the swarm reported `Ready` (or later) in the previous frame: the rest
    /// of the trigger (35) (leaders).
    pub swarm_ready: bool,
}

/// What a brain reports about itself.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BrainStatus {
    /// State.
    pub state: BrainState,
    /// Leader (true) or follower.
    pub is_leader: bool,
    /// See [`PeerStatus::formation_started`].
    pub formation_started: bool,
    /// Distance to its initial reference `‖p - p_v(0)‖` of (35), m ([`UNKNOWN_START_ERROR_M`] if
    /// unknown).
    pub start_error_m: f64,
    /// See [`PeerStatus::start_position_m`].
    pub start_position_m: Option<Vector3<f64>>,
    /// See [`PeerStatus::start_heading_rad`].
    pub start_heading_rad: f64,
    /// See [`PeerStatus::heading_rad`].
    pub heading_rad: f64,
    /// `‖p - p_d‖` of the tracking controller, m.
    pub tracking_error_m: f64,
    /// `‖(e₁, e_z)‖` of the generator, m (followers; 0 for a leader).
    pub formation_error_m: f64,
}

impl BrainStatus {
    /// The view another brain has of this status.
    pub fn as_peer(&self, frame: u64) -> PeerStatus {
        PeerStatus {
            frame,
            state: self.state,
            formation_started: self.formation_started,
            start_position_m: self.start_position_m,
            start_heading_rad: self.start_heading_rad,
            heading_rad: self.heading_rad,
        }
    }
}

/// The generator's part of a follower's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeneratorReport {
    /// The virtual vehicle.
    pub vehicle: VirtualVehicle,
    /// Its errors with respect to the estimated leader.
    pub errors: GeneratorErrors,
    /// `ξ` (17).
    pub xi: Vector2<f64>,
    /// Whether the generator is running.
    pub on: bool,
}

/// One frame's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrainOutput {
    /// For the plant.
    pub command: FirmwareCommand,
    /// For everybody.
    pub status: BrainStatus,
    /// The reference handed to the tracking controller.
    pub reference: PathSample,
    /// The tracking controller's evaluation (when it ran).
    pub tracking: Option<TrackingOutput>,
    /// Followers: the generator.
    pub generator: Option<GeneratorReport>,
}
