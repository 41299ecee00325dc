//! The main job, one pipeline for every task: the search stage at one start with its figures,
//! Algorithm 2's data collection, training, the closed-loop evaluation, and the task's flights,
//! with `report.md`, `results.json` and `config.toml` in one folder. The task is the paper's
//! single gate (Algorithm 1 at the fixed start with its learning curves, a short robustness
//! sweep, recorded example flights) or a track with two gates ahead (the search comparison and
//! the reward landscape at the mirrored start: [`super::track_reproduce`]).

use super::collect::{CollectSettings, TrackTeacher};
use super::collection::{run_collection, CollectionSummary};
use super::error::{create_dir, ExperimentError};
use super::eval::{
    default_controllers, fly_and_record, run_evaluation, ControllerSpec, Evaluation, FlightStart,
    HEURISTIC_SPEED, ONLINE_SEARCH_EVERY,
};
use super::figures::write_search_figures;
use super::progress::Progress;
use super::report::ControllerReport;
pub use super::reproduce_scale::{CollectionSize, Scale, SearchScale};
use super::robustness::{run_robustness, RobustnessSweep, SweepResult};
use super::search::{learning_curves, run_search, traversal_pair, FIGURE_BETAS};
use super::stats::{paired_comparisons, PairedComparison};
use super::track::mirrored_start;
use super::track_reproduce::{
    self as track_stages, LandscapeStage, TrackCollectionStage, TrackResults, TrackRunRecord,
    TrackSearchStage,
};
use super::train::{train_policy, TrainingRun};
use super::tuning::{speed_grid, TuningSettings};
use crate::config::Config;
use crate::learn::{sidecar_path, MlpPolicy, TrainSettings};
use crate::policy::SearchMethod;
use crate::task::estimation::EstimationSettings;
use crate::task::track::{Track, TrackMpc, TrackSearchSettings};
use crate::task::{Case, DecisionKind, GateState, TraversalMetrics};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a reproduction flies, and what only that task has.
#[derive(Clone, Debug, PartialEq)]
pub enum ReproductionTask {
    /// The paper's single gate: Algorithm 1 at the fixed start with its learning curves, a
    /// short robustness sweep, example flights as GIFs and panels.
    SingleGate {
        /// The robustness sweep also flies every controller with these estimators (its
        /// `+ estimation` columns); the rest of the run is without them.
        estimation: Option<EstimationSettings>,
    },
    /// A track with two gates ahead (the landscape is over `(t_1, t_2)`): the search comparison
    /// and the reward landscape at the mirrored start, flights through every gate.
    Track {
        /// The track.
        track: Track,
        /// The collection's teacher and `high-search`'s method.
        teacher: SearchMethod,
    },
}

impl ReproductionTask {
    fn track(&self) -> Option<&Track> {
        match self {
            Self::SingleGate { .. } => None,
            Self::Track { track, .. } => Some(track),
        }
    }
}

/// A reproduction's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Reproduction {
    /// Output folder (created).
    pub out: PathBuf,
    /// The task.
    pub task: ReproductionTask,
    /// Reduced scale ([`Scale::QUICK`], [`Scale::TRACK_QUICK`]) instead of the full one.
    pub quick: bool,
    /// Worker threads (`None`: all cores).
    pub jobs: Option<usize>,
    /// Seed of collection, training and evaluation.
    pub seed: u64,
    /// Override of the collection's size, in the task's unit ([`CollectionSize`]).
    pub collect: Option<usize>,
    /// Override of the training epochs.
    pub epochs: Option<usize>,
    /// Override of the evaluation episodes per controller (also caps high-search's).
    pub episodes: Option<usize>,
    /// How the run was started, quoted in the report's header (e.g. the command line).
    pub invocation: String,
    /// How to repeat the run with the saved `config.toml`, quoted in the single gate's report.
    pub rerun: String,
}

