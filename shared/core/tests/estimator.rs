//! Tests of `echelon_core::estimator` on the experiment's lemniscate (corrected eq. (73),
//! 0.5 m/s) sampled at 50 Hz with seeded Gaussian noise. `cargo test -p echelon-core --test
//! estimator -- --nocapture` prints the measured table quoted in the estimator docs.

#![allow(
    clippy::unwrap_used,
    reason = "test code: a failed unwrap is a failed test"
)]

use echelon_core::estimator::{EstimatorConfig, EstimatorError, LeaderEstimate, LeaderEstimator};
use echelon_core::paths::{PathConfig, PathSample, ReferencePath};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const RATE_HZ: f64 = 50.0;
const DURATION_S: f64 = 80.0;
const WARMUP_S: f64 = 15.0;
const SEED: u64 = 7;
/// Lag grid for the delay search (s).
const LAG_STEP_S: f64 = 0.005;
const MAX_LAG_S: f64 = 2.0;

#[derive(Debug, Clone, Copy)]
struct Metrics {
    /// Lag minimising the RMS of estimate(t) − truth(t − τ), position and velocity (s).
    pos_delay_s: f64,
    vel_delay_s: f64,
    /// RMS of the 3-D error against the truth at the same time, after warm-up.
    pos_rms_m: f64,
    vel_rms_mps: f64,
    acc_rms_mps2: f64,
    /// Velocity RMS error once the best lag is removed (the noise part).
    vel_rms_lag_removed_mps: f64,
    samples: usize,
}

/// Truth on a fine grid: `truth[i]` at time `i · LAG_STEP_S − MAX_LAG_S`.
struct Truth {
    samples: Vec<PathSample>,
}

impl Truth {
    fn new(path: &dyn ReferencePath) -> Self {
        let n = ((DURATION_S + MAX_LAG_S) / LAG_STEP_S).ceil() as usize + 2;
        let samples = (0..n)
            .map(|i| path.sample(i as f64 * LAG_STEP_S - MAX_LAG_S))
            .collect();
        Self { samples }
    }
    /// Truth at `t − lag_steps · LAG_STEP_S` (t on the 50 Hz grid, a multiple of LAG_STEP_S).
    fn at(&self, t_s: f64, lag_steps: usize) -> &PathSample {
        let i = ((t_s + MAX_LAG_S) / LAG_STEP_S).round() as usize - lag_steps;
        &self.samples[i]
    }
}

fn rms(errs: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for e in errs {
        sum += e * e;
        n += 1;
    }
    (sum / n as f64).sqrt()
}

/// Runs `cfg` on the lemniscate with noise `sigma_m` per axis, dropping each frame with
/// probability `drop_probability`. Returns the estimates after warm-up with their times.
fn simulate(
    cfg: &EstimatorConfig,
    sigma_m: f64,
    drop_probability: f64,
) -> Vec<(f64, LeaderEstimate)> {
    let path = PathConfig::default().build().unwrap();
    let mut est = cfg.build(RATE_HZ).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let noise = Normal::new(0.0, sigma_m).unwrap();
    let mut out = Vec::new();
    let n = (DURATION_S * RATE_HZ) as usize;
    for k in 0..n {
        let t = k as f64 / RATE_HZ;
        let p = path.sample(t).position;
        let z = p + Vector3::from_fn(|_, _| noise.sample(&mut rng));
        if drop_probability > 0.0 && rng.random_bool(drop_probability) {
            continue;
        }
        if let Some(e) = est.update(t, &z)
            && t >= WARMUP_S
        {
            out.push((t, e));
        }
    }
    out
}

