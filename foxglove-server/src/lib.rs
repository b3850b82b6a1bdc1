//! # echelon-foxglove
//!
//! A live [Foxglove](https://foxglove.dev) WebSocket server for a running swarm
//! ([`run_server`], the `echelon-foxglove` binary), on the official Foxglove SDK's server
//! (`foxglove` 0.30.3, no TLS). Open Foxglove, "Open connection", `ws://127.0.0.1:8765`.
//!
//! **Channels**: exactly those of a recording ([`echelon_recorder::writer`]): one per topic
//! `<swarm>/<vehicle>/<kind>` (truth, pose, cmd, reference, status of every vehicle, found as the
//! recorder finds them, late joiners included), the clock `<swarm>/mocap/frame` and the fault
//! topic `<swarm>/faults/fault`; message encoding `json`, the payload's JSON Schema (encoding
//! `jsonschema`) under its schema name (`echelon::Truth.v1`, ...), channel metadata `vehicle` and
//! `kind`; each message's log time is its sim time in ns. Extra channels (Foxglove's well-known
//! schemas) plug in through [`scene::SceneChannels`].
//!
//! **Never slows the swarm.** Two threads with a bounded queue between them (the *bridge*,
//! [`ServerConfig::queue`] samples):
//! - the *bus side* (the calling thread) waits on every topic (one wait set, woken by each
//!   publication, so a sample is on its way as soon as it is published), drains every subscriber (iceoryx2
//!   queues of 64 samples, overwritten oldest first: a publisher never waits for it) and offers
//!   each sample to the bridge without blocking; a full bridge drops the sample and counts it
//!   ([`ServerStats::dropped`]). With [`ServerConfig::observer`] it also acknowledges each clock
//!   frame once drained (the recorder's lockstep protocol), holding the claim
//!   `recorder.<observer>`: the clock then waits for the server, never for a WebSocket client.
//! - the *WebSocket side* (a thread of its own) encodes each sample as JSON (only when a client
//!   is subscribed to its channel), hands it to the SDK's server, then asks the
//!   [`scene::SceneChannels`] for extra messages. The SDK queues each client's messages in a
//!   backlog of [`ServerConfig::backlog`] messages and never blocks the caller: for a slow
//!   client the oldest queued message is dropped (`send_lossy` in the SDK's
//!   `websocket/connected_client`); the SDK does not count those drops (its lossy-send result is
//!   discarded in 0.30.3), so [`ServerStats`] counts what the bridge dropped and what was handed
//!   to the SDK. A client whose *control* queue fills is disconnected by the SDK.
//!
//! Without `observer` the server is invisible to the flight: killing it (even with SIGKILL)
//! changes nothing (tested: a lockstep run's summary stays bit-identical).
//!
//! ```no_run
//! use std::sync::atomic::AtomicBool;
//! use echelon_foxglove::{ServerConfig, run_server, scene::NoScene};
//!
//! let stop = AtomicBool::new(false);
//! let config = ServerConfig::new("lab", "127.0.0.1:8765".parse()?);
//! let stats = run_server(&config, &stop, Box::new(NoScene), |ready| {
//!     println!("serving on ws://{}", ready.addr);
//! })?;
//! println!("{} samples, {} dropped", stats.received, stats.dropped);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod scene;

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use echelon_bus::{
    Bus, CLAIMS_DIR, CLOCK_SOURCE, Claim, ClaimError, FAULT_SOURCE, Housekeeping,
    HousekeepingConfig, HousekeepingUpdate, Role, Subscriber, TopicKind, WaitOutcome, Waiter,
    claim_holder, namespace_root_in, root_base_from_env, say, service_name,
};
use echelon_messages::{Command, FaultEvent, Pose, Reference, Status, Tick, Truth};
use echelon_recorder::codec::{self, MESSAGE_ENCODING, Payload, SCHEMA_ENCODING};
use echelon_recorder::record::RECORDED_KINDS;
use foxglove::websocket::{Client, ServerListener};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};

use crate::scene::{ExtraChannel, Sample, SceneChannels};

/// The default listening address.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";
/// The default observer name (`--observer`): the claim `recorder.foxglove`.
pub const OBSERVER_NAME: &str = "foxglove";

