//! Sensitivities of the MPC solution against independent oracles: central differences of
//! re-solves at a tight tolerance, the adjoint against the forward mode, and `dJ*/dp` against
//! the envelope theorem.

use highmpc::model::{DiscreteModel, StepDerivatives};
use highmpc::solver::{
    Adjoint, ProblemDerivative, SensitivityError, SolutionDerivative, Solver, SolverSettings, Start,
};
use highmpc::task::{
    Case, GateState, Mode, MpcConfig, MpcParameter, MpcSensitivityError, StartDistribution, State,
    TrackDecision, TrackMpc,
};
use nalgebra::SVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const TIGHT: f64 = 1e-10;

fn settings() -> SolverSettings {
    SolverSettings::default()
        .with_tolerance(TIGHT)
        .with_acceptable_tolerance(TIGHT)
        .with_max_iterations(300)
}

/// A problem and its converged solver.
struct Solved {
    mpc: TrackMpc,
    solver: Solver<10, 4>,
    quad: State,
    gate: GateState,
    decision: TrackDecision,
    alpha: f64,
}

fn solve(quad: State, gate: GateState, decision: TrackDecision) -> Option<Solved> {
    let mut mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
    let mut solver = mpc.solver(settings()).unwrap();
    let report = mpc
        .solve(
            &mut solver,
            &quad,
            &[gate],
            0,
            decision.weighting(mpc.config().alpha),
            Start::Cold,
        )
        .unwrap();
    let alpha = mpc.config().alpha;
    (report.status == highmpc::solver::SolveStatus::Converged).then_some(Solved {
        mpc,
        solver,
        quad,
        gate,
        decision,
        alpha,
    })
}

/// The problem with `parameter` moved by `h`.
fn perturbed(
    s: &Solved,
    parameter: MpcParameter,
    h: f64,
) -> (State, GateState, TrackDecision, f64, MpcConfig) {
    let (mut quad, mut gate, mut decision, mut alpha, mut cfg) =
        (s.quad, s.gate, s.decision, s.alpha, s.mpc.config().clone());
    match parameter {
        MpcParameter::TraversalTime(0) => {
            if let Some(t) = decision.traversal_time() {
                decision = TrackDecision::high(&[t + h]);
            }
        }
        MpcParameter::Alpha => {
            if decision.traversal_time().is_some() {
                alpha += h;
            }
        }
        MpcParameter::InitialState(i) => quad[i] += h,
        MpcParameter::GateAngle(0) => gate[0] += h,
        MpcParameter::GateRate(0) => gate[1] += h,
        MpcParameter::TrackWeight(i) => cfg.q_track[i] += h,
        MpcParameter::GoalWeight(i) => cfg.q_goal[i] += h,
        MpcParameter::InputWeight(i) => cfg.q_input[i] += h,
        other => panic!("{other:?} is not a parameter of the one-gate track"),
    }
    (quad, gate, decision, alpha, cfg)
}

/// The re-solve of the perturbed problem, warm from the nominal solution (same local minimum):
/// (objective, states, inputs).
fn resolve(s: &Solved, parameter: MpcParameter, h: f64) -> (f64, Vec<State>, Vec<SVector<f64, 4>>) {
    let (quad, gate, decision, alpha, cfg) = perturbed(s, parameter, h);
    let mut mpc = TrackMpc::single_gate(&cfg).unwrap();
    let mut solver = mpc.solver(settings()).unwrap();
    solver.set_iterate(&s.solver.iterate().unwrap());
    let r = mpc
        .solve(
            &mut solver,
            &quad,
            &[gate],
            0,
            decision.weighting(alpha),
            Start::Warm,
        )
        .unwrap();
    assert_eq!(
        r.status,
        highmpc::solver::SolveStatus::Converged,
        "{parameter:?} {h}"
    );
    (
        r.objective,
        solver.states().to_vec(),
        solver.inputs().to_vec(),
    )
}

