//! `FakeArm`: an ideal arm for unit tests of the `Arm` trait's users (the pendant, the planner's
//! replay). It obeys every request at once, tracks setpoints exactly and floats in teach mode
//! only while the enabling signal is fresh, like the real backend; it has no bus and no
//! dynamics. Time moves only when the test calls [`FakeArm::step`]. Its bus state is whatever
//! the test sets with [`FakeArm::set_bus_state`], and it reacts to it as the controller does.

use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use arm_model::{ArmModel, Dynamics, Joints, MANFRED_DOF};

use crate::admission::{self, Situation, Standing, Verdict};
use crate::{
    Arm, ArmCommand, ArmError, ArmState, BusState, DriveState, JointSet, Phase, Refusal, RequestId,
    StopReason, TeachParams, TrackProgress, Trajectory,
};

#[derive(Debug)]
struct Inner {
    state: ArmState,
    teach: Option<TeachParams>,
    enabled_until: Duration,
    trajectory: Option<Trajectory>,
    /// Trajectory time played so far, s (the override scales it).
    track_time: f64,
    /// The override in force (the fake changes it at once).
    rate: f64,
    hand_velocity: Joints,
    requests: Vec<ArmCommand>,
    /// The id given to the last request.
    last_id: RequestId,
    /// Quick-stopped before being brought up (the controller's failed bring-up): a reset
    /// returns to offline, not to disabled.
    failed: bool,
    /// The joints with incremental encoders: unreferenced after each bring-up until homed.
    incremental: JointSet,
    /// The model's dynamics with the payload in effect, for the gravity torque it publishes.
    dynamics: Dynamics<MANFRED_DOF>,
}

/// An ideal, bus-less [`Arm`] for unit tests: requests act at once, inside
/// [`Arm::request`], and time moves only in [`FakeArm::step`]. It admits and refuses by
/// [`admission`], as the CANopen controller does (a trajectory's start within each joint's
/// `velocity_max * period` of the pose, `Enable` on a degraded bus, a quick stop before
/// bring-up reset to offline). It has no control cycle, so no trajectory period is wrong.
#[derive(Debug)]
pub struct FakeArm {
    model: ArmModel,
    inner: Mutex<Inner>,
}

impl FakeArm {
    /// An arm at rest at `position`, offline until brought up.
    pub fn new(model: ArmModel, position: Joints) -> FakeArm {
        let mut state = ArmState {
            position,
            setpoint: position,
            payload: model.dynamics().payload().copied().unwrap_or_default(),
            ..ArmState::default()
        };
        state.tool = model.tool_pose(&position);
        let dynamics = model.dynamics().clone();
        FakeArm {
            model,
            inner: Mutex::new(Inner {
                state,
                teach: None,
                enabled_until: Duration::ZERO,
                trajectory: None,
                track_time: 0.0,
                rate: 1.0,
                hand_velocity: Joints::zeros(),
                requests: Vec::new(),
                last_id: RequestId::default(),
                failed: false,
                incremental: JointSet::EMPTY,
                dynamics,
            }),
        }
    }

