//! One hop between two processes, four ways, in one run: the Echelon bus (iceoryx2 through
//! `echelon_bus` exactly as the processes use it: `Publisher::publish` = loan, copy,
//! send, notify; `Waiter::wait`; `Subscriber::latest`), a Unix seqpacket socket, UDP on
//! loopback, and the floor: a shared-memory handoff woken by a futex.
//!
//! Each is a ping-pong of a [`Pose`]-sized payload (160 bytes) between this process and a peer
//! process (this executable, `hop-peer`), both pinned with `sched_setaffinity`; a figure is
//! half a round trip, timed with `CLOCK_MONOTONIC` in the pinging process.

use crate::procs::{Procs, pin_to, unpin};
use crate::shm::{SharedFile, futex_wait, futex_wake};
use crate::stats::{Summary, summarize};
use crate::swarm::unique_swarm;
use echelon_bus::{Bus, TopicKind, WaitOutcome, Waiter};
use echelon_messages::Pose;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// Payload size, bytes: one [`Pose`], the largest message a brain reads every frame.
pub const PAYLOAD: usize = std::mem::size_of::<Pose>();

/// A way to hand a message to another process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Transport {
    /// The Echelon bus: iceoryx2 publish + notify, WaitSet wake-up, receive.
    Bus,
    /// A Unix domain socket pair, SOCK_SEQPACKET, blocking read/write.
    Uds,
    /// UDP on 127.0.0.1, blocking send/recv.
    Udp,
    /// The floor: 160 bytes copied into a shared mapping, a futex word bumped and woken.
    Futex,
}

impl Transport {
    /// Every transport, in the order the benchmark runs and reports them.
    pub const ALL: [Transport; 4] = [Self::Bus, Self::Uds, Self::Udp, Self::Futex];
    /// Human-readable name used in the report (e.g. `"udp loopback"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Bus => "echelon bus (iceoryx2)",
            Self::Uds => "unix socket (seqpacket)",
            Self::Udp => "udp loopback",
            Self::Futex => "futex + shared memory (floor)",
        }
    }
    fn arg(self) -> &'static str {
        match self {
            Self::Bus => "bus",
            Self::Uds => "uds",
            Self::Udp => "udp",
            Self::Futex => "futex",
        }
    }
}

/// Where the two processes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Placement {
    /// vCPU of the pinging process.
    pub ping_cpu: usize,
    /// vCPU of the peer.
    pub peer_cpu: usize,
}

impl Placement {
    /// Human-readable description for the report: same or different vCPUs, with both numbers.
    pub fn label(&self) -> String {
        if self.ping_cpu == self.peer_cpu {
            format!("same vCPU ({} and {})", self.ping_cpu, self.peer_cpu)
        } else {
            format!("different vCPUs ({} and {})", self.ping_cpu, self.peer_cpu)
        }
    }
}

/// One transport at one placement: one-way latency = half the round trip, µs.
#[derive(Debug, Clone, Serialize)]
pub struct HopResult {
    /// The transport measured.
    pub transport: Transport,
    /// The vCPUs the pinging process and the peer were pinned to.
    pub placement: Placement,
    /// One-way latency (half of each timed round trip) over the timed round trips, µs.
    pub one_way_us: Summary,
}

/// Runs every transport at every placement; `messages` timed round trips each (after
/// `messages / 10` untimed ones).
pub fn run_all(
    exe: &Path,
    messages: usize,
    placements: &[Placement],
    transports: &[Transport],
) -> Result<Vec<HopResult>, String> {
    let mut out = Vec::new();
    for &placement in placements {
        for &transport in transports {
            let one_way_us = run_one(exe, transport, placement, messages)?;
            out.push(HopResult {
                transport,
                placement,
                one_way_us,
            });
        }
    }
    let _ = unpin();
    Ok(out)
}

