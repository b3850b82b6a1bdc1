//! A leader's part of the brain: it hovers at its path's start until the trigger (35)
//! ([`super::transition::leader`]), then flies the path (Section 3.2 tracks it). Its status
//! announces where its reference starts and the heading of its first motion, `ψ_L(0)` of
//! Section 2.6, from which its followers initialise.

use super::io::BrainStatus;
use super::transition::{self, LeaderFrame, Limits};
use crate::brain_state::BrainState;
use crate::paths::{PathSample, ReferencePath};
use crate::quadrotor::QuadrotorState;
use nalgebra::Vector3;

/// How far ahead [`first_motion_heading_rad`] looks for a path's first horizontal motion, s.
const FIRST_MOTION_HORIZON_S: f64 = 3600.0;
/// The step of that look-ahead, s.
const FIRST_MOTION_STEP_S: f64 = 0.01;

/// The heading of a horizontal velocity, rad; `None` when it hardly moves.
pub(super) fn heading_of(v: &Vector3<f64>) -> Option<f64> {
    (v.xy().norm() > 1e-6).then(|| v.y.atan2(v.x))
}

/// The heading of a path's first horizontal motion, rad: `ψ_L(0)` of Section 2.6, so that
/// `ψ_r(0) = 0` also for a path that starts at rest (waypoints). The path is sampled from `t = 0`
/// (within one period, at most [`FIRST_MOTION_HORIZON_S`]) until it moves; a path that never
/// moves horizontally (hover) gives 0.
pub(super) fn first_motion_heading_rad(path: &dyn ReferencePath) -> f64 {
    let horizon_s = path
        .period_s()
        .map_or(FIRST_MOTION_HORIZON_S, |p| p.min(FIRST_MOTION_HORIZON_S));
    let steps = (horizon_s / FIRST_MOTION_STEP_S).ceil() as u32;
    (0..=steps)
        .find_map(|i| heading_of(&path.sample(f64::from(i) * FIRST_MOTION_STEP_S).velocity))
        .unwrap_or(0.0)
}

/// A leader's path and where it stands on it.
#[derive(Debug)]
pub(super) struct LeaderBrain {
    path: Box<dyn ReferencePath>,
    /// The path at `t = 0`.
    start: PathSample,
    /// [`first_motion_heading_rad`] of the path.
    start_heading_rad: f64,
    /// Frame time at which the path started, s.
    path_t0_s: Option<f64>,
}

impl LeaderBrain {
    /// A leader of `path`, not started.
    pub(super) fn new(path: Box<dyn ReferencePath>) -> Self {
        let start = path.sample(0.0);
        let start_heading_rad = first_motion_heading_rad(path.as_ref());
        Self {
            path,
            start,
            start_heading_rad,
            path_t0_s: None,
        }
    }

    /// Its path has started.
    pub(super) fn path_started(&self) -> bool {
        self.path_t0_s.is_some()
    }

    /// `‖p - p_d(t)‖` from `position_m` to where the path's reference is at frame time
    /// `time_s`, m (to the path's start before it starts).
    pub(super) fn path_error_m(&self, position_m: &Vector3<f64>, time_s: f64) -> f64 {
        let reference = match self.path_t0_s {
            Some(t0) => self.path.sample(time_s - t0).position,
            None => self.start.position,
        };
        (position_m - reference).norm()
    }

    /// Starts the path over: it flies to the path's start and waits for the trigger (35), as a
    /// restarted leader brain does ([`super::transition::recovered_state`]).
    pub(super) fn restart_path(&mut self) {
        self.path_t0_s = None;
    }

    /// One frame at `time_s`: the transition (the trigger (35)), the status and the reference
    /// (`None` before the path starts without its own pose).
    pub(super) fn step(
        &mut self,
        state: &mut BrainState,
        time_s: f64,
        own_state: Option<&QuadrotorState>,
        swarm_ready: bool,
        limits: &Limits,
        status: &mut BrainStatus,
    ) -> Option<PathSample> {
        status.start_position_m = Some(self.start.position);
        status.start_heading_rad = self.start_heading_rad;
        status.heading_rad = self.start_heading_rad;
        let start_error_m = own_state.map(|s| (s.position_m - self.start.position).norm());
        if let Some(e) = start_error_m {
            status.start_error_m = e;
        }
        let decision = transition::leader(
            *state,
            &LeaderFrame {
                start_error_m,
                path_started: self.path_started(),
                swarm_ready,
            },
            limits,
        );
        let reference = match self.path_t0_s {
            None => {
                if decision.start_path {
                    self.path_t0_s = Some(time_s);
                }
                own_state.map(|_| PathSample::at_rest(self.start.position))
            }
            Some(t0) => {
                let sample = self.path.sample(time_s - t0);
                status.heading_rad = heading_of(&sample.velocity).unwrap_or(self.start_heading_rad);
                Some(sample)
            }
        };
        *state = decision.state;
        status.formation_started = self.path_started();
        reference
    }
}
