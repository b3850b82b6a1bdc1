//! [`ValidScenario`]: a scenario that passed every check of [`Scenario::validate`], and the only
//! source of the configurations a brain, a plant and the motion capture are built from.

use super::{Scenario, ScenarioError};
use crate::brain::{BrainConfig, Role};
use crate::generator::FormationOffset;
use crate::mocap::MocapConfig;
use crate::plant::PlantConfig;
use crate::quadrotor::QuadrotorState;
use crate::supervision::{ProcessKind, RestartPolicy};
use nalgebra::Vector3;

/// A validated scenario. Made only by [`Scenario::validated`] (or
/// [`Scenario::validated_swarm`]), read through [`ValidScenario::scenario`] (or `Deref`); to
/// change it, [`ValidScenario::edit`] validates again.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidScenario {
    scenario: Scenario,
    warnings: Vec<String>,
}

impl ValidScenario {
    /// Only validation makes one.
    pub(super) fn new(scenario: Scenario, warnings: Vec<String>) -> Self {
        Self { scenario, warnings }
    }

    /// The scenario's faults, validated ([`crate::faults`]); a range not drawn yet
    /// ([`Scenario::draw_faults`]) gives its lower end.
    pub fn faults(&self) -> Vec<crate::faults::Fault> {
        self.scenario.resolved_faults()
    }

    /// The scenario, read-only.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The warnings of validation (the no-inversion bound (31)): not errors.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The scenario, to edit and validate again.
    pub fn into_scenario(self) -> Scenario {
        self.scenario
    }

    /// The scenario changed by `edit`, validated again.
    pub fn edit(self, edit: impl FnOnce(&mut Scenario)) -> Result<Self, ScenarioError> {
        let mut s = self.scenario;
        edit(&mut s);
        s.validated()
    }

    /// The brain of vehicle `vehicle`, or `None` if the scenario has no such vehicle: the one
    /// place a [`BrainConfig`] is assembled.
    pub fn brain_config(&self, vehicle: &str) -> Option<BrainConfig> {
        let s = &self.scenario;
        let v = s.vehicle(vehicle)?;
        let settings = s.settings_of(v);
        // Validation guarantees a leader a path, a follower a leader and an offset.
        let role = match (&v.path, &v.leader, v.offset_m) {
            (Some(path), _, _) => Role::Leader { path: path.clone() },
            (None, Some(leader), Some(d)) => Role::Follower {
                leader: leader.clone(),
                offset: FormationOffset::from(d),
                generator: settings.generator,
                estimator: settings.estimator.clone(),
                handover: s.handover_of(vehicle),
            },
            _ => return None,
        };
        let f = &s.formation;
        Some(BrainConfig {
            name: v.name.clone(),
            role,
            params: settings.params,
            tracking: settings.tracking,
            actuation: settings.actuation,
            own_state: settings.own_state,
            measurement: s.mocap.model,
            trigger_e_max_m: f.trigger_e_max_m,
            leader_lost_frames: f.leader_lost_frames,
            status_stale_frames: f.status_stale_frames,
            rejoin_frames: f.rejoin_frames,
            own_lost_frames: f.own_lost_frames,
            path_resume_max_m: f.path_resume_max_m,
            hold: f.hold,
        })
    }

    /// The airframe of vehicle `vehicle`, or `None` if the scenario has no such vehicle. It
    /// starts at rest on the floor when it is there and level, else in the air.
    pub fn plant_config(&self, vehicle: &str) -> Option<PlantConfig> {
        let s = &self.scenario;
        let v = s.vehicle(vehicle)?;
        let settings = s.settings_of(v);
        let [r, p, y] = v.initial_attitude_rpy_rad;
        let pos = Vector3::from(v.initial_position_m);
        let initial = if pos.z >= 0.0 && r == 0.0 && p == 0.0 {
            QuadrotorState::at_rest_on_floor(pos, y)
        } else {
            QuadrotorState::in_air(pos, r, p, y)
        };
        Some(PlantConfig {
            params: settings.params,
            failsafe: settings.failsafe,
            initial,
            plant_rate_hz: s.plant_rate_hz,
            mocap_rate_hz: s.mocap.rate_hz,
        })
    }

    /// The restart policy of a process of kind `kind`, of vehicle `vehicle` for a brain or a
    /// plant ([`crate::supervision::Supervision::policy`]; a vehicle the scenario does not have
    /// takes its kind's policy).
    pub fn restart_policy(&self, kind: ProcessKind, vehicle: Option<&str>) -> RestartPolicy {
        let s = &self.scenario;
        let over = vehicle
            .and_then(|v| s.vehicle(v))
            .and_then(|v| v.supervision.as_ref());
        s.supervision.policy(kind, over)
    }

    /// The motion capture (its noise streams are seeded with [`Scenario::seed`]).
    pub fn mocap_config(&self) -> MocapConfig {
        self.scenario.mocap
    }
}

impl std::ops::Deref for ValidScenario {
    type Target = Scenario;
    fn deref(&self) -> &Scenario {
        &self.scenario
    }
}

impl AsRef<Scenario> for ValidScenario {
    fn as_ref(&self) -> &Scenario {
        &self.scenario
    }
}
