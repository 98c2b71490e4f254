//! The health of the arm's field bus as its users see it, and the policy every backend keeps
//! for it (stated here once; the rest of the workspace links here).

use std::fmt;

/// Fault confinement state of the master's CAN controller (ISO 11898-1), as published in
/// [`crate::ArmState::bus`]. The policy:
///
/// - **Error-warning** (an error counter above 96): published only; the pendant warns.
///   Nothing is lost yet, and stopping on a warning would stop arms on every noisy but working
///   bus.
/// - **Error-passive** (a counter above 127): an arm that is powered (holding, teaching,
///   tracking) or being enabled is quick-stopped in the cycle it is seen
///   ([`crate::StopReason::BusErrorPassive`]). A passive node cannot destroy the frames it sees
///   as corrupt and waits before each of its own, so setpoints may be lost or late and the next
///   step is bus-off: the master stops commanding while it still can. `Enable` is refused
///   ([`crate::admission`]: [`crate::ArmError::BusDegraded`] at the call, or a refusal with
///   `bus` set in the cycle). A disabled, resetting or stopped arm is only published: a fault
///   reset powers nothing, so it is allowed.
/// - **Bus-off**: any running arm is quick-stopped ([`crate::StopReason::BusOff`]); `Enable`
///   is refused as on a passive bus.
/// - **Back to error-active**: nothing is undone by itself. A stop stays latched like every
///   other until `FaultReset`, then `Enable` works again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum BusState {
    /// Normal operation.
    ErrorActive,
    /// An error counter passed 96: still active, but a warning sign.
    ErrorWarning,
    /// An error counter passed 127: the controller may no longer send active error flags.
    ErrorPassive,
    /// The transmit error counter passed 255: the controller is off the bus.
    BusOff,
}

impl fmt::Display for BusState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BusState::ErrorActive => "error-active",
            BusState::ErrorWarning => "error-warning",
            BusState::ErrorPassive => "error-passive",
            BusState::BusOff => "bus-off",
        })
    }
}
