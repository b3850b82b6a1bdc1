//! The fault-injection harness: a scenario's processes started by hand in lockstep (mocap
//! emulator, recorder, plants, brains), the test itself an observer of the clock (the mocap never
//! runs more than a few frames ahead of it, so it sees every status), and verbs to kill a chosen
//! process with SIGKILL at a chosen frame and to start it again with the same arguments, and to
//! inject a fault event as the launcher does ([`FaultSwarm::inject_at`]: the motion-capture
//! faults, and the rogue publishers of `flood` and `nan` played from the test's own node).

use crate::Swarm;
use echelon_bus::{
    Bus, CLOCK_SOURCE, FAULT_SOURCE, Publisher, Subscriber, TopicKind, WaitOutcome, Waiter,
};
use echelon_core::faults::{ActionKind, FaultOccurrence, Phase};
use echelon_core::scenario::Scenario;
use echelon_messages::{BrainState, FaultEvent, Status, Tick};
use echelon_runtime::rogue::Rogue;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitStatus;
use std::time::{Duration, Instant};

/// What the observer saw of one brain.
#[derive(Debug, Clone, Default)]
pub struct BrainTrace {
    /// (frame, state, formation error) of every status seen, in order.
    pub statuses: Vec<(u64, BrainState, f64)>,
    /// `frames_rejected` of the newest status.
    pub rejected: u64,
}

impl BrainTrace {
    /// The first frame at or after `from` in state `state`.
    pub fn first_in(&self, state: BrainState, from: u64) -> Option<u64> {
        self.statuses
            .iter()
            .find(|(f, s, _)| *f >= from && *s == state)
            .map(|(f, ..)| *f)
    }
    /// The newest status.
    pub fn last(&self) -> Option<(u64, BrainState, f64)> {
        self.statuses.last().copied()
    }
}

/// One fault test at a time: each flies 8 to 31 processes, and on 2 cores several at once starve
/// each other for seconds (and so trip the barrier's timeouts).
const SERIAL: &str = "fault-swarms";

/// A running swarm under test.
pub struct FaultSwarm {
    /// The scenario the swarm flies (every process reads the same one).
    pub scenario: Scenario,
    /// The MCAP file the swarm's recorder writes (`recording.mcap` in the test's folder).
    pub recording: PathBuf,
    procs: BTreeMap<String, (usize, &'static str, Vec<String>)>,
    /// How many times each process name was started (its logs are `<name>-<n>`, one per start).
    starts: BTreeMap<String, u32>,
    /// The rogue publishers playing (see [`FaultSwarm::inject_at`]).
    rogues: Vec<Rogue>,
    fault_events: Publisher<FaultEvent>,
    ack: Publisher<Tick>,
    clock: Subscriber<Tick>,
    waiter: Waiter,
    statuses: BTreeMap<String, Subscriber<Status>>,
    bus: Bus,
    /// What the observer saw of each brain, by vehicle name (filled as statuses arrive).
    pub traces: BTreeMap<String, BrainTrace>,
    /// The newest clock frame seen.
    pub frame: u64,
    /// The newest frame acknowledged, and the most the next acknowledgements may say.
    acked: Option<u64>,
    ack_limit: Option<u64>,
    /// Each rogue publisher that finished: its action, vehicle and samples published.
    pub rogues_published: Vec<(ActionKind, String, u64)>,
    /// The processes: dropped after the test's own ports and node (fields drop in order), so
    /// that the swarm's namespace can be removed once they are reaped.
    pub swarm: Swarm,
    /// Held until every process above is reaped.
    _serial: crate::lock::TestLock,
}

/// The clock mode a [`FaultSwarm`] flies in.
#[derive(Debug, Clone, Copy)]
enum Clock {
    Lockstep,
    RealTime,
}

impl Clock {
    fn flag(self) -> &'static str {
        match self {
            Self::Lockstep => "lockstep",
            Self::RealTime => "real-time",
        }
    }
}

/// The barrier timeout: long enough that a loaded machine (tests run in parallel on 2 cores) does not
/// drop a live observer, short enough that a killed process costs the test little.
const TIMEOUT_MS: &str = "2000";

