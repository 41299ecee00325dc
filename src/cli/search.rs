//! `highmpc search`: Algorithm 1 at one start (SPEC §5, §7).

use super::{read_input, CliError, CliResult};
use highmpc::config::Config;
use highmpc::policy::{search, SearchResult, SearchSettings};
use highmpc::solver::{SolverSettings, Start};
use highmpc::task::{
    traversal_metrics, Case, DecisionKind, GateMpc, GateRewardOracle, Mode, RewardKind,
    TraversalMetrics,
};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct SearchArgs {
    /// Start case (the JSON of `highmpc solve`; its t_tra and mode are ignored). Default:
    /// SPEC §7's fixed start.
    #[arg(long)]
    case: Option<PathBuf>,
    /// Seed of the policy's samples [default: 0, or `search.seed`].
    #[arg(long)]
    seed: Option<u64>,
    /// Samples per iteration N (>= 2) [default: 30, or `search.samples`].
    #[arg(long)]
    samples: Option<usize>,
    /// Weight temperature β0 (> 0) [default: 3, or `search.beta0`].
    #[arg(long)]
    beta0: Option<f64>,
    /// Iterations K (>= 1) [default: 15, or `search.iterations`].
    #[arg(long)]
    iterations: Option<usize>,
    /// Initial mean μ0 of t_tra [s] [default: 0.5, or `search.mu0`].
    #[arg(long)]
    mu0: Option<f64>,
    /// Initial variance Σ0 of t_tra [s²] (> 0) [default: 100, or `search.sigma0`].
    #[arg(long)]
    sigma0: Option<f64>,
    /// Reward: `paper` (SPEC §5) or `reference` (the reference code's) [default: paper, or
    /// `search.reward`].
    #[arg(long, value_enum)]
    reward: Option<RewardArg>,
    /// Learn the weight's spread α jointly with t_tra: z = (t_tra, α), α ∈ [1, 50].
    #[arg(long)]
    learn_alpha: bool,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    json: bool,
    /// Write figures (learning curves over 7 seeds for β0 ∈ {1, 3, 5}, planned trajectories)
    /// into this folder.
    #[arg(long)]
    plot: Option<PathBuf>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum RewardArg {
    Paper,
    Reference,
}

/// Solve counts of a search: samples scored, and MPC solves actually run (identical clipped
/// samples of a batch share one solve).
#[derive(Clone, Copy, Debug)]
pub struct SolveCounts {
    pub scored: usize,
    pub distinct: usize,
    /// Newton iterations of all solves.
    pub newton_iterations: usize,
}

/// Runs Algorithm 1 with the given settings from `case`; returns the result and solve counts.
pub fn run_search(
    mpc: &GateMpc,
    solver: &SolverSettings,
    case: &Case,
    settings: &SearchSettings,
    reward: RewardKind,
    decision: DecisionKind,
) -> Result<(SearchResult, SolveCounts), CliError> {
    let episode =
        GateRewardOracle::new(mpc, solver.clone(), case.quad, case.gate, reward, decision);
    let result = search(&episode, settings).map_err(|e| CliError::input(e.to_string()))?;
    let counts = SolveCounts {
        scored: episode.solves(),
        distinct: episode.distinct_solves(),
        newton_iterations: episode.iterations(),
    };
    Ok((result, counts))
}

/// High-MPC at `t_tra` and standard MPC from the start: their plans' traversal metrics.
pub fn traversal_pair(
    mpc: &mut GateMpc,
    solver: &SolverSettings,
    case: &Case,
    t_tra: f64,
) -> Result<(TraversalMetrics, TraversalMetrics, Vec<Plan>), CliError> {
    // A tight tolerance so that active bounds are met to well within the 1e-6 of the count.
    let mut solver = mpc
        .solver(
            solver
                .clone()
                .with_tolerance(1e-10)
                .with_acceptable_tolerance(1e-6),
        )
        .map_err(|e| CliError::internal(e.to_string()))?;
    let mut out = Vec::new();
    let mut plans = Vec::new();
    for mode in [Mode::High, Mode::Standard] {
        mpc.solve(
            &mut solver,
            &case.quad,
            &case.gate,
            mpc.config().weighting(mode, t_tra),
            Start::Cold,
        )
        .map_err(|e| CliError::internal(e.to_string()))?;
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
                .gate_prediction()
                .iter()
                .map(|g| mpc.config().pendulum.position(g).into())
                .collect(),
        });
    }
    Ok((out[0], out[1], plans))
}

/// A planned trajectory with the gate prediction, as plain arrays.
pub struct Plan {
    pub states: Vec<[f64; 10]>,
    pub inputs: Vec<[f64; 4]>,
    pub gate: Vec<[f64; 3]>,
}

