//! `echelon inject`: a fault injected into a running swarm, launched or started by hand.
//!
//! ```text
//! echelon inject --swarm lab f1/brain kill --restart-after-s 2
//! echelon inject --swarm lab f2/plant freeze --for-s 1
//! echelon inject --swarm lab leader untracked --for-s 0.5
//! echelon inject --swarm lab f1 flood --for-s 2 --per-frame 100
//! ```
//!
//! The target must be there: a process target's claim must be held (the brain, the plant, the
//! mocap emulator, recorder `recorder` or `--recorder NAME`), a vehicle target must have a brain
//! or a plant; anything else is refused (exit 2) naming what the swarm has.
//!
//! - **A launched swarm** (its launcher holds the swarm's claim): the request goes to the
//!   launcher on `<swarm>/faults/fault` ([`Phase::Requested`]); the launcher applies it at its
//!   next frame like a scheduled fault (its supervisor does not restart a fault's victim on its
//!   own; it restarts it after `--restart-after-s`), its summary gets the fault's recovery
//!   metrics, and `inject` prints what the launcher reports back.
//! - **A swarm started by hand**: `inject` acts itself: it signals the holder of the target's
//!   claim; to restart it, it starts the same command line again (read from `/proc/<pid>`, same
//!   folder and environment, its output into `$TMPDIR/echelon-inject-<binary>-<old pid>.log`,
//!   /tmp by default); it runs a
//!   rogue publisher itself; and it publishes the fault's events, which a recorder records.
//!   Motion-capture faults are applied by the mocap emulator from the event in both cases.
//!   Before it exits, `inject` waits (at most 5 s) until the clock has moved past its last
//!   event, so that the mocap emulator and a recorder have taken it (a sample sent to a
//!   subscriber not yet connected is lost when its publisher goes); for a motion-capture fault
//!   a clock that does not move is an error (exit 1), else a warning.

use crate::exit::RunError;
use crate::rogue::Rogue;
use crate::signals::StopFlag;
use echelon_bus::{Bus, CLOCK_SOURCE, FAULT_SOURCE, Role, Subscriber, TopicKind, claim_holder};
use echelon_core::faults::{ActionKind, FaultOccurrence, FaultTarget, Phase, frames_in};
use echelon_core::names::validate_name;
use echelon_messages::{FaultEvent, Tick};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// `echelon inject`.
#[derive(Debug, Clone, clap::Args)]
pub struct InjectArgs {
    /// The swarm.
    #[arg(long)]
    pub swarm: String,
    /// `<vehicle>/brain`, `<vehicle>/plant`, `mocap`, `recorder` (kill, term, freeze) or
    /// `<vehicle>` (untracked, noise, latency, flood, nan).
    pub target: String,
    /// kill, term, freeze, untracked, noise, latency, flood or nan.
    pub action: String,
    /// kill, term: start it again this long after, s.
    #[arg(long)]
    pub restart_after_s: Option<f64>,
    /// freeze and the topic faults: how long, s.
    #[arg(long)]
    pub for_s: Option<f64>,
    /// noise: extra position noise, m.
    #[arg(long)]
    pub sigma_m: Option<f64>,
    /// latency: extra delay, s (a whole number of frames).
    #[arg(long)]
    pub latency_s: Option<f64>,
    /// flood: foreign commands per frame. Default 100.
    #[arg(long)]
    pub per_frame: Option<u32>,
    /// The recorder a `recorder` target means (its --observer-name). Default "recorder", the
    /// launcher's.
    #[arg(long, default_value = "recorder")]
    pub recorder: String,
}

/// How long `inject` waits for a first frame of the swarm's clock (a swarm just started).
const CLOCK_WAIT: Duration = Duration::from_secs(20);

/// What to inject, checked.
struct Request {
    target: FaultTarget,
    action: ActionKind,
    restart_after_s: Option<f64>,
    for_s: Option<f64>,
    value: f64,
}

fn usage(m: String) -> RunError {
    RunError::Usage(m)
}

fn seconds(flag: &str, v: Option<f64>) -> Result<Option<f64>, RunError> {
    match v {
        Some(s) if !(s.is_finite() && s > 0.0) => Err(usage(format!(
            "{flag}: must be a number of seconds > 0, got {s}"
        ))),
        other => Ok(other),
    }
}

