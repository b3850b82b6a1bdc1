//! The launcher's fault scheduler: applies a scenario's `[[faults]]`
//! ([`echelon_core::faults`]) at their frames and tells the swarm what it did.
//!
//! Every fault becomes one or two *steps* at frames: applied at frame `F = ⌈t f⌉`, and ended
//! (restarted, thawed, its span over) at `F + ⌈d f⌉`. A step at frame `S` is done after the
//! motion capture published frame `S - 1` and before it publishes `S`:
//!
//! - **Lockstep, exactly.** The launcher is a patient observer of the clock (the mocap never
//!   publishes frame `k` before the launcher acknowledged `k - lag`, and waits for it without a
//!   timeout), so it holds the clock by acknowledging at most `S - 1 - lag` ([`FaultScheduler::ack_cap`]).
//!   When frame `S - 1` is out it waits until the swarm has finished that frame (every plant that
//!   answered frame `S - 2` published its truth for `S`; every brain that answered `S - 2`
//!   published its status for `S - 1`), then acts: a killed or terminated process is reaped and
//!   its bus ports are removed (so its plant does not wait for a dead brain's command); a
//!   restarted brain is waited for until its command topic is open (its plant then waits for its
//!   command of frame `S`), a restarted plant until it published its truth for `S`, a thawed
//!   process until it caught up. Then the launcher publishes a [`FaultEvent`] on
//!   `<swarm>/faults/fault` (the mocap emulator applies the motion-capture faults from it at
//!   `S`; the recorder records it) and lets the clock go. The outcome depends on frames only, not
//!   on the machine's speed: two runs with the same seed give identical summaries.
//! - **Real time**, at the first frame at or after the fault's time, without a hold.
//!
//! A trigger (`after = "formation"`) is evaluated on every frame the launcher completes; its
//! fault acts `max(⌈delay_s f⌉, 2)` frames after the first frame it held. A fault on the mocap
//! emulator in lockstep stops the clock: its restart comes after `restart_after_s` of wall time.
//! Faults before frame `lag + 1` (the clock may run that far before any acknowledgement) act
//! as soon as the launcher sees the clock, and say so.

use crate::exit::RunError;
use crate::rogue::Rogue;
use crate::supervisor::Supervisor;
use echelon_bus::{Bus, FAULT_SOURCE, Publisher, Role, Subscriber, TopicKind};
use echelon_core::faults::{
    ActionKind, Fault, FaultOccurrence, FaultTarget, FaultTime, MIN_TRIGGER_DELAY_FRAMES, Phase,
    Trigger, frame_at, frames_in,
};
use echelon_core::scenario::ClockMode;
use echelon_messages::{Command, FaultEvent, Status, Truth};
use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

/// How long the launcher waits for the swarm to finish a frame, for a restarted process to open
/// its topics or a thawed one to catch up, before it acts anyway (and says the run may not be
/// reproducible).
const SETTLE_TIMEOUT: Duration = Duration::from_secs(20);
/// How long a terminated process has to exit before it is killed.
const TERM_GRACE: Duration = Duration::from_secs(5);

/// What a step does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StepKind {
    Apply,
    End,
}

#[derive(Debug, Clone)]
struct Step {
    frame: u64,
    kind: StepKind,
    fault: Fault,
}

/// A step due at a wall-clock instant (the restart of a lockstep clock that is not running).
#[derive(Debug, Clone)]
struct WallStep {
    at: Instant,
    fault: Fault,
}

/// What the launcher must give the scheduler at each step.
pub struct FaultEnv<'a> {
    /// The run's processes.
    pub sup: &'a mut Supervisor,
    /// The launcher's bus.
    pub bus: &'a Bus,
    /// Waits, at most the given time, until the swarm has finished the frame before the given
    /// one (see the module doc), not waiting for the processes of the given set (stopped or
    /// frozen by a fault); false on a timeout.
    pub settle: &'a mut dyn FnMut(u64, &BTreeSet<FaultTarget>, Duration) -> bool,
}

