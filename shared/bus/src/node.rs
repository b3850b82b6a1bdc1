//! [`Bus`]: one process's node in a swarm's namespace, and the opening of the swarm's services
//! with their sizing ([`Qos`]) and retries.

use core::fmt;
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::prelude::{Node, NodeBuilder, NodeName, ServiceName, SignalHandlingMode, ipc};
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

use crate::error::Words;
use crate::housekeeping::{self, CleanupReport};
use crate::namespace::{HalfMadeSweeper, swarm_config_on};
use crate::permissions::make_management_file_private;
use crate::qos::EVENT_ID_MAX;
use crate::retry::{event_open_is_transient, pubsub_open_is_transient, retry_transient};
use crate::{
    Message, NameError, Qos, ROOT_ENV, TopicKind, root_base_from_env, service_name, validate_name,
};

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
        /// The longest allowed folder path, bytes ([`MAX_ROOT_DIR_LEN`](crate::MAX_ROOT_DIR_LEN)).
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
                "cannot create node {node:?} in swarm {swarm:?}: {}",
                Words(source)
            ),
        }
    }
}

impl std::error::Error for BusOpenError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::InvalidSwarmName(e) => Some(e),
            Self::NodeCreation { source, .. } => Some(source),
            Self::InvalidNodeName { .. }
            | Self::InvalidRoot { .. }
            | Self::RootTooLong { .. }
            | Self::InvalidPrefix { .. } => None,
        }
    }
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

impl Bus {
    /// Opens the bus of `swarm` as node `node_name`, in the root folder under
    /// [`root_base_from_env`] (`$ECHELON_IOX_ROOT` or `/tmp/echelon`).
    pub fn open(swarm: &str, node_name: &str) -> Result<Bus, BusOpenError> {
        Self::open_in(&root_base_from_env(), swarm, node_name)
    }

    /// Opens the bus of `swarm` as node `node_name`, with the swarm's root folder
    /// `<base>/<swarm>/` (`base` must be absolute).
    pub fn open_in(base: &Path, swarm: &str, node_name: &str) -> Result<Bus, BusOpenError> {
        Self::open_on(base, crate::host_from_env().as_deref(), swarm, node_name)
    }

    /// Opens the bus of `swarm` on host `host` as node `node_name` ([`Bus::open_in`] with the
    /// prefix of [`namespace_prefix_on`](crate::namespace_prefix_on) that host): for a program
    /// that plays several hosts on one machine (the bridge's tests), where the others read
    /// [`HOST_ENV`](crate::HOST_ENV).
    pub fn open_on(
        base: &Path,
        host: Option<&str>,
        swarm: &str,
        node_name: &str,
    ) -> Result<Bus, BusOpenError> {
        // iceoryx2 warns that no config file was loaded (the wait set reads the global config,
        // which is built in code here): keep its log to errors unless IOX2_LOG_LEVEL says more.
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
        let (config, root, prefix) = swarm_config_on(base, host, swarm)?;
        let name = NodeName::new(node_name).map_err(|_| BusOpenError::InvalidNodeName {
            name: node_name.to_string(),
        })?;
        // Node creation cleans up the dead nodes' ports, which opens their connections: first
        // remove the segments a killed process left half made, or that clean-up waits forever.
        crate::namespace::gated_sweep(&prefix);
        let sweeper = HalfMadeSweeper::start(&prefix);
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
        drop(sweeper);
        make_management_file_private(host, swarm);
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

    /// The iceoryx2 id of this process's node (what its claim records, [`Claim::record_node`](crate::Claim::record_node)).
    pub fn node_id(&self) -> u128 {
        self.node.id().value()
    }

    /// The underlying iceoryx2 node (for anything this module does not wrap).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The service name `<swarm>/<vehicle>/<kind>`, checked: `Err((Some(e), _))` for an invalid
    /// vehicle name, `Err((None, service))` for a name iceoryx2 refuses.
    pub(crate) fn names(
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

    /// Opens or creates the event service paired with a topic, sized by `qos`, retrying races
    /// with other processes ([`retry_transient`]).
    pub(crate) fn open_event(
        &self,
        name: &ServiceName,
        qos: Qos,
    ) -> Result<
        iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
        EventOpenOrCreateError,
    > {
        let _sweeper = HalfMadeSweeper::start(&self.prefix);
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
            event_open_is_transient,
        )
    }

    /// Opens or creates a topic's publish-subscribe service, sized by `qos` (safe overflow on),
    /// retrying races with other processes ([`retry_transient`]).
    pub(crate) fn open_pubsub<T: Message>(
        &self,
        name: &ServiceName,
        qos: Qos,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        PublishSubscribeOpenOrCreateError,
    > {
        let _sweeper = HalfMadeSweeper::start(&self.prefix);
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
            pubsub_open_is_transient,
        )
    }

    /// Removes the stale resources of the swarm's dead nodes (processes killed without clean-up)
    /// now, without waiting. iceoryx2 also does it when a node is created or dropped and when a
    /// service is opened; a long-lived process calls this now and then.
    pub fn cleanup_dead_nodes(&self) -> CleanupReport {
        housekeeping::cleanup_dead_nodes(&self.config)
    }
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use super::*;

    #[test]
    fn node_creation_error_is_a_sentence_with_its_cause() {
        let e = BusOpenError::NodeCreation {
            swarm: "lab".into(),
            node: "mocap".into(),
            source: NodeCreationFailure::InsufficientPermissions,
        };
        assert_eq!(
            e.to_string(),
            "cannot create node \"mocap\" in swarm \"lab\": insufficient permissions"
        );
        assert_eq!(
            e.source()
                .and_then(|s| s.downcast_ref::<NodeCreationFailure>()),
            Some(&NodeCreationFailure::InsufficientPermissions)
        );
    }

    #[test]
    fn an_invalid_swarm_name_is_the_source() {
        let e = Bus::open_in(Path::new("/tmp/echelon-unit"), "a.b", "n").err();
        assert!(matches!(e, Some(BusOpenError::InvalidSwarmName(_))));
        let source = e
            .as_ref()
            .and_then(|e| e.source())
            .and_then(|s| s.downcast_ref::<NameError>());
        assert!(matches!(
            source,
            Some(NameError::InvalidCharacter { character: '.', .. })
        ));
        let e = Bus::open_in(Path::new("relative"), "lab", "n").err();
        assert!(matches!(e, Some(BusOpenError::InvalidRoot { .. })));
        assert!(e.and_then(|e| e.source().map(|_| ())).is_none());
    }
}