/// What [`run_server`] does.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// The swarm to serve.
    pub swarm: String,
    /// Where to listen (port 0: any free port, told in [`Ready::addr`]).
    pub listen: SocketAddr,
    /// Acknowledge the clock under this observer name (lockstep flow control), holding the claim
    /// `recorder.<name>`; `None`: outside the lockstep barrier.
    pub observer: Option<String>,
    /// The bridge queue between the bus side and the WebSocket side, samples.
    pub queue: usize,
    /// The SDK's per-client message backlog, messages.
    pub backlog: usize,
    /// Longest wait for the clock per pass.
    pub poll: Duration,
    /// How often to look for new vehicles (on a thread of its own: [`Housekeeping`]).
    pub discover_every: Duration,
    /// The iceoryx2 node name.
    pub node_name: String,
}

impl ServerConfig {
    /// Defaults: no observer, a bridge of 65536 samples, a backlog of 16384 messages per client
    /// (about a second of a 64-vehicle swarm at 50 Hz), a 10 ms poll, discovery every 0.5 s,
    /// node `foxglove`.
    pub fn new(swarm: &str, listen: SocketAddr) -> Self {
        Self {
            swarm: swarm.to_string(),
            listen,
            observer: None,
            queue: 65_536,
            backlog: 16_384,
            poll: Duration::from_millis(10),
            discover_every: Duration::from_millis(500),
            node_name: "foxglove".to_string(),
        }
    }
}

/// Why [`run_server`] could not serve.
#[derive(Debug)]
pub enum ServerError {
    /// No live process of the swarm holds a name: no such swarm is running.
    UnknownSwarm {
        /// The swarm.
        swarm: String,
        /// Its root folder.
        root: std::path::PathBuf,
    },
    /// The swarm's name is not a valid name.
    BadSwarm {
        /// The swarm.
        swarm: String,
        /// Why.
        why: String,
    },
    /// The address could not be listened on (in use, not this host's).
    Listen {
        /// The address.
        addr: SocketAddr,
        /// What the system said.
        why: String,
    },
    /// The observer name is taken, or its claim failed.
    Claim(ClaimError),
    /// The bus failed.
    Bus(String),
}

/// The error in words, naming the flag and its value.
impl std::fmt::Display for ServerError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::UnknownSwarm { swarm, root } => write!(
                f,
                "--swarm {swarm}: no such swarm is running (no live process holds a name of it under {}; start it first, with the same ECHELON_IOX_ROOT)",
                root.display()
            ),
            Self::BadSwarm { swarm, why } => write!(f, "--swarm {swarm:?}: {why}"),
            Self::Listen { addr, why } => write!(f, "--listen {addr}: cannot listen: {why}"),
            Self::Claim(e) => write!(f, "--observer: {e}"),
            Self::Bus(e) => write!(f, "bus: {e}"),
        }
    }
}

impl std::error::Error for ServerError {}

/// Told once the server listens and the initial subscriptions exist.
#[derive(Debug, Clone, Copy)]
pub struct Ready {
    /// The address it listens on (the port chosen when [`ServerConfig::listen`] had port 0).
    pub addr: SocketAddr,
    /// Topics subscribed to (the clock and the fault topic included).
    pub topics: usize,
}

/// What [`run_server`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ServerStats {
    /// Samples taken from the bus.
    pub received: u64,
    /// Samples the bridge queue was full for: dropped, for every client.
    pub dropped: u64,
    /// Samples the WebSocket side took from the bridge.
    pub forwarded: u64,
    /// Of those, messages encoded and handed to the SDK's server (a channel with a subscribed
    /// client); the SDK drops the oldest of a slow client's backlog beyond
    /// [`ServerConfig::backlog`], uncounted (module doc).
    pub sent: u64,
    /// Extra messages ([`scene::SceneChannels`]) handed to the SDK.
    pub extra: u64,
    /// Topics subscribed to (the clock and the fault topic included).
    pub topics: usize,
    /// Clock frames acknowledged (observer only).
    pub acks: u64,
    /// Clients that connected.
    pub clients: u64,
    /// Per client (by the SDK's client id): subscriptions made.
    pub subscriptions: BTreeMap<u32, u64>,
}

