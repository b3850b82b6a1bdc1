//! The quadrotor model of Section 3.1, eqs (36)-(42), in NED, with ground contact, integrated by a
//! Lie-group Runge-Kutta step that keeps the attitude a rotation.
//!
//! ```text
//! Ṙ = R S(ω)                                           (36)
//! ṗ = R v = v_I                                        (37)  (we keep the inertial velocity v_I)
//! v̇_I = -(T/m) r₃ + g u₃,  r₃ = R u₃                   (38) with (40), rotated to {I}
//! ω̇ = J⁻¹ (m_ext - ω × J ω)                            (39)
//! m_ext = J τ + ω × J ω   ⇒   ω̇ = τ                    (41), (42)
//! ```
//!
//! | paper | code |
//! |---|---|
//! | `R` | [`QuadrotorState::attitude`] (body → NED) |
//! | `p` | [`QuadrotorState::position_m`] |
//! | `R v` | [`QuadrotorState::velocity_mps`] |
//! | `ω` | [`QuadrotorState::angular_velocity_radps`] (body) |
//! | `m`, `J`, `g` | [`QuadrotorParams`] |
//! | `T` | [`ActuatorInput::thrust_n`] |
//! | `m_ext` | [`ActuatorInput::torque_body_nm`] |
//!
//! **Integration.** [`Quadrotor::step`] is the Runge-Kutta-Munthe-Kaas method of order 4: the
//! attitude is written `R = R₀ Exp(θ)` over the step, `θ̇ = J_r(θ)⁻¹ ω` (right Jacobian of SO(3)),
//! classical RK4 runs on `(p, v_I, θ, ω)`, and `R₁ = R₀ Exp(θ₁)`; the quaternion is renormalised,
//! so the attitude stays a rotation to machine precision over any run (tested over 10⁶ steps).
//!
//! **Ground contact.** The floor is the plane `z = 0` (NED: z > 0 is under it). A vehicle on the
//! floor stays there, level and still, until the thrust's upward component exceeds its weight; a
//! vehicle that reaches the floor moving down lands: it stops, levels (keeping its yaw) and is on
//! the floor again. The touchdown speed is kept for the failsafe and the recorder.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// `u₃ = [0 0 1]ᵀ`.
pub fn u3() -> Vector3<f64> {
    Vector3::z()
}

/// `S(a)`: the skew-symmetric matrix with `S(a) b = a × b`.
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    a.cross_matrix()
}

/// Physical parameters of one airframe. Defaults: Section 3.3, m = 0.1 kg,
/// I_xx = I_yy = 1e-3 kg m², I_zz = 2e-3 kg m², g = 9.81 m/s².
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuadrotorParams {
    /// `m`, kg.
    pub mass_kg: f64,
    /// Diagonal of `J` (principal moments, products of inertia 0), kg m².
    pub inertia_kgm2: [f64; 3],
    /// `g`, m/s².
    pub gravity_mps2: f64,
    /// Largest thrust the rotors give, N (commands are clipped to `[0, max]`); default 4 m g.
    pub max_thrust_n: f64,
    /// Largest torque magnitude per axis, N m; default 0.05.
    pub max_torque_nm: f64,
}

impl Default for QuadrotorParams {
    fn default() -> Self {
        Self {
            mass_kg: 0.1,
            inertia_kgm2: [1e-3, 1e-3, 2e-3],
            gravity_mps2: 9.81,
            max_thrust_n: 4.0 * 0.1 * 9.81,
            max_torque_nm: 0.05,
        }
    }
}

/// Why a [`QuadrotorParams`] is unusable.
#[derive(Debug, Clone, PartialEq)]
pub enum QuadrotorParamsError {
    /// A parameter is not finite or not strictly positive.
    NotPositive {
        /// The parameter's field name in [`QuadrotorParams`] (e.g. `mass_kg`, `inertia_kgm2[2]`).
        name: &'static str,
        /// The offending value.
        value: f64,
    },
}

impl std::fmt::Display for QuadrotorParamsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotPositive { name, value } => {
                write!(
                    f,
                    "vehicle parameter {name} must be finite and > 0, got {value}"
                )
            }
        }
    }
}

impl std::error::Error for QuadrotorParamsError {}

impl QuadrotorParams {
    /// `J`.
    pub fn inertia(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::from(self.inertia_kgm2))
    }

    /// Checks every parameter, naming the first bad one.
    pub fn validate(&self) -> Result<(), QuadrotorParamsError> {
        let [ixx, iyy, izz] = self.inertia_kgm2;
        for (name, value) in [
            ("mass_kg", self.mass_kg),
            ("inertia_kgm2[0]", ixx),
            ("inertia_kgm2[1]", iyy),
            ("inertia_kgm2[2]", izz),
            ("gravity_mps2", self.gravity_mps2),
            ("max_thrust_n", self.max_thrust_n),
            ("max_torque_nm", self.max_torque_nm),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(QuadrotorParamsError::NotPositive { name, value });
            }
        }
        Ok(())
    }
}

