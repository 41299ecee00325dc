//! The MPC of a track: one High-MPC weight bump per gate ahead, in the cost the solver knows.
//!
//! The cost of the gates ahead, `Σ_i w_i,k (x_k − r_i,k)ᵀ Q (x_k − r_i,k)` with
//! `w_i,k = exp(−α (t_k − t_i)²)`, equals the one-gate cost with the blended reference
//! `r̄_k = Σ_i w_i,k r_i,k / W_k` and weight `W_k = Σ_i w_i,k` plus a constant (expand both
//! squares: the terms in `x_k` agree, the rest does not depend on `x`). So any number of gates
//! is a diagonal least-squares stage cost, and the solver, its warm starts and its
//! sensitivities need no change.

use super::TrackDecision;
use super::{Track, TrackGate, MAX_GATES_AHEAD};
use crate::model::QuadrotorRk4;
use crate::ocp::Ocp;
use crate::solver::{Iterate, SolveError, SolveReport, Solver, SolverSettings, Start};
use crate::task::mpc::{GateState, MpcConfig, MpcError, State, WeightTime};
use crate::task::reward::RewardKind;

/// How the MPC of a track weighs its nodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrackWeighting<'a> {
    /// Standard MPC: the next gate tracked at every node with weight 1.
    Standard,
    /// High-MPC: gate `first + i` weighted by `exp(−α (t_k − traversal_times[i])²)`, for as
    /// many gates ahead as there are times (at most the gates left).
    High {
        /// The traversal time of each gate ahead \[s from now\].
        traversal_times: &'a [f64],
        /// The temporal spread `α` \[1/s²\].
        alpha: f64,
    },
}

/// One solve of a batch: its report (or the error) and the iterate it ended at.
#[derive(Clone, Debug)]
pub struct BatchSolve {
    /// The solve's report; `Err` for bad data.
    pub report: Result<SolveReport, SolveError>,
    /// The iterate the solve ended at.
    pub iterate: Option<Iterate<10, 4>>,
}

/// The MPC problem of a track: an [`Ocp`] plus the gates' predicted motion.
#[derive(Clone, Debug)]
pub struct TrackMpc {
    config: MpcConfig,
    track: Track,
    ocp: Ocp<QuadrotorRk4, 10, 4>,
    /// Predicted states of gate `first + i` at nodes `0..=H`, for the gates ahead.
    predictions: Vec<Vec<GateState>>,
    /// The reference state ([`TrackGate::reference`]) of each prediction, node by node.
    references: Vec<Vec<State>>,
    /// What prediction `i` was made from: the gate's index and its state at node 0 (bit for
    /// bit). A search solves many problems from one state, so the gates are predicted once.
    predicted_from: [Option<(usize, [u64; 2])>; MAX_GATES_AHEAD],
    /// How many gates ahead the last problem weighed (the first `active` predictions hold).
    active: usize,
    /// The index of the first gate ahead in the last problem.
    first: usize,
}

