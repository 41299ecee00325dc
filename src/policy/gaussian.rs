//! Small dense Gaussian helpers: Cholesky factor, sampling, reward weights and the
//! reward-weighted refit of `(μ, Σ)`.

use rand::Rng;
use rand_distr::StandardNormal;

/// Relative threshold below which the normaliser `Y` of [`weighted_update`] counts as zero: if
/// `Y <= DEGENERATE_Y · Σ dᵢ` (one weight dominates, effective sample size ≈ 1) the covariance
/// estimate is returned as the zero matrix.
pub const DEGENERATE_Y: f64 = 1e-12;

/// Lower-triangular Cholesky factor `L` with `L Lᵀ = a`, or `None` if `a` is not square or not
/// (numerically) positive definite. Only the lower triangle of `a` is read; symmetry is the
/// caller's business.
pub fn cholesky(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    if a.iter().any(|row| row.len() != n) {
        return None;
    }
    let mut l = vec![vec![0.0; n]; n];
    for j in 0..n {
        let diag = a[j][j] - l[j][..j].iter().map(|v| v * v).sum::<f64>();
        if !(diag > 0.0 && diag.is_finite()) {
            return None;
        }
        let ljj = diag.sqrt();
        l[j][j] = ljj;
        for i in j + 1..n {
            let dot: f64 = l[i][..j].iter().zip(&l[j][..j]).map(|(x, y)| x * y).sum();
            let lij = (a[i][j] - dot) / ljj;
            if !lij.is_finite() {
                return None;
            }
            l[i][j] = lij;
        }
    }
    Some(l)
}

/// One draw `z = μ + L ε` with `ε` a vector of `mu.len()` standard normals taken from `rng` in
/// component order, and `L` the lower-triangular Cholesky factor of `Σ` (see [`cholesky`]).
///
/// # Panics
/// If `chol` is not `mu.len() × mu.len()`.
pub fn draw_gaussian<R: Rng + ?Sized>(rng: &mut R, mu: &[f64], chol: &[Vec<f64>]) -> Vec<f64> {
    let d = mu.len();
    assert_eq!(chol.len(), d, "Cholesky factor has the wrong size");
    let eps: Vec<f64> = (0..d).map(|_| rng.sample(StandardNormal)).collect();
    (0..d)
        .map(|i| {
            let row = &chol[i];
            mu[i] + (0..=i).map(|k| row[k] * eps[k]).sum::<f64>()
        })
        .collect()
}

/// Reward weights `dᵢ = exp(β (Rᵢ − max R))` with `β = β₀ / (max R − min R)`.
///
/// The best sample gets weight 1, the worst `exp(−β₀)`, and the weights are monotone in the
/// reward. If all rewards are equal every weight is 1. Rewards must be finite; an empty slice
/// gives an empty vector.
pub fn reward_weights(rewards: &[f64], beta0: f64) -> Vec<f64> {
    let max = rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = rewards.iter().copied().fold(f64::INFINITY, f64::min);
    let range = max - min;
    if !(range > 0.0 && range.is_finite()) {
        return vec![1.0; rewards.len()];
    }
    // β (R − max) = β₀ · (R − max)/(max − min): the worst sample gets exactly exp(−β₀).
    rewards
        .iter()
        .map(|&r| (beta0 * ((r - max) / range)).exp())
        .collect()
}

