//! Supervision: when `echelon run` restarts a process of its swarm that failed, and when it
//! gives up on a run. The scenario's `[supervision]` table ([`Supervision`]) sets a policy for
//! every process, each field overridable per process kind (`[supervision.brain]`,
//! `[supervision.plant]`, `[supervision.mocap]`, `[supervision.recorder]`,
//! `[supervision.bridge]`) and per vehicle
//! (`supervision = { ... }` in a `[[vehicles]]` entry, for its brain and its plant):
//!
//! ```toml
//! [supervision]
//! restart = "on_failure"      # or "never"; "on-failure" is read too
//! max_restarts = 3            # per process, over the whole run
//! backoff_s = 0.5             # before the first restart; doubles with each restart
//! max_backoff_s = 8.0         # the doubling's cap
//! stall_timeout_s = 60.0      # no new frame for this long (wall time): the run is stopped
//!
//! [supervision.mocap]         # any of restart, max_restarts, backoff_s
//! restart = "never"
//!
//! [[vehicles]]
//! name = "f1"
//! supervision = { max_restarts = 10 }
//! ```
//!
//! A field is taken from the most specific place that sets it: the vehicle, then its process
//! kind, then `[supervision]` ([`Supervision::policy`]). The launcher restarts a process that
//! failed (exited with a non-zero status, or was killed by a signal the launcher did not send)
//! after [`RestartPolicy::backoff_before`], with the same arguments, as long as
//! [`RestartPolicy::allows`] another restart. This module only says what the policy is; the
//! launcher (`echelon-runtime`'s `supervisor`) applies it.

use serde::{Deserialize, Serialize};

/// Whether a failed process is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Restart {
    /// Restart it after a failure (a non-zero exit status, or a signal the launcher did not
    /// send), up to `max_restarts` times. The default.
    #[default]
    #[serde(alias = "on-failure")]
    OnFailure,
    /// Never restart it: its first failure is final.
    Never,
}

impl Restart {
    /// The name the scenario format gives it.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::OnFailure => "on_failure",
            Self::Never => "never",
        }
    }
}

/// The kinds of process the launcher starts, each with its own `[supervision.<kind>]` table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ProcessKind {
    /// A vehicle's brain (`leader-proc` or `follower-proc`): `[supervision.brain]`.
    Brain,
    /// A vehicle's airframe (`plant-proc`): `[supervision.plant]`.
    Plant,
    /// The motion-capture emulator: `[supervision.mocap]`.
    Mocap,
    /// The recorder: `[supervision.recorder]`.
    Recorder,
    /// A host's bridge (`echelon-bridge`), in a scenario that spans hosts:
    /// `[supervision.bridge]`.
    Bridge,
}

impl ProcessKind {
    /// Every kind.
    pub const ALL: [ProcessKind; 5] = [
        Self::Brain,
        Self::Plant,
        Self::Mocap,
        Self::Recorder,
        Self::Bridge,
    ];

    /// Its sub-table's name: `brain`, `plant`, `mocap`, `recorder`, `bridge`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Brain => "brain",
            Self::Plant => "plant",
            Self::Mocap => "mocap",
            Self::Recorder => "recorder",
            Self::Bridge => "bridge",
        }
    }
}

/// What a process kind or a vehicle changes of the policy; each field unset takes the value of
/// the next less specific place (the kind's table, then `[supervision]`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyOverride {
    /// Overrides [`Supervision::restart`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart: Option<Restart>,
    /// Overrides [`Supervision::max_restarts`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_restarts: Option<u32>,
    /// Overrides [`Supervision::backoff_s`], s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backoff_s: Option<f64>,
}

impl PolicyOverride {
    /// `self`'s fields where set, else `under`'s.
    fn over(self, under: RestartPolicy) -> RestartPolicy {
        RestartPolicy {
            restart: self.restart.unwrap_or(under.restart),
            max_restarts: self.max_restarts.unwrap_or(under.max_restarts),
            backoff_s: self.backoff_s.unwrap_or(under.backoff_s),
            ..under
        }
    }
}

