//! Primal-dual interior-point iteration (in the spirit of IPOPT and fatrop) on the
//! multiple-shooting OCP, Newton steps by Riccati recursion.
//!
//! * Exact Hessian of the Lagrangian (the model supplies `∇²(λᵀF)`), plus the barrier's
//!   primal-dual diagonal; inertia correction by a uniform `δ I` until every `R̄_k` of the
//!   recursion is positive definite (IPOPT's rules for raising and lowering `δ`).
//! * Monotone (Fiacco–McCormick) barrier update, fraction-to-boundary rule.
//! * Line search on the ℓ₁ merit `φ = J − μ Σ ln s + ν Σ ‖c_k‖₁` with a penalty update that keeps
//!   the step a descent direction, and a second-order correction against the Maratos effect
//!   (in [`line_search`]).
//!
//! The solver's state is in named parts (the layout of acados' memory structs): the iterate and
//! the trial point (both [`Iterate`]), the model's [`Linearization`] at the iterate, the
//! [`RiccatiWorkspace`] of the Newton subproblem, the step and the saved step (both
//! [`Direction`]) and Mehrotra's corrector terms ([`BoundSteps`]).

mod line_search;
mod profiler;
mod sensitivity;
#[cfg(test)]
mod tests;

pub use sensitivity::{
    Adjoint, ProblemDerivative, SensitivityError, SensitivityInfo, SolutionDerivative,
};

use super::bounds::{self, BoundMultipliers};
use super::iterate::Iterate;
use super::riccati::{QpInterval, QpNode};
use super::workspace::{BoundSteps, Direction, Linearization, RiccatiWorkspace};
use super::{KktResiduals, SolveError, SolveReport, SolveStatus, SolverSettings, Start, Timing};
use crate::model::DiscreteModel;
use crate::ocp::Ocp;
use crate::simd::{kernels, wide};
use nalgebra::{SMatrix, SVector};
use profiler::{Part, Profiler};
use std::time::{Duration, Instant};

/// Scale of IPOPT's stationarity scaling `s_d`.
const S_MAX: f64 = 100.0;

/// The barrier parameter `μ` and the fraction-to-boundary parameter `τ = max(τ_min, 1 − μ)`
/// tied to it.
#[derive(Clone, Copy, Debug)]
struct Barrier {
    mu: f64,
    tau: f64,
}

impl Barrier {
    fn new(mu: f64, tau_min: f64) -> Self {
        Self {
            mu,
            tau: tau_min.max(1.0 - mu),
        }
    }
}

/// Step lengths of an accepted line search.
#[derive(Clone, Copy, Debug)]
struct StepLengths {
    /// Primal step (and the step of the dynamics multipliers).
    alpha: f64,
    /// Step of the bound multipliers.
    alpha_z: f64,
    /// Largest primal step by the fraction-to-boundary rule (for the trace).
    alpha_max: f64,
}

/// The interior-point solver: settings, workspace and the current primal-dual iterate.
///
/// Create once per horizon and reuse: solves do not allocate (buffers are resized only when the
/// horizon changes), and the iterate left by a solve is the warm start of the next.
#[derive(Clone, Debug)]
pub struct Solver<const NX: usize, const NU: usize> {
    settings: SolverSettings,
    horizon: usize,
    /// Whether `iterate` holds a point to warm-start from.
    has_iterate: bool,
    /// The current primal-dual iterate.
    iterate: Iterate<NX, NU>,
    /// The line search's trial point (its primal part; the multipliers are stepped in place
    /// when it is accepted).
    trial: Iterate<NX, NU>,
    /// Dynamics defects `F(x_k, u_k) − x_{k+1}` at the trial point (the second-order
    /// correction folds them into the linearised dynamics).
    trial_defects: Vec<SVector<f64, NX>>,
    /// The objective `J` at the last trial point whose merit was evaluated.
    trial_objective: f64,
    /// `ln Π s` of the input and the state bounds per interval at that trial point (see
    /// [`bounds::log_slacks`]; only for groups with a finite bound).
    trial_logs: Vec<[f64; 2]>,
    /// The objective at the iterate when a solve's line search already evaluated it (the
    /// accepted trial point's): the next iteration's merit reuses it, and `trial_logs`.
    /// `None` otherwise.
    iterate_objective: Option<f64>,
    /// The model's derivatives at the iterate.
    lin: Linearization<NX, NU>,
    /// The Newton subproblem and its factorisation.
    qp: RiccatiWorkspace<NX, NU>,
    /// The step being taken.
    step: Direction<NX, NU>,
    /// A copy of the step's Newton part: the predictor while the corrector is tried, then the
    /// line search's direction while a second-order correction is tried.
    saved: Direction<NX, NU>,
    /// Mehrotra's corrector terms `Δz Δs` (zero for a plain step).
    corrector: BoundSteps<NX, NU>,
    /// Barrier parameter of a successful real-time preparation.
    rti_mu: Option<f64>,
    /// Final barrier parameter of the last solve when it converged and the iterate (and the
    /// linearisation at it) is still that solution: sensitivities are available.
    solution_mu: Option<f64>,
    /// Whether `qp` holds the unregularised factorisation at that solution.
    sensitivity_ready: bool,
    /// The per-part clock of [`Solver::set_profiling`].
    prof: Profiler,
    /// The subproblem of [`Solver::newton_subproblem`] in its public form (empty until then).
    exported: (Vec<QpInterval<NX, NU>>, Vec<QpNode<NX>>),
}

