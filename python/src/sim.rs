//! The closed loop: `highmpc.ClosedLoop` steps it one control step at a time on any track
//! (the engine of both Gymnasium environments; `highmpc.TrackLoop` is the same class under its
//! former name), `highmpc.fly` runs a whole single-gate episode natively.

use crate::controller::{
    disturbance_estimate_dict, estimation_dict, gate_estimate_dict, with_estimators,
};
use crate::convert::{
    array_f64, check_finite, check_t_tra, config, flatten, gate_state, mode, plant_state, to_numpy,
    value_error,
};
use crate::mpc::start_arrays;
use crate::policy::Policy;
use highmpc::config::Config;
use highmpc::learn::track::track_observation;
use highmpc::learn::SINGLE_TRACK;
use highmpc::plot::{flight_frame_rgb, Flight};
use highmpc::task::track::{
    run_track_episode, CountdownPolicy, StandardPolicy, Track, TrackDecision, TrackEpisode,
    TrackLoop as LibLoop, TrackPolicy,
};
use highmpc::task::{
    Crossing, FlightController, GateState, Mode, SimConfig, State, StepRecord, StepReward,
};
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The closed loop stepped from Python, on any track of gates (the paper's swinging gate is
/// the built-in one-gate track `single`, the default): at each control step the warm-started
/// MPC is solved with the traversal times given (one per gate ahead; or as standard MPC), its
/// first input is applied to the RK4-simulated quadrotor for one step, every gate moves on,
/// and the crossing of the next gate's plane is detected. On a track of several gates the
/// crossed gate then leaves the MPC; on `single` the gate stays its target, as the paper (and
/// `highmpc fly`, `highmpc eval`) fly it. A failed solve falls back to the last good plan, as
/// the native loop does.
#[pyclass(module = "highmpc._highmpc", name = "ClosedLoop", subclass)]
pub struct ClosedLoop {
    config: Config,
    track: Track,
    sim: SimConfig,
    /// `None`: decided per step (High-MPC when times are given, standard MPC when not).
    mode: Option<Mode>,
    /// Whether a crossed gate stays the MPC's target (`single`, the paper's rules).
    keeps_crossed: bool,
    /// The controller every episode starts from (the loop flies a copy).
    controller: FlightController,
    closed_loop: LibLoop,
    started: bool,
    /// Per step: time, quadrotor and target gate states at its start, planned positions (for
    /// `render_rgb`).
    history: Vec<(f64, State, GateState, Vec<[f64; 3]>)>,
}

fn crossing_dict<'py>(py: Python<'py>, gate: usize, c: &Crossing) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("gate", gate)?;
    d.set_item("time", c.time)?;
    d.set_item("passed", c.passed)?;
    d.set_item("miss", c.miss)?;
    d.set_item("across", c.across)?;
    d.set_item("along", c.along)?;
    Ok(d)
}

fn gate_rows(states: &[GateState]) -> Vec<f64> {
    states.iter().flat_map(|g| [g[0], g[1]]).collect()
}

impl ClosedLoop {
    /// The loop on `track` (`single`: the configuration's own gate, flown by the paper's
    /// rules, for `[simulation].steps`; else a built-in track or a track file, for its
    /// `duration`).
    fn build(
        name: &str,
        config: Option<&Bound<'_, PyAny>>,
        mode: Option<&str>,
        estimate: Option<&Bound<'_, PyAny>>,
        compensate_delay: Option<f64>,
    ) -> PyResult<Self> {
        let cfg = self::config(config)?;
        let mode = mode.map(self::mode).transpose()?;
        let (track, controller, sim) = if name == SINGLE_TRACK {
            let (mpc, settings) = crate::mpc::build(&cfg)?;
            let controller = FlightController::single_gate(mpc.config(), settings)
                .map_err(|e| value_error(format!("config: {e}")))?;
            let track = Track::single_gate(mpc.config(), &cfg.scenario.start);
            (track, controller, cfg.simulation.clone())
        } else {
            let track = Track::resolve(name).map_err(|e| value_error(format!("track: {e}")))?;
            let controller =
                FlightController::for_track(&cfg.scenario.mpc, &track, cfg.solver.clone())
                    .map_err(|e| value_error(format!("track: {e}")))?;
            let sim = highmpc::experiments::track::track_sim(&cfg, &track);
            (track, controller, sim)
        };
        let controller =
            with_estimators(controller, &cfg, Some(sim.step), estimate, compensate_delay)?;
        let start = (State::zeros(), vec![GateState::zeros(); track.gates.len()]);
        Ok(Self {
            closed_loop: LibLoop::new(controller.clone(), start, sim.clone()),
            keeps_crossed: name == SINGLE_TRACK,
            controller,
            config: cfg,
            track,
            sim,
            mode,
            started: false,
            history: Vec::new(),
        })
    }

