//! A new robot on the public API: the cart-pole example, the guess start and the controller.

#[allow(dead_code)]
#[path = "../examples/cartpole_swingup.rs"]
mod cartpole;

use cartpole::{interpolated_guess, problem, State, HORIZON};
use highmpc::control::{Controller, InputSource};
use highmpc::solver::{SolveStatus, Solver, SolverSettings, Start};
use nalgebra::SVector;

fn hanging() -> State {
    SVector::from([0.0, std::f64::consts::PI, 0.0, 0.0])
}

/// The example's contract: the AD model checks out, the guess beats the cold start's local
/// minimum, and the closed loop swings the pole up and holds it.
#[test]
fn cartpole_example_swings_up() {
    let out = cartpole::run(0).unwrap();
    assert!(out.derivative_check_jacobian_rel < 1e-8, "{out:?}");
    assert!(out.derivative_check_hessian_rel < 1e-6, "{out:?}");
    assert!(out.guess_objective < 0.5 * out.cold_objective, "{out:?}");
    assert!(out.swung_up, "{out:?}");
    assert!(out.final_theta.abs() <= 0.1, "{out:?}");
    assert_eq!(out.failures, 0, "{out:?}");
    assert_eq!(out.steps, 100);
    assert!((0.3..=2.5).contains(&out.learned_up_time), "{out:?}");
    // The search is reproducible for its seed.
    let again = cartpole::run(0).unwrap();
    assert_eq!(again.learned_up_time, out.learned_up_time);
}

/// A guess equal to the cold guess is the cold start, bit for bit: `Guess` differs from `Cold`
/// only in where the primal trajectory comes from.
#[test]
fn guess_start_from_the_cold_guess_is_the_cold_start() {
    let ocp = problem(hanging(), 1.0, 0.0);
    let mut cold = Solver::new(SolverSettings::default(), HORIZON).unwrap();
    let a = cold.solve(&ocp, Start::Cold).unwrap();
    let mut guessed = Solver::new(SolverSettings::default(), HORIZON).unwrap();
    // Solve something else first: Guess must not inherit multipliers or the barrier.
    let (gx, gu) = interpolated_guess(&hanging(), 0.5);
    guessed.set_guess(&gx, &gu);
    guessed.solve(&ocp, Start::Guess).unwrap();
    guessed.set_guess(&vec![hanging(); HORIZON + 1], ocp.input_refs());
    let b = guessed.solve(&ocp, Start::Guess).unwrap();
    assert_eq!(a.iterations, b.iterations);
    assert_eq!(a.objective.to_bits(), b.objective.to_bits());
    assert_eq!(cold.inputs(), guessed.inputs());
    // A warm start from the same guess is a different start (the warm barrier).
    let mut warm = Solver::new(SolverSettings::default(), HORIZON).unwrap();
    warm.set_guess(&vec![hanging(); HORIZON + 1], ocp.input_refs());
    let c = warm.solve(&ocp, Start::Warm).unwrap();
    assert!(c.iterations != a.iterations || c.objective != a.objective);
}

/// `Guess` without a guess falls back to the cold start; an empty guess changes nothing.
#[test]
fn guess_start_without_a_guess_is_cold() {
    let ocp = problem(hanging(), 1.0, 0.0);
    let mut cold = Solver::new(SolverSettings::default(), HORIZON).unwrap();
    let a = cold.solve(&ocp, Start::Cold).unwrap();
    let mut s = Solver::new(SolverSettings::default(), HORIZON).unwrap();
    let b = s.solve(&ocp, Start::Guess).unwrap();
    assert_eq!(a.objective.to_bits(), b.objective.to_bits());
    let mut e = Solver::new(SolverSettings::default(), HORIZON).unwrap();
    e.set_guess(&[], &[]);
    let c = e.solve(&ocp, Start::Guess).unwrap();
    assert_eq!(c.status, SolveStatus::Converged);
    assert_eq!(a.objective.to_bits(), c.objective.to_bits());
}

/// The fallbacks: a failed first solve applies the safe input; a failed later solve applies the
/// last good plan at the time elapsed since it was made.
#[test]
fn controller_falls_back_on_the_plan_then_the_safe_input() {
    let safe = SVector::from([0.25]);
    // One Newton iteration cannot solve a swing-up: the first step fails, with no plan yet.
    let one = SolverSettings::default().with_max_iterations(1);
    let mut c = Controller::new(problem(hanging(), 1.0, 0.0), one, 1.0, safe).unwrap();
    let step = c.control(&hanging());
    assert!(!step.status.is_success());
    assert_eq!((step.source, step.input), (InputSource::SafeInput, safe));
    assert_eq!((c.stats().failures, c.stats().safe_input), (1, 1));

    // A good first step, then a failing one (a NaN in the data: the solve returns an error).
    let mut c = Controller::new(
        problem(hanging(), 1.0, 0.0),
        SolverSettings::default(),
        1.0,
        safe,
    )
    .unwrap();
    let (gx, gu) = interpolated_guess(&hanging(), 0.5);
    c.set_guess(&gx, &gu);
    let first = c.control(&hanging());
    assert_eq!(first.source, InputSource::Solution);
    let plan = c.solver().inputs().to_vec();
    assert_eq!(first.input, plan[0]);
    c.ocp_mut().state_refs_mut()[3][0] = f64::NAN;
    let second = c.control(&hanging());
    assert_eq!(second.source, InputSource::PreviousPlan);
    // One control step of one interval later: the plan's second input.
    assert_eq!(second.input, plan[1]);
    let third = c.control(&hanging());
    assert_eq!(third.input, plan[2]);
    assert_eq!((c.stats().failures, c.stats().previous_plan), (2, 2));
    assert_eq!(c.stats().steps, 3);
    c.reset();
    assert_eq!(c.stats().steps, 0);
}

#[test]
fn controller_rejects_bad_settings() {
    let ocp = problem(hanging(), 1.0, 0.0);
    let e = Controller::new(
        ocp.clone(),
        SolverSettings::default(),
        0.0,
        SVector::zeros(),
    );
    assert!(e.unwrap_err().to_string().contains("shift is 0"));
    let e = Controller::new(
        ocp,
        SolverSettings::default(),
        1.0,
        SVector::from([f64::NAN]),
    );
    assert!(e.unwrap_err().to_string().contains("safe_input"));
}

/// A failed warm (here: guess) start is retried cold before any fallback: the cart-pole's guess
/// start needs about 30 iterations, the cold start stops at its stationary point in 4.
#[test]
fn controller_retries_a_failed_warm_start_cold() {
    let ten = SolverSettings::default().with_max_iterations(10);
    let mut c = Controller::new(problem(hanging(), 1.0, 0.0), ten, 0.4, SVector::zeros()).unwrap();
    let (gx, gu) = interpolated_guess(&hanging(), 0.5);
    c.set_guess(&gx, &gu);
    let step = c.control(&hanging());
    assert!(step.status.is_success(), "{step:?}");
    assert_eq!(step.source, InputSource::Solution);
    let s = *c.stats();
    assert_eq!((s.cold_retries, s.recovered, s.failures), (1, 1, 0));
    // The cold start's answer: the same as a cold solve from scratch.
    let mut cold = Solver::new(SolverSettings::default(), HORIZON).unwrap();
    cold.solve(&problem(hanging(), 1.0, 0.0), Start::Cold)
        .unwrap();
    assert_eq!(step.input, cold.inputs()[0]);
}
