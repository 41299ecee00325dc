//! The closed loop: `highmpc.ClosedLoop` steps it one control step at a time (the
//! Gymnasium environment's engine), `highmpc.fly` runs a whole episode natively.

use crate::convert::{
    check_t_tra, config, flatten, gate_state, mode, plant_state, to_numpy, value_error,
};
use crate::mpc::start_arrays;
use crate::policy::Policy;
use highmpc::config::Config;
use highmpc::experiments::eval::MlpHighLevel;
use highmpc::plot::{flight_frame_rgb, Flight};
use highmpc::solver::{SolveStatus, Solver};
use highmpc::task::{
    observation, run_episode, ClosedLoop as LibClosedLoop, CountdownPolicy, Crossing, Decision,
    EpisodeResult, GateMpc, GateState, HighLevelPolicy, Input, Mode, SimConfig, StandardPolicy,
    State,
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
    mpc: GateMpc,
    solver: Solver<10, 4>,
    /// The library's closed loop (the same steps as `run_episode`'s).
    closed_loop: LibClosedLoop,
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
    /// `ClosedLoop(config=None, mode="high")`: the loop with the configuration's `[scenario]`,
    /// `[simulation]` and `[solver]` tables. Call `reset` before `step`.
    #[new]
    #[pyo3(signature = (config = None, mode = "high"))]
    fn new(config: Option<&Bound<'_, PyAny>>, mode: &str) -> PyResult<Self> {
        let cfg = self::config(config)?;
        let mode = self::mode(mode)?;
        let (mpc, settings) = crate::mpc::build(&cfg)?;
        let solver = mpc
            .solver(settings)
            .map_err(|e| value_error(format!("config: {e}")))?;
        let sim = cfg.simulation.clone();
        Ok(Self {
            config: cfg,
            sim: sim.clone(),
            mode,
            mpc,
            solver,
            closed_loop: LibClosedLoop::new((State::zeros(), GateState::zeros()), sim.clone()),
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

    /// Starts an episode at `quad` (10,) and `gate` (2,) (the quaternion is normalised).
    fn reset(&mut self, quad: &Bound<'_, PyAny>, gate: &Bound<'_, PyAny>) -> PyResult<()> {
        let start = (plant_state(quad)?, gate_state(gate)?);
        self.closed_loop = LibClosedLoop::new(start, self.sim.clone());
        self.history.clear();
        self.solver.reset();
        self.started = true;
        Ok(())
    }

    /// One control step with traversal time `t_tra` (High-MPC; in [0, 2T], ignored with
    /// `mode="standard"`). Returns a dict: `t`, `input` (4,), `status`, `success`,
    /// `iterations`, `solve_ms`, `plan` (H+1, 10), `gate_plan` (H+1, 3), `crossing` (a dict
    /// with `time`, `passed`, `miss`, `across`, `along`) at the step that crosses the gate
    /// plane first, else None; and the states after the step: `quad` (10,), `gate` (2,),
    /// `gate_position` (3,), `distance` (quadrotor to gate centre [m]), `observation` (9,),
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
                check_t_tra(t, self.mpc.config().max_traversal_time(), "t_tra")?;
                Decision::High { traversal_time: t }
            }
        };
        let (t, input, status, iterations, solve_ms, crossed) =
            py.detach(|| self.advance(decision));
        let h = self.mpc.config().horizon;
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
        let gate_plan: Vec<f64> = crate::mpc::gate_arrays(&self.mpc).1;
        d.set_item("gate_plan", to_numpy(py, &[h + 1, 3], gate_plan)?)?;
        match (crossed, self.closed_loop.crossing()) {
            (true, Some(c)) => d.set_item("crossing", crossing_dict(py, &c)?)?,
            _ => d.set_item("crossing", py.None())?,
        }
        let pend = &self.mpc.config().pendulum;
        let p = pend.position(&self.closed_loop.gate());
        let q = &self.closed_loop.quad();
        let distance =
            ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt();
        d.set_item("quad", to_numpy(py, &[10], q.iter().copied().collect())?)?;
        d.set_item(
            "gate",
            to_numpy(py, &[2], {
                let g = self.closed_loop.gate();
                vec![g[0], g[1]]
            })?,
        )?;
        d.set_item(
            "gate_position",
            to_numpy(py, &[3], p.iter().copied().collect())?,
        )?;
        d.set_item("distance", distance)?;
        let o = observation(pend, &self.closed_loop.quad(), &self.closed_loop.gate());
        d.set_item("observation", to_numpy(py, &[o.len()], o.to_vec())?)?;
        d.set_item("failures", self.closed_loop.failures())?;
        Ok(d)
    }

    /// The 9-D observation `o = s_quad − s_gate` of the current states.
    fn observation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let o = observation(
            &self.mpc.config().pendulum,
            &self.closed_loop.quad(),
            &self.closed_loop.gate(),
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
            let g = self.closed_loop.gate();
            vec![g[0], g[1]]
        })
    }

    /// The gate centre position (3,).
    #[getter]
    fn gate_position<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let p = self
            .mpc
            .config()
            .pendulum
            .position(&self.closed_loop.gate());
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
        self.mpc.config().max_traversal_time()
    }

    /// The first crossing of the gate plane so far (a dict), or None.
    #[getter]
    fn crossing<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.closed_loop
            .crossing()
            .as_ref()
            .map(|c| crossing_dict(py, c))
            .transpose()
    }

    /// Steps whose solve failed so far (a fallback input was applied).
    #[getter]
    fn failures(&self) -> usize {
        self.closed_loop.failures()
    }

    /// The current frame of the animated 3-D view `highmpc fly` writes as a GIF: the
    /// quadrotor's body axes, the path flown and the last plan, the gate; an RGB array
    /// (height, width, 3) of uint8.
    fn render_rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        let pend = &self.mpc.config().pendulum;
        let mut f = Flight {
            title: "highmpc/SwingingGate-v0".into(),
            pivot: pend.pivot,
            gate_width: 2.0 * highmpc::task::sim::GATE_HALF_WIDTH,
            gate_height: 2.0 * highmpc::task::sim::GATE_HALF_HEIGHT,
            crossing_time: self.closed_loop.crossing().map(|c| c.time),
            passed: self.closed_loop.crossing().map(|c| c.passed),
            ..Flight::default()
        };
        let now = (
            self.t(),
            self.closed_loop.quad(),
            self.closed_loop.gate(),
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
            .detach(|| flight_frame_rgb(&f, k, self.closed_loop.crossing().is_some()))
            .map_err(|e| value_error(e.to_string()))?;
        let arr = numpy::ndarray::Array3::from_shape_vec((h as usize, w as usize, 3), pixels)
            .map_err(|e| value_error(e.to_string()))?;
        Ok(numpy::PyArray3::from_owned_array(py, arr))
    }

    /// The MPC's gate pivot, cord length, and opening half-sizes (for drawing):
    /// `{"pivot": (3,), "length": float, "half_width": float, "half_height": float}`.
    fn gate_geometry<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = &self.mpc.config().pendulum;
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
        self.solver.states()
    }

    /// One step of the library's closed loop (the step `run_episode` takes). Returns
    /// `(t, input, status, iterations, solve_ms, crossed_now)`.
    fn advance(&mut self, decision: Decision) -> (f64, Input, SolveStatus, usize, f64, bool) {
        let (quad, gate) = (self.closed_loop.quad(), self.closed_loop.gate());
        let step = self
            .closed_loop
            .step(&mut self.mpc, &mut self.solver, decision);
        let plan = self
            .solver
            .states()
            .iter()
            .map(|x| [x[0], x[1], x[2]])
            .collect();
        self.history.push((step.t, quad, gate, plan));
        let solve_ms = step.solve_time.as_secs_f64() * 1e3;
        (
            step.t,
            step.input,
            step.status,
            step.iterations,
            solve_ms,
            step.crossed,
        )
    }
}

