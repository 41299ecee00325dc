//! General costs, added to an [`Ocp`](super::Ocp)'s diagonal least-squares terms.
//!
//! The objective becomes
//!
//! ```text
//! J = (least-squares terms) + Σ_{k=0}^{H−1} ℓ_k(x_k, u_k) + ℓ_H(x_H)
//! ```
//!
//! and the solver puts the exact gradient and Hessian of `ℓ` into its Newton step. Three ways to
//! say `ℓ`:
//! * [`QuadraticCost`]: full weight matrices `Q`, `R`, `S` and a terminal `P` around references;
//! * [`ResidualCost`]: a nonlinear residual `r(k, x, u)` in weighted least squares, `Σ wᵢ rᵢ²`,
//!   differentiated automatically (the exact Hessian, not Gauss–Newton);
//! * any [`AutoDiffCost`] (a scalar `ℓ(k, x, u)` written once for any [`AdScalar`]) wrapped in
//!   [`AutoDiff`], e.g. a swing-up's `1 − cos θ`;
//!
//! or implement [`Cost`] by hand, and check it against central differences with
//! [`check_cost_derivatives`].

use crate::model::autodiff::{hessian_blocks, seed_hessian};
use crate::model::{central_hessian, AdScalar, AutoDiff};
use nalgebra::{SMatrix, SVector};

/// Gradient and Hessian of a stage cost `ℓ_k(x, u)`.
#[derive(Clone, Debug, PartialEq)]
pub struct CostDerivatives<const NX: usize, const NU: usize> {
    /// `∂ℓ/∂x`.
    pub gx: SVector<f64, NX>,
    /// `∂ℓ/∂u`.
    pub gu: SVector<f64, NU>,
    /// `∂²ℓ/∂x²`.
    pub hxx: SMatrix<f64, NX, NX>,
    /// `∂²ℓ/∂x∂u`.
    pub hxu: SMatrix<f64, NX, NU>,
    /// `∂²ℓ/∂u²`.
    pub huu: SMatrix<f64, NU, NU>,
}

impl<const NX: usize, const NU: usize> Default for CostDerivatives<NX, NU> {
    fn default() -> Self {
        Self {
            gx: SVector::zeros(),
            gu: SVector::zeros(),
            hxx: SMatrix::zeros(),
            hxu: SMatrix::zeros(),
            huu: SMatrix::zeros(),
        }
    }
}

