//! Writing a recording: one MCAP file, one channel per topic `<swarm>/<vehicle>/<kind>`, JSON
//! messages with a JSON Schema per payload kind, the scenario as an attachment and metadata.
//!
//! - `log_time` is the message's sim time `time_s` in ns, `publish_time` its `stamp_wall_ns`
//!   (`CLOCK_MONOTONIC`).
//! - Chunks are zstd-compressed and closed at [`RecordingInfo::chunk_size`] bytes of
//!   uncompressed data or at every [`RecordingWriter::flush`], so a recorder killed with SIGKILL
//!   leaves a file readable up to its last complete chunk ([`crate::Recording::open`] reads it).
//! - [`RecordingWriter::finish`] writes the summary section (statistics, chunk, attachment and
//!   metadata indexes) and the footer. Dropping the writer without it also tries to finish
//!   (the `mcap` writer's `Drop`), but swallows the error.
//! - A write that fails (a full disk: ENOSPC; EIO) fails that call and leaves the file as it was
//!   written up to there: its complete chunks, and the start of the chunk being written (a
//!   placeholder header and part of its data), which the reader skips. After such an error,
//!   [`RecordingWriter::abandon`] gives the file up without writing anything more; its last
//!   complete chunk is the last one closed by a successful [`RecordingWriter::flush`] (or by
//!   size) before the error (unit-tested with a sink that fails on purpose). [`seal_stopped`]
//!   then ends the file as a valid MCAP file, so that every reader opens it: PyPI's
//!   `make_reader(f).iter_messages()` refuses a file without a footer outright (it seeks to
//!   the footer first), and reads a sealed one linearly.
//!
//! ```
//! use echelon_recorder::{Recording, RecordingInfo, RecordingWriter};
//! use echelon_messages::{Tick, Truth};
//!
//! let path = std::env::temp_dir().join(format!("doc-writer-{}.mcap", std::process::id()));
//! let mut w = RecordingWriter::create(&path, &RecordingInfo::new("doc"))?;
//! w.write("mocap", &Tick { frame: 0, ..Tick::default() })?;
//! w.write("v1", &Truth { frame: 0, ..Truth::default() })?;
//! w.finish()?;
//! let rec = Recording::open(&path)?;
//! assert!(rec.complete);
//! assert_eq!(rec.vehicles["v1"].truth.len(), 1);
//! # std::fs::remove_file(&path)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use echelon_bus::{CLOCK_SOURCE, TopicKind, service_name};
use echelon_core::scenario::Scenario;
use echelon_core::sim::{FrameRecord, Simulation};
use echelon_messages::{Tick, monotonic_ns};
use mcap::records::MessageHeader;

use crate::codec::{self, Payload};
use crate::error::RecordingError;
use crate::foxglove::{FoxgloveBuilder, FoxgloveConfig, FoxgloveMessage};

/// Name of the scenario attachment.
pub const SCENARIO_ATTACHMENT: &str = "scenario.toml";
/// The key of the flight's length in the metadata record, s ([`RecordingInfo::flight_duration_s`]).
pub const FLIGHT_DURATION_KEY: &str = "flight_duration_s";
/// Name of the metadata record.
pub const METADATA_NAME: &str = "echelon";
/// MCAP profile string of Echelon recordings.
pub const PROFILE: &str = "echelon";
/// Default uncompressed chunk size, bytes.
pub const DEFAULT_CHUNK_SIZE: u64 = 256 * 1024;
/// Name of the metadata record that ends a recording stopped by a failed write
/// ([`seal_stopped`]): when and why (`frame`, `time_s`, `reason`).
pub const STOPPED_METADATA_NAME: &str = "echelon-stopped";

/// What a recording is of.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingInfo {
    /// The swarm (first part of every topic name).
    pub swarm: String,
    /// The scenario's name, when known.
    pub scenario_name: Option<String>,
    /// The scenario's TOML text, stored as the attachment [`SCENARIO_ATTACHMENT`].
    pub scenario_toml: Option<String>,
    /// Uncompressed bytes after which a chunk is closed.
    pub chunk_size: u64,
    /// The flight's length when a launcher flies it for a set time, s: stored in the metadata
    /// (`flight_duration_s`), so that the report and the figures end where the flight's own
    /// summary does ([`crate::Recording::flight_duration_s`]).
    pub flight_duration_s: Option<f64>,
    /// The Foxglove channels' rates and spans ([`crate::foxglove`]); `None`: no Foxglove
    /// channels (Echelon's own only). Default: [`FoxgloveConfig::default`].
    pub foxglove: Option<FoxgloveConfig>,
}

