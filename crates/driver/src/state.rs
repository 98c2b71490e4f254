//! What the control loop publishes every cycle: a copyable snapshot of the arm, in SI units.

use std::fmt;
use std::time::Duration;

use arm::{Isometry3, Joints, MANFRED_DOF};
use canopen::BusState;

/// A joint, by its position in the chain (0 = the base joint). Printed as `q1`..`q6`, the
/// names the recorder and the task files use.
pub type JointIndex = usize;

/// Where the arm's life cycle stands.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Phase {
    /// Nothing brought up yet.
    #[default]
    Offline,
    /// Bring-up in progress: `step` says which part, `joint` which drive, where it is one.
    BringingUp {
        step: &'static str,
        joint: Option<JointIndex>,
    },
    /// Drives configured and reachable, power off.
    Disabled,
    /// Position control at a fixed pose.
    Holding,
    /// Gravity-compensated teach mode. `floating` is true while the enabling signal is fresh;
    /// when it goes stale the arm holds its pose until it is refreshed again.
    Teaching { floating: bool },
    /// Streaming a trajectory.
    Tracking,
    /// Every joint was quick-stopped; [`crate::ArmCommand::FaultReset`] clears it.
    QuickStopped { reason: StopReason },
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Phase::Offline => write!(f, "offline"),
            Phase::BringingUp { step, joint: None } => write!(f, "bringing up ({step})"),
            Phase::BringingUp {
                step,
                joint: Some(j),
            } => write!(f, "bringing up ({step}, q{})", j + 1),
            Phase::Disabled => write!(f, "disabled"),
            Phase::Holding => write!(f, "holding"),
            Phase::Teaching { floating: true } => write!(f, "teaching (floating)"),
            Phase::Teaching { floating: false } => {
                write!(f, "teaching (holding: enabling key released)")
            }
            Phase::Tracking => write!(f, "tracking"),
            Phase::QuickStopped { reason } => write!(f, "quick-stopped: {reason}"),
        }
    }
}

