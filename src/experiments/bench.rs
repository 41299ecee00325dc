//! Solver benchmarks: the cold solve of the fixed start, a warm-started closed loop, real-time
//! iterations, a parallel batch, the per-iteration profile of the cold solve and the warm loop
//! (where a Newton iteration's time goes, part by part), and the per-call cost of the kernels
//! one interior-point iteration is made of. Timings only; never part of the tests.

use super::error::ExperimentError;
use super::stats::Quantiles;
use crate::config::Config;
use crate::model::{rk4_step, AutoDiff, ContinuousModel, DiscreteModel, Rk4, StepDerivatives};
use crate::ocp::Ocp;
use crate::solver::riccati::{self, QpInterval, QpNode};
use crate::solver::{
    Adjoint, ProblemDerivative, Profile, SolutionDerivative, Solver, SolverSettings, Start,
};
use crate::task::track::{TrackDecision, TrackMpc};
use crate::task::{Case, MpcError, MpcParameter, SensitivityName, State};
use std::time::Instant;

/// Settings of the benchmarks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BenchSettings {
    /// Repetitions of the cold solve (at least one is run).
    pub cold_repeats: usize,
    /// Sweeps over the horizon per kernel.
    pub kernel_sweeps: usize,
}

impl Default for BenchSettings {
    fn default() -> Self {
        Self {
            cold_repeats: 50,
            kernel_sweeps: 200,
        }
    }
}

/// One solve benchmark, in milliseconds.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveBench {
    /// What is measured.
    pub name: &'static str,
    /// Median \[ms\].
    pub median_ms: f64,
    /// 95th percentile \[ms\].
    pub p95_ms: f64,
    /// Iterations, time split, threads, …
    pub note: String,
}

/// One kernel benchmark: the cost per horizon interval, in microseconds.
#[derive(Clone, Debug, PartialEq)]
pub struct KernelBench {
    /// The kernel.
    pub name: &'static str,
    /// Median per interval \[µs\].
    pub median_us: f64,
    /// 95th percentile per interval \[µs\].
    pub p95_us: f64,
    /// Sweeps timed.
    pub sweeps: usize,
    /// Intervals per sweep (the horizon).
    pub intervals: usize,
}

/// Where the time of a Newton iteration goes, part by part ([`Profile`]), over a set of
/// solves with profiling on.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfileBench {
    /// What is profiled.
    pub name: &'static str,
    /// Solves profiled per run.
    pub solves: usize,
    /// Runs of those solves: each solve's profile is that of its run of median total time.
    pub runs: usize,
    /// Newton iterations of those solves.
    pub iterations: usize,
    /// Each part of [`Profile::parts`] in µs per Newton iteration (the final evaluation of
    /// each solve included).
    pub parts_us: Vec<(&'static str, f64)>,
    /// The solves' whole time in µs per Newton iteration: the parts sum to it.
    pub total_us: f64,
    /// Median solve time of that run with profiling on \[ms\].
    pub median_ms: f64,
}

/// One profiled solve: its profile, its Newton iterations and its wall time \[ms\].
type ProfiledSolve = (Profile, usize, f64);

impl ProfileBench {
    /// The profile of several runs of the same deterministic solves (`runs[r][i]`: solve `i`
    /// of run `r`): per solve the run of median total time (a preempted run does not move
    /// it), summed over the solves, per Newton iteration.
    fn of(name: &'static str, runs: &[Vec<ProfiledSolve>]) -> Self {
        let n = runs.iter().map(Vec::len).min().unwrap_or(0);
        let (mut profile, mut iterations, mut times) = (Profile::default(), 0, Vec::new());
        for i in 0..n {
            let mut at_i: Vec<&ProfiledSolve> = runs.iter().map(|r| &r[i]).collect();
            at_i.sort_by_key(|a| a.0.total);
            let (p, it, ms) = at_i[at_i.len() / 2];
            profile.merge(p);
            iterations += it;
            times.push(*ms);
        }
        let per_it = |d: std::time::Duration| d.as_secs_f64() * 1e6 / iterations.max(1) as f64;
        Self {
            name,
            solves: n,
            runs: runs.len(),
            iterations,
            parts_us: profile
                .parts()
                .iter()
                .map(|(n, d)| (*n, per_it(*d)))
                .collect(),
            total_us: per_it(profile.total),
            median_ms: Quantiles::of(&mut times).median,
        }
    }
}

