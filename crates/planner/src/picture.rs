//! Pictures of the maps (the paper's Figs. 4-10): W in gray (black = obstacle, white =
//! full speed), D in colour with its level lines, and on top the streamlines, the
//! demonstrations, the paths, the starts and the goal, written as PNG.
//!
//! A picture shows the plane of the space's first two axes (axis 0 to the right, axis 1 up).
//! In a space of more than two axes it is the slice through the goal's cell (the other axes
//! fixed there); paths and demonstrations are drawn projected onto that plane. A 1-D space is
//! drawn as a strip. Grids smaller than 400 cells a side are enlarged by a whole factor,
//! larger than 1000 shrunk (nearest cell), so a picture is always 400 to 1000 pixels wide or
//! high.

use std::path::{Path, PathBuf};

use fmm::Grid;

use crate::space::Space;

/// Why a picture could not be written.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct PictureError {
    /// The PNG being written.
    pub path: PathBuf,
    /// What went wrong, naming the file (the output policy's message).
    pub message: String,
}

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Demonstrations (red), drawn over W, D and the dilated Wp.
pub const DEMO: Rgb = [230, 40, 40];
/// Planned paths (cyan).
pub const PATH: Rgb = [0, 200, 255];
/// Streamlines of D (white, drawn half transparent).
pub const STREAM: Rgb = [255, 255, 255];
/// The goal marker (green).
pub const GOAL: Rgb = [40, 220, 60];
/// Start markers (yellow).
pub const START: Rgb = [255, 210, 0];
/// Unreachable cells of a colour map (black, like obstacles in W).
pub const BLOCKED: Rgb = [0, 0, 0];
/// The cells of Wp, FM Learning's step 1 (white on black).
pub const WP: Rgb = [255, 255, 255];

/// An RGB image over the slice of a space.
#[derive(Debug, Clone)]
pub struct Canvas {
    /// Pixels across (axis 0); the larger of width and height is 400 to 1000.
    pub width: usize,
    /// Pixels up (axis 1); at least 40 for the strip of a 1-D space.
    pub height: usize,
    rgb: Vec<u8>,
    /// Cells per pixel on the two drawn axes.
    scale: f64,
    nx: usize,
    ny: usize,
    lower: [f64; 2],
    cell: [f64; 2],
    slice: Vec<usize>,
}

impl Canvas {
    /// A black canvas over `space`'s first two axes, other axes fixed at `slice`'s entries.
    pub fn new(space: &Space, slice: &[usize]) -> Canvas {
        let nx = space.shape()[0];
        let ny = if space.ndim() > 1 {
            space.shape()[1]
        } else {
            1
        };
        let big = nx.max(ny);
        let scale = if big < 400 {
            1.0 / (400usize.div_ceil(big)) as f64
        } else if big > 1000 {
            big.div_ceil(1000) as f64
        } else {
            1.0
        };
        let width = ((nx as f64 / scale).ceil() as usize).max(1);
        let mut height = ((ny as f64 / scale).ceil() as usize).max(1);
        if ny == 1 {
            height = height.max(40);
        }
        let lower = [
            space.lower()[0],
            if space.ndim() > 1 {
                space.lower()[1]
            } else {
                0.0
            },
        ];
        let cell = [
            space.cell()[0],
            if space.ndim() > 1 {
                space.cell()[1]
            } else {
                1.0
            },
        ];
        Canvas {
            width,
            height,
            rgb: vec![0; width * height * 3],
            scale,
            nx,
            ny,
            lower,
            cell,
            slice: slice.to_vec(),
        }
    }

    /// The grid cell shown at pixel (column `c`, row `r`), as (i, j) on the two axes.
    fn cell_at(&self, c: usize, r: usize) -> (usize, usize) {
        let i = (((c as f64 + 0.5) * self.scale) as usize).min(self.nx - 1);
        let rows = if self.ny == 1 {
            0
        } else {
            (((r as f64 + 0.5) * self.scale) as usize).min(self.ny - 1)
        };
        (i, self.ny - 1 - rows)
    }

    /// Flat index into a grid of `g`'s shape of the cell (i, j) on the slice.
    fn flat<T>(&self, g: &Grid<T>, i: usize, j: usize) -> usize {
        let s = g.strides();
        let mut f = i * s[0];
        if g.ndim() > 1 {
            f += j * s[1];
        }
        for (a, stride) in s.iter().enumerate().skip(2) {
            f += self.slice.get(a).copied().unwrap_or(0) * stride;
        }
        f
    }

    /// Pixel coordinates (column, row) of a point of the space.
    pub fn to_pixel(&self, x: &[f64]) -> (f64, f64) {
        let u = (x[0] - self.lower[0]) / self.cell[0] / self.scale;
        let v = if x.len() > 1 && self.ny > 1 {
            (self.ny as f64 - (x[1] - self.lower[1]) / self.cell[1]) / self.scale
        } else {
            self.height as f64 / 2.0
        };
        (u, v)
    }