/// One transport at one placement.
pub fn run_one(
    exe: &Path,
    transport: Transport,
    placement: Placement,
    messages: usize,
) -> Result<Summary, String> {
    pin_to(placement.ping_cpu).map_err(|e| format!("pinning: {e}"))?;
    let warmup = (messages / 10).max(100);
    let total = warmup + messages;
    let mut procs = Procs::new();
    let mut peer_args = vec![
        "hop-peer".to_string(),
        "--transport".into(),
        transport.arg().into(),
        "--cpu".into(),
        placement.peer_cpu.to_string(),
        "--total".into(),
        total.to_string(),
    ];
    let mut rtts: Vec<f64> = Vec::with_capacity(total);
    match transport {
        Transport::Bus => {
            let swarm = unique_swarm("bh");
            peer_args.extend(["--swarm".into(), swarm.clone()]);
            procs
                .spawn("hop-peer", exe, &peer_args, None)
                .map_err(|e| e.to_string())?;
            let r = bus_ping(&swarm, total, &mut rtts);
            procs.wait_all(Duration::from_secs(5));
            procs.stop_all(Duration::from_secs(2));
            let _ = echelon_bus::remove_swarm_namespace(&swarm);
            r?;
        }
        Transport::Uds => {
            let mut fds = [0i32; 2];
            // SAFETY: socketpair writes two fds into the array on success.
            if unsafe { libc::socketpair(libc::AF_UNIX, libc::SOCK_SEQPACKET, 0, fds.as_mut_ptr()) }
                != 0
            {
                return Err(format!("socketpair: {}", std::io::Error::last_os_error()));
            }
            // fds[1] is inherited by the peer (no CLOEXEC), fds[0] must not be.
            // SAFETY: fcntl on an fd we own.
            unsafe { libc::fcntl(fds[0], libc::F_SETFD, libc::FD_CLOEXEC) };
            peer_args.extend(["--fd".into(), fds[1].to_string()]);
            let spawned = procs.spawn("hop-peer", exe, &peer_args, None);
            // SAFETY: our copy of the peer's end; the peer has its own after fork.
            unsafe { libc::close(fds[1]) };
            spawned.map_err(|e| e.to_string())?;
            let r = fd_ping(fds[0], total, &mut rtts);
            // SAFETY: closing our end ends the peer's read loop.
            unsafe { libc::close(fds[0]) };
            procs.wait_all(Duration::from_secs(5));
            r?;
        }
        Transport::Udp => {
            let sock = std::net::UdpSocket::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
            let port = sock.local_addr().map_err(|e| e.to_string())?.port();
            peer_args.extend(["--port".into(), port.to_string()]);
            procs
                .spawn("hop-peer", exe, &peer_args, None)
                .map_err(|e| e.to_string())?;
            let r = udp_ping(&sock, total, &mut rtts);
            procs.wait_all(Duration::from_secs(5));
            r?;
        }
        Transport::Futex => {
            let path = PathBuf::from(format!("/dev/shm/{}", unique_swarm("echelon-bench-futex-")));
            let shm = SharedFile::create(&path, SHM_LEN)?;
            peer_args.extend(["--shm".into(), path.display().to_string()]);
            let spawned = procs.spawn("hop-peer", exe, &peer_args, None);
            let r = spawned
                .map_err(|e| e.to_string())
                .and_then(|_| futex_ping(&shm, total, &mut rtts));
            procs.wait_all(Duration::from_secs(5));
            let _ = std::fs::remove_file(&path);
            r?;
        }
    }
    drop(procs);
    let mut timed: Vec<f64> = rtts.split_off(warmup.min(rtts.len()));
    for v in &mut timed {
        *v *= 0.5e-3; // ns round trip -> µs one way
    }
    Ok(summarize(&mut timed))
}

fn ns_since(t0: Instant) -> f64 {
    t0.elapsed().as_nanos() as f64
}

// --- the bus ---------------------------------------------------------------------------------

fn bus_ping(swarm: &str, total: usize, rtts: &mut Vec<f64>) -> Result<(), String> {
    let bus = Bus::open(swarm, "ping").map_err(|e| e.to_string())?;
    let mut tx = bus
        .publisher::<Pose>("ping", TopicKind::Pose)
        .map_err(|e| e.to_string())?;
    let mut rx = bus
        .subscriber::<Pose>("pong", TopicKind::Pose)
        .map_err(|e| e.to_string())?;
    let mut waiter = Waiter::new().map_err(|e| e.to_string())?;
    waiter.attach(&rx).map_err(|e| e.to_string())?;
    // Handshake: frame 0 until the peer echoes it (both ports connected).
    let start = Instant::now();
    loop {
        tx.publish(&Pose::default()).map_err(|e| e.to_string())?;
        let _ = waiter
            .wait(Duration::from_millis(10))
            .map_err(|e| e.to_string())?;
        if rx.latest().is_some() {
            break;
        }
        if start.elapsed() > Duration::from_secs(20) {
            return Err("bus hop: the peer never answered".into());
        }
    }
    std::thread::sleep(Duration::from_millis(50));
    let _ = waiter.wait(Duration::from_millis(1));
    let _ = rx.latest();
    let mut msg = Pose::default();
    for i in 1..=total as u64 {
        msg.frame = i;
        let t0 = Instant::now();
        tx.publish(&msg).map_err(|e| e.to_string())?;
        loop {
            match waiter
                .wait(Duration::from_secs(2))
                .map_err(|e| e.to_string())?
            {
                WaitOutcome::Timeout => return Err(format!("bus hop: no answer to {i}")),
                WaitOutcome::Interrupted | WaitOutcome::Fired(_) => {}
            }
            if rx.latest().is_some_and(|p| p.frame == i) {
                break;
            }
        }
        rtts.push(ns_since(t0));
    }
    Ok(())
}

