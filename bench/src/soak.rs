//! Soak: a real-time swarm flown for a long time (30 minutes by default) and sampled at a fixed
//! interval, to find what grows: every process's memory (VmRSS and its anonymous, file and
//! shared parts), threads and open file descriptors; the swarm's files in /dev/shm and in its
//! iceoryx2 root folder; the brains' missed and late frames; the machine's load.
//!
//! It writes `processes.csv` (one row per sample and process, the bench's own process
//! included), `swarm.csv` (one row per sample: totals, files, load), `soak.png` and
//! `verdict.txt` (the table [`verdict_table`] prints). The growth of a process is measured from
//! the baseline sample (minute 1 by default: start-up, the mocap adopting ports and the first
//! touch of every shared page are over by then) to the end.
//!
//! Every process is reaped at the end, also on an error or a signal (the [`Flight`] guard), and
//! the swarm's namespace is removed; what is left behind in /dev/shm or the root folder is
//! reported as a leak.

use crate::procs::{cpu_seconds, dir_footprint, loadavg, machine_jiffies, mem_status, open_fds};
use crate::swarm::{self, Clock, Env, Flight, kind_of, shm_footprint};
use echelon_messages::Status;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How often the soak drains the brains' statuses and the clock, and looks at the stop flag.
const POLL: Duration = Duration::from_millis(250);
/// The growth target of a process's RSS after the baseline sample, %.
pub const TARGET_GROWTH_PCT: f64 = 1.0;

/// What to fly and how to sample it.
#[derive(Debug, Clone)]
pub struct SoakConfig {
    /// Vehicles (two processes each, plus the mocap).
    pub vehicles: usize,
    /// How long to fly after start-up.
    pub duration: Duration,
    /// Time between two samples; the first is taken when the swarm is ready.
    pub every: Duration,
    /// Growth is measured from the first sample at or after this time (minute 1).
    pub baseline: Duration,
}

impl SoakConfig {
    /// Checks the numbers: at least one vehicle, a positive interval, and at least one sample
    /// after the baseline.
    pub fn validate(&self) -> Result<(), String> {
        if self.vehicles == 0 {
            return Err("soak: vehicles must be at least 1".into());
        }
        if self.every.is_zero() {
            return Err("soak: --every-s must be positive".into());
        }
        let base = baseline_sample(self.every, self.baseline);
        if self.samples() <= base + 1 {
            return Err(format!(
                "soak: --minutes {} leaves no sample after the baseline at {} s (sample {base}, every {} s): fly longer or sample more often",
                self.duration.as_secs_f64() / 60.0,
                self.baseline.as_secs_f64(),
                self.every.as_secs_f64()
            ));
        }
        Ok(())
    }

    /// Samples taken: at 0, `every`, 2 `every`, ... up to `duration`.
    pub fn samples(&self) -> usize {
        (self.duration.as_secs_f64() / self.every.as_secs_f64() + 1e-9).floor() as usize + 1
    }
}

/// The index of the baseline sample: the first one scheduled at or after `baseline`.
pub fn baseline_sample(every: Duration, baseline: Duration) -> usize {
    (baseline.as_secs_f64() / every.as_secs_f64() - 1e-9)
        .ceil()
        .max(0.0) as usize
}

/// A brain's counters from its latest status (`Status`, cumulative since it started).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BrainCounts {
    /// Poses accepted.
    pub frames_received: u64,
    /// Frames for which no pose arrived.
    pub frames_missed: u64,
    /// Poses that arrived too late for their frame.
    pub frames_late: u64,
    /// `Status::state` as a byte.
    pub state: u8,
}

/// One process at one sample.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ProcRow {
    /// Sample index (0 when the swarm is ready).
    pub sample: usize,
    /// Wall time since the swarm was ready, s.
    pub t_s: f64,
    /// Process label: `mocap`, `plant-<vehicle>`, `leader-<vehicle>`, `follower-<vehicle>`,
    /// `bench` (this process, a node on the swarm's bus).
    pub label: String,
    /// `mocap`, `plant`, `leader`, `follower` or `bench`.
    pub kind: String,
    /// Process id.
    pub pid: u32,
    /// False when the process was gone (its figures are then 0).
    pub alive: bool,
    /// VmRSS, KiB.
    pub rss_kib: u64,
    /// RssAnon, KiB.
    pub anon_kib: u64,
    /// RssFile, KiB.
    pub file_kib: u64,
    /// RssShmem, KiB.
    pub shmem_kib: u64,
    /// Threads.
    pub threads: u64,
    /// Open file descriptors.
    pub fds: usize,
    /// CPU time so far (user + system), s.
    pub cpu_s: f64,
    /// A brain's counters (`None` for other processes, or before its first status).
    pub brain: Option<BrainCounts>,
}

/// The swarm at one sample.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SwarmRow {
    /// Sample index.
    pub sample: usize,
    /// Wall time since the swarm was ready, s.
    pub t_s: f64,
    /// `/proc/loadavg`: 1, 5 and 15 minutes.
    pub load: [f64; 3],
    /// The whole machine's busy share since the previous sample, % of one vCPU (others' work
    /// included; 200 % is the whole 2-vCPU machine). NaN at sample 0.
    pub machine_busy_pct: f64,
    /// The swarm's processes' CPU since the previous sample, % of one vCPU. NaN at sample 0.
    pub swarm_cpu_pct: f64,
    /// The clock's frames per second since the previous sample (50 when the mocap keeps up).
    /// NaN at sample 0.
    pub frame_rate_hz: f64,
    /// The latest clock frame number seen.
    pub mocap_frame: u64,
    /// Swarm processes alive (the bench excluded).
    pub alive: usize,
    /// Sum of VmRSS of the swarm's processes, KiB.
    pub rss_kib: u64,
    /// Sum of open file descriptors of the swarm's processes.
    pub fds: usize,
    /// The swarm's files in /dev/shm.
    pub shm_files: usize,
    /// Their apparent size, bytes.
    pub shm_bytes: u64,
    /// Their allocated size, bytes.
    pub shm_allocated_bytes: u64,
    /// Files (and sockets) under the swarm's iceoryx2 root folder.
    pub root_files: usize,
    /// Their apparent size, bytes.
    pub root_bytes: u64,
    /// Size of the processes' logs, bytes.
    pub log_bytes: u64,
    /// Sum over brains of `Status::frames_received`.
    pub frames_received: u64,
    /// Sum over brains of `Status::frames_missed`.
    pub frames_missed: u64,
    /// Sum over brains of `Status::frames_late`.
    pub frames_late: u64,
}

/// The header of `processes.csv`.
pub const PROC_CSV_HEADER: &str = "sample,t_s,label,kind,pid,alive,rss_kib,anon_kib,file_kib,shmem_kib,threads,fds,cpu_s,frames_received,frames_missed,frames_late,state";

