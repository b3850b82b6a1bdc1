//! Fixed-size, zero-copy payloads exchanged between Echelon's processes over iceoryx2.
//!
//! Every payload is `#[repr(C)]`, `Copy`, holds no heap data and carries an explicit, versioned
//! iceoryx2 type name (`echelon::Truth.v1`, ...), so two separately built binaries agree on it
//! (iceoryx2 compares type name, size and alignment). The layouts have no implicit padding:
//! every struct ends with an explicit `reserved` byte array where needed, which keeps them
//! readable from other languages (e.g. a Python `ctypes.Structure`). Change a layout, bump the
//! `.vN` suffix of its type name.
//!
//! Every payload starts with the same three fields:
//! - `frame: u64`: the motion-capture frame number the data belongs to,
//! - `time_s: f64`: the simulation/experiment time of that frame, s,
//! - `stamp_wall_ns: u64`: `CLOCK_MONOTONIC` when published, ns (see [`monotonic_ns`];
//!   the bus crate's `Publisher::publish` fills it in), for latency measurements only.
//!
//! Vectors are plain `[f64; N]` arrays in the payloads; the helper methods convert to and from
//! nalgebra. Frames: {I} is the inertial NED frame (z down, heights negative), {B} the body frame
//! (x forward, y right, z down). Attitudes are unit quaternions `[w, x, y, z]` rotating body
//! vectors into NED (`v_I = q * v_B`).
//!
//! ```
//! use echelon_messages::{Pose, Message};
//! use nalgebra::{UnitQuaternion, Vector3};
//!
//! let mut pose = Pose { frame: 7, time_s: 0.14, tracked: 1, ..Pose::default() };
//! pose.set_position(&Vector3::new(1.0, 2.0, -1.5));
//! pose.set_attitude(&UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5));
//! assert!(pose.is_finite());
//! assert_eq!(pose.position(), Vector3::new(1.0, 2.0, -1.5));
//! assert!((pose.attitude().euler_angles().2 - 0.5).abs() < 1e-12);
//! assert_eq!(Message::frame(&pose), 7);
//! ```

use core::fmt;

use bytemuck::{Pod, Zeroable};
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};

pub mod layout;
pub mod topic;
pub mod wire;

use crate::topic::TopicKind;

/// `CLOCK_MONOTONIC` now, in nanoseconds (the clock of every `stamp_wall_ns`).
///
/// Comparable across processes on one machine; not related to wall-clock (UTC) time.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc_timespec::Timespec::default();
    libc_timespec::clock_monotonic(&mut ts);
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

/// A tiny safe wrapper over `clock_gettime(CLOCK_MONOTONIC)` without a libc dependency.
mod libc_timespec {
    #[repr(C)]
    #[derive(Default)]
    pub struct Timespec {
        pub tv_sec: i64,
        pub tv_nsec: i64,
    }

    unsafe extern "C" {
        fn clock_gettime(clock_id: i32, tp: *mut Timespec) -> i32;
    }

    /// `CLOCK_MONOTONIC` on Linux.
    const CLOCK_MONOTONIC: i32 = 1;

    pub fn clock_monotonic(ts: &mut Timespec) {
        // SAFETY: `ts` is a valid, exclusively borrowed `struct timespec` (64-bit Linux layout);
        // CLOCK_MONOTONIC is always supported, so the call cannot fail.
        unsafe {
            clock_gettime(CLOCK_MONOTONIC, ts);
        }
    }
}

/// What the bus needs to know about a payload: its topic kind, its frame number and its checks.
///
/// Every payload is also [`bytemuck::Pod`] (its derive proves at compile time that the struct has
/// no padding and only plain fields), so its bytes are exactly its fields: [`Message::as_bytes`]
/// and [`Message::from_bytes`] carry it where shared memory does not reach (the Zenoh bridge).
pub trait Message: ZeroCopySend + Copy + fmt::Debug + Default + Pod + 'static {
    /// The topic kind this payload travels on (the bus refuses any other).
    const KIND: TopicKind;
    /// The iceoryx2 type name (same string as the `#[type_name]` attribute).
    const TYPE_NAME: &'static str;
    /// The motion-capture frame number the data belongs to.
    fn frame(&self) -> u64;
    /// Simulation/experiment time of that frame, s.
    fn time_s(&self) -> f64;
    /// `CLOCK_MONOTONIC` at publication, ns.
    fn stamp_wall_ns(&self) -> u64;
    /// Sets the publication stamp, ns.
    fn set_stamp_wall_ns(&mut self, ns: u64);
    /// True when every floating-point field is finite.
    fn is_finite(&self) -> bool;

    /// The payload's bytes, in memory order (what iceoryx2's shared memory holds).
    fn as_bytes(&self) -> &[u8] {
        bytemuck::bytes_of(self)
    }

    /// A payload from exactly `size_of::<Self>()` bytes (any alignment); `None` for any other
    /// length. Every bit pattern is a value (integers and floats only): the receiver's checks
    /// (finite numbers, frames) judge it as they judge a sample from shared memory.
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        bytemuck::try_pod_read_unaligned(bytes).ok()
    }
}

