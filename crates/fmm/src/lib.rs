//! N-dimensional grids and solvers of the eikonal equation `|grad T| F = 1`.
//!
//! This crate is the numerical engine of the planner: it knows grids, speeds and arrival
//! times, and nothing about robots, files or CAN.
//!
//! - [`Grid`]: contiguous C-order storage with a cell size per axis, 1 to [`MAX_DIM`] axes.
//! - [`solve`]: arrival times from one or many sources, by Fast Marching (first or second
//!   order, exact ordering) or a faster solver (see [`Solver`] for each one's error bound).
//! - [`distance`]: distance to a set of cells (the first wave of FM²), by Fast Marching or an
//!   exact Euclidean distance transform; [`nearest`] also names each cell's nearest one.
//! - [`solve_metric`]: arrival times under a Riemannian [`Metric`] (a matrix per cell, fast
//!   along some directions and slow across them), by a semi-Lagrangian scheme.
//!
//! Memory: a solve holds the speed (8 bytes a cell, the caller's), the times (8, padded by
//! one cell per axis side for [`Solver::Untidy`] and [`Solver::Sweep`]) and a padded state
//! byte per cell, plus a queue the size of the front (or, for the sweep, a flag per row):
//! about 9 bytes a cell beyond the speed in 2-D. A 6-axis grid
//! of 32 cells per axis (1.07e9 cells) therefore needs about 19 GB with its speed map.
//!
//! Solvers never divide or bounds-test to find a neighbour: they walk a state array padded
//! by one cell on each side of each axis (the padding marked impassable) with precomputed
//! strides, and the local update is monomorphised per number of axes.

#![warn(missing_docs)]

mod blocks;
mod edt;
mod error;
pub mod grid;
pub mod lines;
mod march;
pub mod metric;
#[cfg(feature = "npy")]
pub mod npy;
mod queue;
mod start;
mod stencil;
mod sweep;
mod untidy;

pub use error::{GridError, SolveError};
pub use grid::{Grid, MAX_DIM};
pub use metric::{Metric, Row, solve_metric, solve_metric_until};

use stencil::{BLOCKED, FAR, Field, SOURCE, Speed, Stencil, Uniform};

/// A cell where the wave starts, with the time it starts there.
#[derive(Debug, Clone, PartialEq)]
pub struct Source {
    /// Multi-index of the cell (one entry per axis).
    pub cell: Vec<usize>,
    /// Arrival time given to that cell; it is kept exactly.
    pub time: f64,
}

impl Source {
    /// A source starting at time 0.
    pub fn at(cell: &[usize]) -> Self {
        Self {
            cell: cell.to_vec(),
            time: 0.0,
        }
    }
}

/// Order of the upwind finite differences.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Order {
    /// First order: error O(h), monotone, every solver gives the same answer.
    #[default]
    First,
    /// Second order (Sethian): one-sided `(3T - 4a1 + a2) / 2h` where two upwind cells are
    /// known, first order elsewhere. Error O(h^2) on smooth solutions. Cells within 3 cells
    /// of an isolated point source start at the straight-line time, which removes the
    /// first-order error the cone tip would otherwise spread (see `start.rs`).
    Second,
}

