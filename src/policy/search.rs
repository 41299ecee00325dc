//! Algorithm 1: reward-weighted policy search over the episode's decision vector.

use super::gaussian::{cholesky, draw_gaussian, reward_weights, weighted_update};
use super::RewardOracle;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Settings of [`search`]. Defaults are those of the paper for a 1-D decision variable.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SearchSettings {
    /// Samples per iteration `N` (default 30, at least 2).
    pub samples: usize,
    /// Weight temperature `β₀` (default 3.0, finite and > 0): the worst sample of a batch gets
    /// weight `exp(−β₀)` relative to the best.
    pub beta0: f64,
    /// Initial mean `μ₀` (default `\[0.5\]`), one entry per decision component.
    pub mu0: Vec<f64>,
    /// Initial full covariance `Σ₀` (default `[\[100.0\]]`), symmetric positive definite.
    pub sigma0: Vec<Vec<f64>>,
    /// Maximum number of iterations (default 15, at least 1).
    pub max_iterations: usize,
    /// Stop when `|mean batch reward| <= reward_tol` (default `None`: never).
    pub reward_tol: Option<f64>,
    /// Stop when `max_j |μ_new,j − μ_old,j| < mu_tol` (default `None`: never).
    pub mu_tol: Option<f64>,
    /// `floor·I` is added to every updated covariance so it stays positive definite
    /// (default 1e-6, finite and > 0).
    pub covariance_floor: f64,
    /// Seed of the `ChaCha8Rng` all samples are drawn from (default 0).
    pub seed: u64,
}

impl Default for SearchSettings {
    fn default() -> Self {
        Self {
            samples: 30,
            beta0: 3.0,
            mu0: vec![0.5],
            sigma0: vec![vec![100.0]],
            max_iterations: 15,
            reward_tol: None,
            mu_tol: None,
            covariance_floor: 1e-6,
            seed: 0,
        }
    }
}

/// Errors of [`search`] and [`SearchSettings::validate`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SearchError {
    /// A setting outside its allowed range (the field, its value, what is allowed).
    #[error("{0}")]
    InvalidSetting(#[from] crate::param::ParamError),
    /// The episode is malformed (dimension, bounds, or number of rewards returned).
    #[error("invalid episode: {0}")]
    InvalidEpisode(String),
    /// Every evaluation of an iteration failed, so there is no reward to weight by. The search
    /// stops with this error rather than returning a partial result.
    #[error("all {samples} evaluations of iteration {iteration} failed")]
    AllFailed {
        /// Zero-based iteration index.
        iteration: usize,
        /// Batch size.
        samples: usize,
    },
    /// The updated covariance could not be Cholesky-factorised (numerical breakdown; should not
    /// happen with a positive floor).
    #[error("covariance of iteration {iteration} is not positive definite")]
    CovarianceBreakdown {
        /// Zero-based iteration index.
        iteration: usize,
    },
}

fn invalid(
    name: &'static str,
    value: impl std::fmt::Debug,
    expected: impl Into<String>,
) -> SearchError {
    SearchError::InvalidSetting(crate::param::ParamError::new(
        name,
        format!("{value:?}"),
        &expected.into(),
    ))
}

