//! Anisotropic (Riemannian) arrival times: `T(x) = min over paths of ∫ sqrt(vᵀ M v)`, with a
//! symmetric positive definite matrix `M(x)` per cell, so that a step can be cheap along one
//! direction and dear across it. FM Learning's `flow` method uses it to make the
//! demonstrated direction fast.
//!
//! The scheme is semi-Lagrangian on a stencil of neighbour offsets:
//!
//! `T(x) = min over stencil pairs (a, b), λ in [0, 1] of
//!         (1 - λ) T(x + e_a) + λ T(x + e_b) + |(1 - λ) e_a + λ e_b|_M(x)`
//!
//! where `|v|_M = sqrt(vᵀ M v)`. In 2-D the stencil is the 16 primitive offsets within two
//! cells (`(1, 0), (2, 1), (1, 1), (1, 2), ..`), paired with their angular neighbours: no
//! direction is more than 26.6° from a stencil offset, against 45° for the 8 neighbours,
//! which is what keeps strong anisotropy accurate. In 3-D and up the stencil is the
//! `3^n - 1` ring, pairs being offsets one cell apart along one axis (the ring's edges; its
//! faces are not used), which limits the directions a single update sees and so adds an
//! error of a few percent for strong anisotropy (`three_d_constant_metric_within_its_bound`).
//! For a constant metric the minimum over `λ` has a closed form (`segment_min`): the cost is
//! the norm of an affine function of `λ`, so the objective is convex, and the solver takes
//! its stationary point's value with one square root (`segment_min_past_a`).
//!
//! The anisotropic stencil is not causal (a cell can depend on a neighbour with a larger
//! time), so the equations are solved by label correction: a queue of time buckets (half
//! the cheapest axis step wide, each bucket's cells visited in memory order), a cell
//! re-entered whenever a neighbour lowers it by more than a relative `1e-3`
//! ([`RELATIVE_TOL`]). The result is the scheme's fixed point to that tolerance; a tighter
//! one costs many more passes with a strong drift (on a learned LASA map with drift 0.6:
//! 1.8 heap pops per cell at `1e-3`, 63 at `1e-6`, for paths within 0.1 % of each other).
//!
//! What the planner's descent relies on holds by construction: every reachable cell other
//! than a source takes its time from one or two neighbours of strictly lower time plus a
//! positive cost, and a neighbour is used only when every cell in the index box between the
//! two is passable (no cutting across a blocked corner).

use std::collections::{BTreeMap, VecDeque};

use rayon::prelude::*;

use crate::error::{GridError, SolveError};
use crate::grid::Grid;
use crate::{MAX_DIM, Source, check_sources};

/// Relative improvement below which a cell is not re-entered into the heap.
pub const RELATIVE_TOL: f64 = 1e-3;

/// A symmetric positive definite matrix `M` per cell of a grid and optionally a drift vector
/// `ω` per cell: a step `v` from the sources outwards costs `|v|_M + ⟨ω, v⟩` (a Randers
/// metric, cheaper against `ω` than along it; `|ω|_M⁻¹ < 1` keeps every cost positive). A
/// cell can instead be impassable.
///
/// Stored compactly, 16 bytes a cell whatever the dimension: each cell holds `α`, `β`, `γ`
/// (`f32`) and the index of a *direction* `(T, u)` in a table shared by the cells, and
/// `M = α I + β T`, `ω = γ u`. FM Learning's `flow` metric is of this form with one table
/// entry per demonstrated cell ([`Metric::add_direction`], [`Metric::set_directed`]); away
/// from the demonstrations `β = 0` and the solver's update needs no tensor at all. A matrix
/// of any other form ([`Metric::set`], [`Metric::set_drift`]) gets a table entry of its own
/// (`k + n` f64), kept exactly.
#[derive(Debug, Clone, PartialEq)]
pub struct Metric {
    layout: Grid<()>,
    /// Entries per packed tensor: `n (n + 1) / 2`.
    k: usize,
    cells: Vec<Coeffs>,
    /// The direction table: per entry `T` (packed, `k` entries) then `u` (`n` entries).
    dirs: Vec<f64>,
    /// True once a drift has been set on some cell.
    has_drift: bool,
}

/// One cell of a [`Metric`]: `M = α I + β T_dir`, `ω = γ u_dir`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Coeffs {
    alpha: f32,
    beta: f32,
    gamma: f32,
    dir: u32,
}

/// [`Coeffs::dir`] of a cell without a direction (`M = α I`, no drift).
const NO_DIR: u32 = u32::MAX;
/// [`Coeffs::dir`] of an impassable cell.
const BLOCKED: u32 = u32::MAX - 1;

impl Metric {
    /// The Euclidean metric (`M = I`, speed 1 in every direction) on `shape` with `cell`.
    pub fn identity(shape: &[usize], cell: &[f64]) -> Result<Metric, GridError> {
        let layout = Grid::new(shape, cell, ())?;
        let n = layout.ndim();
        let cells = layout.len();
        let mut data = Vec::new();
        data.try_reserve_exact(cells)
            .map_err(|_| GridError::OutOfMemory {
                shape: shape.to_vec(),
            })?;
        data.resize(
            cells,
            Coeffs {
                alpha: 1.0,
                beta: 0.0,
                gamma: 0.0,
                dir: NO_DIR,
            },
        );
        Ok(Metric {
            layout,
            k: packed_len(n),
            cells: data,
            dirs: Vec::new(),
            has_drift: false,
        })
    }

    /// The isotropic metric of a speed map: `M = I / F^2`, impassable where `F = 0`.
    pub fn isotropic(speed: &Grid<f64>) -> Result<Metric, SolveError> {
        let mut m = Metric::identity(speed.shape(), speed.cell())?;
        for (i, &f) in speed.data().iter().enumerate() {
            if f == 0.0 {
                m.block(i);
                continue;
            }
            m.set_directed(i, 1.0 / (f * f), 0.0, None, 0.0)?;
        }
        Ok(m)
    }

    /// Number of axes.
    pub fn ndim(&self) -> usize {
        self.layout.ndim()
    }
    /// Chebyshev radius, in cells, of the neighbours [`solve_metric`] takes a cell's time
    /// from: 2 in 2-D, 1 otherwise. Every reached cell other than a source has a neighbour
    /// this close, with a lower time and a free index box between the two.
    pub fn reach(&self) -> usize {
        if self.ndim() == 2 {
            REACH_2D as usize
        } else {
            1
        }
    }
    /// Cells per axis.
    pub fn shape(&self) -> &[usize] {
        self.layout.shape()
    }
    /// Cell size per axis.
    pub fn cell(&self) -> &[f64] {
        self.layout.cell()
    }
    /// Number of cells.
    pub fn len(&self) -> usize {
        self.layout.len()
    }
    /// True for a grid without cells (never: every axis has at least one).
    pub fn is_empty(&self) -> bool {
        self.layout.is_empty()
    }
    /// The grid layout (shape, strides, cell size) without data.
    pub fn layout(&self) -> &Grid<()> {
        &self.layout
    }
    /// Entries of the direction table ([`Metric::add_direction`] and the cells
    /// [`Metric::set`] or [`Metric::set_drift`] gave one of their own).
    pub fn directions(&self) -> usize {
        self.dirs.len() / (self.k + self.ndim())
    }

    /// Adds a direction `(T, u)` to the table for [`Metric::set_directed`]: `t` a packed
    /// symmetric positive semi-definite matrix (`n (n + 1) / 2` entries), `u` a vector (`n`).
    /// Refuses non-finite entries (naming no cell: none uses it yet, `cell` is empty).
    pub fn add_direction(&mut self, t: &[f64], u: &[f64]) -> Result<u32, SolveError> {
        let n = self.ndim();
        let bad = || SolveError::BadMetric { cell: Vec::new() };
        if t.len() != self.k || u.len() != n || t.iter().chain(u).any(|v| !v.is_finite()) {
            return Err(bad());
        }
        let index = u32::try_from(self.directions())
            .ok()
            .filter(|&i| i < BLOCKED)
            .ok_or_else(bad)?;
        self.dirs.extend_from_slice(t);
        self.dirs.extend_from_slice(u);
        Ok(index)
    }

    /// Sets cell `flat` to `M = α I + β T`, `ω = γ u` for the direction `dir`
    /// ([`Metric::add_direction`]; `None`: `M = α I` and no drift). The coefficients are
    /// kept as `f32` (a relative `6e-8`, far below the solver's [`RELATIVE_TOL`]). Refuses,
    /// naming the cell, an `M` that is not positive definite, non-finite coefficients, an
    /// unknown direction, or a drift with `|ω|_M⁻¹ >= 1`.
    pub fn set_directed(
        &mut self,
        flat: usize,
        alpha: f64,
        beta: f64,
        dir: Option<u32>,
        gamma: f64,
    ) -> Result<(), SolveError> {
        let bad = || SolveError::BadMetric {
            cell: self.layout.index_of(flat),
        };
        if flat >= self.len() {
            return Err(bad());
        }
        let (c, drift) = self
            .table()
            .directed(alpha, beta, dir, gamma)
            .ok_or_else(bad)?;
        self.cells[flat] = c;
        self.has_drift |= drift;
        Ok(())
    }

    /// Sets cell `flat` to `M = α I + β T` for the direction `dir` and the drift `ω = γ u`
    /// along its `u` with `γ` such that `|ω|_M⁻¹ = kappa` (`0 <= kappa < 1`): a drift of a
    /// given strength relative to the cell's metric, as FM Learning's `flow` sets it. No
    /// drift where `u = 0`. One factorisation of `M` both checks it and gives `|u|_M⁻¹`
    /// (setting the matrix, [`Metric::raise`], then [`Metric::set_directed`] with the drift
    /// take four). Refuses as [`Metric::set_directed`] does, and a `kappa` outside `[0, 1)`.
    pub fn set_directed_drift(
        &mut self,
        flat: usize,
        alpha: f64,
        beta: f64,
        dir: u32,
        kappa: f64,
    ) -> Result<(), SolveError> {
        let bad = || SolveError::BadMetric {
            cell: self.layout.index_of(flat),
        };
        if flat >= self.len() {
            return Err(bad());
        }
        let (c, drift) = self
            .table()
            .directed_drift(alpha, beta, dir, kappa)
            .ok_or_else(bad)?;
        self.cells[flat] = c;
        self.has_drift |= drift;
        Ok(())
    }

    /// Runs `f` on each row of the metric (the cells that share their index along the first
    /// axis, in memory order), the rows shared out over rayon's pool, to set many cells on
    /// every core: a [`Row`] has [`Metric::set_directed`], [`Metric::set_directed_drift`]
    /// and [`Metric::block`] for its cells, with the same checks and the same result as one
    /// cell at a time. Returns the first error in row order (rows may then be left half
    /// set).
    pub fn par_rows<F>(&mut self, f: F) -> Result<(), SolveError>
    where
        F: Fn(&mut Row<'_>) -> Result<(), SolveError> + Sync,
    {
        // `Metric::table`'s view, built from the fields: the cells are borrowed apart.
        let table = Table {
            n: self.layout.ndim(),
            k: self.k,
            dirs: &self.dirs,
        };
        let layout = &self.layout;
        let row = layout.strides().first().copied().unwrap_or(1).max(1);
        let done: Vec<Result<bool, SolveError>> = self
            .cells
            .par_chunks_mut(row)
            .enumerate()
            .map(|(r, cells)| {
                let mut row = Row {
                    first: r * row,
                    cells,
                    table,
                    layout,
                    drift: false,
                };
                f(&mut row).map(|()| row.drift)
            })
            .collect();
        for r in done {
            self.has_drift |= r?;
        }
        Ok(())
    }

    /// The direction table, as the cells' coefficients are read with it.
    fn table(&self) -> Table<'_> {
        Table {
            n: self.layout.ndim(),
            k: self.k,
            dirs: &self.dirs,
        }
    }

    /// Sets the packed upper triangle of cell `flat` (`n (n + 1) / 2` entries), keeping its
    /// drift. Refuses a matrix that is not symmetric positive definite with finite entries,
    /// naming the cell. A multiple of `I` on a cell without drift is stored as `α` alone;
    /// any other matrix gets a table entry of its own.
    pub fn set(&mut self, flat: usize, upper: &[f64]) -> Result<(), SolveError> {
        let n = self.ndim();
        let bad = || SolveError::BadMetric {
            cell: self.layout.index_of(flat),
        };
        if upper.len() != self.k || flat >= self.len() {
            return Err(bad());
        }
        if upper.iter().any(|v| !v.is_finite()) || cholesky(n, upper).is_none() {
            return Err(bad());
        }
        let omega = self.drift_of(flat);
        let scalar = (0..n)
            .all(|i| (i..n).all(|j| upper[packed(n, i, j)] == if i == j { upper[0] } else { 0.0 }));
        if scalar && omega.is_none() {
            return self.set_directed(flat, upper[0], 0.0, None, 0.0);
        }
        let u = omega.unwrap_or([0.0; MAX_DIM]);
        let dir = self
            .add_direction(upper, &u[..n])
            .map_err(|_| SolveError::BadMetric {
                cell: self.layout.index_of(flat),
            })?;
        let gamma = if omega.is_some() { 1.0 } else { 0.0 };
        self.cells[flat] = Coeffs {
            alpha: 0.0,
            beta: 1.0,
            gamma,
            dir,
        };
        Ok(())
    }

