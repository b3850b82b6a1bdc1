//! `echelon-bench`: what Echelon costs, beside what a user would use instead and beside the
//! floor of the machine.
//!
//! - [`hop`]: one bus hop (publish, notify, wake the subscriber in another process, read) beside
//!   the same payload over a Unix socket, over UDP on loopback, and a futex-woken shared-memory
//!   handoff between the same two processes (the floor), pinned to one vCPU and to two.
//! - [`swarm`]: whole swarms of the real binaries: mocap frame to command in real time, the
//!   largest swarm that holds 50 Hz, CPU per vehicle and memory per process, lockstep speed.
//! - [`bridge`]: one swarm across two hosts (network namespaces joined by a veth pair) over
//!   the Zenoh bridge: one hop through the bridges beside bare Zenoh, the bus and the floor;
//!   the link's bytes and the bridges' CPU per vehicle; the largest two-host swarm at 50 Hz;
//!   lockstep speed on two hosts against one.
//! - [`foxglove`]: the live Foxglove server (`echelon-foxglove`) beside a real-time swarm, one
//!   Foxglove client (node) subscribed to everything: the server's CPU and the latency from a
//!   sample's publication to its WebSocket frame in the client.
//! - [`frame_cost`]: one vehicle-frame's CPU (its brain, its plant, its share of the mocap)
//!   beside its floor: a futex handoff per wake-up it needs plus its own mathematics (the
//!   single-process simulator flying the same swarm).
//! - [`wake_graph`]: the swarm's wake graph with nothing else in it (a futex per wake-up and a
//!   160-byte copy between them, as many processes, at 50 Hz): what a process-per-vehicle design
//!   costs on this machine before any bus or mathematics, beside the vehicle-frame.
//! - [`shm`]: the shared mapping and futex calls both floors are made of.
//! - [`report`]: the table, the JSON and the PNG of cost against swarm size.
//! - [`soak`]: a real-time swarm flown for half an hour, sampled every minute for what grows
//!   (memory, fds, threads, files in /dev/shm and the root folder) and for missed frames.
//!
//! Every process a benchmark starts is reaped when its guard ([`procs::Procs`]) drops, also on
//! panic, and every swarm's iceoryx2 namespace is removed afterwards.

pub mod bridge;
pub mod foxglove;
pub mod frame_cost;
pub mod hop;
pub mod procs;
pub mod report;
pub mod shm;
pub mod soak;
pub mod stats;
pub mod swarm;
pub mod wake_graph;

use std::path::{Path, PathBuf};

/// The folder of the Echelon binaries: `dir` if given, else the folder of this executable
/// (`target/release/echelon-bench` sits beside them), else `target/release`.
pub fn bin_dir(dir: Option<&Path>) -> PathBuf {
    if let Some(d) = dir {
        return d.to_path_buf();
    }
    if let Ok(exe) = std::env::current_exe()
        && let Some(parent) = exe.parent()
    {
        // a test or bench binary lives in target/<profile>/deps
        let parent = if parent.file_name().is_some_and(|n| n == "deps") {
            parent.parent().unwrap_or(parent)
        } else {
            parent
        };
        if parent.join("plant-proc").exists() {
            return parent.to_path_buf();
        }
    }
    PathBuf::from("target/release")
}

/// `lscpu`'s model name, the vCPU count, memory and kernel: the machine of a run.
pub fn machine() -> report::Machine {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap_or_default();
    let mem_kib: u64 = meminfo
        .lines()
        .find(|l| l.starts_with("MemTotal:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .unwrap_or_default()
        .trim()
        .to_string();
    report::Machine {
        cpu_model: model,
        vcpus: std::thread::available_parallelism().map_or(0, |n| n.get()),
        mem_gib: mem_kib as f64 / (1024.0 * 1024.0),
        kernel,
        date_utc: today_utc(),
    }
}

/// Today's date, UTC, `YYYY-MM-DD` (civil-from-days, no time crate).
pub fn today_utc() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let z = secs.div_euclid(86_400) + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!("{y:04}-{m:02}-{d:02}")
}
