//! `echelon-bench`: see the crate docs and BENCHMARKS.md.

use clap::{Parser, Subcommand};
use echelon_bench::frame_cost;
use echelon_bench::hop::{self, Placement, Transport};
use echelon_bench::report::{self, Results};
use echelon_bench::swarm::{self, Env};
use echelon_bench::wake_graph;
use echelon_core::scenario::ClockMode;
use echelon_runtime::placement::CpuPlacement;
use echelon_runtime::priority::Priorities;
use echelon_runtime::{say, say_part};
use std::path::PathBuf;
use std::time::Duration;

/// Simulated seconds of the single-process simulator behind a vehicle-frame's mathematics.
const MATH_SIM_S: f64 = 10.0;

/// Writes to standard output; a closed pipe (`| head`) ends the program quietly with status 0,
/// as every Echelon command does (`echelon_runtime::output`). Diagnostics go to standard error
/// through `echelon_runtime::say!`, which never fails the program.
fn show(args: std::fmt::Arguments<'_>) {
    match echelon_runtime::output::write_out(args) {
        Ok(()) => {}
        Err(echelon_runtime::exit::RunError::OutputClosed) => std::process::exit(0),
        Err(e) => {
            say!("echelon-bench: {e}");
            echelon_bus::diagnostics::report_dropped();
            std::process::exit(1);
        }
    }
}

/// `print!` through [`show`].
macro_rules! out {
    ($($arg:tt)*) => {
        show(format_args!($($arg)*))
    };
}

/// `println!` through [`show`].
macro_rules! outln {
    ($($arg:tt)*) => {
        show(format_args!("{}\n", format_args!($($arg)*)))
    };
}

