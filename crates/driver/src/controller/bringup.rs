//! Bring-up, stepped by the control cycle: NMT reset communication, the boot-up of every
//! drive, each drive's SDO configuration (all drives in parallel, one transfer at a time per
//! drive, over the canopen crate's sans-IO SDO client), NMT start and the first process data.
//! The CiA 402 enable sequence is not part of it: that is `Enable`, in the controller.
//!
//! Bring-up allocates (configuration lists, SDO buffers); the running phase does not.

use std::time::Duration;

use arm_model::{ArmConfig, JointConfig, JointScale, MANFRED_DOF};
use canopen::CanFrame;
use canopen::id::{NodeId, ObjectAddr};
use canopen::nmt::{NmtCommand, NmtFrame, NmtTarget};
use canopen::pdo::config::{SdoWrite, remap_writes};
use canopen::sdo::{AbortCode, SdoClient, SdoError, SdoStep};

use super::ControllerOptions;
use crate::drive_words::mode;
use crate::{DriveState, JointIndex, Phase, SdoFailure, StopReason};

/// 0x1000 device type: the low 16 bits name the device profile; 402 = drives.
const DEVICE_TYPE: ObjectAddr = ObjectAddr::new(0x1000, 0);
const PROFILE_402: u32 = 402;

/// One step of a drive's configuration.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum ConfigStep {
    /// Upload 0x1000 and check the device profile is CiA 402.
    CheckDeviceType,
    /// Download; an `optional` write that the drive refuses because it lacks the object is
    /// skipped (real drives differ in what they implement beyond the mandatory objects).
    Write { write: SdoWrite, optional: bool },
}

fn write(addr: ObjectAddr, data: Vec<u8>) -> ConfigStep {
    ConfigStep::Write {
        write: SdoWrite { addr, data },
        optional: false,
    }
}

fn millis_u16(d: Duration) -> u16 {
    // `ArmConfig::load` checked every heartbeat time is whole milliseconds in 1..=65535.
    u16::try_from(d.as_millis()).unwrap_or(u16::MAX)
}

