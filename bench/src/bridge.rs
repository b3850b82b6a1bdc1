//! One swarm across two hosts over the Zenoh bridge (`echelon-bridge`), the hosts being
//! network namespaces joined by a veth pair ([`echelon_tests::hosts::Net`], root only):
//!
//! - one hop through the bridges beside a bare Zenoh publish/subscribe of the same payloads
//!   between the same two namespaces over the same link, a direct bus hop on one host and the
//!   futex floor, all in one run, each a ping-pong timed in the pinging process (half a round
//!   trip): a [`Pose`] (160 bytes) out from host a, a [`Truth`] (176 bytes) of the same frame
//!   back from host b, the two kinds that cross in a real swarm split this way (the mocap's
//!   poses out to the far plants' brains, the far plants' truth back to the mocap); the
//!   pinging process on vCPU 0 and the answering one on vCPU 1 (pinned before Zenoh starts
//!   its threads, which inherit it), the bridges unpinned;
//! - a real-time swarm on two hosts (the leaders and the mocap on host a, every follower on
//!   host b): mocap frame to command across the link, the bytes on the link (host b's end of
//!   the veth pair, received and sent), the bridges' CPU, the brains' missed frames;
//! - the largest such swarm that holds 50 Hz with zero missed and late frames;
//! - lockstep speed of one swarm on two hosts and on one, in the same run.
//!
//! Every process is reaped and every namespace (iceoryx2's and the network's) removed when its
//! guard drops, also on an error or a panic.

use crate::hop::{self, Placement, Transport};
use crate::procs::{Procs, cpu_seconds, pin_to};
use crate::report::Machine;
use crate::stats::{Summary, summarize};
use crate::swarm::{self, Clock, Env, LockstepResult, RealTimeResult};
use echelon_bus::{Bus, Role, TopicKind, WaitOutcome, Waiter};
use echelon_messages::{Message, Pose, Truth};
use echelon_tests::hosts::{Net, can_make_hosts};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use zenoh::Wait as _;

/// The bridges' Zenoh port (host a listens on the hub's address on the link to host b).
const BRIDGE_PORT: u16 = 7447;
/// The bare Zenoh hop's port.
const ZENOH_PORT: u16 = 7448;
/// Vehicle names of the hop's two topics: `ping/pose` out of host a, `pong/truth` out of b.
const PING: &str = "ping";
const PONG: &str = "pong";

/// Two hosts with their processes (the bridges, a hop's two ends) and one swarm's namespaces.
/// Dropping it stops the processes, removes the swarm's iceoryx2 namespace on both hosts, then
/// the network namespaces.
pub struct Site {
    // Drop order: the processes (in `drop`), then the net.
    procs: Procs,
    net: Net,
    swarm: String,
    dir: PathBuf,
}

impl Drop for Site {
    fn drop(&mut self) {
        self.procs.stop_all(Duration::from_secs(5));
        self.net.remove_swarm(&self.swarm);
    }
}

/// Refuses without root, naming what needs it.
pub fn check_root() -> Result<(), String> {
    if can_make_hosts() {
        Ok(())
    } else {
        Err("the bridge bench makes network namespaces and veth pairs: run it as root".into())
    }
}

impl Site {
    /// Hosts a and b for swarm `swarm`, logs in `dir`.
    pub fn new(swarm: &str, dir: &Path) -> Result<Site, String> {
        check_root()?;
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        Ok(Site {
            procs: Procs::new(),
            net: Net::new(&["a", "b"]).map_err(|e| format!("making hosts a and b: {e}"))?,
            swarm: swarm.to_string(),
            dir: dir.to_path_buf(),
        })
    }

