//! A swarm's namespace: its iceoryx2 `global.prefix`, its root folder and the iceoryx2
//! [`Config`] built from both, and the names of its files in the flat `/dev/shm`.
//!
//! Two swarms never share a prefix or a root folder, so they never see each other's services.
//!
//! ```
//! use echelon_bus::{namespace_prefix, namespace_root_in};
//!
//! # fn main() -> Result<(), echelon_bus::NameError> {
//! assert_eq!(namespace_prefix("lab")?, "e.lab.");
//! assert_eq!(
//!     namespace_root_in(std::path::Path::new("/tmp/echelon"), "lab")?,
//!     std::path::PathBuf::from("/tmp/echelon/lab")
//! );
//! # Ok(())
//! # }
//! ```

use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, SemanticString};

use crate::node::BusOpenError;
use crate::{NameError, validate_name};

/// Environment variable naming the folder under which every swarm's root folder is made.
pub const ROOT_ENV: &str = "ECHELON_IOX_ROOT";
/// Environment variable naming the host a process runs on, for one machine that plays several
/// hosts of a swarm (network namespaces in the bridge's tests): when set, it is part of the
/// iceoryx2 prefix ([`namespace_prefix_on`]), so two "hosts" on one machine never share a file in
/// the flat `/dev/shm` even with one swarm name. Real hosts have a `/dev/shm` each and need not
/// set it.
pub const HOST_ENV: &str = "ECHELON_HOST";
/// Folder under which every swarm's root folder is made when [`ROOT_ENV`] is not set.
///
/// Short on purpose: see [`MAX_ROOT_DIR_LEN`].
pub const DEFAULT_ROOT_BASE: &str = "/tmp/echelon";
/// Longest root folder path (with its trailing '/'), bytes: iceoryx2 puts each listener's
/// Unix socket at `<root>/<prefix><port id, up to 39 digits>.ev`, and `sun_path` holds 107
/// bytes plus its NUL. With the default base, every valid swarm name fits.
pub const MAX_ROOT_DIR_LEN: usize = 107 - 15 - 39 - EVENT_SUFFIX.len();
/// Suffix of the listeners' Unix sockets (iceoryx2's default `.event`, shortened).
pub(crate) const EVENT_SUFFIX: &str = ".ev";
/// Where POSIX shared memory lives on Linux (flat: only the prefix separates swarms there).
pub const SHM_DIR: &str = "/dev/shm";

/// Swarm names up to this length appear verbatim in the iceoryx2 prefix; longer ones hashed.
pub const READABLE_PREFIX_MAX: usize = 12;

/// FNV-1a, 64 bit: stable across builds and processes.
pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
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
///
/// With [`HOST_ENV`] set (and not empty) the prefix is [`namespace_prefix_on`] that host.
pub fn namespace_prefix(swarm: &str) -> Result<String, NameError> {
    namespace_prefix_on(host_from_env().as_deref(), swarm)
}

/// The host named by [`HOST_ENV`], if set and not empty.
pub fn host_from_env() -> Option<String> {
    std::env::var(HOST_ENV).ok().filter(|h| !h.is_empty())
}

