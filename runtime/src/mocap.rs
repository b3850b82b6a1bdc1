//! `mocap-emulator`: the emulated VICON of one swarm, and in lockstep its clock master.
//!
//! It discovers plants by their `truth` topics (plants that start later are picked up), measures
//! each with the noise, latency and dropouts of [`echelon_core::mocap`], publishes every rigid
//! body's pose on `<swarm>/<vehicle>/pose` and then the frame on `<swarm>/mocap/frame`.
//!
//! - **Real time**: frames at the rate on the wall clock (absolute deadlines). A plant whose
//!   truth is older than `--stale-ms` is not tracked: no pose is published for it.
//! - **Lockstep**: frame `k` is published when every plant of the barrier has published its truth
//!   for frame `k` (and every observer, e.g. the recorder, has acknowledged frame
//!   `k - observer_lag`). A plant or observer that does not answer within `--barrier-timeout-ms`
//!   is dropped from the barrier; a plant that publishes the awaited frame again rejoins it.
//!
//! **Motion-capture faults.** It subscribes to the swarm's fault topic `<swarm>/faults/fault`
//! and does the faults `untracked`, `noise` and `latency` to the poses of the vehicle they name
//! ([`echelon_core::mocap_faults`] says exactly what each does). It takes the fault events right
//! before it composes each frame (in lockstep after the barrier lets the frame go), so an event
//! the launcher publishes before it acknowledges the frame that lets frame `F` out acts exactly
//! from `F`; an event for a frame already past (a live injection) acts from the next frame for
//! the rest of its span, and the log says so. It logs one line when each fault starts and one
//! when it ends ("mocap-emulator: f1 untracked from frame 1500 for 100 frames", "mocap-emulator:
//! f1 untracked ended at frame 1600"). Events of other actions are not its business.

use crate::args::{FlagScenario, NameList, SwarmArgs, parse_names};
use crate::barrier::{LockstepBarrier, ObserverSeat, PlantSeat};
use crate::exit::RunError;
use crate::signals::StopFlag;
use echelon_bus::{
    Bus, CLOCK_SOURCE, Claim, FAULT_SOURCE, Housekeeping, HousekeepingConfig, HousekeepingUpdate,
    Publisher, Role, Subscriber, TopicKind, WaitOutcome, Waiter,
};
use echelon_core::faults::{FaultTarget, Phase};
use echelon_core::mocap::{BodyTracker, Measurement, MocapConfig};
use echelon_core::mocap_faults::{Change, MocapFaults, Schedule};
use echelon_core::scenario::{ClockMode, Scenario};
use echelon_messages::wire::{body_truth, pose_of};
use echelon_messages::{FaultEvent, Pose, Tick, Truth, monotonic_ns};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// `mocap-emulator`: the motion-capture system of one swarm.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "mocap-emulator",
    version,
    about = "The emulated motion-capture system (and lockstep clock) of an Echelon swarm"
)]
pub struct MocapArgs {
    /// The swarm it measures, and its scenario.
    #[command(flatten)]
    pub swarm: SwarmArgs,
    /// Frame rate, Hz. Default: the scenario's, else 50 (the paper's VICON).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Seed of the noise streams. Default: the scenario's, else 1.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Measurement model: "pose" (positions and attitudes, Section 4) or "full-state" (the whole
    /// state, Section 3.3). Default: the scenario's, else pose.
    #[arg(long)]
    pub model: Option<String>,
    /// Position noise, standard deviation, m. Default: the model's (0.5 mm pose, 0.2 m full state).
    #[arg(long)]
    pub position_sigma_m: Option<f64>,
    /// Latency, whole frames. Default: the scenario's, else 0.
    #[arg(long)]
    pub latency_frames: Option<u32>,
    /// Probability that a body is not tracked in a frame, in [0, 1). Default: the scenario's, else 0.
    #[arg(long)]
    pub dropout_probability: Option<f64>,
    /// Lockstep: plants to wait for before frame 0. Default: the scenario's vehicle count, else 1.
    #[arg(long)]
    pub expect: Option<usize>,
    /// Lockstep: observers (recorder, launcher) whose acknowledgement on <swarm>/<name>/frame the
    /// clock waits for, comma-separated.
    #[arg(long, value_parser = parse_names)]
    pub observers: Option<NameList>,
    /// Lockstep: observers of --observers waited for without a timeout: the launcher, which
    /// holds the clock at a fault's frame until it has applied the fault (and whose death stops
    /// the swarm), comma-separated.
    #[arg(long, value_parser = parse_names)]
    pub patient_observers: Option<NameList>,
    /// Lockstep: how many frames the clock may run ahead of an observer's acknowledgement.
    #[arg(long, default_value_t = 8)]
    pub observer_lag: u64,
    /// Lockstep: wall time after which a silent plant is dropped from the barrier, ms.
    #[arg(long, default_value_t = 1000)]
    pub barrier_timeout_ms: u64,
    /// Lockstep: wall time after which a silent observer is no longer waited for, ms (longer than
    /// the plants': a recorder starved by a loaded machine should not lose frames).
    #[arg(long, default_value_t = 10000)]
    pub observer_timeout_ms: u64,
    /// Real time: a plant whose newest truth is older than this is not tracked, ms.
    #[arg(long, default_value_t = 100)]
    pub stale_ms: u64,
    /// Stop after this many frames (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    pub frames: Option<u64>,
}