impl Reproduction {
    /// A reproduction of the single gate into `out` at full scale with seed 0, all cores.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            task: ReproductionTask::SingleGate { estimation: None },
            quick: false,
            jobs: None,
            seed: 0,
            collect: None,
            epochs: None,
            episodes: None,
            invocation: "highmpc reproduce".into(),
            rerun: "highmpc reproduce with this config.toml".into(),
        }
    }

    /// The scale after the overrides.
    pub fn scale(&self) -> Scale {
        let mut scale = match (&self.task, self.quick) {
            (ReproductionTask::SingleGate { .. }, false) => Scale::FULL,
            (ReproductionTask::SingleGate { .. }, true) => Scale::QUICK,
            (ReproductionTask::Track { .. }, false) => Scale::TRACK_FULL,
            (ReproductionTask::Track { .. }, true) => Scale::TRACK_QUICK,
        };
        if let Some(n) = self.collect {
            scale.collection = match scale.collection {
                CollectionSize::Samples(_) => CollectionSize::Samples(n),
                CollectionSize::Episodes(_) => CollectionSize::Episodes(n),
            };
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

    /// The evaluation's seed (its starts and worlds): on the single gate apart from the
    /// collection's, on a track the run's seed (the tracks' evaluation and collection streams
    /// are apart already).
    pub fn evaluation_seed(&self) -> u64 {
        match self.task {
            ReproductionTask::SingleGate { .. } => self.seed + 1_000_003,
            ReproductionTask::Track { .. } => self.seed,
        }
    }

    /// Whether the run is smaller than the paper's.
    pub fn reduced(&self) -> bool {
        self.quick || self.collect.is_some() || self.epochs.is_some() || self.episodes.is_some()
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
    /// Wall time of the whole run \[s\].
    pub total_s: f64,
}

/// What [`reproduce`] found, stage by stage: written as `results.json` (each task in its
/// layout), and the only input of `report.md` ([`ReproductionResults::report`]).
#[derive(Clone, Debug, serde::Serialize)]
#[serde(untagged)]
pub enum ReproductionResults {
    /// The single gate's.
    SingleGate(Box<SingleGateResults>),
    /// A track's.
    Track(Box<TrackResults>),
}

impl ReproductionResults {
    /// One report per controller of the evaluation (`high-search` last).
    pub fn controllers(&self) -> &[ControllerReport] {
        match self {
            Self::SingleGate(r) => &r.evaluation.controllers,
            Self::Track(r) => &r.evaluation,
        }
    }

    fn timings_mut(&mut self) -> &mut BTreeMap<String, f64> {
        match self {
            Self::SingleGate(r) => &mut r.timings_s,
            Self::Track(r) => &mut r.timings_s,
        }
    }

    /// The all-gates pass rate of the controller `name` (NaN if it did not fly).
    pub fn pass_rate(&self, name: &str) -> f64 {
        (self.controllers().iter())
            .find(|r| r.name == name)
            .map_or(f64::NAN, |r| r.pass_rate)
    }
}

/// The single gate's results, stage by stage.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SingleGateResults {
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

/// How a single-gate run was started (quoted in its report's header) and its size.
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

/// Stage 1 of the single gate: Algorithm 1 at the fixed start (paper Fig. 3, Fig. 4); its
/// figures are `learning_curves.png` and `planned_trajectories.png`.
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

/// The collection stage: its manifest (as in `data/`), in the single gate's layout its fields.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CollectionStage {
    /// The manifest, field for field.
    #[serde(flatten)]
    pub manifest: serde_json::Value,
    /// The manifest's headline figures (every one of them also in the manifest).
    #[serde(skip)]
    pub summary: CollectionSummary,
    /// The manifest's file name in `data/` (beside the chunks).
    #[serde(skip)]
    pub manifest_file: String,
    /// Wall time of the stage \[s\].
    #[serde(skip)]
    pub seconds: f64,
}

/// The training stage: the MLP's training, with whole episodes held out.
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

/// The evaluation stage: every controller from the same random starts, compared start by start.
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

/// Stage 4b of the single gate: a short robustness sweep (the full one is `highmpc
/// robustness`), also written into `robustness/`.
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

/// Stage 5 of the single gate: one example flight (its summary, as in `<stem>_summary.json`).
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

/// Runs the whole pipeline of `run.task` into `run.out`; stages and long phases are reported
/// to `progress`. Each stage returns its typed result; the report is rendered from them at the
/// end, and `results.json`, `config.toml` and `report.md` are written together.
pub fn reproduce(
    cfg: &Config,
    run: &Reproduction,
    progress: &dyn Progress,
) -> Result<ReproductionOutcome, ExperimentError> {
    let t_all = Instant::now();
    let scale = run.scale();
    if let Some(track) = run.task.track() {
        track_stages::check_track_run(track, &scale)?;
    }
    let out: &Path = &run.out;
    create_dir(out)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(run.jobs.unwrap_or(0))
        .build()?;
    let mut timings = Timings::default();

    let search = search_stages(cfg, run, &scale, &pool, &mut timings, progress)?;
    // The shared stages are numbered after the task's search stages.
    let n = search.stages();
    progress.stage(&format!(
        "[{}/5] data collection: {}",
        n + 1,
        match scale.collection {
            CollectionSize::Samples(k) => format!("{k} samples"),
            CollectionSize::Episodes(k) =>
                format!("{k} episodes, the teacher searching at every step"),
        }
    ));
    let collection = timings.time("collect_s", || collection_stage(cfg, run, &scale, progress))?;
    progress.stage(&format!("[{}/5] training: {} epochs", n + 2, scale.epochs));
    let (training, policy) =
        timings.time("train_s", || training_stage(cfg, run, &scale, progress))?;
    let (evaluation_line, evaluation_key) = match run.task {
        ReproductionTask::SingleGate { .. } => (format!("{} episodes", scale.episodes), "eval_s"),
        ReproductionTask::Track { .. } => (
            format!(
                "{} episodes per controller, {} for high-search",
                scale.episodes, scale.search_episodes
            ),
            "evaluation_s",
        ),
    };
    progress.stage(&format!("[{}/5] evaluation: {evaluation_line}", n + 3));
    let evaluation = timings.time(evaluation_key, || {
        evaluation_stage(cfg, run, &scale, &policy, progress)
    })?;

    let threads = pool.current_num_threads();
    let mut results = match search {
        SearchStages::SingleGate {
            algorithm1,
            estimation,
        } => {
            let robustness = timings.time("robustness_s", || {
                robustness_stage(cfg, run, estimation, &scale, &policy, progress)
            })?;
            progress.stage("[5/5] example flights");
            let flights = timings.time("flights_s", || flights_stage(cfg, &policy, out))?;
            ReproductionResults::SingleGate(Box::new(SingleGateResults {
                highmpc_version: env!("CARGO_PKG_VERSION"),
                quick: run.quick,
                seed: run.seed,
                run: RunRecord {
                    invocation: run.invocation.clone(),
                    rerun: run.rerun.clone(),
                    threads,
                    reduced: run.reduced(),
                    scale,
                },
                algorithm1,
                collection,
                training,
                evaluation,
                robustness,
                flights,
                timings_s: BTreeMap::new(),
            }))
        }
        SearchStages::Track {
            track,
            teacher,
            search,
            landscape,
        } => {
            let (world, base) = evaluation_settings(cfg, run, &scale);
            let flights = track_stages::flights_stage(
                &world,
                track,
                &base,
                &policy,
                &evaluation.controllers,
                out,
            )?;
            let mpc_config = track.mpc_config(&cfg.scenario.mpc);
            ReproductionResults::Track(Box::new(TrackResults {
                track: track.name.clone(),
                seed: run.seed,
                teacher,
                threads,
                quick: run.quick,
                run: TrackRunRecord {
                    highmpc_version: env!("CARGO_PKG_VERSION"),
                    invocation: run.invocation.clone(),
                    scale,
                    gate_planes: track.gates.iter().map(|g| g.plane()).collect(),
                    goal: track.goal,
                    horizon: track.horizon,
                    alpha: mpc_config.alpha,
                },
                search,
                landscape,
                collection: TrackCollectionStage {
                    episodes: scale.collection.count(),
                    samples: collection.summary.samples,
                    seconds: collection.seconds,
                    manifest_file: collection.manifest_file,
                    manifest: collection.manifest,
                },
                training: policy.track_record().cloned(),
                evaluation: evaluation.controllers,
                paired: evaluation.paired,
                high_search_every: ONLINE_SEARCH_EVERY,
                heuristic_speed: HEURISTIC_SPEED,
                flights,
                timings_s: BTreeMap::new(),
            }))
        }
    };
    let total_s = t_all.elapsed().as_secs_f64();
    timings.0.insert("total_s".into(), total_s);
    *results.timings_mut() = timings.0;

    let report = results.report();
    let text = serde_json::to_string_pretty(&results)?;
    let track = run.task.track();
    let recorded = recorded_config(cfg, &run.task);
    let (cfg_toml, track_toml) = (recorded.to_toml(), track.map(Track::to_toml));
    let mut files = vec![
        ("results.json", text.as_bytes()),
        ("config.toml", cfg_toml.as_bytes()),
    ];
    if let Some(t) = &track_toml {
        files.push(("track.toml", t.as_bytes()));
    }
    files.push(("report.md", report.as_bytes()));
    super::error::write_together(out, &files)?;
    Ok(ReproductionOutcome {
        out: out.to_path_buf(),
        report,
        results,
        total_s,
    })
}

/// The wall time of each stage, by its key in `timings_s`.
#[derive(Default)]
struct Timings(BTreeMap<String, f64>);

impl Timings {
    fn time<T>(&mut self, key: &str, stage: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let value = stage();
        self.0.insert(key.to_string(), t.elapsed().as_secs_f64());
        value
    }
}

/// What the task's own search stages found, with what its later stages of its own need.
enum SearchStages<'a> {
    SingleGate {
        algorithm1: Algorithm1Stage,
        estimation: Option<EstimationSettings>,
    },
    Track {
        track: &'a Track,
        teacher: SearchMethod,
        search: TrackSearchStage,
        landscape: LandscapeStage,
    },
}

