//! Into this host: every topic another host's bridge brings out (its liveliness token) gets a
//! publisher here, so local processes discover it as if its publisher ran here (the mocap
//! finds another host's plants by their truth topics). While anything here reads it, the
//! bridge subscribes to its key on Zenoh, asks once for its newest sample (history), checks
//! every sample that arrives ([`crate::wire::check`]) and publishes it.
//!
//! Names: the bridge takes, for the processes of other hosts whose topics it brings in, their
//! claims here ([`crate::keys::owner_of`]): the readers that accept a topic from its owner
//! alone (a brain's poses and clock, a plant's commands) accept the bridge's samples, and a
//! second process of that name started here is refused with the bridge's pid. A name already
//! held here by a live process is a conflict: its topics are not brought in, and the bridge
//! says so.

use std::collections::BTreeMap;
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender};
use std::time::{Duration, Instant};

use echelon_bus::{Bus, Claim, ClaimError, Role, TopicKind, say};
use echelon_runtime::exit::RunError;
use echelon_runtime::signals::StopFlag;
use zenoh::Session;
use zenoh::Wait as _;
use zenoh::pubsub::Subscriber;
use zenoh::sample::{Locality, Sample, SampleKind};

use crate::export::{OpenRequest, PublishedHere};
use crate::keys::{Side, Token, data_key, owner_of, tokens_of};
use crate::options::BridgeConfig;
use crate::ports::{ImportPort, open_import};

/// How often the readers of brought-in topics are counted.
const INTEREST: Duration = Duration::from_millis(20);
/// How long a brought-in topic stays subscribed on Zenoh after its last reader here left.
const UNSUBSCRIBE_AFTER: Duration = Duration::from_secs(1);
/// How long the import waits for the export to open the topics other hosts read.
const OPEN_WAIT: Duration = Duration::from_secs(2);
/// Arrivals the bridge holds before Zenoh's receiving waits for it.
pub(crate) const QUEUE: usize = 4096;

/// Something that arrived from Zenoh (from its threads, in arrival order).
#[derive(Debug)]
pub(crate) enum Arrival {
    /// A token appeared (`true`) or went away.
    Token(Token, bool),
    /// This host reads the topic and publishes it nowhere here (from the export's look at the
    /// local topics, repeated while it lasts): subscribe to it on Zenoh.
    ReadHere { kind: TopicKind, vehicle: String },
    /// A sample of a topic, live or (`history`) the answer to the question for its newest.
    Sample {
        kind: TopicKind,
        vehicle: String,
        history: bool,
        schema: Option<String>,
        bytes: Vec<u8>,
        attachment: Option<Vec<u8>>,
    },
}

impl Arrival {
    fn of_sample(kind: TopicKind, vehicle: &str, history: bool, s: &Sample) -> Arrival {
        Arrival::Sample {
            kind,
            vehicle: vehicle.to_string(),
            history,
            schema: crate::wire::schema_of(&s.encoding().to_string()).map(str::to_string),
            bytes: s.payload().to_bytes().into_owned(),
            attachment: s.attachment().map(|a| a.to_bytes().into_owned()),
        }
    }
}

/// What the import did, for the bridge's last lines.
#[derive(Debug, Default, Clone)]
pub(crate) struct ImportStats {
    /// Samples published here per topic `vehicle/kind`.
    pub published: BTreeMap<String, u64>,
    /// Samples refused, per reason (`type`, `size`, `layout`).
    pub refused: BTreeMap<&'static str, u64>,
    /// Topics not brought in because their name is held here.
    pub conflicts: u64,
    /// Samples of a topic no host announced (dropped).
    pub unannounced: u64,
}

struct Import {
    hosts: Vec<String>,
    port: Box<dyn ImportPort>,
    /// The newest frame published here (a late history answer older than it is dropped).
    newest_frame: Option<u64>,
    published: u64,
    role: Option<Role>,
}

struct ProxyClaim {
    /// Held while another host's topics need it; released when dropped.
    _claim: Claim,
    users: usize,
}

struct Importer<'a> {
    config: &'a BridgeConfig,
    bus: &'a Bus,
    session: &'a Session,
    tx: SyncSender<Arrival>,
    export_node: u128,
    published_here: &'a PublishedHere,
    imports: BTreeMap<(TopicKind, String), Import>,
    /// Zenoh subscriptions, and until when each is wanted (by a reader here).
    subscriptions: BTreeMap<(TopicKind, String), (Subscriber<()>, Instant)>,
    claims: BTreeMap<Role, ProxyClaim>,
    to_export: SyncSender<OpenRequest>,
    /// The export's answers to the open requests sent since the last sample, and when the
    /// first of them was sent.
    opening: Vec<Receiver<()>>,
    opening_since: Option<Instant>,
    /// Topics refused (name held here, or published here), said once each.
    refused_topics: BTreeMap<(TopicKind, String), String>,
    stats: ImportStats,
}

