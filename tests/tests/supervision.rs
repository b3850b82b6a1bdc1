//! The launcher's supervisor, as a user meets it: `echelon run` in lockstep, one of its children
//! killed with SIGKILL (found from the launcher's pid through
//! `/proc/<pid>/task/<pid>/children` and its command line; only that pid is killed), and what the
//! launcher does about it under the scenario's `[supervision]` policy: restarts it after its
//! back-off so the formation is back and the run exits 0; does not, and exits 4 naming it, its
//! last exit status and its log; stops a run that can no longer progress (its mocap gone for
//! good, every brain gone, no new frame for `stall_timeout_s`) with exit 4 within a bounded
//! time; and takes a process frozen with SIGSTOP for a few seconds as frozen, not dead.

use echelon_bus::{Bus, Subscriber, TopicKind};
use echelon_core::scenario::Scenario;
use echelon_core::summary::RunSummary;
use echelon_messages::{BrainState, Status};
use echelon_recorder::Recording;
use echelon_tests::faults::true_formation_error;
use echelon_tests::{Swarm, write_scenario};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// One launcher at a time: each flies 7 or 8 processes, and on 2 cores several at once starve
/// each other.
const SERIAL: &str = "supervision";

/// How long a launcher may take to do what a test waits for, or to fly a run to its end (a
/// loaded machine is slow: 240 s of section-4 in lockstep took 49 s of wall time once, against
/// 3 s on an idle machine).
const WALL: Duration = Duration::from_secs(300);

/// The processes' `--barrier-timeout-ms`, as `echelon_run` sets it: a loaded machine does not
/// drop a live plant from the barrier.
const BARRIER_TIMEOUT_MS: &str = "20000";

/// `echelon run` of a scenario in lockstep, the test watching f1's status.
struct Launched {
    /// f1's status, as the test sees it (not an observer of the clock: it may miss some).
    f1: Subscriber<Status>,
    /// The test's own node; dropped before the swarm, so its namespace can be removed.
    _bus: Bus,
    /// The newest status of f1 seen.
    last_f1: Option<Status>,
    /// The launcher (process 0 of `swarm`); dropped last, reaping it and its children.
    swarm: Swarm,
    run_dir: PathBuf,
    summary: PathBuf,
    _serial: echelon_tests::lock::TestLock,
}

impl Launched {
    /// Starts `echelon run` of section-4 edited by `edit`, for `duration_s` of sim time in
    /// lockstep (recorded when `record`).
    fn start(tag: &str, duration_s: &str, record: bool, edit: impl FnOnce(&mut Scenario)) -> Self {
        let serial = echelon_tests::lock::exclusive(SERIAL);
        let mut s = Scenario::parse_builtin("section-4").expect("built-in");
        edit(&mut s);
        s.clone().validated().expect("the test's scenario is valid");
        let mut swarm = Swarm::new(tag);
        let file = write_scenario(swarm.dir.path(), "scenario", &s.to_toml());
        let run_dir = swarm.dir.path().join("run");
        let summary = swarm.dir.path().join("summary.json");
        let name = swarm.name.clone();
        let (rd, sm) = (run_dir.display().to_string(), summary.display().to_string());
        let mut args = vec![
            "run",
            &file,
            "--clock",
            "lockstep",
            "--duration-s",
            duration_s,
            "--quiet",
            "--swarm",
            &name,
            "--run-dir",
            &rd,
            "--summary",
            &sm,
            "--barrier-timeout-ms",
            BARRIER_TIMEOUT_MS,
        ];
        if !record {
            args.push("--no-record");
        }
        let i = swarm.start_exactly("echelon", "echelon", &args);
        assert_eq!(i, 0);
        let bus = Bus::open(&swarm.name, "supervision-test").expect("bus");
        let f1 = bus
            .subscriber::<Status>("f1", TopicKind::Status)
            .expect("f1's status");
        Self {
            f1,
            _bus: bus,
            last_f1: None,
            swarm,
            run_dir,
            summary,
            _serial: serial,
        }
    }

    fn pid(&self) -> u32 {
        self.swarm.pid(0)
    }

    fn log(&self) -> String {
        self.swarm.log(0)
    }

    fn running(&mut self) -> bool {
        self.swarm.wait(0, Duration::ZERO).is_none()
    }

