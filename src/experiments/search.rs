//! Algorithm 1 at one start (docs/problem.md §5, §7): the gate search with its solve counts,
//! the traversal comparison of High-MPC at the learned `t_tra` against standard MPC, the
//! planned trajectories, and the learning curves of the figures (seeds × β0). The figures
//! themselves are drawn by [`super::figures::search_figures`].

use super::error::ExperimentError;
use crate::config::Config;
use crate::policy::{
    gradient_search, search, GradientResult, GradientSettings, SearchResult, SearchSettings,
};
use crate::solver::{SolverSettings, Start};
use crate::task::track::{TrackDecision, TrackMpc, TrackRewardOracle};
use crate::task::{
    traversal_metrics, Case, DecisionKind, Mode, MpcConfig, MpcGradientOracle, RewardKind,
    TraversalMetrics,
};
use std::time::Instant;

/// The β0 of the learning-curve figure.
pub const FIGURE_BETAS: [f64; 3] = [1.0, 3.0, 5.0];

/// Seeds per β0 of the learning-curve figure at full scale.
pub const FIGURE_SEEDS: u64 = 7;

pub use crate::task::reward::{ALPHA_BOUNDS, ALPHA_SIGMA0};

/// Solve counts of a search: samples scored, and MPC solves actually run (identical clipped
/// samples of a batch share one solve).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SolveCounts {
    /// Samples scored.
    pub scored: usize,
    /// Distinct MPC solves run.
    pub distinct: usize,
    /// Newton iterations of all solves.
    pub newton_iterations: usize,
}

/// Runs Algorithm 1 with `settings` from `case`; returns the result and the solve counts.
pub fn run_search(
    mpc: &TrackMpc,
    solver: &SolverSettings,
    case: &Case,
    settings: &SearchSettings,
    reward: RewardKind,
    decision: DecisionKind,
) -> Result<(SearchResult, SolveCounts), ExperimentError> {
    let mut episode =
        TrackRewardOracle::new(mpc, solver.clone(), case.quad, &[case.gate], 0, reward);
    if let Some(bounds) = decision.alpha_bounds() {
        episode = episode.with_alpha(bounds);
    }
    let result = search(&episode, settings)?;
    let counts = SolveCounts {
        scored: episode.solves(),
        distinct: episode.distinct_solves(),
        newton_iterations: episode.iterations(),
    };
    Ok((result, counts))
}

/// A planned trajectory with the gate prediction, as plain arrays.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Plan {
    /// States `x_0 … x_H`.
    pub states: Vec<[f64; 10]>,
    /// Inputs `u_0 … u_{H−1}`.
    pub inputs: Vec<[f64; 4]>,
    /// Predicted gate centre at every node.
    pub gate: Vec<[f64; 3]>,
}

/// High-MPC at `t_tra` against standard MPC from the same start.
#[derive(Clone, Debug, PartialEq)]
pub struct TraversalPair {
    /// High-MPC's plan at `t_tra`.
    pub high: TraversalMetrics,
    /// Standard MPC's plan.
    pub standard: TraversalMetrics,
    /// The two plans, High-MPC first.
    pub plans: Vec<Plan>,
}

/// Solves High-MPC at `t_tra` and standard MPC from `case` (cold, tight tolerance) and measures
/// their plans at the traversal.
pub fn traversal_pair(
    mpc: &mut TrackMpc,
    solver: &SolverSettings,
    case: &Case,
    t_tra: f64,
) -> Result<TraversalPair, ExperimentError> {
    // A tight tolerance so that active bounds are met to well within the 1e-6 of the count.
    let mut solver = mpc.solver(
        solver
            .clone()
            .with_tolerance(1e-10)
            .with_acceptable_tolerance(1e-6),
    )?;
    let mut out = Vec::new();
    let mut plans = Vec::new();
    for mode in [Mode::High, Mode::Standard] {
        let decision = TrackDecision::of_mode(mode, t_tra);
        let gates = [case.gate];
        mpc.solve(
            &mut solver,
            &case.quad,
            &gates,
            0,
            decision.weighting(mpc.config().alpha),
            Start::Cold,
        )?;
        out.push(traversal_metrics(
            mpc,
            solver.states(),
            solver.inputs(),
            t_tra,
        ));
        plans.push(Plan {
            states: solver.states().iter().map(|x| (*x).into()).collect(),
            inputs: solver.inputs().iter().map(|u| (*u).into()).collect(),
            gate: mpc
                .prediction(0)
                .unwrap_or(&[])
                .iter()
                .map(|g| mpc.track().gates[0].position(g).into())
                .collect(),
        });
    }
    Ok(TraversalPair {
        high: out[0],
        standard: out[1],
        plans,
    })
}

