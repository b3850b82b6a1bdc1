//! Kill anything: each test flies a formation in lockstep (processes started by hand, the test
//! an observer of the clock so it sees every status), kills one process with SIGKILL once the
//! formation has converged, and checks that no survivor crashed, that the killed process's
//! dependents held within 3 frames, that after a restart with the same arguments the formation
//! converged again within the time the test states, that everything exits cleanly on SIGTERM, and
//! that the recording holds every frame up to the kill.

use echelon_messages::BrainState;
use echelon_recorder::Recording;
use echelon_runtime::procfs::ProcStat;
use echelon_tests::bin_dir;
use echelon_tests::faults::{CASCADE_15, FaultSwarm, SECTION_4, WINDOW, assert_truly_in_formation};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

const WALL: Duration = Duration::from_secs(120);
/// Section 4 converges within ~20 s of its trigger (frame ~416): kill at 30 s.
const KILL_AT: u64 = 1500;

/// Every process still running stopped with status 0 on SIGTERM, and none was missing from
/// the stop (an empty map is no pass): `dead` are the processes the test left dead.
fn assert_clean_stop(s: &mut FaultSwarm, dead: &[&str]) {
    let expected: Vec<String> = s
        .process_names()
        .into_iter()
        .filter(|n| !dead.contains(&n.as_str()))
        .collect();
    let codes = s.stop();
    assert!(!codes.is_empty(), "nothing was running at the stop");
    assert_eq!(
        codes.keys().cloned().collect::<Vec<_>>(),
        expected,
        "not every process was running at the stop: {codes:?}"
    );
    assert!(
        codes.values().all(|c| *c == Some(0)),
        "unclean exits on SIGTERM: {codes:?}"
    );
}

/// Runs [`WINDOW`] frames on from now (the brains said the formation is back) and 5 more (so
/// that every process has published the window's last frame before the next kill or the stop),
/// and returns the end of the window to judge by the truth.
fn fly_window(s: &mut FaultSwarm) -> u64 {
    let to = s.frame + WINDOW;
    s.run_to(to + 5, WALL);
    to
}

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

/// Checks that nothing crashed, stops the swarm cleanly, and checks that the recording is
/// complete and holds every status up to `killed_up_to`; returns it.
fn finish(s: &mut FaultSwarm, killed: &str, killed_up_to: u64) -> Recording {
    assert!(
        s.crashed(&[]).is_empty(),
        "processes died on their own: {:?}",
        s.crashed(&[])
    );
    assert_clean_stop(s, &[]);
    let rec = Recording::open(&s.recording).expect("recording");
    assert!(rec.complete, "the recording is not complete");
    assert_recorded(&rec, s, killed, killed_up_to);
    for v in &s.scenario.vehicles {
        assert_recorded(&rec, s, &v.name, killed_up_to);
    }
    rec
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
    let to = fly_window(&mut s);
    let rec = finish(&mut s, "f1", last);
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "f1's brain restarted");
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
    let to = fly_window(&mut s);
    let rec = finish(&mut s, "leader", last);
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "the leader's brain restarted");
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
    let to = fly_window(&mut s);
    let rec = finish(&mut s, "f2", last);
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "f2's plant restarted");
}

/// The leader's plant dies: its brain fails (no own pose) and both followers hold. Started
/// again, the airframe is on the floor at its initial position, metres from where its path's
/// reference is now: the leader starts its path over (`formation.path_resume_max_m`): it flies
/// to the path's start, the trigger fires with the followers holding, they rejoin, and all are
/// in formation (by their word and by the truth) within 80 s. (It used to chase the path's
/// current reference from the floor with its followers chasing it, and took longer than that.)
#[test]
fn the_leader_plant_killed_and_restarted() {
    let mut s = FaultSwarm::start("klp", "section-4");
    s.run_to(KILL_AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let last = s.traces["leader"].last().unwrap().0;
    s.kill("plant:leader");
    assert!(
        s.run_until(200, |s| s.states()["leader"] == BrainState::Failed),
        "the leader did not notice: {:?}",
        s.states()
    );
    let failed = s.traces["leader"]
        .first_in(BrainState::Failed, last)
        .unwrap();
    for f in ["f1", "f2"] {
        let hold = s.traces[f]
            .first_in(BrainState::Hold, last)
            .unwrap_or_else(|| panic!("{f} never held"));
        assert!(
            hold <= failed + 3,
            "{f} held at frame {hold}, the leader failed at {failed}"
        );
    }
    s.restart("plant:leader");
    assert!(
        s.run_until(4000, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}",
        s.states()
    );
    assert!(
        s.traces["leader"]
            .first_in(BrainState::Waiting, failed)
            .is_some(),
        "the leader did not start its path over"
    );
    let to = fly_window(&mut s);
    let rec = finish(&mut s, "leader", last);
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "the leader's plant restarted");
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
    let to = fly_window(&mut s);
    let rec = finish(&mut s, "leader", at.saturating_sub(1));
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "the mocap restarted");
}

