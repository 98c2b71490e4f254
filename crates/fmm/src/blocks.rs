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
//!
//! Threads: every thread of the current rayon pool takes blocks from the same queue, under
//! one rule: no two blocks that share a face are swept at the same time. A sweep writes
//! only its own block's times and states, reads its neighbours' (which nobody writes
//! meanwhile, since no neighbour is being swept), and unlocks cells across its faces with a
//! compare-and-swap (two blocks that share a neighbour can both unlock one of its cells;
//! one of them wins and counts it). Those cross-face wakes are queued when the block is
//! handed back. The exactness argument is untouched: which thread sweeps a block changes
//! the order of the updates, not what the loop ends on. The update is monotone, and every
//! order of monotone decreasing updates from the same start ends on the same greatest
//! fixed point, so one and two threads give the same times to the last bit (tested).

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicU8, AtomicU64};
use std::sync::{Condvar, Mutex, MutexGuard, PoisonError};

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

/// Blocks a grid needs per thread before a second thread pays for its start.
const BLOCKS_PER_THREAD: usize = 16;

/// The most blocks ever swept at once (tests check that threads really share the work).
#[cfg(test)]
pub(crate) static PEAK_ACTIVE: std::sync::atomic::AtomicUsize =
    std::sync::atomic::AtomicUsize::new(0);

/// How the grid is cut: cells per block side, and per axis the blocks' C-order stride.
struct Layout<const D: usize> {
    side: usize,
    strides: [usize; D],
    n_blocks: usize,
}

/// The times and states, shared by the threads (see the module's note on who writes what).
struct Cells<'a> {
    state: &'a [AtomicU8],
    t: &'a [AtomicU64],
    /// More than one thread: unlocks across a block's faces must be compare-and-swaps.
    shared: bool,
}

impl Cells<'_> {
    #[inline(always)]
    fn time(&self, p: usize) -> f64 {
        f64::from_bits(self.t[p].load(Relaxed))
    }

    /// Unlocks cell `q` of the block being swept if it is locked and later than `v`.
    #[inline(always)]
    fn unlock_own(&self, q: usize, v: f64) -> bool {
        let hit = self.state[q].load(Relaxed) == LOCKED && self.time(q) > v;
        if hit {
            self.state[q].store(UNLOCKED, Relaxed);
        }
        hit
    }

    /// Unlocks cell `q` of a neighbouring block if it is locked and later than `v`; true if
    /// this call unlocked it (another thread may unlock it first).
    #[inline(always)]
    fn unlock_across(&self, q: usize, v: f64) -> bool {
        // Padding and walls are BLOCKED and sources SOURCE: never LOCKED, so a neighbour
        // across the grid's edge is never unlocked and its block never computed.
        if self.state[q].load(Relaxed) != LOCKED || self.time(q) <= v {
            return false;
        }
        if self.shared {
            self.state[q]
                .compare_exchange(LOCKED, UNLOCKED, Relaxed, Relaxed)
                .is_ok()
        } else {
            self.state[q].store(UNLOCKED, Relaxed);
            true
        }
    }
}

/// A cell unlocked across a face of the block being swept: its block, the time that
/// unlocked it, and the face (bit `2d` from the lower side of axis `d`, bit `2d + 1` from
/// the upper side, as seen from the woken block).
#[derive(Clone, Copy)]
struct Wake {
    block: usize,
    v: f64,
    face: u16,
}

/// The queue of blocks and what it knows of each, under one lock.
struct Schedule {
    /// Unlocked cells per block.
    pending: Vec<u32>,
    /// Key of the block's live queue entry (infinite when it has none).
    best: Vec<f64>,
    /// Per block, the faces its unlocked cells were reached through since it was last
    /// swept (see [`Wake::face`]).
    faces: Vec<u16>,
    /// Blocks being swept.
    busy: Vec<bool>,
    /// How many are being swept.
    active: usize,
    /// Threads waiting for a block they may take.
    waiting: usize,
    queue: BinaryHeap<Reverse<(u64, usize)>>,
    /// Entries set aside while looking for a block no busy one touches.
    deferred: Vec<Reverse<(u64, usize)>>,
}

impl Schedule {
    /// `n` more unlocked cells in block `b`, the earliest by time `v`.
    fn wake(&mut self, b: usize, n: u32, v: f64, face: u16) {
        self.pending[b] += n;
        self.faces[b] |= face;
        if v < self.best[b] {
            self.best[b] = v;
            self.queue.push(Reverse((key(v), b)));
        }
    }

    /// Whether block `b` may be swept now: neither it nor a block it shares a face with is
    /// being swept. (`b ± stride` on every axis covers its face neighbours, and at the grid's
    /// edge a block of another row too: only caution.)
    fn free<const D: usize>(&self, lay: &Layout<D>, b: usize) -> bool {
        !self.busy[b]
            && lay.strides.iter().all(|&s| {
                (b < s || !self.busy[b - s]) && (b + s >= lay.n_blocks || !self.busy[b + s])
            })
    }