/// The rigid body's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadrotorState {
    /// `p`, NED, m.
    pub position_m: Vector3<f64>,
    /// `R v`, the inertial velocity, NED, m/s.
    pub velocity_mps: Vector3<f64>,
    /// `R`, body → NED.
    pub attitude: UnitQuaternion<f64>,
    /// `ω`, body frame, rad/s (what a gyro measures).
    pub angular_velocity_radps: Vector3<f64>,
    /// On the floor (see the module doc).
    pub on_ground: bool,
}

impl Default for QuadrotorState {
    fn default() -> Self {
        Self::at_rest_on_floor(Vector3::zeros(), 0.0)
    }
}

impl QuadrotorState {
    /// At rest on the floor at horizontal position `xy` (its z is ignored), level, heading `yaw`.
    pub fn at_rest_on_floor(position_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            position_m: Vector3::new(position_m.x, position_m.y, 0.0),
            velocity_mps: Vector3::zeros(),
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
            angular_velocity_radps: Vector3::zeros(),
            on_ground: true,
        }
    }

    /// In the air at `position_m` with roll, pitch, yaw (ZYX Euler angles), at rest.
    pub fn in_air(position_m: Vector3<f64>, roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Self {
        Self {
            position_m,
            velocity_mps: Vector3::zeros(),
            attitude: UnitQuaternion::from_euler_angles(roll_rad, pitch_rad, yaw_rad),
            angular_velocity_radps: Vector3::zeros(),
            on_ground: false,
        }
    }

    /// `R` as a matrix.
    pub fn rotation(&self) -> Matrix3<f64> {
        *self.attitude.to_rotation_matrix().matrix()
    }

    /// `r₃ = R u₃`, the body z axis in NED (thrust acts along `-r₃`).
    pub fn body_z(&self) -> Vector3<f64> {
        self.attitude * u3()
    }

    /// Whether every number is finite.
    pub fn is_finite(&self) -> bool {
        self.position_m.iter().all(|x| x.is_finite())
            && self.velocity_mps.iter().all(|x| x.is_finite())
            && self.attitude.coords.iter().all(|x| x.is_finite())
            && self.angular_velocity_radps.iter().all(|x| x.is_finite())
    }
}

/// What the rotors produce: thrust `T` along `-z_B` and the body torque `m_ext` (41).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActuatorInput {
    /// `T`, N, ≥ 0.
    pub thrust_n: f64,
    /// `m_ext`, body frame, N m.
    pub torque_body_nm: Vector3<f64>,
}

/// Time derivative of the state in the local coordinates of the RKMK step.
#[derive(Debug, Clone, Copy, Default)]
struct Rate {
    p: Vector3<f64>,
    v: Vector3<f64>,
    theta: Vector3<f64>,
    w: Vector3<f64>,
}

/// `Exp: so(3) → SO(3)` of a rotation vector.
fn exp_so3(theta: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*theta)
}

/// `J_r(θ)⁻¹ ω`: the rate of the rotation vector θ of `R = R₀ Exp(θ)` for body rate ω.
fn right_jacobian_inverse_times(theta: &Vector3<f64>, w: &Vector3<f64>) -> Vector3<f64> {
    let a = theta.norm();
    let tw = theta.cross(w);
    let ttw = theta.cross(&tw);
    let c = if a < 1e-4 {
        // Series of 1/a² - (1 + cos a) / (2 a sin a) = 1/12 + a²/720 + O(a⁴).
        1.0 / 12.0 + a * a / 720.0
    } else {
        1.0 / (a * a) - (1.0 + a.cos()) / (2.0 * a * a.sin())
    };
    w + tw * 0.5 + ttw * c
}

/// An airframe: parameters and state, with the model's integrator.
#[derive(Debug, Clone)]
pub struct Quadrotor {
    params: QuadrotorParams,
    inertia: Matrix3<f64>,
    inertia_inv: Matrix3<f64>,
    /// The state.
    pub state: QuadrotorState,
    /// Vertical speed at the last touchdown, m/s (down positive).
    pub last_touchdown_speed_mps: f64,
    /// Whether the floor `z = 0` exists (default true). The paper's simulations of Section 3.3
    /// have none: its upside-down start falls through `z = 0` while righting itself.
    pub floor_enabled: bool,
}

