//! Closed-loop evaluation of high-level controllers from the same random starts
//! (docs/problem.md §4), and single recorded flights with their figures.

use super::error::{create_dir, write_err, ExperimentError};
use super::figures::{flight_of, track_flight, track_gates, write_flight};
pub(crate) use super::flight::evaluation_rng;
pub use super::flight::{
    check_policy, evaluation_starts, perturbation_seed, track_sim, track_start, track_starts,
    with_estimators, ControllerSpec, DistanceHeuristic, ParseControllerError, EVALUATION_STREAM,
    HEURISTIC_SPEED,
};
use super::flight::{distance_rule, fly_policy, task_starts};
use super::progress::Progress;
pub use super::report::{markdown_table, summarize, ControllerReport, GateReport};
pub use super::stats::Quantiles;
use super::tuning::{tune_heuristic, TuningResult, TuningSettings};
use crate::config::Config;
use crate::io::write_atomic;
use crate::learn::mlp::MlpPolicy;
use crate::policy::SearchMethod;
use crate::task::track::{
    CountdownPolicy, StandardPolicy, Track, TrackEpisode, TrackMpc, TrackPolicy,
    TrackSearchSettings,
};
use crate::task::{GateState, StartDistribution, State, TeacherPolicy, TeacherSettings};
use rayon::prelude::*;
use std::path::Path;

/// An evaluation: controllers flown from the same random starts, on the single gate or on a
/// track ([`run_evaluation`]).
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
    /// How `heuristic:tuned` picks its `V`: on starts of its own, in the evaluation's world.
    pub tuning: TuningSettings,
    /// On a track, `high-search` searches every this many steps (>= 1) and counts its last
    /// decision down in between (the single gate's searches at every step).
    pub search_every: usize,
    /// On a track, the search of `high-search` (the single gate's is `[collect.teacher]`).
    pub search: TrackSearchSettings,
    /// On a track, how `high-search` searches.
    pub method: SearchMethod,
}

/// `high-search` on a track searches every this many steps and counts its last decision down
/// in between, as `eval --track` does by default: a search at every step costs five times as
/// much (about 330 s for 20 episodes at full scale) for a controller that is only a reference
/// for the learned one.
pub const ONLINE_SEARCH_EVERY: usize = 5;

impl Evaluation {
    /// `controllers` on `episodes` starts of `seed`, as `eval` flies them: all cores,
    /// `heuristic:tuned` tuned by [`TuningSettings::default`], and on a track `high-search` the
    /// default track search by `collect.teacher.method` every [`ONLINE_SEARCH_EVERY`] steps.
    pub fn new(cfg: &Config, controllers: Vec<ControllerSpec>, episodes: usize, seed: u64) -> Self {
        Self {
            controllers,
            episodes,
            seed,
            jobs: None,
            tuning: TuningSettings::default(),
            search_every: ONLINE_SEARCH_EVERY,
            search: TrackSearchSettings::default(),
            method: cfg.collect.teacher.method,
        }
    }

    /// Checks every setting against the task (the single gate, or `track`) and `policy` before
    /// anything flies: the error names the field.
    pub fn validate(
        &self,
        cfg: &Config,
        track: Option<&Track>,
        policy: Option<&MlpPolicy>,
    ) -> Result<(), ExperimentError> {
        if self.jobs == Some(0) {
            return Err(ExperimentError::setting("jobs", 0, "an integer >= 1"));
        }
        if self.episodes == 0 {
            return Err(ExperimentError::setting("episodes", 0, "an integer >= 1"));
        }
        if self.controllers.contains(&ControllerSpec::HighMlp) && policy.is_none() {
            return Err(ExperimentError::PolicyRequired {
                controller: ControllerSpec::HighMlp.name(),
            });
        }
        if self.controllers.contains(&ControllerSpec::HeuristicTuned) {
            self.tuning.validate()?;
        }
        let Some(track) = track else {
            for spec in &self.controllers {
                spec.validate(cfg.scenario.mpc.max_traversal_time())?;
            }
            return Ok(());
        };
        if self.search_every == 0 {
            return Err(ExperimentError::setting(
                "search_every",
                0,
                "an integer >= 1",
            ));
        }
        self.search.validate().map_err(|e| {
            ExperimentError::setting("search", e.to_string(), "valid track search settings")
        })?;
        if let Some(p) = policy {
            check_policy(p, track)?;
        }
        for spec in &self.controllers {
            if *spec != ControllerSpec::HeuristicTuned {
                task_policy(cfg, Some(track), *spec, self, policy)?;
            }
        }
        Ok(())
    }
}