/// The SDO configuration of one drive, in the order it is written.
pub(crate) fn config_steps(
    config: &ArmConfig,
    joint: &JointConfig,
    node: NodeId,
    scale: &JointScale,
    master: NodeId,
    options: &ControllerOptions,
) -> Vec<ConfigStep> {
    let mut steps = vec![ConfigStep::CheckDeviceType];
    // PDO mapping first, in pre-operational, by the CiA 301 procedure.
    for setup in canopen::cia402::typical_pdos() {
        // PDOs 1 and 2 of a valid node always have a predefined COB-ID.
        if let Ok(writes) = remap_writes(node, &setup) {
            steps.extend(writes.into_iter().map(|w| ConfigStep::Write {
                write: w,
                optional: false,
            }));
        }
    }
    let hb = &config.heartbeat;
    // 0x1016:01 consumer heartbeat: the master's node id and the time the drive waits for it.
    let consumer = (u32::from(master.get()) << 16) | u32::from(millis_u16(hb.master_timeout));
    steps.push(write(
        ObjectAddr::new(0x1016, 1),
        consumer.to_le_bytes().to_vec(),
    ));
    steps.push(write(
        ObjectAddr::new(0x1017, 0),
        millis_u16(hb.drive_producer).to_le_bytes().to_vec(),
    ));
    // 0x1029:01 on a communication error (the master's heartbeat lost): 0 = pre-operational,
    // so the drive stops acting on PDOs that no longer come from a live master.
    steps.push(write(ObjectAddr::new(0x1029, 1), vec![0]));
    // 0x605A quick stop option 6: ramp down and stay in Quick Stop Active, holding.
    steps.push(write(
        ObjectAddr::new(0x605A, 0),
        6i16.to_le_bytes().to_vec(),
    ));
    // 0x6085 the quick-stop ramp, so the stopping distance is the arm description's
    // (v² / 2a), not whatever the drive came with.
    steps.push(write(
        ObjectAddr::new(0x6085, 0),
        scale
            .acceleration_to_drive(joint.quick_stop_deceleration())
            .to_le_bytes()
            .to_vec(),
    ));
    steps.push(write(
        ObjectAddr::new(0x607D, 1),
        scale
            .position_to_drive(joint.position_min)
            .to_le_bytes()
            .to_vec(),
    ));
    steps.push(write(
        ObjectAddr::new(0x607D, 2),
        scale
            .position_to_drive(joint.position_max)
            .to_le_bytes()
            .to_vec(),
    ));
    // 0x607F max profile velocity: the drive's own limit on any speed it is asked for.
    let speed = scale.speed_limit_to_drive(joint.velocity_max).to_le_bytes();
    steps.push(write(ObjectAddr::new(0x607F, 0), speed.to_vec()));
    // 0x6080 max motor speed, in the same units here; optional because drives differ in
    // whether they have it (and some count it in motor rpm, where this value only loosens it).
    steps.push(ConfigStep::Write {
        write: SdoWrite {
            addr: ObjectAddr::new(0x6080, 0),
            data: speed.to_vec(),
        },
        optional: true,
    });
    steps.push(write(
        ObjectAddr::new(0x6072, 0),
        scale
            .torque_limit_to_drive(joint.torque_max)
            .to_le_bytes()
            .to_vec(),
    ));
    steps.push(write(
        ObjectAddr::new(0x6065, 0),
        scale
            .distance_to_drive(joint.following_error_window)
            .to_le_bytes()
            .to_vec(),
    ));
    steps.push(write(
        ObjectAddr::new(0x6066, 0),
        millis_u16(options.following_error_timeout)
            .max(1)
            .to_le_bytes()
            .to_vec(),
    ));
    // Homing (mode 6, run by `Home`): the description's method, speeds, acceleration and
    // home offset, for a joint that has them (an incremental encoder must).
    if let Some(h) = &joint.homing {
        use canopen::cia402::obj;
        steps.push(write(obj::HOMING_METHOD, vec![h.method as u8]));
        for (addr, speed) in [
            (obj::HOMING_SPEED_SWITCH, h.search_speed),
            (obj::HOMING_SPEED_ZERO, h.zero_speed),
        ] {
            let v = scale.speed_limit_to_drive(speed).to_le_bytes();
            steps.push(write(addr, v.to_vec()));
        }
        steps.push(write(
            obj::HOMING_ACCELERATION,
            scale
                .acceleration_to_drive(h.acceleration)
                .to_le_bytes()
                .to_vec(),
        ));
        steps.push(write(
            obj::HOME_OFFSET,
            scale.position_to_drive(h.offset).to_le_bytes().to_vec(),
        ));
    }
    steps.push(write(ObjectAddr::new(0x6060, 0), vec![mode::CSP as u8]));
    // 0x60C2 interpolation period, which real CSP drives use to interpolate between SYNCs;
    // optional because not every drive (nor the simulator) has it.
    if let Some((value, index)) = interpolation_period(config.cycle_period()) {
        for (sub, byte) in [(1, value), (2, index as u8)] {
            steps.push(ConfigStep::Write {
                write: SdoWrite {
                    addr: ObjectAddr::new(0x60C2, sub),
                    data: vec![byte],
                },
                optional: true,
            });
        }
    }
    steps
}

/// The cycle as 0x60C2 (value x 10^index s): whole milliseconds, else 100 µs units.
fn interpolation_period(period: Duration) -> Option<(u8, i8)> {
    let us = period.as_micros();
    if us.is_multiple_of(1000) {
        u8::try_from(us / 1000).ok().map(|v| (v, -3))
    } else if us.is_multiple_of(100) {
        u8::try_from(us / 100).ok().map(|v| (v, -4))
    } else {
        None
    }
}

/// What happened on one drive's configuration.
enum Progress {
    Busy,
    Done,
}

/// One drive's configuration: its SDO client and how far it got.
#[derive(Debug)]
struct Configurator {
    client: SdoClient,
    next: usize,
    done: bool,
}

impl Configurator {
    /// Sends the transfer of step `self.next`, or finishes.
    fn start_next(
        &mut self,
        joint: JointIndex,
        steps: &[ConfigStep],
        now: Duration,
        tx: &mut Vec<CanFrame>,
    ) -> Result<Progress, StopReason> {
        let Some(step) = steps.get(self.next) else {
            self.done = true;
            return Ok(Progress::Done);
        };
        let started = match step {
            ConfigStep::CheckDeviceType => self.client.start_upload(DEVICE_TYPE, now),
            ConfigStep::Write { write, .. } => {
                self.client.start_download(write.addr, &write.data, now)
            }
        };
        match started {
            Ok(frame) => {
                tx.push(frame);
                Ok(Progress::Busy)
            }
            Err(e) => Err(sdo_failure(
                joint,
                self.client.server(),
                step_addr(step),
                &e,
            )),
        }
    }

