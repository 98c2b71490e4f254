//! Grid filters the learning steps need: separable Gaussian smoothing (step 6) and
//! axis-aligned sub-box copies and their inverse (the windows local waves and the area of
//! influence run on).

use fmm::Grid;
use fmm::lines::Lines;
use rayon::prelude::*;

use crate::fm2::for_each_row;
use crate::space::MAX_DIM;

/// Smooths `g` in place with a Gaussian of standard deviation `sigma` (in the grid's length
/// unit), one axis after the other. The kernel is cut at 3 sigma and at the grid's extent;
/// at the border it is renormalised over the cells that exist, so a constant map stays
/// constant. Axes whose sigma is under a thousandth of a cell are left alone. Each axis's
/// lines are shared out over rayon's pool ([`fmm::lines::groups`]); a line's sums are the
/// same on any number of threads, so is the result.
pub fn gaussian(g: &mut Grid<f64>, sigma: f64) {
    if sigma.is_nan() || sigma <= 0.0 {
        return;
    }
    let shape = g.shape().to_vec();
    let cells = g.cell().to_vec();
    let data = g.data_mut();
    for axis in 0..shape.len() {
        let s = sigma / cells[axis];
        if s < 1e-3 {
            continue;
        }
        let n = shape[axis];
        // Cut at 3 sigma and at the grid's extent: no cell is further than n - 1 cells
        // away, so a sigma of any size costs at most a kernel as long as the axis (computed
        // in f64 first, so a huge sigma never reaches an allocation).
        let r = (3.0 * s).ceil().min(n.saturating_sub(1) as f64) as usize;
        let kernel: Vec<f64> = (0..=r)
            .map(|i| (-((i as f64) * (i as f64)) / (2.0 * s * s)).exp())
            .collect();
        let kernel = Kernel::new(kernel);
        fmm::lines::groups(data, &shape, axis, LANES)
            .into_par_iter()
            .for_each_init(
                || Lanes::new(n),
                |lanes, group| match group {
                    Lines::Contiguous { data, .. } => {
                        for set in data.chunks_mut(n * LANES) {
                            for (l, line) in set.chunks(n).enumerate() {
                                for (k, &v) in line.iter().enumerate() {
                                    lanes.buf[k * LANES + l] = v;
                                }
                            }
                            lanes.smooth(&kernel);
                            for (l, line) in set.chunks_mut(n).enumerate() {
                                for (k, o) in line.iter_mut().enumerate() {
                                    *o = lanes.out[k * LANES + l];
                                }
                            }
                        }
                    }
                    Lines::Strip { mut rows, .. } => {
                        let width = rows.first().map_or(0, |r| r.len());
                        for c in (0..width).step_by(LANES) {
                            let w = LANES.min(width - c);
                            for (k, row) in rows.iter().enumerate() {
                                lanes.buf[k * LANES..k * LANES + w].copy_from_slice(&row[c..c + w]);
                            }
                            lanes.smooth(&kernel);
                            for (k, row) in rows.iter_mut().enumerate() {
                                row[c..c + w].copy_from_slice(&lanes.out[k * LANES..k * LANES + w]);
                            }
                        }
                    }
                },
            );
    }
}

/// Lines smoothed together: their cells side by side, so that the sums of [`gaussian`] run
/// in independent lanes (one cell's sum is a chain of dependent additions) and a strided
/// axis is read a run of neighbouring cells at a time instead of one cell a cache line.
const LANES: usize = 16;

/// The half kernel of [`gaussian`] (`r + 1` weights) and the weights' sum away from the
/// ends, where it is the same for every cell.
struct Kernel {
    half: Vec<f64>,
    inner: f64,
}

impl Kernel {
    fn new(half: Vec<f64>) -> Kernel {
        let r = half.len() - 1;
        let inner = (0..=2 * r).map(|j| half[j.abs_diff(r)]).sum();
        Kernel { half, inner }
    }
}