/// The line of counts printed at the end.
impl std::fmt::Display for ServerStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} samples from the bus on {} topics; {} dropped (bridge queue full); {} forwarded, {} sent to clients, {} extra messages; {} clients; {} acknowledgements",
            self.received,
            self.topics,
            self.dropped,
            self.forwarded,
            self.sent,
            self.extra,
            self.clients,
            self.acks
        )
    }
}

/// One sample on its way to the WebSocket side.
struct Item {
    vehicle: Arc<str>,
    channel: Arc<RawChannel>,
    sample: Sample,
}

/// Counts clients and their subscriptions (the SDK's listener).
#[derive(Default)]
struct Clients {
    connected: AtomicU64,
    subscriptions: Mutex<BTreeMap<u32, u64>>,
}

impl ServerListener for Clients {
    fn on_client_connect(&self) {
        self.connected.fetch_add(1, Ordering::Relaxed);
    }
    fn on_subscribe(&self, client: Client, _channel: foxglove::websocket::ChannelView) {
        if let Ok(mut m) = self.subscriptions.lock() {
            *m.entry(client.id().into()).or_insert(0) += 1;
        }
    }
}

/// A subscriber of any per-vehicle kind.
enum AnySubscriber {
    Truth(Subscriber<Truth>),
    Pose(Subscriber<Pose>),
    Cmd(Subscriber<Command>),
    Reference(Subscriber<Reference>),
    Status(Subscriber<Status>),
    Tick(Subscriber<Tick>),
    Fault(Subscriber<FaultEvent>),
}

/// One topic: its bus subscriber and its Foxglove channel.
struct Topic {
    vehicle: Arc<str>,
    kind: TopicKind,
    sub: AnySubscriber,
    channel: Arc<RawChannel>,
}

fn bus_err(what: &str, e: impl std::fmt::Display) -> ServerError {
    ServerError::Bus(format!("{what}: {e}"))
}

/// The Foxglove channel of `vehicle`'s `kind` topic, as a recording's.
fn channel_of(
    ctx: &Arc<Context>,
    swarm: &str,
    vehicle: &str,
    kind: TopicKind,
) -> Result<Arc<RawChannel>, ServerError> {
    let schema = serde_json::to_vec(&codec::json_schema(kind)).unwrap_or_default();
    let mut meta = BTreeMap::new();
    meta.insert("vehicle".to_string(), vehicle.to_string());
    meta.insert("kind".to_string(), kind.as_str().to_string());
    ChannelBuilder::new(service_name(swarm, vehicle, kind))
        .context(ctx)
        .message_encoding(MESSAGE_ENCODING)
        .schema(Schema::new(
            codec::schema_name(kind),
            SCHEMA_ENCODING,
            schema,
        ))
        .metadata(meta)
        .build_raw()
        .map_err(|e| {
            bus_err(
                &format!("channel {}", service_name(swarm, vehicle, kind)),
                e,
            )
        })
}