/// True when every element is finite (usable in `const fn`).
pub const fn all_finite(xs: &[f64]) -> bool {
    let mut i = 0;
    while i < xs.len() {
        if !xs[i].is_finite() {
            return false;
        }
        i += 1;
    }
    true
}

/// `[f64; 3]` to a nalgebra vector.
pub fn vec3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

/// A nalgebra vector to `[f64; 3]`.
pub fn arr3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// `[f64; 2]` to a nalgebra vector.
pub fn vec2(a: [f64; 2]) -> Vector2<f64> {
    Vector2::new(a[0], a[1])
}

/// A nalgebra vector to `[f64; 2]`.
pub fn arr2(v: &Vector2<f64>) -> [f64; 2] {
    [v.x, v.y]
}

/// `[w, x, y, z]` to a unit quaternion (normalised; a zero quaternion gives the identity).
pub fn quat_from_wxyz(q: [f64; 4]) -> UnitQuaternion<f64> {
    let raw = Quaternion::new(q[0], q[1], q[2], q[3]);
    if raw.norm_squared() > 0.0 {
        UnitQuaternion::from_quaternion(raw)
    } else {
        UnitQuaternion::identity()
    }
}

/// A unit quaternion to `[w, x, y, z]`.
pub fn quat_to_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// The identity attitude `[1, 0, 0, 0]`.
pub const IDENTITY_WXYZ: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

macro_rules! impl_message {
    ($ty:ty, $kind:expr, $name:literal) => {
        impl Message for $ty {
            const KIND: TopicKind = $kind;
            const TYPE_NAME: &'static str = $name;
            fn frame(&self) -> u64 {
                self.frame
            }
            fn time_s(&self) -> f64 {
                self.time_s
            }
            fn stamp_wall_ns(&self) -> u64 {
                self.stamp_wall_ns
            }
            fn set_stamp_wall_ns(&mut self, ns: u64) {
                self.stamp_wall_ns = ns;
            }
            fn is_finite(&self) -> bool {
                <$ty>::is_finite(self)
            }
        }
    };
}

// ---------------------------------------------------------------------------------------------
// Truth
// ---------------------------------------------------------------------------------------------

/// The true state of one airframe: plant -> mocap emulator, brain, recorder.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("echelon::Truth.v1")]
pub struct Truth {
    /// Motion-capture frame number this state belongs to (the latest frame the plant knows).
    pub frame: u64,
    /// Simulation/experiment time of this state, s.
    pub time_s: f64,
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_wall_ns: u64,
    /// Position of the centre of mass in {I} (NED), m.
    pub position_ned_m: [f64; 3],
    /// Inertial velocity in {I} (NED), m/s.
    pub velocity_ned_mps: [f64; 3],
    /// Attitude, unit quaternion `[w, x, y, z]`, body {B} -> NED {I}.
    pub attitude_wxyz: [f64; 4],
    /// Angular velocity of {B} relative to {I}, in {B} (what a gyro reads), rad/s.
    pub angular_velocity_body_radps: [f64; 3],
    /// Inertial acceleration in {I} (NED) under the applied thrust and gravity, m/s²
    /// (what the full-state measurement model of Section 3.3 measures).
    pub acceleration_ned_mps2: [f64; 3],
    /// Thrust applied, along -z_B, N (>= 0).
    pub thrust_n: f64,
    /// Frame number of the last command applied (`Command::frame`).
    pub command_frame: u64,
    /// Bitfield of `Truth::ON_GROUND`, `ARMED`, `FAILSAFE`, `LANDED`, `COMMAND_STALE`.
    pub flags: u32,
    /// Padding, always zero.
    pub reserved: [u8; 4],
}

impl Truth {
    /// Resting on the floor (ground contact active).
    pub const ON_GROUND: u32 = 1 << 0;
    /// Motors armed (a `Command` with mode disarm clears it).
    pub const ARMED: u32 = 1 << 1;
    /// Onboard failsafe active (commands stopped: level, descend, land, cut motors).
    pub const FAILSAFE: u32 = 1 << 2;
    /// Landed after flight (on ground and motors cut).
    pub const LANDED: u32 = 1 << 3;
    /// No fresh command within the plant's command timeout.
    pub const COMMAND_STALE: u32 = 1 << 4;

    /// True when every bit of `flag` is set.
    pub const fn has(&self, flag: u32) -> bool {
        self.flags & flag == flag
    }

