//! Locks that hold across the test processes of one build as well as across threads: `flock(2)`
//! on a file in `target/<profile>/`. `cargo test` runs a binary's tests as threads of one
//! process, `cargo nextest` runs each test as a process of its own; a `std::sync::Mutex` would
//! serialize only the former. The kernel releases a lock when its holder exits, also when it is
//! killed, so a failed test never leaves one behind.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::PathBuf;

/// A held lock; released when dropped.
#[derive(Debug)]
pub struct TestLock {
    _file: File,
}

/// The folder of the lock files: `target/<profile>`, the test binary's grandparent.
fn lock_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    exe.parent()
        .and_then(std::path::Path::parent)
        .expect("target/<profile>")
        .to_path_buf()
}

fn take(name: &str, operation: libc::c_int) -> TestLock {
    let path = lock_dir().join(format!("echelon-tests-{name}.lock"));
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .unwrap_or_else(|e| panic!("opening the test lock {}: {e}", path.display()));
    loop {
        // SAFETY: flock on a file descriptor this function owns (open until `file` drops).
        if unsafe { libc::flock(file.as_raw_fd(), operation) } == 0 {
            return TestLock { _file: file };
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            panic!("locking {}: {e}", path.display());
        }
    }
}

/// Waits for lock `name` alone (no other holder, shared or not).
pub fn exclusive(name: &str) -> TestLock {
    take(name, libc::LOCK_EX)
}

/// Waits for lock `name` beside other shared holders (no exclusive one).
pub fn shared(name: &str) -> TestLock {
    take(name, libc::LOCK_SH)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exclusive_excludes_and_shared_shares() {
        let name = format!("selftest-{}", std::process::id());
        let a = shared(&name);
        let b = shared(&name);
        let (tx, rx) = std::sync::mpsc::channel();
        let n = name.clone();
        let t = std::thread::spawn(move || {
            let _x = exclusive(&n);
            tx.send(()).expect("send");
        });
        assert!(
            rx.recv_timeout(std::time::Duration::from_millis(300))
                .is_err(),
            "an exclusive lock was taken beside two shared ones"
        );
        drop((a, b));
        rx.recv_timeout(std::time::Duration::from_secs(10))
            .expect("the exclusive lock once the shared ones went");
        t.join().expect("thread");
        let _ = std::fs::remove_file(lock_dir().join(format!("echelon-tests-{name}.lock")));
    }
}
