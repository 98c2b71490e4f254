//! What the control loop publishes every cycle: a copyable snapshot of the arm, in SI units.

use std::fmt;
use std::time::Duration;

use arm_model::{Isometry3, Joints, MANFRED_DOF, Payload};

use crate::{BusState, RequestId};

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
    /// `Enable` and `FaultReset` show as this phase too while the drives change state.
    BringingUp {
        /// `"waiting for boot-up"`, `"configuring"`, `"waiting for process data"`,
        /// `"enabling"` or `"fault reset"`.
        step: &'static str,
        /// The first drive (lowest index) the step still waits for; `None` when it waits for
        /// none in particular.
        joint: Option<JointIndex>,
    },
    /// Drives configured and reachable, power off.
    Disabled,
    /// Position control at a fixed pose.
    Holding,
    /// Gravity-compensated teach mode. `floating` is true while the enabling signal is fresh;
    /// when it goes stale the arm holds its pose until it is refreshed again.
    Teaching {
        /// True while the arm is under torque control and follows the hand; false while it
        /// holds position.
        floating: bool,
    },
    /// Streaming a trajectory.
    Tracking,
    /// Every joint was quick-stopped; [`crate::ArmCommand::FaultReset`] clears it.
    QuickStopped {
        /// The first cause seen; later ones while stopped are not recorded.
        reason: StopReason,
    },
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
        /// The silent drive (the first one found).
        joint: JointIndex,
        /// Arm time since its last heartbeat (or since monitoring started, for a drive that
        /// never beat); more than the config's `heartbeat.drive_timeout`.
        silent_for: Duration,
    },
    /// A drive's process data stopped coming (no fresh TPDO for `cycles` cycles).
    StaleProcessData {
        /// The drive (the first one found).
        joint: JointIndex,
        /// Consecutive cycles without both TPDO1 and TPDO2 from it: the
        /// backend's limit (the CANopen driver's `stale_cycles` option) when it is raised.
        cycles: u32,
    },
    /// A drive sent an emergency message.
    Emergency {
        /// The drive that sent it.
        joint: JointIndex,
        /// The EMCY error code (CiA 301 / 402 code, e.g. 0x8611 following error).
        code: u16,
        /// What the code means, from the backend's table of codes (the message says it).
        meaning: &'static str,
    },
    /// A drive reported a fault (CiA 402 Fault or Fault Reaction Active) while powered or
    /// being enabled, with its error code 0x603F.
    DriveFault {
        /// The drive in fault (the first one found).
        joint: JointIndex,
        /// Its error code (0x603F, as mapped in TPDO2).
        code: u16,
        /// What the code means, from the backend's table of codes (the message says it).
        meaning: &'static str,
    },
    /// The joint lagged its setpoint by more than the following-error window, rad.
    FollowingError {
        /// The joint (the first one found).
        joint: JointIndex,
        /// Measured minus demanded position, rad, signed, against the demand in force when
        /// the drive sampled (two cycles back). May lie inside the window when it was the
        /// drive's own following-error bit that tripped.
        error: f64,
    },
    /// A setpoint broke a position, velocity or torque limit that is enforced by rejection.
    /// Also raised by the motion watchdog on a measured speed or (while floating in teach
    /// mode) position out of range.
    LimitViolation {
        /// The joint (the lowest index at fault).
        joint: JointIndex,
        /// `"position"` or `"position step per cycle"` (a rejected setpoint, the CANopen
        /// driver's `limits`), `"measured velocity"` or `"measured position"` (the watchdog).
        what: &'static str,
        /// The offending value: rad for positions and steps, rad/s for velocity.
        value: f64,
        /// The bound it crossed, same unit; for velocity, `velocity_max` with the sign of
        /// `value`.
        limit: f64,
    },
    /// A drive left Operation Enabled on its own while powered, without reporting a fault
    /// (e.g. it quick-stopped because it lost the master's heartbeat).
    DriveDisabled {
        /// The drive (the first one found).
        joint: JointIndex,
        /// The state its statusword reports instead of Operation Enabled.
        drive: DriveState,
    },
    /// A drive sent its boot-up message while running: it restarted and lost its
    /// configuration; bring the arm up again.
    DriveRestarted {
        /// The drive that booted.
        joint: JointIndex,
    },
    /// A drive sent a frame the master cannot use on one of its COB-IDs: `what` (TPDO1,
    /// TPDO2, EMCY, heartbeat) with `len` data bytes where its layout needs `expected`. Its
    /// mapping or firmware disagrees with the bus contract, so its data cannot be trusted.
    BadFrame {
        /// The drive whose COB-ID the frame used.
        joint: JointIndex,
        /// `"TPDO1"`, `"TPDO2"`, `"EMCY"` or `"heartbeat"`.
        what: &'static str,
        /// The frame's 11-bit identifier.
        cob_id: u16,
        /// Data bytes the frame carried.
        len: u8,
        /// Data bytes its layout needs.
        expected: u8,
    },
    /// A drive's heartbeat reports it left NMT operational while running (stopped or
    /// pre-operational): its PDOs no longer run, e.g. because its own consumer of the master's
    /// heartbeat (0x1016) timed out and 0x1029 took it to pre-operational.
    LeftOperational {
        /// The drive.
        joint: JointIndex,
        /// The NMT state its heartbeat reports, as CiA 301 names it: `"stopped"` or
        /// `"pre-operational"`.
        state: &'static str,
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
        /// The step that timed out: `"boot-up after NMT reset communication"`,
        /// `"first process data after NMT start"`, `"enable (CiA 402 power state machine)"`
        /// or `"fault reset"` (the last two come after bring-up proper, from `Enable` and
        /// `FaultReset`).
        step: &'static str,
        /// The first drive that did not get through the step.
        joint: Option<JointIndex>,
        /// That drive's power state when the step gave up ([`DriveState::Offline`] when it was
        /// never heard).
        drive: DriveState,
    },
    /// Bring-up failed on an SDO transfer of a drive's configuration: object `index:sub`, and
    /// how the transfer ended.
    Configuration {
        /// The drive being configured.
        joint: JointIndex,
        /// The drive's CANopen node id, as set on the drive itself.
        node: u8,
        /// Object dictionary index of the transfer that failed (e.g. 0x1600 for a PDO
        /// mapping, 0x6065 for the following-error window).
        index: u16,
        /// Its sub-index.
        sub: u8,
        /// How the transfer ended.
        failure: SdoFailure,
    },
    /// The operator moved the tool faster than the teach-mode limit (`[safety]
    /// tool_speed_max`, the reduced speed unless raised) well beyond it, or beyond it for
    /// longer than the backend allows: hand guiding at that speed is no longer guiding.
    ToolSpeed {
        /// The tool's Cartesian speed measured when the stop was decided, m/s.
        speed: f64,
        /// The limit in force, m/s.
        limit: f64,
        /// How long the speed had been above the limit, s (0 for a stop on the peak alone).
        over_for: f64,
    },
    /// Homing ([`crate::ArmCommand::Home`]) failed on `joint`: the drive reported a homing
    /// error, or did not report homing attained within the joint's homing timeout. The joint
    /// stays unreferenced.
    Homing {
        /// The joint that did not home (the first one found).
        joint: JointIndex,
        /// What went wrong, as the end of "q3: homing failed: ...".
        cause: &'static str,
    },
    /// Bring-up found a device that is not a CiA 402 drive (0x1000 device type).
    NotADrive {
        /// The joint the config assigns that node to.
        joint: JointIndex,
        /// The node id that answered.
        node: u8,
        /// The 0x1000 value it returned (0 if the answer was shorter than 4 bytes); its low
        /// 16 bits, the device profile, are not 402.
        device_type: u32,
    },
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopReason::Requested => write!(f, "requested by the operator"),
            StopReason::Homing { joint, cause } => {
                write!(f, "q{}: homing failed: {cause}", joint + 1)
            }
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
            StopReason::Emergency {
                joint,
                code,
                meaning,
            } => write!(
                f,
                "q{}: emergency message, error code {code:#06x} ({meaning})",
                joint + 1
            ),
            StopReason::DriveFault {
                joint,
                code,
                meaning,
            } => write!(
                f,
                "q{}: drive fault, error code {code:#06x} ({meaning})",
                joint + 1
            ),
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
            StopReason::ToolSpeed {
                speed,
                limit,
                over_for,
            } => {
                write!(
                    f,
                    "tool speed {:.0} mm/s in hand guiding, beyond the limit {:.0} mm/s",
                    speed * 1e3,
                    limit * 1e3
                )?;
                if *over_for > 0.0 {
                    write!(f, " for {:.2} s", over_for)?;
                }
                Ok(())
            }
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
                    SdoFailure::Abort { code, meaning } => write!(
                        f,
                        "configuration of object {index:#06X}:{sub:02X} refused: abort {code:#010X} ({meaning})"
                    ),
                    SdoFailure::Garbled { code, meaning } => write!(
                        f,
                        "configuration of object {index:#06X}:{sub:02X}: the drive's answer broke the SDO protocol; the master aborted with {code:#010X} ({meaning})"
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
    /// The drive refused with a CiA 301 abort code (its object or value is not ours).
    Abort {
        /// The abort code.
        code: u32,
        /// What it means (CiA 301's text).
        meaning: &'static str,
    },
    /// The drive answered something that is not a valid answer to the transfer; the master
    /// aborted it with this code.
    Garbled {
        /// The master's abort code.
        code: u32,
        /// What it means (CiA 301's text).
        meaning: &'static str,
    },
}

