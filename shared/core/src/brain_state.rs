//! The states of a brain's state machine ([`crate::brain`]), with the byte each one has on the
//! wire (`Status::state` in the messages crate): the discriminants are part of the message
//! layout and never change meaning.

use core::fmt;

/// A brain's state machine state (`Status::state`).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum BrainState {
    /// Waiting for its leader (and its own first poses).
    #[default]
    Waiting = 0,
    /// Near its initial reference (Section 2.6), ready for the trigger (35).
    Ready = 1,
    /// Flying the formation.
    Formation = 2,
    /// Leader lost: hovering where it is.
    Hold = 3,
    /// Leader back: re-initialising as in Section 2.6.
    Rejoin = 4,
    /// Landing.
    Landing = 5,
    /// Failed (unrecoverable); see the process log.
    Failed = 6,
    /// A successor whose leader was lost: it leads the lost leader's other followers, flying on
    /// along the lost leader's last observed motion ([`crate::handover`]).
    Leading = 7,
}

impl BrainState {
    /// Lower-case name, as the launcher shows it.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Waiting => "waiting",
            Self::Ready => "ready",
            Self::Formation => "formation",
            Self::Hold => "hold",
            Self::Rejoin => "rejoin",
            Self::Landing => "landing",
            Self::Failed => "failed",
            Self::Leading => "leading",
        }
    }
}

/// A `Status::state` byte that names no [`BrainState`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InvalidBrainState(pub u8);

impl fmt::Display for InvalidBrainState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid brain state {} (expected 0..=7)", self.0)
    }
}

impl std::error::Error for InvalidBrainState {}

impl TryFrom<u8> for BrainState {
    type Error = InvalidBrainState;
    fn try_from(v: u8) -> Result<Self, Self::Error> {
        Ok(match v {
            0 => Self::Waiting,
            1 => Self::Ready,
            2 => Self::Formation,
            3 => Self::Hold,
            4 => Self::Rejoin,
            5 => Self::Landing,
            6 => Self::Failed,
            7 => Self::Leading,
            other => return Err(InvalidBrainState(other)),
        })
    }
}
