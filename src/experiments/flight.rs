//! One flight of one controller: the controllers' names ([`ControllerSpec`]), the closed
//! loop's settings of a track ([`track_sim`]), the estimators, the random streams of the
//! evaluation's starts and draws, and [`fly_policy`]. The evaluation, the recorded flights, the
//! tuning of the rule and the tracks' experiments all fly through here, on the single gate
//! (the one-gate track under the paper's rules) or on a track.

use super::error::ExperimentError;
use crate::config::Config;
use crate::learn::mlp::MlpPolicy;
use crate::task::estimation::EstimationSettings;
use crate::task::track::{
    run_track_episode, HeuristicPolicy, Track, TrackDecision, TrackEpisode, TrackMpc, TrackPolicy,
};
use crate::task::{FlightController, GateState, SimConfig, StartDistribution, State};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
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

/// The random starts of a track evaluation (the evaluation stream: disjoint from a
/// collection's).
pub fn track_starts(
    cfg: &Config,
    track: &Track,
    seed: u64,
    episodes: usize,
) -> Vec<(State, Vec<GateState>)> {
    draw_task_starts(cfg, Some(track), &mut evaluation_rng(seed), episodes)
}

/// Start `index` of [`track_starts`] (`track_starts(cfg, track, seed, index + 1)[index]`),
/// without keeping the ones before it.
pub fn track_start(
    cfg: &Config,
    track: &Track,
    seed: u64,
    index: usize,
) -> (State, Vec<GateState>) {
    let mut rng = evaluation_rng(seed);
    let mut start = track.sample_start(&cfg.scenario.start, &mut rng);
    for _ in 0..index {
        start = track.sample_start(&cfg.scenario.start, &mut rng);
    }
    start
}

/// The `n` random starts of an evaluation of `seed` on the single gate (`track` `None`: one
/// gate state each, [`evaluation_starts`]) or on `track` ([`track_starts`]).
pub fn task_starts(
    cfg: &Config,
    track: Option<&Track>,
    seed: u64,
    n: usize,
) -> Vec<(State, Vec<GateState>)> {
    draw_task_starts(cfg, track, &mut evaluation_rng(seed), n)
}

/// `n` starts of the single gate (`track` `None`: `cfg`'s start distribution, one gate state
/// each) or of `track` (its own sampling of that distribution), drawn in turn from `rng`.
pub(crate) fn draw_task_starts(
    cfg: &Config,
    track: Option<&Track>,
    rng: &mut ChaCha8Rng,
    n: usize,
) -> Vec<(State, Vec<GateState>)> {
    let dist = &cfg.scenario.start;
    (0..n)
        .map(|_| match track {
            None => {
                let (quad, gate) = dist.sample(rng);
                (quad, vec![gate])
            }
            Some(track) => track.sample_start(dist, rng),
        })
        .collect()
}

/// Flies `policy` once from `start` in `cfg`'s world (its `[perturbation]`, the draws of
/// `perturbation_seed`) with `cfg`'s estimators: on the single gate (`track` `None`: the
/// paper's rules, the gate staying in the MPC after its crossing, `[simulation]`'s length) or
/// on `track` (the track's rules and duration).
pub fn fly_policy(
    cfg: &Config,
    track: Option<&Track>,
    policy: &mut dyn TrackPolicy,
    start: (State, Vec<GateState>),
    perturbation_seed: u64,
) -> Result<TrackEpisode, ExperimentError> {
    let (mpc, solver) = (&cfg.scenario.mpc, cfg.solver.clone());
    let (controller, sim) = match track {
        None => (
            FlightController::single_gate(mpc, solver)?,
            cfg.simulation.clone(),
        ),
        Some(track) => (
            FlightController::for_track(mpc, track, solver)?,
            track_sim(cfg, track),
        ),
    };
    let estimation = cfg.estimation.with_known_delay(cfg.perturbation.delay);
    let controller = with_estimators(controller, sim.step, &estimation)?;
    Ok(run_track_episode(
        controller,
        policy,
        start,
        &sim,
        &cfg.perturbation,
        perturbation_seed,
    ))
}

/// The distance/speed rule `heuristic:V` on the task: on the single gate
/// [`DistanceHeuristic`] (clipped to the MPC's longest traversal time), on a track
/// [`HeuristicPolicy`].
pub fn distance_rule(cfg: &Config, track: Option<&Track>, speed: f64) -> Box<dyn TrackPolicy> {
    match track {
        None => Box::new(DistanceHeuristic {
            speed,
            t_max: cfg.scenario.mpc.max_traversal_time(),
        }),
        Some(_) => Box::new(HeuristicPolicy { speed }),
    }
}

/// Checks that a policy was trained for `track`'s number of gates ahead.
pub fn check_policy(policy: &MlpPolicy, track: &Track) -> Result<(), ExperimentError> {
    if policy.outputs() != track.gates_ahead {
        return Err(ExperimentError::setting(
            "policy",
            format!(
                "a policy for {} gate(s) ahead (track `{}`)",
                policy.outputs(),
                policy.track()
            ),
            format!(
                "a policy trained on this track `{}` ({} gate(s) ahead)",
                track.name, track.gates_ahead
            ),
        ));
    }
    Ok(())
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
    episode_seed(seed ^ 0x0005_EED0_FA1F, i)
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

/// A track start as JSON: `{"quad": [10], "gates": [[s, ṡ], ...]}` (what
/// [`parse_track_start`](super::track::parse_track_start) reads).
pub fn start_json(start: &(State, Vec<GateState>)) -> serde_json::Value {
    let gates: Vec<[f64; 2]> = start.1.iter().map(|g| [g[0], g[1]]).collect();
    serde_json::json!({"quad": start.0.as_slice(), "gates": gates})
}

/// The closed-loop settings of a track: the configured ones, the episode the track's length.
pub fn track_sim(cfg: &Config, track: &Track) -> SimConfig {
    let mut sim = cfg.simulation.clone();
    sim.steps = ((track.duration / sim.step).round() as usize).max(1);
    sim
}

/// Seed of episode `e`'s random start and searches.
pub fn episode_seed(seed: u64, e: usize) -> u64 {
    // SplitMix64 of (seed, e): distinct, well-mixed streams per episode.
    let mut z = seed ^ (e as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
