//! `highmpc robustness`: every controller under each perturbation of the world, over levels.

use super::eval::{estimation_config, load_policy, EstimationArgs};
use super::progress::Terminal;
use super::{common_flag, experiment_error, CliResult};
use highmpc::config::Config;
use highmpc::experiments::robustness::{run_robustness, RobustnessSweep};
use highmpc::experiments::tuning::{speed_grid, TuningSettings};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct RobustnessArgs {
    /// Trained policy (safetensors from `train`) for the high-mlp controller.
    #[arg(long)]
    pub policy: PathBuf,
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
    #[arg(long, value_name = "MIN:MAX:STEP", default_value = "1:8:0.5", value_parser = parse_grid)]
    pub tuning_grid: Grid,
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

/// A grid of speeds (a newtype: clap would read a `Vec` field as a repeated option).
#[derive(Clone, Debug)]
pub struct Grid(pub Vec<f64>);

/// Parses `MIN:MAX:STEP` into the grid `MIN, MIN + STEP, …, MAX`.
fn parse_grid(s: &str) -> Result<Grid, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let nums: Result<Vec<f64>, _> = parts.iter().map(|p| p.trim().parse::<f64>()).collect();
    match nums.as_deref() {
        Ok(&[min, max, step]) if min > 0.0 && max >= min && step > 0.0 && max.is_finite() => {
            Ok(Grid(speed_grid(min, max, step)))
        }
        _ => Err(format!(
            "`{s}`: expected MIN:MAX:STEP in m/s with 0 < MIN <= MAX and STEP > 0, e.g. 1:8:0.5"
        )),
    }
}

pub fn run(args: RobustnessArgs, cfg: &Config) -> CliResult {
    let policy = load_policy(&args.policy)?;
    let mut sweep = RobustnessSweep::new(args.episodes, args.seed.unwrap_or(cfg.eval.seed));
    sweep.jobs = args.jobs;
    sweep.tuning = TuningSettings {
        grid: args.tuning_grid.0.clone(),
        starts: args.tuning_starts,
        ..TuningSettings::sweep()
    };
    let estimated = estimation_config(cfg, &args.estimation)?.estimation;
    if estimated != cfg.estimation {
        sweep.estimation = Some(estimated);
    }
    let results = run_robustness(
        cfg,
        &sweep,
        Some(&policy),
        &args.out,
        &Terminal::new(args.quiet),
    )
    .map_err(|e| experiment_error(e, common_flag))?;
    println!(
        "robustness: {} perturbations × {} levels, {} episodes per controller and level: {}/robustness.md",
        results.len(),
        results.first().map_or(0, |r| r.levels.len()),
        args.episodes,
        args.out.display()
    );
    Ok(())
}
