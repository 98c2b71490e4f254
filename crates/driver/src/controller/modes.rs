//! The running phase: its modes, the watchdogs over them, and one cycle of each mode (the
//! controlword to every drive, the motion demand if the mode has one, and the mode the next
//! cycle runs), checked against the limits before it is sent.

use std::time::Duration;

use arm_model::{ArmModel, Joints, MANFRED_DOF};
use canopen::cia402::cw;
use canopen::cia402::master::{EnableError, EnableStep, Enabler};

use super::homing::HomingRun;
use super::playback::Playback;
use super::push::{PushSettings, Yield, YieldStep, push_ratio};
use super::receive::Measurements;
use super::teach_speed::{Guarded, ToolSpeedGuard};
use super::{Controller, ControllerOptions, Life, joints_from};
use crate::drive_words::SW_FOLLOWING_ERROR;
use crate::limits::{Demand, DemandMode, SetpointGuard};
use crate::{DriveState, StopReason, TeachParams, TrackProgress, TrackPush};

/// The running phase's modes. One lives inside the controller; the large variant is not
/// boxed so that changing mode never allocates.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)]
pub(super) enum Mode {
    Disabled,
    /// The CiA 402 sequence to Operation Enabled, one canopen `Enabler` per drive; `target`
    /// follows the measured pose of each drive until it is enabled, then stays.
    Enabling {
        target: Joints,
        enablers: [Enabler; MANFRED_DOF],
    },
    Holding {
        hold: Joints,
    },
    /// `hold` is the pose held while the enabling signal is stale; `None` while floating.
    Teaching {
        params: TeachParams,
        enabled_until: Option<Duration>,
        hold: Option<Joints>,
    },
    /// A trajectory played back at the speed override (see `playback`).
    Tracking {
        playback: Playback,
    },
    /// A push took the arm off its trajectory: it gives way (gravity compensation with the
    /// teach damping) until it rests, then holds; the track's request stays in effect.
    Yielding {
        y: Yield,
    },
    QuickStopped {
        reason: StopReason,
    },
    /// After `FaultReset`: every drive to Switch On Disabled.
    Resetting {
        since: Duration,
    },
    /// `Home`: the unreferenced incremental joints in homing mode (see `homing`).
    Homing {
        run: HomingRun,
    },
}

impl Mode {
    pub(super) fn powered(&self) -> bool {
        matches!(
            self,
            Mode::Holding { .. }
                | Mode::Teaching { .. }
                | Mode::Tracking { .. }
                | Mode::Yielding { .. }
        )
    }
}

/// What a mode decides in one cycle.
pub(super) struct Step {
    /// Each drive's controlword.
    pub(super) word: [u16; MANFRED_DOF],
    pub(super) demand: Option<Demand>,
    /// The mode of the next cycle, when it changes.
    pub(super) next: Option<Mode>,
    /// The drives sent homing mode (6) rather than CSP, with no torque offset.
    pub(super) homing: [bool; MANFRED_DOF],
}

impl Step {
    /// `word` to every drive, the mode unchanged.
    pub(super) fn all(word: u16, demand: Option<Demand>) -> Step {
        Step {
            word: [word; MANFRED_DOF],
            demand,
            next: None,
            homing: [false; MANFRED_DOF],
        }
    }

    /// A stop the mode itself decided: every drive quick-stops in this cycle.
    pub(super) fn stop(reason: StopReason) -> Step {
        Step {
            next: Some(Mode::QuickStopped { reason }),
            ..Step::all(cw::QUICK_STOP, None)
        }
    }
}

/// What every mode reads in a cycle, taken before the mode itself is borrowed.
pub(super) struct Inputs<'a> {
    pub(super) now: Duration,
    pub(super) m: Measurements,
    model: &'a ArmModel,
    options: &'a ControllerOptions,
    coulomb: &'a Joints,
    /// Controlword sent last cycle, per drive.
    controlword: [u16; MANFRED_DOF],
    last_position_demand: Option<Joints>,
    push: &'a PushSettings,
}

