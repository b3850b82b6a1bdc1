//! [`Claim`]: one live owner per name of a swarm. A swarm has one launcher and one mocap
//! emulator, a vehicle one brain and one plant, a recorder's observer name one recorder
//! ([`Role`]). Each takes its claim when it starts, before it opens anything on the bus; a
//! second claimant is refused with the holder's pid ([`ClaimError::Held`]).
//!
//! A claim is a file `<root>/claims/<role>` (the swarm's root folder, see
//! [`namespace_root_in`]) holding an exclusive `flock(2)`. The kernel releases the lock with the
//! process, so a holder killed with SIGKILL frees its name by itself and a restart right after
//! the kill claims it again. The holder writes into the file its pid and, once it has opened its
//! bus node, the node's iceoryx2 id ([`Claim::record_node`]): a refused claimant reads the pid to
//! say who holds the name, and a subscriber with an owner
//! ([`Bus::subscriber_owned_by`](crate::Bus::subscriber_owned_by)) accepts samples only from the
//! publishers of the node the owner's claim names. A holder that stops cleanly removes its file.
//!
//! Races with a cleaner (`echelon clean`, [`remove_namespace_in`](crate::remove_namespace_in)):
//! a claimant holds a shared lock on the swarm's root folder while it takes its claim and the
//! cleaner an exclusive one while it checks that no claim is held and removes the folder, so
//! a claim is never taken in a folder that is being removed; and a claimant that locked a file
//! whose path no longer names it (a holder removed it as it stopped, or a cleaner removed the
//! folder) tries again, so two processes never hold one name.
//!
//! ```
//! use echelon_bus::{Claim, ClaimError, Role, claim_holder_in};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let base = std::env::temp_dir().join("echelon-doc-claim");
//! let swarm = format!("doc-claim-{}", std::process::id());
//! let brain = Role::Brain("f1".into());
//! let first = Claim::take_in(&base, &swarm, brain.clone())?;
//! // A second claimant of the same name is refused, naming the holder.
//! match Claim::take_in(&base, &swarm, brain.clone()) {
//!     Err(ClaimError::Held { pid, .. }) => assert_eq!(pid, Some(std::process::id())),
//!     other => panic!("{other:?}"),
//! }
//! assert_eq!(
//!     claim_holder_in(&base, &swarm, &brain)?.and_then(|h| h.pid),
//!     Some(std::process::id())
//! );
//! drop(first); // the name is free again
//! assert!(claim_holder_in(&base, &swarm, &brain)?.is_none());
//! echelon_bus::remove_namespace_in(&base, &swarm)?;
//! # let _ = std::fs::remove_dir(&base);
//! # Ok(())
//! # }
//! ```

use core::fmt;
use std::fs::{File, OpenOptions, TryLockError};
use std::os::unix::fs::{DirBuilderExt, FileExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::namespace::fnv1a64;
use crate::{Bus, NameError, namespace_root_in, root_base_from_env, validate_name};

/// The folder of the claim files inside a swarm's root folder.
pub const CLAIMS_DIR: &str = "claims";

/// How long a claimant keeps trying while a claim is in transition (a holder writing its pid,
/// a cleaner removing the folder) before it reports what it saw.
const PATIENCE: Duration = Duration::from_secs(2);
/// Pause between two tries.
const RETRY: Duration = Duration::from_millis(5);

/// A name of a swarm that one process at a time may hold.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    /// The swarm's launcher (`echelon run`).
    Launcher,
    /// The swarm's motion-capture emulator (in lockstep its clock): the publisher of every
    /// pose and of the clock.
    Mocap,
    /// A vehicle's brain (`leader-proc` or `follower-proc`): the publisher of its commands.
    Brain(String),
    /// A vehicle's plant (`plant-proc`): the publisher of its truth.
    Plant(String),
    /// The recorder that acknowledges the clock under this observer name (`--observer-name`).
    Recorder(String),
    /// The swarm's bridge to other hosts on this host (`echelon-bridge`). It also holds, for
    /// the processes of other hosts whose topics it brings here, their names (mocap, brains,
    /// plants): a second one started here is refused, naming the bridge.
    Bridge,
}

