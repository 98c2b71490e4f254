//! The arm's interface: what a user of a Manfred-style arm may ask of it ([`Arm`],
//! [`ArmCommand`]), what it publishes every cycle ([`ArmState`]), the one policy that admits
//! or refuses a request ([`admission`]), a timed joint trajectory ([`Trajectory`]), the
//! [`Clock`] every control loop is given, and [`FakeArm`], an ideal arm for tests.
//!
//! It knows no bus: the CANopen backend (`driver`) implements [`Arm`], and the planner and the
//! pendant depend on this crate only. Units are SI (radians, rad/s, newton-metres, seconds).

#![warn(missing_docs)]

pub mod admission;
mod arm;
mod bus;
pub mod conformance;
mod error;
pub mod fake;
mod state;
mod trajectory;

pub use admission::{Situation, Standing, Verdict};
pub use arm::{Arm, ArmCommand, RequestId, TeachParams, home_if_needed, wait_until};
pub use bus::BusState;
pub use clock::{Clock, SimClock, SystemClock};
pub use error::ArmError;
pub use fake::FakeArm;
pub use state::{
    ArmState, DriveState, JointIndex, JointSet, Phase, Refusal, SdoFailure, StopReason,
    TrackProgress, TrackPush,
};
pub use trajectory::{Trajectory, TrajectoryError, TrajectoryPoint};
