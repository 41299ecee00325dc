//! Flying a track in closed loop: the plant (quadrotor and every gate), the receding-horizon
//! solve, and the crossing of each gate's plane in turn. A gate is dropped from the MPC once
//! the plant has crossed its plane (passed or not), as the one-gate loop does.

use super::mpc::{TrackMpc, TrackWeighting};
use super::{TrackGate, MAX_GATES_AHEAD};
use crate::model::{rk4_step, ContinuousModel};
use crate::solver::{SolveStatus, StatusCounts};
use crate::task::controller::{Command, ControlError, FlightController};
use crate::task::mpc::{GateState, Input, Mode, State};
use crate::task::perturbation::{Perturbation, PerturbedPlant};
use crate::task::sim::{Crossing, SimConfig, GATE_HALF_HEIGHT, GATE_HALF_WIDTH};
use std::time::Duration;

/// What a track policy decides at one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrackDecision {
    /// Standard MPC: the next gate tracked with weight 1 at every node.
    Standard,
    /// High-MPC with a traversal time per gate ahead (the first `count` entries).
    High {
        /// Traversal times \[s from now\] of the gates ahead, in order.
        times: [f64; MAX_GATES_AHEAD],
        /// How many entries of `times` hold.
        count: usize,
        /// The weight's spread α when the policy decides it too (`None`: the MPC's own).
        alpha: Option<f64>,
    },
}

impl TrackDecision {
    /// High-MPC at `traversal_times` (at most [`MAX_GATES_AHEAD`] are kept).
    pub fn high(traversal_times: &[f64]) -> Self {
        let mut times = [0.0; MAX_GATES_AHEAD];
        let count = traversal_times.len().min(MAX_GATES_AHEAD);
        times[..count].copy_from_slice(&traversal_times[..count]);
        TrackDecision::High {
            times,
            count,
            alpha: None,
        }
    }

    /// The same decision with the weight's spread `alpha` decided too (standard MPC has none).
    pub fn with_alpha(self, alpha: f64) -> Self {
        match self {
            TrackDecision::Standard => TrackDecision::Standard,
            TrackDecision::High { times, count, .. } => TrackDecision::High {
                times,
                count,
                alpha: Some(alpha),
            },
        }
    }

    /// The spread α the decision sets (`None`: standard MPC, or the MPC's own α).
    pub fn alpha(&self) -> Option<f64> {
        match self {
            TrackDecision::Standard => None,
            TrackDecision::High { alpha, .. } => *alpha,
        }
    }

    /// The one-gate decision of `mode` at `traversal_time` (standard MPC ignores the time).
    pub fn of_mode(mode: Mode, traversal_time: f64) -> Self {
        match mode {
            Mode::High => TrackDecision::high(&[traversal_time]),
            Mode::Standard => TrackDecision::Standard,
        }
    }

    /// The traversal times (empty for standard MPC).
    pub fn traversal_times(&self) -> &[f64] {
        match self {
            TrackDecision::Standard => &[],
            TrackDecision::High { times, count, .. } => &times[..*count],
        }
    }

    /// The first traversal time (the next gate's); `None` for standard MPC or no gate ahead.
    pub fn traversal_time(&self) -> Option<f64> {
        self.traversal_times().first().copied()
    }

    /// The MPC weighting of this decision: its own spread α, else `alpha`.
    pub fn weighting(&self, alpha: f64) -> TrackWeighting<'_> {
        match self {
            TrackDecision::Standard => TrackWeighting::Standard,
            TrackDecision::High { alpha: own, .. } => TrackWeighting::High {
                traversal_times: self.traversal_times(),
                alpha: own.unwrap_or(alpha),
            },
        }
    }
}

/// A high-level policy for a track: decides the traversal times of the gates ahead.
pub trait TrackPolicy {
    /// The decision at time `t` for the quadrotor `quad`, every gate's state `gates`, and the
    /// first gate not yet crossed `next`.
    fn decide(
        &mut self,
        mpc: &TrackMpc,
        t: f64,
        quad: &State,
        gates: &[GateState],
        next: usize,
    ) -> TrackDecision;
}

/// Standard MPC on a track.
#[derive(Clone, Copy, Debug, Default)]
pub struct StandardPolicy;

