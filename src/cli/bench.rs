//! `highmpc bench`: solver benchmarks (never part of the tests).

use super::{median_p95, CliError, CliResult};
use highmpc::config::Config;
use highmpc::model::{rk4_step, ContinuousModel, DiscreteModel, StepDerivatives};
use highmpc::solver::riccati::{self, QpInterval, QpNode};
use highmpc::solver::Start;
use highmpc::task::{Case, GateMpc, Weighting};
use std::time::Instant;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Repetitions of the cold solve.
    #[arg(long, default_value_t = 50)]
    cold_repeats: usize,
}

struct Row {
    name: &'static str,
    median_ms: f64,
    p95_ms: f64,
    note: String,
}

pub fn run(args: BenchArgs, cfg: &Config) -> CliResult {
    let internal = |e: &dyn std::fmt::Display| CliError::internal(e.to_string());
    let case = Case::fixed_start();
    let mut mpc = GateMpc::new(cfg.mpc_config()).map_err(|e| internal(&e))?;
    let settings = cfg.solver_settings();
    let mut solver = mpc.solver(settings.clone()).map_err(|e| internal(&e))?;
    let mut rows = Vec::new();

    // (a) The fixed start, cold.
    mpc.set_problem(&case.quad, &case.gate, mpc.high(case.t_tra));
    let mut times = Vec::new();
    let mut iters = 0;
    let mut split = [0.0f64; 3];
    for _ in 0..args.cold_repeats.max(1) {
        let t = Instant::now();
        let r = solver
            .solve(mpc.ocp(), Start::Cold)
            .map_err(|e| internal(&e))?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        iters = r.iterations;
        split[0] += r.timing.derivatives.as_secs_f64();
        split[1] += r.timing.linear_algebra.as_secs_f64();
        split[2] += r.timing.line_search.as_secs_f64();
    }
    let total: f64 = split.iter().sum();
    let (m, p) = median_p95(&mut times);
    rows.push(Row {
        name: "cold solve, fixed start",
        median_ms: m,
        p95_ms: p,
        note: format!(
            "{iters} iterations; derivatives {:.0}%, linear algebra {:.0}%, line search {:.0}%",
            100.0 * split[0] / total,
            100.0 * split[1] / total,
            100.0 * split[2] / total
        ),
    });

    // (b) Closed loop from the fixed start, warm-started, High-MPC counting down to t = 1.25 s.
    let quad_model = mpc.config().quadrotor;
    let pendulum = mpc.config().pendulum;
    let (mut quad, mut gate) = (case.quad, case.gate);
    let mut times = Vec::new();
    let mut iter_sum = 0;
    let mut failures = 0;
    solver.reset();
    for i in 0..150 {
        let t_tra = (case.t_tra - i as f64 * 0.02).max(0.0);
        mpc.set_problem(&quad, &gate, mpc.high(t_tra));
        let t = Instant::now();
        let r = solver
            .solve(mpc.ocp(), Start::Warm)
            .map_err(|e| internal(&e))?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        iter_sum += r.iterations;
        failures += usize::from(!r.status.is_success());
        let u = solver.inputs()[0];
        quad = rk4_step(|x| quad_model.f(x, &u), &quad, 0.02, 4);
        gate = pendulum.step(&gate, 0.02, 4);
        solver.shift(0.5);
    }
    let (m, p) = median_p95(&mut times);
    rows.push(Row {
        name: "closed loop, warm (150 steps)",
        median_ms: m,
        p95_ms: p,
        note: format!(
            "{:.1} iterations per solve, {failures} not converged",
            iter_sum as f64 / 150.0
        ),
    });

    // (c) RTI: preparation + feedback per step, same loop.
    let (mut quad, mut gate) = (case.quad, case.gate);
    let mut times = Vec::new();
    let mut feedback = Vec::new();
    solver.reset();
    mpc.set_problem(&quad, &gate, mpc.high(case.t_tra));
    solver
        .solve(mpc.ocp(), Start::Cold)
        .map_err(|e| internal(&e))?;
    for i in 0..150 {
        let t_tra = (case.t_tra - i as f64 * 0.02).max(0.0);
        mpc.set_problem(&quad, &gate, mpc.high(t_tra));
        let t = Instant::now();
        solver.rti_prepare(mpc.ocp()).map_err(|e| internal(&e))?;
        let tf = Instant::now();
        let (_, u) = solver
            .rti_feedback(mpc.ocp(), &quad)
            .map_err(|e| internal(&e))?;
        feedback.push(tf.elapsed().as_secs_f64() * 1e3);
        times.push(t.elapsed().as_secs_f64() * 1e3);
        quad = rk4_step(|x| quad_model.f(x, &u), &quad, 0.02, 4);
        gate = pendulum.step(&gate, 0.02, 4);
        solver.shift(0.5);
    }
    let (m, p) = median_p95(&mut times);
    let (fm, _) = median_p95(&mut feedback);
    rows.push(Row {
        name: "RTI step (prepare + feedback)",
        median_ms: m,
        p95_ms: p,
        note: format!("feedback phase alone {fm:.4} ms median"),
    });

    // (d) A batch of 30 cold solves from one state, all cores.
    let weightings: Vec<Weighting> = (0..30)
        .map(|i| mpc.high(0.5 + 1.5 * i as f64 / 29.0))
        .collect();
    let mut times = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        let out = mpc
            .solve_batch(&settings, &case.quad, &case.gate, &weightings, None)
            .map_err(|e| internal(&e))?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(out);
    }
    let (m, p) = median_p95(&mut times);
    rows.push(Row {
        name: "batch of 30 cold solves",
        median_ms: m,
        p95_ms: p,
        note: format!(
            "{} threads; wall time per batch",
            rayon::current_num_threads()
        ),
    });

    kernel_rows(&mpc, &solver, &mut rows);

    if args.json {
        let v: Vec<_> = rows
            .iter()
            .map(|r| serde_json::json!({"name": r.name, "median_ms": r.median_ms, "p95_ms": r.p95_ms, "note": r.note}))
            .collect();
        println!("{}", serde_json::json!({ "benchmarks": v }));
    } else {
        println!(
            "{:<34} {:>10} {:>10}  note",
            "benchmark", "median ms", "p95 ms"
        );
        for r in &rows {
            println!(
                "{:<34} {:>10.3} {:>10.3}  {}",
                r.name, r.median_ms, r.p95_ms, r.note
            );
        }
    }
    Ok(())
}

