//! A plan: a velocity map W (plain, saturated or learned), the second wave D from the goal,
//! and the paths down D. This is what the pendant previews and the replay step follows.

use std::sync::OnceLock;

use fmm::{Grid, Metric, Source};

use crate::descent::Field;
use crate::error::{PlanError, Problem};
use crate::fm2::{Environment, second_wave_until};
use crate::learn::{Learned, LearnedMap, Stage, learn, learn_map};
use crate::orientation::OrientationModel;
use crate::path::Path;
use crate::space::Space;
use crate::task::{PathParams, Task};

/// W (or a metric), D and the goal: everything gradient descent needs.
#[derive(Debug, Clone)]
pub struct Plan {
    space: Space,
    map: Map,
    d: Grid<f64>,
    goal: Vec<f64>,
    orientation: Option<OrientationModel>,
}

/// What the second wave of a [`Plan`] ran on.
#[derive(Debug, Clone)]
enum Map {
    /// A velocity map W (cells with `W == 0` are obstacles).
    Speed(Grid<f64>),
    /// The `flow` method's metric, and its W: given, or derived from the metric when first
    /// asked for ([`crate::flow::speed_map`]), so that a plan for paths only never holds
    /// it (8 bytes a cell, beside the second wave's times).
    Metric {
        metric: Metric,
        w: OnceLock<Grid<f64>>,
    },
}

impl Plan {
    /// Runs the second wave from `goal` on `w` (cells with `w == 0` are obstacles).
    pub fn new(space: &Space, w: Grid<f64>, goal: &[f64]) -> Result<Plan, PlanError> {
        Plan::new_until(space, w, goal, &[])
    }

    /// [`Plan::new`] for descents from `starts` only: the second wave stops once they are
    /// settled ([`fmm::solve_until`]), so D is the whole wave's at and below their times and
    /// an upper bound (or infinite) above: good for paths from `starts`, not for pictures or
    /// other starts. A start outside the space, or none, runs the whole wave.
    pub fn new_until(
        space: &Space,
        w: Grid<f64>,
        goal: &[f64],
        starts: &[Vec<f64>],
    ) -> Result<Plan, PlanError> {
        let d = second_wave_until(space, &w, goal, &start_cells(space, starts))?;
        Ok(Plan {
            space: space.clone(),
            map: Map::Speed(w),
            d,
            goal: goal.to_vec(),
            orientation: None,
        })
    }

    /// Runs the second wave from `goal` under `metric` ([`fmm::solve_metric`]); `w` is the
    /// speed along the fastest direction, 0 exactly on the metric's blocked cells (what the
    /// pictures show and the descent checks cells against).
    pub fn with_metric(
        space: &Space,
        w: Grid<f64>,
        metric: Metric,
        goal: &[f64],
    ) -> Result<Plan, PlanError> {
        Plan::with_metric_until(space, w, metric, goal, &[])
    }

    /// [`Plan::with_metric`] for descents from `starts` only: the second wave stops once
    /// they are settled ([`fmm::solve_metric_until`]), so D is the fixed point's at and below
    /// their times and an upper bound (or infinite) above: good for paths from `starts`,
    /// not for pictures, streamlines or other starts. A start outside the space or on an
    /// impassable cell (one a descent escapes the margin from), or none, runs the whole
    /// wave.
    pub fn with_metric_until(
        space: &Space,
        w: Grid<f64>,
        metric: Metric,
        goal: &[f64],
        starts: &[Vec<f64>],
    ) -> Result<Plan, PlanError> {
        Plan::on_metric(space, OnceLock::from(w), metric, goal, starts)
    }

    /// [`Plan::with_metric_until`] with W given (`w` set) or to be derived from `metric`.
    fn on_metric(
        space: &Space,
        w: OnceLock<Grid<f64>>,
        metric: Metric,
        goal: &[f64],
        starts: &[Vec<f64>],
    ) -> Result<Plan, PlanError> {
        let idx = space
            .cell_index(goal)
            .ok_or_else(|| PlanError::GoalOutside {
                point: goal.to_vec(),
            })?;
        let targets = start_cells(space, starts);
        let d = fmm::solve_metric_until(&metric, &[Source::at(&idx)], &targets)?;
        Ok(Plan {
            space: space.clone(),
            map: Map::Metric { metric, w },
            d,
            goal: goal.to_vec(),
            orientation: None,
        })
    }

