//! The closed-loop controller: what a receding-horizon loop does at every control step, once.
//!
//! Per step: set the measured state (and whatever data varies in time), solve warm from the
//! previous plan shifted by the elapsed time, apply the plan's first input. When a warm solve
//! fails, retry it cold; when that fails too, fall back on the last good plan (its input for the time elapsed since, the next solve warm
//! from that plan). With no plan yet, a failed cold solve is retried from the recovery guess the
//! task may give ([`RecedingHorizon::set_recovery_guess`]), and then the safe input is applied.
//!
//! * [`RecedingHorizon`] is that logic over an [`Ocp`] and a [`Solver`] the caller owns (the
//!   task's [`FlightController`](crate::task::FlightController) uses it);
//! * [`Controller`] owns the problem and the solver as well: the one object a new robot needs.
//!
//! ```
//! use highmpc::control::Controller;
//! use highmpc::model::{DiscreteModel, Rk4};
//! use highmpc::ocp::Ocp;
//! use highmpc::solver::SolverSettings;
//! use nalgebra::SVector;
//!
//! use highmpc::model::{AdScalar, AutoDiff, AutoDiffModel};
//!
//! // A pendulum driven by a torque, to hold at the bottom from 0.5 rad.
//! #[derive(Clone)]
//! struct Torque;
//! impl AutoDiffModel<2, 1> for Torque {
//!     fn f<T: AdScalar>(&self, x: &SVector<T, 2>, u: &SVector<T, 1>) -> SVector<T, 2> {
//!         SVector::from([x[1], -x[0].sin() * 9.81 + u[0]])
//!     }
//! }
//! let model = Rk4::new(AutoDiff(Torque), 0.05, 1).unwrap();
//! let mut ocp = Ocp::new(model.clone(), 20).unwrap();
//! for w in ocp.state_weights_mut() { *w = SVector::from([10.0, 1.0]); }
//! for w in ocp.input_weights_mut() { *w = SVector::from([0.01]); }
//! ocp.set_input_bounds(SVector::from([-5.0]), SVector::from([5.0]));
//! // Control every 0.05 s = one interval of the horizon; a zero torque if all else fails.
//! let mut controller = Controller::new(ocp, SolverSettings::default(), 1.0, SVector::zeros())?;
//! let mut x = SVector::from([0.5, 0.0]);
//! for _ in 0..40 {
//!     let step = controller.control(&x);
//!     x = model.step(&x, &step.input);
//! }
//! assert!(x[0].abs() < 0.05);
//! assert_eq!(controller.stats().failures, 0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::model::DiscreteModel;
use crate::ocp::Ocp;
use crate::solver::{SolveError, SolveStatus, Solver, SolverSettings, Start};
use nalgebra::SVector;
use std::time::{Duration, Instant};

/// What one control step did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlStep<const NU: usize> {
    /// The input to apply now.
    pub input: SVector<f64, NU>,
    /// How the solve ended ([`SolveStatus::NonFinite`] also for a solve that returned an error).
    pub status: SolveStatus,
    /// Newton iterations of the solve (a cold retry's included).
    pub iterations: usize,
    /// Wall time of the solve (a cold retry's included).
    pub solve_time: Duration,
    /// Where the input came from.
    pub source: InputSource,
}

/// Where a control step's input came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputSource {
    /// The first input of this step's solution.
    Solution,
    /// The last good plan, at the time elapsed since it was made (this step's solve failed).
    PreviousPlan,
    /// The safe input (this step's solve failed and there was no plan).
    SafeInput,
}

