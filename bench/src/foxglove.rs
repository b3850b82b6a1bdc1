//! `echelon-bench foxglove N`: what the live Foxglove server (`echelon-foxglove`) costs beside a
//! real-time swarm of N vehicles with one client (Foxglove's own, `tests/node/foxglove_client.mjs`
//! with `--latency`) subscribed to every channel: the server's CPU over the window (utime + stime
//! from /proc/<pid>/stat) and the latency from a sample's publication (its `stamp_wall_ns`,
//! `CLOCK_MONOTONIC`) to the WebSocket frame's arrival in the client (Node's
//! `process.hrtime.bigint()`, `CLOCK_MONOTONIC` on Linux), every message of the window.

use crate::procs::{cpu_seconds, loadavg};
use crate::stats::{Summary, summarize};
use crate::swarm::{Clock, Env, ready_timeout, start};
use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// One measurement.
#[derive(Debug, Clone)]
pub struct FoxgloveResult {
    /// Vehicles flown (real time, 50 Hz).
    pub vehicles: usize,
    /// The CPU window, wall s.
    pub window_s: f64,
    /// The server's CPU over the window, % of one vCPU.
    pub server_cpu_pct: f64,
    /// The client's (node) CPU over the window, % of one vCPU.
    pub client_cpu_pct: f64,
    /// Publication to WebSocket frame received, µs, every message of the client's window.
    pub latency_us: Summary,
    /// The client's window, wall s.
    pub client_s: f64,
    /// The server's last line (its counts).
    pub counts: String,
    /// The load average (1, 5, 15 min) at the end.
    pub load: [f64; 3],
}

/// Flies `n` vehicles in real time, serves them with `echelon-foxglove`, runs the client
/// `client` (the script) for the window plus 3 s, and measures (module doc).
pub fn live(
    env: &Env,
    n: usize,
    window: Duration,
    client: &Path,
) -> Result<FoxgloveResult, String> {
    let mut f = start(env, n, Clock::RealTime)?;
    let r = measure(&mut f, window, env, client);
    f.finish(r.is_ok());
    r
}

fn measure(
    f: &mut crate::swarm::Flight,
    window: Duration,
    env: &Env,
    client: &Path,
) -> Result<FoxgloveResult, String> {
    f.wait_ready(ready_timeout(f.vehicles.len()))?;
    let swarm = f.buses[0].swarm().to_string();
    let log = f.dir.join("foxglove.log");
    let file = std::fs::File::create(&log).map_err(|e| format!("{}: {e}", log.display()))?;
    let mut server = Command::new(env.bins.join("echelon-foxglove"))
        .args(["--swarm", &swarm, "--listen", "127.0.0.1:0"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(file)
        .spawn()
        .map_err(|e| format!("starting echelon-foxglove: {e}"))?;
    let server_pid = server.id();
    let mut line = String::new();
    if let Some(out) = server.stdout.take() {
        let _ = std::io::BufReader::new(out).read_line(&mut line);
    }
    f.procs.adopt("echelon-foxglove", server);
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("ws://"))
        .ok_or_else(|| {
            format!(
                "echelon-foxglove did not start: {line} (see {})",
                log.display()
            )
        })?
        .to_string();
    let out = f.dir.join("latency.json");
    let client_s = window.as_secs_f64() + 3.0;
    let node = Command::new("node")
        .arg(client)
        .args([
            "--url",
            &url,
            "--latency",
            "--seconds",
            &client_s.to_string(),
        ])
        .arg("--out")
        .arg(&out)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| format!("starting node {}: {e}", client.display()))?;
    let node_pid = node.id();
    f.procs.adopt("node", node);
    // The client subscribes and receives before the window opens.
    std::thread::sleep(Duration::from_secs(1));
    let (s0, c0, t0) = (
        cpu_seconds(server_pid),
        cpu_seconds(node_pid),
        Instant::now(),
    );
    std::thread::sleep(window);
    let (s1, c1) = (cpu_seconds(server_pid), cpu_seconds(node_pid));
    let window_s = t0.elapsed().as_secs_f64();
    let pct = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => 100.0 * (b - a) / window_s,
        _ => f64::NAN,
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    while !out.exists() || std::fs::metadata(&out).map_or(0, |m| m.len()) == 0 {
        if Instant::now() > deadline {
            return Err(format!("the client wrote no {}", out.display()));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    // Written in one call; the client exits right after.
    std::thread::sleep(Duration::from_millis(500));
    let text = std::fs::read_to_string(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut lat: Vec<f64> = v["latency_ns"]
        .as_array()
        .ok_or("no latency_ns in the client's file")?
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .map(|ns| ns * 1e-3)
        .collect();
    // SAFETY: kill(2) on our own child (adopted, not yet reaped): its counts at the end.
    unsafe {
        libc::kill(server_pid as i32, libc::SIGTERM);
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    let counts = loop {
        let s = std::fs::read_to_string(&log).unwrap_or_default();
        if let Some(l) = s.lines().find(|l| l.contains("samples from the bus")) {
            break l.to_string();
        }
        if Instant::now() > deadline {
            break "(no counts)".to_string();
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    Ok(FoxgloveResult {
        vehicles: f.vehicles.len(),
        window_s,
        server_cpu_pct: pct(s0, s1),
        client_cpu_pct: pct(c0, c1),
        latency_us: summarize(&mut lat),
        client_s,
        counts,
        load: loadavg().unwrap_or([f64::NAN; 3]),
    })
}

/// The table: one row per run, with the futex floor's one-way latency of the same day beside.
pub fn table(runs: &[FoxgloveResult], floor: Option<&Summary>) -> String {
    let mut s = String::from(
        "live Foxglove server, one client subscribed to every channel, real time 50 Hz\n",
    );
    s += "| vehicles | server CPU [% of a vCPU] | client CPU | publish -> client p50 [µs] | p99 [µs] | messages | futex floor p50 / p99 [µs] | load (1 min) |\n";
    s += "|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    for r in runs {
        let fl = floor.map_or_else(
            || "-".to_string(),
            |f| format!("{:.1} / {:.1}", f.p50, f.p99),
        );
        s += &format!(
            "| {} | {:.1} | {:.1} | {:.0} | {:.0} | {} | {fl} | {:.2} |\n",
            r.vehicles,
            r.server_cpu_pct,
            r.client_cpu_pct,
            r.latency_us.p50,
            r.latency_us.p99,
            r.latency_us.n,
            r.load[0]
        );
    }
    for r in runs {
        s += &format!(
            "{} vehicles: CPU window {:.1} s, client window {:.1} s; server: {}\n",
            r.vehicles, r.window_s, r.client_s, r.counts
        );
    }
    s
}
