//! The paper's single gate as the one-gate track: the gate's crossing test and frame. Its
//! episodes are the track's ([`run_track_episode`](super::track::run_track_episode) with
//! [`FlightController::single_gate`](super::FlightController::single_gate) and one gate state).

use super::mpc::{GateState, State};
use super::sim::Crossing;
use super::track::sim::gate_crossing;
use super::track::TrackMpc;

/// The quadrotor's offset from the first gate of `mpc`'s track in the gate frame: `(across,
/// along)`.
pub fn gate_frame_offset(mpc: &TrackMpc, quad_position: &[f64; 3], gate: &GateState) -> (f64, f64) {
    mpc.track().gates[0].offset(quad_position, gate)
}

/// Detects the first crossing of the gate plane between two consecutive steps (the track's
/// test, [`gate_crossing`], on the first gate of `mpc`'s track).
pub fn detect_crossing(
    mpc: &TrackMpc,
    t0: f64,
    step: f64,
    before: (&State, &GateState),
    after: (&State, &GateState),
) -> Option<Crossing> {
    gate_crossing(&mpc.track().gates[0], t0, step, before, after)
}
