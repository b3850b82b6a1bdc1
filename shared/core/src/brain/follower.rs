//! A follower's part of the brain: it observes its leader ([`super::observe`]), initialises its
//! generator as Section 2.6 prescribes ([`super::transition::initialisation`]), takes the
//! transition of [`super::transition::follower`] and carries out its action on the generator
//! (Section 2: (3)-(6) under (20), (17), (34)), the hold ([`crate::hold`]) and the hand-over
//! ([`crate::handover`]); then it produces the reference for its tracking controller and the
//! generator's report.

use super::config::BrainConfig;
use super::io::{BrainInput, BrainStatus, GeneratorReport, PeerStatus};
use super::observe::LeaderTrack;
use super::transition::{
    self, FollowerAction, FollowerFrame, Initialisation, InitialisationFrame, Limits,
};
use crate::brain_state::BrainState;
use crate::generator::{LeaderMotion, TrajectoryGenerator};
use crate::handover::{DeadReckonedLeader, Handover};
use crate::hold::{HoldLimits, HoldProfile};
use crate::mocap::Measurement;
use crate::paths::PathSample;
use crate::quadrotor::QuadrotorState;
use nalgebra::Vector3;

/// A follower's generator, its view of its leader and its hand-over.
#[derive(Debug)]
pub(super) struct FollowerBrain {
    generator: Box<TrajectoryGenerator>,
    leader: LeaderTrack,
    /// Its initial reference (the virtual vehicle's start) and heading there, NED m and rad.
    start: Option<(Vector3<f64>, f64)>,
    generator_on: bool,
    handover: Option<Handover>,
    /// A [`Handover::Rejoin`] follower's generator with the hand-over offset, until used.
    handover_generator: Option<Box<TrajectoryGenerator>>,
    /// The hand-over happened: a successor leads, a rejoining follower follows the successor.
    handed_over: bool,
    /// A successor's virtual leader after the hand-over.
    virtual_leader: Option<DeadReckonedLeader>,
    /// The braking reference of the current (or last) hold.
    hold: Option<HoldProfile>,
}

/// What a follower's frame needs of the brain around it.
pub(super) struct FollowerContext<'a> {
    /// The frame's inputs.
    pub input: &'a BrainInput<'a>,
    /// Its own state, when its pose was seen.
    pub own_state: Option<&'a QuadrotorState>,
    /// The acceleration of the reference tracked in the previous frame (a hold brakes from it),
    /// m/s².
    pub hold_entry_accel_mps2: Vector3<f64>,
    /// The brain's configuration.
    pub config: &'a BrainConfig,
    /// Its thresholds.
    pub limits: Limits,
}

impl FollowerBrain {
    /// A follower that has not seen its leader, generator off.
    pub(super) fn new(
        generator: TrajectoryGenerator,
        leader: LeaderTrack,
        handover: Option<Handover>,
        handover_generator: Option<TrajectoryGenerator>,
    ) -> Self {
        Self {
            generator: Box::new(generator),
            leader,
            start: None,
            generator_on: false,
            handover,
            handover_generator: handover_generator.map(Box::new),
            handed_over: false,
            virtual_leader: None,
            hold: None,
        }
    }

    /// Brakes to rest from the vehicle's state at `time_s` ([`HoldProfile::braking`]).
    pub(super) fn hold_from(
        &mut self,
        own_state: Option<&QuadrotorState>,
        accel_mps2: Vector3<f64>,
        limits: &HoldLimits,
        time_s: f64,
    ) {
        self.hold = own_state.map(|s| {
            HoldProfile::braking(s.position_m, s.velocity_mps, accel_mps2, limits, time_s)
        });
    }

