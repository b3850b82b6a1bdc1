//! `echelon campaign SCENARIO --runs N --seed S`: flies N lockstep runs of a scenario, run `i`
//! with seed `S + i` (its mocap noise and its fault draws, [`Scenario::draw_faults`], both
//! follow it), for every variant of an optional grid of parameters ([`grid`]), several at once
//! (`--jobs`, default every CPU), and writes one table of the recovery metrics by fault kind
//! ([`table`]: `table.csv`, `table.md`) and one figure of their distributions (`recovery.png`).
//!
//! Each run is a real `echelon run` process (this very binary, [`std::env::current_exe`]) with
//! its own swarm, `--clock lockstep --seed S+i --run-dir DIR/runs/<k> --summary
//! DIR/runs/<k>/summary.json --quiet` and `--no-record` unless `--record`; runs are numbered
//! `k = variant × N + i`. Its output goes to `DIR/runs/<k>/echelon.log`, and when it ends the
//! campaign writes `DIR/runs/<k>/run.json` (its seed, variant, exit code, log, wall time and
//! command). A small lockstep swarm gets one CPU per job slot (`--cpus`), so that two runs do
//! not share one.
//!
//! The folder: `campaign.json` (the campaign's parameters), `variant-<j>.toml` (each
//! variant's scenario, its fault ranges undrawn: `echelon run DIR/variant-0.toml --clock
//! lockstep --seed 7` repeats a run by hand), `runs/`, and the table and figure.
//!
//! **Resumable.** Run again with the same arguments on the same folder, a campaign flies only
//! the runs without a complete summary (one that parses and reaches the flight's end); a run
//! that failed (non-zero exit, or no complete summary after exit 0) is kept as failed, and
//! counted in the table, unless `--retry-failed`. A folder that holds another campaign
//! (another scenario, seed, number of runs or grid) is refused before anything flies. SIGINT or
//! SIGTERM stops every run this campaign started (SIGTERM to each by pid, SIGKILL after
//! [`STOP_GRACE`]; each run's launcher stops its swarm and removes its namespace), removes their
//! partial summaries, writes the table of the runs done, and exits 1; the same command then goes
//! on. The runs get `PR_SET_PDEATHSIG` = SIGTERM, so a campaign that dies does not leave them
//! flying.
//!
//! The campaign exits 0 when every run has flown or failed (failures are in the table and
//! listed at the end), 2 for bad arguments (a grid field that does not exist, a value of the
//! wrong type, `--runs 0`, a folder of another campaign).

mod figure;
pub mod grid;
pub mod table;

use crate::exit::RunError;
use crate::signals::StopFlag;
use echelon_core::names::validate_name;
use echelon_core::scenario::Scenario;
use grid::{GridAxis, Variant};
use serde::{Deserialize, Serialize};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use table::{Outcome, RunResult};

/// How long a stopped run has to end after SIGTERM before it is killed.
pub const STOP_GRACE: Duration = Duration::from_secs(20);

/// `echelon campaign`.
#[derive(Debug, Clone, clap::Args)]
pub struct CampaignArgs {
    /// Scenario TOML file or built-in name; its `[[faults]]` ranges are drawn per run.
    pub scenario: String,
    /// Runs per grid variant, with seeds S, S+1, ..., S+N-1.
    #[arg(long)]
    pub runs: u64,
    /// The first run's seed. Default: the scenario's.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The campaign's folder. Default: campaigns/<scenario name>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Runs flown at once. Default: the CPUs this process may use.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// A grid axis, FIELD=V1,V2,... (a dotted TOML path into the scenario:
    /// defaults.generator.k1=0.2,0.3, vehicles.f1.offset_m=[0.35,0.3,-0.3],[0.3,0.35,-0.3]);
    /// several multiply: every combination flies N seeds.
    #[arg(long, value_name = "FIELD=V1,V2,...")]
    pub grid: Vec<String>,
    /// Sim time of each run, s. Default: the scenario's duration_s.
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Record every run (<run>/recording.mcap; recordings are big).
    #[arg(long)]
    pub record: bool,
    /// Fly again the runs that failed in an earlier invocation.
    #[arg(long)]
    pub retry_failed: bool,
    /// Each run's --barrier-timeout-ms. Default: echelon run's (1000). A longer one keeps the
    /// runs bit-identical on a machine so loaded that a live plant is starved for seconds (a
    /// plant dropped from the barrier changes a summary); it costs nothing more for the
    /// faults (the motion capture drops a plant a fault stopped at once, and a plant stops
    /// waiting for a brain a fault stopped at once).
    #[arg(long)]
    pub barrier_timeout_ms: Option<u64>,
    /// Prefix of the runs' swarm names (run k flies as <prefix>r<k>). Default: c<pid>.
    #[arg(long)]
    pub swarm_prefix: Option<String>,
}

