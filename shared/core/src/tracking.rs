//! The quadrotor trajectory-tracking controller of Section 3.2 (thrust (57), torque (70) with
//! (72)) and its body-rate variant of Section 4 (thrust and angular velocity).
//!
//! ```text
//! e₁ = p - p_d,  e₂ = R v - ṗ_d                                   (43), (44)
//! s = k₁ e₁ + k₂ e₂,   u* = -σ(s)                                 (49)
//! f = g u₃ - p̈_d - u*,  f_z ← max(f_z, f_min)                    (47), sign and bound: below
//! T_d = m ‖f‖                                                     (47)
//! r₃d = f / ‖f‖                                                   (48)
//! T = r₃dᵀ r₃ T_d                                                 (57)
//! δ = k₂ ∂σ/∂s (a σ(s) - b e₂) + (k₂ - b) σ(s) + c e₂             (60)
//! ω_d = Rᵀ S(r₃d) ṙ₃d + S(u₃) Rᵀ (k₃ r₃d + (T_d/m) δ)             (66)
//! e₃ = r₃ - r₃d,  e₄ = S(u₃)(ω - ω_d)                             (61), (67)
//! τ = S(u₃)(k₄ e₄ + Rᵀ r₃d) - S(u₃)² ω̇_d + τ_z u₃,  τ_z = -k_z ω_z   (70), (72), see below
//! m_ext = J τ + ω × J ω                                           (41)
//! cos θ₃ = r₃ᵀ r₃d = 1 - ‖e₃‖²/2,  V₃ = V_σ + ‖e₃‖²/2                 (62), (63)
//! W₃ = [σ(s)ᵀ e₂ᵀ] Q [σ(s)ᵀ e₂ᵀ]ᵀ + k₃ ‖S(r₃) r₃d‖²                   (65)
//! ```
//!
//! Lemma 3's double integrator (52)-(53) with the saturated law (54) is (45)-(46) read per axis:
//! `x₁ = e₁ᵢ`, `x₂ = e₂ᵢ`, `u = u*ᵢ` with `s = k₁ e₁ + k₂ e₂` (`s` in the code); `V₀` (55) per axis
//! summed is `V_σ` (58), and the `Q₀` of the proof, per axis, is what
//! [`TrackingOutput::v4_rate_predicted`] evaluates (`q_form` in [`TrackingController::compute`]).
//!
//! | paper | code |
//! |---|---|
//! | `k₁ … k₄`, `k_z`, `K` | [`TrackingGains`] |
//! | `a, b, c` of `P₀` (56) | [`TrackingGains::lyapunov_abc`] |
//! | `p_d … p_d⁽⁴⁾` | [`crate::paths::PathSample`] |
//! | `T`, `ω_d`, `τ` | [`TrackingOutput`] |
//! | `V₄` (68) | [`TrackingOutput::v4`] |
//!
//! **Torque law.** (70) as printed, `τ = S(u₃)(k₄e₄ + ω̇_d + S(u₃)Rᵀr₃d) + τ_z u₃`, does not make
//! (69) equal (71): substituting it leaves the terms
//! `-e₄ᵀω̇_d - e₄ᵀS(u₃)ω̇_d - e₄ᵀS(u₃)Rᵀr₃d + e₄ᵀRᵀr₃d` (with `S(u₃)² = -Π`, `S(u₃)³ = -S(u₃)`
//! and `Π e₄ = e₄`).
//! Solving (69) = (71) for the x-y part of τ (S(u₃) is invertible on the x-y plane, with inverse
//! `-S(u₃)`) gives `Π(τ - ω̇_d) = S(u₃)(k₄ e₄ + Rᵀ r₃d)` with `Π = -S(u₃)²` the projection on x-y,
//! which is the law implemented above. With it, `V̇₄ = -W₃ - k₄‖e₄‖²` exactly (71); the tests
//! check that V₄ does not increase along a closed-loop run.
//!
//! **Sign of u* in (47)-(48).** As printed, (47)-(48) use `g u₃ - p̈_d + u*`. With `u*` of (49)
//! that is positive feedback: (46) holds only if `(T_d/m) r₃d = g u₃ - p̈_d - u*`, since
//! `ė₂ = -(T/m) r₃ + g u₃ - p̈_d` (the line above (45)). We implement `- u*`; a vehicle below its
//! reference then gets more thrust, not less, and (59) follows with `δ` of (60) unchanged.
//! With this sign the condition (51) for `T_d > 0` reads `‖p̈_d + u*‖ < g` (then `f_z > 0`), not
//! `‖p̈_d - u*‖ < g` as printed.
//!
//! **Thrust bound.** Nothing in the paper enforces (51): a follower's reference vertical
//! acceleration (34) reaches `2K = 10 m/s²` downwards, and with `K = 5` the saturated term adds
//! up to 5 m/s² more, so `f_z = g - p̈_d,z - u*_z` can reach zero or turn negative. There `T_d → 0`,
//! `r₃d = f / ‖f‖` and `ṙ₃d = Π⊥ ḟ / ‖f‖` are ill-conditioned, and for `f_z < 0` (48) asks the
//! vehicle to turn upside down. Where the reference is made, the controller therefore bounds the
//! vertical part of the desired specific thrust from below, `f_z ≥ f_min`
//! ([`TrackingGains::min_vertical_thrust_mps2`], default `0.2 g`): then `T_d ≥ m f_min`,
//! `r₃d,z ≥ f_min/‖f‖ > 0` and `‖ṙ₃d‖ ≤ ‖ḟ‖ / f_min`. While it binds, `f_z` is constant, so the
//! derivatives of `f` that enter `ṙ₃d` and `ω̇_d` have zero vertical part (they are the
//! derivatives of the bounded `f`), the vehicle falls slower than its reference asks, and
//! (46), (59) and (71) hold only up to the vertical shortfall `f_min - f_z`;
//! [`TrackingOutput::thrust_bound_active`] says so. Where `f_z ≥ f_min` nothing changes, bit for
//! bit (test): in the reference flights `f_z` stays above 8.8 m/s² (measured over section-3-3,
//! section-4 and cascade-15 with the single-process simulator).
//!
//! **Lemma 3's a, b, c.** The proof of Lemma 3 needs `P₀ > 0`, `c = k₁` and `k₂ = a c / b`. The
//! paper lists `c = 50` beside `k₁ = 0.5`, which breaks `c = k₁`: then `Q₀` has the off-diagonal
//! term `(c - k₁)/2` and a zero (2,2) entry when the saturation is active (`∂σ/∂s → 0`), so
//! `det Q₀ → -(c - k₁)²/4 < 0` and the Lyapunov argument fails. We use `c = k₁`, `b ∈ (0, k₂)`
//! (default `b = k₂/2`) and `a = k₂ b / c`. Then `P₀ = [a -b; -b c]` has `det P₀ = b (k₂ - b) > 0`
//! and `Q₀` has `det Q₀ = (k₂ - b) k₁ b ∂σ/∂s > 0` and a positive trace: both are positive
//! definite. With the Section 3.3 gains, (a, b, c) = (2.25, 0.75, 0.5).
//!
//! **Derivatives.** `ṙ₃d` and `ω̇_d` are computed analytically (chain rule through (47)-(66)):
//! they need the reference up to its 4th derivative (Theorem 4 asks `p_d ∈ C⁴`), the measured
//! state and the current thrust. `ω_d` does not depend on `ω`, so `ω̇_d` has no algebraic loop.
//! For a leader the reference is an analytic path ([`crate::paths`]) and the derivatives are
//! exact (a test compares `ω̇_d` with a finite difference along a run). For a follower the
//! reference is the virtual vehicle of [`crate::generator`]: its jerk omits the unknown rates of
//! the generator's inputs and its snap is taken as zero (see
//! [`crate::generator::TrajectoryGenerator::reference`]); the neglected snap enters `ω̇_d` as
//! `Rᵀ S(r₃d) Π⊥ p_d⁽⁴⁾ / ‖f‖`, at most `|p_d⁽⁴⁾| / (g - ‖p̈_d + u*‖)` rad/s² under (51), and at
//! most `|p_d⁽⁴⁾| / f_min` in any case by the thrust bound (a bound, not a measurement; the
//! virtual vehicle's snap itself is not computed).
//!
//! **Body-rate variant (Section 4).** The Blade mQX takes thrust and angular velocity, and its
//! firmware tracks the rates; the paper calls its controller "an adaptation" of Section 3.2
//! without details. Commanding `ω = ω_d` of (66) would make `e₄ = 0` and `V̇₃ = -W₃` (64), but
//! the `(T_d/m) δ` term of (66), which cancels the cross term of (59) exactly, has a gain of
//! `(T_d/m)‖δ‖`, about 40 rad/s for a 2 m position error with the Section 3.3 gains, even when
//! `r₃ = r₃d`: far beyond what a 50 Hz loop can command (measured: the vehicle oscillates on the
//! floor and never climbs). [`TrackingController::body_rate_command`] therefore sends `T` (57) and
//! `ω_cmd = Π(Rᵀ S(r₃d) ṙ₃d + k₃ S(u₃) Rᵀ r₃d)`: the exact feedforward of `r₃d`'s motion and a
//! pull of `r₃` to `r₃d` at rate `k₃` (the attitude loop of a cascaded design), with the yaw rate
//! commanded to zero as (72) does and the vector clipped to
//! [`TrackingGains::max_body_rate_radps`]. With `ω = ω_cmd`, `d/dt (1 - cos θ₃) = -k₃‖S(r₃)r₃d‖²`
//! when `ṙ₃d` is fed forward, and the translational loop sees the bounded perturbation
//! `-(T_d/m) S(r₃)² r₃d` of (46), which vanishes with `θ₃`. It needs no gyro and no `ω̇_d`.

