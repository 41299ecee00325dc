//! `highmpc robustness`: every controller under each perturbation of the world, over levels, on
//! the single gate or a track.

use super::eval::{estimation_config, load_policy, EstimationArgs};
use super::progress::Terminal;
use super::{experiment_error, CliResult};
use highmpc::config::Config;
use highmpc::experiments::eval::ControllerSpec;
use highmpc::experiments::robustness::{run_robustness, RobustnessSweep, SweepAxis};
use highmpc::experiments::tuning::{SpeedGrid, TuningSettings};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct RobustnessArgs {
    /// Trained policy (safetensors from `train`, or from `train --track` with `--track`) for
    /// the high-mlp controller; without it, the default controllers leave high-mlp out.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Controller (repeatable; as `eval --controller`). Default: high-mlp (with --policy),
    /// standard, countdown:1 (single gate only) and heuristic:tuned, tuned again in every
    /// world.
    #[arg(long = "controller")]
    pub controllers: Vec<ControllerSpec>,
    /// Sweep a track of gates instead of the single gate: a built-in (`single`, `mg2`) or a
    /// track file. An episode passes when every gate is; the controllers are high-mlp,
    /// standard and heuristic:tuned (tuned again in every world), and high-search flies with
    /// `collect.teacher.method` when named.
    #[arg(long, value_name = "NAME|FILE")]
    pub track: Option<String>,
    /// Output folder: robustness.json, robustness.md, one robustness_<key>.png/.svg per
    /// perturbation.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Episodes per controller and level (the sweep flies 37 levels × 4 controllers, and tunes
    /// heuristic:tuned at each level; the default takes about half an hour on two cores).
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// heuristic:tuned's tuning starts per candidate V, at every level (its own seed stream,
    /// never the evaluation's starts).
    #[arg(long, default_value_t = 20)]
    pub tuning_starts: usize,
    /// heuristic:tuned's candidate speeds as MIN:MAX:STEP in m/s.
    #[arg(long, value_name = "MIN:MAX:STEP", default_value = "1:8:0.5")]
    pub tuning_grid: SpeedGrid,
    /// Sweep only this perturbation (repeatable), at its default levels or at
    /// `KEY=L1,L2,…` (a nominal level is flown once for all), e.g. `--sweep delay`
    /// `--sweep wind=0,1.5,3`. Default: all nine at five levels each.
    #[arg(long, value_name = "KEY[=L1,L2,...]")]
    pub sweep: Vec<SweepAxis>,
    /// Seed of the starts and of the perturbations' draws [default: `eval.seed`].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (default: all cores); results do not depend on it.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// With `--estimate` or `--compensate-delay`, every controller is flown twice, without and
    /// with these estimators (columns `NAME + estimation`).
    #[command(flatten)]
    pub estimation: EstimationArgs,
}

pub fn run(args: RobustnessArgs, cfg: &Config) -> CliResult {
    let mut sweep = RobustnessSweep::new(args.episodes, args.seed.unwrap_or(cfg.eval.seed));
    sweep.jobs = args.jobs;
    if !args.sweep.is_empty() {
        sweep.levels = args.sweep.iter().map(SweepAxis::levels).collect();
    }
    sweep.tuning = TuningSettings {
        grid: args.tuning_grid.0.clone(),
        starts: args.tuning_starts,
        ..TuningSettings::sweep()
    };
    let estimated = estimation_config(cfg, &args.estimation)?.estimation;
    if estimated != cfg.estimation {
        sweep.estimation = Some(estimated);
    }
    let track = super::track::chosen_track(args.track.as_deref(), cfg)?;
    match args.controllers.is_empty() {
        true => sweep.default_controllers_for(args.policy.is_some(), track.is_some()),
        false => sweep.controllers = args.controllers.clone(),
    }
    let progress = Terminal::new(args.quiet);
    let policy = load_policy(args.policy.as_deref(), track.is_some())?;
    let (track, policy) = (track.as_ref(), policy.as_ref());
    let results = run_robustness(cfg, &sweep, track, policy, &args.out, &progress)
        .map_err(experiment_error)?;
    println!(
        "robustness: {} perturbations, {} levels in all, {} episodes per controller and level: {}/robustness.md",
        results.len(),
        results.iter().map(|r| r.levels.len()).sum::<usize>(),
        args.episodes,
        args.out.display()
    );
    Ok(())
}
