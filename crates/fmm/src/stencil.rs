//! The padded cell layout every solver shares, and the local upwind updates (first and
//! second order) that turn neighbour times into a cell's time.
//!
//! Each solver keeps a state byte per cell in an array padded by one cell on every side of
//! every axis, plus one plane more at either end of the first axis, the padding marked
//! [`BLOCKED`]. A neighbour is then `p ± pstride`, and the cell beyond it `p ± 2 pstride`,
//! always inside the array and found with no division; the same step on the unpadded
//! arrays (times, speed) is `i ± stride`; an unpadded neighbour index is only used after its
//! state byte says it is an interior cell.

use std::sync::atomic::AtomicU64;
use std::sync::atomic::Ordering::Relaxed;

use crate::grid::Grid;

/// Not reached yet.
pub(crate) const FAR: u8 = 0;
/// Has a tentative time and sits in the queue.
pub(crate) const TRIAL: u8 = 1;
/// Time is final (Fast Marching) or was last used to update the neighbours (label-correcting).
pub(crate) const FROZEN: u8 = 2;
/// A source waiting in the queue: its time is given and never updated.
pub(crate) const SOURCE: u8 = 4;
/// Impassable (speed 0) or padding: never gets a time, never lends one. (A bit of its own,
/// as `SOURCE` is: the sweep keeps its own states in the bits below them.)
pub(crate) const BLOCKED: u8 = 8;

/// The value `(4 a1 - a2) / 3` that a second-order one-sided difference puts in the
/// quadratic in place of the neighbour time `a1` (`a2` the cell beyond it), written as
/// `a1 * 4/3 - a2 / 3`: in a sweep `a1` is often the time the previous update has just
/// written, and this way only a product and a difference wait on it, not three steps (a
/// division there would cost more still). Every solver uses this one, so they agree to the
/// last bit.
#[inline(always)]
pub(crate) fn second_value(a1: f64, a2: f64) -> f64 {
    const FOUR_THIRDS: f64 = 4.0 / 3.0;
    const ONE_THIRD: f64 = 1.0 / 3.0;
    a1 * FOUR_THIRDS - a2 * ONE_THIRD
}

/// Strides and weights for a grid of `D` axes.
#[derive(Debug, Clone)]
pub(crate) struct Stencil<const D: usize> {
    /// Unpadded shape.
    pub shape: [usize; D],
    /// Unpadded C-order strides (times, speed).
    pub strides: [usize; D],
    /// Strides of the padded state array (each axis two cells longer).
    pub pstrides: [usize; D],
    /// Cells in the padded state array: the padded grid plus one more padding plane before
    /// and after it on the first axis (see [`Stencil::base`]).
    pub plen: usize,
    /// Padded index of the padded grid's first cell: one plane of the first axis, so that
    /// a cell two steps from any interior cell along any axis lies inside the array (a
    /// second-order update reads that far without a bounds test).
    pub base: usize,
    /// `1 / h^2` per axis: the weight of a first-order difference.
    pub w1: [f64; D],
    /// `9 / (4 h^2)` per axis: the weight of a second-order one-sided difference.
    pub w2: [f64; D],
    /// Cell size per axis: `1 / sqrt(w1)`.
    pub h: [f64; D],
    /// `2 h / 3` per axis: `1 / sqrt(w2)`.
    pub h2: [f64; D],
    /// When all cell sizes are equal: the first-order weight and its table (see [`Iso`]).
    pub iso1: Option<Iso<D>>,
    /// The same for second-order differences.
    pub iso2: Option<Iso<D>>,
}

/// One weight `w` shared by every axis an update uses (equal cell sizes, one order), with
/// `1 / sqrt(w)` and `1 / (k w)` for k = 1..=D: the divisions of [`solve_quadratic`] become
/// products, and its steps can run side by side (see there).
#[derive(Debug, Clone)]
pub(crate) struct Iso<const D: usize> {
    pub w: f64,
    pub hw: f64,
    pub inv_k: [f64; D],
}

