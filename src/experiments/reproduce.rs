//! The main job: every result of the paper end to end — Algorithm 1 at the fixed start with
//! its figures, data collection, training, evaluation, example flights — with `report.md`,
//! `results.json` and `config.toml` in one folder.

use super::collect::CollectSettings;
use super::collection::run_collection;
use super::error::{create_dir, ExperimentError};
use super::eval::{
    fly_and_record, markdown_table, run_evaluation, run_evaluation_with, ControllerSpec,
    Evaluation, FlightStart,
};
use super::figures::write_search_figures;
use super::progress::Progress;
use super::search::{learning_curves, run_search, traversal_pair, FIGURE_BETAS};
use super::stats::{paired_comparisons, paired_markdown};
use super::train::{train_policy, TrainingRun};
use super::tuning::{speed_grid, TuningSettings};
use crate::config::Config;
use crate::learn::{sidecar_path, TrainSettings};
use crate::task::track::TrackMpc;
use crate::task::{Case, DecisionKind, GateState};
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The sizes of a reproduction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Scale {
    /// Samples collected.
    pub samples: usize,
    /// Training epochs.
    pub epochs: usize,
    /// Evaluation episodes per controller.
    pub episodes: usize,
    /// Evaluation episodes of `high-search` (Algorithm 1 online: slow).
    pub search_episodes: usize,
    /// Seeds per learning curve.
    pub curve_seeds: u64,
}

impl Scale {
    /// The paper's scale: 40 000 samples, 1000 epochs, 500 episodes (50 for high-search), 7
    /// seeds per learning curve.
    pub const FULL: Scale = Scale {
        samples: 40_000,
        epochs: 1000,
        episodes: 500,
        search_episodes: 50,
        curve_seeds: 7,
    };

    /// The reduced scale: 10 000 samples, 1000 epochs, 100 episodes (10 for high-search), 3
    /// seeds per learning curve.
    pub const QUICK: Scale = Scale {
        samples: 10_000,
        epochs: 1000,
        episodes: 100,
        search_episodes: 10,
        curve_seeds: 3,
    };
}

/// A reproduction's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Reproduction {
    /// Output folder (created).
    pub out: PathBuf,
    /// Reduced scale ([`Scale::QUICK`]) instead of [`Scale::FULL`].
    pub quick: bool,
    /// Worker threads (`None`: all cores).
    pub jobs: Option<usize>,
    /// Seed of collection, training and evaluation.
    pub seed: u64,
    /// Override of the samples collected.
    pub samples: Option<usize>,
    /// Override of the training epochs.
    pub epochs: Option<usize>,
    /// Override of the evaluation episodes per controller (also caps high-search's).
    pub episodes: Option<usize>,
    /// How the run was started, quoted in the report's header (e.g. the command line).
    pub invocation: String,
    /// How to repeat the run with the saved `config.toml`, quoted in the report.
    pub rerun: String,
    /// The short robustness sweep also flies every controller with these estimators (its
    /// `+ estimation` columns); the rest of the run is without them.
    pub estimation: Option<crate::task::estimation::EstimationSettings>,
}

impl Reproduction {
    /// A reproduction into `out` at full scale with seed 0, all cores.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            quick: false,
            jobs: None,
            seed: 0,
            samples: None,
            epochs: None,
            episodes: None,
            invocation: "highmpc reproduce".into(),
            rerun: "highmpc reproduce with this config.toml".into(),
            estimation: None,
        }
    }

    /// The scale after the overrides.
    pub fn scale(&self) -> Scale {
        let mut scale = if self.quick {
            Scale::QUICK
        } else {
            Scale::FULL
        };
        if let Some(n) = self.samples {
            scale.samples = n;
        }
        if let Some(n) = self.epochs {
            scale.epochs = n;
        }
        if let Some(n) = self.episodes {
            scale.episodes = n;
            scale.search_episodes = scale.search_episodes.min(n);
        }
        scale
    }

    /// Whether the run is smaller than the paper's.
    pub fn reduced(&self) -> bool {
        self.quick || self.samples.is_some() || self.epochs.is_some() || self.episodes.is_some()
    }
}

