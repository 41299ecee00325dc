//! General costs (`ocp::cost`): each form against an independent oracle.
//!
//! * A full-matrix quadratic cost on a linear model with input bounds is a convex QP: the
//!   interior-point solution must match Clarabel's on the same QP.
//! * A diagonal `QuadraticCost` and an automatic-derivative cost that restate the least-squares
//!   terms must give the least-squares solution, iteration for iteration.
//! * Sensitivities with a general cost: against central differences of re-solves.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use highmpc::model::{AdScalar, AutoDiff, DiscreteModel, Quadrotor, Rk4, StepDerivatives};
use highmpc::ocp::{AutoDiffCost, Ocp, QuadraticCost, Residual, ResidualCost};
use highmpc::solver::{
    ProblemDerivative, SolutionDerivative, SolveStatus, Solver, SolverSettings, Start,
};
use nalgebra::{DMatrix, SMatrix, SVector};

const NX: usize = 4;
const NU: usize = 2;

/// A linear model `x⁺ = A x + B u`.
#[derive(Clone)]
struct Linear {
    a: SMatrix<f64, NX, NX>,
    b: SMatrix<f64, NX, NU>,
}

impl DiscreteModel<NX, NU> for Linear {
    fn step(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        self.a * x + self.b * u
    }
    fn linearize(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> SVector<f64, NX> {
        d.a = self.a;
        d.b = self.b;
        self.step(x, u)
    }
    fn linearize_second_order(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        _lambda: &SVector<f64, NX>,
        d: &mut StepDerivatives<NX, NU>,
    ) -> SVector<f64, NX> {
        *d = StepDerivatives::default();
        self.linearize(x, u, d)
    }
}

/// Two coupled double integrators and a full, coupled quadratic cost.
fn linear_problem(seed: u64) -> (Ocp<Linear, NX, NU>, QuadraticCost<NX, NU>) {
    let dt = 0.1;
    let mut a = SMatrix::<f64, NX, NX>::identity();
    a[(0, 2)] = dt;
    a[(1, 3)] = dt;
    a[(2, 3)] = 0.05; // couple the axes
    let b = SMatrix::<f64, NX, NU>::from_row_slice(&[0.0, 0.0, 0.0, 0.0, dt, 0.02, -0.01, dt]);
    let mut ocp = Ocp::new(Linear { a, b }, 15).unwrap();
    let s = seed as f64;
    ocp.set_initial_state(SVector::from([1.0 + 0.3 * s, -0.5, 0.2 * s, 0.4]));
    ocp.set_input_bounds(SVector::from([-0.6, -0.4]), SVector::from([0.6, 0.4]));
    let l = SMatrix::<f64, NX, NX>::from_fn(|i, j| {
        if i >= j {
            1.0 + 0.3 * (i + j) as f64
        } else {
            0.0
        }
    });
    let q = l * l.transpose() * 0.5; // full, SPD
    let r = SMatrix::<f64, NU, NU>::new(0.3, 0.1, 0.1, 0.2);
    let mut cost = QuadraticCost::new(q, r, q * 5.0);
    cost.s = SMatrix::from_fn(|i, j| 0.02 * (i as f64 - j as f64));
    cost.x_ref = SVector::from([0.0, 0.5, 0.0, 0.0]);
    cost.u_ref = SVector::from([0.1, -0.1]);
    (ocp, cost)
}

/// The same problem as a dense QP for Clarabel: variables `[x_1..x_H, u_0..u_{H-1}]`.
fn clarabel_solution(
    ocp: &Ocp<Linear, NX, NU>,
    cost: &QuadraticCost<NX, NU>,
) -> (Vec<SVector<f64, NX>>, Vec<SVector<f64, NU>>) {
    let h = ocp.horizon();
    let n = h * NX + h * NU;
    let xi = |k: usize| (k - 1) * NX; // x_k, k ≥ 1
    let ui = |k: usize| h * NX + k * NU;
    let mut p = DMatrix::<f64>::zeros(n, n);
    let mut q = nalgebra::DVector::<f64>::zeros(n);
    let x0 = *ocp.initial_state();
    let (hq, hr, hs) = (cost.q * 2.0, cost.r * 2.0, cost.s * 2.0);
    for k in 0..h {
        // Stage k: (x_k, u_k); x_0 is data.
        for i in 0..NU {
            for j in 0..NU {
                p[(ui(k) + i, ui(k) + j)] += hr[(i, j)];
            }
        }
        let gu = -(hr * cost.u_ref) - hs.transpose() * cost.x_ref;
        for i in 0..NU {
            q[ui(k) + i] += gu[i];
        }
        if k == 0 {
            let lin = hs.transpose() * x0;
            for i in 0..NU {
                q[ui(0) + i] += lin[i];
            }
        } else {
            for i in 0..NX {
                for j in 0..NX {
                    p[(xi(k) + i, xi(k) + j)] += hq[(i, j)];
                }
                for j in 0..NU {
                    p[(xi(k) + i, ui(k) + j)] += hs[(i, j)];
                    p[(ui(k) + j, xi(k) + i)] += hs[(i, j)];
                }
            }
            let gx = -(hq * cost.x_ref) - hs * cost.u_ref;
            for i in 0..NX {
                q[xi(k) + i] += gx[i];
            }
        }
    }
    let hp = cost.p * 2.0;
    for i in 0..NX {
        for j in 0..NX {
            p[(xi(h) + i, xi(h) + j)] += hp[(i, j)];
        }
    }
    let gp = -(hp * cost.x_ref);
    for i in 0..NX {
        q[xi(h) + i] += gp[i];
    }
    // Dynamics x_{k+1} − A x_k − B u_k = 0, then the bounds as u − hi ≤ 0 and lo − u ≤ 0.
    let model = ocp.model();
    let rows = h * NX + 2 * h * NU;
    let mut a = DMatrix::<f64>::zeros(rows, n);
    let mut b = nalgebra::DVector::<f64>::zeros(rows);
    for k in 0..h {
        for i in 0..NX {
            let r = k * NX + i;
            a[(r, xi(k + 1) + i)] = 1.0;
            for j in 0..NU {
                a[(r, ui(k) + j)] = -model.b[(i, j)];
            }
            if k == 0 {
                b[r] = (model.a * x0)[i];
            } else {
                for j in 0..NX {
                    a[(r, xi(k) + j)] = -model.a[(i, j)];
                }
            }
        }
    }
    let (lo, hi) = ocp.input_bounds();
    for k in 0..h {
        for i in 0..NU {
            let r = h * NX + 2 * (k * NU + i);
            a[(r, ui(k) + i)] = 1.0;
            b[r] = hi[i];
            a[(r + 1, ui(k) + i)] = -1.0;
            b[r + 1] = -lo[i];
        }
    }
    let dense = |m: &DMatrix<f64>, upper: bool| {
        let cols: Vec<Vec<f64>> = (0..m.nrows())
            .map(|i| {
                (0..m.ncols())
                    .map(|j| if upper && i > j { 0.0 } else { m[(i, j)] })
                    .collect()
            })
            .collect();
        CscMatrix::from(&cols)
    };
    let cones = [ZeroConeT(h * NX), NonnegativeConeT(2 * h * NU)];
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-11,
        tol_gap_rel: 1e-11,
        tol_feas: 1e-11,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(
        &dense(&p, true),
        q.as_slice(),
        &dense(&a, false),
        b.as_slice(),
        &cones,
        settings,
    )
    .unwrap();
    solver.solve();
    assert_eq!(solver.solution.status, SolverStatus::Solved);
    let z = &solver.solution.x;
    let mut xs = vec![x0];
    xs.extend((1..=h).map(|k| SVector::from_fn(|i, _| z[xi(k) + i])));
    let us = (0..h)
        .map(|k| SVector::from_fn(|i, _| z[ui(k) + i]))
        .collect();
    (xs, us)
}

fn tight() -> SolverSettings {
    SolverSettings::default().with_tolerance(1e-10)
}

#[test]
fn full_quadratic_cost_matches_clarabel_with_active_bounds() {
    for seed in 0..4 {
        let (mut ocp, cost) = linear_problem(seed);
        ocp.set_cost(cost.clone());
        let mut solver = Solver::new(tight(), ocp.horizon()).unwrap();
        let r = solver.solve(&ocp, Start::Cold).unwrap();
        assert_eq!(r.status, SolveStatus::Converged, "seed {seed}");
        let (xs, us) = clarabel_solution(&ocp, &cost);
        let active = us
            .iter()
            .flat_map(|u| u.iter())
            .filter(|v| v.abs() > 0.4 - 1e-6)
            .count();
        assert!(active > 0, "seed {seed}: the test wants active bounds");
        for k in 0..ocp.horizon() {
            assert!(
                (solver.inputs()[k] - us[k]).amax() < 1e-6,
                "seed {seed}, u_{k}"
            );
            assert!(
                (solver.states()[k + 1] - xs[k + 1]).amax() < 1e-6,
                "seed {seed}, x_{k}"
            );
        }
        // The objective the solver reports is the general cost's.
        assert!((r.objective - ocp.objective(&xs, &us)).abs() < 1e-6 * r.objective.abs().max(1.0));
    }
}

const TARGET: [f64; 10] = [0.5, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
const WEIGHTS: [f64; 10] = [10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];

/// A quadrotor hover-to-point problem with diagonal least-squares weights.
fn quadrotor_problem(diagonal: bool) -> Ocp<Rk4<Quadrotor>, 10, 4> {
    let quad = Quadrotor::default();
    let mut ocp = Ocp::new(Rk4::new(quad, 0.05, 2).unwrap(), 30).unwrap();
    let mut x0 = SVector::<f64, 10>::zeros();
    x0[3] = 1.0;
    ocp.set_initial_state(x0);
    ocp.set_input_bounds(
        SVector::from([0.0, -3.0, -3.0, -3.0]),
        SVector::from([20.0, 3.0, 3.0, 3.0]),
    );
    if diagonal {
        let target = SVector::from(TARGET);
        for w in ocp.state_weights_mut() {
            *w = SVector::from(WEIGHTS);
        }
        for r in ocp.state_refs_mut() {
            *r = target;
        }
        for w in ocp.input_weights_mut() {
            *w = SVector::from([0.1, 0.1, 0.1, 0.1]);
        }
    }
    // The input references are also the cold start's input guess: hover in every variant.
    for u in ocp.input_refs_mut() {
        *u = quad.hover_input();
    }
    ocp
}

/// The least-squares terms of [`quadrotor_problem`], said as a scalar cost.
struct SameAsLeastSquares;
impl AutoDiffCost<10, 4> for SameAsLeastSquares {
    fn stage<T: AdScalar>(&self, k: usize, x: &SVector<T, 10>, u: &SVector<T, 4>) -> T {
        let mut j = T::from(0.0);
        let hover = [9.81, 0.0, 0.0, 0.0];
        for i in 0..4 {
            j += (u[i] - hover[i]).powi(2) * 0.1;
        }
        if k > 0 {
            j += self.terminal(x);
        }
        j
    }
    fn terminal<T: AdScalar>(&self, x: &SVector<T, 10>) -> T {
        let (target, w) = (TARGET, WEIGHTS);
        let mut j = T::from(0.0);
        for i in 0..10 {
            j += (x[i] - target[i]).powi(2) * w[i];
        }
        j
    }
}

/// The same terms as a residual `r = √w ⊙ (z − z_ref)`.
struct SameAsResidual;
impl Residual<10, 4, 14> for SameAsResidual {
    fn residual<T: AdScalar>(
        &self,
        k: usize,
        x: &SVector<T, 10>,
        u: &SVector<T, 4>,
    ) -> SVector<T, 14> {
        let mut r = self.terminal_residual(x);
        if k == 0 {
            r = SVector::from_fn(|_, _| T::from(0.0));
        }
        let hover = [9.81, 0.0, 0.0, 0.0];
        for i in 0..4 {
            r[10 + i] = (u[i] - hover[i]) * 0.1f64.sqrt();
        }
        r
    }
    fn terminal_residual<T: AdScalar>(&self, x: &SVector<T, 10>) -> SVector<T, 14> {
        let (target, w) = (TARGET, WEIGHTS);
        SVector::from_fn(|i, _| {
            if i < 10 {
                (x[i] - target[i]) * f64::sqrt(w[i])
            } else {
                T::from(0.0)
            }
        })
    }
}

#[test]
fn general_costs_that_restate_least_squares_give_its_solution() {
    let reference = quadrotor_problem(true);
    let mut solver = Solver::new(tight(), reference.horizon()).unwrap();
    let base = solver.solve(&reference, Start::Cold).unwrap();
    assert_eq!(base.status, SolveStatus::Converged, "{base:?}");
    let (xs, us) = (solver.states().to_vec(), solver.inputs().to_vec());

    let mut diag = QuadraticCost::<10, 4>::new(
        SMatrix::from_diagonal(&SVector::from(WEIGHTS)),
        SMatrix::from_diagonal(&SVector::from([0.1, 0.1, 0.1, 0.1])),
        SMatrix::from_diagonal(&SVector::from(WEIGHTS)),
    );
    diag.x_ref = reference.state_refs()[1];
    diag.u_ref = reference.input_refs()[0];
    let mut quadratic = quadrotor_problem(false);
    quadratic.set_cost(diag);
    let mut ad = quadrotor_problem(false);
    ad.set_cost(AutoDiff(SameAsLeastSquares));
    let mut residual = quadrotor_problem(false);
    residual.set_cost(AutoDiff(ResidualCost {
        residual: SameAsResidual,
        weights: SVector::repeat(1.0),
        terminal_weights: SVector::repeat(1.0),
    }));
    let x0_term = reference.state_weights()[1]
        .component_mul(&(reference.initial_state() - reference.state_refs()[1]).map(|e| e * e))
        .sum();
    for (name, ocp, constant) in [
        ("autodiff", &ad, 0.0),
        ("residual", &residual, 0.0),
        ("quadratic", &quadratic, x0_term),
    ] {
        let mut s = Solver::new(tight(), ocp.horizon()).unwrap();
        let r = s.solve(ocp, Start::Cold).unwrap();
        assert_eq!(r.status, SolveStatus::Converged, "{name}");
        assert_eq!(
            r.iterations, base.iterations,
            "{name}: the same Newton steps"
        );
        for k in 0..ocp.horizon() {
            assert!((s.inputs()[k] - us[k]).amax() < 1e-8, "{name}: u_{k}");
            assert!(
                (s.states()[k + 1] - xs[k + 1]).amax() < 1e-8,
                "{name}: x_{k}"
            );
        }
        // `QuadraticCost` also weighs the fixed x₀ (a constant).
        let j = r.objective - constant;
        assert!(
            (j - base.objective).abs() < 1e-8 * base.objective,
            "{name}: J {j} vs {}",
            base.objective
        );
    }
}

#[test]
fn sensitivities_with_a_general_cost_match_re_solves() {
    let (mut ocp, cost) = linear_problem(1);
    // Looser bounds so that no input changes between free and bound within the step.
    ocp.set_input_bounds(SVector::repeat(-50.0), SVector::repeat(50.0));
    ocp.set_cost(cost);
    let h = ocp.horizon();
    let mut solver = Solver::new(tight(), h).unwrap();
    solver.solve(&ocp, Start::Cold).unwrap();
    let base_j = solver.solve(&ocp, Start::Cold).unwrap().objective;
    let mut out = SolutionDerivative::zeros(h);
    for i in 0..NX {
        let mut dp = ProblemDerivative::zeros(h);
        dp.initial_state[i] = 1.0;
        solver.solve(&ocp, Start::Cold).unwrap();
        solver.solution_derivative(&ocp, &dp, &mut out).unwrap();
        let eps = 1e-5;
        let solve_at = |delta: f64| {
            let mut o = ocp.clone();
            let mut x0 = *ocp.initial_state();
            x0[i] += delta;
            o.set_initial_state(x0);
            let mut s = Solver::new(tight(), h).unwrap();
            let r = s.solve(&o, Start::Cold).unwrap();
            (s.inputs().to_vec(), r.objective)
        };
        let ((up, jp), (um, jm)) = (solve_at(eps), solve_at(-eps));
        for k in 0..h {
            let fd = (up[k] - um[k]) / (2.0 * eps);
            assert!(
                (out.inputs[k] - fd).amax() < 1e-5 * fd.amax().max(1.0),
                "x0[{i}], du_{k}"
            );
        }
        let fd_j = (jp - jm) / (2.0 * eps);
        assert!(
            (out.objective - fd_j).abs() < 1e-5 * fd_j.abs().max(base_j.abs()),
            "x0[{i}]: dJ {} vs {fd_j}",
            out.objective
        );
    }
}