    /// Starts `bin` with `args` on host `host` (0 = a, 1 = b); its pid.
    pub fn spawn(
        &mut self,
        host: usize,
        label: &str,
        bin: &Path,
        args: &[String],
    ) -> Result<u32, String> {
        let (wrapper, env) = self.net.on(host);
        let log = self.dir.join(format!("{label}.log"));
        self.procs
            .spawn_wrapped(label, &wrapper, &env, bin, args, Some(&log))
            .map_err(|e| e.to_string())
    }

    /// The endpoint host a listens on for host b, at `port`.
    fn endpoint(&self, port: u16) -> String {
        format!("tcp/{}:{port}", self.net.hub_address_for(1))
    }

    /// Starts the swarm's bridge on each host (a listens, b connects); their pids.
    pub fn start_bridges(&mut self, bins: &Path) -> Result<[u32; 2], String> {
        let bin = bins.join("echelon-bridge");
        let ep = self.endpoint(BRIDGE_PORT);
        let args = |host: &str, flag: &str| -> Vec<String> {
            ["--swarm", &self.swarm, "--host", host, flag, &ep]
                .iter()
                .map(|s| s.to_string())
                .collect()
        };
        let (a, b) = (args("a", "--listen"), args("b", "--connect"));
        Ok([
            self.spawn(0, "bridge-a", &bin, &a)?,
            self.spawn(1, "bridge-b", &bin, &b)?,
        ])
    }

    /// Bytes received and sent so far on host b's end of the link, from `/proc/<pid>/net/dev`
    /// of a process in host b's namespace.
    fn link_bytes(&self, pid_on_b: u32) -> Option<(u64, u64, u64)> {
        let dev = self.net.hosts.get(1)?.link.clone()?;
        let s = std::fs::read_to_string(format!("/proc/{pid_on_b}/net/dev")).ok()?;
        let line = s
            .lines()
            .find(|l| l.trim_start().starts_with(&format!("{dev}:")))?;
        let v: Vec<u64> = line
            .split_once(':')?
            .1
            .split_whitespace()
            .filter_map(|x| x.parse().ok())
            .collect();
        // receive: bytes packets ... (8 fields), transmit: bytes packets ...
        Some((*v.first()?, *v.get(8)?, v.get(1)? + v.get(9)?))
    }
}

// --- the hop ---------------------------------------------------------------------------------

/// How the hop's two processes talk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Via {
    /// Each on its host's bus, the bridges carrying the topics between the hosts.
    Bridge,
    /// A Zenoh session in each (the bridge's configuration), a publisher and a subscriber.
    Zenoh,
}

/// The hop's two ends (`echelon-bench bridge-peer`, started by [`hop_across`]).
#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    /// How the two ends talk.
    #[arg(long, value_enum)]
    pub via: Via,
    /// "ping" (host a: sends, times, writes the one-way figures) or "pong" (host b: answers).
    #[arg(long)]
    pub role: String,
    /// The swarm (its bus on each host, and its Zenoh key prefix).
    #[arg(long)]
    pub swarm: String,
    /// vCPU to pin to, before anything starts a thread.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Untimed round trips after the first answer.
    #[arg(long, default_value_t = 1000)]
    pub warmup: usize,
    /// Timed round trips.
    #[arg(long, default_value_t = 10_000)]
    pub messages: usize,
    /// Zenoh endpoint (`--via zenoh`): the ping listens on it, the pong connects to it.
    #[arg(long)]
    pub endpoint: Option<String>,
    /// Where the ping writes its one-way figures, µs, one a line.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// How long the ping waits for one answer once the link is up.
const ANSWER: Duration = Duration::from_secs(5);
/// How long the ping tries for a first answer (the bridges discover each other's topics).
const FIRST_ANSWER: Duration = Duration::from_secs(60);

/// One end of a hop: a send and a wait for what answers.
trait End {
    /// Sends frame `frame`.
    fn send(&mut self, frame: u64) -> Result<(), String>;
    /// Waits up to `timeout` for an answer; its frame, or `None`.
    fn recv(&mut self, timeout: Duration) -> Result<Option<u64>, String>;
}