/// Counts over the steps since the start (or the last [`RecedingHorizon::reset`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlStats {
    /// Control steps taken.
    pub steps: usize,
    /// Steps whose solve failed (each fell back).
    pub failures: usize,
    /// Failed steps that used the previous plan.
    pub previous_plan: usize,
    /// Failed steps that used the safe input.
    pub safe_input: usize,
    /// Warm (or guess) solves that failed and were retried cold.
    pub cold_retries: usize,
    /// Cold retries that succeeded (their steps count as solved, not as failures).
    pub recovered: usize,
    /// Failed solves without a plan that converged from the recovery guess (their steps count as
    /// solved, not as failures).
    pub recovered_by_guess: usize,
    /// Newton iterations over all steps.
    pub iterations: usize,
    /// Solve wall time over all steps.
    pub solve_time: Duration,
    /// The slowest solve.
    pub max_solve_time: Duration,
}

/// A primal trajectory: states and inputs.
type Trajectory<const NX: usize, const NU: usize> = (Vec<SVector<f64, NX>>, Vec<SVector<f64, NU>>);

/// The state a receding-horizon loop keeps between control steps: the last good plan, its age
/// and the shift the next solve starts from. It does not own the problem or the solver.
#[derive(Clone, Debug, Default)]
pub struct RecedingHorizon<const NX: usize, const NU: usize> {
    plan_x: Vec<SVector<f64, NX>>,
    plan_u: Vec<SVector<f64, NU>>,
    /// Time since the last good plan was made, in intervals of the horizon.
    plan_age: f64,
    /// The last step succeeded: the next one starts from its plan shifted by the time elapsed.
    pending_shift: bool,
    /// The last step fell back: the solver already holds the good plan shifted on the
    /// assumption that the next step comes this many intervals later (corrected if not).
    assumed_period: Option<f64>,
    guess_given: bool,
    /// The recovery guess for the next step: states, inputs.
    recovery: Option<Trajectory<NX, NU>>,
    stats: ControlStats,
}

impl<const NX: usize, const NU: usize> RecedingHorizon<NX, NU> {
    /// A loop before its first step (which starts the solver afresh).
    pub fn new() -> Self {
        Self::default()
    }

    /// Back to before the first step: the plan and the statistics are dropped.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The statistics so far.
    pub fn stats(&self) -> &ControlStats {
        &self.stats
    }

    /// Whether a good plan exists (a step has succeeded since the start or the last reset).
    pub fn has_plan(&self) -> bool {
        !self.plan_u.is_empty()
    }

    /// A trajectory for the next step to solve from ([`Start::Guess`]) if its solve fails with
    /// no plan to fall back on (the first steps): without one such a step applies the safe input
    /// and the next starts cold again, so a start whose cold solve needs more iterations than
    /// the limit would fail at every step. Used by the next step only (as
    /// [`Solver::set_guess`]: shorter slices hold their last entry). The track loop gives the
    /// quadrotor righted to hover ([`crate::task::upright_hover_guess`]).
    pub fn set_recovery_guess(&mut self, x: &[SVector<f64, NX>], u: &[SVector<f64, NU>]) {
        self.recovery = Some((x.to_vec(), u.to_vec()));
    }

    /// Makes the first step solve from the guess already given to `solver` with
    /// [`Solver::set_guess`] ([`Start::Guess`]) instead of starting cold.
    pub fn use_guess(&mut self) {
        self.guess_given = true;
    }

    /// One control step of a loop with a regular period: `ocp` holds this step's data (the
    /// measured initial state included). Solves warm (the first step: cold, or from the guess),
    /// and returns the input to apply. `shift` is the time one control step lasts, in
    /// intervals of the horizon (the next solve starts from this plan shifted by it);
    /// `safe_input` is applied when a solve fails before any succeeded.
    pub fn step<M: DiscreteModel<NX, NU>>(
        &mut self,
        solver: &mut Solver<NX, NU>,
        ocp: &Ocp<M, NX, NU>,
        shift: f64,
        safe_input: SVector<f64, NU>,
    ) -> ControlStep<NU> {
        self.step_after(solver, ocp, shift, safe_input)
    }