impl<const NX: usize, const NU: usize> Solver<NX, NU> {
    /// A solver for problems of `horizon` intervals; the settings are validated here.
    pub fn new(settings: SolverSettings, horizon: usize) -> Result<Self, SolveError> {
        settings.validate()?;
        let mut s = Self {
            settings,
            horizon: 0,
            has_iterate: false,
            iterate: Iterate::zeros(0),
            trial: Iterate::zeros(0),
            trial_defects: Vec::new(),
            trial_objective: 0.0,
            trial_logs: Vec::new(),
            iterate_objective: None,
            lin: Linearization::new(0),
            qp: RiccatiWorkspace::new(0),
            step: Direction::new(0),
            saved: Direction::new(0),
            corrector: BoundSteps::new(0),
            rti_mu: None,
            solution_mu: None,
            sensitivity_ready: false,
            prof: Profiler::default(),
            exported: (Vec::new(), Vec::new()),
        };
        s.resize(horizon);
        Ok(s)
    }

    /// A solver sized for `ocp`'s horizon (the same as `Solver::new(settings, ocp.horizon())`).
    pub fn for_problem<M: DiscreteModel<NX, NU>>(
        settings: SolverSettings,
        ocp: &Ocp<M, NX, NU>,
    ) -> Result<Self, SolveError> {
        Self::new(settings, ocp.horizon())
    }

    /// The settings in force.
    pub fn settings(&self) -> &SolverSettings {
        &self.settings
    }

    /// Turns the per-part profile of [`SolveReport::profile`] on or off (default off: no
    /// clock is read for it). The iterates do not depend on it.
    pub fn set_profiling(&mut self, on: bool) {
        self.prof.on = on;
    }

    /// Whether the per-part profile is on ([`Solver::set_profiling`]).
    pub fn profiling(&self) -> bool {
        self.prof.on
    }

    /// Planned states `x_0 … x_H` of the current iterate.
    pub fn states(&self) -> &[SVector<f64, NX>] {
        &self.iterate.x
    }

    /// Planned inputs `u_0 … u_{H−1}` of the current iterate.
    pub fn inputs(&self) -> &[SVector<f64, NU>] {
        &self.iterate.u
    }

    /// Dynamics multipliers `λ_1 … λ_H` (index 0 unused), sign convention
    /// `L = J + Σ λ_{k+1}ᵀ (F(x_k, u_k) − x_{k+1}) − z_lᵀ(w − lo) − z_uᵀ(hi − w)`.
    pub fn multipliers(&self) -> &[SVector<f64, NX>] {
        &self.iterate.lam
    }

    /// Lower and upper input-bound multipliers of interval `k`.
    pub fn input_bound_multipliers(&self, k: usize) -> (SVector<f64, NU>, SVector<f64, NU>) {
        let [zl, zu] = self.iterate.z_input[k];
        (zl, zu)
    }

    /// Whether the solver holds an iterate to warm-start from.
    pub fn has_iterate(&self) -> bool {
        self.has_iterate
    }

    /// Forgets the iterate: the next [`Start::Warm`] solve starts cold.
    pub fn reset(&mut self) {
        self.forget_solution();
        self.has_iterate = false;
        self.rti_mu = None;
        self.qp.reset_regularization();
    }

    /// A copy of the current iterate (`None` if there is none).
    pub fn iterate(&self) -> Option<Iterate<NX, NU>> {
        self.has_iterate.then(|| self.iterate.clone())
    }

    /// Replaces the iterate (for a [`Start::Warm`] solve). Ignored if its horizon differs.
    pub fn set_iterate(&mut self, it: &Iterate<NX, NU>) {
        self.forget_solution();
        if !it.fits(self.horizon) {
            return;
        }
        self.iterate.copy_from(it);
        self.has_iterate = true;
        self.rti_mu = None;
    }

    /// Sets the iterate's trajectory (e.g. a guess from elsewhere); multipliers are reset.
    /// Solve from it with [`Start::Guess`] (the cold barrier settings, for a guess that is not
    /// near the solution) or [`Start::Warm`] (for a guess that is, e.g. a previous solution).
    /// Shorter slices hold their last entry to the end of the horizon; an empty slice leaves
    /// that part of the iterate as it was (zeros on a solver that has none), and two empty
    /// slices change nothing.
    pub fn set_guess(&mut self, x: &[SVector<f64, NX>], u: &[SVector<f64, NU>]) {
        if x.is_empty() && u.is_empty() {
            return;
        }
        self.forget_solution();
        let h = self.horizon;
        if !self.has_iterate {
            // Nothing to keep for an empty slice: zeros (x₀ is set by the solve).
            self.iterate = Iterate::zeros(h);
        }
        let it = &mut self.iterate;
        if let Some(last) = x.len().checked_sub(1) {
            for k in 0..=h {
                it.x[k] = x[k.min(last)];
            }
        }
        if let Some(last) = u.len().checked_sub(1) {
            for k in 0..h {
                it.u[k] = u[k.min(last)];
            }
        }
        for l in it.lam.iter_mut() {
            *l = SVector::zeros();
        }
        for b in it.z_input.iter_mut() {
            *b = bounds::zero();
        }
        for b in it.z_state.iter_mut() {
            *b = bounds::zero();
        }
        self.has_iterate = true;
        it.held_from = usize::MAX;
    }

    /// Shifts the iterate forward by `nodes` (a fraction of an interval allowed, e.g. 0.5 when
    /// the loop steps half an interval): every trajectory is linearly interpolated at
    /// `k + nodes`, and held at its last value past the horizon. Multipliers included.
    pub fn shift(&mut self, nodes: f64) {
        self.forget_solution();
        if !(self.has_iterate && nodes.is_finite() && nodes > 0.0) {
            return;
        }
        self.iterate.shift(nodes);
        self.rti_mu = None;
    }

    /// Sensitivities are no longer those of the iterate.
    fn forget_solution(&mut self) {
        self.solution_mu = None;
        self.sensitivity_ready = false;
    }

