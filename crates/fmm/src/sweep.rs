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
//! speed 1, 12 passes and 2.3 updates on the smooth field, 8 passes and 1.92 updates at
//! 200^3; second order about the same counts (1.25, 2.24 and 1.98). What remains is
//! compute: along a row each update waits on the one before, which is why two rows run
//! side by side (see `visit`).
//!
//! First order: the result is the same as Fast Marching's up to rounding, for the reason
//! the label-correcting solver's is (see `untidy.rs`): every update is the monotone Godunov
//! update from all neighbours, times only decrease, and the passes stop only when no cell is
//! unlocked, i.e. when no time can drop any more: the unique solution of the first-order
//! upwind equations.
//!
//! Second order: the same passes with Sethian's second-order update from all neighbours. It
//! is not monotone, so a time may rise as well as fall. A cell whose time moves by more
//! than [`SECOND_TOL`] relative unlocks its neighbours; they also answer, as relays, for
//! the cells two steps away, which read the moved time as their `a2` (see
//! `Locks::unlock_around2`). The passes stop when no time moves (capped at [`MAX_ROUNDS`]
//! rounds of `2^D` passes, never reached on the tested maps), at a fixed point of the
//! update (tested: every cell within [`SECOND_TOL`] of its update). That fixed point is what
//! exact second-order Fast Marching computes wherever its freezing order does not matter
//! (see `Solver::Sweep`).

use crate::stencil::{
    BLOCKED, FAR, SOURCE, Speed, Stencil, second_value, solve_orders, solve_quadratic,
};

// A sweep's states are bits, so that the tests on the hot path are single comparisons.
/// A cell with nothing new to learn from its neighbours.
const LOCKED: u8 = FAR;
/// Second order: a cell waiting for its update because a neighbour's time moved, which
/// also answers for the cells beyond it if its own time does not move (see
/// `Locks::unlock_around2`). A source can carry this bit too: it is then visited only to
/// answer for its neighbours.
const RELAY: u8 = 1;
/// A cell waiting for its update with nothing to answer for (every unlocked cell of a
/// first-order sweep).
const PLAIN: u8 = 2;
const _: () =
    assert!((RELAY | PLAIN) & (SOURCE | BLOCKED) == 0 && SOURCE & BLOCKED == 0 && LOCKED == 0);

/// Waiting for its update ([`RELAY`] or [`PLAIN`]).
#[inline(always)]
fn unlocked(state: u8) -> bool {
    state & (RELAY | PLAIN) != 0
}

/// The times of padded cell `p` and of the two cells on either side of it along the last
/// axis, `T(p - 2) ..= T(p + 2)`: read once per update, with one bounds test for the five
/// (the row's own cells are what the update and the unlocks read most, and a test per read
/// cost 5 % of a second-order sweep's time at 200^3, in instructions and registers held).
#[inline(always)]
fn row_window(t: &[f64], p: usize) -> [f64; 5] {
    // The range is five long, so the conversion cannot fail.
    <[f64; 5]>::try_from(&t[p - 2..p + 3]).unwrap_or([f64::INFINITY; 5])
}

/// First-order Godunov upwind time of interior cell `p` from all its neighbours, read from
/// the padded times (the padding and impassable cells hold infinity); `w` is its
/// [`row_window`].
#[inline(always)]
fn godunov<const D: usize>(
    st: &Stencil<D>,
    t: &[f64],
    w: &[f64; 5],
    p: usize,
    slowness: f64,
) -> f64 {
    let mut c = [0.0; D];
    for (d, cd) in c.iter_mut().enumerate() {
        let ps = st.pstrides[d];
        *cd = if d + 1 == D {
            w[1].min(w[3])
        } else {
            t[p - ps].min(t[p + ps])
        };
    }
    solve_quadratic(c, st.w1, st.h, slowness, st.iso1.as_ref())
}

