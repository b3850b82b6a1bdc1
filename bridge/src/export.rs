//! Out of this host. Every local topic is looked at every [`SCAN`]:
//! - with a publisher here (not the bridge's own import), it is declared on Zenoh with a
//!   `publishes` token naming this host and a queryable that answers with its newest sample
//!   (iceoryx2's history of one, for a subscriber elsewhere that comes late: a lockstep plant
//!   publishes its first truth once), and its samples go out as they arrive, in the order they
//!   were published here;
//! - read here and published nowhere here, it gets a `reads` token, and the import subscribes
//!   to its key on Zenoh at once.
//!
//! When another host reads a topic (its `reads` token), the import asks this thread to open the
//! topic here and waits until it is open: a sample published here from then on goes out, the
//! first one included. Before it sends the first sample of a topic the export looks at the local
//! topics once more, so the `reads` tokens of what this host's processes read go out before the
//! data that lets the swarm start (a lockstep plant's first truth). Zenoh sends a sample only to
//! hosts that subscribe to its key, so what crosses follows what the other side reads.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::mpsc::{Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use echelon_bus::{Bus, TopicKind, WaitOutcome, Waiter, say};
use echelon_runtime::exit::RunError;
use echelon_runtime::signals::StopFlag;
use zenoh::Session;
use zenoh::Wait as _;
use zenoh::bytes::ZBytes;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::query::Queryable;

use crate::import::Arrival;
use crate::keys::{Side, Token, data_key};
use crate::options::BridgeConfig;
use crate::ports::{ExportPort, Outgoing, open_export};

/// How often the local topics are looked at again (a look lists every service of the swarm
/// and maps each one's shared memory: every 20 ms it cost the bridge 40 % of a vCPU; the look
/// before a topic's first sample keeps the start in order whatever this is).
const SCAN: Duration = Duration::from_millis(200);

/// The topics published here and brought out (shared with the import, which brings in no topic
/// of this set: two hosts publishing one topic is a conflict, said and not merged).
pub(crate) type PublishedHere = Arc<Mutex<BTreeSet<(TopicKind, String)>>>;

/// The import's request to open a topic here that another host reads; answered on `done` once
/// it is open.
pub(crate) struct OpenRequest {
    pub kind: TopicKind,
    pub vehicle: String,
    pub done: SyncSender<()>,
}

/// What the export did, for the bridge's last lines.
#[derive(Debug, Default, Clone)]
pub(crate) struct ExportStats {
    /// Samples sent per topic `vehicle/kind`.
    pub sent: BTreeMap<String, u64>,
    /// Sends that failed.
    pub send_errors: u64,
}

struct Out {
    publisher: Publisher<'static>,
    _token: LivelinessToken,
    _queryable: Queryable<()>,
    /// The newest sample sent, for the queryable (a `ZBytes` clone shares its buffer).
    newest: Arc<Mutex<Option<ZBytes>>>,
    fingerprint: ZBytes,
}

struct Export {
    vehicle: String,
    kind: TopicKind,
    port: Box<dyn ExportPort>,
    out: Option<Out>,
    reads: Option<LivelinessToken>,
    sent: u64,
}

struct Exporter<'a> {
    config: &'a BridgeConfig,
    bus: &'a Bus,
    session: &'a Session,
    import_node: u128,
    published_here: &'a PublishedHere,
    to_import: SyncSender<Arrival>,
    exports: Vec<Export>,
    known: BTreeSet<(TopicKind, String)>,
    waiter: Waiter,
    attached: usize,
    stats: ExportStats,
}

