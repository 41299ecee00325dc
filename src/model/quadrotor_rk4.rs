//! The quadrotor's RK4 step in closed form, with exact derivatives: the solver's hot path.
//!
//! The input is constant over an interval, so RK4 applied to `q̇ = M q` with `M = ½Ω(ω)` is a
//! polynomial in `M`, and `M² = −σ I` with `σ = |ω|²/4` (Ω is skew-symmetric with orthogonal
//! columns). Every RK4 stage quaternion is therefore `Q_j = (α_j(σ) I + β_j(σ) M) q₀` with scalar
//! polynomials `α_j`, `β_j` that depend only on the sub-step length. The velocity and position
//! increments are fixed weighted sums over the stages of `c g(Q_j)`, where `g(Q)_r = Qᵀ G_r Q` is
//! the thrust direction (a quadratic form). Summing the stages once, at construction, gives the
//! exact RK4 step as
//!
//! ```text
//! q₊ = α_E q + β_E m,                         m = M q   (= q̇)
//! v₊ = v + g_vec Σa + c [A₁ᵛ qᵀG q + 2A₂ᵛ qᵀG m + A₃ᵛ mᵀG m]
//! p₊ = p + dt v + g_vec Σb + c [A₁ᵖ qᵀG q + 2A₂ᵖ qᵀG m + A₃ᵖ mᵀG m]
//! ```
//!
//! with `A_kˣ(σ) = Σ_j w_jˣ (α_j², α_jβ_j, β_j²)_k` polynomials in σ. Its Jacobian and the Hessian
//! of `λᵀF` then follow by the chain rule through the intermediates `(q, m, σ, c)`: a few 4×4
//! products instead of tangent and adjoint sweeps through 16 evaluations of `f` (about ten times
//! cheaper). It is exactly the RK4 step up to rounding; the generic [`Rk4`](super::Rk4), which
//! sweeps through the integrator, is the test oracle.
//!
//! The model's thrust scale `k` multiplies `c` everywhere (`c` above is the produced thrust
//! `k·c`; the derivatives in `c` gain the factor `k`), and its constant external acceleration
//! `d` enters like gravity, with the weights `dt` in `v₊` and `dt²/2` in `p₊` (RK4 is exact for
//! a constant): neither changes the polynomials, so [`QuadrotorRk4::set_quadrotor`] is cheap.

use super::quadrotor::{Quadrotor, NU, NX};
use super::{DiscreteModel, ModelError, StepDerivatives, MAX_SUBSTEPS};
use crate::simd::kernels::{mat_mul as mul, mat_tr_mul as tr_mul};
use crate::simd::{wide, F64x4, Lane};
use nalgebra::{ArrayStorage, Matrix3, Matrix4, Matrix4x3, SMatrix, SVector, Vector3, Vector4};

/// Coefficients per polynomial: the stage products squared have degree ≤ 4·S − 2.
const POLY_LEN: usize = 4 * MAX_SUBSTEPS;

/// The eight polynomials in σ the closed form needs, stored coefficient-major so that one Horner
/// step updates all eight at once.
const N_POLY: usize = 8;
const ALPHA_E: usize = 0;
const BETA_E: usize = 1;
/// `A₁ᵛ, A₂ᵛ, A₃ᵛ` at 2..5 and `A₁ᵖ, A₂ᵖ, A₃ᵖ` at 5..8.
const A_V: usize = 2;
const A_P: usize = 5;

/// A polynomial in σ (coefficient `k` multiplies `σᵏ`), used only at construction.
type Poly = Vec<f64>;

fn poly_add(a: &Poly, b: &Poly) -> Poly {
    let mut out = vec![0.0; a.len().max(b.len())];
    for (i, v) in a.iter().enumerate() {
        out[i] += v;
    }
    for (i, v) in b.iter().enumerate() {
        out[i] += v;
    }
    out
}

