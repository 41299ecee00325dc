//! `highmpc.Controller`: the plant-free controller of a track (measurements in, command out),
//! to drop into any simulator, and the `Command` it returns.

use crate::convert::{array_f64, config, finite_array, finite_f64, to_numpy, value_error};
use highmpc::experiments::eval::ControllerSpec;
use highmpc::learn::mlp::{MlpPolicy, SINGLE_TRACK};
use highmpc::task::estimation::EstimationSettings;
use highmpc::task::track::{
    CountdownPolicy, HeuristicPolicy, StandardPolicy, Track, TrackDecision, TrackPolicy,
    TrackSearchSettings,
};
use highmpc::task::{Command as LibCommand, FlightController, GateState};
use highmpc::task::{State, TeacherPolicy};
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use std::path::Path;

impl Controller {
    /// The measured time, quadrotor and gates of `act`, checked (errors name the argument).
    fn measurements(
        &self,
        t: &Bound<'_, PyAny>,
        quad: &Bound<'_, PyAny>,
        gates: &Bound<'_, PyAny>,
    ) -> PyResult<(f64, State, Vec<GateState>)> {
        Ok((
            finite_f64(t, "t")?,
            measured_quad(quad)?,
            gate_states(gates, self.track.gates.len())?,
        ))
    }
}

/// The estimators a controller runs: the configuration's `[estimation]` with `estimate` (parts
/// switched on) and `compensate_delay` (the known delay [s]) applied, as `--estimate` and
/// `--compensate-delay=S` apply them on the command line; a delay the configuration leaves
/// unset is its `perturbation.delay` (the world it describes), as in `highmpc eval`.
fn estimation_settings(
    cfg: &highmpc::config::Config,
    estimate: Option<&Bound<'_, PyAny>>,
    compensate_delay: Option<f64>,
) -> PyResult<EstimationSettings> {
    let mut e = cfg.estimation;
    for part in estimate_parts(estimate)? {
        match part.as_str() {
            "gate" => e.gate = true,
            "disturbance" => e.disturbance = true,
            other => {
                return Err(value_error(format!(
                    "estimate: {other:?} is not an estimator, expected \"gate\" or \"disturbance\""
                )))
            }
        }
    }
    if let Some(delay) = compensate_delay {
        if !(delay.is_finite() && delay >= 0.0) {
            return Err(value_error(format!(
                "compensate_delay: is {delay}, expected the known actuation delay in s, finite \
                 and >= 0"
            )));
        }
        e.compensate_delay = true;
        e.delay = Some(delay);
    }
    // The world's delay stands in for an unset one only where it is used.
    Ok(if e.compensate_delay {
        e.with_known_delay(cfg.perturbation.delay)
    } else {
        e
    })
}

/// `controller` with the estimators of `cfg`'s `[estimation]`, `estimate` and
/// `compensate_delay` switched on (see [`estimation_settings`]), in a loop of `period` \[s\]
/// when given; errors name the argument the value came from: `period`, `compensate_delay`, or
/// the configuration's `estimation.KEY`.
pub(crate) fn with_estimators(
    controller: FlightController,
    cfg: &highmpc::config::Config,
    period: Option<f64>,
    estimate: Option<&Bound<'_, PyAny>>,
    compensate_delay: Option<f64>,
) -> PyResult<FlightController> {
    let estimation = estimation_settings(cfg, estimate, compensate_delay)?;
    let controller = match period {
        Some(p) => controller.with_period(p),
        None => controller,
    };
    let from_argument = compensate_delay.is_some();
    controller.with_estimation(&estimation).map_err(|e| {
        let name = match e.path.as_str() {
            "period" => "period".to_string(),
            "delay" if from_argument => "compensate_delay".to_string(),
            p => format!("config: estimation.{p}"),
        };
        let what = if e.path == "period" {
            "is None, expected the control period in s (delay compensation counts the \
                 delay in periods)"
                .to_string()
        } else {
            format!("{e}")
        };
        value_error(format!("{name}: {what}"))
    })
}

