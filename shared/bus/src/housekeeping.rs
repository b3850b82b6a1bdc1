//! [`Housekeeping`]: discovery of new vehicles and clean-up of dead nodes on a thread of their
//! own, off a process's frame loop.
//!
//! Both walk iceoryx2's file-system registry (every service's or node's static file, parsed),
//! and its cost grows with the swarm: listing every 100 ms took the mocap emulator to 27 % of a
//! vCPU at 16 vehicles (`perf`: TOML parsing of static files; `BENCHMARKS.md`). Run inside a
//! 50 Hz loop, that cost delayed frames; here the loop only
//! polls a channel, which does not allocate or make a system call when nothing is new.
//!
//! The thread only reads the registry and removes dead nodes' resources (iceoryx2's
//! inter-process clean-up, safe beside live ports); it opens no ports, so everything the frame
//! loop uses stays on the frame loop's thread.

use std::collections::BTreeSet;
use std::os::unix::ffi::OsStrExt;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::prelude::{CallbackProgression, Node, NodeState, SemanticString, ipc};

use crate::discovery::list_topics_counted;
use crate::{Bus, DiscoverError, TopicKind};

/// Longest time between two full listings while the service folder looks unchanged (a safety
/// net only: a complete listing of an unchanged folder finds nothing new).
const RELIST_EVERY: Duration = Duration::from_secs(30);

/// What a [`Housekeeping`] thread does, and how often.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HousekeepingConfig {
    /// Topic kinds whose vehicles to report as they appear (empty: no discovery).
    pub discover: Vec<TopicKind>,
    /// Time between two listings of the swarm's services.
    pub discover_every: Duration,
    /// Time between two clean-ups of dead nodes (`None`: never).
    pub cleanup_every: Option<Duration>,
}

/// One finding of the [`Housekeeping`] thread.
#[derive(Debug)]
pub enum HousekeepingUpdate {
    /// A vehicle with a topic of this kind, not reported before.
    Discovered {
        /// The topic kind.
        kind: TopicKind,
        /// The vehicle's name.
        vehicle: String,
    },
    /// A listing failed (reported once per failure; the thread tries again).
    DiscoverFailed(DiscoverError),
    /// A clean-up removed (or failed to remove) dead nodes' resources; not sent when there was
    /// nothing to do.
    Cleaned(CleanupReport),
}

