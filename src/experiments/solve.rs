//! One MPC problem, solved cold (repeatedly, for a timing), with the sensitivities of its
//! solution when asked.

use super::error::ExperimentError;
use super::stats::Quantiles;
use crate::config::Config;
use crate::solver::SensitivityInfo;
use crate::solver::{SolveReport, Start};
use crate::task::track::TrackMpc;
use crate::task::{Case, GateState, Mode, SensitivityName, State, TrackWeighting};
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
    /// The gates ahead the problem weighed (a gate group's columns: per gate).
    pub gates: usize,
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
    let mut mpc = TrackMpc::single_gate(&cfg.scenario.mpc)?;
    let decision = case.decision();
    let gates = [case.gate];
    let problem = (
        &case.quad,
        &gates[..],
        decision.weighting(mpc.config().alpha),
    );
    solve_problem(cfg, &mut mpc, problem, repeat, sensitivities)
}

/// A start of a track and the decision to solve it with.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackCase {
    /// The quadrotor's state.
    pub quad: State,
    /// Every gate's state.
    pub gates: Vec<GateState>,
    /// One traversal time per gate ahead \[s\] (High-MPC).
    pub traversal_times: Vec<f64>,
}

impl TrackCase {
    /// The case at `start` on `track` with `traversal_times` (`None`: the distance/speed
    /// heuristic's at 3 m/s), checked: one time per gate ahead, each in `[0, 2T]`.
    pub fn new(
        cfg: &Config,
        track: &crate::task::track::Track,
        (quad, gates): (State, Vec<GateState>),
        traversal_times: Option<Vec<f64>>,
    ) -> Result<Self, ExperimentError> {
        let mpc = TrackMpc::new(&cfg.scenario.mpc, track)?;
        let heuristic = crate::task::track::HeuristicPolicy::default();
        let times = traversal_times.unwrap_or_else(|| heuristic.times(&mpc, &quad, &gates, 0));
        let (ahead, t_max) = (mpc.decision_dim(0), mpc.config().max_traversal_time());
        let list = |v: &[f64]| {
            let items: Vec<String> = v.iter().map(|t| t.to_string()).collect();
            items.join(",")
        };
        if times.len() != ahead {
            let expected = format!(
                "one traversal time per gate ahead ({ahead} on {})",
                track.name
            );
            return Err(ExperimentError::setting("t_tra", list(&times), &expected));
        }
        if let Some(t) = times
            .iter()
            .find(|t| !(t.is_finite() && (0.0..=t_max).contains(*t)))
        {
            let expected = format!("times in [0, {t_max}] s (twice the horizon)");
            return Err(ExperimentError::setting("t_tra", t, &expected));
        }
        Ok(Self {
            quad,
            gates,
            traversal_times: times,
        })
    }
}

/// [`solve_case`] on `track` from `case` (its first gate ahead the track's first), High-MPC at
/// the case's traversal times; its sensitivities have one column per gate ahead.
pub fn solve_track_case(
    cfg: &Config,
    track: &crate::task::track::Track,
    case: &TrackCase,
    repeat: usize,
    sensitivities: &[SensitivityName],
) -> Result<CaseSolution, ExperimentError> {
    let mut mpc = TrackMpc::new(&cfg.scenario.mpc, track)?;
    let weighting = TrackWeighting::High {
        traversal_times: &case.traversal_times,
        alpha: mpc.config().alpha,
    };
    let problem = (&case.quad, &case.gates[..], weighting);
    solve_problem(cfg, &mut mpc, problem, repeat, sensitivities)
}

