//! The main job: every result of the paper end to end — Algorithm 1 at the fixed start with
//! its figures, data collection, training, evaluation, example flights — with `report.md`,
//! `results.json` and `config.toml` in one folder.

use super::collect::CollectSettings;
use super::collection::{run_collection, CollectionSummary};
use super::error::{create_dir, ExperimentError};
use super::eval::{fly_and_record, run_evaluation, ControllerSpec, Evaluation, FlightStart};
use super::figures::write_search_figures;
use super::progress::Progress;
use super::report::ControllerReport;
use super::robustness::{run_robustness, RobustnessSweep, SweepResult};
use super::search::{learning_curves, run_search, traversal_pair, FIGURE_BETAS};
use super::stats::{paired_comparisons, PairedComparison};
use super::train::{train_policy, TrainingRun};
use super::tuning::{speed_grid, TuningSettings};
use crate::config::Config;
use crate::learn::{sidecar_path, MlpPolicy, TrainSettings};
use crate::task::track::TrackMpc;
use crate::task::{Case, DecisionKind, GateState, TraversalMetrics};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The sizes of a reproduction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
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

    /// The evaluation's seed (its starts and worlds), apart from the collection's.
    pub fn evaluation_seed(&self) -> u64 {
        self.seed + 1_000_003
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
    /// The report (as written to `report.md`, rendered from `results`).
    pub report: String,
    /// The results, stage by stage (as written to `results.json`).
    pub results: ReproductionResults,
    /// Algorithm 1's traversal time at the fixed start \[s\].
    pub t_tra: f64,
    /// Pass rate of High-MPC with the MLP.
    pub high_mlp_pass_rate: f64,
    /// Pass rate of standard MPC.
    pub standard_pass_rate: f64,
    /// Wall time of the whole run \[s\].
    pub total_s: f64,
}

/// What [`reproduce`] found, stage by stage: written as `results.json`, and the only input of
/// `report.md` ([`ReproductionResults::report`]).
#[derive(Clone, Debug, serde::Serialize)]
pub struct ReproductionResults {
    /// The crate's version.
    pub highmpc_version: &'static str,
    /// Whether the run was at [`Scale::QUICK`].
    pub quick: bool,
    /// Seed of collection, training and evaluation.
    pub seed: u64,
    /// How the run was started and at what scale.
    pub run: RunRecord,
    /// Stage 1: Algorithm 1 at the fixed start.
    pub algorithm1: Algorithm1Stage,
    /// Stage 2: the data collection (the manifest's fields).
    pub collection: CollectionStage,
    /// Stage 3: the MLP's training.
    pub training: TrainingStage,
    /// Stage 4: the closed loop from random starts.
    pub evaluation: EvaluationStage,
    /// Stage 4b: the short robustness sweep.
    pub robustness: RobustnessStage,
    /// Stage 5: the example flights.
    pub flights: Vec<FlightRecord>,
    /// Wall time per stage and of the whole run \[s\].
    pub timings_s: BTreeMap<String, f64>,
}

/// How a run was started (quoted in its report's header) and its size.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunRecord {
    /// The command line (or what stands for it).
    pub invocation: String,
    /// How to repeat the run with its `config.toml`.
    pub rerun: String,
    /// Worker threads.
    pub threads: usize,
    /// Whether the run is smaller than the paper's.
    pub reduced: bool,
    /// The sizes after the overrides.
    pub scale: Scale,
}

