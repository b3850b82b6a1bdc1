//! The swarm's message bus: one iceoryx2 publish-subscribe service per (vehicle, kind), each
//! paired with an event service of the same name for waking, in a namespace of its own.
//!
//! - Service names are `<swarm>/<vehicle>/<kind>` ([`TopicKind`]: `truth`, `pose`, `cmd`,
//!   `reference`, `status`), plus the swarm-wide clock `<swarm>/mocap/frame`
//!   ([`TopicKind::Frame`] under the vehicle name [`CLOCK_SOURCE`]).
//! - Isolation: each swarm has its own iceoryx2 `global.prefix` (`e.<swarm>.`, or a hash for
//!   long names, see [`namespace_prefix`]) and its own root folder (`$ECHELON_IOX_ROOT/<swarm>/`,
//!   default `/tmp/echelon/<swarm>/`, at most [`MAX_ROOT_DIR_LEN`] bytes). The iceoryx2 `Config` is built here and passed to the
//!   node explicitly; no config file is read. Two swarms never see each other.
//! - Sizing ([`Qos`]) is fixed here and used by every opener, so the creator's values (final in
//!   iceoryx2) are always the same.
//! - [`Publisher::publish`] copies the payload into a loaned sample, stamps `stamp_wall_ns`,
//!   sends, then notifies. [`Subscriber`] checks what it gets (finite numbers, frames that do
//!   not go backwards) and counts what it rejects ([`RxCounters`]). [`Waiter`] blocks on the
//!   listeners of several subscribers at once.
//! - Nodes and wait sets are built with `SignalHandlingMode::Disabled`: iceoryx2 installs no
//!   signal handler, the process owns SIGINT/SIGTERM (signal-hook), and a blocked
//!   [`Waiter::wait`] returns [`WaitOutcome::Interrupted`] when a handled signal arrives.
//!
//! ```
//! use std::time::Duration;
//! use echelon_bus::{Bus, TopicKind, WaitOutcome, Waiter};
//! use echelon_messages::Pose;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let swarm = format!("doc-bus-{}", std::process::id());
//! let base = std::env::temp_dir().join("echelon-doc");
//! {
//!     let mocap = Bus::open_in(&base, &swarm, "mocap")?;
//!     let brain = Bus::open_in(&base, &swarm, "brain-v1")?;
//!     let mut poses = mocap.publisher::<Pose>("v1", TopicKind::Pose)?;
//!     let mut rx = brain.subscriber::<Pose>("v1", TopicKind::Pose)?;
//!     let mut waiter = Waiter::new()?;
//!     let key = waiter.attach(&rx)?;
//!
//!     poses.publish(&Pose { frame: 1, tracked: 1, ..Pose::default() })?;
//!     match waiter.wait(Duration::from_secs(5))? {
//!         WaitOutcome::Fired(fired) => assert!(fired.contains(key)),
//!         other => panic!("{other:?}"),
//!     }
//!     assert_eq!(rx.latest().map(|p| p.frame), Some(1));
//!     assert_eq!(brain.discover_vehicles(TopicKind::Pose)?, vec!["v1".to_string()]);
//! }
//! // after every process of the swarm exited:
//! echelon_bus::remove_namespace_in(&base, &swarm)?;
//! # let _ = std::fs::remove_dir(&base);
//! # Ok(())
//! # }
//! ```