impl Topic {
    fn open(
        bus: &Bus,
        ctx: &Arc<Context>,
        vehicle: &str,
        kind: TopicKind,
    ) -> Result<Topic, ServerError> {
        let e = |x: &dyn std::fmt::Display| bus_err(&format!("{vehicle}/{kind}"), x);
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
            TopicKind::Frame => {
                AnySubscriber::Tick(bus.subscriber(vehicle, kind).map_err(|x| e(&x))?)
            }
            TopicKind::Fault => {
                AnySubscriber::Fault(bus.subscriber(vehicle, kind).map_err(|x| e(&x))?)
            }
        };
        Ok(Topic {
            vehicle: Arc::from(vehicle),
            kind,
            sub,
            channel: channel_of(ctx, bus.swarm(), vehicle, kind)?,
        })
    }

    /// Has `waiter` wake on its samples (a live viewer sees each one as soon as it is
    /// published, not at the next clock frame). A full waiter is said once per topic: that topic
    /// is then drained on the clock's wake-ups.
    fn attach(&self, waiter: &mut Waiter) {
        let r = match &self.sub {
            AnySubscriber::Truth(s) => waiter.attach(s).map(drop),
            AnySubscriber::Pose(s) => waiter.attach(s).map(drop),
            AnySubscriber::Cmd(s) => waiter.attach(s).map(drop),
            AnySubscriber::Reference(s) => waiter.attach(s).map(drop),
            AnySubscriber::Status(s) => waiter.attach(s).map(drop),
            AnySubscriber::Tick(s) => waiter.attach(s).map(drop),
            AnySubscriber::Fault(s) => waiter.attach(s).map(drop),
        };
        if let Err(e) = r {
            say!("echelon-foxglove: {e}; drained on the clock's frames instead");
        }
    }

    /// Offers every queued sample to the bridge; returns the newest clock tick drained.
    fn drain(&mut self, bridge: &mut Bridge<'_>) -> Option<Tick> {
        let (v, c) = (&self.vehicle, &self.channel);
        let mut newest = None;
        match &mut self.sub {
            AnySubscriber::Truth(s) => s.drain(|m| bridge.offer(v, c, Sample::Truth(m))),
            AnySubscriber::Pose(s) => s.drain(|m| bridge.offer(v, c, Sample::Pose(m))),
            AnySubscriber::Cmd(s) => s.drain(|m| bridge.offer(v, c, Sample::Command(m))),
            AnySubscriber::Reference(s) => s.drain(|m| bridge.offer(v, c, Sample::Reference(m))),
            AnySubscriber::Status(s) => s.drain(|m| bridge.offer(v, c, Sample::Status(m))),
            AnySubscriber::Fault(s) => s.drain(|m| bridge.offer(v, c, Sample::Fault(m))),
            AnySubscriber::Tick(s) => s.drain(|m| {
                newest = Some(m);
                bridge.offer(v, c, Sample::Tick(m));
            }),
        }
        newest
    }
}

/// The bus side's end of the bridge queue.
struct Bridge<'a> {
    tx: &'a SyncSender<Item>,
    received: u64,
    dropped: u64,
    /// The WebSocket side is gone (it never is but for a panic).
    broken: bool,
}

impl Bridge<'_> {
    /// Never blocks: a full queue drops the sample and counts it.
    fn offer(&mut self, vehicle: &Arc<str>, channel: &Arc<RawChannel>, sample: Sample) {
        self.received += 1;
        let item = Item {
            vehicle: Arc::clone(vehicle),
            channel: Arc::clone(channel),
            sample,
        };
        match self.tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.dropped += 1,
            Err(TrySendError::Disconnected(_)) => {
                self.dropped += 1;
                self.broken = true;
            }
        }
    }
}

/// A sample as its channel's JSON message.
fn to_json(sample: &Sample) -> Vec<u8> {
    match sample {
        Sample::Truth(m) => m.to_json(),
        Sample::Pose(m) => m.to_json(),
        Sample::Command(m) => m.to_json(),
        Sample::Reference(m) => m.to_json(),
        Sample::Status(m) => m.to_json(),
        Sample::Tick(m) => m.to_json(),
        Sample::Fault(m) => m.to_json(),
    }
}

/// What the WebSocket side counted.
#[derive(Default)]
struct Sent {
    forwarded: u64,
    sent: u64,
    extra: u64,
}

/// The WebSocket side: until the bus side drops its end.
fn forward(
    rx: Receiver<Item>,
    ctx: Arc<Context>,
    mut scene: Box<dyn SceneChannels>,
    mut extra_channels: ExtraChannels,
) -> Sent {
    let mut counts = Sent::default();
    let mut seen = std::collections::HashSet::new();
    while let Ok(item) = rx.recv() {
        counts.forwarded += 1;
        if !seen.contains(&item.vehicle) {
            for c in scene.channels(Some(&item.vehicle)) {
                extra_channel(&ctx, &mut extra_channels, &c);
            }
            seen.insert(item.vehicle.clone());
        }
        let log_time = item.sample.log_time_ns();
        if item.channel.has_sinks() {
            item.channel.log_with_meta(
                &to_json(&item.sample),
                PartialMetadata {
                    log_time: Some(log_time),
                },
            );
            counts.sent += 1;
        }
        for m in scene.messages(&item.vehicle, &item.sample) {
            let channel = ExtraChannel {
                topic: m.topic.clone(),
                schema_name: m.schema_name.clone(),
                schema: m.schema.clone(),
            };
            if let Some(c) = extra_channel(&ctx, &mut extra_channels, &channel) {
                c.log_with_meta(
                    &m.json,
                    PartialMetadata {
                        log_time: Some(m.log_time_ns),
                    },
                );
                counts.extra += 1;
            }
        }
    }
    counts
}

