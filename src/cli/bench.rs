//! `highmpc bench`: solver benchmarks (never part of the tests).

use super::{experiment_error, CliResult};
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
        let profiles: Vec<_> = report
            .profiles
            .iter()
            .map(|p| {
                let parts: serde_json::Map<String, serde_json::Value> = p
                    .parts_us
                    .iter()
                    .map(|(n, us)| (n.to_string(), serde_json::json!(us)))
                    .collect();
                serde_json::json!({
                    "name": p.name,
                    "solves": p.solves,
                    "runs": p.runs,
                    "iterations": p.iterations,
                    "us_per_iteration": parts,
                    "total_us_per_iteration": p.total_us,
                    "median_ms": p.median_ms,
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({ "benchmarks": v, "profiles": profiles, "machine": report.machine })
        );
    } else {
        let m = &report.machine;
        println!(
            "machine: {}, {} cores, {} GiB, {}, kernels {}",
            m.cpu_model,
            m.cores,
            m.memory_gib.map_or("?".into(), |g| g.to_string()),
            m.os,
            m.kernels
        );
        println!();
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
        if let Some(first) = report.profiles.first() {
            println!();
            print!("{:<40}", "µs per Newton iteration");
            for (n, _) in &first.parts_us {
                print!(" {n:>13}");
            }
            println!(" {:>9}  note", "total");
            for p in &report.profiles {
                print!("{:<40}", p.name);
                for (_, us) in &p.parts_us {
                    print!(" {us:>13.1}");
                }
                println!(
                    " {:>9.1}  {} iterations in {} solves, median of {} runs per solve ({:.3} ms median solve, profiling on)",
                    p.total_us, p.iterations, p.solves, p.runs, p.median_ms
                );
            }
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
