//! Closed-loop evaluation of high-level controllers from the same random starts
//! (docs/problem.md §4), and single recorded flights with their figures.

use super::error::{create_dir, write_err, ExperimentError};
use super::figures::{flight_of, write_flight};
use super::progress::Progress;
pub use super::stats::Quantiles;
use super::stats::{wilson_interval, Z95};
use super::tuning::{tune_heuristic, TuningResult, TuningSettings};
use crate::config::Config;
use crate::io::write_atomic;
use crate::learn::mlp::MlpPolicy;
use crate::solver::SolverSettings;
use crate::task::estimation::EstimationSettings;
use crate::task::track::{
    CountdownPolicy, HeuristicPolicy, StandardPolicy, TrackDecision, TrackMpc, TrackPolicy,
};
use crate::task::{
    run_perturbed_episode, EpisodeResult, FlightController, GateMpc, GateState, Perturbation,
    SimConfig, StartDistribution, State, TeacherPolicy, TeacherSettings,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::Path;
use std::str::FromStr;

/// A high-level controller of the evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ControllerSpec {
    /// `high-mlp`: the MLP predicts `t_tra` every step.
    HighMlp,
    /// `high-search`: Algorithm 1 online at every step (the teacher).
    HighSearch,
    /// `standard`: `w_k = 1`.
    Standard,
    /// `countdown:T`: `t_tra = max(T − t, 0)`.
    Countdown(f64),
    /// `heuristic[:V]`: `t_tra` = the distance to the gate (on a track: the path through the
    /// gates ahead) over an average speed `V` \[m/s\] (default 3).
    Heuristic(f64),
    /// `heuristic:tuned`: the heuristic with the `V` that passes most often on tuning starts of
    /// the same world ([`super::tuning`]); the evaluation resolves it to `heuristic:V` before
    /// flying.
    HeuristicTuned,
}

/// The heuristic's default average speed \[m/s\].
pub const HEURISTIC_SPEED: f64 = 3.0;

impl ControllerSpec {
    /// The controller's name (`high-mlp`, `high-search`, `standard`, `countdown:T`); parsed
    /// back by [`FromStr`].
    pub fn name(&self) -> String {
        match self {
            ControllerSpec::HighMlp => "high-mlp".into(),
            ControllerSpec::HighSearch => "high-search".into(),
            ControllerSpec::Standard => "standard".into(),
            ControllerSpec::Countdown(t) => format!("countdown:{t}"),
            ControllerSpec::Heuristic(v) if *v == HEURISTIC_SPEED => "heuristic".into(),
            ControllerSpec::Heuristic(v) => format!("heuristic:{v}"),
            ControllerSpec::HeuristicTuned => "heuristic:tuned".into(),
        }
    }
}

/// A controller name that does not parse.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("controller `{input}`: {expected}")]
pub struct ParseControllerError {
    /// The text given.
    pub input: String,
    /// What is accepted.
    pub expected: &'static str,
}

impl FromStr for ControllerSpec {
    type Err = ParseControllerError;
    fn from_str(s: &str) -> Result<Self, ParseControllerError> {
        let err = |expected| ParseControllerError {
            input: s.to_string(),
            expected,
        };
        match s {
            "high-mlp" => Ok(Self::HighMlp),
            "high-search" => Ok(Self::HighSearch),
            "standard" => Ok(Self::Standard),
            "heuristic" => Ok(Self::Heuristic(HEURISTIC_SPEED)),
            "heuristic:tuned" => Ok(Self::HeuristicTuned),
            _ if s.starts_with("heuristic:") => match s["heuristic:".len()..].parse::<f64>() {
                Ok(v) if v.is_finite() && v > 0.0 => Ok(Self::Heuristic(v)),
                _ => Err(err(
                    "heuristic:V needs an average speed V in m/s > 0 (or heuristic:tuned)",
                )),
            },
            _ => match s.strip_prefix("countdown:") {
                // A parse rule only: the bound of T is the configured horizon's, checked by
                // ControllerSpec::validate.
                Some(t) => match t.parse::<f64>() {
                    Ok(v) if v.is_finite() && v >= 0.0 => Ok(Self::Countdown(v)),
                    _ => Err(err("countdown:T needs T in seconds >= 0")),
                },
                None => Err(err(
                    "expected high-mlp, high-search, standard, countdown:T, heuristic[:V] or \
                     heuristic:tuned",
                )),
            },
        }
    }
}