/// A thread that discovers vehicles and cleans up dead nodes for one process (see the module
/// doc). Dropping it stops and joins the thread (promptly: it sleeps parked).
#[derive(Debug)]
pub struct Housekeeping {
    updates: Receiver<HousekeepingUpdate>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Housekeeping {
    /// Starts the thread for `bus`'s swarm.
    pub fn start(bus: &Bus, config: HousekeepingConfig) -> std::io::Result<Housekeeping> {
        let (tx, updates) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let iox = bus.iceoryx2_config().clone();
        let swarm = bus.swarm().to_string();
        let thread = std::thread::Builder::new()
            .name("echelon-housekeeping".into())
            .spawn({
                let stop = Arc::clone(&stop);
                move || run(&iox, &swarm, &config, &stop, &tx)
            })?;
        Ok(Housekeeping {
            updates,
            stop,
            thread: Some(thread),
        })
    }

    /// Calls `f` with every finding since the last poll (oldest first); returns at once.
    pub fn poll(&self, mut f: impl FnMut(HousekeepingUpdate)) {
        loop {
            match self.updates.try_recv() {
                Ok(u) => f(u),
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => return,
            }
        }
    }
}

impl Drop for Housekeeping {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

fn run(
    iox: &Config,
    swarm: &str,
    config: &HousekeepingConfig,
    stop: &AtomicBool,
    tx: &Sender<HousekeepingUpdate>,
) {
    let mut seen: BTreeSet<(TopicKind, String)> = BTreeSet::new();
    let service_dir = std::path::PathBuf::from(std::ffi::OsStr::from_bytes(
        iox.global.service_dir().as_bytes(),
    ));
    let mut listed: Option<u64> = None;
    let mut listed_at = Instant::now();
    let (mut incomplete, mut incomplete_of) = (0u32, None::<u64>);
    let now = Instant::now();
    let mut next_discover = now;
    let mut next_cleanup = config.cleanup_every.map(|p| now + p);
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if !config.discover.is_empty() && now >= next_discover {
            // Listing parses every service's static file (see the module doc); a directory read tells whether any service came or went since the last
            // complete listing. A listing is complete when it read as many services as the
            // folder holds: a service still being created (its file locked) is skipped by the
            // listing and makes the next round list again.
            let fingerprint = dir_fingerprint(&service_dir);
            let changed = fingerprint.is_none()
                || fingerprint.map(|f| f.0) != listed
                || now.duration_since(listed_at) >= RELIST_EVERY;
            let result = if changed {
                list_topics_counted(iox, swarm, &config.discover).map(|(found, services)| {
                    if let Some((hash, files)) = fingerprint {
                        // A file that stays unreadable (a dead creator's) must not make every
                        // round list again: three incomplete listings of one folder are enough.
                        incomplete = if services >= files || Some(hash) != incomplete_of {
                            0
                        } else {
                            incomplete + 1
                        };
                        incomplete_of = Some(hash);
                        if services >= files || incomplete >= 3 {
                            listed = Some(hash);
                            listed_at = now;
                        }
                    }
                    found
                })
            } else {
                Ok(Vec::new())
            };
            match result {
                Ok(found) => {
                    for topic in found {
                        if !seen.contains(&topic) {
                            seen.insert(topic.clone());
                            let (kind, vehicle) = topic;
                            if tx
                                .send(HousekeepingUpdate::Discovered { kind, vehicle })
                                .is_err()
                            {
                                return;
                            }
                        }
                    }
                }
                Err(e) => {
                    if tx.send(HousekeepingUpdate::DiscoverFailed(e)).is_err() {
                        return;
                    }
                }
            }
            next_discover = Instant::now() + config.discover_every;
        }
        if let Some(at) = next_cleanup
            && now >= at
        {
            let report = cleanup_dead_nodes(iox);
            if report != CleanupReport::default()
                && tx.send(HousekeepingUpdate::Cleaned(report)).is_err()
            {
                return;
            }
            next_cleanup = config.cleanup_every.map(|p| Instant::now() + p);
        }
        let wake = match (config.discover.is_empty(), next_cleanup) {
            (false, Some(c)) => next_discover.min(c),
            (false, None) => next_discover,
            (true, Some(c)) => c,
            (true, None) => return,
        };
        std::thread::park_timeout(wake.saturating_duration_since(Instant::now()));
    }
}

/// An order-independent hash of the names in `dir` and how many there are (`None` when it
/// cannot be read).
fn dir_fingerprint(dir: &std::path::Path) -> Option<(u64, usize)> {
    use std::hash::{Hash, Hasher};
    let mut fingerprint = 0u64;
    let mut files = 0usize;
    for entry in std::fs::read_dir(dir).ok()? {
        let entry = entry.ok()?;
        let mut h = std::collections::hash_map::DefaultHasher::new();
        entry.file_name().hash(&mut h);
        fingerprint = fingerprint.wrapping_add(h.finish());
        files += 1;
    }
    Some((fingerprint, files))
}

/// What [`Bus::cleanup_dead_nodes`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub cleaned: u64,
    /// Dead nodes that could not be cleaned up (permissions, or another process is on it).
    pub failed: u64,
    /// Segments a killed process left half made (size zero), removed first
    /// ([`remove_half_made_segments`](crate::remove_half_made_segments)).
    pub half_made_removed: u64,
}

/// Removes the stale resources of every dead node in the namespace of `iox`.
pub(crate) fn cleanup_dead_nodes(iox: &Config) -> CleanupReport {
    let mut report = CleanupReport {
        half_made_removed: crate::namespace::remove_half_made_segments(iox.global.prefix.as_str())
            as u64,
        ..CleanupReport::default()
    };
    // A half-made segment too young for the sweep above would hold a dead node's clean-up for
    // as long as it exists: this removes it once it is old enough.
    let _sweeper = crate::namespace::HalfMadeSweeper::start(iox.global.prefix.as_str());
    let _ = Node::<ipc::Service>::list(iox, |state| {
        if let NodeState::Dead(dead) = state {
            match dead.try_remove_stale_resources() {
                Ok(_) => report.cleaned += 1,
                Err(_) => report.failed += 1,
            }
        }
        CallbackProgression::Continue
    });
    report
}