    /// The same arm with incremental encoders on `joints`: after bring-up they are not
    /// referenced, and `Enable` is refused, until [`ArmCommand::Home`]. By default every
    /// joint has an absolute encoder.
    pub fn with_incremental(self, joints: JointSet) -> FakeArm {
        self.lock().incremental = joints;
        self
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A test that panicked while holding the lock has already failed; the state is still
        // a valid snapshot, so keep going rather than poisoning every later test step.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Every request received so far, in order.
    pub fn requests(&self) -> Vec<ArmCommand> {
        self.lock().requests.clone()
    }

    /// The joint velocity a hand imposes while the arm floats in teach mode (rad/s).
    pub fn set_hand_velocity(&self, velocity: Joints) {
        self.lock().hand_velocity = velocity;
    }

    /// Sets the bus state the fake publishes, with the reaction [`BusState`]'s policy asks
    /// for; an arm already stopped keeps its first reason.
    pub fn set_bus_state(&self, bus: BusState) {
        let mut guard = self.lock();
        let state = &mut guard.state;
        state.bus = bus;
        let stop = match bus {
            BusState::ErrorActive | BusState::ErrorWarning => None,
            BusState::ErrorPassive => powered(state).then_some(StopReason::BusErrorPassive),
            BusState::BusOff => (state.phase != Phase::Offline).then_some(StopReason::BusOff),
        };
        if let Some(reason) = stop
            && !matches!(state.phase, Phase::QuickStopped { .. })
        {
            state.phase = Phase::QuickStopped { reason };
            state.drives = [DriveState::QuickStopActive; MANFRED_DOF];
        }
    }

    /// A person pushes the tool to the pose `to` while the arm tracks: as the controller's
    /// yield (the `[push]` table of the arm description), the track ends as
    /// [`crate::TrackPush::Yielded`] and the arm holds at `to`. Returns whether the arm was
    /// tracking (else nothing changes).
    pub fn push(&self, to: Joints) -> bool {
        let mut guard = self.lock();
        let inner = &mut *guard;
        if inner.state.phase != Phase::Tracking {
            return false;
        }
        if let Some(track) = &mut inner.state.track {
            track.push = crate::TrackPush::Yielded;
        }
        inner.trajectory = None;
        inner.state.phase = Phase::Holding;
        inner.state.position = to;
        inner.state.setpoint = to;
        inner.state.velocity = Joints::zeros();
        inner.state.tool = self.model.tool_pose(&to);
        true
    }

    /// Advance the fake's time by `dt` and move the arm accordingly.
    pub fn step(&self, dt: Duration) {
        let mut guard = self.lock();
        let inner = &mut *guard;
        let now = inner.state.time + dt;
        inner.state.time = now;
        inner.state.velocity = Joints::zeros();
        match inner.state.phase {
            Phase::Teaching { .. } => {
                let floating = now < inner.enabled_until;
                inner.state.phase = Phase::Teaching { floating };
                if floating {
                    let v = inner.hand_velocity;
                    inner.state.position += v * dt.as_secs_f64();
                    inner.state.velocity = v;
                }
                inner.state.setpoint = inner.dynamics.gravity_torques(&inner.state.position);
            }
            Phase::Tracking => {
                if let Some(trajectory) = &inner.trajectory {
                    inner.track_time += dt.as_secs_f64() * inner.rate;
                    let steps = inner.track_time / trajectory.period().as_secs_f64().max(1e-9);
                    // The setpoint due now (a hair of slack against rounding at rate 1).
                    let index =
                        ((steps + 1e-6).floor().max(0.0) as usize).min(trajectory.len() - 1);
                    let point = trajectory.points()[index];
                    inner.state.position = point.position;
                    inner.state.velocity = point.velocity * inner.rate;
                    inner.state.setpoint = point.position;
                    let mut progress = TrackProgress::new(
                        inner.state.track.map(|p| p.request).unwrap_or_default(),
                        index,
                        trajectory.len(),
                    );
                    progress.rate = inner.rate;
                    inner.state.track = Some(progress);
                    if progress.done() {
                        inner.state.phase = Phase::Holding;
                        inner.state.velocity = Joints::zeros();
                    }
                }
            }
            _ => {}
        }
        inner.state.tool = self.model.tool_pose(&inner.state.position);
    }
}

impl Inner {
    /// The fake's standing for the admission policy: it is never bringing up, enabling or
    /// resetting (each happens at once), and a stop before bring-up is a failed bring-up.
    fn standing(&self) -> Standing {
        match self.state.phase {
            Phase::Offline => Standing::Offline,
            Phase::BringingUp { .. } => Standing::BringingUp,
            Phase::Disabled => Standing::Disabled,
            Phase::Holding => Standing::Holding,
            Phase::Teaching { .. } => Standing::Teaching,
            Phase::Tracking => Standing::Tracking,
            Phase::QuickStopped { .. } if self.failed => Standing::Failed,
            Phase::QuickStopped { .. } => Standing::QuickStopped,
        }
    }

