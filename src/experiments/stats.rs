//! Sample statistics of the experiments: the one quantile function of the crate.

/// The `p`-quantile of a sorted sample by the nearest-rank rule: the value of rank
/// `ceil(p·n)` (clamped to `1..=n`); NaN for an empty sample.
pub fn nearest_rank(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let n = sorted.len();
    sorted[((p * n as f64).ceil() as usize).clamp(1, n) - 1]
}

/// The median of a sorted sample: the middle value, or the mean of the two middle values for
/// an even count; NaN for an empty sample.
pub fn median(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    }
}

/// Sorts a sample in place (total order: NaNs last).
pub fn sort(values: &mut [f64]) {
    values.sort_by(|a, b| a.total_cmp(b));
}

/// Median and 95th percentile (nearest rank); NaN for an empty sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Quantiles {
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
}

impl Quantiles {
    /// Quantiles of a sample (sorted in place).
    pub fn of(values: &mut [f64]) -> Self {
        sort(values);
        Self {
            median: median(values),
            p95: nearest_rank(values, 0.95),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_small_samples() {
        assert!(Quantiles::of(&mut []).median.is_nan());
        assert!(Quantiles::of(&mut []).p95.is_nan());
        let q = Quantiles::of(&mut [3.0, 1.0, 2.0]);
        assert_eq!((q.median, q.p95), (2.0, 3.0));
        let q = Quantiles::of(&mut [4.0, 1.0, 3.0, 2.0]);
        assert_eq!((q.median, q.p95), (2.5, 4.0));
        let mut v: Vec<f64> = (1..=100).map(f64::from).collect();
        let q = Quantiles::of(&mut v);
        assert_eq!((q.median, q.p95), (50.5, 95.0));
        // The nearest-rank median of an even sample is the lower middle value.
        assert_eq!(nearest_rank(&v, 0.5), 50.0);
        assert_eq!(nearest_rank(&[7.0], 0.0), 7.0);
    }
}
