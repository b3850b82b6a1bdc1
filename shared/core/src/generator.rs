//! The leader-following trajectory generator of Section 2: the control law (20) with the integral
//! state (17) that drives the leader's position, seen from the virtual follower, to the distance
//! vector `d`; the vertical law (34); the initialisation of Section 2.6 with its trigger (35); and
//! the conditions of Section 2.3.
//!
//! ```text
//! e₁ = Rᵀ (p_L - p_F) - d                                         (2), (7)
//! ė₁ = -S(r)(e₁ + d) + Rᵀ ṗ_L - [u 0]ᵀ                            (8)
//! e₂ = σ(e₁) + (1/k₁)(-S(r) d + Rᵀ ṗ_L - [u 0]ᵀ)                  (12)
//! δ  = -S(r) Rᵀ ṗ_L + Rᵀ p̈_L,   Γ = [1 -d_y; 0 d_x]               (15)
//! ξ̇  = e₂                                                         (17)
//! μ  = [T τ]ᵀ = Γ⁻¹ (δ + k₁ σ̇(e₁) + k₁k₂ e₂ + k₁k₃ ξ)             (20)
//! e_z = p_Lz - p_Fz - d_z                                         (33)
//! p̈_Fz = σ_K(p̈_Lz) + σ_K(k_z1 e_z + k_z2 ė_z)                     (34)
//! ```
//!
//! | paper | code |
//! |---|---|
//! | `k₁, k₂, k₃` | [`GeneratorGains::k1`], [`GeneratorGains::k2`], [`GeneratorGains::k3`] |
//! | `k_z1, k_z2` | [`GeneratorGains::kz1`], [`GeneratorGains::kz2`] |
//! | `K` | [`GeneratorGains::saturation_limit`] |
//! | `d = [d_x d_y d_z]` | [`FormationOffset`] |
//! | `p_L, ṗ_L, p̈_L` | [`LeaderMotion`] |
//! | `ξ` | [`TrajectoryGenerator::integral_state`] |
//! | `ψ_r = ψ - ψ_L` | [`GeneratorErrors::psi_r_rad`] |
//!
//! The generator is a continuous-time system. [`TrajectoryGenerator::step`] integrates it with
//! classical Runge-Kutta (fixed sub-steps), evaluating the control law at every stage, while the
//! leader's motion is extrapolated over the step at constant acceleration from its latest
//! estimate.
//!
//! ```
//! use echelon_core::generator::*;
//! use nalgebra::Vector3;
//! let mut g = TrajectoryGenerator::new(GeneratorGains::default(),
//!     FormationOffset { dx_m: 0.35, dy_m: 0.35, dz_m: -0.3 }).unwrap();
//! let leader = LeaderMotion { position_m: Vector3::new(0.0, 0.0, -1.6), ..Default::default() };
//! g.initialise(&leader.position_m, 0.0);
//! g.step(&leader, 0.02);
//! assert!(g.errors(&leader).e1_m.norm() < 1e-9); // at rest at its formation place
//! ```

use crate::saturation::{Saturation, SaturationError};
use crate::virtual_vehicle::{VirtualInput, VirtualVehicle, VirtualVehicleRate, rotation, skew2};
use nalgebra::{Matrix2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Gains of the trajectory generator, (20) and (34). Defaults: the paper's lab experiment
/// (Section 4.1): k₁ = 0.3, k₂ = 1.1, k₃ = 0.17, k_z1 = 0.2, k_z2 = 1, K = 5.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeneratorGains {
    /// `k₁` (1/s): weight of the position error; sets how fast `e₁` decays once `e₂ ≈ 0` (21).
    /// Paper: 0.2 (Sections 2.4, 3.3), 0.3 (Section 4).
    pub k1: f64,
    /// `k₂` (1/s): damping of the velocity-like error `e₂` (22). Paper: 2 (2.4, 3.3), 1.1 (4).
    pub k2: f64,
    /// `k₃` (1/s²): integral gain on `ξ`, rejects constant disturbances (17), (18); 0 disables
    /// it. Paper: 0 (2.4, 3.3), 0.17 (4).
    pub k3: f64,
    /// `k_z1` (1/s²): vertical position gain of (34). Paper: 0.2.
    pub kz1: f64,
    /// `k_z2` (1/s): vertical velocity gain of (34). Paper: 2 (3.3), 1 (4).
    pub kz2: f64,
    /// `K` (m for σ(e₁); m/s² for the vertical law): the saturation limit of Definition 1.
    /// Paper: 5 (`p_max` in Section 4).
    pub saturation_limit: f64,
    /// RK4 sub-steps per call of [`TrajectoryGenerator::step`] (at 50 Hz: 4 sub-steps of 5 ms).
    pub substeps: u32,
}