use core::fmt;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::{NodeCreationFailure, NodeListFailure};
use iceoryx2::port::listener::{Listener, ListenerCreateError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::update_connections::{ConnectionFailure, UpdateConnections};
use iceoryx2::port::{LoanError, SendError};
use iceoryx2::prelude::{
    CallbackProgression, FileName, Node, NodeBuilder, NodeName, NodeState, SemanticString,
    ServiceName, SignalHandlingMode, ipc,
};
use iceoryx2::service::Service as _;
use iceoryx2::service::ServiceListError;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

pub use echelon_core::names::{MAX_NAME_LEN, NameError, validate_name};
pub use echelon_messages::topic::{CLOCK_SOURCE, ParseTopicKindError, TopicKind, service_name};
pub use echelon_messages::{Message, monotonic_ns};

mod housekeeping;
mod waiter;
pub use housekeeping::{Housekeeping, HousekeepingConfig, HousekeepingUpdate};
pub use waiter::{
    AttachError, Fired, WAITER_CAPACITY, WaitError, WaitKey, WaitOutcome, Waiter, WaiterCreateError,
};

/// Environment variable naming the folder under which every swarm's root folder is made.
pub const ROOT_ENV: &str = "ECHELON_IOX_ROOT";
/// Folder under which every swarm's root folder is made when [`ROOT_ENV`] is not set.
///
/// Short on purpose: see [`MAX_ROOT_DIR_LEN`].
pub const DEFAULT_ROOT_BASE: &str = "/tmp/echelon";
/// Longest root folder path (with its trailing '/'), bytes: iceoryx2 puts each listener's
/// Unix socket at `<root>/<prefix><port id, up to 39 digits>.ev`, and `sun_path` holds 107
/// bytes plus its NUL. With the default base, every valid swarm name fits.
pub const MAX_ROOT_DIR_LEN: usize = 107 - 15 - 39 - EVENT_SUFFIX.len();
/// Suffix of the listeners' Unix sockets (iceoryx2's default `.event`, shortened).
const EVENT_SUFFIX: &str = ".ev";
/// Where POSIX shared memory lives on Linux (flat: only the prefix separates swarms there).
pub const SHM_DIR: &str = "/dev/shm";

// ---------------------------------------------------------------------------------------------
// Names
// ---------------------------------------------------------------------------------------------

/// Swarm names up to this length appear verbatim in the iceoryx2 prefix; longer ones hashed.
pub const READABLE_PREFIX_MAX: usize = 12;

/// FNV-1a, 64 bit: stable across builds and processes.
fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// `v` in base 36, lower case (at most 13 digits for a u64).
fn base36(mut v: u64) -> String {
    const DIGITS: &[u8; 36] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::with_capacity(13);
    loop {
        out.push(DIGITS[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8_lossy(&out).into_owned()
}

/// The iceoryx2 `global.prefix` of a swarm: `e.<swarm>.` for names of at most
/// [`READABLE_PREFIX_MAX`] characters, else `e<h>.` with `h` the base-36 FNV-1a hash of the
/// name (at most 15 characters either way).
///
/// Why short: iceoryx2 names a listener's Unix socket `<root>/<prefix><port id><suffix>` and a
/// socket path holds at most 107 bytes. Why prefix-free: '.' cannot appear in a swarm name or a
/// hash, so no swarm's prefix is a prefix of another's, and a prefix match in the flat
/// `/dev/shm` selects exactly one swarm's files.
pub fn namespace_prefix(swarm: &str) -> Result<String, NameError> {
    validate_name(swarm)?;
    if swarm.len() <= READABLE_PREFIX_MAX {
        Ok(format!("e.{swarm}."))
    } else {
        Ok(format!("e{}.", base36(fnv1a64(swarm.as_bytes()))))
    }
}

/// The folder under which swarm root folders are made: `$ECHELON_IOX_ROOT` if set and not
/// empty, else [`DEFAULT_ROOT_BASE`].
pub fn root_base_from_env() -> PathBuf {
    match std::env::var_os(ROOT_ENV) {
        Some(v) if !v.is_empty() => PathBuf::from(v),
        _ => PathBuf::from(DEFAULT_ROOT_BASE),
    }
}

/// The iceoryx2 root folder of a swarm under `base`: `<base>/<swarm>/`.
pub fn namespace_root_in(base: &Path, swarm: &str) -> Result<PathBuf, NameError> {
    validate_name(swarm)?;
    Ok(base.join(swarm))
}

// ---------------------------------------------------------------------------------------------
// Sizing
// ---------------------------------------------------------------------------------------------

/// The sizing of a topic's publish-subscribe service and its event service.
///
/// Whoever creates a service fixes these values for its lifetime; every Echelon process opens
/// with the same values ([`TopicKind::qos`]), so opening never fails on them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples kept by the publisher for a subscriber that connects later.
    pub history: usize,
    /// Samples a subscriber's queue holds before the oldest is overwritten (safe overflow).
    pub subscriber_buffer: usize,
    /// Publisher ports at once: a restarted process must get a port while its dead
    /// predecessor's port lingers until clean-up.
    pub max_publishers: usize,
    /// Subscriber ports at once (followers, recorder, tools, mocap).
    pub max_subscribers: usize,
    /// Nodes (processes) that may have the service open at once.
    pub max_nodes: usize,
    /// Notifier ports of the paired event service (one per publisher).
    pub max_notifiers: usize,
    /// Listener ports of the paired event service (one per subscriber).
    pub max_listeners: usize,
}

/// The sizing of a kind's services: the clock keeps one frame of history, topics their own.
pub const fn qos_of(kind: TopicKind) -> Qos {
    match kind {
        TopicKind::Frame => Qos::CLOCK,
        _ => Qos::TOPIC,
    }
}

impl Qos {
    /// Per-vehicle topics (truth, pose, cmd, reference, status).
    pub const TOPIC: Qos = Qos {
        history: 1,
        subscriber_buffer: 64,
        max_publishers: 4,
        max_subscribers: 24,
        max_nodes: 64,
        max_notifiers: 4,
        max_listeners: 24,
    };
    /// The swarm-wide clock, read by every brain and plant: 2 per vehicle, plus the mocap, the
    /// launcher, the recorder and tools. 1024 holds 500 vehicles; the clock's shared memory
    /// grows with it (measured: see BENCHMARKS.md, /dev/shm per vehicle).
    pub const CLOCK: Qos = Qos {
        history: 1,
        subscriber_buffer: 64,
        max_publishers: 4,
        max_subscribers: 1024,
        max_nodes: 1024,
        max_notifiers: 4,
        max_listeners: 1024,
    };
}

// ---------------------------------------------------------------------------------------------
// Bus
// ---------------------------------------------------------------------------------------------

/// Why [`Bus::open`] failed.
#[derive(Debug)]
pub enum BusOpenError {
    /// The swarm name is invalid.
    InvalidSwarmName(NameError),
    /// The node name is not a valid iceoryx2 node name (at most 128 bytes).
    InvalidNodeName {
        /// The offending node name.
        name: String,
    },
    /// The swarm's root folder is not a valid iceoryx2 path (absolute, UTF-8, short enough).
    InvalidRoot {
        /// The offending folder.
        root: PathBuf,
    },
    /// The swarm's root folder path is too long for iceoryx2's Unix sockets.
    RootTooLong {
        /// The offending folder.
        root: PathBuf,
        /// The longest allowed folder path, bytes ([`MAX_ROOT_DIR_LEN`]).
        max: usize,
    },
    /// The swarm's prefix is not a valid iceoryx2 file name.
    InvalidPrefix {
        /// The offending prefix.
        prefix: String,
    },
    /// iceoryx2 could not create the node.
    NodeCreation {
        /// The swarm.
        swarm: String,
        /// The node name.
        node: String,
        /// What iceoryx2 said.
        source: NodeCreationFailure,
    },
}

impl fmt::Display for BusOpenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidSwarmName(e) => write!(f, "invalid swarm name: {e}"),
            Self::InvalidNodeName { name } => write!(f, "invalid node name {name:?}"),
            Self::InvalidRoot { root } => {
                write!(f, "invalid iceoryx2 root folder {}", root.display())
            }
            Self::RootTooLong { root, max } => write!(
                f,
                "iceoryx2 root folder {} is too long for Unix socket paths (at most {max} bytes; \
                 set {ROOT_ENV} to a shorter folder or use a shorter swarm name)",
                root.display()
            ),
            Self::InvalidPrefix { prefix } => write!(f, "invalid iceoryx2 prefix {prefix:?}"),
            Self::NodeCreation {
                swarm,
                node,
                source,
            } => write!(
                f,
                "cannot create node {node:?} in swarm {swarm:?}: {source:?}"
            ),
        }
    }
}

impl std::error::Error for BusOpenError {}

