//! Closed-loop evaluation of high-level controllers from the same random starts
//! (docs/problem.md §4), and single recorded flights with their figures.

use super::error::{create_dir, write_err, ExperimentError};
use super::figures::{flight_of, write_flight};
pub(crate) use super::flight::evaluation_rng;
pub use super::flight::{
    evaluation_starts, fly, perturbation_seed, with_estimators, ClosedLoop, ControllerSpec,
    DistanceHeuristic, ParseControllerError, EVALUATION_STREAM, HEURISTIC_SPEED,
};
use super::progress::Progress;
pub use super::stats::Quantiles;
use super::stats::{wilson_interval, Z95};
use super::tuning::{tune_heuristic, TuningResult, TuningSettings};
use crate::config::Config;
use crate::io::write_atomic;
use crate::learn::mlp::MlpPolicy;
use crate::task::track::TrackMpc;
use crate::task::{EpisodeResult, GateState, StartDistribution, State};
use rayon::prelude::*;
use std::path::Path;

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

/// Evaluates one controller over `starts`, episodes in parallel on the current rayon pool.
pub fn evaluate(
    mpc: &TrackMpc,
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
    mpc: &TrackMpc,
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
            inputs += 4;
            at_bound += crate::task::mpc::components_at_bounds(&s.input, cfg);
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
    let mpc = TrackMpc::single_gate(&cfg.scenario.mpc)?;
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
    let mpc = TrackMpc::single_gate(&cfg.scenario.mpc)?;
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
