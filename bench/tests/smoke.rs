//! Smoke runs of every benchmark at a tiny size, so that none of them rots. They assert only
//! that each produces finite numbers: a benchmark is never a pass/fail test, and these runs
//! share a 2-vCPU machine with everything else.

use echelon_bench::hop::{self, Placement, Transport};
use echelon_bench::report::{self, Results};
use echelon_bench::swarm::{self, Env};
use echelon_runtime::placement::CpuPlacement;
use std::path::Path;
use std::time::Duration;

/// target/<profile>, with every workspace binary built once (the integration tests' harness).
fn bins() -> &'static Path {
    echelon_tests::bin_dir()
}

fn env() -> Env {
    Env {
        bins: bins().to_path_buf(),
        work: std::env::temp_dir().join("echelon-bench-smoke"),
        plants_per_process: 1,
        priorities: echelon_runtime::priority::Priorities::Off,
    }
}

#[test]
fn hop_smoke() {
    let exe = bins().join("echelon-bench");
    let placements = [
        Placement {
            ping_cpu: 0,
            peer_cpu: 0,
        },
        Placement {
            ping_cpu: 0,
            peer_cpu: 1 % std::thread::available_parallelism().map_or(1, |n| n.get()),
        },
    ];
    let r = hop::run_all(&exe, 1000, &placements, &Transport::ALL).expect("hop");
    assert_eq!(r.len(), 8);
    for h in &r {
        let o = h.one_way_us;
        assert_eq!(o.n, 1000);
        assert!(
            o.p50.is_finite() && o.p99.is_finite() && o.p999.is_finite(),
            "{h:?}"
        );
    }
    assert!(!report::hop_table(&r).is_empty());
}

#[test]
fn frame_to_command_smoke() {
    let r = swarm::real_time(&env(), 3, Duration::from_secs(3)).expect("real time");
    assert_eq!(r.vehicles, 3);
    assert!(r.frames > 0);
    let f = r.frame_to_command_us;
    assert!(f.n > 0 && f.p50.is_finite() && f.p99.is_finite(), "{r:?}");
    assert!(
        r.cost.cpu_total_pct.is_finite() && r.cost.rss_kib[1] > 0,
        "{r:?}"
    );
    assert!(swarm::shm_footprint("nonexistent-swarm").0 == 0);
}

#[test]
fn plants_per_process_and_vehicle_frame_smoke() {
    // 5 vehicles, 2 airframes per plant process in the layout's order (2 + 2 + 1), so 1 mocap +
    // 3 plants + 5 brains.
    let env = Env {
        plants_per_process: 2,
        ..env()
    };
    let r = swarm::real_time(&env, 5, Duration::from_secs(3)).expect("real time");
    assert_eq!((r.vehicles, r.plants_per_process), (5, 2));
    assert_eq!(r.cost.processes, 9, "{r:?}");
    assert!(r.frame_to_command_us.n > 0, "{r:?}");
    assert!(r.cost.cpu_plants_per_vehicle_pct > 0.0, "{r:?}");
    let math = echelon_bench::frame_cost::mathematics(5, 1.0).expect("mathematics");
    assert_eq!(math.frames, 50);
    assert!(math.us_per_vehicle_frame > 0.0, "{math:?}");
    let v = echelon_bench::frame_cost::vehicle_frame(&r, 2.0, &math);
    assert!((v.wakeups - (1.0 + 0.6 + 0.2)).abs() < 1e-12, "{v:?}");
    assert!(v.measured_wakeups > 0.0, "{v:?}");
    assert!(
        v.measured_us > 0.0 && v.ratio.is_finite() && v.floor_us > math.us_per_vehicle_frame,
        "{v:?}"
    );
    assert!(report::vehicle_frame_table(&[v]).contains("x floor"));
    let ls = swarm::lockstep(&env, 5, 2.0, &CpuPlacement::All).expect("lockstep");
    assert_eq!(ls.cost.processes, 9, "{ls:?}");
    assert!(ls.speed > 0.0, "{ls:?}");
}

#[test]
fn lockstep_smoke() {
    let r = swarm::lockstep(&env(), 3, 5.0, &CpuPlacement::Auto).expect("lockstep");
    assert!(r.speed.is_finite() && r.speed > 0.0, "{r:?}");
    assert!(r.sim_s >= 5.0);
}