/// [`LANES`] lines of `n` cells side by side (`buf[k * LANES + l]` is cell `k` of line `l`)
/// and their smoothed values, one thread's.
struct Lanes {
    n: usize,
    buf: Vec<f64>,
    out: Vec<f64>,
}

impl Lanes {
    fn new(n: usize) -> Lanes {
        Lanes {
            n,
            buf: vec![0.0; n * LANES],
            out: vec![0.0; n * LANES],
        }
    }

    /// Smooths the lanes of `buf` into `out`, renormalised over the cells that exist. Each
    /// cell's sums (values and weights) add the same terms in the same order as one line at
    /// a time would (ascending cell), so the result does not depend on how lines are
    /// grouped.
    fn smooth(&mut self, kernel: &Kernel) {
        let (n, k) = (self.n, &kernel.half);
        let r = k.len() - 1;
        for i in 0..n {
            let lo = i.saturating_sub(r);
            let hi = (i + r).min(n - 1);
            let wsum = if i >= r && i + r < n {
                kernel.inner
            } else {
                (lo..=hi).map(|j| k[j.abs_diff(i)]).sum()
            };
            let mut acc = [0.0; LANES];
            for j in lo..=hi {
                let wj = k[j.abs_diff(i)];
                let row = &self.buf[j * LANES..(j + 1) * LANES];
                for (a, &v) in acc.iter_mut().zip(row) {
                    *a += wj * v;
                }
            }
            for (o, a) in self.out[i * LANES..(i + 1) * LANES].iter_mut().zip(acc) {
                *o = a / wsum;
            }
        }
    }
}

/// A copy of the cells `lo..hi` (exclusive) of `g`.
pub fn sub_box<T: Copy>(
    g: &Grid<T>,
    lo: &[usize],
    hi: &[usize],
) -> Result<Grid<T>, fmm::GridError> {
    let n = g.ndim();
    let shape: Vec<usize> = (0..n).map(|a| hi[a] - lo[a]).collect();
    let row = shape[n - 1];
    let mut data = Vec::with_capacity(shape.iter().product());
    let strides = g.strides().to_vec();
    let src = g.data();
    for_each_row(&shape, |prefix: &[usize; MAX_DIM]| {
        let s: usize = (0..n - 1)
            .map(|a| (prefix[a] + lo[a]) * strides[a])
            .sum::<usize>()
            + lo[n - 1];
        data.extend_from_slice(&src[s..s + row]);
    });
    Grid::from_vec(&shape, g.cell(), data)
}

/// Writes `part` into the cells `lo..lo + part.shape()` of `g` (the inverse of [`sub_box`]),
/// rows on rayon's pool.
pub fn paste<T: Copy + Send + Sync>(g: &mut Grid<T>, lo: &[usize], part: &Grid<T>) {
    let n = g.ndim();
    let row = part.shape()[n - 1];
    let src = part.data();
    let shape = g.shape().to_vec();
    for_box_rows(g.data_mut(), &shape, lo, part.shape(), |k, dst| {
        dst.copy_from_slice(&src[k * row..(k + 1) * row]);
    });
}

