//! Occupancy: the task's obstacles (boxes, spheres, occupancy images), as written and
//! rasterised onto the grid (the paper's FM² step 1, "modeling").
//!
//! A cell is occupied when an obstacle covers any part of it (not only its centre), so thin
//! obstacles are never lost between cell centres. Images are stretched over the space's
//! bounds: pixel column 0 at `lower[0]`, the last column at `upper[0]`, pixel row 0 (the top
//! of the picture) at `upper[1]`, the last row at `lower[1]` (so the picture looks like the
//! plots). A pixel is an obstacle when its luminance (0 black to 255 white) is below the
//! threshold (default 128: dark is obstacle, as in the paper's black-and-white maps); fully
//! transparent pixels are free.

use std::path::{Path, PathBuf};

use fmm::Grid;

use crate::error::Problem;
use crate::space::{Idx, MAX_DIM, Space};

/// Luminance below which a pixel is an obstacle, unless the task says otherwise.
pub const DEFAULT_THRESHOLD: u8 = 128;

/// An obstacle as written in the task (before rasterisation).
#[derive(Debug, Clone, PartialEq)]
pub enum Obstacle {
    /// Axis-aligned box `[lower, upper]`.
    Box {
        /// Lowest corner, one value per axis, space's unit.
        lower: Vec<f64>,
        /// Highest corner; above `lower` on every axis.
        upper: Vec<f64>,
    },
    /// Ball (a circle in 2-D, a sphere in 3-D).
    Sphere {
        /// Centre, one value per axis, space's unit (it may lie outside the bounds).
        centre: Vec<f64>,
        /// Radius, space's unit, > 0; `robot.radius` is added when the map is built.
        radius: f64,
    },
    /// Occupancy picture stretched over the space's bounds (2-D spaces only).
    Image(OccupancyImage),
}

/// A black-and-white occupancy picture.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyImage {
    /// The PNG it was read from, resolved against the task file's folder.
    pub file: PathBuf,
    /// Pixels across, stretched over axis 0's bounds.
    pub width: usize,
    /// Pixels down, stretched over axis 1's bounds (top row = upper bound).
    pub height: usize,
    /// Row-major from the top-left pixel.
    pub occupied: Vec<bool>,
}

impl OccupancyImage {
    /// Reads a PNG (any colour type and depth) and thresholds its luminance; a picture of
    /// more than `max_pixels` pixels is refused from its header, before it is decoded.
    pub fn read(path: &Path, threshold: u8, max_pixels: u64) -> Result<OccupancyImage, Problem> {
        OccupancyImage::read_input(path, threshold, max_pixels).map(|(i, _)| i)
    }

    /// [`OccupancyImage::read`], with the identity of the file read (for the output policy).
    pub fn read_input(
        path: &Path,
        threshold: u8,
        max_pixels: u64,
    ) -> Result<(OccupancyImage, fileio::FileId), Problem> {
        let mut input =
            fileio::input::open(path, fileio::ReadLimit::IMAGE).map_err(Problem::File)?;
        let id = input.id;
        // The compressed bytes (bounded by the read limit); the decoder needs to seek.
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut input, &mut bytes)
            .map_err(|e| Problem::File(fileio::input::error_of(path, e)))?;
        Ok((
            OccupancyImage::decode(bytes, path, threshold, max_pixels)?,
            id,
        ))
    }

    /// Decodes the bytes of a PNG held in memory (`path` names it) under the same pixel
    /// budget as [`OccupancyImage::read`].
    pub fn decode(
        bytes: Vec<u8>,
        path: &Path,
        threshold: u8,
        max_pixels: u64,
    ) -> Result<OccupancyImage, Problem> {
        let image = |e: png::DecodingError| match e {
            png::DecodingError::IoError(io) => Problem::File(fileio::input::error_of(path, io)),
            e => Problem::Image {
                message: e.to_string(),
            },
        };
        // The decoder's own allocations are bounded too: at most 8 bytes a pixel (16-bit
        // RGBA) of the budget, and a little for the chunks around them.
        let limits = png::Limits {
            bytes: usize::try_from(max_pixels.saturating_mul(8).saturating_add(1 << 20))
                .unwrap_or(usize::MAX),
        };
        let mut decoder = png::Decoder::new_with_limits(std::io::Cursor::new(bytes), limits);
        decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = decoder.read_info().map_err(image)?;
        let (width, height) = (reader.info().width, reader.info().height);
        if u64::from(width) * u64::from(height) > max_pixels {
            return Err(Problem::TooManyPixels {
                width,
                height,
                budget: max_pixels,
            });
        }
        let size = reader.output_buffer_size().ok_or_else(|| Problem::Image {
            message: "image too large".to_string(),
        })?;
        let mut buf = vec![0; size];
        let info = reader.next_frame(&mut buf).map_err(image)?;
        let (w, h) = (info.width as usize, info.height as usize);
        let channels = info.color_type.samples();
        let mut occupied = Vec::with_capacity(w * h);
        for row in buf[..info.buffer_size()].chunks_exact(info.line_size) {
            for px in row[..w * channels].chunks_exact(channels) {
                let (l, a) = match px {
                    [g] => (*g, 255),
                    [g, a] => (*g, *a),
                    [r, g, b] => (rec601(*r, *g, *b), 255),
                    [r, g, b, a, ..] => (rec601(*r, *g, *b), *a),
                    _ => (255, 255),
                };
                occupied.push(a > 0 && l < threshold);
            }
        }
        Ok(OccupancyImage {
            file: path.to_path_buf(),
            width: w,
            height: h,
            occupied,
        })
    }
}

