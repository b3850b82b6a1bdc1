//! Scheduling priorities of a swarm's processes: the mocap above the brains above the plants.
//!
//! In real time a frame is a burst: the mocap publishes every pose at once, every brain wakes,
//! and the plants wake on the commands. Under the default scheduler every process of the burst
//! has the same weight, and the mocap, whose lateness delays the next frame of every vehicle,
//! can wait behind hundreds of them. [`Priorities::Fifo`] makes the mocap, the brains and the
//! plants `SCHED_FIFO` at 3, 2 and 1 (above every `SCHED_OTHER` process and kernel thread, below
//! the kernel's threaded interrupt handlers at `SCHED_FIFO` 50 and a real-time program that uses
//! the usual priorities): a woken mocap runs at once, a brain before any plant.
//! Everything else (the launcher, the recorder, the bridge, the shell) stays at the default, and
//! the kernel's real-time throttling (`/proc/sys/kernel/sched_rt_runtime_us`, 95 % of each
//! second by default) keeps the machine's other work alive even if a swarm process spun.
//! Where `SCHED_FIFO` is not permitted (no root, no `CAP_SYS_NICE`, no `RLIMIT_RTPRIO`) it falls
//! back to [`Priorities::Nice`], which only lowers: mocap nice 0, brains 1, plants 2, always
//! permitted.
//!
//! `SCHED_FIFO` is refused for swarms of more than [`FIFO_MAX_VEHICLES`] vehicles: at 256
//! (289 processes, 8 airframes per plant process) their start-up never ended (measured
//! 2026-12-21: load 448, most processes in uninterruptible sleep, 75 % system time, no frame
//! after 10 minutes, until they were set back to `SCHED_OTHER` by hand), the start-up's retries
//! and file-system work starving what they wait for.
//!
//! The policy is set in the child between `fork` and `exec`, so it holds for every thread the
//! process starts, from its first instruction.

use echelon_core::supervision::ProcessKind;
use std::process::Command;

/// The largest swarm that [`Priorities::Fifo`] is given to (see the module doc).
pub const FIFO_MAX_VEHICLES: usize = 64;

/// How a swarm's processes are scheduled (`--priorities`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Priorities {
    /// Every process at the default (`SCHED_OTHER`, nice 0).
    #[default]
    Off,
    /// Mocap, brains, plants at nice 0, 1, 2 (lowering only, always permitted).
    Nice,
    /// Mocap, brains, plants at `SCHED_FIFO` 3, 2, 1 where permitted, else as `nice`.
    Fifo,
}

/// What one process gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Sched {
    /// Left as it is inherited.
    #[default]
    Inherit,
    /// `SCHED_FIFO` at this priority.
    Fifo(i32),
    /// `SCHED_OTHER` at this nice value.
    Nice(i32),
}

impl Priorities {
    /// The policies as this process may give them: `Fifo` falls back to `Nice` where
    /// `SCHED_FIFO` is refused ([`fifo_permitted`]). Returns the policies in effect and, when it
    /// fell back, why (to be said once).
    pub fn resolve(self) -> (Priorities, Option<String>) {
        match self {
            Self::Fifo => match fifo_permitted() {
                Ok(()) => (Self::Fifo, None),
                Err(e) => (
                    Self::Nice,
                    Some(format!(
                        "--priorities fifo: SCHED_FIFO is not permitted here ({e}); the mocap, brains and plants run at nice 0, 1 and 2 instead"
                    )),
                ),
            },
            p => (p, None),
        }
    }

    /// Refuses `Fifo` for a swarm of more than [`FIFO_MAX_VEHICLES`] vehicles, with why.
    pub fn check(self, vehicles: usize) -> Result<(), String> {
        if self == Self::Fifo && vehicles > FIFO_MAX_VEHICLES {
            return Err(format!(
                "--priorities fifo: {vehicles} vehicles is more than {FIFO_MAX_VEHICLES}; the start-up of a 256-vehicle SCHED_FIFO swarm starved the machine (measured: runtime/src/priority.rs), so it is given to at most {FIFO_MAX_VEHICLES} (use --priorities nice)"
            ));
        }
        Ok(())
    }

    /// What a process of `kind` gets (the kinds outside the frame's chain: [`Sched::Inherit`]).
    pub fn of(self, kind: ProcessKind) -> Sched {
        let rank = match kind {
            ProcessKind::Mocap => 3,
            ProcessKind::Brain => 2,
            ProcessKind::Plant => 1,
            ProcessKind::Recorder | ProcessKind::Bridge => return Sched::Inherit,
        };
        match self {
            Self::Off => Sched::Inherit,
            Self::Fifo => Sched::Fifo(rank),
            Self::Nice => Sched::Nice(3 - rank),
        }
    }
}

