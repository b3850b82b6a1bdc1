//! Kill anything: each test flies a formation in lockstep (processes started by hand, the test
//! an observer of the clock so it sees every status), kills one process with SIGKILL once the
//! formation has converged, and checks that no survivor crashed, that the killed process's
//! dependents held within 3 frames, that after a restart with the same arguments the formation
//! converged again within the time the test states, that everything exits cleanly on SIGTERM, and
//! that the recording holds every frame up to the kill.

use echelon_messages::BrainState;
use echelon_recorder::Recording;
use echelon_tests::bin_dir;
use echelon_tests::faults::FaultSwarm;
use std::collections::BTreeMap;
use std::time::Duration;

const WALL: Duration = Duration::from_secs(120);
/// Section 4 converges within ~20 s of its trigger (frame ~416): kill at 30 s.
const KILL_AT: u64 = 1500;

/// Every status of `vehicle` published up to frame `up_to` (as the observer saw them) is in the
/// recording, once, in order, with no gap from its first frame.
fn assert_recorded(rec: &Recording, s: &FaultSwarm, vehicle: &str, up_to: u64) {
    let recorded: Vec<u64> = rec.vehicles[vehicle]
        .status
        .iter()
        .map(|s| s.frame)
        .take_while(|f| *f <= up_to)
        .collect();
    let seen: Vec<u64> = s.traces[vehicle]
        .statuses
        .iter()
        .map(|(f, ..)| *f)
        .take_while(|f| *f <= up_to)
        .collect();
    assert!(!recorded.is_empty(), "{vehicle}: nothing recorded");
    assert_eq!(
        recorded, seen,
        "{vehicle}: the recording differs from what was published up to frame {up_to}"
    );
    assert!(
        recorded.windows(2).all(|w| w[1] == w[0] + 1),
        "{vehicle}: frames not contiguous"
    );
}

fn finish(mut s: FaultSwarm, killed: &str, killed_up_to: u64) {
    assert!(
        s.crashed(&[]).is_empty(),
        "processes died on their own: {:?}",
        s.crashed(&[])
    );
    let codes = s.stop();
    assert!(
        codes.values().all(|c| *c == Some(0)),
        "unclean exits on SIGTERM: {codes:?}"
    );
    let rec = Recording::open(&s.recording).expect("recording");
    assert!(rec.complete);
    assert_recorded(&rec, &s, killed, killed_up_to);
    for v in &s.scenario.vehicles {
        assert_recorded(&rec, &s, &v.name, killed_up_to);
    }
}