    /// Sets the drift `ω` of cell `flat` (`n` entries, after its matrix: the bound depends on
    /// it), giving the cell a table entry of its own. Refuses a non-finite `ω` or one with
    /// `|ω|_M⁻¹ >= 1` (some step would cost nothing or less), naming the cell.
    pub fn set_drift(&mut self, flat: usize, omega: &[f64]) -> Result<(), SolveError> {
        let n = self.ndim();
        let bad = || SolveError::BadMetric {
            cell: self.layout.index_of(flat),
        };
        if omega.len() != n || flat >= self.len() || omega.iter().any(|v| !v.is_finite()) {
            return Err(bad());
        }
        if self.is_blocked(flat) {
            return Err(bad());
        }
        let mut raised = [0.0; MAX_DIM];
        if !self.raise(flat, omega, &mut raised[..n]) {
            return Err(bad());
        }
        let dual: f64 = (0..n).map(|a| omega[a] * raised[a]).sum();
        if dual.is_nan() || dual >= 1.0 {
            return Err(bad());
        }
        let m = self.tensor(flat);
        let dir = self
            .add_direction(&m[..self.k], omega)
            .map_err(|_| SolveError::BadMetric {
                cell: self.layout.index_of(flat),
            })?;
        self.cells[flat] = Coeffs {
            alpha: 0.0,
            beta: 1.0,
            gamma: 1.0,
            dir,
        };
        self.has_drift = true;
        Ok(())
    }

    /// The drift `ω` of cell `flat` (`n` entries used), `None` where none was ever set on
    /// this metric (zero on the cells without one once a drift was set somewhere).
    pub fn drift(&self, flat: usize) -> Option<[f64; MAX_DIM]> {
        if !self.has_drift || flat >= self.len() {
            return None;
        }
        Some(self.drift_of(flat).unwrap_or([0.0; MAX_DIM]))
    }

    /// The drift of cell `flat` if it has a nonzero `γ`.
    fn drift_of(&self, flat: usize) -> Option<[f64; MAX_DIM]> {
        self.table().drift(self.cells.get(flat)?)
    }

    /// Makes cell `flat` impassable.
    pub fn block(&mut self, flat: usize) {
        if let Some(c) = self.cells.get_mut(flat) {
            c.dir = BLOCKED;
            c.gamma = 0.0;
        }
    }

    /// The coefficients `(α, β)` of cell `flat`'s `M = α I + β T` as they are kept (`f32`,
    /// widened); `None` on an impassable cell or past the end. `β = 0` on a cell without a
    /// direction; a cell set by [`Metric::set`] reads `(0, 1)` (its matrix is its own `T`).
    pub fn coefficients(&self, flat: usize) -> Option<(f64, f64)> {
        self.cells
            .get(flat)
            .filter(|c| c.dir != BLOCKED)
            .map(|c| (f64::from(c.alpha), f64::from(c.beta)))
    }

    /// True if cell `flat` is impassable (or past the end).
    pub fn is_blocked(&self, flat: usize) -> bool {
        self.cells.get(flat).is_none_or(|c| c.dir == BLOCKED)
    }

    /// The packed upper triangle of cell `flat` (`n (n + 1) / 2` entries used; the identity
    /// on a blocked cell or past the end).
    pub fn tensor(&self, flat: usize) -> [f64; MAX_PACKED] {
        let n = self.ndim();
        match self.cells.get(flat).filter(|c| c.dir != BLOCKED) {
            Some(c) => self.table().tensor(c),
            None => {
                let mut m = [0.0; MAX_PACKED];
                for a in 0..n {
                    m[packed(n, a, a)] = 1.0;
                }
                m
            }
        }
    }

    /// `vᵀ M v` at cell `flat`: the squared cost of the step `v` (length units).
    pub fn quadratic(&self, flat: usize, v: &[f64]) -> f64 {
        quad(self.ndim(), &self.tensor(flat), v, v)
    }

    /// The direction of fastest descent of a function with gradient `g` at cell `flat` under
    /// the metric: `M⁻¹ g` into `out` (the characteristic direction of the eikonal
    /// equation). False on a blocked cell.
    pub fn raise(&self, flat: usize, g: &[f64], out: &mut [f64]) -> bool {
        let n = self.ndim();
        if self.is_blocked(flat) {
            return false;
        }
        let Some(l) = cholesky(n, &self.tensor(flat)) else {
            return false;
        };
        solve_factored(n, &l, g, out);
        true
    }
}

/// The direction table, with the sizes a cell's coefficients are read with: what a cell's
/// matrix and drift need besides its own [`Coeffs`].
#[derive(Debug, Clone, Copy)]
struct Table<'a> {
    n: usize,
    k: usize,
    dirs: &'a [f64],
}

impl Table<'_> {
    fn directions(&self) -> usize {
        self.dirs.len() / (self.k + self.n)
    }

    /// The packed `M` of a passable cell.
    fn tensor(&self, c: &Coeffs) -> [f64; MAX_PACKED] {
        let (n, k) = (self.n, self.k);
        let mut m = [0.0; MAX_PACKED];
        if c.dir != NO_DIR && c.beta != 0.0 {
            let at = c.dir as usize * (k + n);
            for (o, t) in m.iter_mut().zip(&self.dirs[at..at + k]) {
                *o = f64::from(c.beta) * t;
            }
        }
        for a in 0..n {
            m[packed(n, a, a)] += f64::from(c.alpha);
        }
        m
    }

    /// The drift `ω = γ u` of a cell with a nonzero `γ`.
    fn drift(&self, c: &Coeffs) -> Option<[f64; MAX_DIM]> {
        let (n, k) = (self.n, self.k);
        if c.gamma == 0.0 || c.dir >= BLOCKED {
            return None;
        }
        let at = c.dir as usize * (k + n) + k;
        let mut out = [0.0; MAX_DIM];
        for (o, u) in out.iter_mut().zip(&self.dirs[at..at + n]) {
            *o = f64::from(c.gamma) * u;
        }
        Some(out)
    }

    /// True unless the cell has a drift with `|ω|_M⁻¹ >= 1` (or not a number); false for a
    /// drift on a matrix that is not positive definite.
    fn drift_bounded(&self, c: &Coeffs) -> bool {
        let n = self.n;
        let Some(omega) = self.drift(c) else {
            return true;
        };
        let Some(l) = cholesky(n, &self.tensor(c)) else {
            return false;
        };
        let mut raised = [0.0; MAX_DIM];
        solve_factored(n, &l, &omega[..n], &mut raised[..n]);
        let dual: f64 = (0..n).map(|a| omega[a] * raised[a]).sum();
        !dual.is_nan() && dual < 1.0
    }

    /// [`Metric::set_directed`]'s cell, if it passes its checks, and whether it sets the
    /// metric's drift flag.
    fn directed(
        &self,
        alpha: f64,
        beta: f64,
        dir: Option<u32>,
        gamma: f64,
    ) -> Option<(Coeffs, bool)> {
        let n = self.n;
        let dir = match dir {
            Some(d) if (d as usize) < self.directions() => d,
            Some(_) => return None,
            None => NO_DIR,
        };
        if ![alpha, beta, gamma].iter().all(|v| v.is_finite()) {
            return None;
        }
        let c = Coeffs {
            alpha: alpha as f32,
            beta: if dir == NO_DIR { 0.0 } else { beta as f32 },
            gamma: if dir == NO_DIR { 0.0 } else { gamma as f32 },
            dir,
        };
        let ok = if c.beta == 0.0 {
            // M = α I: positive definite for α > 0, and |ω|²_M⁻¹ = |ω|² / α.
            let drift: f64 = self
                .drift(&c)
                .map_or(0.0, |w| w[..n].iter().map(|v| v * v).sum());
            c.alpha > 0.0 && c.alpha.is_finite() && drift / f64::from(c.alpha) < 1.0
        } else {
            cholesky(n, &self.tensor(&c)).is_some() && self.drift_bounded(&c)
        };
        ok.then_some((c, gamma != 0.0 && dir != NO_DIR))
    }

    /// [`Metric::set_directed_drift`]'s cell, if it passes its checks, and whether it sets
    /// the metric's drift flag.
    fn directed_drift(
        &self,
        alpha: f64,
        beta: f64,
        dir: u32,
        kappa: f64,
    ) -> Option<(Coeffs, bool)> {
        let (n, k) = (self.n, self.k);
        if dir as usize >= self.directions()
            || ![alpha, beta].iter().all(|v| v.is_finite())
            || !(0.0..1.0).contains(&kappa)
        {
            return None;
        }
        let mut c = Coeffs {
            alpha: alpha as f32,
            beta: beta as f32,
            gamma: 0.0,
            dir,
        };
        let at = dir as usize * (k + n) + k;
        let mut u = [0.0; MAX_DIM];
        u[..n].copy_from_slice(&self.dirs[at..at + n]);
        let mut raised = [0.0; MAX_DIM];
        let a = f64::from(c.alpha);
        if c.beta == 0.0 && a > 0.0 && a.is_finite() {
            // M = α I: its factor is sqrt(α) I, so this is `solve_factored`'s arithmetic.
            let root = a.sqrt();
            for (r, v) in raised.iter_mut().zip(&u).take(n) {
                *r = v / root / root;
            }
        } else {
            let l = cholesky(n, &self.tensor(&c))?;
            solve_factored(n, &l, &u[..n], &mut raised[..n]);
        }
        let dual = (0..n).map(|a| u[a] * raised[a]).sum::<f64>().sqrt();
        if dual > 0.0 && kappa > 0.0 {
            let gamma = (kappa / dual) as f32;
            // γ rounded to f32 may overshoot `kappa` by a relative 6e-8: still below 1.
            if !gamma.is_finite() || f64::from(gamma) * dual >= 1.0 {
                return None;
            }
            c.gamma = gamma;
            return Some((c, true));
        }
        Some((c, false))
    }
}

/// The cells of one row of a [`Metric`] (those sharing their index along the first axis),
/// set on one thread while [`Metric::par_rows`] sets the other rows on others.
#[derive(Debug)]
pub struct Row<'a> {
    first: usize,
    cells: &'a mut [Coeffs],
    table: Table<'a>,
    layout: &'a Grid<()>,
    drift: bool,
}

impl Row<'_> {
    /// Flat index of the row's first cell: its cell `i` is the metric's `first() + i`.
    pub fn first(&self) -> usize {
        self.first
    }

    /// Cells in the row.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// True if the row has no cells.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// [`Metric::block`] on the row's cell `i`.
    pub fn block(&mut self, i: usize) {
        if let Some(c) = self.cells.get_mut(i) {
            c.dir = BLOCKED;
            c.gamma = 0.0;
        }
    }

    /// [`Metric::set_directed`] on the row's cell `i` (an error names the metric's cell).
    pub fn set_directed(
        &mut self,
        i: usize,
        alpha: f64,
        beta: f64,
        dir: Option<u32>,
        gamma: f64,
    ) -> Result<(), SolveError> {
        let cell = self.table.directed(alpha, beta, dir, gamma);
        self.put(i, cell)
    }

    /// [`Metric::set_directed_drift`] on the row's cell `i` (an error names the metric's
    /// cell).
    pub fn set_directed_drift(
        &mut self,
        i: usize,
        alpha: f64,
        beta: f64,
        dir: u32,
        kappa: f64,
    ) -> Result<(), SolveError> {
        let cell = self.table.directed_drift(alpha, beta, dir, kappa);
        self.put(i, cell)
    }

    fn put(&mut self, i: usize, cell: Option<(Coeffs, bool)>) -> Result<(), SolveError> {
        match (self.cells.get_mut(i), cell) {
            (Some(slot), Some((c, drift))) => {
                *slot = c;
                self.drift |= drift;
                Ok(())
            }
            _ => Err(SolveError::BadMetric {
                cell: self.layout.index_of(self.first + i),
            }),
        }
    }
}

/// `M⁻¹ g` into `out` from the Cholesky factor `l` of `M` ([`cholesky`]'s layout): `L y = g`,
/// then `Lᵀ x = y`.
fn solve_factored(n: usize, l: &[f64; MAX_DIM * MAX_DIM], g: &[f64], out: &mut [f64]) {
    let mut y = [0.0; MAX_DIM];
    for i in 0..n {
        let mut s = g[i];
        for j in 0..i {
            s -= l[i * MAX_DIM + j] * y[j];
        }
        y[i] = s / l[i * MAX_DIM + i];
    }
    for i in (0..n).rev() {
        let mut s = y[i];
        for j in i + 1..n {
            s -= l[j * MAX_DIM + i] * out[j];
        }
        out[i] = s / l[i * MAX_DIM + i];
    }
}

/// Entries of the packed upper triangle of an `n x n` symmetric matrix: `n (n + 1) / 2`.
pub fn packed_len(n: usize) -> usize {
    n * (n + 1) / 2
}

/// Index of entry `(i, j)` (either order) in the packed upper triangle of an `n x n`
/// symmetric matrix, as [`Metric::set`] takes it.
pub fn packed(n: usize, i: usize, j: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    i * n - i * (i + 1) / 2 + j
}

