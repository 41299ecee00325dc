//! Primal-dual interior-point iteration (in the spirit of IPOPT and fatrop) on the
//! multiple-shooting OCP, Newton steps by Riccati recursion.
//!
//! * Exact Hessian of the Lagrangian (the model supplies `∇²(λᵀF)`), plus the barrier's
//!   primal-dual diagonal; inertia correction by a uniform `δ I` until every `R̄_k` of the
//!   recursion is positive definite (IPOPT's rules for raising and lowering `δ`).
//! * Monotone (Fiacco–McCormick) barrier update, fraction-to-boundary rule.
//! * Line search on the ℓ₁ merit `φ = J − μ Σ ln s + ν Σ ‖c_k‖₁` with a penalty update that keeps
//!   the step a descent direction, and a second-order correction against the Maratos effect.

use super::riccati::{self, QpInterval, QpNode};
use super::{KktResiduals, SolveError, SolveReport, SolveStatus, SolverSettings, Start, Timing};
use crate::model::{DiscreteModel, StepDerivatives};
use crate::ocp::Ocp;
use nalgebra::{SMatrix, SVector};
use std::time::Instant;

/// Safeguard of the bound multipliers: `z ∈ \[μ/(κ s), κ μ/s\]` (IPOPT's `κ_Σ`).
const KAPPA_SIGMA: f64 = 1e10;
/// Scale of IPOPT's stationarity scaling `s_d`.
const S_MAX: f64 = 100.0;

/// Multipliers and slacks of box bounds on one vector variable.
#[derive(Clone, Copy, Debug)]
struct Bounds<const N: usize> {
    zl: SVector<f64, N>,
    zu: SVector<f64, N>,
}

impl<const N: usize> Default for Bounds<N> {
    fn default() -> Self {
        Self {
            zl: SVector::zeros(),
            zu: SVector::zeros(),
        }
    }
}

/// Pushes `w` strictly inside `\[lo, hi\]` (IPOPT's `bound_push`/`bound_frac` = 1e-2).
fn push_inside<const N: usize>(
    w: &mut SVector<f64, N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
) {
    for i in 0..N {
        let width = hi[i] - lo[i];
        if lo[i].is_finite() {
            let p = (1e-2 * lo[i].abs().max(1.0)).min(1e-2 * width);
            w[i] = w[i].max(lo[i] + p);
        }
        if hi[i].is_finite() {
            let p = (1e-2 * hi[i].abs().max(1.0)).min(1e-2 * width);
            w[i] = w[i].min(hi[i] - p);
        }
    }
}

impl<const N: usize> Bounds<N> {
    /// Centred multipliers `z = μ/s` for finite bounds, zero otherwise.
    fn centre(&mut self, w: &SVector<f64, N>, lo: &SVector<f64, N>, hi: &SVector<f64, N>, mu: f64) {
        for i in 0..N {
            self.zl[i] = if lo[i].is_finite() {
                mu / (w[i] - lo[i])
            } else {
                0.0
            };
            self.zu[i] = if hi[i].is_finite() {
                mu / (hi[i] - w[i])
            } else {
                0.0
            };
        }
    }

    /// Ensures finite bounds carry a positive multiplier (after a warm-start shift).
    fn floor(&mut self, w: &SVector<f64, N>, lo: &SVector<f64, N>, hi: &SVector<f64, N>, mu: f64) {
        for i in 0..N {
            if lo[i].is_finite() {
                self.zl[i] = self.zl[i].max(1e-2 * mu / (w[i] - lo[i]));
            } else {
                self.zl[i] = 0.0;
            }
            if hi[i].is_finite() {
                self.zu[i] = self.zu[i].max(1e-2 * mu / (hi[i] - w[i]));
            } else {
                self.zu[i] = 0.0;
            }
        }
    }

    /// Primal-dual barrier Hessian diagonal `Σ` and barrier gradient.
    fn barrier(
        &self,
        w: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
    ) -> (SVector<f64, N>, SVector<f64, N>) {
        let mut sigma = SVector::<f64, N>::zeros();
        let mut grad = SVector::<f64, N>::zeros();
        for i in 0..N {
            if lo[i].is_finite() {
                let s = w[i] - lo[i];
                sigma[i] += self.zl[i] / s;
                grad[i] -= mu / s;
            }
            if hi[i].is_finite() {
                let s = hi[i] - w[i];
                sigma[i] += self.zu[i] / s;
                grad[i] += mu / s;
            }
        }
        (sigma, grad)
    }

    /// `−μ Σ ln s`.
    fn barrier_value(
        w: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
    ) -> f64 {
        // One logarithm of the product of the slacks instead of one per slack (the line search
        // evaluates this for every trial point); the per-slack sum is the fallback when the
        // product leaves the comfortable range of f64.
        let mut product = 1.0;
        for i in 0..N {
            if lo[i].is_finite() {
                product *= w[i] - lo[i];
            }
            if hi[i].is_finite() {
                product *= hi[i] - w[i];
            }
        }
        if product > 1e-280 && product < 1e280 {
            return -mu * product.ln();
        }
        let mut v = 0.0;
        for i in 0..N {
            if lo[i].is_finite() {
                v -= mu * (w[i] - lo[i]).ln();
            }
            if hi[i].is_finite() {
                v -= mu * (hi[i] - w[i]).ln();
            }
        }
        v
    }

    /// Multiplier steps for a primal step `dw`.
    /// `corr` holds Mehrotra's second-order terms `Δz_aff Δs_aff` (zero for a plain step).
    fn step(
        &self,
        w: &SVector<f64, N>,
        dw: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
        corr: &Bounds<N>,
    ) -> Bounds<N> {
        let mut d = Bounds::default();
        for i in 0..N {
            if lo[i].is_finite() {
                let s = w[i] - lo[i];
                d.zl[i] = (mu - corr.zl[i]) / s - self.zl[i] - self.zl[i] / s * dw[i];
            }
            if hi[i].is_finite() {
                let s = hi[i] - w[i];
                d.zu[i] = (mu - corr.zu[i]) / s - self.zu[i] + self.zu[i] / s * dw[i];
            }
        }
        d
    }