fn poly_mul(a: &Poly, b: &Poly) -> Poly {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

fn poly_scale(a: &Poly, s: f64) -> Poly {
    a.iter().map(|v| v * s).collect()
}

/// `σ · a`.
fn poly_shift(a: &Poly) -> Poly {
    let mut out = vec![0.0];
    out.extend_from_slice(a);
    out
}

/// `a I + b M` with `M² = −σ I`: the algebra RK4 generates from `M`.
#[derive(Clone)]
struct Pair {
    a: Poly,
    b: Poly,
}

impl Pair {
    fn identity() -> Self {
        Self {
            a: vec![1.0],
            b: vec![0.0],
        }
    }

    fn mul(&self, o: &Pair) -> Pair {
        // (a₁ + b₁M)(a₂ + b₂M) = a₁a₂ − σ b₁b₂ + (a₁b₂ + b₁a₂) M
        Pair {
            a: poly_add(
                &poly_mul(&self.a, &o.a),
                &poly_scale(&poly_shift(&poly_mul(&self.b, &o.b)), -1.0),
            ),
            b: poly_add(&poly_mul(&self.a, &o.b), &poly_mul(&self.b, &o.a)),
        }
    }

    /// `I + s M · self`.
    fn identity_plus_m_times(&self, s: f64) -> Pair {
        // M (a + bM) = −σ b + a M
        Pair {
            a: poly_add(&vec![1.0], &poly_scale(&poly_shift(&self.b), -s)),
            b: poly_scale(&self.a, s),
        }
    }
}

/// RK4 stage offsets (fractions of the sub-step) and weights.
const STAGE_OFFSET: [f64; 4] = [0.0, 0.5, 0.5, 1.0];
const STAGE_WEIGHT: [f64; 4] = [1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0];

/// `G(ν) = Σ_r ν_r G_r`, the thrust-direction quadratic forms contracted with `ν`
/// (`g(q)_r = qᵀ G_r q`).
#[inline(always)]
fn g_matrix(nu: &Vector3<f64>) -> Matrix4<f64> {
    let (a, b, c) = (nu[0], nu[1], nu[2]);
    Matrix4::new(
        c, -b, a, 0.0, //
        -b, -c, 0.0, a, //
        a, 0.0, -c, b, //
        0.0, a, b, c,
    )
}

/// `(aᵀ G_r b)_r`, the three symmetric bilinear forms of the thrust direction.
#[inline(always)]
fn g_forms<T: Lane>(a: &Vector4<T>, b: &Vector4<T>) -> Vector3<T> {
    Vector3::new(
        a[0] * b[2] + a[2] * b[0] + a[1] * b[3] + a[3] * b[1],
        a[2] * b[3] + a[3] * b[2] - a[0] * b[1] - a[1] * b[0],
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] + a[3] * b[3],
    )
}

/// `Ω_b v` for the basis matrices of `Ω(ω) = Σ_b ω_b Ω_b`.
#[inline(always)]
fn omega_basis(b: usize, v: &Vector4<f64>) -> Vector4<f64> {
    match b {
        0 => Vector4::new(-v[1], v[0], v[3], -v[2]),
        1 => Vector4::new(-v[2], -v[3], v[0], v[1]),
        _ => Vector4::new(-v[3], v[2], -v[1], v[0]),
    }
}

/// `M = ½ Ω(ω)`.
#[inline(always)]
fn half_omega<T: Lane>(wx: T, wy: T, wz: T) -> Matrix4<T> {
    let z = T::zero();
    Matrix4::new(
        z, -wx, -wy, -wz, //
        wx, z, wz, -wy, //
        wy, -wz, z, wx, //
        wz, wy, -wx, z,
    ) * T::splat(0.5)
}

/// The quadrotor of docs/problem.md §1 discretised by RK4 with `substeps` sub-steps per interval, evaluated
/// in closed form (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadrotorRk4 {
    quad: Quadrotor,
    dt: f64,
    substeps: usize,
    /// `coeffs[k][i]`: coefficient of `σᵏ` in polynomial `i`.
    coeffs: [[f64; N_POLY]; POLY_LEN],
    /// Number of coefficients in use (the highest degree + 1).
    len: usize,
    /// `Σ_j a_j` and `Σ_j b_j`: the weights of gravity in `v₊` and `p₊` (`dt` and `dt²/2`).
    sum_a: f64,
    sum_b: f64,
}

/// The closed form's intermediates at one `(x, u)`.
struct Point {
    q: Vector4<f64>,
    /// `m = M q`.
    m: Vector4<f64>,
    /// `∂σ/∂ω = ω/2`.
    s: Vector3<f64>,
    /// The produced thrust `k·c`.
    c: f64,
    /// `M = ½Ω(ω) = ∂m/∂q`.
    mm: Matrix4<f64>,
    /// `N = ∂m/∂ω` (column `b` is `½Ω_b q`).
    n: Matrix4x3<f64>,
    /// Value, first and second σ-derivative of every polynomial.
    poly: [[f64; 3]; N_POLY],
    gqq: Vector3<f64>,
    gqm: Vector3<f64>,
    gmm: Vector3<f64>,
}

