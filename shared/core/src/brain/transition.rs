//! The brain's state machine as pure functions: what was observed this frame, in a small struct,
//! and the current [`BrainState`] in; the next state and what to do out. Nothing here touches a
//! generator, an estimator or a clock, so every transition can be table-tested.
//!
//! One frame of a brain decides in this order (see [`crate::brain::Brain::step`]):
//! 1. its role's transition: [`leader`] (the trigger (35)), or for a follower first
//!    [`initialisation`] (Section 2.6) and then [`follower`] (formation, hold, rejoin,
//!    hand-over);
//! 2. [`own_pose`]: its own pose lost for `own_lost_frames` frames fails it, its return
//!    recovers it to [`recovered_state`];
//! 3. after tracking, [`rejoin_complete`]: a rejoin ends when the vehicle is within `e_max` of the
//!    generated reference.

use crate::brain_state::BrainState;

/// The thresholds the transitions compare with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// `e_max` of the trigger (35), m; also the tracking error that ends a rejoin.
    pub trigger_e_max_m: f64,
    /// Frames of a healthy leader before (re)joining it.
    pub rejoin_frames: u32,
    /// Frames without a tracked own pose after which the brain has failed.
    pub own_lost_frames: u32,
    /// A failed leader back within this distance of its path's current reference goes on with
    /// the path ([`recovered_state`]), m.
    pub path_resume_max_m: f64,
}

/// What a leader observed this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderFrame {
    /// `‖p - p_d(0)‖` of (35) to its path's start, m; `None` without its own pose this frame.
    pub start_error_m: Option<f64>,
    /// Its path has started.
    pub path_started: bool,
    /// Every other brain of the swarm was ready in the previous frame: the rest of (35).
    pub swarm_ready: bool,
}

/// A leader's transition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LeaderDecision {
    /// The next state.
    pub state: BrainState,
    /// The trigger (35) fired: start the path now.
    pub start_path: bool,
}

/// A leader: `Waiting` until its own pose is within `e_max` of its path's start, then `Ready`;
/// `Ready` with the rest of the swarm ready is the trigger (35): the path starts and it flies
/// `Formation` for good (unless it has `Failed`).
pub fn leader(state: BrainState, frame: &LeaderFrame, limits: &Limits) -> LeaderDecision {
    if frame.path_started {
        return LeaderDecision {
            state: if state == BrainState::Failed {
                BrainState::Failed
            } else {
                BrainState::Formation
            },
            start_path: false,
        };
    }
    match frame.start_error_m {
        None => LeaderDecision {
            state,
            start_path: false,
        },
        Some(e) if e < limits.trigger_e_max_m && frame.swarm_ready => LeaderDecision {
            state: BrainState::Formation,
            start_path: true,
        },
        Some(e) => LeaderDecision {
            state: if e < limits.trigger_e_max_m {
                BrainState::Ready
            } else {
                BrainState::Waiting
            },
            start_path: false,
        },
    }
}

/// What a follower knows of its leader before its own start is known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialisationFrame {
    /// Its own initial reference is already known.
    pub start_known: bool,
    /// The leader's status announces where the leader's reference starts.
    pub leader_start_announced: bool,
    /// The leader's formation is flying.
    pub leader_started: bool,
    /// Consecutive frames the leader has been healthy.
    pub leader_healthy_frames: u32,
    /// There is an estimate of the leader's motion.
    pub leader_estimated: bool,
}

/// How a follower's generator is initialised (Section 2.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Initialisation {
    /// At zero error and `ψ_r(0) = 0` with respect to the leader's announced initial
    /// reference, generator off: the state is unchanged.
    AtLeaderStart,
    /// The leader already flies: Section 2.6 with respect to its current motion, generator on,
    /// and the state becomes `Rejoin`.
    RejoinInFlight,
}

/// A follower without a start takes one as soon as its leader announces its own: at the
/// leader's initial reference while the leader waits, or, once the leader has been healthy for
/// `rejoin_frames` frames, at the leader's current motion if the leader already flies.
pub fn initialisation(frame: &InitialisationFrame, limits: &Limits) -> Option<Initialisation> {
    if frame.start_known || !frame.leader_start_announced {
        None
    } else if !frame.leader_started {
        Some(Initialisation::AtLeaderStart)
    } else if frame.leader_healthy_frames >= limits.rejoin_frames && frame.leader_estimated {
        Some(Initialisation::RejoinInFlight)
    } else {
        None
    }
}