    /// The second wave on what FM Learning learned: its metric when it has one (the `flow`
    /// method), else its W.
    pub fn learned(space: &Space, learned: &Learned, goal: &[f64]) -> Result<Plan, PlanError> {
        match &learned.metric {
            Some(m) => Plan::with_metric(space, learned.w.clone(), m.clone(), goal),
            None => Plan::new(space, learned.w.clone(), goal),
        }
    }

    /// [`Plan::learned`] without a copy of the metric, the largest map (16 bytes a cell):
    /// moves it out of `learned`, whose `metric` is `None` afterwards (on an error too); its
    /// other maps stay for the pictures.
    pub fn take_learned(
        space: &Space,
        learned: &mut Learned,
        goal: &[f64],
    ) -> Result<Plan, PlanError> {
        Plan::take_learned_until(space, learned, goal, &[])
    }

    /// [`Plan::take_learned`] for descents from `starts` only: the second wave stops once
    /// they are settled ([`Plan::with_metric_until`], [`Plan::new_until`]).
    pub fn take_learned_until(
        space: &Space,
        learned: &mut Learned,
        goal: &[f64],
        starts: &[Vec<f64>],
    ) -> Result<Plan, PlanError> {
        match learned.metric.take() {
            Some(m) => Plan::with_metric_until(space, learned.w.clone(), m, goal, starts),
            None => Plan::new_until(space, learned.w.clone(), goal, starts),
        }
    }

    /// [`Plan::learned`] consuming what was learned: its W (and metric) move into the plan
    /// and the intermediate maps are freed before the second wave runs, so they are not
    /// held beside its times (for callers that draw no pictures of the learning steps:
    /// 10 bytes a cell and more in 3-D; a [`LearnedMap`] from [`learn_map_only`] never had
    /// them). With a metric (the `flow` method) W is freed too, and derived from the metric
    /// again, the same bit for bit, only if [`Plan::w`] is asked for: a plan for paths
    /// holds the metric and D, 24 bytes a cell. With `starts` (not empty), the descents
    /// from those only: the second wave stops once they are settled, as in
    /// [`Plan::take_learned_until`].
    pub fn from_learned(
        space: &Space,
        learned: impl Into<LearnedMap>,
        goal: &[f64],
        starts: &[Vec<f64>],
    ) -> Result<Plan, PlanError> {
        // `into` moves W and the metric out and drops the steps' maps there, before the wave.
        let LearnedMap { w, metric } = learned.into();
        match metric {
            Some(m) => {
                drop(w);
                Plan::on_metric(space, OnceLock::new(), m, goal, starts)
            }
            None => Plan::new_until(space, w, goal, starts),
        }
    }

    /// The plan with the tool's orientation to follow along its paths (`None`: hold it), as
    /// [`OrientationModel::for_task`] gives it: every path then carries the orientation at
    /// each point ([`Path::orientations`]), which [`crate::trajectory_from_path`] steers the
    /// tool through.
    pub fn with_orientation(mut self, orientation: Option<OrientationModel>) -> Plan {
        self.orientation = orientation;
        self
    }

    /// The orientation model the paths follow, if any.
    pub fn orientation(&self) -> Option<&OrientationModel> {
        self.orientation.as_ref()
    }

    /// Gives `path` the plan's orientation at each of its points, by progress along the
    /// whole path (nothing when the plan holds the orientation).
    pub fn orient(&self, path: &mut Path) {
        path.set_orientations(self.orientation.as_ref().map(|m| m.along(path)));
    }

