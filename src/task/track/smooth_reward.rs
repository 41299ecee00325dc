//! A reward smooth in the decision, and its gradient through the MPC's sensitivities: what the
//! gradient-based high-level search ([`crate::policy::gradient_search`]) climbs.
//!
//! The paper's reward (docs/problem.md §5) reads the plan at the nodes `j* − 5 … j* + 4`,
//! `j* = ⌊t_tra/dt⌋`, and sums `|Δx| + |Δy| + |Δz|`: piecewise constant in `t_tra` between
//! nodes, with kinks. The smooth reward reads the same ten instants at continuous time,
//! `τ_m = t_tra + m·dt` (`m = −5 … 4`, clamped to `[0, H·dt]`), from the cubic Hermite
//! interpolation of the planned positions and velocities (and of the predicted gate's), and
//! replaces `|d|` by `√(d² + ε²) − ε` with `ε` = [`SMOOTHING`]. At a `t_tra` on a node and
//! for differences well above `ε` it equals the paper's reward.

use super::sensitivity::MpcParameter;
use super::{TrackGate, TrackMpc};
use crate::policy::{
    gradient_search, GradientError, GradientOracle, GradientResult, GradientSettings,
};
use crate::solver::{Adjoint, Iterate, ProblemDerivative, Solver, SolverSettings, Start};
use crate::task::mpc::{GateState, State};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The width `ε` of the smoothed absolute value \[m\].
pub const SMOOTHING: f64 = 0.01;

/// Nodes read before and after the traversal (the paper's window `j* − 5 … j* + 4`).
const WINDOW: std::ops::RangeInclusive<i32> = -5..=4;

/// The smooth reward of a plan, summed over the gates the last problem of `mpc` weighed (gate
/// `i` ahead at `traversal_times[i]`), and its derivatives: `∂R/∂t_i` at a fixed plan (one per
/// gate weighed), and `∂R/∂x_k` (written into `grad_states`, nodes `0..=H`).
pub fn smooth_reward(
    mpc: &TrackMpc,
    states: &[State],
    traversal_times: &[f64],
    grad_states: &mut [State],
) -> (f64, Vec<f64>) {
    let (first, active) = mpc.gates_weighed();
    grad_states.fill(State::zeros());
    let mut reward = 0.0;
    let d_times = traversal_times
        .iter()
        .take(active)
        .enumerate()
        .map(|(i, &t)| {
            let gate = &mpc.track().gates[first + i];
            let prediction = mpc.prediction(i).unwrap_or(&[]);
            gate_smooth_reward(
                gate,
                prediction,
                mpc.config().dt,
                states,
                t,
                &mut reward,
                grad_states,
            )
        })
        .collect();
    (reward, d_times)
}

/// One gate's term: adds its reward to `reward` and its `∂R/∂x_k` to `grad_states`, returns
/// its `∂R/∂t_tra`.
fn gate_smooth_reward(
    gate: &TrackGate,
    gates: &[GateState],
    dt: f64,
    states: &[State],
    t_tra: f64,
    reward: &mut f64,
    grad_states: &mut [State],
) -> f64 {
    let h = states.len() - 1;
    let mut d_time = 0.0;
    for m in WINDOW {
        let tau = t_tra + f64::from(m) * dt;
        let clamped = !(0.0..=h as f64 * dt).contains(&tau);
        let u = (tau / dt).clamp(0.0, h as f64);
        let k = (u.floor() as usize).min(h - 1);
        let s = u - k as f64;
        // Cubic Hermite basis and its derivative in s.
        let basis = [
            2.0 * s * s * s - 3.0 * s * s + 1.0,
            s * s * s - 2.0 * s * s + s,
            -2.0 * s * s * s + 3.0 * s * s,
            s * s * s - s * s,
        ];
        let slope = [
            6.0 * s * s - 6.0 * s,
            3.0 * s * s - 4.0 * s + 1.0,
            -6.0 * s * s + 6.0 * s,
            3.0 * s * s - 2.0 * s,
        ];
        let hermite = |w: &[f64; 4], p0: f64, v0: f64, p1: f64, v1: f64| {
            w[0] * p0 + w[1] * dt * v0 + w[2] * p1 + w[3] * dt * v1
        };
        let (g0, g1) = (gates[k], gates[k + 1]);
        let (gp0, gp1) = (gate.position(&g0), gate.position(&g1));
        let (gv0, gv1) = (gate.velocity(&g0), gate.velocity(&g1));
        for i in 0..3 {
            let (x0, x1) = (&states[k], &states[k + 1]);
            let p = hermite(&basis, x0[i], x0[7 + i], x1[i], x1[7 + i]);
            let g = hermite(&basis, gp0[i], gv0[i], gp1[i], gv1[i]);
            let d = p - g;
            let root = (d * d + SMOOTHING * SMOOTHING).sqrt();
            *reward -= root - SMOOTHING;
            let dpsi = d / root;
            if !clamped {
                let pdot = hermite(&slope, x0[i], x0[7 + i], x1[i], x1[7 + i]) / dt;
                let gdot = hermite(&slope, gp0[i], gv0[i], gp1[i], gv1[i]) / dt;
                d_time -= dpsi * (pdot - gdot);
            }
            grad_states[k][i] -= dpsi * basis[0];
            grad_states[k][7 + i] -= dpsi * basis[1] * dt;
            grad_states[k + 1][i] -= dpsi * basis[2];
            grad_states[k + 1][7 + i] -= dpsi * basis[3] * dt;
        }
    }
    d_time
}

