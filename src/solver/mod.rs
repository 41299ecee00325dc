//! The NMPC solver: a primal-dual interior-point method with the exact Hessian of the
//! Lagrangian, whose Newton steps are computed by a Riccati recursion (O(H) per iteration).
//!
//! * [`SolverSettings`]: every tuning parameter, with its default documented on the field.
//! * [`Solver`]: the workspace (sized once per horizon) and the current primal-dual iterate,
//!   which is the warm start of the next solve.
//! * [`SolveStatus`]: every way a solve ends. Bad problem data is an error ([`SolveError`]);
//!   non-convergence is a status inside `Ok`.

mod bounds;
mod ipm;
mod iterate;
pub mod riccati;
mod workspace;

pub use ipm::Solver;
pub use iterate::Iterate;

use std::time::Duration;

/// How the solver starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// From the cold guess: every state at `x_init`, inputs at the input references.
    Cold,
    /// From the solver's current iterate (e.g. after [`Solver::shift`]), multipliers included.
    /// Falls back to a cold start when the solver holds no iterate for this horizon.
    Warm,
}

/// Tuning parameters. Build with [`SolverSettings::default`] and the `with_*` methods, then
/// validate once with [`SolverSettings::validate`] (done by [`Solver::new`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SolverSettings {
    /// KKT tolerance: stationarity (scaled as in IPOPT by the multipliers' size), dynamics
    /// defects (∞-norm) and complementarity at `μ = 0`. Default `1e-6`.
    pub tolerance: f64,
    /// A solve that stops early (iteration or time limit) with a KKT error below this is
    /// reported [`SolveStatus::Acceptable`]. Default `1e-3`.
    pub acceptable_tolerance: f64,
    /// Iteration limit. Default `100`.
    pub max_iterations: usize,
    /// Wall-time budget per solve; `None` for none. Default `None`.
    pub time_budget: Option<Duration>,
    /// Initial barrier parameter on a cold start. Default `0.1` (IPOPT's).
    pub mu_init: f64,
    /// Initial barrier parameter on a warm start, raised to the final `tolerance / 10` if below.
    /// Default `1e-7`: a warm start is close to the solution, and starting at the final barrier
    /// parameter saves about one Newton iteration in ten (closed loop 4.1 → 3.8 iterations per
    /// solve, Algorithm 1 at the fixed start 2 034 → 1 763) without losing solves.
    pub mu_init_warm: f64,
    /// Barrier subproblem tolerance factor `κ_ε`: μ decreases once the barrier error is below
    /// `κ_ε μ`. Default `10`.
    pub kappa_epsilon: f64,
    /// Linear barrier decrease factor `κ_μ`. Default `0.2`.
    pub kappa_mu: f64,
    /// Superlinear barrier decrease exponent `θ_μ`. Default `1.5`.
    pub theta_mu: f64,
    /// Lower limit of the fraction-to-boundary parameter `τ`. Default `0.99`.
    pub tau_min: f64,
    /// Armijo constant of the merit line search. Default `1e-4`.
    pub armijo: f64,
    /// Backtracking halvings before the line search fails. Default `40`.
    pub max_backtracks: usize,
    /// First Hessian regularisation tried when the inertia is wrong. Default `1e-4`.
    pub regularization_init: f64,
    /// Largest Hessian regularisation before giving up. Default `1e12`.
    pub regularization_max: f64,
    /// Try second-order corrections when the full step is rejected. Default `true`.
    pub second_order_correction: bool,
    /// Barrier parameter held during real-time iterations. Default `1e-3`.
    pub rti_mu: f64,
    /// Step length of a real-time iteration (before the fraction-to-boundary rule). Default `1.0`.
    pub rti_step: f64,
    /// Mehrotra's second-order corrector on the complementarity (one extra vector sweep with
    /// the same factorisation per iteration), used once the scaled KKT error is below
    /// [`SolverSettings::corrector_threshold`]: far from a solution it hurts robustness (on
    /// SPEC §4's random starts it cut the converged fraction from 98 % to 38 %). Default `true`.
    pub corrector: bool,
    /// KKT error below which the corrector is used. Default `1e-2`.
    pub corrector_threshold: f64,
    /// Print one line per iteration to standard error (KKT error, μ, step, regularisation).
    /// Default `false`.
    pub verbose: bool,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            tolerance: 1e-6,
            acceptable_tolerance: 1e-3,
            max_iterations: 100,
            time_budget: None,
            mu_init: 0.1,
            mu_init_warm: 1e-7,
            kappa_epsilon: 10.0,
            kappa_mu: 0.2,
            theta_mu: 1.5,
            tau_min: 0.99,
            armijo: 1e-4,
            max_backtracks: 40,
            regularization_init: 1e-4,
            regularization_max: 1e12,
            second_order_correction: true,
            rti_mu: 1e-3,
            rti_step: 1.0,
            corrector: true,
            corrector_threshold: 1e-2,
            verbose: false,
        }
    }
}