impl RecordingInfo {
    /// A recording of `swarm` without a scenario.
    pub fn new(swarm: &str) -> Self {
        Self {
            swarm: swarm.to_string(),
            scenario_name: None,
            scenario_toml: None,
            chunk_size: DEFAULT_CHUNK_SIZE,
            flight_duration_s: None,
            foxglove: Some(FoxgloveConfig::default()),
        }
    }

    /// A recording of `swarm` flying `scenario` (stored as TOML).
    pub fn with_scenario(swarm: &str, scenario: &Scenario) -> Self {
        Self {
            scenario_name: Some(scenario.name.clone()),
            scenario_toml: Some(scenario.to_toml()),
            ..Self::new(swarm)
        }
    }
}

/// Message counts written so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WriteStats {
    /// Messages per topic name.
    pub per_topic: BTreeMap<String, u64>,
    /// All messages.
    pub messages: u64,
    /// Chunks closed by [`RecordingWriter::flush`] (size-triggered ones not counted).
    pub flushes: u64,
    /// Messages on the `foxglove.*` channels ([`crate::foxglove`]; not in `per_topic` or
    /// `messages`).
    pub foxglove_messages: u64,
}

/// Writes one recording (see the module doc).
pub struct RecordingWriter<W: Write + Seek = BufWriter<File>> {
    mcap: Option<mcap::Writer<W>>,
    swarm: String,
    path: PathBuf,
    schemas: HashMap<TopicKind, u16>,
    channels: HashMap<(String, TopicKind), u16>,
    sequences: HashMap<u16, u32>,
    stats: WriteStats,
    foxglove: Option<FoxgloveBuilder>,
    foxglove_schemas: HashMap<&'static str, u16>,
    foxglove_channels: HashMap<String, u16>,
}

impl<W: Write + Seek> std::fmt::Debug for RecordingWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("swarm", &self.swarm)
            .field("messages", &self.stats.messages)
            .finish()
    }
}