pub fn run(args: SearchArgs, cfg: &Config) -> CliResult {
    let defaults = cfg.search_settings();
    let case = match &args.case {
        Some(path) => {
            let text = read_input(path)?;
            Case::parse_for(&text, false, &cfg.mpc_config())
                .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?
        }
        None => Case::fixed_start(),
    };
    let samples = args.samples.unwrap_or(defaults.samples);
    let beta0 = args.beta0.unwrap_or(defaults.beta0);
    let sigma0_arg = args.sigma0.unwrap_or(defaults.sigma0[0][0]);
    let iterations = args.iterations.unwrap_or(defaults.max_iterations);
    let mu0_arg = args.mu0.unwrap_or(defaults.mu0[0]);
    let seed = args.seed.unwrap_or(defaults.seed);
    if samples < 2 {
        return Err(CliError::input(format!(
            "--samples {samples}: expected an integer >= 2"
        )));
    }
    if !(beta0.is_finite() && beta0 > 0.0) {
        return Err(CliError::input(format!(
            "--beta0 {beta0}: expected a finite number > 0"
        )));
    }
    if !(sigma0_arg.is_finite() && sigma0_arg > 0.0) {
        return Err(CliError::input(format!(
            "--sigma0 {sigma0_arg}: expected a finite variance > 0"
        )));
    }
    if iterations < 1 {
        return Err(CliError::input("--iterations 0: expected an integer >= 1"));
    }
    let t_max = cfg.max_traversal_time();
    if !(mu0_arg.is_finite() && (0.0..=t_max).contains(&mu0_arg)) {
        return Err(CliError::input(format!(
            "--mu0 {mu0_arg}: expected seconds in [0, {t_max}]"
        )));
    }
    let mut mpc = GateMpc::new(cfg.mpc_config()).map_err(|e| CliError::internal(e.to_string()))?;
    let solver = cfg.solver_settings();
    let reward = match args.reward {
        Some(RewardArg::Paper) => RewardKind::Paper,
        Some(RewardArg::Reference) => RewardKind::Reference,
        None => cfg.search_reward(),
    };
    let (decision, mu0, sigma0) = if args.learn_alpha {
        let alpha0 = mpc.config().alpha;
        (
            DecisionKind::TraversalTimeAndSpread {
                alpha_bounds: (1.0, 50.0),
            },
            vec![mu0_arg, alpha0],
            vec![vec![sigma0_arg, 0.0], vec![0.0, 100.0]],
        )
    } else {
        (
            DecisionKind::TraversalTime,
            vec![mu0_arg],
            vec![vec![sigma0_arg]],
        )
    };
    let settings = SearchSettings {
        samples,
        beta0,
        mu0,
        sigma0,
        max_iterations: iterations,
        seed,
        ..defaults
    };
    let t = Instant::now();
    let (result, solves) = run_search(&mpc, &solver, &case, &settings, reward, decision)?;
    let wall_ms = t.elapsed().as_secs_f64() * 1e3;
    let t_tra = result.mu[0];
    if args.learn_alpha {
        // The traversal comparison and the figures use the learned α.
        let config = highmpc::task::MpcConfig {
            alpha: result.mu[1],
            ..mpc.config().clone()
        };
        mpc = GateMpc::new(config).map_err(|e| CliError::internal(e.to_string()))?;
    }
    let (high, standard, plans) = traversal_pair(&mut mpc, &solver, &case, t_tra)?;
    if let Some(dir) = &args.plot {
        super::figures::search_figures(
            dir, &mpc, &solver, &case, &settings, reward, decision, &result, &plans, t_tra,
        )?;
    }
    if args.json {
        let iterations: Vec<_> = result
            .iterations
            .iter()
            .map(|r| {
                serde_json::json!({
                    "mean_reward": r.mean_reward,
                    "mu": r.mu,
                    "sigma": r.sigma,
                    "failures": r.failures,
                })
            })
            .collect();
        let mut out = serde_json::json!({
            "t_tra": t_tra,
            "iterations": iterations,
            "solves": solves.scored,
            "distinct_solves": solves.distinct,
            "newton_iterations": solves.newton_iterations,
            "wall_ms": wall_ms,
            "traversal": {"high": high, "standard": standard},
            "final": {"mu": result.mu, "sigma": result.sigma},
            "stop": result.stop,
            "seed": seed,
            "config": cfg.to_toml(),
        });
        if args.learn_alpha {
            out["alpha"] = serde_json::json!(result.mu[1]);
        }
        println!("{out}");
    } else {
        println!(
            "Algorithm 1: N = {}, β0 = {}, {} iterations, {} samples scored ({} distinct MPC solves) in {:.0} ms",
            samples,
            beta0,
            result.iterations.len(),
            solves.scored,
            solves.distinct,
            wall_ms
        );
        println!(
            "{:>4} {:>12} {:>10} {:>10}",
            "iter", "mean reward", "μ", "σ"
        );
        for (i, r) in result.iterations.iter().enumerate() {
            println!(
                "{:>4} {:>12.4} {:>10.4} {:>10.4}",
                i,
                r.mean_reward,
                r.mu[0],
                r.sigma[0][0].sqrt()
            );
        }
        println!("t_tra* = {t_tra:.4} s");
        if args.learn_alpha {
            println!("α* = {:.3}", result.mu[1]);
        }
        println!(
            "at t_tra*: y–z error {:.3} m (High-MPC) vs {:.3} m (standard); inputs at a bound {:.1}% vs {:.1}%",
            high.yz_error_m,
            standard.yz_error_m,
            100.0 * high.at_bounds_fraction,
            100.0 * standard.at_bounds_fraction
        );
    }
    Ok(())
}