impl Point {
    /// `Σ_k A_k^{(d)} · (gqq, 2 gqm, gmm)_k` for the family starting at `base`.
    #[inline(always)]
    fn phi(&self, base: usize, d: usize) -> Vector3<f64> {
        self.gqq * self.poly[base][d]
            + self.gqm * (2.0 * self.poly[base + 1][d])
            + self.gmm * self.poly[base + 2][d]
    }
}

impl QuadrotorRk4 {
    /// Discretise `quad` over intervals of `dt` with `substeps` RK4 sub-steps.
    pub fn new(quad: Quadrotor, dt: f64, substeps: usize) -> Result<Self, ModelError> {
        // Same validation as the generic integrator.
        super::Rk4::new(quad, dt, substeps)?;
        quad.validate()?;
        let h = dt / substeps as f64;
        // Stage matrices of one sub-step, Y₁ = I, Y_i = I + c_i h M Y_{i−1}, and its propagator
        // P = I + h M Σ w_i Y_i.
        let mut stage = vec![Pair::identity()];
        for i in 1..4 {
            let next = stage[i - 1].identity_plus_m_times(STAGE_OFFSET[i] * h);
            stage.push(next);
        }
        let mut weighted = Pair {
            a: vec![0.0],
            b: vec![0.0],
        };
        for (y, w) in stage.iter().zip(STAGE_WEIGHT) {
            weighted = Pair {
                a: poly_add(&weighted.a, &poly_scale(&y.a, w)),
                b: poly_add(&weighted.b, &poly_scale(&y.b, w)),
            };
        }
        let propagator = weighted.identity_plus_m_times(h);
        let mut polys: Vec<Poly> = vec![vec![0.0]; N_POLY];
        let (mut sum_a, mut sum_b) = (0.0, 0.0);
        let mut start = Pair::identity();
        for n in 0..substeps {
            for (i, y) in stage.iter().enumerate() {
                let qj = y.mul(&start);
                // Weight of stage (n, i) in v₊, and in p₊ (through the later sub-steps' h·v and
                // through the next stage of this sub-step).
                let a = h * STAGE_WEIGHT[i];
                let later = (substeps - 1 - n) as f64;
                let next_stage = if i < 3 {
                    STAGE_WEIGHT[i + 1] * STAGE_OFFSET[i + 1]
                } else {
                    0.0
                };
                let b = h * h * (STAGE_WEIGHT[i] * later + next_stage);
                sum_a += a;
                sum_b += b;
                let forms = [
                    poly_mul(&qj.a, &qj.a),
                    poly_mul(&qj.a, &qj.b),
                    poly_mul(&qj.b, &qj.b),
                ];
                for (k, f) in forms.iter().enumerate() {
                    polys[A_V + k] = poly_add(&polys[A_V + k], &poly_scale(f, a));
                    polys[A_P + k] = poly_add(&polys[A_P + k], &poly_scale(f, b));
                }
            }
            start = propagator.mul(&start);
        }
        polys[ALPHA_E] = start.a;
        polys[BETA_E] = start.b;
        let mut coeffs = [[0.0; N_POLY]; POLY_LEN];
        let mut len = 0;
        for (i, p) in polys.iter().enumerate() {
            debug_assert!(p.len() <= POLY_LEN);
            for (k, v) in p.iter().enumerate().take(POLY_LEN) {
                coeffs[k][i] = *v;
            }
            len = len.max(p.len().min(POLY_LEN));
        }
        Ok(Self {
            quad,
            dt,
            substeps,
            coeffs,
            len,
            sum_a,
            sum_b,
        })
    }

    /// The continuous model.
    pub fn quadrotor(&self) -> &Quadrotor {
        &self.quad
    }

    /// Replaces the continuous model's parameters (e.g. with an online estimate of the thrust
    /// scale and the external acceleration) and keeps `dt` and the sub-steps. Cheap: the
    /// closed form's polynomials depend on neither. On an invalid `quad` nothing changes.
    pub fn set_quadrotor(&mut self, quad: Quadrotor) -> Result<(), ModelError> {
        quad.validate()?;
        self.quad = quad;
        Ok(())
    }