/// The resolved configuration.
#[derive(Debug, Clone)]
pub struct MocapRunConfig {
    /// The swarm's name.
    pub swarm: String,
    /// Real time or lockstep.
    pub clock: ClockMode,
    /// The emulated motion capture, from the validated scenario.
    pub mocap: MocapConfig,
    /// Seed of the noise streams.
    pub seed: u64,
    /// Lockstep: plants to wait for before frame 0.
    pub expect: usize,
    /// Lockstep: observers whose acknowledgements the clock waits for.
    pub observers: Vec<String>,
    /// Lockstep: those of `observers` waited for without a timeout.
    pub patient_observers: Vec<String>,
    /// Lockstep: frames the clock may run ahead of an observer.
    pub observer_lag: u64,
    /// Lockstep: a silent plant is dropped from the barrier after this.
    pub barrier_timeout: Duration,
    /// Lockstep: a silent observer is no longer waited for after this.
    pub observer_timeout: Duration,
    /// Real time: a plant whose newest truth is older than this is not tracked.
    pub stale: Duration,
    /// Stop after this many frames.
    pub frames: Option<u64>,
}

impl MocapArgs {
    /// Resolves the configuration: the scenario (or, without one, the swarm-wide defaults)
    /// with the flags, validated.
    pub fn config(&self) -> Result<MocapRunConfig, RunError> {
        self.swarm.validate()?;
        let mut fs = FlagScenario::new(&self.swarm, || {
            Ok(Scenario::with_vehicles("mocap", Vec::new()))
        })?;
        if let Some(r) = self.rate_hz {
            fs.set(
                "--rate-hz",
                &["mocap.rate_hz".into(), "plant_rate_hz".into()],
                |s| s.mocap.rate_hz = r,
            );
        }
        if let Some(m) = &self.model {
            let model = crate::args::parse_measurement_model("--model", m)?;
            fs.set("--model", &["mocap.model".into()], |s| {
                s.mocap.model = model
            });
        }
        if let Some(sigma) = self.position_sigma_m {
            fs.set(
                "--position-sigma-m",
                &["mocap.model.position_sigma_m".into()],
                |s| s.mocap.model = s.mocap.model.with_position_sigma(sigma),
            );
        }
        if let Some(l) = self.latency_frames {
            fs.set("--latency-frames", &["mocap.latency_frames".into()], |s| {
                s.mocap.latency_frames = l
            });
        }
        if let Some(p) = self.dropout_probability {
            fs.set(
                "--dropout-probability",
                &["mocap.dropout_probability".into()],
                |s| s.mocap.dropout_probability = p,
            );
        }
        if let Some(seed) = self.seed {
            fs.set("--seed", &["seed".into()], |s| s.seed = seed);
        }
        let from_file = fs.from_file();
        let valid = if from_file {
            fs.validated()?
        } else {
            fs.validated_swarm()?
        };
        let observers = self.observers.clone().map(|n| n.0).unwrap_or_default();
        if let Some(p) = &self.patient_observers
            && let Some(stray) = p.0.iter().find(|n| !observers.contains(n))
        {
            return Err(RunError::Usage(format!(
                "--patient-observers: {stray:?} is not one of --observers ({})",
                observers.join(",")
            )));
        }
        Ok(MocapRunConfig {
            swarm: self.swarm.swarm.clone(),
            clock: self.swarm.clock_mode(Some(&valid)),
            mocap: valid.mocap_config(),
            seed: valid.seed,
            expect: self
                .expect
                .unwrap_or(if from_file { valid.vehicles.len() } else { 1 }),
            observers,
            patient_observers: self
                .patient_observers
                .clone()
                .map(|n| n.0)
                .unwrap_or_default(),
            observer_lag: self.observer_lag.max(1),
            barrier_timeout: Duration::from_millis(self.barrier_timeout_ms),
            observer_timeout: Duration::from_millis(self.observer_timeout_ms),
            stale: Duration::from_millis(self.stale_ms),
            frames: self.frames,
        })
    }
}

