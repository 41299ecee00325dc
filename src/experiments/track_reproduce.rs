//! The stages of [`reproduce`](super::reproduce::reproduce) that only a track has, and its
//! results' layout: the search at the mirrored start (one start against several, over seeds,
//! with learning curves), the reward landscape there as a heat map, and flights through every
//! gate. Collection, training and evaluation are the pipeline's own.

use super::error::ExperimentError;
use super::eval::{ControllerSpec, Evaluation};
use super::figures::track_gates;
use super::report::ControllerReport;
use super::reproduce_scale::Scale;
use super::stats::PairedComparison;
use super::track::{fly_track_flight, mirrored_start, track_starts};
use crate::config::Config;
use crate::learn::record::TrackTrainRecord;
use crate::learn::MlpPolicy;
use crate::plot::LearningCurve;
use crate::plot::{learning_curves, reward_heatmap, track_flights, Landscape};
use crate::policy::{search, SearchMethod, SearchSettings};
use crate::task::mpc::{GateState, State};
use crate::task::reward::RewardKind;
use crate::task::track::{
    track_search, HeuristicPolicy, Track, TrackMpc, TrackRewardOracle, TrackSearchSettings,
};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// Iterations of the plain (one-start) 2-D Algorithm 1 the multi-start search is compared with.
pub const PLAIN_ITERATIONS: usize = 15;

/// One search of a [`TrackSearchComparison`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackSearchRun {
    /// Its seed.
    pub seed: u64,
    /// The chosen traversal times \[s\].
    pub traversal_times: Vec<f64>,
    /// Their reward, scored by a cold solve (`None`: it failed).
    pub reward: Option<f64>,
    /// Distinct MPC solves.
    pub solves: usize,
    /// Wall time \[ms\].
    pub wall_ms: f64,
    /// The batch mean reward per iteration, one list per start.
    pub curves: Vec<Vec<f64>>,
}

/// The plain 2-D Algorithm 1 (one start, at the heuristic's times) against the multi-start track
/// search, at one start of the track, over seeds.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackSearchComparison {
    /// The heuristic's times (the starts are placed around them) \[s\].
    pub heuristic_times: Vec<f64>,
    /// Plain Algorithm 1: the multi-start settings' samples, β0 and initial spread,
    /// [`PLAIN_ITERATIONS`] iterations, from the heuristic.
    pub plain: Vec<TrackSearchRun>,
    /// The multi-start search with the given settings.
    pub multi_start: Vec<TrackSearchRun>,
}

/// Runs both searches at `start` for seeds `0..seeds` (each seed's searches in turn; each
/// search's samples in parallel).
pub fn compare_track_searches(
    cfg: &Config,
    track: &Track,
    start: &(State, Vec<GateState>),
    settings: &TrackSearchSettings,
    seeds: u64,
) -> Result<TrackSearchComparison, ExperimentError> {
    let mpc = TrackMpc::new(&cfg.scenario.mpc, track)?;
    let oracle = || {
        TrackRewardOracle::new(
            &mpc,
            cfg.solver.clone(),
            start.0,
            &start.1,
            0,
            RewardKind::Paper,
        )
    };
    let heuristic = HeuristicPolicy::default().times(&mpc, &start.0, &start.1, 0);
    let (mut plain, mut multi_start) = (Vec::new(), Vec::new());
    for seed in 0..seeds {
        let o = oracle();
        let plain_settings = SearchSettings {
            mu0: heuristic.clone(),
            seed,
            max_iterations: PLAIN_ITERATIONS,
            ..settings.search_settings(heuristic.len())
        };
        let t = Instant::now();
        let r = search(&o, &plain_settings)?;
        let wall_ms = t.elapsed().as_secs_f64() * 1e3;
        plain.push(TrackSearchRun {
            seed,
            reward: o.cold_rewards(std::slice::from_ref(&r.mu))[0],
            traversal_times: r.mu,
            solves: o.distinct_solves(),
            wall_ms,
            curves: vec![r.iterations.iter().map(|it| it.mean_reward).collect()],
        });
        let o = oracle();
        let multi_settings = TrackSearchSettings {
            seed,
            ..settings.clone()
        };
        let t = Instant::now();
        let r = track_search(&o, &multi_settings, &heuristic, None)?;
        multi_start.push(TrackSearchRun {
            seed,
            wall_ms: t.elapsed().as_secs_f64() * 1e3,
            traversal_times: r.mu,
            reward: Some(r.reward),
            solves: o.distinct_solves(),
            curves: r.starts.into_iter().map(|s| s.mean_rewards).collect(),
        });
    }
    Ok(TrackSearchComparison {
        heuristic_times: heuristic,
        plain,
        multi_start,
    })
}