fn bus_peer(swarm: &str, total: u64) -> Result<(), String> {
    let bus = Bus::open(swarm, "pong").map_err(|e| e.to_string())?;
    let mut rx = bus
        .subscriber::<Pose>("ping", TopicKind::Pose)
        .map_err(|e| e.to_string())?;
    let mut tx = bus
        .publisher::<Pose>("pong", TopicKind::Pose)
        .map_err(|e| e.to_string())?;
    let mut waiter = Waiter::new().map_err(|e| e.to_string())?;
    waiter.attach(&rx).map_err(|e| e.to_string())?;
    loop {
        match waiter
            .wait(Duration::from_secs(10))
            .map_err(|e| e.to_string())?
        {
            WaitOutcome::Timeout => return Err("bus peer: no ping for 10 s".into()),
            WaitOutcome::Interrupted | WaitOutcome::Fired(_) => {}
        }
        if let Some(p) = rx.latest() {
            tx.publish_unstamped(&p).map_err(|e| e.to_string())?;
            if p.frame >= total {
                return Ok(());
            }
        }
    }
}

// --- Unix socket -----------------------------------------------------------------------------

fn fd_ping(fd: i32, total: usize, rtts: &mut Vec<f64>) -> Result<(), String> {
    let mut buf = [0u8; PAYLOAD];
    for i in 1..=total as u64 {
        buf[..8].copy_from_slice(&i.to_le_bytes());
        let t0 = Instant::now();
        // SAFETY: buf is PAYLOAD bytes long; fd is our socket.
        let w = unsafe { libc::write(fd, buf.as_ptr().cast(), PAYLOAD) };
        if w != PAYLOAD as isize {
            return Err(format!("uds write: {}", std::io::Error::last_os_error()));
        }
        // SAFETY: as above.
        let r = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), PAYLOAD) };
        if r != PAYLOAD as isize {
            return Err(format!("uds read: {}", std::io::Error::last_os_error()));
        }
        rtts.push(ns_since(t0));
    }
    Ok(())
}

fn fd_peer(fd: i32) -> Result<(), String> {
    let mut buf = [0u8; PAYLOAD];
    loop {
        // SAFETY: buf is PAYLOAD bytes long; fd was inherited from the pinging process.
        let r = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), PAYLOAD) };
        if r <= 0 {
            return Ok(()); // the other end closed
        }
        // SAFETY: as above, r <= PAYLOAD.
        let w = unsafe { libc::write(fd, buf.as_ptr().cast(), r as usize) };
        if w != r {
            return Err(format!("uds write: {}", std::io::Error::last_os_error()));
        }
    }
}

// --- UDP -------------------------------------------------------------------------------------

fn udp_ping(sock: &std::net::UdpSocket, total: usize, rtts: &mut Vec<f64>) -> Result<(), String> {
    let mut buf = [0u8; PAYLOAD];
    sock.set_read_timeout(Some(Duration::from_secs(10)))
        .map_err(|e| e.to_string())?;
    let (_, peer) = sock
        .recv_from(&mut buf)
        .map_err(|e| format!("udp hello: {e}"))?;
    sock.connect(peer).map_err(|e| e.to_string())?;
    for i in 1..=total as u64 {
        buf[..8].copy_from_slice(&i.to_le_bytes());
        let t0 = Instant::now();
        sock.send(&buf).map_err(|e| format!("udp send: {e}"))?;
        sock.recv(&mut buf).map_err(|e| format!("udp recv: {e}"))?;
        rtts.push(ns_since(t0));
    }
    Ok(())
}

fn udp_peer(port: u16, total: u64) -> Result<(), String> {
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
    sock.connect(("127.0.0.1", port))
        .map_err(|e| e.to_string())?;
    sock.set_read_timeout(Some(Duration::from_secs(10)))
        .map_err(|e| e.to_string())?;
    let mut buf = [0u8; PAYLOAD];
    sock.send(&buf).map_err(|e| e.to_string())?;
    loop {
        let n = sock.recv(&mut buf).map_err(|e| format!("udp recv: {e}"))?;
        sock.send(&buf[..n]).map_err(|e| e.to_string())?;
        let seq = u64::from_le_bytes(buf[..8].try_into().unwrap_or([0; 8]));
        if seq >= total {
            return Ok(());
        }
    }
}