/// Fewest pixels an occupancy picture may have whatever the grid (2048 x 2048).
pub const MIN_PIXEL_BUDGET: u64 = 1 << 22;

/// Pixels an occupancy picture may have over `space`: 16 a cell (4 x 4 pixels give every
/// cell its own detail), and never less than [`MIN_PIXEL_BUDGET`]. A picture larger than
/// this is refused before it is decoded, so a small file that inflates to gigabytes (a
/// "decompression bomb") costs nothing.
pub fn pixel_budget(space: &Space) -> u64 {
    let cells: u64 = space.shape().iter().take(2).map(|&n| n as u64).product();
    cells.saturating_mul(16).max(MIN_PIXEL_BUDGET)
}

/// Luminance of an sRGB pixel with the Rec. 601 weights (integer arithmetic).
fn rec601(r: u8, g: u8, b: u8) -> u8 {
    ((299 * u32::from(r) + 587 * u32::from(g) + 114 * u32::from(b)) / 1000) as u8
}

/// Calls `f` for every multi-index in the inclusive box `lo..=hi` (first `ndim` axes), last
/// axis fastest.
pub(crate) fn for_each_in_box(ndim: usize, lo: &Idx, hi: &Idx, mut f: impl FnMut(&Idx)) {
    if (0..ndim).any(|a| lo[a] > hi[a]) {
        return;
    }
    let mut idx = *lo;
    loop {
        f(&idx);
        let mut a = ndim;
        loop {
            if a == 0 {
                return;
            }
            a -= 1;
            if idx[a] < hi[a] {
                idx[a] += 1;
                break;
            }
            idx[a] = lo[a];
        }
    }
}

/// Range of cells on `axis` that overlap the open interval `(lo, hi)`, clamped to the grid;
/// `None` when it misses the grid.
fn cell_range(space: &Space, axis: usize, lo: f64, hi: f64) -> Option<(usize, usize)> {
    let l = space.lower()[axis];
    let h = space.cell()[axis];
    let n = space.shape()[axis] as f64;
    // The slack keeps an obstacle face that lies on a cell face (up to decimal rounding, as
    // in 0.3 / 0.1 = 2.9999999999999996) from claiming the neighbouring cell.
    let first = ((lo - l) / h + 1e-9).floor().max(0.0);
    let last = (((hi - l) / h - 1e-9).ceil() - 1.0).min(n - 1.0);
    (first <= last && last >= 0.0 && first < n).then_some((first as usize, last as usize))
}

