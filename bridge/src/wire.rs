//! A payload on the wire: the same fixed-size bytes as in shared memory
//! ([`Message::as_bytes`]), with the type name as the Zenoh encoding's schema
//! (`zenoh/bytes;echelon::Pose.v1`) and the layout's fingerprint
//! ([`echelon_messages::layout::fingerprint`], 8 bytes little-endian) as the attachment. A
//! receiver checks all three against its own build and refuses, never reinterprets, a sample
//! that differs in any ([`Refusal`]).
//!
//! ```
//! use echelon_bridge::wire::{Refusal, check, encoding_of, fingerprint_bytes_of, schema_of};
//! use echelon_messages::{Message, Pose, Tick};
//!
//! let pose = Pose { frame: 7, ..Pose::default() };
//! let enc = encoding_of::<Pose>();
//! assert_eq!(enc.to_string(), "zenoh/bytes;echelon::Pose.v1");
//! assert_eq!(schema_of(&enc.to_string()), Some("echelon::Pose.v1"));
//! let fp = fingerprint_bytes_of::<Pose>();
//! let back: Pose = check(Some("echelon::Pose.v1"), pose.as_bytes(), Some(&fp)).unwrap();
//! assert_eq!(back, pose);
//! // A tick's bytes on a pose topic: refused by name, and by size.
//! assert!(matches!(
//!     check::<Pose>(Some("echelon::Tick.v1"), Tick::default().as_bytes(), Some(&fp)),
//!     Err(Refusal::TypeName { .. })
//! ));
//! assert!(matches!(
//!     check::<Pose>(Some("echelon::Pose.v1"), &[0u8; 12], Some(&fp)),
//!     Err(Refusal::Size { got: 12, .. })
//! ));
//! ```

use core::fmt;

use echelon_messages::Message;
use echelon_messages::layout::fingerprint;
use zenoh::bytes::Encoding;

/// The Zenoh encoding of `T`: bytes, with `T`'s type name as the schema.
pub fn encoding_of<T: Message>() -> Encoding {
    Encoding::ZENOH_BYTES.with_schema(T::TYPE_NAME)
}

/// `T`'s layout fingerprint as the 8 attachment bytes (zeros if the layout table lacks `T`,
/// which a test of this crate rules out for every payload).
pub fn fingerprint_bytes_of<T: Message>() -> [u8; 8] {
    fingerprint(T::TYPE_NAME).unwrap_or(0).to_le_bytes()
}

/// Why a sample that arrived was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// Its schema names another type, or none.
    TypeName {
        /// The type this topic carries here.
        expected: &'static str,
        /// The schema it came with.
        got: Option<String>,
    },
    /// Its length is not this type's size.
    Size {
        /// `size_of` the type here.
        expected: usize,
        /// Its length.
        got: usize,
    },
    /// Its layout fingerprint differs from this build's (or is missing).
    Layout {
        /// The type.
        type_name: &'static str,
        /// The fingerprint it came with, if 8 bytes came.
        got: Option<u64>,
    },
}

impl Refusal {
    /// A short name for counters: `type`, `size` or `layout`.
    pub fn reason(&self) -> &'static str {
        match self {
            Self::TypeName { .. } => "type",
            Self::Size { .. } => "size",
            Self::Layout { .. } => "layout",
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TypeName { expected, got } => match got {
                Some(g) => write!(f, "type {g:?} where {expected:?} travels"),
                None => write!(f, "no type name where {expected:?} travels"),
            },
            Self::Size { expected, got } => {
                write!(f, "{got} bytes where the payload is {expected}")
            }
            Self::Layout { type_name, got } => match got {
                Some(g) => write!(
                    f,
                    "layout {g:016x} of {type_name:?}, not this build's {:016x} (another version of Echelon)",
                    fingerprint(type_name).unwrap_or(0)
                ),
                None => write!(f, "no layout fingerprint with {type_name:?}"),
            },
        }
    }
}

/// The schema of an encoding as Zenoh writes it (`zenoh/bytes;echelon::Pose.v1`): what
/// follows `zenoh/bytes;`, `None` for another encoding or none.
pub fn schema_of(encoding: &str) -> Option<&str> {
    encoding.strip_prefix("zenoh/bytes;")
}

/// The payload in `bytes` if the schema, the length and the fingerprint are `T`'s.
pub fn check<T: Message>(
    schema: Option<&str>,
    bytes: &[u8],
    attachment: Option<&[u8]>,
) -> Result<T, Refusal> {
    if schema != Some(T::TYPE_NAME) {
        return Err(Refusal::TypeName {
            expected: T::TYPE_NAME,
            got: schema.map(str::to_string),
        });
    }
    let got_fp = attachment
        .and_then(|a| <[u8; 8]>::try_from(a).ok())
        .map(u64::from_le_bytes);
    if got_fp.map(u64::to_le_bytes) != Some(fingerprint_bytes_of::<T>()) {
        return Err(Refusal::Layout {
            type_name: T::TYPE_NAME,
            got: got_fp,
        });
    }
    T::from_bytes(bytes).ok_or(Refusal::Size {
        expected: core::mem::size_of::<T>(),
        got: bytes.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use echelon_messages::{Command, FaultEvent, Pose, Reference, Status, Tick, Truth};

    fn round_trip<T: Message + PartialEq>() {
        assert!(fingerprint(T::TYPE_NAME).is_some(), "{}", T::TYPE_NAME);
        let v = T::default();
        let back: T = check(
            Some(T::TYPE_NAME),
            v.as_bytes(),
            Some(&fingerprint_bytes_of::<T>()),
        )
        .unwrap();
        assert_eq!(back, v);
    }

    #[test]
    fn every_payload_crosses_and_comes_back_equal() {
        round_trip::<Truth>();
        round_trip::<Pose>();
        round_trip::<Command>();
        round_trip::<Reference>();
        round_trip::<Status>();
        round_trip::<Tick>();
        round_trip::<FaultEvent>();
    }

    #[test]
    fn another_layout_is_refused_and_said_so() {
        let fp = 0x1234_u64.to_le_bytes();
        let e = check::<Pose>(
            Some("echelon::Pose.v1"),
            Pose::default().as_bytes(),
            Some(&fp),
        )
        .unwrap_err();
        assert_eq!(e.reason(), "layout");
        assert!(e.to_string().contains("another version of Echelon"), "{e}");
        let e =
            check::<Pose>(Some("echelon::Pose.v1"), Pose::default().as_bytes(), None).unwrap_err();
        assert_eq!(
            e.to_string(),
            "no layout fingerprint with \"echelon::Pose.v1\""
        );
    }
}
