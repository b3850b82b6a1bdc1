//! Reading a recording back into the bus payload types, complete or truncated.
//!
//! [`Recording::open`] reads the whole file linearly (no index needed): every message of every
//! complete chunk, the attachments and metadata records. A file whose recorder was killed
//! (no summary, no footer, a half-written last chunk) is read up to its last complete record;
//! [`Recording::complete`] is false then and [`Recording::stopped_at`] says where and why. A
//! recording whose file could not be written (a full disk) was ended by its recorder after its
//! last complete chunk ([`crate::writer::seal_stopped`]): it reads the same way, and
//! [`Recording::stopped_early`] says when and why it stopped.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use echelon_bus::{CLOCK_SOURCE, FAULT_SOURCE, TopicKind};
use echelon_core::faults::FaultOccurrence;
use echelon_core::scenario::Scenario;
use echelon_messages::{Command, FaultEvent, Message, Pose, Reference, Status, Tick, Truth};
use mcap::read::{LinearReader, MessageStream, Options};
use mcap::records::Record;

use crate::codec::Payload;
use crate::error::RecordingError;
use crate::record::RecordingStopped;
use crate::writer::{METADATA_NAME, SCENARIO_ATTACHMENT, STOPPED_METADATA_NAME};

/// Everything one vehicle published, each in recording order (sorted by frame, stable).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VehicleTrack {
    /// `<vehicle>/truth`.
    pub truth: Vec<Truth>,
    /// `<vehicle>/pose`.
    pub pose: Vec<Pose>,
    /// `<vehicle>/cmd`.
    pub cmd: Vec<Command>,
    /// `<vehicle>/reference` (every brain; the generator's fields are zero for a leader).
    pub reference: Vec<Reference>,
    /// `<vehicle>/status`.
    pub status: Vec<Status>,
}

impl VehicleTrack {
    /// Whether this vehicle is a follower: its status says so ([`echelon_messages::Role::Follower`]); without
    /// statuses, whether it published generator references.
    pub fn is_follower(&self) -> bool {
        match self.status.first() {
            Some(s) => s.is_follower(),
            None => self.reference.iter().any(Reference::generator_is_on),
        }
    }
}

impl VehicleTrack {
    /// Messages of `kind` (0 for the clock kind).
    pub fn count(&self, kind: TopicKind) -> usize {
        match kind {
            TopicKind::Truth => self.truth.len(),
            TopicKind::Pose => self.pose.len(),
            TopicKind::Cmd => self.cmd.len(),
            TopicKind::Reference => self.reference.len(),
            TopicKind::Status => self.status.len(),
            TopicKind::Frame | TopicKind::Fault => 0,
        }
    }
}

/// One channel of the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// The topic, `<swarm>/<vehicle>/<kind>`.
    pub topic: String,
    /// The schema's name (e.g. `echelon::Truth.v1`).
    pub schema_name: String,
    /// The schema's encoding (`jsonschema`).
    pub schema_encoding: String,
    /// The messages' encoding (`json`).
    pub message_encoding: String,
    /// Messages read on it.
    pub messages: u64,
}

/// A recording read back.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// The file.
    pub path: PathBuf,
    /// The swarm, from the metadata (or the topics).
    pub swarm: Option<String>,
    /// Metadata records by name (`echelon`: swarm, scenario, recorder_version, ...).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// The scenario attachment's text.
    pub scenario_toml: Option<String>,
    /// The scenario parsed from it, if it parses.
    pub scenario: Option<Scenario>,
    /// The clock `<swarm>/mocap/frame`.
    pub clock: Vec<Tick>,
    /// The fault topic `<swarm>/faults/fault`: every fault the launcher (or `echelon inject`)
    /// applied, ended or restarted, sorted by frame (stable).
    pub faults: Vec<FaultEvent>,
    /// Per vehicle, by name.
    pub vehicles: BTreeMap<String, VehicleTrack>,
    /// Echelon's channels in the order they appeared.
    pub channels: Vec<ChannelInfo>,
    /// The Foxglove channels (`foxglove.*` schemas: [`crate::foxglove`]) in the order they
    /// appeared: listed, not decoded, not counted in [`Self::channels`] or
    /// [`Self::message_count`].
    pub foxglove_channels: Vec<ChannelInfo>,
    /// True when the file has its summary section and footer (the recorder finished it).
    pub complete: bool,
    /// Where reading stopped early (a truncated file): what `mcap` said, or, for a recording
    /// that stopped early, when and why ([`Self::stopped_early`]).
    pub stopped_at: Option<String>,
    /// The recording stopped early because its file could not be written: when and why (its
    /// recorder ended the file after the last complete chunk with this, as metadata).
    pub stopped_early: Option<RecordingStopped>,
    /// Messages that could not be decoded (unknown topic kind or bad JSON).
    pub undecodable: u64,
}

