//! Unit tests of the brain without any process: real [`Brain`]s built from a [`BrainConfig`],
//! fed frames by hand or through ideal plants, and the pure [`super::transition`] functions.

use super::*;
use crate::estimator::EstimatorConfig;
use crate::generator::{FormationOffset, GeneratorGains};
use crate::hold::HoldLimits;
use crate::mocap::{Measurement, MeasurementModel};
use crate::own_state::OwnStateConfig;
use crate::paths::PathConfig;
use crate::quadrotor::QuadrotorParams;
use crate::tracking::TrackingGains;
use nalgebra::{UnitQuaternion, Vector3};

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
        path_resume_max_m: 1.0,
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

// ---------------------------------------------------------------------------------------------
// Table-driven transitions of real brains, frame by frame.
// ---------------------------------------------------------------------------------------------

/// Where the leader's reference starts in the tables, NED, m.
fn leader_start_m() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -1.5)
}

/// The leader's (and successor's) velocity once its formation flies: north at 0.5 m/s.
fn leader_velocity_mps() -> Vector3<f64> {
    Vector3::new(0.5, 0.0, 0.0)
}

/// The follower's own pose in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Own {
    /// An ideal plant: where its previous reference was (its start pose before any).
    Ideal,
    /// At this point, at rest.
    At([f64; 3]),
    /// Not tracked.
    Unseen,
}

/// What a brain is given in one frame of a table row.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Given {
    own: Own,
    /// The leader's pose is tracked.
    leader_seen: bool,
    /// The leader's status: its state and whether its formation flies; `None`: no status.
    leader: Option<(BrainState, bool)>,
    /// How many frames old the leader's status is (1: the previous frame's).
    status_age_frames: u64,
    /// The successor's pose is tracked and its status is this state (Leading: started).
    successor: Option<BrainState>,
    /// The rest of the swarm is ready (leaders).
    swarm_ready: bool,
}

impl Given {
    /// Nothing from the leader; its own pose ideal.
    fn silent_leader() -> Self {
        Self {
            own: Own::Ideal,
            leader_seen: false,
            leader: None,
            status_age_frames: 1,
            successor: None,
            swarm_ready: false,
        }
    }
    /// A leader seen at rest at its start, ready, its formation not started.
    fn leader_waits() -> Self {
        Self {
            leader_seen: true,
            leader: Some((BrainState::Ready, false)),
            ..Self::silent_leader()
        }
    }
    /// A leader seen flying its formation.
    fn leader_flies() -> Self {
        Self {
            leader: Some((BrainState::Formation, true)),
            ..Self::leader_waits()
        }
    }
    fn leader_unseen(self) -> Self {
        Self {
            leader_seen: false,
            ..self
        }
    }
    fn leader_state(self, state: BrainState) -> Self {
        Self {
            leader: Some((state, true)),
            ..self
        }
    }
    fn status_age(self, frames: u64) -> Self {
        Self {
            status_age_frames: frames,
            ..self
        }
    }
    fn own(self, own: Own) -> Self {
        Self { own, ..self }
    }
    fn successor(self, state: BrainState) -> Self {
        Self {
            successor: Some(state),
            ..self
        }
    }
    fn swarm_ready(self) -> Self {
        Self {
            swarm_ready: true,
            ..self
        }
    }
}

/// A brain driven frame by frame, with an ideal plant when asked.
struct Driver {
    brain: Brain,
    frame: u64,
    /// Its previous reference (the ideal plant's pose).
    pose: PathSample,
    /// Time the leader's formation started, s.
    leader_t0_s: Option<f64>,
}

impl Driver {
    fn new(config: BrainConfig, pose_m: Vector3<f64>) -> Self {
        Self {
            brain: Brain::new(config, 50.0).unwrap(),
            frame: 0,
            pose: PathSample::at_rest(pose_m),
            leader_t0_s: None,
        }
    }

