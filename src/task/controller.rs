//! The controller that flies a track, with no plant: measurements in, command out.
//!
//! [`FlightController`] is what every closed loop of the crate runs at each control step, and
//! what a user drops into a simulator of their own (MuJoCo, Gazebo, a drone's companion
//! computer): it owns the MPC of the track, the solver and its warm start, shifts the plan by
//! the time that really passed since the previous step (irregular control periods work), falls
//! back on the last good plan when a solve fails, and keeps track of which gates are behind
//! (a gate is behind once the measured quadrotor has crossed its plane). The high-level policy
//! is handed to [`FlightController::act`] (or its decision to [`FlightController::act_with`]),
//! so the caller keeps whatever state it has.

use super::estimation::{
    DisturbanceEstimate, DisturbanceEstimator, EstimationSettings, GateEstimate, GateEstimator,
    InputBuffer,
};
use super::mpc::{upright_hover_guess, GateState, Input, MpcConfig, MpcError, State};
use super::sim::StartDistribution;
use super::track::{Track, TrackDecision, TrackGate, TrackMpc, TrackPolicy};
use crate::control::{ControlStats, ControlStep, InputSource, RecedingHorizon};
use crate::model::Quadrotor;
use crate::param::ParamError;
use crate::solver::{SolveStatus, Solver, SolverSettings};
use std::time::{Duration, Instant};

/// What the controller commands for the next control period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// The MPC input `[c ωx ωy ωz]`: thrust per unit mass \[m/s²\] and body rates \[rad/s\].
    pub input: Input,
    /// The decision the MPC was solved with (traversal times of the gates ahead, or standard).
    pub decision: TrackDecision,
    /// How the solve ended (after its retries).
    pub status: SolveStatus,
    /// Where the input came from (the solution, the last good plan or the safe input).
    pub source: InputSource,
    /// Newton iterations of the solve (retries included).
    pub iterations: usize,
    /// Wall time of the solve.
    pub solve_time: Duration,
    /// Wall time of the high-level policy's decision (zero for [`FlightController::act_with`]).
    pub policy_time: Duration,
    /// The first gate not yet crossed when the decision was made.
    pub next_gate: usize,
}

impl Command {
    /// The mass-normalised collective thrust `c` \[m/s²\].
    pub fn thrust(&self) -> f64 {
        self.input[0]
    }

    /// The body rates `[ωx ωy ωz]` \[rad/s\].
    pub fn body_rates(&self) -> [f64; 3] {
        [self.input[1], self.input[2], self.input[3]]
    }

    /// The collective thrust in newtons for a vehicle of `mass` kg.
    pub fn collective_thrust(&self, mass: f64) -> f64 {
        self.input[0] * mass
    }
}

/// A measurement the controller cannot use.
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
pub enum ControlError {
    /// The gate states do not match the track.
    #[error(
        "gates has {found} states: expected one (θ, θ̇) or (s, ṡ) per gate of the track, {expected}"
    )]
    GateCount {
        /// States given.
        found: usize,
        /// Gates of the track.
        expected: usize,
    },
    /// The time is not finite.
    #[error("t is not finite: expected the time of the step in seconds")]
    NonFiniteTime,
    /// Time went backwards.
    #[error("t = {t} is before the previous step's {previous}: expected non-decreasing times")]
    TimeBackwards {
        /// This step's time.
        t: f64,
        /// The previous step's.
        previous: f64,
    },
}

/// The estimators of a controller and what they need between steps.
#[derive(Clone, Debug)]
struct Estimation {
    settings: EstimationSettings,
    /// One per gate (gate estimation on), else empty.
    gates: Vec<GateEstimator>,
    disturbance: Option<DisturbanceEstimator>,
    /// The inputs sent but not yet applied (delay compensation on).
    buffer: Option<InputBuffer>,
    /// The control period the buffer counts the delay in \[s\].
    step: f64,
    /// The input the plant applied since the previous step (the last command, or with a
    /// delay the buffer's oldest).
    applied: Input,
    /// The track's own gates and the configuration's quadrotor, restored by a reset.
    nominal_gates: Vec<TrackGate>,
    nominal_quad: Quadrotor,
    /// The gate states the MPC is given (the estimates, then predicted over the delay).
    gate_states: Vec<GateState>,
}