/// A general stage and terminal cost with exact first and second derivatives.
///
/// Stage `k` (`0..H`) sees `(x_k, u_k)`; `x_0` is fixed, so the solver ignores `∂ℓ_0/∂x`. The
/// Hessian should be symmetric; it need not be positive definite (the solver's inertia
/// correction handles the indefinite parts).
pub trait Cost<const NX: usize, const NU: usize>: Send + Sync {
    /// `ℓ_k(x, u)`.
    fn stage(&self, k: usize, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> f64;

    /// `ℓ_k(x, u)`, with its gradient and Hessian written into `d`.
    fn stage_derivatives(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        d: &mut CostDerivatives<NX, NU>,
    ) -> f64;

    /// `ℓ_H(x)`; none by default.
    fn terminal(&self, _x: &SVector<f64, NX>) -> f64 {
        0.0
    }

    /// `ℓ_H(x)`, with its gradient and Hessian written into `d.gx` and `d.hxx` (the solver
    /// reads nothing else of `d` here).
    fn terminal_derivatives(&self, _x: &SVector<f64, NX>, d: &mut CostDerivatives<NX, NU>) -> f64 {
        d.gx.fill(0.0);
        d.hxx.fill(0.0);
        0.0
    }
}

/// `(x − x_ref)ᵀ Q (x − x_ref) + (u − u_ref)ᵀ R (u − u_ref) + 2 (x − x_ref)ᵀ S (u − u_ref)` on
/// every stage and `(x − x_ref)ᵀ P (x − x_ref)` at the end: full (symmetric) weight matrices.
#[derive(Clone, Debug, PartialEq)]
pub struct QuadraticCost<const NX: usize, const NU: usize> {
    /// State weight `Q` (symmetric).
    pub q: SMatrix<f64, NX, NX>,
    /// Input weight `R` (symmetric).
    pub r: SMatrix<f64, NU, NU>,
    /// Cross weight `S`.
    pub s: SMatrix<f64, NX, NU>,
    /// Terminal weight `P` (symmetric).
    pub p: SMatrix<f64, NX, NX>,
    /// State reference.
    pub x_ref: SVector<f64, NX>,
    /// Input reference.
    pub u_ref: SVector<f64, NU>,
}

impl<const NX: usize, const NU: usize> QuadraticCost<NX, NU> {
    /// `Q`, `R` and `P` around zero references, no cross term.
    pub fn new(q: SMatrix<f64, NX, NX>, r: SMatrix<f64, NU, NU>, p: SMatrix<f64, NX, NX>) -> Self {
        Self {
            q,
            r,
            s: SMatrix::zeros(),
            p,
            x_ref: SVector::zeros(),
            u_ref: SVector::zeros(),
        }
    }
}

impl<const NX: usize, const NU: usize> Cost<NX, NU> for QuadraticCost<NX, NU> {
    fn stage(&self, _k: usize, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> f64 {
        let (ex, eu) = (x - self.x_ref, u - self.u_ref);
        ex.dot(&(self.q * ex)) + eu.dot(&(self.r * eu)) + 2.0 * ex.dot(&(self.s * eu))
    }

    fn stage_derivatives(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        d: &mut CostDerivatives<NX, NU>,
    ) -> f64 {
        let (ex, eu) = (x - self.x_ref, u - self.u_ref);
        d.hxx = self.q + self.q.transpose();
        d.huu = self.r + self.r.transpose();
        d.hxu = 2.0 * self.s;
        d.gx = d.hxx * ex + d.hxu * eu;
        d.gu = d.huu * eu + d.hxu.tr_mul(&ex);
        self.stage(k, x, u)
    }

    fn terminal(&self, x: &SVector<f64, NX>) -> f64 {
        let e = x - self.x_ref;
        e.dot(&(self.p * e))
    }

    fn terminal_derivatives(&self, x: &SVector<f64, NX>, d: &mut CostDerivatives<NX, NU>) -> f64 {
        d.hxx = self.p + self.p.transpose();
        d.gx = d.hxx * (x - self.x_ref);
        self.terminal(x)
    }
}

/// A scalar stage and terminal cost written once for any [`AdScalar`]; wrap it in
/// [`AutoDiff`] to get a [`Cost`] with exact derivatives.
///
/// ```
/// use highmpc::model::{AdScalar, AutoDiff};
/// use highmpc::ocp::{AutoDiffCost, Cost, CostDerivatives};
/// use nalgebra::SVector;
///
/// /// A cart-pole swing-up's cost: `1 − cos θ` plus a little force.
/// struct SwingUp;
/// impl AutoDiffCost<4, 1> for SwingUp {
///     fn stage<T: AdScalar>(&self, _k: usize, x: &SVector<T, 4>, u: &SVector<T, 1>) -> T {
///         (-x[1].cos() + 1.0) * 10.0 + u[0] * u[0] * 0.01
///     }
/// }
/// let cost = AutoDiff(SwingUp);
/// let mut d = CostDerivatives::default();
/// let x = SVector::from([0.0, 0.5, 0.0, 0.0]);
/// cost.stage_derivatives(0, &x, &SVector::from([2.0]), &mut d);
/// assert!((d.gx[1] - 10.0 * 0.5f64.sin()).abs() < 1e-14);
/// assert!((d.hxx[(1, 1)] - 10.0 * 0.5f64.cos()).abs() < 1e-14);
/// ```
pub trait AutoDiffCost<const NX: usize, const NU: usize>: Send + Sync {
    /// `ℓ_k(x, u)`.
    fn stage<T: AdScalar>(&self, k: usize, x: &SVector<T, NX>, u: &SVector<T, NU>) -> T;