/// The upwind time of interior cell `p` (its [`row_window`] `w`) from all its neighbours:
/// first order (Godunov), or with `SECOND` Sethian's second-order one-sided difference
/// `(3T - 4a1 + a2) / 2h` on each axis whose next cell on the upwind side is not later than
/// the first (`a2 <= a1`), the rule Fast Marching applies to its frozen cells.
#[inline(always)]
fn update<const D: usize, const SECOND: bool>(
    st: &Stencil<D>,
    t: &[f64],
    w: &[f64; 5],
    p: usize,
    slowness: f64,
) -> f64 {
    if !SECOND {
        return godunov(st, t, w, p, slowness);
    }
    let mut c1 = [f64::INFINITY; D];
    let mut c2 = [f64::INFINITY; D];
    for d in 0..D {
        let ps = st.pstrides[d];
        let row = d + 1 == D;
        let (lo, hi) = if row {
            (w[1], w[3])
        } else {
            (t[p - ps], t[p + ps])
        };
        // The cell beyond a neighbour is in the array (see `Stencil::base`). Each side
        // reads its own a2 inside its own arm, so the side is a branch (well predicted: it
        // follows the pass's direction), not a select the next cell's update would wait on.
        let (a1, a2) = if lo <= hi {
            (lo, if row { w[0] } else { t[p - 2 * ps] })
        } else {
            (hi, if row { w[4] } else { t[p + 2 * ps] })
        };
        // Second order on this axis when a1 is finite and a2 <= a1. Which axes qualify
        // changes from cell to cell (a fifth of the updates in 2-D, two fifths in 3-D, mix
        // the orders), so the choice is a select, not a branch the processor would guess.
        let two = a1 < f64::INFINITY && a2 <= a1;
        let diff2 = second_value(a1, a2);
        c2[d] = if two { diff2 } else { f64::INFINITY };
        c1[d] = if two { f64::INFINITY } else { a1 };
    }
    // As if some axis were second order: in a sweep nearly every update has one (all but
    // 115 of 15.8 million at 200^3, counted), and those that have none get the same root
    // (up to rounding) from the mixed solve, so testing for them is not worth its cost.
    solve_orders(st, c1, c2, true, slowness)
}

/// The unlocked cells: their state bytes plus one flag per padded row (a run along the last
/// axis), so that a pass skips rows with nothing to do without reading their cells.
struct Locks<'a, const D: usize> {
    state: &'a mut [u8],
    rows: Vec<bool>,
    /// Row-index step per axis (0 on the last axis: same row).
    rstrides: [usize; D],
}

