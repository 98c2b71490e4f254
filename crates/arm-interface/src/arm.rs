//! The `Arm` trait: what a user of the arm may ask of it, and nothing more.
//!
//! Every request is non-blocking: it is queued and carried out by the arm's control loop at its
//! next cycle, and its effect shows in [`Arm::state`]. That is what lets the pendant's UI
//! thread never wait on the bus, and lets tests step the control loop on simulated time.

use std::time::Duration;

use arm_model::{Joints, Payload};
use clock::Clock;

use crate::{ArmError, ArmState, Phase, Trajectory};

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

/// A request's identity: ids increase in the order the requests were made on one arm, from 1.
/// The published state names the request in effect, each refusal and each trajectory's
/// progress by it, so a caller knows the outcome of its own request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct RequestId(pub u64);

impl RequestId {
    /// The id after this one.
    pub fn next(self) -> RequestId {
        RequestId(self.0.saturating_add(1))
    }
}

impl std::fmt::Display for RequestId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "#{}", self.0)
    }
}

/// A request to the arm, carried out at the control loop's next cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum ArmCommand {
    /// NMT, PDO configuration, heartbeats and the drives' power state machine up to the point
    /// where they can be enabled. Progress and failure show in [`ArmState::phase`].
    BringUp,
    /// Power the drives (CiA 402 Operation Enabled) holding the current pose. Refused while
    /// the master's CAN controller is error-passive or bus-off ([`ArmError::BusDegraded`]),
    /// and while a joint is not referenced ([`ArmState::referenced`]: home it first).
    Enable,
    /// Reference every joint with an incremental encoder (CiA 402 homing, mode 6, on each
    /// drive's configured method); the drives come back disabled and
    /// [`ArmState::referenced`] says which joints have a reference. Allowed when disabled.
    Home,
    /// Remove power from the drives (the brakes, where fitted, take the arm).
    Disable,
    /// Position control at the current pose.
    Hold,
    /// Gravity-compensated torque mode, only while the enabling signal stays fresh.
    Teach(TeachParams),
    /// The enabling (deadman) key is held: keep teach mode alive for one more timeout.
    RefreshEnabling,
    /// The enabling key was let go: teach mode holds at the next cycle instead of when the
    /// timeout runs out (a pendant that sees key releases says so at once). Moot outside
    /// teach mode, like a refresh.
    ReleaseEnabling,
    /// Stream a timed joint trajectory, one setpoint per control cycle, starting at the
    /// trajectory's first point (which must be the current pose within the jump limit).
    Track(Trajectory),
    /// The speed override of the trajectory being tracked, in `0..=1`: its playback time is
    /// scaled, so the arm moves along the same path at this fraction of the timed speed;
    /// `0` pauses on the path (the arm holds there, still tracking) and a later value
    /// resumes. The loop ramps the rate so the joints' acceleration limits hold. Every track
    /// starts at 1; moot when not tracking; a value outside `0..=1` is an error at the call.
    SetOverride(f64),
    /// Stop every joint at once (CiA 402 quick stop). Always accepted.
    QuickStop,
    /// Clear a fault or a quick stop; the drives come back disabled.
    FaultReset,
    /// The load the tool carries from now on (mass in kg, centre of mass in the tool frame
    /// in m), in place of the arm description's `[payload]`: the gravity torque g(q) fed in
    /// every mode counts it, and [`ArmState::payload`] says the one in effect. A payload
    /// that is not finite, negative or farther than [`arm_model::PAYLOAD_COM_MAX`] is refused
    /// at the call ([`ArmError::Payload`]); the loop refuses it while a trajectory runs and
    /// while the arm floats in teach mode, where it would change the torque under the
    /// operator's hand at once (let go of the enabling key: the arm holds, and takes it).
    SetPayload(Payload),
}