    /// Drains f1's statuses until `pred` holds of the newest; panics if the launcher exits
    /// first or after [`WALL`].
    fn fly_until(&mut self, what: &str, pred: impl Fn(&Status) -> bool) -> Status {
        let deadline = Instant::now() + WALL;
        loop {
            let mut newest = None;
            self.f1.drain(|s| newest = Some(s));
            if newest.is_some() {
                self.last_f1 = newest;
            }
            if let Some(s) = self.last_f1
                && pred(&s)
            {
                return s;
            }
            assert!(
                self.running(),
                "the launcher exited before {what}:\n{}",
                self.log()
            );
            assert!(
                Instant::now() < deadline,
                "not {what} within {WALL:?}:\n{}",
                self.log()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The pid of the launcher's child running `bin` (for `--vehicle vehicle`), once it has one
    /// that is not in `not`; panics if the launcher exits first or after [`WALL`].
    fn child(&mut self, bin: &str, vehicle: Option<&str>, not: &[u32]) -> u32 {
        let deadline = Instant::now() + WALL;
        loop {
            if let Some(pid) = children(self.pid())
                .into_iter()
                .find(|p| !not.contains(p) && runs(*p, bin, vehicle))
            {
                return pid;
            }
            assert!(
                self.running(),
                "the launcher exited before it ran {bin} {vehicle:?} (not {not:?}):\n{}",
                self.log()
            );
            assert!(
                Instant::now() < deadline,
                "no {bin} {vehicle:?} (not {not:?}) within {WALL:?}:\n{}",
                self.log()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Waits for the launcher to exit (`within`, else panics) and returns its exit code and
    /// output, and f1's last status.
    fn finish(&mut self, within: Duration) -> (Option<i32>, String) {
        let asked = Instant::now();
        let st = self.swarm.wait(0, within).unwrap_or_else(|| {
            panic!(
                "the launcher still runs {within:?} later:\n{}",
                self.swarm.log(0)
            )
        });
        eprintln!(
            "the launcher exited ({st}) {:?} after the test's last step",
            asked.elapsed()
        );
        self.f1.drain(|s| self.last_f1 = Some(s));
        let log = self.log();
        // Nothing of the swarm outlives its launcher.
        let left: Vec<u32> = processes_of(&self.swarm.name);
        assert!(
            left.is_empty(),
            "processes of the swarm outlived the launcher: {left:?}"
        );
        (st.code(), log)
    }

    fn summary(&self) -> RunSummary {
        let text = std::fs::read_to_string(&self.summary).expect("the launcher wrote a summary");
        serde_json::from_str(&text).expect("summary JSON")
    }
}

/// The pids of the children of process `pid` (its main thread's: the launcher spawns from it).
fn children(pid: u32) -> Vec<u32> {
    std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|p| p.parse().ok())
        .collect()
}

/// The command line of process `pid` (empty once it exited or before it was read).
fn argv(pid: u32) -> Vec<String> {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .unwrap_or_default()
        .split(|b| *b == 0)
        .filter(|a| !a.is_empty())
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect()
}

/// Whether process `pid` runs binary `bin` (after its exec, not the launcher's fork before it)
/// with `--vehicle vehicle` when given.
fn runs(pid: u32, bin: &str, vehicle: Option<&str>) -> bool {
    let a = argv(pid);
    let is_bin = a.first().is_some_and(|b| b.rsplit('/').next() == Some(bin));
    let is_vehicle = vehicle.is_none_or(|v| a.windows(2).any(|w| w[0] == "--vehicle" && w[1] == v));
    is_bin && is_vehicle
}

/// Every live process whose command line names swarm `swarm`.
fn processes_of(swarm: &str) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()))
        .filter(|p| {
            argv(*p)
                .windows(2)
                .any(|w| w[0] == "--swarm" && w[1] == swarm)
        })
        .collect()
}

/// Sends `sig` to `pid`, a child of the test's launcher found by [`Launched::child`].
fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on one process the test's own launcher started, found by its parent and
    // command line just before.
    let r = unsafe { libc::kill(pid as i32, sig) };
    assert_eq!(
        r,
        0,
        "kill({pid}, {sig}): {}",
        std::io::Error::last_os_error()
    );
}

fn in_formation(s: &Status) -> bool {
    BrainState::try_from(s.state) == Ok(BrainState::Formation) && s.formation_error_m < 0.05
}

/// A follower's brain killed in formation is restarted after the default back-off (0.5 s)
/// with the same arguments; it rejoins the flying formation, and the run exits 0 with all three
/// in formation at its end: by f1's word (generator error under 5 cm), by the summary's final
/// states, and by the truth over the last 5 s of the recording (the bounds of
/// `tests/tests/faults.rs` for section-4: 0.60 m RMS with ψ_r, 1.20 m with ψ_L).
#[test]
fn a_killed_follower_brain_is_restarted_and_the_formation_is_back() {
    let mut run = Launched::start("supok", "240", true, |_| {});
    let before = run.fly_until("f1 in formation past frame 1500", |s| {
        s.frame >= 1500 && in_formation(s)
    });
    let old = run.child("follower-proc", Some("f1"), &[]);
    signal(old, libc::SIGKILL);
    let new = run.child("follower-proc", Some("f1"), &[old]);
    run.fly_until("f1 back in formation after its restart", |s| {
        s.frame > before.frame + 100 && in_formation(s)
    });
    let (code, log) = run.finish(WALL);
    assert_eq!(code, Some(0), "{log}");
    assert!(
        log.contains(
            "echelon: follower-proc:f1 exited (signal: 9 (SIGKILL)); restarting it in 0.5 s (restart 1 of 3)"
        ),
        "{log}"
    );
    assert!(
        log.contains(&format!(
            "echelon: follower-proc:f1 restarted (pid {new}, restart 1 of 3)"
        )),
        "{log}"
    );
    assert!(
        log.contains(
            "processes that stopped during the run: follower-proc:f1 (last: signal: 9 (SIGKILL); restarted 1 time)"
        ),
        "{log}"
    );
    let last = run.last_f1.expect("f1's statuses");
    assert!(in_formation(&last), "f1's last status: {last:?}");
    let summary = run.summary();
    assert_eq!(summary.vehicles.len(), 3);
    for v in &summary.vehicles {
        assert_eq!(v.final_state, "formation", "{}: {summary:?}", v.name);
    }
    let rec = Recording::open(&run.run_dir.join("recording.mcap")).expect("recording");
    assert!(
        rec.complete,
        "the recording is not complete: {:?}\n{log}",
        rec.stopped_at
    );
    let end = |v: &str| rec.vehicles[v].truth.last().expect("truths").frame;
    let to = ["leader", "f1", "f2"]
        .map(end)
        .into_iter()
        .min()
        .unwrap_or(0);
    let to = to.min(rec.vehicles["f1"].reference.last().expect("refs").frame) - 2;
    let scenario = Scenario::parse_builtin("section-4").expect("built-in");
    for f in ["f1", "f2"] {
        let e = true_formation_error(&rec, &scenario, f, to, 250);
        eprintln!(
            "{f}: true formation error over frames {}..={to}: {:.4} m RMS with ψ_r, {:.4} m with ψ_L",
            to - 249,
            e.rms_m,
            e.leader_heading_rms_m
        );
        assert!(
            e.rms_m < 0.60 && e.leader_heading_rms_m < 1.20,
            "{f} not in formation by the truth at the end: {e:?}"
        );
    }
}

/// Every other kind restarted under the default policy, one after the other in one recorded
/// run: the recorder (the restart records into `recording-1.mcap`, complete at the end), the
/// mocap emulator (it continues the plants' frame numbering), f2's plant (it restarts on the
/// floor; its brain holds and rejoins). The run exits 0, each restart printed, and all three
/// vehicles end in formation.
#[test]
fn the_recorder_the_mocap_and_a_plant_are_restarted_and_rejoin() {
    let mut run = Launched::start("supall", "240", true, |_| {});
    let mut at = run
        .fly_until("f1 in formation past frame 1500", |s| {
            s.frame >= 1500 && in_formation(s)
        })
        .frame;
    for (bin, vehicle, name) in [
        ("echelon-recorder", None, "echelon-recorder"),
        ("mocap-emulator", None, "mocap-emulator"),
        ("plant-proc", Some("f2"), "plant-proc:f2"),
    ] {
        let old = run.child(bin, vehicle, &[]);
        signal(old, libc::SIGKILL);
        let new = run.child(bin, vehicle, &[old]);
        at = run
            .fly_until(
                &format!("the swarm flying on after {name}'s restart"),
                |s| s.frame > at + 100,
            )
            .frame;
        eprintln!("{name}: pid {old} killed, pid {new} restarted, flying at frame {at}");
    }
    let (code, log) = run.finish(WALL);
    assert_eq!(code, Some(0), "{log}");
    for name in ["echelon-recorder", "mocap-emulator", "plant-proc:f2"] {
        assert!(
            log.contains(&format!(
                "echelon: {name} exited (signal: 9 (SIGKILL)); restarting it in 0.5 s (restart 1 of 3)"
            )) && log.contains(&format!("echelon: {name} restarted (pid ")),
            "{name}: {log}"
        );
    }
    let summary = run.summary();
    assert!(summary.frames >= 11999, "{} frames", summary.frames);
    for v in &summary.vehicles {
        assert_eq!(v.final_state, "formation", "{}: {summary:?}", v.name);
    }
    let first = Recording::open(&run.run_dir.join("recording.mcap")).expect("recording.mcap");
    assert!(!first.complete, "the killed recorder's file has a summary");
    let second = Recording::open(&run.run_dir.join("recording-1.mcap")).expect("recording-1.mcap");
    assert!(
        second.complete,
        "the restarted recorder's file is not complete"
    );
    let truths = &second.vehicles["f2"].truth;
    let (first_frame, last_frame) = (
        truths.first().expect("f2's truths").frame,
        truths.last().expect("f2's truths").frame,
    );
    assert!(
        first_frame < 3000 && last_frame >= 11990,
        "recording-1.mcap holds f2's truth from frame {first_frame} to {last_frame}"
    );
}

/// With `supervision = { restart = "never" }` for vehicle f1, its killed brain is not
/// restarted: the rest fly on to the end of the run (every frame summarised), and the launcher
/// exits 4, its last lines naming the process, its last exit status and its log.
#[test]
fn restart_never_for_a_vehicle_leaves_its_brain_dead_and_exits_4_naming_it() {
    let mut run = Launched::start("supnev", "60", false, |s| {
        s.vehicles[1].supervision = Some(echelon_core::supervision::PolicyOverride {
            restart: Some(echelon_core::supervision::Restart::Never),
            ..Default::default()
        });
    });
    run.fly_until("f1 in formation past frame 1500", |s| {
        s.frame >= 1500 && in_formation(s)
    });
    let pid = run.child("follower-proc", Some("f1"), &[]);
    signal(pid, libc::SIGKILL);
    let (code, log) = run.finish(WALL);
    assert_eq!(code, Some(4), "{log}");
    let log_file = run.run_dir.join("logs").join("follower-proc-f1.log");
    let tail: Vec<&str> = log.lines().rev().take(2).collect();
    assert_eq!(
        tail,
        [
            format!(
                "  follower-proc:f1 failed for good (signal: 9 (SIGKILL)): its policy is restart = \"never\"; log: {}",
                log_file.display()
            )
            .as_str(),
            "echelon: error: 1 process did not live to the end of the run:",
        ],
        "{log}"
    );
    assert!(!log.contains("restarted (pid"), "{log}");
    // The others flew on to the end.
    let summary = run.summary();
    assert!(
        summary.frames >= 2999,
        "{} frames: {summary:?}",
        summary.frames
    );
    for v in [&summary.vehicles[0], &summary.vehicles[2]] {
        assert_eq!(v.final_state, "formation", "{}: {summary:?}", v.name);
    }
}

/// `max_restarts = 2` for brains: f1's brain killed again after each restart is restarted
/// twice (after 0.1 and 0.2 s), and the third failure is final: the launcher exits 4 saying so.
#[test]
fn a_brain_killed_more_often_than_max_restarts_fails_for_good_and_exits_4() {
    let mut run = Launched::start("supmax", "240", false, |s| {
        s.supervision.brain = Some(echelon_core::supervision::PolicyOverride {
            max_restarts: Some(2),
            backoff_s: Some(0.1),
            ..Default::default()
        });
    });
    run.fly_until("f1 reporting past frame 100", |s| s.frame >= 100);
    let mut killed = Vec::new();
    for _ in 0..3 {
        let pid = run.child("follower-proc", Some("f1"), &killed);
        signal(pid, libc::SIGKILL);
        killed.push(pid);
    }
    let (code, log) = run.finish(WALL);
    assert_eq!(code, Some(4), "{log}");
    assert!(
        log.contains("restarting it in 0.1 s (restart 1 of 2)"),
        "{log}"
    );
    assert!(
        log.contains("restarting it in 0.2 s (restart 2 of 2)"),
        "{log}"
    );
    assert!(
        log.contains(
            "echelon: follower-proc:f1 exited (signal: 9 (SIGKILL)) and is not restarted: it was restarted 2 times (max_restarts = 2)"
        ),
        "{log}"
    );
    let last = log.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("  follower-proc:f1 failed for good (signal: 9 (SIGKILL))")
            && last.contains("it was restarted 2 times (max_restarts = 2); log: "),
        "{log}"
    );
}

