//! Topic names: every topic is one iceoryx2 service `<swarm>/<vehicle>/<kind>` ([`TopicKind`]),
//! plus the swarm-wide clock `<swarm>/mocap/frame` under the vehicle name [`CLOCK_SOURCE`].

use core::fmt;
use std::str::FromStr;

/// Vehicle name of the swarm-wide clock topic `<swarm>/mocap/frame`.
pub const CLOCK_SOURCE: &str = "mocap";

/// Vehicle name of the swarm-wide fault topic `<swarm>/faults/fault` (the launcher and
/// `echelon inject` publish there what they did; the recorder records it).
pub const FAULT_SOURCE: &str = "faults";

/// The kind of a topic: the last part of `<swarm>/<vehicle>/<kind>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TopicKind {
    /// `truth`: [`crate::Truth`], plant -> mocap, brain, recorder.
    Truth,
    /// `pose`: [`crate::Pose`], mocap -> brains, recorder.
    Pose,
    /// `cmd`: [`crate::Command`], brain -> its plant.
    Cmd,
    /// `reference`: [`crate::Reference`], follower -> recorder, tools.
    Reference,
    /// `status`: [`crate::Status`], every brain -> the others.
    Status,
    /// `frame`: [`crate::Tick`], swarm-wide clock under vehicle [`CLOCK_SOURCE`].
    Frame,
    /// `fault`: [`crate::FaultEvent`], swarm-wide under vehicle [`FAULT_SOURCE`].
    Fault,
}

impl TopicKind {
    /// Every kind.
    pub const ALL: [TopicKind; 7] = [
        Self::Truth,
        Self::Pose,
        Self::Cmd,
        Self::Reference,
        Self::Status,
        Self::Frame,
        Self::Fault,
    ];

    /// The name used in service names.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Truth => "truth",
            Self::Pose => "pose",
            Self::Cmd => "cmd",
            Self::Reference => "reference",
            Self::Status => "status",
            Self::Frame => "frame",
            Self::Fault => "fault",
        }
    }
}

impl fmt::Display for TopicKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A string that names no [`TopicKind`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseTopicKindError {
    /// The offending string.
    pub value: String,
}

impl fmt::Display for ParseTopicKindError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "unknown topic kind {:?} (expected truth, pose, cmd, reference, status, frame or fault)",
            self.value
        )
    }
}

impl std::error::Error for ParseTopicKindError {}

impl FromStr for TopicKind {
    type Err = ParseTopicKindError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| ParseTopicKindError {
                value: s.to_string(),
            })
    }
}

/// The iceoryx2 service name `<swarm>/<vehicle>/<kind>` (names are not validated here).
pub fn service_name(swarm: &str, vehicle: &str, kind: TopicKind) -> String {
    format!("{swarm}/{vehicle}/{}", kind.as_str())
}