// --- futex floor -----------------------------------------------------------------------------

/// The shared page: the ping word at 0, its payload at 64; the pong word at 2048, its payload
/// at 2112 (separate cache lines).
const SHM_LEN: usize = 4096;
const PING_WORD: usize = 0;
const PING_DATA: usize = 64;
const PONG_WORD: usize = 2048;
const PONG_DATA: usize = 2112;

fn futex_ping(shm: &SharedFile, total: usize, rtts: &mut Vec<f64>) -> Result<(), String> {
    // Handshake: the peer sets the pong word to u32::MAX when it has mapped the page.
    let start = Instant::now();
    while shm.u32_at(PONG_WORD).load(Ordering::Acquire) != u32::MAX {
        if start.elapsed() > Duration::from_secs(20) {
            return Err("futex hop: the peer never mapped the page".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut buf = [0u8; PAYLOAD];
    for i in 1..=total as u32 {
        buf[..4].copy_from_slice(&i.to_le_bytes());
        let t0 = Instant::now();
        shm.write(PING_DATA, &buf);
        shm.u32_at(PING_WORD).store(i, Ordering::Release);
        futex_wake(shm.u32_at(PING_WORD), 1);
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let v = shm.u32_at(PONG_WORD).load(Ordering::Acquire);
            if v == i {
                break;
            }
            if Instant::now() > deadline {
                return Err(format!("futex hop: no answer to {i}"));
            }
            futex_wait(shm.u32_at(PONG_WORD), v, Duration::from_secs(1));
        }
        shm.read(PONG_DATA, &mut buf);
        rtts.push(ns_since(t0));
    }
    Ok(())
}

fn futex_peer(path: &Path, total: u32) -> Result<(), String> {
    let shm = SharedFile::open(path)?;
    shm.u32_at(PONG_WORD).store(u32::MAX, Ordering::Release);
    let mut last = 0u32;
    let mut idle = Instant::now();
    loop {
        let v = shm.u32_at(PING_WORD).load(Ordering::Acquire);
        if v == last {
            if idle.elapsed() > Duration::from_secs(10) {
                return Err("futex peer: no ping for 10 s".into());
            }
            futex_wait(shm.u32_at(PING_WORD), last, Duration::from_secs(1));
            continue;
        }
        idle = Instant::now();
        shm.copy(PING_DATA, PONG_DATA, PAYLOAD);
        shm.u32_at(PONG_WORD).store(v, Ordering::Release);
        futex_wake(shm.u32_at(PONG_WORD), 1);
        last = v;
        if v >= total {
            return Ok(());
        }
    }
}

/// The peer side (`echelon-bench hop-peer`).
#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    /// The transport to answer on.
    #[arg(long, value_enum)]
    pub transport: Transport,
    /// vCPU to pin the peer to; unpinned if absent.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Sequence number of the last ping (warm-up plus timed round trips); the peer exits after
    /// answering it.
    #[arg(long)]
    pub total: u64,
    /// Bus swarm (iceoryx2 namespace) to open, for `--transport bus`.
    #[arg(long)]
    pub swarm: Option<String>,
    /// Inherited file descriptor of the peer's end of the seqpacket socket pair, for
    /// `--transport uds`.
    #[arg(long)]
    pub fd: Option<i32>,
    /// UDP port on 127.0.0.1 the pinging process listens on, for `--transport udp`.
    #[arg(long)]
    pub port: Option<u16>,
    /// Shared-memory file (under /dev/shm) holding the futex words and payloads, for
    /// `--transport futex`.
    #[arg(long)]
    pub shm: Option<PathBuf>,
}

/// Runs the peer until the pinging process is done.
pub fn peer(a: &PeerArgs) -> Result<(), String> {
    if let Some(c) = a.cpu {
        pin_to(c).map_err(|e| format!("pinning: {e}"))?;
    }
    let missing = |what: &str| format!("hop-peer --transport {} needs --{what}", a.transport.arg());
    match a.transport {
        Transport::Bus => bus_peer(a.swarm.as_deref().ok_or_else(|| missing("swarm"))?, a.total),
        Transport::Uds => fd_peer(a.fd.ok_or_else(|| missing("fd"))?),
        Transport::Udp => udp_peer(a.port.ok_or_else(|| missing("port"))?, a.total),
        Transport::Futex => futex_peer(
            a.shm.as_deref().ok_or_else(|| missing("shm"))?,
            a.total as u32,
        ),
    }
}