/// Why [`Bus::publisher`] failed.
#[derive(Debug)]
pub enum PublisherOpenError {
    /// The vehicle name is invalid.
    InvalidVehicleName(NameError),
    /// The payload type does not travel on this kind of topic.
    WrongPayload {
        /// The requested kind.
        kind: TopicKind,
        /// The payload's type name.
        payload: &'static str,
    },
    /// The service name is not a valid iceoryx2 service name.
    InvalidServiceName {
        /// The offending name.
        service: String,
    },
    /// The publish-subscribe service could not be opened or created.
    Service {
        /// The service.
        service: String,
        /// What iceoryx2 said (e.g. `IncompatibleTypes` for another payload type).
        source: PublishSubscribeOpenOrCreateError,
    },
    /// The paired event service could not be opened or created.
    EventService {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        source: EventOpenOrCreateError,
    },
    /// The publisher port could not be created (e.g. too many publishers).
    Port {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        source: PublisherCreateError,
    },
    /// The notifier port could not be created.
    Notifier {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        source: NotifierCreateError,
    },
}

impl fmt::Display for PublisherOpenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidVehicleName(e) => write!(f, "invalid vehicle name: {e}"),
            Self::WrongPayload { kind, payload } => {
                write!(f, "payload {payload} does not travel on {kind} topics")
            }
            Self::InvalidServiceName { service } => {
                write!(f, "invalid iceoryx2 service name {service:?}")
            }
            Self::Service { service, source } => {
                write!(f, "cannot open service {service:?}: {source:?}")
            }
            Self::EventService { service, source } => {
                write!(f, "cannot open event service {service:?}: {source:?}")
            }
            Self::Port { service, source } => {
                write!(f, "cannot create a publisher on {service:?}: {source:?}")
            }
            Self::Notifier { service, source } => {
                write!(f, "cannot create a notifier on {service:?}: {source:?}")
            }
        }
    }
}

impl std::error::Error for PublisherOpenError {}

/// Why [`Bus::subscriber`] failed.
#[derive(Debug)]
pub enum SubscriberOpenError {
    /// The vehicle name is invalid.
    InvalidVehicleName(NameError),
    /// The payload type does not travel on this kind of topic.
    WrongPayload {
        /// The requested kind.
        kind: TopicKind,
        /// The payload's type name.
        payload: &'static str,
    },
    /// The service name is not a valid iceoryx2 service name.
    InvalidServiceName {
        /// The offending name.
        service: String,
    },
    /// The publish-subscribe service could not be opened or created.
    Service {
        /// The service.
        service: String,
        /// What iceoryx2 said (e.g. `IncompatibleTypes` for another payload type).
        source: PublishSubscribeOpenOrCreateError,
    },
    /// The paired event service could not be opened or created.
    EventService {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        source: EventOpenOrCreateError,
    },
    /// The subscriber port could not be created (e.g. too many subscribers).
    Port {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        source: SubscriberCreateError,
    },
    /// The listener port could not be created.
    Listener {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        source: ListenerCreateError,
    },
}

impl fmt::Display for SubscriberOpenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidVehicleName(e) => write!(f, "invalid vehicle name: {e}"),
            Self::WrongPayload { kind, payload } => {
                write!(f, "payload {payload} does not travel on {kind} topics")
            }
            Self::InvalidServiceName { service } => {
                write!(f, "invalid iceoryx2 service name {service:?}")
            }
            Self::Service { service, source } => {
                write!(f, "cannot open service {service:?}: {source:?}")
            }
            Self::EventService { service, source } => {
                write!(f, "cannot open event service {service:?}: {source:?}")
            }
            Self::Port { service, source } => {
                write!(f, "cannot create a subscriber on {service:?}: {source:?}")
            }
            Self::Listener { service, source } => {
                write!(f, "cannot create a listener on {service:?}: {source:?}")
            }
        }
    }
}

impl std::error::Error for SubscriberOpenError {}

/// Why [`Bus::discover_vehicles`] failed.
#[derive(Debug)]
pub enum DiscoverError {
    /// iceoryx2 could not list the swarm's services.
    List {
        /// The swarm.
        swarm: String,
        /// What iceoryx2 said.
        source: ServiceListError,
    },
}

impl fmt::Display for DiscoverError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::List { swarm, source } => {
                write!(f, "cannot list the services of swarm {swarm:?}: {source:?}")
            }
        }
    }
}

impl std::error::Error for DiscoverError {}

/// What [`Bus::cleanup_dead_nodes`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub cleaned: u64,
    /// Dead nodes that could not be cleaned up (permissions, or another process is on it).
    pub failed: u64,
}

/// One process's connection to a swarm's bus: an iceoryx2 node in the swarm's namespace.
///
/// Dropping it (after its ports) releases the node's resources. Not `Send`-shareable across
/// threads for its ports (`ipc::Service` ports are not `Send`).
pub struct Bus {
    node: Node<ipc::Service>,
    config: Config,
    swarm: String,
    root: PathBuf,
    prefix: String,
}

impl fmt::Debug for Bus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Bus")
            .field("swarm", &self.swarm)
            .field("node", &self.node.name().as_str())
            .field("root", &self.root)
            .field("prefix", &self.prefix)
            .finish()
    }
}

/// The iceoryx2 config of a swarm's namespace rooted at `<base>/<swarm>/`.
fn swarm_config(base: &Path, swarm: &str) -> Result<(Config, PathBuf, String), BusOpenError> {
    let prefix = namespace_prefix(swarm).map_err(BusOpenError::InvalidSwarmName)?;
    let root = namespace_root_in(base, swarm).map_err(BusOpenError::InvalidSwarmName)?;
    let invalid_root = || BusOpenError::InvalidRoot { root: root.clone() };
    let root_str = root.to_str().ok_or_else(invalid_root)?;
    if !root.is_absolute() {
        return Err(invalid_root());
    }
    let root_dir = format!("{}/", root_str.trim_end_matches('/'));
    if root_dir.len() > MAX_ROOT_DIR_LEN {
        return Err(BusOpenError::RootTooLong {
            root: root.clone(),
            max: MAX_ROOT_DIR_LEN,
        });
    }
    let iox_root = iceoryx2::prelude::Path::new(root_dir.as_bytes()).map_err(|_| invalid_root())?;
    let iox_prefix = FileName::new(prefix.as_bytes()).map_err(|_| BusOpenError::InvalidPrefix {
        prefix: prefix.clone(),
    })?;

    let mut config = Config::default();
    config.global.set_root_path(&iox_root);
    config.global.prefix = iox_prefix;
    config.global.service.event_connection_suffix = FileName::new(EVENT_SUFFIX.as_bytes())
        .map_err(|_| BusOpenError::InvalidPrefix {
            prefix: EVENT_SUFFIX.to_string(),
        })?;
    // Clean-up of dead nodes on node creation/destruction and service open stays on (default).
    Ok((config, root, prefix))
}

