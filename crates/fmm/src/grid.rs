//! The N-dimensional grid: shape, C-order strides, per-axis cell size and contiguous data.
//!
//! Solvers never divide to find a neighbour: they walk flat indices with the strides kept
//! here (and a padded copy of the shape inside each solver for the border).

use crate::error::GridError;

/// Most axes a grid may have. Joint grids of a 6-joint arm need 6; 8 leaves room for a
/// redundant arm with a gripper axis without costing anything (solvers are monomorphised per
/// dimension on demand).
pub const MAX_DIM: usize = 8;

/// A dense N-dimensional array in C order (last axis fastest) with a cell size per axis.
///
/// The cell size is in whatever length unit the caller works in (metres for the planner);
/// solvers report times in that unit divided by the speed unit.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid<T> {
    shape: Vec<usize>,
    strides: Vec<usize>,
    cell: Vec<f64>,
    data: Vec<T>,
}

/// Checks a shape and cell sizes; returns the strides, the full cell vector and the cell count.
fn layout(shape: &[usize], cell: &[f64]) -> Result<(Vec<usize>, Vec<f64>, usize), GridError> {
    let ndim = shape.len();
    if ndim == 0 {
        return Err(GridError::NoAxes);
    }
    if ndim > MAX_DIM {
        return Err(GridError::TooManyAxes { ndim, max: MAX_DIM });
    }
    if let Some(axis) = shape.iter().position(|&n| n == 0) {
        return Err(GridError::EmptyAxis { axis });
    }
    let cell: Vec<f64> = match cell.len() {
        1 => vec![cell[0]; ndim],
        n if n == ndim => cell.to_vec(),
        got => return Err(GridError::CellCount { ndim, got }),
    };
    if let Some((axis, &value)) = cell
        .iter()
        .enumerate()
        .find(|(_, h)| !(h.is_finite() && **h > 0.0))
    {
        return Err(GridError::BadCell { axis, value });
    }
    let mut strides = vec![0; ndim];
    let mut len: usize = 1;
    for axis in (0..ndim).rev() {
        strides[axis] = len;
        len = len
            .checked_mul(shape[axis])
            .ok_or_else(|| GridError::TooLarge {
                shape: shape.to_vec(),
            })?;
    }
    Ok((strides, cell, len))
}

impl<T: Clone> Grid<T> {
    /// A grid of `shape` filled with `fill`. `cell` has one entry (every axis) or one per axis.
    pub fn new(shape: &[usize], cell: &[f64], fill: T) -> Result<Self, GridError> {
        let (strides, cell, len) = layout(shape, cell)?;
        let mut data = Vec::new();
        data.try_reserve_exact(len)
            .map_err(|_| GridError::OutOfMemory {
                shape: shape.to_vec(),
            })?;
        data.resize(len, fill);
        Ok(Self {
            shape: shape.to_vec(),
            strides,
            cell,
            data,
        })
    }

    /// A grid over existing C-order data (no copy).
    pub fn from_vec(shape: &[usize], cell: &[f64], data: Vec<T>) -> Result<Self, GridError> {
        let (strides, cell, len) = layout(shape, cell)?;
        if data.len() != len {
            return Err(GridError::DataLength {
                shape: shape.to_vec(),
                expected: len,
                got: data.len(),
            });
        }
        Ok(Self {
            shape: shape.to_vec(),
            strides,
            cell,
            data,
        })
    }
}

impl<T> Grid<T> {
    /// Number of axes, 1 to [`MAX_DIM`].
    pub fn ndim(&self) -> usize {
        self.shape.len()
    }

    /// Cells per axis.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Flat-index step per axis (C order: the last axis has stride 1).
    pub fn strides(&self) -> &[usize] {
        &self.strides
    }

    /// Cell size per axis (always `ndim` entries, each finite and positive), in the caller's
    /// length unit.
    pub fn cell(&self) -> &[f64] {
        &self.cell
    }

    /// Number of cells (the product of the shape, at least 1).
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Always false: a grid has at least one cell per axis. Here for the `len` convention.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The cells in C order.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// The cells in C order, mutable.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// The cells in C order, without a copy.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// Flat index of a multi-index; `None` if it has the wrong number of axes or lies outside.
    pub fn flat_index(&self, idx: &[usize]) -> Option<usize> {
        if idx.len() != self.ndim() {
            return None;
        }
        let mut flat = 0;
        for ((&i, &n), &s) in idx.iter().zip(&self.shape).zip(&self.strides) {
            if i >= n {
                return None;
            }
            flat += i * s;
        }
        Some(flat)
    }

    /// Multi-index of a flat index, written into `out` (its first `ndim` entries).
    ///
    /// Divides once per axis, so solvers call it only at their edges (sources, reporting).
    /// A flat index past the end does not wrap: it yields a first-axis index past that axis's
    /// end (check with [`Grid::flat_index`] if it matters). `out` shorter than `ndim` is filled
    /// as far as it goes.
    pub fn unravel(&self, flat: usize, out: &mut [usize]) {
        let mut rest = flat;
        for (o, &s) in out.iter_mut().zip(&self.strides) {
            *o = rest / s;
            rest %= s;
        }
    }