    /// Interval length.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// RK4 sub-steps per interval.
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// `F(x, u)` from the quaternion `q₊` and the thrust forms `Φᵖ`, `Φᵛ` of the closed form
    /// (over a [`Lane`] type: one point, or four in lanes).
    #[inline(always)]
    fn assemble<T: Lane>(
        &self,
        x: &SVector<T, NX>,
        c: T,
        q_next: &Vector4<T>,
        phi_p: &Vector3<T>,
        phi_v: &Vector3<T>,
    ) -> SVector<T, NX> {
        let mut next = SVector::<T, NX>::from_data(ArrayStorage([[T::zero(); NX]]));
        let dt = T::splat(self.dt);
        for r in 0..3 {
            next[r] = x[r] + dt * x[7 + r] + c * phi_p[r];
            next[7 + r] = x[7 + r] + c * phi_v[r];
        }
        next[2] -= T::splat(self.quad.gravity * self.sum_b);
        next[9] -= T::splat(self.quad.gravity * self.sum_a);
        let d = &self.quad.acceleration;
        // Skipped when zero: the default model's results stay bit-identical (no `+ 0.0`).
        if *d != [0.0; 3] {
            for r in 0..3 {
                next[r] += T::splat(d[r] * self.sum_b);
                next[7 + r] += T::splat(d[r] * self.sum_a);
            }
        }
        for i in 0..4 {
            next[3 + i] = q_next[i];
        }
        next
    }

    /// The closed form's step, values only (no σ-derivatives, no Jacobians), over a [`Lane`]
    /// type.
    #[inline(always)]
    fn step_lanes<T: Lane>(&self, x: &SVector<T, NX>, u: &SVector<T, NU>) -> SVector<T, NX> {
        let q = Vector4::new(x[3], x[4], x[5], x[6]);
        let (wx, wy, wz) = (u[1], u[2], u[3]);
        let c = T::splat(self.quad.thrust_scale) * u[0];
        let sigma = T::splat(0.25) * (wx * wx + wy * wy + wz * wz);
        let m = half_omega(wx, wy, wz) * q;
        let mut v = [T::zero(); N_POLY];
        for row in self.coeffs[..self.len].iter().rev() {
            for i in 0..N_POLY {
                v[i] = v[i] * sigma + T::splat(row[i]);
            }
        }
        let (gqq, gqm, gmm) = (g_forms(&q, &q), g_forms(&q, &m), g_forms(&m, &m));
        let two = T::splat(2.0);
        let phi = |base: usize| gqq * v[base] + gqm * (two * v[base + 1]) + gmm * v[base + 2];
        let qn = q * v[ALPHA_E] + m * v[BETA_E];
        self.assemble(x, c, &qn, &phi(A_P), &phi(A_V))
    }

    /// [`DiscreteModel::step_x4`]'s body: [`Self::step_lanes`] on four lanes.
    #[inline(always)]
    fn step_x4_impl(
        &self,
        x: [&SVector<f64, NX>; 4],
        u: [&SVector<f64, NU>; 4],
    ) -> [SVector<f64, NX>; 4] {
        fn gather<const N: usize>(v: [&SVector<f64, N>; 4]) -> SVector<F64x4, N> {
            SVector::from_data(ArrayStorage([std::array::from_fn(|i| {
                F64x4([v[0][i], v[1][i], v[2][i], v[3][i]])
            })]))
        }
        let next = self.step_lanes(&gather(x), &gather(u));
        std::array::from_fn(|l| {
            SVector::from_data(ArrayStorage([std::array::from_fn(|i| next[i].0[l])]))
        })
    }