/// A drive's CiA 402 power state as the master last saw it, or `Offline` when it is not heard.
/// Decoded from the statusword of each TPDO1; a drive that falls silent keeps its last state
/// (the heartbeat and process-data watchdogs report the silence).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DriveState {
    /// No TPDO1 from the drive since the controller started or the last bring-up began.
    #[default]
    Offline,
    /// Initialising; also what a statusword that matches no CiA 402 state decodes to, since
    /// it allows nothing.
    NotReadyToSwitchOn,
    /// Powerless, the state after power-up or a fault reset; `Enable` starts from here.
    SwitchOnDisabled,
    /// Powerless, shutdown command accepted.
    ReadyToSwitchOn,
    /// High voltage on, no torque.
    SwitchedOn,
    /// Power on, following the setpoints: the only state a powered arm accepts.
    OperationEnabled,
    /// Decelerating or, with 0x605A = 6 as the driver configures it, holding after a quick
    /// stop.
    QuickStopActive,
    /// A fault was detected and the drive is reacting to it (braking).
    FaultReactionActive,
    /// Faulted, powerless; needs a fault reset.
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
    /// The `track` request whose trajectory this is.
    pub request: RequestId,
    /// Index of the setpoint sent last.
    pub index: usize,
    /// Number of setpoints in the trajectory.
    pub len: usize,
    /// The playback rate in force: 1 as timed, 0 paused on the path; it ramps to the last
    /// [`crate::ArmCommand::SetOverride`] (each track starts at 1).
    pub rate: f64,
    /// Whether a person pushed the tool off the trajectory (the driver's yield, see
    /// [`TrackPush`]).
    pub push: TrackPush,
    /// The largest external-torque estimate of this track so far, as a fraction of its
    /// joint's push threshold (`[push] torque`): 1 is a push (once it lasts `[push] time`).
    /// How close the trajectory's own dynamics, and the bus's timing, came to being taken
    /// for one; 0 where nothing estimates it (the push yield off, or an arm without one).
    pub push_estimate_peak: f64,
}

