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

/// The Wilson score interval of a proportion: `passes` successes in `n` trials at the normal
/// quantile `z` (1.959964 for 95 %); `[0, 1]` for `n = 0`.
pub fn wilson_interval(passes: usize, n: usize, z: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (n, p) = (n as f64, passes as f64 / n as f64);
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// The normal quantile of a two-sided 95 % interval.
pub const Z95: f64 = 1.959_963_984_540_054;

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
    fn wilson_intervals_against_known_values() {
        // 0/10, 5/10 and 10/10: the textbook values (0, 0.2775), (0.2366, 0.7634),
        // (0.7225, 1); 493/500 from the closed form.
        let close =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6;
        assert!(close(wilson_interval(493, 500, Z95), [0.971387, 0.993202]));
        assert!(close(wilson_interval(0, 10, Z95), [0.0, 0.277533]));
        assert!(close(wilson_interval(10, 10, Z95), [0.722467, 1.0]));
        assert!(close(wilson_interval(5, 10, Z95), [0.236593, 0.763407]));
        assert_eq!(wilson_interval(0, 0, Z95), [0.0, 1.0]);
        // Narrower with more trials, always containing the estimate.
        let (a, b) = (wilson_interval(45, 50, Z95), wilson_interval(450, 500, Z95));
        assert!(b[1] - b[0] < a[1] - a[0] && a[0] < 0.9 && 0.9 < a[1]);
    }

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