impl Bus {
    /// Opens the bus of `swarm` as node `node_name`, in the root folder under
    /// [`root_base_from_env`] (`$ECHELON_IOX_ROOT` or `/tmp/echelon`).
    pub fn open(swarm: &str, node_name: &str) -> Result<Bus, BusOpenError> {
        Self::open_in(&root_base_from_env(), swarm, node_name)
    }

    /// Opens the bus of `swarm` as node `node_name`, with the swarm's root folder
    /// `<base>/<swarm>/` (`base` must be absolute).
    pub fn open_in(base: &Path, swarm: &str, node_name: &str) -> Result<Bus, BusOpenError> {
        // iceoryx2 warns that no config file was loaded (the wait set reads the global config,
        // which is built in code here): keep its log to errors unless IOX2_LOG_LEVEL says more.
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
        let (config, root, prefix) = swarm_config(base, swarm)?;
        let name = NodeName::new(node_name).map_err(|_| BusOpenError::InvalidNodeName {
            name: node_name.to_string(),
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|source| BusOpenError::NodeCreation {
                swarm: swarm.to_string(),
                node: node_name.to_string(),
                source,
            })?;
        // iceoryx2 creates the prefix's management file with mode 0666 whatever the umask: make
        // it private to this user like every other file of the swarm.
        if let Ok(files) = shm_files_of(swarm) {
            for f in files.iter().filter(|f| f.ends_with(".global_mgmt")) {
                use std::os::unix::fs::PermissionsExt;
                let _ = std::fs::set_permissions(
                    Path::new(SHM_DIR).join(f),
                    std::fs::Permissions::from_mode(0o600),
                );
            }
        }
        Ok(Bus {
            node,
            config,
            swarm: swarm.to_string(),
            root,
            prefix,
        })
    }

    /// The swarm's name.
    pub fn swarm(&self) -> &str {
        &self.swarm
    }

    /// The swarm's iceoryx2 root folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The swarm's iceoryx2 `global.prefix`.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The iceoryx2 config of the swarm's namespace.
    pub fn iceoryx2_config(&self) -> &Config {
        &self.config
    }

    /// The underlying iceoryx2 node (for anything this module does not wrap).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    fn names(
        &self,
        vehicle: &str,
        kind: TopicKind,
    ) -> Result<(String, ServiceName), (Option<NameError>, String)> {
        validate_name(vehicle).map_err(|e| (Some(e), String::new()))?;
        let service = service_name(&self.swarm, vehicle, kind);
        match ServiceName::new(&service) {
            Ok(name) => Ok((service, name)),
            Err(_) => Err((None, service)),
        }
    }

    fn open_event(
        &self,
        name: &ServiceName,
        qos: Qos,
    ) -> Result<
        iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
        EventOpenOrCreateError,
    > {
        retry_transient(
            || {
                self.node
                    .service_builder(name)
                    .event()
                    .max_notifiers(qos.max_notifiers)
                    .max_listeners(qos.max_listeners)
                    .max_nodes(qos.max_nodes)
                    .event_id_max_value(EVENT_ID_MAX)
                    .open_or_create()
            },
            |e| {
                use iceoryx2::service::builder::event::{
                    EventCreateError as C, EventOpenError as O,
                };
                matches!(
                    e,
                    EventOpenOrCreateError::SystemInFlux
                        | EventOpenOrCreateError::EventOpenError(
                            O::DoesNotExist | O::HangsInCreation | O::Interrupt
                        )
                        | EventOpenOrCreateError::EventCreateError(
                            C::AlreadyExists | C::IsBeingCreatedByAnotherInstance | C::Interrupt
                        )
                )
            },
        )
    }

