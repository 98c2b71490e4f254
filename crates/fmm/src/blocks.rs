//! The block solver, first order: the grid cut into small blocks (8^3 cells in 3-D), the
//! blocks taken from a priority queue in the order the wave reaches them, and each block
//! swept (locked Gauss-Seidel passes, as in `sweep.rs`) until none of its cells is unlocked.
//!
//! Why: on the maps users make (a learned speed map with obstacles, speeds spread over two
//! orders of magnitude) the rays bend many times, so a sweep over the whole grid needs many
//! passes, most of them correcting times a wrong-side pass set (figures on
//! `Solver::resolve`); a queue of cells (untidy, Fast
//! Marching) visits them in the right order but waits on memory at every visit, its 3-D
//! front being far larger than the caches. A block holds its times, states and speeds in a
//! few kilobytes, so its passes run from the first-level cache, and the queue of blocks keeps
//! the passes to the blocks the wave is crossing. On box3d's learned W at 200^3: 1.33
//! sweeps a block, 2.9 passes a sweep, 1.95 updates a free cell (4.8 when every block
//! cycled the orderings from the same one instead of starting away from its entry faces).
//!
//! Exactness: every update is the monotone Godunov update from all neighbours (the one Fast
//! Marching uses), times only decrease, a cell is unlocked whenever a neighbour's time
//! drops below its own, and the loop ends only when no cell in any block is unlocked: no
//! time can drop any more, which is the unique solution of the first-order upwind
//! equations (the argument of `sweep.rs` and `untidy.rs`), so the result is Fast
//! Marching's up to rounding.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::queue::key;
use crate::stencil::{FAR, Speed, Stencil, godunov};

/// A cell with nothing new to learn from its neighbours.
const LOCKED: u8 = FAR;
/// A cell waiting for its update (a neighbour's time dropped below its own).
const UNLOCKED: u8 = 2;

/// Cells per block side for `D` axes: about 512 cells a block (a few kilobytes of times,
/// speeds and states: first-level cache), at least 2 a side.
const fn side(d: usize) -> usize {
    match d {
        1 => 512,
        2 => 16,
        3 => 8,
        4 => 4,
        _ => 2,
    }
}

/// The blocks: per axis their count and C-order stride, and per block its unlocked cells
/// and the earliest time that unlocked one of them since it was last swept.
struct Blocks<const D: usize> {
    side: usize,
    strides: [usize; D],
    /// Unlocked cells per block.
    pending: Vec<u32>,
    /// Key of the block's live queue entry (infinite when it has none).
    best: Vec<f64>,
    /// Per block, the faces its unlocked cells were reached through since it was last
    /// swept: bit `2d` from the lower side of axis `d`, bit `2d + 1` from the upper side.
    faces: Vec<u16>,
    queue: BinaryHeap<Reverse<(u64, usize)>>,
}

impl<const D: usize> Blocks<D> {
    /// One more unlocked cell in block `b`, by a neighbour of time `v` across face `face`
    /// (see [`Blocks::faces`]).
    #[inline(always)]
    fn wake(&mut self, b: usize, v: f64, face: u16) {
        self.pending[b] += 1;
        self.faces[b] |= face;
        if v < self.best[b] {
            self.best[b] = v;
            self.queue.push(Reverse((key(v), b)));
        }
    }
}

/// Unlocks the locked neighbours of padded cell `p` (local coordinates `c` in block `b` of
/// extent `e`) later than its new time `v`; returns how many of them lie in block `b`
/// (those in other blocks are counted there and their blocks queued).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn unlock_around<const D: usize>(
    st: &Stencil<D>,
    blocks: &mut Blocks<D>,
    state: &mut [u8],
    t: &[f64],
    p: usize,
    c: &[usize; D],
    e: &[usize; D],
    b: usize,
    v: f64,
) -> u32 {
    let mut here = 0;
    for d in 0..D {
        let ps = st.pstrides[d];
        let q = p - ps;
        // Padding and walls are BLOCKED and sources SOURCE: never LOCKED, so a neighbour
        // across the grid's edge is never unlocked and its block never computed.
        if state[q] == LOCKED && t[q] > v {
            state[q] = UNLOCKED;
            if c[d] == 0 {
                blocks.wake(b - blocks.strides[d], v, 2 << (2 * d));
            } else {
                here += 1;
            }
        }
        let q = p + ps;
        if state[q] == LOCKED && t[q] > v {
            state[q] = UNLOCKED;
            if c[d] + 1 == e[d] {
                blocks.wake(b + blocks.strides[d], v, 1 << (2 * d));
            } else {
                here += 1;
            }
        }
    }
    here
}