impl ControllerSpec {
    /// Checks the controller against an MPC whose longest traversal time is `t_max` \[s\]:
    /// `countdown:T` starts at `t_tra = T`, so `T` must lie within `[0, t_max]`.
    pub fn validate(&self, t_max: f64) -> Result<(), ExperimentError> {
        match *self {
            ControllerSpec::Countdown(t) if !(t.is_finite() && (0.0..=t_max).contains(&t)) => {
                Err(ExperimentError::setting(
                    "controller",
                    self.name(),
                    format!("countdown:T with T in seconds within [0, {t_max}]"),
                ))
            }
            _ => Ok(()),
        }
    }
}

/// One controller's statistics over the evaluation's episodes.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ControllerReport {
    /// Controller name.
    pub name: String,
    /// Episodes flown.
    pub episodes: usize,
    /// Fraction of episodes that passed through the gate opening.
    pub pass_rate: f64,
    /// Wilson 95 % interval of the pass rate `[lo, hi]`.
    pub pass_rate_ci95: [f64; 2],
    /// The pass rate when the opening is scaled by each factor 0.1, 0.2, …, 1.0 (both sides):
    /// `(scale, pass rate)`; 1.0 is `pass_rate`.
    pub pass_rate_by_tolerance: Vec<(f64, f64)>,
    /// The solves that failed, by status (`max_iterations`, `line_search_failed`, …).
    pub failures_by_status: std::collections::BTreeMap<String, usize>,
    /// Distance from the gate centre at the crossing \[m\] (episodes that crossed).
    pub miss_m: Quantiles,
    /// Episodes that never crossed the gate plane.
    pub no_crossing: usize,
    /// The episodes that did not pass, by their index among the evaluation's starts (0-based,
    /// ascending): with two controllers on the same starts, which starts each one missed. `fly
    /// --seed S --episode I` flies episode `I` of `eval --seed S` again.
    pub failed_episodes: Vec<usize>,
    /// Crossing time \[s\].
    pub crossing_time_s: Quantiles,
    /// Final distance to the goal hover position \[m\].
    pub final_goal_distance_m: Quantiles,
    /// Fraction of applied input components at a bound (within 1e-6).
    pub at_bounds_fraction: f64,
    /// Steps whose MPC solve failed (fallback applied).
    pub failures: usize,
    /// Steps whose warm solve failed and a cold restart recovered (not in `failures`).
    pub recovered_by_cold_restart: usize,
    /// MPC solve time per step \[ms\].
    pub solve_ms: Quantiles,
    /// Whole-step latency (policy + MPC) \[ms\].
    pub step_ms: Quantiles,
    /// Policy time per step \[ms\].
    pub policy_ms: Quantiles,
    /// `heuristic:tuned` only: the `V` \[m/s\] it was tuned to and flew.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tuned_speed: Option<f64>,
    /// `heuristic:tuned` only: its tuning (grid, passes per `V`, seed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tuning: Option<TuningResult>,
}

/// The ChaCha stream of evaluation starts. Data collection draws its starts from stream 0 of
/// other keys: the two never share a start, whatever their seeds.
pub const EVALUATION_STREAM: u64 = 1;

/// The starts of an evaluation: `episodes` random starts from `seed` (the same for every
/// controller), drawn from [`EVALUATION_STREAM`], disjoint from any collection's.
pub fn evaluation_starts(
    dist: &StartDistribution,
    seed: u64,
    episodes: usize,
) -> Vec<(State, GateState)> {
    let mut rng = evaluation_rng(seed);
    (0..episodes).map(|_| dist.sample(&mut rng)).collect()
}

/// The random stream an evaluation of `seed` draws its starts from (single gate and tracks).
pub(crate) fn evaluation_rng(seed: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(EVALUATION_STREAM);
    rng
}

