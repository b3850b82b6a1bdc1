//! Errors of the processes and their exit codes, in one place.

use std::process::ExitCode;

/// Why a process stopped with an error.
#[derive(Debug)]
pub enum RunError {
    /// The arguments or the scenario are wrong (exit 2).
    Usage(String),
    /// Something failed while running (exit 1).
    Failed(String),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Usage(m) | Self::Failed(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for RunError {}

impl RunError {
    /// A runtime failure with context.
    pub fn failed(context: &str, e: impl std::fmt::Display) -> Self {
        Self::Failed(format!("{context}: {e}"))
    }
}

/// Maps a run's result to the process exit code, printing the error.
pub fn report(program: &str, result: Result<(), RunError>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(RunError::Usage(m)) => {
            eprintln!("{program}: error: {m}");
            ExitCode::from(2)
        }
        Err(RunError::Failed(m)) => {
            eprintln!("{program}: error: {m}");
            ExitCode::from(1)
        }
    }
}
