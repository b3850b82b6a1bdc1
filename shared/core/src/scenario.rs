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
//! A scenario is flown only once validated: [`Scenario::validated`] (and [`Scenario::load`],
//! [`Scenario::builtin`], [`Scenario::load_or_builtin`], which parse and validate) returns a
//! [`ValidScenario`], the only source of a brain's, a plant's and the motion capture's
//! configuration ([`ValidScenario::brain_config`], [`ValidScenario::plant_config`],
//! [`ValidScenario::mocap_config`]). A process started by hand writes its flags into the fields
//! of its scenario (a file, a built-in, or [`Scenario::with_vehicles`] made from the flags)
//! and validates once; a follower's leader that the scenario does not fly is one of its
//! [`Scenario::external`] vehicles, known by name only.
//!
//! Every [`ScenarioError`] carries a [`ScenarioErrorKind`] (which check refused it) besides its
//! file, field and message.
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

use crate::estimator::EstimatorConfig;
use crate::firmware::{ActuationMode, FailsafeConfig};
use crate::generator::{FormationOffset, GeneratorGains, GeneratorWarning, check_conditions};
use crate::handover::{Handover, handover_offset};
use crate::hold::HoldLimits;
use crate::mocap::MocapConfig;
use crate::names::validate_name;
use crate::own_state::OwnStateConfig;
use crate::paths::PathConfig;
use crate::quadrotor::QuadrotorParams;
use crate::tracking::TrackingGains;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

mod valid;
pub use valid::ValidScenario;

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
    /// Overrides [`VehicleDefaults::actuation`].
    #[serde(default)]
    pub actuation: Option<ActuationMode>,
    /// Overrides [`VehicleDefaults::params`].
    #[serde(default)]
    pub params: Option<QuadrotorParams>,
    /// Overrides [`VehicleDefaults::tracking`].
    #[serde(default)]
    pub tracking: Option<TrackingGains>,
    /// Overrides [`VehicleDefaults::generator`].
    #[serde(default)]
    pub generator: Option<GeneratorGains>,
    /// Overrides [`VehicleDefaults::estimator`].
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

impl VehicleConfig {
    /// A vehicle named `name` starting at `initial_position_m`, level, with every override
    /// unset, and neither a path nor a leader yet (set one).
    pub fn new(name: &str, initial_position_m: [f64; 3]) -> Self {
        Self {
            name: name.to_string(),
            path: None,
            leader: None,
            offset_m: None,
            initial_position_m,
            initial_attitude_rpy_rad: [0.0; 3],
            actuation: None,
            params: None,
            tracking: None,
            generator: None,
            estimator: None,
            successor: None,
            handover: None,
        }
    }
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
    /// Vehicles of the swarm that this scenario does not fly, known by name only: the leader of
    /// a follower started by hand (`follower-proc --leader lead --offset ...`), its leader's
    /// successor. A leader or successor may name one; nothing is checked of what it flies.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub external: Vec<ExternalVehicle>,
}

/// A vehicle of the swarm outside the scenario ([`Scenario::external`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalVehicle {
    /// Its name.
    pub name: String,
    /// Its successor, when it leads vehicles of the scenario (as [`VehicleConfig::successor`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub successor: Option<String>,
    /// Its own offset to its leader, when known (a hand-over's default offset `d - d_S` needs
    /// it when it is a successor).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_m: Option<[f64; 3]>,
}