impl SearchSettings {
    /// Checks every field for a decision vector of dimension `dim`: `samples >= 2`,
    /// `beta0` finite and > 0, `mu0` of length `dim` and finite, `sigma0` `dim × dim`, finite,
    /// symmetric and positive definite (Cholesky), `max_iterations >= 1`, `reward_tol` finite
    /// and >= 0, `mu_tol` finite and > 0, `covariance_floor` finite and > 0, `dim >= 1`.
    pub fn validate(&self, dim: usize) -> Result<(), SearchError> {
        if dim == 0 {
            return Err(invalid("dim", dim, "an episode dimension >= 1"));
        }
        if self.samples < 2 {
            return Err(invalid("samples", self.samples, "an integer >= 2"));
        }
        if !(self.beta0.is_finite() && self.beta0 > 0.0) {
            return Err(invalid("beta0", self.beta0, "a finite number > 0"));
        }
        if self.mu0.len() != dim {
            return Err(invalid(
                "mu0",
                &self.mu0,
                format!("a vector of length {dim} (the episode dimension)"),
            ));
        }
        if self.mu0.iter().any(|m| !m.is_finite()) {
            return Err(invalid("mu0", &self.mu0, "finite entries"));
        }
        if self.sigma0.len() != dim || self.sigma0.iter().any(|r| r.len() != dim) {
            return Err(invalid(
                "sigma0",
                &self.sigma0,
                format!("a {dim}×{dim} matrix (the episode dimension)"),
            ));
        }
        if self.sigma0.iter().flatten().any(|s| !s.is_finite()) {
            return Err(invalid("sigma0", &self.sigma0, "finite entries"));
        }
        for i in 0..dim {
            for j in 0..i {
                let (a, b) = (self.sigma0[i][j], self.sigma0[j][i]);
                if (a - b).abs() > 1e-12 * a.abs().max(b.abs()) {
                    return Err(invalid(
                        "sigma0",
                        &self.sigma0,
                        format!("a symmetric matrix (entries [{i}][{j}] and [{j}][{i}] differ)"),
                    ));
                }
            }
        }
        if cholesky(&self.sigma0).is_none() {
            return Err(invalid(
                "sigma0",
                &self.sigma0,
                "a positive definite matrix (Cholesky factorisation failed)",
            ));
        }
        if self.max_iterations == 0 {
            return Err(invalid(
                "max_iterations",
                self.max_iterations,
                "an integer >= 1",
            ));
        }
        if let Some(t) = self.reward_tol {
            if !(t.is_finite() && t >= 0.0) {
                return Err(invalid("reward_tol", t, "None or a finite number >= 0"));
            }
        }
        if let Some(t) = self.mu_tol {
            if !(t.is_finite() && t > 0.0) {
                return Err(invalid("mu_tol", t, "None or a finite number > 0"));
            }
        }
        if !(self.covariance_floor.is_finite() && self.covariance_floor > 0.0) {
            return Err(invalid(
                "covariance_floor",
                self.covariance_floor,
                "a finite number > 0",
            ));
        }
        Ok(())
    }
}

/// One iteration of the search.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct IterationRecord {
    /// Plain mean of the batch rewards (failed samples count with the worst reward).
    pub mean_reward: f64,
    /// Mean of the policy the samples were drawn from.
    pub mu: Vec<f64>,
    /// Covariance `Σ` of the policy the samples were drawn from (a covariance, not a standard
    /// deviation: [`IterationRecord::std_dev`] gives those).
    pub sigma: Vec<Vec<f64>>,
    /// The batch, after clipping into the bounds.
    pub samples: Vec<Vec<f64>>,
    /// Rewards of the batch; failed samples carry the worst successful reward of the batch.
    pub rewards: Vec<f64>,
    /// Weights `dᵢ` the update used.
    pub weights: Vec<f64>,
    /// Number of failed evaluations (`None` or non-finite rewards).
    pub failures: usize,
}

impl IterationRecord {
    /// The policy's standard deviation per component, `√Σ_jj`.
    pub fn std_dev(&self) -> Vec<f64> {
        (0..self.sigma.len())
            .map(|j| self.sigma[j][j].sqrt())
            .collect()
    }
}

/// Why [`search`] stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// `max_iterations` iterations were run.
    IterationLimit,
    /// `|mean batch reward| <= reward_tol`.
    RewardTolerance,
    /// `max |Δμ| < mu_tol`.
    MeanConverged,
}

/// Result of [`search`].
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SearchResult {
    /// Final mean (after the last update).
    pub mu: Vec<f64>,
    /// Final covariance (after the last update, floor included).
    pub sigma: Vec<Vec<f64>>,
    /// One record per iteration run.
    pub iterations: Vec<IterationRecord>,
    /// Total number of episode evaluations (`samples × iterations`).
    pub evaluations: usize,
    /// Why the search stopped.
    pub stop: StopReason,
}