/// The header of `swarm.csv`.
pub const SWARM_CSV_HEADER: &str = "sample,t_s,load1,load5,load15,machine_busy_pct,swarm_cpu_pct,frame_rate_hz,mocap_frame,alive,rss_kib,fds,shm_files,shm_bytes,shm_allocated_bytes,root_files,root_bytes,log_bytes,frames_received,frames_missed,frames_late";

/// A float for a CSV cell: fixed decimals, empty when not finite.
fn cell(x: f64, decimals: usize) -> String {
    if x.is_finite() {
        format!("{x:.decimals$}")
    } else {
        String::new()
    }
}

impl ProcRow {
    /// The row of `processes.csv` (brain columns empty for other processes).
    pub fn csv(&self) -> String {
        let b = self.brain.map_or_else(
            || ",,,".to_string(),
            |b| {
                let state = echelon_core::brain_state::BrainState::try_from(b.state)
                    .map_or_else(|_| format!("{}", b.state), |s| s.as_str().to_string());
                format!(
                    "{},{},{},{state}",
                    b.frames_received, b.frames_missed, b.frames_late
                )
            },
        );
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{b}",
            self.sample,
            cell(self.t_s, 1),
            self.label,
            self.kind,
            self.pid,
            u8::from(self.alive),
            self.rss_kib,
            self.anon_kib,
            self.file_kib,
            self.shmem_kib,
            self.threads,
            self.fds,
            cell(self.cpu_s, 2),
        )
    }
}

impl SwarmRow {
    /// The row of `swarm.csv`.
    pub fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.sample,
            cell(self.t_s, 1),
            cell(self.load[0], 2),
            cell(self.load[1], 2),
            cell(self.load[2], 2),
            cell(self.machine_busy_pct, 1),
            cell(self.swarm_cpu_pct, 1),
            cell(self.frame_rate_hz, 2),
            self.mocap_frame,
            self.alive,
            self.rss_kib,
            self.fds,
            self.shm_files,
            self.shm_bytes,
            self.shm_allocated_bytes,
            self.root_files,
            self.root_bytes,
            self.log_bytes,
            self.frames_received,
            self.frames_missed,
            self.frames_late,
        )
    }
}

/// `processes.csv` as text.
pub fn procs_csv(rows: &[ProcRow]) -> String {
    let mut s = format!("{PROC_CSV_HEADER}\n");
    for r in rows {
        s.push_str(&r.csv());
        s.push('\n');
    }
    s
}

/// `swarm.csv` as text.
pub fn swarm_csv(rows: &[SwarmRow]) -> String {
    let mut s = format!("{SWARM_CSV_HEADER}\n");
    for r in rows {
        s.push_str(&r.csv());
        s.push('\n');
    }
    s
}

/// The cells of one CSV line of `what` (`file`, line `n`), checked against `header`'s count.
fn cells<'a>(line: &'a str, header: &str, file: &str, n: usize) -> Result<Vec<&'a str>, String> {
    let c: Vec<&str> = line.split(',').collect();
    let want = header.split(',').count();
    if c.len() != want {
        return Err(format!(
            "{file} line {n}: {} cells, expected {want} ({header})",
            c.len()
        ));
    }
    Ok(c)
}

/// Parses cell `i` of a row (empty float cells are NaN).
fn parse_cell<T: std::str::FromStr>(
    c: &[&str],
    i: usize,
    header: &str,
    file: &str,
    n: usize,
) -> Result<T, String> {
    c[i].parse().map_err(|_| {
        format!(
            "{file} line {n}: column {} = {:?} is not a number",
            header.split(',').nth(i).unwrap_or("?"),
            c[i]
        )
    })
}

fn parse_float(c: &[&str], i: usize, header: &str, file: &str, n: usize) -> Result<f64, String> {
    if c[i].is_empty() {
        Ok(f64::NAN)
    } else {
        parse_cell(c, i, header, file, n)
    }
}

/// Reads back `processes.csv` (as [`procs_csv`] writes it).
pub fn parse_procs_csv(text: &str) -> Result<Vec<ProcRow>, String> {
    const FILE: &str = "processes.csv";
    let h = PROC_CSV_HEADER;
    let mut lines = text.lines();
    if lines.next() != Some(h) {
        return Err(format!("{FILE} line 1: expected the header {h}"));
    }
    let mut out = Vec::new();
    for (k, line) in lines.enumerate().filter(|(_, l)| !l.is_empty()) {
        let n = k + 2;
        let c = cells(line, h, FILE, n)?;
        let u = |i: usize| parse_cell::<u64>(&c, i, h, FILE, n);
        let brain = if c[13].is_empty() {
            None
        } else {
            let state = (0..=u8::MAX)
                .find(|b| {
                    echelon_core::brain_state::BrainState::try_from(*b)
                        .is_ok_and(|s| s.as_str() == c[16])
                })
                .map_or_else(|| parse_cell::<u8>(&c, 16, h, FILE, n), Ok)?;
            Some(BrainCounts {
                frames_received: u(13)?,
                frames_missed: u(14)?,
                frames_late: u(15)?,
                state,
            })
        };
        out.push(ProcRow {
            sample: parse_cell(&c, 0, h, FILE, n)?,
            t_s: parse_float(&c, 1, h, FILE, n)?,
            label: c[2].to_string(),
            kind: c[3].to_string(),
            pid: parse_cell(&c, 4, h, FILE, n)?,
            alive: c[5] == "1",
            rss_kib: u(6)?,
            anon_kib: u(7)?,
            file_kib: u(8)?,
            shmem_kib: u(9)?,
            threads: u(10)?,
            fds: parse_cell(&c, 11, h, FILE, n)?,
            cpu_s: parse_float(&c, 12, h, FILE, n)?,
            brain,
        });
    }
    Ok(out)
}

/// Reads back `swarm.csv` (as [`swarm_csv`] writes it).
pub fn parse_swarm_csv(text: &str) -> Result<Vec<SwarmRow>, String> {
    const FILE: &str = "swarm.csv";
    let h = SWARM_CSV_HEADER;
    let mut lines = text.lines();
    if lines.next() != Some(h) {
        return Err(format!("{FILE} line 1: expected the header {h}"));
    }
    let mut out = Vec::new();
    for (k, line) in lines.enumerate().filter(|(_, l)| !l.is_empty()) {
        let n = k + 2;
        let c = cells(line, h, FILE, n)?;
        let f = |i: usize| parse_float(&c, i, h, FILE, n);
        let u = |i: usize| parse_cell::<u64>(&c, i, h, FILE, n);
        let z = |i: usize| parse_cell::<usize>(&c, i, h, FILE, n);
        out.push(SwarmRow {
            sample: z(0)?,
            t_s: f(1)?,
            load: [f(2)?, f(3)?, f(4)?],
            machine_busy_pct: f(5)?,
            swarm_cpu_pct: f(6)?,
            frame_rate_hz: f(7)?,
            mocap_frame: u(8)?,
            alive: z(9)?,
            rss_kib: u(10)?,
            fds: z(11)?,
            shm_files: z(12)?,
            shm_bytes: u(13)?,
            shm_allocated_bytes: u(14)?,
            root_files: z(15)?,
            root_bytes: u(16)?,
            log_bytes: u(17)?,
            frames_received: u(18)?,
            frames_missed: u(19)?,
            frames_late: u(20)?,
        });
    }
    Ok(out)
}

