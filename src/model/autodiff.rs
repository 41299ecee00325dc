//! Automatic derivatives: write `f(x, u)` once, for any scalar, and get the exact Jacobians and
//! the exact Hessian of `yᵀf` from forward-mode dual numbers ([`num_dual`]).
//!
//! A model implements [`AutoDiffModel`] (its `f` generic over an [`AdScalar`]); wrapping it in
//! [`AutoDiff`] gives a [`ContinuousModel`], which [`Rk4`](super::Rk4) discretises as usual:
//!
//! ```
//! use highmpc::model::{check_continuous_derivatives, AdScalar, AutoDiff, AutoDiffModel};
//! use nalgebra::SVector;
//!
//! /// A damped pendulum driven by a torque: x = [θ, θ̇], u = [τ].
//! struct Pendulum;
//! impl AutoDiffModel<2, 1> for Pendulum {
//!     fn f<T: AdScalar>(&self, x: &SVector<T, 2>, u: &SVector<T, 1>) -> SVector<T, 2> {
//!         SVector::from([x[1], -x[0].sin() * 9.81 - x[1] * 0.1 + u[0]])
//!     }
//! }
//!
//! let model = AutoDiff(Pendulum);
//! let check = check_continuous_derivatives(
//!     &model,
//!     &SVector::from([0.3, -1.0]),
//!     &SVector::from([0.5]),
//!     &SVector::from([1.0, 2.0]),
//! );
//! assert!(check.jacobian_rel < 1e-8 && check.hessian_rel < 1e-6, "{check}");
//! ```
//!
//! Cost: the Jacobians take one pass of `f` in `NX`-wide and one in `NU`-wide dual numbers; the
//! Hessian of `yᵀf` one pass in [`HessianDual`]s (second order over `x` and `u` at once, only
//! the entries the expressions reach). That is still many times the work of hand-written
//! derivatives of a small model (the AD quadrotor solves in 2.5× the time of the closed form
//! through the same integrator; the study "Automatic derivatives in one pass" in `git show
//! 0c2046f:BENCHMARKS.md`): the AD path is for getting a new model right in
//! an afternoon and as an oracle for hand-written derivatives, which stay the fast path.

use super::ContinuousModel;
use super::HessianDual;
use nalgebra::{Const, SMatrix, SVector, U1};
use num_dual::{Derivative, DualNum, DualVec};

/// The scalar a model's `f` is written for: `f64` and every dual number of [`num_dual`].
///
/// It has the arithmetic of `f64` (with `f64` operands too: `x * 2.0`), and the functions as
/// methods (`x.sin()`, `x.sqrt()`, `x.powi(2)`, `x.exp()`). Comparisons look at the value.
pub trait AdScalar: DualNum<Primitive = f64> + Copy + nalgebra::Scalar {}

impl<T: DualNum<Primitive = f64> + Copy + nalgebra::Scalar> AdScalar for T {}

/// Continuous dynamics `ẋ = f(x, u)` written once for any [`AdScalar`]; wrap in [`AutoDiff`]
/// to get exact derivatives.
pub trait AutoDiffModel<const NX: usize, const NU: usize>: Send + Sync {
    /// The right-hand side `f(x, u)`.
    fn f<T: AdScalar>(&self, x: &SVector<T, NX>, u: &SVector<T, NU>) -> SVector<T, NX>;
}

/// A [`ContinuousModel`] whose derivatives come from automatic differentiation of
/// [`AutoDiffModel::f`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AutoDiff<M>(pub M);

/// Seeds `v` as the `N` variables of a first-order dual number.
fn seed_first<const N: usize>(v: &SVector<f64, N>) -> SVector<DualVec<f64, Const<N>>, N> {
    SVector::from_fn(|i, _| DualVec::new(v[i], Derivative::derivative_generic(Const::<N>, U1, i)))
}