/// The machine the benchmarks ran on: what a reader needs to compare figures across hosts.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Machine {
    /// The processor's model name (Linux's `/proc/cpuinfo`; `"unknown"` elsewhere).
    pub cpu_model: String,
    /// Logical processors this process may run on (`std::thread::available_parallelism`).
    pub cores: usize,
    /// Memory in GiB (Linux's `/proc/meminfo`; `None` elsewhere).
    pub memory_gib: Option<f64>,
    /// The instruction set of the solver's kernels ([`crate::solver::kernel_instruction_set`]).
    pub kernels: &'static str,
    /// The operating system and architecture (`std::env::consts`).
    pub os: String,
}

impl Machine {
    /// This machine.
    pub fn this() -> Self {
        let read = |path| std::fs::read_to_string(path).unwrap_or_default();
        let field = |text: &str, key: &str| {
            text.lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        };
        let cpuinfo = read("/proc/cpuinfo");
        let meminfo = read("/proc/meminfo");
        Self {
            cpu_model: field(&cpuinfo, "model name").unwrap_or_else(|| "unknown".into()),
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            memory_gib: field(&meminfo, "MemTotal")
                .and_then(|v| v.trim_end_matches("kB").trim().parse::<f64>().ok())
                .map(|kib| (kib / (1024.0 * 1024.0) * 10.0).round() / 10.0),
            kernels: crate::solver::kernel_instruction_set(),
            os: format!("{} {}", std::env::consts::OS, std::env::consts::ARCH),
        }
    }
}

/// The benchmarks' results.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchReport {
    /// Solve benchmarks, in milliseconds.
    pub solves: Vec<SolveBench>,
    /// Per-iteration profiles of the cold solve and the warm closed loop.
    pub profiles: Vec<ProfileBench>,
    /// Kernel benchmarks, in microseconds per interval.
    pub kernels: Vec<KernelBench>,
    /// The machine they ran on.
    pub machine: Machine,
}

