//! FM² (the paper's section II-A and II-C): obstacles enlarged by the robot radius, the first
//! wave giving the velocity map W in [0, 1], its saturated variant, and the second wave from
//! the goal giving D.
//!
//! One exact Euclidean distance map serves both the enlargement and the first wave: with
//! `d(x)` the distance from a cell centre to the nearest obstacle cell (or wall), a cell is
//! blocked when `d <= radius`, and `W = (d - radius) / max(d - radius)` elsewhere. For a
//! Euclidean distance this is exactly the distance to the obstacles grown by a ball of the
//! radius (the Minkowski sum), so it is what a second wave from the enlarged cells would give,
//! without the discretisation error of putting the enlarged boundary on cell centres, and at
//! the cost of one distance map instead of two. The paper's first wave is a Fast Marching
//! from the obstacle cells, which approximates this same distance.
//!
//! Walls: with `walls = true` (the default, as in the paper's maps, where "black represents
//! walls and obstacles") the bounds of the space are walls: as if the grid were surrounded by
//! one ring of occupied cells, so the wall sits half a cell outside the outermost cell centres;
//! W falls towards 0 at the border and the border is enlarged by the robot radius like any
//! obstacle. The distance to that ring is the distance to the nearest face of the box,
//! `min over axes of min((i + 1) h, (n - i) h)`, so it is folded into the obstacles' distance
//! by a minimum instead of a distance transform on a padded grid (exact: the distance to a
//! union is the minimum of the distances). With `walls = false` only the obstacles slow the wave down. A map
//! with no obstacle and no walls has W = 1 everywhere.

use fmm::{DistanceMethod, Grid, Source};
use rayon::prelude::*;

use crate::error::{PlanError, Problem};
use crate::occupancy::Obstacle;
use crate::space::{MAX_DIM, Space};
use crate::task::Task;

/// The environment of a task: its space, which cells the robot cannot occupy, and the
/// normalised (unsaturated) FM² velocity map W.
#[derive(Debug, Clone)]
pub struct Environment {
    space: Space,
    blocked: Grid<bool>,
    w: Grid<f64>,
    robot_radius: f64,
}

impl Environment {
    /// Rasterises the task's obstacles and runs the first wave.
    pub fn from_task(task: &Task) -> Result<Environment, PlanError> {
        let raw = crate::occupancy::rasterise(&task.space, &task.obstacles)?;
        Environment::from_occupancy(&task.space, raw, task.walls, task.robot_radius)
    }

    /// As [`Environment::from_task`] from parts.
    pub fn new(
        space: &Space,
        obstacles: &[Obstacle],
        walls: bool,
        robot_radius: f64,
    ) -> Result<Environment, PlanError> {
        let raw = crate::occupancy::rasterise(space, obstacles)?;
        Environment::from_occupancy(space, raw, walls, robot_radius)
    }

    /// From an occupancy grid already on `space` (`true` = obstacle).
    pub fn from_occupancy(
        space: &Space,
        raw: Grid<bool>,
        walls: bool,
        robot_radius: f64,
    ) -> Result<Environment, PlanError> {
        let d = fmm::distance(&raw, DistanceMethod::ExactEdt)?;
        drop(raw);
        // Two passes over the distance map, on rayon's pool: the walls and the radius (and
        // the largest clearance, a maximum: the same in any order) in the first, the blocked
        // cells and the scaling in the second.
        let mut clearance = d.into_vec();
        let radius_off = |c: &mut f64| {
            *c -= robot_radius;
            *c
        };
        let max = if walls {
            with_walls(space, &mut clearance, |c, wall| {
                *c = c.min(wall);
                radius_off(c)
            })
        } else {
            clearance
                .par_iter_mut()
                .map(radius_off)
                .reduce(|| f64::NEG_INFINITY, f64::max)
        }
        .max(0.0);
        // max is infinite only when nothing is an obstacle: uniform speed 1.
        let scale = if max.is_finite() && max > 0.0 {
            1.0 / max
        } else {
            0.0
        };
        let blocked: Vec<bool> = clearance
            .par_iter_mut()
            .map(|c| {
                let blocked = *c <= 0.0;
                *c = if blocked {
                    0.0
                } else if scale > 0.0 {
                    *c * scale
                } else {
                    1.0
                };
                blocked
            })
            .collect();
        Ok(Environment {
            blocked: Grid::from_vec(space.shape(), space.cell(), blocked)?,
            w: Grid::from_vec(space.shape(), space.cell(), clearance)?,
            space: space.clone(),
            robot_radius,
        })
    }