/// How the closed loop runs: the simulation, the loop's MPC solver, and the teacher (for
/// `high-search`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClosedLoop {
    /// Simulation settings.
    pub sim: SimConfig,
    /// Settings of the loop's MPC solves.
    pub solver: SolverSettings,
    /// The teacher's settings (Algorithm 1 online).
    pub teacher: TeacherSettings,
    /// How the simulated world differs from the MPC's model (nominal by default).
    pub perturbation: Perturbation,
    /// The controller's online estimators (all off by default).
    pub estimation: EstimationSettings,
}

impl ClosedLoop {
    /// The closed loop as configured (`[simulation]`, `[solver]`, `[collect.teacher]`,
    /// `[perturbation]`, `[estimation]` with the world's delay as the known one when it sets
    /// none).
    pub fn from_config(cfg: &Config) -> Self {
        Self {
            sim: cfg.simulation.clone(),
            solver: cfg.solver.clone(),
            teacher: cfg.teacher_settings(),
            perturbation: cfg.perturbation,
            estimation: cfg.estimation.with_known_delay(cfg.perturbation.delay),
        }
    }
}

/// `controller` in a loop of period `step` with the estimators `estimation` switches on; an
/// invalid setting is an error naming its `estimation.*` field.
pub fn with_estimators(
    controller: FlightController,
    step: f64,
    estimation: &EstimationSettings,
) -> Result<FlightController, ExperimentError> {
    controller
        .with_period(step)
        .with_estimation(estimation)
        // The configuration's check already ran these; a configuration built in code may not.
        .map_err(|e| {
            ExperimentError::setting(
                "estimation",
                format!("{} = {}", e.path, e.value),
                e.expected,
            )
        })
}

/// The seed of episode `i`'s perturbation draws in an evaluation of seed `seed`: a function of
/// the two alone, so every controller meets the same wind and noise.
pub fn perturbation_seed(seed: u64, i: usize) -> u64 {
    crate::experiments::collect::episode_seed(seed ^ 0x0005_EED0_FA1F, i)
}

/// Flies one controller from one start (`seed`: the perturbation's draws, see
/// [`perturbation_seed`]).
pub fn fly(
    mpc: &GateMpc,
    spec: ControllerSpec,
    policy: Option<&MlpPolicy>,
    setup: &ClosedLoop,
    start: (State, GateState),
    seed: u64,
) -> Result<EpisodeResult, ExperimentError> {
    let (teacher, sim) = (&setup.teacher, &setup.sim);
    let controller = FlightController::single_gate(mpc.config(), setup.solver.clone())?;
    let controller = with_estimators(controller, sim.step, &setup.estimation)?;
    let p = &setup.perturbation;
    let run = |hl: &mut dyn TrackPolicy| run_perturbed_episode(controller, hl, start, sim, p, seed);
    Ok(match spec {
        ControllerSpec::HighMlp => {
            let p = policy.ok_or_else(|| ExperimentError::PolicyRequired {
                controller: spec.name(),
            })?;
            run(&mut p.clone())
        }
        ControllerSpec::HighSearch => run(&mut TeacherPolicy::new(mpc, teacher.clone())),
        ControllerSpec::Standard => run(&mut StandardPolicy),
        ControllerSpec::Countdown(t) => run(&mut CountdownPolicy { times: vec![t] }),
        ControllerSpec::HeuristicTuned => {
            return Err(ExperimentError::setting(
                "controller",
                spec.name(),
                "a controller to fly: heuristic:tuned is tuned first (run_evaluation resolves it \
                 to heuristic:V)",
            ))
        }
        ControllerSpec::Heuristic(speed) => run(&mut DistanceHeuristic {
            speed,
            t_max: mpc.config().max_traversal_time(),
        }),
    })
}

/// The single gate's distance/speed heuristic: the track rule's `t_tra = |p − p_gate| / V`
/// ([`HeuristicPolicy`]), clipped to `[0, t_max]`.
#[derive(Clone, Copy, Debug)]
pub struct DistanceHeuristic {
    /// The average speed `V` \[m/s\].
    pub speed: f64,
    /// The longest traversal time \[s\].
    pub t_max: f64,
}

