//! Sensitivities of a converged solution (differentiable MPC): how the optimal trajectory and
//! objective move when the problem's data move.
//!
//! At a solution the KKT conditions `∇_w L(w, p) = 0`, `x_{k+1} = F(x_k, u_k)`,
//! `z ⊙ s = μ` hold; by the implicit function theorem `dw/dp = −K⁻¹ ∂(KKT)/∂p`, with `K` the
//! KKT matrix of the Newton step at the solution. Eliminating the bound multipliers gives the
//! barrier's primal-dual diagonal `Σ = z/s` in the Hessian, exactly as in a Newton step, so a
//! sensitivity is the Newton subproblem at the solution with other vectors: one factorisation
//! (shared by every direction), then one vector sweep and one forward sweep per direction.
//!
//! The derivative is that of the barrier problem at the solve's final barrier parameter `μ`
//! (`tolerance / 10`). An input at its bound has `Σ ≫ 1` and does not move; a free input has
//! `Σ ≈ 0`. Where a bound is weakly active (both `s` and `z` small) the true derivative is
//! one-sided and this is a smoothed value between the two sides ([`SensitivityInfo`] counts
//! such bounds). Solving to a positive [`SolverSettings::final_barrier`] instead gives the
//! smoothed solution and derivatives that acados and leap-c offer.
//!
//! [`SolverSettings::final_barrier`]: crate::solver::SolverSettings::final_barrier
//!
//! Forward mode ([`Solver::solution_derivative`]) differentiates the whole trajectory and `J*`
//! along one direction of the data ([`ProblemDerivative`]); adjoint mode ([`Solver::adjoint`],
//! [`Solver::adjoint_derivative`]) gives the derivative of one scalar `g(x, u)` along any
//! number of directions for one extra sweep.

use super::super::riccati;
use super::Solver;
use crate::model::DiscreteModel;
use crate::ocp::Ocp;
use nalgebra::SVector;

/// The derivative of a problem's data along one parameter direction: of the initial state,
/// the references and the weight diagonals (everything [`Ocp`] holds but the model and the
/// bounds). A task fills it from its own parameters (e.g. the gate task's traversal time).
#[derive(Clone, Debug, PartialEq)]
pub struct ProblemDerivative<const NX: usize, const NU: usize> {
    /// `d x_init`.
    pub initial_state: SVector<f64, NX>,
    /// `d Wx_k` per node `0..=H` (node 0 is ignored, as in the cost).
    pub state_weights: Vec<SVector<f64, NX>>,
    /// `d r_k` per node `0..=H`.
    pub state_refs: Vec<SVector<f64, NX>>,
    /// `d Wu_k` per interval `0..H`.
    pub input_weights: Vec<SVector<f64, NU>>,
    /// `d ū_k` per interval `0..H`.
    pub input_refs: Vec<SVector<f64, NU>>,
}

impl<const NX: usize, const NU: usize> ProblemDerivative<NX, NU> {
    /// All zeros for a horizon of `h` intervals.
    pub fn zeros(h: usize) -> Self {
        Self {
            initial_state: SVector::zeros(),
            state_weights: vec![SVector::zeros(); h + 1],
            state_refs: vec![SVector::zeros(); h + 1],
            input_weights: vec![SVector::zeros(); h],
            input_refs: vec![SVector::zeros(); h],
        }
    }

    /// Sets every entry to zero.
    pub fn clear(&mut self) {
        self.initial_state = SVector::zeros();
        self.state_weights.fill(SVector::zeros());
        self.state_refs.fill(SVector::zeros());
        self.input_weights.fill(SVector::zeros());
        self.input_refs.fill(SVector::zeros());
    }

    fn fits(&self, h: usize) -> bool {
        self.state_weights.len() == h + 1
            && self.state_refs.len() == h + 1
            && self.input_weights.len() == h
            && self.input_refs.len() == h
    }
}

