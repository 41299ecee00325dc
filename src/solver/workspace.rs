//! The solver's workspace parts besides the iterate: the model's linearisation at the iterate,
//! the Riccati workspace of the Newton subproblem, and the primal-dual directions.
//!
//! Every part is sized once per horizon ([`Solver::new`](super::Solver::new) and horizon
//! changes); an iteration only overwrites fixed-size stage blocks.

use super::bounds::{self, Bounds};
use super::riccati::{self, NotPositiveDefinite, QpInterval, QpNode, Stage};
use crate::model::StepDerivatives;
use crate::ocp::CostDerivatives;
use nalgebra::{SMatrix, SVector};

/// Below this, a decayed regularisation is dropped and δ = 0 is tried first again.
const REGULARIZATION_RETRY_ZERO: f64 = 1e-3;

/// The model at the iterate besides its derivative blocks (which are in the
/// [`RiccatiWorkspace`]'s stages, where the sweeps read them): the successor states
/// `F(x_k, u_k)` (whose difference with `x_{k+1}` is the dynamics defect) and the general
/// cost's derivatives.
#[derive(Clone, Debug)]
pub(super) struct Linearization<const NX: usize, const NU: usize> {
    /// `F(x_k, u_k)` per interval.
    pub next: Vec<SVector<f64, NX>>,
    /// The general cost's derivatives per stage `0..H`, then the terminal cost's at `H`
    /// (untouched when the problem has no general cost).
    pub cost: Vec<CostDerivatives<NX, NU>>,
}

impl<const NX: usize, const NU: usize> Linearization<NX, NU> {
    pub fn new(h: usize) -> Self {
        Self {
            next: vec![SVector::zeros(); h],
            cost: vec![CostDerivatives::default(); h + 1],
        }
    }
}

/// Per-bound vectors of every multiplier: a step of the bound multipliers, or Mehrotra's
/// corrector terms `Δz Δs` (the same shape).
#[derive(Clone, Debug)]
pub(super) struct BoundSteps<const NX: usize, const NU: usize> {
    /// Per interval, for the input bounds.
    pub input: Vec<Bounds<NU>>,
    /// Per node, for the state bounds (index 0 unused).
    pub state: Vec<Bounds<NX>>,
}

impl<const NX: usize, const NU: usize> BoundSteps<NX, NU> {
    pub fn new(h: usize) -> Self {
        Self {
            input: vec![bounds::zero(); h],
            state: vec![bounds::zero(); h + 1],
        }
    }

    /// Sets the entries of the groups with a finite bound, `(input, state)`, to zero (no
    /// corrector: the plain complementarity target). The others are never read.
    pub fn clear(&mut self, (input, state): (bool, bool)) {
        if input {
            for c in self.input.iter_mut() {
                *c = bounds::zero();
            }
        }
        if state {
            for c in self.state.iter_mut() {
                *c = bounds::zero();
            }
        }
    }
}

/// A primal-dual direction: the Newton step from the Riccati recursion (`dx`, `du` and the
/// QP's multipliers, which are the new `λ` rather than a step) and the bound-multiplier steps
/// derived from it.
#[derive(Clone, Debug)]
pub(super) struct Direction<const NX: usize, const NU: usize> {
    /// State steps `dx_0 … dx_H`.
    pub dx: Vec<SVector<f64, NX>>,
    /// Input steps `du_0 … du_{H−1}`.
    pub du: Vec<SVector<f64, NU>>,
    /// QP multipliers of the dynamics, nodes `1..=H` (index 0 unused).
    pub lam: Vec<SVector<f64, NX>>,
    /// Bound-multiplier steps for `dx`, `du`.
    pub dz: BoundSteps<NX, NU>,
}

impl<const NX: usize, const NU: usize> Direction<NX, NU> {
    pub fn new(h: usize) -> Self {
        Self {
            dx: vec![SVector::zeros(); h + 1],
            du: vec![SVector::zeros(); h],
            lam: vec![SVector::zeros(); h + 1],
            dz: BoundSteps::new(h),
        }
    }

    /// Copies the Newton part (`dx`, `du`, `lam`) of `other`. The multiplier steps are not
    /// copied: they depend on the corrector terms in force and are recomputed from the Newton
    /// part whenever a saved direction is brought back.
    pub fn copy_newton_from(&mut self, other: &Self) {
        self.dx.copy_from_slice(&other.dx);
        self.du.copy_from_slice(&other.du);
        self.lam.copy_from_slice(&other.lam);
    }

    /// Swaps the Newton parts (`dx`, `du`, `lam`) of the two directions (no copy).
    pub fn swap_newton(&mut self, other: &mut Self) {
        std::mem::swap(&mut self.dx, &mut other.dx);
        std::mem::swap(&mut self.du, &mut other.du);
        std::mem::swap(&mut self.lam, &mut other.lam);
    }

    /// Whether the primal steps are finite.
    pub fn is_finite(&self) -> bool {
        all_finite(&self.dx) & self.inputs_finite()
    }