/// A soak read back from the `processes.csv` and `swarm.csv` in `dir`, its baseline the first
/// sample at or after `baseline` (to redraw the figure or recompute the verdict).
pub fn load(dir: &Path, baseline: Duration) -> Result<SoakResult, String> {
    let read = |name: &str| {
        let p = dir.join(name);
        std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))
    };
    let procs = parse_procs_csv(&read("processes.csv")?)?;
    let swarm_rows = parse_swarm_csv(&read("swarm.csv")?)?;
    let base = swarm_rows
        .iter()
        .find(|r| r.t_s + 0.5 >= baseline.as_secs_f64())
        .map(|r| r.sample)
        .ok_or_else(|| {
            format!(
                "{}: no sample at or after the baseline {} s",
                dir.join("swarm.csv").display(),
                baseline.as_secs_f64()
            )
        })?;
    Ok(SoakResult {
        procs,
        swarm_rows,
        base,
        ..SoakResult::default()
    })
}

/// Growth from `base` to `now`, % of `base`; NaN when `base` is 0.
pub fn growth_pct(base: u64, now: u64) -> f64 {
    if base == 0 {
        f64::NAN
    } else {
        100.0 * (now as f64 - base as f64) / base as f64
    }
}

/// One process from the baseline sample to its last.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcGrowth {
    /// Process label.
    pub label: String,
    /// Process kind.
    pub kind: String,
    /// VmRSS at the baseline sample, KiB.
    pub rss_base_kib: u64,
    /// VmRSS at the last sample, KiB.
    pub rss_end_kib: u64,
    /// VmRSS growth, baseline to last sample, %.
    pub rss_end_pct: f64,
    /// Largest VmRSS growth of any sample after the baseline, % (≥ `rss_end_pct`).
    pub rss_peak_pct: f64,
    /// RssAnon growth, baseline to last sample, %.
    pub anon_end_pct: f64,
    /// RssAnon at the baseline and at the end, KiB.
    pub anon_kib: (u64, u64),
    /// RssShmem at the baseline and at the end, KiB.
    pub shmem_kib: (u64, u64),
    /// Open fds at the baseline, at the end, and the most at any sample after the baseline.
    pub fds: (usize, usize, usize),
    /// Threads at the baseline and at the end.
    pub threads: (u64, u64),
    /// A brain's counters at the baseline and at the end.
    pub brain: Option<(BrainCounts, BrainCounts)>,
}

/// Each process's growth from sample `base` to its last live sample, in the order of their
/// first appearance. Processes without a live sample at `base` are left out.
pub fn growths(rows: &[ProcRow], base: usize) -> Vec<ProcGrowth> {
    let mut order: Vec<&str> = Vec::new();
    let mut by: BTreeMap<&str, Vec<&ProcRow>> = BTreeMap::new();
    for r in rows {
        let e = by.entry(r.label.as_str()).or_default();
        if e.is_empty() {
            order.push(r.label.as_str());
        }
        e.push(r);
    }
    let mut out = Vec::new();
    for label in order {
        let rs = &by[label];
        let Some(b) = rs.iter().find(|r| r.sample == base && r.alive) else {
            continue;
        };
        let after: Vec<&&ProcRow> = rs.iter().filter(|r| r.sample >= base && r.alive).collect();
        let Some(e) = after.iter().max_by_key(|r| r.sample) else {
            continue;
        };
        let peak = after.iter().map(|r| r.rss_kib).max().unwrap_or(b.rss_kib);
        let brain = match (b.brain, e.brain) {
            (Some(x), Some(y)) => Some((x, y)),
            _ => None,
        };
        out.push(ProcGrowth {
            label: label.to_string(),
            kind: b.kind.clone(),
            rss_base_kib: b.rss_kib,
            rss_end_kib: e.rss_kib,
            rss_end_pct: growth_pct(b.rss_kib, e.rss_kib),
            rss_peak_pct: growth_pct(b.rss_kib, peak),
            anon_end_pct: growth_pct(b.anon_kib, e.anon_kib),
            anon_kib: (b.anon_kib, e.anon_kib),
            shmem_kib: (b.shmem_kib, e.shmem_kib),
            fds: (
                b.fds,
                e.fds,
                after.iter().map(|r| r.fds).max().unwrap_or(b.fds),
            ),
            threads: (b.threads, e.threads),
            brain,
        });
    }
    out
}

/// One kind of process over the soak.
#[derive(Debug, Clone, PartialEq)]
pub struct KindVerdict {
    /// `mocap`, `plant`, `leader`, `follower` or `bench`.
    pub kind: String,
    /// Processes of the kind.
    pub processes: usize,
    /// Mean VmRSS at the baseline and at the end, KiB.
    pub rss_mean_kib: (u64, u64),
    /// The largest VmRSS growth to the end of any process of the kind, %, and its label.
    pub worst_end: (f64, String),
    /// The largest VmRSS growth of any sample after the baseline, %, and its label.
    pub worst_peak: (f64, String),
    /// The largest RssAnon growth to the end, %, and its label.
    pub worst_anon: (f64, String),
    /// Sum of open fds at the baseline and at the end.
    pub fds: (usize, usize),
    /// Processes whose fd count at the end is above the baseline's.
    pub fds_grew: Vec<String>,
    /// Processes whose thread count at the end is above the baseline's.
    pub threads_grew: Vec<String>,
    /// Brains: missed frames at the end (sum), of them since the baseline, and the most of one
    /// brain.
    pub missed: (u64, u64, u64),
    /// Brains: late frames at the end (sum) and since the baseline.
    pub late: (u64, u64),
    /// Brains: frames received at the end (sum).
    pub received: u64,
}

/// What the soak found.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The baseline sample and its time, s.
    pub base: (usize, f64),
    /// The last sample and its time, s.
    pub end: (usize, f64),
    /// One entry per kind, in the order mocap, plant, leader, follower, bench.
    pub kinds: Vec<KindVerdict>,
    /// /dev/shm files at the baseline, at the end, and the most after the baseline.
    pub shm_files: (usize, usize, usize),
    /// /dev/shm bytes (apparent) at the baseline and at the end.
    pub shm_bytes: (u64, u64),
    /// Root-folder files at the baseline, at the end, and the most after the baseline.
    pub root_files: (usize, usize, usize),
    /// Load average (1 min) over the samples: mean and most.
    pub load1: (f64, f64),
    /// True when no swarm process's RSS grew by [`TARGET_GROWTH_PCT`] or more after the
    /// baseline (the bench, which holds the samples, is not counted).
    pub rss_ok: bool,
    /// What grew that should not have: fds, threads, files (empty: no leak).
    pub leaks: Vec<String>,
}

