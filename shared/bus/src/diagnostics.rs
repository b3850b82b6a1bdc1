//! A process's diagnostics on standard error, never fatal: [`say!`](crate::say) and
//! [`say_part!`](crate::say_part).
//!
//! `eprintln!` panics when standard error cannot be written: a full disk under the log file
//! (ENOSPC), an I/O error (EIO), a pipe whose reader is gone (EPIPE). A panic is exit status 101,
//! and on a full disk every brain, the mocap and the recorder of a flight died of their own log
//! lines. Every Echelon process writes its diagnostics through `say!` instead: a line that cannot
//! be written is dropped and counted (process-wide), the process flies on, and it says so once,
//! in one line `<program>: N log lines could not be written: <reason>`: in front of the next
//! line that can be written again, or at exit ([`report_dropped`], which every Echelon binary
//! calls last) for lines dropped since.
//!
//! It lives here, below the runtime and the recorder, because both use it (the runtime
//! re-exports the macros as `echelon_runtime::say!`). Results on standard output go through the
//! runtime's `out!` instead, which returns the error: a command whose output cannot be written
//! has failed, a process whose log cannot be written has not.
//!
//! ```
//! use echelon_bus::say;
//!
//! say!("mocap-emulator: plant {:?} silent: dropped from the barrier", "f1");
//! // With standard error writable, nothing was dropped.
//! assert_eq!(echelon_bus::diagnostics::dropped_lines(), 0);
//! ```

use std::fmt;
use std::io::Write;
use std::sync::{Mutex, OnceLock, PoisonError};

/// The bookkeeping of lines that could not be written, and the writing itself
/// ([`DropCount::write`]); the process-wide one behind [`say!`](crate::say) is private, a test
/// can keep its own.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DropCount {
    /// Dropped since the last notice was written.
    unreported: u64,
    /// Dropped in all.
    total: u64,
    /// What the first write of the current run of failures said.
    reason: Option<String>,
}

impl DropCount {
    /// Nothing dropped yet.
    pub const fn new() -> Self {
        Self {
            unreported: 0,
            total: 0,
            reason: None,
        }
    }

    /// Lines dropped in all.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Lines dropped whose loss was not said yet.
    pub fn unreported(&self) -> u64 {
        self.unreported
    }

    /// The line that says what was dropped (`"<program>: 3 log lines could not be written: No
    /// space left on device (os error 28)\n"`), or `None` when nothing unreported was.
    pub fn notice(&self, program: &str) -> Option<String> {
        if self.unreported == 0 {
            return None;
        }
        let n = self.unreported;
        Some(format!(
            "{program}: {n} log {} could not be written: {}\n",
            if n == 1 { "line" } else { "lines" },
            self.reason.as_deref().unwrap_or("unknown error")
        ))
    }

    /// Writes `text` to `sink` in one `write_all` (and a flush), preceded by the
    /// [notice](Self::notice) of what was dropped before, if anything was. Returns whether it
    /// was written; when not, counts it as dropped. Never panics.
    pub fn write(&mut self, sink: &mut impl Write, program: &str, text: &str) -> bool {
        let notice = self.notice(program);
        let result = match &notice {
            Some(n) => sink.write_all(format!("{n}{text}").as_bytes()),
            None => sink.write_all(text.as_bytes()),
        }
        .and_then(|()| sink.flush());
        match result {
            Ok(()) => {
                self.unreported = 0;
                self.reason = None;
                true
            }
            Err(e) => {
                self.unreported += 1;
                self.total += 1;
                self.reason.get_or_insert_with(|| e.to_string());
                false
            }
        }
    }

    /// Writes only the notice of what was dropped, if anything was (at exit). Returns whether
    /// nothing is left unreported.
    pub fn write_notice(&mut self, sink: &mut impl Write, program: &str) -> bool {
        let Some(n) = self.notice(program) else {
            return true;
        };
        match sink.write_all(n.as_bytes()).and_then(|()| sink.flush()) {
            Ok(()) => {
                self.unreported = 0;
                self.reason = None;
                true
            }
            Err(_) => false,
        }
    }
}

/// The process-wide count behind [`say!`](crate::say).
static DROPPED: Mutex<DropCount> = Mutex::new(DropCount::new());

/// This program's name, as its notices say it (the executable's file name).
pub fn program() -> &'static str {
    static NAME: OnceLock<String> = OnceLock::new();
    NAME.get_or_init(|| {
        std::env::args_os()
            .next()
            .and_then(|a| {
                std::path::Path::new(&a)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
            })
            .unwrap_or_else(|| "echelon".to_string())
    })
}

fn say_text(text: &str) {
    // A poisoned lock only means another thread panicked while holding it: the count is still
    // good enough to go on with.
    let mut dropped = DROPPED.lock().unwrap_or_else(PoisonError::into_inner);
    dropped.write(&mut std::io::stderr().lock(), program(), text);
}

