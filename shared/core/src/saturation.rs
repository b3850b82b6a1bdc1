//! The K-saturation function of Definition 1 (Section 2.2), used element-wise by the trajectory
//! generator (11) and by the tracking controller (49)-(50).
//!
//! Definition 1 asks for a smooth increasing `σ_K: ℝ → ℝ` with `σ_K(0) = 0`, `s σ_K(s) > 0` for
//! `s ≠ 0` and `lim σ_K(s) = ±K` as `s → ±∞`. We use
//!
//! ```text
//! σ_K(s)  = K tanh(s / K)
//! σ_K'(s) = 1 - tanh²(s / K)                    (slope 1 at the origin, so σ_K(s) ≈ s near 0)
//! σ_K''(s) = -(2 / K) tanh(s / K) (1 - tanh²(s / K))
//! ∫₀ˢ σ_K = K² ln cosh(s / K)                   (the integral term of the Lyapunov function (55), (58))
//! ```
//!
//! | paper | code |
//! |---|---|
//! | `K` | [`Saturation::limit`] |
//! | `σ_K(s)` | [`Saturation::value`] |
//! | `∂σ_K/∂s` | [`Saturation::slope`] |
//!
//! ```
//! use echelon_core::saturation::Saturation;
//! let sat = Saturation::new(5.0).unwrap();
//! assert!((sat.value(0.01) - 0.01).abs() < 1e-6);
//! assert!(sat.value(1e9) <= 5.0);
//! ```

use nalgebra::SVector;

/// A K-saturation function `σ_K(s) = K tanh(s/K)` (Definition 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Saturation {
    /// `K`, the limit of `σ_K` at ±∞, in the unit of its argument (m for the generator's position
    /// error, m/s² for the controller's desired input). Paper: K = 5.
    limit: f64,
}

/// Why a [`Saturation`] could not be built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SaturationError {
    /// The limit K must be finite and strictly positive (Definition 1, property 3).
    NonPositiveLimit(f64),
}

impl std::fmt::Display for SaturationError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NonPositiveLimit(k) => {
                write!(f, "saturation limit K must be finite and > 0, got {k}")
            }
        }
    }
}

impl std::error::Error for SaturationError {}

impl Saturation {
    /// A saturation with limit `K` (`limit`), which must be finite and positive.
    pub fn new(limit: f64) -> Result<Self, SaturationError> {
        if limit.is_finite() && limit > 0.0 {
            Ok(Self { limit })
        } else {
            Err(SaturationError::NonPositiveLimit(limit))
        }
    }

    /// `K`.
    pub fn limit(&self) -> f64 {
        self.limit
    }

    /// `σ_K(s)`.
    pub fn value(&self, s: f64) -> f64 {
        self.limit * (s / self.limit).tanh()
    }

    /// `σ_K'(s) = dσ_K/ds`, in (0, 1].
    pub fn slope(&self, s: f64) -> f64 {
        let t = (s / self.limit).tanh();
        1.0 - t * t
    }

    /// `σ_K''(s) = d²σ_K/ds²`.
    pub fn curvature(&self, s: f64) -> f64 {
        let t = (s / self.limit).tanh();
        -2.0 / self.limit * t * (1.0 - t * t)
    }

    /// `∫₀ˢ σ_K(x) dx = K² ln cosh(s/K)`, computed without overflow for large `|s|`.
    pub fn integral(&self, s: f64) -> f64 {
        let x = (s / self.limit).abs();
        // ln cosh x = x + ln(1 + e^{-2x}) - ln 2, exact and overflow-free.
        let ln_cosh = x + (-2.0 * x).exp().ln_1p() - std::f64::consts::LN_2;
        self.limit * self.limit * ln_cosh
    }

    /// `σ(x)`, element-wise (11), (50).
    pub fn vector<const N: usize>(&self, x: &SVector<f64, N>) -> SVector<f64, N> {
        x.map(|s| self.value(s))
    }

    /// `∂σ(x)/∂x`, the diagonal of the Jacobian of the element-wise saturation.
    pub fn vector_slope<const N: usize>(&self, x: &SVector<f64, N>) -> SVector<f64, N> {
        x.map(|s| self.slope(s))
    }

    /// Second derivatives, element-wise.
    pub fn vector_curvature<const N: usize>(&self, x: &SVector<f64, N>) -> SVector<f64, N> {
        x.map(|s| self.curvature(s))
    }

    /// `Σ_i ∫₀^{x_i} σ_K`, the integral term of (58).
    pub fn vector_integral<const N: usize>(&self, x: &SVector<f64, N>) -> f64 {
        x.iter().map(|&s| self.integral(s)).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_limits() {
        for k in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(Saturation::new(k).is_err(), "K = {k}");
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let sat = Saturation::new(5.0).unwrap();
        let h = 1e-5;
        for i in -100..=100 {
            let s = f64::from(i) * 0.17;
            let d = (sat.value(s + h) - sat.value(s - h)) / (2.0 * h);
            assert!((d - sat.slope(s)).abs() < 1e-8, "slope at {s}");
            let dd = (sat.slope(s + h) - sat.slope(s - h)) / (2.0 * h);
            assert!((dd - sat.curvature(s)).abs() < 1e-8, "curvature at {s}");
            let di = (sat.integral(s + h) - sat.integral(s - h)) / (2.0 * h);
            assert!((di - sat.value(s)).abs() < 1e-6, "integral at {s}");
        }
    }
}