    /// The intermediates, the step `F(x, u)`, and the Jacobians written into `d.a`, `d.b`.
    #[inline(always)]
    fn forward(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> (Point, SVector<f64, NX>) {
        let q = Vector4::new(x[3], x[4], x[5], x[6]);
        let (k, wx, wy, wz) = (self.quad.thrust_scale, u[1], u[2], u[3]);
        // The produced thrust; k·c is exact for k = 1.
        let c = k * u[0];
        let sigma = 0.25 * (wx * wx + wy * wy + wz * wz);
        let mm = half_omega(wx, wy, wz);
        let m = mul(&mm, &q);
        let n = Matrix4x3::from_columns(&[
            omega_basis(0, &q) * 0.5,
            omega_basis(1, &q) * 0.5,
            omega_basis(2, &q) * 0.5,
        ]);
        // Horner with first and second derivatives, all polynomials at once.
        let (mut v, mut d1, mut d2) = ([0.0; N_POLY], [0.0; N_POLY], [0.0; N_POLY]);
        for row in self.coeffs[..self.len].iter().rev() {
            for i in 0..N_POLY {
                d2[i] = d2[i] * sigma + 2.0 * d1[i];
                d1[i] = d1[i] * sigma + v[i];
                v[i] = v[i] * sigma + row[i];
            }
        }
        let mut poly = [[0.0; 3]; N_POLY];
        for i in 0..N_POLY {
            poly[i] = [v[i], d1[i], d2[i]];
        }
        let pt = Point {
            q,
            m,
            s: Vector3::new(0.5 * wx, 0.5 * wy, 0.5 * wz),
            c,
            mm,
            n,
            poly,
            gqq: g_forms(&q, &q),
            gqm: g_forms(&q, &m),
            gmm: g_forms(&m, &m),
        };
        let [alpha_e, alpha_e1, _] = pt.poly[ALPHA_E];
        let [beta_e, beta_e1, _] = pt.poly[BETA_E];
        let phi_p = pt.phi(A_P, 0);
        let phi_v = pt.phi(A_V, 0);
        let next = self.assemble(x, c, &(q * alpha_e + m * beta_e), &phi_p, &phi_v);

        // Jacobians. p, v rows: ∂p₊/∂p = ∂v₊/∂v = I, ∂p₊/∂v = dt I.
        // Whole-array stores (vectorised) rather than nalgebra's `fill`, whose per-entry strided
        // iterator took a quarter of the derivatives' time; the same zeros.
        d.a = SMatrix::zeros();
        d.b = SMatrix::zeros();
        for i in 0..3 {
            d.a[(i, i)] = 1.0;
            d.a[(i, 7 + i)] = self.dt;
            d.a[(7 + i, 7 + i)] = 1.0;
        }
        // q rows: ∂q₊/∂q = α_E I + β_E M, ∂q₊/∂ω = (α_E' q + β_E' m) sᵀ + β_E N.
        let dq_dsigma = q * alpha_e1 + m * beta_e1;
        for i in 0..4 {
            for j in 0..4 {
                d.a[(3 + i, 3 + j)] = beta_e * mm[(i, j)];
            }
            d.a[(3 + i, 3 + i)] += alpha_e;
            for b in 0..3 {
                d.b[(3 + i, 1 + b)] = dq_dsigma[i] * pt.s[b] + beta_e * n[(i, b)];
            }
        }
        // p and v rows: X_r = c Φ_r(q, m, σ).
        let gq = g_columns(&q);
        let gm = g_columns(&m);
        for (base, row0, phi) in [(A_P, 0, phi_p), (A_V, 7, phi_v)] {
            let [a1, a2, a3] = [pt.poly[base][0], pt.poly[base + 1][0], pt.poly[base + 2][0]];
            let phi1 = pt.phi(base, 1);
            for r in 0..3 {
                let t = gq.column(r) * (2.0 * a1) + gm.column(r) * (2.0 * a2);
                let um = gq.column(r) * (2.0 * a2) + gm.column(r) * (2.0 * a3);
                let dq = t + tr_mul(&mm, &um);
                let dw = tr_mul(&n, &um) + pt.s * phi1[r];
                for j in 0..4 {
                    d.a[(row0 + r, 3 + j)] = c * dq[j];
                }
                d.b[(row0 + r, 0)] = k * phi[r];
                for b in 0..3 {
                    d.b[(row0 + r, 1 + b)] = c * dw[b];
                }
            }
        }
        (pt, next)
    }
}

/// `[G₀ v, G₁ v, G₂ v]` as columns.
#[inline(always)]
fn g_columns(v: &Vector4<f64>) -> Matrix4x3<f64> {
    Matrix4x3::new(
        v[2], -v[1], v[0], //
        v[3], -v[0], -v[1], //
        v[0], v[3], -v[2], //
        v[1], v[2], v[3],
    )
}

impl DiscreteModel<NX, NU> for QuadrotorRk4 {
    fn step(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        self.step_lanes(x, u)
    }