    /// Corrector terms `Δz Δs` of a predictor step, and the shift they make in the condensed
    /// gradient (`+c_l/s_l − c_u/s_u`).
    fn corrector(
        w: &SVector<f64, N>,
        dw: &SVector<f64, N>,
        dz: &Bounds<N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
    ) -> (Bounds<N>, SVector<f64, N>) {
        let mut c = Bounds::default();
        let mut g = SVector::<f64, N>::zeros();
        for i in 0..N {
            if lo[i].is_finite() {
                c.zl[i] = dz.zl[i] * dw[i];
                g[i] += c.zl[i] / (w[i] - lo[i]);
            }
            if hi[i].is_finite() {
                c.zu[i] = -dz.zu[i] * dw[i];
                g[i] -= c.zu[i] / (hi[i] - w[i]);
            }
        }
        (c, g)
    }

    /// Largest primal step in (0, 1] keeping slacks above `(1 − τ)` of their value.
    fn max_primal_step(
        w: &SVector<f64, N>,
        dw: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        tau: f64,
        mut alpha: f64,
    ) -> f64 {
        for i in 0..N {
            if lo[i].is_finite() && dw[i] < 0.0 {
                alpha = alpha.min(-tau * (w[i] - lo[i]) / dw[i]);
            }
            if hi[i].is_finite() && dw[i] > 0.0 {
                alpha = alpha.min(tau * (hi[i] - w[i]) / dw[i]);
            }
        }
        alpha
    }

    /// Largest dual step keeping multipliers above `(1 − τ)` of their value.
    fn max_dual_step(&self, dz: &Bounds<N>, tau: f64, mut alpha: f64) -> f64 {
        for i in 0..N {
            if dz.zl[i] < 0.0 {
                alpha = alpha.min(-tau * self.zl[i] / dz.zl[i]);
            }
            if dz.zu[i] < 0.0 {
                alpha = alpha.min(-tau * self.zu[i] / dz.zu[i]);
            }
        }
        alpha
    }

    /// `z += α dz`, then the `κ_Σ` safeguard.
    fn update(
        &mut self,
        dz: &Bounds<N>,
        alpha: f64,
        w: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
    ) {
        for i in 0..N {
            if lo[i].is_finite() {
                let s = w[i] - lo[i];
                let z = self.zl[i] + alpha * dz.zl[i];
                self.zl[i] = z.clamp(mu / (KAPPA_SIGMA * s), KAPPA_SIGMA * mu / s);
            }
            if hi[i].is_finite() {
                let s = hi[i] - w[i];
                let z = self.zu[i] + alpha * dz.zu[i];
                self.zu[i] = z.clamp(mu / (KAPPA_SIGMA * s), KAPPA_SIGMA * mu / s);
            }
        }
    }

    /// `max |z s − μ|`, and `Σ z`.
    fn complementarity(
        &self,
        w: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
    ) -> (f64, f64) {
        let mut err: f64 = 0.0;
        let mut sum = 0.0;
        for i in 0..N {
            if lo[i].is_finite() {
                err = err.max((self.zl[i] * (w[i] - lo[i]) - mu).abs());
                sum += self.zl[i];
            }
            if hi[i].is_finite() {
                err = err.max((self.zu[i] * (hi[i] - w[i]) - mu).abs());
                sum += self.zu[i];
            }
        }
        (err, sum)
    }

    fn count(lo: &SVector<f64, N>, hi: &SVector<f64, N>) -> usize {
        lo.iter().filter(|v| v.is_finite()).count() + hi.iter().filter(|v| v.is_finite()).count()
    }
}

/// A snapshot of a primal-dual iterate: what a warm start needs.
#[derive(Clone, Debug, PartialEq)]
pub struct Iterate<const NX: usize, const NU: usize> {
    /// States `x_0 … x_H`.
    pub x: Vec<SVector<f64, NX>>,
    /// Inputs `u_0 … u_{H−1}`.
    pub u: Vec<SVector<f64, NU>>,
    /// Dynamics multipliers (index 0 unused).
    pub lam: Vec<SVector<f64, NX>>,
    /// Lower and upper input-bound multipliers per interval.
    pub z_input: Vec<[SVector<f64, NU>; 2]>,
    /// Lower and upper state-bound multipliers per node.
    pub z_state: Vec<[SVector<f64, NX>; 2]>,
    /// First node a shift held past the horizon (`usize::MAX`: none): a warm start from this
    /// iterate re-simulates the states from there.
    pub held_from: usize,
}

impl<const NX: usize, const NU: usize> Iterate<NX, NU> {
    /// Shifts every trajectory forward by `nodes` (fractions allowed), as [`Solver::shift`].
    pub fn shift(&mut self, nodes: f64) {
        if !(nodes.is_finite() && nodes > 0.0) {
            return;
        }
        shift_in_place(&mut self.x, nodes);
        shift_in_place(&mut self.u, nodes);
        if self.lam.len() > 1 {
            shift_in_place(&mut self.lam[1..], nodes);
        }
        shift_pairs(&mut self.z_input, nodes);
        if self.z_state.len() > 1 {
            shift_pairs(&mut self.z_state[1..], nodes);
        }
        self.held_from = self.held_from.min(first_held_node(self.u.len(), nodes));
    }
}

/// The interior-point solver: settings, workspace and the current primal-dual iterate.
///
/// Create once per horizon and reuse: solves do not allocate (buffers are resized only when the
/// horizon changes), and the iterate left by a solve is the warm start of the next.
#[derive(Clone, Debug)]
pub struct Solver<const NX: usize, const NU: usize> {
    settings: SolverSettings,
    horizon: usize,
    has_iterate: bool,
    // Iterate.
    x: Vec<SVector<f64, NX>>,
    u: Vec<SVector<f64, NU>>,
    lam: Vec<SVector<f64, NX>>,
    zu_bounds: Vec<Bounds<NU>>,
    zx_bounds: Vec<Bounds<NX>>,
    // Workspace.
    der: Vec<StepDerivatives<NX, NU>>,
    next: Vec<SVector<f64, NX>>,
    qp_intervals: Vec<QpInterval<NX, NU>>,
    qp_nodes: Vec<QpNode<NX>>,
    dx: Vec<SVector<f64, NX>>,
    du: Vec<SVector<f64, NU>>,
    lam_qp: Vec<SVector<f64, NX>>,
    dzu: Vec<Bounds<NU>>,
    dzx: Vec<Bounds<NX>>,
    trial_x: Vec<SVector<f64, NX>>,
    trial_u: Vec<SVector<f64, NU>>,
    saved_d: Vec<SVector<f64, NX>>,
    corr_u: Vec<Bounds<NU>>,
    corr_x: Vec<Bounds<NX>>,
    saved_r: Vec<SVector<f64, NU>>,
    saved_q: Vec<SVector<f64, NX>>,
    dir_dx: Vec<SVector<f64, NX>>,
    dir_du: Vec<SVector<f64, NU>>,
    dir_lam: Vec<SVector<f64, NX>>,
    last_delta: f64,
    rti_mu: Option<f64>,
    /// First node that the last shift had to hold past the horizon (`horizon + 1`: none); the
    /// next warm start re-simulates the states from there with the model.
    held_from: usize,
}

