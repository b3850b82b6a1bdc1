//! Swarm and vehicle names: 1..=32 ASCII letters, digits, '-' or '_', the one rule every
//! scenario, flag and bus name follows (a name becomes part of iceoryx2 service names, file
//! names in `/dev/shm` and Unix socket paths, so it must stay short and plain).

use core::fmt;

/// Longest swarm or vehicle name, characters.
pub const MAX_NAME_LEN: usize = 32;

/// A swarm or vehicle name that is not 1..=32 ASCII letters, digits, '-' or '_'.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NameError {
    /// The name is empty.
    Empty,
    /// The name is longer than [`MAX_NAME_LEN`].
    TooLong {
        /// The offending name.
        name: String,
    },
    /// The name holds a character other than ASCII letters, digits, '-' and '_'.
    InvalidCharacter {
        /// The offending name.
        name: String,
        /// The first offending character.
        character: char,
    },
}

impl fmt::Display for NameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty => write!(f, "empty name (expected 1..={MAX_NAME_LEN} characters)"),
            Self::TooLong { name } => write!(
                f,
                "name {name:?} is {} characters long (at most {MAX_NAME_LEN})",
                name.chars().count()
            ),
            Self::InvalidCharacter { name, character } => write!(
                f,
                "name {name:?} contains {character:?} (only ASCII letters, digits, '-' and '_')"
            ),
        }
    }
}

impl std::error::Error for NameError {}

/// Checks a swarm or vehicle name: 1..=32 ASCII letters, digits, '-' or '_'.
pub fn validate_name(name: &str) -> Result<(), NameError> {
    if name.is_empty() {
        return Err(NameError::Empty);
    }
    if let Some(character) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
    {
        return Err(NameError::InvalidCharacter {
            name: name.to_string(),
            character,
        });
    }
    if name.len() > MAX_NAME_LEN {
        return Err(NameError::TooLong {
            name: name.to_string(),
        });
    }
    Ok(())
}
