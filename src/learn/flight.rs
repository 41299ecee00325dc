//! The trained network as the high-level policy of a track ([`TrackPolicy`]), owned, so a
//! controller can keep one: [`MlpPolicy`] with `m` outputs flies a track with `m` gates ahead
//! (`m = 1`: the single gate's network on the one-gate track).

use super::mlp::MlpPolicy;
use super::track::track_observation_into;
use crate::task::mpc::{GateState, State};
use crate::task::observation::OBS_DIM;
use crate::task::track::{TrackDecision, TrackMpc, TrackPolicy, MAX_GATES_AHEAD};

impl TrackPolicy for MlpPolicy {
    /// The traversal times of the gates ahead from their observation (a missing gate: the goal
    /// at rest), as many as are left (none once every gate is behind), each clipped to
    /// `[0, 2T]` and `2T` when not finite (as the single gate's `high-mlp` has always done).
    fn decide(
        &mut self,
        mpc: &TrackMpc,
        _t: f64,
        quad: &State,
        gates: &[GateState],
        next: usize,
    ) -> TrackDecision {
        let track = mpc.track();
        let m = self.outputs();
        let left = track.gates.len().saturating_sub(next).min(m);
        if left == 0 {
            return TrackDecision::high(&[]);
        }
        // On the stack for any track's number of gates ahead: no allocation per step.
        let mut stack = ([0.0; OBS_DIM * MAX_GATES_AHEAD], [0.0; MAX_GATES_AHEAD]);
        let mut heap;
        let (obs, times) = if m <= MAX_GATES_AHEAD {
            (&mut stack.0[..OBS_DIM * m], &mut stack.1[..m])
        } else {
            heap = (vec![0.0; OBS_DIM * m], vec![0.0; m]);
            (&mut heap.0[..], &mut heap.1[..])
        };
        track_observation_into(&track.gates, gates, next, &track.goal, quad, obs);
        self.predict_into(obs, times);
        let t_max = mpc.config().max_traversal_time();
        for t in times.iter_mut() {
            *t = if t.is_finite() {
                t.clamp(0.0, t_max)
            } else {
                t_max
            };
        }
        TrackDecision::high(&times[..left])
    }
}
