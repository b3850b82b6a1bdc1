//! `echelon run`: flies a scenario as real processes. It spawns the motion-capture emulator, one
//! plant and one brain per vehicle (`leader-proc`, `follower-proc`, or the vehicle's own
//! `brain_command`: [`crate::external_brain`]), watches the bus (the clock, every truth, status and reference)
//! to show a live status line and compute the run's summary ([`echelon_core::summary`]), stops
//! everything cleanly after `--duration-s` of sim time or on Ctrl-C, and prints the summary table
//! (and writes it as JSON with `--summary FILE`).
//!
//! Its [`crate::supervisor`] restarts a process that fails, as the scenario's `[supervision]`
//! allows; the run exits 4 ([`RunError::FailedForGood`]) when one failed for good, or when the
//! run could no longer progress and was stopped: its mocap emulator or every brain gone for
//! good, or no new frame for `supervision.stall_timeout_s`.
//!
//! Nothing it does is needed to fly: `scripts/` starts the same processes by hand. Its children
//! get `PR_SET_PDEATHSIG` = SIGTERM, so a launcher that dies does not leave them flying. In
//! lockstep the launcher is an observer of the clock: the mocap does not run more than a few
//! frames ahead of its acknowledgement, so its summary sees every frame.

use crate::args::parse_clock;
use crate::exit::RunError;
use crate::external_brain::ExternalBrain;
use crate::fault_schedule::{FaultEnv, FaultScheduler};
use crate::placement::CpuPlacement;
use crate::share::{HostFrom, HostShare, share_of};
use crate::signals::StopFlag;
use crate::supervisor::{ProcessSpec, Supervisor};
use echelon_bus::{
    Bus, CLOCK_SOURCE, FAULT_SOURCE, Publisher, Subscriber, TopicKind, WaitOutcome, Waiter,
    remove_swarm_namespace,
};
use echelon_core::faults::{Fault, FaultTarget, Phase};
use echelon_core::handover::Handover;
use echelon_core::names::validate_name as check_name;
use echelon_core::scenario::{ClockMode, DEFAULT_SCENARIO, Scenario, ValidScenario};
use echelon_core::summary::{RunSummary, SummaryBuilder, VehicleSample};
use echelon_core::supervision::ProcessKind;
use echelon_messages::{BrainState, FaultEvent, Reference, Status, Tick, Truth};
use echelon_recorder::RecordingStopped;
use std::collections::{BTreeSet, VecDeque};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `echelon`: the launcher.
#[derive(Debug, clap::Parser)]
#[command(
    name = "echelon",
    version,
    about = "Echelon: leader-following formation flight of quadrotor swarms, one process per vehicle"
)]
pub struct EchelonArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: EchelonCommand,
}

