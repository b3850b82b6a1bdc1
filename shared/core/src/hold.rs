//! The shaped hold: the braking reference a brain flies when it has lost its leader (the `Hold`
//! state of [`crate::brain`]).
//!
//! At hold entry (time `t₀`) the vehicle is at `p₀` with velocity `v₀` and acceleration `a₀`.
//! The reference is the quintic, per axis,
//!
//! ```text
//! p_d(t) = c₀ + c₁ τ + c₂ τ² + c₃ τ³ + c₄ τ⁴ + c₅ τ⁵,   τ = t - t₀ ∈ [0, T]
//! p_d(0) = p₀,  ṗ_d(0) = v₀,  p̈_d(0) = a₀            (continuous with the vehicle at entry)
//! p_d(T) = p_s, ṗ_d(T) = 0,   p̈_d(T) = 0              (at rest at the stopping point)
//! p_s    = p₀ + v₀ T/2 + a₀ T²/12
//! ```
//!
//! and `p_d(t) = p_s` at rest after `T`. With this `p_s` the quintic's τ⁵ term vanishes and the
//! velocity is the cubic Hermite blend `v₀ h₀₀(τ/T) + T a₀ h₁₀(τ/T)` (the smoothstep from `v₀` to
//! rest when `a₀ = 0`): it never reverses, so the vehicle brakes along its motion and stops
//! `v₀ T/2` ahead, i.e. at `p₀ + v₀‖v₀‖/(2 ā)` with `ā = ‖v₀‖/T` the mean deceleration.
//! The duration `T` is the shortest, from `1.5 ‖v₀‖ / a_max` (the smoothstep's peak
//! deceleration is 1.5 times its mean) up, for which the sampled `‖p̈_d‖ ≤ a_max` and
//! `‖p⃛_d‖ ≤ j_max` ([`HoldLimits`]); an entry acceleration above `a_max` is scaled down to it
//! (the only case where the reference's acceleration jumps at entry).
//!
//! The tracking controller of Section 3.2 needs the reference up to its 4th derivative (Theorem 4
//! asks `p_d ∈ C⁴`): [`HoldProfile::sample`] gives all of them analytically. The paper itself
//! has no hold; before this module the hold was a fixed point at `p₀`, which the saturated law
//! (49) reached by decelerating at whatever `σ` allowed and then flying back to `p₀`.
//!
//! ```
//! use echelon_core::hold::{HoldLimits, HoldProfile};
//! use nalgebra::Vector3;
//! let limits = HoldLimits::default();
//! let h = HoldProfile::braking(
//!     Vector3::new(0.0, 0.0, -1.5),
//!     Vector3::new(0.5, 0.0, 0.0),
//!     Vector3::zeros(),
//!     &limits,
//!     10.0,
//! );
//! let end = h.sample(10.0 + h.duration_s() + 1.0);
//! assert_eq!(end.velocity, Vector3::zeros());
//! assert!((end.position.x - 0.5 * h.duration_s() / 2.0).abs() < 1e-12);
//! ```

use crate::paths::PathSample;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Bounds of the braking reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HoldLimits {
    /// `a_max`: largest reference acceleration, m/s². Default 1.0 (a 0.5 m/s follower stops in
    /// 0.75 s, 0.19 m on).
    pub max_deceleration_mps2: f64,
    /// `j_max`: largest reference jerk, m/s³. Default 6.0.
    pub max_jerk_mps3: f64,
}

impl Default for HoldLimits {
    fn default() -> Self {
        Self {
            max_deceleration_mps2: 1.0,
            max_jerk_mps3: 6.0,
        }
    }
}

impl HoldLimits {
    /// Both bounds finite and positive.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("max_deceleration_mps2", self.max_deceleration_mps2),
            ("max_jerk_mps3", self.max_jerk_mps3),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be finite and > 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// The shortest braking duration, s: a vehicle nearly at rest still settles smoothly.
const MIN_DURATION_S: f64 = 0.2;
/// Samples per profile for the bound check.
const CHECK_SAMPLES: usize = 200;

/// One braking reference (module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldProfile {
    t0_s: f64,
    duration_s: f64,
    /// `c₀ … c₅`, NED, m/sᵏ.
    c: [Vector3<f64>; 6],
}

