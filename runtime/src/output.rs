//! A command's results on standard output, ending quietly when the reader goes away.
//!
//! `println!` panics when standard output is a pipe whose reader has closed it (`echelon watch
//! --once | head -n 3`: `head` exits, the next line gets EPIPE), and a panic is exit status 101
//! with a backtrace, which a `set -o pipefail` script takes for a failure. Every Echelon command
//! writes its results through [`out!`](crate::out) and [`outln!`](crate::outln) instead: a closed
//! pipe becomes [`RunError::OutputClosed`], which [`crate::exit::report`] turns into a quiet exit
//! with status 0, as coreutils' and ripgrep's tools do; any other write error is a failure that
//! says what could not be written.

use std::io::Write;

use crate::exit::RunError;

/// Writes `args` to standard output and flushes it; a closed pipe is
/// [`RunError::OutputClosed`].
pub fn write_out(args: std::fmt::Arguments<'_>) -> Result<(), RunError> {
    let mut out = std::io::stdout().lock();
    out.write_fmt(args)
        .and_then(|()| out.flush())
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::BrokenPipe => RunError::OutputClosed,
            _ => RunError::failed("writing to standard output", e),
        })
}

/// `print!` that returns `Result<(), RunError>` instead of panicking ([`write_out`]).
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::output::write_out(format_args!($($arg)*))
    };
}

/// `println!` that returns `Result<(), RunError>` instead of panicking ([`write_out`]).
#[macro_export]
macro_rules! outln {
    () => {
        $crate::output::write_out(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::output::write_out(format_args!("{}\n", format_args!($($arg)*)))
    };
}
