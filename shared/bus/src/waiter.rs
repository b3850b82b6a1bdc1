//! [`Waiter`]: blocks until one of several subscribers is notified, a timeout passes, or a
//! signal arrives: the only place a process sleeps on the bus.
//!
//! An iceoryx2 listener on Linux is a Unix datagram socket; a notifier sends one datagram (only
//! when the listener has not been notified since its last drain). The `Waiter` owns one epoll
//! instance and registers each attached listener's socket **once**, at [`Waiter::attach`].
//! A wait is then one `epoll_pwait2` plus at least two drains per fired listener (each a
//! compare-and-swap and a non-blocking `recvfrom`; two because of a lost-wake race in iceoryx2
//! 0.10, see `drain`), with no heap allocation: the event buffer is allocated when listeners are
//! attached. A wait that times out drains every listener, so a wake lost anyway costs at most
//! one timeout.
//!
//! This replaces iceoryx2's `WaitSet` on the hot path, which (in 0.10) allocates on every wait
//! and whose attachment guards borrow the listeners, so a wrapper that keeps the subscribers
//! usable between waits must attach and detach on every wait (two `epoll_ctl` and two
//! allocations per listener per wait; measured in `BENCHMARKS.md`).

use core::fmt;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::rc::Rc;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::prelude::ipc;
use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;

use crate::error::Words;
use crate::{Message, Subscriber};

/// Most subscribers one [`Waiter`] can watch: four times the largest swarm the project targets
/// (256 vehicles), so a mocap emulator can watch every plant's truth.
pub const WAITER_CAPACITY: usize = 1024;

const FIRED_WORDS: usize = WAITER_CAPACITY / 64;

/// Identifies a subscriber attached to a [`Waiter`] (returned by [`Waiter::attach`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct WaitKey(u16);

impl WaitKey {
    /// The attachment's index, in attachment order from 0.
    pub fn index(self) -> usize {
        usize::from(self.0)
    }
}

/// The set of attachments that fired in one [`Waiter::wait`] (a bitmap; no heap).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Fired([u64; FIRED_WORDS]);

impl Fired {
    fn insert(&mut self, index: usize) {
        self.0[index / 64] |= 1u64 << (index % 64);
    }
    /// True when `key` fired.
    pub fn contains(&self, key: WaitKey) -> bool {
        let i = key.index();
        self.0[i / 64] & (1u64 << (i % 64)) != 0
    }
    /// True when nothing fired.
    pub fn is_empty(&self) -> bool {
        self.0.iter().all(|w| *w == 0)
    }
    /// How many fired.
    pub fn len(&self) -> usize {
        self.0.iter().map(|w| w.count_ones() as usize).sum()
    }
    /// The keys that fired, in attachment order.
    pub fn iter(&self) -> impl Iterator<Item = WaitKey> + '_ {
        self.0.iter().enumerate().flat_map(|(word, bits)| {
            let mut bits = *bits;
            core::iter::from_fn(move || {
                if bits == 0 {
                    return None;
                }
                let bit = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                Some(WaitKey((word * 64 + bit) as u16))
            })
        })
    }
}

/// How a [`Waiter::wait`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitOutcome {
    /// These subscribers were notified (their data may have been taken already).
    Fired(Fired),
    /// The timeout passed with no notification.
    Timeout,
    /// A signal interrupted the wait (check your signal-hook flags).
    Interrupted,
}

/// Why [`Waiter::new`] failed.
#[derive(Debug)]
pub enum WaiterCreateError {
    /// `epoll_create1` failed.
    Epoll(std::io::Error),
}

impl fmt::Display for WaiterCreateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Epoll(e) => write!(f, "cannot create a wait set (epoll_create1): {e}"),
        }
    }
}

impl std::error::Error for WaiterCreateError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Epoll(e) => Some(e),
        }
    }
}

/// Why [`Waiter::attach`] failed.
#[derive(Debug)]
pub enum AttachError {
    /// The waiter already watches [`WAITER_CAPACITY`] subscribers.
    Full {
        /// The service that did not fit.
        service: String,
    },
    /// `epoll_ctl(EPOLL_CTL_ADD)` refused the listener's socket.
    Epoll {
        /// The service whose listener was refused.
        service: String,
        /// What the kernel said.
        source: std::io::Error,
    },
}

impl fmt::Display for AttachError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Full { service } => write!(
                f,
                "cannot attach {service:?}: the waiter already watches {WAITER_CAPACITY} subscribers"
            ),
            Self::Epoll { service, source } => {
                write!(f, "cannot attach {service:?} to the wait set: {source}")
            }
        }
    }
}

impl std::error::Error for AttachError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Full { .. } => None,
            Self::Epoll { source, .. } => Some(source),
        }
    }
}