impl TrackPolicy for StandardPolicy {
    fn decide(
        &mut self,
        _: &TrackMpc,
        _: f64,
        _: &State,
        _: &[GateState],
        _: usize,
    ) -> TrackDecision {
        TrackDecision::Standard
    }
}

/// Fixed traversal times \[s from the episode's start\], counted down: gate `i`'s bump at
/// `times[i] − t`, at least 0; a crossed gate's time is dropped. One decision flown without
/// re-deciding (the single gate's `countdown:T`, for a track).
#[derive(Clone, Debug, PartialEq)]
pub struct CountdownPolicy {
    /// The traversal time of each gate of the track \[s from the start\].
    pub times: Vec<f64>,
}

impl TrackPolicy for CountdownPolicy {
    fn decide(
        &mut self,
        _mpc: &TrackMpc,
        t: f64,
        _quad: &State,
        _gates: &[GateState],
        next: usize,
    ) -> TrackDecision {
        let mut left = [0.0; MAX_GATES_AHEAD];
        let mut count = 0;
        for (slot, v) in left.iter_mut().zip(self.times.iter().skip(next)) {
            *slot = (v - t).max(0.0);
            count += 1;
        }
        TrackDecision::high(&left[..count])
    }
}

/// The distance/speed heuristic: `t_i` = the path length from the quadrotor through the
/// centres of the gates ahead up to gate `i`, over an average speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeuristicPolicy {
    /// The average speed \[m/s\]; > 0.
    pub speed: f64,
}

impl Default for HeuristicPolicy {
    fn default() -> Self {
        Self { speed: 3.0 }
    }
}

impl HeuristicPolicy {
    /// The heuristic's traversal times (also the first initial mean of the online search).
    pub fn times(
        &self,
        mpc: &TrackMpc,
        quad: &State,
        gates: &[GateState],
        next: usize,
    ) -> Vec<f64> {
        let track = mpc.track();
        let m = track
            .gates_ahead
            .min(track.gates.len().saturating_sub(next));
        let mut at = quad.fixed_rows::<3>(0).into_owned();
        let mut length = 0.0;
        let mut times = Vec::with_capacity(m);
        for i in next..next + m {
            let c = track.gates[i].position(&gates[i]);
            length += (c - at).norm();
            at = c;
            times.push(length / self.speed.max(1e-9));
        }
        times
    }
}

impl TrackPolicy for HeuristicPolicy {
    fn decide(
        &mut self,
        mpc: &TrackMpc,
        _t: f64,
        quad: &State,
        gates: &[GateState],
        next: usize,
    ) -> TrackDecision {
        TrackDecision::high(&self.times(mpc, quad, gates, next))
    }
}

/// The crossing of one gate's plane between two steps, `None` if this step did not cross it.
pub fn gate_crossing(
    gate: &TrackGate,
    t0: f64,
    step: f64,
    before: (&State, &GateState),
    after: (&State, &GateState),
) -> Option<Crossing> {
    let plane = gate.plane();
    let (x0, x1) = (before.0[0], after.0[0]);
    if !(x0 < plane && x1 >= plane) {
        return None;
    }
    let s = (plane - x0) / (x1 - x0);
    let lerp = |a: f64, b: f64| a + s * (b - a);
    let p = [
        plane,
        lerp(before.0[1], after.0[1]),
        lerp(before.0[2], after.0[2]),
    ];
    let g = GateState::new(lerp(before.1[0], after.1[0]), lerp(before.1[1], after.1[1]));
    let (across, along) = gate.offset(&p, &g);
    Some(Crossing {
        time: t0 + s * step,
        across,
        along,
        miss: across.hypot(along),
        passed: across.abs() <= GATE_HALF_WIDTH && along.abs() <= GATE_HALF_HEIGHT,
    })
}

/// One crossing of a track gate.
pub type GateCrossing = Option<Crossing>;

