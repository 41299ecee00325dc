//! Sub-commands of the `highmpc` binary.

mod bench;
mod collect;
mod config;
mod difficulty;
mod eval;
mod progress;
mod reproduce;
mod robustness;
mod search;
mod solve;
mod track;
mod train;

use clap::{Parser, Subcommand};
use highmpc::experiments::ExperimentError;
use std::path::Path;

/// A command-line failure: the message (one line) and the exit code.
pub struct CliError {
    pub code: i32,
    pub message: String,
}

impl CliError {
    /// Bad input (a file, a field, an option): exit code 2.
    pub fn input(message: impl Into<String>) -> Self {
        Self {
            code: 2,
            message: message.into(),
        }
    }

    /// A failure that is not the user's input: exit code 1.
    pub fn internal(message: impl Into<String>) -> Self {
        Self {
            code: 1,
            message: message.into(),
        }
    }
}

pub type CliResult = Result<(), CliError>;

/// A search method on the command line (`search --method`, `collect`/`reproduce --teacher`).
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// Algorithm 1 (reward-weighted maximum likelihood).
    Wml,
    /// Gradient ascent of the smooth reward through the MPC's sensitivities.
    Gradient,
}

impl From<MethodArg> for highmpc::policy::SearchMethod {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Wml => Self::Wml,
            MethodArg::Gradient => Self::Gradient,
        }
    }
}

/// High-MPC: learning high-level policies for model predictive control (Song & Scaramuzza,
/// IROS 2020) — a fast NMPC for a quadrotor flying through a swinging gate.
#[derive(Parser)]
#[command(name = "highmpc", version, about, long_about = None)]
pub struct Cli {
    /// Configuration file (TOML) with every scenario, solver, search, collection and training
    /// parameter; `highmpc config` prints the defaults with a comment per key. Command-line
    /// options override it (its `[track]` table is the track of every command with --track).
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<std::path::PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Solve one MPC problem (cold start) and print the plan.
    ///
    /// The case is JSON: {"quad": [px,py,pz,qw,qx,qy,qz,vx,vy,vz], "gate": [theta, theta_dot],
    /// "t_tra": seconds in [0, 4], "mode": "high" | "standard"}. Unknown fields are rejected;
    /// the quaternion is normalised.
    Solve(solve::SolveArgs),
    /// Run the solver benchmarks and print a table (or --json): the cold solve of the fixed
    /// case, the warm closed loop (median, p95), the RTI step, a batch of cold solves, the
    /// sensitivities, the online search, the H = 75 track MPC, the closed-form and AD models,
    /// the per-iteration profile (derivatives, factorisation, solve, line search, the rest; cold
    /// and warm) and the stage kernels per interval. Times are of this machine: compare two
    /// binaries side by side in one run.
    Bench(bench::BenchArgs),
    /// Algorithm 1: learn the traversal time at one start by reward-weighted policy search.
    Search(search::SearchArgs),
    /// Algorithm 2's data collection: Algorithm 1 at every step of random episodes, in
    /// parallel, sharded (--shard I/K) and resumable, into .npz files numpy loads; on a
    /// track with --track.
    Collect(collect::CollectArgs),
    /// Closed-loop evaluation of controllers from the same random starts.
    Eval(eval::EvalArgs),
    /// Fly one episode and write an animated GIF and time panels.
    Fly(eval::FlyArgs),
    /// The main job: Algorithm 1 figures, 40 000-sample collection, training, evaluation,
    /// example flights, and DIR/report.md.
    Reproduce(reproduce::ReproduceArgs),
    /// Robustness sweep: high-mlp, standard, countdown:1 and heuristic:tuned under each
    /// perturbation of the simulated world (thrust, drag, delay, noise, the real gate, wind)
    /// over five levels, on the single gate or a track (--track).
    Robustness(robustness::RobustnessArgs),
    /// Difficulty map: high-search, standard, heuristic:tuned (re-tuned per cell) and high-mlp
    /// (--policy) over a grid of task parameters (configuration keys), one axis at a time.
    Difficulty(difficulty::DifficultyArgs),
    /// Print the default configuration file (a comment per key), or check one (--check FILE).
    Config(config::ConfigArgs),
    /// Train the MLP policy (Algorithm 2) on a folder of .npz datasets from `collect`.
    Train(train::TrainArgs),
    /// Print a built-in track of gates as TOML (`mg2`, `single`), or check a track file
    /// (--check FILE); every command's --track, or the configuration's [track], flies one.
    Track(track::TrackArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> CliResult {
    let cfg = match &cli.config {
        Some(path) => config::load_config(path)?,
        None => highmpc::config::Config::default(),
    };
    match cli.command {
        Command::Solve(a) => solve::run(a, &cfg),
        Command::Bench(a) => bench::run(a, &cfg),
        Command::Search(a) => search::run(a, &cfg),
        Command::Train(a) => train::run(a, &cfg),
        Command::Collect(a) => collect::run(a, &cfg),
        Command::Eval(a) => eval::run(a, &cfg),
        Command::Fly(a) => eval::run_fly(a, &cfg),
        Command::Reproduce(a) => reproduce::run(a, &cfg),
        Command::Robustness(a) => robustness::run(a, &cfg),
        Command::Difficulty(a) => difficulty::run(a, &cfg),
        Command::Config(a) => config::run(a),
        Command::Track(a) => track::run(a),
    }
}

/// Parses a count that must be at least 1.
pub fn at_least_one(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!("`{s}`: expected an integer >= 1")),
    }
}

