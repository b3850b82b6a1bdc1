//! Fault schedules: a scenario's `[[faults]]`, what each entry does to which process or topic
//! and when, and the draws of a campaign.
//!
//! ```toml
//! [[faults]]
//! at_s = 30.0                  # sim time, s; or { uniform = [15, 45] } (drawn, see below)
//! target = "f1/brain"          # <vehicle>/brain, <vehicle>/plant, mocap, recorder, <vehicle>
//! action = "kill"              # SIGKILL; "term" is SIGTERM
//! restart_after_s = 2.0        # optional: started again with the same arguments
//!
//! [[faults]]
//! after = "formation"          # instead of at_s: once every follower is in formation ...
//! delay_s = 5.0                # ... and this long after (default 1 s)
//! target = { one_of = ["f1/plant", "f2/plant"] }   # drawn, see below
//! action = "freeze"            # SIGSTOP, then SIGCONT after for_s
//! for_s = 2.0
//! ```
//!
//! Actions and their fields:
//! - on a process (`<vehicle>/brain`, `<vehicle>/plant`, `mocap`, `recorder`): `kill` and `term`
//!   (optional `restart_after_s`), `freeze` (`for_s`);
//! - done by the motion-capture emulator to one vehicle's poses (target `<vehicle>`):
//!   `untracked` (no pose for `for_s`), `noise` (extra Gaussian position noise of `sigma_m` for
//!   `for_s`), `latency` (each pose delivered `latency_s` late, a whole number of frames, for
//!   `for_s`);
//! - from a rogue publisher on one vehicle's topics (target `<vehicle>`): `flood` (`per_frame`
//!   foreign commands each frame on its command topic, default 100, for `for_s`) and `nan` (one
//!   foreign pose full of NaN each frame on its pose topic, for `for_s`). Receivers refuse and
//!   count them: the flight must not notice.
//!
//! A fault at sim time `t` acts at frame `⌈t f⌉` of the motion capture (rate `f`): in lockstep
//! exactly there (the launcher holds the clock at that frame until the fault is applied, so two
//! runs with the same seed give identical summaries), in real time at the first frame at or
//! after `t`. A fault `after = "formation"` acts `⌈delay_s f⌉` frames (at least 2) after the
//! first frame in which every follower's brain is in formation.
//!
//! **Draws.** Any of `at_s`, `delay_s`, `restart_after_s` and `for_s` may be
//! `{ uniform = [a, b] }` and `target` may be `{ one_of = [...] }`: [`Scenario::draw_faults`]
//! replaces each by a value drawn from its own seeded stream (the scenario's seed for
//! `echelon run`, the run's for `echelon campaign`), and the run's folder keeps the scenario
//! as flown, with the drawn values.

use crate::scenario::{Scenario, ScenarioError, ScenarioErrorKind};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fmt;

/// A number, or a range a run draws it from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Drawn {
    /// This value.
    Value(f64),
    /// Drawn uniformly from `[a, b]`.
    Uniform {
        /// `[a, b]`, `a <= b`.
        uniform: [f64; 2],
    },
}

impl Drawn {
    /// The value, when it is not a range.
    pub fn value(self) -> Option<f64> {
        match self {
            Self::Value(v) => Some(v),
            Self::Uniform { .. } => None,
        }
    }
    /// The value, or a range's lower end.
    pub fn low(self) -> f64 {
        match self {
            Self::Value(v) => v,
            Self::Uniform { uniform: [a, _] } => a,
        }
    }
    fn draw(self, rng: &mut ChaCha8Rng) -> Self {
        match self {
            Self::Uniform { uniform: [a, b] } if a.is_finite() && b.is_finite() && a <= b => {
                // Whole milliseconds, so that a drawn scenario prints and reads back exactly.
                let v = if a == b { a } else { rng.random_range(a..=b) };
                Self::Value((v * 1000.0).round() / 1000.0)
            }
            other => other,
        }
    }
}

/// A target, or a list a run draws it from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum DrawnTarget {
    /// This target.
    Value(String),
    /// One of these, drawn uniformly.
    OneOf {
        /// The candidates.
        one_of: Vec<String>,
    },
}

/// What a fault waits for instead of a time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    /// The first frame in which every follower's brain is in state `formation`.
    Formation,
}