/// A track flown in closed loop, one control step at a time: the plant (the quadrotor and
/// every gate, in the nominal world or one a [`Perturbation`] changes) and a
/// [`FlightController`] fed with what the plant lets it measure. The crossings it records are
/// the true ones (the scoring); the controller keeps its own from its measurements.
#[derive(Clone, Debug)]
pub struct TrackLoop {
    sim: SimConfig,
    controller: FlightController,
    quad: State,
    gates: Vec<GateState>,
    /// The gates as they really move (the track's own unless perturbed).
    real_gates: Vec<TrackGate>,
    next: usize,
    crossings: Vec<GateCrossing>,
    step_index: usize,
    plant: Option<Box<PerturbedPlant>>,
    measured: State,
    measured_gates: Vec<GateState>,
}

impl TrackLoop {
    /// A loop of `controller` from `start` = (quadrotor, every gate's state) in the nominal
    /// world. The controller is reset and told the loop's period.
    pub fn new(
        controller: FlightController,
        start: (State, Vec<GateState>),
        sim: SimConfig,
    ) -> Self {
        let mut controller = controller.with_period(sim.step);
        controller.reset();
        let n = start.1.len();
        let real_gates = controller.mpc().track().gates.clone();
        Self {
            controller,
            quad: start.0,
            measured: start.0,
            measured_gates: start.1.clone(),
            gates: start.1,
            real_gates,
            next: 0,
            crossings: vec![None; n],
            step_index: 0,
            plant: None,
            sim,
        }
    }

    /// The same loop in a world perturbed by `perturbation`, its random draws seeded by `seed`
    /// (a nominal perturbation changes nothing).
    pub fn perturbed(mut self, perturbation: &Perturbation, seed: u64) -> Self {
        if !perturbation.is_nominal() {
            let cfg = self.controller.mpc().config();
            let mut plant = PerturbedPlant::new(
                *perturbation,
                cfg.quadrotor,
                cfg.pendulum,
                self.sim.step,
                seed,
            );
            let track = self.controller.mpc().track();
            self.real_gates = track
                .gates
                .iter()
                .map(|g| perturbation.real_gate(g))
                .collect();
            self.measured = plant.measure(&self.quad);
            self.measured_gates = self.gates.iter().map(|g| plant.measure_gate(g)).collect();
            self.plant = Some(Box::new(plant));
        }
        self
    }

    /// The controller (its MPC, its solver's plan, its counts).
    pub fn controller(&self) -> &FlightController {
        &self.controller
    }

    /// The quadrotor's true state.
    pub fn quad(&self) -> State {
        self.quad
    }

    /// What the controller measures of the quadrotor now (the state itself unless perturbed).
    pub fn measured_quad(&self) -> State {
        self.measured
    }

    /// Every gate's true state.
    pub fn gates(&self) -> &[GateState] {
        &self.gates
    }

    /// What the controller measures of the gates now.
    pub fn measured_gates(&self) -> &[GateState] {
        &self.measured_gates
    }

    /// The first gate not yet crossed (the number of gates when all are).
    pub fn next_gate(&self) -> usize {
        self.next
    }

    /// Each gate's crossing so far.
    pub fn crossings(&self) -> &[GateCrossing] {
        &self.crossings
    }

    /// The closed-loop settings.
    pub fn sim(&self) -> &SimConfig {
        &self.sim
    }

    /// Steps taken so far.
    pub fn steps_taken(&self) -> usize {
        self.step_index
    }

    /// The time of the next step \[s\].
    pub fn time(&self) -> f64 {
        self.step_index as f64 * self.sim.step
    }

    /// The receding-horizon loop's counts.
    pub fn control_stats(&self) -> &crate::control::ControlStats {
        self.controller.stats()
    }

    /// One control step with `decision` (made from [`TrackLoop::measured_quad`] and
    /// [`TrackLoop::measured_gates`]).
    pub fn step(&mut self, decision: &TrackDecision) -> Command {
        let (t, quad) = (self.time(), self.measured);
        let command = self
            .controller
            .act_with(t, &quad, &self.measured_gates, *decision);
        self.advance(command)
    }

    /// One control step in which `policy` decides from what the controller measures.
    pub fn step_with(&mut self, policy: &mut dyn TrackPolicy) -> Command {
        let (t, quad) = (self.time(), self.measured);
        let command = self.controller.act(t, &quad, &self.measured_gates, policy);
        self.advance(command)
    }

