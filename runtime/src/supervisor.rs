//! The launcher's supervisor: it starts the processes of a run, reaps them, restarts those that
//! fail as the scenario's `[supervision]` policy allows ([`echelon_core::supervision`]), and
//! stops them all at the end.
//!
//! A process has *failed* when it exits with a non-zero status or is killed by a signal during
//! the run (the launcher sends signals only when it stops the run, and nothing it reaps after
//! that is a failure). A failed process is started again with the same binary, arguments and log
//! file (the log gets a line saying so, and the new process's output after it) after its
//! back-off, so it rejoins as one restarted by hand does. It is not restarted, and has *failed
//! for good*, when its policy is `restart = "never"`, when it was restarted `max_restarts` times
//! already, when it exits with status 2 (its arguments or scenario are refused: the same ones
//! would be refused again) or 3 (its name is held by another process), or when it cannot be
//! started again. A process that exits with status 0 during the run was stopped cleanly by
//! someone else's SIGTERM or SIGINT: that is not restarted either (whoever stopped it meant it),
//! and it did not live to the end. A process stopped with SIGSTOP is frozen, not dead: the
//! supervisor does not see it (only the launcher's stall timeout does).

use crate::exit::RunError;
use crate::priority::Sched;
use echelon_core::supervision::{ProcessKind, Restart, RestartPolicy};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// What to start: one supervised process.
#[derive(Debug, Clone)]
pub struct ProcessSpec {
    /// Its name in the launcher's messages: `mocap-emulator`, `echelon-recorder`,
    /// `follower-proc:f1`, `plant-proc:f1`, ...
    pub name: String,
    /// Its kind (which `[supervision.<kind>]` table applies).
    pub kind: ProcessKind,
    /// The binary.
    pub bin: PathBuf,
    /// Its arguments, the same at every start.
    pub args: Vec<String>,
    /// Its log file (stdout and stderr; a ready-line process's stderr only at its first start).
    pub log: PathBuf,
    /// Its restart policy, resolved from the scenario.
    pub policy: RestartPolicy,
    /// Its scheduling (`echelon run --priorities`), at every start.
    pub sched: Sched,
}

/// Where a supervised process is in its life.
#[derive(Debug)]
enum Life {
    /// Running as this child.
    Running(Child),
    /// Failed; to be started again at this instant.
    Restarting(Instant),
    /// Will not run again before the end: failed for good, or stopped by someone else.
    Gone {
        /// Why, as the launcher's final lines say it.
        why: String,
        /// It exited with status 0 (stopped by someone else's SIGTERM or SIGINT).
        clean: bool,
    },
    /// Reaped after the launcher stopped it.
    Stopped,
    /// Stopped by a scheduled or injected fault (killed or terminated): not a failure, not
    /// restarted by its policy; [`Supervisor::fault_restart`] starts it again.
    Faulted {
        /// Its exit status.
        status: ExitStatus,
    },
}

#[derive(Debug)]
struct Proc {
    spec: ProcessSpec,
    life: Life,
    restarts: u32,
    /// The exit status of its last failure (not of the launcher's stop at the end).
    last_status: Option<ExitStatus>,
}

/// Every process of a run; on drop, every one still running is stopped (SIGTERM, then SIGKILL)
/// and reaped.
#[derive(Debug, Default)]
pub struct Supervisor {
    procs: Vec<Proc>,
    stopping: bool,
}

fn send(pid: u32, sig: i32) {
    // A pid we spawned and have not reaped, so it cannot name another process; it may have
    // exited already (not yet reaped), which the caller sees when it reaps.
    let _ = crate::signals::send(pid, sig);
}

/// A command for a supervised child: no stdin, and SIGTERM from the kernel when the launcher
/// dies (`PR_SET_PDEATHSIG`), so that children never fly on without it.
pub(crate) fn supervised(bin: &Path, args: &[String]) -> Command {
    let mut cmd = Command::new(bin);
    cmd.args(args).stdin(Stdio::null());
    // SAFETY: prctl is async-signal-safe; it only sets this child's parent-death signal.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    cmd
}

