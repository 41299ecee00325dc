//! One controller's statistics over flown episodes, on the single gate or a track: one report
//! type ([`ControllerReport`]), one summary ([`summarize`]) and one Markdown table
//! ([`markdown_table`]). A start passes when every gate of its track is passed.

use super::stats::{wilson_interval, Quantiles, Z95};
use super::tuning::TuningResult;
use crate::solver::StatusCounts;
use crate::task::mpc::{components_at_bounds, MpcConfig};
use crate::task::sim::{GATE_HALF_HEIGHT, GATE_HALF_WIDTH};
use crate::task::track::sim::TrackEpisode;
use std::collections::BTreeMap;

/// One gate's statistics over a controller's episodes.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct GateReport {
    /// The gate's index.
    pub gate: usize,
    /// Episodes that passed it.
    pub passes: usize,
    /// Their fraction.
    pub pass_rate: f64,
    /// Wilson 95 % interval.
    pub pass_rate_ci95: [f64; 2],
    /// Miss distance where its plane was crossed \[m\].
    pub miss_m: Quantiles,
    /// Episodes that never reached its plane.
    pub no_crossing: usize,
}

/// One controller's statistics over an evaluation's episodes (the single gate is the one-gate
/// track: its pass is its gate's).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ControllerReport {
    /// Controller name.
    pub name: String,
    /// Episodes flown.
    pub episodes: usize,
    /// Episodes that passed every gate.
    pub all_gates_passed: usize,
    /// Fraction of episodes that passed every gate's opening.
    pub pass_rate: f64,
    /// Wilson 95 % interval of the pass rate `[lo, hi]`.
    pub pass_rate_ci95: [f64; 2],
    /// Per gate, in track order.
    pub gates: Vec<GateReport>,
    /// The pass rate when every opening is scaled by each factor 0.1, 0.2, …, 1.0 (both sides):
    /// `(scale, pass rate)`; 1.0 is `pass_rate`.
    pub pass_rate_by_tolerance: Vec<(f64, f64)>,
    /// The solves that failed, by status (`max_iterations`, `line_search_failed`, …).
    pub failures_by_status: BTreeMap<String, usize>,
    /// Distance from the gate centre at every gate plane crossed, all gates pooled \[m\].
    pub miss_m: Quantiles,
    /// Episodes that never reached some gate's plane.
    pub no_crossing: usize,
    /// The episodes that did not pass, by their index among the evaluation's starts (0-based,
    /// ascending): with two controllers on the same starts, which starts each one missed. `fly
    /// --seed S --episode I` (with `--track T` on a track) flies episode `I` of `eval --seed S`
    /// again.
    pub failed_episodes: Vec<usize>,
    /// Time of the last gate's crossing \[s\] (episodes that reached every gate's plane).
    pub crossing_time_s: Quantiles,
    /// Final distance to the goal hover position \[m\].
    pub final_goal_distance_m: Quantiles,
    /// Fraction of applied input components at a bound (within 1e-6).
    pub at_bounds_fraction: f64,
    /// Steps whose MPC solve failed (fallback applied).
    pub failures: usize,
    /// Steps whose warm solve failed and a cold restart recovered (not in `failures`).
    pub recovered_by_cold_restart: usize,
    /// MPC solve time per step \[ms\].
    pub solve_ms: Quantiles,
    /// Whole-step latency (policy + MPC) \[ms\].
    pub step_ms: Quantiles,
    /// Policy time per step \[ms\].
    pub policy_ms: Quantiles,
    /// `heuristic:tuned` only: the `V` \[m/s\] it was tuned to (on starts of its own) and flew.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tuned_speed: Option<f64>,
    /// `heuristic:tuned` only: its tuning (grid, passes per `V`, seed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tuning: Option<TuningResult>,
}