/// The launcher's commands.
#[derive(Debug, clap::Subcommand)]
pub enum EchelonCommand {
    /// Fly a scenario: spawn every process, supervise, summarise, stop cleanly.
    Run(RunArgs),
    /// Check a scenario and print it with every default filled in.
    Check {
        /// Scenario file or built-in name.
        scenario: String,
    },
    /// List the built-in scenarios.
    Scenarios,
    /// Show the live state of a running swarm (every brain's status), e.g. one started by hand.
    Watch(WatchArgs),
    /// Draw a recording's figures (PNG): paths, heights, generator and tracking errors,
    /// velocities and distances, as in the paper's figures 7-15.
    Plot {
        /// The recording (.mcap).
        recording: PathBuf,
        /// Folder for the figures. Default: the recording's folder.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The summary table of a recording, computed from the recording alone, with the paper's
    /// figures beside ours for the paper's scenarios.
    Report {
        /// The recording (.mcap).
        recording: PathBuf,
    },
    /// Export a recording as one CSV file per topic (for MATLAB and pandas).
    Export {
        /// The recording (.mcap).
        recording: PathBuf,
        /// Folder for the CSV files.
        #[arg(long)]
        csv: PathBuf,
    },
    /// Inject a fault into a running swarm, launched or started by hand: kill, term or freeze
    /// a process (`f1/brain`, `f1/plant`, `mocap`, `recorder`), or have the mocap lose, blur or
    /// delay a vehicle's poses, or flood its topics (`f1`).
    Inject(crate::inject::InjectArgs),
    /// Fly N lockstep runs of a scenario (fault ranges and seeds drawn per run, optionally a
    /// grid of parameters) on every CPU, resumably, and tabulate the recovery metrics per
    /// fault kind (table.csv, table.md, recovery.png).
    Campaign(crate::campaign::CampaignArgs),
    /// Remove a stopped swarm's iceoryx2 files (its root folder and its files in /dev/shm).
    /// Refuses while any of its processes is alive.
    Clean {
        /// The swarm.
        #[arg(long)]
        swarm: String,
    },
    /// Serve a running swarm live to Foxglove over WebSocket (open ws://ADDR in Foxglove): every
    /// vehicle's truth, pose, command, reference and status, the clock and the faults, as a
    /// recording carries them. Runs `echelon-foxglove` until Ctrl-C.
    Foxglove(crate::foxglove::FoxgloveArgs),
}

/// `echelon watch`.
#[derive(Debug, Clone, clap::Args)]
pub struct WatchArgs {
    /// The swarm to watch.
    #[arg(long, default_value = "echelon")]
    pub swarm: String,
    /// Print one table after a second and exit.
    #[arg(long)]
    pub once: bool,
}

/// `echelon run`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Scenario TOML file or built-in name. Default: section-4, the paper's lab experiment
    /// (three vehicles, real time).
    pub scenario: Option<String>,
    /// Sim time to fly, s. Default: the scenario's duration_s.
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Clock mode: "real-time" or "lockstep". Default: the scenario's.
    #[arg(long, value_parser = parse_clock)]
    pub clock: Option<ClockMode>,
    /// Swarm name (the iceoryx2 namespace). Default: echelon-<pid>.
    #[arg(long)]
    pub swarm: Option<String>,
    /// Write the summary as JSON to this file.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Folder for the run's files (scenario copy, process logs). Default: runs/<scenario>-<time>.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Folder holding the process binaries. Default: the launcher's own folder.
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Mocap seed (overrides the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// No live status line.
    #[arg(long)]
    pub quiet: bool,
    /// Do not record (by default the run is recorded into <run-dir>/recording.mcap).
    #[arg(long)]
    pub no_record: bool,
    /// CPUs for the swarm's processes: "auto" (a lockstep swarm of up to 4 vehicles on one vCPU,
    /// where it runs 1.2-3.6x faster), "all", or CPU numbers like "1" or "0,1".
    #[arg(long, default_value = "auto")]
    pub cpus: CpuPlacement,
    /// Lockstep: wall time after which the mocap drops a silent plant from the barrier, ms.
    /// Default: the mocap emulator's (1000). A longer one keeps a lockstep run deterministic on
    /// a machine so loaded that a live plant can be starved for seconds.
    #[arg(long)]
    pub barrier_timeout_ms: Option<u64>,
    /// Lockstep: one more observer the clock waits for (repeatable): a process of your own that
    /// reads the flight live, such as a Python tap (the `echelon` package), and acknowledges
    /// each frame it has read by publishing a Tick with that frame number on
    /// <swarm>/<NAME>/frame. The clock runs at most 8 frames ahead of its acknowledgement, so it
    /// reads every frame with no gap; one silent for 10 s is no longer waited for (until it keeps
    /// up again). Start it before the run's first frames, or within those 10 s. Ignored in real
    /// time (nothing waits there).
    #[arg(long = "observer", value_name = "NAME")]
    pub observers: Vec<String>,
    /// Serve the flight live to Foxglove over WebSocket on ADDR (default 127.0.0.1:8765; port 0:
    /// any free port, printed) with `echelon-foxglove`, stopped at the end. Outside the lockstep
    /// barrier: a slow, vanished or killed server never changes the flight. Give the scenario
    /// before it (or write --foxglove=ADDR).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::foxglove::DEFAULT_LISTEN)]
    pub foxglove: Option<String>,
    /// In a scenario that spans hosts (`[[hosts]]`): the host this is. `echelon run --host NAME`
    /// on each host starts that host's vehicles and its bridge (`echelon-bridge`); the first
    /// host also runs the mocap and the recorder and prints the summary. Default:
    /// $ECHELON_HOST.
    #[arg(long, value_name = "NAME")]
    pub host: Option<String>,
    /// How many vehicles' airframes one `plant-proc` hosts (`plant-proc --vehicles a,b,c`, in
    /// the scenario's order, per host): fewer processes and wake-ups per frame, but a crash or a
    /// kill of one such process takes all of its airframes out, so it is refused with a
    /// `[[faults]]` entry on a plant. Default 1: one airframe per process.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub plants_per_process: u32,
    /// Scheduling of the mocap, the brains and the plants: "off" (the default scheduler for
    /// all), "nice" (nice 0, 1, 2: the mocap first, the plants last), "fifo" (SCHED_FIFO 3, 2, 1
    /// where permitted, else as "nice", said once). The launcher, recorder and bridge are left
    /// as they are.
    #[arg(long, value_enum, default_value_t = crate::priority::Priorities::Off)]
    pub priorities: crate::priority::Priorities,
}

/// Removes the recorders' reserve files (`.<recording>.reserve`) left in `run_dir`.
fn remove_seal_reserves(run_dir: &Path) {
    let Ok(entries) = std::fs::read_dir(run_dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && name.ends_with(".mcap.reserve") {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

fn open_recording(path: &Path) -> Result<echelon_recorder::Recording, RunError> {
    let rec = echelon_recorder::Recording::open(path)
        .map_err(|e| RunError::Usage(format!("{}: {e}", path.display())))?;
    if !rec.complete {
        match &rec.stopped_early {
            Some(s) => crate::say!("echelon: {}: {s}; reading what it holds", path.display()),
            None => crate::say!(
                "echelon: {} was not closed properly (recorder killed?); reading what was written",
                path.display()
            ),
        }
    }
    Ok(rec)
}

/// Runs the launcher.
pub fn run(args: EchelonArgs) -> Result<(), RunError> {
    match args.command {
        EchelonCommand::Run(r) => run_scenario(&r).map(|_| ()),
        EchelonCommand::Campaign(c) => crate::campaign::run(&c),
        EchelonCommand::Check { scenario } => {
            let s = Scenario::load_or_builtin(&scenario)?;
            for w in s.warnings() {
                crate::say!("warning: {w}");
            }
            crate::out!("{}", s.to_toml())
        }
        EchelonCommand::Watch(w) => watch(&w),
        EchelonCommand::Foxglove(f) => crate::foxglove::exec(&f),
        EchelonCommand::Inject(i) => crate::inject::run_inject(&i),
        EchelonCommand::Plot { recording, out } => {
            let rec = open_recording(&recording)?;
            let dir = out.unwrap_or_else(|| {
                recording
                    .parent()
                    .map(Path::to_path_buf)
                    .unwrap_or_default()
            });
            let files =
                echelon_recorder::plot(&rec, &dir).map_err(|e| RunError::failed("plotting", e))?;
            for f in files {
                crate::outln!("{}", f.display())?;
            }
            Ok(())
        }
        EchelonCommand::Report { recording } => {
            let rec = open_recording(&recording)?;
            let r = echelon_recorder::report(&rec).map_err(|e| RunError::failed("reporting", e))?;
            crate::out!("{r}")
        }
        EchelonCommand::Export { recording, csv } => {
            let rec = open_recording(&recording)?;
            let files = echelon_recorder::export_csv(&rec, &csv)
                .map_err(|e| RunError::failed("exporting", e))?;
            crate::outln!("{} CSV files in {}", files.len(), csv.display())
        }
        EchelonCommand::Clean { swarm } => {
            check_name(&swarm).map_err(|m| RunError::Usage(format!("--swarm: {m}")))?;
            remove_swarm_namespace(&swarm)
                .map(|r| crate::say!("echelon: swarm {swarm:?}: {r}"))
                .map_err(|e| RunError::failed(&format!("cleaning swarm {swarm:?}"), e))
        }
        EchelonCommand::Scenarios => {
            for (name, _) in echelon_core::scenario::BUILTIN {
                let s = Scenario::builtin(name)?;
                crate::outln!("{name:<14} {}", s.description)?;
            }
            Ok(())
        }
    }
}

/// What the launcher watches of one vehicle.
struct Watched {
    truth: Subscriber<Truth>,
    status: Subscriber<Status>,
    reference: Subscriber<Reference>,
    truths: VecDeque<Truth>,
    statuses: VecDeque<Status>,
    references: VecDeque<Reference>,
}

impl Watched {
    /// Takes what arrived on its topics into its queues (the newest 128 truths, 16 statuses
    /// and references).
    fn drain(&mut self) {
        let Watched {
            truth,
            status,
            reference,
            truths,
            statuses,
            references,
        } = self;
        truth.drain(|t| keep(truths, t, 128));
        status.drain(|s| keep(statuses, s, 16));
        reference.drain(|r| keep(references, r, 16));
    }
}

fn keep<T: Copy>(q: &mut VecDeque<T>, v: T, n: usize) {
    if q.len() == n {
        q.pop_front();
    }
    q.push_back(v);
}

fn find<T: Copy>(q: &VecDeque<T>, frame: u64, f: impl Fn(&T) -> u64) -> Option<T> {
    q.iter().rev().find(|x| f(x) == frame).copied()
}

/// Frames the lockstep clock may run ahead of the launcher's acknowledgement (the mocap's
/// `--observer-lag`).
const OBSERVER_LAG: u64 = 8;

/// Lockstep: waits (at most `timeout`) until the swarm finished frame `frame - 1`: every plant
/// that answered frame `frame - 2` published its truth for `frame`, every brain that answered
/// `frame - 2` its status for `frame - 1` (a brain's status comes before its command, a plant's
/// truth after its brain's command or its wait for it). Those that did not answer `frame - 2`
/// are gone or dropped and not waited for. With `references`, every brain that published its
/// reference for `frame - 2` also its reference for `frame - 1` (which it publishes after its
/// status: on one host both are out before the plants move on, across hosts not always).
fn settle_frame(
    watched: &mut [Watched],
    vehicles: &[String],
    down: &BTreeSet<FaultTarget>,
    frame: u64,
    timeout: Duration,
    references: bool,
) -> bool {
    let deadline = Instant::now() + timeout;
    loop {
        for w in watched.iter_mut() {
            w.drain();
        }
        let done = watched.iter().zip(vehicles).all(|(w, v)| {
            let plant_down = down.contains(&FaultTarget::Plant(v.clone()));
            let brain_down = down.contains(&FaultTarget::Brain(v.clone()));
            let truth = plant_down || w.truths.back().is_none_or(|t| t.frame + 1 != frame);
            let status = brain_down || w.statuses.back().is_none_or(|s| s.frame + 2 != frame);
            let reference = !references
                || brain_down
                || w.references.back().is_none_or(|r| r.frame + 2 != frame);
            truth && status && reference
        });
        if done {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// The Rust brain of a vehicle without a `brain_command`: `leader-proc` for a path, else
/// `follower-proc`.
fn rust_brain(v: &echelon_core::scenario::VehicleConfig) -> &'static str {
    if v.path.is_some() {
        "leader-proc"
    } else {
        "follower-proc"
    }
}

fn bin_dir(args: &RunArgs) -> Result<PathBuf, RunError> {
    if let Some(d) = &args.bin_dir {
        return Ok(d.clone());
    }
    if let Some(d) = std::env::var_os("ECHELON_BIN_DIR") {
        return Ok(PathBuf::from(d));
    }
    let exe = std::env::current_exe().map_err(|e| RunError::failed("finding the launcher", e))?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

fn timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    // UTC, YYYYmmdd-HHMMSS, without a date crate.
    let days = (secs / 86_400) as i64;
    let (h, m, s) = ((secs / 3600) % 24, (secs / 60) % 60, secs % 60);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let mo = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(mo <= 2);
    format!("{y:04}{mo:02}{d:02}-{h:02}{m:02}{s:02}")
}

/// Flies a scenario and returns its summary.
pub fn run_scenario(args: &RunArgs) -> Result<RunSummary, RunError> {
    let spec = args.scenario.as_deref().unwrap_or(DEFAULT_SCENARIO);
    // The flags set the scenario's fields; one validation speaks for both.
    let mut scenario = Scenario::read_or_builtin(spec)?;
    if let Some(seed) = args.seed {
        scenario.seed = seed;
    }
    if let Some(d) = args.duration_s {
        scenario.duration_s = d;
    }
    // Ranges in [[faults]] are drawn from the run's seed; the run's folder keeps the values.
    let drawn = scenario.faults_have_ranges();
    scenario.draw_faults(scenario.seed);
    let scenario = scenario.validated().map_err(|e| {
        if args.duration_s.is_some() && e.field_is_in("duration_s") {
            e.with_flag("--duration-s")
        } else {
            e.in_file(spec)
        }
    })?;
    for w in scenario.warnings() {
        crate::say!("warning: {w}");
    }
    let faults = scenario.faults();
    for f in &faults {
        crate::say!(
            "echelon: fault {}: {}{}",
            f.index,
            f.describe(),
            if drawn {
                " (drawn with the run's seed)"
            } else {
                ""
            }
        );
    }
    let clock = args.clock.unwrap_or(scenario.clock);
    let env_host = echelon_bus::host_from_env();
    let host = match (&args.host, &env_host) {
        (Some(h), _) => Some((h.as_str(), HostFrom::Flag)),
        (None, Some(h)) => Some((h.as_str(), HostFrom::Env)),
        (None, None) => None,
    };
    let here = share_of(&scenario, host).map_err(RunError::Usage)?;
    if let Some(h) = &here {
        refuse_across_hosts(h, args, &faults)?;
    }
    // What this launcher starts and watches: every vehicle on one host; on the mocap's host of a
    // scenario that spans hosts it watches them all (the summary is gathered there) but starts
    // its own; on another host it starts and watches its own.
    let flies_here = |v: &str| here.as_ref().is_none_or(|h| h.flies(v));
    let gathers_summary = here.as_ref().is_none_or(|h| h.runs_mocap);
    let plant_groups = plant_groups(&scenario, args.plants_per_process, &faults, flies_here)?;
    if clock == ClockMode::Lockstep && args.priorities == crate::priority::Priorities::Fifo {
        return Err(RunError::Usage(
            "--priorities fifo: a lockstep swarm runs as fast as it can, and SCHED_FIFO would take the machine from everything else for as long; use it in real time (or --priorities nice)".into(),
        ));
    }
    args.priorities
        .check(scenario.vehicles.len())
        .map_err(RunError::Usage)?;
    let (priorities, fell_back) = args.priorities.resolve();
    if let Some(why) = fell_back {
        crate::say!("warning: {why}");
    }
    for o in &args.observers {
        check_name(o).map_err(|m| RunError::Usage(format!("--observer {o:?}: {m}")))?;
        if ["launcher", "recorder"].contains(&o.as_str()) {
            return Err(RunError::Usage(format!(
                "--observer {o:?}: the launcher's own observers are \"launcher\" and \"recorder\"; choose another name"
            )));
        }
    }
    if clock == ClockMode::RealTime && !args.observers.is_empty() {
        crate::say!("warning: --observer has no effect in real time: nothing waits for it");
    }
    let foxglove_addr = args
        .foxglove
        .as_deref()
        .map(|a| crate::foxglove::parse_listen("--foxglove", a))
        .transpose()?;
    let stall_s = scenario.supervision.stall_timeout_s;
    if let Some(ms) = args.barrier_timeout_ms
        && ms as f64 / 1000.0 >= stall_s
    {
        crate::say!(
            "warning: --barrier-timeout-ms {ms} is not shorter than supervision.stall_timeout_s = {stall_s} s: a plant dropped from the barrier can stall the run past it"
        );
    }
    let duration = scenario.duration_s;
    if let Some(cpus) = args.cpus.resolve(clock, scenario.vehicles.len()) {
        crate::placement::pin(&cpus)
            .map_err(|e| RunError::Usage(format!("--cpus {cpus:?}: {e}")))?;
    }
    let swarm = args
        .swarm
        .clone()
        .unwrap_or_else(|| format!("echelon-{}", std::process::id()));
    check_name(&swarm).map_err(|m| RunError::Usage(format!("--swarm: {m}")))?;
    // One launcher per swarm name, and none over a swarm some of whose names are taken (a
    // hand-started vehicle on the same name): refused (exit 3) before anything is made.
    let claim = crate::owners::claim(&swarm, echelon_bus::Role::Launcher)?;
    let mut roles = Vec::new();
    if gathers_summary {
        roles.push(echelon_bus::Role::Mocap);
        if !args.no_record {
            roles.push(echelon_bus::Role::Recorder("recorder".into()));
        }
    }
    if here.is_some() {
        roles.push(echelon_bus::Role::Bridge);
    }
    for v in scenario.vehicles.iter().filter(|v| flies_here(&v.name)) {
        roles.push(echelon_bus::Role::Brain(v.name.clone()));
        roles.push(echelon_bus::Role::Plant(v.name.clone()));
    }
    crate::owners::refuse_if_held(&swarm, &roles)?;
    let run_dir = args.run_dir.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("{}-{}", scenario.name, timestamp()))
    });
    let logs = run_dir.join("logs");
    std::fs::create_dir_all(&logs)
        .map_err(|e| RunError::failed(&format!("creating {}", logs.display()), e))?;
    let scenario_file = run_dir.join("scenario.toml");
    std::fs::write(&scenario_file, scenario.to_toml())
        .map_err(|e| RunError::failed(&format!("writing {}", scenario_file.display()), e))?;
    // Foxglove's plot panels name topics with the swarm's name: a layout for this run, for its
    // recording and for a live server alike.
    let layout_file = run_dir.join("foxglove-layout.json");
    std::fs::write(
        &layout_file,
        echelon_recorder::foxglove_layout::layout_json(&swarm, &scenario),
    )
    .map_err(|e| RunError::failed(&format!("writing {}", layout_file.display()), e))?;
    let bins = bin_dir(args)?;
    let stop = StopFlag::install().map_err(|e| RunError::failed("signal handlers", e))?;
    crate::say!(
        "echelon: flying {:?} ({} vehicles, {}) as swarm {swarm:?} for {duration} s; files in {}",
        scenario.name,
        scenario.vehicles.len(),
        match clock {
            ClockMode::RealTime => "real time",
            ClockMode::Lockstep => "lockstep",
        },
        run_dir.display()
    );
    if let Some(h) = &here {
        crate::say!(
            "echelon: host {:?}: {}{}",
            h.host,
            if h.vehicles.is_empty() {
                "no vehicle".to_string()
            } else {
                format!("vehicles {}", h.vehicles.join(", "))
            },
            if h.runs_mocap {
                ", the mocap and the recorder; the summary is gathered here".to_string()
            } else {
                format!(
                    "; the mocap, the recorder and the summary are on host {:?}",
                    h.mocap_host
                )
            }
        );
    }
    // The vehicles this launcher watches: all of them where the summary is gathered.
    let watched_vehicles: Vec<&echelon_core::scenario::VehicleConfig> = scenario
        .vehicles
        .iter()
        .filter(|v| gathers_summary || flies_here(&v.name))
        .collect();

    // Watch the bus before anything flies.
    let bus = Bus::open(&swarm, "launcher").map_err(|e| RunError::failed("opening the bus", e))?;
    let observer = "launcher";
    // Only the mocap's host acknowledges frames: the clock waits for the launcher there.
    let mut ack: Option<Publisher<Tick>> = gathers_summary
        .then(|| bus.publisher::<Tick>(observer, TopicKind::Frame))
        .transpose()
        .map_err(|e| RunError::failed("acknowledgement publisher", e))?;
    let mut tick_sub = bus
        .subscriber::<Tick>(CLOCK_SOURCE, TopicKind::Frame)
        .map_err(|e| RunError::failed("clock subscriber", e))?;
    let mut watched = Vec::new();
    for v in &watched_vehicles {
        let e = |w: &str| format!("{w} subscriber of {}", v.name);
        watched.push(Watched {
            truth: bus
                .subscriber(&v.name, TopicKind::Truth)
                .map_err(|x| RunError::failed(&e("truth"), x))?,
            status: bus
                .subscriber(&v.name, TopicKind::Status)
                .map_err(|x| RunError::failed(&e("status"), x))?,
            reference: bus
                .subscriber(&v.name, TopicKind::Reference)
                .map_err(|x| RunError::failed(&e("reference"), x))?,
            truths: VecDeque::with_capacity(128),
            statuses: VecDeque::with_capacity(16),
            references: VecDeque::with_capacity(16),
        });
    }
    let mut waiter = Waiter::new().map_err(|e| RunError::failed("wait set", e))?;
    waiter
        .attach(&tick_sub)
        .map_err(|e| RunError::failed("wait set", e))?;
    let mut names = std::collections::BTreeMap::new();
    names.insert(FaultTarget::Mocap, "mocap-emulator".to_string());
    names.insert(FaultTarget::Recorder, "echelon-recorder".to_string());
    // External brains (a vehicle's `brain_command`), their paths resolved once.
    let cwd = std::env::current_dir().map_err(|e| RunError::failed("the current folder", e))?;
    let scenario_path = Path::new(spec);
    let scenario_path = scenario_path.is_file().then_some(scenario_path);
    let external: Vec<Option<ExternalBrain>> = scenario
        .vehicles
        .iter()
        .map(|v| {
            v.brain_command
                .as_ref()
                .and_then(|c| ExternalBrain::new(&v.name, c, scenario_path, &cwd))
        })
        .collect();
    for (v, e) in scenario.vehicles.iter().zip(&external) {
        let name = match e {
            Some(e) => e.name.clone(),
            None => format!("{}:{}", rust_brain(v), v.name),
        };
        names.insert(FaultTarget::Brain(v.name.clone()), name);
    }
    // A plant fault (`echelon inject f1/plant kill`) acts on the process that hosts the airframe.
    for group in &plant_groups {
        for v in group {
            names.insert(FaultTarget::Plant(v.clone()), plant_process_name(group));
        }
    }
    let has_faults = !faults.is_empty();
    let mut scheduler = FaultScheduler::new(
        &bus,
        faults,
        clock,
        scenario.mocap.rate_hz,
        OBSERVER_LAG,
        names,
    )?;
    // `echelon inject`'s requests for this swarm.
    // (Only where the faults are applied: the mocap's host of a scenario that spans hosts.)
    let mut requests = gathers_summary
        .then(|| bus.subscriber::<FaultEvent>(FAULT_SOURCE, TopicKind::Fault))
        .transpose()
        .map_err(|e| RunError::failed("fault request subscriber", e))?;
    let followers: Vec<bool> = watched_vehicles
        .iter()
        .map(|v| v.leader.is_some())
        .collect();
    let vehicle_names: Vec<String> = watched_vehicles.iter().map(|v| v.name.clone()).collect();
    let mut acked: Option<u64> = None;
    let mut pacing = false;

    let common = |extra: &[&str]| -> Vec<String> {
        let mut a = vec![
            "--swarm".to_string(),
            swarm.clone(),
            "--scenario".into(),
            scenario_file.display().to_string(),
            "--clock".into(),
            match clock {
                ClockMode::RealTime => "real-time".into(),
                ClockMode::Lockstep => "lockstep".into(),
            },
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let mut sup = Supervisor::new();
    let exe = |n: &str| bins.join(n);
    // What to start, with its restart policy from the scenario.
    let spec =
        |name: String, kind, vehicle: Option<&str>, bin: &str, args, log: String| ProcessSpec {
            name,
            kind,
            bin: exe(bin),
            args,
            log: logs.join(log),
            policy: scenario.restart_policy(kind, vehicle),
            sched: priorities.of(kind),
        };
    let mut observers = vec![observer.to_string()];
    observers.extend(args.observers.iter().cloned());
    let recording = run_dir.join("recording.mcap");
    // The recorder's standard output after its ready line: it says there when its file could
    // not be written (a full disk) and the recording stopped.
    let mut recorder_lines = None;
    let mut recording_stopped: Option<RecordingStopped> = None;
    // First, so that the processes of this host reach the others' from their first sample.
    if let Some(h) = &here {
        let mut bridge_args = vec!["--swarm".to_string(), swarm.clone()];
        bridge_args.extend(h.bridge_args.iter().cloned());
        sup.spawn(spec(
            "echelon-bridge".into(),
            ProcessKind::Bridge,
            None,
            "echelon-bridge",
            bridge_args,
            "bridge.log".into(),
        ))?;
    }
    let records = !args.no_record && gathers_summary;
    if records {
        let rec_args = vec![
            "--swarm".to_string(),
            swarm.clone(),
            "--out".into(),
            recording.display().to_string(),
            "--scenario".into(),
            scenario_file.display().to_string(),
            "--observer-name".into(),
            "recorder".into(),
            "--flight-duration-s".into(),
            duration.to_string(),
        ];
        recorder_lines = Some(sup.spawn_and_wait_ready(spec(
            "echelon-recorder".into(),
            ProcessKind::Recorder,
            None,
            "echelon-recorder",
            rec_args,
            "recorder.log".into(),
        ))?);
        observers.push("recorder".into());
        crate::say!("echelon: recording into {}", recording.display());
    }
    // Beside the flight, not in it: outside the barrier and not supervised (module doc of
    // crate::foxglove). Started before the mocap, so that a client sees the flight's first frame.
    let mut foxglove = match foxglove_addr {
        Some(addr) => {
            let s = crate::foxglove::LiveServer::start(
                &bins,
                &swarm,
                addr,
                &scenario_file,
                &logs.join("foxglove.log"),
            )?;
            crate::say!(
                "echelon: Foxglove live on {} (echelon-foxglove pid {}): open it in Foxglove",
                s.url,
                s.pid()
            );
            Some(s)
        }
        None => None,
    };
    let mut mocap_args = common(&[]);
    // A plant waits its brain's command at most T; the mocap waits a plant 2T, so a brain's
    // absence never makes the mocap drop its plant (which would depend on which wait ends first).
    let plant_wait_ms = args.barrier_timeout_ms.unwrap_or(1000);
    if clock == ClockMode::Lockstep {
        mocap_args.extend([
            "--observers".to_string(),
            observers.join(","),
            "--observer-lag".into(),
            OBSERVER_LAG.to_string(),
            "--barrier-timeout-ms".into(),
            (2 * plant_wait_ms).to_string(),
        ]);
        if has_faults {
            // It holds the clock at a fault's frame until it has applied the fault.
            mocap_args.extend(["--patient-observers".to_string(), observer.to_string()]);
        }
    }
    if gathers_summary {
        sup.spawn(spec(
            "mocap-emulator".into(),
            ProcessKind::Mocap,
            None,
            "mocap-emulator",
            mocap_args,
            "mocap-emulator.log".into(),
        ))?;
    }
    for (v, ext) in scenario
        .vehicles
        .iter()
        .zip(&external)
        .filter(|(v, _)| flies_here(&v.name))
    {
        // The hand-over part on the command line, so that the log shows it (the brain would
        // read the same from the scenario).
        let handover = match scenario.handover_of(&v.name) {
            Some(Handover::Successor) => vec!["--successor".to_string(), v.name.clone()],
            Some(Handover::Rejoin { successor, offset }) => vec![
                "--successor".to_string(),
                successor,
                format!(
                    "--handover-offset={},{},{}",
                    offset.dx_m, offset.dy_m, offset.dz_m
                ),
            ],
            None => Vec::new(),
        };
        let mut args = common(&["--vehicle", &v.name]);
        args.extend(handover);
        match ext {
            // Its own arguments first, then a brain's.
            Some(e) => sup.spawn(ProcessSpec {
                name: e.name.clone(),
                kind: ProcessKind::Brain,
                bin: e.program.clone(),
                args: e.args.iter().cloned().chain(args).collect(),
                log: logs.join(&e.log),
                policy: scenario.restart_policy(ProcessKind::Brain, Some(&v.name)),
                sched: priorities.of(ProcessKind::Brain),
            })?,
            None => {
                let bin = rust_brain(v);
                sup.spawn(spec(
                    format!("{bin}:{}", v.name),
                    ProcessKind::Brain,
                    Some(&v.name),
                    bin,
                    args,
                    format!("{bin}-{}.log", v.name),
                ))?
            }
        }
    }
    // Plants last: in lockstep their first truths start the clock, so every brain is up by then.
    let plant_wait = plant_wait_ms.to_string();
    for group in &plant_groups {
        let names = group.join(",");
        let mut plant_args = match group.as_slice() {
            [v] => common(&["--vehicle", v]),
            _ => common(&["--vehicles", &names]),
        };
        if clock == ClockMode::Lockstep {
            plant_args.extend(["--barrier-timeout-ms".to_string(), plant_wait.clone()]);
        }
        let log = match group.as_slice() {
            [v] => format!("plant-{v}.log"),
            _ => format!("plants-{names}.log"),
        };
        sup.spawn(spec(
            plant_process_name(group),
            ProcessKind::Plant,
            Some(&group[0]),
            "plant-proc",
            plant_args,
            log,
        ))?;
    }

    let mut summary = SummaryBuilder::for_scenario(&scenario);
    let tty = std::io::stderr().is_terminal() && !args.quiet;
    let mut last_line = Instant::now();
    let mut last_tick: Option<Tick> = None;
    let mut processed: Option<u64> = None;
    let started = Instant::now();
    // Another host's launcher may be started a while before the mocap's, by hand.
    let first_frame_within = Duration::from_secs(match &here {
        Some(h) if !h.runs_mocap => 120,
        _ => 30,
    });
    // The wall time of the newest new frame, for the stall timeout.
    let mut last_progress = Instant::now();
    let stall_timeout = Duration::from_secs_f64(scenario.supervision.stall_timeout_s);
    // Why the run stopped before its end, when it could no longer progress.
    let mut no_progress: Option<String> = None;
    let mut done = false;
    while !done && !stop.is_set() {
        for line in sup.poll() {
            if !stop.is_set() {
                crate::say!("{}echelon: {line}", if tty { "\n" } else { "" });
            }
        }
        no_progress = cannot_progress(&sup, clock).filter(|_| !stop.is_set());
        if let Some(t) = last_tick
            && no_progress.is_none()
            && last_progress.elapsed() > stall_timeout
        {
            let frozen = sup.frozen();
            no_progress = Some(format!(
                "no new frame for {} s (supervision.stall_timeout_s) after frame {}{}",
                scenario.supervision.stall_timeout_s,
                t.frame,
                if frozen.is_empty() {
                    String::new()
                } else {
                    format!("; frozen (SIGSTOP): {}", frozen.join(", "))
                }
            ));
        }
        if no_progress.is_some() {
            break;
        }
        if let Some(line) = foxglove
            .as_mut()
            .and_then(crate::foxglove::LiveServer::poll)
        {
            crate::say!("{}echelon: {line}", if tty { "\n" } else { "" });
        }
        if let Some(rx) = &recorder_lines {
            while let Ok(line) = rx.try_recv() {
                heard_from_recorder(&line, &mut recording_stopped, tty);
            }
        }
        if last_tick.is_none() && started.elapsed() > first_frame_within {
            return Err(RunError::Failed(match &here {
                Some(h) if !h.runs_mocap => format!(
                    "no frame from the mocap emulator of host {:?} after {} s: is `echelon run --host {}` flying there, and do the bridges reach each other? See the logs in {} (bridge.log)",
                    h.mocap_host,
                    first_frame_within.as_secs(),
                    h.mocap_host,
                    logs.display()
                ),
                _ => format!(
                    "no frame from the mocap emulator after {} s; see the logs in {}",
                    first_frame_within.as_secs(),
                    logs.display()
                ),
            }));
        }
        // While the launcher paces the clock by the brains' statuses it polls them.
        let outcome = waiter
            .wait(Duration::from_millis(if pacing { 1 } else { 100 }))
            .map_err(|e| RunError::failed("waiting", e))?;
        if matches!(outcome, WaitOutcome::Interrupted) {
            continue;
        }
        let mut ticks = Vec::new();
        tick_sub.drain(|t| ticks.push(t));
        for w in &mut watched {
            w.drain();
        }
        for tick in ticks {
            // Frame k - 1 is complete once frame k is out: its statuses and references were
            // published before the plants moved on to k.
            if let Some(prev) = last_tick
                && processed.is_none_or(|p| prev.frame > p)
            {
                let k = prev.frame;
                // Across hosts a remote brain's status and reference of frame k may come after
                // the clock's frame k + 1 (its bridge may carry its plant's truth, which let the
                // clock on, first): in lockstep, wait for them as the fault scheduler does, so
                // that the summary is the one-host summary (no faults fly across hosts).
                if clock == ClockMode::Lockstep && here.is_some() && gathers_summary {
                    settle_frame(
                        &mut watched,
                        &vehicle_names,
                        &BTreeSet::new(),
                        tick.frame,
                        Duration::from_millis(plant_wait_ms),
                        true,
                    );
                }
                let samples: Vec<Option<VehicleSample>> = watched
                    .iter()
                    .map(|w| {
                        let s = find(&w.statuses, k, |s| s.frame)?;
                        // A frame without its plant's truth (a plant out of the barrier, frozen
                        // or gone) takes the newest truth before it, as `echelon report` does;
                        // never one that arrived since, so that the summary does not depend on
                        // how the launcher's wake-ups fell.
                        let t = find(&w.truths, k, |t| t.frame)
                            .or_else(|| w.truths.iter().rev().find(|t| t.frame <= k).copied())?;
                        let r = find(&w.references, k, |r| r.frame);
                        let state = BrainState::try_from(s.state).unwrap_or(BrainState::Failed);
                        Some(VehicleSample {
                            position_m: t.position(),
                            on_ground: t.has(Truth::ON_GROUND),
                            virtual_heading_rad: r
                                .filter(|_| s.is_follower())
                                .map(|r| r.heading_rad),
                            // Against the truth of this very frame, else (a plant out of the
                            // barrier) the controller's own, as `echelon report` computes it.
                            tracking_error_m: r
                                .filter(|_| t.frame == k)
                                .map(|r| {
                                    (t.position() - nalgebra::Vector3::from(r.ref_position_ned_m))
                                        .norm()
                                })
                                .or(Some(s.tracking_error_m)),
                            formation_started: s.formation_has_started(),
                            state: state.as_str(),
                            formation_error_m: Some(s.formation_error_m),
                        })
                    })
                    .collect();
                if gathers_summary {
                    summary.add_frame(prev.time_s, &samples);
                }
                let in_formation = samples.iter().zip(&followers).all(|(s, follower)| {
                    !follower || s.is_some_and(|s| s.state == BrainState::Formation.as_str())
                });
                scheduler.completed(k, in_formation);
                processed = Some(k);
            }
            if last_tick.is_none_or(|l| l.frame != tick.frame) {
                last_progress = Instant::now();
            }
            last_tick = Some(tick);
            if tick.time_s >= duration {
                // Frames past the end that arrived in the same batch do not count: the summary
                // must not depend on how the launcher's wake-ups fell.
                done = true;
                break;
            }
        }
        if let Some(t) = last_tick {
            if let Some(r) = requests.as_mut() {
                r.drain(|e| {
                    if let Some(o) = e.occurrence()
                        && o.phase == Phase::Requested
                    {
                        let fault = Fault::live(&o, scenario.mocap.rate_hz);
                        scheduler.inject(fault, o.frame.max(t.frame + 1));
                    }
                });
            }
            if !scheduler.is_idle() {
                let mut settle = |frame: u64, down: &BTreeSet<FaultTarget>, timeout: Duration| {
                    settle_frame(&mut watched, &vehicle_names, down, frame, timeout, false)
                };
                let mut env = FaultEnv {
                    sup: &mut sup,
                    bus: &bus,
                    settle: &mut settle,
                };
                for o in scheduler.run_due(t.frame + 1, &mut env)? {
                    summary.add_fault(&o);
                }
            }
            // Held below a fault's frame until the fault is applied, and paced by the brains
            // while a fault keeps a plant out of the barrier (lockstep).
            let newest: Vec<(String, Option<u64>)> = vehicle_names
                .iter()
                .zip(&watched)
                .map(|(v, w)| (v.clone(), w.statuses.back().map(|s| s.frame)))
                .collect();
            pacing = scheduler.pace(&newest).is_some();
            let frame = [scheduler.ack_cap(), scheduler.pace(&newest)]
                .into_iter()
                .flatten()
                .fold(t.frame, u64::min)
                .max(acked.unwrap_or(0));
            acked = Some(frame);
            if let Some(ack) = ack.as_mut() {
                ack.publish(&Tick {
                    frame,
                    time_s: t.time_s,
                    dt_s: t.dt_s,
                    ..Tick::default()
                })
                .map_err(|e| RunError::failed("acknowledging", e))?;
            }
            if !args.quiet
                && last_line.elapsed() > Duration::from_millis(if tty { 250 } else { 5000 })
            {
                let worst = summary
                    .last_formation_errors()
                    .iter()
                    .flatten()
                    .fold(0.0_f64, |a, b| a.max(*b));
                let states: Vec<String> = watched
                    .iter()
                    .zip(&watched_vehicles)
                    .map(|(w, v)| {
                        let st = w
                            .statuses
                            .back()
                            .and_then(|s| BrainState::try_from(s.state).ok());
                        format!("{}:{}", v.name, st.map_or("-", |s| s.as_str()))
                    })
                    .collect();
                let shown = if states.len() > 8 {
                    let mut counts = std::collections::BTreeMap::new();
                    for w in &watched {
                        let st = w
                            .statuses
                            .back()
                            .and_then(|s| BrainState::try_from(s.state).ok());
                        *counts.entry(st.map_or("-", |s| s.as_str())).or_insert(0) += 1;
                    }
                    counts
                        .iter()
                        .map(|(k, n)| format!("{n} {k}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                } else {
                    states.join(" ")
                };
                let line = format!(
                    "t={:7.2} s  frame {:6}  {shown}  worst formation error {worst:.3} m",
                    t.time_s, t.frame
                );
                if tty {
                    crate::say_part!("\r{line:<100}");
                } else {
                    crate::say!("{line}");
                }
                last_line = Instant::now();
            }
        }
    }
    if tty {
        crate::say!();
    }
    let killed = sup.stop_all(Duration::from_secs(5));
    if let Some(mut f) = foxglove.take() {
        match f.poll() {
            // It died during the last wait: said now.
            Some(line) => crate::say!("echelon: {line}"),
            None => {
                if let Some(status) = f.stop(Duration::from_secs(5))
                    && !status.success()
                {
                    crate::say!("echelon: the Foxglove server stopped: {status}");
                }
            }
        }
    }
    for k in &killed {
        crate::say!("echelon: {k} ignored SIGTERM for 5 s and was killed");
    }
    let history = sup.history();
    // Asked to stop (Ctrl-C reaches the children too), a child's clean exit is no failure.
    let gone = sup.gone(stop.is_set());
    drop(sup);
    if let Some(rx) = &recorder_lines {
        // The recorder has exited: what it said last (a summary it could not write) is in the
        // pipe, which its exit closed.
        let deadline = Instant::now() + Duration::from_secs(2);
        while let Ok(line) = rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            heard_from_recorder(&line, &mut recording_stopped, false);
        }
    }
    drop(watched);
    // Their ports hold the launcher's node open.
    drop(scheduler);
    drop(requests);
    drop(tick_sub);
    drop(ack);
    drop(waiter);
    drop(bus);
    // Released first: the removal refuses while any name of the swarm is held.
    drop(claim);
    if let Err(e) = remove_swarm_namespace(&swarm) {
        crate::say!("echelon: could not remove the swarm's iceoryx2 namespace: {e}");
    }
    // Every process has stopped: what a recorder killed with SIGKILL kept free beside its file
    // (`echelon_recorder::writer::SealReserve`) is of no use now.
    remove_seal_reserves(&run_dir);
    let result = summary.finish();
    // The table is printed before the summary file is written, but a closed standard output
    // must not lose the file: its error is returned after.
    let printed = match &here {
        Some(h) if !h.runs_mocap => crate::outln!(
            "summary: gathered on host {:?}, which runs the mocap",
            h.mocap_host
        ),
        _ => crate::out!("{}", result.table()),
    }
    .and_then(|()| match (&recording_stopped, !records) {
            (_, true) => Ok(()),
            (None, false) => crate::outln!(
                "recording: {} (echelon plot / report / export it)",
                recording.display()
            ),
            (Some(s), false) => {
                let file = format!("{}: ", recording.display());
                crate::outln!(
                    "recording: {} stopped early {}: {}; it holds the flight up to its last complete chunk (echelon plot / report / export it)",
                    recording.display(),
                    s.when(),
                    s.reason.strip_prefix(&file).unwrap_or(&s.reason)
                )
            }
        })
        .and_then(|()| {
            if history.is_empty() {
                return Ok(());
            }
            crate::outln!(
                "processes that stopped during the run: {}",
                history.join("; ")
            )
        });
    let summary_written = match &args.summary {
        None => Ok(()),
        Some(path) => serde_json::to_string_pretty(&result)
            .map_err(|e| RunError::failed("encoding the summary", e))
            .and_then(|json| {
                std::fs::write(path, json)
                    .map_err(|e| RunError::failed(&format!("writing {}", path.display()), e))
            }),
    };
    if stop.is_set() {
        crate::say!("echelon: stopped by signal");
    }
    // The run's verdict comes last: a process failed for good or a run that could no longer
    // progress (exit 4, naming what), then a recording that stopped early (exit 5), then the
    // summary file.
    let failed = |head: String| RunError::FailedForGood(format!("{head}\n  {}", gone.join("\n  ")));
    let verdict = match (no_progress, gone.is_empty()) {
        (Some(why), true) => Some(RunError::FailedForGood(format!(
            "the run could no longer progress: {why}"
        ))),
        (Some(why), false) => Some(failed(format!(
            "the run could no longer progress: {why}; gone for good:"
        ))),
        (None, false) => Some(failed(format!(
            "{} process{} did not live to the end of the run:",
            gone.len(),
            if gone.len() == 1 { "" } else { "es" }
        ))),
        (None, true) => None,
    };
    if let Some(v) = verdict {
        if let Err(e) = summary_written {
            crate::say!("echelon: error: {e}");
        }
        printed?;
        return Err(v);
    }
    if let Some(s) = recording_stopped {
        // Exit 5 says it; any other error of the end is still said.
        for e in [summary_written.err(), printed.err()].into_iter().flatten() {
            if !matches!(e, RunError::OutputClosed) {
                crate::say!("echelon: error: {e}");
            }
        }
        return Err(RunError::RecordingStopped(format!(
            "{s}; the flight went on without it"
        )));
    }
    summary_written?;
    printed?;
    Ok(result)
}

/// The `plant-proc` processes this launcher starts: this host's vehicles in the scenario's
/// order, `per_process` airframes to a process. Refused when a group would host airframes of
/// different restart policies (one process restarts as one), and when a `[[faults]]` entry acts
/// on a plant that shares its process (it would take the others out with it).
fn plant_groups(
    scenario: &ValidScenario,
    per_process: u32,
    faults: &[Fault],
    flies_here: impl Fn(&str) -> bool,
) -> Result<Vec<Vec<String>>, RunError> {
    let here: Vec<String> = scenario
        .vehicles
        .iter()
        .filter(|v| flies_here(&v.name))
        .map(|v| v.name.clone())
        .collect();
    let groups: Vec<Vec<String>> = here
        .chunks(per_process.max(1) as usize)
        .map(<[String]>::to_vec)
        .collect();
    for group in groups.iter().filter(|g| g.len() > 1) {
        if let Some(f) = faults
            .iter()
            .find(|f| matches!(&f.target, FaultTarget::Plant(v) if group.contains(v)))
        {
            return Err(RunError::Usage(format!(
                "--plants-per-process {per_process}: [[faults]][{}] acts on {}, whose airframe shares a plant-proc with {}; a fault on it would take them all out (use --plants-per-process 1)",
                f.index,
                f.target,
                group.join(", ")
            )));
        }
        let policy = scenario.restart_policy(ProcessKind::Plant, Some(&group[0]));
        if let Some(v) = group[1..]
            .iter()
            .find(|v| scenario.restart_policy(ProcessKind::Plant, Some(v.as_str())) != policy)
        {
            return Err(RunError::Usage(format!(
                "--plants-per-process {per_process}: vehicles {:?} and {v:?} share a plant-proc but have different [supervision] for their plants (one process restarts as one)",
                group[0]
            )));
        }
    }
    Ok(groups)
}

/// The supervisor's name of the `plant-proc` hosting `group`: `plant-proc:f1` or
/// `plant-proc:f1,f2,f3`.
fn plant_process_name(group: &[String]) -> String {
    format!("plant-proc:{}", group.join(","))
}

/// What a launcher of a scenario that spans hosts refuses: faults (it applies them to the
/// processes it started, and those of a fault may fly on another host), and on any host but the
/// mocap's what only the mocap's host does (`--summary`, `--observer`).
fn refuse_across_hosts(
    here: &HostShare,
    args: &RunArgs,
    faults: &[echelon_core::faults::Fault],
) -> Result<(), RunError> {
    if !faults.is_empty() {
        return Err(RunError::Usage(format!(
            "the scenario spans hosts and has {} [[faults]]: faults are not applied across hosts yet (fly them on one host)",
            faults.len()
        )));
    }
    if here.runs_mocap {
        return Ok(());
    }
    let only_there = |flag: &str| {
        RunError::Usage(format!(
            "{flag}: the summary and the clock are on host {:?} (the mocap's); give it to `echelon run --host {}` there",
            here.mocap_host, here.mocap_host
        ))
    };
    if args.summary.is_some() {
        return Err(only_there("--summary"));
    }
    if !args.observers.is_empty() {
        return Err(only_there("--observer"));
    }
    Ok(())
}

/// One line of the recorder's standard output: a stopped recording is said once, with when and
/// why.
fn heard_from_recorder(line: &str, stopped: &mut Option<RecordingStopped>, tty: bool) {
    if stopped.is_some() {
        return;
    }
    if let Some(s) = RecordingStopped::parse_line(line) {
        crate::say!(
            "{}echelon: {s}; flying on to the end without it (the file holds the flight up to its last complete chunk)",
            if tty { "\n" } else { "" }
        );
        *stopped = Some(s);
    }
}

/// Why a run can no longer progress, if it cannot: its mocap emulator is gone for good (no frame
/// can come: in lockstep nothing moves, in real time the clock the run's duration counts is
/// gone), or every brain is.
fn cannot_progress(sup: &Supervisor, clock: ClockMode) -> Option<String> {
    if sup.all_gone(ProcessKind::Mocap) {
        return Some(format!(
            "the mocap emulator is gone for good ({})",
            match clock {
                ClockMode::Lockstep => "in lockstep no frame can come without it",
                ClockMode::RealTime => "no frame can come, and the plants' failsafe lands them",
            }
        ));
    }
    if sup.all_gone(ProcessKind::Brain) {
        return Some("every brain is gone for good: nothing flies".into());
    }
    None
}

/// `echelon watch`: every brain's newest status, refreshed every second.
pub fn watch(args: &WatchArgs) -> Result<(), RunError> {
    check_name(&args.swarm).map_err(|m| RunError::Usage(format!("--swarm: {m}")))?;
    let stop = StopFlag::install().map_err(|e| RunError::failed("signal handlers", e))?;
    let bus = Bus::open(&args.swarm, &format!("watch-{}", std::process::id()))
        .map_err(|e| RunError::failed("opening the bus", e))?;
    let mut subs: std::collections::BTreeMap<
        String,
        (Subscriber<Status>, Option<Status>, Instant),
    > = std::collections::BTreeMap::new();
    let started = Instant::now();
    let mut last_print = Instant::now();
    while !stop.is_set() {
        for name in bus
            .discover_vehicles(TopicKind::Status)
            .map_err(|e| RunError::failed("discovering brains", e))?
        {
            if let std::collections::btree_map::Entry::Vacant(slot) = subs.entry(name) {
                let sub = bus
                    .subscriber::<Status>(slot.key(), TopicKind::Status)
                    .map_err(|e| RunError::failed("status subscriber", e))?;
                slot.insert((sub, None, Instant::now()));
            }
        }
        for (sub, last, seen) in subs.values_mut() {
            sub.drain(|s| {
                *last = Some(s);
                *seen = Instant::now();
            });
        }
        if last_print.elapsed() >= Duration::from_secs(1) {
            crate::outln!(
                "{:<10} {:<10} {:>8} {:>9} {:>10} {:>10} {:>9} {:>8} {:>8}",
                "vehicle",
                "state",
                "frame",
                "time[s]",
                "track[m]",
                "form.[m]",
                "received",
                "missed",
                "age[s]"
            )?;
            for (name, (_, last, seen)) in &subs {
                match last {
                    Some(s) => crate::outln!(
                        "{:<10} {:<10} {:>8} {:>9.2} {:>10.3} {:>10.3} {:>9} {:>8} {:>8.1}",
                        name,
                        BrainState::try_from(s.state).map_or("?", |b| b.as_str()),
                        s.frame,
                        s.time_s,
                        s.tracking_error_m,
                        s.formation_error_m,
                        s.frames_received,
                        s.frames_missed,
                        seen.elapsed().as_secs_f64()
                    )?,
                    None => crate::outln!("{name:<10} (no status yet)")?,
                }
            }
            crate::outln!()?;
            last_print = Instant::now();
            if args.once && started.elapsed() >= Duration::from_secs(1) {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}
