//! Exact Euclidean distance transform (Felzenszwalb and Huttenlocher, 2012): squared
//! distances by a lower envelope of parabolas, one axis after the other, with the cell size
//! of each axis.

use rayon::prelude::*;

use crate::lines::{Lines, groups};

/// Squared distance per cell in `f`, on input 0 at feature cells and infinity elsewhere;
/// transformed in place, axis by axis. `shape`, `strides` and `cell` describe the C-order
/// layout.
#[cfg(test)]
pub(crate) fn squared_edt(f: &mut [f64], shape: &[usize], strides: &[usize], cell: &[f64]) {
    transform(f, None, shape, strides, cell);
}

/// As [`squared_edt`], and `nearest[i]` becomes the flat index of the feature cell nearest to
/// cell `i` (on input: each feature cell's own index, `usize::MAX` elsewhere; it stays so
/// where there is no feature). Ties go to the feature the lower envelope keeps.
pub(crate) fn squared_edt_nearest(
    f: &mut [f64],
    nearest: &mut [usize],
    shape: &[usize],
    strides: &[usize],
    cell: &[f64],
) {
    transform(f, Some(nearest), shape, strides, cell);
}

/// [`squared_edt`] of a mask (`true` = feature cell), allocated here: the first axis's pass
/// is two scans of the grid in memory order (forward and backward along axis 0, keeping the
/// last feature's index per line) instead of the lower envelope over strided lines, then the
/// other axes as in [`squared_edt`].
///
/// Bit for bit the same values: on a line of zeros and infinities the envelope gives
/// `h0^2 d d` with `d` the cell count to the nearest feature (as f64, exact), which is what
/// the scans compute. Strided lines along axis 0 touch a new page at every cell (the 2-D
/// 2000 x 2000 grid's distance map: one TLB miss a cell, twice); the scans do not.
///
/// With `root` the values are the distances instead (the square root taken as the last
/// axis's pass writes them, not in a pass of its own).
///
/// Each axis's lines are shared out over rayon's pool ([`crate::lines::groups`]): the scans
/// by strips of columns, the envelopes by groups of lines; a line's work is the same on any
/// number of threads, so are the values.
pub(crate) fn squared_edt_of_mask(
    mask: &[bool],
    shape: &[usize],
    strides: &[usize],
    cell: &[f64],
    root: bool,
) -> Vec<f64> {
    let len = mask.len();
    let mut f: Vec<f64> = (0..len).into_par_iter().map(|_| f64::INFINITY).collect();
    if shape.is_empty() || strides.len() != shape.len() {
        return f;
    }
    let n0 = shape[0];
    let h2 = cell.first().map_or(1.0, |h| h * h);
    let last_root = root && shape.len() == 1;
    groups(&mut f, shape, 0, 1)
        .into_par_iter()
        .for_each(|g| match g {
            // One axis: the one line.
            Lines::Contiguous { offset, data } => {
                for (l, line) in data.chunks_mut(n0).enumerate() {
                    let m = &mask[offset + l * n0..offset + (l + 1) * n0];
                    let rows: Vec<&mut [f64]> = line.chunks_mut(1).collect();
                    scan_axis0(rows, |k| &m[k..k + 1], h2, last_root);
                }
            }
            Lines::Strip {
                offset,
                stride,
                rows,
            } => {
                let w = rows.first().map_or(0, |r| r.len());
                let at = |k: usize| &mask[offset + k * stride..offset + k * stride + w];
                scan_axis0(rows, at, h2, last_root);
            }
        });
    for axis in 1..shape.len() {
        let h2 = cell.get(axis).map_or(1.0, |h| h * h);
        envelope_pass(&mut f, shape, axis, h2, root && axis + 1 == shape.len());
    }
    f
}

