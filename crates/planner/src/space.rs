//! The planning space: its named axes and units, its bounds, and the cell-centred grid laid
//! over them (world coordinates <-> cell indices).
//!
//! Cell `k` on axis `a` covers `[lower[a] + k h[a], lower[a] + (k + 1) h[a])` and its centre
//! is `lower[a] + (k + 1/2) h[a]`. The number of cells is `ceil((upper - lower) / h)` (a
//! relative slack of 1e-9 absorbs decimal rounding, so 0.5 m at 1 mm gives exactly 500 cells);
//! when the span is not a whole number of cells the last cell pokes past `upper`, but points
//! are still only accepted inside `[lower, upper]`.

use std::fmt;

/// Most axes a planning space may have: a 6-joint arm.
pub const MAX_DIM: usize = 6;

/// Most cells a space may have. Learning keeps about six maps of 8 bytes a cell, so this is
/// about 1.6 GB: a 6-joint space fits at 17 cells per axis, a 3-D space at 320.
pub const MAX_CELLS: usize = 1 << 25;

/// A fixed-size multi-index (only the first `ndim` entries are used), so the inner loops of
/// the planner never allocate.
pub(crate) type Idx = [usize; MAX_DIM];
/// A fixed-size point, as [`Idx`].
pub(crate) type Pt = [f64; MAX_DIM];

/// What an axis measures, decided by its column name: `x`, `y`, `z` are Cartesian positions
/// of the end effector in metres, `q1`..`q9` joint angles in radians.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// `x`, `y`, `z`: the tool position in the arm's root frame, m.
    Metre,
    /// `q1`..`q9`: joint angles, rad.
    Radian,
}

impl Unit {
    /// The unit of a demonstration column, `None` for a name the planner does not know.
    pub fn of_column(name: &str) -> Option<Unit> {
        match name.as_bytes() {
            [b'x' | b'y' | b'z'] => Some(Unit::Metre),
            [b'q', b'1'..=b'9'] => Some(Unit::Radian),
            _ => None,
        }
    }

    /// The symbol used in messages.
    pub fn symbol(self) -> &'static str {
        match self {
            Unit::Metre => "m",
            Unit::Radian => "rad",
        }
    }
}

impl fmt::Display for Unit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.symbol())
    }
}

/// One axis of the space: the demonstration column it reads and its unit.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Axis {
    /// The column name (`x`, `q3`, ...), as in the task's `space.columns` and the CSV header.
    pub name: String,
    /// What the column measures, decided by its name.
    pub unit: Unit,
}

/// Why a space cannot be built. `axis` is the index into the task's `space.columns`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpaceError {
    /// No columns, or more than [`MAX_DIM`].
    #[error("a space needs 1 to {max} axes, got {got}")]
    AxisCount {
        /// The number of columns given.
        got: usize,
        /// [`MAX_DIM`].
        max: usize,
    },
    /// A column that is neither `x`, `y`, `z` nor `q1`..`q9`.
    #[error("axis {axis} ({name}): unknown column; expected x, y, z or q1..q9")]
    UnknownColumn {
        /// 0-based index into `space.columns`.
        axis: usize,
        /// The column as written.
        name: String,
    },
    /// A column listed twice.
    #[error("axis {axis} ({name}) appears twice")]
    DuplicateColumn {
        /// 0-based index of the second occurrence.
        axis: usize,
        /// The repeated column.
        name: String,
    },
    /// Cartesian and joint columns in one space.
    #[error(
        "axis {axis} ({name}) is in {unit} but axis 0 is in {first}; a space is either Cartesian (x, y, z) or joint (q1..q9)"
    )]
    MixedUnits {
        /// 0-based index of the first column whose unit differs from axis 0's.
        axis: usize,
        /// That column.
        name: String,
        /// Its unit.
        unit: Unit,
        /// Axis 0's unit.
        first: Unit,
    },
    /// A `lower` or `upper` list with a different number of values than the space has axes.
    #[error("expected {expected} values (one per axis), got {got}")]
    Length {
        /// Which list: `lower` or `upper`.
        what: &'static str,
        /// The number of axes.
        expected: usize,
        /// The list's length.
        got: usize,
    },
    /// A `cell` list with neither one value (for every axis) nor one per axis.
    #[error("expected 1 or {expected} values (one for every axis, or one per axis), got {got}")]
    CellLength {
        /// The number of axes.
        expected: usize,
        /// The list's length.
        got: usize,
    },
    /// `lower >= upper` on an axis.
    #[error(
        "axis {axis}: lower bound {} must be below upper bound {}",
        fileio::Num(*lower),
        fileio::Num(*upper)
    )]
    EmptyBounds {
        /// 0-based axis.
        axis: usize,
        /// Its lower bound, axis unit.
        lower: f64,
        /// Its upper bound, axis unit.
        upper: f64,
    },
    /// A NaN or infinite bound.
    #[error("axis {axis}: {what} bound {} is not finite", fileio::Num(*value))]
    NotFinite {
        /// Which list holds it: `lower` or `upper`.
        what: &'static str,
        /// 0-based axis.
        axis: usize,
        /// The bound.
        value: f64,
    },
    /// A cell size that is zero, negative or not finite.
    #[error("axis {axis}: cell size must be > 0, got {}", fileio::Num(*value))]
    BadCell {
        /// 0-based axis.
        axis: usize,
        /// The cell size, axis unit.
        value: f64,
    },
    /// The grid would exceed [`MAX_CELLS`] (the planner's memory budget).
    #[error(
        "the grid would have {} cells (shape [{}]); at most {max} fit: use larger cells",
        fileio::Count(*cells),
        shape.iter().map(|n| fileio::Count(*n).to_string()).collect::<Vec<_>>().join(", ")
    )]
    TooManyCells {
        /// Total cells (may be infinite for an absurd cell size).
        cells: f64,
        /// Cells per axis, as computed (in exponent form when huge).
        shape: Vec<f64>,
        /// [`MAX_CELLS`].
        max: usize,
    },
}