impl RecordingWriter<BufWriter<File>> {
    /// Creates (truncates) `path` and writes the header, metadata and scenario attachment.
    pub fn create(path: &Path, info: &RecordingInfo) -> Result<Self, RecordingError> {
        let file = File::create(path).map_err(|source| RecordingError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::new(BufWriter::new(file), path, info)
    }
}

impl<W: Write + Seek> RecordingWriter<W> {
    /// Starts a recording on `sink` (`path` is only used in errors).
    pub fn new(sink: W, path: &Path, info: &RecordingInfo) -> Result<Self, RecordingError> {
        let mcap_err = |source| RecordingError::Mcap {
            path: path.to_path_buf(),
            source,
        };
        let mut mcap = mcap::WriteOptions::new()
            .profile(PROFILE)
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(info.chunk_size.max(1024)))
            .create(sink)
            .map_err(mcap_err)?;
        let mut meta = BTreeMap::new();
        meta.insert("swarm".to_string(), info.swarm.clone());
        meta.insert(
            "scenario".to_string(),
            info.scenario_name.clone().unwrap_or_default(),
        );
        meta.insert(
            "recorder_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        );
        meta.insert(
            "time_base".to_string(),
            "log_time = sim time_s in ns; publish_time = CLOCK_MONOTONIC stamp_wall_ns".to_string(),
        );
        meta.insert(
            "frame".to_string(),
            "NED: x north, y east, z down (heights negative)".to_string(),
        );
        if let Some(d) = info.flight_duration_s {
            meta.insert(FLIGHT_DURATION_KEY.to_string(), d.to_string());
        }
        mcap.write_metadata(&mcap::records::Metadata {
            name: METADATA_NAME.to_string(),
            metadata: meta,
        })
        .map_err(mcap_err)?;
        if let Some(toml) = &info.scenario_toml {
            mcap.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: SCENARIO_ATTACHMENT.to_string(),
                media_type: "application/toml".to_string(),
                data: std::borrow::Cow::Borrowed(toml.as_bytes()),
            })
            .map_err(mcap_err)?;
        }
        // A chunk now, so the header, metadata and attachment are on disk at once.
        mcap.flush().map_err(mcap_err)?;
        Ok(Self {
            mcap: Some(mcap),
            swarm: info.swarm.clone(),
            path: path.to_path_buf(),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            sequences: HashMap::new(),
            stats: WriteStats::default(),
            foxglove: info.foxglove.clone().map(|config| {
                let scenario = info
                    .scenario_toml
                    .as_deref()
                    .and_then(|t| Scenario::parse(t, None).ok());
                FoxgloveBuilder::with_config(scenario.as_ref(), config)
            }),
            foxglove_schemas: HashMap::new(),
            foxglove_channels: HashMap::new(),
        })
    }

    fn inner(&mut self) -> Result<&mut mcap::Writer<W>, RecordingError> {
        self.mcap
            .as_mut()
            .ok_or_else(|| RecordingError::Internal("writer already finished".into()))
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecordingError {
        RecordingError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn channel(&mut self, vehicle: &str, kind: TopicKind) -> Result<u16, RecordingError> {
        if let Some(id) = self.channels.get(&(vehicle.to_string(), kind)) {
            return Ok(*id);
        }
        let schema = match self.schemas.get(&kind) {
            Some(id) => *id,
            None => {
                let data = serde_json::to_vec(&codec::json_schema(kind)).unwrap_or_default();
                let id = self
                    .inner()?
                    .add_schema(codec::schema_name(kind), codec::SCHEMA_ENCODING, &data)
                    .map_err(|e| self.mcap_err(e))?;
                self.schemas.insert(kind, id);
                id
            }
        };
        let topic = service_name(&self.swarm, vehicle, kind);
        let mut meta = BTreeMap::new();
        meta.insert("vehicle".to_string(), vehicle.to_string());
        meta.insert("kind".to_string(), kind.as_str().to_string());
        let id = self
            .inner()?
            .add_channel(schema, &topic, codec::MESSAGE_ENCODING, &meta)
            .map_err(|e| self.mcap_err(e))?;
        self.channels.insert((vehicle.to_string(), kind), id);
        Ok(id)
    }

    /// Writes one message of `vehicle`'s topic `T::KIND` (the clock: vehicle [`CLOCK_SOURCE`]);
    /// truths, statuses, references and faults also feed the Foxglove channels
    /// ([`RecordingWriter::end_frame`]).
    pub fn write<T: Payload>(&mut self, vehicle: &str, msg: &T) -> Result<(), RecordingError> {
        self.write_echelon(vehicle, msg)?;
        let Some(fox) = self.foxglove.as_mut() else {
            return Ok(());
        };
        let any: &dyn std::any::Any = msg;
        if let Some(m) = any.downcast_ref::<echelon_messages::Truth>() {
            fox.truth(vehicle, m);
        } else if let Some(m) = any.downcast_ref::<echelon_messages::Status>() {
            fox.status(vehicle, m);
        } else if let Some(m) = any.downcast_ref::<echelon_messages::Reference>() {
            fox.reference(vehicle, m);
        } else if let Some(m) = any.downcast_ref::<echelon_messages::FaultEvent>() {
            fox.fault(m);
        }
        Ok(())
    }

    /// Ends the frame of `tick` on the Foxglove channels: writes what
    /// [`FoxgloveBuilder::end_frame`] gives for the samples written so far (transforms, logs,
    /// and at the scene rate the scene and reference trajectories). [`Self::write_frame`] calls
    /// it after each frame; the recorder after each pass, with the newest clock tick.
    pub fn end_frame(&mut self, tick: &Tick) -> Result<(), RecordingError> {
        let out = match self.foxglove.as_mut() {
            Some(f) => f.end_frame(tick),
            None => return Ok(()),
        };
        self.write_foxglove(&out)
    }

    /// Logs a warning on the Foxglove log (`/log`, name `recorder`) at sim time `time_s`
    /// (written at once).
    pub fn warning(&mut self, time_s: Option<f64>, message: &str) -> Result<(), RecordingError> {
        let out = match self.foxglove.as_mut() {
            Some(f) => {
                f.warning(time_s, message);
                f.take_logs()
            }
            None => return Ok(()),
        };
        self.write_foxglove(&out)
    }

    /// The Foxglove builder fed by this writer (`None` without Foxglove channels:
    /// [`RecordingInfo::foxglove`]).
    pub fn foxglove(&mut self) -> Option<&mut FoxgloveBuilder> {
        self.foxglove.as_mut()
    }

    /// Writes Foxglove messages, registering their schema and channel on first use.
    pub fn write_foxglove(&mut self, msgs: &[FoxgloveMessage]) -> Result<(), RecordingError> {
        for m in msgs {
            let channel_id = match self.foxglove_channels.get(&m.topic) {
                Some(id) => *id,
                None => {
                    let schema = match self.foxglove_schemas.get(m.schema_name) {
                        Some(id) => *id,
                        None => {
                            let id = self
                                .inner()?
                                .add_schema(
                                    m.schema_name,
                                    codec::SCHEMA_ENCODING,
                                    m.schema.as_bytes(),
                                )
                                .map_err(|e| self.mcap_err(e))?;
                            self.foxglove_schemas.insert(m.schema_name, id);
                            id
                        }
                    };
                    let id = self
                        .inner()?
                        .add_channel(schema, &m.topic, codec::MESSAGE_ENCODING, &BTreeMap::new())
                        .map_err(|e| self.mcap_err(e))?;
                    self.foxglove_channels.insert(m.topic.clone(), id);
                    id
                }
            };
            let seq = self.sequences.entry(channel_id).or_insert(0);
            let sequence = *seq;
            *seq = seq.wrapping_add(1);
            let header = MessageHeader {
                channel_id,
                sequence,
                log_time: m.log_time_ns,
                publish_time: m.log_time_ns,
            };
            let result = self.inner()?.write_to_known_channel(&header, &m.json);
            result.map_err(|e| self.mcap_err(e))?;
            self.stats.foxglove_messages += 1;
        }
        Ok(())
    }

    fn write_echelon<T: Payload>(&mut self, vehicle: &str, msg: &T) -> Result<(), RecordingError> {
        let channel_id = self.channel(vehicle, T::KIND)?;
        let seq = self.sequences.entry(channel_id).or_insert(0);
        let sequence = *seq;
        *seq = seq.wrapping_add(1);
        let t = msg.time_s();
        let log_time = if t.is_finite() && t > 0.0 {
            (t * 1e9).round() as u64
        } else {
            0
        };
        let header = MessageHeader {
            channel_id,
            sequence,
            log_time,
            publish_time: msg.stamp_wall_ns(),
        };
        let result = self
            .inner()?
            .write_to_known_channel(&header, &msg.to_json());
        result.map_err(|e| self.mcap_err(e))?;
        *self
            .stats
            .per_topic
            .entry(service_name(&self.swarm, vehicle, T::KIND))
            .or_insert(0) += 1;
        self.stats.messages += 1;
        Ok(())
    }

    /// Closes the current chunk and flushes it to the file: everything written so far survives
    /// a SIGKILL from now on.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        let result = self.inner()?.flush();
        result.map_err(|e| self.mcap_err(e))?;
        self.stats.flushes += 1;
        Ok(())
    }

    /// What was written so far.
    pub fn stats(&self) -> &WriteStats {
        &self.stats
    }

    /// Writes the summary section and footer, and flushes; returns the counts.
    pub fn finish(mut self) -> Result<WriteStats, RecordingError> {
        let mut mcap = self
            .mcap
            .take()
            .ok_or_else(|| RecordingError::Internal("writer already finished".into()))?;
        mcap.finish().map_err(|e| self.mcap_err(e))?;
        let stats = std::mem::take(&mut self.stats);
        let mut sink = mcap.into_inner();
        sink.flush().map_err(|source| RecordingError::Io {
            path: self.path.clone(),
            source,
        })?;
        Ok(stats)
    }

    /// Gives the file up after a write error, without finishing it: the sink is handed back
    /// with nothing more written to it (finishing would only try more writes on a disk that has
    /// just refused one, and could patch a chunk header after data that never reached the
    /// file). The file holds its complete chunks and a half-written last one, which
    /// [`crate::Recording::open`] skips. A `BufWriter`'s unwritten bytes (only ever those of
    /// that last chunk) are kept out too with [`BufWriter::into_parts`].
    pub fn abandon(mut self) -> Option<W> {
        self.mcap.take().map(mcap::Writer::into_inner)
    }

    /// Writes one frame of the single-process simulator as the processes would publish it:
    /// the clock tick, and per vehicle its truth, pose (when measured), command, reference
    /// (followers) and status. `names` are the scenario's vehicle names, in its order.
    pub fn write_frame(
        &mut self,
        names: &[String],
        record: &FrameRecord,
    ) -> Result<(), RecordingError> {
        let (k, t) = (record.frame, record.time_s);
        let stamp = monotonic_ns();
        for (name, v) in names.iter().zip(&record.vehicles) {
            let mut truth = echelon_messages::Truth {
                frame: k,
                time_s: t,
                stamp_wall_ns: stamp,
                command_frame: k.saturating_sub(1),
                flags: if v.on_ground {
                    echelon_messages::Truth::ON_GROUND
                } else {
                    0
                },
                ..Default::default()
            };
            truth.set_position(&v.truth.position_m);
            truth.set_velocity(&v.truth.velocity_mps);
            truth.set_attitude(&v.truth.attitude);
            truth.set_angular_velocity(&v.truth.angular_velocity_radps);
            truth.acceleration_ned_mps2 = echelon_messages::arr3(&v.truth.acceleration_mps2);
            self.write(name, &truth)?;
            if let Some(m) = &v.measurement {
                let mut pose = echelon_messages::wire::pose_of(m);
                pose.stamp_wall_ns = stamp;
                self.write(name, &pose)?;
            }
            let mut cmd = echelon_messages::wire::command_of(&v.output.command, k, t);
            cmd.stamp_wall_ns = stamp;
            self.write(name, &cmd)?;
            let mut r = echelon_messages::wire::reference_of(&v.output, k, t);
            r.stamp_wall_ns = stamp;
            self.write(name, &r)?;
            let mut s = echelon_messages::wire::status_of(&v.output.status, k, t);
            s.stamp_wall_ns = stamp;
            self.write(name, &s)?;
        }
        let tick = Tick {
            frame: k,
            time_s: t,
            stamp_wall_ns: stamp,
            lockstep: 1,
            ..Tick::default()
        };
        self.write(CLOCK_SOURCE, &tick)?;
        self.end_frame(&tick)
    }
}