    /// Whether the input steps are finite.
    pub fn inputs_finite(&self) -> bool {
        all_finite(&self.du)
    }
}

/// One interval of the Newton subproblem as the solver keeps it: the model writes its
/// derivatives at the iterate into `der`, and the assembly turns them into the QP's blocks in
/// place: `A_k = der.a`, `B_k = der.b` as the model left them, `R_k` in `der.huu` and (for
/// `k ≥ 1`) `Q_k` in `der.hxx` once the weights, the barrier diagonal and the general cost are
/// added (the same sums as before, in the same order). `der.hxu` is left as the model wrote it
/// (the adjoint reads it); `S_k` is its transpose plus the cost's.
#[derive(Clone, Debug)]
pub(super) struct QpStage<const NX: usize, const NU: usize> {
    /// The model's derivatives, then (after the assembly) `R_k` and `Q_k` in `huu`, `hxx`.
    pub der: StepDerivatives<NX, NU>,
    /// Defect `d_k`.
    pub d: SVector<f64, NX>,
    /// Cross Hessian `S_k` (∂²/∂u∂x).
    pub s_mat: SMatrix<f64, NU, NX>,
    /// Input gradient `r_k`.
    pub r_vec: SVector<f64, NU>,
    /// Feedback gain `K_k` (output).
    pub gain: SMatrix<f64, NU, NX>,
    /// Feed-forward `k_k` (output).
    pub feedforward: SVector<f64, NU>,
    /// Lower Cholesky factor of `R̄_k` (output).
    pub chol: SMatrix<f64, NU, NU>,
}

impl<const NX: usize, const NU: usize> Default for QpStage<NX, NU> {
    fn default() -> Self {
        Self {
            der: StepDerivatives::default(),
            d: SVector::zeros(),
            s_mat: SMatrix::zeros(),
            r_vec: SVector::zeros(),
            gain: SMatrix::zeros(),
            feedforward: SVector::zeros(),
            chol: SMatrix::zeros(),
        }
    }
}

impl<const NX: usize, const NU: usize> QpStage<NX, NU> {
    /// The public form of this interval (its node's `Q_k` is `der.hxx`, see [`QpStage`]).
    pub fn to_interval(&self) -> QpInterval<NX, NU> {
        QpInterval {
            a: self.der.a,
            b: self.der.b,
            d: self.d,
            r_mat: self.der.huu,
            s_mat: self.s_mat,
            r_vec: self.r_vec,
            gain: self.gain,
            feedforward: self.feedforward,
            chol: self.chol,
        }
    }
}

impl<const NX: usize, const NU: usize> Stage<NX, NU> for QpStage<NX, NU> {
    #[inline(always)]
    fn a(&self) -> &SMatrix<f64, NX, NX> {
        &self.der.a
    }
    #[inline(always)]
    fn b(&self) -> &SMatrix<f64, NX, NU> {
        &self.der.b
    }
    #[inline(always)]
    fn d(&self) -> &SVector<f64, NX> {
        &self.d
    }
    #[inline(always)]
    fn r_mat(&self) -> &SMatrix<f64, NU, NU> {
        &self.der.huu
    }
    #[inline(always)]
    fn s_mat(&self) -> &SMatrix<f64, NU, NX> {
        &self.s_mat
    }
    #[inline(always)]
    fn r_vec(&self) -> &SVector<f64, NU> {
        &self.r_vec
    }
    #[inline(always)]
    fn q_mat<'a>(&'a self, _node: &'a QpNode<NX>) -> &'a SMatrix<f64, NX, NX> {
        &self.der.hxx
    }
    #[inline(always)]
    fn factor(
        &self,
    ) -> (
        &SMatrix<f64, NU, NX>,
        &SVector<f64, NU>,
        &SMatrix<f64, NU, NU>,
    ) {
        (&self.gain, &self.feedforward, &self.chol)
    }
    #[inline(always)]
    fn factor_mut(
        &mut self,
    ) -> (
        &mut SMatrix<f64, NU, NX>,
        &mut SVector<f64, NU>,
        &mut SMatrix<f64, NU, NU>,
    ) {
        (&mut self.gain, &mut self.feedforward, &mut self.chol)
    }
}

/// The Newton subproblem in Riccati form (stage QP data and their factorisation), the
/// regularisation memory of the inertia correction, and room to set the QP gradients aside
/// while the corrector modifies them.
#[derive(Clone, Debug)]
pub(super) struct RiccatiWorkspace<const NX: usize, const NU: usize> {
    /// Interval data (the model's derivatives among them) and their factorisation.
    pub intervals: Vec<QpStage<NX, NU>>,
    /// Node data `q` (and `Q_H`; the other `Q_k` are in the stages) and the cost-to-go.
    pub nodes: Vec<QpNode<NX>>,
    /// Whether the stages' `huu`, `hxx` hold the QP's `R`, `Q` (assembled) rather than the
    /// model's derivatives: cleared by each evaluation of the model.
    pub assembled: bool,
    /// The input gradients `r_k` set aside by [`RiccatiWorkspace::save_gradients`].
    saved_r: Vec<SVector<f64, NU>>,
    /// The state gradients `q_k` set aside by [`RiccatiWorkspace::save_gradients`].
    saved_q: Vec<SVector<f64, NX>>,
    /// Regularisation of the last successful factorisation that needed one (0: none yet).
    last_delta: f64,
}