impl Default for GeneratorGains {
    fn default() -> Self {
        Self::section_4()
    }
}

impl GeneratorGains {
    /// Section 2.4: k₁ = 0.2, k₂ = 2, k₃ = 0, K = 5 (vertical gains of Section 3.3).
    pub fn section_2_4() -> Self {
        Self {
            k1: 0.2,
            k2: 2.0,
            k3: 0.0,
            kz1: 0.2,
            kz2: 2.0,
            saturation_limit: 5.0,
            substeps: 4,
        }
    }

    /// Section 3.3 (formation): the same as 2.4 with k_z1 = 0.2, k_z2 = 2.
    pub fn section_3_3() -> Self {
        Self::section_2_4()
    }

    /// Section 4.1 (lab experiment): k₁ = 0.3, k₂ = 1.1, k₃ = 0.17, k_z1 = 0.2, k_z2 = 1, K = 5.
    pub fn section_4() -> Self {
        Self {
            k1: 0.3,
            k2: 1.1,
            k3: 0.17,
            kz1: 0.2,
            kz2: 1.0,
            saturation_limit: 5.0,
            substeps: 4,
        }
    }

    /// Checks every gain, naming the first bad one.
    pub fn validate(&self) -> Result<(), GeneratorError> {
        let positive = [
            ("k1", self.k1),
            ("k2", self.k2),
            ("kz1", self.kz1),
            ("kz2", self.kz2),
            ("saturation_limit", self.saturation_limit),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(GeneratorError::BadGain { name, value: v });
            }
        }
        if !(self.k3.is_finite() && self.k3 >= 0.0) {
            return Err(GeneratorError::BadGain {
                name: "k3",
                value: self.k3,
            });
        }
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(GeneratorError::BadGain {
                name: "substeps",
                value: f64::from(self.substeps),
            });
        }
        Ok(())
    }
}

/// The desired distance vector `d = [d_x d_y d_z]ᵀ` (7), (33): where the leader should be seen
/// from the virtual follower, in the follower's heading frame (x forward, y right) and down.
/// `d_x > 0` puts the leader ahead of the follower; `d_z < 0` puts the leader above it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct FormationOffset {
    /// `d_x`, m. Must not be 0: Γ (15) is singular there.
    pub dx_m: f64,
    /// `d_y`, m.
    pub dy_m: f64,
    /// `d_z`, m.
    pub dz_m: f64,
}

impl FormationOffset {
    /// `[d_x d_y]ᵀ`.
    pub fn horizontal(&self) -> Vector2<f64> {
        Vector2::new(self.dx_m, self.dy_m)
    }

    /// `Γ` of (15).
    pub fn gamma(&self) -> Matrix2<f64> {
        Matrix2::new(1.0, -self.dy_m, 0.0, self.dx_m)
    }
}

/// What a follower knows of its leader: position, velocity and acceleration in NED (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LeaderMotion {
    /// `p_L`, m.
    pub position_m: Vector3<f64>,
    /// `ṗ_L`, m/s.
    pub velocity_mps: Vector3<f64>,
    /// `p̈_L`, m/s².
    pub acceleration_mps2: Vector3<f64>,
}

impl LeaderMotion {
    /// The motion `dt_s` later, extrapolated at constant acceleration.
    pub fn extrapolated(&self, dt_s: f64) -> Self {
        Self {
            position_m: self.position_m
                + self.velocity_mps * dt_s
                + self.acceleration_mps2 * (0.5 * dt_s * dt_s),
            velocity_mps: self.velocity_mps + self.acceleration_mps2 * dt_s,
            acceleration_mps2: self.acceleration_mps2,
        }
    }