impl<W: Write + Seek> Drop for RecordingWriter<W> {
    fn drop(&mut self) {
        if let Some(mut mcap) = self.mcap.take() {
            // The mcap writer's own Drop would finish the file too; be explicit.
            let _ = mcap.finish();
        }
    }
}

/// Appends one MCAP record (opcode, length, body).
fn put_record(out: &mut Vec<u8>, op: u8, body: &[u8]) {
    out.push(op);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

/// Appends an MCAP string (length-prefixed UTF-8).
fn put_string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

/// The end of the last complete top-level record of the data section of `file` (`len` bytes),
/// from the start: a half-written chunk (its length still the placeholder, or past the end of
/// the file) and whatever follows are not part of it, nor is a Data End record and what follows
/// it (a summary that could not be finished).
fn end_of_complete_records(file: &mut File, len: u64) -> std::io::Result<u64> {
    let mut magic = [0u8; 8];
    file.seek(SeekFrom::Start(0))?;
    file.read_exact(&mut magic)?;
    if magic[..] != *mcap::MAGIC {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "no MCAP magic at the start",
        ));
    }
    let mut pos = mcap::MAGIC.len() as u64;
    while pos + 9 <= len {
        let mut head = [0u8; 9];
        file.seek(SeekFrom::Start(pos))?;
        file.read_exact(&mut head)?;
        let mut length = [0u8; 8];
        length.copy_from_slice(&head[1..]);
        let end = (pos + 9).checked_add(u64::from_le_bytes(length));
        match end {
            Some(end)
                if end <= len
                    && head[0] != mcap::records::op::DATA_END
                    && head[0] != mcap::records::op::FOOTER =>
            {
                pos = end;
            }
            _ => break,
        }
    }
    Ok(pos)
}

