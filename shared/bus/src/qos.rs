//! The sizing of the swarm's services ([`Qos`]): fixed here and used by every opener, so the
//! creator's values (final in iceoryx2) are always the same.
//!
//! ```
//! use echelon_bus::{Qos, TopicKind, qos_of};
//!
//! assert_eq!(qos_of(TopicKind::Frame), Qos::CLOCK);
//! assert!(qos_of(TopicKind::Pose).max_subscribers >= 16);
//! ```

use crate::TopicKind;

/// The sizing of a topic's publish-subscribe service and its event service.
///
/// Whoever creates a service fixes these values for its lifetime; every Echelon process opens
/// with the same values ([`qos_of`]), so opening never fails on them.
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
        // The fault topic is swarm-wide too: every lockstep plant reads it.
        TopicKind::Frame | TopicKind::Fault => Qos::CLOCK,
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

/// The largest event id on the swarm's event services: every notification is id 0 ("new
/// sample"). iceoryx2's default, 255, makes every listener drain visit 256 atomic counters:
/// measured, a third of the receiving process's time in a bus hop (`perf`, `echelon-bench hop`).
pub(crate) const EVENT_ID_MAX: usize = 0;

/// The namespace constants and every kind's [`Qos`] as JSON, committed as
/// `shared/bus/namespace.json`: the Python package (`python/echelon/namespace.py`) must open the
/// swarm's services exactly as Rust does (the creator's sizing is final), and its tests compare
/// its copy with this file (`python/tests/test_swarm.py`). A test here fails when the code and
/// the file differ (`ECHELON_BLESS=1 cargo test -p echelon-bus namespace_json` rewrites it).
pub fn namespace_json() -> String {
    let mut out = String::from("{\n");
    out.push_str(&format!(
        "  \"event_suffix\": \"{}\",\n  \"event_id_max\": {EVENT_ID_MAX},\n  \
         \"readable_prefix_max\": {},\n  \"max_root_dir_len\": {},\n  \"qos\": {{\n",
        crate::namespace::EVENT_SUFFIX,
        crate::READABLE_PREFIX_MAX,
        crate::MAX_ROOT_DIR_LEN,
    ));
    let kinds = TopicKind::ALL;
    for (i, kind) in kinds.iter().enumerate() {
        let q = qos_of(*kind);
        out.push_str(&format!(
            "    \"{}\": {{\"history\": {}, \"subscriber_buffer\": {}, \"max_publishers\": {}, \
             \"max_subscribers\": {}, \"max_nodes\": {}, \"max_notifiers\": {}, \
             \"max_listeners\": {}}}{}\n",
            kind.as_str(),
            q.history,
            q.subscriber_buffer,
            q.max_publishers,
            q.max_subscribers,
            q.max_nodes,
            q.max_notifiers,
            q.max_listeners,
            if i + 1 < kinds.len() { "," } else { "" }
        ));
    }
    out.push_str("  }\n}\n");
    out
}

#[cfg(test)]
mod tests {
    use super::namespace_json;

    #[test]
    fn namespace_json_is_the_committed_file() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("namespace.json");
        let now = namespace_json();
        if std::env::var_os("ECHELON_BLESS").is_some() {
            std::fs::write(&path, &now).unwrap();
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        assert_eq!(
            committed,
            now,
            "{} differs from the code: run ECHELON_BLESS=1 cargo test -p echelon-bus \
             namespace_json, and change python/echelon/namespace.py to match",
            path.display()
        );
    }
}
