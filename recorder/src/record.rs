//! The recorder process: every topic of a swarm into one MCAP file ([`run_recorder`]).
//!
//! Loop, until stopped:
//! 1. wait on the clock `<swarm>/mocap/frame` for at most [`RecorderConfig::poll`] (a
//!    `Waiter`: no busy spinning; a signal interrupts the wait);
//! 2. drain the clock, then the fault topic `<swarm>/faults/fault` (swarm-wide, like the clock)
//!    and every vehicle subscriber (queues hold 64 samples, so every one is drained on every
//!    pass), writing each message;
//! 3. with an observer name: publish a `Tick` on `<swarm>/<observer>/frame` whose `frame` is
//!    the newest clock frame received before step 2: everything published before that tick
//!    is now in the file's writer. The lockstep mocap emulator does not run more than a few
//!    frames ahead of that acknowledgement, so a lockstep recording holds every message;
//! 4. every [`RecorderConfig::discover_every`], look for new vehicles of every kind (late
//!    joiners) and subscribe; every [`RecorderConfig::flush_every`], close the current chunk.
//!
//! Stops on the `stop` flag (set by SIGINT/SIGTERM in the binary), or with a duration: once
//! a clock tick at or past the duration has been recorded (plus [`RecorderConfig::grace`] to
//! take the messages of that frame), or once the duration has passed on the wall clock and the
//! clock has been silent for [`RecorderConfig::clock_silence`]. The file is then finished
//! (summary and index). Without a duration the recorder never stops by itself.
//!
//! A write that fails (a full disk, EIO) stops the recording, not the recorder: the file is
//! given up as it is ([`RecordingWriter::abandon`]: readable up to its last complete chunk,
//! closed at most [`RecorderConfig::flush_every`] of wall time or [`RecorderConfig::chunk_size`]
//! bytes before), ended as a valid MCAP file ([`crate::writer::seal_stopped`]), the caller
//! hears it once
//! ([`RecorderEvent::Stopped`], with when and why: [`RecordingStopped`]), and the loop goes on
//! draining every topic and acknowledging the clock, so that a lockstep flight is neither
//! slowed nor stopped, until it would have stopped anyway. [`RecorderStats::stopped`] says so
//! at the end.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use echelon_bus::{
    Bus, CLOCK_SOURCE, Claim, FAULT_SOURCE, Role, Subscriber, TopicKind, WaitOutcome, Waiter,
};
use echelon_core::scenario::Scenario;
use echelon_messages::{Command, FaultEvent, Pose, Reference, Status, Tick, Truth};

use crate::codec::Payload;
use crate::error::RecordingError;
use crate::writer::{RecordingInfo, RecordingWriter, WriteStats};

use echelon_bus::say;

/// What [`run_recorder`] does.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// The swarm to record.
    pub swarm: String,
    /// The MCAP file to write (truncated).
    pub out: PathBuf,
    /// The iceoryx2 node name of the recorder.
    pub node_name: String,
    /// The scenario being flown (stored in the file).
    pub scenario: Option<Scenario>,
    /// Publish acknowledgements on `<swarm>/<observer>/frame` (lockstep flow control).
    pub observer_name: Option<String>,
    /// Stop after this much sim time (see the module doc); `None`: only on `stop`.
    pub duration_s: Option<f64>,
    /// Longest wait for the clock per pass.
    pub poll: Duration,
    /// How often to look for new topics.
    pub discover_every: Duration,
    /// How often to close the current chunk.
    pub flush_every: Duration,
    /// With a duration: how long the clock must be silent (after the duration on the wall
    /// clock) to stop.
    pub clock_silence: Duration,
    /// With a duration: how long to keep draining after the last frame's tick.
    pub grace: Duration,
    /// Uncompressed chunk size, bytes.
    pub chunk_size: u64,
    /// The flight's length, stored in the file ([`crate::writer::RecordingInfo::flight_duration_s`]);
    /// not a stop condition.
    pub flight_duration_s: Option<f64>,
}

