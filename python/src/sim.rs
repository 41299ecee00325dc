//! The closed loop: `highmpc.ClosedLoop` steps it one control step at a time (the
//! Gymnasium environment's engine), `highmpc.fly` runs a whole episode natively.

use crate::controller::{
    disturbance_estimate_dict, estimation_dict, gate_estimate_dict, with_estimators,
};
use crate::convert::{
    check_t_tra, config, flatten, gate_state, mode, plant_state, to_numpy, value_error,
};
use crate::mpc::start_arrays;
use crate::policy::Policy;
use highmpc::config::Config;
use highmpc::plot::{flight_frame_rgb, Flight};
use highmpc::solver::SolveStatus;
use highmpc::task::track::{CountdownPolicy, StandardPolicy, TrackLoop, TrackPolicy};
use highmpc::task::{
    observation, run_episode, Crossing, Decision, EpisodeResult, FlightController, GateState,
    Input, Mode, MpcConfig, SimConfig, State, StepReward,
};
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The closed loop of the paper stepped from Python: at each control step the warm-started MPC
/// is solved with the given traversal time, its first input is applied to the RK4-simulated
/// quadrotor for one step (0.02 s), the gate swings on, and the first crossing of the gate
/// plane is detected. A failed solve falls back to the last good plan (hover if none), exactly
/// as the native loop (`highmpc.fly`, `highmpc eval`) does.
#[pyclass(module = "highmpc._highmpc", name = "ClosedLoop")]
pub struct ClosedLoop {
    config: Config,
    sim: SimConfig,
    mode: Mode,
    /// The MPC's configuration (the gate, the longest traversal time).
    mpc: MpcConfig,
    /// The paper's controller, reset by every `reset` (the loop's own copy flies).
    controller: FlightController,
    /// The library's loop on the one-gate track (the same steps as `run_episode`'s).
    closed_loop: TrackLoop,
    started: bool,
    /// Per step: time, quadrotor and gate states at its start, planned positions (for
    /// `render_rgb`).
    history: Vec<(f64, State, GateState, Vec<[f64; 3]>)>,
}

fn crossing_dict<'py>(py: Python<'py>, c: &Crossing) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("time", c.time)?;
    d.set_item("passed", c.passed)?;
    d.set_item("miss", c.miss)?;
    d.set_item("across", c.across)?;
    d.set_item("along", c.along)?;
    Ok(d)
}

#[pymethods]
impl ClosedLoop {
    /// `ClosedLoop(config=None, mode="high", estimate=None, compensate_delay=None)`: the loop
    /// with the configuration's `[scenario]`, `[simulation]`, `[solver]`, `[perturbation]`
    /// and `[estimation]` tables; `estimate` (`["gate"]`, `["disturbance"]` or both) and
    /// `compensate_delay` (the known delay [s]) switch estimators on as in `Controller`. Call
    /// `reset` before `step`.
    #[new]
    #[pyo3(signature = (config = None, mode = "high", estimate = None, compensate_delay = None))]
    fn new(
        config: Option<&Bound<'_, PyAny>>,
        mode: &str,
        estimate: Option<&Bound<'_, PyAny>>,
        compensate_delay: Option<f64>,
    ) -> PyResult<Self> {
        let cfg = self::config(config)?;
        let mode = self::mode(mode)?;
        let (controller, mpc) = single_gate_controller(&cfg)?;
        let sim = cfg.simulation.clone();
        let controller =
            with_estimators(controller, &cfg, Some(sim.step), estimate, compensate_delay)?;
        let start = (State::zeros(), vec![GateState::zeros()]);
        Ok(Self {
            config: cfg,
            sim: sim.clone(),
            mode,
            mpc,
            closed_loop: TrackLoop::new(controller.clone(), start, sim),
            controller,
            started: false,
            history: Vec::new(),
        })
    }