    fn open_pubsub<T: Message>(
        &self,
        name: &ServiceName,
        qos: Qos,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        PublishSubscribeOpenOrCreateError,
    > {
        retry_transient(
            || {
                self.node
                    .service_builder(name)
                    .publish_subscribe::<T>()
                    .history_size(qos.history)
                    .subscriber_max_buffer_size(qos.subscriber_buffer)
                    .max_publishers(qos.max_publishers)
                    .max_subscribers(qos.max_subscribers)
                    .max_nodes(qos.max_nodes)
                    .enable_safe_overflow(true)
                    .open_or_create()
            },
            |e| {
                use iceoryx2::service::builder::publish_subscribe::{
                    PublishSubscribeCreateError as C, PublishSubscribeOpenError as O,
                };
                matches!(
                    e,
                    PublishSubscribeOpenOrCreateError::SystemInFlux
                        | PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                            O::DoesNotExist | O::HangsInCreation | O::Interrupt
                        )
                        | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                            C::AlreadyExists
                                | C::IsBeingCreatedByAnotherInstance
                                | C::HangsInCreation
                                | C::Interrupt
                        )
                )
            },
        )
    }

    /// A publisher of `T` on `<swarm>/<vehicle>/<kind>` (opened or created with [`Qos`]).
    pub fn publisher<T: Message>(
        &self,
        vehicle: &str,
        kind: TopicKind,
    ) -> Result<Publisher<T>, PublisherOpenError> {
        if T::KIND != kind {
            return Err(PublisherOpenError::WrongPayload {
                kind,
                payload: T::TYPE_NAME,
            });
        }
        let (service, name) = self.names(vehicle, kind).map_err(|e| match e {
            (Some(e), _) => PublisherOpenError::InvalidVehicleName(e),
            (None, service) => PublisherOpenError::InvalidServiceName { service },
        })?;
        let qos = qos_of(kind);
        let pubsub =
            self.open_pubsub::<T>(&name, qos)
                .map_err(|source| PublisherOpenError::Service {
                    service: service.clone(),
                    source,
                })?;
        let event =
            self.open_event(&name, qos)
                .map_err(|source| PublisherOpenError::EventService {
                    service: service.clone(),
                    source,
                })?;
        let port =
            pubsub
                .publisher_builder()
                .create()
                .map_err(|source| PublisherOpenError::Port {
                    service: service.clone(),
                    source,
                })?;
        let notifier =
            event
                .notifier_builder()
                .create()
                .map_err(|source| PublisherOpenError::Notifier {
                    service: service.clone(),
                    source,
                })?;
        Ok(Publisher {
            port,
            notifier,
            service,
            published: 0,
        })
    }

    /// A subscriber of `T` on `<swarm>/<vehicle>/<kind>` (opened or created with [`Qos`]),
    /// with its listener for a [`Waiter`].
    pub fn subscriber<T: Message>(
        &self,
        vehicle: &str,
        kind: TopicKind,
    ) -> Result<Subscriber<T>, SubscriberOpenError> {
        if T::KIND != kind {
            return Err(SubscriberOpenError::WrongPayload {
                kind,
                payload: T::TYPE_NAME,
            });
        }
        let (service, name) = self.names(vehicle, kind).map_err(|e| match e {
            (Some(e), _) => SubscriberOpenError::InvalidVehicleName(e),
            (None, service) => SubscriberOpenError::InvalidServiceName { service },
        })?;
        let qos = qos_of(kind);
        let pubsub =
            self.open_pubsub::<T>(&name, qos)
                .map_err(|source| SubscriberOpenError::Service {
                    service: service.clone(),
                    source,
                })?;
        let event =
            self.open_event(&name, qos)
                .map_err(|source| SubscriberOpenError::EventService {
                    service: service.clone(),
                    source,
                })?;
        let port = pubsub
            .subscriber_builder()
            .buffer_size(qos.subscriber_buffer)
            .create()
            .map_err(|source| SubscriberOpenError::Port {
                service: service.clone(),
                source,
            })?;
        let listener =
            event
                .listener_builder()
                .create()
                .map_err(|source| SubscriberOpenError::Listener {
                    service: service.clone(),
                    source,
                })?;
        Ok(Subscriber {
            port,
            service_factory: pubsub,
            listener: Rc::new(listener),
            service,
            counters: RxCounters::default(),
            filter: FrameFilter::default(),
        })
    }

    /// The vehicles that have a `kind` topic in this swarm, sorted, from iceoryx2's service
    /// listing (so a process sees vehicles that appear after it started; call it now and then).
    ///
    /// A topic exists while any process holds it open (publisher or subscriber), and a dead
    /// process's topics until its node is cleaned up: a listed vehicle is not necessarily alive;
    /// judge that by the age of its data. For [`TopicKind::Frame`] this lists [`CLOCK_SOURCE`].
    pub fn discover_vehicles(&self, kind: TopicKind) -> Result<Vec<String>, DiscoverError> {
        Ok(list_topics(&self.config, &self.swarm, &[kind])?
            .into_iter()
            .map(|(_, vehicle)| vehicle)
            .collect())
    }

    /// The `(kind, vehicle)` pairs of every topic of the given kinds in this swarm, sorted: one
    /// listing of the services for all kinds (see [`Bus::discover_vehicles`]).
    pub fn discover_topics(
        &self,
        kinds: &[TopicKind],
    ) -> Result<Vec<(TopicKind, String)>, DiscoverError> {
        list_topics(&self.config, &self.swarm, kinds)
    }

    /// Removes the stale resources of the swarm's dead nodes (processes killed without clean-up)
    /// now, without waiting. iceoryx2 also does it when a node is created or dropped and when a
    /// service is opened; a long-lived process calls this now and then.
    pub fn cleanup_dead_nodes(&self) -> CleanupReport {
        housekeeping::cleanup_dead_nodes(&self.config)
    }
}

/// The largest event id on the swarm's event services: every notification is id 0 ("new
/// sample"). iceoryx2's default, 255, makes every listener drain visit 256 atomic counters:
/// measured, a third of the receiving process's time in a bus hop (`perf`, `echelon-bench hop`).
const EVENT_ID_MAX: usize = 0;

/// How long opening a service keeps retrying a race with other processes.
const OPEN_RETRY_FOR: Duration = Duration::from_secs(10);

/// Calls `open` until it succeeds, fails for good, or [`OPEN_RETRY_FOR`] passes.
///
/// iceoryx2's `open_or_create` tries to open, then to create, and gives up after about a second
/// when another process keeps creating or removing the same service at the same moment. With
/// hundreds of processes starting at once that happens (measured: a 256-vehicle swarm's mocap
/// exited with `DoesNotExist`); these races end when the other process finishes, so they are
/// retried with a growing pause (1 ms to 50 ms).
fn retry_transient<T, E>(
    mut open: impl FnMut() -> Result<T, E>,
    transient: impl Fn(&E) -> bool,
) -> Result<T, E> {
    let deadline = Instant::now() + OPEN_RETRY_FOR;
    let mut pause = Duration::from_millis(1);
    loop {
        match open() {
            Err(e) if transient(&e) && Instant::now() < deadline => {
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(50));
            }
            result => return result,
        }
    }
}

/// One listing of the services in the namespace of `config`: the `(kind, vehicle)` pairs of
/// `swarm`'s topics of the given kinds, sorted and without duplicates.
fn list_topics(
    config: &Config,
    swarm: &str,
    kinds: &[TopicKind],
) -> Result<Vec<(TopicKind, String)>, DiscoverError> {
    list_topics_counted(config, swarm, kinds).map(|(found, _)| found)
}

/// [`list_topics`], and how many services the listing read (of every kind and swarm).
fn list_topics_counted(
    config: &Config,
    swarm: &str,
    kinds: &[TopicKind],
) -> Result<(Vec<(TopicKind, String)>, usize), DiscoverError> {
    let mut found: Vec<(TopicKind, String)> = Vec::new();
    let mut services = 0usize;
    ipc::Service::list(config, |details| {
        services += 1;
        let name = details.static_details.name().as_str();
        if let Some((vehicle, kind)) = name
            .strip_prefix(swarm)
            .and_then(|rest| rest.strip_prefix('/'))
            .and_then(|rest| rest.rsplit_once('/'))
            && let Ok(kind) = kind.parse::<TopicKind>()
            && kinds.contains(&kind)
            && validate_name(vehicle).is_ok()
        {
            found.push((kind, vehicle.to_string()));
        }
        CallbackProgression::Continue
    })
    .map_err(|source| DiscoverError::List {
        swarm: swarm.to_string(),
        source,
    })?;
    found.sort();
    found.dedup();
    Ok((found, services))
}