/// How many frames the lockstep clock may run ahead of the test's acknowledgement (the mocap
/// emulator's `--observer-lag`, given explicitly): frame `f` goes out once the test has
/// acknowledged frame `f - OBSERVER_LAG`.
pub const OBSERVER_LAG: u64 = 8;
const OBSERVER_LAG_FLAG: &str = "8";

impl FaultSwarm {
    /// Starts `scenario` (a built-in name) in lockstep with a recorder; the processes are named
    /// "mocap", "recorder", `plant:<vehicle>` and `brain:<vehicle>`.
    pub fn start(tag: &str, scenario: &str) -> Self {
        let sc = Scenario::parse_builtin(scenario).expect("built-in scenario");
        Self::start_spec(tag, sc, Clock::Lockstep, |_| scenario.to_string())
    }

    /// Starts `scenario` (a built-in name) in real time, as [`FaultSwarm::start`] does in
    /// lockstep: the test's observer then only watches (the clock does not wait for it), and
    /// its verbs count frames as they come.
    pub fn start_real_time(tag: &str, scenario: &str) -> Self {
        let sc = Scenario::parse_builtin(scenario).expect("built-in scenario");
        Self::start_spec(tag, sc, Clock::RealTime, |_| scenario.to_string())
    }

    /// Starts a scenario given in full (written into the test's folder, every process reads
    /// that file), as [`FaultSwarm::start`] does a built-in one.
    pub fn start_scenario(tag: &str, scenario: Scenario) -> Self {
        let text = scenario.to_toml();
        Self::start_spec(tag, scenario, Clock::Lockstep, |dir| {
            crate::write_scenario(dir, "scenario", &text)
        })
    }

    fn start_spec(
        tag: &str,
        sc: Scenario,
        mode: Clock,
        spec: impl FnOnce(&std::path::Path) -> String,
    ) -> Self {
        let serial = crate::lock::exclusive(SERIAL);
        let swarm = Swarm::new(tag);
        let scenario = spec(swarm.dir.path());
        let scenario = scenario.as_str();
        let recording = swarm.dir.path().join("recording.mcap");
        let bus = Bus::open(&swarm.name, "fault-observer").expect("bus");
        let ack = bus
            .publisher::<Tick>("test", TopicKind::Frame)
            .expect("ack");
        let clock = bus
            .subscriber::<Tick>(CLOCK_SOURCE, TopicKind::Frame)
            .expect("clock");
        let fault_events = bus
            .publisher::<FaultEvent>(FAULT_SOURCE, TopicKind::Fault)
            .expect("fault events");
        let mut waiter = Waiter::new().expect("waiter");
        waiter.attach(&clock).expect("attach");
        let mut statuses = BTreeMap::new();
        for v in &sc.vehicles {
            statuses.insert(
                v.name.clone(),
                bus.subscriber::<Status>(&v.name, TopicKind::Status)
                    .expect("status"),
            );
        }
        let mut me = Self {
            _serial: serial,
            swarm,
            scenario: sc.clone(),
            recording: recording.clone(),
            procs: BTreeMap::new(),
            starts: BTreeMap::new(),
            rogues: Vec::new(),
            fault_events,
            bus,
            ack,
            clock,
            waiter,
            statuses,
            traces: BTreeMap::new(),
            frame: 0,
            acked: None,
            ack_limit: None,
            rogues_published: Vec::new(),
        };
        let common = |extra: &[&str]| -> Vec<String> {
            let mut v: Vec<String> = ["--scenario", scenario, "--clock", mode.flag()]
                .iter()
                .map(|s| s.to_string())
                .collect();
            v.extend(extra.iter().map(|s| s.to_string()));
            v
        };
        me.launch(
            "recorder",
            "echelon-recorder",
            vec![
                "--out".into(),
                recording.display().to_string(),
                "--scenario".into(),
                scenario.into(),
                "--observer-name".into(),
                "recorder".into(),
            ],
        );
        me.wait_for_log("recorder", "recording swarm", Duration::from_secs(20));
        let (mocap, plant): (&[&str], &[&str]) = match mode {
            Clock::Lockstep => (
                &[
                    "--observers",
                    "recorder,test",
                    "--barrier-timeout-ms",
                    TIMEOUT_MS,
                    "--observer-lag",
                    OBSERVER_LAG_FLAG,
                ],
                &["--barrier-timeout-ms", TIMEOUT_MS],
            ),
            Clock::RealTime => (&[], &[]),
        };
        me.launch("mocap", "mocap-emulator", common(mocap));
        for v in &sc.vehicles {
            let mut args = common(&["--vehicle", &v.name]);
            args.extend(plant.iter().map(|a| a.to_string()));
            me.launch(&format!("plant:{}", v.name), "plant-proc", args);
        }
        for v in &sc.vehicles {
            let bin = if v.path.is_some() {
                "leader-proc"
            } else {
                "follower-proc"
            };
            me.launch(
                &format!("brain:{}", v.name),
                bin,
                common(&["--vehicle", &v.name]),
            );
        }
        me
    }

