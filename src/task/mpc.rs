//! The swinging-gate MPC of docs/problem.md §3: references from the predicted gate motion, and the
//! time-varying High-MPC weight `w_k = exp(−α (t_k − t_tra)²)`.

use crate::model::{ModelError, Pendulum, Quadrotor};
use crate::ocp::OcpError;
use crate::param::ParamError;
use crate::solver::SolveError;
use nalgebra::{SVector, Vector2};

/// Quadrotor state `\[p q v\]`.
pub type State = SVector<f64, 10>;
/// Quadrotor input `\[c ω\]`.
pub type Input = SVector<f64, 4>;
/// Gate (pendulum) state `(θ, θ̇)`.
pub type GateState = Vector2<f64>;

/// How long the recovery guess takes to right the quadrotor \[s\].
const RIGHTING_TIME: f64 = 0.5;

/// How many components of `u` are at a bound of `config` (within 1e-6): a saturated input.
pub fn components_at_bounds(u: &Input, config: &MpcConfig) -> usize {
    (0..4)
        .filter(|&i| {
            (u[i] - config.input_lower[i]).abs() <= 1e-6
                || (u[i] - config.input_upper[i]).abs() <= 1e-6
        })
        .count()
}

/// A guess for a solve from `quad` when the cold one fails: the quadrotor held at its position,
/// its attitude and velocity blended linearly to upright hover over the first 0.5 s of the
/// horizon (`config.horizon + 1` states at spacing `config.dt`). A start far from upright (a
/// random quaternion can be upside down) is where the cold guess (every node at `quad`) needs
/// hundreds of iterations; from this guess the same starts converge in 25–45.
pub fn upright_hover_guess(quad: &State, config: &MpcConfig) -> Vec<State> {
    // q and −q are the same attitude: blend from the one nearer the identity.
    let sign = if quad[3] < 0.0 { -1.0 } else { 1.0 };
    (0..=config.horizon)
        .map(|k| {
            let w = (k as f64 * config.dt / RIGHTING_TIME).min(1.0);
            let mut x = *quad;
            let mut q = [0.0; 4];
            for (i, qi) in q.iter_mut().enumerate() {
                let upright = if i == 0 { w } else { 0.0 };
                *qi = (1.0 - w) * sign * quad[3 + i] + upright;
            }
            let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
            for (i, qi) in q.iter().enumerate() {
                x[3 + i] = qi / norm;
            }
            for i in 7..10 {
                x[i] = (1.0 - w) * quad[i];
            }
            x
        })
        .collect()
}

/// Which cost the MPC uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// High-MPC: gate tracking weighted by `w_k = exp(−α (t_k − t_tra)²)`.
    High,
    /// Standard MPC: `w_k = 1`.
    Standard,
}

/// Which time the weight of node `k` is evaluated at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightTime {
    /// `t_k = k·dt` (docs/problem.md, **used**).
    Node,
    /// `t = (k − 1)·dt`, one step early, as the reference code does.
    OneStepEarly,
}

crate::schema! {
/// Parameters of the gate MPC (the configuration file's `[scenario]` table). Defaults are
/// docs/problem.md §1–3.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcConfig {
    /// MPC node spacing `dt` \[s\]; finite, > 0.
    pub dt: f64,
    /// MPC intervals `H` (horizon `T = H·dt`); an integer in 1..=10000.
    pub horizon: usize,
    /// RK4 sub-steps per MPC interval (also for the gate prediction); an integer in 1..=8.
    pub substeps: usize,
    /// Temporal spread `α` of the High-MPC weight `w_k = exp(−α (t_k − t_tra)²)` \[1/s²\];
    /// finite, >= 0.
    pub alpha: f64,
    /// When the weight of node `k` is evaluated: "node" (`t_k = k·dt`, docs/problem.md) or
    /// "one_step_early" (`(k − 1)·dt`, the reference code).
    pub weight_time: WeightTime,
    /// Input weight diagonal `Q_u` for `[c wx wy wz]`; 4 entries, finite, >= 0.
    pub q_input: [f64; 4],
    /// Tracking weight diagonal `Q_tr` for `[px py pz qw qx qy qz vx vy vz]`; 10 entries,
    /// finite, >= 0.
    pub q_track: [f64; 10],
    /// Terminal (goal) weight diagonal `Q_g` for `[px py pz qw qx qy qz vx vy vz]`; 10
    /// entries, finite, >= 0.
    pub q_goal: [f64; 10],
    /// Goal hover state `x_g = [px py pz qw qx qy qz vx vy vz]` \[m, -, m/s\]; finite, entries
    /// 3..=6 a unit quaternion (±1e-6).
    pub goal: [f64; 10],
    /// Input lower bounds `[c wx wy wz]` \[m/s², rad/s\]; finite, each < its upper bound.
    pub input_lower: [f64; 4],
    /// Input upper bounds `[c wx wy wz]` \[m/s², rad/s\]; finite.
    pub input_upper: [f64; 4],
    /// The quadrotor (docs/problem.md §1).
    pub quadrotor: Quadrotor,
    /// The swinging gate, a damped pendulum swinging in the y-z plane (docs/problem.md §2).
    #[serde(rename = "gate")]
    pub pendulum: Pendulum,
}
}