const KINDS: [&str; 5] = ["mocap", "plant", "leader", "follower", "bench"];

/// The largest of `xs` by value (NaN last), with its label; (NaN, "") when empty.
fn worst<'a>(xs: impl Iterator<Item = (f64, &'a str)>) -> (f64, String) {
    xs.fold((f64::NAN, String::new()), |acc, (v, l)| {
        if acc.0.is_nan() || v > acc.0 {
            (v, l.to_string())
        } else {
            acc
        }
    })
}

/// The verdict of a soak from its rows, growth measured from sample `base`.
pub fn verdict(procs: &[ProcRow], swarm: &[SwarmRow], base: usize) -> Verdict {
    let g = growths(procs, base);
    let mut kinds = Vec::new();
    for k in KINDS {
        let gs: Vec<&ProcGrowth> = g.iter().filter(|x| x.kind == k).collect();
        if gs.is_empty() {
            continue;
        }
        let n = gs.len() as u64;
        let brains: Vec<(BrainCounts, BrainCounts)> = gs.iter().filter_map(|x| x.brain).collect();
        kinds.push(KindVerdict {
            kind: k.to_string(),
            processes: gs.len(),
            rss_mean_kib: (
                gs.iter().map(|x| x.rss_base_kib).sum::<u64>() / n,
                gs.iter().map(|x| x.rss_end_kib).sum::<u64>() / n,
            ),
            worst_end: worst(gs.iter().map(|x| (x.rss_end_pct, x.label.as_str()))),
            worst_peak: worst(gs.iter().map(|x| (x.rss_peak_pct, x.label.as_str()))),
            worst_anon: worst(gs.iter().map(|x| (x.anon_end_pct, x.label.as_str()))),
            fds: (
                gs.iter().map(|x| x.fds.0).sum(),
                gs.iter().map(|x| x.fds.1).sum(),
            ),
            fds_grew: gs
                .iter()
                .filter(|x| x.fds.1 > x.fds.0)
                .map(|x| format!("{} {}→{}", x.label, x.fds.0, x.fds.1))
                .collect(),
            threads_grew: gs
                .iter()
                .filter(|x| x.threads.1 > x.threads.0)
                .map(|x| format!("{} {}→{}", x.label, x.threads.0, x.threads.1))
                .collect(),
            missed: (
                brains.iter().map(|b| b.1.frames_missed).sum(),
                brains
                    .iter()
                    .map(|b| b.1.frames_missed.saturating_sub(b.0.frames_missed))
                    .sum(),
                brains.iter().map(|b| b.1.frames_missed).max().unwrap_or(0),
            ),
            late: (
                brains.iter().map(|b| b.1.frames_late).sum(),
                brains
                    .iter()
                    .map(|b| b.1.frames_late.saturating_sub(b.0.frames_late))
                    .sum(),
            ),
            received: brains.iter().map(|b| b.1.frames_received).sum(),
        });
    }
    let b = swarm.iter().find(|r| r.sample == base);
    let e = swarm.iter().max_by_key(|r| r.sample);
    let after = || swarm.iter().filter(|r| r.sample >= base);
    let shm_files = (
        b.map_or(0, |r| r.shm_files),
        e.map_or(0, |r| r.shm_files),
        after().map(|r| r.shm_files).max().unwrap_or(0),
    );
    let root_files = (
        b.map_or(0, |r| r.root_files),
        e.map_or(0, |r| r.root_files),
        after().map(|r| r.root_files).max().unwrap_or(0),
    );
    let loads: Vec<f64> = swarm.iter().map(|r| r.load[0]).collect();
    let load1 = (
        loads.iter().sum::<f64>() / loads.len().max(1) as f64,
        loads.iter().copied().fold(0.0, f64::max),
    );
    // the bench is left out: it holds every sample taken, so it grows by design
    let swarm_growths: Vec<&ProcGrowth> = g.iter().filter(|x| x.kind != BENCH).collect();
    let rss_ok = !swarm_growths.is_empty()
        && swarm_growths
            .iter()
            .all(|x| x.rss_peak_pct.is_finite() && x.rss_peak_pct < TARGET_GROWTH_PCT);
    let mut leaks = Vec::new();
    for k in &kinds {
        if !k.fds_grew.is_empty() {
            leaks.push(format!("open fds grew: {}", k.fds_grew.join(", ")));
        }
        if !k.threads_grew.is_empty() {
            leaks.push(format!("threads grew: {}", k.threads_grew.join(", ")));
        }
    }
    if shm_files.1 > shm_files.0 {
        leaks.push(format!(
            "/dev/shm files grew: {} → {}",
            shm_files.0, shm_files.1
        ));
    }
    if root_files.1 > root_files.0 {
        leaks.push(format!(
            "root-folder files grew: {} → {}",
            root_files.0, root_files.1
        ));
    }
    Verdict {
        base: (base, b.map_or(f64::NAN, |r| r.t_s)),
        end: (e.map_or(0, |r| r.sample), e.map_or(f64::NAN, |r| r.t_s)),
        kinds,
        shm_files,
        shm_bytes: (b.map_or(0, |r| r.shm_bytes), e.map_or(0, |r| r.shm_bytes)),
        root_files,
        load1,
        rss_ok,
        leaks,
    }
}