struct Body {
    truth: Subscriber<Truth>,
    pose: Publisher<Pose>,
    tracker: BodyTracker,
    last: Option<Truth>,
    /// Its seat at the lockstep barrier ([`crate::barrier`]).
    seat: PlantSeat,
}

struct Observer {
    ack: Subscriber<Tick>,
    /// Its seat at the lockstep barrier ([`crate::barrier`]).
    seat: ObserverSeat,
}

/// What a waiter key of the mocap watches.
enum Keyed {
    Observer(usize),
    Body(String),
}

struct Mocap<'a> {
    config: &'a MocapRunConfig,
    bus: Bus,
    bodies: BTreeMap<String, Body>,
    observers: Vec<Observer>,
    clock: Publisher<Tick>,
    waiter: Waiter,
    attached: usize,
    /// What each waiter key watches, by key index.
    keyed: Vec<Keyed>,
    /// The keys that fired in the last wait (`None`: drain everything).
    fired: Option<echelon_bus::Fired>,
    housekeeping: Housekeeping,
    discovered: Vec<String>,
    /// The swarm's fault events (launcher, `echelon inject`).
    fault_events: Subscriber<FaultEvent>,
    /// The motion-capture faults scheduled and acting.
    faults: MocapFaults,
    /// Plants a fault stopped or froze (the launcher says so on the fault topic): dropped from
    /// the lockstep barrier at once, not after the barrier timeout.
    stopped_plants: std::collections::BTreeSet<String>,
    /// What one body publishes in a frame (reused).
    delivered: Vec<Measurement>,
}

/// How often the housekeeping thread lists the swarm's plants.
const DISCOVER_EVERY: Duration = Duration::from_millis(100);
/// Most newly discovered plants whose ports are opened in one frame.
const ADOPT_PER_FRAME: usize = 8;
/// How often it removes dead processes' bus resources.
const CLEANUP_EVERY: Duration = Duration::from_secs(5);

impl<'a> Mocap<'a> {
    fn open(config: &'a MocapRunConfig, claim: &mut Claim) -> Result<Self, RunError> {
        let bus = Bus::open(&config.swarm, "mocap")
            .map_err(|e| RunError::failed("opening the bus", e))?;
        // Before the clock and pose publishers exist: brains and plants accept them from this
        // node alone.
        crate::owners::record_node(claim, &bus)?;
        bus.cleanup_dead_nodes();
        let clock = bus
            .publisher::<Tick>(CLOCK_SOURCE, TopicKind::Frame)
            .map_err(|e| RunError::failed("clock publisher", e))?;
        let mut observers = Vec::new();
        let mut waiter = Waiter::new().map_err(|e| RunError::failed("wait set", e))?;
        for name in &config.observers {
            let ack = bus
                .subscriber::<Tick>(name, TopicKind::Frame)
                .map_err(|e| RunError::failed("observer subscriber", e))?;
            waiter
                .attach(&ack)
                .map_err(|e| RunError::failed("wait set", e))?;
            observers.push(Observer {
                ack,
                seat: ObserverSeat::new(),
            });
        }
        let fault_events = bus
            .subscriber::<FaultEvent>(FAULT_SOURCE, TopicKind::Fault)
            .map_err(|e| RunError::failed("fault subscriber", e))?;
        let attached = observers.len();
        let keyed = (0..observers.len()).map(Keyed::Observer).collect();
        let housekeeping = Housekeeping::start(
            &bus,
            HousekeepingConfig {
                discover: vec![TopicKind::Truth],
                discover_every: DISCOVER_EVERY,
                cleanup_every: Some(CLEANUP_EVERY),
            },
        )
        .map_err(|e| RunError::failed("starting the housekeeping thread", e))?;
        Ok(Self {
            config,
            bus,
            bodies: BTreeMap::new(),
            observers,
            clock,
            waiter,
            attached,
            keyed,
            fired: None,
            housekeeping,
            discovered: Vec::new(),
            fault_events,
            faults: MocapFaults::new(config.seed),
            stopped_plants: std::collections::BTreeSet::new(),
            delivered: Vec::new(),
        })
    }

