//! Leader-state estimators: position, velocity and acceleration of the leader from its
//! motion-capture position samples (50 Hz in the paper, Section 4).
//!
//! The trajectory generator needs `p_L`, `ṗ_L` and `p̈_L` (Section 2.1; `δ` in eq. (15), the
//! control law (20), and the vertical law (34) uses `p̈_Lz`), but the follower only observes the
//! leader's position. Section 4 reports that single differences of the (VICON pre-filtered)
//! position give a clean velocity, that double differences are too noisy for the acceleration,
//! and that the best trade-off was a 100-coefficient moving-average filter, with a delay of about
//! 1 s. [`MovingAverage`] reproduces that; [`Kalman`] and [`SavitzkyGolay`] are the improvements.
//!
//! ## Symbols
//! | paper | code |
//! |---|---|
//! | `p_L` | [`LeaderEstimate::position_m`] |
//! | `ṗ_L` | [`LeaderEstimate::velocity_mps`] |
//! | `p̈_L` | [`LeaderEstimate::acceleration_mps2`] |
//! | 50 Hz VICON rate | `sample_rate_hz` of [`EstimatorConfig::build`] |
//! | 100 MA coefficients | [`EstimatorConfig::MovingAverage::taps`] |
//!
//! ## Measured performance
//! Numbers from `estimator_table` in `tests/estimator.rs`: the corrected eq. (73) lemniscate
//! (0.5 m/s, `PathConfig::default()`) sampled at 50 Hz for 80 s, white Gaussian noise of the
//! stated σ on each axis (ChaCha8 seed 7), errors after a 15 s warm-up, RMS of the 3-D error
//! vector against the true state *at the same time*. "Delay" is the lag τ minimising the RMS of
//! `estimate(t) − truth(t − τ)` (position / velocity; searched over 0..2 s in 5 ms steps, so a
//! "0.000" means no lag was found, not a lead). The last column is the velocity RMS once that lag
//! is removed (the noise part).
//!
//! | estimator | σ (m) | delay p (s) | delay v (s) | RMS p (m) | RMS v (m/s) | RMS a (m/s²) | RMS v, lag removed |
//! |---|---|---|---|---|---|---|---|
//! | MovingAverage(100) | 0.001 | 0.990 | 1.000 | 0.4709 | 0.3118 | 0.2932 | 0.0502 |
//! | Kalman(σ=0.001, √q=0.2) | 0.001 | 0.000 | 0.000 | 0.0010 | 0.0117 | 0.0808 | 0.0117 |
//! | SavitzkyGolay(25) | 0.001 | 0.000 | 0.005 | 0.0010 | 0.0118 | 0.0860 | 0.0117 |
//! | SavitzkyGolay(100) | 0.001 | 0.000 | 0.170 | 0.0187 | 0.1151 | 0.2895 | 0.0947 |
//! | MovingAverage(100) | 0.2 | 0.985 | 1.000 | 0.4690 | 0.3973 | 17.2272 | 0.2489 |
//! | Kalman(σ=0.2, √q=0.2) | 0.2 | 0.000 | 0.270 | 0.0986 | 0.2403 | 0.3626 | 0.2158 |
//! | SavitzkyGolay(25) | 0.2 | 0.000 | 0.015 | 0.1927 | 1.8571 | 7.4726 | 1.8571 |
//! | SavitzkyGolay(100) | 0.2 | 0.000 | 0.170 | 0.1061 | 0.2723 | 0.3789 | 0.2641 |
//!
//! The Kalman filter (with `position_sigma_m` set to the actual σ) has the smallest delay and the
//! smallest position, velocity and acceleration errors at both noise levels. Its σ matters: the
//! σ = 1 mm tuning fed σ = 0.2 m data gives 2.14 m/s velocity RMS
//! (`irregular_sampling_gives_finite_estimates` prints it). At σ = 0.2 m no estimator gets the
//! velocity below ≈ 0.22 m/s on this path (the noise-vs-lag floor); the MA's acceleration
//! (double differences) is useless there (17 m/s²).
//!
//! All vectors are in the inertial NED frame, SI units.
use std::fmt;

