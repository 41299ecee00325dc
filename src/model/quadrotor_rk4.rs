//! The quadrotor's RK4 step with hand-specialised exact derivatives: the solver's hot path.
//!
//! Same mathematics as the generic [`Rk4`](super::Rk4) (tangents forward, adjoints backward,
//! tangent-sandwiched contracted Hessians of `f`), exploiting the quadrotor's structure:
//! * the attitude `q` evolves independently of `p`, `v` and `c`, `v̇` does not depend on `p` or
//!   `v`, and `ṗ = v`; so `∂p/∂p = ∂v/∂v = I`, `∂p/∂v = dt·I`, `∂v/∂p = ∂q/∂(p,v,c) = 0`
//!   exactly, and every other derivative lives in the 8 directions `(q, c, ω)`;
//! * second derivatives of `f` involve only `q` (with itself and with `u`), so the Hessian of
//!   `λᵀF` is zero outside the `(q, c, ω)` block.
//!
//! Tangents are rows of 8 `f64` over the directions `(qw, qx, qy, qz, c, ωx, ωy, ωz)`, so every
//! operation is a short vectorisable `axpy`. The generic integrator is the test oracle.

use super::quadrotor::{gravity_direction, Quadrotor, NU, NX};
use super::{ContinuousModel, DiscreteModel, ModelError, StepDerivatives, MAX_SUBSTEPS};
use nalgebra::SVector;

/// Derivatives of one component w.r.t. the directions `(qw, qx, qy, qz, c, ωx, ωy, ωz)`.
type Row = [f64; 8];

/// Compact tangent: rows for `p` (3), `q` (4), `v` (3) over the 8 directions.
#[derive(Clone, Copy)]
struct Tangent {
    p: [Row; 3],
    q: [Row; 4],
    v: [Row; 3],
}

const ZERO_TANGENT: Tangent = Tangent {
    p: [[0.0; 8]; 3],
    q: [[0.0; 8]; 4],
    v: [[0.0; 8]; 3],
};

/// Direction index of the thrust, and of the first body rate.
const DIR_C: usize = 4;
const DIR_W: usize = 5;

#[inline(always)]
fn axpy(y: &mut Row, a: f64, x: &Row) {
    for i in 0..8 {
        y[i] += a * x[i];
    }
}

#[inline(always)]
fn tangent_axpy(y: &mut Tangent, a: f64, x: &Tangent) {
    for r in 0..3 {
        axpy(&mut y.p[r], a, &x.p[r]);
        axpy(&mut y.v[r], a, &x.v[r]);
    }
    for r in 0..4 {
        axpy(&mut y.q[r], a, &x.q[r]);
    }
}

/// The quadrotor of SPEC §1 discretised by RK4 with `substeps` sub-steps per interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadrotorRk4 {
    quad: Quadrotor,
    dt: f64,
    substeps: usize,
}

/// What the reverse sweep needs of one evaluation of `f`.
#[derive(Clone, Copy)]
struct EvalRecord {
    y: SVector<f64, NX>,
    /// Tangent rows of the quaternion at the evaluation point.
    tq: [Row; 4],
}

const BLANK_RECORD: EvalRecord = EvalRecord {
    y: SVector::<f64, NX>::from_array_storage(nalgebra::ArrayStorage([[0.0; NX]; 1])),
    tq: [[0.0; 8]; 4],
};

const STAGE_OFFSET: [f64; 4] = [0.0, 0.5, 0.5, 1.0];
const STAGE_WEIGHT: [f64; 4] = [1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0];

impl QuadrotorRk4 {
    /// Discretise `quad` over intervals of `dt` with `substeps` RK4 sub-steps.
    pub fn new(quad: Quadrotor, dt: f64, substeps: usize) -> Result<Self, ModelError> {
        // Same validation as the generic integrator.
        super::Rk4::new(quad, dt, substeps)?;
        Ok(Self { quad, dt, substeps })
    }

    /// The continuous model.
    pub fn quadrotor(&self) -> &Quadrotor {
        &self.quad
    }