    fn n_gates(&self) -> usize {
        self.track.gates.len()
    }

    /// The first gate the MPC targets (the next not yet crossed; on `single` the gate, always).
    fn ahead(&self) -> usize {
        if self.keeps_crossed {
            self.closed_loop.controller().next_gate()
        } else {
            self.closed_loop.next_gate()
        }
    }

    /// The gate the single-gate keys (`gate`, `gate_position`) describe: the first ahead, the
    /// last once all are crossed.
    fn shown_gate(&self) -> usize {
        self.ahead().min(self.n_gates() - 1)
    }

    fn gate_now(&self) -> GateState {
        self.closed_loop.gates()[self.shown_gate()]
    }

    fn position(&self, i: usize) -> [f64; 3] {
        let p = self.track.gates[i].position(&self.closed_loop.gates()[i]);
        [p[0], p[1], p[2]]
    }

    fn positions(&self) -> Vec<f64> {
        (0..self.n_gates()).flat_map(|i| self.position(i)).collect()
    }

    /// The observation (9·m,) relative to the m gates ahead (past the last, the goal).
    fn observation_vec(&self) -> Vec<f64> {
        track_observation(
            &self.track.gates,
            self.closed_loop.gates(),
            self.ahead(),
            self.track.gates_ahead,
            &self.track.goal,
            &self.closed_loop.quad(),
        )
    }