/// The hardware abstraction: the same code drives real drives on `can0`, the simulated arm on
/// `vcan0` and the in-process bus, and the [`crate::FakeArm`] in unit tests.
pub trait Arm: Send + Sync {
    /// The latest state the control loop published.
    fn state(&self) -> ArmState;

    /// Queue a request for the control loop's next cycle and return its id. Fails only when
    /// the request cannot even be queued (the control loop is gone, the queue is full,
    /// [`crate::admission::check`] fails on it). Requests take effect in the order they were
    /// made; whether the loop admits one is [`crate::admission::admit`]'s to say.
    fn request(&self, command: ArmCommand) -> Result<RequestId, ArmError>;

    // Shorthands for `request`: each queues the command of the same name (see
    // [`ArmCommand`] for what it does and when it is refused); the outcome shows in
    // `state()`, by the returned id: `request` once admitted, `last_refusal` if refused,
    // `track` for a trajectory's progress.

    /// [`ArmCommand::BringUp`].
    fn bring_up(&self) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::BringUp)
    }
    /// [`ArmCommand::Enable`].
    fn enable(&self) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::Enable)
    }
    /// [`ArmCommand::Home`].
    fn home(&self) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::Home)
    }
    /// [`ArmCommand::Disable`].
    fn disable(&self) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::Disable)
    }
    /// [`ArmCommand::Hold`].
    fn hold(&self) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::Hold)
    }
    /// [`ArmCommand::Teach`].
    fn teach(&self, params: TeachParams) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::Teach(params))
    }
    /// [`ArmCommand::RefreshEnabling`].
    fn refresh_enabling(&self) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::RefreshEnabling)
    }
    /// [`ArmCommand::ReleaseEnabling`].
    fn release_enabling(&self) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::ReleaseEnabling)
    }
    /// [`ArmCommand::Track`].
    fn track(&self, trajectory: Trajectory) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::Track(trajectory))
    }
    /// [`ArmCommand::SetOverride`].
    fn set_override(&self, rate: f64) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::SetOverride(rate))
    }
    /// [`ArmCommand::QuickStop`].
    fn quick_stop(&self) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::QuickStop)
    }
    /// [`ArmCommand::FaultReset`].
    fn fault_reset(&self) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::FaultReset)
    }
    /// [`ArmCommand::SetPayload`].
    fn set_payload(&self, payload: Payload) -> Result<RequestId, ArmError> {
        self.request(ArmCommand::SetPayload(payload))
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

/// Homes a brought-up, disabled arm whose joints are not all referenced
/// ([`ArmCommand::Home`]) and waits on the wall clock until every joint is referenced and the
/// arm is disabled again, so that `Enable` is admitted next; returns at once when every joint
/// is referenced already (absolute encoders, or homed since bring-up). The one way a command
/// or a test readies an arm with incremental encoders. A quick stop on the way is
/// [`ArmError::Stopped`] (e.g. a homing timeout naming the joint), no end within `timeout`
/// [`ArmError::Timeout`].
pub fn home_if_needed(
    arm: &dyn Arm,
    clock: &dyn Clock,
    timeout: Duration,
    poll: Duration,
) -> Result<ArmState, ArmError> {
    let state = arm.state();
    if state.referenced.iter().all(|&r| r) {
        return Ok(state);
    }
    let id = arm.home()?;
    let state = wait_until(arm, clock, timeout, poll, "homing", |s| {
        let homed =
            s.request == Some(id) && s.phase == Phase::Disabled && s.referenced.iter().all(|&r| r);
        homed
            || matches!(s.phase, Phase::QuickStopped { .. })
            || s.last_refusal.is_some_and(|r| r.request == id)
    })?;
    if let Phase::QuickStopped { reason } = state.phase {
        return Err(ArmError::Stopped {
            what: "homing".to_owned(),
            reason,
        });
    }
    if let Some(refusal) = state.last_refusal.filter(|r| r.request == id) {
        return Err(ArmError::Refused {
            what: "homing".to_owned(),
            why: refusal.to_string(),
        });
    }
    Ok(state)
}