/// Runs the export until `stop` is set.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run(
    config: &BridgeConfig,
    bus: &Bus,
    session: &Session,
    import_node: u128,
    published_here: &PublishedHere,
    to_import: SyncSender<Arrival>,
    requests: &Receiver<OpenRequest>,
    stop: &StopFlag,
) -> Result<ExportStats, RunError> {
    let mut me = Exporter {
        config,
        bus,
        session,
        import_node,
        published_here,
        to_import,
        exports: Vec::new(),
        known: BTreeSet::new(),
        waiter: Waiter::new().map_err(|e| RunError::failed("export wait set", e))?,
        attached: 0,
        stats: ExportStats::default(),
    };
    let mut outgoing: Vec<Outgoing> = Vec::new();
    let mut next_scan = Instant::now();
    while !stop.is_set() {
        while let Ok(r) = requests.try_recv() {
            me.open(r.kind, &r.vehicle)?;
            me.attach_new()?;
            let _ = r.done.send(());
        }
        if Instant::now() >= next_scan {
            me.scan()?;
            next_scan = Instant::now() + SCAN;
        }
        let timeout = next_scan
            .saturating_duration_since(Instant::now())
            .min(Duration::from_millis(5));
        if me.exports.is_empty() {
            // Nothing to wait on yet (a waiter with nothing attached refuses to wait).
            std::thread::sleep(timeout);
            continue;
        }
        match me
            .waiter
            .wait(timeout)
            .map_err(|e| RunError::failed("waiting for local topics", e))?
        {
            WaitOutcome::Fired(fired) => {
                for key in fired.iter() {
                    if let Some(e) = me.exports.get_mut(key.index()) {
                        e.port.drain_into(key.index(), &mut outgoing);
                    }
                }
            }
            WaitOutcome::Timeout => {
                for (i, e) in me.exports.iter_mut().enumerate() {
                    e.port.drain_into(i, &mut outgoing);
                }
            }
            WaitOutcome::Interrupted => continue,
        }
        if outgoing.iter().any(|o| me.exports[o.export].sent == 0) {
            me.scan()?;
        }
        me.send(&mut outgoing)?;
    }
    for e in &me.exports {
        if e.sent > 0 {
            me.stats
                .sent
                .insert(format!("{}/{}", e.vehicle, e.kind), e.sent);
        }
    }
    Ok(me.stats)
}

