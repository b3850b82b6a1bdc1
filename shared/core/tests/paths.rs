//! Tests of `echelon_core::paths`. Tolerances are stated next to each assertion.

#![allow(
    clippy::unwrap_used,
    reason = "test code: a failed unwrap is a failed test"
)]

use std::f64::consts::{FRAC_PI_4, PI};

use echelon_core::paths::{PathConfig, PathError, PathSample, ReferencePath};
use nalgebra::Vector3;

fn all_configs() -> Vec<(&'static str, PathConfig)> {
    vec![
        (
            "lemniscate32",
            PathConfig::Lemniscate32 {
                height_m: -1.5,
                center_m: [0.3, -0.2],
            },
        ),
        ("lemniscate73", PathConfig::default()),
        (
            "lemniscate73 fast, scaled",
            PathConfig::Lemniscate73 {
                height_m: -1.0,
                rotation_rad: 0.3,
                speed_mps: 1.2,
                scale: 0.7,
                center_m: [1.0, 2.0],
            },
        ),
        (
            "circle",
            PathConfig::Circle {
                center_m: [1.0, 2.0, -1.5],
                radius_m: 1.3,
                speed_mps: 0.7,
                clockwise: false,
            },
        ),
        (
            "circle clockwise",
            PathConfig::Circle {
                center_m: [0.0, 0.0, -1.0],
                radius_m: 0.8,
                speed_mps: 0.5,
                clockwise: true,
            },
        ),
        (
            "line",
            PathConfig::Line {
                start_m: [1.0, 2.0, -1.0],
                velocity_mps: [0.3, -0.2, 0.05],
            },
        ),
        (
            "hover",
            PathConfig::Hover {
                position_m: [1.0, 2.0, -1.0],
            },
        ),
        ("waypoints", waypoints(false)),
        ("waypoints closed", waypoints(true)),
    ]
}

fn waypoints(closed_loop: bool) -> PathConfig {
    PathConfig::Waypoints {
        points_m: vec![
            [0.0, 0.0, -1.0],
            [1.0, 0.0, -1.2],
            [1.0, 1.5, -1.2],
            [-0.5, 0.5, -1.5],
        ],
        speed_mps: 0.5,
        closed_loop,
    }
}

/// Central difference of `f` at `t` with step `h`.
fn central(
    f: impl Fn(&PathSample) -> Vector3<f64>,
    path: &dyn ReferencePath,
    t: f64,
    h: f64,
) -> Vector3<f64> {
    (f(&path.sample(t + h)) - f(&path.sample(t - h))) / (2.0 * h)
}

/// Each derivative matches the central difference (h = 1e-4 s) of the one below it to
/// 1e-6·(1 + |value|) (truncation error h²/6·|next derivative| ≲ 1e-8 relative for these paths,
/// round-off ≈ 1e-12; the Lemniscate73 time law is solved to 1e-13 rad, adding ≲ 1e-9).
/// Exception: at the knots of waypoint paths the 5th derivative jumps, so the central difference
/// of jerk has an O(h) error there; snap of waypoint paths is checked to 1e-4·(1 + |snap|).
#[test]
fn derivatives_match_central_differences() {
    let h = 1e-4;
    for (name, cfg) in all_configs() {
        let path = cfg.build().unwrap();
        let span = path.period_s().unwrap_or(20.0);
        let mut worst = 0.0_f64;
        for i in 0..=400 {
            let t = -1.0 + (span + 2.0) * f64::from(i) / 400.0;
            let s = path.sample(t);
            let checks = [
                (
                    s.velocity,
                    central(|s| s.position, &*path, t, h),
                    "velocity",
                ),
                (
                    s.acceleration,
                    central(|s| s.velocity, &*path, t, h),
                    "acceleration",
                ),
                (s.jerk, central(|s| s.acceleration, &*path, t, h), "jerk"),
                (s.snap, central(|s| s.jerk, &*path, t, h), "snap"),
            ];
            for (analytic, fd, what) in checks {
                let err = (analytic - fd).norm();
                let tol = if what == "snap" && name.starts_with("waypoints") {
                    1e-4
                } else {
                    worst = worst.max(err / (1.0 + analytic.norm()));
                    1e-6
                };
                assert!(
                    err <= tol * (1.0 + analytic.norm()),
                    "{name}: {what} at t = {t}: analytic {analytic:?} vs finite difference {fd:?}"
                );
            }
        }
        println!("{name}: worst relative derivative mismatch {worst:.2e}");
    }
}