    /// True when every floating-point field is finite.
    pub const fn is_finite(&self) -> bool {
        self.time_s.is_finite()
            && all_finite(&self.position_ned_m)
            && all_finite(&self.velocity_ned_mps)
            && all_finite(&self.attitude_wxyz)
            && all_finite(&self.angular_velocity_body_radps)
            && all_finite(&self.acceleration_ned_mps2)
            && self.thrust_n.is_finite()
    }

    /// Position in {I}, m.
    pub fn position(&self) -> Vector3<f64> {
        vec3(self.position_ned_m)
    }
    /// Sets the position in {I}, m.
    pub fn set_position(&mut self, p: &Vector3<f64>) {
        self.position_ned_m = arr3(p);
    }
    /// Inertial velocity in {I}, m/s.
    pub fn velocity(&self) -> Vector3<f64> {
        vec3(self.velocity_ned_mps)
    }
    /// Sets the inertial velocity in {I}, m/s.
    pub fn set_velocity(&mut self, v: &Vector3<f64>) {
        self.velocity_ned_mps = arr3(v);
    }
    /// Attitude body -> NED.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        quat_from_wxyz(self.attitude_wxyz)
    }
    /// Sets the attitude body -> NED.
    pub fn set_attitude(&mut self, q: &UnitQuaternion<f64>) {
        self.attitude_wxyz = quat_to_wxyz(q);
    }
    /// Angular velocity in {B}, rad/s.
    pub fn angular_velocity(&self) -> Vector3<f64> {
        vec3(self.angular_velocity_body_radps)
    }
    /// Sets the angular velocity in {B}, rad/s.
    pub fn set_angular_velocity(&mut self, w: &Vector3<f64>) {
        self.angular_velocity_body_radps = arr3(w);
    }
}

impl Default for Truth {
    fn default() -> Self {
        Self {
            frame: 0,
            time_s: 0.0,
            stamp_wall_ns: 0,
            position_ned_m: [0.0; 3],
            velocity_ned_mps: [0.0; 3],
            attitude_wxyz: IDENTITY_WXYZ,
            angular_velocity_body_radps: [0.0; 3],
            acceleration_ned_mps2: [0.0; 3],
            thrust_n: 0.0,
            command_frame: 0,
            flags: 0,
            reserved: [0; 4],
        }
    }
}

impl_message!(Truth, TopicKind::Truth, "echelon::Truth.v1");

// ---------------------------------------------------------------------------------------------
// Pose
// ---------------------------------------------------------------------------------------------

/// One rigid body as the motion capture sees it: mocap -> brains, recorder.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("echelon::Pose.v1")]
pub struct Pose {
    /// Motion-capture frame number.
    pub frame: u64,
    /// Simulation/experiment time of the frame, s.
    pub time_s: f64,
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_wall_ns: u64,
    /// Measured position in {I} (NED), m (noisy; meaningless when `tracked == 0`).
    pub position_ned_m: [f64; 3],
    /// Measured attitude, unit quaternion `[w, x, y, z]`, body {B} -> NED {I}.
    pub attitude_wxyz: [f64; 4],
    /// Measured inertial velocity in {I} (NED), m/s: only when `rates_valid == 1` (the
    /// full-state measurement model of Section 3.3); zero otherwise.
    pub velocity_ned_mps: [f64; 3],
    /// Measured inertial acceleration in {I} (NED), m/s² (`rates_valid == 1` only).
    pub acceleration_ned_mps2: [f64; 3],
    /// Measured angular velocity in {B}, rad/s (`rates_valid == 1` only).
    pub angular_velocity_body_radps: [f64; 3],
    /// 1 when the body was tracked in this frame, 0 on a dropout.
    pub tracked: u8,
    /// 1 when the three rate fields above carry measurements.
    pub rates_valid: u8,
    /// Padding, always zero.
    pub reserved: [u8; 6],
}

impl Pose {
    /// True when every floating-point field is finite.
    pub const fn is_finite(&self) -> bool {
        self.time_s.is_finite()
            && all_finite(&self.position_ned_m)
            && all_finite(&self.attitude_wxyz)
            && all_finite(&self.velocity_ned_mps)
            && all_finite(&self.acceleration_ned_mps2)
            && all_finite(&self.angular_velocity_body_radps)
    }
    /// True when the body was tracked in this frame.
    pub const fn is_tracked(&self) -> bool {
        self.tracked != 0
    }
    /// True when the velocity, acceleration and angular-velocity fields carry measurements
    /// (`rates_valid`; any nonzero byte, as [`Pose::is_tracked`]).
    pub const fn has_rates(&self) -> bool {
        self.rates_valid != 0
    }
    /// Position in {I}, m.
    pub fn position(&self) -> Vector3<f64> {
        vec3(self.position_ned_m)
    }
    /// Sets the position in {I}, m.
    pub fn set_position(&mut self, p: &Vector3<f64>) {
        self.position_ned_m = arr3(p);
    }
    /// Attitude body -> NED.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        quat_from_wxyz(self.attitude_wxyz)
    }
    /// Sets the attitude body -> NED.
    pub fn set_attitude(&mut self, q: &UnitQuaternion<f64>) {
        self.attitude_wxyz = quat_to_wxyz(q);
    }
}