fn push_sorted<T: Message>(v: &mut [T]) {
    v.sort_by_key(|m| m.frame());
}

impl Recording {
    /// Reads `path` (see the module doc). Fails only when the file cannot be read or is not
    /// MCAP at all; a truncated file gives what its complete chunks hold.
    pub fn open(path: &Path) -> Result<Recording, RecordingError> {
        let buf = std::fs::read(path).map_err(|source| RecordingError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&buf, path)
    }

    /// Reads a recording held in memory (`path` is only recorded).
    pub fn from_bytes(buf: &[u8], path: &Path) -> Result<Recording, RecordingError> {
        if buf.len() < mcap::MAGIC.len() || &buf[..mcap::MAGIC.len()] != mcap::MAGIC {
            return Err(RecordingError::NotMcap {
                path: path.to_path_buf(),
                reason: "no MCAP magic at the start".into(),
            });
        }
        let mut rec = Recording {
            path: path.to_path_buf(),
            complete: matches!(mcap::read::Summary::read(buf), Ok(Some(_))),
            ..Recording::default()
        };

        // Top-level records: attachments and metadata (chunks are skipped whole).
        let reader =
            LinearReader::new_with_options(buf, Options::IgnoreEndMagic.into()).map_err(|e| {
                RecordingError::NotMcap {
                    path: path.to_path_buf(),
                    reason: e.to_string(),
                }
            })?;
        for record in reader {
            match record {
                Ok(Record::Attachment { header, data, .. }) => {
                    if header.name == SCENARIO_ATTACHMENT {
                        rec.scenario_toml = Some(String::from_utf8_lossy(&data).into_owned());
                    }
                }
                Ok(Record::Metadata(m)) => {
                    rec.metadata.insert(m.name, m.metadata);
                }
                Ok(Record::DataEnd(_)) => break,
                Ok(_) => {}
                Err(e) => {
                    rec.stopped_at = Some(e.to_string());
                    break;
                }
            }
        }

        // Messages, chunk by chunk.
        let stream =
            MessageStream::new_with_options(buf, Options::IgnoreEndMagic.into()).map_err(|e| {
                RecordingError::NotMcap {
                    path: path.to_path_buf(),
                    reason: e.to_string(),
                }
            })?;
        let mut channel_index: BTreeMap<u16, usize> = BTreeMap::new();
        for message in stream {
            let message = match message {
                Ok(m) => m,
                Err(e) => {
                    rec.stopped_at.get_or_insert_with(|| e.to_string());
                    break;
                }
            };
            let ch = &message.channel;
            let foxglove = ch
                .schema
                .as_ref()
                .is_some_and(|s| crate::foxglove::is_foxglove_schema(&s.name));
            let index = *channel_index.entry(ch.id).or_insert_with(|| {
                let list = if foxglove {
                    &mut rec.foxglove_channels
                } else {
                    &mut rec.channels
                };
                list.push(ChannelInfo {
                    topic: ch.topic.clone(),
                    schema_name: ch
                        .schema
                        .as_ref()
                        .map(|s| s.name.clone())
                        .unwrap_or_default(),
                    schema_encoding: ch
                        .schema
                        .as_ref()
                        .map(|s| s.encoding.clone())
                        .unwrap_or_default(),
                    message_encoding: ch.message_encoding.clone(),
                    messages: 0,
                });
                list.len() - 1
            });
            if foxglove {
                rec.foxglove_channels[index].messages += 1;
                continue;
            }
            rec.channels[index].messages += 1;
            if !rec.decode(&ch.topic, &message.data) {
                rec.undecodable += 1;
            }
        }

        if rec.swarm.is_none() {
            rec.swarm = rec
                .metadata
                .get(METADATA_NAME)
                .and_then(|m| m.get("swarm"))
                .cloned()
                .or_else(|| {
                    rec.channels
                        .first()
                        .and_then(|c| c.topic.split('/').next().map(str::to_string))
                });
        }
        if let Some(text) = &rec.scenario_toml {
            rec.scenario = Scenario::parse(text, None).ok();
        }
        rec.stopped_early = rec
            .metadata
            .get(STOPPED_METADATA_NAME)
            .and_then(RecordingStopped::from_metadata);
        if let Some(s) = &rec.stopped_early {
            rec.stopped_at.get_or_insert_with(|| s.to_string());
        }
        push_sorted(&mut rec.clock);
        push_sorted(&mut rec.faults);
        for track in rec.vehicles.values_mut() {
            push_sorted(&mut track.truth);
            push_sorted(&mut track.pose);
            push_sorted(&mut track.cmd);
            push_sorted(&mut track.reference);
            push_sorted(&mut track.status);
        }
        Ok(rec)
    }

