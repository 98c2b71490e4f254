//! FM Learning's `flow` method: a learner that follows the demonstrated direction.
//!
//! The paper's map (`method = "paper"`, [`mod@crate::learn`]) is isotropic and, where the areas of
//! influence of several demonstrations merge, fastest along the middle of the union: the
//! path takes the fastest lane through the union, hopping between strokes and cutting
//! corners. This learner changes two things:
//!
//! 1. **A tube per demonstration, fastest along it.** The speed along the flow depends on the
//!    distance `d` to the nearest demonstrated cell: `1` up to `aoi`, falling smoothly
//!    (half a cosine) to the saturated FM² map `min(W, sat)` at `2 aoi`. Overlapping tubes
//!    take the nearest demonstration's value, so they never add up to a faster lane between
//!    two demonstrations.
//! 2. **Direction.** Each demonstrated cell keeps the mean of `t tᵀ` over the demonstrated
//!    segments through it (`t` the unit direction, weighted by the segment's length), a
//!    matrix `T` with trace 1; every cell of a tube takes the `T` of its nearest demonstrated
//!    cell. The map is the metric `M = I / F⊥² + (1 / F∥² - 1 / F⊥²) T`: along a demonstrated
//!    direction the speed is `F∥`, across it `F⊥ = max(min(W, sat), across · F∥)`. Where
//!    demonstrations cross, `T` is the mean of their directions and the metric is less
//!    directed. Outside the tubes `M = I / min(W, sat)²`, the saturated FM² map.
//!
//! The metric is stored in [`Metric`]'s compact form: one direction `(T, u)` per
//! demonstrated cell (in the order of their flat indices), each cell `M = α I + β T`, `ω = γ u`
//! (16 bytes a cell). W, the speed along the demonstrated direction, is read back from the
//! metric's coefficients (`speed_along`), so it can be dropped and derived again.
//!
//! The second wave is [`fmm::solve_metric`] on `M`, and the descent follows the metric's
//! direction of steepest descent `M⁻¹ ∇D` ([`crate::descent`]). Obstacles (and the cells the
//! robot radius blocks) are impassable cells of `M`; `smoothing` smooths the tube profile
//! before it is combined, so it can never open an obstacle. `learning.connect` is the
//! paper's step 1 only: here every pair of consecutive points is joined by its segment, and
//! segment cells inside an obstacle are skipped.

use std::borrow::Cow;
use std::collections::HashMap;

use fmm::metric::{packed, packed_len};
use fmm::{Grid, Metric};
use rayon::prelude::*;

use crate::demo::Demonstration;
use crate::error::PlanError;
use crate::filter::{gaussian, sub_box};
use crate::fm2::Environment;
use crate::learn::{Influence, LearnedMap, Stage, marked_box};
use crate::space::{MAX_DIM, Space};
use crate::task::{FORGOTTEN, LearningParams};

/// The tube profile: 1 up to `aoi`, half a cosine down to 0 at `2 aoi`.
fn profile(d: f64, aoi: f64) -> f64 {
    if d <= aoi {
        1.0
    } else if d >= 2.0 * aoi {
        0.0
    } else {
        0.5 * (1.0 + (std::f64::consts::PI * (d - aoi) / aoi).cos())
    }
}

/// Per demonstrated cell: the weighted sums of `t tᵀ` (packed) and of `t` (after it), each
/// segment weighted by its length times its demonstration's weight, their total weight, and
/// the largest weight of a demonstration through the cell.
struct Directions {
    n: usize,
    cells: HashMap<usize, Cell>,
}

/// One demonstrated cell of [`Directions`].
struct Cell {
    sums: Vec<f64>,
    total: f64,
    weight: f64,
}