impl<const NX: usize, const NU: usize> Solver<NX, NU> {
    /// A solver for problems of `horizon` intervals; the settings are validated here.
    pub fn new(settings: SolverSettings, horizon: usize) -> Result<Self, SolveError> {
        settings.validate()?;
        let mut s = Self {
            settings,
            horizon: 0,
            has_iterate: false,
            x: Vec::new(),
            u: Vec::new(),
            lam: Vec::new(),
            zu_bounds: Vec::new(),
            zx_bounds: Vec::new(),
            der: Vec::new(),
            next: Vec::new(),
            qp_intervals: Vec::new(),
            qp_nodes: Vec::new(),
            dx: Vec::new(),
            du: Vec::new(),
            lam_qp: Vec::new(),
            dzu: Vec::new(),
            dzx: Vec::new(),
            trial_x: Vec::new(),
            trial_u: Vec::new(),
            saved_d: Vec::new(),
            corr_u: Vec::new(),
            corr_x: Vec::new(),
            saved_r: Vec::new(),
            saved_q: Vec::new(),
            dir_dx: Vec::new(),
            dir_du: Vec::new(),
            dir_lam: Vec::new(),
            last_delta: 0.0,
            rti_mu: None,
            held_from: usize::MAX,
        };
        s.resize(horizon);
        Ok(s)
    }

    /// The settings in force.
    pub fn settings(&self) -> &SolverSettings {
        &self.settings
    }

    /// Planned states `x_0 … x_H` of the current iterate.
    pub fn states(&self) -> &[SVector<f64, NX>] {
        &self.x
    }

    /// Planned inputs `u_0 … u_{H−1}` of the current iterate.
    pub fn inputs(&self) -> &[SVector<f64, NU>] {
        &self.u
    }

    /// Dynamics multipliers `λ_1 … λ_H` (index 0 unused), sign convention
    /// `L = J + Σ λ_{k+1}ᵀ (F(x_k, u_k) − x_{k+1}) − z_lᵀ(w − lo) − z_uᵀ(hi − w)`.
    pub fn multipliers(&self) -> &[SVector<f64, NX>] {
        &self.lam
    }

    /// Lower and upper input-bound multipliers of interval `k`.
    pub fn input_bound_multipliers(&self, k: usize) -> (SVector<f64, NU>, SVector<f64, NU>) {
        (self.zu_bounds[k].zl, self.zu_bounds[k].zu)
    }

    /// Whether the solver holds an iterate to warm-start from.
    pub fn has_iterate(&self) -> bool {
        self.has_iterate
    }

    /// Forgets the iterate: the next [`Start::Warm`] solve starts cold.
    pub fn reset(&mut self) {
        self.has_iterate = false;
        self.rti_mu = None;
        self.last_delta = 0.0;
    }

    /// A copy of the current iterate (`None` if there is none).
    pub fn iterate(&self) -> Option<Iterate<NX, NU>> {
        self.has_iterate.then(|| Iterate {
            x: self.x.clone(),
            u: self.u.clone(),
            lam: self.lam.clone(),
            z_input: self.zu_bounds.iter().map(|b| [b.zl, b.zu]).collect(),
            z_state: self.zx_bounds.iter().map(|b| [b.zl, b.zu]).collect(),
            held_from: self.held_from,
        })
    }

    /// Replaces the iterate (for a [`Start::Warm`] solve). Ignored if its horizon differs.
    pub fn set_iterate(&mut self, it: &Iterate<NX, NU>) {
        let h = self.horizon;
        if it.x.len() != h + 1 || it.u.len() != h || it.lam.len() != h + 1 {
            return;
        }
        if it.z_input.len() != h || it.z_state.len() != h + 1 {
            return;
        }
        self.x.copy_from_slice(&it.x);
        self.u.copy_from_slice(&it.u);
        self.lam.copy_from_slice(&it.lam);
        for (b, z) in self.zu_bounds.iter_mut().zip(&it.z_input) {
            b.zl = z[0];
            b.zu = z[1];
        }
        for (b, z) in self.zx_bounds.iter_mut().zip(&it.z_state) {
            b.zl = z[0];
            b.zu = z[1];
        }
        self.has_iterate = true;
        self.rti_mu = None;
        self.held_from = it.held_from;
    }

    /// Sets the iterate's trajectory (e.g. a guess from elsewhere); multipliers are reset.
    pub fn set_guess(&mut self, x: &[SVector<f64, NX>], u: &[SVector<f64, NU>]) {
        let h = self.horizon;
        for k in 0..=h {
            self.x[k] = x[k.min(x.len().saturating_sub(1))];
        }
        for k in 0..h {
            self.u[k] = u[k.min(u.len().saturating_sub(1))];
        }
        for l in self.lam.iter_mut() {
            *l = SVector::zeros();
        }
        for b in self.zu_bounds.iter_mut() {
            *b = Bounds::default();
        }
        for b in self.zx_bounds.iter_mut() {
            *b = Bounds::default();
        }
        self.has_iterate = true;
        self.held_from = usize::MAX;
    }

    /// Shifts the iterate forward by `nodes` (a fraction of an interval allowed, e.g. 0.5 when
    /// the loop steps half an interval): every trajectory is linearly interpolated at
    /// `k + nodes`, and held at its last value past the horizon. Multipliers included.
    pub fn shift(&mut self, nodes: f64) {
        if !(self.has_iterate && nodes.is_finite() && nodes > 0.0) {
            return;
        }
        shift_in_place(&mut self.x, nodes);
        shift_in_place(&mut self.u, nodes);
        shift_in_place(&mut self.lam[1..], nodes);
        shift_bounds(&mut self.zu_bounds, nodes);
        shift_bounds(&mut self.zx_bounds[1..], nodes);
        self.rti_mu = None;
        self.held_from = self.held_from.min(first_held_node(self.horizon, nodes));
    }