/// Stage 1: Algorithm 1 at the fixed start (paper Fig. 3, Fig. 4); its figures are
/// `learning_curves.png` and `planned_trajectories.png`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Algorithm1Stage {
    /// The learned traversal time `t_tra*` (seed 0) \[s\].
    pub t_tra: f64,
    /// Samples scored.
    pub solves: usize,
    /// Distinct MPC solves.
    pub distinct_solves: usize,
    /// Wall time of the search \[ms\].
    pub wall_ms: f64,
    /// High-MPC's plan at `t_tra*` and standard MPC's, measured at the traversal.
    pub traversal: TraversalRecord,
    /// The search's iterations: batch mean reward, the policy's mean and covariance.
    pub iterations: Vec<SearchIterationRecord>,
    /// One learning curve per β0 over the curve seeds.
    pub learning_curves: Vec<LearningCurveRecord>,
    /// The search's samples per iteration `N`.
    pub samples: usize,
    /// Its initial weight temperature β0.
    pub beta0: f64,
    /// Its iterations.
    pub max_iterations: usize,
}

/// The two plans of stage 1, measured at the traversal.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TraversalRecord {
    /// High-MPC at `t_tra*`.
    pub high: TraversalMetrics,
    /// Standard MPC (read at High-MPC's `t_tra*` node).
    pub standard: TraversalMetrics,
}

/// One iteration of stage 1's search.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SearchIterationRecord {
    /// The batch's mean reward.
    pub mean_reward: f64,
    /// The policy's mean the batch was drawn from.
    pub mu: Vec<f64>,
    /// Its covariance.
    pub sigma: Vec<Vec<f64>>,
}

/// A learning curve of stage 1: the batch mean reward per iteration over seeds.
#[derive(Clone, Debug, serde::Serialize)]
pub struct LearningCurveRecord {
    /// The weight temperature.
    pub beta0: f64,
    /// Mean over seeds, per iteration.
    pub mean: Vec<f64>,
    /// Standard deviation over seeds, per iteration.
    pub std: Vec<f64>,
    /// Each seed's final `t_tra` \[s\].
    pub final_t_tra: Vec<f64>,
}

/// Stage 2: the collection's manifest (as in `data/`), and its headline figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CollectionStage {
    /// The manifest, field for field.
    #[serde(flatten)]
    pub manifest: serde_json::Value,
    /// The manifest's headline figures (every one of them also in the manifest).
    #[serde(skip)]
    pub summary: CollectionSummary,
}

/// Stage 3: the MLP's training, with whole episodes held out.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrainingStage {
    /// Samples read.
    pub samples: usize,
    /// Epochs.
    pub epochs: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// The epoch kept (best validation loss).
    pub best_epoch: usize,
    /// Validation samples.
    pub validation_samples: usize,
    /// Test samples.
    pub test_samples: usize,
    /// Validation RMSE \[s\].
    pub validation_rmse_s: f64,
    /// The validation labels' standard deviation \[s\].
    pub validation_label_std_s: f64,
    /// Test RMSE \[s\].
    pub test_rmse_s: f64,
    /// Test RMSE before the gate (labels below their maximum) \[s\].
    pub test_rmse_before_gate_s: f64,
    /// The test labels' standard deviation there \[s\].
    pub test_label_std_before_gate_s: f64,
    /// Wall time of the stage \[s\].
    pub seconds: f64,
    /// The weights' file name in the output folder.
    pub policy_file: String,
    /// The training record's file name beside it.
    pub record_file: String,
}

/// Stage 4: every controller from the same random starts, compared start by start.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EvaluationStage {
    /// The evaluation's seed (the starts).
    pub seed: u64,
    /// Episodes per controller.
    pub episodes: usize,
    /// Episodes of `high-search` (the first of the same starts).
    pub search_episodes: usize,
    /// How `heuristic:tuned` was tuned.
    pub tuning: String,
    /// One report per controller (`high-search` last).
    pub controllers: Vec<ControllerReport>,
    /// Start by start, among the controllers that flew every start.
    pub paired: Vec<PairedComparison>,
}

/// Stage 4b: a short robustness sweep (the full one is `highmpc robustness`), also written
/// into `robustness/`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RobustnessStage {
    /// Episodes per controller and level.
    pub episodes: usize,
    /// How `heuristic:tuned` was tuned in each world.
    pub tuning: String,
    /// The columns: the controllers' names.
    pub controllers: Vec<String>,
    /// Per perturbation, every controller at every level (the first level nominal).
    pub perturbations: Vec<SweepResult>,
}

