//! The NMPC solver on the swinging-gate problem: optimum regression, KKT conditions checked
//! independently of the solver, agreement with IPOPT's optima, random starts, warm start, batch.

use highmpc::model::{DiscreteModel, StepDerivatives};
use highmpc::solver::{SolveStatus, Solver, SolverSettings, Start};
use highmpc::task::{random_start, Case, Mode, MpcConfig, State, TrackDecision, TrackMpc};
use rand::SeedableRng;

const J_STAR: f64 = 626.54420161;

fn setup() -> (TrackMpc, Solver<10, 4>) {
    let mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
    let solver = mpc.solver(SolverSettings::default()).unwrap();
    (mpc, solver)
}

/// KKT residuals recomputed from the model's Jacobians and the solver's multipliers, with the
/// objective gradient by central differences — independent of the solver's own bookkeeping.
fn independent_kkt(mpc: &TrackMpc, solver: &Solver<10, 4>) -> (f64, f64, f64) {
    let ocp = mpc.ocp();
    let x = solver.states().to_vec();
    let u = solver.inputs().to_vec();
    let lam = solver.multipliers();
    let h = ocp.horizon();
    let mut d = StepDerivatives::<10, 4>::default();
    let (lo, hi) = ocp.input_bounds();
    let mut stat: f64 = 0.0;
    let mut defect: f64 = 0.0;
    let mut compl: f64 = 0.0;
    let eps = 1e-6;
    for k in 0..h {
        let next = ocp.model().linearize(&x[k], &u[k], &mut d);
        defect = defect.max((next - x[k + 1]).amax());
        let (zl, zu) = solver.input_bound_multipliers(k);
        for i in 0..4 {
            let mut up = u.clone();
            let mut um = u.clone();
            up[k][i] += eps;
            um[k][i] -= eps;
            let dj = (ocp.objective(&x, &up) - ocp.objective(&x, &um)) / (2.0 * eps);
            let g = dj + (d.b.transpose() * lam[k + 1])[i] - zl[i] + zu[i];
            stat = stat.max(g.abs());
            assert!(
                zl[i] >= 0.0 && zu[i] >= 0.0,
                "bound multipliers must be non-negative"
            );
            assert!(
                u[k][i] >= lo[i] && u[k][i] <= hi[i],
                "input outside its bounds"
            );
            compl = compl
                .max(zl[i] * (u[k][i] - lo[i]))
                .max(zu[i] * (hi[i] - u[k][i]));
        }
        if k >= 1 {
            let mut dx = StepDerivatives::<10, 4>::default();
            ocp.model().linearize(&x[k], &u[k], &mut dx);
            for i in 0..10 {
                let mut xp = x.clone();
                let mut xm = x.clone();
                xp[k][i] += eps;
                xm[k][i] -= eps;
                let dj = (ocp.objective(&xp, &u) - ocp.objective(&xm, &u)) / (2.0 * eps);
                let g = dj + (dx.a.transpose() * lam[k + 1])[i] - lam[k][i];
                stat = stat.max(g.abs());
            }
        }
    }
    for i in 0..10 {
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[h][i] += eps;
        xm[h][i] -= eps;
        let dj = (ocp.objective(&xp, &u) - ocp.objective(&xm, &u)) / (2.0 * eps);
        stat = stat.max((dj - lam[h][i]).abs());
    }
    (stat, defect, compl)
}

#[test]
fn fixed_start_reaches_the_known_optimum_and_satisfies_kkt() {
    let (mut mpc, mut solver) = setup();
    let c = Case::fixed_start();
    let r = mpc
        .solve(
            &mut solver,
            &c.quad,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
            Start::Cold,
        )
        .unwrap();
    assert_eq!(r.status, SolveStatus::Converged);
    assert!(r.iterations <= 30, "{} iterations", r.iterations);
    assert!(
        (r.objective - J_STAR).abs() < 1e-5 * J_STAR,
        "J = {}",
        r.objective
    );
    let u0 = solver.inputs()[0];
    let expected = [3.05034, -6.0, 6.0, 0.75847];
    for i in 0..4 {
        assert!((u0[i] - expected[i]).abs() < 1e-4, "u0 = {u0:?}");
    }
    let (stat, defect, compl) = independent_kkt(&mpc, &solver);
    // Stationarity through finite differences of J (O(1e-6) error on |J| ~ 600).
    assert!(stat < 1e-4, "stationarity {stat}");
    assert!(defect < 1e-8, "defect {defect}");
    assert!(compl < 1e-5, "complementarity {compl}");
    // The solver's own residuals agree.
    assert!(r.kkt.stationarity < 1e-5 && r.kkt.defects < 1e-8);
}