/// The controllers `eval` flies when none is named: `high-mlp` (with a policy), `standard`,
/// then on the single gate `countdown:1` and on a track the distance/speed rule at its default
/// speed, and the rule tuned on its own starts (`heuristic:tuned`).
pub fn default_controllers(with_policy: bool, on_track: bool) -> Vec<ControllerSpec> {
    let rule = match on_track {
        false => ControllerSpec::Countdown(1.0),
        true => ControllerSpec::Heuristic(HEURISTIC_SPEED),
    };
    let mut c = vec![
        ControllerSpec::Standard,
        rule,
        ControllerSpec::HeuristicTuned,
    ];
    if with_policy {
        c.insert(0, ControllerSpec::HighMlp);
    }
    c
}

/// Evaluates `evaluation`'s controllers on the single gate (`track` `None`: the configured
/// MPC, closed loop and start distribution) or on `track`, from the same random starts, in
/// `cfg`'s world (its `[perturbation]` and `[estimation]`); `policy` is needed by `high-mlp`.
/// One progress phase per controller; `heuristic:tuned` is tuned first, by
/// `evaluation.tuning`, in the same world, on tuning starts of their own stream; its report is
/// named `heuristic:tuned` and carries `tuned_speed` and `tuning`.
pub fn run_evaluation(
    cfg: &Config,
    track: Option<&Track>,
    evaluation: &Evaluation,
    policy: Option<&MlpPolicy>,
    progress: &dyn Progress,
) -> Result<Vec<ControllerReport>, ExperimentError> {
    evaluation.validate(cfg, track, policy)?;
    let (n, tuning) = (evaluation.episodes, &evaluation.tuning);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(evaluation.jobs.unwrap_or(0))
        .build()?;
    let starts = task_starts(cfg, track, evaluation.seed, n);
    let tune = |on_episode: &(dyn Fn() + Sync)| tune_heuristic(cfg, track, tuning, on_episode);
    let fly_start = |spec, i: usize| {
        let seed = perturbation_seed(evaluation.seed, i);
        fly_episode(
            cfg,
            track,
            spec,
            evaluation,
            policy,
            starts[i].clone(),
            seed,
        )
    };
    let goal = track.map_or_else(|| cfg.scenario.mpc.goal_position(), |t| t.goal);
    fly_controllers(
        &evaluation.controllers,
        n,
        &pool,
        progress,
        (tuning, &tune),
        &fly_start,
        &|name, episodes| summarize(name, &cfg.scenario.mpc, &goal, episodes),
    )
}

/// Flies one controller once from `start` on the single gate (`track` `None`) or on `track`,
/// in `cfg`'s world with the draws of `perturbation_seed` (see [`perturbation_seed`]);
/// `high-search` searches as `evaluation` says on a track, as `[collect.teacher]` says on the
/// single gate.
pub fn fly_episode(
    cfg: &Config,
    track: Option<&Track>,
    spec: ControllerSpec,
    evaluation: &Evaluation,
    policy: Option<&MlpPolicy>,
    start: (State, Vec<GateState>),
    perturbation_seed: u64,
) -> Result<TrackEpisode, ExperimentError> {
    let mut policy = task_policy(cfg, track, spec, evaluation, policy)?;
    fly_policy(cfg, track, policy.as_mut(), start, perturbation_seed)
}

