//! Oracle tests for the Riccati recursion (`solver::riccati`) and the interior-point Newton
//! subproblem (`Solver::newton_subproblem`).
//!
//! The structured QP is
//!
//! ```text
//! minimise   Σ_{k<H} ½ du_kᵀ R_k du_k + du_kᵀ S_k dx_k + r_kᵀ du_k + Σ_{k=1..H} ½ dx_kᵀ Q_k dx_k + q_kᵀ dx_k
//! subject to dx_0 given,  dx_{k+1} = A_k dx_k + B_k du_k + d_k
//! ```
//!
//! with `δ` on the diagonal of every `Q_k` (k ≥ 1) and `R_k`. Its KKT conditions, with the
//! multiplier convention of the recursion (`L = cost + Σ λ_{k+1}ᵀ (A_k dx_k + B_k du_k + d_k − dx_{k+1})`):
//!
//! ```text
//! dx_k (1 ≤ k ≤ H): (Q_k + δ) dx_k + q_k + S_kᵀ du_k + A_kᵀ λ_{k+1} − λ_k = 0   (no S, A terms at k = H)
//! du_k (0 ≤ k < H): (R_k + δ) du_k + S_k dx_k + r_k + B_kᵀ λ_{k+1} = 0
//! ```
//!
//! Oracles used:
//! * the KKT equations above, evaluated directly on the Riccati solution;
//! * Clarabel, on the QP in variables `z = (dx_1..dx_H, du_0..du_{H−1})` with the dynamics as
//!   `ZeroConeT` rows `dx_{k+1} − A_k dx_k − B_k du_k = d_k`. Clarabel's KKT is
//!   `P z + q + Aᵀ y = 0`, `A z = b` (`y = solution.z`); comparing the `dx_{k+1}` and `du_k` rows
//!   with the equations above gives `λ_{k+1} = −y_k` (checked by evaluating the KKT equations on
//!   Clarabel's solution with that sign). When the Hessian is indefinite (but the reduced Hessian
//!   is positive definite) Clarabel is given the equivalent convex QP `P + ρ AᵀA`,
//!   `q − ρ Aᵀ b`: identical on the feasible set, same solution and same multipliers;
//! * the full dense KKT matrix (nalgebra `DMatrix`), solved by LU;
//! * the dense reduced Hessian `Zᵀ P Z` (`Z` a null-space basis of the dynamics) and its
//!   eigenvalues: the recursion must succeed exactly when it is positive definite (equivalently,
//!   when the KKT matrix has the inertia of a minimum).
#![allow(clippy::needless_range_loop)] // index-heavy block linear algebra reads better with indices

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, ZeroConeT};
use highmpc::model::DiscreteModel;
use highmpc::model::StepDerivatives;
use highmpc::solver::riccati::{
    factorize, refactor_vectors, solve_forward, NotPositiveDefinite, QpInterval, QpNode,
};
use highmpc::solver::{SolveStatus, Solver, SolverSettings, Start};
use highmpc::task::{GateState, Mode, MpcConfig, State, TrackDecision, TrackMpc};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

// ---------------------------------------------------------------------------------------------
// Small helpers
// ---------------------------------------------------------------------------------------------

/// `max` that propagates NaN (`f64::max` silently drops it, which would hide a NaN error).
fn nmax(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

/// ∞-norm of a family of vectors (NaN-propagating).
fn inf_norm<const N: usize>(v: &[SVector<f64, N>]) -> f64 {
    v.iter()
        .flat_map(|x| x.iter())
        .fold(0.0, |m, e| nmax(m, e.abs()))
}

/// `‖a − b‖_∞ / ‖b‖_∞` over a family of vectors (absolute when `b` is zero).
fn rel_err<const N: usize>(a: &[SVector<f64, N>], b: &[SVector<f64, N>]) -> f64 {
    assert_eq!(a.len(), b.len());
    let mut diff: f64 = 0.0;
    for (x, y) in a.iter().zip(b) {
        diff = nmax(diff, (x - y).amax());
        if x.iter().any(|e| !e.is_finite()) {
            return f64::NAN;
        }
    }
    let scale = inf_norm(b);
    if scale > 0.0 {
        diff / scale
    } else {
        diff
    }
}

fn all_finite<const N: usize>(v: &[SVector<f64, N>]) -> bool {
    v.iter().all(|x| x.iter().all(|e| e.is_finite()))
}

fn rand_mat<const R: usize, const C: usize>(
    rng: &mut ChaCha8Rng,
    scale: f64,
) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|_, _| scale * rng.random_range(-1.0..1.0))
}

/// A random symmetric positive-definite `n × n` matrix, eigenvalues ≥ `floor`.
fn random_spd(rng: &mut ChaCha8Rng, n: usize, floor: f64) -> DMatrix<f64> {
    let m = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
    &m * m.transpose() / n as f64 + DMatrix::identity(n, n) * floor
}

fn add_block<const R: usize, const C: usize>(
    m: &mut DMatrix<f64>,
    row: usize,
    col: usize,
    block: &SMatrix<f64, R, C>,
    scale: f64,
) {
    for i in 0..R {
        for j in 0..C {
            m[(row + i, col + j)] += scale * block[(i, j)];
        }
    }
}

fn add_vec<const N: usize>(v: &mut DVector<f64>, row: usize, x: &SVector<f64, N>, scale: f64) {
    for i in 0..N {
        v[row + i] += scale * x[i];
    }
}

fn get_vec<const N: usize>(v: &DVector<f64>, row: usize, scale: f64) -> SVector<f64, N> {
    SVector::from_fn(|i, _| scale * v[row + i])
}

fn min_eigenvalue(m: &DMatrix<f64>) -> f64 {
    m.clone().symmetric_eigenvalues().min()
}

// ---------------------------------------------------------------------------------------------
// The stage-structured QP and its oracles
// ---------------------------------------------------------------------------------------------

