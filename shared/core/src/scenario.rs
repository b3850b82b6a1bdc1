//! Scenarios: a whole formation flight in one TOML file, with every field defaulted from the
//! paper, validated before anything starts.
//!
//! ```toml
//! name = "section-4"
//! seed = 1
//! duration_s = 90.0
//!
//! [mocap]                      # the emulated VICON (crate::mocap::MocapConfig)
//! rate_hz = 50.0
//! model = { kind = "pose", position_sigma_m = 0.0005 }
//!
//! [defaults]                   # every vehicle's settings unless it overrides them
//! actuation = "body_rate"      # or "torque"
//! generator = { k1 = 0.3, k2 = 1.1, k3 = 0.17, kz1 = 0.2, kz2 = 1.0 }
//! estimator = { kind = "moving_average", taps = 100 }
//!
//! [[vehicles]]
//! name = "leader"
//! initial_position_m = [-1.0, 0.48, 0.0]
//! path = { kind = "lemniscate73" }
//! successor = "f1"             # optional: leads the other followers if "leader" is lost
//!
//! [[vehicles]]
//! name = "f1"
//! leader = "leader"            # any vehicle, a follower included: that is a cascade
//! offset_m = [0.35, 0.35, -0.3]
//! initial_position_m = [-0.57, -0.37, 0.0]
//!
//! [[vehicles]]
//! name = "f2"
//! leader = "leader"
//! offset_m = [0.35, -0.35, -0.3]
//! initial_position_m = [-1.26, -0.77, 0.0]
//! handover = { d_x = 0.35, d_y = -0.7 }   # optional: d to f1 after a hand-over
//! ```
//!
//! A vehicle that leads others may name a `successor`, one of its direct followers; when it is
//! lost, the successor leads its other direct followers at the offsets of
//! [`crate::handover::handover_offset`], or at a follower's explicit `handover` offset
//! (`d_z` defaults to `d_z - d_z,S`). See [`crate::handover`].
//!
//! [`Scenario::validate`] rejects, naming the file, the field and the value: unknown fields,
//! duplicate or malformed names, a vehicle with both or neither of `path` and `leader`, a leader
//! that does not exist, a vehicle that leads itself, a cycle in the leader graph, `d_x = 0`,
//! non-positive mass, inertia or gains, non-finite numbers, `|d_x κ_L| ≥ 1` for a follower of a
//! path leader (Lemma 2; the message gives the path's maximum curvature), and initial positions
//! closer than [`FormationConfig::min_initial_separation_m`], a `successor` that is not a
//! direct follower of its vehicle, a `handover` offset on a vehicle whose leader has no other
//! successor, and a hand-over offset with `d_x = 0` or, for followers of a path leader,
//! `|d_x κ_L| ≥ 1` (the successor flies on along the lost leader's motion, so its curvature is
//! taken as the lost leader's path's).

use crate::brain::{BrainConfig, Role};
use crate::estimator::EstimatorConfig;
use crate::firmware::{ActuationMode, FailsafeConfig};
use crate::generator::{FormationOffset, GeneratorGains, GeneratorWarning, check_conditions};
use crate::handover::{Handover, handover_offset};
use crate::hold::HoldLimits;
use crate::mocap::MocapConfig;
use crate::own_state::OwnStateConfig;
use crate::paths::PathConfig;
use crate::quadrotor::QuadrotorParams;
use crate::tracking::TrackingGains;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

/// The built-in scenarios, by name: (name, TOML text).
pub const BUILTIN: &[(&str, &str)] = &[
    (
        "section-4",
        include_str!("../../../scenarios/section-4.toml"),
    ),
    (
        "section-3-3",
        include_str!("../../../scenarios/section-3-3.toml"),
    ),
    (
        "cascade-15",
        include_str!("../../../scenarios/cascade-15.toml"),
    ),
];

/// The scenario `echelon run` flies when given none: the paper's lab experiment (Section 4).
pub const DEFAULT_SCENARIO: &str = "section-4";

/// How processes are clocked (DESIGN.md, "Clock modes").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// The mocap ticks on the wall clock; plants integrate on the wall clock.
    #[default]
    RealTime,
    /// The mocap is the clock master and nothing waits on wall time.
    Lockstep,
}