use nalgebra::{Matrix3, RowVector3, Vector3};
use serde::{Deserialize, Serialize};

/// Estimated leader state (inertial NED frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderEstimate {
    /// `p_L` (m).
    pub position_m: Vector3<f64>,
    /// `ṗ_L` (m/s).
    pub velocity_mps: Vector3<f64>,
    /// `p̈_L` (m/s²).
    pub acceleration_mps2: Vector3<f64>,
}

/// Estimates the leader's position, velocity and acceleration from position samples.
///
/// Implementations keep fixed-size buffers allocated at construction; `update` does not allocate.
pub trait LeaderEstimator: Send + fmt::Debug {
    /// Feeds the sample `position_m` (m, NED) taken at time `t_s` (s). Samples may be irregular
    /// or skip frames, but times must increase: a sample with `t_s` not after the previous one,
    /// or with a non-finite time or coordinate, is ignored (returns `None`, state unchanged).
    /// Returns `None` until the estimator has enough history ([`Self::is_ready`]).
    fn update(&mut self, t_s: f64, position_m: &Vector3<f64>) -> Option<LeaderEstimate>;
    /// Forgets all history (e.g. when the leader was lost and rejoins).
    fn reset(&mut self);
    /// Nominal delay (s) of the position estimate at the nominal sample rate for smooth motion
    /// (0 for estimators that are unbiased for constant-acceleration motion).
    fn nominal_delay_s(&self) -> f64;
    /// Whether the estimator has enough history. For the windowed estimators ([`MovingAverage`],
    /// [`SavitzkyGolay`]) the next accepted sample then produces an estimate; for [`Kalman`] it
    /// means the covariance has converged (a long gap between samples can undo that).
    fn is_ready(&self) -> bool;
}

/// An estimator configuration value that failed validation.
#[derive(Debug, Clone, PartialEq)]
pub enum EstimatorError {
    /// `field` holds a NaN or infinite `value`.
    NotFinite {
        /// The field's path as the configuration spells it (e.g. `kalman.position_sigma_m`).
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// `field` must be strictly positive but holds `value`.
    NotPositive {
        /// The field's path as the configuration spells it (e.g. `sample_rate_hz`).
        field: &'static str,
        /// The offending value (zero or negative).
        value: f64,
    },
    /// `field` holds `value` taps, outside `minimum..=maximum`.
    TapsOutOfRange {
        /// The field's path as the configuration spells it (e.g. `moving_average.taps`).
        field: &'static str,
        /// The offending number of taps.
        value: usize,
        /// Smallest accepted number of taps, [`MIN_TAPS`].
        minimum: usize,
        /// Largest accepted number of taps, [`MAX_TAPS`].
        maximum: usize,
    },
}

impl fmt::Display for EstimatorError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NotFinite { field, value } => write!(f, "{field} must be finite, got {value}"),
            Self::NotPositive { field, value } => {
                write!(f, "{field} must be strictly positive, got {value}")
            }
            Self::TapsOutOfRange {
                field,
                value,
                minimum,
                maximum,
            } => write!(f, "{field} must be in {minimum}..={maximum}, got {value}"),
        }
    }
}

impl std::error::Error for EstimatorError {}

fn check_positive(field: &'static str, value: f64) -> Result<(), EstimatorError> {
    if !value.is_finite() {
        Err(EstimatorError::NotFinite { field, value })
    } else if value <= 0.0 {
        Err(EstimatorError::NotPositive { field, value })
    } else {
        Ok(())
    }
}

/// Smallest accepted number of taps.
pub const MIN_TAPS: usize = 3;
/// Largest accepted number of taps (bounds the buffer allocated at construction).
pub const MAX_TAPS: usize = 100_000;

fn check_taps(field: &'static str, value: usize) -> Result<(), EstimatorError> {
    if (MIN_TAPS..=MAX_TAPS).contains(&value) {
        Ok(())
    } else {
        Err(EstimatorError::TapsOutOfRange {
            field,
            value,
            minimum: MIN_TAPS,
            maximum: MAX_TAPS,
        })
    }
}