/// Reads a file, or standard input for `-`; errors name the file.
pub fn read_input(path: &Path) -> Result<String, CliError> {
    use std::io::Read;
    if path == Path::new("-") {
        let mut s = String::new();
        std::io::stdin()
            .read_to_string(&mut s)
            .map_err(|e| CliError::input(format!("standard input: cannot read: {e}")))?;
        Ok(s)
    } else {
        std::fs::read_to_string(path)
            .map_err(|e| CliError::input(format!("{}: cannot read: {e}", path.display())))
    }
}

/// Prints a result: its JSON with `--json`, else its text.
pub fn print_result<J: std::fmt::Display, T: std::fmt::Display>(
    json: bool,
    as_json: impl FnOnce() -> J,
    as_text: impl FnOnce() -> T,
) -> CliResult {
    match json {
        true => println!("{}", as_json()),
        false => print!("{}", as_text()),
    }
    Ok(())
}

/// A library error as a command-line failure: bad input exits with code 2, anything else with
/// code 1. A setting is named by its option ([`flag_of`]).
pub fn experiment_error(e: ExperimentError) -> CliError {
    let code = if e.is_input() { 2 } else { 1 };
    let message = match &e {
        ExperimentError::Setting {
            field,
            value,
            expected,
        } => match flag_of(field) {
            Some(flag) => format!("{flag} {value}: expected {expected}"),
            None => e.to_string(),
        },
        ExperimentError::PolicyRequired { controller } => format!(
            "controller {controller} needs --policy FILE (a .safetensors from `highmpc train`)"
        ),
        _ => e.to_string(),
    };
    CliError { code, message }
}

/// The option that sets a library setting (its field name in [`ExperimentError::Setting`]): one
/// table for every command, since a setting has the same option wherever it is offered.
pub fn flag_of(field: &str) -> Option<&'static str> {
    Some(match field {
        "samples" => "--samples",
        "seed" => "--seed",
        "jobs" => "--jobs",
        "episodes" => "--episodes",
        "shard" => "--shard",
        "randomize" => "--randomize",
        "axis" => "--axis",
        "controller" => "--controller",
        "tuning.grid" => "--tuning-grid",
        "tuning.starts" => "--tuning-starts",
        "policy" => "--policy",
        "sweep" => "--sweep",
        "beta0" => "--beta0",
        "sigma0" => "--sigma0",
        "max_iterations" => "--iterations",
        "mu0" => "--mu0",
        "search_every" => "--search-every",
        "gates" => "--case",
        "data" => "--data",
        "track" => "the track (--track or the configuration's [track])",
        "t_tra" => "--t-tra",
        "scale" => "--collect-episodes, --epochs or --episodes",
        _ => return None,
    })
}