/// Why [`Waiter::wait`] failed.
#[derive(Debug)]
pub enum WaitError {
    /// Nothing is attached: the wait would never end.
    NoAttachments,
    /// `epoll_pwait2` failed (other than by a signal).
    Epoll(std::io::Error),
    /// A fired listener could not be drained.
    Drain {
        /// Index of the attachment.
        index: usize,
        /// What iceoryx2 said.
        source: ListenerWaitError,
    },
}

impl fmt::Display for WaitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoAttachments => write!(f, "cannot wait: nothing attached to the waiter"),
            Self::Epoll(e) => write!(f, "wait failed (epoll_pwait2): {e}"),
            Self::Drain { index, source } => {
                write!(f, "cannot drain listener {index}: {}", Words(source))
            }
        }
    }
}

impl std::error::Error for WaitError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::NoAttachments => None,
            Self::Epoll(e) => Some(e),
            Self::Drain { source, .. } => Some(source),
        }
    }
}

/// Blocks until one of several subscribers is notified, a timeout passes, or a signal arrives.
///
/// Each attached subscriber's listener is shared (`Rc`) and registered with the waiter's epoll
/// instance once; the subscribers stay usable (`&mut`) between waits. Fired listeners are
/// drained, so a wait does not spin on a notification whose data the caller already took; data
/// left in a subscriber's queue does not wake the next wait, so take it with
/// [`Subscriber::latest`] or [`Subscriber::drain`] after each wake. Timeouts have nanosecond
/// resolution. A signal handled by the process (signal-hook) ends the wait with
/// [`WaitOutcome::Interrupted`]: Linux never restarts an `epoll_pwait2` after a handler.
///
/// A waiter keeps its listeners (and their sockets) alive until it is dropped, even when their
/// subscribers are dropped earlier.
pub struct Waiter {
    epoll: OwnedFd,
    listeners: Vec<Rc<Listener<ipc::Service>>>,
    events: Vec<libc::epoll_event>,
}

impl fmt::Debug for Waiter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Waiter")
            .field("epoll", &self.epoll.as_raw_fd())
            .field("attached", &self.listeners.len())
            .finish()
    }
}

impl Waiter {
    /// An empty waiter.
    pub fn new() -> Result<Waiter, WaiterCreateError> {
        // SAFETY: plain system call; the returned descriptor is owned from here on.
        let fd = unsafe { libc::epoll_create1(libc::EPOLL_CLOEXEC) };
        if fd < 0 {
            return Err(WaiterCreateError::Epoll(std::io::Error::last_os_error()));
        }
        // SAFETY: `fd` is a fresh, valid descriptor that nothing else owns.
        let epoll = unsafe { OwnedFd::from_raw_fd(fd) };
        Ok(Waiter {
            epoll,
            listeners: Vec::new(),
            events: Vec::new(),
        })
    }

    /// Watches `subscriber`'s notifications from now on.
    pub fn attach<T: Message>(
        &mut self,
        subscriber: &Subscriber<T>,
    ) -> Result<WaitKey, AttachError> {
        let index = self.listeners.len();
        if index >= WAITER_CAPACITY {
            return Err(AttachError::Full {
                service: subscriber.service_name().to_string(),
            });
        }
        let listener = Rc::clone(&subscriber.listener);
        // SAFETY: reading the descriptor's number; the listener (kept alive by `self.listeners`
        // until the waiter is dropped, after which the epoll instance is closed too) owns it.
        let fd: RawFd = unsafe { listener.file_descriptor().native_handle() };
        let mut event = libc::epoll_event {
            events: libc::EPOLLIN as u32,
            u64: index as u64,
        };
        // SAFETY: both descriptors are valid; `event` is a valid epoll_event.
        let rc =
            unsafe { libc::epoll_ctl(self.epoll.as_raw_fd(), libc::EPOLL_CTL_ADD, fd, &mut event) };
        if rc != 0 {
            return Err(AttachError::Epoll {
                service: subscriber.service_name().to_string(),
                source: std::io::Error::last_os_error(),
            });
        }
        self.listeners.push(listener);
        self.events.resize(
            self.listeners.len(),
            libc::epoll_event { events: 0, u64: 0 },
        );
        Ok(WaitKey(index as u16))
    }

    /// How many subscribers are attached.
    pub fn len(&self) -> usize {
        self.listeners.len()
    }

    /// True when nothing is attached.
    pub fn is_empty(&self) -> bool {
        self.listeners.is_empty()
    }

    /// Waits until the absolute `deadline` at most (see [`Waiter::wait`]).
    pub fn wait_until(&mut self, deadline: Instant) -> Result<WaitOutcome, WaitError> {
        self.wait(deadline.saturating_duration_since(Instant::now()))
    }