/// Rasterises the obstacles onto a fresh grid (`true` = occupied).
pub fn rasterise(space: &Space, obstacles: &[Obstacle]) -> Result<Grid<bool>, fmm::GridError> {
    let mut grid = space.grid(false)?;
    let n = space.ndim();
    let strides = space.strides();
    let flat = |idx: &Idx| (0..n).map(|a| idx[a] * strides[a]).sum::<usize>();
    for ob in obstacles {
        match ob {
            Obstacle::Box { lower, upper } => {
                let (mut lo, mut hi) = ([0; MAX_DIM], [0; MAX_DIM]);
                let mut inside = true;
                for a in 0..n {
                    match cell_range(space, a, lower[a], upper[a]) {
                        Some((f, l)) => (lo[a], hi[a]) = (f, l),
                        None => inside = false,
                    }
                }
                if inside {
                    let data = grid.data_mut();
                    for_each_in_box(n, &lo, &hi, |idx| data[flat(idx)] = true);
                }
            }
            Obstacle::Sphere { centre, radius } => {
                let (mut lo, mut hi) = ([0; MAX_DIM], [0; MAX_DIM]);
                let mut inside = true;
                for a in 0..n {
                    match cell_range(space, a, centre[a] - radius, centre[a] + radius) {
                        Some((f, l)) => (lo[a], hi[a]) = (f, l),
                        None => inside = false,
                    }
                }
                if inside {
                    let r2 = radius * radius;
                    let data = grid.data_mut();
                    for_each_in_box(n, &lo, &hi, |idx| {
                        // Squared distance from the centre to the nearest point of the cell.
                        let d2: f64 = (0..n)
                            .map(|a| {
                                let c0 = space.lower()[a] + idx[a] as f64 * space.cell()[a];
                                let c1 = c0 + space.cell()[a];
                                let d = (c0 - centre[a]).max(centre[a] - c1).max(0.0);
                                d * d
                            })
                            .sum();
                        if d2 < r2 {
                            data[flat(idx)] = true;
                        }
                    });
                }
            }
            Obstacle::Image(img) => {
                if n != 2 || img.width == 0 || img.height == 0 {
                    continue;
                }
                let (w, h) = (img.width as f64, img.height as f64);
                let span = [
                    space.upper()[0] - space.lower()[0],
                    space.upper()[1] - space.lower()[1],
                ];
                let (nx, ny) = (space.shape()[0], space.shape()[1]);
                let data = grid.data_mut();
                for i in 0..nx {
                    // Pixel columns covered by cell column i.
                    let x0 = i as f64 * space.cell()[0] / span[0] * w;
                    let x1 = (i + 1) as f64 * space.cell()[0] / span[0] * w;
                    let (c0, c1) = pixel_span(x0, x1, img.width);
                    for j in 0..ny {
                        // Rows count from the top, which is `upper[1]`.
                        let y0 = h - (j + 1) as f64 * space.cell()[1] / span[1] * h;
                        let y1 = h - j as f64 * space.cell()[1] / span[1] * h;
                        let (r0, r1) = pixel_span(y0, y1, img.height);
                        let hit = (r0..r1).any(|r| {
                            img.occupied[r * img.width + c0..r * img.width + c1].contains(&true)
                        });
                        if hit {
                            data[i * strides[0] + j * strides[1]] = true;
                        }
                    }
                }
            }
        }
    }
    Ok(grid)
}

/// Pixels `[first, last)` overlapping the continuous pixel interval `[a, b)`, at least one.
fn pixel_span(a: f64, b: f64, n: usize) -> (usize, usize) {
    let first = (a.max(0.0).floor() as usize).min(n - 1);
    let last = (b.ceil() as usize).clamp(first + 1, n);
    (first, last)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn space2(n: usize) -> Space {
        Space::new(
            &["x".to_string(), "y".to_string()],
            &[0.0, 0.0],
            &[1.0, 1.0],
            &[1.0 / n as f64],
        )
        .unwrap()
    }

    fn occupied(g: &Grid<bool>) -> Vec<Vec<usize>> {
        (0..g.len())
            .filter(|&f| g.data()[f])
            .map(|f| g.index_of(f))
            .collect()
    }

    #[test]
    fn boxes_cover_every_cell_they_touch() {
        let s = space2(10);
        let g = rasterise(
            &s,
            &[Obstacle::Box {
                lower: vec![0.25, 0.3],
                upper: vec![0.35, 0.4],
            }],
        )
        .unwrap();
        // x 0.25..0.35 touches cells 2 and 3; y 0.3..0.4 is exactly cell 3.
        assert_eq!(occupied(&g), vec![vec![2, 3], vec![3, 3]]);
    }

    #[test]
    fn spheres_cover_cells_they_reach() {
        let s = space2(10);
        let g = rasterise(
            &s,
            &[Obstacle::Sphere {
                centre: vec![0.5, 0.5],
                radius: 0.05,
            }],
        )
        .unwrap();
        assert_eq!(
            occupied(&g),
            vec![vec![4, 4], vec![4, 5], vec![5, 4], vec![5, 5]]
        );
    }

    #[test]
    fn images_map_top_row_to_upper_bound() {
        let s = space2(4);
        // 2x2 picture: only the top-left pixel is black.
        let img = OccupancyImage {
            file: PathBuf::from("m.png"),
            width: 2,
            height: 2,
            occupied: vec![true, false, false, false],
        };
        let g = rasterise(&s, &[Obstacle::Image(img)]).unwrap();
        // Top-left quarter of the space: x in cells 0..2, y in cells 2..4.
        assert_eq!(
            occupied(&g),
            vec![vec![0, 2], vec![0, 3], vec![1, 2], vec![1, 3]]
        );
    }

    #[test]
    fn box_iteration_visits_each_cell_once() {
        let mut seen = Vec::new();
        let lo = [1, 0, 2, 0, 0, 0];
        let hi = [2, 1, 2, 0, 0, 0];
        for_each_in_box(3, &lo, &hi, |i| seen.push([i[0], i[1], i[2]]));
        assert_eq!(seen, vec![[1, 0, 2], [1, 1, 2], [2, 0, 2], [2, 1, 2]]);
    }
}