impl Inputs<'_> {
    fn gravity(&self, q: &Joints) -> Joints {
        self.model.dynamics().gravity_torques(q)
    }

    /// Position mode at `q` with gravity feed-forward.
    fn position_demand(&self, q: Joints, velocity: Joints) -> Demand {
        Demand {
            mode: DemandMode::Position,
            position: q,
            velocity,
            torque: self.gravity(&q),
        }
    }

    fn disabled(&self) -> Step {
        Step::all(cw::DISABLE_VOLTAGE, None)
    }

    fn quick_stopped(&self) -> Step {
        Step::all(cw::QUICK_STOP, None)
    }

    fn resetting(&self, since: Duration) -> Step {
        let m = &self.m;
        let mut step = Step::all(cw::ENABLE_OPERATION, None);
        for ((w, drive), last) in step.word.iter_mut().zip(m.drives).zip(self.controlword) {
            // Fault reset acts on the rising edge of bit 7: alternate with 0.
            *w = match drive {
                DriveState::Fault if last & cw::FAULT_RESET == 0 => cw::FAULT_RESET,
                _ => cw::DISABLE_VOLTAGE,
            };
        }
        match m.first_not(DriveState::SwitchOnDisabled) {
            None => step.next = Some(Mode::Disabled),
            Some(joint) if self.now.saturating_sub(since) > self.options.reset_timeout => {
                step = Step::stop(StopReason::BringUp {
                    step: "fault reset",
                    joint: Some(joint),
                    drive: m.drives[joint],
                });
            }
            Some(_) => {}
        }
        step
    }

    fn enabling(&self, target: &mut Joints, enablers: &mut [Enabler; MANFRED_DOF]) -> Step {
        let m = &self.m;
        let mut word = [cw::ENABLE_OPERATION; MANFRED_DOF];
        let mut stuck = None;
        let mut all_enabled = true;
        for (j, enabler) in enablers.iter_mut().enumerate() {
            if m.drives[j] != DriveState::OperationEnabled {
                target[j] = m.position[j];
            }
            let statusword = m.fresh[j].then_some(m.statusword[j]);
            word[j] = match enabler.step(statusword, self.now) {
                Ok(EnableStep::Send(w)) => {
                    all_enabled = false;
                    w
                }
                Ok(EnableStep::Wait) => {
                    all_enabled = false;
                    cw::DISABLE_VOLTAGE
                }
                Ok(EnableStep::Done) => cw::ENABLE_OPERATION,
                Err(EnableError::Stuck { .. } | EnableError::Sdo { .. }) => {
                    all_enabled = false;
                    stuck.get_or_insert(j);
                    cw::DISABLE_VOLTAGE
                }
            };
        }
        let target = *target;
        let fault = m.drives.iter().position(|&d| d == DriveState::Fault);
        if let Some(joint) = fault {
            // A drive that faults while being enabled stops everything; the enabler would
            // reset it, but a fault needs the operator's reset.
            Step::stop(StopReason::DriveFault {
                joint,
                code: m.error_code[joint],
                meaning: canopen::emcy::meaning(m.error_code[joint]),
            })
        } else if let Some(joint) = stuck {
            Step::stop(StopReason::BringUp {
                step: "enable (CiA 402 power state machine)",
                joint: Some(joint),
                drive: m.drives[joint],
            })
        } else {
            Step {
                word,
                demand: Some(self.position_demand(target, Joints::zeros())),
                next: all_enabled.then_some(Mode::Holding { hold: target }),
                homing: [false; MANFRED_DOF],
            }
        }
    }

    fn holding(&self, hold: Joints) -> Step {
        let demand = self.position_demand(hold, Joints::zeros());
        Step::all(cw::ENABLE_OPERATION, Some(demand))
    }

    fn teaching(
        &self,
        params: &TeachParams,
        enabled_until: Option<Duration>,
        hold: &mut Option<Joints>,
        tool_speed: &mut ToolSpeedGuard,
    ) -> Step {
        let m = &self.m;
        let floating = enabled_until.is_some_and(|t| self.now < t);
        if !floating {
            tool_speed.reset();
        }
        let demand = match (floating, *hold) {
            (true, _) => {
                *hold = None;
                let resist = match tool_speed.check(self.now, self.model, &m.position, &m.velocity)
                {
                    Guarded::Resist(tau) => tau,
                    Guarded::Stop(reason) => return Step::stop(reason),
                };
                let mut demand = self.floating(params);
                demand.torque += resist;
                demand
            }
            (false, Some(q)) => self.position_demand(q, Joints::zeros()),
            (false, None) => {
                // The enabling signal just went stale: hold where the arm is.
                *hold = Some(m.position);
                self.position_demand(m.position, Joints::zeros())
            }
        };
        Step::all(cw::ENABLE_OPERATION, Some(demand))
    }

    /// Gravity compensation with `params`' damping and friction compensation: the arm
    /// floats (teach) or gives way (a push during tracking).
    fn floating(&self, params: &TeachParams) -> Demand {
        let m = &self.m;
        let smoothing = self.options.friction_smoothing;
        let qd = m.velocity;
        let friction = joints_from(|i| {
            params.friction_compensation * self.coulomb[i] * (qd[i] / smoothing).tanh()
        });
        let tau = self.gravity(&m.position) - params.damping.component_mul(&qd) + friction;
        Demand {
            mode: DemandMode::Torque,
            position: m.position,
            velocity: Joints::zeros(),
            torque: tau,
        }
    }

    /// Whether a push has lasted its `[push] time` by this cycle: the momentum observer's
    /// estimate, taken on fresh measurements, above a joint's threshold for all of that time.
    /// The highest such sustained estimate goes into the track's progress.
    fn pushed(&self, playback: &mut Playback, track: &mut Option<TrackProgress>) -> bool {
        if !self.push.enabled {
            return false;
        }
        let Some(external) = playback
            .observer
            .update(self.now, self.model, &self.m, self.push)
        else {
            return false;
        };
        let ratio = push_ratio(&external, self.push);
        let Some(sustained) = playback.sustained.update(self.now, ratio, self.push.time) else {
            return false;
        };
        if let Some(track) = track {
            track.push_estimate_peak = track.push_estimate_peak.max(sustained);
        }
        sustained > 1.0
    }

    /// One cycle of giving way to a push; ends in hold, the track marked yielded.
    /// Giving way to a push is hand guiding: the teach mode's tool-speed guard holds here too.
    fn yielding(
        &self,
        y: &mut Yield,
        track: &mut Option<TrackProgress>,
        tool_speed: &mut ToolSpeedGuard,
    ) -> Step {
        let resist =
            match tool_speed.check(self.now, self.model, &self.m.position, &self.m.velocity) {
                Guarded::Resist(tau) => tau,
                Guarded::Stop(reason) => return Step::stop(reason),
            };
        match y.step(self.now, self.model, &self.m, self.push) {
            YieldStep::Give => {
                let mut demand = self.floating(&self.push.params);
                demand.torque += resist;
                Step::all(cw::ENABLE_OPERATION, Some(demand))
            }
            YieldStep::Hold => {
                tool_speed.reset();
                if let Some(track) = track {
                    track.push = TrackPush::Yielded;
                }
                let hold = self.m.position;
                Step {
                    next: Some(Mode::Holding { hold }),
                    ..Step::all(
                        cw::ENABLE_OPERATION,
                        Some(self.position_demand(hold, Joints::zeros())),
                    )
                }
            }
            YieldStep::Stop(reason) => Step::stop(reason),
        }
    }

    fn tracking(&self, playback: &mut Playback, track: &mut Option<TrackProgress>) -> Step {
        if self.pushed(playback, track) {
            if let Some(track) = track {
                track.push = TrackPush::Yielding;
            }
            return Step {
                next: Some(Mode::Yielding {
                    y: Yield {
                        since: self.now,
                        rest_since: None,
                    },
                }),
                ..Step::all(cw::ENABLE_OPERATION, Some(self.floating(&self.push.params)))
            };
        }
        match playback.advance() {
            Some(p) => {
                if let Some(track) = track {
                    track.index = p.index;
                    track.rate = playback.rate();
                }
                Step {
                    next: p.done.then_some(Mode::Holding { hold: p.position }),
                    ..Step::all(
                        cw::ENABLE_OPERATION,
                        Some(self.position_demand(p.position, p.velocity)),
                    )
                }
            }
            None => Step {
                next: Some(Mode::Holding {
                    hold: self.last_position_demand.unwrap_or(self.m.position),
                }),
                ..Step::all(cw::ENABLE_OPERATION, None)
            },
        }
    }
}