/// The scheduler (see the module doc).
pub struct FaultScheduler {
    clock: ClockMode,
    rate_hz: f64,
    lag: u64,
    steps: Vec<Step>,
    wall_steps: Vec<WallStep>,
    waiting: Vec<Fault>,
    /// The newest frame whose statuses the launcher completed (triggers are evaluated on it).
    evaluated: Option<u64>,
    /// Supervisor process names of the targets.
    names: BTreeMap<FaultTarget, String>,
    /// The processes a fault stopped or froze and that are not back yet.
    down: BTreeSet<FaultTarget>,
    /// The rogue publishers playing (flood, nan), and the newest frame they played.
    rogues: Vec<Rogue>,
    rogue_frame: Option<u64>,
    events: Publisher<FaultEvent>,
}

impl FaultScheduler {
    /// A scheduler of `faults` (validated, every range drawn) for a swarm clocked by `clock` at
    /// `rate_hz`, whose mocap may run `lag` frames ahead of the launcher; `names` gives the
    /// supervisor's name of every process target.
    pub fn new(
        bus: &Bus,
        faults: Vec<Fault>,
        clock: ClockMode,
        rate_hz: f64,
        lag: u64,
        names: BTreeMap<FaultTarget, String>,
    ) -> Result<Self, RunError> {
        let events = bus
            .publisher::<FaultEvent>(FAULT_SOURCE, TopicKind::Fault)
            .map_err(|e| RunError::failed("fault event publisher", e))?;
        let mut me = Self {
            clock,
            rate_hz,
            lag,
            steps: Vec::new(),
            wall_steps: Vec::new(),
            waiting: Vec::new(),
            evaluated: None,
            names,
            down: BTreeSet::new(),
            rogues: Vec::new(),
            rogue_frame: None,
            events,
        };
        for f in faults {
            match f.when {
                FaultTime::At { time_s } => {
                    let frame = frame_at(time_s, rate_hz);
                    me.schedule(frame, f);
                }
                FaultTime::After { .. } => me.waiting.push(f),
            }
        }
        Ok(me)
    }

    fn schedule(&mut self, frame: u64, fault: Fault) {
        self.steps.push(Step {
            frame,
            kind: StepKind::Apply,
            fault,
        });
        self.steps.sort_by_key(|s| s.frame);
    }

    /// Whether a fault stopped or froze a plant that is not back: its brain is then outside the
    /// lockstep barrier, and the launcher paces the clock by the brains' statuses
    /// ([`FaultScheduler::pace`]).
    pub fn plants_down(&self) -> bool {
        self.clock == ClockMode::Lockstep
            && self.down.iter().any(|t| matches!(t, FaultTarget::Plant(_)))
    }

    /// While [`FaultScheduler::plants_down`]: the highest frame the launcher may acknowledge so
    /// that the clock runs at most one frame ahead of the slowest brain still running, given
    /// each vehicle's newest status frame (`None`: none yet). A brain outside the barrier (its
    /// plant stopped) would otherwise see several frames at once and skip some, as fast as the
    /// machine lets it: its statuses, and its followers, would depend on the machine's speed.
    pub fn pace(&self, newest_status: &[(String, Option<u64>)]) -> Option<u64> {
        if !self.plants_down() {
            return None;
        }
        let slowest = newest_status
            .iter()
            .filter(|(v, _)| !self.down.contains(&FaultTarget::Brain(v.clone())))
            .map(|(_, f)| f.unwrap_or(0))
            .min()?;
        Some((slowest + 1).saturating_sub(self.lag))
    }

    /// Whether there is nothing left to do.
    pub fn is_idle(&self) -> bool {
        self.steps.is_empty()
            && self.wall_steps.is_empty()
            && self.waiting.is_empty()
            && self.rogues.is_empty()
    }

    /// Lockstep: the highest frame the launcher may acknowledge now, so that the clock stops
    /// before the next step's frame (`None`: no limit).
    pub fn ack_cap(&self) -> Option<u64> {
        if self.clock != ClockMode::Lockstep {
            return None;
        }
        let next = self.steps.first().map(|s| s.frame);
        // A trigger may fire on the next frame completed, for a fault at least
        // MIN_TRIGGER_DELAY_FRAMES later.
        let trigger = self.waiting.iter().map(|f| {
            let next_evaluated = self.evaluated.map_or(0, |e| e + 1);
            next_evaluated + self.trigger_delay_frames(f)
        });
        let earliest = next.into_iter().chain(trigger).min()?;
        Some(earliest.saturating_sub(1 + self.lag))
    }

