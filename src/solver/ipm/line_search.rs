//! The backtracking line search on the ℓ₁ merit function `φ = J − μ Σ ln s + ν Σ ‖c_k‖₁`, with
//! the penalty update and the second-order correction.

use super::{Barrier, Solver, StepLengths};
use crate::model::DiscreteModel;
use crate::ocp::Ocp;
use crate::simd::kernels;
use crate::solver::bounds;
use nalgebra::SVector;

/// The Armijo condition `φ(α) ≤ φ(0) + η α min(φ'(0), 0)`, with a few ulps of slack for a
/// merit that no longer changes in floating point.
#[derive(Clone, Copy, Debug)]
struct Armijo {
    phi0: f64,
    slope: f64,
    eta: f64,
    slack: f64,
}

impl Armijo {
    fn new(phi0: f64, slope: f64, eta: f64) -> Self {
        Self {
            phi0,
            slope,
            eta,
            slack: 10.0 * f64::EPSILON * phi0.abs(),
        }
    }

    /// Whether a merit `phi` at step length `alpha` decreases enough.
    #[inline]
    fn accepts(&self, alpha: f64, phi: f64) -> bool {
        phi <= self.phi0 + self.eta * alpha * self.slope.min(0.0) + self.slack
    }
}

impl<const NX: usize, const NU: usize> Solver<NX, NU> {
    /// Line search along `step` (the corrected step if `corrected`) from the iterate: raises
    /// the penalty `nu` so that the step descends, then backtracks from the fraction-to-boundary
    /// step, trying a second-order correction when the full step is rejected for its
    /// infeasibility. On success the trial point holds the accepted point and `step` its
    /// multiplier steps; `None` when no step length passes.
    #[inline(always)]
    pub(super) fn line_search<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        barrier: Barrier,
        nu: &mut f64,
        corrected: bool,
    ) -> Option<StepLengths> {
        let Barrier { mu, tau } = barrier;
        let (phi0_base, theta0) = self.current_merit(ocp, mu, 0.0);
        if corrected && theta0 == 0.0 && self.step_products().0 >= 0.0 {
            // On a feasible point the corrected step must still descend; else use the
            // predictor.
            self.step.copy_newton_from(&self.saved);
            self.corrector.clear(super::bounded(ocp));
        }
        let alpha_max = self.max_primal(ocp, tau);
        let alpha_z = self.dual_steps(ocp, mu, tau);
        let (gd, dhd) = self.step_products();
        if theta0 > 0.0 {
            // Penalty update: the step must be a descent direction of the merit with a margin
            // of the curvature term.
            let rho = 0.1;
            let nu_trial = (gd + 0.5 * dhd.max(0.0)) / ((1.0 - rho) * theta0);
            if *nu < nu_trial {
                *nu = nu_trial + 1.0;
            }
        }
        let armijo = Armijo::new(
            phi0_base + *nu * theta0,
            gd - *nu * theta0,
            self.settings.armijo,
        );
        let mut alpha = alpha_max;
        for trial in 0..self.settings.max_backtracks {
            let (phi, theta) = self.merit_at_step(ocp, alpha, mu, *nu);
            if armijo.accepts(alpha, phi) {
                return Some(StepLengths {
                    alpha,
                    alpha_z,
                    alpha_max,
                });
            }
            if trial == 0 && self.settings.second_order_correction && theta >= theta0 && theta > 0.0
            {
                // Set the direction aside only here: the correction overwrites it.
                self.saved.copy_newton_from(&self.step);
                if let Some(alpha_z) =
                    self.second_order_correction(ocp, alpha, barrier, *nu, &armijo)
                {
                    return Some(StepLengths {
                        alpha: 1.0,
                        alpha_z,
                        alpha_max,
                    });
                }
                // Restore the plain step's feed-forward terms for the backtracking.
                self.restore_step(ocp, mu);
            }
            alpha *= 0.5;
        }
        None
    }

    /// Second-order correction: re-solve with the defect at the trial point folded into the
    /// linearised dynamics (same factorisation). Leaves the corrected point in the trial point
    /// and returns the dual step length for it when it passes the Armijo test (at the step
    /// length `alpha` of the rejected trial).
    #[inline(always)]
    fn second_order_correction<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        alpha: f64,
        barrier: Barrier,
        nu: f64,
        armijo: &Armijo,
    ) -> Option<f64> {
        let Barrier { mu, tau } = barrier;
        // c_soc = α c(w) + c(w + α dw): trial_defects holds the trial's defect.
        for k in 0..self.horizon {
            let d0 = self.lin.next[k] - self.iterate.x[k + 1];
            self.qp.intervals[k].d = d0 * alpha + self.trial_defects[k];
        }
        let t = self.prof.start();
        self.qp.refactor_vectors();
        self.qp.solve(&SVector::zeros(), &mut self.step);
        self.prof.add(super::Part::Solve, t);
        let a = self.max_primal(ocp, tau);
        if a < 1.0 {
            return None;
        }
        let (phi, _) = self.merit_at_step(ocp, 1.0, mu, nu);
        if armijo.accepts(alpha, phi) {
            // Multiplier steps must match the corrected primal step (plain complementarity).
            self.corrector.clear(super::bounded(ocp));
            return Some(self.dual_steps(ocp, mu, tau));
        }
        None
    }

    /// Restores the line-search direction after a rejected second-order correction.
    #[inline(always)]
    fn restore_step<M: DiscreteModel<NX, NU>>(&mut self, ocp: &Ocp<M, NX, NU>, mu: f64) {
        for k in 0..self.horizon {
            self.qp.intervals[k].d = self.lin.next[k] - self.iterate.x[k + 1];
        }
        self.step.copy_newton_from(&self.saved);
        let tau = self.settings.tau_min.max(1.0 - mu);
        self.dual_steps(ocp, mu, tau);
    }

    /// The trial point `w + α dw` of the primal step in `step`.
    #[inline(always)]
    pub(super) fn set_trial(&mut self, alpha: f64) {
        let (it, step, trial) = (&self.iterate, &self.step, &mut self.trial);
        for k in 0..=self.horizon {
            trial.x[k] = it.x[k] + step.dx[k] * alpha;
        }
        for k in 0..self.horizon {
            trial.u[k] = it.u[k] + step.du[k] * alpha;
        }
    }

    /// Sets the trial point `w + α dw` of the primal step in `step` (as [`Solver::set_trial`])
    /// and returns the merit `J − μ Σ ln s + ν Σ‖c‖₁` there, and `Σ‖c‖₁`: one pass over the
    /// stages for the point, its dynamics, its slacks and its objective (the sums of
    /// [`Ocp::objective`], in its order).
    #[inline(always)]
    fn merit_at_step<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        alpha: f64,
        mu: f64,
        nu: f64,
    ) -> (f64, f64) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let model = ocp.model();
        let (it, step, trial) = (&self.iterate, &self.step, &mut self.trial);
        let (defects, all_logs) = (&mut self.trial_defects, &mut self.trial_logs);
        let (bu, bx) = super::bounded(ocp);
        let (u_ref, u_weight) = (ocp.input_refs(), ocp.input_weights());
        let (x_ref, x_weight) = (ocp.state_refs(), ocp.state_weights());
        let mut theta = 0.0;
        let mut barrier = 0.0;
        let mut j = 0.0;
        let h = self.horizon;
        trial.x[0] = it.x[0] + step.dx[0] * alpha;
        for k in 0..h {
            trial.u[k] = it.u[k] + step.du[k] * alpha;
            trial.x[k + 1] = it.x[k + 1] + step.dx[k + 1] * alpha;
        }
        // The trial's defects (kept: the second-order correction needs them), the dynamics
        // four intervals at a time (`step_x4`: the bits of four `step`s).
        let (xs, us) = (&trial.x, &trial.u);
        let mut k = 0;
        while k + 4 <= h {
            let f = model.step_x4(
                [&xs[k], &xs[k + 1], &xs[k + 2], &xs[k + 3]],
                [&us[k], &us[k + 1], &us[k + 2], &us[k + 3]],
            );
            for (l, f) in f.iter().enumerate() {
                defects[k + l] = f - xs[k + l + 1];
            }
            k += 4;
        }
        for k in k..h {
            defects[k] = model.step(&xs[k], &us[k]) - xs[k + 1];
        }
        for k in 0..h {
            let (u, x) = (trial.u[k], trial.x[k + 1]);
            let c = &defects[k];
            theta += c.abs().sum();
            // An unbounded group's term is −μ ln 1 = −0, which leaves the sum as it is. The
            // logarithms are kept: the next iteration's merit at this point, if accepted,
            // reuses them.
            let logs = &mut all_logs[k];
            if bu {
                logs[0] = bounds::log_slacks(&u, ulo, uhi);
                barrier += bounds::barrier_from_log(logs[0], &u, ulo, uhi, mu);
            }
            if bx {
                logs[1] = bounds::log_slacks(&x, xlo, xhi);
                barrier += bounds::barrier_from_log(logs[1], &x, xlo, xhi, mu);
            }
            let e = u - u_ref[k];
            j += e.component_mul(&e).dot(&u_weight[k]);
            let e = x - x_ref[k + 1];
            j += e.component_mul(&e).dot(&x_weight[k + 1]);
        }
        if let Some(cost) = ocp.cost() {
            for k in 0..h {
                j += cost.stage(k, &trial.x[k], &trial.u[k]);
            }
            j += cost.terminal(&trial.x[h]);
        }
        self.trial_objective = j;
        let phi = j + barrier + nu * theta;
        (if phi.is_nan() { f64::INFINITY } else { phi }, theta)
    }

    /// Merit (as [`Solver::merit_at_step`]) at the iterate, from the defects of the
    /// linearisation.
    #[inline(always)]
    fn current_merit<M: DiscreteModel<NX, NU>>(
        &self,
        ocp: &Ocp<M, NX, NU>,
        mu: f64,
        nu: f64,
    ) -> (f64, f64) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let it = &self.iterate;
        let (bu, bx) = super::bounded(ocp);
        // The iterate is the last trial point whose merit was evaluated when its objective was
        // kept: so are its slacks' logarithms.
        let kept = self.iterate_objective.is_some();
        let mut theta = 0.0;
        let mut barrier = 0.0;
        for k in 0..self.horizon {
            theta += (self.lin.next[k] - it.x[k + 1]).abs().sum();
            let logs = &self.trial_logs[k];
            if bu {
                let u = &it.u[k];
                let log = if kept {
                    logs[0]
                } else {
                    bounds::log_slacks(u, ulo, uhi)
                };
                barrier += bounds::barrier_from_log(log, u, ulo, uhi, mu);
            }
            if bx {
                let x = &it.x[k + 1];
                let log = if kept {
                    logs[1]
                } else {
                    bounds::log_slacks(x, xlo, xhi)
                };
                barrier += bounds::barrier_from_log(log, x, xlo, xhi, mu);
            }
        }
        // The accepted trial point's objective when the last iteration evaluated it.
        let j = self
            .iterate_objective
            .unwrap_or_else(|| ocp.objective(&it.x, &it.u));
        (j + barrier + nu * theta, theta)
    }

    /// `Σ gᵀdw` and `dwᵀ H dw` for the step in `step` (gradients and Hessian of the QP).
    #[inline(always)]
    fn step_products(&self) -> (f64, f64) {
        let (qp, step) = (&self.qp, &self.step);
        let mut gd = 0.0;
        let mut dhd = 0.0;
        for k in 0..self.horizon {
            let st = &qp.intervals[k];
            let du = &step.du[k];
            gd += st.r_vec.dot(du);
            // The kernels' products are nalgebra's `*` bit for bit, unrolled.
            let r_du = SVector::from(kernels::mul_vec(&st.der.huu.data.0, &du.data.0[0]));
            let s_dx = SVector::from(kernels::mul_vec(&st.s_mat.data.0, &step.dx[k].data.0[0]));
            dhd += du.dot(&r_du) + 2.0 * du.dot(&s_dx);
            let node = &qp.nodes[k + 1];
            let dx = &step.dx[k + 1];
            gd += node.q_vec.dot(dx);
            // Q_{k+1} is in the next stage's `hxx`, the terminal node's in the node.
            let q_mat = match qp.intervals.get(k + 1) {
                Some(next) => &next.der.hxx,
                None => &node.q_mat,
            };
            let q_dx = SVector::from(kernels::mul_vec(&q_mat.data.0, &dx.data.0[0]));
            dhd += dx.dot(&q_dx);
        }
        (gd, dhd)
    }
}
