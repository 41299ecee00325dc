//! The NMPC solver: a primal-dual interior-point method with the exact Hessian of the
//! Lagrangian, whose Newton steps are computed by a Riccati recursion (O(H) per iteration).
//!
//! * [`SolverSettings`]: every tuning parameter, with its default documented on the field.
//! * [`Solver`]: the workspace (sized once per horizon) and the current primal-dual iterate,
//!   which is the warm start of the next solve.
//! * Sensitivities of a converged solution ([`Solver::solution_derivative`], [`Solver::adjoint`]):
//!   the derivative of the optimal trajectory with respect to the problem's data
//!   ([`ProblemDerivative`]), from the KKT matrix at the solution.
//! * [`SolveStatus`]: every way a solve ends. Bad problem data is an error ([`SolveError`]);
//!   non-convergence is a status inside `Ok`.

mod bounds;
mod ipm;
mod iterate;
pub mod riccati;
pub use crate::simd::kernel_instruction_set;
mod workspace;

pub use ipm::{
    Adjoint, ProblemDerivative, SensitivityError, SensitivityInfo, SolutionDerivative, Solver,
};
pub use iterate::Iterate;

use crate::param::{check, count, positive, ParamError};
use std::time::Duration;

/// How the solver starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// From the cold guess: every state at `x_init`, inputs at the input references.
    Cold,
    /// From the solver's current iterate (e.g. after [`Solver::shift`]), multipliers included,
    /// with the small warm barrier parameter `mu_init_warm`: for an iterate near the solution
    /// (the previous control step's, shifted). Falls back to a cold start when the solver holds
    /// no iterate for this horizon.
    Warm,
    /// From the primal trajectory given to [`Solver::set_guess`], with the cold start's barrier
    /// parameter `mu_init` and fresh multipliers: for a guess that is not near the solution
    /// (an interpolation, a demonstration, a plan of another model). Falls back to a cold start
    /// when the solver holds no iterate.
    ///
    /// Use it where the cold guess (every state at `x_init`) lands in a poor local minimum:
    /// problems with several (a swing-up, an obstacle passed on either side) converge to the
    /// one nearest the start, so a guess on the right side of the others decides the answer.
    Guess,
}