impl SearchStages<'_> {
    /// How many stages they were.
    fn stages(&self) -> usize {
        match self {
            Self::SingleGate { .. } => 1,
            Self::Track { .. } => 2,
        }
    }
}

/// The task's search stages, in `pool`: Algorithm 1 at the fixed start with its learning
/// curves on the single gate; on a track the search comparison and the reward landscape at the
/// mirrored start.
fn search_stages<'a>(
    cfg: &Config,
    run: &'a Reproduction,
    scale: &Scale,
    pool: &rayon::ThreadPool,
    timings: &mut Timings,
    progress: &dyn Progress,
) -> Result<SearchStages<'a>, ExperimentError> {
    let out: &Path = &run.out;
    let seeds = scale.search.seeds();
    Ok(match &run.task {
        ReproductionTask::SingleGate { estimation } => {
            progress.stage("[1/5] Algorithm 1 at the fixed start");
            let algorithm1 = timings.time("algorithm1_s", || {
                pool.install(|| algorithm1_stage(cfg, seeds, out))
            })?;
            SearchStages::SingleGate {
                algorithm1,
                estimation: *estimation,
            }
        }
        ReproductionTask::Track { track, teacher } => {
            let (start, settings) = (mirrored_start(track), TrackSearchSettings::default());
            progress.stage("[1/5] the search at the mirrored start");
            let search = timings.time("search_s", || {
                pool.install(|| {
                    track_stages::search_stage(cfg, track, &start, &settings, seeds, out)
                })
            })?;
            progress.stage("[2/5] the reward landscape at the mirrored start");
            let grid = scale.search.grid().unwrap_or(0);
            let landscape = timings.time("landscape_s", || {
                pool.install(|| {
                    track_stages::landscape_stage(cfg, track, &start, &search, grid, out)
                })
            })?;
            SearchStages::Track {
                track,
                teacher: *teacher,
                search,
                landscape,
            }
        }
    })
}