fn default_ma_taps() -> usize {
    100
}
fn default_sg_taps() -> usize {
    DEFAULT_SG_TAPS
}
fn default_position_sigma_m() -> f64 {
    DEFAULT_POSITION_SIGMA_M
}
fn default_jerk_density() -> f64 {
    DEFAULT_JERK_DENSITY
}

/// Default [`EstimatorConfig::Kalman::position_sigma_m`]: 1 mm, a lab motion-capture system.
pub const DEFAULT_POSITION_SIGMA_M: f64 = 0.001;
/// Default [`EstimatorConfig::Kalman::jerk_density_mps3_per_rthz`], tuned in `tests/estimator.rs`
/// (`tuning_scan`) for the 0.5 m/s lemniscate; good from σ = 1 mm to σ = 0.2 m.
pub const DEFAULT_JERK_DENSITY: f64 = 0.2;
/// Default [`EstimatorConfig::SavitzkyGolay::taps`].
pub const DEFAULT_SG_TAPS: usize = 25;

/// Configuration of a leader-state estimator.
///
/// The default is [`EstimatorConfig::Kalman`] with σ = 1 mm (lab motion capture): it had the
/// smallest delay and the smallest velocity and acceleration errors of the three at both noise
/// levels tested (see the module docs). For the paper's simulated sensor (σ = 0.2 m) use
/// [`EstimatorConfig::kalman_for_sigma`]; [`EstimatorConfig::paper_moving_average`] is the paper's
/// filter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum EstimatorConfig {
    /// The paper's moving average (Section 4), see [`MovingAverage`].
    MovingAverage {
        /// Window length in samples. Default 100 (the paper's).
        #[serde(default = "default_ma_taps")]
        taps: usize,
    },
    /// Constant-acceleration Kalman filter driven by white jerk, see [`Kalman`].
    Kalman {
        /// Standard deviation of the position measurement noise per axis (m). Default 0.001.
        #[serde(default = "default_position_sigma_m")]
        position_sigma_m: f64,
        /// Amplitude spectral density `√q` of the white jerk driving the model ((m/s³)/√Hz;
        /// `q` in m²/s⁵). Larger means faster and noisier. Default 0.2.
        #[serde(default = "default_jerk_density")]
        jerk_density_mps3_per_rthz: f64,
    },
    /// Quadratic least-squares fit over the last `taps` samples evaluated at the newest one,
    /// see [`SavitzkyGolay`].
    SavitzkyGolay {
        /// Window length in samples. Default 25 (0.5 s at 50 Hz).
        #[serde(default = "default_sg_taps")]
        taps: usize,
    },
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self::Kalman {
            position_sigma_m: DEFAULT_POSITION_SIGMA_M,
            jerk_density_mps3_per_rthz: DEFAULT_JERK_DENSITY,
        }
    }
}

impl EstimatorConfig {
    /// The paper's filter: 100-tap moving average.
    pub fn paper_moving_average() -> Self {
        Self::MovingAverage { taps: 100 }
    }

    /// A [`EstimatorConfig::Kalman`] for measurement noise `position_sigma_m` (m) with the default
    /// jerk density [`DEFAULT_JERK_DENSITY`]. The scan `tuning_scan` in `tests/estimator.rs`
    /// (0.5 m/s lemniscate) found the velocity error flat around that value at both σ = 1 mm
    /// (optimum ≈ 0.1–0.2) and σ = 0.2 m (optimum ≈ 0.2–0.3), so it is not scaled with σ.
    pub fn kalman_for_sigma(position_sigma_m: f64) -> Self {
        Self::Kalman {
            position_sigma_m,
            jerk_density_mps3_per_rthz: DEFAULT_JERK_DENSITY,
        }
    }