/// `d = [d_x d_y d_z]` as a scenario writes it (`offset_m = [dx, dy, dz]`): the one conversion
/// of the three numbers into the generator's offset.
impl From<[f64; 3]> for FormationOffset {
    fn from([dx_m, dy_m, dz_m]: [f64; 3]) -> Self {
        Self { dx_m, dy_m, dz_m }
    }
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

/// What is wrong with a scenario: the check that refused it. Tests match these, not messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScenarioErrorKind {
    /// The file cannot be read.
    Read,
    /// No such file, and no built-in scenario of that name.
    NoSuchScenario,
    /// The TOML is malformed, or a value has the wrong type.
    Parse,
    /// A field the scenario format does not have.
    UnknownField,
    /// A required field is missing (a vehicle's `name`, a follower's `offset_m`, ...).
    MissingField,
    /// A swarm or vehicle name breaks the rule of [`crate::names`].
    BadName,
    /// Two vehicles of the same name.
    DuplicateName,
    /// A scenario without vehicles.
    NoVehicles,
    /// A vehicle with both a path and a leader, or with neither; a leader with an offset.
    BadRole,
    /// A leader that is no vehicle of the scenario (nor an external one).
    UnknownLeader,
    /// A vehicle that leads itself, or a cycle in the leader graph.
    Cycle,
    /// `d_x = 0` (an offset or a hand-over offset): Γ of (15) is singular.
    SingularOffset,
    /// A number that must be finite is not.
    NonFinite,
    /// A number that must be positive (or at least 1) is not.
    NonPositive,
    /// A number outside its range (a probability, the mocap rate, a negative sigma).
    OutOfRange,
    /// The plant rate is not a whole multiple of the mocap rate.
    RateMismatch,
    /// An initial position under the floor.
    UnderFloor,
    /// Initial positions closer than `formation.min_initial_separation_m`.
    TooClose,
    /// `|d_x κ_L| ≥ 1` (Lemma 2), for an offset or a hand-over offset.
    CurvatureBound,
    /// A successor that is no vehicle, or not a direct follower of its vehicle.
    BadSuccessor,
    /// A hand-over offset where there is no successor to follow, or none where one is needed.
    BadHandover,
    /// A reference path that cannot be built.
    BadPath,
    /// Airframe parameters refused by [`QuadrotorParams::validate`].
    BadParams,
    /// Tracking or generator gains refused by their own checks.
    BadGains,
    /// An estimator that cannot be built at the mocap rate.
    BadEstimator,
    /// Hold limits refused by [`HoldLimits::validate`].
    BadHold,
}

/// A scenario that cannot be flown: where, why, and which check refused it.
#[derive(Debug, Clone)]
pub struct ScenarioError {
    /// The file, when the scenario came from one.
    pub file: Option<PathBuf>,
    /// The command-line flag that set the offending field, when one did (the message then
    /// names the flag instead of the file and the field).
    pub flag: Option<String>,
    /// The offending field, as a TOML path (`vehicles[2].offset_m[0]`).
    pub field: String,
    /// The check that refused it.
    pub kind: ScenarioErrorKind,
    /// What is wrong, with the value.
    pub message: String,
    /// The error of the part's own check (a path's, a gain set's, a parser's, the file system's)
    /// that this one reports, if any: [`std::error::Error::source`].
    pub cause: Option<Arc<dyn std::error::Error + Send + Sync + 'static>>,
}

/// Equal when they say the same thing about the same place (the cause is not compared).
impl PartialEq for ScenarioError {
    fn eq(&self, other: &Self) -> bool {
        self.file == other.file
            && self.flag == other.flag
            && self.field == other.field
            && self.kind == other.kind
            && self.message == other.message
    }
}

impl std::fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(flag) = &self.flag {
            return write!(f, "{flag}: {}", self.message);
        }
        match &self.file {
            Some(p) => write!(f, "{}: ", p.display())?,
            None => f.write_str("<scenario>: ")?,
        }
        if self.field.is_empty() {
            f.write_str(&self.message)
        } else {
            write!(f, "{}: {}", self.field, self.message)
        }
    }
}

impl std::error::Error for ScenarioError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.cause
            .as_deref()
            .map(|e| e as &(dyn std::error::Error + 'static))
    }
}

