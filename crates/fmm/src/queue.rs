//! Priority queues for exact Fast Marching: a radix heap (monotone, O(1) amortised) for
//! grids whose padded size fits 32-bit indices, and a binary heap for the rest.
//!
//! Fast Marching pops times in increasing order (up to the rare second-order update that
//! lands below the last pop, which goes straight to the front, as it would in a binary
//! heap): that is the monotone case a radix heap is built for. Keys are f64 times mapped to
//! u64 so that integer order is float order; a bucket holds the keys that first differ from
//! the last popped key at one bit, and each entry moves down at most 64 times.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// The queue operations Fast Marching needs.
pub(crate) trait Queue {
    /// Adds a cell with its tentative time (a cell may be in the queue several times; the
    /// marcher skips entries of cells already frozen).
    fn push(&mut self, t: f64, p: usize, i: usize);
    /// Removes an entry of least time: (padded index, unpadded index).
    fn pop(&mut self) -> Option<(usize, usize)>;
}

/// Order-preserving map of f64 onto u64 (total order, negative times included).
#[inline(always)]
pub(crate) fn key(t: f64) -> u64 {
    let b = t.to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

/// Radix heap over 32-bit cell indices.
#[derive(Debug)]
pub(crate) struct RadixHeap {
    last: u64,
    buckets: Vec<Vec<(u64, u32, u32)>>,
    len: usize,
}

impl RadixHeap {
    pub fn new() -> Self {
        Self {
            last: 0,
            buckets: (0..65).map(|_| Vec::new()).collect(),
            len: 0,
        }
    }

    #[inline(always)]
    fn bucket(&self, k: u64) -> usize {
        (64 - (k ^ self.last).leading_zeros()) as usize
    }
}

impl Queue for RadixHeap {
    #[inline(always)]
    fn push(&mut self, t: f64, p: usize, i: usize) {
        // Below the last pop only through second-order rounding: treat as due now.
        let k = key(t).max(self.last);
        let b = self.bucket(k);
        // Indices fit: the caller picks this heap only when the padded length does.
        self.buckets[b].push((k, p as u32, i as u32));
        self.len += 1;
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<(usize, usize)> {
        if self.len == 0 {
            return None;
        }
        if self.buckets[0].is_empty() {
            let j = self.buckets.iter().position(|b| !b.is_empty())?;
            let mut moving = std::mem::take(&mut self.buckets[j]);
            self.last = moving.iter().map(|e| e.0).min()?;
            for &e in &moving {
                let b = self.bucket(e.0);
                self.buckets[b].push(e);
            }
            moving.clear();
            // Keep the allocation for the next time this bucket fills.
            if self.buckets[j].is_empty() {
                self.buckets[j] = moving;
            }
        }
        let (_, p, i) = self.buckets[0].pop()?;
        self.len -= 1;
        Some((p as usize, i as usize))
    }
}

/// A binary-heap entry; reversed order so that `BinaryHeap` pops the earliest time, ties to
/// the lower index.
#[derive(Debug, Clone, Copy)]
struct Entry {
    k: u64,
    p: usize,
    i: usize,
}

impl PartialEq for Entry {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other.k.cmp(&self.k).then_with(|| other.p.cmp(&self.p))
    }
}

/// Binary heap over full-width indices, for grids too large for [`RadixHeap`].
#[derive(Debug, Default)]
pub(crate) struct WideHeap(BinaryHeap<Entry>);

impl Queue for WideHeap {
    fn push(&mut self, t: f64, p: usize, i: usize) {
        self.0.push(Entry { k: key(t), p, i });
    }
    fn pop(&mut self) -> Option<(usize, usize)> {
        self.0.pop().map(|e| (e.p, e.i))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drain(q: &mut impl Queue) -> Vec<usize> {
        std::iter::from_fn(|| q.pop().map(|(p, _)| p)).collect()
    }

    #[test]
    fn keys_keep_float_order() {
        let v = [
            -1e300,
            -2.5,
            -0.0,
            0.0,
            1e-300,
            0.5,
            1.0,
            3.0,
            1e300,
            f64::INFINITY,
        ];
        for w in v.windows(2) {
            assert!(key(w[0]) <= key(w[1]), "{w:?}");
        }
    }

    #[test]
    fn both_heaps_pop_in_time_order() {
        // Times pushed while popping, never below the last pop: the marcher's pattern.
        let mut seed = 7u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut radix = RadixHeap::new();
        let mut wide = WideHeap::default();
        let mut times = Vec::new();
        for p in 0..50 {
            let t = next() * 10.0;
            times.push(t);
            radix.push(t, p, p);
            wide.push(t, p, p);
        }
        let mut last = f64::NEG_INFINITY;
        let mut popped = 0;
        while let Some((p, _)) = radix.pop() {
            assert!(times[p] >= last, "{} after {last}", times[p]);
            last = times[p];
            popped += 1;
            if popped < 200 {
                let t = last + next();
                times.push(t);
                radix.push(t, times.len() - 1, 0);
                wide.push(t, times.len() - 1, 0);
            }
        }
        assert_eq!(popped, times.len());
        let order = drain(&mut wide);
        assert!(order.windows(2).all(|w| times[w[0]] <= times[w[1]]));
        assert_eq!(order.len(), times.len());
    }
}