/// `uᵀ M v` for the packed symmetric `m`.
fn quad(n: usize, m: &[f64], u: &[f64], v: &[f64]) -> f64 {
    let mut s = 0.0;
    for i in 0..n {
        for j in 0..n {
            s += u[i] * m[packed(n, i, j)] * v[j];
        }
    }
    s
}

/// Cholesky factor (lower, row-major with row stride `MAX_DIM`) of the packed symmetric
/// `m`; `None` unless positive definite.
fn cholesky(n: usize, m: &[f64]) -> Option<[f64; MAX_DIM * MAX_DIM]> {
    let mut l = [0.0; MAX_DIM * MAX_DIM];
    for i in 0..n {
        for j in 0..=i {
            let mut s = m[packed(n, i, j)];
            for k in 0..j {
                s -= l[i * MAX_DIM + k] * l[j * MAX_DIM + k];
            }
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                l[i * MAX_DIM + i] = s.sqrt();
            } else {
                l[i * MAX_DIM + j] = s / l[j * MAX_DIM + j];
            }
        }
    }
    Some(l)
}

/// `min over λ in [0, 1] of (1 - λ) ta + λ tb + |p + λ r|_M`, with `r = q - p`, given the
/// quadratic form's coefficients `c = pᵀMp`, `bb = pᵀMr`, `a = rᵀMr`.
///
/// The objective is convex (a linear term plus a norm of an affine map). Its stationary
/// point solves `(aλ + bb) = -δ sqrt(aλ² + 2bbλ + c)`, `δ = tb - ta`; with
/// `u = aλ + bb` and `k = ac - bb² >= 0` that is `u² (a - δ²) = δ² k`, so for `a > δ²`
/// `u = -sign(δ) |δ| sqrt(k / (a - δ²))`, clamped to the segment; otherwise the objective is
/// monotone and the better end wins.
#[cfg(test)]
fn segment_min(ta: f64, tb: f64, a: f64, bb: f64, c: f64) -> f64 {
    let at = |l: f64| (1.0 - l) * ta + l * tb + (a * l * l + 2.0 * bb * l + c).max(0.0).sqrt();
    let ends = at(0.0).min(at(1.0));
    let delta = tb - ta;
    let room = a - delta * delta;
    if a <= 0.0 || room <= 0.0 {
        return ends;
    }
    let k = (a * c - bb * bb).max(0.0);
    let u = -delta * (k / room).sqrt();
    let l = (u - bb) / a;
    if l > 0.0 && l < 1.0 {
        ends.min(at(l))
    } else {
        ends
    }
}

/// [`segment_min`] without the end at `a` (`λ = 0`, worth `ta + sqrt(c)`, which the solver
/// has already, or knows to be too late): the stationary point's value when it lies inside
/// the segment, else the end at `b` when the objective falls towards it, else infinity.
///
/// One square root: with `room = a - δ²` and `s = sqrt(k / room)`, the stationary point is
/// `λ = (-δ s - bb) / a` and its value `ta + (s room - δ bb) / a` (there the norm is `s`);
/// the objective is convex, so a stationary point inside the segment is its minimum, one at
/// or before `λ = 0` makes the end at `a` the minimum, and one at or past `λ = 1` the end at
/// `b`. For `room <= 0` the objective is monotone, falling towards `b` when `δ < 0`.
fn segment_min_past_a(ta: f64, tb: f64, a: f64, bb: f64, c: f64) -> f64 {
    let end_b = || tb + (a + 2.0 * bb + c).max(0.0).sqrt();
    let delta = tb - ta;
    let room = a - delta * delta;
    if a <= 0.0 || room <= 0.0 {
        return if delta < 0.0 { end_b() } else { f64::INFINITY };
    }
    let s = ((a * c - bb * bb).max(0.0) / room).sqrt();
    // `λ a`, compared with the segment's ends scaled by `a > 0`: no division on the way.
    let la = -delta * s - bb;
    if la <= 0.0 {
        f64::INFINITY
    } else if la >= a {
        end_b()
    } else {
        ta + (s * room - delta * bb) / a
    }
}

/// One neighbour offset: its cell steps, its length vector, and the cells (as steps) that
/// must be passable for it to be used: the index box between the two cells.
struct Offset {
    steps: [i8; MAX_DIM],
    vec: [f64; MAX_DIM],
    box_steps: Vec<[i8; MAX_DIM]>,
    /// Offsets whose segment with this one is an update triangle's far side.
    adjacent: Vec<usize>,
}

/// Chebyshev radius of the 2-D stencil (16 directions); 1 (the `3^n - 1` ring) otherwise.
const REACH_2D: i8 = 2;

/// The stencil's offsets with their boxes and adjacency.
///
/// In 2-D: the 16 primitive vectors of Chebyshev length at most 2, in angular order, each
/// adjacent to its two angular neighbours (consecutive vectors span a unit-area triangle, so
/// every direction lies in exactly one update triangle, at most 26.6° wide). In 3-D and up:
/// the `3^n - 1` ring, offsets adjacent when they differ by one cell along one axis.
fn offsets(n: usize, cell: &[f64]) -> Vec<Offset> {
    let mut all: Vec<[i8; MAX_DIM]> = Vec::new();
    let mut adjacency: Vec<Vec<usize>> = Vec::new();
    if n == 2 {
        let r = REACH_2D;
        for i in -r..=r {
            for j in -r..=r {
                if gcd(i.unsigned_abs(), j.unsigned_abs()) == 1 {
                    let mut s = [0i8; MAX_DIM];
                    s[0] = i;
                    s[1] = j;
                    all.push(s);
                }
            }
        }
        all.sort_by(|a, b| {
            let angle = |s: &[i8; MAX_DIM]| f64::from(s[1]).atan2(f64::from(s[0]));
            angle(a).total_cmp(&angle(b))
        });
        let k = all.len();
        adjacency = (0..k).map(|i| vec![(i + k - 1) % k, (i + 1) % k]).collect();
    } else {
        let total = 3usize.pow(n as u32);
        for code in 0..total {
            let mut s = [0i8; MAX_DIM];
            let mut c = code;
            for step in s.iter_mut().take(n) {
                *step = (c % 3) as i8 - 1;
                c /= 3;
            }
            if s[..n].iter().any(|&v| v != 0) {
                all.push(s);
            }
        }
        let find = |s: &[i8; MAX_DIM]| all.iter().position(|t| t[..n] == s[..n]);
        for s in &all {
            let mut adjacent = Vec::new();
            for a in 0..n {
                for d in [-1i8, 1] {
                    let mut t = *s;
                    t[a] += d;
                    if t[a].abs() <= 1 && t[..n].iter().any(|&v| v != 0) {
                        adjacent.extend(find(&t));
                    }
                }
            }
            adjacency.push(adjacent);
        }
    }
    all.iter()
        .zip(adjacency)
        .map(|(s, adjacent)| {
            let mut vec = [0.0; MAX_DIM];
            for a in 0..n {
                vec[a] = f64::from(s[a]) * cell[a];
            }
            Offset {
                steps: *s,
                vec,
                box_steps: box_between(n, s),
                adjacent,
            }
        })
        .collect()
}