/// The smooth reward as a [`GradientOracle`] at one start: `z = (t_1, …, t_m)`, one traversal
/// time per gate ahead, or `z = (t_1, …, t_m, α)`. Each point is one MPC solve, warm-started
/// from the nearest point solved so far (cold for the first batch), and one adjoint solve for
/// its gradient. Results depend only on the points and the order of the calls, never on the
/// thread count.
pub struct MpcGradientOracle {
    mpc: TrackMpc,
    settings: SolverSettings,
    quad: State,
    gates: Vec<GateState>,
    first: usize,
    /// The traversal times in `z` (the gates the MPC weighs).
    times: usize,
    /// Bounds of α when it is the last coordinate.
    alpha_bounds: Option<(f64, f64)>,
    solved: Mutex<Vec<(Vec<f64>, Iterate<10, 4>)>>,
    /// MPC and solver workspaces, reused across points and calls.
    workspaces: Mutex<Vec<(TrackMpc, Solver<10, 4>)>>,
    solves: AtomicUsize,
    failures: AtomicUsize,
    statuses: std::sync::Mutex<crate::solver::StatusCounts>,
    recovered: AtomicUsize,
    iterations: AtomicUsize,
}

impl MpcGradientOracle {
    /// The oracle from `(quad, gates)` with gates `first..` ahead; with `alpha_bounds` the
    /// decision ends with α.
    pub fn new(
        mpc: &TrackMpc,
        settings: SolverSettings,
        quad: State,
        gates: &[GateState],
        first: usize,
        alpha_bounds: Option<(f64, f64)>,
    ) -> Self {
        Self {
            times: mpc.decision_dim(first),
            mpc: mpc.clone(),
            settings,
            quad,
            gates: gates.to_vec(),
            first,
            alpha_bounds,
            solved: Mutex::new(Vec::new()),
            workspaces: Mutex::new(Vec::new()),
            solves: AtomicUsize::new(0),
            failures: AtomicUsize::new(0),
            statuses: std::sync::Mutex::new(crate::solver::StatusCounts::default()),
            recovered: AtomicUsize::new(0),
            iterations: AtomicUsize::new(0),
        }
    }

    /// MPC solves run so far (one per point).
    pub fn solves(&self) -> usize {
        self.solves.load(Ordering::Relaxed)
    }

    /// Solves that did not converge and converged restarted cold with the default settings.
    pub fn recovered(&self) -> usize {
        self.recovered.load(Ordering::Relaxed)
    }

    /// The solves by how they ended (an error counts as `non_finite`).
    pub fn statuses(&self) -> crate::solver::StatusCounts {
        self.statuses.lock().map(|c| *c).unwrap_or_default()
    }

    /// Solves that did not converge (a sensitivity needs a converged solve).
    pub fn failures(&self) -> usize {
        self.failures.load(Ordering::Relaxed)
    }

