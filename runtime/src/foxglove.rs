//! The live Foxglove server (`echelon-foxglove`) from the launcher: `echelon foxglove` runs it
//! on a running swarm (it replaces the launcher's process), `echelon run --foxglove [ADDR]`
//! starts it beside the flight ([`LiveServer`]) and stops it at the end.
//!
//! Beside a flight it is no supervised process: it is outside the lockstep barrier (no
//! observer), nothing of the flight waits for it, and when it dies the launcher says so once and
//! flies on (its summary is the same with or without it; tested with SIGKILL).

use crate::exit::RunError;
use std::io::BufRead;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The server's default address (as `echelon-foxglove`'s).
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";
/// The server's binary.
pub const BINARY: &str = "echelon-foxglove";

/// `echelon foxglove`.
#[derive(Debug, Clone, clap::Args)]
pub struct FoxgloveArgs {
    /// The swarm to serve.
    #[arg(long)]
    pub swarm: String,
    /// The address to listen on, HOST:PORT (port 0: any free port, printed).
    #[arg(long, default_value = DEFAULT_LISTEN)]
    pub listen: String,
    /// Join the lockstep barrier as an observer under NAME (default foxglove); the clock must
    /// wait for it (`echelon run --observer NAME`).
    #[arg(long, value_name = "NAME", num_args = 0..=1, default_missing_value = "foxglove")]
    pub observer: Option<String>,
    /// The swarm's scenario (a file, or a built-in scenario's name), for the scene's formation
    /// links and the leader's path ahead.
    #[arg(long, value_name = "FILE|NAME")]
    pub scenario: Option<String>,
}

/// Checks `--foxglove`'s (or `--listen`'s) value: a socket address.
pub fn parse_listen(flag: &str, value: &str) -> Result<SocketAddr, RunError> {
    value.parse().map_err(|e| {
        RunError::Usage(format!(
            "{flag} {value:?}: not an address HOST:PORT such as {DEFAULT_LISTEN} ({e})"
        ))
    })
}

/// The folder of the launcher's binaries: `ECHELON_BIN_DIR`, else the launcher's own folder.
fn bin_dir() -> Result<PathBuf, RunError> {
    if let Some(d) = std::env::var_os("ECHELON_BIN_DIR") {
        return Ok(PathBuf::from(d));
    }
    let exe = std::env::current_exe().map_err(|e| RunError::failed("finding the launcher", e))?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

/// `echelon foxglove`: replaces this process with `echelon-foxglove` (its exit status is the
/// command's); returns only when it cannot be started.
pub fn exec(args: &FoxgloveArgs) -> Result<(), RunError> {
    use std::os::unix::process::CommandExt;
    parse_listen("--listen", &args.listen)?;
    let bin = bin_dir()?.join(BINARY);
    let mut cmd = Command::new(&bin);
    cmd.args(["--swarm", &args.swarm, "--listen", &args.listen]);
    if let Some(scenario) = &args.scenario {
        cmd.args(["--scenario", scenario]);
    }
    if let Some(name) = &args.observer {
        cmd.args(["--observer", name]);
    }
    let e = cmd.exec();
    Err(RunError::failed(&format!("starting {}", bin.display()), e))
}

/// A running `echelon-foxglove` beside a flight.
pub struct LiveServer {
    child: Child,
    /// Where it listens (the port it chose for port 0).
    pub url: String,
    log: PathBuf,
    /// Its exit, once seen.
    exited: Option<ExitStatus>,
}

impl LiveServer {
    /// Starts `<bins>/echelon-foxglove --swarm SWARM --listen ADDR --scenario SCENARIO`
    /// (standard error into `log`, `PR_SET_PDEATHSIG` SIGTERM) and waits (10 s at most) for its
    /// line saying where it listens.
    pub fn start(
        bins: &Path,
        swarm: &str,
        addr: SocketAddr,
        scenario: &Path,
        log: &Path,
    ) -> Result<Self, RunError> {
        let file = std::fs::File::create(log)
            .map_err(|e| RunError::failed(&format!("creating {}", log.display()), e))?;
        let bin = bins.join(BINARY);
        // No stdin, SIGTERM when the launcher dies: as every supervised child.
        let mut cmd = crate::supervisor::supervised(
            &bin,
            &[
                "--swarm".into(),
                swarm.into(),
                "--listen".into(),
                addr.to_string(),
                "--scenario".into(),
                scenario.display().to_string(),
            ],
        );
        cmd.stdout(Stdio::piped()).stderr(file);
        let mut child = cmd
            .spawn()
            .map_err(|e| RunError::failed(&format!("starting {}", bin.display()), e))?;
        let stdout = child.stdout.take();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            if let Some(out) = stdout {
                // Every line, so that the pipe stays drained.
                for line in std::io::BufReader::new(out).lines() {
                    let Ok(line) = line else { break };
                    let _ = tx.send(line);
                }
            }
        });
        let mut server = Self {
            child,
            url: String::new(),
            log: log.to_path_buf(),
            exited: None,
        };
        match rx.recv_timeout(Duration::from_secs(10)) {
            Ok(line) => {
                server.url = line
                    .split_whitespace()
                    .find(|w| w.starts_with("ws://"))
                    .unwrap_or_default()
                    .to_string();
                Ok(server)
            }
            Err(_) => {
                let status = server.stop(Duration::from_secs(1));
                let said = std::fs::read_to_string(log).unwrap_or_default();
                Err(RunError::Failed(format!(
                    "--foxglove {addr}: {BINARY} did not start ({}): {}",
                    status.map_or_else(|| "no exit status".into(), |s| s.to_string()),
                    said.trim()
                )))
            }
        }
    }

    /// Its pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Once, when it has exited since the last call: a line saying so (the flight goes on).
    pub fn poll(&mut self) -> Option<String> {
        if self.exited.is_some() {
            return None;
        }
        let status = self.child.try_wait().ok().flatten()?;
        self.exited = Some(status);
        Some(format!(
            "the Foxglove server (pid {}) exited: {status}; the flight goes on without it (see {})",
            self.child.id(),
            self.log.display()
        ))
    }

    /// SIGTERM, then SIGKILL after `grace`; reaps it. Its exit status (`None` if it could not be
    /// read).
    pub fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        if let Some(s) = self.exited {
            return Some(s);
        }
        // SAFETY: kill(2) on our own child, not yet reaped.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGTERM);
        }
        let deadline = Instant::now() + grace;
        loop {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.exited = Some(s);
                return Some(s);
            }
            if Instant::now() >= deadline {
                let _ = self.child.kill();
                self.exited = self.child.wait().ok();
                return self.exited;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(2));
    }
}
