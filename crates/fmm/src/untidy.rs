//! The fast first-order solver: an untidy (bucket) priority queue, Yatziv, Bartesaghi and
//! Sapiro 2006, made exact by label correction.
//!
//! Cells wait in buckets of time width `delta` (a circular array of vectors, O(1) push and
//! pop); within a bucket they come out first in, first out, not in time order. Instead of
//! freezing a cell when it leaves the queue (Yatziv's untidy Fast Marching, which then
//! carries an O(delta) ordering error), a cell is updated from all its neighbours' current
//! times (the Godunov upwind update) and goes back into the queue whenever a later update
//! lowers its time. Times only decrease, every update is the same monotone first-order
//! upwind formula Fast Marching uses, and the loop stops when no time can drop any more: the
//! result is the unique solution of the first-order upwind equations, the one Fast Marching
//! computes, up to rounding (the two order their arithmetic alike, so most cells agree to
//! the last bit). With `delta` below the smallest time step between neighbours, few cells
//! are visited twice.

use crate::stencil::{BLOCKED, FROZEN, SOURCE, Speed, Stencil, TRIAL, godunov};

/// A source that has been processed: fixed, never queued again (the source bit kept, so
/// one test sees padding, walls and sources).
const FIXED: u8 = SOURCE | 1;

/// Most buckets in the ring. Speed ratios beyond what this covers widen the buckets instead
/// (more cells visited twice, same result).
const MAX_BUCKETS: usize = 1 << 16;

/// Label-correcting bucket solve. `state` and `t` are padded (`t` infinite on padding and
/// impassable cells); `sources` are (padded, unpadded) indices of cells in state
/// [`SOURCE`] with their times set.
pub(crate) fn untidy<const D: usize, S: Speed>(
    st: &Stencil<D>,
    state: &mut [u8],
    t: &mut [f64],
    speed: S,
    mut sources: Vec<(usize, usize)>,
) {
    if sources.is_empty() {
        return;
    }
    // Bucket width: the least time between a cell and its earliest neighbour is
    // h_min * s_min / sqrt(D); half of it keeps revisits rare.
    let h_min = st
        .w1
        .iter()
        .map(|w| 1.0 / w.sqrt())
        .fold(f64::INFINITY, f64::min);
    let h_max = st.w1.iter().map(|w| 1.0 / w.sqrt()).fold(0.0, f64::max);
    let (s_min, s_max) = (speed.min_slowness(), speed.max_slowness());
    let mut delta = 0.5 * h_min * s_min / (D as f64).sqrt();
    // The largest step an update can take is h_max * s_max: the ring must span it.
    let mut nb = ((h_max * s_max / delta).ceil() as usize + 2).next_power_of_two();
    if nb > MAX_BUCKETS || !delta.is_finite() || delta <= 0.0 {
        nb = MAX_BUCKETS;
        delta = h_max * s_max / (MAX_BUCKETS - 2) as f64;
    }
    let mask = nb - 1;
    let inv_delta = 1.0 / delta;

    // Sources enter the ring when the sweep reaches their bucket (their times may spread
    // wider than the ring).
    sources.sort_by(|a, b| t[b.0].total_cmp(&t[a.0]));
    let base = sources.last().map_or(0.0, |s| t[s.0]);
    let bucket_of = |v: f64| ((v - base) * inv_delta) as u64;

    let mut ring: Vec<Vec<(usize, usize)>> = vec![Vec::new(); nb];
    let mut queued: usize = 0;
    let mut k: u64 = 0;
    let mut work: Vec<(usize, usize)> = Vec::new();
    loop {
        while let Some(&(p, i)) = sources.last() {
            if bucket_of(t[p]) > k {
                break;
            }
            sources.pop();
            ring[(k as usize) & mask].push((p, i));
            queued += 1;
        }
        if queued == 0 {
            match sources.last() {
                Some(&(p, _)) => {
                    k = bucket_of(t[p]);
                    continue;
                }
                None => break,
            }
        }
        let b = (k as usize) & mask;
        while !ring[b].is_empty() {
            std::mem::swap(&mut work, &mut ring[b]);
            queued -= work.len();
            for &(p, i) in &work {
                let sp = state[p];
                if sp == SOURCE {
                    state[p] = FIXED;
                } else if sp == TRIAL && bucket_of(t[p]) <= k {
                    state[p] = FROZEN;
                } else {
                    continue;
                }
                let tp = t[p];
                for d in 0..D {
                    let ps = st.pstrides[d];
                    let s = st.strides[d];
                    for (pn, inb) in [(p - ps, i.wrapping_sub(s)), (p + ps, i.wrapping_add(s))] {
                        let sn = state[pn];
                        // Padding, walls and sources never change; a neighbour already
                        // earlier than this cell cannot gain from it.
                        if sn & (SOURCE | BLOCKED) != 0 || t[pn] <= tp {
                            continue;
                        }
                        let v = godunov(st, t, pn, speed.slowness(inb));
                        let old = t[pn];
                        if v < old {
                            t[pn] = v;
                            let kv = bucket_of(v).max(k);
                            if sn != TRIAL || kv < bucket_of(old) {
                                ring[(kv as usize) & mask].push((pn, inb));
                                queued += 1;
                            }
                            state[pn] = TRIAL;
                        }
                    }
                }
            }
            work.clear();
        }
        k += 1;
    }
}