    /// The leader it observes: after a hand-over a rejoining follower's leader is the successor.
    fn leader_inputs<'a>(
        &self,
        input: &BrainInput<'a>,
    ) -> (Option<&'a Measurement>, Option<&'a PeerStatus>) {
        if self.handed_over && matches!(self.handover, Some(Handover::Rejoin { .. })) {
            (input.successor, input.successor_status)
        } else {
            (input.leader, input.leader_status)
        }
    }

    /// One frame: observe the leader, initialise (Section 2.6), decide the transition, act, and
    /// return the reference (`None`: nothing to track) and the generator's report.
    pub(super) fn step(
        &mut self,
        state: &mut BrainState,
        cx: &FollowerContext<'_>,
        status: &mut BrainStatus,
    ) -> (Option<PathSample>, GeneratorReport) {
        let input = cx.input;
        let (leader_pose, leader_status) = self.leader_inputs(input);
        // A successor that leads observes nobody.
        let observed = if self.virtual_leader.is_some() {
            None
        } else {
            leader_pose.filter(|m| m.tracked)
        };
        let leader_ok = self
            .leader
            .observe(observed, leader_status, input.frame, cx.config);
        let leader_started = leader_status.is_some_and(|s| s.formation_started);

        self.initialise(
            state,
            leader_status,
            leader_started,
            input.time_s,
            &cx.limits,
        );
        if let Some((p0, h0)) = self.start {
            status.start_position_m = Some(p0);
            status.start_heading_rad = h0;
            if let Some(s) = cx.own_state {
                status.start_error_m = (s.position_m - p0).norm();
            }
        }

        let virtual_motion = self
            .virtual_leader
            .as_ref()
            .map(|v| v.motion_at(input.time_s));
        let frame = FollowerFrame {
            start_known: self.start.is_some(),
            start_error_m: (self.start.is_some() && cx.own_state.is_some())
                .then_some(status.start_error_m),
            leader_ok,
            leader_started,
            leader_leading: leader_status.is_some_and(|s| s.state == BrainState::Leading),
            leader_healthy_frames: self.leader.healthy_frames(),
            leader_estimated: self.leader.last_estimate().is_some(),
            generator_on: self.generator_on,
            successor: matches!(self.handover, Some(Handover::Successor)),
            can_turn_to_successor: self.handover_generator.is_some(),
            handed_over: self.handed_over,
            has_virtual_leader: self.virtual_leader.is_some(),
        };
        let decision = transition::follower(*state, &frame, &cx.limits);
        *state = decision.state;
        self.act(decision.action, cx, leader_status, virtual_motion.as_ref());

        status.heading_rad = self.generator.vehicle().heading_rad;
        status.formation_started = self.generator_on;
        let active = self.generator_on
            && matches!(
                *state,
                BrainState::Formation | BrainState::Rejoin | BrainState::Leading
            );
        let reference = if *state == BrainState::Hold {
            self.hold.map(|h| h.sample(input.time_s))
        } else if self.start.is_some() && cx.own_state.is_some() {
            Some(if active {
                self.generator.reference()
            } else {
                PathSample::at_rest(self.generator.vehicle().position_m())
            })
        } else {
            None
        };
        let errors = virtual_motion
            .or_else(|| self.leader.estimate_at(input.time_s))
            .map(|l| self.generator.errors(&l))
            .unwrap_or_default();
        status.formation_error_m =
            (errors.e1_m.norm_squared() + errors.e_z_m * errors.e_z_m).sqrt();
        let report = GeneratorReport {
            vehicle: *self.generator.vehicle(),
            errors,
            xi: self.generator.integral_state(),
            on: active,
        };
        (reference, report)
    }

    /// Section 2.6: without a start, initialise at the leader's announced initial reference, or
    /// rejoin a leader that already flies.
    fn initialise(
        &mut self,
        state: &mut BrainState,
        leader_status: Option<&PeerStatus>,
        leader_started: bool,
        time_s: f64,
        limits: &Limits,
    ) {
        let announced = leader_status.and_then(|s| s.start_position_m.map(|p| (p, s)));
        let frame = InitialisationFrame {
            start_known: self.start.is_some(),
            leader_start_announced: announced.is_some(),
            leader_started,
            leader_healthy_frames: self.leader.healthy_frames(),
            leader_estimated: self.leader.last_estimate().is_some(),
        };
        let Some((p, s)) = announced else { return };
        match transition::initialisation(&frame, limits) {
            Some(Initialisation::AtLeaderStart) => {
                self.generator.initialise(&p, s.start_heading_rad);
                self.start = Some((self.generator.vehicle().position_m(), s.start_heading_rad));
            }
            Some(Initialisation::RejoinInFlight) => {
                if let Some(l) = self.leader.estimate_at(time_s) {
                    let heading = rejoin_at(&mut self.generator, &l, s.heading_rad);
                    self.start = Some((self.generator.vehicle().position_m(), heading));
                    self.generator_on = true;
                    *state = BrainState::Rejoin;
                }
            }
            None => {}
        }
    }

    /// Carries out a transition's action.
    fn act(
        &mut self,
        action: FollowerAction,
        cx: &FollowerContext<'_>,
        leader_status: Option<&PeerStatus>,
        virtual_motion: Option<&LeaderMotion>,
    ) {
        let time_s = cx.input.time_s;
        let dt_s = cx.input.dt_s;
        match action {
            FollowerAction::Nothing => {}
            FollowerAction::Start => {
                self.generator_on = true;
                self.follow(time_s, dt_s, cx.config);
            }
            FollowerAction::Follow => self.follow(time_s, dt_s, cx.config),
            FollowerAction::Lead => {
                // Hand-over: fly on along the lost leader's last observed motion.
                if let Some((l, t_l)) = self.leader.last_estimate() {
                    let vl = DeadReckonedLeader::new(&l, t_l);
                    self.generator.step(&vl.motion_at(time_s), dt_s);
                    self.virtual_leader = Some(vl);
                    self.handed_over = true;
                }
            }
            FollowerAction::FollowVirtualLeader => {
                if let Some(l) = virtual_motion {
                    self.generator.step(l, dt_s);
                }
            }
            FollowerAction::Hold { turn_to_successor } => {
                self.hold_from(
                    cx.own_state,
                    cx.hold_entry_accel_mps2,
                    &cx.config.hold,
                    time_s,
                );
                if turn_to_successor {
                    self.turn_to_successor();
                }
            }
            FollowerAction::TurnToSuccessor => self.turn_to_successor(),
            FollowerAction::RejoinVirtualLeader => {
                // A successor whose own pose came back: rejoin its virtual leader.
                if let Some(l) = virtual_motion {
                    let heading = self.generator.vehicle().heading_rad;
                    rejoin_at(&mut self.generator, l, heading);
                    self.hold = None;
                }
            }
            FollowerAction::Rejoin => {
                if let Some(l) = self.leader.estimate_at(time_s) {
                    let heading = leader_status.map_or(0.0, |s| s.heading_rad);
                    rejoin_at(&mut self.generator, &l, heading);
                    self.generator_on = true;
                    self.hold = None;
                }
            }
        }
    }

    /// Steps the generator on the leader's estimate, extrapolated from its own time stamp to
    /// this frame (a short dropout), while the leader is not lost.
    fn follow(&mut self, time_s: f64, dt_s: f64, config: &BrainConfig) {
        if self.leader.missing_frames() < config.leader_lost_frames
            && let Some(l) = self.leader.estimate_at(time_s)
        {
            self.generator.step(&l, dt_s);
        }
    }

    /// A rejoining follower turns to the successor once its leader is lost in flight (its
    /// generator has run): a new estimator history, the hand-over offset.
    fn turn_to_successor(&mut self) {
        if let Some(mut g) = self.handover_generator.take() {
            g.set_vehicle(*self.generator.vehicle());
            self.generator = g;
            self.leader.forget();
            self.handed_over = true;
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