/// Why a failure with `status` cannot be helped by a restart with the same arguments, if so.
fn hopeless(status: ExitStatus) -> Option<&'static str> {
    match status.code() {
        Some(2) => Some(
            "exit status 2 is a refusal of its arguments or scenario, which a restart would repeat",
        ),
        Some(3) => Some("exit status 3: its name is held by another process"),
        Some(5) => Some("exit status 5: its recording could not be written (a full disk?)"),
        _ => None,
    }
}

fn plural(n: u32) -> &'static str {
    if n == 1 { "" } else { "s" }
}

impl Proc {
    fn pid(&self) -> Option<u32> {
        match &self.life {
            Life::Running(c) => Some(c.id()),
            _ => None,
        }
    }

    fn is_gone(&self) -> bool {
        matches!(self.life, Life::Gone { .. })
    }

    fn log_shown(&self) -> String {
        self.spec.log.display().to_string()
    }
}

impl Supervisor {
    /// An empty supervisor.
    pub fn new() -> Self {
        Self::default()
    }

    fn named(&mut self, name: &str) -> Result<&mut Proc, String> {
        self.procs
            .iter_mut()
            .find(|p| p.spec.name == name)
            .ok_or_else(|| format!("no process named {name:?} in this run"))
    }

    /// The pid of process `name`, while it runs.
    pub fn pid_of(&self, name: &str) -> Option<u32> {
        self.procs
            .iter()
            .find(|p| p.spec.name == name)
            .and_then(Proc::pid)
    }

    /// Sends `sig` to process `name` (a fault's SIGSTOP or SIGCONT); an error when it is not
    /// running.
    pub fn signal(&mut self, name: &str, sig: i32) -> Result<u32, String> {
        let p = self.named(name)?;
        let pid = p.pid().ok_or_else(|| format!("{name} is not running"))?;
        send(pid, sig);
        Ok(pid)
    }

