//! The lines of a C-order array along one axis, split into groups for rayon's pool: what a
//! separable pass (a distance transform's axis, a Gaussian's, a dilation's scan) needs to
//! share its lines out between threads. Each line lies whole in one group and every group
//! is handed its lines' cells only, so the work done on a line, and its result, does not
//! depend on the number of threads; only which thread does it does.

/// A group of whole lines along one axis of an array of `n` cells along that axis.
#[derive(Debug)]
pub enum Lines<'a, T> {
    /// Lines along the last axis, back to back: cell `k` of line `l` is `data[l * n + k]`,
    /// whose flat index in the array is `offset + l * n + k`.
    Contiguous {
        /// Flat index of `data[0]`.
        offset: usize,
        /// Whole lines of `n` cells.
        data: &'a mut [T],
    },
    /// Neighbouring lines along a strided axis (the columns of a strip of one block of
    /// `n` rows): cell `k` of line `c` is `rows[k][c]`, whose flat index is
    /// `offset + k * stride + c`.
    Strip {
        /// Flat index of `rows[0][0]`.
        offset: usize,
        /// The axis's stride: the flat distance between `rows[k][c]` and `rows[k + 1][c]`.
        stride: usize,
        /// The `n` rows, each as wide as the strip.
        rows: Vec<&'a mut [T]>,
    },
}

impl<T> Lines<'_, T> {
    /// How many lines the group holds.
    pub fn count(&self) -> usize {
        match self {
            Lines::Contiguous { data, .. } => data.len(),
            Lines::Strip { rows, .. } => rows.first().map_or(0, |r| r.len()),
        }
    }
}

/// Groups enough for about this many per thread: lines differ in cost (a line with no
/// feature is quick), so a few groups a thread keep the threads busy to the end.
const GROUPS_PER_THREAD: usize = 4;

/// The lines of `data` (C order, `shape`) along `axis`, in groups for rayon's pool
/// (`rayon::current_num_threads()`, about 4 groups a thread where
/// the array has lines enough). Strided lines come in strips at least `min_width` lines
/// wide (a caller that treats lines in lanes passes its lane count). An empty array or an
/// axis out of range gives no group.
///
/// Along the last axis the groups are runs of whole lines (each [`Lines::Contiguous`]);
/// along another the array is blocks of `shape[axis]` rows of `stride` cells, a line being
/// a column of a block, and the groups are column strips of the blocks ([`Lines::Strip`]),
/// one a block when there are blocks enough.
pub fn groups<'a, T>(
    data: &'a mut [T],
    shape: &[usize],
    axis: usize,
    min_width: usize,
) -> Vec<Lines<'a, T>> {
    let len = data.len();
    if axis >= shape.len() || len == 0 || shape.iter().product::<usize>() != len {
        return Vec::new();
    }
    let n = shape[axis];
    let stride: usize = shape[axis + 1..].iter().product();
    let lines = len / n;
    let wanted = (rayon::current_num_threads() * GROUPS_PER_THREAD).max(1);
    if stride == 1 {
        let per = lines.div_ceil(wanted).max(1);
        return data
            .chunks_mut(per * n)
            .enumerate()
            .map(|(i, chunk)| Lines::Contiguous {
                offset: i * per * n,
                data: chunk,
            })
            .collect();
    }
    let blocks = lines / stride;
    let strips_per_block = wanted.div_ceil(blocks).max(1);
    let width = stride.div_ceil(strips_per_block).max(min_width.max(1));
    let strips = stride.div_ceil(width);
    let mut out = Vec::with_capacity(blocks * strips);
    for (b, block) in data.chunks_mut(n * stride).enumerate() {
        let first = out.len();
        for s in 0..strips {
            out.push(Lines::Strip {
                offset: b * n * stride + s * width,
                stride,
                rows: Vec::with_capacity(n),
            });
        }
        for row in block.chunks_mut(stride) {
            for (s, part) in row.chunks_mut(width).enumerate() {
                if let Some(Lines::Strip { rows, .. }) = out.get_mut(first + s) {
                    rows.push(part);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every cell is in exactly one group, at the flat index the group says.
    #[test]
    fn groups_cover_every_cell_once_where_they_say() {
        for (shape, threads) in [
            (vec![7usize], 1usize),
            (vec![5, 9], 2),
            (vec![40, 3], 3),
            (vec![3, 4, 5], 2),
            (vec![2, 50, 7], 4),
            (vec![1, 1, 33], 2),
        ] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let len: usize = shape.iter().product();
            for axis in 0..shape.len() {
                for min_width in [1, 16] {
                    let mut data: Vec<usize> = (0..len).collect();
                    let mut seen = vec![0u32; len];
                    let n = shape[axis];
                    pool.install(|| {
                        for g in groups(&mut data, &shape, axis, min_width) {
                            match g {
                                Lines::Contiguous { offset, data } => {
                                    assert_eq!(data.len() % n, 0);
                                    for (i, v) in data.iter().enumerate() {
                                        assert_eq!(*v, offset + i);
                                        seen[*v] += 1;
                                    }
                                }
                                Lines::Strip {
                                    offset,
                                    stride,
                                    rows,
                                } => {
                                    assert_eq!(rows.len(), n);
                                    for (k, row) in rows.iter().enumerate() {
                                        for (c, v) in row.iter().enumerate() {
                                            assert_eq!(*v, offset + k * stride + c);
                                            seen[*v] += 1;
                                        }
                                    }
                                }
                            }
                        }
                    });
                    assert!(seen.iter().all(|&s| s == 1), "{shape:?} axis {axis}");
                }
            }
        }
        assert!(groups(&mut [0u8; 0], &[0], 0, 1).is_empty());
        assert!(groups(&mut [0u8; 4], &[2, 2], 2, 1).is_empty());
    }

    #[test]
    fn there_are_groups_for_every_thread() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let mut data = vec![0u8; 200 * 300];
        pool.install(|| {
            for axis in 0..2 {
                assert!(groups(&mut data, &[200, 300], axis, 16).len() >= 2 * GROUPS_PER_THREAD);
            }
        });
    }
}