/// What a fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionKind {
    /// SIGKILL the target process.
    Kill,
    /// SIGTERM the target process.
    Term,
    /// SIGSTOP the target process, SIGCONT after `for_s`.
    Freeze,
    /// The motion capture loses the vehicle for `for_s`.
    Untracked,
    /// Extra position noise on the vehicle's poses for `for_s`.
    Noise,
    /// The vehicle's poses arrive `latency_s` late for `for_s`.
    Latency,
    /// A rogue publisher floods the vehicle's command topic for `for_s`.
    Flood,
    /// A rogue publisher sends NaN poses on the vehicle's pose topic for `for_s`.
    Nan,
}

impl ActionKind {
    /// Every action, in the order of the module doc.
    pub const ALL: [ActionKind; 8] = [
        Self::Kill,
        Self::Term,
        Self::Freeze,
        Self::Untracked,
        Self::Noise,
        Self::Latency,
        Self::Flood,
        Self::Nan,
    ];
    /// Its name in scenarios.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Kill => "kill",
            Self::Term => "term",
            Self::Freeze => "freeze",
            Self::Untracked => "untracked",
            Self::Noise => "noise",
            Self::Latency => "latency",
            Self::Flood => "flood",
            Self::Nan => "nan",
        }
    }
    /// Its code in a fault event on the bus (its index in [`ActionKind::ALL`]).
    pub const fn code(self) -> u8 {
        self as u8
    }
    /// The action of a fault event's code.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(usize::from(code)).copied()
    }
    /// Whether it acts on a process (kill, term, freeze) rather than on a vehicle's topics.
    pub const fn on_process(self) -> bool {
        matches!(self, Self::Kill | Self::Term | Self::Freeze)
    }
    /// Whether the motion-capture emulator does it (untracked, noise, latency).
    pub const fn by_mocap(self) -> bool {
        matches!(self, Self::Untracked | Self::Noise | Self::Latency)
    }
}

impl fmt::Display for ActionKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One `[[faults]]` entry as written (see the module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// Sim time at which it acts, s (exactly one of `at_s` and `after`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_s: Option<Drawn>,
    /// The condition after which it acts (exactly one of `at_s` and `after`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub after: Option<Trigger>,
    /// With `after`: how long after the condition, s. Default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_s: Option<Drawn>,
    /// `<vehicle>/brain`, `<vehicle>/plant`, `mocap`, `recorder` or `<vehicle>`.
    pub target: DrawnTarget,
    /// What it does.
    pub action: ActionKind,
    /// `kill`, `term`: start the process again this long after, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart_after_s: Option<Drawn>,
    /// `freeze`, `untracked`, `noise`, `latency`, `flood`, `nan`: how long, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub for_s: Option<Drawn>,
    /// `noise`: standard deviation of the extra position noise, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_m: Option<f64>,
    /// `latency`: the extra delay, s (a whole number of frames, at least one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency_s: Option<f64>,
    /// `flood`: foreign commands per frame. Default 100.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub per_frame: Option<u32>,
}

/// What a fault acts on.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FaultTarget {
    /// A vehicle's brain process.
    Brain(String),
    /// A vehicle's plant process.
    Plant(String),
    /// The motion-capture emulator process (in lockstep, the clock).
    Mocap,
    /// The recorder process.
    Recorder,
    /// A vehicle's topics (motion-capture faults, rogue publishers).
    Vehicle(String),
}