impl Role {
    /// The name of its claim file: `launcher`, `mocap`, `brain.<vehicle>`, `plant.<vehicle>`,
    /// `recorder.<name>`, `bridge` (a name never holds a '.').
    pub fn file_name(&self) -> String {
        match self {
            Self::Launcher => "launcher".into(),
            Self::Mocap => "mocap".into(),
            Self::Brain(v) => format!("brain.{v}"),
            Self::Plant(v) => format!("plant.{v}"),
            Self::Recorder(n) => format!("recorder.{n}"),
            Self::Bridge => "bridge".into(),
        }
    }

    /// The role of a claim file's name (`None` for any other file).
    pub fn from_file_name(name: &str) -> Option<Role> {
        match name.split_once('.') {
            None if name == "launcher" => Some(Self::Launcher),
            None if name == "mocap" => Some(Self::Mocap),
            None if name == "bridge" => Some(Self::Bridge),
            Some(("brain", v)) => Some(Self::Brain(v.into())),
            Some(("plant", v)) => Some(Self::Plant(v.into())),
            Some(("recorder", n)) => Some(Self::Recorder(n.into())),
            _ => None,
        }
        .filter(|r| r.check().is_ok())
    }

    /// Checks the vehicle or observer name it holds.
    pub fn check(&self) -> Result<(), NameError> {
        match self {
            Self::Launcher | Self::Mocap | Self::Bridge => Ok(()),
            Self::Brain(n) | Self::Plant(n) | Self::Recorder(n) => validate_name(n),
        }
    }

    /// The flag a refused claimant can change besides `--swarm`.
    fn other_flag(&self) -> &'static str {
        match self {
            Self::Launcher | Self::Mocap | Self::Bridge => "",
            Self::Brain(_) | Self::Plant(_) => " (or --vehicle)",
            Self::Recorder(_) => " (or --observer-name)",
        }
    }
}

/// What the role is, for a sentence: "the launcher (echelon run)", "the mocap emulator",
/// "vehicle f1's brain", "vehicle f1's plant", "recorder \"rec\"".
impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Launcher => f.write_str("the launcher (echelon run)"),
            Self::Mocap => f.write_str("the mocap emulator"),
            Self::Brain(v) => write!(f, "vehicle {v}'s brain"),
            Self::Plant(v) => write!(f, "vehicle {v}'s plant"),
            Self::Recorder(n) => write!(f, "recorder {n:?}"),
            Self::Bridge => f.write_str("the bridge (echelon-bridge)"),
        }
    }
}

/// Why a claim could not be taken or read.
#[derive(Debug)]
pub enum ClaimError {
    /// The swarm name or the role's name is invalid.
    InvalidName(NameError),
    /// Another live process holds the name.
    Held {
        /// The swarm.
        swarm: String,
        /// The name.
        role: Role,
        /// The holder's pid, from its claim file (`None`: the file named none within 2 s).
        pid: Option<u32>,
    },
    /// The swarm's root folder stayed locked by a cleaner for 2 s.
    Busy {
        /// The swarm's root folder.
        root: PathBuf,
    },
    /// A claim file or folder could not be made, locked, read or written.
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
}

impl ClaimError {
    /// Whether another process holds the name (a refusal, not a failure).
    pub fn is_held(&self) -> bool {
        matches!(self, Self::Held { .. })
    }
}

impl fmt::Display for ClaimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidName(e) => write!(f, "invalid name: {e}"),
            Self::Held {
                swarm,
                role,
                pid: Some(pid),
            } => write!(
                f,
                "swarm {swarm:?}: {role} is already running as pid {pid}; stop it with kill {pid} \
                 or pick another --swarm{}",
                role.other_flag()
            ),
            Self::Held {
                swarm,
                role,
                pid: None,
            } => write!(
                f,
                "swarm {swarm:?}: {role} is already running (its claim file names no pid); \
                 stop it or pick another --swarm{}",
                role.other_flag()
            ),
            Self::Busy { root } => write!(
                f,
                "{} stayed locked by a cleaner (echelon clean) for {PATIENCE:?}",
                root.display()
            ),
            Self::Io { path, source } => write!(f, "claim {}: {source}", path.display()),
        }
    }
}

