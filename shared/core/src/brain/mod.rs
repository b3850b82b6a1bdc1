//! A vehicle's "brain": the state machine that turns motion-capture frames into commands, shared by
//! the leader and follower processes and by the single-process simulator, so that both run the same
//! code.
//!
//! A **leader** flies to the start of its reference path, hovers there, and starts the path when
//! the trigger (35) fires: it and every other brain are within `e_max` of their initial references
//! (Section 2.6). Then it tracks the path with the controller of Section 3.2.
//!
//! A **follower** observes only its leader: the leader's motion-capture position (through a
//! [`crate::estimator::LeaderEstimator`]) and its status (its state, whether its formation has
//! started, and where its reference starts). As Section 2.6 prescribes, its virtual vehicle is
//! initialised at zero error and `ψ_r(0) = 0` with respect to the leader's *initial reference*
//! (announced in the leader's status), the generator is off while the real vehicle flies to that
//! point, and it is turned on when the leader starts. The follower then tracks the generated
//! reference. A follower publishes the same status as a leader, with its virtual vehicle's start,
//! so that it can lead others: that is the cascade.
//!
//! States ([`BrainState`]): `Waiting` (no data yet, or not yet at the initial reference), `Ready`
//! (at it, within `e_max`), `Formation` (flying), `Hold` (leader lost: no tracked pose for
//! `leader_lost_frames` frames, or its status stale or failing; the brain brakes to rest along
//! the smooth reference of [`crate::hold`], from its position, velocity and last reference
//! acceleration at hold entry, and hovers there), `Rejoin` (leader back and healthy for
//! `rejoin_frames` frames: the generator is re-initialised at zero error and `ψ_r = 0` with
//! respect to the leader's current estimated motion, as in Section 2.6, and the vehicle converges
//! to it), `Leading` (a successor whose leader was lost: it flies on along the lost leader's last
//! observed motion and leads its siblings, [`crate::handover`]) and `Failed` (its own pose lost:
//! it repeats its last command and lets the plant's failsafe act).
//!
//! **Hand-over** ([`crate::handover`]). A follower with [`crate::handover::Handover::Successor`] does not hold when
//! its leader is lost in formation: its generator runs on on a [`crate::handover::DeadReckonedLeader`] from the
//! leader's last estimate, for the rest of the run. A follower with [`crate::handover::Handover::Rejoin`] holds,
//! takes its inputs from [`BrainInput::successor`] and [`BrainInput::successor_status`] from then
//! on (its estimator reset, its generator given the hand-over offset), and rejoins the successor
//! once it reports `Leading` and has been healthy for `rejoin_frames` frames. Neither goes back
//! to the lost leader.
//!
//! **Layout.** One frame ([`Brain::step`]) is a few named steps, each in its own module:
//! - `own`: the vehicle's own pose, filtered, and the frames it has been missing;
//! - `observe`: a follower's observation of its leader (estimate, losses, health);
//! - [`transition`]: the state machine as pure functions of what was observed this frame and
//!   the current state (table-tested without any process);
//! - `leader` and `follower`: each role carries out its transition and produces the
//!   reference (the path; or the generator, the hold, the hand-over);
//! - here: the own-pose transition, tracking (Section 3.2) into a firmware command, and the
//!   status.
//!
//! `config` and `io` hold the types a brain is built from and exchanges each frame.

mod config;
mod follower;
mod io;
mod leader;
mod observe;
mod own;
pub mod transition;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod transition_tests;

pub use crate::brain_state::BrainState;
pub use crate::handover::Handover;
pub use config::{BrainConfig, BrainError, Role};
pub use io::{
    BrainInput, BrainOutput, BrainStatus, GeneratorReport, PeerStatus, UNKNOWN_START_ERROR_M,
};

use crate::firmware::{ActuationMode, FirmwareCommand};
use crate::generator::TrajectoryGenerator;
use crate::paths::PathSample;
use crate::quadrotor::QuadrotorState;
use crate::tracking::{TrackingController, TrackingOutput};
use follower::{FollowerBrain, FollowerContext};
use leader::LeaderBrain;
use nalgebra::Vector3;
use observe::LeaderTrack;
use own::OwnPose;
use transition::{Limits, OwnPoseChange, RoleKind};