/// A high-level policy from Python's side of `fly`.
enum FlyPolicy<'a> {
    Mlp(MlpHighLevel<'a>),
    Countdown(CountdownPolicy),
    Standard(StandardPolicy),
}

impl HighLevelPolicy for FlyPolicy<'_> {
    fn decide(&mut self, t: f64, quad: &State, gate: &GateState) -> Decision {
        match self {
            FlyPolicy::Mlp(p) => p.decide(t, quad, gate),
            FlyPolicy::Countdown(p) => p.decide(t, quad, gate),
            FlyPolicy::Standard(p) => p.decide(t, quad, gate),
        }
    }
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
    let (mpc, settings) = crate::mpc::build(&cfg)?;
    let mut sim = cfg.simulation.clone();
    sim.record_plans = record_plans;
    let mut solver = mpc
        .solver(settings)
        .map_err(|e| value_error(format!("config: {e}")))?;
    let mut local = mpc.clone();
    let mut hl = match (mode, &policy, countdown) {
        (Mode::Standard, None, None) => FlyPolicy::Standard(StandardPolicy),
        (Mode::High, Some(p), None) => FlyPolicy::Mlp(MlpHighLevel::new(&p.inner, &mpc)),
        (Mode::High, None, Some(t)) => {
            check_t_tra(t, f64::MAX, "countdown")?;
            FlyPolicy::Countdown(CountdownPolicy {
                traversal_instant: t,
            })
        }
        _ => {
            return Err(value_error(
                "policy, countdown, mode: give exactly one of policy=Policy, countdown=T \
                 (with mode=\"high\"), or mode=\"standard\" alone",
            ))
        }
    };
    let ep: EpisodeResult =
        py.detach(|| run_episode(&mut local, &mut solver, &mut hl, (quad, gate), &sim));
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
