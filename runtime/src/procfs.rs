//! One reader of `/proc/<pid>/stat` (proc(5)) for everything that looks at a process from
//! outside: the supervisor (is it stopped, a zombie), `echelon inject` (is it still running), the
//! benchmarks (its CPU time) and the tests (its parent, whether it is alive).
//!
//! ```
//! use echelon_runtime::procfs::ProcStat;
//!
//! let me = ProcStat::of(std::process::id()).expect("this process");
//! assert!(me.is_running());
//! assert_eq!(me.ppid, std::os::unix::process::parent_id());
//! assert!(ProcStat::of(u32::MAX).is_none());
//! ```

/// The fields of `/proc/<pid>/stat` that Echelon reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProcStat {
    /// The state letter: `R` running, `S` sleeping, `D` in an uninterruptible wait, `T` stopped
    /// (SIGSTOP), `t` stopped by a tracer, `Z` a zombie, `X` dead.
    pub state: char,
    /// The parent's process id.
    pub ppid: u32,
    /// CPU time in user mode, clock ticks (`sysconf(_SC_CLK_TCK)` per second).
    pub utime_ticks: u64,
    /// CPU time in kernel mode, clock ticks.
    pub stime_ticks: u64,
}

impl ProcStat {
    /// Reads process `pid`'s stat; `None` when there is no such process (or it cannot be read).
    pub fn of(pid: u32) -> Option<ProcStat> {
        let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
        Self::parse(&text)
    }

    /// Parses the text of a stat file. The command name, in parentheses, may hold spaces and
    /// parentheses itself: the fields are read after the last `)`.
    pub fn parse(text: &str) -> Option<ProcStat> {
        let rest = &text[text.rfind(')')? + 1..];
        let fields: Vec<&str> = rest.split_whitespace().collect();
        // `fields[0]` is stat(5)'s field 3 (state): ppid is field 4, utime 14, stime 15.
        Some(ProcStat {
            state: fields.first()?.chars().next()?,
            ppid: fields.get(1)?.parse().ok()?,
            utime_ticks: fields.get(11)?.parse().ok()?,
            stime_ticks: fields.get(12)?.parse().ok()?,
        })
    }

    /// Not a zombie and not dead (a stopped process is running in this sense).
    pub fn is_running(&self) -> bool {
        !matches!(self.state, 'Z' | 'X')
    }

    /// Stopped by a signal (SIGSTOP, `T`) or a tracer (`t`).
    pub fn is_stopped(&self) -> bool {
        matches!(self.state, 'T' | 't')
    }

    /// CPU time (user + system) so far, s.
    pub fn cpu_s(&self) -> f64 {
        // SAFETY: sysconf has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
        (self.utime_ticks + self.stime_ticks) as f64 / if hz > 0.0 { hz } else { 100.0 }
    }
}

/// Whether process `pid` exists and is not a zombie.
pub fn is_running(pid: u32) -> bool {
    ProcStat::of(pid).is_some_and(|s| s.is_running())
}

#[cfg(test)]
mod tests {
    use super::ProcStat;

    #[test]
    fn a_command_name_with_spaces_and_parentheses_is_skipped() {
        let text = "4242 (a (weird) name) T 17 4242 4242 0 -1 4194560 100 0 0 0 250 31 0 0 20 0 \
                    1 0 1234 1000 100 18446744073709551615";
        let s = ProcStat::parse(text).unwrap();
        assert_eq!(
            s,
            ProcStat {
                state: 'T',
                ppid: 17,
                utime_ticks: 250,
                stime_ticks: 31
            }
        );
        assert!(s.is_stopped() && s.is_running());
        assert!(ProcStat::parse("12 (x) Z 1").is_none(), "too short");
        assert!(
            !ProcStat::parse("12 (x) Z 1 0 0 0 0 0 0 0 0 0 5 6")
                .unwrap()
                .is_running()
        );
    }
}