    /// Interval length.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// RK4 sub-steps per interval.
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// Tangent of `f` at `y` given the tangent `ty` of `y`.
    #[inline(always)]
    fn f_tangent(y: &SVector<f64, NX>, u: &SVector<f64, NU>, ty: &Tangent, dk: &mut Tangent) {
        let (qw, qx, qy, qz) = (y[3], y[4], y[5], y[6]);
        let (c, wx, wy, wz) = (u[0], u[1], u[2], u[3]);
        dk.p = ty.v;
        let omega = [
            [0.0, -wx, -wy, -wz],
            [wx, 0.0, wz, -wy],
            [wy, -wz, 0.0, wx],
            [wz, wy, -wx, 0.0],
        ];
        let xi = [[-qx, -qy, -qz], [qw, -qz, qy], [qz, qw, -qx], [-qy, qx, qw]];
        for r in 0..4 {
            let mut row = [0.0; 8];
            for j in 0..4 {
                if r != j {
                    axpy(&mut row, 0.5 * omega[r][j], &ty.q[j]);
                }
            }
            for j in 0..3 {
                row[DIR_W + j] += 0.5 * xi[r][j];
            }
            dk.q[r] = row;
        }
        let grad = [
            [2.0 * qy, 2.0 * qz, 2.0 * qw, 2.0 * qx],
            [-2.0 * qx, -2.0 * qw, 2.0 * qz, 2.0 * qy],
            [2.0 * qw, -2.0 * qx, -2.0 * qy, 2.0 * qz],
        ];
        let g = gravity_direction(qw, qx, qy, qz);
        for r in 0..3 {
            let mut row = [0.0; 8];
            for j in 0..4 {
                axpy(&mut row, c * grad[r][j], &ty.q[j]);
            }
            row[DIR_C] += g[r];
            dk.v[r] = row;
        }
    }

    /// `fxᵀ k̄` at `y` (sparse).
    #[inline(always)]
    fn f_adjoint(
        y: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        kbar: &SVector<f64, NX>,
    ) -> SVector<f64, NX> {
        let (qw, qx, qy, qz) = (y[3], y[4], y[5], y[6]);
        let (c, wx, wy, wz) = (u[0], u[1], u[2], u[3]);
        let (a, b, cc, d) = (kbar[3], kbar[4], kbar[5], kbar[6]);
        let (vx, vy, vz) = (kbar[7], kbar[8], kbar[9]);
        let mut out = SVector::<f64, NX>::zeros();
        out[7] = kbar[0];
        out[8] = kbar[1];
        out[9] = kbar[2];
        // (½Ω)ᵀ y_q, Ω skew-symmetric.
        out[3] = 0.5 * (wx * b + wy * cc + wz * d) + 2.0 * c * (qy * vx - qx * vy + qw * vz);
        out[4] = 0.5 * (-wx * a - wz * cc + wy * d) + 2.0 * c * (qz * vx - qw * vy - qx * vz);
        out[5] = 0.5 * (-wy * a + wz * b - wx * d) + 2.0 * c * (qw * vx + qz * vy - qy * vz);
        out[6] = 0.5 * (-wz * a - wy * b + wx * cc) + 2.0 * c * (qx * vx + qy * vy + qz * vz);
        out
    }

    /// Forward sweep with compact tangents; records every evaluation when asked.
    fn forward(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        mut records: Option<&mut [EvalRecord; 4 * MAX_SUBSTEPS]>,
    ) -> (SVector<f64, NX>, Tangent) {
        let h = self.dt / self.substeps as f64;
        let mut s = *x;
        let mut ts = ZERO_TANGENT;
        for i in 0..4 {
            ts.q[i][i] = 1.0;
        }
        let mut ty;
        let mut dk = ZERO_TANGENT;
        for sub in 0..self.substeps {
            let mut k = SVector::<f64, NX>::zeros();
            let mut kacc = SVector::<f64, NX>::zeros();
            let mut acc = ts;
            for stage in 0..4 {
                let c = STAGE_OFFSET[stage] * h;
                let y = s + k * c;
                ty = ts;
                if stage > 0 {
                    tangent_axpy(&mut ty, c, &dk);
                }
                k = self.quad.f(&y, u);
                Self::f_tangent(&y, u, &ty, &mut dk);
                let w = STAGE_WEIGHT[stage] * h;
                kacc += k * w;
                tangent_axpy(&mut acc, w, &dk);
                if let Some(rec) = records.as_deref_mut() {
                    rec[sub * 4 + stage] = EvalRecord { y, tq: ty.q };
                }
            }
            s += kacc;
            ts = acc;
        }
        (s, ts)
    }