/// Axis 0 of [`squared_edt_of_mask`] on `rows` (the strip's rows in order, `mask_row(k)` the
/// mask's cells of row `k`): forward, the count to the last feature at or before each cell
/// along axis 0; backward, the nearer of that and the next feature after it, squared and
/// scaled by `h2` (its root with `root`).
fn scan_axis0<'m>(
    mut rows: Vec<&mut [f64]>,
    mask_row: impl Fn(usize) -> &'m [bool],
    h2: f64,
    root: bool,
) {
    const NONE: usize = usize::MAX;
    let w = rows.first().map_or(0, |r| r.len());
    let mut last = vec![NONE; w];
    for (i, out) in rows.iter_mut().enumerate() {
        let row = mask_row(i);
        for ((o, &m), l) in out.iter_mut().zip(row).zip(last.iter_mut()) {
            if m {
                *l = i;
            }
            if *l != NONE {
                *o = (i - *l) as f64;
            }
        }
    }
    last.fill(NONE);
    for (i, out) in rows.iter_mut().enumerate().rev() {
        let row = mask_row(i);
        for ((o, &m), l) in out.iter_mut().zip(row).zip(last.iter_mut()) {
            if m {
                *l = i;
            }
            if *l != NONE {
                *o = o.min((*l - i) as f64);
            }
            if o.is_finite() {
                *o = h2 * *o * *o;
            }
            if root {
                *o = o.sqrt();
            }
        }
    }
}

/// The lower envelope along `axis` of every line of `f` (C order, `shape`), on rayon's pool;
/// with `root` the square roots are written.
fn envelope_pass(f: &mut [f64], shape: &[usize], axis: usize, h2: f64, root: bool) {
    let n = shape[axis];
    let finish = |v: f64| if root { v.sqrt() } else { v };
    groups(f, shape, axis, 1).into_par_iter().for_each_init(
        || Scratch::new(n),
        |s, g| match g {
            Lines::Contiguous { data, .. } => {
                for line in data.chunks_mut(n) {
                    s.line[..n].copy_from_slice(line);
                    s.envelope(n, h2);
                    for (o, &v) in line.iter_mut().zip(&s.out[..n]) {
                        *o = finish(v);
                    }
                }
            }
            Lines::Strip { mut rows, .. } => {
                let w = rows.first().map_or(0, |r| r.len());
                for c in 0..w {
                    for (l, row) in s.line.iter_mut().zip(&rows) {
                        *l = row[c];
                    }
                    s.envelope(n, h2);
                    for (row, &v) in rows.iter_mut().zip(&s.out[..n]) {
                        row[c] = finish(v);
                    }
                }
            }
        },
    );
}

/// One thread's buffers for [`envelope`] on lines of up to `n` cells.
struct Scratch {
    line: Vec<f64>,
    out: Vec<f64>,
    arg: Vec<usize>,
    v: Vec<usize>,
    z: Vec<f64>,
}

impl Scratch {
    fn new(n: usize) -> Scratch {
        Scratch {
            line: vec![0.0; n],
            out: vec![0.0; n],
            arg: vec![0; n],
            v: vec![0; n],
            z: vec![0.0; n + 1],
        }
    }

    /// [`envelope`] of `line[..n]` into `out[..n]`.
    fn envelope(&mut self, n: usize, h2: f64) {
        envelope(
            &self.line[..n],
            h2,
            &mut self.out[..n],
            &mut self.arg[..n],
            &mut self.v,
            &mut self.z,
        );
    }
}

/// The serial transform along every axis (the reference of the tests, and [`squared_edt_nearest`]'s).
fn transform(
    f: &mut [f64],
    mut nearest: Option<&mut [usize]>,
    shape: &[usize],
    strides: &[usize],
    cell: &[f64],
) {
    let nmax = shape.iter().copied().max().unwrap_or(0);
    let mut line = vec![0.0; nmax];
    let mut out = vec![0.0; nmax];
    let mut arg = vec![0usize; nmax];
    let mut feat = vec![0usize; nmax];
    let mut v = vec![0usize; nmax];
    let mut z = vec![0.0; nmax + 1];
    let len = f.len();
    for axis in 0..shape.len() {
        let n = shape[axis];
        let s = strides[axis];
        let h2 = cell[axis] * cell[axis];
        // Lines along `axis` start at the flat indices whose `axis` coordinate is 0: blocks
        // of `n * s` cells, each holding `s` line starts.
        for start in (0..len).step_by(n * s).flat_map(|b| b..b + s) {
            for k in 0..n {
                line[k] = f[start + k * s];
            }
            envelope(&line[..n], h2, &mut out[..n], &mut arg[..n], &mut v, &mut z);
            for k in 0..n {
                f[start + k * s] = out[k];
            }
            if let Some(near) = nearest.as_deref_mut() {
                for k in 0..n {
                    feat[k] = near[start + k * s];
                }
                for k in 0..n {
                    near[start + k * s] = feat[arg[k]];
                }
            }
        }
    }
}

