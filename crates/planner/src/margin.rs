//! Starts in the robot-radius margin: a start that is free of every obstacle but closer to
//! one (or to a wall) than `robot.radius` lies on a cell the maps block, yet the arm is
//! there and must be able to leave. As FM² does near walls, the path first climbs the first
//! wave's gradient (the distance to the obstacles) out of the margin, cell by cell to the
//! neighbour farthest from any obstacle, and gradient descent on D starts where it is free.
//! A start inside an obstacle itself stays an error, naming the obstacle.

use fmm::DistanceMethod;

use crate::error::PlanError;
use crate::occupancy::Obstacle;
use crate::path::Path;
use crate::plan::Plan;
use crate::space::{MAX_DIM, Pt};
use crate::task::Task;

/// How a start in the margin was left.
#[derive(Debug, Clone, PartialEq)]
pub struct Escape {
    /// The start as given.
    pub from: Vec<f64>,
    /// The first free cell's centre, where gradient descent on D began.
    pub to: Vec<f64>,
    /// The start's distance to the nearest obstacle or wall, space's unit (below
    /// `robot.radius`).
    pub clearance: f64,
    /// `robot.radius`, space's unit.
    pub radius: f64,
}

/// The path from `start` to the goal: gradient descent on D, after leaving the
/// robot-radius margin along the first wave's gradient when the start lies in it.
pub fn path_from(
    task: &Task,
    plan: &Plan,
    start: &[f64],
) -> Result<(Path, Option<Escape>), PlanError> {
    let space = plan.space();
    let free = space
        .cell_index(start)
        .map(|idx| flat(&space.strides(), &idx))
        .is_some_and(|f| plan.is_free(f));
    if free || start.len() != space.ndim() || !space.contains(start) {
        // Free, or a start descent reports better (wrong length, outside the space).
        return plan.path_from(start, &task.path).map(|p| (p, None));
    }
    let (cells, escape) = escape(task, start)?;
    let rest = plan.path_from(&escape.to, &task.path)?;
    // The climb out of the margin, D counting down to the descent's first value so that D
    // still decreases along the whole path.
    let d0 = rest.values().first().copied().unwrap_or(0.0);
    let mut path = Path::new(space.axes().to_vec());
    let mut left: f64 = cells
        .windows(2)
        .map(|w| crate::path::distance(&w[0], &w[1]))
        .sum::<f64>()
        + crate::path::distance(cells.last().map_or(start, |c| c), &escape.to);
    let mut previous: &[f64] = start;
    let climb: Vec<&[f64]> = std::iter::once(start)
        .chain(cells.iter().map(|c| c.as_slice()))
        .collect();
    let mut values: Vec<f64> = climb
        .iter()
        .map(|c| {
            left -= crate::path::distance(previous, c);
            previous = c;
            d0 + left.max(0.0)
        })
        .collect();
    // Strictly above the next value, whatever the rounding: at least one step of f64 up.
    let mut floor = d0;
    for v in values.iter_mut().rev() {
        *v = v.max(floor.next_up());
        floor = *v;
    }
    let mut x: Pt = [0.0; MAX_DIM];
    for (c, v) in climb.iter().zip(values) {
        x[..c.len()].copy_from_slice(c);
        path.push(&x, v);
    }
    for (i, p) in rest.points().enumerate() {
        x[..p.len()].copy_from_slice(p);
        path.push(&x, rest.values().get(i).copied().unwrap_or(0.0));
    }
    path.gradient_steps = rest.gradient_steps;
    path.neighbour_steps = rest.neighbour_steps;
    // The orientation by progress along the whole path, the climb included.
    plan.orient(&mut path);
    Ok((path, Some(escape)))
}

fn flat(strides: &[usize], idx: &[usize]) -> usize {
    idx.iter().zip(strides).map(|(i, s)| i * s).sum()
}