crate::schema! {
/// Tuning parameters. Build with [`SolverSettings::default`] and the `with_*` methods, then
/// validate once with [`SolverSettings::validate`] (done by [`Solver::new`]). Also the
/// configuration file's `[solver]` and `[collect.teacher.solver]` tables.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSettings {
    /// KKT tolerance: stationarity (scaled as in IPOPT by the multipliers' size), dynamics
    /// defects (∞-norm) and complementarity at `μ = 0`; finite, > 0 (default `1e-6`; the
    /// teacher's `1e-4`).
    pub tolerance: f64,
    /// A solve that stops early (iteration or time limit) with a KKT error below this is
    /// reported [`SolveStatus::Acceptable`]. Default `1e-3`; finite, >= tolerance.
    pub acceptable_tolerance: f64,
    /// Newton iteration limit per solve; an integer in 1..=1000000 (default `100`; the
    /// teacher's `30`).
    pub max_iterations: usize,
    /// Wall-time budget per solve (a zero budget stops at the first check), in the file in
    /// milliseconds (`time_budget_ms`, nanosecond resolution; in (0, 1e12] there). Default
    /// `None`: no budget (the key absent).
    #[serde(rename = "time_budget_ms", with = "budget_ms")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_budget: Option<Duration>,
    /// Stop at the solution of the barrier problem with this barrier parameter `μ` instead of
    /// driving `μ` down to `tolerance / 10`: the KKT conditions that `tolerance` measures then
    /// have `z·s = μ`, and the solution and its sensitivities are smooth in the problem's data
    /// (the smoothed derivatives that acados and leap-c offer; inputs near a bound move
    /// continuously instead of switching). Default `None`: absent, the true solution; finite,
    /// > 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_barrier: Option<f64>,
    /// Initial barrier parameter on a cold start. Default `0.1` (IPOPT's); finite, > 0.
    pub mu_init: f64,
    /// Initial barrier parameter on a warm start, raised to the final `tolerance / 10` if below.
    /// Default `1e-7`: a warm start is close to the solution, and starting at the final barrier
    /// parameter saves about one Newton iteration in ten (closed loop 4.1 → 3.8 iterations per
    /// solve, Algorithm 1 at the fixed start 2 034 → 1 763) without losing solves; finite, > 0.
    pub mu_init_warm: f64,
    /// Barrier subproblem tolerance factor `κ_ε`: μ decreases once the barrier error is below
    /// `κ_ε μ`. Default `10`; finite, > 0.
    pub kappa_epsilon: f64,
    /// Linear barrier decrease factor `κ_μ`. Default `0.2`; in (0, 1).
    pub kappa_mu: f64,
    /// Superlinear barrier decrease exponent `θ_μ`. Default `1.5`; in (1, 2).
    pub theta_mu: f64,
    /// Lower limit of the fraction-to-boundary parameter `τ`. Default `0.99`; in (0, 1).
    pub tau_min: f64,
    /// Armijo constant of the merit line search. Default `1e-4`; in (0, 0.5).
    pub armijo: f64,
    /// Backtracking halvings before the line search fails. Default `40`; an integer in
    /// 1..=1000.
    pub max_backtracks: usize,
    /// First Hessian regularisation tried when the inertia is wrong. Default `1e-4`; finite,
    /// > 0.
    pub regularization_init: f64,
    /// Largest Hessian regularisation before giving up. Default `1e12`; finite,
    /// > regularization_init.
    pub regularization_max: f64,
    /// Try second-order corrections when the full step is rejected. Default `true`.
    pub second_order_correction: bool,
    /// Barrier parameter held during real-time iterations. Default `1e-3`; finite, > 0.
    pub rti_mu: f64,
    /// Step length of a real-time iteration (before the fraction-to-boundary rule). Default
    /// `1.0`; in (0, 1].
    pub rti_step: f64,
    /// Mehrotra's second-order corrector on the complementarity (one extra vector sweep with
    /// the same factorisation per iteration), used once the scaled KKT error is below
    /// [`SolverSettings::corrector_threshold`]: far from a solution it hurts robustness (on
    /// docs/problem.md §4's random starts it cut the converged fraction from 98 % to 38 %).
    /// Default `true`.
    pub corrector: bool,
    /// Scaled KKT error below which the corrector is used. Default `1e-2`; finite, > 0.
    pub corrector_threshold: f64,
    /// Print one line per iteration to standard error (KKT error, μ, step, regularisation).
    /// Default `false`.
    pub verbose: bool,
}
}

/// The time budget as milliseconds in the file: read as `Duration::try_from_secs_f64(ms /
/// 1e3)`, written as whole nanoseconds / 1e6 (the same value for a budget given to the
/// nanosecond).
mod budget_ms {
    use serde::{de::Error, Deserialize, Deserializer, Serializer};
    use std::time::Duration;