/// The verdict as a table: one row per kind, then the files, the leaks and the target.
pub fn verdict_table(v: &Verdict) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "growth from sample {} ({:.0} s) to sample {} ({:.0} s); target: RSS growth < {TARGET_GROWTH_PCT} %",
        v.base.0, v.base.1, v.end.0, v.end.1
    );
    let _ = writeln!(
        s,
        "{:<9} {:>5} {:>9} {:>9} {:>8} {:>8} {:>8} {:>9} {:>8} {:>9} {:>9} {:>9}",
        "kind",
        "procs",
        "rss base",
        "rss end",
        "worst",
        "peak",
        "anon",
        "fds",
        "fd grew",
        "missed",
        "since b",
        "late"
    );
    let _ = writeln!(
        s,
        "{:<9} {:>5} {:>9} {:>9} {:>8} {:>8} {:>8} {:>9} {:>8} {:>9} {:>9} {:>9}",
        "",
        "",
        "KiB mean",
        "KiB mean",
        "end %",
        "%",
        "end %",
        "base→end",
        "procs",
        "frames",
        "frames",
        "frames"
    );
    for k in &v.kinds {
        let brain = k.kind == "leader" || k.kind == "follower";
        let n = |x: u64| {
            if brain {
                x.to_string()
            } else {
                "-".to_string()
            }
        };
        let _ = writeln!(
            s,
            "{:<9} {:>5} {:>9} {:>9} {:>8.2} {:>8.2} {:>8.2} {:>9} {:>8} {:>9} {:>9} {:>9}",
            k.kind,
            k.processes,
            k.rss_mean_kib.0,
            k.rss_mean_kib.1,
            k.worst_end.0,
            k.worst_peak.0,
            k.worst_anon.0,
            format!("{}→{}", k.fds.0, k.fds.1),
            k.fds_grew.len(),
            n(k.missed.0),
            n(k.missed.1),
            n(k.late.0),
        );
    }
    for k in &v.kinds {
        let _ = writeln!(
            s,
            "  {}: worst growth {} ({:.2} % to the end, {} at its peak {:.2} %), worst anon {} ({:.2} %){}",
            k.kind,
            k.worst_end.1,
            k.worst_end.0,
            k.worst_peak.1,
            k.worst_peak.0,
            k.worst_anon.1,
            k.worst_anon.0,
            if k.received > 0 {
                format!(
                    "; frames received {}, missed {} (most by one brain {}), late {} ({} since the baseline)",
                    k.received, k.missed.0, k.missed.2, k.late.0, k.late.1
                )
            } else {
                String::new()
            }
        );
    }
    let _ = writeln!(
        s,
        "/dev/shm files {} → {} (most {}), {:.1} → {:.1} MiB; root-folder files {} → {} (most {}); load (1 min) mean {:.2}, most {:.2}",
        v.shm_files.0,
        v.shm_files.1,
        v.shm_files.2,
        v.shm_bytes.0 as f64 / 1048576.0,
        v.shm_bytes.1 as f64 / 1048576.0,
        v.root_files.0,
        v.root_files.1,
        v.root_files.2,
        v.load1.0,
        v.load1.1
    );
    if v.leaks.is_empty() {
        let _ = writeln!(
            s,
            "leaks: none (no fd, thread or file count above the baseline's at the end)"
        );
    } else {
        for l in &v.leaks {
            let _ = writeln!(s, "LEAK: {l}");
        }
    }
    let _ = writeln!(
        s,
        "RSS growth < {TARGET_GROWTH_PCT} % after the baseline, every swarm process (the bench, which holds the samples, not counted): {}",
        if v.rss_ok { "yes" } else { "NO" }
    );
    s
}

/// The swarm over time, one line per sample.
pub fn over_time_table(rows: &[SwarmRow]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>6} {:>6} {:>7} {:>7} {:>6} {:>9} {:>6} {:>6} {:>8} {:>6} {:>8} {:>8}",
        "t s",
        "load1",
        "busy%",
        "swarm%",
        "fps",
        "rss MiB",
        "fds",
        "shm",
        "shm MiB",
        "root",
        "missed",
        "late"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:>6.0} {:>6.2} {:>7.1} {:>7.1} {:>6.2} {:>9.1} {:>6} {:>6} {:>8.2} {:>6} {:>8} {:>8}",
            r.t_s,
            r.load[0],
            r.machine_busy_pct,
            r.swarm_cpu_pct,
            r.frame_rate_hz,
            r.rss_kib as f64 / 1024.0,
            r.fds,
            r.shm_files,
            r.shm_bytes as f64 / 1048576.0,
            r.root_files,
            r.frames_missed,
            r.frames_late
        );
    }
    s
}

/// A finished (or stopped) soak.
#[derive(Debug, Clone, Default)]
pub struct SoakResult {
    /// The swarm's name (its namespace prefix is `e.<name>.`).
    pub swarm: String,
    /// One row per sample and process.
    pub procs: Vec<ProcRow>,
    /// One row per sample.
    pub swarm_rows: Vec<SwarmRow>,
    /// The baseline sample.
    pub base: usize,
    /// Why it ended before its time (a signal, a process that exited); `None` when it ran out.
    pub stopped: Option<String>,
    /// Processes that exited during the soak, with their status (their logs are kept).
    pub exited: Vec<String>,
    /// What was left in /dev/shm or the root folder after every process was reaped and the
    /// namespace removed (empty: nothing).
    pub leftovers: Vec<String>,
}

/// Flies `cfg.vehicles` vehicles in real time for `cfg.duration` and samples them every
/// `cfg.every`; `progress` sees each swarm row as it is taken. `should_stop` is polled every
/// [`POLL`]: when it says true the soak ends with what it has. The swarm is reaped and its
/// namespace removed in every case.
pub fn run(
    env: &Env,
    cfg: &SoakConfig,
    should_stop: &dyn Fn() -> bool,
    mut progress: impl FnMut(&SwarmRow),
) -> Result<SoakResult, String> {
    cfg.validate()?;
    let mut f = swarm::start(env, cfg.vehicles, Clock::RealTime)?;
    let name = f.buses[0].swarm().to_string();
    let root = f.buses[0].root().to_path_buf();
    let dir = f.dir.clone();
    let r = f
        .wait_ready(swarm::ready_timeout(cfg.vehicles))
        .map(|()| fly(&mut f, cfg, should_stop, &mut progress));
    // logs are kept when a process exited by itself, removed after a run or a signal
    let clean = matches!(&r, Ok(x) if x.exited.is_empty());
    f.finish(clean);
    let mut res = r?;
    res.swarm = name.clone();
    res.base = baseline_sample(cfg.every, cfg.baseline);
    let shm = echelon_bus::shm_files_of(&name).unwrap_or_default();
    if !shm.is_empty() {
        res.leftovers.push(format!(
            "{} files in {}/{}*: {}",
            shm.len(),
            echelon_bus::SHM_DIR,
            echelon_bus::namespace_prefix(&name).unwrap_or_default(),
            shm.join(" ")
        ));
    }
    if root.exists() {
        res.leftovers
            .push(format!("{} still exists", root.display()));
    }
    if !res.exited.is_empty() {
        res.stopped = res
            .stopped
            .map(|s| format!("{s} (logs kept in {})", dir.display()));
    }
    Ok(res)
}

/// The bench's own label in the rows.
const BENCH: &str = "bench";

