//! Algorithm 1 over the traversal times of the gates ahead, and a multi-start search past the
//! several maxima the reward has in more than one dimension.

use super::mpc::{track_reward, TrackMpc, TrackWeighting};
use crate::policy::{search, RewardOracle, SearchError, SearchResult, SearchSettings};
use crate::solver::{Iterate, SolveStatus, Solver, SolverSettings, Start, StatusCounts};
use crate::task::mpc::{GateState, State};
use crate::task::reward::RewardKind;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The reward of `z = (t_1, …, t_m)` at one start of a track: one MPC solve per distinct
/// sample, each warm-started from the previous batch's solution nearest in `z` (cold in the
/// first batch), failures retried once cold with the default settings. The choice of warm
/// start depends only on earlier results, so rewards do not depend on the thread count.
pub struct TrackRewardOracle {
    mpc: TrackMpc,
    settings: SolverSettings,
    quad: State,
    gates: Vec<GateState>,
    first: usize,
    dim: usize,
    reward: RewardKind,
    previous: Mutex<Vec<(Vec<f64>, Iterate<10, 4>)>>,
    workspaces: Mutex<Vec<(TrackMpc, Solver<10, 4>)>>,
    distinct_solves: AtomicUsize,
    failures: AtomicUsize,
    statuses: Mutex<StatusCounts>,
}

impl TrackRewardOracle {
    /// The episode at `(quad, gates)` with gates `first..` ahead; its dimension is the number of
    /// gates the MPC weighs (the track's `gates_ahead`, at most the gates left; at least 1 when
    /// a gate is left).
    pub fn new(
        mpc: &TrackMpc,
        settings: SolverSettings,
        quad: State,
        gates: &[GateState],
        first: usize,
        reward: RewardKind,
    ) -> Self {
        let all = vec![0.0; mpc.track().gates_ahead];
        let dim = mpc.gates_ahead(
            first,
            TrackWeighting::High {
                traversal_times: &all,
                alpha: mpc.config().alpha,
            },
        );
        Self {
            mpc: mpc.clone(),
            settings,
            quad,
            gates: gates.to_vec(),
            first,
            dim,
            reward,
            previous: Mutex::new(Vec::new()),
            workspaces: Mutex::new(Vec::new()),
            distinct_solves: AtomicUsize::new(0),
            failures: AtomicUsize::new(0),
            statuses: Mutex::new(StatusCounts::default()),
        }
    }

    /// MPC solves run so far (identical samples of a batch share one).
    pub fn distinct_solves(&self) -> usize {
        self.distinct_solves.load(Ordering::Relaxed)
    }

    /// Samples whose solve failed even restarted cold.
    pub fn failures(&self) -> usize {
        self.failures.load(Ordering::Relaxed)
    }

    /// The distinct solves by how they ended.
    pub fn statuses(&self) -> StatusCounts {
        self.statuses.lock().map(|c| *c).unwrap_or_default()
    }

    /// The last batch's solution nearest to `z`.
    pub fn nearest_solution(&self, z: &[f64]) -> Option<(Vec<f64>, Iterate<10, 4>)> {
        let p = self.previous.lock().ok()?;
        p.iter()
            .min_by(|a, b| distance(&a.0, z).total_cmp(&distance(&b.0, z)))
            .cloned()
    }

    /// Seeds the warm starts (e.g. with the plan of the previous control step).
    pub fn seed_warm_start(&self, z: Vec<f64>, iterate: Iterate<10, 4>) {
        if let Ok(mut p) = self.previous.lock() {
            p.clear();
            p.push((z, iterate));
        }
    }

    fn score(
        &self,
        mpc: &mut TrackMpc,
        solver: &mut Solver<10, 4>,
        z: &[f64],
        guess: Option<&Iterate<10, 4>>,
    ) -> (Option<f64>, Option<Iterate<10, 4>>) {
        let weighting = TrackWeighting::High {
            traversal_times: z,
            alpha: mpc.config().alpha,
        };
        let start = match guess {
            Some(it) => {
                solver.set_iterate(it);
                Start::Warm
            }
            None => Start::Cold,
        };
        let (quad, gates, first) = (&self.quad, &self.gates, self.first);
        let report = mpc.solve(solver, quad, gates, first, weighting, start);
        self.distinct_solves.fetch_add(1, Ordering::Relaxed);
        let mut status = report.as_ref().map_or(SolveStatus::NonFinite, |r| r.status);
        let mut rescue = None;
        if !status.is_success() {
            // As in the one-gate oracle: a failure is mostly the warm start or the short
            // iteration limit, so retry once cold with the default settings.
            if let Ok(mut fresh) = mpc.solver(SolverSettings::default()) {
                let again = mpc.solve(&mut fresh, quad, gates, first, weighting, Start::Cold);
                self.distinct_solves.fetch_add(1, Ordering::Relaxed);
                if let Ok(r) = again {
                    if r.status.is_success() {
                        status = r.status;
                        rescue = Some(fresh);
                    }
                }
            }
        }
        if let Ok(mut counts) = self.statuses.lock() {
            counts.add(status);
        }
        if !status.is_success() {
            return (None, None);
        }
        let solved = rescue.as_ref().unwrap_or(solver);
        let reward = track_reward(mpc, solved.states(), z, self.reward);
        (Some(reward), solved.iterate())
    }
}