#[test]
fn scale_and_report_smoke() {
    let (best, runs) = swarm::scale(&env(), &[2], Duration::from_secs(2), |_| {}).expect("scale");
    assert_eq!(runs.len(), 1);
    assert!(best.is_none_or(|b| b == 2));
    let ls = swarm::lockstep(&env(), 1, 2.0, &CpuPlacement::All).expect("lockstep");
    let r = Results {
        machine: echelon_bench::machine(),
        scale: runs.clone(),
        frame_to_command: runs,
        lockstep: vec![ls],
        ..Results::default()
    };
    assert!(report::table(&r).contains("lockstep"));
    let png = std::env::temp_dir().join(format!("echelon-bench-smoke-{}.png", std::process::id()));
    report::plot(&png, &r.frame_to_command, &r.lockstep).expect("plot");
    let bytes = std::fs::read(&png).expect("png");
    assert!(bytes.starts_with(b"\x89PNG"));
    let _ = std::fs::remove_file(&png);
    let json = serde_json::to_string(&r).expect("json");
    assert!(json.contains("frame_to_command_us"));
}

#[test]
fn soak_smoke() {
    use echelon_bench::soak::{self, SoakConfig};
    let cfg = SoakConfig {
        vehicles: 3,
        duration: Duration::from_secs(6),
        every: Duration::from_secs(2),
        baseline: Duration::from_secs(2),
    };
    let mut seen = 0;
    let r = soak::run(&env(), &cfg, &|| false, |_| seen += 1).expect("soak");
    assert_eq!(r.stopped, None);
    assert!(r.leftovers.is_empty(), "{:?}", r.leftovers);
    assert!(echelon_bus::shm_files_of(&r.swarm).is_ok_and(|f| f.is_empty()));
    // 4 samples (0, 2, 4, 6 s) of 7 swarm processes and the bench
    assert_eq!((seen, r.swarm_rows.len(), r.procs.len()), (4, 4, 32));
    assert!(
        r.procs
            .iter()
            .all(|p| p.alive && p.rss_kib > 0 && p.fds > 0)
    );
    assert!(r.swarm_rows.iter().all(|s| s.alive == 7 && s.shm_files > 0));
    let v = soak::verdict(&r.procs, &r.swarm_rows, r.base);
    let kinds: Vec<&str> = v.kinds.iter().map(|k| k.kind.as_str()).collect();
    assert_eq!(kinds, ["mocap", "plant", "leader", "follower", "bench"]);
    assert!(v.kinds.iter().all(|k| k.worst_end.0.is_finite()), "{v:?}");
    let out = std::env::temp_dir().join(format!("echelon-bench-soak-{}", std::process::id()));
    let o = soak::write(&out, &r, "smoke\n").expect("write");
    let png = std::fs::read(&o.png).expect("png");
    assert!(png.starts_with(b"\x89PNG"));
    let csv = std::fs::read_to_string(&o.procs_csv).expect("csv");
    assert_eq!(csv.lines().count(), 33);
    assert!(std::fs::read_to_string(&o.verdict).is_ok_and(|t| t.contains("growth from sample 1")));
    let _ = std::fs::remove_dir_all(&out);
}

/// `echelon-bench bridge` at a tiny size: its hops, a two-host swarm, the scale and lockstep on
/// one host and two. Needs root (network namespaces): skipped with a notice without, never
/// under CI.
#[test]
fn bridge_smoke() {
    if !echelon_tests::hosts::can_make_hosts() {
        echelon_tests::skip_outside_ci(
            "bridge_smoke",
            "the bridge bench makes network namespaces, which needs root",
            "CI runs as root",
        );
        return;
    }
    let json = std::env::temp_dir().join(format!(
        "echelon-bench-bridge-smoke-{}.json",
        std::process::id()
    ));
    let out = std::process::Command::new(bins().join("echelon-bench"))
        .args([
            "bridge",
            "--messages",
            "300",
            "--vehicles",
            "3",
            "--seconds",
            "2",
            "--scale-sizes",
            "3",
            "--scale-seconds",
            "2",
            "--lockstep-vehicles",
            "3",
            "--lockstep-sim-s",
            "2",
            "--json",
        ])
        .arg(&json)
        .output()
        .expect("running echelon-bench bridge");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("(floor)") && stdout.contains("lockstep"),
        "{stdout}"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("parse");
    let _ = std::fs::remove_file(&json);
    let positive = |v: &serde_json::Value| v.as_f64().is_some_and(|x| x.is_finite() && x > 0.0);
    let hops = r["hops"].as_array().expect("hops");
    assert_eq!(hops.len(), 4, "{r}");
    assert!(
        hops[3]["what"]
            .as_str()
            .is_some_and(|w| w.contains("floor"))
    );
    for h in hops {
        let o = &h["one_way_us"];
        assert_eq!(o["n"], 300, "{h}");
        assert!(positive(&o["p50"]) && positive(&o["p99"]), "{h}");
    }
    for run in [&r["real_time"][0], &r["scale"][0]] {
        let link = &run["link"];
        assert!(positive(&link["bytes_per_s_per_vehicle"]), "{run}");
        assert!(positive(&link["bridge_cpu_per_vehicle_pct"]), "{run}");
        assert!(
            run["run"]["frames"].as_u64().is_some_and(|f| f > 0),
            "{run}"
        );
        assert!(positive(&run["run"]["frame_to_command_us"]["p50"]), "{run}");
    }
    let lockstep = r["lockstep"].as_array().expect("lockstep");
    assert_eq!(lockstep.len(), 2, "{r}");
    assert!(lockstep.iter().all(|l| positive(&l["speed"])), "{r}");
}

