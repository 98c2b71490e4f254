//! Publication: the [`ArmState`](crate::ArmState) a cycle ends with (the phase, measured
//! joints, drive states, bus state and the tool pose) and the bus state in the interface's
//! terms.

use std::time::Duration;

use super::modes::Mode;
use super::{Controller, Life};
use crate::{BusState, DriveState, Phase};

impl Controller {
    /// Fills the state published at the end of the cycle from what the drives reported and
    /// where the life cycle stands.
    pub(super) fn publish(&mut self, now: Duration) {
        let m = &self.measured;
        let s = &mut self.state;
        s.time = now;
        s.bus_errors = self.bus_errors;
        s.phase = match &self.life {
            Life::Offline => Phase::Offline,
            Life::BringingUp(b) => b.phase(),
            Life::Failed(reason) => Phase::QuickStopped { reason: *reason },
            Life::Running(mode) => match mode {
                Mode::Disabled => Phase::Disabled,
                Mode::Enabling { .. } => Phase::BringingUp {
                    step: "enabling",
                    joint: m.first_not(DriveState::OperationEnabled),
                },
                Mode::Holding { .. } => Phase::Holding,
                Mode::Teaching { hold, .. } => Phase::Teaching {
                    floating: hold.is_none(),
                },
                Mode::Tracking { .. } | Mode::Yielding { .. } => Phase::Tracking,
                Mode::QuickStopped { reason } => Phase::QuickStopped { reason: *reason },
                Mode::Homing { run } => Phase::BringingUp {
                    step: "homing",
                    joint: run.first_busy(),
                },
                Mode::Resetting { .. } => Phase::BringingUp {
                    step: "fault reset",
                    joint: m.first_not(DriveState::SwitchOnDisabled),
                },
            },
        };
        s.position = m.position;
        s.velocity = m.velocity;
        s.torque = m.torque;
        s.drives = m.drives;
        s.bus = self.bus_state;
        s.tool = self.model.dynamics().tool_pose(&m.position);
    }
}

/// The transport's CAN controller state as the arm publishes it.
pub(super) fn published(state: canopen::BusState) -> BusState {
    match state {
        canopen::BusState::ErrorActive => BusState::ErrorActive,
        canopen::BusState::ErrorWarning => BusState::ErrorWarning,
        canopen::BusState::ErrorPassive => BusState::ErrorPassive,
        canopen::BusState::BusOff => BusState::BusOff,
    }
}