    /// Carries out an admitted request at once.
    fn carry_out(&mut self, command: ArmCommand, id: RequestId) {
        let state = &mut self.state;
        match command {
            ArmCommand::BringUp => {
                self.failed = false;
                state.phase = Phase::Disabled;
                state.drives = [DriveState::SwitchOnDisabled; MANFRED_DOF];
                state.referenced = std::array::from_fn(|j| !self.incremental.contains(j));
            }
            ArmCommand::Home => {
                // Homing on the current position: every joint referenced where it stands.
                state.referenced = [true; MANFRED_DOF];
            }
            ArmCommand::Enable => {
                state.phase = Phase::Holding;
                state.setpoint = state.position;
                state.drives = [DriveState::OperationEnabled; MANFRED_DOF];
            }
            ArmCommand::Disable => {
                state.phase = Phase::Disabled;
                state.drives = [DriveState::SwitchOnDisabled; MANFRED_DOF];
            }
            ArmCommand::Hold => {
                state.phase = Phase::Holding;
                state.setpoint = state.position;
            }
            ArmCommand::Teach(params) => {
                state.phase = Phase::Teaching { floating: false };
                self.teach = Some(params);
            }
            ArmCommand::RefreshEnabling => {
                if let Some(params) = &self.teach {
                    self.enabled_until = state.time.saturating_add(params.enabling_timeout);
                }
            }
            ArmCommand::ReleaseEnabling => self.enabled_until = state.time,
            ArmCommand::Track(trajectory) => {
                state.phase = Phase::Tracking;
                state.track = Some(TrackProgress::new(id, 0, trajectory.len()));
                self.track_time = 0.0;
                self.rate = 1.0;
                self.trajectory = Some(trajectory);
            }
            ArmCommand::SetOverride(rate) => {
                self.rate = rate;
                if let Some(track) = &mut state.track {
                    track.rate = rate;
                }
            }
            ArmCommand::QuickStop => {
                // As the controller: a stop before bring-up is a failed bring-up, whose
                // drives were never heard.
                if state.phase == Phase::Offline {
                    self.failed = true;
                } else {
                    state.drives = [DriveState::QuickStopActive; MANFRED_DOF];
                }
                state.phase = Phase::QuickStopped {
                    reason: StopReason::Requested,
                };
            }
            ArmCommand::SetPayload(payload) => {
                // `admission::check` took every payload the dynamics would refuse.
                if self.dynamics.set_payload(Some(payload)).is_ok() {
                    state.payload = payload;
                }
            }
            ArmCommand::FaultReset => {
                if self.failed {
                    self.failed = false;
                    state.phase = Phase::Offline;
                } else {
                    state.phase = Phase::Disabled;
                    state.drives = [DriveState::SwitchOnDisabled; MANFRED_DOF];
                }
            }
        }
    }
}

fn powered(state: &ArmState) -> bool {
    matches!(
        state.phase,
        Phase::Holding | Phase::Teaching { .. } | Phase::Tracking
    )
}

impl Arm for FakeArm {
    fn state(&self) -> ArmState {
        self.lock().state
    }