use crate::paths::PathSample;
use crate::quadrotor::{QuadrotorParams, QuadrotorState, skew, u3};
use crate::saturation::{Saturation, SaturationError};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Gains of the tracking controller. Defaults: Section 3.3, k₁ = 0.5, k₂ = 1.5, k₃ = 10,
/// k₄ = 0.5, k_z = 1, K = 5.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingGains {
    /// `k₁` (1/s²): position gain of the saturated PD law (49). Paper: 0.5.
    pub k1: f64,
    /// `k₂` (1/s): velocity gain of (49). Paper: 1.5.
    pub k2: f64,
    /// `k₃` (1/s): rate at which the thrust direction `r₃` is pulled to `r₃d` in (66) (it
    /// multiplies the unit vector `r₃d` to give an angular velocity). Paper: 10.
    pub k3: f64,
    /// `k₄` (1/s): angular-velocity error gain of (70). Paper: 0.5.
    pub k4: f64,
    /// `k_z` (1/s): yaw-rate damping of (72). Paper: 1.
    pub kz: f64,
    /// `K` (m/s²): saturation limit of `u*` (49); (51), with the sign of `u*` corrected (module
    /// doc), asks `‖p̈_d + u*‖ < g`. Paper: 5.
    pub saturation_limit: f64,
    /// `f_min` (m/s²): smallest vertical part of the desired specific thrust
    /// `f = (T_d/m) r₃d = g u₃ - p̈_d - u*`; a smaller `f_z` is raised to it, so that
    /// `T_d ≥ m f_min` and `r₃d` stays well defined and upright (module doc, "Thrust bound").
    /// Not in the paper, which assumes (51). Default `0.2 × 9.81`.
    pub min_vertical_thrust_mps2: f64,
    /// `b` of `P₀` (56), in `(0, k₂)`; `a` and `c` follow from Lemma 3 (module doc).
    /// Default `k₂ / 2`.
    pub lyapunov_b: Option<f64>,
    /// Largest body rate the body-rate variant commands, rad/s (the vector is scaled down to it,
    /// keeping its direction). Not in the paper: see the module doc. Default 3.
    pub max_body_rate_radps: f64,
}