/// The recorder dies: the clock stops waiting for it after its timeout and the swarm flies on;
/// the killed recorder's file reads back, frames contiguous from 0, up to its last complete
/// chunk (chunks close every second of wall time). Started again with the same arguments, the
/// recorder keeps that file and records into `recording-1.mcap`, which is complete at the end
/// and holds every vehicle's truth for every frame from the one it said it was ready at to its
/// last, in which the formation is back by the truth over the last 5 s.
#[test]
fn the_recorder_killed() {
    let mut s = FaultSwarm::start("kre", "section-4");
    s.run_to(KILL_AT, WALL);
    // Until the file holds the leader's statuses up to KILL_AT (a chunk closed), flying on.
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let flushed = Recording::open(&s.recording).ok().is_some_and(|r| {
            r.vehicles
                .get("leader")
                .and_then(|t| t.status.last())
                .is_some_and(|st| st.frame >= KILL_AT)
        });
        if flushed {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the recorder wrote no chunk reaching frame {KILL_AT} within 60 s (at frame {})",
            s.frame
        );
        s.idle(Duration::from_millis(100));
    }
    s.kill("recorder");
    let at = s.frame;
    s.run_to(at + 200, WALL);
    s.restart("recorder");
    s.fly_until_logged("recorder", "recording swarm", Duration::from_secs(60));
    let ready = s.frame;
    // It acknowledged a frame before its ready line: the clock waits for it again.
    s.fly_until_logged(
        "mocap",
        "observer \"recorder\" acknowledges frames again",
        Duration::from_secs(10),
    );
    for l in s.log("mocap").lines().filter(|l| l.contains("observer")) {
        eprintln!("{l} (the recorder ready at {ready})");
    }
    // Two windows after the new recorder is ready (its first frames may miss a topic it is
    // still subscribing to), and 5 frames on, so every brain has published the last frame.
    let to = ready + 2 * WINDOW;
    s.run_to(to + 5, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    assert!(
        s.crashed(&["recorder"]).is_empty(),
        "{:?}",
        s.crashed(&["recorder"])
    );
    assert_clean_stop(&mut s, &[]);
    let rec = Recording::open(&s.recording).expect("a killed recorder's file reads back");
    assert!(!rec.complete, "the killed recorder's file has a summary");
    let last = rec.vehicles["leader"]
        .status
        .last()
        .expect("nothing recorded")
        .frame;
    // The observer's newest frame may trail the clock by a few frames (measured up to 6).
    assert!(
        (KILL_AT..=at + 20).contains(&last),
        "the killed recorder's file ends at frame {last} (flushed {KILL_AT}, killed at {at})"
    );
    assert_recorded(&rec, &s, "leader", last);

    // The restarted recorder's file: every vehicle's truth from a frame after the kill and
    // before the recorder said it was ready (it subscribes topic by topic, measured 3 frames
    // apart), and for every frame from the one it said it was ready at to its last, once; the
    // vehicles' last frames at most 2 apart (the processes stop one after the other).
    let path = s.recording.with_file_name("recording-1.mcap");
    let rec1 = Recording::open(&path).expect("the restarted recorder's recording-1.mcap");
    assert!(rec1.complete, "{}: not complete", path.display());
    let mut spans = BTreeMap::new();
    for v in &s.scenario.vehicles {
        let got: Vec<u64> = rec1
            .vehicles
            .get(&v.name)
            .unwrap_or_else(|| panic!("{}: nothing of {}", path.display(), v.name))
            .truth
            .iter()
            .map(|t| t.frame)
            .collect();
        let (Some(&first), Some(&end)) = (got.first(), got.last()) else {
            panic!("{}: no truth of {}", path.display(), v.name);
        };
        let missing: Vec<u64> = (first..=end).filter(|k| !got.contains(k)).collect();
        eprintln!(
            "recording-1.mcap: {}'s truths {first}..={end} ({} of them), missing {missing:?} (killed at {at}, restarted at {}, ready at {ready}, stopped at {})",
            v.name,
            got.len(),
            at + 200,
            s.frame
        );
        // Every frame once from the frame the recorder said it was ready (subscribed to
        // everything) on; before it, a topic's first sample can come ahead of the publisher's
        // connection to the new subscriber (seen once in ten stress runs: f1's truth of frame
        // 2447, then nothing until 2468, the recorder ready at 2585).
        assert!(
            first <= ready,
            "{}: {}'s truths start at {first}, after the recorder was ready at {ready}",
            path.display(),
            v.name
        );
        let from_ready: Vec<u64> = got.iter().copied().filter(|k| *k >= ready).collect();
        assert!(
            from_ready.iter().copied().eq(ready..=end),
            "{}: {}'s truths are not every frame of {ready}..={end} once (missing {missing:?})",
            path.display(),
            v.name
        );
        assert!(
            first > at,
            "{}: {}'s truths start at frame {first}, before the kill at {at}",
            path.display(),
            v.name
        );
        spans.insert(v.name.clone(), (first, end));
    }
    let ends: Vec<u64> = spans.values().map(|s| s.1).collect();
    let spread =
        |x: &[u64]| x.iter().max().copied().unwrap_or(0) - x.iter().min().copied().unwrap_or(0);
    assert!(
        spans.values().all(|(first, _)| *first <= ready),
        "recording-1 misses frames after the recorder said it was ready (frame {ready}): {spans:?}"
    );
    assert!(
        spread(&ends) <= 2,
        "recording-1's vehicles end far apart: {spans:?}"
    );
    assert!(
        ends.iter().min().copied().unwrap_or(0) >= to,
        "recording-1 ends before the frame the test flew to: {spans:?}"
    );
    assert_truly_in_formation(
        &rec1,
        &s,
        to,
        &SECTION_4,
        "recorder restarted (recording-1)",
    );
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
    let to = fly_window(&mut s);
    let rec = finish(&mut s, "l1-0", last);
    assert_truly_in_formation(&rec, &s, to, &CASCADE_15, "l1-0's brain restarted");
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
            .filter(|p| ProcStat::of(*p).map(|s| s.ppid) == Some(ppid))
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
    let alive = |p: &u32| echelon_runtime::procfs::is_running(*p);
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

/// Feed it anything: a rogue process publishes on the leader's topics. Its poses (with a
/// non-finite number) are ignored and counted by the followers, which take poses from the mocap
/// emulator alone, and fly on in formation (by their word and by the truth over those 5 s).
/// Then the leader's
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
    while s.frame < start + WINDOW {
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
    assert!(
        s.crashed(&["brain:leader"]).is_empty(),
        "{:?}",
        s.crashed(&["brain:leader"])
    );
    assert_clean_stop(&mut s, &["brain:leader"]);
    let rec = Recording::open(&s.recording).expect("recording");
    assert!(rec.complete, "the recording is not complete");
    assert_truly_in_formation(&rec, &s, start + WINDOW, &SECTION_4, "under bad poses");
}

/// Twenty times, a random process of a flying swarm (a brain, a plant or the mocap emulator) is
/// killed with SIGKILL and started again; after each restart the formation is back (every brain
/// in formation, generator error < 5 cm) within 80 s of sim time; after the last round also by
/// the truth over the 5 s that follow. At the end nothing crashed,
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
    let mut rounds = Vec::new();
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
            "round {round}: not back in formation after {victim} (frame {}): {:?}",
            s.frame,
            s.traces
                .iter()
                .map(|(n, t)| (n.clone(), t.last()))
                .collect::<BTreeMap<_, _>>()
        );
        rounds.push((round, victim));
    }
    // Judged by the truth once, after the last round: a window flown after every round moved
    // the later kills to other points of the path, where a restarted leader plant left f1 and
    // f2 in `rejoin` for 4000 frames in 2 of 8 runs, chasing a leader that chased its path's
    // reference from the floor (fixed since: the leader starts its path over, test
    // `the_leader_plant_killed_and_restarted`); the kills stay where they always were.
    let to = fly_window(&mut s);
    assert!(s.crashed(&[]).is_empty(), "{:?}", s.crashed(&[]));
    assert_eq!(s.stale_nodes(), 0, "dead nodes left behind");
    assert_clean_stop(&mut s, &[]);
    let rec = Recording::open(&s.recording).expect("recording");
    assert!(rec.complete, "the recording is not complete");
    assert_eq!(rounds.len(), 20);
    let last = rounds.last().map(|(r, v)| format!("after round {r} ({v})"));
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, &last.unwrap_or_default());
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

