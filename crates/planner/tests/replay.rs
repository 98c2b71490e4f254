//! From a plan to the arm: IK and timing of a learned path, streamed into the `FakeArm` on
//! simulated time and into the simulated arm over the in-process CAN bus on the wall clock.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

use std::path::PathBuf;
use std::time::Duration;

use arm_model::{ArmConfig, ArmCoordinates, ArmModel, Joints};
use arm_stack::ArmStack;
use driver::{
    Arm, ArmCommand, ArmError, ArmState, FakeArm, Phase, RequestId, StopReason, TrackProgress,
    Trajectory, TrajectoryPoint, wait_until,
};
use planner::{
    Environment, Pacer, StreamError, TimingLimits, WallPacer, plan_task, stream,
    trajectory_from_path,
};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn config() -> ArmConfig {
    ArmConfig::load(root().join("config/arm/manfred.toml")).unwrap()
}

const PERIOD: Duration = Duration::from_millis(4);

/// Steps the fake arm by the time streaming waits.
struct FakePacer<'a> {
    arm: &'a FakeArm,
    /// Quick-stop the arm once its time passes this.
    stop_at: Option<Duration>,
}

impl Pacer for FakePacer<'_> {
    fn now(&self) -> Duration {
        self.arm.state().time
    }
    fn pause(&mut self, dt: Duration) {
        self.arm.step(dt);
        if let Some(t) = self.stop_at
            && self.arm.state().time >= t
        {
            self.arm.quick_stop().unwrap();
            self.stop_at = None;
        }
    }
}

/// The default task's plain FM² path from the tool's position at `q`, IK'd and timed.
fn default_task_trajectory(model: &ArmModel, q: &Joints, speed: f64) -> (Trajectory, Vec<f64>) {
    let task = planner::Task::load(&root().join("config/tasks/default.toml")).unwrap();
    let env = Environment::from_task(&task).unwrap();
    let plan = plan_task(&task, &env).unwrap();
    let columns: Vec<String> = task.space.axes().iter().map(|a| a.name.clone()).collect();
    let space = ArmCoordinates::new(model, &columns, q).unwrap();
    let start = space.to_space(q);
    let path = plan.path_from(&start, &task.path).unwrap();
    let limits = TimingLimits::from_config(&config()).unwrap();
    let traj = trajectory_from_path(model, &task.space, &path, q, &limits, PERIOD, speed).unwrap();
    (traj, plan.goal().to_vec())
}

fn holding_fake() -> (FakeArm, ArmModel, Joints) {
    let config = config();
    let model = ArmModel::from_config(&config).unwrap();
    let home = config.home_position().unwrap();
    let arm = FakeArm::new(model.clone(), home);
    arm.bring_up().unwrap();
    arm.enable().unwrap();
    (arm, model, home)
}

#[test]
fn a_learned_path_streams_into_the_fake_arm_to_its_end() {
    let (arm, model, home) = holding_fake();
    let (traj, goal) = default_task_trajectory(&model, &home, 1.0);
    let last = traj.last().position;
    let len = traj.len();
    let expected = traj.duration();
    let mut seen: Vec<TrackProgress> = Vec::new();
    let mut pacer = FakePacer {
        arm: &arm,
        stop_at: None,
    };
    let report = stream(&arm, traj, &mut pacer, PERIOD, &mut |p, _| seen.push(p)).unwrap();
    assert_eq!(report.last.phase, Phase::Holding);
    assert_eq!(report.last.position, last);
    // The fake tracks exactly: one poll per setpoint, the duration the trajectory's own.
    assert!(
        report.duration >= expected && report.duration <= expected + 2 * PERIOD,
        "{:?} vs {expected:?}",
        report.duration
    );
    assert_eq!(report.max_following_error, 0.0);
    assert!(
        seen.len() > len / 2,
        "{} progress reports for {len}",
        seen.len()
    );
    assert!(seen.windows(2).all(|w| w[0].index < w[1].index));
    assert!(seen.last().unwrap().done());
    // The tool ends at the plan's goal (x, z), within the descent's tolerance.
    let tool = report.last.tool.translation.vector;
    let miss = (tool.x - goal[0]).hypot(tool.z - goal[1]);
    assert!(miss < 3e-3, "the tool ends {miss} m from the goal");
}

#[test]
fn a_quick_stop_while_streaming_is_named() {
    let (arm, model, home) = holding_fake();
    let (traj, _) = default_task_trajectory(&model, &home, 1.0);
    let mut pacer = FakePacer {
        arm: &arm,
        stop_at: Some(Duration::from_millis(200)),
    };
    let err = stream(&arm, traj, &mut pacer, PERIOD, &mut |_, _| {}).unwrap_err();
    match err {
        StreamError::Stopped { reason, index, len } => {
            assert_eq!(reason, StopReason::Requested);
            assert!(index > 10 && index < len, "{index} of {len}");
        }
        other => panic!("{other}"),
    }
}

#[test]
fn a_trajectory_away_from_the_arm_is_refused_and_a_disabled_arm_is_not_streamed() {
    let (arm, _, home) = holding_fake();
    let far = TrajectoryPoint {
        position: home + Joints::from_element(0.5),
        velocity: Joints::zeros(),
    };
    let traj = Trajectory::new(PERIOD, vec![far; 10]).unwrap();
    let mut pacer = FakePacer {
        arm: &arm,
        stop_at: None,
    };
    let err = stream(&arm, traj.clone(), &mut pacer, PERIOD, &mut |_, _| {}).unwrap_err();
    assert!(
        matches!(err, StreamError::Refused { why } if why.contains("current pose")),
        "{err}"
    );
    arm.disable().unwrap();
    let err = stream(&arm, traj, &mut pacer, PERIOD, &mut |_, _| {}).unwrap_err();
    assert_eq!(
        err.to_string(),
        "the arm must be holding its pose to start a replay; it is disabled"
    );
}