    /// Checks every field; the error names the offending field and value.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        match self {
            Self::MovingAverage { taps } => check_taps("moving_average.taps", *taps),
            Self::Kalman {
                position_sigma_m,
                jerk_density_mps3_per_rthz,
            } => {
                check_positive("kalman.position_sigma_m", *position_sigma_m)?;
                check_positive(
                    "kalman.jerk_density_mps3_per_rthz",
                    *jerk_density_mps3_per_rthz,
                )
            }
            Self::SavitzkyGolay { taps } => check_taps("savitzky_golay.taps", *taps),
        }
    }

    /// Validates and builds the estimator for samples arriving nominally at `sample_rate_hz`.
    pub fn build(&self, sample_rate_hz: f64) -> Result<Box<dyn LeaderEstimator>, EstimatorError> {
        check_positive("sample_rate_hz", sample_rate_hz)?;
        self.validate()?;
        let dt = 1.0 / sample_rate_hz;
        Ok(match self {
            Self::MovingAverage { taps } => Box::new(MovingAverage::new(*taps, dt)),
            Self::Kalman {
                position_sigma_m,
                jerk_density_mps3_per_rthz,
            } => Box::new(Kalman::new(
                *position_sigma_m,
                *jerk_density_mps3_per_rthz,
                dt,
            )),
            Self::SavitzkyGolay { taps } => Box::new(SavitzkyGolay::new(*taps, dt)),
        })
    }
}

fn valid_sample(last_t_s: Option<f64>, t_s: f64, p: &Vector3<f64>) -> bool {
    t_s.is_finite() && p.iter().all(|v| v.is_finite()) && last_t_s.is_none_or(|last| t_s > last)
}

/// Fixed-capacity ring buffer of `(t, p)` samples, allocated once.
#[derive(Debug, Clone)]
struct Ring {
    t_s: Vec<f64>,
    p_m: Vec<Vector3<f64>>,
    head: usize,
    len: usize,
}

impl Ring {
    fn new(capacity: usize) -> Self {
        Self {
            t_s: vec![0.0; capacity],
            p_m: vec![Vector3::zeros(); capacity],
            head: 0,
            len: 0,
        }
    }
    fn capacity(&self) -> usize {
        self.t_s.len()
    }
    fn push(&mut self, t_s: f64, p: Vector3<f64>) {
        self.t_s[self.head] = t_s;
        self.p_m[self.head] = p;
        self.head = (self.head + 1) % self.capacity();
        self.len = (self.len + 1).min(self.capacity());
    }
    fn is_full(&self) -> bool {
        self.len == self.capacity()
    }
    fn newest_t(&self) -> Option<f64> {
        (self.len > 0).then(|| self.t_s[(self.head + self.capacity() - 1) % self.capacity()])
    }
    fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }
    fn iter(&self) -> impl Iterator<Item = (f64, &Vector3<f64>)> {
        self.t_s[..self.len]
            .iter()
            .copied()
            .zip(&self.p_m[..self.len])
    }
}

// ---------------------------------------------------------------------------------------------

/// The paper's moving-average filter (Section 4): 100 taps at 50 Hz, about 1 s of delay.
///
/// Exactly what is computed, at every sample once `taps` samples are buffered:
/// * position: the mean `p̄_k` of the last `taps` positions, attributed to the mean `t̄_k` of
///   their times (delay `(taps − 1)/2` sample periods = 0.99 s at 100 taps, 50 Hz);
/// * velocity: the single difference of the smoothed signal, `(p̄_k − p̄_{k−1})/(t̄_k − t̄_{k−1})`
///   (for regular sampling equal to the average of the last `taps` raw single differences;
///   half a sample more delay);
/// * acceleration: the (non-uniform) double difference of the smoothed signal
///   `p̄_{k−2}, p̄_{k−1}, p̄_k` (one sample more delay than the position).
///
/// So "single differences give a clean velocity, double differences are noisy": with the MA the
/// velocity noise is `√2 σ/(taps Δt)` and the acceleration noise `2σ/(taps Δt²)`.
/// Ready after `taps + 2` samples.
///
/// Measured (`estimator_table`, 100 taps, 50 Hz, lemniscate at 0.5 m/s): delay 0.99 s
/// (position) / 1.00 s (velocity) at both σ; RMS errors p / v / a = 0.471 m / 0.312 m/s /
/// 0.293 m/s² at σ = 1 mm (almost all lag), 0.469 m / 0.397 m/s / 17.2 m/s² at σ = 0.2 m.
#[derive(Debug, Clone)]
pub struct MovingAverage {
    ring: Ring,
    /// Last three smoothed `(t̄, p̄)`, oldest first.
    smoothed: [(f64, Vector3<f64>); 3],
    n_smoothed: usize,
    nominal_dt_s: f64,
}

