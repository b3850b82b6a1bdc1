//! Leader hand-over: what a formation does when a leader is lost for good and the scenario named
//! a **successor**, one of that leader's direct followers.
//!
//! - The successor `S` does not hold when its leader `L` is lost (the same detection that makes a
//!   follower hold: no tracked pose for `leader_lost_frames` frames, or `L`'s status stale or
//!   failing). It becomes a leader (state `Leading`) that flies on along `L`'s last observed
//!   motion: its generator keeps running, on a virtual leader dead-reckoned from `L`'s last
//!   estimated state ([`DeadReckonedLeader`]), so its reference stays continuous.
//! - Every other direct follower `F` of `L` holds (within 3 frames, as without a successor),
//!   switches its leader to `S` (its pose and status), and once `S` reports `Leading` and has been
//!   healthy for `rejoin_frames` frames, rejoins it through the initialisation of Section 2.6 with
//!   respect to `S`'s current motion, at the hand-over offset ([`handover_offset`]).
//! - `S`'s own followers, and every follower further down, are unaffected.
//! - A restarted `L` is not re-adopted: the hand-over is final for the run.
//!
//! **Hand-over offset.** `F` had `d_F = [d_x d_y d_z]` to `L` and `S` had `d_S`; with the
//! virtual vehicles of (7) at zero error, `p_L = p_F + R d_F = p_S + R d_S`, so `S` is seen from
//! `F` at `d_F - d_S`. Siblings side by side have `d_x = d_x,S`, and `d_x = 0` makes Γ (15)
//! singular, so when `|d_x - d_x,S| <` [`HANDOVER_MIN_DX_M`] the follower keeps its own `d_x` and
//! drops back by it behind `S`: `[d_x, d_y - d_y,S, d_z - d_z,S]`. A scenario may name the offset
//! explicitly (`handover = { d_x = .., d_y = .., d_z = .. }`).
//!
//! ```
//! use echelon_core::generator::FormationOffset;
//! use echelon_core::handover::handover_offset;
//! let f2 = FormationOffset { dx_m: 0.35, dy_m: -0.35, dz_m: -0.3 };
//! let f1 = FormationOffset { dx_m: 0.35, dy_m: 0.35, dz_m: -0.3 };
//! let d = handover_offset(&f2, &f1);
//! assert_eq!((d.dx_m, d.dy_m, d.dz_m), (0.35, -0.7, 0.0));
//! ```

use crate::generator::{FormationOffset, LeaderMotion};
use nalgebra::{Vector2, Vector3};

/// Below this `|d_x - d_x,S|`, m, a hand-over offset keeps the follower's own `d_x` (module doc).
pub const HANDOVER_MIN_DX_M: f64 = 0.1;

/// The dead-reckoned leader's yaw-rate bound, rad/s: a noisy acceleration estimate of a leader
/// that hardly moves must not spin the formation.
pub const MAX_DEAD_RECKONING_YAW_RATE_RADPS: f64 = 1.0;

/// Below this horizontal speed, m/s, the dead-reckoned leader does not turn.
const MIN_TURNING_SPEED_MPS: f64 = 0.05;

/// A follower's part in a hand-over.
#[derive(Debug, Clone, PartialEq)]
pub enum Handover {
    /// This follower is its leader's successor: it leads when the leader is lost.
    Successor,
    /// When the leader is lost, follow `successor` at `offset`.
    Rejoin {
        /// The successor's name.
        successor: String,
        /// `d` to the successor (module doc).
        offset: FormationOffset,
    },
}

/// The offset of `F` to the successor `S` after a hand-over, from `d_F` and `d_S` to the lost
/// leader (module doc).
pub fn handover_offset(follower: &FormationOffset, successor: &FormationOffset) -> FormationOffset {
    let dx = follower.dx_m - successor.dx_m;
    FormationOffset {
        dx_m: if dx.abs() >= HANDOVER_MIN_DX_M {
            dx
        } else {
            follower.dx_m
        },
        dy_m: follower.dy_m - successor.dy_m,
        dz_m: follower.dz_m - successor.dz_m,
    }
}

