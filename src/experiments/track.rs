//! Tracks of gates: the search at one start (the traversal times of the gates ahead with each
//! gate's traversal metrics), a recorded flight, and a track's starts (the mirrored one, one
//! from the command line). The evaluation and the collection are the single gate's
//! ([`super::eval::run_evaluation`], [`super::collection::run_collection`] with a track).

pub use super::collect::collection_starts;
use super::error::ExperimentError;
pub use super::eval::fly_episode;
use super::eval::Evaluation;
pub use super::eval::ONLINE_SEARCH_EVERY;
use super::flight::ControllerSpec;
pub use super::flight::{check_policy, start_json, track_sim, track_start, track_starts};
pub use super::report::GateReport;
use crate::config::Config;
use crate::learn::MlpPolicy;
use crate::plot::TrackFlight;
use crate::policy::GradientResult;
use crate::solver::{Solver, Start};
use crate::task::mpc::{GateState, State};
use crate::task::reward::RewardKind;
use crate::task::track::sim::gate_crossing;
use crate::task::track::smooth_reward::{
    track_gradient_search, MpcGradientOracle, COLD_GRADIENT_EVALUATIONS,
};
use crate::task::track::{
    track_search, HeuristicPolicy, MultiStartResult, Track, TrackEpisode, TrackMpc,
    TrackRewardOracle, TrackSearchSettings, TrackWeighting,
};
use std::time::Instant;

