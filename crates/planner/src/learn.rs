//! FM Learning (the paper's section III-A): the demonstrations bend the FM² velocity map.
//!
//! [`learn`] runs the task's `learning.method`: `"flow"` (the default) is
//! [`crate::flow`], directed tubes around each demonstration; `"paper"` is the paper's six
//! steps, bit for bit, as implemented here:
//!
//! 1. **Connect** the points of each demonstration in the order they were recorded into the
//!    binary map Wp. `connect = "fm2"` (the default, as the paper recommends) joins two
//!    consecutive points by the FM² geodesic between them: a wave from the later point on the
//!    map the learning starts from (W capped at `sat`), then gradient descent from the earlier
//!    one. The wave runs on a window around the pair (margin: the pair's extent, at least 4
//!    cells), grown 4-fold until it connects them or covers the grid; points in the same or
//!    neighbouring cells, where a geodesic and a segment are the same cells, are joined
//!    straight, and so are pairs whose first window has one speed everywhere (W capped at
//!    `sat` away from obstacles), where the geodesic is the segment. `connect = "straight"` joins every pair by its segment (cells that an
//!    obstacle makes impassable are cleared again in step 5).
//! 2. **Dilate** Wp with a disc (ball) of radius `aoi`: the cells whose exact Euclidean
//!    distance to a Wp cell is at most `aoi`.
//! 3. **Fast Marching on the dilated Wp, rescaled to a maximum of `1 - sat`**: a wave from the
//!    *outside* of the dilated region (the cells that are not in it), so the value is the
//!    distance to the edge of the area of influence: 0 outside and at its border, largest
//!    along the middle of the region. Rescaled as `(1 - sat) * dist / max(dist)`. With one
//!    demonstration the ridge is the demonstration itself (distance `aoi`); where the areas of
//!    several demonstrations overlap they merge into one wide region whose ridge runs between
//!    them, which is how a large `aoi` generalises (the paper's Fig. 7 c, d). The distance is
//!    the exact Euclidean one, which Fast Marching approximates. If the dilated region covers
//!    the whole grid, the map is `1 - sat` everywhere.
//! 4. **Add** it to W saturated at `sat` (capped, not rescaled: `min(W, sat)`, whose maximum
//!    is `sat`), so the learned map reaches 1 along the ridge of the area of influence (the
//!    demonstration itself when there is one) away from obstacles, and stays `min(W, sat)`
//!    outside the area of influence.
//! 5. **Restore** the obstacles (and the cells the robot radius blocks) to 0.
//! 6. **Smooth** (optional, `smoothing` = Gaussian sigma in the space's unit, 0 = off), then
//!    apply step 5 again so that smoothing can never open an obstacle.

use std::borrow::Cow;

use fmm::lines::Lines;
use fmm::{DistanceMethod, Grid, Metric, Source};
use rayon::prelude::*;

use crate::demo::Demonstration;
use crate::descent::Field;
use crate::error::{InputError, PlanError};
use crate::filter::{for_box_rows, gaussian, paste, sub_box};
use crate::fm2::Environment;
use crate::space::{Idx, MAX_DIM, Space};
use crate::task::{Connect, LearningParams, Method, PathParams};

/// Every intermediate map of FM Learning (the paper's Fig. 6), and the result.
#[derive(Debug, Clone)]
pub struct Learned {
    /// Step 1: cells the connected demonstrations pass through.
    pub wp: Grid<bool>,
    /// Step 2: Wp dilated by `aoi`.
    pub dilated: Grid<bool>,
    /// Step 3: the gray-scale area-of-influence map, in `[0, 1 - sat]`.
    pub wp_map: Grid<f64>,
    /// Steps 4-6: the learned velocity map, in `[0, 1]`, 0 exactly on blocked cells (for
    /// the `flow` method the speed along the demonstrated direction).
    pub w: Grid<f64>,
    /// The `flow` method's anisotropic metric ([`crate::flow`]); `None` for the paper's
    /// isotropic map, where W alone is the map.
    pub metric: Option<Metric>,
}

/// Where learning has got to, for progress bars.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Step 1: `done` of `total` point pairs connected.
    Connect {
        /// Pairs connected so far, over all demonstrations.
        done: usize,
        /// Consecutive point pairs in all demonstrations.
        total: usize,
    },
    /// Step 2 begins: dilating Wp by `aoi`.
    Dilate,
    /// Step 3 begins: the distance wave inside the area of influence.
    Distance,
    /// Steps 4 and 5 begin: adding to the capped W and restoring the obstacles.
    Combine,
    /// Step 6 begins (only when `smoothing` > 0).
    Smooth,
}