    /// Waits at most `timeout` for a notification on any attached subscriber.
    pub fn wait(&mut self, timeout: Duration) -> Result<WaitOutcome, WaitError> {
        if self.listeners.is_empty() {
            return Err(WaitError::NoAttachments);
        }
        let timeout = libc::timespec {
            tv_sec: timeout.as_secs().min(i64::MAX as u64) as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: `events` holds `events.len()` (= attachments, >= 1) initialised entries the
        // kernel may overwrite; `timeout` lives across the call; no signal mask is changed.
        let n = unsafe {
            libc::epoll_pwait2(
                self.epoll.as_raw_fd(),
                self.events.as_mut_ptr(),
                self.events.len() as libc::c_int,
                &timeout,
                core::ptr::null(),
            )
        };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            return if e.kind() == std::io::ErrorKind::Interrupted {
                Ok(WaitOutcome::Interrupted)
            } else {
                Err(WaitError::Epoll(e))
            };
        }
        let mut fired = Fired::default();
        for event in &self.events[..n as usize] {
            let index = event.u64 as usize;
            if let Some(listener) = self.listeners.get(index) {
                drain(listener, index)?;
                fired.insert(index);
            }
        }
        if n == 0 {
            // A timeout: pick up what a wake lost (see [`drain`]) on every listener.
            for (index, listener) in self.listeners.iter().enumerate() {
                if drain(listener, index)? > 0 {
                    fired.insert(index);
                }
            }
        }
        Ok(if fired.is_empty() {
            WaitOutcome::Timeout
        } else {
            WaitOutcome::Fired(fired)
        })
    }
}

/// Most drains of one listener per wake (each a compare-and-swap and a non-blocking `recvfrom`).
const MAX_DRAINS: usize = 8;

/// Drains `listener` until a drain finds no notification (at most [`MAX_DRAINS`] times) and
/// returns how many notifications it took.
///
/// Why more than once: iceoryx2 0.10 loses a wake-up when a notifier sends while a listener
/// drains. Its listener state goes idle → pending → notified on a send, and a notifier sends a
/// datagram only from idle. A drain first resets notified to idle and only then empties the
/// socket. A notifier that sends between the two leaves the state notified with its datagram
/// already read: every later notifier sees notified and sends nothing, so the socket's
/// descriptor never becomes readable again and an epoll wait sleeps for good (seen: a brain that
/// joined a running lockstep swarm, whose clock ticks came faster than its drains, never woke
/// again; `shared/bus/tests/bus.rs`, `a_listener_notified_while_it_drains_is_woken_again`).
/// A second drain resets the state again; a drain that took nothing had no send in its window
/// (a notifier sets its event bit before it sends, so the drain would have counted it), and a
/// later send then finds the state idle and sends. A listener still stuck after
/// [`MAX_DRAINS`] (notifiers sending faster than it drains) is picked up at the next timeout,
/// which drains every listener.
fn drain(listener: &Listener<ipc::Service>, index: usize) -> Result<u64, WaitError> {
    let mut taken = 0;
    for _ in 0..MAX_DRAINS {
        let n = listener
            .try_wait(|_| {})
            .map_err(|source| WaitError::Drain { index, source })?;
        taken += n;
        if n == 0 {
            break;
        }
    }
    Ok(taken)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_keep_their_cause() {
        use std::error::Error as _;
        let e = WaitError::Drain {
            index: 3,
            source: ListenerWaitError::InterruptSignal,
        };
        assert_eq!(e.to_string(), "cannot drain listener 3: interrupt signal");
        assert_eq!(
            e.source()
                .and_then(|s| s.downcast_ref::<ListenerWaitError>()),
            Some(&ListenerWaitError::InterruptSignal)
        );
        let e = AttachError::Epoll {
            service: "lab/v1/pose".into(),
            source: std::io::Error::from_raw_os_error(libc::EBADF),
        };
        assert_eq!(
            e.source()
                .and_then(|s| s.downcast_ref::<std::io::Error>())
                .and_then(std::io::Error::raw_os_error),
            Some(libc::EBADF)
        );
        assert!(WaitError::NoAttachments.source().is_none());
        let e = WaiterCreateError::Epoll(std::io::Error::from_raw_os_error(libc::EMFILE));
        assert!(
            e.to_string()
                .starts_with("cannot create a wait set (epoll_create1): ")
        );
        assert!(e.source().is_some());
    }

    #[test]
    fn fired_set() {
        let mut fired = Fired::default();
        for i in [0, 2, 63, 64, 1023] {
            fired.insert(i);
        }
        assert!(fired.contains(WaitKey(0)) && !fired.contains(WaitKey(1)));
        assert_eq!(
            fired.iter().map(WaitKey::index).collect::<Vec<_>>(),
            vec![0, 2, 63, 64, 1023]
        );
        assert_eq!(fired.len(), 5);
        assert!(Fired::default().is_empty());
    }
}
