//! The shaped hold: the braking reference a brain flies when it has lost its leader (the `Hold`
//! state of [`crate::brain`]).
//!
//! At hold entry (time `t₀`) the vehicle is at `p₀` with velocity `v₀` and acceleration `a₀`.
//! The reference is, per axis, the polynomial of degree 7 in `τ = t - t₀ ∈ [0, T]` (the degree-8
//! polynomial with the nine conditions below, whose τ⁸ term vanishes for this `p_s`)
//!
//! ```text
//! p_d(0) = p₀,  ṗ_d(0) = v₀,  p̈_d(0) = a₀,  p⃛_d(0) = 0        (continuous with the vehicle at entry)
//! p_d(T) = p_s, ṗ_d(T) = p̈_d(T) = p⃛_d(T) = p_d⁽⁴⁾(T) = 0     (at rest at the stopping point)
//! p_s    = p₀ + (3/7) v₀ T + a₀ T²/14
//! ```
//!
//! and `p_d(t) = p_s` at rest after `T`, so the reference is C⁴ at its end (Theorem 4 asks
//! `p_d ∈ C⁴`; the quintic this replaces had a jerk jump of `2(T a₀ + 3 v₀)/T²` there, 5.3 m/s³
//! from 0.5 m/s). In `x = τ/T` the velocity is
//!
//! ```text
//! ṗ_d = (1 - x)⁴ (α + β x + γ x²),   α = v₀,  β = T a₀ + 4 v₀,  γ = 4β - 6α
//! ```
//!
//! (`(1 - x)⁴` gives the four zero derivatives at the end, `β` the acceleration `a₀` and `γ` the
//! zero jerk at the start). For `a₀ = 0` it is `v₀ (1 - x)⁴ (1 + 4x + 10x²)`: it never reverses, so
//! the vehicle brakes along its motion and stops `(3/7) v₀ T` ahead. Its deceleration is
//! `60 x² (1 - x)³ ‖v₀‖/T`, peak `2.0736 ‖v₀‖/T` at `x = 2/5`, and its jerk
//! `60 x (1 - x)² (5x - 2) ‖v₀‖/T²`, peak `8.1345 ‖v₀‖/T²` at `x = (4 - √6)/10`, so the shortest
//! `T` within [`HoldLimits`] is `max(2.0736 ‖v₀‖/a_max, √(8.1345 ‖v₀‖/j_max), 0.2 s)`. From
//! 0.5 m/s with the defaults (`a_max = 1`, `j_max = 6`) the deceleration binds: `T = 1.037 s`,
//! the stop is `0.222 m` on, the peak jerk 3.8 m/s³ (the quintic: 0.75 s, 0.19 m).
//!
//! The jerk at entry is zero and the snap is left free. Making the snap zero too (degree 8,
//! velocity `(1 - x)⁴` times a cubic) gives `T = 1.094 s` and `0.273 m` from 0.5 m/s, and keeps
//! the entry acceleration `a₀` on for longer: in the hand-over test of `tests/tests/faults.rs`
//! the holding follower sped up from 0.640 to 0.688 m/s before braking (0.643 to 0.658 with
//! this brake, 0.640 to 0.648 with the quintic).
//! The entry is a switch anyway (the reference jumps from the generator's to the vehicle's
//! position, velocity and the last reference acceleration; no jerk or snap is handed over), so
//! C⁴ is asked of the brake itself and its end, not of the entry.
//!
//! With `a₀ ≠ 0` the peaks no longer scale with `T`; `T` is then found numerically: the shortest
//! (to 1e-9 relative, on a 5 % grid refined by bisection) from the lower bound
//! `2.0736 ‖v₀‖/(1.35424 a_max)` up for which the sampled `‖p̈_d‖ ≤ a_max` and `‖p⃛_d‖ ≤ j_max`.
//! An entry acceleration above `a_max` is scaled down to it (the only case where the reference's
//! acceleration jumps at entry).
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
//! assert!((h.duration_s() - 2.0736 * 0.5).abs() < 1e-12);
//! assert!((end.position.x - 3.0 / 7.0 * 0.5 * h.duration_s()).abs() < 1e-12);
//! ```