impl std::str::FromStr for ClockMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "real_time" | "real-time" | "realtime" => Ok(Self::RealTime),
            "lockstep" => Ok(Self::Lockstep),
            other => Err(format!(
                "unknown clock mode {other:?}: expected \"real_time\" or \"lockstep\""
            )),
        }
    }
}

/// Swarm-wide formation settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FormationConfig {
    /// `e_max` of the trigger (35), m. Default 0.1.
    pub trigger_e_max_m: f64,
    /// Frames without a tracked leader pose after which a follower holds. Default 3.
    pub leader_lost_frames: u32,
    /// A leader status older than this many frames is stale (a follower holds at the next
    /// frame, within 3 frames of its leader's last status). Default 2.
    pub status_stale_frames: u32,
    /// Frames of a healthy leader before a holding follower rejoins. Default 10.
    pub rejoin_frames: u32,
    /// Frames without its own pose after which a brain has failed. Default 10.
    pub own_lost_frames: u32,
    /// Initial positions closer than this are an error, m. Default 0.2.
    pub min_initial_separation_m: f64,
    /// Formation errors are summarised from this long after the trigger, s. Default 20.
    pub settle_s: f64,
    /// Bounds of a holding brain's braking reference ([`crate::hold`]). Default
    /// `{ max_deceleration_mps2 = 1.0, max_jerk_mps3 = 6.0 }`.
    pub hold: HoldLimits,
}

impl Default for FormationConfig {
    fn default() -> Self {
        Self {
            trigger_e_max_m: 0.1,
            leader_lost_frames: 3,
            status_stale_frames: 2,
            rejoin_frames: 10,
            own_lost_frames: 10,
            min_initial_separation_m: 0.2,
            settle_s: 20.0,
            hold: HoldLimits::default(),
        }
    }
}

/// Settings every vehicle takes unless it overrides them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleDefaults {
    /// Torque (Section 3.2) or body rates (Section 4). Default body rates.
    pub actuation: ActuationMode,
    /// Airframe (Section 3.3 values).
    pub params: QuadrotorParams,
    /// Tracking controller (Section 3.3 values).
    pub tracking: TrackingGains,
    /// Trajectory generator (Section 4 values).
    pub generator: GeneratorGains,
    /// Estimator of the leader's motion from its poses.
    pub estimator: EstimatorConfig,
    /// Filter of a vehicle's own position and velocity.
    pub own_state: OwnStateConfig,
    /// Plant firmware: rate loop and failsafe.
    pub failsafe: FailsafeConfig,
}

impl Default for VehicleDefaults {
    fn default() -> Self {
        Self {
            actuation: ActuationMode::BodyRate,
            params: QuadrotorParams::default(),
            tracking: TrackingGains::default(),
            generator: GeneratorGains::default(),
            estimator: EstimatorConfig::default(),
            own_state: OwnStateConfig::default(),
            failsafe: FailsafeConfig::default(),
        }
    }
}

/// One vehicle: a brain and a plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Unique name: ASCII letters, digits, '-' and '_', 1 to 32 characters.
    pub name: String,
    /// A leader's reference path (exactly one of `path` and `leader`).
    #[serde(default)]
    pub path: Option<PathConfig>,
    /// A follower's leader: any other vehicle.
    #[serde(default)]
    pub leader: Option<String>,
    /// A follower's `d = [d_x d_y d_z]`, m (7), (33).
    #[serde(default)]
    pub offset_m: Option<[f64; 3]>,
    /// Where the vehicle starts, NED, m; on the floor when z = 0.
    pub initial_position_m: [f64; 3],
    /// Initial roll, pitch, yaw, rad. Default level, heading north.
    #[serde(default)]
    pub initial_attitude_rpy_rad: [f64; 3],
    /// Overrides of [`VehicleDefaults`].
    #[serde(default)]
    pub actuation: Option<ActuationMode>,
    #[serde(default)]
    pub params: Option<QuadrotorParams>,
    #[serde(default)]
    pub tracking: Option<TrackingGains>,
    #[serde(default)]
    pub generator: Option<GeneratorGains>,
    #[serde(default)]
    pub estimator: Option<EstimatorConfig>,
    /// A leader's successor: one of its direct followers, which leads the others when this
    /// vehicle is lost ([`crate::handover`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub successor: Option<String>,
    /// A follower's offset to its leader's successor after a hand-over; default
    /// [`crate::handover::handover_offset`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub handover: Option<HandoverOffsetConfig>,
}