/// A follower's brain dies: its leader and sibling fly on; its plant's failsafe lands it; started
/// again, the follower joins the flying formation (Section 2.6 with respect to its leader's
/// current motion) and all three are in formation (generator error < 5 cm) within 40 s.
#[test]
fn a_follower_brain_killed_and_restarted() {
    let mut s = FaultSwarm::start("kfb", "section-4");
    s.run_to(KILL_AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let last = s.traces["f1"].last().unwrap().0;
    s.kill("brain:f1");
    s.run_to(KILL_AT + 500, WALL);
    let st = s.states();
    assert_eq!(
        (st["leader"], st["f2"]),
        (BrainState::Formation, BrainState::Formation)
    );
    s.restart("brain:f1");
    assert!(
        s.run_until(2000, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}",
        s.states()
    );
    finish(s, "f1", last);
}

/// The leader's brain dies: both followers hold within 3 frames of its last status. Started
/// again, the leader flies to its path's start, the trigger fires again with the followers
/// holding, they rejoin it, and all are in formation within 60 s.
#[test]
fn the_leader_brain_killed_and_restarted() {
    let mut s = FaultSwarm::start("klb", "section-4");
    s.run_to(KILL_AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    s.kill("brain:leader");
    s.run_to(KILL_AT + 100, WALL);
    let last = s.traces["leader"].last().unwrap().0;
    for f in ["f1", "f2"] {
        let hold = s.traces[f]
            .first_in(BrainState::Hold, last)
            .unwrap_or_else(|| panic!("{f} never held"));
        assert!(
            hold <= last + 3,
            "{f} held at frame {hold}, leader's last status at {last}"
        );
    }
    s.restart("brain:leader");
    assert!(
        s.run_until(3000, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}",
        s.states()
    );
    finish(s, "leader", last);
}

/// A follower's plant dies: the mocap stops tracking it, its brain fails (no own pose) and its
/// sibling and leader fly on. The plant started again (on the floor, as a rebooted airframe),
/// the follower holds, rejoins, and all are in formation within 40 s.
#[test]
fn a_plant_killed_and_restarted() {
    let mut s = FaultSwarm::start("kpl", "section-4");
    s.run_to(KILL_AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let last = s.traces["f2"].last().unwrap().0;
    s.kill("plant:f2");
    assert!(
        s.run_until(200, |s| s.states()["f2"] == BrainState::Failed),
        "f2 did not notice: {:?}",
        s.states()
    );
    let st = s.states();
    assert_eq!(
        (st["leader"], st["f1"]),
        (BrainState::Formation, BrainState::Formation)
    );
    s.restart("plant:f2");
    assert!(
        s.run_until(2000, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}",
        s.states()
    );
    finish(s, "f2", last);
}

/// The mocap emulator dies: the clock stops and nothing moves in lockstep. Started again, it
/// continues the plants' frame numbering, the swarm resumes, and all are in formation within
/// 10 s.
#[test]
fn the_mocap_emulator_killed_and_restarted() {
    let mut s = FaultSwarm::start("kmo", "section-4");
    s.run_to(KILL_AT, WALL);
    let at = s.frame;
    s.kill("mocap");
    s.idle(Duration::from_millis(500));
    assert!(
        s.frame <= at + 1,
        "the clock went on without the mocap: {} -> {}",
        at,
        s.frame
    );
    s.restart("mocap");
    s.run_to(at + 50, WALL);
    assert!(
        s.run_until(500, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}",
        s.states()
    );
    finish(s, "leader", at.saturating_sub(1));
}

/// The recorder dies: the clock stops waiting for it after its timeout and the swarm flies on;
/// the killed recorder's file reads back, frames contiguous from 0, up to its last complete
/// chunk (chunks close every second of wall time). Started again with the same arguments, the
/// recorder keeps that file and records into `recording-1.mcap`, which is complete at the end.
#[test]
fn the_recorder_killed() {
    let mut s = FaultSwarm::start("kre", "section-4");
    s.run_to(KILL_AT, WALL);
    s.idle(Duration::from_millis(1500));
    s.kill("recorder");
    let at = s.frame;
    s.run_to(at + 200, WALL);
    s.restart("recorder");
    s.run_to(at + 400, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    assert!(
        s.crashed(&["recorder"]).is_empty(),
        "{:?}",
        s.crashed(&["recorder"])
    );
    let codes = s.stop();
    assert!(codes.values().all(|c| *c == Some(0)), "{codes:?}");
    let rec = Recording::open(&s.recording).expect("a killed recorder's file reads back");
    assert!(!rec.complete);
    let last = rec.vehicles["leader"]
        .status
        .last()
        .expect("nothing recorded")
        .frame;
    assert_recorded(&rec, &s, "leader", last);
}

/// A follower in the middle of a depth-3 cascade loses its brain: its two followers hold within
/// 3 frames; restarted, it rejoins its leader and its followers rejoin it: every level is back in
/// formation (generator error < 5 cm) within 60 s.
#[test]
fn a_mid_cascade_brain_killed_and_restarted() {
    let mut s = FaultSwarm::start("kca", "cascade-15");
    s.run_to(2000, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    s.kill("brain:l1-0");
    s.run_to(2100, WALL);
    let last = s.traces["l1-0"].last().unwrap().0;
    for f in ["l2-0", "l2-1"] {
        let hold = s.traces[f]
            .first_in(BrainState::Hold, last)
            .unwrap_or_else(|| panic!("{f} never held"));
        assert!(
            hold <= last + 3,
            "{f} held at frame {hold}, its leader's last status at {last}"
        );
    }
    s.restart("brain:l1-0");
    assert!(
        s.run_until(3000, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}",
        s.states()
    );
    finish(s, "l1-0", last);
}

/// The launcher dies (SIGKILL): its children get SIGTERM from the kernel (PR_SET_PDEATHSIG) and
/// stop within 5 s instead of flying on.
#[test]
fn the_launchers_children_stop_when_it_dies() {
    let swarm = echelon_tests::unique_swarm("kla");
    let dir = echelon_tests::TempDir::new("kla");
    let mut launcher = std::process::Command::new(bin_dir().join("echelon"))
        .args([
            "run",
            "section-4",
            "--clock",
            "real-time",
            "--duration-s",
            "600",
            "--quiet",
            "--swarm",
            &swarm,
        ])
        .arg("--run-dir")
        .arg(dir.path().join("run"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("echelon run");
    let pid = launcher.id();
    // Wait until it has started its 7 children and the recorder.
    let children = |ppid: u32| -> Vec<u32> {
        std::fs::read_dir("/proc")
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()))
            .filter(|p| {
                std::fs::read_to_string(format!("/proc/{p}/stat"))
                    .ok()
                    .and_then(|s| s.rsplit(')').next().map(str::to_string))
                    .and_then(|rest| {
                        rest.split_whitespace()
                            .nth(1)
                            .and_then(|x| x.parse::<u32>().ok())
                    })
                    == Some(ppid)
            })
            .collect()
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    let mut kids = children(pid);
    while kids.len() < 8 {
        assert!(
            std::time::Instant::now() < deadline,
            "launcher started only {} children",
            kids.len()
        );
        std::thread::sleep(Duration::from_millis(100));
        kids = children(pid);
    }
    std::thread::sleep(Duration::from_secs(1));
    launcher.kill().expect("SIGKILL the launcher");
    launcher.wait().expect("reap the launcher");
    let alive = |p: &u32| {
        std::fs::read_to_string(format!("/proc/{p}/stat"))
            .ok()
            .and_then(|s| {
                s.rsplit(')')
                    .next()
                    .map(|r| r.split_whitespace().next() != Some("Z"))
            })
            .unwrap_or(false)
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while kids.iter().any(alive) && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    let left: Vec<u32> = kids.iter().copied().filter(alive).collect();
    for p in &left {
        // SAFETY: kill(2) on a process this test's child started; never reached when it passes.
        unsafe {
            libc::kill(*p as i32, libc::SIGKILL);
        }
    }
    assert!(
        left.is_empty(),
        "children still running 5 s after the launcher died: {left:?}"
    );
    let _ = echelon_bus::remove_swarm_namespace(&swarm);
}

/// Feed it anything: a rogue process publishes on the leader's topics. Poses with a non-finite
/// number are rejected and counted by the followers, which fly on in formation. Then the leader's
/// brain dies and the rogue publishes only non-finite statuses in its name: the followers treat
/// a leader that sends only bad data as lost and hold within 3 frames of its last good status.
#[test]
fn a_rogue_publisher_is_rejected_and_a_leader_sending_only_bad_data_is_lost() {
    use echelon_bus::TopicKind;
    use echelon_messages::{Pose, Status};
    let mut s = FaultSwarm::start("rog", "section-4");
    s.run_to(KILL_AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let before = s.traces["f1"].rejected;
    let mut rogue_pose = s
        .bus()
        .publisher::<Pose>("leader", TopicKind::Pose)
        .expect("rogue pose");
    let start = s.frame;
    while s.frame < start + 100 {
        let bad = Pose {
            frame: s.frame,
            time_s: f64::NAN,
            position_ned_m: [f64::NAN; 3],
            tracked: 1,
            ..Pose::default()
        };
        rogue_pose.publish(&bad).expect("publish");
        s.run_to(s.frame + 1, WALL);
    }
    assert!(s.traces["f1"].rejected > before, "f1 counted no rejection");
    assert!(
        s.all_in_formation(0.05),
        "bad poses disturbed the formation: {:?}",
        s.states()
    );
    drop(rogue_pose);
    let mut rogue_status = s
        .bus()
        .publisher::<Status>("leader", TopicKind::Status)
        .expect("rogue status");
    s.kill("brain:leader");
    let end = s.frame + 100;
    while s.frame < end {
        let bad = Status {
            frame: s.frame,
            time_s: s.frame as f64 * 0.02,
            start_error_m: f64::NAN,
            ..Status::default()
        };
        rogue_status.publish(&bad).expect("publish");
        s.run_to(s.frame + 1, WALL);
    }
    // The newest good status (the observer, like the followers, rejects the non-finite ones).
    let last = s.traces["leader"].last().unwrap().0;
    for f in ["f1", "f2"] {
        let hold = s.traces[f]
            .first_in(BrainState::Hold, last)
            .unwrap_or_else(|| panic!("{f} never held"));
        assert!(
            hold <= last + 3,
            "{f} held at frame {hold}, last good leader status at {last}"
        );
    }
    drop(rogue_status);
    assert!(s.crashed(&["brain:leader"]).is_empty());
    s.stop();
}

/// Twenty times, a random process of a flying swarm (a brain, a plant or the mocap emulator) is
/// killed with SIGKILL and started again; after each restart the formation is back (every brain
/// in formation, generator error < 5 cm) within 80 s of sim time. At the end nothing crashed,
/// everything stops cleanly, and no dead node is left for anyone to clean up.
#[test]
fn twenty_random_kills_and_restarts() {
    let mut s = FaultSwarm::start("rnd", "section-4");
    s.run_to(KILL_AT, WALL);
    let victims = [
        "brain:leader",
        "brain:f1",
        "brain:f2",
        "plant:leader",
        "plant:f1",
        "plant:f2",
        "mocap",
    ];
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    for round in 0..20 {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        let victim = victims[(seed % victims.len() as u64) as usize];
        s.kill(victim);
        if victim == "mocap" {
            s.idle(Duration::from_millis(300));
        } else {
            let f = s.frame;
            s.run_to(f + 50, WALL);
        }
        s.restart(victim);
        assert!(
            s.run_until(4000, |s| s.all_in_formation(0.05)),
            "round {round}: not back in formation after {victim}: {:?}",
            s.states()
        );
    }
    assert!(s.crashed(&[]).is_empty(), "{:?}", s.crashed(&[]));
    assert_eq!(s.stale_nodes(), 0, "dead nodes left behind");
    let codes = s.stop();
    assert!(codes.values().all(|c| *c == Some(0)), "{codes:?}");
}

/// A built-in scenario, optionally cut down to the vehicles `keep`, in which `leader` names
/// `successor` (echelon_core::handover).
fn with_successor(
    builtin: &str,
    keep: Option<&[&str]>,
    leader: &str,
    successor: &str,
) -> echelon_core::scenario::Scenario {
    let mut sc = echelon_core::scenario::Scenario::parse_builtin(builtin).expect("built-in");
    if let Some(keep) = keep {
        sc.vehicles.retain(|v| keep.contains(&v.name.as_str()));
    }
    sc.name = format!("{builtin}-handover");
    sc.vehicles
        .iter_mut()
        .find(|v| v.name == leader)
        .expect("leader")
        .successor = Some(successor.to_string());
    sc.validate().expect("a valid hand-over scenario");
    sc
}

/// `vehicle`'s newest status (of the last 5 frames) is in `state` with a generator error below
/// `max_error_m`.
fn is_in(s: &FaultSwarm, vehicle: &str, state: BrainState, max_error_m: f64) -> bool {
    s.traces
        .get(vehicle)
        .and_then(|t| t.last())
        .is_some_and(|(f, st, e)| f + 5 >= s.frame && st == state && e < max_error_m)
}

/// The states `vehicle` reported after frame `from`.
fn states_after(s: &FaultSwarm, vehicle: &str, from: u64) -> Vec<BrainState> {
    s.traces[vehicle]
        .statuses
        .iter()
        .filter(|(f, ..)| *f > from)
        .map(|(_, st, _)| *st)
        .collect()
}

/// The true position and velocity of `vehicle` at `frame` from a recording.
fn truth_at(rec: &Recording, vehicle: &str, frame: u64) -> ([f64; 3], [f64; 3]) {
    let t = rec.vehicles[vehicle]
        .truth
        .iter()
        .find(|t| t.frame == frame)
        .unwrap_or_else(|| panic!("{vehicle}: no truth for frame {frame}"));
    (t.position_ned_m, t.velocity_ned_mps)
}

/// Over the last `n` frames recorded for both `a` and `b`, the largest deviation of the
/// horizontal distance from `a` to `b` from `expected_m`, and the largest vertical distance.
/// Panics unless there are `n` such frames (no data is no pass).
fn distance_deviation(rec: &Recording, a: &str, b: &str, expected_m: f64, n: usize) -> (f64, f64) {
    let of_b: BTreeMap<u64, [f64; 3]> = rec.vehicles[b]
        .truth
        .iter()
        .map(|u| (u.frame, u.position_ned_m))
        .collect();
    let both: Vec<([f64; 3], [f64; 3])> = rec.vehicles[a]
        .truth
        .iter()
        .rev()
        .filter_map(|t| of_b.get(&t.frame).map(|u| (t.position_ned_m, *u)))
        .take(n)
        .collect();
    assert_eq!(
        both.len(),
        n,
        "{a} and {b}: too few frames recorded for both"
    );
    let mut worst = (0.0f64, 0.0f64);
    for (t, u) in both {
        let d = |k: usize| t[k] - u[k];
        let h = (d(0).hypot(d(1)) - expected_m).abs();
        worst = (worst.0.max(h), worst.1.max(d(2).abs()));
    }
    worst
}

/// Leader hand-over in the three-vehicle formation of Section 4 (with the Kalman estimator of
/// cascade-15), `successor = "f1"`: the leader
/// (brain and plant) is killed in flight. f1 never holds: within 3 frames of the leader's last
/// status it reports `leading` and flies on along the leader's last motion (1 s later it has
/// moved on by at least half the leader's last speed times 1 s along the leader's last
/// velocity). f2 holds within 3 frames, braking (its speed never rises and falls by at least
/// 0.1 m/s), switches to f1 and is back in formation with it (generator error < 5 cm) within
/// 295 frames of the leader's last status (measured 255 with the C⁴ hold brake; 15 % margin), at the
/// hand-over offset (0.35, -0.35 - 0.35, 0): 0.78 m from
/// f1 horizontally, within 10 cm, and at its height within 10 cm, over the last 5 s. The leader
/// restarted then (plant and brain) is not re-adopted: f1 leads on and f2 stays in formation
/// with f1 for 5 s. No survivor crashed, all exit 0 on SIGTERM, and the recording holds every
/// frame up to the kill.
#[test]
fn the_leader_lost_for_good_and_its_successor_leads() {
    let mut sc = with_successor("section-4", None, "leader", "f1");
    // The Kalman estimator of cascade-15 in place of the paper's 100-tap moving average, whose
    // ~1 s delay (0.3 m on the lemniscate's turns) would hide the hand-over offset in the
    // distances (see shared/core/tests/sim.rs: that distance is reported, not asserted).
    sc.defaults.estimator = echelon_core::scenario::Scenario::builtin("cascade-15")
        .expect("built-in")
        .defaults
        .estimator
        .clone();
    let mut s = FaultSwarm::start_scenario("kho", sc);
    s.run_to(KILL_AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    s.kill("brain:leader");
    s.kill("plant:leader");
    s.run_to(KILL_AT + 20, WALL);
    let last = s.traces["leader"].last().unwrap().0;
    let leading = s.traces["f1"]
        .first_in(BrainState::Leading, last)
        .expect("f1 never took the lead");
    let hold = s.traces["f2"]
        .first_in(BrainState::Hold, last)
        .expect("f2 never held");
    assert!(
        leading <= last + 3,
        "f1 led at {leading}, leader's last status {last}"
    );
    assert!(
        hold <= last + 3,
        "f2 held at {hold}, leader's last status {last}"
    );
    let back = s.run_until(295 - (s.frame - last), |s| {
        is_in(s, "f2", BrainState::Formation, 0.05)
    });
    assert!(back, "f2 not back in formation with f1: {:?}", s.states());
    let rejoined = s.frame;
    s.run_to(rejoined + 250, WALL);
    // Formation until it noticed, then leading, never holding.
    let f1 = states_after(&s, "f1", last);
    assert!(
        f1.iter()
            .skip_while(|st| **st == BrainState::Formation)
            .all(|st| *st == BrainState::Leading),
        "f1 held or left the lead: {f1:?}"
    );
    assert!(
        is_in(&s, "f2", BrainState::Formation, 0.05),
        "{:?}",
        s.states()
    );
    // The leader restarted (plant and brain) is not re-adopted: f1 leads on, f2 follows f1.
    s.restart("plant:leader");
    s.restart("brain:leader");
    let restarted = s.frame;
    s.run_to(restarted + 250, WALL);
    assert!(
        states_after(&s, "f1", restarted)
            .iter()
            .all(|st| *st == BrainState::Leading),
        "f1 gave the lead back: {:?}",
        s.states()
    );
    assert!(
        states_after(&s, "f2", restarted)
            .iter()
            .all(|st| *st == BrainState::Formation),
        "f2 left f1: {:?}",
        s.states()
    );
    eprintln!(
        "hand-over: leader's last status {last}, f1 leading at +{}, f2 hold at +{}, f2 in formation with f1 at +{} frames",
        leading - last,
        hold - last,
        rejoined - last
    );
    let mut s = s;
    assert!(s.crashed(&[]).is_empty(), "{:?}", s.crashed(&[]));
    let codes = s.stop();
    assert!(codes.values().all(|c| *c == Some(0)), "{codes:?}");
    let rec = Recording::open(&s.recording).expect("recording");
    assert!(rec.complete);
    for v in &s.scenario.vehicles {
        assert_recorded(&rec, &s, &v.name, last);
    }
    // f1 flies on along the leader's last velocity, at about its own speed.
    let leader_last_truth = rec.vehicles["leader"]
        .truth
        .iter()
        .rev()
        .find(|t| t.frame <= last)
        .expect("the leader's truth")
        .frame;
    let (_, v_l) = truth_at(&rec, "leader", leader_last_truth);
    let (p0, v0) = truth_at(&rec, "f1", last);
    let (p1, _) = truth_at(&rec, "f1", last + 50);
    let (_, v5) = truth_at(&rec, "f1", last + 250);
    let speed_l = v_l[0].hypot(v_l[1]);
    let speed_0 = v0[0].hypot(v0[1]);
    let speed_5 = v5[0].hypot(v5[1]);
    let along = ((p1[0] - p0[0]) * v_l[0] + (p1[1] - p0[1]) * v_l[1]) / speed_l;
    eprintln!(
        "f1 moved {along:.3} m along the leader's last velocity ({speed_l:.3} m/s) in 1 s; its speed {speed_0:.3} m/s at the kill, {speed_5:.3} m/s 5 s later"
    );
    assert!(
        along > 0.5 * speed_l * 1.0,
        "f1 did not fly on: {along} m in 1 s, the leader's last speed {speed_l} m/s"
    );
    assert!(speed_5 > 0.5 * speed_0, "f1 slowed down: {speed_5} m/s");
    // f2 braked: during its hold (which ends when f1 reports leading and f2 rejoins it: about
    // 20 frames) its speed never rose and fell by at least 0.1 m/s. Braking to rest is the
    // braking reference's own unit test (echelon_core::hold); the hold here is too short for it.
    let hold_end = s.traces["f2"]
        .statuses
        .iter()
        .find(|(f, st, _)| *f > hold && *st != BrainState::Hold)
        .map_or(s.frame, |(f, ..)| *f - 1);
    let speed = |f: u64| {
        let (_, v) = truth_at(&rec, "f2", f);
        (v[0].powi(2) + v[1].powi(2) + v[2].powi(2)).sqrt()
    };
    let entry = speed(hold);
    let peak = (hold..=hold_end).map(speed).fold(0.0, f64::max);
    eprintln!(
        "f2 held frames {hold}..={hold_end}: speed {entry:.3} m/s at entry, peak {peak:.3}, {:.3} at the end",
        speed(hold_end)
    );
    assert!(
        hold_end >= hold + 10,
        "f2's hold lasted {} frames: too short to judge its braking",
        hold_end - hold + 1
    );
    assert!(peak <= entry + 0.05, "f2 sped up in its hold: {peak} m/s");
    assert!(
        speed(hold_end) <= entry - 0.1,
        "f2 did not brake: {entry} m/s at entry, {} m/s at the end of its hold",
        speed(hold_end)
    );
    // At the hand-over offset.
    let expected = 0.35f64.hypot(0.7);
    let (dh, dz) = distance_deviation(&rec, "f2", "f1", expected, 250);
    eprintln!(
        "f2-f1 over the last 5 s: |horizontal - {expected:.3}| <= {dh:.3} m, |dz| <= {dz:.3} m"
    );
    assert!(
        dh < 0.1 && dz < 0.1,
        "f2 not at the hand-over offset: {dh} m, {dz} m"
    );
}

/// Leader hand-over at the top of a depth-3 cascade (cascade-15 cut down to leader, l1-0, l1-1,
/// l2-0, l2-2, l3-0; `successor = "l1-0"`): the leader (brain and plant) is killed in flight.
/// l1-0 leads within 3 frames and never holds; its own followers l2-0 and l3-0 stay in formation
/// throughout; l1-1 holds within 3 frames and is back in formation with l1-0 within 90 frames of
/// the leader's last status (README: about 60 measured; 50 % margin), 2.06 m to its side (hand-over offset (0.5, -2.0, 0)), within 10 cm; l1-1's follower
/// l2-2 is in formation at the end. No survivor crashed, all exit 0 on SIGTERM, and the
/// recording holds every frame up to the kill.
#[test]
fn a_hand_over_at_the_top_of_a_cascade() {
    let keep = ["leader", "l1-0", "l1-1", "l2-0", "l2-2", "l3-0"];
    let sc = with_successor("cascade-15", Some(&keep), "leader", "l1-0");
    let mut s = FaultSwarm::start_scenario("kch", sc);
    s.run_to(2000, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    s.kill("brain:leader");
    s.kill("plant:leader");
    s.run_to(2020, WALL);
    let last = s.traces["leader"].last().unwrap().0;
    let leading = s.traces["l1-0"]
        .first_in(BrainState::Leading, last)
        .expect("l1-0 never took the lead");
    let hold = s.traces["l1-1"]
        .first_in(BrainState::Hold, last)
        .expect("l1-1 never held");
    assert!(
        leading <= last + 3,
        "l1-0 led at {leading}, leader's last status {last}"
    );
    assert!(
        hold <= last + 3,
        "l1-1 held at {hold}, leader's last status {last}"
    );
    let back = s.run_until(90 - (s.frame - last), |s| {
        ["l1-1", "l2-0", "l2-2", "l3-0"]
            .iter()
            .all(|v| is_in(s, v, BrainState::Formation, 0.05))
    });
    assert!(back, "not back in formation: {:?}", s.states());
    let rejoined = s.frame;
    s.run_to(rejoined + 250, WALL);
    for v in ["l2-0", "l3-0"] {
        assert!(
            states_after(&s, v, last)
                .iter()
                .all(|st| *st == BrainState::Formation),
            "{v} left the formation: {:?}",
            states_after(&s, v, last)
        );
    }
    let l10 = states_after(&s, "l1-0", last);
    assert!(
        l10.iter()
            .skip_while(|st| **st == BrainState::Formation)
            .all(|st| *st == BrainState::Leading),
        "l1-0 held or left the lead: {l10:?}"
    );
    eprintln!(
        "cascade hand-over: leader's last status {last}, l1-0 leading at +{}, l1-1 hold at +{}, all in formation at +{} frames",
        leading - last,
        hold - last,
        rejoined - last
    );
    let mut s = s;
    assert!(s.crashed(&["brain:leader", "plant:leader"]).is_empty());
    let codes = s.stop();
    assert!(codes.values().all(|c| *c == Some(0)), "{codes:?}");
    let rec = Recording::open(&s.recording).expect("recording");
    assert!(rec.complete);
    for v in &s.scenario.vehicles {
        assert_recorded(&rec, &s, &v.name, last);
    }
    let expected = 0.5f64.hypot(2.0);
    let (dh, dz) = distance_deviation(&rec, "l1-1", "l1-0", expected, 250);
    eprintln!(
        "l1-1 to l1-0 over the last 5 s: |horizontal - {expected:.3}| <= {dh:.3} m, |dz| <= {dz:.3} m"
    );
    assert!(
        dh < 0.1 && dz < 0.1,
        "l1-1 not at the hand-over offset: {dh} m, {dz} m"
    );
}