/// Reward-weighted refit of the Gaussian policy:
///
/// `μ = Σ dᵢ zᵢ / Σ dᵢ`,
/// `Σ = Σ dᵢ (zᵢ − μ)(zᵢ − μ)ᵀ / Y`, `Y = ((Σ dᵢ)² − Σ dᵢ²) / Σ dᵢ`,
///
/// with the new `μ` inside the covariance. With all weights equal this is the sample mean and the
/// unbiased sample covariance (`Y = N − 1`). `Y` is accumulated as `2 Σ_{i<j} dᵢ dⱼ / Σ dᵢ` (no
/// cancellation when one weight dominates); if `Y <= DEGENERATE_Y · Σ dᵢ` the returned covariance
/// is the zero matrix (the caller adds its floor). The covariance is exactly symmetric.
///
/// # Panics
/// If `samples` is empty, the lengths of `samples` and `weights` differ, the samples have
/// different lengths, or the weights are not finite, non-negative with a positive sum.
pub fn weighted_update(samples: &[Vec<f64>], weights: &[f64]) -> (Vec<f64>, Vec<Vec<f64>>) {
    assert!(
        !samples.is_empty(),
        "weighted_update needs at least one sample"
    );
    assert_eq!(samples.len(), weights.len(), "one weight per sample");
    let d = samples[0].len();
    assert!(
        samples.iter().all(|z| z.len() == d),
        "samples of different dimension"
    );
    assert!(
        weights.iter().all(|w| w.is_finite() && *w >= 0.0),
        "weights must be finite and non-negative"
    );
    let sum_w: f64 = weights.iter().sum();
    assert!(sum_w > 0.0, "weights must have a positive sum");

    let mut mu = vec![0.0; d];
    for (z, &w) in samples.iter().zip(weights) {
        for (m, &zj) in mu.iter_mut().zip(z) {
            *m += w * zj;
        }
    }
    for m in &mut mu {
        *m /= sum_w;
    }

    // (Σd)² − Σd² = 2 Σ_{i<j} dᵢ dⱼ, via prefix sums of positive terms.
    let mut prefix = 0.0;
    let mut pairs = 0.0;
    for &w in weights {
        pairs += w * prefix;
        prefix += w;
    }
    let y = 2.0 * pairs / sum_w;

    let mut sigma = vec![vec![0.0; d]; d];
    if y > DEGENERATE_Y * sum_w {
        let mut diff = vec![0.0; d];
        for (z, &w) in samples.iter().zip(weights) {
            for ((dj, &zj), &mj) in diff.iter_mut().zip(z).zip(&mu) {
                *dj = zj - mj;
            }
            for (a, row) in sigma.iter_mut().enumerate() {
                let wa = w * diff[a];
                for (s, &db) in row[..=a].iter_mut().zip(&diff) {
                    *s += wa * db;
                }
            }
        }
        // Scale the lower triangle, then mirror it: Σ is exactly symmetric.
        for (a, row) in sigma.iter_mut().enumerate() {
            for s in &mut row[..=a] {
                *s /= y;
            }
        }
        let lower = sigma;
        sigma = (0..d)
            .map(|a| {
                (0..d)
                    .map(|b| if b <= a { lower[a][b] } else { lower[b][a] })
                    .collect()
            })
            .collect();
    }
    (mu, sigma)
}