/// `estimate` as a list of names: None, a string (one name, or names separated by commas) or
/// an iterable of strings.
fn estimate_parts(estimate: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<String>> {
    let Some(obj) = estimate.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    let expected = "expected a list of \"gate\" and/or \"disturbance\"";
    if obj.is_instance_of::<PyString>() {
        let s: String = obj.extract()?;
        return Ok(s.split(',').map(|p| p.trim().to_string()).collect());
    }
    let iter = obj.try_iter().map_err(|_| {
        value_error(format!(
            "estimate: {} is not a list, {expected}",
            obj.repr().map(|r| r.to_string()).unwrap_or_default()
        ))
    })?;
    iter.map(|item| {
        let item = item?;
        item.extract::<String>().map_err(|_| {
            value_error(format!(
                "estimate: {} is not a string, {expected}",
                item.repr().map(|r| r.to_string()).unwrap_or_default()
            ))
        })
    })
    .collect()
}

/// A gate estimate as a dict (see `Controller.gate_estimate`).
pub(crate) fn gate_estimate_dict<'py>(
    py: Python<'py>,
    g: &highmpc::task::estimation::GateEstimate,
    pendulum: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let [p0, p1] = g.parameters;
    let [s0, s1] = g.parameter_std();
    d.set_item("kind", if pendulum { "pendulum" } else { "slider" })?;
    d.set_item("time", g.time)?;
    d.set_item("state", vec![g.state[0], g.state[1]])?;
    d.set_item("state_std", g.state_std().to_vec())?;
    let (a, b) = if pendulum {
        ("length", "damping")
    } else {
        ("speed", "travel")
    };
    d.set_item(a, p0)?;
    d.set_item(b, p1)?;
    d.set_item(format!("{a}_std"), s0)?;
    d.set_item(format!("{b}_std"), s1)?;
    d.set_item("covariance", rows(&g.covariance))?;
    Ok(d)
}

/// A disturbance estimate as a dict (see `Controller.disturbance_estimate`).
pub(crate) fn disturbance_estimate_dict<'py>(
    py: Python<'py>,
    e: &highmpc::task::estimation::DisturbanceEstimate,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("time", e.time)?;
    d.set_item("thrust_scale", e.thrust_scale)?;
    d.set_item("wind", e.acceleration.to_vec())?;
    d.set_item("std", e.std().to_vec())?;
    d.set_item("covariance", rows(&e.covariance))?;
    Ok(d)
}

/// What the estimators switched on: `gate`, `disturbance`, `compensate_delay` and `delay`.
pub(crate) fn estimation_dict<'py>(
    py: Python<'py>,
    e: &EstimationSettings,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("gate", e.gate)?;
    d.set_item("disturbance", e.disturbance)?;
    d.set_item("compensate_delay", e.compensate_delay)?;
    d.set_item("delay", e.compensate_delay.then_some(e.delay).flatten())?;
    Ok(d)
}

/// A 4×4 covariance as a list of rows.
fn rows(m: &nalgebra::Matrix4<f64>) -> Vec<Vec<f64>> {
    (0..4)
        .map(|i| (0..4).map(|j| m[(i, j)]).collect())
        .collect()
}

/// The measured quadrotor `[p q v]` (10,), as measured: a quaternion a little off unit norm
/// (a plant's integration drifts) is the controller's to use, not to renormalise, so a state
/// read back from a loop commands what the loop did.
fn measured_quad(obj: &Bound<'_, PyAny>) -> PyResult<State> {
    let v = finite_array(obj, "quad", &[10])?;
    let quad = State::from_column_slice(&v);
    if quad.fixed_rows::<4>(3).norm() < 0.5 {
        return Err(value_error(format!(
            "quad: the quaternion (elements 3..7) has norm {}, expected a unit quaternion",
            quad.fixed_rows::<4>(3).norm()
        )));
    }
    Ok(quad)
}