use crate::paths::PathSample;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Bounds of the braking reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HoldLimits {
    /// `a_max`: largest reference acceleration, m/s². Default 1.0 (a 0.5 m/s follower stops in
    /// 1.04 s, 0.22 m on).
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

/// A [`HoldLimits`] bound that is not finite and positive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldLimitsError {
    /// The bound's field name (`max_deceleration_mps2` or `max_jerk_mps3`).
    pub field: &'static str,
    /// Its value.
    pub value: f64,
}

impl std::fmt::Display for HoldLimitsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} must be finite and > 0, got {}",
            self.field, self.value
        )
    }
}

impl std::error::Error for HoldLimitsError {}

impl HoldLimits {
    /// Both bounds finite and positive.
    pub fn validate(&self) -> Result<(), HoldLimitsError> {
        for (field, value) in [
            ("max_deceleration_mps2", self.max_deceleration_mps2),
            ("max_jerk_mps3", self.max_jerk_mps3),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(HoldLimitsError { field, value });
            }
        }
        Ok(())
    }
}

/// The shortest braking duration, s: a vehicle nearly at rest still settles smoothly.
const MIN_DURATION_S: f64 = 0.2;
/// Samples per profile for the bound check.
const CHECK_SAMPLES: usize = 200;
/// `q = (1 - x)⁴ (1 + 4x + 10x²)`, the velocity shape for `a₀ = 0`: peak of `|q'| = 60 x² (1 - x)³`
/// over `[0, 1]` (at `x = 2/5`, `6480/3125`); the peak deceleration is this times `‖v₀‖/T`.
const PEAK_DECELERATION_FACTOR: f64 = 2.0736;
/// Peak of `|q''| = |60 x (1 - x)² (5x - 2)|` over `[0, 1]` (at `x = (4 - √6)/10`); the peak jerk
/// is this times `‖v₀‖/T²`.
const PEAK_JERK_FACTOR: f64 = 8.134_530_459_215_554;
/// `|r'(2/5)|` for the `a₀` shape `r = (1 - x)⁴ (x + 4x²)`, `r' = (1 - x)³ (1 + 3x - 24x²)`
/// (`|r'| ≤ 1` on `[0, 1]`): with `‖a₀‖ ≤ a_max` no `T < 2.0736 ‖v₀‖ / ((1 + this) a_max)` keeps
/// `‖p̈_d(2T/5)‖ ≤ a_max`.
const A0_SHAPE_SLOPE_AT_PEAK: f64 = 0.35424;
/// Relative tolerance of the duration search and of the limit check.
const DURATION_TOLERANCE: f64 = 1e-9;
/// Number of coefficients: degree 7.
const N_COEFFS: usize = 8;