impl TrackPolicy for DistanceHeuristic {
    fn decide(
        &mut self,
        mpc: &TrackMpc,
        _t: f64,
        quad: &State,
        gates: &[GateState],
        next: usize,
    ) -> TrackDecision {
        let mut times = HeuristicPolicy { speed: self.speed }.times(mpc, quad, gates, next);
        for t in &mut times {
            *t = t.clamp(0.0, self.t_max);
        }
        TrackDecision::high(&times)
    }
}

/// Evaluates one controller over `starts`, episodes in parallel on the current rayon pool.
pub fn evaluate(
    mpc: &GateMpc,
    spec: ControllerSpec,
    policy: Option<&MlpPolicy>,
    setup: &ClosedLoop,
    starts: &[(State, GateState)],
    seed: u64,
    on_episode: &(dyn Fn() + Sync),
) -> Result<(ControllerReport, Vec<EpisodeResult>), ExperimentError> {
    let episodes: Vec<EpisodeResult> = starts
        .par_iter()
        .enumerate()
        .map(|(i, s)| {
            let r = fly(mpc, spec, policy, setup, *s, perturbation_seed(seed, i));
            on_episode();
            r
        })
        .collect::<Result<_, _>>()?;
    Ok((summarize(mpc, spec, &episodes), episodes))
}

/// Statistics of a controller's episodes.
pub fn summarize(
    mpc: &GateMpc,
    spec: ControllerSpec,
    episodes: &[EpisodeResult],
) -> ControllerReport {
    let cfg = mpc.config();
    let mut miss = Vec::new();
    let mut crossing = Vec::new();
    let mut goal = Vec::new();
    let mut solve = Vec::new();
    let mut step = Vec::new();
    let mut policy_ms = Vec::new();
    let (mut passes, mut no_crossing, mut failures, mut at_bound, mut inputs) = (0, 0, 0, 0, 0);
    let mut recovered = 0;
    let scales: Vec<f64> = (1..=10).map(|i| i as f64 / 10.0).collect();
    let mut passes_at = vec![0usize; scales.len()];
    let mut by_status = std::collections::BTreeMap::new();
    let mut failed_episodes = Vec::new();
    for (i, ep) in episodes.iter().enumerate() {
        if !ep.passed() {
            failed_episodes.push(i);
        }
        match ep.crossing {
            Some(c) => {
                miss.push(c.miss);
                crossing.push(c.time);
                passes += usize::from(c.passed);
                for (n, s) in passes_at.iter_mut().zip(&scales) {
                    let inside = c.across.abs() <= s * crate::task::sim::GATE_HALF_WIDTH
                        && c.along.abs() <= s * crate::task::sim::GATE_HALF_HEIGHT;
                    *n += usize::from(inside);
                }
            }
            None => no_crossing += 1,
        }
        for s in ep.steps.iter().filter(|s| !s.status.is_success()) {
            *by_status.entry(s.status.as_str().to_string()).or_insert(0) += 1;
        }
        let d = ((ep.final_quad[0] - cfg.goal[0]).powi(2)
            + (ep.final_quad[1] - cfg.goal[1]).powi(2)
            + (ep.final_quad[2] - cfg.goal[2]).powi(2))
        .sqrt();
        goal.push(d);
        failures += ep.failures;
        recovered += ep.recovered;
        for s in &ep.steps {
            let ms = s.solve_time.as_secs_f64() * 1e3;
            let pm = s.policy_time.as_secs_f64() * 1e3;
            solve.push(ms);
            policy_ms.push(pm);
            step.push(ms + pm);
            for i in 0..4 {
                inputs += 1;
                if (s.input[i] - cfg.input_lower[i]).abs() <= 1e-6
                    || (s.input[i] - cfg.input_upper[i]).abs() <= 1e-6
                {
                    at_bound += 1;
                }
            }
        }
    }
    ControllerReport {
        name: spec.name(),
        episodes: episodes.len(),
        pass_rate: passes as f64 / episodes.len().max(1) as f64,
        pass_rate_ci95: wilson_interval(passes, episodes.len(), Z95),
        pass_rate_by_tolerance: scales
            .iter()
            .zip(&passes_at)
            .map(|(s, n)| (*s, *n as f64 / episodes.len().max(1) as f64))
            .collect(),
        failures_by_status: by_status,
        miss_m: Quantiles::of(&mut miss),
        no_crossing,
        failed_episodes,
        crossing_time_s: Quantiles::of(&mut crossing),
        final_goal_distance_m: Quantiles::of(&mut goal),
        at_bounds_fraction: at_bound as f64 / inputs.max(1) as f64,
        failures,
        recovered_by_cold_restart: recovered,
        solve_ms: Quantiles::of(&mut solve),
        step_ms: Quantiles::of(&mut step),
        policy_ms: Quantiles::of(&mut policy_ms),
        tuned_speed: None,
        tuning: None,
    }
}

