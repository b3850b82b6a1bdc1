//! The single-process simulator: the scenario's brains, plants and motion capture wired together
//! in one loop, with the same code and the same order per frame as the lockstep processes, so
//! that any scenario can be run without processes and the multi-process runs compared with it.
//!
//! One frame `k` at `t_k = k / rate`:
//! 1. the motion capture measures every plant's truth at `t_k` ([`crate::mocap::BodyTracker`]);
//! 2. every brain runs on frame `k`'s measurements, its leader's status of frame `k - 1` and, for
//!    leaders, the trigger (35) computed from every other brain's status of frame `k - 1`;
//! 3. every plant integrates `[t_k, t_k+1]` at the plant rate with its brain's command.
//!
//! ```
//! use echelon_core::{scenario::Scenario, sim::Simulation};
//! let scenario = Scenario::builtin("section-4").unwrap();
//! let mut sim = Simulation::from_valid(&scenario).unwrap();
//! for _ in 0..50 { sim.step(); }
//! assert_eq!(sim.frame(), 50);
//! ```

use crate::brain::{Brain, BrainInput, BrainOutput, BrainState, PeerStatus};
use crate::firmware::ActuationMode;
use crate::mocap::{BodyTracker, BodyTruth, Measurement};
use crate::plant::Plant;
use crate::scenario::{Scenario, ScenarioError, ScenarioErrorKind, ValidScenario};
use crate::summary::{SummaryBuilder, VehicleSample};

/// One vehicle in one frame of a simulation.
#[derive(Debug, Clone, Copy)]
pub struct VehicleFrame {
    /// The plant's truth at `t_k`.
    pub truth: BodyTruth,
    /// On the floor at `t_k`.
    pub on_ground: bool,
    /// What the motion capture delivered.
    pub measurement: Option<Measurement>,
    /// What the brain did.
    pub output: BrainOutput,
}

/// One frame of a simulation.
#[derive(Debug, Clone)]
pub struct FrameRecord {
    /// Frame index `k`, counted from 0 at the start of the simulation.
    pub frame: u64,
    /// `t_k = k / rate`: simulation time of the frame, s.
    pub time_s: f64,
    /// In the scenario's vehicle order.
    pub vehicles: Vec<VehicleFrame>,
}

#[derive(Debug)]
struct SimVehicle {
    brain: Brain,
    plant: Plant,
    tracker: BodyTracker,
    leader: Option<usize>,
    /// The successor of its leader, when it is not this vehicle (a hand-over's new leader).
    successor: Option<usize>,
    status: Option<PeerStatus>,
    torque_mode: bool,
}

/// The simulator.
#[derive(Debug)]
pub struct Simulation {
    scenario: Scenario,
    vehicles: Vec<SimVehicle>,
    frame: u64,
    dt_s: f64,
    substeps: u32,
    summary: SummaryBuilder,
}

/// Whether a state counts as "near its initial reference" for the trigger (35). A holding brain
/// counts too: a leader that restarts re-triggers the formation with its followers where they
/// hold, and they rejoin it (Section 2.6 with respect to its motion).
pub fn counts_as_ready(state: BrainState) -> bool {
    matches!(
        state,
        BrainState::Ready
            | BrainState::Formation
            | BrainState::Rejoin
            | BrainState::Hold
            | BrainState::Leading
    )
}

impl Simulation {
    /// Validates a scenario and builds its swarm ([`Simulation::from_valid`]).
    pub fn new(scenario: &Scenario) -> Result<Self, ScenarioError> {
        Self::from_valid(&scenario.clone().validated()?)
    }