struct BusPing {
    tx: echelon_bus::Publisher<Pose>,
    rx: echelon_bus::Subscriber<Truth>,
    waiter: Waiter,
    msg: Pose,
    _claim: echelon_bus::Claim,
    _bus: Bus,
}

impl End for BusPing {
    fn send(&mut self, frame: u64) -> Result<(), String> {
        self.msg.frame = frame;
        self.tx.publish(&self.msg).map_err(|e| e.to_string())
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<u64>, String> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(t) = self.rx.latest() {
                return Ok(Some(t.frame));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            if let WaitOutcome::Timeout = self.waiter.wait(left).map_err(|e| e.to_string())? {
                return Ok(self.rx.latest().map(|t| t.frame));
            }
        }
    }
}

type ZSub = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

struct ZenohEnd {
    publisher: zenoh::pubsub::Publisher<'static>,
    subscriber: ZSub,
    _session: zenoh::Session,
}

impl ZenohEnd {
    fn open(a: &PeerArgs, listen: bool, put: &str, sub: &str) -> Result<ZenohEnd, String> {
        let ep = a
            .endpoint
            .clone()
            .ok_or("bridge-peer --via zenoh needs --endpoint")?;
        let args = echelon_bridge::BridgeArgs {
            swarm: a.swarm.clone(),
            host: Some(a.role.clone()),
            listen: if listen { vec![ep.clone()] } else { vec![] },
            connect: if listen { vec![] } else { vec![ep] },
            mode: "peer".into(),
            scout: false,
            topics: None,
        };
        let config = args.config()?.zenoh;
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| format!("opening the Zenoh session: {e}"))?;
        let publisher = session
            .declare_publisher(format!("echelon-bench/{}/{put}", a.swarm))
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(|e| format!("declaring the publisher: {e}"))?;
        let subscriber = session
            .declare_subscriber(format!("echelon-bench/{}/{sub}", a.swarm))
            .wait()
            .map_err(|e| format!("declaring the subscriber: {e}"))?;
        Ok(ZenohEnd {
            publisher,
            subscriber,
            _session: session,
        })
    }
}

/// The ping's end over bare Zenoh: sends a pose's bytes, reads a truth's.
struct ZenohPing(ZenohEnd, Pose);

