//! Sensitivities of the gate MPC's solution with respect to its parameters: the traversal time
//! `t_tra` and the spread `α` of the High-MPC weight, the initial state, the gate's state
//! `(θ, θ̇)` and the diagonal cost weights. Each parameter becomes a direction of the problem's
//! data ([`ProblemDerivative`]: weights, references, initial state), which the solver turns into
//! the derivative of its solution.

use super::mpc::{GateMpc, GateState, State, WeightTime, Weighting};
use crate::solver::{
    ProblemDerivative, SensitivityError, SensitivityInfo, SolutionDerivative, Solver,
};
use nalgebra::{Matrix2, SMatrix};

/// One scalar parameter of the gate MPC.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GateParameter {
    /// The traversal time `t_tra` \[s\] (High-MPC only).
    TraversalTime,
    /// The weight's spread `α` \[1/s²\] (High-MPC only).
    Alpha,
    /// Component `i` of the initial quadrotor state.
    InitialState(usize),
    /// The gate's initial angle `θ` \[rad\].
    GateAngle,
    /// The gate's initial rate `θ̇` \[rad/s\].
    GateRate,
    /// Component `i` of the tracking weight diagonal `Q_tr` (`scenario.q_track`).
    TrackWeight(usize),
    /// Component `i` of the terminal weight diagonal `Q_g` (`scenario.q_goal`).
    GoalWeight(usize),
    /// Component `i` of the input weight diagonal `Q_u` (`scenario.q_input`).
    InputWeight(usize),
}

/// The parameter groups of `highmpc solve --sensitivity NAME`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SensitivityName {
    /// `t_tra`: the traversal time.
    TraversalTime,
    /// `alpha`: the weight's spread.
    Alpha,
    /// `x0`: the 10 components of the initial state.
    InitialState,
    /// `gate`: the gate state `(θ, θ̇)`.
    Gate,
}

impl SensitivityName {
    /// Every name, in the order of the command line's help.
    pub const ALL: [SensitivityName; 4] = [
        SensitivityName::TraversalTime,
        SensitivityName::Alpha,
        SensitivityName::InitialState,
        SensitivityName::Gate,
    ];

    /// The name as written (`t_tra`, `alpha`, `x0`, `gate`).
    pub fn as_str(self) -> &'static str {
        match self {
            SensitivityName::TraversalTime => "t_tra",
            SensitivityName::Alpha => "alpha",
            SensitivityName::InitialState => "x0",
            SensitivityName::Gate => "gate",
        }
    }

    /// The scalar parameters of the group, in column order.
    pub fn parameters(self) -> Vec<GateParameter> {
        match self {
            SensitivityName::TraversalTime => vec![GateParameter::TraversalTime],
            SensitivityName::Alpha => vec![GateParameter::Alpha],
            SensitivityName::InitialState => (0..10).map(GateParameter::InitialState).collect(),
            SensitivityName::Gate => vec![GateParameter::GateAngle, GateParameter::GateRate],
        }
    }

    /// Whether the group is a vector (its outputs get one column per component).
    pub fn is_vector(self) -> bool {
        matches!(self, SensitivityName::InitialState | SensitivityName::Gate)
    }
}

impl std::str::FromStr for SensitivityName {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|n| n.as_str() == s)
            .ok_or_else(|| {
                format!("unknown sensitivity `{s}`: expected one of t_tra, alpha, x0, gate")
            })
    }
}

/// Why a gate sensitivity cannot be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GateSensitivityError {
    /// The solver has no usable solution (see [`SensitivityError`]).
    #[error(transparent)]
    Solver(#[from] SensitivityError),
    /// The parameter does not enter this problem (e.g. `t_tra` in standard MPC), or its index is
    /// out of range.
    #[error("{0}")]
    NotAParameter(String),
}