impl MovingAverage {
    /// `taps` samples (≥ 3), nominal sample period `nominal_dt_s` (s, only for
    /// [`LeaderEstimator::nominal_delay_s`]). Prefer [`EstimatorConfig::build`], which validates.
    pub fn new(taps: usize, nominal_dt_s: f64) -> Self {
        Self {
            ring: Ring::new(taps.max(MIN_TAPS)),
            smoothed: [(0.0, Vector3::zeros()); 3],
            n_smoothed: 0,
            nominal_dt_s,
        }
    }
}

impl LeaderEstimator for MovingAverage {
    fn update(&mut self, t_s: f64, position_m: &Vector3<f64>) -> Option<LeaderEstimate> {
        if !valid_sample(self.ring.newest_t(), t_s, position_m) {
            return None;
        }
        self.ring.push(t_s, *position_m);
        if !self.ring.is_full() {
            return None;
        }
        let n = self.ring.len as f64;
        // Average time offsets from the newest sample (keeps precision for large t).
        let (mut dt_sum, mut p_sum) = (0.0, Vector3::zeros());
        for (t, p) in self.ring.iter() {
            dt_sum += t - t_s;
            p_sum += p;
        }
        self.smoothed.rotate_left(1);
        self.smoothed[2] = (t_s + dt_sum / n, p_sum / n);
        self.n_smoothed = (self.n_smoothed + 1).min(3);
        if self.n_smoothed < 3 {
            return None;
        }
        let [(t0, p0), (t1, p1), (t2, p2)] = self.smoothed;
        let v21 = (p2 - p1) / (t2 - t1);
        let v10 = (p1 - p0) / (t1 - t0);
        Some(LeaderEstimate {
            position_m: p2,
            velocity_mps: v21,
            acceleration_mps2: (v21 - v10) * (2.0 / (t2 - t0)),
        })
    }
    fn reset(&mut self) {
        self.ring.clear();
        self.n_smoothed = 0;
    }
    fn nominal_delay_s(&self) -> f64 {
        0.5 * (self.ring.capacity() - 1) as f64 * self.nominal_dt_s
    }
    fn is_ready(&self) -> bool {
        self.ring.len + 1 >= self.ring.capacity() && self.n_smoothed >= 2
    }
}

// ---------------------------------------------------------------------------------------------

/// Kalman filter with a constant-acceleration model driven by continuous white jerk, one
/// independent `[p, v, a]` state per axis (the three axes share the covariance).
///
/// Model: `ṗ = v, v̇ = a, ȧ = w`, `w` white with PSD `q = jerk_density²`; measurement `z = p + n`,
/// `n ~ N(0, σ²)`. Each update discretises the model with the actual `Δt` since the previous
/// sample (exact `F(Δt)`, `Q(Δt) = q [Δt⁵/20, Δt⁴/8, Δt³/6; Δt⁴/8, Δt³/3, Δt²/2; Δt³/6, Δt²/2, Δt]`),
/// so irregular sampling and skipped frames are handled exactly. The filter starts from the
/// first sample with zero velocity and acceleration and a wide covariance (σ_v = 3 m/s,
/// σ_a = 10 m/s²) and reports estimates once its velocity and acceleration variances are within
/// 1.5× of the steady-state Riccati solution at the nominal rate (computed at construction): about
/// 1 s at 50 Hz for the defaults. Zero nominal delay: the estimate is unbiased for
/// constant-acceleration motion.
///
/// Measured (`estimator_table`, √q = 0.2, σ set to the true noise): σ = 1 mm: delay 0 s
/// (position and velocity), RMS p / v / a = 0.0010 m / 0.0117 m/s / 0.081 m/s²; σ = 0.2 m:
/// delay 0 s (position) / 0.27 s (velocity), RMS 0.099 m / 0.240 m/s / 0.363 m/s².
#[derive(Debug, Clone)]
pub struct Kalman {
    /// Rows: p, v, a; columns: x, y, z.
    state: Matrix3<f64>,
    covariance: Matrix3<f64>,
    steady_state: Matrix3<f64>,
    r_m2: f64,
    q: f64,
    last_t_s: Option<f64>,
}

