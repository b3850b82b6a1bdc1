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
//! **Hand-over** ([`crate::handover`]). A follower with [`Handover::Successor`] does not hold when
//! its leader is lost in formation: its generator runs on on a [`DeadReckonedLeader`] from the
//! leader's last estimate, for the rest of the run. A follower with [`Handover::Rejoin`] holds,
//! takes its inputs from [`BrainInput::successor`] and [`BrainInput::successor_status`] from then
//! on (its estimator reset, its generator given the hand-over offset), and rejoins the successor
//! once it reports `Leading` and has been healthy for `rejoin_frames` frames. Neither goes back
//! to the lost leader.

use crate::estimator::{EstimatorConfig, LeaderEstimator};
use crate::firmware::{ActuationMode, FirmwareCommand};
use crate::generator::{
    FormationOffset, GeneratorErrors, GeneratorGains, LeaderMotion, TrajectoryGenerator,
};
use crate::handover::DeadReckonedLeader;
pub use crate::handover::Handover;
use crate::hold::{HoldLimits, HoldProfile};
use crate::mocap::Measurement;
use crate::mocap::MeasurementModel;
use crate::own_state::{OwnStateConfig, OwnStateFilter};
use crate::paths::{PathConfig, PathSample, ReferencePath};
use crate::quadrotor::{QuadrotorParams, QuadrotorState};
use crate::tracking::{TrackingController, TrackingGains, TrackingOutput};
use crate::virtual_vehicle::VirtualVehicle;
use nalgebra::{Vector2, Vector3};

pub use crate::brain_state::BrainState;

/// The start error reported before the start reference is known, m: finite (it travels on the
/// bus) and never below any trigger threshold.
pub const UNKNOWN_START_ERROR_M: f64 = 1e9;

/// What a brain is.
#[derive(Debug, Clone, PartialEq)]
pub enum Role {
    /// Flies `path`, unknown to the followers.
    Leader { path: PathConfig },
    /// Follows `leader` at offset `d` with the generator of Section 2.
    Follower {
        leader: String,
        offset: FormationOffset,
        generator: GeneratorGains,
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
    /// Bounds of the braking reference of the hold ([`crate::hold`]).
    pub hold: HoldLimits,
}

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
    /// The successor's measurement this frame (followers with [`Handover::Rejoin`]).
    pub successor: Option<&'a Measurement>,
    /// The successor's latest status from an earlier frame (followers with
    /// [`Handover::Rejoin`]).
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

/// Why a brain could not be built.
#[derive(Debug, Clone, PartialEq)]
pub enum BrainError {
    /// The leader's path is invalid.
    Path(String),
    /// An estimator's settings are invalid.
    Estimator(String),
    /// The generator's settings are invalid.
    Generator(String),
    /// The tracking gains are invalid.
    Tracking(String),
    /// The vehicle parameters are invalid.
    Params(String),
}

impl std::fmt::Display for BrainError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Path(e) => write!(f, "path: {e}"),
            Self::Estimator(e) => write!(f, "estimator: {e}"),
            Self::Generator(e) => write!(f, "generator: {e}"),
            Self::Tracking(e) => write!(f, "tracking: {e}"),
            Self::Params(e) => write!(f, "vehicle: {e}"),
        }
    }
}

impl std::error::Error for BrainError {}

#[derive(Debug)]
enum RoleState {
    Leader {
        path: Box<dyn ReferencePath>,
        start: PathSample,
        start_heading_rad: f64,
        path_t0_s: Option<f64>,
    },
    Follower {
        generator: Box<TrajectoryGenerator>,
        estimator: Box<dyn LeaderEstimator>,
        start: Option<(Vector3<f64>, f64)>,
        generator_on: bool,
        leader_missing_frames: u32,
        leader_healthy_frames: u32,
        last_estimate: Option<LeaderMotion>,
        /// Time of the measurement `last_estimate` was made from, s.
        last_estimate_time_s: f64,
        handover: Option<Handover>,
        /// A [`Handover::Rejoin`] follower's generator with the hand-over offset, until used.
        handover_generator: Option<Box<TrajectoryGenerator>>,
        /// The hand-over happened: a successor leads, a rejoining follower follows the successor.
        handed_over: bool,
        /// A successor's virtual leader after the hand-over.
        virtual_leader: Option<DeadReckonedLeader>,
    },
}