/// The reward of every `(t_1, t_2)` of the grid `xs × ys` at `start` (cold solves, in
/// parallel): `values[j][i]` at `(xs[i], ys[j])`, NaN where the solve failed.
pub fn reward_landscape(
    cfg: &Config,
    track: &Track,
    start: &(State, Vec<GateState>),
    xs: &[f64],
    ys: &[f64],
) -> Result<Vec<Vec<f64>>, ExperimentError> {
    let mpc = TrackMpc::new(&cfg.scenario.mpc, track)?;
    if track.gates_ahead != 2 {
        return Err(ExperimentError::setting(
            "track",
            format!("{} gates ahead", track.gates_ahead),
            "a track with two gates ahead for a landscape over (t_1, t_2)",
        ));
    }
    let oracle = TrackRewardOracle::new(
        &mpc,
        cfg.solver.clone(),
        start.0,
        &start.1,
        0,
        RewardKind::Paper,
    );
    let grid: Vec<Vec<f64>> = ys
        .iter()
        .flat_map(|&y| xs.iter().map(move |&x| vec![x, y]))
        .collect();
    let rewards = oracle.cold_rewards(&grid);
    Ok(rewards
        .chunks(xs.len().max(1))
        .map(|row| row.iter().map(|r| r.unwrap_or(f64::NAN)).collect())
        .collect())
}

/// What [`reproduce`](super::reproduce::reproduce) found on a track, stage by stage, in the
/// layout of its `results.json`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackResults {
    /// The track's name.
    pub track: String,
    /// Seed of collection, training and evaluation.
    pub seed: u64,
    /// The collection's teacher (and `high-search`'s method).
    pub teacher: SearchMethod,
    /// Worker threads.
    pub threads: usize,
    /// Whether the run was at [`Scale::TRACK_QUICK`].
    pub quick: bool,
    /// How the run was started, the scale and the track's outline.
    pub run: TrackRunRecord,
    /// Stage 1: the search at the mirrored start, one start against several.
    pub search: TrackSearchStage,
    /// Stage 2: the reward over `(t_1, t_2)` at the mirrored start.
    pub landscape: LandscapeStage,
    /// Stage 3: Algorithm 2's collection.
    pub collection: TrackCollectionStage,
    /// Stage 3: the MLP's training record.
    pub training: Option<TrackTrainRecord>,
    /// Stage 4: one report per controller (`high-search` last, from fewer starts).
    pub evaluation: Vec<ControllerReport>,
    /// Stage 4, start by start among the controllers that flew every start.
    pub paired: Vec<PairedComparison>,
    /// `high-search` searches every this many steps.
    pub high_search_every: usize,
    /// `heuristic`'s speed \[m/s\].
    pub heuristic_speed: f64,
    /// Stage 5: the flights' figures.
    pub flights: Vec<TrackFlightsRecord>,
    /// Wall time per stage and of the whole run \[s\].
    pub timings_s: BTreeMap<String, f64>,
}

/// How a track run was started and what it flew.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackRunRecord {
    /// The crate's version.
    pub highmpc_version: &'static str,
    /// The command line (or what stands for it).
    pub invocation: String,
    /// The sizes after the overrides.
    pub scale: Scale,
    /// The gates' planes along the track \[m\].
    pub gate_planes: Vec<f64>,
    /// The goal \[m\].
    pub goal: [f64; 3],
    /// The MPC's horizon \[nodes\].
    pub horizon: usize,
    /// The cost's temporal spread α.
    pub alpha: f64,
}

/// Stage 1: [`compare_track_searches`] at the mirrored start.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackSearchStage {
    /// The comparison, field for field.
    #[serde(flatten)]
    pub comparison: TrackSearchComparison,
    /// The multi-start search's settings.
    pub settings: TrackSearchSettings,
    /// The best traversal times any search found (cold-scored) \[s\].
    pub best: Vec<f64>,
}