    /// Multi-index of a flat index as a new vector (for error messages and tests).
    pub fn index_of(&self, flat: usize) -> Vec<usize> {
        let mut out = vec![0; self.ndim()];
        self.unravel(flat, &mut out);
        out
    }

    /// The cell at a multi-index, `None` if outside.
    pub fn get(&self, idx: &[usize]) -> Option<&T> {
        self.flat_index(idx).map(|f| &self.data[f])
    }

    /// The cell at a multi-index, mutable, `None` if outside.
    pub fn get_mut(&mut self, idx: &[usize]) -> Option<&mut T> {
        self.flat_index(idx).map(|f| &mut self.data[f])
    }

    /// A grid of the same shape and cell size with `f` applied to every cell.
    pub fn map<U>(&self, f: impl FnMut(&T) -> U) -> Grid<U> {
        Grid {
            shape: self.shape.clone(),
            strides: self.strides.clone(),
            cell: self.cell.clone(),
            data: self.data.iter().map(f).collect(),
        }
    }

    /// Same shape (cell sizes may differ).
    pub fn same_shape<U>(&self, other: &Grid<U>) -> bool {
        self.shape == other.shape
    }

    /// Centre of a cell in length units, measured from the centre of cell 0 on each axis,
    /// written into `out` (as many axes as both `idx` and `out` hold). `idx` is not bounds
    /// checked: an index past the grid gives a position past its edge.
    pub fn position(&self, idx: &[usize], out: &mut [f64]) {
        for ((o, &i), &h) in out.iter_mut().zip(idx).zip(&self.cell) {
            *o = i as f64 * h;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strides_are_c_order() {
        let g = Grid::new(&[2, 3, 4], &[1.0], 0u8).unwrap();
        assert_eq!(g.strides(), &[12, 4, 1]);
        assert_eq!(g.len(), 24);
        assert_eq!(g.cell(), &[1.0, 1.0, 1.0]);
        assert_eq!(g.flat_index(&[1, 2, 3]), Some(23));
        assert_eq!(g.flat_index(&[1, 0, 2]), Some(14));
        assert_eq!(g.flat_index(&[2, 0, 0]), None);
        assert_eq!(g.flat_index(&[0, 0]), None);
        let mut out = [0; 3];
        g.unravel(14, &mut out);
        assert_eq!(out, [1, 0, 2]);
    }

    #[test]
    fn unravel_inverts_flat_index_everywhere() {
        let g = Grid::new(&[3, 1, 5, 2], &[0.5, 1.0, 2.0, 3.0], 0u8).unwrap();
        let mut idx = [0; 4];
        for f in 0..g.len() {
            g.unravel(f, &mut idx);
            assert_eq!(g.flat_index(&idx), Some(f));
        }
    }

    #[test]
    fn bad_layouts_are_rejected() {
        assert_eq!(Grid::new(&[], &[1.0], 0u8), Err(GridError::NoAxes));
        assert_eq!(
            Grid::new(&[2; 9], &[1.0], 0u8),
            Err(GridError::TooManyAxes { ndim: 9, max: 8 })
        );
        assert_eq!(
            Grid::new(&[2, 0], &[1.0], 0u8),
            Err(GridError::EmptyAxis { axis: 1 })
        );
        assert_eq!(
            Grid::new(&[2, 2], &[1.0, 1.0, 1.0], 0u8),
            Err(GridError::CellCount { ndim: 2, got: 3 })
        );
        assert!(matches!(
            Grid::new(&[2, 2], &[1.0, -1.0], 0u8),
            Err(GridError::BadCell { axis: 1, .. })
        ));
        assert!(matches!(
            Grid::new(&[2, 2], &[f64::NAN], 0u8),
            Err(GridError::BadCell { axis: 0, .. })
        ));
        assert_eq!(
            Grid::from_vec(&[2, 2], &[1.0], vec![0u8; 3]),
            Err(GridError::DataLength {
                shape: vec![2, 2],
                expected: 4,
                got: 3
            })
        );
        assert!(matches!(
            Grid::new(&[usize::MAX, 3], &[1.0], 0u8),
            Err(GridError::TooLarge { .. })
        ));
    }

    #[test]
    fn map_keeps_layout() {
        let g = Grid::from_vec(&[2, 2], &[0.1, 0.2], vec![1, 2, 3, 4]).unwrap();
        let h = g.map(|&v| f64::from(v) * 2.0);
        assert!(g.same_shape(&h));
        assert_eq!(h.cell(), &[0.1, 0.2]);
        assert_eq!(h.get(&[1, 0]), Some(&6.0));
        assert_eq!(h.into_vec(), vec![2.0, 4.0, 6.0, 8.0]);
    }
}