#[derive(Debug, Parser)]
#[command(
    name = "echelon-bench",
    version,
    about = "What Echelon costs: one bus hop beside a Unix socket, UDP and a futex floor; mocap frame to command; real-time scale; lockstep speed; a soak for what grows"
)]
struct Cli {
    /// Folder of the Echelon binaries (plant-proc, mocap-emulator, leader-proc, follower-proc).
    /// Default: this executable's folder.
    #[arg(long, global = true)]
    bin_dir: Option<PathBuf>,
    /// Folder for each run's scenario and logs (kept only when a run fails).
    #[arg(long, global = true, default_value = "/tmp/echelon-bench")]
    work_dir: PathBuf,
    /// Airframes per plant process (`plant-proc --vehicles`, as `echelon run
    /// --plants-per-process`); 1: one process per airframe.
    #[arg(long, global = true, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    plants_per_process: u32,
    /// Scheduling of the mocap, brains and plants, as `echelon run --priorities`: off, nice
    /// (0, 1, 2) or fifo (SCHED_FIFO 3, 2, 1 where permitted, else nice).
    #[arg(long, global = true, value_enum, default_value_t = Priorities::Off)]
    priorities: Priorities,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// One hop between two processes: the bus, a Unix socket, UDP, and the futex floor.
    Hop {
        /// Timed round trips per transport and placement (after a tenth as many untimed).
        #[arg(long, default_value_t = 100_000)]
        messages: usize,
        /// Placements: "same" (both on vCPU 1), "cross" (vCPUs 0 and 1), or "both".
        #[arg(long, default_value = "both")]
        placement: String,
        /// Transports, comma-separated (default all).
        #[arg(long, value_enum, value_delimiter = ',')]
        transports: Option<Vec<Transport>>,
    },
    /// The peer of `hop` (started by it).
    #[command(hide = true)]
    HopPeer(hop::PeerArgs),
    /// Mocap frame to the followers' commands, real time, for N vehicles.
    FrameToCommand {
        vehicles: usize,
        /// Measured window, wall seconds (after start-up).
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
    },
    /// The live Foxglove server (echelon-foxglove) beside N vehicles in real time, one client
    /// (Foxglove's own, node) subscribed to every channel: the server's CPU and the latency from
    /// a sample's publication to its WebSocket frame in the client; the futex floor beside.
    Foxglove {
        /// Swarm sizes, comma-separated.
        #[arg(value_delimiter = ',', default_value = "16,64")]
        vehicles: Vec<usize>,
        /// Measured window, wall seconds (after start-up; the client measures 3 s longer).
        #[arg(long, default_value_t = 30.0)]
        seconds: f64,
        /// The client script (`npm ci --prefix tests/node` first).
        #[arg(long, default_value = "tests/node/foxglove_client.mjs")]
        client: PathBuf,
    },
    /// One swarm across two hosts over the Zenoh bridge (root: the hosts are network
    /// namespaces joined by a veth pair): one hop through the bridges beside bare Zenoh, the
    /// bus on one host and the futex floor; a real-time two-host swarm's bytes on the link and
    /// the bridges' CPU per vehicle; the largest two-host swarm at 50 Hz; lockstep speed on two
    /// hosts against one.
    Bridge {
        /// Timed round trips of each hop (after a tenth as many untimed).
        #[arg(long, default_value_t = 20_000)]
        messages: usize,
        /// Real-time two-host swarm sizes measured, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "30")]
        vehicles: Vec<usize>,
        /// Window of each of those, wall seconds.
        #[arg(long, default_value_t = 30.0)]
        seconds: f64,
        /// Sizes the two-host scale tries, in order (going up stops at the first failure);
        /// "none" for no scale.
        #[arg(long, value_delimiter = ',', default_value = "64,128,192")]
        scale_sizes: Vec<String>,
        /// Window of each scale run, wall seconds.
        #[arg(long, default_value_t = 60.0)]
        scale_seconds: f64,
        /// Lockstep swarm size, on one host then on two (0: none).
        #[arg(long, default_value_t = 30)]
        lockstep_vehicles: usize,
        /// Simulated seconds of each lockstep run.
        #[arg(long, default_value_t = 30.0)]
        lockstep_sim_s: f64,
        /// Also write the results as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// One end of the bridge bench's hop (started by it, in a host's network namespace).
    #[command(hide = true)]
    BridgePeer(echelon_bench::bridge::PeerArgs),
    /// The swarm's wake graph with nothing else in it: a mocap, N brains and their plant
    /// processes woken as a real-time swarm wakes them, by a futex each, with a 160-byte copy
    /// between; its CPU per vehicle-frame beside the futex handoff (same vCPU, this run).
    WakeGraph {
        /// Swarm sizes, comma-separated.
        #[arg(value_delimiter = ',', default_value = "16,64,256")]
        vehicles: Vec<usize>,
        /// Measured window, wall seconds (after a second of settling).
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// KiB of its own memory each process reads and writes per wake-up.
        #[arg(long, default_value_t = 0)]
        touch_kb: usize,
    },
    /// A process of the wake graph (started by it).
    #[command(hide = true)]
    WakeGraphPeer(echelon_bench::wake_graph::PeerArgs),
    /// The largest swarm that holds 50 Hz for the window with zero missed and late frames.
    Scale {
        /// Sizes to try, in order (going up stops at the first failure).
        #[arg(long, value_delimiter = ',', default_value = "256,320,384")]
        sizes: Vec<usize>,
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
    },
    /// Lockstep speed: simulated seconds per wall second for N vehicles.
    Lockstep {
        vehicles: usize,
        /// Simulated seconds measured (after start-up).
        #[arg(long, default_value_t = 60.0)]
        sim_s: f64,
        /// CPUs for the swarm, as `echelon run --cpus`: "auto", "all" or a list like "1".
        #[arg(long, default_value = "auto")]
        cpus: CpuPlacement,
    },
    /// Flies N vehicles in real time for `--minutes` and samples every process's memory, fds
    /// and threads, the swarm's files in /dev/shm and its root folder, the brains' missed
    /// frames and the machine's load every `--every-s`: writes processes.csv, swarm.csv,
    /// soak.png and verdict.txt into `--out` and prints the verdict (growth after minute 1).
    Soak {
        vehicles: usize,
        /// How long to fly after start-up, minutes.
        #[arg(long, default_value_t = 30.0)]
        minutes: f64,
        /// Seconds between two samples.
        #[arg(long, default_value_t = 60.0)]
        every_s: f64,
        /// Growth is measured from the first sample at or after this many seconds.
        #[arg(long, default_value_t = 60.0)]
        baseline_s: f64,
        /// Where the CSVs, the PNG and verdict.txt go.
        #[arg(long, default_value = "target/soak")]
        out: PathBuf,
    },
    /// Redraws a soak's PNG from its processes.csv and swarm.csv and prints its verdict.
    #[command(hide = true)]
    SoakReport {
        /// The soak's `--out` folder.
        dir: PathBuf,
        #[arg(long, default_value_t = 60.0)]
        baseline_s: f64,
        /// Where the PNG goes (default: soak.png in DIR).
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// Draws the PNG from figures given on the command line ("vehicles:cpu_total_pct" and
    /// "vehicles:speed" lists), e.g. from separate runs.
    #[command(hide = true)]
    PlotPoints {
        #[arg(long, value_delimiter = ',')]
        real_time: Vec<String>,
        #[arg(long, value_delimiter = ',')]
        lockstep: Vec<String>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Everything at the sizes: prints the table, writes results.json and the PNG.
    All {
        #[arg(long, default_value_t = 100_000)]
        messages: usize,
        #[arg(long, value_delimiter = ',', default_value = "1,16,64,256")]
        sizes: Vec<usize>,
        /// Window of each frame-to-command run, s.
        #[arg(long, default_value_t = 20.0)]
        f2c_seconds: f64,
        #[arg(long, value_delimiter = ',', default_value = "256,320,384")]
        scale_sizes: Vec<usize>,
        #[arg(long, default_value_t = 60.0)]
        scale_seconds: f64,
        #[arg(long, default_value_t = 60.0)]
        lockstep_sim_s: f64,
        /// Where results.json and bench-scale.png go.
        #[arg(long, default_value = "target/bench")]
        out: PathBuf,
    },
}

fn placements(s: &str) -> Result<Vec<Placement>, String> {
    let same = Placement {
        ping_cpu: 1,
        peer_cpu: 1,
    };
    let cross = Placement {
        ping_cpu: 0,
        peer_cpu: 1,
    };
    match s {
        "same" => Ok(vec![same]),
        "cross" => Ok(vec![cross]),
        "both" => Ok(vec![same, cross]),
        o => Err(format!("--placement {o:?}: expected same, cross or both")),
    }
}

fn run(cli: Cli) -> Result<(), String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let env = Env {
        bins: echelon_bench::bin_dir(cli.bin_dir.as_deref()),
        work: cli.work_dir.clone(),
        plants_per_process: cli.plants_per_process as usize,
        priorities: {
            let (p, fell_back) = cli.priorities.resolve();
            if let Some(why) = fell_back {
                say!("echelon-bench: {why}");
            }
            p
        },
    };
    let machine = echelon_bench::machine();
    match cli.cmd {
        Cmd::HopPeer(a) => hop::peer(&a),
        Cmd::WakeGraphPeer(a) => wake_graph::peer(&a),
        Cmd::WakeGraph {
            vehicles,
            seconds: window,
            touch_kb,
        } => {
            let floor = same_vcpu_futex_floor(&exe)?;
            let window = seconds("--seconds", window)?;
            let mut runs = Vec::new();
            for n in vehicles {
                let cfg = wake_graph::GraphConfig {
                    touch_kb,
                    ..wake_graph::GraphConfig::of_swarm(&env, n, window)
                };
                runs.push(wake_graph::run(&env, &exe, &cfg)?);
            }
            out!("{}", report::hop_table(&floor));
            out!(
                "{}",
                report::wake_graph_table(&runs, report::futex_same_vcpu_us(&floor))
            );
            Ok(())
        }
        Cmd::BridgePeer(a) => echelon_bench::bridge::peer(&a),
        Cmd::Bridge {
            messages,
            vehicles,
            seconds: window,
            scale_sizes,
            scale_seconds,
            lockstep_vehicles,
            lockstep_sim_s,
            json,
        } => {
            use echelon_bench::bridge;
            let scale_sizes = match &scale_sizes[..] {
                [none] if none == "none" => Vec::new(),
                list => list
                    .iter()
                    .map(|n| {
                        n.parse::<usize>()
                            .map_err(|_| format!("--scale-sizes {n:?}: expected a number"))
                    })
                    .collect::<Result<Vec<_>, _>>()?,
            };
            let cfg = bridge::BridgeConfig {
                messages,
                vehicles,
                window: seconds("--seconds", window)?,
                scale_sizes,
                scale_window: seconds("--scale-seconds", scale_seconds)?,
                lockstep_vehicles,
                lockstep_sim_s,
            };
            let r = bridge::run_all(&env, &exe, &cfg, &mut |line| {
                say!("echelon-bench: bridge: {line}")
            })?;
            out!("{}", bridge::table(&r));
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?;
                std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
                outln!("wrote {}", path.display());
            }
            Ok(())
        }
        Cmd::PlotPoints {
            real_time,
            lockstep,
            out,
        } => {
            let pair = |s: &str| -> Result<(usize, f64), String> {
                let (a, b) = s
                    .split_once(':')
                    .ok_or(format!("{s:?}: expected N:value"))?;
                Ok((
                    a.parse().map_err(|_| format!("{s:?}"))?,
                    b.parse().map_err(|_| format!("{s:?}"))?,
                ))
            };
            let mut rt = Vec::new();
            for s in &real_time {
                let (n, c) = pair(s)?;
                let mut r = swarm::RealTimeResult {
                    vehicles: n,
                    ..Default::default()
                };
                r.cost.cpu_total_pct = c;
                r.cost.cpu_per_vehicle_pct = c / n.max(1) as f64;
                rt.push(r);
            }
            let mut ls = Vec::new();
            for s in &lockstep {
                let (n, v) = pair(s)?;
                ls.push(swarm::LockstepResult {
                    vehicles: n,
                    speed: v,
                    ..Default::default()
                });
            }
            report::plot(&out, &rt, &ls)
        }
        Cmd::Soak {
            vehicles,
            minutes,
            every_s,
            baseline_s,
            out,
        } => soak(&env, vehicles, minutes, every_s, baseline_s, &out, &machine),
        Cmd::SoakReport {
            dir,
            baseline_s,
            png,
        } => {
            use echelon_bench::soak;
            let r = soak::load(&dir, seconds("--baseline-s", baseline_s)?)?;
            let png = png.unwrap_or_else(|| dir.join("soak.png"));
            soak::plot(&png, &r)?;
            let v = soak::verdict(&r.procs, &r.swarm_rows, r.base);
            out!("{}", soak::verdict_table(&v));
            out!("{}", soak::over_time_table(&r.swarm_rows));
            outln!("wrote {}", png.display());
            Ok(())
        }
        Cmd::Hop {
            messages,
            placement,
            transports,
        } => {
            let t = transports.unwrap_or(Transport::ALL.to_vec());
            let r = hop::run_all(&exe, messages, &placements(&placement)?, &t)?;
            out!("{}", report::hop_table(&r));
            Ok(())
        }
        Cmd::FrameToCommand {
            vehicles,
            seconds: window_s,
        } => {
            let floor = same_vcpu_futex_floor(&exe)?;
            let window = seconds("--seconds", window_s)?;
            let r = swarm::real_time(&env, vehicles, window)?;
            let math = frame_cost::mathematics(vehicles, MATH_SIM_S)?;
            let rs = [r];
            out!(
                "{}",
                report::real_time_table("mocap frame to command, real time, 50 Hz", &rs)
            );
            out!("{}", report::cost_table(&rs));
            let futex = report::futex_same_vcpu_us(&floor);
            let graph = wake_graph::run(
                &env,
                &exe,
                &wake_graph::GraphConfig::of_swarm(&env, vehicles, window),
            )?;
            let mut vf = [frame_cost::vehicle_frame(&rs[0], futex, &math)];
            vf[0].set_graph(&graph);
            out!("{}", report::vehicle_frame_table(&vf));
            out!("{}", report::wake_graph_table(&[graph], futex));
            Ok(())
        }
        Cmd::Foxglove {
            vehicles,
            seconds,
            client,
        } => {
            let mut runs = Vec::new();
            for n in vehicles {
                runs.push(echelon_bench::foxglove::live(
                    &env,
                    n,
                    Duration::from_secs_f64(seconds),
                    &client,
                )?);
            }
            // The day's floor, as the other figures have it: after the swarms (it pins this
            // process, which the swarms' processes would inherit), then unpinned.
            let floor = hop::run_one(
                &exe,
                Transport::Futex,
                hop::Placement {
                    ping_cpu: 0,
                    peer_cpu: 1,
                },
                20_000,
            );
            let _ = echelon_bench::procs::unpin();
            out!(
                "{}",
                echelon_bench::foxglove::table(&runs, floor.as_ref().ok())
            );
            Ok(())
        }
        Cmd::Scale { sizes, seconds } => {
            let (best, runs) = swarm::scale(&env, &sizes, Duration::from_secs_f64(seconds), |r| {
                say!(
                    "echelon-bench: {} vehicles: {}",
                    r.vehicles,
                    if r.held_rate {
                        "held 50 Hz"
                    } else {
                        "did not hold 50 Hz"
                    }
                )
            })?;
            out!("{}", report::real_time_table("real-time scale", &runs));
            out!("{}", report::cost_table(&runs));
            match best {
                Some(n) => outln!("largest swarm at 50 Hz: {n} vehicles"),
                None => outln!("largest swarm at 50 Hz: none (no size held 50 Hz)"),
            }
            Ok(())
        }
        Cmd::Lockstep {
            vehicles,
            sim_s,
            cpus,
        } => {
            let r = swarm::lockstep(&env, vehicles, sim_s, &cpus)?;
            out!("{}", report::lockstep_table(&[r]));
            Ok(())
        }
        Cmd::All {
            messages,
            sizes,
            f2c_seconds,
            scale_sizes,
            scale_seconds,
            lockstep_sim_s,
            out,
        } => {
            let mut r = Results {
                machine,
                command: std::env::args().collect::<Vec<_>>().join(" "),
                ..Results::default()
            };
            say!("echelon-bench: one hop, {messages} round trips per transport and placement");
            r.hop = hop::run_all(&exe, messages, &placements("both")?, &Transport::ALL)?;
            say_part!("{}", report::hop_table(&r.hop));
            r.plants_per_process = env.plants_per_process;
            r.priorities = format!("{:?}", env.priorities).to_lowercase();
            let futex = report::futex_same_vcpu_us(&r.hop);
            for &n in &sizes {
                say!("echelon-bench: frame to command, {n} vehicles, {f2c_seconds} s");
                let window = seconds("--f2c-seconds", f2c_seconds)?;
                match swarm::real_time(&env, n, window) {
                    Ok(x) => {
                        match frame_cost::mathematics(n, MATH_SIM_S) {
                            Ok(m) => {
                                r.vehicle_frame
                                    .push(frame_cost::vehicle_frame(&x, futex, &m));
                                r.mathematics.push(m);
                            }
                            Err(e) => r.errors.push(format!("mathematics, {n} vehicles: {e}")),
                        }
                        r.frame_to_command.push(x);
                    }
                    Err(e) => r
                        .errors
                        .push(format!("frame to command, {n} vehicles: {e}")),
                }
                say!("echelon-bench: the bare wake graph, {n} vehicles, {f2c_seconds} s");
                match wake_graph::run(
                    &env,
                    &exe,
                    &wake_graph::GraphConfig::of_swarm(&env, n, window),
                ) {
                    Ok(g) => {
                        if let Some(v) = r.vehicle_frame.iter_mut().find(|v| v.vehicles == n) {
                            v.set_graph(&g);
                        }
                        r.wake_graph.push(g);
                    }
                    Err(e) => r.errors.push(format!("wake graph, {n} vehicles: {e}")),
                }
            }
            say!("echelon-bench: scale, {scale_sizes:?} vehicles, {scale_seconds} s each");
            match swarm::scale(
                &env,
                &scale_sizes,
                Duration::from_secs_f64(scale_seconds),
                |x| {
                    say!(
                        "echelon-bench:   {} vehicles: held 50 Hz: {}",
                        x.vehicles,
                        x.held_rate
                    )
                },
            ) {
                Ok((best, runs)) => {
                    r.largest_real_time_swarm = best;
                    r.scale = runs;
                }
                Err(e) => r.errors.push(format!("scale: {e}")),
            }
            for &n in &sizes {
                // As `echelon run` places it (auto), and unpinned where auto pins.
                let mut placements = vec![CpuPlacement::Auto];
                if CpuPlacement::Auto.resolve(ClockMode::Lockstep, n).is_some() {
                    placements.push(CpuPlacement::All);
                }
                for p in &placements {
                    say!("echelon-bench: lockstep, {n} vehicles, {lockstep_sim_s} sim s, cpus {p}");
                    match swarm::lockstep(&env, n, lockstep_sim_s, p) {
                        Ok(x) => r.lockstep.push(x),
                        Err(e) => r.errors.push(format!("lockstep, {n} vehicles: {e}")),
                    }
                }
            }
            out!("{}", report::table(&r));
            std::fs::create_dir_all(&out).map_err(|e| e.to_string())?;
            let json = serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?;
            std::fs::write(out.join("results.json"), json).map_err(|e| e.to_string())?;
            let mut rt = r.frame_to_command.clone();
            rt.extend(r.scale.iter().cloned());
            report::plot(&out.join("bench-scale.png"), &rt, &r.lockstep)?;
            outln!(
                "wrote {} and {}",
                out.join("results.json").display(),
                out.join("bench-scale.png").display()
            );
            Ok(())
        }
    }
}

/// The futex handoff between two processes on one vCPU, 20 000 round trips: the floor printed
/// beside a vehicle-frame and a wake graph.
fn same_vcpu_futex_floor(exe: &std::path::Path) -> Result<Vec<hop::HopResult>, String> {
    hop::run_all(exe, 20_000, &placements("same")?, &[Transport::Futex])
}

/// A duration from a command-line number of seconds, or what is wrong with it.
fn seconds(flag: &str, s: f64) -> Result<Duration, String> {
    Duration::try_from_secs_f64(s)
        .map_err(|_| format!("{flag} {s}: expected a number of seconds ≥ 0"))
}

fn soak(
    env: &Env,
    vehicles: usize,
    minutes: f64,
    every_s: f64,
    baseline_s: f64,
    out: &std::path::Path,
    machine: &report::Machine,
) -> Result<(), String> {
    use echelon_bench::soak::{self, SoakConfig};
    let cfg = SoakConfig {
        vehicles,
        duration: seconds("--minutes", minutes * 60.0)?,
        every: seconds("--every-s", every_s)?,
        baseline: seconds("--baseline-s", baseline_s)?,
    };
    cfg.validate()?;
    let stop = echelon_runtime::signals::StopFlag::install()
        .map_err(|e| format!("installing the SIGINT/SIGTERM handlers: {e}"))?;
    let header = format!(
        "command: {}\nmachine: {}, {} vCPU, {:.1} GiB, Linux {}, {}\n{} vehicles ({} processes), real time, {} min, a sample every {} s\n",
        std::env::args().collect::<Vec<_>>().join(" "),
        machine.cpu_model,
        machine.vcpus,
        machine.mem_gib,
        machine.kernel,
        machine.date_utc,
        vehicles,
        2 * vehicles + 1,
        minutes,
        every_s
    );
    eprint!("{header}");
    let r = soak::run(env, &cfg, &|| stop.is_set(), |row| {
        eprintln!(
            "echelon-bench: soak sample {} at {:.0} s: load {:.2}, {} alive, RSS {:.1} MiB, {} fds, {} /dev/shm files, {} root files, {} missed, {} late",
            row.sample,
            row.t_s,
            row.load[0],
            row.alive,
            row.rss_kib as f64 / 1024.0,
            row.fds,
            row.shm_files,
            row.root_files,
            row.frames_missed,
            row.frames_late
        )
    })?;
    let o = soak::write(out, &r, &header)?;
    let v = soak::verdict(&r.procs, &r.swarm_rows, r.base);
    say!("{}", soak::verdict_table(&v));
    say!("{}", soak::over_time_table(&r.swarm_rows));
    outln!(
        "wrote {}, {}, {} and {}",
        o.procs_csv.display(),
        o.swarm_csv.display(),
        o.png.display(),
        o.verdict.display()
    );
    let mut bad = Vec::new();
    if let Some(s) = &r.stopped {
        bad.push(s.clone());
    }
    for l in &r.leftovers {
        bad.push(format!("left behind after the swarm was reaped: {l}"));
    }
    if bad.is_empty() {
        outln!(
            "every process reaped; nothing left in /dev/shm/{}* or under the root folder",
            echelon_bus::namespace_prefix(&r.swarm).unwrap_or_default()
        );
        Ok(())
    } else {
        Err(bad.join("; "))
    }
}

fn main() {
    let cli = Cli::parse();
    let result = run(cli);
    if let Err(e) = &result {
        say!("echelon-bench: {e}");
    }
    echelon_bus::diagnostics::report_dropped();
    if result.is_err() {
        std::process::exit(1);
    }
}