fn gcd(a: u8, b: u8) -> u8 {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// Every cell of the index box between the origin and `s`, as steps, the origin left out.
fn box_between(n: usize, s: &[i8; MAX_DIM]) -> Vec<[i8; MAX_DIM]> {
    let mut out = vec![[0i8; MAX_DIM]];
    for a in 0..n {
        let (lo, hi) = (s[a].min(0), s[a].max(0));
        out = out
            .into_iter()
            .flat_map(|t| {
                (lo..=hi).map(move |v| {
                    let mut u = t;
                    u[a] = v;
                    u
                })
            })
            .collect();
    }
    out.retain(|t| t[..n].iter().any(|&v| v != 0));
    out
}

/// The label-correcting queue: cells grouped by time into buckets of a fixed width, the
/// earliest bucket first and its cells in memory order (a 3-D front is far larger than the
/// caches, and a time-ordered heap visits it at random). An entry whose time is no longer
/// its cell's is stale and skipped.
///
/// An entry is 8 bytes, the cell's flat index as `u32` and its time as `f32` (the wave
/// refuses grids past `u32::MAX` cells). The time only tells a stale entry from the cell's
/// last one, and `f32` tells them apart exactly as `f64` did: a cell's time is lowered only
/// by more than [`RELATIVE_TOL`] of itself, far more than `f32`'s rounding (`6e-8`
/// relative), and rounding keeps order. The queue was the wave's largest allocation with
/// 16-byte entries (28 MB of the 61 MB heap peak of box3d at 100³, `flow`).
/// One queue entry: a cell and its time when pushed.
type Entry = (u32, f32);

struct Buckets {
    width: f64,
    origin: f64,
    /// Number of the bucket `ring[0]`: the ring holds buckets `first..first + ring.len()`
    /// (some empty), within the window `first..first + RING`, where almost every push
    /// lands: a push is an index, not a search.
    first: u64,
    ring: VecDeque<Vec<Entry>>,
    /// Buckets outside the window (far ahead of the front, or before it), none with the
    /// number of a ring bucket.
    far: BTreeMap<u64, Vec<Entry>>,
    spare: Vec<Vec<Entry>>,
}

/// Buckets in [`Buckets`]' window: the front's whole depth at box3d 200³ (`flow`, about
/// 500 buckets live) and more.
const RING: u64 = 1 << 12;

/// A queue entry's time: stale when it is above its cell's time so rounded.
fn entry_time(t: f64) -> f32 {
    t as f32
}

impl Buckets {
    fn new(width: f64, origin: f64) -> Buckets {
        Buckets {
            width,
            origin,
            first: 0,
            ring: VecDeque::new(),
            far: BTreeMap::new(),
            spare: Vec::new(),
        }
    }

    /// `cell` is below `u32::MAX` (checked by [`solve_metric_until`]).
    fn push(&mut self, cell: usize, time: f64) {
        // Saturating: a time past the last bucket still lands in one, and stays correct.
        let b = ((time - self.origin) / self.width).max(0.0) as u64;
        let entry = (cell as u32, entry_time(time));
        match b.checked_sub(self.first).filter(|&i| i < RING) {
            Some(i) => {
                let i = i as usize;
                if self.ring.len() <= i {
                    self.ring.resize_with(i + 1, Vec::new);
                }
                let slot = &mut self.ring[i];
                if slot.capacity() == 0
                    && let Some(spare) = self.spare.pop()
                {
                    *slot = spare;
                }
                slot.push(entry);
            }
            None => {
                let spare = &mut self.spare;
                self.far
                    .entry(b)
                    .or_insert_with(|| spare.pop().unwrap_or_default())
                    .push(entry);
            }
        }
    }

    /// The earliest bucket's lower edge (a time) and entries, sorted by cell.
    fn pop(&mut self) -> Option<(f64, Vec<Entry>)> {
        while self.ring.front().is_some_and(Vec::is_empty) {
            if let Some(empty) = self.ring.pop_front().filter(|v| v.capacity() > 0) {
                self.spare.push(empty);
            }
            self.first += 1;
            self.take_in();
        }
        let far = self.far.keys().next().copied();
        let (b, mut cells) = match far {
            // The ring's first bucket is not empty and is the earliest.
            Some(f) if f < self.first || self.ring.is_empty() => {
                let cells = self.far.remove(&f)?;
                if self.ring.is_empty() {
                    // The window moves on to the bucket after this one.
                    self.first = f + 1;
                    self.take_in();
                }
                (f, cells)
            }
            _ => {
                let cells = self.ring.pop_front()?;
                self.first += 1;
                self.take_in();
                (self.first - 1, cells)
            }
        };
        // Entries of one cell are adjacent either way and all but its last are stale (a
        // cell's time only falls), so the pool's sort gives the same visits.
        if cells.len() >= PARALLEL_SORT {
            cells.par_sort_unstable_by_key(|e| e.0);
        } else {
            cells.sort_unstable_by_key(|e| e.0);
        }
        Some((self.origin + b as f64 * self.width, cells))
    }

    /// Moves the far buckets the window now covers into the ring.
    fn take_in(&mut self) {
        if self.far.is_empty() {
            return;
        }
        let inside: Vec<u64> = self
            .far
            .range(self.first..self.first.saturating_add(RING))
            .map(|(&b, _)| b)
            .collect();
        for b in inside {
            let Some(cells) = self.far.remove(&b) else {
                continue;
            };
            let i = (b - self.first) as usize;
            if self.ring.len() <= i {
                self.ring.resize_with(i + 1, Vec::new);
            }
            // The ring's bucket is new (so empty): swapped in, not copied.
            let slot = &mut self.ring[i];
            if slot.is_empty() {
                let old = std::mem::replace(slot, cells);
                self.spare.push(old);
            } else {
                slot.extend(cells);
            }
        }
    }

    /// Keeps a popped bucket's vector for a later bucket, cut to [`SPARE_ENTRIES`]: the
    /// buckets popped are the front's largest (every entry pushed into them, stale ones
    /// too), the buckets they would be reused for ahead of the front hold few so far.
    fn recycle(&mut self, mut cells: Vec<Entry>) {
        cells.clear();
        cells.shrink_to(SPARE_ENTRIES);
        self.spare.push(cells);
    }
}

/// Entries from which a bucket is sorted on rayon's pool.
const PARALLEL_SORT: usize = if cfg!(test) { 16 } else { 1 << 14 };

/// Capacity a recycled bucket keeps. Kept whole, the recycled vectors held 20 times the
/// queue's live entries (box3d at 200³, `flow`: 9.0 M entries of capacity, 72 MB, for
/// 0.45 M live).
const SPARE_ENTRIES: usize = 512;

// Flags of [`solve_metric`]'s state byte, one per cell.
/// A source: its time is given and never updated.
const FIXED: u8 = 1;
/// The cell is blocked.
const IMPASSABLE: u8 = 2;
/// A blocked cell lies within the stencil's reach: the offsets' boxes must be checked.
const NEAR_BLOCKED: u8 = 4;
/// Every cell within the stencil's reach lies inside the grid: neighbours by flat offsets.
const INTERIOR: u8 = 8;

/// A grid of fewer cells than this runs the metric wave as one slab, in memory order (see
/// [`wave`]): its batches are too small for the pool, and on 2-D grids the slabs' order
/// costs a one-thread run more (fig10 at 500², `flow`: 122 against 93 ms) than two threads
/// give back. In the tests, every grid has slabs.
const SLABS_FROM: usize = if cfg!(test) { 1 } else { 1 << 19 };

/// A batch of at least this many entries has its slabs shared out over rayon's pool (see
/// [`wave`]); a smaller one is not worth the threads' wake-up. Which batches go to the pool
/// does not change the times; the tests send nearly all, so that their small grids run the
/// pool's path.
const PARALLEL_BATCH: usize = if cfg!(test) { 4 } else { 256 };

/// Entries of the packed upper triangle for [`MAX_DIM`] axes: the length of
/// [`Metric::tensor`]'s array.
pub const MAX_PACKED: usize = MAX_DIM * (MAX_DIM + 1) / 2;

/// Coefficients `q` with `uᵀ M v = Σ q_p m_p` over the packed entries `m_p` of a symmetric
/// `M`: the stencil's vectors are fixed, so each quadratic form of an update is one dot
/// product with the cell's packed tensor.
fn bilinear(n: usize, u: &[f64], v: &[f64]) -> [f64; MAX_PACKED] {
    let mut q = [0.0; MAX_PACKED];
    for i in 0..n {
        for j in i..n {
            q[packed(n, i, j)] = if i == j {
                u[i] * v[i]
            } else {
                u[i] * v[j] + u[j] * v[i]
            };
        }
    }
    q
}

/// `Σ q_p m_p`.
fn dot(q: &[f64; MAX_PACKED], m: &[f64]) -> f64 {
    q.iter().zip(m).map(|(a, b)| a * b).sum()
}

/// An update triangle's far side from offset `a` to offset `b`: `r = e_b - e_a` and the
/// coefficients of `rᵀMr` and `e_aᵀMr`.
struct Side {
    b: usize,
    rr: [f64; MAX_PACKED],
    pr: [f64; MAX_PACKED],
    /// `rᵀr` and `e_aᵀr`: the forms of `M = I`.
    rr_iso: f64,
    pr_iso: f64,
}

/// An offset as [`solve_metric`] uses it: flat steps and the coefficients of its forms.
struct Prepared {
    /// Flat index step of the offset (on the unpadded grid).
    delta: isize,
    /// Flat index steps of the cells of its box.
    box_deltas: Vec<isize>,
    /// Coefficients of `e_aᵀ M e_a`.
    aa: [f64; MAX_PACKED],
    /// `e_aᵀ e_a`.
    aa_iso: f64,
    sides: Vec<Side>,
}

fn prepare(n: usize, strides: &[usize], offs: &[Offset]) -> Vec<Prepared> {
    let flat = |s: &[i8; MAX_DIM]| -> isize {
        (0..n)
            .map(|a| isize::from(s[a]) * strides[a] as isize)
            .sum()
    };
    offs.iter()
        .map(|oa| {
            let pa = &oa.vec[..n];
            let sides = oa
                .adjacent
                .iter()
                .map(|&b| {
                    let mut r = [0.0; MAX_DIM];
                    for (k, rk) in r.iter_mut().enumerate().take(n) {
                        *rk = offs[b].vec[k] - pa[k];
                    }
                    Side {
                        b,
                        rr: bilinear(n, &r[..n], &r[..n]),
                        pr: bilinear(n, pa, &r[..n]),
                        rr_iso: (0..n).map(|k| r[k] * r[k]).sum(),
                        pr_iso: (0..n).map(|k| pa[k] * r[k]).sum(),
                    }
                })
                .collect();
            Prepared {
                delta: flat(&oa.steps),
                box_deltas: oa.box_steps.iter().map(flat).collect(),
                aa: bilinear(n, pa, pa),
                aa_iso: pa.iter().map(|v| v * v).sum(),
                sides,
            }
        })
        .collect()
}

/// Each cell's state byte before the wave: [`IMPASSABLE`], [`INTERIOR`] (every cell within
/// the stencil's `reach` lies inside the grid) and [`NEAR_BLOCKED`] (a blocked cell lies
/// within that reach: only there can an offset's box hold one, so only there are the boxes
/// checked), the blocked cells dilated by the reach's box one axis at a time. Runs of cells
/// on rayon's pool, each run one thread's: the same bytes on any pool.
fn cell_states(metric: &Metric, reach: usize) -> Vec<u8> {
    let layout = &metric.layout;
    let (shape, strides) = (layout.shape(), layout.strides());
    let mut state: Vec<u8> = metric
        .cells
        .par_iter()
        .map(|c| {
            if c.dir == BLOCKED {
                IMPASSABLE | INTERIOR
            } else {
                INTERIOR
            }
        })
        .collect();
    let mut near: Vec<bool> = metric.cells.par_iter().map(|c| c.dir == BLOCKED).collect();
    let mut spread = vec![false; near.len()];
    for a in 0..layout.ndim() {
        // Run `q` is the `stride` cells from `q * stride` on: index `q % shape[a]` along
        // the axis, its neighbours along it a stride away.
        let stride = strides[a];
        let from = &near;
        state
            .par_chunks_mut(stride)
            .zip(spread.par_chunks_mut(stride))
            .enumerate()
            .with_min_len((1 << 12) / stride.max(1) + 1)
            .for_each(|(q, (state, spread))| {
                let i = q % shape[a];
                let (lo, hi) = (i.min(reach), (shape[a] - 1 - i).min(reach));
                let edge = i < reach || i + reach >= shape[a];
                for (j, (s, out)) in state.iter_mut().zip(spread).enumerate() {
                    if edge {
                        *s &= !INTERIOR;
                    }
                    let f = q * stride + j;
                    *out = (f - lo * stride..=f + hi * stride)
                        .step_by(stride)
                        .any(|g| from[g]);
                }
            });
        std::mem::swap(&mut near, &mut spread);
    }
    state.par_iter_mut().zip(&near).for_each(|(s, &b)| {
        if b {
            *s |= NEAR_BLOCKED;
        }
    });
    state
}

/// Width of a queue bucket: half the cheapest axis step without drift over the passable
/// cells (`min h_a sqrt(m_aa)`). Any width gives the same fixed point (label correction
/// re-enters every cell that improves); a wider one visits more cells in memory order, a
/// narrower one visits fewer before their final time.
fn bucket_width(metric: &Metric) -> f64 {
    let n = metric.ndim();
    let cell = metric.cell();
    let h_min = cell.iter().take(n).fold(f64::INFINITY, |m, &h| m.min(h));
    // A minimum: the same in any order, on any pool.
    let least = (0..metric.len())
        .into_par_iter()
        .with_min_len(1 << 12)
        .map(|f| {
            let c = metric.cells[f];
            if c.dir == BLOCKED {
                return f64::INFINITY;
            }
            if c.dir == NO_DIR || c.beta == 0.0 {
                // M = α I: no tensor to build.
                return f64::from(c.alpha) * h_min * h_min;
            }
            let m = metric.tensor(f);
            (0..n).fold(f64::INFINITY, |least, a| {
                least.min(m[packed(n, a, a)] * cell[a] * cell[a])
            })
        })
        .reduce(|| f64::INFINITY, f64::min);
    let w = 0.5 * least.sqrt();
    if w.is_finite() && w > 0.0 { w } else { 1.0 }
}

/// Arrival times under `metric` from `sources` (each keeps its time exactly). Unreachable
/// and impassable cells get `f64::INFINITY`. Errors as [`crate::solve`] for the sources.
pub fn solve_metric(metric: &Metric, sources: &[Source]) -> Result<Grid<f64>, SolveError> {
    solve_metric_until(metric, sources, &[])
}

/// Relative margin above the targets' largest time past which [`solve_metric_until`]
/// stops, on top of [`UNTIL_STEPS`] stencil steps.
pub const UNTIL_RELATIVE: f64 = 2.0 * RELATIVE_TOL;
/// Stencil steps (the dearest step of a target cell, drift included) past the targets'
/// largest time after which [`solve_metric_until`] stops.
pub const UNTIL_STEPS: f64 = 4.0;

/// [`solve_metric`] that stops early once the cells `targets` (flat indices; the starts a
/// caller will descend from) are settled: when every queued time exceeds the targets'
/// largest time `T` by [`UNTIL_RELATIVE`] `T` plus [`UNTIL_STEPS`] of the targets' dearest
/// stencil step. An update that lowers a cell from a neighbour later in time is bounded by
/// that neighbour's step, so the cells at or below `T` (every cell a descent from a target
/// visits) and their stencil neighbours have their fixed-point times; cells above are
/// upper bounds or `f64::INFINITY`. This is a margin measured to hold (test
/// `stopping_early_keeps_the_times_below_the_targets`), not a proof: the label correction
/// is not causal. With no targets, or any target blocked, unreachable or outside the grid,
/// it is [`solve_metric`] (the whole grid).
pub fn solve_metric_until(
    metric: &Metric,
    sources: &[Source],
    targets: &[usize],
) -> Result<Grid<f64>, SolveError> {
    let layout = &metric.layout;
    if u32::try_from(layout.len()).is_err() {
        return Err(SolveError::TooManyCells {
            shape: layout.shape().to_vec(),
            limit: u32::MAX as usize,
        });
    }
    let starts = check_sources(layout, sources, |i| metric.is_blocked(i))?;
    let targets = if targets.iter().all(|&f| !metric.is_blocked(f)) {
        targets
    } else {
        &[]
    };
    // The dearest single step of any target cell.
    let dearest = targets
        .iter()
        .map(|&f| {
            let m = metric.tensor(f);
            let omega = metric.drift(f).unwrap_or([0.0; MAX_DIM]);
            offsets(layout.ndim(), layout.cell())
                .iter()
                .map(|o| {
                    let e = &o.vec[..layout.ndim()];
                    let lean: f64 = e.iter().zip(&omega).map(|(a, b)| a * b).sum();
                    quad(layout.ndim(), &m, e, e).sqrt() + lean.abs()
                })
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    // The planner's spaces (2-D, 3-D) with their axes' loops unrolled; any other number
    // of axes through the one instance that reads it at run time.
    let t = match layout.ndim() {
        2 => wave::<2>(metric, &starts, targets, dearest),
        3 => wave::<3>(metric, &starts, targets, dearest),
        _ => wave::<0>(metric, &starts, targets, dearest),
    };
    Ok(Grid::from_vec(layout.shape(), layout.cell(), t)?)
}

/// The label correction of [`solve_metric_until`] on a grid of `D` axes (a constant, so
/// that the loops over the axes and the packed tensor unroll; `0`: the grid's own number,
/// read at run time), from checked `starts`.
fn wave<const D: usize>(
    metric: &Metric,
    starts: &[(Vec<usize>, usize, f64)],
    targets: &[usize],
    dearest: f64,
) -> Vec<f64> {
    let layout = &metric.layout;
    let n = if D == 0 { layout.ndim() } else { D };
    let shape = layout.shape();
    let strides = layout.strides();
    let offs = offsets(n, layout.cell());
    let pre = prepare(n, strides, &offs);
    let reach = metric.reach();
    let mut t = vec![f64::INFINITY; layout.len()];
    let mut state = cell_states(metric, reach);
    // Flat index of `cell + sign * steps`, if inside the grid.
    let shift = |idx: &[usize; MAX_DIM], steps: &[i8; MAX_DIM], sign: i64| -> Option<usize> {
        let mut f = 0usize;
        for a in 0..n {
            let c = idx[a] as i64 + sign * i64::from(steps[a]);
            if c < 0 || c >= shape[a] as i64 {
                return None;
            }
            f += c as usize * strides[a];
        }
        Some(f)
    };
    let origin = starts
        .iter()
        .map(|(_, _, time)| *time)
        .fold(f64::INFINITY, f64::min);
    let mut queue = Buckets::new(bucket_width(metric), origin);
    for (_, i, time) in starts {
        if *time < t[*i] {
            t[*i] = *time;
        }
        state[*i] |= FIXED;
    }
    for (_, i, _) in starts {
        queue.push(*i, t[*i]);
    }
    let cells = &metric.cells;
    let dirs = &metric.dirs;
    // Entries of a batch, in order: each cell's updates of its neighbours, each lowered time
    // stored and handed to `push`. `times` holds the times of the cells from flat index
    // `base` on (a slab's share of them, below), which holds every cell the entries'
    // updates read.
    let relax =
        |entries: &[(u32, f32)], times: &mut [f64], base: usize, push: &mut Vec<(usize, f64)>| {
            // Not captured: as constants the axes' loops unroll.
            let n = if D == 0 { layout.ndim() } else { D };
            let k = packed_len(n);
            let entry = k + n;
            let mut cidx = [0usize; MAX_DIM];
            let mut xidx = [0usize; MAX_DIM];
            for &(c, tc) in entries {
                let c = c as usize;
                let tc_now = times[c - base];
                if tc > entry_time(tc_now) {
                    continue; // stale
                }
                let tc = tc_now;
                let c_interior = state[c] & INTERIOR != 0;
                if !c_interior {
                    layout.unravel(c, &mut cidx[..n]);
                }
                // Every cell x that sees c as its neighbour `a` (x = c - e_a).
                for (a, (oa, pa)) in offs.iter().zip(&pre).enumerate() {
                    let x = if c_interior {
                        c.wrapping_sub(pa.delta as usize)
                    } else {
                        match shift(&cidx, &oa.steps, -1) {
                            Some(x) => x,
                            None => continue,
                        }
                    };
                    let sx = state[x];
                    if sx & (FIXED | IMPASSABLE) != 0 {
                        continue;
                    }
                    // Every update is above the lower of its two end times (each step costs
                    // `|v|_M - <ω, v> > 0`), so c alone, or c with a neighbour b, can lower x only
                    // when that end time is below x's: behind the front, most are skipped without
                    // reading x's tensor.
                    let tx = times[x - base];
                    let x_interior = sx & INTERIOR != 0;
                    if !x_interior {
                        layout.unravel(x, &mut xidx[..n]);
                    }
                    // The cell `x + e_o`, if inside the grid.
                    let at = |o: usize| -> Option<usize> {
                        if x_interior {
                            Some(x.wrapping_add(pre[o].delta as usize))
                        } else {
                            shift(&xidx, &offs[o].steps, 1)
                        }
                    };
                    let check = sx & NEAR_BLOCKED != 0;
                    let usable = |o: usize| -> bool {
                        !check
                            || if x_interior {
                                pre[o]
                                    .box_deltas
                                    .iter()
                                    .all(|&d| state[x.wrapping_add(d as usize)] & IMPASSABLE == 0)
                            } else {
                                offs[o].box_steps.iter().all(|b| {
                                    shift(&xidx, b, 1).is_some_and(|f| state[f] & IMPASSABLE == 0)
                                })
                            }
                    };
                    if !usable(a) {
                        continue;
                    }
                    let behind = tc >= tx;
                    // The sides with a usable far end, as bits (a side's end is found again
                    // below: cheaper than filling an array of them for every update).
                    let mut ends = 0u32;
                    for (si, side) in pa.sides.iter().enumerate() {
                        let Some(b) = at(side.b) else {
                            continue;
                        };
                        let tb = times[b - base];
                        if !tb.is_finite() || (behind && tb >= tx) || !usable(side.b) {
                            continue;
                        }
                        ends |= 1 << si;
                    }
                    if behind && ends == 0 {
                        continue;
                    }
                    // M = α I + β T, ω = γ u: where β = 0 (isotropic, away from the
                    // demonstrations) the forms are α times the stencil's own, no tensor read.
                    let cx = cells[x];
                    let (alpha, beta, gamma) =
                        (f64::from(cx.alpha), f64::from(cx.beta), f64::from(cx.gamma));
                    let dir = if cx.dir < BLOCKED {
                        &dirs[cx.dir as usize * entry..(cx.dir as usize + 1) * entry]
                    } else {
                        &[][..]
                    };
                    let form = |iso: f64, q: &[f64; MAX_PACKED]| -> f64 {
                        if beta == 0.0 {
                            alpha * iso
                        } else {
                            alpha * iso + beta * dot(q, &dir[..k])
                        }
                    };
                    let caa = form(pa.aa_iso, &pa.aa);
                    // The wave steps from `x + e` to `x`, so `-e`: the drift's share `-<ω, e>` of the
                    // step is linear in λ and moves into the end times.
                    let lean = |e: &[f64]| {
                        if gamma == 0.0 {
                            0.0
                        } else {
                            -gamma * (0..n).map(|i| dir[k + i] * e[i]).sum::<f64>()
                        }
                    };
                    let ta = tc + lean(&oa.vec[..n]);
                    let mut best = if behind {
                        f64::INFINITY
                    } else {
                        ta + caa.sqrt()
                    };
                    while ends != 0 {
                        let si = ends.trailing_zeros() as usize;
                        ends &= ends - 1;
                        let side = &pa.sides[si];
                        let Some(b) = at(side.b) else {
                            continue;
                        };
                        let tb = times[b - base] + lean(&offs[side.b].vec[..n]);
                        let v = segment_min_past_a(
                            ta,
                            tb,
                            form(side.rr_iso, &side.rr),
                            form(side.pr_iso, &side.pr),
                            caa,
                        );
                        best = best.min(v);
                    }
                    if best < times[x - base] - RELATIVE_TOL * best.abs() {
                        times[x - base] = best;
                        push.push((x, best));
                    }
                }
            }
        };
    // A batch's cells in slabs of `slab` rows along axis 0, the even slabs first, then the
    // odd ones; within a slab, in memory order. A cell's updates write cells within the
    // stencil's reach `r` of it and read cells within `2 r`: with `slab = 4 r` rows, the
    // rows a slab's cells touch, `2 r` either side of it, are apart from those of any other
    // slab of its phase. So each slab of a phase gets its own share of the times (the
    // slabs' shares are disjoint), their order does not matter, and they run on rayon's
    // pool with the same result as on one thread, bit for bit. A grid of fewer than
    // [`SLABS_FROM`] cells is one slab: memory order.
    let r = reach.max(1);
    let rows = shape[0];
    let slab = if layout.len() < SLABS_FROM {
        rows
    } else {
        4 * r
    };
    let row = strides[0];
    let slab_of = |e: &(u32, f32)| e.0 as usize / (slab * row);
    let mut lowered: Vec<(usize, f64)> = Vec::new();
    let mut cuts: Vec<(usize, usize)> = Vec::new();
    while let Some((floor, batch)) = queue.pop() {
        if !targets.is_empty() {
            let level = targets.iter().map(|&f| t[f]).fold(0.0, f64::max);
            if floor > level * (1.0 + UNTIL_RELATIVE) + UNTIL_STEPS * dearest {
                break;
            }
        }
        // The batch (sorted by cell) cut where the slab changes: each slab's entries,
        // `batch[a..b]` (kept from batch to batch, as `lowered` is: most batches are small).
        cuts.clear();
        for (i, e) in batch.iter().enumerate() {
            if cuts
                .last()
                .is_none_or(|&(a, _)| slab_of(&batch[a]) != slab_of(e))
            {
                cuts.push((i, i));
            }
            if let Some(last) = cuts.last_mut() {
                last.1 = i + 1;
            }
        }
        for parity in [0, 1] {
            let in_phase = |&&(a, _): &&(usize, usize)| slab_of(&batch[a]) % 2 == parity;
            if batch.len() < PARALLEL_BATCH || cuts.iter().filter(in_phase).nth(1).is_none() {
                for &(a, b) in cuts.iter().filter(in_phase) {
                    relax(&batch[a..b], &mut t, 0, &mut lowered);
                }
                for &(x, best) in &lowered {
                    queue.push(x, best);
                }
                lowered.clear();
            } else {
                // Each slab's share: its rows and `2 r` more either side, within the grid.
                let mut shares = Vec::new();
                let mut rest: &mut [f64] = &mut t;
                let mut at = 0;
                for &(a, b) in cuts.iter().filter(in_phase) {
                    let cells = &batch[a..b];
                    let first = slab_of(&cells[0]) * slab;
                    let lo = first.saturating_sub(2 * r) * row;
                    let hi = (first + slab + 2 * r).min(rows) * row;
                    let (_, tail) = std::mem::take(&mut rest).split_at_mut(lo - at);
                    let (share, tail) = tail.split_at_mut(hi - lo);
                    rest = tail;
                    at = hi;
                    shares.push((cells, share, lo));
                }
                let pushed: Vec<Vec<(usize, f64)>> = shares
                    .into_par_iter()
                    .map(|(cells, share, base)| {
                        let mut out = Vec::new();
                        relax(cells, share, base, &mut out);
                        out
                    })
                    .collect();
                for &(x, best) in pushed.iter().flatten() {
                    queue.push(x, best);
                }
            }
        }
        queue.recycle(batch);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest::proptest! {
        /// The ring of buckets pops what one ordered map of buckets pops: the same buckets
        /// in the same order with the same entries, for pushes near the front, far ahead
        /// of it (past the ring's window) and behind it, between pops.
        #[test]
        fn the_ring_pops_what_an_ordered_map_pops(
            ops in proptest::collection::vec((0u32..50, 0.0..1.0f64, 0u8..10), 1..400),
        ) {
            let mut q = Buckets::new(0.5, 0.0);
            let mut model: BTreeMap<u64, Vec<Entry>> = BTreeMap::new();
            let mut floor = 0.0f64;
            let sorted = |mut v: Vec<Entry>| {
                v.sort_by_key(|e| (e.0, e.1.to_bits()));
                v
            };
            for (cell, r, kind) in ops {
                if kind < 3 {
                    let got = q.pop().map(|(f, v)| (f, sorted(v)));
                    let want = model.pop_first().map(|(b, v)| (b as f64 * 0.5, sorted(v)));
                    proptest::prop_assert_eq!(&got, &want);
                    if let Some((f, _)) = got {
                        floor = f;
                    }
                    continue;
                }
                // Near the front, far past the window, or behind the front.
                let time = match kind {
                    3..=7 => floor + 40.0 * r,
                    8 => floor + 0.5 * RING as f64 * (1.0 + 3.0 * r),
                    _ => (floor - 30.0 * r).max(0.0),
                };
                q.push(cell as usize, time);
                let b = (time / 0.5).max(0.0) as u64;
                model.entry(b).or_default().push((cell, entry_time(time)));
            }
            while let Some((b, v)) = model.pop_first() {
                let got = q.pop().map(|(f, v)| (f, sorted(v)));
                proptest::prop_assert_eq!(got, Some((b as f64 * 0.5, sorted(v))));
            }
            proptest::prop_assert_eq!(q.pop(), None);
        }

        /// A queue entry's `f32` time tells a stale entry from its cell's last one exactly as
        /// the `f64` time would: a cell's time is only ever lowered by more than
        /// `RELATIVE_TOL` of the new time, and the rounded times keep that order (any
        /// magnitude a wave can reach, either sign, from a millionth of a unit up).
        #[test]
        fn an_entrys_rounded_time_still_tells_a_stale_entry(
            new in -1e30..1e30f64,
            above in 0.0..10.0f64,
        ) {
            proptest::prop_assume!(new.abs() > 1e-6);
            let gap = RELATIVE_TOL * new.abs();
            // Lowered just past the solver's threshold, and by more.
            for old in [new + gap * (1.0 + 1e-9), new + gap * (1.0 + above)] {
                proptest::prop_assert!(entry_time(old) > entry_time(new), "{old} {new}");
            }
            proptest::prop_assert_eq!(entry_time(new), entry_time(new));
        }

        /// The solver's one-root triangle minimum with the end at `a` added back is the
        /// closed form `segment_min`, and no value is below a dense scan of the segment.
        #[test]
        fn the_one_root_triangle_minimum_is_the_segments(
            ta in 0.0..2.0f64,
            tb in 0.0..2.0f64,
            p in proptest::array::uniform3(-1.0..1.0f64),
            q in proptest::array::uniform3(-1.0..1.0f64),
            l in proptest::array::uniform6(-1.0..1.0f64),
        ) {
            // M = L Lᵀ + 0.05 I, positive definite.
            let lower = [[l[0], 0.0, 0.0], [l[1], l[2], 0.0], [l[3], l[4], l[5]]];
            let mut m = [0.0; MAX_PACKED];
            for i in 0..3 {
                for j in i..3 {
                    let v: f64 = (0..3).map(|k| lower[i][k] * lower[j][k]).sum();
                    m[packed(3, i, j)] = v + if i == j { 0.05 } else { 0.0 };
                }
            }
            let r: Vec<f64> = (0..3).map(|k| q[k] - p[k]).collect();
            let (a, bb, c) = (quad(3, &m, &r, &r), quad(3, &m, &p, &r), quad(3, &m, &p, &p));
            let fast = segment_min_past_a(ta, tb, a, bb, c).min(ta + c.sqrt());
            let exact = segment_min(ta, tb, a, bb, c);
            proptest::prop_assert!((fast - exact).abs() <= 1e-12 * exact.abs().max(1.0), "{fast} {exact}");
            let scan = (0..=2000)
                .map(|i| {
                    let x = f64::from(i) / 2000.0;
                    (1.0 - x) * ta + x * tb + (a * x * x + 2.0 * bb * x + c).max(0.0).sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            proptest::prop_assert!(fast <= scan + 1e-12 && fast >= scan - 1e-3, "{fast} {scan}");
        }
    }

    /// `M = along⁻² uuᵀ + across⁻² (I - uuᵀ)` in 2-D for the unit direction at `angle`.
    fn directed(angle: f64, along: f64, across: f64) -> [f64; 3] {
        let (s, c) = angle.sin_cos();
        let (ia, ic) = (1.0 / (along * along), 1.0 / (across * across));
        [
            ia * c * c + ic * s * s,
            (ia - ic) * c * s,
            ia * s * s + ic * c * c,
        ]
    }

    fn constant(shape: &[usize], cell: f64, upper: &[f64]) -> Metric {
        let mut m = Metric::identity(shape, &[cell]).unwrap();
        for i in 0..m.len() {
            m.set(i, upper).unwrap();
        }
        m
    }

    /// Largest and mean relative error against `sqrt(xᵀMx)` over cells at least `skip`
    /// cells from the source at the grid's centre.
    fn relative_error(m: &Metric, upper: &[f64], skip: f64) -> (f64, f64) {
        let n = m.ndim();
        let centre: Vec<usize> = m.shape().iter().map(|s| s / 2).collect();
        let t = solve_metric(m, &[Source::at(&centre)]).unwrap();
        let h = m.cell()[0];
        let mut idx = vec![0; n];
        let (mut worst, mut sum, mut count) = (0.0f64, 0.0, 0.0);
        for f in 0..m.len() {
            m.layout().unravel(f, &mut idx);
            let v: Vec<f64> = (0..n)
                .map(|a| (idx[a] as f64 - centre[a] as f64) * h)
                .collect();
            let r = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if r < skip * h {
                continue;
            }
            let exact = quad(n, upper, &v, &v).sqrt();
            let e = (t.data()[f] - exact).abs() / exact;
            worst = worst.max(e);
            sum += e;
            count += 1.0;
        }
        (worst, sum / count)
    }

    /// What `rows_set_what_cells_set` sets cell `f` of a metric with two directions to:
    /// blocked, isotropic, directed with a drift given as `γ` or as a strength, or refused
    /// (`bad` cells, `α < 0`).
    fn cell_case(f: usize, bad: &[usize]) -> (u8, f64, f64, f64) {
        let h = (f as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40;
        let along = 0.2 + 0.8 * (h % 97) as f64 / 97.0;
        let (ia, ic) = (1.0 / (along * along), 9.0 / (along * along));
        let alpha = if bad.contains(&f) { -1.0 } else { ic };
        (
            (h % 4) as u8,
            alpha,
            ia - ic,
            0.3 + 0.6 * (h % 7) as f64 / 7.0,
        )
    }

    fn two_directions(shape: &[usize]) -> Metric {
        let n = shape.len();
        let mut m = Metric::identity(shape, &[0.1]).unwrap();
        for j in 0..2 {
            // Unit: `T = u uᵀ` has trace 1, and `uᵀ M⁻¹ u = 1 / (α + β)`.
            let mut u = [0.0; MAX_DIM];
            u[j] = 0.6;
            u[(j + 1) % n] = 0.8;
            let mut t = vec![0.0; packed_len(n)];
            for a in 0..n {
                for b in a..n {
                    t[packed(n, a, b)] = u[a] * u[b];
                }
            }
            m.add_direction(&t, &u[..n]).unwrap();
        }
        m
    }

    #[test]
    fn rows_set_what_cells_set() {
        for shape in [&[7usize, 9][..], &[5, 4, 6]] {
            let mut one = two_directions(shape);
            for f in 0..one.len() {
                let (case, alpha, beta, kappa) = cell_case(f, &[]);
                match case {
                    0 => one.block(f),
                    1 => one.set_directed(f, alpha, 0.0, None, 0.0).unwrap(),
                    2 => one
                        .set_directed(f, alpha, beta, Some(1), 0.5 * kappa * (alpha + beta).sqrt())
                        .unwrap(),
                    _ => one
                        .set_directed_drift(f, alpha, beta, (f % 2) as u32, kappa)
                        .unwrap(),
                }
            }
            assert!(one.drift(0).is_some(), "{shape:?}");
            for threads in [1, 2, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let mut rows = two_directions(shape);
                pool.install(|| {
                    rows.par_rows(|row| {
                        for i in 0..row.len() {
                            let f = row.first() + i;
                            let (case, alpha, beta, kappa) = cell_case(f, &[]);
                            match case {
                                0 => row.block(i),
                                1 => row.set_directed(i, alpha, 0.0, None, 0.0)?,
                                2 => row.set_directed(
                                    i,
                                    alpha,
                                    beta,
                                    Some(1),
                                    0.5 * kappa * (alpha + beta).sqrt(),
                                )?,
                                _ => {
                                    row.set_directed_drift(i, alpha, beta, (f % 2) as u32, kappa)?
                                }
                            }
                        }
                        Ok(())
                    })
                })
                .unwrap();
                assert_eq!(rows, one, "{shape:?} on {threads} threads");
            }
        }
    }

    #[test]
    fn a_refused_cell_in_a_row_is_named_first_in_row_order() {
        let shape = [6, 5, 4];
        let m = two_directions(&shape);
        // Two refused cells, in rows 2 and 4; a thread may reach row 4 first.
        let bad = [2 * 20 + 7, 4 * 20 + 3];
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut rows = m.clone();
            let err = pool
                .install(|| {
                    rows.par_rows(|row| {
                        for i in 0..row.len() {
                            let (_, alpha, beta, kappa) = cell_case(row.first() + i, &bad);
                            row.set_directed_drift(i, alpha, beta, 0, kappa)?;
                        }
                        Ok(())
                    })
                })
                .unwrap_err();
            assert_eq!(
                err,
                SolveError::BadMetric {
                    cell: vec![2, 1, 3]
                },
                "{threads} threads"
            );
            // A direction past the table and a cell past the row are refused too.
            let e = rows.par_rows(|row| row.set_directed(0, 1.0, 0.0, Some(2), 0.0));
            assert_eq!(
                e,
                Err(SolveError::BadMetric {
                    cell: vec![0, 0, 0]
                })
            );
            let e = rows.par_rows(|row| row.set_directed(20, 1.0, 0.0, None, 0.0));
            assert_eq!(
                e,
                Err(SolveError::BadMetric {
                    cell: vec![1, 0, 0]
                })
            );
        }
    }

    #[test]
    fn cell_states_mark_the_edges_and_the_reach_of_blocked_cells() {
        for shape in [&[9usize, 12][..], &[6, 7, 5]] {
            let n = shape.len();
            let mut m = Metric::identity(shape, &[0.1]).unwrap();
            for f in 0..m.len() {
                if (f as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 59 == 0 {
                    m.block(f);
                }
            }
            let reach = m.reach();
            let (mut x, mut y) = (vec![0; n], vec![0; n]);
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let state = pool.install(|| cell_states(&m, reach));
                assert!(
                    state
                        .iter()
                        .any(|s| s & (IMPASSABLE | NEAR_BLOCKED) == NEAR_BLOCKED)
                );
                for (f, &got) in state.iter().enumerate() {
                    m.layout().unravel(f, &mut x);
                    let interior = (0..n).all(|a| x[a] >= reach && x[a] + reach < shape[a]);
                    let near = (0..m.len()).any(|g| {
                        m.layout().unravel(g, &mut y);
                        m.is_blocked(g) && (0..n).all(|a| x[a].abs_diff(y[a]) <= reach)
                    });
                    let flag = |on: bool, bit: u8| if on { bit } else { 0 };
                    let want = flag(m.is_blocked(f), IMPASSABLE)
                        | flag(interior, INTERIOR)
                        | flag(near, NEAR_BLOCKED);
                    assert_eq!(got, want, "{shape:?} cell {x:?}, {threads} threads");
                }
            }
        }
    }

    #[test]
    fn a_recycled_bucket_keeps_little_capacity() {
        let mut q = Buckets::new(1.0, 0.0);
        // One large bucket (the front's), popped and recycled, then a bucket ahead that
        // reuses its vector.
        for c in 0..100 * SPARE_ENTRIES {
            q.push(c, 0.5);
        }
        let (_, big) = q.pop().unwrap();
        assert_eq!(big.len(), 100 * SPARE_ENTRIES);
        q.recycle(big);
        q.push(7, 3.5);
        let held: usize = q.ring.iter().map(Vec::capacity).sum::<usize>()
            + q.far.values().map(Vec::capacity).sum::<usize>()
            + q.spare.iter().map(Vec::capacity).sum::<usize>();
        assert!(held <= SPARE_ENTRIES, "{held}");
        assert_eq!(q.pop(), Some((3.0, vec![(7, 3.5)])));
    }

    #[test]
    fn isotropic_metric_gives_euclidean_distances() {
        let upper = [1.0, 0.0, 1.0];
        let m = constant(&[81, 81], 0.5, &upper);
        let (worst, mean) = relative_error(&m, &upper, 4.0);
        assert!(worst < 0.02 && mean < 0.005, "{worst} {mean}");
        // Speed 2 halves every time.
        let fast = [0.25, 0.0, 0.25];
        let m2 = constant(&[81, 81], 0.5, &fast);
        let (worst2, mean2) = relative_error(&m2, &fast, 4.0);
        assert!((worst2 - worst).abs() < 1e-12 && (mean2 - mean).abs() < 1e-12);
    }

    #[test]
    fn constant_metric_gives_ellipse_distances() {
        // Along 10°, 30°, 45° and 80°, across 4, 5 and 10 times slower than along. The
        // worst cell is in the slow direction near the source, where the stencil's nearest
        // offsets are furthest from the characteristic; over the whole grid the error is a
        // fraction of a percent (measured: worst 0.106 / 0.152 / 0.423 at 10°, mean at most
        // 0.012).
        for angle in [10f64, 30.0, 45.0, 80.0] {
            for (across, bound) in [(0.25, 0.12), (0.2, 0.17), (0.1, 0.45)] {
                let upper = directed(angle.to_radians(), 1.0, across);
                let m = constant(&[81, 81], 1.0, &upper);
                let (worst, mean) = relative_error(&m, &upper, 8.0);
                assert!(
                    worst < bound && mean < 0.015,
                    "angle {angle} across {across}: worst {worst} mean {mean}"
                );
            }
        }
    }

    #[test]
    fn the_error_falls_with_the_cell_size() {
        // The time at one physical point, (10, 4) from the source, on ever finer grids.
        let upper = directed(0.5, 1.0, 0.3);
        let exact = quad(2, &upper, &[10.0, 4.0], &[10.0, 4.0]).sqrt();
        let mut last = f64::INFINITY;
        for k in [1usize, 2, 4, 8] {
            let h = 1.0 / k as f64;
            let size = 24 * k + 1;
            let m = constant(&[size, size], h, &upper);
            let c = size / 2;
            let t = solve_metric(&m, &[Source::at(&[c, c])]).unwrap();
            let got = *t.get(&[c + 10 * k, c + 4 * k]).unwrap();
            let err = (got - exact).abs();
            assert!(err < last, "h {h}: {err} not below {last}");
            last = err;
        }
        assert!(last / exact < 0.01, "{last}");
    }

    #[test]
    fn three_d_constant_metric_within_its_bound() {
        // Isotropic, then fast along (1, 1, 1) / sqrt 3 and 4 times slower across.
        let iso = [1.0, 0.0, 0.0, 1.0, 0.0, 1.0];
        let (worst, mean) = relative_error(&constant(&[25, 25, 25], 1.0, &iso), &iso, 4.0);
        assert!(worst < 0.1 && mean < 0.04, "{worst} {mean}");
        let u = [1.0 / 3f64.sqrt(); 3];
        let (ia, ic) = (1.0, 16.0);
        let mut upper = [0.0; 6];
        for i in 0..3 {
            for j in i..3 {
                let delta = if i == j { 1.0 } else { 0.0 };
                upper[packed(3, i, j)] = ia * u[i] * u[j] + ic * (delta - u[i] * u[j]);
            }
        }
        let (worst, mean) = relative_error(&constant(&[25, 25, 25], 1.0, &upper), &upper, 4.0);
        // Measured: worst 0.29 (slow direction next to the source), mean 0.034.
        assert!(worst < 0.35 && mean < 0.04, "{worst} {mean}");
    }

    #[test]
    fn constant_drift_gives_randers_distances() {
        // A constant Randers metric is a norm: T(x) = |x|_M + <ω, x>, cheap against ω.
        let upper = directed(0.4, 1.0, 0.3);
        // The worst cell is upstream next to the source, where the exact time is smallest
        // (measured: 0.45 at kappa 0.9); the mean is below 1 %.
        for (kappa, bound) in [(0.5, 0.25), (0.9, 0.5)] {
            let mut m = constant(&[81, 81], 1.0, &upper);
            // ω along the fast direction with |ω|_M⁻¹ = kappa (the fast speed is 1).
            let omega = [kappa * 0.4f64.cos(), kappa * 0.4f64.sin()];
            for i in 0..m.len() {
                m.set_drift(i, &omega).unwrap();
            }
            let t = solve_metric(&m, &[Source::at(&[40, 40])]).unwrap();
            let (mut worst, mut sum, mut count) = (0.0f64, 0.0, 0.0);
            for i in 0..81 {
                for j in 0..81 {
                    let v = [i as f64 - 40.0, j as f64 - 40.0];
                    if v[0].hypot(v[1]) < 8.0 {
                        continue;
                    }
                    let exact = quad(2, &upper, &v, &v).sqrt() + omega[0] * v[0] + omega[1] * v[1];
                    let e = (t.get(&[i, j]).unwrap() - exact).abs() / exact;
                    worst = worst.max(e);
                    sum += e;
                    count += 1.0;
                }
            }
            assert!(
                worst < bound && sum / count < 0.02,
                "kappa {kappa}: {worst} {}",
                sum / count
            );
            // Downstream of ω is dear, upstream cheap: the far ends differ by the drift.
            let up = *t.get(&[40 - 30, 40 - 12]).unwrap();
            let down = *t.get(&[40 + 30, 40 + 12]).unwrap();
            assert!(down > up, "{down} {up}");
        }
        // Too strong a drift is refused.
        let mut m = constant(&[3, 3], 1.0, &upper);
        assert_eq!(
            m.set_drift(4, &[0.4f64.cos(), 0.4f64.sin()]),
            Err(SolveError::BadMetric { cell: vec![1, 1] })
        );
        assert!(m.set_drift(4, &[f64::NAN, 0.0]).is_err());
        assert!(m.drift(4).is_none());
    }

    #[test]
    fn walls_block_and_corners_are_not_cut() {
        // A wall across the middle column with a gap at the bottom; two cells touching at a
        // corner in the left half must not be crossed diagonally.
        let (rows, cols) = (20, 21);
        let mut m = Metric::identity(&[rows, cols], &[1.0]).unwrap();
        for r in 0..rows - 1 {
            m.block(r * cols + 10);
        }
        let t = solve_metric(&m, &[Source::at(&[0, 0])]).unwrap();
        // Around the wall: at least down to the gap and back up.
        let across = *t.get(&[0, 12]).unwrap();
        assert!(across > 2.0 * 18.0, "{across}");
        assert!(t.get(&[5, 10]).unwrap().is_infinite());
        // A closed pocket: a cell boxed in by blocked cells on its four faces and four corners.
        let mut m = Metric::identity(&[9, 9], &[1.0]).unwrap();
        for (r, c) in [
            (3, 3),
            (3, 4),
            (3, 5),
            (4, 3),
            (4, 5),
            (5, 3),
            (5, 4),
            (5, 5),
        ] {
            m.block(r * 9 + c);
        }
        let t = solve_metric(&m, &[Source::at(&[0, 0])]).unwrap();
        assert!(t.get(&[4, 4]).unwrap().is_infinite());
        // Two diagonal blocked cells: (2,2)-(3,3) touching at a corner. (2,3) to (3,2)
        // directly would cut it; the time must go around through a free face neighbour.
        let mut m = Metric::identity(&[6, 6], &[1.0]).unwrap();
        m.block(2 * 6 + 2);
        m.block(3 * 6 + 3);
        let t = solve_metric(&m, &[Source::at(&[2, 3])]).unwrap();
        assert!(*t.get(&[3, 2]).unwrap() > 2.0 - 1e-9);
    }

    #[test]
    fn every_reached_cell_has_a_lower_usable_neighbour() {
        // A varying metric (direction turning across the grid, speeds 0.1 to 1) with blocked
        // cells: the property the planner's descent is built on.
        let (rows, cols) = (40, 37);
        let mut m = Metric::identity(&[rows, cols], &[0.05]).unwrap();
        let mut seed = 12345u64;
        let offs = offsets(2, &[0.05, 0.05]);
        for r in 0..rows {
            for c in 0..cols {
                let f = r * cols + c;
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                if (seed >> 33).is_multiple_of(9) && (r, c) != (20, 18) {
                    m.block(f);
                    continue;
                }
                let angle = 0.1 * r as f64 + 0.05 * c as f64;
                let along = 0.1 + 0.9 * ((seed >> 40) % 100) as f64 / 100.0;
                m.set(f, &directed(angle, along, 0.2 * along)).unwrap();
            }
        }
        let t = solve_metric(&m, &[Source::at(&[20, 18])]).unwrap();
        let mut reached = 0;
        for r in 0..rows {
            for c in 0..cols {
                let f = r * cols + c;
                let tf = t.data()[f];
                if !tf.is_finite() || (r, c) == (20, 18) {
                    continue;
                }
                reached += 1;
                let lower = offs.iter().any(|o| {
                    let cell = |s: &[i8; MAX_DIM]| {
                        let (rr, cc) = (r as i64 + i64::from(s[0]), c as i64 + i64::from(s[1]));
                        (rr >= 0 && cc >= 0 && rr < rows as i64 && cc < cols as i64)
                            .then(|| rr as usize * cols + cc as usize)
                    };
                    let free = o
                        .box_steps
                        .iter()
                        .all(|b| cell(b).is_some_and(|g| !m.is_blocked(g)));
                    free && cell(&o.steps).is_some_and(|g| t.data()[g] < tf)
                });
                assert!(lower, "cell ({r}, {c}) at {tf} has no lower free neighbour");
            }
        }
        assert!(reached > 1000, "{reached}");
    }

    /// The scheme's exact fixed point by brute force: every free cell relaxed from all its
    /// stencil triangles, sweep after sweep, until nothing moves. It shares only the stencil
    /// (`offsets`) and the triangle minimum (`segment_min`) with [`solve_metric`], not its
    /// queue, flat-index steps, skips or border handling.
    fn fixed_point(m: &Metric, source: &[usize]) -> Vec<f64> {
        let n = m.ndim();
        let layout = m.layout();
        let offs = offsets(n, m.cell());
        let mut t = vec![f64::INFINITY; m.len()];
        let s = layout.flat_index(source).unwrap();
        t[s] = 0.0;
        let at = |idx: &[usize], steps: &[i8; MAX_DIM]| -> Option<usize> {
            let mut f = 0;
            for a in 0..n {
                let c = idx[a] as i64 + i64::from(steps[a]);
                if c < 0 || c >= m.shape()[a] as i64 {
                    return None;
                }
                f += c as usize * layout.strides()[a];
            }
            Some(f)
        };
        let mut idx = vec![0; n];
        loop {
            let mut moved = false;
            for x in 0..m.len() {
                if x == s || m.is_blocked(x) {
                    continue;
                }
                layout.unravel(x, &mut idx);
                let usable = |o: &Offset| {
                    o.box_steps
                        .iter()
                        .all(|b| at(&idx, b).is_some_and(|f| !m.is_blocked(f)))
                };
                let mt = m.tensor(x);
                let lean = |e: &[f64]| {
                    m.drift(x)
                        .map_or(0.0, |w| -(0..n).map(|i| w[i] * e[i]).sum::<f64>())
                };
                let mut best = t[x];
                for oa in &offs {
                    let Some(a) = at(&idx, &oa.steps) else {
                        continue;
                    };
                    if !t[a].is_finite() || !usable(oa) {
                        continue;
                    }
                    let pa = &oa.vec[..n];
                    let ta = t[a] + lean(pa);
                    let caa = quad(n, &mt, pa, pa);
                    best = best.min(ta + caa.sqrt());
                    for &bi in &oa.adjacent {
                        let ob = &offs[bi];
                        let Some(b) = at(&idx, &ob.steps) else {
                            continue;
                        };
                        if !t[b].is_finite() || !usable(ob) {
                            continue;
                        }
                        let r: Vec<f64> = (0..n).map(|k| ob.vec[k] - pa[k]).collect();
                        let tb = t[b] + lean(&ob.vec[..n]);
                        best = best.min(segment_min(
                            ta,
                            tb,
                            quad(n, &mt, &r, &r),
                            quad(n, &mt, pa, &r),
                            caa,
                        ));
                    }
                }
                if best < t[x] - 1e-14 * best.abs() {
                    t[x] = best;
                    moved = true;
                }
            }
            if !moved {
                return t;
            }
        }
    }

    /// A metric turning across the grid, with speeds 0.1 to 1, 5:1 anisotropy, a drift of
    /// dual norm `kappa` along the fast direction and about one blocked cell in nine.
    fn varied(shape: &[usize], kappa: f64, seed: u64) -> Metric {
        let n = shape.len();
        let mut m = Metric::identity(shape, &[0.05]).unwrap();
        let mut seed = seed;
        let mut idx = vec![0; n];
        for f in 0..m.len() {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            m.layout().unravel(f, &mut idx);
            if (seed >> 33).is_multiple_of(9) && idx.iter().all(|&i| i != 3) {
                m.block(f);
                continue;
            }
            let angle = 0.1 * idx[0] as f64 + 0.05 * idx[1] as f64;
            let tilt = if n >= 3 { 0.08 * idx[2] as f64 } else { 0.0 };
            // Past three axes the direction leans a little into each further one.
            let mut u = [0.05; MAX_DIM];
            u[..3].copy_from_slice(&[
                angle.cos() * tilt.cos(),
                angle.sin() * tilt.cos(),
                tilt.sin(),
            ]);
            let norm = u[..n].iter().map(|v| v * v).sum::<f64>().sqrt();
            u.iter_mut().for_each(|v| *v /= norm);
            let along = 0.1 + 0.9 * ((seed >> 40) % 100) as f64 / 100.0;
            let (ia, ic) = (1.0 / (along * along), 25.0 / (along * along));
            let mut upper = vec![0.0; packed_len(n)];
            for i in 0..n {
                for j in i..n {
                    let delta = if i == j { 1.0 } else { 0.0 };
                    upper[packed(n, i, j)] = ic * delta + (ia - ic) * u[i] * u[j];
                }
            }
            m.set(f, &upper).unwrap();
            // |ω|_M⁻¹ = kappa for ω along u: the fast speed is `along`.
            let omega: Vec<f64> = u[..n].iter().map(|v| kappa * v / along).collect();
            m.set_drift(f, &omega).unwrap();
        }
        m
    }

    #[test]
    fn label_correction_reaches_the_schemes_fixed_point() {
        // 2-D (16 directions) and 3-D (26-ring), with drift and walls, borders included,
        // and 4-D (the 80-ring, the solver's instance with the axes read at run time):
        // never below the exact fixed point (the update is monotone, so no order of
        // updates can undershoot it), and above it by no more than the tolerance allows
        // (measured: worst 1.03e-3 relative in 2-D, 1.04e-3 in 3-D, mean at most 5.6e-5).
        for (shape, kappa) in [
            (vec![37usize, 41], 0.6),
            (vec![14, 15, 13], 0.6),
            (vec![14, 15, 13], 0.0),
            (vec![8, 7, 6, 7], 0.6),
        ] {
            let m = varied(&shape, kappa, 99);
            let t = solve_metric(&m, &[Source::at(&vec![3; shape.len()])]).unwrap();
            let exact = fixed_point(&m, &vec![3; shape.len()]);
            let (mut worst, mut sum, mut reached) = (0.0f64, 0.0, 0usize);
            for (got, want) in t.data().iter().zip(&exact) {
                assert_eq!(got.is_finite(), want.is_finite(), "{shape:?}");
                if !want.is_finite() || *want == 0.0 {
                    continue;
                }
                assert!(*got >= want - 1e-12 * want, "{shape:?}: {got} below {want}");
                let e = (got - want) / want;
                worst = worst.max(e);
                sum += e;
                reached += 1;
            }
            assert!(
                reached > shape.iter().product::<usize>() / 2,
                "{shape:?}: {reached}"
            );
            assert!(
                worst < 3e-3 && sum / (reached as f64) < 2e-4,
                "{shape:?} kappa {kappa}: worst {worst} mean {}",
                sum / reached as f64
            );
        }
    }

    #[test]
    fn the_slabs_on_any_pool_give_one_threads_times() {
        // The batches' slabs of a phase share the times out disjointly, so the wave gives
        // the same times, bit for bit, on 1, 2 and 3 threads; with the starts settled too.
        for (shape, start, kappa) in [
            (vec![90usize, 70], vec![3, 60], 0.6),
            (vec![40, 36, 32], vec![3, 30, 5], 0.6),
            (vec![40, 36, 32], vec![20, 3, 5], 0.0),
        ] {
            let m = varied(&shape, kappa, 7);
            let far: Vec<usize> = shape.iter().map(|&s| s - 4).collect();
            let target = m.layout().flat_index(&far).unwrap();
            let on = |threads: usize, until: &[usize]| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let t = pool
                    .install(|| solve_metric_until(&m, &[Source::at(&start)], until))
                    .unwrap();
                t.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            };
            for until in [&[][..], &[target]] {
                let one = on(1, until);
                assert!(
                    one.iter()
                        .filter(|&&b| f64::from_bits(b).is_finite())
                        .count()
                        > shape.iter().product::<usize>() / 3,
                    "{shape:?}"
                );
                for threads in [2, 3] {
                    assert!(one == on(threads, until), "{shape:?} on {threads} threads");
                }
            }
        }
    }

    /// [`varied`] in the compact form FM Learning's `flow` metric takes: a direction table
    /// (each entry a unit direction's `u uᵀ` and `u`), every cell `α I + β T` with `γ u`, and
    /// one cell in three isotropic (`β = 0`) with or without drift.
    fn varied_directed(shape: &[usize], kappa: f64, seed: u64) -> Metric {
        let n = shape.len();
        let mut m = Metric::identity(shape, &[0.05]).unwrap();
        let mut dirs = Vec::new();
        for j in 0..7 {
            let angle = 0.9 * j as f64;
            let mut u = [angle.cos(), angle.sin(), 0.0];
            if n == 3 {
                u = [angle.cos() * 0.8, angle.sin() * 0.8, 0.6];
            }
            let mut t = vec![0.0; packed_len(n)];
            for a in 0..n {
                for b in a..n {
                    t[packed(n, a, b)] = u[a] * u[b];
                }
            }
            dirs.push((m.add_direction(&t, &u[..n]).unwrap(), u));
        }
        let mut seed = seed;
        let mut idx = vec![0; n];
        for f in 0..m.len() {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            m.layout().unravel(f, &mut idx);
            if (seed >> 33).is_multiple_of(9) && idx.iter().all(|&i| i != 3) {
                m.block(f);
                continue;
            }
            let (d, _) = dirs[(idx[0] / 4 + idx[1] / 5) % dirs.len()];
            let along = 0.1 + 0.9 * ((seed >> 40) % 100) as f64 / 100.0;
            let (ia, ic) = (1.0 / (along * along), 25.0 / (along * along));
            // |ω|_M⁻¹ = kappa along u (unit): the fast speed is `along`; where isotropic,
            // |γ u|² / ic = kappa².
            match (seed >> 50) % 3 {
                0 => m
                    .set_directed(f, ic, 0.0, Some(d), kappa * ic.sqrt())
                    .unwrap(),
                1 => m.set_directed(f, ic, 0.0, None, 0.0).unwrap(),
                _ => m
                    .set_directed(f, ic, ia - ic, Some(d), kappa / along)
                    .unwrap(),
            }
        }
        m
    }

    #[test]
    fn the_compact_form_reaches_the_schemes_fixed_point() {
        // As `label_correction_reaches_the_schemes_fixed_point`, on the compact form: the
        // solver's isotropic shortcut (`β = 0`: no tensor read) against the brute force on
        // the composed tensors.
        for (shape, kappa) in [
            (vec![37usize, 41], 0.6),
            (vec![14, 15, 13], 0.6),
            (vec![14, 15, 13], 0.0),
        ] {
            let m = varied_directed(&shape, kappa, 7);
            assert_eq!(m.directions(), 7);
            let t = solve_metric(&m, &[Source::at(&vec![3; shape.len()])]).unwrap();
            let exact = fixed_point(&m, &vec![3; shape.len()]);
            let (mut worst, mut sum, mut reached) = (0.0f64, 0.0, 0usize);
            for (got, want) in t.data().iter().zip(&exact) {
                assert_eq!(got.is_finite(), want.is_finite(), "{shape:?}");
                if !want.is_finite() || *want == 0.0 {
                    continue;
                }
                assert!(*got >= want - 1e-12 * want, "{shape:?}: {got} below {want}");
                let e = (got - want) / want;
                worst = worst.max(e);
                sum += e;
                reached += 1;
            }
            assert!(reached > shape.iter().product::<usize>() / 2);
            assert!(
                worst < 3e-3 && sum / (reached as f64) < 2e-4,
                "{shape:?} kappa {kappa}: worst {worst} mean {}",
                sum / reached as f64
            );
        }
    }

    #[test]
    fn a_drift_of_given_strength_is_set_against_the_cells_metric() {
        let mut m = Metric::identity(&[4, 4, 4], &[0.1]).unwrap();
        // T = t tᵀ for a unit t, M = 4 I - 3 T: speed 1 along t, 1/2 across.
        let t = [0.6, 0.8, 0.0];
        let mut upper = [0.0; 6];
        for i in 0..3 {
            for j in i..3 {
                upper[packed(3, i, j)] = t[i] * t[j];
            }
        }
        let heading = [0.3, 0.4, 0.0];
        let dir = m.add_direction(&upper, &heading).unwrap();
        m.set_directed_drift(5, 4.0, -3.0, dir, 0.6).unwrap();
        let omega = m.drift(5).unwrap();
        let mut raised = [0.0; 3];
        assert!(m.raise(5, &omega[..3], &mut raised));
        let dual: f64 = (0..3).map(|a| omega[a] * raised[a]).sum::<f64>().sqrt();
        assert!((dual - 0.6).abs() < 1e-6, "{dual}");
        assert!(omega[0] > 0.0 && (omega[1] / omega[0] - 4.0 / 3.0).abs() < 1e-6);
        assert!((m.quadratic(5, &t) - 1.0).abs() < 1e-6);
        // The same, to the bit, as setting the matrix, then the drift found by hand; also
        // where `M = α I` (the direction's tensor unused).
        m.set_directed_drift(9, 2.5, 0.0, dir, 0.7).unwrap();
        let mut by_hand = Metric::identity(&[4, 4, 4], &[0.1]).unwrap();
        let d2 = by_hand.add_direction(&upper, &heading).unwrap();
        for (f, alpha, beta, kappa) in [(5, 4.0, -3.0, 0.6), (9, 2.5, 0.0, 0.7)] {
            by_hand.set_directed(f, alpha, beta, Some(d2), 0.0).unwrap();
            assert!(by_hand.raise(f, &heading, &mut raised));
            let norm: f64 = (0..3).map(|a| heading[a] * raised[a]).sum::<f64>().sqrt();
            by_hand
                .set_directed(f, alpha, beta, Some(d2), kappa / norm)
                .unwrap();
        }
        assert_eq!(m, by_hand);
        // No drift: kappa 0, or a direction without heading.
        let still = m.add_direction(&upper, &[0.0; 3]).unwrap();
        m.set_directed_drift(6, 4.0, -3.0, still, 0.6).unwrap();
        m.set_directed_drift(7, 4.0, -3.0, dir, 0.0).unwrap();
        assert_eq!(m.drift(6).unwrap(), [0.0; MAX_DIM]);
        assert_eq!(m.drift(7).unwrap(), [0.0; MAX_DIM]);
        // Refused, naming the cell, and the cell kept: kappa of 1 or more, not a number, a
        // matrix that is not positive definite (4 I - 5 T), an unknown direction.
        let before = m.clone();
        for (alpha, beta, d, kappa) in [
            (4.0, -3.0, dir, 1.0),
            (4.0, -3.0, dir, f64::NAN),
            (4.0, -5.0, dir, 0.5),
            (4.0, -3.0, 99, 0.5),
            (f64::INFINITY, -3.0, dir, 0.5),
        ] {
            let err = m.set_directed_drift(5, alpha, beta, d, kappa).unwrap_err();
            assert!(
                matches!(err, SolveError::BadMetric { ref cell } if cell == &[0, 1, 1]),
                "{err:?}"
            );
        }
        assert_eq!(m, before);
    }

    #[test]
    fn compact_cells_compose_and_are_checked() {
        let mut m = Metric::identity(&[3, 3], &[1.0]).unwrap();
        let d = m.add_direction(&[1.0, 0.0, 0.0], &[1.0, 0.0]).unwrap();
        m.set_directed(4, 2.0, 3.0, Some(d), 0.5).unwrap();
        assert_eq!(&m.tensor(4)[..3], &[5.0, 0.0, 2.0]);
        assert_eq!(&m.drift(4).unwrap()[..2], &[0.5, 0.0]);
        assert_eq!(&m.drift(0).unwrap()[..2], &[0.0, 0.0]);
        // |ω|_M⁻¹ = 0.5 / sqrt 5 < 1; 3 / sqrt 5 > 1 is refused and leaves the cell as it was.
        assert_eq!(
            m.set_directed(4, 2.0, 3.0, Some(d), 3.0),
            Err(SolveError::BadMetric { cell: vec![1, 1] })
        );
        assert_eq!(&m.tensor(4)[..3], &[5.0, 0.0, 2.0]);
        assert!(m.set_directed(4, -1.0, 0.0, None, 0.0).is_err());
        assert!(m.set_directed(4, 1.0, 0.0, Some(9), 0.0).is_err());
        assert!(m.set_directed(4, f64::NAN, 0.0, None, 0.0).is_err());
        assert!(
            m.add_direction(&[1.0, f64::INFINITY, 0.0], &[0.0, 0.0])
                .is_err()
        );
        // Isotropic with drift: |ω|² / α.
        assert!(m.set_directed(1, 4.0, 0.0, Some(d), 1.9).is_ok());
        assert!(m.set_directed(1, 4.0, 0.0, Some(d), 2.1).is_err());
        // A general tensor keeps the drift set before it.
        m.set_drift(0, &[0.2, 0.1]).unwrap();
        m.set(0, &[2.0, 0.5, 1.0]).unwrap();
        assert_eq!(&m.tensor(0)[..3], &[2.0, 0.5, 1.0]);
        assert_eq!(&m.drift(0).unwrap()[..2], &[0.2, 0.1]);
        m.block(0);
        assert!(m.is_blocked(0) && m.drift(0).is_some_and(|w| w[0] == 0.0));
    }

    #[test]
    fn stopping_early_keeps_the_times_below_the_targets() {
        for (shape, kappa) in [(vec![61usize, 57], 0.6), (vec![24, 23, 22], 0.6)] {
            let n = shape.len();
            let m = varied_directed(&shape, kappa, 11);
            let source = Source::at(&vec![3; n]);
            let full = solve_metric(&m, std::slice::from_ref(&source)).unwrap();
            // A target a third of the way across.
            let mut idx: Vec<usize> = shape.iter().map(|s| s / 3).collect();
            while m.is_blocked(m.layout().flat_index(&idx).unwrap()) {
                idx[0] += 1;
            }
            let target = m.layout().flat_index(&idx).unwrap();
            let early = solve_metric_until(&m, std::slice::from_ref(&source), &[target]).unwrap();
            let level = full.data()[target];
            assert!(level.is_finite());
            let (mut same, mut cut) = (0usize, 0usize);
            for (e, f) in early.data().iter().zip(full.data()) {
                if *f <= level {
                    assert_eq!(e, f, "{shape:?}: below the target's {level}");
                    same += 1;
                } else if e != f {
                    cut += 1;
                }
                assert!(e >= f);
            }
            // It did stop early: many cells past the target are left above their times.
            assert!(
                same > 50 && cut > full.len() / 10,
                "{shape:?}: {same} {cut}"
            );
            // A blocked target: the whole grid.
            let blocked = (0..m.len()).find(|&f| m.is_blocked(f)).unwrap();
            let whole = solve_metric_until(&m, std::slice::from_ref(&source), &[blocked]).unwrap();
            assert_eq!(whole.data(), full.data());
        }
    }

    #[test]
    fn bad_tensors_are_refused_by_cell() {
        let mut m = Metric::identity(&[3, 4], &[1.0]).unwrap();
        for bad in [
            [1.0, 2.0, 1.0],
            [-1.0, 0.0, 1.0],
            [f64::NAN, 0.0, 1.0],
            [1.0, 0.0, 0.0],
        ] {
            assert_eq!(
                m.set(6, &bad),
                Err(SolveError::BadMetric { cell: vec![1, 2] })
            );
        }
        assert!(m.set(6, &[1.0, 0.0]).is_err());
        assert!(m.set(6, &[2.0, 0.5, 1.0]).is_ok());
    }

    #[test]
    fn raise_solves_the_metric() {
        let mut m = Metric::identity(&[2, 2, 2], &[1.0]).unwrap();
        let upper = [4.0, 1.0, 0.5, 3.0, 0.2, 2.0];
        m.set(3, &upper).unwrap();
        let g = [1.0, -2.0, 0.5];
        let mut x = [0.0; 3];
        assert!(m.raise(3, &g, &mut x));
        for i in 0..3 {
            let row: f64 = (0..3).map(|j| upper[packed(3, i, j)] * x[j]).sum();
            assert!((row - g[i]).abs() < 1e-12, "{row} {}", g[i]);
        }
        m.block(3);
        assert!(!m.raise(3, &g, &mut x));
    }

    #[test]
    fn sources_are_checked_and_kept() {
        let mut m = Metric::identity(&[5, 5], &[1.0]).unwrap();
        m.block(0);
        assert!(matches!(
            solve_metric(&m, &[Source::at(&[0, 0])]),
            Err(SolveError::SourceBlocked { .. })
        ));
        assert_eq!(solve_metric(&m, &[]), Err(SolveError::NoSource));
        let t = solve_metric(
            &m,
            &[
                Source {
                    cell: vec![2, 2],
                    time: 3.0,
                },
                Source::at(&[4, 4]),
            ],
        )
        .unwrap();
        assert_eq!(*t.get(&[2, 2]).unwrap(), 3.0);
        assert_eq!(*t.get(&[4, 4]).unwrap(), 0.0);
        assert!(t.get(&[0, 0]).unwrap().is_infinite());
    }
}