/// Which algorithm solves the discrete equations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Solver {
    /// Fast Marching: exact ordering (a radix heap; a binary heap for grids past 2^32
    /// padded cells), each cell frozen once, O(N log N) worst case. The reference.
    #[default]
    FastMarching,
    /// Untidy (bucket) queue with label correction, O(N) (see `untidy.rs`): the same
    /// first-order solution as [`Solver::FastMarching`] up to rounding. Documented bound,
    /// tested on random maps of 1 to 6 axes with walls and several sources:
    /// `|T_untidy - T_fmm| <= 1e-12 max(|T_fmm|, 1)` per cell, and the same unreachable
    /// cells. About 1.5 to 2.5 times faster than Fast Marching here. Second order is not a
    /// monotone scheme, which label correction needs, so with `Order::Second` this runs
    /// exact second-order Fast Marching.
    Untidy,
    /// Locked fast sweeping (see `sweep.rs`): Gauss-Seidel passes in the `2^D` axis
    /// orderings, updating only cells whose neighbours changed, until nothing changes. It
    /// walks memory in order, which pays most in 3-D, where a queue's wave front is too
    /// large for the caches; maps whose rays bend many times need more passes.
    ///
    /// First order: the same solution as [`Solver::FastMarching`] up to rounding, with the
    /// bound of [`Solver::Untidy`] (`1e-12 max(|T_fmm|, 1)`, same unreachable cells),
    /// tested on the same maps and in the property tests.
    ///
    /// Second order: the fixed point of Sethian's second-order update (with the same
    /// exact start around point sources). Exact second-order Fast Marching computes the same
    /// times up to rounding, except where its result depends on the order in which it
    /// freezes cells of equal time (e.g. two sources side by side at the same time): there
    /// the sweep gives the order-independent value. Documented bound where the order does
    /// not matter: `|T_sweep - T_fmm| <= 1e-11 max(|T_fmm|, 1)` (measured at most 4.1e-13 on
    /// random maps of 1 to 6 axes with walls and three sources; bit-identical for a point
    /// source at constant speed), tested there and on random single-source maps. So it keeps
    /// the point-source accuracy of second-order Fast Marching (max 0.19 / mean 0.10 cells
    /// from 3 cells out at 2000x2000).
    ///
    /// Measured (CPU ms of the solve, `examples/timing.rs`, 2-core machine shared with other
    /// work; source at the centre), first order sweep / untidy / Fast Marching:
    /// 2000x2000 speed 1: 120 / 664 / 990; 2000x2000 smooth field: 200 / 809 / 1734;
    /// 200^3 speed 1: 468 / 3482 / 5733. Second order sweep / Fast Marching: 144 / 1132,
    /// 244 / 1792, 592 / 5748 (1.20x, 1.22x and 1.26x the first-order sweep).
    Sweep,
    /// Block sweeping (see `blocks.rs`): the grid cut into blocks of about 512 cells (8^3
    /// in 3-D), taken from a priority queue in the order the wave reaches them, each swept
    /// like [`Solver::Sweep`] until none of its cells is unlocked. Pays where the rays
    /// bend many times (obstacles, speeds spread over orders of magnitude: the learned maps
    /// of the planner), which costs a whole-grid sweep many passes.
    ///
    /// First order: the same solution as [`Solver::FastMarching`] up to rounding, with the
    /// bound of [`Solver::Untidy`] (`1e-12 max(|T_fmm|, 1)`, same unreachable cells),
    /// tested on the same maps and in the property tests. Second order runs
    /// [`Solver::Sweep`]'s second-order solve.
    ///
    /// Threads: the blocks are shared out over the threads of the current rayon pool (all
    /// cores unless the caller installs a smaller pool, or `RAYON_NUM_THREADS` says
    /// otherwise), never two blocks that share a face at once. The times equal the
    /// one-thread solve's to the last bit in almost every run; the order of the updates can
    /// round a few cells an ulp apart (measured at most 1.1e-16 relative, tested below
    /// 1e-15). On the learned W of box3d at 200^3 (`examples/probe.rs`, quiet 2-core
    /// machine, medians of 4): 1 thread 622 ms, 2 threads 344 ms wall (1.8x) for 615-630 ms
    /// of CPU either way; on fig10's at 2000^2, 129 and 69 ms.
    Blocks,
    /// The fastest of the exact solvers for the map's number of axes and the order, by
    /// the measurements of `tests/bench/fmm-vs-scikit-fmm.sh` (see [`Solver::resolve`]).
    /// Within the bound of the solver it picks.
    Auto,
}

impl std::str::FromStr for Solver {
    type Err = UnknownSolver;

    /// The names `marcha solve --solver` takes.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "fmm" | "fast-marching" => Ok(Solver::FastMarching),
            "untidy" => Ok(Solver::Untidy),
            "sweep" => Ok(Solver::Sweep),
            "blocks" => Ok(Solver::Blocks),
            "auto" => Ok(Solver::Auto),
            _ => Err(UnknownSolver {
                name: s.to_string(),
                known: Solver::NAMES,
            }),
        }
    }
}

impl Solver {
    /// The solver [`Solver::Auto`] stands for on a grid of `ndim` axes at `order` (any
    /// other solver stands for itself): [`Solver::Blocks`] at first order from 2 axes up,
    /// [`Solver::Sweep`] otherwise (second order has no block solver). Measured side by
    /// side (`tests/bench/fmm-vs-scikit-fmm.sh --only learned`, solve ms, loaded machine):
    /// learned box3d W at 200^3 blocks 1529 / sweep 4962 / untidy 4265; learned fig10 W at
    /// 2000^2 blocks 427 / sweep 663; `examples/probe.rs` (CPU ms) 2000^2 smooth field
    /// from a corner 188 / 236, but the 2000^2 maze 122 / 105 (the one map measured where
    /// the sweep wins).
    pub fn resolve(self, ndim: usize, order: Order) -> Solver {
        match self {
            Solver::Auto if order == Order::First && ndim >= 2 => Solver::Blocks,
            Solver::Auto => Solver::Sweep,
            other => other,
        }
    }