/// Inputs within `1e-6` of a bound.
fn at_bounds(cfg: &MpcConfig, u: &[SVector<f64, 4>]) -> Vec<bool> {
    u.iter()
        .flat_map(|u| (0..4).map(move |i| (u[i], i)))
        .map(|(v, i)| v - cfg.input_lower[i] < 1e-6 || cfg.input_upper[i] - v < 1e-6)
        .collect()
}

fn max_abs<const N: usize>(v: &[SVector<f64, N>]) -> f64 {
    v.iter().map(|x| x.amax()).fold(0.0, f64::max)
}

fn max_diff<const N: usize>(a: &[SVector<f64, N>], b: &[SVector<f64, N>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).amax())
        .fold(0.0, f64::max)
}

/// Every parameter's forward derivative against central differences (step `h` relative to
/// the parameter's scale); returns the number compared (skipped: the active set changed).
fn check_against_differences(s: &mut Solved, parameters: &[MpcParameter], tol: f64) -> usize {
    let (_, derivatives) = s
        .mpc
        .sensitivities(&mut s.solver, s.decision.weighting(s.alpha), parameters)
        .unwrap();
    let cfg = s.mpc.config().clone();
    let nominal = at_bounds(&cfg, s.solver.inputs());
    let mut compared = 0;
    for (&p, d) in parameters.iter().zip(&derivatives) {
        // Steps small against the parameter's own size (q_input is 0.1, q_track 100).
        let h = match p {
            MpcParameter::TrackWeight(_) | MpcParameter::GoalWeight(_) => 1e-3,
            MpcParameter::InputWeight(_) => 1e-6,
            _ => 1e-4,
        };
        let (jp, xp, up) = resolve(s, p, h);
        let (jm, xm, um) = resolve(s, p, -h);
        if at_bounds(&cfg, &up) != nominal || at_bounds(&cfg, &um) != nominal {
            continue;
        }
        compared += 1;
        let fd = |a: &[SVector<f64, 4>], b: &[SVector<f64, 4>]| -> Vec<SVector<f64, 4>> {
            a.iter().zip(b).map(|(a, b)| (a - b) / (2.0 * h)).collect()
        };
        let du = fd(&up, &um);
        let dx: Vec<State> = xp
            .iter()
            .zip(&xm)
            .map(|(a, b)| (a - b) / (2.0 * h))
            .collect();
        let dj = (jp - jm) / (2.0 * h);
        let scale_u = max_abs(&d.inputs).max(1e-6);
        let scale_x = max_abs(&d.states).max(1e-6);
        let eu = max_diff(&du, &d.inputs) / scale_u;
        let ex = max_diff(&dx, &d.states) / scale_x;
        let ej = (dj - d.objective).abs() / d.objective.abs().max(1e-6);
        assert!(
            eu < tol && ex < tol && ej < tol,
            "{p:?}: relative errors u {eu:.2e} x {ex:.2e} J {ej:.2e} (dJ {} vs {dj})",
            d.objective
        );
    }
    compared
}

fn high_parameters() -> Vec<MpcParameter> {
    let mut p = vec![
        MpcParameter::TraversalTime(0),
        MpcParameter::Alpha,
        MpcParameter::GateAngle(0),
        MpcParameter::GateRate(0),
        MpcParameter::TrackWeight(1),
        MpcParameter::GoalWeight(0),
        MpcParameter::InputWeight(0),
    ];
    p.extend((0..10).map(MpcParameter::InitialState));
    p
}

#[test]
fn fixed_start_sensitivities_match_central_differences() {
    let case = Case::fixed_start();
    let weighting = TrackDecision::of_mode(Mode::High, case.t_tra);
    let mut s = solve(case.quad, case.gate, weighting).expect("fixed start converges");
    let params = high_parameters();
    let compared = check_against_differences(&mut s, &params, 1e-5);
    assert!(compared >= params.len() - 2, "only {compared} compared");
}