impl Default for Pose {
    fn default() -> Self {
        Self {
            frame: 0,
            time_s: 0.0,
            stamp_wall_ns: 0,
            position_ned_m: [0.0; 3],
            attitude_wxyz: IDENTITY_WXYZ,
            velocity_ned_mps: [0.0; 3],
            acceleration_ned_mps2: [0.0; 3],
            angular_velocity_body_radps: [0.0; 3],
            tracked: 0,
            rates_valid: 0,
            reserved: [0; 6],
        }
    }
}

impl_message!(Pose, TopicKind::Pose, "echelon::Pose.v1");

// ---------------------------------------------------------------------------------------------
// Command
// ---------------------------------------------------------------------------------------------

/// How a plant interprets a [`Command`] (`Command::mode`).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommandMode {
    /// Thrust plus body torque (`thrust_n`, `torque_body_nm`).
    ThrustTorque = 0,
    /// Thrust plus body angular-velocity setpoint (`thrust_n`, `body_rate_body_radps`), tracked
    /// by the plant's onboard rate loop.
    ThrustBodyRates = 1,
    /// Disarm: motors off.
    Disarm = 2,
}

/// A `Command::mode` byte that names no [`CommandMode`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InvalidCommandMode(pub u8);

impl fmt::Display for InvalidCommandMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid command mode {} (expected 0, 1 or 2)", self.0)
    }
}

impl std::error::Error for InvalidCommandMode {}

impl TryFrom<u8> for CommandMode {
    type Error = InvalidCommandMode;
    fn try_from(v: u8) -> Result<Self, Self::Error> {
        match v {
            0 => Ok(Self::ThrustTorque),
            1 => Ok(Self::ThrustBodyRates),
            2 => Ok(Self::Disarm),
            other => Err(InvalidCommandMode(other)),
        }
    }
}

/// The actuation a brain asks of its plant: brain -> its plant.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("echelon::Command.v1")]
pub struct Command {
    /// Frame number of the pose this command answers.
    pub frame: u64,
    /// Simulation/experiment time of that frame, s.
    pub time_s: f64,
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_wall_ns: u64,
    /// Collective thrust along -z_B, N (>= 0).
    pub thrust_n: f64,
    /// Body torque in {B}, N m (mode 0 only).
    pub torque_body_nm: [f64; 3],
    /// Angular-velocity setpoint of {B} relative to {I}, in {B}, rad/s (mode 1 only).
    pub body_rate_body_radps: [f64; 3],
    /// [`CommandMode`] as a byte: 0 thrust + torque, 1 thrust + body rates, 2 disarm.
    pub mode: u8,
    /// Padding, always zero.
    pub reserved: [u8; 7],
}

impl Command {
    /// True when every floating-point field is finite.
    pub const fn is_finite(&self) -> bool {
        self.time_s.is_finite()
            && self.thrust_n.is_finite()
            && all_finite(&self.torque_body_nm)
            && all_finite(&self.body_rate_body_radps)
    }
    /// The decoded mode.
    pub fn command_mode(&self) -> Result<CommandMode, InvalidCommandMode> {
        CommandMode::try_from(self.mode)
    }
    /// Body torque in {B}, N m.
    pub fn torque(&self) -> Vector3<f64> {
        vec3(self.torque_body_nm)
    }
    /// Sets the body torque in {B}, N m.
    pub fn set_torque(&mut self, t: &Vector3<f64>) {
        self.torque_body_nm = arr3(t);
    }
    /// Body-rate setpoint in {B}, rad/s.
    pub fn body_rate(&self) -> Vector3<f64> {
        vec3(self.body_rate_body_radps)
    }
    /// Sets the body-rate setpoint in {B}, rad/s.
    pub fn set_body_rate(&mut self, w: &Vector3<f64>) {
        self.body_rate_body_radps = arr3(w);
    }
}

impl Default for Command {
    /// A disarm command (motors off): the safe default.
    fn default() -> Self {
        Self {
            frame: 0,
            time_s: 0.0,
            stamp_wall_ns: 0,
            thrust_n: 0.0,
            torque_body_nm: [0.0; 3],
            body_rate_body_radps: [0.0; 3],
            mode: CommandMode::Disarm as u8,
            reserved: [0; 7],
        }
    }
}

impl_message!(Command, TopicKind::Cmd, "echelon::Command.v1");

// ---------------------------------------------------------------------------------------------
// Reference
// ---------------------------------------------------------------------------------------------

