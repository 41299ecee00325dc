//! The first thing to run on a new model: its derivatives against central differences.
//!
//! The solver takes a model's Jacobians and its contracted Hessian on trust; a wrong entry shows
//! up only as a solver that converges slowly or not at all. [`check_derivatives`] compares a
//! [`DiscreteModel`]'s exact `A = ∂F/∂x`, `B = ∂F/∂u` with central differences of `F`, and its
//! Hessian of `λᵀF` with central differences of the exact gradient `(Aᵀλ, Bᵀλ)`.
//! [`check_continuous_derivatives`] does the same for a [`ContinuousModel`]'s `f`, which points
//! at the user's own formulas before RK4 mixes them.
//!
//! ```
//! use highmpc::model::{check_derivatives, Quadrotor, Rk4};
//! use nalgebra::SVector;
//!
//! let model = Rk4::new(Quadrotor::default(), 0.04, 4).unwrap();
//! let x = SVector::<f64, 10>::from([0.1, -0.2, 1.0, 0.9, 0.1, -0.3, 0.2, 0.5, 0.0, -0.4]);
//! let u = SVector::<f64, 4>::from([9.0, 0.3, -1.2, 0.5]);
//! let lambda = SVector::<f64, 10>::from([1.0, -2.0, 0.5, 3.0, 0.0, 1.0, -1.0, 2.0, 0.3, 1.5]);
//! let check = check_derivatives(&model, &x, &u, &lambda);
//! assert!(check.jacobian_rel < 1e-7 && check.hessian_rel < 1e-6, "{check}");
//! ```

use super::{ContinuousModel, DiscreteModel, StepDerivatives};
use nalgebra::{SMatrix, SVector};
use std::fmt;

/// The largest errors of a model's derivatives against central differences.
///
/// Absolute errors are the largest `|exact − difference|` over all entries of `A` and `B`
/// (`jacobian_abs`) or of the three Hessian blocks (`hessian_abs`). Relative errors divide them
/// by the largest entry of the differences (at least 1e-300), so they read as "digits that
/// agree". With the default steps, correct derivatives of a smooth model give relative errors
/// around 1e-9 for the Jacobians and 1e-7 for the Hessian; a wrong entry gives 1e-2 or more.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DerivativeCheck {
    /// Largest absolute error of `∂F/∂x` and `∂F/∂u`.
    pub jacobian_abs: f64,
    /// `jacobian_abs` relative to the largest Jacobian entry.
    pub jacobian_rel: f64,
    /// Largest absolute error of the Hessian of `λᵀF` (`hxx`, `hxu`, `huu`).
    pub hessian_abs: f64,
    /// `hessian_abs` relative to the largest Hessian entry.
    pub hessian_rel: f64,
    /// Largest asymmetry `|hxx − hxxᵀ|` and `|huu − huuᵀ|` of the exact Hessian.
    pub hessian_asymmetry: f64,
}

impl fmt::Display for DerivativeCheck {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Jacobians: abs {:.1e}, rel {:.1e}; Hessian of λᵀF: abs {:.1e}, rel {:.1e}, asymmetry {:.1e}",
            self.jacobian_abs,
            self.jacobian_rel,
            self.hessian_abs,
            self.hessian_rel,
            self.hessian_asymmetry
        )
    }
}