impl<const D: usize> Stencil<D> {
    pub fn new<T>(grid: &Grid<T>) -> Self {
        let mut shape = [0; D];
        let mut strides = [0; D];
        let mut pstrides = [0; D];
        let mut w1 = [0.0; D];
        let mut w2 = [0.0; D];
        let mut hs = [0.0; D];
        let mut h2 = [0.0; D];
        let mut plen = 1;
        for d in (0..D).rev() {
            shape[d] = grid.shape()[d];
            strides[d] = grid.strides()[d];
            pstrides[d] = plen;
            // The grid's own length fits in usize; padding adds at most a factor 3^D, and a
            // grid large enough to overflow that could not have been allocated.
            plen *= shape[d] + 2;
            let h = grid.cell()[d];
            w1[d] = 1.0 / (h * h);
            w2[d] = 2.25 * w1[d];
            hs[d] = h;
            h2[d] = h / 1.5;
        }
        let base = pstrides[0];
        plen += 2 * base;
        let iso = grid.cell().iter().all(|&h| h == grid.cell()[0]);
        let table = |w: f64, hw: f64| -> Option<Iso<D>> {
            iso.then(|| Iso {
                w,
                hw,
                inv_k: std::array::from_fn(|k| 1.0 / ((k + 1) as f64 * w)),
            })
        };
        let iso1 = table(w1[0], hs[0]);
        let iso2 = table(w2[0], h2[0]);
        Self {
            shape,
            strides,
            pstrides,
            plen,
            base,
            w1,
            w2,
            h: hs,
            h2,
            iso1,
            iso2,
        }
    }

    /// Padded index of an unpadded multi-index.
    pub fn padded(&self, idx: &[usize]) -> usize {
        self.base
            + idx
                .iter()
                .zip(&self.pstrides)
                .map(|(&i, &ps)| (i + 1) * ps)
                .sum::<usize>()
    }

    /// Calls `f(i0, p0, n)` for every run of `n` cells along the last axis, with the unpadded
    /// and padded index of its first cell, in C order.
    pub fn for_each_row(&self, mut f: impl FnMut(usize, usize)) {
        let mut idx = [0usize; D];
        let n_last = self.shape[D - 1];
        let mut i0 = 0;
        loop {
            let p0 = self.padded(&idx);
            f(i0, p0);
            i0 += n_last;
            // Odometer over every axis but the last.
            let mut d = D - 1;
            loop {
                if d == 0 {
                    return;
                }
                d -= 1;
                idx[d] += 1;
                if idx[d] < self.shape[d] {
                    break;
                }
                idx[d] = 0;
            }
        }
    }

    /// Copies a padded array's interior into its first `len` cells, in place, and drops the
    /// rest (each row moves towards the start, so no row overwrites one not yet moved).
    pub fn unpad(&self, mut tp: Vec<f64>) -> Vec<f64> {
        let n = self.shape[D - 1];
        let mut len = 0;
        self.for_each_row(|i0, p0| {
            tp.copy_within(p0..p0 + n, i0);
            len = i0 + n;
        });
        tp.truncate(len);
        tp
    }

    /// The padded state array: padding [`BLOCKED`], interior cells `init(i)`.
    pub fn states(&self, mut init: impl FnMut(usize) -> u8) -> Vec<u8> {
        let mut state = vec![BLOCKED; self.plen];
        let n = self.shape[D - 1];
        self.for_each_row(|i0, p0| {
            for k in 0..n {
                state[p0 + k] = init(i0 + k);
            }
        });
        state
    }
}

/// The speed seen by a solver: a field, or one value everywhere (distance maps).
pub(crate) trait Speed: Copy + Sync {
    /// `1 / F` at unpadded cell `i`.
    fn slowness(&self, i: usize) -> f64;
    /// The smallest slowness anywhere (`1 / F_max`): bounds how soon a wave can arrive.
    fn min_slowness(&self) -> f64;
    /// The largest slowness of a passable cell (`1 / F_min`, F_min > 0).
    fn max_slowness(&self) -> f64;
}

/// The speed of a grid (F > 0 wherever a solver asks: F = 0 cells are [`BLOCKED`]), with
/// its largest value.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Field<'a> {
    pub f: &'a [f64],
    /// Largest speed.
    pub f_max: f64,
    /// Smallest positive speed.
    pub f_min: f64,
}

impl Speed for Field<'_> {
    #[inline(always)]
    fn slowness(&self, i: usize) -> f64 {
        1.0 / self.f[i]
    }
    fn min_slowness(&self) -> f64 {
        1.0 / self.f_max
    }
    fn max_slowness(&self) -> f64 {
        1.0 / self.f_min
    }
}

/// The same slowness everywhere.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Uniform(pub f64);

impl Speed for Uniform {
    #[inline(always)]
    fn slowness(&self, _i: usize) -> f64 {
        self.0
    }
    fn min_slowness(&self) -> f64 {
        self.0
    }
    fn max_slowness(&self) -> f64 {
        self.0
    }
}