impl ScenarioError {
    /// An error of `kind` at `field` (no file, no flag).
    pub fn new(
        kind: ScenarioErrorKind,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            file: None,
            flag: None,
            field: field.into(),
            kind,
            message: message.into(),
            cause: None,
        }
    }

    /// An error of `kind` at `field` that reports `cause` (its message, and its `source()`).
    pub fn caused_by(
        kind: ScenarioErrorKind,
        field: impl Into<String>,
        cause: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        let mut e = Self::new(kind, field, cause.to_string());
        e.cause = Some(Arc::new(cause));
        e
    }

    /// The same error, blamed on the command-line flag that set its field.
    pub fn with_flag(mut self, flag: impl Into<String>) -> Self {
        self.flag = Some(flag.into());
        self
    }

    /// The same error, in `file`.
    pub fn in_file(mut self, file: impl Into<PathBuf>) -> Self {
        self.file = Some(file.into());
        self
    }

    /// Whether the offending field is `prefix` or inside it (`vehicles[0]` holds
    /// `vehicles[0].offset_m[0]`, not `vehicles[0]x`).
    pub fn field_is_in(&self, prefix: &str) -> bool {
        self.field
            .strip_prefix(prefix)
            .is_some_and(|rest| rest.is_empty() || rest.starts_with(['.', '[']))
    }
}

use ScenarioErrorKind as K;

fn err(
    kind: ScenarioErrorKind,
    field: impl Into<String>,
    message: impl Into<String>,
) -> ScenarioError {
    ScenarioError::new(kind, field, message)
}

fn check_name(field: &str, name: &str) -> Result<(), ScenarioError> {
    validate_name(name).map_err(|e| ScenarioError::caused_by(K::BadName, field, e))
}

fn finite(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(err(
            K::NonFinite,
            field,
            format!("must be a finite number, got {v}"),
        ))
    }
}

fn positive(field: &str, v: f64) -> Result<(), ScenarioError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(err(
            K::NonPositive,
            field,
            format!("must be finite and > 0, got {v}"),
        ))
    }
}

impl Scenario {
    /// A scenario of `vehicles` with every other field at its default: what a process started
    /// by hand without `--scenario` flies (its flags then set the fields they name).
    pub fn with_vehicles(name: &str, vehicles: Vec<VehicleConfig>) -> Self {
        Self {
            name: name.to_string(),
            description: String::new(),
            seed: default_seed(),
            duration_s: default_duration(),
            clock: ClockMode::default(),
            plant_rate_hz: default_plant_rate(),
            mocap: MocapConfig::default(),
            formation: FormationConfig::default(),
            defaults: VehicleDefaults::default(),
            vehicles,
            external: Vec::new(),
        }
    }

    /// Parses TOML text; `file` is only used in error messages. Does not validate.
    pub fn parse(text: &str, file: Option<&Path>) -> Result<Self, ScenarioError> {
        toml::from_str::<Scenario>(text).map_err(|e| {
            let mut message = e.message().to_string();
            let kind = if message.starts_with("unknown field") {
                K::UnknownField
            } else if message.starts_with("missing field") {
                K::MissingField
            } else {
                K::Parse
            };
            if let Some(span) = e.span() {
                // Lines before the error's start, plus its own.
                let line = text.as_bytes()[..span.start.min(text.len())]
                    .iter()
                    .filter(|b| **b == b'\n')
                    .count()
                    + 1;
                message = format!("line {line}: {message}");
            }
            ScenarioError {
                file: file.map(Path::to_path_buf),
                cause: Some(Arc::new(e)),
                ..err(kind, "", message)
            }
        })
    }