/// The cells climbed (centres, the start's own cell excluded, the free cell last) and the
/// escape; an error for a start inside an obstacle or in a margin with no way out.
fn escape(task: &Task, start: &[f64]) -> Result<(Vec<Vec<f64>>, Escape), PlanError> {
    let space = &task.space;
    let blocked_err = || PlanError::StartBlocked {
        point: start.to_vec(),
    };
    if let Some(name) = obstacle_at(task, start) {
        return Err(PlanError::StartInObstacle {
            point: start.to_vec(),
            obstacle: name,
        });
    }
    // The first wave's distance map again (only for a start in the margin, so the common
    // path keeps no extra map).
    let raw = crate::occupancy::rasterise(space, &task.obstacles)?;
    let mut d = fmm::distance(&raw, DistanceMethod::ExactEdt)?;
    if task.walls {
        crate::fm2::min_with_walls(space, &mut d);
    }
    let strides = space.strides().to_vec();
    let shape = space.shape().to_vec();
    let n = space.ndim();
    let Some(mut idx) = space.cell_index(start) else {
        return Err(blocked_err());
    };
    let r = task.robot_radius;
    let clearance = d.data()[flat(&strides, &idx)];
    let mut cells = Vec::new();
    let mut centre = vec![0.0; n];
    // Each step strictly increases the distance, so the climb ends within the cell count.
    while d.data()[flat(&strides, &idx)] - r <= 0.0 {
        let here = d.data()[flat(&strides, &idx)];
        let mut best: Option<(f64, Vec<usize>)> = None;
        for a in 0..n {
            for up in [false, true] {
                let mut j = idx.clone();
                if up && j[a] + 1 < shape[a] {
                    j[a] += 1;
                } else if !up && j[a] > 0 {
                    j[a] -= 1;
                } else {
                    continue;
                }
                let v = d.data()[flat(&strides, &j)];
                if v > here && best.as_ref().is_none_or(|(b, _)| v > *b) {
                    best = Some((v, j));
                }
            }
        }
        let Some((_, next)) = best else {
            // A margin with no way out: a passage narrower than the robot.
            return Err(blocked_err());
        };
        idx = next;
        space.centre(&idx, &mut centre);
        cells.push(centre.clone());
    }
    let to = cells.last().cloned().unwrap_or_else(|| start.to_vec());
    Ok((
        cells,
        Escape {
            from: start.to_vec(),
            to,
            clearance,
            radius: r,
        },
    ))
}

/// The task's name of the obstacle `x` lies in (`obstacles.box[1]`), if any.
fn obstacle_at(task: &Task, x: &[f64]) -> Option<String> {
    let (mut boxes, mut spheres, mut images) = (0, 0, 0);
    for ob in &task.obstacles {
        match ob {
            Obstacle::Box { lower, upper } => {
                let inside = (0..x.len()).all(|a| lower[a] < x[a] && x[a] < upper[a]);
                if inside {
                    return Some(format!("obstacles.box[{boxes}]"));
                }
                boxes += 1;
            }
            Obstacle::Sphere { centre, radius } => {
                if crate::path::distance(centre, x) < *radius {
                    return Some(format!("obstacles.sphere[{spheres}]"));
                }
                spheres += 1;
            }
            Obstacle::Image(img) => {
                let s = &task.space;
                if x.len() == 2 && img.width > 0 && img.height > 0 {
                    let u = (x[0] - s.lower()[0]) / (s.upper()[0] - s.lower()[0]);
                    let v = (s.upper()[1] - x[1]) / (s.upper()[1] - s.lower()[1]);
                    let c = ((u * img.width as f64) as usize).min(img.width - 1);
                    let r = ((v * img.height as f64) as usize).min(img.height - 1);
                    if img
                        .occupied
                        .get(r * img.width + c)
                        .copied()
                        .unwrap_or(false)
                    {
                        return Some(format!(
                            "obstacles.image[{images}] ({})",
                            img.file.display()
                        ));
                    }
                }
                images += 1;
            }
        }
    }
    None
}