    /// A random start `(quad, gate)` of the configuration's start distribution, drawn from a
    /// ChaCha8 generator seeded with `seed`.
    fn random_start<'py>(
        &self,
        py: Python<'py>,
        seed: u64,
    ) -> PyResult<crate::mpc::ArrayPair<'py>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (q, g) = self.config.scenario.start.sample(&mut rng);
        start_arrays(py, &q, &g)
    }

    /// Starts an episode at `quad` (10,) and `gate` (2,) (the quaternion is normalised), in the
    /// configuration's `[perturbation]` world with the random draws (wind direction, noise) of
    /// `perturbation_seed` (nominal by default: nothing is drawn). The states this loop reports
    /// are the true ones; the controller sees the measured ones.
    #[pyo3(signature = (quad, gate, perturbation_seed = 0))]
    fn reset(
        &mut self,
        quad: &Bound<'_, PyAny>,
        gate: &Bound<'_, PyAny>,
        perturbation_seed: u64,
    ) -> PyResult<()> {
        let start = (plant_state(quad)?, vec![gate_state(gate)?]);
        self.closed_loop = TrackLoop::new(self.controller.clone(), start, self.sim.clone())
            .perturbed(&self.config.perturbation, perturbation_seed);
        self.history.clear();
        self.started = true;
        Ok(())
    }

    /// One control step with traversal time `t_tra` (High-MPC; in [0, 2T], ignored with
    /// `mode="standard"`). Returns a dict: `t`, `input` (4,), `status`, `success`,
    /// `iterations`, `solve_ms`, `plan` (H+1, 10), `gate_plan` (H+1, 3), `crossing` (a dict
    /// with `time`, `passed`, `miss`, `across`, `along`) at the step that crosses the gate
    /// plane first, else None; and the states after the step: `quad` (10,), `gate` (2,),
    /// `gate_position` (3,), `distance` (quadrotor to gate centre [m]), `observation` (9,), `reward`
    /// (the environment's step reward, `highmpc::task::StepReward`),
    /// `failures` (so far).
    #[pyo3(signature = (t_tra = None))]
    fn step<'py>(&mut self, py: Python<'py>, t_tra: Option<f64>) -> PyResult<Bound<'py, PyDict>> {
        if !self.started {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(
                "ClosedLoop.step called before reset",
            ));
        }
        let decision = match self.mode {
            Mode::Standard => Decision::Standard,
            Mode::High => {
                let t = t_tra.ok_or_else(|| value_error("t_tra: required for mode \"high\""))?;
                check_t_tra(t, self.mpc.max_traversal_time(), "t_tra")?;
                Decision::High { traversal_time: t }
            }
        };
        let gate_ahead = self.crossing_now().is_none();
        let (t, input, status, iterations, solve_ms, crossed) =
            py.detach(|| self.advance(decision));
        let h = self.mpc.horizon;
        let d = PyDict::new(py);
        d.set_item("t", t)?;
        d.set_item(
            "input",
            to_numpy(py, &[4], input.iter().copied().collect())?,
        )?;
        d.set_item("status", status.as_str())?;
        d.set_item("success", status.is_success())?;
        d.set_item("iterations", iterations)?;
        d.set_item("solve_ms", solve_ms)?;
        d.set_item(
            "plan",
            to_numpy(py, &[h + 1, 10], flatten(self.solver_plan()))?,
        )?;
        let pend = &self.mpc.pendulum;
        let gate_plan: Vec<f64> = self
            .closed_loop
            .controller()
            .mpc()
            .prediction(0)
            .unwrap_or_default()
            .iter()
            .flat_map(|s| pend.position(s).iter().copied().collect::<Vec<_>>())
            .collect();
        d.set_item("gate_plan", to_numpy(py, &[h + 1, 3], gate_plan)?)?;
        match (crossed, self.crossing_now()) {
            (true, Some(c)) => d.set_item("crossing", crossing_dict(py, &c)?)?,
            _ => d.set_item("crossing", py.None())?,
        }
        let p = pend.position(&self.gate_now());
        let q = &self.closed_loop.quad();
        let distance =
            ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt();
        d.set_item("quad", to_numpy(py, &[10], q.iter().copied().collect())?)?;
        d.set_item(
            "gate",
            to_numpy(py, &[2], {
                let g = self.gate_now();
                vec![g[0], g[1]]
            })?,
        )?;
        d.set_item(
            "gate_position",
            to_numpy(py, &[3], p.iter().copied().collect())?,
        )?;
        d.set_item("distance", distance)?;
        let crossing = self.crossing_now().filter(|_| crossed);
        let reward =
            StepReward::default().of_step(crossing.as_ref(), distance, self.sim.step, gate_ahead);
        d.set_item("reward", reward)?;
        let o = observation(pend, &self.closed_loop.quad(), &self.gate_now());
        d.set_item("observation", to_numpy(py, &[o.len()], o.to_vec())?)?;
        d.set_item("failures", self.closed_loop.control_stats().failures)?;
        Ok(d)
    }

    /// The 9-D observation `o = s_quad − s_gate` of the current states.
    fn observation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let o = observation(
            &self.mpc.pendulum,
            &self.closed_loop.quad(),
            &self.gate_now(),
        );
        to_numpy(py, &[o.len()], o.to_vec())
    }

    /// The quadrotor state (10,).
    #[getter]
    fn quad<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[10], self.closed_loop.quad().iter().copied().collect())
    }

    /// The gate state (θ, θ̇), shape (2,).
    #[getter]
    fn gate<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[2], {
            let g = self.gate_now();
            vec![g[0], g[1]]
        })
    }

    /// The gate centre position (3,).
    #[getter]
    fn gate_position<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let p = self.mpc.pendulum.position(&self.gate_now());
        to_numpy(py, &[3], p.iter().copied().collect())
    }

    /// Time since the episode start [s].
    #[getter]
    fn t(&self) -> f64 {
        self.closed_loop.time()
    }

    /// Steps taken in this episode.
    #[getter]
    fn steps_taken(&self) -> usize {
        self.closed_loop.steps_taken()
    }

    /// Steps per episode (`simulation.steps`).
    #[getter]
    fn max_steps(&self) -> usize {
        self.sim.steps
    }

    /// The control step [s] (`simulation.step`).
    #[getter]
    fn step_size(&self) -> f64 {
        self.sim.step
    }

    /// The largest traversal time `2T` [s].
    #[getter]
    fn max_traversal_time(&self) -> f64 {
        self.mpc.max_traversal_time()
    }

    /// What the estimators switched on (as `Controller.estimation`).
    #[getter]
    fn estimation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        estimation_dict(py, &self.closed_loop.controller().estimation())
    }

    /// The gate's latest estimate (gate estimation on, after the first step), else None (as
    /// `Controller.gate_estimate(0)`).
    fn gate_estimate<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.closed_loop
            .controller()
            .gate_estimate(0)
            .map(|g| gate_estimate_dict(py, g, true))
            .transpose()
    }

    /// The latest disturbance estimate, else None (as `Controller.disturbance_estimate()`).
    fn disturbance_estimate<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.closed_loop
            .controller()
            .disturbance_estimate()
            .map(|e| disturbance_estimate_dict(py, e))
            .transpose()
    }

    /// The first crossing of the gate plane so far (a dict), or None.
    #[getter]
    fn crossing<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.crossing_now()
            .as_ref()
            .map(|c| crossing_dict(py, c))
            .transpose()
    }

    /// Steps whose solve failed so far (a fallback input was applied).
    #[getter]
    fn failures(&self) -> usize {
        self.closed_loop.control_stats().failures
    }

    /// The current frame of the animated 3-D view `highmpc fly` writes as a GIF: the
    /// quadrotor's body axes, the path flown and the last plan, the gate; an RGB array
    /// (height, width, 3) of uint8.
    fn render_rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        let pend = &self.mpc.pendulum;
        let mut f = Flight {
            title: "highmpc/SwingingGate-v0".into(),
            pivot: pend.pivot,
            gate_width: 2.0 * highmpc::task::sim::GATE_HALF_WIDTH,
            gate_height: 2.0 * highmpc::task::sim::GATE_HALF_HEIGHT,
            crossing_time: self.crossing_now().map(|c| c.time),
            passed: self.crossing_now().map(|c| c.passed),
            ..Flight::default()
        };
        let now = (
            self.t(),
            self.closed_loop.quad(),
            self.gate_now(),
            self.history.last().map(|h| h.3.clone()).unwrap_or_default(),
        );
        for (t, q, g, plan) in self.history.iter().chain(std::iter::once(&now)) {
            f.t.push(*t);
            f.quad_pos.push([q[0], q[1], q[2]]);
            f.quad_quat.push([q[3], q[4], q[5], q[6]]);
            f.gate_pos.push(pend.position(g).into());
            f.gate_theta.push(g[0]);
            f.plans.push(plan.clone());
        }
        let k = f.t.len() - 1;
        let (w, h, pixels) = py
            .detach(|| flight_frame_rgb(&f, k, self.crossing_now().is_some()))
            .map_err(|e| value_error(e.to_string()))?;
        let arr = numpy::ndarray::Array3::from_shape_vec((h as usize, w as usize, 3), pixels)
            .map_err(|e| value_error(e.to_string()))?;
        Ok(numpy::PyArray3::from_owned_array(py, arr))
    }

    /// The MPC's gate pivot, cord length, and opening half-sizes (for drawing):
    /// `{"pivot": (3,), "length": float, "half_width": float, "half_height": float}`.
    fn gate_geometry<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = &self.mpc.pendulum;
        let d = PyDict::new(py);
        d.set_item("pivot", p.pivot.to_vec())?;
        d.set_item("length", p.length)?;
        d.set_item("half_width", highmpc::task::sim::GATE_HALF_WIDTH)?;
        d.set_item("half_height", highmpc::task::sim::GATE_HALF_HEIGHT)?;
        Ok(d)
    }
}