#[test]
fn wake_graph_smoke() {
    use echelon_bench::wake_graph::{self, GraphConfig};
    let exe = bins().join("echelon-bench");
    let env = Env {
        work: std::env::temp_dir().join("echelon-bench-smoke-graph"),
        ..env()
    };
    // 5 vehicles, 2 airframes per plant process: 1 mocap + 3 plants + 5 brains.
    let cfg = GraphConfig {
        vehicles: 5,
        per_plant: 2,
        window: Duration::from_secs(2),
        touch_kb: 16,
    };
    let g = wake_graph::run(&env, &exe, &cfg).expect("wake graph");
    assert_eq!((g.vehicles, g.plants_per_process, g.touch_kb), (5, 2, 16));
    assert!(g.frames > 0, "{g:?}");
    // every (vehicle, frame) of the window is either a latency or a missing command
    assert_eq!(
        g.frame_to_command_us.n as u64 + g.missing_commands,
        5 * g.frames,
        "{g:?}"
    );
    assert!(
        g.frame_to_command_us.n > 0 && g.frame_to_command_us.p50.is_finite(),
        "{g:?}"
    );
    assert!(
        g.brain_us > 0.0 && g.plant_us > 0.0 && g.mocap_us > 0.0,
        "{g:?}"
    );
    assert!(
        (g.wakeups - (1.0 + 3.0 / 5.0 + 1.0 / 5.0)).abs() < 1e-12,
        "{g:?}"
    );
    assert!(g.measured_wakeups > 0.0, "{g:?}");
    // the shared file is gone
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&format!("echelon-bench-graph-{}x", std::process::id())))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    let table = report::wake_graph_table(&[g], 2.0);
    assert!(table.lines().count() == 4, "{table}");
}

/// The processes whose command line mentions `needle` (from /proc/*/cmdline).
fn processes_mentioning(needle: &str) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .expect("/proc")
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .is_ok_and(|c| String::from_utf8_lossy(&c).contains(needle))
        })
        .collect()
}

#[test]
fn a_killed_wake_graph_takes_its_processes_with_it() {
    let exe = bins().join("echelon-bench");
    let work =
        std::env::temp_dir().join(format!("echelon-bench-smoke-kill-{}", std::process::id()));
    let mut bench = std::process::Command::new(&exe)
        .args([
            "--work-dir",
            &work.display().to_string(),
            "wake-graph",
            "3",
            "--seconds",
            "60",
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("starting echelon-bench");
    // the graph's shared file, whatever the run's number: /dev/shm/echelon-bench-graph-<pid>x<n>
    let shm = format!("/dev/shm/echelon-bench-graph-{}x", bench.id());
    let remove_shm = || {
        for e in std::fs::read_dir("/dev/shm").expect("/dev/shm").flatten() {
            if e.path().display().to_string().starts_with(&shm) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    };
    // the graph's 1 mocap + 3 plants + 3 brains, once the futex floor before it is done
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while processes_mentioning(&shm).len() < 7 {
        if std::time::Instant::now() > deadline || bench.try_wait().ok().flatten().is_some() {
            let _ = bench.kill();
            let _ = bench.wait();
            for pid in processes_mentioning(&shm) {
                // SAFETY: SIGKILL to a wake-graph child this test's bench started.
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
            }
            remove_shm();
            panic!("the wake graph's 7 processes never all ran");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    bench.kill().expect("SIGKILL to the bench");
    bench.wait().expect("reaping the bench");
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let mut left = processes_mentioning(&shm);
    while !left.is_empty() && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
        left = processes_mentioning(&shm);
    }
    for &pid in &left {
        // SAFETY: as above; only reached when the test is about to fail.
        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    }
    remove_shm();
    let _ = std::fs::remove_dir_all(&work);
    assert!(
        left.is_empty(),
        "still running 10 s after the bench was killed: {left:?}"
    );
}