/// An evaluation: controllers flown from the same random starts.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// The controllers, in report order.
    pub controllers: Vec<ControllerSpec>,
    /// Episodes per controller (>= 1).
    pub episodes: usize,
    /// Seed of the random starts.
    pub seed: u64,
    /// Worker threads (`None`: all cores); results do not depend on it, timings do.
    pub jobs: Option<usize>,
}

/// The controllers `eval` flies by default: high-mlp (with a policy), standard, countdown:1
/// and heuristic:tuned.
pub fn default_controllers(with_policy: bool) -> Vec<ControllerSpec> {
    let mut c = vec![
        ControllerSpec::Standard,
        ControllerSpec::Countdown(1.0),
        ControllerSpec::HeuristicTuned,
    ];
    if with_policy {
        c.insert(0, ControllerSpec::HighMlp);
    }
    c
}

/// Evaluates `evaluation`'s controllers with the configured MPC, closed loop and start
/// distribution; `policy` is needed by `high-mlp`. One progress phase per controller;
/// `heuristic:tuned` is tuned with [`TuningSettings::default`] (see [`run_evaluation_with`]).
pub fn run_evaluation(
    cfg: &Config,
    evaluation: &Evaluation,
    policy: Option<&MlpPolicy>,
    progress: &dyn Progress,
) -> Result<Vec<ControllerReport>, ExperimentError> {
    run_evaluation_with(
        cfg,
        evaluation,
        &TuningSettings::default(),
        policy,
        progress,
    )
}

/// A finished single-gate evaluation: the reports with their paired comparisons;
/// [`EvaluationResult::json`] is `eval --json`.
pub struct EvaluationResult {
    /// One report per controller, in order.
    pub reports: Vec<ControllerReport>,
    /// Every pair of controllers, start by start.
    pub paired: Vec<super::stats::PairedComparison>,
    /// Episodes per controller.
    pub episodes: usize,
    /// Seed of the starts.
    pub seed: u64,
}

impl EvaluationResult {
    /// Evaluates (see [`run_evaluation`]) and pairs the controllers start by start.
    pub fn run(
        cfg: &Config,
        evaluation: &Evaluation,
        policy: Option<&MlpPolicy>,
        progress: &dyn Progress,
    ) -> Result<Self, ExperimentError> {
        let reports = run_evaluation(cfg, evaluation, policy, progress)?;
        let missed = reports
            .iter()
            .map(|r| (r.name.as_str(), r.failed_episodes.as_slice()));
        let paired = super::stats::paired_comparisons(missed, evaluation.episodes);
        Ok(Self {
            reports,
            paired,
            episodes: evaluation.episodes,
            seed: evaluation.seed,
        })
    }

    /// The JSON of `eval --json`.
    pub fn json(&self, cfg: &Config) -> serde_json::Value {
        serde_json::json!({
            "controllers": self.reports, "paired": self.paired, "seed": self.seed,
            "episodes": self.episodes, "perturbation": cfg.perturbation,
            "estimation": cfg.estimation.with_known_delay(cfg.perturbation.delay),
            "config": cfg.to_toml(),
        })
    }