/// The mirrored start of a track: hovering at (−1, 0, 2), the first gate released from
/// `θ = π/2`, the second from `−π/2` (then alternating), at rest; a sliding gate at its centre.
pub fn mirrored_start(track: &Track) -> (State, Vec<GateState>) {
    use std::f64::consts::FRAC_PI_2;
    let quad = State::from([-1.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let gates = track
        .gates
        .iter()
        .enumerate()
        .map(|(i, g)| match g {
            crate::task::track::TrackGate::Pendulum { .. } => {
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                GateState::new(sign * FRAC_PI_2, 0.0)
            }
            crate::task::track::TrackGate::Linear { speed, .. } => GateState::new(0.0, *speed),
        })
        .collect();
    (quad, gates)
}

/// How the plan at the chosen times meets one gate.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct GateTraversal {
    /// The gate's index on the track.
    pub gate: usize,
    /// Its traversal time \[s\].
    pub t_tra: f64,
    /// y–z distance between the plan and the gate centre at node `round(t_tra/dt)` \[m\].
    pub yz_error_m: f64,
    /// Distance from the gate centre where the plan crosses the gate plane (interpolated
    /// between nodes) \[m\]; `None` if it does not cross.
    pub miss_at_crossing_m: Option<f64>,
    /// Whether the plan crosses inside the opening.
    pub plan_passes: bool,
}

/// The result of a track search at one start: [`track_search_at`] (Algorithm 1, `S` its
/// [`MultiStartResult`]) or [`track_gradient_search_at`] (`S` its [`GradientResult`]).
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackSearchOutcome<S = MultiStartResult> {
    /// The chosen traversal times, one per gate ahead \[s\].
    pub traversal_times: Vec<f64>,
    /// Their reward (Algorithm 1: the paper's; the gradient method: the smooth one; summed
    /// over the gates).
    pub reward: f64,
    /// The search itself (Algorithm 1's starts, or every evaluation of the gradient ascent).
    pub search: S,
    /// Per gate ahead: how the plan at the chosen times meets it.
    pub gates: Vec<GateTraversal>,
    /// The heuristic's times (the starts are placed around them).
    pub heuristic_times: Vec<f64>,
    /// MPC solves run.
    pub solves: usize,
    /// Wall time \[ms\].
    pub wall_ms: f64,
}

/// The result of [`track_gradient_search_at`].
pub type TrackGradientOutcome = TrackSearchOutcome<GradientResult>;

/// The chosen traversal times of a track search, their reward, the search's own record and the
/// MPC solves it ran.
type Searched<S> = (Vec<f64>, f64, S, usize);

/// A track search at `start`: `search` on the track's MPC around the heuristic's times, then
/// the cold plan at the chosen times and each gate's traversal metrics.
fn search_at<S>(
    cfg: &Config,
    track: &Track,
    start: &(State, Vec<GateState>),
    search: impl FnOnce(&TrackMpc, &[f64]) -> Result<Searched<S>, ExperimentError>,
) -> Result<TrackSearchOutcome<S>, ExperimentError> {
    check_start(track, start)?;
    let mut mpc = TrackMpc::new(&cfg.scenario.mpc, track)?;
    let heuristic_times = HeuristicPolicy::default().times(&mpc, &start.0, &start.1, 0);
    let t0 = Instant::now();
    let (times, reward, search, solves) = search(&mpc, &heuristic_times)?;
    let wall_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut solver = mpc.solver(cfg.solver.clone())?;
    let weighting = TrackWeighting::High {
        traversal_times: &times,
        alpha: mpc.config().alpha,
    };
    mpc.solve(&mut solver, &start.0, &start.1, 0, weighting, Start::Cold)?;
    let gates = plan_traversals(&mpc, &solver, &times);
    Ok(TrackSearchOutcome {
        traversal_times: times,
        reward,
        search,
        gates,
        heuristic_times,
        solves,
        wall_ms,
    })
}

/// The track search at `start`: multi-start Algorithm 1 over the traversal times of the gates
/// ahead, then the plan at the chosen times and each gate's traversal metrics.
pub fn track_search_at(
    cfg: &Config,
    track: &Track,
    start: &(State, Vec<GateState>),
    settings: &TrackSearchSettings,
) -> Result<TrackSearchOutcome, ExperimentError> {
    search_at(cfg, track, start, |mpc, heuristic| {
        let paper = RewardKind::Paper;
        let solver = cfg.solver.clone();
        let oracle = TrackRewardOracle::new(mpc, solver, start.0, &start.1, 0, paper);
        let result = track_search(&oracle, settings, heuristic, None)?;
        Ok((
            result.mu.clone(),
            result.reward,
            result,
            oracle.distinct_solves(),
        ))
    })
}

/// The gradient track search at `start` ([`track_gradient_search`]: ascent of the smooth
/// reward through the MPC's sensitivities in all traversal times at once, from `settings`'
/// starts), then the plan at the chosen times and each gate's traversal metrics.
pub fn track_gradient_search_at(
    cfg: &Config,
    track: &Track,
    start: &(State, Vec<GateState>),
    settings: &TrackSearchSettings,
) -> Result<TrackGradientOutcome, ExperimentError> {
    search_at(cfg, track, start, |mpc, heuristic| {
        let solver = cfg.solver.clone();
        let oracle = MpcGradientOracle::new(mpc, solver, start.0, &start.1, 0, None);
        let evaluations = COLD_GRADIENT_EVALUATIONS;
        let result = track_gradient_search(&oracle, settings, heuristic, evaluations, None)?;
        Ok((result.z.clone(), result.reward, result, oracle.solves()))
    })
}

impl TrackGradientOutcome {
    /// The JSON of `search --track --method gradient`.
    pub fn json(
        &self,
        cfg: &Config,
        track: &Track,
        start: &(State, Vec<GateState>),
        settings: &TrackSearchSettings,
    ) -> serde_json::Value {
        serde_json::json!({
            "method": "gradient",
            "track": track.name,
            "traversal_times": self.traversal_times,
            "reward": self.reward,
            "gates": self.gates,
            "heuristic_times": self.heuristic_times,
            "evaluations": self.search.records,
            "stop": format!("{:?}", self.search.stop),
            "distinct_solves": self.solves,
            "wall_ms": self.wall_ms,
            "settings": settings,
            "start": start_json(start),
            "config": cfg.to_toml(),
        })
    }

    /// The plain-text summary of `search --track --method gradient`.
    pub fn text(&self, track: &Track) -> String {
        let mut s = String::new();
        push_line!(
            s,
            "track {}: gradient ascent of the smooth reward over {} traversal times, {} evaluations, {} MPC solves in {:.0} ms",
            track.name,
            self.traversal_times.len(),
            self.search.records.len(),
            self.solves,
            self.wall_ms
        );
        push_line!(
            s,
            "traversal times* = {} s (smooth reward {:.3}; heuristic {} s)",
            format_times(&self.traversal_times),
            self.reward,
            format_times(&self.heuristic_times)
        );
        s.push_str(&gate_lines(&self.gates));
        s
    }
}

fn format_times(z: &[f64]) -> String {
    let items: Vec<String> = z.iter().map(|t| format!("{t:.3}")).collect();
    format!("({})", items.join(", "))
}

/// One line per gate ahead: how the plan meets it.
fn gate_lines(gates: &[GateTraversal]) -> String {
    let mut s = String::new();
    for g in gates {
        let miss = g
            .miss_at_crossing_m
            .map_or("no crossing".into(), |m| format!("{m:.3} m"));
        push_line!(
            s,
            "  gate {}: t = {:.3} s, y–z error {:.3} m, plan crosses at {miss} ({})",
            g.gate,
            g.t_tra,
            g.yz_error_m,
            if g.plan_passes { "inside" } else { "outside" }
        );
    }
    s
}

/// The JSON of `search --track`: the outcome with its settings, start and configuration.
pub fn track_search_json(
    cfg: &Config,
    track: &Track,
    start: &(State, Vec<GateState>),
    settings: &TrackSearchSettings,
    out: &TrackSearchOutcome,
) -> serde_json::Value {
    let iterations = super::search::iterations_json(&out.search.search.iterations);
    serde_json::json!({
        "method": "wml",
        "track": track.name,
        "traversal_times": out.traversal_times,
        "reward": out.reward,
        "gates": out.gates,
        "heuristic_times": out.heuristic_times,
        "starts": out.search.starts,
        "best_start": out.search.best_start,
        "iterations": iterations,
        "distinct_solves": out.solves,
        "wall_ms": out.wall_ms,
        "settings": settings,
        "start": start_json(start),
        "config": cfg.to_toml(),
    })
}

/// The plain-text summary of `search --track`.
pub fn track_search_text(track: &Track, out: &TrackSearchOutcome) -> String {
    use std::fmt::Write as _;
    let times = format_times;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "track {}: multi-start Algorithm 1 over {} traversal times, {} starts, {} MPC solves in {:.0} ms",
        track.name,
        out.traversal_times.len(),
        out.search.starts.len(),
        out.solves,
        out.wall_ms
    );
    for (i, st) in out.search.starts.iter().enumerate() {
        let r = st.reward.map_or("failed".into(), |r| format!("{r:.3}"));
        let best = st.best_sample.as_ref().map_or(String::new(), |(z, r)| {
            format!(", best sample {} ({r:.3})", times(z))
        });
        let _ = writeln!(
            s,
            "  start {i}: from {} to {} (reward {r}{best})",
            times(&st.mu0),
            times(&st.mu)
        );
    }
    let _ = writeln!(
        s,
        "traversal times* = {} s (reward {:.3}; heuristic {} s)",
        times(&out.traversal_times),
        out.reward,
        times(&out.heuristic_times)
    );
    s.push_str(&gate_lines(&out.gates));
    s
}

