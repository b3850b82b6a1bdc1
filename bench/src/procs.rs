//! Processes a benchmark starts, reaped when the guard drops (also on panic); CPU pinning;
//! CPU time and memory of a process from `/proc`.

use echelon_runtime::priority::Sched;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// One started process.
pub struct Proc {
    /// Name given at start (e.g. `"hop-peer"`), used in listings and exit reports.
    pub label: String,
    /// The running (or exited, not yet reaped) child process.
    pub child: Child,
}

/// Every process one benchmark started. Dropping it sends SIGTERM to those still running,
/// SIGKILL after a grace period, and reaps them all.
#[derive(Default)]
pub struct Procs {
    procs: Vec<Proc>,
}

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a child we started and have not reaped yet (reaping happens only in
    // `stop_all`, after which the child is no longer signalled), so the pid names our child.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

impl Procs {
    /// An empty set: no processes started yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts `bin` with `args`; stdout and stderr go to `log` (or nowhere).
    pub fn spawn(
        &mut self,
        label: &str,
        bin: &Path,
        args: &[String],
        log: Option<&Path>,
    ) -> std::io::Result<u32> {
        self.spawn_wrapped(label, &[], &[], bin, args, log)
    }

    /// Starts `bin` with `args` under `wrapper` (a command that runs it, e.g. `ip netns exec
    /// NS`, which execs it in place: the pid is `bin`'s) with `env` added; stdout and stderr go
    /// to `log` (or nowhere).
    pub fn spawn_wrapped(
        &mut self,
        label: &str,
        wrapper: &[String],
        env: &[(String, String)],
        bin: &Path,
        args: &[String],
        log: Option<&Path>,
    ) -> std::io::Result<u32> {
        self.spawn_scheduled(label, wrapper, env, bin, args, log, Sched::Inherit)
    }

    /// [`Procs::spawn_wrapped`] with the process's scheduling set before it runs
    /// (`echelon_runtime::priority`).
    #[allow(clippy::too_many_arguments)]
    pub fn spawn_scheduled(
        &mut self,
        label: &str,
        wrapper: &[String],
        env: &[(String, String)],
        bin: &Path,
        args: &[String],
        log: Option<&Path>,
        sched: Sched,
    ) -> std::io::Result<u32> {
        let mut cmd = match wrapper.split_first() {
            Some((first, rest)) => {
                let mut c = Command::new(first);
                c.args(rest).arg(bin);
                c
            }
            None => Command::new(bin),
        };
        cmd.args(args)
            .envs(env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null());
        echelon_runtime::priority::apply(&mut cmd, sched);
        match log {
            Some(p) => {
                let f = std::fs::File::create(p)?;
                cmd.stdout(f.try_clone()?).stderr(f);
            }
            None => {
                cmd.stdout(Stdio::null()).stderr(Stdio::null());
            }
        }
        let child = cmd.spawn().map_err(|e| {
            std::io::Error::new(e.kind(), format!("starting {}: {e}", bin.display()))
        })?;
        let pid = child.id();
        self.procs.push(Proc {
            label: label.to_string(),
            child,
        });
        Ok(pid)
    }

    /// Adopts a child started elsewhere.
    pub fn adopt(&mut self, label: &str, child: Child) {
        self.procs.push(Proc {
            label: label.to_string(),
            child,
        });
    }

    /// (label, pid) of every process.
    pub fn pids(&self) -> Vec<(String, u32)> {
        self.procs
            .iter()
            .map(|p| (p.label.clone(), p.child.id()))
            .collect()
    }

    /// Labels of the processes that have exited already.
    pub fn exited(&mut self) -> Vec<String> {
        self.procs
            .iter_mut()
            .filter_map(|p| match p.child.try_wait() {
                Ok(Some(st)) => Some(format!("{} ({st})", p.label)),
                _ => None,
            })
            .collect()
    }

    /// Labels and statuses of the processes that have exited with a failure (a non-zero
    /// status or a signal).
    pub fn exited_with_failure(&mut self) -> Vec<String> {
        self.procs
            .iter_mut()
            .filter_map(|p| match p.child.try_wait() {
                Ok(Some(st)) if !st.success() => Some(format!("{} ({st})", p.label)),
                _ => None,
            })
            .collect()
    }

    /// Waits up to `timeout` for the process labelled `label` to exit by itself; its status,
    /// or `None` if it still runs (or no process has that label).
    pub fn wait_one(&mut self, label: &str, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        let p = self.procs.iter_mut().find(|p| p.label == label)?;
        loop {
            if let Ok(Some(st)) = p.child.try_wait() {
                return Some(st);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits up to `timeout` for every process to exit by itself; true when all did.
    pub fn wait_all(&mut self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self
                .procs
                .iter_mut()
                .all(|p| matches!(p.child.try_wait(), Ok(Some(_))))
            {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGTERM to every running process, SIGKILL to those left after `grace`, reap all.
    pub fn stop_all(&mut self, grace: Duration) {
        for p in &mut self.procs {
            if matches!(p.child.try_wait(), Ok(None)) {
                signal(p.child.id(), libc::SIGTERM);
            }
        }
        let deadline = Instant::now() + grace;
        for p in &mut self.procs {
            loop {
                match p.child.try_wait() {
                    Ok(None) if Instant::now() < deadline => {
                        std::thread::sleep(Duration::from_millis(5))
                    }
                    Ok(None) => {
                        let _ = p.child.kill();
                        let _ = p.child.wait();
                        break;
                    }
                    _ => break,
                }
            }
        }
        self.procs.clear();
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        self.stop_all(Duration::from_secs(3));
    }
}

/// Pins the calling thread (the process, for a single-threaded one) to `cpu`.
pub fn pin_to(cpu: usize) -> std::io::Result<()> {
    echelon_runtime::placement::pin(&[cpu])
}

/// Lets the calling thread run on every CPU again.
pub fn unpin() -> std::io::Result<()> {
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    echelon_runtime::placement::pin(&(0..n).collect::<Vec<_>>())
}

/// CPU time (user + system) of a process so far, s, from `/proc/<pid>/stat`.
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    echelon_runtime::procfs::ProcStat::of(pid).map(|s| s.cpu_s())
}

/// Memory of a process from `/proc/<pid>/status`, KiB: (VmRSS, RssAnon, RssShmem).
pub fn memory_kib(pid: u32) -> Option<(u64, u64, u64)> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| -> u64 {
        s.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    Some((field("VmRSS:"), field("RssAnon:"), field("RssShmem:")))
}

/// Context switches of a process, summed over its threads (`/proc/<pid>/task/*/status`):
/// (voluntary, involuntary). A voluntary one is a wait that blocked: a wake-up it needed.
pub fn context_switches(pid: u32) -> Option<(u64, u64)> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).ok()?;
    let (mut voluntary, mut involuntary) = (0u64, 0u64);
    for t in tasks.flatten() {
        let Ok(s) = std::fs::read_to_string(t.path().join("status")) else {
            continue;
        };
        let field = |name: &str| -> u64 {
            s.lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
                .unwrap_or(0)
        };
        voluntary += field("voluntary_ctxt_switches:");
        involuntary += field("nonvoluntary_ctxt_switches:");
    }
    Some((voluntary, involuntary))
}

/// Busy and total jiffies of the whole machine from `/proc/stat` (for the load of others).
pub fn machine_jiffies() -> Option<(u64, u64)> {
    let s = std::fs::read_to_string("/proc/stat").ok()?;
    let line = s.lines().next()?;
    let v: Vec<u64> = line
        .split_whitespace()
        .skip(1)
        .filter_map(|x| x.parse().ok())
        .collect();
    let total: u64 = v.iter().take(8).sum();
    let idle = v.get(3).copied().unwrap_or(0) + v.get(4).copied().unwrap_or(0);
    Some((total - idle, total))
}

/// The whole machine's busy share between two [`machine_jiffies`] readings, % of one vCPU
/// (200 % is a 2-vCPU machine fully busy).
pub fn machine_busy_pct(before: (u64, u64), after: (u64, u64)) -> f64 {
    let busy = after.0.saturating_sub(before.0) as f64;
    let all = after.1.saturating_sub(before.1).max(1) as f64;
    let vcpus = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    100.0 * vcpus * busy / all
}

/// CPU time of a process so far, ns (`/proc/<pid>/schedstat`: time on a CPU, summed over its
/// threads; finer than the clock ticks of [`cpu_seconds`]).
pub fn cpu_ns(pid: u32) -> Option<u64> {
    std::fs::read_to_string(format!("/proc/{pid}/schedstat"))
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// A process's memory and threads from `/proc/<pid>/status`, KiB (threads: a count).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MemStatus {
    /// `VmRSS`: resident memory.
    pub rss_kib: u64,
    /// `RssAnon`: resident anonymous memory (heap, stacks).
    pub anon_kib: u64,
    /// `RssFile`: resident file-backed memory (the binary and its libraries).
    pub file_kib: u64,
    /// `RssShmem`: resident shared memory (the bus's segments in /dev/shm).
    pub shmem_kib: u64,
    /// `Threads`.
    pub threads: u64,
}

/// Parses the text of `/proc/<pid>/status` (missing fields are 0).
pub fn parse_mem_status(s: &str) -> MemStatus {
    let field = |name: &str| -> u64 {
        s.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    MemStatus {
        rss_kib: field("VmRSS:"),
        anon_kib: field("RssAnon:"),
        file_kib: field("RssFile:"),
        shmem_kib: field("RssShmem:"),
        threads: field("Threads:"),
    }
}

/// Memory and threads of a live process; `None` once it is gone.
pub fn mem_status(pid: u32) -> Option<MemStatus> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    Some(parse_mem_status(&s))
}

/// Open file descriptors of a process (entries of `/proc/<pid>/fd`); `None` if it is gone or
/// not ours to read.
pub fn open_fds(pid: u32) -> Option<usize> {
    Some(std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count())
}

/// The machine's load averages over 1, 5 and 15 minutes (`/proc/loadavg`).
pub fn loadavg() -> Option<[f64; 3]> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = s.split_whitespace().map(|v| v.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

/// Regular files (and sockets, and every other non-folder entry) under `dir`, recursively:
/// (count, sum of their lengths in bytes). (0, 0) when `dir` does not exist.
pub fn dir_footprint(dir: &Path) -> (usize, u64) {
    let (mut files, mut bytes) = (0usize, 0u64);
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            match e.file_type() {
                Ok(t) if t.is_dir() => todo.push(e.path()),
                Ok(_) => {
                    files += 1;
                    // a file may vanish between the listing and the stat (a port closing)
                    bytes += e.metadata().map_or(0, |m| m.len());
                }
                Err(_) => {}
            }
        }
    }
    (files, bytes)
}