/// Speed of the corrected (73) is 0.5 m/s to 1e-6 over two periods (measured: ≈ 1e-15).
#[test]
fn lemniscate73_has_constant_speed() {
    let path = PathConfig::default().build().unwrap();
    let period = path.period_s().unwrap();
    // 4 K(-1) a / V with K(-1) = 1.3110287771460599, a = 1.5 m, V = 0.5 m/s.
    assert!(
        (period - 4.0 * 1.311_028_777_146_06 * 3.0).abs() < 1e-9,
        "period {period}"
    );
    let mut worst = 0.0_f64;
    for i in 0..=20_000 {
        let t = 2.0 * period * f64::from(i) / 20_000.0;
        let s = path.sample(t);
        worst = worst.max((s.velocity.norm() - 0.5).abs());
        assert_eq!(s.position.z, -1.6);
        // Tangential acceleration vanishes at constant speed (1e-9 m/s²).
        assert!(s.velocity.dot(&s.acceleration).abs() < 1e-9);
    }
    println!("lemniscate73: max |speed - 0.5| over two periods = {worst:.2e} m/s");
    assert!(worst < 1e-6);
}

/// Start point, quarter period (centre crossing) and periodicity, to 1e-12 m.
#[test]
fn lemniscate73_start_and_period() {
    let path = PathConfig::default().build().unwrap();
    let period = path.period_s().unwrap();
    let start = path.sample(0.0);
    let r = 1.5 * FRAC_PI_4.cos();
    assert!((start.position - Vector3::new(r, r, -1.6)).norm() < 1e-12);
    // Moving along the rotated +y axis: direction (-sin 45°, cos 45°).
    let dir = start.velocity / start.velocity.norm();
    assert!((dir - Vector3::new(-FRAC_PI_4.sin(), FRAC_PI_4.cos(), 0.0)).norm() < 1e-12);
    let quarter = path.sample(period / 4.0);
    assert!(
        quarter.position.xy().norm() < 1e-12,
        "{:?}",
        quarter.position
    );
    let again = path.sample(period);
    assert!((again.position - start.position).norm() < 1e-12);
    assert!((again.velocity - start.velocity).norm() < 1e-12);
}

/// Eq. (73) exactly as printed: x = (3/2) sin(γ/3)/(1 + sin²(γ/3)), y = (3/4) sin(2γ/3)/(1 +
/// sin²(γ/3)), γ̇ = √(1 + sin² γ). Its speed is *not* constant: measured range
/// 0.1640 .. 0.7074 m/s (dense sampling over γ ∈ [0, 6π), 60 000 points, derivative analytic).
#[test]
fn lemniscate73_as_printed_speed_is_not_constant() {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0_f64);
    for i in 0..60_000 {
        let g = 6.0 * PI * f64::from(i) / 60_000.0;
        let (s, c) = (g / 3.0).sin_cos();
        let d = 1.0 + s * s;
        // d/dγ of the printed components (quotient rule), with u = γ/3.
        let dx = 0.5 * (c * d - s * 2.0 * s * c) / (d * d);
        let (s2, c2) = (2.0 * g / 3.0).sin_cos();
        let dy = 0.25 * (2.0 * c2 * d - s2 * 2.0 * s * c) / (d * d);
        let speed = dx.hypot(dy) * (1.0 + g.sin().powi(2)).sqrt();
        lo = lo.min(speed);
        hi = hi.max(speed);
    }
    println!("eq. (73) as printed: speed range {lo:.4} .. {hi:.4} m/s");
    assert!((0.15..0.18).contains(&lo), "min speed {lo}");
    assert!((0.69..0.72).contains(&hi), "max speed {hi}");
}

/// The path equals eq. (32) bit for bit (plus centre and height).
#[test]
fn lemniscate32_is_eq32_exactly() {
    let path = PathConfig::Lemniscate32 {
        height_m: -1.5,
        center_m: [0.0, 0.0],
    }
    .build()
    .unwrap();
    assert_eq!(path.period_s(), Some(8.0 * PI));
    for i in 0..1000 {
        let t = f64::from(i) * 0.0731 - 3.0;
        let p = path.sample(t).position;
        assert_eq!(
            p,
            Vector3::new(2.0 * (0.25 * t).cos(), (0.5 * t).sin(), -1.5)
        );
    }
}

/// Curvature of the x-y projection from central differences of *positions only*.
fn curvature_fd(path: &dyn ReferencePath, t: f64, h: f64) -> f64 {
    let p = |t: f64| path.sample(t).position.xy();
    let v = (p(t + h) - p(t - h)) / (2.0 * h);
    let a = (p(t + h) - 2.0 * p(t) + p(t - h)) / (h * h);
    v.perp(&a).abs() / v.norm().powi(3)
}

fn dense_max_curvature(path: &dyn ReferencePath) -> f64 {
    let period = path.period_s().unwrap();
    (0..200_000)
        .map(|i| curvature_fd(path, period * f64::from(i) / 200_000.0, 1e-3))
        .fold(0.0, f64::max)
}

