//! Foxglove's well-known schemas from Echelon's samples: transforms, a 3-D scene, reference
//! trajectories and a log, JSON-encoded, so that Foxglove's 3D, Log and Plot panels show a
//! flight. Transport-free: a [`FoxgloveBuilder`] takes samples (truth, status, reference per
//! vehicle, faults, warnings) and, at the end of each frame ([`FoxgloveBuilder::end_frame`] with
//! the frame's [`Tick`]), gives back [`FoxgloveMessage`]s (topic, schema name, JSON Schema text,
//! log time, JSON bytes). The recording writer ([`crate::RecordingWriter`]) writes them into
//! every recording beside Echelon's own channels; a live server can send them as they are.
//!
//! # Frames (the convention)
//!
//! - `world`: the display frame, **x north, y west, z up** (right-handed, z up as Foxglove's
//!   3D panel expects).
//! - `ned`: child of `world`, Echelon's inertial frame: **x north, y east, z down**. The
//!   transform `world` -> `ned` is a rotation of π about x (quaternion x = 1, y = z = w = 0),
//!   no translation: a NED point `(n, e, d)` is at `(n, -e, -d)` in `world`.
//! - `<vehicle>` (the vehicle's name): child of `ned`, the body frame **FRD** (x forward,
//!   y right, z down), translation `Truth::position_ned_m`, rotation `Truth::attitude_wxyz`
//!   (body to NED), timestamped with the truth's `time_s`.
//!
//! # Channels (MCAP message encoding `json`, schema encoding `jsonschema`)
//!
//! | topic | schema | rate |
//! |---|---|---|
//! | [`TF_TOPIC`] `/tf` | `foxglove.FrameTransforms` | every frame with a truth |
//! | [`SCENE_TOPIC`] `/scene` | `foxglove.SceneUpdate` | every [`FoxgloveConfig::scene_period_s`] |
//! | `/<vehicle>/reference_path` ([`reference_path_topic`]) | `foxglove.PosesInFrame` | every [`FoxgloveConfig::trail_step_s`], per vehicle with references (followers; a process flight's leader too: its path reference) |
//! | [`LOG_TOPIC`] `/log` | `foxglove.Log` | per event |
//!
//! The scene holds, per vehicle: a quadrotor model (four arms, four rotors, a label) in its body
//! frame, coloured by its brain's state ([`state_color`]); a follower's reference as a
//! translucent ghost (sphere and heading arrow, in `ned`); its trail (the last
//! [`FoxgloveConfig::trail_s`] of truth positions, a line strip); formation links leader ->
//! follower (a line list, when the scenario says who leads whom); a path-flying leader's
//! reference path ahead ([`FoxgloveConfig::path_ahead_s`], from the scenario's path and the time
//! its path started, `formation_started` in its status; before it starts, the path from its
//! start). Without a scenario there are no links and no path ahead. Every `/scene` message is a
//! full snapshot: each entity is re-sent with a stable id ([`model_id`], ...) and a lifetime of
//! [`FoxgloveConfig::entity_lifetime_s`], so a seek shows the scene of the latest message; a
//! vehicle without a truth for [`FoxgloveConfig::gone_after_s`] (or removed with
//! [`FoxgloveBuilder::remove_vehicle`]) is deleted by id.
//!
//! Logs: one per brain state change (the first status counts as a change from nothing), one per
//! fault event, one per warning ([`FoxgloveBuilder::warning`]); name = the vehicle, or
//! `recorder` / `mocap`.
//!
//! Timestamps are `{sec, nsec}` of the sim time `time_s`, as the log time of every recorded
//! message ([`time_ns`]).
//!
//! ```
//! use echelon_recorder::foxglove::{FoxgloveBuilder, TF_TOPIC};
//! use echelon_messages::{Tick, Truth};
//!
//! let mut b = FoxgloveBuilder::new(None);
//! let truth = Truth { frame: 5, time_s: 0.1, position_ned_m: [1.0, 2.0, -1.5], ..Truth::default() };
//! b.truth("v1", &truth);
//! let out = b.end_frame(&Tick { frame: 5, time_s: 0.1, ..Tick::default() });
//! let tf = out.iter().find(|m| m.topic == TF_TOPIC).unwrap();
//! assert_eq!(tf.schema_name, "foxglove.FrameTransforms");
//! assert_eq!(tf.log_time_ns, 100_000_000);
//! assert!(std::str::from_utf8(&tf.json).unwrap().contains("\"child_frame_id\":\"v1\""));
//! ```

use std::collections::{BTreeMap, VecDeque};
use std::sync::LazyLock;

use echelon_core::paths::ReferencePath;
use echelon_core::scenario::Scenario;
use echelon_messages::{BrainState, FaultEvent, Reference, Status, Tick, Truth};
use serde_json::{Value, json};

/// Topic of the transforms.
pub const TF_TOPIC: &str = "/tf";
/// Topic of the scene.
pub const SCENE_TOPIC: &str = "/scene";
/// Topic of the log.
pub const LOG_TOPIC: &str = "/log";
/// The display frame (x north, y west, z up).
pub const WORLD_FRAME: &str = "world";
/// The NED frame (x north, y east, z down), child of [`WORLD_FRAME`].
pub const NED_FRAME: &str = "ned";
/// The name of warnings' and recorder faults' log entries.
pub const RECORDER_NAME: &str = "recorder";
/// Schema name of the transforms.
pub const FRAME_TRANSFORMS: &str = "foxglove.FrameTransforms";
/// Schema name of the scene.
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";
/// Schema name of the reference trajectories.
pub const POSES_IN_FRAME: &str = "foxglove.PosesInFrame";
/// Schema name of the log.
pub const LOG: &str = "foxglove.Log";
/// Arm length of the drawn quadrotor (centre to rotor axis), m. Echelon's airframe parameters
/// (`echelon_core::quadrotor::QuadrotorParams`) have no geometry: this is a drawing size for
/// the paper's small quadrotors (0.1 kg).
pub const ARM_LENGTH_M: f64 = 0.12;

/// The topic of a follower's reference trajectory: `/<vehicle>/reference_path`.
pub fn reference_path_topic(vehicle: &str) -> String {
    format!("/{vehicle}/reference_path")
}
/// Entity id of a vehicle's quadrotor model: `model/<vehicle>`.
pub fn model_id(vehicle: &str) -> String {
    format!("model/{vehicle}")
}
/// Entity id of a follower's reference ghost: `ghost/<vehicle>`.
pub fn ghost_id(vehicle: &str) -> String {
    format!("ghost/{vehicle}")
}
/// Entity id of a vehicle's trail: `trail/<vehicle>`.
pub fn trail_id(vehicle: &str) -> String {
    format!("trail/{vehicle}")
}
/// Entity id of a leader's path ahead: `path/<vehicle>`.
pub fn path_id(vehicle: &str) -> String {
    format!("path/{vehicle}")
}
/// Entity id of the formation links.
pub const LINKS_ID: &str = "links";