/// One learning curve: the mean reward per iteration over seeds, and its standard deviation.
#[derive(Clone, Debug, PartialEq)]
pub struct RewardCurve {
    /// The weight temperature of the curve.
    pub beta0: f64,
    /// Mean over seeds of the mean reward, per iteration.
    pub mean: Vec<f64>,
    /// Standard deviation over seeds, per iteration.
    pub std: Vec<f64>,
    /// The learned policy mean `μ` of each seed's search, seeds in order.
    pub final_mu: Vec<Vec<f64>>,
}

/// Learning curves of Algorithm 1: for each β0, searches with seeds `0..seeds` (otherwise
/// `settings`), their mean reward per iteration averaged over the seeds (up to the shortest
/// run).
#[allow(clippy::too_many_arguments)]
pub fn learning_curves(
    mpc: &TrackMpc,
    solver: &SolverSettings,
    case: &Case,
    settings: &SearchSettings,
    reward: RewardKind,
    decision: DecisionKind,
    betas: &[f64],
    seeds: u64,
) -> Result<Vec<RewardCurve>, ExperimentError> {
    let mut out = Vec::new();
    for &beta0 in betas {
        let mut runs: Vec<Vec<f64>> = Vec::new();
        let mut final_mu = Vec::new();
        for seed in 0..seeds {
            let s = SearchSettings {
                beta0,
                seed,
                ..settings.clone()
            };
            let (r, _) = run_search(mpc, solver, case, &s, reward, decision)?;
            runs.push(r.iterations.iter().map(|i| i.mean_reward).collect());
            final_mu.push(r.mu.clone());
        }
        let len = runs.iter().map(|r| r.len()).min().unwrap_or(0);
        let mut mean = vec![0.0; len];
        let mut std = vec![0.0; len];
        for i in 0..len {
            let n = runs.len() as f64;
            let m = runs.iter().map(|r| r[i]).sum::<f64>() / n;
            let v = runs.iter().map(|r| (r[i] - m).powi(2)).sum::<f64>() / n;
            mean[i] = m;
            std[i] = v.sqrt();
        }
        out.push(RewardCurve {
            beta0,
            mean,
            std,
            final_mu,
        });
    }
    Ok(out)
}

/// The gate search at one start: what to search and how.
#[derive(Clone, Debug, PartialEq)]
pub struct GateSearch {
    /// The start (its `t_tra` and mode are not used).
    pub case: Case,
    /// Algorithm 1's settings for the 1-D decision `t_tra` (`mu0 = [μ0]`, `sigma0 = [[Σ0]]`).
    pub settings: SearchSettings,
    /// The reward.
    pub reward: RewardKind,
    /// Learn the weight's spread α jointly with `t_tra`: `z = (t_tra, α)`, α within
    /// [`ALPHA_BOUNDS`], starting from the configured α with variance [`ALPHA_SIGMA0`].
    pub learn_alpha: bool,
}

impl GateSearch {
    /// The configured search (`[search]`) at the fixed start, `t_tra` alone.
    pub fn from_config(cfg: &Config) -> Self {
        Self {
            case: Case::fixed_start(),
            settings: cfg.search_settings(),
            reward: cfg.search.reward,
            learn_alpha: false,
        }
    }