/// The derivative of a solution along one direction ([`Solver::solution_derivative`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SolutionDerivative<const NX: usize, const NU: usize> {
    /// `d x_k`, nodes `0..=H` (`d x_0 = d x_init`).
    pub states: Vec<SVector<f64, NX>>,
    /// `d u_k`, intervals `0..H`.
    pub inputs: Vec<SVector<f64, NU>>,
    /// `d λ_k`, nodes `1..=H` (index 0 unused).
    pub multipliers: Vec<SVector<f64, NX>>,
    /// `d J*`: the objective's derivative (its direct dependence on the data included).
    pub objective: f64,
}

impl<const NX: usize, const NU: usize> SolutionDerivative<NX, NU> {
    /// All zeros for a horizon of `h` intervals (a buffer to reuse across directions).
    pub fn zeros(h: usize) -> Self {
        Self {
            states: vec![SVector::zeros(); h + 1],
            inputs: vec![SVector::zeros(); h],
            multipliers: vec![SVector::zeros(); h + 1],
            objective: 0.0,
        }
    }
}

/// The adjoint of a scalar `g(x, u)` at a solution ([`Solver::adjoint`]): the solution of the
/// transposed (here: the same, symmetric) KKT system with `∇g` on the right. With it,
/// [`Solver::adjoint_derivative`] gives `dg/dp` along any direction for a dot product.
#[derive(Clone, Debug, PartialEq)]
pub struct Adjoint<const NX: usize, const NU: usize> {
    /// State part, nodes `0..=H` (node 0 is zero).
    pub states: Vec<SVector<f64, NX>>,
    /// Input part, intervals `0..H`.
    pub inputs: Vec<SVector<f64, NU>>,
    /// Dynamics-multiplier part, nodes `1..=H` (index 0 unused).
    pub multipliers: Vec<SVector<f64, NX>>,
    /// `dg/dx_init`: the gradient of `g` (through the solution) with respect to the initial
    /// state.
    pub initial_state: SVector<f64, NX>,
}

impl<const NX: usize, const NU: usize> Adjoint<NX, NU> {
    /// All zeros for a horizon of `h` intervals.
    pub fn zeros(h: usize) -> Self {
        Self {
            states: vec![SVector::zeros(); h + 1],
            inputs: vec![SVector::zeros(); h],
            multipliers: vec![SVector::zeros(); h + 1],
            initial_state: SVector::zeros(),
        }
    }
}

/// What the sensitivities are the derivatives of ([`Solver::prepare_sensitivities`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SensitivityInfo {
    /// The barrier parameter `μ` of the solution (the derivatives are those of its barrier
    /// problem).
    pub barrier: f64,
    /// Bounds held active (`z > s`): their components do not move to first order.
    pub active_bounds: usize,
    /// Bounds weakly active (`s` and `z` both below `√μ`): there the true derivative is
    /// one-sided and the value given lies between the two sides.
    pub weakly_active_bounds: usize,
}

/// Why no sensitivity can be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SensitivityError {
    /// No converged solution to differentiate.
    #[error(
        "no converged solution to differentiate: the last solve did not converge (or the \
         iterate changed since)"
    )]
    NotConverged,
    /// The KKT matrix at the solution is not that of a strict local minimum.
    #[error(
        "the reduced Hessian at the solution is not positive definite (not a strict local \
         minimum): its sensitivities are not defined"
    )]
    NotStrictMinimum,
    /// Derivative data of another horizon.
    #[error("derivative data for a horizon of {got} intervals; the solution has {expected}")]
    Horizon {
        /// The solution's horizon.
        expected: usize,
        /// The data's.
        got: usize,
    },
}