/// Writes one line (`args` and a newline) to standard error; what cannot be written is counted
/// (module doc). What [`say!`](crate::say) calls.
pub fn say_line(args: fmt::Arguments<'_>) {
    say_text(&format!("{args}\n"));
}

/// Writes `args` to standard error without a newline (a status line redrawn with `\r`); what
/// cannot be written is counted as a line. What [`say_part!`](crate::say_part) calls.
pub fn say_partial(args: fmt::Arguments<'_>) {
    say_text(&fmt::format(args));
}

/// Lines this process could not write to standard error so far.
pub fn dropped_lines() -> u64 {
    DROPPED
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .total()
}

/// At exit: says how many lines could not be written since the last notice, if any, in one
/// line (tried once: standard error may still fail).
pub fn report_dropped() {
    let mut dropped = DROPPED.lock().unwrap_or_else(PoisonError::into_inner);
    dropped.write_notice(&mut std::io::stderr().lock(), program());
}

/// `eprintln!` that never panics: a line on standard error, or, when it cannot be written, a
/// dropped line counted and reported later ([`crate::diagnostics`]).
#[macro_export]
macro_rules! say {
    () => {
        $crate::diagnostics::say_line(format_args!(""))
    };
    ($($arg:tt)*) => {
        $crate::diagnostics::say_line(format_args!($($arg)*))
    };
}

/// `eprint!` that never panics (no newline), as [`say!`](crate::say).
#[macro_export]
macro_rules! say_part {
    ($($arg:tt)*) => {
        $crate::diagnostics::say_partial(format_args!($($arg)*))
    };
}

#[cfg(test)]
mod tests {
    use super::DropCount;
    use std::io::{self, Write};

    /// A sink that fails every write with `kind` while `failing`, else keeps what it gets.
    struct Sink {
        failing: Option<io::ErrorKind>,
        got: Vec<u8>,
    }

    impl Write for Sink {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            match self.failing {
                Some(k) => Err(io::Error::from(k)),
                None => {
                    self.got.extend_from_slice(buf);
                    Ok(buf.len())
                }
            }
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_failing_sink_drops_and_counts_then_the_next_written_line_says_so_once() {
        let mut d = DropCount::new();
        let mut s = Sink {
            failing: Some(io::ErrorKind::StorageFull),
            got: Vec::new(),
        };
        assert!(!d.write(&mut s, "p", "one\n"));
        assert!(!d.write(&mut s, "p", "two\n"));
        assert!(!d.write(&mut s, "p", "three\n"));
        assert_eq!((d.total(), d.unreported()), (3, 3));
        s.failing = None;
        assert!(d.write(&mut s, "p", "four\n"));
        assert!(d.write(&mut s, "p", "five\n"));
        let text = String::from_utf8(s.got.clone()).expect("utf-8");
        let reason = io::Error::from(io::ErrorKind::StorageFull).to_string();
        assert_eq!(
            text,
            format!("p: 3 log lines could not be written: {reason}\nfour\nfive\n")
        );
        assert_eq!((d.total(), d.unreported()), (3, 0));
        // At exit nothing is left to say.
        assert!(d.write_notice(&mut s, "p"));
        assert_eq!(s.got.len(), text.len());
    }

    #[test]
    fn the_exit_notice_names_one_line_and_the_first_reason() {
        let mut d = DropCount::new();
        let mut s = Sink {
            failing: Some(io::ErrorKind::BrokenPipe),
            got: Vec::new(),
        };
        assert!(!d.write(&mut s, "p", "lost\n"));
        // Still failing at exit: the notice is tried, nothing panics, it stays unreported.
        assert!(!d.write_notice(&mut s, "p"));
        s.failing = Some(io::ErrorKind::Other);
        assert!(!d.write(&mut s, "p", "lost too\n"));
        s.failing = None;
        assert!(d.write_notice(&mut s, "p"));
        let reason = io::Error::from(io::ErrorKind::BrokenPipe).to_string();
        assert_eq!(
            String::from_utf8(s.got).expect("utf-8"),
            format!("p: 2 log lines could not be written: {reason}\n")
        );
        assert_eq!(d.unreported(), 0);
        assert_eq!(d.notice("p"), None);
    }

    #[test]
    fn one_dropped_line_is_singular() {
        let mut d = DropCount::new();
        let mut s = Sink {
            failing: Some(io::ErrorKind::StorageFull),
            got: Vec::new(),
        };
        d.write(&mut s, "plant-proc", "x\n");
        let n = d.notice("plant-proc").expect("a notice");
        assert!(
            n.starts_with("plant-proc: 1 log line could not be written: "),
            "{n}"
        );
    }
}
