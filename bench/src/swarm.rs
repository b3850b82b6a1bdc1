//! Whole swarms of the real binaries, started from a generated scenario: formations of a
//! leader and two followers (the remainder follow the first leader), one grid cell each.
//!
//! The bench process joins the swarm's bus as one more node and only polls (every
//! [`POLL`]): the clock's ticks, the measured brains' commands and every brain's status. It
//! never wakes on a notification, so it adds no wake-ups to the swarm; the subscriber queues
//! (64 samples, 1.28 s at 50 Hz) hold what arrives between polls.

use crate::procs::{
    Procs, context_switches, cpu_seconds, machine_busy_pct, machine_jiffies, memory_kib,
};
use crate::stats::{Summary, summarize};
use echelon_bus::{Bus, CLOCK_SOURCE, Subscriber, TopicKind};
use echelon_core::scenario::ClockMode;
use echelon_core::supervision::ProcessKind;
use echelon_messages::{Command, Status, Tick};
use echelon_runtime::placement::{self, CpuPlacement};
use echelon_runtime::priority::Priorities;
use echelon_tests::hosts::Net;
use serde::Serialize;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// How often the bench process drains its subscribers.
pub const POLL: Duration = Duration::from_millis(50);
/// The motion-capture rate of every generated scenario, Hz.
pub const RATE_HZ: f64 = 50.0;

/// One vehicle of a generated swarm.
#[derive(Debug, Clone)]
pub struct Vehicle {
    /// The vehicle's name in the scenario and on the bus (`l<i>`, `f<i>a`, `f<i>b`, `x<j>`).
    pub name: String,
    /// `None` for a leader.
    pub leader: Option<String>,
    /// A leader's followers (its `--wait-for`).
    pub followers: Vec<String>,
    /// Initial position (`initial_position_m`), NED, m; z = 0 puts it on the floor.
    pub position: [f64; 3],
    /// A follower's `d = [d_x d_y d_z]` of (7), (33) (`offset_m`), m; unused (zero) for a leader.
    pub offset: [f64; 3],
    /// A leader's lemniscate centre.
    pub center: [f64; 2],
}

/// `n` vehicles: `max(1, n / 3)` formations of a leader and two followers in a grid of 6 m
/// cells; the remainder (n mod 3) follow the first leader one above the other.
pub fn layout(n: usize) -> Vec<Vehicle> {
    let formations = (n / 3).max(1);
    let cols = (formations as f64).sqrt().ceil() as usize;
    let mut out: Vec<Vehicle> = Vec::with_capacity(n);
    for i in 0..formations {
        let (cx, cy) = ((i % cols) as f64 * 6.0, (i / cols) as f64 * 6.0);
        let l = format!("l{i}");
        out.push(Vehicle {
            name: l.clone(),
            leader: None,
            followers: Vec::new(),
            position: [cx - 1.0, cy + 0.48, 0.0],
            offset: [0.0; 3],
            center: [cx, cy],
        });
        let li = out.len() - 1;
        let members: &[(&str, [f64; 3], [f64; 3])] = &[
            ("a", [cx - 0.57, cy - 0.37, 0.0], [0.35, 0.35, -0.3]),
            ("b", [cx - 1.26, cy - 0.77, 0.0], [0.35, -0.35, -0.3]),
        ];
        for (tag, position, offset) in members {
            if out.len() >= n {
                break;
            }
            let f = format!("f{i}{tag}");
            out[li].followers.push(f.clone());
            out.push(Vehicle {
                name: f,
                leader: Some(l.clone()),
                followers: Vec::new(),
                position: *position,
                offset: *offset,
                center: [cx, cy],
            });
        }
    }
    let mut j = 0;
    while out.len() < n {
        let f = format!("x{j}");
        out[0].followers.push(f.clone());
        out.push(Vehicle {
            name: f,
            leader: Some("l0".into()),
            followers: Vec::new(),
            position: [0.5, 0.5 + 0.5 * j as f64, 0.0],
            offset: [0.35, 0.0, -0.6 - 0.25 * j as f64],
            center: [0.0, 0.0],
        });
        j += 1;
    }
    out
}