/// The mocap emulator killed in lockstep under `[supervision.mocap] restart = "never"`: no
/// frame can come, so the launcher stops the run at once (well within 30 s; the run was to last
/// 600 s of sim time) and exits 4, saying why and naming the mocap emulator and its log.
#[test]
fn the_mocap_gone_for_good_in_lockstep_stops_the_run_with_exit_4() {
    let mut run = Launched::start("supmoc", "600", false, |s| {
        s.supervision.mocap = Some(echelon_core::supervision::PolicyOverride {
            restart: Some(echelon_core::supervision::Restart::Never),
            ..Default::default()
        });
    });
    run.fly_until("f1 reporting past frame 100", |s| s.frame >= 100);
    let pid = run.child("mocap-emulator", None, &[]);
    signal(pid, libc::SIGKILL);
    let (code, log) = run.finish(Duration::from_secs(30));
    assert_eq!(code, Some(4), "{log}");
    assert!(
        log.contains(
            "echelon: error: the run could no longer progress: the mocap emulator is gone for good (in lockstep no frame can come without it); gone for good:"
        ),
        "{log}"
    );
    let last = log.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("  mocap-emulator failed for good (signal: 9 (SIGKILL))")
            && last.ends_with("mocap-emulator.log"),
        "{log}"
    );
    let summary = run.summary();
    assert!(
        summary.frames < 5000,
        "the run went on: {} frames",
        summary.frames
    );
}