/// Foxglove's log levels (`foxglove.LogLevel`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum LogLevel {
    /// 2: a state change of the normal flight.
    Info = 2,
    /// 3: a fault, a hold, a rejoin, a hand-over, a recorder warning.
    Warning = 3,
    /// 4: a failed brain, a killed process.
    Error = 4,
}

/// One message for a Foxglove channel.
#[derive(Debug, Clone, PartialEq)]
pub struct FoxgloveMessage {
    /// The topic (`/tf`, `/scene`, `/log`, `/<vehicle>/reference_path`).
    pub topic: String,
    /// The schema name (`foxglove.FrameTransforms` ...).
    pub schema_name: &'static str,
    /// The JSON Schema text to register for it ([`schema_text`]).
    pub schema: &'static str,
    /// Log time: the sim time of the sample, ns.
    pub log_time_ns: u64,
    /// The message, compact JSON.
    pub json: Vec<u8>,
}

/// Rates and spans of the builder's output.
#[derive(Debug, Clone, PartialEq)]
pub struct FoxgloveConfig {
    /// Sim time between two `/scene` and `/<vehicle>/reference_path` messages, s (0.1: 10 Hz).
    pub scene_period_s: f64,
    /// Length of a vehicle's trail and of a follower's reference trajectory, s.
    pub trail_s: f64,
    /// Sim time between two points of a trail or poses of a reference trajectory, s; the
    /// reference trajectories are sent at this period too (a trail's last point is the newest
    /// position, at every scene).
    pub trail_step_s: f64,
    /// How far ahead a leader's path is drawn, s of path time.
    pub path_ahead_s: f64,
    /// Path time between two drawn points of the path ahead, s.
    pub path_step_s: f64,
    /// Lifetime of every scene entity, s (re-sent every `scene_period_s`).
    pub entity_lifetime_s: f64,
    /// A vehicle whose newest truth is older than this (sim time) is deleted from the scene, s.
    pub gone_after_s: f64,
    /// Arm length of the drawn quadrotors, m.
    pub arm_length_m: f64,
}

impl Default for FoxgloveConfig {
    /// 10 Hz scene, 10 s trails with a point every 0.5 s (reference trajectories at 2 Hz),
    /// 10 s of path ahead every 0.25 s, 0.5 s lifetimes, gone after 1 s, [`ARM_LENGTH_M`].
    fn default() -> Self {
        Self {
            scene_period_s: 0.1,
            trail_s: 10.0,
            trail_step_s: 0.5,
            path_ahead_s: 10.0,
            path_step_s: 0.25,
            entity_lifetime_s: 0.5,
            gone_after_s: 1.0,
            arm_length_m: ARM_LENGTH_M,
        }
    }
}

/// What the builder knows of one vehicle.
#[derive(Debug, Default)]
struct Vehicle {
    truth: Option<Truth>,
    status: Option<Status>,
    reference: Option<Reference>,
    /// Truths since the last end of frame (their transforms are not out yet).
    pending: Vec<Truth>,
    /// (time_s, position NED) at scene times.
    trail: VecDeque<(f64, [f64; 3])>,
    /// (time_s, ref position NED, heading) at scene times.
    ref_path: VecDeque<(f64, [f64; 3], f64)>,
    /// Sim time its path started (path leaders: the first status with formation_started).
    path_t0_s: Option<f64>,
    /// Deleted from the scene (no truth for a while, or removed).
    gone: bool,
}

/// Turns Echelon's samples into Foxglove messages (module doc). Feed every sample of a frame,
/// then call [`FoxgloveBuilder::end_frame`].
pub struct FoxgloveBuilder {
    config: FoxgloveConfig,
    /// Follower -> leader (from the scenario).
    leaders: BTreeMap<String, String>,
    /// Path leaders' paths (from the scenario).
    paths: BTreeMap<String, Box<dyn ReferencePath>>,
    /// Vehicles in first-seen order (scenario order first).
    order: Vec<String>,
    vehicles: BTreeMap<String, Vehicle>,
    /// Logs not yet handed out: (time_s, level, name, message).
    logs: Vec<(f64, LogLevel, String, String)>,
    /// Vehicles to delete from the scene at the next scene message.
    deletions: Vec<String>,
    last_scene_s: Option<f64>,
    last_trail_s: Option<f64>,
}

impl std::fmt::Debug for FoxgloveBuilder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FoxgloveBuilder")
            .field("vehicles", &self.order)
            .field("pending_logs", &self.logs.len())
            .finish()
    }
}