impl HoldProfile {
    /// The braking reference from `p₀`, `v₀`, `a₀` (NED, m, m/s, m/s²) at time `t0_s`.
    /// Non-finite inputs are taken as zero (velocity, acceleration) so that the result is always
    /// finite when `p0_m` is.
    pub fn braking(
        p0_m: Vector3<f64>,
        v0_mps: Vector3<f64>,
        a0_mps2: Vector3<f64>,
        limits: &HoldLimits,
        t0_s: f64,
    ) -> Self {
        let finite_or_zero = |v: Vector3<f64>| {
            if v.iter().all(|x| x.is_finite()) {
                v
            } else {
                Vector3::zeros()
            }
        };
        let v0 = finite_or_zero(v0_mps);
        let mut a0 = finite_or_zero(a0_mps2);
        let a_max = limits.max_deceleration_mps2;
        let j_max = limits.max_jerk_mps3;
        if a0.norm() > a_max {
            a0 *= a_max / a0.norm();
        }
        let speed = v0.norm();
        // Smoothstep bounds: peak |a| = 1.5 |v0| / T, peak |j| = 6 |v0| / T².
        let mut t = (1.5 * speed / a_max)
            .max((6.0 * speed / j_max).sqrt())
            .max(MIN_DURATION_S);
        let mut profile = Self::through(p0_m, v0, a0, t, t0_s);
        for _ in 0..200 {
            let (a_peak, j_peak) = profile.peaks();
            if a_peak <= a_max * (1.0 + 1e-9) && j_peak <= j_max * (1.0 + 1e-9) {
                break;
            }
            t *= 1.05;
            profile = Self::through(p0_m, v0, a0, t, t0_s);
        }
        profile
    }

    /// The quintic from `(p₀, v₀, a₀)` to rest at `p₀ + v₀ T/2 + a₀ T²/12` over `T`.
    fn through(
        p0: Vector3<f64>,
        v0: Vector3<f64>,
        a0: Vector3<f64>,
        duration_s: f64,
        t0_s: f64,
    ) -> Self {
        let t = duration_s;
        let h = v0 * (t / 2.0) + a0 * (t * t / 12.0); // p_s - p₀
        // The standard quintic with end velocity and acceleration zero.
        let c3 = (h * 20.0 - v0 * (12.0 * t) - a0 * (3.0 * t * t)) / (2.0 * t.powi(3));
        let c4 = (h * -30.0 + v0 * (16.0 * t) + a0 * (3.0 * t * t)) / (2.0 * t.powi(4));
        let c5 = (h * 12.0 - v0 * (6.0 * t) - a0 * (t * t)) / (2.0 * t.powi(5));
        Self {
            t0_s,
            duration_s,
            c: [p0, v0, a0 / 2.0, c3, c4, c5],
        }
    }

    /// Largest sampled `‖p̈_d‖` and `‖p⃛_d‖` over `[0, T]`.
    fn peaks(&self) -> (f64, f64) {
        (0..=CHECK_SAMPLES)
            .map(|i| self.eval(self.duration_s * i as f64 / CHECK_SAMPLES as f64))
            .fold((0.0f64, 0.0f64), |(a, j), s| {
                (a.max(s.acceleration.norm()), j.max(s.jerk.norm()))
            })
    }

    fn eval(&self, tau: f64) -> PathSample {
        let [c0, c1, c2, c3, c4, c5] = self.c;
        let t = tau;
        PathSample {
            position: c0 + (c1 + (c2 + (c3 + (c4 + c5 * t) * t) * t) * t) * t,
            velocity: c1 + (c2 * 2.0 + (c3 * 3.0 + (c4 * 4.0 + c5 * (5.0 * t)) * t) * t) * t,
            acceleration: c2 * 2.0 + (c3 * 6.0 + (c4 * 12.0 + c5 * (20.0 * t)) * t) * t,
            jerk: c3 * 6.0 + (c4 * 24.0 + c5 * (60.0 * t)) * t,
            snap: c4 * 24.0 + c5 * (120.0 * t),
        }
    }

    /// The reference at time `t_s`: the quintic on `[t₀, t₀ + T]`, the entry state before, at
    /// rest at the stopping point after.
    pub fn sample(&self, t_s: f64) -> PathSample {
        let tau = t_s - self.t0_s;
        if tau >= self.duration_s {
            PathSample::at_rest(self.stop_position_m())
        } else {
            self.eval(tau.max(0.0))
        }
    }

