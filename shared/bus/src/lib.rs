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
//! - Owners: a name of a swarm (its launcher, its mocap emulator, a vehicle's brain or plant, a
//!   recorder's observer name) has one live process, which takes its [`Claim`] when it starts; a
//!   second claimant is refused with the holder's pid. A subscriber opened with
//!   [`Bus::subscriber_owned_by`] accepts samples only from the claim holder's publishers (a
//!   vehicle's commands from its brain, poses and the clock from the mocap emulator) and counts
//!   what it ignores.
//! - Nodes and wait sets are built with `SignalHandlingMode::Disabled`: iceoryx2 installs no
//!   signal handler, the process owns SIGINT/SIGTERM (signal-hook), and a blocked
//!   [`Waiter::wait`] returns [`WaitOutcome::Interrupted`] when a handled signal arrives.
//!
//! One job per file: `namespace` (prefix, root folder, iceoryx2 config), `qos` (sizing),
//! `node` ([`Bus`]), `claim` ([`Claim`]: one live owner per name), `retry` (transient failures of
//! opening a service), `discovery`, `permissions` (private files), `signals` (signal set-up),
//! `diagnostics` (a process's lines on standard error, [`say!`], never fatal), `publisher`,
//! `subscriber`, `filter` (the frame check), `owner` (a topic's owner check), `error` (iceoryx2's
//! errors in words), `waiter`, `housekeeping` (a thread for discovery and dead-node
//! clean-up), `removal` (deleting a swarm's namespace). Everything public is re-exported here.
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

pub use echelon_core::names::{MAX_NAME_LEN, NameError, validate_name};
pub use echelon_messages::topic::{
    CLOCK_SOURCE, FAULT_SOURCE, ParseTopicKindError, TopicKind, service_name,
};
pub use echelon_messages::{Message, monotonic_ns};

mod claim;
pub mod diagnostics;
mod discovery;
mod error;
mod filter;
mod housekeeping;
mod namespace;
mod node;
mod owner;
mod permissions;
mod publisher;
mod qos;
mod removal;
mod retry;
mod signals;
mod subscriber;
mod waiter;

pub use claim::{CLAIMS_DIR, Claim, ClaimError, Holder, Role, claim_holder, claim_holder_in};
pub use discovery::DiscoverError;
pub use housekeeping::{CleanupReport, Housekeeping, HousekeepingConfig, HousekeepingUpdate};
pub use namespace::{
    DEFAULT_ROOT_BASE, HALF_MADE_MIN_AGE, HOST_ENV, MAX_ROOT_DIR_LEN, READABLE_PREFIX_MAX,
    ROOT_ENV, SHM_DIR, host_from_env, namespace_prefix, namespace_prefix_on, namespace_root_in,
    remove_half_made_segments, root_base_from_env, shm_files_of, shm_files_on,
};
pub use node::{Bus, BusOpenError};
pub use owner::{ForeignPublisher, MAX_FOREIGN};
pub use permissions::private_files;
pub use publisher::{PublishError, Publisher, PublisherOpenError};
pub use qos::{Qos, namespace_json, qos_of};
pub use removal::{
    NamespaceRemoval, NamespaceRemoveError, remove_namespace_in, remove_namespace_on,
    remove_swarm_namespace,
};
pub use signals::prepare_signal_handling;
pub use subscriber::{RxCounters, Subscriber, SubscriberOpenError};
pub use waiter::{
    AttachError, Fired, WAITER_CAPACITY, WaitError, WaitKey, WaitOutcome, Waiter, WaiterCreateError,
};
