//! Writes that fail are not fatal: no process dies because its standard error, its log or the
//! recording cannot be written.
//!
//! - A hand-started lockstep swarm whose processes' standard error is `/dev/full` (ENOSPC on
//!   every write, no root needed) or a pipe whose reader is gone (EPIPE) is made to log during
//!   the flight (a silent observer, a silent clock) and flies on to the end; every process
//!   exits 0 on SIGTERM.
//! - `echelon run` with its standard error on `/dev/full` or a closed pipe flies to the end and
//!   prints its summary.
//! - A full disk (root: a 384 KiB tmpfs as the run folder): the recorder fills it, the
//!   recording stops with one clear message, the flight goes on to the end unchanged (its
//!   summary is the solo reference's, bit for bit), the launcher exits 5 saying when and why,
//!   and the recording, ended by the recorder, reads back up to its last complete chunk. Outside root this test prints
//!   a notice and skips; under CI (env CI set) it fails instead.

use echelon_bus::{Bus, CLOCK_SOURCE, Publisher, Subscriber, TopicKind, Waiter};
use echelon_messages::Tick;
use echelon_recorder::Recording;
use echelon_tests::{Run, Swarm, TempDir, assert_matches_reference, bin_dir, unique_swarm};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Where a process's standard error goes in these tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stderr {
    /// `/dev/full`: every write fails with ENOSPC.
    Full,
    /// A pipe whose read end is closed: every write fails with EPIPE.
    ClosedPipe,
    /// Its log file, as usual (the control).
    Log,
}

impl Stderr {
    fn stdio(self, log: impl FnOnce() -> Stdio) -> Stdio {
        match self {
            Self::Full => std::fs::OpenOptions::new()
                .write(true)
                .open("/dev/full")
                .expect("/dev/full")
                .into(),
            Self::ClosedPipe => {
                let (read, write) = std::io::pipe().expect("pipe(2)");
                drop(read);
                write.into()
            }
            Self::Log => log(),
        }
    }
}

/// The test as an observer of a lockstep clock: it acknowledges every frame it sees.
struct Observer {
    ack: Publisher<Tick>,
    clock: Subscriber<Tick>,
    waiter: Waiter,
    frame: u64,
    // Last: dropped after its ports.
    _bus: Bus,
}

impl Observer {
    fn new(swarm: &str) -> Self {
        let bus = Bus::open(swarm, "writes-observer").expect("bus");
        let ack = bus
            .publisher::<Tick>("test", TopicKind::Frame)
            .expect("ack");
        let clock = bus
            .subscriber::<Tick>(CLOCK_SOURCE, TopicKind::Frame)
            .expect("clock");
        let mut waiter = Waiter::new().expect("waiter");
        waiter.attach(&clock).expect("attach");
        Self {
            ack,
            clock,
            waiter,
            frame: 0,
            _bus: bus,
        }
    }

    fn poll(&mut self) {
        let _ = self.waiter.wait(Duration::from_millis(20));
        let mut newest = None;
        self.clock.drain(|t| newest = Some(t));
        if let Some(t) = newest {
            self.frame = t.frame;
            self.ack
                .publish(&Tick {
                    frame: t.frame,
                    ..Tick::default()
                })
                .expect("ack");
        }
    }

    /// Flies on until the clock reaches `frame`; panics after `wall`.
    fn run_to(&mut self, frame: u64, wall: Duration, what: &str) {
        let deadline = Instant::now() + wall;
        while self.frame < frame {
            assert!(
                Instant::now() < deadline,
                "{what}: the clock stalled at frame {} (waiting for {frame})",
                self.frame
            );
            self.poll();
        }
    }
}