/// `campaign.json`: what makes a campaign, and its variants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct CampaignRecord {
    /// The record's format.
    echelon_campaign: u32,
    /// The scenario as given on the command line.
    scenario: String,
    /// The scenario flown (with `--duration-s`), as TOML.
    scenario_toml: String,
    seed: u64,
    runs: u64,
    /// `FIELD=V1,V2,...` of each axis.
    grid: Vec<String>,
    variants: Vec<VariantRecord>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct VariantRecord {
    index: usize,
    label: String,
    file: String,
}

/// `runs/<k>/run.json`: how a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RunRecord {
    index: usize,
    variant: usize,
    seed: u64,
    /// Its exit code; `None` when a signal ended it.
    exit_code: Option<i32>,
    /// The signal that ended it.
    signal: Option<i32>,
    /// What went wrong, when it failed.
    error: Option<String>,
    log: String,
    wall_s: f64,
    command: String,
}

impl RunRecord {
    fn failed(&self) -> bool {
        self.exit_code != Some(0) || self.error.is_some()
    }
    fn how(&self) -> String {
        match (self.exit_code, self.signal, &self.error) {
            (_, _, Some(e)) => e.clone(),
            (Some(c), _, None) => format!("exit {c}"),
            (None, Some(s), None) => format!("killed by signal {s}"),
            (None, None, None) => "ended without an exit status".into(),
        }
    }
}

/// One run of the campaign.
struct Planned {
    index: usize,
    variant: usize,
    seed: u64,
    dir: PathBuf,
    /// The kinds of the faults its seed draws.
    kinds: Vec<String>,
    /// Its scenario's duration and mocap rate (a summary is complete when it reaches the end).
    duration_s: f64,
    rate_hz: f64,
    /// Lockstep swarms this small are pinned to one CPU per job slot.
    pin: bool,
}

impl Planned {
    fn summary(&self) -> PathBuf {
        self.dir.join("summary.json")
    }
    fn record(&self) -> PathBuf {
        self.dir.join("run.json")
    }
    fn log(&self) -> PathBuf {
        self.dir.join("echelon.log")
    }
}

/// Whether `text` is a run summary that reaches the flight's end (`duration_s` within one and
/// a half frames of it): a run stopped part-way writes one that ends early.
fn complete_summary(text: &str, duration_s: f64, rate_hz: f64) -> bool {
    serde_json::from_str::<serde_json::Value>(text)
        .ok()
        .and_then(|v| v.get("duration_s").and_then(serde_json::Value::as_f64))
        .is_some_and(|d| d + 1.5 / rate_hz >= duration_s)
}

/// What a run's files say of it.
enum State {
    /// Flown to the end, with a complete summary.
    Done,
    /// Failed (kept unless `--retry-failed`).
    Failed(RunRecord),
    /// To fly.
    ToFly,
}

fn state_of(p: &Planned, retry_failed: bool) -> State {
    let record: Option<RunRecord> = std::fs::read_to_string(p.record())
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    if let Some(r) = record
        && r.failed()
    {
        return if retry_failed {
            State::ToFly
        } else {
            State::Failed(r)
        };
    }
    match std::fs::read_to_string(p.summary()) {
        Ok(t) if complete_summary(&t, p.duration_s, p.rate_hz) => State::Done,
        _ => State::ToFly,
    }
}

fn remove_if_there(path: &Path) -> Result<(), RunError> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(RunError::failed(&format!("removing {}", path.display()), e))
        }
        _ => Ok(()),
    }
}