    fn step_x4(
        &self,
        x: [&SVector<f64, NX>; 4],
        u: [&SVector<f64, NU>; 4],
    ) -> [SVector<f64, NX>; 4] {
        wide(
            #[inline(always)]
            || self.step_x4_impl(x, u),
        )
    }

    fn linearize(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> SVector<f64, NX> {
        self.forward(x, u, d).1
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
            || self.second_order(x, u, lambda, d),
        )
    }
}

impl QuadrotorRk4 {
    /// [`DiscreteModel::linearize_second_order`]'s body, inlined into the baseline and the AVX2
    /// builds (the same bits: see `solver::simd`).
    #[inline(always)]
    fn second_order(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        lambda: &SVector<f64, NX>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> SVector<f64, NX> {
        let (pt, next) = self.forward(x, u, d);
        let (q, m, s, c, mm, n) = (&pt.q, &pt.m, &pt.s, pt.c, &pt.mm, &pt.n);
        let lp = Vector3::new(lambda[0], lambda[1], lambda[2]);
        let lq = Vector4::new(lambda[3], lambda[4], lambda[5], lambda[6]);
        let lv = Vector3::new(lambda[7], lambda[8], lambda[9]);
        // ν_k^{(d)} = A_kᵖ^{(d)} λ_p + A_kᵛ^{(d)} λ_v: λᵀF's quadratic forms, and their σ-derivatives.
        let nu = |k: usize, dd: usize| lp * pt.poly[A_P + k][dd] + lv * pt.poly[A_V + k][dd];
        let psi = |dd: usize| {
            nu(0, dd).dot(&pt.gqq) + 2.0 * nu(1, dd).dot(&pt.gqm) + nu(2, dd).dot(&pt.gmm)
        };
        let [_, alpha_e1, alpha_e2] = pt.poly[ALPHA_E];
        let [beta_e, beta_e1, beta_e2] = pt.poly[BETA_E];
        let g1 = g_matrix(&nu(0, 0));
        let g2 = g_matrix(&nu(1, 0));
        let g3 = g_matrix(&nu(2, 0));
        let g1s = g_matrix(&nu(0, 1));
        let g2s = g_matrix(&nu(1, 1));
        let g3s = g_matrix(&nu(2, 1));
        let (psi1, psi2) = (psi(1), psi(2));
        let (lq_q, lq_m) = (lq.dot(q), lq.dot(m));
        // Derivatives of L = λᵀF over the intermediates (q, m, σ, c).
        let l_qq = g1 * (2.0 * c);
        let l_qm = g2 * (2.0 * c);
        let l_mm = g3 * (2.0 * c);
        let l_qs = lq * alpha_e1 + (mul(&g1s, q) + mul(&g2s, m)) * (2.0 * c);
        let l_ms = lq * beta_e1 + (mul(&g2s, q) + mul(&g3s, m)) * (2.0 * c);
        let l_ss = alpha_e2 * lq_q + beta_e2 * lq_m + c * psi2;
        let l_qc = (mul(&g1, q) + mul(&g2, m)) * 2.0;
        let l_mc = (mul(&g2, q) + mul(&g3, m)) * 2.0;
        let grad_m = lq * beta_e + l_mc * c;
        let grad_s = alpha_e1 * lq_q + beta_e1 * lq_m + c * psi1;
        // Chain rule through q = q, m = M(ω) q, σ = |ω|²/4, c = c.
        let t = mul(&l_qm, mm);
        let l_mm_m = mul(&l_mm, mm);
        let h_qq = l_qq + t + t.transpose() + tr_mul(mm, &l_mm_m);
        // L depends on the commanded c through k·c: its c-derivatives gain the factor k.
        let k = self.quad.thrust_scale;
        let h_qc = (l_qc + tr_mul(mm, &l_mc)) * k;
        let l_mm_n = mul(&l_mm, n);
        let mut h_qw = mul(&l_qm, n)
            + mul(&l_qs, &s.transpose())
            + tr_mul(mm, &(l_mm_n + mul(&l_ms, &s.transpose())));
        for b in 0..3 {
            // ∂²m/∂q∂ω_b = ½Ω_b, contracted with ∂L/∂m: (½Ω_b)ᵀ ∂L/∂m = −½Ω_b ∂L/∂m.
            let col = omega_basis(b, &grad_m) * -0.5;
            for j in 0..4 {
                h_qw[(j, b)] += col[j];
            }
        }
        let h_cw = (tr_mul(n, &l_mc) + s * psi1) * k;
        let nt_lms = tr_mul(n, &l_ms);
        let h_ww = tr_mul(n, &l_mm_n)
            + mul(&nt_lms, &s.transpose())
            + mul(s, &nt_lms.transpose())
            + mul(s, &s.transpose()) * l_ss
            + Matrix3::identity() * (0.5 * grad_s);
        d.hxx = SMatrix::zeros();
        d.hxu = SMatrix::zeros();
        d.huu = SMatrix::zeros();
        for i in 0..4 {
            for j in 0..4 {
                d.hxx[(3 + i, 3 + j)] = h_qq[(i, j)];
            }
            d.hxu[(3 + i, 0)] = h_qc[i];
            for b in 0..3 {
                d.hxu[(3 + i, 1 + b)] = h_qw[(i, b)];
            }
        }
        for b in 0..3 {
            d.huu[(0, 1 + b)] = h_cw[b];
            d.huu[(1 + b, 0)] = h_cw[b];
            for e in 0..3 {
                d.huu[(1 + b, 1 + e)] = h_ww[(b, e)];
            }
        }
        next
    }
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ContinuousModel, Rk4};

