//! Reference paths for leaders, with analytic time derivatives up to the 4th (snap).
//!
//! The trajectory generator needs the leader's motion up to the second derivative
//! (`p_L`, `ṗ_L`, `p̈_L`, Section 2.1 and eqs. (15), (20), (34)); the quadrotor tracking controller
//! of Section 3.2 needs jerk and snap of the trajectory it tracks, so every path here provides
//! all four derivatives in closed form (no finite differences).
//!
//! ## Paths and paper equations
//! * [`PathConfig::Lemniscate32`]: the simulation lemniscate of Section 2.4, eq. (32),
//!   `p_L(t) = [2 cos(0.25 t), sin(0.5 t)]`, flown at constant height.
//! * [`PathConfig::Lemniscate73`]: the experiment's lemniscate of Section 4.1, eq. (73), with the
//!   correction documented on the variant (Bernoulli's lemniscate flown at a constant speed).
//! * [`PathConfig::Circle`], [`PathConfig::Line`], [`PathConfig::Hover`],
//!   [`PathConfig::Waypoints`]: not in the paper, for tests and scenarios. A circle has constant
//!   curvature (`κ̇_L = 0`, case (a) of Section 2.3), a line has `κ_L = 0`.
//!
//! ## Symbols
//! | paper | code |
//! |---|---|
//! | `t` | `t_s` (path time, s; every path starts at `t_s = 0`) |
//! | `p_L`, `ṗ_L`, `p̈_L` | [`PathSample::position`], [`PathSample::velocity`], [`PathSample::acceleration`] |
//! | `γ` (73) | `3 θ`, where `θ` is the standard Bernoulli parameter used internally |
//! | `γ̇ = √(1 + sin²(γ/3))` | `θ̇ = (V/a) √(1 + sin² θ)` with `V` = `speed_mps`, `a` = 1.5 m · `scale` |
//! | `κ_L` (27) | curvature of the x-y projection; [`ReferencePath::max_horizontal_curvature_per_m`] |
//! | `V_L` (25) | `|ṗ_L|` (horizontal speed) |
//!
//! ## Frame
//! Inertial NED: x north, y east, z down, so flight heights are negative. "Counter-clockwise in
//! the x-y plane" below means the mathematically positive sense with x drawn to the right and y
//! drawn up, as in the paper's figures (x rotates towards y). Seen from above on a north-up map
//! that same sense is clockwise, because z points down.
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
use std::fmt;

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// One sample of a reference path at path time `t`: position and its first four time derivatives,
/// all in the inertial NED frame (m, m/s, m/s², m/s³, m/s⁴).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSample {
    /// Position at `t` (a leader's `p_L`; `p_d` of (43) when fed to the tracker), NED, m.
    pub position: Vector3<f64>,
    /// First time derivative of the position (`ṗ_d`), NED, m/s.
    pub velocity: Vector3<f64>,
    /// Second time derivative of the position (`p̈_d`), NED, m/s².
    pub acceleration: Vector3<f64>,
    /// Third time derivative of the position (`p_d⁽³⁾`), NED, m/s³.
    pub jerk: Vector3<f64>,
    /// Fourth time derivative of the position (`p_d⁽⁴⁾`, needed by (70)), NED, m/s⁴.
    pub snap: Vector3<f64>,
}

impl PathSample {
    /// The sample of a body at rest at `position_m` (NED, m).
    pub fn at_rest(position_m: Vector3<f64>) -> Self {
        Self {
            position: position_m,
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
            jerk: Vector3::zeros(),
            snap: Vector3::zeros(),
        }
    }
}

/// A leader's reference path: position and derivatives as a function of path time.
pub trait ReferencePath: Send + Sync + fmt::Debug {
    /// Position and its first four derivatives at path time `t_s` (s). The path starts at
    /// `t_s = 0`; periodic paths repeat, and non-periodic ones are extended naturally (lines) or
    /// hold their end points (waypoints). A non-finite `t_s` gives non-finite samples.
    fn sample(&self, t_s: f64) -> PathSample;

    /// Maximum curvature (1/m) of the path's x-y projection, for the paper's condition
    /// `|d_x κ_L| < 1` (Lemma 2, Section 2.3). Each implementation documents whether the value is
    /// analytic or found by dense sampling. `f64::INFINITY` if the horizontal direction of motion
    /// changes while stopped (waypoint corners).
    fn max_horizontal_curvature_per_m(&self) -> f64;