/// Runs every benchmark with the configured MPC and solver.
pub fn run_benchmarks(
    cfg: &Config,
    settings: &BenchSettings,
) -> Result<BenchReport, ExperimentError> {
    let case = Case::fixed_start();
    let mut mpc = TrackMpc::single_gate(&cfg.scenario.mpc)?;
    let solver_settings = cfg.solver.clone();
    let mut solver = mpc.solver(solver_settings.clone())?;
    let mut rows = Vec::new();

    // (a) The fixed start, cold.
    mpc.set_problem(
        &case.quad,
        &[case.gate],
        0,
        high(case.t_tra).weighting(mpc.config().alpha),
    );
    let mut times = Vec::new();
    let mut iters = 0;
    let mut split = [0.0f64; 3];
    for _ in 0..settings.cold_repeats.max(1) {
        let t = Instant::now();
        let r = solver.solve(mpc.ocp(), Start::Cold)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        iters = r.iterations;
        split[0] += r.timing.derivatives.as_secs_f64();
        split[1] += r.timing.linear_algebra.as_secs_f64();
        split[2] += r.timing.line_search.as_secs_f64();
    }
    let total: f64 = split.iter().sum();
    let q = Quantiles::of(&mut times);
    rows.push(SolveBench {
        name: "cold solve, fixed start",
        median_ms: q.median,
        p95_ms: q.p95,
        note: format!(
            "{iters} iterations; derivatives {:.0}%, linear algebra {:.0}%, line search {:.0}%",
            100.0 * split[0] / total,
            100.0 * split[1] / total,
            100.0 * split[2] / total
        ),
    });

    // (b) Closed loop from the fixed start, warm-started, High-MPC counting down to t = 1.25 s.
    let mut times = Vec::new();
    let mut iter_sum = 0;
    let mut failures = 0;
    let mut acceptable = 0;
    solver.reset();
    closed_loop(&mut mpc, &mut solver, &case, |r, ms| {
        times.push(ms);
        iter_sum += r.iterations;
        failures += usize::from(!r.status.is_success());
        acceptable += usize::from(r.status == crate::solver::SolveStatus::Acceptable);
    })?;
    let quad_model = mpc.config().quadrotor;
    let pendulum = mpc.config().pendulum;
    let q = Quantiles::of(&mut times);
    rows.push(SolveBench {
        name: "closed loop, warm (150 steps)",
        median_ms: q.median,
        p95_ms: q.p95,
        note: format!(
            "{:.1} iterations per solve; of 150 solves {} converged, {acceptable} acceptable, {failures} failed",
            iter_sum as f64 / 150.0,
            150 - failures - acceptable
        ),
    });

    // (c) RTI: preparation + feedback per step, same loop.
    let (mut quad, mut gate) = (case.quad, case.gate);
    let mut times = Vec::new();
    let mut feedback = Vec::new();
    solver.reset();
    mpc.set_problem(
        &quad,
        &[gate],
        0,
        high(case.t_tra).weighting(mpc.config().alpha),
    );
    solver.solve(mpc.ocp(), Start::Cold)?;
    for i in 0..150 {
        let t_tra = (case.t_tra - i as f64 * 0.02).max(0.0);
        mpc.set_problem(&quad, &[gate], 0, high(t_tra).weighting(mpc.config().alpha));
        let t = Instant::now();
        solver.rti_prepare(mpc.ocp())?;
        let tf = Instant::now();
        let (_, u) = solver.rti_feedback(mpc.ocp(), &quad)?;
        feedback.push(tf.elapsed().as_secs_f64() * 1e3);
        times.push(t.elapsed().as_secs_f64() * 1e3);
        quad = rk4_step(|x| quad_model.f(x, &u), &quad, 0.02, 4);
        gate = pendulum.step(&gate, 0.02, 4);
        solver.shift(0.5);
    }
    let q = Quantiles::of(&mut times);
    let fm = Quantiles::of(&mut feedback).median;
    rows.push(SolveBench {
        name: "RTI step (prepare + feedback)",
        median_ms: q.median,
        p95_ms: q.p95,
        note: format!("feedback phase alone {fm:.4} ms median"),
    });

    // (d) A batch of 30 cold solves from one state, all cores.
    let decisions: Vec<TrackDecision> =
        (0..30).map(|i| high(0.5 + 1.5 * i as f64 / 29.0)).collect();
    let mut times = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        let out = mpc.solve_batch(
            &solver_settings,
            &case.quad,
            &[case.gate],
            0,
            &decisions,
            None,
        )?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(out);
    }
    let q = Quantiles::of(&mut times);
    rows.push(SolveBench {
        name: "batch of 30 cold solves",
        median_ms: q.median,
        p95_ms: q.p95,
        note: format!(
            "{} threads; wall time per batch",
            rayon::current_num_threads()
        ),
    });

    let profiles = profile_benches(&mut mpc, &solver_settings, &case, settings.cold_repeats)?;
    rows.extend(sensitivity_benches(&mut mpc, &mut solver, &case)?);
    rows.extend(model_benches(
        &mut mpc,
        &case,
        &solver_settings,
        settings.cold_repeats,
    )?);
    rows.extend(search_benches(cfg)?);
    rows.extend(track_benches(cfg)?);

    let kernels = kernel_benches(&mpc, &solver, settings.kernel_sweeps.max(1));
    Ok(BenchReport {
        solves: rows,
        profiles,
        kernels,
        machine: Machine::this(),
    })
}

/// High-MPC at `t_tra` on the one-gate track.
fn high(t_tra: f64) -> TrackDecision {
    TrackDecision::high(&[t_tra])
}

/// Per-iteration profiles with a solver of its own (profiling on): the cold solve of the fixed
/// start (`repeats` runs) and the warm closed loop of benchmark (b) (five runs of its 150
/// solves); see [`ProfileBench::of`].
fn profile_benches(
    mpc: &mut TrackMpc,
    settings: &SolverSettings,
    case: &Case,
    repeats: usize,
) -> Result<Vec<ProfileBench>, ExperimentError> {
    let mut solver = mpc.solver(settings.clone())?;
    solver.set_profiling(true);
    mpc.set_problem(
        &case.quad,
        &[case.gate],
        0,
        high(case.t_tra).weighting(mpc.config().alpha),
    );
    let mut cold = Vec::new();
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        let r = solver.solve(mpc.ocp(), Start::Cold)?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        cold.push(vec![(r.profile.unwrap_or_default(), r.iterations, ms)]);
    }
    let mut warm = Vec::new();
    for _ in 0..5 {
        let mut run = Vec::new();
        solver.reset();
        closed_loop(mpc, &mut solver, case, |r, ms| {
            run.push((r.profile.unwrap_or_default(), r.iterations, ms));
        })?;
        warm.push(run);
    }
    Ok(vec![
        ProfileBench::of("profile: cold solve, fixed start", &cold),
        ProfileBench::of("profile: closed loop, warm (150 steps)", &warm),
    ])
}