    /// The text of `eval`: the table and the paired comparisons.
    pub fn text(&self) -> String {
        markdown_table(&self.reports) + &super::stats::paired_markdown(&self.paired)
    }
}

/// [`run_evaluation`] with `heuristic:tuned` tuned by `tuning`: in `cfg`'s world (its
/// `[perturbation]`), on tuning starts of their own stream, once per call; its report is
/// named `heuristic:tuned` and carries `tuned_speed` and `tuning`.
pub fn run_evaluation_with(
    cfg: &Config,
    evaluation: &Evaluation,
    tuning: &TuningSettings,
    policy: Option<&MlpPolicy>,
    progress: &dyn Progress,
) -> Result<Vec<ControllerReport>, ExperimentError> {
    let episodes = evaluation.episodes;
    if evaluation.jobs == Some(0) {
        return Err(ExperimentError::setting("jobs", 0, "an integer >= 1"));
    }
    if episodes == 0 {
        return Err(ExperimentError::setting("episodes", 0, "an integer >= 1"));
    }
    if evaluation.controllers.contains(&ControllerSpec::HighMlp) && policy.is_none() {
        return Err(ExperimentError::PolicyRequired {
            controller: ControllerSpec::HighMlp.name(),
        });
    }
    for spec in &evaluation.controllers {
        spec.validate(cfg.scenario.mpc.max_traversal_time())?;
    }
    if evaluation
        .controllers
        .contains(&ControllerSpec::HeuristicTuned)
    {
        tuning.validate()?;
    }
    let mpc = GateMpc::new(cfg.scenario.mpc.clone())?;
    let starts = evaluation_starts(&cfg.scenario.start, evaluation.seed, episodes);
    let setup = ClosedLoop::from_config(cfg);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(evaluation.jobs.unwrap_or(0))
        .build()?;
    let mut reports = Vec::new();
    // Tuned once per world, however often the controller is listed.
    let mut tuned: Option<TuningResult> = None;
    for spec in &evaluation.controllers {
        let (flown, tuning_result) = match spec {
            ControllerSpec::HeuristicTuned => {
                let result = match &tuned {
                    Some(r) => r.clone(),
                    None => {
                        progress.begin(
                            "heuristic:tuned (tuning)",
                            "episodes",
                            tuning.episodes() as u64,
                        );
                        let r = pool.install(|| {
                            tune_heuristic(&mpc, &setup, &cfg.scenario.start, tuning, &|| {
                                progress.advance(1, "")
                            })
                        })?;
                        progress.finish();
                        tuned = Some(r.clone());
                        r
                    }
                };
                (ControllerSpec::Heuristic(result.speed), Some(result))
            }
            other => (*other, None),
        };
        progress.begin(&spec.name(), "episodes", episodes as u64);
        let (mut report, _) = pool.install(|| {
            evaluate(
                &mpc,
                flown,
                policy,
                &setup,
                &starts,
                evaluation.seed,
                &|| progress.advance(1, ""),
            )
        })?;
        progress.finish();
        if let Some(r) = tuning_result {
            report.name = spec.name();
            report.tuned_speed = Some(r.speed);
            report.tuning = Some(r);
        }
        reports.push(report);
    }
    Ok(reports)
}

/// The evaluation as a Markdown table (one row per controller).
pub fn markdown_table(reports: &[ControllerReport]) -> String {
    let mut s = String::from(
        "| controller | episodes | pass rate [95 % CI] | miss median / p95 [m] | no crossing | crossing time [s] | final goal dist. [m] | inputs at bound | solver failures | solve ms median / p95 | step ms median / p95 |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in reports {
        let name = match r.tuned_speed {
            Some(v) => format!("{} (V = {v})", r.name),
            None => r.name.clone(),
        };
        s += &format!(
            "| {} | {} | {:.1} % [{:.1}, {:.1}] | {:.3} / {:.3} | {} | {:.2} | {:.2} | {:.1} % | {} | {:.3} / {:.3} | {:.3} / {:.3} |\n",
            name,
            r.episodes,
            100.0 * r.pass_rate,
            100.0 * r.pass_rate_ci95[0],
            100.0 * r.pass_rate_ci95[1],
            r.miss_m.median,
            r.miss_m.p95,
            r.no_crossing,
            r.crossing_time_s.median,
            r.final_goal_distance_m.median,
            100.0 * r.at_bounds_fraction,
            r.failures,
            r.solve_ms.median,
            r.solve_ms.p95,
            r.step_ms.median,
            r.step_ms.p95,
        );
    }
    // The tuning of each tuned controller below the table: which V it chose, and from what.
    for t in reports.iter().filter_map(|r| r.tuning.as_ref()) {
        s += "\n";
        s += &t.markdown();
    }
    s
}

