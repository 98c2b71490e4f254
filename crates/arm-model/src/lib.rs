//! The arm model: the URDF and bus/drive settings in `config/arm/`, forward and inverse
//! kinematics through `k`, the mapping between the arm and a task's planning space, and
//! rigid-body dynamics (gravity torques, mass matrix, forward dynamics) in f64.
//!
//! The joint count is a const generic `N` checked against the URDF when a model is built, so
//! joint vectors live on the stack and the dynamics never allocate; Manfred has six joints and
//! `ArmModel`, `Joints` default to that. Units are SI everywhere: metres, radians, seconds,
//! newton-metres, in the URDF root link's frame (x forward, z up for Manfred).
//!
//! Who calls what: the driver loads an [`ArmConfig`] and calls [`Dynamics::gravity_torques`]
//! every cycle in teach mode; the simulator calls [`Dynamics::forward_dynamics`]; the planner
//! maps demonstrations and paths through [`ArmCoordinates`] and [`ArmModel::inverse_kinematics`]; the
//! CANopen backend and the simulated drives convert to and from the drives' units with
//! [`JointScale`].

#![warn(missing_docs)]

pub mod config;
pub mod coordinates;
mod description;
pub mod dynamics;
pub mod homing;
pub mod ik;
pub mod kin;
mod model;
pub mod scale;

pub use config::{
    ArmConfig, ConfigError, JointConfig, PAYLOAD_COM_MAX, PUSH_TIME_MAX_CYCLES, PayloadConfig,
    PushConfig, REDUCED_TOOL_SPEED, SafetyConfig,
};
pub use coordinates::{
    ArmCoordinates, ArmCoordinatesError, ORIENTATION_COLUMNS, Orientation, recorded_columns,
};
pub use description::{ChainDescription, Inertial, JointDescription, UrdfError};
pub use dynamics::{Dynamics, DynamicsError, Payload};
pub use homing::{Encoder, HomingConfig};
pub use ik::{AxisMask, IkError, IkOptions, IkTarget};
pub use kin::Kinematics;
pub use model::{ArmModel, InvalidLimits, LimitViolation};
pub use nalgebra::Isometry3;
pub use scale::{BadScale, JointScale};

/// Manfred's joint count.
pub const MANFRED_DOF: usize = 6;

/// Joint positions (rad), velocities (rad/s), accelerations (rad/s²) or torques (N m), one
/// entry per moving joint, root to tool.
pub type JointVector<const N: usize> = nalgebra::SVector<f64, N>;

/// A joint vector of Manfred's arm.
pub type Joints = JointVector<MANFRED_DOF>;

/// Limits of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// rad (`-inf` for a continuous joint)
    pub lower: f64,
    /// rad (`+inf` for a continuous joint)
    pub upper: f64,
    /// Largest speed, rad/s.
    pub velocity: f64,
    /// Largest torque, N m.
    pub effort: f64,
}

impl JointLimits {
    /// Whether `q` (rad) lies within the position limits, ends included; NaN never does.
    pub fn contains(&self, q: f64) -> bool {
        (self.lower..=self.upper).contains(&q)
    }
}

#[cfg(test)]
mod tests;