/// What the second wave runs on, without the learning steps' whole-grid maps: for callers
/// that draw no pictures of them ([`learn_map`]).
#[derive(Debug, Clone)]
pub struct LearnedMap {
    /// The learned velocity map, as [`Learned::w`].
    pub w: Grid<f64>,
    /// The `flow` method's metric, as [`Learned::metric`].
    pub metric: Option<Metric>,
}

impl From<Learned> for LearnedMap {
    fn from(learned: Learned) -> LearnedMap {
        LearnedMap {
            w: learned.w,
            metric: learned.metric,
        }
    }
}

/// Steps 2 and 3 on the box the area of influence can reach: the box's first cell, Wp
/// dilated there and the area-of-influence map there (`false` and 0 outside the box).
#[derive(Debug)]
pub(crate) struct Influence {
    pub lo: [usize; MAX_DIM],
    pub dilated: Grid<bool>,
    pub map: Grid<f64>,
}

impl Influence {
    /// The whole-grid dilated Wp and area-of-influence map (for [`Learned`]).
    pub fn whole(&self, space: &Space) -> Result<(Grid<bool>, Grid<f64>), PlanError> {
        let lo = &self.lo[..space.ndim()];
        let mut dilated = space.grid(false)?;
        paste(&mut dilated, lo, &self.dilated);
        let mut map = space.grid(0.0)?;
        paste(&mut map, lo, &self.map);
        Ok((dilated, map))
    }
}

/// Runs the six steps on `env` with the demonstrations. Each demonstrated point must be free
/// (outside the enlarged obstacles); the error names its CSV line.
pub fn learn(
    env: &Environment,
    demos: &[Demonstration],
    params: &LearningParams,
    progress: &mut dyn FnMut(Stage),
) -> Result<Learned, PlanError> {
    let (wp, influence, map) = steps(Cow::Borrowed(env), demos, params, progress)?;
    let (dilated, wp_map) = influence.whole(env.space())?;
    Ok(Learned {
        wp,
        dilated,
        wp_map,
        w: map.w,
        metric: map.metric,
    })
}

/// [`learn`] for a caller that needs only what the second wave runs on: it takes the first
/// wave's map over (the paper's steps 4-6 write the learned W in its place) and makes none of
/// the whole-grid maps of steps 1-3 but Wp (`marcha learn --no-maps`: the whole process
/// peaks at 21 bytes a cell on box3d at 200^3 with the paper's steps, against 38 with
/// [`learn`]). The same W and metric, bit for bit.
pub fn learn_map(
    env: Environment,
    demos: &[Demonstration],
    params: &LearningParams,
    progress: &mut dyn FnMut(Stage),
) -> Result<LearnedMap, PlanError> {
    if params.method == Method::Flow {
        check_demos(&env, demos)?;
        return crate::flow::learn_map(env, demos, params, progress);
    }
    steps(Cow::Owned(env), demos, params, progress).map(|(_, _, map)| map)
}

/// Refuses a demonstrated point that is not free (outside the enlarged obstacles), naming
/// its CSV line.
fn check_demos(env: &Environment, demos: &[Demonstration]) -> Result<(), PlanError> {
    let space = env.space();
    for demo in demos {
        for (i, p) in demo.points().enumerate() {
            if let Err(problem) = env.check_free(p) {
                return Err(InputError {
                    file: demo.file.clone(),
                    line: demo.line(i),
                    field: axes_field(space),
                    problem: Box::new(problem),
                }
                .into());
            }
        }
    }
    Ok(())
}