/// Algorithm 1: reward-weighted policy search for the Gaussian high-level policy `N(μ, Σ)`.
///
/// Each iteration draws `N` samples `zᵢ = μ + L εᵢ` (`L` the Cholesky factor of `Σ`, `εᵢ`
/// standard normals from a `ChaCha8Rng` seeded once with `settings.seed`, all drawn on the
/// calling thread), clips them into the episode bounds, and scores them with **one** call to
/// [`RewardOracle::rewards`]. Failed evaluations (`None` or non-finite) get the worst successful
/// reward of the batch and are counted; if all fail, [`SearchError::AllFailed`] is returned.
/// Then `dᵢ = exp(β (Rᵢ − max R))`, `β = β₀ / (max R − min R)` ([`reward_weights`]), `(μ, Σ)` is
/// refitted by [`weighted_update`], and `covariance_floor · I` is added to `Σ` (if the weighted
/// covariance is degenerate, `Σ = floor · I`).
///
/// The update is always applied; afterwards the search stops if `|mean reward| <= reward_tol`
/// (checked first), if `max |μ_new − μ_old| < mu_tol`, or after `max_iterations`. The result
/// depends only on the settings and the episode's rewards, never on thread count.
pub fn search(
    episode: &impl RewardOracle,
    settings: &SearchSettings,
) -> Result<SearchResult, SearchError> {
    let dim = episode.dim();
    settings.validate(dim)?;
    let (lower, upper) = episode.bounds();
    if lower.len() != dim || upper.len() != dim {
        return Err(SearchError::InvalidEpisode(format!(
            "bounds have lengths {} and {}, expected {dim}",
            lower.len(),
            upper.len()
        )));
    }
    for (j, (&lo, &hi)) in lower.iter().zip(&upper).enumerate() {
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return Err(SearchError::InvalidEpisode(format!(
                "bounds[{j}] = [{lo}, {hi}]: expected lower <= upper, not NaN"
            )));
        }
    }

    let n = settings.samples;
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let mut mu = settings.mu0.clone();
    let mut sigma = settings.sigma0.clone();
    let mut iterations = Vec::with_capacity(settings.max_iterations);
    let mut evaluations = 0;
    let mut stop = StopReason::IterationLimit;

    for iteration in 0..settings.max_iterations {
        let chol = cholesky(&sigma).ok_or(SearchError::CovarianceBreakdown { iteration })?;
        let samples: Vec<Vec<f64>> = (0..n)
            .map(|_| {
                let mut z = draw_gaussian(&mut rng, &mu, &chol);
                for ((zj, &lo), &hi) in z.iter_mut().zip(&lower).zip(&upper) {
                    *zj = zj.clamp(lo, hi);
                }
                z
            })
            .collect();

        let raw = episode.rewards(&samples);
        evaluations += n;
        if raw.len() != n {
            return Err(SearchError::InvalidEpisode(format!(
                "rewards returned {} results for {n} samples",
                raw.len()
            )));
        }
        let scored: Vec<Option<f64>> = raw
            .into_iter()
            .map(|r| r.filter(|v| v.is_finite()))
            .collect();
        let failures = scored.iter().filter(|r| r.is_none()).count();
        let worst =
            scored
                .iter()
                .flatten()
                .copied()
                .reduce(f64::min)
                .ok_or(SearchError::AllFailed {
                    iteration,
                    samples: n,
                })?;
        let rewards: Vec<f64> = scored.iter().map(|r| r.unwrap_or(worst)).collect();
        let mean_reward = rewards.iter().sum::<f64>() / n as f64;

        let weights = reward_weights(&rewards, settings.beta0);
        let (new_mu, mut new_sigma) = weighted_update(&samples, &weights);
        for (j, row) in new_sigma.iter_mut().enumerate() {
            row[j] += settings.covariance_floor;
        }
        let shift = new_mu
            .iter()
            .zip(&mu)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);

        iterations.push(IterationRecord {
            mean_reward,
            mu: std::mem::replace(&mut mu, new_mu),
            sigma: std::mem::replace(&mut sigma, new_sigma),
            samples,
            rewards,
            weights,
            failures,
        });

        if settings.reward_tol.is_some_and(|t| mean_reward.abs() <= t) {
            stop = StopReason::RewardTolerance;
            break;
        }
        if settings.mu_tol.is_some_and(|t| shift < t) {
            stop = StopReason::MeanConverged;
            break;
        }
    }

    Ok(SearchResult {
        mu,
        sigma,
        iterations,
        evaluations,
        stop,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::FnRewardOracle;

    fn toy_1d() -> FnRewardOracle<impl Fn(&[f64]) -> Option<f64> + Sync + Clone> {
        FnRewardOracle::new(vec![0.0], vec![4.0], |z: &[f64]| {
            Some(-(z[0] - 1.3).powi(2))
        })
    }

    fn toy_2d() -> FnRewardOracle<impl Fn(&[f64]) -> Option<f64> + Sync + Clone> {
        FnRewardOracle::new(vec![0.0, 1.0], vec![4.0, 50.0], |z: &[f64]| {
            Some(-(z[0] - 1.0).powi(2) - 4.0 * (z[1] - 20.0).powi(2))
        })
    }

    fn settings_2d(seed: u64) -> SearchSettings {
        SearchSettings {
            mu0: vec![0.5, 10.0],
            sigma0: vec![vec![100.0, 0.0], vec![0.0, 100.0]],
            seed,
            ..SearchSettings::default()
        }
    }

    #[test]
    fn converges_on_1d_toy() {
        for seed in 0..20 {
            let settings = SearchSettings {
                seed,
                ..SearchSettings::default()
            };
            let r = search(&toy_1d(), &settings).unwrap();
            assert_eq!(r.stop, StopReason::IterationLimit);
            assert_eq!(r.iterations.len(), 15);
            assert_eq!(r.evaluations, 15 * 30);
            assert!((r.mu[0] - 1.3).abs() < 0.02, "seed {seed}: mu = {:?}", r.mu);
            // The policy contracts: final spread far below the initial one.
            assert!(r.sigma[0][0] < 0.01, "seed {seed}: sigma = {:?}", r.sigma);
            // Mean reward improves from the first to the last iteration.
            assert!(r.iterations[14].mean_reward > r.iterations[0].mean_reward);
        }
    }

    #[test]
    fn converges_on_2d_toy() {
        // The reward is dominated by z1 (weight 4, initial offset 10), so z1 converges first and
        // z0 more slowly: after the paper's 15 iterations z1 is within 0.1 for every seed and z0
        // typically within 0.1; with 30 iterations both are close for every seed.
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        for (iterations, tol0, tol1, med0, med1) in
            [(15, 1.0, 0.1, 0.1, 0.03), (30, 0.1, 0.01, 0.01, 0.002)]
        {
            let (mut e0, mut e1) = (Vec::new(), Vec::new());
            for seed in 0..20 {
                let settings = SearchSettings {
                    max_iterations: iterations,
                    ..settings_2d(seed)
                };
                let r = search(&toy_2d(), &settings).unwrap();
                assert!(
                    (r.mu[0] - 1.0).abs() < tol0 && (r.mu[1] - 20.0).abs() < tol1,
                    "{iterations} iterations, seed {seed}: mu = {:?}",
                    r.mu
                );
                assert_eq!(r.sigma[0][1], r.sigma[1][0]);
                assert!(r.iterations[iterations - 1].mean_reward > r.iterations[0].mean_reward);
                e0.push((r.mu[0] - 1.0).abs());
                e1.push((r.mu[1] - 20.0).abs());
            }
            let (m0, m1) = (median(e0), median(e1));
            assert!(
                m0 < med0 && m1 < med1,
                "{iterations} iterations: medians {m0}, {m1}"
            );
        }
    }

    #[test]
    fn samples_are_clipped_into_bounds() {
        let r = search(&toy_2d(), &settings_2d(3)).unwrap();
        let first = &r.iterations[0].samples;
        assert!(r
            .iterations
            .iter()
            .flat_map(|it| &it.samples)
            .all(|z| (0.0..=4.0).contains(&z[0]) && (1.0..=50.0).contains(&z[1])));
        // With Σ₀ = 100 I around (0.5, 10) many first-iteration samples hit the bounds exactly.
        assert!(first.iter().any(|z| z[0] == 0.0));
        assert!(first.iter().any(|z| z[1] == 1.0));
    }

    #[test]
    fn records_hold_the_policy_that_drew_them() {
        let settings = settings_2d(7);
        let r = search(&toy_2d(), &settings).unwrap();
        assert_eq!(r.iterations[0].mu, settings.mu0);
        assert_eq!(r.iterations[0].sigma, settings.sigma0);
        for k in 0..r.iterations.len() {
            let it = &r.iterations[k];
            assert_eq!(it.weights, reward_weights(&it.rewards, settings.beta0));
            let mean = it.rewards.iter().sum::<f64>() / it.rewards.len() as f64;
            assert_eq!(it.mean_reward, mean);
            let (mu, mut sigma) = weighted_update(&it.samples, &it.weights);
            for (j, row) in sigma.iter_mut().enumerate() {
                row[j] += settings.covariance_floor;
            }
            let (next_mu, next_sigma) = match r.iterations.get(k + 1) {
                Some(next) => (&next.mu, &next.sigma),
                None => (&r.mu, &r.sigma),
            };
            assert_eq!(&mu, next_mu);
            assert_eq!(&sigma, next_sigma);
        }
    }

    #[test]
    fn same_seed_same_result_different_seed_differs() {
        let a = search(&toy_2d(), &settings_2d(11)).unwrap();
        let b = search(&toy_2d(), &settings_2d(11)).unwrap();
        assert_eq!(a, b);
        let c = search(&toy_2d(), &settings_2d(12)).unwrap();
        assert_ne!(a.iterations[0].samples, c.iterations[0].samples);
        assert_ne!(a.mu, c.mu);
    }

    #[test]
    fn thread_count_does_not_change_the_result() {
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| search(&toy_2d(), &settings_2d(5)).unwrap())
        };
        let one = run(1);
        let four = run(4);
        assert_eq!(one, four);
        // Bit-identical, not merely equal under f64 `==`.
        let bits = |r: &SearchResult| -> Vec<u64> {
            r.iterations
                .iter()
                .flat_map(|it| it.rewards.iter().chain(it.samples.iter().flatten()))
                .chain(r.mu.iter())
                .chain(r.sigma.iter().flatten())
                .map(|v| v.to_bits())
                .collect()
        };
        assert_eq!(bits(&one), bits(&four));
    }

    #[test]
    fn failed_samples_get_the_worst_reward_and_are_counted() {
        // Fails (None) above 2.5 and returns NaN below 0.2: both count as failures.
        let episode = FnRewardOracle::new(vec![0.0], vec![4.0], |z: &[f64]| {
            if z[0] > 2.5 {
                None
            } else if z[0] < 0.2 {
                Some(f64::NAN)
            } else {
                Some(-(z[0] - 1.3).powi(2))
            }
        });
        let r = search(&episode, &SearchSettings::default()).unwrap();
        let mut total_failures = 0;
        for it in &r.iterations {
            let failed: Vec<bool> = it
                .samples
                .iter()
                .map(|z| z[0] > 2.5 || z[0] < 0.2)
                .collect();
            assert_eq!(it.failures, failed.iter().filter(|&&f| f).count());
            total_failures += it.failures;
            let worst_ok = it
                .samples
                .iter()
                .zip(&failed)
                .filter(|(_, &f)| !f)
                .map(|(z, _)| -(z[0] - 1.3).powi(2))
                .fold(f64::INFINITY, f64::min);
            for (reward, &f) in it.rewards.iter().zip(&failed) {
                if f {
                    assert_eq!(*reward, worst_ok);
                }
                assert!(*reward >= worst_ok);
            }
        }
        assert!(
            r.iterations[0].failures > 0,
            "Σ₀ = 100 must produce failures"
        );
        assert!(total_failures > 0);
        assert!((r.mu[0] - 1.3).abs() < 0.05, "mu = {:?}", r.mu);
    }

    #[test]
    fn all_failed_is_an_error() {
        let episode = FnRewardOracle::new(vec![0.0], vec![4.0], |_: &[f64]| None);
        assert_eq!(
            search(&episode, &SearchSettings::default()),
            Err(SearchError::AllFailed {
                iteration: 0,
                samples: 30
            })
        );
    }

    #[test]
    fn stopping_criteria() {
        // Every batch has |mean| <= 1e9: stop after the first iteration.
        let s = SearchSettings {
            reward_tol: Some(1e9),
            ..SearchSettings::default()
        };
        let r = search(&toy_1d(), &s).unwrap();
        assert_eq!(r.stop, StopReason::RewardTolerance);
        assert_eq!(r.iterations.len(), 1);
        assert_eq!(r.evaluations, 30);

        // A loose reward tolerance is reached once the policy is near the optimum.
        let s = SearchSettings {
            reward_tol: Some(0.05),
            ..SearchSettings::default()
        };
        let r = search(&toy_1d(), &s).unwrap();
        assert_eq!(r.stop, StopReason::RewardTolerance);
        let last = r.iterations.last().unwrap();
        assert!(last.mean_reward.abs() <= 0.05);
        assert!(r.iterations[..r.iterations.len() - 1]
            .iter()
            .all(|it| it.mean_reward.abs() > 0.05));

        // Mean convergence: stops early, and the last step really was below the tolerance.
        let s = SearchSettings {
            mu_tol: Some(1e-2),
            max_iterations: 100,
            ..SearchSettings::default()
        };
        let r = search(&toy_1d(), &s).unwrap();
        assert_eq!(r.stop, StopReason::MeanConverged);
        assert!(r.iterations.len() < 100);
        let last = r.iterations.last().unwrap();
        assert!((r.mu[0] - last.mu[0]).abs() < 1e-2);
        for w in r.iterations.windows(2) {
            assert!((w[1].mu[0] - w[0].mu[0]).abs() >= 1e-2);
        }
    }

    #[test]
    fn dominant_weight_collapses_covariance_to_the_floor() {
        // The first sample of every batch scores 0, the others −1; with β₀ = 700 their weights
        // are exp(−700) ≈ 1e−304, Y ≈ 0, so Σ becomes exactly floor·I and μ the first sample.
        struct FirstWins;
        impl RewardOracle for FirstWins {
            fn dim(&self) -> usize {
                1
            }
            fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
                (vec![-1e3], vec![1e3])
            }
            fn rewards(&self, samples: &[Vec<f64>]) -> Vec<Option<f64>> {
                (0..samples.len())
                    .map(|i| Some(if i == 0 { 0.0 } else { -1.0 }))
                    .collect()
            }
        }
        let s = SearchSettings {
            beta0: 700.0,
            max_iterations: 4,
            ..SearchSettings::default()
        };
        let r = search(&FirstWins, &s).unwrap();
        assert_eq!(r.iterations.len(), 4);
        for k in 1..4 {
            let it = &r.iterations[k];
            assert_eq!(it.sigma, vec![vec![s.covariance_floor]]);
            assert!((it.mu[0] - r.iterations[k - 1].samples[0][0]).abs() < 1e-12);
            // Samples now come from N(μ, 1e−6).
            assert!(it.samples.iter().all(|z| (z[0] - it.mu[0]).abs() < 1e-2));
        }
        assert_eq!(r.sigma, vec![vec![s.covariance_floor]]);
    }

    #[test]
    fn validation_errors_name_the_field() {
        let name_of = |s: &SearchSettings, dim: usize| match s.validate(dim) {
            Err(SearchError::InvalidSetting(e)) => e.path,
            other => panic!("expected InvalidSetting, got {other:?}"),
        };
        let d = SearchSettings::default();
        assert_eq!(d.validate(1), Ok(()));
        assert_eq!(settings_2d(0).validate(2), Ok(()));

        assert_eq!(
            name_of(
                &SearchSettings {
                    samples: 1,
                    ..d.clone()
                },
                1
            ),
            "samples"
        );
        assert_eq!(
            name_of(
                &SearchSettings {
                    samples: 0,
                    ..d.clone()
                },
                1
            ),
            "samples"
        );
        for beta0 in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(name_of(&SearchSettings { beta0, ..d.clone() }, 1), "beta0");
        }
        // Not positive definite, not symmetric, wrong shape.
        let bad_pd = SearchSettings {
            mu0: vec![0.0, 0.0],
            sigma0: vec![vec![1.0, 2.0], vec![2.0, 1.0]],
            ..d.clone()
        };
        assert_eq!(name_of(&bad_pd, 2), "sigma0");
        let asym = SearchSettings {
            mu0: vec![0.0, 0.0],
            sigma0: vec![vec![2.0, 0.5], vec![0.4, 2.0]],
            ..d.clone()
        };
        assert_eq!(name_of(&asym, 2), "sigma0");
        assert_eq!(
            name_of(
                &SearchSettings {
                    sigma0: vec![vec![-1.0]],
                    ..d.clone()
                },
                1
            ),
            "sigma0"
        );
        // Default settings are 1-D: wrong dims for a 2-D episode.
        assert_eq!(name_of(&d, 2), "mu0");
        assert_eq!(
            name_of(
                &SearchSettings {
                    mu0: vec![0.0, 0.0],
                    ..d.clone()
                },
                2
            ),
            "sigma0"
        );
        assert_eq!(name_of(&d, 0), "dim");
        assert_eq!(
            name_of(
                &SearchSettings {
                    mu0: vec![f64::NAN],
                    ..d.clone()
                },
                1
            ),
            "mu0"
        );
        assert_eq!(
            name_of(
                &SearchSettings {
                    max_iterations: 0,
                    ..d.clone()
                },
                1
            ),
            "max_iterations"
        );
        assert_eq!(
            name_of(
                &SearchSettings {
                    covariance_floor: 0.0,
                    ..d.clone()
                },
                1
            ),
            "covariance_floor"
        );
        assert_eq!(
            name_of(
                &SearchSettings {
                    reward_tol: Some(-1.0),
                    ..d.clone()
                },
                1
            ),
            "reward_tol"
        );
        assert_eq!(
            name_of(
                &SearchSettings {
                    mu_tol: Some(0.0),
                    ..d.clone()
                },
                1
            ),
            "mu_tol"
        );

        // The message names field, value and allowed range.
        let msg = SearchSettings {
            samples: 1,
            ..d.clone()
        }
        .validate(1)
        .unwrap_err()
        .to_string();
        assert_eq!(msg, "`samples` = 1: expected an integer >= 2");
        let msg = SearchSettings {
            beta0: -2.0,
            ..d.clone()
        }
        .validate(1)
        .unwrap_err()
        .to_string();
        assert!(
            msg.contains("beta0") && msg.contains("-2") && msg.contains("> 0"),
            "{msg}"
        );

        // search() validates against the episode dimension.
        assert!(matches!(
            search(&toy_2d(), &d),
            Err(SearchError::InvalidSetting(e)) if e.path == "mu0"
        ));
    }

    #[test]
    fn malformed_episodes_are_rejected() {
        let inverted = FnRewardOracle::new(vec![4.0], vec![0.0], |_: &[f64]| Some(0.0));
        assert!(matches!(
            search(&inverted, &SearchSettings::default()),
            Err(SearchError::InvalidEpisode(_))
        ));
        struct Short;
        impl RewardOracle for Short {
            fn dim(&self) -> usize {
                1
            }
            fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
                (vec![f64::NEG_INFINITY], vec![f64::INFINITY])
            }
            fn rewards(&self, samples: &[Vec<f64>]) -> Vec<Option<f64>> {
                vec![Some(0.0); samples.len() - 1]
            }
        }
        assert!(matches!(
            search(&Short, &SearchSettings::default()),
            Err(SearchError::InvalidEpisode(_))
        ));
    }
}