/// Block solve. `state` and `t` are padded (`t` infinite on padding and impassable cells,
/// `state` `BLOCKED` there); `sources` are (padded, unpadded) indices of cells in state
/// `SOURCE` with their times set; every other passable cell is [`FAR`].
pub(crate) fn blocks<const D: usize, S: Speed>(
    st: &Stencil<D>,
    state: &mut [u8],
    t: &mut [f64],
    speed: S,
    sources: Vec<(usize, usize)>,
) {
    let len = st.plen;
    let (state, t) = (&mut state[..len], &mut t[..len]);
    let side = side(D);
    let counts: [usize; D] = std::array::from_fn(|d| st.shape[d].div_ceil(side));
    let mut strides = [0usize; D];
    let mut n_blocks = 1;
    for d in (0..D).rev() {
        strides[d] = n_blocks;
        n_blocks *= counts[d];
    }
    let mut blocks = Blocks {
        side,
        strides,
        pending: vec![0; n_blocks],
        best: vec![f64::INFINITY; n_blocks],
        faces: vec![0; n_blocks],
        queue: BinaryHeap::new(),
    };

    // The sources unlock their neighbours (each source's block coordinates found by one
    // division per axis: sources are few).
    for &(p, i) in &sources {
        let mut rest = i;
        let mut b = 0;
        let mut c = [0usize; D];
        let mut e = [0usize; D];
        for d in 0..D {
            let k = rest / st.strides[d];
            rest %= st.strides[d];
            let kb = k / side;
            b += kb * strides[d];
            c[d] = k - kb * side;
            e[d] = side.min(st.shape[d] - kb * side);
        }
        let here = unlock_around(st, &mut blocks, state, t, p, &c, &e, b, t[p]);
        if here > 0 {
            blocks.pending[b] += here;
            let v = t[p];
            if v < blocks.best[b] {
                blocks.best[b] = v;
                blocks.queue.push(Reverse((key(v), b)));
            }
        }
    }

    while let Some(Reverse((k, b))) = blocks.queue.pop() {
        if key(blocks.best[b]) != k {
            continue;
        }
        blocks.best[b] = f64::INFINITY;
        if blocks.pending[b] == 0 {
            continue;
        }
        sweep_block(st, &mut blocks, state, t, speed, b);
    }
}

/// Sweeps block `b` until none of its cells is unlocked: first in the axis ordering that
/// runs away from the faces the wave came in through (on each axis, backwards when it came
/// through the upper face only), then in the others in turn.
fn sweep_block<const D: usize, S: Speed>(
    st: &Stencil<D>,
    blocks: &mut Blocks<D>,
    state: &mut [u8],
    t: &mut [f64],
    speed: S,
    b: usize,
) {
    let side = blocks.side;
    // The block's first cell and extent per axis.
    let mut origin = [0usize; D];
    let mut e = [0usize; D];
    let mut rest = b;
    for d in 0..D {
        let kb = rest / blocks.strides[d];
        rest %= blocks.strides[d];
        origin[d] = kb * side;
        e[d] = side.min(st.shape[d] - origin[d]);
    }
    let mut pending = blocks.pending[b];
    let n = e[D - 1];
    let faces = blocks.faces[b];
    blocks.faces[b] = 0;
    let first = (0..D).fold(0usize, |dir, d| {
        let f = faces >> (2 * d) & 3;
        dir | usize::from(f == 2) << d
    });
    let mut pass = 0usize;
    while pending > 0 {
        let dir = first ^ (pass % (1 << D));
        pass += 1;
        let back = dir >> (D - 1) & 1 == 1;
        // Odometer over the block's rows (every axis but the last), in this pass's order.
        let mut idx = [0usize; D];
        'rows: loop {
            let mut c = [0usize; D];
            let mut p0 = st.base;
            let mut i0 = 0;
            for d in 0..D - 1 {
                let k = if dir >> d & 1 == 1 {
                    e[d] - 1 - idx[d]
                } else {
                    idx[d]
                };
                c[d] = k;
                p0 += (origin[d] + k + 1) * st.pstrides[d];
                i0 += (origin[d] + k) * st.strides[d];
            }
            let last = origin[D - 1];
            p0 += last + 1;
            i0 += last;
            for j in 0..n {
                let k = if back { n - 1 - j } else { j };
                let p = p0 + k;
                if state[p] != UNLOCKED {
                    continue;
                }
                state[p] = LOCKED;
                pending -= 1;
                let v = godunov(st, t, p, speed.slowness(i0 + k));
                if v < t[p] {
                    t[p] = v;
                    c[D - 1] = k;
                    pending += unlock_around(st, blocks, state, t, p, &c, &e, b, v);
                }
            }
            let mut d = D - 1;
            loop {
                if d == 0 {
                    break 'rows;
                }
                d -= 1;
                idx[d] += 1;
                if idx[d] < e[d] {
                    break;
                }
                idx[d] = 0;
            }
        }
    }
    blocks.pending[b] = 0;
}
