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

/// Algorithm 1's episode at one start: the reward of `z = (t_1, …, t_m)`, one traversal time
/// per gate ahead (or `z = (t_1, …, t_m, α)`), by one MPC solve per distinct sample, each
/// warm-started from the previous batch's solution nearest in `z` (cold in the first batch),
/// failures retried once cold with the default settings. The choice of warm start depends only
/// on earlier results, so rewards do not depend on the thread count.
pub struct TrackRewardOracle {
    mpc: TrackMpc,
    settings: SolverSettings,
    quad: State,
    gates: Vec<GateState>,
    first: usize,
    /// The traversal times in `z`.
    dim: usize,
    /// Bounds of α when it is the last coordinate.
    alpha_bounds: Option<(f64, f64)>,
    reward: RewardKind,
    previous: Mutex<Vec<(Vec<f64>, Iterate<10, 4>)>>,
    /// MPC and solver workspaces, reused across jobs and batches (a fresh solver is a third of
    /// a megabyte to allocate and zero; a solve's result does not depend on the workspace's
    /// history: warm starts overwrite the iterate, cold starts re-initialise it).
    workspaces: Mutex<Vec<(TrackMpc, Solver<10, 4>)>>,
    solves: AtomicUsize,
    distinct_solves: AtomicUsize,
    failures: AtomicUsize,
    iterations: AtomicUsize,
    recovered: AtomicUsize,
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
        let dim = mpc.decision_dim(first);
        Self {
            mpc: mpc.clone(),
            settings,
            quad,
            gates: gates.to_vec(),
            first,
            dim,
            alpha_bounds: None,
            reward,
            previous: Mutex::new(Vec::new()),
            workspaces: Mutex::new(Vec::new()),
            solves: AtomicUsize::new(0),
            distinct_solves: AtomicUsize::new(0),
            failures: AtomicUsize::new(0),
            iterations: AtomicUsize::new(0),
            recovered: AtomicUsize::new(0),
            statuses: Mutex::new(StatusCounts::default()),
        }
    }

    /// The same episode with α, bounded to `bounds`, as the decision's last coordinate.
    pub fn with_alpha(mut self, bounds: (f64, f64)) -> Self {
        self.alpha_bounds = Some(bounds);
        self
    }

    /// Samples scored so far (identical samples of one batch share one solve: see
    /// [`TrackRewardOracle::distinct_solves`]).
    pub fn solves(&self) -> usize {
        self.solves.load(Ordering::Relaxed)
    }

    /// MPC solves actually run so far. Samples clipped onto a bound are often identical (in the
    /// first iterations, when the policy is wide, most are): the MPC is deterministic and they
    /// have the same warm start, so one solve scores them all.
    pub fn distinct_solves(&self) -> usize {
        self.distinct_solves.load(Ordering::Relaxed)
    }

    /// Newton iterations of all solves so far.
    pub fn iterations(&self) -> usize {
        self.iterations.load(Ordering::Relaxed)
    }

    /// Solves that failed with the oracle's settings (warm, or cold with the teacher's short
    /// iteration limit) and converged when restarted cold with the default settings.
    pub fn recovered(&self) -> usize {
        self.recovered.load(Ordering::Relaxed)
    }

    /// Samples whose solve failed, even restarted cold with the default settings (scored as
    /// failures).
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

    /// The rewards of `samples`, each from a cold solve (deterministic: no warm start, so the
    /// same `z` always scores the same; the search's warm-started scores can differ where the
    /// MPC has several local solutions). Leaves the warm starts as they were.
    pub fn cold_rewards(&self, samples: &[Vec<f64>]) -> Vec<Option<f64>> {
        samples
            .par_iter()
            .map(|z| {
                let pooled = self.workspaces.lock().ok().and_then(|mut w| w.pop());
                let (mut mpc, mut solver) = match pooled {
                    Some(w) => w,
                    None => match self.mpc.solver(self.settings.clone()) {
                        Ok(solver) => (self.mpc.clone(), solver),
                        Err(_) => return None,
                    },
                };
                let (reward, _) = self.score(&mut mpc, &mut solver, z, None);
                if let Ok(mut w) = self.workspaces.lock() {
                    w.push((mpc, solver));
                }
                reward
            })
            .collect()
    }

    fn score(
        &self,
        mpc: &mut TrackMpc,
        solver: &mut Solver<10, 4>,
        z: &[f64],
        guess: Option<&Iterate<10, 4>>,
    ) -> (Option<f64>, Option<Iterate<10, 4>>) {
        let weighting = decision_weighting(mpc, z, self.dim, self.alpha_bounds);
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
        if let Ok(r) = &report {
            self.iterations.fetch_add(r.iterations, Ordering::Relaxed);
        }
        let mut status = report.as_ref().map_or(SolveStatus::NonFinite, |r| r.status);
        let mut rescue = None;
        if !status.is_success() {
            // A failure is retried once, cold, with the default settings: most failures are
            // the teacher's short iteration limit or a misleading warm start, not the problem
            // (the study "Solver failures and their cold restarts" in `git show
            // 0c2046f:BENCHMARKS.md`), and a failed sample takes the worst reward of its batch. The
            // retry's solver is the rare path's own.
            if let Some((fresh, again)) = mpc.solve_cold_default(quad, gates, first, weighting) {
                self.distinct_solves.fetch_add(1, Ordering::Relaxed);
                if let Ok(r) = again {
                    self.iterations.fetch_add(r.iterations, Ordering::Relaxed);
                    if r.status.is_success() {
                        self.recovered.fetch_add(1, Ordering::Relaxed);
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
        let reward = track_reward(mpc, solved.states(), &z[..self.dim], self.reward);
        (Some(reward), solved.iterate())
    }
}

impl RewardOracle for TrackRewardOracle {
    fn dim(&self) -> usize {
        self.dim + usize::from(self.alpha_bounds.is_some())
    }

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        decision_bounds(&self.mpc, self.dim, self.alpha_bounds)
    }

    fn rewards(&self, samples: &[Vec<f64>]) -> Vec<Option<f64>> {
        // Taken, not copied: the batch replaces it (or puts it back when every solve failed).
        let previous = self
            .previous
            .lock()
            .map(|mut p| std::mem::take(&mut *p))
            .unwrap_or_default();
        let mut distinct: Vec<&Vec<f64>> = Vec::new();
        let mut first = Vec::with_capacity(samples.len());
        for z in samples {
            let same = |d: &&Vec<f64>| {
                d.len() == z.len() && d.iter().zip(z).all(|(a, b)| a.to_bits() == b.to_bits())
            };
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
        self.solves.fetch_add(samples.len(), Ordering::Relaxed);
        let failed = first.iter().filter(|&&i| results[i].0.is_none()).count();
        self.failures.fetch_add(failed, Ordering::Relaxed);
        let rewards = first.iter().map(|&i| results[i].0).collect();
        let next: Vec<(Vec<f64>, Iterate<10, 4>)> = distinct
            .iter()
            .zip(results)
            .filter_map(|(z, (_, it))| it.map(|it| ((*z).clone(), it)))
            .collect();
        if let Ok(mut p) = self.previous.lock() {
            *p = if next.is_empty() { previous } else { next };
        }
        rewards
    }
}

/// The weighting of decision `z`: its first `times` entries the traversal times, then α when
/// the decision holds it (`alpha_bounds`), else the configured α.
pub(crate) fn decision_weighting<'z>(
    mpc: &TrackMpc,
    z: &'z [f64],
    times: usize,
    alpha_bounds: Option<(f64, f64)>,
) -> TrackWeighting<'z> {
    TrackWeighting::High {
        traversal_times: &z[..times],
        alpha: match alpha_bounds {
            Some(_) => z[times],
            None => mpc.config().alpha,
        },
    }
}

/// The bounds of a decision of `times` traversal times (each in `[0, 2T]`), then α in
/// `alpha_bounds` when given.
pub(crate) fn decision_bounds(
    mpc: &TrackMpc,
    times: usize,
    alpha_bounds: Option<(f64, f64)>,
) -> (Vec<f64>, Vec<f64>) {
    let t_max = mpc.config().max_traversal_time();
    let (mut lo, mut hi) = (vec![0.0; times], vec![t_max; times]);
    if let Some((a, b)) = alpha_bounds {
        lo.push(a);
        hi.push(b);
    }
    (lo, hi)
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// The outcome of [`multi_start_search`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct MultiStartResult {
    /// The chosen traversal times: the best of every start's final mean and best sample,
    /// rescored.
    pub mu: Vec<f64>,
    /// Its reward.
    pub reward: f64,
    /// The index of the start it came from.
    pub best_start: usize,
    /// Per start: its initial mean, its final mean, that mean's reward (`None`: the solve at
    /// the mean failed, or the search did), and the reward of its best sample.
    pub starts: Vec<StartRecord>,
    /// The search of the best start.
    pub search: SearchResult,
}

/// One start of a [`multi_start_search`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct StartRecord {
    /// The initial mean.
    pub mu0: Vec<f64>,
    /// The final mean.
    pub mu: Vec<f64>,
    /// The final mean's reward (rescored).
    pub reward: Option<f64>,
    /// The best sample the search scored, and its reward (rescored).
    pub best_sample: Option<(Vec<f64>, f64)>,
    /// The batch's mean reward at each iteration (its learning curve; empty if it failed).
    pub mean_rewards: Vec<f64>,
}