fn write_file(path: &Path, text: &str) -> Result<(), RunError> {
    std::fs::write(path, text)
        .map_err(|e| RunError::failed(&format!("writing {}", path.display()), e))
}

fn to_json<T: Serialize>(v: &T) -> Result<String, RunError> {
    serde_json::to_string_pretty(v).map_err(|e| RunError::failed("encoding JSON", e))
}

/// Why `old` (a folder's `campaign.json`) is another campaign than `new`, if it is.
fn differences(old: &CampaignRecord, new: &CampaignRecord) -> Vec<String> {
    let mut d = Vec::new();
    if old.echelon_campaign != new.echelon_campaign {
        d.push(format!(
            "its record's format is {}, this echelon's {}",
            old.echelon_campaign, new.echelon_campaign
        ));
    }
    if old.scenario_toml != new.scenario_toml {
        d.push(format!(
            "its scenario ({}) is not the same as {} (with --duration-s) now",
            old.scenario, new.scenario
        ));
    }
    if old.seed != new.seed {
        d.push(format!("--seed {} there, {} here", old.seed, new.seed));
    }
    if old.runs != new.runs {
        d.push(format!("--runs {} there, {} here", old.runs, new.runs));
    }
    if old.grid != new.grid {
        let show = |g: &[String]| {
            if g.is_empty() {
                "no --grid".to_string()
            } else {
                g.iter()
                    .map(|a| format!("--grid {a}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            }
        };
        d.push(format!(
            "{} there, {} here",
            show(&old.grid),
            show(&new.grid)
        ));
    }
    d
}

/// Holds the folder's lock (`DIR/.lock`, flock) while the campaign runs: a second campaign
/// on the same folder is refused.
struct FolderLock(#[allow(dead_code)] std::fs::File);

impl FolderLock {
    fn take(dir: &Path) -> Result<Self, RunError> {
        use std::os::fd::AsRawFd;
        let path = dir.join(".lock");
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|e| RunError::failed(&format!("opening {}", path.display()), e))?;
        // SAFETY: flock on a file descriptor this function owns.
        let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if r != 0 {
            return Err(RunError::Usage(format!(
                "{}: another echelon campaign is running on this folder",
                dir.display()
            )));
        }
        Ok(Self(f))
    }
}

fn send(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a child this process started and has not reaped, so the pid cannot
    // name another process.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

/// A run that is flying.
struct Flying {
    plan: usize,
    child: Child,
    slot: usize,
    started: Instant,
    swarm: String,
    command: String,
}

/// Removes a run's swarm namespace if its launcher could not (it was killed): waits up to 5 s
/// for the swarm's processes, which its death signalled, to go.
fn clean_swarm(swarm: &str) {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        match echelon_bus::remove_swarm_namespace(swarm) {
            Ok(r) => {
                if !r.is_empty() {
                    crate::say!("campaign: swarm {swarm:?}: {r}");
                }
                return;
            }
            Err(e) if Instant::now() >= deadline => {
                crate::say!("campaign: could not clean swarm {swarm:?}: {e}");
                return;
            }
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}

/// Runs `echelon campaign`.
pub fn run(args: &CampaignArgs) -> Result<(), RunError> {
    if args.runs == 0 {
        return Err(RunError::Usage(
            "--runs 0: a campaign flies at least one run per variant".into(),
        ));
    }
    let jobs = match args.jobs {
        Some(0) => {
            return Err(RunError::Usage(
                "--jobs 0: at least one run at a time".into(),
            ));
        }
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, usize::from),
    };
    let prefix = args
        .swarm_prefix
        .clone()
        .unwrap_or_else(|| format!("c{}", std::process::id()));
    validate_name(&format!("{prefix}r0"))
        .map_err(|m| RunError::Usage(format!("--swarm-prefix {prefix:?}: {m}")))?;

    // Everything is checked before anything is written or flies.
    let mut base = Scenario::read_or_builtin(&args.scenario)?;
    if let Some(d) = args.duration_s {
        base.duration_s = d;
    }
    let base = base.validated().map_err(|e| {
        if args.duration_s.is_some() && e.field_is_in("duration_s") {
            e.with_flag("--duration-s")
        } else {
            e.in_file(&args.scenario)
        }
    })?;
    let seed0 = args.seed.unwrap_or(base.seed);
    if seed0.checked_add(args.runs - 1).is_none() {
        return Err(RunError::Usage(format!(
            "--seed {seed0} --runs {}: the last seed is past {}",
            args.runs,
            u64::MAX
        )));
    }
    let axes = args
        .grid
        .iter()
        .map(|g| GridAxis::parse(g))
        .collect::<Result<Vec<_>, _>>()?;
    let variants: Vec<Variant> = grid::variants(base.scenario(), &axes, &args.scenario)?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("campaigns").join(&base.name));
    let variant_file = |j: usize| dir.join(format!("variant-{j}.toml"));
    let mut plans = Vec::new();
    for v in &variants {
        for i in 0..args.runs {
            let seed = seed0 + i;
            let index = v.index * args.runs as usize + i as usize;
            let mut drawn = v.scenario.scenario().clone();
            drawn.seed = seed;
            drawn.draw_faults(seed);
            let drawn = drawn.validated().map_err(|e| {
                e.in_file(format!(
                    "{} (run {index}, faults drawn with seed {seed})",
                    variant_file(v.index).display()
                ))
            })?;
            let kinds = drawn
                .faults()
                .iter()
                .map(|f| table::fault_kind(f.action.as_str(), &f.target.to_string()))
                .collect();
            plans.push(Planned {
                index,
                variant: v.index,
                seed,
                dir: dir.join("runs").join(index.to_string()),
                kinds,
                duration_s: drawn.duration_s,
                rate_hz: drawn.mocap.rate_hz,
                pin: drawn.vehicles.len() <= crate::placement::PIN_UP_TO_VEHICLES,
            });
        }
    }
    let record = CampaignRecord {
        echelon_campaign: 1,
        scenario: args.scenario.clone(),
        scenario_toml: base.to_toml(),
        seed: seed0,
        runs: args.runs,
        grid: axes.iter().map(GridAxis::spec).collect(),
        variants: variants
            .iter()
            .map(|v| VariantRecord {
                index: v.index,
                label: v.label.clone(),
                file: format!("variant-{}.toml", v.index),
            })
            .collect(),
    };
    let record_path = dir.join("campaign.json");
    if record_path.exists() {
        let text = std::fs::read_to_string(&record_path)
            .map_err(|e| RunError::failed(&format!("reading {}", record_path.display()), e))?;
        let old: CampaignRecord = serde_json::from_str(&text).map_err(|e| {
            RunError::Usage(format!(
                "{}: not an echelon campaign's record ({e}); give another --out",
                record_path.display()
            ))
        })?;
        let d = differences(&old, &record);
        if !d.is_empty() {
            return Err(RunError::Usage(format!(
                "{} holds another campaign: {}; give another --out, or the same arguments to go on with it",
                dir.display(),
                d.join("; ")
            )));
        }
    } else if std::fs::read_dir(&dir).is_ok_and(|mut d| d.next().is_some()) {
        return Err(RunError::Usage(format!(
            "{} is not empty and holds no campaign.json: not a campaign's folder; give another --out",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir.join("runs"))
        .map_err(|e| RunError::failed(&format!("creating {}", dir.display()), e))?;
    let _lock = FolderLock::take(&dir)?;
    write_file(&record_path, &to_json(&record)?)?;
    for v in &variants {
        write_file(
            &variant_file(v.index),
            &format!(
                "# echelon campaign {}: variant {} ({}); each run draws the [[faults]] ranges from its --seed\n{}",
                dir.display(),
                v.index,
                v.label,
                v.scenario.to_toml()
            ),
        )?;
    }

    let stop = StopFlag::install().map_err(|e| RunError::failed("signal handlers", e))?;
    let mut failed_before = Vec::new();
    let mut done_before = 0;
    let mut to_fly = Vec::new();
    for (k, p) in plans.iter().enumerate() {
        match state_of(p, args.retry_failed) {
            State::Done => done_before += 1,
            State::Failed(r) => failed_before.push(r),
            State::ToFly => to_fly.push(k),
        }
    }
    crate::say!(
        "campaign: {} runs ({} variant{} x {} seeds from {seed0}) in {}: {} to fly, {} done{}; {jobs} at a time",
        plans.len(),
        variants.len(),
        if variants.len() == 1 { "" } else { "s" },
        args.runs,
        dir.display(),
        to_fly.len(),
        done_before,
        if failed_before.is_empty() {
            String::new()
        } else {
            format!(", {} failed before", failed_before.len())
        }
    );

    let exe = std::env::current_exe().map_err(|e| RunError::failed("finding echelon", e))?;
    let cpus = crate::placement::allowed_cpus();
    let mut free_slots: Vec<usize> = (0..jobs).rev().collect();
    let mut flying: Vec<Flying> = Vec::new();
    let mut next = 0;
    let mut finished_now = 0_usize;
    let mut failed_now = Vec::new();
    let mut first_start: Option<Instant> = None;
    let mut last_end = Instant::now();
    while !stop.is_set() {
        while flying.len() < jobs && next < to_fly.len() && !stop.is_set() {
            let plan = to_fly[next];
            next += 1;
            let p = &plans[plan];
            let slot = free_slots.pop().unwrap_or(0);
            let started = start(
                args,
                &exe,
                &variant_file(p.variant),
                &plans,
                plan,
                slot,
                &cpus,
                &prefix,
            );
            let f = match started {
                Ok(f) => f,
                Err(e) => {
                    stop_runs(&plans, flying)?;
                    return Err(e);
                }
            };
            crate::say!(
                "campaign: run {} started (seed {}{}, swarm {}, pid {})",
                p.index,
                p.seed,
                if variants.len() > 1 {
                    format!(", variant {}", p.variant)
                } else {
                    String::new()
                },
                f.swarm,
                f.child.id()
            );
            first_start.get_or_insert_with(Instant::now);
            flying.push(f);
        }
        if flying.is_empty() {
            break;
        }
        let mut k = 0;
        while k < flying.len() {
            let status = match flying[k].child.try_wait() {
                Ok(s) => s,
                Err(e) => {
                    stop_runs(&plans, flying)?;
                    return Err(RunError::failed("waiting for a run", e));
                }
            };
            // A run that ends because the campaign was asked to stop (Ctrl-C reaches it too)
            // is not a result: it is handled with the others below.
            match status {
                Some(st) if !stop.is_set() => {
                    let f = flying.swap_remove(k);
                    free_slots.push(f.slot);
                    let p = &plans[f.plan];
                    let r = match finish(p, &f, st) {
                        Ok(r) => r,
                        Err(e) => {
                            stop_runs(&plans, flying)?;
                            return Err(e);
                        }
                    };
                    finished_now += 1;
                    last_end = Instant::now();
                    let progress = format!(
                        "[{}/{}]",
                        done_before + failed_before.len() + finished_now,
                        plans.len()
                    );
                    if r.failed() {
                        crate::say!(
                            "campaign: run {} FAILED after {:.1} s: {} (log {}) {progress}",
                            p.index,
                            r.wall_s,
                            r.how(),
                            r.log
                        );
                        clean_swarm(&f.swarm);
                        failed_now.push(r);
                    } else {
                        crate::say!(
                            "campaign: run {} done in {:.1} s {progress}",
                            p.index,
                            r.wall_s
                        );
                    }
                }
                _ => k += 1,
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let stopped = stop.is_set();
    if stopped {
        stop_runs(&plans, flying)?;
    }

    // The table of every run done, this time or before.
    let labels: Vec<String> = variants.iter().map(|v| v.label.clone()).collect();
    let mut results = Vec::new();
    let mut failed_all: Vec<RunRecord> = Vec::new();
    for p in &plans {
        match state_of(p, false) {
            State::Done => {
                let path = p.summary();
                let text = std::fs::read_to_string(&path)
                    .map_err(|e| RunError::failed(&format!("reading {}", path.display()), e))?;
                let faults = table::summary_faults(&path, &text).map_err(RunError::Failed)?;
                results.push(RunResult {
                    variant: p.variant,
                    outcome: Outcome::Flown(faults),
                });
            }
            State::Failed(r) => {
                results.push(RunResult {
                    variant: p.variant,
                    outcome: Outcome::Failed(p.kinds.clone()),
                });
                failed_all.push(r);
            }
            State::ToFly => {}
        }
    }
    let rows = table::rows(&results, &labels);
    let md = table::markdown(&rows, &labels);
    write_file(&dir.join("table.csv"), &table::csv(&rows))?;
    write_file(&dir.join("table.md"), &md)?;
    let png = dir.join("recovery.png");
    let seeds = if args.runs == 1 {
        format!("seed {seed0}")
    } else {
        format!("seeds {seed0}-{}", seed0 + args.runs - 1)
    };
    figure::draw(
        &png,
        &format!(
            "{}: recovery after faults, {} runs ({seeds})",
            base.name,
            results.len()
        ),
        &rows,
        variants.len(),
    )
    .map_err(RunError::Failed)?;

    crate::out!("{md}")?;
    crate::outln!(
        "campaign: {} runs: {} flown now, {} done before, {} failed in all{}",
        plans.len(),
        finished_now,
        done_before,
        failed_all.len(),
        if stopped {
            format!(", {} not flown (stopped)", plans.len() - results.len())
        } else {
            String::new()
        }
    )?;
    for r in &failed_all {
        crate::outln!(
            "  run {} (seed {}) failed: {}; log {}",
            r.index,
            r.seed,
            r.how(),
            r.log
        )?;
    }
    match first_start {
        Some(t0) if finished_now > 0 => {
            let minutes = last_end.duration_since(t0).as_secs_f64() / 60.0;
            crate::outln!(
                "campaign: {finished_now} runs in {:.2} min with {jobs} jobs: {:.2} runs per minute",
                minutes,
                finished_now as f64 / minutes.max(1e-9)
            )?;
        }
        _ => crate::outln!("campaign: no run flown now")?,
    }
    crate::outln!(
        "campaign: {} (table.csv, table.md, recovery.png)",
        dir.display()
    )?;
    if stopped {
        return Err(RunError::Failed(format!(
            "stopped by signal with {} of {} runs done; the same command goes on from there",
            results.len(),
            plans.len()
        )));
    }
    Ok(())
}

/// Starts run `plans[plan]` in job slot `slot`.
#[allow(clippy::too_many_arguments)]
fn start(
    args: &CampaignArgs,
    exe: &Path,
    scenario: &Path,
    plans: &[Planned],
    plan: usize,
    slot: usize,
    cpus: &[usize],
    prefix: &str,
) -> Result<Flying, RunError> {
    let p = &plans[plan];
    std::fs::create_dir_all(&p.dir)
        .map_err(|e| RunError::failed(&format!("creating {}", p.dir.display()), e))?;
    remove_if_there(&p.summary())?;
    remove_if_there(&p.record())?;
    let swarm = format!("{prefix}r{}", p.index);
    let mut a: Vec<String> = vec![
        "run".into(),
        scenario.display().to_string(),
        "--clock".into(),
        "lockstep".into(),
        "--seed".into(),
        p.seed.to_string(),
        "--swarm".into(),
        swarm.clone(),
        "--run-dir".into(),
        p.dir.display().to_string(),
        "--summary".into(),
        p.summary().display().to_string(),
        "--quiet".into(),
    ];
    if let Some(ms) = args.barrier_timeout_ms {
        a.extend(["--barrier-timeout-ms".into(), ms.to_string()]);
    }
    if !args.record {
        a.push("--no-record".into());
    }
    if p.pin && !cpus.is_empty() {
        a.extend(["--cpus".into(), cpus[slot % cpus.len()].to_string()]);
    }
    let log = p.log();
    let file = std::fs::File::create(&log)
        .map_err(|e| RunError::failed(&format!("creating {}", log.display()), e))?;
    let err_file = file
        .try_clone()
        .map_err(|e| RunError::failed(&format!("opening {}", log.display()), e))?;
    let mut cmd = Command::new(exe);
    cmd.args(&a)
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(err_file);
    // SAFETY: prctl is async-signal-safe; it only sets this child's parent-death signal.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let child = cmd.spawn().map_err(|e| {
        RunError::failed(&format!("starting run {} ({})", p.index, exe.display()), e)
    })?;
    Ok(Flying {
        plan,
        child,
        slot,
        started: Instant::now(),
        swarm,
        command: format!("echelon {}", a.join(" ")),
    })
}

/// Writes the record of run `p`, which ended with `status`.
fn finish(p: &Planned, f: &Flying, status: ExitStatus) -> Result<RunRecord, RunError> {
    let error = if status.success() {
        match std::fs::read_to_string(p.summary()) {
            Ok(t) if complete_summary(&t, p.duration_s, p.rate_hz) => None,
            Ok(_) => Some(format!(
                "exit 0, but {} does not reach the flight's end",
                p.summary().display()
            )),
            Err(e) => Some(format!("exit 0, but no {}: {e}", p.summary().display())),
        }
    } else {
        None
    };
    let r = RunRecord {
        index: p.index,
        variant: p.variant,
        seed: p.seed,
        exit_code: status.code(),
        signal: status.signal(),
        error,
        log: p.log().display().to_string(),
        wall_s: f.started.elapsed().as_secs_f64(),
        command: f.command.clone(),
    };
    write_file(&p.record(), &to_json(&r)?)?;
    Ok(r)
}

/// Stops every flying run: SIGTERM, SIGKILL after [`STOP_GRACE`]; removes their partial
/// summaries (they fly again when the campaign goes on) and their swarms' namespaces.
fn stop_runs(plans: &[Planned], mut flying: Vec<Flying>) -> Result<(), RunError> {
    for f in &mut flying {
        crate::say!(
            "campaign: stopping run {} (pid {})",
            plans[f.plan].index,
            f.child.id()
        );
        // Not yet reaped (try_wait reaps), so the pid is still this child's.
        if let Ok(None) = f.child.try_wait() {
            send(f.child.id(), libc::SIGTERM);
        }
    }
    let deadline = Instant::now() + STOP_GRACE;
    for f in &mut flying {
        loop {
            match f.child.try_wait() {
                Ok(Some(_)) | Err(_) => break,
                Ok(None) if Instant::now() >= deadline => {
                    crate::say!(
                        "campaign: run {} ignored SIGTERM for {} s: killed",
                        plans[f.plan].index,
                        STOP_GRACE.as_secs()
                    );
                    let _ = f.child.kill();
                    let _ = f.child.wait();
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(50)),
            }
        }
    }
    for f in &flying {
        let p = &plans[f.plan];
        remove_if_there(&p.summary())?;
        remove_if_there(&p.record())?;
        clean_swarm(&f.swarm);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record() -> CampaignRecord {
        CampaignRecord {
            echelon_campaign: 1,
            scenario: "s.toml".into(),
            scenario_toml: "name = \"s\"".into(),
            seed: 1,
            runs: 8,
            grid: vec![],
            variants: vec![],
        }
    }

    #[test]
    fn another_campaign_is_told_apart_by_what_makes_it() {
        let a = record();
        assert!(differences(&a, &a).is_empty());
        let mut b = record();
        b.scenario = "./s.toml".into();
        assert!(
            differences(&a, &b).is_empty(),
            "the path alone changes nothing"
        );
        b.runs = 16;
        b.seed = 5;
        b.grid = vec!["defaults.generator.k1=0.2,0.3".into()];
        let d = differences(&a, &b).join("; ");
        assert_eq!(
            d,
            "--seed 1 there, 5 here; --runs 8 there, 16 here; no --grid there, --grid defaults.generator.k1=0.2,0.3 here"
        );
        let mut c = record();
        c.scenario_toml = "name = \"t\"".into();
        assert!(differences(&a, &c)[0].contains("its scenario"));
    }

    #[test]
    fn a_summary_is_complete_when_it_reaches_the_end() {
        assert!(complete_summary(r#"{"duration_s": 89.98}"#, 90.0, 50.0));
        assert!(!complete_summary(r#"{"duration_s": 41.3}"#, 90.0, 50.0));
        assert!(!complete_summary(r#"{"frames": 3}"#, 90.0, 50.0));
        assert!(!complete_summary("{", 90.0, 50.0));
    }
}