    /// The canonical name of each solver, in variant order, for help texts and
    /// [`UnknownSolver`]; [`Solver::from_str`](std::str::FromStr) also takes `fast-marching`
    /// for `fmm`.
    pub const NAMES: &'static [&'static str] = &["fmm", "untidy", "sweep", "blocks", "auto"];
}

/// A solver name that [`Solver`] does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown solver `{name}` (known: {})", known.join(", "))]
pub struct UnknownSolver {
    /// The name as given (e.g. the `--solver` argument).
    pub name: String,
    /// [`Solver::NAMES`], for the message.
    pub known: &'static [&'static str],
}

/// The discretisation and the algorithm of a [`solve`]. The default, first-order Fast
/// Marching, is the reference the other combinations are tested against; the planner's FM²
/// waves use first-order [`Solver::Sweep`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Options {
    /// Upwind difference order: accuracy against the cost of the update.
    pub order: Order,
    /// Algorithm; all of them solve the same discrete equations, within the bounds
    /// documented on each [`Solver`] variant.
    pub solver: Solver,
}

/// How [`distance`] measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DistanceMethod {
    /// First-order Fast Marching from the mask cells at speed 1, as in the FM² paper.
    #[default]
    FastMarching,
    /// Exact Euclidean distance between cell centres.
    ExactEdt,
}

/// Arrival time T of `|grad T| F = 1` (T in length/speed units, using `speed.cell()`).
///
/// `F = 0` cells are impassable. Unreachable cells (F = 0, or walled off) get
/// `f64::INFINITY`. Sources keep their given time exactly; when two sources name the same
/// cell, the earlier time wins.
pub fn solve(
    speed: &Grid<f64>,
    sources: &[Source],
    opts: &Options,
) -> Result<Grid<f64>, SolveError> {
    solve_until(speed, sources, opts, &[])
}

/// Cell steps (of the dearest neighbour of a target) past the targets' largest time after
/// which [`solve_until`] stops.
pub const UNTIL_CELL_STEPS: f64 = 4.0;

/// [`solve`] for a caller that will only descend from the cells `targets` (flat indices):
/// with [`Solver::Blocks`] (or `Auto` resolving to it) the solve stops once no queued time
/// lies below the targets' largest time `T` plus [`UNTIL_CELL_STEPS`] steps of the
/// slowest cell around them (their `3^n` neighbourhood). Every cell at or below `T` (all a
/// descent from a target visits) and the targets' neighbours then hold the whole solve's
/// times, bit for bit on one thread (the block solver's wave is causal: see `blocks.rs`);
/// cells above are upper bounds or `f64::INFINITY`, so the result is not for pictures or
/// other starts. With no targets, any target blocked or outside the grid, or another
/// solver, it is [`solve`].
pub fn solve_until(
    speed: &Grid<f64>,
    sources: &[Source],
    opts: &Options,
    targets: &[usize],
) -> Result<Grid<f64>, SolveError> {
    let (f_min, f_max) = check_speed(speed)?;
    let starts = check_sources(speed, sources, |i| speed.data()[i] == 0.0)?;
    let field = Field {
        f: speed.data(),
        f_max,
        f_min,
    };
    let blocked = |i: usize| speed.data()[i] == 0.0;
    let usable = targets.iter().all(|&i| i < speed.len() && !blocked(i));
    let targets = if usable { targets } else { &[] };
    let t = by_dim(speed, field, blocked, &starts, opts, targets);
    Ok(Grid::from_vec(speed.shape(), speed.cell(), t)?)
}

/// Distance (in `mask.cell()` units) from every cell to the nearest `true` cell of `mask`;
/// 0 on mask cells. (FM² first wave.) If `mask` has no `true` cell: every cell INFINITY.
pub fn distance(mask: &Grid<bool>, method: DistanceMethod) -> Result<Grid<f64>, SolveError> {
    match method {
        DistanceMethod::FastMarching => {
            let starts: Vec<(Vec<usize>, usize, f64)> = mask
                .data()
                .iter()
                .enumerate()
                .filter(|(_, m)| **m)
                .map(|(i, _)| (mask.index_of(i), i, 0.0))
                .collect();
            let opts = Options::default();
            let t = by_dim(mask, Uniform(1.0), |_| false, &starts, &opts, &[]);
            Ok(Grid::from_vec(mask.shape(), mask.cell(), t)?)
        }
        DistanceMethod::ExactEdt => {
            let f = edt::squared_edt_of_mask(
                mask.data(),
                mask.shape(),
                mask.strides(),
                mask.cell(),
                true,
            );
            Ok(Grid::from_vec(mask.shape(), mask.cell(), f)?)
        }
    }
}