impl RecorderConfig {
    /// Defaults: node `recorder`, 10 ms poll, discovery every 0.5 s, flush every 1 s, 2 s of
    /// clock silence, 0.3 s grace, 256 KiB chunks.
    pub fn new(swarm: &str, out: impl Into<PathBuf>) -> Self {
        Self {
            swarm: swarm.to_string(),
            out: out.into(),
            node_name: "recorder".to_string(),
            scenario: None,
            observer_name: None,
            duration_s: None,
            poll: Duration::from_millis(10),
            discover_every: Duration::from_millis(500),
            flush_every: Duration::from_secs(1),
            clock_silence: Duration::from_secs(2),
            grace: Duration::from_millis(300),
            chunk_size: crate::writer::DEFAULT_CHUNK_SIZE,
            flight_duration_s: None,
        }
    }
}

/// Why [`run_recorder`] stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The `stop` flag (a signal).
    Stopped,
    /// The clock reached the duration.
    DurationReached,
    /// The duration passed and the clock fell silent.
    ClockSilent,
}

/// Why the recorder stopped, in words ("stopped by a signal").
impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Stopped => "stopped by a signal",
            Self::DurationReached => "the duration was reached",
            Self::ClockSilent => "the clock fell silent after the duration",
        })
    }
}

/// What [`run_recorder`] did.
#[derive(Debug, Clone)]
pub struct RecorderStats {
    /// What was written.
    pub written: WriteStats,
    /// The newest clock frame recorded.
    pub last_frame: Option<u64>,
    /// Acknowledgements published.
    pub acks: u64,
    /// Samples the subscribers rejected (non-finite, backwards, superseded).
    pub rejected: u64,
    /// Topics subscribed to (the clock and the fault topic included).
    pub topics: usize,
    /// Why it stopped.
    pub reason: StopReason,
    /// When the recording stopped early because its file could not be written: when and why
    /// (`written` then counts what was handed to the file before; the messages of its last,
    /// incomplete chunk are not in it).
    pub stopped: Option<RecordingStopped>,
}

/// A recording that stopped early because its file could not be written: when (the newest
/// clock frame the recorder had when the write failed) and why.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingStopped {
    /// The newest clock frame received when the write failed (`None`: before the first).
    pub frame: Option<u64>,
    /// Its sim time, s.
    pub time_s: Option<f64>,
    /// Why: the write error, with the file (`runs/x/recording.mcap: No space left on device
    /// (os error 28)`).
    pub reason: String,
}

impl RecordingStopped {
    /// What [`Self::line`] starts with.
    pub const LINE_PREFIX: &'static str = "echelon-recorder: recording stopped ";

    /// The line the recorder prints on its standard output for its launcher
    /// (`echelon-recorder: recording stopped at t = 5.32 s (frame 266): REASON`), which
    /// [`Self::parse_line`] reads back.
    pub fn line(&self) -> String {
        format!("echelon-recorder: {self}")
    }

    /// Reads a [`Self::line`]; `None` for any other line.
    pub fn parse_line(line: &str) -> Option<Self> {
        let rest = line.trim_end().strip_prefix(Self::LINE_PREFIX)?;
        if let Some(reason) = rest.strip_prefix("before the first frame: ") {
            return Some(Self {
                frame: None,
                time_s: None,
                reason: reason.to_string(),
            });
        }
        let rest = rest.strip_prefix("at t = ")?;
        let (time, rest) = rest.split_once(" s (frame ")?;
        let (frame, reason) = rest.split_once("): ")?;
        Some(Self {
            frame: Some(frame.parse().ok()?),
            time_s: Some(time.parse().ok()?),
            reason: reason.to_string(),
        })
    }

    /// The metadata record that ends a stopped recording's file
    /// ([`crate::writer::seal_stopped`]): `frame`, `time_s` (absent before the first frame) and
    /// `reason`.
    pub fn to_metadata(&self) -> std::collections::BTreeMap<String, String> {
        let mut m = std::collections::BTreeMap::new();
        if let (Some(k), Some(t)) = (self.frame, self.time_s) {
            m.insert("frame".to_string(), k.to_string());
            m.insert("time_s".to_string(), t.to_string());
        }
        m.insert("reason".to_string(), self.reason.clone());
        m
    }