/// Algorithm 1 from each initial mean of `starts` in turn (each with `settings`, its seed
/// `settings.seed + i`). Every search's final mean and best sample are candidates, scored
/// again together by `rescore` (for a track: cold solves, so a candidate's reward does not
/// depend on the warm start it happened to get); the best wins. In more than one dimension
/// the reward can have several maxima (the mirrored start of track MG2 has two on one curved
/// ridge), and one search lands on either: several starts find the better one.
pub fn multi_start_search(
    oracle: &impl RewardOracle,
    settings: &SearchSettings,
    starts: &[Vec<f64>],
    rescore: impl Fn(&[Vec<f64>]) -> Vec<Option<f64>>,
) -> Result<MultiStartResult, SearchError> {
    if starts.is_empty() {
        return Err(SearchError::InvalidEpisode(
            "multi-start search needs at least one initial mean".into(),
        ));
    }
    let mut runs = Vec::with_capacity(starts.len());
    let mut last_error = None;
    for (i, mu0) in starts.iter().enumerate() {
        let run = SearchSettings {
            mu0: mu0.clone(),
            seed: settings.seed.wrapping_add(i as u64),
            ..settings.clone()
        };
        match search(oracle, &run) {
            Ok(result) => {
                // Failed samples carry their batch's worst reward, so they never win here.
                let best_sample = result
                    .iterations
                    .iter()
                    .flat_map(|it| it.samples.iter().zip(&it.rewards))
                    .filter(|(_, r)| r.is_finite())
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .map(|(z, _)| z.clone());
                runs.push((i, Some((result, best_sample))));
            }
            Err(e) => {
                runs.push((i, None));
                last_error = Some(e);
            }
        }
    }
    // Candidates: (start, z), then one rescoring batch.
    let mut candidates: Vec<(usize, Vec<f64>)> = Vec::new();
    for (i, run) in &runs {
        if let Some((result, best_sample)) = run {
            candidates.push((*i, result.mu.clone()));
            candidates.extend(best_sample.iter().map(|z| (*i, z.clone())));
        }
    }
    let zs: Vec<Vec<f64>> = candidates.iter().map(|c| c.1.clone()).collect();
    let scores = rescore(&zs);
    let score = |k: usize| scores.get(k).copied().flatten().filter(|r| r.is_finite());
    let mut records = Vec::with_capacity(starts.len());
    let mut k = 0;
    let mut best: Option<(usize, usize, f64)> = None;
    for (i, run) in &runs {
        let Some((result, best_sample)) = run else {
            records.push(StartRecord {
                mu0: starts[*i].clone(),
                mu: starts[*i].clone(),
                reward: None,
                best_sample: None,
                mean_rewards: Vec::new(),
            });
            continue;
        };
        let reward = score(k);
        let sample = best_sample.as_ref().map(|z| (z.clone(), score(k + 1)));
        for (offset, r) in [(0, reward), (1, sample.as_ref().and_then(|s| s.1))] {
            if let Some(r) = r {
                if best.as_ref().is_none_or(|b| r > b.2) {
                    best = Some((*i, k + offset, r));
                }
            }
        }
        k += 1 + usize::from(best_sample.is_some());
        records.push(StartRecord {
            mu0: starts[*i].clone(),
            mu: result.mu.clone(),
            reward,
            best_sample: sample.and_then(|(z, r)| r.map(|r| (z, r))),
            mean_rewards: result.iterations.iter().map(|it| it.mean_reward).collect(),
        });
    }
    match best {
        Some((best_start, candidate, reward)) => {
            let search = runs
                .iter()
                .find(|(i, _)| *i == best_start)
                .and_then(|(_, r)| r.as_ref())
                .map(|(result, _)| result.clone())
                .ok_or_else(|| SearchError::InvalidEpisode("the best start has no run".into()))?;
            Ok(MultiStartResult {
                mu: candidates[candidate].1.clone(),
                reward,
                best_start,
                starts: records,
                search,
            })
        }
        None => Err(last_error.unwrap_or(SearchError::InvalidEpisode(
            "no start's final mean or best sample could be scored".into(),
        ))),
    }
}