/// The box the planner works in and its grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Space {
    axes: Vec<Axis>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    cell: Vec<f64>,
    shape: Vec<usize>,
}

impl Space {
    /// Builds the space of `columns` over `[lower, upper]` with cells of `cell` (one value for
    /// every axis, or one per axis).
    pub fn new(
        columns: &[String],
        lower: &[f64],
        upper: &[f64],
        cell: &[f64],
    ) -> Result<Space, SpaceError> {
        let ndim = columns.len();
        if ndim == 0 || ndim > MAX_DIM {
            return Err(SpaceError::AxisCount {
                got: ndim,
                max: MAX_DIM,
            });
        }
        let mut axes: Vec<Axis> = Vec::with_capacity(ndim);
        for (axis, name) in columns.iter().enumerate() {
            let unit = Unit::of_column(name).ok_or_else(|| SpaceError::UnknownColumn {
                axis,
                name: name.clone(),
            })?;
            if axes.iter().any(|a| a.name == *name) {
                return Err(SpaceError::DuplicateColumn {
                    axis,
                    name: name.clone(),
                });
            }
            if let Some(first) = axes.first()
                && first.unit != unit
            {
                return Err(SpaceError::MixedUnits {
                    axis,
                    name: name.clone(),
                    unit,
                    first: first.unit,
                });
            }
            axes.push(Axis {
                name: name.clone(),
                unit,
            });
        }
        for (what, v) in [("lower", lower), ("upper", upper)] {
            if v.len() != ndim {
                return Err(SpaceError::Length {
                    what,
                    expected: ndim,
                    got: v.len(),
                });
            }
            if let Some((axis, &value)) = v.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(SpaceError::NotFinite { what, axis, value });
            }
        }
        let cell: Vec<f64> = match cell.len() {
            1 => vec![cell[0]; ndim],
            n if n == ndim => cell.to_vec(),
            got => {
                return Err(SpaceError::CellLength {
                    expected: ndim,
                    got,
                });
            }
        };
        let mut shape = Vec::with_capacity(ndim);
        for axis in 0..ndim {
            let (lo, hi, h) = (lower[axis], upper[axis], cell[axis]);
            if lo >= hi {
                return Err(SpaceError::EmptyBounds {
                    axis,
                    lower: lo,
                    upper: hi,
                });
            }
            if !(h.is_finite() && h > 0.0) {
                return Err(SpaceError::BadCell { axis, value: h });
            }
            let n = ((hi - lo) / h * (1.0 - 1e-9)).ceil().max(1.0);
            shape.push(n);
        }
        let wide: Vec<u128> = shape.iter().map(|&n| n.min(1e30) as u128).collect();
        let cells = wide
            .iter()
            .try_fold(1u128, |acc, &n| acc.checked_mul(n))
            .unwrap_or(u128::MAX);
        if cells > MAX_CELLS as u128 {
            return Err(SpaceError::TooManyCells {
                cells: shape.iter().product(),
                shape,
                max: MAX_CELLS,
            });
        }
        Ok(Space {
            axes,
            lower: lower.to_vec(),
            upper: upper.to_vec(),
            cell,
            shape: wide.iter().map(|&n| n as usize).collect(),
        })
    }

    /// The number of axes, 1 to [`MAX_DIM`].
    pub fn ndim(&self) -> usize {
        self.axes.len()
    }
    /// The axes, in `space.columns` order (the order of a point's coordinates).
    pub fn axes(&self) -> &[Axis] {
        &self.axes
    }
    /// The axes' names in order, as the task's `space.columns` gave them: the coordinates the
    /// arm's task-space mapping takes.
    pub fn columns(&self) -> Vec<String> {
        self.axes.iter().map(|a| a.name.clone()).collect()
    }
    /// Lower bound per axis, in the axes' unit.
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }
    /// Upper bound per axis, in the axes' unit; the last cell may extend past it (see the
    /// module documentation).
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }
    /// Cell size per axis, in the axes' unit.
    pub fn cell(&self) -> &[f64] {
        &self.cell
    }
    /// Cells per axis.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
    /// Total number of cells.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    /// Always false (every axis has a cell); here for the `len` convention.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The unit shared by every axis.
    pub fn unit(&self) -> Unit {
        self.axes[0].unit
    }
    /// The smallest cell size: the natural default step of a path.
    pub fn min_cell(&self) -> f64 {
        self.cell.iter().copied().fold(f64::INFINITY, f64::min)
    }
    /// The largest cell size: the natural default goal tolerance.
    pub fn max_cell(&self) -> f64 {
        self.cell.iter().copied().fold(0.0, f64::max)
    }

    /// The largest `upper - lower` of any axis: what a length parameter (a smoothing sigma)
    /// can sensibly reach.
    pub fn max_extent(&self) -> f64 {
        self.lower
            .iter()
            .zip(&self.upper)
            .map(|(lo, hi)| hi - lo)
            .fold(0.0, f64::max)
    }

    /// True if `x` (with `ndim` coordinates) lies in the closed box `[lower, upper]`.
    pub fn contains(&self, x: &[f64]) -> bool {
        x.len() == self.ndim()
            && x.iter()
                .zip(self.lower.iter().zip(&self.upper))
                .all(|(v, (lo, hi))| (lo..=hi).contains(&v))
    }

    /// The first axis on which `x` lies outside the bounds, as (axis, value).
    pub fn outside_axis(&self, x: &[f64]) -> Option<(usize, f64)> {
        x.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .enumerate()
            .find(|(_, (v, (lo, hi)))| !(**lo..=**hi).contains(*v))
            .map(|(a, (v, _))| (a, *v))
    }

    /// The cell holding `x`, or `None` outside the grid (or for NaN).
    pub(crate) fn cell_of(&self, x: &[f64]) -> Option<Idx> {
        let mut idx = [0; MAX_DIM];
        for a in 0..self.ndim() {
            let u = (x[a] - self.lower[a]) / self.cell[a];
            let n = self.shape[a];
            // A point exactly on `upper` belongs to the last cell.
            if !(u >= 0.0 && u <= n as f64) {
                return None;
            }
            idx[a] = (u as usize).min(n - 1);
        }
        Some(idx)
    }

    /// The cell holding `x` as a vector (for callers outside the crate).
    pub fn cell_index(&self, x: &[f64]) -> Option<Vec<usize>> {
        if x.len() != self.ndim() {
            return None;
        }
        self.cell_of(x).map(|i| i[..self.ndim()].to_vec())
    }

    /// Writes the centre of cell `idx` into `out`.
    pub fn centre(&self, idx: &[usize], out: &mut [f64]) {
        for a in 0..self.ndim() {
            out[a] = self.lower[a] + (idx[a] as f64 + 0.5) * self.cell[a];
        }
    }

    /// Continuous cell coordinate of `x` on axis `a`: 0 at the centre of cell 0, 1 at the
    /// centre of cell 1 (what multilinear interpolation works in).
    pub(crate) fn grid_coord(&self, x: &[f64], a: usize) -> f64 {
        (x[a] - self.lower[a]) / self.cell[a] - 0.5
    }

    /// C-order strides of the grid.
    pub(crate) fn strides(&self) -> Idx {
        let mut s = [0; MAX_DIM];
        let mut acc = 1;
        for a in (0..self.ndim()).rev() {
            s[a] = acc;
            acc *= self.shape[a];
        }
        s
    }

    /// The sub-box of cells `lo..hi` (exclusive) as a space of its own, whose cell `k`
    /// is cell `lo + k` of this one: local waves (FM² connection of demonstrated points) run
    /// on it instead of on the whole grid.
    pub(crate) fn window(&self, lo: &[usize], hi: &[usize]) -> Space {
        let n = self.ndim();
        let mut lower = Vec::with_capacity(n);
        let mut upper = Vec::with_capacity(n);
        let mut shape = Vec::with_capacity(n);
        for a in 0..n {
            lower.push(self.lower[a] + lo[a] as f64 * self.cell[a]);
            upper.push(self.lower[a] + hi[a] as f64 * self.cell[a]);
            shape.push(hi[a] - lo[a]);
        }
        Space {
            axes: self.axes.clone(),
            lower,
            upper,
            cell: self.cell.clone(),
            shape,
        }
    }

    /// A fresh grid over this space.
    pub fn grid<T: Clone>(&self, fill: T) -> Result<fmm::Grid<T>, fmm::GridError> {
        fmm::Grid::new(&self.shape, &self.cell, fill)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cols(names: &[&str]) -> Vec<String> {
        names.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn paper_map_has_500_cells_per_axis() {
        let s = Space::new(&cols(&["x", "z"]), &[0.0, 0.0], &[0.5, 0.5], &[0.001]).unwrap();
        assert_eq!(s.shape(), &[500, 500]);
        let s = Space::new(&cols(&["x", "z"]), &[0.2, 0.0], &[0.7, 0.5], &[0.002]).unwrap();
        assert_eq!(s.shape(), &[250, 250]);
        // A span that is not a whole number of cells rounds up.
        let s = Space::new(&cols(&["x"]), &[0.0], &[1.05], &[0.1]).unwrap();
        assert_eq!(s.shape(), &[11]);
    }

    #[test]
    fn cells_and_centres_agree() {
        let s = Space::new(&cols(&["x", "y"]), &[-1.0, 0.0], &[1.0, 1.0], &[0.5, 0.25]).unwrap();
        assert_eq!(s.shape(), &[4, 4]);
        let idx = s.cell_of(&[0.1, 0.9]).unwrap();
        assert_eq!(&idx[..2], &[2, 3]);
        let mut c = [0.0; 2];
        s.centre(&idx[..2], &mut c);
        assert_eq!(c, [0.25, 0.875]);
        assert_eq!(&s.cell_of(&[1.0, 1.0]).unwrap()[..2], &[3, 3]);
        assert!(s.cell_of(&[1.01, 0.5]).is_none());
        assert!(s.cell_of(&[f64::NAN, 0.5]).is_none());
        assert!((s.grid_coord(&[0.25, 0.0], 0) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn columns_decide_units_and_are_checked() {
        assert_eq!(Unit::of_column("q6"), Some(Unit::Radian));
        assert_eq!(Unit::of_column("z"), Some(Unit::Metre));
        assert_eq!(Unit::of_column("q0"), None);
        assert_eq!(Unit::of_column("q01"), None);
        assert_eq!(Unit::of_column("t"), None);
        assert!(matches!(
            Space::new(&cols(&["x", "q1"]), &[0.0; 2], &[1.0; 2], &[0.1]),
            Err(SpaceError::MixedUnits { axis: 1, .. })
        ));
        assert!(matches!(
            Space::new(&cols(&["x", "x"]), &[0.0; 2], &[1.0; 2], &[0.1]),
            Err(SpaceError::DuplicateColumn { axis: 1, .. })
        ));
        assert!(matches!(
            Space::new(&cols(&["x"]), &[1.0], &[1.0], &[0.1]),
            Err(SpaceError::EmptyBounds { axis: 0, .. })
        ));
        assert!(matches!(
            Space::new(
                &cols(&["q1", "q2", "q3", "q4", "q5", "q6"]),
                &[0.0; 6],
                &[1.0; 6],
                &[0.01]
            ),
            Err(SpaceError::TooManyCells { .. })
        ));
    }

    #[test]
    fn windows_share_cells_with_the_space() {
        let s = Space::new(&cols(&["x", "y"]), &[0.0, 0.0], &[1.0, 1.0], &[0.1]).unwrap();
        let w = s.window(&[2, 3], &[5, 9]);
        assert_eq!(w.shape(), &[3, 6]);
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        s.centre(&[3, 4], &mut a);
        w.centre(&[1, 1], &mut b);
        assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
    }
}