/// The extra channels made so far, by topic (`None`: the SDK refused it).
type ExtraChannels = HashMap<String, Option<Arc<RawChannel>>>;

/// An extra channel, created when the scene declares it or on its first message (`None`, said
/// once, when the SDK refuses it).
fn extra_channel<'a>(
    ctx: &Arc<Context>,
    channels: &'a mut ExtraChannels,
    m: &ExtraChannel,
) -> Option<&'a Arc<RawChannel>> {
    channels
        .entry(m.topic.clone())
        .or_insert_with(|| {
            ChannelBuilder::new(m.topic.clone())
                .context(ctx)
                .message_encoding(MESSAGE_ENCODING)
                .schema(Schema::new(
                    m.schema_name.clone(),
                    SCHEMA_ENCODING,
                    m.schema.clone().into_bytes(),
                ))
                .build_raw()
                .map_err(|e| say!("echelon-foxglove: cannot create channel {}: {e}", m.topic))
                .ok()
        })
        .as_ref()
}

/// Refuses a swarm no live process holds a name of (checked before the server opens the bus,
/// which would make the swarm's folder).
fn check_swarm(swarm: &str) -> Result<(), ServerError> {
    let base = root_base_from_env();
    let root = namespace_root_in(&base, swarm).map_err(|e| ServerError::BadSwarm {
        swarm: swarm.to_string(),
        why: e.to_string(),
    })?;
    let entries = std::fs::read_dir(root.join(CLAIMS_DIR));
    let live = entries.into_iter().flatten().flatten().any(|entry| {
        entry
            .file_name()
            .to_str()
            .and_then(Role::from_file_name)
            .is_some_and(|role| {
                claim_holder(swarm, &role)
                    .ok()
                    .flatten()
                    .is_some_and(|h| h.pid.is_some())
            })
    });
    if live {
        Ok(())
    } else {
        Err(ServerError::UnknownSwarm {
            swarm: swarm.to_string(),
            root,
        })
    }
}

/// Subscribes to every vehicle topic not yet subscribed to (the recorder's discovery).
fn discover(
    bus: &Bus,
    ctx: &Arc<Context>,
    waiter: &mut Waiter,
    topics: &mut Vec<Topic>,
    warned: &mut Vec<String>,
) {
    let listed = match bus.discover_topics(&RECORDED_KINDS) {
        Ok(v) => v,
        Err(e) => {
            say!("echelon-foxglove: cannot list the swarm's topics: {e}");
            return;
        }
    };
    for (kind, vehicle) in listed {
        add_topic(bus, ctx, waiter, topics, warned, kind, &vehicle);
    }
}

/// Subscribes to `vehicle`'s `kind` topic unless subscribed already.
fn add_topic(
    bus: &Bus,
    ctx: &Arc<Context>,
    waiter: &mut Waiter,
    topics: &mut Vec<Topic>,
    warned: &mut Vec<String>,
    kind: TopicKind,
    vehicle: &str,
) {
    if topics
        .iter()
        .any(|t| t.kind == kind && *t.vehicle == *vehicle)
    {
        return;
    }
    match Topic::open(bus, ctx, vehicle, kind) {
        Ok(t) => {
            t.attach(waiter);
            topics.push(t);
        }
        Err(e) => {
            let key = format!("{vehicle}/{kind}");
            if !warned.contains(&key) {
                say!("echelon-foxglove: cannot subscribe to {key}: {e}");
                warned.push(key);
            }
        }
    }
}

