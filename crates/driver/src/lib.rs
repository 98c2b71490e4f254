//! The `Arm` trait, the hardware abstraction the pendant and the planner see, and what sits
//! behind it: the CANopen backend over any `CanBus`, the safety wrappers and watchdogs, teach
//! mode and the recorder.
//!
//! Users of an arm see SI units only (radians, rad/s, newton-metres, seconds). Encoder
//! increments and per-mille torques never leave the CANopen backend ([`units`] and
//! [`process_data`] are the only modules that know them).

#![warn(missing_docs)]

mod arm;
mod canopen_arm;
mod controller;
mod error;
pub mod fake;
pub mod limits;
pub mod process_data;
pub mod recorder;
mod state;
mod trajectory;
pub mod units;
pub mod watchdog;

pub use arm::{Arm, ArmCommand, TeachParams, wait_until};
pub use canopen_arm::{CanopenArm, QUEUE_CAPACITY, SHUTDOWN_TIMEOUT};
pub use controller::{Controller, ControllerOptions, REQUEST_CAPACITY, teach_params};
pub use error::{ArmError, DriverError};
pub use fake::FakeArm;
pub use recorder::{Recorder, RecorderError, Recording, recover};
pub use state::{
    ArmState, DriveState, JointIndex, Phase, Refusal, SdoFailure, StopReason, TrackProgress,
};
pub use trajectory::{Trajectory, TrajectoryError, TrajectoryPoint};

/// The CAN controller state the driver publishes in [`ArmState::bus`] and reacts to: canopen's
/// own type, re-exported so users of an arm need not depend on the CANopen crate.
pub use canopen::BusState;