    fn step(&mut self, given: &Given) -> BrainOutput {
        let k = self.frame;
        let t = k as f64 * DT_S;
        if given.leader.is_some_and(|(_, started)| started) && self.leader_t0_s.is_none() {
            self.leader_t0_s = Some(t);
        }
        let flown_s = self.leader_t0_s.map_or(0.0, |t0| t - t0);
        let (v, p) = match self.leader_t0_s {
            Some(_) => (
                leader_velocity_mps(),
                leader_start_m() + leader_velocity_mps() * flown_s,
            ),
            None => (Vector3::zeros(), leader_start_m()),
        };
        let leader = if given.leader_seen {
            seen(k, p, v, Vector3::zeros())
        } else {
            unseen(k)
        };
        let status = given.leader.map(|(state, started)| PeerStatus {
            frame: k.saturating_sub(given.status_age_frames),
            state,
            formation_started: started,
            start_position_m: Some(leader_start_m()),
            start_heading_rad: 0.0,
            heading_rad: 0.0,
        });
        // The successor flies beside the leader, 0.7 m to its right, since the leader started.
        let successor_m = given
            .successor
            .map(|_| seen(k, p + Vector3::new(0.0, 0.7, 0.0), v, Vector3::zeros()));
        let successor_status = given.successor.map(|state| PeerStatus {
            frame: k.saturating_sub(1),
            state,
            formation_started: true,
            start_position_m: Some(leader_start_m()),
            start_heading_rad: 0.0,
            heading_rad: 0.0,
        });
        let own = match given.own {
            Own::Ideal => Some(seen(
                k,
                self.pose.position,
                self.pose.velocity,
                self.pose.acceleration,
            )),
            Own::At(p) => Some(seen(
                k,
                Vector3::from(p),
                Vector3::zeros(),
                Vector3::zeros(),
            )),
            Own::Unseen => Some(unseen(k)),
        };
        let out = self.brain.step(&BrainInput {
            frame: k,
            time_s: t,
            dt_s: DT_S,
            own: own.as_ref(),
            gyro_radps: None,
            leader: Some(&leader),
            leader_status: status.as_ref(),
            successor: successor_m.as_ref(),
            successor_status: successor_status.as_ref(),
            swarm_ready: given.swarm_ready,
        });
        if out.tracking.is_some() {
            self.pose = out.reference;
        }
        self.frame += 1;
        out
    }
}

/// One row: a brain, a script of `(frames, given)` phases, and the state expected at the end
/// and, where given, the first frame in which it is reached and the states it goes through (each
/// run of equal states once, in order).
struct Row {
    says: &'static str,
    config: BrainConfig,
    start_pose_m: [f64; 3],
    script: Vec<(u32, Given)>,
    ends_in: BrainState,
    first_at_frame: Option<u64>,
    through: Vec<BrainState>,
}

impl Row {
    /// The states the row must go through, in order.
    fn through(self, states: &[BrainState]) -> Self {
        Self {
            through: states.to_vec(),
            ..self
        }
    }
}

/// Runs a row; returns every frame's state.
fn run(row: &Row) -> Vec<BrainState> {
    let mut driver = Driver::new(row.config.clone(), Vector3::from(row.start_pose_m));
    let mut states = Vec::new();
    for (frames, given) in &row.script {
        for _ in 0..*frames {
            states.push(driver.step(given).status.state);
        }
    }
    states
}

