//! `highmpc solve`: one cold MPC solve of a case.

use super::{experiment_error, read_input, CliError, CliResult};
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
}

pub fn run(args: SolveArgs, cfg: &Config) -> CliResult {
    let case = match &args.case {
        Some(path) => {
            let text = read_input(path)?;
            Case::parse_for(&text, true, &cfg.scenario.mpc)
                .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?
        }
        None => Case::fixed_start(),
    };
    let solution = solve_case(cfg, &case, args.repeat as usize, &args.sensitivities)
        .map_err(|e| experiment_error(e, |_| None))?;
    match args.json {
        true => println!("{}", solution.json(cfg, &case)),
        false => print!("{}", solution.text(&case, args.repeat)),
    }
    Ok(())
}
