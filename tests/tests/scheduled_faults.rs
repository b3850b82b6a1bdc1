//! Fault injection as users use it: a scenario's `[[faults]]` flown by `echelon run` (in
//! lockstep, exactly at their frames, with identical summaries run after run, and recovery
//! metrics that the recording gives again and that agree with what it holds), and
//! `echelon inject` into a hand-started swarm and through a launcher.

use echelon_bus::{Role, claim_holder};
use echelon_core::faults::{ActionKind, FaultTarget, Phase};
use echelon_messages::BrainState;
use echelon_recorder::Recording;
use echelon_tests::faults::FaultSwarm;
use echelon_tests::{assert_matches_reference, bin_dir, echelon_start};
use std::process::{Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

/// The brain state of `vehicle` in each recorded status frame.
fn states(rec: &Recording, vehicle: &str) -> Vec<(u64, BrainState)> {
    rec.vehicles[vehicle]
        .status
        .iter()
        .filter_map(|s| Some((s.frame, s.brain_state().ok()?)))
        .collect()
}

/// The first frame at or after `from` in which `vehicle`'s brain was in `state`.
fn first_in(rec: &Recording, vehicle: &str, state: BrainState, from: u64) -> Option<u64> {
    states(rec, vehicle)
        .into_iter()
        .find(|(f, s)| *f >= from && *s == state)
        .map(|(f, _)| f)
}

/// The built-in `section-4-faults` (a brain killed 5 s after formation and restarted 2 s later,
/// the leader untracked at 55 s for 0.5 s, f2's plant frozen at 70 s for 0.5 s, a flood of f2's
/// commands at 80 s for 2 s), flown twice at once in lockstep: both summaries are identical byte
/// for byte, recovery metrics included; every fault acted at ⌈t f⌉ (the trigger's fault 250
/// frames after the first frame both followers were in formation, by the recording); the
/// recording holds every fault event, and `echelon report` gives the run's faults section from
/// it alone; the metrics agree with the recorded states (the first hold or failure after each
/// fault); the flood was ignored and counted by f2's plant.
#[test]
fn a_fault_schedule_acts_at_its_frames_and_two_lockstep_runs_agree() {
    let keep = echelon_tests::TempDir::new("sfrec");
    let run_dir = keep.path().join("run");
    let a = echelon_start(
        "sfa",
        &[
            "section-4-faults",
            "--clock",
            "lockstep",
            "--run-dir",
            run_dir.to_str().expect("utf-8 path"),
        ],
    );
    let b = echelon_start("sfb", &["section-4-faults", "--clock", "lockstep"]);
    let (ra, rb) = (a.finish(), b.finish());
    assert_eq!(
        ra.summary_json, rb.summary_json,
        "two lockstep runs of one fault schedule differ"
    );
    // And the committed reference: every number of the README's faults table.
    assert_matches_reference(&ra, "section-4-faults-seed-1-90s.json");
    let faults = &ra.summary.faults;
    assert_eq!(faults.len(), 4, "{faults:#?}");
    let rec = Recording::open(&run_dir.join("recording.mcap")).expect("recording");
    assert!(rec.complete);

    // Fault 0: 5 s (250 frames) after the first frame in which both followers were in
    // formation, as recorded.
    let formed = (0..)
        .find(|k| {
            ["f1", "f2"].iter().all(|v| {
                states(&rec, v)
                    .iter()
                    .any(|(f, s)| f == k && *s == BrainState::Formation)
            })
        })
        .expect("the followers formed");
    assert!(formed < 2000, "formed at {formed}");
    let expected = [
        (formed + 250, Some(formed + 350)), // kill, restarted 2 s later
        (2750, Some(2775)),                 // untracked at 55 s for 0.5 s
        (3500, Some(3525)),                 // freeze at 70 s for 0.5 s
        (4000, Some(4100)),                 // flood at 80 s for 2 s
    ];
    for (f, (applied, ended)) in faults.iter().zip(expected) {
        assert_eq!((f.applied_frame, f.ended_frame), (applied, ended), "{f:#?}");
    }
    // The events in the recording say the same.
    let occ = rec.fault_occurrences();
    let applied: Vec<(u64, ActionKind, FaultTarget)> = occ
        .iter()
        .filter(|o| o.phase == Phase::Applied)
        .map(|o| (o.frame, o.action, o.target.clone()))
        .collect();
    assert_eq!(
        applied,
        vec![
            (
                formed + 250,
                ActionKind::Kill,
                FaultTarget::Brain("f1".into())
            ),
            (
                2750,
                ActionKind::Untracked,
                FaultTarget::Vehicle("leader".into())
            ),
            (3500, ActionKind::Freeze, FaultTarget::Plant("f2".into())),
            (4000, ActionKind::Flood, FaultTarget::Vehicle("f2".into())),
        ]
    );
    assert!(
        occ.iter()
            .any(|o| o.phase == Phase::Restarted && o.frame == formed + 350)
    );

    // The report, from the recording alone, gives the run's faults section.
    let report = echelon_recorder::report(&rec).expect("report");
    assert_eq!(report.summary.faults, ra.summary.faults);

    // The metrics agree with the recorded states. Untracked leader: both followers hold, the
    // leader's brain fails (own pose lost for formation.own_lost_frames = 10 frames).
    let untracked = &faults[1];
    for v in ["f1", "f2"] {
        let hold = first_in(&rec, v, BrainState::Hold, 2750).expect("held");
        let r = untracked
            .reactions
            .iter()
            .find(|r| r.vehicle == v)
            .expect("reaction");
        assert_eq!(
            (r.state.as_deref(), r.frames_after_fault),
            (Some("hold"), Some(hold - 2750)),
            "{v}: {r:?}"
        );
        assert!(hold - 2750 <= 3, "{v} held {} frames after", hold - 2750);
    }
    let failed = first_in(&rec, "leader", BrainState::Failed, 2750).expect("leader failed");
    assert_eq!(
        failed - 2750,
        9,
        "leader failed {} frames after",
        failed - 2750
    );
    // Frozen plant: its own brain loses its pose and fails after 10 frames.
    let frozen = first_in(&rec, "f2", BrainState::Failed, 3500).expect("f2 failed");
    let r = &faults[2].reactions[0];
    assert_eq!(
        (r.vehicle.as_str(), r.frames_after_fault),
        ("f2", Some(frozen - 3500))
    );
    // Every fault but the kill of f1 (which landed its airframe) is back within the bound.
    for f in &faults[1..] {
        let back = f.frames_to_formation.expect("back in formation");
        assert!(back < 1000, "{}: back after {back} frames", f.fault);
        assert!(f.landed.is_empty(), "{}: {:?} landed", f.fault, f.landed);
    }
    assert_eq!(faults[0].landed, vec!["f1".to_string()]);
    assert!(faults[0].frames_to_formation.is_some(), "{:#?}", faults[0]);
    // The flood touched nothing: no reaction, nobody closer than before it.
    assert!(faults[3].reactions.iter().all(|r| r.state.is_none()));
    let plant_log =
        std::fs::read_to_string(run_dir.join("logs/plant-f2.log")).expect("f2's plant log");
    let ignored: u64 = plant_log
        .lines()
        .find_map(|l| l.split("ignored ").nth(1)?.split(' ').next()?.parse().ok())
        .expect("f2's plant counted the ignored commands");
    assert!(ignored >= 100, "{plant_log}");
}

/// Runs `echelon inject --swarm SWARM ARGS...` to completion.
fn inject(swarm: &str, args: &[&str]) -> Output {
    Command::new(bin_dir().join("echelon"))
        .args(["inject", "--swarm", swarm])
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("echelon inject")
}

/// Runs `echelon inject --swarm <the swarm> ARGS...` while the test flies the lockstep clock (by
/// hand, the test is an observer and inject waits for the clock to move), as process
/// `inject-<label>`; its exit status and output.
fn inject_flying(s: &mut FaultSwarm, label: &str, args: &[&str]) -> (ExitStatus, String) {
    let swarm = s.swarm.name.clone();
    let mut all = vec!["inject", "--swarm", swarm.as_str()];
    all.extend_from_slice(args);
    let i = s
        .swarm
        .start_exactly(&format!("inject-{label}"), "echelon", &all);
    let st = s
        .fly_until_exit(i, Duration::from_secs(60))
        .expect("inject ended");
    (st, s.swarm.log(i))
}

/// A process started by `echelon inject` (not by the test): SIGKILLed when dropped, so that a
/// failing test leaves nothing running.
struct Adopted(u32);

impl Drop for Adopted {
    fn drop(&mut self) {
        // SAFETY: kill(2) on the pid of the process this test had inject start.
        unsafe {
            libc::kill(self.0 as i32, libc::SIGKILL);
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        while std::path::Path::new(&format!("/proc/{}", self.0)).exists()
            && Instant::now() < deadline
        {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// `echelon inject` into a swarm started by hand (lockstep, the test an observer of the clock):
/// targets that are not there and actions that do not fit them are refused (exit 2) saying
/// what is wrong; a kill of f1's brain with a restart: the claim is taken by a new process with
/// the same command line, which flies the formation again; the leader untracked for 0.5 s by
/// the mocap emulator: f2 holds; the recording holds each fault's events, without an index.
#[test]
fn inject_into_a_hand_started_swarm() {
    let mut s = FaultSwarm::start("inj", "section-4");
    let swarm = s.swarm.name.clone();
    s.run_to(900, Duration::from_secs(120));
    assert!(s.all_in_formation(0.05), "{:?}", s.seen());
    for (args, says) in [
        (&["f9/brain", "kill"][..], "no running vehicle f9's brain"),
        (&["f1", "kill"][..], "needs a process"),
        (&["f1/brain", "explode"][..], "unknown action"),
        (&["f1/brain", "freeze"][..], "needs --for-s"),
        (
            &[
                "f1/brain",
                "freeze",
                "--for-s",
                "1",
                "--restart-after-s",
                "1",
            ][..],
            "kills nothing",
        ),
        (
            &["f7", "untracked", "--for-s", "1"][..],
            "no vehicle \"f7\"",
        ),
    ] {
        let out = inject(&swarm, args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err:?} should say {says:?}");
    }
    // Kill f1's brain; inject starts it again after 1 s (the test flies the clock meanwhile).
    let old = s.pid("brain:f1");
    let (st, said) = inject_flying(
        &mut s,
        "kill",
        &["f1/brain", "kill", "--restart-after-s", "1"],
    );
    // The process inject started is ours to stop, whatever the checks below find.
    let started = said
        .split_once("started again as pid ")
        .and_then(|(_, rest)| rest.split(' ').next()?.parse::<u32>().ok());
    let _adopted = started.map(Adopted);
    assert!(st.success(), "{said}");
    // inject returns once the new brain holds the claim under its own pid.
    let holder = claim_holder(&swarm, &Role::Brain("f1".into()))
        .expect("claim")
        .and_then(|h| h.pid)
        .expect("f1's brain runs again");
    assert_eq!(Some(holder), started, "{said}");
    assert_ne!(holder, old, "the same brain still holds the claim");
    assert!(said.contains(&format!("pid {holder}")), "{said}");
    let cmdline = std::fs::read(format!("/proc/{holder}/cmdline")).expect("cmdline");
    assert!(
        String::from_utf8_lossy(&cmdline).contains("follower-proc"),
        "restarted as {cmdline:?}"
    );
    // The restarted brain reports again (its start-up is wall time) and flies the formation.
    let joined = s.fly_until_within(echelon_tests::JOIN_WITHIN, |s| {
        s.traces["f1"]
            .last()
            .is_some_and(|(f, ..)| f + 5 >= s.frame)
    });
    assert!(
        joined.is_some(),
        "the restarted brain reports nothing within {:?}: {}\n{}",
        echelon_tests::JOIN_WITHIN,
        s.seen(),
        echelon_tests::where_is(holder)
    );
    assert!(
        s.run_until(3000, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}\nthe restarted brain: {}",
        s.seen(),
        echelon_tests::where_is(holder)
    );
    // A live motion-capture fault through the mocap emulator.
    // 0.5 s: the clock may run up to the observer lag (8 frames) past the test's last
    // acknowledgement while inject starts, and a late event acts for the rest of its span only.
    // inject stays until the clock has moved past the fault's first frame (so that the mocap
    // has taken the event): the test flies the clock meanwhile.
    let (st, said) = inject_flying(
        &mut s,
        "untracked",
        &["leader", "untracked", "--for-s", "0.5"],
    );
    assert!(st.success(), "{said}");
    assert!(said.contains("applies untracked to leader"), "{said}");
    assert!(
        s.run_until(500, |s| {
            s.traces["f2"]
                .statuses
                .iter()
                .rev()
                .take(400)
                .any(|(_, st, _)| *st == BrainState::Hold)
        }),
        "f2 never held while its leader was untracked: {}; inject said {said:?}; the mocap's log:\n{}",
        s.seen(),
        s.log("mocap")
    );
    // Tracked again, the swarm flies the formation again.
    assert!(
        s.run_until(1500, |s| s.all_in_formation(0.05)),
        "not back in formation after the untracked span: {:?}",
        s.seen()
    );
    // Stop: the restarted brain is ours to stop (by its pid).
    // SAFETY: kill(2) on the pid of the brain this test had inject start.
    unsafe {
        libc::kill(holder as i32, libc::SIGTERM);
    }
    s.stop();
    let rec = Recording::open(&s.recording).expect("recording");
    let occ = rec.fault_occurrences();
    let phases: Vec<(Phase, ActionKind)> = occ.iter().map(|o| (o.phase, o.action)).collect();
    assert!(
        phases.contains(&(Phase::Applied, ActionKind::Kill)),
        "{phases:?}"
    );
    assert!(
        phases.contains(&(Phase::Restarted, ActionKind::Kill)),
        "{phases:?}"
    );
    assert!(
        phases.contains(&(Phase::Applied, ActionKind::Untracked)),
        "{phases:?}"
    );
    assert!(
        occ.iter().all(|o| o.index.is_none()),
        "live faults have no index"
    );
}

/// `echelon inject` into a launched swarm goes through its launcher: the launcher applies it
/// at its next frame (its supervisor does not restart the frozen plant on its own), says so on
/// the fault topic (inject prints it), and the run's summary gets the live fault's metrics.
#[test]
fn inject_through_the_launcher() {
    let launch = echelon_start(
        "injl",
        &["section-4", "--clock", "lockstep", "--duration-s", "400"],
    );
    let swarm = launch.swarm.clone();
    // Once f2's plant flies (before, inject refuses: nothing holds its claim yet).
    let deadline = Instant::now() + Duration::from_secs(120);
    while claim_holder(&swarm, &Role::Plant("f2".into()))
        .ok()
        .flatten()
        .is_none()
    {
        assert!(Instant::now() < deadline, "f2's plant never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = inject(&swarm, &["f2/plant", "freeze", "--for-s", "0.5"]);
    let said = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(said.contains("the launcher"), "{said}");
    let run = launch.finish();
    let f = &run.summary.faults;
    assert_eq!(f.len(), 1, "{f:#?}");
    assert_eq!(
        (f[0].index, f[0].action.as_str(), f[0].target.as_str()),
        (None, "freeze", "f2/plant")
    );
    assert_eq!(f[0].ended_frame, Some(f[0].applied_frame + 25));
}