#[test]
fn random_start_sensitivities_match_central_differences_in_both_modes() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let starts = StartDistribution::default();
    let (mut compared, mut solved) = (0, 0);
    for i in 0..6 {
        let (quad, gate) = starts.sample(&mut rng);
        let (weighting, params) = if i % 2 == 0 {
            (
                TrackDecision::of_mode(Mode::High, 0.8 + 0.1 * i as f64),
                high_parameters(),
            )
        } else {
            let mut p = vec![MpcParameter::GateAngle(0), MpcParameter::GateRate(0)];
            p.extend([0, 1, 2, 7].map(MpcParameter::InitialState));
            (TrackDecision::Standard, p)
        };
        let Some(mut s) = solve(quad, gate, weighting) else {
            continue;
        };
        solved += 1;
        compared += check_against_differences(&mut s, &params, 1e-5);
    }
    assert!(
        solved >= 4 && compared >= 20,
        "{solved} solved, {compared} compared"
    );
}

/// The directions of every parameter of the fixed start.
fn directions(s: &Solved, params: &[MpcParameter]) -> Vec<ProblemDerivative<10, 4>> {
    params
        .iter()
        .map(|&p| {
            let mut dp = ProblemDerivative::zeros(50);
            s.mpc
                .problem_derivative(p, s.decision.weighting(s.alpha), &mut dp)
                .unwrap();
            dp
        })
        .collect()
}

#[test]
fn adjoint_equals_forward_mode_and_objective_obeys_the_envelope_theorem() {
    let case = Case::fixed_start();
    let weighting = TrackDecision::of_mode(Mode::High, case.t_tra);
    let mut s = solve(case.quad, case.gate, weighting).unwrap();
    let params = high_parameters();
    let dps = directions(&s, &params);
    // g(x, u) = Σ a_k·x_k + b_k·u_k with fixed pseudo-random weights.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    use rand::Rng;
    let gx: Vec<State> = (0..=50)
        .map(|_| State::from_fn(|_, _| rng.random_range(-1.0..1.0)))
        .collect();
    let gu: Vec<SVector<f64, 4>> = (0..50)
        .map(|_| SVector::from_fn(|_, _| rng.random_range(-1.0..1.0)))
        .collect();
    let ocp = s.mpc.ocp().clone();
    let mut adjoint = Adjoint::zeros(50);
    s.solver.adjoint(&ocp, &gx, &gu, &mut adjoint).unwrap();
    let mut d = SolutionDerivative::zeros(50);
    let x_sol = s.solver.states().to_vec();
    let u_sol = s.solver.inputs().to_vec();
    let lam = s.solver.multipliers().to_vec();
    let mut der = StepDerivatives::default();
    ocp.model().linearize(&x_sol[0], &u_sol[0], &mut der);
    for (p, dp) in params.iter().zip(&dps) {
        s.solver.solution_derivative(&ocp, dp, &mut d).unwrap();
        let forward: f64 = (0..=50).map(|k| gx[k].dot(&d.states[k])).sum::<f64>()
            + (0..50).map(|k| gu[k].dot(&d.inputs[k])).sum::<f64>();
        let reverse = s.solver.adjoint_derivative(&ocp, &adjoint, dp).unwrap();
        assert!(
            (forward - reverse).abs() <= 1e-10 * forward.abs().max(1.0),
            "{p:?}: forward {forward} adjoint {reverse}"
        );
        // Envelope theorem: dJ*/dp = ∂L/∂p = the objective's direct dependence on the data
        // plus λ_1ᵀ A_0 dx_init (the dynamics of the first interval).
        let mut direct = lam[1].dot(&(der.a * dp.initial_state));
        for k in 0..50 {
            let e = u_sol[k] - ocp.input_refs()[k];
            direct += e.component_mul(&e).dot(&dp.input_weights[k])
                - 2.0
                    * ocp.input_weights()[k]
                        .component_mul(&e)
                        .dot(&dp.input_refs[k]);
            let e = x_sol[k + 1] - ocp.state_refs()[k + 1];
            direct += e.component_mul(&e).dot(&dp.state_weights[k + 1])
                - 2.0
                    * ocp.state_weights()[k + 1]
                        .component_mul(&e)
                        .dot(&dp.state_refs[k + 1]);
        }
        assert!(
            (direct - d.objective).abs() <= 1e-8 * d.objective.abs().max(1.0),
            "{p:?}: envelope {direct} forward {}",
            d.objective
        );
    }
}

