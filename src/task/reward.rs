//! What scores a plan (docs/problem.md §5): the reward's kind, what the decision holds, and how
//! a planned trajectory meets its gate. The reward itself is [`crate::task::track::track_reward`],
//! the episode [`crate::task::track::TrackRewardOracle`].

use super::mpc::State;
use super::track::TrackMpc;

/// Which reward scores a planned trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardKind {
    /// The paper's (**used**): `−Σ_j (|Δx| + |Δy| + |Δz|)` over nodes `j*−5 … j*+4`.
    Paper,
    /// The reference code's: `−‖ΔP‖_F` (Frobenius norm of position differences) over nodes
    /// `j*−10 … j*+4`.
    Reference,
}

impl crate::param::Schema for RewardKind {}

/// What the decision vector holds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DecisionKind {
    /// `z = (t_tra)`, bounded to `\[0, 2T\]`.
    TraversalTime,
    /// `z = (t_tra, α)`: traversal time and the temporal spread of the weight, `α ∈ bounds`.
    TraversalTimeAndSpread {
        /// Bounds of `α`.
        alpha_bounds: (f64, f64),
    },
}

impl DecisionKind {
    /// The bounds of α when the decision holds it.
    pub fn alpha_bounds(self) -> Option<(f64, f64)> {
        match self {
            DecisionKind::TraversalTime => None,
            DecisionKind::TraversalTimeAndSpread { alpha_bounds } => Some(alpha_bounds),
        }
    }
}

/// How a planned trajectory meets the gate (the `traversal` block of `highmpc search`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TraversalMetrics {
    /// y–z distance between the planned position and the gate centre at node `round(t_tra/dt)`.
    pub yz_error_m: f64,
    /// y–z distance between the plan and the gate centre where the plan crosses the gate
    /// plane (interpolated between the nodes around the crossing); `None` if it does not cross.
    /// For standard MPC, which has no traversal time of its own, the fair reading.
    pub yz_error_at_crossing_m: Option<f64>,
    /// Fraction of planned input components within 1e-6 of a bound.
    pub at_bounds_fraction: f64,
}

/// Metrics of the plan currently held by `states`/`inputs` for traversal time `t_tra` of the
/// first gate the last problem of `mpc` weighed (NaN errors when it weighed none).
pub fn traversal_metrics(
    mpc: &TrackMpc,
    states: &[State],
    inputs: &[super::mpc::Input],
    t_tra: f64,
) -> TraversalMetrics {
    let h = states.len() - 1;
    let (first, _) = mpc.gates_weighed();
    let (mut yz_error_m, mut yz_error_at_crossing_m) = (f64::NAN, None);
    if let (Some(gate), Some(prediction)) = (mpc.track().gates.get(first), mpc.prediction(0)) {
        let j = ((t_tra / mpc.config().dt).round() as usize).min(h);
        let centre = gate.position(&prediction[j]);
        yz_error_m = (states[j][1] - centre[1]).hypot(states[j][2] - centre[2]);
        let plane = gate.plane();
        yz_error_at_crossing_m = (1..states.len())
            .find(|&k| states[k - 1][0] < plane && states[k][0] >= plane)
            .map(|k| {
                let (a, b) = (&states[k - 1], &states[k]);
                let s = (plane - a[0]) / (b[0] - a[0]);
                let (ga, gb) = (
                    gate.position(&prediction[k - 1]),
                    gate.position(&prediction[k]),
                );
                let lerp = |x: f64, y: f64| x + s * (y - x);
                let dy = lerp(a[1], b[1]) - lerp(ga[1], gb[1]);
                let dz = lerp(a[2], b[2]) - lerp(ga[2], gb[2]);
                dy.hypot(dz)
            });
    }
    let (lo, hi) = (mpc.config().input_lower, mpc.config().input_upper);
    let mut at = 0usize;
    for u in inputs {
        for i in 0..4 {
            if (u[i] - lo[i]).abs() <= 1e-6 || (u[i] - hi[i]).abs() <= 1e-6 {
                at += 1;
            }
        }
    }
    TraversalMetrics {
        yz_error_m,
        yz_error_at_crossing_m,
        at_bounds_fraction: at as f64 / (4 * inputs.len()).max(1) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::RewardOracle;
    use crate::solver::SolverSettings;
    use crate::task::track::TrackRewardOracle;
    use crate::task::{Case, MpcConfig};

    /// Algorithm 1's episode at the fixed start, paper reward, `z = t_tra`.
    fn fixed_start_episode(mpc: &TrackMpc) -> TrackRewardOracle {
        let case = Case::fixed_start();
        TrackRewardOracle::new(
            mpc,
            SolverSettings::default(),
            case.quad,
            &[case.gate],
            0,
            RewardKind::Paper,
        )
    }

    /// Identical samples share one solve and get the reward a lone solve of that sample gets.
    #[test]
    fn identical_samples_share_one_solve() {
        let mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let make = || fixed_start_episode(&mpc);
        let batch = make();
        let z = |t: f64| vec![t];
        let rewards = batch.rewards(&[z(1.2), z(0.0), z(1.2), z(4.0), z(0.0), z(1.2)]);
        assert_eq!(batch.solves(), 6);
        assert_eq!(batch.distinct_solves(), 3);
        assert_eq!(rewards[0], rewards[2]);
        assert_eq!(rewards[0], rewards[5]);
        assert_eq!(rewards[1], rewards[4]);
        assert_ne!(rewards[0], rewards[1]);
        for (t, i) in [(1.2, 0), (0.0, 1), (4.0, 3)] {
            let alone = make();
            assert_eq!(alone.rewards(&[z(t)]), vec![rewards[i]], "t_tra {t}");
        }
        // The next batch is warm-started from the distinct solutions only: a sample at a
        // solved point gets the warm start of that point.
        assert!(batch.nearest_solution(&[1.2]).is_some());
    }

    /// Algorithm 1 on the gate MPC: bitwise the same for 1 and 3 threads (warm starts chosen
    /// from earlier results only, workspaces pooled across jobs).
    #[test]
    fn gate_search_does_not_depend_on_the_thread_count() {
        let mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let settings = crate::policy::SearchSettings {
            samples: 8,
            max_iterations: 4,
            seed: 3,
            ..Default::default()
        };
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let episode = fixed_start_episode(&mpc);
                let r = crate::policy::search(&episode, &settings).unwrap();
                let bits: Vec<u64> = r
                    .iterations
                    .iter()
                    .flat_map(|it| it.rewards.iter().chain(it.samples.iter().flatten()))
                    .chain(r.mu.iter())
                    .map(|v| v.to_bits())
                    .collect();
                (bits, episode.distinct_solves())
            })
        };
        assert_eq!(run(1), run(3));
    }
}