    /// Newton iterations of all solves.
    pub fn iterations(&self) -> usize {
        self.iterations.load(Ordering::Relaxed)
    }

    /// Moves the oracle to a new problem, the MPC `mpc` (the controller's of this step, with
    /// any estimates it holds) at `(quad, gates)` with gates `first..` ahead, keeping its
    /// solver workspaces and its counts: the points solved so far are forgotten.
    pub fn set_problem(&mut self, mpc: &TrackMpc, quad: State, gates: &[GateState], first: usize) {
        self.mpc.clone_from(mpc);
        (self.quad, self.first) = (quad, first);
        self.gates.clear();
        self.gates.extend_from_slice(gates);
        self.times = self.mpc.decision_dim(first);
        if let Ok(s) = self.solved.get_mut() {
            s.clear();
        }
        if let Ok(w) = self.workspaces.get_mut() {
            for (pooled, _) in w.iter_mut() {
                pooled.clone_from(mpc);
            }
        }
    }

    /// Seeds the warm starts (e.g. with the plan of the previous control step).
    pub fn seed_warm_start(&self, z: Vec<f64>, iterate: Iterate<10, 4>) {
        if let Ok(mut s) = self.solved.lock() {
            s.clear();
            s.push((z, iterate));
        }
    }

    /// The solved point nearest to `z` (its decision vector and iterate).
    pub fn nearest_solution(&self, z: &[f64]) -> Option<(Vec<f64>, Iterate<10, 4>)> {
        let s = self.solved.lock().ok()?;
        s.iter()
            .min_by(|a, b| distance(&a.0, z).total_cmp(&distance(&b.0, z)))
            .cloned()
    }

    /// One point: solve, smooth reward, gradient by the adjoint.
    fn evaluate_one(
        &self,
        z: &[f64],
        guess: Option<&Iterate<10, 4>>,
    ) -> Option<((f64, Vec<f64>), Iterate<10, 4>)> {
        // A workspace from the pool: a solve's result does not depend on its history (a warm
        // start overwrites the iterate, a cold start re-initialises it).
        let pooled = self.workspaces.lock().ok().and_then(|mut w| w.pop());
        let (mut mpc, mut solver) = match pooled {
            Some(w) => w,
            None => (
                self.mpc.clone(),
                self.mpc.solver(self.settings.clone()).ok()?,
            ),
        };
        let out = self.solve_and_differentiate(&mut mpc, &mut solver, z, guess);
        if let Ok(mut w) = self.workspaces.lock() {
            w.push((mpc, solver));
        }
        out
    }

    fn solve_and_differentiate(
        &self,
        mpc: &mut TrackMpc,
        solver: &mut Solver<10, 4>,
        z: &[f64],
        guess: Option<&Iterate<10, 4>>,
    ) -> Option<((f64, Vec<f64>), Iterate<10, 4>)> {
        let start = match guess {
            Some(it) => {
                solver.set_iterate(it);
                Start::Warm
            }
            None => Start::Cold,
        };
        let weighting = super::search::decision_weighting(mpc, z, self.times, self.alpha_bounds);
        let converged = crate::solver::SolveStatus::Converged;
        let (quad, gates, first) = (&self.quad, &self.gates, self.first);
        let report = mpc.solve(solver, quad, gates, first, weighting, start);
        self.solves.fetch_add(1, Ordering::Relaxed);
        let mut status = report
            .as_ref()
            .map_or(crate::solver::SolveStatus::NonFinite, |r| r.status);
        if let Ok(r) = &report {
            self.iterations.fetch_add(r.iterations, Ordering::Relaxed);
        }
        // As Algorithm 1's oracle does: a failed solve is retried once, cold, with the default
        // settings, on a solver of its own (the rare path).
        let mut fresh = None;
        if status != converged && report.is_ok() {
            if let Some((s, again)) = mpc.solve_cold_default(quad, gates, first, weighting) {
                self.solves.fetch_add(1, Ordering::Relaxed);
                if let Ok(r) = &again {
                    self.iterations.fetch_add(r.iterations, Ordering::Relaxed);
                    if r.status == converged {
                        self.recovered.fetch_add(1, Ordering::Relaxed);
                        status = converged;
                        fresh = Some(s);
                    }
                }
            }
        }
        if let Ok(mut counts) = self.statuses.lock() {
            counts.add(status);
        }
        if status != converged {
            self.failures.fetch_add(1, Ordering::Relaxed);
            return None;
        }
        let solver = fresh.as_mut().unwrap_or(solver);
        let h = mpc.config().horizon;
        let mut grad_states = vec![State::zeros(); h + 1];
        let times = &z[..self.times];
        let (reward, d_times) = smooth_reward(mpc, solver.states(), times, &mut grad_states);
        let grad_inputs = vec![nalgebra::SVector::<f64, 4>::zeros(); h];
        let mut adjoint = Adjoint::zeros(h);
        let mut dp = ProblemDerivative::zeros(h);
        let ocp = mpc.ocp();
        solver
            .adjoint(ocp, &grad_states, &grad_inputs, &mut adjoint)
            .ok()?;
        let mut gradient = Vec::with_capacity(z.len());
        let mut through = |p: MpcParameter| -> Option<f64> {
            mpc.problem_derivative(p, weighting, &mut dp).ok()?;
            solver.adjoint_derivative(ocp, &adjoint, &dp).ok()
        };
        for (i, d_time) in d_times.iter().enumerate() {
            gradient.push(d_time + through(MpcParameter::TraversalTime(i))?);
        }
        // A time past the gates weighed moves nothing.
        gradient.resize(self.times, 0.0);
        if self.alpha_bounds.is_some() {
            gradient.push(through(MpcParameter::Alpha)?);
        }
        Some(((reward, gradient), solver.iterate()?))
    }
}