    /// Builds a validated scenario's swarm, every vehicle at its initial state.
    pub fn from_valid(valid: &ValidScenario) -> Result<Self, ScenarioError> {
        let scenario = valid.scenario();
        let names: Vec<&str> = scenario.vehicles.iter().map(|v| v.name.as_str()).collect();
        let mut vehicles = Vec::with_capacity(names.len());
        for (i, v) in scenario.vehicles.iter().enumerate() {
            let at = |f: &str| format!("vehicles[{i}].{f}");
            let brain_config = valid.brain_config(&v.name);
            let plant_config = valid.plant_config(&v.name);
            let (Some(config), Some(plant_config)) = (brain_config, plant_config) else {
                return Err(ScenarioError::new(
                    ScenarioErrorKind::BadRole,
                    at("name"),
                    "not a flyable vehicle",
                ));
            };
            let torque_mode = config.actuation == ActuationMode::Torque;
            let brain = Brain::new(config, scenario.mocap.rate_hz).map_err(|e| {
                ScenarioError::new(ScenarioErrorKind::BadParams, at("name"), e.to_string())
            })?;
            let plant = plant_config.build().map_err(|e| {
                ScenarioError::new(ScenarioErrorKind::BadParams, at("params"), e.to_string())
            })?;
            let tracker =
                BodyTracker::new(valid.mocap_config(), scenario.seed, &v.name).map_err(|e| {
                    ScenarioError::new(
                        ScenarioErrorKind::OutOfRange,
                        format!("mocap.model.{}", e.name),
                        e.to_string(),
                    )
                })?;
            vehicles.push(SimVehicle {
                brain,
                plant,
                tracker,
                leader: v
                    .leader
                    .as_ref()
                    .and_then(|l| names.iter().position(|n| n == l)),
                successor: match scenario.handover_of(&v.name) {
                    Some(crate::handover::Handover::Rejoin { successor, .. }) => {
                        names.iter().position(|n| *n == successor)
                    }
                    _ => None,
                },
                status: None,
                torque_mode,
            });
        }
        Ok(Self {
            scenario: scenario.clone(),
            vehicles,
            frame: 0,
            dt_s: 1.0 / scenario.mocap.rate_hz,
            substeps: scenario.plant_substeps(),
            summary: SummaryBuilder::for_scenario(scenario),
        })
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Frames run so far.
    pub fn frame(&self) -> u64 {
        self.frame
    }

    /// The summary so far.
    pub fn summary(&self) -> &SummaryBuilder {
        &self.summary
    }

    /// The plant of vehicle `i` (for tests).
    pub fn plant(&self, i: usize) -> &Plant {
        &self.vehicles[i].plant
    }

    /// Runs one frame (module doc).
    pub fn step(&mut self) -> FrameRecord {
        let k = self.frame;
        let t = k as f64 * self.dt_s;
        let truths: Vec<(BodyTruth, bool)> = self
            .vehicles
            .iter()
            .map(|v| (v.plant.truth(), v.plant.quad.state.on_ground))
            .collect();
        let measurements: Vec<Option<Measurement>> = self
            .vehicles
            .iter_mut()
            .zip(&truths)
            .map(|(v, (truth, _))| v.tracker.measure(k, t, truth))
            .collect();
        let statuses: Vec<Option<PeerStatus>> = self.vehicles.iter().map(|v| v.status).collect();
        let mut records = Vec::with_capacity(self.vehicles.len());
        for (i, v) in self.vehicles.iter_mut().enumerate() {
            let swarm_ready = statuses
                .iter()
                .enumerate()
                .all(|(j, s)| j == i || s.is_some_and(|s| counts_as_ready(s.state)));
            let input = BrainInput {
                frame: k,
                time_s: t,
                dt_s: self.dt_s,
                own: measurements[i].as_ref(),
                gyro_radps: v.torque_mode.then_some(truths[i].0.angular_velocity_radps),
                leader: v.leader.and_then(|j| measurements[j].as_ref()),
                leader_status: v.leader.and_then(|j| statuses[j].as_ref()),
                successor: v.successor.and_then(|j| measurements[j].as_ref()),
                successor_status: v.successor.and_then(|j| statuses[j].as_ref()),
                swarm_ready,
            };
            let output = v.brain.step(&input);
            v.status = Some(output.status.as_peer(k));
            v.plant.command(output.command);
            v.plant.advance(self.dt_s, self.substeps);
            records.push(VehicleFrame {
                truth: truths[i].0,
                on_ground: truths[i].1,
                measurement: measurements[i],
                output,
            });
        }
        let samples: Vec<Option<VehicleSample>> = records
            .iter()
            .map(|r| {
                Some(VehicleSample {
                    position_m: r.truth.position_m,
                    on_ground: r.on_ground,
                    virtual_heading_rad: r.output.generator.map(|g| g.vehicle.heading_rad),
                    tracking_error_m: r
                        .output
                        .tracking
                        .map(|_| (r.truth.position_m - r.output.reference.position).norm()),
                    formation_started: r.output.status.formation_started,
                    state: r.output.status.state.as_str(),
                    formation_error_m: Some(r.output.status.formation_error_m),
                })
            })
            .collect();
        self.summary.add_frame(t, &samples);
        self.frame += 1;
        FrameRecord {
            frame: k,
            time_s: t,
            vehicles: records,
        }
    }

    /// Runs `duration_s` of sim time, calling `on_frame` for every frame.
    pub fn run(&mut self, duration_s: f64, mut on_frame: impl FnMut(&FrameRecord)) {
        let frames = (duration_s / self.dt_s).round() as u64;
        for _ in 0..frames {
            let r = self.step();
            on_frame(&r);
        }
    }
}