/// The six steps (or the `flow` learner): Wp, the area of influence on its box, and the map.
/// With `env` owned (the paper's steps), the first wave's W becomes the learned W in place.
fn steps(
    env: Cow<'_, Environment>,
    demos: &[Demonstration],
    params: &LearningParams,
    progress: &mut dyn FnMut(Stage),
) -> Result<(Grid<bool>, Influence, LearnedMap), PlanError> {
    let space = env.space().clone();
    check_demos(&env, demos)?;
    if params.method == Method::Flow {
        // (`learn_map` takes the learner's own path for an owned environment.)
        return crate::flow::learn(&env, demos, params, progress);
    }
    let sat = params.sat;

    // Step 1.
    let mut wp = space.grid(false)?;
    let total: usize = demos.iter().map(|d| d.len().saturating_sub(1)).sum();
    let mut done = 0;
    for demo in demos {
        mark(&space, &mut wp, demo.first());
        for (i, (p, q)) in (1..).zip(demo.points().zip(demo.points().skip(1))) {
            match params.connect {
                Connect::Straight => straight(&space, &mut wp, p, q),
                Connect::Fm2 => {
                    if !geodesic(&space, env.w(), sat, &mut wp, p, q)? {
                        return Err(PlanError::DemoDisconnected {
                            file: demo.file.clone(),
                            from: i - 1,
                            to: i,
                            from_line: demo.line(i - 1),
                            to_line: demo.line(i),
                        });
                    }
                }
            }
            done += 1;
            progress(Stage::Connect { done, total });
        }
    }

    // Steps 2 and 3, on the box around Wp that the area of influence can reach.
    let influence = influence(&space, &wp, params, progress)?;

    // Steps 4 and 5.
    progress(Stage::Combine);
    // W capped at `sat` (`Environment::capped`) in the same pass, not as a map of its own;
    // the area of influence is 0 outside its box, where `min(W, sat) + 0` is `min(W, sat)`
    // (at most 1), so it is added on the box alone.
    let cap = |w: f64, b: bool| if b { 0.0 } else { w.min(sat) };
    let (blocked, mut combined): (Cow<'_, Grid<bool>>, Vec<f64>) = match env {
        Cow::Borrowed(env) => {
            let blocked = env.blocked().data();
            let combined = env
                .w()
                .data()
                .par_iter()
                .zip(blocked)
                .map(|(&w, &b)| cap(w, b))
                .collect();
            (Cow::Borrowed(env.blocked()), combined)
        }
        Cow::Owned(env) => {
            let (blocked, w) = env.into_maps();
            let mut combined = w.into_vec();
            combined
                .par_iter_mut()
                .zip(blocked.data())
                .for_each(|(w, &b)| *w = cap(*w, b));
            (Cow::Owned(blocked), combined)
        }
    };
    let blocked = blocked.data();
    let n = space.ndim();
    let (lo, local_map) = (&influence.lo, &influence.map);
    let size = local_map.shape();
    let row = size[n - 1];
    let src = local_map.data();
    let strides = space.strides();
    for_box_rows(&mut combined, space.shape(), &lo[..n], size, |k, cells| {
        // The flat index of the row's first cell, for its blocked cells.
        let (mut rest, mut first) = (k, lo[n - 1]);
        for a in (0..n - 1).rev() {
            first += (rest % size[a] + lo[a]) * strides[a];
            rest /= size[a];
        }
        let (src, blocked) = (&src[k * row..(k + 1) * row], &blocked[first..first + row]);
        for ((c, &p), &b) in cells.iter_mut().zip(src).zip(blocked) {
            if !b {
                *c = (*c + p).min(1.0);
            }
        }
    });
    let mut w = Grid::from_vec(space.shape(), space.cell(), combined)?;

    // Step 6.
    if params.smoothing > 0.0 {
        progress(Stage::Smooth);
        gaussian(&mut w, params.smoothing);
        w.data_mut()
            .par_iter_mut()
            .zip(blocked)
            .for_each(|(w, &b)| {
                if b {
                    *w = 0.0;
                }
            });
    }
    Ok((wp, influence, LearnedMap { w, metric: None }))
}

/// Steps 2 and 3: Wp dilated by `aoi`, and the distance to the edge of the dilated region
/// rescaled to `[0, 1 - sat]`.
///
/// Both distance transforms run on the box of Wp's cells grown by `aoi` plus one cell (clamped
/// to the grid), not on the whole grid: outside that box no cell is within `aoi` of Wp, so it
/// is not dilated and its map value is 0. Inside, the results are those of the whole grid:
/// the nearest Wp cell of any cell lies in the box; and the box's outermost layer (where it
/// does not touch the grid's border) is outside the dilated region, so for any cell of the
/// box an outside cell beyond the box has a cell of that layer at least as close (clamp its
/// out-of-box coordinates to the box). On the paper's maps the box is a fraction of the grid.
/// The index box `[lo, hi)` of the `marked` cells (flat indices), grown on every side by
/// `reach` and one cell, clamped to the grid; the whole grid when nothing is marked.
pub(crate) fn marked_box(
    space: &Space,
    marked: impl Iterator<Item = usize>,
    reach: f64,
) -> ([usize; MAX_DIM], [usize; MAX_DIM]) {
    let n = space.ndim();
    let shape = space.shape();
    let strides = space.strides();
    let (mut lo, mut hi) = ([usize::MAX; MAX_DIM], [0usize; MAX_DIM]);
    for f in marked {
        for a in 0..n {
            let i = (f / strides[a]) % shape[a];
            lo[a] = lo[a].min(i);
            hi[a] = hi[a].max(i + 1);
        }
    }
    if lo[0] == usize::MAX {
        // No cell marked (cannot happen with free demonstrated points): the whole grid.
        lo = [0; MAX_DIM];
        hi[..n].copy_from_slice(shape);
    }
    for a in 0..n {
        let margin = (reach / space.cell()[a]).ceil() as usize + 1;
        lo[a] = lo[a].saturating_sub(margin);
        hi[a] = (hi[a] + margin).min(shape[a]);
    }
    (lo, hi)
}

