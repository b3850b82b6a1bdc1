//! The virtual follower of Section 2.1, eqs (1) and (3)-(6), extended with the vertical channel of
//! Section 2.5 (34).
//!
//! The horizontal part is a unicycle on SE(2) actuated in forward acceleration and angular
//! acceleration; the vertical part is a double integrator. In the inertial NED frame:
//!
//! ```text
//! R(ψ) = [cos ψ  -sin ψ; sin ψ  cos ψ]       (1)
//! Ṙ    = R S(r)                              (3)  ⇔  ψ̇ = r
//! ṗ_F  = R [u 0]ᵀ                            (4)
//! u̇    = T                                   (5)
//! ṙ    = τ                                   (6)
//! p̈_Fz = a_z                                 (34), the vertical law's output
//! ```
//!
//! | paper | code |
//! |---|---|
//! | `p_F` (2-D) | [`VirtualVehicle::position_xy_m`] |
//! | `p_Fz` | [`VirtualVehicle::z_m`] |
//! | `ψ` | [`VirtualVehicle::heading_rad`] |
//! | `u` | [`VirtualVehicle::speed_mps`] |
//! | `r` | [`VirtualVehicle::yaw_rate_radps`] |
//! | `ṗ_Fz` | [`VirtualVehicle::vz_mps`] |
//! | `T`, `τ` | [`VirtualInput::forward_accel_mps2`], [`VirtualInput::yaw_accel_radps2`] |
//!
//! The heading is the virtual vehicle's orientation in the x-y plane of NED, measured from north
//! (x) towards east (y).

use nalgebra::{Matrix2, Vector2, Vector3};

/// State of one virtual follower (Section 2.1 and 2.5).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VirtualVehicle {
    /// `p_F`: horizontal position in NED (x north, y east), m.
    pub position_xy_m: Vector2<f64>,
    /// `p_Fz`: vertical position, NED (down positive, so heights are negative), m.
    pub z_m: f64,
    /// `ψ`: heading, rad.
    pub heading_rad: f64,
    /// `u`: forward speed along the virtual vehicle's x axis, m/s.
    pub speed_mps: f64,
    /// `r`: yaw rate, rad/s.
    pub yaw_rate_radps: f64,
    /// `ṗ_Fz`: vertical velocity (down positive), m/s.
    pub vz_mps: f64,
}

/// The virtual vehicle's inputs: `μ = [T τ]ᵀ` of (15) and the vertical acceleration of (34).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VirtualInput {
    /// `T`: forward acceleration `u̇`, m/s² (5).
    pub forward_accel_mps2: f64,
    /// `τ`: angular acceleration `ṙ`, rad/s² (6).
    pub yaw_accel_radps2: f64,
    /// `p̈_Fz`: vertical acceleration (down positive), m/s² (34).
    pub z_accel_mps2: f64,
}

/// Time derivative of the virtual vehicle's state, in the same layout as [`VirtualVehicle`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VirtualVehicleRate {
    /// `ṗ_F = R [u 0]ᵀ` (4): rate of [`VirtualVehicle::position_xy_m`], NED, m/s.
    pub velocity_xy_mps: Vector2<f64>,
    /// `ṗ_Fz`: rate of [`VirtualVehicle::z_m`] (down positive), m/s.
    pub vz_mps: f64,
    /// `ψ̇ = r` (3): rate of [`VirtualVehicle::heading_rad`], rad/s.
    pub yaw_rate_radps: f64,
    /// `u̇ = T` (5): rate of [`VirtualVehicle::speed_mps`], m/s².
    pub forward_accel_mps2: f64,
    /// `ṙ = τ` (6): rate of [`VirtualVehicle::yaw_rate_radps`], rad/s².
    pub yaw_accel_radps2: f64,
    /// `p̈_Fz` (34): rate of [`VirtualVehicle::vz_mps`] (down positive), m/s².
    pub z_accel_mps2: f64,
}

/// `R(ψ)` of (1).
pub fn rotation(heading_rad: f64) -> Matrix2<f64> {
    let (s, c) = heading_rad.sin_cos();
    Matrix2::new(c, -s, s, c)
}

/// `S(x)` of Section 2.1: the 2-D skew-symmetric matrix `[0 -x; x 0]`.
pub fn skew2(x: f64) -> Matrix2<f64> {
    Matrix2::new(0.0, -x, x, 0.0)
}