impl<const NX: usize, const NU: usize> Solver<NX, NU> {
    /// Factorises the KKT matrix at the converged solution of the last [`Solver::solve`] of
    /// `ocp` (once; later calls reuse it) and says what the derivatives are. `ocp` must hold the
    /// data that solve used. Done by the other sensitivity calls when needed.
    pub fn prepare_sensitivities<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
    ) -> Result<SensitivityInfo, SensitivityError> {
        let mu = self.solution_mu.ok_or(SensitivityError::NotConverged)?;
        if ocp.horizon() != self.horizon {
            return Err(SensitivityError::Horizon {
                expected: self.horizon,
                got: ocp.horizon(),
            });
        }
        if !self.sensitivity_ready {
            // The Newton subproblem at the solution (the linearisation is already there),
            // without defects: only the right-hand sides differ from a Newton step.
            self.build_qp(ocp, mu);
            for st in self.qp.intervals.iter_mut() {
                st.d = SVector::zeros();
            }
            if !self.qp.factorize_exact() {
                return Err(SensitivityError::NotStrictMinimum);
            }
            self.sensitivity_ready = true;
        }
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let it = &self.iterate;
        let mut info = SensitivityInfo {
            barrier: mu,
            active_bounds: 0,
            weakly_active_bounds: 0,
        };
        let weak = mu.sqrt();
        let mut count = |bound: f64, z: f64, gap: f64| {
            if bound.is_finite() {
                info.active_bounds += usize::from(z > gap);
                info.weakly_active_bounds += usize::from(z < weak && gap < weak);
            }
        };
        for k in 0..self.horizon {
            for i in 0..NU {
                let (u, [zl, zu]) = (it.u[k][i], it.z_input[k]);
                count(ulo[i], zl[i], u - ulo[i]);
                count(uhi[i], zu[i], uhi[i] - u);
            }
            for i in 0..NX {
                let (x, [zl, zu]) = (it.x[k + 1][i], it.z_state[k + 1]);
                count(xlo[i], zl[i], x - xlo[i]);
                count(xhi[i], zu[i], xhi[i] - x);
            }
        }
        Ok(info)
    }

    /// Forward mode: the derivative of the solution (states, inputs, multipliers, objective)
    /// along the data direction `dp`, into `out`. No allocation.
    pub fn solution_derivative<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        dp: &ProblemDerivative<NX, NU>,
        out: &mut SolutionDerivative<NX, NU>,
    ) -> Result<(), SensitivityError> {
        self.prepare_sensitivities(ocp)?;
        let h = self.horizon;
        if !dp.fits(h) || out.inputs.len() != h || out.states.len() != h + 1 {
            return Err(SensitivityError::Horizon {
                expected: h,
                got: dp.input_refs.len().min(out.inputs.len()),
            });
        }
        let (it, qp) = (&self.iterate, &mut self.qp);
        for k in 0..h {
            qp.intervals[k].r_vec = input_gradient_derivative(ocp, &it.u[k], dp, k);
            qp.nodes[k + 1].q_vec = state_gradient_derivative(ocp, &it.x[k + 1], dp, k + 1);
        }
        qp.refactor_vectors();
        riccati::solve_forward_stages(
            &qp.intervals,
            &qp.nodes,
            &dp.initial_state,
            &mut out.states,
            &mut out.inputs,
            &mut out.multipliers,
        );
        let mut dj = 0.0;
        for k in 0..h {
            let e = it.u[k] - ocp.input_refs()[k];
            let we = ocp.input_weights()[k].component_mul(&e);
            dj += e.component_mul(&e).dot(&dp.input_weights[k])
                + 2.0 * we.dot(&(out.inputs[k] - dp.input_refs[k]));
            let e = it.x[k + 1] - ocp.state_refs()[k + 1];
            let we = ocp.state_weights()[k + 1].component_mul(&e);
            dj += e.component_mul(&e).dot(&dp.state_weights[k + 1])
                + 2.0 * we.dot(&(out.states[k + 1] - dp.state_refs[k + 1]));
        }
        if ocp.cost().is_some() {
            // The general cost has no data that moves: only the trajectory moves it.
            let lin = &self.lin;
            // Stage 0 sees x₀ too: a change of the initial state moves it directly.
            for k in 0..h {
                dj += lin.cost[k].gu.dot(&out.inputs[k]) + lin.cost[k].gx.dot(&out.states[k]);
            }
            dj += lin.cost[h].gx.dot(&out.states[h]);
        }
        out.objective = dj;
        Ok(())
    }

    /// Adjoint mode: the adjoint of the scalar `g(x, u)` whose gradient at the solution is
    /// `grad_states` (nodes `0..=H`) and `grad_inputs` (intervals `0..H`), into `out`. Then
    /// [`Solver::adjoint_derivative`] gives `dg/dp` along any direction, and
    /// `out.initial_state` is `dg/dx_init`.
    pub fn adjoint<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        grad_states: &[SVector<f64, NX>],
        grad_inputs: &[SVector<f64, NU>],
        out: &mut Adjoint<NX, NU>,
    ) -> Result<(), SensitivityError> {
        self.prepare_sensitivities(ocp)?;
        let h = self.horizon;
        let lengths = [
            grad_states.len(),
            grad_inputs.len() + 1,
            out.states.len(),
            out.inputs.len() + 1,
        ];
        if let Some(&got) = lengths.iter().find(|&&n| n != h + 1) {
            return Err(SensitivityError::Horizon {
                expected: h,
                got: got.saturating_sub(1),
            });
        }
        let qp = &mut self.qp;
        for k in 0..h {
            qp.intervals[k].r_vec = grad_inputs[k];
            qp.nodes[k + 1].q_vec = grad_states[k + 1];
        }
        qp.refactor_vectors();
        riccati::solve_forward_stages(
            &qp.intervals,
            &qp.nodes,
            &SVector::zeros(),
            &mut out.states,
            &mut out.inputs,
            &mut out.multipliers,
        );
        // The initial condition's multiplier, from the stationarity of node 0 (whose step is
        // zero): dg/dx_init = ∂g/∂x_0 + ∂²L/∂x_0∂u_0 · Δu_0 + A_0ᵀ Δλ_1.
        let d0 = &self.qp.intervals[0].der;
        out.initial_state =
            grad_states[0] + d0.hxu * out.inputs[0] + d0.a.tr_mul(&out.multipliers[1]);
        Ok(())
    }

    /// `dg/dp` along `dp` for the scalar whose [`Solver::adjoint`] is `adjoint` (at the same
    /// solution of `ocp`).
    pub fn adjoint_derivative<M: DiscreteModel<NX, NU>>(
        &self,
        ocp: &Ocp<M, NX, NU>,
        adjoint: &Adjoint<NX, NU>,
        dp: &ProblemDerivative<NX, NU>,
    ) -> Result<f64, SensitivityError> {
        if self.solution_mu.is_none() {
            return Err(SensitivityError::NotConverged);
        }
        let h = self.horizon;
        if !dp.fits(h) || adjoint.inputs.len() != h {
            return Err(SensitivityError::Horizon {
                expected: h,
                got: dp.input_refs.len(),
            });
        }
        let it = &self.iterate;
        let mut d = adjoint.initial_state.dot(&dp.initial_state);
        for k in 0..h {
            d += adjoint.inputs[k].dot(&input_gradient_derivative(ocp, &it.u[k], dp, k));
            let q = state_gradient_derivative(ocp, &it.x[k + 1], dp, k + 1);
            d += adjoint.states[k + 1].dot(&q);
        }
        Ok(d)
    }
}