impl std::error::Error for ClaimError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::InvalidName(e) => Some(e),
            Self::Io { source, .. } => Some(source),
            Self::Held { .. } | Self::Busy { .. } => None,
        }
    }
}

/// What a claim file says of its holder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Holder {
    /// The holder's pid (`None` when its file named none: being written).
    pub pid: Option<u32>,
    /// The iceoryx2 id of the holder's bus node, once it opened it ([`Claim::record_node`]).
    pub node: Option<u128>,
}

impl Holder {
    /// The file's text: `pid=<pid>`, `node=<hex>` when known, and `check=<hex>`, the FNV-1a
    /// hash of the lines before it (a reader that caught a write half done sees a mismatch).
    fn to_text(self) -> String {
        let mut text = String::new();
        if let Some(pid) = self.pid {
            text += &format!("pid={pid}\n");
        }
        if let Some(node) = self.node {
            text += &format!("node={node:032x}\n");
        }
        let check = fnv1a64(text.as_bytes());
        text + &format!("check={check:016x}\n")
    }

    /// Parses a file's text; `None` unless it is complete and its check matches.
    fn parse(text: &str) -> Option<Holder> {
        let (body, check) = text.trim_end_matches('\n').rsplit_once("check=")?;
        if u64::from_str_radix(check, 16).ok()? != fnv1a64(body.as_bytes()) {
            return None;
        }
        let mut holder = Holder::default();
        for line in body.lines() {
            match line.split_once('=')? {
                ("pid", v) => holder.pid = Some(v.parse().ok()?),
                ("node", v) => holder.node = Some(u128::from_str_radix(v, 16).ok()?),
                _ => {} // a later version's field
            }
        }
        Some(holder)
    }
}

/// The claim file of `role` in the swarm's root folder `root`.
pub(crate) fn claim_path(root: &Path, role: &Role) -> PathBuf {
    root.join(CLAIMS_DIR).join(role.file_name())
}

/// What reading a claim file found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ClaimRead {
    /// No such file: nobody claimed the name (or its holder stopped cleanly).
    Absent,
    /// The file's complete content.
    Holder(Holder),
    /// Unreadable or incomplete (being written): try again later.
    Unknown,
}

/// Reads the claim file at `path` (not whether it is held).
pub(crate) fn read_claim(path: &Path) -> ClaimRead {
    match std::fs::read_to_string(path) {
        Ok(text) => Holder::parse(&text).map_or(ClaimRead::Unknown, ClaimRead::Holder),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => ClaimRead::Absent,
        Err(_) => ClaimRead::Unknown,
    }
}

fn read_open(file: &File) -> Option<Holder> {
    let mut buf = [0u8; 512];
    let n = file.read_at(&mut buf, 0).ok()?;
    Holder::parse(std::str::from_utf8(&buf[..n]).ok()?)
}

/// Whether `file` is what `path` names now (same device and inode).
fn names(path: &Path, file: &File) -> bool {
    match (std::fs::metadata(path), file.metadata()) {
        (Ok(p), Ok(f)) => p.dev() == f.dev() && p.ino() == f.ino(),
        _ => false,
    }
}