/// Seeds `x` and `u` as the variables of a [`HessianDual`].
#[allow(clippy::type_complexity)]
pub(crate) fn seed_hessian<const NX: usize, const NU: usize>(
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> (
    SVector<HessianDual<NX, NU>, NX>,
    SVector<HessianDual<NX, NU>, NU>,
) {
    (
        SVector::from_fn(|i, _| HessianDual::state(x[i], i)),
        SVector::from_fn(|j, _| HessianDual::input(u[j], j)),
    )
}

/// `d`'s Hessian blocks as matrices.
pub(crate) fn hessian_blocks<const NX: usize, const NU: usize>(
    d: &HessianDual<NX, NU>,
    hxx: &mut SMatrix<f64, NX, NX>,
    hxu: &mut SMatrix<f64, NX, NU>,
    huu: &mut SMatrix<f64, NU, NU>,
) {
    let (xx, xu, uu) = d.hessian();
    *hxx = SMatrix::from_fn(|i, j| xx[i][j]);
    *hxu = SMatrix::from_fn(|i, j| xu[i][j]);
    *huu = SMatrix::from_fn(|i, j| uu[i][j]);
}

fn constant<T: AdScalar, const N: usize>(v: &SVector<f64, N>) -> SVector<T, N> {
    v.map(T::from)
}

impl<M, const NX: usize, const NU: usize> ContinuousModel<NX, NU> for AutoDiff<M>
where
    M: AutoDiffModel<NX, NU>,
{
    fn f(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        self.0.f(x, u)
    }

    fn jacobians(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        fx: &mut SMatrix<f64, NX, NX>,
        fu: &mut SMatrix<f64, NX, NU>,
    ) {
        let out = self.0.f(&seed_first(x), &constant(u));
        for i in 0..NX {
            let row = out[i].eps.unwrap_generic(Const::<NX>, U1);
            fx.set_row(i, &row.transpose());
        }
        let out = self.0.f(&constant(x), &seed_first(u));
        for i in 0..NX {
            let row = out[i].eps.unwrap_generic(Const::<NU>, U1);
            fu.set_row(i, &row.transpose());
        }
    }

    fn contracted_hessian(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        y: &SVector<f64, NX>,
        hxx: &mut SMatrix<f64, NX, NX>,
        hxu: &mut SMatrix<f64, NX, NU>,
        huu: &mut SMatrix<f64, NU, NU>,
    ) {
        let (xs, us) = seed_hessian(x, u);
        let f = self.0.f(&xs, &us);
        let mut g = HessianDual::constant(0.0);
        for i in 0..NX {
            if y[i] != 0.0 {
                g.add_scaled(y[i], &f[i]);
            }
        }
        hessian_blocks(&g, hxx, hxu, huu);
    }
}

/// The quadrotor of docs/problem.md §1 written once for any scalar: the twin of the closed-form
/// [`Quadrotor`](super::Quadrotor), each the other's test oracle. `AutoDiff(Quadrotor)` is the
/// quadrotor with automatic derivatives.
impl AutoDiffModel<10, 4> for super::Quadrotor {
    fn f<T: AdScalar>(&self, x: &SVector<T, 10>, u: &SVector<T, 4>) -> SVector<T, 10> {
        let (qw, qx, qy, qz) = (x[3], x[4], x[5], x[6]);
        let (wx, wy, wz) = (u[1], u[2], u[3]);
        let c = u[0] * self.thrust_scale;
        let d = self.acceleration;
        SVector::from([
            x[7],
            x[8],
            x[9],
            (-wx * qx - wy * qy - wz * qz) * 0.5,
            (wx * qw + wz * qy - wy * qz) * 0.5,
            (wy * qw - wz * qx + wx * qz) * 0.5,
            (wz * qw + wy * qx - wx * qy) * 0.5,
            (qw * qy + qx * qz) * c * 2.0 + d[0],
            (qy * qz - qw * qx) * c * 2.0 + d[1],
            (qw * qw - qx * qx - qy * qy + qz * qz) * c - self.gravity + d[2],
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{check_continuous_derivatives, Quadrotor};

    fn point(seed: u64) -> (SVector<f64, 10>, SVector<f64, 4>, SVector<f64, 10>) {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut x = SVector::<f64, 10>::from_fn(|_, _| next());
        let q = x.fixed_rows::<4>(3).normalize();
        x.fixed_rows_mut::<4>(3).copy_from(&q);
        let u = SVector::<f64, 4>::from_fn(|i, _| if i == 0 { 9.0 } else { 0.0 } + 3.0 * next());
        let y = SVector::<f64, 10>::from_fn(|_, _| 20.0 * next());
        (x, u, y)
    }

    /// The AD quadrotor and the closed-form one agree to rounding: each checks the other.
    #[test]
    fn ad_quadrotor_equals_the_closed_form() {
        let perturbed = Quadrotor {
            thrust_scale: 0.8,
            acceleration: [1.0, -2.0, 0.5],
            ..Default::default()
        };
        for seed in 0..20 {
            let quad = if seed % 2 == 0 {
                Quadrotor::default()
            } else {
                perturbed
            };
            let (closed, ad) = (quad, AutoDiff(quad));
            let (x, u, y) = point(seed);
            assert!((ContinuousModel::f(&closed, &x, &u) - ad.f(&x, &u)).amax() < 1e-14);
            let (mut ax, mut au) = (SMatrix::zeros(), SMatrix::zeros());
            let (mut bx, mut bu) = (SMatrix::zeros(), SMatrix::zeros());
            closed.jacobians(&x, &u, &mut ax, &mut au);
            ad.jacobians(&x, &u, &mut bx, &mut bu);
            assert!(
                (ax - bx).amax() < 1e-13 && (au - bu).amax() < 1e-13,
                "seed {seed}"
            );
            let (mut h1, mut h2, mut h3) = (SMatrix::zeros(), SMatrix::zeros(), SMatrix::zeros());
            let (mut g1, mut g2, mut g3) = (SMatrix::zeros(), SMatrix::zeros(), SMatrix::zeros());
            closed.contracted_hessian(&x, &u, &y, &mut h1, &mut h2, &mut h3);
            ad.contracted_hessian(&x, &u, &y, &mut g1, &mut g2, &mut g3);
            let err = (h1 - g1).amax().max((h2 - g2).amax()).max((h3 - g3).amax());
            assert!(err < 1e-12, "seed {seed}: Hessian differs by {err}");
            // And the AD model passes the public check on its own.
            let check = check_continuous_derivatives(&ad, &x, &u, &y);
            assert!(
                check.jacobian_rel < 1e-8 && check.hessian_rel < 1e-6,
                "{check}"
            );
        }
    }

    /// A model with every kind of nonlinearity the wrapper must carry (products, quotients,
    /// transcendental functions, powers) against central differences.
    #[test]
    fn ad_derivatives_of_a_nonlinear_model_match_differences() {
        struct Wild;
        impl AutoDiffModel<3, 2> for Wild {
            fn f<T: AdScalar>(&self, x: &SVector<T, 3>, u: &SVector<T, 2>) -> SVector<T, 3> {
                SVector::from([
                    x[0].sin() * u[0] + x[1] * x[2],
                    (x[1] * u[1]).exp() / (x[0] * x[0] + 1.0),
                    (x[2] * x[2] + u[0] * u[0] + 1.0).sqrt() - u[1].powi(3) * x[0].cos(),
                ])
            }
        }
        let m = AutoDiff(Wild);
        for seed in 0..10 {
            let s = seed as f64;
            let x = SVector::from([0.3 + 0.1 * s, -0.7 + 0.05 * s, 1.1 - 0.2 * s]);
            let u = SVector::from([0.4 - 0.1 * s, 0.2 + 0.03 * s]);
            let y = SVector::from([1.0, -2.0 + s, 0.5]);
            let check = check_continuous_derivatives(&m, &x, &u, &y);
            assert!(check.jacobian_rel < 1e-8, "{check}");
            assert!(check.hessian_rel < 1e-6, "{check}");
            assert!(check.hessian_asymmetry < 1e-12, "{check}");
        }
    }
}
