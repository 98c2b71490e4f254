//! The locked fast sweeping solver (Zhao 2005, with the locks of Bak, McLaughlin and Renzi
//! 2010), first and second order: Gauss-Seidel passes over the grid in each of the `2^D`
//! axis orderings, updating only the cells that a neighbour's change has unlocked.
//!
//! Why it is here: a queue-driven solver visits the cells along the wave front, which in 3-D
//! is a sphere of a hundred thousand cells whose neighbours lie in other planes, so nearly
//! every visit waits on memory (profiled: a third of the untidy solver's time on one load).
//! A sweep walks memory in order (three planes in cache), so the same update costs a
//! fraction of the time; the price is the passes that find nothing to do, cheap because
//! whole rows with no unlocked cell are skipped by a flag, and the cells a pass sets from
//! the wrong side before the pass from the right side corrects them. Measured on the maps
//! of issue 3 (point source at the centre): 4 passes and 1.25 updates a cell at 2000x2000
//! speed 1, 12 passes and 2.3 updates on the smooth field, 8 passes and 1.87 updates at
//! 200^3; second order about the same counts. What remains is compute: along a row each
//! update waits on the one before, which is why two rows run side by side (see `visit`).
//!
//! First order: the result is the same as Fast Marching's up to rounding, for the reason
//! the label-correcting solver's is (see `untidy.rs`): every update is the monotone Godunov
//! update from all neighbours, times only decrease, and the passes stop only when no cell is
//! unlocked, i.e. when no time can drop any more: the unique solution of the first-order
//! upwind equations.
//!
//! Second order: the same passes with Sethian's second-order update from all neighbours. It
//! is not monotone, so a time may rise as well as fall; a cell unlocks its neighbours one
//! and two steps away (it is their `a2`) when its time moves by more than [`SECOND_TOL`]
//! relative, and the passes stop when none does (capped at [`MAX_ROUNDS`] rounds of `2^D`
//! passes, never reached on the tested maps). The fixed point is what exact second-order
//! Fast Marching computes wherever its freezing order does not matter (see `Solver::Sweep`).

use crate::stencil::{FAR, ONE_THIRD, Speed, Stencil, TRIAL, solve_quadratic};

/// A cell some neighbour of which has dropped since the cell's last update.
const UNLOCKED: u8 = TRIAL;
/// A cell with nothing new to learn from its neighbours.
const LOCKED: u8 = FAR;

/// First-order Godunov upwind time of interior cell `p` from all its neighbours, read from
/// the padded times (the padding and impassable cells hold infinity).
#[inline(always)]
fn godunov<const D: usize>(st: &Stencil<D>, t: &[f64], p: usize, slowness: f64) -> f64 {
    let mut c = [0.0; D];
    for (d, cd) in c.iter_mut().enumerate() {
        let ps = st.pstrides[d];
        *cd = t[p - ps].min(t[p + ps]);
    }
    solve_quadratic(c, st.w1, st.h, slowness, st.iso1.as_ref())
}

/// The upwind time of interior cell `p` from all its neighbours: first order (Godunov), or
/// with `SECOND` Sethian's second-order one-sided difference `(3T - 4a1 + a2) / 2h` on each
/// axis whose next cell on the upwind side is not later than the first (`a2 <= a1`), the
/// rule Fast Marching applies to its frozen cells.
#[inline(always)]
fn update<const D: usize, const SECOND: bool>(
    st: &Stencil<D>,
    t: &[f64],
    p: usize,
    slowness: f64,
) -> f64 {
    if !SECOND {
        return godunov(st, t, p, slowness);
    }
    let mut c = [f64::INFINITY; D];
    let mut w = st.w1;
    let mut hw = st.h;
    let (mut first, mut second) = (false, false);
    for d in 0..D {
        let ps = st.pstrides[d];
        let (lo, hi) = (t[p - ps], t[p + ps]);
        // A finite a1 is an interior cell, so the cell beyond it is at worst padding (in
        // range, infinite); on the first axis the cell beyond an infinite one may lie
        // outside the array, hence `get`. Each side reads its own a2 inside its own arm,
        // so the side is a branch (well predicted: it follows the pass's direction), not a
        // select the next cell's update would wait on.
        let (a1, a2) = if lo <= hi {
            (lo, t.get(p.wrapping_sub(2 * ps)).copied())
        } else {
            (hi, t.get(p + 2 * ps).copied())
        };
        c[d] = a1;
        let mut two = false;
        if a1 < f64::INFINITY {
            let a2 = a2.unwrap_or(f64::INFINITY);
            if a2 <= a1 {
                c[d] = (4.0 * a1 - a2) * ONE_THIRD;
                w[d] = st.w2[d];
                hw[d] = st.h2[d];
                two = true;
            }
        }
        second |= two;
        first |= !two && a1 < f64::INFINITY;
    }
    solve_quadratic(c, w, hw, slowness, st.iso(first, second))
}