/// Every brain gone for good (brains under `restart = "never"`, all three killed): nothing
/// flies, and the launcher stops the run with exit 4, naming all three.
#[test]
fn every_brain_gone_for_good_stops_the_run_with_exit_4() {
    let mut run = Launched::start("supbra", "600", false, |s| {
        s.supervision.brain = Some(echelon_core::supervision::PolicyOverride {
            restart: Some(echelon_core::supervision::Restart::Never),
            ..Default::default()
        });
    });
    run.fly_until("f1 reporting past frame 100", |s| s.frame >= 100);
    let brains = [
        run.child("leader-proc", Some("leader"), &[]),
        run.child("follower-proc", Some("f1"), &[]),
        run.child("follower-proc", Some("f2"), &[]),
    ];
    for pid in brains {
        signal(pid, libc::SIGKILL);
    }
    let (code, log) = run.finish(Duration::from_secs(30));
    assert_eq!(code, Some(4), "{log}");
    assert!(
        log.contains("the run could no longer progress: every brain is gone for good"),
        "{log}"
    );
    for name in ["leader-proc:leader", "follower-proc:f1", "follower-proc:f2"] {
        assert!(
            log.contains(&format!("  {name} failed for good (signal: 9 (SIGKILL))")),
            "{name}: {log}"
        );
    }
}