    /// Subscribes to the truth of plants the housekeeping thread found since the last call
    /// (returns at once when there are none: no allocation, no system call).
    fn discover(&mut self) -> Result<(), RunError> {
        let mut failure = None;
        let discovered = &mut self.discovered;
        self.housekeeping.poll(|u| match u {
            HousekeepingUpdate::Discovered { vehicle, .. } => discovered.push(vehicle),
            HousekeepingUpdate::DiscoverFailed(e) => failure = Some(e),
            HousekeepingUpdate::Cleaned(_) => {}
        });
        if let Some(e) = failure {
            crate::say!("mocap-emulator: cannot list the swarm's plants (will retry): {e}");
        }
        if self.discovered.is_empty() {
            return Ok(());
        }
        // Opening a plant's ports takes about a millisecond; a few per frame keep the frames on
        // time while hundreds of plants start.
        let take = self.discovered.len().min(ADOPT_PER_FRAME);
        let names: Vec<String> = self.discovered.drain(..take).collect();
        for name in names {
            if self.bodies.contains_key(&name) {
                continue;
            }
            // The configuration was validated, so this cannot fail; if it did, nothing would
            // be tracked, and the emulator says so and stops.
            let tracker = BodyTracker::new(self.config.mocap, self.config.seed, &name)
                .map_err(|e| RunError::failed("mocap noise", e))?;
            let truth = self
                .bus
                .subscriber::<Truth>(&name, TopicKind::Truth)
                .map_err(|e| RunError::failed("truth subscriber", e))?;
            let pose = self
                .bus
                .publisher::<Pose>(&name, TopicKind::Pose)
                .map_err(|e| RunError::failed("pose publisher", e))?;
            if self.attached < echelon_bus::WAITER_CAPACITY {
                self.waiter
                    .attach(&truth)
                    .map_err(|e| RunError::failed("wait set", e))?;
                self.attached += 1;
                self.keyed.push(Keyed::Body(name.clone()));
            } else {
                crate::say!(
                    "mocap-emulator: plant {name:?}: the waiter is full; its truths are polled"
                );
                self.fired = None;
            }
            self.bodies.insert(
                name,
                Body {
                    truth,
                    pose,
                    tracker,
                    last: None,
                    seat: PlantSeat::default(),
                },
            );
        }
        Ok(())
    }

    /// Takes every truth and acknowledgement waiting, or after a wait only those whose
    /// notification fired (with hundreds of plants, visiting every queue on every wake-up made a
    /// lockstep frame cost O(plants²)).
    fn drain(&mut self) {
        let Some(fired) = self.fired.take() else {
            for b in self.bodies.values_mut() {
                Self::take_truths(b);
            }
            for o in &mut self.observers {
                o.ack.drain(|t| o.seat.ack(t.frame));
            }
            return;
        };
        for key in fired.iter() {
            match self.keyed.get(key.index()) {
                Some(Keyed::Body(name)) => {
                    if let Some(b) = self.bodies.get_mut(name) {
                        Self::take_truths(b);
                    }
                }
                Some(Keyed::Observer(i)) => {
                    if let Some(o) = self.observers.get_mut(*i) {
                        o.ack.drain(|t| o.seat.ack(t.frame));
                    }
                }
                None => {}
            }
        }
    }

    fn take_truths(b: &mut Body) {
        let mut newest = None;
        b.truth.drain(|t| newest = Some(t));
        if let Some(t) = newest {
            b.seat.truth(t.frame);
            b.last = newest;
        }
    }

    /// Waits for a notification; the next [`Mocap::drain`] takes only what fired (everything
    /// after a timeout or a signal, or when some plant is not watched).
    fn wait(&mut self, timeout: Duration) -> Result<(), RunError> {
        self.fired = None;
        if self.attached == 0 {
            std::thread::sleep(timeout.min(Duration::from_millis(5)));
            return Ok(());
        }
        let outcome = self
            .waiter
            .wait(timeout)
            .map_err(|e| RunError::failed("waiting", e))?;
        if let WaitOutcome::Fired(f) = outcome
            && self.attached == self.observers.len() + self.bodies.len()
        {
            self.fired = Some(f);
        }
        Ok(())
    }