    fn resize(&mut self, h: usize) {
        self.forget_solution();
        if self.horizon == h {
            return;
        }
        self.horizon = h;
        self.has_iterate = false;
        self.iterate = Iterate::zeros(h);
        self.trial = Iterate::zeros(h);
        self.trial_defects = vec![SVector::zeros(); h];
        self.trial_logs = vec![[0.0; 2]; h];
        self.lin = Linearization::new(h);
        self.qp.resize(h);
        self.step = Direction::new(h);
        self.saved = Direction::new(h);
        self.corrector = BoundSteps::new(h);
    }

    /// Places the iterate for a solve; returns the initial barrier parameter.
    fn initialize<M: DiscreteModel<NX, NU>>(&mut self, ocp: &Ocp<M, NX, NU>, start: Start) -> f64 {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let h = self.horizon;
        let warm = start == Start::Warm && self.has_iterate;
        let mu = if warm {
            // Never below the final barrier parameter the tolerance asks for.
            self.settings
                .mu_init_warm
                .max(self.settings.final_barrier_parameter())
        } else {
            // Never below a final barrier parameter either (it is where the solve ends).
            self.settings
                .final_barrier
                .map_or(self.settings.mu_init, |mu| mu.max(self.settings.mu_init))
        };
        let it = &mut self.iterate;
        if warm {
            it.x[0] = *ocp.initial_state();
            if it.held_from <= h {
                // A held state past the horizon leaves a defect of half an interval's motion
                // (and a stationarity error from the terminal cost): roll the model forward
                // over the held nodes instead, and give the terminal node the multiplier its
                // stationarity asks for.
                let model = ocp.model();
                for k in it.held_from..=h {
                    it.x[k] = model.step(&it.x[k - 1], &it.u[k - 1]);
                }
                let [zl, zu] = &it.z_state[h];
                it.lam[h] = 2.0
                    * ocp.state_weights()[h].component_mul(&(it.x[h] - ocp.state_refs()[h]))
                    - zl
                    + zu;
                if let Some(cost) = ocp.cost() {
                    let d = &mut self.lin.cost[h];
                    cost.terminal_derivatives(&it.x[h], d);
                    it.lam[h] += d.gx;
                }
            }
            for k in 0..h {
                bounds::push_inside(&mut it.u[k], ulo, uhi);
                it.z_input[k].floor(&it.u[k], ulo, uhi, mu);
            }
            for k in 1..=h {
                bounds::push_inside(&mut it.x[k], xlo, xhi);
                it.z_state[k].floor(&it.x[k], xlo, xhi, mu);
            }
        } else {
            // A guess start keeps the primal trajectory it was given; a cold start places
            // every state at x_init and the inputs at their references. Both start the barrier
            // and the multipliers afresh.
            let guess = start == Start::Guess && self.has_iterate;
            let x0 = *ocp.initial_state();
            for k in 0..=h {
                if !guess || k == 0 {
                    it.x[k] = x0;
                }
                it.lam[k] = SVector::zeros();
            }
            for k in 1..=h {
                bounds::push_inside(&mut it.x[k], xlo, xhi);
                it.z_state[k].centre(&it.x[k], xlo, xhi, mu);
            }
            for k in 0..h {
                if !guess {
                    it.u[k] = ocp.input_refs()[k];
                }
                bounds::push_inside(&mut it.u[k], ulo, uhi);
                it.z_input[k].centre(&it.u[k], ulo, uhi, mu);
            }
        }
        it.held_from = usize::MAX;
        self.has_iterate = true;
        mu
    }

    /// Model derivatives at the iterate; returns false on a non-finite value.
    fn evaluate<M: DiscreteModel<NX, NU>>(&mut self, ocp: &Ocp<M, NX, NU>) -> bool {
        let model = ocp.model();
        let (it, lin, qp) = (&self.iterate, &mut self.lin, &mut self.qp);
        let mut finite = true;
        // Straight into the QP's stages: the sweeps read `A`, `B` where the model wrote them.
        qp.assembled = false;
        for k in 0..self.horizon {
            let der = &mut qp.intervals[k].der;
            lin.next[k] = model.linearize_second_order(&it.x[k], &it.u[k], &it.lam[k + 1], der);
            // One sum per stage: NaN and ±∞ propagate through it (so does an overflow, which is
            // as unusable), and a sum vectorises where per-entry tests do not.
            finite &= stage_sum(&lin.next[k], der).is_finite();
        }
        if let Some(cost) = ocp.cost() {
            let h = self.horizon;
            let mut sum = 0.0;
            for k in 0..h {
                let d = &mut lin.cost[k];
                sum += cost.stage_derivatives(k, &it.x[k], &it.u[k], d);
                sum += lane_sum(d.gx.as_slice()) + lane_sum(d.gu.as_slice());
                sum += lane_sum(d.hxx.as_slice())
                    + lane_sum(d.hxu.as_slice())
                    + lane_sum(d.huu.as_slice());
            }
            let d = &mut lin.cost[h];
            sum += cost.terminal_derivatives(&it.x[h], d);
            sum += lane_sum(d.gx.as_slice()) + lane_sum(d.hxx.as_slice());
            finite &= sum.is_finite();
        }
        finite
    }

    /// The scaled KKT error of the barrier problem for `mu`, given the residuals at μ = 0
    /// (only the complementarity changes with μ: one cheap pass over the bounds).
    #[inline(always)]
    fn barrier_error<M: DiscreteModel<NX, NU>>(
        &self,
        ocp: &Ocp<M, NX, NU>,
        mu: f64,
        base: &KktResiduals,
        s_c: f64,
    ) -> f64 {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let it = &self.iterate;
        let (bu, bx) = bounded(ocp);
        let mut compl: f64 = 0.0;
        for k in 0..self.horizon {
            if bu {
                compl = compl.max(it.z_input[k].complementarity(&it.u[k], ulo, uhi, mu).0);
            }
            if bx {
                compl = compl.max(
                    it.z_state[k + 1]
                        .complementarity(&it.x[k + 1], xlo, xhi, mu)
                        .0,
                );
            }
        }
        let e = base.stationarity_scaled.max(base.defects).max(compl / s_c);
        if e.is_nan() {
            f64::INFINITY
        } else {
            e
        }
    }