/// The states `vehicle` reported after frame `from`; panics when there are none (an empty list
/// would pass any `all`).
fn states_after(s: &FaultSwarm, vehicle: &str, from: u64) -> Vec<BrainState> {
    let states: Vec<BrainState> = s.traces[vehicle]
        .statuses
        .iter()
        .filter(|(f, ..)| *f > from)
        .map(|(_, st, _)| *st)
        .collect();
    assert!(
        !states.is_empty(),
        "{vehicle} reported nothing after frame {from}"
    );
    states
}

/// `states` is some `Formation` then at least one `Leading`, and only that.
fn formation_then_leading(states: &[BrainState]) -> bool {
    let rest: Vec<&BrainState> = states
        .iter()
        .skip_while(|st| **st == BrainState::Formation)
        .collect();
    !rest.is_empty() && rest.iter().all(|st| **st == BrainState::Leading)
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
/// velocity). f2 holds within 3 frames, braking (its speed rises by at most 0.06 m/s and ends
/// at least 0.04 m/s below its entry speed), switches to f1 and is back in formation with it (generator error < 5 cm) within
/// 295 frames of the leader's last status (measured 255-264 with the C⁴ hold brake), at the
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
        formation_then_leading(&f1),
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
    assert_clean_stop(&mut s, &[]);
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
    // 20 frames) it brakes (bounds below). Braking to rest is the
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
    // The C⁴ brake starts with zero jerk, at the flying reference's acceleration: it may still
    // speed up a little, then brakes (measured over the ~22 frames: up 0.015-0.028 m/s, then
    // down by 0.087-0.124 m/s from entry; bounds 0.06 and 0.04).
    assert!(peak <= entry + 0.06, "f2 sped up in its hold: {peak} m/s");
    assert!(
        speed(hold_end) <= entry - 0.04,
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
        formation_then_leading(&l10),
        "l1-0 held or left the lead: {l10:?}"
    );
    eprintln!(
        "cascade hand-over: leader's last status {last}, l1-0 leading at +{}, l1-1 hold at +{}, all in formation at +{} frames",
        leading - last,
        hold - last,
        rejoined - last
    );
    let mut s = s;
    assert!(
        s.crashed(&["brain:leader", "plant:leader"]).is_empty(),
        "{:?}",
        s.crashed(&["brain:leader", "plant:leader"])
    );
    assert_clean_stop(&mut s, &["brain:leader", "plant:leader"]);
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

/// Frozen, not dead: how long a test stops a process (SIGSTOP) before it continues it (SIGCONT).
const FREEZE: Duration = Duration::from_secs(2);

/// Freezes process `name` for [`FREEZE`] of wall time and at least `frames` frames of the
/// lockstep clock, flying on meanwhile (for the frames) and then holding the clock (the test is
/// its observer) for what is left of the wall time, and continues it. Returns the frame at the
/// thaw.
fn freeze_for(s: &mut FaultSwarm, name: &str, frames: u64) -> u64 {
    let at = Instant::now();
    s.freeze(name);
    s.run_to(s.frame + frames, WALL);
    std::thread::sleep(FREEZE.saturating_sub(at.elapsed()));
    s.thaw(name);
    s.frame
}

/// The leader's brain frozen for 2 s (100 frames of lockstep sim time, its plant's failsafe
/// levels it and starts its descent): both followers hold within 3 frames of its last status
/// before the freeze. Continued, it finds itself far from its path and flies back onto it, the
/// followers rejoin, and all are in formation (by their word and by the truth) within 60 s.
#[test]
fn the_leader_brain_frozen_for_2_s() {
    let mut s = FaultSwarm::start("flb", "section-4");
    s.run_to(KILL_AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let before = s.traces["leader"].last().unwrap().0;
    let thawed = freeze_for(&mut s, "brain:leader", 100);
    let last = s.traces["leader"].last().unwrap().0;
    assert!(
        last <= before + 3,
        "the frozen leader published statuses up to frame {last} (frozen at {before}, thawed at {thawed})"
    );
    for f in ["f1", "f2"] {
        let hold = s.traces[f]
            .first_in(BrainState::Hold, last)
            .unwrap_or_else(|| panic!("{f} never held"));
        assert!(
            hold <= last + 3,
            "{f} held at frame {hold}, the leader's last status at {last}"
        );
    }
    assert!(
        s.run_until(3000, |s| s.all_in_formation(0.05)),
        "not back in formation after the thaw at frame {thawed}: {:?}",
        s.states()
    );
    let to = fly_window(&mut s);
    let rec = finish(&mut s, "leader", last);
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "the leader's brain continued");
}

/// A follower in the middle of a depth-3 cascade frozen for 2 s: its two followers hold within
/// 3 frames of its last status; continued, every level is back in formation within 60 s.
#[test]
fn a_mid_cascade_brain_frozen_for_2_s() {
    let mut s = FaultSwarm::start("fca", "cascade-15");
    s.run_to(2000, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let thawed = freeze_for(&mut s, "brain:l1-0", 100);
    let last = s.traces["l1-0"]
        .statuses
        .iter()
        .take_while(|(f, ..)| *f < 2000 + 100)
        .last()
        .unwrap()
        .0;
    for f in ["l2-0", "l2-1"] {
        let hold = s.traces[f]
            .first_in(BrainState::Hold, last)
            .unwrap_or_else(|| panic!("{f} never held"));
        assert!(
            hold <= last + 3,
            "{f} held at frame {hold}, its leader's last status at {last}"
        );
    }
    assert!(
        s.run_until(3000, |s| s.all_in_formation(0.05)),
        "not back in formation after the thaw at frame {thawed}: {:?}",
        s.states()
    );
    let to = fly_window(&mut s);
    let rec = finish(&mut s, "l1-0", last);
    assert_truly_in_formation(&rec, &s, to, &CASCADE_15, "l1-0's brain continued");
}

/// A follower's plant frozen for 2 s in lockstep: the clock waits for it for the barrier
/// timeout (2 s here), then goes on without it; its brain fails (no own pose) and the others
/// fly on. Continued, the plant rejoins the clock at its newest frame, and all are in
/// formation within 40 s.
#[test]
fn a_plant_frozen_for_2_s() {
    let mut s = FaultSwarm::start("fpl", "section-4");
    s.run_to(KILL_AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let last = s.traces["f2"].last().unwrap().0;
    let at = Instant::now();
    s.freeze("plant:f2");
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
    while at.elapsed() < FREEZE {
        s.idle(Duration::from_millis(20));
    }
    s.thaw("plant:f2");
    assert!(
        s.run_until(2000, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}",
        s.states()
    );
    let to = fly_window(&mut s);
    let rec = finish(&mut s, "f2", last);
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "f2's plant continued");
}

/// The mocap emulator frozen for 2 s in real time: no frames, so no poses and no commands; every
/// plant's failsafe takes over (its truth says so) 0.5 s after the last command it took. Continued, the
/// frames resume, the brains command again, every plant leaves its failsafe and the formation
/// is back (by the brains' word and by the truth) within 40 s.
#[test]
fn the_mocap_frozen_for_2_s_in_real_time() {
    use echelon_messages::Truth;
    let mut s = FaultSwarm::start_real_time("fmr", "section-4");
    s.run_to(KILL_AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let at = s.frame;
    let last = s.traces["leader"].last().unwrap().0;
    s.freeze("mocap");
    s.idle(FREEZE);
    assert!(
        s.frame <= at + 2,
        "the clock went on while the mocap was frozen: {at} -> {}",
        s.frame
    );
    s.thaw("mocap");
    s.run_to(at + 50, WALL);
    assert!(
        s.run_until(2000, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}",
        s.states()
    );
    fly_window(&mut s);
    // Real time on a shared machine may miss a frame now and then: no frame-by-frame check of
    // the recording here (the lockstep tests make it), only what the freeze did.
    assert!(s.crashed(&[]).is_empty(), "{:?}", s.crashed(&[]));
    assert_clean_stop(&mut s, &[]);
    let rec = Recording::open(&s.recording).expect("recording");
    assert!(rec.complete, "the recording is not complete");
    // The last frame before the freeze: the clock's one gap of more than a second of wall time.
    let gaps: Vec<&[echelon_messages::Tick]> = rec
        .clock
        .windows(2)
        .filter(|w| w[1].stamp_wall_ns.saturating_sub(w[0].stamp_wall_ns) > 1_000_000_000)
        .collect();
    assert_eq!(gaps.len(), 1, "the clock's gaps of more than 1 s: {gaps:?}");
    let last_frame = gaps[0][0];
    for v in &s.scenario.vehicles {
        let truths = &rec.vehicles[&v.name].truth;
        let i = truths
            .iter()
            .position(|t| t.has(Truth::FAILSAFE))
            .unwrap_or_else(|| panic!("{}: no truth in failsafe", v.name));
        assert!(i > 0, "{}: in failsafe from its first truth", v.name);
        let (before, first) = (&truths[i - 1], &truths[i]);
        // The timeout runs from the last command the plant took (at the instant it was
        // published: a brain that got to run late commands late), not from the frame.
        let last_cmd = rec.vehicles[&v.name]
            .cmd
            .iter()
            .rfind(|c| c.frame <= last_frame.frame)
            .unwrap_or_else(|| panic!("{}: no command before the freeze", v.name));
        // On the plant's schedule the command came `delay` after its frame, plus how late
        // that frame's tick was against the schedule: 0 to 5 ms (`plant::SCHEDULE_JUMP_NS`: a
        // tick later than that moves the schedule to it).
        let tick = rec
            .clock
            .iter()
            .find(|t| t.frame == last_cmd.frame)
            .expect("the command's frame was recorded");
        let delay_s = last_cmd.stamp_wall_ns.saturating_sub(tick.stamp_wall_ns) as f64 * 1e-9;
        let jump_s = echelon_runtime::plant::SCHEDULE_JUMP_NS as f64 * 1e-9;
        let (cmd_lo_s, cmd_hi_s) = (tick.time_s + delay_s, tick.time_s + delay_s + jump_s);
        let failsafe_count = truths.iter().filter(|t| t.has(Truth::FAILSAFE)).count();
        eprintln!(
            "{}: failsafe from {:.3} s ({failsafe_count} truths; the truth before at {:.3} s), the last command {delay_s:.3} s after its frame {} ({:.3} s), the last frame before the freeze at {:.3} s",
            v.name, first.time_s, before.time_s, last_cmd.frame, tick.time_s, last_frame.time_s
        );
        // README: the failsafe takes over 0.50 s after the last command (the command
        // timeout, checked at each of the plant's integration steps, 2 ms at 500 Hz). The
        // truths sample it: it began after the last truth without it and by the first with
        // it, which are a frame apart unless the plant was kept from running (then several).
        // Bound: that interval, against the command's instant, holds 0.5 s (± 5 ms of
        // rounding) and spans at most 0.2 s.
        let (lo, hi) = (before.time_s - cmd_hi_s, first.time_s - cmd_lo_s);
        assert!(
            first.frame >= last && lo < 0.505 && hi > 0.495 && hi - lo <= 0.21,
            "{}: failsafe between {lo:.3} s and {hi:.3} s after the last command (frame {}, {delay_s:.3} s after it), the truths {} and {}",
            v.name,
            last_cmd.frame,
            before.frame,
            first.frame
        );
        let end = truths.last().expect("truths");
        assert!(
            !end.has(Truth::FAILSAFE) && !end.has(Truth::ON_GROUND) && end.time_s > first.time_s,
            "{}: not flying on commands at the end: flags {:#x}",
            v.name,
            end.flags
        );
    }
}