/// The scenario TOML of a generated swarm (Section 4's settings, `clock` "real_time" or
/// "lockstep").
pub fn scenario_toml(name: &str, vehicles: &[Vehicle], clock: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "name = \"{name}\"\nseed = 1\nduration_s = 60.0\nclock = \"{clock}\"\nplant_rate_hz = 1000.0\n\n\
         [mocap]\nrate_hz = {RATE_HZ:.1}\nmodel = {{ kind = \"pose\", position_sigma_m = 0.0005, attitude_sigma_rad = 0.0017 }}\n\n\
         [formation]\ntrigger_e_max_m = 0.1\nsettle_s = 20.0\n\n\
         [defaults]\nactuation = \"body_rate\"\nestimator = {{ kind = \"moving_average\", taps = 100 }}\n"
    );
    for v in vehicles {
        let p = v.position;
        let _ = writeln!(
            s,
            "[[vehicles]]\nname = \"{}\"\ninitial_position_m = [{:.3}, {:.3}, {:.3}]",
            v.name, p[0], p[1], p[2]
        );
        match &v.leader {
            None => {
                let _ = writeln!(
                    s,
                    "path = {{ kind = \"lemniscate73\", height_m = -1.6, rotation_rad = 0.7853981633974483, speed_mps = 0.5, center_m = [{:.3}, {:.3}] }}\n",
                    v.center[0], v.center[1]
                );
            }
            Some(l) => {
                let d = v.offset;
                let _ = writeln!(
                    s,
                    "leader = \"{l}\"\noffset_m = [{:.3}, {:.3}, {:.3}]\n",
                    d[0], d[1], d[2]
                );
            }
        }
    }
    s
}

/// Clock mode of a benchmark run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Clock {
    /// The mocap ticks at 50 Hz on the wall clock (`clock = "real_time"`).
    RealTime,
    /// The mocap is the clock master and runs as fast as the processes allow (`"lockstep"`).
    Lockstep,
}

impl Clock {
    fn flag(self) -> &'static str {
        match self {
            Self::RealTime => "real-time",
            Self::Lockstep => "lockstep",
        }
    }
    pub(crate) fn toml(self) -> &'static str {
        match self {
            Self::RealTime => "real_time",
            Self::Lockstep => "lockstep",
        }
    }
}

/// Where the binaries are and where logs go.
#[derive(Debug, Clone)]
pub struct Env {
    /// Directory holding the binaries a swarm starts (`mocap-emulator`, `plant-proc`,
    /// `leader-proc`, `follower-proc`).
    pub bins: PathBuf,
    /// Scenario and logs of every run go into `<work>/<swarm>/` (removed after a clean run).
    pub work: PathBuf,
    /// Airframes per `plant-proc` (`plant-proc --vehicles`, consecutive vehicles of one host);
    /// 1: one process per airframe, as `echelon run` starts them by default.
    pub plants_per_process: usize,
    /// Scheduling of the mocap, brains and plants (already resolved: `Fifo` only where
    /// permitted).
    pub priorities: Priorities,
}

/// CPU time and memory of a run's processes.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Cost {
    /// Processes started (mocap + plants + brains).
    pub processes: usize,
    /// CPU of all of them over the window, % of one vCPU (200 % is the whole machine).
    pub cpu_total_pct: f64,
    /// `cpu_total_pct` per vehicle.
    pub cpu_per_vehicle_pct: f64,
    /// CPU of the mocap process, % of one vCPU.
    pub cpu_mocap_pct: f64,
    /// CPU of one plant process (mean over the plant processes), % of one vCPU.
    pub cpu_plant_pct: f64,
    /// CPU of every plant process / vehicles (one airframe's share), % of one vCPU.
    pub cpu_plants_per_vehicle_pct: f64,
    /// CPU of every brain / vehicles, % of one vCPU.
    pub cpu_brains_per_vehicle_pct: f64,
    /// Voluntary context switches (waits that blocked: the wake-ups) of all the processes over
    /// the window, per second.
    pub voluntary_switches_per_s: f64,
    /// Involuntary context switches (preemptions) of all the processes, per second.
    pub involuntary_switches_per_s: f64,
    /// CPU of one leader brain (mean over the leaders), % of one vCPU.
    pub cpu_leader_pct: f64,
    /// CPU of one follower brain (mean over the followers), % of one vCPU; NaN if there is none.
    pub cpu_follower_pct: f64,
    /// The whole machine's busy share over the window, % of one vCPU (others' load included).
    pub machine_busy_pct: f64,
    /// Mean VmRSS (resident memory) per process kind, KiB: [mocap, plant, leader, follower].
    pub rss_kib: [u64; 4],
    /// Mean RssAnon (anonymous resident memory) per process kind, KiB: [mocap, plant, leader,
    /// follower].
    pub rss_anon_kib: [u64; 4],
    /// Mean RssShmem (resident shared memory, e.g. the bus's mappings) per process kind, KiB:
    /// [mocap, plant, leader, follower].
    pub rss_shmem_kib: [u64; 4],
    /// Number of the swarm's files in /dev/shm.
    pub shm_files: usize,
    /// Apparent size (sum of file lengths) of the swarm's files in /dev/shm, bytes.
    pub shm_bytes: u64,
    /// Allocated size (512-byte blocks × 512) of the swarm's files in /dev/shm, bytes.
    pub shm_allocated_bytes: u64,
}