impl Controller {
    fn watchdogs(&mut self, now: Duration) {
        let stale = self.process_data.end_cycle();
        let Life::Running(mode) = &self.life else {
            return;
        };
        if matches!(mode, Mode::QuickStopped { .. }) {
            return;
        }
        let powered = mode.powered();
        let moving = powered || matches!(mode, Mode::Enabling { .. });
        let floating = matches!(
            mode,
            Mode::Teaching { hold: None, .. } | Mode::Yielding { .. }
        );
        if let Some(r) = self.heartbeat.check(now) {
            self.raise(r);
        }
        if let Some(r) = stale {
            self.raise(r);
        }
        let m = self.measured;
        if powered {
            for joint in 0..MANFRED_DOF {
                match m.drives[joint] {
                    DriveState::OperationEnabled => {}
                    DriveState::Fault | DriveState::FaultReactionActive => {
                        self.raise(StopReason::DriveFault {
                            joint,
                            code: m.error_code[joint],
                            meaning: canopen::emcy::meaning(m.error_code[joint]),
                        })
                    }
                    drive => self.raise(StopReason::DriveDisabled { joint, drive }),
                }
            }
        }
        if moving && m.fresh.iter().all(|&f| f) {
            let flags = m.statusword.map(|sw| sw & SW_FOLLOWING_ERROR != 0);
            let following = self.following.check(&m.position, &flags);
            let motion = self.motion.check(&m.position, &m.velocity, floating);
            if let Some(r) = following.or(motion) {
                self.raise(r);
            }
        }
    }

