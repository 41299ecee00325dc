//! One MPC problem, solved cold (repeatedly, for a timing), with the sensitivities of its
//! solution when asked.

use super::error::ExperimentError;
use super::stats::Quantiles;
use crate::config::Config;
use crate::solver::SensitivityInfo;
use crate::solver::{SolveReport, Start};
use crate::task::{Case, GateMpc, SensitivityName};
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
    /// The sensitivities asked for, in the order asked (`None` when none were).
    pub sensitivity: Option<CaseSensitivities>,
}

/// The derivatives of a case's solution with respect to parameter groups.
#[derive(Clone, Debug, PartialEq)]
pub struct CaseSensitivities {
    /// What the derivatives are the derivatives of (barrier parameter, active bounds).
    pub info: SensitivityInfo,
    /// One entry per group asked for.
    pub groups: Vec<GroupSensitivity>,
    /// Wall time of all of them after the solve \[ms\].
    pub ms: f64,
}

/// The derivatives with respect to one parameter group: per output, one column per component
/// of the group (one for a scalar parameter).
#[derive(Clone, Debug, PartialEq)]
pub struct GroupSensitivity {
    /// The group.
    pub name: SensitivityName,
    /// `dJ*/dp_j`.
    pub objective: Vec<f64>,
    /// `dx_k/dp_j`: `[k][component][j]`.
    pub states: Vec<[Vec<f64>; 10]>,
    /// `du_k/dp_j`: `[k][component][j]`.
    pub inputs: Vec<[Vec<f64>; 4]>,
}

/// Solves `case` with the configured MPC and solver `repeat` times (at least once) from the
/// same cold guess, then differentiates the solution with respect to `sensitivities` (a solve
/// that did not converge is then an error).
pub fn solve_case(
    cfg: &Config,
    case: &Case,
    repeat: usize,
    sensitivities: &[SensitivityName],
) -> Result<CaseSolution, ExperimentError> {
    let mut mpc = GateMpc::new(cfg.scenario.mpc.clone())?;
    let mut solver = mpc.solver(cfg.solver.clone())?;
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
    let sensitivity = if sensitivities.is_empty() {
        None
    } else {
        Some(case_sensitivities(&mpc, &mut solver, case, sensitivities)?)
    };
    Ok(CaseSolution {
        sensitivity,
        report,
        solve_ms: Quantiles::of(&mut times).median,
        states: solver.states().iter().map(|x| (*x).into()).collect(),
        inputs: solver.inputs().iter().map(|u| (*u).into()).collect(),
    })
}

fn case_sensitivities(
    mpc: &GateMpc,
    solver: &mut crate::solver::Solver<10, 4>,
    case: &Case,
    names: &[SensitivityName],
) -> Result<CaseSensitivities, ExperimentError> {
    let t = Instant::now();
    let weighting = case.weighting(mpc.config());
    let mut groups = Vec::with_capacity(names.len());
    let mut info = None;
    for &name in names {
        let (i, d) = mpc.sensitivities(solver, &case.gate, weighting, &name.parameters())?;
        info = Some(i);
        let column = |f: &dyn Fn(&crate::solver::SolutionDerivative<10, 4>) -> f64| {
            d.iter().map(f).collect::<Vec<f64>>()
        };
        let h = mpc.config().horizon;
        groups.push(GroupSensitivity {
            name,
            objective: column(&|s| s.objective),
            states: (0..=h)
                .map(|k| std::array::from_fn(|c| column(&|s| s.states[k][c])))
                .collect(),
            inputs: (0..h)
                .map(|k| std::array::from_fn(|c| column(&|s| s.inputs[k][c])))
                .collect(),
        });
    }
    Ok(CaseSensitivities {
        info: info.expect("at least one group"),
        groups,
        ms: t.elapsed().as_secs_f64() * 1e3,
    })
}