    fn request(&self, command: ArmCommand) -> Result<RequestId, ArmError> {
        let mut guard = self.lock();
        admission::check(&command, guard.state.bus)?;
        let inner = &mut *guard;
        inner.last_id = inner.last_id.next();
        let id = inner.last_id;
        inner.requests.push(command.clone());
        let limits = self.model.limits();
        let situation = Situation {
            standing: inner.standing(),
            bus: inner.state.bus,
            drive_fault: false,
            cycle: None,
            position: inner.state.position,
            velocity_max: Joints::from_fn(|j, _| limits[j].velocity),
            unreferenced: JointSet::where_flag(&inner.state.referenced, false),
            floating: inner.state.phase == Phase::Teaching { floating: true },
        };
        match admission::admit(&command, &situation) {
            Verdict::Moot => {}
            Verdict::Refuse(refused) => {
                inner.state.last_refusal = Some(Refusal {
                    at: inner.state.time,
                    request: id,
                    command: admission::name(&command),
                    why: refused.why,
                    bus: refused.bus,
                    joints: refused.joints,
                });
            }
            Verdict::Admit => {
                if !matches!(
                    command,
                    ArmCommand::RefreshEnabling
                        | ArmCommand::ReleaseEnabling
                        | ArmCommand::SetOverride(_)
                ) {
                    inner.state.request = Some(id);
                }
                inner.carry_out(command, id);
            }
        }
        Ok(id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TrajectoryPoint;

    fn fake() -> FakeArm {
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arm/manfred.urdf");
        let model = ArmModel::from_urdf_file(urdf, "tool0").unwrap();
        FakeArm::new(
            model,
            Joints::from_column_slice(&[0.0, -1.2, 1.5, -1.9, -1.57, 0.0]),
        )
    }

    const DT: Duration = Duration::from_millis(4);

    #[test]
    fn teach_floats_only_while_enabling_is_fresh() {
        let arm = fake();
        arm.bring_up().unwrap();
        arm.enable().unwrap();
        arm.teach(TeachParams::default()).unwrap();
        arm.set_hand_velocity(Joints::from_element(0.1));
        let q0 = arm.state().position;
        arm.step(DT);
        assert_eq!(arm.state().position, q0, "moved without the enabling key");
        arm.refresh_enabling().unwrap();
        for _ in 0..25 {
            arm.step(DT);
        }
        let moved = arm.state().position - q0;
        assert!((moved[0] - 0.1 * 0.1).abs() < 1e-9, "moved {moved}");
        assert_eq!(arm.state().phase, Phase::Teaching { floating: true });
        for _ in 0..100 {
            arm.step(DT);
        }
        assert_eq!(arm.state().phase, Phase::Teaching { floating: false });
        // Any enabling timeout, even one no clock reaches, is accepted without overflow.
        arm.teach(TeachParams {
            enabling_timeout: Duration::MAX,
            ..TeachParams::default()
        })
        .unwrap();
        arm.refresh_enabling().unwrap();
        arm.step(DT);
        assert_eq!(arm.state().phase, Phase::Teaching { floating: true });
    }

    #[test]
    fn track_refuses_a_jump_and_follows_a_continuous_start() {
        let arm = fake();
        arm.bring_up().unwrap();
        arm.enable().unwrap();
        let q0 = arm.state().position;
        let far = Trajectory::new(
            DT,
            vec![TrajectoryPoint {
                position: q0 + Joints::from_element(0.5),
                velocity: Joints::zeros(),
            }],
        )
        .unwrap();
        arm.track(far).unwrap();
        assert_eq!(arm.state().phase, Phase::Holding);
        assert_eq!(arm.state().last_refusal.map(|r| r.command), Some("track"));

        let points = (0..=50)
            .map(|i| TrajectoryPoint {
                position: q0 + Joints::from_element(0.001 * i as f64),
                velocity: Joints::from_element(0.25),
            })
            .collect();
        arm.track(Trajectory::new(DT, points).unwrap()).unwrap();
        for _ in 0..60 {
            arm.step(DT);
        }
        let s = arm.state();
        assert_eq!(s.phase, Phase::Holding);
        assert!(s.track.unwrap().done());
        assert!((s.position[3] - (q0[3] + 0.05)).abs() < 1e-12);
    }

    #[test]
    fn a_degraded_bus_stops_a_powered_arm_and_refuses_enable() {
        let arm = fake();
        arm.bring_up().unwrap();
        arm.set_bus_state(BusState::ErrorWarning);
        arm.enable().unwrap();
        assert_eq!(arm.state().phase, Phase::Holding, "a warning stops nothing");
        assert_eq!(arm.state().bus, BusState::ErrorWarning);
        arm.set_bus_state(BusState::ErrorPassive);
        assert_eq!(
            arm.state().phase,
            Phase::QuickStopped {
                reason: StopReason::BusErrorPassive
            }
        );
        arm.fault_reset().unwrap();
        assert_eq!(arm.state().phase, Phase::Disabled);
        assert!(matches!(
            arm.enable(),
            Err(ArmError::BusDegraded {
                request: "enable",
                state: BusState::ErrorPassive
            })
        ));
        arm.set_bus_state(BusState::ErrorActive);
        arm.enable().unwrap();
        assert_eq!(arm.state().phase, Phase::Holding);
        // Bus-off stops a disabled arm too; the first reason stays.
        arm.disable().unwrap();
        arm.set_bus_state(BusState::BusOff);
        let off = Phase::QuickStopped {
            reason: StopReason::BusOff,
        };
        assert_eq!(arm.state().phase, off);
        arm.set_bus_state(BusState::ErrorPassive);
        assert_eq!(arm.state().phase, off);
    }

    #[test]
    fn quick_stop_is_always_accepted_and_needs_a_reset() {
        let arm = fake();
        // Before bring-up, as the controller: the stop is a failed bring-up, and the reset
        // goes back offline.
        arm.quick_stop().unwrap();
        assert_eq!(arm.state().phase, STOPPED);
        assert_eq!(arm.state().drives, [DriveState::Offline; MANFRED_DOF]);
        arm.enable().unwrap();
        assert_eq!(arm.state().phase, STOPPED);
        let refusal = arm.state().last_refusal.unwrap();
        assert_eq!(
            (refusal.command, refusal.why),
            ("enable", "reset the quick stop first")
        );
        arm.fault_reset().unwrap();
        assert_eq!(arm.state().phase, Phase::Offline);
        // Brought up, the reset leaves the arm disabled.
        arm.bring_up().unwrap();
        arm.quick_stop().unwrap();
        assert_eq!(arm.state().phase, STOPPED);
        arm.disable().unwrap();
        assert_eq!(arm.state().last_refusal.unwrap().command, "disable");
        arm.fault_reset().unwrap();
        assert_eq!(arm.state().phase, Phase::Disabled);
    }

    struct FakeRig(FakeArm);

    impl crate::conformance::Rig for FakeRig {
        fn arm(&self) -> &dyn Arm {
            &self.0
        }
        fn cycle(&mut self) {
            self.0.step(DT);
        }
        fn period(&self) -> Duration {
            DT
        }
    }

    #[test]
    fn the_fake_passes_the_arm_suite() {
        let incremental = JointSet::EMPTY.with(1).with(4);
        crate::conformance::run_all(&mut || {
            Box::new(FakeRig(fake().with_incremental(incremental)))
        })
        .unwrap();
    }

    const STOPPED: Phase = Phase::QuickStopped {
        reason: StopReason::Requested,
    };

    #[test]
    fn teach_parameters_are_checked_as_the_controller_checks_them() {
        let arm = fake();
        arm.bring_up().unwrap();
        arm.enable().unwrap();
        let mut damping = TeachParams::default();
        damping.damping[3] = -0.1;
        let zero = TeachParams {
            enabling_timeout: Duration::ZERO,
            ..TeachParams::default()
        };
        for (params, field) in [(damping, "damping"), (zero, "enabling_timeout")] {
            match arm.teach(params) {
                Err(ArmError::TeachParams { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        assert_eq!(arm.state().phase, Phase::Holding);
        assert_eq!(arm.requests(), [ArmCommand::BringUp, ArmCommand::Enable]);
    }

    #[test]
    fn a_trajectory_start_is_held_to_each_joints_own_step() {
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arm/manfred.urdf");
        let model = ArmModel::from_urdf_file(urdf, "tool0").unwrap();
        let mut limits = *model.limits();
        limits[0].velocity = 1.0; // 0.004 rad per 4 ms cycle; the others pi rad/s, 0.0126 rad
        let arm = FakeArm::new(model.with_limits(limits).unwrap(), Joints::zeros());
        arm.bring_up().unwrap();
        arm.enable().unwrap();
        let start = |j: usize, step: f64| {
            let mut q = Joints::zeros();
            q[j] = step;
            let p = TrajectoryPoint {
                position: q,
                velocity: Joints::zeros(),
            };
            Trajectory::new(DT, vec![p, p]).unwrap()
        };
        arm.track(start(0, 0.008)).unwrap();
        assert_eq!(arm.state().phase, Phase::Holding);
        assert_eq!(arm.state().last_refusal.unwrap().command, "track");
        // 0.008 rad on q2 is within its own step (the slowest joint's would refuse it).
        arm.track(start(1, 0.008)).unwrap();
        assert_eq!(arm.state().phase, Phase::Tracking);
    }
}
