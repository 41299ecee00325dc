//! The trained networks as high-level policies of a track ([`TrackPolicy`]), owned, so a
//! controller can keep one: the single-gate network ([`MlpPolicy`], 9 → 1) flies the one-gate
//! track, the track network ([`TrackMlp`], 9·m → m) any track it was trained for.

use super::mlp::MlpPolicy;
use super::track::{gate_observation, track_observation, TrackMlp};
use crate::task::mpc::{GateState, State};
use crate::task::track::{TrackDecision, TrackMpc, TrackPolicy};

/// A predicted traversal time made a decision: clipped to `[0, 2T]`, `2T` when not finite (as
/// the single gate's `high-mlp` has always done).
fn clip(t: f64, t_max: f64) -> f64 {
    if t.is_finite() {
        t.clamp(0.0, t_max)
    } else {
        t_max
    }
}

impl TrackPolicy for MlpPolicy {
    /// The next gate's traversal time from its observation (none once every gate is behind).
    fn decide(
        &mut self,
        mpc: &TrackMpc,
        _t: f64,
        quad: &State,
        gates: &[GateState],
        next: usize,
    ) -> TrackDecision {
        let (Some(gate), Some(s)) = (mpc.track().gates.get(next), gates.get(next)) else {
            return TrackDecision::high(&[]);
        };
        let t = self.predict(&gate_observation(gate, quad, s));
        TrackDecision::high(&[clip(t, mpc.config().max_traversal_time())])
    }
}

impl TrackMlp {
    /// The traversal times of the gates ahead from their observation, as many as are left,
    /// each clipped to `[0, t_max]`.
    pub fn decision(
        &self,
        mpc: &TrackMpc,
        quad: &State,
        gates: &[GateState],
        next: usize,
        t_max: f64,
    ) -> TrackDecision {
        let track = mpc.track();
        let m = self.outputs;
        let obs = track_observation(&track.gates, gates, next, m, &track.goal, quad);
        let left = track.gates.len().saturating_sub(next).min(m);
        let times: Vec<f64> = self
            .predict(&obs)
            .iter()
            .take(left)
            .map(|&t| clip(t, t_max))
            .collect();
        TrackDecision::high(&times)
    }
}

impl TrackPolicy for TrackMlp {
    /// [`TrackMlp::decision`] with the MPC's `2T`.
    fn decide(
        &mut self,
        mpc: &TrackMpc,
        _t: f64,
        quad: &State,
        gates: &[GateState],
        next: usize,
    ) -> TrackDecision {
        self.decision(mpc, quad, gates, next, mpc.config().max_traversal_time())
    }
}