/// Serves the swarm of `config` until `stop` is set (module doc); `on_ready` is told once the
/// server listens. `scene` adds channels ([`scene::SceneChannels`]).
pub fn run_server(
    config: &ServerConfig,
    stop: &AtomicBool,
    scene: Box<dyn SceneChannels>,
    on_ready: impl FnOnce(Ready),
) -> Result<ServerStats, ServerError> {
    check_swarm(&config.swarm)?;
    // One server per observer name; declared first: dropped last, after the bus.
    let mut claim = match &config.observer {
        Some(name) => Some(
            Claim::take(&config.swarm, Role::Recorder(name.clone())).map_err(ServerError::Claim)?,
        ),
        None => None,
    };
    let ctx = Context::new();
    // The scene's channels exist before their first message (a subscribed client gets a
    // vehicle's first state change) and before a client can connect, which the SDK does not
    // race (see scene::FoxgloveScene's channels).
    let mut extra_channels = ExtraChannels::new();
    for c in scene.channels(None) {
        extra_channel(&ctx, &mut extra_channels, &c);
    }
    let clients = Arc::new(Clients::default());
    let server = WebSocketServer::new()
        .name(format!("echelon {}", config.swarm))
        .bind(config.listen.ip().to_string(), config.listen.port())
        .context(&ctx)
        .message_backlog_size(config.backlog.max(1))
        .listener(Arc::clone(&clients) as Arc<dyn ServerListener>)
        .start_blocking()
        .map_err(|e| ServerError::Listen {
            addr: config.listen,
            why: match e {
                foxglove::FoxgloveError::Bind(io) => io.to_string(),
                other => other.to_string(),
            },
        })?;
    let addr = SocketAddr::new(config.listen.ip(), server.port());
    let bus = Bus::open(&config.swarm, &config.node_name).map_err(|e| bus_err("open", e))?;
    if let Some(c) = &mut claim {
        c.record_node(&bus).map_err(ServerError::Claim)?;
    }
    let mut clock = Topic::open(&bus, &ctx, CLOCK_SOURCE, TopicKind::Frame)?;
    let mut faults = Topic::open(&bus, &ctx, FAULT_SOURCE, TopicKind::Fault)?;
    let mut waiter = Waiter::new().map_err(|e| bus_err("waiter", e))?;
    clock.attach(&mut waiter);
    faults.attach(&mut waiter);
    let mut topics: Vec<Topic> = Vec::new();
    let mut warned = Vec::new();
    discover(&bus, &ctx, &mut waiter, &mut topics, &mut warned);
    let mut ack = match &config.observer {
        Some(name) => Some(
            bus.publisher::<Tick>(name, TopicKind::Frame)
                .map_err(|e| bus_err("observer acknowledgement", e))?,
        ),
        None => None,
    };
    let housekeeping = Housekeeping::start(
        &bus,
        HousekeepingConfig {
            discover: RECORDED_KINDS.to_vec(),
            discover_every: config.discover_every,
            cleanup_every: Some(Duration::from_secs(10)),
        },
    )
    .map_err(|e| bus_err("starting the discovery thread", e))?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Item>(config.queue.max(1));
    let ws_ctx = Arc::clone(&ctx);
    let ws = std::thread::Builder::new()
        .name("foxglove-ws".into())
        .spawn(move || forward(rx, ws_ctx, scene, extra_channels))
        .map_err(|e| bus_err("starting the WebSocket thread", e))?;
    on_ready(Ready {
        addr,
        topics: topics.len() + 2,
    });

    let mut bridge = Bridge {
        tx: &tx,
        received: 0,
        dropped: 0,
        broken: false,
    };
    let mut acked: Option<u64> = None;
    let mut acks = 0u64;
    let mut failure = None;
    while !stop.load(Ordering::Relaxed) && !bridge.broken {
        match waiter.wait(config.poll) {
            Ok(WaitOutcome::Interrupted) => continue,
            Ok(_) => {}
            Err(e) => {
                failure = Some(bus_err("wait", e));
                break;
            }
        }
        // The clock first: everything published before these ticks is in the queues now.
        let newest = clock.drain(&mut bridge);
        faults.drain(&mut bridge);
        for t in &mut topics {
            t.drain(&mut bridge);
        }
        if let (Some(t), Some(ack)) = (newest, &mut ack)
            && acked != Some(t.frame)
        {
            if let Err(e) = ack.publish(&t.acknowledgement()) {
                failure = Some(bus_err("acknowledge", e));
                break;
            }
            acked = Some(t.frame);
            acks += 1;
        }
        // Late joiners, listed off this thread (a listing walks iceoryx2's registry: tens of ms
        // at 16 vehicles, which would hold every sample back).
        housekeeping.poll(|u| match u {
            HousekeepingUpdate::Discovered { kind, vehicle } => add_topic(
                &bus,
                &ctx,
                &mut waiter,
                &mut topics,
                &mut warned,
                kind,
                &vehicle,
            ),
            HousekeepingUpdate::DiscoverFailed(e) => {
                say!("echelon-foxglove: cannot list the swarm's topics: {e}");
            }
            HousekeepingUpdate::Cleaned(_) => {}
        });
    }
    let (received, dropped) = (bridge.received, bridge.dropped);
    let topic_count = topics.len() + 2;
    drop(housekeeping);
    drop(tx);
    let sent = ws.join().unwrap_or_default();
    drop(waiter);
    drop(ack);
    drop(topics);
    drop(faults);
    drop(clock);
    drop(bus);
    drop(claim);
    let _ = server.stop();
    if let Some(e) = failure {
        return Err(e);
    }
    Ok(ServerStats {
        received,
        dropped,
        forwarded: sent.forwarded,
        sent: sent.sent,
        extra: sent.extra,
        topics: topic_count,
        acks,
        clients: clients.connected.load(Ordering::Relaxed),
        subscriptions: clients
            .subscriptions
            .lock()
            .map(|m| m.clone())
            .unwrap_or_default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unknown_swarm_is_refused_naming_the_flag_and_the_value() {
        let stop = AtomicBool::new(false);
        let config = ServerConfig::new(
            &format!("nosuch{}", std::process::id()),
            "127.0.0.1:0".parse().unwrap(),
        );
        let e = run_server(&config, &stop, Box::new(scene::NoScene), |_| {
            panic!("ready for a swarm that does not run")
        })
        .unwrap_err();
        assert!(matches!(e, ServerError::UnknownSwarm { .. }), "{e:?}");
        let text = e.to_string();
        assert!(
            text.starts_with(&format!(
                "--swarm {}: no such swarm is running",
                config.swarm
            )),
            "{text}"
        );
    }

    #[test]
    fn errors_name_their_flag() {
        let addr: SocketAddr = "127.0.0.1:8765".parse().unwrap();
        let e = ServerError::Listen {
            addr,
            why: "Address in use (os error 98)".into(),
        };
        assert_eq!(
            e.to_string(),
            "--listen 127.0.0.1:8765: cannot listen: Address in use (os error 98)"
        );
        let e = ServerError::BadSwarm {
            swarm: "a/b".into(),
            why: "bad".into(),
        };
        assert_eq!(e.to_string(), "--swarm \"a/b\": bad");
    }

    #[test]
    fn a_sample_encodes_as_its_recording_message() {
        let t = Truth {
            frame: 7,
            time_s: 0.14,
            stamp_wall_ns: 42,
            ..Truth::default()
        };
        let s = Sample::Truth(t);
        assert_eq!(to_json(&s), t.to_json());
        assert_eq!(s.log_time_ns(), 140_000_000);
        assert_eq!(s.stamp_wall_ns(), 42);
        assert_eq!(s.kind(), TopicKind::Truth);
        let nan = Sample::Tick(Tick {
            time_s: f64::NAN,
            ..Tick::default()
        });
        assert_eq!(nan.log_time_ns(), 0);
    }

    #[test]
    fn the_counts_say_what_was_dropped() {
        let s = ServerStats {
            received: 10,
            dropped: 3,
            forwarded: 7,
            sent: 7,
            topics: 17,
            clients: 1,
            ..ServerStats::default()
        };
        assert!(
            s.to_string()
                .starts_with("10 samples from the bus on 17 topics; 3 dropped (bridge queue full); 7 forwarded, 7 sent to clients"),
            "{s}"
        );
    }
}