impl Default for TrackingGains {
    fn default() -> Self {
        Self {
            k1: 0.5,
            k2: 1.5,
            k3: 10.0,
            k4: 0.5,
            kz: 1.0,
            saturation_limit: 5.0,
            min_vertical_thrust_mps2: 0.2 * 9.81,
            lyapunov_b: None,
            max_body_rate_radps: 3.0,
        }
    }
}

/// Why tracking gains are unusable.
#[derive(Debug, Clone, PartialEq)]
pub enum TrackingGainsError {
    /// A gain is not finite or not strictly positive.
    NotPositive {
        /// The gain's field name in [`TrackingGains`] (e.g. `k1`, `saturation_limit`).
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// `b` is outside `(0, k₂)`, so `P₀` or `Q₀` (Lemma 3) is not positive definite.
    LyapunovB {
        /// The offending `b` of `P₀` (56): [`TrackingGains::lyapunov_b`], or its default `k₂ / 2`.
        b: f64,
        /// `k₂` of (49), the exclusive upper bound on `b`, 1/s.
        k2: f64,
    },
}

impl std::fmt::Display for TrackingGainsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotPositive { name, value } => {
                write!(
                    f,
                    "tracking gain {name} must be finite and > 0, got {value}"
                )
            }
            Self::LyapunovB { b, k2 } => write!(
                f,
                "tracking gain lyapunov_b = {b} must lie in (0, k2 = {k2}) for P0 and Q0 of \
                 Lemma 3 to be positive definite"
            ),
        }
    }
}