/// Checks a discrete model's `A`, `B` and Hessian of `λᵀF` at `(x, u)` against central
/// differences (steps `1e-6·max(1, |v|)` for the Jacobians, `1e-5·max(1, |v|)` for the
/// Hessian). `linearize` and `linearize_second_order` are also checked to agree on `F`, `A` and
/// `B` (their disagreement counts as a Jacobian error).
pub fn check_derivatives<const NX: usize, const NU: usize>(
    model: &impl DiscreteModel<NX, NU>,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    lambda: &SVector<f64, NX>,
) -> DerivativeCheck {
    let mut first = StepDerivatives::<NX, NU>::default();
    let f1 = model.linearize(x, u, &mut first);
    let mut exact = StepDerivatives::<NX, NU>::default();
    let f2 = model.linearize_second_order(x, u, lambda, &mut exact);
    let (fa, fb) = central_jacobians(|x, u| model.step(x, u), x, u, 1e-6);
    let gradient = |x: &SVector<f64, NX>, u: &SVector<f64, NU>| {
        let mut d = StepDerivatives::<NX, NU>::default();
        model.linearize(x, u, &mut d);
        (d.a.transpose() * lambda, d.b.transpose() * lambda)
    };
    let fh = central_hessian(gradient, x, u, 1e-5);
    let inconsistency = (f1 - f2)
        .amax()
        .max((first.a - exact.a).amax())
        .max((first.b - exact.b).amax());
    summarize(&exact, (&fa, &fb), &fh, inconsistency)
}

/// Checks a continuous model's `∂f/∂x`, `∂f/∂u` and Hessian of `λᵀf` at `(x, u)` against
/// central differences, as [`check_derivatives`] does for a discrete one.
pub fn check_continuous_derivatives<const NX: usize, const NU: usize>(
    model: &impl ContinuousModel<NX, NU>,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    lambda: &SVector<f64, NX>,
) -> DerivativeCheck {
    let mut exact = StepDerivatives::<NX, NU>::default();
    model.jacobians(x, u, &mut exact.a, &mut exact.b);
    model.contracted_hessian(x, u, lambda, &mut exact.hxx, &mut exact.hxu, &mut exact.huu);
    let (fa, fb) = central_jacobians(|x, u| model.f(x, u), x, u, 1e-6);
    let gradient = |x: &SVector<f64, NX>, u: &SVector<f64, NU>| {
        let mut a = SMatrix::<f64, NX, NX>::zeros();
        let mut b = SMatrix::<f64, NX, NU>::zeros();
        model.jacobians(x, u, &mut a, &mut b);
        (a.transpose() * lambda, b.transpose() * lambda)
    };
    let fh = central_hessian(gradient, x, u, 1e-5);
    summarize(&exact, (&fa, &fb), &fh, 0.0)
}

fn summarize<const NX: usize, const NU: usize>(
    exact: &StepDerivatives<NX, NU>,
    (fa, fb): (&SMatrix<f64, NX, NX>, &SMatrix<f64, NX, NU>),
    fh: &StepDerivatives<NX, NU>,
    inconsistency: f64,
) -> DerivativeCheck {
    let rel = |abs: f64, scale: f64| abs / scale.max(1e-300);
    let jacobian_abs = (exact.a - fa)
        .amax()
        .max((exact.b - fb).amax())
        .max(inconsistency);
    let hessian_abs = (exact.hxx - fh.hxx)
        .amax()
        .max((exact.hxu - fh.hxu).amax())
        .max((exact.huu - fh.huu).amax());
    let jacobian_scale = fa.amax().max(fb.amax());
    let hessian_scale = fh.hxx.amax().max(fh.hxu.amax()).max(fh.huu.amax());
    DerivativeCheck {
        jacobian_abs,
        jacobian_rel: rel(jacobian_abs, jacobian_scale),
        hessian_abs,
        hessian_rel: rel(hessian_abs, hessian_scale),
        hessian_asymmetry: (exact.hxx - exact.hxx.transpose())
            .amax()
            .max((exact.huu - exact.huu.transpose()).amax()),
    }
}

