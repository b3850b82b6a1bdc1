//! Percentiles.

use serde::Serialize;

/// Order statistics of a sample, in the sample's unit.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Summary {
    /// Sample size.
    pub n: usize,
    /// Median (nearest-rank 50th percentile); NaN for an empty sample.
    pub p50: f64,
    /// Nearest-rank 99th percentile; NaN for an empty sample.
    pub p99: f64,
    /// Nearest-rank 99.9th percentile; NaN for an empty sample.
    pub p999: f64,
    /// Largest value; NaN for an empty sample.
    pub max: f64,
    /// Arithmetic mean; NaN for an empty sample.
    pub mean: f64,
}

/// Nearest-rank percentile `q` in [0, 1] of a sorted slice.
fn rank(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

/// Sorts `v` and summarises it (NaN figures for an empty sample).
pub fn summarize(v: &mut [f64]) -> Summary {
    v.sort_by(f64::total_cmp);
    let mean = if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    };
    Summary {
        n: v.len(),
        p50: rank(v, 0.5),
        p99: rank(v, 0.99),
        p999: rank(v, 0.999),
        max: v.last().copied().unwrap_or(f64::NAN),
        mean,
    }
}

/// The median of a few repeated figures (NaN when empty).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles() {
        let mut v: Vec<f64> = (1..=1000).map(f64::from).collect();
        let s = summarize(&mut v);
        assert_eq!((s.p50, s.p99, s.p999, s.max), (500.0, 990.0, 999.0, 1000.0));
        assert!(summarize(&mut []).p50.is_nan());
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
    }
}
