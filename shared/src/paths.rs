//! Reference paths for leaders (stub: being written).
use nalgebra::Vector3;

/// One sample of a reference path at path time `t`: position and its first four time derivatives,
/// all in the inertial NED frame (m, m/s, m/s², m/s³, m/s⁴).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSample {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
    pub jerk: Vector3<f64>,
    pub snap: Vector3<f64>,
}