/// Makes every file this process creates from now on private to its user (umask 077): the
/// swarm's shared-memory segments, sockets and folders must not be readable or writable by other
/// users. iceoryx2 sets some modes explicitly (measured and documented in the README).
pub fn private_files() {
    // SAFETY: umask(2) only changes this process's file-mode creation mask.
    unsafe {
        libc::umask(0o077);
    }
}

/// Call once, before registering signal handlers with signal-hook. iceoryx2 keeps a process-wide
/// signal handler that it creates lazily, the first time it zeroes a new shared-memory segment
/// (`SignalHandler::call_and_fetch` in iceoryx2-bb-posix's `shared_memory.rs`); creating it
/// installs iceoryx2's own SIGINT/SIGTERM handlers over any installed before, which would leave
/// a process deaf to SIGTERM. Creating it first lets signal-hook install its handler after it,
/// chaining to it. (Read from the 0.10.0 source; not observed in a failing run here.)
pub fn prepare_signal_handling() {
    let _ = iceoryx2_bb_posix::signal::SignalHandler::last_signal();
}

// ---------------------------------------------------------------------------------------------
// Publisher
// ---------------------------------------------------------------------------------------------

/// Why [`Publisher::publish`] or [`Publisher::update_connections`] failed.
#[derive(Debug)]
pub enum PublishError {
    /// No sample could be loaned from the publisher's data segment.
    Loan {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        source: LoanError,
    },
    /// The sample could not be delivered.
    Send {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        source: SendError,
    },
    /// The sample was sent but the listeners could not be woken.
    Notify {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        source: NotifierNotifyError,
    },
    /// A connection to a subscriber could not be established.
    Connections {
        /// The service.
        service: String,
        /// What iceoryx2 said.
        source: ConnectionFailure,
    },
}

impl fmt::Display for PublishError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Loan { service, source } => {
                write!(f, "cannot loan a sample on {service:?}: {source:?}")
            }
            Self::Send { service, source } => {
                write!(f, "cannot send a sample on {service:?}: {source:?}")
            }
            Self::Notify { service, source } => {
                write!(f, "sent on {service:?} but cannot notify: {source:?}")
            }
            Self::Connections { service, source } => {
                write!(f, "cannot update connections of {service:?}: {source:?}")
            }
        }
    }
}

impl std::error::Error for PublishError {}

/// Publishes `T` on one topic and wakes its listeners.
pub struct Publisher<T: Message> {
    port: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    service: String,
    published: u64,
}

impl<T: Message> fmt::Debug for Publisher<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Publisher")
            .field("service", &self.service)
            .field("published", &self.published)
            .finish()
    }
}

impl<T: Message> Publisher<T> {
    /// Copies `msg` into a loaned sample, sets its `stamp_wall_ns` to [`monotonic_ns`] now,
    /// sends it, then notifies the topic's listeners. No heap allocation.
    pub fn publish(&mut self, msg: &T) -> Result<(), PublishError> {
        let mut value = *msg;
        value.set_stamp_wall_ns(monotonic_ns());
        self.send(value)
    }

    /// Like [`Publisher::publish`] but keeps `msg.stamp_wall_ns` as it is (for relays and
    /// replays).
    pub fn publish_unstamped(&mut self, msg: &T) -> Result<(), PublishError> {
        self.send(*msg)
    }

    fn send(&mut self, value: T) -> Result<(), PublishError> {
        let sample = self
            .port
            .loan_uninit()
            .map_err(|source| PublishError::Loan {
                service: self.service.clone(),
                source,
            })?;
        sample
            .write_payload(value)
            .send()
            .map_err(|source| PublishError::Send {
                service: self.service.clone(),
                source,
            })?;
        self.published += 1;
        self.notifier
            .notify()
            .map_err(|source| PublishError::Notify {
                service: self.service.clone(),
                source,
            })?;
        Ok(())
    }

    /// Connects subscribers that appeared since the last publish and hands them the history
    /// (the last sample). iceoryx2 does this on every publish; a publisher that publishes
    /// rarely calls it now and then so that late subscribers get the last sample soon.
    pub fn update_connections(&self) -> Result<(), PublishError> {
        self.port
            .update_connections()
            .map_err(|source| PublishError::Connections {
                service: self.service.clone(),
                source,
            })
    }

    /// Samples published so far by this port.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// The service name `<swarm>/<vehicle>/<kind>`.
    pub fn service_name(&self) -> &str {
        &self.service
    }
}

// ---------------------------------------------------------------------------------------------
// Subscriber
// ---------------------------------------------------------------------------------------------

/// What a [`Subscriber`] received and rejected so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RxCounters {
    /// Samples taken from the port, accepted or not.
    pub received: u64,
    /// Rejected: a non-finite number in a floating-point field.
    pub rejected_nonfinite: u64,
    /// Rejected: the frame number went backwards (and was not a restart).
    pub rejected_backwards: u64,
    /// Rejected: from a publisher that a restarted publisher has replaced.
    pub rejected_superseded: u64,
    /// Accepted restarts: the frame number dropped to a much lower value (see [`Subscriber`]).
    pub restarts: u64,
    /// iceoryx2 receive failures (the drain stopped there).
    pub receive_errors: u64,
}

impl RxCounters {
    /// Samples accepted.
    pub fn accepted(&self) -> u64 {
        self.received - self.rejected()
    }
    /// Samples rejected, for any reason.
    pub fn rejected(&self) -> u64 {
        self.rejected_nonfinite + self.rejected_backwards + self.rejected_superseded
    }
}

/// How many replaced publishers a subscriber remembers (to reject their leftovers).
const SUPERSEDED_MEMORY: usize = 4;

/// The receive-side frame check of a [`Subscriber`].
#[derive(Debug, Clone, Copy, Default)]
struct FrameFilter {
    /// (publisher id, frame) of the last accepted sample.
    last: Option<(u128, u64)>,
    /// Publishers replaced by a restarted one, newest first.
    superseded: [Option<u128>; SUPERSEDED_MEMORY],
}

