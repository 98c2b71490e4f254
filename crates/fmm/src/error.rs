//! The error types of the crate: bad grid layouts and bad solver inputs.

/// A grid shape, cell size or data vector that cannot make a grid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    /// The shape is empty (`&[]`): a 0-axis grid would be a scalar, which no solver takes.
    #[error("a grid needs at least one axis")]
    NoAxes,
    /// The shape has more axes than the solvers are monomorphised for.
    #[error("a grid has at most {max} axes, got {ndim}")]
    TooManyAxes {
        /// Number of axes asked for (`shape.len()`).
        ndim: usize,
        /// [`MAX_DIM`](crate::MAX_DIM).
        max: usize,
    },
    /// An axis of length 0: the grid would hold no cell.
    #[error("axis {axis} has no cells")]
    EmptyAxis {
        /// 0-based index of the first such axis.
        axis: usize,
    },
    /// The cell-size slice is neither one value for every axis nor one per axis.
    #[error("expected 1 or {ndim} cell sizes (one per axis), got {got}")]
    CellCount {
        /// Number of axes of the shape.
        ndim: usize,
        /// Length of the cell-size slice given.
        got: usize,
    },
    /// A cell size that is zero, negative, NaN or infinite.
    #[error("cell size on axis {axis} must be finite and positive, got {value}")]
    BadCell {
        /// 0-based index of the first bad axis (after a single size was spread to all axes,
        /// so a bad single size reports axis 0).
        axis: usize,
        /// The size given, in the caller's length unit.
        value: f64,
    },
    /// [`Grid::from_vec`](crate::Grid::from_vec) got a data vector of the wrong length.
    #[error("shape {shape:?} has {expected} cells but the data has {got}")]
    DataLength {
        /// The shape asked for, cells per axis.
        shape: Vec<usize>,
        /// Product of `shape`.
        expected: usize,
        /// Length of the data vector given.
        got: usize,
    },
    /// The product of the axis lengths overflows `usize`. The `.npy` reader also reports an
    /// axis length that does not fit `usize` this way, with `shape` empty (the file's shape is
    /// in `npy::NpyError::Shape`, feature `npy`).
    #[error("shape {shape:?} has more cells than fit in memory addresses")]
    TooLarge {
        /// Cells per axis as asked for.
        shape: Vec<usize>,
    },
    /// [`Grid::new`](crate::Grid::new) could not reserve the cells (allocation refused, not
    /// an abort), so a too-large map from a file is an error the caller can report.
    #[error("not enough memory for a grid of shape {shape:?}")]
    OutOfMemory {
        /// Cells per axis as asked for.
        shape: Vec<usize>,
    },
}

/// Inputs a solver refuses. Cells are multi-indices, so a message points at the culprit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// [`solve`](crate::solve) got an empty source list, so no cell would ever be reached.
    #[error("no source given")]
    NoSource,
    /// A source's multi-index has a different number of entries than the grid has axes.
    #[error("source {cell:?} has {got} indices but the grid has {ndim} axes")]
    SourceAxes {
        /// The source's multi-index as given.
        cell: Vec<usize>,
        /// `cell.len()`.
        got: usize,
        /// Axes of the speed grid.
        ndim: usize,
    },
    /// A source's multi-index is past the end of some axis.
    #[error("source {cell:?} lies outside the grid of shape {shape:?}")]
    SourceOutside {
        /// The source's multi-index as given.
        cell: Vec<usize>,
        /// Cells per axis of the speed grid.
        shape: Vec<usize>,
    },
    /// A source on a cell of speed 0: a wave cannot start inside an obstacle.
    #[error("source {cell:?} sits on a cell of speed 0 (impassable)")]
    SourceBlocked {
        /// The source's multi-index.
        cell: Vec<usize>,
    },
    /// A source time that is NaN or infinite (any finite time, negative included, is kept).
    #[error("source {cell:?} has initial time {time}, which is not finite")]
    SourceTime {
        /// The source's multi-index.
        cell: Vec<usize>,
        /// The time given, in the solve's time unit (length / speed).
        time: f64,
    },
    /// A grid of more cells than the anisotropic solver indexes (its queue keeps a cell as
    /// a `u32`): 4 G cells, whose metric alone would take 64 GB.
    #[error("shape {shape:?} has more cells than the metric solver takes (at most {limit})")]
    TooManyCells {
        /// Cells per axis.
        shape: Vec<usize>,
        /// The most cells the solver takes.
        limit: usize,
    },
    /// A speed below zero. Checked before sources; the first bad cell in C order is named.
    #[error("speed at cell {cell:?} is negative ({value})")]
    NegativeSpeed {
        /// Multi-index of the first cell whose speed is negative, NaN or infinite.
        cell: Vec<usize>,
        /// Its speed.
        value: f64,
    },
    /// A NaN speed (the first bad cell in C order, as for `NegativeSpeed`).
    #[error("speed at cell {cell:?} is NaN")]
    NanSpeed {
        /// Multi-index of the first cell whose speed is negative, NaN or infinite.
        cell: Vec<usize>,
    },
    /// An infinite speed, which would give zero crossing times (the first bad cell in C
    /// order, as for `NegativeSpeed`).
    #[error("speed at cell {cell:?} is infinite")]
    InfiniteSpeed {
        /// Multi-index of the first cell whose speed is negative, NaN or infinite.
        cell: Vec<usize>,
    },
    /// A metric tensor that is not symmetric positive definite with finite entries (or has
    /// the wrong number of entries for the grid's axes).
    #[error("metric at cell {cell:?} is not a finite positive definite matrix")]
    BadMetric {
        /// Multi-index of the cell.
        cell: Vec<usize>,
    },
    /// The result grid could not be built. The solvers build it with the input's shape and
    /// cell sizes, which were already valid, so this is not expected in practice; it carries
    /// the layout error rather than a panic.
    #[error(transparent)]
    Grid(#[from] GridError),
}