    /// The space the maps are laid over.
    pub fn space(&self) -> &Space {
        &self.space
    }

    /// Cells the robot's reference point may not enter (obstacles grown by the radius).
    pub fn blocked(&self) -> &Grid<bool> {
        &self.blocked
    }

    /// How much the obstacles were grown by, space's unit (`robot.radius`).
    pub fn robot_radius(&self) -> f64 {
        self.robot_radius
    }

    /// True if `x` lies outside the grid or in a blocked cell.
    pub fn is_blocked(&self, x: &[f64]) -> bool {
        match self.space.cell_of(x) {
            Some(idx) => {
                let s = self.space.strides();
                let f: usize = (0..self.space.ndim()).map(|a| idx[a] * s[a]).sum();
                self.blocked.data()[f]
            }
            None => true,
        }
    }

    /// The blocked cells and the first wave's W, the environment taken apart (the paper's
    /// learner writes its W in place of this one).
    pub(crate) fn into_maps(self) -> (Grid<bool>, Grid<f64>) {
        (self.blocked, self.w)
    }

    /// The plain FM² velocity map: 0 on blocked cells, growing with the distance to them,
    /// 1 at the farthest cell.
    pub fn w(&self) -> &Grid<f64> {
        &self.w
    }

    /// The saturated FM² map of section II-C, `min(W, sat) / sat`: constant speed 1 once the
    /// robot is far enough from obstacles, slower only near them. The division rescales to
    /// [0, 1]; it multiplies D by a constant and leaves the paths unchanged.
    pub fn saturated(&self, sat: f64) -> Grid<f64> {
        let sat = sat.clamp(f64::MIN_POSITIVE, 1.0);
        self.w.map(|&w| w.min(sat) / sat)
    }

    /// W capped at `sat` without rescaling: the map FM Learning starts from (its maximum is
    /// `sat`, so that adding the demonstrations' map, at most `1 - sat`, reaches 1).
    pub fn capped(&self, sat: f64) -> Grid<f64> {
        self.w.map(|&w| w.min(sat))
    }

    /// Checks that `x` is a usable goal or demonstration point; the problem otherwise.
    pub fn check_free(&self, x: &[f64]) -> Result<(), Problem> {
        if self.is_blocked(x) {
            Err(Problem::InsideObstacle {
                point: x.to_vec(),
                radius: self.robot_radius,
            })
        } else {
            Ok(())
        }
    }
}

/// How the second wave (and the local waves of FM Learning's step 1) are solved: first
/// order, which guarantees what gradient descent relies on (every reachable cell but the
/// source has a face neighbour of strictly lower D), by the `fmm` crate's fastest exact
/// solver for the map's dimension (`Solver::Auto`: block sweeping from 2 axes up, the
/// locked sweep in 1-D), each of which gives Fast Marching's first-order solution to its
/// documented bound `1e-12 max(|T|, 1)`, with the same unreachable cells. Measured (thread
/// CPU, side by side, medians of 3) on the learned W of `box3d.toml` at 200^3: blocks
/// 715 ms, sweep 2816 ms, untidy 3094 ms; the sweep wins on 2-D mazes by about 15 %.
pub const WAVE: fmm::Options = fmm::Options {
    order: fmm::Order::First,
    solver: fmm::Solver::Auto,
};

/// The second wave: arrival time D of a wave from the goal's cell moving at speed `w`.
pub fn second_wave(space: &Space, w: &Grid<f64>, goal: &[f64]) -> Result<Grid<f64>, PlanError> {
    second_wave_until(space, w, goal, &[])
}

/// [`second_wave`] for descents from the cells `targets` (flat indices) only: stops once
/// they are settled ([`fmm::solve_until`]; no targets: the whole wave).
pub fn second_wave_until(
    space: &Space,
    w: &Grid<f64>,
    goal: &[f64],
    targets: &[usize],
) -> Result<Grid<f64>, PlanError> {
    let idx = space
        .cell_index(goal)
        .ok_or_else(|| PlanError::GoalOutside {
            point: goal.to_vec(),
        })?;
    Ok(fmm::solve_until(w, &[Source::at(&idx)], &WAVE, targets)?)
}

