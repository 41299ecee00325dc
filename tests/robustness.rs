//! Robustness: random inputs never panic, and whatever is returned keeps its documented promises.
//!
//! * The gate MPC from random quadrotor and gate states and random traversal times, in both
//!   modes: `solve` returns `Ok` with some status, the trajectory is finite, and a `Converged`
//!   report satisfies the KKT bounds its tolerance implies (with the inputs inside their bounds).
//! * Random solver settings: `validate` agrees with the documented ranges field by field and
//!   `Solver::new` refuses exactly what `validate` refuses; random *valid* settings solve.
//! * The readers (`Case::parse`, `Dataset::read_npz`, `MlpPolicy::load`) on random text or
//!   bytes, on every truncation of a valid file and on corrupted valid files: errors, no panic;
//!   `Config::from_toml_str` on a corrupted or truncated default configuration.
//! * The fuzz targets' bodies (`fuzz/src/lib.rs`, included below) on a few inputs, so they are
//!   compiled and run on stable by `cargo test`.
//!
//! The proptest seed is fixed (so CI is deterministic) unless `PROPTEST_RNG_SEED` is set, and
//! case counts are kept small (`PROPTEST_CASES` overrides them); no assertion is about time.

use highmpc::learn::{
    train, Dataset, MlpPolicy, Sample, SampleOrigin, TrainSettings, OBS_DIM, SINGLE_TRACK,
};
use highmpc::solver::{SolveError, SolveReport, SolveStatus, Solver, SolverSettings, Start};
use highmpc::task::{Case, GateState, Mode, MpcConfig, State, TrackDecision, TrackMpc};
use proptest::prelude::*;
use proptest::test_runner::{Config as ProptestConfig, RngSeed};
use std::f64::consts::PI;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;
use std::time::Duration;

#[path = "../fuzz/src/lib.rs"]
mod fuzz_bodies;

/// `cases` cases (unless `PROPTEST_CASES` is set), a fixed seed (unless `PROPTEST_RNG_SEED` is
/// set), and no regression files written next to the sources.
fn config(cases: u32) -> ProptestConfig {
    let mut c = ProptestConfig::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = cases;
    }
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        c.rng_seed = RngSeed::Fixed(20_200_713);
    }
    c.failure_persistence = None;
    c
}