impl std::error::Error for TrackingGainsError {}

impl TrackingGains {
    /// `(a, b, c)` of `P₀` (56): `c = k₁`, `b` as configured, `a = k₂ b / c` (Lemma 3).
    pub fn lyapunov_abc(&self) -> (f64, f64, f64) {
        let b = self.lyapunov_b.unwrap_or(self.k2 / 2.0);
        let c = self.k1;
        (self.k2 * b / c, b, c)
    }

    /// Checks the gains, naming the first bad one.
    pub fn validate(&self) -> Result<(), TrackingGainsError> {
        for (name, value) in [
            ("k1", self.k1),
            ("k2", self.k2),
            ("k3", self.k3),
            ("k4", self.k4),
            ("kz", self.kz),
            ("saturation_limit", self.saturation_limit),
            ("min_vertical_thrust_mps2", self.min_vertical_thrust_mps2),
            ("max_body_rate_radps", self.max_body_rate_radps),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(TrackingGainsError::NotPositive { name, value });
            }
        }
        let (_, b, _) = self.lyapunov_abc();
        if !(b.is_finite() && b > 0.0 && b < self.k2) {
            return Err(TrackingGainsError::LyapunovB { b, k2: self.k2 });
        }
        Ok(())
    }
}

/// Everything the controller computes in one evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackingOutput {
    /// `T` (57), N.
    pub thrust_n: f64,
    /// `T_d` (47), N.
    pub desired_thrust_n: f64,
    /// `r₃d` (48), NED.
    pub r3d: Vector3<f64>,
    /// `ṙ₃d`, NED, 1/s.
    pub r3d_rate: Vector3<f64>,
    /// `ω_d` (66), body, rad/s.
    pub omega_d_radps: Vector3<f64>,
    /// `ω̇_d`, body, rad/s².
    pub omega_d_rate_radps2: Vector3<f64>,
    /// `Rᵀ S(r₃d) ṙ₃d + k₃ S(u₃) Rᵀ r₃d`: (66) without the `(T_d/m) δ` term, the body-rate
    /// command of the Section 4 variant (module doc), body, rad/s.
    pub body_rate_feedforward_radps: Vector3<f64>,
    /// `τ` (70), (72): the commanded angular acceleration, body, rad/s².
    pub angular_acceleration_radps2: Vector3<f64>,
    /// `m_ext = J τ + ω × J ω` (41), body, N m.
    pub torque_body_nm: Vector3<f64>,
    /// `e₁` (43), m.
    pub e1_m: Vector3<f64>,
    /// `e₂` (44), m/s.
    pub e2_mps: Vector3<f64>,
    /// `e₃` (61).
    pub e3: Vector3<f64>,
    /// `e₄` (67), rad/s.
    pub e4_radps: Vector3<f64>,
    /// `V₄` (68) with `V_σ` (58) and `V₃` (63).
    pub v4: f64,
    /// `V̇₄` predicted by (71): `-W₃ - k₄ ‖e₄‖²` (valid in torque mode with an exact model and
    /// the thrust bound inactive).
    pub v4_rate_predicted: f64,
    /// Whether the thrust bound bound in this evaluation: `f_z = g - p̈_d,z - u*_z` was below
    /// [`TrackingGains::min_vertical_thrust_mps2`] and was raised to it, i.e. (51) failed and
    /// `T_d`, `r₃d` are those of the bounded `f` (module doc, "Thrust bound"). For status displays
    /// and logs; `false` in nominal flight.
    pub thrust_bound_active: bool,
}

/// The tracking controller of Section 3.2 for one vehicle.
#[derive(Debug, Clone)]
pub struct TrackingController {
    gains: TrackingGains,
    params: QuadrotorParams,
    inertia: Matrix3<f64>,
    saturation: Saturation,
}

impl TrackingController {
    /// A controller for an airframe with `params`.
    pub fn new(gains: TrackingGains, params: QuadrotorParams) -> Result<Self, TrackingGainsError> {
        gains.validate()?;
        let saturation = Saturation::new(gains.saturation_limit).map_err(
            |SaturationError::NonPositiveLimit(v)| TrackingGainsError::NotPositive {
                name: "saturation_limit",
                value: v,
            },
        )?;
        Ok(Self {
            gains,
            params,
            inertia: params.inertia(),
            saturation,
        })
    }

    /// The gains.
    pub fn gains(&self) -> &TrackingGains {
        &self.gains
    }