impl RewardOracle for TrackRewardOracle {
    fn dim(&self) -> usize {
        self.dim.max(1)
    }

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let t_max = self.mpc.config().max_traversal_time();
        (vec![0.0; self.dim()], vec![t_max; self.dim()])
    }

    fn rewards(&self, samples: &[Vec<f64>]) -> Vec<Option<f64>> {
        let previous = self.previous.lock().map(|p| p.clone()).unwrap_or_default();
        let mut distinct: Vec<&Vec<f64>> = Vec::new();
        let mut first = Vec::with_capacity(samples.len());
        for z in samples {
            let same = |d: &&Vec<f64>| d.iter().zip(z).all(|(a, b)| a.to_bits() == b.to_bits());
            match distinct.iter().position(same) {
                Some(i) => first.push(i),
                None => {
                    first.push(distinct.len());
                    distinct.push(z);
                }
            }
        }
        let results: Vec<(Option<f64>, Option<Iterate<10, 4>>)> = distinct
            .par_iter()
            .map(|z| {
                let guess = previous
                    .iter()
                    .min_by(|a, b| distance(&a.0, z).total_cmp(&distance(&b.0, z)))
                    .map(|p| &p.1);
                let pooled = self.workspaces.lock().ok().and_then(|mut w| w.pop());
                let (mut mpc, mut solver) = match pooled {
                    Some(w) => w,
                    None => match self.mpc.solver(self.settings.clone()) {
                        Ok(solver) => (self.mpc.clone(), solver),
                        Err(_) => return (None, None),
                    },
                };
                let out = self.score(&mut mpc, &mut solver, z, guess);
                if let Ok(mut w) = self.workspaces.lock() {
                    w.push((mpc, solver));
                }
                out
            })
            .collect();
        let failed = first.iter().filter(|&&i| results[i].0.is_none()).count();
        self.failures.fetch_add(failed, Ordering::Relaxed);
        let next: Vec<(Vec<f64>, Iterate<10, 4>)> = distinct
            .iter()
            .zip(&results)
            .filter_map(|(z, (_, it))| it.clone().map(|it| ((*z).clone(), it)))
            .collect();
        if let Ok(mut p) = self.previous.lock() {
            if !next.is_empty() {
                *p = next;
            }
        }
        first.iter().map(|&i| results[i].0).collect()
    }
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// The outcome of [`multi_start_search`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct MultiStartResult {
    /// The best final mean over the starts (the chosen traversal times).
    pub mu: Vec<f64>,
    /// Its reward (one solve at the mean).
    pub reward: f64,
    /// The index of the start it came from.
    pub best_start: usize,
    /// Per start: its initial mean, its final mean and that mean's reward (`None`: the solve
    /// at the mean failed, or the search did).
    pub starts: Vec<(Vec<f64>, Vec<f64>, Option<f64>)>,
    /// The search of the best start.
    pub search: SearchResult,
}

/// Algorithm 1 from each initial mean of `starts` in turn (each with `settings`, its seed
/// `settings.seed + i`), every final mean scored by one solve; the best wins. With one start
/// it is plain Algorithm 1 plus that solve. In more than one dimension the reward can have
/// several maxima (the mirrored start of track MG2 has two on one ridge), and one search lands
/// in either: several starts find the better one.
pub fn multi_start_search(
    oracle: &impl RewardOracle,
    settings: &SearchSettings,
    starts: &[Vec<f64>],
) -> Result<MultiStartResult, SearchError> {
    if starts.is_empty() {
        return Err(SearchError::InvalidEpisode(
            "multi-start search needs at least one initial mean".into(),
        ));
    }
    let mut best: Option<(usize, f64, SearchResult)> = None;
    let mut records = Vec::with_capacity(starts.len());
    let mut last_error = None;
    for (i, mu0) in starts.iter().enumerate() {
        let run = SearchSettings {
            mu0: mu0.clone(),
            seed: settings.seed.wrapping_add(i as u64),
            ..settings.clone()
        };
        match search(oracle, &run) {
            Ok(result) => {
                let reward = oracle
                    .rewards(std::slice::from_ref(&result.mu))
                    .first()
                    .copied()
                    .flatten()
                    .filter(|r| r.is_finite());
                records.push((mu0.clone(), result.mu.clone(), reward));
                if let Some(r) = reward {
                    if best.as_ref().is_none_or(|b| r > b.1) {
                        best = Some((i, r, result));
                    }
                }
            }
            Err(e) => {
                records.push((mu0.clone(), mu0.clone(), None));
                last_error = Some(e);
            }
        }
    }
    match best {
        Some((best_start, reward, search)) => Ok(MultiStartResult {
            mu: search.mu.clone(),
            reward,
            best_start,
            starts: records,
            search,
        }),
        None => Err(last_error.unwrap_or(SearchError::InvalidEpisode(
            "no start's final mean could be scored".into(),
        ))),
    }
}
