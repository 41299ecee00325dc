//! Figures of the commands: data from the library turned into the plot module's plain series.

use super::search::{run_search, Plan};
use super::CliError;
use highmpc::plot::{
    flight_gif, flight_panels, learning_curves, planned_trajectories, Flight, GateSeries,
    LearningCurve, PlanSeries, PolicyTrace,
};
use highmpc::policy::{SearchResult, SearchSettings};
use highmpc::solver::SolverSettings;
use highmpc::task::{euler_zyx, Case, DecisionKind, EpisodeResult, GateMpc, RewardKind};
use std::path::Path;

fn plot_err(e: highmpc::plot::PlotError) -> CliError {
    CliError::internal(e.to_string())
}

/// One learning curve: β0, mean reward per iteration, its std over seeds.
pub type CurveData = (f64, Vec<f64>, Vec<f64>);

/// Learning curves of Algorithm 1: mean reward per iteration, mean ± std over `seeds` seeds,
/// for each β0; returns `(β0, mean, std)` per curve.
#[allow(clippy::too_many_arguments)]
pub fn learning_curve_data(
    mpc: &GateMpc,
    solver: &SolverSettings,
    case: &Case,
    settings: &SearchSettings,
    reward: RewardKind,
    decision: DecisionKind,
    betas: &[f64],
    seeds: u64,
) -> Result<Vec<CurveData>, CliError> {
    let mut out = Vec::new();
    for &beta0 in betas {
        let mut runs: Vec<Vec<f64>> = Vec::new();
        for seed in 0..seeds {
            let s = SearchSettings {
                beta0,
                seed,
                ..settings.clone()
            };
            let (r, _) = run_search(mpc, solver, case, &s, reward, decision)?;
            runs.push(r.iterations.iter().map(|i| i.mean_reward).collect());
        }
        let len = runs.iter().map(|r| r.len()).min().unwrap_or(0);
        let mut mean = vec![0.0; len];
        let mut std = vec![0.0; len];
        for i in 0..len {
            let n = runs.len() as f64;
            let m = runs.iter().map(|r| r[i]).sum::<f64>() / n;
            let v = runs.iter().map(|r| (r[i] - m).powi(2)).sum::<f64>() / n;
            mean[i] = m;
            std[i] = v.sqrt();
        }
        out.push((beta0, mean, std));
    }
    Ok(out)
}

/// Fig. 3 and Fig. 4 of the paper for a search: learning curves (7 seeds, β0 ∈ {1, 3, 5}) with
/// the policy's distribution, and the planned trajectories of High-MPC and standard MPC.
#[allow(clippy::too_many_arguments)]
pub fn search_figures(
    dir: &Path,
    mpc: &GateMpc,
    solver: &SolverSettings,
    case: &Case,
    settings: &SearchSettings,
    reward: RewardKind,
    decision: DecisionKind,
    result: &SearchResult,
    plans: &[Plan],
    t_tra: f64,
) -> Result<(), CliError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| CliError::input(format!("{}: cannot create: {e}", dir.display())))?;
    let curves = learning_curve_data(
        mpc,
        solver,
        case,
        settings,
        reward,
        decision,
        &[1.0, 3.0, 5.0],
        7,
    )?;
    write_search_figures(dir, mpc, &curves, result, plans, t_tra)
}

/// Writes `learning_curves` and `planned_trajectories` (PNG and SVG) into `dir`.
pub fn write_search_figures(
    dir: &Path,
    mpc: &GateMpc,
    curves: &[CurveData],
    result: &SearchResult,
    plans: &[Plan],
    t_tra: f64,
) -> Result<(), CliError> {
    let curves: Vec<LearningCurve> = curves
        .iter()
        .map(|(b, m, s)| LearningCurve {
            label: format!("β0 = {b}"),
            mean: m.clone(),
            std: s.clone(),
        })
        .collect();
    let trace = PolicyTrace {
        mu: result.iterations.iter().map(|r| r.mu[0]).collect(),
        sigma: result
            .iterations
            .iter()
            .map(|r| r.sigma[0][0].max(0.0).sqrt())
            .collect(),
        samples: result
            .iterations
            .iter()
            .map(|r| r.samples.iter().map(|z| z[0]).collect())
            .collect(),
    };
    learning_curves(&dir.join("learning_curves"), &curves, Some(&trace)).map_err(plot_err)?;
    let dt = mpc.config().dt;
    let series: Vec<PlanSeries> = plans
        .iter()
        .zip(["High-MPC", "standard MPC"])
        .map(|(p, label)| PlanSeries {
            label: label.into(),
            t: (0..p.states.len()).map(|k| k as f64 * dt).collect(),
            pos: p.states.iter().map(|x| [x[0], x[1], x[2]]).collect(),
            t_input: (0..p.inputs.len()).map(|k| k as f64 * dt).collect(),
            input: p.inputs.clone(),
        })
        .collect();
    let gate = GateSeries {
        t: (0..plans[0].gate.len()).map(|k| k as f64 * dt).collect(),
        pos: plans[0].gate.clone(),
    };
    let cfg = mpc.config();
    planned_trajectories(
        &dir.join("planned_trajectories"),
        &series,
        &gate,
        (cfg.input_lower, cfg.input_upper),
        Some(t_tra),
    )
    .map_err(plot_err)
}

/// A closed-loop episode as the plot module's [`Flight`].
pub fn flight_of(mpc: &GateMpc, ep: &EpisodeResult, title: &str) -> Flight {
    let pend = &mpc.config().pendulum;
    let mut f = Flight {
        title: title.to_string(),
        pivot: pend.pivot,
        gate_width: 2.0 * highmpc::task::sim::GATE_HALF_WIDTH,
        gate_height: 2.0 * highmpc::task::sim::GATE_HALF_HEIGHT,
        crossing_time: ep.crossing.map(|c| c.time),
        passed: Some(ep.passed()),
        ..Flight::default()
    };
    for s in &ep.steps {
        let q = [s.quad[3], s.quad[4], s.quad[5], s.quad[6]];
        f.t.push(s.t);
        f.quad_pos.push([s.quad[0], s.quad[1], s.quad[2]]);
        f.quad_vel.push([s.quad[7], s.quad[8], s.quad[9]]);
        f.quad_euler.push(euler_zyx(q));
        f.quad_quat.push(q);
        f.input
            .push([s.input[0], s.input[1], s.input[2], s.input[3]]);
        f.gate_pos.push(pend.position(&s.gate).into());
        f.gate_vel.push(pend.velocity(&s.gate).into());
        f.gate_theta.push(s.gate[0]);
        f.plans
            .push(s.plan.iter().map(|x| [x[0], x[1], x[2]]).collect());
    }
    f
}

/// Writes an episode's animation (`<stem>.gif`) and panels (`<stem>_panels.png/.svg`).
pub fn write_flight(dir: &Path, stem: &str, flight: &Flight) -> Result<(), CliError> {
    flight_gif(&dir.join(format!("{stem}.gif")), flight, 2).map_err(plot_err)?;
    flight_panels(&dir.join(format!("{stem}_panels")), flight).map_err(plot_err)
}