    /// Distance from the quadrotor to the centre of the first gate ahead (to the goal when
    /// all are crossed) \[m\].
    fn distance(&self) -> f64 {
        let q = self.closed_loop.quad();
        let ahead = self.ahead();
        let target = match ahead < self.n_gates() {
            true => self.position(ahead),
            false => self.track.goal,
        };
        (0..3)
            .map(|i| (q[i] - target[i]).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    /// The latest crossing so far and its gate.
    fn last_crossing(&self) -> Option<(usize, Crossing)> {
        let crossings = self.closed_loop.crossings();
        (0..crossings.len())
            .rev()
            .find_map(|i| crossings[i].map(|c| (i, c)))
    }

    fn max_t(&self) -> f64 {
        self.controller.mpc().config().max_traversal_time()
    }

    /// The step's decision from `t_tra` (a float; a sequence there counts as
    /// `traversal_times`) and `traversal_times`, checked against the mode and the gates ahead.
    fn decision(
        &self,
        t_tra: Option<&Bound<'_, PyAny>>,
        traversal_times: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<TrackDecision> {
        let (m, track, t_max) = (self.track.gates_ahead, &self.track.name, self.max_t());
        let given =
            match (
                t_tra.filter(|t| !t.is_none()),
                traversal_times.filter(|t| !t.is_none()),
            ) {
                (Some(_), Some(_)) => return Err(value_error(
                    "t_tra, traversal_times: both given, expected one: t_tra (seconds) on a track \
                     with one gate ahead, or traversal_times (one time per gate ahead)",
                )),
                _ if self.mode == Some(Mode::Standard) => return Ok(TrackDecision::Standard),
                (Some(t), None) if t.len().is_err() => {
                    let t: f64 = t.extract().map_err(|_| {
                        value_error(format!("t_tra: is {t}, expected seconds in [0, {t_max}]"))
                    })?;
                    if m != 1 {
                        return Err(value_error(format!(
                        "t_tra: is {t}, one traversal time; track {track} has {m} gates ahead, \
                         expected traversal_times=({m},): one time per gate ahead"
                    )));
                    }
                    check_t_tra(t, t_max, "t_tra")?;
                    vec![t]
                }
                (Some(obj), None) | (None, Some(obj)) => {
                    let (shape, times) = array_f64(obj, "traversal_times")?;
                    if times.len() != m || shape.len() > 1 {
                        return Err(value_error(format!(
                        "traversal_times: has shape {shape:?}, expected ({m},): one time per gate \
                         ahead of track {track}"
                    )));
                    }
                    if let Some(t) = times.iter().find(|t| !(0.0..=t_max).contains(*t)) {
                        return Err(value_error(format!(
                            "traversal_times: contains {t}, expected every time in [0, {t_max}] s"
                        )));
                    }
                    times
                }
                (None, None) if self.mode.is_none() => return Ok(TrackDecision::Standard),
                (None, None) => {
                    let expected = match m {
                        1 => format!("t_tra (seconds in [0, {t_max}])"),
                        _ => format!("traversal_times ({m} seconds in [0, {t_max}])"),
                    };
                    return Err(value_error(format!(
                        "t_tra, traversal_times: neither given, expected {expected} with mode \
                     \"high\" (or mode=\"standard\")"
                    )));
                }
            };
        let left = self.n_gates() - self.ahead().min(self.n_gates());
        Ok(TrackDecision::high(&given[..left.min(m)]))
    }
}

#[pymethods]
impl ClosedLoop {
    /// `ClosedLoop(config=None, mode="high", estimate=None, compensate_delay=None, *,
    /// track="single")`: the loop on `track` (by name: the positional arguments are the
    /// single-gate loop's, as before tracks) — `single` (the paper's swinging gate: the
    /// configuration's `[scenario]` gate, `[simulation].steps` steps) or `mg2` or the path of a
    /// track file (`highmpc track` prints one; the episode lasts its `duration`) — with the
    /// configuration's `[solver]`, `[perturbation]` and `[estimation]` tables. `mode`:
    /// `"high"` (every step needs its traversal times), `"standard"` (they are ignored:
    /// standard MPC) or None (High-MPC when times are given, standard MPC when not: the former
    /// `TrackLoop`'s rule). `estimate` (`["gate"]`, `["disturbance"]` or both) and
    /// `compensate_delay` (the known delay [s]) switch estimators on as in `Controller`. Call
    /// `reset` before `step`.
    #[new]
    #[pyo3(signature = (config = None, mode = Some("high"), estimate = None,
        compensate_delay = None, *, track = SINGLE_TRACK))]
    fn new(
        config: Option<&Bound<'_, PyAny>>,
        mode: Option<&str>,
        estimate: Option<&Bound<'_, PyAny>>,
        compensate_delay: Option<f64>,
        track: &str,
    ) -> PyResult<Self> {
        Self::build(track, config, mode, estimate, compensate_delay)
    }