impl GateMpc {
    /// The derivative of the problem data set by [`GateMpc::set_problem`]`(quad, gate,
    /// weighting)` with respect to `parameter`, into `out` (a buffer of this horizon).
    pub fn problem_derivative(
        &self,
        parameter: GateParameter,
        gate: &GateState,
        weighting: Weighting,
        out: &mut ProblemDerivative<10, 4>,
    ) -> Result<(), GateSensitivityError> {
        let cfg = self.config();
        let h = cfg.horizon;
        out.clear();
        let index = |i: usize, n: usize, name: &str| {
            (i < n).then_some(i).ok_or_else(|| {
                GateSensitivityError::NotAParameter(format!(
                    "{name} component {i}: expected an index below {n}"
                ))
            })
        };
        let q_track = State::from(cfg.q_track);
        match parameter {
            GateParameter::TraversalTime | GateParameter::Alpha => {
                let Weighting::High {
                    traversal_time,
                    alpha,
                } = weighting
                else {
                    return Err(GateSensitivityError::NotAParameter(
                        "t_tra and alpha are parameters of High-MPC only (standard MPC has w_k = 1)"
                            .into(),
                    ));
                };
                for k in 1..h {
                    let t = match cfg.weight_time {
                        WeightTime::Node => k as f64 * cfg.dt,
                        WeightTime::OneStepEarly => (k as f64 - 1.0) * cfg.dt,
                    } - traversal_time;
                    let w = self.weight(k, weighting);
                    let dw = match parameter {
                        GateParameter::TraversalTime => 2.0 * alpha * t * w,
                        _ => -t * t * w,
                    };
                    out.state_weights[k] = q_track * dw;
                }
            }
            GateParameter::InitialState(i) => out.initial_state[index(i, 10, "x0")?] = 1.0,
            GateParameter::TrackWeight(i) => {
                let i = index(i, 10, "q_track")?;
                for k in 1..h {
                    out.state_weights[k][i] = self.weight(k, weighting);
                }
            }
            GateParameter::GoalWeight(i) => out.state_weights[h][index(i, 10, "q_goal")?] = 1.0,
            GateParameter::InputWeight(i) => {
                let i = index(i, 4, "q_input")?;
                for w in out.input_weights.iter_mut() {
                    w[i] = 1.0;
                }
            }
            GateParameter::GateAngle | GateParameter::GateRate => {
                let j = usize::from(parameter == GateParameter::GateRate);
                let pendulum = &cfg.pendulum;
                // The tangent of the gate's predicted state, rolled through the prediction.
                let (mut g, mut tangent) = (*gate, Matrix2::identity().column(j).into_owned());
                for k in 1..h {
                    tangent = pendulum.step_jacobian(&g, cfg.dt, cfg.substeps) * tangent;
                    g = pendulum.step(&g, cfg.dt, cfg.substeps);
                    out.state_refs[k] = reference_jacobian(pendulum, &g) * tangent;
                }
            }
        }
        Ok(())
    }

    /// The derivatives of the solution in `solver` (the converged solve of this problem, set
    /// by [`GateMpc::set_problem`]`(_, gate, weighting)`) with respect to each of `parameters`.
    pub fn sensitivities(
        &self,
        solver: &mut Solver<10, 4>,
        gate: &GateState,
        weighting: Weighting,
        parameters: &[GateParameter],
    ) -> Result<(SensitivityInfo, Vec<SolutionDerivative<10, 4>>), GateSensitivityError> {
        let h = self.config().horizon;
        let info = solver.prepare_sensitivities(self.ocp())?;
        let mut dp = ProblemDerivative::zeros(h);
        let mut out = Vec::with_capacity(parameters.len());
        for &p in parameters {
            self.problem_derivative(p, gate, weighting, &mut dp)?;
            let mut d = SolutionDerivative::zeros(h);
            solver.solution_derivative(self.ocp(), &dp, &mut d)?;
            out.push(d);
        }
        Ok((info, out))
    }
}

/// `∂ r / ∂(θ, θ̇)` of the tracking reference `r = [p, q, v]` of a gate state (the
/// derivatives of [`Pendulum::position`](crate::model::Pendulum::position), `quaternion` and
/// `velocity`).
fn reference_jacobian(p: &crate::model::Pendulum, g: &GateState) -> SMatrix<f64, 10, 2> {
    let (sin, cos) = g[0].sin_cos();
    let (sin_half, cos_half) = (0.5 * g[0]).sin_cos();
    let (l, rate) = (p.length, g[1]);
    let mut jac = SMatrix::<f64, 10, 2>::zeros();
    jac[(1, 0)] = l * cos;
    jac[(2, 0)] = l * sin;
    jac[(3, 0)] = -0.5 * sin_half;
    jac[(4, 0)] = 0.5 * cos_half;
    jac[(8, 0)] = -l * rate * sin;
    jac[(9, 0)] = l * rate * cos;
    jac[(8, 1)] = l * cos;
    jac[(9, 1)] = l * sin;
    jac
}
