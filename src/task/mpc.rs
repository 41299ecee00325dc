//! The swinging-gate MPC of docs/problem.md §3: references from the predicted gate motion, and the
//! time-varying High-MPC weight `w_k = exp(−α (t_k − t_tra)²)`.

use crate::model::{ModelError, Pendulum, Quadrotor, QuadrotorRk4};
use crate::ocp::{Ocp, OcpError};
use crate::param::ParamError;
use crate::solver::{Iterate, SolveError, SolveReport, Solver, SolverSettings, Start};
use nalgebra::{SVector, Vector2};
use rayon::prelude::*;

/// Quadrotor state `\[p q v\]`.
pub type State = SVector<f64, 10>;
/// Quadrotor input `\[c ω\]`.
pub type Input = SVector<f64, 4>;
/// Gate (pendulum) state `(θ, θ̇)`.
pub type GateState = Vector2<f64>;

/// How long the recovery guess takes to right the quadrotor \[s\].
const RIGHTING_TIME: f64 = 0.5;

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

/// How the MPC weighs the gate-tracking cost of its nodes: the one value that turns the
/// decision variables into the cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Weighting {
    /// Standard MPC: `w_k = 1` at every node.
    Standard,
    /// High-MPC: `w_k = exp(−α (t_k − t_tra)²)`.
    High {
        /// The traversal time `t_tra` \[s\] (the decision variable `z`).
        traversal_time: f64,
        /// The temporal spread `α` \[1/s²\].
        alpha: f64,
    },
}

impl Weighting {
    /// The mode this weighting belongs to.
    pub fn mode(&self) -> Mode {
        match self {
            Weighting::Standard => Mode::Standard,
            Weighting::High { .. } => Mode::High,
        }
    }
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

    /// The longest traversal time `2T = 2·H·dt` \[s\]: the upper bound of `t_tra` (samples and
    /// labels are clipped to `\[0, 2T\]`; past the gate the label is `2T`).
    pub fn max_traversal_time(&self) -> f64 {
        2.0 * self.horizon as f64 * self.dt
    }

    /// The weighting of `mode` at `traversal_time` with this configuration's `α` (standard MPC
    /// ignores the traversal time).
    pub fn weighting(&self, mode: Mode, traversal_time: f64) -> Weighting {
        match mode {
            Mode::Standard => Weighting::Standard,
            Mode::High => Weighting::High {
                traversal_time,
                alpha: self.alpha,
            },
        }
    }