/// A stage-structured QP: the recursion's data plus `δ` and `dx_0`.
#[derive(Clone)]
struct StageQp<const NX: usize, const NU: usize> {
    intervals: Vec<QpInterval<NX, NU>>,
    nodes: Vec<QpNode<NX>>,
    delta: f64,
    dx0: SVector<f64, NX>,
}

/// A primal-dual solution: `dx` (H+1, `dx[0] = dx_0`), `du` (H), `lam` (H+1, `lam[0]` unused = 0).
#[derive(Clone, Debug)]
struct Step<const NX: usize, const NU: usize> {
    dx: Vec<SVector<f64, NX>>,
    du: Vec<SVector<f64, NU>>,
    lam: Vec<SVector<f64, NX>>,
}

/// Relative KKT residuals: each residual's ∞-norm over the ∞-norm of the sum of the absolute
/// values of the terms that make it up (a normwise backward error).
#[derive(Clone, Copy, Debug)]
struct KktResidual {
    stationarity: f64,
    dynamics: f64,
}

/// Comparison of a step against an oracle's.
#[derive(Clone, Copy, Debug, Default)]
struct StepErr {
    dx: f64,
    du: f64,
    lam: f64,
}

impl StepErr {
    fn of<const NX: usize, const NU: usize>(a: &Step<NX, NU>, b: &Step<NX, NU>) -> Self {
        Self {
            dx: rel_err(&a.dx[1..], &b.dx[1..]),
            du: rel_err(&a.du, &b.du),
            lam: rel_err(&a.lam[1..], &b.lam[1..]),
        }
    }

    fn max(self) -> f64 {
        nmax(nmax(self.dx, self.du), self.lam)
    }

    fn worst(self, o: Self) -> Self {
        Self {
            dx: nmax(self.dx, o.dx),
            du: nmax(self.du, o.du),
            lam: nmax(self.lam, o.lam),
        }
    }
}

struct ClarabelOutcome<const NX: usize, const NU: usize> {
    step: Step<NX, NU>,
    /// Convexification weight used (`0` when the Hessian was already PSD).
    rho: f64,
    iterations: u32,
}

impl<const NX: usize, const NU: usize> StageQp<NX, NU> {
    fn h(&self) -> usize {
        self.intervals.len()
    }

    /// Number of primal variables `H (NX + NU)`.
    fn n(&self) -> usize {
        self.h() * (NX + NU)
    }

    /// Number of dynamics rows `H NX`.
    fn m(&self) -> usize {
        self.h() * NX
    }

    /// Column of `dx_k`, k ≥ 1.
    fn ix(&self, k: usize) -> usize {
        assert!(k >= 1 && k <= self.h());
        (k - 1) * NX
    }

    /// Column of `du_k`.
    fn iu(&self, k: usize) -> usize {
        self.h() * NX + k * NU
    }

    /// The recursion under test (on a copy of the data).
    fn riccati(&self) -> Result<Step<NX, NU>, NotPositiveDefinite> {
        let h = self.h();
        let mut intervals = self.intervals.clone();
        let mut nodes = self.nodes.clone();
        factorize(&mut intervals, &mut nodes, self.delta)?;
        let mut step = Step {
            dx: vec![SVector::repeat(f64::NAN); h + 1],
            du: vec![SVector::repeat(f64::NAN); h],
            lam: vec![SVector::repeat(f64::NAN); h + 1],
        };
        solve_forward(
            &intervals,
            &nodes,
            &self.dx0,
            &mut step.dx,
            &mut step.du,
            &mut step.lam,
        );
        step.lam[0] = SVector::zeros();
        Ok(step)
    }

    /// KKT residuals of a step, evaluated block by block from the QP data.
    fn kkt_residual(&self, s: &Step<NX, NU>) -> KktResidual {
        let h = self.h();
        let dxi = SMatrix::<f64, NX, NX>::identity() * self.delta;
        let dui = SMatrix::<f64, NU, NU>::identity() * self.delta;
        let (mut stat, mut stat_scale) = (0.0, 0.0);
        let (mut dynr, mut dyn_scale) = (0.0, 0.0);
        assert!(
            (s.dx[0] - self.dx0).amax() == 0.0,
            "dx_0 must be the given one"
        );
        for k in 1..=h {
            let node = &self.nodes[k];
            let q = node.q_mat + dxi;
            let mut res = q * s.dx[k] + node.q_vec - s.lam[k];
            let mut sc = q.abs() * s.dx[k].abs() + node.q_vec.abs() + s.lam[k].abs();
            if k < h {
                let st = &self.intervals[k];
                res += st.s_mat.transpose() * s.du[k] + st.a.transpose() * s.lam[k + 1];
                sc += st.s_mat.abs().transpose() * s.du[k].abs()
                    + st.a.abs().transpose() * s.lam[k + 1].abs();
            }
            stat = nmax(stat, res.amax());
            stat_scale = nmax(stat_scale, sc.amax());
        }
        for k in 0..h {
            let st = &self.intervals[k];
            let r = st.r_mat + dui;
            let res = r * s.du[k] + st.s_mat * s.dx[k] + st.r_vec + st.b.transpose() * s.lam[k + 1];
            let sc = r.abs() * s.du[k].abs()
                + st.s_mat.abs() * s.dx[k].abs()
                + st.r_vec.abs()
                + st.b.abs().transpose() * s.lam[k + 1].abs();
            stat = nmax(stat, res.amax());
            stat_scale = nmax(stat_scale, sc.amax());
            let res = st.a * s.dx[k] + st.b * s.du[k] + st.d - s.dx[k + 1];
            let sc = st.a.abs() * s.dx[k].abs()
                + st.b.abs() * s.du[k].abs()
                + st.d.abs()
                + s.dx[k + 1].abs();
            dynr = nmax(dynr, res.amax());
            dyn_scale = nmax(dyn_scale, sc.amax());
        }
        KktResidual {
            stationarity: stat / stat_scale.max(f64::MIN_POSITIVE),
            dynamics: dynr / dyn_scale.max(f64::MIN_POSITIVE),
        }
    }

