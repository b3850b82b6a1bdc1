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
//! `formation.recovered_within_m` (default 0.1 m) is the formation error within which a fault's
//! formation counts as back ([`crate::recovery`]: every airborne follower whose brain has not
//! failed in formation within it for 50 frames).
//!
//! `[supervision]` ([`crate::supervision`]) says when `echelon run` restarts a process that
//! failed (default: on failure, 3 times, after 0.5 s doubling to 8 s) and when it gives up on a
//! run; `[supervision.brain]`, `.plant`, `.mocap`, `.recorder` and a vehicle's `supervision`
//! override it.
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
//! The module's files: this one holds the scenario's types and what a scenario says about its
//! vehicles; `load` reads (TOML text, files, built-ins), `validate` checks, `valid` is the
//! validated type, `error` the errors.
//!
//! [`Scenario::validate`] rejects, naming the file, the field and the value: unknown fields,
//! duplicate or malformed names, a vehicle with both or neither of `path` and `leader`, a leader
//! that does not exist, a vehicle that leads itself, a cycle in the leader graph, `d_x = 0`,
//! non-positive mass, inertia, gains or `formation.recovered_within_m`, non-finite numbers,
//! `|d_x κ_L| ≥ 1` for a follower of a path leader (Lemma 2; the message gives the path's
//! maximum curvature), and initial positions
//! closer than [`FormationConfig::min_initial_separation_m`], a `successor` that is not a
//! direct follower of its vehicle, a `handover` offset on a vehicle whose leader has no other
//! successor, and a hand-over offset with `d_x = 0` or, for followers of a path leader,
//! `|d_x κ_L| ≥ 1` (the successor flies on along the lost leader's motion, so its curvature is
//! taken as the lost leader's path's); in `[supervision]`, a back-off or its cap that is
//! negative or not finite, and a stall timeout under 1 s; a vehicle's `brain_command` (an
//! external brain, [`VehicleConfig::brain_command`]) that is empty or whose program is empty.

use crate::estimator::EstimatorConfig;
use crate::faults::FaultSpec;
use crate::firmware::{ActuationMode, FailsafeConfig};
use crate::generator::{FormationOffset, GeneratorGains, GeneratorWarning, check_conditions};
use crate::handover::{Handover, handover_offset};
use crate::hold::HoldLimits;
use crate::mocap::MocapConfig;
use crate::names::validate_name;
use crate::own_state::OwnStateConfig;
use crate::paths::PathConfig;
use crate::quadrotor::QuadrotorParams;
use crate::supervision::{PolicyOverride, Supervision};
use crate::tracking::TrackingGains;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::path::Path;
use std::sync::Arc;