/// The high-level policy of `spec` on the single gate (`track` `None`) or on `track`.
fn task_policy<'a>(
    cfg: &Config,
    track: Option<&Track>,
    spec: ControllerSpec,
    evaluation: &Evaluation,
    policy: Option<&'a MlpPolicy>,
) -> Result<Box<dyn TrackPolicy + 'a>, ExperimentError> {
    Ok(match (spec, track) {
        (ControllerSpec::HighMlp, _) => Box::new(
            policy
                .ok_or_else(|| ExperimentError::PolicyRequired {
                    controller: spec.name(),
                })?
                .clone(),
        ),
        (ControllerSpec::Standard, _) => Box::new(StandardPolicy),
        (ControllerSpec::Heuristic(speed), _) => distance_rule(cfg, track, speed),
        (ControllerSpec::HighSearch, None) => Box::new(TeacherPolicy::new(cfg.teacher_settings())),
        (ControllerSpec::HighSearch, Some(_)) => {
            let settings = TeacherSettings {
                method: evaluation.method,
                ..cfg.teacher_settings()
            }
            .for_track(&cfg.solver);
            let (search, every) = (evaluation.search.clone(), evaluation.search_every);
            Box::new(TeacherPolicy::new(settings).with_multi_start(search, every))
        }
        (ControllerSpec::Countdown(t), None) => Box::new(CountdownPolicy { times: vec![t] }),
        (ControllerSpec::HeuristicTuned, _) => {
            return Err(ExperimentError::setting(
                "controller",
                spec.name(),
                "a controller to fly: heuristic:tuned is tuned first (run_evaluation resolves it \
                 to heuristic:V)",
            ))
        }
        (other, Some(_)) => {
            return Err(ExperimentError::setting(
                "controller",
                other.name(),
                "high-mlp, standard, heuristic[:V] or high-search on a track (countdown:T flies \
                 the single gate)",
            ))
        }
    })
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
    /// Evaluates (see [`run_evaluation`]) and pairs the controllers start by start.
    pub fn run(
        cfg: &Config,
        track: Option<&Track>,
        evaluation: &Evaluation,
        policy: Option<&MlpPolicy>,
        progress: &dyn Progress,
    ) -> Result<Self, ExperimentError> {
        let reports = run_evaluation(cfg, track, evaluation, policy, progress)?;
        let missed = reports
            .iter()
            .map(|r| (r.name.as_str(), r.failed_episodes.as_slice()));
        let paired = super::stats::paired_comparisons(missed, evaluation.episodes);
        Ok(Self {
            track: track.map(|t| t.name.clone()),
            reports,
            paired,
            episodes: evaluation.episodes,
            seed: evaluation.seed,
            search_every: track.map(|_| evaluation.search_every),
            perturbation: cfg.perturbation,
            estimation: cfg.estimation.with_known_delay(cfg.perturbation.delay),
        })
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
    /// Whether the flight passed every gate.
    pub passed: bool,
    /// `controller (passed/gates gates)`.
    pub label: String,
    /// The summary as written to `<stem>_summary.json`: the controller, the start, the
    /// crossings, the failures, the world; on the single gate also the final position and the
    /// figures' names, on a track the trajectory, the inputs and the decisions.
    pub summary: serde_json::Value,
    /// The episode, on the single gate with the plans of every step.
    pub episode: TrackEpisode,
}

/// Where a recorded flight starts: the start and the perturbed world's draws.
#[derive(Clone, Debug, PartialEq)]
pub struct FlightStart {
    /// The quadrotor's start and one state per gate.
    pub start: (State, Vec<GateState>),
    /// The seed of the perturbation's draws (wind direction, noise); see [`perturbation_seed`].
    pub perturbation_seed: u64,
}

impl FlightStart {
    /// The single gate's `start`, with the draws of episode 0 of an evaluation of seed 0 (they
    /// matter only in a perturbed world).
    pub fn new(start: (State, GateState)) -> Self {
        Self::on_track((start.0, vec![start.1]), 0, 0)
    }

