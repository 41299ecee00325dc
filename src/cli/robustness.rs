//! `highmpc robustness`: every controller under each perturbation of the world, over levels.

use super::eval::load_policy;
use super::progress::Terminal;
use super::{common_flag, experiment_error, CliResult};
use highmpc::config::Config;
use highmpc::experiments::robustness::{run_robustness, RobustnessSweep};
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
    /// Episodes per controller and level (the sweep flies 37 levels × 3 controllers; the
    /// default takes about ten minutes on two cores).
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Seed of the starts and of the perturbations' draws [default: `eval.seed`].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (default: all cores); results do not depend on it.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: RobustnessArgs, cfg: &Config) -> CliResult {
    let policy = load_policy(&args.policy)?;
    let mut sweep = RobustnessSweep::new(args.episodes, args.seed.unwrap_or(cfg.eval.seed));
    sweep.jobs = args.jobs;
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