#[test]
fn tight_tolerance_converges_to_ipopt_precision() {
    let mpc0 = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
    let mut mpc = mpc0.clone();
    let mut solver = mpc0
        .solver(SolverSettings::default().with_tolerance(1e-10))
        .unwrap();
    let c = Case::fixed_start();
    let r = mpc
        .solve(
            &mut solver,
            &c.quad,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
            Start::Cold,
        )
        .unwrap();
    assert_eq!(r.status, SolveStatus::Converged);
    assert!((r.objective - J_STAR).abs() < 1e-7, "J = {}", r.objective);
}

#[derive(serde::Deserialize)]
struct Optima {
    solutions: Vec<Optimum>,
}

#[derive(serde::Deserialize)]
struct Optimum {
    name: String,
    case: serde_json::Value,
    objective: f64,
    x: Vec<Vec<f64>>,
    u: Vec<Vec<f64>>,
}

#[test]
fn agrees_with_ipopt_optima_or_reaches_another_kkt_point() {
    let text = include_str!("data/ipopt_optima.json");
    let optima: Optima = serde_json::from_str(text).unwrap();
    let (mut mpc, mut solver) = setup();
    let mut same = 0;
    for o in &optima.solutions {
        let case = Case::parse(&o.case.to_string(), true).unwrap();
        // Our objective on IPOPT's trajectory equals IPOPT's objective: the same problem.
        mpc.set_problem(
            &case.quad,
            &[case.gate],
            0,
            TrackDecision::of_mode(case.mode, case.t_tra).weighting(mpc.config().alpha),
        );
        let xs: Vec<State> = o.x.iter().map(|v| State::from_column_slice(v)).collect();
        let us: Vec<_> =
            o.u.iter()
                .map(|v| nalgebra::SVector::<f64, 4>::from_column_slice(v))
                .collect();
        let j_ipopt = mpc.ocp().objective(&xs, &us);
        assert!(
            (j_ipopt - o.objective).abs() < 1e-6 * o.objective.abs().max(1.0),
            "{}: our J on IPOPT's plan {j_ipopt} vs {}",
            o.name,
            o.objective
        );
        // IPOPT's trajectory satisfies our dynamics.
        for k in 0..us.len() {
            let next = mpc.ocp().model().step(&xs[k], &us[k]);
            assert!(
                (next - xs[k + 1]).amax() < 1e-6,
                "{}: defect at {k}",
                o.name
            );
        }
        let decision = case.decision();
        let r = mpc
            .solve(
                &mut solver,
                &case.quad,
                &[case.gate],
                0,
                decision.weighting(mpc.config().alpha),
                Start::Cold,
            )
            .unwrap();
        assert_eq!(r.status, SolveStatus::Converged, "{}", o.name);
        let (stat, defect, _) = independent_kkt(&mpc, &solver);
        assert!(
            stat < 1e-4 * o.objective.max(1.0) / 100.0 + 1e-4,
            "{}: stationarity {stat}",
            o.name
        );
        assert!(defect < 1e-8, "{}: defect {defect}", o.name);
        let rel = (r.objective - o.objective).abs() / o.objective;
        if rel < 1e-6 {
            same += 1;
            let dx = solver
                .states()
                .iter()
                .zip(&xs)
                .map(|(a, b)| (a - b).amax())
                .fold(0.0, f64::max);
            assert!(dx < 1e-3, "{}: same J but states differ by {dx}", o.name);
        } else {
            eprintln!(
                "{}: different local minimum, highmpc J = {:.6}, IPOPT J = {:.6}",
                o.name, r.objective, o.objective
            );
        }
    }
    // Most of IPOPT's optima are reproduced to 1e-6 (5 of 6 at the time of writing; the sixth
    // is a different local minimum with a lower objective).
    assert!(
        same >= 4,
        "only {same} of {} optima reproduced",
        optima.solutions.len()
    );
}