fn check_start(track: &Track, start: &(State, Vec<GateState>)) -> Result<(), ExperimentError> {
    if start.1.len() != track.gates.len() {
        return Err(ExperimentError::setting(
            "gates",
            format!("{} gate states", start.1.len()),
            format!("one state per gate of the track ({})", track.gates.len()),
        ));
    }
    Ok(())
}

/// Each weighed gate's traversal metrics for the plan `solver` holds.
fn plan_traversals(mpc: &TrackMpc, solver: &Solver<10, 4>, times: &[f64]) -> Vec<GateTraversal> {
    let (first, active) = mpc.gates_weighed();
    let (dt, states) = (mpc.config().dt, solver.states());
    let h = states.len() - 1;
    (0..active)
        .filter_map(|i| {
            let gate = &mpc.track().gates[first + i];
            let prediction = mpc.prediction(i)?;
            let t = *times.get(i)?;
            let j = ((t / dt).round() as usize).min(h);
            let c = gate.position(&prediction[j]);
            let yz = (states[j][1] - c[1]).hypot(states[j][2] - c[2]);
            let crossing = (0..h).find_map(|k| {
                gate_crossing(
                    gate,
                    k as f64 * dt,
                    dt,
                    (&states[k], &prediction[k]),
                    (&states[k + 1], &prediction[k + 1]),
                )
            });
            Some(GateTraversal {
                gate: first + i,
                t_tra: t,
                yz_error_m: yz,
                miss_at_crossing_m: crossing.map(|c| c.miss),
                plan_passes: crossing.is_some_and(|c| c.passed),
            })
        })
        .collect()
}

