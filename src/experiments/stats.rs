//! Sample statistics of the experiments: the one quantile function of the crate, the Wilson
//! interval of a pass rate and the paired (start by start) comparison of two controllers.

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

/// The exact two-sided McNemar test: the probability, if two controllers flown from the same
/// starts were equally good, of a split of their discordant starts at least as uneven as
/// `only_first` against `only_second` (starts only the first passed, only the second passed).
/// `2·P(X ≤ min)` for `X ~ Binomial(only_first + only_second, 1/2)`, at most 1; 1 without
/// discordant starts. Summed in logarithms, so it holds for any count.
pub fn mcnemar_exact(only_first: usize, only_second: usize) -> f64 {
    let n = only_first + only_second;
    let m = only_first.min(only_second);
    if 2 * m >= n {
        return 1.0;
    }
    // ln P(X = k) from k = 0 on; the terms grow up to k = m < n/2, so scale by the last one.
    let mut log_terms = Vec::with_capacity(m + 1);
    let mut log_pmf = -(n as f64) * std::f64::consts::LN_2;
    for k in 0..=m {
        log_terms.push(log_pmf);
        log_pmf += ((n - k) as f64).ln() - ((k + 1) as f64).ln();
    }
    let top = log_terms[m];
    let sum: f64 = log_terms.iter().map(|l| (l - top).exp()).sum();
    (2.0 * (top + sum.ln()).exp()).min(1.0)
}

/// Two controllers flown from the same starts, compared start by start.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PairedComparison {
    /// The first controller.
    pub first: String,
    /// The second controller.
    pub second: String,
    /// Starts flown by both.
    pub episodes: usize,
    /// Starts the first passed and the second missed.
    pub only_first_passed: usize,
    /// Starts the second passed and the first missed.
    pub only_second_passed: usize,
    /// [`mcnemar_exact`] of the two: small when one controller is better on these starts
    /// than chance allows.
    pub p_value: f64,
}

/// Every pair of `controllers` (name, the episodes it missed, as indices among `episodes`
/// common starts), in order: the first against each later one, and so on.
pub fn paired_comparisons<'a>(
    controllers: impl IntoIterator<Item = (&'a str, &'a [usize])>,
    episodes: usize,
) -> Vec<PairedComparison> {
    use std::collections::BTreeSet;
    let controllers: Vec<(&str, BTreeSet<usize>)> = controllers
        .into_iter()
        .map(|(name, failed)| (name, failed.iter().copied().collect()))
        .collect();
    let mut out = Vec::new();
    for (i, (first, failed_first)) in controllers.iter().enumerate() {
        for (second, failed_second) in &controllers[i + 1..] {
            let only_first_passed = failed_second.difference(failed_first).count();
            let only_second_passed = failed_first.difference(failed_second).count();
            out.push(PairedComparison {
                first: first.to_string(),
                second: second.to_string(),
                episodes,
                only_first_passed,
                only_second_passed,
                p_value: mcnemar_exact(only_first_passed, only_second_passed),
            });
        }
    }
    out
}

/// The comparisons as Markdown lines, one per pair.
pub fn paired_markdown(comparisons: &[PairedComparison]) -> String {
    let mut s = String::new();
    for c in comparisons {
        let p = if c.p_value >= 1e-3 {
            format!("{:.3}", c.p_value)
        } else {
            format!("{:.1e}", c.p_value)
        };
        s += &format!(
            "- {} against {}, start by start ({} starts): {} passed by {} only, {} by {} only \
             (exact McNemar p = {p})\n",
            c.first,
            c.second,
            c.episodes,
            c.only_first_passed,
            c.first,
            c.only_second_passed,
            c.second,
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_exact_mcnemar_test_against_direct_sums() {
        // Direct binomial sums: 0 vs 5 gives 2/32; 1 vs 9 gives 2·11/1024; 3 vs 12 gives
        // 2·(1 + 15 + 105 + 455)/32768.
        assert!((mcnemar_exact(0, 5) - 0.0625).abs() < 1e-15);
        assert!((mcnemar_exact(9, 1) - 22.0 / 1024.0).abs() < 1e-15);
        assert!((mcnemar_exact(3, 12) - 2.0 * 576.0 / 32768.0).abs() < 1e-14);
        assert_eq!(mcnemar_exact(4, 4), 1.0);
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        assert!((mcnemar_exact(4, 5) - 1.0).abs() < 1e-12);
        // Far beyond 0.5^n's underflow (n = 2 200): the exact sums in integers (Python's
        // `math.comb`) give 0.034775450212063 and 2.1817026407915e-5.
        let p = mcnemar_exact(1050, 1150);
        assert!((p / 0.034_775_450_212_063 - 1.0).abs() < 1e-9, "{p}");
        let p = mcnemar_exact(1200, 1000);
        assert!((p / 2.181_702_640_791_5e-5 - 1.0).abs() < 1e-9, "{p}");
    }

    #[test]
    fn paired_comparisons_count_the_discordant_starts() {
        let a: &[usize] = &[7, 1, 4];
        let b: &[usize] = &[4, 9];
        let c: &[usize] = &[];
        let pairs = paired_comparisons([("a", a), ("b", b), ("c", c)], 10);
        assert_eq!(pairs.len(), 3);
        let ab = &pairs[0];
        assert_eq!((ab.first.as_str(), ab.second.as_str()), ("a", "b"));
        // a missed 1 and 7 where b passed; b missed 9 where a passed.
        assert_eq!((ab.only_first_passed, ab.only_second_passed), (1, 2));
        assert_eq!(ab.p_value, 1.0);
        let ac = &pairs[1];
        assert_eq!(
            (
                ac.second.as_str(),
                ac.only_first_passed,
                ac.only_second_passed
            ),
            ("c", 0, 3)
        );
        assert!((ac.p_value - 0.25).abs() < 1e-15);
        assert!(paired_markdown(&pairs).contains("1 passed by a only, 2 by b only"));
    }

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