/// Max curvature vs a dense finite-difference estimate (200 000 points, h = 1e-3 s), relative
/// tolerance 1e-5. Expected values: eq. (32) has its sharpest turns near the top and bottom of
/// the lobes (κ(π) = 2 m⁻¹ exactly, maximum 2.395145 m⁻¹ nearby, measured; the lobe tips at
/// x = ±2 only have 0.5 m⁻¹), so the paper's d_x = 0.35 m gives |d_x κ| ≤ 0.84 < 1;
/// Bernoulli's lemniscate 3/a = 2 m⁻¹ (|d_x κ| ≤ 0.7); circle 1/r.
#[test]
fn max_horizontal_curvature() {
    let cases = [
        (
            PathConfig::Lemniscate32 {
                height_m: -1.5,
                center_m: [0.0, 0.0],
            },
            2.395_144_7,
        ),
        (PathConfig::default(), 2.0),
        (
            PathConfig::Circle {
                center_m: [0.0, 0.0, -1.0],
                radius_m: 1.3,
                speed_mps: 0.5,
                clockwise: true,
            },
            1.0 / 1.3,
        ),
    ];
    for (cfg, expected) in cases {
        let path = cfg.build().unwrap();
        let k = path.max_horizontal_curvature_per_m();
        let dense = dense_max_curvature(&*path);
        println!("{cfg:?}: kappa_max = {k:.9} (dense FD {dense:.9})");
        assert!((k - dense).abs() < 1e-5 * dense, "{k} vs dense {dense}");
        assert!((k - expected).abs() < 1e-7, "{k} vs expected {expected}");
    }
    let line = PathConfig::Line {
        start_m: [0.0; 3],
        velocity_mps: [1.0, 0.0, 0.0],
    };
    assert_eq!(line.build().unwrap().max_horizontal_curvature_per_m(), 0.0);
    assert_eq!(
        waypoints(false)
            .build()
            .unwrap()
            .max_horizontal_curvature_per_m(),
        f64::INFINITY
    );
    let straight = PathConfig::Waypoints {
        points_m: vec![[0.0, 0.0, -1.0], [1.0, 1.0, -1.0], [2.0, 2.0, -1.5]],
        speed_mps: 1.0,
        closed_loop: false,
    };
    assert_eq!(
        straight.build().unwrap().max_horizontal_curvature_per_m(),
        0.0
    );
}

/// Passes through every waypoint (exactly, 1e-12 m) at rest, at times |Δp|/speed apart.
#[test]
fn waypoints_pass_through_every_point() {
    for closed in [false, true] {
        let cfg = waypoints(closed);
        let PathConfig::Waypoints {
            points_m,
            speed_mps,
            ..
        } = &cfg
        else {
            unreachable!()
        };
        let path = cfg.build().unwrap();
        let mut pts: Vec<Vector3<f64>> = points_m.iter().map(|p| Vector3::from(*p)).collect();
        if closed {
            pts.push(pts[0]);
        }
        let mut t = 0.0;
        for (i, p) in pts.iter().enumerate() {
            if i > 0 {
                t += (p - pts[i - 1]).norm() / speed_mps;
            }
            let s = path.sample(t);
            assert!(
                (s.position - p).norm() < 1e-12,
                "waypoint {i}: {:?} vs {p:?}",
                s.position
            );
            assert!(s.velocity.norm() < 1e-9 && s.acceleration.norm() < 1e-9);
            assert!(s.jerk.norm() < 1e-9 && s.snap.norm() < 1e-9);
        }
        if closed {
            assert!((path.period_s().unwrap() - t).abs() < 1e-12);
            let s = path.sample(t + 0.3);
            assert!((s.position - path.sample(0.3).position).norm() < 1e-12);
        } else {
            assert_eq!(path.period_s(), None);
            assert_eq!(path.sample(t + 5.0).position, pts[pts.len() - 1]);
            assert_eq!(path.sample(-1.0).position, pts[0]);
        }
        // Average speed of the first segment is speed_mps; peak is 630/256 of it (1e-9).
        let t1 = (pts[1] - pts[0]).norm() / speed_mps;
        let peak = path.sample(t1 / 2.0).velocity.norm();
        assert!((peak - speed_mps * 630.0 / 256.0).abs() < 1e-9);
    }
}