fn measure(cfg: &EstimatorConfig, sigma_m: f64, truth: &Truth) -> Metrics {
    let est = simulate(cfg, sigma_m, 0.0);
    let lag_rms = |lag: usize, f: &dyn Fn(&LeaderEstimate, &PathSample) -> f64| {
        rms(est.iter().map(|(t, e)| f(e, truth.at(*t, lag))))
    };
    let pos_err = |e: &LeaderEstimate, s: &PathSample| (e.position_m - s.position).norm();
    let vel_err = |e: &LeaderEstimate, s: &PathSample| (e.velocity_mps - s.velocity).norm();
    let acc_err =
        |e: &LeaderEstimate, s: &PathSample| (e.acceleration_mps2 - s.acceleration).norm();
    let best_lag = |f: &dyn Fn(&LeaderEstimate, &PathSample) -> f64| {
        (0..=(MAX_LAG_S / LAG_STEP_S) as usize)
            .map(|lag| (lag, lag_rms(lag, f)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap()
    };
    let (pos_lag, _) = best_lag(&pos_err);
    let (vel_lag, vel_lag_rms) = best_lag(&vel_err);
    Metrics {
        pos_delay_s: pos_lag as f64 * LAG_STEP_S,
        vel_delay_s: vel_lag as f64 * LAG_STEP_S,
        pos_rms_m: lag_rms(0, &pos_err),
        vel_rms_mps: lag_rms(0, &vel_err),
        acc_rms_mps2: lag_rms(0, &acc_err),
        vel_rms_lag_removed_mps: vel_lag_rms,
        samples: est.len(),
    }
}

fn print_header() {
    println!(
        "| estimator | sigma (m) | delay p (s) | delay v (s) | RMS p (m) | RMS v (m/s) | RMS a (m/s^2) | RMS v, lag removed (m/s) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
}

fn print_row(name: &str, sigma: f64, m: &Metrics) {
    println!(
        "| {name} | {sigma} | {:.3} | {:.3} | {:.4} | {:.4} | {:.4} | {:.4} |",
        m.pos_delay_s,
        m.vel_delay_s,
        m.pos_rms_m,
        m.vel_rms_mps,
        m.acc_rms_mps2,
        m.vel_rms_lag_removed_mps
    );
}

fn candidates(sigma: f64) -> Vec<(&'static str, EstimatorConfig)> {
    vec![
        (
            "moving_average(100)",
            EstimatorConfig::paper_moving_average(),
        ),
        ("kalman_for_sigma", EstimatorConfig::kalman_for_sigma(sigma)),
        (
            "savitzky_golay(25)",
            EstimatorConfig::SavitzkyGolay { taps: 25 },
        ),
        (
            "savitzky_golay(100)",
            EstimatorConfig::SavitzkyGolay { taps: 100 },
        ),
    ]
}

/// The measured table. Assertions (tolerances in the messages):
/// * MovingAverage(100): position delay in 0.9..1.1 s at both σ;
/// * Kalman (tuned with `kalman_for_sigma`): smaller position and velocity delay *and* smaller
///   velocity RMS error than MovingAverage(100), at σ = 1 mm and at σ = 0.2 m.
#[test]
fn estimator_table() {
    let path = PathConfig::default().build().unwrap();
    let truth = Truth::new(&*path);
    print_header();
    for sigma in [0.001, 0.2] {
        let mut rows = Vec::new();
        for (name, cfg) in candidates(sigma) {
            let m = measure(&cfg, sigma, &truth);
            print_row(name, sigma, &m);
            assert!(m.samples > 3000, "{name}: only {} estimates", m.samples);
            rows.push((name, m));
        }
        let ma = rows[0].1;
        let kf = rows[1].1;
        assert!(
            (0.9..=1.1).contains(&ma.pos_delay_s),
            "MA position delay {} s not in 0.9..1.1 s",
            ma.pos_delay_s
        );
        assert!(
            (0.9..=1.1).contains(&ma.vel_delay_s),
            "MA velocity delay {} s not in 0.9..1.1 s",
            ma.vel_delay_s
        );
        assert!(kf.pos_delay_s < ma.pos_delay_s && kf.vel_delay_s < ma.vel_delay_s);
        assert!(
            kf.vel_rms_mps <= ma.vel_rms_mps,
            "sigma {sigma}: Kalman velocity RMS {} > MA {}",
            kf.vel_rms_mps,
            ma.vel_rms_mps
        );
        assert!(kf.pos_rms_m <= ma.pos_rms_m && kf.acc_rms_mps2 <= ma.acc_rms_mps2);
    }
}

/// Tuning aid (not run by default): scans the Kalman jerk density and the Savitzky–Golay taps.
#[test]
#[ignore]
fn tuning_scan() {
    let path = PathConfig::default().build().unwrap();
    let truth = Truth::new(&*path);
    print_header();
    for sigma in [0.001, 0.2] {
        for density in [0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 4.0, 8.0] {
            let cfg = EstimatorConfig::Kalman {
                position_sigma_m: sigma,
                jerk_density_mps3_per_rthz: density,
            };
            print_row(
                &format!("kalman q^0.5={density}"),
                sigma,
                &measure(&cfg, sigma, &truth),
            );
        }
        for taps in [10, 15, 25, 40, 50, 75, 100, 150] {
            let cfg = EstimatorConfig::SavitzkyGolay { taps };
            print_row(&format!("sg {taps}"), sigma, &measure(&cfg, sigma, &truth));
        }
    }
}

fn all_configs() -> Vec<EstimatorConfig> {
    vec![
        EstimatorConfig::paper_moving_average(),
        EstimatorConfig::default(),
        EstimatorConfig::kalman_for_sigma(0.2),
        EstimatorConfig::SavitzkyGolay { taps: 25 },
    ]
}

/// Dropping 10 % of the frames at random still gives finite estimates, with errors within 1.5× of
/// (plus a small margin over) the regular-sampling errors.
#[test]
fn irregular_sampling_gives_finite_estimates() {
    for sigma in [0.001, 0.2] {
        for cfg in all_configs() {
            let est = simulate(&cfg, sigma, 0.1);
            assert!(est.len() > 2500, "{cfg:?}: {} estimates", est.len());
            for (t, e) in &est {
                assert!(
                    e.position_m.iter().all(|v| v.is_finite())
                        && e.velocity_mps.iter().all(|v| v.is_finite())
                        && e.acceleration_mps2.iter().all(|v| v.is_finite()),
                    "{cfg:?}: non-finite estimate at {t}: {e:?}"
                );
            }
            let path = PathConfig::default().build().unwrap();
            let vel_rms = rms(est
                .iter()
                .map(|(t, e)| (e.velocity_mps - path.sample(*t).velocity).norm()));
            let regular = simulate(&cfg, sigma, 0.0);
            let vel_rms_regular = rms(regular
                .iter()
                .map(|(t, e)| (e.velocity_mps - path.sample(*t).velocity).norm()));
            println!(
                "{cfg:?} sigma {sigma}: velocity RMS {vel_rms:.4} with 10% drops, {vel_rms_regular:.4} without"
            );
            assert!(
                vel_rms <= 1.5 * vel_rms_regular + 0.01,
                "{cfg:?}: {vel_rms} vs {vel_rms_regular}"
            );
        }
    }
}

fn feed_line(
    est: &mut dyn LeaderEstimator,
    t0: f64,
    n: usize,
    origin: Vector3<f64>,
) -> Option<LeaderEstimate> {
    let v = Vector3::new(0.5, -0.25, 0.1);
    let mut last = None;
    for k in 0..n {
        let t = t0 + k as f64 / RATE_HZ;
        last = est.update(t, &(origin + v * (t - t0)));
    }
    last
}

/// Exact on a noise-free constant-velocity line (position 1e-9 m after the delay is accounted
/// for, velocity 1e-6 m/s, acceleration 1e-4 m/s²), `None` before ready, and `reset()` forgets.
#[test]
fn reset_and_readiness() {
    for cfg in all_configs() {
        let mut est = cfg.build(RATE_HZ).unwrap();
        assert!(!est.is_ready());
        assert!(est.update(0.0, &Vector3::zeros()).is_none());
        est.reset();
        let origin = Vector3::new(1.0, 2.0, -1.5);
        let e = feed_line(&mut *est, 0.0, 2500, origin).expect("ready after 50 s");
        assert!(est.is_ready());
        let t_last = 2499.0 / RATE_HZ;
        let expected = origin + Vector3::new(0.5, -0.25, 0.1) * (t_last - est.nominal_delay_s());
        assert!(
            (e.position_m - expected).norm() < 1e-6,
            "{cfg:?}: {e:?} vs {expected:?}"
        );
        assert!(
            (e.velocity_mps - Vector3::new(0.5, -0.25, 0.1)).norm() < 1e-6,
            "{cfg:?}: {e:?}"
        );
        assert!(e.acceleration_mps2.norm() < 1e-4, "{cfg:?}: {e:?}");
        // Leader lost, rejoins 100 s later somewhere else: after reset the old history is gone,
        // so time may restart and no estimate mixes the two tracks.
        est.reset();
        assert!(!est.is_ready());
        assert!(est.update(5.0, &Vector3::new(-3.0, 0.0, -1.0)).is_none());
        let far = Vector3::new(-3.0, 0.0, -1.0);
        est.reset();
        let e = feed_line(&mut *est, 5.0, 2500, far).unwrap();
        let t_last = 5.0 + 2499.0 / RATE_HZ;
        let expected = far + Vector3::new(0.5, -0.25, 0.1) * (t_last - 5.0 - est.nominal_delay_s());
        assert!(
            (e.position_m - expected).norm() < 1e-6,
            "{cfg:?}: {e:?} vs {expected:?}"
        );
    }
}

/// Non-finite or out-of-order samples return `None` and leave the state untouched: the next
/// estimate equals (bit for bit) that of an estimator that never saw them.
#[test]
fn bad_samples_do_not_poison_state() {
    for cfg in all_configs() {
        let mut clean = cfg.build(RATE_HZ).unwrap();
        let mut dirty = cfg.build(RATE_HZ).unwrap();
        let origin = Vector3::new(0.0, 0.0, -1.0);
        feed_line(&mut *clean, 0.0, 300, origin);
        feed_line(&mut *dirty, 0.0, 300, origin);
        let t = 300.0 / RATE_HZ;
        for bad in [
            (t, Vector3::new(f64::NAN, 0.0, 0.0)),
            (t, Vector3::new(0.0, f64::INFINITY, 0.0)),
            (f64::NAN, Vector3::zeros()),
            (f64::INFINITY, Vector3::zeros()),
            (1.0, Vector3::zeros()),             // older than the last sample
            (299.0 / RATE_HZ, Vector3::zeros()), // same time as the last sample
        ] {
            assert!(
                dirty.update(bad.0, &bad.1).is_none(),
                "{cfg:?}: accepted {bad:?}"
            );
        }
        let z = Vector3::new(3.0, -1.5, -0.4);
        let a = clean.update(t, &z).unwrap();
        let b = dirty.update(t, &z).unwrap();
        assert_eq!(a, b, "{cfg:?}");
        assert!(a.position_m.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn config_validation_and_serde() {
    let err = EstimatorConfig::MovingAverage { taps: 2 }
        .build(50.0)
        .unwrap_err();
    assert_eq!(
        err,
        EstimatorError::TapsOutOfRange {
            field: "moving_average.taps",
            value: 2,
            minimum: 3,
            maximum: 100_000
        }
    );
    assert!(err.to_string().contains("moving_average.taps"));
    let err = EstimatorConfig::Kalman {
        position_sigma_m: 0.0,
        jerk_density_mps3_per_rthz: 1.0,
    }
    .validate()
    .unwrap_err();
    assert_eq!(
        err,
        EstimatorError::NotPositive {
            field: "kalman.position_sigma_m",
            value: 0.0
        }
    );
    let err = EstimatorConfig::Kalman {
        position_sigma_m: 0.1,
        jerk_density_mps3_per_rthz: f64::NAN,
    }
    .validate()
    .unwrap_err();
    assert!(
        matches!(err, EstimatorError::NotFinite { field: "kalman.jerk_density_mps3_per_rthz", value } if value.is_nan())
    );
    let err = EstimatorConfig::default().build(-50.0).unwrap_err();
    assert_eq!(
        err,
        EstimatorError::NotPositive {
            field: "sample_rate_hz",
            value: -50.0
        }
    );
    assert!(matches!(
        EstimatorConfig::SavitzkyGolay { taps: 0 }.validate(),
        Err(EstimatorError::TapsOutOfRange { value: 0, .. })
    ));
    for cfg in all_configs() {
        let json = serde_json::to_string(&cfg).unwrap();
        assert_eq!(serde_json::from_str::<EstimatorConfig>(&json).unwrap(), cfg);
        let text = toml::to_string(&cfg).unwrap();
        assert_eq!(toml::from_str::<EstimatorConfig>(&text).unwrap(), cfg);
    }
    let ma: EstimatorConfig = toml::from_str("kind = \"moving_average\"").unwrap();
    assert_eq!(ma, EstimatorConfig::paper_moving_average());
    let kf: EstimatorConfig = toml::from_str("kind = \"kalman\"").unwrap();
    assert_eq!(kf, EstimatorConfig::default());
    assert!(toml::from_str::<EstimatorConfig>("kind = \"kalman\"\nsigma = 1.0").is_err());
}