#[test]
fn standard_mpc_from_cold_reaches_a_kkt_point_of_the_multimodal_problem() {
    // DESIGN: IPOPT reaches 7002.52 from the cold guess, others reach 6987.20.
    let (mut mpc, mut solver) = setup();
    let c = Case::fixed_start();
    let r = mpc
        .solve(
            &mut solver,
            &c.quad,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::Standard, 1.25).weighting(mpc.config().alpha),
            Start::Cold,
        )
        .unwrap();
    assert_eq!(r.status, SolveStatus::Converged);
    let known = [7002.52, 6987.20];
    assert!(
        known.iter().any(|j| (r.objective - j).abs() < 0.01),
        "J = {}: not one of the known local minima",
        r.objective
    );
    let (stat, defect, _) = independent_kkt(&mpc, &solver);
    assert!(stat < 1e-3 && defect < 1e-8, "stat {stat} defect {defect}");
}

#[test]
fn random_starts_converge_or_return_a_status() {
    let (mut mpc, mut solver) = setup();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let mut converged = 0;
    let n = 24;
    for i in 0..n {
        let (quad, gate) = random_start(&mut rng);
        let mode = if i % 2 == 0 {
            Mode::High
        } else {
            Mode::Standard
        };
        let t_tra = rand::Rng::random_range(&mut rng, 0.0..4.0);
        let r = mpc
            .solve(
                &mut solver,
                &quad,
                &[gate],
                0,
                TrackDecision::of_mode(mode, t_tra).weighting(mpc.config().alpha),
                Start::Cold,
            )
            .unwrap();
        assert!(solver
            .states()
            .iter()
            .all(|x| x.iter().all(|v| v.is_finite())));
        if r.status == SolveStatus::Converged {
            converged += 1;
            let (stat, defect, _) = independent_kkt(&mpc, &solver);
            assert!(
                stat < 1e-2 && defect < 1e-7,
                "start {i}: stat {stat}, defect {defect}"
            );
        }
    }
    assert!(converged >= n * 9 / 10, "{converged} of {n} converged");
}

#[test]
fn warm_start_from_the_solution_converges_immediately() {
    let (mut mpc, mut solver) = setup();
    let c = Case::fixed_start();
    let cold = mpc
        .solve(
            &mut solver,
            &c.quad,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
            Start::Cold,
        )
        .unwrap();
    let warm = mpc
        .solve(
            &mut solver,
            &c.quad,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
            Start::Warm,
        )
        .unwrap();
    assert!(warm.status.is_success());
    assert!(warm.iterations <= 3, "{} iterations", warm.iterations);
    assert!((warm.objective - cold.objective).abs() < 1e-4);
    // A shifted warm start (half a node) from the next state takes fewer iterations than cold.
    let it = solver.iterate().unwrap();
    let mut solver2 = mpc.solver(SolverSettings::default()).unwrap();
    let x1 = solver.states()[0] + (solver.states()[1] - solver.states()[0]) * 0.5;
    solver.shift(0.5);
    let w = mpc
        .solve(
            &mut solver,
            &x1,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.23).weighting(mpc.config().alpha),
            Start::Warm,
        )
        .unwrap();
    let cold2 = mpc
        .solve(
            &mut solver2,
            &x1,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.23).weighting(mpc.config().alpha),
            Start::Cold,
        )
        .unwrap();
    assert!(w.status.is_success() && cold2.status.is_success());
    assert!(
        w.iterations < cold2.iterations,
        "warm {} vs cold {}",
        w.iterations,
        cold2.iterations
    );
    assert!((w.objective - cold2.objective).abs() < 1e-3 * cold2.objective);
    // Restoring a snapshot reproduces the same warm solve exactly.
    solver2.set_iterate(&it);
    assert_eq!(solver2.iterate().unwrap(), it);
}

