//! Removal of a swarm's namespace (its root folder and its `/dev/shm` files) once every
//! process of the swarm has exited.

use core::fmt;
use std::path::{Path, PathBuf};

use iceoryx2::node::NodeListFailure;
use iceoryx2::prelude::{CallbackProgression, Node, NodeState, ipc};

use crate::claim::{RootLock, held_claims};
use crate::error::Words;
use crate::namespace::swarm_config_on;
use crate::{BusOpenError, ClaimError, Holder, NameError, Role, SHM_DIR, root_base_from_env};

/// Why [`remove_swarm_namespace`] failed.
#[derive(Debug)]
pub enum NamespaceRemoveError {
    /// The swarm name is invalid.
    InvalidSwarmName(NameError),
    /// The swarm's config could not be built.
    Config(BusOpenError),
    /// The swarm's nodes could not be listed.
    ListNodes {
        /// The swarm.
        swarm: String,
        /// What iceoryx2 said.
        source: NodeListFailure,
    },
    /// Some process holds a name of the swarm ([`Claim`](crate::Claim)): nothing was removed.
    ClaimsHeld {
        /// The swarm.
        swarm: String,
        /// The names held, with what their files say of their holders.
        held: Vec<(Role, Holder)>,
    },
    /// The swarm's claims could not be checked.
    Claims(ClaimError),
    /// Some node of the swarm is still alive: nothing was removed.
    NodesAlive {
        /// The swarm.
        swarm: String,
        /// How many nodes are alive.
        alive: usize,
    },
    /// The root folder could not be removed.
    RemoveRoot {
        /// The folder.
        root: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// `/dev/shm` could not be read.
    ReadShm {
        /// What the OS said.
        source: std::io::Error,
    },
    /// A shared-memory file of the swarm could not be removed.
    RemoveShm {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
}

impl fmt::Display for NamespaceRemoveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidSwarmName(e) => write!(f, "invalid swarm name: {e}"),
            Self::Config(e) => write!(f, "{e}"),
            Self::ListNodes { swarm, source } => {
                write!(
                    f,
                    "cannot list the nodes of swarm {swarm:?}: {}",
                    Words(source)
                )
            }
            Self::ClaimsHeld { swarm, held } => {
                write!(f, "swarm {swarm:?} is in use: ")?;
                for (i, (role, holder)) in held.iter().enumerate() {
                    let sep = if i == 0 { "" } else { ", " };
                    match holder.pid {
                        Some(pid) => write!(f, "{sep}{role} runs as pid {pid}")?,
                        None => write!(f, "{sep}{role} runs")?,
                    }
                }
                write!(f, ": not removing its namespace")
            }
            Self::Claims(e) => write!(f, "{e}"),
            Self::NodesAlive { swarm, alive } => write!(
                f,
                "swarm {swarm:?} still has {alive} live node(s): not removing its namespace"
            ),
            Self::RemoveRoot { root, source } => {
                write!(f, "cannot remove {}: {source}", root.display())
            }
            Self::ReadShm { source } => write!(f, "cannot read {SHM_DIR}: {source}"),
            Self::RemoveShm { path, source } => {
                write!(f, "cannot remove {}: {source}", path.display())
            }
        }
    }
}

impl std::error::Error for NamespaceRemoveError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::InvalidSwarmName(e) => Some(e),
            Self::Config(e) => Some(e),
            Self::ListNodes { source, .. } => Some(source),
            Self::Claims(e) => Some(e),
            Self::NodesAlive { .. } | Self::ClaimsHeld { .. } => None,
            Self::RemoveRoot { source, .. } => Some(source),
            Self::ReadShm { source } => Some(source),
            Self::RemoveShm { source, .. } => Some(source),
        }
    }
}

/// What [`remove_swarm_namespace`] removed.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct NamespaceRemoval {
    /// The swarm's root folder (`<base>/<swarm>`), removed or not.
    pub root: PathBuf,
    /// The swarm's iceoryx2 prefix (`e.<swarm>.`, see [`namespace_prefix`](crate::namespace_prefix)): the files of the
    /// swarm in `/dev/shm` start with it.
    pub prefix: String,
    /// The root folder existed and was removed.
    pub root_removed: bool,
    /// Files of the swarm's prefix removed from `/dev/shm`.
    pub shm_files_removed: Vec<PathBuf>,
}

