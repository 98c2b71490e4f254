//! Median, 99th percentile and maximum of a sample, as the tests print them.

use std::fmt;

/// Order statistics of a sample (nearest-rank quantiles).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Sample size, at least 1.
    pub n: usize,
    /// Smallest value, in the sample's unit.
    pub min: f64,
    /// Nearest-rank 50th percentile (a sample value, not an interpolation).
    pub median: f64,
    /// Nearest-rank 99th percentile: the maximum for samples under 100 values.
    pub p99: f64,
    /// Largest value.
    pub max: f64,
    /// Arithmetic mean.
    pub mean: f64,
}

impl Summary {
    /// `None` for an empty sample or one with a NaN.
    pub fn of(values: &[f64]) -> Option<Summary> {
        if values.is_empty() || values.iter().any(|v| v.is_nan()) {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| {
            let k = (q * v.len() as f64).ceil() as usize;
            v[k.clamp(1, v.len()) - 1]
        };
        Some(Summary {
            n: v.len(),
            min: v[0],
            median: rank(0.5),
            p99: rank(0.99),
            max: v[v.len() - 1],
            mean: v.iter().sum::<f64>() / v.len() as f64,
        })
    }

    /// The same sample scaled (seconds to milliseconds, metres to millimetres).
    pub fn scaled(&self, k: f64) -> Summary {
        Summary {
            n: self.n,
            min: self.min * k,
            median: self.median * k,
            p99: self.p99 * k,
            max: self.max * k,
            mean: self.mean * k,
        }
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "median {:.3}, p99 {:.3}, max {:.3} (min {:.3}, mean {:.3}, n {})",
            self.median, self.p99, self.max, self.min, self.mean, self.n
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let v: Vec<f64> = (1..=200).map(f64::from).collect();
        let s = Summary::of(&v).unwrap();
        assert_eq!((s.min, s.median, s.p99, s.max), (1.0, 100.0, 198.0, 200.0));
        assert!((s.mean - 100.5).abs() < 1e-12);
        assert!(Summary::of(&[]).is_none());
        assert!(Summary::of(&[1.0, f64::NAN]).is_none());
        assert_eq!(Summary::of(&[3.0]).unwrap().p99, 3.0);
    }
}