impl<const D: usize> Locks<'_, D> {
    /// Gives each neighbour `q` of padded cell `p` (in row `row`) whose state `s` passes
    /// `wants(s)` and whose time passes `later(T(q))` the state `to(s)`, and flags its row.
    /// `w` is the [`row_window`] of `p`: the times of its neighbours along the row come from
    /// there, and their states through one bounds test.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn mark(
        &mut self,
        st: &Stencil<D>,
        t: &[f64],
        w: &[f64; 5],
        p: usize,
        row: usize,
        wants: impl Fn(u8) -> bool,
        later: impl Fn(f64) -> bool,
        to: impl Fn(u8) -> u8,
    ) {
        for d in 0..D - 1 {
            let ps = st.pstrides[d];
            let rs = self.rstrides[d];
            for (q, rq) in [(p - ps, row - rs), (p + ps, row + rs)] {
                let s = self.state[q];
                if wants(s) && later(t[q]) {
                    self.state[q] = to(s);
                    self.rows[rq] = true;
                }
            }
        }
        let along = &mut self.state[p - 1..p + 2];
        for (k, tq) in [(0, w[1]), (2, w[3])] {
            let s = along[k];
            if wants(s) && later(tq) {
                along[k] = to(s);
                self.rows[row] = true;
            }
        }
    }

    /// Unlocks the passable, non-source neighbours of padded cell `p` (in row `row`,
    /// [`row_window`] `w`) whose time is later than `v`: the others cannot gain from a time
    /// of `v` here.
    #[inline(always)]
    fn unlock_around(
        &mut self,
        st: &Stencil<D>,
        t: &[f64],
        w: &[f64; 5],
        p: usize,
        row: usize,
        v: f64,
    ) {
        self.mark(st, t, w, p, row, |s| s == LOCKED, |tq| tq > v, |_| PLAIN);
    }

    /// Second order: after the time of `p` (in row `row`) has moved, `v` the least of its
    /// old and new time, unlocks what [`Locks::unlock_around`] does, as [`RELAY`]s.
    ///
    /// A cell also reads the cells two steps away, through the cell `m` between them: as
    /// `a2` behind `a1 = T(m)`, and only while `a2 <= a1` (else its difference on that axis
    /// is first order). Rather than test those cells here (a fifth of a second-order
    /// solve's time when it did), each neighbour `m` not earlier than `v` answers for the
    /// cell beyond it: it is unlocked as a relay; if its own time then moves, its unlocks
    /// reach that cell anyway, and if it does not, [`Locks::relay`] unlocks it. A source is
    /// never updated, but is visited as a relay all the same. A neighbour `m` earlier than
    /// `v` needs nothing: the cell beyond it read neither the old nor the new time of `p`
    /// (both are later than its `a1`), and `m` cannot gain from a later time.
    #[inline(always)]
    fn unlock_around2(
        &mut self,
        st: &Stencil<D>,
        t: &[f64],
        w: &[f64; 5],
        p: usize,
        row: usize,
        v: f64,
    ) {
        // Locked, a source, or waiting with nothing to answer for.
        let answers = |sm: u8| sm & !(SOURCE | PLAIN) == 0;
        self.mark(
            st,
            t,
            w,
            p,
            row,
            answers,
            |tm| tm >= v,
            |sm| (sm & SOURCE) | RELAY,
        );
    }

    /// A [`RELAY`] cell `m` (in row `row`, [`row_window`] `w`) whose time did not move, or a
    /// source: unlocks its locked neighbours later than it, since one of them may read,
    /// through `m`, a neighbour of `m` that did move (see [`Locks::unlock_around2`]). A
    /// neighbour not later than `m` keeps its time: the value of its axis through `m` is at
    /// least `T(m)`.
    #[inline(always)]
    fn relay(&mut self, st: &Stencil<D>, t: &[f64], w: &[f64; 5], m: usize, row: usize) {
        self.unlock_around(st, t, w, m, row, w[2]);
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
    let was = locks.state[p];
    if !unlocked(was) {
        return;
    }
    let w = row_window(t, p);
    if SECOND && was & SOURCE != 0 {
        locks.state[p] = SOURCE;
        locks.relay(st, t, &w, p, row);
        return;
    }
    locks.state[p] = LOCKED;
    let old = w[2];
    let v = update::<D, SECOND>(st, t, &w, p, speed.slowness(i));
    if !SECOND {
        if v < old {
            t[p] = v;
            locks.unlock_around(st, t, &w, p, row, v);
        }
    } else {
        // Relative to the new time itself, near 0 too (no `max(|v|, 1)`: its NaN handling
        // cost a third of this test, and a relative band is as safe from rounding there).
        if (v - old).abs() > SECOND_TOL * v.abs() {
            t[p] = v;
            locks.unlock_around2(st, t, &w, p, row, if v < old { v } else { old });
        } else if was == RELAY {
            locks.relay(st, t, &w, p, row);
        }
    }
}