/// A leader flown on from its last estimated state: constant horizontal speed `V`, constant yaw
/// rate `ω`, constant climb rate `v_z` (a unicycle, the leader-side counterpart of (3)-(4)).
///
/// ```text
/// ψ(t)   = ψ₀ + ω t
/// p(t)   = p₀ + (V/ω) [sin ψ(t) - sin ψ₀,  cos ψ₀ - cos ψ(t)]ᵀ    (V t [cos ψ₀, sin ψ₀]ᵀ if ω = 0)
/// ṗ(t)   = V [cos ψ, sin ψ]ᵀ,   p̈(t) = V ω [-sin ψ, cos ψ]ᵀ
/// z(t)   = z₀ + v_z t
/// ```
///
/// with `ψ₀` the heading of the last estimated velocity, `V` its horizontal norm and
/// `ω = (v × a)_z / V²` from the last estimated acceleration (its tangential part, a change of
/// speed, is dropped), bounded by [`MAX_DEAD_RECKONING_YAW_RATE_RADPS`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadReckonedLeader {
    t0_s: f64,
    position_m: Vector3<f64>,
    heading_rad: f64,
    speed_mps: f64,
    yaw_rate_radps: f64,
    climb_mps: f64,
}

impl DeadReckonedLeader {
    /// From the leader's motion `last` estimated at time `t0_s`.
    pub fn new(last: &LeaderMotion, t0_s: f64) -> Self {
        let v = last.velocity_mps.xy();
        let a = last.acceleration_mps2.xy();
        let speed = v.norm();
        let (heading, yaw_rate) = if speed > MIN_TURNING_SPEED_MPS {
            let w = (v.x * a.y - v.y * a.x) / (speed * speed);
            (
                v.y.atan2(v.x),
                w.clamp(
                    -MAX_DEAD_RECKONING_YAW_RATE_RADPS,
                    MAX_DEAD_RECKONING_YAW_RATE_RADPS,
                ),
            )
        } else {
            (v.y.atan2(v.x), 0.0)
        };
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        Self {
            t0_s,
            position_m: last.position_m,
            heading_rad: finite(heading),
            speed_mps: finite(speed),
            yaw_rate_radps: finite(yaw_rate),
            climb_mps: finite(last.velocity_mps.z),
        }
    }

    /// `V`, m/s.
    pub fn speed_mps(&self) -> f64 {
        self.speed_mps
    }

    /// `ω`, rad/s.
    pub fn yaw_rate_radps(&self) -> f64 {
        self.yaw_rate_radps
    }

    /// The heading at time `t_s`, rad.
    pub fn heading_rad(&self, t_s: f64) -> f64 {
        self.heading_rad + self.yaw_rate_radps * (t_s - self.t0_s)
    }