    /// Checks the settings a caller typically sets (`samples`, `beta0`, `sigma0`,
    /// `max_iterations`, `mu0` within `[0, t_max]`); Algorithm 1 checks the rest.
    pub fn validate(&self, t_max: f64) -> Result<(), ExperimentError> {
        let s = &self.settings;
        if s.mu0.len() != 1 || s.sigma0.len() != 1 || s.sigma0[0].len() != 1 {
            return Err(ExperimentError::setting(
                "mu0",
                format!("{:?} / sigma0 = {:?}", s.mu0, s.sigma0),
                "the 1-D mean and variance of t_tra (α's are added by learn_alpha)",
            ));
        }
        if s.samples < 2 {
            return Err(ExperimentError::setting(
                "samples",
                s.samples,
                "an integer >= 2",
            ));
        }
        if !(s.beta0.is_finite() && s.beta0 > 0.0) {
            return Err(ExperimentError::setting(
                "beta0",
                s.beta0,
                "a finite number > 0",
            ));
        }
        let sigma0 = s.sigma0[0][0];
        if !(sigma0.is_finite() && sigma0 > 0.0) {
            return Err(ExperimentError::setting(
                "sigma0",
                sigma0,
                "a finite variance > 0",
            ));
        }
        if s.max_iterations < 1 {
            return Err(ExperimentError::setting(
                "max_iterations",
                s.max_iterations,
                "an integer >= 1",
            ));
        }
        let mu0 = s.mu0[0];
        if !(mu0.is_finite() && (0.0..=t_max).contains(&mu0)) {
            return Err(ExperimentError::setting(
                "mu0",
                mu0,
                format!("seconds in [0, {t_max}]"),
            ));
        }
        Ok(())
    }
}

/// The result of [`gate_search`].
#[derive(Clone, Debug)]
pub struct GateSearchOutcome {
    /// The learned traversal time `μ[0]` \[s\].
    pub t_tra: f64,
    /// The learned spread α (`learn_alpha` only).
    pub alpha: Option<f64>,
    /// Algorithm 1's result: per-iteration records, final distribution, stop reason.
    pub result: SearchResult,
    /// Solve counts of the search.
    pub counts: SolveCounts,
    /// Wall time of the search alone \[ms\].
    pub wall_ms: f64,
    /// High-MPC at `t_tra` against standard MPC (with the learned α, if any).
    pub traversal: TraversalPair,
    /// The settings the search ran with (2-D with `learn_alpha`).
    pub settings: SearchSettings,
    /// The decision searched.
    pub decision: DecisionKind,
    /// The MPC of the traversal comparison (the configured one, with the learned α if any).
    pub mpc: TrackMpc,
}

/// Algorithm 1 at `search.case` with the configured MPC and solver, then the traversal
/// comparison at the learned `t_tra`. Nothing is printed or written.
pub fn gate_search(
    cfg: &Config,
    search: &GateSearch,
) -> Result<GateSearchOutcome, ExperimentError> {
    search.validate(cfg.scenario.mpc.max_traversal_time())?;
    let mpc = TrackMpc::single_gate(&cfg.scenario.mpc)?;
    let solver = cfg.solver.clone();
    let (mu0, sigma0) = (search.settings.mu0[0], search.settings.sigma0[0][0]);
    let (decision, mu0, sigma0) = if search.learn_alpha {
        let alpha0 = mpc.config().alpha;
        (
            DecisionKind::TraversalTimeAndSpread {
                alpha_bounds: ALPHA_BOUNDS,
            },
            vec![mu0, alpha0],
            vec![vec![sigma0, 0.0], vec![0.0, ALPHA_SIGMA0]],
        )
    } else {
        (DecisionKind::TraversalTime, vec![mu0], vec![vec![sigma0]])
    };
    let settings = SearchSettings {
        mu0,
        sigma0,
        ..search.settings.clone()
    };
    let t = Instant::now();
    let (result, counts) = run_search(
        &mpc,
        &solver,
        &search.case,
        &settings,
        search.reward,
        decision,
    )?;
    let wall_ms = t.elapsed().as_secs_f64() * 1e3;
    let t_tra = result.mu[0];
    let alpha = search.learn_alpha.then(|| result.mu[1]);
    // The traversal comparison and the figures use the learned α.
    let (mpc, traversal) = compare_at(mpc, &solver, &search.case, t_tra, alpha)?;
    Ok(GateSearchOutcome {
        t_tra,
        alpha,
        result,
        counts,
        wall_ms,
        traversal,
        settings,
        decision,
        mpc,
    })
}