    /// Decodes one message of `topic`; false when it cannot.
    fn decode(&mut self, topic: &str, data: &[u8]) -> bool {
        let mut parts = topic.rsplitn(3, '/');
        let (Some(kind), Some(vehicle)) = (parts.next(), parts.next()) else {
            return false;
        };
        let Ok(kind) = kind.parse::<TopicKind>() else {
            return false;
        };
        fn get<T: Payload>(data: &[u8], out: &mut Vec<T>) -> bool {
            match T::from_json(data) {
                Ok(m) => {
                    out.push(m);
                    true
                }
                Err(_) => false,
            }
        }
        if kind == TopicKind::Frame {
            // Only the clock; observers' acknowledgements are not vehicle data.
            return vehicle == CLOCK_SOURCE && get(data, &mut self.clock);
        }
        if kind == TopicKind::Fault {
            // Swarm-wide, like the clock: not a vehicle's.
            return vehicle == FAULT_SOURCE && get(data, &mut self.faults);
        }
        let track = self.vehicles.entry(vehicle.to_string()).or_default();
        match kind {
            TopicKind::Truth => get(data, &mut track.truth),
            TopicKind::Pose => get(data, &mut track.pose),
            TopicKind::Cmd => get(data, &mut track.cmd),
            TopicKind::Reference => get(data, &mut track.reference),
            TopicKind::Status => get(data, &mut track.status),
            TopicKind::Frame | TopicKind::Fault => false,
        }
    }

    /// The occurrences the fault events carry, in frame order (an event whose codes name no
    /// action, target or phase is left out: [`Self::undecodable_faults`] counts them).
    pub fn fault_occurrences(&self) -> Vec<FaultOccurrence> {
        self.faults
            .iter()
            .filter_map(FaultEvent::occurrence)
            .collect()
    }

    /// Fault events whose codes name no action, target or phase.
    pub fn undecodable_faults(&self) -> usize {
        self.faults
            .iter()
            .filter(|e| e.occurrence().is_none())
            .count()
    }

    /// All messages read.
    pub fn message_count(&self) -> u64 {
        self.channels.iter().map(|c| c.messages).sum()
    }

    /// The flight's length as the launcher flew it, s, when the recording says
    /// (`--flight-duration-s`, written by `echelon run`): the report and the figures take the
    /// clock's frames before it, as the run's own summary does.
    pub fn flight_duration_s(&self) -> Option<f64> {
        self.metadata
            .get(crate::writer::METADATA_NAME)?
            .get(crate::writer::FLIGHT_DURATION_KEY)?
            .parse()
            .ok()
    }

    /// The vehicle names in the scenario's order when there is one (then any others, sorted).
    pub fn vehicle_order(&self) -> Vec<String> {
        let mut names: Vec<String> = Vec::new();
        if let Some(s) = &self.scenario {
            names.extend(
                s.vehicles
                    .iter()
                    .map(|v| v.name.clone())
                    .filter(|n| self.vehicles.contains_key(n)),
            );
        }
        for n in self.vehicles.keys() {
            if !names.contains(n) {
                names.push(n.clone());
            }
        }
        names
    }

    /// The leader of `vehicle`: from the scenario, else (no scenario) the only vehicle without
    /// a reference topic when `vehicle` has one.
    pub fn leader_of(&self, vehicle: &str) -> Option<String> {
        if let Some(s) = &self.scenario {
            return s.vehicle(vehicle).and_then(|v| v.leader.clone());
        }
        let track = self.vehicles.get(vehicle)?;
        if !track.is_follower() {
            return None;
        }
        let leaders: Vec<&String> = self
            .vehicles
            .iter()
            .filter(|(_, t)| !t.is_follower())
            .map(|(n, _)| n)
            .collect();
        (leaders.len() == 1).then(|| leaders[0].clone())
    }
}
