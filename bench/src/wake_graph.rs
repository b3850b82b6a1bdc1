//! The swarm's wake graph with nothing else in it: what a process-per-vehicle design on this
//! machine costs before any bus, estimator or controller.
//!
//! The same processes as a real-time swarm of `N` vehicles, woken in the same order at the same
//! 50 Hz, but each wake-up is the floor's (a futex in a shared mapping, [`crate::shm`]) and the
//! work between them is a 160-byte copy:
//!
//! - one **mocap** process sleeps to an absolute deadline every 20 ms, stamps the frame, copies
//!   each vehicle's truth into its pose slot, and stores the frame number into, and futex-wakes,
//!   every brain's word: `N` wakes a frame, as the mocap emulator notifies `N` pose topics;
//! - `N` **brain** processes wait on their own word, copy the pose into their command slot
//!   (recording the frame's latency from the mocap's stamp, as `frame_to_command` does), and
//!   wake their plant process once it has all its airframes' commands of the frame;
//! - `ceil(N / M)` **plant** processes (`M` airframes each, as `plant-proc --vehicles`) wait on
//!   their word and copy each new command into their airframes' truth.
//!
//! So a vehicle-frame needs exactly the wake-ups [`crate::frame_cost`] counts, `1 + ceil(N/M)/N
//! + 1/N`, at a 50 Hz cadence, with caches and branch predictors as cold as 20 ms of other
//!   processes leave them. Its CPU (from `/proc/<pid>/schedstat`, ns on a CPU) per vehicle-frame is
//!   the cost of the graph itself, beside which the real swarm's vehicle-frame is measured; the
//!   hot futex handoff ([`crate::hop`]) is what a wake-up costs when nothing else runs between two.
//!
//! With `--touch-kb K`, each process also reads and writes `K` KiB of its own memory per wake-up
//! (a working set like a real process's), to show what the caches add.
//!
//! The children are this executable (`echelon-bench wake-graph-peer`), scheduled as the swarm's
//! processes are (`--priorities`); all are reaped, and the shared file removed, at the end, also
//! on an error.

use crate::frame_cost::wakeups_needed;
use crate::procs::{Procs, cpu_ns, machine_busy_pct, machine_jiffies};
use crate::shm::{SharedFile, futex_wait, futex_wake};
use crate::stats::{Summary, summarize};
use crate::swarm::{Env, RATE_HZ, mocap_lateness, unique_swarm};
use echelon_core::supervision::ProcessKind;
use echelon_messages::monotonic_ns;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// Bytes copied per pose and per command: one [`echelon_messages::Pose`].
const MSG: usize = std::mem::size_of::<echelon_messages::Pose>();
/// The header page: counters, flags and parameters.
const HEADER: usize = 4096;
/// Children that have mapped the file and wait (u32).
const H_READY: usize = 0;
/// Set to 1 by the bench when the children are to exit (u32).
const H_STOP: usize = 4;
/// Set to 1 by the bench when the mocap is to start its frames (u32, futex).
const H_GO: usize = 8;
/// The last frame the mocap published (u32, own cache line).
const H_FRAME: usize = 64;
/// Parameters: vehicles, airframes per plant process, frame capacity, KiB touched per wake-up,
/// the bench's pid.
const H_VEHICLES: usize = 128;
const H_PER_PLANT: usize = 132;
const H_FRAMES: usize = 136;
const H_TOUCH_KB: usize = 140;
const H_PARENT: usize = 144;
/// A vehicle's slot: its pose word and pose, its command word and command (own cache lines).
const SLOT: usize = 512;
const POSE_WORD: usize = 0;
const POSE_DATA: usize = 64;
const CMD_WORD: usize = 256;
const CMD_DATA: usize = 320;
/// A vehicle's truth (written by its plant, read by the mocap).
const TRUTH: usize = 256;
/// A plant process's word: commands it has been handed (u32, futex).
const PLANT: usize = 64;
/// A latency not recorded: the brain never saw that frame.
const NONE: u32 = u32::MAX;
/// How long a child waits at most before it looks at the stop flag again.
const POLL: Duration = Duration::from_millis(100);