/// The traversal comparison at `t_tra`, with the MPC's α replaced by `alpha` when one was
/// learned; returns the MPC it used.
fn compare_at(
    mpc: TrackMpc,
    solver: &SolverSettings,
    case: &Case,
    t_tra: f64,
    alpha: Option<f64>,
) -> Result<(TrackMpc, TraversalPair), ExperimentError> {
    let mut mpc = match alpha {
        Some(alpha) => TrackMpc::single_gate(&MpcConfig {
            alpha,
            ..mpc.config().clone()
        })?,
        None => mpc,
    };
    let traversal = traversal_pair(&mut mpc, solver, case, t_tra)?;
    Ok((mpc, traversal))
}

/// The result of [`gradient_gate_search`].
#[derive(Clone, Debug)]
pub struct GradientSearchOutcome {
    /// The traversal time found \[s\].
    pub t_tra: f64,
    /// The spread α found (`learn_alpha` only).
    pub alpha: Option<f64>,
    /// The ascent's evaluations and stop reason.
    pub result: GradientResult,
    /// Solve counts (every evaluation is one distinct solve).
    pub counts: SolveCounts,
    /// Wall time of the search alone \[ms\].
    pub wall_ms: f64,
    /// High-MPC at `t_tra` against standard MPC (with the found α, if any).
    pub traversal: TraversalPair,
}

/// The gradient-based search at `case` with the configured MPC and solver: maximises the smooth
/// reward ([`smooth_reward`](mod@crate::task::smooth_reward)) over `t_tra` (and α within [`ALPHA_BOUNDS`] when
/// `learn_alpha`, starting from the configured α), then the traversal comparison.
pub fn gradient_gate_search(
    cfg: &Config,
    case: &Case,
    learn_alpha: bool,
    settings: &GradientSettings,
) -> Result<GradientSearchOutcome, ExperimentError> {
    let mpc = TrackMpc::single_gate(&cfg.scenario.mpc)?;
    let solver = cfg.solver.clone();
    let alpha_bounds = learn_alpha.then_some(ALPHA_BOUNDS);
    let gates = [case.gate];
    let oracle = MpcGradientOracle::new(&mpc, solver.clone(), case.quad, &gates, 0, alpha_bounds);
    let settings = GradientSettings {
        initial: if learn_alpha {
            vec![mpc.config().alpha]
        } else {
            Vec::new()
        },
        ..settings.clone()
    };
    let t = Instant::now();
    let result = gradient_search(&oracle, &settings)?;
    let wall_ms = t.elapsed().as_secs_f64() * 1e3;
    let counts = SolveCounts {
        scored: oracle.solves(),
        distinct: oracle.solves(),
        newton_iterations: oracle.iterations(),
    };
    let (t_tra, alpha) = (result.z[0], result.z.get(1).copied());
    let (_, traversal) = compare_at(mpc, &solver, case, t_tra, alpha)?;
    Ok(GradientSearchOutcome {
        t_tra,
        alpha,
        result,
        counts,
        wall_ms,
        traversal,
    })
}

/// Algorithm 1's iterations as `search --json` lists them: mean reward, mean, covariance,
/// failures.
pub fn iterations_json(iterations: &[crate::policy::IterationRecord]) -> Vec<serde_json::Value> {
    let json = |r: &crate::policy::IterationRecord| {
        serde_json::json!({
            "mean_reward": r.mean_reward, "mu": r.mu, "sigma": r.sigma, "failures": r.failures,
        })
    };
    iterations.iter().map(json).collect()
}

