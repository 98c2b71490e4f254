//! Transmission: the frames a cycle queues (SYNC, every drive's RPDO1 and RPDO2 in drive
//! units, the master's heartbeat) and their flush to the bus at the end of the cycle.

use std::time::Duration;

use arm_model::MANFRED_DOF;
use canopen::cia402::cw;
use canopen::id::CobId;
use canopen::nmt::NmtState;
use canopen::sync::Sync;
use canopen::{BusError, CanBus};

use super::Controller;
use crate::drive_words::{Rpdo1, Rpdo2, mode};
use crate::limits::{Demand, DemandMode};

/// Frames one cycle may queue without the transmit buffer growing: a running cycle sends 14
/// (SYNC, 12 RPDOs, a heartbeat); bring-up adds one SDO frame and one NMT command per drive.
pub(super) const TX_CAPACITY: usize = 64;

impl Controller {
    fn push_sync(&mut self) {
        self.tx.push(Sync { counter: None }.to_frame(CobId::SYNC));
    }

    /// SYNC and RPDOs that keep every drive powerless, while bring-up waits for data.
    pub(super) fn send_disabled_cycle(&mut self) {
        self.push_sync();
        for j in 0..MANFRED_DOF {
            let rpdo1 = Rpdo1 {
                controlword: cw::DISABLE_VOLTAGE,
                mode: mode::CSP,
                target_position: self.scales[j].position_to_drive(self.measured.position[j]),
            };
            self.tx.push(rpdo1.to_frame(self.nodes[j]));
            self.tx.push(Rpdo2::default().to_frame(self.nodes[j]));
            self.controlword[j] = cw::DISABLE_VOLTAGE;
        }
    }

    /// Encodes and queues SYNC and every drive's RPDOs.
    pub(super) fn send_cycle(&mut self, demand: Option<Demand>) {
        self.push_sync();
        let m = &self.measured;
        let fallback_torque = self.model.dynamics().gravity_torques(&m.position);
        for j in 0..MANFRED_DOF {
            let s = &self.scales[j];
            let word = self.controlword_next[j];
            let (rpdo1, rpdo2) = match &demand {
                Some(d) => {
                    let (op_mode, target_torque, torque_offset) = match d.mode {
                        DemandMode::Position => (mode::CSP, 0, s.torque_to_drive(d.torque[j])),
                        DemandMode::Torque => (mode::CST, s.torque_to_drive(d.torque[j]), 0),
                    };
                    (
                        Rpdo1 {
                            controlword: word,
                            mode: op_mode,
                            target_position: s.position_to_drive(d.position[j]),
                        },
                        Rpdo2 {
                            target_torque,
                            torque_offset,
                            target_velocity: s.velocity_to_drive(d.velocity[j]),
                        },
                    )
                }
                // No motion demand (disabled, stopping, resetting): position mode at the
                // measured pose with gravity feed-forward, so that a drive holding still
                // (quick stop, option 6) holds without a jump.
                // Homing: mode 6, and no g(q) of a pose that means nothing yet.
                None if self.homing_mode[j] => (
                    Rpdo1 {
                        controlword: word,
                        mode: mode::HOMING,
                        target_position: s.position_to_drive(m.position[j]),
                    },
                    Rpdo2::default(),
                ),
                None => (
                    Rpdo1 {
                        controlword: word,
                        mode: mode::CSP,
                        target_position: s.position_to_drive(m.position[j]),
                    },
                    Rpdo2 {
                        target_torque: 0,
                        torque_offset: s.torque_to_drive(fallback_torque[j]),
                        target_velocity: 0,
                    },
                ),
            };
            self.tx.push(rpdo1.to_frame(self.nodes[j]));
            self.tx.push(rpdo2.to_frame(self.nodes[j]));
            self.controlword[j] = word;
        }
        let position = demand
            .filter(|d| d.mode == DemandMode::Position)
            .map(|d| d.position);
        self.following.sent(position);
        self.last_position_demand = position;
        self.state.setpoint = match demand {
            Some(d) if d.mode == DemandMode::Torque => d.torque,
            Some(d) => d.position,
            None => self.state.setpoint,
        };
    }

    /// Queues the master's heartbeat when its producer time has come (from the first
    /// `BringUp` on).
    pub(super) fn send_heartbeat(&mut self, now: Duration) {
        if let Some(producer) = &mut self.master_heartbeat
            && let Some(frame) = producer.poll(now, NmtState::Operational)
        {
            self.tx.push(frame);
        }
    }

    /// Sends what this cycle queued, in order; stops at bus-off.
    pub(super) fn flush(&mut self, bus: &mut dyn CanBus) {
        for frame in &self.tx {
            match bus.send(frame) {
                Ok(()) => {}
                Err(BusError::BusOff { .. }) => {
                    // Nothing more goes out now; the next cycle stops the arm.
                    self.bus_off_pending = true;
                    break;
                }
                Err(_) => self.bus_errors += 1,
            }
        }
        self.tx.clear();
    }
}