impl Directions {
    /// Joins consecutive points by their segments, sampled every quarter of the smallest
    /// cell; each free cell a sample falls in gets the segment's direction, weighted by the
    /// sample's share of the segment's length times the demonstration's weight (`weights`,
    /// one per demonstration). The first point of each demonstration is marked even when its
    /// demonstration does not move; a forgotten demonstration (weight below
    /// [`FORGOTTEN`]) marks nothing.
    fn of(
        space: &Space,
        blocked: &Grid<bool>,
        demos: &[Demonstration],
        weights: &[f64],
    ) -> Directions {
        let n = space.ndim();
        let k = packed_len(n);
        let strides = space.strides();
        let mut cells: HashMap<usize, Cell> = HashMap::new();
        let mut add = |x: &[f64], t: &[f64], len: f64, weight: f64| {
            let Some(c) = space.cell_of(x) else {
                return;
            };
            let flat: usize = (0..n).map(|a| c[a] * strides[a]).sum();
            if blocked.data()[flat] {
                return;
            }
            let e = cells.entry(flat).or_insert_with(|| Cell {
                sums: vec![0.0; k + n],
                total: 0.0,
                weight: 0.0,
            });
            let w = len * weight;
            for i in 0..n {
                for j in i..n {
                    e.sums[packed(n, i, j)] += w * t[i] * t[j];
                }
                e.sums[k + i] += w * t[i];
            }
            e.total += w;
            e.weight = e.weight.max(weight);
        };
        for (demo, &weight) in demos.iter().zip(weights) {
            if weight < FORGOTTEN {
                continue;
            }
            add(demo.first(), &[0.0; MAX_DIM][..n], 0.0, weight);
            for (p, q) in demo.points().zip(demo.points().skip(1)) {
                let len = crate::path::distance(p, q);
                if len.is_nan() || len <= 0.0 {
                    continue;
                }
                let mut t = [0.0; MAX_DIM];
                for a in 0..n {
                    t[a] = (q[a] - p[a]) / len;
                }
                let samples = (len / (0.25 * space.min_cell())).ceil().max(1.0) as usize;
                let share = len / samples as f64;
                let mut x = [0.0; MAX_DIM];
                for s in 0..samples {
                    let f = (s as f64 + 0.5) / samples as f64;
                    for a in 0..n {
                        x[a] = p[a] + f * (q[a] - p[a]);
                    }
                    add(&x[..n], &t[..n], share, weight);
                }
            }
        }
        Directions { n, cells }
    }

    /// The largest weight of a demonstration through a demonstrated cell (0 elsewhere).
    fn weight(&self, flat: usize) -> f64 {
        self.cells.get(&flat).map_or(0.0, |c| c.weight)
    }

    /// `T` of a demonstrated cell: the mean direction matrix (trace 1), or `I / n` where no
    /// segment passed (a demonstration that did not move).
    fn tensor(&self, flat: usize, out: &mut [f64]) {
        let n = self.n;
        out.fill(0.0);
        match self.cells.get(&flat) {
            Some(c) if c.total > 0.0 => {
                for (o, s) in out.iter_mut().zip(&c.sums) {
                    *o = s / c.total;
                }
            }
            _ => {
                for a in 0..n {
                    out[packed(n, a, a)] = 1.0 / n as f64;
                }
            }
        }
    }

    /// The mean signed direction of a demonstrated cell (length below 1 where the
    /// demonstrations through it disagree; zero where none moved).
    fn heading(&self, flat: usize, out: &mut [f64]) {
        let k = packed_len(self.n);
        out.fill(0.0);
        if let Some(c) = self.cells.get(&flat)
            && c.total > 0.0
        {
            for (o, s) in out.iter_mut().zip(&c.sums[k..]) {
                *o = s / c.total;
            }
        }
    }
}

/// How much cheaper a tube is to follow the demonstrated way than against it: the drift's
/// dual norm `|ω|_M⁻¹` where the demonstrations through the nearest cell agree. Following
/// costs `(1 - DRIFT) / F∥` per metre, going back `(1 + DRIFT) / F∥`.
pub const DRIFT: f64 = 0.9;

/// W of a `flow` metric's cell: the speed along its demonstrated direction `F∥`, which is
/// `1 / sqrt(α + β)` for the cell's `M = α I + β T` (`α = 1 / F⊥²`, `α + β = 1 / F∥²`), or
/// the speed of an isotropic cell; 0 on an impassable one. The learner writes W so, from the
/// metric's own (`f32`) coefficients, so that a plan can drop W and derive it again
/// ([`speed_map`]) bit for bit.
pub(crate) fn speed_along(metric: &Metric, flat: usize) -> f64 {
    metric
        .coefficients(flat)
        .map_or(0.0, |(alpha, beta)| 1.0 / (alpha + beta).sqrt())
}