/// Settings of the track search: where its starts are and the Algorithm 1 each runs. The
/// defaults are measured at the mirrored start of MG2 (the study "Tracks of gates, MG2" in `git
/// show 0c2046f:BENCHMARKS.md`; BENCHMARKS.md's `track MG2` rows are today's figures).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackSearchSettings {
    /// The starts: the heuristic's times scaled by each factor (default 0.7, 0.85, 1.0: the
    /// heuristic at 3 m/s is slow, and the maxima lie at faster flights); finite, > 0.
    pub start_scales: Vec<f64>,
    /// Samples per iteration (default 30).
    pub samples: usize,
    /// Iterations per start (default 8).
    pub iterations: usize,
    /// Weight temperature `β₀` (default 6: sharper than the 1-D default 3, which drifts in
    /// 2-D).
    pub beta0: f64,
    /// Initial standard deviation of each traversal time \[s\] (default 0.5; `Σ₀ = s²·I`).
    pub initial_std: f64,
    /// Seed of the first start (start `i` uses `seed + i`).
    pub seed: u64,
}

impl Default for TrackSearchSettings {
    fn default() -> Self {
        Self {
            start_scales: vec![0.7, 0.85, 1.0],
            samples: 30,
            iterations: 8,
            beta0: 6.0,
            initial_std: 0.5,
            seed: 0,
        }
    }
}

