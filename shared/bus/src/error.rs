//! What the bus's error enums share: iceoryx2's errors told in words.
//!
//! iceoryx2 0.10's errors implement `Display` as their type and variant
//! (`PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(IncompatibleTypes)`), which
//! reads as code. Each bus error keeps the iceoryx2 error as its `source()` and says in its own
//! `Display` what failed, followed by the variant in words ("incompatible types").

use core::fmt;

/// Displays an iceoryx2 error as words: the names of its variants, outermost first, split into
/// lower-case words and joined by ": ", without the wrapper variants named after a nested error
/// type (`PublishSubscribeOpenError(..)`, `LoanError(..)`).
///
/// `PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(IncompatibleTypes)` reads
/// "incompatible types (another payload type, size or alignment on the same topic)",
/// `ConnectionFailure::FailedToEstablishConnection(InsufficientPermissions)` reads "failed to
/// establish connection: insufficient permissions". A value whose debug form is not a chain of
/// plain variants is shown through its own `Display`.
pub(crate) struct Words<'a, E>(pub(crate) &'a E);

impl<E: fmt::Debug + fmt::Display> fmt::Display for Words<'_, E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let debug = format!("{:?}", self.0);
        let variants: Vec<&str> = debug.trim_end_matches(')').split('(').collect();
        let plain = |v: &&str| {
            v.chars().next().is_some_and(|c| c.is_ascii_uppercase())
                && v.chars().all(|c| c.is_ascii_alphanumeric())
        };
        if !variants.iter().all(plain) {
            return write!(f, "{}", self.0);
        }
        let last = variants.len() - 1;
        let mut first = true;
        for (i, variant) in variants.iter().enumerate() {
            if i < last && variant.ends_with("Error") {
                continue;
            }
            if !first {
                f.write_str(": ")?;
            }
            first = false;
            write_words(f, variant)?;
        }
        if variants.last() == Some(&"IncompatibleTypes") {
            f.write_str(" (another payload type, size or alignment on the same topic)")?;
        }
        Ok(())
    }
}

/// Writes `CamelCase` as `camel case`.
fn write_words(f: &mut fmt::Formatter<'_>, camel: &str) -> fmt::Result {
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{}", c.to_ascii_lowercase())?;
        } else {
            write!(f, "{c}")?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::node::NodeCreationFailure;
    use iceoryx2::port::{LoanError, SendError};
    use iceoryx2::service::builder::publish_subscribe::{
        PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
    };

    #[test]
    fn iceoryx2_errors_in_words() {
        assert_eq!(
            Words(&NodeCreationFailure::InsufficientPermissions).to_string(),
            "insufficient permissions"
        );
        assert_eq!(
            Words(
                &PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfSubscribers
                )
            )
            .to_string(),
            "does not support requested amount of subscribers"
        );
        assert_eq!(
            Words(
                &PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                    PublishSubscribeCreateError::ServiceInCorruptedState
                )
            )
            .to_string(),
            "service in corrupted state"
        );
        assert_eq!(
            Words(
                &PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes
                )
            )
            .to_string(),
            "incompatible types (another payload type, size or alignment on the same topic)"
        );
        assert_eq!(
            Words(&PublishSubscribeOpenOrCreateError::SystemInFlux).to_string(),
            "system in flux"
        );
        assert_eq!(
            Words(&SendError::LoanError(LoanError::OutOfMemory)).to_string(),
            "out of memory"
        );
    }

    #[test]
    fn other_values_keep_their_display() {
        // not a chain of plain variants: shown through its own Display
        let io = std::io::Error::from_raw_os_error(libc::EACCES);
        assert_eq!(Words(&io).to_string(), io.to_string());
        assert_eq!(Words(&"plain text").to_string(), "plain text");
    }
}
