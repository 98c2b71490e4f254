//! The one admission policy: whether a request is carried out, has nothing to do, or is
//! refused, in the situation the arm is in. Every [`crate::Arm`] (the CANopen controller, its
//! handle, [`crate::FakeArm`]) calls [`check`] when a request is made and [`admit`] when its
//! loop takes it, so refusals have one wording and one set of rules.
//!
//! Of the bus-state policy ([`BusState`]) this module carries out the refusal of
//! [`ArmCommand::Enable`] on an error-passive or bus-off bus; the stops are the backend's.

use std::time::Duration;

use arm_model::{Joints, MANFRED_DOF, PAYLOAD_COM_MAX, Payload};

use crate::{ArmCommand, ArmError, BusState, JointIndex, JointSet, TeachParams};

/// Where the arm's life stands, as far as admitting a request goes. Finer than
/// [`crate::Phase`] where the policy needs it: enabling and a fault reset in progress are
/// both "bringing up" to an operator, and a bring-up that failed is a quick stop to them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Standing {
    /// Never brought up, or reset after a failed bring-up.
    Offline,
    /// Bring-up is in progress.
    BringingUp,
    /// Bring-up failed or was stopped before it finished; a fault reset goes back offline.
    Failed,
    /// Brought up, drives not powered.
    Disabled,
    /// The drives are being powered ([`ArmCommand::Enable`] in progress).
    Enabling,
    /// The drives are homing ([`ArmCommand::Home`] in progress).
    Homing,
    /// Powered, holding the pose.
    Holding,
    /// Powered, in teach mode.
    Teaching,
    /// Powered, streaming a trajectory.
    Tracking,
    /// Stopped after having been brought up; a fault reset disables the drives.
    QuickStopped,
    /// A fault reset is in progress.
    Resetting,
}

impl Standing {
    /// The drives are powered: holding, teaching or tracking.
    pub fn powered(self) -> bool {
        matches!(
            self,
            Standing::Holding | Standing::Teaching | Standing::Tracking
        )
    }
}

/// What the policy needs to know about an arm to decide on a request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Situation {
    /// Where the arm's life stands.
    pub standing: Standing,
    /// The master's CAN controller state seen last.
    pub bus: BusState,
    /// Some drive reports a fault (CiA 402 Fault): it must be reset before power.
    pub drive_fault: bool,
    /// The arm's control cycle, for an arm that has one: a trajectory must be timed at it.
    pub cycle: Option<Duration>,
    /// Where a new position stream must start: the position demand in force, or the measured
    /// pose when none is (rad).
    pub position: Joints,
    /// Each joint's velocity limit (rad/s): a trajectory's first point must lie within one
    /// cycle's step of [`Situation::position`] at it.
    pub velocity_max: Joints,
    /// The joints without a position reference (incremental encoders not homed since
    /// bring-up): `Enable` is refused while any is.
    pub unreferenced: JointSet,
    /// In teach mode with the enabling signal fresh: the arm is under torque control and
    /// follows the operator's hand ([`ArmCommand::SetPayload`] waits for it to hold).
    pub floating: bool,
}

/// The policy's answer for a request in a situation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Carry the request out.
    Admit,
    /// Nothing to do: the arm is already where the request would take it, or the request
    /// means nothing now (an enabling refresh outside teach mode, a reset with nothing to
    /// reset). Not a refusal: the operator is not told.
    Moot,
    /// Refused; the arm stays as it is and the operator is told why.
    Refuse(Refused),
}

/// Why a request was refused, in words an operator can act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refused {
    /// The end of the sentence "`<request>` refused: ".
    pub why: &'static str,
    /// The bus state that forbids the request, when that is the reason.
    pub bus: Option<BusState>,
    /// The joints the reason is about (named before `why`), else empty.
    pub joints: JointSet,
}

impl Refused {
    fn because(why: &'static str) -> Verdict {
        Verdict::Refuse(Refused {
            why,
            bus: None,
            joints: JointSet::EMPTY,
        })
    }
}

/// The end of "enable refused: q2, q5 ": joints without a position reference.
pub const NOT_REFERENCED: &str = "not referenced: home them first";

/// A request's name as refusals give it (`"track"`, `"bring-up"`, ...).
pub fn name(command: &ArmCommand) -> &'static str {
    match command {
        ArmCommand::BringUp => "bring-up",
        ArmCommand::Enable => "enable",
        ArmCommand::Home => "home",
        ArmCommand::Disable => "disable",
        ArmCommand::Hold => "hold",
        ArmCommand::Teach(_) => "teach",
        ArmCommand::RefreshEnabling => "refresh enabling",
        ArmCommand::ReleaseEnabling => "release enabling",
        ArmCommand::Track(_) => "track",
        ArmCommand::SetOverride(_) => "set override",
        ArmCommand::QuickStop => "quick stop",
        ArmCommand::FaultReset => "fault reset",
        ArmCommand::SetPayload(_) => "set payload",
    }
}

