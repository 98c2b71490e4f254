//! Errors a user of the `Arm` trait can see.

use std::time::Duration;

use crate::{BusState, Phase};

/// Why an [`crate::Arm`] request could not even be queued, or a wait gave up. What the control
/// loop does with a queued request (refusal, quick stop) shows in the published state instead,
/// because it is decided a cycle later on the control thread.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    /// [`crate::CanopenArm`]'s control thread has ended (while the handle lives, only a panic
    /// ends it), so nothing would carry the request out. Not recoverable on this handle: spawn
    /// a new arm.
    #[error("the arm's control loop is not running (it stopped or was never started)")]
    Disconnected,
    /// More requests are waiting than the queue holds; the request was dropped. A quick stop
    /// never gets this (it bypasses the queue).
    #[error(
        "the arm's request queue is full ({capacity} requests waiting); the control loop is not keeping up"
    )]
    QueueFull {
        /// The queue's size: [`crate::QUEUE_CAPACITY`] for a `CanopenArm`,
        /// [`crate::REQUEST_CAPACITY`] for a [`crate::Controller`] driven directly.
        capacity: usize,
    },
    /// [`ArmCommand::Teach`](crate::ArmCommand::Teach) with parameters the loop must not run
    /// with; checked at the call, so it is never queued.
    #[error("teach parameters: {field} {problem}")]
    TeachParams {
        /// The [`crate::TeachParams`] field at fault: `friction_compensation`, `damping` or
        /// `enabling_timeout`.
        field: &'static str,
        /// What is wrong, the end of a sentence after `field` (for `damping`, it names the
        /// joint `q1`..`q6` and the value).
        problem: String,
    },
    /// [`crate::wait_until`] gave up: the state never satisfied the condition in time.
    #[error("timed out after {after:?} waiting for {what}; the arm is {phase}")]
    Timeout {
        /// What was waited for, as the caller described it (`"bring-up"`, ...).
        what: String,
        /// The timeout that expired, wall-clock time.
        after: Duration,
        /// The phase of the last state seen, to tell a stuck bring-up from a stop.
        phase: Phase,
    },
    /// [`crate::wait_until`] was called with a simulated clock, which only its owner moves:
    /// the wait could never end.
    #[error("cannot wait for {what} on a simulated clock from here; step the control loop instead")]
    SimulatedClock {
        /// What was to be waited for, as the caller described it.
        what: String,
    },
    /// The request needs a healthy bus and the master's CAN controller is in `state`
    /// (error-passive or bus-off); it was not queued. Enable again once
    /// [`crate::ArmState::bus`] is error-active (or error-warning).
    #[error(
        "cannot {request} while the CAN bus is {state}: the drives are powered only on an error-active or error-warning bus"
    )]
    BusDegraded {
        /// The refused request, by name (`"enable"`, the only one refused this way).
        request: &'static str,
        /// The bus state that forbids it: error-passive or bus-off.
        state: BusState,
    },
}

/// Why a [`crate::Controller`] or a [`crate::CanopenArm`] could not be built from an arm's
/// config. Each names the joint (`q1`..`q6`) and the config field at fault.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The config does not list exactly the six joints the backend is built for
    /// ([`arm_model::MANFRED_DOF`]).
    #[error("{file}: the CANopen backend drives {expected} joints, the config lists {found}")]
    JointCount {
        /// The arm config file ([`arm_model::ArmConfig::source`]).
        file: String,
        /// [`arm_model::MANFRED_DOF`].
        expected: usize,
        /// Entries in `joints`.
        found: usize,
    },
    /// One joint's table cannot be driven: a node id outside 1..=127, a scale factor
    /// (`increments_per_rad`, `rated_torque`) that is not positive and finite, or a limit the
    /// setpoint guards cannot take ([`crate::limits::BoundError`]).
    #[error("{file}: joints[{index}] (q{q}): {field}: {problem}", index = joint, q = joint + 1)]
    Joint {
        /// The arm config file.
        file: String,
        /// 0-based index into `joints` (the message also says `q1`..`q6`).
        joint: usize,
        /// The key in that joint's table: `node_id`, `increments_per_rad`, `rated_torque`,
        /// `position_min`, `position_max`, `velocity_max` or `torque_max`.
        field: &'static str,
        /// What is wrong, with the value.
        problem: String,
    },
    /// A setting outside the joint tables that gives no usable control loop; today only a
    /// `bus.cycle_rate` whose period rounds to zero.
    #[error("{file}: {field}: {problem}")]
    Config {
        /// The arm config file.
        file: String,
        /// Dotted key, e.g. `bus.cycle_rate`.
        field: &'static str,
        /// What is wrong, with the value.
        problem: String,
    },
    /// [`crate::ControllerOptions::master_node`] is not a CANopen node id (1..=127) or is
    /// also a drive's id; the master's heartbeat would be ambiguous.
    #[error("master node id {node}: {problem}")]
    MasterNode {
        /// The master node id given in the options.
        node: u8,
        /// Which rule it breaks.
        problem: &'static str,
    },
    /// A [`crate::ControllerOptions`] field the control loop cannot run with (see each
    /// field's documentation for its range).
    #[error("controller option {option}: {problem}")]
    Option {
        /// The field at fault, e.g. `friction_smoothing`.
        option: &'static str,
        /// What is wrong, with the value.
        problem: String,
    },
    /// The OS refused to spawn [`crate::CanopenArm`]'s control thread.
    #[error("cannot start the control thread: {0}")]
    Thread(#[source] std::io::Error),
}
