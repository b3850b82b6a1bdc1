//! The README's shell blocks run as written. Each test reads its block from README.md itself, so
//! a command changed there is the command tested. The one mapping: the README builds release
//! binaries (`cargo build --release --workspace`, then `target/release/...` or `B=target/release`);
//! the tests run the binaries the harness built (`bin_dir()`, the test profile's), and a swarm
//! name of their own instead of `lab` or `cascade`, so they never meet another test's swarm.
#![allow(
    clippy::unwrap_used,
    reason = "a test's helpers panic with the failing call, as its body does"
)]

use echelon_tests::{Swarm, TempDir, bin_dir, unique_swarm};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

fn readme() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../README.md")).unwrap()
}

/// The lines of the first ```sh block after the line containing `after`.
fn sh_block(after: &str) -> Vec<String> {
    let text = readme();
    let from = text
        .find(after)
        .unwrap_or_else(|| panic!("README has no {after:?}"));
    let rest = &text[from..];
    let start = rest.find("```sh\n").expect("a ```sh block") + "```sh\n".len();
    let end = rest[start..].find("```").expect("the block's end");
    rest[start..start + end]
        .lines()
        .map(str::to_string)
        .collect()
}

/// A command started in a process group of its own, with stdout and stderr in files. Dropping
/// it sends the whole group SIGTERM, then SIGKILL after 5 s, and reaps the leader, so nothing it
/// started outlives a failed test.
struct Group {
    child: Child,
    what: String,
    stdout: PathBuf,
    stderr: PathBuf,
    status: Option<ExitStatus>,
}