/// The gates' measured states: `(K, 2)`, or `(2,)` for a one-gate track.
fn gate_states(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<GateState>> {
    let (shape, values) = array_f64(obj, "gates")?;
    if shape != [n, 2] && !(n == 1 && shape == [2]) {
        return Err(value_error(format!(
            "gates: has shape {shape:?}, expected ({n}, 2): one (θ, θ̇) or (s, ṡ) per gate of \
             the track"
        )));
    }
    Ok(values
        .chunks(2)
        .map(|g| GateState::new(g[0], g[1]))
        .collect())
}

/// The high-level policy a controller name and a policy file make.
fn make_policy(
    spec: ControllerSpec,
    policy: Option<&Bound<'_, PyAny>>,
    track: &Track,
    cfg: &highmpc::config::Config,
    search_every: usize,
) -> PyResult<Box<dyn TrackPolicy + Send + Sync>> {
    Ok(match spec {
        ControllerSpec::Standard => Box::new(StandardPolicy),
        ControllerSpec::Heuristic(speed) => Box::new(HeuristicPolicy { speed }),
        ControllerSpec::HeuristicTuned => {
            return Err(value_error(
                "controller: heuristic:tuned is tuned by thousands of flights: \
                 V = highmpc.tune_heuristic(config)[\"speed\"] (or `highmpc eval --controller \
                 heuristic:tuned --json`'s tuned_speed), then pass heuristic:V",
            ))
        }
        ControllerSpec::Countdown(t) => {
            if track.gates.len() != 1 {
                return Err(value_error(format!(
                    "controller: countdown:{t} flies a one-gate track; track {} has {} gates",
                    track.name,
                    track.gates.len()
                )));
            }
            Box::new(CountdownPolicy { times: vec![t] })
        }
        ControllerSpec::HighSearch => Box::new(
            TeacherPolicy::new(cfg.teacher_settings().for_track(&cfg.solver))
                .with_multi_start(TrackSearchSettings::default(), search_every),
        ),
        ControllerSpec::HighMlp => {
            let Some(obj) = policy else {
                return Err(value_error(
                    "policy: controller high-mlp needs a policy (a file of `highmpc train`, or \
                     a highmpc.Policy)",
                ));
            };
            if let Ok(p) = obj.cast::<crate::policy::Policy>() {
                return single_gate_mlp(p.get().inner.clone(), track);
            }
            let py = obj.py();
            let path: String = py
                .import("os")?
                .call_method1("fspath", (obj,))
                .and_then(|p| p.extract())
                .map_err(|_| value_error("policy: expected a path or a highmpc.Policy"))?;
            let path = Path::new(&path);
            // One file format: a single-gate policy (m = 1, no track named) flies a one-gate
            // track, any other the track it was trained for.
            let mlp = MlpPolicy::load(path).map_err(|e| value_error(format!("policy: {e}")))?;
            if mlp.track() == SINGLE_TRACK && mlp.outputs() == 1 {
                return single_gate_mlp(mlp, track);
            }
            if mlp.track() != track.name || mlp.outputs() != track.gates_ahead {
                return Err(value_error(format!(
                    "policy: {} was trained for track {} with {} gates ahead, not {} with {}",
                    path.display(),
                    mlp.track(),
                    mlp.outputs(),
                    track.name,
                    track.gates_ahead
                )));
            }
            Box::new(mlp)
        }
    })
}

/// The single-gate network (9 → 1) flies a one-gate track only.
fn single_gate_mlp(mlp: MlpPolicy, track: &Track) -> PyResult<Box<dyn TrackPolicy + Send + Sync>> {
    if track.gates.len() != 1 {
        return Err(value_error(format!(
            "policy: a single-gate policy flies a one-gate track; track {} has {} gates (use the \
             JSON of `highmpc train --track`)",
            track.name,
            track.gates.len()
        )));
    }
    Ok(Box::new(mlp))
}

/// What the controller commands for the next control period.
#[pyclass(module = "highmpc._highmpc", name = "Command", frozen)]
pub struct Command {
    inner: LibCommand,
}

#[pymethods]
impl Command {
    /// Mass-normalised collective thrust c [m/s²].
    #[getter]
    fn thrust(&self) -> f64 {
        self.inner.thrust()
    }

    /// Body rates (3,) [rad/s].
    #[getter]
    fn body_rates<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[3], self.inner.body_rates().to_vec())
    }

    /// The MPC input (4,) `[c, ωx, ωy, ωz]`.
    #[getter]
    fn input<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, &[4], self.inner.input.iter().copied().collect())
    }

    /// The collective thrust in newtons for a vehicle of `mass` kg.
    fn collective_thrust(&self, mass: f64) -> f64 {
        self.inner.collective_thrust(mass)
    }

    /// The traversal times [s from now] of the gates ahead the MPC was solved with, or None
    /// for standard MPC.
    #[getter]
    fn decision(&self) -> Option<Vec<f64>> {
        match self.inner.decision {
            TrackDecision::Standard => None,
            d => Some(d.traversal_times().to_vec()),
        }
    }

    /// The weight's spread α the decision set (the teacher with `search_alpha`, or
    /// `act_with(alpha=...)`), or None when the MPC weighed with its own.
    #[getter]
    fn alpha(&self) -> Option<f64> {
        self.inner.decision.alpha()
    }

    /// How the solve ended: `converged`, `acceptable`, `max_iterations`, ...
    #[getter]
    fn status(&self) -> &'static str {
        self.inner.status.as_str()
    }

    /// Whether the solve succeeded (else the input is the last good plan's or the hover).
    #[getter]
    fn success(&self) -> bool {
        self.inner.status.is_success()
    }

    /// Where the input came from: `solution`, `previous_plan` or `safe_input`.
    #[getter]
    fn source(&self) -> &'static str {
        match self.inner.source {
            highmpc::control::InputSource::Solution => "solution",
            highmpc::control::InputSource::PreviousPlan => "previous_plan",
            highmpc::control::InputSource::SafeInput => "safe_input",
        }
    }

    /// Newton iterations of the solve (retries included).
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.iterations
    }

    /// Wall time of the solve [ms].
    #[getter]
    fn solve_ms(&self) -> f64 {
        self.inner.solve_time.as_secs_f64() * 1e3
    }

    /// Wall time of the high-level policy's decision [ms].
    #[getter]
    fn policy_ms(&self) -> f64 {
        self.inner.policy_time.as_secs_f64() * 1e3
    }

    /// The first gate not yet crossed when the decision was made.
    #[getter]
    fn next_gate(&self) -> usize {
        self.inner.next_gate
    }

    fn __repr__(&self) -> String {
        format!(
            "Command(thrust={:.4}, body_rates={:?}, decision={:?}, status={})",
            self.inner.thrust(),
            self.inner.body_rates(),
            self.decision(),
            self.status()
        )
    }
}