    fn trigger_delay_frames(&self, f: &Fault) -> u64 {
        match f.when {
            FaultTime::After { delay_s, .. } => {
                frames_in(delay_s, self.rate_hz).max(MIN_TRIGGER_DELAY_FRAMES)
            }
            FaultTime::At { .. } => 0,
        }
    }

    /// The launcher completed frame `frame`: `in_formation` says whether every follower's brain
    /// was in state formation in it. Schedules the faults whose trigger holds.
    pub fn completed(&mut self, frame: u64, in_formation: bool) {
        self.evaluated = Some(frame);
        let mut fired = Vec::new();
        self.waiting.retain(|f| {
            let holds = match f.when {
                FaultTime::After {
                    trigger: Trigger::Formation,
                    ..
                } => in_formation,
                FaultTime::At { .. } => true,
            };
            if holds {
                fired.push(f.clone());
            }
            !holds
        });
        for f in fired {
            let at = frame + self.trigger_delay_frames(&f);
            crate::say!(
                "echelon: {} ({}): its trigger held at frame {frame}; it acts at frame {at}",
                f.label(),
                f.describe()
            );
            self.schedule(at, f);
        }
    }

    /// Does every step due before the mocap publishes frame `next_frame` (the newest frame out
    /// plus one), and the wall-clock steps that are due; returns what happened, in order.
    pub fn run_due(
        &mut self,
        next_frame: u64,
        env: &mut FaultEnv<'_>,
    ) -> Result<Vec<FaultOccurrence>, RunError> {
        let mut out = Vec::new();
        let now = Instant::now();
        let (due_wall, later): (Vec<WallStep>, Vec<WallStep>) =
            self.wall_steps.drain(..).partition(|w| w.at <= now);
        self.wall_steps = later;
        for w in due_wall {
            // The clock was not running: the restart is the frame the clock comes back with.
            out.extend(self.end(&w.fault, next_frame, env)?);
        }
        self.play_rogues(next_frame)?;
        while self.steps.first().is_some_and(|s| s.frame <= next_frame) {
            let step = self.steps.remove(0);
            let frame = if step.frame < next_frame {
                crate::say!(
                    "echelon: {} ({}): due at frame {} but the clock is already at {next_frame}{}",
                    step.fault.label(),
                    step.fault.describe(),
                    step.frame,
                    if self.clock == ClockMode::Lockstep {
                        " (faults before the clock's first frames cannot be held): acting now"
                    } else {
                        ": acting now"
                    }
                );
                next_frame
            } else {
                step.frame
            };
            if self.clock == ClockMode::Lockstep && !(env.settle)(frame, &self.down, SETTLE_TIMEOUT)
            {
                crate::say!(
                    "echelon: {}: the swarm did not finish frame {} within {SETTLE_TIMEOUT:?}; acting anyway (this run may not be reproducible)",
                    step.fault.label(),
                    frame.saturating_sub(1)
                );
            }
            match step.kind {
                StepKind::Apply => out.extend(self.apply(&step.fault, frame, env)?),
                StepKind::End => out.extend(self.end(&step.fault, frame, env)?),
            }
        }
        Ok(out)
    }

    /// The rogue publishers' samples of frame `frame`, once per frame; those whose span is
    /// over are dropped (their ports closed).
    fn play_rogues(&mut self, frame: u64) -> Result<(), RunError> {
        if self.rogue_frame.is_some_and(|f| f >= frame) {
            return Ok(());
        }
        self.rogue_frame = Some(frame);
        let time_s = self.time_of(frame);
        for r in &mut self.rogues {
            r.publish_frame(frame, time_s)
                .map_err(|e| RunError::failed("a rogue publisher", e))?;
        }
        self.rogues.retain(|r| r.ends_at() > frame);
        Ok(())
    }

    fn time_of(&self, frame: u64) -> f64 {
        frame as f64 / self.rate_hz
    }