/// Calls `f(k, cells)`, on rayon's pool, for each row `k` (in C order) of the box of shape
/// `size` at `lo` in `data` (C order, `shape`), `cells` the box's cells of that row. Each
/// row is one call whatever the thread count, so what `f` does to it does not depend on it.
pub(crate) fn for_box_rows<T: Send>(
    data: &mut [T],
    shape: &[usize],
    lo: &[usize],
    size: &[usize],
    f: impl Fn(usize, &mut [T]) + Sync,
) {
    let n = shape.len();
    let Some(&full) = shape.last() else {
        return;
    };
    if full == 0 || size.len() != n || lo.len() != n {
        return;
    }
    let (c0, c1) = (lo[n - 1], lo[n - 1] + size[n - 1]);
    data.par_chunks_mut(full)
        .enumerate()
        .for_each(|(r, cells)| {
            // The row's index along each axis but the last, from the last but one up; and its
            // index among the box's rows.
            let (mut rest, mut k, mut scale) = (r, 0, 1);
            for a in (0..n - 1).rev() {
                let i = rest % shape[a];
                rest /= shape[a];
                if i < lo[a] || i >= lo[a] + size[a] {
                    return;
                }
                k += (i - lo[a]) * scale;
                scale *= size[a];
            }
            if let Some(cells) = cells.get_mut(c0..c1) {
                f(k, cells);
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_keeps_constants_and_mass_of_a_spike() {
        let mut g = Grid::new(&[5, 7], &[1.0], 2.0).unwrap();
        gaussian(&mut g, 1.5);
        assert!(g.data().iter().all(|v| (v - 2.0).abs() < 1e-12));
        let mut g = Grid::new(&[41], &[0.5], 0.0).unwrap();
        g.data_mut()[20] = 1.0;
        gaussian(&mut g, 1.0); // 2 cells
        let sum: f64 = g.data().iter().sum();
        assert!((sum - 1.0).abs() < 1e-12);
        // Peak of a sampled Gaussian of sigma 2 cells, normalised over +-6 cells.
        let k: Vec<f64> = (-6i32..=6).map(|i| (-(i * i) as f64 / 8.0).exp()).collect();
        let peak = 1.0 / k.iter().sum::<f64>();
        assert!((g.data()[20] - peak).abs() < 1e-12);
        assert!((g.data()[22] - peak * (-0.5f64).exp()).abs() < 1e-12);
    }

    /// The filter one line at a time, as it was written first: the reference the grouped
    /// lines must equal bit for bit.
    fn gaussian_line_by_line(g: &mut Grid<f64>, sigma: f64) {
        let shape = g.shape().to_vec();
        let strides = g.strides().to_vec();
        let cells = g.cell().to_vec();
        let len = g.len();
        let data = g.data_mut();
        for axis in 0..shape.len() {
            let s = sigma / cells[axis];
            let (n, st) = (shape[axis], strides[axis]);
            let r = (3.0 * s).ceil().min(n.saturating_sub(1) as f64) as usize;
            let kernel: Vec<f64> = (0..=r)
                .map(|i| (-((i as f64) * (i as f64)) / (2.0 * s * s)).exp())
                .collect();
            for start in (0..len).step_by(n * st).flat_map(|b| b..b + st) {
                let line: Vec<f64> = (0..n).map(|k| data[start + k * st]).collect();
                for i in 0..n {
                    let lo = i.saturating_sub(r);
                    let hi = (i + r).min(n - 1);
                    let (mut acc, mut wsum) = (0.0, 0.0);
                    for (j, &v) in line[lo..=hi].iter().enumerate() {
                        let w = kernel[(lo + j).abs_diff(i)];
                        acc += w * v;
                        wsum += w;
                    }
                    data[start + i * st] = acc / wsum;
                }
            }
        }
    }

    #[test]
    fn grouped_lines_equal_one_line_at_a_time_bit_for_bit() {
        // Line counts that are and are not multiples of the group, kernels shorter and
        // longer than the axes, uneven cells.
        for (shape, cell, sigma) in [
            (vec![37usize], vec![0.1], 0.25),
            (vec![19, 23], vec![0.1, 0.05], 0.3),
            (vec![5, 40], vec![1.0, 0.2], 1.7),
            (vec![9, 17, 21], vec![0.02, 0.03, 0.01], 0.05),
        ] {
            let len: usize = shape.iter().product();
            let values: Vec<f64> = (0..len)
                .map(|i| ((i * 7919) % 1013) as f64 / 1013.0)
                .collect();
            let mut g = Grid::from_vec(&shape, &cell, values).unwrap();
            let mut want = g.clone();
            gaussian(&mut g, sigma);
            gaussian_line_by_line(&mut want, sigma);
            for (a, b) in g.data().iter().zip(want.data()) {
                assert_eq!(a.to_bits(), b.to_bits(), "{shape:?} sigma {sigma}");
            }
        }
    }

    #[test]
    fn the_lines_on_threads_equal_one_line_at_a_time_bit_for_bit() {
        // Grids with lines enough to be shared out, 1 to 3 threads (3 leaves a ragged
        // strip), a row count that is not a multiple of the lanes.
        let pools: Vec<rayon::ThreadPool> = [1, 2, 3]
            .iter()
            .map(|&t| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build()
                    .unwrap()
            })
            .collect();
        for (shape, cell, sigma) in [
            (vec![301usize, 203], vec![0.01, 0.02], 0.05),
            (vec![37, 41, 29], vec![0.02, 0.03, 0.01], 0.05),
        ] {
            let len: usize = shape.iter().product();
            let values: Vec<f64> = (0..len)
                .map(|i| ((i * 7919) % 1013) as f64 / 1013.0)
                .collect();
            let mut want = Grid::from_vec(&shape, &cell, values).unwrap();
            let g = want.clone();
            gaussian_line_by_line(&mut want, sigma);
            for pool in &pools {
                let mut got = g.clone();
                pool.install(|| gaussian(&mut got, sigma));
                for (a, b) in got.data().iter().zip(want.data()) {
                    assert_eq!(
                        a.to_bits(),
                        b.to_bits(),
                        "{shape:?}, {} threads",
                        pool.current_num_threads()
                    );
                }
            }
        }
    }

    #[test]
    fn a_huge_sigma_costs_no_more_than_the_grid() {
        // Before the kernel was cut at the grid: 1e300 overflowed a capacity (panic), 1e9
        // asked for 4.8 TB (abort), 1e5 took 475 MB for this 100 x 100 grid.
        for sigma in [1e5, 1e9, 1e300, f64::INFINITY] {
            let mut g = Grid::new(&[100, 100], &[0.01], 0.0).unwrap();
            g.data_mut()[0] = 1.0;
            gaussian(&mut g, sigma);
            // Flat: every cell holds the mean, up to the Gaussian's curvature over 1 m.
            let mean = 1.0 / 10_000.0;
            assert!(
                g.data().iter().all(|v| (v - mean).abs() < 1e-9),
                "sigma {sigma}"
            );
        }
    }

    #[test]
    fn sub_box_copies_the_right_cells() {
        let g = Grid::from_vec(&[3, 4], &[1.0], (0..12).collect::<Vec<_>>()).unwrap();
        let b = sub_box(&g, &[1, 1], &[3, 3]).unwrap();
        assert_eq!(b.shape(), &[2, 2]);
        assert_eq!(b.data(), &[5, 6, 9, 10]);
        let mut z = Grid::new(&[3, 4], &[1.0], 0).unwrap();
        paste(&mut z, &[1, 1], &b);
        assert_eq!(z.data(), &[0, 0, 0, 0, 0, 5, 6, 0, 0, 9, 10, 0]);
        // 3-D, on threads: a box's copy pasted back into zeros holds the box alone.
        let shape = [9, 31, 23];
        let len = shape.iter().product();
        let g = Grid::from_vec(&shape, &[1.0], (1..=len).collect::<Vec<usize>>()).unwrap();
        let (lo, hi) = ([2, 5, 3], [7, 30, 20]);
        let part = sub_box(&g, &lo, &hi).unwrap();
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut z = Grid::new(&shape, &[1.0], 0).unwrap();
            pool.install(|| paste(&mut z, &lo, &part));
            for (f, (&v, &want)) in z.data().iter().zip(g.data()).enumerate() {
                let idx = g.index_of(f);
                let inside = (0..3).all(|a| idx[a] >= lo[a] && idx[a] < hi[a]);
                assert_eq!(v, if inside { want } else { 0 }, "{idx:?}");
            }
        }
    }
}