/// Why the arm was quick-stopped. Each names the joint where there is one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopReason {
    /// The operator asked for it (the pendant's stop key).
    Requested,
    /// A drive's heartbeat did not arrive in time.
    HeartbeatLost {
        joint: JointIndex,
        silent_for: Duration,
    },
    /// A drive's process data stopped coming (no fresh TPDO for `cycles` cycles).
    StaleProcessData { joint: JointIndex, cycles: u32 },
    /// A drive sent an emergency message.
    Emergency { joint: JointIndex, code: u16 },
    /// A drive reported a fault (CiA 402 Fault state), with its error code 0x603F.
    DriveFault { joint: JointIndex, code: u16 },
    /// The joint lagged its setpoint by more than the following-error window, rad.
    FollowingError { joint: JointIndex, error: f64 },
    /// A setpoint broke a position, velocity or torque limit that is enforced by rejection.
    LimitViolation {
        joint: JointIndex,
        what: &'static str,
        value: f64,
        limit: f64,
    },
    /// A drive left Operation Enabled on its own while powered, without reporting a fault
    /// (e.g. it quick-stopped because it lost the master's heartbeat).
    DriveDisabled {
        joint: JointIndex,
        drive: DriveState,
    },
    /// A drive sent its boot-up message while running: it restarted and lost its
    /// configuration; bring the arm up again.
    DriveRestarted { joint: JointIndex },
    /// A drive sent a frame the master cannot use on one of its COB-IDs: `what` (TPDO1,
    /// TPDO2, EMCY, heartbeat) with `len` data bytes where its layout needs `expected`. Its
    /// mapping or firmware disagrees with the bus contract, so its data cannot be trusted.
    BadFrame {
        joint: JointIndex,
        what: &'static str,
        cob_id: u16,
        len: u8,
        expected: u8,
    },
    /// A drive's heartbeat reports it left NMT operational while running (stopped or
    /// pre-operational): its PDOs no longer run, e.g. because its own consumer of the master's
    /// heartbeat (0x1016) timed out and 0x1029 took it to pre-operational.
    LeftOperational {
        joint: JointIndex,
        state: canopen::nmt::NmtState,
    },
    /// The CAN controller went bus-off.
    BusOff,
    /// The CAN controller went error-passive while the drives were powered (or being
    /// enabled): it can no longer signal the errors it sees and its frames may be lost or
    /// late, so the master stops commanding before it goes bus-off. See the controller's
    /// bus-state policy.
    BusErrorPassive,
    /// Bring-up failed at `step` on `joint` (where it is one) with the drive in `drive`.
    BringUp {
        step: &'static str,
        joint: Option<JointIndex>,
        drive: DriveState,
    },
    /// Bring-up failed on an SDO transfer of a drive's configuration: object `index:sub`, and
    /// how the transfer ended.
    Configuration {
        joint: JointIndex,
        /// The drive's CANopen node id, as set on the drive itself.
        node: u8,
        index: u16,
        sub: u8,
        failure: SdoFailure,
    },
    /// Bring-up found a device that is not a CiA 402 drive (0x1000 device type).
    NotADrive {
        joint: JointIndex,
        node: u8,
        device_type: u32,
    },
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopReason::Requested => write!(f, "requested by the operator"),
            StopReason::HeartbeatLost { joint, silent_for } => write!(
                f,
                "q{}: drive heartbeat lost (silent for {} ms)",
                joint + 1,
                silent_for.as_millis()
            ),
            StopReason::StaleProcessData { joint, cycles } => write!(
                f,
                "q{}: no process data from the drive for {cycles} cycles",
                joint + 1
            ),
            StopReason::Emergency { joint, code } => {
                write!(
                    f,
                    "q{}: emergency message, error code {code:#06x} ({})",
                    joint + 1,
                    canopen::emcy::meaning(*code)
                )
            }
            StopReason::DriveFault { joint, code } => {
                write!(
                    f,
                    "q{}: drive fault, error code {code:#06x} ({})",
                    joint + 1,
                    canopen::emcy::meaning(*code)
                )
            }
            StopReason::FollowingError { joint, error } => write!(
                f,
                "q{}: following error {:.2} deg",
                joint + 1,
                error.to_degrees()
            ),
            StopReason::LimitViolation {
                joint,
                what,
                value,
                limit,
            } => write!(
                f,
                "q{}: {what} {value:.4} beyond its limit {limit:.4}",
                joint + 1
            ),
            StopReason::DriveDisabled { joint, drive } => write!(
                f,
                "q{}: the drive left operation enabled on its own (now {drive})",
                joint + 1
            ),
            StopReason::DriveRestarted { joint } => write!(
                f,
                "q{}: the drive restarted (boot-up while running); bring the arm up again",
                joint + 1
            ),
            StopReason::BadFrame {
                joint,
                what,
                cob_id,
                len,
                expected,
            } => write!(
                f,
                "q{}: {what} frame {cob_id:#05X} has {len} data bytes, its layout needs {expected}; \
                 the drive's mapping does not match the bus contract",
                joint + 1
            ),
            StopReason::LeftOperational { joint, state } => write!(
                f,
                "q{}: the drive left NMT operational (its heartbeat says {state})",
                joint + 1
            ),
            StopReason::BusOff => write!(f, "CAN bus-off"),
            StopReason::BusErrorPassive => write!(
                f,
                "CAN bus error-passive: errors go unsignalled, frames may be lost"
            ),
            StopReason::BringUp {
                step,
                joint: Some(j),
                drive,
            } => write!(f, "bring-up failed at {step} on q{} (drive {drive})", j + 1),
            StopReason::BringUp {
                step,
                joint: None,
                drive: _,
            } => write!(f, "bring-up failed at {step}"),
            StopReason::Configuration {
                joint,
                node,
                index,
                sub,
                failure,
            } => {
                write!(f, "q{} (node {node}): ", joint + 1)?;
                match failure {
                    SdoFailure::NoAnswer => write!(
                        f,
                        "no answer to the configuration of object {index:#06X}:{sub:02X}"
                    ),
                    SdoFailure::Abort(code) => write!(
                        f,
                        "configuration of object {index:#06X}:{sub:02X} refused: abort {code:#010X} ({})",
                        canopen::AbortCode::from_code(*code).message()
                    ),
                    SdoFailure::Garbled(code) => write!(
                        f,
                        "configuration of object {index:#06X}:{sub:02X}: the drive's answer broke the SDO protocol; the master aborted with {code:#010X} ({})",
                        canopen::AbortCode::from_code(*code).message()
                    ),
                }
            }
            StopReason::NotADrive {
                joint,
                node,
                device_type,
            } => write!(
                f,
                "q{} (node {node}): device type {device_type:#010X} is not a CiA 402 drive",
                joint + 1
            ),
        }
    }
}