    /// Takes the fault events waiting (right before frame `frame` is composed) and says which
    /// motion-capture faults start and end at `frame`.
    fn take_faults(&mut self, frame: u64) {
        let faults = &mut self.faults;
        let stopped = &mut self.stopped_plants;
        self.fault_events.drain(|e| {
            let Some(o) = e.occurrence() else {
                crate::say!(
                    "mocap-emulator: a fault event for frame {} with unknown codes (action {}, target {}, phase {}): ignored",
                    e.frame,
                    e.action,
                    e.target,
                    e.phase
                );
                return;
            };
            if let FaultTarget::Plant(v) = &o.target
                && o.action.on_process()
            {
                match o.phase {
                    Phase::Applied => {
                        stopped.insert(v.clone());
                    }
                    Phase::Ended | Phase::Restarted => {
                        stopped.remove(v);
                    }
                    Phase::Requested => {}
                }
            }
            match faults.schedule(&o, frame) {
                Schedule::NotMine | Schedule::Scheduled(_) => {}
                Schedule::Refused(why) => {
                    crate::say!("mocap-emulator: fault event ignored: {why}");
                }
            }
        });
        if self.faults.is_empty() {
            return;
        }
        for c in self.faults.changes(frame) {
            match c {
                Change::Started(f) => crate::say!("mocap-emulator: {f}"),
                Change::Ended(f) => crate::say!(
                    "mocap-emulator: {} {} ended at frame {frame}",
                    f.vehicle,
                    f.kind.action()
                ),
            }
        }
    }

    fn publish_frame(
        &mut self,
        frame: u64,
        time_s: f64,
        tracked: impl Fn(&Body) -> bool,
    ) -> Result<(), RunError> {
        self.take_faults(frame);
        for (name, b) in self.bodies.iter_mut() {
            if !tracked(b) {
                continue;
            }
            let Some(t) = b.last else { continue };
            let m = b.tracker.measure(frame, time_s, &body_truth(&t));
            self.delivered.clear();
            self.faults.apply(name, frame, m, &mut self.delivered);
            for m in &self.delivered {
                b.pose
                    .publish(&pose_of(m))
                    .map_err(|e| RunError::failed("publishing a pose", e))?;
            }
        }
        let tick = Tick {
            frame,
            time_s,
            dt_s: 1.0 / self.config.mocap.rate_hz,
            lockstep: u8::from(self.config.clock == ClockMode::Lockstep),
            ..Tick::default()
        };
        self.clock
            .publish(&tick)
            .map_err(|e| RunError::failed("publishing the frame", e))
    }
}

/// Runs the emulator until SIGINT/SIGTERM or `--frames`.
pub fn run(args: MocapArgs) -> Result<(), RunError> {
    let config = args.config()?;
    let stop = StopFlag::install().map_err(|e| RunError::failed("signal handlers", e))?;
    run_with(&config, &stop)
}

/// Runs with a given configuration until `stop` is set. Refused (exit 3) while another mocap
/// emulator runs in the swarm.
pub fn run_with(config: &MocapRunConfig, stop: &StopFlag) -> Result<(), RunError> {
    let mut claim = crate::owners::claim(&config.swarm, Role::Mocap)?;
    let mut m = Mocap::open(config, &mut claim)?;
    match config.clock {
        ClockMode::Lockstep => lockstep(&mut m, stop),
        ClockMode::RealTime => real_time(&mut m, stop),
    }
}