/// What can be told when a request is made, before it is queued: teach parameters the loop
/// must not run with, and an `Enable` while the bus seen last is degraded (`bus`). A request
/// that fails here never reaches the loop.
pub fn check(command: &ArmCommand, bus: BusState) -> Result<(), ArmError> {
    match command {
        ArmCommand::Teach(params) => check_teach_params(params),
        ArmCommand::SetPayload(payload) => check_payload(payload),
        ArmCommand::SetOverride(value) => {
            if (0.0..=1.0).contains(value) {
                Ok(())
            } else {
                Err(ArmError::Override { value: *value })
            }
        }
        ArmCommand::Enable | ArmCommand::Home => match bus_refusal(bus) {
            None => Ok(()),
            Some(_) => Err(ArmError::BusDegraded {
                request: name(command),
                state: bus,
            }),
        },
        _ => Ok(()),
    }
}

/// Whether the loop carries `command` out in situation `at`. A quick stop is always admitted
/// unless the arm is already stopped; what it does (a stop of every drive, or ending a
/// bring-up as failed) is the backend's.
pub fn admit(command: &ArmCommand, at: &Situation) -> Verdict {
    use Standing as S;
    let powered = at.standing.powered();
    match command {
        ArmCommand::QuickStop => match at.standing {
            S::QuickStopped | S::Failed => Verdict::Moot,
            _ => Verdict::Admit,
        },
        ArmCommand::BringUp => match at.standing {
            S::BringingUp => Verdict::Moot,
            _ if powered || matches!(at.standing, S::Enabling | S::Homing) => {
                Refused::because("disable the arm first")
            }
            _ => Verdict::Admit,
        },
        ArmCommand::Enable => match at.standing {
            S::Disabled => {
                if let Some(refused) = bus_refusal(at.bus) {
                    Verdict::Refuse(refused)
                } else if at.drive_fault {
                    Refused::because("a drive is in fault: reset it first")
                } else if !at.unreferenced.is_empty() {
                    Verdict::Refuse(Refused {
                        why: NOT_REFERENCED,
                        bus: None,
                        joints: at.unreferenced,
                    })
                } else {
                    Verdict::Admit
                }
            }
            S::Homing => Refused::because("homing is in progress: wait for it to end"),
            S::Enabling | S::Holding | S::Teaching | S::Tracking => Verdict::Moot,
            S::QuickStopped | S::Resetting | S::Failed => {
                Refused::because("reset the quick stop first")
            }
            S::Offline | S::BringingUp => Refused::because("the arm is not brought up"),
        },
        ArmCommand::Home => match at.standing {
            S::Disabled => {
                if let Some(refused) = bus_refusal(at.bus) {
                    Verdict::Refuse(refused)
                } else if at.drive_fault {
                    Refused::because("a drive is in fault: reset it first")
                } else {
                    Verdict::Admit
                }
            }
            S::Homing => Verdict::Moot,
            _ if powered || at.standing == S::Enabling => Refused::because("disable the arm first"),
            S::QuickStopped | S::Resetting | S::Failed => {
                Refused::because("reset the quick stop first")
            }
            _ => Refused::because("the arm is not brought up"),
        },
        ArmCommand::Disable => match at.standing {
            S::QuickStopped | S::Resetting => Refused::because("reset the quick stop first"),
            S::Disabled | S::Enabling | S::Homing | S::Holding | S::Teaching | S::Tracking => {
                Verdict::Admit
            }
            S::Offline | S::BringingUp | S::Failed => Verdict::Moot,
        },
        ArmCommand::Hold | ArmCommand::Teach(_) => {
            if powered {
                Verdict::Admit
            } else {
                Refused::because("the drives are not enabled")
            }
        }
        ArmCommand::RefreshEnabling | ArmCommand::ReleaseEnabling => match at.standing {
            S::Teaching => Verdict::Admit,
            _ => Verdict::Moot,
        },
        ArmCommand::Track(trajectory) => {
            if !powered {
                return Refused::because("the drives are not enabled");
            }
            let period = match at.cycle {
                Some(cycle) if trajectory.period().abs_diff(cycle) > PERIOD_TOLERANCE => {
                    return Refused::because("the trajectory's period is not the control cycle");
                }
                Some(cycle) => cycle,
                None => trajectory.period(),
            };
            let max_step = at.velocity_max * period.as_secs_f64();
            if first_jump(&at.position, &trajectory.first().position, &max_step).is_some() {
                Refused::because("the trajectory does not start at the current pose")
            } else {
                Verdict::Admit
            }
        }
        ArmCommand::SetOverride(_) => match at.standing {
            S::Tracking => Verdict::Admit,
            _ => Verdict::Moot,
        },
        ArmCommand::FaultReset => match at.standing {
            S::QuickStopped | S::Failed => Verdict::Admit,
            _ => Verdict::Moot,
        },
        // Any time the torque it changes is not the one holding the operator's hand: with the
        // arm held in position (holding, teach with the key released) the drive's position
        // loop takes up the step in the feed-forward, unpowered it changes nothing yet. A
        // trajectory keeps the payload it was started with.
        ArmCommand::SetPayload(_) => match at.standing {
            S::Teaching if at.floating => Refused::because(PAYLOAD_WHILE_FLOATING),
            S::Tracking => Refused::because("a trajectory is running: wait for it to end"),
            _ => Verdict::Admit,
        },
    }
}

