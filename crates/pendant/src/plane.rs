//! What the task canvas shows of the planning space: the plane of its first two axes, at
//! fixed values of any others (a slice, named on the canvas), and the task's occupancy-image
//! obstacles as the planner's occupancy grid has them, resampled to the canvas's dots.

use fmm::Grid;
use planner::task::Obstacle;
use planner::{Space, Task};

/// The slice through a space of more than two axes: the values axes 2.. are held at.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Slice {
    /// One per axis; the first two are unused (the canvas's own axes).
    pub(crate) at: Vec<f64>,
}

impl Slice {
    /// The slice through the cell that holds `point` (its centre: the same cells the D map
    /// shows), or the middle of the space when `point` is outside it or missing.
    pub(crate) fn through(space: &Space, point: Option<&[f64]>) -> Slice {
        let n = space.ndim();
        let idx = point
            .and_then(|p| space.cell_index(p))
            .unwrap_or_else(|| space.shape().iter().map(|s| s / 2).collect::<Vec<_>>());
        let mut at = vec![0.0; n];
        space.centre(&idx, &mut at);
        Slice { at }
    }

    /// `z = 0.355 m` or `q3 = +1.500, q4 = -1.900 rad`; empty for one or two axes.
    pub(crate) fn label(&self, space: &Space) -> String {
        let axes = space.axes();
        if axes.len() <= 2 {
            return String::new();
        }
        let values: Vec<String> = axes[2..]
            .iter()
            .zip(&self.at[2..])
            .map(|(a, v)| format!("{} = {v:.3}", a.name))
            .collect();
        format!("{} {}", values.join(", "), space.unit())
    }

    /// Whether the slice cuts the axis-aligned box `lower..upper`.
    pub(crate) fn cuts_box(&self, lower: &[f64], upper: &[f64]) -> bool {
        (2..self.at.len()).all(|a| lower[a] <= self.at[a] && self.at[a] <= upper[a])
    }

    /// The radius of the circle the slice cuts from a ball, `None` when it misses it.
    pub(crate) fn cut_ball(&self, centre: &[f64], radius: f64) -> Option<f64> {
        let d2: f64 = (2..self.at.len())
            .map(|a| (self.at[a] - centre[a]).powi(2))
            .sum();
        let r2 = radius * radius - d2;
        (r2 >= 0.0).then(|| r2.sqrt())
    }
}

/// The task's image obstacles rasterised by the planner (`occupancy::rasterise`, so the
/// canvas shows the cells the planner plans around); `None` without images. Images exist
/// only in 2-D spaces.
pub(crate) fn image_grid(task: &Task) -> Result<Option<Grid<bool>>, fmm::GridError> {
    let images: Vec<Obstacle> = task
        .obstacles
        .iter()
        .filter(|o| matches!(o, Obstacle::Image(_)))
        .cloned()
        .collect();
    if images.is_empty() || task.space.ndim() != 2 {
        return Ok(None);
    }
    planner::occupancy::rasterise(&task.space, &images).map(Some)
}

/// The occupied part of `grid` (over the 2-D `space`) as one point per dot of a canvas of
/// `cols` x `rows` dots spanning the space: a dot is set when any cell under it is occupied,
/// so a wall one cell thin shows on a coarse canvas and a wide one is filled on a fine one.
pub(crate) fn dots(space: &Space, grid: &Grid<bool>, cols: usize, rows: usize) -> Vec<(f64, f64)> {
    let (lo, hi, cell, shape) = (space.lower(), space.upper(), space.cell(), space.shape());
    if cols == 0 || rows == 0 || shape.len() != 2 {
        return Vec::new();
    }
    let size = [(hi[0] - lo[0]) / cols as f64, (hi[1] - lo[1]) / rows as f64];
    // Cells on `axis` under the dot span `[a, b)`, clamped to the grid (the slack keeps a dot
    // edge on a cell edge, up to decimal rounding, from claiming the neighbouring cell).
    let cells = |axis: usize, a: f64, b: f64| {
        let first = ((a - lo[axis]) / cell[axis] + 1e-9).floor().max(0.0) as usize;
        let last = (((b - lo[axis]) / cell[axis] - 1e-9).ceil().max(0.0) as usize).min(shape[axis]);
        first..last.max(first + 1).min(shape[axis])
    };
    let mut out = Vec::new();
    for i in 0..cols {
        let x0 = lo[0] + i as f64 * size[0];
        let xs = cells(0, x0, x0 + size[0]);
        for j in 0..rows {
            let y0 = lo[1] + j as f64 * size[1];
            let ys = cells(1, y0, y0 + size[1]);
            let occupied = xs.clone().any(|ci| {
                ys.clone()
                    .any(|cj| grid.get(&[ci, cj]).copied().unwrap_or(false))
            });
            if occupied {
                out.push((x0 + 0.5 * size[0], y0 + 0.5 * size[1]));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn space3() -> Space {
        let text = "[space]\ncolumns = [\"x\", \"y\", \"z\"]\nlower = [0.0, 0.0, 0.0]\n\
                    upper = [0.4, 0.4, 0.4]\ncell = 0.01\n";
        Task::parse(text, Path::new("t.toml"), Path::new("."))
            .unwrap()
            .space
    }

    #[test]
    fn a_slice_sits_on_the_cell_centre_and_cuts_what_it_crosses() {
        let space = space3();
        let s = Slice::through(&space, Some(&[0.1, 0.1, 0.352]));
        assert!((s.at[2] - 0.355).abs() < 1e-12, "{:?}", s.at);
        assert_eq!(s.label(&space), "z = 0.355 m");
        assert!(s.cuts_box(&[0.0, 0.0, 0.3], &[0.1, 0.1, 0.36]));
        assert!(!s.cuts_box(&[0.0, 0.0, 0.0], &[0.1, 0.1, 0.3]));
        // 0.155 from a ball of radius 0.2: a circle of radius sqrt(0.04 - 0.024025).
        let r = s.cut_ball(&[0.2, 0.2, 0.2], 0.2).unwrap();
        assert!((r - (0.04f64 - 0.155 * 0.155).sqrt()).abs() < 1e-12);
        assert_eq!(s.cut_ball(&[0.2, 0.2, 0.2], 0.1), None);
        // Outside the space: the middle cell.
        let m = Slice::through(&space, None);
        assert!((m.at[2] - 0.205).abs() < 1e-12, "{:?}", m.at);
    }

    #[test]
    fn dots_cover_every_occupied_cell_at_any_canvas_size() {
        let text = "[space]\ncolumns = [\"x\", \"z\"]\nlower = [0.0, 0.0]\nupper = [1.0, 1.0]\n\
                    cell = 0.1\n";
        let space = Task::parse(text, Path::new("t.toml"), Path::new("."))
            .unwrap()
            .space;
        let mut grid = space.grid(false).unwrap();
        // One cell, x 0.3..0.4, z 0.7..0.8.
        *grid.get_mut(&[3, 7]).unwrap() = true;
        // Coarser than the grid (4 x 4 dots of 0.25): the two dots it overlaps, x 0.25..0.5
        // and z 0.5..0.75, 0.75..1.
        assert_eq!(
            dots(&space, &grid, 4, 4),
            vec![(0.375, 0.625), (0.375, 0.875)]
        );
        // Finer (20 x 20 dots of 0.05): the four dots inside it.
        let fine = dots(&space, &grid, 20, 20);
        assert_eq!(fine.len(), 4, "{fine:?}");
        assert!(
            fine.iter()
                .all(|&(x, z)| (0.3..0.4).contains(&x) && (0.7..0.8).contains(&z))
        );
    }
}