    /// One control step `elapsed` intervals of the horizon after the previous one (ignored on
    /// the first step): for loops whose period varies, the plan is shifted by the time that
    /// really passed. A regular loop calling it with its period is [`RecedingHorizon::step`].
    pub fn step_after<M: DiscreteModel<NX, NU>>(
        &mut self,
        solver: &mut Solver<NX, NU>,
        ocp: &Ocp<M, NX, NU>,
        elapsed: f64,
        safe_input: SVector<f64, NU>,
    ) -> ControlStep<NU> {
        let start = if self.stats.steps == 0 {
            if self.guess_given {
                Start::Guess
            } else {
                solver.reset();
                Start::Warm
            }
        } else {
            Start::Warm
        };
        if std::mem::take(&mut self.pending_shift) {
            solver.shift(elapsed);
        }
        if let Some(assumed) = self.assumed_period.take() {
            let correction = elapsed - assumed;
            if correction != 0.0 {
                solver.shift(correction);
            }
        }
        let solver_had_iterate = solver.has_iterate();
        let started = Instant::now();
        let report = solver.solve(ocp, start);
        let (mut status, mut iterations) = match &report {
            Ok(r) => (r.status, r.iterations),
            Err(_) => (SolveStatus::NonFinite, 0),
        };
        // A failed warm (or guess) start is retried cold: most closed-loop failures are the
        // warm start's, and a cold start converges from them (the study "Solver failures and
        // their cold restarts" in `git show 0c2046f:BENCHMARKS.md`).
        // A failed cold start is not retried (it would fail the same way), and
        // a solve that returned an error (bad data) neither.
        // Warm and Guess starts without an iterate already were cold starts.
        let cold_already = start == Start::Cold || !solver_had_iterate;
        if !status.is_success() && report.is_ok() && !cold_already {
            self.stats.cold_retries += 1;
            if let Ok(r) = solver.solve(ocp, Start::Cold) {
                iterations += r.iterations;
                if r.status.is_success() {
                    self.stats.recovered += 1;
                    status = r.status;
                }
            }
        }
        let recovery = self.recovery.take();
        if let (false, true, true, Some((x, u))) = (
            status.is_success(),
            report.is_ok(),
            self.plan_u.is_empty(),
            recovery,
        ) {
            solver.set_guess(&x, &u);
            if let Ok(r) = solver.solve(ocp, Start::Guess) {
                iterations += r.iterations;
                if r.status.is_success() {
                    self.stats.recovered_by_guess += 1;
                    status = r.status;
                }
            }
        }
        let solve_time = started.elapsed();
        let (input, source) = if status.is_success() {
            self.plan_u.clear();
            self.plan_u.extend_from_slice(solver.inputs());
            self.plan_x.clear();
            self.plan_x.extend_from_slice(solver.states());
            self.plan_age = 0.0;
            (solver.inputs()[0], InputSource::Solution)
        } else {
            self.stats.failures += 1;
            if self.plan_u.is_empty() {
                self.stats.safe_input += 1;
                solver.reset();
                (safe_input, InputSource::SafeInput)
            } else {
                self.stats.previous_plan += 1;
                self.plan_age += elapsed;
                // Inputs are held over each interval: the plan's input now is at floor(age).
                let idx = (self.plan_age.floor() as usize).min(self.plan_u.len() - 1);
                // Restart the next solve from the good plan aligned with the next step, assumed
                // as far away as this one (the next step corrects the shift if it is not).
                solver.set_guess(&self.plan_x, &self.plan_u);
                solver.shift(self.plan_age + elapsed);
                self.assumed_period = Some(elapsed);
                (self.plan_u[idx], InputSource::PreviousPlan)
            }
        };
        self.pending_shift = status.is_success();
        let s = &mut self.stats;
        s.steps += 1;
        s.iterations += iterations;
        s.solve_time += solve_time;
        s.max_solve_time = s.max_solve_time.max(solve_time);
        ControlStep {
            input,
            status,
            iterations,
            solve_time,
            source,
        }
    }
}