impl NamespaceRemoval {
    /// True when there was nothing to remove.
    pub fn is_empty(&self) -> bool {
        !self.root_removed && self.shm_files_removed.is_empty()
    }
}

/// A sentence for a user: "removed /tmp/echelon/lab/ and 12 shared-memory files
/// (/dev/shm/e.lab.*)", or "nothing to remove (no /tmp/echelon/lab/, no /dev/shm/e.lab.*)".
impl fmt::Display for NamespaceRemoval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let root = self.root.display();
        let shm = format_args!("{SHM_DIR}/{}*", self.prefix);
        let files = self.shm_files_removed.len();
        let plural = if files == 1 { "" } else { "s" };
        match (self.root_removed, files) {
            (false, 0) => write!(f, "nothing to remove (no {root}/, no {shm})"),
            (true, 0) => write!(f, "removed {root}/ (no {shm})"),
            (true, _) => write!(
                f,
                "removed {root}/ and {files} shared-memory file{plural} ({shm})"
            ),
            (false, _) => write!(
                f,
                "removed {files} shared-memory file{plural} ({shm}; no {root}/)"
            ),
        }
    }
}

/// Deletes a swarm's namespace under [`root_base_from_env`]: see [`remove_namespace_in`].
pub fn remove_swarm_namespace(swarm: &str) -> Result<NamespaceRemoval, NamespaceRemoveError> {
    remove_namespace_in(&root_base_from_env(), swarm)
}

/// Deletes the namespace of `swarm` rooted under `base`, once every process of it has exited:
/// the root folder `<base>/<swarm>/`, then the `/dev/shm` files of its prefix (including the
/// `..._node..global_mgmt` file iceoryx2 leaves behind even on a clean exit). Only files of
/// the swarm's own prefix are touched.
///
/// Refuses (removing nothing) while a process holds a name of the swarm ([`Claim`](crate::Claim))
/// or a node of the swarm is alive. Nodes and claims of killed processes are fine: their files
/// go with the folder. It holds the root folder's exclusive lock while it checks and removes,
/// so no claim is taken meanwhile (see [`crate::Claim`]).
pub fn remove_namespace_in(
    base: &Path,
    swarm: &str,
) -> Result<NamespaceRemoval, NamespaceRemoveError> {
    remove_namespace_on(base, crate::host_from_env().as_deref(), swarm)
}

