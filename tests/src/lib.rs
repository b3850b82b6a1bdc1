//! The harness of Echelon's integration tests: it builds the binaries once, gives every test its
//! own swarm (and so its own iceoryx2 namespace), starts real processes, and reaps every one of
//! them when the test ends, also when it fails or panics. A failing test prints each process's
//! command, status and log.

pub mod faults;
pub mod hosts;
pub mod lock;
pub mod relay;

use echelon_core::summary::RunSummary;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The folder with the workspace's binaries, built once per test binary with the profile the
/// tests were built with.
///
/// `cargo test --workspace` builds only the binaries of packages that have integration tests, so
/// the others are built here. The build asks for `--tests` as well: that makes cargo resolve
/// features the way `cargo test` does (dev-dependencies included), so the binaries link against
/// the dependencies the test run just compiled. A plain `--bins` resolves them without the
/// dev-dependencies' features and compiled 62 crates a second time (iceoryx2 among them).
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        // target/<profile>/deps/<test-binary>
        let exe = std::env::current_exe().expect("test binary path");
        let dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>")
            .to_path_buf();
        // Under `cargo nextest` every test is a process of its own: build once per run (its
        // NEXTEST_RUN_ID), under a lock, rather than once per test.
        let nextest = std::env::var("NEXTEST_RUN_ID").ok();
        let _build = nextest.as_ref().map(|_| lock::exclusive("build"));
        let stamp = nextest.map(|run| dir.join(format!("echelon-tests-built-{run}")));
        if stamp.as_ref().is_some_and(|s| s.exists()) {
            return dir;
        }
        let release = dir.file_name().is_some_and(|n| n == "release");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.args(["build", "--workspace", "--bins", "--tests", "--quiet"]);
        if release {
            cmd.arg("--release");
        }
        cmd.current_dir(env!("CARGO_MANIFEST_DIR"));
        let st = cmd.status().expect("running cargo build");
        assert!(st.success(), "cargo build --bins failed: {st}");
        if let Some(stamp) = stamp {
            // Earlier runs' stamps go; this run's says the build is done.
            if let Ok(entries) = std::fs::read_dir(&dir) {
                for e in entries.flatten() {
                    if e.file_name()
                        .to_string_lossy()
                        .starts_with("echelon-tests-built-")
                    {
                        let _ = std::fs::remove_file(e.path());
                    }
                }
            }
            std::fs::write(&stamp, b"").expect("writing the build stamp");
        }
        dir
    })
}

/// Where process `pid` is, for a failure message: each thread's state and kernel wait channel
/// and, when `gdb` is installed, every thread's backtrace (gdb detaches again; at most 30 s).
pub fn where_is(pid: u32) -> String {
    let mut out = format!("pid {pid}:");
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|d| d.flatten().map(|e| e.file_name()).collect::<Vec<_>>())
        .unwrap_or_default();
    for tid in tasks {
        let tid = tid.to_string_lossy();
        let read = |f: &str| {
            std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/{f}"))
                .unwrap_or_default()
                .trim()
                .to_string()
        };
        let state = read("status")
            .lines()
            .find(|l| l.starts_with("State"))
            .unwrap_or("State: ?")
            .to_string();
        out += &format!(
            "\n  thread {tid} ({}): {state}, wchan {}",
            read("comm"),
            read("wchan")
        );
    }
    let deleted = removed_shm_maps(pid);
    out += &format!(
        "\n  maps {} removed /dev/shm file(s): {deleted:?}",
        deleted.len()
    );
    let gdb = Command::new("timeout")
        .args(["30", "gdb", "-p", &pid.to_string(), "-batch", "-nx"])
        .args(["-ex", "thread apply all bt 30"])
        .stdin(Stdio::null())
        .output();
    match gdb {
        Ok(o) if o.status.success() => {
            out += "\n";
            out += &String::from_utf8_lossy(&o.stdout);
        }
        _ => out += "\n  (no gdb backtrace)",
    }
    out
}

/// The `/dev/shm` files process `pid` still maps although they were removed: a service or
/// segment taken away under it (for a failure message).
pub fn removed_shm_maps(pid: u32) -> Vec<String> {
    let mut files: Vec<String> = std::fs::read_to_string(format!("/proc/{pid}/maps"))
        .unwrap_or_default()
        .lines()
        .filter(|l| l.contains("/dev/shm/") && l.ends_with("(deleted)"))
        .filter_map(|l| l.split_whitespace().nth(5).map(str::to_string))
        .collect();
    files.dedup();
    files
}

