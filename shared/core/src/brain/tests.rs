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
