//! The seam for channels beyond the swarm's own topics: Foxglove's well-known schemas (a 3D
//! scene of the swarm: `FrameTransforms`, `SceneUpdate`, `PosesInFrame`, `Log`), built from the
//! same samples.
//!
//! Every sample the server takes from the bus is handed, after its own channel's message, to one
//! [`SceneChannels`] ([`default_scene`]), on the WebSocket side of the bridge queue (its cost never
//! slows the bus side). What it returns is published on channels the server creates on first use,
//! one per [`ExtraMessage::topic`], with JSON messages and the message's JSON Schema.
//! [`default_scene`] is [`FoxgloveScene`], the recorder's transport-free builder of Foxglove
//! messages ([`echelon_recorder::foxglove`]); [`NoScene`] adds nothing.
//!
//! ```
//! use echelon_foxglove::scene::{ExtraMessage, Sample, SceneChannels};
//! use echelon_messages::Truth;
//!
//! /// One message per truth, on `/<vehicle>/height`.
//! struct Heights;
//! impl SceneChannels for Heights {
//!     fn messages(&mut self, vehicle: &str, sample: &Sample) -> Vec<ExtraMessage> {
//!         let Sample::Truth(t) = sample else { return Vec::new() };
//!         vec![ExtraMessage {
//!             topic: format!("/{vehicle}/height"),
//!             schema_name: "Height".into(),
//!             schema: r#"{"type":"object","properties":{"m":{"type":"number"}}}"#.into(),
//!             json: format!("{{\"m\":{}}}", -t.position_ned_m[2]).into_bytes(),
//!             log_time_ns: sample.log_time_ns(),
//!         }]
//!     }
//! }
//! let t = Truth { position_ned_m: [0.0, 0.0, -1.5], time_s: 0.02, ..Truth::default() };
//! let out = Heights.messages("v1", &Sample::Truth(t));
//! assert_eq!(out[0].json, b"{\"m\":1.5}");
//! assert_eq!(out[0].log_time_ns, 20_000_000);
//! ```

use echelon_bus::TopicKind;
use echelon_bus::{CLOCK_SOURCE, FAULT_SOURCE};
use echelon_core::scenario::Scenario;
use echelon_messages::{Command, FaultEvent, Message, Pose, Reference, Status, Tick, Truth};
use echelon_recorder::foxglove::{
    FRAME_TRANSFORMS, FoxgloveBuilder, FoxgloveMessage, LOG, LOG_TOPIC, POSES_IN_FRAME,
    SCENE_TOPIC, SCENE_UPDATE, TF_TOPIC, reference_path_topic, schema_text,
};

/// One sample taken from the bus, of any kind.
#[derive(Debug, Clone, Copy)]
pub enum Sample {
    /// A plant's true state (`<swarm>/<vehicle>/truth`).
    Truth(Truth),
    /// A motion-capture pose (`<swarm>/<vehicle>/pose`).
    Pose(Pose),
    /// A brain's command (`<swarm>/<vehicle>/cmd`).
    Command(Command),
    /// A follower's reference (`<swarm>/<vehicle>/reference`).
    Reference(Reference),
    /// A brain's status (`<swarm>/<vehicle>/status`).
    Status(Status),
    /// The clock (`<swarm>/mocap/frame`).
    Tick(Tick),
    /// A fault event (`<swarm>/faults/fault`).
    Fault(FaultEvent),
}

impl Sample {
    /// Its topic kind.
    pub fn kind(&self) -> TopicKind {
        match self {
            Self::Truth(_) => TopicKind::Truth,
            Self::Pose(_) => TopicKind::Pose,
            Self::Command(_) => TopicKind::Cmd,
            Self::Reference(_) => TopicKind::Reference,
            Self::Status(_) => TopicKind::Status,
            Self::Tick(_) => TopicKind::Frame,
            Self::Fault(_) => TopicKind::Fault,
        }
    }

    /// Its sim time `time_s` in ns (0 when not positive and finite): the message's log time, as
    /// in a recording.
    pub fn log_time_ns(&self) -> u64 {
        let t = match self {
            Self::Truth(m) => m.time_s(),
            Self::Pose(m) => m.time_s(),
            Self::Command(m) => m.time_s(),
            Self::Reference(m) => m.time_s(),
            Self::Status(m) => m.time_s(),
            Self::Tick(m) => m.time_s(),
            Self::Fault(m) => m.time_s(),
        };
        if t.is_finite() && t > 0.0 {
            (t * 1e9).round() as u64
        } else {
            0
        }
    }

    /// Its `stamp_wall_ns`: `CLOCK_MONOTONIC` when it was published.
    pub fn stamp_wall_ns(&self) -> u64 {
        match self {
            Self::Truth(m) => m.stamp_wall_ns(),
            Self::Pose(m) => m.stamp_wall_ns(),
            Self::Command(m) => m.stamp_wall_ns(),
            Self::Reference(m) => m.stamp_wall_ns(),
            Self::Status(m) => m.stamp_wall_ns(),
            Self::Tick(m) => m.stamp_wall_ns(),
            Self::Fault(m) => m.stamp_wall_ns(),
        }
    }
}

/// One message for a channel beyond the swarm's own topics.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExtraMessage {
    /// Its channel's topic (e.g. `/tf`, `/scene`); the channel is created on its first message
    /// with this message's schema name and schema (later messages keep the first's).
    pub topic: String,
    /// The schema's name (e.g. `foxglove.FrameTransforms`).
    pub schema_name: String,
    /// The JSON Schema (encoding `jsonschema`) of [`Self::json`], as JSON text.
    pub schema: String,
    /// The message, JSON (message encoding `json`).
    pub json: Vec<u8>,
    /// Its log time, ns (the sim time, as [`Sample::log_time_ns`]).
    pub log_time_ns: u64,
}

