//! Errors of the processes and their exit codes, in one place.

use std::process::ExitCode;

use echelon_bus::say;
use echelon_core::scenario::ScenarioError;

/// Why a process stopped with an error.
#[derive(Debug)]
pub enum RunError {
    /// The arguments are wrong (exit 2).
    Usage(String),
    /// The scenario, or a flag that sets one of its fields, is wrong (exit 2).
    Scenario(ScenarioError),
    /// Something failed while running (exit 1).
    Failed(String),
    /// Something failed while running because of `source` (exit 1): what was being done, and
    /// the error that stopped it, kept as [`std::error::Error::source`].
    FailedBecause {
        /// What was being done ("opening the bus").
        context: String,
        /// The error that stopped it.
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// The flight went to its end but its recording stopped early (a full disk, a write error)
    /// (exit 5): when and why.
    RecordingStopped(String),
    /// A name this process must own is held by another live process (exit 3): a second
    /// launcher on a swarm name, a second brain, plant, mocap emulator or recorder
    /// ([`echelon_bus::Claim`]).
    NameHeld(echelon_bus::ClaimError),
    /// A supervised process failed for good (no restart left under the scenario's
    /// `[supervision]` policy), or the run could no longer progress (exit 4): the processes,
    /// with their last exit status and log file, or why the run stopped.
    FailedForGood(String),
    /// Standard output's reader closed it (`| head`): the command ends quietly, exit 0
    /// ([`crate::output`]).
    OutputClosed,
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Usage(m)
            | Self::Failed(m)
            | Self::RecordingStopped(m)
            | Self::FailedForGood(m) => f.write_str(m),
            Self::Scenario(e) => e.fmt(f),
            Self::NameHeld(e) => e.fmt(f),
            Self::FailedBecause { context, source } => write!(f, "{context}: {source}"),
            Self::OutputClosed => f.write_str("standard output was closed by its reader"),
        }
    }
}

impl std::error::Error for RunError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Scenario(e) => Some(e),
            Self::NameHeld(e) => Some(e),
            Self::FailedBecause { source, .. } => Some(source.as_ref()),
            Self::Usage(_)
            | Self::Failed(_)
            | Self::RecordingStopped(_)
            | Self::FailedForGood(_)
            | Self::OutputClosed => None,
        }
    }
}

impl From<ScenarioError> for RunError {
    fn from(e: ScenarioError) -> Self {
        Self::Scenario(e)
    }
}

impl RunError {
    /// A runtime failure with context.
    pub fn failed(context: &str, e: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::FailedBecause {
            context: context.to_string(),
            source: Box::new(e),
        }
    }
}

/// Maps a run's result to the process exit code, printing the error, and says how many log
/// lines could not be written, if any ([`echelon_bus::diagnostics::report_dropped`]).
pub fn report(program: &str, result: Result<(), RunError>) -> ExitCode {
    let code = match result {
        Ok(()) | Err(RunError::OutputClosed) => ExitCode::SUCCESS,
        Err(e @ (RunError::Usage(_) | RunError::Scenario(_))) => {
            say!("{program}: error: {e}");
            ExitCode::from(2)
        }
        Err(RunError::NameHeld(e)) => {
            say!("{program}: {e}");
            ExitCode::from(3)
        }
        Err(e @ (RunError::Failed(_) | RunError::FailedBecause { .. })) => {
            say!("{program}: error: {e}");
            ExitCode::from(1)
        }
        Err(e @ RunError::FailedForGood(_)) => {
            say!("{program}: error: {e}");
            ExitCode::from(4)
        }
        Err(e @ RunError::RecordingStopped(_)) => {
            say!("{program}: error: {e}");
            ExitCode::from(5)
        }
    };
    echelon_bus::diagnostics::report_dropped();
    code
}

#[cfg(test)]
mod tests {
    use super::RunError;
    use std::error::Error;

    #[test]
    fn a_failure_keeps_its_cause_as_source_and_says_both() {
        let io = std::io::Error::new(std::io::ErrorKind::StorageFull, "disk full");
        let e = RunError::failed("writing the summary", io);
        assert_eq!(e.to_string(), "writing the summary: disk full");
        let cause = e
            .source()
            .and_then(|c| c.downcast_ref::<std::io::Error>())
            .expect("the io error as source()");
        assert_eq!(cause.kind(), std::io::ErrorKind::StorageFull);
    }
}