/// The warm closed loop of benchmark (b): 150 solves from the fixed start, High-MPC counting
/// down, each report and its wall time \[ms\] given to `each`.
fn closed_loop(
    mpc: &mut TrackMpc,
    solver: &mut Solver<10, 4>,
    case: &Case,
    mut each: impl FnMut(&crate::solver::SolveReport, f64),
) -> Result<(), ExperimentError> {
    let (quad_model, pendulum) = (mpc.config().quadrotor, mpc.config().pendulum);
    let (mut quad, mut gate) = (case.quad, case.gate);
    for i in 0..150 {
        let t_tra = (case.t_tra - i as f64 * 0.02).max(0.0);
        mpc.set_problem(&quad, &[gate], 0, high(t_tra).weighting(mpc.config().alpha));
        let t = Instant::now();
        let r = solver.solve(mpc.ocp(), Start::Warm)?;
        each(&r, t.elapsed().as_secs_f64() * 1e3);
        let u = solver.inputs()[0];
        quad = rk4_step(|x| quad_model.f(x, &u), &quad, 0.02, 4);
        gate = pendulum.step(&gate, 0.02, 4);
        solver.shift(0.5);
    }
    Ok(())
}

/// What is timed after each warm solve of the sensitivity benchmarks.
#[derive(Clone, Copy, PartialEq)]
enum AfterSolve {
    Nothing,
    /// Factorisation at the solution and one forward direction (`t_tra`).
    OneForward,
    /// Factorisation and the 14 parameters `t_tra`, `α`, `x0`, gate state, forward.
    AllForward,
    /// Factorisation and one adjoint, then `dg/dp` for the same 14 parameters.
    Adjoint,
}