/// One-dimensional transform: `out[q] = min_p (h2 (q - p)^2 + g[p])`, `arg[q]` the `p`.
///
/// Infinite `g[p]` (no feature on this line yet) are left out of the envelope; a line with
/// none at all stays infinite.
fn envelope(
    g: &[f64],
    h2: f64,
    out: &mut [f64],
    arg: &mut [usize],
    v: &mut [usize],
    z: &mut [f64],
) {
    // Intersection abscissa (in cells) of the parabolas rooted at p and q > p.
    let cross = |p: usize, q: usize| -> f64 {
        let (pf, qf) = (p as f64, q as f64);
        ((g[q] / h2 + qf * qf) - (g[p] / h2 + pf * pf)) / (2.0 * (qf - pf))
    };
    let mut k: usize = 0;
    let mut any = false;
    for (q, &gq) in g.iter().enumerate() {
        if gq == f64::INFINITY {
            continue;
        }
        if !any {
            any = true;
            v[0] = q;
            z[0] = f64::NEG_INFINITY;
            z[1] = f64::INFINITY;
            continue;
        }
        let mut s = cross(v[k], q);
        while s <= z[k] {
            // k > 0 here: z[0] is minus infinity.
            k -= 1;
            s = cross(v[k], q);
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    if !any {
        out.fill(f64::INFINITY);
        for (q, a) in arg.iter_mut().enumerate() {
            *a = q;
        }
        return;
    }
    let mut k = 0;
    for (q, (o, a)) in out.iter_mut().zip(arg.iter_mut()).enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let d = q as f64 - v[k] as f64;
        *o = h2 * d * d + g[v[k]];
        *a = v[k];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(features: &[(usize, usize)], r: usize, c: usize, h: [f64; 2]) -> f64 {
        features
            .iter()
            .map(|&(fr, fc)| {
                let dr = (r as f64 - fr as f64) * h[0];
                let dc = (c as f64 - fc as f64) * h[1];
                dr * dr + dc * dc
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn matches_brute_force_with_anisotropic_cells() {
        let (nr, nc) = (13, 17);
        let h = [0.7, 0.3];
        let features = [(0, 0), (5, 9), (12, 3), (7, 16), (6, 9)];
        let mut f = vec![f64::INFINITY; nr * nc];
        for &(r, c) in &features {
            f[r * nc + c] = 0.0;
        }
        squared_edt(&mut f, &[nr, nc], &[nc, 1], &h);
        for r in 0..nr {
            for c in 0..nc {
                let want = brute(&features, r, c, h);
                let got = f[r * nc + c];
                assert!((got - want).abs() < 1e-9, "({r},{c}) {got} {want}");
            }
        }
    }

    #[test]
    fn nearest_names_a_feature_at_the_distance() {
        let (nr, nc) = (13, 17);
        let h = [0.7, 0.3];
        let features = [(0, 0), (5, 9), (12, 3), (7, 16), (6, 9)];
        let mut f = vec![f64::INFINITY; nr * nc];
        let mut near = vec![usize::MAX; nr * nc];
        for &(r, c) in &features {
            f[r * nc + c] = 0.0;
            near[r * nc + c] = r * nc + c;
        }
        squared_edt_nearest(&mut f, &mut near, &[nr, nc], &[nc, 1], &h);
        for r in 0..nr {
            for c in 0..nc {
                let i = r * nc + c;
                let (fr, fc) = (near[i] / nc, near[i] % nc);
                assert!(features.contains(&(fr, fc)), "({r},{c}) -> {}", near[i]);
                let to = brute(&[(fr, fc)], r, c, h);
                assert!((to - f[i]).abs() < 1e-9, "({r},{c}) {to} {}", f[i]);
            }
        }
    }

    #[test]
    fn the_mask_transform_equals_the_envelope_bit_for_bit() {
        // 1 to 4 axes, uneven cells, sparse and dense features, none at all, a feature
        // only at the ends of axis 0.
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as usize
        };
        let cases: [(&[usize], &[f64]); 5] = [
            (&[17], &[0.3]),
            (&[13, 9], &[0.7, 0.3]),
            (&[1, 12], &[0.25, 0.5]),
            (&[6, 7, 5], &[0.1, 0.2, 0.15]),
            (&[4, 3, 5, 6], &[1.0, 0.5, 2.0, 0.25]),
        ];
        for (shape, cell) in cases {
            let len: usize = shape.iter().product();
            let mut strides = vec![1; shape.len()];
            for a in (0..shape.len() - 1).rev() {
                strides[a] = strides[a + 1] * shape[a + 1];
            }
            for density in [0, 1, 5, 50, 100] {
                let mask: Vec<bool> = (0..len).map(|_| next() % 100 < density).collect();
                let mut want: Vec<f64> = mask
                    .iter()
                    .map(|&m| if m { 0.0 } else { f64::INFINITY })
                    .collect();
                squared_edt(&mut want, shape, &strides, cell);
                let got = squared_edt_of_mask(&mask, shape, &strides, cell, false);
                let roots = squared_edt_of_mask(&mask, shape, &strides, cell, true);
                for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                    assert_eq!(g.to_bits(), w.to_bits(), "{shape:?} {density}% cell {i}");
                    assert_eq!(roots[i].to_bits(), w.sqrt().to_bits(), "{shape:?} cell {i}");
                }
            }
        }
    }

    #[test]
    fn the_mask_transform_on_threads_equals_the_serial_envelope_bit_for_bit() {
        // Grids with lines enough to be shared out; 1, 2 and 3 threads split them
        // differently (3 leaves a ragged last strip).
        let pools: Vec<rayon::ThreadPool> = [1, 2, 3]
            .iter()
            .map(|&t| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build()
                    .unwrap()
            })
            .collect();
        let cases: [(&[usize], &[f64]); 4] = [
            (&[1000], &[0.3]),
            (&[301, 257], &[0.7, 0.3]),
            (&[37, 41, 29], &[0.1, 0.2, 0.15]),
            (&[3, 200, 5, 17], &[1.0, 0.5, 2.0, 0.25]),
        ];
        let mut seed = 11u64;
        for (shape, cell) in cases {
            let len: usize = shape.iter().product();
            let mut strides = vec![1; shape.len()];
            for a in (0..shape.len() - 1).rev() {
                strides[a] = strides[a + 1] * shape[a + 1];
            }
            for density in [0, 1, 20] {
                let mask: Vec<bool> = (0..len)
                    .map(|_| {
                        seed = seed
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        ((seed >> 33) % 1000) < density
                    })
                    .collect();
                let mut want: Vec<f64> = mask
                    .iter()
                    .map(|&m| if m { 0.0 } else { f64::INFINITY })
                    .collect();
                squared_edt(&mut want, shape, &strides, cell);
                for pool in &pools {
                    let got =
                        pool.install(|| squared_edt_of_mask(&mask, shape, &strides, cell, true));
                    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                        assert_eq!(
                            g.to_bits(),
                            w.sqrt().to_bits(),
                            "{shape:?} {density} per mille, {} threads, cell {i}",
                            pool.current_num_threads()
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn no_feature_stays_infinite() {
        let mut f = vec![f64::INFINITY; 12];
        squared_edt(&mut f, &[3, 4], &[4, 1], &[1.0, 1.0]);
        assert!(f.iter().all(|v| *v == f64::INFINITY));
    }
}