/// A fresh temporary file path for one test (unique per process and call).
fn scratch_path(tag: &str, ext: &str) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    std::env::temp_dir().join(format!(
        "highmpc-robustness-{tag}-{}-{}.{ext}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ))
}

// ---------------------------------------------------------------------------------------------
// The MPC from random states.
// ---------------------------------------------------------------------------------------------

/// Positions within a few metres of the gate, any non-zero quaternion (normalised), velocities
/// within ±3 m/s.
fn quad_state() -> impl Strategy<Value = State> {
    (
        (-4.0..4.0f64, -4.0..4.0f64, -1.0..5.0f64),
        prop::array::uniform4(-1.0..1.0f64).prop_filter("a non-zero quaternion", |q| {
            q.iter().map(|v| v * v).sum::<f64>() > 1e-6
        }),
        prop::array::uniform3(-3.0..3.0f64),
    )
        .prop_map(|((px, py, pz), q, v)| {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            State::from([
                px,
                py,
                pz,
                q[0] / n,
                q[1] / n,
                q[2] / n,
                q[3] / n,
                v[0],
                v[1],
                v[2],
            ])
        })
}

fn all_finite<const N: usize>(v: &[nalgebra::SVector<f64, N>]) -> bool {
    v.iter().all(|x| x.iter().all(|e| e.is_finite()))
}

/// What every report and iterate must satisfy, whatever the status.
fn check_any_status(
    mpc: &TrackMpc,
    solver: &Solver<10, 4>,
    quad: &State,
    report: &SolveReport,
) -> Result<(), TestCaseError> {
    let h = mpc.config().horizon;
    let settings = solver.settings();
    prop_assert_eq!(solver.states().len(), h + 1);
    prop_assert_eq!(solver.inputs().len(), h);
    prop_assert!(
        all_finite(solver.states()),
        "non-finite states ({:?})",
        report.status
    );
    prop_assert!(
        all_finite(solver.inputs()),
        "non-finite inputs ({:?})",
        report.status
    );
    prop_assert!(
        report.objective.is_finite(),
        "objective {}",
        report.objective
    );
    prop_assert_eq!(&solver.states()[0], quad, "x_0 must be the initial state");
    prop_assert!(report.iterations <= settings.max_iterations);
    if report.status.is_success() {
        prop_assert!(report.kkt.scaled_error <= settings.acceptable_tolerance);
    }
    Ok(())
}

/// The KKT bounds a `Converged` report implies.
///
/// The solver stops when `max(stat / s_d, defects, compl / s_c) <= tol` (IPOPT's scaled error),
/// so the exact, tolerance-consistent bounds are
/// * `defects <= tol` (= 1e-6 by default): the dynamics hold to 1e-6 in the ∞-norm;
/// * `stationarity <= tol · s_d` with `s_d = max(100, mean |multiplier|) / 100`, recomputed here
///   from the multipliers the solver returns (dynamics λ_1..λ_H and the input-bound z; the gate
///   MPC has no state bounds): the gradient of the Lagrangian is small *relative to the size of
///   the multipliers*, i.e. to the sensitivity of J to the constraints;
/// * `complementarity <= tol · s_c` with `s_c = max(100, mean z) / 100`.
///
/// On top, a bound relative to the objective: `stationarity <= tol · max(1, J)`. The multipliers
/// are sensitivities of the optimal cost; every cost gradient is `2 W e` with `W e² <= J`, so
/// they grow like `√(W J)`, and `s_d <= max(1, J)` in practice — measured on 647 converged solves
/// from this distribution of random starts, `stationarity / max(1, J)` was at most 3e-9, against
/// the 1e-6 asserted here (a 300× margin that still fails a solver that stops at a large
/// gradient).
fn check_converged(
    mpc: &TrackMpc,
    solver: &mut Solver<10, 4>,
    report: &SolveReport,
) -> Result<(), TestCaseError> {
    let tol = solver.settings().tolerance;
    let h = mpc.config().horizon;
    let kkt = &report.kkt;
    prop_assert!(kkt.scaled_error <= tol, "scaled error {}", kkt.scaled_error);
    prop_assert!(kkt.defects <= tol, "defects {:e}", kkt.defects);

    let (lo, hi) = mpc.ocp().input_bounds();
    let (lo, hi) = (*lo, *hi);
    let n_bounds = (lo.iter().chain(hi.iter()).filter(|b| b.is_finite()).count() * h) as f64;
    let lam_sum: f64 = (1..=h).map(|k| solver.multipliers()[k].abs().sum()).sum();
    let mut z_sum = 0.0;
    for (k, u) in solver.inputs().iter().enumerate() {
        let (zl, zu) = solver.input_bound_multipliers(k);
        prop_assert!(zl.iter().chain(zu.iter()).all(|z| *z >= 0.0), "negative z");
        z_sum += zl.sum() + zu.sum();
        for i in 0..4 {
            prop_assert!(
                u[i] >= lo[i] && u[i] <= hi[i],
                "input {k}[{i}] = {} outside [{}, {}]",
                u[i],
                lo[i],
                hi[i]
            );
        }
    }
    let s_d = 100f64.max((lam_sum + z_sum) / ((h * 10) as f64 + n_bounds)) / 100.0;
    let s_c = 100f64.max(z_sum / n_bounds) / 100.0;
    let slack = 1.0 + 1e-9;
    prop_assert!(
        kkt.stationarity <= tol * s_d * slack,
        "stationarity {:e} > tol · s_d = {:e}",
        kkt.stationarity,
        tol * s_d
    );
    prop_assert!(
        kkt.complementarity <= tol * s_c * slack,
        "complementarity {:e} > tol · s_c = {:e}",
        kkt.complementarity,
        tol * s_c
    );
    prop_assert!(
        kkt.stationarity <= tol * report.objective.max(1.0),
        "stationarity {:e} is not small against J = {}",
        kkt.stationarity,
        report.objective
    );
    // The report describes the iterate the solver holds.
    let again = solver.kkt_residuals(mpc.ocp());
    prop_assert!(
        (again.scaled_error - kkt.scaled_error).abs() <= 1e-9 * kkt.scaled_error.max(1e-12),
        "report {:?} vs recomputed {:?}",
        kkt,
        again
    );
    Ok(())
}

proptest! {
    #![proptest_config(config(40))]

    #[test]
    fn mpc_from_random_states_never_panics(
        quad in quad_state(),
        theta in -PI..PI,
        theta_dot in -2.0..2.0f64,
        t_tra in 0.0..=4.0f64,
    ) {
        let gate = GateState::new(theta, theta_dot);
        let mut mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let mut solver = mpc.solver(SolverSettings::default()).unwrap();
        for mode in [Mode::High, Mode::Standard] {
            let report = mpc.solve(&mut solver, &quad, &[gate], 0, TrackDecision::of_mode(mode, t_tra).weighting(mpc.config().alpha), Start::Cold);
            let report = match report {
                Ok(r) => r,
                Err(e) => return Err(TestCaseError::fail(format!("{mode:?}: solve failed: {e}"))),
            };
            check_any_status(&mpc, &solver, &quad, &report)?;
            if report.status == SolveStatus::Converged {
                check_converged(&mpc, &mut solver, &report)?;
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Solver settings.
// ---------------------------------------------------------------------------------------------

/// A float that is mostly `default`, else anything from the awkward corners of f64.
fn wild(default: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        30 => Just(default),
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1.0),
        1 => Just(0.5),
        1 => Just(2.0),
        2 => -10.0..10.0f64,
        2 => (-300i32..300).prop_map(|e| 10f64.powi(e)),
        1 => any::<f64>(),
    ]
}

fn wild_count(default: usize) -> impl Strategy<Value = usize> {
    prop_oneof![
        20 => Just(default),
        2 => Just(0usize),
        2 => 1..1000usize,
        1 => Just(usize::MAX)
    ]
}

/// Random settings, valid or not: each field keeps its default with probability about 70 %, so
/// most draws have one or a few fields changed (each check of `validate` is met on its own).
fn any_settings() -> impl Strategy<Value = SolverSettings> {
    let d = SolverSettings::default();
    (
        (
            wild(d.tolerance),
            wild(d.acceptable_tolerance),
            wild_count(d.max_iterations),
            prop::option::of(0u64..10_000),
            wild(d.mu_init),
            wild(d.mu_init_warm),
            wild(d.kappa_epsilon),
            wild(d.kappa_mu),
        ),
        (
            wild(d.theta_mu),
            wild(d.tau_min),
            wild(d.armijo),
            wild_count(d.max_backtracks),
            wild(d.regularization_init),
            wild(d.regularization_max),
            any::<bool>(),
            wild(d.rti_mu),
        ),
        (
            wild(d.rti_step),
            any::<bool>(),
            wild(d.corrector_threshold),
            proptest::option::of(wild(1e-3)),
        ),
    )
        .prop_map(|(a, b, c)| SolverSettings {
            tolerance: a.0,
            acceptable_tolerance: a.1,
            max_iterations: a.2,
            time_budget: a.3.map(Duration::from_micros),
            mu_init: a.4,
            mu_init_warm: a.5,
            kappa_epsilon: a.6,
            kappa_mu: a.7,
            theta_mu: b.0,
            tau_min: b.1,
            armijo: b.2,
            max_backtracks: b.3,
            regularization_init: b.4,
            regularization_max: b.5,
            second_order_correction: b.6,
            rti_mu: b.7,
            rti_step: c.0,
            corrector: c.1,
            corrector_threshold: c.2,
            final_barrier: c.3,
            verbose: false,
        })
}

/// The fields outside their documented ranges (the ranges `validate`'s messages state),
/// written independently of `validate`.
fn invalid_fields(s: &SolverSettings) -> Vec<&'static str> {
    let pos = |v: f64| v.is_finite() && v > 0.0;
    let open = |v: f64, lo: f64, hi: f64| v > lo && v < hi;
    let checks = [
        ("tolerance", pos(s.tolerance)),
        (
            "acceptable_tolerance",
            pos(s.acceptable_tolerance) && s.acceptable_tolerance >= s.tolerance,
        ),
        (
            "max_iterations",
            (1..=1_000_000).contains(&s.max_iterations),
        ),
        ("mu_init", pos(s.mu_init)),
        ("mu_init_warm", pos(s.mu_init_warm)),
        ("kappa_epsilon", pos(s.kappa_epsilon)),
        ("kappa_mu", open(s.kappa_mu, 0.0, 1.0)),
        ("theta_mu", open(s.theta_mu, 1.0, 2.0)),
        ("tau_min", open(s.tau_min, 0.0, 1.0)),
        ("armijo", open(s.armijo, 0.0, 0.5)),
        ("max_backtracks", (1..=1_000).contains(&s.max_backtracks)),
        ("regularization_init", pos(s.regularization_init)),
        (
            "regularization_max",
            pos(s.regularization_max) && s.regularization_max > s.regularization_init,
        ),
        ("rti_mu", pos(s.rti_mu)),
        ("rti_step", s.rti_step > 0.0 && s.rti_step <= 1.0),
        ("corrector_threshold", pos(s.corrector_threshold)),
        ("final_barrier", s.final_barrier.is_none_or(pos)),
    ];
    checks
        .iter()
        .filter(|(_, ok)| !ok)
        .map(|(name, _)| *name)
        .collect()
}

/// Log-uniform in `[10^lo, 10^hi)`.
fn log_uniform(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    (lo..hi).prop_map(|e| 10f64.powf(e))
}

/// Random settings inside the documented ranges, with small iteration limits so a solve stays
/// short whatever the other values do.
fn valid_settings() -> impl Strategy<Value = SolverSettings> {
    (
        (
            log_uniform(-12.0, -2.0),
            log_uniform(0.0, 6.0),
            1..40usize,
            prop::option::of(0u64..20_000),
            log_uniform(-6.0, 3.0),
            log_uniform(-9.0, 0.0),
            log_uniform(-2.0, 3.0),
            0.01..0.99f64,
        ),
        (
            1.01..1.99f64,
            0.5..0.999f64,
            1e-6..0.49f64,
            1..60usize,
            log_uniform(-10.0, 0.0),
            log_uniform(0.1, 14.0),
            any::<bool>(),
            log_uniform(-8.0, 0.0),
        ),
        (
            0.01..=1.0f64,
            any::<bool>(),
            log_uniform(-8.0, 2.0),
            proptest::option::of(log_uniform(-6.0, -2.0)),
        ),
    )
        .prop_map(|(a, b, c)| SolverSettings {
            tolerance: a.0,
            acceptable_tolerance: a.0 * a.1,
            max_iterations: a.2,
            time_budget: a.3.map(Duration::from_micros),
            mu_init: a.4,
            mu_init_warm: a.5,
            kappa_epsilon: a.6,
            kappa_mu: a.7,
            theta_mu: b.0,
            tau_min: b.1,
            armijo: b.2,
            max_backtracks: b.3,
            regularization_init: b.4,
            regularization_max: b.4 * b.5,
            second_order_correction: b.6,
            rti_mu: b.7,
            rti_step: c.0,
            corrector: c.1,
            corrector_threshold: c.2,
            final_barrier: c.3,
            verbose: false,
        })
}

proptest! {
    #![proptest_config(config(512))]

    #[test]
    fn settings_validation_matches_the_documented_ranges(
        s in prop_oneof![any_settings(), valid_settings()],
    ) {
        let invalid = invalid_fields(&s);
        let validated = s.validate();
        match &validated {
            Ok(()) => prop_assert!(invalid.is_empty(), "accepted with {:?} out of range", invalid),
            Err(e) => prop_assert!(
                invalid.contains(&e.path.as_str()),
                "rejected {} but the out-of-range fields are {:?}",
                e.path,
                invalid
            ),
        }
        let solver = Solver::<10, 4>::new(s.clone(), 50);
        prop_assert_eq!(solver.is_ok(), validated.is_ok());
        if let (Err(e), Err(v)) = (solver, validated) {
            // The same error (compared as text: a NaN value is not equal to itself).
            prop_assert_eq!(e.to_string(), SolveError::from(v).to_string());
        }
    }
}

proptest! {
    #![proptest_config(config(24))]

    #[test]
    fn any_valid_settings_solve_without_panicking(
        s in valid_settings(),
        quad in quad_state(),
        t_tra in 0.0..=4.0f64,
    ) {
        prop_assert_eq!(s.validate(), Ok(()));
        prop_assert!(invalid_fields(&s).is_empty());
        let mut mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let mut solver = mpc.solver(s).unwrap();
        let starts = [(Case::fixed_start().quad, Case::fixed_start().gate), (quad, GateState::new(0.3, -0.5))];
        for (q, g) in starts {
            for start in [Start::Cold, Start::Warm] {
                let report = mpc.solve(&mut solver, &q, &[g], 0, TrackDecision::of_mode(Mode::High, t_tra).weighting(mpc.config().alpha), start);
                let report = match report {
                    Ok(r) => r,
                    Err(e) => return Err(TestCaseError::fail(format!("solve failed: {e}"))),
                };
                check_any_status(&mpc, &solver, &q, &report)?;
                if report.status == SolveStatus::Converged {
                    prop_assert!(report.kkt.scaled_error <= solver.settings().tolerance);
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Case::parse.
// ---------------------------------------------------------------------------------------------

/// Valid case files: docs/problem.md §7's fixed start and README's example.
fn valid_case_texts() -> Vec<String> {
    vec![
        Case::fixed_start().to_json().to_string(),
        r#"{"quad":[-1,0,2,1,0,0,0,0,0,0],"gate":[1.5707963,0],"t_tra":1.25,"mode":"high"}"#
            .to_string(),
        serde_json::to_string_pretty(&Case::fixed_start().to_json()).unwrap(),
    ]
}

#[test]
fn case_parse_rejects_every_truncation() {
    for text in valid_case_texts() {
        for require in [true, false] {
            assert!(Case::parse(&text, require).is_ok(), "{text}");
        }
        for (cut, _) in text.char_indices() {
            for require in [true, false] {
                assert!(
                    Case::parse(&text[..cut], require).is_err(),
                    "truncation accepted: {:?}",
                    &text[..cut]
                );
            }
        }
    }
}

/// A finite JSON number in any notation.
fn json_finite_number() -> impl Strategy<Value = String> {
    prop_oneof![
        20 => (-10.0..10.0f64).prop_map(|v| v.to_string()),
        5 => (-20i64..20).prop_map(|v| v.to_string()),
        // Quaternion components up to 1e150: see `case_parse_huge_quaternion` below for larger.
        5 => (-150i32..150).prop_map(|e| format!("1e{e}")),
        2 => Just("-0".to_string()),
    ]
}

/// A JSON number, or occasionally something that is not a finite number.
fn json_number() -> impl Strategy<Value = String> {
    prop_oneof![
        8 => json_finite_number(),
        1 => Just("1e999".to_string()),
        1 => Just("null".to_string()),
        1 => Just("\"1\"".to_string()),
        1 => Just("NaN".to_string()),
        1 => Just("[]".to_string()),
    ]
}

/// A JSON array: usually `len` finite numbers, else any length with anything in it.
fn json_array(len: usize) -> impl Strategy<Value = String> {
    prop_oneof![
        3 => prop::collection::vec(json_finite_number(), len),
        1 => (0..len + 3).prop_flat_map(|n| prop::collection::vec(json_number(), n)),
    ]
    .prop_map(|v| format!("[{}]", v.join(",")))
}

/// Case-shaped JSON with random lengths, values, missing and unknown fields.
fn case_like_json() -> impl Strategy<Value = String> {
    (
        prop::option::weighted(0.95, json_array(10)),
        prop::option::weighted(0.95, json_array(2)),
        prop::option::weighted(
            0.9,
            prop_oneof![3 => (0.0..=4.0f64).prop_map(|t| t.to_string()), 1 => json_number()],
        ),
        prop::option::weighted(
            0.9,
            prop_oneof![
                4 => Just("\"high\""),
                4 => Just("\"standard\""),
                1 => Just("\"fast\""),
                1 => Just("1")
            ],
        ),
        prop::option::weighted(0.05, Just("\"extra\":0")),
    )
        .prop_map(|(quad, gate, t_tra, mode, extra)| {
            let mut fields = Vec::new();
            if let Some(q) = quad {
                fields.push(format!("\"quad\":{q}"));
            }
            if let Some(g) = gate {
                fields.push(format!("\"gate\":{g}"));
            }
            if let Some(t) = t_tra {
                fields.push(format!("\"t_tra\":{t}"));
            }
            if let Some(m) = mode {
                fields.push(format!("\"mode\":{m}"));
            }
            if let Some(e) = extra {
                fields.push(e.to_string());
            }
            format!("{{{}}}", fields.join(","))
        })
}

/// The case-shaped generator reaches both sides: enough of its cases are accepted for the
/// checks on accepted cases to mean something, and enough are rejected.
#[test]
fn case_like_json_reaches_accepted_and_rejected_cases() {
    use proptest::strategy::ValueTree;
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strategy = case_like_json();
    let n = 1000;
    let accepted = (0..n)
        .filter(|_| {
            let text = strategy.new_tree(&mut runner).unwrap().current();
            Case::parse(&text, true).is_ok()
        })
        .count();
    assert!(
        accepted >= n / 10 && accepted <= n - n / 10,
        "{accepted} of {n} accepted"
    );
}

proptest! {
    #![proptest_config(config(512))]

    /// Random text: an error (it is never a case), no panic.
    #[test]
    fn case_parse_random_text_is_an_error(text in any::<String>()) {
        prop_assert!(Case::parse(&text, true).is_err());
        prop_assert!(Case::parse(&text, false).is_err());
        fuzz_bodies::case(text.as_bytes());
    }

    /// Case-shaped JSON: no panic; an accepted case is finite, has a unit quaternion, a t_tra in
    /// [0, 4], and reads back from its own JSON (all checked by the fuzz body).
    #[test]
    fn case_parse_case_like_json_keeps_its_promises(text in case_like_json()) {
        fuzz_bodies::case(text.as_bytes());
    }

    /// A valid case with one character replaced or a range deleted.
    #[test]
    fn case_parse_corrupted_case_never_panics(
        which in 0usize..3,
        at in any::<prop::sample::Index>(),
        len in 0usize..6,
        with in prop::option::of(any::<char>()),
    ) {
        let text = &valid_case_texts()[which];
        let chars: Vec<char> = text.chars().collect();
        let i = at.index(chars.len());
        let mut out: String = chars[..i].iter().collect();
        if let Some(c) = with {
            out.push(c);
        }
        out.extend(&chars[(i + len).min(chars.len())..]);
        fuzz_bodies::case(out.as_bytes());
    }
}

/// A quaternion whose squared norm overflows (components ≥ ~1e154) must still be normalised
/// (found by the fuzzer: `q / ‖q‖ = q / ∞` used to give the zero quaternion); `Case::parse`
/// scales by the largest component first.
#[test]
fn case_parse_huge_quaternion() {
    let text = r#"{"quad":[0,0,2,1e200,0,0,0,0,0,0],"gate":[0,0],"t_tra":1,"mode":"high"}"#;
    match Case::parse(text, true) {
        Err(_) => {}
        Ok(c) => {
            let qn = c.quad.fixed_rows::<4>(3).norm();
            assert!((qn - 1.0).abs() < 1e-12, "accepted with |q| = {qn}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Dataset::read_npz.
// ---------------------------------------------------------------------------------------------

/// A small synthetic dataset (finite values of every column).
fn tiny_dataset(n: usize) -> Dataset {
    let mut d = Dataset::new(1);
    for i in 0..n {
        let x = i as f64;
        let mut obs = [0f64; OBS_DIM];
        for (j, o) in obs.iter_mut().enumerate() {
            *o = ((x + 1.0) * (j as f64 + 1.0) * 0.37).sin();
        }
        let mut quad = [0.0; 10];
        for (j, q) in quad.iter_mut().enumerate() {
            *q = (x * 0.11 + j as f64 * 0.7).cos();
        }
        d.push(Sample {
            obs: &obs,
            t_tra: &[0.5 + 0.1 * x],
            gates: 1,
            episode: (i / 3) as i64,
            origin: Some(SampleOrigin {
                step: (i % 3) as i64,
                quad: &quad,
                gate: &[0.1 * x, -0.2 * x],
            }),
        });
    }
    d
}

/// The bytes of a valid `.npz` (written by `Dataset::write_npz`) and the dataset in it.
fn valid_npz() -> &'static (Vec<u8>, Dataset) {
    static NPZ: OnceLock<(Vec<u8>, Dataset)> = OnceLock::new();
    NPZ.get_or_init(|| {
        let data = tiny_dataset(3);
        let path = scratch_path("valid", "npz");
        data.write_npz(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        (bytes, data)
    })
}

#[test]
fn dataset_reads_back_and_rejects_every_truncation() {
    let (bytes, data) = valid_npz();
    let path = scratch_path("truncated", "npz");
    std::fs::write(&path, bytes).unwrap();
    assert_eq!(&Dataset::read_npz(&path).unwrap(), data);
    for cut in 0..bytes.len() {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        assert!(
            Dataset::read_npz(&path).is_err(),
            "a truncation to {cut} of {} bytes was accepted",
            bytes.len()
        );
    }
    std::fs::remove_file(&path).unwrap();
}

proptest! {
    #![proptest_config(config(256))]

    /// Random bytes, some starting with a zip signature: an error, no panic.
    #[test]
    fn dataset_random_bytes_are_an_error(
        zip_magic in any::<bool>(),
        tail in prop::collection::vec(any::<u8>(), 0..2048),
    ) {
        let mut bytes = if zip_magic { b"PK\x03\x04".to_vec() } else { Vec::new() };
        bytes.extend(tail);
        let path = scratch_path("random", "npz");
        std::fs::write(&path, &bytes).unwrap();
        let result = Dataset::read_npz(&path);
        std::fs::remove_file(&path).unwrap();
        prop_assert!(result.is_err());
    }

    /// A valid file with a few bytes overwritten: no panic; if accepted, consistent and finite
    /// (checked by the fuzz body).
    #[test]
    fn dataset_corrupted_file_never_panics(
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
    ) {
        let mut bytes = valid_npz().0.clone();
        for (at, value) in edits {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        fuzz_bodies::dataset(&bytes);
    }
}

// ---------------------------------------------------------------------------------------------
// MlpPolicy::load.
// ---------------------------------------------------------------------------------------------

/// The bytes of a valid policy file (one epoch of training on a tiny synthetic dataset, saved
/// by `MlpPolicy::save`) and the policy.
fn valid_policy() -> &'static (Vec<u8>, MlpPolicy) {
    static POLICY: OnceLock<(Vec<u8>, MlpPolicy)> = OnceLock::new();
    POLICY.get_or_init(|| {
        let settings = TrainSettings {
            epochs: 1,
            batch_size: 8,
            ..TrainSettings::default()
        };
        let policy = train(&tiny_dataset(16), SINGLE_TRACK, &settings, false, |_| {})
            .unwrap()
            .policy;
        let path = scratch_path("valid-policy", "safetensors");
        policy.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        std::fs::remove_file(highmpc::learn::sidecar_path(&path)).unwrap();
        (bytes, policy)
    })
}

#[test]
fn policy_reads_back_and_rejects_every_truncation() {
    let (bytes, policy) = valid_policy();
    let path = scratch_path("truncated-policy", "safetensors");
    std::fs::write(&path, bytes).unwrap();
    let loaded = MlpPolicy::load(&path).unwrap();
    for obs in [[0.0; OBS_DIM], [0.3; OBS_DIM], [-1.0; OBS_DIM]] {
        assert_eq!(loaded.predict(&obs), policy.predict(&obs));
    }
    for cut in 0..bytes.len() {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        assert!(
            MlpPolicy::load(&path).is_err(),
            "a truncation to {cut} of {} bytes was accepted",
            bytes.len()
        );
    }
    std::fs::remove_file(&path).unwrap();
}

proptest! {
    #![proptest_config(config(256))]

    /// Random bytes (some with a plausible safetensors header length): an error, no panic.
    #[test]
    fn policy_random_bytes_are_an_error(
        header_len in prop::option::of(0u64..4096),
        tail in prop::collection::vec(any::<u8>(), 0..2048),
    ) {
        let mut bytes = header_len.map(|n| n.to_le_bytes().to_vec()).unwrap_or_default();
        bytes.extend(tail);
        let path = scratch_path("random-policy", "safetensors");
        std::fs::write(&path, &bytes).unwrap();
        let result = MlpPolicy::load(&path);
        std::fs::remove_file(&path).unwrap();
        prop_assert!(result.is_err());
    }

    /// A valid file with a few bytes overwritten: no panic; if accepted, finite normalisation
    /// (checked by the fuzz body).
    #[test]
    fn policy_corrupted_file_never_panics(
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
    ) {
        let mut bytes = valid_policy().0.clone();
        for (at, value) in edits {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        fuzz_bodies::policy(&bytes);
    }
}

// ---------------------------------------------------------------------------------------------
// Config::from_toml_str.
// ---------------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(config(128))]

    /// The commented default configuration with a range of characters replaced or deleted, or
    /// truncated: no panic; an accepted configuration keeps its promises (the fuzz body).
    #[test]
    fn config_corrupted_default_toml_never_panics(
        at in any::<prop::sample::Index>(),
        len in 0usize..8,
        with in prop::option::of(prop_oneof![
            any::<char>(),
            Just('='), Just('['), Just(']'), Just('"'), Just('\n'), Just('-'), Just('e'),
        ]),
        truncate in any::<bool>(),
    ) {
        let text = highmpc::config::Config::default_toml();
        let chars: Vec<char> = text.chars().collect();
        let i = at.index(chars.len());
        let mut out: String = chars[..i].iter().collect();
        if !truncate {
            if let Some(c) = with {
                out.push(c);
            }
            out.extend(&chars[(i + len).min(chars.len())..]);
        }
        fuzz_bodies::config(out.as_bytes());
    }
}

// ---------------------------------------------------------------------------------------------
// The fuzz targets' bodies, once on a few inputs each.
// ---------------------------------------------------------------------------------------------

#[test]
fn fuzz_target_bodies_run_on_stable() {
    let case = valid_case_texts().remove(0);
    let (npz, _) = valid_npz();
    let (policy, _) = valid_policy();
    let toml = highmpc::config::Config::default_toml();
    let garbage: &[u8] = b"\xff\xfe\x00PK\x03\x04{\"quad\"";
    // Found by the `case` target: serde_json reads this gate angle back 1 ulp off.
    let ulp = br#"{"quad":[-0,0,2,1,9,0,0,0,0,0],"gate":[1.66666666665707963,0],"t_tra":1.25,"mode":"high"}"#;
    for input in [
        &b""[..],
        garbage,
        b"{}",
        case.as_bytes(),
        &case.as_bytes()[..case.len() / 2],
        ulp,
    ] {
        fuzz_bodies::case(input);
    }
    for input in [&b""[..], garbage, npz, &npz[..npz.len() / 2]] {
        fuzz_bodies::dataset(input);
    }
    for input in [&b""[..], garbage, policy, &policy[..policy.len() / 2]] {
        fuzz_bodies::policy(input);
    }
    for input in [
        &b""[..],
        garbage,
        toml.as_bytes(),
        &toml.as_bytes()[..toml.len() / 2],
        b"[solver]\ntolerance = -1\n",
        b"[solver]\ncorrector_threshold = nan\n",
    ] {
        fuzz_bodies::config(input);
    }
}