fn fly(
    f: &mut Flight,
    cfg: &SoakConfig,
    should_stop: &dyn Fn() -> bool,
    progress: &mut impl FnMut(&SwarmRow),
) -> SoakResult {
    // which status subscriber belongs to which brain label
    let brain_of: BTreeMap<String, usize> = f
        .vehicles
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let kind = if v.leader.is_none() {
                "leader"
            } else {
                "follower"
            };
            (format!("{kind}-{}", v.name), i)
        })
        .collect();
    let mut status: Vec<Option<Status>> = vec![None; f.statuses.len()];
    let mut last_frame = 0u64;
    let mut res = SoakResult::default();
    let mut prev: Option<(Instant, f64, (u64, u64), u64)> = None;
    // the clock's frame at sample 0 (`wait_ready` drained the ticks so far): the next one
    let wait = Instant::now();
    while last_frame == 0 && wait.elapsed() < Duration::from_secs(1) {
        if let Some(t) = f.ticks.latest() {
            last_frame = t.frame;
        } else {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    let t0 = Instant::now();
    let samples = cfg.samples();
    let mut k = 0usize;
    while k < samples {
        let due = cfg.every.mul_f64(k as f64);
        if should_stop() {
            res.stopped = Some(format!("stopped by a signal after {k} samples"));
            break;
        }
        if t0.elapsed() < due {
            for (i, s) in f.statuses.iter_mut().enumerate() {
                if let Some(st) = s.latest() {
                    status[i] = Some(st);
                }
            }
            if let Some(t) = f.ticks.latest() {
                last_frame = t.frame;
            }
            std::thread::sleep(POLL.min(due - t0.elapsed().min(due)));
            continue;
        }
        for (i, s) in f.statuses.iter_mut().enumerate() {
            if let Some(st) = s.latest() {
                status[i] = Some(st);
            }
        }
        if let Some(t) = f.ticks.latest() {
            last_frame = t.frame;
        }
        let now = Instant::now();
        let t_s = now.duration_since(t0).as_secs_f64();
        let machine = machine_jiffies().unwrap_or((0, 0));
        let mut row = SwarmRow {
            sample: k,
            t_s,
            load: loadavg().unwrap_or([f64::NAN; 3]),
            mocap_frame: last_frame,
            machine_busy_pct: f64::NAN,
            swarm_cpu_pct: f64::NAN,
            frame_rate_hz: f64::NAN,
            ..SwarmRow::default()
        };
        let mut cpu_total = 0.0;
        let mut pids = f.procs.pids();
        pids.push((BENCH.to_string(), std::process::id()));
        for (label, pid) in pids {
            let mem = mem_status(pid);
            let cpu = cpu_seconds(pid).unwrap_or(f64::NAN);
            let brain = brain_of
                .get(&label)
                .and_then(|i| status[*i])
                .map(|s| BrainCounts {
                    frames_received: s.frames_received,
                    frames_missed: s.frames_missed,
                    frames_late: s.frames_late,
                    state: s.state,
                });
            let m = mem.unwrap_or_default();
            let r = ProcRow {
                sample: k,
                t_s,
                kind: if label == BENCH {
                    BENCH.to_string()
                } else {
                    kind_of(&label).to_string()
                },
                label,
                pid,
                alive: mem.is_some(),
                rss_kib: m.rss_kib,
                anon_kib: m.anon_kib,
                file_kib: m.file_kib,
                shmem_kib: m.shmem_kib,
                threads: m.threads,
                fds: open_fds(pid).unwrap_or(0),
                cpu_s: cpu,
                brain,
            };
            if r.label != BENCH {
                row.alive += usize::from(r.alive);
                row.rss_kib += r.rss_kib;
                row.fds += r.fds;
                if cpu.is_finite() {
                    cpu_total += cpu;
                }
            }
            if let Some(b) = r.brain {
                row.frames_received += b.frames_received;
                row.frames_missed += b.frames_missed;
                row.frames_late += b.frames_late;
            }
            res.procs.push(r);
        }
        (row.shm_files, row.shm_bytes, row.shm_allocated_bytes) = shm_footprint(f.buses[0].swarm());
        (row.root_files, row.root_bytes) = dir_footprint(f.buses[0].root());
        row.log_bytes = log_bytes(&f.dir);
        if let Some((t, c, m, frame)) = prev {
            let dt = now.duration_since(t).as_secs_f64().max(1e-9);
            let vcpus = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
            let busy = machine.0.saturating_sub(m.0) as f64;
            let all = machine.1.saturating_sub(m.1).max(1) as f64;
            row.machine_busy_pct = 100.0 * vcpus * busy / all;
            row.swarm_cpu_pct = 100.0 * (cpu_total - c) / dt;
            row.frame_rate_hz = last_frame.saturating_sub(frame) as f64 / dt;
        }
        prev = Some((now, cpu_total, machine, last_frame));
        progress(&row);
        res.swarm_rows.push(row);
        k += 1;
        let exited = f.procs.exited();
        if !exited.is_empty() && !should_stop() {
            res.stopped = Some(format!(
                "processes exited during the soak: {}",
                exited.join(", ")
            ));
            res.exited = exited;
            break;
        }
    }
    res
}

fn log_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".log"))
        .filter_map(|e| e.metadata().ok())
        .map(|m| m.len())
        .sum()
}

/// Where a soak's files go.
#[derive(Debug, Clone)]
pub struct Outputs {
    /// `processes.csv`.
    pub procs_csv: PathBuf,
    /// `swarm.csv`.
    pub swarm_csv: PathBuf,
    /// `soak.png`.
    pub png: PathBuf,
    /// `verdict.txt`.
    pub verdict: PathBuf,
}

/// Writes the CSVs, the figure and `verdict.txt` (`header` first, then the verdict and the
/// over-time table) into `out`.
pub fn write(out: &Path, r: &SoakResult, header: &str) -> Result<Outputs, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let o = Outputs {
        procs_csv: out.join("processes.csv"),
        swarm_csv: out.join("swarm.csv"),
        png: out.join("soak.png"),
        verdict: out.join("verdict.txt"),
    };
    let w = |p: &Path, s: &str| std::fs::write(p, s).map_err(|e| format!("{}: {e}", p.display()));
    w(&o.procs_csv, &procs_csv(&r.procs))?;
    w(&o.swarm_csv, &swarm_csv(&r.swarm_rows))?;
    let v = verdict(&r.procs, &r.swarm_rows, r.base);
    w(
        &o.verdict,
        &format!(
            "{header}{}\n{}",
            verdict_table(&v),
            over_time_table(&r.swarm_rows)
        ),
    )?;
    plot(&o.png, r)?;
    Ok(o)
}

/// One line of a per-process panel: label, kind, points (minutes, value).
type Series<'a> = (&'a str, &'a str, Vec<(f64, f64)>);

/// Colour of a process kind in the figure.
fn kind_color(kind: &str) -> RGBColor {
    match kind {
        "mocap" => RGBColor(0, 0, 0),
        "plant" => RGBColor(31, 119, 180),
        "leader" => RGBColor(214, 39, 40),
        "follower" => RGBColor(44, 160, 44),
        _ => RGBColor(148, 103, 189),
    }
}

/// A chart's y range around `ys` (padded), never empty.
fn y_range(ys: impl Iterator<Item = f64>, floor: (f64, f64)) -> (f64, f64) {
    let (lo, hi) = ys
        .filter(|y| y.is_finite())
        .fold(floor, |(a, b), y| (a.min(y), b.max(y)));
    if lo >= 0.0 {
        // counts and sizes: from zero, with room for the legend above the lines
        return (0.0, (hi * 1.45).max(1.0));
    }
    let pad = ((hi - lo) * 0.08).max(1e-3);
    (lo - pad, hi + pad)
}

