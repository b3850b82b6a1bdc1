//! A delaying TCP relay for the bridge's tests: this kernel has no `netem` qdisc, so added
//! latency between two hosts is made in user space. [`Relay::start`] listens on an address in a
//! host's network namespace (its threads enter it with `setns(2)`, which moves the calling
//! thread alone) and forwards every connection to a target address, holding every chunk of
//! bytes for the delay in each direction ([`Relay::set_delay`] changes it for the bytes that
//! arrive from then on; bytes never overtake each other). Dropping the relay stops its threads
//! and closes its connections.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A running relay.
pub struct Relay {
    stop: Arc<AtomicBool>,
    delay_us: Arc<AtomicU64>,
    address: SocketAddr,
    netns: String,
    accept: Option<JoinHandle<()>>,
}

/// Moves the calling thread into network namespace `netns` (`/run/netns/<netns>`).
fn enter(netns: &str) -> std::io::Result<()> {
    let f = std::fs::File::open(format!("/run/netns/{netns}"))?;
    // SAFETY: setns(2) on an open namespace file; it changes this thread's namespace only.
    let rc = unsafe { libc::setns(f.as_raw_fd(), libc::CLONE_NEWNET) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Bytes in flight one way, each chunk with the instant it may leave.
type Queue = Arc<(Mutex<VecDeque<(Instant, Vec<u8>)>>, Condvar)>;

fn pump(mut from: TcpStream, mut to: TcpStream, delay_us: Arc<AtomicU64>, stop: Arc<AtomicBool>) {
    let queue: Queue = Arc::new((Mutex::new(VecDeque::new()), Condvar::new()));
    let q = Arc::clone(&queue);
    let stop_w = Arc::clone(&stop);
    let writer = std::thread::spawn(move || {
        let (lock, cv) = &*q;
        loop {
            let mut g = lock.lock().expect("relay queue");
            while g.is_empty() && !stop_w.load(Ordering::Relaxed) {
                g = cv
                    .wait_timeout(g, Duration::from_millis(50))
                    .expect("relay queue")
                    .0;
            }
            if stop_w.load(Ordering::Relaxed) {
                break;
            }
            let due = g.front().map(|(t, _)| *t).unwrap_or_else(Instant::now);
            let now = Instant::now();
            if due > now {
                drop(g);
                std::thread::sleep(due - now);
                continue;
            }
            let Some((_, bytes)) = g.pop_front() else {
                continue;
            };
            drop(g);
            if to.write_all(&bytes).is_err() {
                break;
            }
        }
        let _ = to.shutdown(Shutdown::Both);
    });
    let _ = from.set_read_timeout(Some(Duration::from_millis(100)));
    let mut buf = vec![0u8; 64 * 1024];
    while !stop.load(Ordering::Relaxed) {
        match from.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                let (lock, cv) = &*queue;
                let delay = Duration::from_micros(delay_us.load(Ordering::Relaxed));
                lock.lock()
                    .expect("relay queue")
                    .push_back((Instant::now() + delay, buf[..n].to_vec()));
                cv.notify_one();
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => break,
        }
    }
    stop.store(true, Ordering::Relaxed);
    let _ = writer.join();
    let _ = from.shutdown(Shutdown::Both);
}

impl Relay {
    /// Listens on `listen` in `netns` and forwards to `target` (reached from `netns`), delaying
    /// each direction by `delay`.
    pub fn start(netns: &str, listen: SocketAddr, target: SocketAddr, delay: Duration) -> Relay {
        let stop = Arc::new(AtomicBool::new(false));
        let delay_us = Arc::new(AtomicU64::new(delay.as_micros() as u64));
        let delay_a = Arc::clone(&delay_us);
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let ns = netns.to_string();
        let stop_a = Arc::clone(&stop);
        let accept = std::thread::spawn(move || {
            let listener = enter(&ns).and_then(|()| TcpListener::bind(listen));
            let listener = match listener {
                Ok(l) => {
                    let _ = ready_tx.send(Ok(()));
                    l
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e.to_string()));
                    return;
                }
            };
            let _ = listener.set_nonblocking(true);
            let mut pumps = Vec::new();
            while !stop_a.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((inbound, _)) => {
                        let _ = inbound.set_nonblocking(false);
                        let _ = inbound.set_nodelay(true);
                        // Connected from this thread: the socket is in `netns` too.
                        let Ok(outbound) = TcpStream::connect(target) else {
                            continue;
                        };
                        let _ = outbound.set_nodelay(true);
                        let (Ok(i2), Ok(o2)) = (inbound.try_clone(), outbound.try_clone()) else {
                            continue;
                        };
                        let (s1, s2) = (Arc::clone(&stop_a), Arc::clone(&stop_a));
                        let (d1, d2) = (Arc::clone(&delay_a), Arc::clone(&delay_a));
                        pumps.push(std::thread::spawn(move || pump(inbound, outbound, d1, s1)));
                        pumps.push(std::thread::spawn(move || pump(o2, i2, d2, s2)));
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(10)),
                }
            }
            for p in pumps {
                let _ = p.join();
            }
        });
        ready_rx
            .recv()
            .expect("relay thread")
            .unwrap_or_else(|e| panic!("relay on {listen} in {netns}: {e}"));
        Relay {
            stop,
            delay_us,
            address: listen,
            netns: netns.to_string(),
            accept: Some(accept),
        }
    }

    /// Holds the bytes that arrive from now on for `delay` in each direction.
    pub fn set_delay(&self, delay: Duration) {
        self.delay_us
            .store(delay.as_micros() as u64, Ordering::Relaxed);
    }

    /// Where it listens, as a Zenoh endpoint (`tcp/ADDR:PORT`).
    pub fn endpoint(&self) -> String {
        format!("tcp/{}", self.address)
    }

    /// The namespace it listens in.
    pub fn netns(&self) -> &str {
        &self.netns
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(a) = self.accept.take() {
            let _ = a.join();
        }
    }
}