/// What a follower observed this frame (after its [`initialisation`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FollowerFrame {
    /// Its own initial reference is known (Section 2.6).
    pub start_known: bool,
    /// `‖p - p_v(0)‖` of (35), m; `None` without a start or without its own pose this frame.
    pub start_error_m: Option<f64>,
    /// The leader is healthy: a tracked pose within `leader_lost_frames` frames and a fresh
    /// status that is neither `Failed` nor `Landing`.
    pub leader_ok: bool,
    /// The leader's formation is flying.
    pub leader_started: bool,
    /// The leader reports `Leading` (a successor after a hand-over).
    pub leader_leading: bool,
    /// Consecutive frames the leader has been healthy.
    pub leader_healthy_frames: u32,
    /// There is an estimate of the leader's motion.
    pub leader_estimated: bool,
    /// Its generator is on.
    pub generator_on: bool,
    /// It is its lost leader's successor ([`crate::handover::Handover::Successor`]).
    pub successor: bool,
    /// A [`crate::handover::Handover::Rejoin`] follower that has not turned to the successor.
    pub can_turn_to_successor: bool,
    /// The hand-over has happened.
    pub handed_over: bool,
    /// A successor flying on a dead-reckoned virtual leader.
    pub has_virtual_leader: bool,
}

/// What a follower does this frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FollowerAction {
    /// Nothing: waiting, holding, or failed.
    Nothing,
    /// The trigger (35) seen through the leader: turn the generator on and step it.
    Start,
    /// Step the generator on the leader's estimate.
    Follow,
    /// Hand-over: fly on along the lost leader's last observed motion, and lead.
    Lead,
    /// Step the generator on the virtual leader.
    FollowVirtualLeader,
    /// Brake to rest along the hold reference; `turn_to_successor`: and take the successor as
    /// the leader from now on.
    Hold {
        /// Turn to the successor too.
        turn_to_successor: bool,
    },
    /// In hold: take the successor as the leader from now on.
    TurnToSuccessor,
    /// Section 2.6 with respect to the virtual leader (a successor whose own pose came back).
    RejoinVirtualLeader,
    /// Section 2.6 with respect to the leader's current motion.
    Rejoin,
}

/// A follower's transition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FollowerDecision {
    /// The next state.
    pub state: BrainState,
    /// What to do.
    pub action: FollowerAction,
}

/// A follower's state machine (module doc of [`crate::brain`]):
/// - `Waiting`/`Ready` by its start error against `e_max`, and `Formation` when its leader's
///   formation starts while the leader is healthy (the trigger (35) as seen by a follower);
/// - `Formation`/`Rejoin` go on while the leader is healthy; a lost leader makes a successor
///   `Leading` and anybody else `Hold`;
/// - `Hold` rejoins (Section 2.6) a leader healthy for `rejoin_frames` frames whose formation
///   flies (after a hand-over: only a `Leading` one);
/// - `Leading` flies on its virtual leader; `Failed` and `Landing` do nothing.
pub fn follower(state: BrainState, frame: &FollowerFrame, limits: &Limits) -> FollowerDecision {
    use BrainState as S;
    use FollowerAction as A;
    let (state, action) = match state {
        S::Waiting | S::Ready => {
            if frame.start_known && frame.leader_started && frame.leader_ok {
                (S::Formation, A::Start)
            } else {
                let state = match frame.start_error_m {
                    Some(e) if e < limits.trigger_e_max_m => S::Ready,
                    Some(_) => S::Waiting,
                    None => state,
                };
                (state, A::Nothing)
            }
        }
        S::Formation | S::Rejoin => {
            if frame.leader_ok {
                (state, A::Follow)
            } else if frame.successor && !frame.handed_over && frame.leader_estimated {
                (S::Leading, A::Lead)
            } else {
                let turn_to_successor =
                    !frame.handed_over && frame.generator_on && frame.can_turn_to_successor;
                (S::Hold, A::Hold { turn_to_successor })
            }
        }
        S::Leading if frame.has_virtual_leader => (S::Leading, A::FollowVirtualLeader),
        S::Leading => (S::Leading, A::Nothing),
        S::Hold => {
            if frame.has_virtual_leader {
                (S::Leading, A::RejoinVirtualLeader)
            } else if !frame.leader_ok && !frame.handed_over && frame.generator_on {
                let action = if frame.can_turn_to_successor {
                    A::TurnToSuccessor
                } else {
                    A::Nothing
                };
                (S::Hold, action)
            } else if frame.leader_healthy_frames >= limits.rejoin_frames
                && frame.leader_started
                && (!frame.handed_over || frame.leader_leading)
                && frame.leader_estimated
            {
                (S::Rejoin, A::Rejoin)
            } else {
                (S::Hold, A::Nothing)
            }
        }
        S::Landing | S::Failed => (state, A::Nothing),
    };
    FollowerDecision { state, action }
}