/// Stage 5: one example flight (its summary, as in `<stem>_summary.json`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct FlightRecord {
    /// The flight's summary, field for field.
    #[serde(flatten)]
    pub summary: serde_json::Value,
    /// The controller (also the summary's `controller`).
    #[serde(skip)]
    pub controller: String,
    /// Whether it passed the gate (also the summary's `passed`).
    #[serde(skip)]
    pub passed: bool,
    /// The gate's release angle \[rad\].
    pub gate_theta0: f64,
    /// The files' stem: `<stem>.gif`, `<stem>_panels.png`.
    pub stem: String,
}

/// Runs the whole pipeline into `run.out`; stages and long phases are reported to `progress`.
/// Each stage returns its typed result; the report is rendered from them at the end.
pub fn reproduce(
    cfg: &Config,
    run: &Reproduction,
    progress: &dyn Progress,
) -> Result<ReproductionOutcome, ExperimentError> {
    let t_all = Instant::now();
    let scale = run.scale();
    let out: &Path = &run.out;
    create_dir(out)?;
    let mut timings = BTreeMap::new();
    let mut timed = |key: &str, t: Instant| {
        timings.insert(key.to_string(), t.elapsed().as_secs_f64());
    };

    progress.stage("[1/5] Algorithm 1 at the fixed start");
    let t = Instant::now();
    let algorithm1 = algorithm1_stage(cfg, &scale, out)?;
    timed("algorithm1_s", t);

    progress.stage(&format!("[2/5] data collection: {} samples", scale.samples));
    let t = Instant::now();
    let data_dir = out.join("data");
    let collect = CollectSettings::from_config(cfg, Some(scale.samples), run.seed, (0, 1));
    let c = run_collection(cfg, &collect, &data_dir, run.jobs, progress)?;
    let collection = CollectionStage {
        manifest: c.manifest,
        summary: c.summary,
    };
    timed("collect_s", t);

    progress.stage(&format!("[3/5] training: {} epochs", scale.epochs));
    let t = Instant::now();
    let (training, policy) = training_stage(cfg, run, &scale, &data_dir, progress)?;
    timed("train_s", t);

    progress.stage(&format!("[4/5] evaluation: {} episodes", scale.episodes));
    let t = Instant::now();
    let evaluation = evaluation_stage(cfg, run, &scale, &policy, progress)?;
    timed("eval_s", t);

    let t = Instant::now();
    let robustness = robustness_stage(cfg, run, &scale, &policy, progress)?;
    timed("robustness_s", t);

    progress.stage("[5/5] example flights");
    let t = Instant::now();
    let flights = flights_stage(cfg, &policy, out)?;
    timed("flights_s", t);
    let total_s = t_all.elapsed().as_secs_f64();
    timings.insert("total_s".into(), total_s);

    let results = ReproductionResults {
        highmpc_version: env!("CARGO_PKG_VERSION"),
        quick: run.quick,
        seed: run.seed,
        run: RunRecord {
            invocation: run.invocation.clone(),
            rerun: run.rerun.clone(),
            threads: run.jobs.unwrap_or_else(rayon::current_num_threads),
            reduced: run.reduced(),
            scale,
        },
        algorithm1,
        collection,
        training,
        evaluation,
        robustness,
        flights,
        timings_s: timings,
    };
    let report = results.report();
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
    let pass_rate = |name: &str| {
        let reports = &results.evaluation.controllers;
        reports
            .iter()
            .find(|r| r.name == name)
            .map_or(f64::NAN, |r| r.pass_rate)
    };
    Ok(ReproductionOutcome {
        out: out.to_path_buf(),
        report,
        t_tra: results.algorithm1.t_tra,
        high_mlp_pass_rate: pass_rate(ControllerSpec::HighMlp.name().as_str()),
        standard_pass_rate: pass_rate(ControllerSpec::Standard.name().as_str()),
        total_s,
        results,
    })
}

