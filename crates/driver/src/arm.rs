//! The `Arm` trait: what a user of the arm may ask of it, and nothing more.
//!
//! Every request is non-blocking: it is queued and carried out by the arm's control loop at its
//! next cycle, and its effect shows in [`Arm::state`]. That is what lets the pendant's UI
//! thread never wait on the bus, and lets tests step the control loop on simulated time.

use std::time::Duration;

use arm_model::Joints;
use canopen::Clock;

use crate::{ArmError, ArmState, Trajectory};

/// Settings of gravity-compensated teach mode.
#[derive(Debug, Clone, PartialEq)]
pub struct TeachParams {
    /// Viscous damping added to the gravity torque, N m s/rad per joint (0 = none). A little
    /// damping makes the floating arm easier to guide and stops it coasting.
    pub damping: Joints,
    /// Fraction (0..=1) of the modelled Coulomb friction fed forward in the direction of
    /// motion; 0 = none. Above 1 the arm would accelerate by itself, so it is rejected.
    pub friction_compensation: f64,
    /// How long the enabling (deadman) signal stays fresh after the last
    /// [`ArmCommand::RefreshEnabling`]. When it goes stale the arm holds its pose.
    pub enabling_timeout: Duration,
}

impl Default for TeachParams {
    fn default() -> Self {
        TeachParams {
            damping: Joints::from_element(0.5),
            friction_compensation: 0.0,
            enabling_timeout: Duration::from_millis(300),
        }
    }
}

/// A request to the arm, carried out at the control loop's next cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum ArmCommand {
    /// NMT, PDO configuration, heartbeats and the drives' power state machine up to the point
    /// where they can be enabled. Progress and failure show in [`ArmState::phase`].
    BringUp,
    /// Power the drives (CiA 402 Operation Enabled) holding the current pose. Refused while
    /// the master's CAN controller is error-passive or bus-off ([`ArmError::BusDegraded`]).
    Enable,
    /// Remove power from the drives (the brakes, where fitted, take the arm).
    Disable,
    /// Position control at the current pose.
    Hold,
    /// Gravity-compensated torque mode, only while the enabling signal stays fresh.
    Teach(TeachParams),
    /// The enabling (deadman) key is held: keep teach mode alive for one more timeout.
    RefreshEnabling,
    /// Stream a timed joint trajectory, one setpoint per control cycle, starting at the
    /// trajectory's first point (which must be the current pose within the jump limit).
    Track(Trajectory),
    /// Stop every joint at once (CiA 402 quick stop). Always accepted.
    QuickStop,
    /// Clear a fault or a quick stop; the drives come back disabled.
    FaultReset,
}

/// The hardware abstraction: the same code drives real drives on `can0`, the simulated arm on
/// `vcan0` and the in-process bus, and the [`crate::FakeArm`] in unit tests.
pub trait Arm: Send + Sync {
    /// The latest state the control loop published.
    fn state(&self) -> ArmState;

    /// Queue a request for the control loop's next cycle. Fails only when the request cannot
    /// even be queued (the control loop is gone, the queue is full, the request is malformed,
    /// an `Enable` on a bus the last published state shows degraded). Requests take effect in
    /// the order they were made.
    fn request(&self, command: ArmCommand) -> Result<(), ArmError>;

    // Shorthands for `request`: each queues the command of the same name (see
    // [`ArmCommand`] for what it does and when it is refused); the outcome shows in
    // `state().phase` or `state().last_refusal`, never in the return value.

    /// [`ArmCommand::BringUp`].
    fn bring_up(&self) -> Result<(), ArmError> {
        self.request(ArmCommand::BringUp)
    }
    /// [`ArmCommand::Enable`].
    fn enable(&self) -> Result<(), ArmError> {
        self.request(ArmCommand::Enable)
    }
    /// [`ArmCommand::Disable`].
    fn disable(&self) -> Result<(), ArmError> {
        self.request(ArmCommand::Disable)
    }
    /// [`ArmCommand::Hold`].
    fn hold(&self) -> Result<(), ArmError> {
        self.request(ArmCommand::Hold)
    }
    /// [`ArmCommand::Teach`].
    fn teach(&self, params: TeachParams) -> Result<(), ArmError> {
        self.request(ArmCommand::Teach(params))
    }
    /// [`ArmCommand::RefreshEnabling`].
    fn refresh_enabling(&self) -> Result<(), ArmError> {
        self.request(ArmCommand::RefreshEnabling)
    }
    /// [`ArmCommand::Track`].
    fn track(&self, trajectory: Trajectory) -> Result<(), ArmError> {
        self.request(ArmCommand::Track(trajectory))
    }
    /// [`ArmCommand::QuickStop`].
    fn quick_stop(&self) -> Result<(), ArmError> {
        self.request(ArmCommand::QuickStop)
    }
    /// [`ArmCommand::FaultReset`].
    fn fault_reset(&self) -> Result<(), ArmError> {
        self.request(ArmCommand::FaultReset)
    }
}

/// Wait on the wall clock until the arm's state satisfies `done`, polling every `poll`; for
/// command-line tools and tests that run the arm on its own thread. Returns the state that
/// satisfied `done`, or [`ArmError::Timeout`] naming `what` and the last phase seen.
///
/// A simulated clock moves only when its owner steps it, so waiting on one from here could
/// never end: that is refused with [`ArmError::SimulatedClock`]; step the loop instead.
pub fn wait_until(
    arm: &dyn Arm,
    clock: &dyn Clock,
    timeout: Duration,
    poll: Duration,
    what: &str,
    mut done: impl FnMut(&ArmState) -> bool,
) -> Result<ArmState, ArmError> {
    if clock.is_simulated() {
        return Err(ArmError::SimulatedClock {
            what: what.to_owned(),
        });
    }
    let start = clock.now();
    loop {
        let state = arm.state();
        if done(&state) {
            return Ok(state);
        }
        if clock.now().saturating_sub(start) >= timeout {
            return Err(ArmError::Timeout {
                what: what.to_owned(),
                after: timeout,
                phase: state.phase,
            });
        }
        std::thread::sleep(poll);
    }
}