    /// Whether every number is finite.
    pub fn is_finite(&self) -> bool {
        self.position_m.iter().all(|x| x.is_finite())
            && self.velocity_mps.iter().all(|x| x.is_finite())
            && self.acceleration_mps2.iter().all(|x| x.is_finite())
    }
}

/// The generator's errors at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GeneratorErrors {
    /// `e₁` (7), m, in the virtual follower's frame.
    pub e1_m: Vector2<f64>,
    /// `e₂` (12), m (it is `σ(e₁)` plus a velocity over `k₁`).
    pub e2: Vector2<f64>,
    /// `e_z` (33), m.
    pub e_z_m: f64,
    /// `ė_z`, m/s.
    pub e_z_rate_mps: f64,
    /// `ψ_r = ψ - ψ_L` (27) wrapped to (-π, π], rad; 0 when the leader is not moving. The zero
    /// dynamics behind it, the equilibrium `[u r]ᵀ = Γ⁻¹ Rᵀ ṗ_L` of (24) (printed `[u ψ]ᵀ`; from
    /// (8) with `e₁ = ė₁ = 0` the second component is the yaw rate `r`) and (26), are not
    /// computed: (20) reaches them by itself, and only `ψ_r` is reported.
    pub psi_r_rad: f64,
}

/// Why a generator could not be built.
#[derive(Debug, Clone, PartialEq)]
pub enum GeneratorError {
    /// `d_x = 0` makes Γ (15) singular: the control law (20) does not exist.
    ZeroLongitudinalOffset,
    /// An offset component is not finite.
    NonFiniteOffset {
        /// The component's field name in [`FormationOffset`] (`dx_m`, `dy_m` or `dz_m`).
        name: &'static str,
        /// The offending value, m.
        value: f64,
    },
    /// A gain is not finite, or not positive (k₃ may be 0).
    BadGain {
        /// The gain's field name in [`GeneratorGains`] (e.g. `k1`, `saturation_limit`).
        name: &'static str,
        /// The offending value (for `substeps`, the count converted to `f64`).
        value: f64,
    },
}

impl std::fmt::Display for GeneratorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::ZeroLongitudinalOffset => write!(
                f,
                "d_x = 0: the matrix Gamma of eq (15) is singular, choose a non-zero longitudinal offset"
            ),
            Self::NonFiniteOffset { name, value } => {
                write!(f, "offset {name} must be finite, got {value}")
            }
            Self::BadGain { name, value } => write!(
                f,
                "generator gain {name} must be finite and positive (k3 may be 0), got {value}"
            ),
        }
    }
}

impl std::error::Error for GeneratorError {}

impl From<SaturationError> for GeneratorError {
    fn from(e: SaturationError) -> Self {
        match e {
            SaturationError::NonPositiveLimit(v) => Self::BadGain {
                name: "saturation_limit",
                value: v,
            },
        }
    }
}

/// A condition of Section 2.3 that the formation does not meet: reported, not fatal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GeneratorWarning {
    /// Lemma 2 needs `|d_x κ_L| < 1`; otherwise `ψ_r` diverges (the follower cannot turn as fast as
    /// the leader).
    CurvatureTooHigh {
        /// `d_x` of the offset, m.
        dx_m: f64,
        /// `κ_L,max`: the maximum curvature of the leader's horizontal path, 1/m.
        max_curvature_per_m: f64,
        /// `|d_x κ_L,max|` (dimensionless), which is ≥ 1 here.
        product: f64,
    },
    /// The no-inversion bound (31), `arcsin |d_x κ_L| < atan2(d_x, |d_y|)`, does not hold: the
    /// virtual follower may reverse its direction of motion.
    InversionPossible {
        /// Left side of (31), `arcsin |d_x κ_L,max|`, rad.
        lhs_rad: f64,
        /// Right side of (31), `atan2(d_x, |d_y|)`, rad.
        rhs_rad: f64,
    },
}

impl std::fmt::Display for GeneratorWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::CurvatureTooHigh {
                dx_m,
                max_curvature_per_m,
                product,
            } => write!(
                f,
                "|d_x * kappa_L| = |{dx_m} m * {max_curvature_per_m:.4} 1/m| = {product:.4} >= 1: \
                 Lemma 2 does not hold, the angular distance psi_r may diverge"
            ),
            Self::InversionPossible { lhs_rad, rhs_rad } => write!(
                f,
                "no-inversion bound (31) fails: arcsin|d_x kappa_L| = {lhs_rad:.4} rad >= \
                 atan2(d_x, |d_y|) = {rhs_rad:.4} rad; the follower may reverse direction"
            ),
        }
    }
}