/// A closed-loop controller that owns its problem and its solver.
///
/// Per control step, [`Controller::control`] sets the measured state, solves warm and returns
/// the first input, falling back as [`RecedingHorizon`] says. Time-varying data (references,
/// weights) are changed between steps through [`Controller::ocp_mut`].
#[derive(Clone, Debug)]
pub struct Controller<M, const NX: usize, const NU: usize> {
    ocp: Ocp<M, NX, NU>,
    solver: Solver<NX, NU>,
    receding: RecedingHorizon<NX, NU>,
    shift: f64,
    safe_input: SVector<f64, NU>,
}

impl<M: DiscreteModel<NX, NU>, const NX: usize, const NU: usize> Controller<M, NX, NU> {
    /// A controller for `ocp` solved with `settings`. `shift` is the control period in
    /// intervals of the horizon (1.0 when the loop runs at the horizon's node spacing, 0.5 at
    /// twice its rate); `safe_input` is what it applies when a solve fails before any
    /// succeeded (a hover thrust, a zero torque: something that does no harm for one step).
    pub fn new(
        ocp: Ocp<M, NX, NU>,
        settings: SolverSettings,
        shift: f64,
        safe_input: SVector<f64, NU>,
    ) -> Result<Self, ControllerError> {
        if !(shift.is_finite() && shift > 0.0) {
            return Err(ControllerError::Shift(shift));
        }
        if safe_input.iter().any(|v| !v.is_finite()) {
            return Err(ControllerError::SafeInput);
        }
        ocp.validate().map_err(SolveError::from)?;
        let solver = Solver::new(settings, ocp.horizon())?;
        Ok(Self {
            ocp,
            solver,
            receding: RecedingHorizon::new(),
            shift,
            safe_input,
        })
    }

    /// The problem.
    pub fn ocp(&self) -> &Ocp<M, NX, NU> {
        &self.ocp
    }

    /// The problem, to change its time-varying data before the next step.
    pub fn ocp_mut(&mut self) -> &mut Ocp<M, NX, NU> {
        &mut self.ocp
    }

    /// The solver (its current plan: [`Solver::states`], [`Solver::inputs`]).
    pub fn solver(&self) -> &Solver<NX, NU> {
        &self.solver
    }

    /// A guess for the first solve (solved from with [`Start::Guess`]): e.g. an interpolation
    /// towards the goal, where the cold guess would find a poor local minimum.
    pub fn set_guess(&mut self, x: &[SVector<f64, NX>], u: &[SVector<f64, NU>]) {
        self.solver.set_guess(x, u);
        self.receding.use_guess();
    }

    /// A trajectory to retry from when the next step's solve fails before any succeeded (see
    /// [`RecedingHorizon::set_recovery_guess`]); used by that step only.
    pub fn set_recovery_guess(&mut self, x: &[SVector<f64, NX>], u: &[SVector<f64, NU>]) {
        self.receding.set_recovery_guess(x, u);
    }

    /// One control step from the measured state `x`: the input to apply now.
    pub fn control(&mut self, x: &SVector<f64, NX>) -> ControlStep<NU> {
        self.ocp.set_initial_state(*x);
        self.receding
            .step(&mut self.solver, &self.ocp, self.shift, self.safe_input)
    }

    /// The statistics since the start or the last [`Controller::reset`].
    pub fn stats(&self) -> &ControlStats {
        self.receding.stats()
    }

    /// Forgets the plan and the statistics: the next step starts cold (a new episode).
    pub fn reset(&mut self) {
        self.receding.reset();
        self.solver.reset();
    }
}

/// Invalid controller settings.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ControllerError {
    /// The shift per step is not a positive number of intervals.
    #[error(
        "shift is {0}: expected the control period in intervals of the horizon, finite and > 0"
    )]
    Shift(f64),
    /// The safe input has a non-finite entry.
    #[error("safe_input has a non-finite entry: expected finite numbers")]
    SafeInput,
    /// The problem or the solver settings are invalid.
    #[error(transparent)]
    Solve(#[from] SolveError),
}