/// A real-time run: mocap frame to command, and whether 50 Hz held.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RealTimeResult {
    /// Vehicles in the swarm.
    pub vehicles: usize,
    /// Airframes per plant process.
    pub plants_per_process: usize,
    /// Wall-clock length of the measuring window (after start-up and a second of settling), s.
    pub window_s: f64,
    /// Clock frames published in the window.
    pub frames: u64,
    /// Commands measured (followers; the leader when there is none).
    pub measured_vehicles: usize,
    /// Tick stamp (mocap publish) to Command stamp of the same frame, µs.
    pub frame_to_command_us: Summary,
    /// Frames of the window without a command from a measured brain.
    pub missing_commands: u64,
    /// Commands stamped more than one period (20 ms) after their frame's tick.
    pub late_commands: u64,
    /// Frames the mocap published more than half a period behind its schedule.
    pub late_mocap_frames: u64,
    /// Worst lateness of a frame against the mocap's schedule, ms.
    pub worst_mocap_lateness_ms: f64,
    /// Sum over brains of the window's increase in `Status::frames_missed`.
    pub brain_frames_missed: u64,
    /// Sum over brains of the window's increase in `Status::frames_late`.
    pub brain_frames_late: u64,
    /// True when every count above is zero.
    pub held_rate: bool,
    /// CPU time and memory of the swarm's processes over the window.
    pub cost: Cost,
}

/// A lockstep run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LockstepResult {
    /// Vehicles in the swarm.
    pub vehicles: usize,
    /// Airframes per plant process.
    pub plants_per_process: usize,
    /// Simulated time between the first and the last clock tick measured, s.
    pub sim_s: f64,
    /// Wall time between the same two ticks, from their wall-clock stamps, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub speed: f64,
    /// Plants the mocap dropped from its barrier (its log's "silent" lines).
    pub barrier_drops: usize,
    /// CPU time and memory of the swarm's processes; the CPU figures are rescaled to per
    /// simulated second (the memory and `machine_busy_pct` are not).
    pub cost: Cost,
    /// Where the processes ran: "all" (unpinned) or the CPU list they were pinned to.
    pub cpus: String,
}

static RUN: AtomicU32 = AtomicU32::new(0);

/// A swarm name unique to this process and run, starting with `tag`.
pub(crate) fn unique_swarm(tag: &str) -> String {
    format!(
        "{tag}{}x{}",
        std::process::id(),
        RUN.fetch_add(1, Ordering::Relaxed)
    )
}

/// Removes a swarm's namespace when dropped (after the processes are reaped).
struct Namespace(String);

impl Drop for Namespace {
    fn drop(&mut self) {
        let _ = echelon_bus::remove_swarm_namespace(&self.0);
    }
}

/// A started swarm: its processes, and the bench's own node on its bus. Dropping it (on an
/// error or a panic) reaps every process and then removes the namespace; [`Flight::finish`]
/// does the same and also removes the logs of a clean run.
pub(crate) struct Flight {
    /// The generated swarm.
    pub(crate) vehicles: Vec<Vehicle>,
    /// Scenario and logs of this run (`<work>/<swarm>/`).
    pub(crate) dir: PathBuf,
    // Drop order matters: ports, then the bench's node, then the processes, then the namespace.
    /// The clock's frames.
    pub(crate) ticks: Subscriber<Tick>,
    /// The measured brains' commands, with the vehicle's index.
    pub(crate) cmds: Vec<(usize, Subscriber<Command>)>,
    /// Every brain's status, in the order of `vehicles`.
    pub(crate) statuses: Vec<Subscriber<Status>>,
    /// The bench's own node on the swarm's bus of each host (one on one host).
    pub(crate) buses: Vec<Bus>,
    /// The swarm's processes: the mocap, then the plants, then the brains.
    pub(crate) procs: Procs,
    /// Airframes per plant process.
    pub(crate) plants_per_process: usize,
    /// On one host, the swarm's namespace (on two, the hosts' owner removes it).
    _namespace: Option<Namespace>,
}

/// The host a vehicle's plant and brain run on when a swarm spans two hosts: the leaders with
/// the mocap on the first host, every follower on the second (each follower across the link
/// from its leader). On one host, 0.
pub fn host_of(v: &Vehicle, two_hosts: bool) -> usize {
    usize::from(two_hosts && v.leader.is_some())
}

/// Writes the scenario of a generated swarm of `n` vehicles and starts its processes (mocap,
/// plants, brains), with the bench's own node and subscribers on its bus.
pub(crate) fn start(env: &Env, n: usize, clock: Clock) -> Result<Flight, String> {
    start_on(env, unique_swarm("bs"), n, clock, None)
}