/// The diagonal covariance with `variances` on its diagonal (a search's initial `Σ₀`).
pub fn diagonal(variances: &[f64]) -> Vec<Vec<f64>> {
    let n = variances.len();
    (0..n)
        .map(|i| {
            (0..n)
                .map(|j| if i == j { variances[i] } else { 0.0 })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn sample_mean_cov(samples: &[Vec<f64>]) -> (Vec<f64>, Vec<Vec<f64>>) {
        let n = samples.len() as f64;
        let d = samples[0].len();
        let mean: Vec<f64> = (0..d)
            .map(|j| samples.iter().map(|z| z[j]).sum::<f64>() / n)
            .collect();
        let cov = (0..d)
            .map(|a| {
                (0..d)
                    .map(|b| {
                        samples
                            .iter()
                            .map(|z| (z[a] - mean[a]) * (z[b] - mean[b]))
                            .sum::<f64>()
                            / (n - 1.0)
                    })
                    .collect()
            })
            .collect();
        (mean, cov)
    }

    #[test]
    fn equal_weights_give_sample_mean_and_unbiased_covariance() {
        let samples = vec![
            vec![1.0, 2.0, -1.0],
            vec![0.5, 3.5, 0.0],
            vec![2.0, -1.0, 4.0],
            vec![-0.3, 0.7, 1.1],
            vec![1.7, 2.2, -2.5],
        ];
        for scale in [1.0, 0.37, 12.0] {
            let w = vec![scale; samples.len()];
            let (mu, sigma) = weighted_update(&samples, &w);
            let (mean, cov) = sample_mean_cov(&samples);
            for j in 0..3 {
                assert!((mu[j] - mean[j]).abs() < 1e-12, "{mu:?} vs {mean:?}");
                for k in 0..3 {
                    assert!(
                        (sigma[j][k] - cov[j][k]).abs() < 1e-12,
                        "scale {scale}: {sigma:?} vs {cov:?}"
                    );
                    assert_eq!(sigma[j][k], sigma[k][j]);
                }
            }
        }
    }

    #[test]
    fn weighted_update_matches_direct_formula() {
        let samples = vec![
            vec![0.0, 1.0],
            vec![2.0, -1.0],
            vec![1.0, 3.0],
            vec![4.0, 0.5],
        ];
        let w = [1.0, 0.25, 0.6, 0.05];
        let (mu, sigma) = weighted_update(&samples, &w);
        let sw: f64 = w.iter().sum();
        let sw2: f64 = w.iter().map(|x| x * x).sum();
        let y = (sw * sw - sw2) / sw;
        for j in 0..2 {
            let m: f64 = samples.iter().zip(&w).map(|(z, wi)| wi * z[j]).sum::<f64>() / sw;
            assert!((mu[j] - m).abs() < 1e-14);
        }
        for a in 0..2 {
            for b in 0..2 {
                let s: f64 = samples
                    .iter()
                    .zip(&w)
                    .map(|(z, wi)| wi * (z[a] - mu[a]) * (z[b] - mu[b]))
                    .sum::<f64>()
                    / y;
                assert!(
                    (sigma[a][b] - s).abs() < 1e-12,
                    "{a}{b}: {} vs {s}",
                    sigma[a][b]
                );
            }
        }
        // The covariance uses the *new* mean: it is the weighted scatter around mu, which is
        // smaller than the scatter around any other point.
        let other = [mu[0] + 0.5, mu[1]];
        let s_other: f64 = samples
            .iter()
            .zip(&w)
            .map(|(z, wi)| wi * (z[0] - other[0]).powi(2))
            .sum::<f64>()
            / y;
        assert!(sigma[0][0] < s_other);
    }

    #[test]
    fn dominant_weight_gives_zero_covariance() {
        let samples = vec![vec![1.0], vec![5.0], vec![-3.0]];
        let (mu, sigma) = weighted_update(&samples, &[1.0, 1e-300, 0.0]);
        assert!((mu[0] - 1.0).abs() < 1e-12);
        assert_eq!(sigma, vec![vec![0.0]]);
    }

    #[test]
    fn reward_weights_best_one_worst_exp_minus_beta0_monotone() {
        let rewards = [-3.0, 0.5, -10.0, 2.0, 1.9, -10.0, 0.0];
        for beta0 in [0.5, 3.0, 10.0] {
            let d = reward_weights(&rewards, beta0);
            assert_eq!(d.len(), rewards.len());
            assert_eq!(d[3], 1.0, "best sample weight");
            assert!((d[2] - (-beta0).exp()).abs() < 1e-15, "worst sample weight");
            assert_eq!(d[2], d[5]);
            for i in 0..rewards.len() {
                assert!(d[i] >= (-beta0).exp() - 1e-15 && d[i] <= 1.0);
                for j in 0..rewards.len() {
                    if rewards[i] < rewards[j] {
                        assert!(d[i] < d[j], "not monotone at {i},{j}");
                    }
                }
            }
            // Invariant to affine shifts/scalings of the rewards (β adapts to the range).
            let shifted: Vec<f64> = rewards.iter().map(|r| 7.0 * r - 100.0).collect();
            let d2 = reward_weights(&shifted, beta0);
            for (a, b) in d.iter().zip(&d2) {
                assert!((a - b).abs() < 1e-12);
            }
        }
        assert_eq!(reward_weights(&[4.0, 4.0, 4.0], 3.0), vec![1.0; 3]);
        assert!(reward_weights(&[], 3.0).is_empty());
    }

    #[test]
    fn cholesky_reconstructs_and_rejects() {
        let a = vec![
            vec![4.0, 2.0, 0.6],
            vec![2.0, 5.0, -1.0],
            vec![0.6, -1.0, 3.0],
        ];
        let l = cholesky(&a).expect("positive definite");
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|k| l[i][k] * l[j][k]).sum();
                assert!((v - a[i][j]).abs() < 1e-12);
                if j > i {
                    assert_eq!(l[i][j], 0.0);
                }
            }
        }
        assert!(cholesky(&[vec![1.0, 2.0], vec![2.0, 1.0]]).is_none());
        assert!(cholesky(&[vec![1.0, 1.0], vec![1.0, 1.0]]).is_none());
        assert!(cholesky(&[vec![-1.0]]).is_none());
        assert!(cholesky(&[vec![f64::NAN]]).is_none());
        assert!(cholesky(&[vec![1.0, 0.0]]).is_none());
    }

    #[test]
    fn draws_have_the_requested_mean_and_covariance() {
        let mu = [1.0, -2.0];
        let sigma = vec![vec![4.0, 1.2], vec![1.2, 1.0]];
        let l = cholesky(&sigma).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let samples: Vec<Vec<f64>> = (0..200_000)
            .map(|_| draw_gaussian(&mut rng, &mu, &l))
            .collect();
        let (mean, cov) = sample_mean_cov(&samples);
        for j in 0..2 {
            assert!((mean[j] - mu[j]).abs() < 0.02, "{mean:?}");
            for k in 0..2 {
                assert!((cov[j][k] - sigma[j][k]).abs() < 0.05, "{cov:?}");
            }
        }
    }
}