    fn publish(
        &mut self,
        f: &Fault,
        phase: Phase,
        frame: u64,
    ) -> Result<FaultOccurrence, RunError> {
        let o = f.occurrence(phase, frame, self.time_of(frame), self.rate_hz);
        self.events
            .publish(&FaultEvent::of(&o))
            .map_err(|e| RunError::failed("publishing a fault event", e))?;
        Ok(o)
    }

    /// The supervisor's name of the fault's process; a missing one (a live request for a
    /// process this run does not have) is said and the step goes on without it.
    fn process_name(&self, f: &Fault) -> String {
        self.names
            .get(&f.target)
            .cloned()
            .unwrap_or_else(|| format!("{} (not a process of this run)", f.target))
    }

    /// A live fault (`echelon inject`'s request) at frame `frame` or the first frame after
    /// it that is still to come.
    pub fn inject(&mut self, fault: Fault, frame: u64) {
        crate::say!(
            "echelon: live fault requested: {} (at frame {frame})",
            fault.describe()
        );
        self.schedule(frame, fault);
    }

    fn apply(
        &mut self,
        f: &Fault,
        frame: u64,
        env: &mut FaultEnv<'_>,
    ) -> Result<Vec<FaultOccurrence>, RunError> {
        let said = match f.action {
            ActionKind::Kill | ActionKind::Term => {
                let name = self.process_name(f);
                let sig = if f.action == ActionKind::Kill {
                    libc::SIGKILL
                } else {
                    libc::SIGTERM
                };
                self.down.insert(f.target.clone());
                match env.sup.fault_stop(&name, sig, TERM_GRACE) {
                    Ok((pid, status)) => {
                        // Its ports go at once: its plant does not wait for a dead brain.
                        env.bus.cleanup_dead_nodes();
                        format!("{name} (pid {pid}) stopped: {status}")
                    }
                    Err(e) => format!("{name} not stopped: {e}"),
                }
            }
            ActionKind::Freeze => {
                let name = self.process_name(f);
                self.down.insert(f.target.clone());
                match env.sup.signal(&name, libc::SIGSTOP) {
                    Ok(pid) => format!("{name} (pid {pid}) frozen (SIGSTOP)"),
                    Err(e) => format!("{name} not frozen: {e}"),
                }
            }
            ActionKind::Untracked | ActionKind::Noise | ActionKind::Latency => {
                format!("the mocap emulator applies it to {}", f.target)
            }
            ActionKind::Flood | ActionKind::Nan => String::new(),
        };
        let o = self.publish(f, Phase::Applied, frame)?;
        let said = if matches!(f.action, ActionKind::Flood | ActionKind::Nan) {
            match Rogue::open(env.bus, &o) {
                Ok(r) => {
                    let said = format!(
                        "a rogue publisher on {}'s {} until frame {}",
                        f.target,
                        if f.action == ActionKind::Flood {
                            "commands"
                        } else {
                            "poses"
                        },
                        r.ends_at()
                    );
                    self.rogues.push(r);
                    // This frame's samples go out before the frame does.
                    self.rogue_frame = None;
                    self.play_rogues(frame)?;
                    said
                }
                Err(e) => format!("no rogue publisher: {e}"),
            }
        } else {
            said
        };
        crate::say!(
            "echelon: {} ({}) at frame {frame}: {said}",
            f.label(),
            f.describe()
        );
        let span = f.span_frames(self.rate_hz);
        if span > 0 {
            if f.target == FaultTarget::Mocap && self.clock == ClockMode::Lockstep {
                // The clock stops with it: its end comes on the wall clock.
                let after = Duration::from_secs_f64(f.restart_after_s.or(f.for_s).unwrap_or(0.0));
                self.wall_steps.push(WallStep {
                    at: Instant::now() + after,
                    fault: f.clone(),
                });
            } else {
                self.steps.push(Step {
                    frame: frame + span,
                    kind: StepKind::End,
                    fault: f.clone(),
                });
                self.steps.sort_by_key(|s| s.frame);
            }
        }
        Ok(vec![o])
    }