/// The MPC of a track in closed loop, without a plant (see the [module](self) docs).
#[derive(Clone, Debug)]
pub struct FlightController {
    mpc: TrackMpc,
    solver: Solver<10, 4>,
    receding: RecedingHorizon<10, 4>,
    /// The first gate not yet crossed.
    next: usize,
    /// The previous step's time and measured quadrotor.
    last: Option<(f64, State)>,
    /// The control period of a regular loop \[s\]: a step this far after the previous one
    /// (within a nanosecond) shifts the plan by exactly this, not by the rounded difference
    /// of two times.
    period: Option<f64>,
    /// The estimators (`None`: all off, the controller as without them).
    estimation: Option<Box<Estimation>>,
    /// Whether a crossed gate leaves the MPC (see [`FlightController::keeping_crossed_gates`]).
    drop_crossed: bool,
    /// Whether a failed first solve is retried from [`upright_hover_guess`].
    recovery_guess: bool,
}

impl FlightController {
    /// A controller for `mpc`, solved with `settings`.
    pub fn new(mpc: TrackMpc, settings: SolverSettings) -> Result<Self, MpcError> {
        let solver = mpc.solver(settings)?;
        Ok(Self {
            mpc,
            solver,
            receding: RecedingHorizon::new(),
            next: 0,
            last: None,
            period: None,
            estimation: None,
            drop_crossed: true,
            recovery_guess: true,
        })
    }

    /// The controller of the paper's task (docs/problem.md §4): the one-gate track of
    /// `config`'s gate, flown as the paper flies it — the gate stays the MPC's target after the
    /// quadrotor has crossed its plane (its High-MPC weight then fades with the traversal time)
    /// and a failed first solve applies the safe input without a recovery guess. The default
    /// `reproduce`'s figures were made with these rules.
    pub fn single_gate(config: &MpcConfig, settings: SolverSettings) -> Result<Self, MpcError> {
        let track = Track::single_gate(config, &StartDistribution::default());
        Ok(Self::new(TrackMpc::new(config, &track)?, settings)?
            .keeping_crossed_gates(true)
            .with_recovery_guess(false))
    }

    /// With `keep`, a gate stays in the MPC after the quadrotor has crossed its plane (the
    /// paper's one-gate task); without (the default, every track), the MPC drops it and plans
    /// for the gates after it, then the goal.
    pub fn keeping_crossed_gates(mut self, keep: bool) -> Self {
        self.drop_crossed = !keep;
        self
    }

    /// With `on` (the default), a failed solve with no plan to fall back on is retried from
    /// [`upright_hover_guess`] (starts far from upright need it); without, the safe input is
    /// applied at once.
    pub fn with_recovery_guess(mut self, on: bool) -> Self {
        self.recovery_guess = on;
        self
    }

    /// The same controller with the estimators `settings` switches on (all off: unchanged,
    /// bit for bit). With delay compensation, `settings.delay` must be set (the known delay)
    /// and the period given first ([`FlightController::with_period`]): the delay is counted in
    /// control periods. Errors name the field (`delay`, `gate_estimator.angle_noise`, ...).
    pub fn with_estimation(mut self, settings: &EstimationSettings) -> Result<Self, ParamError> {
        if !settings.any() {
            self.reset();
            self.estimation = None;
            return Ok(self);
        }
        let track = self.mpc.track();
        // A reset controller has the nominal models in its MPC (a second call starts over).
        let (nominal_gates, nominal_quad) = match &self.estimation {
            Some(e) => (e.nominal_gates.clone(), e.nominal_quad),
            None => (track.gates.clone(), *self.mpc.quadrotor()),
        };
        let hover = nominal_quad.hover_input();
        let step = self.period.unwrap_or(self.mpc.config().dt);
        settings.validate(step)?;
        let gates = if settings.gate {
            nominal_gates
                .iter()
                .enumerate()
                .map(|(i, g)| {
                    GateEstimator::new(g, &settings.gate_estimator)
                        .map_err(|e| e.within(&format!("gates[{i}]")))
                })
                .collect::<Result<_, _>>()?
        } else {
            Vec::new()
        };
        let disturbance = if settings.disturbance {
            Some(DisturbanceEstimator::new(
                &nominal_quad,
                &settings.disturbance_estimator,
            )?)
        } else {
            None
        };
        let buffer = if settings.compensate_delay {
            let Some(period) = self.period else {
                return Err(ParamError::new(
                    "period",
                    "none",
                    "the control period (FlightController::with_period) to count the delay in",
                ));
            };
            let Some(delay) = settings.delay else {
                return Err(ParamError::new(
                    "delay",
                    "none",
                    "the known actuation delay in s (compensate_delay needs it)",
                ));
            };
            Some(InputBuffer::from_delay(delay, period, hover)?)
        } else {
            None
        };
        let n = nominal_gates.len();
        self.estimation = Some(Box::new(Estimation {
            settings: *settings,
            gates,
            disturbance,
            buffer,
            step,
            applied: hover,
            nominal_gates,
            nominal_quad,
            gate_states: vec![GateState::zeros(); n],
        }));
        self.reset();
        Ok(self)
    }