    /// The virtual leader's motion at time `t_s`.
    pub fn motion_at(&self, t_s: f64) -> LeaderMotion {
        let t = t_s - self.t0_s;
        let (v, w, psi0) = (self.speed_mps, self.yaw_rate_radps, self.heading_rad);
        let psi = psi0 + w * t;
        let (s, c) = psi.sin_cos();
        let (s0, c0) = psi0.sin_cos();
        let dxy = if (w * t).abs() > 1e-9 {
            Vector2::new(s - s0, c0 - c) * (v / w)
        } else {
            Vector2::new(c0, s0) * (v * t)
        };
        LeaderMotion {
            position_m: self.position_m + Vector3::new(dxy.x, dxy.y, self.climb_mps * t),
            velocity_mps: Vector3::new(v * c, v * s, self.climb_mps),
            acceleration_mps2: Vector3::new(-v * w * s, v * w * c, 0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motion(v: [f64; 3], a: [f64; 3]) -> LeaderMotion {
        LeaderMotion {
            position_m: Vector3::new(1.0, 2.0, -1.5),
            velocity_mps: Vector3::from(v),
            acceleration_mps2: Vector3::from(a),
        }
    }

    #[test]
    fn starts_at_the_last_estimate() {
        let l = motion([0.3, 0.4, -0.05], [-0.08, 0.06, 0.0]);
        let d = DeadReckonedLeader::new(&l, 7.0);
        let m = d.motion_at(7.0);
        assert!((m.position_m - l.position_m).norm() < 1e-12);
        assert!((m.velocity_mps - l.velocity_mps).norm() < 1e-12);
        // The acceleration is perpendicular to v here: kept whole.
        assert!((m.acceleration_mps2 - l.acceleration_mps2).norm() < 1e-12);
    }

    #[test]
    fn a_straight_line_at_constant_speed_and_climb() {
        let d = DeadReckonedLeader::new(&motion([0.5, 0.0, -0.1], [0.2, 0.0, 0.0]), 0.0);
        assert_eq!(d.yaw_rate_radps(), 0.0);
        let m = d.motion_at(4.0);
        assert!((m.position_m - Vector3::new(3.0, 2.0, -1.9)).norm() < 1e-12);
        assert!((m.velocity_mps - Vector3::new(0.5, 0.0, -0.1)).norm() < 1e-12);
        assert!(m.acceleration_mps2.norm() < 1e-12);
    }

    #[test]
    fn a_turn_is_a_circle_of_radius_v_over_omega() {
        // v = 0.5 m/s north, a = 0.125 m/s² east: ω = 0.25 rad/s, radius 2 m, centre 2 m east.
        let d = DeadReckonedLeader::new(&motion([0.5, 0.0, 0.0], [0.0, 0.125, 0.0]), 0.0);
        assert!((d.yaw_rate_radps() - 0.25).abs() < 1e-12);
        let centre = Vector2::new(1.0, 4.0);
        for i in 0..50 {
            let t = i as f64 * 0.7;
            let m = d.motion_at(t);
            assert!(((m.position_m.xy() - centre).norm() - 2.0).abs() < 1e-9);
            assert!((m.velocity_mps.xy().norm() - 0.5).abs() < 1e-12);
            // ṗ is the derivative of p.
            let e = 1e-6;
            let fd = (d.motion_at(t + e).position_m - d.motion_at(t - e).position_m) / (2.0 * e);
            assert!((fd - m.velocity_mps).norm() < 1e-8);
            let fa =
                (d.motion_at(t + e).velocity_mps - d.motion_at(t - e).velocity_mps) / (2.0 * e);
            assert!((fa - m.acceleration_mps2).norm() < 1e-8);
        }
        // Half a turn later it flies south, 4 m east of the start.
        let half = d.motion_at(std::f64::consts::PI / 0.25);
        assert!((half.position_m.xy() - Vector2::new(1.0, 6.0)).norm() < 1e-9);
        assert!(half.velocity_mps.x < -0.499);
    }

    #[test]
    fn a_leader_at_rest_stays_put_and_the_yaw_rate_is_bounded() {
        let d = DeadReckonedLeader::new(&motion([0.0, 0.0, 0.0], [0.3, 0.3, 0.0]), 0.0);
        assert_eq!(d.motion_at(10.0).position_m, Vector3::new(1.0, 2.0, -1.5));
        let d = DeadReckonedLeader::new(&motion([0.06, 0.0, 0.0], [0.0, 5.0, 0.0]), 0.0);
        assert_eq!(d.yaw_rate_radps(), MAX_DEAD_RECKONING_YAW_RATE_RADPS);
        let d = DeadReckonedLeader::new(&motion([f64::NAN, 0.0, 0.0], [0.0; 3]), 0.0);
        assert!(d.motion_at(1.0).is_finite());
    }

    #[test]
    fn offsets_after_a_hand_over() {
        let s = FormationOffset {
            dx_m: 0.5,
            dy_m: 1.0,
            dz_m: 0.0,
        };
        // Side by side: keeps its d_x.
        let f = FormationOffset {
            dx_m: 0.5,
            dy_m: -1.0,
            dz_m: 0.0,
        };
        let d = handover_offset(&f, &s);
        assert_eq!((d.dx_m, d.dy_m, d.dz_m), (0.5, -2.0, 0.0));
        // Behind the successor: the difference.
        let f = FormationOffset {
            dx_m: 1.2,
            dy_m: 0.0,
            dz_m: -0.3,
        };
        let d = handover_offset(&f, &s);
        assert!((d.dx_m - 0.7).abs() < 1e-12 && (d.dy_m + 1.0).abs() < 1e-12);
        assert!((d.dz_m + 0.3).abs() < 1e-12);
    }
}