impl Kalman {
    /// Measurement σ `position_sigma_m` (m), jerk density (m/s³)/√Hz, nominal sample period (s).
    /// Prefer [`EstimatorConfig::build`], which validates.
    pub fn new(position_sigma_m: f64, jerk_density_mps3_per_rthz: f64, nominal_dt_s: f64) -> Self {
        let mut kf = Self {
            state: Matrix3::zeros(),
            covariance: Matrix3::zeros(),
            steady_state: Matrix3::zeros(),
            r_m2: position_sigma_m * position_sigma_m,
            q: jerk_density_mps3_per_rthz * jerk_density_mps3_per_rthz,
            last_t_s: None,
        };
        // Steady-state (posterior) covariance by iterating the Riccati recursion.
        let mut p = kf.initial_covariance();
        for _ in 0..200_000 {
            let next = kf
                .correct_covariance(&kf.predict_covariance(&p, nominal_dt_s))
                .0;
            let done = (next - p).abs().max() <= 1e-12 * next.abs().max();
            p = next;
            if done {
                break;
            }
        }
        kf.steady_state = p;
        kf
    }

    fn initial_covariance(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(self.r_m2, 9.0, 100.0))
    }

    fn transition(dt: f64) -> Matrix3<f64> {
        Matrix3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0)
    }

    fn predict_covariance(&self, p: &Matrix3<f64>, dt: f64) -> Matrix3<f64> {
        let f = Self::transition(dt);
        let (d2, d3) = (dt * dt, dt * dt * dt);
        let (d4, d5) = (d3 * dt, d3 * d2);
        let q = Matrix3::new(
            d5 / 20.0,
            d4 / 8.0,
            d3 / 6.0,
            d4 / 8.0,
            d3 / 3.0,
            d2 / 2.0,
            d3 / 6.0,
            d2 / 2.0,
            dt,
        ) * self.q;
        f * p * f.transpose() + q
    }

    /// Posterior covariance and gain for a position measurement.
    fn correct_covariance(&self, p: &Matrix3<f64>) -> (Matrix3<f64>, Vector3<f64>) {
        let gain = p.column(0) / (p[(0, 0)] + self.r_m2);
        let mut post = p - gain * p.row(0);
        post = (post + post.transpose()) * 0.5;
        (post, gain)
    }

    fn converged(&self) -> bool {
        self.last_t_s.is_some()
            && self.covariance[(1, 1)] <= 1.5 * self.steady_state[(1, 1)]
            && self.covariance[(2, 2)] <= 1.5 * self.steady_state[(2, 2)]
    }

    /// Steady-state gain `[K_p, K_v, K_a]` at the nominal rate (for documentation and tests).
    /// (`K = P⁺ Hᵀ / r` with the steady-state posterior covariance `P⁺`.)
    pub fn steady_state_gain(&self) -> Vector3<f64> {
        self.steady_state.column(0) / self.r_m2
    }
}