    fn resize(&mut self, h: usize) {
        if self.horizon == h {
            return;
        }
        self.horizon = h;
        self.has_iterate = false;
        self.x = vec![SVector::zeros(); h + 1];
        self.u = vec![SVector::zeros(); h];
        self.lam = vec![SVector::zeros(); h + 1];
        self.zu_bounds = vec![Bounds::default(); h];
        self.zx_bounds = vec![Bounds::default(); h + 1];
        self.der = vec![StepDerivatives::default(); h];
        self.next = vec![SVector::zeros(); h];
        self.qp_intervals = vec![QpInterval::default(); h];
        self.qp_nodes = vec![QpNode::default(); h + 1];
        self.dx = vec![SVector::zeros(); h + 1];
        self.du = vec![SVector::zeros(); h];
        self.lam_qp = vec![SVector::zeros(); h + 1];
        self.dzu = vec![Bounds::default(); h];
        self.dzx = vec![Bounds::default(); h + 1];
        self.trial_x = vec![SVector::zeros(); h + 1];
        self.trial_u = vec![SVector::zeros(); h];
        self.saved_d = vec![SVector::zeros(); h];
        self.corr_u = vec![Bounds::default(); h];
        self.corr_x = vec![Bounds::default(); h + 1];
        self.saved_r = vec![SVector::zeros(); h];
        self.saved_q = vec![SVector::zeros(); h + 1];
        self.dir_dx = vec![SVector::zeros(); h + 1];
        self.dir_du = vec![SVector::zeros(); h];
        self.dir_lam = vec![SVector::zeros(); h + 1];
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
                .max(self.settings.tolerance / 10.0)
        } else {
            self.settings.mu_init
        };
        if warm {
            self.x[0] = *ocp.initial_state();
            if self.held_from <= h {
                // A held state past the horizon leaves a defect of half an interval's motion
                // (and a stationarity error from the terminal cost): roll the model forward
                // over the held nodes instead, and give the terminal node the multiplier its
                // stationarity asks for.
                let model = ocp.model();
                for k in self.held_from..=h {
                    self.x[k] = model.step(&self.x[k - 1], &self.u[k - 1]);
                }
                let zb = &self.zx_bounds[h];
                self.lam[h] = 2.0
                    * ocp.state_weights()[h].component_mul(&(self.x[h] - ocp.state_refs()[h]))
                    - zb.zl
                    + zb.zu;
            }
            for k in 0..h {
                push_inside(&mut self.u[k], ulo, uhi);
                self.zu_bounds[k].floor(&self.u[k], ulo, uhi, mu);
            }
            for k in 1..=h {
                push_inside(&mut self.x[k], xlo, xhi);
                self.zx_bounds[k].floor(&self.x[k], xlo, xhi, mu);
            }
        } else {
            let x0 = *ocp.initial_state();
            for k in 0..=h {
                self.x[k] = x0;
                self.lam[k] = SVector::zeros();
            }
            for k in 1..=h {
                push_inside(&mut self.x[k], xlo, xhi);
                let xk = self.x[k];
                self.zx_bounds[k].centre(&xk, xlo, xhi, mu);
            }
            for k in 0..h {
                self.u[k] = ocp.input_refs()[k];
                push_inside(&mut self.u[k], ulo, uhi);
                let uk = self.u[k];
                self.zu_bounds[k].centre(&uk, ulo, uhi, mu);
            }
        }
        self.has_iterate = true;
        self.held_from = usize::MAX;
        mu
    }

    /// Model derivatives at the iterate; returns false on a non-finite value.
    fn evaluate<M: DiscreteModel<NX, NU>>(&mut self, ocp: &Ocp<M, NX, NU>) -> bool {
        let model = ocp.model();
        let mut finite = true;
        for k in 0..self.horizon {
            self.next[k] = model.linearize_second_order(
                &self.x[k],
                &self.u[k],
                &self.lam[k + 1],
                &mut self.der[k],
            );
            // One sum per stage: NaN and ±∞ propagate through it (so does an overflow, which is
            // as unusable), and a sum vectorises where per-entry tests do not.
            let d = &self.der[k];
            let sum = lane_sum(self.next[k].as_slice())
                + lane_sum(d.a.as_slice())
                + lane_sum(d.b.as_slice())
                + lane_sum(d.hxx.as_slice())
                + lane_sum(d.hxu.as_slice())
                + lane_sum(d.huu.as_slice());
            finite &= sum.is_finite();
        }
        finite
    }

    /// The scaled KKT error of the barrier problem for `mu`, given the residuals at μ = 0
    /// (only the complementarity changes with μ: one cheap pass over the bounds).
    fn barrier_error<M: DiscreteModel<NX, NU>>(
        &self,
        ocp: &Ocp<M, NX, NU>,
        mu: f64,
        base: &KktResiduals,
        s_c: f64,
    ) -> f64 {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let mut compl: f64 = 0.0;
        for k in 0..self.horizon {
            compl = compl.max(
                self.zu_bounds[k]
                    .complementarity(&self.u[k], ulo, uhi, mu)
                    .0,
            );
            compl = compl.max(
                self.zx_bounds[k + 1]
                    .complementarity(&self.x[k + 1], xlo, xhi, mu)
                    .0,
            );
        }
        let e = base.stationarity_scaled.max(base.defects).max(compl / s_c);
        if e.is_nan() {
            f64::INFINITY
        } else {
            e
        }
    }

    /// KKT residuals at the iterate for barrier parameter `mu`, and the complementarity scale.
    fn kkt<M: DiscreteModel<NX, NU>>(&self, ocp: &Ocp<M, NX, NU>, mu: f64) -> (KktResiduals, f64) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let h = self.horizon;
        let mut stat: f64 = 0.0;
        let mut defect: f64 = 0.0;
        let mut compl: f64 = 0.0;
        let mut lam_sum = 0.0;
        let mut z_sum = 0.0;
        for k in 0..h {
            let e = self.u[k] - ocp.input_refs()[k];
            let zb = &self.zu_bounds[k];
            let g = 2.0 * ocp.input_weights()[k].component_mul(&e)
                + self.der[k].b.tr_mul(&self.lam[k + 1])
                - zb.zl
                + zb.zu;
            stat = stat.max(g.amax());
            defect = defect.max((self.next[k] - self.x[k + 1]).amax());
            let (c, s) = zb.complementarity(&self.u[k], ulo, uhi, mu);
            compl = compl.max(c);
            z_sum += s;
        }
        for k in 1..=h {
            let e = self.x[k] - ocp.state_refs()[k];
            let zb = &self.zx_bounds[k];
            let mut g =
                2.0 * ocp.state_weights()[k].component_mul(&e) - self.lam[k] - zb.zl + zb.zu;
            if k < h {
                g += self.der[k].a.tr_mul(&self.lam[k + 1]);
            }
            stat = stat.max(g.amax());
            lam_sum += self.lam[k].abs().sum();
            let (c, s) = zb.complementarity(&self.x[k], xlo, xhi, mu);
            compl = compl.max(c);
            z_sum += s;
        }
        let n_bounds = h * Bounds::<NU>::count(ulo, uhi) + h * Bounds::<NX>::count(xlo, xhi);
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

    /// Fills the QP data (Hessian blocks with barrier diagonal, gradients, linearised dynamics).
    fn build_qp<M: DiscreteModel<NX, NU>>(&mut self, ocp: &Ocp<M, NX, NU>, mu: f64) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let h = self.horizon;
        for k in 0..h {
            let st = &mut self.qp_intervals[k];
            let der = &self.der[k];
            let wu = &ocp.input_weights()[k];
            let (sigma, bgrad) = self.zu_bounds[k].barrier(&self.u[k], ulo, uhi, mu);
            st.a = der.a;
            st.b = der.b;
            st.d = self.next[k] - self.x[k + 1];
            st.r_mat = der.huu;
            for i in 0..NU {
                st.r_mat[(i, i)] += 2.0 * wu[i] + sigma[i];
            }
            st.s_mat = der.hxu.transpose();
            st.r_vec = 2.0 * wu.component_mul(&(self.u[k] - ocp.input_refs()[k])) + bgrad;
        }
        for k in 1..=h {
            let node = &mut self.qp_nodes[k];
            let wx = &ocp.state_weights()[k];
            let (sigma, bgrad) = self.zx_bounds[k].barrier(&self.x[k], xlo, xhi, mu);
            node.q_mat = if k < h {
                self.der[k].hxx
            } else {
                SMatrix::zeros()
            };
            for i in 0..NX {
                node.q_mat[(i, i)] += 2.0 * wx[i] + sigma[i];
            }
            node.q_vec = 2.0 * wx.component_mul(&(self.x[k] - ocp.state_refs()[k])) + bgrad;
        }
    }

    /// Factorises with inertia correction; returns the regularisation used.
    fn factorize(&mut self) -> Option<f64> {
        // While the regularisation decays from a previous correction, the unregularised
        // factorisation almost always fails again: try the decayed value first and come back to
        // δ = 0 once it is negligible (saves a wasted sweep per regularised iteration).
        let decayed = self.last_delta / 3.0;
        let try_decayed = decayed >= REGULARIZATION_RETRY_ZERO;
        if try_decayed {
            if riccati::factorize(&mut self.qp_intervals, &mut self.qp_nodes, decayed).is_ok() {
                self.last_delta = decayed;
                return Some(decayed);
            }
            // A smaller δ (0 included) cannot succeed where a larger one failed.
        } else if riccati::factorize(&mut self.qp_intervals, &mut self.qp_nodes, 0.0).is_ok() {
            return Some(0.0);
        }
        let first = self.last_delta == 0.0;
        let mut delta = if first {
            self.settings.regularization_init
        } else if try_decayed {
            decayed * 8.0
        } else {
            decayed.max(1e-20)
        };
        loop {
            if riccati::factorize(&mut self.qp_intervals, &mut self.qp_nodes, delta).is_ok() {
                self.last_delta = delta;
                return Some(delta);
            }
            delta *= if first { 100.0 } else { 8.0 };
            if delta > self.settings.regularization_max {
                return None;
            }
        }
    }

    /// Merit `J − μ Σ ln s + ν Σ‖c‖₁` at the trial point; also returns `Σ‖c‖₁`.
    fn merit_at_trial<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        mu: f64,
        nu: f64,
    ) -> (f64, f64) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let model = ocp.model();
        let mut theta = 0.0;
        let mut barrier = 0.0;
        for k in 0..self.horizon {
            let f = model.step(&self.trial_x[k], &self.trial_u[k]);
            let c = f - self.trial_x[k + 1];
            // Keep the trial's defect: the second-order correction needs it.
            self.saved_d[k] = c;
            theta += c.abs().sum();
            barrier += Bounds::<NU>::barrier_value(&self.trial_u[k], ulo, uhi, mu);
            barrier += Bounds::<NX>::barrier_value(&self.trial_x[k + 1], xlo, xhi, mu);
        }
        let j = ocp.objective(&self.trial_x, &self.trial_u);
        let phi = j + barrier + nu * theta;
        (if phi.is_nan() { f64::INFINITY } else { phi }, theta)
    }

    fn current_merit<M: DiscreteModel<NX, NU>>(
        &self,
        ocp: &Ocp<M, NX, NU>,
        mu: f64,
        nu: f64,
    ) -> (f64, f64) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let mut theta = 0.0;
        let mut barrier = 0.0;
        for k in 0..self.horizon {
            theta += (self.next[k] - self.x[k + 1]).abs().sum();
            barrier += Bounds::<NU>::barrier_value(&self.u[k], ulo, uhi, mu);
            barrier += Bounds::<NX>::barrier_value(&self.x[k + 1], xlo, xhi, mu);
        }
        (
            ocp.objective(&self.x, &self.u) + barrier + nu * theta,
            theta,
        )
    }

    /// Largest primal step by the fraction-to-boundary rule, for the step in `dx`, `du`.
    fn max_primal<M: DiscreteModel<NX, NU>>(&self, ocp: &Ocp<M, NX, NU>, tau: f64) -> f64 {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let mut a = 1.0;
        for k in 0..self.horizon {
            a = Bounds::max_primal_step(&self.u[k], &self.du[k], ulo, uhi, tau, a);
            a = Bounds::max_primal_step(&self.x[k + 1], &self.dx[k + 1], xlo, xhi, tau, a);
        }
        a
    }

    /// Multiplier steps for the primal step in `dx`, `du`; returns the largest dual step.
    fn dual_steps<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        mu: f64,
        tau: f64,
    ) -> f64 {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let mut a = 1.0;
        for k in 0..self.horizon {
            self.dzu[k] =
                self.zu_bounds[k].step(&self.u[k], &self.du[k], ulo, uhi, mu, &self.corr_u[k]);
            a = self.zu_bounds[k].max_dual_step(&self.dzu[k], tau, a);
            self.dzx[k + 1] = self.zx_bounds[k + 1].step(
                &self.x[k + 1],
                &self.dx[k + 1],
                xlo,
                xhi,
                mu,
                &self.corr_x[k + 1],
            );
            a = self.zx_bounds[k + 1].max_dual_step(&self.dzx[k + 1], tau, a);
        }
        a
    }

    fn save_direction(&mut self) {
        self.dir_dx.copy_from_slice(&self.dx);
        self.dir_du.copy_from_slice(&self.du);
        self.dir_lam.copy_from_slice(&self.lam_qp);
    }

    fn load_direction(&mut self) {
        self.dx.copy_from_slice(&self.dir_dx);
        self.du.copy_from_slice(&self.dir_du);
        self.lam_qp.copy_from_slice(&self.dir_lam);
    }

    fn clear_corrector(&mut self) {
        for c in self.corr_u.iter_mut() {
            *c = Bounds::default();
        }
        for c in self.corr_x.iter_mut() {
            *c = Bounds::default();
        }
    }

    /// Mehrotra's corrector: from the predictor step in `dx`, `du` (and its multiplier steps in
    /// `dzu`, `dzx`), re-solve with the complementarity target `μ − Δz Δs` using the same
    /// factorisation. The QP's gradient vectors are restored afterwards (the merit function
    /// uses the true barrier gradient).
    fn apply_corrector<M: DiscreteModel<NX, NU>>(&mut self, ocp: &Ocp<M, NX, NU>) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        let h = self.horizon;
        for k in 0..h {
            let (c, g) = Bounds::corrector(&self.u[k], &self.du[k], &self.dzu[k], ulo, uhi);
            self.corr_u[k] = c;
            self.saved_r[k] = self.qp_intervals[k].r_vec;
            self.qp_intervals[k].r_vec += g;
            let (c, g) =
                Bounds::corrector(&self.x[k + 1], &self.dx[k + 1], &self.dzx[k + 1], xlo, xhi);
            self.corr_x[k + 1] = c;
            self.saved_q[k + 1] = self.qp_nodes[k + 1].q_vec;
            self.qp_nodes[k + 1].q_vec += g;
        }
        riccati::refactor_vectors(&mut self.qp_intervals, &mut self.qp_nodes);
        riccati::solve_forward(
            &self.qp_intervals,
            &self.qp_nodes,
            &SVector::zeros(),
            &mut self.dx,
            &mut self.du,
            &mut self.lam_qp,
        );
        for k in 0..h {
            self.qp_intervals[k].r_vec = self.saved_r[k];
            self.qp_nodes[k + 1].q_vec = self.saved_q[k + 1];
        }
    }

    fn set_trial(&mut self, alpha: f64) {
        for k in 0..=self.horizon {
            self.trial_x[k] = self.x[k] + self.dx[k] * alpha;
        }
        for k in 0..self.horizon {
            self.trial_u[k] = self.u[k] + self.du[k] * alpha;
        }
    }

    /// Accepts the trial point with primal step `alpha` (multipliers λ too) and dual step `alpha_z`.
    fn accept<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        alpha: f64,
        alpha_z: f64,
        mu: f64,
    ) {
        let (ulo, uhi) = ocp.input_bounds();
        let (xlo, xhi) = ocp.state_bounds();
        for k in 0..=self.horizon {
            self.x[k] = self.trial_x[k];
        }
        for k in 0..self.horizon {
            self.u[k] = self.trial_u[k];
        }
        for k in 1..=self.horizon {
            let l = self.lam[k];
            self.lam[k] = l + (self.lam_qp[k] - l) * alpha;
        }
        for k in 0..self.horizon {
            let dz = self.dzu[k];
            self.zu_bounds[k].update(&dz, alpha_z, &self.u[k], ulo, uhi, mu);
            let dz = self.dzx[k + 1];
            self.zx_bounds[k + 1].update(&dz, alpha_z, &self.x[k + 1], xlo, xhi, mu);
        }
    }

    /// `Σ gᵀdw` and `dwᵀ H dw` for the step in `dx`, `du` (gradients and Hessian of the QP).
    fn step_products(&self) -> (f64, f64) {
        let mut gd = 0.0;
        let mut dhd = 0.0;
        for k in 0..self.horizon {
            let st = &self.qp_intervals[k];
            let du = &self.du[k];
            gd += st.r_vec.dot(du);
            dhd += du.dot(&(st.r_mat * du)) + 2.0 * du.dot(&(st.s_mat * self.dx[k]));
            let node = &self.qp_nodes[k + 1];
            let dx = &self.dx[k + 1];
            gd += node.q_vec.dot(dx);
            dhd += dx.dot(&(node.q_mat * dx));
        }
        (gd, dhd)
    }

    /// Solves the OCP. Bad problem data is an error; every other outcome is a status.
    pub fn solve<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        start: Start,
    ) -> Result<SolveReport, SolveError> {
        ocp.validate()?;
        let t_start = Instant::now();
        self.resize(ocp.horizon());
        let mut timing = Timing::default();
        let s = self.settings.clone();
        let mut mu = self.initialize(ocp, start);
        self.rti_mu = None;
        let mu_min = s.tolerance / 10.0;
        let mut tau = s.tau_min.max(1.0 - mu);
        let mut nu: f64 = 0.0;
        let mut max_reg: f64 = 0.0;
        self.last_delta = 0.0;
        let t = Instant::now();
        let finite = self.evaluate(ocp);
        timing.derivatives += t.elapsed();
        let mut status = if finite {
            None
        } else {
            Some(SolveStatus::NonFinite)
        };
        let mut iterations = 0;
        while status.is_none() {
            let (err0, s_c) = self.kkt(ocp, 0.0);
            if err0.scaled_error <= s.tolerance {
                status = Some(SolveStatus::Converged);
                break;
            }
            if iterations >= s.max_iterations {
                status = Some(limit_status(
                    err0.scaled_error,
                    &s,
                    SolveStatus::MaxIterations,
                ));
                break;
            }
            if let Some(budget) = s.time_budget {
                if t_start.elapsed() >= budget {
                    status = Some(limit_status(err0.scaled_error, &s, SolveStatus::TimeLimit));
                    break;
                }
            }
            // Monotone barrier update: leave a barrier problem once it is solved well enough.
            loop {
                let err_mu = self.barrier_error(ocp, mu, &err0, s_c);
                if mu <= mu_min || err_mu > s.kappa_epsilon * mu {
                    break;
                }
                mu = mu_min.max((s.kappa_mu * mu).min(mu.powf(s.theta_mu)));
                tau = s.tau_min.max(1.0 - mu);
            }
            // Newton step.
            let t = Instant::now();
            self.build_qp(ocp, mu);
            let Some(delta) = self.factorize() else {
                timing.linear_algebra += t.elapsed();
                status = Some(SolveStatus::RegularizationFailed);
                break;
            };
            riccati::solve_forward(
                &self.qp_intervals,
                &self.qp_nodes,
                &SVector::zeros(),
                &mut self.dx,
                &mut self.du,
                &mut self.lam_qp,
            );
            max_reg = max_reg.max(delta);
            timing.linear_algebra += t.elapsed();
            if self.dx.iter().any(|v| !v.iter().all(|e| e.is_finite()))
                || self.du.iter().any(|v| !v.iter().all(|e| e.is_finite()))
            {
                status = Some(SolveStatus::NonFinite);
                break;
            }
            self.clear_corrector();
            let use_corrector = s.corrector && err0.scaled_error <= s.corrector_threshold;
            if use_corrector {
                let t = Instant::now();
                self.dual_steps(ocp, mu, tau);
                self.save_direction();
                self.apply_corrector(ocp);
                timing.linear_algebra += t.elapsed();
                let finite = self.dx.iter().all(|v| v.iter().all(|e| e.is_finite()))
                    && self.du.iter().all(|v| v.iter().all(|e| e.is_finite()));
                if !finite {
                    self.load_direction();
                    self.clear_corrector();
                }
            }
            // Line search.
            let t = Instant::now();
            let (phi0_base, theta0) = self.current_merit(ocp, mu, 0.0);
            if use_corrector && theta0 == 0.0 && self.step_products().0 >= 0.0 {
                // On a feasible point the corrected step must still descend; else use the
                // predictor.
                self.load_direction();
                self.clear_corrector();
            }
            self.save_direction();
            let alpha_max = self.max_primal(ocp, tau);
            let mut alpha_z = self.dual_steps(ocp, mu, tau);
            let (gd, dhd) = self.step_products();
            if theta0 > 0.0 {
                let rho = 0.1;
                let nu_trial = (gd + 0.5 * dhd.max(0.0)) / ((1.0 - rho) * theta0);
                if nu < nu_trial {
                    nu = nu_trial + 1.0;
                }
            }
            let phi0 = phi0_base + nu * theta0;
            let slope = gd - nu * theta0;
            let slack = 10.0 * f64::EPSILON * phi0.abs();
            let mut alpha = alpha_max;
            let mut accepted = false;
            for trial in 0..s.max_backtracks {
                self.set_trial(alpha);
                let (phi, theta) = self.merit_at_trial(ocp, mu, nu);
                if phi <= phi0 + s.armijo * alpha * slope.min(0.0) + slack {
                    accepted = true;
                    break;
                }
                if trial == 0 && s.second_order_correction && theta >= theta0 && theta > 0.0 {
                    if let Some(az) =
                        self.second_order_correction(ocp, alpha, tau, mu, nu, phi0, slope)
                    {
                        accepted = true;
                        alpha = 1.0;
                        alpha_z = az;
                        break;
                    }
                    // Restore the plain step's feed-forward terms for the backtracking.
                    self.restore_step(ocp, mu);
                }
                alpha *= 0.5;
            }
            timing.line_search += t.elapsed();
            if !accepted {
                status = Some(SolveStatus::LineSearchFailed);
                break;
            }
            if s.verbose {
                eprintln!(
                    "iter {iterations:3}  err {:.2e} (stat {:.1e} defect {:.1e} compl {:.1e})  mu {mu:.1e}  alpha {alpha:.3e} (max {alpha_max:.3e})  alpha_z {alpha_z:.3e}  delta {delta:.1e}  nu {nu:.1e}",
                    err0.scaled_error, err0.stationarity, err0.defects, err0.complementarity
                );
            }
            self.accept(ocp, alpha, alpha_z, mu);
            iterations += 1;
            let t = Instant::now();
            if !self.evaluate(ocp) {
                status = Some(SolveStatus::NonFinite);
            }
            timing.derivatives += t.elapsed();
        }
        let (kkt, _) = self.kkt(ocp, 0.0);
        timing.total = t_start.elapsed();
        Ok(SolveReport {
            status: status.unwrap_or(SolveStatus::MaxIterations),
            iterations,
            objective: ocp.objective(&self.x, &self.u),
            kkt,
            mu,
            max_regularization: max_reg,
            timing,
        })
    }

    /// Second-order correction: re-solve with the defect at the trial point folded into the
    /// linearised dynamics (same factorisation). Accepts into `trial_*` and returns true when the
    /// corrected point passes the Armijo test, with the dual step length for it.
    #[allow(clippy::too_many_arguments)]
    fn second_order_correction<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
        alpha: f64,
        tau: f64,
        mu: f64,
        nu: f64,
        phi0: f64,
        slope: f64,
    ) -> Option<f64> {
        let h = self.horizon;
        // c_soc = α c(w) + c(w + α dw): saved_d holds the trial's defect.
        for k in 0..h {
            let d0 = self.next[k] - self.x[k + 1];
            self.qp_intervals[k].d = d0 * alpha + self.saved_d[k];
        }
        riccati::refactor_vectors(&mut self.qp_intervals, &mut self.qp_nodes);
        riccati::solve_forward(
            &self.qp_intervals,
            &self.qp_nodes,
            &SVector::zeros(),
            &mut self.dx,
            &mut self.du,
            &mut self.lam_qp,
        );
        let a = self.max_primal(ocp, tau);
        if a < 1.0 {
            return None;
        }
        self.set_trial(1.0);
        let (phi, _) = self.merit_at_trial(ocp, mu, nu);
        if phi
            <= phi0
                + self.settings.armijo * alpha * slope.min(0.0)
                + 10.0 * f64::EPSILON * phi0.abs()
        {
            // Multiplier steps must match the corrected primal step (plain complementarity).
            self.clear_corrector();
            return Some(self.dual_steps(ocp, mu, tau));
        }
        None
    }

    /// Restores the line-search direction after a rejected second-order correction.
    fn restore_step<M: DiscreteModel<NX, NU>>(&mut self, ocp: &Ocp<M, NX, NU>, mu: f64) {
        for k in 0..self.horizon {
            self.qp_intervals[k].d = self.next[k] - self.x[k + 1];
        }
        self.load_direction();
        let tau = self.settings.tau_min.max(1.0 - mu);
        self.dual_steps(ocp, mu, tau);
    }

    /// Real-time iteration, preparation phase: linearise at the current iterate (typically
    /// the shifted previous solution, whose `x_0` is a prediction) and factorise, before the
    /// new state is known.
    pub fn rti_prepare<M: DiscreteModel<NX, NU>>(
        &mut self,
        ocp: &Ocp<M, NX, NU>,
    ) -> Result<(), SolveError> {
        ocp.validate()?;
        self.resize(ocp.horizon());
        if !self.has_iterate {
            self.initialize(ocp, Start::Cold);
        }
        let (ulo, uhi) = ocp.input_bounds();
        let mu = self.settings.rti_mu;
        for k in 0..self.horizon {
            push_inside(&mut self.u[k], ulo, uhi);
            let uk = self.u[k];
            self.zu_bounds[k].floor(&uk, ulo, uhi, mu);
        }
        let (xlo, xhi) = ocp.state_bounds();
        for k in 1..=self.horizon {
            push_inside(&mut self.x[k], xlo, xhi);
            let xk = self.x[k];
            self.zx_bounds[k].floor(&xk, xlo, xhi, mu);
        }
        if !self.evaluate(ocp) {
            self.rti_mu = None;
            return Ok(());
        }
        self.build_qp(ocp, mu);
        self.rti_mu = self.factorize().map(|_| mu);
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
        let Some(mu) = self.rti_mu.take() else {
            if self.has_iterate {
                // Preparation failed (non-finite model output or no regularisation worked):
                // keep the previous plan.
                self.x[0] = *x_init;
                return Ok((SolveStatus::RegularizationFailed, self.u[0]));
            }
            return Err(SolveError::NotPrepared);
        };
        let dx0 = x_init - self.x[0];
        riccati::solve_forward(
            &self.qp_intervals,
            &self.qp_nodes,
            &dx0,
            &mut self.dx,
            &mut self.du,
            &mut self.lam_qp,
        );
        if self.du.iter().any(|v| !v.iter().all(|e| e.is_finite())) {
            return Ok((SolveStatus::NonFinite, self.u[0]));
        }
        let tau = self.settings.tau_min.max(1.0 - mu);
        let alpha = self.settings.rti_step.min(self.max_primal(ocp, tau));
        self.clear_corrector();
        let alpha_z = self.dual_steps(ocp, mu, tau);
        self.set_trial(alpha);
        self.trial_x[0] = *x_init;
        self.accept(ocp, alpha, alpha_z, mu);
        Ok((SolveStatus::Acceptable, self.u[0]))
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
        if !self.has_iterate {
            self.initialize(ocp, Start::Cold);
        }
        if !self.evaluate(ocp) {
            return None;
        }
        self.build_qp(ocp, mu);
        let delta = self.factorize()?;
        riccati::solve_forward(
            &self.qp_intervals,
            &self.qp_nodes,
            &SVector::zeros(),
            &mut self.dx,
            &mut self.du,
            &mut self.lam_qp,
        );
        Some((
            &self.qp_intervals,
            &self.qp_nodes,
            delta,
            &self.dx,
            &self.du,
            &self.lam_qp,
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

/// Below this, a decayed regularisation is dropped and δ = 0 is tried first again.
const REGULARIZATION_RETRY_ZERO: f64 = 1e-3;

/// Sum in eight independent lanes (a serial sum is latency-bound: a quarter of a microsecond
/// per stage for the derivatives' 300 entries).
#[inline]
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

/// First node that a shift by `nodes` holds on a horizon of `h` intervals: those with
/// `k + nodes > h` have nothing to interpolate.
fn first_held_node(h: usize, nodes: f64) -> usize {
    ((h as f64 - nodes).floor() + 1.0).max(1.0) as usize
}

fn limit_status(err: f64, s: &SolverSettings, otherwise: SolveStatus) -> SolveStatus {
    if err <= s.acceptable_tolerance {
        SolveStatus::Acceptable
    } else {
        otherwise
    }
}

/// `v\[k\] ← v(k + s)` by linear interpolation (`lerp(a, b, t)`), holding the last value; in
/// place (reads only indices ≥ k, so ascending order is safe).
fn shift_interpolated<T: Copy>(v: &mut [T], s: f64, lerp: impl Fn(&T, &T, f64) -> T) {
    let n = v.len();
    if n == 0 {
        return;
    }
    let whole = s.floor() as usize;
    let frac = s - s.floor();
    for k in 0..n {
        let i = k + whole;
        v[k] = if i + 1 < n {
            lerp(&v[i], &v[i + 1], frac)
        } else {
            v[n - 1]
        };
    }
}

fn shift_in_place<const N: usize>(v: &mut [SVector<f64, N>], s: f64) {
    shift_interpolated(v, s, |a, b, t| a * (1.0 - t) + b * t);
}

fn shift_bounds<const N: usize>(v: &mut [Bounds<N>], s: f64) {
    shift_interpolated(v, s, |a, b, t| Bounds {
        zl: a.zl * (1.0 - t) + b.zl * t,
        zu: a.zu * (1.0 - t) + b.zu * t,
    });
}

fn shift_pairs<const N: usize>(v: &mut [[SVector<f64, N>; 2]], s: f64) {
    shift_interpolated(v, s, |a, b, t| {
        [a[0] * (1.0 - t) + b[0] * t, a[1] * (1.0 - t) + b[1] * t]
    });
}