/// A shift records which nodes it had to hold past the horizon (the warm start re-simulates
/// them), a snapshot carries that, and both paths give the same warm solve.
#[test]
fn shift_marks_the_held_tail_and_snapshots_carry_it() {
    let (mut mpc, mut solver) = setup();
    let c = Case::fixed_start();
    mpc.solve(
        &mut solver,
        &c.quad,
        &[c.gate],
        0,
        TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
        Start::Cold,
    )
    .unwrap();
    let solved = solver.iterate().unwrap();
    assert_eq!(solved.held_from, usize::MAX);
    let mut snap = solved.clone();
    snap.shift(0.5);
    assert_eq!(snap.held_from, 50);
    let mut longer = solved.clone();
    longer.shift(1.5);
    assert_eq!(longer.held_from, 49);
    solver.shift(0.5);
    assert_eq!(solver.iterate().unwrap().held_from, 50);
    let x1 = solved.x[0] + (solved.x[1] - solved.x[0]) * 0.5;
    let a = mpc
        .solve(
            &mut solver,
            &x1,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.23).weighting(mpc.config().alpha),
            Start::Warm,
        )
        .unwrap();
    assert_eq!(solver.iterate().unwrap().held_from, usize::MAX);
    let mut other = mpc.solver(SolverSettings::default()).unwrap();
    other.set_iterate(&snap);
    let b = mpc
        .solve(
            &mut other,
            &x1,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.23).weighting(mpc.config().alpha),
            Start::Warm,
        )
        .unwrap();
    assert!(a.status.is_success());
    assert_eq!(a.iterations, b.iterations);
    assert_eq!(a.objective.to_bits(), b.objective.to_bits());
}

#[test]
fn batch_results_do_not_depend_on_the_thread_count() {
    let (mpc, _) = setup();
    let c = Case::fixed_start();
    let decisions: Vec<_> = (0..8)
        .map(|i| highmpc::task::TrackDecision::high(&[0.6 + 0.2 * i as f64]))
        .collect();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                mpc.solve_batch(
                    &SolverSettings::default(),
                    &c.quad,
                    &[c.gate],
                    0,
                    &decisions,
                    None,
                )
                .unwrap()
            })
    };
    let a = run(1);
    let b = run(3);
    for (x, y) in a.iter().zip(&b) {
        let (rx, ry) = (x.report.as_ref().unwrap(), y.report.as_ref().unwrap());
        assert_eq!(rx.objective.to_bits(), ry.objective.to_bits());
        assert_eq!(rx.iterations, ry.iterations);
        assert_eq!(x.iterate, y.iterate);
    }
}

