//! The tool's orientation follows the demonstrations (`replay.orientation = "demonstrated"`):
//! a demonstration that turns the wrist 60° while it moves 0.2 m is learned, a path is
//! planned from another start and timed through `trajectory_from_path`, and the forward
//! kinematics of the timed trajectory is compared with the demonstrated orientation at the
//! same progress (normalised arc length). With `"hold"` the same replay keeps the start
//! orientation. One replay runs on the simulated arm and checks the measured tool pose.

// Tests fail by panicking.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

use arm_model::{ArmConfig, ArmModel, Joints};
use arm_stack::ArmStack;
use driver::{Arm, ArmState, Phase, Trajectory, wait_until};
use nalgebra::{Isometry3, Unit, UnitQuaternion, Vector3};
use planner::{Environment, Task, TimingLimits, WallPacer, stream, trajectory_from_path};

#[path = "support/demos.rs"]
#[allow(dead_code)] // the other shipped demonstrations
mod demos;

const PERIOD: Duration = Duration::from_millis(4);
/// The demonstrated turn of the wrist.
const TURN_DEG: f64 = 60.0;
/// The demonstrated move of the tool, m.
const LENGTH: f64 = 0.2;
const SAMPLES: usize = 101;

fn config() -> ArmConfig {
    ArmConfig::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/arm/manfred.toml"
    ))
    .unwrap()
}

/// The synthetic demonstration, a straight 0.2 m move in the XZ plane at the home pose's y
/// while the tool turns 60° about a skew axis, the angle proportional to the distance moved.
struct Demo {
    home: Isometry3<f64>,
    start: [f64; 2],
    end: [f64; 2],
    axis: Unit<Vector3<f64>>,
}

impl Demo {
    fn new(model: &ArmModel, home: &Joints) -> Demo {
        let pose = model.tool_pose(home);
        let p = pose.translation.vector;
        let start = [p.x + 0.04, p.z + 0.05];
        let dir = [0.8, -0.6]; // unit: 0.2 m along it
        Demo {
            home: pose,
            start,
            end: [start[0] + LENGTH * dir[0], start[1] + LENGTH * dir[1]],
            axis: Unit::new_normalize(Vector3::new(0.3, 1.0, 0.4)),
        }
    }

    /// The demonstrated orientation at progress `s`.
    fn rotation(&self, s: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&self.axis, TURN_DEG.to_radians() * s) * self.home.rotation
    }

    fn csv(&self) -> String {
        let mut text = "t,x,z,ow,ox,oy,oz\n".to_owned();
        for k in 0..SAMPLES {
            let s = k as f64 / (SAMPLES - 1) as f64;
            let x = self.start[0] + s * (self.end[0] - self.start[0]);
            let z = self.start[1] + s * (self.end[1] - self.start[1]);
            let mut q = self.rotation(s).into_inner();
            if k % 7 == 3 {
                q = -q; // the same rotation: the reader keeps the signs continuous
            }
            writeln!(
                text,
                "{:.2},{x:.6},{z:.6},{:.9},{:.9},{:.9},{:.9}",
                0.05 * k as f64,
                q.w,
                q.i,
                q.j,
                q.k
            )
            .unwrap();
        }
        text
    }

    /// A task over the demonstration and the home position, on a coarse grid.
    fn task(&self, dir: &Path, orientation: &str) -> Task {
        std::fs::write(dir.join("turn.csv"), self.csv()).unwrap();
        let p = self.home.translation.vector;
        let lower = [
            p.x.min(self.start[0]).min(self.end[0]) - 0.04,
            p.z.min(self.start[1]).min(self.end[1]) - 0.04,
        ];
        let upper = [
            p.x.max(self.start[0]).max(self.end[0]) + 0.04,
            p.z.max(self.start[1]).max(self.end[1]) + 0.04,
        ];
        let text = format!(
            "[space]\ncolumns = [\"x\", \"z\"]\nlower = [{}, {}]\nupper = [{}, {}]\ncell = 0.005\n\n\
             [learning]\naoi = 0.02\ndemonstrations = [\"turn.csv\"]\n\n\
             [path]\nstep = 0.0025\ntolerance = 0.005\n\n\
             [replay]\n{orientation}\n",
            lower[0], lower[1], upper[0], upper[1]
        );
        let file = dir.join("turn.toml");
        std::fs::write(&file, text).unwrap();
        Task::load(&file).unwrap()
    }
}