fn lockstep(m: &mut Mocap<'_>, stop: &StopFlag) -> Result<(), RunError> {
    let dt = 1.0 / m.config.mocap.rate_hz;
    // Start: wait for the expected plants; continue the numbering of plants already flying (a
    // restarted emulator takes over where its predecessor stopped).
    while !stop.is_set() {
        m.discover()?;
        m.drain();
        if m.bodies.values().filter(|b| b.last.is_some()).count() >= m.config.expect {
            break;
        }
        m.wait(Duration::from_millis(20))?;
    }
    let mut barrier = LockstepBarrier::start(
        m.bodies.values_mut().map(|b| &mut b.seat),
        m.config.observer_lag,
    );
    let timeout = m.config.barrier_timeout;
    while !stop.is_set() {
        let frame = barrier.frame();
        if m.config.frames.is_some_and(|n| frame >= n) {
            break;
        }
        m.discover()?;
        // Barrier: every plant's truth of `frame`, every observer within `lag` frames.
        let started = Instant::now();
        let plant_deadline = started + timeout;
        let observer_deadline = started + m.config.observer_timeout;
        loop {
            m.drain();
            for (name, b) in m.bodies.iter_mut() {
                // Joined: a late start, a restart, or a frozen plant continued.
                if barrier.admit(&mut b.seat) && b.seat.dropped_at.is_some() {
                    crate::say!(
                        "mocap-emulator: plant {name:?} back in the barrier at frame {frame}"
                    );
                }
            }
            for name in &m.stopped_plants {
                if let Some(b) = m.bodies.get_mut(name)
                    && barrier.drop_if_silent(&mut b.seat)
                {
                    crate::say!(
                        "mocap-emulator: plant {name:?} stopped by a fault at frame {frame}: dropped from the barrier"
                    );
                }
            }
            let plants_ready = barrier.plants_ready(m.bodies.values().map(|b| &b.seat));
            let observers_ready = barrier.observers_ready(m.observers.iter().map(|o| &o.seat));
            if (plants_ready && observers_ready) || stop.is_set() {
                break;
            }
            let now = Instant::now();
            if !plants_ready && now >= plant_deadline {
                for (name, b) in m.bodies.iter_mut() {
                    if barrier.drop_if_silent(&mut b.seat) {
                        crate::say!(
                            "mocap-emulator: plant {name:?} silent for {timeout:?} at frame {frame}: dropped from the barrier"
                        );
                    }
                }
                continue;
            }
            if !observers_ready && now >= observer_deadline {
                for (o, name) in m.observers.iter_mut().zip(&m.config.observers) {
                    if m.config.patient_observers.contains(name) {
                        continue;
                    }
                    if barrier.stop_waiting_if_silent(&mut o.seat) {
                        crate::say!(
                            "mocap-emulator: observer {name:?} silent for {:?}: no longer waited for",
                            m.config.observer_timeout
                        );
                    }
                }
                // A patient observer (the launcher applying a fault) is waited for on.
                if barrier.observers_ready(m.observers.iter().map(|o| &o.seat)) {
                    break;
                }
            }
            m.wait(Duration::from_millis(50))?;
        }
        for (o, name) in m.observers.iter_mut().zip(&m.config.observers) {
            if barrier.revive(&mut o.seat) {
                crate::say!(
                    "mocap-emulator: observer {name:?} acknowledges frames again ({}): waited for again at frame {frame}",
                    o.seat.acked.map_or_else(|| "-".into(), |a| a.to_string())
                );
            }
        }
        if stop.is_set() {
            // Stopped while waiting: the frame's barrier is not complete, so it is not published
            // (a recording's last frame always has every plant's truth).
            break;
        }
        m.publish_frame(frame, frame as f64 * dt, |b| b.seat.in_barrier)?;
        barrier.advance();
    }
    Ok(())
}

fn real_time(m: &mut Mocap<'_>, stop: &StopFlag) -> Result<(), RunError> {
    let period = Duration::from_secs_f64(1.0 / m.config.mocap.rate_hz);
    let dt = period.as_secs_f64();
    let stale_ns = m.config.stale.as_nanos() as u64;
    let mut next = Instant::now();
    let mut frame: u64 = 0;
    while !stop.is_set() {
        if m.config.frames.is_some_and(|n| frame >= n) {
            break;
        }
        m.discover()?;
        m.drain();
        let now_ns = monotonic_ns();
        m.publish_frame(frame, frame as f64 * dt, |b| {
            b.last
                .is_some_and(|t| now_ns.saturating_sub(t.stamp_wall_ns) <= stale_ns)
        })?;
        frame += 1;
        next += period;
        loop {
            let now = Instant::now();
            if next <= now || stop.is_set() {
                break;
            }
            std::thread::sleep((next - now).min(Duration::from_millis(20)));
        }
        if Instant::now() > next + period * 10 {
            next = Instant::now(); // we were suspended: do not burst
        }
    }
    Ok(())
}