/// A recorded flight: the episode and the summary written beside its figures.
#[derive(Clone, Debug)]
pub struct RecordedFlight {
    /// Whether the flight passed the gate.
    pub passed: bool,
    /// The summary as written to `<stem>_summary.json` (controller, start, passed, crossing,
    /// failures, final position, figure names).
    pub summary: serde_json::Value,
    /// The episode, with the plans of every step.
    pub episode: EpisodeResult,
}

/// Where a recorded flight starts: the start and the perturbed world's draws.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlightStart {
    /// The quadrotor's and the gate's start.
    pub start: (State, GateState),
    /// The seed of the perturbation's draws (wind direction, noise); see [`perturbation_seed`].
    pub perturbation_seed: u64,
}

impl FlightStart {
    /// `start`, with the draws of episode 0 of an evaluation of seed 0 (they matter only in a
    /// perturbed world).
    pub fn new(start: (State, GateState)) -> Self {
        Self {
            start,
            perturbation_seed: perturbation_seed(0, 0),
        }
    }

    /// `fly`'s start: `case`'s start if given, else episode `index` of the evaluation of `seed`
    /// if given, else docs/problem.md §7's fixed start.
    pub fn choose(
        dist: &StartDistribution,
        case: Option<&crate::task::Case>,
        seed: Option<u64>,
        index: usize,
    ) -> Self {
        match (case, seed) {
            (Some(c), _) => Self::new((c.quad, c.gate)),
            (None, Some(seed)) => Self::evaluation_episode(dist, seed, index),
            (None, None) => {
                let c = crate::task::Case::fixed_start();
                Self::new((c.quad, c.gate))
            }
        }
    }

    /// Episode `index` of an evaluation of `seed` (as `eval --seed S` flies it): its start and
    /// its draws. Draws the `index + 1` first starts, without keeping them.
    pub fn evaluation_episode(dist: &StartDistribution, seed: u64, index: usize) -> Self {
        let mut rng = evaluation_rng(seed);
        let mut start = dist.sample(&mut rng);
        for _ in 0..index {
            start = dist.sample(&mut rng);
        }
        Self {
            start,
            perturbation_seed: perturbation_seed(seed, index),
        }
    }
}

