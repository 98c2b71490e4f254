//! Receipt: draining the bus at the start of a cycle and taking in each frame by its function
//! code (TPDO1 and TPDO2, heartbeat and boot-up, EMCY, SDO responses) from a configured drive
//! into [`Measurements`], bring-up's progress or an alarm for this cycle's logic.

use std::time::Duration;

use arm_model::{Joints, MANFRED_DOF};
use canopen::emcy::Emergency;
use canopen::id::FunctionCode;
use canopen::nmt::NmtState;
use canopen::{BusError, CanBus, CanFrame};

use super::{Controller, Life};
use crate::drive_words::{self, Tpdo1, Tpdo2};
use crate::{DriveState, StopReason};

/// Most frames drained per cycle: a babbling node cannot keep the loop from its work.
const MAX_FRAMES_PER_CYCLE: usize = 512;

/// What the drives last reported, in SI units.
#[derive(Debug, Clone, Copy)]
pub(super) struct Measurements {
    pub(super) position: Joints,
    pub(super) velocity: Joints,
    pub(super) torque: Joints,
    pub(super) statusword: [u16; MANFRED_DOF],
    pub(super) error_code: [u16; MANFRED_DOF],
    pub(super) drives: [DriveState; MANFRED_DOF],
    /// TPDO1 received this cycle.
    pub(super) fresh: [bool; MANFRED_DOF],
    /// TPDO2 received this cycle: the velocity that damping, friction compensation and the
    /// speed watchdog use comes only from it, so it must be fresh as well.
    pub(super) fresh2: [bool; MANFRED_DOF],
}

impl Measurements {
    /// Before any drive has reported.
    pub(super) fn none() -> Measurements {
        Measurements {
            position: Joints::zeros(),
            velocity: Joints::zeros(),
            torque: Joints::zeros(),
            statusword: [0; MANFRED_DOF],
            error_code: [0; MANFRED_DOF],
            drives: [DriveState::Offline; MANFRED_DOF],
            fresh: [false; MANFRED_DOF],
            fresh2: [false; MANFRED_DOF],
        }
    }

    /// The first joint whose drive is not in `state`: the one a wait on every drive names.
    pub(super) fn first_not(&self, state: DriveState) -> Option<usize> {
        self.drives.iter().position(|&d| d != state)
    }
}

impl Controller {
    pub(super) fn drain(&mut self, bus: &mut dyn CanBus, now: Duration) {
        for _ in 0..MAX_FRAMES_PER_CYCLE {
            match bus.recv(Duration::ZERO) {
                Ok(Some(frame)) => self.receive(&frame, now),
                Ok(None) => break,
                Err(BusError::BusOff { .. }) => {
                    self.raise(StopReason::BusOff);
                    break;
                }
                Err(_) => {
                    self.bus_errors += 1;
                    break;
                }
            }
        }
    }

    fn receive(&mut self, frame: &CanFrame, now: Duration) {
        let id = frame.id();
        let Some(joint) = id
            .node_id()
            .and_then(|node| self.joint_of_node[usize::from(node.get())])
        else {
            return;
        };
        let joint = usize::from(joint);
        match id.function_code() {
            Some(FunctionCode::Tpdo(1)) => self.tpdo1(joint, frame),
            Some(FunctionCode::Tpdo(2)) => self.tpdo2(joint, frame),
            Some(FunctionCode::Heartbeat) => self.heartbeat(joint, frame, now),
            // With a node id, 0x080 is that node's EMCY (SYNC has none).
            Some(FunctionCode::SyncEmcy) => self.emergency(joint, frame),
            Some(FunctionCode::SdoTx) => self.sdo_response(joint, frame, now),
            _ => {}
        }
    }