/// The unlocked cells: their state bytes plus one flag per padded row (a run along the last
/// axis), so that a pass skips rows with nothing to do without reading their cells.
struct Locks<'a, const D: usize> {
    state: &'a mut [u8],
    rows: Vec<bool>,
    /// Row-index step per axis (0 on the last axis: same row).
    rstrides: [usize; D],
    pending: usize,
}

impl<const D: usize> Locks<'_, D> {
    /// Unlocks the passable, non-source neighbours of padded cell `p` (in row `row`) whose
    /// time is later than `v`: the others cannot gain from a time of `v` here.
    #[inline(always)]
    fn unlock_around(&mut self, st: &Stencil<D>, t: &[f64], p: usize, row: usize, v: f64) {
        for d in 0..D {
            let ps = st.pstrides[d];
            let rs = self.rstrides[d];
            for (q, rq) in [(p - ps, row - rs), (p + ps, row + rs)] {
                if self.state[q] == LOCKED && t[q] > v {
                    self.state[q] = UNLOCKED;
                    self.pending += 1;
                    self.rows[rq] = true;
                }
            }
        }
    }

    /// Second order: a cell also lends its time to the cells two steps away (as their
    /// `a2`). Unlocks the passable, non-source cells one and two steps from `p` whose time is
    /// later than `v` (the least of the old and new time of `p`).
    #[inline(always)]
    fn unlock_around2(&mut self, st: &Stencil<D>, t: &[f64], p: usize, row: usize, v: f64) {
        self.unlock_around(st, t, p, row, v);
        for d in 0..D {
            let ps = 2 * st.pstrides[d];
            let rs = 2 * self.rstrides[d];
            // Two steps past the border land on padding (or outside, on the first axis).
            for (q, rq) in [
                (p.wrapping_sub(ps), row.wrapping_sub(rs)),
                (p.wrapping_add(ps), row.wrapping_add(rs)),
            ] {
                if self.state.get(q) == Some(&LOCKED) && t[q] > v {
                    self.state[q] = UNLOCKED;
                    self.pending += 1;
                    self.rows[rq] = true;
                }
            }
        }
    }
}

/// Relative change below which a second-order update does not unlock its neighbours. Second
/// order is not monotone (a later `a2` makes an earlier `c`), so times may rise as well as
/// fall and rounding could otherwise keep two cells trading the last bit.
const SECOND_TOL: f64 = 1e-13;

/// Most passes of a second-order solve, in units of `2^D` (first order needs no cap: its
/// times only fall). Reached only if the iteration does not settle, which no tested map does.
const MAX_ROUNDS: usize = 64;

/// Updates padded cell `p` (unpadded `i`, in row `row`) if it is unlocked, and unlocks the
/// neighbours that can gain from its new time.
///
/// A pass runs two neighbouring rows side by side, the second one cell behind the first:
/// each cell still sees exactly the times it would see if the rows ran one after the other
/// (its neighbour in the first row is done, its neighbour ahead is not), but the two chains
/// of updates no longer wait on each other, so the processor overlaps them. Along a row each
/// update waits on the one before it, and that wait is most of a sweep's time.
#[inline(always)]
fn visit<const D: usize, const SECOND: bool, S: Speed>(
    st: &Stencil<D>,
    locks: &mut Locks<'_, D>,
    t: &mut [f64],
    speed: S,
    p: usize,
    i: usize,
    row: usize,
) {
    if locks.state[p] != UNLOCKED {
        return;
    }
    locks.state[p] = LOCKED;
    locks.pending -= 1;
    let old = t[p];
    let v = update::<D, SECOND>(st, t, p, speed.slowness(i));
    if !SECOND {
        if v < old {
            t[p] = v;
            locks.unlock_around(st, t, p, row, v);
        }
    } else {
        // Plain comparisons, not `f64::max`/`min`: no time here is NaN, and the NaN
        // handling of those would cost a third of this test.
        let size = v.abs();
        let scale = if size > 1.0 { size } else { 1.0 };
        if (v - old).abs() > SECOND_TOL * scale {
            t[p] = v;
            locks.unlock_around2(st, t, p, row, if v < old { v } else { old });
        }
    }
}

