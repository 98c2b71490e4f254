//! Starting where the arm is: an arm whose pose lies outside the task's space (a joint task's
//! box narrower than the joint limits, a Cartesian box the arm's home is not in) has no point
//! for gradient descent to start from. The replay then first moves it, straight in joint
//! space and at the reduced tool speed, to a point of the space: the free point nearest the
//! pose, or the start of the nearest demonstration (`replay.approach`). The approach's joint
//! line is sampled and refused where it would cross an obstacle grown by `robot.radius`,
//! inside the grid by its cells, outside it by the obstacles' shapes. (A start inside the
//! space but in the robot-radius margin is left by [`crate::margin`], along the first wave.)

use std::time::Duration;

use arm_interface::Trajectory;
use arm_model::{ArmCoordinates, ArmCoordinatesError, ArmModel, Joints, REDUCED_TOOL_SPEED};

use crate::error::PlanError;
use crate::fm2::Environment;
use crate::occupancy::Obstacle;
use crate::task::{Approach as Kind, Task};
use crate::timing::{ReplayError, TimingLimits, time_scale_on};

/// Largest joint step between two checked samples of the approach's line, rad.
pub const APPROACH_SAMPLE: f64 = 0.005;

/// Why no approach can be made.
#[derive(Debug, thiserror::Error)]
pub enum ApproachError {
    /// The task's columns make no coordinates of the arm around its pose.
    #[error("the arm's pose has no point in the task's space: {0}")]
    Coordinates(#[source] ArmCoordinatesError),
    /// Every cell of the space is blocked.
    #[error("{}: no free point in the space to approach", file.display())]
    NoFreePoint {
        /// The task file.
        file: std::path::PathBuf,
    },
    /// `replay.approach = "demonstration"` in a task with no demonstrations.
    #[error(
        "{}: replay.approach: \"demonstration\" needs learning.demonstrations, and the task has none",
        file.display()
    )]
    NoDemonstration {
        /// The task file.
        file: std::path::PathBuf,
    },
    /// The approach's end has no joint configuration.
    #[error("the approach's end {point:?} has no joint configuration: {source}")]
    Ik {
        /// The end, in the space's coordinates.
        point: Vec<f64>,
        /// Why the arm model refused it.
        #[source]
        source: ArmCoordinatesError,
    },
    /// The approach's joint line would take the tool through an obstacle.
    #[error(
        "the approach from the arm's pose would cross {obstacle} at {point:?} ({:.0} % of the way): move the arm clear by hand first",
        fraction * 100.0
    )]
    Blocked {
        /// The task's name of the obstacle (`obstacles.box[0]`), or `a blocked cell`.
        obstacle: String,
        /// The first sample found blocked, in the space's coordinates.
        point: Vec<f64>,
        /// How far along the approach it lies, 0..1.
        fraction: f64,
    },
    /// The obstacle map for the check could not be made.
    #[error(transparent)]
    Plan(#[from] PlanError),
}

/// A move from the arm's pose, outside the task's space, to a point of it.
#[derive(Debug, Clone, PartialEq)]
pub struct ApproachMove {
    /// The arm's pose in the space's coordinates (outside the bounds).
    pub from: Vec<f64>,
    /// Where the approach ends, in the space's coordinates: where the replay's path starts.
    pub to: Vec<f64>,
    /// How `to` was chosen.
    pub kind: Kind,
    /// The first axis on which `from` lies outside the bounds, with its value.
    pub outside: (usize, f64),
    /// Joint configurations from the arm's pose to `to`, straight in joint space, at most
    /// [`APPROACH_SAMPLE`] apart on every joint; each was checked against the obstacles.
    pub waypoints: Vec<Joints>,
}

impl ApproachMove {
    /// The configuration the approach ends in (the replay's start).
    pub fn end(&self) -> Joints {
        self.waypoints.last().copied().unwrap_or_else(Joints::zeros)
    }

    /// The approach timed under `limits` at `speed`, the tool at most
    /// [`REDUCED_TOOL_SPEED`] (or `limits.tool_speed` when that is lower): an approach is a
    /// move nobody planned by hand, so it never goes faster than the reduced speed.
    pub fn trajectory(
        &self,
        model: &ArmModel,
        limits: &TimingLimits,
        period: Duration,
        speed: f64,
    ) -> Result<Trajectory, ReplayError> {
        let reduced = TimingLimits {
            tool_speed: limits.tool_speed.min(REDUCED_TOOL_SPEED),
            ..*limits
        };
        time_scale_on(model, &self.waypoints, &reduced, period, speed)
    }
}

