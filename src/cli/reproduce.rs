//! `highmpc reproduce`: the main job — every result of the paper, end to end, with a report.

use super::collect::run_collection;
use super::eval::{fly_and_draw, run_evaluation, table};
use super::figures::{learning_curve_data, write_search_figures};
use super::search::{run_search, traversal_pair};
use super::{CliError, CliResult};
use highmpc::config::Config;
use highmpc::experiments::eval::ControllerSpec;
use highmpc::learn::{sidecar_path, train, write_atomically, Dataset, TrainSettings};
use highmpc::plot::loss_curve;
use highmpc::task::{Case, DecisionKind, GateMpc, GateState};
use serde_json::json;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct ReproduceArgs {
    /// Output folder: report.md, results.json, figures, data/, policy.safetensors.
    #[arg(long, value_name = "DIR", default_value = "out/reproduce")]
    pub out: PathBuf,
    /// Reduced scale (two to three minutes on two cores): 10 000 samples, 1000 epochs, 100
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
}

struct Scale {
    samples: usize,
    epochs: usize,
    episodes: usize,
    search_episodes: usize,
    curve_seeds: u64,
}

pub fn run(args: ReproduceArgs, cfg: &Config) -> CliResult {
    let t_all = Instant::now();
    let scale = if args.quick {
        Scale {
            samples: 10_000,
            epochs: 1000,
            episodes: 100,
            search_episodes: 10,
            curve_seeds: 3,
        }
    } else {
        Scale {
            samples: 40_000,
            epochs: 1000,
            episodes: 500,
            search_episodes: 50,
            curve_seeds: 7,
        }
    };
    let mut scale = scale;
    let overridden = args.samples.is_some() || args.epochs.is_some() || args.episodes.is_some();
    if let Some(n) = args.samples {
        scale.samples = n;
    }
    if let Some(n) = args.epochs {
        scale.epochs = n;
    }
    if let Some(n) = args.episodes {
        scale.episodes = n;
        scale.search_episodes = scale.search_episodes.min(n);
    }
    let out = &args.out;
    std::fs::create_dir_all(out)
        .map_err(|e| CliError::input(format!("{}: cannot create: {e}", out.display())))?;
    let mut timings = serde_json::Map::new();
    let mut report = String::new();
    let _ = writeln!(report, "# highmpc reproduction report\n");
    let _ = writeln!(
        report,
        "highmpc {} — `highmpc reproduce{}` — seed {} — {} threads{}\n",
        env!("CARGO_PKG_VERSION"),
        if args.quick { " --quick" } else { "" },
        args.seed,
        args.jobs.unwrap_or_else(rayon::current_num_threads),
        if args.quick || overridden {
            " — **REDUCED SCALE: not the paper's full-size numbers**"
        } else {
            ""
        }
    );
    let _ = writeln!(
        report,
        "Scale: {} samples, {} epochs, {} evaluation episodes per controller ({} for high-search), {} seeds per learning curve.\n",
        scale.samples, scale.epochs, scale.episodes, scale.search_episodes, scale.curve_seeds
    );

    // 1. Algorithm 1 at the fixed start (Fig. 3, Fig. 4).
    eprintln!("[1/5] Algorithm 1 at the fixed start");
    let t = Instant::now();
    let mut mpc = GateMpc::new(cfg.mpc_config()).map_err(|e| CliError::internal(e.to_string()))?;
    let solver = cfg.solver_settings();
    let case = Case::fixed_start();
    let settings = cfg.search_settings();
    let reward = cfg.search_reward();
    let (result, solves) = run_search(
        &mpc,
        &solver,
        &case,
        &settings,
        reward,
        DecisionKind::TraversalTime,
    )?;
    let search_ms = t.elapsed().as_secs_f64() * 1e3;
    let t_tra = result.mu[0];
    let (high, standard, plans) = traversal_pair(&mut mpc, &solver, &case, t_tra)?;
    let curves = learning_curve_data(
        &mpc,
        &solver,
        &case,
        &settings,
        reward,
        DecisionKind::TraversalTime,
        &[1.0, 3.0, 5.0],
        scale.curve_seeds,
    )?;
    write_search_figures(out, &mpc, &curves, &result, &plans, t_tra)?;
    timings.insert("algorithm1_s".into(), json!(t.elapsed().as_secs_f64()));
    let _ = writeln!(
        report,
        "## 1. Algorithm 1 at the fixed start (paper Fig. 3, Fig. 4)\n"
    );
    let _ = writeln!(
        report,
        "N = {}, β0 = {}, μ0 = 0.5, Σ0 = 100, {} iterations, {} samples scored by {} distinct MPC solves in {search_ms:.0} ms.\n",
        settings.samples, settings.beta0, settings.max_iterations, solves.scored, solves.distinct
    );
    let _ = writeln!(
        report,
        "| quantity | highmpc | CasADi + IPOPT (same SPEC) | paper |\n|---|---|---|---|"
    );
    let _ = writeln!(report, "| t_tra* [s] | {t_tra:.3} | 1.222 | 1.25 |");
    let _ = writeln!(
        report,
        "| y–z error at traversal, High-MPC [m] | {:.3} | 0.040 | 0.24 |",
        high.yz_error_m
    );
    let _ = writeln!(
        report,
        "| y–z error at traversal, standard MPC [m] | {:.3} | 0.100 | 0.30 |",
        standard.yz_error_m
    );
    let _ = writeln!(
        report,
        "| inputs at a bound, High-MPC / standard | {:.1} % / {:.1} % | 8.5 % / 25.5 % | less for High-MPC |\n",
        100.0 * high.at_bounds_fraction,
        100.0 * standard.at_bounds_fraction
    );
    let _ = writeln!(
        report,
        "![learning curves](learning_curves.png)\n\nMean reward per iteration, mean ± std over {} seeds per β0, and the policy's distribution (seed 0, β0 = 3).\n\n![planned trajectories](planned_trajectories.png)\n\nPlanned trajectories at t_tra* (High-MPC) and standard MPC against the gate.\n",
        scale.curve_seeds
    );

    // 2. Data collection.
    eprintln!("[2/5] data collection: {} samples", scale.samples);
    let t = Instant::now();
    let data_dir = out.join("data");
    let collect = cfg.collect_settings(Some(scale.samples), args.seed, (0, 1));
    let manifest = run_collection(cfg, &collect, &data_dir, args.jobs, false)?;
    let collect_s = t.elapsed().as_secs_f64();
    timings.insert("collect_s".into(), json!(collect_s));
    let _ = writeln!(report, "## 2. Data collection (Algorithm 2)\n");
    let _ = writeln!(
        report,
        "{} samples from {} random episodes ({} passed the gate under the teacher) in {:.0} s ({:.0} samples/s). Searches: {} MPC solves, {} failed (scored with the batch's worst reward). Warm-started labels vs a full cold restart on {} sampled steps: median |Δ| = {:.4} s, p95 = {:.4} s.\n",
        manifest["samples_shard"],
        manifest["episodes_shard"],
        manifest["passes"],
        collect_s,
        manifest["timing"]["samples_per_s"].as_f64().unwrap_or(f64::NAN),
        manifest["solver"]["search_solves"],
        manifest["solver"]["search_failures"],
        manifest["label_check"]["count"],
        manifest["label_check"]["median_abs_diff_s"].as_f64().unwrap_or(f64::NAN),
        manifest["label_check"]["p95_abs_diff_s"].as_f64().unwrap_or(f64::NAN),
    );

    // 3. Training.
    eprintln!("[3/5] training: {} epochs", scale.epochs);
    let t = Instant::now();
    let data = Dataset::read_dir(&data_dir).map_err(|e| CliError::input(e.to_string()))?;
    let train_settings = TrainSettings {
        epochs: scale.epochs,
        ..cfg.train_settings(args.seed)
    };
    let trained =
        train(&data, &train_settings, |_| {}).map_err(|e| CliError::internal(e.to_string()))?;
    let policy_path = out.join("policy.safetensors");
    trained
        .policy
        .save(&policy_path)
        .map_err(|e| CliError::internal(e.to_string()))?;
    let rec = &trained.record;
    loss_curve(
        &out.join("loss_curve"),
        &rec.train_mse,
        &rec.validation_mse,
        Some(rec.best_epoch),
    )
    .map_err(|e| CliError::internal(e.to_string()))?;
    let train_s = t.elapsed().as_secs_f64();
    timings.insert("train_s".into(), json!(train_s));
    let _ = writeln!(
        report,
        "## 3. Training the MLP (9 → 32 → 32 → 1, ReLU, Adam)\n"
    );
    let _ = writeln!(
        report,
        "{} samples, {} epochs, batch {}, learning rate {}: best epoch {}, validation RMSE {:.4} s (labels' std {:.3} s), {:.0} s. Weights: `policy.safetensors` (PyTorch layout), record: `{}`.\n\n![loss curve](loss_curve.png)\n",
        data.len(),
        train_settings.epochs,
        train_settings.batch_size,
        train_settings.learning_rate,
        rec.best_epoch,
        rec.validation_rmse,
        rec.validation_label_std,
        train_s,
        sidecar_path(&policy_path).file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
    );

    // 4. Evaluation.
    eprintln!("[4/5] evaluation: {} episodes", scale.episodes);
    let t = Instant::now();
    let eval_seed = args.seed + 1_000_003;
    let main = run_evaluation(
        cfg,
        &[
            ControllerSpec::HighMlp,
            ControllerSpec::Standard,
            ControllerSpec::Countdown(1.0),
        ],
        Some(&trained.policy),
        scale.episodes,
        eval_seed,
        args.jobs,
        false,
    )?;
    let teacher = run_evaluation(
        cfg,
        &[ControllerSpec::HighSearch],
        None,
        scale.search_episodes,
        eval_seed,
        args.jobs,
        false,
    )?;
    let eval_s = t.elapsed().as_secs_f64();
    timings.insert("eval_s".into(), json!(eval_s));
    let _ = writeln!(report, "## 4. Closed loop from random starts (SPEC §4)\n");
    let _ = writeln!(
        report,
        "{} episodes per controller from the same starts (seed {eval_seed}); `high-search` (Algorithm 1 online, the teacher) on the first {} of them.\n",
        scale.episodes, scale.search_episodes
    );
    let mut all = main.clone();
    all.extend(teacher.iter().cloned());
    let _ = writeln!(report, "{}", table(&all));
    let mlp = &main[0];
    let std_r = &main[1];
    let _ = writeln!(
        report,
        "High-MPC with the MLP passes in {:.1} % of episodes vs {:.1} % for standard MPC.\n",
        100.0 * mlp.pass_rate,
        100.0 * std_r.pass_rate
    );

    // 5. Example flights (paper Fig. 6).
    eprintln!("[5/5] example flights");
    let t = Instant::now();
    let mut flights = Vec::new();
    let _ = writeln!(
        report,
        "## 5. Example flights: gate released from θ = ±1.57 (paper Fig. 6)\n"
    );
    for theta in [std::f64::consts::FRAC_PI_2, -std::f64::consts::FRAC_PI_2] {
        for spec in [ControllerSpec::HighMlp, ControllerSpec::Standard] {
            let start = (case.quad, GateState::new(theta, 0.0));
            let sign = if theta > 0.0 { "plus" } else { "minus" };
            let stem = format!("flight-{}-theta-{sign}", spec.name());
            let title = format!("{} — gate released from θ = {theta:.2}", spec.name());
            let s = fly_and_draw(cfg, spec, Some(&trained.policy), start, out, &stem, &title)?;
            let _ = writeln!(
                report,
                "- {} from θ = {theta:.2}: **{}** — ![{stem}]({stem}.gif) [panels]({stem}_panels.png)",
                spec.name(),
                if s["passed"].as_bool() == Some(true) { "PASS" } else { "MISS" }
            );
            flights.push(s);
        }
    }
    timings.insert("flights_s".into(), json!(t.elapsed().as_secs_f64()));
    let total_s = t_all.elapsed().as_secs_f64();
    timings.insert("total_s".into(), json!(total_s));
    let _ = writeln!(report, "\nThe effective configuration is in `config.toml` (`highmpc --config config.toml reproduce` repeats this run).\n\n## Timings\n");
    for (k, v) in &timings {
        let _ = writeln!(report, "- {k}: {:.1} s", v.as_f64().unwrap_or(f64::NAN));
    }
    let results = json!({
        "highmpc_version": env!("CARGO_PKG_VERSION"),
        "quick": args.quick,
        "seed": args.seed,
        "algorithm1": {
            "t_tra": t_tra, "solves": solves.scored, "distinct_solves": solves.distinct, "wall_ms": search_ms,
            "traversal": {"high": high, "standard": standard},
            "iterations": result.iterations.iter().map(|r| json!({"mean_reward": r.mean_reward, "mu": r.mu, "sigma": r.sigma})).collect::<Vec<_>>(),
            "learning_curves": curves.iter().map(|(b, m, s)| json!({"beta0": b, "mean": m, "std": s})).collect::<Vec<_>>(),
        },
        "collection": manifest,
        "training": {
            "samples": data.len(), "epochs": train_settings.epochs, "best_epoch": rec.best_epoch,
            "validation_rmse_s": rec.validation_rmse, "seconds": train_s,
        },
        "evaluation": {"seed": eval_seed, "controllers": all},
        "flights": flights,
        "timings_s": timings,
    });
    let text =
        serde_json::to_string_pretty(&results).map_err(|e| CliError::internal(e.to_string()))?;
    write_atomically(&out.join("results.json"), text.as_bytes())
        .map_err(|e| CliError::internal(e.to_string()))?;
    write_atomically(&out.join("config.toml"), cfg.to_toml().as_bytes())
        .map_err(|e| CliError::internal(e.to_string()))?;
    write_atomically(&out.join("report.md"), report.as_bytes())
        .map_err(|e| CliError::internal(e.to_string()))?;
    println!(
        "reproduce finished in {total_s:.0} s: {}/report.md — t_tra* = {t_tra:.3} s; high-mlp passes {:.1} %, standard {:.1} %",
        out.display(),
        100.0 * mlp.pass_rate,
        100.0 * std_r.pass_rate
    );
    Ok(())
}