impl TrackMpc {
    /// The MPC of `track` with `base`'s weights, bounds and models (its horizon and goal the
    /// track's).
    pub fn new(base: &MpcConfig, track: &Track) -> Result<Self, MpcError> {
        let config = track.mpc_config(base);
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
            predictions: vec![vec![GateState::zeros(); h + 1]; MAX_GATES_AHEAD],
            references: vec![vec![State::zeros(); h + 1]; MAX_GATES_AHEAD],
            predicted_from: [None; MAX_GATES_AHEAD],
            active: 0,
            first: 0,
            config,
            track: track.clone(),
            ocp,
        })
    }

    /// The MPC of the paper's task: `config`'s one-gate track ([`Track::single_gate`]).
    pub fn single_gate(config: &MpcConfig) -> Result<Self, MpcError> {
        config.pendulum.validate()?;
        let start = crate::task::sim::StartDistribution::default();
        Self::new(config, &Track::single_gate(config, &start))
    }

    /// The MPC configuration (the track's horizon and goal).
    pub fn config(&self) -> &MpcConfig {
        &self.config
    }

    /// The track.
    pub fn track(&self) -> &Track {
        &self.track
    }

    /// The optimal-control problem as last set.
    pub fn ocp(&self) -> &Ocp<QuadrotorRk4, 10, 4> {
        &self.ocp
    }

    /// Replaces gate `i`'s model in the gate predictions (and in [`TrackMpc::track`], which the
    /// policies read) with `gate`, e.g. an online estimate; the next problem predicts the gate
    /// with it. The gate must be of the same kind at the same place (only its dynamics
    /// change: cord length and damping, or speed and travel). Errors name the field.
    pub fn set_gate(&mut self, i: usize, gate: TrackGate) -> Result<(), crate::param::ParamError> {
        use crate::param::ParamError;
        let n = self.track.gates.len();
        let Some(old) = self.track.gates.get(i) else {
            return Err(ParamError::new(
                "gate",
                i.to_string(),
                &format!("the index of a gate of the track (0..{n})"),
            ));
        };
        let same_place = match (old, &gate) {
            (TrackGate::Pendulum { pivot: a, .. }, TrackGate::Pendulum { pivot: b, .. }) => a == b,
            (
                TrackGate::Linear {
                    center: a,
                    direction: da,
                    ..
                },
                TrackGate::Linear {
                    center: b,
                    direction: db,
                    ..
                },
            ) => a == b && da == db,
            _ => false,
        };
        if !same_place {
            return Err(ParamError::new(
                format!("gates[{i}]"),
                "a gate of another kind or place",
                "the track's gate with other dynamics (same kind, pivot or centre and direction)",
            ));
        }
        gate.validate()
            .map_err(|e| e.within(&format!("gates[{i}]")))?;
        self.track.gates[i] = gate;
        self.predicted_from = [None; MAX_GATES_AHEAD];
        Ok(())
    }

    /// The quadrotor model the MPC predicts with (the configuration's until
    /// [`TrackMpc::set_quadrotor`]).
    pub fn quadrotor(&self) -> &crate::model::Quadrotor {
        self.ocp.model().quadrotor()
    }

    /// Predicts with `quad` (e.g. an online estimate of the thrust scale and the external
    /// acceleration) from the next problem on; the input reference follows its hover input
    /// (the input cost pulls towards what holds this model in the air). The configuration
    /// ([`TrackMpc::config`]) keeps the nominal model. On an invalid `quad` nothing changes.
    pub fn set_quadrotor(
        &mut self,
        quad: crate::model::Quadrotor,
    ) -> Result<(), crate::model::ModelError> {
        self.ocp.model_mut().set_quadrotor(quad)?;
        let hover = quad.hover_input();
        for r in self.ocp.input_refs_mut().iter_mut() {
            *r = hover;
        }
        Ok(())
    }

    /// The gates the last problem weighed: `(index of the first, how many)`.
    pub fn gates_weighed(&self) -> (usize, usize) {
        (self.first, self.active)
    }

    /// Predicted states at nodes `0..=H` of the `i`-th gate ahead of the last problem.
    pub fn prediction(&self, i: usize) -> Option<&[GateState]> {
        (i < self.active).then(|| self.predictions[i].as_slice())
    }

    /// How many gates a problem starting at gate `first` weighs under `weighting` (at most
    /// the track's `gates_ahead` and the gates left).
    pub fn gates_ahead(&self, first: usize, weighting: TrackWeighting) -> usize {
        let left = self.track.gates.len().saturating_sub(first);
        let wanted = match weighting {
            TrackWeighting::Standard => 1,
            TrackWeighting::High {
                traversal_times, ..
            } => traversal_times.len().min(self.track.gates_ahead),
        };
        wanted.min(left).min(MAX_GATES_AHEAD)
    }

    /// The length of the decision from gate `first` on: one traversal time per gate the MPC
    /// weighs under High-MPC (the track's `gates_ahead`, at most the gates left), at least 1.
    pub fn decision_dim(&self, first: usize) -> usize {
        let all = [0.0; MAX_GATES_AHEAD];
        let high = TrackWeighting::High {
            traversal_times: &all,
            alpha: self.config.alpha,
        };
        self.gates_ahead(first, high).max(1)
    }

    pub(crate) fn node_time(&self, k: usize) -> f64 {
        match self.config.weight_time {
            WeightTime::Node => k as f64 * self.config.dt,
            WeightTime::OneStepEarly => (k as f64 - 1.0) * self.config.dt,
        }
    }

    /// Fills the initial state, the gates' predictions and the blended references and weights
    /// for one solve: `gates` holds every gate's state, `first` is the first gate not yet
    /// crossed. Allocation-free.
    pub fn set_problem(
        &mut self,
        quad: &State,
        gates: &[GateState],
        first: usize,
        weighting: TrackWeighting,
    ) {
        let (h, dt, substeps) = (self.config.horizon, self.config.dt, self.config.substeps);
        self.ocp.set_initial_state(*quad);
        let active = self
            .gates_ahead(first, weighting)
            .min(gates.len().saturating_sub(first));
        self.first = first;
        self.active = active;
        for i in 0..active {
            let gate = self.track.gates[first + i];
            let mut g = gates[first + i];
            let from = Some((first + i, [g[0].to_bits(), g[1].to_bits()]));
            if self.predicted_from[i] == from {
                continue;
            }
            let (prediction, references) = (&mut self.predictions[i], &mut self.references[i]);
            prediction[0] = g;
            references[0] = gate.reference(&g);
            for k in 1..=h {
                g = gate.step(&g, dt, substeps);
                prediction[k] = g;
                references[k] = gate.reference(&g);
            }
            self.predicted_from[i] = from;
        }
        let q_bump = self.bump_weights(weighting);
        for k in 1..h {
            let (reference, weight) = self.blend(k, weighting);
            self.ocp.state_refs_mut()[k] = reference;
            self.ocp.state_weights_mut()[k] = q_bump * weight;
        }
    }

    /// The diagonal `Q` of one gate's bump: the configuration's `q_track`, with the track's
    /// `plane_weight` on `x` under High-MPC (standard MPC tracks the gate at every node, so a
    /// weight on its plane would hold the quadrotor there).
    pub(crate) fn bump_weights(&self, weighting: TrackWeighting) -> State {
        let mut q = State::from(self.config.q_track);
        if let (TrackWeighting::High { .. }, Some(w)) = (weighting, self.track.plane_weight) {
            q[0] = w;
        }
        q
    }

    /// The reference and the weight of node `k`: the gate's own for one gate (so the one-gate
    /// track is the single-gate MPC exactly), the blend for several, weight 0 for none.
    fn blend(&self, k: usize, weighting: TrackWeighting) -> (State, f64) {
        let reference = |i: usize| self.references[i][k];
        match (self.active, weighting) {
            (0, _) => (self.config.goal.into(), 0.0),
            (_, TrackWeighting::Standard) => (reference(0), 1.0),
            (
                active,
                TrackWeighting::High {
                    traversal_times,
                    alpha,
                },
            ) => {
                let t = self.node_time(k);
                let w = |i: usize| (-alpha * (t - traversal_times[i]).powi(2)).exp();
                if active == 1 {
                    return (reference(0), w(0));
                }
                let (mut sum, mut total) = (State::zeros(), 0.0);
                for i in 0..active {
                    let wi = w(i);
                    sum += reference(i) * wi;
                    total += wi;
                }
                if total > 0.0 {
                    (sum / total, total)
                } else {
                    (reference(0), 0.0)
                }
            }
        }
    }

    /// Sets the problem and solves it.
    pub fn solve(
        &mut self,
        solver: &mut Solver<10, 4>,
        quad: &State,
        gates: &[GateState],
        first: usize,
        weighting: TrackWeighting,
        start: Start,
    ) -> Result<SolveReport, SolveError> {
        self.set_problem(quad, gates, first, weighting);
        solver.solve(&self.ocp, start)
    }

    /// Solves the problem from one start (`quad`, every gate's state `gates`, gates `first..`
    /// ahead) for many decisions (e.g. one per traversal time), spread over rayon's threads
    /// (each thread with its own problem copy and solver workspace). Each solve starts from
    /// `guesses[i]` when given (warm), else cold: results are identical for any thread count.
    #[allow(clippy::too_many_arguments)]
    pub fn solve_batch(
        &self,
        settings: &SolverSettings,
        quad: &State,
        gates: &[GateState],
        first: usize,
        decisions: &[TrackDecision],
        guesses: Option<&[Option<Iterate<10, 4>>]>,
    ) -> Result<Vec<BatchSolve>, SolveError> {
        use rayon::prelude::*;
        settings.validate()?;
        let alpha = self.config.alpha;
        let results = decisions
            .par_iter()
            .enumerate()
            .map_init(
                || (self.clone(), self.solver(settings.clone())),
                |(mpc, solver), (i, decision)| {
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
                    let weighting = decision.weighting(alpha);
                    let report = mpc.solve(solver, quad, gates, first, weighting, start);
                    BatchSolve {
                        iterate: solver.iterate(),
                        report,
                    }
                },
            )
            .collect();
        Ok(results)
    }

    /// The rescue of a failed solve: the same problem solved cold with the default settings, on
    /// a solver of its own (the rare path, so its allocation does not matter). `None` when no
    /// solver could be built.
    pub fn solve_cold_default(
        &mut self,
        quad: &State,
        gates: &[GateState],
        first: usize,
        weighting: TrackWeighting,
    ) -> Option<(Solver<10, 4>, Result<SolveReport, SolveError>)> {
        let mut fresh = self.solver(SolverSettings::default()).ok()?;
        let report = self.solve(&mut fresh, quad, gates, first, weighting, Start::Cold);
        Some((fresh, report))
    }

    /// A solver sized for this problem.
    pub fn solver(&self, settings: SolverSettings) -> Result<Solver<10, 4>, SolveError> {
        Solver::for_problem(settings, &self.ocp)
    }

    /// The cost `Σ_k Σ_i w_i,k |x_k − r_i,k|²_Q` of the gates weighed by the last problem at
    /// the planned `states` (the un-blended sum of bumps; with the blend it differs from the
    /// tracking part of the solver's objective by a constant).
    pub fn bump_cost(&self, states: &[State], weighting: TrackWeighting) -> f64 {
        let q = self.bump_weights(weighting);
        let mut cost = 0.0;
        for k in 1..self.config.horizon {
            for i in 0..self.active {
                let w = match weighting {
                    TrackWeighting::Standard => f64::from(u8::from(i == 0)),
                    TrackWeighting::High {
                        traversal_times,
                        alpha,
                    } => (-alpha * (self.node_time(k) - traversal_times[i]).powi(2)).exp(),
                };
                let d = states[k] - self.references[i][k];
                cost += 0.5 * w * d.component_mul(&d).dot(&q);
            }
        }
        cost
    }
}