    /// Dense Hessian `P` (full, symmetric, with δ) and gradient `q` in `z`; `dx_0` enters `q`
    /// through `S_0 dx_0`.
    fn dense_cost(&self) -> (DMatrix<f64>, DVector<f64>) {
        let h = self.h();
        let n = self.n();
        let mut p = DMatrix::zeros(n, n);
        let mut q = DVector::zeros(n);
        for k in 1..=h {
            let (i, node) = (self.ix(k), &self.nodes[k]);
            add_block(&mut p, i, i, &node.q_mat, 1.0);
            add_block(
                &mut p,
                i,
                i,
                &SMatrix::<f64, NX, NX>::identity(),
                self.delta,
            );
            add_vec(&mut q, i, &node.q_vec, 1.0);
        }
        for k in 0..h {
            let (j, st) = (self.iu(k), &self.intervals[k]);
            add_block(&mut p, j, j, &st.r_mat, 1.0);
            add_block(
                &mut p,
                j,
                j,
                &SMatrix::<f64, NU, NU>::identity(),
                self.delta,
            );
            add_vec(&mut q, j, &st.r_vec, 1.0);
            if k == 0 {
                add_vec(&mut q, j, &(st.s_mat * self.dx0), 1.0);
            } else {
                let i = self.ix(k);
                add_block(&mut p, j, i, &st.s_mat, 1.0);
                add_block(&mut p, i, j, &st.s_mat.transpose(), 1.0);
            }
        }
        (p, q)
    }

    /// Dynamics rows `dx_{k+1} − A_k dx_k − B_k du_k = d_k` (`+ A_0 dx_0` on the right at k = 0).
    fn dense_dynamics(&self) -> (DMatrix<f64>, DVector<f64>) {
        let h = self.h();
        let mut a = DMatrix::zeros(self.m(), self.n());
        let mut b = DVector::zeros(self.m());
        for k in 0..h {
            let (row, st) = (k * NX, &self.intervals[k]);
            add_block(
                &mut a,
                row,
                self.ix(k + 1),
                &SMatrix::<f64, NX, NX>::identity(),
                1.0,
            );
            add_block(&mut a, row, self.iu(k), &st.b, -1.0);
            add_vec(&mut b, row, &st.d, 1.0);
            if k == 0 {
                add_vec(&mut b, row, &(st.a * self.dx0), 1.0);
            } else {
                add_block(&mut a, row, self.ix(k), &st.a, -1.0);
            }
        }
        (a, b)
    }

    /// The full symmetric KKT matrix in `(z, λ)`, written directly from the stationarity
    /// equations of the module doc, and its right-hand side. The dynamics rows are
    /// `A_k dx_k + B_k du_k − dx_{k+1} = −d_k`, which makes the matrix symmetric.
    fn dense_kkt(&self) -> (DMatrix<f64>, DVector<f64>) {
        let h = self.h();
        let (n, m) = (self.n(), self.m());
        let il = |k: usize| n + (k - 1) * NX; // column of λ_k
        let eye_x = SMatrix::<f64, NX, NX>::identity();
        let eye_u = SMatrix::<f64, NU, NU>::identity();
        let mut kkt = DMatrix::zeros(n + m, n + m);
        let mut rhs = DVector::zeros(n + m);
        for k in 1..=h {
            let (row, node) = (self.ix(k), &self.nodes[k]);
            add_block(&mut kkt, row, row, &node.q_mat, 1.0);
            add_block(&mut kkt, row, row, &eye_x, self.delta);
            add_block(&mut kkt, row, il(k), &eye_x, -1.0);
            if k < h {
                let st = &self.intervals[k];
                add_block(&mut kkt, row, self.iu(k), &st.s_mat.transpose(), 1.0);
                add_block(&mut kkt, row, il(k + 1), &st.a.transpose(), 1.0);
            }
            add_vec(&mut rhs, row, &node.q_vec, -1.0);
        }
        for k in 0..h {
            let (row, st) = (self.iu(k), &self.intervals[k]);
            add_block(&mut kkt, row, row, &st.r_mat, 1.0);
            add_block(&mut kkt, row, row, &eye_u, self.delta);
            add_block(&mut kkt, row, il(k + 1), &st.b.transpose(), 1.0);
            add_vec(&mut rhs, row, &st.r_vec, -1.0);
            if k == 0 {
                add_vec(&mut rhs, row, &(st.s_mat * self.dx0), -1.0);
            } else {
                add_block(&mut kkt, row, self.ix(k), &st.s_mat, 1.0);
            }
            // Dynamics of interval k: the row of λ_{k+1}.
            let row = il(k + 1);
            add_block(&mut kkt, row, self.ix(k + 1), &eye_x, -1.0);
            add_block(&mut kkt, row, self.iu(k), &st.b, 1.0);
            add_vec(&mut rhs, row, &st.d, -1.0);
            if k == 0 {
                add_vec(&mut rhs, row, &(st.a * self.dx0), -1.0);
            } else {
                add_block(&mut kkt, row, self.ix(k), &st.a, 1.0);
            }
        }
        (kkt, rhs)
    }

    fn unpack(
        &self,
        z: &DVector<f64>,
        lam_of_row: impl Fn(usize) -> SVector<f64, NX>,
    ) -> Step<NX, NU> {
        let h = self.h();
        let mut dx = vec![self.dx0];
        let mut lam = vec![SVector::zeros()];
        for k in 1..=h {
            dx.push(get_vec(z, self.ix(k), 1.0));
            lam.push(lam_of_row(k));
        }
        let du = (0..h).map(|k| get_vec(z, self.iu(k), 1.0)).collect();
        Step { dx, du, lam }
    }

    /// Dense LU solve of the KKT system: an oracle independent of both the recursion and
    /// Clarabel.
    fn dense_solve(&self) -> Step<NX, NU> {
        let (kkt, rhs) = self.dense_kkt();
        let n = self.n();
        let lu = kkt.clone().lu();
        let mut sol = lu.solve(&rhs).expect("dense KKT matrix is singular");
        // Two steps of iterative refinement: the gate QP's KKT matrix is ill-conditioned.
        for _ in 0..2 {
            let corr = lu.solve(&(&rhs - &kkt * &sol)).unwrap();
            sol += corr;
        }
        self.unpack(&sol, |k| get_vec(&sol, n + (k - 1) * NX, 1.0))
    }