    /// KKT residuals at the iterate for barrier parameter `mu`, and the complementarity scale.
    #[inline(always)]
    fn kkt<M: DiscreteModel<NX, NU>>(&self, ocp: &Ocp<M, NX, NU>, mu: f64) -> (KktResiduals, f64) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let (it, lin, qp) = (&self.iterate, &self.lin, &self.qp);
        let h = self.horizon;
        let mut stat: f64 = 0.0;
        let mut defect: f64 = 0.0;
        let mut compl: f64 = 0.0;
        let mut lam_sum = 0.0;
        let mut z_sum = 0.0;
        // The general cost's derivatives at the iterate are those `evaluate` left in `lin`.
        let general = ocp.cost().is_some();
        // An unbounded group adds (0, 0) to the complementarity's maximum and sum: skipped.
        let (bu, bx) = bounded(ocp);
        // One pass over the stages (interval k and node k read the same derivatives); the
        // maxima do not depend on the order, and `Σ|λ|` is summed in node order as before.
        for k in 0..h {
            let e = it.u[k] - ocp.input_refs()[k];
            let zb = &it.z_input[k];
            // Bᵀλ and Aᵀλ by the unrolled kernel: nalgebra's `tr_mul`, bit for bit.
            let lam_next = &it.lam[k + 1].data.0[0];
            let mut g = 2.0 * ocp.input_weights()[k].component_mul(&e)
                + SVector::from(kernels::tr_mul_vec(&qp.intervals[k].der.b.data.0, lam_next))
                - zb[0]
                + zb[1];
            if general {
                g += lin.cost[k].gu;
            }
            stat = stat.max(g.amax());
            defect = defect.max((lin.next[k] - it.x[k + 1]).amax());
            if bu {
                let (c, s) = zb.complementarity(&it.u[k], ulo, uhi, mu);
                compl = compl.max(c);
                z_sum += s;
            }
            if k > 0 {
                let (g, l) = self.node_stationarity(ocp, k);
                stat = stat.max(g);
                lam_sum += l;
            }
        }
        let (g, l) = self.node_stationarity(ocp, h);
        stat = stat.max(g);
        lam_sum += l;
        // The states' multipliers after the inputs' in `Σ z`, as before.
        if bx {
            for k in 1..=h {
                let (c, s) = it.z_state[k].complementarity(&it.x[k], xlo, xhi, mu);
                compl = compl.max(c);
                z_sum += s;
            }
        }
        let n_bounds = h * bounds::count(ulo, uhi) + h * bounds::count(xlo, xhi);
        let m = h * NX;
        let s_d = (S_MAX.max((lam_sum + z_sum) / (m + n_bounds) as f64)) / S_MAX;
        let s_c = if n_bounds > 0 {
            (S_MAX.max(z_sum / n_bounds as f64)) / S_MAX
        } else {
            1.0
        };
        let scaled = (stat / s_d).max(defect).max(compl / s_c);
        (
            KktResiduals {
                stationarity: stat,
                defects: defect,
                complementarity: compl,
                stationarity_scaled: stat / s_d,
                scaled_error: if scaled.is_nan() {
                    f64::INFINITY
                } else {
                    scaled
                },
            },
            s_c,
        )
    }

    /// Node `k`'s stationarity residual (∞-norm) and `Σ|λ_k|`, for [`Solver::kkt`].
    #[inline(always)]
    fn node_stationarity<M: DiscreteModel<NX, NU>>(
        &self,
        ocp: &Ocp<M, NX, NU>,
        k: usize,
    ) -> (f64, f64) {
        let (it, lin, qp) = (&self.iterate, &self.lin, &self.qp);
        let e = it.x[k] - ocp.state_refs()[k];
        let zb = &it.z_state[k];
        let mut g = 2.0 * ocp.state_weights()[k].component_mul(&e) - it.lam[k] - zb[0] + zb[1];
        if k < self.horizon {
            let lam_next = &it.lam[k + 1].data.0[0];
            g += SVector::from(kernels::tr_mul_vec(&qp.intervals[k].der.a.data.0, lam_next));
        }
        if ocp.cost().is_some() {
            g += lin.cost[k].gx;
        }
        (g.amax(), it.lam[k].abs().sum())
    }

    /// Convergence and the limits: the status to stop with, if any, for the scaled KKT error
    /// `err` after `iterations` iterations.
    fn stop_status(&self, err: f64, iterations: usize, t_start: Instant) -> Option<SolveStatus> {
        let s = &self.settings;
        if err <= s.tolerance {
            return Some(SolveStatus::Converged);
        }
        if iterations >= s.max_iterations {
            return Some(limit_status(err, s, SolveStatus::MaxIterations));
        }
        if let Some(budget) = s.time_budget {
            if t_start.elapsed() >= budget {
                return Some(limit_status(err, s, SolveStatus::TimeLimit));
            }
        }
        None
    }

    /// Monotone barrier update: leaves a barrier problem once it is solved well enough
    /// (possibly several in one go), down to the final barrier parameter (`tolerance / 10`,
    /// or [`SolverSettings::final_barrier`]).
    #[inline(always)]
    fn update_barrier<M: DiscreteModel<NX, NU>>(
        &self,
        ocp: &Ocp<M, NX, NU>,
        barrier: &mut Barrier,
        err0: &KktResiduals,
        s_c: f64,
    ) {
        let s = &self.settings;
        let mu_min = s.final_barrier_parameter();
        loop {
            let mu = barrier.mu;
            let err_mu = self.barrier_error(ocp, mu, err0, s_c);
            if mu <= mu_min || err_mu > s.kappa_epsilon * mu {
                break;
            }
            *barrier = Barrier::new(
                mu_min.max((s.kappa_mu * mu).min(mu.powf(s.theta_mu))),
                s.tau_min,
            );
        }
    }

    /// Fills the QP data (Hessian blocks with barrier diagonal, gradients, linearised dynamics)
    /// from the derivatives in the stages, in place: `R_k` in `der.huu`, `Q_k` in `der.hxx`
    /// ([`QpStage`](super::workspace::QpStage)), the same sums in the same order as a copy
    /// would take. Once per evaluation of the model (a second call re-evaluates it first).
    #[inline(always)]
    fn build_qp<M: DiscreteModel<NX, NU>>(&mut self, ocp: &Ocp<M, NX, NU>, mu: f64) {
        if self.qp.assembled {
            debug_assert!(false, "the QP is assembled once per evaluation");
            self.evaluate(ocp);
        }
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let (it, lin, qp) = (&self.iterate, &self.lin, &mut self.qp);
        qp.assembled = true;
        let h = self.horizon;
        let general = ocp.cost().is_some();
        // An unbounded group's barrier terms are exact zeros (still added: the same bits).
        let (bu, bx) = bounded(ocp);
        // One pass: node k reads interval k's derivatives (its `hxx`) while they are in cache.
        for k in 0..=h {
            if k < h {
                let st = &mut qp.intervals[k];
                let wu = &ocp.input_weights()[k];
                let (sigma, bgrad) = if bu {
                    it.z_input[k].barrier(&it.u[k], ulo, uhi, mu)
                } else {
                    (SVector::zeros(), SVector::zeros())
                };
                st.d = lin.next[k] - it.x[k + 1];
                let r_mat = &mut st.der.huu;
                for i in 0..NU {
                    r_mat[(i, i)] += 2.0 * wu[i] + sigma[i];
                }
                st.s_mat = st.der.hxu.transpose();
                st.r_vec = 2.0 * wu.component_mul(&(it.u[k] - ocp.input_refs()[k])) + bgrad;
                if general {
                    let c = &lin.cost[k];
                    st.der.huu += c.huu;
                    st.r_vec += c.gu;
                    // At k = 0 too: the sensitivity to x₀ moves dx₀ through this cross term.
                    st.s_mat += c.hxu.transpose();
                }
            }
            if k > 0 {
                let wx = &ocp.state_weights()[k];
                let (sigma, bgrad) = if bx {
                    it.z_state[k].barrier(&it.x[k], xlo, xhi, mu)
                } else {
                    (SVector::zeros(), SVector::zeros())
                };
                // Q_k in interval k's `hxx`; the terminal node's in the node.
                let q_mat = if k < h {
                    &mut qp.intervals[k].der.hxx
                } else {
                    let q = &mut qp.nodes[h].q_mat;
                    *q = SMatrix::zeros();
                    q
                };
                for i in 0..NX {
                    q_mat[(i, i)] += 2.0 * wx[i] + sigma[i];
                }
                if general {
                    *q_mat += lin.cost[k].hxx;
                }
                let node = &mut qp.nodes[k];
                node.q_vec = 2.0 * wx.component_mul(&(it.x[k] - ocp.state_refs()[k])) + bgrad;
                if general {
                    node.q_vec += lin.cost[k].gx;
                }
            }
        }
    }

    /// The Newton step at the iterate for barrier parameter `mu`: builds the subproblem,
    /// factorises it with inertia correction and solves it into `step` (Newton part). Returns
    /// the regularisation used; `None` when no regularisation gives the right inertia.
    fn newton_step<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        mu: f64,
    ) -> Option<f64> {
        let t = self.prof.start();
        wide(
            #[inline(always)]
            || self.build_qp(ocp, mu),
        );
        let t = self.prof.lap(Part::Assembly, t);
        let delta = self.qp.factorize(
            self.settings.regularization_init,
            self.settings.regularization_max,
        );
        let t = self.prof.lap(Part::Factorization, t);
        let delta = delta?;
        self.qp.solve(&SVector::zeros(), &mut self.step);
        self.prof.add(Part::Solve, t);
        Some(delta)
    }

    /// Largest primal step by the fraction-to-boundary rule, for the step in `step`.
    #[inline(always)]
    fn max_primal<M: DiscreteModel<NX, NU>>(&self, ocp: &Ocp<M, NX, NU>, tau: f64) -> f64 {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let (it, step) = (&self.iterate, &self.step);
        let (bu, bx) = bounded(ocp);
        let mut a = 1.0;
        for k in 0..self.horizon {
            if bu {
                a = bounds::max_primal_step(&it.u[k], &step.du[k], ulo, uhi, tau, a);
            }
            if bx {
                a = bounds::max_primal_step(&it.x[k + 1], &step.dx[k + 1], xlo, xhi, tau, a);
            }
        }
        a
    }

    /// Multiplier steps for the primal step in `step` (with the corrector terms in force);
    /// returns the largest dual step.
    #[inline(always)]
    fn dual_steps<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        mu: f64,
        tau: f64,
    ) -> f64 {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let (it, step, corr) = (&self.iterate, &mut self.step, &self.corrector);
        // An unbounded group's steps are not written: every reader skips the group too.
        let (bu, bx) = bounded(ocp);
        let mut a = 1.0;
        for k in 0..self.horizon {
            if bu {
                let z = &it.z_input[k];
                step.dz.input[k] = z.step(&it.u[k], &step.du[k], ulo, uhi, mu, &corr.input[k]);
                a = z.max_dual_step(&step.dz.input[k], tau, a);
            }
            if bx {
                let z = &it.z_state[k + 1];
                step.dz.state[k + 1] = z.step(
                    &it.x[k + 1],
                    &step.dx[k + 1],
                    xlo,
                    xhi,
                    mu,
                    &corr.state[k + 1],
                );
                a = z.max_dual_step(&step.dz.state[k + 1], tau, a);
            }
        }
        a
    }

    /// Mehrotra's predictor-corrector: from the predictor in `step`, computes its multiplier
    /// steps, keeps it in `saved` and replaces `step` by the corrected step (back to the
    /// predictor, corrector cleared, if the corrected step is not finite).
    #[inline(always)]
    fn predict_correct<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        barrier: Barrier,
    ) {
        self.dual_steps(ocp, barrier.mu, barrier.tau);
        // The predictor moves to `saved` (a swap: the corrected solve rewrites every entry of
        // `step` that is read); its multiplier steps stay in `step` for the corrector terms.
        self.saved.swap_newton(&mut self.step);
        self.apply_corrector(ocp);
        if !self.step.is_finite() {
            self.step.copy_newton_from(&self.saved);
            self.corrector.clear(bounded(ocp));
        }
    }

    /// Mehrotra's corrector: from the predictor step in `saved` (with its multiplier steps in
    /// `step`), solve into `step` with the complementarity target `μ − Δz Δs` using the same
    /// factorisation. The
    /// QP's gradient vectors are restored afterwards (the merit function uses the true barrier
    /// gradient).
    #[inline(always)]
    fn apply_corrector<M: DiscreteModel<NX, NU>>(&mut self, ocp: &Ocp<M, NX, NU>) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let (it, step, pred, qp, corr) = (
            &self.iterate,
            &mut self.step,
            &self.saved,
            &mut self.qp,
            &mut self.corrector,
        );
        qp.save_gradients();
        // An unbounded group's terms are zeros (left cleared), and adding +0 to a gradient
        // changes nothing: `build_qp`'s sums never leave a −0 in it.
        let (bu, bx) = bounded(ocp);
        for k in 0..self.horizon {
            if bu {
                let (c, g) = bounds::corrector(&it.u[k], &pred.du[k], &step.dz.input[k], ulo, uhi);
                corr.input[k] = c;
                qp.intervals[k].r_vec += g;
            }
            if bx {
                let (c, g) = bounds::corrector(
                    &it.x[k + 1],
                    &pred.dx[k + 1],
                    &step.dz.state[k + 1],
                    xlo,
                    xhi,
                );
                corr.state[k + 1] = c;
                qp.nodes[k + 1].q_vec += g;
            }
        }
        let t = self.prof.start();
        qp.refactor_vectors();
        qp.solve(&SVector::zeros(), step);
        self.prof.add(Part::Solve, t);
        qp.restore_gradients();
    }

    /// Accepts the trial point (set from `step` with primal step `alpha`) as the iterate: the
    /// dynamics multipliers step by `alpha` too, the bound multipliers by `alpha_z`.
    #[inline(always)]
    fn accept<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        alpha: f64,
        alpha_z: f64,
        mu: f64,
    ) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let (it, trial, step) = (&mut self.iterate, &mut self.trial, &self.step);
        let h = self.horizon;
        // Swap the primal trajectories only (every trial point rewrites all of them); the
        // multipliers are updated in place, so the trial's multiplier buffers stay out of the
        // working set.
        std::mem::swap(&mut it.x, &mut trial.x);
        std::mem::swap(&mut it.u, &mut trial.u);
        for k in 1..=h {
            let l = it.lam[k];
            it.lam[k] = l + (step.lam[k] - l) * alpha;
        }
        let (bu, bx) = bounded(ocp);
        for k in 0..h {
            if bu {
                it.z_input[k].update(&step.dz.input[k], alpha_z, &it.u[k], ulo, uhi, mu);
            }
            if bx {
                let (dz, x) = (&step.dz.state[k + 1], &it.x[k + 1]);
                it.z_state[k + 1].update(dz, alpha_z, x, xlo, xhi, mu);
            }
        }
    }

    /// Prints one iteration's line (settings' `verbose`).
    fn trace(
        &self,
        iteration: usize,
        err0: &KktResiduals,
        mu: f64,
        steps: &StepLengths,
        delta: f64,
        nu: f64,
    ) {
        let StepLengths {
            alpha,
            alpha_z,
            alpha_max,
        } = *steps;
        eprintln!(
            "iter {iteration:3}  err {:.2e} (stat {:.1e} defect {:.1e} compl {:.1e})  mu {mu:.1e}  alpha {alpha:.3e} (max {alpha_max:.3e})  alpha_z {alpha_z:.3e}  delta {delta:.1e}  nu {nu:.1e}",
            err0.scaled_error, err0.stationarity, err0.defects, err0.complementarity
        );
    }

    /// Solves the OCP. Bad problem data is an error; every other outcome is a status.
    pub fn solve<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        start: Start,
    ) -> Result<SolveReport, SolveError> {
        ocp.validate()?;
        self.forget_solution();
        let t_start = Instant::now();
        self.prof.reset();
        self.iterate_objective = None;
        self.resize(ocp.horizon());
        let mut timing = Timing::default();
        let mut barrier = Barrier::new(self.initialize(ocp, start), self.settings.tau_min);
        self.rti_mu = None;
        self.qp.reset_regularization();
        // ℓ₁ penalty of the merit function, raised by the line search as needed.
        let mut nu: f64 = 0.0;
        let mut max_reg: f64 = 0.0;
        let mut iterations = 0;
        // The residuals at μ = 0 of the iterate as it is, when the loop computed them.
        let mut kkt_here = None;
        let status = loop {
            let t = self.prof.start();
            let finite = timed(&mut timing.derivatives, || self.evaluate(ocp));
            let t = self.prof.lap(Part::Derivatives, t);
            if !finite {
                break SolveStatus::NonFinite;
            }
            let (err0, s_c) = wide(
                #[inline(always)]
                || self.kkt(ocp, 0.0),
            );
            kkt_here = Some(err0);
            // With a final barrier parameter the barrier problem's KKT conditions are the
            // target (its complementarity is z·s = μ, not 0).
            let err_stop = match self.settings.final_barrier {
                Some(mu) => self.barrier_error(ocp, mu, &err0, s_c),
                None => err0.scaled_error,
            };
            let stop = self.stop_status(err_stop, iterations, t_start);
            if let Some(status) = stop {
                self.prof.add(Part::Residuals, t);
                break status;
            }
            wide(
                #[inline(always)]
                || self.update_barrier(ocp, &mut barrier, &err0, s_c),
            );
            self.prof.add(Part::Residuals, t);
            // Newton step, with inertia correction.
            let Some(delta) = timed(&mut timing.linear_algebra, || {
                self.newton_step(ocp, barrier.mu)
            }) else {
                break SolveStatus::RegularizationFailed;
            };
            max_reg = max_reg.max(delta);
            if !self.step.is_finite() {
                break SolveStatus::NonFinite;
            }
            // Mehrotra's corrector, near a solution only.
            self.corrector.clear(bounded(ocp));
            let corrected =
                self.settings.corrector && err0.scaled_error <= self.settings.corrector_threshold;
            if corrected {
                timed(&mut timing.linear_algebra, || {
                    wide(
                        #[inline(always)]
                        || self.predict_correct(ocp, barrier),
                    )
                });
            }
            let t = self.prof.start_excluding(Part::Solve);
            let steps = timed(&mut timing.line_search, || {
                wide(
                    #[inline(always)]
                    || self.line_search(ocp, barrier, &mut nu, corrected),
                )
            });
            self.prof.add_excluding(Part::LineSearch, t);
            let Some(steps) = steps else {
                break SolveStatus::LineSearchFailed;
            };
            if self.settings.verbose {
                self.trace(iterations, &err0, barrier.mu, &steps, delta, nu);
            }
            wide(
                #[inline(always)]
                || self.accept(ocp, steps.alpha, steps.alpha_z, barrier.mu),
            );
            // The line search's last merit evaluation was at the accepted point.
            self.iterate_objective = Some(self.trial_objective);
            kkt_here = None;
            iterations += 1;
        };
        // The residuals the stop test measured: complementarity at the final barrier parameter
        // when one is set, else at μ = 0.
        // At μ = 0 those of the last iteration when the iterate has not moved since.
        let kkt = match (self.settings.final_barrier, kkt_here) {
            (None, Some(kkt)) => kkt,
            (mu, _) => {
                wide(
                    #[inline(always)]
                    || self.kkt(ocp, mu.unwrap_or(0.0)),
                )
                .0
            }
        };
        // The loop stops right after evaluating the model at the iterate, so a converged
        // solve leaves the linearisation at the solution: what sensitivities need.
        if status == SolveStatus::Converged {
            self.solution_mu = Some(barrier.mu);
        }
        let objective = self
            .iterate_objective
            .take()
            .unwrap_or_else(|| ocp.objective(&self.iterate.x, &self.iterate.u));
        timing.total = t_start.elapsed();
        Ok(SolveReport {
            status,
            iterations,
            objective,
            kkt,
            mu: barrier.mu,
            max_regularization: max_reg,
            timing,
            profile: self.prof.finish(timing.total),
        })
    }

    /// Real-time iteration, preparation phase: linearise at the current iterate (typically
    /// the shifted previous solution, whose `x_0` is a prediction) and factorise, before the
    /// new state is known.
    pub fn rti_prepare<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
    ) -> Result<(), SolveError> {
        ocp.validate()?;
        self.forget_solution();
        self.resize(ocp.horizon());
        if !self.has_iterate {
            self.initialize(ocp, Start::Cold);
        }
        let (ulo, uhi) = ocp.input_bounds();
        let mu = self.settings.rti_mu;
        let it = &mut self.iterate;
        for k in 0..self.horizon {
            bounds::push_inside(&mut it.u[k], ulo, uhi);
            it.z_input[k].floor(&it.u[k], ulo, uhi, mu);
        }
        let (xlo, xhi) = ocp.state_bounds();
        for k in 1..=self.horizon {
            bounds::push_inside(&mut it.x[k], xlo, xhi);
            it.z_state[k].floor(&it.x[k], xlo, xhi, mu);
        }
        if !self.evaluate(ocp) {
            self.rti_mu = None;
            return Ok(());
        }
        self.build_qp(ocp, mu);
        self.rti_mu = self
            .qp
            .factorize(
                self.settings.regularization_init,
                self.settings.regularization_max,
            )
            .map(|_| mu);
        Ok(())
    }

    /// Real-time iteration, feedback phase: one Newton step from the measured state `x_init`
    /// (a forward sweep only), damped by [`SolverSettings::rti_step`] and the
    /// fraction-to-boundary rule. Returns the new first input. `x_0` is set to `x_init`.
    pub fn rti_feedback<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        x_init: &SVector<f64, NX>,
    ) -> Result<(SolveStatus, SVector<f64, NU>), SolveError> {
        self.forget_solution();
        let Some(mu) = self.rti_mu.take() else {
            if self.has_iterate {
                // Preparation failed (non-finite model output or no regularisation worked):
                // keep the previous plan.
                self.iterate.x[0] = *x_init;
                return Ok((SolveStatus::RegularizationFailed, self.iterate.u[0]));
            }
            return Err(SolveError::NotPrepared);
        };
        let dx0 = x_init - self.iterate.x[0];
        self.qp.solve(&dx0, &mut self.step);
        if !self.step.inputs_finite() {
            return Ok((SolveStatus::NonFinite, self.iterate.u[0]));
        }
        let tau = self.settings.tau_min.max(1.0 - mu);
        let alpha = self.settings.rti_step.min(self.max_primal(ocp, tau));
        self.corrector.clear(bounded(ocp));
        let alpha_z = self.dual_steps(ocp, mu, tau);
        self.set_trial(alpha);
        self.trial.x[0] = *x_init;
        self.accept(ocp, alpha, alpha_z, mu);
        self.iterate_objective = None;
        Ok((SolveStatus::Acceptable, self.iterate.u[0]))
    }

    /// Diagnostics: builds and solves the Newton subproblem at the current iterate for barrier
    /// parameter `mu` (with inertia correction), without taking the step. Returns the QP data,
    /// the regularisation used, and the step `(dx, du, λ_qp)`. Used by tests that compare the
    /// Riccati step against a general QP solver.
    #[allow(clippy::type_complexity)]
    pub fn newton_subproblem<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        mu: f64,
    ) -> Option<(
        &[QpInterval<NX, NU>],
        &[QpNode<NX>],
        f64,
        &[SVector<f64, NX>],
        &[SVector<f64, NU>],
        &[SVector<f64, NX>],
    )> {
        self.resize(ocp.horizon());
        self.forget_solution();
        if !self.has_iterate {
            self.initialize(ocp, Start::Cold);
        }
        if !self.evaluate(ocp) {
            return None;
        }
        let delta = self.newton_step(ocp, mu)?;
        // The public form of the subproblem: `Q_k` from the stages.
        let qp = &self.qp;
        let (intervals, nodes) = &mut self.exported;
        intervals.clear();
        intervals.extend(qp.intervals.iter().map(|st| st.to_interval()));
        nodes.clone_from(&qp.nodes);
        for k in 1..self.horizon {
            nodes[k].q_mat = qp.intervals[k].der.hxx;
        }
        Some((
            &self.exported.0,
            &self.exported.1,
            delta,
            &self.step.dx,
            &self.step.du,
            &self.step.lam,
        ))
    }

    /// KKT residuals of the current iterate for `ocp` (evaluates the model derivatives).
    pub fn kkt_residuals<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
    ) -> KktResiduals {
        self.evaluate(ocp);
        self.kkt(ocp, 0.0).0
    }
}