/// How an SDO transfer of a drive's configuration ended, for [`StopReason::Configuration`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoFailure {
    /// No response within the SDO timeout (the drive is silent or not at that node id).
    NoAnswer,
    /// The drive refused with this CiA 301 abort code (its object or value is not ours).
    Abort(u32),
    /// The drive answered something that is not a valid answer to the transfer; the master
    /// aborted it with this code.
    Garbled(u32),
}

/// A drive's CiA 402 power state as the master last saw it, or `Offline` when it is not heard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DriveState {
    #[default]
    Offline,
    NotReadyToSwitchOn,
    SwitchOnDisabled,
    ReadyToSwitchOn,
    SwitchedOn,
    OperationEnabled,
    QuickStopActive,
    FaultReactionActive,
    Fault,
}

impl fmt::Display for DriveState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DriveState::Offline => "offline",
            DriveState::NotReadyToSwitchOn => "not ready to switch on",
            DriveState::SwitchOnDisabled => "switch on disabled",
            DriveState::ReadyToSwitchOn => "ready to switch on",
            DriveState::SwitchedOn => "switched on",
            DriveState::OperationEnabled => "operation enabled",
            DriveState::QuickStopActive => "quick stop active",
            DriveState::FaultReactionActive => "fault reaction active",
            DriveState::Fault => "fault",
        })
    }
}

/// How far a streamed trajectory has got.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackProgress {
    /// Index of the setpoint sent last.
    pub index: usize,
    /// Number of setpoints in the trajectory.
    pub len: usize,
}

impl TrackProgress {
    /// 0 at the first setpoint, 1 at the last.
    pub fn fraction(&self) -> f64 {
        if self.len <= 1 {
            1.0
        } else {
            self.index as f64 / (self.len - 1) as f64
        }
    }

    pub fn done(&self) -> bool {
        self.index + 1 >= self.len
    }
}

/// One snapshot of the arm. Cheap to copy: the control loop writes one every cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// Time of the measurement on the arm's clock.
    pub time: Duration,
    pub phase: Phase,
    /// Measured joint positions, rad.
    pub position: Joints,
    /// Measured joint velocities, rad/s.
    pub velocity: Joints,
    /// Measured joint torques, N m.
    pub torque: Joints,
    /// The setpoint sent last: positions (rad) in position modes, torques (N m) in teach mode.
    pub setpoint: Joints,
    pub drives: [DriveState; MANFRED_DOF],
    /// Tool pose in the arm's base frame (forward kinematics of `position`).
    pub tool: Isometry3<f64>,
    /// Progress of the trajectory being tracked, or of the last one.
    pub track: Option<TrackProgress>,
    /// The master's CAN controller state (ISO 11898-1 fault confinement) seen in this cycle.
    /// Error-warning is only reported; error-passive stops a powered arm and keeps it from
    /// being enabled; bus-off stops it (see [`StopReason::BusErrorPassive`],
    /// [`StopReason::BusOff`] and [`crate::ArmError::BusDegraded`]).
    pub bus: BusState,
    /// Control cycles that started later than their period allowed, since start.
    pub overruns: u64,
    /// The last request the control loop refused, if any, for the operator's log.
    pub last_refusal: Option<Refusal>,
}

/// A request the control loop refused, and why; shown to the operator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refusal {
    /// When it was refused, on the arm's clock.
    pub at: Duration,
    /// The request, by name (`"track"`, `"teach"`, ...).
    pub request: &'static str,
    /// Why, in words an operator can act on.
    pub why: &'static str,
    /// The bus state the request was refused in, when that state is the reason (an enable
    /// on an error-passive or bus-off bus); `None` for every other refusal.
    pub bus: Option<BusState>,
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} refused: {}", self.request, self.why)
    }
}

impl Default for ArmState {
    fn default() -> Self {
        ArmState {
            time: Duration::ZERO,
            phase: Phase::Offline,
            position: Joints::zeros(),
            velocity: Joints::zeros(),
            torque: Joints::zeros(),
            setpoint: Joints::zeros(),
            drives: [DriveState::Offline; MANFRED_DOF],
            tool: Isometry3::identity(),
            track: None,
            bus: BusState::ErrorActive,
            overruns: 0,
            last_refusal: None,
        }
    }
}
