//! The gate as a policy-search episode: a decision vector (`t_tra`, optionally `α`) maps to the
//! reward of the trajectory the MPC plans with it (docs/problem.md §5).

use super::mpc::{GateMpc, GateState, State, Weighting};
use crate::policy::RewardOracle;
use crate::solver::{Iterate, SolveStatus, SolverSettings, Start, StatusCounts};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Which reward scores a planned trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardKind {
    /// The paper's (**used**): `−Σ_j (|Δx| + |Δy| + |Δz|)` over nodes `j*−5 … j*+4`.
    Paper,
    /// The reference code's: `−‖ΔP‖_F` (Frobenius norm of position differences) over nodes
    /// `j*−10 … j*+4`.
    Reference,
}

impl crate::param::Schema for RewardKind {}

/// What the decision vector holds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DecisionKind {
    /// `z = (t_tra)`, bounded to `\[0, 2T\]`.
    TraversalTime,
    /// `z = (t_tra, α)`: traversal time and the temporal spread of the weight, `α ∈ bounds`.
    TraversalTimeAndSpread {
        /// Bounds of `α`.
        alpha_bounds: (f64, f64),
    },
}

/// The reward of a planned trajectory: positions `x[j][0..3]` against the gate centre
/// predicted at node `j`, for traversal time `t_tra`. Node indices are clipped to `0..=H`.
pub fn trajectory_reward(mpc: &GateMpc, states: &[State], t_tra: f64, kind: RewardKind) -> f64 {
    let dt = mpc.config().dt;
    let h = states.len() as i64 - 1;
    let j_star = (t_tra / dt).floor() as i64;
    let (lo, hi) = match kind {
        RewardKind::Paper => (j_star - 5, j_star + 4),
        RewardKind::Reference => (j_star - 10, j_star + 4),
    };
    let pend = &mpc.config().pendulum;
    let mut abs_sum = 0.0;
    let mut sq_sum = 0.0;
    for j in lo..=hi {
        let j = j.clamp(0, h) as usize;
        let gate = pend.position(&mpc.gate_prediction()[j]);
        for i in 0..3 {
            let d = states[j][i] - gate[i];
            abs_sum += d.abs();
            sq_sum += d * d;
        }
    }
    match kind {
        RewardKind::Paper => -abs_sum,
        RewardKind::Reference => -sq_sum.sqrt(),
    }
}

/// Algorithm 1's episode at one start: scores each sample by one MPC solve.
///
/// Samples of an iteration are solved in parallel, each warm-started from the previous
/// iteration's solution whose decision vector is nearest (cold in the first iteration); the
/// choice depends only on earlier results, so rewards do not depend on the thread count.
pub struct GateRewardOracle {
    mpc: GateMpc,
    settings: SolverSettings,
    quad: State,
    gate: GateState,
    reward: RewardKind,
    decision: DecisionKind,
    previous: Mutex<Vec<(Vec<f64>, Iterate<10, 4>)>>,
    /// MPC and solver workspaces, reused across jobs and batches.
    workspaces: Mutex<Vec<(GateMpc, crate::solver::Solver<10, 4>)>>,
    solves: AtomicUsize,
    distinct_solves: AtomicUsize,
    failures: AtomicUsize,
    iterations: AtomicUsize,
    statuses: std::sync::Mutex<StatusCounts>,
    recovered: AtomicUsize,
}

impl GateRewardOracle {
    /// An episode from `(quad, gate)`; the MPC template is cloned per thread.
    pub fn new(
        mpc: &GateMpc,
        settings: SolverSettings,
        quad: State,
        gate: GateState,
        reward: RewardKind,
        decision: DecisionKind,
    ) -> Self {
        Self {
            mpc: mpc.clone(),
            settings,
            quad,
            gate,
            reward,
            decision,
            previous: Mutex::new(Vec::new()),
            workspaces: Mutex::new(Vec::new()),
            solves: AtomicUsize::new(0),
            distinct_solves: AtomicUsize::new(0),
            failures: AtomicUsize::new(0),
            iterations: AtomicUsize::new(0),
            statuses: std::sync::Mutex::new(StatusCounts::default()),
            recovered: AtomicUsize::new(0),
        }
    }

    /// Samples scored so far, each by an MPC solution (identical samples of one batch share
    /// one solve: see [`GateRewardOracle::distinct_solves`]).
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