    fn handle(
        &mut self,
        joint: JointIndex,
        steps: &[ConfigStep],
        step: SdoStep,
        now: Duration,
        tx: &mut Vec<CanFrame>,
    ) -> Result<Progress, StopReason> {
        let Some(current) = steps.get(self.next) else {
            return Ok(Progress::Done);
        };
        match step {
            SdoStep::Pending => Ok(Progress::Busy),
            SdoStep::Send(frame) => {
                tx.push(frame);
                Ok(Progress::Busy)
            }
            SdoStep::Uploaded(bytes) => {
                if let ConfigStep::CheckDeviceType = current {
                    let device_type = bytes
                        .get(..4)
                        .and_then(|b| b.try_into().ok())
                        .map_or(0, u32::from_le_bytes);
                    if device_type & 0xFFFF != PROFILE_402 {
                        return Err(StopReason::NotADrive {
                            joint,
                            node: self.client.server().get(),
                            device_type,
                        });
                    }
                }
                self.next += 1;
                self.start_next(joint, steps, now, tx)
            }
            SdoStep::Downloaded => {
                self.next += 1;
                self.start_next(joint, steps, now, tx)
            }
            SdoStep::Failed { error, abort } => {
                if let Some(abort) = abort {
                    tx.push(abort);
                }
                let missing = matches!(
                    error.abort_code(),
                    Some(AbortCode::NoObject | AbortCode::NoSubIndex)
                );
                if matches!(current, ConfigStep::Write { optional: true, .. }) && missing {
                    self.next += 1;
                    return self.start_next(joint, steps, now, tx);
                }
                Err(sdo_failure(
                    joint,
                    self.client.server(),
                    step_addr(current),
                    &error,
                ))
            }
        }
    }
}

fn step_addr(step: &ConfigStep) -> ObjectAddr {
    match step {
        ConfigStep::CheckDeviceType => DEVICE_TYPE,
        ConfigStep::Write { write, .. } => write.addr,
    }
}

fn sdo_failure(joint: JointIndex, node: NodeId, addr: ObjectAddr, error: &SdoError) -> StopReason {
    let failure = match error {
        SdoError::Timeout { .. } => SdoFailure::NoAnswer,
        SdoError::ServerAbort { code, .. } => SdoFailure::Abort {
            code: code.code(),
            meaning: code.message(),
        },
        other => {
            let code = other.abort_code().unwrap_or(AbortCode::General);
            SdoFailure::Garbled {
                code: code.code(),
                meaning: code.message(),
            }
        }
    };
    StopReason::Configuration {
        joint,
        node: node.get(),
        index: addr.index.0,
        sub: addr.sub.0,
        failure,
    }
}

#[derive(Debug)]
enum Stage {
    /// NMT reset communication sent; waiting for every boot-up.
    Boot { seen: [bool; MANFRED_DOF] },
    /// SDO configuration running on every drive.
    Configure {
        drives: Box<[Configurator; MANFRED_DOF]>,
    },
    /// NMT start sent, SYNC running; waiting for every drive's first TPDO1 and TPDO2.
    FirstData {
        tpdo1: [bool; MANFRED_DOF],
        tpdo2: [bool; MANFRED_DOF],
    },
}

/// The bring-up in progress.
#[derive(Debug)]
pub(crate) struct BringUp {
    stage: Stage,
    since: Duration,
}

/// Bring-up finished: the drives are operational and their process data flows.
pub(crate) struct Ready;

impl BringUp {
    /// Starts: NMT reset communication to every drive.
    pub(crate) fn start(
        nodes: &[NodeId; MANFRED_DOF],
        now: Duration,
        tx: &mut Vec<CanFrame>,
    ) -> BringUp {
        for &node in nodes {
            tx.push(nmt(NmtCommand::ResetCommunication, node));
        }
        BringUp {
            stage: Stage::Boot {
                seen: [false; MANFRED_DOF],
            },
            since: now,
        }
    }

    /// The phase to show.
    pub(crate) fn phase(&self) -> Phase {
        let (step, joint) = match &self.stage {
            Stage::Boot { seen } => ("waiting for boot-up", first_missing(seen)),
            Stage::Configure { drives } => ("configuring", drives.iter().position(|d| !d.done)),
            Stage::FirstData { tpdo1, tpdo2 } => (
                "waiting for process data",
                first_missing(tpdo1).or(first_missing(tpdo2)),
            ),
        };
        Phase::BringingUp { step, joint }
    }