    /// A random start `(quad (10,), gate)` of the track — the configuration's start
    /// distribution for the quadrotor, each gate's own ranges — from a ChaCha8 generator
    /// seeded with `seed`; the gate state is `(2,)` on a one-gate track, else `(K, 2)`.
    fn random_start<'py>(
        &self,
        py: Python<'py>,
        seed: u64,
    ) -> PyResult<crate::mpc::ArrayPair<'py>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (q, g) = self
            .track
            .sample_start(&self.config.scenario.start, &mut rng);
        if g.len() == 1 {
            return start_arrays(py, &q, &g[0]);
        }
        Ok((
            to_numpy(py, &[10], q.iter().copied().collect())?,
            to_numpy(py, &[g.len(), 2], gate_rows(&g))?,
        ))
    }

    /// Starts an episode at `quad` (10,) (the quaternion is normalised) and the gates' states:
    /// `gate` (2,) on a one-gate track, or (K, 2), or as `gates` (K, 2); in the configuration's
    /// `[perturbation]` world with the random draws (wind direction, noise) of
    /// `perturbation_seed` (nominal by default: nothing is drawn). The states this loop reports
    /// are the true ones; the controller sees the measured ones.
    #[pyo3(signature = (quad, gate = None, perturbation_seed = 0, *, gates = None))]
    fn reset(
        &mut self,
        quad: &Bound<'_, PyAny>,
        gate: Option<&Bound<'_, PyAny>>,
        perturbation_seed: u64,
        gates: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let k = self.n_gates();
        let track = &self.track.name;
        let (name, obj) =
            match (
                gate.filter(|g| !g.is_none()),
                gates.filter(|g| !g.is_none()),
            ) {
                (Some(_), Some(_)) => return Err(value_error(
                    "gate, gates: both given, expected one: gate (2,) for a one-gate track, or \
                     gates (K, 2)",
                )),
                (Some(g), None) => ("gate", g),
                (None, Some(g)) => ("gates", g),
                (None, None) => {
                    return Err(value_error(format!(
                    "gate, gates: neither given, expected the gates' start states: ({k}, 2) for \
                     track {track}"
                )))
                }
            };
        let (shape, values) = array_f64(obj, name)?;
        if shape != [k, 2] && !(k == 1 && shape == [2]) {
            let expected = match k {
                1 => "(2,): the gate's (θ, θ̇)".to_string(),
                _ => format!("({k}, 2): one (θ, θ̇) or (s, ṡ) per gate of track {track}"),
            };
            return Err(value_error(format!(
                "{name}: has shape {shape:?}, expected {expected}"
            )));
        }
        check_finite(&values, name)?;
        let states = values
            .chunks(2)
            .map(|g| GateState::new(g[0], g[1]))
            .collect();
        let start = (plant_state(quad)?, states);
        self.closed_loop = LibLoop::new(self.controller.clone(), start, self.sim.clone())
            .perturbed(&self.config.perturbation, perturbation_seed);
        self.history.clear();
        self.started = true;
        Ok(())
    }

    /// One control step. `t_tra`: the traversal time [s] of a track with one gate ahead (in
    /// [0, 2T]); `traversal_times` (m,): seconds from now to each gate ahead (entries beyond the
    /// gates left are ignored); a sequence given as `t_tra` counts as `traversal_times`. Both
    /// are ignored with `mode="standard"`; neither is standard MPC with `mode=None`. Returns a
    /// dict: `t`, `input` (4,), `status`, `success`, `iterations`, `solve_ms`, `plan` (H+1, 10),
    /// `gate_plan` (H+1, 3) (the first gate ahead as the MPC predicts it; NaN past the last),
    /// `crossing` (`{"gate", "time", "passed", "miss", "across", "along"}` at the step that
    /// crosses the next gate's plane, else None); and after the step `quad` (10,), `gates`
    /// (K, 2), `gate_positions` (K, 3), `gate` (2,) and `gate_position` (3,) (of the first
    /// gate ahead, the last once all are crossed), `next_gate`, `distance` (to the first gate
    /// ahead's centre, or the goal), `observation` (9·m,), `reward` (the environment's step
    /// reward, `highmpc::task::StepReward`), `failures` (so far).
    #[pyo3(signature = (t_tra = None, traversal_times = None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t_tra: Option<&Bound<'py, PyAny>>,
        traversal_times: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        if !self.started {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(
                "step: called before reset, expected reset(quad, gate) first",
            ));
        }
        let decision = self.decision(t_tra, traversal_times)?;
        let (t, quad, gate) = (
            self.closed_loop.time(),
            self.closed_loop.quad(),
            self.gate_now(),
        );
        let next_before = self.closed_loop.next_gate();
        let lp = &mut self.closed_loop;
        let command = py.detach(|| lp.step(&decision));
        let controller = self.closed_loop.controller();
        let plan = controller.solver().states();
        self.history.push((
            t,
            quad,
            gate,
            plan.iter().map(|x| [x[0], x[1], x[2]]).collect(),
        ));
        let h = controller.mpc().config().horizon;
        let d = PyDict::new(py);
        d.set_item("t", t)?;
        d.set_item(
            "input",
            to_numpy(py, &[4], command.input.iter().copied().collect())?,
        )?;
        d.set_item("status", command.status.as_str())?;
        d.set_item("success", command.status.is_success())?;
        d.set_item("iterations", command.iterations)?;
        d.set_item("solve_ms", command.solve_time.as_secs_f64() * 1e3)?;
        d.set_item("plan", to_numpy(py, &[h + 1, 10], flatten(plan))?)?;
        // The MPC's prediction of its first gate (the one it planned from at this step).
        let target = self.track.gates.get(controller.next_gate());
        let gate_plan: Vec<f64> = match (controller.mpc().prediction(0), target) {
            (Some(states), Some(g)) => states
                .iter()
                .flat_map(|s| {
                    let p = g.position(s);
                    [p[0], p[1], p[2]]
                })
                .collect(),
            _ => vec![f64::NAN; 3 * (h + 1)],
        };
        d.set_item("gate_plan", to_numpy(py, &[h + 1, 3], gate_plan)?)?;
        let crossed = (self.closed_loop.next_gate() > next_before)
            .then(|| self.closed_loop.crossings()[next_before])
            .flatten();
        match &crossed {
            Some(c) => d.set_item("crossing", crossing_dict(py, next_before, c)?)?,
            None => d.set_item("crossing", py.None())?,
        }
        let (k, distance) = (self.n_gates(), self.distance());
        let q = self.closed_loop.quad();
        d.set_item("quad", to_numpy(py, &[10], q.iter().copied().collect())?)?;
        d.set_item(
            "gates",
            to_numpy(py, &[k, 2], gate_rows(self.closed_loop.gates()))?,
        )?;
        d.set_item("gate_positions", to_numpy(py, &[k, 3], self.positions())?)?;
        d.set_item("gate", to_numpy(py, &[2], gate_rows(&[self.gate_now()]))?)?;
        let p = self.position(self.shown_gate());
        d.set_item("gate_position", to_numpy(py, &[3], p.to_vec())?)?;
        d.set_item("next_gate", self.closed_loop.next_gate())?;
        d.set_item("distance", distance)?;
        let gate_ahead = next_before < k;
        let reward =
            StepReward::default().of_step(crossed.as_ref(), distance, self.sim.step, gate_ahead);
        d.set_item("reward", reward)?;
        let o = self.observation_vec();
        d.set_item("observation", to_numpy(py, &[o.len()], o)?)?;
        d.set_item("failures", self.closed_loop.control_stats().failures)?;
        Ok(d)
    }

    /// The observation (9·m,) of the current states: for each of the m gates ahead the 9-D
    /// `s_quad − s_gate` (position, ZYX Euler angles, velocity); past the last gate, the goal
    /// at rest. On `single`, the paper's 9-D observation.
    fn observation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let o = self.observation_vec();
        to_numpy(py, &[o.len()], o)
    }

    /// The quadrotor state (10,).
    #[getter]
    fn quad<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[10], self.closed_loop.quad().iter().copied().collect())
    }

    /// The state (2,) of the first gate ahead (the last once all are crossed; on `single`,
    /// the gate).
    #[getter]
    fn gate<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[2], gate_rows(&[self.gate_now()]))
    }

    /// That gate's centre (3,) \[m\].
    #[getter]
    fn gate_position<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[3], self.position(self.shown_gate()).to_vec())
    }

    /// Every gate's state (K, 2).
    #[getter]
    fn gates<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(
            py,
            &[self.n_gates(), 2],
            gate_rows(self.closed_loop.gates()),
        )
    }

    /// Every gate's centre (K, 3) \[m\].
    #[getter]
    fn gate_positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[self.n_gates(), 3], self.positions())
    }

    /// Time since the episode start (of the next step) \[s\].
    #[getter]
    fn t(&self) -> f64 {
        self.closed_loop.time()
    }

    /// Steps taken in this episode.
    #[getter]
    fn steps_taken(&self) -> usize {
        self.closed_loop.steps_taken()
    }

    /// Steps per episode (`simulation.steps` on `single`; a track's duration over the step).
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
        self.max_t()
    }

    /// The mode: "high", "standard", or None (decided per step).
    #[getter]
    fn mode(&self) -> Option<&'static str> {
        self.mode.map(|m| match m {
            Mode::High => "high",
            Mode::Standard => "standard",
        })
    }

    /// What the estimators switched on (as `Controller.estimation`).
    #[getter]
    fn estimation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        estimation_dict(py, &self.closed_loop.controller().estimation())
    }

    /// Gate `i`'s latest estimate (gate estimation on, after the first step), else None (as
    /// `Controller.gate_estimate(i)`).
    #[pyo3(signature = (i = 0))]
    fn gate_estimate<'py>(
        &self,
        py: Python<'py>,
        i: usize,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.closed_loop
            .controller()
            .gate_estimate(i)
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

    /// The latest crossing of a gate plane so far (a dict; on `single`, the gate's), or None.
    #[getter]
    fn crossing<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.last_crossing()
            .map(|(i, c)| crossing_dict(py, i, &c))
            .transpose()
    }

    /// Each gate's crossing so far (a dict, or None where its plane was not reached).
    #[getter]
    fn crossings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let items = (self.closed_loop.crossings().iter().enumerate())
            .map(|(i, c)| match c {
                Some(c) => crossing_dict(py, i, c).map(|d| d.into_any()),
                None => Ok(py.None().into_bound(py)),
            })
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, items)
    }

    /// The first gate not yet crossed (K when all are).
    #[getter]
    fn next_gate(&self) -> usize {
        self.closed_loop.next_gate()
    }

    /// Gates on the track (K).
    #[getter(n_gates)]
    fn n_gates_py(&self) -> usize {
        self.n_gates()
    }

    /// Gates ahead the MPC weighs and the decision holds (m).
    #[getter]
    fn gates_ahead(&self) -> usize {
        self.track.gates_ahead
    }

    /// The track's name (`single`, `mg2`, or the file's).
    #[getter]
    fn name(&self) -> String {
        self.track.name.clone()
    }

    /// The goal (3,) \[m\].
    #[getter]
    fn goal<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[3], self.track.goal.to_vec())
    }

    /// Steps whose solve failed so far (a fallback input was applied).
    #[getter]
    fn failures(&self) -> usize {
        self.closed_loop.control_stats().failures
    }

    /// The current frame of the animated 3-D view `highmpc fly` writes as a GIF: the
    /// quadrotor's body axes, the path flown and the last plan, the gate; an RGB array
    /// (height, width, 3) of uint8. Tracks of one pendulum gate only.
    fn render_rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        let (gate, pend) = self.one_pendulum("render_rgb")?;
        let crossing = self.last_crossing().map(|(_, c)| c);
        let mut f = Flight {
            title: "highmpc/SwingingGate-v0".into(),
            pivot: pend.pivot,
            gate_width: 2.0 * highmpc::task::sim::GATE_HALF_WIDTH,
            gate_height: 2.0 * highmpc::task::sim::GATE_HALF_HEIGHT,
            crossing_time: crossing.map(|c| c.time),
            passed: crossing.map(|c| c.passed),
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
            f.gate_pos.push(gate.position(g).into());
            f.gate_theta.push(g[0]);
            f.plans.push(plan.clone());
        }
        let k = f.t.len() - 1;
        let (w, h, pixels) = py
            .detach(|| flight_frame_rgb(&f, k, crossing.is_some()))
            .map_err(|e| value_error(e.to_string()))?;
        let arr = numpy::ndarray::Array3::from_shape_vec((h as usize, w as usize, 3), pixels)
            .map_err(|e| value_error(e.to_string()))?;
        Ok(numpy::PyArray3::from_owned_array(py, arr))
    }

    /// The gate's pivot, cord length, and opening half-sizes (for drawing):
    /// `{"pivot": (3,), "length": float, "half_width": float, "half_height": float}`. Tracks of
    /// one pendulum gate only.
    fn gate_geometry<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (_, p) = self.one_pendulum("gate_geometry")?;
        let d = PyDict::new(py);
        d.set_item("pivot", p.pivot.to_vec())?;
        d.set_item("length", p.length)?;
        d.set_item("half_width", highmpc::task::sim::GATE_HALF_WIDTH)?;
        d.set_item("half_height", highmpc::task::sim::GATE_HALF_HEIGHT)?;
        Ok(d)
    }
}