/// The warm closed loop of benchmark (b), timing `after` after every converged solve: (solve
/// ms, after ms) per step.
fn closed_loop_with(
    mpc: &mut TrackMpc,
    solver: &mut Solver<10, 4>,
    case: &Case,
    after: AfterSolve,
) -> Result<(Vec<f64>, Vec<f64>), ExperimentError> {
    let (quad_model, pendulum) = (mpc.config().quadrotor, mpc.config().pendulum);
    let h = mpc.config().horizon;
    let params: Vec<MpcParameter> = [
        SensitivityName::TraversalTime,
        SensitivityName::Alpha,
        SensitivityName::InitialState,
        SensitivityName::Gate,
    ]
    .iter()
    .flat_map(|n| n.parameters(1))
    .collect();
    let mut dps = vec![ProblemDerivative::zeros(h); params.len()];
    let mut out = SolutionDerivative::zeros(h);
    let mut adjoint = Adjoint::zeros(h);
    let (grad_x, grad_u) = (
        vec![State::repeat(1.0); h + 1],
        vec![nalgebra::SVector::<f64, 4>::repeat(1.0); h],
    );
    let (mut quad, mut gate) = (case.quad, case.gate);
    let (mut solves, mut extra) = (Vec::new(), Vec::new());
    solver.reset();
    for i in 0..150 {
        let decision = high((case.t_tra - i as f64 * 0.02).max(0.0));
        let weighting = decision.weighting(mpc.config().alpha);
        mpc.set_problem(&quad, &[gate], 0, weighting);
        let t = Instant::now();
        let r = solver.solve(mpc.ocp(), Start::Warm)?;
        solves.push(t.elapsed().as_secs_f64() * 1e3);
        if r.status == crate::solver::SolveStatus::Converged && after != AfterSolve::Nothing {
            let t = Instant::now();
            let n = if after == AfterSolve::OneForward {
                1
            } else {
                params.len()
            };
            for (p, dp) in params.iter().zip(dps.iter_mut()).take(n) {
                mpc.problem_derivative(*p, weighting, dp)?;
            }
            if after == AfterSolve::Adjoint {
                solver
                    .adjoint(mpc.ocp(), &grad_x, &grad_u, &mut adjoint)
                    .map_err(crate::task::MpcSensitivityError::from)?;
                for dp in &dps {
                    std::hint::black_box(
                        solver
                            .adjoint_derivative(mpc.ocp(), &adjoint, dp)
                            .map_err(crate::task::MpcSensitivityError::from)?,
                    );
                }
            } else {
                for dp in dps.iter().take(n) {
                    solver
                        .solution_derivative(mpc.ocp(), dp, &mut out)
                        .map_err(crate::task::MpcSensitivityError::from)?;
                    std::hint::black_box(&out);
                }
            }
            extra.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let u = solver.inputs()[0];
        quad = rk4_step(|x| quad_model.f(x, &u), &quad, 0.02, 4);
        gate = pendulum.step(&gate, 0.02, 4);
        solver.shift(0.5);
    }
    Ok((solves, extra))
}

/// The fixed start's cold solve with the quadrotor through the generic RK4: closed-form
/// continuous derivatives, then automatic ones (the gate task's own model is the specialised
/// [`QuadrotorRk4`](crate::model::QuadrotorRk4), row (a)).
fn model_benches(
    mpc: &mut TrackMpc,
    case: &Case,
    settings: &SolverSettings,
    repeats: usize,
) -> Result<Vec<SolveBench>, ExperimentError> {
    fn cold<M: DiscreteModel<10, 4>>(
        name: &'static str,
        ocp: &Ocp<M, 10, 4>,
        settings: &SolverSettings,
        repeats: usize,
    ) -> Result<SolveBench, ExperimentError> {
        let mut solver = Solver::new(settings.clone(), ocp.horizon())?;
        let mut times = Vec::new();
        let mut report = None;
        for _ in 0..repeats.max(1) {
            let t = Instant::now();
            let r = solver.solve(ocp, Start::Cold)?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            report = Some(r);
        }
        let r = report.expect("at least one solve");
        let q = Quantiles::of(&mut times);
        Ok(SolveBench {
            name,
            median_ms: q.median,
            p95_ms: q.p95,
            note: format!(
                "{} iterations, {}, J = {:.6}",
                r.iterations,
                r.status.as_str(),
                r.objective
            ),
        })
    }
    mpc.set_problem(
        &case.quad,
        &[case.gate],
        0,
        high(case.t_tra).weighting(mpc.config().alpha),
    );
    let c = mpc.config();
    let closed = mpc
        .ocp()
        .with_model(Rk4::new(c.quadrotor, c.dt, c.substeps).map_err(MpcError::from)?);
    let ad = mpc
        .ocp()
        .with_model(Rk4::new(AutoDiff(c.quadrotor), c.dt, c.substeps).map_err(MpcError::from)?);
    Ok(vec![
        cold("cold, generic RK4, closed form", &closed, settings, repeats)?,
        cold("cold, generic RK4, AD (num-dual)", &ad, settings, repeats)?,
    ])
}

/// Sensitivities after the warm closed loop's solves, against those solves (one run).
fn sensitivity_benches(
    mpc: &mut TrackMpc,
    solver: &mut Solver<10, 4>,
    case: &Case,
) -> Result<Vec<SolveBench>, ExperimentError> {
    let (mut warm, _) = closed_loop_with(mpc, solver, case, AfterSolve::Nothing)?;
    let warm_ms = Quantiles::of(&mut warm).median;
    let mut rows = Vec::new();
    for (after, name) in [
        (AfterSolve::OneForward, "sensitivity: t_tra, forward"),
        (AfterSolve::AllForward, "sensitivity: 14 params, forward"),
        (AfterSolve::Adjoint, "sensitivity: adjoint, 14 params"),
    ] {
        let (_, mut t) = closed_loop_with(mpc, solver, case, after)?;
        let q = Quantiles::of(&mut t);
        rows.push(SolveBench {
            name,
            median_ms: q.median,
            p95_ms: q.p95,
            note: format!(
                "after each converged warm solve of the closed loop ({:.3} ms median there): {:.0}% of it; the KKT factorisation at the solution included",
                warm_ms,
                100.0 * q.median / warm_ms
            ),
        });
    }
    Ok(rows)
}

/// The gradient-based search at the fixed start against Algorithm 1 (wall time of each).
fn search_benches(cfg: &Config) -> Result<Vec<SolveBench>, ExperimentError> {
    use super::search::{gate_search, gradient_gate_search, GateSearch};
    let mut rows = Vec::new();
    let search = GateSearch::from_config(cfg);
    let (mut wml, mut grad) = (Vec::new(), Vec::new());
    let (mut wml_solves, mut grad_solves) = (0, 0);
    let mut t_tra = (0.0, 0.0);
    for _ in 0..5 {
        let out = gate_search(cfg, &search)?;
        wml.push(out.wall_ms);
        (wml_solves, t_tra.0) = (out.counts.distinct, out.t_tra);
        let out = gradient_gate_search(cfg, &search.case, false, &Default::default())?;
        grad.push(out.wall_ms);
        (grad_solves, t_tra.1) = (out.counts.distinct, out.t_tra);
    }
    for (name, times, solves, t) in [
        ("search, fixed start: wml", &mut wml, wml_solves, t_tra.0),
        (
            "search, fixed start: gradient",
            &mut grad,
            grad_solves,
            t_tra.1,
        ),
    ] {
        let q = Quantiles::of(times);
        rows.push(SolveBench {
            name,
            median_ms: q.median,
            p95_ms: q.p95,
            note: format!(
                "{solves} distinct MPC solves, t_tra* = {t:.4} s; 5 runs alternated, {} threads",
                rayon::current_num_threads()
            ),
        });
    }
    Ok(rows)
}

/// Track MG2 (H = 75): plain 2-D Algorithm 1 (N 30, 15 iterations, from the heuristic's times)
/// and the multi-start track search at the mirrored start, and the warm closed loop from the
/// same start, of standard MPC and of High-MPC at the heuristic's traversal times.
fn track_benches(cfg: &Config) -> Result<Vec<SolveBench>, ExperimentError> {
    use crate::task::track::{
        HeuristicPolicy, StandardPolicy, Track, TrackLoop, TrackMpc, TrackPolicy,
    };
    use crate::task::FlightController;
    let track = Track::mg2();
    let mpc = TrackMpc::new(&cfg.scenario.mpc, &track)?;
    let start = super::track::mirrored_start(&track);
    let solver_settings = cfg.solver.clone();
    let comparison = super::track_reproduce::compare_track_searches(
        cfg,
        &track,
        &start,
        &crate::task::track::TrackSearchSettings::default(),
        5,
    )?;
    let mut rows = Vec::new();
    for (name, runs, what) in [
        (
            "track MG2: 2-D Algorithm 1, mirrored start",
            &comparison.plain,
            "N 30, β0 6, 15 it, from the heuristic",
        ),
        (
            "track MG2: multi-start track search",
            &comparison.multi_start,
            "3 starts × 8 it, best of means and samples",
        ),
    ] {
        let mut times: Vec<f64> = runs.iter().map(|r| r.wall_ms).collect();
        let rewards: String = runs
            .iter()
            .map(|r| format!(" {:.2}", r.reward.unwrap_or(f64::NAN)))
            .collect();
        let solves = runs.last().map_or(0, |r| r.solves);
        let q = Quantiles::of(&mut times);
        rows.push(SolveBench {
            name,
            median_ms: q.median,
            p95_ms: q.p95,
            note: format!(
                "{what}; {solves} solves; rewards of 5 seeds (cold):{rewards}; {} threads",
                rayon::current_num_threads()
            ),
        });
    }
    let sim = super::track::track_sim(cfg, &track);
    let policies: [(&'static str, &'static str, &mut dyn TrackPolicy); 2] = [
        (
            "track MG2: warm closed-loop solve, H = 75",
            "standard MPC",
            &mut StandardPolicy,
        ),
        (
            "track MG2: warm closed-loop solve, High-MPC",
            "High-MPC at the heuristic's times",
            &mut HeuristicPolicy::default(),
        ),
    ];
    for (name, what, policy) in policies {
        let controller = FlightController::new(mpc.clone(), solver_settings.clone())?;
        let mut lp = TrackLoop::new(controller, start.clone(), sim.clone());
        let (mut times, mut iterations) = (Vec::with_capacity(sim.steps), 0);
        for _ in 0..sim.steps {
            let command = lp.step_with(policy);
            times.push(command.solve_time.as_secs_f64() * 1e3);
            iterations += command.iterations;
        }
        let q = Quantiles::of(&mut times);
        rows.push(SolveBench {
            name,
            median_ms: q.median,
            p95_ms: q.p95,
            note: format!(
                "{what}, mirrored start, {} steps, {:.1} Newton it/step, {} failed",
                sim.steps,
                iterations as f64 / sim.steps as f64,
                lp.control_stats().failures
            ),
        });
    }
    Ok(rows)
}

/// Per-call cost of the kernels one interior-point iteration is made of, along the solution of
/// the last solve (so the data are those the solver really sees).
fn kernel_benches(mpc: &TrackMpc, solver: &Solver<10, 4>, rounds: usize) -> Vec<KernelBench> {
    let model = mpc.ocp().model();
    let (x, u, lam) = (solver.states(), solver.inputs(), solver.multipliers());
    let h = u.len();
    let mut rows = Vec::new();
    let mut time_kernel = |name: &'static str, mut f: Box<dyn FnMut() + '_>| {
        let mut times = Vec::with_capacity(rounds);
        for _ in 0..rounds {
            let t = Instant::now();
            f();
            times.push(t.elapsed().as_secs_f64() * 1e6 / h as f64);
        }
        let q = Quantiles::of(&mut times);
        rows.push(KernelBench {
            name,
            median_us: q.median,
            p95_us: q.p95,
            sweeps: rounds,
            intervals: h,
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
    rows
}

/// The note of a kernel's row: what its time is the median of.
fn kernel_note(sweeps: usize, intervals: usize) -> String {
    format!("per interval (median of {sweeps} sweeps over {intervals})")
}

impl BenchReport {
    /// The JSON of `highmpc bench --json`.
    pub fn json(&self) -> serde_json::Value {
        let mut v: Vec<_> = self
        .solves
        .iter()
        .map(|r| serde_json::json!({"name": r.name, "median_ms": r.median_ms, "p95_ms": r.p95_ms, "note": r.note}))
        .collect();
        v.extend(self.kernels.iter().map(|k| {
            // The milliseconds and the note of earlier versions, plus the microseconds.
            serde_json::json!({
                "name": k.name,
                "median_ms": k.median_us * 1e-3,
                "p95_ms": k.p95_us * 1e-3,
                "note": format!("{:.3} µs {}", k.median_us, kernel_note(k.sweeps, k.intervals)),
                "median_us": k.median_us,
                "p95_us": k.p95_us,
                "sweeps": k.sweeps,
                "intervals": k.intervals,
            })
        }));
        let profiles: Vec<_> = self
            .profiles
            .iter()
            .map(|p| {
                let parts: serde_json::Map<String, serde_json::Value> = p
                    .parts_us
                    .iter()
                    .map(|(n, us)| (n.to_string(), serde_json::json!(us)))
                    .collect();
                serde_json::json!({
                    "name": p.name,
                    "solves": p.solves,
                    "runs": p.runs,
                    "iterations": p.iterations,
                    "us_per_iteration": parts,
                    "total_us_per_iteration": p.total_us,
                    "median_ms": p.median_ms,
                })
            })
            .collect();
        serde_json::json!({ "benchmarks": v, "profiles": profiles, "machine": self.machine })
    }

    /// The tables of `highmpc bench`.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let m = &self.machine;
        push_line!(
            s,
            "machine: {}, {} cores, {} GiB, {}, kernels {}",
            m.cpu_model,
            m.cores,
            m.memory_gib.map_or("?".into(), |g| g.to_string()),
            m.os,
            m.kernels
        );
        s.push('\n');
        push_line!(
            s,
            "{:<34} {:>10} {:>10}  note",
            "benchmark",
            "median ms",
            "p95 ms"
        );
        for r in &self.solves {
            push_line!(
                s,
                "{:<34} {:>10.3} {:>10.3}  {}",
                r.name,
                r.median_ms,
                r.p95_ms,
                r.note
            );
        }
        if let Some(first) = self.profiles.first() {
            s.push('\n');
            push!(s, "{:<40}", "µs per Newton iteration");
            for (n, _) in &first.parts_us {
                push!(s, " {n:>13}");
            }
            push_line!(s, " {:>9}  note", "total");
            for p in &self.profiles {
                push!(s, "{:<40}", p.name);
                for (_, us) in &p.parts_us {
                    push!(s, " {us:>13.1}");
                }
                push_line!(
                s,
                " {:>9.1}  {} iterations in {} solves, median of {} runs per solve ({:.3} ms median solve, profiling on)",
                p.total_us, p.iterations, p.solves, p.runs, p.median_ms
            );
            }
        }
        s.push('\n');
        push_line!(
            s,
            "{:<34} {:>10} {:>10}  note",
            "kernel",
            "median µs",
            "p95 µs"
        );
        for k in &self.kernels {
            push_line!(
                s,
                "{:<34} {:>10.3} {:>10.3}  {}",
                k.name,
                k.median_us,
                k.p95_us,
                kernel_note(k.sweeps, k.intervals)
            );
        }
        s
    }
}