mod error;
mod load;
mod valid;
mod validate;
pub use error::{ScenarioError, ScenarioErrorKind};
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
    (
        "section-4-faults",
        include_str!("../../../scenarios/section-4-faults.toml"),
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
    /// A failed leader whose own pose is back goes on with its path when it is within this
    /// distance of the path's current reference; farther (its airframe restarted on the floor,
    /// or it drifted while blind) it starts over as a restarted leader brain does: it flies to
    /// its path's start and the path starts again at the trigger (35), m. Default 1.0.
    pub path_resume_max_m: f64,
    /// Initial positions closer than this are an error, m. Default 0.2.
    pub min_initial_separation_m: f64,
    /// Formation errors are summarised from this long after the trigger, s. Default 20.
    pub settle_s: f64,
    /// A fault's formation is back once every airborne follower whose brain has not failed is
    /// in formation within this formation error for 50 frames
    /// ([`crate::recovery`]: `frames_to_formation`), m. Default 0.1.
    pub recovered_within_m: f64,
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
            path_resume_max_m: 1.0,
            min_initial_separation_m: 0.2,
            settle_s: 20.0,
            recovered_within_m: 0.1,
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
    /// Overrides of [`Scenario::supervision`] for this vehicle's brain and plant (they take
    /// precedence over `[supervision.brain]` and `[supervision.plant]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supervision: Option<PolicyOverride>,
    /// An external brain: the program and its first arguments that `echelon run` starts as this
    /// vehicle's brain instead of `leader-proc` or `follower-proc`, e.g.
    /// `["python3", "examples/python_follower.py"]`. It gets the arguments a Rust brain gets
    /// after these (`--swarm S --scenario FILE --clock C --vehicle V`, and the hand-over's
    /// `--successor`, `--handover-offset` when the vehicle has one), and must follow a brain's
    /// protocol (`runtime/src/brain.rs`: claim `brain.<vehicle>`, its status, reference and
    /// command for every frame). Paths: an element with a `/` that is not absolute is resolved
    /// against the folder of the scenario file when it names something there, else against
    /// the current folder (the launcher passes it absolute); an element without a `/` is passed
    /// as it is (a program without one is looked up on `PATH`, as a shell does). Must not be
    /// empty, nor its program an empty string.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub brain_command: Option<Vec<String>>,
    /// The host it flies on (its brain and its plant), one of [`Scenario::hosts`]: `echelon run
    /// --host NAME` starts the vehicles of NAME. Default: the first host.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host: Option<String>,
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
            supervision: None,
            brain_command: None,
            host: None,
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
    /// When `echelon run` restarts a process that failed, and when it gives up
    /// ([`crate::supervision`]).
    #[serde(default)]
    pub supervision: Supervision,
    /// Faults to inject, in sim time or after a condition ([`crate::faults`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultSpec>,
    /// The vehicles.
    pub vehicles: Vec<VehicleConfig>,
    /// Vehicles of the swarm that this scenario does not fly, known by name only: the leader of
    /// a follower started by hand (`follower-proc --leader lead --offset ...`), its leader's
    /// successor. A leader or successor may name one; nothing is checked of what it flies.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub external: Vec<ExternalVehicle>,
    /// The hosts of a swarm that spans machines, joined by their bridges (`echelon-bridge`):
    /// `echelon run --host NAME` on each starts that host's share of the scenario and its
    /// bridge. The first host runs the motion-capture emulator and the recorder, and gathers
    /// the summary. Empty (the default): the whole swarm flies on one host.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<HostConfig>,
}

/// One host of a swarm that spans machines ([`Scenario::hosts`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostConfig {
    /// Its name in the swarm (as a vehicle's name: letters, digits, '-' and '_').
    pub name: String,
    /// Where its bridge is reached, a Zenoh endpoint `tcp/ADDRESS:PORT` (e.g.
    /// `tcp/10.0.0.2:7447`): the other hosts' bridges connect to it.
    pub endpoint: String,
    /// Where its bridge listens, when not on `endpoint` itself (e.g. `tcp/0.0.0.0:7447`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub listen: Option<String>,
}

impl HostConfig {
    /// Where its bridge listens: `listen`, else `endpoint`.
    pub fn listen_endpoint(&self) -> &str {
        self.listen.as_deref().unwrap_or(&self.endpoint)
    }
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
            supervision: Supervision::default(),
            faults: Vec::new(),
            vehicles,
            external: Vec::new(),
            hosts: Vec::new(),
        }
    }

    /// The host `vehicle` flies on: its `host`, else the first of [`Scenario::hosts`]; `None`
    /// when the scenario names no hosts.
    pub fn host_of<'a>(&'a self, vehicle: &'a VehicleConfig) -> Option<&'a str> {
        vehicle.host.as_deref().or_else(|| self.mocap_host())
    }

    /// The host of the motion-capture emulator, the recorder and the summary: the first of
    /// [`Scenario::hosts`]; `None` when the scenario names no hosts.
    pub fn mocap_host(&self) -> Option<&str> {
        self.hosts.first().map(|h| h.name.as_str())
    }

    /// The host named `name`.
    pub fn host(&self, name: &str) -> Option<&HostConfig> {
        self.hosts.iter().find(|h| h.name == name)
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

    /// The successor named by vehicle or external vehicle `name`.
    fn successor_of(&self, name: &str) -> Option<&str> {
        match self.vehicle(name) {
            Some(v) => v.successor.as_deref(),
            None => self.external_vehicle(name)?.successor.as_deref(),
        }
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
