//! Clean shutdown on SIGINT and SIGTERM: a flag that the loops poll. iceoryx2's own handlers are
//! disabled (the bus builds nodes and wait sets with `SignalHandlingMode::Disabled`), so a blocked
//! wait returns `Interrupted` when a signal arrives and the loop sees the flag.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set when SIGINT or SIGTERM arrived.
#[derive(Debug, Clone)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// Installs the handlers.
    pub fn install() -> std::io::Result<Self> {
        echelon_bus::private_files();
        echelon_bus::prepare_signal_handling();
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(sig, Arc::clone(&flag))?;
        }
        Ok(Self(flag))
    }

    /// A flag no signal sets (tests).
    pub fn never() -> Self {
        Self(Arc::new(AtomicBool::new(false)))
    }

    /// Whether to stop.
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Asks to stop.
    pub fn set(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Sends signal `sig` to process `pid` (kill(2)): the one place Echelon signals another process
/// (the supervisor its children, `echelon inject` a claim's holder). The caller names the
/// process: a pid it spawned and has not reaped, or one a claim file holds under its lock.
pub fn send(pid: u32, sig: i32) -> std::io::Result<()> {
    let p = libc::pid_t::try_from(pid).map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("pid {pid} is out of range"),
        )
    })?;
    // SAFETY: kill(2) has no memory effects; the pid is the caller's (see above).
    if unsafe { libc::kill(p, sig) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}