/// Whether a process with this pid exists (ours or another user's).
fn alive(pid: u32) -> bool {
    let Ok(pid) = i32::try_from(pid) else {
        return false;
    };
    // SAFETY: kill(2) with signal 0 sends nothing; it only checks that the process exists.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Makes the folder `dir` and every missing folder above it with mode 0750, as iceoryx2 makes
/// its own (whatever the umask). `NotFound` when a cleaner removed a folder meanwhile.
fn make_dirs(dir: &Path) -> std::io::Result<()> {
    let mut missing: Vec<&Path> = Vec::new();
    for d in dir.ancestors() {
        if d.as_os_str().is_empty() || d.is_dir() {
            break;
        }
        missing.push(d);
    }
    for d in missing.into_iter().rev() {
        match std::fs::DirBuilder::new().mode(0o750).create(d) {
            Ok(()) => std::fs::set_permissions(d, std::fs::Permissions::from_mode(0o750))?,
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// A lock on a swarm's root folder: shared while a claim is taken, exclusive while a cleaner
/// checks the claims and removes the folder (see the module doc). Released when dropped.
pub(crate) struct RootLock {
    _dir: File,
}

impl RootLock {
    /// Locks the folder `root` if it exists: `Ok(None)` when it does not (or was replaced while
    /// locking) or stays locked the other way for [`PATIENCE`].
    pub(crate) fn lock(root: &Path, exclusive: bool) -> Result<Option<RootLock>, ClaimError> {
        let deadline = Instant::now() + PATIENCE;
        loop {
            let dir = match File::open(root) {
                Ok(d) => d,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
                Err(source) => {
                    return Err(ClaimError::Io {
                        path: root.to_path_buf(),
                        source,
                    });
                }
            };
            let locked = if exclusive {
                dir.try_lock()
            } else {
                dir.try_lock_shared()
            };
            match locked {
                Ok(()) if names(root, &dir) => return Ok(Some(RootLock { _dir: dir })),
                Ok(()) => continue, // removed (and perhaps made again) meanwhile
                Err(TryLockError::WouldBlock) if Instant::now() < deadline => {
                    std::thread::sleep(RETRY)
                }
                Err(TryLockError::WouldBlock) => {
                    return Err(ClaimError::Busy {
                        root: root.to_path_buf(),
                    });
                }
                Err(TryLockError::Error(source)) => {
                    return Err(ClaimError::Io {
                        path: root.to_path_buf(),
                        source,
                    });
                }
            }
        }
    }
}

/// One held name of a swarm (see the module doc). Dropping it releases the name and removes its
/// file.
#[derive(Debug)]
pub struct Claim {
    file: File,
    path: PathBuf,
    swarm: String,
    role: Role,
    holder: Holder,
}

impl Claim {
    /// Takes `role` in `swarm` under [`root_base_from_env`]: see [`Claim::take_in`].
    pub fn take(swarm: &str, role: Role) -> Result<Claim, ClaimError> {
        Self::take_in(&root_base_from_env(), swarm, role)
    }

    /// Takes `role` in the swarm whose root folder is `<base>/<swarm>/`, and writes this
    /// process's pid into its file. Refused with [`ClaimError::Held`] (and the holder's pid)
    /// while another live process holds it; never blocks for long (a claim in transition is
    /// retried for at most 2 s).
    pub fn take_in(base: &Path, swarm: &str, role: Role) -> Result<Claim, ClaimError> {
        role.check().map_err(ClaimError::InvalidName)?;
        let root = namespace_root_in(base, swarm).map_err(ClaimError::InvalidName)?;
        let path = claim_path(&root, &role);
        let io = |source| ClaimError::Io {
            path: path.clone(),
            source,
        };
        let deadline = Instant::now() + PATIENCE;
        let mut seen = None;
        loop {
            // Only a folder or file that keeps vanishing (a cleaner in a loop) gets here.
            if Instant::now() >= deadline + PATIENCE {
                return Err(ClaimError::Busy { root });
            }
            if let Some(parent) = path.parent() {
                match make_dirs(parent) {
                    Ok(()) => {}
                    // A cleaner removed the folder as it was being made: again.
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                    Err(source) => {
                        return Err(ClaimError::Io {
                            path: parent.to_path_buf(),
                            source,
                        });
                    }
                }
            }
            let Some(root_lock) = RootLock::lock(&root, false)? else {
                continue; // removed by a cleaner since it was made: make it again
            };
            let file = match OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .mode(0o600)
                .open(&path)
            {
                Ok(f) => f,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                Err(e) => return Err(io(e)),
            };
            match file.try_lock() {
                Ok(()) if names(&path, &file) => {
                    let mut claim = Claim {
                        file,
                        path: path.clone(),
                        swarm: swarm.to_string(),
                        role,
                        holder: Holder {
                            pid: Some(std::process::id()),
                            node: None,
                        },
                    };
                    claim.write()?;
                    drop(root_lock);
                    return Ok(claim);
                }
                // Locked after its holder removed it: not the name's file any more.
                Ok(()) => continue,
                Err(TryLockError::WouldBlock) => {
                    drop(root_lock);
                    let holder = read_open(&file);
                    if holder.is_some() {
                        seen = holder;
                    }
                    // A live pid in the file that the path still names: refused. Anything else
                    // (no pid yet, a killed predecessor's pid, a removed file) is in transition.
                    let pid = holder.and_then(|h| h.pid);
                    if pid.is_some_and(alive) && names(&path, &file) {
                        return Err(ClaimError::Held {
                            swarm: swarm.to_string(),
                            role,
                            pid,
                        });
                    }
                    if Instant::now() >= deadline {
                        return Err(ClaimError::Held {
                            swarm: swarm.to_string(),
                            role,
                            pid: seen.and_then(|h| h.pid),
                        });
                    }
                    std::thread::sleep(RETRY);
                }
                Err(TryLockError::Error(e)) => return Err(io(e)),
            }
        }
    }

    /// Writes the iceoryx2 id of `bus`'s node into the claim file, so that subscribers with this
    /// owner accept the publishers of this node. Call it after opening the bus and before
    /// creating a publisher.
    pub fn record_node(&mut self, bus: &Bus) -> Result<(), ClaimError> {
        self.holder.node = Some(bus.node_id());
        self.write()
    }

    fn write(&mut self) -> Result<(), ClaimError> {
        let text = self.holder.to_text();
        let result = self
            .file
            .write_all_at(text.as_bytes(), 0)
            .and_then(|()| self.file.set_len(text.len() as u64));
        result.map_err(|source| ClaimError::Io {
            path: self.path.clone(),
            source,
        })
    }

    /// The name held.
    pub fn role(&self) -> &Role {
        &self.role
    }

    /// The swarm.
    pub fn swarm(&self) -> &str {
        &self.swarm
    }

    /// The claim file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for Claim {
    fn drop(&mut self) {
        // Still the name's file (a cleaner never removes a held claim): remove it, then the lock
        // goes with the file. A claimant that opened it meanwhile sees it removed and retries.
        if names(&self.path, &self.file) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Who holds `role` in `swarm` under [`root_base_from_env`]: see [`claim_holder_in`].
pub fn claim_holder(swarm: &str, role: &Role) -> Result<Option<Holder>, ClaimError> {
    claim_holder_in(&root_base_from_env(), swarm, role)
}

/// Who holds `role` in the swarm rooted at `<base>/<swarm>/`: `None` when nobody does; the
/// holder's file otherwise (its pid `None` if the file names none within 2 s).
pub fn claim_holder_in(
    base: &Path,
    swarm: &str,
    role: &Role,
) -> Result<Option<Holder>, ClaimError> {
    role.check().map_err(ClaimError::InvalidName)?;
    let root = namespace_root_in(base, swarm).map_err(ClaimError::InvalidName)?;
    held_at(&claim_path(&root, role))
}

/// Whether the claim file at `path` is held, and what it says.
pub(crate) fn held_at(path: &Path) -> Result<Option<Holder>, ClaimError> {
    let file = match File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(ClaimError::Io {
                path: path.to_path_buf(),
                source,
            });
        }
    };
    match file.try_lock_shared() {
        Ok(()) => return Ok(None),
        Err(TryLockError::WouldBlock) => {}
        Err(TryLockError::Error(source)) => {
            return Err(ClaimError::Io {
                path: path.to_path_buf(),
                source,
            });
        }
    }
    let deadline = Instant::now() + PATIENCE;
    loop {
        let holder = read_open(&file);
        if holder.is_some_and(|h| h.pid.is_some_and(alive)) || Instant::now() >= deadline {
            return Ok(Some(holder.unwrap_or_default()));
        }
        std::thread::sleep(RETRY);
    }
}

/// The held claims in the swarm's root folder `root`, with what their files say (for a cleaner,
/// which holds the folder's exclusive lock).
pub(crate) fn held_claims(root: &Path) -> Result<Vec<(Role, Holder)>, ClaimError> {
    let dir = root.join(CLAIMS_DIR);
    let entries = match std::fs::read_dir(&dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => return Err(ClaimError::Io { path: dir, source }),
    };
    let mut held = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(role) = name.to_str().and_then(Role::from_file_name) else {
            continue;
        };
        if let Some(holder) = held_at(&entry.path())? {
            held.push((role, holder));
        }
    }
    held.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(held)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> PathBuf {
        std::env::temp_dir().join("echelon-bus-unit-claim")
    }

    fn swarm(tag: &str) -> String {
        format!("{tag}{}", std::process::id())
    }

    #[test]
    fn roles_round_trip_through_their_file_names_and_read_as_words() {
        let roles = [
            Role::Launcher,
            Role::Mocap,
            Role::Brain("f1".into()),
            Role::Plant("l2-0".into()),
            Role::Recorder("rec_1".into()),
        ];
        for r in &roles {
            assert_eq!(Role::from_file_name(&r.file_name()).as_ref(), Some(r));
        }
        assert_eq!(Role::from_file_name("brain.a.b"), None);
        assert_eq!(Role::from_file_name("other"), None);
        assert_eq!(Role::Brain("f1".into()).to_string(), "vehicle f1's brain");
        assert!(Role::Brain("a b".into()).check().is_err());
        let e = ClaimError::Held {
            swarm: "dup".into(),
            role: Role::Brain("f1".into()),
            pid: Some(1234),
        };
        assert_eq!(
            e.to_string(),
            "swarm \"dup\": vehicle f1's brain is already running as pid 1234; stop it with \
             kill 1234 or pick another --swarm (or --vehicle)"
        );
        assert!(e.is_held());
    }

    #[test]
    fn a_holders_text_round_trips_and_a_half_written_one_is_refused() {
        let h = Holder {
            pid: Some(42),
            node: Some(0xdead_beef_0000_0000_0000_0000_0000_0001),
        };
        let text = h.to_text();
        assert_eq!(Holder::parse(&text), Some(h));
        assert_eq!(
            Holder::parse(&Holder::default().to_text()),
            Some(Holder::default())
        );
        // Cut anywhere, or a field changed: refused.
        for n in 0..text.len() - 1 {
            assert_eq!(
                Holder::parse(&text[..n]),
                None,
                "cut at {n}: {:?}",
                &text[..n]
            );
        }
        assert_eq!(Holder::parse(&text.replace("pid=42", "pid=43")), None);
        assert_eq!(Holder::parse(""), None);
    }

    #[test]
    fn a_second_claimant_is_refused_with_the_holders_pid_and_the_name_is_free_after_a_drop() {
        let (base, swarm) = (base(), swarm("second"));
        let role = Role::Plant("f1".into());
        let first = Claim::take_in(&base, &swarm, role.clone()).expect("first claim");
        assert_eq!(
            read_claim(first.path()),
            ClaimRead::Holder(Holder {
                pid: Some(std::process::id()),
                node: None
            })
        );
        let e = Claim::take_in(&base, &swarm, role.clone()).expect_err("refused");
        assert!(
            matches!(&e, ClaimError::Held { pid: Some(p), .. } if *p == std::process::id()),
            "{e:?}"
        );
        // Another name of the same swarm is free.
        let other = Claim::take_in(&base, &swarm, Role::Brain("f1".into())).expect("brain");
        let root = namespace_root_in(&base, &swarm).expect("root");
        let held: Vec<Role> = held_claims(&root)
            .expect("held")
            .into_iter()
            .map(|(r, _)| r)
            .collect();
        assert_eq!(held, vec![Role::Brain("f1".into()), role.clone()]);
        let path = first.path().to_path_buf();
        drop(first);
        assert!(!path.exists(), "a dropped claim leaves its file");
        assert_eq!(claim_holder_in(&base, &swarm, &role).expect("probe"), None);
        let again = Claim::take_in(&base, &swarm, role.clone()).expect("claimed again");
        drop((again, other));
        crate::remove_namespace_in(&base, &swarm).expect("removed");
        let _ = std::fs::remove_dir(&base); // when no other test uses it
    }

    /// A holder that died without removing its file (SIGKILL): its file is left, unlocked, with
    /// its pid; the next claimant takes it over at once.
    #[test]
    fn a_file_left_by_a_killed_holder_is_taken_over() {
        let (base, swarm) = (base(), swarm("killed"));
        let role = Role::Mocap;
        let path = claim_path(&namespace_root_in(&base, &swarm).expect("root"), &role);
        make_dirs(path.parent().expect("folder")).expect("folders");
        let stale = Holder {
            pid: Some(u32::MAX - 1),
            node: Some(7),
        };
        std::fs::write(&path, stale.to_text()).expect("stale file");
        assert_eq!(claim_holder_in(&base, &swarm, &role).expect("probe"), None);
        let t0 = Instant::now();
        let claim = Claim::take_in(&base, &swarm, role.clone()).expect("taken over");
        assert!(t0.elapsed() < PATIENCE, "took {:?}", t0.elapsed());
        assert_eq!(
            read_claim(&path),
            ClaimRead::Holder(Holder {
                pid: Some(std::process::id()),
                node: None
            })
        );
        drop(claim);
        crate::remove_namespace_in(&base, &swarm).expect("removed");
        let _ = std::fs::remove_dir(&base);
    }

    /// Claimants and a cleaner racing on one name from several threads (each `Claim::take_in`
    /// opens its own file, so the locks conflict as between processes): never two holders at
    /// once, and the cleaner never removes a held claim.
    #[test]
    fn racing_claimants_and_a_cleaner_never_make_two_holders() {
        use std::sync::Arc;
        use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
        let (base, swarm) = (base(), swarm("race"));
        let holders = Arc::new(AtomicUsize::new(0));
        let claimed = Arc::new(AtomicUsize::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        for _ in 0..3 {
            let (base, swarm) = (base.clone(), swarm.clone());
            let (holders, claimed) = (Arc::clone(&holders), Arc::clone(&claimed));
            threads.push(std::thread::spawn(move || {
                for _ in 0..200 {
                    match Claim::take_in(&base, &swarm, Role::Brain("v".into())) {
                        Ok(c) => {
                            let n = holders.fetch_add(1, Ordering::SeqCst);
                            assert_eq!(n, 0, "two holders of one name");
                            assert!(c.path().exists(), "a held claim's file was removed");
                            std::thread::yield_now();
                            holders.fetch_sub(1, Ordering::SeqCst);
                            claimed.fetch_add(1, Ordering::SeqCst);
                        }
                        Err(ClaimError::Held { .. }) => {}
                        Err(e) => panic!("{e}"),
                    }
                }
            }));
        }
        let cleaner = {
            let (base, swarm, stop) = (base.clone(), swarm.clone(), Arc::clone(&stop));
            std::thread::spawn(move || {
                let mut removed = 0;
                while !stop.load(Ordering::SeqCst) {
                    if crate::remove_namespace_in(&base, &swarm).is_ok_and(|r| r.root_removed) {
                        removed += 1;
                    }
                    // A user's `echelon clean` is one pass; a cleaner that retakes the lock the
                    // instant it lets go starves a claimant on a loaded machine, which would
                    // test the scheduler, not the claim.
                    std::thread::sleep(std::time::Duration::from_millis(2));
                }
                removed
            })
        };
        for t in threads {
            t.join().expect("claimant");
        }
        stop.store(true, Ordering::SeqCst);
        let removed = cleaner.join().expect("cleaner");
        eprintln!(
            "{} claims taken, folder removed {removed} times",
            claimed.load(Ordering::SeqCst)
        );
        assert!(
            claimed.load(Ordering::SeqCst) > 0,
            "no claim was ever taken"
        );
        crate::remove_namespace_in(&base, &swarm).expect("removed");
        let _ = std::fs::remove_dir(&base);
    }
}