/// A hand-started section-4 swarm in lockstep with a recorder, whose processes write their
/// standard error into `/dev/full`, a closed pipe, or (f2's brain and plant, the control) their
/// log. It is made to log during the flight: the recorder is stopped (SIGSTOP) until the clock
/// no longer waits for it, which the mocap emulator says; the mocap is stopped for 3 s, which
/// every brain says twice (no frame for 1 s; frames are back). Every process flies on to the
/// end and exits 0 on SIGTERM, and the control's log shows the lines the others could not
/// write.
#[test]
fn processes_whose_stderr_fails_fly_a_lockstep_swarm_to_the_end() {
    let mut swarm = Swarm::new("wrfail");
    let recording = swarm.dir.path().join("recording.mcap");
    let rec_out = recording.display().to_string();
    let common = ["--scenario", "section-4", "--clock", "lockstep"];
    let mut procs: Vec<(String, usize, Stderr)> = Vec::new();
    let mut start = |swarm: &mut Swarm, label: &str, bin: &str, extra: &[&str], err: Stderr| {
        let mut args: Vec<&str> = Vec::new();
        if bin != "echelon-recorder" {
            args.extend(common);
        }
        args.extend_from_slice(extra);
        let i = if err == Stderr::Log {
            swarm.start(label, bin, &args)
        } else {
            swarm.start_with_stderr(label, bin, &args, err.stdio(Stdio::null))
        };
        procs.push((label.to_string(), i, err));
        i
    };
    let recorder = start(
        &mut swarm,
        "recorder",
        "echelon-recorder",
        &[
            "--out",
            &rec_out,
            "--scenario",
            "section-4",
            "--observer-name",
            "recorder",
        ],
        Stderr::ClosedPipe,
    );
    let deadline = Instant::now() + Duration::from_secs(20);
    while !swarm.log(recorder).contains("recording swarm") {
        assert!(Instant::now() < deadline, "recorder not ready");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut observer = Observer::new(&swarm.name);
    let mocap = start(
        &mut swarm,
        "mocap",
        "mocap-emulator",
        &[
            "--observers",
            "recorder,test",
            "--observer-timeout-ms",
            "1000",
            "--barrier-timeout-ms",
            "20000",
        ],
        Stderr::Full,
    );
    let placement = [
        ("leader", "leader-proc", Stderr::Full),
        ("f1", "follower-proc", Stderr::ClosedPipe),
        ("f2", "follower-proc", Stderr::Log),
    ];
    for (v, bin, err) in placement {
        start(
            &mut swarm,
            &format!("brain-{v}"),
            bin,
            &["--vehicle", v],
            err,
        );
    }
    for (v, _, err) in placement {
        start(
            &mut swarm,
            &format!("plant-{v}"),
            "plant-proc",
            &["--vehicle", v, "--barrier-timeout-ms", "20000"],
            err,
        );
    }
    observer.run_to(100, Duration::from_secs(120), "start");

    // The recorder falls silent: the clock goes on without it once the mocap has said so.
    swarm.signal(recorder, libc::SIGSTOP);
    let stopped_at = observer.frame;
    observer.run_to(
        stopped_at + 100,
        Duration::from_secs(60),
        "a silent recorder",
    );
    swarm.signal(recorder, libc::SIGCONT);

    // The clock falls silent: every brain says so after 1 s, and again when it is back.
    swarm.signal(mocap, libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(3));
    swarm.signal(mocap, libc::SIGCONT);
    let back = observer.frame;
    observer.run_to(
        back + 250,
        Duration::from_secs(120),
        "after the silent clock",
    );

    for (label, i, _) in &procs {
        assert!(
            swarm.wait(*i, Duration::ZERO).is_none(),
            "{label} died during the flight: {:?}\n{}",
            swarm.wait(*i, Duration::ZERO),
            swarm.log(*i)
        );
    }
    // The control wrote what every brain tried to write.
    let control = procs
        .iter()
        .find(|(l, ..)| l == "brain-f2")
        .map(|(_, i, _)| swarm.log(*i))
        .expect("f2's brain");
    for needle in [
        "no motion-capture frame for 1 s",
        "motion-capture frames are back",
    ] {
        assert!(
            control.contains(needle),
            "f2 did not log {needle:?}: {control}"
        );
    }
    // Every process stops cleanly (the recorder last: its file is complete).
    procs.sort_by_key(|(l, ..)| l == "recorder");
    for (label, i, err) in &procs {
        swarm.signal(*i, libc::SIGTERM);
        let st = swarm.wait(*i, Duration::from_secs(10));
        assert_eq!(
            st.and_then(|s| s.code()),
            Some(0),
            "{label} (stderr {err:?}) did not exit 0 on SIGTERM: {st:?}\n{}",
            swarm.log(*i)
        );
    }
    drop(observer);
    let rec = Recording::open(&recording).expect("the recording");
    assert!(rec.complete, "the recorder finished its file");
    assert!(
        rec.clock.iter().any(|t| t.frame >= back + 200),
        "the recording goes past the silent clock"
    );
}

/// `echelon run ARGS` with its standard error on `err`; returns its status and stdout.
fn launch_with_stderr(tag: &str, err: Stderr, args: &[&str]) -> (Option<i32>, String) {
    let dir = TempDir::new(tag);
    let swarm = unique_swarm(tag);
    let out = Command::new(bin_dir().join("echelon"))
        .arg("run")
        .args(args)
        .args([
            "--barrier-timeout-ms",
            "20000",
            "--swarm",
            &swarm,
            "--run-dir",
        ])
        .arg(dir.path().join("run"))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(err.stdio(Stdio::piped))
        .output()
        .expect("echelon run");
    let _ = echelon_bus::remove_swarm_namespace(&swarm);
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

/// `echelon run` flies to the end and prints its summary with its own standard error on
/// `/dev/full` or a closed pipe (it writes "flying ..." and "recording into ..." there first).
#[test]
fn a_launcher_whose_stderr_fails_flies_to_the_end() {
    for err in [Stderr::Full, Stderr::ClosedPipe] {
        let (code, stdout) = launch_with_stderr(
            "wrlaunch",
            err,
            &["section-4", "--clock", "lockstep", "--duration-s", "10"],
        );
        assert_eq!(code, Some(0), "stderr {err:?}: {stdout}");
        for needle in ["leader ", "f1 ", "f2 ", "500 frames", "recording: "] {
            assert!(
                stdout.contains(needle),
                "stderr {err:?}: no {needle:?} in\n{stdout}"
            );
        }
        assert!(
            !stdout.contains("processes that stopped"),
            "stderr {err:?}: {stdout}"
        );
    }
}

/// A tmpfs mounted for one test, unmounted (and its mount point removed) when dropped, also
/// when the test fails.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Result<Self, String> {
        std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .output()
            .map_err(|e| format!("mount: {e}"))?;
        if !out.status.success() {
            let _ = std::fs::remove_dir(dir);
            return Err(format!(
                "mount -t tmpfs: {}: {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
        Ok(Self(dir.to_path_buf()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let ok = Command::new("umount")
            .arg(&self.0)
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            // Still busy (a process that is being reaped): detach it now, freed when unused.
            let _ = Command::new("umount").arg("-l").arg(&self.0).status();
        }
        let _ = std::fs::remove_dir(&self.0);
    }
}

/// Whether this test may mount: root, or else a notice and a skip (a failure under CI).
fn may_mount(test: &str) -> bool {
    // SAFETY: geteuid(2) has no preconditions and cannot fail.
    if unsafe { libc::geteuid() } == 0 {
        return true;
    }
    echelon_tests::skip_outside_ci(
        test,
        "it needs root to mount a 384 KiB tmpfs",
        "CI runs the tests as root",
    );
    false
}

/// The full disk: `echelon run section-4 --clock lockstep --run-dir` on a 384 KiB tmpfs (256 KiB before the recorder kept 8 KiB free: under load the file then held as few as 109 frames, at the check's floor).
/// The recorder fills it after a few seconds of flight and stops recording with one clear
/// message; the launcher says when (sim time, frame) and why, flies on to the end in bounded
/// time, prints the summary (still the solo reference's: the recorder does not change the
/// flight) and exits 5; no process exits early; the recording opens with our reader, holds
/// every frame up to its last complete chunk and says when and why it stopped.
#[test]
fn a_full_disk_stops_the_recording_not_the_flight() {
    let test = "a_full_disk_stops_the_recording_not_the_flight";
    if !may_mount(test) {
        return;
    }
    // Declared in this order, dropped in the reverse one: the launcher and its children are
    // reaped before the tmpfs is unmounted, and it is unmounted before its folder is removed.
    let base = TempDir::new("wrdisk");
    let mount = base.path().join("disk");
    let disk = Tmpfs::mount(&mount, "384k").unwrap_or_else(|e| panic!("{test}: {e}"));
    let mut swarm = Swarm::new("wrdisk");
    let run_dir = disk.0.join("run");
    let summary = swarm.dir.path().join("summary.json");
    let (run_s, summary_s) = (run_dir.display().to_string(), summary.display().to_string());
    let args = [
        "run",
        "section-4",
        "--clock",
        "lockstep",
        "--seed",
        "1",
        "--duration-s",
        "60",
        "--run-dir",
        &run_s,
        "--barrier-timeout-ms",
        "20000",
        "--summary",
        &summary_s,
        "--quiet",
        "--swarm",
    ];
    let name = swarm.name.clone();
    let mut all = args.to_vec();
    all.push(&name);
    let launcher = swarm.start_exactly("echelon", "echelon", &all);
    // Bounded: the issue saw the launcher wait 12 minutes on a full disk.
    let status = swarm.wait(launcher, Duration::from_secs(300));
    let log = swarm.log(launcher);
    let logs = || {
        let mut s = String::new();
        for e in std::fs::read_dir(run_dir.join("logs"))
            .into_iter()
            .flatten()
            .flatten()
        {
            s += &format!(
                "--- {}\n{}\n",
                e.path().display(),
                std::fs::read_to_string(e.path()).unwrap_or_default()
            );
        }
        s
    };
    let status = status.unwrap_or_else(|| panic!("echelon run did not end in 300 s:\n{log}"));
    assert_eq!(status.code(), Some(5), "{status}:\n{log}\n{}", logs());
    // When and why, once while flying and in the summary's recording line.
    let said = log
        .lines()
        .find(|l| l.starts_with("echelon: recording stopped at t = "))
        .unwrap_or_else(|| panic!("the launcher did not say the recording stopped:\n{log}"));
    eprintln!("{said}");
    assert!(
        said.contains("No space left on device") && said.contains("flying on to the end"),
        "{said}"
    );
    let stopped_frame: u64 = said
        .split("(frame ")
        .nth(1)
        .and_then(|r| r.split(')').next())
        .and_then(|f| f.parse().ok())
        .unwrap_or_else(|| panic!("no frame in {said:?}"));
    assert!(
        log.lines()
            .any(|l| l.starts_with("recording: ") && l.contains("stopped early at t = ")),
        "{log}"
    );
    assert!(
        log.contains("echelon: error: recording stopped at t = "),
        "exit 5 is said: {log}"
    );
    assert_eq!(
        log.matches("echelon: recording stopped at t = ").count(),
        1,
        "said once: {log}"
    );
    for needle in ["exited (", "processes that stopped during the run"] {
        assert!(!log.contains(needle), "a process exited early: {log}");
    }
    assert!(log.contains("3000 frames"), "flown to the end: {log}");
    // The flight is the solo flight.
    let summary_json = std::fs::read_to_string(&summary).expect("the summary file");
    let run = Run {
        output: std::process::Output {
            status,
            stdout: log.clone().into_bytes(),
            stderr: Vec::new(),
        },
        summary: serde_json::from_str(&summary_json).expect("summary JSON"),
        summary_json,
    };
    assert_matches_reference(&run, "section-4-seed-1-60s.json");
    // The recording: every frame of its complete chunks, from frame 0 to before the failure.
    let rec = Recording::open(&run_dir.join("recording.mcap")).expect("the recording opens");
    assert!(!rec.complete, "a full disk left no room for the summary");
    // Ended by the recorder after its last complete chunk, with when and why.
    let why = rec
        .stopped_early
        .as_ref()
        .expect("the recorder ended the file");
    assert_eq!(why.frame, Some(stopped_frame), "{why:?}");
    // The room kept for that end is given back.
    let left: Vec<String> = std::fs::read_dir(&run_dir)
        .expect("the run folder")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".reserve"))
        .collect();
    assert!(left.is_empty(), "reserve files left: {left:?}");
    assert!(why.reason.contains("No space left on device"), "{why:?}");
    let frames: Vec<u64> = rec.clock.iter().map(|t| t.frame).collect();
    let last = *frames.last().expect("some frames were recorded");
    assert!(
        last > 0 && last <= stopped_frame,
        "last {last}, stopped {stopped_frame}"
    );
    assert_eq!(frames, (0..=last).collect::<Vec<_>>(), "every frame once");
    // Every truth but the tail's: the recorder, an observer the clock may run 8 frames ahead
    // of (the observer lag), drains what came topic by topic, so the chunk that closed last
    // may end after a batch's ticks and before its truths (under a loaded machine the batch
    // held frames 154 to 156: two truths were cut with it).
    let tail = last.saturating_sub(OBSERVER_LAG + 1);
    assert!(
        tail > 100,
        "too little recorded to check: last frame {last}"
    );
    for v in ["leader", "f1", "f2"] {
        let truths: std::collections::BTreeSet<u64> =
            rec.vehicles[v].truth.iter().map(|t| t.frame).collect();
        let missing: Vec<u64> = (0..tail).filter(|k| !truths.contains(k)).collect();
        assert!(missing.is_empty(), "{v}: no truth for frames {missing:?}");
    }
    drop(swarm);
    drop(disk);
}

/// Frames the lockstep clock may run ahead of an observer (the mocap's `--observer-lag`).
const OBSERVER_LAG: u64 = 8;