/// The verdict of [`FrameFilter::check`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    Accept,
    Restart,
    Backwards,
    Superseded,
}

impl FrameFilter {
    fn supersede(&mut self, origin: u128) {
        if self.superseded.contains(&Some(origin)) {
            return;
        }
        self.superseded.rotate_right(1);
        self.superseded[0] = Some(origin);
    }

    fn check(&mut self, origin: u128, frame: u64) -> Verdict {
        if self.superseded.contains(&Some(origin)) {
            return Verdict::Superseded;
        }
        let verdict = match self.last {
            None => Verdict::Accept,
            Some((last_origin, last_frame)) if last_origin == origin => {
                if frame >= last_frame {
                    Verdict::Accept
                } else if frame <= last_frame / 2 {
                    Verdict::Restart
                } else {
                    Verdict::Backwards
                }
            }
            Some((last_origin, last_frame)) => {
                // A new publisher replaces the previous one (one publisher per topic).
                self.supersede(last_origin);
                if frame >= last_frame {
                    Verdict::Accept
                } else {
                    Verdict::Restart
                }
            }
        };
        if verdict != Verdict::Backwards {
            self.last = Some((origin, frame));
        }
        verdict
    }
}

/// Receives `T` from one topic, with receive-side checks.
///
/// Checks, in order, on every sample taken from the port:
/// 1. every floating-point field finite, else `rejected_nonfinite`;
/// 2. not from a publisher that a newer one replaced, else `rejected_superseded`;
/// 3. the frame number does not go backwards: equal frames are accepted (a plant publishes
///    several truths per motion-capture frame). A lower frame is accepted as a **restart**
///    (`restarts`) when it comes from a publisher port not seen before (a restarted process:
///    the previous port is then remembered as superseded), or, from the same port, when it is
///    at most half the last accepted frame (the frame source itself restarted, e.g. the mocap
///    emulator was restarted and counts from 0 again). Any other lower frame is
///    `rejected_backwards`.
///
/// The subscriber's queue holds [`Qos::subscriber_buffer`] samples; older ones are overwritten
/// (safe overflow): the newest matters.
pub struct Subscriber<T: Message> {
    port: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    service_factory:
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    listener: Rc<Listener<ipc::Service>>,
    service: String,
    counters: RxCounters,
    filter: FrameFilter,
}

impl<T: Message> fmt::Debug for Subscriber<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Subscriber")
            .field("service", &self.service)
            .field("counters", &self.counters)
            .finish()
    }
}

impl<T: Message> Subscriber<T> {
    /// Takes one sample off the port and checks it: `None` when the queue is empty,
    /// `Some(None)` for a rejected sample.
    fn next_checked(&mut self) -> Option<Option<T>> {
        let (value, origin) = match self.port.receive() {
            Ok(Some(sample)) => (*sample.payload(), sample.origin().value()),
            Ok(None) => return None,
            Err(_) => {
                self.counters.receive_errors += 1;
                return None;
            }
        };
        self.counters.received += 1;
        if !value.is_finite() {
            self.counters.rejected_nonfinite += 1;
            return Some(None);
        }
        match self.filter.check(origin, value.frame()) {
            Verdict::Accept => Some(Some(value)),
            Verdict::Restart => {
                self.counters.restarts += 1;
                Some(Some(value))
            }
            Verdict::Backwards => {
                self.counters.rejected_backwards += 1;
                Some(None)
            }
            Verdict::Superseded => {
                self.counters.rejected_superseded += 1;
                Some(None)
            }
        }
    }

    /// Drains the queue and returns the newest accepted sample, if any arrived.
    pub fn latest(&mut self) -> Option<T> {
        let mut newest = None;
        while let Some(checked) = self.next_checked() {
            if checked.is_some() {
                newest = checked;
            }
        }
        newest
    }

    /// Drains the queue, calling `f` with every accepted sample, oldest first.
    pub fn drain(&mut self, mut f: impl FnMut(T)) {
        while let Some(checked) = self.next_checked() {
            if let Some(value) = checked {
                f(value);
            }
        }
    }

    /// How many publishers the topic has now, dead processes' included until they are cleaned
    /// up (a shared-memory read, no system call).
    pub fn publishers(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory as _;
        self.service_factory.dynamic_config().number_of_publishers()
    }

    /// What this subscriber received and rejected so far.
    pub fn counters(&self) -> RxCounters {
        self.counters
    }

    /// The service name `<swarm>/<vehicle>/<kind>`.
    pub fn service_name(&self) -> &str {
        &self.service
    }
}

// ---------------------------------------------------------------------------------------------
// Namespace removal
// ---------------------------------------------------------------------------------------------

/// Why [`remove_swarm_namespace`] failed.
#[derive(Debug)]
pub enum NamespaceRemoveError {
    /// The swarm name is invalid.
    InvalidSwarmName(NameError),
    /// The swarm's config could not be built.
    Config(BusOpenError),
    /// The swarm's nodes could not be listed.
    ListNodes {
        /// The swarm.
        swarm: String,
        /// What iceoryx2 said.
        source: NodeListFailure,
    },
    /// Some node of the swarm is still alive: nothing was removed.
    NodesAlive {
        /// The swarm.
        swarm: String,
        /// How many nodes are alive.
        alive: usize,
    },
    /// The root folder could not be removed.
    RemoveRoot {
        /// The folder.
        root: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// `/dev/shm` could not be read.
    ReadShm {
        /// What the OS said.
        source: std::io::Error,
    },
    /// A shared-memory file of the swarm could not be removed.
    RemoveShm {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
}

impl fmt::Display for NamespaceRemoveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidSwarmName(e) => write!(f, "invalid swarm name: {e}"),
            Self::Config(e) => write!(f, "{e}"),
            Self::ListNodes { swarm, source } => {
                write!(f, "cannot list the nodes of swarm {swarm:?}: {source:?}")
            }
            Self::NodesAlive { swarm, alive } => write!(
                f,
                "swarm {swarm:?} still has {alive} live node(s): not removing its namespace"
            ),
            Self::RemoveRoot { root, source } => {
                write!(f, "cannot remove {}: {source}", root.display())
            }
            Self::ReadShm { source } => write!(f, "cannot read {SHM_DIR}: {source}"),
            Self::RemoveShm { path, source } => {
                write!(f, "cannot remove {}: {source}", path.display())
            }
        }
    }
}