/// Padded times a first-order update reads: plain, or shared between the block solver's
/// threads (each time an `f64`'s bits, read and written with relaxed atomics, which compile
/// to plain loads and stores).
pub(crate) trait Times {
    /// The time of padded cell `p`.
    fn time(&self, p: usize) -> f64;
}

impl Times for [f64] {
    #[inline(always)]
    fn time(&self, p: usize) -> f64 {
        self[p]
    }
}

impl Times for [AtomicU64] {
    #[inline(always)]
    fn time(&self, p: usize) -> f64 {
        f64::from_bits(self[p].load(Relaxed))
    }
}

/// First-order Godunov upwind time of interior cell `p` from all its neighbours, read from
/// the padded times (the padding and impassable cells hold infinity).
#[inline(always)]
pub(crate) fn godunov<const D: usize, T: Times + ?Sized>(
    st: &Stencil<D>,
    t: &T,
    p: usize,
    slowness: f64,
) -> f64 {
    let mut c = [0.0; D];
    for (d, cd) in c.iter_mut().enumerate() {
        let ps = st.pstrides[d];
        *cd = t.time(p - ps).min(t.time(p + ps));
    }
    solve_quadratic(c, st.w1, st.h, slowness, st.iso1.as_ref())
}

/// Solves `sum_d w_d (T - c_d)^2 = s^2` over the axes whose `c_d` lie below `T`, where
/// `w_d = 1 / h_d^2` (first order) or `9 / (4 h_d^2)` (second order), `h_d` the cell size
/// and `s` the slowness.
///
/// Axes are taken in increasing `c_d`, each added only while it lies below the solution so
/// far; infinite `c_d` are never added. Works shifted by the smallest `c` so that the
/// one-axis case is exactly `c_0 + s / sqrt(w_0)` (the point-source neighbour gets `h / F`).
/// `hw[d]` is `1 / sqrt(w_d)`, given so the common one-axis case costs a product, not a
/// square root. With `iso` (every axis used has its weight), `w` and `hw` are not read and
/// [`solve_iso`] gives the same result to the last bit, faster.
#[inline(always)]
pub(crate) fn solve_quadratic<const D: usize>(
    mut c: [f64; D],
    mut w: [f64; D],
    mut hw: [f64; D],
    s: f64,
    iso: Option<&Iso<D>>,
) -> f64 {
    if let Some(iso) = iso {
        return solve_iso(c, iso, s);
    }
    if D <= 3 {
        return solve_side_by_side(c, w, hw, s);
    }
    for k in 1..D {
        let mut j = k;
        while j > 0 && c[j - 1] > c[j] {
            c.swap(j - 1, j);
            w.swap(j - 1, j);
            hw.swap(j - 1, j);
            j -= 1;
        }
    }
    let c0 = c[0];
    if c0 == f64::INFINITY {
        return f64::INFINITY;
    }
    let s2 = s * s;
    let mut sw = w[0];
    let mut swc = 0.0;
    let mut swc2 = 0.0;
    let mut tau = hw[0] * s;
    for k in 1..D {
        let ck = c[k] - c0;
        if ck >= tau {
            break;
        }
        let nsw = sw + w[k];
        let nswc = swc + w[k] * ck;
        let nswc2 = swc2 + w[k] * ck * ck;
        let disc = nswc * nswc - nsw * (nswc2 - s2);
        if disc < 0.0 {
            // Only reachable through rounding (ck < tau guarantees a real root) or a
            // second-order axis; keep the solution with fewer axes.
            break;
        }
        sw = nsw;
        swc = nswc;
        swc2 = nswc2;
        tau = (swc + disc.sqrt()) / sw;
    }
    c0 + tau
}