/// One pass over two neighbouring rows side by side (see [`visit`]), each given by the
/// padded and unpadded index of its first cell and its row index, along the last axis
/// backwards with `BACK`. Out of line, so that the registers are given to this loop alone.
#[inline(never)]
fn two_rows<const D: usize, const SECOND: bool, S: Speed, const BACK: bool>(
    st: &Stencil<D>,
    locks: &mut Locks<'_, D>,
    t: &mut [f64],
    speed: S,
    [(pa, ia, ra), (pb, ib, rb)]: [(usize, usize, usize); 2],
    n: usize,
) {
    // State and times of one length again (see `sweep`).
    let t = &mut t[..locks.state.len()];
    let at = |j: usize| if BACK { n - 1 - j } else { j };
    let ka = at(0);
    visit::<D, SECOND, S>(st, locks, t, speed, pa + ka, ia + ka, ra);
    for j in 1..n {
        let (ka, kb) = (at(j), at(j - 1));
        visit::<D, SECOND, S>(st, locks, t, speed, pa + ka, ia + ka, ra);
        visit::<D, SECOND, S>(st, locks, t, speed, pb + kb, ib + kb, rb);
    }
    let kb = at(n - 1);
    visit::<D, SECOND, S>(st, locks, t, speed, pb + kb, ib + kb, rb);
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
    // One length for both, so that a cell's state and its time share one bounds test (the
    // compiler drops the second: 4-5 % of a sweep's instructions, measured at 100^3).
    let len = st.plen;
    let (state, t) = (&mut state[..len], &mut t[..len]);
    let row_len = st.shape[D - 1] + 2;
    let rstrides: [usize; D] = std::array::from_fn(|d| {
        if d + 1 < D {
            st.pstrides[d] / row_len
        } else {
            0
        }
    });
    // Sources arrive as SOURCE and stay so: no pass updates them (second order visits
    // them as relays, see `Locks::unlock_around2`).
    let mut locks = Locks {
        state,
        rows: vec![false; st.plen / row_len],
        rstrides,
    };
    for &(p, _) in &sources {
        let w = row_window(t, p);
        if SECOND {
            locks.unlock_around2(st, t, &w, p, p / row_len, w[2]);
        } else {
            locks.unlock_around(st, t, &w, p, p / row_len, w[2]);
        }
    }

    let n_last = st.shape[D - 1];
    let mut dirs: usize = 0;
    let max_passes = MAX_ROUNDS << D;
    let mut passes = 0;
    // Every unlocked cell's row is flagged, and a pass visits every flagged row: when no
    // row is flagged, no cell is unlocked.
    while locks.rows.contains(&true) && (!SECOND || passes < max_passes) {
        passes += 1;
        // One pass: axis d runs backwards when bit d of `dirs` is set.
        let mut idx = [0usize; D];
        'rows: loop {
            let mut p0 = st.base;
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
                    let rows = [(p0 + 1, i0, row), (pb + 1, ib, rb)];
                    if back {
                        two_rows::<D, SECOND, S, true>(st, &mut locks, t, speed, rows, n_last);
                    } else {
                        two_rows::<D, SECOND, S, false>(st, &mut locks, t, speed, rows, n_last);
                    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid;
    use crate::stencil::Field;
    use crate::tests::{noise, random_map};

    /// Runs the sweep on `speed` from `sources` (cell, time) and returns the largest
    /// `|update(p) - T(p)| / max(|T(p)|, 1)` over the cells it solved: what the locks
    /// promise is 0 at first order (up to rounding) and at most [`SECOND_TOL`] at second,
    /// whatever order the passes took.
    fn residual<const D: usize, const SECOND: bool>(
        speed: &Grid<f64>,
        sources: &[(Vec<usize>, f64)],
    ) -> f64 {
        let st = Stencil::<D>::new(speed);
        let blocked = |i: usize| speed.data()[i] == 0.0;
        let mut state = st.states(|i| if blocked(i) { BLOCKED } else { FAR });
        let mut t = vec![f64::INFINITY; st.plen];
        let mut queue = Vec::new();
        for (cell, time) in sources {
            let p = st.padded(cell);
            let i: usize = cell.iter().zip(&st.strides).map(|(c, s)| c * s).sum();
            t[p] = *time;
            state[p] = SOURCE;
            queue.push((p, i));
        }
        let (f_min, f_max) = crate::check_speed(speed).unwrap();
        let field = Field {
            f: speed.data(),
            f_max,
            f_min,
        };
        sweep::<D, SECOND, _>(&st, &mut state, &mut t, field, queue);
        let n = st.shape[D - 1];
        let mut worst = 0.0f64;
        st.for_each_row(|i0, p0| {
            for k in 0..n {
                let p = p0 + k;
                let s = state[p];
                assert!(
                    s == LOCKED || s == SOURCE || s == BLOCKED,
                    "cell {p} left {s}"
                );
                if s != LOCKED {
                    continue;
                }
                let v = update::<D, SECOND>(&st, &t, &row_window(&t, p), p, field.slowness(i0 + k));
                if v != t[p] {
                    worst = worst.max((v - t[p]).abs() / t[p].abs().max(1.0));
                }
            }
        });
        worst
    }

    /// Sources at random times on free cells, some in clusters: a late source next to cells
    /// reached earlier from elsewhere is read through as an `a1` with their times as `a2`.
    fn sources(speed: &Grid<f64>, count: usize, seed: u64) -> Vec<(Vec<usize>, f64)> {
        let shape = speed.shape();
        let mut s = seed;
        let mut out: Vec<(Vec<usize>, f64)> = Vec::new();
        while out.len() < count {
            let mut cell: Vec<usize> = shape
                .iter()
                .map(|&n| ((noise(&mut s) * n as f64) as usize).min(n - 1))
                .collect();
            if let Some((last, _)) = out.last().filter(|_| noise(&mut s) < 0.5) {
                // Next to the previous source, when that cell is free.
                let axis = out.len() % shape.len();
                cell.clone_from(last);
                cell[axis] = if cell[axis] + 1 < shape[axis] {
                    cell[axis] + 1
                } else {
                    cell[axis] - 1
                };
            }
            if speed.get(&cell).is_some_and(|&f| f > 0.0) && !out.iter().any(|(c, _)| *c == cell) {
                out.push((cell, 20.0 * noise(&mut s)));
            }
        }
        out
    }

    /// Constant speed, unit cells and whole-number source times make exact ties between
    /// neighbouring times common, which random speeds never do. A neighbour whose time equals
    /// the moved time must still answer for the cell beyond it (`t[m] >= v` in
    /// `Locks::unlock_around2`): with `>` there, 17 of these 1200 maps end off the fixed
    /// point, by up to 0.17 (e.g. 5x6 without walls, seed 74: 0.11).
    #[test]
    fn ties_between_equal_times_are_relayed() {
        for n in [5usize, 6, 8, 10] {
            for walls in [0.0, 0.2] {
                for seed in 1..=150u64 {
                    let mut speed = random_map(&[n, n + 1], &[1.0], walls, seed);
                    for f in speed.data_mut().iter_mut().filter(|f| **f > 0.0) {
                        *f = 1.0;
                    }
                    let mut src = sources(&speed, 1 + (seed % 4) as usize, 7 * seed + 1);
                    for (k, s) in src.iter_mut().enumerate() {
                        s.1 = ((seed as usize + k) % 4) as f64;
                    }
                    assert_eq!(
                        residual::<2, false>(&speed, &src),
                        0.0,
                        "{n} {walls} {seed}"
                    );
                    let r2 = residual::<2, true>(&speed, &src);
                    assert!(r2 <= SECOND_TOL, "{n} {walls} {seed}: {r2:e} from {src:?}");
                }
            }
        }
    }

    #[test]
    fn sweeps_end_at_a_fixed_point() {
        let cases: [(&[usize], &[f64], f64); 5] = [
            (&[80, 70], &[1.0], 0.0),
            (&[80, 70], &[0.4, 1.3], 0.2),
            (&[30, 25, 20], &[1.0], 0.1),
            (&[30, 25, 20], &[1.0, 0.5, 2.0], 0.25),
            (&[9, 8, 7, 6], &[1.0], 0.15),
        ];
        for (k, (shape, cell, walls)) in cases.into_iter().enumerate() {
            let speed = random_map(shape, cell, walls, 5 + k as u64);
            for seed in 1..=4u64 {
                let src = sources(&speed, 6, 1000 * k as u64 + seed);
                let (r1, r2) = match shape.len() {
                    2 => (
                        residual::<2, false>(&speed, &src),
                        residual::<2, true>(&speed, &src),
                    ),
                    3 => (
                        residual::<3, false>(&speed, &src),
                        residual::<3, true>(&speed, &src),
                    ),
                    _ => (
                        residual::<4, false>(&speed, &src),
                        residual::<4, true>(&speed, &src),
                    ),
                };
                // First order: an unchanged update is bit-identical (the axes it did not use
                // stay out of its arithmetic), so the residual is exactly 0.
                assert_eq!(
                    r1, 0.0,
                    "case {k} {shape:?} seed {seed}: first-order residual"
                );
                assert!(
                    r2 <= SECOND_TOL,
                    "case {k} {shape:?} seed {seed}: second-order residual {r2:e}"
                );
            }
        }
    }
}