#[test]
fn no_number_without_a_converged_solution() {
    let case = Case::fixed_start();
    let mut mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
    let decision = TrackDecision::of_mode(Mode::High, case.t_tra);
    let alpha = mpc.config().alpha;
    let mut solver = mpc
        .solver(SolverSettings::default().with_max_iterations(3))
        .unwrap();
    let r = mpc
        .solve(
            &mut solver,
            &case.quad,
            &[case.gate],
            0,
            decision.weighting(alpha),
            Start::Cold,
        )
        .unwrap();
    assert!(!r.status.is_success());
    let err = mpc
        .sensitivities(
            &mut solver,
            decision.weighting(alpha),
            &[MpcParameter::TraversalTime(0)],
        )
        .unwrap_err();
    assert_eq!(
        err,
        MpcSensitivityError::Solver(SensitivityError::NotConverged)
    );
    // Converged, then shifted: the iterate is no longer the solution.
    let mut solver = mpc.solver(SolverSettings::default()).unwrap();
    mpc.solve(
        &mut solver,
        &case.quad,
        &[case.gate],
        0,
        decision.weighting(alpha),
        Start::Cold,
    )
    .unwrap();
    assert!(mpc
        .sensitivities(
            &mut solver,
            decision.weighting(alpha),
            &[MpcParameter::Alpha]
        )
        .is_ok());
    solver.shift(1.0);
    assert!(mpc
        .sensitivities(
            &mut solver,
            decision.weighting(alpha),
            &[MpcParameter::Alpha]
        )
        .is_err());
    // t_tra is not a parameter of standard MPC.
    let mut solver = mpc.solver(SolverSettings::default()).unwrap();
    mpc.solve(
        &mut solver,
        &case.quad,
        &[case.gate],
        0,
        TrackDecision::Standard.weighting(alpha),
        Start::Cold,
    )
    .unwrap();
    let err = mpc
        .sensitivities(
            &mut solver,
            TrackDecision::Standard.weighting(alpha),
            &[MpcParameter::TraversalTime(0)],
        )
        .unwrap_err();
    assert!(
        matches!(err, MpcSensitivityError::NotAParameter(_)),
        "{err}"
    );
}