/// An explicit hand-over offset `d` to the successor, m (7), (33).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandoverOffsetConfig {
    /// `d_x`, m; not 0.
    pub d_x: f64,
    /// `d_y`, m.
    pub d_y: f64,
    /// `d_z`, m. Default `d_z - d_z,S` (the follower keeps its height relative to the
    /// successor's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_z: Option<f64>,
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name, used for the swarm and the run folder.
    pub name: String,
    /// One line on what it flies.
    #[serde(default)]
    pub description: String,
    /// Seed of every random stream (mocap noise). Default 1.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// How long `echelon run` flies it, s. Default 60.
    #[serde(default = "default_duration")]
    pub duration_s: f64,
    /// Default clock mode of `echelon run`.
    #[serde(default)]
    pub clock: ClockMode,
    /// Plant integration rate, Hz; a whole multiple of the mocap rate. Default 1000.
    #[serde(default = "default_plant_rate")]
    pub plant_rate_hz: f64,
    /// The emulated motion capture.
    #[serde(default)]
    pub mocap: MocapConfig,
    /// Trigger, loss and summary settings.
    #[serde(default)]
    pub formation: FormationConfig,
    /// Defaults of every vehicle.
    #[serde(default)]
    pub defaults: VehicleDefaults,
    /// The vehicles.
    pub vehicles: Vec<VehicleConfig>,
}

fn default_seed() -> u64 {
    1
}
fn default_duration() -> f64 {
    60.0
}
fn default_plant_rate() -> f64 {
    1000.0
}

/// A scenario that cannot be flown: where and why.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The file, when the scenario came from one.
    pub file: Option<PathBuf>,
    /// The offending field, as a TOML path (`vehicles[2].offset_m[0]`).
    pub field: String,
    /// What is wrong, with the value.
    pub message: String,
}

impl std::fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let file = self
            .file
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "<scenario>".into());
        if self.field.is_empty() {
            write!(f, "{file}: {}", self.message)
        } else {
            write!(f, "{file}: {}: {}", self.field, self.message)
        }
    }
}

impl std::error::Error for ScenarioError {}

fn err(field: impl Into<String>, message: impl Into<String>) -> ScenarioError {
    ScenarioError {
        file: None,
        field: field.into(),
        message: message.into(),
    }
}

/// Checks a swarm or vehicle name: ASCII letters, digits, '-' and '_', 1 to 32 characters.
pub fn check_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > 32 {
        return Err(format!("name {name:?} must have 1 to 32 characters"));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
    {
        return Err(format!(
            "name {name:?} has the character {c:?}; use ASCII letters, digits, '-' and '_'"
        ));
    }
    Ok(())
}

fn finite(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(err(field, format!("must be a finite number, got {v}")))
    }
}