    /// One cycle of the running phase: watchdogs, the mode, the limits, then SYNC and RPDOs.
    pub(super) fn run_cycle(&mut self, now: Duration) {
        self.watchdogs(now);
        if let Some(reason) = self.alarm.take() {
            self.quick_stop(reason);
        }
        let demand = self.mode_step(now);
        let checked = match demand {
            Some(d) => match self.limits.check(d, &self.measured.position) {
                Ok(d) => Some(d),
                Err(v) => {
                    self.quick_stop(StopReason::LimitViolation {
                        joint: v.joint,
                        what: v.what,
                        value: v.value,
                        limit: v.limit,
                    });
                    self.mode_step(now)
                }
            },
            None => None,
        };
        self.send_cycle(checked);
    }

    fn quick_stop(&mut self, reason: StopReason) {
        if let Life::Running(Mode::QuickStopped { .. }) = self.life {
            return;
        }
        self.set_mode(Mode::QuickStopped { reason });
        self.limits.restart();
    }

    /// Advances the mode by one cycle: sets each drive's controlword and returns the motion
    /// demand, if the mode has one.
    fn mode_step(&mut self, now: Duration) -> Option<Demand> {
        let inputs = Inputs {
            now,
            m: self.measured,
            model: &self.model,
            options: &self.options,
            coulomb: &self.coulomb,
            controlword: self.controlword,
            last_position_demand: self.last_position_demand,
            push: &self.push,
        };
        let Life::Running(mode) = &mut self.life else {
            return None;
        };
        let step = match mode {
            Mode::Disabled => inputs.disabled(),
            Mode::QuickStopped { .. } => inputs.quick_stopped(),
            Mode::Resetting { since } => inputs.resetting(*since),
            Mode::Enabling { target, enablers } => inputs.enabling(target, enablers),
            Mode::Holding { hold } => inputs.holding(*hold),
            Mode::Teaching {
                params,
                enabled_until,
                hold,
            } => inputs.teaching(params, *enabled_until, hold, &mut self.tool_speed),
            Mode::Tracking { playback } => {
                // A yield starts with a clean record of the tool's speed.
                self.tool_speed.reset();
                inputs.tracking(playback, &mut self.state.track)
            }
            Mode::Yielding { y } => inputs.yielding(y, &mut self.state.track, &mut self.tool_speed),
            Mode::Homing { run } => {
                let step = inputs.homing(run);
                if matches!(step.next, Some(Mode::Disabled)) {
                    for (j, referenced) in self.state.referenced.iter_mut().enumerate() {
                        *referenced |= run.homes(j);
                    }
                }
                step
            }
        };
        if let Some(n) = step.next {
            *mode = n;
        }
        self.controlword_next = step.word;
        self.homing_mode = step.homing;
        step.demand
    }
}