fn highmpc_json(args: &[&str]) -> serde_json::Value {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_highmpc"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn solve_prints_the_sensitivities_in_the_documented_shapes() {
    let j = highmpc_json(&[
        "solve",
        "--sensitivity",
        "t_tra",
        "--sensitivity",
        "x0",
        "--sensitivity",
        "gate",
        "--json",
    ]);
    let s = &j["sensitivity"];
    assert!(s["t_tra"]["objective"].is_f64());
    assert_eq!(s["t_tra"]["u0"].as_array().unwrap().len(), 4);
    assert_eq!(s["t_tra"]["x"].as_array().unwrap().len(), 51);
    assert_eq!(s["t_tra"]["x"][7].as_array().unwrap().len(), 10);
    assert_eq!(s["t_tra"]["u"].as_array().unwrap().len(), 50);
    assert_eq!(s["x0"]["objective"].as_array().unwrap().len(), 10);
    assert_eq!(s["x0"]["u0"].as_array().unwrap().len(), 4);
    assert_eq!(s["x0"]["u0"][0].as_array().unwrap().len(), 10);
    assert_eq!(s["x0"]["x"][3][9].as_array().unwrap().len(), 10);
    assert_eq!(s["gate"]["u"][0][0].as_array().unwrap().len(), 2);
    // dx_0/dx0 is the identity.
    assert_eq!(s["x0"]["x"][0][4][4], 1.0);
    assert_eq!(s["x0"]["x"][0][4][3], 0.0);
    // The library's value.
    let case = Case::fixed_start();
    let mut mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
    let mut solver = mpc.solver(SolverSettings::default()).unwrap();
    let w = TrackDecision::of_mode(Mode::High, case.t_tra);
    let alpha = mpc.config().alpha;
    mpc.solve(
        &mut solver,
        &case.quad,
        &[case.gate],
        0,
        w.weighting(alpha),
        Start::Cold,
    )
    .unwrap();
    let (_, d) = mpc
        .sensitivities(
            &mut solver,
            w.weighting(alpha),
            &[MpcParameter::TraversalTime(0)],
        )
        .unwrap();
    assert_eq!(s["t_tra"]["objective"].as_f64().unwrap(), d[0].objective);
    // Standard MPC has no t_tra: an input error.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_highmpc"))
        .args(["solve", "--case", "-", "--sensitivity", "alpha"])
        .stdin(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .and_then(|mut c| {
            use std::io::Write;
            c.stdin.take().unwrap().write_all(
                br#"{"quad": [-1, 0, 2, 1, 0, 0, 0, 0, 0, 0], "gate": [1.5, 0], "t_tra": 1.0, "mode": "standard"}"#,
            )?;
            c.wait_with_output()
        })
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("High-MPC only"));
}

#[test]
fn gradient_search_matches_algorithm_1_with_a_tenth_of_the_solves() {
    let wml = highmpc_json(&["search", "--json"]);
    let grad = highmpc_json(&["search", "--method", "gradient", "--json"]);
    assert_eq!(
        (wml["method"].as_str(), grad["method"].as_str()),
        (Some("wml"), Some("gradient"))
    );
    let (tw, tg) = (
        wml["t_tra"].as_f64().unwrap(),
        grad["t_tra"].as_f64().unwrap(),
    );
    assert!((tw - tg).abs() <= 0.01, "wml {tw} gradient {tg}");
    let solves = grad["distinct_solves"].as_u64().unwrap();
    assert!(solves <= 20 && solves * 10 <= wml["distinct_solves"].as_u64().unwrap());
    let err = |j: &serde_json::Value| j["traversal"]["high"]["yz_error_m"].as_f64().unwrap();
    assert!(
        err(&grad) <= err(&wml) + 0.002,
        "{} vs {}",
        err(&grad),
        err(&wml)
    );
    for key in [
        "solves",
        "newton_iterations",
        "wall_ms",
        "evaluations",
        "stop",
    ] {
        assert!(!grad[key].is_null(), "{key}");
    }
}