    /// The earliest queued block that may be swept now, marked busy, with its unlocked
    /// cells and entry faces; none while the earliest is keyed above `limit`.
    fn take<const D: usize>(&mut self, lay: &Layout<D>, limit: u64) -> Option<(usize, u32, u16)> {
        let mut deferred = std::mem::take(&mut self.deferred);
        let found = loop {
            let Some(Reverse((k, b))) = self.queue.pop() else {
                break None;
            };
            if key(self.best[b]) != k {
                continue;
            }
            if self.pending[b] == 0 {
                self.best[b] = f64::INFINITY;
                continue;
            }
            if k > limit {
                deferred.push(Reverse((k, b)));
                break None;
            }
            if !self.free(lay, b) {
                deferred.push(Reverse((k, b)));
                continue;
            }
            self.best[b] = f64::INFINITY;
            break Some(b);
        };
        self.queue.extend(deferred.drain(..));
        self.deferred = deferred;
        let b = found?;
        self.busy[b] = true;
        self.active += 1;
        #[cfg(test)]
        PEAK_ACTIVE.fetch_max(self.active, Relaxed);
        let pending = std::mem::replace(&mut self.pending[b], 0);
        let faces = std::mem::replace(&mut self.faces[b], 0);
        Some((b, pending, faces))
    }
}

/// The schedule and the signal that a block was handed back.
struct Shared<const D: usize> {
    lay: Layout<D>,
    schedule: Mutex<Schedule>,
    handed_back: Condvar,
}

impl<const D: usize> Shared<D> {
    fn lock(&self) -> MutexGuard<'_, Schedule> {
        self.schedule.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// Hands block `b` back when dropped, its cross-face wakes queued, even if its sweep
/// unwound (so a thread waiting for a block is never left waiting).
struct Claim<'a, const D: usize> {
    shared: &'a Shared<D>,
    b: usize,
    wakes: &'a mut Vec<Wake>,
}

impl<const D: usize> Drop for Claim<'_, D> {
    fn drop(&mut self) {
        let mut s = self.shared.lock();
        for w in self.wakes.drain(..) {
            s.wake(w.block, 1, w.v, w.face);
        }
        s.busy[self.b] = false;
        s.active -= 1;
        if s.waiting > 0 {
            self.shared.handed_back.notify_all();
        }
    }
}

/// Unlocks the locked neighbours of padded cell `p` (local coordinates `c` in block `b` of
/// extent `e`) later than its new time `v`; returns how many of them lie in block `b`
/// (those in other blocks go to `wakes`).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn unlock_around<const D: usize>(
    st: &Stencil<D>,
    lay: &Layout<D>,
    cells: &Cells<'_>,
    wakes: &mut Vec<Wake>,
    p: usize,
    c: &[usize; D],
    e: &[usize; D],
    b: usize,
    v: f64,
) -> u32 {
    let mut here = 0;
    for d in 0..D {
        let ps = st.pstrides[d];
        if c[d] == 0 {
            if cells.unlock_across(p - ps, v) {
                wakes.push(Wake {
                    block: b - lay.strides[d],
                    v,
                    face: 2 << (2 * d),
                });
            }
        } else if cells.unlock_own(p - ps, v) {
            here += 1;
        }
        if c[d] + 1 == e[d] {
            if cells.unlock_across(p + ps, v) {
                wakes.push(Wake {
                    block: b + lay.strides[d],
                    v,
                    face: 1 << (2 * d),
                });
            }
        } else if cells.unlock_own(p + ps, v) {
            here += 1;
        }
    }
    here
}

/// Where a solve may stop: once every queued block is keyed above the largest time of the
/// padded cells `cells` plus `margin`.
///
/// Why that is enough: an update lowers a cell only through a neighbour lowered since the
/// cell's last update, and the upwind update uses a neighbour only if the new time lies
/// above it. So a sweep woken at time `k` makes only times at or above `k`, and once every
/// queued block is keyed above `L` (none being swept), no cell at or below `L` can drop any
/// more: those times are the whole solve's, bit for bit on one thread (tested).
pub(crate) struct Stop {
    pub cells: Vec<usize>,
    pub margin: f64,
}

