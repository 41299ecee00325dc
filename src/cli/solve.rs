//! `highmpc solve`: one cold MPC solve of a case.

use super::{experiment_error, print_result, read_input, CliError, CliResult};
use highmpc::config::Config;
use highmpc::experiments::solve::solve_case;
use highmpc::task::{Case, SensitivityName};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct SolveArgs {
    /// Case file (JSON), or `-` for standard input. Default: docs/problem.md §7's fixed start, High-MPC,
    /// t_tra = 1.25.
    #[arg(long)]
    case: Option<PathBuf>,
    /// Solve N times from the same cold guess and report the median solve time.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    repeat: u32,
    /// Also differentiate the solution (from its KKT matrix, no re-solve) with respect to a
    /// parameter: t_tra or alpha (High-MPC's weight), x0 (the 10 initial-state components) or
    /// gate (θ, θ̇). Repeatable. JSON: "sensitivity": {NAME: {objective, u0, x, u}}, a vector
    /// parameter giving one column per component.
    #[arg(long = "sensitivity", value_name = "NAME")]
    sensitivities: Vec<SensitivityName>,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    json: bool,
    /// Solve on a track of gates (a built-in one, `mg2`, or a TOML track file) from its
    /// mirrored start (or --case: {"quad": [10], "gates": [[theta, theta_dot], ...]}), High-MPC
    /// at --t-tra; the sensitivities then have one column per gate ahead (`t_tra[i]`,
    /// `theta[i]`, `theta_dot[i]`).
    #[arg(long, value_name = "NAME|FILE")]
    track: Option<String>,
    /// With --track: the traversal time of each gate ahead [s], comma-separated (default: the
    /// distance/speed heuristic's at 3 m/s).
    #[arg(long = "t-tra", value_delimiter = ',')]
    t_tra: Vec<f64>,
}

pub fn run(args: SolveArgs, cfg: &Config) -> CliResult {
    if let Some(track) = super::track::chosen_track(args.track.as_deref(), cfg)? {
        return run_track(&args, track, cfg);
    }
    super::track::track_only("--t-tra", !args.t_tra.is_empty())?;
    let case = match &args.case {
        Some(path) => {
            let text = read_input(path)?;
            Case::parse_for(&text, true, &cfg.scenario.mpc)
                .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?
        }
        None => Case::fixed_start(),
    };
    let solution = solve_case(cfg, &case, args.repeat as usize, &args.sensitivities)
        .map_err(experiment_error)?;
    print_result(
        args.json,
        || solution.json(cfg, &case),
        || solution.text(&case, args.repeat),
    )
}

fn run_track(args: &SolveArgs, track: highmpc::task::track::Track, cfg: &Config) -> CliResult {
    use highmpc::experiments::solve::{solve_track_case, TrackCase};
    let start = super::track::start_of(&track, args.case.as_deref())?;
    let times = (!args.t_tra.is_empty()).then(|| args.t_tra.clone());
    let case = TrackCase::new(cfg, &track, start, times).map_err(experiment_error)?;
    let solution = solve_track_case(
        cfg,
        &track,
        &case,
        args.repeat as usize,
        &args.sensitivities,
    )
    .map_err(experiment_error)?;
    print_result(
        args.json,
        || solution.track_json(cfg, &track, &case),
        || solution.track_text(&track, &case, args.repeat),
    )
}
