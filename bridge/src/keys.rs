//! Zenoh key expressions of a swarm's topics, and whose name each topic carries.
//!
//! - Data: `echelon/<swarm>/<vehicle>/<kind>`, the iceoryx2 service name `<swarm>/<vehicle>/<kind>`
//!   under `echelon/` (the clock is `echelon/<swarm>/mocap/frame`). Any Zenoh program can
//!   subscribe there: `echelon/<swarm>/*/pose` is every pose of a swarm.
//! - Liveliness tokens (a space of their own in Zenoh: data subscribers never see them):
//!   `echelon/<swarm>/<vehicle>/<kind>/publishes/<host>` for each topic a bridge brings out of
//!   its host, and `echelon/<swarm>/<vehicle>/<kind>/reads/<host>` for each topic read on its
//!   host and published nowhere there. From the first a bridge learns which topics exist
//!   elsewhere and on which host; from the second, which of its own topics another host will
//!   read, so that it takes them from the first sample on (in lockstep a frame missed is a
//!   flight changed).
//!
//! ```
//! use echelon_bridge::keys::{Side, Token, data_key, owner_of};
//! use echelon_bus::{Role, TopicKind};
//!
//! assert_eq!(data_key("lab", "f1", TopicKind::Pose), "echelon/lab/f1/pose");
//! let t = Token { vehicle: "f1".into(), kind: TopicKind::Truth, side: Side::Publishes, host: "b".into() };
//! let key = t.key("lab");
//! assert_eq!(key, "echelon/lab/f1/truth/publishes/b");
//! assert_eq!(Token::parse("lab", &key), Some(t));
//! assert_eq!(owner_of("f1", TopicKind::Truth), Some(Role::Plant("f1".into())));
//! assert_eq!(owner_of("mocap", TopicKind::Frame), Some(Role::Mocap));
//! assert_eq!(owner_of("recorder", TopicKind::Frame), None);
//! ```

use echelon_bus::{CLOCK_SOURCE, Role, TopicKind, validate_name};

/// The first chunk of every Echelon key expression.
pub const ROOT: &str = "echelon";

/// The data key of a topic: `echelon/<swarm>/<vehicle>/<kind>`.
pub fn data_key(swarm: &str, vehicle: &str, kind: TopicKind) -> String {
    format!("{ROOT}/{swarm}/{vehicle}/{kind}")
}

/// Every token of a swarm.
pub fn tokens_of(swarm: &str) -> String {
    format!("{ROOT}/{swarm}/*/*/*/*")
}

/// What a host does with a topic, as its token says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Side {
    /// A process there publishes it (its bridge brings it out).
    Publishes,
    /// A process there reads it, and none publishes it there.
    Reads,
}

impl Side {
    /// Its chunk in a token's key.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Publishes => "publishes",
            Self::Reads => "reads",
        }
    }
}

/// A topic published or read on a host, as its liveliness token says.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Token {
    /// The vehicle (or `mocap`, `faults`, an observer's name).
    pub vehicle: String,
    /// The topic's kind.
    pub kind: TopicKind,
    /// Published or read there.
    pub side: Side,
    /// The host.
    pub host: String,
}

impl Token {
    /// The token's key in swarm `swarm`.
    pub fn key(&self, swarm: &str) -> String {
        format!(
            "{ROOT}/{swarm}/{}/{}/{}/{}",
            self.vehicle,
            self.kind,
            self.side.as_str(),
            self.host
        )
    }

    /// The token of `key` if it is one of swarm `swarm`'s (`None` for anything else).
    pub fn parse(swarm: &str, key: &str) -> Option<Token> {
        let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
        let rest = rest.strip_prefix(swarm)?.strip_prefix('/')?;
        let mut parts = rest.split('/');
        let (vehicle, kind, side, host) =
            (parts.next()?, parts.next()?, parts.next()?, parts.next()?);
        if parts.next().is_some() || validate_name(vehicle).is_err() || validate_name(host).is_err()
        {
            return None;
        }
        let side = match side {
            "publishes" => Side::Publishes,
            "reads" => Side::Reads,
            _ => return None,
        };
        Some(Token {
            vehicle: vehicle.to_string(),
            kind: kind.parse().ok()?,
            side,
            host: host.to_string(),
        })
    }
}

/// The name whose holder publishes a topic (its claim, [`echelon_bus::Claim`]): poses and the
/// clock the mocap emulator's, truth the vehicle's plant's, commands, status and references the
/// vehicle's brain's. `None` for topics without one owner (the faults, an observer's
/// acknowledgements).
pub fn owner_of(vehicle: &str, kind: TopicKind) -> Option<Role> {
    match kind {
        TopicKind::Pose => Some(Role::Mocap),
        TopicKind::Frame if vehicle == CLOCK_SOURCE => Some(Role::Mocap),
        TopicKind::Truth => Some(Role::Plant(vehicle.to_string())),
        TopicKind::Cmd | TopicKind::Status | TopicKind::Reference => {
            Some(Role::Brain(vehicle.to_string()))
        }
        TopicKind::Frame | TopicKind::Fault => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foreign_and_malformed_tokens_are_not_ours() {
        for key in [
            "echelon/lab2/f1/pose/reads/a",
            "echelon/lab/f1/pose/a",
            "echelon/lab/f1/pose/reads/a/b",
            "echelon/lab/f1/pose/writes/a",
            "echelon/lab/f1/speed/reads/a",
            "echelon/lab/f.1/pose/reads/a",
            "other/lab/f1/pose/reads/a",
        ] {
            assert_eq!(Token::parse("lab", key), None, "{key}");
        }
    }

    #[test]
    fn every_kind_and_side_round_trips_through_its_token() {
        for kind in TopicKind::ALL {
            for side in [Side::Publishes, Side::Reads] {
                let t = Token {
                    vehicle: "v".into(),
                    kind,
                    side,
                    host: "h".into(),
                };
                assert_eq!(Token::parse("s", &t.key("s")), Some(t));
            }
        }
    }
}