    /// The space W and D are laid over.
    pub fn space(&self) -> &Space {
        &self.space
    }
    /// The velocity map the second wave ran on (with a metric: the speed along its fastest
    /// direction; derived from the metric, 8 bytes a cell, the first time it is asked for
    /// when [`Plan::from_learned`] dropped it).
    pub fn w(&self) -> &Grid<f64> {
        match &self.map {
            Map::Speed(w) => w,
            Map::Metric { metric, w } => w.get_or_init(|| crate::flow::speed_map(metric)),
        }
    }
    /// The anisotropic metric the second wave ran on, if any.
    pub fn metric(&self) -> Option<&Metric> {
        match &self.map {
            Map::Speed(_) => None,
            Map::Metric { metric, .. } => Some(metric),
        }
    }
    /// True if the cell of flat index `flat` is free (W above 0; with a metric, not
    /// impassable in it: the same cells), false on an obstacle or past the end.
    pub fn is_free(&self, flat: usize) -> bool {
        match &self.map {
            Map::Speed(w) => w.data().get(flat).is_some_and(|&v| v > 0.0),
            Map::Metric { metric, .. } => !metric.is_blocked(flat),
        }
    }
    /// Arrival time of the second wave (the Lyapunov function of the paths); infinite where
    /// the goal cannot be reached.
    pub fn d(&self) -> &Grid<f64> {
        &self.d
    }
    /// The goal the second wave started from, in the space's coordinates.
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }
    /// D and W as one field for gradient descent, for callers that descend from many starts
    /// or sample D between cells.
    pub fn field(&self) -> Field<'_> {
        match &self.map {
            Map::Speed(w) => Field::new(&self.space, &self.d, w),
            Map::Metric { metric, .. } => Field::on_metric(&self.space, &self.d, metric),
        }
    }

    /// The path from `start` to the goal by gradient descent on D.
    pub fn path_from(&self, start: &[f64], params: &PathParams) -> Result<Path, PlanError> {
        let mut path = self.field().descend(start, &self.goal, params)?;
        self.orient(&mut path);
        Ok(path)
    }

    /// Paths from the reachable cells of a lattice with `per_axis` starts along each of the
    /// first two axes (the other axes at the goal's cell): the streamlines of the pictures.
    pub fn streamlines(&self, per_axis: usize, params: &PathParams) -> Vec<Path> {
        let n = self.space.ndim();
        let shape = self.space.shape();
        let Some(goal_cell) = self.space.cell_index(&self.goal) else {
            return Vec::new();
        };
        let along = |a: usize| -> Vec<usize> {
            if a >= n {
                return vec![0];
            }
            let k = per_axis.clamp(1, shape[a]);
            (0..k).map(|i| (2 * i + 1) * shape[a] / (2 * k)).collect()
        };
        let mut out = Vec::new();
        let mut idx = goal_cell.clone();
        let mut x = vec![0.0; n];
        for i in along(0) {
            for j in along(1) {
                idx[0] = i;
                if n > 1 {
                    idx[1] = j;
                }
                self.space.centre(&idx, &mut x);
                if let Ok(p) = self.path_from(&x, params) {
                    out.push(p);
                }
            }
        }
        out
    }
}

/// The task's goal, checked to be free.
pub fn task_goal(task: &Task, env: &Environment) -> Result<Vec<f64>, PlanError> {
    let (goal, _) = task
        .goal()
        .ok_or_else(|| task.goal_error(Problem::NoGoal))?;
    env.check_free(&goal).map_err(|p| task.goal_error(p))?;
    Ok(goal)
}

/// Plain (saturated) FM² for a task: `fm2.sat`, the task's goal.
pub fn plan_task(task: &Task, env: &Environment) -> Result<Plan, PlanError> {
    plan_task_until(task, env, &[])
}

/// [`plan_task`] for paths from `starts` only: the second wave stops once they are settled
/// ([`Plan::new_until`]; no starts: the whole wave).
pub fn plan_task_until(
    task: &Task,
    env: &Environment,
    starts: &[Vec<f64>],
) -> Result<Plan, PlanError> {
    let goal = task_goal(task, env)?;
    Plan::new_until(&task.space, env.saturated(task.fm2.sat), &goal, starts)
}