fn influence(
    space: &Space,
    wp: &Grid<bool>,
    params: &LearningParams,
    progress: &mut dyn FnMut(Stage),
) -> Result<Influence, PlanError> {
    let n = space.ndim();
    let shape = space.shape();
    let marked = wp
        .data()
        .iter()
        .enumerate()
        .filter(|(_, b)| **b)
        .map(|(f, _)| f);
    let (lo, hi) = marked_box(space, marked, params.aoi);
    let whole = (0..n).all(|a| lo[a] == 0 && hi[a] == shape[a]);
    let (lo, hi) = (&lo[..n], &hi[..n]);
    let local = sub_box(wp, lo, hi)?;

    progress(Stage::Dilate);
    let local_dilated = dilate(&local, params.aoi)?;

    progress(Stage::Distance);
    let outside = local_dilated.map(|&inside| !inside);
    let mut local_map = fmm::distance(&outside, DistanceMethod::ExactEdt)?;
    // The largest finite distance: a maximum, the same whatever order the pool takes.
    let max = local_map
        .data()
        .par_iter()
        .copied()
        .filter(|v| v.is_finite())
        .reduce(|| 0.0, f64::max);
    let everywhere = whole && !outside.data().contains(&true);
    let sat = params.sat;
    local_map.data_mut().par_iter_mut().for_each(|v| {
        *v = if everywhere {
            1.0 - sat
        } else if max > 0.0 {
            (1.0 - sat) * *v / max
        } else {
            0.0
        };
    });
    let mut corner = [0; MAX_DIM];
    corner[..n].copy_from_slice(lo);
    Ok(Influence {
        lo: corner,
        dilated: local_dilated,
        map: local_map,
    })
}