impl ClosedLoop {
    /// The track's gate and its pendulum, on a track of one pendulum gate.
    fn one_pendulum(
        &self,
        what: &str,
    ) -> PyResult<(highmpc::task::track::TrackGate, highmpc::model::Pendulum)> {
        match (
            self.track.gates.as_slice(),
            self.track.gates[0].as_pendulum(),
        ) {
            ([gate], Some(p)) => Ok((*gate, p)),
            _ => Err(value_error(format!(
                "{what}: track {} has {} gates, expected a track of one pendulum gate (single)",
                self.track.name,
                self.n_gates()
            ))),
        }
    }
}

/// `highmpc.TrackLoop`: the former name of [`ClosedLoop`] on a track, kept for compatibility.
/// The same class (a subclass adding nothing but its constructor's defaults: `track="mg2"` and
/// `mode=None`, standard MPC when a step gives no traversal times).
#[pyclass(module = "highmpc._highmpc", name = "TrackLoop", extends = ClosedLoop)]
pub struct TrackLoop;

#[pymethods]
impl TrackLoop {
    /// `TrackLoop(track="mg2", config=None, estimate=None, compensate_delay=None)`:
    /// `ClosedLoop(track, config, mode=None, estimate, compensate_delay)`.
    #[new]
    #[pyo3(signature = (track = "mg2", config = None, estimate = None, compensate_delay = None))]
    fn new(
        track: &str,
        config: Option<&Bound<'_, PyAny>>,
        estimate: Option<&Bound<'_, PyAny>>,
        compensate_delay: Option<f64>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let inner = ClosedLoop::build(track, config, None, estimate, compensate_delay)?;
        Ok(PyClassInitializer::from(inner).add_subclass(TrackLoop))
    }
}