impl VirtualVehicle {
    /// `R(ψ)`.
    pub fn rotation(&self) -> Matrix2<f64> {
        rotation(self.heading_rad)
    }

    /// Full 3-D position in NED, m.
    pub fn position_m(&self) -> Vector3<f64> {
        Vector3::new(self.position_xy_m.x, self.position_xy_m.y, self.z_m)
    }

    /// `ṗ_F = R [u 0]ᵀ` (4) with the vertical velocity, NED, m/s.
    pub fn velocity_mps(&self) -> Vector3<f64> {
        let v = self.rotation() * Vector2::new(self.speed_mps, 0.0);
        Vector3::new(v.x, v.y, self.vz_mps)
    }

    /// `p̈_F = R [T  u r]ᵀ` (derivative of (4) using (3) and (5)) with the vertical acceleration,
    /// NED, m/s².
    pub fn acceleration_mps2(&self, input: &VirtualInput) -> Vector3<f64> {
        let a = self.rotation()
            * Vector2::new(
                input.forward_accel_mps2,
                self.speed_mps * self.yaw_rate_radps,
            );
        Vector3::new(a.x, a.y, input.z_accel_mps2)
    }

    /// `p⃛_F = R [Ṫ - u r²   2 T r + u τ]ᵀ`, the third derivative of (4), given the rates of the
    /// inputs `Ṫ` (m/s³) and of the vertical acceleration (m/s³).
    pub fn jerk_mps3(
        &self,
        input: &VirtualInput,
        forward_jerk_mps3: f64,
        z_jerk_mps3: f64,
    ) -> Vector3<f64> {
        let (u, r) = (self.speed_mps, self.yaw_rate_radps);
        let j = self.rotation()
            * Vector2::new(
                forward_jerk_mps3 - u * r * r,
                2.0 * input.forward_accel_mps2 * r + u * input.yaw_accel_radps2,
            );
        Vector3::new(j.x, j.y, z_jerk_mps3)
    }

    /// The right-hand side of (3)-(6) and of the vertical double integrator.
    pub fn rate(&self, input: &VirtualInput) -> VirtualVehicleRate {
        let v = self.velocity_mps();
        VirtualVehicleRate {
            velocity_xy_mps: v.xy(),
            vz_mps: self.vz_mps,
            yaw_rate_radps: self.yaw_rate_radps,
            forward_accel_mps2: input.forward_accel_mps2,
            yaw_accel_radps2: input.yaw_accel_radps2,
            z_accel_mps2: input.z_accel_mps2,
        }
    }

    /// `self + dt · rate`, the building block of the generator's Runge-Kutta step.
    pub fn advanced(&self, rate: &VirtualVehicleRate, dt_s: f64) -> Self {
        Self {
            position_xy_m: self.position_xy_m + rate.velocity_xy_mps * dt_s,
            z_m: self.z_m + rate.vz_mps * dt_s,
            heading_rad: self.heading_rad + rate.yaw_rate_radps * dt_s,
            speed_mps: self.speed_mps + rate.forward_accel_mps2 * dt_s,
            yaw_rate_radps: self.yaw_rate_radps + rate.yaw_accel_radps2 * dt_s,
            vz_mps: self.vz_mps + rate.z_accel_mps2 * dt_s,
        }
    }

    /// Whether every number is finite.
    pub fn is_finite(&self) -> bool {
        self.position_xy_m.iter().all(|x| x.is_finite())
            && [
                self.z_m,
                self.heading_rad,
                self.speed_mps,
                self.yaw_rate_radps,
                self.vz_mps,
            ]
            .iter()
            .all(|x| x.is_finite())
    }
}

impl VirtualVehicleRate {
    /// `Σ wᵢ kᵢ`, to combine Runge-Kutta stages.
    pub fn weighted(stages: &[(f64, VirtualVehicleRate)]) -> Self {
        let mut out = Self::default();
        for (w, k) in stages {
            out.velocity_xy_mps += k.velocity_xy_mps * *w;
            out.vz_mps += k.vz_mps * w;
            out.yaw_rate_radps += k.yaw_rate_radps * w;
            out.forward_accel_mps2 += k.forward_accel_mps2 * w;
            out.yaw_accel_radps2 += k.yaw_accel_radps2 * w;
            out.z_accel_mps2 += k.z_accel_mps2 * w;
        }
        out
    }
}