    /// Period (s) of a periodic path, `None` otherwise.
    fn period_s(&self) -> Option<f64>;
}

/// A path configuration field that failed validation.
#[derive(Debug, Clone, PartialEq)]
pub enum PathError {
    /// `field` holds a NaN or infinite `value`.
    NotFinite {
        /// The field's path as the configuration spells it (`variant.field[index]`).
        field: String,
        /// The offending value.
        value: f64,
    },
    /// `field` must be strictly positive but holds `value`.
    NotPositive {
        /// The field's path as the configuration spells it (`variant.field`).
        field: String,
        /// The offending value (zero or negative).
        value: f64,
    },
    /// `field` holds `count` waypoints but at least `minimum` are needed.
    TooFewWaypoints {
        /// The waypoint list's path as the configuration spells it (`waypoints.points_m`).
        field: String,
        /// How many waypoints the list holds.
        count: usize,
        /// How many waypoints a path needs at least (2).
        minimum: usize,
    },
    /// Waypoint `index` of `field` equals the previous one, giving a zero-length segment.
    ZeroLengthSegment {
        /// The waypoint list's path as the configuration spells it (`waypoints.points_m`).
        field: String,
        /// Index in the list of the waypoint that repeats its predecessor (≥ 1).
        index: usize,
    },
}

impl fmt::Display for PathError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NotFinite { field, value } => write!(f, "{field} must be finite, got {value}"),
            Self::NotPositive { field, value } => {
                write!(f, "{field} must be strictly positive, got {value}")
            }
            Self::TooFewWaypoints {
                field,
                count,
                minimum,
            } => write!(f, "{field} needs at least {minimum} waypoints, got {count}"),
            Self::ZeroLengthSegment { field, index } => write!(
                f,
                "{field}[{index}] repeats the previous waypoint (zero-length segment)"
            ),
        }
    }
}

impl std::error::Error for PathError {}

fn default_lem32_height_m() -> f64 {
    -1.5
}
fn default_lem73_height_m() -> f64 {
    -1.6
}
fn default_lem73_rotation_rad() -> f64 {
    FRAC_PI_4
}
fn default_speed_mps() -> f64 {
    0.5
}
fn default_scale() -> f64 {
    1.0
}
fn default_radius_m() -> f64 {
    1.0
}
fn default_circle_center_m() -> [f64; 3] {
    [0.0, 0.0, -1.5]
}