    /// Reads [`Self::to_metadata`] back; `None` without a `reason`.
    pub fn from_metadata(m: &std::collections::BTreeMap<String, String>) -> Option<Self> {
        Some(Self {
            frame: m.get("frame").and_then(|k| k.parse().ok()),
            time_s: m.get("time_s").and_then(|t| t.parse().ok()),
            reason: m.get("reason")?.clone(),
        })
    }

    /// `at t = 5.32 s (frame 266)`, or `before the first frame`.
    pub fn when(&self) -> String {
        match (self.time_s, self.frame) {
            (Some(t), Some(k)) => format!("at t = {t:.2} s (frame {k})"),
            _ => "before the first frame".to_string(),
        }
    }
}

/// `recording stopped at t = 5.32 s (frame 266): REASON`.
impl std::fmt::Display for RecordingStopped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "recording stopped {}: {}", self.when(), self.reason)
    }
}

/// What [`run_recorder_with`] tells its caller while it runs.
#[derive(Debug, Clone, Copy)]
pub enum RecorderEvent<'a> {
    /// The initial subscriptions and the acknowledgement publisher exist (a launcher or test may
    /// start its clock now: nothing published from then on is missed), with the number of
    /// topics subscribed to.
    Ready {
        /// Topics subscribed to (the clock and the fault topic included).
        topics: usize,
    },
    /// The file could not be written: the recording stopped (the recorder goes on
    /// acknowledging the clock). Told once.
    Stopped(&'a RecordingStopped),
}

/// A subscriber of any per-vehicle kind.
enum AnySubscriber {
    Truth(Subscriber<Truth>),
    Pose(Subscriber<Pose>),
    Cmd(Subscriber<Command>),
    Reference(Subscriber<Reference>),
    Status(Subscriber<Status>),
}

struct Topic {
    vehicle: String,
    kind: TopicKind,
    sub: AnySubscriber,
}

/// The file being written, or `None` once the recording stopped (everything is then drained
/// and dropped).
type Sink = Option<RecordingWriter>;

/// Writes `m` unless the recording stopped or a write of this pass already failed.
fn write_one<T: Payload>(
    writer: &mut Sink,
    vehicle: &str,
    m: &T,
    first_error: &mut Option<RecordingError>,
) {
    if first_error.is_none()
        && let Some(w) = writer
        && let Err(e) = w.write(vehicle, m)
    {
        *first_error = Some(e);
    }
}

fn drain_into<T: Payload>(
    sub: &mut Subscriber<T>,
    vehicle: &str,
    writer: &mut Sink,
    first_error: &mut Option<RecordingError>,
) {
    sub.drain(|m| write_one(writer, vehicle, &m, first_error));
}

/// The Foxglove channels of one pass ([`RecordingWriter::end_frame`]): the warnings of the
/// pass on `/log` (at the newest frame's time `at`), then, when a clock tick arrived in the
/// pass, the end of its frame with every sample drained so far.
fn foxglove_pass(
    writer: &mut Sink,
    newest: Option<Tick>,
    at: Option<Tick>,
    warnings: &mut Vec<String>,
    first_error: &mut Option<RecordingError>,
) {
    let Some(w) = writer else {
        warnings.clear();
        return;
    };
    for message in warnings.drain(..) {
        if first_error.is_none()
            && let Err(e) = w.warning(at.map(|t| t.time_s), &message)
        {
            *first_error = Some(e);
        }
    }
    if first_error.is_none()
        && let Some(t) = newest
        && let Err(e) = w.end_frame(&t)
    {
        *first_error = Some(e);
    }
}

/// Gives the file up after `error` (module doc), ends it cleanly ([`seal`]) and says when and
/// why.
fn stop_recording(
    writer: &mut Sink,
    written: &mut WriteStats,
    error: &RecordingError,
    last: Option<Tick>,
    path: &std::path::Path,
) -> RecordingStopped {
    if let Some(w) = writer.take() {
        *written = w.stats().clone();
        // Nothing more is written: not the buffer's rest (part of the broken chunk), no summary.
        if let Some(buffered) = w.abandon() {
            drop(buffered.into_parts());
        }
    }
    let stopped = RecordingStopped {
        frame: last.map(|t| t.frame),
        time_s: last.map(|t| t.time_s),
        reason: error.to_string(),
    };
    seal(path, &stopped);
    stopped
}