    /// Applies the command over one period: the plant moves, the crossings are scored.
    fn advance(&mut self, command: Result<Command, ControlError>) -> Command {
        // The loop's own times and gate count cannot be refused; the hover is the safe side.
        let hover = self.controller.mpc().config().quadrotor.hover_input();
        let command = command.unwrap_or(Command {
            input: hover,
            decision: TrackDecision::Standard,
            status: SolveStatus::NonFinite,
            source: crate::control::InputSource::SafeInput,
            iterations: 0,
            solve_time: Duration::ZERO,
            policy_time: Duration::ZERO,
            next_gate: self.next,
        });
        let cfg = &self.sim;
        let t = self.time();
        let quad_model = self.controller.mpc().config().quadrotor;
        let input = command.input;
        let next_quad = match self.plant.as_deref_mut() {
            None => rk4_step(
                |x| quad_model.f(x, &input),
                &self.quad,
                cfg.step,
                cfg.substeps,
            ),
            Some(plant) => {
                let applied = plant.actuate(input);
                rk4_step(|x| plant.f(x, &applied), &self.quad, cfg.step, cfg.substeps)
            }
        };
        let next_gates: Vec<GateState> = self
            .gates
            .iter()
            .zip(&self.real_gates)
            .map(|(s, g)| g.step(s, cfg.step, cfg.substeps))
            .collect();
        if let Some(gate) = self.real_gates.get(self.next) {
            let i = self.next;
            let before = (&self.quad, &self.gates[i]);
            let after = (&next_quad, &next_gates[i]);
            if let Some(c) = gate_crossing(gate, t, cfg.step, before, after) {
                self.crossings[i] = Some(c);
                self.next += 1;
            }
        }
        self.quad = next_quad;
        self.gates = next_gates;
        match self.plant.as_deref_mut() {
            None => {
                self.measured = next_quad;
                self.measured_gates.clone_from(&self.gates);
            }
            Some(plant) => {
                self.measured = plant.measure(&next_quad);
                for (m, s) in self.measured_gates.iter_mut().zip(&self.gates) {
                    *m = plant.measure_gate(s);
                }
            }
        }
        self.step_index += 1;
        command
    }
}

/// One simulated step, as the single gate sees it ([`TrackEpisode::step_records`]).
#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    /// Time at the start of the step \[s\].
    pub t: f64,
    /// Quadrotor state at the start of the step.
    pub quad: State,
    /// Gate state at the start of the step.
    pub gate: GateState,
    /// Input applied over the step.
    pub input: Input,
    /// The decision used.
    pub decision: TrackDecision,
    /// Solver status.
    pub status: SolveStatus,
    /// Newton iterations.
    pub iterations: usize,
    /// Time of the policy's decision.
    pub policy_time: Duration,
    /// Time of the MPC solve.
    pub solve_time: Duration,
    /// Planned states, when [`SimConfig::record_plans`] is set.
    pub plan: Vec<State>,
}

/// A flown track.
#[derive(Clone, Debug)]
pub struct TrackEpisode {
    /// Each gate's crossing (`None`: its plane was never reached).
    pub crossings: Vec<GateCrossing>,
    /// The quadrotor's states at the start of each step, then the final one.
    pub trajectory: Vec<State>,
    /// Every gate's states along the episode (same times as `trajectory`).
    pub gate_trajectory: Vec<Vec<GateState>>,
    /// The traversal times decided at each step (empty for standard MPC).
    pub decisions: Vec<Vec<f64>>,
    /// The spread α decided at each step (`None`: the MPC's own), in step order.
    pub alphas: Vec<Option<f64>>,
    /// The inputs applied.
    pub inputs: Vec<Input>,
    /// Failed solves (each fell back).
    pub failures: usize,
    /// How each step's solve ended (after its retries).
    pub statuses: StatusCounts,
    /// Each step's solve time, in step order.
    pub solve_times: Vec<Duration>,
    /// Each step's decision time (the high-level policy's), in step order.
    pub policy_times: Vec<Duration>,
    /// Steps whose warm solve failed and a cold restart recovered (not in `failures`).
    pub recovered: usize,
    /// Newton iterations over the steps.
    pub iterations: usize,
    /// The control period \[s\]: step `k` starts at `k · period`.
    pub period: f64,
    /// How each step's solve ended (after its retries), in step order.
    pub step_statuses: Vec<SolveStatus>,
    /// Each step's Newton iterations, in step order.
    pub step_iterations: Vec<usize>,
    /// Each step's planned states, in step order, when [`SimConfig::record_plans`] is set
    /// (empty otherwise).
    pub plans: Vec<Vec<State>>,
}

