//! Errors of the processes and their exit codes, in one place.

use std::process::ExitCode;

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
    /// Standard output's reader closed it (`| head`): the command ends quietly, exit 0
    /// ([`crate::output`]).
    OutputClosed,
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Usage(m) | Self::Failed(m) => f.write_str(m),
            Self::Scenario(e) => e.fmt(f),
            Self::OutputClosed => f.write_str("standard output was closed by its reader"),
        }
    }
}

impl std::error::Error for RunError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Scenario(e) => Some(e),
            Self::Usage(_) | Self::Failed(_) | Self::OutputClosed => None,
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
    pub fn failed(context: &str, e: impl std::fmt::Display) -> Self {
        Self::Failed(format!("{context}: {e}"))
    }
}

/// Maps a run's result to the process exit code, printing the error.
pub fn report(program: &str, result: Result<(), RunError>) -> ExitCode {
    match result {
        Ok(()) | Err(RunError::OutputClosed) => ExitCode::SUCCESS,
        Err(e @ (RunError::Usage(_) | RunError::Scenario(_))) => {
            eprintln!("{program}: error: {e}");
            ExitCode::from(2)
        }
        Err(RunError::Failed(m)) => {
            eprintln!("{program}: error: {m}");
            ExitCode::from(1)
        }
    }
}