impl LeaderEstimator for Kalman {
    fn update(&mut self, t_s: f64, position_m: &Vector3<f64>) -> Option<LeaderEstimate> {
        if !valid_sample(self.last_t_s, t_s, position_m) {
            return None;
        }
        match self.last_t_s {
            None => {
                self.state = Matrix3::zeros();
                self.state.set_row(0, &position_m.transpose());
                self.covariance = self.initial_covariance();
            }
            Some(last) => {
                let dt = t_s - last;
                let prior = self.predict_covariance(&self.covariance, dt);
                let predicted = Self::transition(dt) * self.state;
                let innovation: RowVector3<f64> = position_m.transpose() - predicted.row(0);
                let (post, gain) = self.correct_covariance(&prior);
                self.state = predicted + gain * innovation;
                self.covariance = post;
            }
        }
        self.last_t_s = Some(t_s);
        self.converged().then(|| LeaderEstimate {
            position_m: self.state.row(0).transpose(),
            velocity_mps: self.state.row(1).transpose(),
            acceleration_mps2: self.state.row(2).transpose(),
        })
    }
    fn reset(&mut self) {
        self.last_t_s = None;
        self.state = Matrix3::zeros();
        self.covariance = self.initial_covariance();
    }
    fn nominal_delay_s(&self) -> f64 {
        0.0
    }
    fn is_ready(&self) -> bool {
        self.converged()
    }
}

// ---------------------------------------------------------------------------------------------

/// Savitzky–Golay-type estimator: least-squares quadratic `p(τ) = c₀ + c₁ τ + c₂ τ²` through the
/// last `taps` samples (at their actual times, so irregular sampling is handled), evaluated at
/// the newest sample: `p = c₀`, `v = c₁`, `a = 2 c₂`. Zero delay for quadratic motion; the price
/// is that the newest-sample end of a fit is its noisiest point. Ready once `taps` samples are
/// buffered. O(taps) per update, no allocation.
///
/// Measured (`estimator_table`): 25 taps, σ = 1 mm: delay 0 s / 0.005 s, RMS p / v / a =
/// 0.0010 m / 0.0118 m/s / 0.086 m/s² (as good as the Kalman filter); at σ = 0.2 m it needs
/// ≈ 100 taps: delay 0 s / 0.17 s, RMS 0.106 m / 0.272 m/s / 0.379 m/s² (25 taps: 1.86 m/s).
#[derive(Debug, Clone)]
pub struct SavitzkyGolay {
    ring: Ring,
    /// Time scale (s) normalising τ for conditioning: the nominal window length.
    window_s: f64,
}

impl SavitzkyGolay {
    /// `taps` samples (≥ 3) at nominal period `nominal_dt_s` (s).
    /// Prefer [`EstimatorConfig::build`], which validates.
    pub fn new(taps: usize, nominal_dt_s: f64) -> Self {
        let taps = taps.max(MIN_TAPS);
        Self {
            ring: Ring::new(taps),
            window_s: (taps as f64 * nominal_dt_s).max(f64::MIN_POSITIVE),
        }
    }
}

impl LeaderEstimator for SavitzkyGolay {
    fn update(&mut self, t_s: f64, position_m: &Vector3<f64>) -> Option<LeaderEstimate> {
        if !valid_sample(self.ring.newest_t(), t_s, position_m) {
            return None;
        }
        self.ring.push(t_s, *position_m);
        if !self.ring.is_full() {
            return None;
        }
        let mut normal = Matrix3::zeros();
        let mut rhs = Matrix3::zeros();
        for (t, p) in self.ring.iter() {
            let x = (t - t_s) / self.window_s;
            let basis = Vector3::new(1.0, x, x * x);
            normal += basis * basis.transpose();
            rhs += basis * p.transpose();
        }
        let coeffs = normal.cholesky()?.solve(&rhs);
        let w = self.window_s;
        Some(LeaderEstimate {
            position_m: coeffs.row(0).transpose(),
            velocity_mps: coeffs.row(1).transpose() / w,
            acceleration_mps2: coeffs.row(2).transpose() * (2.0 / (w * w)),
        })
    }
    fn reset(&mut self) {
        self.ring.clear();
    }
    fn nominal_delay_s(&self) -> f64 {
        0.0
    }
    fn is_ready(&self) -> bool {
        self.ring.len + 1 >= self.ring.capacity()
    }
}
