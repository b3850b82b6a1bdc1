//! [`ScenarioError`]: where a scenario is wrong (file or flag, field), why, and which check
//! refused it ([`ScenarioErrorKind`], what tests match), with the refusing check's own error as
//! its `source()`.

use std::path::PathBuf;
use std::sync::Arc;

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
    /// Airframe parameters refused by [`crate::quadrotor::QuadrotorParams::validate`].
    BadParams,
    /// Tracking or generator gains refused by their own checks.
    BadGains,
    /// An estimator that cannot be built at the mocap rate.
    BadEstimator,
    /// Hold limits refused by [`crate::hold::HoldLimits::validate`].
    BadHold,
    /// A `[[faults]]` entry that does not hold together: both or neither of `at_s` and `after`,
    /// a field its action does not take (a restart of something never killed), a target of
    /// the wrong kind for its action, a malformed range.
    BadFault,
    /// A fault's target names no vehicle of the scenario.
    UnknownTarget,
    /// A fault (or its restart, or its end) at or after the end of the flight.
    PastEnd,
    /// A vehicle's `brain_command` that cannot be started: empty, an empty program, a NUL byte.
    BadCommand,
    /// A vehicle's `host` that names no host of `[[hosts]]`.
    UnknownHost,
    /// A host's `endpoint` or `listen` that is not `tcp/ADDRESS:PORT`.
    BadEndpoint,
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

/// An error of `kind` at `field` (no file, no flag): the short form the checks use.
pub(super) fn err(
    kind: ScenarioErrorKind,
    field: impl Into<String>,
    message: impl Into<String>,
) -> ScenarioError {
    ScenarioError::new(kind, field, message)
}
