//! Models: continuous dynamics, their RK4 discretisation, and the derivatives of the discrete step.
//!
//! This layer knows nothing of optimal control. A [`ContinuousModel`] supplies `f(x, u)`, its
//! Jacobians and its Hessian contracted with a vector; [`Rk4`] turns it into a [`DiscreteModel`]
//! (what the solver consumes) by propagating tangents forward and adjoints backward through the
//! integrator, which gives the exact first and second derivatives of the discrete step.

pub(crate) mod autodiff;
mod check;
mod hessian_dual;
mod pendulum;
mod quadrotor;
mod quadrotor_rk4;

pub use check::{
    central_hessian, central_jacobians, check_continuous_derivatives, check_derivatives,
    DerivativeCheck,
};

pub use autodiff::{AdScalar, AutoDiff, AutoDiffModel};
pub use hessian_dual::HessianDual;
pub use pendulum::Pendulum;
pub use quadrotor::Quadrotor;
pub use quadrotor_rk4::QuadrotorRk4;

use crate::simd::kernels::{mat_mul, mat_transpose_mul};
use crate::simd::wide;
use nalgebra::{SMatrix, SVector};
use std::mem::MaybeUninit;

/// Largest number of RK4 sub-steps per interval (sizes the stack buffers of the derivatives).
pub const MAX_SUBSTEPS: usize = 8;