/// One braking reference (module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldProfile {
    t0_s: f64,
    duration_s: f64,
    /// `c₀ … c₇` of `p_d = Σ cₖ τᵏ`, NED, m/sᵏ.
    c: [Vector3<f64>; N_COEFFS],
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
        let t_accel = PEAK_DECELERATION_FACTOR * speed / a_max;
        let t_jerk = (PEAK_JERK_FACTOR * speed / j_max).sqrt();
        if a0 == Vector3::zeros() {
            // The peaks scale exactly with T (module doc).
            let t = t_accel.max(t_jerk).max(MIN_DURATION_S);
            return Self::through(p0_m, v0, a0, t, t0_s);
        }
        let within = |t: f64| {
            let (a_peak, j_peak) = Self::through(p0_m, v0, a0, t, t0_s).peaks();
            a_peak <= a_max * (1.0 + DURATION_TOLERANCE)
                && j_peak <= j_max * (1.0 + DURATION_TOLERANCE)
        };
        // From the lower bound up on a 5 % grid, then bisection between the last grid point
        // outside the limits and the first within.
        let mut hi = (t_accel / (1.0 + A0_SHAPE_SLOPE_AT_PEAK)).max(MIN_DURATION_S);
        let mut lo = hi;
        let mut found = within(hi);
        for _ in 0..400 {
            if found {
                break;
            }
            lo = hi;
            hi *= 1.05;
            found = within(hi);
        }
        if found && lo < hi {
            while hi - lo > DURATION_TOLERANCE * hi {
                let mid = 0.5 * (lo + hi);
                if within(mid) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
        }
        Self::through(p0_m, v0, a0, hi, t0_s)
    }

    /// The polynomial from `(p₀, v₀, a₀)`, with zero jerk, to rest at
    /// `p₀ + (3/7) v₀ T + a₀ T²/14` over `T` (module doc).
    fn through(
        p0: Vector3<f64>,
        v0: Vector3<f64>,
        a0: Vector3<f64>,
        duration_s: f64,
        t0_s: f64,
    ) -> Self {
        let t = duration_s;
        let alpha = v0;
        let beta = a0 * t + v0 * 4.0;
        let gamma = beta * 4.0 - alpha * 6.0;
        // ṗ_d = Σ bₖ xᵏ = (1 - 4x + 6x² - 4x³ + x⁴)(α + βx + γx²), x = τ/T.
        let quartic = [1.0, -4.0, 6.0, -4.0, 1.0];
        let quadratic = [alpha, beta, gamma];
        let mut b = [Vector3::zeros(); N_COEFFS - 1];
        for (i, q) in quartic.iter().enumerate() {
            for (j, p) in quadratic.iter().enumerate() {
                b[i + j] += p * *q;
            }
        }
        // p_d = p₀ + Σ bₖ τᵏ⁺¹ / ((k + 1) Tᵏ).
        let mut c = [Vector3::zeros(); N_COEFFS];
        c[0] = p0;
        let mut t_pow = 1.0;
        for (k, bk) in b.iter().enumerate() {
            c[k + 1] = bk / ((k + 1) as f64 * t_pow);
            t_pow *= t;
        }
        Self {
            t0_s,
            duration_s,
            c,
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

    /// The polynomial and its first four derivatives at `τ` (Horner).
    fn eval(&self, tau: f64) -> PathSample {
        // d-th derivative: Σ_{k ≥ d} k!/(k-d)! cₖ τ^{k-d}.
        let derivative = |d: usize| {
            let mut acc = Vector3::zeros();
            for k in (d..N_COEFFS).rev() {
                let falling: f64 = ((k - d + 1)..=k).map(|i| i as f64).product();
                acc = acc * tau + self.c[k] * falling;
            }
            acc
        };
        PathSample {
            position: derivative(0),
            velocity: derivative(1),
            acceleration: derivative(2),
            jerk: derivative(3),
            snap: derivative(4),
        }
    }

    /// The reference at time `t_s`: the polynomial on `[t₀, t₀ + T]`, the entry state before, at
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
            assert!(s.jerk.norm() < 1e-12);
            let t = h.duration_s();
            let p_s = p0 + v0 * (3.0 / 7.0 * t) + a0c * (t * t / 14.0);
            assert!((h.stop_position_m() - p_s).norm() < 1e-12);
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

    /// `T` and `p_s` from 0.5 m/s with the default limits: the acceleration bound binds,
    /// `T = 2.0736 |v₀| / a_max` (the velocity shape's peak deceleration) and the vehicle stops
    /// `(3/7) |v₀| T` on.
    #[test]
    fn stopping_point_and_duration_from_the_deceleration() {
        let limits = HoldLimits::default();
        let v0 = Vector3::new(0.5, 0.0, 0.0);
        let h = HoldProfile::braking(Vector3::zeros(), v0, Vector3::zeros(), &limits, 0.0);
        println!(
            "from 0.5 m/s: T = {} s, stop {} m on",
            h.duration_s(),
            h.stop_position_m().x
        );
        assert!((h.duration_s() - 1.0368).abs() < 1e-12);
        assert!((h.stop_position_m() - v0 * (3.0 / 7.0 * h.duration_s())).norm() < 1e-12);
        assert!((h.stop_position_m().x - 0.2221714285714286).abs() < 1e-12);
        // The deceleration limit is reached (so no shorter T would do), the jerk's is not.
        let (a_peak, j_peak) = h.peaks();
        assert!((a_peak - 1.0).abs() < 1e-12, "{a_peak}");
        assert!(j_peak < 6.0, "{j_peak}");
    }

    /// The left limits at the end of the brake of velocity, acceleration, jerk and snap (analytic)
    /// equal the rest that follows (zero): the reference is C⁴ at its end, as Theorem 4 assumes.
    #[test]
    fn every_derivative_up_to_snap_vanishes_at_the_end() {
        let limits = HoldLimits::default();
        for (v0, a0) in cases() {
            let h = HoldProfile::braking(Vector3::new(1.0, 2.0, -1.5), v0, a0, &limits, 0.0);
            let left = h.eval(h.duration_s());
            let right = h.sample(h.duration_s());
            for (name, l, r) in [
                ("position", left.position, right.position),
                ("velocity", left.velocity, right.velocity),
                ("acceleration", left.acceleration, right.acceleration),
                ("jerk", left.jerk, right.jerk),
                ("snap", left.snap, right.snap),
            ] {
                assert!(
                    (l - r).norm() < 1e-9,
                    "{v0} {a0}: {name} jumps by {} at the end",
                    (l - r).norm()
                );
            }
        }
    }

    /// The same by finite differences of the sampled reference across the end: the backward
    /// difference of each derivative (position to jerk) over the last `h = 1e-4` s matches the
    /// forward one over the first `h` of the rest (zero) to within `h` times the next derivative.
    #[test]
    fn finite_differences_across_the_end_are_continuous() {
        let limits = HoldLimits::default();
        let e = 1e-4;
        for (v0, a0) in cases() {
            let h = HoldProfile::braking(Vector3::zeros(), v0, a0, &limits, 2.0);
            let t_end = 2.0 + h.duration_s();
            let (before, at, after) = (h.sample(t_end - e), h.sample(t_end), h.sample(t_end + e));
            let parts = |s: &PathSample| [s.position, s.velocity, s.acceleration, s.jerk];
            let names = ["velocity", "acceleration", "jerk", "snap"];
            for (k, name) in names.iter().enumerate() {
                let backward = (parts(&at)[k] - parts(&before)[k]) / e;
                let forward = (parts(&after)[k] - parts(&at)[k]) / e;
                assert!(
                    (backward - forward).norm() < 0.05,
                    "{v0} {a0}: {name} jumps by {} at the end (finite differences)",
                    (backward - forward).norm()
                );
            }
        }
    }

    /// Limits on many entry states (a fixed pseudo-random set: speeds to 3 m/s, entry
    /// accelerations to 2 m/s², also beyond `a_max`), each sampled 2000 times, and the duration the
    /// shortest one within 1 % (1 % shorter breaks a limit).
    #[test]
    fn limits_hold_on_many_entry_states_and_the_duration_is_the_shortest() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for limits in [
            HoldLimits::default(),
            HoldLimits {
                max_deceleration_mps2: 0.3,
                max_jerk_mps3: 1.0,
            },
            HoldLimits {
                max_deceleration_mps2: 3.0,
                max_jerk_mps3: 2.0,
            },
        ] {
            for _ in 0..200 {
                let v0 = Vector3::new(uniform(), uniform(), uniform()) * 1.7;
                let a0 = Vector3::new(uniform(), uniform(), uniform()) * 1.2;
                let h = HoldProfile::braking(Vector3::zeros(), v0, a0, &limits, 0.0);
                let (mut a_peak, mut j_peak) = (0.0f64, 0.0f64);
                for i in 0..=2000 {
                    let s = h.sample(h.duration_s() * i as f64 / 2000.0);
                    a_peak = a_peak.max(s.acceleration.norm());
                    j_peak = j_peak.max(s.jerk.norm());
                }
                let a_max = limits.max_deceleration_mps2;
                let j_max = limits.max_jerk_mps3;
                assert!(a_peak <= a_max * 1.001, "{v0} {a0}: |a| = {a_peak}");
                assert!(j_peak <= j_max * 1.001, "{v0} {a0}: |j| = {j_peak}");
                if h.duration_s() > MIN_DURATION_S * 1.01 {
                    let a0c = if a0.norm() > a_max {
                        a0 * (a_max / a0.norm())
                    } else {
                        a0
                    };
                    let shorter =
                        HoldProfile::through(Vector3::zeros(), v0, a0c, h.duration_s() * 0.99, 0.0);
                    let (a_s, j_s) = shorter.peaks();
                    assert!(
                        a_s > a_max || j_s > j_max,
                        "{v0} {a0}: T = {} is not the shortest",
                        h.duration_s()
                    );
                }
            }
        }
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
