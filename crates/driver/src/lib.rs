//! The CANopen backend of the arm's interface (`arm_interface::Arm`): a [`Controller`] that
//! brings up and drives CiA 402 drives over any `canopen::CanBus`, with its safety wrappers
//! and watchdogs and teach mode, and [`CanopenArm`], the handle that runs it on its own thread.
//!
//! Users of an arm see SI units only (radians, rad/s, newton-metres, seconds). Encoder
//! increments and per-mille torques never leave this backend: it converts with
//! `arm_model::JointScale` (shared with the simulated drives) and packs [`drive_words`]. The
//! interface's types are re-exported so a user of this backend names one crate.

#![warn(missing_docs)]

mod canopen_arm;
mod controller;
pub mod drive_words;
mod error;
pub mod limits;
pub mod watchdog;

pub use canopen_arm::{CanopenArm, QUEUE_CAPACITY, SHUTDOWN_TIMEOUT};
pub use controller::{Controller, ControllerOptions, REQUEST_CAPACITY, teach_params};
pub use error::DriverError;

pub use arm_interface::{
    Arm, ArmCommand, ArmError, ArmState, BusState, DriveState, FakeArm, JointIndex, JointSet,
    Phase, Refusal, RequestId, SdoFailure, StopReason, TeachParams, TrackProgress, TrackPush,
    Trajectory, TrajectoryError, TrajectoryPoint, admission, home_if_needed, wait_until,
};