    /// Whether the drives are operational, so the cycle must produce SYNC and RPDOs.
    pub(crate) fn is_operational(&self) -> bool {
        matches!(self.stage, Stage::FirstData { .. })
    }

    pub(crate) fn boot_up(&mut self, joint: JointIndex) {
        if let Stage::Boot { seen } = &mut self.stage
            && let Some(s) = seen.get_mut(joint)
        {
            *s = true;
        }
    }

    pub(crate) fn process_data(&mut self, joint: JointIndex, pdo: u8) {
        if let Stage::FirstData { tpdo1, tpdo2 } = &mut self.stage {
            let seen = if pdo == 1 { tpdo1 } else { tpdo2 };
            if let Some(s) = seen.get_mut(joint) {
                *s = true;
            }
        }
    }

    /// An SDO response from `joint`'s drive.
    pub(crate) fn sdo_response(
        &mut self,
        joint: JointIndex,
        frame: &CanFrame,
        steps: &[Vec<ConfigStep>; MANFRED_DOF],
        now: Duration,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), StopReason> {
        if let Stage::Configure { drives } = &mut self.stage
            && let (Some(d), Some(steps)) = (drives.get_mut(joint), steps.get(joint))
            && !d.done
        {
            let step = d.client.handle_frame(frame, now);
            d.handle(joint, steps, step, now, tx)?;
        }
        Ok(())
    }

    /// Timeouts and stage transitions; `Ok(Some(Ready))` when bring-up is complete.
    pub(crate) fn step(
        &mut self,
        nodes: &[NodeId; MANFRED_DOF],
        steps: &[Vec<ConfigStep>; MANFRED_DOF],
        options: &ControllerOptions,
        drives: &[DriveState; MANFRED_DOF],
        now: Duration,
        tx: &mut Vec<CanFrame>,
    ) -> Result<Option<Ready>, StopReason> {
        let waited = now.saturating_sub(self.since);
        match &mut self.stage {
            Stage::Boot { seen } => {
                if let Some(joint) = first_missing(seen) {
                    if waited > options.boot_timeout {
                        return Err(StopReason::BringUp {
                            step: "boot-up after NMT reset communication",
                            joint: Some(joint),
                            drive: DriveState::Offline,
                        });
                    }
                    return Ok(None);
                }
                let mut configurators = nodes.map(|node| Configurator {
                    client: SdoClient::new(node).with_timeout(options.sdo_timeout),
                    next: 0,
                    done: false,
                });
                for (joint, c) in configurators.iter_mut().enumerate() {
                    c.start_next(joint, &steps[joint], now, tx)?;
                }
                self.stage = Stage::Configure {
                    drives: Box::new(configurators),
                };
                self.since = now;
                Ok(None)
            }
            Stage::Configure {
                drives: configurators,
            } => {
                for (joint, c) in configurators.iter_mut().enumerate() {
                    if !c.done {
                        let step = c.client.poll(now);
                        c.handle(joint, &steps[joint], step, now, tx)?;
                    }
                }
                if configurators.iter().all(|c| c.done) {
                    for &node in nodes {
                        tx.push(nmt(NmtCommand::Start, node));
                    }
                    self.stage = Stage::FirstData {
                        tpdo1: [false; MANFRED_DOF],
                        tpdo2: [false; MANFRED_DOF],
                    };
                    self.since = now;
                }
                Ok(None)
            }
            Stage::FirstData { tpdo1, tpdo2 } => {
                if let Some(joint) = first_missing(tpdo1).or(first_missing(tpdo2)) {
                    if waited > options.first_data_timeout {
                        return Err(StopReason::BringUp {
                            step: "first process data after NMT start",
                            joint: Some(joint),
                            drive: drives[joint],
                        });
                    }
                    return Ok(None);
                }
                Ok(Some(Ready))
            }
        }
    }
}

fn first_missing(seen: &[bool; MANFRED_DOF]) -> Option<JointIndex> {
    seen.iter().position(|&s| !s)
}

fn nmt(command: NmtCommand, node: NodeId) -> CanFrame {
    NmtFrame {
        command,
        target: NmtTarget::Node(node),
    }
    .to_frame()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_period_in_the_coarsest_exact_unit() {
        assert_eq!(
            interpolation_period(Duration::from_millis(4)),
            Some((4, -3))
        );
        assert_eq!(
            interpolation_period(Duration::from_micros(2500)),
            Some((25, -4))
        );
        assert_eq!(interpolation_period(Duration::from_nanos(3_333_333)), None);
        assert_eq!(interpolation_period(Duration::from_millis(300)), None);
    }
}