/// The scenario's `[supervision]` table (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Supervision {
    /// Whether a failed process is restarted. Default `"on_failure"`.
    pub restart: Restart,
    /// Restarts allowed per process over the whole run; the failure after the last one is
    /// final. Default 3.
    pub max_restarts: u32,
    /// Wall time between a failure and the first restart, s; each further restart of the same
    /// process waits twice as long as the one before, up to `max_backoff_s`. At least 0.
    /// Default 0.5 (restarts after 0.5, 1 and 2 s).
    pub backoff_s: f64,
    /// The longest back-off, s. At least 0. Default 8.
    pub max_backoff_s: f64,
    /// Wall time without a new motion-capture frame after which the launcher stops the run as
    /// one that can no longer progress (exit 4), s; counted from the last new frame, once the
    /// first has come. A frozen process (SIGSTOP) holds a lockstep swarm for as long as it is
    /// frozen; this is how long the launcher waits for it. Longer than the mocap's barrier
    /// timeout (`--barrier-timeout-ms`). At least 1. Default 60.
    pub stall_timeout_s: f64,
    /// Overrides for brains (`leader-proc`, `follower-proc`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub brain: Option<PolicyOverride>,
    /// Overrides for plants (`plant-proc`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant: Option<PolicyOverride>,
    /// Overrides for the motion-capture emulator.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mocap: Option<PolicyOverride>,
    /// Overrides for the recorder.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recorder: Option<PolicyOverride>,
    /// Overrides for the bridges (`echelon-bridge`) of a scenario that spans hosts.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bridge: Option<PolicyOverride>,
}

impl Default for Supervision {
    fn default() -> Self {
        Self {
            restart: Restart::OnFailure,
            max_restarts: 3,
            backoff_s: 0.5,
            max_backoff_s: 8.0,
            stall_timeout_s: 60.0,
            brain: None,
            plant: None,
            mocap: None,
            recorder: None,
            bridge: None,
        }
    }
}

impl Supervision {
    /// The override table of process kind `kind`, if the scenario has one.
    pub fn of_kind(&self, kind: ProcessKind) -> Option<&PolicyOverride> {
        match kind {
            ProcessKind::Brain => self.brain.as_ref(),
            ProcessKind::Plant => self.plant.as_ref(),
            ProcessKind::Mocap => self.mocap.as_ref(),
            ProcessKind::Recorder => self.recorder.as_ref(),
            ProcessKind::Bridge => self.bridge.as_ref(),
        }
    }

    /// The policy of a process of kind `kind`, with its vehicle's override `vehicle` (a brain's
    /// or a plant's): each field from the vehicle, else the kind, else `[supervision]`.
    pub fn policy(&self, kind: ProcessKind, vehicle: Option<&PolicyOverride>) -> RestartPolicy {
        let base = RestartPolicy {
            restart: self.restart,
            max_restarts: self.max_restarts,
            backoff_s: self.backoff_s,
            max_backoff_s: self.max_backoff_s,
        };
        let kind = self.of_kind(kind).map_or(base, |o| o.over(base));
        vehicle.map_or(kind, |o| o.over(kind))
    }
}

/// The restart policy of one process, resolved ([`Supervision::policy`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestartPolicy {
    /// Whether it is restarted after a failure.
    pub restart: Restart,
    /// How many times, at most.
    pub max_restarts: u32,
    /// Back-off before the first restart, s.
    pub backoff_s: f64,
    /// The longest back-off, s.
    pub max_backoff_s: f64,
}

impl RestartPolicy {
    /// Whether a process already restarted `restarts` times may be restarted once more.
    pub fn allows(&self, restarts: u32) -> bool {
        self.restart == Restart::OnFailure && restarts < self.max_restarts
    }

    /// The back-off before restart number `n` (1 for the first), s:
    /// `min(backoff_s · 2^(n-1), max_backoff_s)`.
    ///
    /// ```
    /// use echelon_core::supervision::Supervision;
    /// let p = Supervision::default().policy(echelon_core::supervision::ProcessKind::Brain, None);
    /// let b: Vec<f64> = (1..=6).map(|n| p.backoff_before(n)).collect();
    /// assert_eq!(b, [0.5, 1.0, 2.0, 4.0, 8.0, 8.0]);
    /// ```
    pub fn backoff_before(&self, n: u32) -> f64 {
        let doubling = 2f64.powi(n.saturating_sub(1).min(1023) as i32);
        (self.backoff_s * doubling).min(self.max_backoff_s)
    }
}