impl crate::param::Schema for WeightTime {}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            dt: 0.04,
            horizon: 50,
            substeps: 4,
            alpha: 10.0,
            weight_time: WeightTime::Node,
            q_input: [0.1; 4],
            q_track: [0.0, 100.0, 100.0, 10.0, 10.0, 10.0, 10.0, 0.0, 10.0, 10.0],
            q_goal: [
                100.0, 100.0, 100.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0,
            ],
            goal: [4.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            input_lower: [2.0, -6.0, -6.0, -6.0],
            input_upper: [20.0, 6.0, 6.0, 6.0],
            quadrotor: Quadrotor::default(),
            pendulum: Pendulum::default(),
        }
    }
}

impl MpcConfig {
    /// The horizon's duration `T = H·dt` \[s\].
    pub fn horizon_time(&self) -> f64 {
        self.horizon as f64 * self.dt
    }

    /// The goal's position (the first three entries of `goal`) \[m\].
    pub fn goal_position(&self) -> [f64; 3] {
        [self.goal[0], self.goal[1], self.goal[2]]
    }

    /// The longest traversal time `2T = 2·H·dt` \[s\]: the upper bound of `t_tra` (samples and
    /// labels are clipped to `\[0, 2T\]`; past the gate the label is `2T`).
    pub fn max_traversal_time(&self) -> f64 {
        2.0 * self.horizon as f64 * self.dt
    }

    /// Checks every parameter's range (as documented on the fields; the pendulum's errors are
    /// named as the file's `gate.*`). [`crate::task::TrackMpc::new`] checks only what it needs to build.
    pub fn validate(&self) -> Result<(), ParamError> {
        use crate::param::{count, each, finite, fmt_f64, non_negative, positive};
        positive("dt", self.dt)?;
        count("horizon", self.horizon as u64, 1, 10_000)?;
        count(
            "substeps",
            self.substeps as u64,
            1,
            crate::model::MAX_SUBSTEPS as u64,
        )?;
        non_negative("alpha", self.alpha)?;
        each("q_input", &self.q_input, non_negative)?;
        each("q_track", &self.q_track, non_negative)?;
        each("q_goal", &self.q_goal, non_negative)?;
        each("goal", &self.goal, finite)?;
        let norm = self.goal[3..7].iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > 1e-6 {
            let items: Vec<String> = self.goal.iter().map(|v| fmt_f64(*v)).collect();
            let expected = format!(
                "a unit quaternion in entries 3..=6 (its norm is {})",
                fmt_f64(norm)
            );
            return Err(ParamError::new(
                "goal",
                format!("[{}]", items.join(", ")),
                &expected,
            ));
        }
        each("input_lower", &self.input_lower, finite)?;
        each("input_upper", &self.input_upper, finite)?;
        for (i, (lo, hi)) in self.input_lower.iter().zip(&self.input_upper).enumerate() {
            if lo >= hi {
                return Err(ParamError::new(
                    format!("input_lower[{i}]"),
                    fmt_f64(*lo),
                    "a bound below",
                )
                .bounded_by(format!("input_upper[{i}]"), *hi));
            }
        }
        let model = |e: ModelError, table: &str| match e {
            ModelError::InvalidParameter(e) => e.within(table),
        };
        self.quadrotor
            .validate()
            .map_err(|e| model(e, "quadrotor"))?;
        self.pendulum.validate().map_err(|e| model(e, "gate"))
    }
}

/// Errors in building the MPC.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MpcError {
    /// A model parameter is invalid.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The problem data is invalid.
    #[error(transparent)]
    Ocp(#[from] OcpError),
    /// The solver rejected its settings or the problem.
    #[error(transparent)]
    Solve(#[from] SolveError),
}