/// Learns the task and times the path from the arm at `q0` through the one way a replay
/// takes, `trajectory_from_path`.
fn replay(model: &ArmModel, task: &Task, q0: &Joints, speed: f64) -> Trajectory {
    let env = Environment::from_task(task).unwrap();
    let (_, plan) = planner::learn_task(task, &env, &mut |_| {}).unwrap();
    let p = model.tool_position(q0);
    let path = plan.path_from(&[p.x, p.z], &task.path).unwrap();
    let limits = TimingLimits::from_config(&config()).unwrap();
    trajectory_from_path(model, &task.space, &path, q0, &limits, PERIOD, speed).unwrap()
}

/// The tool poses of `poses` with their progress (normalised arc length of the tool's x, z).
fn with_progress(poses: &[Isometry3<f64>]) -> Vec<(f64, Isometry3<f64>)> {
    let mut arc = vec![0.0];
    for w in poses.windows(2) {
        let d = w[1].translation.vector - w[0].translation.vector;
        arc.push(arc.last().unwrap() + d.x.hypot(d.z));
    }
    let total = *arc.last().unwrap();
    arc.iter()
        .zip(poses)
        .map(|(s, p)| (s / total, *p))
        .collect()
}

fn deg(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b).to_degrees()
}

#[test]
fn a_demonstrated_wrist_turn_is_reproduced_from_another_start() {
    let config = config();
    let model = ArmModel::from_config(&config).unwrap();
    let home: Joints = config.home_position().unwrap();
    let demo = Demo::new(&model, &home);
    let dir = tempfile::tempdir().unwrap();
    println!("home tool pose {:?}", demo.home);

    let task = demo.task(dir.path(), "orientation = \"demonstrated\"");
    assert_eq!(
        task.demonstrations[0].orientations().unwrap().len(),
        SAMPLES
    );
    // From home: 5 cm and more away from the demonstration's start, at its start
    // orientation.
    let traj = replay(&model, &task, &home, 1.0);
    for p in traj.points() {
        model.check_limits(&p.position).unwrap();
    }
    let poses: Vec<Isometry3<f64>> = traj
        .points()
        .iter()
        .map(|p| model.tool_pose(&p.position))
        .collect();
    let samples = with_progress(&poses);
    let worst = samples
        .iter()
        .map(|(s, pose)| (deg(&pose.rotation, &demo.rotation(*s)), *s))
        .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a });
    let (_, last) = samples.last().unwrap();
    let end_error = deg(&last.rotation, &demo.rotation(1.0));
    let turned = deg(&poses[0].rotation, &last.rotation);
    println!(
        "demonstrated: {} setpoints, {:.2} s, worst {:.3}° at progress {:.3}, end {:.3}°, turned {:.1}°",
        traj.len(),
        traj.duration().as_secs_f64(),
        worst.0,
        worst.1,
        end_error,
        turned
    );
    assert!(worst.0 < 3.0, "{}° off at progress {}", worst.0, worst.1);
    assert!(
        end_error < 3.0,
        "ends {end_error}° from the final orientation"
    );
    assert!((turned - TURN_DEG).abs() < 3.0, "turned {turned}°");
    let end = last.translation.vector;
    let miss = (end.x - demo.end[0]).hypot(end.z - demo.end[1]);
    assert!(miss < 0.01, "the tool ends {miss} m from the goal");

    // "hold": the same replay keeps the start orientation, so the check above would fail.
    let held = demo.task(dir.path(), "orientation = \"hold\"");
    let traj = replay(&model, &held, &home, 1.0);
    let last = model.tool_pose(&traj.last().position);
    let drift = traj
        .points()
        .iter()
        .map(|p| deg(&model.tool_pose(&p.position).rotation, &demo.home.rotation))
        .fold(0.0, f64::max);
    println!(
        "hold: drift {drift:.2e}°, {:.1}° from the demonstrated end",
        deg(&last.rotation, &demo.rotation(1.0))
    );
    assert!(drift < 0.1, "hold drifted {drift}°");
    assert!(deg(&last.rotation, &demo.rotation(1.0)) > TURN_DEG - 3.0);
}