    /// Null-space basis `Z` of the dynamics (`dx_0 = 0`): column `(k, i)` is the trajectory
    /// caused by `du_k = e_i` alone, so `z = Z v` satisfies the homogeneous dynamics for every `v`.
    fn null_space(&self) -> DMatrix<f64> {
        let h = self.h();
        let mut z = DMatrix::zeros(self.n(), h * NU);
        for k in 0..h {
            for i in 0..NU {
                let col = k * NU + i;
                z[(self.iu(k) + i, col)] = 1.0;
                let mut x: SVector<f64, NX> = self.intervals[k].b.column(i).into_owned();
                for l in (k + 1)..=h {
                    for r in 0..NX {
                        z[(self.ix(l) + r, col)] = x[r];
                    }
                    if l < h {
                        x = self.intervals[l].a * x;
                    }
                }
            }
        }
        z
    }

    /// Smallest eigenvalue of the reduced Hessian `Zᵀ P Z` (P symmetrised, with δ), relative to
    /// its largest magnitude.
    fn reduced_hessian_min_eig(&self) -> f64 {
        let (p, _) = self.dense_cost();
        let p = (&p + p.transpose()) * 0.5;
        let z = self.null_space();
        let hr = z.transpose() * p * &z;
        let hr = (&hr + hr.transpose()) * 0.5;
        let eig = hr.symmetric_eigenvalues();
        eig.min() / eig.amax()
    }

    /// Whether the reduced Hessian is positive definite (clearly: not within round-off of 0).
    fn reduced_hessian_pd(&self) -> bool {
        let e = self.reduced_hessian_min_eig();
        assert!(
            e.abs() > 1e-10,
            "reduced Hessian too close to singular: {e:e}"
        );
        e > 0.0
    }