impl FaultTarget {
    /// Parses `<vehicle>/brain`, `<vehicle>/plant`, `mocap`, `recorder` or `<vehicle>` (no
    /// check that the vehicle exists).
    pub fn parse(s: &str) -> Result<Self, String> {
        match s.split_once('/') {
            Some((v, "brain")) if !v.is_empty() => Ok(Self::Brain(v.to_string())),
            Some((v, "plant")) if !v.is_empty() => Ok(Self::Plant(v.to_string())),
            Some((_, role)) => Err(format!(
                "{s:?}: the role after '/' must be \"brain\" or \"plant\", got {role:?}"
            )),
            None if s == "mocap" => Ok(Self::Mocap),
            None if s == "recorder" => Ok(Self::Recorder),
            None if s.is_empty() => Err("empty target".to_string()),
            None => Ok(Self::Vehicle(s.to_string())),
        }
    }
    /// The vehicle it names, if any.
    pub fn vehicle(&self) -> Option<&str> {
        match self {
            Self::Brain(v) | Self::Plant(v) | Self::Vehicle(v) => Some(v),
            Self::Mocap | Self::Recorder => None,
        }
    }
    /// Whether it is a process.
    pub fn is_process(&self) -> bool {
        !matches!(self, Self::Vehicle(_))
    }
    /// Its code in a fault event: 0 brain, 1 plant, 2 mocap, 3 recorder, 4 vehicle.
    pub fn code(&self) -> u8 {
        match self {
            Self::Brain(_) => 0,
            Self::Plant(_) => 1,
            Self::Mocap => 2,
            Self::Recorder => 3,
            Self::Vehicle(_) => 4,
        }
    }
    /// The target of a fault event's code and vehicle name.
    pub fn from_code(code: u8, vehicle: &str) -> Option<Self> {
        let v = vehicle.to_string();
        match code {
            0 => Some(Self::Brain(v)),
            1 => Some(Self::Plant(v)),
            2 => Some(Self::Mocap),
            3 => Some(Self::Recorder),
            4 => Some(Self::Vehicle(v)),
            _ => None,
        }
    }
}

impl fmt::Display for FaultTarget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Brain(v) => write!(f, "{v}/brain"),
            Self::Plant(v) => write!(f, "{v}/plant"),
            Self::Mocap => f.write_str("mocap"),
            Self::Recorder => f.write_str("recorder"),
            Self::Vehicle(v) => f.write_str(v),
        }
    }
}

/// When a validated fault acts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultTime {
    /// At frame `⌈time_s f⌉`.
    At {
        /// Sim time, s.
        time_s: f64,
    },
    /// `⌈delay_s f⌉` frames (at least 2) after the first frame the trigger holds.
    After {
        /// The condition.
        trigger: Trigger,
        /// The delay, s.
        delay_s: f64,
    },
}

/// [`Fault::index`] of a fault injected live (`echelon inject`), not from the scenario.
pub const LIVE_INDEX: usize = usize::MAX;

/// A validated fault, every value drawn: what the launcher and the mocap emulator apply.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// Its index in the scenario's `[[faults]]`; [`LIVE_INDEX`] for a live injection.
    pub index: usize,
    /// When it acts.
    pub when: FaultTime,
    /// What it acts on.
    pub target: FaultTarget,
    /// What it does.
    pub action: ActionKind,
    /// `kill`, `term`: restarted this long after, s.
    pub restart_after_s: Option<f64>,
    /// How long it lasts, s (`freeze` and the topic faults).
    pub for_s: Option<f64>,
    /// `noise`: extra position noise, m.
    pub sigma_m: f64,
    /// `latency`: extra delay, frames.
    pub latency_frames: u32,
    /// `flood`: foreign commands per frame.
    pub per_frame: u32,
}

impl Fault {
    /// A live injection's fault from the request `echelon inject` published (its
    /// [`Phase::Requested`] occurrence), at a motion capture of `rate_hz`.
    pub fn live(request: &FaultOccurrence, rate_hz: f64) -> Self {
        let span_s = f64::from(request.span_frames) / rate_hz;
        let spans = !matches!(request.action, ActionKind::Kill | ActionKind::Term);
        Self {
            index: LIVE_INDEX,
            when: FaultTime::At {
                time_s: request.time_s,
            },
            target: request.target.clone(),
            action: request.action,
            restart_after_s: (!spans && request.span_frames > 0).then_some(span_s),
            for_s: spans.then_some(span_s),
            sigma_m: if request.action == ActionKind::Noise {
                request.value
            } else {
                0.0
            },
            latency_frames: if request.action == ActionKind::Latency {
                request.value as u32
            } else {
                0
            },
            per_frame: if request.action == ActionKind::Flood {
                request.value as u32
            } else {
                0
            },
        }
    }

    /// "fault 2" or "live fault", for logs.
    pub fn label(&self) -> String {
        if self.index == LIVE_INDEX {
            "live fault".to_string()
        } else {
            format!("fault {}", self.index)
        }
    }

