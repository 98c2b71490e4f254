//! Gradient descent on the arrival-time map D: the path from a start to the goal.
//!
//! The path's Lyapunov function is `V(x)`: the multilinear interpolation of D over the 2^n
//! cell centres around `x` where they are all reachable, and D of the cell holding `x`
//! otherwise (next to an obstacle). Every accepted step lowers V strictly, so the path can
//! neither cycle nor stall:
//!
//! 1. *Gradient step*: move `step` (then `step/2`, `/4`, `/8`) against the multilinearly
//!    interpolated gradient of D (central differences at the cell centres, one-sided next to
//!    unreachable cells). Accepted only if the new point lies inside the bounds, every cell in
//!    the index box between the old and the new cell is free (so the segment cannot clip an
//!    obstacle corner), its interpolation stencil is fully reachable, and V drops by at least
//!    `MIN_DROP * length`.
//!    With a [`Metric`] (FM Learning's `flow` method) the step follows `M⁻¹ (∇D - ω)`
//!    instead, the characteristic of the anisotropic eikonal equation `|∇D - ω|_M⁻¹ = 1`
//!    (`ω` the metric's drift, zero without one).
//! 2. *Neighbour step* (near the goal, where the interpolated gradient is poor, next to
//!    obstacles, and on plateaus): jump to the centre of the cell, among the cells within the
//!    solver's reach around the current one (the 3^n block; 5 x 5 with a 2-D metric, see
//!    [`Metric::reach`]), of steepest descent `(V(x) - D(m)) / |x - centre(m)|` with
//!    `D(m) < V(x)` and a free index box between the two cells.
//!
//! Why a neighbour step always exists: at a cell centre, `V = D(cell)`, and both solvers give
//! a cell a time larger than that of a neighbour within their reach it was computed from,
//! with a free box between the two. At any other accepted point the stencil is complete, so
//! V is a convex combination of the stencil's D values, all within the 3^n neighbourhood and
//! in one free box: either one of them is lower than V, or all equal V, and then the cell's
//! own centre argument applies.
//! With a finite number of cells and a minimum drop per gradient step, the descent from any
//! reachable cell ends at the goal. The path stops as soon as it is in the goal's cell or
//! within `tolerance` of the goal with a free box between them; its last point is the goal
//! itself, where D is 0 by definition (the second wave's source).

use fmm::{Grid, Metric};

use crate::error::PlanError;
use crate::occupancy::for_each_in_box;
use crate::path::{Path, distance};
use crate::space::{Idx, MAX_DIM, Pt, Space};
use crate::task::PathParams;

/// Smallest drop of V per unit length a gradient step must achieve. D's slope along its
/// gradient is `1 / W >= 1`, so this only rejects steps that overshoot or skim an edge.
pub const MIN_DROP: f64 = 1e-3;

/// Interpolation fractions this close to 0 or 1 snap to the cell centre, so that the centre
/// of a cell has exactly its cell's value.
const SNAP: f64 = 1e-9;

/// D and W (or a metric) over a space, ready for descent.
#[derive(Debug, Clone, Copy)]
pub struct Field<'a> {
    space: &'a Space,
    d: &'a [f64],
    obstacles: Obstacles<'a>,
    strides: Idx,
    ndim: usize,
    metric: Option<&'a Metric>,
}

/// Where a [`Field`]'s obstacles are.
#[derive(Debug, Clone, Copy)]
enum Obstacles<'a> {
    /// W's cells of speed 0.
    Speed(&'a [f64]),
    /// The metric's impassable cells.
    Metric(&'a Metric),
}

impl Obstacles<'_> {
    fn free(&self, flat: usize) -> bool {
        match self {
            Obstacles::Speed(w) => w.get(flat).is_some_and(|&v| v > 0.0),
            Obstacles::Metric(m) => !m.is_blocked(flat),
        }
    }
}

/// The 2^k cells whose centres surround a point, with their weights.
struct Stencil {
    base: Idx,
    frac: Pt,
    active: [usize; MAX_DIM],
    nactive: usize,
}