/// A brain's role and the state that goes with it.
#[derive(Debug)]
enum RoleState {
    Leader(LeaderBrain),
    Follower(Box<FollowerBrain>),
}

/// One brain.
#[derive(Debug)]
pub struct Brain {
    config: BrainConfig,
    role: RoleState,
    state: BrainState,
    tracking: TrackingController,
    own: OwnPose,
    /// The reference tracked in the previous frame (its acceleration enters the hold).
    last_reference: Option<PathSample>,
    last_command: FirmwareCommand,
}

/// The thresholds of `config`'s transitions.
fn limits_of(config: &BrainConfig) -> Limits {
    Limits {
        trigger_e_max_m: config.trigger_e_max_m,
        rejoin_frames: config.rejoin_frames,
        own_lost_frames: config.own_lost_frames,
        path_resume_max_m: config.path_resume_max_m,
    }
}

impl Brain {
    /// Builds a brain for frames at `mocap_rate_hz`.
    pub fn new(config: BrainConfig, mocap_rate_hz: f64) -> Result<Self, BrainError> {
        config.params.validate().map_err(BrainError::Params)?;
        let tracking = TrackingController::new(config.tracking, config.params)
            .map_err(BrainError::Tracking)?;
        let own = OwnPose::new(&config);
        let role = match &config.role {
            Role::Leader { path } => {
                RoleState::Leader(LeaderBrain::new(path.build().map_err(BrainError::Path)?))
            }
            Role::Follower {
                offset,
                generator,
                estimator,
                handover,
                ..
            } => {
                let main =
                    TrajectoryGenerator::new(*generator, *offset).map_err(BrainError::Generator)?;
                let estimator = estimator
                    .build(mocap_rate_hz)
                    .map_err(BrainError::Estimator)?;
                let handover_generator = match handover {
                    Some(Handover::Rejoin { offset, .. }) => Some(
                        TrajectoryGenerator::new(*generator, *offset)
                            .map_err(BrainError::HandoverGenerator)?,
                    ),
                    _ => None,
                };
                RoleState::Follower(Box::new(FollowerBrain::new(
                    main,
                    LeaderTrack::new(estimator),
                    handover.clone(),
                    handover_generator,
                )))
            }
        };
        config.hold.validate().map_err(BrainError::Hold)?;
        Ok(Self {
            config,
            role,
            state: BrainState::Waiting,
            tracking,
            own,
            last_reference: None,
            last_command: FirmwareCommand::Disarm,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &BrainConfig {
        &self.config
    }

    /// The current state.
    pub fn state(&self) -> BrainState {
        self.state
    }

    /// Without its own pose the brain can only hold as well as it can: level, no rotation,
    /// thrust equal to the weight. The plant's failsafe takes over if this brain dies too.
    fn blind_hover(&self) -> FirmwareCommand {
        let p = &self.config.params;
        let thrust_n = p.mass_kg * p.gravity_mps2;
        match self.last_command {
            FirmwareCommand::Disarm => FirmwareCommand::Disarm,
            _ => match self.config.actuation {
                ActuationMode::Torque => FirmwareCommand::Torque {
                    thrust_n,
                    torque_body_nm: Vector3::zeros(),
                },
                ActuationMode::BodyRate => FirmwareCommand::BodyRate {
                    thrust_n,
                    body_rate_radps: Vector3::zeros(),
                },
            },
        }
    }

    fn command_for(&self, out: &TrackingOutput) -> FirmwareCommand {
        match self.config.actuation {
            ActuationMode::Torque => FirmwareCommand::Torque {
                thrust_n: out.thrust_n,
                torque_body_nm: out.torque_body_nm,
            },
            ActuationMode::BodyRate => {
                let (thrust_n, body_rate_radps) = self.tracking.body_rate_command(out);
                FirmwareCommand::BodyRate {
                    thrust_n,
                    body_rate_radps,
                }
            }
        }
    }

    /// Runs one frame: own state; the role's transition and reference; the own-pose
    /// transition; tracking into a command; the end of a rejoin; the status.
    pub fn step(&mut self, input: &BrainInput<'_>) -> BrainOutput {
        let limits = limits_of(&self.config);
        let own_state = self
            .own
            .observe(input.own, input.gyro_radps, &self.config.params);
        let mut status = BrainStatus {
            state: self.state,
            is_leader: matches!(self.role, RoleState::Leader(_)),
            start_error_m: UNKNOWN_START_ERROR_M,
            ..Default::default()
        };
        let (mut reference, generator) = match &mut self.role {
            RoleState::Leader(leader) => {
                let reference = leader.step(
                    &mut self.state,
                    input.time_s,
                    own_state.as_ref(),
                    input.swarm_ready,
                    &limits,
                    &mut status,
                );
                (reference, None)
            }
            RoleState::Follower(follower) => {
                let cx = FollowerContext {
                    input,
                    own_state: own_state.as_ref(),
                    // The hold brakes from the acceleration the vehicle was tracking.
                    hold_entry_accel_mps2: self
                        .last_reference
                        .map_or_else(Vector3::zeros, |r| r.acceleration),
                    config: &self.config,
                    limits,
                };
                let (reference, report) = follower.step(&mut self.state, &cx, &mut status);
                (reference, Some(report))
            }
        };
        if self.own_pose_transition(own_state.as_ref(), input.time_s, &limits)
            && let RoleState::Leader(leader) = &mut self.role
        {
            // The path started over: this frame is already one of waiting for it.
            reference = leader.step(
                &mut self.state,
                input.time_s,
                own_state.as_ref(),
                input.swarm_ready,
                &limits,
                &mut status,
            );
        }
        let (command, tracking, reference) = self.track(own_state.as_ref(), reference, &mut status);
        self.state = transition::rejoin_complete(self.state, status.tracking_error_m, &limits);
        self.last_command = command;
        self.last_reference = tracking.is_some().then_some(reference);
        self.own.commanded(&command, &self.config.params);
        status.state = self.state;
        BrainOutput {
            command,
            status,
            reference,
            tracking,
            generator,
        }
    }

    /// [`transition::own_pose`]: its own pose lost fails the brain; back, a follower holds where
    /// it is (and rejoins), a leader goes on with its path, starts it over or waits for it
    /// ([`transition::recovered_state`]). Returns whether a leader started its path over.
    fn own_pose_transition(
        &mut self,
        own_state: Option<&QuadrotorState>,
        time_s: f64,
        limits: &Limits,
    ) -> bool {
        let frame = self.own.frame(own_state.is_some());
        match transition::own_pose(self.state, &frame, limits) {
            Some(OwnPoseChange::Lost) => self.state = BrainState::Failed,
            Some(OwnPoseChange::Back) => {
                let kind = match &self.role {
                    RoleState::Leader(l) => RoleKind::Leader {
                        path_started: l.path_started(),
                        path_error_m: own_state
                            .map_or(f64::INFINITY, |s| l.path_error_m(&s.position_m, time_s)),
                    },
                    RoleState::Follower(_) => RoleKind::Follower,
                };
                let recovery = transition::recovered_state(kind, limits);
                self.state = recovery.state;
                if let RoleState::Leader(l) = &mut self.role
                    && recovery.restart_path
                {
                    l.restart_path();
                    return true;
                }
                if let RoleState::Follower(f) = &mut self.role {
                    f.hold_from(own_state, Vector3::zeros(), &self.config.hold, time_s);
                }
            }
            None => {}
        }
        false
    }

    /// Tracking (Section 3.2): the command for `reference` from the vehicle's own state, or
    /// without either the last command (a failed brain: [`Self::blind_hover`]). Returns the
    /// command, the controller's evaluation and the reference reported (a hover at the origin
    /// when there is none).
    fn track(
        &self,
        own_state: Option<&QuadrotorState>,
        reference: Option<PathSample>,
        status: &mut BrainStatus,
    ) -> (FirmwareCommand, Option<TrackingOutput>, PathSample) {
        match (own_state, reference) {
            (Some(s), Some(r)) if self.state != BrainState::Failed => {
                let out = self.tracking.compute(s, &r);
                status.tracking_error_m = out.e1_m.norm();
                (self.command_for(&out), Some(out), r)
            }
            (_, r) => (
                if self.state == BrainState::Failed {
                    self.blind_hover()
                } else {
                    self.last_command
                },
                None,
                r.unwrap_or_else(|| PathSample::at_rest(Vector3::zeros())),
            ),
        }
    }
}