/// Per-call cost of the kernels one interior-point iteration is made of, along the solution of
/// the last solve (so the data are those the solver really sees).
fn kernel_rows(mpc: &GateMpc, solver: &highmpc::solver::Solver<10, 4>, rows: &mut Vec<Row>) {
    let model = mpc.ocp().model();
    let (x, u, lam) = (solver.states(), solver.inputs(), solver.multipliers());
    let h = u.len();
    let rounds = 200;
    let mut time_kernel = |name: &'static str, mut f: Box<dyn FnMut() + '_>| {
        let mut times = Vec::with_capacity(rounds);
        for _ in 0..rounds {
            let t = Instant::now();
            f();
            times.push(t.elapsed().as_secs_f64() * 1e6 / h as f64);
        }
        let (m, p) = median_p95(&mut times);
        rows.push(Row {
            name,
            median_ms: m * 1e-3,
            p95_ms: p * 1e-3,
            note: format!("{m:.3} µs per interval (median of {rounds} sweeps over {h})"),
        });
    };
    let mut der = vec![StepDerivatives::<10, 4>::default(); h];
    time_kernel(
        "kernel: RK4 step",
        Box::new(|| {
            for k in 0..h {
                std::hint::black_box(model.step(&x[k], &u[k]));
            }
        }),
    );
    time_kernel(
        "kernel: step + Jacobians",
        Box::new(|| {
            for k in 0..h {
                std::hint::black_box(model.linearize(&x[k], &u[k], &mut der[k]));
            }
        }),
    );
    time_kernel(
        "kernel: step + Jacobians + Hessian",
        Box::new(|| {
            for k in 0..h {
                std::hint::black_box(model.linearize_second_order(
                    &x[k],
                    &u[k],
                    &lam[k + 1],
                    &mut der[k],
                ));
            }
        }),
    );
    // Riccati factorisation of a positive-definite QP with the solution's Jacobians.
    let mut intervals = vec![QpInterval::<10, 4>::default(); h];
    let mut nodes = vec![QpNode::<10>::default(); h + 1];
    for k in 0..h {
        model.linearize(&x[k], &u[k], &mut der[k]);
        intervals[k].a = der[k].a;
        intervals[k].b = der[k].b;
        intervals[k].r_mat = nalgebra::SMatrix::identity();
    }
    for n in nodes.iter_mut() {
        n.q_mat = nalgebra::SMatrix::identity();
    }
    time_kernel(
        "kernel: Riccati factorisation",
        Box::new(|| {
            std::hint::black_box(riccati::factorize(&mut intervals, &mut nodes, 0.0).is_ok());
        }),
    );
}
