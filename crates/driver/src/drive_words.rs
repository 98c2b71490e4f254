//! The CiA 402 words this driver reads and writes in every drive's process data: the modes
//! it runs, the power state a statusword reports, and the payload types of the bus
//! contract's four PDOs in drive units (re-exported). The mapping itself (objects, order,
//! lengths, COB-IDs, transmission) and the codec are defined once, in
//! [`canopen::cia402::process_data`]: the driver writes [`canopen::cia402::typical_pdos`] at
//! bring-up and the simulated drives power up with the same.

use crate::DriveState;

use canopen::cia402::{State, sw};

pub use canopen::cia402::process_data::{Rpdo1, Rpdo2, Tpdo1, Tpdo2};

/// CiA 402 modes of operation this driver uses (0x6060 values).
pub mod mode {
    use canopen::cia402::Mode;
    /// Cyclic synchronous position: hold and track.
    pub const CSP: i8 = Mode::CyclicSyncPosition.code();
    /// Cyclic synchronous torque: teach.
    pub const CST: i8 = Mode::CyclicSyncTorque.code();
    /// Homing: `Home`.
    pub const HOMING: i8 = Mode::Homing.code();
}

/// Statusword bit 13 in CSP: the drive's own following-error monitor tripped.
pub const SW_FOLLOWING_ERROR: u16 = sw::FOLLOWING_ERROR;

/// The CiA 402 power state a statusword reports; a pattern no state has reads as not ready
/// to switch on, the state that allows nothing.
pub fn drive_state(statusword: u16) -> DriveState {
    match State::from_statusword(statusword) {
        None | Some(State::NotReadyToSwitchOn) => DriveState::NotReadyToSwitchOn,
        Some(State::SwitchOnDisabled) => DriveState::SwitchOnDisabled,
        Some(State::ReadyToSwitchOn) => DriveState::ReadyToSwitchOn,
        Some(State::SwitchedOn) => DriveState::SwitchedOn,
        Some(State::OperationEnabled) => DriveState::OperationEnabled,
        Some(State::QuickStopActive) => DriveState::QuickStopActive,
        Some(State::FaultReactionActive) => DriveState::FaultReactionActive,
        Some(State::Fault) => DriveState::Fault,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuswords_decode_as_the_epos_trace_shows() {
        for (sw, s) in [
            (0x0740, DriveState::SwitchOnDisabled),
            (0x0721, DriveState::ReadyToSwitchOn),
            (0x0723, DriveState::SwitchedOn),
            (0x0737, DriveState::OperationEnabled),
            (0x2737, DriveState::OperationEnabled),
            (0x0717, DriveState::QuickStopActive),
            (0x071F, DriveState::FaultReactionActive),
            (0x0718, DriveState::Fault),
            (0x0700, DriveState::NotReadyToSwitchOn),
            (0x0001, DriveState::NotReadyToSwitchOn),
        ] {
            assert_eq!(drive_state(sw), s, "{sw:#06x}");
        }
    }
}