impl TrackSearchSettings {
    /// Checks the ranges (Algorithm 1's own settings are checked by the search).
    pub fn validate(&self) -> Result<(), crate::param::ParamError> {
        use crate::param::{count, each, positive, ParamError};
        if self.start_scales.is_empty() {
            return Err(ParamError::new("start_scales", "[]", "at least one factor"));
        }
        each("start_scales", &self.start_scales, positive)?;
        count("samples", self.samples as u64, 2, 100_000)?;
        count("iterations", self.iterations as u64, 1, 10_000)?;
        positive("beta0", self.beta0)?;
        positive("initial_std", self.initial_std)
    }

    /// Algorithm 1's settings for a decision of dimension `dim` (the mean is each start's).
    pub fn search_settings(&self, dim: usize) -> SearchSettings {
        let s2 = self.initial_std * self.initial_std;
        SearchSettings {
            samples: self.samples,
            beta0: self.beta0,
            mu0: vec![0.0; dim],
            sigma0: crate::policy::diagonal(&vec![s2; dim]),
            max_iterations: self.iterations,
            seed: self.seed,
            ..SearchSettings::default()
        }
    }

    /// The initial means from the heuristic's times.
    pub fn starts(&self, heuristic: &[f64]) -> Vec<Vec<f64>> {
        self.start_scales
            .iter()
            .map(|k| heuristic.iter().map(|t| t * k).collect())
            .collect()
    }
}

