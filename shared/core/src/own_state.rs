//! The estimator of a vehicle's own position and velocity from its motion-capture measurements,
//! the input of its tracking controller (43)-(44).
//!
//! A Kalman filter per axis on the double integrator `ṗ = v`, `v̇ = a + w`, driven by the
//! acceleration the vehicle's own last command produces under the model (38), (40),
//! `a = -(T/m) r₃ + g u₃` with `r₃` from the measured attitude, and by a white disturbance `w` of
//! density [`OwnStateConfig::disturbance_mps2_per_rthz`]. It is corrected by the measured position
//! and, with the full-state measurement model of Section 3.3, by the measured velocity, each with
//! the noise the motion-capture model states. With the paper's 0.1 m/s velocity noise fed straight
//! to the controller, the `(T_d/m) δ` term of (66) turns it into rad/s of attitude jitter and the
//! formation of Section 3.3 breaks its 0.1 m bound (measured at 50 Hz: ±0.22 m). Through this
//! filter it improves to ±0.12-0.15 m at 50 Hz, still outside the bound; with the paper's noise
//! sampled at 500 Hz, as the Section 3.3 scenario does, it holds it (±0.03 m, test
//! `section_3_3_formation_holds_its_distances_under_the_papers_noise`).

use nalgebra::{Matrix2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Settings of the own-state filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OwnStateConfig {
    /// Density of the unmodelled acceleration, (m/s²)/√Hz. Default 1.
    pub disturbance_mps2_per_rthz: f64,
}

impl Default for OwnStateConfig {
    fn default() -> Self {
        Self {
            disturbance_mps2_per_rthz: 1.0,
        }
    }
}

/// The filter.
#[derive(Debug, Clone)]
pub struct OwnStateFilter {
    config: OwnStateConfig,
    position_sigma_m: f64,
    velocity_sigma_mps: Option<f64>,
    /// Per axis `[p, v]`.
    state: [Vector2<f64>; 3],
    /// Covariance, the same for the three axes.
    covariance: Matrix2<f64>,
    last_time_s: Option<f64>,
}

impl OwnStateFilter {
    /// A filter for measurements with position noise `position_sigma_m` and, when measured,
    /// velocity noise `velocity_sigma_mps`. Zero sigmas are floored at 0.1 mm and 1 mm/s.
    pub fn new(
        config: OwnStateConfig,
        position_sigma_m: f64,
        velocity_sigma_mps: Option<f64>,
    ) -> Self {
        Self {
            config,
            position_sigma_m: position_sigma_m.max(1e-4),
            velocity_sigma_mps: velocity_sigma_mps.map(|s| s.max(1e-3)),
            state: [Vector2::zeros(); 3],
            covariance: Matrix2::identity(),
            last_time_s: None,
        }
    }

    /// Forgets everything (the next measurement initialises the filter).
    pub fn reset(&mut self) {
        self.last_time_s = None;
    }

    /// Predicts to `time_s` under `acceleration_mps2` and corrects with the measurement. Returns
    /// the estimated position and velocity. Non-finite input is ignored.
    pub fn update(
        &mut self,
        time_s: f64,
        acceleration_mps2: &Vector3<f64>,
        position_m: &Vector3<f64>,
        velocity_mps: Option<&Vector3<f64>>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let finite = time_s.is_finite()
            && position_m.iter().all(|x| x.is_finite())
            && acceleration_mps2.iter().all(|x| x.is_finite())
            && velocity_mps.is_none_or(|v| v.iter().all(|x| x.is_finite()));
        let Some(t0) = self.last_time_s.filter(|_| finite) else {
            if finite {
                let v = velocity_mps.copied().unwrap_or_else(Vector3::zeros);
                for i in 0..3 {
                    self.state[i] = Vector2::new(position_m[i], v[i]);
                }
                let sv = self.velocity_sigma_mps.unwrap_or(1.0);
                self.covariance = Matrix2::new(self.position_sigma_m.powi(2), 0.0, 0.0, sv * sv);
                self.last_time_s = Some(time_s);
            }
            return self.estimate();
        };
        let dt = time_s - t0;
        if !(dt > 0.0 && dt < 1.0) {
            self.last_time_s = None;
            return self.update(time_s, acceleration_mps2, position_m, velocity_mps);
        }
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        let q = self.config.disturbance_mps2_per_rthz.powi(2);
        let qm = Matrix2::new(dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt) * q;
        let p_pred = f * self.covariance * f.transpose() + qm;
        let rp = self.position_sigma_m.powi(2);
        let (gain, new_cov) = match (self.velocity_sigma_mps, velocity_mps) {
            (Some(sv), Some(_)) => {
                let s = p_pred + Matrix2::new(rp, 0.0, 0.0, sv * sv);
                let k = p_pred * s.try_inverse().unwrap_or_else(Matrix2::zeros);
                (k, (Matrix2::identity() - k) * p_pred)
            }
            _ => {
                let s = p_pred[(0, 0)] + rp;
                let k = Matrix2::new(p_pred[(0, 0)] / s, 0.0, p_pred[(1, 0)] / s, 0.0);
                let h = Matrix2::new(1.0, 0.0, 0.0, 0.0);
                (k, (Matrix2::identity() - k * h) * p_pred)
            }
        };
        for i in 0..3 {
            let a = acceleration_mps2[i];
            let x = f * self.state[i] + Vector2::new(0.5 * dt * dt * a, dt * a);
            let z = Vector2::new(position_m[i], velocity_mps.map_or(x.y, |v| v[i]));
            self.state[i] = x + gain * (z - x);
        }
        self.covariance = new_cov;
        self.last_time_s = Some(time_s);
        self.estimate()
    }

    /// The current estimate: position (m) and velocity (m/s), NED.
    pub fn estimate(&self) -> (Vector3<f64>, Vector3<f64>) {
        (
            Vector3::new(self.state[0].x, self.state[1].x, self.state[2].x),
            Vector3::new(self.state[0].y, self.state[1].y, self.state[2].y),
        )
    }
}