    /// "f1/brain kill at 30 s, restarted after 2 s": one line for logs and tables.
    pub fn describe(&self) -> String {
        let when = match self.when {
            FaultTime::At { time_s } => format!("at {time_s} s"),
            FaultTime::After { trigger, delay_s } => {
                format!("{delay_s} s after {}", trigger_name(trigger))
            }
        };
        let mut s = format!("{} {} {when}", self.target, self.action);
        if let Some(r) = self.restart_after_s {
            s += &format!(", restarted after {r} s");
        }
        if let Some(d) = self.for_s {
            s += &format!(" for {d} s");
        }
        s
    }
    /// The number of frames from the fault's frame to its end (restart or end of span): 0
    /// when it has none.
    pub fn span_frames(&self, rate_hz: f64) -> u64 {
        self.restart_after_s
            .or(self.for_s)
            .map_or(0, |d| frames_in(d, rate_hz))
    }
}

fn trigger_name(t: Trigger) -> &'static str {
    match t {
        Trigger::Formation => "formation",
    }
}

/// The frame at which something at sim time `time_s` acts, at a motion capture of `rate_hz`:
/// `⌈time_s rate_hz⌉` (a time within 1 µs of a frame's instant is that frame).
pub fn frame_at(time_s: f64, rate_hz: f64) -> u64 {
    let f = time_s * rate_hz;
    let r = f.round();
    if (f - r).abs() * 1e6 < rate_hz.max(1.0) {
        r.max(0.0) as u64
    } else {
        f.ceil().max(0.0) as u64
    }
}

/// The number of frames in `duration_s` at `rate_hz`: `⌈duration_s rate_hz⌉`.
pub fn frames_in(duration_s: f64, rate_hz: f64) -> u64 {
    frame_at(duration_s, rate_hz)
}

/// What became of a fault at a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Applied at the frame (the target did not see it: killed, frozen, untracked from it).
    Applied,
    /// Its span ended at the frame (thawed, tracked again, the rogue publisher gone).
    Ended,
    /// The killed or terminated process was started again and flies from the frame.
    Restarted,
    /// `echelon inject` asks the swarm's launcher to apply it (at its next frame); the
    /// launcher answers with the fault's own occurrences. Not a fault's happening: summaries
    /// and the motion-capture emulator ignore it.
    Requested,
}

impl Phase {
    /// Its code in a fault event.
    pub const fn code(self) -> u8 {
        match self {
            Self::Applied => 0,
            Self::Ended => 1,
            Self::Restarted => 2,
            Self::Requested => 3,
        }
    }
    /// The phase of a fault event's code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Applied),
            1 => Some(Self::Ended),
            2 => Some(Self::Restarted),
            3 => Some(Self::Requested),
            _ => None,
        }
    }
    /// Its name.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Applied => "applied",
            Self::Ended => "ended",
            Self::Restarted => "restarted",
            Self::Requested => "requested",
        }
    }
}

/// One thing that happened to a fault, as the launcher (or `echelon inject`) publishes it on
/// the fault topic and the recorder records it: what summaries and reports are computed from.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultOccurrence {
    /// The frame at which it happened.
    pub frame: u64,
    /// Sim time of that frame, s.
    pub time_s: f64,
    /// The scenario's `[[faults]]` index, `None` for a live injection.
    pub index: Option<usize>,
    /// What was done.
    pub action: ActionKind,
    /// To what.
    pub target: FaultTarget,
    /// Applied, ended or restarted.
    pub phase: Phase,
    /// How many frames it lasts from `frame` (0: no span, e.g. a kill without restart): the
    /// motion-capture emulator and the rogue publishers act for this long.
    pub span_frames: u32,
    /// `noise`: sigma, m; `latency`: frames; `flood`: commands per frame; else 0.
    pub value: f64,
}

impl Fault {
    /// The occurrence of this fault's `phase` at `frame` (time `time_s`), at a motion capture
    /// of `rate_hz`.
    pub fn occurrence(
        &self,
        phase: Phase,
        frame: u64,
        time_s: f64,
        rate_hz: f64,
    ) -> FaultOccurrence {
        FaultOccurrence {
            frame,
            time_s,
            index: (self.index != LIVE_INDEX).then_some(self.index),
            action: self.action,
            target: self.target.clone(),
            phase,
            span_frames: u32::try_from(self.span_frames(rate_hz)).unwrap_or(u32::MAX),
            value: match self.action {
                ActionKind::Noise => self.sigma_m,
                ActionKind::Latency => f64::from(self.latency_frames),
                ActionKind::Flood => f64::from(self.per_frame),
                _ => 0.0,
            },
        }
    }
}