impl End for ZenohPing {
    fn send(&mut self, frame: u64) -> Result<(), String> {
        self.1.frame = frame;
        self.0
            .publisher
            .put(self.1.as_bytes().to_vec())
            .wait()
            .map_err(|e| e.to_string())
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<u64>, String> {
        let s = self
            .0
            .subscriber
            .recv_timeout(timeout)
            .map_err(|e| e.to_string())?;
        Ok(s.and_then(|s| Truth::from_bytes(&s.payload().to_bytes()).map(|t| t.frame)))
    }
}

/// Pings until the first answer, then `warmup` untimed and `messages` timed round trips;
/// the timed one-way figures (half a round trip), µs.
fn ping(end: &mut dyn End, warmup: usize, messages: usize) -> Result<Vec<f64>, String> {
    let start = Instant::now();
    let mut frame = 0u64;
    loop {
        frame += 1;
        end.send(frame)?;
        if end.recv(Duration::from_millis(100))?.is_some() {
            break;
        }
        if start.elapsed() > FIRST_ANSWER {
            return Err(format!("no answer in {FIRST_ANSWER:?}"));
        }
    }
    // what the handshake left on its way
    std::thread::sleep(Duration::from_millis(300));
    while end.recv(Duration::from_millis(1))?.is_some() {}
    let mut one_way = Vec::with_capacity(messages);
    for k in 0..warmup + messages {
        frame += 1;
        let t0 = Instant::now();
        end.send(frame)?;
        loop {
            match end.recv(ANSWER)? {
                Some(f) if f == frame => break,
                Some(_) => {}
                None => return Err(format!("no answer to frame {frame} in {ANSWER:?}")),
            }
        }
        if k >= warmup {
            one_way.push(t0.elapsed().as_nanos() as f64 * 0.5e-3);
        }
    }
    Ok(one_way)
}

/// Runs one end of the hop (`echelon-bench bridge-peer`); the pong until SIGTERM or 30 s
/// without a ping.
pub fn peer(a: &PeerArgs) -> Result<(), String> {
    if let Some(c) = a.cpu {
        pin_to(c).map_err(|e| format!("pinning: {e}"))?;
    }
    let idle = Duration::from_secs(30);
    match (a.via, a.role.as_str()) {
        (Via::Bridge, "ping") => {
            // The mocap's name on host a: the bridge brings a pose out only from its owner.
            let mut claim = echelon_bus::Claim::take(&a.swarm, Role::Mocap)
                .map_err(|e| format!("claiming the mocap's name: {e}"))?;
            let bus = Bus::open(&a.swarm, PING).map_err(|e| e.to_string())?;
            claim.record_node(&bus).map_err(|e| e.to_string())?;
            let tx = bus
                .publisher::<Pose>(PING, TopicKind::Pose)
                .map_err(|e| e.to_string())?;
            let rx = bus
                .subscriber::<Truth>(PONG, TopicKind::Truth)
                .map_err(|e| e.to_string())?;
            let mut waiter = Waiter::new().map_err(|e| e.to_string())?;
            waiter.attach(&rx).map_err(|e| e.to_string())?;
            let mut end = BusPing {
                tx,
                rx,
                waiter,
                msg: Pose::default(),
                _claim: claim,
                _bus: bus,
            };
            write_out(a, &ping(&mut end, a.warmup, a.messages)?)
        }
        (Via::Bridge, "pong") => {
            let bus = Bus::open(&a.swarm, PONG).map_err(|e| e.to_string())?;
            let mut rx = bus
                .subscriber::<Pose>(PING, TopicKind::Pose)
                .map_err(|e| e.to_string())?;
            let mut tx = bus
                .publisher::<Truth>(PONG, TopicKind::Truth)
                .map_err(|e| e.to_string())?;
            let mut waiter = Waiter::new().map_err(|e| e.to_string())?;
            waiter.attach(&rx).map_err(|e| e.to_string())?;
            let mut answer = Truth::default();
            loop {
                if let WaitOutcome::Timeout = waiter.wait(idle).map_err(|e| e.to_string())? {
                    return Ok(());
                }
                while let Some(p) = rx.latest() {
                    answer.frame = p.frame;
                    tx.publish(&answer).map_err(|e| e.to_string())?;
                }
            }
        }
        (Via::Zenoh, "ping") => {
            let end = ZenohEnd::open(a, true, "ping", "pong")?;
            let mut end = ZenohPing(end, Pose::default());
            write_out(a, &ping(&mut end, a.warmup, a.messages)?)
        }
        (Via::Zenoh, "pong") => {
            let end = ZenohEnd::open(a, false, "pong", "ping")?;
            let mut answer = Truth::default();
            loop {
                let Some(s) = end
                    .subscriber
                    .recv_timeout(idle)
                    .map_err(|e| e.to_string())?
                else {
                    return Ok(());
                };
                if let Some(p) = Pose::from_bytes(&s.payload().to_bytes()) {
                    answer.frame = p.frame;
                    end.publisher
                        .put(answer.as_bytes().to_vec())
                        .wait()
                        .map_err(|e| e.to_string())?;
                }
            }
        }
        (_, r) => Err(format!("bridge-peer --role {r:?}: expected ping or pong")),
    }
}

fn write_out(a: &PeerArgs, one_way_us: &[f64]) -> Result<(), String> {
    let out = a
        .out
        .as_ref()
        .ok_or("bridge-peer --role ping needs --out")?;
    let mut s = String::with_capacity(one_way_us.len() * 8);
    for v in one_way_us {
        let _ = writeln!(s, "{v:.3}");
    }
    std::fs::write(out, s).map_err(|e| format!("{}: {e}", out.display()))
}

/// One hop across the two hosts (`via`): `messages` timed round trips after a tenth as many
/// untimed; the one-way figures, µs.
pub fn hop_across(env: &Env, exe: &Path, via: Via, messages: usize) -> Result<Summary, String> {
    let name = swarm::unique_swarm("bh");
    let dir = env.work.join(&name);
    let mut site = Site::new(&name, &dir)?;
    let mut extra = Vec::new();
    match via {
        Via::Bridge => {
            site.start_bridges(&env.bins)?;
        }
        Via::Zenoh => extra = vec!["--endpoint".to_string(), site.endpoint(ZENOH_PORT)],
    }
    let via_arg = match via {
        Via::Bridge => "bridge",
        Via::Zenoh => "zenoh",
    };
    let args = |role: &str, cpu: usize| -> Vec<String> {
        let mut a: Vec<String> = [
            "bridge-peer",
            "--via",
            via_arg,
            "--role",
            role,
            "--swarm",
            &name,
            "--cpu",
            &cpu.to_string(),
            "--warmup",
            &(messages / 10).max(100).to_string(),
            "--messages",
            &messages.to_string(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.extend(extra.iter().cloned());
        a
    };
    let out = dir.join("one-way-us.txt");
    site.spawn(1, "pong", exe, &args("pong", 1))?;
    let mut ping_args = args("ping", 0);
    ping_args.extend(["--out".to_string(), out.display().to_string()]);
    site.spawn(0, "ping", exe, &ping_args)?;
    let timeout = FIRST_ANSWER + Duration::from_secs(120) + Duration::from_millis(messages as u64);
    let st = site.procs.wait_one("ping", timeout);
    let failed = |why: String| {
        let log = std::fs::read_to_string(dir.join("ping.log")).unwrap_or_default();
        format!("{via_arg} hop: {why}: {}", log.trim())
    };
    match st {
        Some(s) if s.success() => {}
        Some(s) => return Err(failed(format!("the ping exited with {s}"))),
        None => return Err(failed(format!("the ping still runs after {timeout:?}"))),
    }
    let text = std::fs::read_to_string(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut v: Vec<f64> = text.lines().filter_map(|l| l.parse().ok()).collect();
    drop(site);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(summarize(&mut v))
}

// --- the swarms ------------------------------------------------------------------------------

/// The link and the bridges over a real-time window.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LinkCost {
    /// Bytes received plus sent on host b's end of the link, per second.
    pub bytes_per_s: f64,
    /// `bytes_per_s` per vehicle of the swarm.
    pub bytes_per_s_per_vehicle: f64,
    /// Packets received plus sent on host b's end of the link, per second.
    pub packets_per_s: f64,
    /// CPU of bridge a and bridge b over the window, % of one vCPU.
    pub bridge_cpu_pct: [f64; 2],
    /// Both bridges' CPU per vehicle of the swarm, % of one vCPU.
    pub bridge_cpu_per_vehicle_pct: f64,
}

/// A real-time swarm on two hosts.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TwoHostRun {
    /// Frame to command (followers on host b, from the tick published on host a), the
    /// swarm's own processes' cost, missed and late frames.
    pub run: RealTimeResult,
    /// Vehicles on host b (the followers).
    pub vehicles_on_b: usize,
    /// The link and the bridges.
    pub link: LinkCost,
}

/// Flies `n` vehicles in real time on two hosts for `window` and measures it.
pub fn real_time_two_hosts(env: &Env, n: usize, window: Duration) -> Result<TwoHostRun, String> {
    let name = swarm::unique_swarm("bt");
    let mut site = Site::new(&name, &env.work.join(&name))?;
    let [pa, pb] = site.start_bridges(&env.bins)?;
    let mut f = swarm::start_on(env, name, n, Clock::RealTime, Some(&site.net))?;
    // (when, the bridges' CPU seconds, the link's received and sent bytes and packets)
    type Mark = (Instant, [f64; 2], Option<(u64, u64, u64)>);
    let mut marks: Vec<Mark> = Vec::new();
    let r = swarm::measure_real_time(&mut f, window, &mut |_| {
        marks.push((
            Instant::now(),
            [
                cpu_seconds(pa).unwrap_or(f64::NAN),
                cpu_seconds(pb).unwrap_or(f64::NAN),
            ],
            site.link_bytes(pb),
        ));
    });
    let exited = site.procs.exited();
    let r = match r {
        Ok(_) if !exited.is_empty() => Err(format!(
            "bridges exited during the run: {} (logs in {})",
            exited.join(", "),
            f.dir.display()
        )),
        r => r,
    };
    let on_b = f
        .vehicles
        .iter()
        .filter(|v| swarm::host_of(v, true) == 1)
        .count();
    f.finish(r.is_ok());
    let run = r?;
    let [(t0, c0, l0), (t1, c1, l1)] = marks[..] else {
        return Err("the window was not marked".into());
    };
    let (Some(l0), Some(l1)) = (l0, l1) else {
        return Err(format!(
            "cannot read host b's link counters from /proc/{pb}/net/dev (bridge b's namespace)"
        ));
    };
    let s = (t1 - t0).as_secs_f64();
    let bytes = (l1.0 + l1.1).saturating_sub(l0.0 + l0.1) as f64 / s;
    let cpu = [100.0 * (c1[0] - c0[0]) / s, 100.0 * (c1[1] - c0[1]) / s];
    let per = |x: f64| x / n.max(1) as f64;
    Ok(TwoHostRun {
        run,
        vehicles_on_b: on_b,
        link: LinkCost {
            bytes_per_s: bytes,
            bytes_per_s_per_vehicle: per(bytes),
            packets_per_s: l1.2.saturating_sub(l0.2) as f64 / s,
            bridge_cpu_pct: cpu,
            bridge_cpu_per_vehicle_pct: per(cpu[0] + cpu[1]),
        },
    })
}

/// Lockstep speed of `n` vehicles on two hosts (the processes unpinned, as `--cpus all`).
pub fn lockstep_two_hosts(env: &Env, n: usize, sim_s: f64) -> Result<LockstepResult, String> {
    let name = swarm::unique_swarm("bl");
    let mut site = Site::new(&name, &env.work.join(&name))?;
    site.start_bridges(&env.bins)?;
    let mut f = swarm::start_on(env, name, n, Clock::Lockstep, Some(&site.net))?;
    let r = swarm::measure_lockstep(&mut f, sim_s);
    f.finish(r.is_ok());
    r.map(|mut r| {
        r.cpus = "all".into();
        r
    })
}

// --- everything, and the report ----------------------------------------------------------------

/// What `echelon-bench bridge` measures.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// Timed round trips of each hop.
    pub messages: usize,
    /// Real-time swarm sizes measured (link, bridges' CPU, missed frames).
    pub vehicles: Vec<usize>,
    /// Window of each real-time run.
    pub window: Duration,
    /// Sizes the two-host scale tries, in order (empty: none).
    pub scale_sizes: Vec<usize>,
    /// Window of each scale run.
    pub scale_window: Duration,
    /// Lockstep swarm size (0: none).
    pub lockstep_vehicles: usize,
    /// Simulated seconds of each lockstep run.
    pub lockstep_sim_s: f64,
}

/// One hop's figure.
#[derive(Debug, Clone, Serialize)]
pub struct HopLine {
    /// What was measured.
    pub what: String,
    /// One way (half a round trip), µs.
    pub one_way_us: Summary,
}

/// Everything `echelon-bench bridge` measured.
#[derive(Debug, Clone, Default, Serialize)]
pub struct BridgeResults {
    /// The machine.
    pub machine: Machine,
    /// The command line.
    pub command: String,
    /// The hops: through the bridges, bare Zenoh, the bus on one host, the floor (last).
    pub hops: Vec<HopLine>,
    /// Real-time runs on two hosts.
    pub real_time: Vec<TwoHostRun>,
    /// The two-host scale's runs.
    pub scale: Vec<TwoHostRun>,
    /// The largest two-host swarm that held 50 Hz.
    pub largest_two_host_swarm: Option<usize>,
    /// Lockstep on one host (first) and on two.
    pub lockstep: Vec<LockstepResult>,
}

/// Runs everything of `cfg`; `say` gets a line as each part starts.
pub fn run_all(
    env: &Env,
    exe: &Path,
    cfg: &BridgeConfig,
    say: &mut dyn FnMut(String),
) -> Result<BridgeResults, String> {
    check_root()?;
    let mut r = BridgeResults {
        machine: crate::machine(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
        ..BridgeResults::default()
    };
    let cross = Placement {
        ping_cpu: 0,
        peer_cpu: 1,
    };
    say(format!(
        "hops: {} round trips each (bridges, bare Zenoh, bus, floor)",
        cfg.messages
    ));
    for (via, what) in [
        (Via::Bridge, "through the bridges, a to b and back"),
        (Via::Zenoh, "bare Zenoh pub/sub, a to b and back"),
    ] {
        r.hops.push(HopLine {
            what: what.into(),
            one_way_us: hop_across(env, exe, via, cfg.messages)?,
        });
    }
    // These two pin this process (what it starts after inherits it): last of the hops, then
    // unpinned.
    let bus = hop::run_one(exe, Transport::Bus, cross, cfg.messages);
    let floor = hop::run_one(exe, Transport::Futex, cross, cfg.messages);
    crate::procs::unpin().map_err(|e| format!("unpinning: {e}"))?;
    r.hops.push(HopLine {
        what: "echelon bus (iceoryx2), one host".into(),
        one_way_us: bus?,
    });
    r.hops.push(HopLine {
        what: "futex + shared memory (floor)".into(),
        one_way_us: floor?,
    });
    for &n in &cfg.vehicles {
        say(format!(
            "real time on two hosts, {n} vehicles, {:?}",
            cfg.window
        ));
        r.real_time.push(real_time_two_hosts(env, n, cfg.window)?);
    }
    if !cfg.scale_sizes.is_empty() {
        say(format!(
            "scale on two hosts, {:?} vehicles, {:?} each",
            cfg.scale_sizes, cfg.scale_window
        ));
        let (best, runs) = swarm::scale_by(
            &cfg.scale_sizes,
            |n| real_time_two_hosts(env, n, cfg.scale_window),
            |x| x.run.held_rate,
            |x| {
                say(format!(
                    "  {} vehicles: held 50 Hz: {}",
                    x.run.vehicles, x.run.held_rate
                ))
            },
        )?;
        r.largest_two_host_swarm = best;
        r.scale = runs;
    }
    if cfg.lockstep_vehicles > 0 {
        let n = cfg.lockstep_vehicles;
        say(format!(
            "lockstep, {n} vehicles, {} sim s, one host then two",
            cfg.lockstep_sim_s
        ));
        let all = echelon_runtime::placement::CpuPlacement::All;
        let mut one = swarm::lockstep(env, n, cfg.lockstep_sim_s, &all)?;
        one.cpus = "all".into();
        r.lockstep.push(one);
        r.lockstep
            .push(lockstep_two_hosts(env, n, cfg.lockstep_sim_s)?);
    }
    Ok(r)
}

fn us(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "-".into()
    }
}

/// The report: the hops with their ratio to the floor, the real-time runs, the scale and the
/// lockstep speeds.
pub fn table(r: &BridgeResults) -> String {
    let mut s = String::new();
    let m = &r.machine;
    let _ = writeln!(
        s,
        "machine: {}, {} vCPU, {:.1} GiB, Linux {}, {}",
        m.cpu_model, m.vcpus, m.mem_gib, m.kernel, m.date_utc
    );
    let floor = r.hops.last().map_or(f64::NAN, |h| h.one_way_us.p50);
    let _ = writeln!(
        s,
        "\none hop, a pose (160 B) out and a truth (176 B) back, one way = half the round trip, µs\n\
         (pinging process on vCPU 0, answering process on vCPU 1, bridges unpinned)\n"
    );
    let _ = writeln!(
        s,
        "| hop | n | p50 | p99 | p99.9 | max | p50 / floor p50 |\n|---|---:|---:|---:|---:|---:|---:|"
    );
    for h in &r.hops {
        let o = &h.one_way_us;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.1} |",
            h.what,
            o.n,
            us(o.p50),
            us(o.p99),
            us(o.p999),
            us(o.max),
            o.p50 / floor
        );
    }
    if !r.real_time.is_empty() || !r.scale.is_empty() {
        let _ = writeln!(
            s,
            "\nreal time on two hosts at 50 Hz (leaders and the mocap on a, followers on b): frame \
             (tick published on a) to command (followers on b), µs; the link (host b's end, \
             received + sent); the bridges' CPU, % of one vCPU\n"
        );
        let _ = writeln!(
            s,
            "| run | vehicles (on b) | window s | f2c p50 | f2c p99 | missing | late cmds | missed | late frames | held 50 Hz | link kB/s | link B/s per vehicle | packets/s | bridge a % | bridge b % | bridges % per vehicle | swarm CPU % |\n\
             |---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"
        );
        let rows = r
            .real_time
            .iter()
            .map(|x| ("real time", x))
            .chain(r.scale.iter().map(|x| ("scale", x)));
        for (what, x) in rows {
            let (q, l) = (&x.run, &x.link);
            let _ = writeln!(
                s,
                "| {what} | {} ({}) | {:.1} | {} | {} | {} | {} | {} | {} | {} | {:.1} | {:.0} | {:.0} | {:.1} | {:.1} | {:.2} | {:.1} |",
                q.vehicles,
                x.vehicles_on_b,
                q.window_s,
                us(q.frame_to_command_us.p50),
                us(q.frame_to_command_us.p99),
                q.missing_commands,
                q.late_commands,
                q.brain_frames_missed,
                q.brain_frames_late + q.late_mocap_frames,
                if q.held_rate { "yes" } else { "no" },
                l.bytes_per_s / 1e3,
                l.bytes_per_s_per_vehicle,
                l.packets_per_s,
                l.bridge_cpu_pct[0],
                l.bridge_cpu_pct[1],
                l.bridge_cpu_per_vehicle_pct,
                q.cost.cpu_total_pct
            );
        }
    }
    if !r.scale.is_empty() {
        match r.largest_two_host_swarm {
            Some(n) => {
                let _ = writeln!(s, "\nlargest two-host swarm at 50 Hz: {n} vehicles");
            }
            None => {
                let _ = writeln!(s, "\nlargest two-host swarm at 50 Hz: none of those tried");
            }
        }
    }
    if let [one, two] = &r.lockstep[..] {
        let _ = writeln!(
            s,
            "\nlockstep, {} vehicles, unpinned: one host {:.2} sim s per wall s ({:.1} sim s in {:.2} s), \
             two hosts {:.2} ({:.1} sim s in {:.2} s): two hosts at {:.2}× one",
            one.vehicles,
            one.speed,
            one.sim_s,
            one.wall_s,
            two.speed,
            two.sim_s,
            two.wall_s,
            two.speed / one.speed
        );
    }
    s
}