/// `t` (sim time, s) in ns, as the recording's log times (0 for a negative or non-finite `t`).
pub fn time_ns(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

/// `{sec, nsec}` of `t` (sim time, s).
fn stamp(t: f64) -> Value {
    let ns = time_ns(t);
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

/// `{sec, nsec}` of a duration, s.
fn duration(d: f64) -> Value {
    stamp(d)
}

/// A coordinate for the scene, rounded to 0.1 mm (smaller files; the transforms are exact).
fn mm(v: f64) -> f64 {
    if v.is_finite() {
        (v * 1e4).round() / 1e4
    } else {
        0.0
    }
}

fn vec3(p: [f64; 3]) -> Value {
    json!({ "x": mm(p[0]), "y": mm(p[1]), "z": mm(p[2]) })
}

fn identity() -> Value {
    json!({ "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 })
}

/// The NED orientation of a heading `psi` (rad, from north towards east): a rotation about z.
fn yaw(psi: f64) -> Value {
    let h = if psi.is_finite() { psi / 2.0 } else { 0.0 };
    json!({ "x": 0.0, "y": 0.0, "z": h.sin(), "w": h.cos() })
}

fn pose(p: [f64; 3], q: Value) -> Value {
    json!({ "position": vec3(p), "orientation": q })
}

fn rgba(c: [f64; 4]) -> Value {
    json!({ "r": c[0], "g": c[1], "b": c[2], "a": c[3] })
}

/// The colour (r, g, b, a in 0..=1) of a vehicle whose brain is in `state`: waiting grey,
/// ready blue, formation green, hold amber, rejoin cyan, landing violet, failed red, leading
/// (a successor after a hand-over) orange; an unknown state white.
pub fn state_color(state: Option<BrainState>) -> [f64; 4] {
    match state {
        Some(BrainState::Waiting) => [0.6, 0.6, 0.6, 1.0],
        Some(BrainState::Ready) => [0.2, 0.5, 1.0, 1.0],
        Some(BrainState::Formation) => [0.1, 0.8, 0.2, 1.0],
        Some(BrainState::Hold) => [1.0, 0.75, 0.0, 1.0],
        Some(BrainState::Rejoin) => [0.0, 0.85, 0.85, 1.0],
        Some(BrainState::Landing) => [0.6, 0.3, 0.9, 1.0],
        Some(BrainState::Failed) => [0.9, 0.1, 0.1, 1.0],
        Some(BrainState::Leading) => [1.0, 0.45, 0.0, 1.0],
        None => [1.0, 1.0, 1.0, 1.0],
    }
}

/// The level of a log entry for entering `state`.
fn state_level(state: Option<BrainState>) -> LogLevel {
    match state {
        Some(BrainState::Failed) => LogLevel::Error,
        Some(BrainState::Hold | BrainState::Rejoin | BrainState::Leading) => LogLevel::Warning,
        None => LogLevel::Warning,
        _ => LogLevel::Info,
    }
}

fn state_name(state: u8) -> String {
    BrainState::try_from(state).map_or_else(|e| e.to_string(), |s| s.as_str().to_string())
}

/// A scene entity with every primitive list (the schema requires them all).
fn entity(t: f64, frame_id: &str, id: &str, lifetime_s: f64, frame_locked: bool) -> Value {
    json!({
        "timestamp": stamp(t),
        "frame_id": frame_id,
        "id": id,
        "lifetime": duration(lifetime_s),
        "frame_locked": frame_locked,
        "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
        "lines": [], "triangles": [], "texts": [], "models": [],
    })
}

/// A line primitive (0 strip, 2 list) through `points` (NED, m).
fn line(kind: u8, points: &[[f64; 3]], thickness: f64, color: [f64; 4]) -> Value {
    json!({
        "type": kind,
        "pose": pose([0.0; 3], identity()),
        "thickness": thickness,
        "scale_invariant": true,
        "points": points.iter().map(|p| vec3(*p)).collect::<Vec<_>>(),
        "color": rgba(color),
        "colors": [],
        "indices": [],
    })
}

impl FoxgloveBuilder {
    /// A builder for a swarm flying `scenario` (links and paths from it; `None`: none), with
    /// the default [`FoxgloveConfig`].
    pub fn new(scenario: Option<&Scenario>) -> Self {
        Self::with_config(scenario, FoxgloveConfig::default())
    }

    /// A builder with `config`.
    pub fn with_config(scenario: Option<&Scenario>, config: FoxgloveConfig) -> Self {
        let mut b = Self {
            config,
            leaders: BTreeMap::new(),
            paths: BTreeMap::new(),
            order: Vec::new(),
            vehicles: BTreeMap::new(),
            logs: Vec::new(),
            deletions: Vec::new(),
            last_scene_s: None,
            last_trail_s: None,
        };
        if let Some(s) = scenario {
            for (f, l) in s.leaders() {
                b.leaders.insert(f.to_string(), l.to_string());
            }
            for v in &s.vehicles {
                b.order.push(v.name.clone());
                // A path that does not build was refused by the scenario's validation already.
                if let Some(path) = v.path.as_ref().and_then(|p| p.build().ok()) {
                    b.paths.insert(v.name.clone(), path);
                }
            }
        }
        b
    }

    /// The configuration.
    pub fn config(&self) -> &FoxgloveConfig {
        &self.config
    }

    fn vehicle(&mut self, name: &str) -> &mut Vehicle {
        if !self.order.iter().any(|n| n == name) {
            self.order.push(name.to_string());
        }
        self.vehicles.entry(name.to_string()).or_default()
    }

    /// `vehicle`'s true state (its transform, model, trail).
    pub fn truth(&mut self, vehicle: &str, truth: &Truth) {
        let v = self.vehicle(vehicle);
        v.truth = Some(*truth);
        v.pending.push(*truth);
        v.gone = false;
    }

    /// `vehicle`'s brain status: its state colours the model; a state change is logged.
    pub fn status(&mut self, vehicle: &str, status: &Status) {
        let v = self.vehicle(vehicle);
        let before = v.status.map(|s| s.state);
        // Its path: from the first status that says it started, until it says it did not.
        if status.formation_has_started() {
            v.path_t0_s.get_or_insert(status.time_s);
        } else {
            v.path_t0_s = None;
        }
        v.status = Some(*status);
        if before != Some(status.state) {
            let state = status.brain_state().ok();
            let message = match before {
                Some(b) => format!(
                    "{} -> {}{}",
                    state_name(b),
                    state_name(status.state),
                    state_note(state)
                ),
                None => format!("state {}{}", state_name(status.state), state_note(state)),
            };
            self.logs.push((
                status.time_s,
                state_level(state),
                vehicle.to_string(),
                message,
            ));
        }
    }

    /// A follower's reference (ghost, reference trajectory).
    pub fn reference(&mut self, vehicle: &str, reference: &Reference) {
        self.vehicle(vehicle).reference = Some(*reference);
    }

    /// A fault event: logged (a kill or a failed-target as error, other applied or requested
    /// faults as warnings, ends and restarts as info).
    pub fn fault(&mut self, fault: &FaultEvent) {
        let (name, message, level) = match fault.occurrence() {
            Some(o) => {
                let name = match &o.target {
                    echelon_core::faults::FaultTarget::Mocap => "mocap".to_string(),
                    echelon_core::faults::FaultTarget::Recorder => RECORDER_NAME.to_string(),
                    t => t.vehicle().unwrap_or(RECORDER_NAME).to_string(),
                };
                let which = o
                    .index
                    .map_or("live fault".to_string(), |i| format!("fault {i}"));
                let level = match o.phase {
                    echelon_core::faults::Phase::Applied
                        if o.action == echelon_core::faults::ActionKind::Kill =>
                    {
                        LogLevel::Error
                    }
                    echelon_core::faults::Phase::Applied
                    | echelon_core::faults::Phase::Requested => LogLevel::Warning,
                    _ => LogLevel::Info,
                };
                let mut text = format!("{which}: {} {} {}", o.target, o.action, o.phase.as_str());
                if o.value != 0.0 {
                    text += &format!(" (value {})", o.value);
                }
                if o.span_frames > 0 {
                    text += &format!(", for {} frames", o.span_frames);
                }
                (name, text, level)
            }
            None => (
                RECORDER_NAME.to_string(),
                format!(
                    "undecodable fault event (action {}, target {}, phase {})",
                    fault.action, fault.target, fault.phase
                ),
                LogLevel::Warning,
            ),
        };
        self.logs.push((fault.time_s, level, name, message));
    }

    /// A warning of the recorder (or of a live server) at sim time `time_s` (the newest frame's;
    /// `None` before the first: time 0), logged with name [`RECORDER_NAME`].
    pub fn warning(&mut self, time_s: Option<f64>, message: &str) {
        self.logs.push((
            time_s.unwrap_or(0.0),
            LogLevel::Warning,
            RECORDER_NAME.to_string(),
            message.to_string(),
        ));
    }

    /// Deletes `vehicle` from the scene (at the next scene message) and forgets it.
    pub fn remove_vehicle(&mut self, vehicle: &str) {
        if self.vehicles.remove(vehicle).is_some() {
            self.deletions.push(vehicle.to_string());
        }
        self.order.retain(|n| n != vehicle);
    }

    /// Hands out the logs not yet handed out (also done by [`FoxgloveBuilder::end_frame`]).
    pub fn take_logs(&mut self) -> Vec<FoxgloveMessage> {
        self.logs
            .drain(..)
            .map(|(t, level, name, message)| FoxgloveMessage {
                topic: LOG_TOPIC.to_string(),
                schema_name: LOG,
                schema: schema_text(LOG).unwrap_or_default(),
                log_time_ns: time_ns(t),
                json: to_bytes(&json!({
                    "timestamp": stamp(t),
                    "level": level as u8,
                    "message": message,
                    "name": name,
                    "file": "",
                    "line": 0,
                })),
            })
            .collect()
    }

    /// Ends the frame of `tick`: the transforms of the truths fed since the last call (one
    /// `/tf` message per frame), the pending logs,
    /// and, when [`FoxgloveConfig::scene_period_s`] has passed since the last one, the scene
    /// and the reference trajectories.
    pub fn end_frame(&mut self, tick: &Tick) -> Vec<FoxgloveMessage> {
        let t = tick.time_s;
        let mut out = Vec::new();
        // Vehicles gone silent.
        let gone_after = self.config.gone_after_s;
        for (name, v) in &mut self.vehicles {
            if !v.gone && v.truth.is_some_and(|tr| tr.time_s < t - gone_after) {
                v.gone = true;
                self.deletions.push(name.clone());
            }
        }
        out.extend(self.transforms());
        out.extend(self.take_logs());
        let due = self
            .last_scene_s
            .is_none_or(|last| t >= last + self.config.scene_period_s - 1e-9 || t < last);
        if due && (!self.vehicles.is_empty() || !self.deletions.is_empty()) {
            self.last_scene_s = Some(t);
            let step = self
                .last_trail_s
                .is_none_or(|last| t >= last + self.config.trail_step_s - 1e-9 || t < last);
            if step {
                self.last_trail_s = Some(t);
                self.sample_trails(t);
            }
            out.push(FoxgloveMessage {
                topic: SCENE_TOPIC.to_string(),
                schema_name: SCENE_UPDATE,
                schema: schema_text(SCENE_UPDATE).unwrap_or_default(),
                log_time_ns: time_ns(t),
                json: to_bytes(&self.scene(t)),
            });
            if step {
                out.extend(self.reference_paths(t));
            }
        }
        out
    }

    /// One `/tf` message per frame of the truths since the last end of frame (a recorder pass
    /// may hold several frames; a real-time plant several truths per frame: the last one of
    /// each vehicle counts), at that frame's truth time: `world` -> `ned` and `ned` -> each
    /// vehicle of the frame.
    fn transforms(&mut self) -> Vec<FoxgloveMessage> {
        let mut frames: BTreeMap<u64, BTreeMap<usize, Truth>> = BTreeMap::new();
        for (i, name) in self.order.iter().enumerate() {
            let Some(v) = self.vehicles.get_mut(name) else {
                continue;
            };
            for tr in v.pending.drain(..) {
                frames.entry(tr.frame).or_default().insert(i, tr);
            }
        }
        frames
            .values()
            .filter_map(|truths| {
                let t = truths.values().map(|tr| tr.time_s).fold(f64::NAN, f64::max);
                let mut transforms = vec![json!({
                    "timestamp": stamp(t),
                    "parent_frame_id": WORLD_FRAME,
                    "child_frame_id": NED_FRAME,
                    "translation": { "x": 0.0, "y": 0.0, "z": 0.0 },
                    "rotation": { "x": 1.0, "y": 0.0, "z": 0.0, "w": 0.0 },
                })];
                for (i, tr) in truths {
                    let p = tr.position_ned_m;
                    let q = tr.attitude_wxyz;
                    if !p.iter().chain(q.iter()).all(|x| x.is_finite()) {
                        continue;
                    }
                    transforms.push(json!({
                        "timestamp": stamp(tr.time_s),
                        "parent_frame_id": NED_FRAME,
                        "child_frame_id": self.order[*i],
                        "translation": { "x": p[0], "y": p[1], "z": p[2] },
                        "rotation": { "x": q[1], "y": q[2], "z": q[3], "w": q[0] },
                    }));
                }
                (transforms.len() > 1).then(|| FoxgloveMessage {
                    topic: TF_TOPIC.to_string(),
                    schema_name: FRAME_TRANSFORMS,
                    schema: schema_text(FRAME_TRANSFORMS).unwrap_or_default(),
                    log_time_ns: time_ns(t),
                    json: to_bytes(&json!({ "transforms": transforms })),
                })
            })
            .collect()
    }

    /// Adds the current positions to the trails and reference trajectories, dropping what is
    /// older than the trail length.
    fn sample_trails(&mut self, t: f64) {
        let keep_from = t - self.config.trail_s - 1e-9;
        for v in self.vehicles.values_mut() {
            if let Some(tr) = v.truth
                && !v.gone
                && tr.position_ned_m.iter().all(|x| x.is_finite())
            {
                v.trail.push_back((t, tr.position_ned_m));
            }
            if let Some(r) = v.reference
                && (r.generator_is_on() || r.position_ned_m != [0.0; 3])
                && r.ref_position_ned_m.iter().all(|x| x.is_finite())
            {
                v.ref_path
                    .push_back((t, r.ref_position_ned_m, r.heading_rad));
            }
            while v
                .trail
                .front()
                .is_some_and(|(s, _)| *s < keep_from || *s > t)
            {
                v.trail.pop_front();
            }
            while v
                .ref_path
                .front()
                .is_some_and(|(s, _, _)| *s < keep_from || *s > t)
            {
                v.ref_path.pop_front();
            }
        }
    }

    /// The number of points kept in `vehicle`'s trail (at most trail_s / trail_step_s + 1; the
    /// scene draws one more, the newest position).
    pub fn trail_len(&self, vehicle: &str) -> usize {
        self.vehicles.get(vehicle).map_or(0, |v| v.trail.len())
    }

    fn scene(&mut self, t: f64) -> Value {
        let life = self.config.entity_lifetime_s;
        let mut deletions = Vec::new();
        for name in self.deletions.drain(..) {
            for id in [
                model_id(&name),
                ghost_id(&name),
                trail_id(&name),
                path_id(&name),
            ] {
                deletions.push(json!({ "timestamp": stamp(t), "type": 0, "id": id }));
            }
        }
        let mut entities = Vec::new();
        for name in &self.order {
            let Some(v) = self.vehicles.get(name) else {
                continue;
            };
            if v.gone {
                continue;
            }
            if v.truth.is_some() {
                entities.push(self.model(t, name, v));
                let mut pts: Vec<[f64; 3]> = v.trail.iter().map(|(_, p)| *p).collect();
                if let Some(tr) = v.truth
                    && tr.position_ned_m.iter().all(|x| x.is_finite())
                    && v.trail.back().is_none_or(|(s, _)| *s < t)
                {
                    pts.push(tr.position_ned_m);
                }
                if pts.len() >= 2 {
                    let mut e = entity(t, NED_FRAME, &trail_id(name), life, false);
                    let mut c = state_color(v.status.and_then(|s| s.brain_state().ok()));
                    c[3] = 0.8;
                    e["lines"] = json!([line(0, &pts, 2.0, c)]);
                    entities.push(e);
                }
            }
            if let Some(r) = v.reference
                && v.status.is_some_and(|s| s.is_follower())
                && (r.generator_is_on() || r.position_ned_m != [0.0; 3])
            {
                let mut e = entity(t, NED_FRAME, &ghost_id(name), life, false);
                let c = [0.8, 0.8, 1.0, 0.35];
                let d = 2.0 * self.config.arm_length_m;
                e["spheres"] = json!([{
                    "pose": pose(r.ref_position_ned_m, identity()),
                    "size": { "x": d, "y": d, "z": d * 0.4 },
                    "color": rgba(c),
                }]);
                e["arrows"] = json!([{
                    "pose": pose(r.ref_position_ned_m, yaw(r.heading_rad)),
                    "shaft_length": 1.5 * d,
                    "shaft_diameter": 0.01,
                    "head_length": 0.05,
                    "head_diameter": 0.03,
                    "color": rgba(c),
                }]);
                entities.push(e);
            }
            if let Some(path) = self.paths.get(name) {
                let tau0 = v.path_t0_s.map_or(0.0, |t0| (t - t0).max(0.0));
                let n =
                    (self.config.path_ahead_s / self.config.path_step_s.max(1e-3)).ceil() as usize;
                let pts: Vec<[f64; 3]> = (0..=n)
                    .map(|i| {
                        let s = path.sample(tau0 + i as f64 * self.config.path_step_s);
                        [s.position.x, s.position.y, s.position.z]
                    })
                    .filter(|p| p.iter().all(|x| x.is_finite()))
                    .collect();
                if pts.len() >= 2 {
                    let mut e = entity(t, NED_FRAME, &path_id(name), life, false);
                    e["lines"] = json!([line(0, &pts, 3.0, [1.0, 1.0, 0.3, 0.7])]);
                    entities.push(e);
                }
            }
        }
        // Formation links, leader -> follower, between vehicles with a live truth.
        let pos = |n: &str| {
            self.vehicles
                .get(n)
                .filter(|v| !v.gone)
                .and_then(|v| v.truth)
                .map(|tr| tr.position_ned_m)
        };
        let mut pts = Vec::new();
        for (f, l) in &self.leaders {
            if let (Some(pl), Some(pf)) = (pos(l), pos(f)) {
                pts.push(pl);
                pts.push(pf);
            }
        }
        if !pts.is_empty() {
            let mut e = entity(t, NED_FRAME, LINKS_ID, life, false);
            e["lines"] = json!([line(2, &pts, 1.5, [1.0, 1.0, 1.0, 0.6])]);
            entities.push(e);
        }
        json!({ "deletions": deletions, "entities": entities })
    }

    /// A quadrotor in its body frame (FRD): two crossed arms (X configuration), four rotors
    /// above them (-z), a label with the name and state.
    fn model(&self, t: f64, name: &str, v: &Vehicle) -> Value {
        let l = self.config.arm_length_m;
        let state = v.status.and_then(|s| s.brain_state().ok());
        let c = state_color(state);
        let mut e = entity(
            t,
            name,
            &model_id(name),
            self.config.entity_lifetime_s,
            true,
        );
        let q45 = |sign: f64| {
            let h = sign * std::f64::consts::FRAC_PI_8;
            json!({ "x": 0.0, "y": 0.0, "z": h.sin(), "w": h.cos() })
        };
        e["cubes"] = json!([
            { "pose": pose([0.0; 3], q45(1.0)), "size": { "x": 2.0 * l, "y": 0.02, "z": 0.015 }, "color": rgba(c) },
            { "pose": pose([0.0; 3], q45(-1.0)), "size": { "x": 2.0 * l, "y": 0.02, "z": 0.015 }, "color": rgba(c) },
            { "pose": pose([0.02, 0.0, 0.0], identity()), "size": { "x": 0.06, "y": 0.04, "z": 0.03 }, "color": rgba([0.2, 0.2, 0.2, 1.0]) },
        ]);
        let a = l * std::f64::consts::FRAC_1_SQRT_2;
        let rotors: Vec<Value> = [[a, a], [a, -a], [-a, -a], [-a, a]]
            .iter()
            .enumerate()
            .map(|(i, xy)| {
                // The front rotors lighter: which way it faces.
                let rc = if i < 2 {
                    [0.95, 0.95, 0.95, 0.8]
                } else {
                    [0.3, 0.3, 0.3, 0.8]
                };
                json!({
                    "pose": pose([xy[0], xy[1], -0.02], identity()),
                    "size": { "x": 0.8 * l, "y": 0.8 * l, "z": 0.005 },
                    "bottom_scale": 1.0,
                    "top_scale": 1.0,
                    "color": rgba(rc),
                })
            })
            .collect();
        e["cylinders"] = json!(rotors);
        let label = match v.status {
            Some(s) => format!("{name} ({})", state_name(s.state)),
            None => name.to_string(),
        };
        e["texts"] = json!([{
            "pose": pose([0.0, 0.0, -0.15], identity()),
            "billboard": true,
            "font_size": 14.0,
            "scale_invariant": true,
            "color": rgba([1.0, 1.0, 1.0, 1.0]),
            "text": label,
        }]);
        e["metadata"] = json!([
            { "key": "vehicle", "value": name },
            { "key": "state", "value": v.status.map_or("unknown".to_string(), |s| state_name(s.state)) },
        ]);
        e
    }

    fn reference_paths(&self, t: f64) -> Vec<FoxgloveMessage> {
        self.order
            .iter()
            .filter_map(|name| {
                let v = self.vehicles.get(name)?;
                if v.ref_path.is_empty() || v.gone {
                    return None;
                }
                let poses: Vec<Value> = v
                    .ref_path
                    .iter()
                    .map(|(_, p, psi)| pose(*p, yaw(*psi)))
                    .collect();
                Some(FoxgloveMessage {
                    topic: reference_path_topic(name),
                    schema_name: POSES_IN_FRAME,
                    schema: schema_text(POSES_IN_FRAME).unwrap_or_default(),
                    log_time_ns: time_ns(t),
                    json: to_bytes(&json!({
                        "timestamp": stamp(t),
                        "frame_id": NED_FRAME,
                        "poses": poses,
                    })),
                })
            })
            .collect()
    }
}

/// Why a state is worth a note in the log.
fn state_note(state: Option<BrainState>) -> &'static str {
    match state {
        Some(BrainState::Formation) => " (in formation)",
        Some(BrainState::Hold) => " (leader lost: holding)",
        Some(BrainState::Rejoin) => " (leader back: rejoining)",
        Some(BrainState::Leading) => " (hand-over: leading)",
        Some(BrainState::Failed) => " (failed)",
        _ => "",
    }
}

fn to_bytes(v: &Value) -> Vec<u8> {
    serde_json::to_vec(v).unwrap_or_default()
}

// --- our JSON Schemas (written here, with Foxglove's names; the fields we emit) ---------------

fn time_schema(description: &str) -> Value {
    json!({
        "type": "object",
        "title": "time",
        "description": description,
        "properties": {
            "sec": { "type": "integer", "minimum": 0, "description": "whole seconds of sim time [s]" },
            "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999, "description": "nanoseconds [ns]" },
        },
        "required": ["sec", "nsec"],
    })
}

fn vector3_schema(description: &str) -> Value {
    json!({
        "type": "object",
        "title": "foxglove.Vector3",
        "description": description,
        "properties": {
            "x": { "type": "number" }, "y": { "type": "number" }, "z": { "type": "number" },
        },
        "required": ["x", "y", "z"],
    })
}

fn quaternion_schema(description: &str) -> Value {
    json!({
        "type": "object",
        "title": "foxglove.Quaternion",
        "description": description,
        "properties": {
            "x": { "type": "number" }, "y": { "type": "number" },
            "z": { "type": "number" }, "w": { "type": "number" },
        },
        "required": ["x", "y", "z", "w"],
    })
}

fn pose_schema() -> Value {
    json!({
        "type": "object",
        "title": "foxglove.Pose",
        "properties": {
            "position": vector3_schema("position in the frame [m]"),
            "orientation": quaternion_schema("orientation in the frame"),
        },
        "required": ["position", "orientation"],
    })
}

fn color_schema() -> Value {
    json!({
        "type": "object",
        "title": "foxglove.Color",
        "properties": {
            "r": { "type": "number", "minimum": 0, "maximum": 1 },
            "g": { "type": "number", "minimum": 0, "maximum": 1 },
            "b": { "type": "number", "minimum": 0, "maximum": 1 },
            "a": { "type": "number", "minimum": 0, "maximum": 1 },
        },
        "required": ["r", "g", "b", "a"],
    })
}

fn object(title: &str, description: &str, props: Value) -> Value {
    let required: Vec<String> = props
        .as_object()
        .map(|m| m.keys().cloned().collect())
        .unwrap_or_default();
    json!({
        "type": "object",
        "title": title,
        "description": description,
        "properties": props,
        "required": required,
    })
}

fn array(items: Value) -> Value {
    json!({ "type": "array", "items": items })
}

const FRAMES_NOTE: &str = "Frames: world (display, x north, y west, z up); ned (child of world, x north, y east, z down: a rotation of pi about x); <vehicle> (child of ned, body FRD: x forward, y right, z down).";

fn frame_transforms_schema() -> Value {
    let transform = object(
        "foxglove.FrameTransform",
        "The pose of a child frame in its parent frame",
        json!({
            "timestamp": time_schema("sim time of the transform (the truth's time_s)"),
            "parent_frame_id": { "type": "string", "description": "world, or ned for a vehicle" },
            "child_frame_id": { "type": "string", "description": "ned, or the vehicle's name (its body frame)" },
            "translation": vector3_schema("origin of the child in the parent [m]"),
            "rotation": quaternion_schema("orientation of the child in the parent (body to NED for a vehicle)"),
        }),
    );
    let mut s = object(
        FRAME_TRANSFORMS,
        &format!("Transforms of Echelon's frames. {FRAMES_NOTE}"),
        json!({ "transforms": array(transform) }),
    );
    s["$schema"] = json!("http://json-schema.org/draft-07/schema#");
    s
}

fn scene_update_schema() -> Value {
    let primitive = |title: &str, props: Value| object(title, "", props);
    let kv = object(
        "foxglove.KeyValuePair",
        "",
        json!({ "key": { "type": "string" }, "value": { "type": "string" } }),
    );
    let entity = object(
        "foxglove.SceneEntity",
        "A vehicle's model, ghost, trail or path, or the formation links",
        json!({
            "timestamp": time_schema("sim time of the entity"),
            "frame_id": { "type": "string", "description": "ned, or the vehicle's body frame" },
            "id": { "type": "string", "description": "stable id: model/<v>, ghost/<v>, trail/<v>, path/<v>, links" },
            "lifetime": time_schema("lifetime (re-sent at the scene rate) [s]"),
            "frame_locked": { "type": "boolean" },
            "metadata": array(kv),
            "arrows": array(primitive("foxglove.ArrowPrimitive", json!({
                "pose": pose_schema(),
                "shaft_length": { "type": "number", "description": "[m]" },
                "shaft_diameter": { "type": "number", "description": "[m]" },
                "head_length": { "type": "number", "description": "[m]" },
                "head_diameter": { "type": "number", "description": "[m]" },
                "color": color_schema(),
            }))),
            "cubes": array(primitive("foxglove.CubePrimitive", json!({
                "pose": pose_schema(), "size": vector3_schema("[m]"), "color": color_schema(),
            }))),
            "spheres": array(primitive("foxglove.SpherePrimitive", json!({
                "pose": pose_schema(), "size": vector3_schema("[m]"), "color": color_schema(),
            }))),
            "cylinders": array(primitive("foxglove.CylinderPrimitive", json!({
                "pose": pose_schema(), "size": vector3_schema("[m]"),
                "bottom_scale": { "type": "number" }, "top_scale": { "type": "number" },
                "color": color_schema(),
            }))),
            "lines": array(primitive("foxglove.LinePrimitive", json!({
                "type": { "type": "integer", "enum": [0, 1, 2], "description": "0 line strip, 1 line loop, 2 line list" },
                "pose": pose_schema(),
                "thickness": { "type": "number", "description": "[px] (scale_invariant)" },
                "scale_invariant": { "type": "boolean" },
                "points": array(vector3_schema("[m]")),
                "color": color_schema(),
                "colors": array(color_schema()),
                "indices": array(json!({ "type": "integer", "minimum": 0 })),
            }))),
            "triangles": array(json!({ "type": "object" })),
            "texts": array(primitive("foxglove.TextPrimitive", json!({
                "pose": pose_schema(),
                "billboard": { "type": "boolean" },
                "font_size": { "type": "number", "description": "[px] (scale_invariant)" },
                "scale_invariant": { "type": "boolean" },
                "color": color_schema(),
                "text": { "type": "string" },
            }))),
            "models": array(json!({ "type": "object" })),
        }),
    );
    let deletion = object(
        "foxglove.SceneEntityDeletion",
        "An entity deleted (its vehicle is gone)",
        json!({
            "timestamp": time_schema("sim time of the deletion"),
            "type": { "type": "integer", "enum": [0, 1], "description": "0 matching id, 1 all" },
            "id": { "type": "string" },
        }),
    );
    let mut s = object(
        SCENE_UPDATE,
        &format!("Echelon's 3-D scene, a full snapshot per message. {FRAMES_NOTE}"),
        json!({ "deletions": array(deletion), "entities": array(entity) }),
    );
    s["$schema"] = json!("http://json-schema.org/draft-07/schema#");
    s
}

fn poses_in_frame_schema() -> Value {
    let mut s = object(
        POSES_IN_FRAME,
        &format!(
            "A follower's recent reference trajectory (ref_position_ned_m, heading_rad as a rotation about NED z), in frame ned. {FRAMES_NOTE}"
        ),
        json!({
            "timestamp": time_schema("sim time"),
            "frame_id": { "type": "string", "description": "ned" },
            "poses": array(pose_schema()),
        }),
    );
    s["$schema"] = json!("http://json-schema.org/draft-07/schema#");
    s
}

fn log_schema() -> Value {
    let mut s = object(
        LOG,
        "A brain state change, a fault, or a recorder warning",
        json!({
            "timestamp": time_schema("sim time of the event"),
            "level": { "type": "integer", "enum": [0, 1, 2, 3, 4, 5], "description": "2 info, 3 warning, 4 error" },
            "message": { "type": "string" },
            "name": { "type": "string", "description": "the vehicle, or recorder / mocap" },
            "file": { "type": "string" },
            "line": { "type": "integer", "minimum": 0 },
        }),
    );
    s["$schema"] = json!("http://json-schema.org/draft-07/schema#");
    s
}

static SCHEMAS: LazyLock<[(&'static str, String); 4]> = LazyLock::new(|| {
    [
        (FRAME_TRANSFORMS, frame_transforms_schema()),
        (SCENE_UPDATE, scene_update_schema()),
        (POSES_IN_FRAME, poses_in_frame_schema()),
        (LOG, log_schema()),
    ]
    .map(|(n, s)| (n, serde_json::to_string(&s).unwrap_or_default()))
});

/// The JSON Schema text (draft-07) we register for a `foxglove.*` schema name; `None` for
/// another name.
pub fn schema_text(name: &str) -> Option<&'static str> {
    SCHEMAS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, s)| s.as_str())
}