/// The least number of frames between a trigger and its fault (the launcher learns a frame's
/// statuses once the next frame is out).
pub const MIN_TRIGGER_DELAY_FRAMES: u64 = 2;

use ScenarioErrorKind as K;

fn bad(field: String, message: impl Into<String>) -> ScenarioError {
    ScenarioError::new(K::BadFault, field, message)
}

impl Scenario {
    /// Replaces every range of `[[faults]]` by a value drawn with `seed` (each fault and field
    /// from its own stream, so that adding a fault does not change the others' draws).
    pub fn draw_faults(&mut self, seed: u64) {
        for (i, f) in self.faults.iter_mut().enumerate() {
            let stream = |field: u64| {
                ChaCha8Rng::seed_from_u64(
                    seed ^ (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ field << 56,
                )
            };
            f.at_s = f.at_s.map(|d| d.draw(&mut stream(1)));
            f.delay_s = f.delay_s.map(|d| d.draw(&mut stream(2)));
            f.restart_after_s = f.restart_after_s.map(|d| d.draw(&mut stream(3)));
            f.for_s = f.for_s.map(|d| d.draw(&mut stream(4)));
            if let DrawnTarget::OneOf { one_of } = &f.target
                && !one_of.is_empty()
            {
                let k = stream(5).random_range(0..one_of.len());
                f.target = DrawnTarget::Value(one_of[k].clone());
            }
        }
    }

    /// Whether any fault entry still holds a range (drawn by [`Scenario::draw_faults`]).
    pub fn faults_have_ranges(&self) -> bool {
        self.faults.iter().any(|f| {
            [f.at_s, f.delay_s, f.restart_after_s, f.for_s]
                .iter()
                .flatten()
                .any(|d| d.value().is_none())
                || matches!(f.target, DrawnTarget::OneOf { .. })
        })
    }

    /// Checks `[[faults]]`: every error names `faults[i].<field>` and the value. Ranges are
    /// checked as ranges (both ends); the flown values come from [`Scenario::draw_faults`].
    pub(crate) fn validate_faults(&self) -> Result<(), ScenarioError> {
        for (i, f) in self.faults.iter().enumerate() {
            self.fault_of(i, f)?;
        }
        Ok(())
    }

    /// The validated faults (their ranges' lower ends where not drawn: draw first).
    pub(crate) fn resolved_faults(&self) -> Vec<Fault> {
        self.faults
            .iter()
            .enumerate()
            .filter_map(|(i, f)| self.fault_of(i, f).ok())
            .collect()
    }

    fn fault_of(&self, i: usize, f: &FaultSpec) -> Result<Fault, ScenarioError> {
        let field = |name: &str| format!("faults[{i}].{name}");
        let end = self.duration_s;
        let rate = self.mocap.rate_hz;
        // A range's ends, or its value: every one must pass.
        let ends = |name: &str, d: Drawn| -> Result<f64, ScenarioError> {
            let (a, b) = match d {
                Drawn::Value(v) => (v, v),
                Drawn::Uniform { uniform: [a, b] } => {
                    if !(a.is_finite() && b.is_finite() && a <= b) {
                        return Err(bad(
                            field(name),
                            format!(
                                "a range {{ uniform = [a, b] }} needs finite a <= b, got [{a}, {b}]"
                            ),
                        ));
                    }
                    (a, b)
                }
            };
            if !(a.is_finite() && b.is_finite()) {
                return Err(ScenarioError::new(
                    K::NonFinite,
                    field(name),
                    format!("must be a finite number, got {a}"),
                ));
            }
            Ok(b)
        };
        let positive = |name: &str, d: Drawn| -> Result<f64, ScenarioError> {
            let hi = ends(name, d)?;
            let lo = d.low();
            if lo <= 0.0 {
                return Err(ScenarioError::new(
                    K::NonPositive,
                    field(name),
                    format!("must be > 0 s, got {lo}"),
                ));
            }
            Ok(hi)
        };
        let target_text = match &f.target {
            DrawnTarget::Value(t) => vec![t.clone()],
            DrawnTarget::OneOf { one_of } if one_of.is_empty() => {
                return Err(bad(field("target"), "{ one_of = [] } lists no target"));
            }
            DrawnTarget::OneOf { one_of } => one_of.clone(),
        };
        let mut targets = Vec::new();
        for t in &target_text {
            let target = FaultTarget::parse(t).map_err(|m| bad(field("target"), m))?;
            if let Some(v) = target.vehicle()
                && !self.vehicles.iter().any(|x| x.name == v)
            {
                return Err(ScenarioError::new(
                    K::UnknownTarget,
                    field("target"),
                    format!(
                        "{t:?} names vehicle {v:?}, which the scenario does not fly (its vehicles: {})",
                        self.vehicles
                            .iter()
                            .map(|x| x.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
            let fits = if f.action.on_process() {
                target.is_process()
            } else {
                matches!(target, FaultTarget::Vehicle(_))
            };
            if !fits {
                let want = if f.action.on_process() {
                    "a process: <vehicle>/brain, <vehicle>/plant, mocap or recorder"
                } else {
                    "a vehicle's name (its poses or commands)"
                };
                return Err(bad(
                    field("target"),
                    format!("action {:?} needs {want}, got {t:?}", f.action.as_str()),
                ));
            }
            targets.push(target);
        }
        let when = match (f.at_s, f.after) {
            (Some(_), Some(_)) => {
                return Err(bad(field("at_s"), "give either at_s or after, not both"));
            }
            (None, None) => {
                return Err(ScenarioError::new(
                    K::MissingField,
                    field("at_s"),
                    "a fault needs at_s (sim time, s) or after = \"formation\"",
                ));
            }
            (Some(at), None) => {
                if f.delay_s.is_some() {
                    return Err(bad(
                        field("delay_s"),
                        "delay_s goes with after, not with at_s",
                    ));
                }
                let hi = ends("at_s", at)?;
                let lo = at.low();
                if lo < 0.0 {
                    return Err(ScenarioError::new(
                        K::OutOfRange,
                        field("at_s"),
                        format!("must be >= 0 s, got {lo}"),
                    ));
                }
                if hi >= end {
                    return Err(ScenarioError::new(
                        K::PastEnd,
                        field("at_s"),
                        format!("{hi} s is not before the end of the flight (duration_s = {end})"),
                    ));
                }
                FaultTime::At { time_s: lo }
            }
            (None, Some(trigger)) => {
                let delay_s = match f.delay_s {
                    None => 1.0,
                    Some(d) => {
                        ends("delay_s", d)?;
                        d.low()
                    }
                };
                if delay_s < 0.0 {
                    return Err(ScenarioError::new(
                        K::OutOfRange,
                        field("delay_s"),
                        format!("must be >= 0 s, got {delay_s}"),
                    ));
                }
                FaultTime::After { trigger, delay_s }
            }
        };
        let start_hi = match (f.at_s, when) {
            (Some(at), _) => ends("at_s", at)?,
            (None, FaultTime::After { .. }) => 0.0,
            (None, FaultTime::At { time_s }) => time_s,
        };
        // The fields each action takes; any other is an error naming it.
        let takes = |name: &str| -> bool {
            match name {
                "restart_after_s" => matches!(f.action, ActionKind::Kill | ActionKind::Term),
                "for_s" => !matches!(f.action, ActionKind::Kill | ActionKind::Term),
                "sigma_m" => f.action == ActionKind::Noise,
                "latency_s" => f.action == ActionKind::Latency,
                "per_frame" => f.action == ActionKind::Flood,
                _ => true,
            }
        };
        let given = [
            ("restart_after_s", f.restart_after_s.is_some()),
            ("for_s", f.for_s.is_some()),
            ("sigma_m", f.sigma_m.is_some()),
            ("latency_s", f.latency_s.is_some()),
            ("per_frame", f.per_frame.is_some()),
        ];
        for (name, is) in given {
            if is && !takes(name) {
                let why = if name == "restart_after_s" {
                    format!(
                        "only a killed or terminated process is restarted; action {:?} kills nothing",
                        f.action.as_str()
                    )
                } else {
                    format!("action {:?} does not take {name}", f.action.as_str())
                };
                return Err(bad(field(name), why));
            }
        }
        let mut restart_after_s = None;
        if let Some(r) = f.restart_after_s {
            let hi = positive("restart_after_s", r)?;
            if matches!(when, FaultTime::At { .. }) && start_hi + hi >= end {
                return Err(ScenarioError::new(
                    K::PastEnd,
                    field("restart_after_s"),
                    format!(
                        "the restart at {} s is not before the end of the flight (duration_s = {end})",
                        start_hi + hi
                    ),
                ));
            }
            restart_after_s = Some(r.low());
        }
        let mut for_s = None;
        if takes("for_s") {
            let Some(d) = f.for_s else {
                return Err(ScenarioError::new(
                    K::MissingField,
                    field("for_s"),
                    format!("action {:?} needs for_s (how long, s)", f.action.as_str()),
                ));
            };
            let hi = positive("for_s", d)?;
            if matches!(when, FaultTime::At { .. }) && start_hi + hi > end {
                return Err(ScenarioError::new(
                    K::PastEnd,
                    field("for_s"),
                    format!(
                        "it would end at {} s, after the flight (duration_s = {end})",
                        start_hi + hi
                    ),
                ));
            }
            for_s = Some(d.low());
        }
        let mut sigma_m = 0.0;
        if f.action == ActionKind::Noise {
            match f.sigma_m {
                None => {
                    return Err(ScenarioError::new(
                        K::MissingField,
                        field("sigma_m"),
                        "action \"noise\" needs sigma_m (m)",
                    ));
                }
                Some(s) if !(s.is_finite() && s > 0.0) => {
                    return Err(ScenarioError::new(
                        K::NonPositive,
                        field("sigma_m"),
                        format!("must be finite and > 0 m, got {s}"),
                    ));
                }
                Some(s) => sigma_m = s,
            }
        }
        let mut latency_frames = 0;
        if f.action == ActionKind::Latency {
            let Some(l) = f.latency_s else {
                return Err(ScenarioError::new(
                    K::MissingField,
                    field("latency_s"),
                    "action \"latency\" needs latency_s (s)",
                ));
            };
            let frames = l * rate;
            if !(l.is_finite() && frames >= 1.0 - 1e-6 && (frames - frames.round()).abs() < 1e-6) {
                return Err(bad(
                    field("latency_s"),
                    format!(
                        "must be a whole number of frames (at least one, {} s at {rate} Hz), got {l}",
                        1.0 / rate
                    ),
                ));
            }
            latency_frames = frames.round() as u32;
            let most = crate::mocap_faults::MAX_LATENCY_FRAMES;
            if latency_frames > most {
                return Err(ScenarioError::new(
                    K::OutOfRange,
                    field("latency_s"),
                    format!(
                        "at most {most} frames ({} s), got {l}",
                        f64::from(most) / rate
                    ),
                ));
            }
        }
        let mut per_frame = 0;
        if f.action == ActionKind::Flood {
            per_frame = f.per_frame.unwrap_or(100);
            if !(1..=10_000).contains(&per_frame) {
                return Err(ScenarioError::new(
                    K::OutOfRange,
                    field("per_frame"),
                    format!("must be 1 to 10000, got {per_frame}"),
                ));
            }
        }
        Ok(Fault {
            index: i,
            when,
            target: targets.swap_remove(0),
            action: f.action,
            restart_after_s,
            for_s,
            sigma_m,
            latency_frames,
            per_frame,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_the_ceiling_of_time_times_rate() {
        assert_eq!(frame_at(0.0, 50.0), 0);
        assert_eq!(frame_at(30.0, 50.0), 1500);
        assert_eq!(frame_at(30.001, 50.0), 1501);
        assert_eq!(frame_at(0.1 + 0.2, 50.0), 15); // 0.30000000000000004 is frame 15
        assert_eq!(frame_at(29.99, 50.0), 1500);
        assert_eq!(frames_in(2.0, 50.0), 100);
    }

    #[test]
    fn targets_parse_and_print_back() {
        for t in ["f1/brain", "f1/plant", "mocap", "recorder", "f1"] {
            assert_eq!(FaultTarget::parse(t).expect(t).to_string(), t);
        }
        assert!(FaultTarget::parse("f1/motor").is_err());
        assert!(FaultTarget::parse("/brain").is_err());
        for code in 0..5 {
            let t = FaultTarget::from_code(code, "v").expect("code");
            assert_eq!(t.code(), code);
        }
        for a in ActionKind::ALL {
            assert_eq!(ActionKind::from_code(a.code()), Some(a));
        }
    }
}