/// The conditions of Section 2.3 for an offset `d` and the maximum curvature of the leader's
/// horizontal path `κ_L,max` (1/m): Lemma 2 (`|d_x κ_L| < 1`) and the no-inversion bound (31).
pub fn check_conditions(
    offset: &FormationOffset,
    max_curvature_per_m: f64,
) -> Vec<GeneratorWarning> {
    let mut out = Vec::new();
    let product = (offset.dx_m * max_curvature_per_m).abs();
    if product >= 1.0 {
        out.push(GeneratorWarning::CurvatureTooHigh {
            dx_m: offset.dx_m,
            max_curvature_per_m,
            product,
        });
    } else {
        let lhs = product.asin();
        let rhs = offset.dx_m.atan2(offset.dy_m.abs());
        if lhs >= rhs {
            out.push(GeneratorWarning::InversionPossible {
                lhs_rad: lhs,
                rhs_rad: rhs,
            });
        }
    }
    out
}

/// The trigger (35): true when the leader and every follower are within `e_max_m` of their initial
/// references.
pub fn trigger(start_errors_m: impl IntoIterator<Item = f64>, e_max_m: f64) -> bool {
    start_errors_m.into_iter().all(|e| e < e_max_m)
}

/// The Lyapunov function `V₃` of (18) with the disturbance `b = 0`:
/// `V₃ = ‖e₁‖²/(2k₁) + ‖e₂‖²/(2k₂) + k₃‖ξ‖²/(2k₂)`: `V₁ = ‖e₁‖²/(2k₁)` (9) is the first term,
/// `V₂ = V₁ + ‖e₂‖²/(2k₂)` (13) the first two, and (18) adds the integral term. Theorem 1: along
/// (21)-(23), `V̇₃ = -e₁ᵀσ(e₁) + e₁ᵀe₂ - ‖e₂‖² ≤ 0` once `‖e₂‖ ≤ (√2/2) K`.
pub fn lyapunov_v3(errors: &GeneratorErrors, xi: &Vector2<f64>, gains: &GeneratorGains) -> f64 {
    errors.e1_m.norm_squared() / (2.0 * gains.k1)
        + errors.e2.norm_squared() / (2.0 * gains.k2)
        + gains.k3 * xi.norm_squared() / (2.0 * gains.k2)
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut x = a.rem_euclid(two_pi);
    if x > std::f64::consts::PI {
        x -= two_pi;
    }
    x
}

/// One virtual follower and its generator state.
#[derive(Debug, Clone)]
pub struct TrajectoryGenerator {
    gains: GeneratorGains,
    offset: FormationOffset,
    saturation: Saturation,
    gamma_inv: Matrix2<f64>,
    vehicle: VirtualVehicle,
    /// `ξ` (17).
    xi: Vector2<f64>,
    /// The input applied at the end of the last step, which feeds the reference's acceleration.
    last_input: VirtualInput,
}

impl TrajectoryGenerator {
    /// A generator for offset `d` with `gains`. Fails on `d_x = 0` (Γ singular) and on bad gains.
    pub fn new(gains: GeneratorGains, offset: FormationOffset) -> Result<Self, GeneratorError> {
        gains.validate()?;
        for (name, value) in [
            ("dx_m", offset.dx_m),
            ("dy_m", offset.dy_m),
            ("dz_m", offset.dz_m),
        ] {
            if !value.is_finite() {
                return Err(GeneratorError::NonFiniteOffset { name, value });
            }
        }
        if offset.dx_m == 0.0 {
            return Err(GeneratorError::ZeroLongitudinalOffset);
        }
        let gamma_inv = offset
            .gamma()
            .try_inverse()
            .ok_or(GeneratorError::ZeroLongitudinalOffset)?;
        Ok(Self {
            gains,
            offset,
            saturation: Saturation::new(gains.saturation_limit)?,
            gamma_inv,
            vehicle: VirtualVehicle::default(),
            xi: Vector2::zeros(),
            last_input: VirtualInput::default(),
        })
    }