    fn end(
        &mut self,
        f: &Fault,
        frame: u64,
        env: &mut FaultEnv<'_>,
    ) -> Result<Vec<FaultOccurrence>, RunError> {
        let lockstep = self.clock == ClockMode::Lockstep;
        let (phase, said) = match f.action {
            ActionKind::Kill | ActionKind::Term => {
                let name = self.process_name(f);
                // Opened before the start, so that its first truth is not missed.
                let mut ready = if lockstep {
                    Readiness::open(env.bus, &f.target)?
                } else {
                    Readiness::None
                };
                self.down.remove(&f.target);
                let said = match env.sup.fault_restart(&name) {
                    Ok(pid) => {
                        if !ready.wait(frame, SETTLE_TIMEOUT) {
                            crate::say!(
                                "echelon: {}: {name} was not ready within {SETTLE_TIMEOUT:?}; going on (this run may not be reproducible)",
                                f.label()
                            );
                        }
                        format!("{name} started again (pid {pid})")
                    }
                    Err(e) => format!("{name} could not be started again: {e}"),
                };
                (Phase::Restarted, said)
            }
            ActionKind::Freeze => {
                let name = self.process_name(f);
                self.down.remove(&f.target);
                let mut caught_up = if lockstep {
                    Readiness::caught_up(env.bus, &f.target)?
                } else {
                    Readiness::None
                };
                let said = match env.sup.signal(&name, libc::SIGCONT) {
                    Ok(pid) => {
                        if !caught_up.wait(frame, SETTLE_TIMEOUT) {
                            crate::say!(
                                "echelon: {}: {name} did not catch up within {SETTLE_TIMEOUT:?}; going on (this run may not be reproducible)",
                                f.label()
                            );
                        }
                        format!("{name} (pid {pid}) continued (SIGCONT)")
                    }
                    Err(e) => format!("{name} not continued: {e}"),
                };
                (Phase::Ended, said)
            }
            _ => (Phase::Ended, "over".to_string()),
        };
        let o = self.publish(f, phase, frame)?;
        crate::say!(
            "echelon: {} ({}) at frame {frame}: {said}",
            f.label(),
            f.describe()
        );
        Ok(vec![o])
    }
}

/// What the launcher waits for after starting a process again or continuing it, in lockstep,
/// before it lets frame `S` go.
enum Readiness {
    /// A restarted brain: its command topic has a publisher of its process (its subscriptions,
    /// made before it, exist).
    Brain(Subscriber<Command>),
    /// A continued brain: its status for `S - 1` (it worked through the frames it missed).
    Status(Subscriber<Status>),
    /// A restarted or continued plant: its truth for `S`.
    Plant(Subscriber<Truth>),
    /// Nothing to wait for.
    None,
}

impl Readiness {
    fn open(bus: &Bus, target: &FaultTarget) -> Result<Self, RunError> {
        let e = |x: echelon_bus::SubscriberOpenError| RunError::failed("fault readiness", x);
        Ok(match target {
            FaultTarget::Brain(v) => Readiness::Brain(
                bus.subscriber_owned_by::<Command>(v, TopicKind::Cmd, &Role::Brain(v.clone()))
                    .map_err(e)?,
            ),
            FaultTarget::Plant(v) => {
                Readiness::Plant(bus.subscriber::<Truth>(v, TopicKind::Truth).map_err(e)?)
            }
            _ => Readiness::None,
        })
    }

    fn caught_up(bus: &Bus, target: &FaultTarget) -> Result<Self, RunError> {
        let e = |x: echelon_bus::SubscriberOpenError| RunError::failed("fault readiness", x);
        Ok(match target {
            FaultTarget::Brain(v) => {
                Readiness::Status(bus.subscriber::<Status>(v, TopicKind::Status).map_err(e)?)
            }
            FaultTarget::Plant(v) => {
                Readiness::Plant(bus.subscriber::<Truth>(v, TopicKind::Truth).map_err(e)?)
            }
            _ => Readiness::None,
        })
    }

    fn wait(&mut self, frame: u64, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            let ready = match self {
                Readiness::Brain(cmd) => cmd.owner_publisher().is_some(),
                Readiness::Status(status) => {
                    let mut seen = false;
                    status.drain(|s| seen |= s.frame + 1 >= frame);
                    seen
                }
                Readiness::Plant(truth) => {
                    let mut seen = false;
                    truth.drain(|t| seen |= t.frame >= frame);
                    seen
                }
                Readiness::None => true,
            };
            if ready {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}