/// One brain.
#[derive(Debug)]
pub struct Brain {
    config: BrainConfig,
    role: RoleState,
    state: BrainState,
    tracking: TrackingController,
    own_filter: OwnStateFilter,
    last_thrust_n: f64,
    own_missing_frames: u32,
    own_last: Option<Measurement>,
    hold: Option<HoldProfile>,
    /// The reference tracked in the previous frame (its acceleration enters the hold).
    last_reference: Option<PathSample>,
    last_command: FirmwareCommand,
}

fn hover(position: Vector3<f64>) -> PathSample {
    PathSample {
        position,
        velocity: Vector3::zeros(),
        acceleration: Vector3::zeros(),
        jerk: Vector3::zeros(),
        snap: Vector3::zeros(),
    }
}

fn heading_of(v: &Vector3<f64>) -> Option<f64> {
    (v.xy().norm() > 1e-6).then(|| v.y.atan2(v.x))
}

/// How far ahead [`first_motion_heading_rad`] looks for a path's first horizontal motion, s.
const FIRST_MOTION_HORIZON_S: f64 = 3600.0;
/// The step of that look-ahead, s.
const FIRST_MOTION_STEP_S: f64 = 0.01;

/// The heading of a path's first horizontal motion, rad: `ψ_L(0)` of Section 2.6, so that
/// `ψ_r(0) = 0` also for a path that starts at rest (waypoints). The path is sampled from `t = 0`
/// (within one period, at most [`FIRST_MOTION_HORIZON_S`]) until it moves; a path that never
/// moves horizontally (hover) gives 0.
fn first_motion_heading_rad(path: &dyn ReferencePath) -> f64 {
    let horizon_s = path
        .period_s()
        .map_or(FIRST_MOTION_HORIZON_S, |p| p.min(FIRST_MOTION_HORIZON_S));
    let steps = (horizon_s / FIRST_MOTION_STEP_S).ceil() as u32;
    (0..=steps)
        .find_map(|i| heading_of(&path.sample(f64::from(i) * FIRST_MOTION_STEP_S).velocity))
        .unwrap_or(0.0)
}

/// A leader's estimate `estimate`, made at `estimate_time_s`, extrapolated at constant
/// acceleration to `time_s` (a dropout's frames); an estimate of this frame is returned as is.
fn estimate_at(estimate: &LeaderMotion, estimate_time_s: f64, time_s: f64) -> LeaderMotion {
    let age_s = time_s - estimate_time_s;
    if age_s > 0.0 {
        estimate.extrapolated(age_s)
    } else {
        *estimate
    }
}