/// Where everything lies in the shared file.
#[derive(Debug, Clone, Copy)]
struct Layout {
    vehicles: usize,
    per_plant: usize,
    /// Frames the mocap publishes at most (frame numbers 1..=frames).
    frames: usize,
    stamps: usize,
    slots: usize,
    truth: usize,
    plants: usize,
    latency: usize,
    len: usize,
}

impl Layout {
    fn new(vehicles: usize, per_plant: usize, frames: usize) -> Layout {
        let page = |x: usize| x.div_ceil(4096) * 4096;
        let stamps = HEADER;
        let slots = page(stamps + 8 * (frames + 1));
        let truth = slots + SLOT * vehicles;
        let plants = truth + TRUTH * vehicles;
        let latency = page(plants + PLANT * plant_processes(vehicles, per_plant));
        let len = page(latency + 4 * vehicles * (frames + 1));
        Layout {
            vehicles,
            per_plant,
            frames,
            stamps,
            slots,
            truth,
            plants,
            latency,
            len,
        }
    }
    fn of(f: &SharedFile) -> Result<Layout, String> {
        let get = |off| f.u32_at(off).load(Ordering::Acquire) as usize;
        let l = Layout::new(get(H_VEHICLES), get(H_PER_PLANT).max(1), get(H_FRAMES));
        if l.len != f.len() || l.vehicles == 0 {
            return Err(format!(
                "{}: {} bytes, not a wake graph's ({} vehicles, {} per plant, {} frames: {} bytes)",
                f.path().display(),
                f.len(),
                l.vehicles,
                l.per_plant,
                l.frames,
                l.len
            ));
        }
        Ok(l)
    }
    fn stamp(&self, k: usize) -> usize {
        self.stamps + 8 * k
    }
    fn slot(&self, i: usize) -> usize {
        self.slots + SLOT * i
    }
    fn truth(&self, i: usize) -> usize {
        self.truth + TRUTH * i
    }
    fn plant(&self, p: usize) -> usize {
        self.plants + PLANT * p
    }
    fn latency(&self, i: usize, k: usize) -> usize {
        self.latency + 4 * (i * (self.frames + 1) + k)
    }
    /// The vehicles plant process `p` hosts.
    fn airframes(&self, p: usize) -> std::ops::Range<usize> {
        let start = p * self.per_plant;
        start..(start + self.per_plant).min(self.vehicles)
    }
}

/// Plant processes for `vehicles` airframes, `per_plant` in each (the last may host fewer).
fn plant_processes(vehicles: usize, per_plant: usize) -> usize {
    vehicles.div_ceil(per_plant.max(1))
}

/// What to run.
#[derive(Debug, Clone, Copy)]
pub struct GraphConfig {
    /// Vehicles (brain processes).
    pub vehicles: usize,
    /// Airframes per plant process.
    pub per_plant: usize,
    /// The measured window, after a second of settling.
    pub window: Duration,
    /// KiB of its own memory each process reads and writes per wake-up.
    pub touch_kb: usize,
}

impl GraphConfig {
    /// The graph of a swarm of `vehicles` as `env` flies it (its airframes per plant process),
    /// measured for `window`, with no working set: the one beside that swarm's vehicle-frame.
    pub fn of_swarm(env: &Env, vehicles: usize, window: Duration) -> GraphConfig {
        GraphConfig {
            vehicles,
            per_plant: env.plants_per_process,
            window,
            touch_kb: 0,
        }
    }
}

