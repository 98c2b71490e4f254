//! `Home`: CiA 402 homing (mode 6) of every joint with an incremental encoder that is not
//! referenced yet, all of them together, the other drives staying disabled (brakes on).
//!
//! Per joint: the canopen `Enabler` to Operation Enabled with modes of operation 6 in RPDO1,
//! then controlword bit 4 ("homing operation start") until the statusword says homing
//! attained (bit 12) and target reached (bit 10); then every drive is disabled again and the
//! next mode sent is the normal one (CSP in RPDO1). The method, speeds, acceleration and home
//! offset are the arm description's, written at bring-up. A statusword counts only from the
//! third cycle after the start was sent (the start is applied at the next SYNC and answered
//! in the TPDO sampled there), so a drive's "attained" from an earlier homing is never taken
//! for this one.
//!
//! A homing error (bit 13), a drive that faults or leaves Operation Enabled, or no "attained"
//! within the joint's `homing.timeout` quick-stops every drive with
//! [`StopReason::Homing`] (or the fault) naming the joint. While homing the torque offset
//! 0x60B2 is 0 (g(q) of an unreferenced pose means nothing: the drive's own position loop
//! carries the load) and the position and speed watchdogs are off (positions mean nothing
//! yet; the drives' own 0x607F bounds the speed); heartbeats and process data are watched as
//! ever.
//!
//! Nothing here allocates: the run lives in the controller's mode.

use std::time::Duration;

use arm_model::MANFRED_DOF;
use canopen::cia402::master::{EnableError, EnableStep, Enabler};
use canopen::cia402::{cw, sw};

use super::modes::{Inputs, Mode, Step};
use crate::{DriveState, StopReason};

/// Cycles after the start was sent before a statusword reports on it.
const START_LATENCY: u8 = 3;

/// One joint's progress.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Stage {
    /// Not homed by this run (absolute, or referenced already): disabled.
    Skip,
    /// Being enabled in mode 6.
    Enabling,
    /// Homing operation start sent `cycles` cycles ago.
    Started { cycles: u8 },
    /// Homing attained.
    Done,
}

/// A homing run in progress.
#[derive(Debug)]
pub(super) struct HomingRun {
    pub(super) stages: [Stage; MANFRED_DOF],
    pub(super) enablers: [Enabler; MANFRED_DOF],
    /// When each joint gives up.
    pub(super) deadline: [Duration; MANFRED_DOF],
    /// Every joint has homed: the drives are being disabled, until this time at most.
    finishing: Option<Duration>,
    /// How long a drive may take to disable.
    disable_timeout: Duration,
}

impl HomingRun {
    /// A run homing `joints` from `now`, each within its `timeout`.
    pub(super) fn new(
        joints: [bool; MANFRED_DOF],
        enablers: [Enabler; MANFRED_DOF],
        timeout: [Duration; MANFRED_DOF],
        disable_timeout: Duration,
        now: Duration,
    ) -> HomingRun {
        HomingRun {
            stages: joints.map(|h| if h { Stage::Enabling } else { Stage::Skip }),
            enablers,
            deadline: timeout.map(|t| now.saturating_add(t)),
            finishing: None,
            disable_timeout,
        }
    }

    /// Whether `joint` is homed by this run (in mode 6 on the bus).
    pub(super) fn homes(&self, joint: usize) -> bool {
        self.stages.get(joint).is_some_and(|s| *s != Stage::Skip)
    }

    /// Every joint of the run has homed.
    pub(super) fn done(&self) -> bool {
        self.stages
            .iter()
            .all(|s| matches!(s, Stage::Skip | Stage::Done))
    }

    /// The first joint still homing.
    pub(super) fn first_busy(&self) -> Option<usize> {
        self.stages
            .iter()
            .position(|s| matches!(s, Stage::Enabling | Stage::Started { .. }))
    }
}

impl Inputs<'_> {
    /// One cycle of homing.
    pub(super) fn homing(&self, run: &mut HomingRun) -> Step {
        let m = &self.m;
        let mut step = Step::all(cw::DISABLE_VOLTAGE, None);
        if let Some(until) = run.finishing {
            // Back to CSP and disabled; the run ends once every drive says so, so that an
            // `Enable` right after it never reads a statusword from homing.
            match m.first_not(DriveState::SwitchOnDisabled) {
                None => step.next = Some(Mode::Disabled),
                Some(joint) if self.now > until => {
                    return Step::stop(StopReason::BringUp {
                        step: "disable after homing",
                        joint: Some(joint),
                        drive: m.drives[joint],
                    });
                }
                Some(_) => {}
            }
            return step;
        }
        for j in 0..MANFRED_DOF {
            let stage = run.stages[j];
            if stage == Stage::Skip {
                continue;
            }
            step.homing[j] = true;
            if matches!(
                m.drives[j],
                DriveState::Fault | DriveState::FaultReactionActive
            ) {
                return Step::stop(StopReason::DriveFault {
                    joint: j,
                    code: m.error_code[j],
                    meaning: canopen::emcy::meaning(m.error_code[j]),
                });
            }
            let statusword = m.fresh[j].then_some(m.statusword[j]);
            step.word[j] = match stage {
                Stage::Skip => cw::DISABLE_VOLTAGE,
                Stage::Enabling => match run.enablers[j].step(statusword, self.now) {
                    Ok(EnableStep::Send(w)) => w,
                    Ok(EnableStep::Wait) => cw::DISABLE_VOLTAGE,
                    Ok(EnableStep::Done) => {
                        run.stages[j] = Stage::Started { cycles: 0 };
                        cw::ENABLE_OPERATION | cw::HOMING_START
                    }
                    Err(EnableError::Stuck { .. } | EnableError::Sdo { .. }) => {
                        return Step::stop(StopReason::BringUp {
                            step: "enable for homing (CiA 402 power state machine)",
                            joint: Some(j),
                            drive: m.drives[j],
                        });
                    }
                },
                Stage::Started { cycles } => {
                    if m.drives[j] != DriveState::OperationEnabled {
                        return Step::stop(StopReason::DriveDisabled {
                            joint: j,
                            drive: m.drives[j],
                        });
                    }
                    let cycles = cycles.saturating_add(1);
                    run.stages[j] = Stage::Started { cycles };
                    if let Some(word) = statusword.filter(|_| cycles >= START_LATENCY) {
                        if word & sw::HOMING_ERROR != 0 {
                            return Step::stop(StopReason::Homing {
                                joint: j,
                                cause: "the drive reported a homing error (statusword bit 13)",
                            });
                        }
                        let attained = sw::HOMING_ATTAINED | sw::TARGET_REACHED;
                        if word & attained == attained {
                            run.stages[j] = Stage::Done;
                        }
                    }
                    cw::ENABLE_OPERATION | cw::HOMING_START
                }
                Stage::Done => cw::ENABLE_OPERATION | cw::HOMING_START,
            };
            if matches!(run.stages[j], Stage::Enabling | Stage::Started { .. })
                && self.now > run.deadline[j]
            {
                return Step::stop(StopReason::Homing {
                    joint: j,
                    cause: "timed out: the drive did not report homing attained",
                });
            }
        }
        if run.done() {
            run.finishing = Some(self.now.saturating_add(run.disable_timeout));
            step.word = [cw::DISABLE_VOLTAGE; MANFRED_DOF];
        }
        step
    }
}