/// Runs the import until `stop` is set. `rx` receives what `tx` (given to Zenoh's callbacks)
/// sends.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run(
    config: &BridgeConfig,
    bus: &Bus,
    session: &Session,
    export_node: u128,
    published_here: &PublishedHere,
    tx: SyncSender<Arrival>,
    rx: &Receiver<Arrival>,
    to_export: SyncSender<OpenRequest>,
    stop: &StopFlag,
) -> Result<ImportStats, RunError> {
    let swarm = config.swarm.clone();
    let token_tx = tx.clone();
    let _tokens = session
        .liveliness()
        .declare_subscriber(tokens_of(&config.swarm))
        .history(true)
        .callback(move |s: Sample| {
            if let Some(t) = Token::parse(&swarm, s.key_expr().as_str()) {
                let _ = token_tx.send(Arrival::Token(t, s.kind() == SampleKind::Put));
            }
        })
        .wait()
        .map_err(|e| RunError::Failed(format!("subscribing to the other hosts' topics: {e}")))?;
    let mut me = Importer {
        config,
        bus,
        session,
        tx,
        export_node,
        published_here,
        imports: BTreeMap::new(),
        subscriptions: BTreeMap::new(),
        claims: BTreeMap::new(),
        to_export,
        opening: Vec::new(),
        opening_since: None,
        refused_topics: BTreeMap::new(),
        stats: ImportStats::default(),
    };
    let mut next_interest = Instant::now();
    while !stop.is_set() {
        let timeout = next_interest.saturating_duration_since(Instant::now());
        match rx.recv_timeout(timeout) {
            Ok(a) => me.arrived(a)?,
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if Instant::now() >= next_interest {
            me.follow_interest()?;
            next_interest = Instant::now() + INTEREST;
        }
    }
    for ((kind, vehicle), i) in &me.imports {
        if i.published > 0 {
            me.stats
                .published
                .insert(format!("{vehicle}/{kind}"), i.published);
        }
    }
    Ok(me.stats)
}

impl Importer<'_> {
    fn arrived(&mut self, a: Arrival) -> Result<(), RunError> {
        match a {
            Arrival::Token(t, _) if t.host == self.config.host => Ok(()),
            Arrival::Token(t, true) if t.side == Side::Publishes => self.token_up(t),
            Arrival::Token(t, false) if t.side == Side::Publishes => {
                self.token_down(&t);
                Ok(())
            }
            Arrival::Token(t, true) => {
                self.open_for_reader(&t);
                Ok(())
            }
            Arrival::Token(_, false) => Ok(()),
            Arrival::ReadHere { kind, vehicle } => {
                self.opened();
                self.want((kind, vehicle))
            }
            Arrival::Sample {
                kind,
                vehicle,
                history,
                schema,
                bytes,
                attachment,
            } => {
                self.opened();
                self.sample(
                    kind,
                    vehicle,
                    history,
                    schema,
                    &bytes,
                    attachment.as_deref(),
                )
            }
        }
    }

    /// Another host reads a topic: the export opens it here. The answer is waited for before
    /// the next sample ([`Importer::opened`]), so that what arrives next, the data that starts
    /// the swarm among it, finds it open; the requests of a burst of tokens (a big swarm's
    /// start) are sent one after another and answered together.
    fn open_for_reader(&mut self, t: &Token) {
        let (done, opened) = std::sync::mpsc::sync_channel(1);
        let asked = self.to_export.send(OpenRequest {
            kind: t.kind,
            vehicle: t.vehicle.clone(),
            done,
        });
        if asked.is_ok() {
            self.opening.push(opened);
            self.opening_since.get_or_insert_with(Instant::now);
        }
    }

    /// Waits for the export's answers to the open requests sent (at most [`OPEN_WAIT`] from
    /// the first).
    fn opened(&mut self) {
        let Some(since) = self.opening_since.take() else {
            return;
        };
        let deadline = since + OPEN_WAIT;
        for r in self.opening.drain(..) {
            let _ = r.recv_timeout(deadline.saturating_duration_since(Instant::now()));
        }
    }

    /// A reader here wants `topic`: subscribe to it on Zenoh (or keep the subscription).
    fn want(&mut self, topic: (TopicKind, String)) -> Result<(), RunError> {
        let until = Instant::now() + UNSUBSCRIBE_AFTER;
        if let Some((_, wanted)) = self.subscriptions.get_mut(&topic) {
            *wanted = until;
            return Ok(());
        }
        let (kind, vehicle) = (topic.0, topic.1.clone());
        let key = data_key(&self.config.swarm, &vehicle, kind);
        let tx = self.tx.clone();
        let v = vehicle.clone();
        let sub = self
            .session
            .declare_subscriber(key.clone())
            // Not this bridge's own puts (a topic read here before it was published here, then
            // published here too, would come back as a conflict on every sample).
            .allowed_origin(Locality::Remote)
            .callback(move |s: Sample| {
                let _ = tx.send(Arrival::of_sample(kind, &v, false, &s));
            })
            .wait()
            .map_err(|e| RunError::Failed(format!("subscribing to {key:?} on Zenoh: {e}")))?;
        self.subscriptions.insert(topic.clone(), (sub, until));
        self.ask_newest(&topic)
    }

    /// Asks the hosts that publish `topic` for its newest sample (iceoryx2's history of one,
    /// across): for a reader here that came after it was published. Asked when the topic is
    /// first wanted here and again when a host announces it (a question asked before the link
    /// was up, or before that host published, has no answer).
    fn ask_newest(&self, topic: &(TopicKind, String)) -> Result<(), RunError> {
        let (kind, vehicle) = (topic.0, topic.1.clone());
        let key = data_key(&self.config.swarm, &vehicle, kind);
        let tx = self.tx.clone();
        self.session
            .get(key.clone())
            .allowed_destination(Locality::Remote)
            .callback(move |reply| {
                if let Ok(s) = reply.result() {
                    let _ = tx.send(Arrival::of_sample(kind, &vehicle, true, s));
                }
            })
            .wait()
            .map_err(|e| RunError::Failed(format!("asking for the newest {key:?}: {e}")))?;
        Ok(())
    }

    fn token_up(&mut self, t: Token) -> Result<(), RunError> {
        let topic = (t.kind, t.vehicle.clone());
        if let Some(i) = self.imports.get_mut(&topic) {
            if i.hosts.is_empty() {
                // Made by its first sample, before its token.
                i.hosts.push(t.host);
            } else if !i.hosts.contains(&t.host) {
                say!(
                    "echelon-bridge: {}/{} is published on hosts {} and {}: both brought in",
                    t.vehicle,
                    t.kind,
                    i.hosts.join(", "),
                    t.host
                );
                i.hosts.push(t.host);
            }
            return Ok(());
        }
        if self.bring_in(topic.clone(), Some(t.host))? && self.subscriptions.contains_key(&topic) {
            self.ask_newest(&topic)?;
        }
        Ok(())
    }

    /// Makes the import of `topic` (from `host`, when its token named it; a sample can come
    /// before its token, which travels apart from it): takes its owner's name here and opens
    /// its publisher. `false` when it cannot be brought in (its name is held here, or it is
    /// published here).
    fn bring_in(
        &mut self,
        topic: (TopicKind, String),
        host: Option<String>,
    ) -> Result<bool, RunError> {
        let from = host.clone().unwrap_or_else(|| "(not yet named)".into());
        let here = self
            .published_here
            .lock()
            .map(|s| s.contains(&topic))
            .unwrap_or(false);
        if here {
            self.refuse(
                &topic,
                format!(
                    "{}/{} is published here and on host {from}: not brought in (two processes of one name)",
                    topic.1, topic.0
                ),
            );
            return Ok(false);
        }
        let role = owner_of(&topic.1, topic.0);
        if let Some(role) = &role
            && !self.hold(role, &topic, &from)?
        {
            return Ok(false);
        }
        let port = open_import(self.bus, &topic.1, topic.0).map_err(|m| {
            RunError::Failed(format!(
                "opening {}/{} here for host {from}: {m}",
                topic.1, topic.0
            ))
        })?;
        say!(
            "echelon-bridge: bringing in {}/{} from host {from}",
            topic.1,
            topic.0
        );
        self.refused_topics.remove(&topic);
        self.imports.insert(
            topic,
            Import {
                hosts: host.into_iter().collect(),
                port,
                newest_frame: None,
                published: 0,
                role,
            },
        );
        Ok(true)
    }

    /// Takes (or shares) the claim of `role` for a topic brought in; `false` when a live
    /// process here holds it.
    fn hold(
        &mut self,
        role: &Role,
        topic: &(TopicKind, String),
        host: &str,
    ) -> Result<bool, RunError> {
        if let Some(p) = self.claims.get_mut(role) {
            p.users += 1;
            return Ok(true);
        }
        match Claim::take(&self.config.swarm, role.clone()) {
            Ok(mut claim) => {
                claim
                    .record_node(self.bus)
                    .map_err(|e| RunError::failed("recording the bridge's node in a claim", e))?;
                self.claims.insert(
                    role.clone(),
                    ProxyClaim {
                        _claim: claim,
                        users: 1,
                    },
                );
                Ok(true)
            }
            Err(ClaimError::Held { pid, .. }) => {
                let who = pid.map_or("a process".to_string(), |p| format!("pid {p}"));
                self.refuse(
                    topic,
                    format!(
                        "{}/{} of host {host} not brought in: {role} runs here too ({who})",
                        topic.1, topic.0
                    ),
                );
                Ok(false)
            }
            Err(e) => Err(RunError::failed("claiming a name for another host", e)),
        }
    }

    fn refuse(&mut self, topic: &(TopicKind, String), why: String) {
        if self.refused_topics.get(topic) != Some(&why) {
            say!("echelon-bridge: {why}");
            self.stats.conflicts += 1;
            self.refused_topics.insert(topic.clone(), why);
        }
    }

    fn token_down(&mut self, t: &Token) {
        let topic = (t.kind, t.vehicle.clone());
        let Some(i) = self.imports.get_mut(&topic) else {
            return;
        };
        i.hosts.retain(|h| *h != t.host);
        if !i.hosts.is_empty() {
            return;
        }
        if let Some(i) = self.imports.remove(&topic) {
            say!(
                "echelon-bridge: host {} no longer brings out {}/{} ({} samples brought in)",
                t.host,
                t.vehicle,
                t.kind,
                i.published
            );
            *self
                .stats
                .published
                .entry(format!("{}/{}", t.vehicle, t.kind))
                .or_default() += i.published;
            if let Some(role) = i.role
                && let Some(p) = self.claims.get_mut(&role)
            {
                p.users -= 1;
                if p.users == 0 {
                    self.claims.remove(&role);
                }
            }
        }
    }

    fn sample(
        &mut self,
        kind: TopicKind,
        vehicle: String,
        history: bool,
        schema: Option<String>,
        bytes: &[u8],
        attachment: Option<&[u8]>,
    ) -> Result<(), RunError> {
        let topic = (kind, vehicle.clone());
        let known = self.imports.contains_key(&topic)
            || (self.subscriptions.contains_key(&topic) && self.bring_in(topic.clone(), None)?);
        if !known {
            self.stats.unannounced += 1;
            return Ok(());
        }
        let Some(i) = self.imports.get_mut(&topic) else {
            return Ok(());
        };
        if history && i.newest_frame.is_some() {
            return Ok(());
        }
        match i
            .port
            .publish_bytes(schema.as_deref(), bytes, attachment)
            .map_err(RunError::Failed)?
        {
            Ok(frame) => {
                if i.published == 0 {
                    say!(
                        "echelon-bridge: first sample of {vehicle}/{kind} from host {}: frame {frame}{}",
                        i.hosts.join(","),
                        if history {
                            " (its newest, asked for)"
                        } else {
                            ""
                        }
                    );
                }
                i.published += 1;
                i.newest_frame = Some(frame);
            }
            Err(refusal) => {
                let n = self.stats.refused.entry(refusal.reason()).or_default();
                if *n == 0 {
                    say!(
                        "echelon-bridge: refused a sample of {}/{} from host {}: {refusal} (this and others like it are counted)",
                        vehicle,
                        kind,
                        i.hosts.join(",")
                    );
                }
                *n += 1;
            }
        }
        Ok(())
    }

    /// Subscribes on Zenoh to the topics brought in that are read here, and drops the
    /// subscriptions no reader wanted for [`UNSUBSCRIBE_AFTER`]. A reader that came after the topic's newest sample gets it now: a lockstep plant
    /// publishes its first truth once, and the mocap waits for it.
    fn follow_interest(&mut self) -> Result<(), RunError> {
        let mut read = Vec::new();
        for (topic, i) in self.imports.iter_mut() {
            let readers = i.port.readers_here(self.export_node);
            // Cheap when nothing changed (iceoryx2 compares a counter); a reader count alone
            // would miss one reader replacing another.
            // A failure (a reader killed mid-connection) is not the bridge's: the next sample's
            // publish connects again and says what fails.
            if readers > 0 && i.published > 0 {
                let _ = i.port.update_connections();
            }
            if readers > 0 {
                read.push(topic.clone());
            }
        }
        for topic in read {
            self.want(topic)?;
        }
        let now = Instant::now();
        self.subscriptions.retain(|_, (_, until)| *until > now);
        Ok(())
    }
}