/// Schema and channel id of the `/log` message [`seal_stopped`] appends (ids the writer, which
/// counts up from 1, does not reach).
const STOPPED_LOG_ID: u16 = u16::MAX;

/// Appends a schema, a channel and one `foxglove.Log` message on `/log` (level warning, name
/// `recorder`): "recording stopped at t = ... s (frame ...): REASON", at `why`'s `time_s`.
fn put_stopped_log(out: &mut Vec<u8>, why: &BTreeMap<String, String>) {
    use crate::foxglove;
    let stopped = crate::RecordingStopped::from_metadata(why);
    let message = stopped.as_ref().map_or_else(
        || "recording stopped".to_string(),
        std::string::ToString::to_string,
    );
    let time_s = stopped.as_ref().and_then(|s| s.time_s);
    let mut b = foxglove::FoxgloveBuilder::new(None);
    b.warning(time_s, &message);
    let Some(log) = b.take_logs().pop() else {
        return;
    };
    let mut schema = Vec::new();
    schema.extend_from_slice(&STOPPED_LOG_ID.to_le_bytes());
    put_string(&mut schema, log.schema_name);
    put_string(&mut schema, codec::SCHEMA_ENCODING);
    schema.extend_from_slice(&(log.schema.len() as u32).to_le_bytes());
    schema.extend_from_slice(log.schema.as_bytes());
    put_record(out, mcap::records::op::SCHEMA, &schema);
    let mut channel = Vec::new();
    channel.extend_from_slice(&STOPPED_LOG_ID.to_le_bytes());
    channel.extend_from_slice(&STOPPED_LOG_ID.to_le_bytes());
    put_string(&mut channel, &log.topic);
    put_string(&mut channel, codec::MESSAGE_ENCODING);
    channel.extend_from_slice(&0u32.to_le_bytes());
    put_record(out, mcap::records::op::CHANNEL, &channel);
    let mut msg = Vec::new();
    msg.extend_from_slice(&STOPPED_LOG_ID.to_le_bytes());
    msg.extend_from_slice(&0u32.to_le_bytes());
    msg.extend_from_slice(&log.log_time_ns.to_le_bytes());
    msg.extend_from_slice(&log.log_time_ns.to_le_bytes());
    msg.extend_from_slice(&log.json);
    put_record(out, mcap::records::op::MESSAGE, &msg);
}