impl GateSearchOutcome {
    /// The JSON of `highmpc search --json`.
    pub fn json(&self, cfg: &Config) -> serde_json::Value {
        let (result, solves) = (&self.result, &self.counts);
        let iterations = iterations_json(&result.iterations);
        let mut json = serde_json::json!({
            "method": "wml",
            "t_tra": self.t_tra,
            "iterations": iterations,
            "solves": solves.scored,
            "distinct_solves": solves.distinct,
            "newton_iterations": solves.newton_iterations,
            "wall_ms": self.wall_ms,
            "traversal": {"high": self.traversal.high, "standard": self.traversal.standard},
            "final": {"mu": result.mu, "sigma": result.sigma},
            "stop": result.stop,
            "seed": self.settings.seed,
            "config": cfg.to_toml(),
        });
        if let Some(alpha) = self.alpha {
            json["alpha"] = serde_json::json!(alpha);
        }
        json
    }

    /// The plain-text summary of `highmpc search`.
    pub fn text(&self) -> String {
        let (result, solves, mut s) = (&self.result, &self.counts, String::new());
        push_line!(
            s,
            "Algorithm 1: N = {}, β0 = {}, {} iterations, {} samples scored ({} distinct MPC solves) in {:.0} ms",
            self.settings.samples,
            self.settings.beta0,
            result.iterations.len(),
            solves.scored,
            solves.distinct,
            self.wall_ms
        );
        push_line!(
            s,
            "{:>4} {:>12} {:>10} {:>10}",
            "iter",
            "mean reward",
            "μ",
            "σ"
        );
        for (i, r) in result.iterations.iter().enumerate() {
            let sd = r.sigma[0][0].sqrt();
            push_line!(
                s,
                "{i:>4} {:>12.4} {:>10.4} {sd:>10.4}",
                r.mean_reward,
                r.mu[0]
            );
        }
        push_line!(s, "t_tra* = {:.4} s", self.t_tra);
        if let Some(alpha) = self.alpha {
            push_line!(s, "α* = {alpha:.3}");
        }
        s + &self.traversal.text()
    }
}

impl GradientSearchOutcome {
    /// The JSON of `highmpc search --method gradient --json`.
    pub fn json(&self, cfg: &Config) -> serde_json::Value {
        let counts = &self.counts;
        let mut json = serde_json::json!({
            "method": "gradient",
            "t_tra": self.t_tra,
            "reward": self.result.reward,
            "evaluations": self.result.records,
            "stop": self.result.stop,
            "solves": counts.scored,
            "distinct_solves": counts.distinct,
            "newton_iterations": counts.newton_iterations,
            "wall_ms": self.wall_ms,
            "traversal": {"high": self.traversal.high, "standard": self.traversal.standard},
            "config": cfg.to_toml(),
        });
        if let Some(alpha) = self.alpha {
            json["alpha"] = serde_json::json!(alpha);
        }
        json
    }

    /// The plain-text summary of `highmpc search --method gradient`.
    pub fn text(&self) -> String {
        let (counts, mut s) = (&self.counts, String::new());
        push_line!(
            s,
            "gradient search: {} MPC solves ({} Newton iterations) in {:.1} ms, stop: {:?}",
            counts.distinct,
            counts.newton_iterations,
            self.wall_ms,
            self.result.stop
        );
        push_line!(
            s,
            "{:>4} {:>10} {:>12} {:>12}",
            "eval",
            "t_tra",
            "reward",
            "dR/dt_tra"
        );
        for (i, r) in self.result.records.iter().enumerate() {
            let value = r.reward.map_or("failed".into(), |v| format!("{v:.4}"));
            let grad = r
                .gradient
                .first()
                .map_or(String::new(), |g| format!("{g:.4}"));
            push_line!(s, "{i:>4} {:>10.4} {value:>12} {grad:>12}", r.z[0]);
        }
        push_line!(
            s,
            "t_tra* = {:.4} s (smooth reward {:.4})",
            self.t_tra,
            self.result.reward
        );
        if let Some(alpha) = self.alpha {
            push_line!(s, "α* = {alpha:.3}");
        }
        s + &self.traversal.text()
    }
}