/// Solves `(quad, gates, weighting)` `repeat` times cold, then differentiates the solution.
fn solve_problem(
    cfg: &Config,
    mpc: &mut TrackMpc,
    (quad, gates, weighting): (&State, &[GateState], TrackWeighting),
    repeat: usize,
    sensitivities: &[SensitivityName],
) -> Result<CaseSolution, ExperimentError> {
    let mut solver = mpc.solver(cfg.solver.clone())?;
    mpc.set_problem(quad, gates, 0, weighting);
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
        Some(case_sensitivities(
            mpc,
            &mut solver,
            weighting,
            sensitivities,
        )?)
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
    mpc: &TrackMpc,
    solver: &mut crate::solver::Solver<10, 4>,
    weighting: TrackWeighting,
    names: &[SensitivityName],
) -> Result<CaseSensitivities, ExperimentError> {
    let t = Instant::now();
    let mut groups = Vec::with_capacity(names.len());
    let mut info = None;
    for &name in names {
        let gates = mpc.gates_weighed().1;
        let parameters = name.parameters(gates);
        let (i, d) = mpc.sensitivities(solver, weighting, &parameters)?;
        info = Some(i);
        let column = |f: &dyn Fn(&crate::solver::SolutionDerivative<10, 4>) -> f64| {
            d.iter().map(f).collect::<Vec<f64>>()
        };
        let h = mpc.config().horizon;
        groups.push(GroupSensitivity {
            name,
            gates,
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

impl CaseSolution {
    /// The JSON of `highmpc solve --json`.
    pub fn json(&self, cfg: &Config, case: &Case) -> serde_json::Value {
        self.json_of(cfg, [("case", case.to_json())])
    }

    /// The JSON of `highmpc solve --track NAME --json`: [`CaseSolution::json`]'s fields with
    /// the track, its start and the traversal times in place of the case.
    pub fn track_json(
        &self,
        cfg: &Config,
        track: &crate::task::track::Track,
        case: &TrackCase,
    ) -> serde_json::Value {
        let start = (case.quad, case.gates.clone());
        self.json_of(
            cfg,
            [
                ("track", track.name.clone().into()),
                ("start", super::track::start_json(&start)),
                ("traversal_times", serde_json::json!(case.traversal_times)),
            ],
        )
    }

    fn json_of<const N: usize>(
        &self,
        cfg: &Config,
        problem: [(&str, serde_json::Value); N],
    ) -> serde_json::Value {
        let (report, solution, solve_ms) = (&self.report, self, self.solve_ms);
        let x: Vec<&[f64]> = self.states.iter().map(|v| v.as_slice()).collect();
        let u: Vec<&[f64]> = self.inputs.iter().map(|v| v.as_slice()).collect();
        let t = &report.timing;
        let out = serde_json::json!({
            "status": report.status.as_str(),
            "objective": report.objective,
            "iterations": report.iterations,
            "solve_ms": solve_ms,
            "u0": solution.inputs[0].as_slice(),
            "x": x,
            "u": u,
            "kkt": report.kkt,
            "timing_ms": {
                "derivatives": t.derivatives.as_secs_f64() * 1e3,
                "linear_algebra": t.linear_algebra.as_secs_f64() * 1e3,
                "line_search": t.line_search.as_secs_f64() * 1e3,
                "total": t.total.as_secs_f64() * 1e3,
            },
            "config": cfg.to_toml(),
        });
        let mut out = out;
        for (key, value) in problem {
            out[key] = value;
        }
        if let Some(sens) = &solution.sensitivity {
            let groups: serde_json::Map<String, serde_json::Value> = sens
                .groups
                .iter()
                .map(|g| (g.name.as_str().to_string(), group_json(g)))
                .collect();
            out["sensitivity"] = groups.into();
            out["sensitivity_info"] = serde_json::json!({
                "barrier": sens.info.barrier,
                "active_bounds": sens.info.active_bounds,
                "weakly_active_bounds": sens.info.weakly_active_bounds,
                "ms": sens.ms,
            });
        }
        out
    }

    /// The plain-text summary of `highmpc solve` (`repeat`: the solves the time is the median of).
    pub fn text(&self, case: &Case, repeat: u32) -> String {
        let mode = match case.mode {
            Mode::High => "High-MPC",
            Mode::Standard => "standard MPC",
        };
        self.text_of(&format!("{mode}, t_tra = {} s", case.t_tra), repeat)
    }

    /// The plain-text summary of `highmpc solve --track NAME`.
    pub fn track_text(
        &self,
        track: &crate::task::track::Track,
        case: &TrackCase,
        repeat: u32,
    ) -> String {
        let times: Vec<String> = case
            .traversal_times
            .iter()
            .map(|t| format!("{t}"))
            .collect();
        let header = format!(
            "track {}, High-MPC, traversal times ({}) s",
            track.name,
            times.join(", ")
        );
        self.text_of(&header, repeat)
    }

    fn text_of(&self, header: &str, repeat: u32) -> String {
        let (report, solution, solve_ms, mut s) =
            (&self.report, self, self.solve_ms, String::new());
        push_line!(s, "{header}");
        push_line!(s, "status      {}", report.status.as_str());
        push_line!(s, "objective   {:.8}", report.objective);
        push_line!(s, "iterations  {}", report.iterations);
        push_line!(
            s,
            "KKT         stationarity {:.1e}, defects {:.1e}, complementarity {:.1e}",
            report.kkt.stationarity,
            report.kkt.defects,
            report.kkt.complementarity
        );
        push_line!(s, "solve time  {solve_ms:.3} ms (median of {})", repeat);
        let u0 = solution.inputs[0];
        push_line!(
            s,
            "u0          c = {:.5} m/s², ω = ({:.5}, {:.5}, {:.5}) rad/s",
            u0[0],
            u0[1],
            u0[2],
            u0[3]
        );
        let xh = solution.states[solution.states.len() - 1];
        push_line!(
            s,
            "x_H         p = ({:.3}, {:.3}, {:.3}) m",
            xh[0],
            xh[1],
            xh[2]
        );
        if let Some(sens) = &solution.sensitivity {
            push_line!(
                s,
            "sensitivities ({:.3} ms; at barrier μ = {:.0e}, {} inputs held at a bound, {} weakly active)",
            sens.ms, sens.info.barrier, sens.info.active_bounds, sens.info.weakly_active_bounds
        );
            for g in &sens.groups {
                let labels = g.name.labels(g.gates);
                for (j, label) in labels.iter().enumerate() {
                    let du0: Vec<String> = g.inputs[0]
                        .iter()
                        .map(|c| format!("{:+.4e}", c[j]))
                        .collect();
                    push_line!(
                        s,
                        "  d/d{label:<10} dJ* {:+.6e}   du0 [{}]",
                        g.objective[j],
                        du0.join(", ")
                    );
                }
            }
        }
        s
    }
}

/// A group's derivatives as JSON: a scalar parameter's outputs as the outputs' own shape, a
/// vector parameter's with one column per component.
fn group_json(g: &GroupSensitivity) -> serde_json::Value {
    let vector = g.name.is_vector(g.gates);
    let cell = |v: &Vec<f64>| match vector {
        true => serde_json::json!(v),
        false => serde_json::json!(v[0]),
    };
    let rows = |r: &[Vec<f64>]| r.iter().map(cell).collect::<Vec<_>>();
    serde_json::json!({
        "objective": cell(&g.objective),
        "u0": rows(&g.inputs[0]),
        "x": g.states.iter().map(|x| rows(x)).collect::<Vec<_>>(),
        "u": g.inputs.iter().map(|u| rows(u)).collect::<Vec<_>>(),
    })
}