    /// Expands the compact tangent into `A` and `B` (adding the exact identity blocks).
    fn write_jacobians(&self, t: &Tangent, d: &mut StepDerivatives<NX, NU>) {
        d.a.fill(0.0);
        for i in 0..3 {
            d.a[(i, i)] = 1.0;
            d.a[(i, 7 + i)] = self.dt;
            d.a[(7 + i, 7 + i)] = 1.0;
        }
        let rows: [(usize, &Row); NX] = [
            (0, &t.p[0]),
            (1, &t.p[1]),
            (2, &t.p[2]),
            (3, &t.q[0]),
            (4, &t.q[1]),
            (5, &t.q[2]),
            (6, &t.q[3]),
            (7, &t.v[0]),
            (8, &t.v[1]),
            (9, &t.v[2]),
        ];
        for (r, row) in rows {
            for j in 0..4 {
                d.a[(r, 3 + j)] = row[j];
            }
            for j in 0..NU {
                d.b[(r, j)] = row[DIR_C + j];
            }
        }
    }
}

impl DiscreteModel<NX, NU> for QuadrotorRk4 {
    fn step(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        super::rk4_step(|s| self.quad.f(s, u), x, self.dt, self.substeps)
    }

    fn linearize(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> SVector<f64, NX> {
        let (out, t) = self.forward(x, u, None);
        self.write_jacobians(&t, d);
        out
    }

    fn linearize_second_order(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        lambda: &SVector<f64, NX>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> SVector<f64, NX> {
        let mut records = [BLANK_RECORD; 4 * MAX_SUBSTEPS];
        let (out, t) = self.forward(x, u, Some(&mut records));
        self.write_jacobians(&t, d);
        let h = self.dt / self.substeps as f64;
        let c = u[0];
        // Hessian of λᵀF over the directions (q, c, ω).
        let mut hess = [[0.0f64; 8]; 8];
        let mut xbar = *lambda;
        for sub in (0..self.substeps).rev() {
            let mut ybar_next = SVector::<f64, NX>::zeros();
            let mut sbar = xbar;
            for stage in (0..4).rev() {
                let rec = &records[sub * 4 + stage];
                let c_next = if stage < 3 {
                    STAGE_OFFSET[stage + 1] * h
                } else {
                    0.0
                };
                let kbar = xbar * (STAGE_WEIGHT[stage] * h) + ybar_next * c_next;
                let (qw, qx, qy, qz) = (rec.y[3], rec.y[4], rec.y[5], rec.y[6]);
                let (a, b, cc, dd) = (kbar[3], kbar[4], kbar[5], kbar[6]);
                let (vx, vy, vz) = (kbar[7], kbar[8], kbar[9]);
                // Contracted Hessian of f: q–q block (2c·m), q–c column, q–ω block.
                let s2 = 2.0 * c;
                let hqq = [
                    [s2 * vz, -s2 * vy, s2 * vx, 0.0],
                    [-s2 * vy, -s2 * vz, 0.0, s2 * vx],
                    [s2 * vx, 0.0, -s2 * vz, s2 * vy],
                    [0.0, s2 * vx, s2 * vy, s2 * vz],
                ];
                let hqu = [
                    [
                        2.0 * (qy * vx - qx * vy + qw * vz),
                        0.5 * b,
                        0.5 * cc,
                        0.5 * dd,
                    ],
                    [
                        2.0 * (qz * vx - qw * vy - qx * vz),
                        -0.5 * a,
                        0.5 * dd,
                        -0.5 * cc,
                    ],
                    [
                        2.0 * (qw * vx + qz * vy - qy * vz),
                        -0.5 * dd,
                        -0.5 * a,
                        0.5 * b,
                    ],
                    [
                        2.0 * (qx * vx + qy * vy + qz * vz),
                        0.5 * cc,
                        -0.5 * b,
                        -0.5 * a,
                    ],
                ];
                // M = Hqq T_q and N = Hquᵀ T_q.
                let mut m = [[0.0f64; 8]; 4];
                let mut n = [[0.0f64; 8]; 4];
                for i in 0..4 {
                    for j in 0..4 {
                        axpy(&mut m[i], hqq[i][j], &rec.tq[j]);
                        axpy(&mut n[j], hqu[i][j], &rec.tq[i]);
                    }
                }
                // H += T_qᵀ M + Eᵀ N + Nᵀ E (E selects the input directions 4..8).
                for (dir, hrow) in hess.iter_mut().enumerate() {
                    for i in 0..4 {
                        axpy(hrow, rec.tq[i][dir], &m[i]);
                    }
                }
                for j in 0..NU {
                    for dir in 0..8 {
                        hess[DIR_C + j][dir] += n[j][dir];
                        hess[dir][DIR_C + j] += n[j][dir];
                    }
                }
                ybar_next = Self::f_adjoint(&rec.y, u, &kbar);
                sbar += ybar_next;
            }
            xbar = sbar;
        }
        d.hxx.fill(0.0);
        d.hxu.fill(0.0);
        for i in 0..4 {
            for j in 0..4 {
                d.hxx[(3 + i, 3 + j)] = hess[i][j];
                d.hxu[(3 + i, j)] = hess[i][DIR_C + j];
                d.huu[(i, j)] = hess[DIR_C + i][DIR_C + j];
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Rk4;

    #[test]
    fn specialised_derivatives_equal_the_generic_integrator() {
        let fast = QuadrotorRk4::new(Quadrotor::default(), 0.04, 4).unwrap();
        let generic = Rk4::new(Quadrotor::default(), 0.04, 4).unwrap();
        let mut seed = 12345u64;
        let mut next = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
        };
        for _ in 0..20 {
            let mut x = SVector::<f64, NX>::from_fn(|_, _| 2.0 * next());
            let q = x.fixed_rows::<4>(3).normalize();
            x.fixed_rows_mut::<4>(3).copy_from(&q);
            let u = SVector::<f64, NU>::new(
                11.0 + 9.0 * next(),
                6.0 * next(),
                6.0 * next(),
                6.0 * next(),
            );
            let lam = SVector::<f64, NX>::from_fn(|_, _| 100.0 * next());
            let mut a = StepDerivatives::default();
            let mut b = StepDerivatives::default();
            let fa = fast.linearize_second_order(&x, &u, &lam, &mut a);
            let fb = generic.linearize_second_order(&x, &u, &lam, &mut b);
            assert!((fa - fb).amax() < 1e-13);
            assert!((fa - fast.step(&x, &u)).amax() < 1e-13);
            assert!((a.a - b.a).amax() < 1e-12, "A");
            assert!((a.b - b.b).amax() < 1e-12, "B");
            assert!(
                (a.hxx - b.hxx).amax() < 1e-10,
                "Hxx {}",
                (a.hxx - b.hxx).amax()
            );
            assert!(
                (a.hxu - b.hxu).amax() < 1e-10,
                "Hxu {}",
                (a.hxu - b.hxu).amax()
            );
            assert!(
                (a.huu - b.huu).amax() < 1e-10,
                "Huu {}",
                (a.huu - b.huu).amax()
            );
            let mut c = StepDerivatives::default();
            fast.linearize(&x, &u, &mut c);
            assert!((c.a - a.a).amax() < 1e-15 && (c.b - a.b).amax() < 1e-15);
        }
    }
}
