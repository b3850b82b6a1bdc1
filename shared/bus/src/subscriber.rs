//! [`Subscriber`]: receives one topic's samples, checks them and counts what it rejects;
//! opened with [`Bus::subscriber`].

use core::fmt;
use std::rc::Rc;

use iceoryx2::port::listener::{Listener, ListenerCreateError};
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::prelude::ipc;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

use crate::ForeignPublisher;
use crate::claim::claim_path;
use crate::error::Words;
use crate::filter::{FrameFilter, Verdict};
use crate::owner::OwnerGate;
use crate::{Bus, Message, NameError, Role, TopicKind, qos_of};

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
                    "cannot create a subscriber on {service:?}: {}",
                    Words(source)
                )
            }
            Self::Listener { service, source } => {
                write!(
                    f,
                    "cannot create a listener on {service:?}: {}",
                    Words(source)
                )
            }
        }
    }
}

impl std::error::Error for SubscriberOpenError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::InvalidVehicleName(e) => Some(e),
            Self::Service { source, .. } => Some(source),
            Self::EventService { source, .. } => Some(source),
            Self::Port { source, .. } => Some(source),
            Self::Listener { source, .. } => Some(source),
            Self::WrongPayload { .. } | Self::InvalidServiceName { .. } => None,
        }
    }
}

impl Bus {
    /// A subscriber of `T` on `<swarm>/<vehicle>/<kind>` (opened or created with [`Qos`](crate::Qos)),
    /// with its listener for a [`Waiter`](crate::Waiter).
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
            gate: None,
            exclusion: None,
        })
    }

    /// Like [`Bus::subscriber`], accepting samples only from the publishers of the process that
    /// holds `owner`'s claim ([`crate::Claim`]): a vehicle's commands only from its brain, poses
    /// and the clock only from the mocap emulator. Samples of any other publisher are ignored
    /// and counted (`rejected_foreign`, [`Subscriber::next_foreign`]).
    ///
    /// The check costs nothing for a publisher already judged: the owner's claim file is read
    /// only when a publisher not seen before sends (a restarted owner's new publisher is
    /// accepted once its claim names its node).
    pub fn subscriber_owned_by<T: Message>(
        &self,
        vehicle: &str,
        kind: TopicKind,
        owner: &Role,
    ) -> Result<Subscriber<T>, SubscriberOpenError> {
        let mut sub = self.subscriber(vehicle, kind)?;
        sub.gate = Some(Box::new(OwnerGate::new(
            owner.clone(),
            claim_path(self.root(), owner),
        )));
        Ok(sub)
    }
}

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
    /// Ignored: from a publisher of a process that does not hold the topic's owner claim
    /// ([`Bus::subscriber_owned_by`]).
    pub rejected_foreign: u64,
    /// Accepted restarts: the frame number dropped to a much lower value (see [`Subscriber`]).
    pub restarts: u64,
    /// iceoryx2 receive failures (the drain stopped there).
    pub receive_errors: u64,
    /// Skipped, not rejected: from a publisher of the node the subscriber was told to pass over
    /// ([`Subscriber::excluding_node`]: a bridge does not send back what it brought).
    pub excluded: u64,
}

impl RxCounters {
    /// Samples accepted.
    pub fn accepted(&self) -> u64 {
        self.received - self.rejected()
    }
    /// Samples rejected, for any reason.
    pub fn rejected(&self) -> u64 {
        self.rejected_nonfinite
            + self.rejected_backwards
            + self.rejected_superseded
            + self.rejected_foreign
    }
}

/// Receives `T` from one topic, with receive-side checks.
///
/// Checks, in order, on every sample taken from the port:
/// 0. with an owner ([`Bus::subscriber_owned_by`]), from a publisher of the owner's process,
///    else `rejected_foreign`;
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
/// The subscriber's queue holds [`Qos::subscriber_buffer`](crate::Qos::subscriber_buffer) samples; older ones are overwritten
/// (safe overflow): the newest matters.
pub struct Subscriber<T: Message> {
    port: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    service_factory:
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    pub(crate) listener: Rc<Listener<ipc::Service>>,
    service: String,
    counters: RxCounters,
    filter: FrameFilter,
    gate: Option<Box<OwnerGate>>,
    exclusion: Option<Box<Exclusion>>,
}

/// How many subscribers of nodes other than `node` the service of `factory` lists now.
pub(crate) fn subscribers_not_of<T: Message>(
    factory: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    node: u128,
) -> usize {
    use iceoryx2::prelude::CallbackProgression;
    use iceoryx2::service::port_factory::PortFactory as _;
    let mut n = 0;
    factory.dynamic_config().list_subscribers(|d| {
        if d.node_id.value() != node {
            n += 1;
        }
        CallbackProgression::Continue
    });
    n
}

/// Publishers already judged by [`Subscriber::excluding_node`]: `(publisher, of the node)`.
#[derive(Debug)]
struct Exclusion {
    node: u128,
    judged: Vec<(u128, bool)>,
}

/// How many judged publishers an exclusion remembers (restarted publishers replace the oldest).
const EXCLUSION_MEMORY: usize = 16;

impl Exclusion {
    /// Whether publisher `origin` is of the excluded node (looked up once per publisher).
    fn excludes<T: Message>(
        &mut self,
        origin: u128,
        pubs: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    ) -> bool {
        if let Some(&(_, excluded)) = self.judged.iter().find(|(p, _)| *p == origin) {
            return excluded;
        }
        let node = crate::owner::publisher_node(origin, pubs).map(|n| n.value());
        let excluded = node == Some(self.node);
        if node.is_some() {
            if self.judged.len() == EXCLUSION_MEMORY {
                self.judged.remove(0);
            }
            self.judged.push((origin, excluded));
        }
        excluded
    }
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
        if let Some(exclusion) = &mut self.exclusion
            && exclusion.excludes(origin, &self.service_factory)
        {
            self.counters.excluded += 1;
            return Some(None);
        }
        self.counters.received += 1;
        if let Some(gate) = &mut self.gate
            && !gate.admits(origin, &self.service_factory)
        {
            self.counters.rejected_foreign += 1;
            return Some(None);
        }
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

