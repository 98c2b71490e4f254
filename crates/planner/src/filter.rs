//! Grid filters the learning steps need: separable Gaussian smoothing (step 6) and
//! axis-aligned sub-box copies and their inverse (the windows local waves and the area of
//! influence run on).

use fmm::Grid;

use crate::fm2::for_each_row;
use crate::space::MAX_DIM;

/// Smooths `g` in place with a Gaussian of standard deviation `sigma` (in the grid's length
/// unit), one axis after the other. The kernel is cut at 3 sigma and at the grid's extent;
/// at the border it is renormalised over the cells that exist, so a constant map stays
/// constant. Axes whose sigma is under a thousandth of a cell are left alone.
pub fn gaussian(g: &mut Grid<f64>, sigma: f64) {
    if sigma.is_nan() || sigma <= 0.0 {
        return;
    }
    let shape = g.shape().to_vec();
    let strides = g.strides().to_vec();
    let cells = g.cell().to_vec();
    let nmax = shape.iter().copied().max().unwrap_or(0);
    let mut line = vec![0.0; nmax];
    let mut out = vec![0.0; nmax];
    let len = g.len();
    let data = g.data_mut();
    for axis in 0..shape.len() {
        let s = sigma / cells[axis];
        if s < 1e-3 {
            continue;
        }
        let (n, st) = (shape[axis], strides[axis]);
        // Cut at 3 sigma and at the grid's extent: no cell is further than n - 1 cells
        // away, so a sigma of any size costs at most a kernel as long as the axis (computed
        // in f64 first, so a huge sigma never reaches an allocation).
        let r = (3.0 * s).ceil().min(n.saturating_sub(1) as f64) as usize;
        let kernel: Vec<f64> = (0..=r)
            .map(|i| (-((i as f64) * (i as f64)) / (2.0 * s * s)).exp())
            .collect();
        for start in (0..len).step_by(n * st).flat_map(|b| b..b + st) {
            for k in 0..n {
                line[k] = data[start + k * st];
            }
            for (i, o) in out[..n].iter_mut().enumerate() {
                let lo = i.saturating_sub(r);
                let hi = (i + r).min(n - 1);
                let (mut acc, mut wsum) = (0.0, 0.0);
                for (j, &v) in line[lo..=hi].iter().enumerate() {
                    let w = kernel[(lo + j).abs_diff(i)];
                    acc += w * v;
                    wsum += w;
                }
                *o = acc / wsum;
            }
            for k in 0..n {
                data[start + k * st] = out[k];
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

/// Writes `part` into the cells `lo..lo + part.shape()` of `g` (the inverse of [`sub_box`]).
pub fn paste<T: Copy>(g: &mut Grid<T>, lo: &[usize], part: &Grid<T>) {
    let n = g.ndim();
    let row = part.shape()[n - 1];
    let strides = g.strides().to_vec();
    let dst = g.data_mut();
    let mut chunks = part.data().chunks_exact(row);
    for_each_row(part.shape(), |prefix: &[usize; MAX_DIM]| {
        let d: usize = (0..n - 1)
            .map(|a| (prefix[a] + lo[a]) * strides[a])
            .sum::<usize>()
            + lo[n - 1];
        if let Some(src) = chunks.next() {
            dst[d..d + row].copy_from_slice(src);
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
    }
}
