//! Kill anything: each test flies a formation in lockstep (processes started by hand, the test
//! an observer of the clock so it sees every status), kills one process with SIGKILL once the
//! formation has converged, and checks that no survivor crashed, that the killed process's
//! dependents held within 3 frames, that after a restart with the same arguments the formation
//! converged again within the time the test states, that everything exits cleanly on SIGTERM, and
//! that the recording holds every frame up to the kill.

use echelon_recorder::Recording;
use echelon_shared::messages::BrainState;
use echelon_tests::bin_dir;
use echelon_tests::faults::FaultSwarm;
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
    let _ = echelon_shared::bus::remove_swarm_namespace(&swarm);
}

/// Feed it anything: a rogue process publishes on the leader's topics. Poses with a non-finite
/// number are rejected and counted by the followers, which fly on in formation. Then the leader's
/// brain dies and the rogue publishes only non-finite statuses in its name: the followers treat
/// a leader that sends only bad data as lost and hold within 3 frames of its last good status.
#[test]
fn a_rogue_publisher_is_rejected_and_a_leader_sending_only_bad_data_is_lost() {
    use echelon_shared::bus::TopicKind;
    use echelon_shared::messages::{Pose, Status};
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