/// The MPC of a track in closed loop, without a plant: call `act(t, quad, gates)` at every
/// control step of your own simulator with what it measures; apply the command's thrust and
/// body rates until the next call.
#[pyclass(module = "highmpc._highmpc", name = "Controller")]
pub struct Controller {
    inner: FlightController,
    policy: Box<dyn TrackPolicy + Send + Sync>,
    /// The arguments the policy was made from, to make it afresh on `reset`.
    spec: ControllerSpec,
    policy_arg: Option<Py<PyAny>>,
    track: Track,
    config: highmpc::config::Config,
    search_every: usize,
}

#[pymethods]
impl Controller {
    /// `Controller(controller=None, policy=None, track="single", config=None, period=None,
    /// search_every=5)`: `controller` is `high-mlp` (the default with a policy), `standard`
    /// (the default without), `heuristic[:V]`, `countdown:T` (one-gate tracks) or
    /// `high-search`; `policy` a file of `highmpc train` (`.safetensors`, single gate) or of
    /// `train --track` (`.json`), or a `highmpc.Policy`; `track` a built-in track (`single`,
    /// `mg2`) or a track file; `period` the control period of a regular loop [s] (steps that
    /// far apart shift the plan by exactly it; any spacing works); `estimate` the online
    /// estimators to switch on (`["gate"]`, `["disturbance"]` or both: each gate's state and
    /// parameters, the thrust scale and the wind), `compensate_delay` the known actuation delay
    /// [s] to plan over (needs `period`; a whole number of periods). Unset, the `config`'s
    /// `[estimation]` table decides (all off by default: the controller as without them).
    #[new]
    #[pyo3(signature = (controller = None, policy = None, track = "single", config = None, period = None, search_every = 5, estimate = None, compensate_delay = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        controller: Option<&str>,
        policy: Option<&Bound<'_, PyAny>>,
        track: &str,
        config: Option<&Bound<'_, PyAny>>,
        period: Option<f64>,
        search_every: usize,
        estimate: Option<&Bound<'_, PyAny>>,
        compensate_delay: Option<f64>,
    ) -> PyResult<Self> {
        let cfg = self::config(config)?;
        let track = Track::resolve(track).map_err(|e| value_error(format!("track: {e}")))?;
        let spec: ControllerSpec = match controller {
            Some(name) => name
                .parse()
                .map_err(|e| value_error(format!("controller: {e}")))?,
            None if policy.is_some() => ControllerSpec::HighMlp,
            None => ControllerSpec::Standard,
        };
        spec.validate(cfg.scenario.mpc.max_traversal_time())
            .map_err(|e| value_error(format!("controller: {e}")))?;
        if search_every == 0 {
            return Err(value_error("search_every: is 0, expected an integer >= 1"));
        }
        if let Some(p) = period {
            if !(p.is_finite() && p > 0.0) {
                return Err(value_error(format!(
                    "period: is {p}, expected a control period in seconds, finite and > 0"
                )));
            }
        }
        let built = make_policy(spec, policy, &track, &cfg, search_every)?;
        let inner = FlightController::for_track(&cfg.scenario.mpc, &track, cfg.solver.clone())
            .map_err(|e| value_error(format!("config: {e}")))?;
        let inner = with_estimators(inner, &cfg, period, estimate, compensate_delay)?;
        Ok(Self {
            inner,
            policy: built,
            spec,
            policy_arg: policy.map(|p| p.clone().unbind()),
            track,
            config: cfg,
            search_every,
        })
    }

    /// Forgets the plan, the gates behind and the policy's state: the next `act` starts a new
    /// flight.
    fn reset(&mut self, py: Python<'_>) -> PyResult<()> {
        self.inner.reset();
        let arg = self.policy_arg.as_ref().map(|p| p.bind(py).clone());
        self.policy = make_policy(
            self.spec,
            arg.as_ref(),
            &self.track,
            &self.config,
            self.search_every,
        )?;
        Ok(())
    }

    /// One control step at time `t` [s] from the measured quadrotor `quad` (10,) `[p q v]`
    /// (world frame, z up; used as measured) and gate states `gates` (K, 2): the
    /// policy decides, the MPC is solved warm, and the command is returned.
    fn act(
        &mut self,
        py: Python<'_>,
        t: &Bound<'_, PyAny>,
        quad: &Bound<'_, PyAny>,
        gates: &Bound<'_, PyAny>,
    ) -> PyResult<Command> {
        let (t, quad, gates) = self.measurements(t, quad, gates)?;
        let (inner, policy) = (&mut self.inner, &mut self.policy);
        let command = py
            .detach(|| inner.act(t, &quad, &gates, policy.as_mut()))
            .map_err(|e| value_error(e.to_string()))?;
        Ok(Command { inner: command })
    }

    /// `act` with the decision given: `traversal_times` (m,) [s from now] of the gates ahead,
    /// or None for standard MPC; `alpha`, the weight's spread for this step (finite, > 0; None:
    /// the MPC's own), only with `traversal_times`.
    #[pyo3(signature = (t, quad, gates, traversal_times = None, alpha = None))]
    fn act_with(
        &mut self,
        py: Python<'_>,
        t: &Bound<'_, PyAny>,
        quad: &Bound<'_, PyAny>,
        gates: &Bound<'_, PyAny>,
        traversal_times: Option<&Bound<'_, PyAny>>,
        alpha: Option<f64>,
    ) -> PyResult<Command> {
        let (t, quad, gates) = self.measurements(t, quad, gates)?;
        if let Some(a) = alpha.filter(|a| !(a.is_finite() && *a > 0.0)) {
            return Err(value_error(format!(
                "alpha: {a}, expected a finite number > 0"
            )));
        }
        let decision = match traversal_times.filter(|o| !o.is_none()) {
            None if alpha.is_some() => {
                return Err(value_error(
                    "alpha: given without traversal_times, expected both (standard MPC has no \
                     weight bump to spread)",
                ))
            }
            None => TrackDecision::Standard,
            Some(obj) => {
                let (_, times) = array_f64(obj, "traversal_times")?;
                let t_max = self.inner.mpc().config().max_traversal_time();
                if let Some(v) = times.iter().find(|v| !(0.0..=t_max).contains(*v)) {
                    return Err(value_error(format!(
                        "traversal_times: contains {v}, expected every time in [0, {t_max}] s"
                    )));
                }
                match alpha {
                    Some(a) => TrackDecision::high(&times).with_alpha(a),
                    None => TrackDecision::high(&times),
                }
            }
        };
        let inner = &mut self.inner;
        let command = py
            .detach(|| inner.act_with(t, &quad, &gates, decision))
            .map_err(|e| value_error(e.to_string()))?;
        Ok(Command { inner: command })
    }

    /// The first gate not yet crossed (the number of gates once all are).
    #[getter]
    fn next_gate(&self) -> usize {
        self.inner.next_gate()
    }

    /// Gates of the track.
    #[getter]
    fn n_gates(&self) -> usize {
        self.track.gates.len()
    }

    /// The track's name.
    #[getter]
    fn track(&self) -> String {
        self.track.name.clone()
    }

    /// The controller's name (`high-mlp`, `standard`, ...).
    #[getter]
    fn controller(&self) -> String {
        self.spec.name()
    }

    /// The MPC's node spacing [s].
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.mpc().config().dt
    }

    /// The plan of the last step: states (H+1, 10).
    #[getter]
    fn plan<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let states = self.inner.solver().states();
        to_numpy(py, &[states.len(), 10], crate::convert::flatten(states))
    }

    /// Counts since the last reset: `steps`, `failures`, `cold_retries`, `recovered`,
    /// `iterations`.
    fn stats(&self) -> std::collections::BTreeMap<&'static str, usize> {
        let s = self.inner.stats();
        [
            ("steps", s.steps),
            ("failures", s.failures),
            ("cold_retries", s.cold_retries),
            ("recovered", s.recovered),
            ("iterations", s.iterations),
        ]
        .into_iter()
        .collect()
    }

    /// What the estimators switched on: `gate`, `disturbance`, `compensate_delay` (bools) and
    /// `delay` (the known delay [s] the compensation assumes, or None).
    #[getter]
    fn estimation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        estimation_dict(py, &self.inner.estimation())
    }

    /// Gate `i`'s latest estimate (gate estimation on, after the first step), else None: a
    /// dict of `kind` (`pendulum` or `slider`), `time` [s], `state` `[θ, θ̇]` or `[s, ṡ]` and
    /// `state_std`, and the parameters with their standard deviations: `length` [m] and
    /// `damping` [kg/s] (`length_std`, `damping_std`) for a pendulum, `speed` [m/s] and
    /// `travel` [m] (`speed_std`, `travel_std`) for a slider.
    fn gate_estimate<'py>(
        &self,
        py: Python<'py>,
        i: usize,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let n = self.track.gates.len();
        if i >= n {
            return Err(value_error(format!(
                "i: is {i}, expected a gate index in 0..{n} (track {} has {n} gates)",
                self.track.name
            )));
        }
        let Some(g) = self.inner.gate_estimate(i) else {
            return Ok(None);
        };
        let pendulum = matches!(
            self.track.gates[i],
            highmpc::task::track::TrackGate::Pendulum { .. }
        );
        gate_estimate_dict(py, g, pendulum).map(Some)
    }

    /// The latest disturbance estimate (disturbance estimation on, after the first step),
    /// else None: a dict of `time` [s], `thrust_scale`, `wind` (3,) (the external
    /// acceleration [m/s²]) and `std` (4,) (the standard deviations of the thrust scale and
    /// the three wind components).
    fn disturbance_estimate<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.inner
            .disturbance_estimate()
            .map(|e| disturbance_estimate_dict(py, e))
            .transpose()
    }
}

