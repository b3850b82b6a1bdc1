//! [`Publisher`]: publishes one topic's samples and wakes its listeners; opened with
//! [`Bus::publisher`].

use core::fmt;

use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::update_connections::{ConnectionFailure, UpdateConnections};
use iceoryx2::port::{LoanError, SendError};
use iceoryx2::prelude::ipc;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

use crate::error::Words;
use crate::{Bus, Message, NameError, TopicKind, monotonic_ns, qos_of};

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
                write!(f, "cannot open service {service:?}: {}", Words(source))
            }
            Self::EventService { service, source } => {
                write!(
                    f,
                    "cannot open event service {service:?}: {}",
                    Words(source)
                )
            }
            Self::Port { service, source } => {
                write!(
                    f,
                    "cannot create a publisher on {service:?}: {}",
                    Words(source)
                )
            }
            Self::Notifier { service, source } => {
                write!(
                    f,
                    "cannot create a notifier on {service:?}: {}",
                    Words(source)
                )
            }
        }
    }
}

impl std::error::Error for PublisherOpenError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::InvalidVehicleName(e) => Some(e),
            Self::Service { source, .. } => Some(source),
            Self::EventService { source, .. } => Some(source),
            Self::Port { source, .. } => Some(source),
            Self::Notifier { source, .. } => Some(source),
            Self::WrongPayload { .. } | Self::InvalidServiceName { .. } => None,
        }
    }
}

impl Bus {
    /// A publisher of `T` on `<swarm>/<vehicle>/<kind>` (opened or created with [`Qos`](crate::Qos)).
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
            service_factory: pubsub,
            notifier,
            service,
            published: 0,
        })
    }
}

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
                write!(f, "cannot loan a sample on {service:?}: {}", Words(source))
            }
            Self::Send { service, source } => {
                write!(f, "cannot send a sample on {service:?}: {}", Words(source))
            }
            Self::Notify { service, source } => {
                write!(
                    f,
                    "sent on {service:?} but cannot wake its listeners: {}",
                    Words(source)
                )
            }
            Self::Connections { service, source } => {
                write!(
                    f,
                    "cannot connect to the subscribers of {service:?}: {}",
                    Words(source)
                )
            }
        }
    }
}

impl std::error::Error for PublishError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Loan { source, .. } => Some(source),
            Self::Send { source, .. } => Some(source),
            Self::Notify { source, .. } => Some(source),
            Self::Connections { source, .. } => Some(source),
        }
    }
}

/// Publishes `T` on one topic and wakes its listeners.
pub struct Publisher<T: Message> {
    port: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    service_factory:
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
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

    /// How many subscribers of nodes other than `node` the topic has now (dead processes'
    /// included until they are cleaned up; a shared-memory read): whether anyone here reads
    /// what a bridge brings.
    pub fn subscribers_not_of(&self, node: u128) -> usize {
        crate::subscriber::subscribers_not_of(&self.service_factory, node)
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

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;

    use super::*;

    #[test]
    fn open_error_names_the_service_and_the_cause_in_words() {
        let cause = PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            PublishSubscribeOpenError::IncompatibleTypes,
        );
        let e = PublisherOpenError::Service {
            service: "lab/v1/pose".into(),
            source: cause,
        };
        let text = e.to_string();
        assert!(
            text.starts_with("cannot open service \"lab/v1/pose\": incompatible types"),
            "{text}"
        );
        assert!(!text.contains("::"), "{text}");
        assert_eq!(
            e.source()
                .and_then(|s| s.downcast_ref::<PublishSubscribeOpenOrCreateError>()),
            Some(&cause)
        );
        let e = PublisherOpenError::Port {
            service: "lab/v1/pose".into(),
            source: PublisherCreateError::ExceedsMaxSupportedPublishers,
        };
        assert_eq!(
            e.to_string(),
            "cannot create a publisher on \"lab/v1/pose\": exceeds max supported publishers"
        );
        assert!(
            e.source()
                .and_then(|s| s.downcast_ref::<PublisherCreateError>())
                .is_some()
        );
    }

    #[test]
    fn publish_error_keeps_the_iceoryx2_error_as_source() {
        let e = PublishError::Send {
            service: "lab/v1/cmd".into(),
            source: SendError::LoanError(LoanError::OutOfMemory),
        };
        assert_eq!(
            e.to_string(),
            "cannot send a sample on \"lab/v1/cmd\": out of memory"
        );
        assert_eq!(
            e.source().and_then(|s| s.downcast_ref::<SendError>()),
            Some(&SendError::LoanError(LoanError::OutOfMemory))
        );
        let e = PublishError::Notify {
            service: "lab/v1/cmd".into(),
            source: NotifierNotifyError::EventIdOutOfBounds,
        };
        assert_eq!(
            e.to_string(),
            "sent on \"lab/v1/cmd\" but cannot wake its listeners: event id out of bounds"
        );
        assert!(e.source().is_some());
    }
}