#[test]
fn the_shipped_turn_task_turns_the_tool_from_the_home_pose() {
    let config = config();
    let model = ArmModel::from_config(&config).unwrap();
    let home: Joints = config.home_position().unwrap();
    let task = Task::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/tasks/turn.toml"
    )))
    .unwrap();
    assert_eq!(
        task.replay.orientation,
        planner::ToolOrientation::Demonstrated
    );
    let env = Environment::from_task(&task).unwrap();
    let (_, plan) = planner::learn_task(&task, &env, &mut |_| {}).unwrap();
    let orientation = plan.orientation().unwrap();
    let end = demos::turn_orientation(1.0);
    assert!(deg(&orientation.end(), &end) < 1e-3);
    let p = model.tool_position(&home);
    let path = plan.path_from(&[p.x, p.z], &task.path).unwrap();
    let limits = TimingLimits::from_config(&config).unwrap();
    let traj =
        trajectory_from_path(&model, &task.space, &path, &home, &limits, PERIOD, 1.0).unwrap();
    let poses: Vec<Isometry3<f64>> = traj
        .points()
        .iter()
        .map(|p| model.tool_pose(&p.position))
        .collect();
    let worst = with_progress(&poses)
        .iter()
        .map(|(s, pose)| deg(&pose.rotation, &orientation.at(*s)))
        .fold(0.0, f64::max);
    let last = poses.last().unwrap();
    println!(
        "turn.toml: {:.2} s, worst {worst:.3}° at matching progress, end {:.3}°",
        traj.duration().as_secs_f64(),
        deg(&last.rotation, &end)
    );
    assert!(worst < 3.0, "{worst}°");
    assert!(deg(&last.rotation, &end) < 3.0);
    assert!(deg(&poses[0].rotation, &last.rotation) > demos::TURN_DEG - 3.0);
}

#[test]
fn from_a_turned_start_the_tool_blends_into_the_demonstrated_turn() {
    let config = config();
    let model = ArmModel::from_config(&config).unwrap();
    let home: Joints = config.home_position().unwrap();
    let demo = Demo::new(&model, &home);
    let dir = tempfile::tempdir().unwrap();
    let task = demo.task(dir.path(), "orientation = \"demonstrated\"");
    // The wrist turned by hand before the replay: the last joint 0.3 rad off.
    let mut q0 = home;
    q0[5] += 0.3;
    let traj = replay(&model, &task, &q0, 1.0);
    let first = model.tool_pose(&traj.points()[0].position);
    let last = model.tool_pose(&traj.last().position);
    assert!(deg(&first.rotation, &model.tool_pose(&q0).rotation) < 1e-6);
    let end_error = deg(&last.rotation, &demo.rotation(1.0));
    println!("turned start: ends {end_error:.3}° from the final orientation");
    assert!(
        end_error < 3.0,
        "ends {end_error}° from the final orientation"
    );
}

#[test]
fn on_the_simulated_arm_the_measured_tool_turns_as_demonstrated() {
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

    // Demonstrated from where the homed arm stands (homing leaves it off `home`), so the
    // measured turn is the demonstrated one, not a blend from another start.
    let demo = Demo::new(&model, &held.position);
    let dir = tempfile::tempdir().unwrap();
    let task = demo.task(dir.path(), "orientation = \"demonstrated\"");
    let traj = replay(&model, &task, &held.setpoint, 1.0);
    let mut pacer = WallPacer { clock: &*clock };
    let mut measured: Vec<Isometry3<f64>> = Vec::new();
    let report = stream(&arm, traj, &mut pacer, PERIOD, &mut |_, s| {
        measured.push(s.tool)
    })
    .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let s = arm.state();
    assert_eq!(s.phase, Phase::Holding);
    measured.push(s.tool);
    let samples = with_progress(&measured);
    // The measured pose lags the setpoints a little: compare where the arm has moved.
    let worst = samples
        .iter()
        .filter(|(s, _)| *s > 0.02)
        .map(|(s, pose)| deg(&pose.rotation, &demo.rotation(*s)))
        .fold(0.0, f64::max);
    let end_error = deg(&s.tool.rotation, &demo.rotation(1.0));
    println!(
        "sim: {:?}, {} states, worst {worst:.2}° at matching progress, end {end_error:.3}°, following error {:.3} mrad",
        report.duration,
        measured.len(),
        report.max_following_error * 1e3
    );
    assert!(end_error < 3.0, "the measured tool ends {end_error}° off");
    assert!(
        worst < 5.0,
        "the measured tool is {worst}° off at matching progress"
    );
}