/// An extra channel: its topic and schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExtraChannel {
    /// The topic (e.g. `/tf`).
    pub topic: String,
    /// The schema's name (e.g. `foxglove.FrameTransforms`).
    pub schema_name: String,
    /// The JSON Schema (encoding `jsonschema`), as JSON text.
    pub schema: String,
}

/// Extra channels built from the samples (module doc).
pub trait SceneChannels: Send {
    /// The channels to advertise before their first message: those of the whole swarm
    /// (`vehicle` `None`, when the server starts) and those of a vehicle (when the server first
    /// takes a sample of it). A channel not declared is made on its first message, which a
    /// client then misses (it subscribes once the channel is advertised). None by default.
    fn channels(&self, vehicle: Option<&str>) -> Vec<ExtraChannel> {
        let _ = vehicle;
        Vec::new()
    }

    /// The extra messages for `sample` of `vehicle` (`mocap` for the clock, `faults` for a fault
    /// event), after it was published on its own channel. Called on the WebSocket side, in the
    /// bus's order, for every sample the bridge queue delivered (not those it dropped).
    fn messages(&mut self, vehicle: &str, sample: &Sample) -> Vec<ExtraMessage>;
}

/// Adds no channel.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoScene;

impl SceneChannels for NoScene {
    fn messages(&mut self, _vehicle: &str, _sample: &Sample) -> Vec<ExtraMessage> {
        Vec::new()
    }
}

/// The scene channels of a recording ([`echelon_recorder::foxglove`]): `/tf`, `/scene`,
/// `/<vehicle>/reference_path` and `/log`, from the same [`FoxgloveBuilder`] the recorder
/// feeds, so a live client sees what a recording of the flight holds. Truths, statuses,
/// references and faults go into the builder; a status or a fault gives its log at once; each
/// clock tick ends a frame (the transforms of the truths since the last tick, and the scene at
/// its period). A live frame's transforms therefore come one tick later than in a recording,
/// which ends a frame after its truths.
#[derive(Debug)]
pub struct FoxgloveScene {
    builder: FoxgloveBuilder,
    /// The scenario's vehicles: their channels are declared when the server starts.
    vehicles: Vec<String>,
}

impl FoxgloveScene {
    /// A scene for a swarm flying `scenario` (without one: no formation links and no path
    /// ahead, as in a recording without its scenario).
    pub fn new(scenario: Option<&Scenario>) -> Self {
        Self {
            builder: FoxgloveBuilder::new(scenario),
            vehicles: scenario
                .map(|s| s.vehicles.iter().map(|v| v.name.clone()).collect())
                .unwrap_or_default(),
        }
    }
}

fn extra(messages: Vec<FoxgloveMessage>) -> Vec<ExtraMessage> {
    messages
        .into_iter()
        .map(|m| ExtraMessage {
            topic: m.topic,
            schema_name: m.schema_name.to_string(),
            schema: m.schema.to_string(),
            json: m.json,
            log_time_ns: m.log_time_ns,
        })
        .collect()
}

impl SceneChannels for FoxgloveScene {
    fn channels(&self, vehicle: Option<&str>) -> Vec<ExtraChannel> {
        let channel = |topic: String, name: &'static str| ExtraChannel {
            topic,
            schema_name: name.to_string(),
            schema: schema_text(name).unwrap_or_default().to_string(),
        };
        match vehicle {
            // With the scenario's vehicles' channels: the SDK 0.30.3 sends a channel's
            // advertisement before it records the channel for the client, so a client that
            // subscribes at once to a channel made while it is connected can be refused
            // ("Unknown channel ID"); channels made before it connects are not raced.
            None => [
                channel(TF_TOPIC.into(), FRAME_TRANSFORMS),
                channel(SCENE_TOPIC.into(), SCENE_UPDATE),
                channel(LOG_TOPIC.into(), LOG),
            ]
            .into_iter()
            .chain(
                self.vehicles
                    .iter()
                    .map(|v| channel(reference_path_topic(v), POSES_IN_FRAME)),
            )
            .collect(),
            // The clock's and the fault topic's "vehicles" have no reference path.
            Some(CLOCK_SOURCE | FAULT_SOURCE) => Vec::new(),
            Some(v) => vec![channel(reference_path_topic(v), POSES_IN_FRAME)],
        }
    }

    fn messages(&mut self, vehicle: &str, sample: &Sample) -> Vec<ExtraMessage> {
        match sample {
            Sample::Truth(t) => {
                self.builder.truth(vehicle, t);
                Vec::new()
            }
            Sample::Reference(r) => {
                self.builder.reference(vehicle, r);
                Vec::new()
            }
            Sample::Status(s) => {
                self.builder.status(vehicle, s);
                extra(self.builder.take_logs())
            }
            Sample::Fault(f) => {
                self.builder.fault(f);
                extra(self.builder.take_logs())
            }
            Sample::Tick(t) => extra(self.builder.end_frame(t)),
            Sample::Pose(_) | Sample::Command(_) => Vec::new(),
        }
    }
}

/// The extra channels the `echelon-foxglove` binary serves: the one place where they plug in.
/// The scene channels of a recording ([`FoxgloveScene`]).
pub fn default_scene(scenario: Option<&Scenario>) -> Box<dyn SceneChannels> {
    Box::new(FoxgloveScene::new(scenario))
}