/// The paper's reward summed over the gates weighed by the last problem: for gate `i` ahead,
/// positions `x[j][0..3]` against its predicted centre at nodes around `j* = ⌊t_i/dt⌋`.
pub fn track_reward(
    mpc: &TrackMpc,
    states: &[State],
    traversal_times: &[f64],
    kind: RewardKind,
) -> f64 {
    let (first, active) = mpc.gates_weighed();
    let dt = mpc.config().dt;
    let h = states.len() as i64 - 1;
    let mut total = 0.0;
    for (i, &t) in traversal_times.iter().enumerate().take(active) {
        let gate: &TrackGate = &mpc.track().gates[first + i];
        let prediction = &mpc.predictions[i];
        total += gate_reward(gate, prediction, states, t, dt, h, kind);
    }
    total
}

fn gate_reward(
    gate: &TrackGate,
    prediction: &[GateState],
    states: &[State],
    t_tra: f64,
    dt: f64,
    h: i64,
    kind: RewardKind,
) -> f64 {
    let j_star = (t_tra / dt).floor() as i64;
    let (lo, hi) = match kind {
        RewardKind::Paper => (j_star - 5, j_star + 4),
        RewardKind::Reference => (j_star - 10, j_star + 4),
    };
    let (mut abs_sum, mut sq_sum) = (0.0, 0.0);
    for j in lo..=hi {
        let j = j.clamp(0, h) as usize;
        let c = gate.position(&prediction[j]);
        for i in 0..3 {
            let d = states[j][i] - c[i];
            abs_sum += d.abs();
            sq_sum += d * d;
        }
    }
    match kind {
        RewardKind::Paper => -abs_sum,
        RewardKind::Reference => -sq_sum.sqrt(),
    }
}