    /// `T`, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The stopping point `p_s`, NED, m.
    pub fn stop_position_m(&self) -> Vector3<f64> {
        self.eval(self.duration_s).position
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cases() -> Vec<(Vector3<f64>, Vector3<f64>)> {
        vec![
            (Vector3::new(0.5, 0.0, 0.0), Vector3::zeros()),
            (Vector3::new(0.35, -0.35, 0.05), Vector3::new(0.0, 0.2, 0.0)),
            (Vector3::new(2.0, 1.0, -0.5), Vector3::new(-0.3, 0.4, 0.1)),
            (Vector3::zeros(), Vector3::zeros()),
            (Vector3::new(0.0, 0.01, 0.0), Vector3::new(3.0, 0.0, 0.0)),
        ]
    }

    #[test]
    fn continuous_at_entry_and_at_rest_at_the_end() {
        let limits = HoldLimits::default();
        let p0 = Vector3::new(1.0, -2.0, -1.5);
        for (v0, a0) in cases() {
            let h = HoldProfile::braking(p0, v0, a0, &limits, 3.0);
            let s = h.sample(3.0);
            let a0c = if a0.norm() > limits.max_deceleration_mps2 {
                a0 * (limits.max_deceleration_mps2 / a0.norm())
            } else {
                a0
            };
            assert!((s.position - p0).norm() < 1e-12);
            assert!((s.velocity - v0).norm() < 1e-12);
            assert!((s.acceleration - a0c).norm() < 1e-12);
            let end = h.eval(h.duration_s());
            assert!(end.velocity.norm() < 1e-9, "{v0} {a0}: {}", end.velocity);
            assert!(end.acceleration.norm() < 1e-9);
            let after = h.sample(3.0 + h.duration_s() + 5.0);
            assert_eq!(after.velocity, Vector3::zeros());
            assert!((after.position - end.position).norm() < 1e-12);
            // It brakes along its motion: the velocity never reverses.
            if a0 == Vector3::zeros() {
                for i in 0..=100 {
                    let v = h.sample(3.0 + h.duration_s() * i as f64 / 100.0).velocity;
                    assert!(v.dot(&v0) >= -1e-12);
                }
            }
        }
    }

    #[test]
    fn acceleration_and_jerk_stay_within_the_limits() {
        for limits in [
            HoldLimits::default(),
            HoldLimits {
                max_deceleration_mps2: 0.3,
                max_jerk_mps3: 1.0,
            },
        ] {
            for (v0, a0) in cases() {
                let h = HoldProfile::braking(Vector3::zeros(), v0, a0, &limits, 0.0);
                // Denser than the check inside `braking`.
                for i in 0..=5000 {
                    let s = h.sample(h.duration_s() * i as f64 / 5000.0);
                    assert!(
                        s.acceleration.norm() <= limits.max_deceleration_mps2 * 1.001,
                        "{v0} {a0}: |a| = {}",
                        s.acceleration.norm()
                    );
                    assert!(s.jerk.norm() <= limits.max_jerk_mps3 * 1.001);
                }
            }
        }
    }

    #[test]
    fn stopping_point_and_duration_from_the_deceleration() {
        let limits = HoldLimits::default();
        let v0 = Vector3::new(0.5, 0.0, 0.0);
        let h = HoldProfile::braking(Vector3::zeros(), v0, Vector3::zeros(), &limits, 0.0);
        // T = 1.5 |v| / a_max; p_s = p + v |v| / (2 ā), ā = |v| / T.
        assert!((h.duration_s() - 0.75).abs() < 1e-12);
        let a_mean = v0.norm() / h.duration_s();
        let expected = v0 * v0.norm() / (2.0 * a_mean);
        assert!((h.stop_position_m() - expected).norm() < 1e-12);
    }

    #[test]
    fn derivatives_are_consistent() {
        let h = HoldProfile::braking(
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(0.4, -0.2, 0.1),
            Vector3::new(0.1, 0.3, 0.0),
            &HoldLimits::default(),
            0.0,
        );
        let e = 1e-6;
        for i in 1..10 {
            let t = h.duration_s() * i as f64 / 10.0;
            let (a, b) = (h.sample(t - e), h.sample(t + e));
            let d = |x: Vector3<f64>, y: Vector3<f64>| (y - x) / (2.0 * e);
            let s = h.sample(t);
            assert!((d(a.position, b.position) - s.velocity).norm() < 1e-6);
            assert!((d(a.velocity, b.velocity) - s.acceleration).norm() < 1e-6);
            assert!((d(a.acceleration, b.acceleration) - s.jerk).norm() < 1e-6);
            assert!((d(a.jerk, b.jerk) - s.snap).norm() < 1e-5);
        }
    }

    #[test]
    fn non_finite_motion_is_taken_as_rest() {
        let h = HoldProfile::braking(
            Vector3::new(1.0, 2.0, -1.0),
            Vector3::new(f64::NAN, 0.0, 0.0),
            Vector3::new(f64::INFINITY, 0.0, 0.0),
            &HoldLimits::default(),
            0.0,
        );
        assert!((h.stop_position_m() - Vector3::new(1.0, 2.0, -1.0)).norm() < 1e-12);
    }
}