/// [`solve_quadratic`] for up to 3 axes with per-axis weights, shaped like [`solve_iso`]
/// (branch-free sort carrying the weights, every step computed, then chosen): the same
/// arithmetic, the same result to the last bit. Past 3 axes most updates use only a few, and
/// the early exit of the loop wins.
#[inline(always)]
fn solve_side_by_side<const D: usize>(
    mut c: [f64; D],
    mut w: [f64; D],
    mut hw: [f64; D],
    s: f64,
) -> f64 {
    for k in 1..D {
        for j in (1..=k).rev() {
            let swap = c[j] < c[j - 1];
            let (ca, cb) = (c[j - 1], c[j]);
            let (wa, wb) = (w[j - 1], w[j]);
            let (ha, hb) = (hw[j - 1], hw[j]);
            c[j - 1] = if swap { cb } else { ca };
            c[j] = if swap { ca } else { cb };
            w[j - 1] = if swap { wb } else { wa };
            w[j] = if swap { wa } else { wb };
            hw[j - 1] = if swap { hb } else { ha };
            hw[j] = if swap { ha } else { hb };
        }
    }
    let c0 = c[0];
    if c0 == f64::INFINITY {
        return f64::INFINITY;
    }
    let s2 = s * s;
    let mut sw = w[0];
    let mut swc = 0.0;
    let mut swc2 = 0.0;
    let mut tau = hw[0] * s;
    let mut alive = true;
    for k in 1..D {
        let ck = c[k] - c0;
        sw += w[k];
        swc += w[k] * ck;
        swc2 += w[k] * ck * ck;
        let disc = swc * swc - sw * (swc2 - s2);
        let next = (swc + disc.sqrt()) / sw;
        alive = alive && ck < tau && disc >= 0.0;
        tau = if alive { next } else { tau };
    }
    c0 + tau
}

/// [`solve_quadratic`] with one weight for every axis: the same arithmetic in the same
/// order, so the same result to the last bit, but shaped for the processor. The values are
/// sorted alone (no weights to carry) by a branch-free network, and the solution with `k`
/// axes is computed for every `k` at once, then the first that fails the test (next `c` not
/// below it, or no real root) ends the choice. The square roots then no longer wait on each
/// other: in a sweep, where each cell waits on the one before it, that is most of the time.
#[inline(always)]
pub(crate) fn solve_iso<const D: usize>(mut c: [f64; D], iso: &Iso<D>, s: f64) -> f64 {
    for k in 1..D {
        for j in (1..=k).rev() {
            let (a, b) = (c[j - 1], c[j]);
            let swap = b < a;
            c[j - 1] = if swap { b } else { a };
            c[j] = if swap { a } else { b };
        }
    }
    let c0 = c[0];
    if c0 == f64::INFINITY {
        return f64::INFINITY;
    }
    let s2 = s * s;
    let w = iso.w;
    let mut sw = w;
    let mut swc = 0.0;
    let mut swc2 = 0.0;
    let mut tau = iso.hw * s;
    let mut alive = true;
    for (k, &inv) in iso.inv_k.iter().enumerate().skip(1) {
        let ck = c[k] - c0;
        sw += w;
        swc += w * ck;
        swc2 += w * ck * ck;
        let disc = swc * swc - sw * (swc2 - s2);
        let next = (swc + disc.sqrt()) * inv;
        alive = alive && ck < tau && disc >= 0.0;
        tau = if alive { next } else { tau };
    }
    c0 + tau
}

/// The first- or second-order upwind time of interior cell (`p`, `i`) from its
/// [`FROZEN`] neighbours (Sethian's Fast Marching update); infinite if it has none.
///
/// Second order (`SECOND`) uses the one-sided difference `(3T - 4a1 + a2) / 2h` on an axis
/// when the next cell on the upwind side is frozen too and not later than the first
/// (`a2 <= a1`), and the first-order difference otherwise.
#[inline(always)]
pub(crate) fn upwind<const D: usize, const SECOND: bool>(
    st: &Stencil<D>,
    state: &[u8],
    t: &[f64],
    p: usize,
    i: usize,
    slowness: f64,
) -> f64 {
    let mut c1 = [f64::INFINITY; D];
    let mut c2 = [f64::INFINITY; D];
    let mut second = false;
    for d in 0..D {
        let ps = st.pstrides[d];
        let s = st.strides[d];
        let lo = if state[p - ps] == FROZEN {
            t[i - s]
        } else {
            f64::INFINITY
        };
        let hi = if state[p + ps] == FROZEN {
            t[i + s]
        } else {
            f64::INFINITY
        };
        let (a1, forward) = if lo <= hi { (lo, false) } else { (hi, true) };
        c1[d] = a1;
        if SECOND && a1 < f64::INFINITY {
            // The first-order neighbour is interior, so its own neighbour on the same side
            // is at worst padding: both indices below are in range.
            let (p2, i2) = if forward {
                (p + 2 * ps, i + 2 * s)
            } else {
                (p - 2 * ps, i.wrapping_sub(2 * s))
            };
            if state[p2] == FROZEN {
                let a2 = t[i2];
                if a2 <= a1 {
                    c2[d] = second_value(a1, a2);
                    c1[d] = f64::INFINITY;
                    second = true;
                }
            }
        }
    }
    solve_orders(st, c1, c2, second, slowness)
}

