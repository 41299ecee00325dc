//! `highmpc bench`: solver benchmarks (never part of the tests).

use super::{experiment_error, CliResult};
use highmpc::config::Config;
use highmpc::experiments::bench::{run_benchmarks, BenchSettings};

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Repetitions of the cold solve.
    #[arg(long, default_value_t = 50)]
    cold_repeats: usize,
}

pub fn run(args: BenchArgs, cfg: &Config) -> CliResult {
    let settings = BenchSettings {
        cold_repeats: args.cold_repeats,
        ..BenchSettings::default()
    };
    let report = run_benchmarks(cfg, &settings).map_err(|e| {
        let mut e = experiment_error(e, |_| None);
        e.code = 1;
        e
    })?;
    let kernel_note = |sweeps: usize, intervals: usize| {
        format!("per interval (median of {sweeps} sweeps over {intervals})")
    };
    if args.json {
        let mut v: Vec<_> = report
            .solves
            .iter()
            .map(|r| serde_json::json!({"name": r.name, "median_ms": r.median_ms, "p95_ms": r.p95_ms, "note": r.note}))
            .collect();
        v.extend(report.kernels.iter().map(|k| {
            // The milliseconds and the note of earlier versions, plus the microseconds.
            serde_json::json!({
                "name": k.name,
                "median_ms": k.median_us * 1e-3,
                "p95_ms": k.p95_us * 1e-3,
                "note": format!("{:.3} µs {}", k.median_us, kernel_note(k.sweeps, k.intervals)),
                "median_us": k.median_us,
                "p95_us": k.p95_us,
                "sweeps": k.sweeps,
                "intervals": k.intervals,
            })
        }));
        println!("{}", serde_json::json!({ "benchmarks": v }));
    } else {
        println!(
            "{:<34} {:>10} {:>10}  note",
            "benchmark", "median ms", "p95 ms"
        );
        for r in &report.solves {
            println!(
                "{:<34} {:>10.3} {:>10.3}  {}",
                r.name, r.median_ms, r.p95_ms, r.note
            );
        }
        println!();
        println!(
            "{:<34} {:>10} {:>10}  note",
            "kernel", "median µs", "p95 µs"
        );
        for k in &report.kernels {
            println!(
                "{:<34} {:>10.3} {:>10.3}  {}",
                k.name,
                k.median_us,
                k.p95_us,
                kernel_note(k.sweeps, k.intervals)
            );
        }
    }
    Ok(())
}