/// One run of the wake graph.
#[derive(Debug, Clone, Default, Serialize)]
pub struct WakeGraphResult {
    /// Vehicles (brain processes).
    pub vehicles: usize,
    /// Airframes per plant process.
    pub plants_per_process: usize,
    /// KiB touched per wake-up.
    pub touch_kb: usize,
    /// Scheduling of the processes (`off`, `nice`, `fifo`).
    pub priorities: String,
    /// Length of the measured window, s.
    pub window_s: f64,
    /// Frames the mocap published in the window.
    pub frames: u64,
    /// CPU of every process over the window per vehicle-frame, µs.
    pub cpu_per_vehicle_frame_us: f64,
    /// Of it, the brains' (all brains' CPU / vehicle-frames), µs.
    pub brain_us: f64,
    /// Of it, the plants', µs.
    pub plant_us: f64,
    /// Of it, the mocap's, µs.
    pub mocap_us: f64,
    /// Wake-ups per vehicle-frame by design: 1 + ceil(N / M) / N + 1 / N.
    pub wakeups: f64,
    /// Voluntary context switches (waits that blocked) per vehicle-frame, measured.
    pub measured_wakeups: f64,
    /// Mocap stamp to the brain's command, over every vehicle and frame of the window, µs.
    pub frame_to_command_us: Summary,
    /// (vehicle, frame) pairs of the window without a command: the brain did not run between
    /// two frames.
    pub missing_commands: u64,
    /// Commands more than one period (20 ms) after their frame's stamp.
    pub late_commands: u64,
    /// Frames the mocap stamped more than half a period behind its schedule.
    pub late_mocap_frames: u64,
    /// Worst lateness of a frame against the mocap's schedule, ms.
    pub worst_mocap_lateness_ms: f64,
    /// The whole machine's busy share over the window, % of one vCPU.
    pub machine_busy_pct: f64,
    /// True when no command was missing or late and no frame was late.
    pub held_rate: bool,
}

/// Removes the shared file when dropped.
struct Unlink(PathBuf);