/// The W the `flow` learner wrote with `metric`: [`speed_along`] of every cell.
pub(crate) fn speed_map(metric: &Metric) -> Grid<f64> {
    let mut w = metric.layout().map(|_| 0.0);
    write_speeds(metric, w.data_mut());
    w
}

/// [`speed_along`] of every cell of `metric` into `w` (its flat order), on rayon's pool.
fn write_speeds(metric: &Metric, w: &mut [f64]) {
    w.par_iter_mut()
        .enumerate()
        .for_each(|(f, v)| *v = speed_along(metric, f));
}

/// Cells of the box a thread takes at a time for the tube's values.
const RUN: usize = 1 << 14;

/// Steps 1-3 of the `flow` learner: the demonstrated cells and their directions, the box
/// the tubes can reach, and on it each cell's nearest demonstrated cell and tube value.
struct Tubes {
    directions: Directions,
    /// The box: first cell and one past the last, per axis.
    lo: [usize; MAX_DIM],
    hi: [usize; MAX_DIM],
    /// The box's shape and strides (C order).
    local_shape: Vec<usize>,
    local_strides: Vec<usize>,
    /// The nearest demonstrated cell of each cell of the box, as a local index
    /// (`u32::MAX`: none): 4 bytes a cell less than `usize` through the combination.
    near: Vec<u32>,
    /// The tube value on the box (`(1 - sat)` times the profile, weighted, smoothed), as
    /// `f32`: 4 bytes a cell less through the combination, whose metric keeps its
    /// coefficients as `f32` anyway.
    tube: Vec<f32>,
}

impl Tubes {
    /// The tubes, Wp (the demonstrated cells) and the box's cells within `aoi` of one.
    fn of(
        space: &Space,
        blocked: &Grid<bool>,
        demos: &[Demonstration],
        params: &LearningParams,
        progress: &mut dyn FnMut(Stage),
    ) -> Result<(Tubes, Grid<bool>, Grid<bool>), PlanError> {
        let n = space.ndim();
        let (sat, aoi) = (params.sat, params.aoi);
        let total: usize = demos.iter().map(|d| d.len().saturating_sub(1)).sum();
        progress(Stage::Connect { done: 0, total });
        let weights = params.weights(demos.len());
        let directions = Directions::of(space, blocked, demos, &weights);
        let mut wp = space.grid(false)?;
        for &flat in directions.cells.keys() {
            wp.data_mut()[flat] = true;
        }
        progress(Stage::Connect { done: total, total });

        // The box the tubes can reach: demonstrated cells grown by 2 aoi and one cell.
        let (lo, hi) = marked_box(space, directions.cells.keys().copied(), 2.0 * aoi);
        progress(Stage::Distance);
        let local = sub_box(&wp, &lo[..n], &hi[..n])?;
        // The wave takes no more cells than `u32` counts either
        // (`SolveError::TooManyCells`). Refused before the transform, not after it.
        if u32::try_from(local.len()).is_err() {
            return Err(fmm::SolveError::TooManyCells {
                shape: local.shape().to_vec(),
                limit: u32::MAX as usize,
            }
            .into());
        }
        let (dist, near_wide) = fmm::nearest(&local)?;
        // Iterated by reference: collecting from `into_iter` would reuse (and keep) the
        // larger allocation.
        let near: Vec<u32> = near_wide
            .par_iter()
            .map(|&g| u32::try_from(g).unwrap_or(u32::MAX))
            .collect();
        drop(near_wide);
        let local_strides = local.strides().to_vec();
        let local_shape = local.shape().to_vec();
        drop(local);
        let dilated = dist.map(|&d| d <= aoi);
        let mut tubes = Tubes {
            directions,
            lo,
            hi,
            local_shape,
            local_strides,
            near,
            tube: Vec::new(),
        };
        // The tube's height is the weight of its nearest demonstrated cell: a
        // demonstration weighted down by forgetting is a slower lane, in proportion. (In
        // place: the distances are not needed past here.) Runs of cells on rayon's pool;
        // neighbouring cells mostly share their nearest demonstrated cell: its weight is
        // kept for the next cell of the run (one entry, no map).
        let mut tube = dist;
        tube.data_mut()
            .par_chunks_mut(RUN)
            .enumerate()
            .for_each(|(r, run)| {
                let mut last = (usize::MAX, 0.0);
                for (j, v) in run.iter_mut().enumerate() {
                    let weight = match tubes.nearest_of(r * RUN + j) {
                        Some(g) => {
                            if g != last.0 {
                                last = (g, tubes.directions.weight(tubes.global(space, g)));
                            }
                            last.1
                        }
                        _ => 0.0,
                    };
                    *v = (1.0 - sat) * profile(*v, aoi) * weight;
                }
            });
        if params.smoothing > 0.0 {
            progress(Stage::Smooth);
            gaussian(&mut tube, params.smoothing);
        }
        tubes.tube = tube.data().par_iter().map(|&v| v as f32).collect();
        Ok((tubes, wp, dilated))
    }