/// Ends the file of a recording whose writing failed (after [`RecordingWriter::abandon`], or a
/// failed [`RecordingWriter::finish`]) as a valid MCAP file: cuts off what follows its last
/// complete record (the half-written chunk), then appends a metadata record
/// [`STOPPED_METADATA_NAME`] holding `why`, a `foxglove.Log` warning on `/log` saying it
/// (Foxglove's Log panel shows it; its own schema and channel records, ids 65535), a Data End
/// record, a footer without a summary
/// section and the closing magic (a few hundred bytes). Every MCAP reader then opens it and
/// reads its complete chunks linearly; [`crate::Recording::open`] sees the metadata as
/// [`crate::Recording::stopped_early`]. Returns the length kept before the appended end.
///
/// Cutting frees the broken chunk's space first, so on a full disk the end fits; if it does not
/// (or the disk fails again), the file is left cut at a record boundary, readable as before.
pub fn seal_stopped(path: &Path, why: &BTreeMap<String, String>) -> std::io::Result<u64> {
    // The room kept for this end (a full disk has none otherwise).
    let _ = std::fs::remove_file(seal_reserve_path(path));
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)?;
    let len = file.metadata()?.len();
    let keep = end_of_complete_records(&mut file, len)?;
    file.set_len(keep)?;
    let mut meta = Vec::new();
    put_string(&mut meta, STOPPED_METADATA_NAME);
    let mut map = Vec::new();
    for (k, v) in why {
        put_string(&mut map, k);
        put_string(&mut map, v);
    }
    meta.extend_from_slice(&(map.len() as u32).to_le_bytes());
    meta.extend_from_slice(&map);
    let mut end = Vec::new();
    put_record(&mut end, mcap::records::op::METADATA, &meta);
    put_stopped_log(&mut end, why);
    // A data section CRC of 0: not computed.
    put_record(&mut end, mcap::records::op::DATA_END, &0u32.to_le_bytes());
    // No summary section: summary_start, summary_offset_start and summary_crc all 0.
    put_record(&mut end, mcap::records::op::FOOTER, &[0u8; 20]);
    end.extend_from_slice(mcap::MAGIC);
    file.seek(SeekFrom::Start(keep))?;
    file.write_all(&end)?;
    file.flush()?;
    Ok(keep)
}

/// Bytes a recorder keeps free on its recording's file system for ending the file after a
/// full disk: [`seal_stopped`] writes about 1 KiB (the reason, a log record, the footer), and a
/// full disk may have no room left in the file's last page. Two pages: on a 256 KiB tmpfs
/// the section-4 recording stopped at frame 135-142 with them, about 192 without.
pub const SEAL_RESERVE_BYTES: usize = 8 * 1024;

/// The reserve file of the recording at `recording`: `.<file name>.reserve` beside it.
pub fn seal_reserve_path(recording: &Path) -> PathBuf {
    let name = recording
        .file_name()
        .map_or_else(|| "recording".into(), |n| n.to_string_lossy().into_owned());
    recording.with_file_name(format!(".{name}.reserve"))
}

/// [`SEAL_RESERVE_BYTES`] held in a file beside a recording while it is written (so that a
/// full disk still leaves room to end it, [`seal_stopped`] removes it first) and removed when
/// dropped. A recorder killed with SIGKILL leaves it behind; the launcher removes its run's.
#[derive(Debug)]
pub struct SealReserve(PathBuf);