/// Ends a stopped recording's file as a valid MCAP file ([`crate::writer::seal_stopped`]);
/// when that fails too, the file stays readable up to its last complete chunk all the same.
fn seal(path: &std::path::Path, stopped: &RecordingStopped) {
    if let Err(e) = crate::writer::seal_stopped(path, &stopped.to_metadata()) {
        say!(
            "echelon-recorder: could not end {} after the failed write ({e}); it is readable up to its last complete chunk all the same",
            path.display()
        );
    }
}

impl Topic {
    fn open(bus: &Bus, vehicle: &str, kind: TopicKind) -> Result<Topic, String> {
        let e = |e: &dyn std::fmt::Display| e.to_string();
        let sub = match kind {
            TopicKind::Truth => {
                AnySubscriber::Truth(bus.subscriber(vehicle, kind).map_err(|x| e(&x))?)
            }
            TopicKind::Pose => {
                AnySubscriber::Pose(bus.subscriber(vehicle, kind).map_err(|x| e(&x))?)
            }
            TopicKind::Cmd => AnySubscriber::Cmd(bus.subscriber(vehicle, kind).map_err(|x| e(&x))?),
            TopicKind::Reference => {
                AnySubscriber::Reference(bus.subscriber(vehicle, kind).map_err(|x| e(&x))?)
            }
            TopicKind::Status => {
                AnySubscriber::Status(bus.subscriber(vehicle, kind).map_err(|x| e(&x))?)
            }
            TopicKind::Frame => return Err("the clock is not a vehicle topic".into()),
            TopicKind::Fault => {
                return Err("the fault topic is swarm-wide, not a vehicle topic".into());
            }
        };
        Ok(Topic {
            vehicle: vehicle.to_string(),
            kind,
            sub,
        })
    }

    fn drain(&mut self, writer: &mut Sink, first_error: &mut Option<RecordingError>) {
        let v = self.vehicle.as_str();
        match &mut self.sub {
            AnySubscriber::Truth(s) => drain_into(s, v, writer, first_error),
            AnySubscriber::Pose(s) => drain_into(s, v, writer, first_error),
            AnySubscriber::Cmd(s) => drain_into(s, v, writer, first_error),
            AnySubscriber::Reference(s) => drain_into(s, v, writer, first_error),
            AnySubscriber::Status(s) => drain_into(s, v, writer, first_error),
        }
    }

    fn rejected(&self) -> u64 {
        match &self.sub {
            AnySubscriber::Truth(s) => s.counters().rejected(),
            AnySubscriber::Pose(s) => s.counters().rejected(),
            AnySubscriber::Cmd(s) => s.counters().rejected(),
            AnySubscriber::Reference(s) => s.counters().rejected(),
            AnySubscriber::Status(s) => s.counters().rejected(),
        }
    }
}

/// The per-vehicle kinds the recorder looks for.
pub const RECORDED_KINDS: [TopicKind; 5] = [
    TopicKind::Truth,
    TopicKind::Pose,
    TopicKind::Cmd,
    TopicKind::Reference,
    TopicKind::Status,
];

fn bus_err(what: &str, e: impl std::fmt::Display) -> RecordingError {
    RecordingError::Internal(format!("bus: {what}: {e}"))
}