/// A mocap emulator frozen (SIGSTOP) for 3 s and let go (SIGCONT) is frozen, not dead: the
/// launcher neither restarts it nor ends the run, which flies to its end and exits 0. Frozen for
/// longer than `stall_timeout_s` (2 s here), the run can no longer progress: exit 4 within a
/// bounded time, naming the frozen process.
#[test]
fn a_frozen_mocap_is_waited_for_up_to_the_stall_timeout() {
    let mut run = Launched::start("supfro", "60", false, |_| {});
    run.fly_until("f1 reporting past frame 100", |s| s.frame >= 100);
    let pid = run.child("mocap-emulator", None, &[]);
    signal(pid, libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(3));
    assert!(run.running(), "the launcher ended the run:\n{}", run.log());
    signal(pid, libc::SIGCONT);
    let (code, log) = run.finish(WALL);
    assert_eq!(code, Some(0), "{log}");
    assert!(!log.contains("exited"), "{log}");
    assert!(run.summary().frames >= 2999);
    drop(run);

    let mut run = Launched::start("supsta", "600", false, |s| {
        s.supervision.stall_timeout_s = 2.0;
    });
    run.fly_until("f1 reporting past frame 100", |s| s.frame >= 100);
    let pid = run.child("mocap-emulator", None, &[]);
    signal(pid, libc::SIGSTOP);
    let (code, log) = run.finish(Duration::from_secs(30));
    assert_eq!(code, Some(4), "{log}");
    let last = log.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("echelon: error: the run could no longer progress: no new frame for 2 s (supervision.stall_timeout_s) after frame ")
            && last.ends_with(&format!("; frozen (SIGSTOP): mocap-emulator (pid {pid})")),
        "{log}"
    );
}