/// Block solve on the current rayon pool's threads. `state` and `t` are padded (`t`
/// infinite on padding and impassable cells, `state` `BLOCKED` there); `sources` are
/// (padded, unpadded) indices of cells in state `SOURCE` with their times set; every other
/// passable cell is [`FAR`]. Returns the padded times; with `stop`, those above its level
/// are upper bounds or infinite.
pub(crate) fn blocks<const D: usize, S: Speed>(
    st: &Stencil<D>,
    state: Vec<u8>,
    t: Vec<f64>,
    speed: S,
    sources: Vec<(usize, usize)>,
    stop: Option<&Stop>,
) -> Vec<f64> {
    let side = side(D);
    let counts: [usize; D] = std::array::from_fn(|d| st.shape[d].div_ceil(side));
    let mut strides = [0usize; D];
    let mut n_blocks = 1;
    for d in (0..D).rev() {
        strides[d] = n_blocks;
        n_blocks *= counts[d];
    }
    let threads = rayon::current_num_threads()
        .min(n_blocks / BLOCKS_PER_THREAD)
        .max(1);
    // In place: an f64 and its bits, a byte and an atomic byte, have the same layout.
    let state: Vec<AtomicU8> = state.into_iter().map(AtomicU8::new).collect();
    let t: Vec<AtomicU64> = t.into_iter().map(|v| AtomicU64::new(v.to_bits())).collect();
    let cells = Cells {
        state: &state,
        t: &t,
        shared: threads > 1,
    };
    let shared = Shared {
        lay: Layout {
            side,
            strides,
            n_blocks,
        },
        schedule: Mutex::new(Schedule {
            pending: vec![0; n_blocks],
            best: vec![f64::INFINITY; n_blocks],
            faces: vec![0; n_blocks],
            busy: vec![false; n_blocks],
            active: 0,
            waiting: 0,
            queue: BinaryHeap::new(),
            deferred: Vec::new(),
        }),
        handed_back: Condvar::new(),
    };

    // The sources unlock their neighbours (each source's block coordinates found by one
    // division per axis: sources are few).
    {
        let mut s = shared.lock();
        let mut wakes = Vec::new();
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
            let v = cells.time(p);
            let here = unlock_around(st, &shared.lay, &cells, &mut wakes, p, &c, &e, b, v);
            if here > 0 {
                s.wake(b, here, v, 0);
            }
            for w in wakes.drain(..) {
                s.wake(w.block, 1, w.v, w.face);
            }
        }
    }

    let work = || worker(st, &shared, &cells, speed, stop);
    if threads > 1 {
        rayon::scope(|scope| {
            for _ in 1..threads {
                scope.spawn(|_| work());
            }
            work();
        });
    } else {
        work();
    }
    drop(state);
    t.into_iter()
        .map(|a| f64::from_bits(a.into_inner()))
        .collect()
}

/// One thread's loop: take the earliest block that may be swept, sweep it, hand it back;
/// wait while every queued block touches one being swept; end when no block is queued (or
/// none below `stop`'s level) and none is being swept.
fn worker<const D: usize, S: Speed>(
    st: &Stencil<D>,
    shared: &Shared<D>,
    cells: &Cells<'_>,
    speed: S,
    stop: Option<&Stop>,
) {
    let mut wakes = Vec::new();
    let mut s = shared.lock();
    loop {
        let limit = stop.map_or(u64::MAX, |stop| {
            let latest = stop
                .cells
                .iter()
                .map(|&p| cells.time(p))
                .fold(0.0, f64::max);
            key(latest + stop.margin)
        });
        if let Some((b, pending, faces)) = s.take(&shared.lay, limit) {
            drop(s);
            let claim = Claim {
                shared,
                b,
                wakes: &mut wakes,
            };
            sweep_block(
                st,
                &shared.lay,
                cells,
                claim.wakes,
                speed,
                b,
                pending,
                faces,
            );
            drop(claim);
            s = shared.lock();
        } else if s.active == 0 {
            if s.waiting > 0 {
                shared.handed_back.notify_all();
            }
            return;
        } else {
            s.waiting += 1;
            s = shared
                .handed_back
                .wait(s)
                .unwrap_or_else(PoisonError::into_inner);
            s.waiting -= 1;
        }
    }
}

/// Sweeps block `b` (its `pending` unlocked cells reached through `faces`) until none of
/// its cells is unlocked: first in the axis ordering that runs away from the faces the wave
/// came in through (on each axis, backwards when it came through the upper face only), then
/// in the others in turn.
#[allow(clippy::too_many_arguments)]
fn sweep_block<const D: usize, S: Speed>(
    st: &Stencil<D>,
    lay: &Layout<D>,
    cells: &Cells<'_>,
    wakes: &mut Vec<Wake>,
    speed: S,
    b: usize,
    mut pending: u32,
    faces: u16,
) {
    let side = lay.side;
    // The block's first cell and extent per axis.
    let mut origin = [0usize; D];
    let mut e = [0usize; D];
    let mut rest = b;
    for d in 0..D {
        let kb = rest / lay.strides[d];
        rest %= lay.strides[d];
        origin[d] = kb * side;
        e[d] = side.min(st.shape[d] - origin[d]);
    }
    let n = e[D - 1];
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
                if cells.state[p].load(Relaxed) != UNLOCKED {
                    continue;
                }
                cells.state[p].store(LOCKED, Relaxed);
                pending -= 1;
                let v = godunov(st, cells.t, p, speed.slowness(i0 + k));
                if v < cells.time(p) {
                    cells.t[p].store(v.to_bits(), Relaxed);
                    c[D - 1] = k;
                    pending += unlock_around(st, lay, cells, wakes, p, &c, &e, b, v);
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
}