impl std::error::Error for NamespaceRemoveError {}

/// What [`remove_swarm_namespace`] removed.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct NamespaceRemoval {
    /// The root folder existed and was removed.
    pub root_removed: bool,
    /// Files of the swarm's prefix removed from `/dev/shm`.
    pub shm_files_removed: Vec<PathBuf>,
}

/// Deletes a swarm's namespace under [`root_base_from_env`]: see [`remove_namespace_in`].
pub fn remove_swarm_namespace(swarm: &str) -> Result<NamespaceRemoval, NamespaceRemoveError> {
    remove_namespace_in(&root_base_from_env(), swarm)
}

/// Deletes the namespace of `swarm` rooted under `base`, once every process of it has exited:
/// the root folder `<base>/<swarm>/`, then the `/dev/shm` files of its prefix (including the
/// `..._node..global_mgmt` file iceoryx2 leaves behind even on a clean exit). Only files of
/// the swarm's own prefix are touched.
///
/// Refuses (removing nothing) while a node of the swarm is alive. Nodes of killed processes
/// are fine: their files go with the folder.
pub fn remove_namespace_in(
    base: &Path,
    swarm: &str,
) -> Result<NamespaceRemoval, NamespaceRemoveError> {
    let prefix = namespace_prefix(swarm).map_err(NamespaceRemoveError::InvalidSwarmName)?;
    let (config, root, _) = swarm_config(base, swarm).map_err(NamespaceRemoveError::Config)?;
    let mut removal = NamespaceRemoval::default();

    if root.exists() {
        let mut alive = 0usize;
        Node::<ipc::Service>::list(&config, |state| {
            if matches!(state, NodeState::Alive(_)) {
                alive += 1;
            }
            CallbackProgression::Continue
        })
        .map_err(|source| NamespaceRemoveError::ListNodes {
            swarm: swarm.to_string(),
            source,
        })?;
        if alive > 0 {
            return Err(NamespaceRemoveError::NodesAlive {
                swarm: swarm.to_string(),
                alive,
            });
        }
        std::fs::remove_dir_all(&root).map_err(|source| NamespaceRemoveError::RemoveRoot {
            root: root.clone(),
            source,
        })?;
        removal.root_removed = true;
    }

    let entries = match std::fs::read_dir(SHM_DIR) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(removal),
        Err(source) => return Err(NamespaceRemoveError::ReadShm { source }),
    };
    for entry in entries {
        let entry = entry.map_err(|source| NamespaceRemoveError::ReadShm { source })?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if !name.starts_with(prefix.as_str()) {
            continue;
        }
        let path = entry.path();
        match std::fs::remove_file(&path) {
            Ok(()) => removal.shm_files_removed.push(path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(NamespaceRemoveError::RemoveShm { path, source }),
        }
    }
    Ok(removal)
}

/// Names of the files of `swarm`'s prefix in `/dev/shm` (for checks and tests).
pub fn shm_files_of(swarm: &str) -> Result<Vec<String>, NameError> {
    let prefix = namespace_prefix(swarm)?;
    let mut names: Vec<String> = std::fs::read_dir(SHM_DIR)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter(|n| n.starts_with(prefix.as_str()))
        .collect();
    names.sort();
    Ok(names)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names() {
        assert!(validate_name("swarm-1_a").is_ok());
        assert_eq!(validate_name(""), Err(NameError::Empty));
        assert!(matches!(
            validate_name("a.b"),
            Err(NameError::InvalidCharacter { character: '.', .. })
        ));
        assert!(matches!(
            validate_name(&"x".repeat(33)),
            Err(NameError::TooLong { .. })
        ));
        assert!(validate_name(&"x".repeat(32)).is_ok());
        let e = validate_name("a/b").err().map(|e| e.to_string());
        assert!(e.is_some_and(|s| s.contains("\"a/b\"")));
    }

    #[test]
    fn kinds_round_trip() {
        for k in TopicKind::ALL {
            assert_eq!(k.as_str().parse::<TopicKind>(), Ok(k));
        }
        assert!("bogus".parse::<TopicKind>().is_err());
        assert_eq!(service_name("s", "v1", TopicKind::Cmd), "s/v1/cmd");
    }

    #[test]
    fn prefixes_are_prefix_free() {
        let a = namespace_prefix("a").ok();
        let ab = namespace_prefix("a_b").ok();
        assert_eq!(a.as_deref(), Some("e.a."));
        assert!(a.zip(ab).is_some_and(|(a, ab)| !ab.starts_with(&a)));
        let long = namespace_prefix(&"z".repeat(32)).unwrap_or_default();
        let long2 = namespace_prefix(&"z".repeat(31)).unwrap_or_default();
        assert!(long.starts_with('e') && !long.starts_with("e.") && long.ends_with('.'));
        assert!(long.len() <= 15 && long != long2);
        assert_eq!(base36(u64::MAX).len(), 13);
        // the default base fits every valid swarm name
        let longest_root_dir = format!("{DEFAULT_ROOT_BASE}/{}/", "x".repeat(MAX_NAME_LEN));
        assert!(longest_root_dir.len() <= MAX_ROOT_DIR_LEN);
    }

    #[test]
    fn frame_filter_rules() {
        let mut f = FrameFilter::default();
        assert_eq!(f.check(1, 10), Verdict::Accept);
        assert_eq!(f.check(1, 10), Verdict::Accept);
        assert_eq!(f.check(1, 8), Verdict::Backwards);
        assert_eq!(f.check(1, 11), Verdict::Accept);
        // same port, frame source restarted: much lower
        assert_eq!(f.check(1, 2), Verdict::Restart);
        assert_eq!(f.check(1, 3), Verdict::Accept);
        // a new port (restarted process) may start lower
        assert_eq!(f.check(2, 1), Verdict::Restart);
        // the old port's leftovers are rejected
        assert_eq!(f.check(1, 100), Verdict::Superseded);
        assert_eq!(f.check(2, 2), Verdict::Accept);
    }
}