macro_rules! with {
    ($(#[$doc:meta] $name:ident : $field:ident : $ty:ty),* $(,)?) => {
        impl SolverSettings {
            $(#[$doc] pub fn $name(mut self, v: $ty) -> Self { self.$field = v; self })*
        }
    };
}

with! {
    /// Sets [`SolverSettings::tolerance`].
    with_tolerance: tolerance: f64,
    /// Sets [`SolverSettings::acceptable_tolerance`].
    with_acceptable_tolerance: acceptable_tolerance: f64,
    /// Sets [`SolverSettings::max_iterations`].
    with_max_iterations: max_iterations: usize,
    /// Sets [`SolverSettings::time_budget`].
    with_time_budget: time_budget: Option<Duration>,
    /// Sets [`SolverSettings::mu_init`].
    with_mu_init: mu_init: f64,
    /// Sets [`SolverSettings::mu_init_warm`].
    with_mu_init_warm: mu_init_warm: f64,
    /// Sets [`SolverSettings::second_order_correction`].
    with_second_order_correction: second_order_correction: bool,
    /// Sets [`SolverSettings::rti_mu`].
    with_rti_mu: rti_mu: f64,
    /// Sets [`SolverSettings::rti_step`].
    with_rti_step: rti_step: f64,
    /// Sets [`SolverSettings::corrector`].
    with_corrector: corrector: bool,
    /// Sets [`SolverSettings::verbose`].
    with_verbose: verbose: bool,
}

impl SolverSettings {
    /// Checks every parameter's range; the error names the field and the allowed range.
    pub fn validate(&self) -> Result<(), SolveError> {
        let check = |ok: bool, field: &'static str, value: f64, expected: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(SolveError::InvalidSetting {
                    field,
                    value,
                    expected,
                })
            }
        };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        check(pos(self.tolerance), "tolerance", self.tolerance, "> 0")?;
        check(
            pos(self.acceptable_tolerance) && self.acceptable_tolerance >= self.tolerance,
            "acceptable_tolerance",
            self.acceptable_tolerance,
            ">= tolerance",
        )?;
        check(
            self.max_iterations > 0,
            "max_iterations",
            self.max_iterations as f64,
            ">= 1",
        )?;
        check(pos(self.mu_init), "mu_init", self.mu_init, "> 0")?;
        check(
            pos(self.mu_init_warm),
            "mu_init_warm",
            self.mu_init_warm,
            "> 0",
        )?;
        check(
            pos(self.kappa_epsilon),
            "kappa_epsilon",
            self.kappa_epsilon,
            "> 0",
        )?;
        check(
            self.kappa_mu > 0.0 && self.kappa_mu < 1.0,
            "kappa_mu",
            self.kappa_mu,
            "in (0, 1)",
        )?;
        check(
            self.theta_mu > 1.0 && self.theta_mu < 2.0,
            "theta_mu",
            self.theta_mu,
            "in (1, 2)",
        )?;
        check(
            self.tau_min > 0.0 && self.tau_min < 1.0,
            "tau_min",
            self.tau_min,
            "in (0, 1)",
        )?;
        check(
            self.armijo > 0.0 && self.armijo < 0.5,
            "armijo",
            self.armijo,
            "in (0, 0.5)",
        )?;
        check(
            self.max_backtracks > 0,
            "max_backtracks",
            self.max_backtracks as f64,
            ">= 1",
        )?;
        check(
            pos(self.regularization_init),
            "regularization_init",
            self.regularization_init,
            "> 0",
        )?;
        check(
            pos(self.regularization_max) && self.regularization_max > self.regularization_init,
            "regularization_max",
            self.regularization_max,
            "> regularization_init",
        )?;
        check(pos(self.rti_mu), "rti_mu", self.rti_mu, "> 0")?;
        check(
            self.rti_step > 0.0 && self.rti_step <= 1.0,
            "rti_step",
            self.rti_step,
            "in (0, 1]",
        )?;
        Ok(())
    }
}

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SolveStatus {
    /// The KKT conditions hold to [`SolverSettings::tolerance`].
    Converged,
    /// Stopped by a limit with the KKT error below [`SolverSettings::acceptable_tolerance`].
    Acceptable,
    /// The iteration limit was reached.
    MaxIterations,
    /// The time budget ran out.
    TimeLimit,
    /// The line search found no acceptable step.
    LineSearchFailed,
    /// The Hessian could not be regularised to the right inertia.
    RegularizationFailed,
    /// A NaN or infinity appeared in the iterate or the model's output.
    NonFinite,
}

