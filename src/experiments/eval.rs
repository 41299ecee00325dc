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
pub use super::report::{markdown_table, summarize, ControllerReport, FlownEpisode, GateReport};
pub use super::stats::Quantiles;
use super::tuning::{tune_heuristic, TuningResult, TuningSettings};
use crate::config::Config;
use crate::io::write_atomic;
use crate::learn::mlp::MlpPolicy;
use crate::task::track::TrackMpc;
use crate::task::{EpisodeResult, GateState, StartDistribution, State};
use rayon::prelude::*;
use std::path::Path;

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
    let cfg = mpc.config();
    Ok((
        summarize(spec.name(), cfg, &cfg.goal_position(), &episodes),
        episodes,
    ))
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

/// A finished evaluation, on the single gate or a track: the reports with their paired
/// comparisons; [`EvaluationResult::json`] is `eval --json` (with `--track`, `eval --track
/// --json`).
pub struct EvaluationResult {
    /// The track flown (`None`: the single gate).
    pub track: Option<String>,
    /// One report per controller, in order.
    pub reports: Vec<ControllerReport>,
    /// Every pair of controllers, start by start.
    pub paired: Vec<super::stats::PairedComparison>,
    /// Episodes per controller.
    pub episodes: usize,
    /// Seed of the starts.
    pub seed: u64,
    /// On a track: `high-search` searched every this many steps.
    pub search_every: Option<usize>,
    /// The simulated world.
    pub perturbation: crate::task::perturbation::Perturbation,
    /// The controllers' estimators.
    pub estimation: crate::task::estimation::EstimationSettings,
}

impl EvaluationResult {
    /// Evaluates on the single gate (see [`run_evaluation`]) and pairs the controllers start by
    /// start.
    pub fn run(
        cfg: &Config,
        evaluation: &Evaluation,
        policy: Option<&MlpPolicy>,
        progress: &dyn Progress,
    ) -> Result<Self, ExperimentError> {
        let reports = run_evaluation(cfg, evaluation, policy, progress)?;
        Ok(Self::paired(
            reports,
            evaluation.episodes,
            evaluation.seed,
            cfg,
        ))
    }

    /// The reports with their paired comparisons, in `cfg`'s world and estimation.
    pub(crate) fn paired(
        reports: Vec<ControllerReport>,
        episodes: usize,
        seed: u64,
        cfg: &Config,
    ) -> Self {
        let missed = reports
            .iter()
            .map(|r| (r.name.as_str(), r.failed_episodes.as_slice()));
        let paired = super::stats::paired_comparisons(missed, episodes);
        Self {
            track: None,
            reports,
            paired,
            episodes,
            seed,
            search_every: None,
            perturbation: cfg.perturbation,
            estimation: cfg.estimation.with_known_delay(cfg.perturbation.delay),
        }
    }

    /// The JSON of `eval --json` (on a track with `track` and `search_every`).
    pub fn json(&self, cfg: &Config) -> serde_json::Value {
        let mut v = serde_json::json!({
            "controllers": self.reports, "paired": self.paired, "seed": self.seed,
            "episodes": self.episodes, "perturbation": self.perturbation,
            "estimation": self.estimation, "config": cfg.to_toml(),
        });
        if let (Some(track), Some(every)) = (&self.track, self.search_every) {
            v["track"] = track.as_str().into();
            v["search_every"] = every.into();
        }
        v
    }

    /// The text of `eval`: on a track the world first; the table and the paired comparisons.
    pub fn text(&self) -> String {
        let head = match &self.track {
            Some(track) => format!(
                "track {track}: {} episodes, seed {}, world: {}, estimation: {}\n",
                self.episodes,
                self.seed,
                self.perturbation.describe(),
                self.estimation.describe(),
            ),
            None => String::new(),
        };
        head + &markdown_table(&self.reports) + &super::stats::paired_markdown(&self.paired)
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
    let tune = |on_episode: &(dyn Fn() + Sync)| {
        tune_heuristic(&mpc, &setup, &cfg.scenario.start, tuning, on_episode)
    };
    let fly_start = |spec, i: usize| {
        let seed = perturbation_seed(evaluation.seed, i);
        fly(&mpc, spec, policy, &setup, starts[i], seed)
    };
    let goal = cfg.scenario.mpc.goal_position();
    fly_controllers(
        &evaluation.controllers,
        starts.len(),
        &pool,
        progress,
        (tuning, &tune),
        &fly_start,
        &|name, episodes| summarize(name, &cfg.scenario.mpc, &goal, episodes),
    )
}

/// How `heuristic:tuned` is tuned: its settings, and the tuning itself (given a callback for
/// every tuning episode flown).
pub(crate) type Tune<'a> = (
    &'a TuningSettings,
    &'a (dyn Fn(&(dyn Fn() + Sync)) -> Result<TuningResult, ExperimentError> + Sync),
);

/// Flies each of `controllers` from `starts` starts (`fly(spec, i)` from start `i`), the
/// episodes in parallel on `pool`, one progress phase per controller, and summarizes each.
/// `heuristic:tuned` is tuned first (its own progress phase), once per call however often it is
/// listed, and flies as `heuristic:V`; its report keeps the name `heuristic:tuned` and carries
/// `tuned_speed` and `tuning`.
pub(crate) fn fly_controllers<E: Send>(
    controllers: &[ControllerSpec],
    starts: usize,
    pool: &rayon::ThreadPool,
    progress: &dyn Progress,
    (tuning, tune): Tune<'_>,
    fly: &(dyn Fn(ControllerSpec, usize) -> Result<E, ExperimentError> + Sync),
    summarize: &dyn Fn(String, &[E]) -> ControllerReport,
) -> Result<Vec<ControllerReport>, ExperimentError> {
    let mut reports = Vec::new();
    let mut tuned: Option<TuningResult> = None;
    for spec in controllers {
        let tuning_result = match (spec, &tuned) {
            (ControllerSpec::HeuristicTuned, None) => {
                progress.begin(
                    "heuristic:tuned (tuning)",
                    "episodes",
                    tuning.episodes() as u64,
                );
                let r = pool.install(|| tune(&|| progress.advance(1, "")))?;
                progress.finish();
                tuned = Some(r.clone());
                Some(r)
            }
            (ControllerSpec::HeuristicTuned, Some(r)) => Some(r.clone()),
            _ => None,
        };
        let flown = tuning_result
            .as_ref()
            .map_or(*spec, |r| ControllerSpec::Heuristic(r.speed));
        progress.begin(&spec.name(), "episodes", starts as u64);
        let episodes: Vec<E> = pool.install(|| {
            (0..starts)
                .into_par_iter()
                .map(|i| {
                    let r = fly(flown, i);
                    progress.advance(1, "");
                    r
                })
                .collect::<Result<_, _>>()
        })?;
        progress.finish();
        let mut report = summarize(spec.name(), &episodes);
        if let Some(r) = tuning_result {
            report.tuned_speed = Some(r.speed);
            report.tuning = Some(r);
        }
        reports.push(report);
    }
    Ok(reports)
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