    /// `start` (a track's, or the single gate's with one gate state), with the draws of episode
    /// `episode` of an evaluation of `seed`.
    pub fn on_track(start: (State, Vec<GateState>), seed: u64, episode: usize) -> Self {
        Self {
            start,
            perturbation_seed: perturbation_seed(seed, episode),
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
        Self::on_track((start.0, vec![start.1]), seed, index)
    }
}

/// `controller (passed/gates gates)` of a flown episode.
pub(crate) fn flight_label(spec: ControllerSpec, episode: &TrackEpisode) -> String {
    let passed = (episode.crossings.iter())
        .filter(|c| c.is_some_and(|c| c.passed))
        .count();
    format!(
        "{} ({passed}/{} gates)",
        spec.name(),
        episode.crossings.len()
    )
}

/// Flies one episode of `spec` from `from` on the single gate (`track` `None`) or on `track`,
/// as the evaluation does ([`fly_episode`]; `high-search` searching at every step), and writes
/// into `out` (created) its figures and `<stem>_summary.json`: on the single gate the
/// animation `<stem>.gif` and the panels `<stem>_panels.png/.svg` (titled `title`, with the
/// plans of every step), on a track the side and top views `<stem>.png/.svg` (titled with the
/// track and the flight's label).
#[allow(clippy::too_many_arguments)]
pub fn fly_and_record(
    cfg: &Config,
    track: Option<&Track>,
    spec: ControllerSpec,
    policy: Option<&MlpPolicy>,
    from: FlightStart,
    out: &Path,
    stem: &str,
    title: &str,
) -> Result<RecordedFlight, ExperimentError> {
    // One flight, `high-search` searching at every step on a track as on the single gate.
    let evaluation = Evaluation {
        search_every: 1,
        ..Evaluation::new(cfg, vec![spec], 1, 0)
    };
    evaluation.validate(cfg, track, policy)?;
    let mut recording = cfg.clone();
    recording.simulation.record_plans = track.is_none();
    let start = from.start;
    let ep = fly_episode(
        &recording,
        track,
        spec,
        &evaluation,
        policy,
        start.clone(),
        from.perturbation_seed,
    )?;
    create_dir(out)?;
    let label = flight_label(spec, &ep);
    let mut summary = match track {
        None => {
            let mpc = TrackMpc::single_gate(&cfg.scenario.mpc)?;
            write_flight(out, stem, &flight_of(&mpc, &ep, title))?;
            let final_quad = ep.final_quad();
            serde_json::json!({
                "controller": spec.name(),
                "start": {"quad": start.0.as_slice(), "gate": start.1[0].as_slice()},
                "passed": ep.all_passed(),
                "crossing": ep.crossing(),
                "failures": ep.failures,
                "final_position": [final_quad[0], final_quad[1], final_quad[2]],
                "gif": format!("{stem}.gif"),
                "panels": format!("{stem}_panels.png"),
            })
        }
        Some(track) => {
            let flight = track_flight(track, &ep, label.clone(), track_sim(cfg, track).step);
            crate::plot::track_flights(
                &out.join(stem),
                &format!("track {}: {label}", track.name),
                std::slice::from_ref(&flight),
                &track_gates(track, &ep),
            )?;
            serde_json::json!({
                "track": track.name,
                "controller": spec.name(),
                "all_gates_passed": ep.all_passed(),
                "crossings": ep.crossings,
                "final_goal_distance_m": ep.goal_distance(&track.goal),
                "failures": ep.failures,
                "median_solve_ms": ep.median_solve_time().as_secs_f64() * 1e3,
                "decisions": ep.decisions,
                "trajectory": ep.trajectory.iter().map(|q| q.as_slice().to_vec()).collect::<Vec<_>>(),
                "inputs": ep.inputs.iter().map(|u| u.as_slice().to_vec()).collect::<Vec<_>>(),
                "start": super::flight::start_json(&start),
            })
        }
    };
    summary["perturbation"] = serde_json::json!(cfg.perturbation);
    summary["estimation"] =
        serde_json::json!(cfg.estimation.with_known_delay(cfg.perturbation.delay));
    // A policy that decides the weight's spread too: the α of every step (null: the MPC's).
    if ep.alphas.iter().any(Option::is_some) {
        summary["alphas"] = serde_json::json!(ep.alphas);
    }
    let text = serde_json::to_string_pretty(&summary)?;
    let path = out.join(format!("{stem}_summary.json"));
    write_atomic(&path, text.as_bytes()).map_err(write_err(&path))?;
    Ok(RecordedFlight {
        passed: ep.all_passed(),
        label,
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
            jobs,
            ..Evaluation::new(&cfg, controllers, episodes, 0)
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
                None,
                &ev(std.clone(), 1, Some(0)),
                None,
                &Silent
            )),
            "jobs"
        );
        assert_eq!(
            field(run_evaluation(&cfg, None, &ev(std, 0, None), None, &Silent)),
            "episodes"
        );
        let mlp = vec![ControllerSpec::HighMlp];
        assert_eq!(
            field(run_evaluation(&cfg, None, &ev(mlp, 1, None), None, &Silent)),
            "policy"
        );
        let far = vec![ControllerSpec::Countdown(9.0)];
        assert_eq!(
            field(run_evaluation(&cfg, None, &ev(far, 1, None), None, &Silent)),
            "controller"
        );
    }

    #[test]
    fn one_standard_episode_is_reported() {
        let cfg = Config::default();
        let ev = Evaluation {
            jobs: Some(1),
            ..Evaluation::new(&cfg, vec![ControllerSpec::Standard], 1, 3)
        };
        let r = run_evaluation(&cfg, None, &ev, None, &Silent).unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!((r[0].name.as_str(), r[0].episodes), ("standard", 1));
        assert!(markdown_table(&r)
            .lines()
            .nth(2)
            .unwrap()
            .starts_with("| standard | 1 |"));
    }
}