/// [`start`] of swarm `swarm`, on this host or (`net`) on two hosts as [`host_of`] places the
/// vehicles, the mocap on the first. On two hosts the bench's node on each host subscribes to
/// what is published there only (the clock on the first, each brain's commands and status on
/// its own host), so that it adds nothing to what crosses the link; and the swarm's namespaces
/// are left to the owner of `net` to remove (after the bridges).
pub(crate) fn start_on(
    env: &Env,
    swarm: String,
    n: usize,
    clock: Clock,
    net: Option<&Net>,
) -> Result<Flight, String> {
    let namespace = net.is_none().then(|| Namespace(swarm.clone()));
    let dir = env.work.join(&swarm);
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let vehicles = layout(n);
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, scenario_toml(&swarm, &vehicles, clock.toml()))
        .map_err(|e| e.to_string())?;
    let buses = match net {
        None => vec![Bus::open(&swarm, "bench").map_err(|e| e.to_string())?],
        Some(net) => (0..2)
            .map(|h| net.bus(h, &swarm, "bench").map_err(|e| e.to_string()))
            .collect::<Result<Vec<_>, _>>()?,
    };
    let two = net.is_some();
    let ticks = buses[0]
        .subscriber::<Tick>(CLOCK_SOURCE, TopicKind::Frame)
        .map_err(|e| e.to_string())?;
    let any_follower = vehicles.iter().any(|v| v.leader.is_some());
    let mut cmds = Vec::new();
    let mut statuses = Vec::new();
    for (i, v) in vehicles.iter().enumerate() {
        let bus = &buses[host_of(v, two)];
        if v.leader.is_some() || !any_follower {
            cmds.push((
                i,
                bus.subscriber::<Command>(&v.name, TopicKind::Cmd)
                    .map_err(|e| e.to_string())?,
            ));
        }
        statuses.push(
            bus.subscriber::<Status>(&v.name, TopicKind::Status)
                .map_err(|e| e.to_string())?,
        );
    }
    let mut procs = Procs::new();
    let common = |extra: &[&str]| -> Vec<String> {
        let mut a = vec![
            "--swarm".to_string(),
            swarm.clone(),
            "--scenario".into(),
            scenario.display().to_string(),
            "--clock".into(),
            clock.flag().into(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let spawn = |procs: &mut Procs, host: usize, label: &str, bin: &str, args: Vec<String>| {
        let (wrapper, vars) = net.map(|n| n.on(host)).unwrap_or_default();
        let kind = match kind_of(label) {
            "mocap" => ProcessKind::Mocap,
            "plant" => ProcessKind::Plant,
            _ => ProcessKind::Brain,
        };
        procs
            .spawn_scheduled(
                label,
                &wrapper,
                &vars,
                &env.bins.join(bin),
                &args,
                Some(&dir.join(format!("{label}.log"))),
                env.priorities.of(kind),
            )
            .map(|_| ())
            .map_err(|e| e.to_string())
    };
    spawn(&mut procs, 0, "mocap", "mocap-emulator", common(&[]))?;
    for host in 0..=usize::from(two) {
        let here: Vec<&str> = vehicles
            .iter()
            .filter(|v| host_of(v, two) == host)
            .map(|v| v.name.as_str())
            .collect();
        for group in here.chunks(env.plants_per_process.max(1)) {
            let (label, args) = match group {
                [v] => (format!("plant-{v}"), common(&["--vehicle", v])),
                _ => (
                    format!("plant-{}+{}", group[0], group.len() - 1),
                    common(&["--vehicles", &group.join(",")]),
                ),
            };
            spawn(&mut procs, host, &label, "plant-proc", args)?;
        }
    }
    for v in &vehicles {
        let host = host_of(v, two);
        match &v.leader {
            None => {
                let wait_for = v.followers.join(",");
                spawn(
                    &mut procs,
                    host,
                    &format!("leader-{}", v.name),
                    "leader-proc",
                    common(&["--vehicle", &v.name, "--wait-for", &wait_for]),
                )?
            }
            Some(_) => spawn(
                &mut procs,
                host,
                &format!("follower-{}", v.name),
                "follower-proc",
                common(&["--vehicle", &v.name]),
            )?,
        }
    }
    Ok(Flight {
        vehicles,
        dir,
        ticks,
        cmds,
        statuses,
        buses,
        procs,
        plants_per_process: env.plants_per_process.max(1),
        _namespace: namespace,
    })
}

impl Flight {
    /// Waits until every measured brain has sent a command and every brain a status.
    pub(crate) fn wait_ready(&mut self, timeout: Duration) -> Result<(), String> {
        let start = Instant::now();
        let mut cmd_seen = vec![false; self.cmds.len()];
        let mut status_seen = vec![false; self.statuses.len()];
        loop {
            for (k, (_, s)) in self.cmds.iter_mut().enumerate() {
                if s.latest().is_some() {
                    cmd_seen[k] = true;
                }
            }
            // Ready = every brain has received its own pose, i.e. the mocap tracks every plant
            // (before that the mocap is still opening ports for the plants it discovered).
            for (k, s) in self.statuses.iter_mut().enumerate() {
                if s.latest().is_some_and(|st| st.frames_received > 0) {
                    status_seen[k] = true;
                }
            }
            let _ = self.ticks.latest();
            if cmd_seen.iter().all(|x| *x) && status_seen.iter().all(|x| *x) {
                return Ok(());
            }
            let exited = self.procs.exited();
            if !exited.is_empty() {
                return Err(format!(
                    "processes exited during start-up: {} (logs in {})",
                    exited.join(", "),
                    self.dir.display()
                ));
            }
            if start.elapsed() > timeout {
                let waiting = cmd_seen.iter().filter(|x| !**x).count()
                    + status_seen.iter().filter(|x| !**x).count();
                return Err(format!(
                    "{waiting} brains silent after {timeout:?} (logs in {})",
                    self.dir.display()
                ));
            }
            std::thread::sleep(POLL);
        }
    }

    fn cpu_snapshot(&self) -> Vec<(String, f64)> {
        self.procs
            .pids()
            .into_iter()
            .map(|(l, p)| (l, cpu_seconds(p).unwrap_or(f64::NAN)))
            .collect()
    }

    /// Every process's (voluntary, involuntary) context switches so far.
    fn switches_snapshot(&self) -> (u64, u64) {
        self.procs
            .pids()
            .into_iter()
            .filter_map(|(_, p)| context_switches(p))
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    }

    fn statuses_snapshot(&mut self, last: &mut [Option<Status>]) {
        for (k, s) in self.statuses.iter_mut().enumerate() {
            if let Some(st) = s.latest() {
                last[k] = Some(st);
            }
        }
    }

    fn cost(&self, before: &[(String, f64)], window_s: f64, machine0: (u64, u64)) -> Cost {
        let after = self.cpu_snapshot();
        let mut by_kind: HashMap<&str, (f64, usize)> = HashMap::new();
        let mut total = 0.0;
        for ((label, c0), (_, c1)) in before.iter().zip(&after) {
            let d = (c1 - c0).max(0.0);
            if d.is_finite() {
                total += d;
            }
            let e = by_kind.entry(kind_of(label)).or_default();
            e.0 += d;
            e.1 += 1;
        }
        let pct = |secs: f64| 100.0 * secs / window_s;
        let mean_pct = |k: &str| {
            by_kind
                .get(k)
                .map_or(f64::NAN, |(s, c)| pct(*s) / (*c).max(1) as f64)
        };
        let total_pct = |k: &str| by_kind.get(k).map_or(0.0, |(s, _)| pct(*s));
        let mut rss = [[0u64; 4]; 3];
        let mut counts = [0u64; 4];
        for (label, pid) in self.procs.pids() {
            let i = match kind_of(&label) {
                "mocap" => 0,
                "plant" => 1,
                "leader" => 2,
                _ => 3,
            };
            if let Some((a, b, c)) = memory_kib(pid) {
                rss[0][i] += a;
                rss[1][i] += b;
                rss[2][i] += c;
                counts[i] += 1;
            }
        }
        let mean = |r: [u64; 4]| {
            let mut o = [0u64; 4];
            for i in 0..4 {
                o[i] = r[i] / counts[i].max(1);
            }
            o
        };
        let machine1 = machine_jiffies().unwrap_or((0, 0));
        let (shm_files, shm_bytes, shm_allocated_bytes) = shm_footprint(self.buses[0].swarm());
        Cost {
            processes: after.len(),
            cpu_total_pct: pct(total),
            cpu_per_vehicle_pct: pct(total) / self.vehicles.len().max(1) as f64,
            cpu_mocap_pct: mean_pct("mocap"),
            cpu_plant_pct: mean_pct("plant"),
            cpu_plants_per_vehicle_pct: total_pct("plant") / self.vehicles.len().max(1) as f64,
            cpu_brains_per_vehicle_pct: (total_pct("leader") + total_pct("follower"))
                / self.vehicles.len().max(1) as f64,
            cpu_leader_pct: mean_pct("leader"),
            cpu_follower_pct: mean_pct("follower"),
            machine_busy_pct: machine_busy_pct(machine0, machine1),
            rss_kib: mean(rss[0]),
            rss_anon_kib: mean(rss[1]),
            rss_shmem_kib: mean(rss[2]),
            shm_files,
            shm_bytes,
            shm_allocated_bytes,
            // Set by the real-time measurement, over its own window.
            voluntary_switches_per_s: f64::NAN,
            involuntary_switches_per_s: f64::NAN,
        }
    }

    /// Stops and reaps every process, then removes the namespace (and the logs, if `clean`).
    pub(crate) fn finish(self, clean: bool) {
        let dir = self.dir.clone();
        let Flight {
            ticks,
            cmds,
            statuses,
            buses,
            mut procs,
            _namespace,
            ..
        } = self;
        drop((ticks, cmds, statuses));
        drop(buses);
        procs.stop_all(Duration::from_secs(5));
        drop(_namespace);
        if clean {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// The kind of a process from its label: `mocap`, `plant`, `leader` or `follower`.
pub(crate) fn kind_of(label: &str) -> &str {
    label.split('-').next().unwrap_or(label)
}

/// The swarm's files in /dev/shm: (count, apparent bytes, allocated bytes).
pub fn shm_footprint(swarm: &str) -> (usize, u64, u64) {
    use std::os::unix::fs::MetadataExt;
    let names = echelon_bus::shm_files_of(swarm).unwrap_or_default();
    let (mut len, mut alloc) = (0u64, 0u64);
    for n in &names {
        if let Ok(m) = std::fs::metadata(Path::new(echelon_bus::SHM_DIR).join(n)) {
            len += m.len();
            alloc += m.blocks() * 512;
        }
    }
    (names.len(), len, alloc)
}

/// How long a swarm of `n` vehicles may take to start.
pub(crate) fn ready_timeout(n: usize) -> Duration {
    Duration::from_secs(30) + Duration::from_millis(300 * n as u64)
}

/// Frames late against the mocap's schedule, and the worst lateness, ms, of the frames
/// `(number, stamp ns)`: at best frame k is stamped s0 + k T, so lateness is measured against
/// the earliest fit s0 = min(stamp_k - k T), and a frame is late when it is more than half a
/// period `period_ns` behind.
pub(crate) fn mocap_lateness(
    stamps: impl Iterator<Item = (u64, u64)> + Clone,
    period_ns: u64,
) -> (u64, f64) {
    let behind = |(k, s): (u64, u64)| s as i128 - k as i128 * period_ns as i128;
    let Some(base) = stamps.clone().map(behind).min() else {
        return (0, 0.0);
    };
    let lateness_ms = stamps.map(|f| (behind(f) - base) as f64 * 1e-6);
    lateness_ms.fold((0, 0.0), |(late, worst), ms| {
        (
            late + u64::from(ms > 0.5e-6 * period_ns as f64),
            f64::max(worst, ms),
        )
    })
}

/// Flies `n` vehicles in real time for `window` (after start-up and a second of settling) and
/// measures mocap frame to command and the cost.
pub fn real_time(env: &Env, n: usize, window: Duration) -> Result<RealTimeResult, String> {
    env.priorities.check(n)?;
    let mut f = start(env, n, Clock::RealTime)?;
    let r = measure_real_time(&mut f, window, &mut |_| {});
    f.finish(r.is_ok());
    r
}

/// Measures a started real-time swarm for `window`; `mark(false)` is called as the window
/// opens and `mark(true)` as it closes (for what the caller measures over the same window).
pub(crate) fn measure_real_time(
    f: &mut Flight,
    window: Duration,
    mark: &mut dyn FnMut(bool),
) -> Result<RealTimeResult, String> {
    f.wait_ready(ready_timeout(f.vehicles.len()))?;
    std::thread::sleep(Duration::from_secs(1));
    let period_ns = (1e9 / RATE_HZ) as u64;
    let mut s0 = vec![None; f.statuses.len()];
    f.statuses_snapshot(&mut s0);
    for (_, c) in &mut f.cmds {
        let _ = c.latest();
    }
    let _ = f.ticks.latest();
    let cpu0 = f.cpu_snapshot();
    let switches0 = f.switches_snapshot();
    let machine0 = machine_jiffies().unwrap_or((0, 0));
    mark(false);
    let t0 = Instant::now();
    let mut ticks: HashMap<u64, u64> = HashMap::new();
    let mut cmds: Vec<(usize, u64, u64)> = Vec::new();
    while t0.elapsed() < window {
        std::thread::sleep(POLL);
        f.ticks.drain(|t| {
            ticks.insert(t.frame, t.stamp_wall_ns);
        });
        for (k, (_, c)) in f.cmds.iter_mut().enumerate() {
            c.drain(|m| cmds.push((k, m.frame, m.stamp_wall_ns)));
        }
    }
    let window_s = t0.elapsed().as_secs_f64();
    mark(true);
    // commands for the last frames may still be on their way
    std::thread::sleep(POLL);
    for (k, (_, c)) in f.cmds.iter_mut().enumerate() {
        c.drain(|m| cmds.push((k, m.frame, m.stamp_wall_ns)));
    }
    let mut cost = f.cost(&cpu0, window_s, machine0);
    let switches1 = f.switches_snapshot();
    cost.voluntary_switches_per_s = switches1.0.saturating_sub(switches0.0) as f64 / window_s;
    cost.involuntary_switches_per_s = switches1.1.saturating_sub(switches0.1) as f64 / window_s;
    let mut s1 = vec![None; f.statuses.len()];
    f.statuses_snapshot(&mut s1);
    let exited = f.procs.exited();
    if !exited.is_empty() {
        return Err(format!(
            "processes exited during the run: {} (logs in {})",
            exited.join(", "),
            f.dir.display()
        ));
    }

    let (Some(&first), Some(&last)) = (ticks.keys().min(), ticks.keys().max()) else {
        return Err("no clock frame during the window".into());
    };
    // Frames [first, last - 1] must each have a command from every measured brain.
    let mut got: HashMap<(usize, u64), u64> = HashMap::new();
    for (k, frame, stamp) in cmds {
        got.entry((k, frame)).or_insert(stamp);
    }
    let mut lat = Vec::new();
    let (mut missing, mut late) = (0u64, 0u64);
    for frame in first..last {
        let Some(&tick) = ticks.get(&frame) else {
            continue;
        };
        for k in 0..f.cmds.len() {
            match got.get(&(k, frame)) {
                Some(&stamp) => {
                    let d = stamp.saturating_sub(tick);
                    if d > period_ns {
                        late += 1;
                    }
                    lat.push(d as f64 * 1e-3);
                }
                None => missing += 1,
            }
        }
    }
    let (late_mocap, worst) = mocap_lateness(ticks.iter().map(|(&k, &s)| (k, s)), period_ns);
    let (mut bm, mut bl) = (0u64, 0u64);
    for (a, b) in s0.iter().zip(&s1) {
        if let (Some(a), Some(b)) = (a, b) {
            bm += b.frames_missed.saturating_sub(a.frames_missed);
            bl += b.frames_late.saturating_sub(a.frames_late);
        }
    }
    Ok(RealTimeResult {
        vehicles: f.vehicles.len(),
        plants_per_process: f.plants_per_process,
        window_s,
        frames: last - first + 1,
        measured_vehicles: f.cmds.len(),
        frame_to_command_us: summarize(&mut lat),
        missing_commands: missing,
        late_commands: late,
        late_mocap_frames: late_mocap,
        worst_mocap_lateness_ms: worst,
        brain_frames_missed: bm,
        brain_frames_late: bl,
        held_rate: missing == 0 && late == 0 && late_mocap == 0 && bm == 0 && bl == 0,
        cost,
    })
}

/// Flies `n` vehicles in lockstep for `sim_s` simulated seconds (after start-up) and measures
/// simulated seconds per wall second from the clock's own stamps.
/// Lockstep speed of `n` vehicles whose processes run where `placement` says (as `echelon run
/// --cpus` places them: this process pins itself before it starts them, and unpins after).
pub fn lockstep(
    env: &Env,
    n: usize,
    sim_s: f64,
    placement: &CpuPlacement,
) -> Result<LockstepResult, String> {
    let before = placement::allowed_cpus();
    let pinned = placement.resolve(ClockMode::Lockstep, n);
    if let Some(cpus) = &pinned {
        placement::pin(cpus).map_err(|e| format!("pinning to {cpus:?}: {e}"))?;
    }
    // As `echelon run`, never SCHED_FIFO in lockstep (it would take the machine): nice instead.
    let env = &Env {
        priorities: match env.priorities {
            Priorities::Fifo => Priorities::Nice,
            p => p,
        },
        ..env.clone()
    };
    let started = start(env, n, Clock::Lockstep);
    let r = started.and_then(|mut f| {
        let r = measure_lockstep(&mut f, sim_s);
        f.finish(r.is_ok());
        r
    });
    if pinned.is_some() {
        placement::pin(&before).map_err(|e| format!("unpinning: {e}"))?;
    }
    r.map(|mut r| {
        r.cpus = pinned.map_or("all".into(), |c| {
            c.iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(",")
        });
        r
    })
}

/// Measures a started lockstep swarm over `sim_s` simulated seconds.
pub(crate) fn measure_lockstep(f: &mut Flight, sim_s: f64) -> Result<LockstepResult, String> {
    f.wait_ready(ready_timeout(f.vehicles.len()))?;
    let first = loop {
        std::thread::sleep(POLL);
        if let Some(t) = f.ticks.latest() {
            break t;
        }
    };
    let cpu0 = f.cpu_snapshot();
    let machine0 = machine_jiffies().unwrap_or((0, 0));
    let w0 = Instant::now();
    let timeout = Duration::from_secs_f64(60.0 + 10.0 * sim_s);
    let mut last = first;
    while last.time_s - first.time_s < sim_s {
        std::thread::sleep(Duration::from_millis(5));
        if let Some(t) = f.ticks.latest() {
            last = t;
        }
        if w0.elapsed() > timeout {
            return Err(format!(
                "lockstep: only {:.1} of {sim_s} s simulated in {timeout:?}",
                last.time_s - first.time_s
            ));
        }
    }
    let wall_s = (last.stamp_wall_ns - first.stamp_wall_ns) as f64 * 1e-9;
    let sim = last.time_s - first.time_s;
    let mut cost = f.cost(&cpu0, w0.elapsed().as_secs_f64(), machine0);
    // in lockstep, CPU is per simulated second: rescale from per wall second
    let k = w0.elapsed().as_secs_f64() / sim;
    cost.cpu_total_pct *= k;
    cost.cpu_per_vehicle_pct *= k;
    cost.cpu_mocap_pct *= k;
    cost.cpu_plant_pct *= k;
    cost.cpu_plants_per_vehicle_pct *= k;
    cost.cpu_brains_per_vehicle_pct *= k;
    cost.cpu_leader_pct *= k;
    cost.cpu_follower_pct *= k;
    let log = std::fs::read_to_string(f.dir.join("mocap.log")).unwrap_or_default();
    Ok(LockstepResult {
        vehicles: f.vehicles.len(),
        plants_per_process: f.plants_per_process,
        sim_s: sim,
        wall_s,
        speed: sim / wall_s,
        barrier_drops: log.matches("silent").count(),
        cost,
        cpus: String::new(),
    })
}

/// The largest of `sizes` that holds 50 Hz for `window`, tried in order: going up, the first
/// failure after a success ends it; going down, the first success after a failure.
pub fn scale(
    env: &Env,
    sizes: &[usize],
    window: Duration,
    progress: impl FnMut(&RealTimeResult),
) -> Result<(Option<usize>, Vec<RealTimeResult>), String> {
    scale_by(
        sizes,
        |n| real_time(env, n, window),
        |r| r.held_rate,
        progress,
    )
}

/// [`scale`] with the run of one size (`run`) and its verdict (`held`) given: the largest of
/// `sizes` whose run held, tried in order with the same stopping rule. A size that fails to run
/// after others ran ends the search with those (said on stderr); a first size that fails is the
/// error.
pub fn scale_by<R>(
    sizes: &[usize],
    mut run: impl FnMut(usize) -> Result<R, String>,
    held: impl Fn(&R) -> bool,
    mut progress: impl FnMut(&R),
) -> Result<(Option<usize>, Vec<R>), String> {
    let mut runs: Vec<R> = Vec::new();
    let mut best = None;
    for &n in sizes {
        let r = match run(n) {
            Ok(r) => r,
            Err(e) if runs.is_empty() => return Err(e),
            Err(e) => {
                // The sizes already measured stay; this one failed to run, which ends it.
                echelon_runtime::say!("echelon-bench: scale: {n} vehicles did not run: {e}");
                break;
            }
        };
        progress(&r);
        let ok = held(&r);
        let failed_before = runs.iter().any(|r| !held(r));
        runs.push(r);
        if ok {
            best = Some(best.map_or(n, |b: usize| b.max(n)));
            if failed_before {
                break; // going down from a failure: the first success is the answer
            }
        } else if best.is_some() {
            break; // going up: the first failure ends it
        }
    }
    Ok((best, runs))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_size_that_fails_to_run_keeps_the_sizes_before_it() {
        let run = |n: usize| if n == 3 { Err("no".to_string()) } else { Ok(n) };
        let (best, runs) = scale_by(&[1, 2, 3], run, |_| true, |_| {}).expect("two ran");
        assert_eq!((best, runs), (Some(2), vec![1, 2]));
        assert_eq!(
            scale_by(&[3, 1], run, |_| true, |_| {}),
            Err("no".to_string())
        );
    }

    #[test]
    fn layouts() {
        for n in [1, 2, 3, 4, 5, 16, 64, 256] {
            let v = layout(n);
            assert_eq!(v.len(), n);
            let leaders = v.iter().filter(|x| x.leader.is_none()).count();
            assert_eq!(leaders, (n / 3).max(1));
            let s = scenario_toml("t", &v, "real_time");
            let sc = echelon_core::scenario::Scenario::parse(&s, None);
            let checked = sc.as_ref().map(|sc| sc.validate());
            assert!(matches!(checked, Ok(Ok(_))), "{n}: {checked:?}");
        }
    }
}