/// `∂(∇_{x_k} J)/∂p` along `dp`: `2 dWx ⊙ (x − r) − 2 Wx ⊙ dr`.
fn state_gradient_derivative<M, const NX: usize, const NU: usize>(
    ocp: &Ocp<M, NX, NU>,
    x: &SVector<f64, NX>,
    dp: &ProblemDerivative<NX, NU>,
    k: usize,
) -> SVector<f64, NX>
where
    M: DiscreteModel<NX, NU>,
{
    let e = x - ocp.state_refs()[k];
    2.0 * (dp.state_weights[k].component_mul(&e)
        - ocp.state_weights()[k].component_mul(&dp.state_refs[k]))
}

/// `∂(∇_{u_k} J)/∂p` along `dp`: `2 dWu ⊙ (u − ū) − 2 Wu ⊙ dū`.
fn input_gradient_derivative<M, const NX: usize, const NU: usize>(
    ocp: &Ocp<M, NX, NU>,
    u: &SVector<f64, NU>,
    dp: &ProblemDerivative<NX, NU>,
    k: usize,
) -> SVector<f64, NU>
where
    M: DiscreteModel<NX, NU>,
{
    let e = u - ocp.input_refs()[k];
    2.0 * (dp.input_weights[k].component_mul(&e)
        - ocp.input_weights()[k].component_mul(&dp.input_refs[k]))
}
