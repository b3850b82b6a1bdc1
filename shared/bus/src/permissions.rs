//! File permissions: every file of a swarm is private to the user who runs it.

use std::path::Path;

use crate::SHM_DIR;

/// Makes every file this process creates from now on private to its user (umask 077): the
/// swarm's shared-memory segments, sockets and folders must not be readable or writable by other
/// users. iceoryx2 sets some modes explicitly (measured and documented in the README).
pub fn private_files() {
    // SAFETY: umask(2) only changes this process's file-mode creation mask.
    unsafe {
        libc::umask(0o077);
    }
}

/// iceoryx2 creates the prefix's management file (`<prefix>..._node..global_mgmt` in
/// `/dev/shm`) with mode 0666 whatever the umask: makes it private to this user (0600) like
/// every other file of the swarm. Best effort: a file that cannot be changed is left as it is.
pub(crate) fn make_management_file_private(host: Option<&str>, swarm: &str) {
    if let Ok(files) = crate::namespace::shm_files_on(host, swarm) {
        for f in files.iter().filter(|f| f.ends_with(".global_mgmt")) {
            use std::os::unix::fs::PermissionsExt;
            let _ = std::fs::set_permissions(
                Path::new(SHM_DIR).join(f),
                std::fs::Permissions::from_mode(0o600),
            );
        }
    }
}