    fn launch(&mut self, name: &str, bin: &'static str, args: Vec<String>) {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        // One log per start: a restart must not overwrite what its predecessor wrote.
        let n = self.starts.entry(name.to_string()).or_insert(0);
        let label = format!("{}-{n}", name.replace(':', "-"));
        *n += 1;
        let i = self.swarm.start(&label, bin, &refs);
        self.procs.insert(name.to_string(), (i, bin, args));
    }

    /// The log (stdout and stderr) of the newest process started as `name`.
    pub fn log(&self, name: &str) -> String {
        self.swarm.log(self.procs[name].0)
    }

    /// Flies on (acknowledging the clock) until the log of process `name` contains `needle`;
    /// panics after `timeout`.
    pub fn fly_until_logged(&mut self, name: &str, needle: &str, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        while !self.log(name).contains(needle) {
            assert!(
                Instant::now() < deadline,
                "{name} did not log {needle:?} within {timeout:?}: {}",
                self.log(name)
            );
            self.idle(Duration::from_millis(20));
        }
    }

    fn wait_for_log(&self, name: &str, needle: &str, timeout: Duration) {
        let i = self.procs[name].0;
        let deadline = Instant::now() + timeout;
        while !self.swarm.log(i).contains(needle) {
            assert!(
                Instant::now() < deadline,
                "{name} not ready: {}",
                self.swarm.log(i)
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Kills process `name` with SIGKILL and reaps it.
    pub fn kill(&mut self, name: &str) {
        let i = self.procs[name].0;
        self.swarm.signal(i, libc::SIGKILL);
        assert!(
            self.swarm.wait(i, Duration::from_secs(5)).is_some(),
            "{name} did not die"
        );
    }

    /// Stops process `name` with SIGSTOP (frozen, not dead: it keeps its ports and its claim).
    pub fn freeze(&mut self, name: &str) {
        let i = self.procs[name].0;
        self.swarm.signal(i, libc::SIGSTOP);
    }

    /// Continues process `name` (SIGCONT) after [`FaultSwarm::freeze`].
    pub fn thaw(&mut self, name: &str) {
        let i = self.procs[name].0;
        self.swarm.signal(i, libc::SIGCONT);
    }

    /// The pid of the newest process started as `name`.
    pub fn pid(&self, name: &str) -> u32 {
        self.swarm.pid(self.procs[name].0)
    }

    /// Starts a second process with the same arguments as `name` while the first runs (it is
    /// not a replacement: `name` still means the first); returns its index in
    /// [`FaultSwarm::swarm`].
    pub fn start_second(&mut self, name: &str) -> usize {
        let (_, bin, args) = self.procs[name].clone();
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        self.swarm
            .start(&format!("{}-second", name.replace(':', "-")), bin, &refs)
    }

    /// Flies on (acknowledging the clock) until process `i` of [`FaultSwarm::swarm`] exits;
    /// `None` after `timeout`.
    pub fn fly_until_exit(&mut self, i: usize, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(st) = self.swarm.wait(i, Duration::ZERO) {
                return Some(st);
            }
            if Instant::now() > deadline {
                return None;
            }
            self.idle(Duration::from_millis(20));
        }
    }

    /// Starts process `name` again with the same arguments.
    pub fn restart(&mut self, name: &str) {
        let (_, bin, args) = self.procs[name].clone();
        self.launch(name, bin, args);
    }

    /// The names of the processes started (sorted; a restarted one once).
    pub fn process_names(&self) -> Vec<String> {
        self.procs.keys().cloned().collect()
    }

    /// What the observer's status subscriber of `vehicle` took and refused, and how many
    /// publishers its topic has (for a failure message).
    pub fn status_counters(&self, vehicle: &str) -> String {
        match self.statuses.get(vehicle) {
            Some(sub) => format!(
                "{:?} ({} publisher(s), service {}; {}; its /dev/shm files {:?})",
                sub.counters(),
                sub.publishers(),
                sub.service_id(),
                sub.wiring(),
                crate::shm_files_of_port(&sub.wiring())
            ),
            None => format!("no status subscriber of {vehicle}"),
        }
    }

    /// What a new subscriber of `vehicle`'s statuses takes while the clock runs 20 frames (for
    /// a failure message). Nothing, not even the history: the brain has published nothing yet.
    /// Statuses while the observer's own subscriber took none: the observer's port is cut off,
    /// or the brain began to publish just now (the probe runs after the failure; issue 17).
    pub fn fresh_status_probe(&mut self, vehicle: &str) -> String {
        let mut sub = match self.bus.subscriber::<Status>(vehicle, TopicKind::Status) {
            Ok(s) => s,
            Err(e) => return format!("no probe: {e}"),
        };
        let mut frames = Vec::new();
        let to = self.frame + 20;
        let deadline = Instant::now() + Duration::from_secs(5);
        while self.frame < to && Instant::now() < deadline {
            self.idle(Duration::from_millis(5));
            sub.drain(|s| frames.push(s.frame));
        }
        format!(
            "a new subscriber took {} status(es) {:?} from {} publisher(s), {:?}, service {}; {}; its /dev/shm files {:?}",
            frames.len(),
            frames.iter().take(5).collect::<Vec<_>>(),
            sub.publishers(),
            sub.counters(),
            sub.service_id(),
            sub.wiring(),
            crate::shm_files_of_port(&sub.wiring())
        )
    }

    /// Whether process `name` is still running.
    pub fn alive(&mut self, name: &str) -> bool {
        let i = self.procs[name].0;
        self.swarm.wait(i, Duration::ZERO).is_none()
    }

    /// The processes that exited on their own (crashed), by name.
    pub fn crashed(&mut self, except: &[&str]) -> Vec<String> {
        let names: Vec<String> = self.procs.keys().cloned().collect();
        names
            .into_iter()
            .filter(|n| !except.contains(&n.as_str()) && !self.alive(n))
            .collect()
    }

    /// Runs until the clock reaches `frame` (or `wall` passes, which panics).
    pub fn run_to(&mut self, frame: u64, wall: Duration) {
        let deadline = Instant::now() + wall;
        while self.frame < frame {
            assert!(
                Instant::now() < deadline,
                "the swarm stalled at frame {} (waiting for {frame})",
                self.frame
            );
            self.poll();
        }
    }

    /// Flies on until `pred` holds, for at most `within` of wall time: for what takes a
    /// process's start-up (wall time, not frames: the lockstep clock does not wait for a
    /// process that has not joined yet). Returns the wall time and the frames it took, or
    /// `None`.
    pub fn fly_until_within(
        &mut self,
        within: Duration,
        mut pred: impl FnMut(&Self) -> bool,
    ) -> Option<(Duration, u64)> {
        let (start, from) = (Instant::now(), self.frame);
        loop {
            if pred(self) {
                return Some((start.elapsed(), self.frame - from));
            }
            if start.elapsed() > within {
                return None;
            }
            self.poll();
        }
    }

    /// Runs until `pred` holds (or `frames` more frames pass, which returns false).
    pub fn run_until(&mut self, frames: u64, mut pred: impl FnMut(&Self) -> bool) -> bool {
        let end = self.frame + frames;
        let deadline = Instant::now() + Duration::from_secs(120);
        while self.frame < end {
            if pred(self) {
                return true;
            }
            assert!(
                Instant::now() < deadline,
                "the swarm stalled at frame {}",
                self.frame
            );
            self.poll();
        }
        pred(self)
    }

    fn poll(&mut self) {
        let _ = self.waiter.wait(Duration::from_millis(20));
        let mut newest = None;
        self.clock.drain(|t| newest = Some(t));
        for (name, sub) in &mut self.statuses {
            let trace = self.traces.entry(name.clone()).or_default();
            sub.drain(|s| {
                let st = BrainState::try_from(s.state).unwrap_or(BrainState::Failed);
                trace.statuses.push((s.frame, st, s.formation_error_m));
                trace.rejected = s.frames_rejected;
            });
        }
        if let Some(t) = newest {
            // The rogue publishers' samples of every frame since the last one seen, before
            // that frame is acknowledged (as the launcher plays them).
            let first = if self.acked.is_some() && t.frame > self.frame {
                self.frame + 1
            } else {
                t.frame
            };
            let dt = 1.0 / self.scenario.mocap.rate_hz;
            for k in first..=t.frame {
                for r in &mut self.rogues {
                    r.publish_frame(k, k as f64 * dt).expect("rogue publisher");
                }
            }
            let (done, playing): (Vec<Rogue>, Vec<Rogue>) = self
                .rogues
                .drain(..)
                .partition(|r| r.ends_at() <= t.frame + 1);
            self.rogues = playing;
            for r in done {
                self.rogues_published
                    .push((r.action(), r.vehicle().to_string(), r.published()));
            }
            self.frame = t.frame;
        }
        // Acknowledges the newest frame seen, or as much of it as a hold allows; again after a
        // hold even without a new frame (the clock waits for it).
        let ack = self.ack_limit.map_or(self.frame, |l| self.frame.min(l));
        if newest.is_some() || self.acked.is_some_and(|a| a < ack) {
            self.ack
                .publish(&Tick {
                    frame: ack,
                    ..Tick::default()
                })
                .expect("ack");
            self.acked = Some(ack);
        }
    }

    /// Runs the lockstep clock to frame `f - 1` and holds it there: the test acknowledges no
    /// frame that would let frame `f` out (at most `f - 1 - OBSERVER_LAG`) until the next verb.
    /// Panics when it is too late (frame `f` may be out already) or after `wall`.
    pub fn hold_before(&mut self, f: u64, wall: Duration) {
        assert!(
            f > OBSERVER_LAG && self.acked.is_none_or(|a| a + OBSERVER_LAG < f),
            "too late to hold the clock before frame {f}: frame {:?} acknowledged",
            self.acked
        );
        self.ack_limit = Some(f - 1 - OBSERVER_LAG);
        self.run_to(f - 1, wall);
        self.ack_limit = None;
        assert_eq!(self.frame, f - 1, "the clock ran past the held frame");
    }

    /// Publishes a fault event from the test's own node on `<swarm>/faults/fault`, now (a live
    /// injection, if the clock is past its frame).
    pub fn publish_fault(&mut self, o: &FaultOccurrence) {
        self.fault_events
            .publish(&FaultEvent::of(o))
            .expect("publishing a fault event");
    }

    /// Injects `o` as the launcher does in lockstep: holds the clock before `o.frame`
    /// ([`FaultSwarm::hold_before`]), publishes its event, and for an applied `flood` or `nan`
    /// starts its rogue publisher on the test's own node (it publishes each frame of its span,
    /// before the test acknowledges the frame; its count ends up in
    /// [`FaultSwarm::rogues_published`]). The next verb lets frame `o.frame` out.
    pub fn inject_at(&mut self, o: &FaultOccurrence, wall: Duration) {
        self.hold_before(o.frame, wall);
        self.publish_fault(o);
        if o.phase == Phase::Applied && matches!(o.action, ActionKind::Flood | ActionKind::Nan) {
            let r = Rogue::open(&self.bus, o).expect("a rogue publisher");
            self.rogues.push(r);
        }
    }

    /// The test's own bus node (to play a rogue publisher).
    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// Dead nodes that no survivor has cleaned up (runs the clean-up and counts what it did).
    pub fn stale_nodes(&self) -> u64 {
        self.bus.cleanup_dead_nodes().cleaned
    }

    /// The newest state of every brain.
    pub fn states(&self) -> BTreeMap<String, BrainState> {
        self.traces
            .iter()
            .filter_map(|(n, t)| t.last().map(|(_, s, _)| (n.clone(), s)))
            .collect()
    }

    /// What a failed check saw: the test's frame and every brain's newest status as (frame,
    /// state, formation error m).
    pub fn seen(&self) -> String {
        let last: BTreeMap<&String, Option<(u64, BrainState, f64)>> =
            self.traces.iter().map(|(n, t)| (n, t.last())).collect();
        format!("at frame {}: {last:?}", self.frame)
    }

    /// Every brain, by a status of the last 5 frames, in formation with a generator error below
    /// `max_error_m`.
    pub fn all_in_formation(&self, max_error_m: f64) -> bool {
        self.scenario.vehicles.iter().all(|v| {
            self.traces
                .get(&v.name)
                .and_then(BrainTrace::last)
                .is_some_and(|(f, s, e)| {
                    f + 5 >= self.frame && s == BrainState::Formation && e < max_error_m
                })
        })
    }

    /// Stops every process with SIGTERM (the recorder last, so its file is complete) and
    /// returns the exit statuses of those that were still running.
    pub fn stop(&mut self) -> BTreeMap<String, Option<i32>> {
        let mut out = BTreeMap::new();
        let names: Vec<String> = self
            .procs
            .keys()
            .filter(|n| *n != "recorder")
            .cloned()
            .collect();
        for n in names.iter().chain(std::iter::once(&"recorder".to_string())) {
            let i = self.procs[n].0;
            if self.swarm.wait(i, Duration::ZERO).is_none() {
                self.swarm.signal(i, libc::SIGTERM);
                let st = self.swarm.wait(i, Duration::from_secs(5));
                if st.is_none() {
                    let pid = self.swarm.pid(i);
                    eprintln!("{n} ignored SIGTERM for 5 s: {}", crate::where_is(pid));
                }
                out.insert(n.clone(), st.and_then(|s| s.code()));
            }
        }
        let _ = &self.bus;
        out
    }

    /// Flies [`WINDOW`] frames on and 5 more (at most `wall` of wall time); returns the
    /// window's last frame.
    pub fn fly_window(&mut self, wall: Duration) -> u64 {
        let to = self.frame + WINDOW;
        self.run_to(to + 5, wall);
        to
    }

    /// Checks that nothing crashed and that every process stops with status 0 on SIGTERM, and
    /// returns the recording, checked complete.
    pub fn finish_clean(&mut self) -> echelon_recorder::Recording {
        assert!(
            self.crashed(&[]).is_empty(),
            "crashed: {:?}",
            self.crashed(&[])
        );
        let codes = self.stop();
        assert_eq!(
            codes.keys().cloned().collect::<Vec<_>>(),
            self.process_names(),
            "not every process was running at the stop: {codes:?}"
        );
        assert!(
            codes.values().all(|c| *c == Some(0)),
            "unclean exits on SIGTERM: {codes:?}"
        );
        let rec = echelon_recorder::Recording::open(&self.recording).expect("recording");
        assert!(rec.complete, "the recording is not complete");
        rec
    }

    /// Waits on the clock only (for verbs that do not need statuses).
    pub fn idle(&mut self, d: Duration) {
        let end = Instant::now() + d;
        while Instant::now() < end {
            if let Ok(WaitOutcome::Interrupted) = self.waiter.wait(Duration::from_millis(20)) {
                break;
            }
            self.poll();
        }
    }
}

/// The true formation error of one follower over a window of recorded frames (see
/// [`true_formation_error_with`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueFormationError {
    /// RMS over the window, m: eq. (7), (33) from true positions with the follower's virtual
    /// heading `ψ_r` (its reference's `heading_rad`), the number `echelon report` gives.
    pub rms_m: f64,
    /// Largest over the window, m (as `rms_m`).
    pub max_m: f64,
    /// RMS over the window, m, with the heading of the leader's true velocity `ψ_L` in place of
    /// `ψ_r`: from the truth alone (a wrong `ψ_r` puts the follower at the wrong place around
    /// its leader with `rms_m` small). Larger than `rms_m` on turns, where `ψ_r` and `ψ_L`
    /// differ.
    pub leader_heading_rms_m: f64,
    /// Largest over the window, m (as `leader_heading_rms_m`).
    pub leader_heading_max_m: f64,
    /// The window's last frame.
    pub to: u64,
}

/// The true formation error of `follower` with respect to `leader` at offset `offset_m` over
/// the `n` frames ending at frame `to` (inclusive), from the recording's true positions. The
/// error is [`echelon_core::summary::SummaryBuilder`]'s, eq. (7), (33):
/// `‖R(ψ)ᵀ (p_L - p_F)_xy - d_xy, p_Lz - p_Fz - d_z‖`, fed with the true positions of each
/// frame and `ψ` the
/// follower's virtual heading (its recorded reference) or the heading of the leader's true
/// horizontal velocity (see [`TrueFormationError`]). Panics unless both have a truth and the
/// follower a reference in each of the `n` frames, or when the leader's horizontal speed is
/// below 5 cm/s (its heading undefined): no data is no pass.
pub fn true_formation_error_with(
    rec: &echelon_recorder::Recording,
    follower: &str,
    leader: &str,
    offset_m: [f64; 3],
    to: u64,
    n: u64,
) -> TrueFormationError {
    use echelon_core::summary::{SummaryBuilder, VehicleSample};
    use echelon_messages::Truth;
    assert!(
        n > 0 && to + 1 >= n,
        "a window of {n} frames ending at {to}"
    );
    let in_window = |f: u64| f + n > to && f <= to;
    let track = |v: &str| {
        rec.vehicles
            .get(v)
            .unwrap_or_else(|| panic!("{}: nothing recorded of {v}", rec.path.display()))
    };
    let truths = |v: &str| -> BTreeMap<u64, Truth> {
        track(v)
            .truth
            .iter()
            .filter(|t| in_window(t.frame))
            .map(|t| (t.frame, *t))
            .collect()
    };
    let (of_f, of_l) = (truths(follower), truths(leader));
    let headings: BTreeMap<u64, f64> = track(follower)
        .reference
        .iter()
        .filter(|r| in_window(r.frame))
        .map(|r| (r.frame, r.heading_rad))
        .collect();
    let names = vec![leader.to_string(), follower.to_string()];
    let leaders = vec![None, Some((0, offset_m.into()))];
    let mut own = SummaryBuilder::new("own heading", names.clone(), leaders.clone(), 0.0);
    let mut true_h = SummaryBuilder::new("leader heading", names, leaders, 0.0);
    let sample = |t: &Truth, h: Option<f64>| {
        Some(VehicleSample {
            position_m: t.position(),
            on_ground: t.has(Truth::ON_GROUND),
            virtual_heading_rad: h,
            tracking_error_m: None,
            formation_started: false,
            state: "formation",
            formation_error_m: None,
        })
    };
    let (mut sq, mut max, mut l_sq, mut l_max) = (0.0, 0.0f64, 0.0, 0.0f64);
    for k in to + 1 - n..=to {
        let (f, l, h) = (of_f.get(&k), of_l.get(&k), headings.get(&k));
        let (Some(f), Some(l), Some(h)) = (f, l, h) else {
            panic!(
                "{}: at frame {k} (a window of {n} frames to {to}): truth of {follower} {}, \
                 of {leader} {}, reference of {follower} {}",
                rec.path.display(),
                if f.is_some() { "present" } else { "missing" },
                if l.is_some() { "present" } else { "missing" },
                if h.is_some() { "present" } else { "missing" },
            );
        };
        let v = l.velocity_ned_mps;
        assert!(
            v[0].hypot(v[1]) >= 0.05,
            "{leader} hovers at frame {k} ({v:?} m/s): its heading is undefined"
        );
        let error = |b: &mut SummaryBuilder, h: f64| {
            b.add_frame(k as f64, &[sample(l, None), sample(f, Some(h))]);
            let e = b.last_formation_errors()[1].unwrap_or(f64::NAN);
            assert!(e.is_finite(), "{follower}: no formation error at frame {k}");
            e
        };
        let e = error(&mut own, *h);
        let el = error(&mut true_h, v[1].atan2(v[0]));
        sq += e * e;
        max = max.max(e);
        l_sq += el * el;
        l_max = l_max.max(el);
    }
    TrueFormationError {
        rms_m: (sq / n as f64).sqrt(),
        max_m: max,
        leader_heading_rms_m: (l_sq / n as f64).sqrt(),
        leader_heading_max_m: l_max,
        to,
    }
}

/// [`true_formation_error_with`] for `follower`, its leader and its offset in `scenario`.
pub fn true_formation_error(
    rec: &echelon_recorder::Recording,
    scenario: &Scenario,
    follower: &str,
    to: u64,
    n: u64,
) -> TrueFormationError {
    let v = scenario
        .vehicle(follower)
        .unwrap_or_else(|| panic!("{follower}: not in the scenario"));
    let (Some(leader), Some(offset)) = (&v.leader, v.offset_m) else {
        panic!("{follower}: not a follower");
    };
    true_formation_error_with(rec, follower, leader, offset, to, n)
}

/// "Back in formation" is judged from the truth over this many frames (5 s) after the brains
/// say so (every test flies them before it stops).
pub const WINDOW: u64 = 250;

/// The largest true formation error (RMS over a [`WINDOW`]) of a follower back in formation.
pub struct Bound {
    /// With the follower's virtual heading ψ_r (the number `echelon report` gives).
    pub rms_m: f64,
    /// With the heading of the leader's true velocity ψ_L.
    pub leader_heading_rms_m: f64,
}

/// Section 4 (the paper's 100-tap moving average, whose ~1 s delay dominates): a clean run's
/// summary gives 0.465 m RMS; its worst 5-s window 0.477 m (ψ_r), 0.957 m (ψ_L, larger on the
/// lemniscate's turns). Bound: the worst window and 25 %.
pub const SECTION_4: Bound = Bound {
    rms_m: 0.60,
    leader_heading_rms_m: 1.20,
};

/// Cascade-15 (Kalman estimator): a clean run's summary gives 0.005 to 0.017 m RMS; the worst
/// 5-s window of any follower 0.022 m (ψ_r), 0.209 m (ψ_L). Measured 5 s after the brains say
/// a restarted l1-0's level is back: l2-0 0.032 m (ψ_r; still settling); under two suites and
/// a release build at once, l1-0 itself 0.053 m (a restart under load misses more frames, in
/// wall time, before its brain runs: the transient it recovers from is larger). Bound: the
/// loaded measurement and 50 % (ψ_r: 0.08 m), the clean worst window and 30 % (ψ_L).
pub const CASCADE_15: Bound = Bound {
    rms_m: 0.08,
    leader_heading_rms_m: 0.27,
};

/// Every follower of the swarm's scenario is in formation by the truth over the [`WINDOW`]
/// frames ending at `to`: its true formation error (RMS) below `bound` with both headings.
/// Panics on a missing frame (see [`true_formation_error`]).
pub fn assert_truly_in_formation(
    rec: &echelon_recorder::Recording,
    s: &FaultSwarm,
    to: u64,
    bound: &Bound,
    what: &str,
) {
    let followers: Vec<&str> = s
        .scenario
        .vehicles
        .iter()
        .filter(|v| v.leader.is_some())
        .map(|v| v.name.as_str())
        .collect();
    assert!(!followers.is_empty(), "no followers to judge");
    for f in followers {
        let e = true_formation_error(rec, &s.scenario, f, to, WINDOW);
        eprintln!(
            "{what}: {f}'s true formation error over frames {}..={to}: {:.4} m RMS (max {:.4}) with ψ_r, {:.4} m RMS (max {:.4}) with ψ_L",
            to + 1 - WINDOW,
            e.rms_m,
            e.max_m,
            e.leader_heading_rms_m,
            e.leader_heading_max_m
        );
        assert!(
            e.rms_m < bound.rms_m && e.leader_heading_rms_m < bound.leader_heading_rms_m,
            "{what}: {f} not in formation by the truth over frames {}..={to}: {:.4} m RMS with ψ_r (bound {}), {:.4} m with ψ_L (bound {})",
            to + 1 - WINDOW,
            e.rms_m,
            bound.rms_m,
            e.leader_heading_rms_m,
            bound.leader_heading_rms_m
        );
    }
}