/// Whether the problem's inputs and states have any finite bound ([`bounds::any_finite`]):
/// bound work on a group without one is skipped.
#[inline]
fn bounded<M: DiscreteModel<NX, NU>, const NX: usize, const NU: usize>(
    ocp: &Ocp<M, NX, NU>,
) -> (bool, bool) {
    let ((ulo, uhi), (xlo, xhi)) = (ocp.input_bounds(), ocp.state_bounds());
    (bounds::any_finite(ulo, uhi), bounds::any_finite(xlo, xhi))
}

/// Runs `f`, adding its wall time to `acc`.
#[inline]
fn timed<T>(acc: &mut Duration, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let r = f();
    *acc += t.elapsed();
    r
}

/// The sum of a stage's successor state and derivatives (finite exactly when every entry is,
/// barring an overflow, which is as unusable), in the AVX2 build when the processor has it.
fn stage_sum<const NX: usize, const NU: usize>(
    next: &SVector<f64, NX>,
    d: &crate::model::StepDerivatives<NX, NU>,
) -> f64 {
    #[inline(always)]
    fn sum<const NX: usize, const NU: usize>(
        next: &SVector<f64, NX>,
        d: &crate::model::StepDerivatives<NX, NU>,
    ) -> f64 {
        // The same-sized blocks in pairs: two independent chains per loop instead of one.
        let (a, hxx) = lane_sum_pair(d.a.as_slice(), d.hxx.as_slice());
        let (b, hxu) = lane_sum_pair(d.b.as_slice(), d.hxu.as_slice());
        lane_sum(next.as_slice()) + a + b + hxx + hxu + lane_sum(d.huu.as_slice())
    }
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        fn wide<const NX: usize, const NU: usize>(
            next: &SVector<f64, NX>,
            d: &crate::model::StepDerivatives<NX, NU>,
        ) -> f64 {
            sum(next, d)
        }
        if crate::simd::avx2_fma() {
            // SAFETY: the processor has AVX2 and FMA (checked just above).
            return unsafe { wide(next, d) };
        }
    }
    sum(next, d)
}

