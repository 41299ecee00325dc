//! `highmpc bench`: solver benchmarks (never part of the tests).

use super::{experiment_error, print_result, CliResult};
use highmpc::config::Config;
use highmpc::experiments::bench::{run_benchmarks, BenchSettings};

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Repetitions of the cold solve (at least 1; its median and spread are reported).
    #[arg(long, default_value_t = 50)]
    cold_repeats: usize,
}

pub fn run(args: BenchArgs, cfg: &Config) -> CliResult {
    let settings = BenchSettings {
        cold_repeats: args.cold_repeats,
        ..BenchSettings::default()
    };
    let report = run_benchmarks(cfg, &settings).map_err(|e| {
        let mut e = experiment_error(e);
        e.code = 1;
        e
    })?;
    print_result(args.json, || report.json(), || report.text())
}