    /// The estimation settings (all off unless [`FlightController::with_estimation`] switched
    /// some on).
    pub fn estimation(&self) -> EstimationSettings {
        self.estimation
            .as_ref()
            .map_or_else(EstimationSettings::default, |e| e.settings)
    }

    /// Gate `i`'s latest estimate (gate estimation on, after the first step).
    pub fn gate_estimate(&self, i: usize) -> Option<&GateEstimate> {
        self.estimation.as_ref()?.gates.get(i)?.estimate()
    }

    /// The latest disturbance estimate (disturbance estimation on, after the first step).
    pub fn disturbance_estimate(&self) -> Option<&DisturbanceEstimate> {
        self.estimation.as_ref()?.disturbance.as_ref()?.estimate()
    }

    /// The inputs sent but not yet applied (delay compensation on).
    pub fn input_buffer(&self) -> Option<&InputBuffer> {
        self.estimation.as_ref()?.buffer.as_ref()
    }

    /// The same controller in a loop whose steps are `period` seconds apart (see
    /// [`FlightController::period`]); other spacings still shift by the time that passed.
    pub fn with_period(mut self, period: f64) -> Self {
        self.period = (period.is_finite() && period > 0.0).then_some(period);
        self
    }

    /// The regular control period, if one was given.
    pub fn period(&self) -> Option<f64> {
        self.period
    }

    /// The controller of `track` flown with the MPC settings `base` (the track's horizon, goal
    /// and `α` replace `base`'s).
    pub fn for_track(
        base: &super::mpc::MpcConfig,
        track: &Track,
        settings: SolverSettings,
    ) -> Result<Self, MpcError> {
        Self::new(TrackMpc::new(base, track)?, settings)
    }

    /// Back to before the first step: no plan, no gate behind, the estimators (if any)
    /// forgetting every measurement and the MPC back on the nominal models.
    pub fn reset(&mut self) {
        self.receding.reset();
        self.solver.reset();
        self.next = 0;
        self.last = None;
        if let Some(e) = self.estimation.as_deref_mut() {
            for g in &mut e.gates {
                g.reset();
            }
            if let Some(d) = &mut e.disturbance {
                d.reset();
            }
            if let Some(b) = &mut e.buffer {
                b.reset();
            }
            e.applied = e.nominal_quad.hover_input();
            for (i, g) in e.nominal_gates.iter().enumerate() {
                // The nominal gates were the track's: they fit it.
                let _ = self.mpc.set_gate(i, *g);
            }
            let _ = self.mpc.set_quadrotor(e.nominal_quad);
        }
    }

    /// The MPC (its track, its last problem).
    pub fn mpc(&self) -> &TrackMpc {
        &self.mpc
    }

    /// The solver: after a step, [`Solver::states`] is the plan applied (or the fallback's
    /// restart).
    pub fn solver(&self) -> &Solver<10, 4> {
        &self.solver
    }

    /// The first gate not yet crossed (the number of gates once all are).
    pub fn next_gate(&self) -> usize {
        self.next
    }

    /// The receding-horizon loop's counts (solves, cold retries, fallbacks).
    pub fn stats(&self) -> &ControlStats {
        self.receding.stats()
    }

    /// One control step at time `t` \[s\] from the measured quadrotor `quad` and gate states
    /// `gates` (one per gate of the track): `policy` decides, the MPC is solved, and the
    /// command for the next period is returned.
    pub fn act(
        &mut self,
        t: f64,
        quad: &State,
        gates: &[GateState],
        policy: &mut dyn TrackPolicy,
    ) -> Result<Command, ControlError> {
        self.check(t, gates)?;
        self.update_gates(quad);
        let Some(mut e) = self.estimation.take() else {
            let started = Instant::now();
            let decision = policy.decide(&self.mpc, t, quad, gates, self.next);
            let policy_time = started.elapsed();
            let mut command = self.solve(t, quad, gates, decision);
            command.policy_time = policy_time;
            return Ok(command);
        };
        // The policy decides from what the MPC plans from: the estimates, at the time the
        // plan starts (after the delay).
        let (t_plan, plan_quad) = self.estimate(&mut e, t, quad, gates);
        let started = Instant::now();
        let decision = policy.decide(&self.mpc, t_plan, &plan_quad, &e.gate_states, self.next);
        let policy_time = started.elapsed();
        let mut command = self.solve_estimated(&mut e, t, quad, &plan_quad, decision);
        self.estimation = Some(e);
        command.policy_time = policy_time;
        Ok(command)
    }