#[test]
fn smoothed_sensitivities_at_a_final_barrier_parameter_match_differences_everywhere() {
    // At μ = 1e-3 the barrier problem's solution is smooth in the data: central differences of
    // re-solves agree with the sensitivities even where inputs sit near their bounds.
    let smoothed = settings().with_final_barrier(Some(1e-3));
    let case = Case::fixed_start();
    let mut mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
    let mut solver = mpc.solver(smoothed.clone()).unwrap();
    let cfg = MpcConfig::default();
    let w = |t: f64| TrackDecision::of_mode(Mode::High, t);
    let r = mpc
        .solve(
            &mut solver,
            &case.quad,
            &[case.gate],
            0,
            w(1.25).weighting(cfg.alpha),
            Start::Cold,
        )
        .unwrap();
    assert_eq!(r.status, highmpc::solver::SolveStatus::Converged);
    // Complementarity measured against mu: the barrier problem is solved.
    assert!(r.kkt.complementarity < 1e-8, "{:?}", r.kkt);
    let (info, d) = mpc
        .sensitivities(
            &mut solver,
            w(1.25).weighting(cfg.alpha),
            &[MpcParameter::TraversalTime(0)],
        )
        .unwrap();
    assert_eq!(info.barrier, 1e-3);
    let h = 1e-5;
    let resolve = |t: f64| {
        let mut m = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let mut s = m.solver(smoothed.clone()).unwrap();
        s.set_iterate(&solver.iterate().unwrap());
        let w = TrackDecision::of_mode(Mode::High, t);
        let alpha = m.config().alpha;
        m.solve(
            &mut s,
            &case.quad,
            &[case.gate],
            0,
            w.weighting(alpha),
            Start::Warm,
        )
        .unwrap();
        s.inputs().to_vec()
    };
    let (up, um) = (resolve(1.25 + h), resolve(1.25 - h));
    let fd: Vec<SVector<f64, 4>> = up
        .iter()
        .zip(&um)
        .map(|(a, b)| (a - b) / (2.0 * h))
        .collect();
    let err = max_diff(&fd, &d[0].inputs) / max_abs(&d[0].inputs);
    assert!(err < 1e-5, "relative error {err:.2e}");
    // The default (μ → tolerance / 10) is a different, sharper derivative.
    let (_, sharp) = {
        let mut s = mpc.solver(settings()).unwrap();
        mpc.solve(
            &mut s,
            &case.quad,
            &[case.gate],
            0,
            w(1.25).weighting(cfg.alpha),
            Start::Cold,
        )
        .unwrap();
        mpc.sensitivities(
            &mut s,
            w(1.25).weighting(cfg.alpha),
            &[MpcParameter::TraversalTime(0)],
        )
        .unwrap()
    };
    assert!(max_diff(&sharp[0].inputs, &d[0].inputs) > 1e-3);
}

/// `solve --track mg2 --sensitivity t_tra --sensitivity gate`: one column per gate ahead (two
/// per gate for its state), and `dJ*/dt_i` is the slope of the objective of re-solves at
/// shifted traversal times.
#[test]
fn solve_on_a_track_prints_one_column_per_gate_ahead() {
    let solve = |times: &str, extra: &[&str]| {
        let mut args = vec!["solve", "--track", "mg2", "--json", "--t-tra", times];
        args.extend_from_slice(extra);
        highmpc_json(&args)
    };
    let j = solve(
        "1.25,2.9",
        &["--sensitivity", "t_tra", "--sensitivity", "gate"],
    );
    assert_eq!(j["track"], "mg2");
    assert_eq!(j["traversal_times"], serde_json::json!([1.25, 2.9]));
    let dt = j["sensitivity"]["t_tra"]["objective"].as_array().unwrap();
    assert_eq!(dt.len(), 2);
    assert_eq!(
        j["sensitivity"]["gate"]["objective"]
            .as_array()
            .unwrap()
            .len(),
        4
    );
    assert_eq!(
        j["sensitivity"]["gate"]["u0"][0].as_array().unwrap().len(),
        4
    );
    let h = 1e-4;
    for (i, times) in [
        (format!("{},2.9", 1.25 + h), format!("{},2.9", 1.25 - h)),
        (format!("1.25,{}", 2.9 + h), format!("1.25,{}", 2.9 - h)),
    ]
    .iter()
    .enumerate()
    {
        let objective = |t: &str| solve(t, &[])["objective"].as_f64().unwrap();
        let fd = (objective(&times.0) - objective(&times.1)) / (2.0 * h);
        let d = dt[i].as_f64().unwrap();
        assert!(
            (fd - d).abs() < 1e-3 * d.abs().max(1.0),
            "dJ*/dt_{i}: {d} against the differences' {fd}"
        );
    }
    // A wrong number of times is refused, naming the option.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_highmpc"))
        .args(["solve", "--track", "mg2", "--t-tra", "1.0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--t-tra"));
}