    /// The iceoryx2 id of the service this subscriber's port belongs to (two subscribers of one
    /// topic with different ids are in two services of the same name: one was removed and made
    /// again under the other).
    pub fn service_id(&self) -> String {
        use iceoryx2::service::port_factory::PortFactory as _;
        format!("{:?}", self.service_factory.unique_service_id())
    }

    /// The same subscriber, passing over every sample of the publishers of node `node` (counted
    /// in [`RxCounters::excluded`], not as received): a bridge's export of a topic does not
    /// take back what its own import published there.
    pub fn excluding_node(mut self, node: u128) -> Self {
        self.exclusion = Some(Box::new(Exclusion {
            node,
            judged: Vec::new(),
        }));
        self
    }

    /// Whether the topic has a publisher of a node other than `node` now (dead processes'
    /// included until they are cleaned up; a shared-memory read).
    pub fn has_publisher_not_of(&self, node: u128) -> bool {
        use iceoryx2::prelude::CallbackProgression;
        use iceoryx2::service::port_factory::PortFactory as _;
        let mut found = false;
        self.service_factory.dynamic_config().list_publishers(|d| {
            if d.node_id.value() == node {
                CallbackProgression::Continue
            } else {
                found = true;
                CallbackProgression::Stop
            }
        });
        found
    }

    /// How many subscribers of nodes other than `node` the topic has now (dead processes'
    /// included until they are cleaned up; a shared-memory read).
    pub fn subscribers_not_of(&self, node: u128) -> usize {
        subscribers_not_of(&self.service_factory, node)
    }

    /// How many publishers the topic has now, dead processes' included until they are cleaned
    /// up (a shared-memory read, no system call).
    pub fn publishers(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory as _;
        self.service_factory.dynamic_config().number_of_publishers()
    }

    /// This port's iceoryx2 id and the publishers the service lists now, as `publisher@node`
    /// ids (for a failure message: iceoryx2 names a connection's `/dev/shm` file
    /// `<publisher>_<subscriber>.connection`).
    pub fn wiring(&self) -> String {
        use iceoryx2::prelude::CallbackProgression;
        use iceoryx2::service::port_factory::PortFactory as _;
        let mut pubs = Vec::new();
        self.service_factory.dynamic_config().list_publishers(|d| {
            pubs.push(format!("{}@{}", d.publisher_id.value(), d.node_id.value()));
            CallbackProgression::Continue
        });
        let me = self.port.id();
        let (mut subs, mut listed) = (0, false);
        self.service_factory.dynamic_config().list_subscribers(|d| {
            subs += 1;
            listed |= d.subscriber_id == me;
            CallbackProgression::Continue
        });
        format!(
            "subscriber {} of publishers {pubs:?}, {} in the service's list of {subs} subscriber(s)",
            me.value(),
            if listed { "itself" } else { "NOT itself" }
        )
    }

    /// The id of a publisher of the owner's process on the topic, if it has one now (a
    /// shared-memory read; the owner's claim file is read again only when no publisher is of
    /// the node it named last). `None` for a subscriber without an owner.
    pub fn owner_publisher(&mut self) -> Option<u128> {
        let gate = self.gate.as_deref_mut()?;
        gate.owner_publisher(&self.service_factory)
    }

    /// What this subscriber received and rejected so far.
    pub fn counters(&self) -> RxCounters {
        self.counters
    }

    /// The claim whose holder's publishers alone it accepts ([`Bus::subscriber_owned_by`]).
    pub fn owner(&self) -> Option<&Role> {
        self.gate.as_deref().map(OwnerGate::owner)
    }

    /// A publisher it ignored that no earlier call returned (each once, in the order they were
    /// first ignored), for a process to say so in its log; `None` at once when there is none.
    pub fn next_foreign(&mut self) -> Option<ForeignPublisher> {
        self.gate
            .as_deref_mut()
            .and_then(OwnerGate::next_unreported)
    }

    /// Every publisher it ignored, with how many of its samples (the first
    /// [`MAX_FOREIGN`](crate::MAX_FOREIGN) by name; the others only in
    /// `rejected_foreign`).
    pub fn foreign(&self) -> &[ForeignPublisher] {
        self.gate.as_deref().map_or(&[], OwnerGate::foreign)
    }

    /// The service name `<swarm>/<vehicle>/<kind>`.
    pub fn service_name(&self) -> &str {
        &self.service
    }
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use super::*;

    #[test]
    fn open_error_names_the_port_and_keeps_the_cause() {
        let e = SubscriberOpenError::Port {
            service: "lab/mocap/frame".into(),
            source: SubscriberCreateError::ExceedsMaxSupportedSubscribers,
        };
        assert_eq!(
            e.to_string(),
            "cannot create a subscriber on \"lab/mocap/frame\": exceeds max supported subscribers"
        );
        assert_eq!(
            e.source()
                .and_then(|s| s.downcast_ref::<SubscriberCreateError>()),
            Some(&SubscriberCreateError::ExceedsMaxSupportedSubscribers)
        );
        let e = SubscriberOpenError::WrongPayload {
            kind: TopicKind::Pose,
            payload: "Command",
        };
        assert!(e.source().is_none());
    }
}