/// The `/dev/shm` files named after the subscriber port of a
/// [`Subscriber::wiring`](echelon_bus::Subscriber::wiring) text (its connections,
/// `<publisher>_<subscriber>.connection`), for a failure message.
pub fn shm_files_of_port(wiring: &str) -> Vec<String> {
    let Some(id) = wiring.split_whitespace().nth(1) else {
        return Vec::new();
    };
    let mut files: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.contains(id))
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

/// How long a process started into a running swarm may take to be part of it: its start-up
/// (claiming its name, opening its topics) is wall time, and a lockstep clock runs on without
/// it meanwhile, at several hundred frames a second, so a budget in frames is a race on a
/// loaded machine (issue 17: a restarted brain's first status came 3 to 378 frames after its
/// claim in 355 restarts under three parallel loops).
pub const JOIN_WITHIN: std::time::Duration = std::time::Duration::from_secs(20);

/// A test that cannot run here (a tool missing, not root): under CI (env `CI` set, where
/// `.ci/run` installs everything and runs as root) a failure naming `why` and `ci_fix`;
/// elsewhere it prints `SKIPPED <test>: <why>` and the caller returns.
pub fn skip_outside_ci(test: &str, why: &str, ci_fix: &str) {
    assert!(
        std::env::var_os("CI").is_none(),
        "{test}: CI is set but {why} ({ci_fix})"
    );
    eprintln!("SKIPPED {test}: {why}");
}

/// The path of a `python3` that imports every one of `modules` (its `sys.executable`, so that a
/// process started with it is Python itself, whose pid is the one to stop), or `None`.
pub fn python_with(modules: &[&str]) -> Option<PathBuf> {
    let out = Command::new("python3")
        .arg("-c")
        .arg(format!(
            "import sys\n{}\nprint(sys.executable)",
            modules
                .iter()
                .map(|m| format!("import {m}"))
                .collect::<Vec<_>>()
                .join("\n")
        ))
        .stderr(Stdio::null())
        .output()
        .ok()?;
    let path = String::from_utf8(out.stdout).ok()?;
    (out.status.success() && !path.trim().is_empty()).then(|| PathBuf::from(path.trim()))
}

/// A swarm name unique to this test and process: short, as iceoryx2's socket paths are.
pub fn unique_swarm(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let tag: String = tag
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .take(6)
        .collect();
    format!("{tag}{}x{n}", std::process::id())
}

/// A fresh temporary folder for one test, removed when dropped (kept if the test panicked).
pub struct TempDir(pub PathBuf);