/// A follower's trajectory generator, eqs (3)-(6), (12), (17), (20), (34): follower -> recorder,
/// tools.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("echelon::Reference.v1")]
pub struct Reference {
    /// Frame number of the leader pose this reference was computed from.
    pub frame: u64,
    /// Simulation/experiment time of that frame, s.
    pub time_s: f64,
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_wall_ns: u64,
    /// Virtual vehicle position in {I} (NED), m.
    pub position_ned_m: [f64; 3],
    /// Virtual vehicle heading psi_r, about the NED z axis from north, rad.
    pub heading_rad: f64,
    /// Virtual vehicle forward speed u, m/s.
    pub speed_mps: f64,
    /// Virtual vehicle yaw rate r, rad/s.
    pub yaw_rate_radps: f64,
    /// Virtual vehicle vertical velocity (NED z, down positive), m/s.
    pub vertical_velocity_mps: f64,
    /// Reference position handed to the tracking controller, {I} (NED), m.
    pub ref_position_ned_m: [f64; 3],
    /// Reference velocity handed to the tracking controller, {I} (NED), m/s.
    pub ref_velocity_ned_mps: [f64; 3],
    /// Reference acceleration handed to the tracking controller, {I} (NED), m/s^2.
    pub ref_acceleration_ned_mps2: [f64; 3],
    /// Horizontal formation error e1 in the virtual vehicle's frame, eq. (7), m.
    pub e1_m: [f64; 2],
    /// Backstepping error e2, eq. (12), virtual vehicle's frame, m.
    pub e2: [f64; 2],
    /// Integral state xi, eq. (17) (integral of e2), m s.
    pub xi: [f64; 2],
    /// Generator heading psi_r, rad (same as `heading_rad`, kept for the paper's naming).
    pub psi_r_rad: f64,
    /// Vertical error e_z of eq. (34), NED z, m.
    pub e_z_m: f64,
    /// 1 when the generator runs (after the trigger (35)), 0 while initialising (Section 2.6).
    pub generator_on: u8,
    /// Padding, always zero.
    pub reserved: [u8; 7],
}

impl Reference {
    /// True when the generator runs (`generator_on`; any nonzero byte).
    pub const fn generator_is_on(&self) -> bool {
        self.generator_on != 0
    }
    /// True when every floating-point field is finite.
    pub const fn is_finite(&self) -> bool {
        self.time_s.is_finite()
            && all_finite(&self.position_ned_m)
            && self.heading_rad.is_finite()
            && self.speed_mps.is_finite()
            && self.yaw_rate_radps.is_finite()
            && self.vertical_velocity_mps.is_finite()
            && all_finite(&self.ref_position_ned_m)
            && all_finite(&self.ref_velocity_ned_mps)
            && all_finite(&self.ref_acceleration_ned_mps2)
            && all_finite(&self.e1_m)
            && all_finite(&self.e2)
            && all_finite(&self.xi)
            && self.psi_r_rad.is_finite()
            && self.e_z_m.is_finite()
    }
    /// Virtual vehicle position in {I}, m.
    pub fn position(&self) -> Vector3<f64> {
        vec3(self.position_ned_m)
    }
    /// Reference position in {I}, m.
    pub fn ref_position(&self) -> Vector3<f64> {
        vec3(self.ref_position_ned_m)
    }
    /// Reference velocity in {I}, m/s.
    pub fn ref_velocity(&self) -> Vector3<f64> {
        vec3(self.ref_velocity_ned_mps)
    }
    /// Reference acceleration in {I}, m/s^2.
    pub fn ref_acceleration(&self) -> Vector3<f64> {
        vec3(self.ref_acceleration_ned_mps2)
    }
    /// Sets the reference handed to the tracking controller ({I}: m, m/s, m/s^2).
    pub fn set_reference(&mut self, p: &Vector3<f64>, v: &Vector3<f64>, a: &Vector3<f64>) {
        self.ref_position_ned_m = arr3(p);
        self.ref_velocity_ned_mps = arr3(v);
        self.ref_acceleration_ned_mps2 = arr3(a);
    }
    /// e1, m.
    pub fn e1(&self) -> Vector2<f64> {
        vec2(self.e1_m)
    }
    /// e2, m.
    pub fn e2(&self) -> Vector2<f64> {
        vec2(self.e2)
    }
    /// xi, m s.
    pub fn xi(&self) -> Vector2<f64> {
        vec2(self.xi)
    }
}

impl Default for Reference {
    fn default() -> Self {
        Self {
            frame: 0,
            time_s: 0.0,
            stamp_wall_ns: 0,
            position_ned_m: [0.0; 3],
            heading_rad: 0.0,
            speed_mps: 0.0,
            yaw_rate_radps: 0.0,
            vertical_velocity_mps: 0.0,
            ref_position_ned_m: [0.0; 3],
            ref_velocity_ned_mps: [0.0; 3],
            ref_acceleration_ned_mps2: [0.0; 3],
            e1_m: [0.0; 2],
            e2: [0.0; 2],
            xi: [0.0; 2],
            psi_r_rad: 0.0,
            e_z_m: 0.0,
            generator_on: 0,
            reserved: [0; 7],
        }
    }
}