    /// [`FlightController::act`] with a decision made elsewhere (a Python agent, a fixed
    /// schedule).
    pub fn act_with(
        &mut self,
        t: f64,
        quad: &State,
        gates: &[GateState],
        decision: TrackDecision,
    ) -> Result<Command, ControlError> {
        self.check(t, gates)?;
        self.update_gates(quad);
        let Some(mut e) = self.estimation.take() else {
            return Ok(self.solve(t, quad, gates, decision));
        };
        let (_, plan_quad) = self.estimate(&mut e, t, quad, gates);
        let command = self.solve_estimated(&mut e, t, quad, &plan_quad, decision);
        self.estimation = Some(e);
        Ok(command)
    }

    /// Feeds the measurements to the estimators and gives the MPC their models; returns the
    /// time and the quadrotor state the plan starts from (with delay compensation, both after
    /// the delay), `e.gate_states` the gates' states then.
    fn estimate(
        &mut self,
        e: &mut Estimation,
        t: f64,
        quad: &State,
        gates: &[GateState],
    ) -> (f64, State) {
        e.gate_states.copy_from_slice(gates);
        for (i, est) in e.gates.iter_mut().enumerate() {
            // Only the measured angle or offset: the rate is the filter's. A measurement the
            // filter refuses (not finite) leaves the measured state to the solver to reject.
            if let Ok(g) = est.update(t, gates[i][0]) {
                if self.mpc.set_gate(i, g.gate).is_ok() {
                    e.gate_states[i] = g.state;
                }
            }
        }
        if let Some(d) = &mut e.disturbance {
            if let Ok(estimate) = d.update(t, quad, &e.applied) {
                // An invalid estimate (it never is: k is floored) keeps the previous model.
                let _ = self.mpc.set_quadrotor(estimate.model);
            }
        }
        let Some(buffer) = &e.buffer else {
            return (t, *quad);
        };
        let n = buffer.steps();
        if n == 0 {
            return (t, *quad);
        }
        let substeps = self.mpc.config().substeps;
        let ahead = buffer.predict(quad, self.mpc.quadrotor(), e.step, substeps);
        for (s, g) in e.gate_states.iter_mut().zip(&self.mpc.track().gates) {
            for _ in 0..n {
                *s = g.step(s, e.step, substeps);
            }
        }
        (t + n as f64 * e.step, ahead)
    }

    /// [`Self::solve`] from the estimates; records the command in the delay buffer and the
    /// input the plant applies now for the next disturbance update.
    fn solve_estimated(
        &mut self,
        e: &mut Estimation,
        t: f64,
        measured: &State,
        plan_quad: &State,
        decision: TrackDecision,
    ) -> Command {
        let gates = std::mem::take(&mut e.gate_states);
        let command = self.solve(t, plan_quad, &gates, decision);
        e.gate_states = gates;
        // The gates behind are counted from the measured quadrotor, not the predicted one.
        self.last = Some((t, *measured));
        e.applied = match &mut e.buffer {
            Some(b) => b.push(command.input),
            None => command.input,
        };
        command
    }

    fn check(&self, t: f64, gates: &[GateState]) -> Result<(), ControlError> {
        let expected = self.mpc.track().gates.len();
        if gates.len() != expected {
            return Err(ControlError::GateCount {
                found: gates.len(),
                expected,
            });
        }
        // A non-finite state is the solver's to reject: the step falls back (status
        // `non_finite`), as a diverged plant's would.
        if !t.is_finite() {
            return Err(ControlError::NonFiniteTime);
        }
        if let Some((previous, _)) = self.last {
            if t < previous {
                return Err(ControlError::TimeBackwards { t, previous });
            }
        }
        Ok(())
    }

