//! Table tests of the pure transition functions of [`super::transition`]: each row a state, what
//! was observed, and the decision expected.

use super::transition::*;
use crate::brain_state::BrainState as S;

const LIMITS: Limits = Limits {
    trigger_e_max_m: 0.1,
    rejoin_frames: 10,
    own_lost_frames: 10,
    path_resume_max_m: 1.0,
};

/// A follower in flight with a healthy, flying, estimated leader and its generator on.
fn healthy() -> FollowerFrame {
    FollowerFrame {
        start_known: true,
        start_error_m: Some(0.0),
        leader_ok: true,
        leader_started: true,
        leader_healthy_frames: 20,
        leader_estimated: true,
        generator_on: true,
        ..Default::default()
    }
}

fn lost() -> FollowerFrame {
    FollowerFrame {
        leader_ok: false,
        leader_healthy_frames: 0,
        ..healthy()
    }
}

#[test]
fn the_follower_transition_decides_as_the_table_says() {
    use FollowerAction as A;
    let waiting = FollowerFrame {
        leader_started: false,
        generator_on: false,
        ..healthy()
    };
    let rows: Vec<(&str, S, FollowerFrame, S, A)> = vec![
        (
            "without a start a follower keeps waiting",
            S::Waiting,
            FollowerFrame::default(),
            S::Waiting,
            A::Nothing,
        ),
        (
            "within e_max of its start it is ready",
            S::Waiting,
            FollowerFrame {
                start_error_m: Some(0.05),
                ..waiting
            },
            S::Ready,
            A::Nothing,
        ),
        (
            "beyond e_max of its start it waits again",
            S::Ready,
            FollowerFrame {
                start_error_m: Some(0.15),
                ..waiting
            },
            S::Waiting,
            A::Nothing,
        ),
        (
            "without its own pose a ready follower stays ready",
            S::Ready,
            FollowerFrame {
                start_error_m: None,
                ..waiting
            },
            S::Ready,
            A::Nothing,
        ),
        (
            "its healthy leader's formation starting starts it (35)",
            S::Ready,
            FollowerFrame {
                leader_started: true,
                ..waiting
            },
            S::Formation,
            A::Start,
        ),
        (
            "a waiting follower far from its start starts too: the leader triggered",
            S::Waiting,
            FollowerFrame {
                start_error_m: Some(1.0),
                leader_started: true,
                ..waiting
            },
            S::Formation,
            A::Start,
        ),
        (
            "a started but lost leader does not start it",
            S::Ready,
            FollowerFrame {
                leader_started: true,
                leader_ok: false,
                ..waiting
            },
            S::Ready,
            A::Nothing,
        ),
        (
            "in formation with a healthy leader it follows",
            S::Formation,
            healthy(),
            S::Formation,
            A::Follow,
        ),
        (
            "rejoining with a healthy leader it follows",
            S::Rejoin,
            healthy(),
            S::Rejoin,
            A::Follow,
        ),
        (
            "in formation with its leader lost it holds",
            S::Formation,
            lost(),
            S::Hold,
            A::Hold {
                turn_to_successor: false,
            },
        ),
        (
            "a successor whose leader is lost leads",
            S::Formation,
            FollowerFrame {
                successor: true,
                ..lost()
            },
            S::Leading,
            A::Lead,
        ),
        (
            "a successor without any estimate of its lost leader holds",
            S::Formation,
            FollowerFrame {
                successor: true,
                leader_estimated: false,
                ..lost()
            },
            S::Hold,
            A::Hold {
                turn_to_successor: false,
            },
        ),
        (
            "a rejoining follower whose leader is lost holds and turns to the successor",
            S::Formation,
            FollowerFrame {
                can_turn_to_successor: true,
                ..lost()
            },
            S::Hold,
            A::Hold {
                turn_to_successor: true,
            },
        ),
        (
            "after the hand-over a lost successor makes it hold without turning again",
            S::Rejoin,
            FollowerFrame {
                handed_over: true,
                ..lost()
            },
            S::Hold,
            A::Hold {
                turn_to_successor: false,
            },
        ),
        (
            "leading, it follows its virtual leader",
            S::Leading,
            FollowerFrame {
                has_virtual_leader: true,
                handed_over: true,
                ..lost()
            },
            S::Leading,
            A::FollowVirtualLeader,
        ),
        (
            "holding with a virtual leader (its own pose back) it rejoins it and leads",
            S::Hold,
            FollowerFrame {
                has_virtual_leader: true,
                handed_over: true,
                ..lost()
            },
            S::Leading,
            A::RejoinVirtualLeader,
        ),
        (
            "holding with its leader lost, a rejoining follower turns to the successor",
            S::Hold,
            FollowerFrame {
                can_turn_to_successor: true,
                ..lost()
            },
            S::Hold,
            A::TurnToSuccessor,
        ),
        (
            "holding with its leader lost it holds",
            S::Hold,
            lost(),
            S::Hold,
            A::Nothing,
        ),
        (
            "holding, a leader healthy for rejoin_frames frames is rejoined (Section 2.6)",
            S::Hold,
            FollowerFrame {
                leader_healthy_frames: 10,
                ..healthy()
            },
            S::Rejoin,
            A::Rejoin,
        ),
        (
            "holding, a leader healthy for 9 frames is not rejoined yet",
            S::Hold,
            FollowerFrame {
                leader_healthy_frames: 9,
                ..healthy()
            },
            S::Hold,
            A::Nothing,
        ),
        (
            "holding, a healthy leader whose formation does not fly is not rejoined",
            S::Hold,
            FollowerFrame {
                leader_started: false,
                ..healthy()
            },
            S::Hold,
            A::Nothing,
        ),
        (
            "after the hand-over only a leading successor is rejoined",
            S::Hold,
            FollowerFrame {
                handed_over: true,
                ..healthy()
            },
            S::Hold,
            A::Nothing,
        ),
        (
            "after the hand-over a leading successor is rejoined",
            S::Hold,
            FollowerFrame {
                handed_over: true,
                leader_leading: true,
                ..healthy()
            },
            S::Rejoin,
            A::Rejoin,
        ),
        (
            "failed, it does nothing",
            S::Failed,
            healthy(),
            S::Failed,
            A::Nothing,
        ),
        (
            "landing, it does nothing",
            S::Landing,
            healthy(),
            S::Landing,
            A::Nothing,
        ),
    ];
    let failures: Vec<String> = rows
        .iter()
        .filter_map(|(says, state, frame, next, action)| {
            let d = follower(*state, frame, &LIMITS);
            (d.state != *next || d.action != *action).then(|| {
                format!(
                    "{says}: expected {next:?} {action:?}, got {:?} {:?}",
                    d.state, d.action
                )
            })
        })
        .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn a_follower_initialises_as_section_2_6_says() {
    let announced = InitialisationFrame {
        start_known: false,
        leader_start_announced: true,
        leader_started: false,
        leader_healthy_frames: 0,
        leader_estimated: false,
    };
    let rows: Vec<(&str, InitialisationFrame, Option<Initialisation>)> = vec![
        (
            "a start already known is kept",
            InitialisationFrame {
                start_known: true,
                ..announced
            },
            None,
        ),
        (
            "without the leader's start nothing is initialised",
            InitialisationFrame {
                leader_start_announced: false,
                ..announced
            },
            None,
        ),
        (
            "a waiting leader's start is taken at zero error and ψ_r(0) = 0",
            announced,
            Some(Initialisation::AtLeaderStart),
        ),
        (
            "a flying leader not yet healthy for rejoin_frames frames is not joined",
            InitialisationFrame {
                leader_started: true,
                leader_healthy_frames: 9,
                leader_estimated: true,
                ..announced
            },
            None,
        ),
        (
            "a flying leader healthy for rejoin_frames frames is joined in flight",
            InitialisationFrame {
                leader_started: true,
                leader_healthy_frames: 10,
                leader_estimated: true,
                ..announced
            },
            Some(Initialisation::RejoinInFlight),
        ),
    ];
    for (says, frame, expected) in rows {
        assert_eq!(initialisation(&frame, &LIMITS), expected, "{says}");
    }
}

#[test]
fn a_leader_triggers_as_equation_35_says() {
    let frame = |e: Option<f64>, started: bool, ready: bool| LeaderFrame {
        start_error_m: e,
        path_started: started,
        swarm_ready: ready,
    };
    let rows: Vec<(&str, S, LeaderFrame, S, bool)> = vec![
        (
            "without its own pose it keeps its state",
            S::Waiting,
            frame(None, false, true),
            S::Waiting,
            false,
        ),
        (
            "beyond e_max it waits",
            S::Ready,
            frame(Some(0.2), false, true),
            S::Waiting,
            false,
        ),
        (
            "within e_max it is ready",
            S::Waiting,
            frame(Some(0.05), false, false),
            S::Ready,
            false,
        ),
        (
            "ready with the swarm ready, its path starts",
            S::Ready,
            frame(Some(0.05), false, true),
            S::Formation,
            true,
        ),
        (
            "its path started, it flies",
            S::Formation,
            frame(Some(0.5), true, false),
            S::Formation,
            false,
        ),
        (
            "its path started, a failed leader stays failed",
            S::Failed,
            frame(None, true, false),
            S::Failed,
            false,
        ),
    ];
    for (says, state, f, next, start) in rows {
        let d = leader(state, &f, &LIMITS);
        assert_eq!((d.state, d.start_path), (next, start), "{says}");
    }
}

#[test]
fn its_own_pose_fails_and_recovers_a_brain_as_the_table_says() {
    let frame = |seen, missing_frames, ever_seen| OwnPoseFrame {
        seen,
        missing_frames,
        ever_seen,
    };
    let rows: Vec<(&str, S, OwnPoseFrame, Option<OwnPoseChange>)> = vec![
        (
            "seen, nothing changes",
            S::Formation,
            frame(true, 0, true),
            None,
        ),
        (
            "missing 9 frames, nothing changes",
            S::Formation,
            frame(false, 9, true),
            None,
        ),
        (
            "missing 10 frames, it fails",
            S::Formation,
            frame(false, 10, true),
            Some(OwnPoseChange::Lost),
        ),
        (
            "never seen, it does not fail",
            S::Waiting,
            frame(false, 50, false),
            None,
        ),
        (
            "failed and seen again, it recovers",
            S::Failed,
            frame(true, 0, true),
            Some(OwnPoseChange::Back),
        ),
        (
            "failed and still unseen, it stays failed",
            S::Failed,
            frame(false, 11, true),
            Some(OwnPoseChange::Lost),
        ),
    ];
    for (says, state, f, expected) in rows {
        assert_eq!(own_pose(state, &f, &LIMITS), expected, "{says}");
    }
    let leader = |path_started, path_error_m| RoleKind::Leader {
        path_started,
        path_error_m,
    };
    let recovery = |state, restart_path| Recovery {
        state,
        restart_path,
    };
    let rows = [
        (
            "a leader back within path_resume_max_m = 1 m of its path goes on with it",
            leader(true, 0.99),
            recovery(S::Formation, false),
        ),
        (
            "a leader back farther from its path starts the path over",
            leader(true, 1.01),
            recovery(S::Waiting, true),
        ),
        (
            "a leader whose path has not started waits for it, wherever it is",
            leader(false, 5.0),
            recovery(S::Waiting, false),
        ),
        (
            "a follower holds where it is",
            RoleKind::Follower,
            recovery(S::Hold, false),
        ),
    ];
    for (says, role, expected) in rows {
        assert_eq!(recovered_state(role, &LIMITS), expected, "{says}");
    }
}

#[test]
fn a_rejoin_ends_within_e_max_of_the_reference() {
    assert_eq!(rejoin_complete(S::Rejoin, 0.09, &LIMITS), S::Formation);
    assert_eq!(rejoin_complete(S::Rejoin, 0.11, &LIMITS), S::Rejoin);
    assert_eq!(rejoin_complete(S::Hold, 0.0, &LIMITS), S::Hold);
}