impl_message!(Reference, TopicKind::Reference, "echelon::Reference.v1");

// ---------------------------------------------------------------------------------------------
// Status
// ---------------------------------------------------------------------------------------------

pub use echelon_core::brain_state::{BrainState, InvalidBrainState};
use echelon_core::faults::{ActionKind, FaultOccurrence, FaultTarget, Phase};

/// A brain's role (`Status::role`).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Role {
    /// Flies its own path.
    #[default]
    Leader = 0,
    /// Follows another vehicle.
    Follower = 1,
}

/// A `Status::role` byte that names no [`Role`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InvalidRole(pub u8);

impl fmt::Display for InvalidRole {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "invalid role {} (expected 0 leader or 1 follower)",
            self.0
        )
    }
}

impl std::error::Error for InvalidRole {}

impl TryFrom<u8> for Role {
    type Error = InvalidRole;
    fn try_from(v: u8) -> Result<Self, Self::Error> {
        match v {
            0 => Ok(Self::Leader),
            1 => Ok(Self::Follower),
            other => Err(InvalidRole(other)),
        }
    }
}

/// A brain's health and progress: every brain -> the others, recorder, tools.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("echelon::Status.v1")]
pub struct Status {
    /// Frame number of the last pose the brain processed.
    pub frame: u64,
    /// Simulation/experiment time of that frame, s.
    pub time_s: f64,
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_wall_ns: u64,
    /// Distance to its initial reference (Section 2.6), m: the input of the trigger (35).
    pub start_error_m: f64,
    /// Distance between its pose and its tracking reference, m.
    pub tracking_error_m: f64,
    /// Norm of its formation error (e1, e_z), m (0 for a leader).
    pub formation_error_m: f64,
    /// Poses accepted.
    pub frames_received: u64,
    /// Poses rejected by the receive checks (non-finite, backwards, untracked).
    pub frames_rejected: u64,
    /// Poses that arrived too late to be used for their frame.
    pub frames_late: u64,
    /// Frames for which no pose arrived at all.
    pub frames_missed: u64,
    /// Where this brain's reference starts (Section 2.6), {I} (NED), m: a leader's path start,
    /// a follower's virtual vehicle at initialisation. Valid when `has_start == 1`. A follower of
    /// this brain initialises its virtual vehicle with respect to it.
    pub start_position_ned_m: [f64; 3],
    /// Heading of that start reference, rad (from north towards east).
    pub start_heading_rad: f64,
    /// Heading of this brain's reference now, rad (a rejoining follower uses it when its leader
    /// does not move).
    pub heading_rad: f64,
    /// [`BrainState`] as a byte.
    pub state: u8,
    /// [`Role`] as a byte: 0 leader, 1 follower.
    pub role: u8,
    /// 1 once the trigger (35) has fired (set by the leader, echoed by followers).
    pub formation_started: u8,
    /// 1 when `start_position_ned_m` and `start_heading_rad` are valid.
    pub has_start: u8,
    /// Padding, always zero.
    pub reserved: [u8; 4],
}

impl Status {
    /// True when every floating-point field is finite.
    pub const fn is_finite(&self) -> bool {
        self.time_s.is_finite()
            && self.start_error_m.is_finite()
            && self.tracking_error_m.is_finite()
            && self.formation_error_m.is_finite()
            && all_finite(&self.start_position_ned_m)
            && self.start_heading_rad.is_finite()
            && self.heading_rad.is_finite()
    }
    /// The decoded state.
    pub fn brain_state(&self) -> Result<BrainState, InvalidBrainState> {
        BrainState::try_from(self.state)
    }
    /// The decoded role.
    pub fn brain_role(&self) -> Result<Role, InvalidRole> {
        Role::try_from(self.role)
    }
    /// True when the role byte says follower.
    pub fn is_follower(&self) -> bool {
        self.brain_role() == Ok(Role::Follower)
    }
    /// True once the trigger (35) has fired (`formation_started`; any nonzero byte).
    pub const fn formation_has_started(&self) -> bool {
        self.formation_started != 0
    }
    /// The start reference (`start_position_ned_m`, `start_heading_rad`), when `has_start` says
    /// it is valid (any nonzero byte).
    pub const fn has_start_reference(&self) -> bool {
        self.has_start != 0
    }
}

impl Default for Status {
    fn default() -> Self {
        Self {
            frame: 0,
            time_s: 0.0,
            stamp_wall_ns: 0,
            start_error_m: 0.0,
            tracking_error_m: 0.0,
            formation_error_m: 0.0,
            frames_received: 0,
            frames_rejected: 0,
            frames_late: 0,
            frames_missed: 0,
            state: BrainState::Waiting as u8,
            role: Role::Leader as u8,
            start_position_ned_m: [0.0; 3],
            start_heading_rad: 0.0,
            heading_rad: 0.0,
            formation_started: 0,
            has_start: 0,
            reserved: [0; 4],
        }
    }
}