/// FM Learning for a task, then the second wave on the learned map, with the tool's
/// orientation the task's replay follows ([`OrientationModel::for_task`]). The metric (for
/// the `flow` method) moves into the plan ([`Plan::take_learned`]): the returned `Learned`
/// has none.
pub fn learn_task(
    task: &Task,
    env: &Environment,
    progress: &mut dyn FnMut(Stage),
) -> Result<(Learned, Plan), PlanError> {
    let orientation = OrientationModel::for_task(task)?;
    let mut learned = learn_only(task, env, progress)?;
    let goal = task_goal(task, env)?;
    let plan = Plan::take_learned(&task.space, &mut learned, &goal)?.with_orientation(orientation);
    Ok((learned, plan))
}

/// FM Learning's six steps for a task (no second wave).
pub fn learn_only(
    task: &Task,
    env: &Environment,
    progress: &mut dyn FnMut(Stage),
) -> Result<Learned, PlanError> {
    learn(env, &task.demonstrations, learning(task)?, progress)
}

/// [`learn_only`] for a caller that wants only what the second wave runs on
/// ([`crate::learn_map`]: it takes the first wave's map over and makes no pictures' maps).
pub fn learn_map_only(
    task: &Task,
    env: Environment,
    progress: &mut dyn FnMut(Stage),
) -> Result<LearnedMap, PlanError> {
    learn_map(env, &task.demonstrations, learning(task)?, progress)
}

/// The task's `[learning]`, if it has one and demonstrations to learn from.
fn learning(task: &Task) -> Result<&crate::task::LearningParams, PlanError> {
    let params = task
        .learning
        .as_ref()
        .ok_or_else(|| task.learning_error(Problem::NoLearning))?;
    if task.demonstrations.is_empty() {
        return Err(task.learning_error(Problem::NoDemonstrations).into());
    }
    Ok(params)
}

/// The flat cell indices of `starts`, or none (the whole wave) if any lies outside `space`.
fn start_cells(space: &Space, starts: &[Vec<f64>]) -> Vec<usize> {
    let strides = space.strides();
    starts
        .iter()
        .map(|s| {
            space
                .cell_index(s)
                .filter(|_| s.len() == space.ndim())
                .map(|c| c.iter().zip(&strides).map(|(i, st)| i * st).sum())
        })
        .collect::<Option<Vec<usize>>>()
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With the paper's learner (W) and the `flow` one (a metric, whose W the consumed
    /// plan drops and derives again).
    #[test]
    fn from_learned_plans_what_take_learned_plans() {
        for name in ["fig7-aoi10.toml", "box3d.toml"] {
            let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../config/tasks")
                .join(name);
            let task = Task::load(&file).unwrap();
            let env = Environment::from_task(&task).unwrap();
            let goal = task_goal(&task, &env).unwrap();
            // One thread: on two, the block solver may round a few cells an ulp apart from
            // one run to the next (`fmm::Solver::Blocks`), and this compares two runs
            // exactly.
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .unwrap();
            let (kept, taken, consumed) = pool.install(|| {
                let mut kept = learn_only(&task, &env, &mut |_| {}).unwrap();
                let taken = Plan::take_learned(&task.space, &mut kept, &goal).unwrap();
                let learned = learn_only(&task, &env, &mut |_| {}).unwrap();
                let consumed = Plan::from_learned(&task.space, learned, &goal, &[]).unwrap();
                (kept, taken, consumed)
            });
            assert_eq!(consumed.metric().is_some(), name == "box3d.toml", "{name}");
            assert_eq!(consumed.d(), taken.d(), "{name}");
            assert_eq!(consumed.w(), &kept.w, "{name}");
            assert_eq!(consumed.w(), taken.w(), "{name}");
            assert!(
                consumed
                    .d()
                    .data()
                    .iter()
                    .any(|d| d.is_finite() && *d > 0.0),
                "{name}"
            );
            // The same free cells and the same descent, from every demonstration's start.
            for f in 0..consumed.d().len() {
                assert_eq!(consumed.is_free(f), taken.w().data()[f] > 0.0, "{name} {f}");
            }
            for demo in &task.demonstrations {
                let start = demo.first();
                let a = consumed.path_from(start, &task.path).unwrap();
                let b = taken.path_from(start, &task.path).unwrap();
                assert_eq!(
                    a.points().collect::<Vec<_>>(),
                    b.points().collect::<Vec<_>>()
                );
            }
        }
    }
}