    /// A gate is behind once the measured quadrotor has crossed its plane since the previous
    /// step (passed or not: the MPC then drops it).
    fn update_gates(&mut self, quad: &State) {
        if !self.drop_crossed {
            return;
        }
        if let Some((_, before)) = &self.last {
            if let Some(gate) = self.mpc.track().gates.get(self.next) {
                let plane = gate.plane();
                if before[0] < plane && quad[0] >= plane {
                    self.next += 1;
                }
            }
        }
    }

    fn solve(
        &mut self,
        t: f64,
        quad: &State,
        gates: &[GateState],
        decision: TrackDecision,
    ) -> Command {
        let config = self.mpc.config();
        // The hover of the model the MPC predicts with (the configuration's unless the
        // disturbance estimator replaced it).
        let (dt, hover) = (config.dt, self.mpc.quadrotor().hover_input());
        // The shift is the time that passed since the previous step, in MPC intervals.
        let elapsed = self.last.map_or(0.0, |(t0, _)| match self.period {
            Some(p) if ((t - t0) - p).abs() <= 1e-9 => p / dt,
            _ => (t - t0) / dt,
        });
        let alpha = config.alpha;
        self.mpc
            .set_problem(quad, gates, self.next, decision.weighting(alpha));
        if self.recovery_guess && !self.receding.has_plan() {
            // Upside-down starts: their cold solve needs more than the iteration limit.
            let guess = upright_hover_guess(quad, self.mpc.config());
            self.receding.set_recovery_guess(&guess, &[hover]);
        }
        let ControlStep {
            input,
            status,
            iterations,
            solve_time,
            source,
        } = self
            .receding
            .step_after(&mut self.solver, self.mpc.ocp(), elapsed, hover);
        let next_gate = self.next;
        self.last = Some((t, *quad));
        Command {
            input,
            decision,
            status,
            source,
            iterations,
            solve_time,
            policy_time: Duration::ZERO,
            next_gate,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{rk4_step, ContinuousModel};
    use crate::task::perturbation::Perturbation;
    use crate::task::sim::SimConfig;
    use crate::task::track::{run_track_episode, HeuristicPolicy};
    use crate::task::{Case, MpcConfig};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn mg2_controller() -> FlightController {
        FlightController::for_track(
            &MpcConfig::default(),
            &Track::mg2(),
            SolverSettings::default(),
        )
        .unwrap()
    }

    fn start() -> (State, Vec<GateState>) {
        let quad = State::from([-1.0, 0.3, 2.0, 1.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0]);
        (
            quad,
            vec![GateState::new(1.2, 0.0), GateState::new(-1.0, 0.2)],
        )
    }

    /// Flies mg2 with `periods` between control steps, the plant integrated here (outside the
    /// crate's loop) from the commands alone: the quadrotor's states at each step.
    fn fly_by_hand(periods: &[f64]) -> (Vec<State>, FlightController) {
        let track = Track::mg2();
        let model = MpcConfig::default().quadrotor;
        let mut controller = mg2_controller();
        let (mut quad, mut gates) = start();
        let (mut t, mut states) = (0.0, vec![quad]);
        for &dt in periods {
            let command = controller
                .act(t, &quad, &gates, &mut HeuristicPolicy::default())
                .unwrap();
            let u = command.input;
            quad = rk4_step(|x| model.f(x, &u), &quad, dt, 4);
            for (s, g) in gates.iter_mut().zip(&track.gates) {
                *s = g.step(s, dt, 4);
            }
            t += dt;
            states.push(quad);
        }
        (states, controller)
    }

    #[test]
    fn the_controller_in_a_plant_of_its_own_flies_as_the_crate_loop() {
        let sim = SimConfig {
            steps: 120,
            ..SimConfig::default()
        };
        let flown = run_track_episode(
            mg2_controller(),
            &mut HeuristicPolicy::default(),
            start(),
            &sim,
            &Perturbation::default(),
            0,
        );
        // The same period, but times accumulated by hand (0.02 + 0.02 + … is not k·0.02): the
        // controller shifts by its period, not by the rounded difference of two times.
        let mut controller = mg2_controller().with_period(sim.step);
        let track = Track::mg2();
        let model = MpcConfig::default().quadrotor;
        let (mut quad, mut gates) = start();
        let mut t = 0.0;
        for k in 0..sim.steps {
            assert_eq!(quad, flown.trajectory[k], "step {k}");
            let u = controller
                .act(t, &quad, &gates, &mut HeuristicPolicy::default())
                .unwrap()
                .input;
            assert_eq!(u, flown.inputs[k], "step {k}");
            quad = rk4_step(|x| model.f(x, &u), &quad, sim.step, sim.substeps);
            for (s, g) in gates.iter_mut().zip(&track.gates) {
                *s = g.step(s, sim.step, sim.substeps);
            }
            t += sim.step;
        }
        // The controller's own bookkeeping of the gates behind is the plant's.
        let crossed = flown.crossings.iter().filter(|c| c.is_some()).count();
        assert!(crossed >= 1);
        assert_eq!(controller.next_gate(), crossed);
    }

    #[test]
    fn irregular_control_periods_fly_the_regular_flight() {
        let regular = vec![0.02; 150];
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let jittered: Vec<f64> = (0..150).map(|_| rng.random_range(0.012..0.028)).collect();
        let (a, ca) = fly_by_hand(&regular);
        let (b, cb) = fly_by_hand(&jittered);
        for c in [&ca, &cb] {
            assert_eq!(c.stats().failures, 0);
            assert_eq!(c.next_gate(), 2, "both gates behind");
        }
        // Compare where the two flights are at the same times (linear interpolation of the
        // jittered one between its steps).
        let mut tb = vec![0.0];
        for dt in &jittered {
            tb.push(tb.last().unwrap() + dt);
        }
        let mut worst: f64 = 0.0;
        for (k, xa) in a.iter().enumerate().take(140) {
            let t = k as f64 * 0.02;
            let j = tb.partition_point(|&s| s <= t).clamp(1, tb.len() - 1);
            let s = (t - tb[j - 1]) / (tb[j] - tb[j - 1]);
            let p = b[j - 1].fixed_rows::<3>(0) * (1.0 - s) + b[j].fixed_rows::<3>(0) * s;
            worst = worst.max((xa.fixed_rows::<3>(0) - p).norm());
        }
        assert!(worst < 0.05, "the flights part by {worst} m");
        // Shifted by the real elapsed time, the jittered loop's warm starts are as near their
        // solutions as the regular loop's: about as many Newton iterations per step.
        let per_step = |c: &FlightController| c.stats().iterations as f64 / 150.0;
        assert!(
            per_step(&cb) < per_step(&ca) + 1.5,
            "{} vs {}",
            per_step(&cb),
            per_step(&ca)
        );
    }

    /// A decision's own spread α reaches the MPC: the command equals that of a controller whose
    /// MPC has that α, and differs from the one the MPC's own α gives.
    #[test]
    fn a_decided_alpha_is_the_one_the_mpc_weighs_with() {
        let case = Case::fixed_start();
        let command = |alpha: f64, decision: TrackDecision| {
            let config = MpcConfig {
                alpha,
                ..MpcConfig::default()
            };
            let mut c = FlightController::single_gate(&config, SolverSettings::default()).unwrap();
            c.act_with(0.0, &case.quad, &[case.gate], decision)
                .unwrap()
                .input
        };
        let high = TrackDecision::high(&[1.1]);
        let decided = command(10.0, high.with_alpha(40.0));
        assert_eq!(decided, command(40.0, high));
        assert!((decided - command(10.0, high)).norm() > 1e-6);
        assert_eq!(high.with_alpha(40.0).alpha(), Some(40.0));
        assert_eq!(TrackDecision::Standard.with_alpha(40.0).alpha(), None);
    }

    #[test]
    fn bad_measurements_are_refused_with_what_was_expected() {
        let mut c = mg2_controller();
        let quad = start().0;
        let e = c
            .act_with(0.0, &quad, &[GateState::zeros()], TrackDecision::Standard)
            .unwrap_err();
        assert_eq!(
            e,
            ControlError::GateCount {
                found: 1,
                expected: 2
            }
        );
        assert!(e.to_string().contains("expected"));
        let gates = start().1;
        c.act_with(1.0, &quad, &gates, TrackDecision::Standard)
            .unwrap();
        let e = c
            .act_with(0.5, &quad, &gates, TrackDecision::Standard)
            .unwrap_err();
        assert!(matches!(e, ControlError::TimeBackwards { .. }));
        assert!(c
            .act_with(f64::NAN, &quad, &gates, TrackDecision::Standard)
            .is_err());
        // A non-finite state is the solver's to reject: the command falls back, no panic.
        let mut nan = quad;
        nan[0] = f64::NAN;
        let command = c
            .act_with(1.02, &nan, &gates, TrackDecision::Standard)
            .unwrap();
        assert!(!command.status.is_success());
        assert!(command.input.iter().all(|v| v.is_finite()));
    }
}