/// Central-difference Jacobians of `g(x, u)` with steps `eps·max(1, |v|)`.
pub fn central_jacobians<const NX: usize, const NU: usize>(
    g: impl Fn(&SVector<f64, NX>, &SVector<f64, NU>) -> SVector<f64, NX>,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    eps: f64,
) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
    let mut a = SMatrix::<f64, NX, NX>::zeros();
    let mut b = SMatrix::<f64, NX, NU>::zeros();
    for j in 0..NX {
        let h = eps * x[j].abs().max(1.0);
        let (mut xp, mut xm) = (*x, *x);
        xp[j] += h;
        xm[j] -= h;
        a.set_column(j, &((g(&xp, u) - g(&xm, u)) / (xp[j] - xm[j])));
    }
    for j in 0..NU {
        let h = eps * u[j].abs().max(1.0);
        let (mut up, mut um) = (*u, *u);
        up[j] += h;
        um[j] -= h;
        b.set_column(j, &((g(x, &up) - g(x, &um)) / (up[j] - um[j])));
    }
    (a, b)
}

/// Central differences of a gradient `(∂L/∂x, ∂L/∂u)` with steps `eps·max(1, |v|)`: the
/// Hessian blocks `hxx`, `hxu` (row `j` is `∂(∂L/∂u)/∂x_j`) and `huu` (the Jacobian fields of
/// the result are zero).
pub fn central_hessian<const NX: usize, const NU: usize>(
    gradient: impl Fn(&SVector<f64, NX>, &SVector<f64, NU>) -> (SVector<f64, NX>, SVector<f64, NU>),
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    eps: f64,
) -> StepDerivatives<NX, NU> {
    let mut out = StepDerivatives::<NX, NU>::default();
    for j in 0..NX {
        let h = eps * x[j].abs().max(1.0);
        let (mut xp, mut xm) = (*x, *x);
        xp[j] += h;
        xm[j] -= h;
        let ((gxp, gup), (gxm, gum)) = (gradient(&xp, u), gradient(&xm, u));
        let step = xp[j] - xm[j];
        out.hxx.set_column(j, &((gxp - gxm) / step));
        out.hxu.set_row(j, &((gup - gum) / step).transpose());
    }
    for j in 0..NU {
        let h = eps * u[j].abs().max(1.0);
        let (mut up, mut um) = (*u, *u);
        up[j] += h;
        um[j] -= h;
        let ((_, gup), (_, gum)) = (gradient(x, &up), gradient(x, &um));
        out.huu.set_column(j, &((gup - gum) / (up[j] - um[j])));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Pendulum, Quadrotor, Rk4};

    fn point() -> (SVector<f64, 10>, SVector<f64, 4>, SVector<f64, 10>) {
        let q = nalgebra::Vector4::new(0.9, 0.1, -0.3, 0.2).normalize();
        let x = SVector::<f64, 10>::from([0.1, -0.2, 1.0, q[0], q[1], q[2], q[3], 0.5, 0.0, -0.4]);
        let u = SVector::<f64, 4>::from([9.0, 0.3, -1.2, 0.5]);
        let lambda = SVector::<f64, 10>::from([1.0, -2.0, 0.5, 3.0, 0.0, 1.0, -1.0, 2.0, 0.3, 1.5]);
        (x, u, lambda)
    }

    #[test]
    fn correct_models_pass_and_a_wrong_entry_is_caught() {
        let (x, u, lambda) = point();
        let quad = Quadrotor::default();
        let c = check_continuous_derivatives(&quad, &x, &u, &lambda);
        assert!(c.jacobian_rel < 1e-8 && c.hessian_rel < 1e-7, "{c}");
        for m in [
            &quad.discretize(0.04, 4).unwrap() as &dyn Probe,
            &Rk4::new(quad, 0.04, 4).unwrap(),
        ] {
            let c = m.probe(&x, &u, &lambda);
            assert!(c.jacobian_rel < 1e-7 && c.hessian_rel < 1e-6, "{c}");
            assert!(c.hessian_asymmetry < 1e-12, "{c}");
        }
        let p = Pendulum::default();
        let (g, w, l) = (
            SVector::<f64, 2>::new(0.7, -0.3),
            SVector::<f64, 1>::new(0.0),
            SVector::<f64, 2>::new(1.0, 2.0),
        );
        let c = check_continuous_derivatives(&Wrapped(p), &g, &w, &l);
        assert!(c.jacobian_rel < 1e-8 && c.hessian_rel < 1e-6, "{c}");

        // A model whose Jacobian has one wrong entry (∂ṗx/∂vx = 1.01, not 1) fails the check.
        struct Wrong(Quadrotor);
        impl ContinuousModel<10, 4> for Wrong {
            fn f(&self, x: &SVector<f64, 10>, u: &SVector<f64, 4>) -> SVector<f64, 10> {
                self.0.f(x, u)
            }
            fn jacobians(
                &self,
                x: &SVector<f64, 10>,
                u: &SVector<f64, 4>,
                fx: &mut SMatrix<f64, 10, 10>,
                fu: &mut SMatrix<f64, 10, 4>,
            ) {
                self.0.jacobians(x, u, fx, fu);
                fx[(0, 7)] = 1.01;
            }
            fn contracted_hessian(
                &self,
                x: &SVector<f64, 10>,
                u: &SVector<f64, 4>,
                y: &SVector<f64, 10>,
                hxx: &mut SMatrix<f64, 10, 10>,
                hxu: &mut SMatrix<f64, 10, 4>,
                huu: &mut SMatrix<f64, 4, 4>,
            ) {
                self.0.contracted_hessian(x, u, y, hxx, hxu, huu);
                huu[(0, 1)] += 0.5;
            }
        }
        let c = check_continuous_derivatives(&Wrong(quad), &x, &u, &lambda);
        assert!(c.jacobian_abs > 5e-3 && c.jacobian_rel > 1e-4, "{c}");
        assert!(c.hessian_abs > 0.4 && c.hessian_asymmetry > 0.4, "{c}");
    }

    /// Object-safe access to `check_derivatives` over models of different types.
    trait Probe {
        fn probe(
            &self,
            x: &SVector<f64, 10>,
            u: &SVector<f64, 4>,
            l: &SVector<f64, 10>,
        ) -> DerivativeCheck;
    }
    impl<M: DiscreteModel<10, 4>> Probe for M {
        fn probe(
            &self,
            x: &SVector<f64, 10>,
            u: &SVector<f64, 4>,
            l: &SVector<f64, 10>,
        ) -> DerivativeCheck {
            check_derivatives(self, x, u, l)
        }
    }

    /// The pendulum as a 2-state, 1-input continuous model (the input unused).
    struct Wrapped(Pendulum);
    impl ContinuousModel<2, 1> for Wrapped {
        fn f(&self, x: &SVector<f64, 2>, _u: &SVector<f64, 1>) -> SVector<f64, 2> {
            let p = &self.0;
            SVector::<f64, 2>::new(
                x[1],
                -(p.gravity / p.length) * x[0].sin() - (p.damping / p.mass) * x[1],
            )
        }
        fn jacobians(
            &self,
            x: &SVector<f64, 2>,
            _u: &SVector<f64, 1>,
            fx: &mut SMatrix<f64, 2, 2>,
            fu: &mut SMatrix<f64, 2, 1>,
        ) {
            let p = &self.0;
            *fx = SMatrix::<f64, 2, 2>::new(
                0.0,
                1.0,
                -(p.gravity / p.length) * x[0].cos(),
                -(p.damping / p.mass),
            );
            fu.fill(0.0);
        }
        fn contracted_hessian(
            &self,
            x: &SVector<f64, 2>,
            _u: &SVector<f64, 1>,
            y: &SVector<f64, 2>,
            hxx: &mut SMatrix<f64, 2, 2>,
            hxu: &mut SMatrix<f64, 2, 1>,
            huu: &mut SMatrix<f64, 1, 1>,
        ) {
            let p = &self.0;
            hxx.fill(0.0);
            hxx[(0, 0)] = y[1] * (p.gravity / p.length) * x[0].sin();
            hxu.fill(0.0);
            huu.fill(0.0);
        }
    }
}