    /// Solves the QP with Clarabel (convexified by `ρ AᵀA` when `P` is not PSD).
    fn clarabel(&self) -> ClarabelOutcome<NX, NU> {
        let (mut p, mut q) = self.dense_cost();
        let (a, b) = self.dense_dynamics();
        let p_norm = p.amax().max(1.0);
        let mut rho = 0.0;
        if min_eigenvalue(&p) < -1e-13 * p_norm {
            let ata = a.transpose() * &a;
            let atb = a.transpose() * &b;
            rho = 1.0;
            while min_eigenvalue(&(&p + &ata * rho)) <= 1e-9 * p_norm {
                rho *= 10.0;
                assert!(rho <= 1e8, "could not convexify: reduced Hessian not PD?");
            }
            p += &ata * rho;
            q -= &atb * rho;
        }
        let n = self.n();
        let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
        for j in 0..n {
            for i in 0..=j {
                if p[(i, j)] != 0.0 {
                    pi.push(i);
                    pj.push(j);
                    pv.push(p[(i, j)]);
                }
            }
        }
        let p_csc = CscMatrix::new_from_triplets(n, n, pi, pj, pv);
        let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
        for j in 0..n {
            for i in 0..self.m() {
                if a[(i, j)] != 0.0 {
                    ai.push(i);
                    aj.push(j);
                    av.push(a[(i, j)]);
                }
            }
        }
        let a_csc = CscMatrix::new_from_triplets(self.m(), n, ai, aj, av);
        let settings = DefaultSettings {
            verbose: false,
            max_iter: 500,
            tol_gap_abs: 1e-12,
            tol_gap_rel: 1e-12,
            tol_feas: 1e-12,
            ..DefaultSettings::default()
        };
        let cones = [ZeroConeT(self.m())];
        let mut solver =
            DefaultSolver::new(&p_csc, q.as_slice(), &a_csc, b.as_slice(), &cones, settings)
                .expect("Clarabel setup");
        solver.solve();
        let sol = &solver.solution;
        assert_eq!(
            sol.status,
            SolverStatus::Solved,
            "Clarabel did not solve the QP"
        );
        let z = DVector::from_column_slice(&sol.x);
        let y = DVector::from_column_slice(&sol.z);
        // Row block k of the dynamics is interval k, i.e. λ_{k+1} = −y_k.
        let step = self.unpack(&z, |k| get_vec(&y, (k - 1) * NX, -1.0));
        ClarabelOutcome {
            step,
            rho,
            iterations: sol.iterations,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Random QPs
// ---------------------------------------------------------------------------------------------

/// A random QP whose every stage block `[Q_k S_kᵀ; S_k R_k]` (and `Q_H`, `R_0`) is positive
/// definite. Node 0's `Q`, `q` and every output field are NaN: the recursion must not read them.
fn random_qp<const NX: usize, const NU: usize>(seed: u64, h: usize, delta: f64) -> StageQp<NX, NU> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let nan_u = SMatrix::<f64, NU, NX>::repeat(f64::NAN);
    let mut intervals: Vec<QpInterval<NX, NU>> = (0..h)
        .map(|_| QpInterval {
            gain: nan_u,
            feedforward: SVector::repeat(f64::NAN),
            chol: SMatrix::repeat(f64::NAN),
            ..QpInterval::default()
        })
        .collect();
    let mut nodes: Vec<QpNode<NX>> = (0..=h)
        .map(|_| QpNode {
            p_mat: SMatrix::repeat(f64::NAN),
            p_vec: SVector::repeat(f64::NAN),
            ..QpNode::default()
        })
        .collect();
    let a_scale = 1.2 / (NX as f64).sqrt();
    for k in 0..h {
        let joint = random_spd(&mut rng, NX + NU, 0.1);
        let st = &mut intervals[k];
        st.a = rand_mat(&mut rng, a_scale);
        st.b = rand_mat(&mut rng, 1.0);
        st.d = rand_mat(&mut rng, 1.0);
        st.r_vec = rand_mat(&mut rng, 1.0);
        st.r_mat = SMatrix::from_fn(|i, j| joint[(NX + i, NX + j)]);
        st.s_mat = SMatrix::from_fn(|i, j| joint[(NX + i, j)]);
        if k == 0 {
            // S_0 only multiplies the given dx_0: any value is fine.
            st.s_mat = rand_mat(&mut rng, 1.0);
        } else {
            nodes[k].q_mat = SMatrix::from_fn(|i, j| joint[(i, j)]);
        }
    }
    let qh = random_spd(&mut rng, NX, 0.1);
    nodes[h].q_mat = SMatrix::from_fn(|i, j| qh[(i, j)]);
    for node in nodes.iter_mut().skip(1) {
        node.q_vec = rand_mat(&mut rng, 1.0);
    }
    nodes[0].q_mat = SMatrix::repeat(f64::NAN);
    nodes[0].q_vec = SVector::repeat(f64::NAN);
    let dx0 = rand_mat(&mut rng, 1.0);
    StageQp {
        intervals,
        nodes,
        delta,
        dx0,
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Report {
    riccati_kkt: f64,
    riccati_dyn: f64,
    clarabel_kkt: f64,
    vs_clarabel: StepErr,
    vs_dense: StepErr,
    max_rho: f64,
}

impl Report {
    fn merge(self, o: Self) -> Self {
        Self {
            riccati_kkt: nmax(self.riccati_kkt, o.riccati_kkt),
            riccati_dyn: nmax(self.riccati_dyn, o.riccati_dyn),
            clarabel_kkt: nmax(self.clarabel_kkt, o.clarabel_kkt),
            vs_clarabel: self.vs_clarabel.worst(o.vs_clarabel),
            vs_dense: self.vs_dense.worst(o.vs_dense),
            max_rho: self.max_rho.max(o.max_rho),
        }
    }
}

/// Solves `qp` with the recursion, Clarabel and (optionally) dense LU; asserts agreement.
fn check_against_oracles<const NX: usize, const NU: usize>(
    qp: &StageQp<NX, NU>,
    label: &str,
) -> Report {
    let ric = qp
        .riccati()
        .unwrap_or_else(|e| panic!("{label}: factorize failed: {e:?}"));
    assert!(
        all_finite(&ric.dx) && all_finite(&ric.du) && all_finite(&ric.lam[1..]),
        "{label}: non-finite Riccati solution"
    );
    let res = qp.kkt_residual(&ric);
    assert!(
        res.stationarity <= 1e-9 && res.dynamics <= 1e-9,
        "{label}: Riccati KKT residual {res:?}"
    );
    let cl = qp.clarabel();
    let cl_res = qp.kkt_residual(&cl.step);
    // With λ_{k+1} = −y_k Clarabel's solution satisfies the same stationarity equations (with the
    // opposite sign it would not): this pins down the sign convention.
    assert!(
        cl_res.stationarity <= 1e-7 && cl_res.dynamics <= 1e-7,
        "{label}: Clarabel KKT residual {cl_res:?} (sign convention?)"
    );
    let vs_clarabel = StepErr::of(&ric, &cl.step);
    assert!(
        vs_clarabel.max() <= 1e-6,
        "{label}: Riccati vs Clarabel {vs_clarabel:?}"
    );
    let ds = qp.dense_solve();
    // The dense matrix is assembled independently of the block residual: check each against the
    // other, then the recursion against the dense solution.
    let ds_res = qp.kkt_residual(&ds);
    assert!(
        ds_res.stationarity <= 1e-11 && ds_res.dynamics <= 1e-11,
        "{label}: dense LU KKT residual {ds_res:?}"
    );
    let vs_dense = StepErr::of(&ric, &ds);
    assert!(
        vs_dense.max() <= 1e-9,
        "{label}: Riccati vs dense LU {vs_dense:?}"
    );
    println!(
        "{label}: riccati kkt {:.1e}/{:.1e}, clarabel kkt {:.1e} ({} it, rho {}), \
         vs clarabel {:.1e}/{:.1e}/{:.1e}, vs dense {:.1e}/{:.1e}/{:.1e}",
        res.stationarity,
        res.dynamics,
        cl_res.stationarity.max(cl_res.dynamics),
        cl.iterations,
        cl.rho,
        vs_clarabel.dx,
        vs_clarabel.du,
        vs_clarabel.lam,
        vs_dense.dx,
        vs_dense.du,
        vs_dense.lam,
    );
    Report {
        riccati_kkt: res.stationarity,
        riccati_dyn: res.dynamics,
        clarabel_kkt: nmax(cl_res.stationarity, cl_res.dynamics),
        vs_clarabel,
        vs_dense,
        max_rho: cl.rho,
    }
}

fn check_random<const NX: usize, const NU: usize>(h: usize, seeds: std::ops::Range<u64>) {
    let mut worst = Report::default();
    for seed in seeds {
        for delta in [0.0, 0.37] {
            let qp = random_qp::<NX, NU>(seed, h, delta);
            assert!(qp.reduced_hessian_pd());
            let label = format!("nx={NX} nu={NU} H={h} seed={seed} delta={delta}");
            worst = worst.merge(check_against_oracles(&qp, &label));
        }
    }
    println!("WORST nx={NX} nu={NU} H={h}: {worst:?}");
}

#[test]
fn random_qp_nx10_nu4_h5() {
    check_random::<10, 4>(5, 0..6);
}

#[test]
fn random_qp_nx10_nu4_h50() {
    check_random::<10, 4>(50, 100..103);
}

#[test]
fn random_qp_nx3_nu2_h5() {
    check_random::<3, 2>(5, 200..210);
}

#[test]
fn random_qp_nx3_nu2_h50() {
    check_random::<3, 2>(50, 300..305);
}

/// The oracles themselves must reject a wrong answer: perturbing the Riccati solution (or
/// flipping the multipliers' sign) must be caught by the KKT residual.
#[test]
fn kkt_residual_detects_wrong_solutions() {
    let qp = random_qp::<10, 4>(7, 5, 0.1);
    let ric = qp.riccati().unwrap();
    let ok = qp.kkt_residual(&ric);
    assert!(ok.stationarity <= 1e-12 && ok.dynamics <= 1e-12, "{ok:?}");
    let mut flipped = ric.clone();
    for l in flipped.lam.iter_mut() {
        *l = -*l;
    }
    assert!(qp.kkt_residual(&flipped).stationarity > 1e-2);
    let mut bumped = ric.clone();
    bumped.du[3][1] += 1e-4;
    let r = qp.kkt_residual(&bumped);
    assert!(r.stationarity > 1e-7 || r.dynamics > 1e-7, "{r:?}");
    // δ must be applied to Q_H and to every R_k: the same step with δ dropped is not a solution.
    let mut no_delta = qp.clone();
    no_delta.delta = 0.0;
    assert!(no_delta.kkt_residual(&ric).stationarity > 1e-3);
}

/// `refactor_vectors` (new `q`, `r`, `d` with the same matrices, as in the second-order
/// correction) must give the solution of the QP with the new vectors.
#[test]
fn refactor_vectors_matches_fresh_factorization() {
    fn case<const NX: usize, const NU: usize>(seed: u64, h: usize, delta: f64) {
        let qp = random_qp::<NX, NU>(seed, h, delta);
        let mut intervals = qp.intervals.clone();
        let mut nodes = qp.nodes.clone();
        factorize(&mut intervals, &mut nodes, delta).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 1000);
        let mut new_qp = qp.clone();
        for k in 0..h {
            let (d, r): (SVector<f64, NX>, SVector<f64, NU>) =
                (rand_mat(&mut rng, 1.0), rand_mat(&mut rng, 1.0));
            intervals[k].d = d;
            intervals[k].r_vec = r;
            new_qp.intervals[k].d = d;
            new_qp.intervals[k].r_vec = r;
        }
        for k in 1..=h {
            let q: SVector<f64, NX> = rand_mat(&mut rng, 1.0);
            nodes[k].q_vec = q;
            new_qp.nodes[k].q_vec = q;
        }
        refactor_vectors(&mut intervals, &mut nodes);
        let mut step = Step {
            dx: vec![SVector::zeros(); h + 1],
            du: vec![SVector::zeros(); h],
            lam: vec![SVector::zeros(); h + 1],
        };
        solve_forward(
            &intervals,
            &nodes,
            &new_qp.dx0,
            &mut step.dx,
            &mut step.du,
            &mut step.lam,
        );
        step.lam[0] = SVector::zeros();
        let r = new_qp.kkt_residual(&step);
        assert!(r.stationarity <= 1e-9 && r.dynamics <= 1e-9, "{r:?}");
        let e = StepErr::of(&step, &new_qp.riccati().unwrap());
        assert!(e.max() <= 1e-12, "nx={NX} nu={NU} H={h}: {e:?}");
        let e = StepErr::of(&step, &new_qp.dense_solve());
        assert!(e.max() <= 1e-9, "nx={NX} nu={NU} H={h}: vs dense {e:?}");
    }
    for seed in 0..3 {
        case::<3, 2>(seed, 5, 0.0);
        case::<3, 2>(seed, 50, 0.2);
        case::<10, 4>(seed, 5, 0.2);
        case::<10, 4>(seed, 50, 0.0);
    }
}

// ---------------------------------------------------------------------------------------------
// Indefinite Hessians
// ---------------------------------------------------------------------------------------------

/// Makes every `Q_k` (k ≥ 1) indefinite by subtracting `c v vᵀ` with `c` above its largest
/// eigenvalue, with inputs that dominate (`R_k` large, `B_k` small).
fn indefinite_reduced_pd<const NX: usize, const NU: usize>(seed: u64, h: usize) -> StageQp<NX, NU> {
    let mut qp = random_qp::<NX, NU>(seed, h, 0.0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xdead_beef);
    for k in 1..=h {
        let v: SVector<f64, NX> = rand_mat(&mut rng, 1.0);
        let v = v / v.norm();
        let q = qp.nodes[k].q_mat;
        let c = -min_eigenvalue(&-DMatrix::from_fn(NX, NX, |i, j| q[(i, j)])) + 1.0;
        qp.nodes[k].q_mat = q - v * v.transpose() * c;
    }
    for st in qp.intervals.iter_mut() {
        st.r_mat += SMatrix::<f64, NU, NU>::identity() * 20.0;
        st.b *= 0.3;
    }
    qp
}

#[test]
fn indefinite_hessian_with_pd_reduced_hessian_factorizes() {
    fn case<const NX: usize, const NU: usize>(seed: u64, h: usize) -> Report {
        let qp = indefinite_reduced_pd::<NX, NU>(seed, h);
        let (p, _) = qp.dense_cost();
        let lmin = min_eigenvalue(&p);
        assert!(
            lmin < -0.5,
            "the Hessian must be indefinite (λ_min = {lmin})"
        );
        assert!(
            qp.reduced_hessian_pd(),
            "construction must give a PD reduced Hessian: λ_min/|λ|_max = {:e}",
            qp.reduced_hessian_min_eig()
        );
        let label = format!("indefinite/reduced-PD nx={NX} nu={NU} H={h} seed={seed}");
        let r = check_against_oracles(&qp, &label);
        assert!(
            r.max_rho > 0.0,
            "Clarabel must have needed the convexification"
        );
        r
    }
    let mut worst = Report::default();
    for seed in 0..3 {
        worst = worst.merge(case::<3, 2>(seed, 5));
        worst = worst.merge(case::<3, 2>(seed, 50));
        worst = worst.merge(case::<10, 4>(seed, 5));
        worst = worst.merge(case::<10, 4>(seed, 50));
    }
    println!("WORST indefinite/reduced-PD: {worst:?}");
}

#[test]
fn indefinite_reduced_hessian_is_rejected() {
    fn case<const NX: usize, const NU: usize>(seed: u64, h: usize, j: usize) {
        // R_j gets a large negative eigenvalue.
        let mut qp = random_qp::<NX, NU>(seed, h, 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 17);
        let w: SVector<f64, NU> = rand_mat(&mut rng, 1.0);
        let w = w / w.norm();
        qp.intervals[j].r_mat -= w * w.transpose() * 1e3;
        assert!(
            !qp.reduced_hessian_pd(),
            "reduced Hessian must be indefinite: λ_min/|λ|_max = {:e}",
            qp.reduced_hessian_min_eig()
        );
        let mut iv = qp.intervals.clone();
        let mut nd = qp.nodes.clone();
        assert_eq!(
            factorize(&mut iv, &mut nd, 0.0),
            Err(NotPositiveDefinite { interval: j }),
            "nx={NX} nu={NU} H={h} j={j}"
        );
        // A terminal cost that is very negative in some direction B_{H−1} reaches: R̄_{H−1}
        // = R + Bᵀ (Q_H + δ) B is indefinite, so the very first step of the sweep must fail.
        let mut qp2 = random_qp::<NX, NU>(seed, h, 0.0);
        let bcol = qp2.intervals[h - 1].b.column(0).into_owned();
        qp2.nodes[h].q_mat -= bcol * bcol.transpose() * (1e3 / bcol.norm_squared().powi(2));
        assert!(!qp2.reduced_hessian_pd());
        let mut iv = qp2.intervals.clone();
        let mut nd = qp2.nodes.clone();
        assert_eq!(
            factorize(&mut iv, &mut nd, 0.0),
            Err(NotPositiveDefinite { interval: h - 1 })
        );
        // Success ⇔ PD reduced Hessian, across regularisations δ (δ on Q_k and R_k).
        let mut outcomes = Vec::new();
        for delta in [0.0, 1.0, 10.0, 100.0, 300.0, 1e3, 3e3, 1e4, 1e5] {
            let mut q = qp.clone();
            q.delta = delta;
            let pd = q.reduced_hessian_pd();
            outcomes.push(pd);
            let ric = q.riccati();
            assert_eq!(
                ric.is_ok(),
                pd,
                "nx={NX} nu={NU} H={h} δ={delta}: factorize {:?} vs reduced λ_min/|λ|_max {:e}",
                ric.as_ref().err(),
                q.reduced_hessian_min_eig()
            );
            if let Ok(step) = ric {
                let r = q.kkt_residual(&step);
                assert!(r.stationarity <= 1e-9 && r.dynamics <= 1e-9, "{r:?}");
                let e = StepErr::of(&step, &q.dense_solve());
                assert!(e.max() <= 1e-8, "δ={delta}: vs dense {e:?}");
            }
        }
        // The sweep crosses the boundary: fails without δ, succeeds with a large one.
        assert!(!outcomes[0] && *outcomes.last().unwrap(), "{outcomes:?}");
    }
    for seed in 0..3 {
        case::<3, 2>(seed, 5, 2);
        case::<3, 2>(seed, 50, 31);
        case::<10, 4>(seed, 5, 2);
        case::<10, 4>(seed, 50, 17);
    }
}

// ---------------------------------------------------------------------------------------------
// The real Newton subproblem of the gate MPC
// ---------------------------------------------------------------------------------------------

const MU: f64 = 1e-2;

fn gate_mpc() -> TrackMpc {
    let mut mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
    let quad = State::from([-1.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let gate = GateState::new(std::f64::consts::FRAC_PI_2, 0.0);
    mpc.set_problem(
        &quad,
        &[gate],
        0,
        TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
    );
    mpc
}

/// The solver's iterate after `iterations` Newton iterations of a cold solve.
fn solver_after(mpc: &mut TrackMpc, iterations: usize) -> Solver<10, 4> {
    if iterations == 0 {
        // `newton_subproblem` starts cold on a solver without an iterate.
        return mpc.solver(SolverSettings::default()).unwrap();
    }
    let settings = SolverSettings::default().with_max_iterations(iterations);
    let mut solver = mpc.solver(settings).unwrap();
    let quad = State::from([-1.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let gate = GateState::new(std::f64::consts::FRAC_PI_2, 0.0);
    let report = mpc
        .solve(
            &mut solver,
            &quad,
            &[gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
            Start::Cold,
        )
        .unwrap();
    assert_eq!(report.iterations, iterations, "{report:?}");
    assert_eq!(report.status, SolveStatus::MaxIterations, "{report:?}");
    solver
}

/// Checks the returned QP data against the OCP at the iterate: the Hessian of the Lagrangian
/// `J + Σ λ_{k+1}ᵀ(F − x_{k+1}) − z_lᵀ(u − lo) − z_uᵀ(hi − u)` plus the primal-dual barrier
/// diagonal, the gradients of the barrier problem, and the linearised dynamics. Returns the
/// largest relative mismatch.
fn check_subproblem_data(mpc: &TrackMpc, solver: &Solver<10, 4>, qp: &StageQp<10, 4>) -> f64 {
    let ocp = mpc.ocp();
    let h = ocp.horizon();
    let (x, u, lam) = (solver.states(), solver.inputs(), solver.multipliers());
    let (ulo, uhi) = ocp.input_bounds();
    let (xlo, xhi) = ocp.state_bounds();
    assert!(
        xlo.iter().all(|v| *v == f64::NEG_INFINITY) && xhi.iter().all(|v| *v == f64::INFINITY),
        "the check assumes no state bounds"
    );
    let mut worst: f64 = 0.0;
    let mut cmp = |what: &str, k: usize, got: &[f64], want: &[f64]| {
        let scale = want.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
        let diff = got
            .iter()
            .zip(want)
            .fold(0.0, |m, (a, b)| nmax(m, (a - b).abs()));
        assert!(
            diff <= 1e-10 * scale,
            "{what}[{k}]: mismatch {diff:e} (scale {scale:e})"
        );
        worst = nmax(worst, diff / scale);
    };
    let mut der = vec![StepDerivatives::<10, 4>::default(); h];
    for k in 0..h {
        let next = ocp
            .model()
            .linearize_second_order(&x[k], &u[k], &lam[k + 1], &mut der[k]);
        let st = &qp.intervals[k];
        let (zl, zu) = solver.input_bound_multipliers(k);
        let wu = &ocp.input_weights()[k];
        let mut r_mat = der[k].huu;
        let mut r_vec = SVector::<f64, 4>::zeros();
        for i in 0..4 {
            let (sl, su) = (u[k][i] - ulo[i], uhi[i] - u[k][i]);
            assert!(
                sl > 0.0 && su > 0.0,
                "iterate must be strictly inside the input bounds"
            );
            r_mat[(i, i)] += 2.0 * wu[i] + zl[i] / sl + zu[i] / su;
            r_vec[i] = 2.0 * wu[i] * (u[k][i] - ocp.input_refs()[k][i]) - MU / sl + MU / su;
        }
        cmp("A", k, st.a.as_slice(), der[k].a.as_slice());
        cmp("B", k, st.b.as_slice(), der[k].b.as_slice());
        cmp("d", k, st.d.as_slice(), (next - x[k + 1]).as_slice());
        cmp("R", k, st.r_mat.as_slice(), r_mat.as_slice());
        cmp(
            "S",
            k,
            st.s_mat.as_slice(),
            der[k].hxu.transpose().as_slice(),
        );
        cmp("r", k, st.r_vec.as_slice(), r_vec.as_slice());
    }
    for k in 1..=h {
        let node = &qp.nodes[k];
        let wx = &ocp.state_weights()[k];
        let mut q_mat = if k < h { der[k].hxx } else { SMatrix::zeros() };
        for i in 0..10 {
            q_mat[(i, i)] += 2.0 * wx[i];
        }
        let q_vec = 2.0 * wx.component_mul(&(x[k] - ocp.state_refs()[k]));
        cmp("Q", k, node.q_mat.as_slice(), q_mat.as_slice());
        cmp("q", k, node.q_vec.as_slice(), q_vec.as_slice());
    }
    worst
}

#[test]
fn gate_mpc_newton_subproblem_matches_oracles() {
    let mut worst = Report::default();
    let mut worst_data: f64 = 0.0;
    let mut worst_asym: f64 = 0.0;
    for iterations in [0, 3, 8] {
        let mut mpc = gate_mpc();
        let mut solver = solver_after(&mut mpc, iterations);
        let (qp, ric) = {
            let (intervals, nodes, delta, dx, du, lam) = solver
                .newton_subproblem(mpc.ocp(), MU)
                .expect("newton_subproblem failed");
            let qp = StageQp::<10, 4> {
                intervals: intervals.to_vec(),
                nodes: nodes.to_vec(),
                delta,
                dx0: SVector::zeros(),
            };
            let mut lam = lam.to_vec();
            lam[0] = SVector::zeros();
            let step = Step {
                dx: dx.to_vec(),
                du: du.to_vec(),
                lam,
            };
            (qp, step)
        };
        let h = qp.h();
        assert_eq!(h, 50);
        assert_eq!(
            ric.dx[0],
            SVector::<f64, 10>::zeros(),
            "the Newton step keeps x_0 fixed"
        );
        if iterations == 0 {
            // Cold start: λ = 0, so the exact Hessian is the (PSD) weight and barrier diagonal.
            assert!(solver.multipliers().iter().all(|l| l.amax() == 0.0));
        } else {
            assert!(solver.multipliers()[1..].iter().any(|l| l.amax() > 0.0));
        }
        worst_data = worst_data.max(check_subproblem_data(&mpc, &solver, &qp));
        // The step the solver returned satisfies the KKT equations of its QP (with its δ).
        let res = qp.kkt_residual(&ric);
        assert!(
            res.stationarity <= 1e-8 && res.dynamics <= 1e-8,
            "iteration {iterations}: KKT residual {res:?}"
        );
        // Re-solving the returned data with the recursion reproduces the step exactly.
        let again = qp.riccati().unwrap();
        assert!(StepErr::of(&ric, &again).max() <= 1e-12);
        assert!(
            qp.reduced_hessian_pd(),
            "the factorised QP must have a PD reduced Hessian"
        );
        // The Hessian blocks are symmetric up to round-off (Clarabel reads only the upper
        // triangle, the dense LU the full matrix).
        let asym = qp.nodes[1..]
            .iter()
            .map(|n| (n.q_mat - n.q_mat.transpose()).amax() / n.q_mat.amax().max(1.0))
            .chain(
                qp.intervals
                    .iter()
                    .map(|st| (st.r_mat - st.r_mat.transpose()).amax() / st.r_mat.amax().max(1.0)),
            )
            .fold(0.0, nmax);
        assert!(
            asym <= 1e-12,
            "iteration {iterations}: Hessian asymmetry {asym:e}"
        );
        worst_asym = nmax(worst_asym, asym);
        let (p, _) = qp.dense_cost();
        println!(
            "gate iteration {iterations}: delta {:e}, Hessian λ_min {:.3e}, |dx| {:.3e}, |du| {:.3e}, |λ| {:.3e}",
            qp.delta,
            min_eigenvalue(&p),
            inf_norm(&ric.dx),
            inf_norm(&ric.du),
            inf_norm(&ric.lam)
        );
        let label = format!("gate iteration {iterations}");
        let r = check_against_oracles(&qp, &label);
        // The recursion's step (as returned by the solver) against the oracles as well.
        let r2 = Report {
            vs_clarabel: StepErr::of(&ric, &qp.clarabel().step),
            vs_dense: StepErr::of(&ric, &qp.dense_solve()),
            riccati_kkt: res.stationarity,
            riccati_dyn: res.dynamics,
            ..r
        };
        assert!(r2.vs_clarabel.max() <= 1e-6, "{r2:?}");
        assert!(r2.vs_dense.max() <= 1e-9, "{r2:?}");
        worst = worst.merge(r).merge(r2);
    }
    println!(
        "WORST gate subproblem: {worst:?}, data mismatch {worst_data:e}, asymmetry {worst_asym:e}"
    );
}
