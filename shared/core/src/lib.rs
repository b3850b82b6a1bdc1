//! # echelon-core
//!
//! The library every Echelon process uses: the control laws, models and estimators of
//! Roldão, Cunha, Cabecinhas, Silvestre and Oliveira, "A leader-following trajectory generator
//! with application to quadrotor formation flight", Robotics and Autonomous Systems 62 (2014)
//! (equation numbers in the doc comments are the paper's), plus reference paths, scenario
//! configuration and the single-process simulator.
//!
//! ## Axis convention
//! Every vector is in the inertial NED frame {I} unless its name or doc says otherwise:
//! x north, y east, z **down** (heights are negative, the floor is z = 0), right-hand rule.
//! Body frame {B}: x forward, y right, z down; thrust acts along -z_B. All units are SI.

pub mod brain;
pub mod brain_state;
pub mod estimator;
pub mod faults;
pub mod firmware;
pub mod generator;
pub mod handover;
pub mod hold;
pub mod mocap;
pub mod mocap_faults;
pub mod names;
pub mod own_state;
pub mod paths;
pub mod plant;
pub mod quadrotor;
pub mod recovery;
pub mod saturation;
pub mod scenario;
pub mod sim;
pub mod summary;
pub mod supervision;
pub mod tracking;
pub mod virtual_vehicle;