impl InjectArgs {
    fn request(&self) -> Result<Request, RunError> {
        validate_name(&self.swarm).map_err(|m| usage(format!("--swarm: {m}")))?;
        let action = ActionKind::ALL
            .into_iter()
            .find(|a| a.as_str() == self.action)
            .ok_or_else(|| {
                usage(format!(
                    "unknown action {:?}: expected one of {}",
                    self.action,
                    ActionKind::ALL.map(|a| a.as_str()).join(", ")
                ))
            })?;
        let target = FaultTarget::parse(&self.target).map_err(|m| usage(format!("target: {m}")))?;
        if let Some(v) = target.vehicle() {
            validate_name(v).map_err(|m| usage(format!("target {:?}: {m}", self.target)))?;
        }
        if action.on_process() != target.is_process() {
            return Err(usage(format!(
                "action {action} needs {}, got {:?}",
                if action.on_process() {
                    "a process: <vehicle>/brain, <vehicle>/plant, mocap or recorder"
                } else {
                    "a vehicle's name"
                },
                self.target
            )));
        }
        let restart_after_s = seconds("--restart-after-s", self.restart_after_s)?;
        let for_s = seconds("--for-s", self.for_s)?;
        let kills = matches!(action, ActionKind::Kill | ActionKind::Term);
        if restart_after_s.is_some() && !kills {
            return Err(usage(format!(
                "--restart-after-s: only a killed or terminated process is restarted; {action} kills nothing"
            )));
        }
        if kills && for_s.is_some() {
            return Err(usage(format!(
                "--for-s: {action} lasts no span (use --restart-after-s)"
            )));
        }
        if !kills && for_s.is_none() {
            return Err(usage(format!("{action} needs --for-s (how long, s)")));
        }
        let flag_for = |flag: &str, given: bool, wanted: ActionKind| -> Result<(), RunError> {
            if given && action != wanted {
                return Err(usage(format!("{flag}: only for {wanted}, not {action}")));
            }
            Ok(())
        };
        flag_for("--sigma-m", self.sigma_m.is_some(), ActionKind::Noise)?;
        flag_for("--latency-s", self.latency_s.is_some(), ActionKind::Latency)?;
        flag_for("--per-frame", self.per_frame.is_some(), ActionKind::Flood)?;
        let value = match action {
            ActionKind::Noise => match self.sigma_m {
                Some(s) if s.is_finite() && s > 0.0 => s,
                Some(s) => return Err(usage(format!("--sigma-m: must be > 0 m, got {s}"))),
                None => return Err(usage("noise needs --sigma-m (m)".into())),
            },
            // Converted to frames once the swarm's frame rate is known.
            ActionKind::Latency => match self.latency_s {
                Some(s) if s.is_finite() && s > 0.0 => s,
                Some(s) => return Err(usage(format!("--latency-s: must be > 0 s, got {s}"))),
                None => return Err(usage("latency needs --latency-s (s)".into())),
            },
            ActionKind::Flood => match self.per_frame.unwrap_or(100) {
                n @ 1..=10_000 => f64::from(n),
                n => return Err(usage(format!("--per-frame: must be 1 to 10000, got {n}"))),
            },
            _ => 0.0,
        };
        Ok(Request {
            target,
            action,
            restart_after_s,
            for_s,
            value,
        })
    }
}

/// The claim naming the process of `target` (`recorder`: the recorder named `recorder`).
fn role_of(target: &FaultTarget, recorder: &str) -> Option<Role> {
    match target {
        FaultTarget::Brain(v) => Some(Role::Brain(v.clone())),
        FaultTarget::Plant(v) => Some(Role::Plant(v.clone())),
        FaultTarget::Mocap => Some(Role::Mocap),
        FaultTarget::Recorder => Some(Role::Recorder(recorder.to_string())),
        FaultTarget::Vehicle(_) => None,
    }
}

fn holder_pid(swarm: &str, role: &Role) -> Result<Option<u32>, RunError> {
    claim_holder(swarm, role)
        .map(|h| h.and_then(|h| h.pid))
        .map_err(|e| RunError::failed("reading the swarm's claims", e))
}

