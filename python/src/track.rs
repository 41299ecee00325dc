//! A track of gates stepped from Python: `highmpc.TrackLoop`, the engine of the Gymnasium
//! environment `highmpc/GateTrack-v0` (one traversal time per gate ahead as the action).

use crate::convert::{array_f64, config, plant_state, to_numpy, value_error};
use highmpc::config::Config;
use highmpc::learn::track::track_observation;
use highmpc::task::track::{GateCrossing, Track, TrackDecision, TrackLoop as LibTrackLoop};
use highmpc::task::{Crossing, FlightController, GateState, SimConfig, State, StepReward};
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A track of gates in closed loop: at each control step the warm-started track MPC is solved
/// with a traversal time per gate ahead (or as standard MPC), its first input is applied to the
/// RK4-simulated quadrotor for one step, every gate moves on, and the crossing of the next
/// gate's plane is detected (that gate is then dropped from the MPC). A failed solve falls back
/// to the last good plan, as `highmpc eval --track` does.
#[pyclass(module = "highmpc._highmpc", name = "TrackLoop")]
pub struct TrackLoop {
    config: Config,
    track: Track,
    sim: SimConfig,
    /// The controller every episode starts from (the loop resets its copy).
    controller: FlightController,
    closed_loop: LibTrackLoop,
    started: bool,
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

fn gate_states(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<GateState>> {
    let (shape, values) = array_f64(obj, "gates")?;
    if shape != [n, 2] && !(n == 1 && shape == [2]) {
        return Err(value_error(format!(
            "gates: has shape {shape:?}, expected ({n}, 2): one (s, s_dot) per gate of the track"
        )));
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(value_error("gates: every entry must be finite"));
    }
    Ok(values
        .chunks(2)
        .map(|g| GateState::new(g[0], g[1]))
        .collect())
}

impl TrackLoop {
    fn observation_vec(&self) -> Vec<f64> {
        track_observation(
            &self.track.gates,
            self.closed_loop.gates(),
            self.closed_loop.next_gate(),
            self.track.gates_ahead,
            &self.track.goal,
            &self.closed_loop.quad(),
        )
    }

    fn gates_array(&self) -> Vec<f64> {
        self.closed_loop
            .gates()
            .iter()
            .flat_map(|g| [g[0], g[1]])
            .collect()
    }

    fn positions(&self) -> Vec<f64> {
        self.track
            .gates
            .iter()
            .zip(self.closed_loop.gates())
            .flat_map(|(g, s)| {
                let p = g.position(s);
                [p[0], p[1], p[2]]
            })
            .collect()
    }

    /// Distance from the quadrotor to the next gate's centre (to the goal when all are
    /// crossed) \[m\].
    fn distance(&self) -> f64 {
        let q = self.closed_loop.quad();
        let next = self.closed_loop.next_gate();
        let target = match self.track.gates.get(next) {
            Some(g) => {
                let p = g.position(&self.closed_loop.gates()[next]);
                [p[0], p[1], p[2]]
            }
            None => self.track.goal,
        };
        (0..3)
            .map(|i| (q[i] - target[i]).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

#[pymethods]
impl TrackLoop {
    /// `TrackLoop(track="mg2", config=None, estimate=None, compensate_delay=None)`: a built-in
    /// track (`mg2`, `single`) or the path of a track file (`highmpc track` prints one), with
    /// the configuration's `[simulation]`, `[solver]`, `[perturbation]` and `[estimation]`
    /// tables; `estimate` and `compensate_delay` switch estimators on as in `Controller`. The
    /// episode lasts the track's `duration`. Call `reset` before `step`.
    #[new]
    #[pyo3(signature = (track = "mg2", config = None, estimate = None, compensate_delay = None))]
    fn new(
        track: &str,
        config: Option<&Bound<'_, PyAny>>,
        estimate: Option<&Bound<'_, PyAny>>,
        compensate_delay: Option<f64>,
    ) -> PyResult<Self> {
        let cfg = self::config(config)?;
        let track = Track::resolve(track).map_err(|e| value_error(format!("track: {e}")))?;
        let controller = FlightController::for_track(&cfg.scenario.mpc, &track, cfg.solver.clone())
            .map_err(|e| value_error(format!("track: {e}")))?;
        let sim = highmpc::experiments::track::track_sim(&cfg, &track);
        let controller = crate::controller::with_estimators(
            controller,
            &cfg,
            Some(sim.step),
            estimate,
            compensate_delay,
        )?;
        let n = track.gates.len();
        Ok(Self {
            closed_loop: LibTrackLoop::new(
                controller.clone(),
                (State::zeros(), vec![GateState::zeros(); n]),
                sim.clone(),
            ),
            controller,
            config: cfg,
            track,
            sim,
            started: false,
        })
    }

    /// A random start `(quad (10,), gates (K, 2))` of the track (the configuration's start
    /// distribution for the quadrotor, each gate's own ranges), from a ChaCha8 generator
    /// seeded with `seed`.
    fn random_start<'py>(
        &self,
        py: Python<'py>,
        seed: u64,
    ) -> PyResult<crate::mpc::ArrayPair<'py>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (q, g) = self
            .track
            .sample_start(&self.config.scenario.start, &mut rng);
        Ok((
            to_numpy(py, &[10], q.iter().copied().collect())?,
            to_numpy(
                py,
                &[g.len(), 2],
                g.iter().flat_map(|s| [s[0], s[1]]).collect(),
            )?,
        ))
    }

    /// Starts an episode at `quad` (10,) (the quaternion is normalised) and `gates` (K, 2), in
    /// the configuration's `[perturbation]` world with the draws of `perturbation_seed` (as
    /// `ClosedLoop.reset`).
    #[pyo3(signature = (quad, gates, perturbation_seed = 0))]
    fn reset(
        &mut self,
        quad: &Bound<'_, PyAny>,
        gates: &Bound<'_, PyAny>,
        perturbation_seed: u64,
    ) -> PyResult<()> {
        let start = (
            plant_state(quad)?,
            gate_states(gates, self.track.gates.len())?,
        );
        self.closed_loop = LibTrackLoop::new(self.controller.clone(), start, self.sim.clone())
            .perturbed(&self.config.perturbation, perturbation_seed);
        self.started = true;
        Ok(())
    }

    /// One control step with `traversal_times` (m,) — seconds from now to each gate ahead, in
    /// [0, 2T]; entries beyond the gates left are ignored — or `None` for standard MPC (the next
    /// gate tracked with weight 1). Returns a dict: `t`, `input` (4,), `status`, `success`,
    /// `iterations`, `solve_ms`, `crossing` (`{"gate", "time", "passed", "miss", "across",
    /// "along"}` at the step that crosses the next gate's plane, else None), and after the step
    /// `quad` (10,), `gates` (K, 2), `gate_positions` (K, 3), `next_gate`, `distance` (to the
    /// next gate's centre, or the goal), `observation` (9·m,), `reward` (the environment's step reward), `failures`
    /// (so far).
    #[pyo3(signature = (traversal_times = None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        traversal_times: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        if !self.started {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(
                "TrackLoop.step called before reset",
            ));
        }
        let m = self.track.gates_ahead;
        let decision = match traversal_times.filter(|t| !t.is_none()) {
            None => TrackDecision::Standard,
            Some(obj) => {
                let (shape, times) = array_f64(obj, "traversal_times")?;
                if times.len() != m || shape.len() > 1 {
                    return Err(value_error(format!(
                        "traversal_times: has shape {shape:?}, expected ({m},): one time per gate \
                         ahead"
                    )));
                }
                let t_max = self.controller.mpc().config().max_traversal_time();
                if let Some(t) = times.iter().find(|t| !(0.0..=t_max).contains(*t)) {
                    return Err(value_error(format!(
                        "traversal_times: contains {t}, expected every time in [0, {t_max}] s"
                    )));
                }
                let left = self.track.gates.len()
                    - self.closed_loop.next_gate().min(self.track.gates.len());
                TrackDecision::high(&times[..left.min(m)])
            }
        };
        let next_before = self.closed_loop.next_gate();
        let t = self.closed_loop.time();
        let lp = &mut self.closed_loop;
        let command = py.detach(|| lp.step(&decision));
        let (input, status) = (command.input, command.status);
        let (iterations, solve_time) = (command.iterations, command.solve_time);
        let d = PyDict::new(py);
        d.set_item("t", t)?;
        d.set_item(
            "input",
            to_numpy(py, &[4], input.iter().copied().collect())?,
        )?;
        d.set_item("status", status.as_str())?;
        d.set_item("success", status.is_success())?;
        d.set_item("iterations", iterations)?;
        d.set_item("solve_ms", solve_time.as_secs_f64() * 1e3)?;
        let crossed: Option<&GateCrossing> = (self.closed_loop.next_gate() > next_before)
            .then(|| &self.closed_loop.crossings()[next_before]);
        match crossed {
            Some(Some(c)) => d.set_item("crossing", crossing_dict(py, next_before, c)?)?,
            _ => d.set_item("crossing", py.None())?,
        }
        let q = self.closed_loop.quad();
        let k = self.track.gates.len();
        d.set_item("quad", to_numpy(py, &[10], q.iter().copied().collect())?)?;
        d.set_item("gates", to_numpy(py, &[k, 2], self.gates_array())?)?;
        d.set_item("gate_positions", to_numpy(py, &[k, 3], self.positions())?)?;
        d.set_item("next_gate", self.closed_loop.next_gate())?;
        d.set_item("distance", self.distance())?;
        let crossing = crossed.and_then(|c| c.as_ref());
        let gate_ahead = next_before < k;
        let step = self.sim.step;
        let reward = StepReward::default().of_step(crossing, self.distance(), step, gate_ahead);
        d.set_item("reward", reward)?;
        let o = self.observation_vec();
        d.set_item("observation", to_numpy(py, &[o.len()], o)?)?;
        d.set_item("failures", self.closed_loop.control_stats().failures)?;
        Ok(d)
    }

    /// The observation (9·m,): for each of the m gates ahead the 9-D `s_quad − s_gate`
    /// (position, ZYX Euler angles, velocity); a gate past the last is the goal at rest.
    fn observation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let o = self.observation_vec();
        to_numpy(py, &[o.len()], o)
    }

    /// The quadrotor's state (10,).
    #[getter]
    fn quad<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[10], self.closed_loop.quad().iter().copied().collect())
    }

    /// Every gate's state (K, 2).
    #[getter]
    fn gates<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[self.track.gates.len(), 2], self.gates_array())
    }

    /// Every gate's centre (K, 3) \[m\].
    #[getter]
    fn gate_positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[self.track.gates.len(), 3], self.positions())
    }

    /// Each gate's crossing so far (a dict, or None where its plane was not reached).
    #[getter]
    fn crossings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let items = self
            .closed_loop
            .crossings()
            .iter()
            .enumerate()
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
    #[getter]
    fn n_gates(&self) -> usize {
        self.track.gates.len()
    }

    /// Gates ahead the MPC weighs and the action holds (m).
    #[getter]
    fn gates_ahead(&self) -> usize {
        self.track.gates_ahead
    }

    /// The track's name.
    #[getter]
    fn name(&self) -> String {
        self.track.name.clone()
    }

    /// The goal (3,) \[m\].
    #[getter]
    fn goal<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[3], self.track.goal.to_vec())
    }

    /// Time of the next step \[s\].
    #[getter]
    fn t(&self) -> f64 {
        self.closed_loop.time()
    }

    /// Steps of an episode (the track's duration over the control step).
    #[getter]
    fn max_steps(&self) -> usize {
        self.sim.steps
    }

    /// The control step \[s\].
    #[getter]
    fn step_size(&self) -> f64 {
        self.sim.step
    }

    /// The longest traversal time `2T` \[s\].
    #[getter]
    fn max_traversal_time(&self) -> f64 {
        self.controller.mpc().config().max_traversal_time()
    }

    /// Failed solves so far (each fell back to the last good plan).
    #[getter]
    fn failures(&self) -> usize {
        self.closed_loop.control_stats().failures
    }
}