impl<const NX: usize, const NU: usize> RiccatiWorkspace<NX, NU> {
    pub fn new(h: usize) -> Self {
        Self {
            intervals: vec![QpStage::default(); h],
            nodes: vec![QpNode::default(); h + 1],
            saved_r: vec![SVector::zeros(); h],
            saved_q: vec![SVector::zeros(); h + 1],
            last_delta: 0.0,
            assembled: false,
        }
    }

    /// Resizes the stage blocks for a horizon of `h` intervals; the regularisation memory is
    /// kept.
    pub fn resize(&mut self, h: usize) {
        let last_delta = self.last_delta;
        *self = Self::new(h);
        self.last_delta = last_delta;
    }

    /// Forgets the regularisation history (a new solve starts from δ = 0).
    pub fn reset_regularization(&mut self) {
        self.last_delta = 0.0;
    }

    fn factorize_with(&mut self, delta: f64) -> Result<(), NotPositiveDefinite> {
        riccati::factorize_stages(&mut self.intervals, &mut self.nodes, delta)
    }

    /// Factorises with inertia correction: raises a uniform `δ I` until the recursion succeeds
    /// (IPOPT's rules for raising and lowering `δ`). Returns the regularisation used, `None` when
    /// even `regularization_max` fails.
    pub fn factorize(&mut self, regularization_init: f64, regularization_max: f64) -> Option<f64> {
        // While the regularisation decays from a previous correction, the unregularised
        // factorisation almost always fails again: try the decayed value first and come back to
        // δ = 0 once it is negligible (saves a wasted sweep per regularised iteration).
        let decayed = self.last_delta / 3.0;
        let try_decayed = decayed >= REGULARIZATION_RETRY_ZERO;
        if try_decayed {
            if self.factorize_with(decayed).is_ok() {
                self.last_delta = decayed;
                return Some(decayed);
            }
            // A smaller δ (0 included) cannot succeed where a larger one failed.
        } else if self.factorize_with(0.0).is_ok() {
            return Some(0.0);
        }
        let first = self.last_delta == 0.0;
        let mut delta = if first {
            regularization_init
        } else if try_decayed {
            decayed * 8.0
        } else {
            decayed.max(1e-20)
        };
        loop {
            if self.factorize_with(delta).is_ok() {
                self.last_delta = delta;
                return Some(delta);
            }
            delta *= if first { 100.0 } else { 8.0 };
            if delta > regularization_max {
                return None;
            }
        }
    }

    /// Factorises without regularisation (the KKT matrix itself, as sensitivities need);
    /// false when its reduced Hessian is not positive definite.
    pub fn factorize_exact(&mut self) -> bool {
        self.factorize_with(0.0).is_ok()
    }

    /// Re-runs the vector part of the backward sweep after `q`, `r` or `d` changed (same
    /// matrices, so the last factorisation still holds).
    pub fn refactor_vectors(&mut self) {
        riccati::refactor_vectors_stages(&mut self.intervals, &mut self.nodes);
    }

    /// Forward sweep from `dx_0` into the Newton part of `step`.
    pub fn solve(&self, dx0: &SVector<f64, NX>, step: &mut Direction<NX, NU>) {
        riccati::solve_forward_stages(
            &self.intervals,
            &self.nodes,
            dx0,
            &mut step.dx,
            &mut step.du,
            &mut step.lam,
        );
    }

    /// Sets aside the gradients `r_k` and `q_{k+1}` of every interval.
    pub fn save_gradients(&mut self) {
        for k in 0..self.intervals.len() {
            self.saved_r[k] = self.intervals[k].r_vec;
            self.saved_q[k + 1] = self.nodes[k + 1].q_vec;
        }
    }

    /// Restores every gradient set aside by [`RiccatiWorkspace::save_gradients`].
    pub fn restore_gradients(&mut self) {
        for k in 0..self.intervals.len() {
            self.intervals[k].r_vec = self.saved_r[k];
            self.nodes[k + 1].q_vec = self.saved_q[k + 1];
        }
    }
}

/// Whether every entry is finite: `v · 0` is `±0` for a finite `v` and NaN for ±∞ and NaN,
/// so a sum of them per lane stays zero exactly when all are (the same answer as testing each
/// entry, without a branch per entry: the lanes vectorise).
#[inline]
fn all_finite<const N: usize>(vs: &[SVector<f64, N>]) -> bool {
    let mut acc = [0.0f64; N];
    for v in vs {
        for i in 0..N {
            acc[i] += v[i] * 0.0;
        }
    }
    acc.iter().all(|a| *a == 0.0)
}