/// Locked sweeping solve. `state` and `t` are padded (`t` infinite on padding and
/// impassable cells, `state` `BLOCKED` there); `sources` are (padded, unpadded) indices of
/// cells in state `SOURCE` with their times set; every other passable cell is [`FAR`].
pub(crate) fn sweep<const D: usize, const SECOND: bool, S: Speed>(
    st: &Stencil<D>,
    state: &mut [u8],
    t: &mut [f64],
    speed: S,
    sources: Vec<(usize, usize)>,
) {
    let row_len = st.shape[D - 1] + 2;
    let rstrides: [usize; D] = std::array::from_fn(|d| {
        if d + 1 < D {
            st.pstrides[d] / row_len
        } else {
            0
        }
    });
    // Sources arrive as SOURCE and stay so: no pass updates them, no neighbour unlocks them.
    let mut locks = Locks {
        state,
        rows: vec![false; st.plen / row_len],
        rstrides,
        pending: 0,
    };
    for &(p, _) in &sources {
        if SECOND {
            locks.unlock_around2(st, t, p, p / row_len, t[p]);
        } else {
            locks.unlock_around(st, t, p, p / row_len, t[p]);
        }
    }

    let n_last = st.shape[D - 1];
    let mut dirs: usize = 0;
    let max_passes = MAX_ROUNDS << D;
    let mut passes = 0;
    while locks.pending > 0 && (!SECOND || passes < max_passes) {
        passes += 1;
        // One pass: axis d runs backwards when bit d of `dirs` is set.
        let mut idx = [0usize; D];
        'rows: loop {
            let mut p0 = 0;
            let mut i0 = 0;
            for (d, &id) in idx.iter().enumerate().take(D - 1) {
                let k = if dirs >> d & 1 == 1 {
                    st.shape[d] - 1 - id
                } else {
                    id
                };
                p0 += (k + 1) * st.pstrides[d];
                i0 += k * st.strides[d];
            }
            let row = p0 / row_len;
            let back = dirs >> (D - 1) & 1 == 1;
            let at = |j: usize| if back { n_last - 1 - j } else { j };
            // The next row along axis D-2 in this pass's order, run alongside this one one
            // cell behind (see `visit`), when there is one.
            let pair = D >= 2 && idx[D.saturating_sub(2)] + 1 < st.shape[D.saturating_sub(2)];
            if pair {
                let a = D - 2;
                let (pb, ib, rb) = if dirs >> a & 1 == 1 {
                    (
                        p0 - st.pstrides[a],
                        i0 - st.strides[a],
                        row - locks.rstrides[a],
                    )
                } else {
                    (
                        p0 + st.pstrides[a],
                        i0 + st.strides[a],
                        row + locks.rstrides[a],
                    )
                };
                if locks.rows[row] || locks.rows[rb] {
                    locks.rows[row] = false;
                    locks.rows[rb] = false;
                    let ka = at(0);
                    visit::<D, SECOND, S>(st, &mut locks, t, speed, p0 + 1 + ka, i0 + ka, row);
                    for j in 1..n_last {
                        let (ka, kb) = (at(j), at(j - 1));
                        visit::<D, SECOND, S>(st, &mut locks, t, speed, p0 + 1 + ka, i0 + ka, row);
                        visit::<D, SECOND, S>(st, &mut locks, t, speed, pb + 1 + kb, ib + kb, rb);
                    }
                    let kb = at(n_last - 1);
                    visit::<D, SECOND, S>(st, &mut locks, t, speed, pb + 1 + kb, ib + kb, rb);
                }
            } else if locks.rows[row] {
                locks.rows[row] = false;
                for j in 0..n_last {
                    let k = at(j);
                    visit::<D, SECOND, S>(st, &mut locks, t, speed, p0 + 1 + k, i0 + k, row);
                }
            }
            if pair {
                // The partner row is done: skip it.
                idx[D - 2] += 1;
            }
            // Odometer over every axis but the last.
            let mut d = D - 1;
            loop {
                if d == 0 {
                    break 'rows;
                }
                d -= 1;
                idx[d] += 1;
                if idx[d] < st.shape[d] {
                    break;
                }
                idx[d] = 0;
            }
        }
        dirs = (dirs + 1) % (1 << D);
    }
}
