//! The bus ports of the bridge, with the payload type erased: one export port (a subscriber
//! here, whose samples go out) and one import port (a publisher here, of what came in) per
//! topic, whatever its kind.

use echelon_bus::{Bus, Publisher, Role, Subscriber, TopicKind, WaitKey, Waiter};
use echelon_messages::{Command, FaultEvent, Message, Pose, Reference, Status, Tick, Truth};

use crate::wire::{Refusal, check};

/// Runs `$body` with `$t` the payload type of kind `$kind`.
macro_rules! with_payload {
    ($kind:expr, $t:ident => $body:expr) => {
        match $kind {
            TopicKind::Truth => {
                type $t = Truth;
                $body
            }
            TopicKind::Pose => {
                type $t = Pose;
                $body
            }
            TopicKind::Cmd => {
                type $t = Command;
                $body
            }
            TopicKind::Reference => {
                type $t = Reference;
                $body
            }
            TopicKind::Status => {
                type $t = Status;
                $body
            }
            TopicKind::Frame => {
                type $t = Tick;
                $body
            }
            TopicKind::Fault => {
                type $t = FaultEvent;
                $body
            }
        }
    };
}

/// A sample taken here, to go out.
#[derive(Debug)]
pub(crate) struct Outgoing {
    /// Its publisher's `CLOCK_MONOTONIC` stamp: samples of one wake-up go out in the order
    /// they were published here (a frame's poses before its tick).
    pub stamp_wall_ns: u64,
    /// The export it belongs to.
    pub export: usize,
    /// Its frame.
    pub frame: u64,
    /// Its bytes.
    pub bytes: Vec<u8>,
}

/// A subscriber of one local topic whose samples go out.
pub(crate) trait ExportPort {
    /// Takes every accepted sample, appending it to `out`.
    fn drain_into(&mut self, export: usize, out: &mut Vec<Outgoing>);
    /// Attaches the port to `waiter`.
    fn attach(&self, waiter: &mut Waiter) -> Result<WaitKey, String>;
    /// Whether a publisher of another node than `node` (the bridge's import) publishes here.
    fn published_here(&self, node: u128) -> bool;
    /// How many subscribers of other nodes than `node` (the bridge's export) read it here.
    fn readers_here(&self, node: u128) -> usize;
    /// The payload's type name.
    fn type_name(&self) -> &'static str;
    /// The payload's encoding on the wire.
    fn encoding(&self) -> zenoh::bytes::Encoding;
    /// The payload's layout fingerprint attachment.
    fn fingerprint(&self) -> [u8; 8];
}

impl<T: Message> ExportPort for Subscriber<T> {
    fn drain_into(&mut self, export: usize, out: &mut Vec<Outgoing>) {
        self.drain(|m| {
            out.push(Outgoing {
                stamp_wall_ns: m.stamp_wall_ns(),
                export,
                frame: m.frame(),
                bytes: m.as_bytes().to_vec(),
            })
        });
    }
    fn attach(&self, waiter: &mut Waiter) -> Result<WaitKey, String> {
        waiter.attach(self).map_err(|e| e.to_string())
    }
    fn published_here(&self, node: u128) -> bool {
        self.has_publisher_not_of(node)
    }
    fn readers_here(&self, node: u128) -> usize {
        self.subscribers_not_of(node)
    }
    fn type_name(&self) -> &'static str {
        T::TYPE_NAME
    }
    fn encoding(&self) -> zenoh::bytes::Encoding {
        crate::wire::encoding_of::<T>()
    }
    fn fingerprint(&self) -> [u8; 8] {
        crate::wire::fingerprint_bytes_of::<T>()
    }
}

/// Opens the export port of `<vehicle>/<kind>`: samples of the topic's owner alone where it has
/// one ([`crate::keys::owner_of`] of the kinds whose readers check it: commands, poses, the
/// clock), never those of `import_node` (what this bridge brought in).
pub(crate) fn open_export(
    bus: &Bus,
    vehicle: &str,
    kind: TopicKind,
    import_node: u128,
) -> Result<Box<dyn ExportPort>, String> {
    let owner: Option<Role> = match kind {
        TopicKind::Cmd | TopicKind::Pose | TopicKind::Frame => crate::keys::owner_of(vehicle, kind),
        _ => None,
    };
    with_payload!(kind, T => {
        let sub = match &owner {
            Some(role) => bus.subscriber_owned_by::<T>(vehicle, kind, role),
            None => bus.subscriber::<T>(vehicle, kind),
        }
        .map_err(|e| e.to_string())?;
        Ok(Box::new(sub.excluding_node(import_node)) as Box<dyn ExportPort>)
    })
}

/// A publisher here of a topic that comes from another host.
pub(crate) trait ImportPort {
    /// Checks a sample that arrived and publishes it; its frame, or why it was refused.
    fn publish_bytes(
        &mut self,
        schema: Option<&str>,
        bytes: &[u8],
        attachment: Option<&[u8]>,
    ) -> Result<Result<u64, Refusal>, String>;
    /// How many subscribers of nodes other than `node` (the bridge's export) read it here.
    fn readers_here(&self, node: u128) -> usize;
    /// Connects the readers that came since the last sample and hands them the newest
    /// (iceoryx2 does so only at the next publish, which in lockstep may wait for them).
    fn update_connections(&self) -> Result<(), String>;
}

impl<T: Message> ImportPort for Publisher<T> {
    fn publish_bytes(
        &mut self,
        schema: Option<&str>,
        bytes: &[u8],
        attachment: Option<&[u8]>,
    ) -> Result<Result<u64, Refusal>, String> {
        match check::<T>(schema, bytes, attachment) {
            Ok(m) => {
                // Stamped again here: a stamp is this host's CLOCK_MONOTONIC, which another
                // host's is not (the plants schedule real time from the clock's stamps).
                self.publish(&m).map_err(|e| e.to_string())?;
                Ok(Ok(m.frame()))
            }
            Err(r) => Ok(Err(r)),
        }
    }
    fn readers_here(&self, node: u128) -> usize {
        self.subscribers_not_of(node)
    }
    fn update_connections(&self) -> Result<(), String> {
        Publisher::update_connections(self).map_err(|e| e.to_string())
    }
}

/// Opens the import port of `<vehicle>/<kind>`.
pub(crate) fn open_import(
    bus: &Bus,
    vehicle: &str,
    kind: TopicKind,
) -> Result<Box<dyn ImportPort>, String> {
    with_payload!(kind, T => {
        let p = bus.publisher::<T>(vehicle, kind).map_err(|e| e.to_string())?;
        Ok(Box::new(p) as Box<dyn ImportPort>)
    })
}