    fn tpdo1(&mut self, joint: usize, frame: &CanFrame) {
        let Some(t) = Tpdo1::decode(frame.data()) else {
            self.reject(joint, frame, "TPDO1", Tpdo1::LEN);
            return;
        };
        let m = &mut self.measured;
        m.position[joint] = self.scales[joint].position_from_drive(t.position);
        m.statusword[joint] = t.statusword;
        m.drives[joint] = drive_words::drive_state(t.statusword);
        m.fresh[joint] = true;
        if let Life::BringingUp(b) = &mut self.life {
            b.process_data(joint, 1);
        }
    }

    fn tpdo2(&mut self, joint: usize, frame: &CanFrame) {
        let Some(t) = Tpdo2::decode(frame.data()) else {
            self.reject(joint, frame, "TPDO2", Tpdo2::LEN);
            return;
        };
        let m = &mut self.measured;
        m.velocity[joint] = self.scales[joint].velocity_from_drive(t.velocity);
        m.torque[joint] = self.scales[joint].torque_from_drive(t.torque);
        m.error_code[joint] = t.error_code;
        m.fresh2[joint] = true;
        if let Life::BringingUp(b) = &mut self.life {
            b.process_data(joint, 2);
        }
    }

    fn heartbeat(&mut self, joint: usize, frame: &CanFrame, now: Duration) {
        // CiA 301: one byte, the NMT state. Anything else is not a sign of life.
        let &[byte] = frame.data() else {
            self.reject(joint, frame, "heartbeat", 1);
            return;
        };
        let Some(state) = NmtState::from_code(byte) else {
            // A state CiA 301 does not define: counted, and not taken as a beat, so a drive
            // that only sends such bytes is reported by the heartbeat watch.
            self.rejected_frames += 1;
            return;
        };
        match (&mut self.life, state) {
            (Life::BringingUp(b), NmtState::BootUp) => b.boot_up(joint),
            (Life::Running(_), NmtState::BootUp) => {
                self.raise(StopReason::DriveRestarted { joint })
            }
            // Its PDOs have stopped (its own consumer of the master's heartbeat, or another
            // master): stop now rather than after the stale-data limit.
            (Life::Running(_), NmtState::Stopped | NmtState::PreOperational) => {
                self.raise(StopReason::LeftOperational {
                    joint,
                    state: state.name(),
                })
            }
            _ => {}
        }
        self.heartbeat.beat(joint, now);
    }

    fn emergency(&mut self, joint: usize, frame: &CanFrame) {
        match Emergency::decode(frame) {
            Ok((_, emcy))
                if !emcy.is_reset()
                    && matches!(self.life, Life::BringingUp(_) | Life::Running(_)) =>
            {
                self.raise(StopReason::Emergency {
                    joint,
                    code: emcy.error_code,
                    meaning: canopen::emcy::meaning(emcy.error_code),
                });
            }
            Ok(_) => {}
            Err(_) => self.reject(joint, frame, "EMCY", 8),
        }
    }

    fn sdo_response(&mut self, joint: usize, frame: &CanFrame, now: Duration) {
        if let Life::BringingUp(b) = &mut self.life
            && let Err(reason) = b.sdo_response(joint, frame, &self.config_steps, now, &mut self.tx)
        {
            self.life = Life::Failed(reason);
        }
    }

    /// A frame from drive `joint` on one of its COB-IDs that does not have the layout the
    /// master needs (`expected` bytes). It is counted; while running it also stops the arm:
    /// CAN frames are CRC-checked, so a wrong length is a drive configured against another
    /// mapping, not noise, and that drive's data cannot be trusted. During bring-up it is only
    /// counted: a drive may still send with its own default mapping until the NMT reset
    /// reaches it, and bring-up's own time-outs catch a drive whose data never comes right.
    fn reject(&mut self, joint: usize, frame: &CanFrame, what: &'static str, expected: usize) {
        self.rejected_frames += 1;
        if matches!(self.life, Life::Running(_)) {
            self.raise(StopReason::BadFrame {
                joint,
                what,
                cob_id: frame.id().raw(),
                len: u8::try_from(frame.data().len()).unwrap_or(u8::MAX),
                expected: u8::try_from(expected).unwrap_or(u8::MAX),
            });
        }
    }
}
