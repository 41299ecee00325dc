//! `highmpc eval` and `highmpc fly`: closed-loop evaluation and single flights.

use super::progress::Terminal;
use super::{experiment_error, print_result, read_input, CliError, CliResult};
use highmpc::config::Config;
use highmpc::experiments::eval::{
    default_controllers, fly_and_record, ControllerSpec, Evaluation, EvaluationResult, FlightStart,
};
use highmpc::learn::MlpPolicy;
use highmpc::task::Case;
use std::path::{Path, PathBuf};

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
    /// countdown:T (T within [0, 2·horizon·dt]), heuristic[:V] (t_tra = distance / V, V in m/s,
    /// default 3), heuristic:tuned (V chosen on tuning starts of their own, in the same world).
    /// Default: high-mlp (with --policy), standard, countdown:1 and heuristic:tuned.
    #[arg(long = "controller")]
    pub controllers: Vec<ControllerSpec>,
    /// Worker threads (default: all cores); results do not depend on it, timings do.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Perturb the simulated world (repeatable), e.g. `--perturb thrust_scale=0.9 --perturb
    /// delay=0.04`: thrust_scale, drag [1/s], delay [s, a multiple of the step],
    /// obs_noise_pos [m], obs_noise_vel [m/s], obs_noise_att [rad], gate_length_scale,
    /// gate_damping_scale, wind [m/s²]. Overrides the configuration's `[perturbation]`; the
    /// same draws for every controller.
    #[arg(long = "perturb", value_name = "KEY=VALUE", value_parser = highmpc::task::perturbation::parse_assignment)]
    pub perturb: Vec<(String, f64)>,
    /// Fly a track of gates (a built-in one, `mg2`, or a TOML track file; see `highmpc track`)
    /// instead of the single gate: controllers high-mlp (--policy: the policy file of `train --track`),
    /// standard, heuristic[:V], heuristic:tuned and high-search (default: high-mlp with
    /// --policy, standard, heuristic and heuristic:tuned); the table gives the all-gates pass
    /// rate and each gate's.
    #[arg(long, value_name = "NAME|FILE")]
    pub track: Option<String>,
    /// On a track, high-search runs its search every this many steps (the last choice counted
    /// down in between).
    #[arg(long, default_value_t = 5)]
    pub search_every: usize,
    #[command(flatten)]
    pub estimation: EstimationArgs,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

/// The estimators of the closed loop (override the configuration's `[estimation]`).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct EstimationArgs {
    /// Estimate online (repeatable): `gate` (each gate's state and dynamics from
    /// its measured angle or offset), `disturbance` (thrust scale and wind from the measured
    /// state). Switches on `[estimation]` gate / disturbance.
    #[arg(long = "estimate", value_name = "PART", value_parser = ["gate", "disturbance"])]
    pub estimate: Vec<String>,
    /// Plan from the state predicted over the known actuation delay
    /// (`--compensate-delay=SECONDS`; without a value: `[estimation]` delay if set, else the
    /// simulated world's `--perturb delay`).
    #[arg(long, value_name = "SECONDS", num_args = 0..=1, require_equals = true)]
    pub compensate_delay: Option<Option<f64>>,
}

impl EstimationArgs {
    /// The options as typed (` --estimate gate --compensate-delay=0.04`; empty when none).
    pub fn flags(&self) -> String {
        let mut s = String::new();
        for part in &self.estimate {
            s += &format!(" --estimate {part}");
        }
        match self.compensate_delay {
            Some(Some(d)) => s += &format!(" --compensate-delay={d}"),
            Some(None) => s += " --compensate-delay",
            None => {}
        }
        s
    }
}

/// The configuration with `--estimate` and `--compensate-delay` applied and checked (errors
/// name `estimation.KEY`).
pub fn estimation_config(cfg: &Config, args: &EstimationArgs) -> Result<Config, CliError> {
    let mut cfg = cfg.clone();
    let e = &mut cfg.estimation;
    e.gate |= args.estimate.iter().any(|p| p == "gate");
    e.disturbance |= args.estimate.iter().any(|p| p == "disturbance");
    if let Some(delay) = args.compensate_delay {
        e.compensate_delay = true;
        if delay.is_some() {
            e.delay = delay;
        }
    }
    cfg.validate()
        .map_err(|e| CliError::input(format!("--compensate-delay: {e}")))?;
    Ok(cfg)
}

/// The configuration with `--perturb` applied and checked (errors name `perturbation.KEY`).
pub fn perturbed_config(cfg: &Config, perturb: &[(String, f64)]) -> Result<Config, CliError> {
    let mut cfg = cfg.clone();
    for (k, v) in perturb {
        cfg.perturbation
            .set(k, *v)
            .map_err(|e| CliError::input(format!("--perturb: {e}")))?;
    }
    cfg.validate()
        .map_err(|e| CliError::input(format!("--perturb: {e}")))?;
    Ok(cfg)
}

/// Loads `--policy`: on a track any track's policy (the track checks it), else a single-gate
/// one (a track's is refused, saying so); errors name the file.
pub fn load_policy(path: Option<&Path>, on_track: bool) -> Result<Option<MlpPolicy>, CliError> {
    let load = if on_track {
        MlpPolicy::load
    } else {
        MlpPolicy::load_single_gate
    };
    path.map(|p| load(p).map_err(|e| CliError::input(e.to_string())))
        .transpose()
}

