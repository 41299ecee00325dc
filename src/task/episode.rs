//! The paper's single gate flown as the one-gate track: an episode of the closed loop
//! ([`run_episode`], [`run_perturbed_episode`]: a [`TrackLoop`] on the controller's one-gate
//! track), the gate's crossing test and frame, and the one-gate decision of a track decision.

use super::controller::FlightController;
use super::mpc::{GateState, State};
use super::perturbation::Perturbation;
use super::sim::{Crossing, EpisodeResult, SimConfig, StepRecord};
use super::track::sim::gate_crossing;
use super::track::{TrackLoop, TrackMpc, TrackPolicy};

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

/// Runs one closed-loop episode of `cfg.steps` steps from `start`: at every step `policy`
/// decides and `controller` (reset first; [`FlightController::single_gate`] for the paper's
/// task) solves the MPC warm and commands the input the plant applies for one step.
pub fn run_episode(
    controller: FlightController,
    policy: &mut dyn TrackPolicy,
    start: (State, GateState),
    cfg: &SimConfig,
) -> EpisodeResult {
    run_perturbed_episode(controller, policy, start, cfg, &Perturbation::default(), 0)
}

/// [`run_episode`] in a world perturbed by `perturbation` (its random draws seeded by `seed`):
/// the policy and the MPC see the measured state; the records hold the true one. The loop is
/// the track's ([`TrackLoop`]) on the controller's one-gate track.
pub fn run_perturbed_episode(
    controller: FlightController,
    policy: &mut dyn TrackPolicy,
    start: (State, GateState),
    cfg: &SimConfig,
    perturbation: &Perturbation,
    seed: u64,
) -> EpisodeResult {
    let mut lp = TrackLoop::new(controller, (start.0, vec![start.1]), cfg.clone())
        .perturbed(perturbation, seed);
    let mut steps = Vec::with_capacity(cfg.steps);
    for _ in 0..cfg.steps {
        let (t, quad, gate) = (lp.time(), lp.quad(), lp.gates()[0]);
        let command = lp.step_with(policy);
        let plan = if cfg.record_plans {
            lp.controller().solver().states().to_vec()
        } else {
            Vec::new()
        };
        steps.push(StepRecord {
            t,
            quad,
            gate,
            input: command.input,
            decision: command.decision,
            status: command.status,
            iterations: command.iterations,
            policy_time: command.policy_time,
            solve_time: command.solve_time,
            plan,
        });
    }
    EpisodeResult {
        steps,
        final_quad: lp.quad(),
        final_gate: lp.gates()[0],
        crossing: lp.crossings()[0],
        failures: lp.control_stats().failures,
        recovered: lp.control_stats().recovered,
    }
}
