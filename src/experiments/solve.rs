//! One MPC problem, solved cold (repeatedly, for a timing).

use super::error::ExperimentError;
use super::stats::Quantiles;
use crate::config::Config;
use crate::solver::{SolveReport, Start};
use crate::task::{Case, GateMpc};
use std::time::Instant;

/// The result of [`solve_case`].
#[derive(Clone, Debug, PartialEq)]
pub struct CaseSolution {
    /// The last solve's report (status, objective, iterations, KKT residuals, time split).
    pub report: SolveReport,
    /// Median wall time of the solves \[ms\].
    pub solve_ms: f64,
    /// Planned states `x_0 … x_H`.
    pub states: Vec<[f64; 10]>,
    /// Planned inputs `u_0 … u_{H−1}`.
    pub inputs: Vec<[f64; 4]>,
}

/// Solves `case` with the configured MPC and solver `repeat` times (at least once) from the
/// same cold guess.
pub fn solve_case(
    cfg: &Config,
    case: &Case,
    repeat: usize,
) -> Result<CaseSolution, ExperimentError> {
    let mut mpc = GateMpc::new(cfg.mpc_config())?;
    let mut solver = mpc.solver(cfg.solver_settings())?;
    let weighting = case.weighting(mpc.config());
    mpc.set_problem(&case.quad, &case.gate, weighting);
    let mut times = Vec::with_capacity(repeat.max(1));
    let mut report = None;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        let r = solver.solve(mpc.ocp(), Start::Cold)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        report = Some(r);
    }
    let report = report.expect("at least one solve");
    Ok(CaseSolution {
        report,
        solve_ms: Quantiles::of(&mut times).median,
        states: solver.states().iter().map(|x| (*x).into()).collect(),
        inputs: solver.inputs().iter().map(|u| (*u).into()).collect(),
    })
}