impl GradientOracle for MpcGradientOracle {
    fn dim(&self) -> usize {
        self.times + usize::from(self.alpha_bounds.is_some())
    }

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        super::search::decision_bounds(&self.mpc, self.times, self.alpha_bounds)
    }

    fn evaluate(&self, points: &[Vec<f64>]) -> Vec<Option<(f64, Vec<f64>)>> {
        // Taken, not copied (the list grows through the search); put back with the new points.
        let mut solved = self
            .solved
            .lock()
            .map(|mut s| std::mem::take(&mut *s))
            .unwrap_or_default();
        let nearest = |z: &[f64]| {
            solved
                .iter()
                .min_by(|a, b| distance(&a.0, z).total_cmp(&distance(&b.0, z)))
                .map(|s| &s.1)
        };
        let results: Vec<_> = points
            .par_iter()
            .map(|z| self.evaluate_one(z, nearest(z)))
            .collect();
        let mut values = Vec::with_capacity(points.len());
        for (z, r) in points.iter().zip(results) {
            values.push(r.map(|(value, it)| {
                solved.push((z.clone(), it));
                value
            }));
        }
        if let Ok(mut s) = self.solved.lock() {
            *s = solved;
        }
        values
    }
}

/// Evaluations of a warm-started gradient search (one control step from the last decision).
pub const WARM_GRADIENT_EVALUATIONS: usize = 6;

/// Evaluations per start of a cold gradient track search.
pub const COLD_GRADIENT_EVALUATIONS: usize = 8;