/// Algorithm 1 at the fixed start, its traversal against standard MPC's, the learning curves
/// over seeds, and the two figures written into `out`.
fn algorithm1_stage(
    cfg: &Config,
    scale: &Scale,
    out: &Path,
) -> Result<Algorithm1Stage, ExperimentError> {
    let t = Instant::now();
    let mut mpc = TrackMpc::single_gate(&cfg.scenario.mpc)?;
    let solver = cfg.solver.clone();
    let case = Case::fixed_start();
    let settings = cfg.search_settings();
    let reward = cfg.search.reward;
    let decision = DecisionKind::TraversalTime;
    let (result, solves) = run_search(&mpc, &solver, &case, &settings, reward, decision)?;
    let wall_ms = t.elapsed().as_secs_f64() * 1e3;
    let t_tra = result.mu[0];
    let pair = traversal_pair(&mut mpc, &solver, &case, t_tra)?;
    let curves = learning_curves(
        &mpc,
        &solver,
        &case,
        &settings,
        reward,
        decision,
        &FIGURE_BETAS,
        scale.curve_seeds,
    )?;
    write_search_figures(out, &mpc, &curves, &result, &pair.plans, t_tra)?;
    Ok(Algorithm1Stage {
        t_tra,
        solves: solves.scored,
        distinct_solves: solves.distinct,
        wall_ms,
        traversal: TraversalRecord {
            high: pair.high,
            standard: pair.standard,
        },
        iterations: (result.iterations.iter())
            .map(|r| SearchIterationRecord {
                mean_reward: r.mean_reward,
                mu: r.mu.clone(),
                sigma: r.sigma.clone(),
            })
            .collect(),
        learning_curves: (curves.into_iter())
            .map(|c| LearningCurveRecord {
                beta0: c.beta0,
                final_t_tra: c.final_mu.iter().map(|m| m[0]).collect(),
                mean: c.mean,
                std: c.std,
            })
            .collect(),
        samples: settings.samples,
        beta0: settings.beta0,
        max_iterations: settings.max_iterations,
    })
}