/// `highmpc.tune_heuristic(config=None, grid=None, starts=100, seed=0, jobs=None,
/// track=None)`: the tuned rule (`heuristic:tuned`): the speed `V` of `t_tra = distance / V`
/// that passes most often on `starts` tuning starts of their own seed stream (never an
/// evaluation's), flown in the configuration's world (its `[perturbation]` and
/// `[estimation]`); ties go to the smaller median miss, then the smaller `V`. `grid` is the
/// candidate speeds [m/s] (default 1–8 in steps of 0.25). With `track` (a built-in name or a
/// track file; default: the configuration's `[track]`; `"single"` is the single gate), one `V`
/// for the track by its
/// all-gates pass rate (`t_i` = the path length to gate `i` over `V`), as `eval --track
/// --controller heuristic:tuned` tunes it. Returns a
/// dict: `speed`, `pass_rate`, `grid`, `passes`, `median_miss_m`, `starts`, `seed`, `stream`;
/// pass `controller=f"heuristic:{speed}"` to a `Controller`. Runs with the GIL released.
#[pyfunction]
#[pyo3(signature = (config = None, grid = None, starts = 100, seed = 0, jobs = None, track = None))]
pub fn tune_heuristic<'py>(
    py: Python<'py>,
    config: Option<&Bound<'_, PyAny>>,
    grid: Option<Vec<f64>>,
    starts: usize,
    seed: u64,
    jobs: Option<usize>,
    track: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    use highmpc::experiments::tuning::{tune, TuningSettings};
    let cfg = self::config(config)?;
    let defaults = TuningSettings::default();
    let tuning = TuningSettings {
        grid: grid.unwrap_or(defaults.grid),
        starts,
        seed,
    };
    // "single" is the single gate itself, as `--track single` is on the command line.
    let track = match track {
        Some(highmpc::learn::SINGLE_TRACK) => None,
        Some(t) => Some(Track::resolve(t).map_err(|e| value_error(format!("track: {e}")))?),
        None => cfg.track.clone(),
    };
    let r = py
        .detach(|| tune(&cfg, track.as_ref(), &tuning, jobs))
        .map_err(|e| value_error(e.to_string()))?;
    let d = PyDict::new(py);
    d.set_item("speed", r.speed)?;
    d.set_item("pass_rate", r.pass_rate)?;
    d.set_item("grid", r.grid)?;
    d.set_item("passes", r.passes)?;
    d.set_item("median_miss_m", r.median_miss_m)?;
    d.set_item("starts", r.starts)?;
    d.set_item("seed", r.seed)?;
    d.set_item("stream", r.stream)?;
    Ok(d)
}