/// The iceoryx2 prefix of a swarm on host `host`: without a host, as [`namespace_prefix`] says;
/// with one, always the hashed form `e<h>.` with `h` the hash of `<host>/<swarm>` (a host name
/// is a valid name too, so it holds no '/' and the pair is unambiguous). Prefix-free among
/// themselves and against the host-less forms as before.
///
/// ```
/// use echelon_bus::namespace_prefix_on;
///
/// # fn main() -> Result<(), echelon_bus::NameError> {
/// assert_eq!(namespace_prefix_on(None, "lab")?, "e.lab.");
/// let a = namespace_prefix_on(Some("a"), "lab")?;
/// let b = namespace_prefix_on(Some("b"), "lab")?;
/// assert!(a != b && a.starts_with('e') && a.len() <= 15);
/// # Ok(())
/// # }
/// ```
pub fn namespace_prefix_on(host: Option<&str>, swarm: &str) -> Result<String, NameError> {
    validate_name(swarm)?;
    if let Some(host) = host {
        validate_name(host)?;
        let key = format!("{host}/{swarm}");
        return Ok(format!("e{}.", base36(fnv1a64(key.as_bytes()))));
    }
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
/// The iceoryx2 config of a swarm's namespace rooted at `<base>/<swarm>/`.
/// on host `host` ([`namespace_prefix_on`]; `None`: no host).
pub(crate) fn swarm_config_on(
    base: &Path,
    host: Option<&str>,
    swarm: &str,
) -> Result<(Config, PathBuf, String), BusOpenError> {
    let prefix = namespace_prefix_on(host, swarm).map_err(BusOpenError::InvalidSwarmName)?;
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

/// How old a shared-memory file of size zero must be before [`remove_half_made_segments`] takes it
/// for the leftover of a killed creator: iceoryx2 sizes a segment (ftruncate) right after creating
/// it (shm_open), microseconds apart.
pub const HALF_MADE_MIN_AGE: std::time::Duration = std::time::Duration::from_secs(2);

/// Removes the shared-memory files of `prefix` in `/dev/shm` that have size zero and were last
/// changed at least [`HALF_MADE_MIN_AGE`] ago: segments whose creator was killed between creating
/// and sizing them. iceoryx2 0.10 retries opening such a file without a deadline (as root, who
/// may open it despite its write-only mode), so the clean-up of a dead node that opens its
/// connections, which node creation runs, hung on one for good. Returns how many it removed.
pub fn remove_half_made_segments(prefix: &str) -> usize {
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return 0;
    };
    let now = std::time::SystemTime::now();
    let mut removed = 0;
    for entry in entries.flatten() {
        let Some(name) = entry.file_name().to_str().map(str::to_string) else {
            continue;
        };
        if !name.starts_with(prefix) {
            continue;
        }
        let Ok(meta) = entry.metadata() else {
            continue;
        };
        let old_enough = meta
            .modified()
            .ok()
            .and_then(|m| now.duration_since(m).ok())
            .is_some_and(|age| age >= HALF_MADE_MIN_AGE);
        if meta.is_file()
            && meta.len() == 0
            && old_enough
            && std::fs::remove_file(entry.path()).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

/// The lock on one swarm's sweeps of its half-made segments: an abstract Unix socket named
/// after the swarm's prefix, bound by the process that sweeps. Only one socket can hold a name;
/// the kernel frees it when the socket closes, also when its process is killed; and it leaves
/// no file behind (a clean stop leaves the root folder empty).
pub(crate) struct SweepLock {
    _socket: std::os::unix::net::UnixDatagram,
}

impl SweepLock {
    /// The lock of `prefix` if no other process holds it (`Ok(None)` when one does).
    pub(crate) fn try_take(prefix: &str) -> std::io::Result<Option<SweepLock>> {
        use std::os::linux::net::SocketAddrExt;
        let name = format!("echelon-half-made-sweep/{prefix}");
        let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes())?;
        match std::os::unix::net::UnixDatagram::bind_addr(&addr) {
            Ok(socket) => Ok(Some(SweepLock { _socket: socket })),
            Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => Ok(None),
            Err(e) => Err(e),
        }
    }
}

/// Sweeps the half-made segments of `prefix` ([`sweep_half_made_segments`]) unless another
/// process of the swarm holds its [`SweepLock`] (it is sweeping them, or swept them less than
/// 250 ms ago: [`HalfMadeSweeper`] keeps the lock until its next sweep); returns how many it
/// removed. A sweep stats every file of the swarm in /dev/shm, thousands at 256 vehicles, and
/// every process that opens a service sweeps every 250 ms for as long as the call lasts: without
/// the lock, a 256-vehicle start-up (289 processes) swept /dev/shm hundreds of times a second,
/// which slowed the calls, which kept more processes sweeping. Where the lock cannot be made
/// at all, it sweeps.
pub(crate) fn gated_sweep(prefix: &str) -> usize {
    sweep_under_lock(prefix).0
}

/// [`gated_sweep`], returning the lock it swept under (`None` when it did not sweep, or swept
/// without one) for a caller that keeps it until its next sweep.
fn sweep_under_lock(prefix: &str) -> (usize, Option<SweepLock>) {
    match SweepLock::try_take(prefix) {
        Ok(Some(lock)) => (sweep_half_made_segments(prefix), Some(lock)),
        Ok(None) => (0, None),
        Err(_) => (sweep_half_made_segments(prefix), None),
    }
}

/// [`remove_half_made_segments`], saying on stderr what it removed and where (a log then shows
/// that a killed process left one); returns the count.
pub(crate) fn sweep_half_made_segments(prefix: &str) -> usize {
    let removed = remove_half_made_segments(prefix);
    if removed > 0 {
        eprintln!(
            "echelon-bus: removed {removed} half-made shared-memory segment(s) {SHM_DIR}/{prefix}* \
             (left by a killed process)"
        );
    }
    removed
}

/// Sweeps the half-made segments of a prefix ([`remove_half_made_segments`]) every 250 ms on a
/// thread of its own while it lives, unless another process of the swarm holds their
/// [`SweepLock`] ([`gated_sweep`]): put around every iceoryx2 call that may clean up dead
/// nodes (node creation, service opening, [`Bus::cleanup_dead_nodes`](crate::Bus)). Such a call
/// retries a half-made segment for as long as it exists, also one too young to be swept when
/// the call began (a process killed a moment ago, restarted at once): once that segment is old
/// enough, this thread removes it, the retry finds it gone, and the call goes on. Dropping it
/// stops the thread at once.
pub(crate) struct HalfMadeSweeper {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl HalfMadeSweeper {
    /// Sweeps `prefix` every 250 ms until dropped; the first sweep 250 ms from now, so that a
    /// call that is quick (nearly all) costs a thread and no sweep (a sweep stats every file of
    /// the swarm in /dev/shm: thousands at 256 vehicles). Without a thread when one cannot be
    /// started.
    pub(crate) fn start(prefix: &str) -> Self {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = std::sync::Arc::clone(&stop);
        let prefix = prefix.to_string();
        let thread = std::thread::Builder::new()
            .name("half-made-sweep".into())
            .spawn(move || {
                // The swarm's sweep lock, kept from one sweep to the next: no other process
                // sweeps the swarm in between.
                let mut held: Option<SweepLock> = None;
                while !flag.load(std::sync::atomic::Ordering::Relaxed) {
                    std::thread::park_timeout(std::time::Duration::from_millis(250));
                    if flag.load(std::sync::atomic::Ordering::Relaxed) {
                        break;
                    }
                    // Released first: this thread's own socket would hold the name.
                    drop(held.take());
                    held = sweep_under_lock(&prefix).1;
                }
            })
            .ok();
        Self { stop, thread }
    }
}

impl Drop for HalfMadeSweeper {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

/// Names of the files of `swarm`'s prefix in `/dev/shm` (for checks and tests).
pub fn shm_files_of(swarm: &str) -> Result<Vec<String>, NameError> {
    shm_files_on(host_from_env().as_deref(), swarm)
}

/// [`shm_files_of`] the swarm on host `host` ([`namespace_prefix_on`]).
pub fn shm_files_on(host: Option<&str>, swarm: &str) -> Result<Vec<String>, NameError> {
    let prefix = namespace_prefix_on(host, swarm)?;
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
    use crate::{MAX_NAME_LEN, TopicKind, service_name};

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
    fn one_sweep_lock_per_prefix_and_no_sweep_under_anothers() {
        let prefix = format!("e.lock{}.", std::process::id());
        let first = SweepLock::try_take(&prefix).expect("an abstract socket");
        assert!(first.is_some());
        let again = SweepLock::try_take(&prefix).expect("an abstract socket");
        assert!(again.is_none());
        // another swarm's lock is its own
        let other = format!("e.lock{}b.", std::process::id());
        let theirs = SweepLock::try_take(&other).expect("an abstract socket");
        assert!(theirs.is_some());
        // a half-made segment of the swarm, old enough to be swept
        let half_made = std::path::Path::new(SHM_DIR).join(format!("{prefix}half-made"));
        let f = std::fs::File::create(&half_made).expect("a file in /dev/shm");
        f.set_modified(std::time::SystemTime::now() - 2 * HALF_MADE_MIN_AGE)
            .expect("an old modification time");
        drop(f);
        assert_eq!(gated_sweep(&prefix), 0, "swept under another's lock");
        assert!(half_made.exists(), "removed under another's lock");
        drop(first);
        assert_eq!(gated_sweep(&prefix), 1, "not swept once the lock was free");
        assert!(!half_made.exists());
        assert!(
            SweepLock::try_take(&prefix)
                .expect("an abstract socket")
                .is_some()
        );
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
}