    fn put(&mut self, c: i64, r: i64, colour: Rgb, alpha: f64) {
        if c < 0 || r < 0 || c as usize >= self.width || r as usize >= self.height {
            return;
        }
        let k = (r as usize * self.width + c as usize) * 3;
        for (ch, &v) in colour.iter().enumerate() {
            let old = f64::from(self.rgb[k + ch]);
            self.rgb[k + ch] = (old + alpha * (f64::from(v) - old)).round() as u8;
        }
    }

    /// Paints every pixel with `colour(cell flat index)`.
    pub fn fill<T>(&mut self, g: &Grid<T>, mut colour: impl FnMut(&T) -> Rgb) {
        for r in 0..self.height {
            for c in 0..self.width {
                let (i, j) = self.cell_at(c, r);
                let rgb = colour(&g.data()[self.flat(g, i, j)]);
                let k = (r * self.width + c) * 3;
                self.rgb[k..k + 3].copy_from_slice(&rgb);
            }
        }
    }

    /// W as the paper draws it: gray from black (0) to white (1).
    pub fn gray(&mut self, g: &Grid<f64>, max: f64) {
        let max = if max > 0.0 { max } else { 1.0 };
        self.fill(g, |&v| {
            let l = (v / max).clamp(0.0, 1.0) * 255.0;
            [l as u8; 3]
        });
    }

    /// A map in colour (viridis), unreachable cells black, normalised by the 98th percentile
    /// of the slice's finite values (the few cells that hug the walls, where D is huge,
    /// would otherwise flatten the rest); returns that value.
    pub fn colour(&mut self, g: &Grid<f64>) -> f64 {
        let max = self.slice_quantile(g, 0.98);
        let max = if max > 0.0 { max } else { 1.0 };
        self.fill(g, |&v| {
            if v.is_finite() {
                viridis(v / max)
            } else {
                BLOCKED
            }
        });
        max
    }

    /// The `q`-quantile of the finite values on the slice (0 if there are none).
    fn slice_quantile(&self, g: &Grid<f64>, q: f64) -> f64 {
        let mut values: Vec<f64> = Vec::with_capacity(self.nx * self.ny);
        for j in 0..self.ny {
            for i in 0..self.nx {
                let v = g.data()[self.flat(g, i, j)];
                if v.is_finite() {
                    values.push(v);
                }
            }
        }
        if values.is_empty() {
            return 0.0;
        }
        let k = ((values.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
        let (_, v, _) = values.select_nth_unstable_by(k, f64::total_cmp);
        *v
    }

    /// Level lines of `g` every `step`: pixels where the level differs from the pixel to the
    /// right or below.
    pub fn level_lines(&mut self, g: &Grid<f64>, step: f64, colour: Rgb, alpha: f64) {
        if step.is_nan() || step <= 0.0 {
            return;
        }
        let level = |s: &Canvas, c: usize, r: usize| {
            let (i, j) = s.cell_at(c, r);
            let v = g.data()[s.flat(g, i, j)];
            v.is_finite().then(|| (v / step).floor() as i64)
        };
        for r in 0..self.height {
            for c in 0..self.width {
                let Some(here) = level(self, c, r) else {
                    continue;
                };
                let right = (c + 1 < self.width)
                    .then(|| level(self, c + 1, r))
                    .flatten();
                let below = (r + 1 < self.height)
                    .then(|| level(self, c, r + 1))
                    .flatten();
                if right.is_some_and(|v| v != here) || below.is_some_and(|v| v != here) {
                    self.put(c as i64, r as i64, colour, alpha);
                }
            }
        }
    }

    /// Marks the cells where `mask` is true with `colour`.
    pub fn mask(&mut self, mask: &Grid<bool>, colour: Rgb, alpha: f64) {
        for r in 0..self.height {
            for c in 0..self.width {
                let (i, j) = self.cell_at(c, r);
                if mask.data()[self.flat(mask, i, j)] {
                    self.put(c as i64, r as i64, colour, alpha);
                }
            }
        }
    }

    /// A line `width` pixels wide (a square brush stepped along the segment).
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), colour: Rgb, width: f64, alpha: f64) {
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        let half = (width / 2.0).max(0.5);
        let mut last = (i64::MIN, i64::MIN);
        for k in 0..=steps {
            let t = k as f64 / steps as f64;
            let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            let centre = (x.floor() as i64, y.floor() as i64);
            if centre == last {
                continue;
            }
            last = centre;
            let r = (half - 0.5).ceil() as i64;
            for dy in -r..=r {
                for dx in -r..=r {
                    self.put(centre.0 + dx, centre.1 + dy, colour, alpha);
                }
            }
        }
    }