/// As [`distance`] by [`DistanceMethod::ExactEdt`], with the flat index of each cell's nearest
/// `true` cell (`usize::MAX` everywhere when `mask` has none).
pub fn nearest(mask: &Grid<bool>) -> Result<(Grid<f64>, Vec<usize>), SolveError> {
    let mut f = Vec::with_capacity(mask.len());
    let mut near = Vec::with_capacity(mask.len());
    for (i, &m) in mask.data().iter().enumerate() {
        f.push(if m { 0.0 } else { f64::INFINITY });
        near.push(if m { i } else { usize::MAX });
    }
    edt::squared_edt_nearest(&mut f, &mut near, mask.shape(), mask.strides(), mask.cell());
    for v in &mut f {
        *v = v.sqrt();
    }
    Ok((Grid::from_vec(mask.shape(), mask.cell(), f)?, near))
}

/// Rejects speeds no solver can use, naming the first bad cell; returns the smallest
/// positive and the largest speed.
fn check_speed(speed: &Grid<f64>) -> Result<(f64, f64), SolveError> {
    // One pass for the common, valid map (the speed is as large as the times: a second
    // pass costs a few percent of a fast solve); the bad cell is looked up only on failure.
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    let mut ok = true;
    for &f in speed.data() {
        ok &= f.is_finite() && f >= 0.0;
        if f > 0.0 {
            lo = lo.min(f);
        }
        hi = hi.max(f);
    }
    if ok {
        return Ok((lo, hi));
    }
    let bad = speed
        .data()
        .iter()
        .position(|&f| !(f.is_finite() && f >= 0.0));
    let i = bad.unwrap_or(0);
    let cell = speed.index_of(i);
    let value = speed.data()[i];
    Err(if value.is_nan() {
        SolveError::NanSpeed { cell }
    } else if value < 0.0 {
        SolveError::NegativeSpeed { cell, value }
    } else {
        SolveError::InfiniteSpeed { cell }
    })
}

/// Validates the sources; returns (multi-index, flat index, time) for each.
fn check_sources<T>(
    grid: &Grid<T>,
    sources: &[Source],
    blocked: impl Fn(usize) -> bool,
) -> Result<Vec<(Vec<usize>, usize, f64)>, SolveError> {
    if sources.is_empty() {
        return Err(SolveError::NoSource);
    }
    sources
        .iter()
        .map(|s| {
            if s.cell.len() != grid.ndim() {
                return Err(SolveError::SourceAxes {
                    cell: s.cell.clone(),
                    got: s.cell.len(),
                    ndim: grid.ndim(),
                });
            }
            let i = grid
                .flat_index(&s.cell)
                .ok_or_else(|| SolveError::SourceOutside {
                    cell: s.cell.clone(),
                    shape: grid.shape().to_vec(),
                })?;
            if blocked(i) {
                return Err(SolveError::SourceBlocked {
                    cell: s.cell.clone(),
                });
            }
            if !s.time.is_finite() {
                return Err(SolveError::SourceTime {
                    cell: s.cell.clone(),
                    time: s.time,
                });
            }
            Ok((s.cell.clone(), i, s.time))
        })
        .collect()
}

/// Monomorphises the solver for the grid's number of axes.
fn by_dim<T, S: Speed>(
    grid: &Grid<T>,
    speed: S,
    blocked: impl Fn(usize) -> bool,
    starts: &[(Vec<usize>, usize, f64)],
    opts: &Options,
    targets: &[usize],
) -> Vec<f64> {
    match grid.ndim() {
        1 => solve_dim::<1, T, S>(grid, speed, blocked, starts, opts, targets),
        2 => solve_dim::<2, T, S>(grid, speed, blocked, starts, opts, targets),
        3 => solve_dim::<3, T, S>(grid, speed, blocked, starts, opts, targets),
        4 => solve_dim::<4, T, S>(grid, speed, blocked, starts, opts, targets),
        5 => solve_dim::<5, T, S>(grid, speed, blocked, starts, opts, targets),
        6 => solve_dim::<6, T, S>(grid, speed, blocked, starts, opts, targets),
        7 => solve_dim::<7, T, S>(grid, speed, blocked, starts, opts, targets),
        _ => solve_dim::<8, T, S>(grid, speed, blocked, starts, opts, targets),
    }
}