/// Sum in eight independent lanes (a serial sum is latency-bound: a quarter of a microsecond
/// per stage for the derivatives' 300 entries).
#[inline(always)]
fn lane_sum(v: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 8];
    let chunks = v.chunks_exact(8);
    let rest: f64 = chunks.remainder().iter().sum();
    for c in chunks {
        for i in 0..8 {
            lanes[i] += c[i];
        }
    }
    lanes.iter().sum::<f64>() + rest
}

/// [`lane_sum`] of two slices of the same length, in one loop (the same two sums: each keeps
/// its own lanes and order, but the two latency chains overlap).
#[inline(always)]
fn lane_sum_pair(v: &[f64], w: &[f64]) -> (f64, f64) {
    debug_assert_eq!(v.len(), w.len());
    let (mut lv, mut lw) = ([0.0f64; 8], [0.0f64; 8]);
    let (cv, cw) = (v.chunks_exact(8), w.chunks_exact(8));
    let rest_v: f64 = cv.remainder().iter().sum();
    let rest_w: f64 = cw.remainder().iter().sum();
    for (a, b) in cv.zip(cw) {
        for i in 0..8 {
            lv[i] += a[i];
            lw[i] += b[i];
        }
    }
    (
        lv.iter().sum::<f64>() + rest_v,
        lw.iter().sum::<f64>() + rest_w,
    )
}

fn limit_status(err: f64, s: &SolverSettings, otherwise: SolveStatus) -> SolveStatus {
    if err <= s.acceptable_tolerance {
        SolveStatus::Acceptable
    } else {
        otherwise
    }
}