    /// Evaluates (43)-(72) for the measured or estimated `state` and the reference `pd`.
    pub fn compute(&self, state: &QuadrotorState, pd: &PathSample) -> TrackingOutput {
        let TrackingGains {
            k1, k2, k3, k4, kz, ..
        } = self.gains;
        let (ca, cb, cc) = self.gains.lyapunov_abc();
        let m = self.params.mass_kg;
        let g = self.params.gravity_mps2;
        let sat = &self.saturation;
        let u3 = u3();
        let s_u3 = skew(&u3);
        let rot = state.rotation();
        let rt = rot.transpose();
        let w = state.angular_velocity_radps;
        let r3 = rot * u3;

        // First order: (43)-(49), (57), (60), (66).
        let e1 = state.position_m - pd.position;
        let e2 = state.velocity_mps - pd.velocity;
        let s = e1 * k1 + e2 * k2;
        let sig = sat.vector(&s);
        let sig1 = sat.vector_slope(&s);
        let sig2 = sat.vector_curvature(&s);
        let ustar = -sig;
        // (47)-(48) with the sign of u* corrected, and the thrust bound (module doc).
        let f_unbounded = u3 * g - pd.acceleration - ustar;
        let f_min = self.gains.min_vertical_thrust_mps2;
        let thrust_bound_active = f_unbounded.z < f_min;
        let f = if thrust_bound_active {
            Vector3::new(f_unbounded.x, f_unbounded.y, f_min)
        } else {
            f_unbounded
        };
        // The bounded f has constant z: its derivatives have no vertical part.
        let bound_rate = |x: Vector3<f64>| {
            if thrust_bound_active {
                Vector3::new(x.x, x.y, 0.0)
            } else {
                x
            }
        };
        let nf = f.norm().max(1e-9);
        let td = m * nf;
        let r3d = f / nf;
        let thrust = td * r3d.dot(&r3);
        let a = -r3 * (thrust / m) + u3 * g - pd.acceleration; // ė₂
        let sdot = e2 * k1 + a * k2;
        let ustar_dot = -sig1.component_mul(&sdot);
        let fdot = bound_rate(-pd.jerk - ustar_dot);
        let r3d_dot = (fdot - r3d * r3d.dot(&fdot)) / nf;
        let delta = (sig * ca - e2 * cb).component_mul(&sig1) * k2 + sig * (k2 - cb) + e2 * cc;
        let h = r3d * k3 + delta * (td / m);
        let omega_d = rt * r3d.cross(&r3d_dot) + s_u3 * rt * h;
        let body_rate_feedforward = rt * r3d.cross(&r3d_dot) + s_u3 * rt * r3d * k3;

        // Second order: ω̇_d by the chain rule.
        let r3_dot = rot * w.cross(&u3);
        let td_dot = m * r3d.dot(&fdot);
        let thrust_dot = td_dot * r3d.dot(&r3) + td * (r3d_dot.dot(&r3) + r3d.dot(&r3_dot));
        let a_dot = -r3 * (thrust_dot / m) - r3_dot * (thrust / m) - pd.jerk;
        let sddot = a * k1 + a_dot * k2;
        let ustar_ddot =
            -(sig2.component_mul(&sdot).component_mul(&sdot) + sig1.component_mul(&sddot));
        let fddot = bound_rate(-pd.snap - ustar_ddot);
        let nf_dot = r3d.dot(&fdot);
        let r3d_ddot =
            (fddot - r3d_dot * r3d.dot(&fdot) - r3d * (r3d_dot.dot(&fdot) + r3d.dot(&fddot))) / nf
                - (fdot - r3d * r3d.dot(&fdot)) * (nf_dot / (nf * nf));
        let delta_dot = (sig2
            .component_mul(&sdot)
            .component_mul(&(sig * ca - e2 * cb))
            + sig1.component_mul(&(sig1.component_mul(&sdot) * ca - a * cb)))
            * k2
            + sig1.component_mul(&sdot) * (k2 - cb)
            + a * cc;
        let h_dot = r3d_dot * k3 + delta * (td_dot / m) + delta_dot * (td / m);
        let rt_dot = -skew(&w) * rt;
        let omega_d_dot = rt_dot * r3d.cross(&r3d_dot)
            + rt * r3d.cross(&r3d_ddot)
            + s_u3 * (rt_dot * h + rt * h_dot);

        // Torque: (67), (70) (as derived in the module doc), (72), (41).
        let e4 = s_u3 * (w - omega_d);
        let q = rt * r3d;
        let tau = s_u3 * (e4 * k4 + q) - s_u3 * s_u3 * omega_d_dot + u3 * (-kz * w.z);
        let torque = self.inertia * tau + w.cross(&(self.inertia * w));

        // Lyapunov: V_σ (58), V₃ (63) with 1 - cos θ₃ = ‖e₃‖²/2 (62), V₄ (68), the predicted
        // V̇₄ (71) with W₃ (65).
        let e3 = r3 - r3d;
        let v_sigma = 0.5 * (ca * sig.dot(&sig) - 2.0 * cb * sig.dot(&e2) + cc * e2.dot(&e2))
            + sat.vector_integral(&s);
        let v4 = v_sigma + 0.5 * e3.dot(&e3) + 0.5 * e4.dot(&e4);
        let mut q_form = 0.0;
        for i in 0..3 {
            // [σᵢ e₂ᵢ] Q₀ [σᵢ e₂ᵢ]ᵀ per axis: Lemma 3's (52)-(54) with x₁ = e₁ᵢ, x₂ = e₂ᵢ,
            // Q₀ of its proof with c = k₁.
            let (x, y, d) = (sig[i], e2[i], sig1[i]);
            let q11 = k2 - cb + d * k2 * ca;
            let q12 = 0.5 * (cc - k1) - 0.5 * d * (k1 * ca + k2 * cb);
            let q22 = d * k1 * cb;
            q_form += q11 * x * x + 2.0 * q12 * x * y + q22 * y * y;
        }
        let w3 = q_form + k3 * r3.cross(&r3d).norm_squared(); // (65)
        TrackingOutput {
            thrust_n: thrust,
            desired_thrust_n: td,
            r3d,
            r3d_rate: r3d_dot,
            omega_d_radps: omega_d,
            omega_d_rate_radps2: omega_d_dot,
            body_rate_feedforward_radps: body_rate_feedforward,
            angular_acceleration_radps2: tau,
            torque_body_nm: torque,
            e1_m: e1,
            e2_mps: e2,
            e3,
            e4_radps: e4,
            v4,
            v4_rate_predicted: -w3 - k4 * e4.norm_squared(),
            thrust_bound_active,
        }
    }