/// Subscribes to every `(vehicle, kind)` topic not yet subscribed to: those discovered on the
/// bus and, when the scenario is known, every one of its vehicles' topics at once, before they
/// exist (opening creates the service), so that nothing a late-starting process publishes from
/// its first frame on is missed.
///
/// Every warning it prints is also handed to `warnings` (for the Foxglove log).
fn discover(
    bus: &Bus,
    scenario: Option<&Scenario>,
    topics: &mut Vec<Topic>,
    warned: &mut Vec<String>,
    warnings: &mut Vec<String>,
) {
    // One listing of the swarm's services for every kind.
    let listed = match bus.discover_topics(&RECORDED_KINDS) {
        Ok(v) => v,
        Err(e) => {
            let w = format!("cannot list the swarm's topics: {e}");
            say!("echelon-recorder: {w}");
            warnings.push(w);
            Vec::new()
        }
    };
    for kind in RECORDED_KINDS {
        let mut vehicles: Vec<String> = listed
            .iter()
            .filter(|(k, _)| *k == kind)
            .map(|(_, v)| v.clone())
            .collect();
        if let Some(s) = scenario {
            vehicles.extend(s.vehicles.iter().map(|v| v.name.clone()));
        }
        for vehicle in vehicles {
            if topics
                .iter()
                .any(|t| t.kind == kind && t.vehicle == vehicle)
            {
                continue;
            }
            match Topic::open(bus, &vehicle, kind) {
                Ok(t) => topics.push(t),
                Err(e) => {
                    let key = format!("{vehicle}/{kind}");
                    if !warned.contains(&key) {
                        let w = format!("cannot subscribe to {key} (will retry): {e}");
                        say!("echelon-recorder: {w}");
                        warnings.push(w);
                        warned.push(key);
                    }
                }
            }
        }
    }
}

/// Acknowledges frame `t` on the observer's topic (when it has one and has not acknowledged
/// that frame yet): the lockstep clock may then run `lag` frames past it.
fn acknowledge(
    ack: &mut Option<echelon_bus::Publisher<Tick>>,
    t: &Tick,
    acked: &mut Option<u64>,
    acks: &mut u64,
) -> Result<(), RecordingError> {
    if let Some(ack) = ack
        && *acked != Some(t.frame)
    {
        ack.publish(&t.acknowledgement())
            .map_err(|e| bus_err("acknowledge", e))?;
        *acked = Some(t.frame);
        *acks += 1;
    }
    Ok(())
}

/// Records the swarm of `config` until stopped (module doc). `stop` is polled at least every
/// [`RecorderConfig::poll`]; a handled signal also cuts the current wait short.
pub fn run_recorder(
    config: &RecorderConfig,
    stop: &AtomicBool,
) -> Result<RecorderStats, RecordingError> {
    run_recorder_with(config, stop, |_| {})
}