/// The gradient track search at one start: projected gradient ascent of the smooth reward from
/// each of `settings`' starts around the heuristic's times `heuristic` (at most `evaluations`
/// each, the first step at most `settings.initial_std`); the best point of all wins, and the
/// records are every start's in turn. Past the several maxima of the reward in more than one
/// dimension as [`super::search::track_search`] is. With `alpha` (an oracle with α bounds)
/// every start ends with α at that value.
pub fn track_gradient_search(
    oracle: &MpcGradientOracle,
    settings: &super::TrackSearchSettings,
    heuristic: &[f64],
    evaluations: usize,
    alpha: Option<f64>,
) -> Result<GradientResult, GradientError> {
    settings
        .validate()
        .map_err(|e| GradientError::Settings(e.to_string()))?;
    let times = oracle.dim() - usize::from(alpha.is_some());
    let mut h = heuristic.to_vec();
    h.resize(times, h.last().copied().unwrap_or(1.0));
    let mut best: Option<GradientResult> = None;
    let mut records = Vec::new();
    let mut last_error = None;
    for mut from in settings.starts(&h) {
        from.extend(alpha);
        let run = GradientSettings {
            starts: 1,
            max_evaluations: evaluations.max(1),
            initial: from[1..].to_vec(),
            from: Some(from),
            first_step: Some(settings.initial_std),
            ..GradientSettings::default()
        };
        match gradient_search(oracle, &run) {
            Ok(r) => {
                records.extend(r.records.iter().cloned());
                if best.as_ref().is_none_or(|b| r.reward > b.reward) {
                    best = Some(r);
                }
            }
            Err(e) => last_error = Some(e),
        }
    }
    match best {
        Some(b) => Ok(GradientResult { records, ..b }),
        None => Err(last_error.unwrap_or(GradientError::AllFailed)),
    }
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::track::{track_reward, TrackWeighting};
    use crate::task::{Case, MpcConfig, RewardKind};

    #[test]
    fn smooth_reward_matches_the_paper_reward_on_nodes_and_its_derivatives_differences() {
        let case = Case::fixed_start();
        let mut mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let mut solver = mpc.solver(SolverSettings::default()).unwrap();
        let high = TrackWeighting::High {
            traversal_times: &[1.2],
            alpha: mpc.config().alpha,
        };
        mpc.solve(&mut solver, &case.quad, &[case.gate], 0, high, Start::Cold)
            .unwrap();
        let x = solver.states().to_vec();
        let mut g = vec![State::zeros(); 51];
        // On a node, with differences far above ε, the two rewards nearly agree.
        let (r, _) = smooth_reward(&mpc, &x, &[1.2], &mut g);
        let paper = track_reward(&mpc, &x, &[1.2 + 1e-12], RewardKind::Paper);
        assert!((r - paper).abs() < 30.0 * SMOOTHING, "{r} vs {paper}");
        // ∂R/∂t and ∂R/∂x against central differences.
        let (t, eps) = (1.213, 1e-6);
        let dt = smooth_reward(&mpc, &x, &[t], &mut g).1[0];
        let mut scratch = g.clone();
        let fd = (smooth_reward(&mpc, &x, &[t + eps], &mut scratch).0
            - smooth_reward(&mpc, &x, &[t - eps], &mut scratch).0)
            / (2.0 * eps);
        assert!((fd - dt).abs() < 1e-6 * dt.abs().max(1.0), "{fd} vs {dt}");
        smooth_reward(&mpc, &x, &[t], &mut g);
        for (k, i) in [(25, 1), (30, 2), (31, 8), (34, 0), (26, 9)] {
            let mut xp = x.clone();
            xp[k][i] += eps;
            let mut xm = x.clone();
            xm[k][i] -= eps;
            let fd = (smooth_reward(&mpc, &xp, &[t], &mut scratch).0
                - smooth_reward(&mpc, &xm, &[t], &mut scratch).0)
                / (2.0 * eps);
            assert!(
                (fd - g[k][i]).abs() < 1e-6,
                "x[{k}][{i}]: {fd} vs {}",
                g[k][i]
            );
        }
    }

    #[test]
    fn the_oracle_gradient_is_the_derivative_of_the_reward_of_resolves() {
        let case = Case::fixed_start();
        let mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let tight = SolverSettings::default()
            .with_tolerance(1e-10)
            .with_acceptable_tolerance(1e-10)
            .with_max_iterations(300);
        let oracle =
            |alpha| MpcGradientOracle::new(&mpc, tight.clone(), case.quad, &[case.gate], 0, alpha);
        let z = vec![1.21, 11.0];
        let o = oracle(Some((1.0, 50.0)));
        let (_, grad) = o
            .evaluate(std::slice::from_ref(&z))
            .pop()
            .flatten()
            .unwrap();
        for (i, h) in [(0, 1e-5), (1, 1e-4)] {
            let value = |dz: f64| {
                let mut p = z.clone();
                p[i] += dz;
                oracle(Some((1.0, 50.0)))
                    .evaluate(&[p])
                    .pop()
                    .flatten()
                    .unwrap()
                    .0
            };
            let fd = (value(h) - value(-h)) / (2.0 * h);
            assert!(
                (fd - grad[i]).abs() < 1e-4 * grad[i].abs().max(1.0),
                "{i}: {fd} vs {}",
                grad[i]
            );
        }
        assert_eq!(o.solves(), 1);
    }
}