/// Configuration of a leader's reference path (all lengths m, speeds m/s, angles rad, NED).
///
/// Serialized with an internal `kind` tag, e.g. in TOML
/// `kind = "lemniscate73"` / `speed_mps = 0.5`. Missing fields take the defaults listed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PathConfig {
    /// Eq. (32) (Section 2.4): `p(t) = [2 cos(0.25 t), sin(0.5 t)] + center_m`, `z = height_m`.
    /// Period 8π s ≈ 25.13 s. Path time is used as-is, there is no speed parameter (the speed
    /// varies between 0.331 and 0.707 m/s). Max horizontal curvature 2.395 m⁻¹ (dense sampling).
    Lemniscate32 {
        /// Constant z (m, NED, negative is up). Default −1.5 m.
        #[serde(default = "default_lem32_height_m")]
        height_m: f64,
        /// Horizontal offset `[x, y]` (m). Default `[0, 0]`.
        #[serde(default)]
        center_m: [f64; 2],
    },
    /// The experiment's lemniscate, eq. (73) (Section 4.1), corrected to the constant speed the
    /// text promises.
    ///
    /// **Decision.** Eq. (73) as printed, `[ (3/2) sin(γ/3), (3/4) sin(2γ/3) ] / (1 + sin²(γ/3))`
    /// with `γ̇ = √(1 + sin² γ)`, does not have constant speed: its speed varies between about
    /// 0.164 and 0.707 m/s (computed by `lemniscate73_as_printed_speed_is_not_constant` in
    /// `tests/paths.rs`). With `cos(γ/3)` in the first component and `γ̇ = √(1 + sin²(γ/3))`,
    ///
    /// `p(γ) = [ (3/2) cos(γ/3), (3/4) sin(2γ/3) ] / (1 + sin²(γ/3))`,
    ///
    /// it is Bernoulli's lemniscate with half-width `a = 1.5 m` flown at exactly `a/3 = 0.5 m/s`
    /// (`|dp/dγ| = (a/3)/√(1 + sin²(γ/3))`). That is what is implemented; `speed_mps` scales the
    /// time law, `γ̇ = (3 V / a) √(1 + sin²(γ/3))`, and `scale` scales `a = 1.5 m · scale`.
    /// The curve is rotated by `rotation_rad` counter-clockwise in the x-y plane (x towards y,
    /// see the module docs), shifted by `center_m` and flown at `z = height_m`.
    ///
    /// **Start.** At `t = 0`, `γ = 0` and the path point is the lobe vertex `[a, 0]` rotated,
    /// i.e. `[1.0607, 1.0607]` m for the defaults, moving in the rotated +y direction. (The
    /// paper's `p_L(0) = [−1, 0.48, 0]` is where the leader rests on the floor before take-off,
    /// not a point of the path.) The period is `4 K(−1) a / V ≈ 15.73 s` for the defaults
    /// (`K(−1) ≈ 1.311029`, perimeter ≈ 7.866 m).
    ///
    /// **Time law.** `γ(t)` has no closed form. It is solved per sample: the arc length is an
    /// incomplete elliptic integral `s(θ) = a F(θ | −1)` (θ = γ/3), evaluated with Carlson's
    /// `R_F` (relative error < 1e-15), and `θ(t)` is found by Newton's method on `s(θ) = V t`
    /// to |Δθ| < 1e-13 rad (position error < 1e-12 m for |t| below about 1e4 s).
    /// `γ̇, γ̈, γ⃛, γ⁗` are analytic in `γ`, and the four derivatives of `p` follow by exact
    /// Taylor-series (jet) arithmetic through `γ(t)`, i.e. the chain rule.
    Lemniscate73 {
        /// Constant z (m, NED). Default −1.6 m.
        #[serde(default = "default_lem73_height_m")]
        height_m: f64,
        /// Counter-clockwise rotation of the curve in the x-y plane (rad). Default π/4.
        #[serde(default = "default_lem73_rotation_rad")]
        rotation_rad: f64,
        /// Constant speed along the path (m/s). Default 0.5 m/s.
        #[serde(default = "default_speed_mps")]
        speed_mps: f64,
        /// Size factor (dimensionless): half-width `a = 1.5 m · scale`. Default 1.
        #[serde(default = "default_scale")]
        scale: f64,
        /// Horizontal offset `[x, y]` (m) of the curve's centre (its crossing point). Default 0.
        #[serde(default)]
        center_m: [f64; 2],
    },
    /// Horizontal circle of `radius_m` around `center_m` (whose z is the flight height), at
    /// constant speed, starting at phase 0, i.e. at `center + [radius, 0, 0]`.
    /// `clockwise = false` flies counter-clockwise in the x-y plane (x towards y, module docs).
    Circle {
        /// Centre (m, NED). Default `[0, 0, −1.5]`.
        #[serde(default = "default_circle_center_m")]
        center_m: [f64; 3],
        /// Radius (m). Default 1 m.
        #[serde(default = "default_radius_m")]
        radius_m: f64,
        /// Speed (m/s). Default 0.5 m/s.
        #[serde(default = "default_speed_mps")]
        speed_mps: f64,
        /// Sense of motion. Default `false` (counter-clockwise).
        #[serde(default)]
        clockwise: bool,
    },
    /// Straight line at constant velocity: `p(t) = start_m + velocity_mps · t`.
    Line {
        /// Position at `t = 0` (m, NED).
        start_m: [f64; 3],
        /// Constant velocity (m/s, NED); may be zero.
        velocity_mps: [f64; 3],
    },
    /// Stationary point.
    Hover {
        /// Position (m, NED).
        position_m: [f64; 3],
    },
    /// Rest-to-rest straight segments through `points_m`, C⁴ in time.
    ///
    /// Segment `i` from `a` to `b` is `p(s) = a + (b − a) h(s)`, `s = (t − t_i)/T_i ∈ [0, 1]`,
    /// where `h(s) = 126 s⁵ − 420 s⁶ + 540 s⁷ − 315 s⁸ + 70 s⁹` is the 9th-order smoothstep
    /// (`h' = 630 s⁴ (1 − s)⁴`): `h', h'', h''', h''''` vanish at both ends, so velocity through
    /// snap are zero at every waypoint and the path is C⁴. `T_i = |b − a| / speed_mps`, so
    /// `speed_mps` is the *average* speed of every segment; the peak speed, mid-segment, is
    /// `630/256 ≈ 2.46 ×` that. The leader stops at each waypoint, so the horizontal curvature
    /// is unbounded at a corner (reported as `f64::INFINITY`) and 0 elsewhere.
    /// Before `t = 0` the path holds the first point. Open paths hold the last point after the
    /// end (`period_s() = None`); with `closed_loop` a last segment returns to the first point
    /// (omitted if the last point already equals the first) and the path repeats.
    Waypoints {
        /// At least 2 points (m, NED); consecutive points must differ.
        points_m: Vec<[f64; 3]>,
        /// Average speed of each segment (m/s). Default 0.5 m/s.
        #[serde(default = "default_speed_mps")]
        speed_mps: f64,
        /// Close the path back to the first point and repeat. Default `false`.
        #[serde(default)]
        closed_loop: bool,
    },
}