impl_message!(Status, TopicKind::Status, "echelon::Status.v1");

// ---------------------------------------------------------------------------------------------
// Tick
// ---------------------------------------------------------------------------------------------

/// The clock: mocap emulator -> everyone, on the swarm-wide topic `<swarm>/mocap/frame`
/// ([`crate::topic::TopicKind::Frame`], vehicle [`crate::topic::CLOCK_SOURCE`]).
///
/// Published once per motion-capture frame, after that frame's poses, in both clock modes: in
/// lockstep it is the barrier's "frame k is out" (brains answer with their command for k,
/// plants integrate `[t_k, t_k + dt_s]` and publish truth for k + 1); in real time it only
/// tells the frame rate and time base.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("echelon::Tick.v1")]
pub struct Tick {
    /// The motion-capture frame number just published.
    pub frame: u64,
    /// Simulation/experiment time t_k of that frame, s.
    pub time_s: f64,
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_wall_ns: u64,
    /// Time to the next frame, t_{k+1} - t_k, s.
    pub dt_s: f64,
    /// 1 in lockstep mode, 0 in real time.
    pub lockstep: u8,
    /// Padding, always zero.
    pub reserved: [u8; 7],
}

impl Tick {
    /// An observer's acknowledgement of this frame, as it publishes it on its own frame topic:
    /// the frame, its time, step and mode; no wall stamp (the publisher stamps it).
    pub fn acknowledgement(&self) -> Self {
        Self {
            frame: self.frame,
            time_s: self.time_s,
            dt_s: self.dt_s,
            lockstep: self.lockstep,
            ..Self::default()
        }
    }

    /// True when every floating-point field is finite.
    pub const fn is_finite(&self) -> bool {
        self.time_s.is_finite() && self.dt_s.is_finite()
    }
}

impl Default for Tick {
    fn default() -> Self {
        Self {
            frame: 0,
            time_s: 0.0,
            stamp_wall_ns: 0,
            dt_s: 0.02,
            lockstep: 0,
            reserved: [0; 7],
        }
    }
}

impl_message!(Tick, TopicKind::Frame, "echelon::Tick.v1");

// ---------------------------------------------------------------------------------------------
// FaultEvent
// ---------------------------------------------------------------------------------------------

/// A fault that was applied, ended or restarted: launcher or `echelon inject` -> mocap emulator,
/// recorder, tools, on the swarm-wide topic `<swarm>/faults/fault`
/// ([`crate::topic::TopicKind::Fault`], vehicle [`crate::topic::FAULT_SOURCE`]). The wire form
/// of [`FaultOccurrence`] ([`FaultEvent::of`], [`FaultEvent::occurrence`]); its codes are
/// `echelon_core::faults`'s.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("echelon::FaultEvent.v1")]
pub struct FaultEvent {
    /// The frame at which it happened ([`FaultOccurrence::frame`]).
    pub frame: u64,
    /// Sim time of that frame, s.
    pub time_s: f64,
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_wall_ns: u64,
    /// [`FaultOccurrence::value`]: sigma (m), latency (frames) or commands per frame.
    pub value: f64,
    /// Its index in the scenario's `[[faults]]`; [`FaultEvent::LIVE`] for a live injection.
    pub index: u32,
    /// [`FaultOccurrence::span_frames`].
    pub span_frames: u32,
    /// [`echelon_core::faults::ActionKind::code`].
    pub action: u8,
    /// [`echelon_core::faults::FaultTarget::code`].
    pub target: u8,
    /// [`echelon_core::faults::Phase::code`].
    pub phase: u8,
    /// Padding, always zero.
    pub reserved: [u8; 5],
    /// The target's vehicle name, UTF-8, zero-padded (empty for the mocap and the recorder).
    pub vehicle: [u8; 32],
}

impl FaultEvent {
    /// `index` of a fault injected live (not from the scenario).
    pub const LIVE: u32 = u32::MAX;