/// Algorithm 1 at the fixed start, its traversal against standard MPC's, the learning curves
/// over `curve_seeds` seeds, and the two figures written into `out`.
fn algorithm1_stage(
    cfg: &Config,
    curve_seeds: u64,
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
        curve_seeds,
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

/// Algorithm 2's collection into `data/`, in the resumable chunks of [`run_collection`] (a
/// rerun of the same settings reuses them): on the single gate by samples, on a track by
/// episodes with the teacher searching at every step.
fn collection_stage(
    cfg: &Config,
    run: &Reproduction,
    scale: &Scale,
    progress: &dyn Progress,
) -> Result<CollectionStage, ExperimentError> {
    let t = Instant::now();
    let n = scale.collection.count();
    let settings = match &run.task {
        ReproductionTask::SingleGate { .. } => {
            CollectSettings::from_config(cfg, Some(n), run.seed, (0, 1))
        }
        ReproductionTask::Track { track, teacher } => {
            let teacher = TrackTeacher::new(track.clone(), n, *teacher);
            CollectSettings::on_track(cfg, teacher, run.seed, (0, 1))
        }
    };
    let c = run_collection(cfg, &settings, &run.out.join("data"), run.jobs, progress)?;
    Ok(CollectionStage {
        manifest_file: (c.manifest_path.file_name())
            .map_or(String::new(), |f| f.to_string_lossy().into_owned()),
        manifest: c.manifest,
        summary: c.summary,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// The MLP trained on the collection in `data/` by [`train_policy`] (on a track with the mirror
/// images when the track is its own), saved as `policy.safetensors` (a track's
/// `track_policy.safetensors`) with its record and loss curve.
fn training_stage(
    cfg: &Config,
    run: &Reproduction,
    scale: &Scale,
    progress: &dyn Progress,
) -> Result<(TrainingStage, MlpPolicy), ExperimentError> {
    let t = Instant::now();
    let out: &Path = &run.out;
    let settings = TrainSettings {
        epochs: scale.epochs,
        ..cfg.train_settings(run.seed)
    };
    let data = out.join("data");
    let (training, prefix) = match &run.task {
        ReproductionTask::SingleGate { .. } => {
            let policy = out.join("policy.safetensors");
            (TrainingRun::single_gate(data, policy, settings), "")
        }
        ReproductionTask::Track { track, .. } => {
            let (policy, mirror) = (
                out.join("track_policy.safetensors"),
                track.mirror_symmetric(&cfg.scenario.mpc),
            );
            let training = TrainingRun::for_track(data, policy, settings, track, mirror);
            (training, "track_")
        }
    };
    let training = TrainingRun {
        loss_curve: Some(out.join(format!("{prefix}loss_curve"))),
        ..training
    };
    let trained = train_policy(&training, progress)?;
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
        policy_file: file_name(&training.policy),
        record_file: file_name(&sidecar_path(&training.policy)),
    };
    Ok((stage, trained.result.policy))
}

/// The world (the configuration's `[perturbation]`, on either task) and the settings of the
/// evaluation: high-mlp, standard MPC, the task's simple
/// rule (the countdown, or the distance/speed rule) and the tuned rule from the same random
/// starts ([`Reproduction::evaluation_seed`]); `high-search` as [`Evaluation::new`] has it.
fn evaluation_settings(cfg: &Config, run: &Reproduction, scale: &Scale) -> (Config, Evaluation) {
    let controllers = default_controllers(true, run.task.track().is_some());
    let mut evaluation = Evaluation {
        jobs: run.jobs,
        ..Evaluation::new(cfg, controllers, scale.episodes, run.evaluation_seed())
    };
    match &run.task {
        ReproductionTask::SingleGate { .. } => {
            // The reduced scale tunes on the sweep's coarser grid.
            if run.quick {
                evaluation.tuning = TuningSettings::sweep();
            }
            (cfg.clone(), evaluation)
        }
        ReproductionTask::Track { teacher, .. } => {
            evaluation.method = *teacher;
            (cfg.clone(), evaluation)
        }
    }
}

/// The run's `config.toml`: a track's holds its track and its teacher, so `highmpc --config
/// config.toml reproduce` reruns it without another file or flag; the single gate's is the
/// configuration as given (its teacher is the configuration's already).
fn recorded_config(cfg: &Config, task: &ReproductionTask) -> Config {
    let mut recorded = cfg.clone();
    if let ReproductionTask::Track { track, teacher } = task {
        recorded.track = Some(track.clone());
        recorded.collect.teacher.method = *teacher;
    }
    recorded
}

/// The controllers of [`evaluation_settings`], then `high-search` (the teacher online; on a
/// track searching every [`ONLINE_SEARCH_EVERY`] steps) from the first of the same starts;
/// compared start by start.
fn evaluation_stage(
    cfg: &Config,
    run: &Reproduction,
    scale: &Scale,
    policy: &MlpPolicy,
    progress: &dyn Progress,
) -> Result<EvaluationStage, ExperimentError> {
    let (world, base) = evaluation_settings(cfg, run, scale);
    let track = run.task.track();
    let mut controllers = run_evaluation(&world, track, &base, Some(policy), progress)?;
    let flew_every_start = controllers.len();
    if scale.search_episodes > 0 {
        let online = Evaluation {
            controllers: vec![ControllerSpec::HighSearch],
            episodes: scale.search_episodes,
            ..base.clone()
        };
        controllers.extend(run_evaluation(
            &world,
            track,
            &online,
            Some(policy),
            progress,
        )?);
    }
    // Start by start among the controllers that flew every start; the single gate's pairing
    // leaves high-search out also when it flew them all, as its results always have.
    let pairable = match run.task {
        ReproductionTask::SingleGate { .. } => &controllers[..flew_every_start],
        ReproductionTask::Track { .. } => &controllers[..],
    };
    let paired = paired_comparisons(
        (pairable.iter())
            .filter(|r| r.episodes == scale.episodes)
            .map(|r| (r.name.as_str(), r.failed_episodes.as_slice())),
        scale.episodes,
    );
    Ok(EvaluationStage {
        seed: base.seed,
        episodes: scale.episodes,
        search_episodes: scale.search_episodes,
        tuning: base.tuning.describe(),
        controllers,
        paired,
    })
}

/// The single gate's short robustness sweep into `run.out/robustness`, the tuned rule tuned
/// again in each world.
fn robustness_stage(
    cfg: &Config,
    run: &Reproduction,
    estimation: Option<EstimationSettings>,
    scale: &Scale,
    policy: &MlpPolicy,
    progress: &dyn Progress,
) -> Result<RobustnessStage, ExperimentError> {
    let mut sweep = RobustnessSweep::short((scale.episodes / 20).max(10), run.evaluation_seed());
    sweep.jobs = run.jobs;
    sweep.estimation = estimation;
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

/// The single gate's example flights: High-MPC with the MLP and standard MPC from the fixed
/// start with the gate released from θ = ±π/2 (paper Fig. 6), each recorded as a GIF and time
/// panels in `out`.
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
            let f = fly_and_record(cfg, None, spec, Some(policy), from, out, &stem, &title)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A track's config.toml reruns the same run: its track and the teacher it collected with
    /// (`--teacher` included), whatever the configuration's own teacher.
    #[test]
    fn a_tracks_recorded_configuration_holds_its_track_and_teacher() {
        let cfg = Config::default();
        assert_eq!(cfg.collect.teacher.method, SearchMethod::Wml);
        let task = ReproductionTask::Track {
            track: Track::mg2(),
            teacher: SearchMethod::Gradient,
        };
        let text = recorded_config(&cfg, &task).to_toml();
        let rerun = Config::from_toml_str(&text).unwrap();
        assert_eq!(rerun.collect.teacher.method, SearchMethod::Gradient);
        assert_eq!(rerun.track, Some(Track::mg2()));
        let single = ReproductionTask::SingleGate { estimation: None };
        assert_eq!(recorded_config(&cfg, &single), cfg);
    }
}