    pub fn serialize<S: Serializer>(d: &Option<Duration>, s: S) -> Result<S::Ok, S::Error> {
        match d {
            Some(d) => s.serialize_some(&(d.as_nanos() as f64 / 1e6)),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Duration>, D::Error> {
        let ms = f64::deserialize(d)?;
        let ok = ms > 0.0 && ms <= 1e12; // false for NaN
        let budget = Duration::try_from_secs_f64(ms / 1e3).ok().filter(|_| ok);
        budget.map(Some).ok_or_else(|| {
            D::Error::custom(format!(
                "{} is not {}",
                crate::param::fmt_f64(ms),
                super::BUDGET
            ))
        })
    }
}

/// What `time_budget_ms` allows.
const BUDGET: &str = "a finite number of milliseconds in (0, 1e12], or no key for no budget";

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            tolerance: 1e-6,
            acceptable_tolerance: 1e-3,
            max_iterations: 100,
            time_budget: None,
            final_barrier: None,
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
    /// Sets [`SolverSettings::final_barrier`].
    with_final_barrier: final_barrier: Option<f64>,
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
    /// The barrier parameter a solve ends at: [`SolverSettings::final_barrier`], else
    /// `tolerance / 10`.
    pub fn final_barrier_parameter(&self) -> f64 {
        self.final_barrier.unwrap_or(self.tolerance / 10.0)
    }

    /// Checks every parameter's range (as documented on the fields); the error names the field,
    /// the value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        let open = |name, v: f64, lo: f64, hi: f64| {
            check(
                v > lo && v < hi,
                name,
                v,
                &format!("a number in ({lo}, {hi})"),
            )
        };
        positive("tolerance", self.tolerance)?;
        let acceptable = self.acceptable_tolerance;
        check(
            acceptable.is_finite() && acceptable >= self.tolerance,
            "acceptable_tolerance",
            acceptable,
            "a finite number >=",
        )
        .map_err(|e| e.bounded_by("tolerance", self.tolerance))?;
        count("max_iterations", self.max_iterations as u64, 1, 1_000_000)?;
        if let Some(mu) = self.final_barrier {
            positive("final_barrier", mu)?;
        }
        positive("mu_init", self.mu_init)?;
        positive("mu_init_warm", self.mu_init_warm)?;
        positive("kappa_epsilon", self.kappa_epsilon)?;
        open("kappa_mu", self.kappa_mu, 0.0, 1.0)?;
        open("theta_mu", self.theta_mu, 1.0, 2.0)?;
        open("tau_min", self.tau_min, 0.0, 1.0)?;
        open("armijo", self.armijo, 0.0, 0.5)?;
        count("max_backtracks", self.max_backtracks as u64, 1, 1_000)?;
        positive("regularization_init", self.regularization_init)?;
        let max = self.regularization_max;
        check(
            max.is_finite() && max > self.regularization_init,
            "regularization_max",
            max,
            "a finite number >",
        )
        .map_err(|e| e.bounded_by("regularization_init", self.regularization_init))?;
        positive("rti_mu", self.rti_mu)?;
        let step = self.rti_step;
        check(
            step > 0.0 && step <= 1.0,
            "rti_step",
            step,
            "a number in (0, 1]",
        )?;
        positive("corrector_threshold", self.corrector_threshold)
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

impl SolveStatus {
    /// Every status, in the order of the enum.
    pub const ALL: [SolveStatus; 7] = [
        SolveStatus::Converged,
        SolveStatus::Acceptable,
        SolveStatus::MaxIterations,
        SolveStatus::TimeLimit,
        SolveStatus::LineSearchFailed,
        SolveStatus::RegularizationFailed,
        SolveStatus::NonFinite,
    ];

    /// Its position in [`SolveStatus::ALL`] (the declaration order).
    fn index(self) -> usize {
        self as usize
    }
}

/// Solves counted by how they ended (a small fixed array: cheap to copy and to merge).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StatusCounts([usize; 7]);

impl StatusCounts {
    /// Counts one solve that ended with `status`.
    pub fn add(&mut self, status: SolveStatus) {
        self.0[status.index()] += 1;
    }

    /// Solves that ended with `status`.
    pub fn get(&self, status: SolveStatus) -> usize {
        self.0[status.index()]
    }

    /// Adds every count of `other`.
    pub fn merge(&mut self, other: &StatusCounts) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a += b;
        }
    }

    /// The counts added since `earlier` (a snapshot of the same counter).
    pub fn since(&self, earlier: &StatusCounts) -> StatusCounts {
        let mut out = *self;
        for (a, b) in out.0.iter_mut().zip(earlier.0) {
            *a = a.saturating_sub(b);
        }
        out
    }

    /// Solves counted.
    pub fn total(&self) -> usize {
        self.0.iter().sum()
    }

    /// Solves that did not succeed ([`SolveStatus::is_success`] false).
    pub fn failures(&self) -> usize {
        SolveStatus::ALL
            .iter()
            .filter(|s| !s.is_success())
            .map(|s| self.get(*s))
            .sum()
    }

    /// The non-zero counts of the failed statuses by name (`"max_iterations"`, ...), as JSON
    /// reports them.
    pub fn failures_by_status(&self) -> std::collections::BTreeMap<String, usize> {
        SolveStatus::ALL
            .iter()
            .filter(|s| !s.is_success() && self.get(**s) > 0)
            .map(|s| (s.as_str().to_string(), self.get(*s)))
            .collect()
    }
}