    /// A polyline through points of the space.
    pub fn polyline<'a>(
        &mut self,
        points: impl Iterator<Item = &'a [f64]>,
        colour: Rgb,
        width: f64,
        alpha: f64,
    ) {
        let mut prev: Option<(f64, f64)> = None;
        for p in points {
            let q = self.to_pixel(p);
            if let Some(a) = prev {
                self.line(a, q, colour, width, alpha);
            }
            prev = Some(q);
        }
    }

    /// A disc with a black outline at a point of the space.
    pub fn marker(&mut self, x: &[f64], colour: Rgb, radius: f64) {
        let (u, v) = self.to_pixel(x);
        let r = radius + 1.5;
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                let (px, py) = (u.floor() as i64 + dx, v.floor() as i64 + dy);
                let d = ((px as f64 + 0.5 - u).powi(2) + (py as f64 + 0.5 - v).powi(2)).sqrt();
                if d <= radius {
                    self.put(px, py, colour, 1.0);
                } else if d <= r {
                    self.put(px, py, [0, 0, 0], 1.0);
                }
            }
        }
    }

    /// Writes the canvas as an 8-bit RGB PNG (through the output policy: only a missing or
    /// regular file is replaced, and it appears whole or not at all).
    pub fn save(&self, path: &Path) -> Result<(), PictureError> {
        let mut set = fileio::OutputSet::new([]);
        set.write(path, |w| self.encode(w))
            .and_then(|()| set.commit().map(|_| ()))
            .map_err(|e| PictureError {
                path: path.to_path_buf(),
                message: e.to_string(),
            })
    }

    /// Encodes the canvas as an 8-bit RGB PNG into `out`.
    pub fn encode(&self, out: &mut impl std::io::Write) -> std::io::Result<()> {
        let mut enc = png::Encoder::new(out, self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(std::io::Error::other)?;
        writer
            .write_image_data(&self.rgb)
            .map_err(std::io::Error::other)?;
        writer.finish().map_err(std::io::Error::other)
    }

    /// The colour at a pixel (for tests).
    pub fn pixel(&self, c: usize, r: usize) -> Rgb {
        let k = (r * self.width + c) * 3;
        [self.rgb[k], self.rgb[k + 1], self.rgb[k + 2]]
    }
}

/// The viridis colour map at `t` in [0, 1] (ten control colours, linear in between).
pub fn viridis(t: f64) -> Rgb {
    const C: [Rgb; 10] = [
        [68, 1, 84],
        [72, 40, 120],
        [62, 74, 137],
        [49, 104, 142],
        [38, 130, 142],
        [31, 158, 137],
        [53, 183, 121],
        [109, 205, 89],
        [180, 222, 44],
        [253, 231, 37],
    ];
    let u = t.clamp(0.0, 1.0) * 9.0;
    let i = (u.floor() as usize).min(8);
    let f = u - i as f64;
    let mut out = [0; 3];
    for ch in 0..3 {
        let (a, b) = (f64::from(C[i][ch]), f64::from(C[i + 1][ch]));
        out[ch] = (a + f * (b - a)).round() as u8;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn space(n: usize) -> Space {
        Space::new(
            &["x".to_string(), "z".to_string()],
            &[0.0, 0.0],
            &[1.0, 1.0],
            &[1.0 / n as f64],
        )
        .unwrap()
    }

    #[test]
    fn small_grids_are_enlarged_and_axis_1_points_up() {
        let s = space(100);
        let mut g = s.grid(0.0).unwrap();
        // Bottom-left cell is white.
        g.data_mut()[0] = 1.0;
        let mut c = Canvas::new(&s, &[0, 0]);
        assert_eq!((c.width, c.height), (400, 400));
        c.gray(&g, 1.0);
        assert_eq!(c.pixel(0, 399), [255; 3]);
        assert_eq!(c.pixel(4, 399), [0; 3]);
        assert_eq!(c.pixel(0, 0), [0; 3]);
        let (u, v) = c.to_pixel(&[0.5, 0.75]);
        assert!((u - 200.0).abs() < 1e-9 && (v - 100.0).abs() < 1e-9);
    }

    #[test]
    fn large_grids_are_shrunk() {
        let s = space(2000);
        let c = Canvas::new(&s, &[0, 0]);
        assert_eq!((c.width, c.height), (1000, 1000));
    }

    #[test]
    fn viridis_ends() {
        assert_eq!(viridis(0.0), [68, 1, 84]);
        assert_eq!(viridis(1.0), [253, 231, 37]);
        assert_eq!(viridis(2.0), [253, 231, 37]);
    }

    #[test]
    fn pngs_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let s = space(10);
        let mut c = Canvas::new(&s, &[0, 0]);
        c.marker(&[0.5, 0.5], GOAL, 5.0);
        let p = dir.path().join("x.png");
        c.save(&p).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(c.pixel(200, 200), GOAL);
    }
}
