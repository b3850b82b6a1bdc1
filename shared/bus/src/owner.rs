//! The owner check of a [`Subscriber`](crate::Subscriber) opened with
//! [`Bus::subscriber_owned_by`](crate::Bus::subscriber_owned_by): a topic with an owner (a
//! vehicle's commands: its brain; poses and the clock: the mocap emulator) accepts samples only
//! from the publishers of the process that holds the owner's [`Claim`](crate::Claim). Any other
//! process that publishes there (a second program, a script, a test) is ignored and counted,
//! instead of being taken for a restarted owner.
//!
//! A publisher is judged once, when its first sample arrives: its node (from the service's
//! list of publishers, in shared memory) is compared with the node the owner's claim file
//! names; the file is read only when the node is not the one it named at the last reading. A
//! claim names its holder's node before the holder creates any publisher, so an owner's new
//! publisher is accepted from its first sample.

use std::path::PathBuf;

use iceoryx2::prelude::{CallbackProgression, ipc};
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use crate::claim::{ClaimRead, read_claim};
use crate::{Message, Role};

/// How many ignored publishers a subscriber names (the others are only counted).
pub const MAX_FOREIGN: usize = 16;
/// How many accepted publishers it remembers (an owner restarted several times; the frame
/// check rejects the leftovers of replaced ones).
const ACCEPTED_MEMORY: usize = 4;

/// A publisher whose samples a subscriber with an owner ignores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ForeignPublisher {
    /// Its iceoryx2 publisher id.
    pub publisher: u128,
    /// The pid of the process that created it (`None` when it was gone by its first sample).
    pub pid: Option<u32>,
    /// Its samples ignored so far.
    pub ignored: u64,
    /// The owner's pid, from its claim, when it was first ignored (`None`: no owner then).
    pub owner_pid: Option<u32>,
}

/// The node of publisher `origin` on the service of `pubs`, if the service still lists it.
pub(crate) fn publisher_node<T: Message>(
    origin: u128,
    pubs: &PortFactory<ipc::Service, T, ()>,
) -> Option<iceoryx2::identifiers::UniqueNodeId> {
    let mut node = None;
    pubs.dynamic_config().list_publishers(|d| {
        if d.publisher_id.value() == origin {
            node = Some(d.node_id);
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    node
}

/// The owner check (see the module doc).
#[derive(Debug)]
pub(crate) struct OwnerGate {
    owner: Role,
    claim: PathBuf,
    /// The owner's node and pid at the last reading of its claim.
    owner_node: Option<u128>,
    owner_pid: Option<u32>,
    accepted: [Option<u128>; ACCEPTED_MEMORY],
    foreign: Vec<ForeignPublisher>,
    /// How many of `foreign` [`OwnerGate::next_unreported`] returned.
    reported: usize,
}

impl OwnerGate {
    pub(crate) fn new(owner: Role, claim: PathBuf) -> Self {
        Self {
            owner,
            claim,
            owner_node: None,
            owner_pid: None,
            accepted: [None; ACCEPTED_MEMORY],
            foreign: Vec::new(),
            reported: 0,
        }
    }

    pub(crate) fn owner(&self) -> &Role {
        &self.owner
    }

    pub(crate) fn foreign(&self) -> &[ForeignPublisher] {
        &self.foreign
    }

    pub(crate) fn next_unreported(&mut self) -> Option<ForeignPublisher> {
        let f = self.foreign.get(self.reported).copied()?;
        self.reported += 1;
        Some(f)
    }

    /// The id of a publisher of the owner's node on the service of `pubs`, if it has one now
    /// (the claim is read again only when no publisher is of the node it named last).
    pub(crate) fn owner_publisher<T: Message>(
        &mut self,
        pubs: &PortFactory<ipc::Service, T, ()>,
    ) -> Option<u128> {
        let find = |owner: Option<u128>| {
            let mut found = None;
            let owner = owner?;
            pubs.dynamic_config().list_publishers(|d| {
                if d.node_id.value() == owner {
                    found = Some(d.publisher_id.value());
                    CallbackProgression::Stop
                } else {
                    CallbackProgression::Continue
                }
            });
            found
        };
        if let Some(p) = find(self.owner_node) {
            return Some(p);
        }
        if pubs.dynamic_config().number_of_publishers() == 0 {
            return None;
        }
        if let ClaimRead::Holder(h) = read_claim(&self.claim) {
            (self.owner_node, self.owner_pid) = (h.node, h.pid);
        }
        find(self.owner_node)
    }

    /// Whether the sample of publisher `origin` on the service of `pubs` comes from the owner.
    pub(crate) fn admits<T: Message>(
        &mut self,
        origin: u128,
        pubs: &PortFactory<ipc::Service, T, ()>,
    ) -> bool {
        if self.accepted.contains(&Some(origin)) {
            return true;
        }
        if let Some(f) = self.foreign.iter_mut().find(|f| f.publisher == origin) {
            f.ignored += 1;
            return false;
        }
        // A publisher not seen before: whose node is it, and whose does the claim name?
        let node = publisher_node(origin, pubs);
        let of_owner = |owner: Option<u128>| node.is_some_and(|n| Some(n.value()) == owner);
        if !of_owner(self.owner_node) {
            match read_claim(&self.claim) {
                ClaimRead::Holder(h) => (self.owner_node, self.owner_pid) = (h.node, h.pid),
                ClaimRead::Absent => (self.owner_node, self.owner_pid) = (None, None),
                // Being written: judged again on its next sample.
                ClaimRead::Unknown => return false,
            }
        }
        if of_owner(self.owner_node) {
            self.accepted.rotate_right(1);
            self.accepted[0] = Some(origin);
            return true;
        }
        if self.foreign.len() < MAX_FOREIGN {
            let pid = node
                .and_then(|n| n.pid::<ipc::Service>().ok())
                .and_then(|p| u32::try_from(p.value()).ok());
            self.foreign.push(ForeignPublisher {
                publisher: origin,
                pid,
                ignored: 1,
                owner_pid: self.owner_pid,
            });
        }
        false
    }
}