    /// The body-rate command of Section 4: `(T, [ω_d,x  ω_d,y  0])` (module doc).
    pub fn body_rate_command(&self, out: &TrackingOutput) -> (f64, Vector3<f64>) {
        let w = out.body_rate_feedforward_radps;
        let w = Vector3::new(w.x, w.y, 0.0);
        let n = w.norm();
        let max = self.gains.max_body_rate_radps;
        (out.thrust_n, if n > max { w * (max / n) } else { w })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paths::PathConfig;
    use nalgebra::UnitQuaternion;

    /// Every number of an output, in a fixed order.
    fn flatten(o: &TrackingOutput) -> Vec<f64> {
        let mut v = vec![o.thrust_n, o.desired_thrust_n, o.v4, o.v4_rate_predicted];
        for x in [
            o.r3d,
            o.r3d_rate,
            o.omega_d_radps,
            o.omega_d_rate_radps2,
            o.body_rate_feedforward_radps,
            o.angular_acceleration_radps2,
            o.torque_body_nm,
            o.e1_m,
            o.e2_mps,
            o.e3,
            o.e4_radps,
        ] {
            v.extend(x.iter());
        }
        v
    }

    /// Nominal cases: references and states of the kind the reference flights see, plus a
    /// reference accelerating straight up at 2 g (`p̈_d,z = -2g`, NED), which needs a large
    /// thrust and is far from the bound.
    fn nominal_cases() -> Vec<(QuadrotorState, PathSample)> {
        let path = PathConfig::Lemniscate32 {
            height_m: -1.5,
            center_m: [0.0, 0.0],
        }
        .build()
        .unwrap_or_else(|e| panic!("{e:?}"));
        let mut tilted = QuadrotorState::in_air(Vector3::new(1.9, 0.3, -1.2), 0.2, -0.1, 0.4);
        tilted.velocity_mps = Vector3::new(0.3, -0.4, 0.1);
        tilted.angular_velocity_radps = Vector3::new(0.5, -0.3, 0.2);
        let upside_down = QuadrotorState::in_air(
            Vector3::new(-5.0, 10.0, -10.0),
            std::f64::consts::PI,
            0.0,
            0.0,
        );
        let floor = QuadrotorState::at_rest_on_floor(Vector3::new(-1.0, 0.48, 0.0), 0.0);
        let mut on_ref = QuadrotorState::in_air(Vector3::new(0.0, 0.0, -1.0), 0.05, 0.02, 0.0);
        on_ref.attitude = UnitQuaternion::from_euler_angles(0.05, 0.02, 0.0);
        on_ref.velocity_mps = Vector3::new(0.0, 0.0, -1.0);
        let g = 9.81;
        let up_2g = PathSample {
            position: Vector3::new(0.0, 0.0, -1.0),
            velocity: Vector3::new(0.0, 0.0, -1.0),
            acceleration: Vector3::new(0.0, 0.0, -2.0 * g),
            jerk: Vector3::new(0.1, 0.0, 0.3),
            snap: Vector3::new(0.0, 0.2, 0.0),
        };
        vec![
            (tilted, path.sample(3.7)),
            (upside_down, path.sample(0.0)),
            (floor, PathSample::at_rest(Vector3::new(-1.0, 0.48, -1.6))),
            (on_ref, up_2g),
        ]
    }

    /// `flatten` of each of [`nominal_cases`], computed by the controller before the thrust bound
    /// existed (commit fdbe53b), as `f64::to_bits`.
    const GOLDEN: [[u64; 37]; 4] = [
        [
            0x3fefd3d9e5dbe47e,
            0x3ff05b20ff5f704c,
            0x4098ffbb67bcbfe6,
            0xc09912153b47b180,
            0x3fc1fe98db9d83bc,
            0xbfa7f8b26290fdc6,
            0x3fefa59253fa7c07,
            0x3fac12ab780b9416,
            0x3fd5742e9a4a61d9,
            0x3f8089f246dc5506,
            0x4044d17155566a71,
            0x404338b1c12bbece,
            0x3fa4f7f5591c8d1c,
            0xc05c5125c301508b,
            0x4051798fa16777d7,
            0x3fbf6ae4db8dd27d,
            0xbff409949f41fdeb,
            0x400246594e46e93e,
            0x3fa4f7f5591c8d1c,
            0xc0573304be6fabd8,
            0x40565ebcf0506ad7,
            0xbfc999999999999a,
            0xbfb7c57cb4ea9c25,
            0x3fb6e1a04bb02550,
            0xbf3a36e2eb1c432d,
            0x3fe648578fd44f3a,
            0xbfe5292a9d4de8dc,
            0x3fd3333333333334,
            0x3fe660c02a5720a2,
            0xbfd0c7f6f672f2e4,
            0x3fb999999999999a,
            0xbfc3a08749cbef66,
            0xbfc64e74de3c47a6,
            0xbf8c3e7b43bad200,
            0x40435f1827922534,
            0xc044917155566a71,
            0x0000000000000000,
        ],
        [
            0xbfe455bb4068e35a,
            0x3fe8ef127beb251c,
            0x40b4a64854b8f207,
            0xc0b4c3e8c5500528,
            0xbfd7cb38f936b7e2,
            0x3fdc619b1c4fcfaf,
            0x3fea1901df127e33,
            0x3fbe502a12d7ae49,
            0xbfbfad77b1684678,
            0x3fbf0b16180ffd0a,
            0x4052260d8b065aab,
            0xc051fd658d89d911,
            0x3f7aa5ff106ca22c,
            0x403290d2fb61a249,
            0xc03192a0371097e8,
            0x3f668eccc47bead9,
            0x40125b688303dcd5,
            0xc00ee022421ed9f8,
            0x3f7aa5ff106ca22c,
            0x404ba73a3eefcb6e,
            0xc04af64c1b049275,
            0x0000000000000000,
            0x3fac5121050e202f,
            0xbfab9bf3d1f033ab,
            0x0000000000000000,
            0xc01c000000000000,
            0x4024000000000000,
            0xc021000000000000,
            0xbc81a62633145c07,
            0xbfe0000000000000,
            0x0000000000000000,
            0x3fd7cb38f936b7e2,
            0xbfdc619b1c4fcfb1,
            0xbffd0c80ef893f1a,
            0xc051fd658d89d911,
            0xc052260d8b065aab,
            0x0000000000000000,
        ],
        [
            0x3ff0f71690222710,
            0x3ff0f71690222710,
            0x3ff06caca2b68fc3,
            0xc004564c5417ab0b,
            0x0000000000000000,
            0x0000000000000000,
            0x3ff0000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x3ff999999999999a,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
        ],
        [
            0x400782870fb30562,
            0x40078b4395810625,
            0x3fc8cbc35422b889,
            0xbfcc5182d5352f88,
            0x0000000000000000,
            0x0000000000000000,
            0x3ff0000000000000,
            0xbfa10ea91c453d4b,
            0x3fb32a07dd9d4fb5,
            0x0000000000000000,
            0xbfe2629b1cddeffa,
            0xbfcdddea70ac2691,
            0x3f2642580fd45360,
            0xc06e3042143911fc,
            0xc0582caf6781c43d,
            0x3f39b85ebe803053,
            0xbfe2629b1cddeffa,
            0xbfcdddea70ac2691,
            0x3f2642580fd45360,
            0xc06e3b0cbabb65c4,
            0xc058356e8a9ac99c,
            0x0000000000000000,
            0xbfcef4c9737005e8,
            0xbfb8ca2b8ffaa996,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x0000000000000000,
            0x3f9473fa8b038e1f,
            0xbfa996dea2ff643c,
            0xbf57bf9284e11a00,
            0xbfcdddea70ac2691,
            0x3fe2629b1cddeffa,
            0x0000000000000000,
        ],
    ];

    fn controller() -> TrackingController {
        TrackingController::new(TrackingGains::default(), QuadrotorParams::default())
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Away from the bound the controller computes, bit for bit, what it computed before the
    /// bound existed (so the reference flights do not change).
    #[test]
    fn nominal_references_give_the_unbounded_output_bit_for_bit() {
        let ctrl = controller();
        for (i, (state, pd)) in nominal_cases().into_iter().enumerate() {
            let out = ctrl.compute(&state, &pd);
            assert!(!out.thrust_bound_active, "case {i}");
            let bits: Vec<u64> = flatten(&out).iter().map(|x| x.to_bits()).collect();
            assert_eq!(bits, GOLDEN[i].to_vec(), "case {i}");
        }
    }

    /// A vehicle exactly on a reference that accelerates downwards (NED `+z`) at `g` (free fall:
    /// `f = 0`) or at `2g` (`f = -g u₃`: (47)-(48) would turn the vehicle upside down), or at
    /// `g - 1e-6` with a small horizontal part (`‖f‖ ≈ 1 cm/s²`, where `ṙ₃d = Π⊥ ḟ / ‖f‖` is
    /// ill-conditioned). The bound keeps `f_z ≥ min_vertical_thrust_mps2`: `r₃d` is a unit vector
    /// pointing down (upright vehicle), `T_d ≥ m f_min`, `ṙ₃d` and `ω̇_d` stay of the order of
    /// the reference's jerk and snap over `f_min`.
    #[test]
    fn downward_references_beyond_g_are_bounded_and_well_conditioned() {
        let ctrl = controller();
        let g = 9.81;
        let m = QuadrotorParams::default().mass_kg;
        let f_min = 0.2 * g;
        for pdd in [
            Vector3::new(0.0, 0.0, g),
            Vector3::new(0.0, 0.0, 2.0 * g),
            Vector3::new(0.01, 0.0, g - 1e-6),
        ] {
            let pd = PathSample {
                position: Vector3::new(0.0, 0.0, -1.0),
                velocity: Vector3::zeros(),
                acceleration: pdd,
                jerk: Vector3::new(1.0, 1.0, 1.0),
                snap: Vector3::new(1.0, -1.0, 1.0),
            };
            let state = QuadrotorState::in_air(pd.position, 0.0, 0.0, 0.0);
            let out = ctrl.compute(&state, &pd);
            assert!(out.thrust_bound_active, "{pdd}: the bound did not report");
            assert!(
                (out.r3d.norm() - 1.0).abs() < 1e-12,
                "{pdd}: |r3d| = {}",
                out.r3d.norm()
            );
            assert!(out.r3d.z > 0.0, "{pdd}: r3d = {} (upside down)", out.r3d);
            assert!(
                out.desired_thrust_n >= m * f_min * (1.0 - 1e-12),
                "{pdd}: T_d = {} N",
                out.desired_thrust_n
            );
            let jerk_bound = 3f64.sqrt() / f_min;
            assert!(
                out.r3d_rate.norm() <= jerk_bound,
                "{pdd}: |r3d_rate| = {} > {jerk_bound}",
                out.r3d_rate.norm()
            );
            assert!(
                out.omega_d_rate_radps2.iter().all(|x| x.is_finite())
                    && out.omega_d_rate_radps2.norm() < 1e3,
                "{pdd}: omega_d_rate = {}",
                out.omega_d_rate_radps2
            );
        }
    }
}
