//! The health of the arm's field bus as its users see it.

use std::fmt;

/// Fault confinement state of the master's CAN controller (ISO 11898-1), as published in
/// [`crate::ArmState::bus`]. What each state allows is [`crate::admission`]'s to say.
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