/// How a planned trajectory meets the gate (the `traversal` block of `highmpc search`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TraversalMetrics {
    /// y–z distance between the planned position and the gate centre at node `round(t_tra/dt)`.
    pub yz_error_m: f64,
    /// y–z distance between the plan and the gate centre where the plan crosses the gate
    /// plane (interpolated between the nodes around the crossing); `None` if it does not cross.
    /// For standard MPC, which has no traversal time of its own, the fair reading.
    pub yz_error_at_crossing_m: Option<f64>,
    /// Fraction of planned input components within 1e-6 of a bound.
    pub at_bounds_fraction: f64,
}

/// Metrics of the plan currently held by `states`/`inputs` for traversal time `t_tra` of the
/// first gate the last problem of `mpc` weighed (NaN errors when it weighed none).
pub fn traversal_metrics(
    mpc: &TrackMpc,
    states: &[State],
    inputs: &[crate::task::mpc::Input],
    t_tra: f64,
) -> TraversalMetrics {
    let h = states.len() - 1;
    let (first, _) = mpc.gates_weighed();
    let (mut yz_error_m, mut yz_error_at_crossing_m) = (f64::NAN, None);
    if let (Some(gate), Some(prediction)) = (mpc.track().gates.get(first), mpc.prediction(0)) {
        let j = ((t_tra / mpc.config().dt).round() as usize).min(h);
        let centre = gate.position(&prediction[j]);
        yz_error_m = (states[j][1] - centre[1]).hypot(states[j][2] - centre[2]);
        let plane = gate.plane();
        yz_error_at_crossing_m = (1..states.len())
            .find(|&k| states[k - 1][0] < plane && states[k][0] >= plane)
            .map(|k| {
                let (a, b) = (&states[k - 1], &states[k]);
                let s = (plane - a[0]) / (b[0] - a[0]);
                let (ga, gb) = (
                    gate.position(&prediction[k - 1]),
                    gate.position(&prediction[k]),
                );
                let lerp = |x: f64, y: f64| x + s * (y - x);
                let dy = lerp(a[1], b[1]) - lerp(ga[1], gb[1]);
                let dz = lerp(a[2], b[2]) - lerp(ga[2], gb[2]);
                dy.hypot(dz)
            });
    }
    let at: usize = (inputs.iter())
        .map(|u| crate::task::mpc::components_at_bounds(u, mpc.config()))
        .sum();
    TraversalMetrics {
        yz_error_m,
        yz_error_at_crossing_m,
        at_bounds_fraction: at as f64 / (4 * inputs.len()).max(1) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The one-gate track's problem is the paper's (docs/problem.md §3): the pendulum's
    /// centre, roll and velocity as the reference, `q_track · exp(−α (k·dt − t_tra)²)` as the
    /// weight (1 for standard MPC), the goal at the last node.
    #[test]
    fn the_one_gate_track_is_the_papers_problem() {
        let config = MpcConfig::default();
        let mut mpc = TrackMpc::single_gate(&config).unwrap();
        let quad = State::from([-1.5, 0.3, 1.8, 1.0, 0.0, 0.0, 0.0, 0.2, 0.0, -0.1]);
        let gate = GateState::new(1.1, -0.2);
        let pendulum = &config.pendulum;
        for high in [true, false] {
            let weighting = match high {
                true => TrackWeighting::High {
                    traversal_times: &[1.3],
                    alpha: config.alpha,
                },
                false => TrackWeighting::Standard,
            };
            mpc.set_problem(&quad, &[gate], 0, weighting);
            assert_eq!(mpc.ocp().initial_state(), &quad);
            let mut g = gate;
            for k in 1..config.horizon {
                g = pendulum.step(&g, config.dt, config.substeps);
                let (p, v, q) = (
                    pendulum.position(&g),
                    pendulum.velocity(&g),
                    pendulum.quaternion(&g),
                );
                let r = State::from([p[0], p[1], p[2], q[0], q[1], q[2], q[3], v[0], v[1], v[2]]);
                assert!((mpc.ocp().state_refs()[k] - r).norm() < 1e-12, "node {k}");
                let t = k as f64 * config.dt - 1.3;
                let w = if high {
                    (-config.alpha * t * t).exp()
                } else {
                    1.0
                };
                let q_track = State::from(config.q_track) * w;
                assert!((mpc.ocp().state_weights()[k] - q_track).norm() < 1e-12 * (1.0 + w));
            }
            let h = config.horizon;
            assert_eq!(mpc.ocp().state_refs()[h], State::from(config.goal));
            assert_eq!(mpc.ocp().state_weights()[h], State::from(config.q_goal));
        }
    }

    /// The gates are predicted once per state: a problem from states seen before, or after
    /// another gate model, is the problem a fresh MPC sets (predictions, references, weights).
    #[test]
    fn a_problem_is_the_fresh_mpcs_whatever_was_solved_before() {
        let config = MpcConfig::default();
        let track = Track::mg2();
        let mut mpc = TrackMpc::new(&config, &track).unwrap();
        let quad = State::from([-2.0, 0.5, 1.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let a = [GateState::new(1.2, 0.1), GateState::new(-0.9, 0.3)];
        let b = [GateState::new(1.2, 0.1), GateState::new(0.4, -0.2)];
        // One state for both gates: the prediction of gate 1 is not gate 0's.
        let c = [GateState::new(0.4, -0.2); 2];
        let high = TrackWeighting::High {
            traversal_times: &[0.9, 1.9],
            alpha: config.alpha,
        };
        let same = |m: &TrackMpc, fresh: &TrackMpc| {
            for i in 0..2 {
                assert_eq!(m.prediction(i), fresh.prediction(i), "gate {i}");
            }
            assert_eq!(m.ocp().state_refs(), fresh.ocp().state_refs());
            assert_eq!(m.ocp().state_weights(), fresh.ocp().state_weights());
        };
        let fresh = |track: &Track, gates: &[GateState], first: usize| {
            let mut m = TrackMpc::new(&config, track).unwrap();
            m.set_problem(&quad, gates, first, high);
            m
        };
        for (gates, first) in [
            (&a, 0),
            (&b, 0),
            (&a, 1),
            (&a, 0),
            (&b, 1),
            (&c, 0),
            (&c, 1),
        ] {
            mpc.set_problem(&quad, gates, first, high);
            same(&mpc, &fresh(&track, gates, first));
        }
        // Another model for gate 0 (an estimate): predicted with it from the same state.
        let mut estimate = track.gates[0];
        if let TrackGate::Pendulum { length, .. } = &mut estimate {
            *length *= 1.2;
        }
        mpc.set_problem(&quad, &a, 0, high);
        mpc.set_gate(0, estimate).unwrap();
        mpc.set_problem(&quad, &a, 0, high);
        let mut changed = track.clone();
        changed.gates[0] = estimate;
        same(&mpc, &fresh(&changed, &a, 0));
        assert_ne!(mpc.prediction(0), fresh(&track, &a, 0).prediction(0));
    }

    #[test]
    fn the_blended_reference_is_the_sum_of_bumps_up_to_a_constant() {
        let config = MpcConfig::default();
        let track = Track::mg2();
        let mut mpc = TrackMpc::new(&config, &track).unwrap();
        let quad = State::from([-2.0, 0.5, 1.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let gates = [GateState::new(1.2, 0.1), GateState::new(-0.9, 0.3)];
        let times = [0.9, 1.9];
        let weighting = TrackWeighting::High {
            traversal_times: &times,
            alpha: config.alpha,
        };
        mpc.set_problem(&quad, &gates, 0, weighting);
        assert_eq!(mpc.gates_weighed(), (0, 2));
        // The blended tracking cost minus the sum of bumps is the same constant for any
        // trajectory.
        let blended = |states: &[State]| {
            let mut c = 0.0;
            for k in 1..mpc.config().horizon {
                let d = states[k] - mpc.ocp().state_refs()[k];
                c += 0.5 * d.component_mul(&d).dot(&mpc.ocp().state_weights()[k]);
            }
            c
        };
        let h = mpc.config().horizon;
        let mut differences = Vec::new();
        for seed in 0..4 {
            let states: Vec<State> = (0..=h)
                .map(|k| {
                    State::from_fn(|i, _| ((seed * 31 + k * 7 + i * 3) as f64 * 0.37).sin() * 3.0)
                })
                .collect();
            differences.push(blended(&states) - mpc.bump_cost(&states, weighting));
        }
        for d in &differences[1..] {
            assert!((d - differences[0]).abs() < 1e-9 * differences[0].abs().max(1.0));
        }
        // Both gates pull: the solution meets each near its time.
        let mut solver = mpc.solver(SolverSettings::default()).unwrap();
        let report = mpc
            .solve(&mut solver, &quad, &gates, 0, weighting, Start::Cold)
            .unwrap();
        assert!(report.status.is_success(), "{:?}", report.status);
        let r = track_reward(&mpc, solver.states(), &times, RewardKind::Paper);
        assert!(r.is_finite() && r < 0.0);
    }

    #[test]
    fn the_plane_weight_weighs_x_in_high_mpc_bumps_only() {
        let config = MpcConfig::default();
        let track = Track::mg2();
        let plane = track.plane_weight.unwrap();
        assert!(plane > 0.0 && config.q_track[0] == 0.0);
        let plain = Track {
            plane_weight: None,
            ..track.clone()
        };
        let quad = State::from([-2.0, 0.5, 1.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let gates = [GateState::new(1.2, 0.1), GateState::new(-0.9, 0.3)];
        let high = TrackWeighting::High {
            traversal_times: &[0.9, 1.9],
            alpha: 25.0,
        };
        let mut with = TrackMpc::new(&config, &track).unwrap();
        let mut without = TrackMpc::new(&config, &plain).unwrap();
        with.set_problem(&quad, &gates, 0, high);
        without.set_problem(&quad, &gates, 0, high);
        for k in 1..config.horizon {
            let (a, b) = (
                with.ocp().state_weights()[k],
                without.ocp().state_weights()[k],
            );
            // The bump's total weight W_k, read off a tracked coordinate.
            let total = b[1] / config.q_track[1];
            assert!((a[0] - plane * total).abs() <= 1e-12 * plane);
            assert_eq!(b[0], 0.0);
            assert_eq!(a.rows(1, 9), b.rows(1, 9));
            assert_eq!(with.ocp().state_refs()[k], without.ocp().state_refs()[k]);
        }
        // Standard MPC tracks the next gate at every node: no weight on its plane.
        with.set_problem(&quad, &gates, 0, TrackWeighting::Standard);
        without.set_problem(&quad, &gates, 0, TrackWeighting::Standard);
        for k in 1..config.horizon {
            assert_eq!(
                with.ocp().state_weights()[k],
                without.ocp().state_weights()[k]
            );
            assert_eq!(with.ocp().state_weights()[k][0], 0.0);
        }
    }

    #[test]
    fn crossed_gates_are_dropped_and_none_left_means_the_goal_only() {
        let config = MpcConfig::default();
        let mut mpc = TrackMpc::new(&config, &Track::mg2()).unwrap();
        let quad = State::from([3.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        let gates = [GateState::new(0.2, 0.0), GateState::new(0.3, 0.0)];
        let w = TrackWeighting::High {
            traversal_times: &[0.5, 1.5],
            alpha: 10.0,
        };
        mpc.set_problem(&quad, &gates, 1, w);
        assert_eq!(mpc.gates_weighed(), (1, 1));
        mpc.set_problem(&quad, &gates, 2, w);
        assert_eq!(mpc.gates_weighed(), (2, 0));
        assert!(mpc.ocp().state_weights()[1..mpc.config().horizon]
            .iter()
            .all(|w| w.iter().all(|&v| v == 0.0)));
    }
}