/// Continuous dynamics `ẋ = f(x, u)` with first and (contracted) second derivatives.
pub trait ContinuousModel<const NX: usize, const NU: usize>: Send + Sync {
    /// The right-hand side `f(x, u)`.
    fn f(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX>;

    /// Writes `∂f/∂x` into `fx` and `∂f/∂u` into `fu`.
    fn jacobians(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        fx: &mut SMatrix<f64, NX, NX>,
        fu: &mut SMatrix<f64, NX, NU>,
    );

    /// Writes the Hessian of `yᵀ f(x, u)` with respect to `(x, u)`, in blocks:
    /// `hxx = ∂²/∂x²`, `hxu = ∂²/∂x∂u`, `huu = ∂²/∂u²`.
    #[allow(clippy::too_many_arguments)]
    fn contracted_hessian(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        y: &SVector<f64, NX>,
        hxx: &mut SMatrix<f64, NX, NX>,
        hxu: &mut SMatrix<f64, NX, NU>,
        huu: &mut SMatrix<f64, NU, NU>,
    );
}

/// First and second derivatives of one discrete step, as the solver needs them.
#[derive(Clone, Debug)]
pub struct StepDerivatives<const NX: usize, const NU: usize> {
    /// `∂F/∂x`.
    pub a: SMatrix<f64, NX, NX>,
    /// `∂F/∂u`.
    pub b: SMatrix<f64, NX, NU>,
    /// `∂²(λᵀF)/∂x²`.
    pub hxx: SMatrix<f64, NX, NX>,
    /// `∂²(λᵀF)/∂x∂u`.
    pub hxu: SMatrix<f64, NX, NU>,
    /// `∂²(λᵀF)/∂u²`.
    pub huu: SMatrix<f64, NU, NU>,
}

impl<const NX: usize, const NU: usize> Default for StepDerivatives<NX, NU> {
    fn default() -> Self {
        Self {
            a: SMatrix::zeros(),
            b: SMatrix::zeros(),
            hxx: SMatrix::zeros(),
            hxu: SMatrix::zeros(),
            huu: SMatrix::zeros(),
        }
    }
}

/// A discrete-time model `x⁺ = F(x, u)`: what the optimal-control layer and the solver consume.
pub trait DiscreteModel<const NX: usize, const NU: usize>: Send + Sync {
    /// One step `F(x, u)`.
    fn step(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX>;

    /// [`DiscreteModel::step`] at four points at once (a model may evaluate them in the lanes
    /// of one SIMD register: the closed-form quadrotor does): the same bits as four calls, which
    /// is what the default makes.
    fn step_x4(
        &self,
        x: [&SVector<f64, NX>; 4],
        u: [&SVector<f64, NU>; 4],
    ) -> [SVector<f64, NX>; 4] {
        std::array::from_fn(|l| self.step(x[l], u[l]))
    }

    /// `F(x, u)`, with `A = ∂F/∂x` and `B = ∂F/∂u` written into `d`.
    fn linearize(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> SVector<f64, NX>;

    /// `F(x, u)`, its Jacobians, and the Hessian of `λᵀF(x, u)`, all written into `d`.
    fn linearize_second_order(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        lambda: &SVector<f64, NX>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> SVector<f64, NX>;
}

/// Errors in building a model.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModelError {
    /// A parameter outside its allowed range.
    #[error("{0}")]
    InvalidParameter(#[from] crate::param::ParamError),
}

/// Explicit RK4 with `substeps` sub-steps of `dt / substeps`, input held over the interval.
///
/// ```
/// use highmpc::model::{DiscreteModel, Quadrotor, Rk4, StepDerivatives};
/// use nalgebra::SVector;
///
/// let model = Rk4::new(Quadrotor::default(), 0.04, 4).unwrap();
/// let hover = SVector::<f64, 10>::from([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
/// let u = Quadrotor::default().hover_input();
/// let mut d = StepDerivatives::default();
/// let next = model.linearize(&hover, &u, &mut d);
/// assert!((next - hover).amax() < 1e-12); // hovering stays put
/// assert!((d.a[(0, 7)] - 0.04).abs() < 1e-12); // ∂p/∂v = dt
/// ```
///
/// Derivatives are exact: tangents (columns of `∂/∂(x,u)`) are propagated forward through every
/// stage of every sub-step, then adjoints backward; the Hessian of `λᵀF` is the sum over all
/// evaluations of `f` of the tangent-sandwiched contracted Hessian of `f`, weighted by that
/// evaluation's adjoint.
#[derive(Clone, Debug)]
pub struct Rk4<M> {
    /// The continuous model.
    pub model: M,
    dt: f64,
    substeps: usize,
}

impl<M> Rk4<M> {
    /// Discretise `model` over intervals of `dt` with `substeps` RK4 sub-steps.
    pub fn new(model: M, dt: f64, substeps: usize) -> Result<Self, ModelError> {
        crate::param::positive("dt", dt)?;
        crate::param::count("substeps", substeps as u64, 1, MAX_SUBSTEPS as u64)?;
        Ok(Self {
            model,
            dt,
            substeps,
        })
    }

    /// Interval length.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Number of RK4 sub-steps per interval.
    pub fn substeps(&self) -> usize {
        self.substeps
    }
}

/// One RK4 step of `dt` for any right-hand side (used by simulators and tests).
pub fn rk4_step<const N: usize>(
    f: impl Fn(&SVector<f64, N>) -> SVector<f64, N>,
    x: &SVector<f64, N>,
    dt: f64,
    substeps: usize,
) -> SVector<f64, N> {
    let h = dt / substeps as f64;
    let mut s = *x;
    for _ in 0..substeps {
        let k1 = f(&s);
        let k2 = f(&(s + k1 * (0.5 * h)));
        let k3 = f(&(s + k2 * (0.5 * h)));
        let k4 = f(&(s + k3 * h));
        s += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
    s
}

/// RK4 stage offsets (as fractions of the sub-step) and weights.
const STAGE_OFFSET: [f64; 4] = [0.0, 0.5, 0.5, 1.0];
const STAGE_WEIGHT: [f64; 4] = [1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0];

/// Tangent of one RK4 stage evaluation, kept for the reverse sweep.
#[derive(Clone, Copy)]
struct StageRecord<const NX: usize, const NU: usize> {
    y: SVector<f64, NX>,
    dy_x: SMatrix<f64, NX, NX>,
    dy_u: SMatrix<f64, NX, NU>,
    fx: SMatrix<f64, NX, NX>,
}

/// Forward sweep with tangents; writes `records[4 · sub-step + stage]` when given (for the
/// reverse sweep: every one of the `4 · substeps` records). The products are the fixed-size
/// kernels' in nalgebra's order (the bits of nalgebra's `*`, which was a call per product).
#[inline(always)]
fn rk4_forward<M, const NX: usize, const NU: usize>(
    rk: &Rk4<M>,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    d: &mut StepDerivatives<NX, NU>,
    mut records: Option<&mut [MaybeUninit<StageRecord<NX, NU>>]>,
) -> SVector<f64, NX>
where
    M: ContinuousModel<NX, NU>,
{
    let h = rk.dt / rk.substeps as f64;
    let mut s = *x;
    let mut ds_x = SMatrix::<f64, NX, NX>::identity();
    let mut ds_u = SMatrix::<f64, NX, NU>::zeros();
    let mut fx = SMatrix::<f64, NX, NX>::zeros();
    let mut fu = SMatrix::<f64, NX, NU>::zeros();
    for sub in 0..rk.substeps {
        let mut k = SVector::<f64, NX>::zeros();
        let mut dk_x = SMatrix::<f64, NX, NX>::zeros();
        let mut dk_u = SMatrix::<f64, NX, NU>::zeros();
        let mut acc = SVector::<f64, NX>::zeros();
        let mut acc_x = SMatrix::<f64, NX, NX>::zeros();
        let mut acc_u = SMatrix::<f64, NX, NU>::zeros();
        for stage in 0..4 {
            let c = STAGE_OFFSET[stage] * h;
            let y = s + k * c;
            let dy_x = ds_x + dk_x * c;
            let dy_u = ds_u + dk_u * c;
            k = rk.model.f(&y, u);
            rk.model.jacobians(&y, u, &mut fx, &mut fu);
            dk_x = mat_mul(&fx, &dy_x);
            dk_u = mat_mul(&fx, &dy_u) + fu;
            let w = STAGE_WEIGHT[stage] * h;
            acc += k * w;
            acc_x += dk_x * w;
            acc_u += dk_u * w;
            if let Some(rec) = records.as_deref_mut() {
                rec[sub * 4 + stage].write(StageRecord { y, dy_x, dy_u, fx });
            }
        }
        s += acc;
        ds_x += acc_x;
        ds_u += acc_u;
    }
    d.a = ds_x;
    d.b = ds_u;
    s
}

impl<M, const NX: usize, const NU: usize> DiscreteModel<NX, NU> for Rk4<M>
where
    M: ContinuousModel<NX, NU>,
{
    fn step(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        rk4_step(|s| self.model.f(s, u), x, self.dt, self.substeps)
    }

    fn linearize(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> SVector<f64, NX> {
        wide(
            #[inline(always)]
            || rk4_forward(self, x, u, d, None),
        )
    }

    fn linearize_second_order(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        lambda: &SVector<f64, NX>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> SVector<f64, NX> {
        wide(
            #[inline(always)]
            || rk4_second_order(self, x, u, lambda, d),
        )
    }
}

/// [`DiscreteModel::linearize_second_order`] of [`Rk4`]: the forward sweep with tangents, then
/// the adjoint sweep, each stage's contracted Hessian sandwiched with its tangent. Inlined into
/// the baseline and the AVX2 builds (the same bits: see [`crate::simd`]).
#[inline(always)]
fn rk4_second_order<M, const NX: usize, const NU: usize>(
    rk: &Rk4<M>,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    lambda: &SVector<f64, NX>,
    d: &mut StepDerivatives<NX, NU>,
) -> SVector<f64, NX>
where
    M: ContinuousModel<NX, NU>,
{
    // Room for every stage's record, written by the forward sweep before the reverse sweep
    // reads it (not initialised first: a blank record per slot was 64 KB of stores).
    let mut records = [const { MaybeUninit::<StageRecord<NX, NU>>::uninit() }; 4 * MAX_SUBSTEPS];
    let used = 4 * rk.substeps;
    let out = rk4_forward(rk, x, u, d, Some(&mut records[..used]));
    let h = rk.dt / rk.substeps as f64;
    d.hxx = SMatrix::zeros();
    d.hxu = SMatrix::zeros();
    d.huu = SMatrix::zeros();
    let mut hxx = SMatrix::<f64, NX, NX>::zeros();
    let mut hxu = SMatrix::<f64, NX, NU>::zeros();
    let mut huu = SMatrix::<f64, NU, NU>::zeros();
    // Adjoint of the sub-step's output state.
    let mut xbar = *lambda;
    for sub in (0..rk.substeps).rev() {
        // x⁺ = s + h Σ b_i k_i,  y_i = s + c_i h k_{i−1}: sweep the stages backward.
        let mut ybar_next = SVector::<f64, NX>::zeros();
        let mut sbar = xbar;
        for stage in (0..4).rev() {
            // SAFETY: `rk4_forward` wrote each of the first `used` records, and
            // `sub * 4 + stage < used`.
            let rec = unsafe { records[sub * 4 + stage].assume_init_ref() };
            // Adjoint of k_stage: from x⁺ and from the next stage's argument.
            let c_next = if stage < 3 {
                STAGE_OFFSET[stage + 1] * h
            } else {
                0.0
            };
            let kbar = xbar * (STAGE_WEIGHT[stage] * h) + ybar_next * c_next;
            rk.model
                .contracted_hessian(&rec.y, u, &kbar, &mut hxx, &mut hxu, &mut huu);
            // Sandwich with the tangent [dy_x dy_u; 0 I].
            let hxx_dyx = mat_mul(&hxx, &rec.dy_x);
            let hxx_dyu = mat_mul(&hxx, &rec.dy_u);
            d.hxx += mat_transpose_mul(&rec.dy_x, &hxx_dyx);
            d.hxu += mat_transpose_mul(&rec.dy_x, &(hxx_dyu + hxu));
            let t = mat_transpose_mul(&rec.dy_u, &hxu);
            d.huu += mat_transpose_mul(&rec.dy_u, &hxx_dyu) + t + t.transpose() + huu;
            ybar_next = mat_transpose_mul(&rec.fx, &kbar);
            sbar += ybar_next;
        }
        xbar = sbar;
    }
    out
}

#[cfg(test)]
pub(crate) mod tests {
    pub(crate) use crate::simd::test_values;

    use super::*;

    /// Central-difference Jacobians of a discrete model, for derivative tests.
    pub fn fd_jacobians<const NX: usize, const NU: usize>(
        m: &impl DiscreteModel<NX, NU>,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        eps: f64,
    ) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
        central_jacobians(|x, u| m.step(x, u), x, u, eps)
    }

    /// Central differences of the exact Jacobians contracted with `λ`: the Hessian of `λᵀF`.
    pub fn fd_hessian<const NX: usize, const NU: usize>(
        m: &impl DiscreteModel<NX, NU>,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        lambda: &SVector<f64, NX>,
        eps: f64,
    ) -> StepDerivatives<NX, NU> {
        let grad = |x: &SVector<f64, NX>, u: &SVector<f64, NU>| {
            let mut d = StepDerivatives::<NX, NU>::default();
            m.linearize(x, u, &mut d);
            (d.a.transpose() * lambda, d.b.transpose() * lambda)
        };
        central_hessian(grad, x, u, eps)
    }

    /// The sweep written with nalgebra's products: the oracle of [`Rk4`]'s kernel products.
    fn nalgebra_sweep<M: ContinuousModel<NX, NU>, const NX: usize, const NU: usize>(
        rk: &Rk4<M>,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        lambda: &SVector<f64, NX>,
    ) -> (SVector<f64, NX>, StepDerivatives<NX, NU>) {
        let h = rk.dt / rk.substeps as f64;
        let (mut s, mut ds_x, mut ds_u) =
            (*x, SMatrix::<f64, NX, NX>::identity(), SMatrix::zeros());
        let (mut fx, mut fu) = (SMatrix::zeros(), SMatrix::zeros());
        let mut records = Vec::new();
        for _ in 0..rk.substeps {
            let (mut k, mut dk_x, mut dk_u) =
                (SVector::zeros(), SMatrix::zeros(), SMatrix::zeros());
            let (mut acc, mut acc_x, mut acc_u) =
                (SVector::zeros(), SMatrix::zeros(), SMatrix::zeros());
            for stage in 0..4 {
                let c = STAGE_OFFSET[stage] * h;
                let y = s + k * c;
                let (dy_x, dy_u) = (ds_x + dk_x * c, ds_u + dk_u * c);
                k = rk.model.f(&y, u);
                rk.model.jacobians(&y, u, &mut fx, &mut fu);
                dk_x = fx * dy_x;
                dk_u = fx * dy_u + fu;
                let w = STAGE_WEIGHT[stage] * h;
                acc += k * w;
                acc_x += dk_x * w;
                acc_u += dk_u * w;
                records.push((y, dy_x, dy_u, fx));
            }
            s += acc;
            ds_x += acc_x;
            ds_u += acc_u;
        }
        let mut d = StepDerivatives::<NX, NU>::default();
        (d.a, d.b) = (ds_x, ds_u);
        let (mut hxx, mut hxu, mut huu) = (SMatrix::zeros(), SMatrix::zeros(), SMatrix::zeros());
        let mut xbar = *lambda;
        for sub in (0..rk.substeps).rev() {
            let (mut ybar_next, mut sbar) = (SVector::<f64, NX>::zeros(), xbar);
            for stage in (0..4).rev() {
                let (y, dy_x, dy_u, fx) = &records[sub * 4 + stage];
                let c_next = if stage < 3 {
                    STAGE_OFFSET[stage + 1] * h
                } else {
                    0.0
                };
                let kbar = xbar * (STAGE_WEIGHT[stage] * h) + ybar_next * c_next;
                rk.model
                    .contracted_hessian(y, u, &kbar, &mut hxx, &mut hxu, &mut huu);
                let (hxx_dyx, hxx_dyu) = (hxx * dy_x, hxx * dy_u);
                d.hxx += dy_x.transpose() * hxx_dyx;
                d.hxu += dy_x.transpose() * (hxx_dyu + hxu);
                let t = dy_u.transpose() * hxu;
                d.huu += dy_u.transpose() * hxx_dyu + t + t.transpose() + huu;
                ybar_next = fx.transpose() * kbar;
                sbar += ybar_next;
            }
            xbar = sbar;
        }
        (s, d)
    }

    /// [`Rk4`]'s derivatives are bit for bit those of the sweep written with nalgebra's
    /// products (the iterates of every generic and AD model depend on it), for the quadrotor's
    /// hand-written and automatic derivatives and the pendulum, at several sub-step counts.
    #[test]
    fn rk4_sweep_has_nalgebras_bits() {
        fn same<M: ContinuousModel<NX, NU> + Clone, const NX: usize, const NU: usize>(
            model: M,
            seed: u64,
        ) {
            let mut next = test_values(seed);
            for substeps in [1, 3, 4] {
                let rk = Rk4::new(model.clone(), 0.04, substeps).unwrap();
                for _ in 0..5 {
                    let x = SVector::<f64, NX>::from_fn(|_, _| next());
                    let u = SVector::<f64, NU>::from_fn(|_, _| next() * 3.0);
                    let l = SVector::<f64, NX>::from_fn(|_, _| next());
                    let (next_ref, d_ref) = nalgebra_sweep(&rk, &x, &u, &l);
                    let mut d = StepDerivatives::default();
                    assert_eq!(rk.linearize_second_order(&x, &u, &l, &mut d), next_ref);
                    assert_eq!((d.a, d.b), (d_ref.a, d_ref.b));
                    assert_eq!((d.hxx, d.hxu, d.huu), (d_ref.hxx, d_ref.hxu, d_ref.huu));
                    let mut d1 = StepDerivatives::default();
                    assert_eq!(rk.linearize(&x, &u, &mut d1), next_ref);
                    assert_eq!((d1.a, d1.b), (d_ref.a, d_ref.b));
                }
            }
        }
        same(Quadrotor::default(), 1);
        same(AutoDiff(Quadrotor::default()), 2);
        /// A small nonlinear model of another size (a cart-pole's shape).
        #[derive(Clone, Copy)]
        struct Cart;
        impl AutoDiffModel<4, 1> for Cart {
            fn f<T: AdScalar>(&self, x: &SVector<T, 4>, u: &SVector<T, 1>) -> SVector<T, 4> {
                let (s, c) = (x[1].sin(), x[1].cos());
                SVector::from([x[2], x[3], u[0] + s * x[3] * x[3], -c * u[0] - s * 9.81])
            }
        }
        same(AutoDiff(Cart), 3);
    }
}