impl SealReserve {
    /// Writes the reserve file of `recording` (zeros, so that the file system allocates them).
    pub fn make(recording: &Path) -> std::io::Result<Self> {
        let path = seal_reserve_path(recording);
        match std::fs::write(&path, vec![0u8; SEAL_RESERVE_BYTES]) {
            Ok(()) => Ok(Self(path)),
            Err(e) => {
                let _ = std::fs::remove_file(&path);
                Err(e)
            }
        }
    }
}

impl Drop for SealReserve {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Runs the single-process simulator on `scenario` for `duration_s` of sim time and records
/// every frame into `path` as swarm `swarm` (for tests and figures without processes).
pub fn record_simulation(
    scenario: &Scenario,
    duration_s: f64,
    swarm: &str,
    path: &Path,
) -> Result<WriteStats, RecordingError> {
    let mut sim = Simulation::new(scenario).map_err(|e| RecordingError::Scenario(e.to_string()))?;
    let names: Vec<String> = scenario.vehicles.iter().map(|v| v.name.clone()).collect();
    let mut writer = RecordingWriter::create(path, &RecordingInfo::with_scenario(swarm, scenario))?;
    let mut result = Ok(());
    sim.run(duration_s, |r| {
        if result.is_ok() {
            result = writer.write_frame(&names, r);
        }
    });
    result?;
    writer.finish()
}

#[cfg(test)]
mod tests {
    //! A writer whose file fails on purpose: the file reads back up to its last complete chunk.

    use super::{RecordingInfo, RecordingWriter};
    use crate::Recording;
    use echelon_messages::{Tick, Truth};
    use std::cell::RefCell;
    use std::io::{self, BufWriter, Seek, SeekFrom, Write};
    use std::path::Path;
    use std::rc::Rc;

    /// A file on a disk of `capacity` bytes: a write past it writes what fits, the next one
    /// fails with OS error `errno` (as tmpfs does with ENOSPC); overwriting written bytes
    /// always works.
    struct SmallDisk {
        data: Rc<RefCell<Vec<u8>>>,
        pos: usize,
        capacity: usize,
        errno: i32,
    }

    impl Write for SmallDisk {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            let mut data = self.data.borrow_mut();
            let room = self.capacity.saturating_sub(self.pos);
            let n = buf.len().min(room);
            if n == 0 && !buf.is_empty() {
                return Err(io::Error::from_raw_os_error(self.errno));
            }
            let end = self.pos + n;
            if data.len() < end {
                data.resize(end, 0);
            }
            data[self.pos..end].copy_from_slice(&buf[..n]);
            self.pos = end;
            Ok(n)
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Seek for SmallDisk {
        fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
            let len = self.data.borrow().len() as i64;
            let p = match to {
                SeekFrom::Start(p) => p as i64,
                SeekFrom::End(d) => len + d,
                SeekFrom::Current(d) => self.pos as i64 + d,
            };
            self.pos =
                usize::try_from(p).map_err(|_| io::Error::from(io::ErrorKind::InvalidInput))?;
            Ok(self.pos as u64)
        }
    }

    const VEHICLES: [&str; 3] = ["leader", "f1", "f2"];

    /// Writes frames (a tick and three truths each), closing a chunk every 10 frames, until the
    /// disk fails; returns the file's bytes, the last frame of the last chunk whose flush
    /// succeeded, and the error.
    fn record_until_full(capacity: usize, errno: i32) -> (Vec<u8>, Option<u64>, String) {
        let data = Rc::new(RefCell::new(Vec::new()));
        let disk = SmallDisk {
            data: Rc::clone(&data),
            pos: 0,
            capacity,
            errno,
        };
        let info = RecordingInfo {
            // Only flush closes chunks: the test knows where each one ends.
            chunk_size: 64 * 1024 * 1024,
            ..RecordingInfo::new("full")
        };
        let path = Path::new("full.mcap");
        let mut w = RecordingWriter::new(BufWriter::new(disk), path, &info).expect("header fits");
        let mut flushed: Option<u64> = None;
        let mut failure = None;
        'frames: for k in 0..100_000u64 {
            let t = k as f64 * 0.02;
            let tick = Tick {
                frame: k,
                time_s: t,
                ..Tick::default()
            };
            if let Err(e) = w.write("mocap", &tick) {
                failure = Some(e);
                break;
            }
            for (i, v) in VEHICLES.iter().enumerate() {
                let mut truth = Truth {
                    frame: k,
                    time_s: t,
                    ..Truth::default()
                };
                truth.set_position(&nalgebra::Vector3::new(t.sin(), t.cos(), -(i as f64)));
                if let Err(e) = w.write(v, &truth) {
                    failure = Some(e);
                    break 'frames;
                }
            }
            if k % 10 == 9 {
                match w.flush() {
                    Ok(()) => flushed = Some(k),
                    Err(e) => {
                        failure = Some(e);
                        break;
                    }
                }
            }
        }
        let failure = failure.expect("the disk filled up");
        // Nothing more reaches the disk: not the BufWriter's rest, not a finishing summary.
        let sink = w.abandon().expect("a sink");
        let (disk, _unwritten) = sink.into_parts();
        drop(disk);
        let bytes = data.borrow().clone();
        assert!(bytes.len() <= capacity);
        (bytes, flushed, failure.to_string())
    }