/// The MLP trained on the collection in `data_dir`, saved as `policy.safetensors` with its
/// record and loss curve.
fn training_stage(
    cfg: &Config,
    run: &Reproduction,
    scale: &Scale,
    data_dir: &Path,
    progress: &dyn Progress,
) -> Result<(TrainingStage, MlpPolicy), ExperimentError> {
    let t = Instant::now();
    let out: &Path = &run.out;
    let settings = TrainSettings {
        epochs: scale.epochs,
        ..cfg.train_settings(run.seed)
    };
    let policy_path = out.join("policy.safetensors");
    let trained = train_policy(
        &TrainingRun {
            loss_curve: Some(out.join("loss_curve")),
            ..TrainingRun::single_gate(data_dir.to_path_buf(), policy_path.clone(), settings)
        },
        progress,
    )?;
    if let Some(Err(e)) = trained.loss_curve {
        return Err(e.into());
    }
    let rec = &trained.result.record;
    let file_name = |p: &Path| {
        p.file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let stage = TrainingStage {
        samples: trained.samples,
        epochs: settings.epochs,
        batch_size: settings.batch_size,
        learning_rate: settings.learning_rate,
        best_epoch: rec.best_epoch,
        validation_samples: rec.n_validation,
        test_samples: rec.n_test,
        validation_rmse_s: rec.validation_rmse,
        validation_label_std_s: rec.validation_label_std,
        test_rmse_s: rec.test_rmse,
        test_rmse_before_gate_s: rec.test_rmse_below_max,
        test_label_std_before_gate_s: rec.test_label_std_below_max,
        seconds: t.elapsed().as_secs_f64(),
        policy_file: file_name(&policy_path),
        record_file: file_name(&sidecar_path(&policy_path)),
    };
    Ok((stage, trained.result.policy))
}

/// High-MPC with the MLP, standard MPC, the countdown and the tuned rule from the same random
/// starts ([`Reproduction::evaluation_seed`]), then `high-search` on the
/// first of them; compared start by start.
fn evaluation_stage(
    cfg: &Config,
    run: &Reproduction,
    scale: &Scale,
    policy: &MlpPolicy,
    progress: &dyn Progress,
) -> Result<EvaluationStage, ExperimentError> {
    let seed = run.evaluation_seed();
    let tuning = if run.quick {
        TuningSettings::sweep()
    } else {
        TuningSettings::default()
    };
    let evaluation = |controllers, episodes| Evaluation {
        jobs: run.jobs,
        tuning: tuning.clone(),
        ..Evaluation::new(cfg, controllers, episodes, seed)
    };
    let main = run_evaluation(
        cfg,
        None,
        &evaluation(
            vec![
                ControllerSpec::HighMlp,
                ControllerSpec::Standard,
                ControllerSpec::Countdown(1.0),
                ControllerSpec::HeuristicTuned,
            ],
            scale.episodes,
        ),
        Some(policy),
        progress,
    )?;
    let teacher = run_evaluation(
        cfg,
        None,
        &evaluation(vec![ControllerSpec::HighSearch], scale.search_episodes),
        None,
        progress,
    )?;
    // The controllers of `main` flew the same starts: compare them start by start.
    let paired = paired_comparisons(
        main.iter()
            .map(|r| (r.name.as_str(), r.failed_episodes.as_slice())),
        scale.episodes,
    );
    Ok(EvaluationStage {
        seed,
        episodes: scale.episodes,
        search_episodes: scale.search_episodes,
        tuning: tuning.describe(),
        controllers: main.into_iter().chain(teacher).collect(),
        paired,
    })
}

/// The short robustness sweep into `run.out/robustness`, the tuned rule tuned again in each
/// world.
fn robustness_stage(
    cfg: &Config,
    run: &Reproduction,
    scale: &Scale,
    policy: &MlpPolicy,
    progress: &dyn Progress,
) -> Result<RobustnessStage, ExperimentError> {
    let mut sweep = RobustnessSweep::short((scale.episodes / 20).max(10), run.evaluation_seed());
    sweep.jobs = run.jobs;
    sweep.estimation = run.estimation;
    // As many tuning starts as the sweep's episodes, a coarser grid at the reduced scale, to
    // keep the short sweep short.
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
    let out = run.out.join("robustness");
    let perturbations = run_robustness(cfg, &sweep, None, Some(policy), &out, progress)?;
    Ok(RobustnessStage {
        episodes: sweep.episodes,
        tuning: sweep.tuning.describe(),
        controllers: sweep.names(),
        perturbations,
    })
}

/// High-MPC with the MLP and standard MPC from the fixed start with the gate released from
/// θ = ±π/2 (paper Fig. 6), each recorded as a GIF and time panels in `out`.
fn flights_stage(
    cfg: &Config,
    policy: &MlpPolicy,
    out: &Path,
) -> Result<Vec<FlightRecord>, ExperimentError> {
    let quad = Case::fixed_start().quad;
    let mut flights = Vec::new();
    for theta in [std::f64::consts::FRAC_PI_2, -std::f64::consts::FRAC_PI_2] {
        for spec in [ControllerSpec::HighMlp, ControllerSpec::Standard] {
            let sign = if theta > 0.0 { "plus" } else { "minus" };
            let stem = format!("flight-{}-theta-{sign}", spec.name());
            let title = format!("{} — gate released from θ = {theta:.2}", spec.name());
            let from = FlightStart::new((quad, GateState::new(theta, 0.0)));
            let f = fly_and_record(cfg, spec, Some(policy), from, out, &stem, &title)?;
            flights.push(FlightRecord {
                summary: f.summary,
                controller: spec.name(),
                passed: f.passed,
                gate_theta0: theta,
                stem,
            });
        }
    }
    Ok(flights)
}