impl Default for PathConfig {
    /// The experiment's path, [`PathConfig::Lemniscate73`] with its defaults.
    fn default() -> Self {
        Self::Lemniscate73 {
            height_m: default_lem73_height_m(),
            rotation_rad: default_lem73_rotation_rad(),
            speed_mps: default_speed_mps(),
            scale: default_scale(),
            center_m: [0.0, 0.0],
        }
    }
}

fn check_finite(field: &str, value: f64) -> Result<(), PathError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(PathError::NotFinite {
            field: field.to_owned(),
            value,
        })
    }
}

fn check_positive(field: &str, value: f64) -> Result<(), PathError> {
    check_finite(field, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(PathError::NotPositive {
            field: field.to_owned(),
            value,
        })
    }
}

fn check_finite_array(field: &str, values: &[f64]) -> Result<(), PathError> {
    for (i, &v) in values.iter().enumerate() {
        check_finite(&format!("{field}[{i}]"), v)?;
    }
    Ok(())
}

impl PathConfig {
    /// Checks every field; the error names the first offending field (as
    /// `variant.field[index]`) and its value.
    pub fn validate(&self) -> Result<(), PathError> {
        match self {
            Self::Lemniscate32 { height_m, center_m } => {
                check_finite("lemniscate32.height_m", *height_m)?;
                check_finite_array("lemniscate32.center_m", center_m)
            }
            Self::Lemniscate73 {
                height_m,
                rotation_rad,
                speed_mps,
                scale,
                center_m,
            } => {
                check_finite("lemniscate73.height_m", *height_m)?;
                check_finite("lemniscate73.rotation_rad", *rotation_rad)?;
                check_positive("lemniscate73.speed_mps", *speed_mps)?;
                check_positive("lemniscate73.scale", *scale)?;
                check_finite_array("lemniscate73.center_m", center_m)
            }
            Self::Circle {
                center_m,
                radius_m,
                speed_mps,
                ..
            } => {
                check_finite_array("circle.center_m", center_m)?;
                check_positive("circle.radius_m", *radius_m)?;
                check_positive("circle.speed_mps", *speed_mps)
            }
            Self::Line {
                start_m,
                velocity_mps,
            } => {
                check_finite_array("line.start_m", start_m)?;
                check_finite_array("line.velocity_mps", velocity_mps)
            }
            Self::Hover { position_m } => check_finite_array("hover.position_m", position_m),
            Self::Waypoints {
                points_m,
                speed_mps,
                ..
            } => {
                if points_m.len() < 2 {
                    return Err(PathError::TooFewWaypoints {
                        field: "waypoints.points_m".to_owned(),
                        count: points_m.len(),
                        minimum: 2,
                    });
                }
                for (i, p) in points_m.iter().enumerate() {
                    check_finite_array(&format!("waypoints.points_m[{i}]"), p)?;
                }
                for i in 1..points_m.len() {
                    if points_m[i] == points_m[i - 1] {
                        return Err(PathError::ZeroLengthSegment {
                            field: "waypoints.points_m".to_owned(),
                            index: i,
                        });
                    }
                }
                check_positive("waypoints.speed_mps", *speed_mps)
            }
        }
    }