impl TempDir {
    /// Creates `echelon-test-<tag>-<pid>-<n>` under the system's temporary folder.
    pub fn new(tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let p = std::env::temp_dir().join(format!(
            "echelon-test-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&p).expect("temp dir");
        Self(p)
    }
    /// The folder's path.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

struct Proc {
    label: String,
    command: String,
    child: Child,
    log: PathBuf,
    status: Option<ExitStatus>,
}

/// Processes started by one test. Dropping it sends SIGTERM to those still running, SIGKILL
/// after two seconds, reaps them all, removes the swarm's namespace, and, if the test is
/// panicking, prints every command with its status and log.
pub struct Swarm {
    /// The swarm's bus name (iceoryx2 namespace), unique per process and test; passed as
    /// `--swarm`.
    pub name: String,
    /// The test's folder: every process's log (`<label>.log`) and any files the test writes.
    pub dir: TempDir,
    procs: Vec<Proc>,
}

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a child we started and have not reaped.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

impl Swarm {
    /// A new swarm for test `tag`.
    pub fn new(tag: &str) -> Self {
        bin_dir();
        Self {
            name: unique_swarm(tag),
            dir: TempDir::new(tag),
            procs: Vec::new(),
        }
    }

    /// Starts binary `bin` with `args` (the swarm is passed as `--swarm`); returns its index.
    pub fn start(&mut self, label: &str, bin: &str, args: &[&str]) -> usize {
        let all = self.with_swarm(args);
        self.start_exactly(label, bin, &refs(&all))
    }

    /// `--swarm NAME` and `args`.
    fn with_swarm(&self, args: &[&str]) -> Vec<String> {
        ["--swarm", self.name.as_str()]
            .iter()
            .chain(args)
            .map(|s| s.to_string())
            .collect()
    }

    /// Starts binary `bin` with `args` (the swarm is passed as `--swarm`) and its standard
    /// error on `stderr` (its standard output still goes to its log); returns its index.
    pub fn start_with_stderr(
        &mut self,
        label: &str,
        bin: &str,
        args: &[&str],
        stderr: Stdio,
    ) -> usize {
        let all = self.with_swarm(args);
        self.spawn(label, bin, &refs(&all), Some(stderr))
    }

    /// Starts binary `bin` with exactly `args` (for `echelon run ... --swarm NAME`, whose
    /// subcommand comes first); returns its index.
    pub fn start_exactly(&mut self, label: &str, bin: &str, args: &[&str]) -> usize {
        self.spawn(label, bin, args, None)
    }

    fn spawn(&mut self, label: &str, bin: &str, args: &[&str], stderr: Option<Stdio>) -> usize {
        self.spawn_wrapped(label, &[], &[], bin, args, stderr)
    }

    /// Starts binary `bin` with `args` (the swarm is passed as `--swarm`) under `wrapper` (a
    /// command that runs it, e.g. `ip netns exec NS`) with `env` added; returns its index.
    pub fn start_wrapped(
        &mut self,
        label: &str,
        wrapper: &[String],
        env: &[(String, String)],
        bin: &str,
        args: &[&str],
    ) -> usize {
        let all = self.with_swarm(args);
        self.start_wrapped_exactly(label, wrapper, env, bin, &refs(&all))
    }

    /// [`Swarm::start_wrapped`] with exactly `args` (for `echelon run ... --swarm NAME`).
    pub fn start_wrapped_exactly(
        &mut self,
        label: &str,
        wrapper: &[String],
        env: &[(String, String)],
        bin: &str,
        args: &[&str],
    ) -> usize {
        self.spawn_wrapped(label, wrapper, env, bin, args, None)
    }

    fn spawn_wrapped(
        &mut self,
        label: &str,
        wrapper: &[String],
        env: &[(String, String)],
        bin: &str,
        args: &[&str],
        stderr: Option<Stdio>,
    ) -> usize {
        let log = self.dir.path().join(format!("{label}.log"));
        let file = std::fs::File::create(&log).expect("log file");
        let path = bin_dir().join(bin);
        let mut cmd = match wrapper.split_first() {
            Some((first, rest)) => {
                let mut c = Command::new(first);
                c.args(rest).arg(&path);
                c
            }
            None => Command::new(&path),
        };
        cmd.args(args);
        cmd.envs(env.iter().map(|(k, v)| (k, v)));
        // What a process writes to its temporary folder (inject's restart logs) goes with the
        // swarm's folder, removed at the end.
        cmd.env("TMPDIR", self.dir.path());
        cmd.stdin(Stdio::null())
            .stdout(file.try_clone().expect("log"))
            .stderr(stderr.unwrap_or_else(|| file.into()));
        let command = format!(
            "{}{bin} {}",
            wrapper.iter().map(|w| format!("{w} ")).collect::<String>(),
            args.join(" ")
        );
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("starting {command}: {e}"));
        self.procs.push(Proc {
            label: label.to_string(),
            command,
            child,
            log,
            status: None,
        });
        self.procs.len() - 1
    }

    /// The process id of process `i`.
    pub fn pid(&self, i: usize) -> u32 {
        self.procs[i].child.id()
    }

    /// Sends `sig` to process `i`.
    pub fn signal(&mut self, i: usize, sig: i32) {
        if self.procs[i].status.is_none() {
            signal(self.procs[i].child.id(), sig);
        }
    }

    /// Waits up to `timeout` for process `i` to exit.
    pub fn wait(&mut self, i: usize, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.procs[i].status {
                return Some(s);
            }
            if let Ok(Some(s)) = self.procs[i].child.try_wait() {
                self.procs[i].status = Some(s);
                return Some(s);
            }
            if Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The log of process `i`.
    pub fn log(&self, i: usize) -> String {
        std::fs::read_to_string(&self.procs[i].log).unwrap_or_default()
    }

    /// Every process's command and the last 20 lines of its log, for a failure's message (a
    /// failing test keeps its folder, but a long stress run's folders get cleaned before anyone
    /// reads them).
    pub fn report(&self) -> String {
        let mut out = String::new();
        for (i, p) in self.procs.iter().enumerate() {
            let log = self.log(i);
            let lines: Vec<&str> = log.lines().collect();
            let tail = lines[lines.len().saturating_sub(20)..].join("\n    ");
            out += &format!("--- {} ({}):\n    {tail}\n", p.label, p.command);
        }
        out
    }

    /// Stops every process still running: SIGTERM (and SIGCONT), SIGKILL after two seconds,
    /// and reaps them all (what dropping the swarm does first).
    pub fn stop_all(&mut self) {
        for p in &self.procs {
            if p.status.is_none() {
                signal(p.child.id(), libc::SIGTERM);
                // A process a test froze (SIGSTOP) acts on the SIGTERM once continued.
                signal(p.child.id(), libc::SIGCONT);
            }
        }
        let deadline = Instant::now() + Duration::from_secs(2);
        for p in &mut self.procs {
            while p.status.is_none() {
                if let Ok(Some(s)) = p.child.try_wait() {
                    p.status = Some(s);
                } else if Instant::now() > deadline {
                    let _ = p.child.kill();
                    p.status = p.child.wait().ok();
                } else {
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
        }
    }
}

impl Drop for Swarm {
    fn drop(&mut self) {
        self.stop_all();
        if std::thread::panicking() {
            for p in &self.procs {
                eprintln!(
                    "--- {} ({}): {:?}\n{}",
                    p.label,
                    p.command,
                    p.status,
                    std::fs::read_to_string(&p.log).unwrap_or_default()
                );
            }
        }
        let _ = echelon_bus::remove_swarm_namespace(&self.name);
    }
}

/// The result of `echelon run`.
pub struct Run {
    /// Exit status, stdout and stderr of the `echelon run` process.
    pub output: Output,
    /// The summary the launcher wrote (`--summary FILE`), parsed.
    pub summary: RunSummary,
    /// The summary exactly as the launcher wrote it (`--summary FILE`).
    pub summary_json: String,
}

/// The lock [`echelon_run`] holds while its swarm flies ([`lock`]: across the test processes
/// of the build): exclusively for a real-time swarm, shared for a lockstep one.
const LAUNCHED: &str = "launched";

/// An `echelon run` started by [`echelon_start`], flying in its own swarm. Dropped unfinished
/// (a failing test), it kills the launcher (its children follow: `PR_SET_PDEATHSIG`) and
/// removes the swarm's namespace.
pub struct Launch {
    /// The swarm it flies as (`--swarm`).
    pub swarm: String,
    /// The test's folder (the summary, the run folder unless the caller gave one).
    pub dir: TempDir,
    child: Option<Child>,
    shown: String,
    summary: PathBuf,
    run_dir: PathBuf,
    _turn: lock::TestLock,
}

/// Starts `echelon run` with `args` in its own swarm (with `--run-dir` in the test's folder
/// unless `args` give one, `--barrier-timeout-ms 20000` unless they give one, `--summary`,
/// `--quiet`); [`Launch::finish`] waits for it.
pub fn echelon_start(tag: &str, args: &[&str]) -> Launch {
    // A real-time swarm flies alone: on 2 cores, several at once (75 processes with cascade-15's
    // 31) starve each other for seconds, which a real-time run counts as missed frames. Lockstep
    // swarms only slow each other down (see the barrier timeout below), so they share.
    let real_time = !args.contains(&"lockstep");
    let turn = if real_time {
        lock::exclusive(LAUNCHED)
    } else {
        lock::shared(LAUNCHED)
    };
    let dir = TempDir::new(tag);
    let swarm = unique_swarm(tag);
    let summary = dir.path().join("summary.json");
    // A caller that wants the run's files (the recording) passes its own --run-dir.
    let run_dir = args
        .iter()
        .position(|a| *a == "--run-dir")
        .and_then(|i| args.get(i + 1))
        .map(PathBuf::from)
        .unwrap_or_else(|| dir.path().join("run"));
    let mut cmd = Command::new(bin_dir().join("echelon"));
    cmd.arg("run").args(args);
    if !args.contains(&"--run-dir") {
        cmd.arg("--run-dir").arg(&run_dir);
    }
    // A lockstep plant starved for a second under a parallel load must not be dropped from the
    // barrier (that would change a summary compared bit for bit).
    if !args.contains(&"--barrier-timeout-ms") {
        cmd.args(["--barrier-timeout-ms", "20000"]);
    }
    cmd.arg("--swarm")
        .arg(&swarm)
        .arg("--summary")
        .arg(&summary)
        .arg("--quiet")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let shown = format!("echelon run {} --swarm {swarm}", args.join(" "));
    let child = cmd.spawn().unwrap_or_else(|e| panic!("{shown}: {e}"));
    Launch {
        swarm,
        dir,
        child: Some(child),
        shown,
        summary,
        run_dir,
        _turn: turn,
    }
}

impl Launch {
    /// The run's folder (`--run-dir`).
    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    /// The launcher's pid.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Waits for the run to end and returns its output and summary. Panics, with the command,
    /// its output and every process's log, if it failed.
    pub fn finish(mut self) -> Run {
        let Some(child) = self.child.take() else {
            panic!("{}: already finished", self.shown);
        };
        let shown = self.shown.clone();
        let output = child
            .wait_with_output()
            .unwrap_or_else(|e| panic!("{shown}: {e}"));
        let logs = || {
            let mut s = String::new();
            if let Ok(rd) = std::fs::read_dir(self.run_dir.join("logs")) {
                for e in rd.flatten() {
                    s += &format!(
                        "--- {}\n{}\n",
                        e.path().display(),
                        std::fs::read_to_string(e.path()).unwrap_or_default()
                    );
                }
            }
            s
        };
        assert!(
            output.status.success(),
            "{shown} failed: {}\nstdout:\n{}\nstderr:\n{}\n{}",
            output.status,
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr),
            logs()
        );
        let text = std::fs::read_to_string(&self.summary)
            .unwrap_or_else(|e| panic!("{shown}: no summary: {e}"));
        let summary: RunSummary = serde_json::from_str(&text).expect("summary JSON");
        let _ = echelon_bus::remove_swarm_namespace(&self.swarm);
        Run {
            output,
            summary,
            summary_json: text,
        }
    }
}

impl Drop for Launch {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
            // Its children get SIGTERM from the kernel; give them time to go before cleaning.
            let deadline = Instant::now() + Duration::from_secs(5);
            while echelon_bus::remove_swarm_namespace(&self.swarm).is_err()
                && Instant::now() < deadline
            {
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

/// Runs `echelon run` to completion in its own swarm and returns its output and summary
/// ([`echelon_start`], then [`Launch::finish`]). Panics, with the command and its output, if it
/// fails.
pub fn echelon_run(tag: &str, args: &[&str]) -> Run {
    echelon_start(tag, args).finish()
}

/// Asserts that a run's summary JSON is, byte for byte, the committed reference
/// `tests/reference/<name>` (serde_json writes every f64 in its shortest round-trip form, so equal
/// text is equal bits). On a mismatch it names the first line that differs and writes the new
/// summary beside the reference as `<name>.new`, for review.
pub fn assert_matches_reference(run: &Run, name: &str) {
    assert_summary_matches_reference(&run.summary_json, name);
}

/// [`assert_matches_reference`] of a summary's JSON text (`echelon run --summary FILE`'s).
pub fn assert_summary_matches_reference(summary_json: &str, name: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("reference")
        .join(name);
    let want = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("reading reference summary {}: {e}", path.display()));
    if want.trim_end() == summary_json.trim_end() {
        return;
    }
    let new = path.with_extension("json.new");
    let _ = std::fs::write(&new, summary_json);
    let (line, (a, b)) = want
        .lines()
        .zip(summary_json.lines())
        .enumerate()
        .find(|(_, (a, b))| a != b)
        .map(|(i, p)| (i + 1, p))
        .unwrap_or((0, ("(length differs)", "")));
    panic!(
        "summary differs from {} at line {line}:\n  reference: {a}\n  this run:  {b}\n(new summary written to {})",
        path.display(),
        new.display()
    );
}

/// The strings of `v` as `&str`s.
pub fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// Writes a scenario (TOML text) into `dir` and returns its path as a string.
pub fn write_scenario(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).expect("writing scenario");
    p.display().to_string()
}