    /// The wire form of `o` (a vehicle name longer than 32 bytes is cut: names are at most 32
    /// ASCII characters).
    pub fn of(o: &FaultOccurrence) -> Self {
        let mut vehicle = [0u8; 32];
        for (d, s) in vehicle
            .iter_mut()
            .zip(o.target.vehicle().unwrap_or("").bytes())
        {
            *d = s;
        }
        Self {
            frame: o.frame,
            time_s: o.time_s,
            stamp_wall_ns: 0,
            value: o.value,
            index: o
                .index
                .map_or(Self::LIVE, |i| u32::try_from(i).unwrap_or(Self::LIVE - 1)),
            span_frames: o.span_frames,
            action: o.action.code(),
            target: o.target.code(),
            phase: o.phase.code(),
            reserved: [0; 5],
            vehicle,
        }
    }
    /// The occurrence it carries; `None` when a code is unknown or the name is not UTF-8.
    pub fn occurrence(&self) -> Option<FaultOccurrence> {
        let n = self.vehicle.iter().position(|b| *b == 0).unwrap_or(32);
        let name = std::str::from_utf8(&self.vehicle[..n]).ok()?;
        Some(FaultOccurrence {
            frame: self.frame,
            time_s: self.time_s,
            index: (self.index != Self::LIVE).then_some(self.index as usize),
            action: ActionKind::from_code(self.action)?,
            target: FaultTarget::from_code(self.target, name)?,
            phase: Phase::from_code(self.phase)?,
            span_frames: self.span_frames,
            value: self.value,
        })
    }
    /// True when every floating-point field is finite.
    pub const fn is_finite(&self) -> bool {
        self.time_s.is_finite() && self.value.is_finite()
    }
}

impl Default for FaultEvent {
    fn default() -> Self {
        Self::of(&FaultOccurrence {
            frame: 0,
            time_s: 0.0,
            index: None,
            action: ActionKind::Kill,
            target: FaultTarget::Mocap,
            phase: Phase::Applied,
            span_frames: 0,
            value: 0.0,
        })
    }
}

impl_message!(FaultEvent, TopicKind::Fault, "echelon::FaultEvent.v1");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flag_bytes_and_the_role_decode() {
        let mut s = Status::default();
        assert!(!s.is_follower() && !s.formation_has_started() && !s.has_start_reference());
        s.role = Role::Follower as u8;
        s.formation_started = 1;
        s.has_start = 1;
        assert!(s.is_follower() && s.formation_has_started() && s.has_start_reference());
        s.role = 7;
        assert!(!s.is_follower());
        assert_eq!(s.brain_role(), Err(InvalidRole(7)));
        let mut p = Pose::default();
        assert!(!p.is_tracked() && !p.has_rates());
        p.tracked = 1;
        p.rates_valid = 1;
        assert!(p.is_tracked() && p.has_rates());
        let mut r = Reference::default();
        assert!(!r.generator_is_on());
        r.generator_on = 1;
        assert!(r.generator_is_on());
    }

    #[test]
    fn layouts_have_no_implicit_padding() {
        assert_eq!(core::mem::size_of::<Truth>(), 152 + 24);
        assert_eq!(core::mem::size_of::<Pose>(), 8 * 19 + 8);
        assert_eq!(core::mem::size_of::<Command>(), 8 * 10 + 8);
        assert_eq!(core::mem::size_of::<Reference>(), 8 * 27 + 8);
        assert_eq!(core::mem::size_of::<Status>(), 8 * 15 + 8);
        assert_eq!(core::mem::size_of::<Tick>(), 8 * 4 + 8);
        assert_eq!(core::mem::size_of::<FaultEvent>(), 8 * 4 + 16 + 32);
    }

    #[test]
    fn type_names_match_attribute() {
        // SAFETY: `type_name` is only unsafe to implement, calling it has no precondition.
        unsafe {
            assert_eq!(Truth::type_name(), Truth::TYPE_NAME);
            assert_eq!(Pose::type_name(), Pose::TYPE_NAME);
            assert_eq!(Command::type_name(), Command::TYPE_NAME);
            assert_eq!(Reference::type_name(), Reference::TYPE_NAME);
            assert_eq!(Status::type_name(), Status::TYPE_NAME);
            assert_eq!(Tick::type_name(), Tick::TYPE_NAME);
            assert_eq!(FaultEvent::type_name(), FaultEvent::TYPE_NAME);
        }
    }

    #[test]
    fn finite_checks() {
        let mut t = Truth::default();
        assert!(t.is_finite());
        t.velocity_ned_mps[1] = f64::NAN;
        assert!(!t.is_finite());
        let mut r = Reference::default();
        r.xi[1] = f64::INFINITY;
        assert!(!r.is_finite());
    }

    #[test]
    fn enums_round_trip() {
        for v in 0..=7u8 {
            assert_eq!(BrainState::try_from(v).map(|s| s as u8), Ok(v));
        }
        assert_eq!(BrainState::try_from(8), Err(InvalidBrainState(8)));
        assert_eq!(CommandMode::try_from(3), Err(InvalidCommandMode(3)));
        assert_eq!(Role::try_from(1), Ok(Role::Follower));
    }

    #[test]
    fn nalgebra_helpers() {
        let mut t = Truth::default();
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        t.set_attitude(&q);
        assert!(t.attitude().angle_to(&q) < 1e-12);
        assert_eq!(quat_from_wxyz([0.0; 4]), UnitQuaternion::identity());
        t.set_position(&Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(t.position_ned_m, [1.0, 2.0, 3.0]);
        assert!(monotonic_ns() > 0);
    }
}