impl Quadrotor {
    /// An airframe with validated parameters in `state`.
    pub fn new(
        params: QuadrotorParams,
        state: QuadrotorState,
    ) -> Result<Self, QuadrotorParamsError> {
        params.validate()?;
        let inertia = params.inertia();
        let inertia_inv = Matrix3::from_diagonal(&inertia.diagonal().map(|x| 1.0 / x));
        Ok(Self {
            params,
            inertia,
            inertia_inv,
            state,
            last_touchdown_speed_mps: 0.0,
            floor_enabled: true,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &QuadrotorParams {
        &self.params
    }

    /// `J`.
    pub fn inertia(&self) -> &Matrix3<f64> {
        &self.inertia
    }

    /// Clips an input to what the rotors can give (thrust in `[0, max]`, torque per axis).
    pub fn saturate(&self, input: &ActuatorInput) -> ActuatorInput {
        let t = self.params.max_torque_nm;
        ActuatorInput {
            thrust_n: if input.thrust_n.is_finite() {
                input.thrust_n.clamp(0.0, self.params.max_thrust_n)
            } else {
                0.0
            },
            torque_body_nm: input
                .torque_body_nm
                .map(|x| if x.is_finite() { x.clamp(-t, t) } else { 0.0 }),
        }
    }

    /// `m_ext = J τ + ω × J ω` (41): the torque that gives angular acceleration `τ` (42).
    pub fn torque_for_angular_acceleration(
        &self,
        angular_acceleration_radps2: &Vector3<f64>,
        angular_velocity_radps: &Vector3<f64>,
    ) -> Vector3<f64> {
        self.inertia * angular_acceleration_radps2
            + angular_velocity_radps.cross(&(self.inertia * angular_velocity_radps))
    }

    fn rate(&self, r0: &UnitQuaternion<f64>, y: &Rate, input: &ActuatorInput) -> Rate {
        let attitude = r0 * exp_so3(&y.theta);
        let r3 = attitude * u3();
        let m = self.params.mass_kg;
        let jw = self.inertia * y.w;
        Rate {
            p: y.v,
            v: -r3 * (input.thrust_n / m) + u3() * self.params.gravity_mps2,
            theta: right_jacobian_inverse_times(&y.theta, &y.w),
            w: self.inertia_inv * (input.torque_body_nm - y.w.cross(&jw)),
        }
    }

    /// Advances the state by `dt_s` with the input held (zero-order hold), then applies ground
    /// contact.
    pub fn step(&mut self, input: &ActuatorInput, dt_s: f64) {
        let input = self.saturate(input);
        self.step_with(dt_s, |_| input);
    }

    /// Advances the state by `dt_s` with an input evaluated at every Runge-Kutta stage from the
    /// stage's state: the closed loop of a continuous-time controller (used by the tests of
    /// Section 3.3's Lyapunov function). The input is not clipped.
    pub fn step_with(
        &mut self,
        dt_s: f64,
        mut input: impl FnMut(&QuadrotorState) -> ActuatorInput,
    ) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let s0 = self.state;
        if s0.on_ground && self.floor_enabled {
            let i = input(&s0);
            // Net vertical force (NED, down positive) of thrust and weight.
            let up = -i.thrust_n * s0.body_z().z + self.params.mass_kg * self.params.gravity_mps2;
            if up >= 0.0 {
                self.state.velocity_mps = Vector3::zeros();
                self.state.angular_velocity_radps = Vector3::zeros();
                self.state.position_m.z = 0.0;
                return;
            }
            self.state.on_ground = false;
        }
        let r0 = s0.attitude;
        let y0 = Rate {
            p: s0.position_m,
            v: s0.velocity_mps,
            theta: Vector3::zeros(),
            w: s0.angular_velocity_radps,
        };
        let add = |y: &Rate, k: &Rate, h: f64| Rate {
            p: y.p + k.p * h,
            v: y.v + k.v * h,
            theta: y.theta + k.theta * h,
            w: y.w + k.w * h,
        };
        let state_of = |y: &Rate| QuadrotorState {
            position_m: y.p,
            velocity_mps: y.v,
            attitude: r0 * exp_so3(&y.theta),
            angular_velocity_radps: y.w,
            on_ground: false,
        };
        let h = dt_s;
        let i1 = input(&state_of(&y0));
        let k1 = self.rate(&r0, &y0, &i1);
        let y1 = add(&y0, &k1, h / 2.0);
        let i2 = input(&state_of(&y1));
        let k2 = self.rate(&r0, &y1, &i2);
        let y2 = add(&y0, &k2, h / 2.0);
        let i3 = input(&state_of(&y2));
        let k3 = self.rate(&r0, &y2, &i3);
        let y3 = add(&y0, &k3, h);
        let i4 = input(&state_of(&y3));
        let k4 = self.rate(&r0, &y3, &i4);
        let y = Rate {
            p: y0.p + (k1.p + k2.p * 2.0 + k3.p * 2.0 + k4.p) * (h / 6.0),
            v: y0.v + (k1.v + k2.v * 2.0 + k3.v * 2.0 + k4.v) * (h / 6.0),
            theta: (k1.theta + k2.theta * 2.0 + k3.theta * 2.0 + k4.theta) * (h / 6.0),
            w: y0.w + (k1.w + k2.w * 2.0 + k3.w * 2.0 + k4.w) * (h / 6.0),
        };
        let mut attitude = r0 * exp_so3(&y.theta);
        attitude.renormalize();
        self.state = QuadrotorState {
            position_m: y.p,
            velocity_mps: y.v,
            attitude,
            angular_velocity_radps: y.w,
            on_ground: false,
        };
        if self.floor_enabled && self.state.position_m.z >= 0.0 && self.state.velocity_mps.z >= 0.0
        {
            self.touch_down();
        }
    }

    /// Lands: on the floor, still, level with the same yaw.
    fn touch_down(&mut self) {
        self.last_touchdown_speed_mps = self.state.velocity_mps.z;
        let (_, _, yaw) = self.state.attitude.euler_angles();
        self.state = QuadrotorState::at_rest_on_floor(self.state.position_m, yaw);
    }
}