    /// Checks every parameter's range (as documented on the fields; the pendulum's errors are
    /// named as the file's `gate.*`). [`GateMpc::new`] checks only what it needs to build.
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

/// Errors in building the gate MPC.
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

/// The gate MPC problem: an [`Ocp`] plus the gate knowledge that fills it.
#[derive(Clone, Debug)]
pub struct GateMpc {
    config: MpcConfig,
    ocp: Ocp<QuadrotorRk4, 10, 4>,
    /// Predicted gate states at nodes `0..=H`.
    gate_prediction: Vec<GateState>,
}

impl GateMpc {
    /// Builds the problem (validating the configuration).
    pub fn new(config: MpcConfig) -> Result<Self, MpcError> {
        config.pendulum.validate()?;
        let model = config.quadrotor.discretize(config.dt, config.substeps)?;
        let mut ocp = Ocp::new(model, config.horizon)?;
        ocp.set_input_bounds(config.input_lower.into(), config.input_upper.into());
        let hover = config.quadrotor.hover_input();
        for k in 0..config.horizon {
            ocp.input_weights_mut()[k] = config.q_input.into();
            ocp.input_refs_mut()[k] = hover;
        }
        let h = config.horizon;
        ocp.state_weights_mut()[h] = config.q_goal.into();
        ocp.state_refs_mut()[h] = config.goal.into();
        ocp.validate()?;
        Ok(Self {
            gate_prediction: vec![GateState::zeros(); h + 1],
            config,
            ocp,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MpcConfig {
        &self.config
    }

    /// The optimal-control problem as currently parameterised.
    pub fn ocp(&self) -> &Ocp<QuadrotorRk4, 10, 4> {
        &self.ocp
    }

    /// Predicted gate states at nodes `0..=H` (from the last [`GateMpc::set_problem`]).
    pub fn gate_prediction(&self) -> &[GateState] {
        &self.gate_prediction
    }

    /// The weight `w_k` of node `k` under `weighting`.
    pub fn weight(&self, k: usize, weighting: Weighting) -> f64 {
        match weighting {
            Weighting::Standard => 1.0,
            Weighting::High {
                traversal_time,
                alpha,
            } => {
                let t = match self.config.weight_time {
                    WeightTime::Node => k as f64 * self.config.dt,
                    WeightTime::OneStepEarly => (k as f64 - 1.0) * self.config.dt,
                };
                (-alpha * (t - traversal_time).powi(2)).exp()
            }
        }
    }

    /// High-MPC weighting at `traversal_time` with the configured `α`.
    pub fn high(&self, traversal_time: f64) -> Weighting {
        self.config.weighting(Mode::High, traversal_time)
    }

    /// Fills initial state, gate references and weights for one solve. Allocation-free.
    pub fn set_problem(&mut self, quad: &State, gate: &GateState, weighting: Weighting) {
        let cfg = &self.config;
        let h = cfg.horizon;
        self.ocp.set_initial_state(*quad);
        let mut g = *gate;
        self.gate_prediction[0] = g;
        let q_track = State::from(cfg.q_track);
        for k in 1..=h {
            g = cfg.pendulum.step(&g, cfg.dt, cfg.substeps);
            self.gate_prediction[k] = g;
        }
        for k in 1..h {
            let g = self.gate_prediction[k];
            let p = cfg.pendulum.position(&g);
            let v = cfg.pendulum.velocity(&g);
            let q = cfg.pendulum.quaternion(&g);
            self.ocp.state_refs_mut()[k] =
                State::from([p[0], p[1], p[2], q[0], q[1], q[2], q[3], v[0], v[1], v[2]]);
            let w = self.weight(k, weighting);
            self.ocp.state_weights_mut()[k] = q_track * w;
        }
    }

    /// Sets the problem and solves it.
    pub fn solve(
        &mut self,
        solver: &mut Solver<10, 4>,
        quad: &State,
        gate: &GateState,
        weighting: Weighting,
        start: Start,
    ) -> Result<SolveReport, SolveError> {
        self.set_problem(quad, gate, weighting);
        solver.solve(&self.ocp, start)
    }

    /// The rescue of a failed solve: the same problem solved cold with the default settings, on
    /// a solver of its own (the rare path, so its allocation does not matter). `None` when no
    /// solver could be built.
    pub fn solve_cold_default(
        &mut self,
        quad: &State,
        gate: &GateState,
        weighting: Weighting,
    ) -> Option<(Solver<10, 4>, Result<SolveReport, SolveError>)> {
        let mut fresh = self.solver(SolverSettings::default()).ok()?;
        let report = self.solve(&mut fresh, quad, gate, weighting, Start::Cold);
        Some((fresh, report))
    }

    /// A solver sized for this problem.
    pub fn solver(&self, settings: SolverSettings) -> Result<Solver<10, 4>, SolveError> {
        Solver::new(settings, self.config.horizon)
    }
}

/// One solve of a batch: its report (or the error) and the iterate it ended at.
#[derive(Clone, Debug)]
pub struct BatchSolve {
    /// The solve's report; `Err` for bad data.
    pub report: Result<SolveReport, SolveError>,
    /// The iterate the solve ended at.
    pub iterate: Option<Iterate<10, 4>>,
}

impl GateMpc {
    /// Solves the problem from one start for many weightings (e.g. one per traversal time),
    /// spread over rayon's threads (each thread with its own problem copy and solver workspace).
    /// Each solve starts from `guesses\[i\]` when given (warm), else cold: results are identical
    /// for any thread count.
    pub fn solve_batch(
        &self,
        settings: &SolverSettings,
        quad: &State,
        gate: &GateState,
        weightings: &[Weighting],
        guesses: Option<&[Option<Iterate<10, 4>>]>,
    ) -> Result<Vec<BatchSolve>, SolveError> {
        settings.validate()?;
        let results = weightings
            .par_iter()
            .enumerate()
            .map_init(
                || {
                    (
                        self.clone(),
                        Solver::new(settings.clone(), self.config.horizon),
                    )
                },
                |(mpc, solver), (i, &weighting)| {
                    let solver = match solver {
                        Ok(s) => s,
                        Err(e) => {
                            return BatchSolve {
                                report: Err(e.clone()),
                                iterate: None,
                            }
                        }
                    };
                    let guess = guesses.and_then(|g| g.get(i)).and_then(|g| g.as_ref());
                    let start = match guess {
                        Some(it) => {
                            solver.set_iterate(it);
                            Start::Warm
                        }
                        None => Start::Cold,
                    };
                    let report = mpc.solve(solver, quad, gate, weighting, start);
                    BatchSolve {
                        iterate: solver.iterate(),
                        report,
                    }
                },
            )
            .collect();
        Ok(results)
    }
}
