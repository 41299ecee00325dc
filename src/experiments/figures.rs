//! The experiments' figures: their data turned into the plot module's plain series.

use super::error::{create_dir, ExperimentError};
use super::search::{self, GateSearch, GateSearchOutcome, Plan, RewardCurve, FIGURE_BETAS};
use crate::config::Config;
use crate::plot::{
    flight_gif, flight_panels, learning_curves, planned_trajectories, Flight, GateSeries,
    LearningCurve, PlanSeries, PlotError, PolicyTrace,
};
use crate::plot::{TrackFlight, TrackGates};
use crate::policy::SearchResult;
use crate::task::euler_zyx;
use crate::task::track::TrackMpc;
use crate::task::track::{Track, TrackEpisode};
use std::path::Path;

/// Writes `learning_curves` (the curves, and the distribution of `result`'s policy) and
/// `planned_trajectories` (the plans against the gate, `t_tra` marked), PNG and SVG, into `dir`.
pub fn write_search_figures(
    dir: &Path,
    mpc: &TrackMpc,
    curves: &[RewardCurve],
    result: &SearchResult,
    plans: &[Plan],
    t_tra: f64,
) -> Result<(), PlotError> {
    let curves: Vec<LearningCurve> = curves
        .iter()
        .map(|c| LearningCurve {
            label: format!("β0 = {}", c.beta0),
            mean: c.mean.clone(),
            std: c.std.clone(),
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
    learning_curves(&dir.join("learning_curves"), &curves, Some(&trace))?;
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
}

/// Fig. 3 and Fig. 4 of the paper for a finished search, into `dir` (created): learning curves
/// ([`FIGURE_BETAS`] × `seeds` seeds) with the policy's distribution, and the planned
/// trajectories of High-MPC and standard MPC. Returns the curves.
pub fn search_figures(
    cfg: &Config,
    search: &GateSearch,
    outcome: &GateSearchOutcome,
    seeds: u64,
    dir: &Path,
) -> Result<Vec<RewardCurve>, ExperimentError> {
    create_dir(dir)?;
    let curves = search::learning_curves(
        &outcome.mpc,
        &cfg.solver,
        &search.case,
        &outcome.settings,
        search.reward,
        outcome.decision,
        &FIGURE_BETAS,
        seeds,
    )?;
    write_search_figures(
        dir,
        &outcome.mpc,
        &curves,
        &outcome.result,
        &outcome.traversal.plans,
        outcome.t_tra,
    )?;
    Ok(curves)
}

/// A single-gate episode (the one-gate track's; its gate the first) as the plot module's
/// [`Flight`].
pub fn flight_of(mpc: &TrackMpc, ep: &TrackEpisode, title: &str) -> Flight {
    let pend = &mpc.config().pendulum;
    let mut f = Flight {
        title: title.to_string(),
        pivot: pend.pivot,
        gate_width: 2.0 * crate::task::sim::GATE_HALF_WIDTH,
        gate_height: 2.0 * crate::task::sim::GATE_HALF_HEIGHT,
        crossing_time: ep.crossing().map(|c| c.time),
        passed: Some(ep.all_passed()),
        ..Flight::default()
    };
    for s in ep.step_records() {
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

/// Writes an episode's animation (`<stem>.gif`) and panels (`<stem>_panels.png/.svg`) into
/// `dir`.
pub fn write_flight(dir: &Path, stem: &str, flight: &Flight) -> Result<(), PlotError> {
    flight_gif(&dir.join(format!("{stem}.gif")), flight, 2)?;
    flight_panels(&dir.join(format!("{stem}_panels")), flight)
}

/// A flight's path and where it crossed each gate's plane, for [`track_flights`](crate::plot::track_flights).
pub fn track_flight(
    track: &Track,
    episode: &TrackEpisode,
    label: String,
    step: f64,
) -> TrackFlight {
    let pos: Vec<[f64; 3]> = episode
        .trajectory
        .iter()
        .map(|q| [q[0], q[1], q[2]])
        .collect();
    let at = |time: f64| -> Option<[f64; 3]> {
        let s = time / step;
        let k = (s.floor() as usize).min(pos.len().checked_sub(1)?);
        let (a, b) = (pos[k], pos[(k + 1).min(pos.len() - 1)]);
        let f = (s - k as f64).clamp(0.0, 1.0);
        Some([0, 1, 2].map(|i| a[i] + f * (b[i] - a[i])))
    };
    let crossings = track
        .gates
        .iter()
        .zip(&episode.crossings)
        .map(|(_, c)| c.and_then(|c| at(c.time)))
        .collect();
    TrackFlight {
        label,
        pos,
        crossings,
    }
}

/// Every gate's centre along `episode`, and the goal, for [`track_flights`](crate::plot::track_flights).
pub fn track_gates(track: &Track, episode: &TrackEpisode) -> TrackGates {
    TrackGates {
        centres: track
            .gates
            .iter()
            .enumerate()
            .map(|(i, g)| {
                episode
                    .gate_trajectory
                    .iter()
                    .filter_map(|states| states.get(i))
                    .map(|s| {
                        let c = g.position(s);
                        [c[0], c[1], c[2]]
                    })
                    .collect()
            })
            .collect(),
        goal: track.goal,
    }
}