#[test]
fn bad_problem_data_is_an_error_not_a_panic() {
    let (mut mpc, mut solver) = setup();
    let c = Case::fixed_start();
    let mut quad = c.quad;
    quad[0] = f64::NAN;
    let e = mpc.solve(
        &mut solver,
        &quad,
        &[c.gate],
        0,
        TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
        Start::Cold,
    );
    assert!(e.is_err());
    // A gate state that makes references non-finite.
    let gate = highmpc::task::GateState::new(f64::INFINITY, 0.0);
    assert!(mpc
        .solve(
            &mut solver,
            &c.quad,
            &[gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
            Start::Cold
        )
        .is_err());
    // An iteration limit is a status.
    let mut s = mpc
        .solver(SolverSettings::default().with_max_iterations(2))
        .unwrap();
    let r = mpc
        .solve(
            &mut s,
            &c.quad,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
            Start::Cold,
        )
        .unwrap();
    assert_eq!(r.status, SolveStatus::MaxIterations);
    assert!(SolverSettings::default()
        .with_tolerance(-1.0)
        .validate()
        .is_err());
    // A zero time budget is a status too.
    let mut s = mpc
        .solver(SolverSettings::default().with_time_budget(Some(std::time::Duration::ZERO)))
        .unwrap();
    let r = mpc
        .solve(
            &mut s,
            &c.quad,
            &[c.gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
            Start::Cold,
        )
        .unwrap();
    assert!(matches!(
        r.status,
        SolveStatus::TimeLimit | SolveStatus::Acceptable
    ));
}

/// Real-time iteration in the closed loop from the fixed start (High-MPC counting down to
/// t = 1.25 s): one exact-Hessian Newton step per 0.02 s control step, prepared on the shifted
/// plan before the state is known. With the exact Hessian even the full step passes the gate
/// (full-step Gauss–Newton RTI misses it by 0.7 m, as measured with other toolchains); a damped step (0.3) too.
#[test]
fn real_time_iteration_flies_through_the_gate() {
    use highmpc::model::{rk4_step, ContinuousModel};
    use highmpc::task::detect_crossing;
    for step in [1.0, 0.3] {
        let c = Case::fixed_start();
        let mut mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let mut solver = mpc
            .solver(SolverSettings::default().with_rti_step(step))
            .unwrap();
        let qm = mpc.config().quadrotor;
        let pend = mpc.config().pendulum;
        let (mut quad, mut gate) = (c.quad, c.gate);
        mpc.set_problem(
            &quad,
            &[gate],
            0,
            TrackDecision::of_mode(Mode::High, 1.25).weighting(mpc.config().alpha),
        );
        assert!(solver
            .solve(mpc.ocp(), Start::Cold)
            .unwrap()
            .status
            .is_success());
        let mut crossing = None;
        for i in 0..100 {
            let t_tra = (1.25 - i as f64 * 0.02).max(0.0);
            mpc.set_problem(
                &quad,
                &[gate],
                0,
                TrackDecision::of_mode(Mode::High, t_tra).weighting(mpc.config().alpha),
            );
            solver.rti_prepare(mpc.ocp()).unwrap();
            let (_, u) = solver.rti_feedback(mpc.ocp(), &quad).unwrap();
            let (lo, hi) = mpc.ocp().input_bounds();
            for j in 0..4 {
                assert!(
                    u[j] >= lo[j] && u[j] <= hi[j],
                    "RTI input outside its bounds"
                );
            }
            let nq = rk4_step(|x| qm.f(x, &u), &quad, 0.02, 4);
            let ng = pend.step(&gate, 0.02, 4);
            if crossing.is_none() {
                crossing = detect_crossing(&mpc, i as f64 * 0.02, 0.02, (&quad, &gate), (&nq, &ng));
            }
            quad = nq;
            gate = ng;
            solver.shift(0.5);
        }
        let c = crossing.expect("RTI loop never reached the gate plane");
        assert!(c.passed && c.miss < 0.1, "rti_step {step}: {c:?}");
    }
    // Feedback without preparation is an error, not a panic.
    let mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
    let mut fresh = mpc.solver(SolverSettings::default()).unwrap();
    assert!(fresh
        .rti_feedback(mpc.ocp(), &Case::fixed_start().quad)
        .is_err());
}

/// Algorithm 1's oracle retries a failed solve cold with the default settings: with an
/// iteration limit too short for the fixed start (8 against its 15), every first solve fails
/// and every sample is still scored, by the default settings' solution.
#[test]
fn reward_oracle_recovers_failed_solves_by_a_cold_default_restart() {
    use highmpc::policy::RewardOracle;
    use highmpc::task::track::TrackRewardOracle;
    use highmpc::task::RewardKind;
    let mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
    let c = Case::fixed_start();
    let short = SolverSettings::default().with_max_iterations(8);
    let oracle =
        |settings| TrackRewardOracle::new(&mpc, settings, c.quad, &[c.gate], 0, RewardKind::Paper);
    let (failing, reference) = (oracle(short), oracle(SolverSettings::default()));
    let samples = vec![vec![1.1], vec![1.25], vec![1.4]];
    let got = failing.rewards(&samples);
    let want = reference.rewards(&samples);
    assert_eq!(failing.recovered(), 3);
    assert_eq!(failing.failures(), 0);
    assert_eq!(failing.statuses().failures(), 0);
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(g.unwrap().to_bits(), w.unwrap().to_bits());
    }
}
