//! A file in `/dev/shm` mapped shared by several processes, and the futex calls that wake one
//! from another: what the bench's floors ([`crate::hop`]'s futex handoff, [`crate::wake_graph`])
//! are made of.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, AtomicU64};
use std::time::Duration;

/// A shared mapping of a whole file. Words are accessed atomically; byte ranges are copied
/// with plain loads and stores, ordered by a Release store and an Acquire load on a word.
pub struct SharedFile {
    base: *mut u8,
    len: usize,
    path: PathBuf,
}

impl SharedFile {
    /// Creates (or truncates) `path`, `len` bytes of zeros, and maps it.
    pub fn create(path: &Path, len: usize) -> Result<SharedFile, String> {
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        f.set_len(len as u64)
            .map_err(|e| format!("{}: setting its length to {len} bytes: {e}", path.display()))?;
        Self::map(path, &f, len)
    }

    /// Maps the whole of an existing `path` (made by [`SharedFile::create`]).
    pub fn open(path: &Path) -> Result<SharedFile, String> {
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let len = f
            .metadata()
            .map_err(|e| format!("{}: {e}", path.display()))?
            .len() as usize;
        Self::map(path, &f, len)
    }

    fn map(path: &Path, f: &std::fs::File, len: usize) -> Result<SharedFile, String> {
        use std::os::fd::AsRawFd;
        if len == 0 {
            return Err(format!("{}: the file is empty", path.display()));
        }
        // SAFETY: mapping `len` bytes of a file that is `len` bytes long, shared; the mapping
        // outlives the descriptor, as mmap(2) allows.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                f.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(format!(
                "{}: mmap: {}",
                path.display(),
                std::io::Error::last_os_error()
            ));
        }
        Ok(SharedFile {
            base: p.cast(),
            len,
            path: path.to_path_buf(),
        })
    }

    /// Length of the mapping, bytes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True for an empty mapping (never: [`SharedFile::create`] and [`SharedFile::open`]
    /// refuse one).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The mapped file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn check(&self, off: usize, n: usize, align: usize) {
        assert!(
            off.is_multiple_of(align) && off.checked_add(n).is_some_and(|end| end <= self.len),
            "shared mapping access at {off}+{n} (align {align}) outside its {} bytes",
            self.len
        );
    }

    /// The 32-bit word at byte `off` (4-aligned, inside the mapping).
    pub fn u32_at(&self, off: usize) -> &AtomicU32 {
        self.check(off, 4, 4);
        // SAFETY: checked aligned and inside the mapping, which lives as long as self; every
        // process accesses the word only atomically.
        unsafe { &*self.base.add(off).cast::<AtomicU32>() }
    }

    /// The 64-bit word at byte `off` (8-aligned, inside the mapping).
    pub fn u64_at(&self, off: usize) -> &AtomicU64 {
        self.check(off, 8, 8);
        // SAFETY: as in `u32_at`.
        unsafe { &*self.base.add(off).cast::<AtomicU64>() }
    }

    /// Copies `n` bytes from `from` to `to` inside the mapping (the ranges must not overlap).
    pub fn copy(&self, from: usize, to: usize, n: usize) {
        self.check(from, n, 1);
        self.check(to, n, 1);
        assert!(from + n <= to || to + n <= from, "overlapping copy");
        // SAFETY: both ranges checked inside the mapping and disjoint.
        unsafe { std::ptr::copy_nonoverlapping(self.base.add(from), self.base.add(to), n) }
    }

    /// Writes `data` at `to`.
    pub fn write(&self, to: usize, data: &[u8]) {
        self.check(to, data.len(), 1);
        // SAFETY: checked inside the mapping; `data` is a separate allocation.
        unsafe { std::ptr::copy_nonoverlapping(data.as_ptr(), self.base.add(to), data.len()) }
    }

    /// Reads `data.len()` bytes at `from` into `data`.
    pub fn read(&self, from: usize, data: &mut [u8]) {
        self.check(from, data.len(), 1);
        // SAFETY: as in `write`.
        unsafe { std::ptr::copy_nonoverlapping(self.base.add(from), data.as_mut_ptr(), data.len()) }
    }
}

impl Drop for SharedFile {
    fn drop(&mut self) {
        // SAFETY: unmapping exactly what `map` mapped, once.
        unsafe { libc::munmap(self.base.cast(), self.len) };
    }
}

/// FUTEX_WAIT (shared, not private: the word is in a mapping of several processes) while the
/// word holds `expected`, at most `timeout`. Returns on a wake, a timeout, a signal, or at once
/// when the word no longer holds `expected`: the caller re-reads the word.
pub fn futex_wait(word: &AtomicU32, expected: u32, timeout: Duration) {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: futex(2) on a valid aligned u32 with a valid timespec.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT,
            expected,
            &ts as *const libc::timespec,
        );
    }
}

/// FUTEX_WAKE of up to `waiters` processes waiting on `word`.
pub fn futex_wake(word: &AtomicU32, waiters: i32) {
    // SAFETY: futex(2) FUTEX_WAKE on a valid aligned u32.
    unsafe {
        libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAKE, waiters);
    }
}