    /// The local index of the nearest demonstrated cell of local cell `l`, if any.
    fn nearest_of(&self, l: usize) -> Option<usize> {
        self.near
            .get(l)
            .filter(|&&g| g != u32::MAX)
            .map(|&g| g as usize)
    }

    /// A local flat index as the whole grid's.
    fn global(&self, space: &Space, l: usize) -> usize {
        let strides = space.strides();
        (0..space.ndim())
            .map(|a| ((l / self.local_strides[a]) % self.local_shape[a] + self.lo[a]) * strides[a])
            .sum()
    }
}

/// The `flow` learner (see the module documentation), with the maps of its steps for the
/// pictures. Demonstrated points have been checked free by the caller.
pub(crate) fn learn(
    env: &Environment,
    demos: &[Demonstration],
    params: &LearningParams,
    progress: &mut dyn FnMut(Stage),
) -> Result<(Grid<bool>, Influence, LearnedMap), PlanError> {
    let (tubes, wp, dilated) = Tubes::of(env.space(), env.blocked(), demos, params, progress)?;
    let map = combine(Cow::Borrowed(env), &tubes, params, progress)?;
    let space = env.space();
    let n = space.ndim();
    let mut corner = [0; MAX_DIM];
    corner[..n].copy_from_slice(&tubes.lo[..n]);
    let Tubes {
        local_shape, tube, ..
    } = tubes;
    let tube = tube.iter().map(|&v| f64::from(v)).collect();
    let influence = Influence {
        lo: corner,
        dilated,
        map: Grid::from_vec(&local_shape, space.cell(), tube)?,
    };
    Ok((wp, influence, map))
}

/// [`learn`] for a caller that needs only what the second wave runs on: the learned W is
/// written in place of the first wave's (no copy of it: 8 bytes a cell less than [`learn`]
/// at the learner's peak), and Wp and the dilated box are freed before the metric is made.
/// The same W and metric, bit for bit.
pub(crate) fn learn_map(
    env: Environment,
    demos: &[Demonstration],
    params: &LearningParams,
    progress: &mut dyn FnMut(Stage),
) -> Result<LearnedMap, PlanError> {
    let (tubes, wp, dilated) = Tubes::of(env.space(), env.blocked(), demos, params, progress)?;
    drop((wp, dilated));
    combine(Cow::Owned(env), &tubes, params, progress)
}

