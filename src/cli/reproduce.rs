//! `highmpc reproduce`: the main job — every result of the paper, end to end, with a report.

use super::progress::Terminal;
use super::{common_flag, experiment_error, CliResult};
use highmpc::config::Config;
use highmpc::experiments::reproduce::{reproduce, Reproduction};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ReproduceArgs {
    /// Output folder: report.md, results.json, figures, data/, policy.safetensors.
    #[arg(long, value_name = "DIR", default_value = "out/reproduce")]
    pub out: PathBuf,
    /// Reduced scale (three to four minutes on two cores): 10 000 samples, 1000 epochs, 100
    /// evaluation episodes, 3 seeds per learning curve. The report says so.
    #[arg(long)]
    pub quick: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Seed of collection, training and evaluation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Override the number of collected samples (default 40 000, --quick 10 000).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Override the training epochs (default 1000, also with --quick).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Override the evaluation episodes per controller (default 500, --quick 100).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// The teacher of the data collection (and of the `high-search` controller): `wml`
    /// (Algorithm 1) or `gradient` (gradient ascent through the MPC's sensitivities)
    /// [default: `collect.teacher.method`]. Recorded in the run's config.toml.
    #[arg(long, value_enum)]
    pub teacher: Option<super::collect::TeacherArg>,
}

pub fn run(args: ReproduceArgs, cfg: &Config) -> CliResult {
    let mut cfg = cfg.clone();
    if let Some(t) = args.teacher {
        cfg.collect.teacher.method = t.into();
    }
    let cfg = &cfg;
    let run = Reproduction {
        out: args.out.clone(),
        quick: args.quick,
        jobs: args.jobs,
        seed: args.seed,
        samples: args.samples,
        epochs: args.epochs,
        episodes: args.episodes,
        invocation: format!(
            "highmpc reproduce{}{}",
            if args.quick { " --quick" } else { "" },
            match args.teacher {
                Some(super::collect::TeacherArg::Gradient) => " --teacher gradient",
                _ => "",
            }
        ),
        rerun: "highmpc --config config.toml reproduce".into(),
    };
    let r = reproduce(cfg, &run, &Terminal::new(false))
        .map_err(|e| experiment_error(e, common_flag))?;
    println!(
        "reproduce finished in {:.0} s: {}/report.md — t_tra* = {:.3} s; high-mlp passes {:.1} %, standard {:.1} %",
        r.total_s,
        args.out.display(),
        r.t_tra,
        100.0 * r.high_mlp_pass_rate,
        100.0 * r.standard_pass_rate
    );
    Ok(())
}