    use crate::model::tests::test_values as lcg;

    /// [`closed_form_bits_are_pinned`]'s hash (of commit 99651e9's kernel).
    const PINNED: u64 = 0xfb0d_2e83_1d58_1e5d;

    /// The closed form against the generic integrator's sweeps, which share no code with it:
    /// several step sizes and sub-step counts, non-unit quaternions (solver iterates are not
    /// normalised), fast rotations.
    #[test]
    fn closed_form_equals_the_generic_integrator() {
        let mut next = lcg(12345);
        let perturbed = Quadrotor {
            thrust_scale: 1.3,
            acceleration: [-0.4, 2.5, -1.0],
            ..Default::default()
        };
        let cases = [(0.04, 4), (0.04, 1), (0.1, 2), (0.02, 8), (0.3, 3)];
        for ((dt, substeps), quad) in cases
            .into_iter()
            .flat_map(|c| [(c, Quadrotor::default()), (c, perturbed)])
        {
            let fast = QuadrotorRk4::new(quad, dt, substeps).unwrap();
            let generic = Rk4::new(quad, dt, substeps).unwrap();
            for _ in 0..20 {
                let mut x = SVector::<f64, NX>::from_fn(|_, _| 2.0 * next());
                let q = x.fixed_rows::<4>(3).normalize() * (1.0 + 0.5 * next());
                x.fixed_rows_mut::<4>(3).copy_from(&q);
                let u = SVector::<f64, NU>::new(
                    11.0 + 9.0 * next(),
                    10.0 * next(),
                    10.0 * next(),
                    10.0 * next(),
                );
                let lam = SVector::<f64, NX>::from_fn(|_, _| 100.0 * next());
                let mut a = StepDerivatives::default();
                let mut b = StepDerivatives::default();
                let fa = fast.linearize_second_order(&x, &u, &lam, &mut a);
                let fb = generic.linearize_second_order(&x, &u, &lam, &mut b);
                let ctx = format!("dt {dt} substeps {substeps} {quad:?}");
                assert!((fa - fb).amax() < 1e-12, "{ctx}: F {}", (fa - fb).amax());
                assert!((fa - fast.step(&x, &u)).amax() < 1e-12, "{ctx}: step");
                let plant = crate::model::rk4_step(|s| fast.quadrotor().f(s, &u), &x, dt, substeps);
                assert!((fa - plant).amax() < 1e-12, "{ctx}: rk4_step");
                assert!(
                    (a.a - b.a).amax() < 1e-11,
                    "{ctx}: A {}",
                    (a.a - b.a).amax()
                );
                assert!(
                    (a.b - b.b).amax() < 1e-11,
                    "{ctx}: B {}",
                    (a.b - b.b).amax()
                );
                for (name, e) in [
                    ("Hxx", (a.hxx - b.hxx).amax()),
                    ("Hxu", (a.hxu - b.hxu).amax()),
                    ("Huu", (a.huu - b.huu).amax()),
                ] {
                    assert!(e < 1e-9, "{ctx}: {name} {e}");
                }
                let mut c = StepDerivatives::default();
                let fc = fast.linearize(&x, &u, &mut c);
                assert!((fc - fa).amax() == 0.0);
                assert!((c.a - a.a).amax() == 0.0 && (c.b - a.b).amax() == 0.0);
            }
        }
    }