fn check(rows: &[Row]) {
    let mut failures = Vec::new();
    for row in rows {
        let states = run(row);
        let last = states.last().copied();
        let first = states
            .iter()
            .position(|s| *s == row.ends_in)
            .map(|i| i as u64);
        let mut runs = states.clone();
        runs.dedup();
        let ok = last == Some(row.ends_in)
            && row.first_at_frame.is_none_or(|f| first == Some(f))
            && (row.through.is_empty() || runs == row.through);
        if !ok {
            let trace: Vec<&str> = states.iter().map(|s| s.as_str()).collect();
            failures.push(format!(
                "{}: expected {} (first at frame {:?}, through {:?}), got {:?} (first at {:?}); states {:?}",
                row.says,
                row.ends_in.as_str(),
                row.first_at_frame,
                row.through,
                last.map(|s| s.as_str()),
                first,
                trace
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Where a follower at offset `d` of [`follower_role`] starts (the leader's start, heading 0).
const FOLLOWER_START_M: [f64; 3] = [-0.35, -0.35, -1.2];

fn follower_with(handover: Option<Handover>) -> BrainConfig {
    let mut config = config("f1", follower_role());
    if let Role::Follower { handover: h, .. } = &mut config.role {
        *h = handover;
    }
    config
}

fn follower_row(
    says: &'static str,
    script: Vec<(u32, Given)>,
    ends_in: BrainState,
    first_at_frame: Option<u64>,
) -> Row {
    Row {
        says,
        config: follower_with(None),
        start_pose_m: FOLLOWER_START_M,
        script,
        ends_in,
        first_at_frame,
        through: Vec::new(),
    }
}

/// Frames 0-2 the leader waits, 3-12 it flies (the follower triggers at frame 3).
fn into_formation() -> Vec<(u32, Given)> {
    vec![(3, Given::leader_waits()), (10, Given::leader_flies())]
}

fn then(mut script: Vec<(u32, Given)>, more: &[(u32, Given)]) -> Vec<(u32, Given)> {
    script.extend_from_slice(more);
    script
}

#[test]
fn a_follower_goes_through_every_transition_as_the_table_says() {
    use BrainState as S;
    let flies = Given::leader_flies();
    let rows = vec![
        follower_row(
            "a follower whose leader is silent waits",
            vec![(5, Given::silent_leader())],
            S::Waiting,
            Some(0),
        ),
        follower_row(
            "a follower at its initial reference while its leader waits is ready at once",
            vec![(3, Given::leader_waits())],
            S::Ready,
            Some(0),
        ),
        follower_row(
            "a follower 1 m from its initial reference waits",
            vec![(5, Given::leader_waits().own(Own::At([0.65, -0.35, -1.2])))],
            S::Waiting,
            Some(0),
        ),
        follower_row(
            "a ready follower flies in formation in the frame its leader's formation starts (35)",
            into_formation(),
            S::Formation,
            Some(3),
        ),
        follower_row(
            "a ready follower does not start while its leader is lost",
            vec![
                (3, Given::leader_waits()),
                (3, Given::leader_waits().leader_unseen()),
                (5, flies.leader_unseen()),
            ],
            S::Ready,
            Some(0),
        ),
        follower_row(
            "a ready follower starts with a leader unseen for 2 frames (under leader_lost_frames)",
            vec![
                (3, Given::leader_waits()),
                (2, flies.leader_unseen()),
                (5, flies),
            ],
            S::Formation,
            Some(3),
        ),
        follower_row(
            "a follower whose leader is unseen for 2 frames (under leader_lost_frames) flies on",
            then(into_formation(), &[(2, flies.leader_unseen()), (5, flies)]),
            S::Formation,
            Some(3),
        )
        .through(&[S::Ready, S::Formation]),
        follower_row(
            "a follower whose leader is unseen for leader_lost_frames = 3 frames holds",
            then(into_formation(), &[(3, flies.leader_unseen())]),
            S::Hold,
            Some(15),
        ),
        follower_row(
            "a follower whose leader's status is older than status_stale_frames holds",
            then(into_formation(), &[(1, flies.status_age(3))]),
            S::Hold,
            Some(13),
        ),
        follower_row(
            "a follower whose leader lands holds",
            then(into_formation(), &[(1, flies.leader_state(S::Landing))]),
            S::Hold,
            Some(13),
        ),
        follower_row(
            "a follower whose leader fails holds",
            then(into_formation(), &[(1, flies.leader_state(S::Failed))]),
            S::Hold,
            Some(13),
        ),
        follower_row(
            "a holding follower rejoins (Section 2.6) once its leader is healthy for rejoin_frames = 10 frames",
            then(
                into_formation(),
                &[(20, flies.leader_unseen()), (10, flies)],
            ),
            S::Rejoin,
            Some(42),
        )
        .through(&[S::Ready, S::Formation, S::Hold, S::Rejoin]),
        follower_row(
            "a holding follower whose leader is healthy for 9 frames still holds",
            then(into_formation(), &[(20, flies.leader_unseen()), (9, flies)]),
            S::Hold,
            Some(15),
        ),
        follower_row(
            "a rejoining follower within e_max of its reference flies in formation again",
            then(
                into_formation(),
                &[(20, flies.leader_unseen()), (20, flies)],
            ),
            S::Formation,
            Some(3),
        )
        .through(&[S::Ready, S::Formation, S::Hold, S::Rejoin, S::Formation]),
        follower_row(
            "a follower that starts while its leader flies rejoins after rejoin_frames frames",
            vec![(20, flies.own(Own::At([-1.0, -1.0, -1.2])))],
            S::Rejoin,
            Some(9),
        )
        .through(&[S::Waiting, S::Rejoin]),
        follower_row(
            "a follower that has seen its own pose fails when it is lost for own_lost_frames = 10 frames",
            then(into_formation(), &[(10, flies.own(Own::Unseen))]),
            S::Failed,
            Some(22),
        ),
        follower_row(
            "a failed follower whose own pose is back holds where it is",
            then(
                into_formation(),
                &[(10, flies.own(Own::Unseen)), (1, flies)],
            ),
            S::Hold,
            Some(23),
        )
        .through(&[S::Ready, S::Formation, S::Failed, S::Hold]),
        follower_row(
            "a follower that never saw its own pose waits rather than fails",
            vec![(15, Given::leader_waits().own(Own::Unseen))],
            S::Waiting,
            Some(0),
        ),
        Row {
            says: "a successor whose leader is lost in formation leads (hand-over)",
            config: follower_with(Some(Handover::Successor)),
            start_pose_m: FOLLOWER_START_M,
            script: then(into_formation(), &[(3, flies.leader_unseen()), (20, flies)]),
            ends_in: S::Leading,
            first_at_frame: Some(15),
            through: vec![S::Ready, S::Formation, S::Leading],
        },
        Row {
            says: "a rejoining follower whose leader is lost holds, then rejoins its leading successor",
            config: follower_with(Some(Handover::Rejoin {
                successor: "f2".into(),
                offset: FormationOffset {
                    dx_m: 0.35,
                    dy_m: -0.35,
                    dz_m: 0.0,
                },
            })),
            start_pose_m: FOLLOWER_START_M,
            script: then(
                into_formation(),
                &[
                    (3, flies.leader_unseen()),
                    (10, flies.leader_unseen().successor(S::Leading)),
                ],
            ),
            ends_in: S::Rejoin,
            first_at_frame: Some(25),
            through: vec![S::Ready, S::Formation, S::Hold, S::Rejoin],
        },
        Row {
            says: "a rejoining follower does not rejoin a successor that does not lead",
            config: follower_with(Some(Handover::Rejoin {
                successor: "f2".into(),
                offset: FormationOffset {
                    dx_m: 0.35,
                    dy_m: -0.35,
                    dz_m: 0.0,
                },
            })),
            start_pose_m: FOLLOWER_START_M,
            script: then(
                into_formation(),
                &[
                    (3, flies.leader_unseen()),
                    (20, flies.leader_unseen().successor(S::Formation)),
                ],
            ),
            ends_in: S::Hold,
            first_at_frame: Some(15),
            through: vec![S::Ready, S::Formation, S::Hold],
        },
    ];
    check(&rows);
}

fn leader_row(
    says: &'static str,
    start_pose_m: [f64; 3],
    script: Vec<(u32, Given)>,
    ends_in: BrainState,
    first_at_frame: Option<u64>,
) -> Row {
    Row {
        says,
        config: config("leader", waypoints_south()),
        start_pose_m,
        script,
        ends_in,
        first_at_frame,
        through: Vec::new(),
    }
}

#[test]
fn a_leader_goes_through_every_transition_as_the_table_says() {
    use BrainState as S;
    let alone = Given::silent_leader();
    let at_start = [0.0, 0.0, -1.5];
    let rows = vec![
        leader_row(
            "a leader without its own pose waits",
            at_start,
            vec![(3, alone.own(Own::Unseen))],
            S::Waiting,
            Some(0),
        ),
        leader_row(
            "a leader at its path's start is ready while the swarm is not",
            at_start,
            vec![(5, alone)],
            S::Ready,
            Some(0),
        ),
        leader_row(
            "a leader 1 m from its path's start waits even with the swarm ready",
            [1.0, 0.0, -1.5],
            vec![(5, alone.own(Own::At([1.0, 0.0, -1.5])).swarm_ready())],
            S::Waiting,
            Some(0),
        ),
        leader_row(
            "a ready leader starts its path when the swarm is ready: the trigger (35)",
            at_start,
            vec![(3, alone), (5, alone.swarm_ready())],
            S::Formation,
            Some(3),
        ),
        leader_row(
            "a flying leader flies on when the swarm is no longer ready",
            at_start,
            vec![(3, alone), (1, alone.swarm_ready()), (5, alone)],
            S::Formation,
            Some(3),
        ),
        leader_row(
            "a flying leader fails when its own pose is lost for own_lost_frames = 10 frames",
            at_start,
            vec![(3, alone.swarm_ready()), (10, alone.own(Own::Unseen))],
            S::Failed,
            Some(12),
        ),
        leader_row(
            "a failed leader whose path has started flies on when its own pose is back",
            at_start,
            vec![
                (3, alone.swarm_ready()),
                (10, alone.own(Own::Unseen)),
                (1, alone),
            ],
            S::Formation,
            Some(0),
        )
        .through(&[S::Formation, S::Failed, S::Formation]),
        leader_row(
            "a failed leader whose path has not started waits again when its own pose is back",
            [1.0, 0.0, -1.5],
            vec![
                (1, alone.own(Own::At([1.0, 0.0, -1.5]))),
                (10, alone.own(Own::Unseen)),
                (1, alone.own(Own::At([1.0, 0.0, -1.5]))),
            ],
            S::Waiting,
            Some(0),
        )
        .through(&[S::Waiting, S::Failed, S::Waiting]),
        leader_row(
            "a failed leader back more than path_resume_max_m = 1 m from its path (an airframe \
             restarted on the floor) starts the path over: it waits, flies to the start, and \
             the trigger starts the path again",
            at_start,
            vec![
                (3, alone.swarm_ready()),
                (10, alone.own(Own::Unseen)),
                (1, alone.own(Own::At([0.0, 0.0, 0.0]))),
                (3, alone.own(Own::At([0.0, 0.0, -1.5]))),
                (1, alone.swarm_ready()),
            ],
            S::Formation,
            Some(0),
        )
        .through(&[S::Formation, S::Failed, S::Waiting, S::Ready, S::Formation]),
    ];
    check(&rows);
}

/// The path of a leader that started over begins again at `t = 0` at the new trigger: its
/// reference is the path's start, not where the old path would be now.
#[test]
fn a_leader_that_started_its_path_over_flies_it_from_the_start() {
    let mut driver = Driver::new(
        config("leader", waypoints_south()),
        Vector3::new(0.0, 0.0, -1.5),
    );
    for _ in 0..100 {
        driver.step(&Given::silent_leader().swarm_ready());
    }
    for _ in 0..10 {
        driver.step(&Given::silent_leader().own(Own::Unseen));
    }
    let back = driver.step(&Given::silent_leader().own(Own::At([0.0, 0.0, 0.0])));
    assert_eq!(back.status.state, BrainState::Waiting);
    assert!(!back.status.formation_started);
    let at_start = driver.step(&Given::silent_leader().own(Own::At([0.0, 0.0, -1.5])));
    assert_eq!(at_start.status.state, BrainState::Ready);
    let trigger = driver.step(&Given::silent_leader().swarm_ready());
    assert_eq!(trigger.status.state, BrainState::Formation);
    assert!(trigger.status.formation_started);
    let r = trigger.reference;
    assert!(
        (r.position - Vector3::new(0.0, 0.0, -1.5)).norm() < 1e-9,
        "the restarted path's first reference is its start, got {:?}",
        r.position
    );
}

#[test]
fn a_leader_announces_that_its_formation_started_in_the_frame_of_the_trigger() {
    let mut driver = Driver::new(
        config("leader", waypoints_south()),
        Vector3::new(0.0, 0.0, -1.5),
    );
    let ready = driver.step(&Given::silent_leader());
    assert!(!ready.status.formation_started);
    let trigger = driver.step(&Given::silent_leader().swarm_ready());
    assert_eq!(trigger.status.state, BrainState::Formation);
    assert!(trigger.status.formation_started);
}

#[test]
fn a_follower_with_d_x_zero_is_refused_with_the_generators_typed_error_as_source() {
    let mut config = follower_with(None);
    if let Role::Follower { offset, .. } = &mut config.role {
        offset.dx_m = 0.0;
    }
    let e = Brain::new(config, 50.0).unwrap_err();
    assert_eq!(
        e,
        BrainError::Generator(crate::generator::GeneratorError::ZeroLongitudinalOffset)
    );
    assert!(e.to_string().starts_with("generator: "), "{e}");
    let source = std::error::Error::source(&e).expect("a source");
    assert_eq!(e.to_string(), format!("generator: {source}"));
}

#[test]
fn a_brain_with_invalid_hold_limits_is_refused_with_the_holds_message() {
    let mut config = follower_with(None);
    config.hold.max_jerk_mps3 = 0.0;
    let e = Brain::new(config, 50.0).unwrap_err();
    assert!(matches!(e, BrainError::Hold(_)), "{e:?}");
    assert!(e.to_string().starts_with("vehicle: hold: "), "{e}");
}