    /// The distinct solves by how they ended (an error counts as `non_finite`).
    pub fn statuses(&self) -> StatusCounts {
        self.statuses.lock().map(|c| *c).unwrap_or_default()
    }

    /// Solves that failed with the oracle's settings (warm, or cold with the teacher's short
    /// iteration limit) and converged when restarted cold with the default settings.
    pub fn recovered(&self) -> usize {
        self.recovered.load(Ordering::Relaxed)
    }

    /// Solves that did not converge, even restarted cold with the default settings (scored as
    /// failures).
    pub fn failures(&self) -> usize {
        self.failures.load(Ordering::Relaxed)
    }

    /// The last batch's solution nearest to `z` (its decision vector and iterate).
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
}

impl RewardOracle for GateRewardOracle {
    fn dim(&self) -> usize {
        match self.decision {
            DecisionKind::TraversalTime => 1,
            DecisionKind::TraversalTimeAndSpread { .. } => 2,
        }
    }

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let t_max = 2.0 * self.mpc.config().horizon as f64 * self.mpc.config().dt;
        match self.decision {
            DecisionKind::TraversalTime => (vec![0.0], vec![t_max]),
            DecisionKind::TraversalTimeAndSpread { alpha_bounds } => {
                (vec![0.0, alpha_bounds.0], vec![t_max, alpha_bounds.1])
            }
        }
    }

    fn rewards(&self, samples: &[Vec<f64>]) -> Vec<Option<f64>> {
        let previous = self.previous.lock().map(|p| p.clone()).unwrap_or_default();
        // Identical samples (bitwise) are solved once: `first[i]` is the index of sample i's
        // representative among the distinct ones.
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
        let guesses: Vec<Option<&Iterate<10, 4>>> = distinct
            .iter()
            .map(|z| {
                previous
                    .iter()
                    .min_by(|a, b| distance(&a.0, z).total_cmp(&distance(&b.0, z)))
                    .map(|p| &p.1)
            })
            .collect();
        let horizon = self.mpc.config().horizon;
        let results: Vec<(Option<f64>, Option<Iterate<10, 4>>)> = distinct
            .par_iter()
            .zip(guesses.par_iter())
            .map(|(z, guess)| {
                // A workspace from the pool (rayon splits a batch into many jobs, and a fresh
                // solver is a third of a megabyte to allocate and zero). A solve's result does not
                // depend on the workspace's history: warm starts overwrite the iterate, cold
                // starts re-initialise it.
                let pooled = self.workspaces.lock().ok().and_then(|mut w| w.pop());
                let (mut mpc, mut solver) = match pooled {
                    Some(w) => w,
                    None => {
                        match crate::solver::Solver::<10, 4>::new(self.settings.clone(), horizon) {
                            Ok(solver) => (self.mpc.clone(), solver),
                            Err(_) => return (None, None),
                        }
                    }
                };
                let t_tra = z[0];
                let weighting = match self.decision {
                    DecisionKind::TraversalTimeAndSpread { .. } => Weighting::High {
                        traversal_time: t_tra,
                        alpha: z[1],
                    },
                    _ => mpc.high(t_tra),
                };
                let start = match guess {
                    Some(it) => {
                        solver.set_iterate(it);
                        Start::Warm
                    }
                    None => Start::Cold,
                };
                let report = mpc.solve(&mut solver, &self.quad, &self.gate, weighting, start);
                self.distinct_solves.fetch_add(1, Ordering::Relaxed);
                if let Ok(r) = &report {
                    self.iterations.fetch_add(r.iterations, Ordering::Relaxed);
                }
                let mut status = report.as_ref().map_or(SolveStatus::NonFinite, |r| r.status);
                // A failure is retried once, cold, with the default settings: most failures
                // are the teacher's short iteration limit or a misleading warm start, not the
                // problem (BENCHMARKS.md), and a failed sample takes the
                // worst reward of its batch. The retry's solver is the rare path's own.
                let mut retry = None;
                if !status.is_success() {
                    if let Some((fresh, again)) =
                        mpc.solve_cold_default(&self.quad, &self.gate, weighting)
                    {
                        self.distinct_solves.fetch_add(1, Ordering::Relaxed);
                        if let Ok(r) = &again {
                            self.iterations.fetch_add(r.iterations, Ordering::Relaxed);
                            if r.status.is_success() {
                                self.recovered.fetch_add(1, Ordering::Relaxed);
                                status = r.status;
                                retry = Some(fresh);
                            }
                        }
                    }
                }
                if let Ok(mut counts) = self.statuses.lock() {
                    counts.add(status);
                }
                let out = if status.is_success() {
                    let solved = retry.as_ref().unwrap_or(&solver);
                    (
                        Some(trajectory_reward(&mpc, solved.states(), t_tra, self.reward)),
                        solved.iterate(),
                    )
                } else {
                    (None, None)
                };
                if let Ok(mut w) = self.workspaces.lock() {
                    w.push((mpc, solver));
                }
                out
            })
            .collect();
        self.solves.fetch_add(samples.len(), Ordering::Relaxed);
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

/// How a planned trajectory meets the gate (the `traversal` block of `highmpc search`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TraversalMetrics {
    /// y–z distance between the planned position and the gate centre at node `round(t_tra/dt)`.
    pub yz_error_m: f64,
    /// y–z distance between the plan and the gate centre where the plan crosses the gate
    /// plane (interpolated between the nodes around the crossing); `None` if it does not cross.
    /// For standard MPC, which has no traversal time of its own, the fair reading.
    pub yz_error_at_crossing_m: Option<f64>,
    /// Fraction of planned input components within 1e-6 of a bound.
    pub at_bounds_fraction: f64,
}