/// The statistics of a controller named `name` over its `episodes` (every one of the same
/// track), the inputs' bounds those of `mpc`, the distances to `goal`.
pub fn summarize(
    name: String,
    mpc: &MpcConfig,
    goal: &[f64; 3],
    episodes: &[TrackEpisode],
) -> ControllerReport {
    let n = episodes.len();
    let rate = |k: usize| k as f64 / n.max(1) as f64;
    let gates = episodes.first().map_or(0, |e| e.crossings.len());
    let gate_reports = (0..gates)
        .map(|g| {
            let crossings = episodes.iter().map(|e| e.crossings[g]);
            let passes = crossings.clone().filter(|c| c.is_some_and(|c| c.passed));
            let passes = passes.count();
            let mut miss: Vec<f64> = crossings.clone().flatten().map(|c| c.miss).collect();
            GateReport {
                gate: g,
                passes,
                pass_rate: rate(passes),
                pass_rate_ci95: wilson_interval(passes, n, Z95),
                miss_m: Quantiles::of(&mut miss),
                no_crossing: crossings.filter(Option::is_none).count(),
            }
        })
        .collect();
    let scales: Vec<f64> = (1..=10).map(|i| i as f64 / 10.0).collect();
    let mut passes_at = vec![0usize; scales.len()];
    let (mut miss, mut crossing, mut goal_m) = (Vec::new(), Vec::new(), Vec::new());
    let (mut solve, mut step, mut policy) = (Vec::new(), Vec::new(), Vec::new());
    let (mut passes, mut no_crossing, mut at_bound, mut inputs) = (0, 0, 0, 0);
    let mut statuses = StatusCounts::default();
    let mut failed_episodes = Vec::new();
    for (i, ep) in episodes.iter().enumerate() {
        let crossings = &ep.crossings;
        miss.extend(crossings.iter().flatten().map(|c| c.miss));
        if ep.all_passed() {
            passes += 1;
        } else {
            failed_episodes.push(i);
        }
        match crossings.iter().copied().collect::<Option<Vec<_>>>() {
            Some(all) => {
                if let Some(last) = all.last() {
                    crossing.push(last.time);
                }
                for (k, s) in passes_at.iter_mut().zip(&scales) {
                    let inside = all.iter().all(|c| {
                        c.across.abs() <= s * GATE_HALF_WIDTH
                            && c.along.abs() <= s * GATE_HALF_HEIGHT
                    });
                    *k += usize::from(inside);
                }
            }
            None => no_crossing += 1,
        }
        let q = ep.final_quad();
        let d =
            ((q[0] - goal[0]).powi(2) + (q[1] - goal[1]).powi(2) + (q[2] - goal[2]).powi(2)).sqrt();
        goal_m.push(d);
        statuses.merge(&ep.statuses);
        let steps = (ep.inputs.iter())
            .zip(&ep.solve_times)
            .zip(&ep.policy_times);
        for ((u, solve_time), policy_time) in steps {
            let (ms, pm) = (
                solve_time.as_secs_f64() * 1e3,
                policy_time.as_secs_f64() * 1e3,
            );
            solve.push(ms);
            policy.push(pm);
            step.push(ms + pm);
            inputs += 4;
            at_bound += components_at_bounds(u, mpc);
        }
    }
    ControllerReport {
        name,
        episodes: n,
        all_gates_passed: passes,
        pass_rate: rate(passes),
        pass_rate_ci95: wilson_interval(passes, n, Z95),
        gates: gate_reports,
        pass_rate_by_tolerance: (scales.iter().zip(&passes_at))
            .map(|(s, k)| (*s, rate(*k)))
            .collect(),
        failures_by_status: statuses.failures_by_status(),
        miss_m: Quantiles::of(&mut miss),
        no_crossing,
        failed_episodes,
        crossing_time_s: Quantiles::of(&mut crossing),
        final_goal_distance_m: Quantiles::of(&mut goal_m),
        at_bounds_fraction: at_bound as f64 / inputs.max(1) as f64,
        failures: episodes.iter().map(|e| e.failures).sum(),
        recovered_by_cold_restart: episodes.iter().map(|e| e.recovered).sum(),
        solve_ms: Quantiles::of(&mut solve),
        step_ms: Quantiles::of(&mut step),
        policy_ms: Quantiles::of(&mut policy),
        tuned_speed: None,
        tuning: None,
    }
}