impl ClosedLoop {
    fn solver_plan(&self) -> &[State] {
        self.closed_loop.controller().solver().states()
    }

    fn gate_now(&self) -> GateState {
        self.closed_loop.gates()[0]
    }

    fn crossing_now(&self) -> Option<Crossing> {
        self.closed_loop.crossings()[0]
    }

    /// One step of the library's closed loop (the step `run_episode` takes). Returns
    /// `(t, input, status, iterations, solve_ms, crossed_now)`.
    fn advance(&mut self, decision: Decision) -> (f64, Input, SolveStatus, usize, f64, bool) {
        let (t, quad, gate) = (
            self.closed_loop.time(),
            self.closed_loop.quad(),
            self.gate_now(),
        );
        let before = self.closed_loop.next_gate();
        let command = self.closed_loop.step(&decision.into());
        let plan = self
            .solver_plan()
            .iter()
            .map(|x| [x[0], x[1], x[2]])
            .collect();
        self.history.push((t, quad, gate, plan));
        let solve_ms = command.solve_time.as_secs_f64() * 1e3;
        let crossed = self.closed_loop.next_gate() > before;
        (
            t,
            command.input,
            command.status,
            command.iterations,
            solve_ms,
            crossed,
        )
    }
}

/// The paper's controller of the configuration (`[scenario]`, `[solver]`) and its MPC's
/// configuration.
fn single_gate_controller(cfg: &Config) -> PyResult<(FlightController, MpcConfig)> {
    let (mpc, settings) = crate::mpc::build(cfg)?;
    let controller = FlightController::single_gate(mpc.config(), settings)
        .map_err(|e| value_error(format!("config: {e}")))?;
    Ok((controller, mpc.config().clone()))
}