/// Whether this process may give `SCHED_FIFO`: tried on a thread of its own, which then ends
/// (so the calling process's own scheduling is never touched).
pub fn fifo_permitted() -> std::io::Result<()> {
    std::thread::spawn(|| {
        let param = libc::sched_param { sched_priority: 1 };
        // SAFETY: sets the scheduling of this short-lived thread only, with a valid param.
        let rc =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::from_raw_os_error(rc))
        }
    })
    .join()
    .unwrap_or_else(|_| Err(std::io::Error::other("the probe thread panicked")))
}

/// Makes `cmd`'s process start with `sched` (set between `fork` and `exec`). A refusal there
/// (the permission changed since [`Priorities::resolve`]) fails the spawn with its error.
pub fn apply(cmd: &mut Command, sched: Sched) {
    use std::os::unix::process::CommandExt;
    match sched {
        Sched::Inherit => {}
        Sched::Fifo(priority) => {
            // SAFETY: sched_setscheduler is async-signal-safe and acts on the child itself.
            unsafe {
                cmd.pre_exec(move || {
                    let param = libc::sched_param {
                        sched_priority: priority,
                    };
                    if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    Ok(())
                });
            }
        }
        Sched::Nice(nice) => {
            // SAFETY: setpriority is async-signal-safe and acts on the child itself.
            unsafe {
                cmd.pre_exec(move || {
                    if libc::setpriority(libc::PRIO_PROCESS, 0, nice) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    Ok(())
                });
            }
        }
    }
}

/// The scheduling policy and nice value of process `pid` (`None` if it cannot be read): for a
/// check that a child got what it was given.
pub fn of_process(pid: u32) -> Option<Sched> {
    let pid = pid as libc::pid_t;
    // SAFETY: plain queries of another process's scheduling; `param` is a valid out-pointer.
    unsafe {
        let policy = libc::sched_getscheduler(pid);
        if policy < 0 {
            return None;
        }
        if policy == libc::SCHED_FIFO {
            let mut param = libc::sched_param { sched_priority: 0 };
            if libc::sched_getparam(pid, &mut param) != 0 {
                return None;
            }
            return Some(Sched::Fifo(param.sched_priority));
        }
        *libc::__errno_location() = 0;
        let nice = libc::getpriority(libc::PRIO_PROCESS, pid as libc::id_t);
        if nice == -1 && *libc::__errno_location() != 0 {
            return None;
        }
        Some(Sched::Nice(nice))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_mocap_above_brains_above_plants() {
        use ProcessKind::*;
        assert_eq!(Priorities::Fifo.of(Mocap), Sched::Fifo(3));
        assert_eq!(Priorities::Fifo.of(Brain), Sched::Fifo(2));
        assert_eq!(Priorities::Fifo.of(Plant), Sched::Fifo(1));
        assert_eq!(Priorities::Nice.of(Mocap), Sched::Nice(0));
        assert_eq!(Priorities::Nice.of(Brain), Sched::Nice(1));
        assert_eq!(Priorities::Nice.of(Plant), Sched::Nice(2));
        for p in [Priorities::Off, Priorities::Nice, Priorities::Fifo] {
            assert_eq!(p.of(Recorder), Sched::Inherit);
            assert_eq!(p.of(Bridge), Sched::Inherit);
        }
        assert_eq!(Priorities::Off.of(Mocap), Sched::Inherit);
        assert!(Priorities::Fifo.check(FIFO_MAX_VEHICLES).is_ok());
        let e = Priorities::Fifo
            .check(FIFO_MAX_VEHICLES + 1)
            .expect_err("fifo above the limit");
        assert!(e.contains("65 vehicles is more than 64"), "{e}");
        assert!(Priorities::Nice.check(1024).is_ok());
        assert!(Priorities::Off.check(1024).is_ok());
    }

    /// The policy a `sleep` started with `sched` has, read back from outside.
    fn policy_of_a_child_given(sched: Sched) -> Option<Sched> {
        let mut cmd = Command::new("sleep");
        cmd.arg("5");
        apply(&mut cmd, sched);
        let mut child = cmd.spawn().expect("sleep");
        let got = of_process(child.id());
        let _ = child.kill();
        let _ = child.wait();
        got
    }

    #[test]
    fn a_child_starts_with_its_policy() {
        assert_eq!(
            policy_of_a_child_given(Sched::Nice(2)),
            Some(Sched::Nice(2))
        );
        let (p, why) = Priorities::Fifo.resolve();
        match p {
            Priorities::Fifo => {
                assert!(why.is_none());
                assert_eq!(
                    policy_of_a_child_given(Sched::Fifo(1)),
                    Some(Sched::Fifo(1))
                );
            }
            Priorities::Nice => assert!(why.is_some_and(|w| w.contains("not permitted"))),
            Priorities::Off => panic!("fifo resolved to off"),
        }
    }
}