/// The approach from `q0` for `task`, or `None` when the arm's pose lies inside the space.
/// `env` is the task's environment (its blocked cells include the walls' margin, so the
/// approach ends where descent can start).
pub fn approach(
    task: &Task,
    env: &Environment,
    model: &ArmModel,
    q0: &Joints,
) -> Result<Option<ApproachMove>, ApproachError> {
    let space = &task.space;
    let coords =
        ArmCoordinates::new(model, &space.columns(), q0).map_err(ApproachError::Coordinates)?;
    let from = coords.to_space(q0);
    let Some(outside) = space.outside_axis(&from) else {
        return Ok(None);
    };
    let to = match task.replay.approach {
        Kind::NearestFree => nearest_free(task, env, &from)?,
        Kind::Demonstration => task
            .demonstrations
            .iter()
            .map(|d| d.first().to_vec())
            .min_by(|a, b| {
                crate::path::distance(a, &from).total_cmp(&crate::path::distance(b, &from))
            })
            .ok_or_else(|| ApproachError::NoDemonstration {
                file: task.file.clone(),
            })?,
    };
    let q1 = coords
        .from_space(&to, q0)
        .map_err(|source| ApproachError::Ik {
            point: to.clone(),
            source,
        })?;
    let waypoints = joint_line(q0, &q1);
    // The obstacles alone, grown by the radius: the walls' margin is what the approach
    // crosses to come in.
    let obstacles = Environment::new(space, &task.obstacles, false, task.robot_radius)?;
    let last = waypoints.len().saturating_sub(1).max(1);
    for (k, q) in waypoints.iter().enumerate() {
        let x = coords.to_space(q);
        let hit = if space.contains(&x) {
            obstacles
                .is_blocked(&x)
                .then(|| shape_at(task, &x).unwrap_or_else(|| "a blocked cell".to_owned()))
        } else {
            shape_at(task, &x)
        };
        if let Some(obstacle) = hit {
            return Err(ApproachError::Blocked {
                obstacle,
                point: x,
                fraction: k as f64 / last as f64,
            });
        }
    }
    Ok(Some(ApproachMove {
        from,
        to,
        kind: task.replay.approach,
        outside,
        waypoints,
    }))
}

/// The straight joint line from `a` to `b`, at most [`APPROACH_SAMPLE`] apart on any joint.
fn joint_line(a: &Joints, b: &Joints) -> Vec<Joints> {
    let d = b - a;
    let steps = (d.amax() / APPROACH_SAMPLE).ceil().max(1.0) as usize;
    (0..=steps)
        .map(|k| {
            if k == steps {
                *b
            } else {
                a + d * (k as f64 / steps as f64)
            }
        })
        .collect()
}

/// The point of the space nearest `x` that descent can start from: `x` clamped into the
/// bounds when that is free, else the centre of the nearest free cell.
fn nearest_free(task: &Task, env: &Environment, x: &[f64]) -> Result<Vec<f64>, ApproachError> {
    let space = &task.space;
    let clamped: Vec<f64> = (0..space.ndim())
        .map(|a| x[a].clamp(space.lower()[a], space.upper()[a]))
        .collect();
    if !env.is_blocked(&clamped) {
        return Ok(clamped);
    }
    let shape = space.shape().to_vec();
    let blocked = env.blocked().data();
    let mut idx = vec![0usize; shape.len()];
    let mut centre = vec![0.0; shape.len()];
    let mut best: Option<(f64, Vec<f64>)> = None;
    for &b in blocked {
        if !b {
            space.centre(&idx, &mut centre);
            let d = crate::path::distance(&centre, x);
            if best.as_ref().is_none_or(|(bd, _)| d < *bd) {
                best = Some((d, centre.clone()));
            }
        }
        // C order: the last axis fastest.
        for a in (0..idx.len()).rev() {
            idx[a] += 1;
            if idx[a] < shape[a] {
                break;
            }
            idx[a] = 0;
        }
    }
    best.map(|(_, c)| c)
        .ok_or_else(|| ApproachError::NoFreePoint {
            file: task.file.clone(),
        })
}