    /// `ℓ_H(x)`; none by default.
    fn terminal<T: AdScalar>(&self, _x: &SVector<T, NX>) -> T {
        T::from(0.0)
    }
}

impl<C, const NX: usize, const NU: usize> Cost<NX, NU> for AutoDiff<C>
where
    C: AutoDiffCost<NX, NU>,
{
    fn stage(&self, k: usize, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> f64 {
        self.0.stage(k, x, u)
    }

    fn stage_derivatives(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        d: &mut CostDerivatives<NX, NU>,
    ) -> f64 {
        let (xs, us) = seed_hessian(x, u);
        let l = self.0.stage(k, &xs, &us);
        let (gx, gu) = l.gradient();
        (d.gx, d.gu) = (SVector::from(gx), SVector::from(gu));
        hessian_blocks(&l, &mut d.hxx, &mut d.hxu, &mut d.huu);
        l.value()
    }

    fn terminal(&self, x: &SVector<f64, NX>) -> f64 {
        self.0.terminal(x)
    }

    fn terminal_derivatives(&self, x: &SVector<f64, NX>, d: &mut CostDerivatives<NX, NU>) -> f64 {
        let l = self
            .0
            .terminal(&seed_hessian::<NX, 0>(x, &SVector::zeros()).0);
        d.gx = SVector::from(l.gradient().0);
        let mut none = (SMatrix::zeros(), SMatrix::zeros());
        hessian_blocks(&l, &mut d.hxx, &mut none.0, &mut none.1);
        l.value()
    }
}

/// A nonlinear residual `r(k, x, u)` (`NR` components) written once for any [`AdScalar`], for
/// [`ResidualCost`].
pub trait Residual<const NX: usize, const NU: usize, const NR: usize>: Send + Sync {
    /// The stage residual `r_k(x, u)`.
    fn residual<T: AdScalar>(
        &self,
        k: usize,
        x: &SVector<T, NX>,
        u: &SVector<T, NU>,
    ) -> SVector<T, NR>;

    /// The terminal residual `r_H(x)`; zero by default.
    fn terminal_residual<T: AdScalar>(&self, _x: &SVector<T, NX>) -> SVector<T, NR> {
        SVector::from_fn(|_, _| T::from(0.0))
    }
}

/// Weighted least squares of a nonlinear residual, `Σᵢ wᵢ rᵢ(k, x, u)²` per stage and
/// `Σᵢ w_H,i r_H,i(x)²` at the end, with the exact Hessian (the residual's curvature included,
/// not Gauss–Newton). Wrap in [`AutoDiff`] to use: `AutoDiff(ResidualCost { .. })`.
#[derive(Clone, Debug, PartialEq)]
pub struct ResidualCost<R, const NR: usize> {
    /// The residual.
    pub residual: R,
    /// Stage weights `w` (≥ 0).
    pub weights: SVector<f64, NR>,
    /// Terminal weights `w_H` (≥ 0).
    pub terminal_weights: SVector<f64, NR>,
}

impl<R, const NX: usize, const NU: usize, const NR: usize> AutoDiffCost<NX, NU>
    for ResidualCost<R, NR>
where
    R: Residual<NX, NU, NR>,
{
    fn stage<T: AdScalar>(&self, k: usize, x: &SVector<T, NX>, u: &SVector<T, NU>) -> T {
        let r = self.residual.residual(k, x, u);
        weighted_squares(&r, &self.weights)
    }

    fn terminal<T: AdScalar>(&self, x: &SVector<T, NX>) -> T {
        let r = self.residual.terminal_residual(x);
        weighted_squares(&r, &self.terminal_weights)
    }
}

fn weighted_squares<T: AdScalar, const NR: usize>(r: &SVector<T, NR>, w: &SVector<f64, NR>) -> T {
    let mut acc = T::from(0.0);
    for i in 0..NR {
        if w[i] != 0.0 {
            acc += r[i] * r[i] * w[i];
        }
    }
    acc
}

/// The largest errors of a cost's derivatives against central differences, at one stage and at
/// the end (relative errors divide by the largest entry of the differences, at least 1e-300).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostCheck {
    /// Largest absolute error of `∂ℓ/∂x`, `∂ℓ/∂u` (stage) and `∂ℓ_H/∂x` (terminal).
    pub gradient_abs: f64,
    /// `gradient_abs` relative to the largest gradient entry.
    pub gradient_rel: f64,
    /// Largest absolute error of the Hessian blocks (stage and terminal).
    pub hessian_abs: f64,
    /// `hessian_abs` relative to the largest Hessian entry.
    pub hessian_rel: f64,
    /// Disagreement of the value returned with the derivatives and the plain value.
    pub value_mismatch: f64,
}

/// Checks a [`Cost`]'s stage `k` at `(x, u)` and its terminal cost at `x` against central
/// differences (steps `1e-6·max(1, |v|)` for the gradient, `1e-5·max(1, |v|)` for the Hessian):
/// the first thing to run on a hand-written cost.
pub fn check_cost_derivatives<const NX: usize, const NU: usize>(
    cost: &(impl Cost<NX, NU> + ?Sized),
    k: usize,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> CostCheck {
    let mut d = CostDerivatives::<NX, NU>::default();
    let value = cost.stage_derivatives(k, x, u, &mut d);
    let mut t = CostDerivatives::<NX, NU>::default();
    let terminal = cost.terminal_derivatives(x, &mut t);
    let value_mismatch = (value - cost.stage(k, x, u))
        .abs()
        .max((terminal - cost.terminal(x)).abs());
    // Gradients of the values by central differences (the terminal one as an NU-free stage).
    let scalar = |f: &dyn Fn(&SVector<f64, NX>, &SVector<f64, NU>) -> f64| {
        let mut gx = SVector::<f64, NX>::zeros();
        let mut gu = SVector::<f64, NU>::zeros();
        for j in 0..NX {
            let h = 1e-6 * x[j].abs().max(1.0);
            let (mut p, mut m) = (*x, *x);
            p[j] += h;
            m[j] -= h;
            gx[j] = (f(&p, u) - f(&m, u)) / (p[j] - m[j]);
        }
        for j in 0..NU {
            let h = 1e-6 * u[j].abs().max(1.0);
            let (mut p, mut m) = (*u, *u);
            p[j] += h;
            m[j] -= h;
            gu[j] = (f(x, &p) - f(x, &m)) / (p[j] - m[j]);
        }
        (gx, gu)
    };
    let (fgx, fgu) = scalar(&|x, u| cost.stage(k, x, u));
    let (tgx, _) = scalar(&|x, _| cost.terminal(x));
    let fh = central_hessian(
        |x, u| {
            let mut e = CostDerivatives::<NX, NU>::default();
            cost.stage_derivatives(k, x, u, &mut e);
            (e.gx, e.gu)
        },
        x,
        u,
        1e-5,
    );
    let th = central_hessian(
        |x, _| {
            let mut e = CostDerivatives::<NX, NU>::default();
            cost.terminal_derivatives(x, &mut e);
            (e.gx, SVector::<f64, NU>::zeros())
        },
        x,
        u,
        1e-5,
    );
    let gradient_abs = (d.gx - fgx)
        .amax()
        .max((d.gu - fgu).amax())
        .max((t.gx - tgx).amax());
    let hessian_abs = (d.hxx - fh.hxx)
        .amax()
        .max((d.hxu - fh.hxu).amax())
        .max((d.huu - fh.huu).amax())
        .max((t.hxx - th.hxx).amax());
    let gradient_scale = fgx.amax().max(fgu.amax()).max(tgx.amax()).max(1e-300);
    let hessian_scale = fh
        .hxx
        .amax()
        .max(fh.hxu.amax())
        .max(fh.huu.amax())
        .max(th.hxx.amax())
        .max(1e-300);
    CostCheck {
        gradient_abs,
        gradient_rel: gradient_abs / gradient_scale,
        hessian_abs,
        hessian_rel: hessian_abs / hessian_scale,
        value_mismatch,
    }
}

/// The shared handle an [`Ocp`](super::Ocp) keeps of its general cost.
#[derive(Clone)]
pub(crate) struct SharedCost<const NX: usize, const NU: usize>(
    pub std::sync::Arc<dyn Cost<NX, NU>>,
);

impl<const NX: usize, const NU: usize> std::fmt::Debug for SharedCost<NX, NU> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Cost")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Curvy;
    impl Residual<3, 2, 2> for Curvy {
        fn residual<T: AdScalar>(
            &self,
            k: usize,
            x: &SVector<T, 3>,
            u: &SVector<T, 2>,
        ) -> SVector<T, 2> {
            SVector::from([x[0].sin() * u[1] + k as f64, x[1] * x[2] - u[0].exp()])
        }
        fn terminal_residual<T: AdScalar>(&self, x: &SVector<T, 3>) -> SVector<T, 2> {
            SVector::from([x[0] * x[1], x[2].cos()])
        }
    }

    #[test]
    fn general_costs_match_central_differences() {
        let residual = AutoDiff(ResidualCost {
            residual: Curvy,
            weights: SVector::from([2.0, 0.5]),
            terminal_weights: SVector::from([1.0, 3.0]),
        });
        let mut quad = QuadraticCost::<3, 2>::new(
            SMatrix::from_fn(|i, j| 1.0 + (i * 3 + j) as f64 * 0.1),
            SMatrix::from_fn(|i, j| 2.0 - (i + j) as f64 * 0.3),
            SMatrix::from_fn(|i, j| (i as f64 - j as f64).abs()),
        );
        quad.s = SMatrix::from_fn(|i, j| 0.2 * i as f64 - 0.1 * j as f64);
        quad.x_ref = SVector::from([0.1, -0.2, 0.3]);
        quad.u_ref = SVector::from([1.0, -1.0]);
        for seed in 0..6 {
            let s = seed as f64;
            let x = SVector::from([0.3 - 0.1 * s, 0.7 + 0.2 * s, -0.4 + 0.05 * s]);
            let u = SVector::from([0.2 * s - 0.3, 1.0 - 0.1 * s]);
            for cost in [&residual as &dyn Cost<3, 2>, &quad] {
                let check = check_cost_derivatives(cost, seed, &x, &u);
                assert!(check.gradient_rel < 1e-8, "{check:?}");
                assert!(check.hessian_rel < 1e-6, "{check:?}");
            }
        }
    }
}