#[test]
fn circle_and_line_values() {
    let path = PathConfig::Circle {
        center_m: [1.0, 2.0, -1.5],
        radius_m: 2.0,
        speed_mps: 0.5,
        clockwise: false,
    }
    .build()
    .unwrap();
    assert_eq!(path.period_s(), Some(8.0 * PI));
    let s = path.sample(0.0);
    assert!((s.position - Vector3::new(3.0, 2.0, -1.5)).norm() < 1e-15);
    assert!((s.velocity - Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-15);
    let s = path.sample(2.0 * PI); // quarter turn, counter-clockwise: towards +y
    assert!((s.position - Vector3::new(1.0, 4.0, -1.5)).norm() < 1e-12);
    let line = PathConfig::Line {
        start_m: [1.0, 2.0, -1.0],
        velocity_mps: [0.5, 0.0, -0.1],
    }
    .build()
    .unwrap();
    assert_eq!(line.sample(2.0).position, Vector3::new(2.0, 2.0, -1.2));
    let hover = PathConfig::Hover {
        position_m: [1.0, 2.0, -1.0],
    }
    .build()
    .unwrap();
    assert_eq!(
        hover.sample(7.0),
        PathSample::at_rest(Vector3::new(1.0, 2.0, -1.0))
    );
}

#[test]
fn serde_round_trip_json_and_toml() {
    for (name, cfg) in all_configs() {
        let json = serde_json::to_string(&cfg).unwrap();
        let back: PathConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, cfg, "{name} via json {json}");
        let text = toml::to_string(&cfg).unwrap();
        let back: PathConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, cfg, "{name} via toml {text}");
    }
    // Defaults: a bare tag gives the paper's values.
    let cfg: PathConfig = toml::from_str("kind = \"lemniscate73\"").unwrap();
    assert_eq!(cfg, PathConfig::default());
    let cfg: PathConfig = toml::from_str("kind = \"lemniscate32\"").unwrap();
    assert_eq!(
        cfg,
        PathConfig::Lemniscate32 {
            height_m: -1.5,
            center_m: [0.0, 0.0]
        }
    );
    // Unknown fields and unknown kinds are rejected.
    assert!(toml::from_str::<PathConfig>("kind = \"circle\"\nradius = 2.0").is_err());
    assert!(toml::from_str::<PathConfig>("kind = \"spiral\"").is_err());
}

#[test]
fn validation_names_field_and_value() {
    let err = PathConfig::Circle {
        center_m: [0.0; 3],
        radius_m: 0.0,
        speed_mps: 0.5,
        clockwise: false,
    }
    .build()
    .unwrap_err();
    assert_eq!(
        err,
        PathError::NotPositive {
            field: "circle.radius_m".into(),
            value: 0.0
        }
    );
    assert!(err.to_string().contains("circle.radius_m"));
    let err = PathConfig::Lemniscate73 {
        height_m: -1.6,
        rotation_rad: 0.0,
        speed_mps: -0.5,
        scale: 1.0,
        center_m: [0.0; 2],
    }
    .validate()
    .unwrap_err();
    assert_eq!(
        err,
        PathError::NotPositive {
            field: "lemniscate73.speed_mps".into(),
            value: -0.5
        }
    );
    let err = PathConfig::Lemniscate32 {
        height_m: f64::INFINITY,
        center_m: [0.0; 2],
    }
    .validate()
    .unwrap_err();
    assert!(
        matches!(err, PathError::NotFinite { ref field, value } if field == "lemniscate32.height_m" && value.is_infinite())
    );
    let err = PathConfig::Line {
        start_m: [0.0, f64::NAN, 0.0],
        velocity_mps: [0.0; 3],
    }
    .validate()
    .unwrap_err();
    assert!(
        matches!(err, PathError::NotFinite { ref field, value } if field == "line.start_m[1]" && value.is_nan())
    );
    let err = PathConfig::Waypoints {
        points_m: vec![[0.0; 3]],
        speed_mps: 1.0,
        closed_loop: false,
    }
    .build()
    .unwrap_err();
    assert!(matches!(
        err,
        PathError::TooFewWaypoints {
            count: 1,
            minimum: 2,
            ..
        }
    ));
    let err = PathConfig::Waypoints {
        points_m: vec![[0.0; 3], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
        speed_mps: 1.0,
        closed_loop: false,
    }
    .build()
    .unwrap_err();
    assert!(matches!(err, PathError::ZeroLengthSegment { index: 2, .. }));
    let err = PathConfig::Waypoints {
        points_m: vec![[0.0; 3], [1.0, 0.0, f64::NAN]],
        speed_mps: 1.0,
        closed_loop: false,
    }
    .build()
    .unwrap_err();
    assert!(
        matches!(err, PathError::NotFinite { ref field, .. } if field == "waypoints.points_m[1][2]")
    );
    // Non-finite time does not panic.
    for (_, cfg) in all_configs() {
        let _ = cfg.build().unwrap().sample(f64::NAN);
    }
}