impl<'a> Field<'a> {
    /// `d` and `w` must lie on `space`'s grid; cells with `w == 0` are obstacles.
    pub fn new(space: &'a Space, d: &'a Grid<f64>, w: &'a Grid<f64>) -> Field<'a> {
        Field {
            space,
            d: d.data(),
            obstacles: Obstacles::Speed(w.data()),
            strides: space.strides(),
            ndim: space.ndim(),
            metric: None,
        }
    }

    /// D under a metric: descends along the metric's direction of steepest descent
    /// `M⁻¹ ∇D` (the characteristic of the anisotropic eikonal equation) instead of `∇D`.
    /// `d` and `metric` must lie on `space`'s grid; the metric's impassable cells are the
    /// obstacles.
    pub fn on_metric(space: &'a Space, d: &'a Grid<f64>, metric: &'a Metric) -> Field<'a> {
        Field {
            space,
            d: d.data(),
            obstacles: Obstacles::Metric(metric),
            strides: space.strides(),
            ndim: space.ndim(),
            metric: Some(metric),
        }
    }

    fn flat(&self, idx: &Idx) -> usize {
        (0..self.ndim).map(|a| idx[a] * self.strides[a]).sum()
    }

    /// D of the cell at `idx`.
    fn d_at(&self, idx: &Idx) -> f64 {
        self.d[self.flat(idx)]
    }

    fn stencil(&self, x: &[f64]) -> Stencil {
        let mut s = Stencil {
            base: [0; MAX_DIM],
            frac: [0.0; MAX_DIM],
            active: [0; MAX_DIM],
            nactive: 0,
        };
        for a in 0..self.ndim {
            let n = self.space.shape()[a];
            let u = self.space.grid_coord(x, a).clamp(0.0, (n - 1) as f64);
            let i0 = (u.floor() as usize).min(n.saturating_sub(2));
            let f = u - i0 as f64;
            if f <= SNAP || n == 1 {
                s.base[a] = i0;
            } else if f >= 1.0 - SNAP {
                s.base[a] = i0 + 1;
            } else {
                s.base[a] = i0;
                s.frac[a] = f;
                s.active[s.nactive] = a;
                s.nactive += 1;
            }
        }
        s
    }

    /// Calls `f(corner, weight)` for each corner of the stencil with a non-zero weight.
    fn corners(&self, s: &Stencil, mut f: impl FnMut(&Idx, f64)) {
        for bits in 0..(1usize << s.nactive) {
            let mut idx = s.base;
            let mut wgt = 1.0;
            for k in 0..s.nactive {
                let a = s.active[k];
                if bits & (1 << k) != 0 {
                    idx[a] += 1;
                    wgt *= s.frac[a];
                } else {
                    wgt *= 1.0 - s.frac[a];
                }
            }
            f(&idx, wgt);
        }
    }

    /// Multilinear interpolation of D at `x`; `None` if a stencil cell is unreachable.
    pub fn interpolate(&self, x: &[f64]) -> Option<f64> {
        let s = self.stencil(x);
        let mut v = 0.0;
        let mut ok = true;
        self.corners(&s, |idx, w| {
            let d = self.d_at(idx);
            if d.is_finite() {
                v += w * d;
            } else {
                ok = false;
            }
        });
        ok.then_some(v)
    }

    /// The path's Lyapunov function V (see the module documentation); `None` outside the grid
    /// or in an unreachable cell.
    pub fn value(&self, x: &[f64]) -> Option<f64> {
        if let Some(v) = self.interpolate(x) {
            return Some(v);
        }
        let c = self.space.cell_of(x)?;
        let d = self.d_at(&c);
        d.is_finite().then_some(d)
    }

    /// Interpolated gradient of D at `x` into `g`; false where the stencil is incomplete.
    fn gradient(&self, x: &[f64], g: &mut Pt) -> bool {
        let s = self.stencil(x);
        *g = [0.0; MAX_DIM];
        let mut ok = true;
        self.corners(&s, |idx, w| {
            let dc = self.d_at(idx);
            if !dc.is_finite() {
                ok = false;
                return;
            }
            for a in 0..self.ndim {
                let h = self.space.cell()[a];
                let mut lo = *idx;
                let mut hi = *idx;
                let dm = if idx[a] > 0 {
                    lo[a] -= 1;
                    self.d_at(&lo)
                } else {
                    f64::INFINITY
                };
                let dp = if idx[a] + 1 < self.space.shape()[a] {
                    hi[a] += 1;
                    self.d_at(&hi)
                } else {
                    f64::INFINITY
                };
                let slope = match (dm.is_finite(), dp.is_finite()) {
                    (true, true) => (dp - dm) / (2.0 * h),
                    (false, true) => (dp - dc) / h,
                    (true, false) => (dc - dm) / h,
                    (false, false) => 0.0,
                };
                g[a] += w * slope;
            }
        });
        ok
    }

    /// True if every cell in the index box spanned by `a` and `b` is free.
    fn box_free(&self, a: &Idx, b: &Idx) -> bool {
        let (mut lo, mut hi) = ([0; MAX_DIM], [0; MAX_DIM]);
        for k in 0..self.ndim {
            lo[k] = a[k].min(b[k]);
            hi[k] = a[k].max(b[k]);
        }
        let mut free = true;
        for_each_in_box(self.ndim, &lo, &hi, |idx| {
            free &= self.obstacles.free(self.flat(idx));
        });
        free
    }

    fn gradient_step(&self, x: &Pt, cx: &Idx, v: f64, step: f64) -> Option<(Pt, Idx, f64)> {
        let n = self.ndim;
        let mut g = [0.0; MAX_DIM];
        if !self.gradient(&x[..n], &mut g) {
            return None;
        }
        if let Some(m) = self.metric {
            let here = self.flat(cx);
            if let Some(omega) = m.drift(here) {
                for a in 0..n {
                    g[a] -= omega[a];
                }
            }
            let mut raised = [0.0; MAX_DIM];
            if !m.raise(here, &g[..n], &mut raised[..n]) {
                return None;
            }
            g = raised;
        }
        let norm = g[..n].iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(norm.is_finite() && norm > 0.0) {
            return None;
        }
        let mut s = step;
        for _ in 0..4 {
            let mut y = *x;
            for a in 0..n {
                y[a] -= s * g[a] / norm;
            }
            if self.space.contains(&y[..n])
                && let Some(cy) = self.space.cell_of(&y[..n])
                && self.box_free(cx, &cy)
                && let Some(vy) = self.interpolate(&y[..n])
                && vy < v - MIN_DROP * s
            {
                return Some((y, cy, vy));
            }
            s *= 0.5;
        }
        None
    }

    fn neighbour_step(&self, x: &Pt, cx: &Idx, v: f64) -> Option<(Pt, Idx, f64)> {
        let n = self.ndim;
        let reach = self.metric.map_or(1, Metric::reach);
        let (mut lo, mut hi) = ([0; MAX_DIM], [0; MAX_DIM]);
        for a in 0..n {
            lo[a] = cx[a].saturating_sub(reach);
            hi[a] = (cx[a] + reach).min(self.space.shape()[a] - 1);
        }
        let mut best: Option<(f64, Idx, f64)> = None;
        let mut centre = [0.0; MAX_DIM];
        for_each_in_box(n, &lo, &hi, |m| {
            let dm = self.d_at(m);
            if !(dm.is_finite() && dm < v) {
                return;
            }
            self.space.centre(&m[..n], &mut centre);
            let slope = (v - dm) / distance(&x[..n], &centre[..n]).max(f64::MIN_POSITIVE);
            if best.is_none_or(|(s, _, _)| slope > s) && self.box_free(cx, m) {
                best = Some((slope, *m, dm));
            }
        });
        let (_, m, dm) = best?;
        let mut y = [0.0; MAX_DIM];
        self.space.centre(&m[..n], &mut y);
        Some((y, m, dm))
    }

    /// The path from `start` to `goal` by gradient descent on D (whose source must be the
    /// goal's cell).
    pub fn descend(
        &self,
        start: &[f64],
        goal: &[f64],
        params: &PathParams,
    ) -> Result<Path, PlanError> {
        let n = self.ndim;
        if start.len() != n {
            return Err(PlanError::StartAxes {
                point: start.to_vec(),
                got: start.len(),
                ndim: n,
            });
        }
        if let Some((axis, value)) = self.space.outside_axis(start) {
            return Err(PlanError::StartOutside {
                point: start.to_vec(),
                axis,
                value,
                lower: self.space.lower()[axis],
                upper: self.space.upper()[axis],
            });
        }
        let Some(mut cx) = self.space.cell_of(start) else {
            return Err(PlanError::StartBlocked {
                point: start.to_vec(),
            });
        };
        if !self.obstacles.free(self.flat(&cx)) {
            return Err(PlanError::StartBlocked {
                point: start.to_vec(),
            });
        }
        let Some(mut v) = self.value(start) else {
            return Err(PlanError::Unreachable {
                point: start.to_vec(),
            });
        };
        let Some(goal_cell) = self.space.cell_of(goal) else {
            return Err(PlanError::GoalOutside {
                point: goal.to_vec(),
            });
        };
        let mut x: Pt = [0.0; MAX_DIM];
        x[..n].copy_from_slice(start);
        let mut path = Path::new(self.space.axes().to_vec());
        path.push(&x, v);

        // Gradient steps are bounded by V's minimum drop, neighbour steps by the number of
        // cells (each lands on a centre of lower D); the cap only guards against a D map that
        // is not an arrival-time map.
        let min_step = params.step / 8.0;
        let cap = (v / (MIN_DROP * min_step)).min(1e8) as usize + self.d.len() + 16;
        let mut steps = 0usize;
        loop {
            let arrived = (0..n).all(|a| cx[a] == goal_cell[a])
                || (distance(&x[..n], goal) <= params.tolerance && self.box_free(&cx, &goal_cell));
            if arrived {
                break;
            }
            steps += 1;
            if steps > cap {
                return Err(PlanError::TooManySteps {
                    start: start.to_vec(),
                    steps: cap,
                });
            }
            let next = match self.gradient_step(&x, &cx, v, params.step) {
                Some(s) => {
                    path.gradient_steps += 1;
                    Some(s)
                }
                None => {
                    let s = self.neighbour_step(&x, &cx, v);
                    path.neighbour_steps += s.is_some() as usize;
                    s
                }
            };
            let Some((y, cy, vy)) = next else {
                return Err(PlanError::Stuck {
                    start: start.to_vec(),
                    at: x[..n].to_vec(),
                    steps,
                });
            };
            x = y;
            cx = cy;
            v = vy;
            path.push(&x, v);
        }
        if v <= 0.0 {
            // On the goal cell's centre (D = 0): the goal replaces it.
            path.pop();
        }
        path.push(goal, 0.0);
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fm2::{Environment, second_wave};
    use crate::occupancy::Obstacle;

    fn setup(obstacles: &[Obstacle]) -> (Space, Grid<f64>, Grid<f64>) {
        let s = Space::new(
            &["x".to_string(), "y".to_string()],
            &[0.0, 0.0],
            &[1.0, 1.0],
            &[0.02],
        )
        .unwrap();
        let env = Environment::new(&s, obstacles, true, 0.0).unwrap();
        let w = env.w().clone();
        let d = second_wave(&s, &w, &[0.9, 0.9]).unwrap();
        (s, w, d)
    }

    #[test]
    fn interpolation_is_exact_at_centres_and_between() {
        let (s, w, d) = setup(&[]);
        let f = Field::new(&s, &d, &w);
        let mut c = [0.0; 2];
        s.centre(&[10, 20], &mut c);
        assert_eq!(f.interpolate(&c), Some(*d.get(&[10, 20]).unwrap()));
        s.centre(&[10, 20], &mut c);
        c[0] += 0.01; // halfway to cell 11
        let mid = 0.5 * (d.get(&[10, 20]).unwrap() + d.get(&[11, 20]).unwrap());
        assert!((f.interpolate(&c).unwrap() - mid).abs() < 1e-12);
    }

    #[test]
    fn path_goes_round_a_wall_and_d_decreases() {
        let wall = Obstacle::Box {
            lower: vec![0.0, 0.45],
            upper: vec![0.7, 0.55],
        };
        let (s, w, d) = setup(&[wall]);
        let f = Field::new(&s, &d, &w);
        let params = PathParams {
            step: 0.01,
            tolerance: 0.02,
        };
        let p = f.descend(&[0.2, 0.2], &[0.9, 0.9], &params).unwrap();
        assert_eq!(p.last().unwrap(), &[0.9, 0.9]);
        assert!(p.values().windows(2).all(|v| v[1] < v[0]));
        // It had to pass right of the wall's end at x = 0.7.
        assert!(
            p.points()
                .any(|q| q[0] > 0.7 && (0.45..0.55).contains(&q[1]))
        );
        for q in p.points() {
            let c = s.cell_index(q).unwrap();
            assert!(*w.get(&c).unwrap() > 0.0, "{q:?} is in an obstacle");
        }
        assert!(p.gradient_steps > p.neighbour_steps);
    }

    #[test]
    fn bad_starts_are_errors() {
        let wall = Obstacle::Box {
            lower: vec![0.0, 0.45],
            upper: vec![1.0, 0.55],
        };
        let (s, w, d) = setup(&[wall]);
        let f = Field::new(&s, &d, &w);
        let params = PathParams {
            step: 0.01,
            tolerance: 0.02,
        };
        assert!(matches!(
            f.descend(&[0.2, 0.2], &[0.9, 0.9], &params),
            Err(PlanError::Unreachable { .. })
        ));
        assert!(matches!(
            f.descend(&[0.2, 0.5], &[0.9, 0.9], &params),
            Err(PlanError::StartBlocked { .. })
        ));
        assert!(matches!(
            f.descend(&[1.2, 0.5], &[0.9, 0.9], &params),
            Err(PlanError::StartOutside { axis: 0, .. })
        ));
        assert!(matches!(
            f.descend(&[0.2], &[0.9, 0.9], &params),
            Err(PlanError::StartAxes { got: 1, .. })
        ));
    }
}