/// Stage 2: the reward over a grid of `(t_1, t_2)` (cold solves).
#[derive(Clone, Debug, serde::Serialize)]
pub struct LandscapeStage {
    /// The grid's `t_1` \[s\].
    pub t_1: Vec<f64>,
    /// The grid's `t_2` \[s\].
    pub t_2: Vec<f64>,
    /// `reward[j][i]` at `(t_1[i], t_2[j])`, NaN (JSON null) where the solve failed.
    pub reward: Vec<Vec<f64>>,
}

/// Stage 3: the collection's size.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackCollectionStage {
    /// Episodes flown by the teacher.
    pub episodes: usize,
    /// Samples.
    pub samples: usize,
    /// Wall time \[s\].
    pub seconds: f64,
    /// The manifest's file name in `data/` (beside the chunks).
    pub manifest_file: String,
    /// The manifest: settings, chunks, the teacher's solves, the closed loop's failures.
    pub manifest: serde_json::Value,
}

/// Stage 5: one figure of every controller's flight from one start.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackFlightsRecord {
    /// The figure's file name.
    pub figure: String,
    /// Which start.
    pub start: String,
    /// The flights' labels (controller and gates passed).
    pub flights: Vec<String>,
}

/// A valid track with two gates ahead (the landscape is over `(t_1, t_2)`) and a scale that
/// leaves something to train and evaluate; checked before anything is written.
pub(super) fn check_track_run(track: &Track, scale: &Scale) -> Result<(), ExperimentError> {
    track
        .validate()
        .map_err(|error| crate::task::track::TrackError::Invalid {
            source_name: track.name.clone(),
            error,
        })?;
    if track.gates_ahead != 2 || track.gates.len() < 2 {
        return Err(ExperimentError::setting(
            "track",
            format!(
                "`{}` ({} gates, {} ahead)",
                track.name,
                track.gates.len(),
                track.gates_ahead
            ),
            "a track of at least two gates with gates_ahead = 2 (the report's landscape is over \
             (t_1, t_2))",
        ));
    }
    let collect_episodes = scale.collection.count();
    if collect_episodes < 3 || scale.episodes == 0 || scale.epochs == 0 {
        return Err(ExperimentError::setting(
            "scale",
            format!(
                "{collect_episodes} collection episodes, {} epochs, {} evaluation episodes",
                scale.epochs, scale.episodes
            ),
            "at least 3 collection episodes, 1 epoch and 1 evaluation episode",
        ));
    }
    Ok(())
}

/// The plain and the multi-start search at `start` for seeds `0..seeds`, and their learning
/// curves as `track_learning_curves.png`.
pub(super) fn search_stage(
    cfg: &Config,
    track: &Track,
    start: &(State, Vec<GateState>),
    settings: &TrackSearchSettings,
    seeds: u64,
    out: &Path,
) -> Result<TrackSearchStage, ExperimentError> {
    let comparison = compare_track_searches(cfg, track, start, settings, seeds)?;
    let best = (comparison.multi_start.iter())
        .chain(&comparison.plain)
        .filter_map(|r| r.reward.map(|v| (v, r)))
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, r)| r.traversal_times.clone())
        .unwrap_or_else(|| comparison.heuristic_times.clone());
    let curve = |label: String, runs: &[&Vec<f64>]| {
        let n = runs.iter().map(|c| c.len()).max().unwrap_or(0);
        let (mut mean, mut std) = (Vec::new(), Vec::new());
        for i in 0..n {
            let v: Vec<f64> = runs.iter().filter_map(|c| c.get(i).copied()).collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            mean.push(m);
            std.push((v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt());
        }
        LearningCurve { label, mean, std }
    };
    let plain: Vec<&Vec<f64>> = comparison.plain.iter().flat_map(|r| &r.curves).collect();
    let mut curves = vec![curve(format!("one start ({PLAIN_ITERATIONS} it)"), &plain)];
    for (k, scale_k) in settings.start_scales.iter().enumerate() {
        let runs: Vec<&Vec<f64>> = (comparison.multi_start.iter())
            .filter_map(|r| r.curves.get(k))
            .collect();
        curves.push(curve(format!("multi-start: {scale_k} × heuristic"), &runs));
    }
    learning_curves(&out.join("track_learning_curves"), &curves, None)?;
    Ok(TrackSearchStage {
        comparison,
        settings: settings.clone(),
        best,
    })
}