/// Step 4 of the `flow` learner: the metric (and W) of every cell from the first wave's W
/// and the tubes, the rows of cells on rayon's pool ([`Metric::par_rows`]): the same
/// metric on any number of threads, bit for bit.
fn combine(
    env: Cow<'_, Environment>,
    tubes: &Tubes,
    params: &LearningParams,
    progress: &mut dyn FnMut(Stage),
) -> Result<LearnedMap, PlanError> {
    let space = &env.space().clone();
    let n = space.ndim();
    let sat = params.sat;
    let shape = space.shape();
    let (lo, hi) = (&tubes.lo[..n], &tubes.hi[..n]);
    let directions = &tubes.directions;
    progress(Stage::Combine);
    // M = ic I + (ia - ic) T, ω = c u: one direction table entry `(T, u)` per demonstrated
    // cell, in the order of their flat indices, each with its drift strength; each cell its
    // three coefficients and an index.
    let mut metric = Metric::identity(shape, space.cell())?;
    let mut demonstrated: Vec<usize> = directions.cells.keys().copied().collect();
    demonstrated.sort_unstable();
    let mut table: HashMap<usize, (u32, f64)> = HashMap::with_capacity(demonstrated.len());
    let mut t = vec![0.0; packed_len(n)];
    let mut u = [0.0; MAX_DIM];
    for near in demonstrated {
        directions.heading(near, &mut u[..n]);
        directions.tensor(near, &mut t);
        let dir = metric.add_direction(&t, &u[..n])?;
        // The wave runs from the goal, against the demonstrations: its step `-u` must be
        // the cheap one, so `ω` points along the heading `u`, of dual norm `DRIFT` times the
        // heading's length. Forgetting weighs the drift down with the tube: an old
        // demonstration's pull must not outlast its lane.
        let agree = u[..n].iter().map(|v| v * v).sum::<f64>().sqrt();
        table.insert(near, (dir, DRIFT * agree * directions.weight(near)));
    }
    // The first wave's W, read by the rows, then overwritten with the learned one (its own
    // buffer when `env` is owned).
    let (blocked, mut w) = match env {
        Cow::Borrowed(env) => (Cow::Borrowed(env.blocked()), env.w().clone()),
        Cow::Owned(env) => {
            let (blocked, w) = env.into_maps();
            (Cow::Owned(blocked), w)
        }
    };
    // Cells of the box (their tube value and nearest demonstrated cell) by their local
    // index: per axis the local offset of each coordinate, `usize::MAX` outside the box,
    // summed over the cell's coordinates (kept by an odometer in C order).
    let offsets: Vec<Vec<usize>> = (0..n)
        .map(|a| {
            (0..shape[a])
                .map(|i| {
                    if (lo[a]..hi[a]).contains(&i) {
                        (i - lo[a]) * tubes.local_strides[a]
                    } else {
                        usize::MAX
                    }
                })
                .collect()
        })
        .collect();
    let row_cells = space.strides()[0];
    let (floor, blocked) = (w.data(), blocked.data());
    metric.par_rows(|row| {
        let mut idx = [0usize; MAX_DIM];
        idx[0] = row.first() / row_cells;
        // The last cell's nearest demonstrated cell (local index), its direction and drift:
        // neighbouring cells mostly share it.
        let mut nearest = (usize::MAX, 0u32, 0.0);
        for i in 0..row.len() {
            if i > 0 {
                for a in (1..n).rev() {
                    idx[a] += 1;
                    if idx[a] < shape[a] {
                        break;
                    }
                    idx[a] = 0;
                }
            }
            let f = row.first() + i;
            if blocked[f] {
                row.block(i);
                continue;
            }
            let base = floor[f].min(sat);
            if base.is_nan() || base <= 0.0 {
                row.block(i);
                continue;
            }
            let in_box = idx[..n]
                .iter()
                .zip(&offsets)
                .try_fold(0, |l, (&i, off)| (off[i] != usize::MAX).then(|| l + off[i]));
            let (along, across) = match in_box {
                None => (base, base),
                Some(l) => {
                    let along = (base + f64::from(tubes.tube[l])).min(1.0);
                    (along, base.max(params.across * along).min(along))
                }
            };
            let (ia, ic) = (1.0 / (along * along), 1.0 / (across * across));
            let Some(g) = in_box.and_then(|l| tubes.nearest_of(l)) else {
                row.set_directed(i, ic, 0.0, None, 0.0)?;
                continue;
            };
            if g != nearest.0 {
                // Every nearest cell is a demonstrated one, in the table.
                let Some(&(dir, kappa)) = table.get(&tubes.global(space, g)) else {
                    return Err(fmm::SolveError::BadMetric {
                        cell: idx[..n].to_vec(),
                    });
                };
                nearest = (g, dir, kappa);
            }
            row.set_directed_drift(i, ic, ia - ic, nearest.1, nearest.2)?;
        }
        Ok(())
    })?;
    // W, the speed along the demonstrated direction, from the metric's own coefficients.
    write_speeds(&metric, w.data_mut());
    Ok(LearnedMap {
        w,
        metric: Some(metric),
    })
}