    /// The closed form's bits, pinned: a hash of `F`, the Jacobians and the Hessian blocks (and
    /// of `step` and `linearize`) over deterministic test values, as the kernel computed them at
    /// commit 99651e9, before its rewrites for speed. The tolerance tests above would not notice
    /// a rewrite that moves a bit; the solver's iterates would.
    #[test]
    fn closed_form_bits_are_pinned() {
        let mut next = lcg(2026);
        let perturbed = Quadrotor {
            thrust_scale: 1.3,
            acceleration: [-0.4, 2.5, -1.0],
            ..Default::default()
        };
        let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
        let mut mix = |v: &[f64]| {
            for e in v {
                hash = (hash ^ e.to_bits()).wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        for (quad, dt, substeps) in [(Quadrotor::default(), 0.04, 4), (perturbed, 0.1, 2)] {
            let model = QuadrotorRk4::new(quad, dt, substeps).unwrap();
            for _ in 0..40 {
                let x = SVector::<f64, NX>::from_fn(|_, _| next());
                let u = SVector::<f64, NU>::new(
                    10.0 + 5.0 * next(),
                    4.0 * next(),
                    4.0 * next(),
                    4.0 * next(),
                );
                let lam = SVector::<f64, NX>::from_fn(|_, _| 10.0 * next());
                let mut d = StepDerivatives::default();
                mix(model
                    .linearize_second_order(&x, &u, &lam, &mut d)
                    .as_slice());
                for m in [d.a.as_slice(), d.b.as_slice(), d.hxx.as_slice()] {
                    mix(m);
                }
                mix(d.hxu.as_slice());
                mix(d.huu.as_slice());
                mix(model.step(&x, &u).as_slice());
                mix(model.linearize(&x, &u, &mut d).as_slice());
                mix(d.a.as_slice());
                mix(d.b.as_slice());
            }
        }
        assert_eq!(hash, PINNED, "{hash:#018x}");
    }

    /// The four-lane step is four steps, bit for bit (the line search's trial points use it),
    /// for the default and a perturbed model, in the AVX2 and in the baseline build.
    #[test]
    fn step_x4_is_four_steps_bit_for_bit() {
        let mut next = lcg(99);
        let perturbed = Quadrotor {
            thrust_scale: 0.8,
            acceleration: [0.3, -1.5, 2.0],
            ..Default::default()
        };
        for (quad, dt, substeps) in [(Quadrotor::default(), 0.04, 4), (perturbed, 0.05, 3)] {
            let model = QuadrotorRk4::new(quad, dt, substeps).unwrap();
            for _ in 0..50 {
                let x: [SVector<f64, NX>; 4] =
                    std::array::from_fn(|_| SVector::from_fn(|_, _| 3.0 * next()));
                let u: [SVector<f64, NU>; 4] = std::array::from_fn(|_| {
                    SVector::<f64, NU>::new(
                        10.0 + 8.0 * next(),
                        6.0 * next(),
                        6.0 * next(),
                        6.0 * next(),
                    )
                });
                let xs = [&x[0], &x[1], &x[2], &x[3]];
                let us = [&u[0], &u[1], &u[2], &u[3]];
                let wide = model.step_x4(xs, us);
                let baseline = model.step_x4_impl(xs, us);
                for l in 0..4 {
                    let one = model.step(&x[l], &u[l]);
                    for i in 0..NX {
                        assert_eq!(wide[l][i].to_bits(), one[i].to_bits(), "lane {l} entry {i}");
                        assert_eq!(baseline[l][i].to_bits(), one[i].to_bits());
                    }
                }
            }
        }
    }

    /// Gravity enters `v₊` with weight `dt` and `p₊` with `dt²/2` (RK4 is exact for polynomials).
    #[test]
    fn stage_weights_sum_to_the_exact_integrals() {
        for (dt, substeps) in [(0.04, 4), (0.1, 1), (0.02, 8)] {
            let m = QuadrotorRk4::new(Quadrotor::default(), dt, substeps).unwrap();
            assert!((m.sum_a - dt).abs() < 1e-15);
            assert!((m.sum_b - 0.5 * dt * dt).abs() < 1e-15);
        }
    }
}