    /// Reads and parses a scenario file. Does not validate.
    pub fn read(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            ScenarioError {
                message: format!("cannot read: {e}"),
                ..ScenarioError::caused_by(K::Read, "", e)
            }
            .in_file(path)
        })?;
        Self::parse(&text, Some(path))
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<ValidScenario, ScenarioError> {
        Self::read(path)?.validated().map_err(|e| e.in_file(path))
    }

    /// A built-in scenario by name, parsed but not validated (to edit it, then validate).
    pub fn parse_builtin(name: &str) -> Result<Self, ScenarioError> {
        let (_, text) = BUILTIN
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| no_such_scenario(name))?;
        Self::parse(text, Some(Path::new(name)))
    }

    /// A built-in scenario by name, validated.
    pub fn builtin(name: &str) -> Result<ValidScenario, ScenarioError> {
        Self::parse_builtin(name)?
            .validated()
            .map_err(|e| e.in_file(name))
    }

    /// A scenario from a file path, or a built-in one by name if no such file exists; parsed,
    /// not validated (a process applies its flags first).
    pub fn read_or_builtin(spec: &str) -> Result<Self, ScenarioError> {
        let path = Path::new(spec);
        if path.exists() {
            Self::read(path)
        } else {
            Self::parse_builtin(spec)
        }
    }

    /// A scenario from a file path, or a built-in one by name if no such file exists, validated.
    pub fn load_or_builtin(spec: &str) -> Result<ValidScenario, ScenarioError> {
        Self::read_or_builtin(spec)?
            .validated()
            .map_err(|e| e.in_file(spec))
    }

    /// The vehicle named `name`.
    pub fn vehicle(&self, name: &str) -> Option<&VehicleConfig> {
        self.vehicles.iter().find(|v| v.name == name)
    }

    /// The external vehicle named `name`.
    pub fn external_vehicle(&self, name: &str) -> Option<&ExternalVehicle> {
        self.external.iter().find(|v| v.name == name)
    }

    /// Whether `name` is a vehicle of the scenario or an external one.
    pub fn knows(&self, name: &str) -> bool {
        self.vehicle(name).is_some() || self.external_vehicle(name).is_some()
    }

    /// Plant steps per mocap frame.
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

    /// Validates the scenario into the type every configuration is made from.
    pub fn validated(self) -> Result<ValidScenario, ScenarioError> {
        let warnings = self.validate()?;
        Ok(ValidScenario::new(self, warnings))
    }

    /// Validates what a motion-capture emulator started without a scenario needs: every
    /// swarm-wide field (the mocap, the plant rate, the formation, the defaults), and vehicles
    /// only if there are any.
    pub fn validated_swarm(self) -> Result<ValidScenario, ScenarioError> {
        let warnings = self.check(false)?;
        Ok(ValidScenario::new(self, warnings))
    }

    /// Every check of the module doc. Returns the warnings of Section 2.3 that are not errors
    /// (the no-inversion bound (31)). To fly a scenario, use [`Scenario::validated`], which
    /// runs these checks and returns the only type configurations are made from.
    pub fn validate(&self) -> Result<Vec<String>, ScenarioError> {
        self.check(true)
    }

    fn check(&self, need_vehicles: bool) -> Result<Vec<String>, ScenarioError> {
        let mut warnings = Vec::new();
        check_name("name", &self.name)?;
        positive("duration_s", self.duration_s)?;
        self.validate_mocap()?;
        let f = &self.formation;
        positive("formation.trigger_e_max_m", f.trigger_e_max_m)?;
        positive(
            "formation.min_initial_separation_m",
            f.min_initial_separation_m,
        )?;
        if !(f.settle_s.is_finite() && f.settle_s >= 0.0) {
            return Err(err(
                K::OutOfRange,
                "formation.settle_s",
                format!("must be >= 0, got {}", f.settle_s),
            ));
        }
        f.hold
            .validate()
            .map_err(|e| ScenarioError::caused_by(K::BadHold, "formation.hold", e))?;
        if f.leader_lost_frames == 0 {
            return Err(err(
                K::NonPositive,
                "formation.leader_lost_frames",
                "must be >= 1, got 0",
            ));
        }
        self.validate_settings("defaults", &self.defaults)?;
        if need_vehicles && self.vehicles.is_empty() {
            return Err(err(
                K::NoVehicles,
                "vehicles",
                "a scenario needs at least one vehicle",
            ));
        }
        let mut names = HashSet::new();
        for (i, e) in self.external.iter().enumerate() {
            check_name(&format!("external[{i}].name"), &e.name)?;
            if !names.insert(e.name.as_str()) {
                return Err(err(
                    K::DuplicateName,
                    format!("external[{i}].name"),
                    format!("duplicate vehicle name {:?}", e.name),
                ));
            }
            if let Some(d) = e.offset_m {
                for (k, x) in d.iter().enumerate() {
                    finite(&format!("external[{i}].offset_m[{k}]"), *x)?;
                }
            }
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            self.validate_vehicle(i, v, &mut names)?;
        }
        // Cycles: every chain of leaders must end at a path leader (or an external vehicle).
        let leaders = self.leaders();
        for (i, v) in self.vehicles.iter().enumerate() {
            let mut seen = vec![v.name.as_str()];
            let mut cur = v.name.as_str();
            while let Some(l) = leaders.get(cur) {
                if seen.contains(l) {
                    seen.push(l);
                    return Err(err(
                        K::Cycle,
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
            let Some(kappa) = self.path_curvature_of(l) else {
                continue;
            };
            for w in check_conditions(&FormationOffset::from(d), kappa) {
                match w {
                    GeneratorWarning::CurvatureTooHigh { .. } => {
                        return Err(err(
                            K::CurvatureBound,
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
                        K::TooClose,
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

    /// The emulated motion capture and the plant rate it divides.
    fn validate_mocap(&self) -> Result<(), ScenarioError> {
        let rate = self.mocap.rate_hz;
        finite("mocap.rate_hz", rate)?;
        if !(rate > 0.0 && rate <= 1000.0) {
            return Err(err(
                K::OutOfRange,
                "mocap.rate_hz",
                format!("must be in (0, 1000], got {rate}"),
            ));
        }
        for (name, sigma) in self.mocap.model.sigmas() {
            let field = format!("mocap.model.{name}");
            finite(&field, sigma)?;
            if sigma < 0.0 {
                return Err(err(
                    K::OutOfRange,
                    field,
                    format!("must be finite and >= 0, got {sigma}"),
                ));
            }
        }
        let p = self.mocap.dropout_probability;
        finite("mocap.dropout_probability", p)?;
        if !(0.0..1.0).contains(&p) {
            return Err(err(
                K::OutOfRange,
                "mocap.dropout_probability",
                format!("must be in [0, 1), got {p}"),
            ));
        }
        finite("plant_rate_hz", self.plant_rate_hz)?;
        let ratio = self.plant_rate_hz / rate;
        if !(ratio >= 1.0 && (ratio - ratio.round()).abs() < 1e-9) {
            return Err(err(
                K::RateMismatch,
                "plant_rate_hz",
                format!(
                    "plant_rate_hz = {} is not a whole multiple of mocap.rate_hz = {rate}",
                    self.plant_rate_hz
                ),
            ));
        }
        Ok(())
    }

    /// One vehicle's own fields (`names` holds the names seen so far).
    fn validate_vehicle<'a>(
        &self,
        i: usize,
        v: &'a VehicleConfig,
        names: &mut HashSet<&'a str>,
    ) -> Result<(), ScenarioError> {
        let at = |f: &str| format!("vehicles[{i}].{f}");
        check_name(&at("name"), &v.name)?;
        if !names.insert(v.name.as_str()) {
            return Err(err(
                K::DuplicateName,
                at("name"),
                format!("duplicate vehicle name {:?}", v.name),
            ));
        }
        for (k, x) in v.initial_position_m.iter().enumerate() {
            finite(&at(&format!("initial_position_m[{k}]")), *x)?;
        }
        if v.initial_position_m[2] > 0.0 {
            return Err(err(
                K::UnderFloor,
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
                    K::BadRole,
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
                    K::BadRole,
                    at("path"),
                    format!("vehicle {:?} has neither a path nor a leader", v.name),
                ));
            }
            (Some(path), None) => {
                path.build()
                    .map_err(|e| ScenarioError::caused_by(K::BadPath, at("path"), e))?;
                if v.offset_m.is_some() {
                    return Err(err(K::BadRole, at("offset_m"), "a leader has no offset"));
                }
            }
            (None, Some(l)) => {
                check_name(&at("leader"), l)?;
                if l == &v.name {
                    return Err(err(
                        K::Cycle,
                        at("leader"),
                        format!("vehicle {:?} cannot lead itself", v.name),
                    ));
                }
                if !self.knows(l) {
                    return Err(err(
                        K::UnknownLeader,
                        at("leader"),
                        format!(
                            "leader {l:?} of {:?} is not a vehicle of this scenario",
                            v.name
                        ),
                    ));
                }
                let d = v.offset_m.ok_or_else(|| {
                    err(
                        K::MissingField,
                        at("offset_m"),
                        format!("follower {:?} needs offset_m = [dx, dy, dz]", v.name),
                    )
                })?;
                for (k, x) in d.iter().enumerate() {
                    finite(&at(&format!("offset_m[{k}]")), *x)?;
                }
                if d[0] == 0.0 {
                    return Err(err(
                        K::SingularOffset,
                        at("offset_m[0]"),
                        "d_x = 0: Gamma of eq (15) is singular; choose a non-zero d_x",
                    ));
                }
            }
        }
        self.validate_settings(&format!("vehicles[{i}]"), &self.settings_of(v))
    }

    /// The maximum horizontal curvature of vehicle `name`'s path, if it is a path leader.
    fn path_curvature_of(&self, name: &str) -> Option<f64> {
        let path = self.vehicle(name)?.path.as_ref()?;
        Some(path.build().ok()?.max_horizontal_curvature_per_m())
    }

    /// The successor named by vehicle or external vehicle `name`.
    fn successor_of(&self, name: &str) -> Option<&str> {
        match self.vehicle(name) {
            Some(v) => v.successor.as_deref(),
            None => self.external_vehicle(name)?.successor.as_deref(),
        }
    }

    /// `successor` and `handover` (module doc).
    fn validate_handover(&self) -> Result<(), ScenarioError> {
        let named = self
            .vehicles
            .iter()
            .map(|v| (v.name.as_str(), v.successor.as_deref(), "vehicles"))
            .enumerate()
            .chain(
                self.external
                    .iter()
                    .map(|v| (v.name.as_str(), v.successor.as_deref(), "external"))
                    .enumerate(),
            );
        for (i, (name, successor, list)) in named {
            let Some(s) = successor else { continue };
            let at = format!("{list}[{i}].successor");
            check_name(&at, s)?;
            if s == name {
                return Err(err(
                    K::BadSuccessor,
                    at,
                    format!(
                        "successor {s:?} of {name:?} is the leader itself; name one of its direct followers"
                    ),
                ));
            }
            if self.external_vehicle(s).is_some() {
                continue; // nothing is known of it
            }
            let Some(sv) = self.vehicle(s) else {
                return Err(err(
                    K::BadSuccessor,
                    at,
                    format!("successor {s:?} of {name:?} is not a vehicle of this scenario"),
                ));
            };
            if sv.leader.as_deref() != Some(name) {
                return Err(err(
                    K::BadSuccessor,
                    at,
                    format!(
                        "successor {s:?} of {name:?} is not a direct follower of it (its leader is {})",
                        sv.leader
                            .as_deref()
                            .map_or("none: it has a path".to_string(), |l| format!("{l:?}"))
                    ),
                ));
            }
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            let successor = v.leader.as_deref().and_then(|l| self.successor_of(l));
            let explicit = v.handover.is_some();
            if explicit && successor.is_none() {
                return Err(err(
                    K::BadHandover,
                    format!("vehicles[{i}].handover"),
                    format!(
                        "{:?} has a hand-over offset but its leader has no successor to follow",
                        v.name
                    ),
                ));
            }
            if explicit && successor == Some(v.name.as_str()) {
                return Err(err(
                    K::BadHandover,
                    format!("vehicles[{i}].handover"),
                    format!(
                        "{:?} is its leader's successor: it leads, it has no hand-over offset to follow",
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
            if let Some(s) = successor
                && s != v.name
                && !explicit
                && self.offset_of(s).is_none()
            {
                return Err(err(
                    K::BadHandover,
                    format!("vehicles[{i}].handover"),
                    format!(
                        "{:?} follows {s:?} after a hand-over, but nothing says where: {s:?} flies outside this scenario; give a hand-over offset",
                        v.name
                    ),
                ));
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
                    K::SingularOffset,
                    field,
                    "hand-over d_x = 0: Gamma of eq (15) is singular; choose a non-zero d_x",
                ));
            }
            let Some(l) = v.leader.as_deref() else {
                continue;
            };
            let Some(kappa) = self.path_curvature_of(l) else {
                continue;
            };
            for w in check_conditions(&offset, kappa) {
                if let GeneratorWarning::CurvatureTooHigh { .. } = w {
                    return Err(err(
                        K::CurvatureBound,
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

    /// The offset of vehicle or external vehicle `name`, when known.
    fn offset_of(&self, name: &str) -> Option<[f64; 3]> {
        match self.vehicle(name) {
            Some(v) => v.offset_m,
            None => self.external_vehicle(name)?.offset_m,
        }
    }

    /// Vehicle `name`'s part in a hand-over: [`Handover::Successor`] if it is its leader's
    /// successor, [`Handover::Rejoin`] with its hand-over offset if its leader has another
    /// successor, `None` otherwise. An explicit offset without `d_z` takes `d_z - d_z,S`, or 0
    /// (the successor's height) when the successor's offset is unknown (an external vehicle).
    pub fn handover_of(&self, name: &str) -> Option<Handover> {
        let v = self.vehicle(name)?;
        let successor = self.successor_of(v.leader.as_deref()?)?;
        if successor == name {
            return Some(Handover::Successor);
        }
        let d_f = FormationOffset::from(v.offset_m?);
        let derived = self
            .offset_of(successor)
            .map(|d_s| handover_offset(&d_f, &FormationOffset::from(d_s)));
        let offset = match (v.handover, derived) {
            (Some(h), d) => FormationOffset {
                dx_m: h.d_x,
                dy_m: h.d_y,
                dz_m: h.d_z.or(d.map(|d| d.dz_m)).unwrap_or(0.0),
            },
            (None, Some(d)) => d,
            (None, None) => return None,
        };
        Some(Handover::Rejoin {
            successor: successor.to_string(),
            offset,
        })
    }

    fn validate_settings(&self, at: &str, s: &VehicleDefaults) -> Result<(), ScenarioError> {
        s.params
            .validate()
            .map_err(|e| ScenarioError::caused_by(K::BadParams, format!("{at}.params"), e))?;
        s.tracking
            .validate()
            .map_err(|e| ScenarioError::caused_by(K::BadGains, format!("{at}.tracking"), e))?;
        s.generator
            .validate()
            .map_err(|e| ScenarioError::caused_by(K::BadGains, format!("{at}.generator"), e))?;
        s.estimator
            .build(self.mocap.rate_hz)
            .map_err(|e| ScenarioError::caused_by(K::BadEstimator, format!("{at}.estimator"), e))?;
        positive(
            &format!("{at}.own_state.disturbance_mps2_per_rthz"),
            s.own_state.disturbance_mps2_per_rthz,
        )?;
        let fs = &s.failsafe;
        for (name, v) in [
            ("command_timeout_s", fs.command_timeout_s),
            ("descent_speed_mps", fs.descent_speed_mps),
            ("level_gain_per_s", fs.level_gain_per_s),
            ("vertical_speed_gain_per_s", fs.vertical_speed_gain_per_s),
            ("rate_loop_gain_per_s", fs.rate_loop_gain_per_s),
        ] {
            positive(&format!("{at}.failsafe.{name}"), v)?;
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

    /// The TOML text of this scenario (for recordings and `--dump`).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }
}

fn no_such_scenario(spec: &str) -> ScenarioError {
    err(
        K::NoSuchScenario,
        "",
        format!(
            "no such file, and no built-in scenario of that name (built-in: {})",
            BUILTIN
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    )
    .in_file(spec)
}
