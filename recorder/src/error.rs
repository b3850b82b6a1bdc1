//! The errors of writing, reading, plotting and exporting recordings.

use std::fmt;
use std::path::PathBuf;

/// Why writing, reading, plotting or exporting a recording failed.
#[derive(Debug)]
pub enum RecordingError {
    /// A file could not be created, read or written.
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The `mcap` crate refused to write or read.
    Mcap {
        /// The file.
        path: PathBuf,
        /// What `mcap` said.
        source: mcap::McapError,
    },
    /// The file is not an MCAP file at all (no readable header).
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What `mcap` said.
        reason: String,
    },
    /// The scenario could not be loaded or is invalid.
    Scenario(String),
    /// The recording lacks what the operation needs (e.g. no vehicle at all).
    Empty(String),
    /// A figure could not be drawn.
    Plot {
        /// The figure file.
        path: PathBuf,
        /// What plotters said.
        reason: String,
    },
    /// A bug: an internal invariant did not hold.
    Internal(String),
    /// The recorder's observer name could not be claimed: another live recorder holds it
    /// ([`echelon_bus::ClaimError::Held`]), or its claim file could not be made.
    Claim(echelon_bus::ClaimError),
}

impl fmt::Display for RecordingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { path, source } => write!(f, "{}: {source}", path.display()),
            // mcap's I/O error does not show its cause ("I/O error from writing, or reading a
            // compression stream"): the OS's words are what the user needs (a full disk).
            Self::Mcap {
                path,
                source: mcap::McapError::Io(e),
            } => write!(f, "{}: {e}", path.display()),
            Self::Mcap { path, source } => write!(f, "{}: mcap: {source}", path.display()),
            Self::NotMcap { path, reason } => {
                write!(f, "{}: not an MCAP recording: {reason}", path.display())
            }
            Self::Scenario(e) => write!(f, "scenario: {e}"),
            Self::Empty(what) => write!(f, "nothing to work on: {what}"),
            Self::Plot { path, reason } => {
                write!(f, "cannot draw {}: {reason}", path.display())
            }
            Self::Internal(e) => write!(f, "internal error: {e}"),
            Self::Claim(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for RecordingError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { source, .. } => Some(source),
            Self::Mcap { source, .. } => Some(source),
            Self::Claim(e) => Some(e),
            _ => None,
        }
    }
}