/// True for the schema names of this module (`foxglove.*`): readers of Echelon's own channels
/// skip them.
pub fn is_foxglove_schema(name: &str) -> bool {
    name.starts_with("foxglove.")
}

#[cfg(test)]
mod tests {
    use super::*;
    use echelon_messages::Role;
    use nalgebra::{UnitQuaternion, Vector3};

    fn parse(m: &FoxgloveMessage) -> Value {
        serde_json::from_slice(&m.json).expect("JSON")
    }

    fn tick(k: u64) -> Tick {
        Tick {
            frame: k,
            time_s: k as f64 * 0.02,
            ..Tick::default()
        }
    }

    #[test]
    fn transforms_equal_the_truth_through_the_ned_to_world_rotation() {
        let mut b = FoxgloveBuilder::new(None);
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
        let mut truth = Truth {
            frame: 3,
            time_s: 0.06,
            ..Truth::default()
        };
        truth.position_ned_m = [1.25, -2.5, -1.6];
        truth.set_attitude(&q);
        b.truth("f1", &truth);
        let out = b.end_frame(&tick(3));
        let tf = out.iter().find(|m| m.topic == TF_TOPIC).expect("tf");
        let v = parse(tf);
        let ts = v["transforms"].as_array().expect("array");
        assert_eq!(ts.len(), 2);
        assert_eq!(ts[0]["parent_frame_id"], WORLD_FRAME);
        assert_eq!(ts[0]["child_frame_id"], NED_FRAME);
        let r = &ts[0]["rotation"];
        let world_ned = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            r["w"].as_f64().unwrap(),
            r["x"].as_f64().unwrap(),
            r["y"].as_f64().unwrap(),
            r["z"].as_f64().unwrap(),
        ));
        assert_eq!(ts[1]["parent_frame_id"], NED_FRAME);
        assert_eq!(ts[1]["child_frame_id"], "f1");
        assert_eq!(ts[1]["timestamp"], json!({ "sec": 0, "nsec": 60_000_000 }));
        let t = &ts[1]["translation"];
        let p = Vector3::new(
            t["x"].as_f64().unwrap(),
            t["y"].as_f64().unwrap(),
            t["z"].as_f64().unwrap(),
        );
        assert_eq!(p, truth.position());
        let r = &ts[1]["rotation"];
        let got = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            r["w"].as_f64().unwrap(),
            r["x"].as_f64().unwrap(),
            r["y"].as_f64().unwrap(),
            r["z"].as_f64().unwrap(),
        ));
        assert!(got.angle_to(&q) < 1e-12);
        // In world: NED (n, e, d) is at (n, -e, -d); the body x axis turned the same way.
        let in_world = world_ned * p;
        assert!((in_world - Vector3::new(1.25, 2.5, 1.6)).norm() < 1e-12);
        let fwd = world_ned * (got * Vector3::x());
        let want = q * Vector3::x();
        assert!((fwd - Vector3::new(want.x, -want.y, -want.z)).norm() < 1e-12);
        assert_eq!(tf.log_time_ns, 60_000_000);
    }

    #[test]
    fn a_state_change_gives_one_log_and_a_fault_gives_a_log() {
        let mut b = FoxgloveBuilder::new(None);
        let logs = |out: &[FoxgloveMessage]| {
            out.iter()
                .filter(|m| m.topic == LOG_TOPIC)
                .map(parse)
                .collect::<Vec<_>>()
        };
        let mut s = Status {
            role: Role::Follower as u8,
            state: BrainState::Formation as u8,
            ..Status::default()
        };
        b.status("f1", &s);
        assert_eq!(logs(&b.end_frame(&tick(0))).len(), 1, "the first state");
        for k in 1..5 {
            s.frame = k;
            s.time_s = k as f64 * 0.02;
            b.status("f1", &s);
            assert!(logs(&b.end_frame(&tick(k))).is_empty(), "no change, no log");
        }
        s.state = BrainState::Hold as u8;
        s.time_s = 0.1;
        b.status("f1", &s);
        b.status("f1", &s);
        let got = logs(&b.end_frame(&tick(5)));
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0]["level"], LogLevel::Warning as u8);
        assert_eq!(got[0]["name"], "f1");
        assert_eq!(
            got[0]["timestamp"],
            json!({ "sec": 0, "nsec": 100_000_000 })
        );
        assert!(
            got[0]["message"]
                .as_str()
                .unwrap()
                .contains("formation -> hold")
        );
        s.state = BrainState::Failed as u8;
        b.status("f1", &s);
        assert_eq!(
            logs(&b.end_frame(&tick(6)))[0]["level"],
            LogLevel::Error as u8
        );

        let fault = FaultEvent::of(&echelon_core::faults::FaultOccurrence {
            frame: 7,
            time_s: 0.14,
            index: Some(1),
            action: echelon_core::faults::ActionKind::Untracked,
            target: echelon_core::faults::FaultTarget::Vehicle("leader".into()),
            phase: echelon_core::faults::Phase::Applied,
            span_frames: 25,
            value: 0.0,
        });
        b.fault(&fault);
        let got = logs(&b.end_frame(&tick(7)));
        assert_eq!(got.len(), 1);
        assert_eq!(got[0]["name"], "leader");
        assert_eq!(got[0]["level"], LogLevel::Warning as u8);
        b.warning(Some(0.16), "cannot subscribe");
        let got = logs(&b.end_frame(&tick(8)));
        assert_eq!(got.len(), 1);
        assert_eq!(got[0]["name"], RECORDER_NAME);
    }

    #[test]
    fn entity_ids_are_stable_trails_bounded_and_gone_vehicles_deleted() {
        let mut b = FoxgloveBuilder::new(None);
        let cfg = b.config().clone();
        let bound = (cfg.trail_s / cfg.trail_step_s).round() as usize + 1;
        let mut ids_seen: Option<Vec<String>> = None;
        let mut scenes = 0;
        for k in 0..2000u64 {
            let t = k as f64 * 0.02;
            for (i, name) in ["leader", "f1"].iter().enumerate() {
                let truth = Truth {
                    frame: k,
                    time_s: t,
                    position_ned_m: [t.sin(), t.cos(), -1.0 - i as f64],
                    ..Truth::default()
                };
                b.truth(name, &truth);
            }
            for m in b.end_frame(&tick(k)) {
                if m.topic != SCENE_TOPIC {
                    continue;
                }
                scenes += 1;
                let v = parse(&m);
                let ids: Vec<String> = v["entities"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|e| e["id"].as_str().unwrap().to_string())
                    .collect();
                if k > 10 {
                    match &ids_seen {
                        Some(prev) => assert_eq!(&ids, prev, "frame {k}"),
                        None => ids_seen = Some(ids),
                    }
                }
            }
            assert!(
                b.trail_len("f1") <= bound,
                "{} > {bound}",
                b.trail_len("f1")
            );
        }
        assert_eq!(b.trail_len("f1"), bound);
        assert!((390..=410).contains(&scenes), "{scenes} scenes in 40 s");
        let ids = ids_seen.unwrap();
        assert!(ids.contains(&model_id("f1")) && ids.contains(&trail_id("leader")));
        // f1 falls silent: deleted by id once, then no longer drawn.
        let mut deleted = Vec::new();
        for k in 2000..2200u64 {
            let truth = Truth {
                frame: k,
                time_s: k as f64 * 0.02,
                ..Truth::default()
            };
            b.truth("leader", &truth);
            for m in b.end_frame(&tick(k)) {
                if m.topic == SCENE_TOPIC {
                    let v = parse(&m);
                    for d in v["deletions"].as_array().unwrap() {
                        deleted.push(d["id"].as_str().unwrap().to_string());
                    }
                    if k > 2100 {
                        let ids: Vec<&str> = v["entities"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|e| e["id"].as_str().unwrap())
                            .collect();
                        assert!(!ids.contains(&"model/f1"), "{ids:?}");
                        assert!(ids.contains(&"model/leader"), "{ids:?}");
                    }
                }
            }
        }
        assert_eq!(
            deleted,
            ["model/f1", "ghost/f1", "trail/f1", "path/f1"].map(String::from)
        );
    }

    #[test]
    fn every_schema_is_json_with_the_official_name() {
        for name in [FRAME_TRANSFORMS, SCENE_UPDATE, POSES_IN_FRAME, LOG] {
            let text = schema_text(name).expect(name);
            let v: Value = serde_json::from_str(text).expect("JSON");
            assert_eq!(v["title"], name);
            assert!(is_foxglove_schema(name));
        }
        assert!(schema_text("echelon::Truth.v1").is_none());
    }
}