/// `d = min(d, distance to the walls)` for every cell (see the module documentation).
pub(crate) fn min_with_walls(space: &Space, d: &mut Grid<f64>) {
    with_walls(space, d.data_mut(), |v, wall| {
        *v = v.min(wall);
        0.0
    });
}

/// Calls `f` with each cell's value in `data` (C order on `space`) and its distance to the
/// walls, rows on rayon's pool; the largest value `f` returns (minus infinity for no cell).
/// Every cell is one call whatever the thread count, and the maximum is the same in any
/// order, so neither depends on it.
fn with_walls(space: &Space, data: &mut [f64], f: impl Fn(&mut f64, f64) -> f64 + Sync) -> f64 {
    let shape = space.shape();
    let cell = space.cell();
    let n = shape.len();
    let last = n - 1;
    let row = shape[last];
    // Distance to the walls along the last axis, the same for every row.
    let along: Vec<f64> = (0..row)
        .map(|k| ((k + 1) as f64).min((row - k) as f64) * cell[last])
        .collect();
    data.par_chunks_mut(row.max(1))
        .enumerate()
        .map(|(r, cells)| {
            // The row's index along each axis but the last, from the last but one up.
            let mut across = f64::INFINITY;
            let mut rest = r;
            for a in (0..last).rev() {
                let i = rest % shape[a];
                rest /= shape[a];
                across = across.min(((i + 1) as f64).min((shape[a] - i) as f64) * cell[a]);
            }
            cells
                .iter_mut()
                .zip(&along)
                .map(|(v, &w)| f(v, w.min(across)))
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .reduce(|| f64::NEG_INFINITY, f64::max)
}

/// Calls `f` with the multi-index of the first cell of every row (all axes but the last) in
/// C order.
pub(crate) fn for_each_row(shape: &[usize], mut f: impl FnMut(&[usize; MAX_DIM])) {
    let n = shape.len();
    let mut prefix = [0usize; MAX_DIM];
    loop {
        f(&prefix);
        let mut a = n - 1;
        loop {
            if a == 0 {
                return;
            }
            a -= 1;
            prefix[a] += 1;
            if prefix[a] < shape[a] {
                break;
            }
            prefix[a] = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A copy of `g` with one extra cell on both ends of every axis, set to `ring`.
    fn pad<T: Copy>(g: &Grid<T>, ring: T) -> Result<Grid<T>, fmm::GridError> {
        let shape: Vec<usize> = g.shape().iter().map(|n| n + 2).collect();
        let mut out = Grid::new(&shape, g.cell(), ring)?;
        let n = g.ndim();
        let (src_strides, dst_strides) = (g.strides().to_vec(), out.strides().to_vec());
        let row = g.shape()[n - 1];
        let src = g.data();
        let dst = out.data_mut();
        for_each_row(g.shape(), |prefix| {
            let s: usize = (0..n - 1).map(|a| prefix[a] * src_strides[a]).sum();
            let d: usize = (0..n - 1)
                .map(|a| (prefix[a] + 1) * dst_strides[a])
                .sum::<usize>()
                + 1;
            dst[d..d + row].copy_from_slice(&src[s..s + row]);
        });
        Ok(out)
    }

    /// The interior of a grid padded by [`pad`].
    fn crop<T: Copy>(g: &Grid<T>) -> Result<Grid<T>, fmm::GridError> {
        let shape: Vec<usize> = g.shape().iter().map(|n| n - 2).collect();
        let n = g.ndim();
        let row = shape[n - 1];
        let mut data = Vec::with_capacity(shape.iter().product());
        let strides = g.strides().to_vec();
        let src = g.data();
        for_each_row(&shape, |prefix| {
            let s: usize = (0..n - 1)
                .map(|a| (prefix[a] + 1) * strides[a])
                .sum::<usize>()
                + 1;
            data.extend_from_slice(&src[s..s + row]);
        });
        Grid::from_vec(&shape, g.cell(), data)
    }

    #[test]
    fn walls_by_minimum_equal_a_padded_distance_transform() {
        // 3-D, uneven cells, a few obstacle cells: the closed form must match an exact
        // distance transform on the grid surrounded by a ring of obstacle cells.
        let s = Space::new(
            &["x".to_string(), "y".to_string(), "z".to_string()],
            &[0.0; 3],
            &[1.0, 0.7, 0.5],
            &[0.1, 0.07, 0.05],
        )
        .unwrap();
        let mut raw = s.grid(false).unwrap();
        for f in [7, 123, 333, 640, 999] {
            raw.data_mut()[f] = true;
        }
        let mut d = fmm::distance(&raw, DistanceMethod::ExactEdt).unwrap();
        min_with_walls(&s, &mut d);
        let reference =
            crop(&fmm::distance(&pad(&raw, true).unwrap(), DistanceMethod::ExactEdt).unwrap())
                .unwrap();
        for (a, b) in d.data().iter().zip(reference.data()) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        // With no obstacle at all the walls alone decide.
        let mut d = fmm::distance(&s.grid(false).unwrap(), DistanceMethod::ExactEdt).unwrap();
        min_with_walls(&s, &mut d);
        assert!((d.get(&[0, 5, 5]).unwrap() - 0.1).abs() < 1e-12);
        assert!((d.get(&[5, 5, 9]).unwrap() - 0.05).abs() < 1e-12);
    }

    fn space(n: usize) -> Space {
        Space::new(
            &["x".to_string(), "y".to_string()],
            &[0.0, 0.0],
            &[n as f64, n as f64],
            &[1.0],
        )
        .unwrap()
    }

    #[test]
    fn pad_and_crop_round_trip() {
        let g = Grid::from_vec(&[2, 3], &[1.0], vec![1, 2, 3, 4, 5, 6]).unwrap();
        let p = pad(&g, 0).unwrap();
        assert_eq!(p.shape(), &[4, 5]);
        assert_eq!(
            p.data(),
            &[0, 0, 0, 0, 0, 0, 1, 2, 3, 0, 0, 4, 5, 6, 0, 0, 0, 0, 0, 0]
        );
        assert_eq!(crop(&p).unwrap(), g);
        let g1 = Grid::from_vec(&[3], &[1.0], vec![7, 8, 9]).unwrap();
        assert_eq!(pad(&g1, 0).unwrap().data(), &[0, 7, 8, 9, 0]);
    }

    #[test]
    fn walls_make_w_peak_in_the_middle() {
        let s = space(9);
        let env = Environment::new(&s, &[], true, 0.0).unwrap();
        let w = env.w();
        // Centre cell (4, 4) is 5 cells from the walls; W is 1 there, 1/5 next to a wall.
        assert!((w.get(&[4, 4]).unwrap() - 1.0).abs() < 1e-12);
        assert!((w.get(&[0, 4]).unwrap() - 0.2).abs() < 1e-12);
        assert!(!env.blocked().data().iter().any(|&b| b));
        // Without walls and obstacles, the speed is uniform.
        let env = Environment::new(&s, &[], false, 0.0).unwrap();
        assert!(env.w().data().iter().all(|&v| v == 1.0));
    }

    #[test]
    fn radius_blocks_cells_near_obstacles_and_walls() {
        let s = space(11);
        let obstacle = Obstacle::Box {
            lower: vec![5.0, 5.0],
            upper: vec![6.0, 6.0],
        };
        let env = Environment::new(&s, &[obstacle], true, 1.5).unwrap();
        let b = |i, j| *env.blocked().get(&[i, j]).unwrap();
        assert!(b(5, 5) && b(6, 5) && b(4, 5) && b(5, 6) && b(6, 6));
        assert!(!b(7, 5) && !b(3, 3), "2 cells away is free");
        // Wall half a cell beyond cell 0: cell 0 (distance 1) is blocked, cell 1 (2) is not.
        assert!(b(0, 3) && !b(1, 3));
        assert_eq!(*env.w().get(&[5, 5]).unwrap(), 0.0);
        let sat = env.saturated(0.5);
        assert!(sat.data().iter().all(|&v| (0.0..=1.0).contains(&v)));
        assert!(sat.data().contains(&1.0));
        let cap = env.capped(0.5);
        assert!(cap.data().iter().all(|&v| v <= 0.5));
    }
}
