//! The quadrotor trajectory-tracking controller of Section 3.2 (thrust (57), torque (70) with
//! (72)) and its body-rate variant of Section 4 (thrust and angular velocity).
//!
//! ```text
//! e₁ = p - p_d,  e₂ = R v - ṗ_d                                   (43), (44)
//! s = k₁ e₁ + k₂ e₂,   u* = -σ(s)                                 (49)
//! T_d = m ‖g u₃ - p̈_d - u*‖                                       (47), sign: see below
//! r₃d = (g u₃ - p̈_d - u*) / ‖g u₃ - p̈_d - u*‖                    (48)
//! T = r₃dᵀ r₃ T_d                                                 (57)
//! δ = k₂ ∂σ/∂s (a σ(s) - b e₂) + (k₂ - b) σ(s) + c e₂             (60)
//! ω_d = Rᵀ S(r₃d) ṙ₃d + S(u₃) Rᵀ (k₃ r₃d + (T_d/m) δ)             (66)
//! e₃ = r₃ - r₃d,  e₄ = S(u₃)(ω - ω_d)                             (61), (67)
//! τ = S(u₃)(k₄ e₄ + Rᵀ r₃d) - S(u₃)² ω̇_d + τ_z u₃,  τ_z = -k_z ω_z   (70), (72), see below
//! m_ext = J τ + ω × J ω                                           (41)
//! ```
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
//! (69) equal (71): substituting it leaves the terms `-e₄ᵀω̇_d - e₄ᵀS(u₃)ω̇_d - e₄ᵀS(u₃)Rᵀr₃d`.
//! Solving (69) = (71) for the x-y part of τ (S(u₃) is invertible on the x-y plane, with inverse
//! `-S(u₃)`) gives `Π(τ - ω̇_d) = S(u₃)(k₄ e₄ + Rᵀ r₃d)` with `Π = -S(u₃)²` the projection on x-y,
//! which is the law implemented above. With it, `V̇₄ = -W₃ - k₄‖e₄‖²` exactly (71); the tests
//! check that V₄ does not increase along a closed-loop run.
//!
//! **Sign of u* in (47)-(48).** As printed, (47)-(48) use `g u₃ - p̈_d + u*`. With `u*` of (49)
//! that is positive feedback: (46) holds only if `(T_d/m) r₃d = g u₃ - p̈_d - u*`, since
//! `ė₂ = -(T/m) r₃ + g u₃ - p̈_d` (the line above (45)). We implement `- u*`; a vehicle below its
//! reference then gets more thrust, not less, and (59) follows with `δ` of (60) unchanged.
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
//! `Rᵀ S(r₃d) Π⊥ p_d⁽⁴⁾ / ‖f‖`, at most `|p_d⁽⁴⁾| / (g - ‖p̈_d - u*‖)` rad/s² by (51) (a bound,
//! not a measurement; the virtual vehicle's snap itself is not computed).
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
    /// `k₃` (1/s²-like): pull of the thrust direction `r₃` to `r₃d` in (66). Paper: 10.
    pub k3: f64,
    /// `k₄` (1/s): angular-velocity error gain of (70). Paper: 0.5.
    pub k4: f64,
    /// `k_z` (1/s): yaw-rate damping of (72). Paper: 1.
    pub kz: f64,
    /// `K` (m/s²): saturation limit of `u*` (49); (51) asks `‖p̈_d - u*‖ < g`. Paper: 5.
    pub saturation_limit: f64,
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
            lyapunov_b: None,
            max_body_rate_radps: 3.0,
        }
    }
}

/// Why tracking gains are unusable.
#[derive(Debug, Clone, PartialEq)]
pub enum TrackingGainsError {
    /// A gain is not finite or not strictly positive.
    NotPositive { name: &'static str, value: f64 },
    /// `b` is outside `(0, k₂)`, so `P₀` or `Q₀` (Lemma 3) is not positive definite.
    LyapunovB { b: f64, k2: f64 },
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
    /// `V̇₄` predicted by (71): `-W₃ - k₄ ‖e₄‖²` (valid in torque mode with an exact model).
    pub v4_rate_predicted: f64,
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
        let f = u3 * g - pd.acceleration - ustar;
        let nf = f.norm().max(1e-9);
        let td = m * nf;
        let r3d = f / nf;
        let thrust = td * r3d.dot(&r3);
        let a = -r3 * (thrust / m) + u3 * g - pd.acceleration; // ė₂
        let sdot = e2 * k1 + a * k2;
        let ustar_dot = -sig1.component_mul(&sdot);
        let fdot = -pd.jerk - ustar_dot;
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
        let fddot = -pd.snap - ustar_ddot;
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

        // Lyapunov: V_σ (58), V₃ (63), V₄ (68) and the predicted V̇₄ (71).
        let e3 = r3 - r3d;
        let v_sigma = 0.5 * (ca * sig.dot(&sig) - 2.0 * cb * sig.dot(&e2) + cc * e2.dot(&e2))
            + sat.vector_integral(&s);
        let v4 = v_sigma + 0.5 * e3.dot(&e3) + 0.5 * e4.dot(&e4);
        let mut q_form = 0.0;
        for i in 0..3 {
            // [σᵢ e₂ᵢ] Q₀ [σᵢ e₂ᵢ]ᵀ per axis, Q₀ of Lemma 3 with c = k₁.
            let (x, y, d) = (sig[i], e2[i], sig1[i]);
            let q11 = k2 - cb + d * k2 * ca;
            let q12 = 0.5 * (cc - k1) - 0.5 * d * (k1 * ca + k2 * cb);
            let q22 = d * k1 * cb;
            q_form += q11 * x * x + 2.0 * q12 * x * y + q22 * y * y;
        }
        let w3 = q_form + k3 * r3.cross(&r3d).norm_squared();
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