/// The task's name of the box or ball (grown by `robot.radius`) that `x` lies in, anywhere,
/// inside the grid or not.
fn shape_at(task: &Task, x: &[f64]) -> Option<String> {
    let r = task.robot_radius;
    let (mut boxes, mut spheres) = (0, 0);
    for ob in &task.obstacles {
        match ob {
            Obstacle::Box { lower, upper } => {
                let gap: f64 = (0..x.len())
                    .map(|a| (lower[a] - x[a]).max(x[a] - upper[a]).max(0.0).powi(2))
                    .sum::<f64>()
                    .sqrt();
                if gap <= r {
                    return Some(format!("obstacles.box[{boxes}]"));
                }
                boxes += 1;
            }
            Obstacle::Sphere { centre, radius } => {
                if crate::path::distance(centre, x) <= radius + r {
                    return Some(format!("obstacles.sphere[{spheres}]"));
                }
                spheres += 1;
            }
            Obstacle::Image(_) => {}
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manfred() -> (arm_model::ArmConfig, ArmModel) {
        let config = arm_model::ArmConfig::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/arm/manfred.toml"
        ))
        .unwrap();
        let model = ArmModel::from_config(&config).unwrap();
        (config, model)
    }

    fn task(text: &str) -> Task {
        Task::parse(
            text,
            std::path::Path::new("t.toml"),
            std::path::Path::new("."),
        )
        .unwrap()
    }

    const JOINTS: &str = r#"
[space]
columns = ["q1", "q2", "q3", "q4"]
lower = [-1.5, -1.5, -1.5, -1.5]
upper = [1.5, 1.5, 1.5, 1.5]
cell = 0.15
walls = false
[robot]
radius = 0.05
"#;

    #[test]
    fn a_pose_outside_a_joint_box_approaches_the_nearest_point_inside() {
        let (config, model) = manfred();
        let q0 = config.home_position().unwrap();
        let t = task(JOINTS);
        let env = Environment::from_task(&t).unwrap();
        let a = approach(&t, &env, &model, &q0).unwrap().unwrap();
        assert_eq!(a.outside.0, 1);
        // Home is (0, -pi/2, pi/2, -pi/2): clamped into the box, it is free.
        assert_eq!(a.to, vec![0.0, -1.5, 1.5, -1.5]);
        assert_eq!(a.waypoints[0], q0);
        let end = a.end();
        assert!((end[1] + 1.5).abs() < 1e-12 && (end[2] - 1.5).abs() < 1e-12);
        for w in a.waypoints.windows(2) {
            assert!((w[1] - w[0]).amax() <= APPROACH_SAMPLE + 1e-12);
        }
        // At the reduced speed.
        let limits = TimingLimits::from_config(&config).unwrap();
        let traj = a
            .trajectory(&model, &limits, Duration::from_millis(4), 1.0)
            .unwrap();
        assert!(crate::timing::peak_tool_speed(&model, &traj).peak <= 0.25 + 1e-9);
        // Inside the space already: no approach.
        assert_eq!(approach(&t, &env, &model, &end).unwrap(), None);
    }

    #[test]
    fn an_approach_through_an_obstacle_is_refused_and_named() {
        let (config, model) = manfred();
        let q0 = config.home_position().unwrap();
        // A box on the way from q2 = -pi/2 into the space.
        let t = task(&format!(
            "{JOINTS}\n[[obstacles.box]]\nlower = [-1.6, -1.6, -1.6, -1.6]\nupper = [1.6, -1.45, 1.6, 1.6]\n"
        ));
        let env = Environment::from_task(&t).unwrap();
        let err = approach(&t, &env, &model, &q0).unwrap_err();
        assert!(
            matches!(&err, ApproachError::Blocked { obstacle, .. } if obstacle == "obstacles.box[0]"),
            "{err:?}"
        );
        assert!(
            err.to_string()
                .starts_with("the approach from the arm's pose would cross obstacles.box[0] at"),
            "{err}"
        );
    }

    #[test]
    fn the_demonstration_approach_needs_a_demonstration() {
        let (config, model) = manfred();
        let q0 = config.home_position().unwrap();
        let t = task(&format!(
            "{JOINTS}\n[replay]\napproach = \"demonstration\"\n"
        ));
        assert_eq!(t.replay.approach, Kind::Demonstration);
        let env = Environment::from_task(&t).unwrap();
        let err = approach(&t, &env, &model, &q0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "t.toml: replay.approach: \"demonstration\" needs learning.demonstrations, and the task has none"
        );
        let bad = Task::parse(
            &format!("{JOINTS}\n[replay]\napproach = \"teleport\"\n"),
            std::path::Path::new("t.toml"),
            std::path::Path::new("."),
        )
        .unwrap_err()
        .to_string();
        assert!(bad.contains("replay.approach"), "{bad}");
    }
}