/// Like [`run_recorder`], telling `on_event` when it is ready and when the recording stopped
/// early ([`RecorderEvent`]). An error is returned only when the recording cannot start (the
/// file cannot be created, the bus cannot be opened) or the bus fails; a file that cannot be
/// written later stops the recording, not the recorder (module doc).
pub fn run_recorder_with(
    config: &RecorderConfig,
    stop: &AtomicBool,
    mut on_event: impl FnMut(RecorderEvent<'_>),
) -> Result<RecorderStats, RecordingError> {
    let info = match &config.scenario {
        Some(s) => RecordingInfo::with_scenario(&config.swarm, s),
        None => RecordingInfo::new(&config.swarm),
    };
    let info = RecordingInfo {
        chunk_size: config.chunk_size,
        flight_duration_s: config.flight_duration_s,
        ..info
    };
    // One recorder per observer name (it acknowledges the clock under it): refused before it
    // makes its file. Declared first: dropped last, after the bus.
    let mut claim = match &config.observer_name {
        Some(name) => Some(
            Claim::take(&config.swarm, Role::Recorder(name.clone()))
                .map_err(RecordingError::Claim)?,
        ),
        None => None,
    };
    // Dropped after every port.
    let bus = Bus::open(&config.swarm, &config.node_name).map_err(|e| bus_err("open", e))?;
    if let Some(c) = &mut claim {
        c.record_node(&bus).map_err(RecordingError::Claim)?;
    }
    let mut writer: Sink = Some(RecordingWriter::create(&config.out, &info)?);
    // Room to end the file on a full disk; without it the file still reads back up to its
    // last complete chunk.
    let _reserve = match crate::writer::SealReserve::make(&config.out) {
        Ok(r) => Some(r),
        Err(e) => {
            say!(
                "echelon-recorder: cannot keep {} bytes free beside {} ({e}): on a full disk its end may not be written",
                crate::writer::SEAL_RESERVE_BYTES,
                config.out.display()
            );
            None
        }
    };
    let mut written = WriteStats::default();
    let mut stopped: Option<RecordingStopped> = None;
    let mut clock = bus
        .subscriber::<Tick>(CLOCK_SOURCE, TopicKind::Frame)
        .map_err(|e| bus_err("clock", e))?;
    // Swarm-wide like the clock: opened (created) at once, so that no fault published from the
    // first frame on is missed.
    let mut faults = bus
        .subscriber::<FaultEvent>(FAULT_SOURCE, TopicKind::Fault)
        .map_err(|e| bus_err("fault topic", e))?;
    let mut topics: Vec<Topic> = Vec::new();
    let mut warned = Vec::new();
    let mut warnings = Vec::new();
    discover(
        &bus,
        config.scenario.as_ref(),
        &mut topics,
        &mut warned,
        &mut warnings,
    );
    // The acknowledgement topic exists only once the initial subscriptions do: a flow-
    // controlled clock can wait for it before its first frame.
    let mut ack = match &config.observer_name {
        Some(name) => Some(
            bus.publisher::<Tick>(name, TopicKind::Frame)
                .map_err(|e| bus_err("observer acknowledgement", e))?,
        ),
        None => None,
    };
    let mut waiter = Waiter::new().map_err(|e| bus_err("waiter", e))?;
    waiter.attach(&clock).map_err(|e| bus_err("waiter", e))?;
    let mut last_tick: Option<Tick> = None;
    let mut acked: Option<u64> = None;
    let mut acks = 0u64;
    let mut first_error: Option<RecordingError> = None;
    // Joining a swarm that flies (a restarted recorder): acknowledge the newest frame before
    // saying it is ready, so that the clock waits for it from here on (the barrier takes an
    // observer back on a new acknowledgement) and nothing after its ready line is lost to a
    // clock that ran on. Its topics' samples of that frame are in its queues already.
    clock.drain(|t| {
        write_one(&mut writer, CLOCK_SOURCE, &t, &mut first_error);
        last_tick = Some(t);
    });
    if let Some(t) = last_tick {
        acknowledge(&mut ack, &t, &mut acked, &mut acks)?;
    }
    on_event(RecorderEvent::Ready {
        topics: topics.len() + 2,
    });

    let start = Instant::now();
    let mut last_discover = Instant::now();
    let mut last_flush = Instant::now();
    let mut last_clock = Instant::now();
    let mut discoveries = 0u64;
    let mut grace_until: Option<Instant> = None;
    let reason = loop {
        if stop.load(Ordering::Relaxed) {
            break StopReason::Stopped;
        }
        match waiter.wait(config.poll) {
            Ok(WaitOutcome::Interrupted) => {
                if stop.load(Ordering::Relaxed) {
                    break StopReason::Stopped;
                }
            }
            Ok(_) => {}
            Err(e) => return Err(bus_err("wait", e)),
        }
        // The clock first: everything published before these ticks is in the queues now.
        let mut newest: Option<Tick> = None;
        clock.drain(|t| {
            write_one(&mut writer, CLOCK_SOURCE, &t, &mut first_error);
            newest = Some(t);
        });
        drain_into(&mut faults, FAULT_SOURCE, &mut writer, &mut first_error);
        for topic in &mut topics {
            topic.drain(&mut writer, &mut first_error);
        }
        foxglove_pass(
            &mut writer,
            newest,
            newest.or(last_tick),
            &mut warnings,
            &mut first_error,
        );
        if let Some(e) = first_error.take() {
            let s = stop_recording(
                &mut writer,
                &mut written,
                &e,
                newest.or(last_tick),
                &config.out,
            );
            on_event(RecorderEvent::Stopped(&s));
            stopped = Some(s);
        }
        if let Some(t) = newest {
            last_clock = Instant::now();
            last_tick = Some(t);
            acknowledge(&mut ack, &t, &mut acked, &mut acks)?;
            if let Some(d) = config.duration_s
                && grace_until.is_none()
                && t.time_s >= d - 1e-9
            {
                grace_until = Some(Instant::now() + config.grace);
            }
        }
        let now = Instant::now();
        if grace_until.is_some_and(|g| now >= g) {
            break StopReason::DurationReached;
        }
        if let Some(d) = config.duration_s
            && now.duration_since(start).as_secs_f64() >= d
            && now.duration_since(last_clock) >= config.clock_silence
        {
            break StopReason::ClockSilent;
        }
        if now.duration_since(last_discover) >= config.discover_every {
            discover(
                &bus,
                config.scenario.as_ref(),
                &mut topics,
                &mut warned,
                &mut warnings,
            );
            discoveries += 1;
            if discoveries.is_multiple_of(20) {
                bus.cleanup_dead_nodes();
            }
            last_discover = now;
        }
        if now.duration_since(last_flush) >= config.flush_every {
            if let Some(Err(e)) = writer.as_mut().map(RecordingWriter::flush) {
                let s = stop_recording(&mut writer, &mut written, &e, last_tick, &config.out);
                on_event(RecorderEvent::Stopped(&s));
                stopped = Some(s);
            }
            last_flush = now;
        }
    };
    // Whatever arrived since the last pass.
    let mut newest: Option<Tick> = None;
    clock.drain(|t| {
        write_one(&mut writer, CLOCK_SOURCE, &t, &mut first_error);
        newest = Some(t);
    });
    if newest.is_some() {
        last_tick = newest;
    }
    drain_into(&mut faults, FAULT_SOURCE, &mut writer, &mut first_error);
    for topic in &mut topics {
        topic.drain(&mut writer, &mut first_error);
    }
    foxglove_pass(
        &mut writer,
        newest,
        last_tick,
        &mut warnings,
        &mut first_error,
    );
    if let Some(e) = first_error.take() {
        let s = stop_recording(&mut writer, &mut written, &e, last_tick, &config.out);
        on_event(RecorderEvent::Stopped(&s));
        stopped = Some(s);
    }
    let rejected = topics.iter().map(Topic::rejected).sum::<u64>()
        + clock.counters().rejected()
        + faults.counters().rejected();
    let topic_count = topics.len() + 2;
    drop(waiter);
    drop(ack);
    drop(topics);
    drop(faults);
    drop(clock);
    if let Some(w) = writer.take() {
        let counted = w.stats().clone();
        match w.finish() {
            Ok(stats) => written = stats,
            Err(e) => {
                // The summary could not be written: the chunks before it are in the file.
                written = counted;
                let s = RecordingStopped {
                    frame: last_tick.map(|t| t.frame),
                    time_s: last_tick.map(|t| t.time_s),
                    reason: e.to_string(),
                };
                seal(&config.out, &s);
                on_event(RecorderEvent::Stopped(&s));
                stopped = Some(s);
            }
        }
    }
    drop(bus);
    Ok(RecorderStats {
        written,
        last_frame: last_tick.map(|t| t.frame),
        acks,
        rejected,
        topics: topic_count,
        reason,
        stopped,
    })
}

#[cfg(test)]
mod tests {
    use super::RecordingStopped;

    #[test]
    fn a_stopped_recording_reads_back_from_its_line_and_its_metadata() {
        let s = RecordingStopped {
            frame: Some(266),
            time_s: Some(5.32),
            reason: "runs/x/recording.mcap: No space left on device (os error 28)".into(),
        };
        let line = s.line();
        assert_eq!(
            line,
            "echelon-recorder: recording stopped at t = 5.32 s (frame 266): runs/x/recording.mcap: No space left on device (os error 28)"
        );
        assert_eq!(
            RecordingStopped::parse_line(&format!("{line}\n")),
            Some(s.clone())
        );
        assert_eq!(RecordingStopped::from_metadata(&s.to_metadata()), Some(s));
        let early = RecordingStopped {
            frame: None,
            time_s: None,
            reason: "x: Input/output error (os error 5)".into(),
        };
        assert_eq!(
            RecordingStopped::parse_line(&early.line()),
            Some(early.clone())
        );
        assert_eq!(
            RecordingStopped::from_metadata(&early.to_metadata()),
            Some(early)
        );
        for other in [
            "echelon-recorder: recording swarm s into f (16 topics)",
            "echelon-recorder: recording stopped at t = x s (frame 1): why",
            "",
        ] {
            assert_eq!(RecordingStopped::parse_line(other), None, "{other:?}");
        }
    }
}
