//! The start of a second-order solve: exact times in a small ball around each point source.
//!
//! The solution of a point source is a cone, singular at its tip, and a second-order scheme
//! started from the source cell alone makes a first-order error in the first rings that then
//! travels with the wave (0.33 cells, whatever the grid size). Setting the cells within
//! [`BALL_RADIUS`] cells to the straight-line time, as the textbook treatments of point
//! sources do, removes that error at its root: at 2000x2000 the error from 3 cells out falls
//! from max 0.32 / mean 0.19 to max 0.19 / mean 0.10 cells.

use crate::stencil::{BLOCKED, SOURCE, Speed, Stencil};

/// Radius of the exactly started ball, in cells (index space).
pub(crate) const BALL_RADIUS: usize = 3;

/// Most offsets the start may scan, over all sources.
pub(crate) const MAX_BALL_SCAN: usize = 4_000_000;

/// Largest relative spread of the slowness inside a ball for the straight-line start to
/// hold: beyond it rays bend, and the trapezoid times could even put a cell below its
/// neighbour nearer the source (a local minimum). Below it they cannot: one step towards
/// the source saves at least `h / sqrt(D)` of path, more than a 5 % slowness change over
/// `BALL_RADIUS` cells costs.
pub(crate) const MAX_SLOWNESS_SPREAD: f64 = 0.05;

/// Above this many sources no ball is set: the check that no other source could reach a
/// ball first is quadratic, and many sources are lines or regions (no cone tip to fix).
pub(crate) const MAX_BALL_SOURCES: usize = 64;

/// Fixes the cells within [`BALL_RADIUS`] of each point source to `time + r * slowness`
/// (slowness averaged over the segment by the trapezoid rule) and queues them as sources.
/// `t` is indexed like `state` (padded) when `padded`, else unpadded.
///
/// A ball is skipped when any of its cells is impassable or is a source itself, when its
/// slowness varies by more than [`MAX_SLOWNESS_SPREAD`], or when
/// another source could reach it before its last cell (judged with the straight-line
/// distance at the fastest speed of the grid, `s_min`), so the fixed times are never later
/// than the true arrival of another wave.
#[allow(clippy::too_many_arguments)]
pub(crate) fn exact_balls<const D: usize, S: Speed>(
    st: &Stencil<D>,
    cell: &[f64],
    speed: S,
    state: &mut [u8],
    t: &mut [f64],
    queue: &mut Vec<(usize, usize)>,
    starts: &[(Vec<usize>, usize, f64)],
    padded: bool,
) {
    let side = 2 * BALL_RADIUS + 1;
    // The offsets scanned grow as 7^D: past a few million (8 axes, many sources) the start
    // would cost more than the solve, so it is left out.
    let scan = side
        .checked_pow(D as u32)
        .and_then(|n| n.checked_mul(starts.len()));
    if starts.len() > MAX_BALL_SOURCES || scan.is_none_or(|n| n > MAX_BALL_SCAN) {
        return;
    }
    let r = BALL_RADIUS as isize;
    let s_min = speed.min_slowness();
    let h_max = cell.iter().copied().fold(0.0, f64::max);
    let ball_len = BALL_RADIUS as f64 * h_max;
    let mut cells: Vec<(usize, usize, f64)> = Vec::new();
    let mut balls: Vec<Vec<(usize, usize, f64)>> = Vec::with_capacity(starts.len());
    'sources: for (idx, i, time) in starts {
        cells.clear();
        let s0 = speed.slowness(*i);
        let mut latest = *time;
        let (mut s_lo, mut s_hi) = (s0, s0);
        for code in 0..side.pow(D as u32) {
            // Decode the offset in [-r, r]^D (a few hundred cells per source, once).
            let mut off = [0isize; D];
            let mut rest = code;
            for o in off.iter_mut().rev() {
                *o = (rest % side) as isize - r;
                rest /= side;
            }
            let r2: isize = off.iter().map(|o| o * o).sum();
            if r2 == 0 || r2 > r * r {
                continue;
            }
            let mut ci = [0usize; D];
            let mut inside = true;
            for d in 0..D {
                let v = idx[d] as isize + off[d];
                if v < 0 || v >= st.shape[d] as isize {
                    inside = false;
                    break;
                }
                ci[d] = v as usize;
            }
            if !inside {
                continue;
            }
            let p = st.padded(&ci);
            if state[p] == BLOCKED || state[p] == SOURCE {
                balls.push(Vec::new());
                continue 'sources;
            }
            let fi: usize = ci.iter().zip(&st.strides).map(|(&c, &s)| c * s).sum();
            let dist = off
                .iter()
                .zip(cell)
                .map(|(&o, &h)| (o as f64 * h).powi(2))
                .sum::<f64>()
                .sqrt();
            let sx = speed.slowness(fi);
            s_lo = s_lo.min(sx);
            s_hi = s_hi.max(sx);
            let v = time + dist * 0.5 * (s0 + sx);
            latest = latest.max(v);
            cells.push((p, fi, v));
        }
        if s_hi > s_lo * (1.0 + MAX_SLOWNESS_SPREAD) {
            balls.push(Vec::new());
            continue;
        }
        // Could another source get into this ball before its last cell is due?
        let threatened = starts.iter().any(|(jdx, j, tj)| {
            if j == i {
                return false;
            }
            let gap = idx
                .iter()
                .zip(jdx)
                .zip(cell)
                .map(|((&a, &b), &h)| ((a as f64 - b as f64) * h).powi(2))
                .sum::<f64>()
                .sqrt();
            tj + (gap - ball_len).max(0.0) * s_min < latest
        });
        balls.push(if threatened {
            Vec::new()
        } else {
            cells.clone()
        });
    }
    for ball in balls {
        for (p, fi, v) in ball {
            let ti = if padded { p } else { fi };
            if state[p] != SOURCE || v < t[ti] {
                t[ti] = v;
            }
            if state[p] != SOURCE {
                state[p] = SOURCE;
                queue.push((p, fi));
            }
        }
    }
}
