//! Policy search over a decision vector (Algorithm 1 of Song & Scaramuzza 2020).
//!
//! This layer knows nothing of MPC or gates. It only knows a [`RewardOracle`]: something that maps a
//! batch of decision vectors `z ∈ ℝᵈ` (inside box bounds) to scalar rewards. The high-level
//! policy is a Gaussian `N(μ, Σ)` over `z`; [`search`] improves it by reward-weighted regression:
//!
//! 1. draw `N` samples `zᵢ ~ N(μ, Σ)` and clip them into the bounds,
//! 2. score the batch with one call to [`RewardOracle::rewards`],
//! 3. weight `dᵢ = exp(β (Rᵢ − max R))`, `β = β₀ / (max R − min R)` ([`reward_weights`]),
//! 4. refit `μ`, `Σ` to the weighted samples ([`weighted_update`]) and add `floor·I` to `Σ`.
//!
//! All randomness is drawn sequentially on the calling thread from a `ChaCha8Rng` seeded with
//! [`SearchSettings::seed`], before the batch is scored, so results depend only on the seed and
//! never on the number of threads an episode uses internally.
//!
//! A decision variable of your own, here the maximiser of a 1-D function:
//!
//! ```
//! use highmpc::policy::{search, FnRewardOracle, SearchSettings};
//!
//! let episode = FnRewardOracle::new(vec![0.0], vec![4.0], |z: &[f64]| Some(-(z[0] - 1.3).powi(2)));
//! let result = search(&episode, &SearchSettings::default())?;
//! assert!((result.mu[0] - 1.3).abs() < 0.05);
//! # Ok::<(), highmpc::policy::SearchError>(())
//! ```

mod gaussian;
pub mod gradient;
mod search;

pub use gaussian::{
    cholesky, diagonal, draw_gaussian, reward_weights, weighted_update, DEGENERATE_Y,
};
pub use gradient::{
    gradient_search, GradientError, GradientOracle, GradientRecord, GradientResult,
    GradientSettings, GradientStop,
};
pub use search::{search, IterationRecord, SearchError, SearchResult, SearchSettings, StopReason};

/// How a high-level decision is searched at one state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SearchMethod {
    /// Algorithm 1: reward-weighted maximum likelihood over sampled solves ([`search`]).
    #[default]
    Wml,
    /// Multi-start gradient ascent of a reward smooth in the decision, its gradient from the
    /// MPC's sensitivities ([`gradient_search`]).
    Gradient,
}

impl crate::param::Schema for SearchMethod {}

impl SearchMethod {
    /// The name in the configuration, on the command line and in JSON (`wml`, `gradient`).
    pub fn as_str(self) -> &'static str {
        match self {
            SearchMethod::Wml => "wml",
            SearchMethod::Gradient => "gradient",
        }
    }
}

use rayon::prelude::*;

/// Scores a batch of decision vectors.
///
/// Implementations may evaluate the batch in parallel internally (e.g. with rayon), but the
/// result must depend only on the samples, and `rewards(samples)\[i\]` must belong to
/// `samples\[i\]`.
pub trait RewardOracle: Sync {
    /// Dimension `d` of the decision vector.
    fn dim(&self) -> usize;

    /// Box bounds `(lower, upper)`, each of length [`RewardOracle::dim`]. Samples are clipped into
    /// them before they are scored. Infinite bounds are allowed; `lower\[j\] <= upper\[j\]`.
    fn bounds(&self) -> (Vec<f64>, Vec<f64>);

    /// One result per sample, in order: `Some(reward)` (higher is better), or `None` if that
    /// evaluation failed. Non-finite rewards are treated as failures by [`search`].
    fn rewards(&self, samples: &[Vec<f64>]) -> Vec<Option<f64>>;
}

/// A [`RewardOracle`] built from a per-sample reward function, evaluated in parallel with rayon.
///
/// Handy for toy problems and tests; the output order always matches the input order.
#[derive(Clone, Debug)]
pub struct FnRewardOracle<F> {
    lower: Vec<f64>,
    upper: Vec<f64>,
    f: F,
}

impl<F> FnRewardOracle<F>
where
    F: Fn(&[f64]) -> Option<f64> + Sync,
{
    /// An episode of dimension `lower.len()` with bounds `\[lower, upper\]` and reward `f(z)`.
    pub fn new(lower: Vec<f64>, upper: Vec<f64>, f: F) -> Self {
        Self { lower, upper, f }
    }
}

impl<F> RewardOracle for FnRewardOracle<F>
where
    F: Fn(&[f64]) -> Option<f64> + Sync,
{
    fn dim(&self) -> usize {
        self.lower.len()
    }

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.lower.clone(), self.upper.clone())
    }

    fn rewards(&self, samples: &[Vec<f64>]) -> Vec<Option<f64>> {
        samples.par_iter().map(|z| (self.f)(z)).collect()
    }
}