/// Errors that prevent a solve from starting.
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
pub enum SolveError {
    /// Invalid problem data.
    #[error("invalid problem: {0}")]
    Problem(#[from] crate::ocp::OcpError),
    /// A setting outside its range.
    #[error("invalid solver setting {0}")]
    InvalidSetting(#[from] ParamError),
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
    /// Complementarity `z · slack − μ` at μ = 0 (at [`SolverSettings::final_barrier`] when it
    /// is set).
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

/// Where a solve's time went, part by part, with the solve's wall time: filled only when
/// profiling is on ([`Solver::set_profiling`]; off, no clock is read for it). The parts do not
/// overlap, and `other` is the rest of `total`, so the parts sum to `total`. Divide by the
/// report's iterations for a per-iteration profile (the final evaluation at the returned
/// iterate, one more than the iterations, is included).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Profile {
    /// Model derivatives at the iterate: the step with its Jacobians and the Hessian of
    /// `λᵀF`, the general cost's derivatives, and their finiteness check.
    pub derivatives: Duration,
    /// Filling the Newton subproblem (Hessian blocks with the barrier diagonal, gradients,
    /// linearised dynamics) from the derivatives.
    pub assembly: Duration,
    /// Riccati factorisation (the backward sweep), inertia corrections included.
    pub factorization: Duration,
    /// Riccati solves: forward sweeps, and the vector-only backward sweeps of the corrector
    /// and the second-order corrections.
    pub solve: Duration,
    /// The line search without its Riccati solves: trial points (the dynamics at each),
    /// merit values, the fraction-to-boundary rule, the multiplier steps, the penalty update.
    pub line_search: Duration,
    /// KKT residuals at the iterate, the convergence test and the barrier update.
    pub residuals: Duration,
    /// Everything else (set-up, the corrector's bookkeeping, accepting the step, the final
    /// residuals and objective): `total` minus the parts above.
    pub other: Duration,
    /// The whole solve, measured on its own clock.
    pub total: Duration,
}

impl Profile {
    /// The parts by name, in the order of the fields (`total` not included).
    pub fn parts(&self) -> [(&'static str, Duration); 7] {
        [
            ("derivatives", self.derivatives),
            ("assembly", self.assembly),
            ("factorization", self.factorization),
            ("solve", self.solve),
            ("line_search", self.line_search),
            ("residuals", self.residuals),
            ("other", self.other),
        ]
    }

    /// Adds every part and the total of `other` (profiles of several solves).
    pub fn merge(&mut self, other: &Profile) {
        self.derivatives += other.derivatives;
        self.assembly += other.assembly;
        self.factorization += other.factorization;
        self.solve += other.solve;
        self.line_search += other.line_search;
        self.residuals += other.residuals;
        self.other += other.other;
        self.total += other.total;
    }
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
    /// The detailed time breakdown when profiling is on ([`Solver::set_profiling`]), else
    /// `None`.
    pub profile: Option<Profile>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_counts_index_every_status_apart() {
        let mut c = StatusCounts::default();
        for (i, s) in SolveStatus::ALL.iter().enumerate() {
            for _ in 0..=i {
                c.add(*s);
            }
        }
        for (i, s) in SolveStatus::ALL.iter().enumerate() {
            assert_eq!(c.get(*s), i + 1, "{s:?}");
        }
        assert_eq!(c.failures(), 3 + 4 + 5 + 6 + 7);
        assert_eq!(c.failures_by_status()["max_iterations"], 3);
    }
}