/// The result of [`reproduce`].
#[derive(Clone, Debug)]
pub struct ReproductionOutcome {
    /// Where `report.md`, `results.json`, `config.toml` and the rest are.
    pub out: PathBuf,
    /// The report (as written to `report.md`).
    pub report: String,
    /// The results (as written to `results.json`).
    pub results: serde_json::Value,
    /// Algorithm 1's traversal time at the fixed start \[s\].
    pub t_tra: f64,
    /// Pass rate of High-MPC with the MLP.
    pub high_mlp_pass_rate: f64,
    /// Pass rate of standard MPC.
    pub standard_pass_rate: f64,
    /// Wall time of the whole run \[s\].
    pub total_s: f64,
}

/// Runs the whole pipeline into `run.out`; stages and long phases are reported to `progress`.
pub fn reproduce(
    cfg: &Config,
    run: &Reproduction,
    progress: &dyn Progress,
) -> Result<ReproductionOutcome, ExperimentError> {
    let t_all = Instant::now();
    let scale = run.scale();
    let out: &Path = &run.out;
    create_dir(out)?;
    let mut timings = serde_json::Map::new();
    let mut report = String::new();
    let _ = writeln!(report, "# highmpc reproduction report\n");
    let _ = writeln!(
        report,
        "highmpc {} — `{}` — seed {} — {} threads{}\n",
        env!("CARGO_PKG_VERSION"),
        run.invocation,
        run.seed,
        run.jobs.unwrap_or_else(rayon::current_num_threads),
        if run.reduced() {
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
    progress.stage("[1/5] Algorithm 1 at the fixed start");
    let t = Instant::now();
    let mut mpc = TrackMpc::single_gate(&cfg.scenario.mpc)?;
    let solver = cfg.solver.clone();
    let case = Case::fixed_start();
    let settings = cfg.search_settings();
    let reward = cfg.search.reward;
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
    let pair = traversal_pair(&mut mpc, &solver, &case, t_tra)?;
    let (high, standard) = (pair.high, pair.standard);
    let curves = learning_curves(
        &mpc,
        &solver,
        &case,
        &settings,
        reward,
        DecisionKind::TraversalTime,
        &FIGURE_BETAS,
        scale.curve_seeds,
    )?;
    write_search_figures(out, &mpc, &curves, &result, &pair.plans, t_tra)?;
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
    // t_tra* over the learning curves' seeds at the report's β0, besides seed 0's search.
    let seeds_t: Vec<f64> = curves
        .iter()
        .find(|c| c.beta0 == settings.beta0)
        .map(|c| c.final_mu.iter().map(|m| m[0]).collect())
        .unwrap_or_default();
    let over_seeds = if seeds_t.is_empty() {
        String::new()
    } else {
        let mean = seeds_t.iter().sum::<f64>() / seeds_t.len() as f64;
        let (lo, hi) = seeds_t
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &t| {
                (l.min(t), h.max(t))
            });
        format!(
            " (seeds 0–{}: mean {mean:.3}, range {lo:.3}–{hi:.3})",
            seeds_t.len() - 1
        )
    };
    let _ = writeln!(
        report,
        "| quantity | highmpc (seed 0) | paper |\n|---|---|---|"
    );
    let _ = writeln!(report, "| t_tra* [s] | {t_tra:.3}{over_seeds} | 1.25 |");
    let _ = writeln!(
        report,
        "| y–z error at traversal, High-MPC [m] | {:.3} | 0.24 |",
        high.yz_error_m
    );
    let _ = writeln!(
        report,
        "| y–z error at traversal, standard MPC (read at High-MPC's t_tra* node) [m] | {:.3} | 0.30 |",
        standard.yz_error_m
    );
    let at_crossing = |m: &crate::task::TraversalMetrics| {
        m.yz_error_at_crossing_m
            .map_or("no crossing".to_string(), |e| format!("{e:.3}"))
    };
    let _ = writeln!(
        report,
        "| y–z error where the plan crosses the gate plane, High-MPC / standard [m] | {} / {} | — |",
        at_crossing(&high),
        at_crossing(&standard)
    );
    let _ = writeln!(
        report,
        "| inputs at a bound, High-MPC / standard | {:.1} % / {:.1} % | less for High-MPC |\n",
        100.0 * high.at_bounds_fraction,
        100.0 * standard.at_bounds_fraction
    );
    let _ = writeln!(
        report,
        "![learning curves](learning_curves.png)\n\nMean reward per iteration, mean ± std over {} seeds per β0, and the policy's distribution (seed 0, β0 = 3).\n\n![planned trajectories](planned_trajectories.png)\n\nPlanned trajectories at t_tra* (High-MPC) and standard MPC against the gate.\n",
        scale.curve_seeds
    );

    // 2. Data collection.
    progress.stage(&format!("[2/5] data collection: {} samples", scale.samples));
    let t = Instant::now();
    let data_dir = out.join("data");
    let collect = CollectSettings::from_config(cfg, Some(scale.samples), run.seed, (0, 1));
    let collection = run_collection(cfg, &collect, &data_dir, run.jobs, progress)?;
    let (m, manifest) = (&collection.summary, collection.manifest);
    let collect_s = t.elapsed().as_secs_f64();
    timings.insert("collect_s".into(), json!(collect_s));
    let _ = writeln!(report, "## 2. Data collection (Algorithm 2)\n");
    let _ = writeln!(
        report,
        "{} samples from {} random episodes ({} passed the gate under the teacher) in {:.0} s ({:.0} samples/s). Searches: {} MPC solves; {} samples failed (scored with the batch's worst reward) from {} distinct failed solves ({}), after {} failed solves were rescued by a cold restart with the default settings. Warm-started labels vs a full cold restart on {} sampled steps: median |Δ| = {:.4} s, p95 = {:.4} s.\n",
        m.samples,
        m.episodes,
        m.passes,
        collect_s,
        m.samples_per_s,
        m.search_solves,
        m.search_failures,
        m.search_failures_by_status.values().sum::<usize>(),
        if m.search_failures_by_status.is_empty() {
            "none".to_string()
        } else {
            m.search_failures_by_status
                .iter()
                .map(|(k, v)| format!("{v} {k}"))
                .collect::<Vec<_>>()
                .join(", ")
        },
        m.search_recovered,
        m.label_checks,
        m.label_median_s,
        m.label_p95_s,
    );
    if let Some((count, median, p95)) = m.wml_comparison {
        let _ = writeln!(
            report,
            "Teacher: gradient ascent of the smooth reward through the MPC's sensitivities ({:.1} search solves per sample). Its labels against a full cold Algorithm 1 search on the same {count} checked steps: median |Δt_tra| = {median:.4} s, p95 = {p95:.4} s.\n",
            m.search_solves as f64 / m.samples.max(1) as f64,
        );
    }

    // 3. Training.
    progress.stage(&format!("[3/5] training: {} epochs", scale.epochs));
    let t = Instant::now();
    let train_settings = TrainSettings {
        epochs: scale.epochs,
        ..cfg.train_settings(run.seed)
    };
    let policy_path = out.join("policy.safetensors");
    let trained = train_policy(
        &TrainingRun {
            loss_curve: Some(out.join("loss_curve")),
            ..TrainingRun::single_gate(data_dir.clone(), policy_path.clone(), train_settings)
        },
        progress,
    )?;
    if let Some(Err(e)) = trained.loss_curve {
        return Err(e.into());
    }
    let (policy, rec) = (&trained.result.policy, &trained.result.record);
    let train_s = t.elapsed().as_secs_f64();
    timings.insert("train_s".into(), json!(train_s));
    let _ = writeln!(
        report,
        "## 3. Training the MLP (9 → 32 → 32 → 1, ReLU, Adam)\n"
    );
    let _ = writeln!(
        report,
        "{} samples, {} epochs, batch {}, learning rate {}; whole episodes held out for validation ({} samples, choosing the epoch) and test ({} samples): best epoch {}, validation RMSE {:.4} s (labels' std {:.3} s), **test RMSE {:.4} s, before the gate {:.4} s** (the labels there: std {:.3} s; after the gate every label is the constant 2T), {:.0} s. Weights: `policy.safetensors` (PyTorch layout), record: `{}`.\n\n![loss curve](loss_curve.png)\n",
        trained.samples,
        train_settings.epochs,
        train_settings.batch_size,
        train_settings.learning_rate,
        rec.n_validation,
        rec.n_test,
        rec.best_epoch,
        rec.validation_rmse,
        rec.validation_label_std,
        rec.test_rmse,
        rec.test_rmse_below_max,
        rec.test_label_std_below_max,
        train_s,
        sidecar_path(&policy_path).file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
    );

    // 4. Evaluation.
    progress.stage(&format!("[4/5] evaluation: {} episodes", scale.episodes));
    let t = Instant::now();
    let eval_seed = run.seed + 1_000_003;
    let tuning = if run.quick {
        TuningSettings::sweep()
    } else {
        TuningSettings::default()
    };
    let main = run_evaluation_with(
        cfg,
        &Evaluation {
            controllers: vec![
                ControllerSpec::HighMlp,
                ControllerSpec::Standard,
                ControllerSpec::Countdown(1.0),
                ControllerSpec::HeuristicTuned,
            ],
            episodes: scale.episodes,
            seed: eval_seed,
            jobs: run.jobs,
        },
        &tuning,
        Some(policy),
        progress,
    )?;
    let teacher = run_evaluation(
        cfg,
        &Evaluation {
            controllers: vec![ControllerSpec::HighSearch],
            episodes: scale.search_episodes,
            seed: eval_seed,
            jobs: run.jobs,
        },
        None,
        progress,
    )?;
    let eval_s = t.elapsed().as_secs_f64();
    timings.insert("eval_s".into(), json!(eval_s));
    let _ = writeln!(
        report,
        "## 4. Closed loop from random starts (docs/problem.md §4)\n"
    );
    let _ = writeln!(
        report,
        "{} episodes per controller from the same starts (seed {eval_seed}); `high-search` (Algorithm 1 online, the teacher) on the first {} of them. `heuristic:tuned` is the distance/speed rule with its V tuned on starts of its own ({}), never these.\n",
        scale.episodes, scale.search_episodes, tuning.describe()
    );
    let mut all = main.clone();
    all.extend(teacher.iter().cloned());
    let _ = writeln!(report, "{}", markdown_table(&all));
    let mlp = &main[0];
    let std_r = &main[1];
    let _ = writeln!(
        report,
        "High-MPC with the MLP passes in {:.1} % of episodes vs {:.1} % for standard MPC.\n",
        100.0 * mlp.pass_rate,
        100.0 * std_r.pass_rate
    );
    // The controllers of `main` flew the same starts: compare them start by start.
    let paired = paired_comparisons(
        main.iter()
            .map(|r| (r.name.as_str(), r.failed_episodes.as_slice())),
        scale.episodes,
    );
    let _ = writeln!(report, "{}", paired_markdown(&paired));

    // 4b. A short robustness sweep (the full one: `highmpc robustness`).
    let t = Instant::now();
    let mut sweep =
        super::robustness::RobustnessSweep::short((scale.episodes / 20).max(10), eval_seed);
    sweep.jobs = run.jobs;
    sweep.estimation = run.estimation;
    // Tuned again in each of the sweep's worlds: as many tuning starts as the sweep's
    // episodes, a coarser grid at the reduced scale, to keep the short sweep short.
    sweep.tuning = TuningSettings {
        grid: speed_grid(1.0, 8.0, if run.quick { 1.0 } else { 0.5 }),
        starts: sweep.episodes,
        ..TuningSettings::sweep()
    };
    progress.stage(&format!(
        "[4/5] robustness: {} perturbations at two levels, {} episodes each",
        sweep.levels.len(),
        sweep.episodes
    ));
    let rob_dir = out.join("robustness");
    let sweep_results = super::robustness::run_robustness(
        cfg,
        &sweep,
        super::robustness::SweepTask::Gate {
            policy: Some(policy),
        },
        &rob_dir,
        progress,
    )?;
    timings.insert("robustness_s".into(), json!(t.elapsed().as_secs_f64()));
    let _ = writeln!(
        report,
        "### Under model mismatch, delay and noise (a short sweep)\n\n{} episodes per controller and level, the same starts and draws for every controller; pass rate [Wilson 95 % interval] at the middle and the hardest level of each perturbation (nominal: the first line). Figures and the tables: [robustness/robustness.md](robustness/robustness.md); the full sweep is `highmpc robustness`. heuristic:tuned is tuned again in each world: {}.\n",
        sweep.episodes,
        sweep.tuning.describe()
    );
    let names = sweep.names();
    let _ = writeln!(report, "| perturbation | level | {} |", names.join(" | "));
    let _ = writeln!(report, "|---|---|{}", "---|".repeat(names.len()));
    let cell = super::robustness::pass_cell;
    if let Some(first) = sweep_results.first() {
        let cells: Vec<String> = first.reports[0].iter().map(cell).collect();
        let _ = writeln!(report, "| nominal | — | {} |", cells.join(" | "));
    }
    let mut worse = 0;
    for r in &sweep_results {
        for (l, reps) in r.levels.iter().zip(&r.reports).skip(1) {
            let cells: Vec<String> = reps.iter().map(cell).collect();
            let _ = writeln!(report, "| {} | {l} | {} |", r.key, cells.join(" | "));
            worse += reps
                .iter()
                .skip(1)
                .filter(|o| o.pass_rate > reps[0].pass_rate)
                .count();
        }
    }
    let _ = writeln!(
        report,
        "\nAt {worse} of these (perturbation, level, controller) points another controller passes more often than high-mlp; robustness/robustness.md lists them and whether the intervals overlap.\n"
    );

    // 5. Example flights (paper Fig. 6).
    progress.stage("[5/5] example flights");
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
            let from = FlightStart::new(start);
            let f = fly_and_record(cfg, spec, Some(policy), from, out, &stem, &title)?;
            let _ = writeln!(
                report,
                "- {} from θ = {theta:.2}: **{}** — ![{stem}]({stem}.gif) [panels]({stem}_panels.png)",
                spec.name(),
                if f.passed { "PASS" } else { "MISS" }
            );
            flights.push(f.summary);
        }
    }
    timings.insert("flights_s".into(), json!(t.elapsed().as_secs_f64()));
    let total_s = t_all.elapsed().as_secs_f64();
    timings.insert("total_s".into(), json!(total_s));
    let _ = writeln!(
        report,
        "\nThe effective configuration is in `config.toml` (`{}` repeats this run).\n\n## Timings\n",
        run.rerun
    );
    for (k, v) in &timings {
        let _ = writeln!(report, "- {k}: {:.1} s", v.as_f64().unwrap_or(f64::NAN));
    }
    let results = json!({
        "highmpc_version": env!("CARGO_PKG_VERSION"),
        "quick": run.quick,
        "seed": run.seed,
        "algorithm1": {
            "t_tra": t_tra, "solves": solves.scored, "distinct_solves": solves.distinct, "wall_ms": search_ms,
            "traversal": {"high": high, "standard": standard},
            "iterations": result.iterations.iter().map(|r| json!({"mean_reward": r.mean_reward, "mu": r.mu, "sigma": r.sigma})).collect::<Vec<_>>(),
            "learning_curves": curves.iter().map(|c| json!({"beta0": c.beta0, "mean": c.mean, "std": c.std, "final_t_tra": c.final_mu.iter().map(|m| m[0]).collect::<Vec<_>>()})).collect::<Vec<_>>(),
        },
        "collection": manifest,
        "training": {
            "samples": trained.samples, "epochs": train_settings.epochs, "best_epoch": rec.best_epoch,
            "validation_rmse_s": rec.validation_rmse, "test_rmse_s": rec.test_rmse,
            "test_rmse_before_gate_s": rec.test_rmse_below_max,
            "test_label_std_before_gate_s": rec.test_label_std_below_max, "seconds": train_s,
        },
        "evaluation": {"seed": eval_seed, "controllers": all, "paired": paired},
        "flights": flights,
        "timings_s": timings,
    });
    let text = serde_json::to_string_pretty(&results)?;
    let toml = cfg.to_toml();
    super::error::write_together(
        out,
        &[
            ("results.json", text.as_bytes()),
            ("config.toml", toml.as_bytes()),
            ("report.md", report.as_bytes()),
        ],
    )?;
    Ok(ReproductionOutcome {
        out: out.to_path_buf(),
        report,
        results,
        t_tra,
        high_mlp_pass_rate: mlp.pass_rate,
        standard_pass_rate: std_r.pass_rate,
        total_s,
    })
}