/// Flies one episode of `spec` from `from` with the configured MPC and closed loop (plans
/// recorded), and writes into `out` (created) its animation `<stem>.gif`, its panels
/// `<stem>_panels.png/.svg` (titled `title`) and `<stem>_summary.json`.
pub fn fly_and_record(
    cfg: &Config,
    spec: ControllerSpec,
    policy: Option<&MlpPolicy>,
    from: FlightStart,
    out: &Path,
    stem: &str,
    title: &str,
) -> Result<RecordedFlight, ExperimentError> {
    spec.validate(cfg.scenario.mpc.max_traversal_time())?;
    let mpc = GateMpc::new(cfg.scenario.mpc.clone())?;
    let mut setup = ClosedLoop::from_config(cfg);
    setup.sim.record_plans = true;
    let start = from.start;
    let ep = fly(&mpc, spec, policy, &setup, start, from.perturbation_seed)?;
    create_dir(out)?;
    let flight = flight_of(&mpc, &ep, title);
    write_flight(out, stem, &flight)?;
    let summary = serde_json::json!({
        "controller": spec.name(),
        "start": {"quad": start.0.as_slice(), "gate": start.1.as_slice()},
        "passed": ep.passed(),
        "crossing": ep.crossing,
        "failures": ep.failures,
        "final_position": [ep.final_quad[0], ep.final_quad[1], ep.final_quad[2]],
        "gif": format!("{stem}.gif"),
        "panels": format!("{stem}_panels.png"),
        "perturbation": setup.perturbation,
        "estimation": setup.estimation,
    });
    let text = serde_json::to_string_pretty(&summary)?;
    let path = out.join(format!("{stem}_summary.json"));
    write_atomic(&path, text.as_bytes()).map_err(write_err(&path))?;
    Ok(RecordedFlight {
        passed: ep.passed(),
        summary,
        episode: ep,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::Silent;

    #[test]
    fn controller_names_parse_back() {
        for spec in [
            ControllerSpec::HighMlp,
            ControllerSpec::HighSearch,
            ControllerSpec::Standard,
            ControllerSpec::Countdown(1.5),
        ] {
            assert_eq!(spec.name().parse::<ControllerSpec>(), Ok(spec));
        }
        let e = "countdown:-1".parse::<ControllerSpec>().unwrap_err();
        assert_eq!(e.input, "countdown:-1");
        assert!("countdown:x".parse::<ControllerSpec>().is_err());
        assert!("fast".parse::<ControllerSpec>().is_err());
        // Beyond the horizon is a parse rule no longer: the configured horizon decides.
        assert_eq!(
            "countdown:5".parse::<ControllerSpec>(),
            Ok(ControllerSpec::Countdown(5.0))
        );
    }

    #[test]
    fn countdown_is_bounded_by_the_horizon() {
        assert!(ControllerSpec::Countdown(4.0).validate(4.0).is_ok());
        assert!(ControllerSpec::Countdown(0.0).validate(4.0).is_ok());
        let e = ControllerSpec::Countdown(4.5).validate(4.0).unwrap_err();
        assert!(matches!(
            e,
            ExperimentError::Setting {
                field: "controller",
                ..
            }
        ));
        assert!(e.is_input());
        assert!(ControllerSpec::Countdown(4.5).validate(5.0).is_ok());
        assert!(ControllerSpec::Standard.validate(0.0).is_ok());
    }

    #[test]
    fn evaluation_settings_are_checked_before_flying() {
        let cfg = Config::default();
        let ev = |controllers: Vec<ControllerSpec>, episodes, jobs| Evaluation {
            controllers,
            episodes,
            seed: 0,
            jobs,
        };
        let field = |r: Result<Vec<ControllerReport>, ExperimentError>| match r {
            Err(ExperimentError::Setting { field, .. }) => field,
            Err(ExperimentError::PolicyRequired { .. }) => "policy",
            other => panic!("unexpected {other:?}"),
        };
        let std = vec![ControllerSpec::Standard];
        assert_eq!(
            field(run_evaluation(
                &cfg,
                &ev(std.clone(), 1, Some(0)),
                None,
                &Silent
            )),
            "jobs"
        );
        assert_eq!(
            field(run_evaluation(&cfg, &ev(std, 0, None), None, &Silent)),
            "episodes"
        );
        let mlp = vec![ControllerSpec::HighMlp];
        assert_eq!(
            field(run_evaluation(&cfg, &ev(mlp, 1, None), None, &Silent)),
            "policy"
        );
        let far = vec![ControllerSpec::Countdown(9.0)];
        assert_eq!(
            field(run_evaluation(&cfg, &ev(far, 1, None), None, &Silent)),
            "controller"
        );
    }

    #[test]
    fn one_standard_episode_is_reported() {
        let cfg = Config::default();
        let ev = Evaluation {
            controllers: vec![ControllerSpec::Standard],
            episodes: 1,
            seed: 3,
            jobs: Some(1),
        };
        let r = run_evaluation(&cfg, &ev, None, &Silent).unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!((r[0].name.as_str(), r[0].episodes), ("standard", 1));
        assert!(markdown_table(&r)
            .lines()
            .nth(2)
            .unwrap()
            .starts_with("| standard | 1 |"));
    }
}