impl Scenario {
    /// Parses TOML text; `file` is only used in error messages. Does not validate.
    pub fn parse(text: &str, file: Option<&Path>) -> Result<Self, ScenarioError> {
        toml::from_str::<Scenario>(text).map_err(|e| {
            let field = String::new();
            let mut message = e.message().to_string();
            if let Some(span) = e.span() {
                let line = text[..span.start.min(text.len())].lines().count().max(1);
                message = format!("line {line}: {message}");
            }
            ScenarioError {
                file: file.map(Path::to_path_buf),
                field,
                message,
            }
        })
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: Some(path.to_path_buf()),
            field: String::new(),
            message: format!("cannot read: {e}"),
        })?;
        let s = Self::parse(&text, Some(path))?;
        s.validate().map_err(|mut e| {
            e.file = Some(path.to_path_buf());
            e
        })?;
        Ok(s)
    }

    /// A built-in scenario by name, validated.
    pub fn builtin(name: &str) -> Option<Self> {
        BUILTIN
            .iter()
            .find(|(n, _)| *n == name)
            .and_then(|(_, text)| Self::parse(text, None).ok())
    }

    /// A scenario from a file path, or a built-in one by name if no such file exists.
    pub fn load_or_builtin(spec: &str) -> Result<Self, ScenarioError> {
        let path = Path::new(spec);
        if path.exists() {
            return Self::load(path);
        }
        Self::builtin(spec).ok_or_else(|| ScenarioError {
            file: Some(path.to_path_buf()),
            field: String::new(),
            message: format!(
                "no such file, and no built-in scenario of that name (built-in: {})",
                BUILTIN
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })
    }

    /// The vehicle named `name`.
    pub fn vehicle(&self, name: &str) -> Option<&VehicleConfig> {
        self.vehicles.iter().find(|v| v.name == name)
    }

    /// Mocap frames per plant... plant steps per mocap frame.
    pub fn plant_substeps(&self) -> u32 {
        (self.plant_rate_hz / self.mocap.rate_hz).round().max(1.0) as u32
    }

    /// The leader of each follower, by name.
    pub fn leaders(&self) -> BTreeMap<&str, &str> {
        self.vehicles
            .iter()
            .filter_map(|v| v.leader.as_deref().map(|l| (v.name.as_str(), l)))
            .collect()
    }

    /// The root leader (path leader) at the top of `name`'s chain of leaders.
    pub fn root_of<'a>(&'a self, name: &'a str) -> &'a str {
        let leaders = self.leaders();
        let mut cur = name;
        for _ in 0..=self.vehicles.len() {
            match leaders.get(cur) {
                Some(l) => cur = l,
                None => break,
            }
        }
        cur
    }

    /// Depth of a vehicle in its cascade: 0 for a leader, 1 for its followers, ...
    pub fn depth_of(&self, name: &str) -> usize {
        let leaders = self.leaders();
        let mut cur = name;
        let mut d = 0;
        while let Some(l) = leaders.get(cur) {
            cur = l;
            d += 1;
            if d > self.vehicles.len() {
                break;
            }
        }
        d
    }

    /// Every check of the module doc. Returns the warnings of Section 2.3 that are not errors
    /// (the no-inversion bound (31)).
    pub fn validate(&self) -> Result<Vec<String>, ScenarioError> {
        let mut warnings = Vec::new();
        check_name(&self.name).map_err(|m| err("name", m))?;
        finite("duration_s", self.duration_s)?;
        if self.duration_s <= 0.0 {
            return Err(err(
                "duration_s",
                format!("must be > 0, got {}", self.duration_s),
            ));
        }
        if !(self.mocap.rate_hz.is_finite()
            && self.mocap.rate_hz > 0.0
            && self.mocap.rate_hz <= 1000.0)
        {
            return Err(err(
                "mocap.rate_hz",
                format!("must be in (0, 1000], got {}", self.mocap.rate_hz),
            ));
        }
        for (name, sigma) in self.mocap.model.sigmas() {
            if !(sigma.is_finite() && sigma >= 0.0) {
                return Err(err(
                    format!("mocap.model.{name}"),
                    format!("must be finite and >= 0, got {sigma}"),
                ));
            }
        }
        let p = self.mocap.dropout_probability;
        if !(p.is_finite() && (0.0..1.0).contains(&p)) {
            return Err(err(
                "mocap.dropout_probability",
                format!("must be in [0, 1), got {p}"),
            ));
        }
        let ratio = self.plant_rate_hz / self.mocap.rate_hz;
        if !(self.plant_rate_hz.is_finite() && ratio >= 1.0 && (ratio - ratio.round()).abs() < 1e-9)
        {
            return Err(err(
                "plant_rate_hz",
                format!(
                    "must be a whole multiple of mocap.rate_hz = {}, got {}",
                    self.mocap.rate_hz, self.plant_rate_hz
                ),
            ));
        }
        let f = &self.formation;
        for (name, v) in [
            ("formation.trigger_e_max_m", f.trigger_e_max_m),
            (
                "formation.min_initial_separation_m",
                f.min_initial_separation_m,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(err(name, format!("must be finite and > 0, got {v}")));
            }
        }
        if !(f.settle_s.is_finite() && f.settle_s >= 0.0) {
            return Err(err(
                "formation.settle_s",
                format!("must be >= 0, got {}", f.settle_s),
            ));
        }
        f.hold.validate().map_err(|m| err("formation.hold", m))?;
        if f.leader_lost_frames == 0 {
            return Err(err("formation.leader_lost_frames", "must be >= 1, got 0"));
        }
        self.validate_settings("defaults", &self.defaults)?;
        if self.vehicles.is_empty() {
            return Err(err("vehicles", "a scenario needs at least one vehicle"));
        }
        let mut names = HashSet::new();
        for (i, v) in self.vehicles.iter().enumerate() {
            let at = |f: &str| format!("vehicles[{i}].{f}");
            check_name(&v.name).map_err(|m| err(at("name"), m))?;
            if !names.insert(v.name.as_str()) {
                return Err(err(
                    at("name"),
                    format!("duplicate vehicle name {:?}", v.name),
                ));
            }
            for (k, x) in v.initial_position_m.iter().enumerate() {
                finite(&at(&format!("initial_position_m[{k}]")), *x)?;
            }
            if v.initial_position_m[2] > 0.0 {
                return Err(err(
                    at("initial_position_m[2]"),
                    format!(
                        "z = {} is under the floor (NED: z is down, heights are negative)",
                        v.initial_position_m[2]
                    ),
                ));
            }
            for (k, x) in v.initial_attitude_rpy_rad.iter().enumerate() {
                finite(&at(&format!("initial_attitude_rpy_rad[{k}]")), *x)?;
            }
            match (&v.path, &v.leader) {
                (Some(_), Some(_)) => {
                    return Err(err(
                        at("leader"),
                        format!(
                            "vehicle {:?} has both a path and a leader; a leader has a path, a \
                             follower a leader",
                            v.name
                        ),
                    ));
                }
                (None, None) => {
                    return Err(err(
                        at("path"),
                        format!("vehicle {:?} has neither a path nor a leader", v.name),
                    ));
                }
                (Some(path), None) => {
                    path.build().map_err(|e| err(at("path"), e.to_string()))?;
                    if v.offset_m.is_some() {
                        return Err(err(at("offset_m"), "a leader has no offset"));
                    }
                }
                (None, Some(l)) => {
                    if l == &v.name {
                        return Err(err(
                            at("leader"),
                            format!("vehicle {:?} leads itself", v.name),
                        ));
                    }
                    if !self.vehicles.iter().any(|o| &o.name == l) {
                        return Err(err(
                            at("leader"),
                            format!(
                                "leader {l:?} of {:?} is not a vehicle of this scenario",
                                v.name
                            ),
                        ));
                    }
                    let d = v.offset_m.ok_or_else(|| {
                        err(
                            at("offset_m"),
                            format!("follower {:?} needs offset_m = [dx, dy, dz]", v.name),
                        )
                    })?;
                    for (k, x) in d.iter().enumerate() {
                        finite(&at(&format!("offset_m[{k}]")), *x)?;
                    }
                    if d[0] == 0.0 {
                        return Err(err(
                            at("offset_m[0]"),
                            "d_x = 0: Gamma of eq (15) is singular; choose a non-zero d_x",
                        ));
                    }
                }
            }
            let s = self.settings_of(v);
            self.validate_settings(&format!("vehicles[{i}]"), &s)?;
        }
        // Cycles: every chain of leaders must end at a path leader.
        let leaders = self.leaders();
        for (i, v) in self.vehicles.iter().enumerate() {
            let mut seen = vec![v.name.as_str()];
            let mut cur = v.name.as_str();
            while let Some(l) = leaders.get(cur) {
                if seen.contains(l) {
                    seen.push(l);
                    return Err(err(
                        format!("vehicles[{i}].leader"),
                        format!("cycle in the leader graph: {}", seen.join(" -> ")),
                    ));
                }
                seen.push(l);
                cur = l;
            }
        }
        // Lemma 2 and (31) for followers of path leaders.
        for (i, v) in self.vehicles.iter().enumerate() {
            let (Some(l), Some(d)) = (&v.leader, v.offset_m) else {
                continue;
            };
            let Some(path) = self.vehicle(l).and_then(|lv| lv.path.as_ref()) else {
                continue;
            };
            let Ok(built) = path.build() else { continue };
            let kappa = built.max_horizontal_curvature_per_m();
            let offset = FormationOffset {
                dx_m: d[0],
                dy_m: d[1],
                dz_m: d[2],
            };
            for w in check_conditions(&offset, kappa) {
                match w {
                    GeneratorWarning::CurvatureTooHigh { .. } => {
                        return Err(err(
                            format!("vehicles[{i}].offset_m[0]"),
                            format!(
                                "{w} (leader {l:?}'s path has maximum curvature {kappa:.4} 1/m)"
                            ),
                        ));
                    }
                    GeneratorWarning::InversionPossible { .. } => {
                        warnings.push(format!("vehicles[{i}] ({}): {w}", v.name));
                    }
                }
            }
        }
        self.validate_handover()?;
        // Initial states on top of each other.
        let min = self.formation.min_initial_separation_m;
        for (i, a) in self.vehicles.iter().enumerate() {
            for b in self.vehicles.iter().skip(i + 1) {
                let d = (Vector3::from(a.initial_position_m) - Vector3::from(b.initial_position_m))
                    .norm();
                if d < min {
                    return Err(err(
                        format!("vehicles[{i}].initial_position_m"),
                        format!(
                            "{:?} starts {d:.3} m from {:?}, closer than formation.min_initial_separation_m = {min}",
                            a.name, b.name
                        ),
                    ));
                }
            }
        }
        Ok(warnings)
    }

    /// `successor` and `handover` (module doc).
    fn validate_handover(&self) -> Result<(), ScenarioError> {
        for (i, v) in self.vehicles.iter().enumerate() {
            let Some(s) = &v.successor else { continue };
            let at = format!("vehicles[{i}].successor");
            let Some(sv) = self.vehicle(s) else {
                return Err(err(
                    at,
                    format!(
                        "successor {s:?} of {:?} is not a vehicle of this scenario",
                        v.name
                    ),
                ));
            };
            if sv.leader.as_deref() != Some(v.name.as_str()) {
                return Err(err(
                    at,
                    format!(
                        "successor {s:?} of {:?} is not a direct follower of it (its leader is {})",
                        v.name,
                        sv.leader
                            .as_deref()
                            .map_or("none: it has a path".to_string(), |l| format!("{l:?}"))
                    ),
                ));
            }
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            let successor = v
                .leader
                .as_deref()
                .and_then(|l| self.vehicle(l))
                .and_then(|l| l.successor.as_deref());
            let explicit = v.handover.is_some();
            if explicit && successor.is_none_or(|s| s == v.name) {
                return Err(err(
                    format!("vehicles[{i}].handover"),
                    format!(
                        "{:?} has a hand-over offset but its leader has no successor to follow (or it is the successor)",
                        v.name
                    ),
                ));
            }
            if let Some(h) = &v.handover {
                for (name, x) in [("d_x", Some(h.d_x)), ("d_y", Some(h.d_y)), ("d_z", h.d_z)] {
                    if let Some(x) = x {
                        finite(&format!("vehicles[{i}].handover.{name}"), x)?;
                    }
                }
            }
            let Some(Handover::Rejoin { offset, .. }) = self.handover_of(&v.name) else {
                continue;
            };
            let field = if explicit {
                format!("vehicles[{i}].handover.d_x")
            } else {
                format!("vehicles[{i}].offset_m[0]")
            };
            if offset.dx_m == 0.0 {
                return Err(err(
                    field,
                    "hand-over d_x = 0: Gamma of eq (15) is singular; choose a non-zero d_x",
                ));
            }
            let l = v.leader.as_deref().unwrap_or_default();
            let Some(path) = self.vehicle(l).and_then(|lv| lv.path.as_ref()) else {
                continue;
            };
            let Ok(built) = path.build() else { continue };
            let kappa = built.max_horizontal_curvature_per_m();
            for w in check_conditions(&offset, kappa) {
                if let GeneratorWarning::CurvatureTooHigh { .. } = w {
                    return Err(err(
                        field,
                        format!(
                            "hand-over offset d_x = {}: {w} (the successor flies on along {l:?}'s path, maximum curvature {kappa:.4} 1/m)",
                            offset.dx_m
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Vehicle `name`'s part in a hand-over: [`Handover::Successor`] if it is its leader's
    /// successor, [`Handover::Rejoin`] with its hand-over offset if its leader has another
    /// successor, `None` otherwise.
    pub fn handover_of(&self, name: &str) -> Option<Handover> {
        let v = self.vehicle(name)?;
        let leader = self.vehicle(v.leader.as_deref()?)?;
        let successor = leader.successor.as_deref()?;
        if successor == name {
            return Some(Handover::Successor);
        }
        let offset = |d: [f64; 3]| FormationOffset {
            dx_m: d[0],
            dy_m: d[1],
            dz_m: d[2],
        };
        let d_f = offset(v.offset_m?);
        let d_s = offset(self.vehicle(successor)?.offset_m?);
        let derived = handover_offset(&d_f, &d_s);
        let offset = match v.handover {
            Some(h) => FormationOffset {
                dx_m: h.d_x,
                dy_m: h.d_y,
                dz_m: h.d_z.unwrap_or(derived.dz_m),
            },
            None => derived,
        };
        Some(Handover::Rejoin {
            successor: successor.to_string(),
            offset,
        })
    }

    fn validate_settings(&self, at: &str, s: &VehicleDefaults) -> Result<(), ScenarioError> {
        s.params
            .validate()
            .map_err(|e| err(format!("{at}.params"), e.to_string()))?;
        s.tracking
            .validate()
            .map_err(|e| err(format!("{at}.tracking"), e.to_string()))?;
        s.generator
            .validate()
            .map_err(|e| err(format!("{at}.generator"), e.to_string()))?;
        s.estimator
            .build(self.mocap.rate_hz)
            .map_err(|e| err(format!("{at}.estimator"), e.to_string()))?;
        let d = s.own_state.disturbance_mps2_per_rthz;
        if !(d.is_finite() && d > 0.0) {
            return Err(err(
                format!("{at}.own_state.disturbance_mps2_per_rthz"),
                format!("must be finite and > 0, got {d}"),
            ));
        }
        let fs = &s.failsafe;
        for (name, v) in [
            ("command_timeout_s", fs.command_timeout_s),
            ("descent_speed_mps", fs.descent_speed_mps),
            ("level_gain_per_s", fs.level_gain_per_s),
            ("vertical_speed_gain_per_s", fs.vertical_speed_gain_per_s),
            ("rate_loop_gain_per_s", fs.rate_loop_gain_per_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(err(
                    format!("{at}.failsafe.{name}"),
                    format!("must be finite and > 0, got {v}"),
                ));
            }
        }
        Ok(())
    }

    /// A vehicle's settings: the defaults with its overrides.
    pub fn settings_of(&self, v: &VehicleConfig) -> VehicleDefaults {
        let d = &self.defaults;
        VehicleDefaults {
            actuation: v.actuation.unwrap_or(d.actuation),
            params: v.params.unwrap_or(d.params),
            tracking: v.tracking.unwrap_or(d.tracking),
            generator: v.generator.unwrap_or(d.generator),
            estimator: v.estimator.clone().unwrap_or_else(|| d.estimator.clone()),
            own_state: d.own_state,
            failsafe: d.failsafe,
        }
    }

    /// The brain of vehicle `name`.
    pub fn brain_config(&self, name: &str) -> Option<BrainConfig> {
        let v = self.vehicle(name)?;
        let s = self.settings_of(v);
        let role = match (&v.path, &v.leader) {
            (Some(path), _) => Role::Leader { path: path.clone() },
            (None, Some(leader)) => {
                let d = v.offset_m.unwrap_or([0.0; 3]);
                Role::Follower {
                    leader: leader.clone(),
                    offset: FormationOffset {
                        dx_m: d[0],
                        dy_m: d[1],
                        dz_m: d[2],
                    },
                    generator: s.generator,
                    estimator: s.estimator.clone(),
                    handover: self.handover_of(name),
                }
            }
            (None, None) => return None,
        };
        let f = &self.formation;
        Some(BrainConfig {
            name: v.name.clone(),
            role,
            params: s.params,
            tracking: s.tracking,
            actuation: s.actuation,
            own_state: s.own_state,
            measurement: self.mocap.model,
            trigger_e_max_m: f.trigger_e_max_m,
            leader_lost_frames: f.leader_lost_frames,
            status_stale_frames: f.status_stale_frames,
            rejoin_frames: f.rejoin_frames,
            own_lost_frames: f.own_lost_frames,
            hold: f.hold,
        })
    }

    /// The TOML text of this scenario (for recordings and `--dump`).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }
}