/// A push during tracking. While [`TrackPush::Yielding`] the phase stays
/// [`Phase::Tracking`] (the request is still in effect, no setpoint is streamed and the arm
/// gives way under gravity compensation); [`TrackPush::Yielded`] ends the track, not as a
/// fault: the arm holds where it was left, `index` is the last setpoint sent, and a replay
/// plans again from there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrackPush {
    /// No push (or none yet).
    #[default]
    None,
    /// The arm gives way to a push and has not come to rest yet.
    Yielding,
    /// The arm gave way to a push, came to rest (or yielded for its longest) and holds.
    Yielded,
}

impl TrackProgress {
    /// Progress of request `request` at setpoint `index` of `len`, no push.
    pub fn new(request: RequestId, index: usize, len: usize) -> TrackProgress {
        TrackProgress {
            request,
            index,
            len,
            rate: 1.0,
            push: TrackPush::None,
            push_estimate_peak: 0.0,
        }
    }

    /// 0 at the first setpoint, 1 at the last.
    pub fn fraction(&self) -> f64 {
        if self.len <= 1 {
            1.0
        } else {
            self.index as f64 / (self.len - 1) as f64
        }
    }

    /// True once the last setpoint has been sent (also for a one-point trajectory before its
    /// only point is sent).
    pub fn done(&self) -> bool {
        self.index + 1 >= self.len
    }
}