/// What a brain observed of its own pose this frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OwnPoseFrame {
    /// Its pose was tracked this frame.
    pub seen: bool,
    /// Consecutive frames without a tracked own pose.
    pub missing_frames: u32,
    /// Its pose has been tracked at least once.
    pub ever_seen: bool,
}

/// A change forced by the brain's own pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OwnPoseChange {
    /// Lost for `own_lost_frames` frames after having been seen: `Failed`.
    Lost,
    /// Seen again while `Failed`: [`recovered_state`].
    Back,
}

/// Its own pose fails a brain when it has been missing for `own_lost_frames` frames (a brain
/// that never saw itself waits instead), and recovers a failed brain when it is seen again.
pub fn own_pose(state: BrainState, frame: &OwnPoseFrame, limits: &Limits) -> Option<OwnPoseChange> {
    if frame.missing_frames >= limits.own_lost_frames && frame.ever_seen {
        Some(OwnPoseChange::Lost)
    } else if state == BrainState::Failed && frame.seen {
        Some(OwnPoseChange::Back)
    } else {
        None
    }
}

/// What a brain is, as far as its recovery goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RoleKind {
    /// A leader, with whether its path has started and how far it is from it.
    Leader {
        /// Its path has started.
        path_started: bool,
        /// `‖p - p_d(t)‖` from its own position to where its path's reference is now, m
        /// (unused before the path starts).
        path_error_m: f64,
    },
    /// A follower.
    Follower,
}

/// How a failed brain recovers when its pose is back ([`recovered_state`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Recovery {
    /// The state it recovers to.
    pub state: BrainState,
    /// A leader starts its path over: it flies to the path's start and waits for the trigger.
    pub restart_path: bool,
}

/// How a failed brain recovers when its pose is back: a leader within `path_resume_max_m` of
/// its path's current reference goes on with the path (`Formation`); farther (its airframe
/// restarted on the floor, or it drifted while blind) it starts over as a restarted leader
/// brain does (`Waiting`, the path restarted: it flies to the path's start, its followers hold,
/// and the trigger (35) starts the path again), rather than chase a reference metres away at
/// full thrust with its formation behind it; a leader whose path has not started waits for it
/// (`Waiting`); a follower holds where it is (`Hold`) and rejoins.
pub fn recovered_state(role: RoleKind, limits: &Limits) -> Recovery {
    let (state, restart_path) = match role {
        RoleKind::Leader {
            path_started: true,
            path_error_m,
        } if path_error_m <= limits.path_resume_max_m => (BrainState::Formation, false),
        RoleKind::Leader {
            path_started: true, ..
        } => (BrainState::Waiting, true),
        RoleKind::Leader {
            path_started: false,
            ..
        } => (BrainState::Waiting, false),
        RoleKind::Follower => (BrainState::Hold, false),
    };
    Recovery {
        state,
        restart_path,
    }
}

/// A rejoin (Section 2.6) ends in `Formation` once the tracking error `‖p - p_d‖` is below
/// `e_max`. (The error of a frame without tracking is reported as 0.)
pub fn rejoin_complete(state: BrainState, tracking_error_m: f64, limits: &Limits) -> BrainState {
    if state == BrainState::Rejoin && tracking_error_m < limits.trigger_e_max_m {
        BrainState::Formation
    } else {
        state
    }
}