    /// A fault stops process `name` with `sig` (SIGKILL or SIGTERM) and reaps it (SIGKILL after
    /// `grace` if it is still alive): it is neither a failure nor restarted by its policy. Returns
    /// its pid and exit status.
    pub fn fault_stop(
        &mut self,
        name: &str,
        sig: i32,
        grace: Duration,
    ) -> Result<(u32, ExitStatus), String> {
        let p = self.named(name)?;
        let Life::Running(child) = &mut p.life else {
            return Err(format!("{name} is not running"));
        };
        let pid = child.id();
        send(pid, sig);
        // A frozen process handles its SIGTERM once it runs again.
        send(pid, libc::SIGCONT);
        let deadline = Instant::now() + grace;
        let status = loop {
            match child.try_wait() {
                Ok(Some(st)) => break st,
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(2))
                }
                _ => {
                    let _ = child.kill();
                    match child.wait() {
                        Ok(st) => break st,
                        Err(e) => return Err(format!("reaping {name} (pid {pid}): {e}")),
                    }
                }
            }
        };
        p.life = Life::Faulted { status };
        Ok((pid, status))
    }

    /// Starts again a process a fault stopped ([`Supervisor::fault_restart`] does not count
    /// against its `max_restarts`); returns its new pid.
    pub fn fault_restart(&mut self, name: &str) -> Result<u32, String> {
        let p = self.named(name)?;
        let Life::Faulted { status } = p.life else {
            return Err(format!("{name} was not stopped by a fault"));
        };
        let log = Self::open_log(&p.spec.log, false).map_err(|e| e.to_string())?;
        let mut log = log;
        // The log says where the new process's output starts; best effort.
        let _ = writeln!(
            log,
            "--- echelon: {} started again after a fault ({status}) ---",
            p.spec.name
        );
        let child = Self::start(&p.spec, log).map_err(|e| e.to_string())?;
        let pid = child.id();
        p.life = Life::Running(child);
        Ok(pid)
    }

    fn open_log(log: &Path, fresh: bool) -> Result<File, RunError> {
        let f = if fresh {
            File::create(log)
        } else {
            OpenOptions::new().create(true).append(true).open(log)
        };
        f.map_err(|e| RunError::failed(&format!("opening {}", log.display()), e))
    }

    fn start(spec: &ProcessSpec, log: File) -> Result<Child, RunError> {
        let err = log
            .try_clone()
            .map_err(|e| RunError::failed("log file", e))?;
        let mut cmd = supervised(&spec.bin, &spec.args);
        crate::priority::apply(&mut cmd, spec.sched);
        cmd.stdout(log).stderr(err);
        cmd.spawn().map_err(|e| {
            RunError::failed(
                &format!("starting {} ({})", spec.name, spec.bin.display()),
                e,
            )
        })
    }

    /// Starts a process.
    pub fn spawn(&mut self, spec: ProcessSpec) -> Result<(), RunError> {
        let child = Self::start(&spec, Self::open_log(&spec.log, true)?)?;
        self.procs.push(Proc {
            spec,
            life: Life::Running(child),
            restarts: 0,
            last_status: None,
        });
        Ok(())
    }

    /// Starts a process that prints one line on stdout once it is ready, and waits for it
    /// (10 s at most); the lines it prints after that arrive on the returned channel. Its
    /// stderr goes to its log; a restart sends both to the log.
    pub fn spawn_and_wait_ready(
        &mut self,
        spec: ProcessSpec,
    ) -> Result<std::sync::mpsc::Receiver<String>, RunError> {
        let file = Self::open_log(&spec.log, true)?;
        let mut cmd = supervised(&spec.bin, &spec.args);
        crate::priority::apply(&mut cmd, spec.sched);
        cmd.stdout(Stdio::piped()).stderr(file);
        let mut child = cmd.spawn().map_err(|e| {
            RunError::failed(
                &format!("starting {} ({})", spec.name, spec.bin.display()),
                e,
            )
        })?;
        let stdout = child.stdout.take();
        let (name, log) = (spec.name.clone(), spec.log.clone());
        self.procs.push(Proc {
            spec,
            life: Life::Running(child),
            restarts: 0,
            last_status: None,
        });
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            use std::io::BufRead;
            if let Some(out) = stdout {
                // Every line, until the process closes its end; the pipe stays drained after
                // the launcher stopped listening.
                for line in std::io::BufReader::new(out).lines() {
                    let Ok(line) = line else { break };
                    let _ = tx.send(line);
                }
            }
        });
        match rx.recv_timeout(Duration::from_secs(10)) {
            Ok(_) => Ok(rx),
            Err(_) => Err(RunError::Failed(format!(
                "{name} did not become ready in 10 s; see {}",
                log.display()
            ))),
        }
    }

    /// Reaps the processes that exited, decides what becomes of each (restart or not), starts
    /// those whose back-off is over, and returns what it did, one line each, for the launcher
    /// to print.
    pub fn poll(&mut self) -> Vec<String> {
        let mut said = Vec::new();
        let stopping = self.stopping;
        for p in &mut self.procs {
            let status = match &mut p.life {
                Life::Running(child) => match child.try_wait() {
                    Ok(Some(st)) => st,
                    _ => continue,
                },
                Life::Restarting(at) => {
                    if !stopping && Instant::now() >= *at {
                        said.push(Self::restart(p));
                    }
                    continue;
                }
                _ => continue,
            };
            if stopping {
                // Its end, not a failure: `last_status` keeps its last failure's.
                p.life = Life::Stopped;
                continue;
            }
            p.last_status = Some(status);
            let name = &p.spec.name;
            let policy = p.spec.policy;
            let why = if status.success() {
                Some(
                    "it stopped cleanly on its own (someone else's SIGTERM or SIGINT), and a \
                     clean stop is not restarted"
                        .to_string(),
                )
            } else if let Some(h) = hopeless(status) {
                Some(h.to_string())
            } else if policy.restart == Restart::Never {
                Some("its policy is restart = \"never\"".to_string())
            } else if !policy.allows(p.restarts) {
                Some(format!(
                    "it was restarted {} time{} (max_restarts = {})",
                    p.restarts,
                    plural(p.restarts),
                    policy.max_restarts
                ))
            } else {
                None
            };
            match why {
                Some(why) => {
                    said.push(format!(
                        "{name} exited ({status}) and is not restarted: {why}; log: {}",
                        p.log_shown()
                    ));
                    p.life = Life::Gone {
                        clean: status.success(),
                        why: format!(
                            "{} ({status}): {why}",
                            if status.success() {
                                "stopped before the end"
                            } else {
                                "failed for good"
                            }
                        ),
                    };
                }
                None => {
                    let n = p.restarts + 1;
                    let backoff = policy.backoff_before(n);
                    said.push(format!(
                        "{name} exited ({status}); restarting it in {backoff} s (restart {n} of {}); log: {}",
                        policy.max_restarts,
                        p.log_shown()
                    ));
                    p.life = Life::Restarting(Instant::now() + Duration::from_secs_f64(backoff));
                    if backoff == 0.0 {
                        said.push(Self::restart(p));
                    }
                }
            }
        }
        said
    }

    /// Starts `p` again (its back-off is over) and says so.
    fn restart(p: &mut Proc) -> String {
        let n = p.restarts + 1;
        let max = p.spec.policy.max_restarts;
        let name = p.spec.name.clone();
        let status = p
            .last_status
            .map_or_else(|| "?".to_string(), |s| s.to_string());
        let started = Self::open_log(&p.spec.log, false).and_then(|mut log| {
            // The log says where the new process's output starts; best effort.
            let _ = writeln!(
                log,
                "--- echelon: {name} restarted after {status} (restart {n} of {max}) ---"
            );
            Self::start(&p.spec, log)
        });
        p.restarts = n;
        match started {
            Ok(child) => {
                let pid = child.id();
                p.life = Life::Running(child);
                let extra = if p.spec.kind == ProcessKind::Recorder {
                    " (it records into the next free recording-N.mcap)"
                } else {
                    ""
                };
                format!("{name} restarted (pid {pid}, restart {n} of {max}){extra}")
            }
            Err(e) => {
                let why = format!("it could not be started again: {e}");
                let line = format!("{name} is not restarted: {why}");
                p.life = Life::Gone {
                    why: format!("failed for good ({status}): {why}"),
                    clean: false,
                };
                line
            }
        }
    }

    /// Whether every process of kind `kind` is gone for good (and there is at least one).
    pub fn all_gone(&self, kind: ProcessKind) -> bool {
        let mut of_kind = self.procs.iter().filter(|p| p.spec.kind == kind).peekable();
        of_kind.peek().is_some() && of_kind.all(Proc::is_gone)
    }

    /// The processes gone for good, one line each: name, why (with the last exit status and
    /// the restarts it had), its log. `but_clean` leaves out those that stopped cleanly (status
    /// 0): after the launcher itself was asked to stop, they were most likely asked too (Ctrl-C
    /// reaches a terminal's whole process group).
    pub fn gone(&self, but_clean: bool) -> Vec<String> {
        self.procs
            .iter()
            .filter_map(|p| {
                let Life::Gone { why, clean } = &p.life else {
                    return None;
                };
                if *clean && but_clean {
                    return None;
                }
                let restarts = if p.restarts > 0 && !why.contains("max_restarts") {
                    format!("; after {} restart{}", p.restarts, plural(p.restarts))
                } else {
                    String::new()
                };
                Some(format!(
                    "{} {why}{restarts}; log: {}",
                    p.spec.name,
                    p.log_shown()
                ))
            })
            .collect()
    }

    /// The processes that exited during the run, restarted or not, one short note each (for
    /// the summary's last line): `follower-proc:f1 (signal: 9 (SIGKILL); restarted 1 time)`.
    pub fn history(&self) -> Vec<String> {
        self.procs
            .iter()
            .filter(|p| p.restarts > 0 || p.is_gone())
            .map(|p| {
                let status = p
                    .last_status
                    .map_or_else(|| "?".to_string(), |s| s.to_string());
                let fate = if p.is_gone() { ", gone for good" } else { "" };
                format!(
                    "{} (last: {status}; restarted {} time{}{fate})",
                    p.spec.name,
                    p.restarts,
                    plural(p.restarts)
                )
            })
            .collect()
    }

    /// The running processes that are stopped (SIGSTOP: frozen), as `name (pid N)`.
    pub fn frozen(&self) -> Vec<String> {
        self.procs
            .iter()
            .filter_map(|p| {
                let pid = p.pid()?;
                crate::procfs::ProcStat::of(pid)
                    .is_some_and(|s| s.is_stopped())
                    .then(|| format!("{} (pid {pid})", p.spec.name))
            })
            .collect()
    }

    /// SIGTERM (and SIGCONT, for a frozen one) to every live process (in reverse start order),
    /// SIGKILL after `grace`, reap all; a bridge only once the others have gone (each wave with
    /// its own `grace`). No process is restarted from now on. Returns the names of those killed.
    pub fn stop_all(&mut self, grace: Duration) -> Vec<String> {
        self.stopping = true;
        // A host's bridge last: what its processes published last (the clock's final frame)
        // still reaches the other hosts.
        let mut killed = self.stop_where(grace, |k| k != ProcessKind::Bridge);
        killed.extend(self.stop_where(grace, |k| k == ProcessKind::Bridge));
        killed
    }

    /// Stops the processes whose kind passes `which` (SIGTERM, SIGKILL after `grace`); the
    /// names of those killed.
    fn stop_where(&mut self, grace: Duration, which: impl Fn(ProcessKind) -> bool) -> Vec<String> {
        let mut any = false;
        for p in self.procs.iter_mut().rev().filter(|p| which(p.spec.kind)) {
            match &p.life {
                Life::Running(c) => {
                    // A frozen process (SIGSTOP) handles its SIGTERM once it runs again.
                    send(c.id(), libc::SIGTERM);
                    send(c.id(), libc::SIGCONT);
                    any = true;
                }
                // Its restart was due after the end: it had not failed for good.
                Life::Restarting(_) => p.life = Life::Stopped,
                _ => {}
            }
        }
        let mut killed = Vec::new();
        if !any {
            return killed;
        }
        let deadline = Instant::now() + grace;
        loop {
            self.poll();
            let running = |p: &&Proc| which(p.spec.kind) && matches!(p.life, Life::Running(_));
            if !self.procs.iter().any(|p| running(&p)) {
                break;
            }
            if Instant::now() >= deadline {
                for p in self.procs.iter_mut().filter(|p| which(p.spec.kind)) {
                    if let Life::Running(c) = &mut p.life {
                        let _ = c.kill();
                        let _ = c.wait();
                        p.life = Life::Stopped;
                        killed.push(p.spec.name.clone());
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        killed
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.stop_all(Duration::from_secs(3));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use echelon_core::supervision::Supervision;

    fn spec(dir: &Path, name: &str, script: &str, policy: RestartPolicy) -> ProcessSpec {
        ProcessSpec {
            name: name.into(),
            kind: ProcessKind::Brain,
            bin: PathBuf::from("/bin/sh"),
            args: vec!["-c".into(), script.into()],
            log: dir.join(format!("{name}.log")),
            policy,
            sched: Sched::Inherit,
        }
    }

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("echelon-sup-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    /// Polls until `done` holds of what was said so far (10 s at most).
    fn poll_until(sup: &mut Supervisor, done: impl Fn(&[String]) -> bool) -> Vec<String> {
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut said = Vec::new();
        while !done(&said) {
            assert!(Instant::now() < deadline, "{said:?}");
            said.extend(sup.poll());
            std::thread::sleep(Duration::from_millis(5));
        }
        said
    }

    /// A process that fails is restarted after its back-off, with the same arguments and log,
    /// until `max_restarts`; the failure after the last restart is final, and says so.
    #[test]
    fn a_failing_process_is_restarted_up_to_max_restarts_then_gone_for_good() {
        let d = dir("max");
        let policy = RestartPolicy {
            max_restarts: 2,
            backoff_s: 0.01,
            ..Supervision::default().policy(ProcessKind::Brain, None)
        };
        let mut sup = Supervisor::new();
        sup.spawn(spec(&d, "b", "echo run; exit 7", policy))
            .expect("spawn");
        let said = poll_until(&mut sup, |s| s.iter().any(|l| l.contains("not restarted")));
        assert_eq!(said.len(), 5, "{said:?}");
        assert!(
            said[0]
                .starts_with("b exited (exit status: 7); restarting it in 0.01 s (restart 1 of 2)"),
            "{said:?}"
        );
        assert!(said[1].starts_with("b restarted (pid "), "{said:?}");
        assert!(said[2].contains("restart 2 of 2"), "{said:?}");
        assert!(
            said[4].contains("not restarted: it was restarted 2 times (max_restarts = 2)"),
            "{said:?}"
        );
        assert!(sup.all_gone(ProcessKind::Brain));
        assert!(
            !sup.all_gone(ProcessKind::Mocap),
            "no mocap is not a mocap gone"
        );
        let gone = sup.gone(false);
        assert_eq!(gone.len(), 1);
        assert!(
            gone[0].starts_with("b failed for good (exit status: 7)"),
            "{gone:?}"
        );
        assert!(gone[0].contains("(max_restarts = 2); log: "), "{gone:?}");
        let log = std::fs::read_to_string(d.join("b.log")).expect("log");
        assert_eq!(log.matches("run\n").count(), 3, "{log}");
        assert_eq!(
            log.matches("--- echelon: b restarted after").count(),
            2,
            "{log}"
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    /// `restart = "never"`, exit status 2 and a clean exit are final at once; a process the
    /// launcher stops at the end is not a failure.
    #[test]
    fn never_a_refusal_and_a_clean_stop_are_final_and_the_end_is_no_failure() {
        let d = dir("never");
        let on_failure = Supervision::default().policy(ProcessKind::Brain, None);
        let never = RestartPolicy {
            restart: Restart::Never,
            ..on_failure
        };
        let mut sup = Supervisor::new();
        sup.spawn(spec(&d, "never", "exit 1", never))
            .expect("spawn");
        sup.spawn(spec(&d, "usage", "exit 2", on_failure))
            .expect("spawn");
        sup.spawn(spec(&d, "clean", "exit 0", on_failure))
            .expect("spawn");
        sup.spawn(spec(&d, "lives", "exec sleep 30", on_failure))
            .expect("spawn");
        let said = poll_until(&mut sup, |s| s.len() == 3);
        let of = |n: &str| {
            said.iter()
                .find(|l| l.starts_with(n))
                .cloned()
                .unwrap_or_default()
        };
        assert!(of("never ").contains("restart = \"never\""), "{said:?}");
        assert!(
            of("usage ").contains("exit status 2 is a refusal"),
            "{said:?}"
        );
        assert!(
            of("clean ").contains("stopped cleanly on its own"),
            "{said:?}"
        );
        assert!(!sup.all_gone(ProcessKind::Brain), "one still lives");
        let killed = sup.stop_all(Duration::from_secs(5));
        assert!(killed.is_empty(), "sleep dies on SIGTERM: {killed:?}");
        let gone = sup.gone(false);
        assert_eq!(gone.len(), 3, "{gone:?}");
        assert_eq!(sup.gone(true).len(), 2, "a clean stop forgiven");
        assert!(
            gone.iter()
                .any(|g| g.starts_with("clean stopped before the end"))
        );
        assert!(sup.history().iter().all(|h| !h.starts_with("lives")));
        let _ = std::fs::remove_dir_all(&d);
    }

    /// A frozen process (SIGSTOP) is not reaped, not restarted, and shows as frozen.
    #[test]
    fn a_frozen_process_is_not_dead() {
        let d = dir("frozen");
        let mut sup = Supervisor::new();
        let policy = Supervision::default().policy(ProcessKind::Mocap, None);
        sup.spawn(spec(&d, "m", "exec sleep 30", policy))
            .expect("spawn");
        let pid = sup.procs[0].pid().expect("running");
        send(pid, libc::SIGSTOP);
        let deadline = Instant::now() + Duration::from_secs(5);
        while sup.frozen().is_empty() {
            assert!(Instant::now() < deadline, "never seen stopped");
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(sup.frozen(), [format!("m (pid {pid})")]);
        assert!(sup.poll().is_empty());
        send(pid, libc::SIGCONT);
        assert!(sup.poll().is_empty());
        sup.stop_all(Duration::from_secs(5));
        assert!(sup.gone(false).is_empty() && sup.history().is_empty());
        let _ = std::fs::remove_dir_all(&d);
    }
}