    /// The gains.
    pub fn gains(&self) -> &GeneratorGains {
        &self.gains
    }

    /// The offset `d`.
    pub fn offset(&self) -> &FormationOffset {
        &self.offset
    }

    /// The virtual follower's state.
    pub fn vehicle(&self) -> &VirtualVehicle {
        &self.vehicle
    }

    /// Overrides the virtual follower's state (Section 2.4 starts from given states).
    pub fn set_vehicle(&mut self, vehicle: VirtualVehicle) {
        self.vehicle = vehicle;
    }

    /// `ξ` (17).
    pub fn integral_state(&self) -> Vector2<f64> {
        self.xi
    }

    /// The input applied at the end of the last step.
    pub fn last_input(&self) -> &VirtualInput {
        &self.last_input
    }

    /// The initialisation of Section 2.6: `ψ_r(0) = 0` and zero error with respect to a leader at
    /// rest at `leader_position_m` whose motion will start along `leader_heading_rad`: the virtual
    /// follower is placed at `p_L - R(ψ_L) d`, heading `ψ_L`, at rest, with `ξ = 0`.
    pub fn initialise(&mut self, leader_position_m: &Vector3<f64>, leader_heading_rad: f64) {
        let r = rotation(leader_heading_rad);
        let xy = leader_position_m.xy() - r * self.offset.horizontal();
        self.vehicle = VirtualVehicle {
            position_xy_m: xy,
            z_m: leader_position_m.z - self.offset.dz_m,
            heading_rad: leader_heading_rad,
            speed_mps: 0.0,
            yaw_rate_radps: 0.0,
            vz_mps: 0.0,
        };
        self.xi = Vector2::zeros();
        self.last_input = VirtualInput::default();
    }

    /// The errors (7), (12), (33) and `ψ_r` for the current state and a leader's motion.
    pub fn errors(&self, leader: &LeaderMotion) -> GeneratorErrors {
        let (e1, _) = self.position_error(&self.vehicle, leader);
        let e2 = self.velocity_error(&self.vehicle, leader, &e1);
        let v_l = leader.velocity_mps.xy();
        let psi_r = if v_l.norm() > 1e-6 {
            wrap_angle(self.vehicle.heading_rad - v_l.y.atan2(v_l.x))
        } else {
            0.0
        };
        GeneratorErrors {
            e1_m: e1,
            e2,
            e_z_m: leader.position_m.z - self.vehicle.z_m - self.offset.dz_m,
            e_z_rate_mps: leader.velocity_mps.z - self.vehicle.vz_mps,
            psi_r_rad: psi_r,
        }
    }

    /// `e₁` (7) and `ė₁` (8).
    fn position_error(
        &self,
        vv: &VirtualVehicle,
        leader: &LeaderMotion,
    ) -> (Vector2<f64>, Vector2<f64>) {
        let rt = vv.rotation().transpose();
        let d = self.offset.horizontal();
        let e1 = rt * (leader.position_m.xy() - vv.position_xy_m) - d;
        let e1_dot = -skew2(vv.yaw_rate_radps) * (e1 + d) + rt * leader.velocity_mps.xy()
            - Vector2::new(vv.speed_mps, 0.0);
        (e1, e1_dot)
    }

    /// `e₂` (12).
    fn velocity_error(
        &self,
        vv: &VirtualVehicle,
        leader: &LeaderMotion,
        e1: &Vector2<f64>,
    ) -> Vector2<f64> {
        let rt = vv.rotation().transpose();
        let d = self.offset.horizontal();
        self.saturation.vector(e1)
            + (-skew2(vv.yaw_rate_radps) * d + rt * leader.velocity_mps.xy()
                - Vector2::new(vv.speed_mps, 0.0))
                / self.gains.k1
    }