impl SolveStatus {
    /// Converged or acceptable: the iterate can be used as a solution.
    pub fn is_success(self) -> bool {
        matches!(self, SolveStatus::Converged | SolveStatus::Acceptable)
    }

    /// The snake-case name used in JSON output.
    pub fn as_str(self) -> &'static str {
        match self {
            SolveStatus::Converged => "converged",
            SolveStatus::Acceptable => "acceptable",
            SolveStatus::MaxIterations => "max_iterations",
            SolveStatus::TimeLimit => "time_limit",
            SolveStatus::LineSearchFailed => "line_search_failed",
            SolveStatus::RegularizationFailed => "regularization_failed",
            SolveStatus::NonFinite => "non_finite",
        }
    }
}

/// Errors that prevent a solve from starting.
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
pub enum SolveError {
    /// Invalid problem data.
    #[error("invalid problem: {0}")]
    Problem(#[from] crate::ocp::OcpError),
    /// A setting outside its range.
    #[error("invalid solver setting {field} = {value}: expected {expected}")]
    InvalidSetting {
        /// Field name.
        field: &'static str,
        /// The value.
        value: f64,
        /// The allowed range.
        expected: &'static str,
    },
    /// A real-time feedback was asked for without a preparation.
    #[error("real-time feedback called before a preparation")]
    NotPrepared,
}

/// KKT residuals at the returned iterate (∞-norms, unscaled).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct KktResiduals {
    /// Gradient of the Lagrangian.
    pub stationarity: f64,
    /// Dynamics defects `F(x_k, u_k) − x_{k+1}`.
    pub defects: f64,
    /// Complementarity `z · slack` (at μ = 0).
    pub complementarity: f64,
    /// Stationarity divided by IPOPT's multiplier scale `s_d`.
    pub stationarity_scaled: f64,
    /// The scaled error compared with the tolerance.
    pub scaled_error: f64,
}

/// Where a solve's time went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timing {
    /// Model derivatives (linearisation, second order) and gradients.
    pub derivatives: Duration,
    /// Riccati factorisation and solves, including inertia corrections.
    pub linear_algebra: Duration,
    /// Merit evaluations in the line search (and second-order corrections).
    pub line_search: Duration,
    /// The whole solve.
    pub total: Duration,
}

/// Result of a solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveReport {
    /// How the solve ended.
    pub status: SolveStatus,
    /// Newton iterations taken.
    pub iterations: usize,
    /// The objective `J` at the returned iterate.
    pub objective: f64,
    /// KKT residuals at the returned iterate.
    pub kkt: KktResiduals,
    /// Final barrier parameter.
    pub mu: f64,
    /// Largest Hessian regularisation used.
    pub max_regularization: f64,
    /// Time breakdown.
    pub timing: Timing,
}
