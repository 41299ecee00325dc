//! `highmpc search`: Algorithm 1 at one start (docs/problem.md §5, §7).

use super::{experiment_error, print_result, read_input, CliError, CliResult};
use highmpc::config::Config;
use highmpc::experiments::figures::search_figures;
use highmpc::experiments::search::{gate_search, gradient_gate_search, GateSearch, FIGURE_SEEDS};
use highmpc::experiments::track::{
    track_gradient_search_at, track_search_at, track_search_json, track_search_text,
};
use highmpc::policy::GradientSettings;
use highmpc::task::track::TrackSearchSettings;
use highmpc::task::{Case, RewardKind};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct SearchArgs {
    /// Start case (the JSON of `highmpc solve`; its t_tra and mode are not used, but the whole
    /// case is checked). Default: docs/problem.md §7's fixed start.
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
    /// Reward: `paper` (docs/problem.md §5) or `reference` (the reference code's) [default:
    /// paper, or `search.reward`].
    #[arg(long, value_enum)]
    reward: Option<RewardArg>,
    /// Learn the weight's spread α jointly with t_tra: z = (t_tra, α), α ∈ [1, 50].
    #[arg(long)]
    learn_alpha: bool,
    /// How to search: `wml` (Algorithm 1, reward-weighted maximum likelihood over sampled
    /// solves) or `gradient` (multi-start gradient ascent of a reward smooth in t_tra, its
    /// gradient from the MPC's sensitivities: a few solves instead of hundreds; the Algorithm 1
    /// options do not apply).
    #[arg(long, value_enum, default_value = "wml")]
    method: super::MethodArg,
    /// Search on a track of gates (a built-in one, `mg2`, or a TOML track file; see `highmpc
    /// track`): multi-start Algorithm 1 (or, with --method gradient, gradient ascent through the
    /// sensitivities) over one traversal time per gate ahead, from the
    /// mirrored start (or --case: {"quad": [10], "gates": [[theta, theta_dot], ...]}); the
    /// other Algorithm 1 options do not apply.
    #[arg(long, value_name = "NAME|FILE")]
    track: Option<String>,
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

pub fn run(args: SearchArgs, cfg: &Config) -> CliResult {
    if let Some(track) = super::track::chosen_track(args.track.as_deref(), cfg)? {
        if args.plot.is_some() || args.learn_alpha {
            return Err(CliError::input(
                "--track searches the traversal times of the gates ahead: --plot and \
                 --learn-alpha are for the single gate",
            ));
        }
        let start = super::track::start_of(&track, args.case.as_deref())?;
        let settings = TrackSearchSettings {
            seed: args.seed.unwrap_or(0),
            ..TrackSearchSettings::default()
        };
        if args.method == super::MethodArg::Gradient {
            let out = track_gradient_search_at(cfg, &track, &start, &settings)
                .map_err(experiment_error)?;
            return print_result(
                args.json,
                || out.json(cfg, &track, &start, &settings),
                || out.text(&track),
            );
        }
        let out = track_search_at(cfg, &track, &start, &settings).map_err(experiment_error)?;
        return print_result(
            args.json,
            || track_search_json(cfg, &track, &start, &settings, &out),
            || track_search_text(&track, &out),
        );
    }
    let mut search = GateSearch::from_config(cfg);
    if let Some(path) = &args.case {
        let text = read_input(path)?;
        search.case = Case::parse_for(&text, false, &cfg.scenario.mpc)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
    }
    let s = &mut search.settings;
    s.samples = args.samples.unwrap_or(s.samples);
    s.beta0 = args.beta0.unwrap_or(s.beta0);
    s.max_iterations = args.iterations.unwrap_or(s.max_iterations);
    s.seed = args.seed.unwrap_or(s.seed);
    if let Some(mu0) = args.mu0 {
        s.mu0 = vec![mu0];
    }
    if let Some(sigma0) = args.sigma0 {
        s.sigma0 = vec![vec![sigma0]];
    }
    search.reward = match args.reward {
        Some(RewardArg::Paper) => RewardKind::Paper,
        Some(RewardArg::Reference) => RewardKind::Reference,
        None => search.reward,
    };
    search.learn_alpha = args.learn_alpha;
    if args.method == super::MethodArg::Gradient {
        if args.plot.is_some() {
            return Err(CliError::input(
                "--plot draws Algorithm 1's learning curves: it needs --method wml",
            ));
        }
        let out = gradient_gate_search(
            cfg,
            &search.case,
            search.learn_alpha,
            &GradientSettings::default(),
        )
        .map_err(experiment_error)?;
        return print_result(args.json, || out.json(cfg), || out.text());
    }
    let out = gate_search(cfg, &search).map_err(experiment_error)?;
    if let Some(dir) = &args.plot {
        search_figures(cfg, &search, &out, FIGURE_SEEDS, dir).map_err(experiment_error)?;
    }
    print_result(args.json, || out.json(cfg), || out.text())
}
