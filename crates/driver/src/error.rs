//! Errors a user of the `Arm` trait can see.

use std::time::Duration;

use crate::{BusState, Phase, TrajectoryError};

/// Why an [`crate::Arm`] request could not even be queued, or a wait gave up. What the control
/// loop does with a queued request (refusal, quick stop) shows in the published state instead,
/// because it is decided a cycle later on the control thread.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    #[error("the arm's control loop is not running (it stopped or was never started)")]
    Disconnected,
    #[error(
        "the arm's request queue is full ({capacity} requests waiting); the control loop is not keeping up"
    )]
    QueueFull { capacity: usize },
    #[error("invalid trajectory: {0}")]
    Trajectory(#[from] TrajectoryError),
    #[error("teach parameters: {field} {problem}")]
    TeachParams {
        field: &'static str,
        problem: String,
    },
    #[error("timed out after {after:?} waiting for {what}; the arm is {phase}")]
    Timeout {
        what: String,
        after: Duration,
        phase: Phase,
    },
    #[error("cannot wait for {what} on a simulated clock from here; step the control loop instead")]
    SimulatedClock { what: String },
    /// The request needs a healthy bus and the master's CAN controller is in `state`
    /// (error-passive or bus-off); it was not queued. Enable again once
    /// [`crate::ArmState::bus`] is error-active (or error-warning).
    #[error(
        "cannot {request} while the CAN bus is {state}: the drives are powered only on an error-active or error-warning bus"
    )]
    BusDegraded {
        request: &'static str,
        state: BusState,
    },
}

/// Why a [`crate::Controller`] or a [`crate::CanopenArm`] could not be built from an arm's
/// config. Each names the joint (`q1`..`q6`) and the config field at fault.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error("{file}: the CANopen backend drives {expected} joints, the config lists {found}")]
    JointCount {
        file: String,
        expected: usize,
        found: usize,
    },
    #[error("{file}: joints[{index}] (q{q}): {field}: {problem}", index = joint, q = joint + 1)]
    Joint {
        file: String,
        joint: usize,
        field: &'static str,
        problem: String,
    },
    #[error("{file}: {field}: {problem}")]
    Config {
        file: String,
        field: &'static str,
        problem: String,
    },
    #[error("master node id {node}: {problem}")]
    MasterNode { node: u8, problem: &'static str },
    #[error("cannot start the control thread: {0}")]
    Thread(#[source] std::io::Error),
}
