//! `highmpc difficulty`: the map of task parameters where the traversal time's choice matters.

use super::eval::load_policy;
use super::progress::Terminal;
use super::{experiment_error, print_result, CliError, CliResult};
use highmpc::config::Config;
use highmpc::experiments::difficulty as d;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct DifficultyArgs {
    /// An axis KEY=V1,V2,… (repeatable): a configuration key of `highmpc config` under
    /// scenario. (the task: the MPC's model and the world) or perturbation. (the world only),
    /// KEY[I] for one entry of an array, ±V for a [lo, hi] range set to [−V, V]. Each axis is
    /// swept alone around the configuration (its own value added). Default:
    /// scenario.gate.length=1,1.5,3, scenario.start.theta=±0.75,±1.5,±3,
    /// scenario.input_upper[0]=12,14,16, scenario.gate.pivot[0]=0.5,1,3. On a track, also keys
    /// under track. (track.gate[I].KEY, track.gate[*].KEY for every gate); default: every gate's
    /// cord length (or sliding speed), the last gate's distance from the one before, the thrust.
    #[arg(long = "axis", value_name = "KEY=V1,V2,…")]
    pub axes: Vec<String>,
    /// Evaluation starts per cell (the same for every controller in a cell). high-search costs
    /// about 3 s of one core per start.
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Seed of the evaluation starts [default: `eval.seed`].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Controller (repeatable) [default: high-search, standard, heuristic:tuned, and high-mlp
    /// with --policy].
    #[arg(long = "controller", value_name = "NAME")]
    pub controllers: Vec<String>,
    /// Policy for high-mlp (trained on the nominal task, on a track that track's; not retrained).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// heuristic:tuned's tuning starts per candidate V, in every cell (their own seed stream).
    #[arg(long, default_value_t = 20)]
    pub tuning_starts: usize,
    /// heuristic:tuned's candidate speeds as MIN:MAX:STEP in m/s.
    #[arg(long, value_name = "MIN:MAX:STEP", default_value = "1:8:0.5")]
    pub tuning_grid: String,
    /// Worker threads (default: all cores); results do not depend on it.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output folder: difficulty.json, difficulty.md, difficulty.png/.svg.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Print the result as JSON instead of a one-line summary.
    #[arg(long)]
    pub json: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Map a track of gates (`mg2` or a track file; default: the configuration's `[track]`,
    /// else the single gate): a start passes when it passes every gate; high-search searches
    /// every --search-every steps.
    #[arg(long, value_name = "NAME|FILE")]
    pub track: Option<String>,
    /// On a track, high-search searches every this many steps.
    #[arg(long, default_value_t = 5)]
    pub search_every: usize,
}

pub fn run(args: DifficultyArgs, cfg: &Config) -> CliResult {
    let cfg = &Config {
        track: super::track::chosen_track(args.track.as_deref(), cfg)?,
        ..cfg.clone()
    };
    let text = d::SweepText {
        axes: &args.axes,
        controllers: &args.controllers,
        with_policy: args.policy.is_some(),
        grid: &args.tuning_grid,
        tuning_starts: args.tuning_starts,
    };
    let mut sweep = text
        .sweep(cfg, args.episodes, args.seed.unwrap_or(cfg.eval.seed))
        .map_err(experiment_error)?;
    sweep.jobs = args.jobs;
    sweep.search_every = args.search_every;
    sweep.policy_label = args.policy.as_ref().map(|p| p.display().to_string());
    let policy = load_policy(args.policy.as_deref(), cfg.track.is_some())?;
    let progress = Terminal::new(args.quiet);
    let r = d::run_difficulty(cfg, &sweep, policy.as_ref(), &args.out, &progress)
        .map_err(experiment_error)?;
    let json = serde_json::to_string_pretty(&r).map_err(|e| CliError::internal(e.to_string()))?;
    let out = args.out.display();
    print_result(
        args.json,
        || json,
        || format!("difficulty: {}: {out}/difficulty.md\n", r.summary()),
    )
}
