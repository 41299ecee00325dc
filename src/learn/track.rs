//! The observation of a track's `m` gates ahead, the input of Algorithm 2's network there.
//!
//! The observation of gate `i` ahead is the quadrotor minus that gate (position, Euler angles
//! with the gate's roll removed, velocity), as in the one-gate task; when fewer than `m` gates
//! are left, a missing gate is the goal at rest (its label in a [`Dataset`](super::Dataset) is
//! padding, which training leaves out).

pub use super::record::TrackTrainRecord;
use crate::task::mpc::{GateState, State};
use crate::task::observation::{euler_zyx, OBS_DIM};
use crate::task::track::TrackGate;

/// The observation of the quadrotor relative to one gate (see the [module](self) docs).
pub fn gate_observation(gate: &TrackGate, quad: &State, s: &GateState) -> [f64; OBS_DIM] {
    let p = gate.position(s);
    let v = gate.velocity(s);
    let e = euler_zyx([quad[3], quad[4], quad[5], quad[6]]);
    [
        quad[0] - p[0],
        quad[1] - p[1],
        quad[2] - p[2],
        e[0] - gate.roll(s),
        e[1],
        e[2],
        quad[7] - v[0],
        quad[8] - v[1],
        quad[9] - v[2],
    ]
}

/// The signs that turn one gate's observation into that of the scene's mirror image in the
/// plane `y = 0`: `Δy`, the roll and yaw differences and `Δv_y` change sign. (A missing gate,
/// the goal at rest, mirrors the same way when the goal lies in that plane.)
pub const MIRROR_SIGNS: [f64; OBS_DIM] = [1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0];

/// The observation of `m` gates from `next` on (a missing gate is the goal at rest).
pub fn track_observation(
    gates: &[TrackGate],
    states: &[GateState],
    next: usize,
    m: usize,
    goal: &[f64; 3],
    quad: &State,
) -> Vec<f64> {
    let mut obs = vec![0.0; OBS_DIM * m];
    track_observation_into(gates, states, next, goal, quad, &mut obs);
    obs
}

/// [`track_observation`] into `obs`, of `obs.len() / 9` gates (no allocation: the closed loop
/// calls it every step).
pub fn track_observation_into(
    gates: &[TrackGate],
    states: &[GateState],
    next: usize,
    goal: &[f64; 3],
    quad: &State,
    obs: &mut [f64],
) {
    for (i, o) in (next..).zip(obs.chunks_exact_mut(OBS_DIM)) {
        o.copy_from_slice(&match (gates.get(i), states.get(i)) {
            (Some(g), Some(s)) => gate_observation(g, quad, s),
            _ => {
                let e = euler_zyx([quad[3], quad[4], quad[5], quad[6]]);
                [
                    quad[0] - goal[0],
                    quad[1] - goal[1],
                    quad[2] - goal[2],
                    e[0],
                    e[1],
                    e[2],
                    quad[7],
                    quad[8],
                    quad[9],
                ]
            }
        });
    }
}