impl Group {
    fn spawn(mut cmd: Command, what: &str, dir: &Path) -> Self {
        let stdout = dir.join(format!("{what}.stdout"));
        let stderr = dir.join(format!("{what}.stderr"));
        cmd.stdin(Stdio::null())
            .stdout(std::fs::File::create(&stdout).unwrap())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .process_group(0);
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("starting {what}: {e}"));
        Self {
            child,
            what: what.to_string(),
            stdout,
            stderr,
            status: None,
        }
    }

    fn pgid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Waits up to `timeout` for the group's leader to exit.
    fn wait(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        while self.status.is_none() {
            self.status = self.child.try_wait().unwrap();
            if self.status.is_none() {
                if Instant::now() > deadline {
                    return None;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        self.status
    }

    /// Whether any process of the group is still alive (the leader reaped).
    fn group_alive(&self) -> bool {
        // SAFETY: kill(2) with signal 0 only checks that the group exists.
        unsafe { libc::kill(-self.pgid(), 0) == 0 }
    }

    fn out(&self) -> String {
        std::fs::read_to_string(&self.stdout).unwrap_or_default()
    }

    fn err(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }
}

impl Drop for Group {
    fn drop(&mut self) {
        let pgid = self.pgid();
        if self.status.is_none() || self.group_alive() {
            // SAFETY: kill(2) on the process group this test started.
            unsafe { libc::kill(-pgid, libc::SIGTERM) };
            let deadline = Instant::now() + Duration::from_secs(5);
            while (self.status.is_none() || self.group_alive()) && Instant::now() < deadline {
                if self.status.is_none() {
                    self.status = self.child.try_wait().ok().flatten();
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            // SAFETY: as above; a group that is gone makes this ESRCH, harmless.
            unsafe { libc::kill(-pgid, libc::SIGKILL) };
            if self.status.is_none() {
                self.status = self.child.wait().ok();
            }
        }
        if std::thread::panicking() {
            eprintln!(
                "--- {}: {:?}\nstdout:\n{}\nstderr:\n{}",
                self.what,
                self.status,
                self.out(),
                self.err()
            );
        }
    }
}

/// `echelon watch --swarm S --once`: the brains it lists, with their state.
fn watch_once(swarm: &str) -> Vec<(String, String)> {
    let out = Command::new(bin_dir().join("echelon"))
        .args(["watch", "--swarm", swarm, "--once"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "echelon watch --once: {out:?}");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            Some((w.next()?.to_string(), w.next()?.to_string()))
        })
        .collect()
}

/// "Flying a formation by hand": `scripts/fly-cascade.sh` as the README runs it, with the binary
/// folder (`BIN`), the swarm (`SWARM`), a short `DURATION` (10 s) and the log folder (`LOGS`) from
/// the environment, three times in a row (it once died after 10 s with status 101, from
/// `echelon watch --once | head -n 8` getting EPIPE). While it flies, the README's second
/// command, `echelon watch --swarm S` (here `--once`), lists the seven brains. Each run exits 0
/// and prints what it promises: the processes flying, a watch table of the seven brains, their
/// stop and the logs' folder; no process of the script's outlives it, no log holds a panic, and
/// the swarm's iceoryx2 files are gone (the script runs `echelon clean`).
#[test]
fn fly_cascade_script_flies_and_stops_cleanly_as_the_readme_runs_it() {
    let block = sh_block("`scripts/fly-cascade.sh` flies a cascade");
    assert_eq!(
        block[1].split_whitespace().next(),
        Some("scripts/fly-cascade.sh"),
        "{block:?}"
    );
    assert!(
        block[2].starts_with("target/release/echelon watch --swarm cascade"),
        "{block:?}"
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/fly-cascade.sh");
    let brains = ["a", "aa", "ab", "b", "ba", "bb", "lead"];
    bin_dir();
    for round in 0..3 {
        let dir = TempDir::new("cascade");
        let swarm = unique_swarm("casc");
        let logs = dir.path().join("logs");
        std::fs::create_dir_all(&logs).unwrap();
        let mut cmd = Command::new(&script);
        cmd.env("BIN", bin_dir())
            .env("SWARM", &swarm)
            .env("DURATION", "10")
            .env("LOGS", &logs);
        let mut run = Group::spawn(cmd, &format!("fly-cascade-{round}"), dir.path());
        // The README's other terminal: every brain listed by echelon watch.
        let started = Instant::now();
        loop {
            let seen: Vec<String> = watch_once(&swarm).into_iter().map(|(n, _)| n).collect();
            if seen == brains {
                break;
            }
            assert!(
                started.elapsed() < Duration::from_secs(30) && run.wait(Duration::ZERO).is_none(),
                "round {round}: echelon watch lists {seen:?}"
            );
        }
        let status = run
            .wait(Duration::from_secs(60))
            .unwrap_or_else(|| panic!("round {round}: fly-cascade.sh still running after 60 s"));
        let (out, err) = (run.out(), run.err());
        assert_eq!(
            status.code(),
            Some(0),
            "round {round}: {status}\n{out}\n{err}"
        );
        assert!(
            !run.group_alive(),
            "round {round}: a process outlived the script"
        );
        assert!(
            out.contains(&format!(
                "swarm {swarm}: 15 processes flying for 10 s (logs in {})",
                logs.display()
            )),
            "round {round}:\n{out}"
        );
        let lines: Vec<&str> = out.lines().collect();
        let table = lines
            .iter()
            .position(|l| l.starts_with("vehicle    state"))
            .unwrap_or_else(|| panic!("round {round}: no watch table:\n{out}"));
        let listed: Vec<&str> = lines[table + 1..]
            .iter()
            .take(7)
            .map(|l| l.split_whitespace().next().unwrap_or(""))
            .collect();
        assert_eq!(listed, brains, "round {round}:\n{out}");
        assert!(
            out.contains(&format!(
                "stopping 15 processes\nlogs in {}\n",
                logs.display()
            )),
            "round {round}:\n{out}"
        );
        assert!(!err.contains("panicked"), "round {round}: {err}");
        let mut n = 0;
        for e in std::fs::read_dir(&logs).unwrap() {
            let p = e.unwrap().path();
            let log = std::fs::read_to_string(&p).unwrap();
            assert!(!log.contains("panicked"), "{}:\n{log}", p.display());
            n += 1;
        }
        assert_eq!(n, 15, "round {round}: {n} logs");
        assert!(
            echelon_bus::shm_files_of(&swarm).unwrap().is_empty(),
            "round {round}: shared memory left"
        );
        let root =
            echelon_bus::namespace_root_in(&echelon_bus::root_base_from_env(), &swarm).unwrap();
        assert!(!root.exists(), "round {round}: {} left", root.display());
    }
}

/// "The smallest formation, one terminal each (real time)": the README's six commands, each as
/// written but with the test's binaries for `$B` and its swarm for `lab`, started as six
/// processes. The last, `echelon watch --swarm S`, shows f1 reach `formation`; then SIGINT (a
/// terminal's Ctrl-C) stops every one of them with status 0, and `echelon clean --swarm S`, as
/// the README says after a hand-started swarm, removes what is left.
#[test]
fn the_smallest_formation_by_hand_flies_as_the_readme_shows() {
    let block = sh_block("The smallest formation, one terminal each");
    assert_eq!(block[0], "B=target/release", "{block:?}");
    let commands: Vec<Vec<String>> = block[1..]
        .iter()
        .map(|l| {
            let words: Vec<&str> = l.split_whitespace().collect();
            assert!(words[0].starts_with("$B/"), "{l}");
            words.iter().map(|w| w.to_string()).collect()
        })
        .collect();
    assert_eq!(commands.len(), 6, "{block:?}");
    assert_eq!(commands[5][..2], ["$B/echelon", "watch"], "{block:?}");
    let mut swarm = Swarm::new("small");
    let name = swarm.name.clone();
    let mut ids = Vec::new();
    for (i, words) in commands.iter().enumerate() {
        let bin = words[0].trim_start_matches("$B/");
        let args: Vec<&str> = words[1..]
            .iter()
            .map(|w| {
                if w == "lab" {
                    name.as_str()
                } else {
                    w.as_str()
                }
            })
            .collect();
        assert!(args.contains(&name.as_str()), "{words:?} names no swarm");
        ids.push(swarm.start_exactly(&format!("{i}-{bin}"), bin, &args));
    }
    let watch = ids[5];
    let started = Instant::now();
    loop {
        let log = swarm.log(watch);
        // The newest table's f1 row.
        let f1 = log
            .lines()
            .rev()
            .find(|l| l.starts_with("f1 "))
            .map(|l| l.split_whitespace().nth(1).unwrap_or("").to_string());
        if f1.as_deref() == Some("formation") {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(90),
            "f1 is {f1:?} after 90 s in echelon watch"
        );
        for &i in &ids {
            assert!(
                swarm.wait(i, Duration::ZERO).is_none(),
                "process {i} exited:\n{}",
                swarm.log(i)
            );
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    let log = swarm.log(watch);
    assert!(
        log.lines().any(|l| l.starts_with("lead ")),
        "echelon watch shows no leader:\n{log}"
    );
    for &i in ids.iter().rev() {
        swarm.signal(i, libc::SIGINT);
        let status = swarm
            .wait(i, Duration::from_secs(10))
            .unwrap_or_else(|| panic!("process {i} still running 10 s after SIGINT"));
        assert_eq!(
            status.code(),
            Some(0),
            "process {i}: {status}\n{}",
            swarm.log(i)
        );
    }
    let out = Command::new(bin_dir().join("echelon"))
        .args(["clean", "--swarm", &name])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    assert!(echelon_bus::shm_files_of(&name).unwrap().is_empty());
}

/// "The two commands": `echelon run`, with no argument, flies the built-in default (section-4, 3
/// vehicles, real time, 60 s), prints what the README's sample shows (the flying line with
/// "real time", the summary table with its header and the rows of leader, f1 and f2, all in
/// formation, the followers' distance beside Section 2.4's 0.700 m, the recording's line) and
/// writes the recording under `runs/section-4-<time>/` of the folder it runs in.
#[test]
fn echelon_run_with_no_argument_flies_the_default_as_the_readme_shows() {
    let block = sh_block("On a fresh machine with Rust");
    assert!(
        block
            .iter()
            .any(|l| l == "cargo build --release --workspace && target/release/echelon run"),
        "{block:?}"
    );
    let dir = TempDir::new("default");
    let mut cmd = Command::new(bin_dir().join("echelon"));
    cmd.arg("run").current_dir(dir.path());
    let mut run = Group::spawn(cmd, "echelon-run", dir.path());
    let status = run
        .wait(Duration::from_secs(150))
        .expect("echelon run still running after 150 s");
    let (out, err) = (run.out(), run.err());
    assert_eq!(status.code(), Some(0), "{status}\n{out}\n{err}");
    let flying = err
        .lines()
        .find(|l| l.starts_with("echelon: flying "))
        .unwrap_or_else(|| panic!("no flying line:\n{err}"));
    assert!(
        flying.starts_with(
            "echelon: flying \"section-4\" (3 vehicles, real time) as swarm \"echelon-"
        ) && flying.contains(" for 60 s; files in runs/section-4-"),
        "{flying}"
    );
    let lines: Vec<&str> = out.lines().map(str::trim_end).collect();
    let at = lines
        .iter()
        .position(|l| {
            *l == "vehicle    role      leader     form.rms   form.max  track.rms   min.sep  missed state"
        })
        .unwrap_or_else(|| panic!("no summary table:\n{out}"));
    for (i, v) in ["leader", "f1", "f2"].iter().enumerate() {
        let row: Vec<&str> = lines[at + 2 + i].split_whitespace().collect();
        assert_eq!((row[0], row[8]), (*v, "formation"), "{out}");
    }
    assert!(
        out.contains("followers f1 and f2: 0.")
            && out.contains(" m apart (Section 2.4 predicts 0.700 m)"),
        "{out}"
    );
    let rec = lines
        .iter()
        .find_map(|l| {
            l.strip_prefix("recording: ")?
                .strip_suffix(" (echelon plot / report / export it)")
        })
        .unwrap_or_else(|| panic!("no recording line:\n{out}"));
    assert!(
        rec.starts_with("runs/section-4-") && rec.ends_with("/recording.mcap"),
        "{rec}"
    );
    let rec = echelon_recorder::Recording::open(&dir.path().join(rec)).unwrap();
    assert!(rec.complete, "the recording was not closed");
}

/// "Tools": the README's Python snippet, as written, run by `python3` in the folder of a
/// recording (a 10 s lockstep flight of section-4): it prints f1's true position, one
/// `[x, y, z]` a line, as many as the recording holds f1 truths, the first f1's initial
/// position. Skipped, with a notice, without the PyPI `mcap` package (CI installs it, and there a
/// missing reader is a failure).
#[test]
fn the_readmes_python_snippet_reads_a_recording() {
    let text = readme();
    let from = text.find("```python\n").expect("a ```python block") + "```python\n".len();
    let snippet = &text[from..from + text[from..].find("```").unwrap()];
    assert!(
        snippet.contains("open(\"recording.mcap\", \"rb\")"),
        "{snippet}"
    );
    let has_mcap = Command::new("python3")
        .args(["-c", "import mcap"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_mcap {
        echelon_tests::skip_outside_ci(
            "the_readmes_python_snippet_reads_a_recording",
            "python3 cannot import mcap",
            ".ci/run installs it",
        );
        return;
    }
    let dir = TempDir::new("python");
    let run_dir = dir.path().join("run");
    echelon_tests::echelon_run(
        "python",
        &[
            "section-4",
            "--clock",
            "lockstep",
            "--duration-s",
            "10",
            "--run-dir",
            &run_dir.display().to_string(),
        ],
    );
    let py = Command::new("python3")
        .arg("-c")
        .arg(snippet)
        .current_dir(&run_dir)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(py.status.success(), "python3: {py:?}");
    let out = String::from_utf8_lossy(&py.stdout);
    let rec = echelon_recorder::Recording::open(&run_dir.join("recording.mcap")).unwrap();
    let truths = &rec.vehicles["f1"].truth;
    let printed: Vec<[f64; 3]> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l:?}: {e}")))
        .collect();
    assert_eq!(printed.len(), truths.len(), "{out}");
    assert_eq!(printed[0], [-0.57, -0.37, 0.0]);
    for (p, t) in printed.iter().zip(truths) {
        assert_eq!(*p, t.position_ned_m);
    }
}