impl Brain {
    /// Builds a brain for frames at `mocap_rate_hz`.
    pub fn new(config: BrainConfig, mocap_rate_hz: f64) -> Result<Self, BrainError> {
        config
            .params
            .validate()
            .map_err(|e| BrainError::Params(e.to_string()))?;
        let tracking = TrackingController::new(config.tracking, config.params)
            .map_err(|e| BrainError::Tracking(e.to_string()))?;
        let sig = |name: &str| {
            config
                .measurement
                .sigmas()
                .into_iter()
                .find(|(n, _)| *n == name)
                .map(|(_, s)| s)
        };
        let own_filter = OwnStateFilter::new(
            config.own_state,
            sig("position_sigma_m").unwrap_or(0.0),
            sig("velocity_sigma_mps"),
        );
        let role = match &config.role {
            Role::Leader { path } => {
                let path = path.build().map_err(|e| BrainError::Path(e.to_string()))?;
                let start = path.sample(0.0);
                let start_heading_rad = first_motion_heading_rad(path.as_ref());
                RoleState::Leader {
                    path,
                    start,
                    start_heading_rad,
                    path_t0_s: None,
                }
            }
            Role::Follower {
                offset,
                generator,
                estimator,
                handover,
                ..
            } => RoleState::Follower {
                generator: Box::new(
                    TrajectoryGenerator::new(*generator, *offset)
                        .map_err(|e| BrainError::Generator(e.to_string()))?,
                ),
                estimator: estimator
                    .build(mocap_rate_hz)
                    .map_err(|e| BrainError::Estimator(e.to_string()))?,
                start: None,
                generator_on: false,
                leader_missing_frames: u32::MAX / 2,
                leader_healthy_frames: 0,
                last_estimate: None,
                last_estimate_time_s: 0.0,
                handover_generator: match handover {
                    Some(Handover::Rejoin { offset, .. }) => Some(Box::new(
                        TrajectoryGenerator::new(*generator, *offset)
                            .map_err(|e| BrainError::Generator(format!("hand-over offset: {e}")))?,
                    )),
                    _ => None,
                },
                handover: handover.clone(),
                handed_over: false,
                virtual_leader: None,
            },
        };
        config
            .hold
            .validate()
            .map_err(|e| BrainError::Params(format!("hold: {e}")))?;
        Ok(Self {
            config,
            role,
            state: BrainState::Waiting,
            tracking,
            own_filter,
            last_thrust_n: 0.0,
            own_missing_frames: 0,
            own_last: None,
            hold: None,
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

    /// The vehicle's own state as the controller sees it: measured position and attitude, measured
    /// or estimated velocity, gyro or measured angular velocity.
    fn own_state(&mut self, m: &Measurement, gyro: Option<Vector3<f64>>) -> QuadrotorState {
        // The acceleration the last command gives under (38), (40); none on the floor.
        let p = &self.config.params;
        let r3 = m.attitude * Vector3::z();
        let on_floor =
            m.position_m.z > -0.02 && self.last_thrust_n * r3.z <= p.mass_kg * p.gravity_mps2;
        let accel = if on_floor {
            Vector3::zeros()
        } else {
            -r3 * (self.last_thrust_n / p.mass_kg) + Vector3::z() * p.gravity_mps2
        };
        let (position, velocity) =
            self.own_filter
                .update(m.time_s, &accel, &m.position_m, m.velocity_mps.as_ref());
        QuadrotorState {
            position_m: position,
            velocity_mps: velocity,
            attitude: m.attitude,
            angular_velocity_radps: gyro
                .or(m.angular_velocity_radps)
                .unwrap_or_else(Vector3::zeros),
            on_ground: false,
        }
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

    /// Runs one frame.
    pub fn step(&mut self, input: &BrainInput<'_>) -> BrainOutput {
        let own = input.own.filter(|m| m.tracked);
        match own {
            Some(m) => {
                self.own_missing_frames = 0;
                self.own_last = Some(*m);
            }
            None => self.own_missing_frames = self.own_missing_frames.saturating_add(1),
        }
        let own_state = match (own, self.own_last) {
            (Some(m), _) => Some(self.own_state(m, input.gyro_radps)),
            (None, Some(_)) => None,
            (None, None) => None,
        };
        let e_max = self.config.trigger_e_max_m;
        let mut status = BrainStatus {
            state: self.state,
            is_leader: matches!(self.role, RoleState::Leader { .. }),
            start_error_m: UNKNOWN_START_ERROR_M,
            ..Default::default()
        };
        let mut generator_report = None;
        let reference: Option<PathSample>;
        // The hold brakes from the acceleration the vehicle was tracking.
        let hold_entry_accel = self
            .last_reference
            .map_or_else(Vector3::zeros, |r| r.acceleration);
        match &mut self.role {
            RoleState::Leader {
                path,
                start,
                start_heading_rad,
                path_t0_s,
            } => {
                status.start_position_m = Some(start.position);
                status.start_heading_rad = *start_heading_rad;
                status.heading_rad = *start_heading_rad;
                if let Some(s) = &own_state {
                    status.start_error_m = (s.position_m - start.position).norm();
                }
                match *path_t0_s {
                    None => {
                        reference = own_state.map(|_| hover(start.position));
                        if own_state.is_some() {
                            self.state = if status.start_error_m < e_max {
                                BrainState::Ready
                            } else {
                                BrainState::Waiting
                            };
                            if self.state == BrainState::Ready && input.swarm_ready {
                                *path_t0_s = Some(input.time_s);
                                self.state = BrainState::Formation;
                            }
                        }
                    }
                    Some(t0) => {
                        let sample = path.sample(input.time_s - t0);
                        status.heading_rad =
                            heading_of(&sample.velocity).unwrap_or(*start_heading_rad);
                        reference = Some(sample);
                        if self.state != BrainState::Failed {
                            self.state = BrainState::Formation;
                        }
                    }
                }
                status.formation_started = path_t0_s.is_some();
            }
            RoleState::Follower {
                generator,
                estimator,
                start,
                generator_on,
                leader_missing_frames,
                leader_healthy_frames,
                last_estimate,
                last_estimate_time_s,
                handover,
                handover_generator,
                handed_over,
                virtual_leader,
            } => {
                let dt = input.dt_s;
                // After a hand-over a rejoining follower's leader is the successor.
                let (leader_input, leader_status) =
                    if *handed_over && matches!(handover, Some(Handover::Rejoin { .. })) {
                        (input.successor, input.successor_status)
                    } else {
                        (input.leader, input.leader_status)
                    };
                // Observe the leader (a successor that leads observes nobody).
                let observed = if virtual_leader.is_some() {
                    None
                } else {
                    leader_input.filter(|m| m.tracked)
                };
                let estimate = match observed {
                    Some(m) => {
                        *leader_missing_frames = 0;
                        let est = estimator.update(m.time_s, &m.position_m);
                        match (m.velocity_mps, m.acceleration_mps2) {
                            // Section 3.3: the leader's state is measured, noise and all.
                            (Some(v), Some(a)) => Some(LeaderMotion {
                                position_m: m.position_m,
                                velocity_mps: v,
                                acceleration_mps2: a,
                            }),
                            // Section 4: positions only; the rest is estimated.
                            _ => est.map(|e| LeaderMotion {
                                position_m: e.position_m,
                                velocity_mps: e.velocity_mps,
                                acceleration_mps2: e.acceleration_mps2,
                            }),
                        }
                        .map(|e| (e, m.time_s))
                    }
                    None => {
                        *leader_missing_frames = leader_missing_frames.saturating_add(1);
                        None
                    }
                };
                if let Some((e, t)) = estimate {
                    *last_estimate = Some(e);
                    *last_estimate_time_s = t;
                }
                let status_fresh = leader_status.is_some_and(|s| {
                    s.frame + u64::from(self.config.status_stale_frames) >= input.frame
                        && !matches!(s.state, BrainState::Failed | BrainState::Landing)
                });
                let leader_ok =
                    *leader_missing_frames < self.config.leader_lost_frames && status_fresh;
                if leader_ok && (estimator.is_ready() || last_estimate.is_some()) {
                    *leader_healthy_frames = leader_healthy_frames.saturating_add(1);
                } else {
                    *leader_healthy_frames = 0;
                }
                if !leader_ok {
                    estimator_reset_if_long_lost(
                        estimator.as_mut(),
                        *leader_missing_frames,
                        self.config.leader_lost_frames,
                    );
                }
                let leader_started = leader_status.is_some_and(|s| s.formation_started);
                // Section 2.6: initialise at the leader's initial reference.
                if start.is_none()
                    && let Some(s) = leader_status
                    && let Some(p) = s.start_position_m
                {
                    if !s.formation_started {
                        generator.initialise(&p, s.start_heading_rad);
                        *start = Some((generator.vehicle().position_m(), s.start_heading_rad));
                    } else if *leader_healthy_frames >= self.config.rejoin_frames
                        && let Some(l) = last_estimate.as_ref()
                    {
                        // A follower that (re)starts while its leader flies: Section 2.6 with
                        // respect to the leader's current motion, as a rejoin.
                        let heading = rejoin_at(generator, l, s.heading_rad);
                        *start = Some((generator.vehicle().position_m(), heading));
                        *generator_on = true;
                        self.state = BrainState::Rejoin;
                    }
                }
                if let Some((p0, h0)) = start {
                    status.start_position_m = Some(*p0);
                    status.start_heading_rad = *h0;
                    if let Some(s) = &own_state {
                        status.start_error_m = (s.position_m - *p0).norm();
                    }
                }
                let lost_frames = self.config.leader_lost_frames;
                let now_s = input.time_s;
                let estimate_time_s = *last_estimate_time_s;
                let run_generator =
                    |generator: &mut TrajectoryGenerator, last_estimate: &Option<LeaderMotion>| {
                        if let Some(l) = last_estimate.as_ref()
                            && *leader_missing_frames < lost_frames
                        {
                            generator.step(&estimate_at(l, estimate_time_s, now_s), dt);
                        }
                    };
                let is_successor = matches!(handover, Some(Handover::Successor));
                // A rejoining follower switches to the successor once its leader is lost in
                // flight (its generator has run): a new estimator history, the hand-over offset.
                let switch_to_successor =
                    |handed_over: &mut bool,
                     generator: &mut Box<TrajectoryGenerator>,
                     handover_generator: &mut Option<Box<TrajectoryGenerator>>,
                     estimator: &mut Box<dyn LeaderEstimator>,
                     last_estimate: &mut Option<LeaderMotion>,
                     missing: &mut u32,
                     healthy: &mut u32| {
                        if let Some(mut g) = handover_generator.take() {
                            g.set_vehicle(*generator.vehicle());
                            *generator = g;
                            estimator.reset();
                            *last_estimate = None;
                            *missing = u32::MAX / 2;
                            *healthy = 0;
                            *handed_over = true;
                        }
                    };
                let virtual_motion = virtual_leader.as_ref().map(|v| v.motion_at(input.time_s));
                match self.state {
                    BrainState::Waiting | BrainState::Ready => {
                        if start.is_some() && own_state.is_some() {
                            self.state = if status.start_error_m < e_max {
                                BrainState::Ready
                            } else {
                                BrainState::Waiting
                            };
                        }
                        if start.is_some() && leader_started && leader_ok {
                            *generator_on = true;
                            self.state = BrainState::Formation;
                            run_generator(generator, last_estimate);
                        }
                    }
                    BrainState::Formation | BrainState::Rejoin => {
                        if leader_ok {
                            run_generator(generator, last_estimate);
                        } else if is_successor
                            && !*handed_over
                            && let Some(l) = last_estimate.as_ref()
                        {
                            // Hand-over: fly on along the lost leader's last observed motion.
                            let vl = DeadReckonedLeader::new(l, *last_estimate_time_s);
                            generator.step(&vl.motion_at(input.time_s), dt);
                            *virtual_leader = Some(vl);
                            *handed_over = true;
                            self.state = BrainState::Leading;
                        } else {
                            self.state = BrainState::Hold;
                            self.hold = own_state.map(|s| {
                                HoldProfile::braking(
                                    s.position_m,
                                    s.velocity_mps,
                                    hold_entry_accel,
                                    &self.config.hold,
                                    input.time_s,
                                )
                            });
                            if !*handed_over && *generator_on {
                                switch_to_successor(
                                    handed_over,
                                    generator,
                                    handover_generator,
                                    estimator,
                                    last_estimate,
                                    leader_missing_frames,
                                    leader_healthy_frames,
                                );
                            }
                        }
                    }
                    BrainState::Leading => {
                        if let Some(l) = &virtual_motion {
                            generator.step(l, dt);
                        }
                    }
                    BrainState::Hold => {
                        if let Some(l) = &virtual_motion {
                            // A successor whose own pose came back: rejoin its virtual leader.
                            rejoin_at(generator, l, generator.vehicle().heading_rad);
                            self.state = BrainState::Leading;
                            self.hold = None;
                        } else if !leader_ok && !*handed_over && *generator_on {
                            switch_to_successor(
                                handed_over,
                                generator,
                                handover_generator,
                                estimator,
                                last_estimate,
                                leader_missing_frames,
                                leader_healthy_frames,
                            );
                        } else if *leader_healthy_frames >= self.config.rejoin_frames
                            && leader_started
                            && (!*handed_over
                                || leader_status.is_some_and(|s| s.state == BrainState::Leading))
                            && let Some(l) = last_estimate.as_ref()
                        {
                            let h = leader_status.map_or(0.0, |s| s.heading_rad);
                            rejoin_at(generator, l, h);
                            *generator_on = true;
                            self.state = BrainState::Rejoin;
                            self.hold = None;
                        }
                    }
                    BrainState::Landing | BrainState::Failed => {}
                }
                status.heading_rad = generator.vehicle().heading_rad;
                status.formation_started = *generator_on;
                let active = *generator_on
                    && matches!(
                        self.state,
                        BrainState::Formation | BrainState::Rejoin | BrainState::Leading
                    );
                reference = if self.state == BrainState::Hold {
                    self.hold.map(|h| h.sample(input.time_s))
                } else if start.is_some() && own_state.is_some() {
                    Some(if active {
                        generator.reference()
                    } else {
                        hover(generator.vehicle().position_m())
                    })
                } else {
                    None
                };
                let errors = virtual_motion
                    .or_else(|| {
                        last_estimate
                            .as_ref()
                            .map(|l| estimate_at(l, *last_estimate_time_s, input.time_s))
                    })
                    .map(|l| generator.errors(&l))
                    .unwrap_or_default();
                status.formation_error_m =
                    (errors.e1_m.norm_squared() + errors.e_z_m * errors.e_z_m).sqrt();
                generator_report = Some(GeneratorReport {
                    vehicle: *generator.vehicle(),
                    errors,
                    xi: generator.integral_state(),
                    on: active,
                });
            }
        }
        if self.own_missing_frames >= self.config.own_lost_frames && self.own_last.is_some() {
            self.state = BrainState::Failed;
        } else if self.state == BrainState::Failed && own_state.is_some() {
            // Its own pose is back (its plant restarted, or the mocap came back): a follower holds
            // where it is and rejoins; a leader goes on with its path.
            self.state = match &self.role {
                RoleState::Leader { path_t0_s, .. } if path_t0_s.is_some() => BrainState::Formation,
                RoleState::Leader { .. } => BrainState::Waiting,
                RoleState::Follower { .. } => {
                    self.hold = own_state.map(|s| {
                        HoldProfile::braking(
                            s.position_m,
                            s.velocity_mps,
                            Vector3::zeros(),
                            &self.config.hold,
                            input.time_s,
                        )
                    });
                    BrainState::Hold
                }
            };
        }
        let (command, tracking, reference) = match (own_state, reference) {
            (Some(s), Some(r)) if self.state != BrainState::Failed => {
                let out = self.tracking.compute(&s, &r);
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
                r.unwrap_or_else(|| hover(Vector3::zeros())),
            ),
        };
        if self.state == BrainState::Rejoin && status.tracking_error_m < e_max {
            self.state = BrainState::Formation;
        }
        self.last_command = command;
        self.last_reference = tracking.is_some().then_some(reference);
        self.last_thrust_n = match command {
            FirmwareCommand::Torque { thrust_n, .. }
            | FirmwareCommand::BodyRate { thrust_n, .. } => {
                thrust_n.clamp(0.0, self.config.params.max_thrust_n)
            }
            FirmwareCommand::Disarm => 0.0,
        };
        status.state = self.state;
        BrainOutput {
            command,
            status,
            reference,
            tracking,
            generator: generator_report,
        }
    }
}

/// Section 2.6 with respect to a leader's current motion `l`: `ψ = ψ_L` (its velocity's heading,
/// or `fallback_heading_rad` when it hardly moves), `e₁ = 0`, and `u = V_L`, `r = 0` so that
/// `e₂ = 0` (12). Returns the heading used.
fn rejoin_at(
    generator: &mut TrajectoryGenerator,
    l: &LeaderMotion,
    fallback_heading_rad: f64,
) -> f64 {
    let heading = if l.velocity_mps.xy().norm() > 0.05 {
        l.velocity_mps.y.atan2(l.velocity_mps.x)
    } else {
        fallback_heading_rad
    };
    generator.initialise(&l.position_m, heading);
    let mut vv = *generator.vehicle();
    vv.speed_mps = l.velocity_mps.xy().norm();
    vv.vz_mps = l.velocity_mps.z;
    generator.set_vehicle(vv);
    heading
}

/// A leader lost for twice the loss threshold has a stale history: forget it, so that the
/// estimate after its return is not built on old samples.
fn estimator_reset_if_long_lost(estimator: &mut dyn LeaderEstimator, missing: u32, lost: u32) {
    if missing == lost.saturating_mul(2) {
        estimator.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generator::GeneratorGains;
    use crate::hold::HoldLimits;
    use crate::tracking::TrackingGains;
    use nalgebra::UnitQuaternion;

    const DT_S: f64 = 0.02;

    fn config(name: &str, role: Role) -> BrainConfig {
        BrainConfig {
            name: name.into(),
            role,
            params: QuadrotorParams::default(),
            tracking: TrackingGains::default(),
            actuation: ActuationMode::BodyRate,
            own_state: OwnStateConfig::default(),
            measurement: MeasurementModel::full_state().noiseless(),
            trigger_e_max_m: 0.1,
            leader_lost_frames: 3,
            status_stale_frames: 2,
            rejoin_frames: 10,
            own_lost_frames: 10,
            hold: HoldLimits::default(),
        }
    }

    fn follower_role() -> Role {
        Role::Follower {
            leader: "leader".into(),
            offset: FormationOffset {
                dx_m: 0.35,
                dy_m: 0.35,
                dz_m: -0.3,
            },
            generator: GeneratorGains::section_4(),
            estimator: EstimatorConfig::default(),
            handover: None,
        }
    }

    fn seen(frame: u64, p: Vector3<f64>, v: Vector3<f64>, a: Vector3<f64>) -> Measurement {
        Measurement {
            frame,
            time_s: frame as f64 * DT_S,
            tracked: true,
            position_m: p,
            attitude: UnitQuaternion::identity(),
            velocity_mps: Some(v),
            acceleration_mps2: Some(a),
            angular_velocity_radps: Some(Vector3::zeros()),
        }
    }

    fn unseen(frame: u64) -> Measurement {
        Measurement {
            tracked: false,
            ..seen(frame, Vector3::zeros(), Vector3::zeros(), Vector3::zeros())
        }
    }

    fn input<'a>(
        frame: u64,
        own: Option<&'a Measurement>,
        leader: Option<&'a Measurement>,
        leader_status: Option<&'a PeerStatus>,
    ) -> BrainInput<'a> {
        BrainInput {
            frame,
            time_s: frame as f64 * DT_S,
            dt_s: DT_S,
            own,
            gyro_radps: None,
            leader,
            leader_status,
            successor: None,
            successor_status: None,
            swarm_ready: false,
        }
    }

    /// A leader and a follower whose plants track their references perfectly: each one's pose
    /// in frame k is its reference of frame k-1 (it starts at `leader_at`/`follower_at`).
    fn fly_ideal(
        leader: BrainConfig,
        follower: BrainConfig,
        leader_at: Vector3<f64>,
        follower_at: Vector3<f64>,
        frames: u64,
    ) -> Vec<(BrainOutput, BrainOutput)> {
        let mut lb = Brain::new(leader, 50.0).unwrap();
        let mut fb = Brain::new(follower, 50.0).unwrap();
        let mut l_pose = PathSample::at_rest(leader_at);
        let mut f_pose = PathSample::at_rest(follower_at);
        let mut l_status: Option<PeerStatus> = None;
        let mut f_status: Option<PeerStatus> = None;
        let mut out = Vec::new();
        for k in 0..frames {
            let lm = seen(k, l_pose.position, l_pose.velocity, l_pose.acceleration);
            let fm = seen(k, f_pose.position, f_pose.velocity, f_pose.acceleration);
            let mut li = input(k, Some(&lm), None, None);
            li.swarm_ready = f_status.is_some_and(|s| s.state != BrainState::Waiting);
            let lo = lb.step(&li);
            let fo = fb.step(&input(k, Some(&fm), Some(&lm), l_status.as_ref()));
            l_status = Some(lo.status.as_peer(k));
            f_status = Some(fo.status.as_peer(k));
            l_pose = lo.reference;
            f_pose = fo.reference;
            out.push((lo, fo));
        }
        out
    }

    fn waypoints_south() -> Role {
        Role::Leader {
            path: PathConfig::Waypoints {
                points_m: vec![[0.0, 0.0, -1.5], [-2.0, 0.0, -1.5]],
                speed_mps: 0.5,
                closed_loop: false,
            },
        }
    }

    /// D1: the start heading of a path that starts at rest is the heading of its first motion.
    #[test]
    fn a_leader_on_waypoints_heading_south_announces_a_start_heading_of_pi() {
        let mut brain = Brain::new(config("leader", waypoints_south()), 50.0).unwrap();
        let own = seen(
            0,
            Vector3::new(0.0, 0.0, -1.5),
            Vector3::zeros(),
            Vector3::zeros(),
        );
        let out = brain.step(&input(0, Some(&own), None, None));
        let h = out.status.start_heading_rad;
        assert!(
            (h.abs() - std::f64::consts::PI).abs() < 1e-9,
            "start heading {h} rad, expected ±π"
        );
    }

    /// D1: a path that never moves keeps a start heading of 0.
    #[test]
    fn a_hovering_leader_announces_a_start_heading_of_zero() {
        let role = Role::Leader {
            path: PathConfig::Hover {
                position_m: [1.0, 2.0, -1.5],
            },
        };
        let mut brain = Brain::new(config("leader", role), 50.0).unwrap();
        let own = seen(
            0,
            Vector3::new(1.0, 2.0, -1.5),
            Vector3::zeros(),
            Vector3::zeros(),
        );
        let out = brain.step(&input(0, Some(&own), None, None));
        assert_eq!(out.status.start_heading_rad, 0.0);
    }

    /// D1, Section 2.6: with ψ_r(0) = 0 the virtual follower never drives backwards.
    #[test]
    fn a_follower_of_a_leader_starting_at_rest_southwards_never_drives_backwards() {
        let flight = fly_ideal(
            config("leader", waypoints_south()),
            config("f1", follower_role()),
            Vector3::new(0.0, 0.0, -1.5),
            Vector3::new(-0.35, -0.35, -1.2),
            400,
        );
        // While the leader accelerates along its first segment (2 m at 0.5 m/s on average: 4 s,
        // its speed peaks at 2 s), the virtual follower must not reverse.
        let trigger = flight
            .iter()
            .position(|(l, _)| l.status.formation_started)
            .unwrap();
        let slowest = flight[trigger..trigger + 100]
            .iter()
            .filter_map(|(_, f)| f.generator.map(|g| g.vehicle.speed_mps))
            .fold(f64::INFINITY, f64::min);
        assert!(
            slowest > -1e-3,
            "the virtual follower drove backwards at u = {slowest} m/s"
        );
    }

    fn leader_status(frame: u64, started: bool) -> PeerStatus {
        PeerStatus {
            frame,
            state: if started {
                BrainState::Formation
            } else {
                BrainState::Ready
            },
            formation_started: started,
            start_position_m: Some(Vector3::new(0.0, 0.0, -1.5)),
            start_heading_rad: 0.0,
            heading_rad: 0.0,
        }
    }

    /// A follower of a leader flying north at 0.5 m/s from frame 1, its leader unseen in
    /// `dropped` frames; the outputs of every frame.
    fn follow_northwards(dropped: &[u64], frames: u64) -> Vec<BrainOutput> {
        let mut brain = Brain::new(config("f1", follower_role()), 50.0).unwrap();
        let v = Vector3::new(0.5, 0.0, 0.0);
        let own = seen(
            0,
            Vector3::new(-0.35, -0.35, -1.2),
            Vector3::zeros(),
            Vector3::zeros(),
        );
        (0..frames)
            .map(|k| {
                let t = k as f64 * DT_S;
                let leader = if dropped.contains(&k) {
                    unseen(k)
                } else {
                    seen(k, Vector3::new(0.0, 0.0, -1.5) + v * t, v, Vector3::zeros())
                };
                let own = Measurement {
                    frame: k,
                    time_s: t,
                    ..own
                };
                let status = leader_status(k.saturating_sub(1), k > 0);
                brain.step(&input(k, Some(&own), Some(&leader), Some(&status)))
            })
            .collect()
    }

    /// D2: in a short dropout the last estimate is extrapolated from its own time stamp: a leader
    /// at constant velocity is seen where it is, and nothing jumps when it is seen again.
    #[test]
    fn a_leader_unseen_for_two_frames_is_seen_where_it_is_and_nothing_jumps_on_its_return() {
        let seen_always = follow_northwards(&[], 40);
        let with_dropout = follow_northwards(&[30, 31], 40);
        for k in [30, 31, 32, 39] {
            let a = seen_always[k].generator.unwrap();
            let b = with_dropout[k].generator.unwrap();
            assert_eq!(
                with_dropout[k].status.state,
                BrainState::Formation,
                "frame {k}"
            );
            let de1 = (a.errors.e1_m - b.errors.e1_m).norm();
            let dp = (a.vehicle.position_m() - b.vehicle.position_m()).norm();
            assert!(
                de1 < 1e-9 && dp < 1e-9,
                "frame {k}: e1 differs by {de1} m, the virtual vehicle by {dp} m"
            );
        }
    }
}
