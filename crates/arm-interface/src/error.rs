//! Errors a user of the `Arm` trait can see.

use std::time::Duration;

use crate::{BusState, Phase};

/// Why an [`crate::Arm`] request could not even be queued, or a wait gave up. What the control
/// loop does with a queued request (refusal, quick stop) shows in the published state instead,
/// because it is decided a cycle later on the control thread.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    /// The arm's control loop has ended (for a backend on its own thread, while the handle
    /// lives only a panic ends it), so nothing would carry the request out. Not recoverable on
    /// this handle: start a new arm.
    #[error("the arm's control loop is not running (it stopped or was never started)")]
    Disconnected,
    /// More requests are waiting than the queue holds; the request was dropped. A quick stop
    /// never gets this (it bypasses the queue).
    #[error(
        "the arm's request queue is full ({capacity} requests waiting); the control loop is not keeping up"
    )]
    QueueFull {
        /// The queue's size (for the CANopen backend, `driver::QUEUE_CAPACITY` on its handle,
        /// `driver::REQUEST_CAPACITY` on a controller driven directly).
        capacity: usize,
    },
    /// [`ArmCommand::SetOverride`](crate::ArmCommand::SetOverride) outside `0..=1`; checked
    /// at the call, so it is never queued.
    #[error("speed override {value}: must lie in 0..=1 (0 pauses, 1 is the timed speed)")]
    Override {
        /// The value asked for.
        value: f64,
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
    /// [`ArmCommand::SetPayload`](crate::ArmCommand::SetPayload) with a payload no arm can
    /// carry; checked at the call, so it is never queued.
    #[error("payload {field}: {problem}")]
    Payload {
        /// The [`arm_model::Payload`] field at fault: `mass`, `com` or `inertia`.
        field: &'static str,
        /// What is wrong, with the value.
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
    /// The arm refused a request [`crate::home_if_needed`] made.
    #[error("{what} refused: {why}")]
    Refused {
        /// The request (`"homing"`).
        what: String,
        /// The refusal as the arm states it.
        why: String,
    },
    /// The arm quick-stopped while [`crate::home_if_needed`] waited for `what`.
    #[error("{what} failed: the arm stopped: {reason}")]
    Stopped {
        /// What was waited for (`"homing"`).
        what: String,
        /// Why the arm stopped.
        reason: crate::StopReason,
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