/// Ctrl-C in a terminal reaches the launcher's whole process group: its children stop cleanly
/// (status 0) at the same moment as it is asked to stop. That is no failure: the run exits 0,
/// with no process said to have exited. (The launcher nearly always sees its own signal first;
/// a child's clean exit seen before it is forgiven once the launcher is asked to stop.)
#[test]
fn ctrl_c_to_the_whole_process_group_exits_0() {
    use std::os::unix::process::CommandExt;
    /// The launcher in its own process group; on drop the group is killed and the launcher
    /// reaped (a passing test has nothing left to kill).
    struct Group(std::process::Child);
    impl Drop for Group {
        fn drop(&mut self) {
            // SAFETY: kill(2) on the process group this test started (ESRCH once it is gone).
            unsafe { libc::kill(-(self.0.id() as i32), libc::SIGKILL) };
            let _ = self.0.wait();
        }
    }
    let _serial = echelon_tests::lock::exclusive(SERIAL);
    let dir = echelon_tests::TempDir::new("supint");
    let swarm = echelon_tests::unique_swarm("supint");
    let log = dir.path().join("echelon.log");
    let file = std::fs::File::create(&log).expect("log");
    let mut cmd = std::process::Command::new(echelon_tests::bin_dir().join("echelon"));
    cmd.args([
        "run",
        "section-4",
        "--clock",
        "lockstep",
        "--duration-s",
        "600",
        "--no-record",
        "--quiet",
        "--barrier-timeout-ms",
        BARRIER_TIMEOUT_MS,
        "--swarm",
        &swarm,
    ])
    .arg("--run-dir")
    .arg(dir.path().join("run"))
    .stdin(std::process::Stdio::null())
    .stdout(file.try_clone().expect("log"))
    .stderr(file)
    .process_group(0);
    let mut group = Group(cmd.spawn().expect("echelon run"));
    let pid = group.0.id();
    let read = || std::fs::read_to_string(&log).unwrap_or_default();
    let deadline = Instant::now() + WALL;
    while children(pid)
        .iter()
        .filter(|p| !argv(**p).is_empty())
        .count()
        < 7
    {
        assert!(
            Instant::now() < deadline,
            "the swarm did not come up:\n{}",
            read()
        );
        assert!(group.0.try_wait().expect("wait").is_none(), "{}", read());
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_secs(1));
    // SAFETY: kill(2) on the process group this test started.
    unsafe { libc::kill(-(pid as i32), libc::SIGINT) };
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(st) = group.0.try_wait().expect("wait") {
            break st;
        }
        assert!(
            Instant::now() < deadline,
            "still running 30 s after Ctrl-C:\n{}",
            read()
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let text = read();
    assert_eq!(status.code(), Some(0), "{text}");
    assert!(text.contains("stopped by signal"), "{text}");
    assert!(
        !text.contains("echelon: error") && !text.contains("exited"),
        "{text}"
    );
    let left = processes_of(&swarm);
    assert!(
        left.is_empty(),
        "processes outlived the launcher: {:?}",
        left.iter()
            .map(|p| (argv(*p), echelon_runtime::procfs::ProcStat::of(*p)))
            .collect::<Vec<_>>()
    );
    drop(group);
    let _ = echelon_bus::remove_swarm_namespace(&swarm);
}