/// Runs `echelon inject`.
pub fn run_inject(args: &InjectArgs) -> Result<(), RunError> {
    let req = args.request()?;
    let swarm = &args.swarm;
    // The target must be there.
    let pid = match role_of(&req.target, &args.recorder) {
        Some(role) => match holder_pid(swarm, &role)? {
            Some(pid) => Some(pid),
            None => {
                return Err(usage(format!(
                    "swarm {swarm:?} has no running {role} (nothing holds its claim): nothing to {}",
                    req.action
                )));
            }
        },
        None => {
            let v = req.target.vehicle().unwrap_or_default();
            let brain = holder_pid(swarm, &Role::Brain(v.to_string()))?;
            let plant = holder_pid(swarm, &Role::Plant(v.to_string()))?;
            if brain.is_none() && plant.is_none() {
                return Err(usage(format!(
                    "swarm {swarm:?} has no vehicle {v:?} (neither its brain nor its plant is running)"
                )));
            }
            None
        }
    };
    let stop = StopFlag::install().map_err(|e| RunError::failed("signal handlers", e))?;
    let bus = Bus::open(swarm, &format!("inject-{}", std::process::id()))
        .map_err(|e| RunError::failed("opening the bus", e))?;
    let mut clock = bus
        .subscriber::<Tick>(CLOCK_SOURCE, TopicKind::Frame)
        .map_err(|e| RunError::failed("clock subscriber", e))?;
    let mut faults = bus
        .subscriber::<FaultEvent>(FAULT_SOURCE, TopicKind::Fault)
        .map_err(|e| RunError::failed("fault subscriber", e))?;
    let mut events = bus
        .publisher::<FaultEvent>(FAULT_SOURCE, TopicKind::Fault)
        .map_err(|e| RunError::failed("fault publisher", e))?;
    // The clock tells the frame and its rate.
    let tick = newest_tick(&mut clock, CLOCK_WAIT).ok_or_else(|| {
        RunError::Failed(format!(
            "swarm {swarm:?} has no clock (no frame from its mocap emulator within {CLOCK_WAIT:?})"
        ))
    })?;
    let rate_hz = 1.0 / tick.dt_s;
    let frames = |s: f64| u32::try_from(frames_in(s, rate_hz)).unwrap_or(u32::MAX);
    let value = if req.action == ActionKind::Latency {
        let n = req.value * rate_hz;
        if (n - n.round()).abs() > 1e-6 || n.round() < 1.0 {
            return Err(usage(format!(
                "--latency-s: must be a whole number of frames of this swarm ({} s at {rate_hz} Hz), got {}",
                1.0 / rate_hz,
                req.value
            )));
        }
        n.round()
    } else {
        req.value
    };
    let occurrence = |phase: Phase, frame: u64| FaultOccurrence {
        frame,
        time_s: frame as f64 / rate_hz,
        index: None,
        action: req.action,
        target: req.target.clone(),
        phase,
        span_frames: req.restart_after_s.or(req.for_s).map_or(0, frames),
        value,
    };
    let publish = |events: &mut echelon_bus::Publisher<FaultEvent>, o: &FaultOccurrence| {
        events
            .publish(&FaultEvent::of(o))
            .map_err(|e| RunError::failed("publishing the fault", e))
    };
    let launched = holder_pid(swarm, &Role::Launcher)?;
    if let Some(launcher) = launched {
        // The launcher applies it, and says so on the fault topic.
        publish(&mut events, &occurrence(Phase::Requested, tick.frame + 1))?;
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline && !stop.is_set() {
            let mut applied = None;
            faults.drain(|e| {
                if let Some(o) = e.occurrence()
                    && o.phase == Phase::Applied
                    && o.index.is_none()
                    && o.action == req.action
                    && o.target == req.target
                {
                    applied = Some(o);
                }
            });
            if let Some(o) = applied {
                crate::outln!(
                    "swarm {swarm:?}: the launcher (pid {launcher}) applied {} {} at frame {} (t = {} s)",
                    o.target,
                    o.action,
                    o.frame,
                    o.time_s
                )?;
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        return Err(RunError::Failed(format!(
            "swarm {swarm:?}: the launcher (pid {launcher}) did not apply the fault within 20 s; see its output"
        )));
    }
    // Started by hand: act here.
    let frame = tick.frame + 1;
    match req.action {
        ActionKind::Kill | ActionKind::Term => {
            let pid = pid.unwrap_or_default();
            let again = req.restart_after_s.map(|_| command_of(pid)).transpose()?;
            let sig = if req.action == ActionKind::Kill {
                libc::SIGKILL
            } else {
                libc::SIGTERM
            };
            signal(pid, sig)?;
            publish(&mut events, &occurrence(Phase::Applied, frame))?;
            crate::outln!(
                "swarm {swarm:?}: {} (pid {pid}) sent {}",
                req.target,
                signame(sig)
            )?;
            if let (Some(after), Some(again)) = (req.restart_after_s, again) {
                wait_gone(pid, Duration::from_secs(10));
                sleep_unless(&stop, Duration::from_secs_f64(after));
                let new = again.spawn(pid)?;
                if let Some(role) = role_of(&req.target, &args.recorder) {
                    wait_claimed(swarm, &role, new, &again.log)?;
                }
                let frame = newest_tick(&mut clock, Duration::from_millis(100))
                    .map_or(frame, |t| t.frame + 1);
                publish(&mut events, &occurrence(Phase::Restarted, frame))?;
                crate::outln!(
                    "swarm {swarm:?}: {} started again as pid {new} ({}; output in {})",
                    req.target,
                    again.line(),
                    again.log.display()
                )?;
            }
        }
        ActionKind::Freeze => {
            let pid = pid.unwrap_or_default();
            signal(pid, libc::SIGSTOP)?;
            publish(&mut events, &occurrence(Phase::Applied, frame))?;
            crate::outln!("swarm {swarm:?}: {} (pid {pid}) frozen", req.target)?;
            sleep_unless(&stop, Duration::from_secs_f64(req.for_s.unwrap_or(0.0)));
            signal(pid, libc::SIGCONT)?;
            let frame =
                newest_tick(&mut clock, Duration::from_millis(100)).map_or(frame, |t| t.frame + 1);
            publish(&mut events, &occurrence(Phase::Ended, frame))?;
            crate::outln!("swarm {swarm:?}: {} (pid {pid}) continued", req.target)?;
        }
        ActionKind::Untracked | ActionKind::Noise | ActionKind::Latency => {
            let o = occurrence(Phase::Applied, frame);
            publish(&mut events, &o)?;
            if !linger(&mut clock, frame, &stop) {
                return Err(RunError::Failed(format!(
                    "swarm {swarm:?}: the clock did not pass frame {frame} within {LINGER:?}: the mocap emulator may not have taken the fault (is the clock paused, or a lockstep observer gone?)"
                )));
            }
            crate::outln!(
                "swarm {swarm:?}: the mocap emulator applies {} to {} from frame {frame} for {} frames",
                req.action,
                req.target,
                o.span_frames
            )?;
        }
        ActionKind::Flood | ActionKind::Nan => {
            let o = occurrence(Phase::Applied, frame);
            let mut rogue =
                Rogue::open(&bus, &o).map_err(|e| RunError::failed("a rogue publisher", e))?;
            publish(&mut events, &o)?;
            let end = rogue.ends_at();
            let mut sent_to = frame;
            while sent_to < end && !stop.is_set() {
                if let Some(t) = newest_tick(&mut clock, Duration::from_millis(200))
                    && t.frame + 1 > sent_to
                {
                    sent_to = t.frame + 1;
                    rogue
                        .publish_frame(sent_to, sent_to as f64 / rate_hz)
                        .map_err(|e| RunError::failed("a rogue publisher", e))?;
                }
            }
            publish(&mut events, &occurrence(Phase::Ended, sent_to))?;
            crate::outln!(
                "swarm {swarm:?}: {} on {} from frame {frame} to {sent_to}",
                req.action,
                req.target
            )?;
        }
    }
    // Every event above is out; a subscriber that had not yet connected to this process's
    // publisher when it sent would lose it if the publisher went now: stay until the clock has
    // moved on (the recorder records the events; best effort: a paused clock only warns).
    if let Some(t) = newest_tick(&mut clock, Duration::from_millis(100))
        && !linger(&mut clock, t.frame + 1, &stop)
    {
        crate::say!(
            "echelon inject: the clock of swarm {swarm:?} did not pass frame {} within {LINGER:?}: a recorder may not have recorded the fault's events",
            t.frame + 1
        );
    }
    Ok(())
}

/// How long `inject` stays, after its last event, for the clock to move on (see [`linger`]).
const LINGER: Duration = Duration::from_secs(5);

/// Waits until the clock has published a frame after `frame` (at most [`LINGER`], or until a
/// signal): then the mocap emulator has taken every fault event published before frame `frame`
/// was composed (it drains them right before composing a frame), and so has every subscriber of
/// the fault topic that keeps up with the clock. An iceoryx2 sample sent to a subscriber that
/// has not yet connected to the sending publisher is lost when that publisher goes (seen: a
/// hand-started swarm's mocap missed an `untracked` event of an `inject` that had exited).
/// False when the clock did not get there.
fn linger(clock: &mut Subscriber<Tick>, frame: u64, stop: &StopFlag) -> bool {
    let deadline = Instant::now() + LINGER;
    while Instant::now() < deadline && !stop.is_set() {
        if newest_tick(clock, Duration::from_millis(50)).is_some_and(|t| t.frame > frame) {
            return true;
        }
    }
    false
}

/// Waits until the restarted process `new` holds `role`'s claim with its own pid (at most 20 s),
/// so that what `inject` prints is true when it exits: between taking the lock and writing its
/// pid, a claimant's file still names its killed predecessor.
fn wait_claimed(swarm: &str, role: &Role, new: u32, log: &std::path::Path) -> Result<(), RunError> {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if holder_pid(swarm, role)? == Some(new) {
            return Ok(());
        }
        let gone = !running(new);
        if gone || Instant::now() >= deadline {
            return Err(RunError::Failed(format!(
                "swarm {swarm:?}: the restarted {role} (pid {new}) {} its claim; see {}",
                if gone {
                    "exited before it took"
                } else {
                    "did not take within 20 s"
                },
                log.display()
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The newest frame on the clock, waiting at most `timeout` for one.
fn newest_tick(clock: &mut Subscriber<Tick>, timeout: Duration) -> Option<Tick> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(t) = clock.latest() {
            return Some(t);
        }
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn signame(sig: i32) -> &'static str {
    match sig {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGSTOP => "SIGSTOP",
        libc::SIGCONT => "SIGCONT",
        _ => "a signal",
    }
}

fn signal(pid: u32, sig: i32) -> Result<(), RunError> {
    crate::signals::send(pid, sig)
        .map_err(|e| RunError::failed(&format!("sending {} to pid {pid}", signame(sig)), e))
}

/// Whether process `pid` exists and is neither a zombie nor dead.
fn running(pid: u32) -> bool {
    crate::procfs::is_running(pid)
}

/// Waits until process `pid` is gone or a zombie (its parent, not us, reaps it).
fn wait_gone(pid: u32, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    while running(pid) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn sleep_unless(stop: &StopFlag, d: Duration) {
    let end = Instant::now() + d;
    while Instant::now() < end && !stop.is_set() {
        std::thread::sleep((end - Instant::now()).min(Duration::from_millis(20)));
    }
}

/// A process's command line, folder and environment, to start it again.
struct Again {
    argv: Vec<String>,
    cwd: PathBuf,
    env: Vec<(String, String)>,
    log: PathBuf,
}

fn command_of(pid: u32) -> Result<Again, RunError> {
    let read = |what: &str| {
        std::fs::read(format!("/proc/{pid}/{what}")).map_err(|e| {
            RunError::failed(
                &format!("reading /proc/{pid}/{what} (to start it again)"),
                e,
            )
        })
    };
    let split = |b: Vec<u8>| -> Vec<String> {
        b.split(|c| *c == 0)
            .filter(|s| !s.is_empty())
            .map(|s| String::from_utf8_lossy(s).into_owned())
            .collect()
    };
    let argv = split(read("cmdline")?);
    if argv.is_empty() {
        return Err(RunError::Failed(format!("pid {pid} has no command line")));
    }
    let env = split(read("environ")?)
        .into_iter()
        .filter_map(|kv| {
            kv.split_once('=')
                .map(|(k, v)| (k.to_string(), v.to_string()))
        })
        .collect();
    let cwd = std::fs::read_link(format!("/proc/{pid}/cwd"))
        .map_err(|e| RunError::failed(&format!("reading /proc/{pid}/cwd"), e))?;
    let exe = std::path::Path::new(&argv[0]).file_name().map_or_else(
        || "process".to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let log = std::env::temp_dir().join(format!("echelon-inject-{exe}-{pid}.log"));
    Ok(Again {
        argv,
        cwd,
        env,
        log,
    })
}

impl Again {
    fn line(&self) -> String {
        self.argv.join(" ")
    }

    fn spawn(&self, old: u32) -> Result<u32, RunError> {
        let log = std::fs::File::create(&self.log)
            .map_err(|e| RunError::failed(&format!("creating {}", self.log.display()), e))?;
        let err = log
            .try_clone()
            .map_err(|e| RunError::failed("log file", e))?;
        let mut cmd = std::process::Command::new(&self.argv[0]);
        cmd.args(&self.argv[1..])
            .current_dir(&self.cwd)
            .env_clear()
            .envs(self.env.iter().cloned())
            .stdin(std::process::Stdio::null())
            .stdout(log)
            .stderr(err);
        // Its own session: it outlives `echelon inject`, as the process it replaces did.
        use std::os::unix::process::CommandExt;
        // SAFETY: setsid(2) is async-signal-safe and touches no memory of the parent.
        unsafe {
            cmd.pre_exec(|| {
                libc::setsid();
                Ok(())
            });
        }
        let child = cmd.spawn().map_err(|e| {
            RunError::failed(
                &format!("starting pid {old}'s command {} again", self.line()),
                e,
            )
        })?;
        Ok(child.id())
    }
}