/// One snapshot of the arm. Cheap to copy: the control loop writes one every cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// Time of the measurement on the arm's clock.
    pub time: Duration,
    /// Where the life cycle stands, with the stop reason when stopped.
    pub phase: Phase,
    /// Measured joint positions, rad.
    pub position: Joints,
    /// Measured joint velocities, rad/s.
    pub velocity: Joints,
    /// Measured joint torques, N m.
    pub torque: Joints,
    /// The setpoint sent last: positions (rad) in position modes, torques (N m) in teach mode.
    pub setpoint: Joints,
    /// Each drive's CiA 402 power state, from its latest statusword.
    pub drives: [DriveState; MANFRED_DOF],
    /// Tool pose in the arm's base frame (forward kinematics of `position`).
    pub tool: Isometry3<f64>,
    /// Progress of the trajectory being tracked, or of the last one.
    pub track: Option<TrackProgress>,
    /// The master's CAN controller state seen in this cycle; what each allows is
    /// [`BusState`]'s policy.
    pub bus: BusState,
    /// Control cycles that started later than their period allowed, since start.
    pub overruns: u64,
    /// Sends and receives the bus refused, other than for bus-off, since start. A refused send
    /// is a lost frame: the kernel answers ENOBUFS when its queue for the interface is full
    /// (a real controller's transmit queue, or a descheduled CPU's backlog on vcan), and the
    /// drive then misses that cycle's RPDO (a drive in CSP holds the last setpoint).
    pub bus_errors: u64,
    /// The last request the control loop refused, if any, for the operator's log.
    pub last_refusal: Option<Refusal>,
    /// The request in effect: the last one the control loop admitted (enabling refreshes
    /// and releases and speed overrides aside), whose effect `phase` shows or followed from. `None` before any.
    pub request: Option<RequestId>,
    /// Each joint's position reference: `true` for an absolute encoder, or for an
    /// incremental one once [`crate::ArmCommand::Home`] referenced it since bring-up.
    /// `Enable` is refused while any is `false` ([`crate::admission`]).
    pub referenced: [bool; MANFRED_DOF],
    /// The payload the arm's g(q) counts: the arm description's `[payload]`, or the last
    /// [`crate::ArmCommand::SetPayload`] admitted.
    pub payload: Payload,
}

/// A set of joints (q1..q6), small enough to copy into a refusal without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct JointSet(u8);

impl JointSet {
    /// No joint.
    pub const EMPTY: JointSet = JointSet(0);

    /// The joints whose flag in `flags` is `want`.
    pub fn where_flag(flags: &[bool; MANFRED_DOF], want: bool) -> JointSet {
        (0..MANFRED_DOF)
            .filter(|&j| flags[j] == want)
            .fold(JointSet::EMPTY, JointSet::with)
    }

    /// This set and `joint` (an index beyond the arm's joints is ignored).
    pub fn with(self, joint: JointIndex) -> JointSet {
        if joint < MANFRED_DOF {
            JointSet(self.0 | 1 << joint)
        } else {
            self
        }
    }

    /// Whether `joint` is in the set.
    pub fn contains(self, joint: JointIndex) -> bool {
        joint < MANFRED_DOF && self.0 & (1 << joint) != 0
    }

    /// Whether the set has no joint.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The joints, root to tool.
    pub fn iter(self) -> impl Iterator<Item = JointIndex> {
        (0..MANFRED_DOF).filter(move |&j| self.contains(j))
    }
}

/// `q2, q5`: the joints as the pendant and the log name them.
impl fmt::Display for JointSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, j) in self.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "q{}", j + 1)?;
        }
        Ok(())
    }
}

/// A request the control loop refused, and why; shown to the operator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refusal {
    /// When it was refused, on the arm's clock.
    pub at: Duration,
    /// The refused request.
    pub request: RequestId,
    /// The request, by name (`"track"`, `"teach"`, ...: [`crate::admission::name`]).
    pub command: &'static str,
    /// Why, in words an operator can act on.
    pub why: &'static str,
    /// The bus state the request was refused in, when that state is the reason (an enable
    /// on an error-passive or bus-off bus); `None` for every other refusal.
    pub bus: Option<BusState>,
    /// The joints the reason is about (an enable with joints not referenced), named before
    /// `why`; empty for every other refusal.
    pub joints: JointSet,
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.joints.is_empty() {
            write!(f, "{} refused: {}", self.command, self.why)
        } else {
            write!(f, "{} refused: {} {}", self.command, self.joints, self.why)
        }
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
            bus_errors: 0,
            last_refusal: None,
            request: None,
            referenced: [false; MANFRED_DOF],
            payload: Payload::default(),
        }
    }
}