/// The reward over a `grid` × `grid` grid around the ridge at `start`, as
/// `track_landscape.png` with the heuristic's, the best and a diverging one-start search's
/// times marked.
pub(super) fn landscape_stage(
    cfg: &Config,
    track: &Track,
    start: &(State, Vec<GateState>),
    search: &TrackSearchStage,
    grid: usize,
    out: &Path,
) -> Result<LandscapeStage, ExperimentError> {
    let horizon_s = {
        let mpc = TrackMpc::new(&cfg.scenario.mpc, track)?;
        mpc.config().horizon as f64 * mpc.config().dt
    };
    let n = grid.max(2);
    let axis = |lo: f64, hi: f64| -> Vec<f64> {
        (0..n)
            .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
            .collect()
    };
    // Around the ridge (MG2: t_1 ≈ 0.9–1.3 s, t_2 ≈ 1.8–2.3 s of a 3 s horizon).
    let (xs, ys) = (
        axis(0.15 * horizon_s, 0.65 * horizon_s),
        axis(0.35 * horizon_s, 1.0 * horizon_s),
    );
    let values = reward_landscape(cfg, track, start, &xs, &ys)?;
    let (heuristic, best) = (&search.comparison.heuristic_times, &search.best);
    let mut marks = vec![
        ("heuristic".to_string(), heuristic[0], heuristic[1]),
        ("best".to_string(), best[0], best[1]),
    ];
    // A one-start search that ended elsewhere: the other maximum.
    if let Some(r) = (search.comparison.plain.iter())
        .find(|r| (r.traversal_times[0] - best[0]).hypot(r.traversal_times[1] - best[1]) > 0.15)
    {
        marks.push((
            format!("one start, seed {}", r.seed),
            r.traversal_times[0],
            r.traversal_times[1],
        ));
    }
    let landscape = Landscape {
        title: format!("track {}: reward at the mirrored start", track.name),
        x_desc: "t_1 (gate 0) [s]".into(),
        y_desc: "t_2 (gate 1) [s]".into(),
        xs: xs.clone(),
        ys: ys.clone(),
        values: values.clone(),
        marks,
    };
    reward_heatmap(&out.join("track_landscape"), &landscape)?;
    Ok(LandscapeStage {
        t_1: xs,
        t_2: ys,
        reward: values,
    })
}

/// `base`'s controllers from the first evaluation start and the mirrored start, one figure per
/// start (`track_flights.png`, `track_flights_mirrored.png`).
pub(super) fn flights_stage(
    cfg: &Config,
    track: &Track,
    base: &Evaluation,
    policy: &MlpPolicy,
    evaluation: &[ControllerReport],
    out: &Path,
) -> Result<Vec<TrackFlightsRecord>, ExperimentError> {
    let first = track_starts(cfg, track, base.seed, 1).remove(0);
    // The tuned rule flies with the V its evaluation was tuned to.
    let tuned = evaluation.iter().find_map(|r| r.tuned_speed);
    let mut records = Vec::new();
    for (stem, title, s) in [
        ("track_flights", "the first evaluation start", first),
        (
            "track_flights_mirrored",
            "the mirrored start",
            mirrored_start(track),
        ),
    ] {
        let mut flights = Vec::new();
        let mut gates = None;
        for spec in &base.controllers {
            let spec = match (spec, tuned) {
                (ControllerSpec::HeuristicTuned, Some(v)) => ControllerSpec::Heuristic(v),
                _ => *spec,
            };
            let (ep, flight) =
                fly_track_flight(cfg, track, spec, base, Some(policy), s.clone(), 0)?;
            flights.push(flight);
            gates.get_or_insert_with(|| track_gates(track, &ep));
        }
        track_flights(
            &out.join(stem),
            &format!("track {}: flights from {title}", track.name),
            &flights,
            &gates.unwrap_or_default(),
        )?;
        records.push(TrackFlightsRecord {
            figure: format!("{stem}.png"),
            start: title.to_string(),
            flights: flights.into_iter().map(|f| f.label).collect(),
        });
    }
    Ok(records)
}