/// The upwind time from each axis's first-order value `c1[d]` or second-order value `c2[d]`
/// (the other one infinite; `second` when some `c2` is finite): the root of
/// [`solve_quadratic`] with each axis weighted by its order.
///
/// Many updates with second-order axes also have first-order ones (a fifth of them in 2-D,
/// two fifths in 3-D, measured on issue 3's maps), nearly always with a value above the
/// time, so that they take no part. The second-order axes are therefore solved alone, with
/// the equal-weight table, and the mixed solve runs only if a first-order value lies below
/// that time. Both give the root of the same equation (an axis whose value is not below the
/// root does not enter it), and in the same arithmetic wherever the mixed solve would have
/// stopped before the first-order axis; only a value within rounding of the root can tell
/// them apart.
#[inline(always)]
pub(crate) fn solve_orders<const D: usize>(
    st: &Stencil<D>,
    c1: [f64; D],
    c2: [f64; D],
    second: bool,
    slowness: f64,
) -> f64 {
    if !second {
        return solve_quadratic(c1, st.w1, st.h, slowness, st.iso1.as_ref());
    }
    let t = solve_quadratic(c2, st.w2, st.h2, slowness, st.iso2.as_ref());
    let lowest1 = c1
        .iter()
        .fold(f64::INFINITY, |m, &v| if v < m { v } else { m });
    if lowest1 >= t {
        return t;
    }
    let mut c = c1;
    let mut w = st.w1;
    let mut hw = st.h;
    for d in 0..D {
        if c2[d] < f64::INFINITY {
            c[d] = c2[d];
            w[d] = st.w2[d];
            hw[d] = st.h2[d];
        }
    }
    solve_quadratic(c, w, hw, slowness, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_axis_gives_h_over_f() {
        assert_eq!(
            solve_quadratic([0.0, f64::INFINITY], [1.0, 1.0], [1.0, 1.0], 1.0, None),
            1.0
        );
        assert_eq!(solve_quadratic([2.0], [4.0], [0.5], 1.0, None), 2.5);
    }

    #[test]
    fn two_equal_axes_give_diagonal_step() {
        let t = solve_quadratic([0.0, 0.0], [1.0, 1.0], [1.0, 1.0], 1.0, None);
        assert!((t - 0.5f64.sqrt()).abs() < 1e-15, "{t}");
        let table = Iso {
            w: 1.0,
            hw: 1.0,
            inv_k: [1.0, 0.5],
        };
        let iso = solve_quadratic([0.0, 0.0], [1.0, 1.0], [1.0, 1.0], 1.0, Some(&table));
        assert_eq!(iso, t);
    }

    #[test]
    fn far_axis_is_ignored() {
        // The second neighbour is more than one step away: one-axis solution.
        assert_eq!(
            solve_quadratic([5.0, 3.0], [1.0, 1.0], [1.0, 1.0], 1.0, None),
            4.0
        );
    }

    #[test]
    fn solution_satisfies_the_equation() {
        let c = [0.3, 0.9, 0.5];
        let w = [1.0, 4.0, 0.25];
        let hw = w.map(|x: f64| 1.0 / x.sqrt());
        let t = solve_quadratic(c, w, hw, 2.0f64.sqrt(), None);
        let r: f64 = c
            .iter()
            .zip(&w)
            .map(|(&ci, &wi)| if t > ci { wi * (t - ci).powi(2) } else { 0.0 })
            .sum();
        assert!((r - 2.0).abs() < 1e-12, "{t} {r}");
    }

    #[test]
    fn rows_cover_the_grid_in_c_order() {
        let g = Grid::new(&[2, 3, 4], &[1.0], 0u8).unwrap();
        let st = Stencil::<3>::new(&g);
        assert_eq!(st.pstrides, [30, 6, 1]);
        assert_eq!((st.base, st.plen), (30, 6 * 30));
        let mut rows = Vec::new();
        st.for_each_row(|i0, p0| rows.push((i0, p0)));
        assert_eq!(rows.len(), 6);
        assert_eq!(rows[0], (0, 30 + 30 + 6 + 1));
        assert_eq!(rows[5], (20, 30 + 2 * 30 + 3 * 6 + 1));
        let state = st.states(|_| FAR);
        assert_eq!(state.iter().filter(|&&s| s == FAR).count(), 24);
    }
}