/// Flies `spec` once along `track` from `start` with the draws of `perturbation_seed`; the
/// episode and its flight for [`track_flights`](crate::plot::track_flights), labelled
/// `controller (passed/gates gates)`.
pub fn fly_track_flight(
    cfg: &Config,
    track: &Track,
    spec: ControllerSpec,
    evaluation: &Evaluation,
    policy: Option<&MlpPolicy>,
    start: (State, Vec<GateState>),
    perturbation_seed: u64,
) -> Result<(TrackEpisode, TrackFlight), ExperimentError> {
    let flown = fly_episode(
        cfg,
        Some(track),
        spec,
        evaluation,
        policy,
        start,
        perturbation_seed,
    )?;
    let label = super::eval::flight_label(spec, &flown);
    let flight = super::figures::track_flight(track, &flown, label, track_sim(cfg, track).step);
    Ok((flown, flight))
}

/// Parses a track start from JSON: `{"quad": [10 numbers], "gates": [[s, ṡ], …]}` (one state
/// per gate; the quaternion is normalised).
pub fn parse_track_start(text: &str, track: &Track) -> Result<(State, Vec<GateState>), String> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Raw {
        quad: Vec<f64>,
        gates: Vec<Vec<f64>>,
    }
    let raw: Raw = serde_json::from_str(text).map_err(|e| {
        format!(
            "{e}; a track start is a JSON object like {{\"quad\": [px, py, pz, qw, qx, qy, qz, vx, \
             vy, vz], \"gates\": [[theta, theta_dot], ...]}}"
        )
    })?;
    if raw.quad.len() != 10 {
        return Err(format!(
            "field `quad`: has {} numbers: expected 10 (px, py, pz, qw, qx, qy, qz, vx, vy, vz)",
            raw.quad.len()
        ));
    }
    if let Some((i, g)) = raw.gates.iter().enumerate().find(|(_, g)| g.len() != 2) {
        return Err(format!(
            "field `gates[{i}]`: has {} numbers: expected 2 (the gate's state: theta and its \
             rate for a pendulum, offset and its rate for a sliding gate)",
            g.len()
        ));
    }
    if raw
        .quad
        .iter()
        .chain(raw.gates.iter().flatten())
        .any(|v| !v.is_finite())
    {
        return Err("field `quad` or `gates`: every entry must be a finite number".into());
    }
    if raw.gates.len() != track.gates.len() {
        return Err(format!(
            "field `gates`: {} gate states, expected one per gate of the track ({})",
            raw.gates.len(),
            track.gates.len()
        ));
    }
    let mut quad = State::from_column_slice(&raw.quad);
    let n = quad.fixed_rows::<4>(3).norm();
    if n < 1e-9 {
        return Err("field `quad`: entries 3..=6 (the quaternion) must not all be 0".into());
    }
    for i in 3..7 {
        quad[i] /= n;
    }
    Ok((
        quad,
        raw.gates
            .iter()
            .map(|g| GateState::new(g[0], g[1]))
            .collect(),
    ))
}