impl TrackEpisode {
    /// The median solve time over the steps (the upper one of an even count).
    pub fn median_solve_time(&self) -> Duration {
        let mut sorted = self.solve_times.clone();
        sorted.sort();
        sorted.get(sorted.len() / 2).copied().unwrap_or_default()
    }

    /// Whether every gate was passed through its opening.
    pub fn all_passed(&self) -> bool {
        self.crossings.iter().all(|c| c.is_some_and(|c| c.passed))
    }

    /// The quadrotor's final state.
    pub fn final_quad(&self) -> State {
        self.trajectory.last().copied().unwrap_or_else(State::zeros)
    }

    /// Every gate's final state.
    pub fn final_gates(&self) -> &[GateState] {
        self.gate_trajectory.last().map_or(&[], Vec::as_slice)
    }

    /// The first gate's crossing (the single gate's), if its plane was crossed.
    pub fn crossing(&self) -> Option<Crossing> {
        self.crossings.first().copied().flatten()
    }

    /// The steps as the single gate records them ([`StepRecord`]: the first gate's state; the
    /// decision standard MPC when it holds no traversal time; the plan when recorded).
    pub fn step_records(&self) -> impl Iterator<Item = StepRecord> + '_ {
        let n = [
            self.trajectory.len(),
            self.gate_trajectory.len(),
            self.decisions.len(),
            self.step_statuses.len(),
            self.step_iterations.len(),
            self.policy_times.len(),
            self.solve_times.len(),
        ]
        .into_iter()
        .fold(self.inputs.len(), usize::min);
        (0..n).map(|k| StepRecord {
            t: k as f64 * self.period,
            quad: self.trajectory[k],
            gate: (self.gate_trajectory[k].first().copied()).unwrap_or_else(GateState::zeros),
            input: self.inputs[k],
            decision: match (
                self.decisions[k].as_slice(),
                self.alphas.get(k).copied().flatten(),
            ) {
                ([], _) => TrackDecision::Standard,
                (times, None) => TrackDecision::high(times),
                (times, Some(alpha)) => TrackDecision::high(times).with_alpha(alpha),
            },
            status: self.step_statuses[k],
            iterations: self.step_iterations[k],
            policy_time: self.policy_times[k],
            solve_time: self.solve_times[k],
            plan: self.plans.get(k).cloned().unwrap_or_default(),
        })
    }

    /// The final distance to `goal` \[m\].
    pub fn goal_distance(&self, goal: &[f64; 3]) -> f64 {
        let last = self.trajectory.last().copied().unwrap_or_else(State::zeros);
        (0..3)
            .map(|i| (last[i] - goal[i]).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

/// Flies `sim.steps` control steps of the track from `start` with `policy` and `controller`
/// (reset first) in the world `perturbation` changes (its draws seeded by `seed`; a nominal
/// perturbation is the nominal world whatever the seed): the policy and the MPC see the
/// measured state, the episode holds the true one. The paper's single gate is the one-gate
/// case ([`FlightController::single_gate`], one gate state in `start`).
pub fn run_track_episode(
    controller: FlightController,
    policy: &mut dyn TrackPolicy,
    start: (State, Vec<GateState>),
    sim: &SimConfig,
    perturbation: &Perturbation,
    seed: u64,
) -> TrackEpisode {
    let mut lp = TrackLoop::new(controller, start, sim.clone()).perturbed(perturbation, seed);
    let mut trajectory = Vec::with_capacity(sim.steps + 1);
    let mut gate_trajectory = Vec::with_capacity(sim.steps + 1);
    let mut decisions = Vec::with_capacity(sim.steps);
    let mut alphas = Vec::with_capacity(sim.steps);
    let mut inputs = Vec::with_capacity(sim.steps);
    let mut times = Vec::with_capacity(sim.steps);
    let mut policy_times = Vec::with_capacity(sim.steps);
    let mut statuses = StatusCounts::default();
    let mut step_statuses = Vec::with_capacity(sim.steps);
    let mut step_iterations = Vec::with_capacity(sim.steps);
    let mut plans = Vec::new();
    for _ in 0..sim.steps {
        trajectory.push(lp.quad());
        gate_trajectory.push(lp.gates().to_vec());
        let command = lp.step_with(policy);
        if sim.record_plans {
            plans.push(lp.controller().solver().states().to_vec());
        }
        statuses.add(command.status);
        step_statuses.push(command.status);
        step_iterations.push(command.iterations);
        decisions.push(command.decision.traversal_times().to_vec());
        alphas.push(command.decision.alpha());
        inputs.push(command.input);
        times.push(command.solve_time);
        policy_times.push(command.policy_time);
    }
    trajectory.push(lp.quad());
    gate_trajectory.push(lp.gates().to_vec());
    TrackEpisode {
        crossings: lp.crossings().to_vec(),
        trajectory,
        gate_trajectory,
        decisions,
        alphas,
        inputs,
        failures: lp.control_stats().failures,
        statuses,
        solve_times: times,
        policy_times,
        recovered: lp.control_stats().recovered,
        iterations: lp.control_stats().iterations,
        period: sim.step,
        step_statuses,
        step_iterations,
        plans,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::SolverSettings;
    use crate::task::mpc::MpcConfig;
    use crate::task::sim::StartDistribution;
    use crate::task::track::Track;

    #[test]
    fn a_countdown_counts_down_and_drops_crossed_gates() {
        let mpc = TrackMpc::new(&MpcConfig::default(), &Track::mg2()).unwrap();
        let mut p = CountdownPolicy {
            times: vec![1.0, 2.0],
        };
        let (quad, gates) = (State::zeros(), [GateState::zeros(); 2]);
        let mut at = |t, next| p.decide(&mpc, t, &quad, &gates, next);
        assert_eq!(at(0.5, 0).traversal_times(), &[0.5, 1.5]);
        assert_eq!(at(1.5, 1).traversal_times(), &[0.5]);
        assert_eq!(at(3.0, 1).traversal_times(), &[0.0]);
        assert!(at(3.0, 2).traversal_times().is_empty());
    }

    #[test]
    fn the_paper_rules_change_the_one_gate_track_only_after_its_crossing() {
        // The paper's loop (the gate kept after its crossing, no recovery guess) and the
        // track's (the gate dropped) fly the same until the gate's plane is crossed, then
        // differ: the kept gate still pulls the plan.
        let config = MpcConfig::default();
        let track = Track::single_gate(&config, &StartDistribution::default());
        let sim = SimConfig {
            steps: 100,
            ..SimConfig::default()
        };
        let quad = State::from([-1.5, 0.3, 1.8, 1.0, 0.0, 0.0, 0.0, 0.2, 0.0, -0.1]);
        let gate = GateState::new(1.1, -0.2);
        let a = run_track_episode(
            FlightController::single_gate(&config, SolverSettings::default()).unwrap(),
            &mut CountdownPolicy { times: vec![0.8] },
            (quad, vec![gate]),
            &sim,
            &Perturbation::default(),
            0,
        );
        let controller = FlightController::new(
            TrackMpc::new(&config, &track).unwrap(),
            SolverSettings::default(),
        )
        .unwrap();
        let b = run_track_episode(
            controller,
            &mut CountdownPolicy { times: vec![0.8] },
            (quad, vec![gate]),
            &sim,
            &Perturbation::default(),
            0,
        );
        let crossed = a.crossing().expect("the test start crosses the gate plane");
        assert_eq!(Some(crossed), b.crossings[0]);
        // The step that crosses the plane; the next one knows the gate is behind.
        let k_cross = (crossed.time / sim.step).floor() as usize;
        for k in 0..=k_cross {
            assert_eq!(a.trajectory[k], b.trajectory[k], "step {k}");
            assert_eq!(a.inputs[k], b.inputs[k], "step {k}");
        }
        let after = a.inputs[k_cross + 1..]
            .iter()
            .zip(&b.inputs[k_cross + 1..])
            .filter(|(a, b)| a != b)
            .count();
        assert!(
            after > 0,
            "the kept gate changed no input after the crossing"
        );
    }
}