/// The track search at one start: [`multi_start_search`] from `settings`' starts around the
/// heuristic's times `heuristic`. With `alpha` (an oracle [`with_alpha`](TrackRewardOracle::with_alpha))
/// every start ends with α at its start value, with its own variance: `(start, variance)`.
pub fn track_search(
    oracle: &TrackRewardOracle,
    settings: &TrackSearchSettings,
    heuristic: &[f64],
    alpha: Option<(f64, f64)>,
) -> Result<MultiStartResult, SearchError> {
    settings.validate()?;
    let times = oracle.dim() - usize::from(alpha.is_some());
    let mut h = heuristic.to_vec();
    h.resize(times, h.last().copied().unwrap_or(1.0));
    let mut search = settings.search_settings(times);
    let mut starts = settings.starts(&h);
    if let Some((start, variance)) = alpha {
        for s in &mut starts {
            s.push(start);
        }
        search.mu0.push(start);
        let mut variances = vec![settings.initial_std * settings.initial_std; times];
        variances.push(variance);
        search.sigma0 = crate::policy::diagonal(&variances);
    }
    multi_start_search(oracle, &search, &starts, |zs| oracle.cold_rewards(zs))
}

#[cfg(test)]
mod reward_tests {
    use super::*;
    use crate::policy::RewardOracle;
    use crate::solver::SolverSettings;
    use crate::task::{Case, MpcConfig};

    /// Algorithm 1's episode at the fixed start, paper reward, `z = t_tra`.
    fn fixed_start_episode(mpc: &TrackMpc) -> TrackRewardOracle {
        let case = Case::fixed_start();
        TrackRewardOracle::new(
            mpc,
            SolverSettings::default(),
            case.quad,
            &[case.gate],
            0,
            RewardKind::Paper,
        )
    }

    /// Identical samples share one solve and get the reward a lone solve of that sample gets.
    #[test]
    fn identical_samples_share_one_solve() {
        let mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let make = || fixed_start_episode(&mpc);
        let batch = make();
        let z = |t: f64| vec![t];
        let rewards = batch.rewards(&[z(1.2), z(0.0), z(1.2), z(4.0), z(0.0), z(1.2)]);
        assert_eq!(batch.solves(), 6);
        assert_eq!(batch.distinct_solves(), 3);
        assert_eq!(rewards[0], rewards[2]);
        assert_eq!(rewards[0], rewards[5]);
        assert_eq!(rewards[1], rewards[4]);
        assert_ne!(rewards[0], rewards[1]);
        for (t, i) in [(1.2, 0), (0.0, 1), (4.0, 3)] {
            let alone = make();
            assert_eq!(alone.rewards(&[z(t)]), vec![rewards[i]], "t_tra {t}");
        }
        // The next batch is warm-started from the distinct solutions only: a sample at a
        // solved point gets the warm start of that point.
        assert!(batch.nearest_solution(&[1.2]).is_some());
    }

    /// Algorithm 1 on the gate MPC: bitwise the same for 1 and 3 threads (warm starts chosen
    /// from earlier results only, workspaces pooled across jobs).
    #[test]
    fn gate_search_does_not_depend_on_the_thread_count() {
        let mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let settings = crate::policy::SearchSettings {
            samples: 8,
            max_iterations: 4,
            seed: 3,
            ..Default::default()
        };
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let episode = fixed_start_episode(&mpc);
                let r = crate::policy::search(&episode, &settings).unwrap();
                let bits: Vec<u64> = r
                    .iterations
                    .iter()
                    .flat_map(|it| it.rewards.iter().chain(it.samples.iter().flatten()))
                    .chain(r.mu.iter())
                    .map(|v| v.to_bits())
                    .collect();
                (bits, episode.distinct_solves())
            })
        };
        assert_eq!(run(1), run(3));
    }
}