impl Exporter<'_> {
    /// Opens an export port for `<vehicle>/<kind>` unless it has one (or `--topics` leaves it
    /// out).
    fn open(&mut self, kind: TopicKind, vehicle: &str) -> Result<(), RunError> {
        if !self.known.insert((kind, vehicle.to_string())) {
            return Ok(());
        }
        if let Some(patterns) = &self.config.topics
            && !patterns.iter().any(|p| p.matches(vehicle, kind))
        {
            return Ok(());
        }
        let port = open_export(self.bus, vehicle, kind, self.import_node).map_err(|m| {
            RunError::Failed(format!("opening {vehicle}/{kind} to bring it out: {m}"))
        })?;
        self.exports.push(Export {
            vehicle: vehicle.to_string(),
            kind,
            port,
            out: None,
            reads: None,
            sent: 0,
        });
        Ok(())
    }

    /// Attaches the ports opened since the last call to the waiter (their index is their
    /// attach order).
    fn attach_new(&mut self) -> Result<(), RunError> {
        for e in &self.exports[self.attached..] {
            e.port
                .attach(&mut self.waiter)
                .map_err(|m| RunError::Failed(format!("export wait set: {m}")))?;
        }
        self.attached = self.exports.len();
        Ok(())
    }

    /// Opens the local topics not seen before, and declares or takes back each topic's tokens
    /// by what it has here now.
    fn scan(&mut self) -> Result<(), RunError> {
        let topics = self
            .bus
            .discover_topics(&TopicKind::ALL)
            .map_err(|e| RunError::failed("listing this host's topics", e))?;
        for (kind, vehicle) in topics {
            self.open(kind, &vehicle)?;
        }
        self.attach_new()?;
        let own = self.bus.node_id();
        for i in 0..self.exports.len() {
            let e = &self.exports[i];
            let here = e.port.published_here(self.import_node);
            let read = !here && e.port.readers_here(own) > 0;
            match (e.out.is_some(), here) {
                (false, true) => self.bring_out(i)?,
                (true, false) => {
                    let e = &mut self.exports[i];
                    e.out = None;
                    if let Ok(mut set) = self.published_here.lock() {
                        set.remove(&(e.kind, e.vehicle.clone()));
                    }
                    say!(
                        "echelon-bridge: {}/{} has no publisher here any more: no longer brought out",
                        e.vehicle,
                        e.kind
                    );
                }
                _ => {}
            }
            let e = &mut self.exports[i];
            if read {
                // Repeated every scan: the import keeps its Zenoh subscription while it hears it.
                let _ = self.to_import.try_send(Arrival::ReadHere {
                    kind: e.kind,
                    vehicle: e.vehicle.clone(),
                });
            }
            match (&e.reads, read) {
                (None, true) => {
                    let token = Token {
                        vehicle: e.vehicle.clone(),
                        kind: e.kind,
                        side: Side::Reads,
                        host: self.config.host.clone(),
                    };
                    e.reads = Some(
                        self.session
                            .liveliness()
                            .declare_token(token.key(&self.config.swarm))
                            .wait()
                            .map_err(|err| {
                                RunError::Failed(format!(
                                    "declaring that {}/{} is read here: {err}",
                                    e.vehicle, e.kind
                                ))
                            })?,
                    );
                }
                (Some(_), false) => e.reads = None,
                _ => {}
            }
        }
        Ok(())
    }

    /// Declares export `i` on Zenoh: its history (a queryable), its publisher, and last its
    /// `publishes` token (Zenoh keeps the order of declarations on a link: a host that sees the
    /// token and asks for the newest sample finds the queryable).
    fn bring_out(&mut self, i: usize) -> Result<(), RunError> {
        let e = &self.exports[i];
        let key = data_key(&self.config.swarm, &e.vehicle, e.kind);
        let encoding = e.port.encoding();
        let fingerprint = e.port.fingerprint();
        let newest: Arc<Mutex<Option<ZBytes>>> = Arc::new(Mutex::new(None));
        let fingerprint = ZBytes::from(fingerprint.to_vec());
        let reply_fingerprint = fingerprint.clone();
        let answer = Arc::clone(&newest);
        let reply_key = key.clone();
        let reply_encoding = encoding.clone();
        let queryable = self
            .session
            .declare_queryable(key.clone())
            .callback(move |query| {
                let bytes = answer.lock().ok().and_then(|n| n.clone());
                if let Some(bytes) = bytes {
                    // A failed reply is the asker's loss only (it gets the next sample live).
                    let _ = query
                        .reply(reply_key.clone(), bytes)
                        .encoding(reply_encoding.clone())
                        .attachment(reply_fingerprint.clone())
                        .wait();
                }
            })
            .wait()
            .map_err(|err| RunError::Failed(format!("declaring the history of {key:?}: {err}")))?;
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .encoding(encoding.clone())
            // Lockstep loses nothing: a full queue waits (Zenoh closes a link that stays
            // blocked for its queue's wait_before_close, 5 s by default, and the peers
            // reconnect).
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|err| RunError::Failed(format!("declaring {key:?} on Zenoh: {err}")))?;
        let token = Token {
            vehicle: e.vehicle.clone(),
            kind: e.kind,
            side: Side::Publishes,
            host: self.config.host.clone(),
        };
        let token = self
            .session
            .liveliness()
            .declare_token(token.key(&self.config.swarm))
            .wait()
            .map_err(|err| {
                RunError::Failed(format!("declaring the liveliness of {key:?}: {err}"))
            })?;
        let e = &mut self.exports[i];
        e.out = Some(Out {
            publisher,
            _token: token,
            _queryable: queryable,
            newest,
            fingerprint,
        });
        e.reads = None;
        if let Ok(mut set) = self.published_here.lock() {
            set.insert((e.kind, e.vehicle.clone()));
        }
        say!(
            "echelon-bridge: bringing out {}/{} ({})",
            e.vehicle,
            e.kind,
            e.port.type_name()
        );
        Ok(())
    }

    /// Sends what was taken, in the order it was published here.
    fn send(&mut self, outgoing: &mut Vec<Outgoing>) -> Result<(), RunError> {
        outgoing.sort_by_key(|o| o.stamp_wall_ns);
        for o in outgoing.drain(..) {
            if self.exports[o.export].out.is_none() {
                // A sample from a publisher here that appeared since the last scan.
                self.bring_out(o.export)?;
            }
            let e = &mut self.exports[o.export];
            let Some(out) = &e.out else { continue };
            let bytes = ZBytes::from(o.bytes);
            if let Ok(mut n) = out.newest.lock() {
                *n = Some(bytes.clone());
            }
            match out
                .publisher
                .put(bytes)
                .attachment(out.fingerprint.clone())
                .wait()
            {
                Ok(()) => {
                    if e.sent == 0 {
                        say!(
                            "echelon-bridge: first sample of {}/{} out: frame {}",
                            e.vehicle,
                            e.kind,
                            o.frame
                        );
                    }
                    e.sent += 1;
                }
                Err(err) => {
                    if self.stats.send_errors == 0 {
                        say!(
                            "echelon-bridge: cannot send {}/{} frame {}: {err}",
                            e.vehicle,
                            e.kind,
                            o.frame
                        );
                    }
                    self.stats.send_errors += 1;
                }
            }
        }
        Ok(())
    }
}