impl TraversalPair {
    /// High-MPC's plan against standard MPC's: the y–z errors at the `t_tra*` node and where
    /// each plan crosses the gate plane (standard MPC's fair reading), the inputs at a bound.
    pub fn text(&self) -> String {
        let (high, standard, mut s) = (&self.high, &self.standard, String::new());
        push_line!(
            s,
            "at t_tra*: y–z error {:.3} m (High-MPC) vs {:.3} m (standard); inputs at a bound {:.1}% vs {:.1}%",
            high.yz_error_m,
            standard.yz_error_m,
            100.0 * high.at_bounds_fraction,
            100.0 * standard.at_bounds_fraction
        );
        let e = |m: &crate::task::TraversalMetrics| {
            m.yz_error_at_crossing_m
                .map_or("no crossing".to_string(), |e| format!("{e:.3} m"))
        };
        push_line!(
            s,
            "where each plan crosses the gate plane: y–z error {} (High-MPC) vs {} (standard)",
            e(high),
            e(standard)
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(r: Result<(), ExperimentError>) -> &'static str {
        match r {
            Err(ExperimentError::Setting { field, .. }) => field,
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn settings_are_named_by_their_fields() {
        let cfg = Config::default();
        let ok = GateSearch::from_config(&cfg);
        assert!(ok.validate(4.0).is_ok());
        let with = |f: &dyn Fn(&mut SearchSettings)| {
            let mut s = ok.clone();
            f(&mut s.settings);
            s.validate(4.0)
        };
        assert_eq!(field(with(&|s| s.samples = 1)), "samples");
        assert_eq!(field(with(&|s| s.beta0 = 0.0)), "beta0");
        assert_eq!(field(with(&|s| s.sigma0 = vec![vec![-1.0]])), "sigma0");
        assert_eq!(field(with(&|s| s.max_iterations = 0)), "max_iterations");
        assert_eq!(field(with(&|s| s.mu0 = vec![4.5])), "mu0");
        assert_eq!(field(with(&|s| s.mu0 = vec![0.5, 1.0])), "mu0");
        let e = with(&|s| s.samples = 1).unwrap_err();
        assert_eq!(e.to_string(), "samples = 1: expected an integer >= 2");
        assert!(e.is_input());
    }

    #[test]
    fn a_small_search_counts_its_solves_and_compares_the_plans() {
        let cfg = Config::default();
        let mut s = GateSearch::from_config(&cfg);
        s.settings.samples = 4;
        s.settings.max_iterations = 2;
        let out = gate_search(&cfg, &s).unwrap();
        assert_eq!(out.result.iterations.len(), 2);
        assert_eq!(out.counts.scored, 8);
        assert!(out.counts.distinct <= out.counts.scored && out.counts.distinct > 0);
        assert!(out.counts.newton_iterations > 0);
        assert_eq!(out.t_tra, out.result.mu[0]);
        assert_eq!(out.alpha, None);
        assert_eq!(out.traversal.plans.len(), 2);
        let h = cfg.scenario.mpc.horizon;
        assert_eq!(out.traversal.plans[0].states.len(), h + 1);
        assert_eq!(out.traversal.plans[0].inputs.len(), h);
        // Learning α adds the second coordinate.
        s.learn_alpha = true;
        let out = gate_search(&cfg, &s).unwrap();
        assert_eq!(out.settings.mu0.len(), 2);
        let alpha = out.alpha.unwrap();
        assert!((ALPHA_BOUNDS.0..=ALPHA_BOUNDS.1).contains(&alpha));
        assert_eq!(out.mpc.config().alpha, alpha);
    }
}