/// [`remove_namespace_in`] the namespace of `swarm` on host `host`
/// ([`namespace_prefix_on`](crate::namespace_prefix_on)).
pub fn remove_namespace_on(
    base: &Path,
    host: Option<&str>,
    swarm: &str,
) -> Result<NamespaceRemoval, NamespaceRemoveError> {
    let prefix =
        crate::namespace_prefix_on(host, swarm).map_err(NamespaceRemoveError::InvalidSwarmName)?;
    let (config, root, _) =
        swarm_config_on(base, host, swarm).map_err(NamespaceRemoveError::Config)?;
    let mut removal = NamespaceRemoval {
        root: root.clone(),
        prefix: prefix.clone(),
        ..NamespaceRemoval::default()
    };

    let root_lock = RootLock::lock(&root, true).map_err(NamespaceRemoveError::Claims)?;
    if root_lock.is_some() {
        let held = held_claims(&root).map_err(NamespaceRemoveError::Claims)?;
        if !held.is_empty() {
            return Err(NamespaceRemoveError::ClaimsHeld {
                swarm: swarm.to_string(),
                held,
            });
        }
        let mut alive = 0usize;
        Node::<ipc::Service>::list(&config, |state| {
            if matches!(state, NodeState::Alive(_)) {
                alive += 1;
            }
            CallbackProgression::Continue
        })
        .map_err(|source| NamespaceRemoveError::ListNodes {
            swarm: swarm.to_string(),
            source,
        })?;
        if alive > 0 {
            return Err(NamespaceRemoveError::NodesAlive {
                swarm: swarm.to_string(),
                alive,
            });
        }
        std::fs::remove_dir_all(&root).map_err(|source| NamespaceRemoveError::RemoveRoot {
            root: root.clone(),
            source,
        })?;
        removal.root_removed = true;
    }
    drop(root_lock);

    let entries = match std::fs::read_dir(SHM_DIR) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(removal),
        Err(source) => return Err(NamespaceRemoveError::ReadShm { source }),
    };
    for entry in entries {
        let entry = entry.map_err(|source| NamespaceRemoveError::ReadShm { source })?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if !name.starts_with(prefix.as_str()) {
            continue;
        }
        let path = entry.path();
        match std::fs::remove_file(&path) {
            Ok(()) => removal.shm_files_removed.push(path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(NamespaceRemoveError::RemoveShm { path, source }),
        }
    }
    Ok(removal)
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use super::*;

    #[test]
    fn remove_errors_keep_the_os_error_as_source() {
        let e = NamespaceRemoveError::RemoveRoot {
            root: PathBuf::from("/tmp/echelon/lab"),
            source: std::io::Error::from(std::io::ErrorKind::PermissionDenied),
        };
        assert!(
            e.to_string()
                .starts_with("cannot remove /tmp/echelon/lab: ")
        );
        let kind = e
            .source()
            .and_then(|s| s.downcast_ref::<std::io::Error>())
            .map(std::io::Error::kind);
        assert_eq!(kind, Some(std::io::ErrorKind::PermissionDenied));
        let e = NamespaceRemoveError::ListNodes {
            swarm: "lab".into(),
            source: NodeListFailure::InsufficientPermissions,
        };
        assert_eq!(
            e.to_string(),
            "cannot list the nodes of swarm \"lab\": insufficient permissions"
        );
        assert_eq!(
            e.source().and_then(|s| s.downcast_ref::<NodeListFailure>()),
            Some(&NodeListFailure::InsufficientPermissions)
        );
        let alive = NamespaceRemoveError::NodesAlive {
            swarm: "lab".into(),
            alive: 2,
        };
        assert!(alive.source().is_none());
    }

    #[test]
    fn removal_reads_as_a_sentence() {
        let mut removal = NamespaceRemoval {
            root: PathBuf::from("/tmp/echelon/lab"),
            prefix: "e.lab.".into(),
            ..NamespaceRemoval::default()
        };
        assert!(removal.is_empty());
        assert_eq!(
            removal.to_string(),
            "nothing to remove (no /tmp/echelon/lab/, no /dev/shm/e.lab.*)"
        );
        removal.root_removed = true;
        assert_eq!(
            removal.to_string(),
            "removed /tmp/echelon/lab/ (no /dev/shm/e.lab.*)"
        );
        removal.shm_files_removed = (0..12)
            .map(|i| PathBuf::from(format!("/dev/shm/e.lab.{i}.data")))
            .collect();
        assert_eq!(
            removal.to_string(),
            "removed /tmp/echelon/lab/ and 12 shared-memory files (/dev/shm/e.lab.*)"
        );
        removal.root_removed = false;
        removal.shm_files_removed.truncate(1);
        assert!(!removal.is_empty());
        assert_eq!(
            removal.to_string(),
            "removed 1 shared-memory file (/dev/shm/e.lab.*; no /tmp/echelon/lab/)"
        );
    }

    #[test]
    fn removing_a_swarm_that_never_ran_removes_nothing() {
        let base = std::env::temp_dir().join("echelon-bus-unit-removal");
        let swarm = format!("never-{}", std::process::id());
        let removal = remove_namespace_in(&base, &swarm).ok();
        assert!(removal.as_ref().is_some_and(NamespaceRemoval::is_empty));
        assert_eq!(
            removal.map(|r| r.to_string()),
            Some(format!(
                "nothing to remove (no {}/, no /dev/shm/{}*)",
                base.join(&swarm).display(),
                crate::namespace_prefix(&swarm).unwrap_or_default()
            ))
        );
    }

    #[test]
    fn an_invalid_swarm_name_is_refused_with_its_cause() {
        let e = remove_namespace_in(Path::new("/tmp/echelon-unit"), "a/b").err();
        assert!(matches!(e, Some(NamespaceRemoveError::InvalidSwarmName(_))));
        assert!(
            e.as_ref()
                .and_then(|e| e.source())
                .and_then(|s| s.downcast_ref::<NameError>())
                .is_some()
        );
        let e = remove_namespace_in(Path::new("relative"), "lab").err();
        let source = e
            .as_ref()
            .and_then(|e| e.source())
            .and_then(|s| s.downcast_ref::<BusOpenError>());
        assert!(matches!(source, Some(BusOpenError::InvalidRoot { .. })));
    }
}