/// The end of "set payload refused: " while the arm floats in teach mode.
pub const PAYLOAD_WHILE_FLOATING: &str =
    "the arm is floating: let go of the enabling key first, the arm holds and takes it";

/// A payload an arm can carry, or the field at fault: finite, a non-negative mass, its centre
/// of mass within [`PAYLOAD_COM_MAX`] of the tool frame, a symmetric inertia. Whether the
/// joints can hold it is the arm description's to check ([`arm_model::ArmConfig::load`]).
pub fn check_payload(payload: &Payload) -> Result<(), ArmError> {
    let bad = |field, problem| Err(ArmError::Payload { field, problem });
    if !(payload.mass.is_finite() && payload.mass >= 0.0) {
        return bad(
            "mass",
            format!("{} kg: must be finite and non-negative", payload.mass),
        );
    }
    let com = payload.com;
    if !com.iter().all(|c| c.is_finite()) || com.norm() > PAYLOAD_COM_MAX {
        return bad(
            "com",
            format!(
                "[{}, {}, {}] m: must be finite and within {PAYLOAD_COM_MAX} m of the tool frame",
                com.x, com.y, com.z
            ),
        );
    }
    let i = payload.inertia;
    if !i.iter().all(|x| x.is_finite()) || (i - i.transpose()).amax() > 1e-12 * (1.0 + i.amax()) {
        return bad("inertia", "must be finite and symmetric".to_owned());
    }
    Ok(())
}

/// How far a trajectory's period may be from the control cycle and still be streamed at it:
/// the two are the same period computed two ways (a rate in Hz, a `Duration`).
pub const PERIOD_TOLERANCE: Duration = Duration::from_micros(1);

/// The refusal of a request that powers the drives on a bus in state `bus`, if that state
/// forbids power (error-passive or bus-off).
pub fn bus_refusal(bus: BusState) -> Option<Refused> {
    let why = match bus {
        BusState::ErrorActive | BusState::ErrorWarning => return None,
        BusState::BusOff => "the CAN bus is bus-off: wait for it to return to error-active",
        BusState::ErrorPassive => {
            "the CAN bus is error-passive: wait for it to return to error-active"
        }
    };
    Some(Refused {
        why,
        bus: Some(bus),
        joints: JointSet::EMPTY,
    })
}

/// The first joint whose move from `from` to `to` is longer than its `max_step` (rad), if
/// any: a position stream must start within one cycle's step of the position in force, or
/// its first setpoint would be a jump.
pub fn first_jump(from: &Joints, to: &Joints, max_step: &Joints) -> Option<JointIndex> {
    (0..MANFRED_DOF).find(|&j| (to[j] - from[j]).abs() > max_step[j])
}

/// Teach parameters the loop can run with, or the field at fault.
pub fn check_teach_params(params: &TeachParams) -> Result<(), ArmError> {
    if !(0.0..=1.0).contains(&params.friction_compensation) {
        return Err(ArmError::TeachParams {
            field: "friction_compensation",
            problem: format!("must lie in 0..=1, got {}", params.friction_compensation),
        });
    }
    if let Some(j) = params
        .damping
        .iter()
        .position(|d| !(d.is_finite() && *d >= 0.0))
    {
        return Err(ArmError::TeachParams {
            field: "damping",
            problem: format!(
                "q{}: {} is not a non-negative damping in N m s/rad",
                j + 1,
                params.damping[j]
            ),
        });
    }
    if params.enabling_timeout.is_zero() {
        return Err(ArmError::TeachParams {
            field: "enabling_timeout",
            problem: "must be positive".to_owned(),
        });
    }
    Ok(())
}