impl Drop for Unlink {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Runs the wake graph of `cfg` with the children `exe wake-graph-peer`, scheduled as `env`
/// says; their logs go to `<env.work>/<run>/` (removed after a clean run).
pub fn run(env: &Env, exe: &Path, cfg: &GraphConfig) -> Result<WakeGraphResult, String> {
    let n = cfg.vehicles;
    if n == 0 {
        return Err("a wake graph needs at least 1 vehicle".into());
    }
    let per_plant = cfg.per_plant.max(1);
    let settle = Duration::from_secs(1);
    // Frames for the settling, the window and 5 s of slack (a slow start-up of the bench).
    let frames = ((settle + cfg.window).as_secs_f64() * RATE_HZ).ceil() as usize + 250;
    let l = Layout::new(n, per_plant, frames);
    let tag = unique_swarm("echelon-bench-graph-");
    let path = PathBuf::from(format!("/dev/shm/{tag}"));
    let shm = SharedFile::create(&path, l.len)?;
    let _unlink = Unlink(path.clone());
    for (off, what, v) in [
        (H_VEHICLES, "vehicles", n),
        (H_PER_PLANT, "airframes per plant process", per_plant),
        (H_FRAMES, "frames (the window is too long)", frames),
        (H_TOUCH_KB, "--touch-kb", cfg.touch_kb),
        (H_PARENT, "the bench's pid", std::process::id() as usize),
    ] {
        let v = u32::try_from(v)
            .map_err(|_| format!("wake graph: {what} {v} is more than {}", u32::MAX))?;
        shm.u32_at(off).store(v, Ordering::Release);
    }
    shm.write(l.latency, &vec![0xff; l.len - l.latency]);
    let dir = env.work.join(&tag);
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;

    let plants = plant_processes(n, per_plant);
    let mut procs = Procs::new();
    let mut spawn = |role: &str, index: usize, kind: ProcessKind| {
        let label = format!("{role}-{index}");
        let args: Vec<String> = [
            "wake-graph-peer",
            "--shm",
            &path.display().to_string(),
            "--role",
            role,
            "--index",
            &index.to_string(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        procs
            .spawn_scheduled(
                &label,
                &[],
                &[],
                exe,
                &args,
                Some(&dir.join(format!("{label}.log"))),
                env.priorities.of(kind),
            )
            .map_err(|e| e.to_string())
    };
    let mocap = spawn("mocap", 0, ProcessKind::Mocap)?;
    let mut plant_pids = Vec::with_capacity(plants);
    for p in 0..plants {
        plant_pids.push(spawn("plant", p, ProcessKind::Plant)?);
    }
    let mut brain_pids = Vec::with_capacity(n);
    for i in 0..n {
        brain_pids.push(spawn("brain", i, ProcessKind::Brain)?);
    }
    let children = 1 + plants + n;
    let started = Instant::now();
    while (shm.u32_at(H_READY).load(Ordering::Acquire) as usize) < children {
        let exited = procs.exited();
        if !exited.is_empty() {
            return Err(format!(
                "wake graph: {} exited before the start (logs in {})",
                exited.join(", "),
                dir.display()
            ));
        }
        if started.elapsed() > Duration::from_secs(60 + n as u64 / 4) {
            return Err(format!(
                "wake graph: {} of {children} processes ready after {:.0} s (logs in {})",
                shm.u32_at(H_READY).load(Ordering::Acquire),
                started.elapsed().as_secs_f64(),
                dir.display()
            ));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    shm.u32_at(H_GO).store(1, Ordering::Release);
    futex_wake(shm.u32_at(H_GO), 1);
    std::thread::sleep(settle);

    let all: Vec<u32> = std::iter::once(mocap)
        .chain(plant_pids.iter().copied())
        .chain(brain_pids.iter().copied())
        .collect();
    let snapshot =
        |pids: &[u32]| -> Vec<u64> { pids.iter().map(|&p| cpu_ns(p).unwrap_or(0)).collect() };
    let switches = |pids: &[u32]| -> u64 {
        pids.iter()
            .map(|&p| crate::procs::context_switches(p).map_or(0, |s| s.0))
            .sum()
    };
    let k0 = shm.u32_at(H_FRAME).load(Ordering::Acquire) as usize;
    let cpu0 = snapshot(&all);
    let sw0 = switches(&all);
    let machine0 = machine_jiffies().unwrap_or((0, 0));
    let t0 = Instant::now();
    std::thread::sleep(cfg.window);
    let k1 = shm.u32_at(H_FRAME).load(Ordering::Acquire) as usize;
    let cpu1 = snapshot(&all);
    let sw1 = switches(&all);
    let machine1 = machine_jiffies().unwrap_or((0, 0));
    let window_s = t0.elapsed().as_secs_f64();

    // Stop: the flag, then a wake of every word a child may wait on.
    shm.u32_at(H_STOP).store(1, Ordering::Release);
    futex_wake(shm.u32_at(H_GO), i32::MAX);
    for p in 0..plants {
        futex_wake(shm.u32_at(l.plant(p)), i32::MAX);
    }
    for i in 0..n {
        futex_wake(shm.u32_at(l.slot(i) + POSE_WORD), i32::MAX);
    }
    let exited_cleanly = procs.wait_all(Duration::from_secs(10));
    let failed = procs.exited_with_failure();
    procs.stop_all(Duration::from_secs(2));
    if !exited_cleanly || !failed.is_empty() {
        return Err(format!(
            "wake graph: {} (logs in {})",
            if failed.is_empty() {
                "processes did not exit within 10 s of the stop".to_string()
            } else {
                format!("{} failed", failed.join(", "))
            },
            dir.display()
        ));
    }
    if k1 >= frames {
        return Err(format!(
            "wake graph: the mocap reached its last frame ({frames}) inside the window"
        ));
    }
    if k1 <= k0 {
        return Err(format!(
            "wake graph: no frame in the {window_s:.1} s window (logs in {})",
            dir.display()
        ));
    }

    // Frames k0+1..=k1 were published inside the window.
    let period_ns = (1e9 / RATE_HZ) as u64;
    let mut lat = Vec::with_capacity(n * (k1 - k0));
    let (mut missing, mut late) = (0u64, 0u64);
    for i in 0..n {
        for k in k0 + 1..=k1 {
            match shm.u32_at(l.latency(i, k)).load(Ordering::Acquire) {
                NONE => missing += 1,
                us => {
                    if u64::from(us) * 1000 > period_ns {
                        late += 1;
                    }
                    lat.push(f64::from(us));
                }
            }
        }
    }
    let (late_mocap, worst_mocap_lateness_ms) = mocap_lateness(
        (k0 + 1..=k1).map(|k| (k as u64, shm.u64_at(l.stamp(k)).load(Ordering::Acquire))),
        period_ns,
    );

    let delta = |range: std::ops::Range<usize>| -> f64 {
        range.map(|j| cpu1[j].saturating_sub(cpu0[j])).sum::<u64>() as f64 * 1e-3
    };
    let frames_in = (k1 - k0) as f64;
    let vehicle_frames = n as f64 * frames_in;
    let mocap_us = delta(0..1) / vehicle_frames;
    let plant_us = delta(1..1 + plants) / vehicle_frames;
    let brain_us = delta(1 + plants..all.len()) / vehicle_frames;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(WakeGraphResult {
        vehicles: n,
        plants_per_process: per_plant,
        touch_kb: cfg.touch_kb,
        priorities: format!("{:?}", env.priorities).to_lowercase(),
        window_s,
        frames: (k1 - k0) as u64,
        cpu_per_vehicle_frame_us: mocap_us + plant_us + brain_us,
        brain_us,
        plant_us,
        mocap_us,
        wakeups: wakeups_needed(n, per_plant),
        measured_wakeups: sw1.saturating_sub(sw0) as f64 / vehicle_frames,
        frame_to_command_us: summarize(&mut lat),
        missing_commands: missing,
        late_commands: late,
        late_mocap_frames: late_mocap,
        worst_mocap_lateness_ms,
        machine_busy_pct: machine_busy_pct(machine0, machine1),
        held_rate: missing == 0 && late == 0 && late_mocap == 0,
    })
}

/// One child of the wake graph (`echelon-bench wake-graph-peer`, started by [`run`]).
#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    /// The shared file (under /dev/shm) the bench made.
    #[arg(long)]
    pub shm: PathBuf,
    /// What this child is.
    #[arg(long, value_enum)]
    pub role: Role,
    /// Which brain or plant process (0 for the mocap).
    #[arg(long, default_value_t = 0)]
    pub index: usize,
}

/// A child's part in the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    /// Wakes every brain each frame.
    Mocap,
    /// Wakes its plant process.
    Brain,
    /// Woken by its brains.
    Plant,
}

/// The working set a child touches per wake-up.
struct Touch(Vec<u8>);

impl Touch {
    fn new(kb: usize) -> Touch {
        Touch(vec![1; kb * 1024])
    }
    /// Reads and writes one byte of every cache line.
    fn run(&mut self) {
        for b in self.0.iter_mut().step_by(64) {
            *b = std::hint::black_box(b.wrapping_add(1));
        }
    }
}

/// Sleeps until `CLOCK_MONOTONIC` reads `deadline_ns` (or a signal).
fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: clock_nanosleep with a valid timespec and no remainder out-pointer.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
}

/// Runs one child until the bench sets the stop flag; a child whose bench is gone (killed, so
/// that it could not set the flag) is killed with it.
pub fn peer(a: &PeerArgs) -> Result<(), String> {
    let shm = SharedFile::open(&a.shm)?;
    let l = Layout::of(&shm)?;
    // SAFETY: prctl(2) PR_SET_PDEATHSIG with a signal number; it only sets this process's
    // parent-death signal.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
    // The bench may have died before the call: then this process has another parent already.
    // SAFETY: getppid(2) has no arguments and cannot fail.
    let parent = unsafe { libc::getppid() } as u32;
    if parent != shm.u32_at(H_PARENT).load(Ordering::Acquire) {
        return Err(format!(
            "{}: the bench that made it is gone (this process's parent is {parent})",
            a.shm.display()
        ));
    }
    let touch = Touch::new(shm.u32_at(H_TOUCH_KB).load(Ordering::Acquire) as usize);
    let stop = || shm.u32_at(H_STOP).load(Ordering::Acquire) != 0;
    match a.role {
        Role::Mocap => mocap(&shm, &l, touch, &stop),
        Role::Brain if a.index < l.vehicles => brain(&shm, &l, a.index, touch, &stop),
        Role::Plant if a.index < plant_processes(l.vehicles, l.per_plant) => {
            plant(&shm, &l, a.index, touch, &stop)
        }
        r => Err(format!(
            "--index {}: no such {r:?} in a graph of {} vehicles, {} per plant process",
            a.index, l.vehicles, l.per_plant
        )),
    }
}

/// Waits until `word` no longer holds `seen` and returns what it holds, or `None` once the
/// bench has set the stop flag (looked at every [`POLL`] at least).
fn next_change(word: &AtomicU32, seen: u32, stop: &dyn Fn() -> bool) -> Option<u32> {
    loop {
        let v = word.load(Ordering::Acquire);
        if stop() {
            return None;
        }
        if v != seen {
            return Some(v);
        }
        futex_wait(word, seen, POLL);
    }
}

fn ready(shm: &SharedFile) {
    shm.u32_at(H_READY).fetch_add(1, Ordering::AcqRel);
}

fn mocap(
    shm: &SharedFile,
    l: &Layout,
    mut touch: Touch,
    stop: &dyn Fn() -> bool,
) -> Result<(), String> {
    ready(shm);
    let go = shm.u32_at(H_GO);
    if next_change(go, 0, stop).is_none() {
        return Ok(());
    }
    let period_ns = (1e9 / RATE_HZ) as u64;
    let frame_word = shm.u32_at(H_FRAME);
    let start = monotonic_ns();
    for k in 1..=l.frames {
        sleep_until(start + k as u64 * period_ns);
        if stop() {
            return Ok(());
        }
        shm.u64_at(l.stamp(k))
            .store(monotonic_ns(), Ordering::Release);
        touch.run();
        for i in 0..l.vehicles {
            let slot = l.slot(i);
            shm.copy(l.truth(i), slot + POSE_DATA, MSG);
            let word = shm.u32_at(slot + POSE_WORD);
            word.store(k as u32, Ordering::Release);
            futex_wake(word, 1);
        }
        frame_word.store(k as u32, Ordering::Release);
    }
    // Past the last frame: wait for the stop (the go word stays 1).
    let _ = next_change(go, 1, stop);
    Ok(())
}

fn brain(
    shm: &SharedFile,
    l: &Layout,
    i: usize,
    mut touch: Touch,
    stop: &dyn Fn() -> bool,
) -> Result<(), String> {
    let slot = l.slot(i);
    let word = shm.u32_at(slot + POSE_WORD);
    let cmd_word = shm.u32_at(slot + CMD_WORD);
    let p = i / l.per_plant;
    let plant_word = shm.u32_at(l.plant(p));
    let group = l.airframes(p).len() as u32;
    let mut pose = [0u8; MSG];
    let mut seen = 0u32;
    ready(shm);
    while let Some(k) = next_change(word, seen, stop) {
        seen = k;
        shm.read(slot + POSE_DATA, &mut pose);
        touch.run();
        shm.write(slot + CMD_DATA, &pose);
        cmd_word.store(k, Ordering::Release);
        let stamp = shm.u64_at(l.stamp(k as usize)).load(Ordering::Acquire);
        let us = (monotonic_ns().saturating_sub(stamp) / 1000).min(u64::from(NONE - 1)) as u32;
        shm.u32_at(l.latency(i, k as usize))
            .store(us, Ordering::Release);
        // The plant process is woken once it has every command of the frame.
        if (plant_word.fetch_add(1, Ordering::AcqRel) + 1).is_multiple_of(group) {
            futex_wake(plant_word, 1);
        }
    }
    Ok(())
}

fn plant(
    shm: &SharedFile,
    l: &Layout,
    p: usize,
    mut touch: Touch,
    stop: &dyn Fn() -> bool,
) -> Result<(), String> {
    let word = shm.u32_at(l.plant(p));
    let airframes = l.airframes(p);
    let mut done = vec![0u32; airframes.len()];
    let mut cmd = [0u8; MSG];
    let mut seen = 0u32;
    ready(shm);
    while let Some(c) = next_change(word, seen, stop) {
        seen = c;
        touch.run();
        for (j, i) in airframes.clone().enumerate() {
            let slot = l.slot(i);
            let k = shm.u32_at(slot + CMD_WORD).load(Ordering::Acquire);
            if k != done[j] {
                shm.read(slot + CMD_DATA, &mut cmd);
                shm.write(l.truth(i), &cmd);
                done[j] = k;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_keeps_every_region_apart_and_inside() {
        for (n, m) in [(1, 1), (7, 3), (256, 8)] {
            let l = Layout::new(n, m, 100);
            assert!(l.slots >= l.stamp(100) + 8);
            assert_eq!(l.truth, l.slot(n - 1) + SLOT);
            assert_eq!(l.plants, l.truth(n - 1) + TRUTH);
            assert!(l.latency >= l.plant(plant_processes(n, m) - 1) + PLANT);
            assert!(l.len >= l.latency(n - 1, 100) + 4);
            assert_eq!(l.len % 4096, 0);
            // every airframe in exactly one plant process
            let hosted: usize = (0..plant_processes(n, m))
                .map(|p| l.airframes(p).len())
                .sum();
            assert_eq!(hosted, n);
        }
        assert_eq!(Layout::new(7, 3, 10).airframes(2), 6..7);
    }
}
