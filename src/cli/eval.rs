//! `highmpc eval` and `highmpc fly`: closed-loop evaluation and single flights.

use super::figures::{flight_of, write_flight};
use super::progress::Progress;
use super::{read_input, CliError, CliResult};
use highmpc::config::Config;
use highmpc::experiments::eval::{
    evaluate, evaluation_starts, fly, ClosedLoop, ControllerReport, ControllerSpec,
};
use highmpc::learn::MlpPolicy;
use highmpc::task::{Case, GateMpc};
use std::path::{Path, PathBuf};

fn parse_controller(s: &str) -> Result<ControllerSpec, String> {
    s.parse()
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Trained policy (safetensors from `train`); needed by the `high-mlp` controller.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Episodes per controller (the same random starts for every controller) [default: 500,
    /// or `eval.episodes`].
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Seed of the random starts [default: `eval.seed`].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Controller (repeatable): high-mlp, high-search (Algorithm 1 online: slow), standard,
    /// countdown:T. Default: high-mlp (with --policy) and standard.
    #[arg(long = "controller", value_parser = parse_controller)]
    pub controllers: Vec<ControllerSpec>,
    /// Worker threads (default: all cores); results do not depend on it, timings do.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

/// Loads a policy file; errors name the file.
pub fn load_policy(path: &Path) -> Result<MlpPolicy, CliError> {
    MlpPolicy::load(path).map_err(|e| CliError::input(e.to_string()))
}

/// The closed loop as configured.
pub fn closed_loop(cfg: &Config) -> ClosedLoop {
    ClosedLoop {
        sim: cfg.sim_config(),
        solver: cfg.solver_settings(),
        teacher: cfg.teacher_settings(),
    }
}

/// Evaluates controllers over the same starts.
pub fn run_evaluation(
    cfg: &Config,
    controllers: &[ControllerSpec],
    policy: Option<&MlpPolicy>,
    episodes: usize,
    seed: u64,
    jobs: Option<usize>,
    quiet: bool,
) -> Result<Vec<ControllerReport>, CliError> {
    if episodes == 0 {
        return Err(CliError::input("--episodes 0: expected an integer >= 1"));
    }
    if controllers.contains(&ControllerSpec::HighMlp) && policy.is_none() {
        return Err(CliError::input(
            "controller high-mlp needs --policy FILE (a .safetensors from `highmpc train`)",
        ));
    }
    let mpc = GateMpc::new(cfg.mpc_config()).map_err(|e| CliError::internal(e.to_string()))?;
    let starts = evaluation_starts(&cfg.start_distribution(), seed, episodes);
    let setup = closed_loop(cfg);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()
        .map_err(|e| CliError::internal(e.to_string()))?;
    let mut reports = Vec::new();
    for spec in controllers {
        let progress = Progress::new(&spec.name(), "episodes", episodes as u64, quiet);
        let (report, _) = pool
            .install(|| {
                evaluate(&mpc, *spec, policy, &setup, &starts, &|| {
                    progress.advance(1, "")
                })
            })
            .map_err(CliError::input)?;
        progress.finish();
        reports.push(report);
    }
    Ok(reports)
}

/// The evaluation as a Markdown table.
pub fn table(reports: &[ControllerReport]) -> String {
    let mut s = String::from(
        "| controller | episodes | pass rate | miss median / p95 [m] | no crossing | crossing time [s] | final goal dist. [m] | inputs at bound | solver failures | solve ms median / p95 | step ms median / p95 |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in reports {
        s += &format!(
            "| {} | {} | {:.1} % | {:.3} / {:.3} | {} | {:.2} | {:.2} | {:.1} % | {} | {:.3} / {:.3} | {:.3} / {:.3} |\n",
            r.name,
            r.episodes,
            100.0 * r.pass_rate,
            r.miss_m.median,
            r.miss_m.p95,
            r.no_crossing,
            r.crossing_time_s.median,
            r.final_goal_distance_m.median,
            100.0 * r.at_bounds_fraction,
            r.failures,
            r.solve_ms.median,
            r.solve_ms.p95,
            r.step_ms.median,
            r.step_ms.p95,
        );
    }
    s
}

pub fn run(args: EvalArgs, cfg: &Config) -> CliResult {
    let episodes = args.episodes.unwrap_or(cfg.eval.episodes);
    let seed = args.seed.unwrap_or(cfg.eval.seed);
    let policy = match &args.policy {
        Some(p) => Some(load_policy(p)?),
        None => None,
    };
    let controllers = if args.controllers.is_empty() {
        if policy.is_some() {
            vec![ControllerSpec::HighMlp, ControllerSpec::Standard]
        } else {
            vec![ControllerSpec::Standard]
        }
    } else {
        args.controllers.clone()
    };
    if let Some(0) = args.jobs {
        return Err(CliError::input("--jobs 0: expected an integer >= 1"));
    }
    let reports = run_evaluation(
        cfg,
        &controllers,
        policy.as_ref(),
        episodes,
        seed,
        args.jobs,
        args.quiet,
    )?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({"controllers": reports, "seed": seed, "episodes": episodes, "config": cfg.to_toml()})
        );
    } else {
        print!("{}", table(&reports));
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct FlyArgs {
    /// Trained policy (for the high-mlp controller).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Controller: high-mlp (default with --policy), high-search, standard (default without),
    /// countdown:T.
    #[arg(long, value_parser = parse_controller)]
    pub controller: Option<ControllerSpec>,
    /// Random start from this seed (SPEC §4's distribution).
    #[arg(long, conflicts_with = "case")]
    pub seed: Option<u64>,
    /// Start from a case file (the JSON of `highmpc solve`; t_tra and mode are ignored).
    /// Default: SPEC §7's fixed start.
    #[arg(long)]
    pub case: Option<PathBuf>,
    /// Output folder for `flight-<controller>.gif`, `..._panels.png/.svg` and `..._summary.json`.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Flies one episode and writes its animation, panels and summary; returns the summary.
pub fn fly_and_draw(
    cfg: &Config,
    spec: ControllerSpec,
    policy: Option<&MlpPolicy>,
    start: (highmpc::task::State, highmpc::task::GateState),
    out: &Path,
    stem: &str,
    title: &str,
) -> Result<serde_json::Value, CliError> {
    let mpc = GateMpc::new(cfg.mpc_config()).map_err(|e| CliError::internal(e.to_string()))?;
    let mut setup = closed_loop(cfg);
    setup.sim.record_plans = true;
    let ep = fly(&mpc, spec, policy, &setup, start).map_err(CliError::input)?;
    std::fs::create_dir_all(out)
        .map_err(|e| CliError::input(format!("{}: cannot create: {e}", out.display())))?;
    let flight = flight_of(&mpc, &ep, title);
    write_flight(out, stem, &flight)?;
    let summary = serde_json::json!({
        "controller": spec.name(),
        "start": {"quad": start.0.as_slice(), "gate": start.1.as_slice()},
        "passed": ep.passed(),
        "crossing": ep.crossing,
        "failures": ep.failures,
        "final_position": [ep.final_quad[0], ep.final_quad[1], ep.final_quad[2]],
        "gif": format!("{stem}.gif"),
        "panels": format!("{stem}_panels.png"),
    });
    let text =
        serde_json::to_string_pretty(&summary).map_err(|e| CliError::internal(e.to_string()))?;
    highmpc::learn::write_atomically(&out.join(format!("{stem}_summary.json")), text.as_bytes())
        .map_err(|e| CliError::internal(e.to_string()))?;
    Ok(summary)
}

pub fn run_fly(args: FlyArgs, cfg: &Config) -> CliResult {
    let policy = match &args.policy {
        Some(p) => Some(load_policy(p)?),
        None => None,
    };
    let spec = args.controller.unwrap_or(if policy.is_some() {
        ControllerSpec::HighMlp
    } else {
        ControllerSpec::Standard
    });
    if spec == ControllerSpec::HighMlp && policy.is_none() {
        return Err(CliError::input("controller high-mlp needs --policy FILE"));
    }
    let start = match (&args.case, args.seed) {
        (Some(path), _) => {
            let text = read_input(path)?;
            let c = Case::parse_for(&text, false, &cfg.mpc_config())
                .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
            (c.quad, c.gate)
        }
        (None, Some(seed)) => evaluation_starts(&cfg.start_distribution(), seed, 1)[0],
        (None, None) => {
            let c = Case::fixed_start();
            (c.quad, c.gate)
        }
    };
    let stem = format!("flight-{}", spec.name().replace(':', "_"));
    let summary = fly_and_draw(
        cfg,
        spec,
        policy.as_ref(),
        start,
        &args.out,
        &stem,
        &format!("{} flight", spec.name()),
    )?;
    println!(
        "{}: {} — wrote {}/{stem}.gif and {stem}_panels.png",
        spec.name(),
        if summary["passed"].as_bool() == Some(true) {
            "PASS"
        } else {
            "MISS"
        },
        args.out.display()
    );
    Ok(())
}