    fn check_reads_back_to_the_last_complete_chunk(errno: i32) {
        let capacity = 48 * 1024;
        let (bytes, flushed, failure) = record_until_full(capacity, errno);
        let last = flushed.expect("at least one chunk was complete before the disk filled up");
        assert!(last >= 29, "only {last} frames fit in {capacity} bytes");
        assert!(
            failure.contains(&io::Error::from_raw_os_error(errno).to_string()),
            "the error names the OS's reason: {failure}"
        );
        let rec = Recording::from_bytes(&bytes, Path::new("full.mcap")).expect("opens");
        assert!(!rec.complete, "no summary was written");
        // Every frame of the complete chunks, and none of the half-written one.
        let frames: Vec<u64> = rec.clock.iter().map(|t| t.frame).collect();
        assert_eq!(frames, (0..=last).collect::<Vec<_>>());
        for v in VEHICLES {
            let truth: Vec<u64> = rec.vehicles[v].truth.iter().map(|t| t.frame).collect();
            assert_eq!(truth, (0..=last).collect::<Vec<_>>(), "{v}");
        }
        assert_eq!(rec.undecodable, 0);
        assert_eq!(rec.metadata["echelon"]["swarm"], "full");

        // Ended by the recorder: a valid MCAP file, which a strict reader (end magic required,
        // no error tolerated) reads to its end, with the same messages; ours says why.
        let path = std::env::temp_dir().join(format!(
            "echelon-sealed-{}-{errno}.mcap",
            std::process::id()
        ));
        std::fs::write(&path, &bytes).expect("write");
        let stopped = crate::RecordingStopped {
            frame: Some(last + 3),
            time_s: Some((last + 3) as f64 * 0.02),
            reason: failure.clone(),
        };
        let kept = super::seal_stopped(&path, &stopped.to_metadata()).expect("sealed");
        assert!(
            kept < bytes.len() as u64,
            "the half-written chunk is cut off"
        );
        let sealed = std::fs::read(&path).expect("read");
        let _ = std::fs::remove_file(&path);
        let strict: Vec<u64> = mcap::MessageStream::new(&sealed)
            .expect("a valid MCAP file")
            .map(|m| m.expect("every record reads").log_time)
            .collect();
        assert_eq!(
            strict.len(),
            rec.channels.iter().map(|c| c.messages).sum::<u64>() as usize + 1,
            "every message, and the seal's log"
        );
        let again = Recording::from_bytes(&sealed, Path::new("full.mcap")).expect("opens");
        assert_eq!(again.clock, rec.clock);
        assert_eq!(again.vehicles, rec.vehicles);
        assert!(!again.complete, "no summary section");
        assert_eq!(again.stopped_early.as_ref(), Some(&stopped));
        assert_eq!(again.stopped_at, Some(stopped.to_string()));
        // Foxglove's log says it too.
        let logs: Vec<_> = again
            .foxglove_channels
            .iter()
            .filter(|c| c.topic == "/log" && c.schema_name == "foxglove.Log")
            .collect();
        assert_eq!(logs.len(), 1);
        assert_eq!(logs[0].messages, 1);
    }

    #[test]
    fn a_full_disk_leaves_the_file_readable_up_to_its_last_complete_chunk() {
        check_reads_back_to_the_last_complete_chunk(libc::ENOSPC);
    }

    #[test]
    fn an_io_error_leaves_the_file_readable_up_to_its_last_complete_chunk() {
        check_reads_back_to_the_last_complete_chunk(libc::EIO);
    }
}