/// `highmpc.fly`: one native closed-loop episode (`run_track_episode` on the one-gate track) from `(quad, gate)` with the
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
    let controller = FlightController::single_gate(mpc.config(), settings)
        .map_err(|e| value_error(format!("config: {e}")))?;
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
    let nominal = highmpc::task::Perturbation::default();
    let start = (quad, vec![gate]);
    let ep: TrackEpisode =
        py.detach(|| run_track_episode(controller, hl.as_mut(), start, &sim, &nominal, 0));
    let steps: Vec<StepRecord> = ep.step_records().collect();
    let n = steps.len();
    let h = mpc.config().horizon;
    let d = PyDict::new(py);
    let col = |f: &dyn Fn(&StepRecord) -> f64| steps.iter().map(f).collect::<Vec<f64>>();
    let rows = |w: usize, f: &dyn Fn(&StepRecord) -> Vec<f64>| {
        to_numpy(py, &[n, w], steps.iter().flat_map(f).collect())
    };
    d.set_item("t", to_numpy(py, &[n], col(&|s| s.t))?)?;
    d.set_item("quad", rows(10, &|s| s.quad.iter().copied().collect())?)?;
    d.set_item("gate", rows(2, &|s| vec![s.gate[0], s.gate[1]])?)?;
    d.set_item("input", rows(4, &|s| s.input.iter().copied().collect())?)?;
    let t_tra = col(&|s| s.decision.traversal_time().unwrap_or(f64::NAN));
    d.set_item("t_tra", to_numpy(py, &[n], t_tra)?)?;
    let status: Vec<_> = steps.iter().map(|s| s.status.as_str()).collect();
    d.set_item("status", status)?;
    let iterations: Vec<_> = steps.iter().map(|s| s.iterations).collect();
    d.set_item("iterations", iterations)?;
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    d.set_item("solve_ms", to_numpy(py, &[n], col(&|s| ms(s.solve_time)))?)?;
    d.set_item(
        "policy_ms",
        to_numpy(py, &[n], col(&|s| ms(s.policy_time)))?,
    )?;
    if record_plans {
        let plans = steps.iter().flat_map(|s| flatten(&s.plan)).collect();
        d.set_item("plan", to_numpy(py, &[n, h + 1, 10], plans)?)?;
    }
    let final_gate = ep.final_gates().first().copied().unwrap_or(gate);
    let (fq, fg) = start_arrays(py, &ep.final_quad(), &final_gate)?;
    d.set_item("final_quad", fq)?;
    d.set_item("final_gate", fg)?;
    d.set_item("failures", ep.failures)?;
    d.set_item("passed", ep.all_passed())?;
    match &ep.crossing() {
        Some(c) => d.set_item("crossing", crossing_dict(py, 0, c)?)?,
        None => d.set_item("crossing", py.None())?,
    }
    Ok(d)
}