/// Step 2: the cells whose distance to a `true` cell of `wp` is at most `aoi`, exactly as
/// thresholding `fmm::distance(wp, ExactEdt)` at `aoi` decides them.
///
/// In 2-D (the paper's maps) without a distance transform: the transform's first pass (along
/// axis 0) gives each cell `h0^2 d^2`, `d` the cell count to the nearest Wp cell of its
/// column; here that is two scans over the rows (forward, backward) keeping the last Wp row
/// per column, which reads the grid in memory order instead of column by column. The second
/// pass is replaced by its threshold: a cell is dilated when some cell of its row with the
/// first-pass value `g` is `e` cells away and `sqrt(h1^2 e^2 + g) <= aoi`, the transform's
/// own expression; each such cell covers the run of its row it reaches. The transform takes
/// the minimum over the row's cells by a lower envelope of parabolas, which picks the
/// smallest of these values, so the two agree except where two cells tie to the last bit at
/// exactly `aoi` (checked against the transform on the tests' maps and the shipped tasks).
/// The second pass looks each row's cells up in a table of reaches by their row count, so
/// the whole step is three integer scans of the box: learn+D+path CPU time 34 -> 29.5 ms on
/// fig7-aoi30, 23 -> 20.5 ms on fig10 (criterion medians, side by side). Other dimensions
/// use the transform.
fn dilate(wp: &Grid<bool>, aoi: f64) -> Result<Grid<bool>, PlanError> {
    if wp.ndim() != 2 {
        let to_wp = fmm::distance(wp, DistanceMethod::ExactEdt)?;
        return Ok(to_wp.map(|&d| d <= aoi));
    }
    let (rows, cols) = (wp.shape()[0], wp.shape()[1]);
    let (h0, h1) = (wp.cell()[0], wp.cell()[1]);
    let (h0sq, h1sq) = (h0 * h0, h1 * h1);
    let data = wp.data();
    // First pass: d[i][j], the rows from cell (i, j) to the nearest Wp cell of column j
    // (u32::MAX when none); the transform's value there is `h0^2 d^2`. By strips of
    // columns on rayon's pool.
    const NONE: u32 = u32::MAX;
    let mut d = vec![NONE; rows * cols];
    fmm::lines::groups(&mut d, &[rows, cols], 0, 1)
        .into_par_iter()
        .for_each(|group| {
            let (offset, stride, mut strip) = match group {
                Lines::Strip {
                    offset,
                    stride,
                    rows,
                } => (offset, stride, rows),
                // One column: the one line, a cell a row.
                Lines::Contiguous { offset, data } => (offset, 1, data.chunks_mut(1).collect()),
            };
            let w = strip.first().map_or(0, |r| r.len());
            let at = |i: usize| &data[offset + i * stride..offset + i * stride + w];
            let mut last = vec![NONE; w];
            for (i, out) in strip.iter_mut().enumerate() {
                for ((o, &m), l) in out.iter_mut().zip(at(i)).zip(last.iter_mut()) {
                    if m {
                        *l = i as u32;
                    }
                    if *l != NONE {
                        *o = i as u32 - *l;
                    }
                }
            }
            last.fill(NONE);
            for (i, out) in strip.iter_mut().enumerate().rev() {
                for ((o, &m), l) in out.iter_mut().zip(at(i)).zip(last.iter_mut()) {
                    if m {
                        *l = i as u32;
                    }
                    if *l != NONE {
                        *o = (*o).min(*l - i as u32);
                    }
                }
            }
        });
    // How far along its row a cell `d` rows from Wp reaches: the largest `e` with
    // `sqrt(h1^2 e^2 + h0^2 d^2) <= aoi`, the transform's own expression; none past the
    // first `d` that reaches nothing.
    let reaches = |e: usize, d: u32| {
        let (e, d) = (e as f64, d as f64);
        (h1sq * e * e + h0sq * d * d).sqrt() <= aoi
    };
    let mut reach: Vec<usize> = Vec::new();
    while reach.len() < rows && reaches(0, reach.len() as u32) {
        let g = h0sq * (reach.len() as f64).powi(2);
        let guess = ((aoi * aoi - g).max(0.0) / h1sq).sqrt().floor();
        let mut e = if guess.is_finite() {
            (guess as usize).min(cols)
        } else {
            cols
        };
        let dv = reach.len() as u32;
        while e > 0 && !reaches(e, dv) {
            e -= 1;
        }
        while e < cols && reaches(e + 1, dv) {
            e += 1;
        }
        reach.push(e);
    }
    // Second pass, thresholded: the union of the runs the cells of a row reach, by the
    // farthest end of a run starting at each cell and one sweep; rows on rayon's pool.
    let mut dilated = vec![false; rows * cols];
    dilated
        .par_chunks_mut(cols)
        .zip(d.par_chunks(cols))
        .for_each_init(
            || vec![0usize; cols],
            |ends, (out, dr)| {
                ends.fill(0);
                let mut any = false;
                for (v, &dv) in dr.iter().enumerate() {
                    if let Some(&e) = reach.get(dv as usize) {
                        let lo = v.saturating_sub(e);
                        ends[lo] = ends[lo].max((v + e + 1).min(cols));
                        any = true;
                    }
                }
                if !any {
                    return;
                }
                let mut end = 0;
                for (j, (o, &e)) in out.iter_mut().zip(ends.iter()).enumerate() {
                    end = end.max(e);
                    *o = j < end;
                }
            },
        );
    Ok(Grid::from_vec(wp.shape(), wp.cell(), dilated)?)
}

/// True when every cell of `speed` has the same, non-zero speed.
fn uniform(speed: &Grid<f64>) -> bool {
    let data = speed.data();
    data.first()
        .is_some_and(|&v| v > 0.0 && data.iter().all(|&w| w == v))
}

/// The field name used for a demonstrated point: its columns, `x,z`.
fn axes_field(space: &Space) -> String {
    space
        .axes()
        .iter()
        .map(|a| a.name.as_str())
        .collect::<Vec<_>>()
        .join(",")
}

fn flat(space: &Space, idx: &Idx) -> usize {
    let s = space.strides();
    (0..space.ndim()).map(|a| idx[a] * s[a]).sum()
}

fn mark(space: &Space, wp: &mut Grid<bool>, p: &[f64]) {
    if let Some(c) = space.cell_of(p) {
        wp.data_mut()[flat(space, &c)] = true;
    }
}

/// Marks the cells along the segment `p`-`q`, sampled every quarter of the smallest cell.
fn straight(space: &Space, wp: &mut Grid<bool>, p: &[f64], q: &[f64]) {
    let n = space.ndim();
    let len = crate::path::distance(p, q);
    let k = (len / (0.25 * space.min_cell())).ceil().max(1.0) as usize;
    let mut x = [0.0; MAX_DIM];
    for i in 0..=k {
        let f = i as f64 / k as f64;
        for a in 0..n {
            x[a] = p[a] + f * (q[a] - p[a]);
        }
        mark(space, wp, &x[..n]);
    }
}