/// `highmpc.fly`: one native closed-loop episode (`run_episode`) from `(quad, gate)` with the
/// MLP `policy`, a countdown `t_tra = max(countdown − t, 0)`, or standard MPC
/// (`mode="standard"`). Returns a dict of arrays (one row per step).
#[pyfunction]
#[pyo3(signature = (quad, gate, policy = None, countdown = None, mode = "high", config = None,
    record_plans = false))]
#[allow(clippy::too_many_arguments)]
pub fn fly<'py>(
    py: Python<'py>,
    quad: &Bound<'_, PyAny>,
    gate: &Bound<'_, PyAny>,
    policy: Option<PyRef<'_, Policy>>,
    countdown: Option<f64>,
    mode: &str,
    config: Option<&Bound<'_, PyAny>>,
    record_plans: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let quad = plant_state(quad)?;
    let gate = gate_state(gate)?;
    let mode = self::mode(mode)?;
    let cfg = self::config(config)?;
    let (mpc, _) = crate::mpc::build(&cfg)?;
    let (controller, _) = single_gate_controller(&cfg)?;
    let mut sim = cfg.simulation.clone();
    sim.record_plans = record_plans;
    let mut hl: Box<dyn TrackPolicy + Send> = match (mode, &policy, countdown) {
        (Mode::Standard, None, None) => Box::new(StandardPolicy),
        (Mode::High, Some(p), None) => Box::new(p.inner.clone()),
        (Mode::High, None, Some(t)) => {
            check_t_tra(t, f64::MAX, "countdown")?;
            Box::new(CountdownPolicy { times: vec![t] })
        }
        _ => {
            return Err(value_error(
                "policy, countdown, mode: give exactly one of policy=Policy, countdown=T \
                 (with mode=\"high\"), or mode=\"standard\" alone",
            ))
        }
    };
    let ep: EpisodeResult = py.detach(|| run_episode(controller, hl.as_mut(), (quad, gate), &sim));
    let n = ep.steps.len();
    let h = mpc.config().horizon;
    let d = PyDict::new(py);
    let col = |f: &dyn Fn(&highmpc::task::StepRecord) -> f64| {
        ep.steps.iter().map(f).collect::<Vec<f64>>()
    };
    d.set_item("t", to_numpy(py, &[n], col(&|s| s.t))?)?;
    d.set_item(
        "quad",
        to_numpy(
            py,
            &[n, 10],
            ep.steps
                .iter()
                .flat_map(|s| s.quad.iter().copied())
                .collect(),
        )?,
    )?;
    d.set_item(
        "gate",
        to_numpy(
            py,
            &[n, 2],
            ep.steps
                .iter()
                .flat_map(|s| [s.gate[0], s.gate[1]])
                .collect(),
        )?,
    )?;
    d.set_item(
        "input",
        to_numpy(
            py,
            &[n, 4],
            ep.steps
                .iter()
                .flat_map(|s| s.input.iter().copied())
                .collect(),
        )?,
    )?;
    d.set_item(
        "t_tra",
        to_numpy(
            py,
            &[n],
            col(&|s| s.decision.traversal_time().unwrap_or(f64::NAN)),
        )?,
    )?;
    d.set_item(
        "status",
        ep.steps
            .iter()
            .map(|s| s.status.as_str())
            .collect::<Vec<_>>(),
    )?;
    d.set_item(
        "iterations",
        ep.steps.iter().map(|s| s.iterations).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "solve_ms",
        to_numpy(py, &[n], col(&|s| s.solve_time.as_secs_f64() * 1e3))?,
    )?;
    d.set_item(
        "policy_ms",
        to_numpy(py, &[n], col(&|s| s.policy_time.as_secs_f64() * 1e3))?,
    )?;
    if record_plans {
        d.set_item(
            "plan",
            to_numpy(
                py,
                &[n, h + 1, 10],
                ep.steps.iter().flat_map(|s| flatten(&s.plan)).collect(),
            )?,
        )?;
    }
    let (fq, fg) = start_arrays(py, &ep.final_quad, &ep.final_gate)?;
    d.set_item("final_quad", fq)?;
    d.set_item("final_gate", fg)?;
    d.set_item("failures", ep.failures)?;
    d.set_item("passed", ep.passed())?;
    match &ep.crossing {
        Some(c) => d.set_item("crossing", crossing_dict(py, c)?)?,
        None => d.set_item("crossing", py.None())?,
    }
    Ok(d)
}