/// The evaluation as a Markdown table, one row per controller; on a track of several gates
/// each gate's pass rate and median miss too. The tuning of each tuned controller follows it.
pub fn markdown_table(reports: &[ControllerReport]) -> String {
    let gates = reports.first().map_or(0, |r| r.gates.len());
    let per_gate = if gates > 1 { gates } else { 0 };
    let mut s = String::from("| controller | episodes | pass rate [95 % CI] |");
    for g in 0..per_gate {
        s += &format!(" gate {g} pass | gate {g} miss median [m] |");
    }
    s += " miss median / p95 [m] | no crossing | crossing time [s] | final goal dist. [m] | inputs at bound | solver failures | solve ms median / p95 | step ms median / p95 |\n|---|---|---|";
    s += &"---|---|".repeat(per_gate);
    s += "---|---|---|---|---|---|---|---|\n";
    for r in reports {
        let name = match r.tuned_speed {
            Some(v) => format!("{} (V = {v})", r.name),
            None => r.name.clone(),
        };
        s += &format!(
            "| {} | {} | {:.1} % [{:.1}, {:.1}] |",
            name,
            r.episodes,
            100.0 * r.pass_rate,
            100.0 * r.pass_rate_ci95[0],
            100.0 * r.pass_rate_ci95[1],
        );
        for g in r.gates.iter().take(per_gate) {
            s += &format!(" {:.1} % | {:.3} |", 100.0 * g.pass_rate, g.miss_m.median);
        }
        s += &format!(
            " {:.3} / {:.3} | {} | {:.2} | {:.2} | {:.1} % | {} | {:.3} / {:.3} | {:.3} / {:.3} |\n",
            r.miss_m.median,
            r.miss_m.p95,
            r.no_crossing,
            r.crossing_time_s.median,
            r.final_goal_distance_m.median,
            100.0 * r.at_bounds_fraction,
            r.failures,
            r.solve_ms.median,
            r.solve_ms.p95,
            r.step_ms.median,
            r.step_ms.p95,
        );
    }
    // The tuning of each tuned controller below the table: which V it chose, and from what.
    for t in reports.iter().filter_map(|r| r.tuning.as_ref()) {
        s += "\n";
        s += &t.markdown();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::SolveStatus;
    use crate::task::mpc::{Input, State};
    use crate::task::sim::Crossing;
    use crate::task::track::sim::GateCrossing;
    use std::time::Duration;

    fn crossing(time: f64, across: f64, along: f64) -> GateCrossing {
        let passed = across.abs() <= GATE_HALF_WIDTH && along.abs() <= GATE_HALF_HEIGHT;
        let miss = across.hypot(along);
        Some(Crossing {
            time,
            across,
            along,
            miss,
            passed,
        })
    }

    fn episode(crossings: Vec<GateCrossing>, final_x: f64) -> TrackEpisode {
        let mut statuses = StatusCounts::default();
        statuses.add(SolveStatus::Converged);
        statuses.add(SolveStatus::MaxIterations);
        let mut last = State::zeros();
        last[0] = final_x;
        TrackEpisode {
            crossings,
            trajectory: vec![State::zeros(), last],
            gate_trajectory: Vec::new(),
            decisions: Vec::new(),
            alphas: Vec::new(),
            inputs: vec![Input::zeros(), Input::zeros()],
            failures: 1,
            statuses,
            solve_times: vec![Duration::from_millis(1), Duration::from_millis(3)],
            policy_times: vec![Duration::ZERO, Duration::from_millis(1)],
            recovered: 0,
            iterations: 10,
            period: 0.02,
            step_statuses: vec![SolveStatus::Converged, SolveStatus::MaxIterations],
            step_iterations: vec![4, 6],
            plans: Vec::new(),
        }
    }

    #[test]
    fn a_start_passes_when_it_passes_every_gate() {
        let episodes = [
            // Both gates, the second at half the opening.
            episode(vec![crossing(1.0, 0.1, 0.0), crossing(2.5, 0.2, 0.0)], 3.0),
            // The second gate missed.
            episode(vec![crossing(1.2, 0.0, 0.1), crossing(2.0, 0.9, 0.0)], 4.0),
            // The second gate's plane never reached.
            episode(vec![crossing(1.1, 0.0, 0.0), None], 5.0),
        ];
        let r = summarize("x".into(), &MpcConfig::default(), &[0.0; 3], &episodes);
        assert_eq!((r.episodes, r.all_gates_passed), (3, 1));
        assert_eq!(r.failed_episodes, vec![1, 2]);
        assert_eq!(r.gates[0].passes, 3);
        assert_eq!((r.gates[1].passes, r.gates[1].no_crossing), (1, 1));
        assert_eq!(r.no_crossing, 1);
        // The last gate's crossing, of the two episodes that reached every plane.
        assert_eq!(r.crossing_time_s.median, 2.25);
        // At half the opening only the first episode is inside both (0.2 <= 0.25).
        assert_eq!(r.pass_rate_by_tolerance[4], (0.5, 1.0 / 3.0));
        assert_eq!(r.pass_rate_by_tolerance[9].1, r.pass_rate);
        assert_eq!(r.final_goal_distance_m.median, 4.0);
        assert_eq!((r.failures, r.failures_by_status["max_iterations"]), (3, 3));
        assert_eq!((r.solve_ms.median, r.step_ms.p95), (2.0, 4.0));
        let table = markdown_table(&[r]);
        assert!(table.contains("| gate 1 pass |"), "{table}");
        assert!(table
            .lines()
            .nth(2)
            .unwrap()
            .starts_with("| x | 3 | 33.3 % ["));
    }
}