    /// The control law (20) and the vertical law (34) for state `(vv, ξ)` and the leader's motion.
    pub fn control(
        &self,
        vv: &VirtualVehicle,
        xi: &Vector2<f64>,
        leader: &LeaderMotion,
    ) -> (VirtualInput, Vector2<f64>) {
        let g = &self.gains;
        let rt = vv.rotation().transpose();
        let (e1, e1_dot) = self.position_error(vv, leader);
        let e2 = self.velocity_error(vv, leader, &e1);
        let delta = -skew2(vv.yaw_rate_radps) * rt * leader.velocity_mps.xy()
            + rt * leader.acceleration_mps2.xy();
        let sigma_dot = self.saturation.vector_slope(&e1).component_mul(&e1_dot);
        let mu =
            self.gamma_inv * (delta + sigma_dot * g.k1 + e2 * (g.k1 * g.k2) + xi * (g.k1 * g.k3));
        let e_z = leader.position_m.z - vv.z_m - self.offset.dz_m;
        let e_z_dot = leader.velocity_mps.z - vv.vz_mps;
        let sat = &self.saturation;
        let az = sat.value(leader.acceleration_mps2.z) + sat.value(g.kz1 * e_z + g.kz2 * e_z_dot);
        (
            VirtualInput {
                forward_accel_mps2: mu.x,
                yaw_accel_radps2: mu.y,
                z_accel_mps2: az,
            },
            e2,
        )
    }

    /// Advances the generator by `dt_s` with the leader's latest motion, extrapolated over the
    /// step at constant acceleration; RK4 with `gains.substeps` sub-steps, the control law
    /// evaluated at every stage. Non-finite input leaves the state untouched and returns false.
    pub fn step(&mut self, leader: &LeaderMotion, dt_s: f64) -> bool {
        if !(leader.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
            return false;
        }
        let n = self.gains.substeps;
        let h = dt_s / f64::from(n);
        let mut vv = self.vehicle;
        let mut xi = self.xi;
        let eval = |vv: &VirtualVehicle, xi: &Vector2<f64>, t: f64| {
            let l = leader.extrapolated(t);
            let (input, e2) = self.control(vv, xi, &l);
            (vv.rate(&input), e2)
        };
        for i in 0..n {
            let t0 = f64::from(i) * h;
            let (k1, x1) = eval(&vv, &xi, t0);
            let (k2, x2) = eval(
                &vv.advanced(&k1, h / 2.0),
                &(xi + x1 * (h / 2.0)),
                t0 + h / 2.0,
            );
            let (k3, x3) = eval(
                &vv.advanced(&k2, h / 2.0),
                &(xi + x2 * (h / 2.0)),
                t0 + h / 2.0,
            );
            let (k4, x4) = eval(&vv.advanced(&k3, h), &(xi + x3 * h), t0 + h);
            let k = VirtualVehicleRate::weighted(&[
                (1.0 / 6.0, k1),
                (2.0 / 6.0, k2),
                (2.0 / 6.0, k3),
                (1.0 / 6.0, k4),
            ]);
            vv = vv.advanced(&k, h);
            xi += (x1 + x2 * 2.0 + x3 * 2.0 + x4) * (h / 6.0);
        }
        if !vv.is_finite() || !xi.iter().all(|x| x.is_finite()) {
            return false;
        }
        self.vehicle = vv;
        self.xi = xi;
        let (input, _) = self.control(&vv, &xi, &leader.extrapolated(dt_s));
        self.last_input = input;
        true
    }

    /// The reference handed to the tracking controller: the virtual follower's position, velocity
    /// (4) and acceleration (its derivative), exact; its jerk `R [Ṫ - u r²   2 T r + u τ]ᵀ` with
    /// the unknown input rates `Ṫ` and `p⃛_Fz` (they need the leader's jerk, which no follower
    /// observes) taken as zero; its snap as zero. The neglected terms are bounded by the rate of
    /// change of the control law (20), small for the smooth formations of the paper (the
    /// single-process tests track within 2 cm: worst 1.6 cm in
    /// `section_4_experiment_converges_and_holds_the_formation`, 1.8 cm in the cascade). A backward difference of the inputs was tried
    /// and rejected: with a noisy leader it amplifies the noise by the frame rate (measured:
    /// followers 0.9 m behind at 500 Hz with the Section 3.3 noise).
    pub fn reference(&self) -> crate::paths::PathSample {
        let vv = &self.vehicle;
        crate::paths::PathSample {
            position: vv.position_m(),
            velocity: vv.velocity_mps(),
            acceleration: vv.acceleration_mps2(&self.last_input),
            jerk: vv.jerk_mps3(&self.last_input, 0.0, 0.0),
            snap: Vector3::zeros(),
        }
    }
}
