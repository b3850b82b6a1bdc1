//! A follower's observation of its leader: the leader's motion estimated from its poses (or
//! measured, Section 3.3), the count of frames without a tracked pose, whether its status is fresh
//! and healthy, and for how many frames the leader has been healthy.

use super::config::BrainConfig;
use super::io::PeerStatus;
use crate::brain_state::BrainState;
use crate::estimator::LeaderEstimator;
use crate::generator::LeaderMotion;
use crate::mocap::Measurement;

/// The `leader_missing_frames` of a leader never seen: far beyond any threshold, without
/// overflowing when counted on.
const NEVER_SEEN_FRAMES: u32 = u32::MAX / 2;

/// What a follower tracks of its leader.
#[derive(Debug)]
pub(super) struct LeaderTrack {
    estimator: Box<dyn LeaderEstimator>,
    /// Consecutive frames without a tracked leader pose.
    missing_frames: u32,
    /// Consecutive frames of a healthy leader.
    healthy_frames: u32,
    /// The latest estimate of the leader's motion.
    last_estimate: Option<LeaderMotion>,
    /// Time of the measurement `last_estimate` was made from, s.
    last_estimate_time_s: f64,
}

impl LeaderTrack {
    /// A leader not seen yet.
    pub(super) fn new(estimator: Box<dyn LeaderEstimator>) -> Self {
        Self {
            estimator,
            missing_frames: NEVER_SEEN_FRAMES,
            healthy_frames: 0,
            last_estimate: None,
            last_estimate_time_s: 0.0,
        }
    }

    /// Takes this frame's leader pose (`None`: not tracked) and status; returns whether the
    /// leader is healthy: a tracked pose within `leader_lost_frames` frames and a status at
    /// most `status_stale_frames` old that is neither `Failed` nor `Landing`. A leader lost for
    /// twice `leader_lost_frames` has a stale history: its estimator forgets it, so that the
    /// estimate after its return is not built on old samples.
    pub(super) fn observe(
        &mut self,
        pose: Option<&Measurement>,
        status: Option<&PeerStatus>,
        frame: u64,
        config: &BrainConfig,
    ) -> bool {
        match pose {
            Some(m) => {
                self.missing_frames = 0;
                let estimate = self.estimator.update(m.time_s, &m.position_m);
                let motion = match (m.velocity_mps, m.acceleration_mps2) {
                    // Section 3.3: the leader's state is measured, noise and all.
                    (Some(v), Some(a)) => Some(LeaderMotion {
                        position_m: m.position_m,
                        velocity_mps: v,
                        acceleration_mps2: a,
                    }),
                    // Section 4: positions only; the rest is estimated.
                    _ => estimate.map(|e| LeaderMotion {
                        position_m: e.position_m,
                        velocity_mps: e.velocity_mps,
                        acceleration_mps2: e.acceleration_mps2,
                    }),
                };
                if let Some(motion) = motion {
                    self.last_estimate = Some(motion);
                    self.last_estimate_time_s = m.time_s;
                }
            }
            None => self.missing_frames = self.missing_frames.saturating_add(1),
        }
        let status_fresh = status.is_some_and(|s| {
            s.frame + u64::from(config.status_stale_frames) >= frame
                && !matches!(s.state, BrainState::Failed | BrainState::Landing)
        });
        let ok = self.missing_frames < config.leader_lost_frames && status_fresh;
        if ok && (self.estimator.is_ready() || self.last_estimate.is_some()) {
            self.healthy_frames = self.healthy_frames.saturating_add(1);
        } else {
            self.healthy_frames = 0;
        }
        if !ok && self.missing_frames == config.leader_lost_frames.saturating_mul(2) {
            self.estimator.reset();
        }
        ok
    }

    /// Consecutive frames of a healthy leader.
    pub(super) fn healthy_frames(&self) -> u32 {
        self.healthy_frames
    }

    /// Consecutive frames without a tracked leader pose.
    pub(super) fn missing_frames(&self) -> u32 {
        self.missing_frames
    }

    /// The latest estimate, as made, with the time of its measurement, s.
    pub(super) fn last_estimate(&self) -> Option<(LeaderMotion, f64)> {
        self.last_estimate.map(|e| (e, self.last_estimate_time_s))
    }

    /// The latest estimate extrapolated at constant acceleration from its own time stamp to
    /// `time_s` (in a dropout's frames); an estimate of this frame is returned as made.
    pub(super) fn estimate_at(&self, time_s: f64) -> Option<LeaderMotion> {
        self.last_estimate.map(|e| {
            let age_s = time_s - self.last_estimate_time_s;
            if age_s > 0.0 {
                e.extrapolated(age_s)
            } else {
                e
            }
        })
    }

    /// Forgets the leader (a follower turning to another one): a new estimator history, no
    /// estimate, never seen, not healthy.
    pub(super) fn forget(&mut self) {
        self.estimator.reset();
        self.last_estimate = None;
        self.missing_frames = NEVER_SEEN_FRAMES;
        self.healthy_frames = 0;
    }
}
