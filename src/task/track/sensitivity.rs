//! Sensitivities of the MPC's solution with respect to its parameters: the traversal time of
//! each gate ahead and the spread `α` of the High-MPC weight, the initial state, each gate's
//! state and the diagonal cost weights. Each parameter becomes a direction of the problem's
//! data ([`ProblemDerivative`]: weights, references, initial state), which the solver turns into
//! the derivative of its solution.
//!
//! With several gates ahead the node's weight is `W_k = Σ_i w_i,k` and its reference the blend
//! `r̄_k = Σ_i w_i,k r_i,k / W_k` ([`TrackMpc`]), so a parameter of gate `i` moves both:
//! `∂W_k = ∂w_i,k` and `∂r̄_k = (∂w_i,k (r_i,k − r̄_k) + w_i,k ∂r_i,k) / W_k`. With one gate
//! `r̄_k = r_k`, and the formulas are the single gate's.

use super::{TrackMpc, TrackWeighting};
use crate::solver::{
    ProblemDerivative, SensitivityError, SensitivityInfo, SolutionDerivative, Solver,
};
use crate::task::mpc::State;
use nalgebra::Matrix2;

/// One scalar parameter of the MPC.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MpcParameter {
    /// The traversal time `t_i` \[s\] of the `i`-th gate ahead (High-MPC only).
    TraversalTime(usize),
    /// The weight's spread `α` \[1/s²\] (High-MPC only).
    Alpha,
    /// Component `i` of the initial quadrotor state.
    InitialState(usize),
    /// The first component of the `i`-th gate ahead's state (a pendulum's angle `θ` \[rad\], a
    /// slider's offset `s` \[m\]).
    GateAngle(usize),
    /// The second component of the `i`-th gate ahead's state (`θ̇` \[rad/s\], `ṡ` \[m/s\]).
    GateRate(usize),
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
    /// `t_tra`: the traversal time of each gate ahead.
    TraversalTime,
    /// `alpha`: the weight's spread.
    Alpha,
    /// `x0`: the 10 components of the initial state.
    InitialState,
    /// `gate`: the state `(θ, θ̇)` of each gate ahead.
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

    /// The scalar parameters of the group for `gates` gates ahead, in column order (`gate`:
    /// `θ, θ̇` of the first gate, then of the next).
    pub fn parameters(self, gates: usize) -> Vec<MpcParameter> {
        match self {
            SensitivityName::TraversalTime => (0..gates).map(MpcParameter::TraversalTime).collect(),
            SensitivityName::Alpha => vec![MpcParameter::Alpha],
            SensitivityName::InitialState => (0..10).map(MpcParameter::InitialState).collect(),
            SensitivityName::Gate => (0..gates)
                .flat_map(|i| [MpcParameter::GateAngle(i), MpcParameter::GateRate(i)])
                .collect(),
        }
    }

    /// The column labels for `gates` gates ahead (`x0[3]`, `theta`, `t_tra[1]`, …: a gate's
    /// index only when there are several).
    pub fn labels(self, gates: usize) -> Vec<String> {
        let indexed = |name: &str, i: usize| match gates {
            1 => name.to_string(),
            _ => format!("{name}[{i}]"),
        };
        match self {
            SensitivityName::InitialState => (0..10).map(|i| format!("x0[{i}]")).collect(),
            SensitivityName::Gate => (0..gates)
                .flat_map(|i| [indexed("theta", i), indexed("theta_dot", i)])
                .collect(),
            SensitivityName::TraversalTime => (0..gates).map(|i| indexed("t_tra", i)).collect(),
            SensitivityName::Alpha => vec!["alpha".into()],
        }
    }

    /// Whether the group is a vector for `gates` gates ahead (its outputs get one column per
    /// component).
    pub fn is_vector(self, gates: usize) -> bool {
        match self {
            SensitivityName::InitialState | SensitivityName::Gate => true,
            SensitivityName::TraversalTime => gates > 1,
            SensitivityName::Alpha => false,
        }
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

/// Why a sensitivity cannot be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MpcSensitivityError {
    /// The solver has no usable solution (see [`SensitivityError`]).
    #[error(transparent)]
    Solver(#[from] SensitivityError),
    /// The parameter does not enter this problem (e.g. `t_tra` in standard MPC), or its index is
    /// out of range.
    #[error("{0}")]
    NotAParameter(String),
}

impl TrackMpc {
    /// The derivative of the problem data of the last [`TrackMpc::set_problem`] (set with
    /// `weighting`) with respect to `parameter`, into `out` (a buffer of this horizon).
    pub fn problem_derivative(
        &self,
        parameter: MpcParameter,
        weighting: TrackWeighting,
        out: &mut ProblemDerivative<10, 4>,
    ) -> Result<(), MpcSensitivityError> {
        let cfg = self.config();
        let h = cfg.horizon;
        out.clear();
        let (first, active) = self.gates_weighed();
        let index = |i: usize, n: usize, name: &str| {
            (i < n).then_some(i).ok_or_else(|| {
                MpcSensitivityError::NotAParameter(format!(
                    "{name} component {i}: expected an index below {n}"
                ))
            })
        };
        let gate_index = |i: usize, name: &str| {
            (i < active).then_some(i).ok_or_else(|| {
                MpcSensitivityError::NotAParameter(format!(
                    "{name} of gate {i} ahead: the problem weighs {active} gate(s) ahead"
                ))
            })
        };
        // Each gate's weight at node k and the node's weight `W_k` (as `set_problem` set them:
        // 0 with no gate left, the gate's own with one, the sum with several).
        let weights = |k: usize| -> ([f64; super::MAX_GATES_AHEAD], f64) {
            let mut w = [0.0; super::MAX_GATES_AHEAD];
            match weighting {
                TrackWeighting::Standard => w[0] = 1.0,
                TrackWeighting::High {
                    traversal_times,
                    alpha,
                } => {
                    let t = self.node_time(k);
                    for (i, wi) in w.iter_mut().enumerate().take(active) {
                        *wi = (-alpha * (t - traversal_times[i]).powi(2)).exp();
                    }
                }
            }
            let total = match active {
                0 => 0.0,
                1 => w[0],
                _ => w.iter().take(active).sum(),
            };
            (w, total)
        };
        let reference = |i: usize, k: usize| -> Option<State> {
            let prediction = self.prediction(i)?;
            Some(self.track().gates[first + i].reference(&prediction[k]))
        };
        let q_bump = self.bump_weights(weighting);
        match parameter {
            MpcParameter::TraversalTime(_) | MpcParameter::Alpha => {
                let TrackWeighting::High {
                    traversal_times,
                    alpha,
                } = weighting
                else {
                    return Err(MpcSensitivityError::NotAParameter(
                        "t_tra and alpha are parameters of High-MPC only (standard MPC has w_k = 1)"
                            .into(),
                    ));
                };
                let gates = match parameter {
                    MpcParameter::TraversalTime(i) => {
                        let i = gate_index(i, "t_tra")?;
                        i..i + 1
                    }
                    _ => 0..active,
                };
                for k in 1..h {
                    let (w, total) = weights(k);
                    let t_k = self.node_time(k);
                    let blended = self.ocp().state_refs()[k];
                    for i in gates.clone() {
                        let t = t_k - traversal_times[i];
                        let dw = match parameter {
                            MpcParameter::TraversalTime(_) => 2.0 * alpha * t * w[i],
                            _ => -t * t * w[i],
                        };
                        if active == 1 {
                            // One gate: the reference is the gate's own and does not move.
                            out.state_weights[k] = q_bump * dw;
                        } else if total > 0.0 {
                            out.state_weights[k] += q_bump * dw;
                            if let Some(r) = reference(i, k) {
                                out.state_refs[k] += (r - blended) * (dw / total);
                            }
                        }
                    }
                }
            }
            MpcParameter::InitialState(i) => out.initial_state[index(i, 10, "x0")?] = 1.0,
            MpcParameter::TrackWeight(i) => {
                let i = index(i, 10, "q_track")?;
                // Under High-MPC a track's plane weight replaces q_track[0].
                let replaced = i == 0
                    && self.track().plane_weight.is_some()
                    && matches!(weighting, TrackWeighting::High { .. });
                if !replaced {
                    for k in 1..h {
                        out.state_weights[k][i] = weights(k).1;
                    }
                }
            }
            MpcParameter::GoalWeight(i) => out.state_weights[h][index(i, 10, "q_goal")?] = 1.0,
            MpcParameter::InputWeight(i) => {
                let i = index(i, 4, "q_input")?;
                for w in out.input_weights.iter_mut() {
                    w[i] = 1.0;
                }
            }
            MpcParameter::GateAngle(i) | MpcParameter::GateRate(i) => {
                let i = gate_index(i, "the state")?;
                let j = usize::from(matches!(parameter, MpcParameter::GateRate(_)));
                let gate = &self.track().gates[first + i];
                let prediction = self.prediction(i).unwrap_or(&[]);
                // The tangent of the gate's predicted state, rolled through the prediction.
                let mut tangent = Matrix2::identity().column(j).into_owned();
                for k in 1..h.min(prediction.len()) {
                    tangent =
                        gate.step_jacobian(&prediction[k - 1], cfg.dt, cfg.substeps) * tangent;
                    let dr = gate.reference_jacobian(&prediction[k]) * tangent;
                    let (w, total) = weights(k);
                    // One gate (or standard MPC): the gate's own reference, whatever its weight.
                    out.state_refs[k] = match active {
                        1 => dr,
                        _ if total > 0.0 => dr * (w[i] / total),
                        _ => State::zeros(),
                    };
                }
            }
        }
        Ok(())
    }

    /// The derivatives of the solution in `solver` (the converged solve of the last
    /// [`TrackMpc::set_problem`], set with `weighting`) with respect to each of `parameters`.
    pub fn sensitivities(
        &self,
        solver: &mut Solver<10, 4>,
        weighting: TrackWeighting,
        parameters: &[MpcParameter],
    ) -> Result<(SensitivityInfo, Vec<SolutionDerivative<10, 4>>), MpcSensitivityError> {
        let h = self.config().horizon;
        let info = solver.prepare_sensitivities(self.ocp())?;
        let mut dp = ProblemDerivative::zeros(h);
        let mut out = Vec::with_capacity(parameters.len());
        for &p in parameters {
            self.problem_derivative(p, weighting, &mut dp)?;
            let mut d = SolutionDerivative::zeros(h);
            solver.solution_derivative(self.ocp(), &dp, &mut d)?;
            out.push(d);
        }
        Ok((info, out))
    }
}