/// The order the kinds are drawn in: the many plants first, the one mocap and bench on top.
fn draw_rank(kind: &str) -> usize {
    ["plant", "follower", "leader", "mocap", BENCH]
        .iter()
        .position(|k| *k == kind)
        .unwrap_or(5)
}

/// `soak.png`: RSS per process (MiB) and its change since the baseline (%), open fds per
/// process, and the swarm's files in /dev/shm and its root folder with the machine's load,
/// against minutes.
pub fn plot(path: &Path, r: &SoakResult) -> Result<(), String> {
    crate::report::register_fonts();
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let root = BitMapBackend::new(path, (1200, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let panels = root.split_evenly((2, 2));
    let tmax = r
        .swarm_rows
        .iter()
        .map(|x| x.t_s / 60.0)
        .fold(0.0, f64::max)
        .max(0.1);
    let mut by: BTreeMap<&str, Vec<&ProcRow>> = BTreeMap::new();
    for p in r.procs.iter().filter(|p| p.alive) {
        by.entry(p.label.as_str()).or_default().push(p);
    }
    let base_rss: BTreeMap<&str, u64> = by
        .iter()
        .filter_map(|(l, rs)| {
            rs.iter()
                .find(|x| x.sample == r.base)
                .map(|x| (*l, x.rss_kib))
        })
        .collect();
    let base_t = r
        .swarm_rows
        .iter()
        .find(|x| x.sample == r.base)
        .map_or(1.0, |x| x.t_s / 60.0);
    // per-process panels: (caption, y label, value)
    type Value = fn(&ProcRow, u64) -> f64;
    let specs: [(&str, &str, Value); 3] = [
        ("RSS per process", "MiB", |p, _| p.rss_kib as f64 / 1024.0),
        (
            "RSS change since the baseline (dashed: ±1 %)",
            "%",
            |p, b| growth_pct(b, p.rss_kib),
        ),
        ("open file descriptors per process", "fds", |p, _| {
            p.fds as f64
        }),
    ];
    for (i, (caption, ydesc, value)) in specs.iter().enumerate() {
        let mut series: Vec<Series<'_>> = by
            .iter()
            .map(|(l, rs)| {
                let b = base_rss.get(l).copied().unwrap_or(0);
                let pts = rs
                    .iter()
                    .filter(|x| i != 1 || x.sample >= r.base)
                    .map(|x| (x.t_s / 60.0, value(x, b)))
                    .filter(|p| p.1.is_finite())
                    .collect();
                (*l, rs[0].kind.as_str(), pts)
            })
            .collect();
        series.sort_by_key(|x| draw_rank(x.1));
        let floor = if i == 1 { (-1.5, 1.5) } else { (0.0, 0.0) };
        let (lo, hi) = y_range(series.iter().flat_map(|s| s.2.iter().map(|p| p.1)), floor);
        let mut c = ChartBuilder::on(&panels[i])
            .caption(*caption, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(34)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..tmax, lo..hi)
            .map_err(|x| e(&x))?;
        c.configure_mesh()
            .x_desc("minutes")
            .y_desc(*ydesc)
            .light_line_style(WHITE)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|x| e(&x))?;
        let mut labelled = Vec::new();
        for (_, kind, pts) in &series {
            let col = kind_color(kind);
            let s = c
                .draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(1)))
                .map_err(|x| e(&x))?;
            if !labelled.contains(kind) {
                labelled.push(*kind);
                let n = series.iter().filter(|x| x.1 == *kind).count();
                let name = if *kind == BENCH {
                    "bench (holds the samples)".to_string()
                } else {
                    format!("{kind} ({n})")
                };
                s.label(name)
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], col));
            }
        }
        if i == 1 {
            for y in [-TARGET_GROWTH_PCT, TARGET_GROWTH_PCT] {
                c.draw_series(DashedLineSeries::new(
                    [(base_t, y), (tmax, y)],
                    6,
                    4,
                    BLACK.stroke_width(1),
                ))
                .map_err(|x| e(&x))?;
            }
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .position(if i == 1 {
                SeriesLabelPosition::UpperLeft
            } else {
                SeriesLabelPosition::UpperRight
            })
            .draw()
            .map_err(|x| e(&x))?;
    }
    // the swarm's files and the machine's load
    let files: Vec<(f64, f64, f64)> = r
        .swarm_rows
        .iter()
        .map(|x| (x.t_s / 60.0, x.shm_files as f64, x.root_files as f64))
        .collect();
    let (lo, hi) = y_range(files.iter().flat_map(|p| [p.1, p.2]), (0.0, 0.0));
    let lmax = r
        .swarm_rows
        .iter()
        .map(|x| x.load[0])
        .filter(|x| x.is_finite())
        .fold(1.0, f64::max)
        * 1.1;
    let mut c = ChartBuilder::on(&panels[3])
        .caption(
            "the swarm's files; the machine's load (1 min, right)",
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(34)
        .y_label_area_size(56)
        .right_y_label_area_size(40)
        .build_cartesian_2d(0.0..tmax, lo..hi)
        .map_err(|x| e(&x))?
        .set_secondary_coord(0.0..tmax, 0.0..lmax);
    c.configure_mesh()
        .x_desc("minutes")
        .y_desc("files")
        .light_line_style(WHITE)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|x| e(&x))?;
    c.configure_secondary_axes()
        .y_desc("load")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|x| e(&x))?;
    let blue = RGBColor(31, 119, 180);
    let orange = RGBColor(255, 127, 14);
    let grey = RGBColor(120, 120, 120);
    c.draw_series(LineSeries::new(
        files.iter().map(|p| (p.0, p.1)),
        blue.stroke_width(2),
    ))
    .map_err(|x| e(&x))?
    .label("/dev/shm files")
    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], blue));
    c.draw_series(LineSeries::new(
        files.iter().map(|p| (p.0, p.2)),
        orange.stroke_width(2),
    ))
    .map_err(|x| e(&x))?
    .label("root-folder files")
    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], orange));
    c.draw_secondary_series(LineSeries::new(
        r.swarm_rows
            .iter()
            .filter(|x| x.load[0].is_finite())
            .map(|x| (x.t_s / 60.0, x.load[0])),
        grey.stroke_width(1),
    ))
    .map_err(|x| e(&x))?
    .label("load (1 min)")
    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], grey));
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(sample: usize, label: &str, rss: u64, fds: usize) -> ProcRow {
        ProcRow {
            sample,
            t_s: 20.0 * sample as f64,
            label: label.into(),
            kind: kind_of(label).into(),
            pid: 7,
            alive: true,
            rss_kib: rss,
            anon_kib: rss / 4,
            fds,
            threads: 3,
            ..ProcRow::default()
        }
    }

    #[test]
    fn baseline_and_samples() {
        let s = |x: f64| Duration::from_secs_f64(x);
        assert_eq!(baseline_sample(s(60.0), s(60.0)), 1);
        assert_eq!(baseline_sample(s(20.0), s(60.0)), 3);
        assert_eq!(baseline_sample(s(25.0), s(60.0)), 3);
        assert_eq!(baseline_sample(s(90.0), s(60.0)), 1);
        let cfg = SoakConfig {
            vehicles: 32,
            duration: s(1800.0),
            every: s(60.0),
            baseline: s(60.0),
        };
        assert_eq!(cfg.samples(), 31);
        assert!(cfg.validate().is_ok());
        let short = SoakConfig {
            duration: s(60.0),
            ..cfg.clone()
        };
        let err = short.validate().err().unwrap_or_default();
        assert!(err.contains("no sample after the baseline"), "{err}");
        let zero = SoakConfig { vehicles: 0, ..cfg };
        assert!(zero.validate().is_err());
    }

    #[test]
    fn growth_from_the_baseline() {
        assert_eq!(growth_pct(1000, 1010), 1.0);
        assert_eq!(growth_pct(1000, 990), -1.0);
        assert!(growth_pct(0, 5).is_nan());
        // sample 0 is start-up (ignored); baseline sample 1; a peak at 2, back at 3
        let rows = vec![
            row(0, "plant-l0", 500, 10),
            row(0, "mocap", 900, 20),
            row(1, "plant-l0", 1000, 12),
            row(1, "mocap", 2000, 30),
            row(2, "plant-l0", 1030, 12),
            row(2, "mocap", 2000, 31),
            row(3, "plant-l0", 1005, 12),
            row(3, "mocap", 2010, 31),
        ];
        let g = growths(&rows, 1);
        assert_eq!(g.len(), 2);
        assert_eq!(g[0].label, "plant-l0");
        assert_eq!((g[0].rss_base_kib, g[0].rss_end_kib), (1000, 1005));
        assert!((g[0].rss_end_pct - 0.5).abs() < 1e-9);
        assert!((g[0].rss_peak_pct - 3.0).abs() < 1e-9);
        assert_eq!(g[0].fds, (12, 12, 12));
        assert_eq!(g[1].fds, (30, 31, 31));
        let swarm: Vec<SwarmRow> = (0..4)
            .map(|k| SwarmRow {
                sample: k,
                t_s: 20.0 * k as f64,
                shm_files: if k == 0 { 5 } else { 40 },
                root_files: 9,
                load: [1.0 + k as f64, 0.0, 0.0],
                ..SwarmRow::default()
            })
            .collect();
        let v = verdict(&rows, &swarm, 1);
        assert_eq!(v.kinds.len(), 2);
        assert_eq!(v.kinds[0].kind, "mocap");
        assert!((v.kinds[1].worst_peak.0 - 3.0).abs() < 1e-9);
        assert_eq!(v.kinds[1].worst_peak.1, "plant-l0");
        // the plant's 3 % peak misses the target; the mocap's fd 30 → 31 is a leak
        assert!(!v.rss_ok);
        assert_eq!(v.leaks.len(), 1, "{:?}", v.leaks);
        assert!(v.leaks[0].contains("mocap 30→31"));
        // start-up files (5 → 40 before the baseline) are not a leak
        assert_eq!(v.shm_files, (40, 40, 40));
        assert_eq!(v.load1, (2.5, 4.0));
        let t = verdict_table(&v);
        assert!(t.contains("LEAK: open fds grew: mocap 30→31"), "{t}");
        assert!(t.contains("not counted): NO"), "{t}");
        // the bench grows with its samples: not held against the swarm
        let mut ok: Vec<ProcRow> = rows.iter().filter(|r| r.kind == "mocap").cloned().collect();
        ok.push(row(1, BENCH, 1000, 5));
        ok.push(row(3, BENCH, 1050, 5));
        for r in ok.iter_mut().filter(|r| r.label == BENCH) {
            r.kind = BENCH.into();
        }
        assert!(verdict(&ok, &swarm, 1).rss_ok);
    }

    #[test]
    fn csv_rows() {
        let mut r = row(2, "follower-f0a", 10_240, 14);
        r.t_s = 40.04;
        r.cpu_s = 1.234;
        r.brain = Some(BrainCounts {
            frames_received: 2000,
            frames_missed: 3,
            frames_late: 1,
            state: 2,
        });
        assert_eq!(
            r.csv(),
            "2,40.0,follower-f0a,follower,7,1,10240,2560,0,0,3,14,1.23,2000,3,1,formation"
        );
        let m = row(2, "mocap", 1, 2);
        assert!(m.csv().ends_with(",2,0.00,,,,"), "{}", m.csv());
        let cols = PROC_CSV_HEADER.split(',').count();
        assert_eq!(r.csv().split(',').count(), cols);
        assert_eq!(m.csv().split(',').count(), cols);
        let s = SwarmRow {
            machine_busy_pct: f64::NAN,
            ..SwarmRow::default()
        };
        assert_eq!(
            s.csv().split(',').count(),
            SWARM_CSV_HEADER.split(',').count()
        );
        assert!(s.csv().starts_with("0,0.0,0.00,0.00,0.00,,"), "{}", s.csv());
        let text = procs_csv(&[r.clone(), m.clone()]);
        assert_eq!(text.lines().count(), 3);
        assert!(text.starts_with(PROC_CSV_HEADER));
        // read back: the same rows (cpu_s and t_s to their written decimals)
        let back = parse_procs_csv(&text).expect("parse");
        r.cpu_s = 1.23;
        r.t_s = 40.0;
        assert_eq!(back, vec![r, m]);
        let sw = SwarmRow {
            sample: 3,
            t_s: 180.0,
            load: [1.5, 2.25, 3.0],
            machine_busy_pct: 150.5,
            swarm_cpu_pct: 20.5,
            frame_rate_hz: 50.0,
            mocap_frame: 9000,
            alive: 65,
            rss_kib: 1,
            fds: 2,
            shm_files: 3,
            shm_bytes: 4,
            shm_allocated_bytes: 5,
            root_files: 6,
            root_bytes: 7,
            log_bytes: 8,
            frames_received: 9,
            frames_missed: 10,
            frames_late: 11,
        };
        assert_eq!(
            parse_swarm_csv(&swarm_csv(std::slice::from_ref(&sw))),
            Ok(vec![sw])
        );
        let bad = format!("{PROC_CSV_HEADER}\n1,2,3\n");
        let err = parse_procs_csv(&bad).err().unwrap_or_default();
        assert!(err.contains("line 2: 3 cells"), "{err}");
        let bad = text.replace(",10240,", ",ten,");
        let err = parse_procs_csv(&bad).err().unwrap_or_default();
        assert!(err.contains("column rss_kib = \"ten\""), "{err}");
    }
}