/// A `FakeArm` whose control loop takes requests at its next cycle, as the real one does
/// (the fake itself obeys at once): until then its state is the one before the request.
struct NextCycleArm {
    inner: FakeArm,
    queued: std::sync::Mutex<Vec<ArmCommand>>,
}

impl Arm for NextCycleArm {
    fn state(&self) -> ArmState {
        self.inner.state()
    }
    /// The id the fake will give the request when the next cycle hands it over (it numbers
    /// requests from 1 in the order it gets them).
    fn request(&self, command: ArmCommand) -> Result<RequestId, ArmError> {
        let mut queued = self.queued.lock().unwrap();
        queued.push(command);
        Ok(RequestId(
            (self.inner.requests().len() + queued.len()) as u64,
        ))
    }
}

/// One cycle per pause: hand the queued requests to the fake, then step it.
struct NextCyclePacer<'a>(&'a NextCycleArm);

impl Pacer for NextCyclePacer<'_> {
    fn now(&self) -> Duration {
        self.0.inner.state().time
    }
    fn pause(&mut self, dt: Duration) {
        for command in self.0.queued.lock().unwrap().drain(..) {
            self.0.inner.request(command).unwrap();
        }
        self.0.inner.step(dt);
    }
}

#[test]
fn the_previous_trajectorys_end_does_not_pass_for_this_ones_before_the_loop_takes_it() {
    let (inner, _, home) = holding_fake();
    let arm = NextCycleArm {
        inner,
        queued: std::sync::Mutex::new(Vec::new()),
    };
    let at = |position| TrajectoryPoint {
        position,
        velocity: Joints::zeros(),
    };
    // A one-point trajectory where the arm is: it runs, and leaves its progress, 1 of 1, done.
    let here = Trajectory::new(PERIOD, vec![at(home)]).unwrap();
    let report = stream(
        &arm,
        here,
        &mut NextCyclePacer(&arm),
        PERIOD,
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!(
        report.last.track,
        Some(TrackProgress::new(RequestId(3), 0, 1))
    );
    assert_eq!(arm.inner.requests().len(), 3, "bring-up, enable, track");

    // The same length, away from the arm: the loop will refuse it at its next cycle. Until
    // then the state still shows the first one's progress, done, with the arm holding; that
    // must not count as this trajectory's end.
    let far = Trajectory::new(PERIOD, vec![at(home + Joints::from_element(0.5))]).unwrap();
    let err = stream(&arm, far, &mut NextCyclePacer(&arm), PERIOD, &mut |_, _| {}).unwrap_err();
    assert!(
        matches!(err, StreamError::Refused { why } if why.contains("current pose")),
        "{err}"
    );

    // And an accepted one of the same length still streams to its end on that loop.
    let again = Trajectory::new(PERIOD, vec![at(home)]).unwrap();
    let before = arm.state().time;
    let report = stream(
        &arm,
        again,
        &mut NextCyclePacer(&arm),
        PERIOD,
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!(arm.inner.requests().len(), 5);
    assert!(matches!(
        arm.inner.requests().last(),
        Some(ArmCommand::Track(_))
    ));
    assert!(report.last.time > before, "the loop ran the new request");
}

#[test]
fn the_simulated_arm_over_the_in_process_bus_reaches_the_goal() {
    // The stack `marcha replay` runs, with its watchdog bounds for a shared machine.
    let config = config();
    let model = ArmModel::from_config(&config).unwrap();
    let ArmStack {
        arm,
        sim: _sim,
        clock,
    } = ArmStack::embedded(&config, &model).unwrap();
    let wait = |what: &str, done: &dyn Fn(&ArmState) -> bool| {
        wait_until(&arm, &*clock, Duration::from_secs(5), PERIOD, what, done)
            .unwrap_or_else(|e| panic!("{e}"))
    };
    arm.bring_up().unwrap();
    wait("disabled", &|s| s.phase == Phase::Disabled);
    // The shipped arm's incremental joints home first.
    driver::home_if_needed(&arm, &*clock, Duration::from_secs(20), PERIOD).unwrap();
    arm.enable().unwrap();
    let held = wait("holding", &|s| s.phase == Phase::Holding);

    // From where the arm is, at half speed.
    let (traj, goal) = default_task_trajectory(&model, &held.setpoint, 0.5);
    let len = traj.len();
    let mut pacer = WallPacer { clock: &*clock };
    let mut last_seen = 0;
    let report = stream(&arm, traj, &mut pacer, PERIOD, &mut |p, _| {
        last_seen = p.index;
    })
    .unwrap();
    assert_eq!(last_seen + 1, len);
    // Let the drives settle on the last setpoint, then look at the tool.
    std::thread::sleep(Duration::from_millis(300));
    let s = arm.state();
    assert_eq!(s.phase, Phase::Holding);
    let tool = s.tool.translation.vector;
    let miss = (tool.x - goal[0]).hypot(tool.z - goal[1]);
    println!(
        "sim: {:?} for {len} setpoints, following error {:.3} mrad, tool {:.2} mm from the goal",
        report.duration,
        report.max_following_error * 1e3,
        miss * 1e3
    );
    assert!(miss < 4e-3, "the tool ends {miss} m from the goal");
    assert!(report.max_following_error < 0.05);
}
