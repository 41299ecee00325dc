//! `highmpc reproduce`: the main job — every result of the paper, end to end, with a report.

use super::progress::Terminal;
use super::{experiment_error, CliResult};
use highmpc::config::Config;
use highmpc::experiments::collect::TrackTeacher;
use highmpc::experiments::eval::ControllerSpec;
use highmpc::experiments::reproduce::{
    reproduce, Reproduction, ReproductionResults, ReproductionTask,
};
use std::path::{Path, PathBuf};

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
    /// Override the number of collected samples (default 40 000, --quick 10 000; with
    /// --track, the episodes that many control steps fill).
    #[arg(long, value_parser = super::at_least_one)]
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
    pub teacher: Option<super::MethodArg>,
    /// Reproduce on a track of gates instead (`mg2`, or a track file with two gates ahead):
    /// the search at the mirrored start (one start against several, the reward landscape),
    /// collection, training and the evaluation of high-mlp, high-search, standard, heuristic
    /// and heuristic:tuned, in its own report. Default scale: 64 collection episodes, 1000
    /// epochs, 500 evaluation episodes (20 for high-search, which searches every 5 steps);
    /// --quick: 12, 300, 100 (4); --teacher sets the collection's teacher and high-search's
    /// method; --samples N collects as many episodes as N control steps fill.
    #[arg(long, value_name = "NAME|FILE")]
    pub track: Option<String>,
    /// With --track: override the collection episodes.
    #[arg(long, conflicts_with = "samples")]
    pub collect_episodes: Option<usize>,
    /// With `--estimate` or `--compensate-delay`, the short robustness sweep flies every
    /// controller without and with these estimators (columns `NAME + estimation`); the
    /// collection, training and evaluation stay without them. Single gate only.
    #[command(flatten)]
    pub estimation: super::eval::EstimationArgs,
}

impl ReproduceArgs {
    /// `--quick` and `--teacher gradient` as typed, for the report's command line.
    fn flags(&self) -> String {
        let quick = if self.quick { " --quick" } else { "" };
        match self.teacher {
            Some(super::MethodArg::Gradient) => format!("{quick} --teacher gradient"),
            _ => quick.to_string(),
        }
    }
}

pub fn run(args: ReproduceArgs, cfg: &Config) -> CliResult {
    let track = super::track::chosen_track(args.track.as_deref(), cfg)?;
    let mut cfg = cfg.clone();
    let (task, collect, out, invocation) = match track {
        None => {
            super::track::track_only("--collect-episodes", args.collect_episodes.is_some())?;
            if let Some(t) = args.teacher {
                cfg.collect.teacher.method = t.into();
            }
            let estimated = super::eval::estimation_config(&cfg, &args.estimation)?.estimation;
            let estimation = (estimated != cfg.estimation).then_some(estimated);
            let invocation =
                format!("highmpc reproduce{}", args.flags()) + &args.estimation.flags();
            let task = ReproductionTask::SingleGate { estimation };
            (task, args.samples, args.out.clone(), invocation)
        }
        Some(track) => {
            if !args.estimation.estimate.is_empty() || args.estimation.compensate_delay.is_some() {
                return Err(super::CliError::input(
                    "reproduce --track has no robustness sweep: --estimate and --compensate-delay \
                     are for the single gate's (fly a track with them: eval --track NAME \
                     --estimate ...)",
                ));
            }
            let collect = (args.samples)
                .map(|n| TrackTeacher::episodes_for_samples(&cfg, &track, n))
                .or(args.collect_episodes);
            let out = if args.out == Path::new("out/reproduce") {
                PathBuf::from(format!("out/reproduce-{}", track.name))
            } else {
                args.out.clone()
            };
            let invocation = match &args.track {
                Some(typed) => format!("highmpc reproduce --track {typed}{}", args.flags()),
                None => format!(
                    "highmpc reproduce{} (the configuration's [track])",
                    args.flags()
                ),
            };
            // The teacher is the track's own setting: the configuration keeps its
            // `collect.teacher.method`.
            let teacher = args.teacher.map_or(cfg.collect.teacher.method, Into::into);
            (
                ReproductionTask::Track { track, teacher },
                collect,
                out,
                invocation,
            )
        }
    };
    let run = Reproduction {
        out: out.clone(),
        task,
        quick: args.quick,
        jobs: args.jobs,
        seed: args.seed,
        collect,
        epochs: args.epochs,
        episodes: args.episodes,
        invocation,
        rerun: "highmpc --config config.toml reproduce".into(),
    };
    let r = reproduce(&cfg, &run, &Terminal::new(false)).map_err(experiment_error)?;
    match &r.results {
        ReproductionResults::SingleGate(results) => println!(
            "reproduce finished in {:.0} s: {}/report.md — t_tra* = {:.3} s; high-mlp passes {:.1} %, standard {:.1} %",
            r.total_s,
            out.display(),
            results.algorithm1.t_tra,
            100.0 * r.results.pass_rate(&ControllerSpec::HighMlp.name()),
            100.0 * r.results.pass_rate(&ControllerSpec::Standard.name())
        ),
        ReproductionResults::Track(results) => {
            println!(
                "reproduce --track finished in {:.0} s: {}/report.md",
                r.total_s,
                out.display()
            );
            for c in &results.evaluation {
                println!(
                    "  {}: all gates {:.1} % [{:.1}, {:.1}] of {} episodes",
                    c.name,
                    100.0 * c.pass_rate,
                    100.0 * c.pass_rate_ci95[0],
                    100.0 * c.pass_rate_ci95[1],
                    c.episodes
                );
            }
        }
    }
    Ok(())
}