fn solve_dim<const D: usize, T, S: Speed>(
    grid: &Grid<T>,
    speed: S,
    blocked: impl Fn(usize) -> bool,
    starts: &[(Vec<usize>, usize, f64)],
    opts: &Options,
    targets: &[usize],
) -> Vec<f64> {
    let st = Stencil::<D>::new(grid);
    let mut state = st.states(|i| if blocked(i) { BLOCKED } else { FAR });
    let opts = &Options {
        solver: opts.solver.resolve(D, opts.order),
        ..*opts
    };
    // The label-correcting solver reads neighbour times without looking at their state,
    // so it keeps its times padded (infinite on the padding) and unpads them at the end.
    let padded = match (opts.solver, opts.order) {
        (Solver::Sweep | Solver::Blocks, _) | (Solver::Untidy, Order::First) => true,
        (Solver::FastMarching | Solver::Auto, _) | (Solver::Untidy, Order::Second) => false,
    };
    let mut t = vec![f64::INFINITY; if padded { st.plen } else { grid.len() }];
    let at = |p: usize, i: usize| if padded { p } else { i };
    let mut queue = Vec::with_capacity(starts.len());
    for (idx, i, time) in starts {
        let p = st.padded(idx);
        if state[p] != SOURCE || *time < t[at(p, *i)] {
            t[at(p, *i)] = *time;
        }
        if state[p] != SOURCE {
            state[p] = SOURCE;
            queue.push((p, *i));
        }
    }
    if opts.order == Order::Second {
        start::exact_balls(
            &st,
            grid.cell(),
            speed,
            &mut state,
            &mut t,
            &mut queue,
            starts,
            padded,
        );
    }
    if padded {
        match (opts.solver, opts.order) {
            (Solver::Sweep, Order::First) => {
                sweep::sweep::<D, false, S>(&st, &mut state, &mut t, speed, queue)
            }
            (Solver::Blocks, Order::First) => {
                let stop =
                    (!targets.is_empty()).then(|| until(grid, &st, speed, &blocked, targets));
                let state = std::mem::take(&mut state);
                t = blocks::blocks::<D, S>(&st, state, t, speed, queue, stop.as_ref());
            }
            (Solver::Sweep | Solver::Blocks, Order::Second) => {
                sweep::sweep::<D, true, S>(&st, &mut state, &mut t, speed, queue)
            }
            _ => untidy::untidy::<D, S>(&st, &mut state, &mut t, speed, queue),
        }
        return st.unpad(t);
    }
    // 32-bit indices halve the queue's memory traffic; past them, a binary heap.
    let narrow = u32::try_from(st.plen).is_ok();
    let (s, tt) = (&mut state, &mut t);
    match (opts.order, narrow) {
        (Order::First, true) => {
            march::march::<D, false, S, _>(&st, s, tt, speed, queue, queue::RadixHeap::new())
        }
        (Order::Second, true) => {
            march::march::<D, true, S, _>(&st, s, tt, speed, queue, queue::RadixHeap::new())
        }
        (Order::First, false) => {
            march::march::<D, false, S, _>(&st, s, tt, speed, queue, queue::WideHeap::default())
        }
        (Order::Second, false) => {
            march::march::<D, true, S, _>(&st, s, tt, speed, queue, queue::WideHeap::default())
        }
    }
    t
}

/// The block solver's stop for `targets` (see [`solve_until`]): their padded cells, and
/// [`UNTIL_CELL_STEPS`] steps of the largest cell size at the slowest passable slowness in
/// their `3^D` neighbourhoods.
fn until<const D: usize, T, S: Speed>(
    grid: &Grid<T>,
    st: &Stencil<D>,
    speed: S,
    blocked: impl Fn(usize) -> bool,
    targets: &[usize],
) -> blocks::Stop {
    let h = grid.cell().iter().copied().fold(0.0, f64::max);
    let mut slowest = 0.0f64;
    let mut cells = Vec::with_capacity(targets.len());
    for &i in targets {
        let idx = grid.index_of(i);
        cells.push(st.padded(&idx));
        for k in 0..3usize.pow(D as u32) {
            let mut f = 0;
            let mut rest = k;
            let mut inside = true;
            for (d, &at) in idx.iter().enumerate() {
                let c = (at + rest % 3).checked_sub(1);
                rest /= 3;
                match c {
                    Some(c) if c < st.shape[d] => f += c * st.strides[d],
                    _ => inside = false,
                }
            }
            if inside && !blocked(f) {
                slowest = slowest.max(speed.slowness(f));
            }
        }
    }
    blocks::Stop {
        cells,
        margin: UNTIL_CELL_STEPS * h * slowest,
    }
}

#[cfg(test)]
mod tests;