/// `highmpc.difficulty(axes=None, config=None, track=None, controllers=None, episodes=50,
/// seed=0, policy=None, tuning_grid="1:8:0.5", tuning_starts=20, search_every=5, jobs=None)`:
/// the map of `highmpc difficulty` — each axis `KEY=V1,V2,…` (a configuration key under
/// `scenario.` or `perturbation.`, on a track also `track.gate[I].KEY` or `track.gate[*].KEY`;
/// none: the task's default axes) swept alone around the configuration, every controller (by
/// name; none: high-search, standard, heuristic:tuned and, with `policy`, high-mlp) flying the
/// same `episodes` starts of `seed` in every cell, the tuned rule tuned again per cell. `track`
/// (a built-in name or a track file; default: the configuration's `[track]`) maps a track.
/// Returns what `difficulty.json` holds, as a dict; writes nothing. Runs with the GIL released.
#[pyfunction]
#[pyo3(signature = (axes = None, config = None, track = None, controllers = None, episodes = 50,
    seed = 0, policy = None, tuning_grid = "1:8:0.5", tuning_starts = 20, search_every = 5,
    jobs = None))]
#[allow(clippy::too_many_arguments)]
pub fn difficulty<'py>(
    py: Python<'py>,
    axes: Option<Vec<String>>,
    config: Option<&Bound<'_, PyAny>>,
    track: Option<&str>,
    controllers: Option<Vec<String>>,
    episodes: usize,
    seed: u64,
    policy: Option<std::path::PathBuf>,
    tuning_grid: &str,
    tuning_starts: usize,
    search_every: usize,
    jobs: Option<usize>,
) -> PyResult<Bound<'py, PyAny>> {
    use highmpc::experiments::difficulty::{map_difficulty, SweepText};
    let mut cfg = self::config(config)?;
    if let Some(t) = track {
        cfg.track = Some(Track::resolve(t).map_err(|e| value_error(format!("track: {e}")))?);
    }
    let policy_path = policy.clone();
    let policy = policy
        .as_deref()
        .map(|p| match cfg.track {
            Some(_) => MlpPolicy::load(p),
            None => MlpPolicy::load_single_gate(p),
        })
        .transpose()
        .map_err(|e| match e {
            highmpc::learn::LearnError::Io { .. } => {
                pyo3::exceptions::PyOSError::new_err(format!("policy: {e}"))
            }
            e => value_error(format!("policy: {e}")),
        })?;
    let (axes, controllers) = (axes.unwrap_or_default(), controllers.unwrap_or_default());
    let text = SweepText {
        axes: &axes,
        controllers: &controllers,
        with_policy: policy.is_some(),
        grid: tuning_grid,
        tuning_starts,
    };
    let mut sweep = text
        .sweep(&cfg, episodes, seed)
        .map_err(|e| value_error(e.to_string()))?;
    sweep.jobs = jobs;
    sweep.search_every = search_every;
    sweep.policy_label = policy_path.map(|p| p.display().to_string());
    let silent = highmpc::experiments::Silent;
    let result = py
        .detach(|| map_difficulty(&cfg, &sweep, policy.as_ref(), None, &silent))
        .map_err(|e| value_error(e.to_string()))?;
    let text = serde_json::to_string(&result).map_err(|e| value_error(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}