/// Metrics of the plan currently held by `states`/`inputs` for traversal time `t_tra`.
pub fn traversal_metrics(
    mpc: &GateMpc,
    states: &[State],
    inputs: &[super::mpc::Input],
    t_tra: f64,
) -> TraversalMetrics {
    let h = states.len() - 1;
    let j = ((t_tra / mpc.config().dt).round() as usize).min(h);
    let gate = mpc.config().pendulum.position(&mpc.gate_prediction()[j]);
    let yz_error_m = (states[j][1] - gate[1]).hypot(states[j][2] - gate[2]);
    let pend = &mpc.config().pendulum;
    let plane = pend.pivot[0];
    let yz_error_at_crossing_m = (1..states.len())
        .find(|&k| states[k - 1][0] < plane && states[k][0] >= plane)
        .map(|k| {
            let (a, b) = (&states[k - 1], &states[k]);
            let s = (plane - a[0]) / (b[0] - a[0]);
            let (ga, gb) = (
                pend.position(&mpc.gate_prediction()[k - 1]),
                pend.position(&mpc.gate_prediction()[k]),
            );
            let lerp = |x: f64, y: f64| x + s * (y - x);
            let dy = lerp(a[1], b[1]) - lerp(ga[1], gb[1]);
            let dz = lerp(a[2], b[2]) - lerp(ga[2], gb[2]);
            dy.hypot(dz)
        });
    let (lo, hi) = (mpc.config().input_lower, mpc.config().input_upper);
    let mut at = 0usize;
    for u in inputs {
        for i in 0..4 {
            if (u[i] - lo[i]).abs() <= 1e-6 || (u[i] - hi[i]).abs() <= 1e-6 {
                at += 1;
            }
        }
    }
    TraversalMetrics {
        yz_error_m,
        yz_error_at_crossing_m,
        at_bounds_fraction: at as f64 / (4 * inputs.len()).max(1) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::{Case, MpcConfig};

    /// Algorithm 1's episode at the fixed start, paper reward, `z = t_tra`.
    fn fixed_start_episode(mpc: &GateMpc) -> GateRewardOracle {
        let case = Case::fixed_start();
        GateRewardOracle::new(
            mpc,
            SolverSettings::default(),
            case.quad,
            case.gate,
            RewardKind::Paper,
            DecisionKind::TraversalTime,
        )
    }

    /// Identical samples share one solve and get the reward a lone solve of that sample gets.
    #[test]
    fn identical_samples_share_one_solve() {
        let mpc = GateMpc::new(MpcConfig::default()).unwrap();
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
        // The next batch is warm-started from the distinct solutions only.
        assert_eq!(batch.previous.lock().unwrap().len(), 3);
    }

    /// Algorithm 1 on the gate MPC: bitwise the same for 1 and 3 threads (warm starts chosen
    /// from earlier results only, workspaces pooled across jobs).
    #[test]
    fn gate_search_does_not_depend_on_the_thread_count() {
        let mpc = GateMpc::new(MpcConfig::default()).unwrap();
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