    /// Validates the configuration and builds the path.
    pub fn build(&self) -> Result<Box<dyn ReferencePath>, PathError> {
        self.validate()?;
        Ok(match self {
            Self::Lemniscate32 { height_m, center_m } => {
                Box::new(Lemniscate32::new(*height_m, *center_m))
            }
            Self::Lemniscate73 {
                height_m,
                rotation_rad,
                speed_mps,
                scale,
                center_m,
            } => Box::new(Lemniscate73 {
                height_m: *height_m,
                rotation: *rotation_rad,
                center_m: Vector2::from(*center_m),
                half_width_m: 1.5 * scale,
                rate_per_s: speed_mps / (1.5 * scale),
            }),
            Self::Circle {
                center_m,
                radius_m,
                speed_mps,
                clockwise,
            } => Box::new(Circle {
                center_m: Vector3::from(*center_m),
                radius_m: *radius_m,
                omega_rad_s: if *clockwise { -1.0 } else { 1.0 } * speed_mps / radius_m,
            }),
            Self::Line {
                start_m,
                velocity_mps,
            } => Box::new(Line {
                start_m: Vector3::from(*start_m),
                velocity_mps: Vector3::from(*velocity_mps),
            }),
            Self::Hover { position_m } => Box::new(Line {
                start_m: Vector3::from(*position_m),
                velocity_mps: Vector3::zeros(),
            }),
            Self::Waypoints {
                points_m,
                speed_mps,
                closed_loop,
            } => Box::new(Waypoints::new(points_m, *speed_mps, *closed_loop)),
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Truncated Taylor series ("jets") of order 4: exact derivatives by the chain rule.

/// Taylor coefficients `c_k = f⁽ᵏ⁾(t)/k!`, k = 0..=4.
#[derive(Debug, Clone, Copy)]
struct Jet([f64; 5]);

const FACTORIAL: [f64; 5] = [1.0, 1.0, 2.0, 6.0, 24.0];

impl Jet {
    fn constant(c: f64) -> Self {
        Self([c, 0.0, 0.0, 0.0, 0.0])
    }
    /// Jet from value and derivatives `[f, f', f'', f''', f'''']`.
    fn from_derivatives(d: [f64; 5]) -> Self {
        Self(std::array::from_fn(|k| d[k] / FACTORIAL[k]))
    }
    fn derivatives(self) -> [f64; 5] {
        std::array::from_fn(|k| self.0[k] * FACTORIAL[k])
    }
    fn add(self, o: Self) -> Self {
        Self(std::array::from_fn(|k| self.0[k] + o.0[k]))
    }
    fn scale(self, s: f64) -> Self {
        Self(self.0.map(|c| c * s))
    }
    fn mul(self, o: Self) -> Self {
        Self(std::array::from_fn(|k| {
            (0..=k).map(|i| self.0[i] * o.0[k - i]).sum()
        }))
    }
    fn div(self, o: Self) -> Self {
        let mut q = [0.0; 5];
        for k in 0..5 {
            let acc: f64 = (1..=k).map(|i| o.0[i] * q[k - i]).sum();
            q[k] = (self.0[k] - acc) / o.0[0];
        }
        Self(q)
    }
    fn sin_cos(self) -> (Self, Self) {
        let u = self.0;
        let mut s = [0.0; 5];
        let mut c = [0.0; 5];
        (s[0], c[0]) = u[0].sin_cos();
        for k in 1..5 {
            let mut ds = 0.0;
            let mut dc = 0.0;
            for j in 1..=k {
                ds += j as f64 * u[j] * c[k - j];
                dc -= j as f64 * u[j] * s[k - j];
            }
            s[k] = ds / k as f64;
            c[k] = dc / k as f64;
        }
        (Self(s), Self(c))
    }
}

fn sample_from_jets(x: Jet, y: Jet, z: Jet) -> PathSample {
    let (dx, dy, dz) = (x.derivatives(), y.derivatives(), z.derivatives());
    let v = |k: usize| Vector3::new(dx[k], dy[k], dz[k]);
    PathSample {
        position: v(0),
        velocity: v(1),
        acceleration: v(2),
        jerk: v(3),
        snap: v(4),
    }
}

/// Maximum of `kappa(t)` over `[0, period_s]` by dense sampling (`n` points) followed by a
/// parabolic refinement around the best sample.
fn max_by_dense_sampling(kappa: impl Fn(f64) -> f64, period_s: f64, n: usize) -> f64 {
    let h = period_s / n as f64;
    let (mut best_i, mut best) = (0usize, f64::NEG_INFINITY);
    for i in 0..n {
        let k = kappa(i as f64 * h);
        if k > best {
            (best_i, best) = (i, k);
        }
    }
    let t = best_i as f64 * h;
    let (km, k0, kp) = (kappa(t - h), best, kappa(t + h));
    let denom = km - 2.0 * k0 + kp;
    if denom < 0.0 {
        let offset = 0.5 * (km - kp) / denom;
        best.max(kappa(t + offset * h))
    } else {
        best
    }
}

fn horizontal_curvature(s: &PathSample) -> f64 {
    let (v, a) = (s.velocity, s.acceleration);
    let speed = v.xy().norm();
    if speed == 0.0 {
        return 0.0;
    }
    (v.x * a.y - v.y * a.x).abs() / speed.powi(3)
}

// ---------------------------------------------------------------------------------------------

/// Eq. (32). Maximum curvature by dense sampling (100 000 points over a period plus parabolic
/// refinement, relative accuracy ≈ 1e-10); computed once at construction. Result: 2.395145 m⁻¹,
/// near the top and bottom of the lobes (κ(π s) = 2 m⁻¹ exactly), not at the lobe tips (0.5 m⁻¹).
#[derive(Debug, Clone)]
struct Lemniscate32 {
    height_m: f64,
    center_m: [f64; 2],
    max_curvature_per_m: f64,
}

impl Lemniscate32 {
    const PERIOD_S: f64 = 8.0 * PI;

    fn new(height_m: f64, center_m: [f64; 2]) -> Self {
        let mut path = Self {
            height_m,
            center_m,
            max_curvature_per_m: 0.0,
        };
        path.max_curvature_per_m = max_by_dense_sampling(
            |t| horizontal_curvature(&path.sample(t)),
            Self::PERIOD_S,
            100_000,
        );
        path
    }
}

impl ReferencePath for Lemniscate32 {
    fn sample(&self, t_s: f64) -> PathSample {
        // d^k/dt^k cos(w t) = w^k cos(w t + k π/2), same for sin.
        let comp = |k: i32| {
            let phase = f64::from(k) * FRAC_PI_2;
            let (wx, wy) = (0.25_f64, 0.5_f64);
            let x = 2.0 * wx.powi(k) * (wx * t_s + phase).cos();
            let y = wy.powi(k) * (wy * t_s + phase).sin();
            if k == 0 {
                Vector3::new(x + self.center_m[0], y + self.center_m[1], self.height_m)
            } else {
                Vector3::new(x, y, 0.0)
            }
        };
        PathSample {
            position: comp(0),
            velocity: comp(1),
            acceleration: comp(2),
            jerk: comp(3),
            snap: comp(4),
        }
    }
    fn max_horizontal_curvature_per_m(&self) -> f64 {
        self.max_curvature_per_m
    }
    fn period_s(&self) -> Option<f64> {
        Some(Self::PERIOD_S)
    }
}

// ---------------------------------------------------------------------------------------------

/// Carlson's symmetric elliptic integral of the first kind `R_F(x, y, z)` (duplication
/// algorithm, relative error < 1e-15 for the arguments used here).
fn carlson_rf(mut x: f64, mut y: f64, mut z: f64) -> f64 {
    const ERRTOL: f64 = 0.0008;
    for _ in 0..64 {
        let (sx, sy, sz) = (x.sqrt(), y.sqrt(), z.sqrt());
        let lambda = sx * (sy + sz) + sy * sz;
        x = 0.25 * (x + lambda);
        y = 0.25 * (y + lambda);
        z = 0.25 * (z + lambda);
        let mu = (x + y + z) / 3.0;
        let (dx, dy, dz) = (1.0 - x / mu, 1.0 - y / mu, 1.0 - z / mu);
        if dx.abs().max(dy.abs()).max(dz.abs()) < ERRTOL {
            let e2 = dx * dy - dz * dz;
            let e3 = dx * dy * dz;
            return (1.0 + (e2 / 24.0 - 0.1 - 3.0 * e3 / 44.0) * e2 + e3 / 14.0) / mu.sqrt();
        }
    }
    f64::NAN
}

/// `K(m = −1) = ∫₀^{π/2} dφ/√(1 + sin²φ)`.
fn lemniscate_quarter() -> f64 {
    carlson_rf(0.0, 2.0, 1.0)
}

/// `F(θ | −1) = ∫₀^θ dφ/√(1 + sin²φ)`, for any real θ.
fn elliptic_f_m1(theta: f64) -> f64 {
    let n = (theta / PI).round();
    let phi = theta - n * PI;
    let (s, c) = phi.sin_cos();
    2.0 * n * lemniscate_quarter() + s * carlson_rf(c * c, 1.0 + s * s, 1.0)
}

/// Eq. (73), corrected: Bernoulli's lemniscate at constant speed (see [`PathConfig::Lemniscate73`]).
/// Maximum curvature analytic: `κ = 3 r / a²` (r = distance from the centre), maximal at the
/// vertices, `κ_max = 3/a` (2 m⁻¹ for a = 1.5 m).
#[derive(Debug, Clone)]
struct Lemniscate73 {
    height_m: f64,
    rotation: f64,
    center_m: Vector2<f64>,
    /// `a` (m).
    half_width_m: f64,
    /// `c = V/a` (1/s): `θ̇ = c √(1 + sin² θ)`.
    rate_per_s: f64,
}

impl Lemniscate73 {
    /// Bernoulli parameter `θ = γ/3` at path time `t_s`: Newton's method on `F(θ|−1)/c = t`.
    fn theta(&self, t_s: f64) -> f64 {
        let c = self.rate_per_s;
        let k = lemniscate_quarter();
        let mut theta = t_s * c * FRAC_PI_2 / k; // mean rate: θ advances π/2 per K/c seconds
        for _ in 0..20 {
            let residual = elliptic_f_m1(theta) / c - t_s;
            let rate = c * (1.0 + theta.sin().powi(2)).sqrt();
            let step = residual * rate;
            theta -= step;
            if step.abs() < 1e-13 * (1.0 + theta.abs()) {
                break;
            }
        }
        theta
    }
}

impl ReferencePath for Lemniscate73 {
    fn sample(&self, t_s: f64) -> PathSample {
        let th = self.theta(t_s);
        let c2 = self.rate_per_s * self.rate_per_s;
        let (s2, co2) = (2.0 * th).sin_cos();
        let d1 = self.rate_per_s * (1.0 + th.sin().powi(2)).sqrt();
        let d2 = 0.5 * c2 * s2;
        let d3 = c2 * co2 * d1;
        let d4 = c2 * (co2 * d2 - 2.0 * s2 * d1 * d1);
        let theta = Jet::from_derivatives([th, d1, d2, d3, d4]);
        let (s, c) = theta.sin_cos();
        let den = Jet::constant(1.0).add(s.mul(s));
        let a = self.half_width_m;
        let x = c.div(den).scale(a);
        let y = s.mul(c).div(den).scale(a);
        let (sr, cr) = self.rotation.sin_cos();
        let mut xr = x.scale(cr).add(y.scale(-sr));
        let mut yr = x.scale(sr).add(y.scale(cr));
        xr.0[0] += self.center_m.x;
        yr.0[0] += self.center_m.y;
        sample_from_jets(xr, yr, Jet::constant(self.height_m))
    }
    fn max_horizontal_curvature_per_m(&self) -> f64 {
        3.0 / self.half_width_m
    }
    fn period_s(&self) -> Option<f64> {
        Some(4.0 * lemniscate_quarter() / self.rate_per_s)
    }
}

// ---------------------------------------------------------------------------------------------

/// Horizontal circle; curvature analytic, `1/radius`.
#[derive(Debug, Clone)]
struct Circle {
    center_m: Vector3<f64>,
    radius_m: f64,
    /// Signed angular rate (rad/s), negative for clockwise.
    omega_rad_s: f64,
}

impl ReferencePath for Circle {
    fn sample(&self, t_s: f64) -> PathSample {
        let w = self.omega_rad_s;
        let phi = w * t_s;
        let comp = |k: i32| {
            let (s, c) = (phi + f64::from(k) * FRAC_PI_2).sin_cos();
            let m = self.radius_m * w.powi(k);
            Vector3::new(m * c, m * s, 0.0)
        };
        PathSample {
            position: self.center_m + comp(0),
            velocity: comp(1),
            acceleration: comp(2),
            jerk: comp(3),
            snap: comp(4),
        }
    }
    fn max_horizontal_curvature_per_m(&self) -> f64 {
        1.0 / self.radius_m
    }
    fn period_s(&self) -> Option<f64> {
        Some(2.0 * PI / self.omega_rad_s.abs())
    }
}

/// Constant-velocity line (also [`PathConfig::Hover`] with zero velocity); curvature 0.
#[derive(Debug, Clone)]
struct Line {
    start_m: Vector3<f64>,
    velocity_mps: Vector3<f64>,
}

impl ReferencePath for Line {
    fn sample(&self, t_s: f64) -> PathSample {
        PathSample {
            position: self.start_m + self.velocity_mps * t_s,
            velocity: self.velocity_mps,
            ..PathSample::at_rest(Vector3::zeros())
        }
    }
    fn max_horizontal_curvature_per_m(&self) -> f64 {
        0.0
    }
    fn period_s(&self) -> Option<f64> {
        None
    }
}

// ---------------------------------------------------------------------------------------------

/// Coefficients of the 9th-order smoothstep `h(s) = Σ H[i] sᶦ`.
const SMOOTHSTEP9: [f64; 10] = [0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0];

/// `dᵏh/dsᵏ` at `s`, k = 0..=4.
fn smoothstep9(s: f64) -> [f64; 5] {
    std::array::from_fn(|k| {
        let mut acc = 0.0;
        for i in (k..SMOOTHSTEP9.len()).rev() {
            // falling factorial i (i-1) ... (i-k+1)
            let ff: f64 = (0..k).map(|j| (i - j) as f64).product();
            acc = acc * s + SMOOTHSTEP9[i] * ff;
        }
        acc
    })
}

#[derive(Debug, Clone)]
struct Segment {
    start_m: Vector3<f64>,
    delta_m: Vector3<f64>,
    t0_s: f64,
    duration_s: f64,
}

/// Rest-to-rest smoothstep segments (see [`PathConfig::Waypoints`]). Curvature: 0 on segments,
/// `f64::INFINITY` if the horizontal direction changes at a waypoint (exact, from the geometry).
#[derive(Debug, Clone)]
struct Waypoints {
    segments: Vec<Segment>,
    total_s: f64,
    closed_loop: bool,
    max_curvature_per_m: f64,
}

impl Waypoints {
    fn new(points_m: &[[f64; 3]], speed_mps: f64, closed_loop: bool) -> Self {
        let mut pts: Vec<Vector3<f64>> = points_m.iter().map(|p| Vector3::from(*p)).collect();
        if closed_loop && pts.first() != pts.last() {
            pts.push(pts[0]);
        }
        let mut segments = Vec::with_capacity(pts.len() - 1);
        let mut t0_s = 0.0;
        for w in pts.windows(2) {
            let delta_m = w[1] - w[0];
            let duration_s = delta_m.norm() / speed_mps;
            segments.push(Segment {
                start_m: w[0],
                delta_m,
                t0_s,
                duration_s,
            });
            t0_s += duration_s;
        }
        // Horizontal directions of the segments that move horizontally, in order.
        let mut dirs: Vec<Vector2<f64>> = segments
            .iter()
            .map(|s| s.delta_m.xy())
            .filter(|d| d.norm() > 1e-12)
            .collect();
        if closed_loop && let Some(first) = dirs.first().copied() {
            dirs.push(first);
        }
        let turns = dirs.windows(2).any(|d| {
            let cross = d[0].perp(&d[1]);
            let dot = d[0].dot(&d[1]);
            dot <= 0.0 || cross.abs() > 1e-12 * d[0].norm() * d[1].norm()
        });
        Self {
            segments,
            total_s: t0_s,
            closed_loop,
            max_curvature_per_m: if turns { f64::INFINITY } else { 0.0 },
        }
    }
}

impl ReferencePath for Waypoints {
    fn sample(&self, t_s: f64) -> PathSample {
        let first = &self.segments[0];
        let last = &self.segments[self.segments.len() - 1];
        let t = if self.closed_loop && t_s > 0.0 {
            t_s.rem_euclid(self.total_s)
        } else {
            t_s
        };
        if t.is_nan() {
            return PathSample::at_rest(Vector3::repeat(f64::NAN));
        }
        if t <= 0.0 {
            return PathSample::at_rest(first.start_m);
        }
        if t >= self.total_s {
            return PathSample::at_rest(last.start_m + last.delta_m);
        }
        let i = self.segments.partition_point(|s| s.t0_s <= t).max(1) - 1;
        let seg = &self.segments[i];
        let s = ((t - seg.t0_s) / seg.duration_s).clamp(0.0, 1.0);
        let h = smoothstep9(s);
        let d = |k: usize| seg.delta_m * (h[k] / seg.duration_s.powi(k as i32));
        PathSample {
            position: seg.start_m + d(0),
            velocity: d(1),
            acceleration: d(2),
            jerk: d(3),
            snap: d(4),
        }
    }
    fn max_horizontal_curvature_per_m(&self) -> f64 {
        self.max_curvature_per_m
    }
    fn period_s(&self) -> Option<f64> {
        self.closed_loop.then_some(self.total_s)
    }
}