/// Marks the FM² geodesic from `p` to `q` on the speed map `w` capped at `sat` (capped on
/// each window only); false when no free passage joins them.
fn geodesic(
    space: &Space,
    w: &Grid<f64>,
    sat: f64,
    wp: &mut Grid<bool>,
    p: &[f64],
    q: &[f64],
) -> Result<bool, PlanError> {
    let n = space.ndim();
    let (Some(cp), Some(cq)) = (space.cell_of(p), space.cell_of(q)) else {
        return Ok(false);
    };
    let cheb = (0..n).map(|a| cp[a].abs_diff(cq[a])).max().unwrap_or(0);
    if cheb <= 1 {
        straight(space, wp, p, q);
        return Ok(true);
    }
    let mut margin = cheb.max(4);
    loop {
        let (mut lo, mut hi) = ([0; MAX_DIM], [0; MAX_DIM]);
        let mut whole = true;
        for a in 0..n {
            lo[a] = cp[a].min(cq[a]).saturating_sub(margin);
            hi[a] = (cp[a].max(cq[a]) + margin + 1).min(space.shape()[a]);
            whole &= lo[a] == 0 && hi[a] == space.shape()[a];
        }
        let mut local_speed = sub_box(w, &lo[..n], &hi[..n])?;
        for v in local_speed.data_mut() {
            *v = v.min(sat);
        }
        if uniform(&local_speed) {
            // At one speed everywhere around the pair the geodesic is the segment (a
            // first-order wave's descent only approximates it to within a cell).
            straight(space, wp, p, q);
            return Ok(true);
        }
        let window = space.window(&lo[..n], &hi[..n]);
        let mut source = vec![0; n];
        for a in 0..n {
            source[a] = cq[a] - lo[a];
        }
        let d = fmm::solve(&local_speed, &[Source::at(&source)], &crate::fm2::WAVE)?;
        let field = Field::new(&window, &d, &local_speed);
        let reach = field.value(p).is_some_and(f64::is_finite);
        if reach {
            let params = PathParams {
                step: 0.5 * space.min_cell(),
                tolerance: space.min_cell(),
            };
            let path = field.descend(p, q, &params)?;
            for (a, b) in path.points().zip(path.points().skip(1)) {
                straight(space, wp, a, b);
            }
            return Ok(true);
        }
        if whole {
            return Ok(false);
        }
        margin *= 4;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps 2 and 3 on the whole grid, as the paper states them.
    fn influence_on_the_whole_grid(
        wp: &Grid<bool>,
        params: &LearningParams,
    ) -> (Grid<bool>, Grid<f64>) {
        let to_wp = fmm::distance(wp, DistanceMethod::ExactEdt).unwrap();
        let dilated = to_wp.map(|&d| d <= params.aoi);
        let outside = dilated.map(|&inside| !inside);
        let mut map = fmm::distance(&outside, DistanceMethod::ExactEdt).unwrap();
        let max = map
            .data()
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max);
        let everywhere = !outside.data().contains(&true);
        for v in map.data_mut() {
            *v = if everywhere {
                1.0 - params.sat
            } else {
                (1.0 - params.sat) * *v / max
            };
        }
        (dilated, map)
    }

    fn params(aoi: f64) -> LearningParams {
        LearningParams {
            aoi,
            sat: 0.4,
            smoothing: 0.0,
            connect: Connect::Straight,
            method: Method::Paper,
            across: 1.0,
            forget: 1.0,
        }
    }

    fn dilation_by_the_transform(wp: &Grid<bool>, aoi: f64) -> Grid<bool> {
        fmm::distance(wp, DistanceMethod::ExactEdt)
            .unwrap()
            .map(|&d| d <= aoi)
    }

    #[test]
    fn the_dilation_equals_the_thresholded_distance_transform() {
        // Scattered cells and a diagonal run, square and uneven cells, radii on and off
        // whole cell counts (where the rounding of the transform decides the border).
        for cell in [[0.001, 0.001], [0.01, 0.02], [0.003, 0.001]] {
            let mut wp = Grid::new(&[60, 45], &cell, false).unwrap();
            for k in 0..40 {
                wp.data_mut()[(k * 37 + 11) % (60 * 45)] = true;
                *wp.get_mut(&[k, k]).unwrap() = true;
            }
            for aoi in [
                0.0, 0.001, 0.003, 0.005, 0.0071, 0.01, 0.02, 0.03, 0.035, 1.0,
            ] {
                let mine = dilate(&wp, aoi).unwrap();
                let want = dilation_by_the_transform(&wp, aoi);
                assert_eq!(mine, want, "cell {cell:?} aoi {aoi}");
            }
        }
        // No Wp cell: nothing dilated.
        let empty = Grid::new(&[5, 7], &[0.1], false).unwrap();
        assert!(!dilate(&empty, 1.0).unwrap().data().contains(&true));
    }

    #[test]
    fn the_dilation_of_the_shipped_demonstrations_equals_the_transform() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tasks");
        for name in ["fig7-aoi10.toml", "fig7-aoi30.toml", "fig10.toml"] {
            let task = crate::task::Task::load(&dir.join(name)).unwrap();
            let mut wp = task.space.grid(false).unwrap();
            for demo in &task.demonstrations {
                for (p, q) in demo.points().zip(demo.points().skip(1)) {
                    straight(&task.space, &mut wp, p, q);
                }
            }
            let aoi = task.learning.as_ref().unwrap().aoi;
            let mine = dilate(&wp, aoi).unwrap();
            assert_eq!(mine, dilation_by_the_transform(&wp, aoi), "{name}");
            assert!(
                mine.data().iter().filter(|&&b| b).count() > 10_000,
                "{name}"
            );
        }
    }

    #[test]
    fn learning_only_the_map_gives_the_same_map() {
        // `learn_map` takes the first wave's W over and skips the pictures' maps: the same W
        // and metric as `learn`, bit for bit, for both methods, with and without smoothing.
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tasks");
        for (name, method, smoothing) in [
            ("fig10.toml", Method::Paper, 0.0),
            ("fig10.toml", Method::Paper, 0.003),
            ("fig7-aoi10.toml", Method::Flow, 0.0),
            ("box3d.toml", Method::Paper, 0.01),
            ("box3d.toml", Method::Flow, 0.01),
        ] {
            let task = crate::task::Task::load(&dir.join(name)).unwrap();
            let mut params = task.learning.clone().unwrap();
            params.method = method;
            params.smoothing = smoothing;
            let env = Environment::from_task(&task).unwrap();
            let full = learn(&env, &task.demonstrations, &params, &mut |_| {}).unwrap();
            let map = learn_map(env, &task.demonstrations, &params, &mut |_| {}).unwrap();
            let bits = |g: &Grid<f64>| g.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&map.w), bits(&full.w), "{name} {method:?}");
            assert_eq!(map.metric, full.metric, "{name} {method:?}");
            assert_eq!(map.metric.is_some(), method == Method::Flow);
            assert!(full.wp_map.data().iter().any(|&v| v > 0.0), "{name}");
        }
    }

    #[test]
    fn the_first_wave_and_the_six_steps_on_threads_equal_one_thread_bit_for_bit() {
        // The shipped 2-D task (500 x 500) and the 3-D one (40^3) by the paper's steps with
        // smoothing, and by the `flow` learner (its tubes and its metric's rows on the
        // pool): every map on 2 and 3 threads as on 1 (3 splits the lines unevenly).
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tasks");
        let pool = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
        };
        for (name, method, smoothing) in [
            ("fig10.toml", Method::Paper, 0.0),
            ("fig10.toml", Method::Paper, 0.003),
            ("box3d.toml", Method::Paper, 0.01),
            ("fig10.toml", Method::Flow, 0.003),
            ("box3d.toml", Method::Flow, 0.01),
        ] {
            let task = crate::task::Task::load(&dir.join(name)).unwrap();
            let mut params = task.learning.clone().unwrap();
            params.method = method;
            params.smoothing = smoothing;
            let run = |threads| {
                pool(threads).install(|| {
                    let env = Environment::from_task(&task).unwrap();
                    let learned = learn(&env, &task.demonstrations, &params, &mut |_| {}).unwrap();
                    (env, learned)
                })
            };
            let (env1, one) = run(1);
            assert!(
                one.dilated.data().iter().filter(|&&b| b).count() > 1000,
                "{name}"
            );
            for threads in [2, 3] {
                let (env, many) = run(threads);
                let same = |a: &Grid<f64>, b: &Grid<f64>| {
                    a.data()
                        .iter()
                        .zip(b.data())
                        .all(|(x, y)| x.to_bits() == y.to_bits())
                };
                assert!(same(env.w(), env1.w()), "{name} W, {threads} threads");
                assert_eq!(env.blocked(), env1.blocked(), "{name} {threads} threads");
                assert_eq!(many.wp, one.wp, "{name} {threads} threads");
                assert_eq!(many.dilated, one.dilated, "{name} {threads} threads");
                assert!(same(&many.wp_map, &one.wp_map), "{name} {threads} threads");
                assert!(same(&many.w, &one.w), "{name} {threads} threads");
                assert_eq!(many.metric, one.metric, "{name} {threads} threads");
                assert_eq!(many.metric.is_some(), method == Method::Flow, "{name}");
            }
        }
    }

    #[test]
    fn the_first_disconnected_pair_is_the_error_on_any_number_of_threads() {
        // A wall across the space; the demonstration crosses it from point 19 to 20 and
        // back from 29 to 30: the error is the first, on any pool (the local waves of
        // step 1 run on it), with the pairs before it reported in order.
        let names = ["x".to_string(), "z".to_string()];
        let space = Space::new(&names, &[0.0; 2], &[1.0, 1.0], &[0.01]).unwrap();
        let wall = crate::occupancy::Obstacle::Box {
            lower: vec![0.45, 0.0],
            upper: vec![0.55, 1.0],
        };
        let env = Environment::new(&space, &[wall], true, 0.0).unwrap();
        let mut points = Vec::new();
        for i in 0..40 {
            let x = if (20..30).contains(&i) { 0.8 } else { 0.2 };
            points.extend([x, 0.1 + 0.02 * i as f64]);
        }
        let file = std::path::Path::new("demo.csv");
        let demo = Demonstration::from_points(file, 2, points).unwrap();
        let mut p = params(0.05);
        p.connect = Connect::Fm2;
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut reported = Vec::new();
            let err = pool
                .install(|| {
                    learn(&env, std::slice::from_ref(&demo), &p, &mut |s| {
                        reported.push(s)
                    })
                })
                .unwrap_err();
            match err {
                PlanError::DemoDisconnected {
                    from,
                    to,
                    from_line,
                    to_line,
                    ..
                } => assert_eq!((from, to, from_line, to_line), (19, 20, 21, 22)),
                other => panic!("{threads} threads: {other}"),
            }
            // The 19 pairs before it, each reported once, in order.
            let want: Vec<Stage> = (1..=19)
                .map(|done| Stage::Connect { done, total: 39 })
                .collect();
            assert_eq!(reported, want, "{threads} threads");
        }
    }

    #[test]
    fn the_area_of_influence_on_its_box_equals_the_whole_grid_one() {
        let names = |n: &[&str]| n.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let cases = [
            // 2-D, Wp in the middle, near a corner, and an aoi that covers everything.
            (
                Space::new(&names(&["x", "z"]), &[0.0; 2], &[1.0, 0.8], &[0.01, 0.02]).unwrap(),
                vec![vec![0.5, 0.4], vec![0.55, 0.42], vec![0.6, 0.3]],
                0.07,
            ),
            (
                Space::new(&names(&["x", "z"]), &[0.0; 2], &[1.0, 0.8], &[0.01]).unwrap(),
                vec![vec![0.02, 0.01], vec![0.1, 0.05]],
                0.1,
            ),
            (
                Space::new(&names(&["x", "z"]), &[0.0; 2], &[0.2, 0.2], &[0.01]).unwrap(),
                vec![vec![0.1, 0.1]],
                0.5,
            ),
            (
                Space::new(&names(&["x", "y", "z"]), &[0.0; 3], &[0.4; 3], &[0.01]).unwrap(),
                vec![vec![0.2, 0.1, 0.3], vec![0.25, 0.12, 0.31]],
                0.05,
            ),
        ];
        for (space, points, aoi) in cases {
            let mut wp = space.grid(false).unwrap();
            for pair in points.windows(2) {
                straight(&space, &mut wp, &pair[0], &pair[1]);
            }
            mark(&space, &mut wp, &points[0]);
            let p = params(aoi);
            let (dilated, map) = influence(&space, &wp, &p, &mut |_| {})
                .unwrap()
                .whole(&space)
                .unwrap();
            let (want_dilated, want_map) = influence_on_the_whole_grid(&wp, &p);
            assert_eq!(dilated, want_dilated, "aoi {aoi}");
            assert!(dilated.data().contains(&true));
            for (a, b) in map.data().iter().zip(want_map.data()) {
                assert_eq!(a, b, "aoi {aoi}");
            }
            assert!(map.data().iter().any(|&v| v > 0.0));
        }
    }
}