pub fn run(args: EvalArgs, cfg: &Config) -> CliResult {
    let cfg = &perturbed_config(cfg, &args.perturb)?;
    let cfg = &estimation_config(cfg, &args.estimation)?;
    let episodes = args.episodes.unwrap_or(cfg.eval.episodes);
    let seed = args.seed.unwrap_or(cfg.eval.seed);
    let track = super::track::chosen_track(args.track.as_deref(), cfg)?;
    let policy = load_policy(args.policy.as_deref(), track.is_some())?;
    let controllers = match args.controllers.is_empty() {
        true => default_controllers(policy.is_some(), track.is_some()),
        false => args.controllers.clone(),
    };
    let evaluation = Evaluation {
        jobs: args.jobs,
        search_every: args.search_every,
        ..Evaluation::new(cfg, controllers, episodes, seed)
    };
    let progress = Terminal::new(args.quiet);
    let result =
        EvaluationResult::run(cfg, track.as_ref(), &evaluation, policy.as_ref(), &progress)
            .map_err(experiment_error)?;
    print_result(args.json, || result.json(cfg), || result.text())
}

#[derive(clap::Args)]
pub struct FlyArgs {
    /// Trained policy (for the high-mlp controller).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Controller: high-mlp (default with --policy), high-search, standard (default without),
    /// heuristic[:V], countdown:T.
    #[arg(long)]
    pub controller: Option<ControllerSpec>,
    /// Random start from this seed (docs/problem.md §4's distribution): episode 0 of `eval
    /// --seed S`, or the one --episode names, with its start and its perturbation's draws.
    #[arg(long, conflicts_with = "case")]
    pub seed: Option<u64>,
    /// With --seed S: fly episode I of `eval --seed S` (0-based; the indices eval's JSON lists
    /// in `failed_episodes`) [default: 0].
    #[arg(long, value_name = "I", requires = "seed")]
    pub episode: Option<usize>,
    /// Start from a case file (the JSON of `highmpc solve`; its t_tra and mode are not used, but
    /// the whole case is checked). Default: docs/problem.md §7's fixed start.
    #[arg(long)]
    pub case: Option<PathBuf>,
    /// Output folder for `flight-<controller>.gif`, `..._panels.png/.svg` and `..._summary.json`.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Fly a track of gates (`mg2` or a track file) instead: --policy is the policy file of
    /// `train --track`, --case a track start (`{"quad": [10], "gates": [[s, ṡ], ...]}`), --seed S a
    /// random track start (episode --episode of `eval --track --seed S`), the default the
    /// mirrored start. Writes
    /// `track-flight-<controller>.png/.svg` (side and top views) and `..._summary.json`.
    #[arg(long, value_name = "NAME|FILE")]
    pub track: Option<String>,
    #[command(flatten)]
    pub estimation: EstimationArgs,
}

pub fn run_fly(args: FlyArgs, cfg: &Config) -> CliResult {
    let cfg = &estimation_config(cfg, &args.estimation)?;
    let spec = args.controller.unwrap_or(match args.policy.is_some() {
        true => ControllerSpec::HighMlp,
        false => ControllerSpec::Standard,
    });
    let track = super::track::chosen_track(args.track.as_deref(), cfg)?;
    let policy = load_policy(args.policy.as_deref(), track.is_some())?;
    let episode = args.episode.unwrap_or(0);
    let (from, stem) = match &track {
        Some(track) => {
            let start = match args.seed {
                Some(seed) if args.case.is_none() => {
                    highmpc::experiments::track::track_start(cfg, track, seed, episode)
                }
                _ => super::track::start_of(track, args.case.as_deref())?,
            };
            let from = FlightStart::on_track(start, args.seed.unwrap_or(0), episode);
            (
                from,
                format!("track-flight-{}", spec.name().replace(':', "_")),
            )
        }
        None => {
            let case = match &args.case {
                Some(path) => Some(
                    Case::parse_for(&read_input(path)?, false, &cfg.scenario.mpc)
                        .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?,
                ),
                None => None,
            };
            let dist = &cfg.scenario.start;
            let from = FlightStart::choose(dist, case.as_ref(), args.seed, episode);
            (from, format!("flight-{}", spec.name().replace(':', "_")))
        }
    };
    let title = format!("{} flight", spec.name());
    let flight = fly_and_record(
        cfg,
        track.as_ref(),
        spec,
        policy.as_ref(),
        from,
        &args.out,
        &stem,
        &title,
    )
    .map_err(experiment_error)?;
    let (verdict, dir) = (
        if flight.passed { "PASS" } else { "MISS" },
        args.out.display(),
    );
    match track {
        Some(_) => println!(
            "{}: {verdict} — wrote {dir}/{stem}.png and {stem}_summary.json",
            flight.label
        ),
        None => println!(
            "{}: {verdict} — wrote {dir}/{stem}.gif and {stem}_panels.png",
            spec.name()
        ),
    }
    Ok(())
}
