//! `highmpc.Mpc`: the gate MPC with its solver, one solve, a warm-started closed loop and
//! batches of solves over traversal times.

use crate::convert::{
    check_t_tra, config, flatten, gate_state, mode, quad_state, to_numpy, value_error, with_threads,
};
use highmpc::config::Config;
use highmpc::solver::{SolveReport, Solver, SolverSettings, Start};
use highmpc::task::{GateState, Mode, SensitivityName, State, TrackDecision, TrackMpc};
use numpy::{PyArray1, PyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// The gate MPC: the problem, its solver and the solver's current iterate (the warm start of
/// the next `solve(..., warm=True)`).
#[pyclass(module = "highmpc._highmpc", name = "Mpc")]
pub struct Mpc {
    pub(crate) config: Config,
    pub(crate) mpc: TrackMpc,
    pub(crate) settings: SolverSettings,
    solver: Solver<10, 4>,
}

/// Builds the MPC and its solver settings from a configuration.
pub(crate) fn build(config: &Config) -> PyResult<(TrackMpc, SolverSettings)> {
    let mpc = TrackMpc::single_gate(&config.scenario.mpc.clone())
        .map_err(|e| value_error(format!("config: {e}")))?;
    let settings = config.solver.clone();
    settings
        .validate()
        .map_err(|e| value_error(format!("config: {e}")))?;
    Ok((mpc, settings))
}

/// The decision of `mode` at `t_tra` (validated against `[0, 2T]`; not needed for standard).
pub(crate) fn checked_decision(
    mpc: &TrackMpc,
    mode: Mode,
    t_tra: Option<f64>,
) -> PyResult<TrackDecision> {
    let t_max = mpc.config().max_traversal_time();
    match (mode, t_tra) {
        (Mode::High, None) => Err(value_error(
            "t_tra: required for mode \"high\" (seconds in [0, 2T])",
        )),
        (_, Some(t)) => {
            check_t_tra(t, t_max, "t_tra")?;
            Ok(TrackDecision::of_mode(mode, t))
        }
        (Mode::Standard, None) => Ok(TrackDecision::Standard),
    }
}

/// The result of one solve.
#[pyclass(module = "highmpc._highmpc", name = "Solution", frozen, get_all)]
pub struct Solution {
    /// How the solve ended: "converged", "acceptable", "max_iterations", "time_limit",
    /// "line_search_failed", "regularization_failed" or "non_finite".
    status: String,
    /// Converged or acceptable: the plan can be used.
    success: bool,
    /// The objective J at the returned iterate.
    objective: f64,
    /// Newton iterations.
    iterations: usize,
    /// Wall time of the solve in milliseconds (the solver's own clock).
    solve_ms: f64,
    /// The scaled KKT error at the returned iterate.
    kkt_error: f64,
    /// The first input `[c ωx ωy ωz]`, shape (4,).
    u0: Py<PyArrayDyn<f64>>,
    /// The planned states, shape (H+1, 10).
    x: Py<PyArrayDyn<f64>>,
    /// The planned inputs, shape (H, 4).
    u: Py<PyArrayDyn<f64>>,
    /// The predicted gate states (θ, θ̇) at the nodes, shape (H+1, 2).
    gate: Py<PyArrayDyn<f64>>,
    /// The predicted gate centre positions at the nodes, shape (H+1, 3).
    gate_position: Py<PyArrayDyn<f64>>,
    /// The sensitivities asked for (`solve(..., sensitivities=[...])`), else None: a dict
    /// name -> {"objective", "u0", "x", "u"} (a vector parameter adds a last axis, one entry per
    /// component).
    sensitivity: Py<PyAny>,
}

#[pymethods]
impl Solution {
    fn __repr__(&self) -> String {
        format!(
            "Solution(status={:?}, objective={}, iterations={}, solve_ms={:.3})",
            self.status, self.objective, self.iterations, self.solve_ms
        )
    }
}

/// The first gate's states and centre positions predicted at the nodes by the last problem,
/// flattened.
pub(crate) fn gate_arrays(mpc: &TrackMpc) -> (Vec<f64>, Vec<f64>) {
    let gate = &mpc.track().gates[0];
    let g = mpc.prediction(0).unwrap_or(&[]);
    let states = g.iter().flat_map(|s| [s[0], s[1]]).collect();
    let pos = g
        .iter()
        .flat_map(|s| gate.position(s).iter().copied().collect::<Vec<_>>())
        .collect();
    (states, pos)
}

/// The derivatives of the solution in `solver` with respect to the groups `names`, as the
/// dict of [`Solution::sensitivity`].
fn sensitivity_dict(
    py: Python<'_>,
    mpc: &TrackMpc,
    solver: &mut Solver<10, 4>,
    decision: TrackDecision,
    names: &[SensitivityName],
) -> PyResult<Py<PyAny>> {
    let h = mpc.config().horizon;
    let dict = PyDict::new(py);
    for &name in names {
        let (_, d) = mpc
            .sensitivities(
                solver,
                decision.weighting(mpc.config().alpha),
                &name.parameters(1),
            )
            .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(format!("sensitivity: {e}")))?;
        let n = d.len();
        // Component-major values with the parameter as the last axis.
        let gather = |rows: usize, cols: usize, get: &dyn Fn(usize, usize, usize) -> f64| {
            let mut v = Vec::with_capacity(rows * cols * n);
            for r in 0..rows {
                for c in 0..cols {
                    v.extend((0..n).map(|j| get(j, r, c)));
                }
            }
            v
        };
        let shape = |s: &[usize]| -> Vec<usize> {
            let mut s = s.to_vec();
            if name.is_vector(1) {
                s.push(n);
            }
            s
        };
        let group = PyDict::new(py);
        let objective: Vec<f64> = d.iter().map(|s| s.objective).collect();
        if name.is_vector(1) {
            group.set_item("objective", to_numpy(py, &[n], objective)?)?;
        } else {
            group.set_item("objective", objective[0])?;
        }
        let u0 = gather(1, 4, &|j, _, c| d[j].inputs[0][c]);
        group.set_item("u0", to_numpy(py, &shape(&[4]), u0)?)?;
        let x = gather(h + 1, 10, &|j, k, c| d[j].states[k][c]);
        group.set_item("x", to_numpy(py, &shape(&[h + 1, 10]), x)?)?;
        let u = gather(h, 4, &|j, k, c| d[j].inputs[k][c]);
        group.set_item("u", to_numpy(py, &shape(&[h, 4]), u)?)?;
        dict.set_item(name.as_str(), group)?;
    }
    Ok(dict.into_any().unbind())
}

fn solution(
    py: Python<'_>,
    mpc: &TrackMpc,
    solver: &Solver<10, 4>,
    r: &SolveReport,
    sensitivity: Py<PyAny>,
) -> PyResult<Solution> {
    let h = mpc.config().horizon;
    let (gate, gate_position) = gate_arrays(mpc);
    Ok(Solution {
        status: r.status.as_str().to_string(),
        success: r.status.is_success(),
        objective: r.objective,
        iterations: r.iterations,
        solve_ms: r.timing.total.as_secs_f64() * 1e3,
        kkt_error: r.kkt.scaled_error,
        u0: to_numpy(py, &[4], solver.inputs()[0].iter().copied().collect())?.unbind(),
        x: to_numpy(py, &[h + 1, 10], flatten(solver.states()))?.unbind(),
        u: to_numpy(py, &[h, 4], flatten(solver.inputs()))?.unbind(),
        gate: to_numpy(py, &[h + 1, 2], gate)?.unbind(),
        gate_position: to_numpy(py, &[h + 1, 3], gate_position)?.unbind(),
        sensitivity,
    })
}

/// The results of a batch of solves; every attribute has the batch size as its leading
/// dimension.
#[pyclass(module = "highmpc._highmpc", name = "BatchSolution", frozen, get_all)]
pub struct BatchSolution {
    /// The batch size N.
    size: usize,
    /// Status of each solve (numpy array of str), shape (N,).
    status: Py<PyAny>,
    /// Converged or acceptable, shape (N,).
    success: Py<PyAny>,
    /// Objectives, shape (N,).
    objective: Py<PyArrayDyn<f64>>,
    /// Newton iterations, shape (N,).
    iterations: Py<PyArray1<i64>>,
    /// Wall time of each solve in milliseconds, shape (N,).
    solve_ms: Py<PyArrayDyn<f64>>,
    /// First inputs, shape (N, 4).
    u0: Py<PyArrayDyn<f64>>,
    /// Planned states, shape (N, H+1, 10).
    x: Py<PyArrayDyn<f64>>,
    /// Planned inputs, shape (N, H, 4).
    u: Py<PyArrayDyn<f64>>,
}

#[pymethods]
impl BatchSolution {
    fn __len__(&self) -> usize {
        self.size
    }

    fn __repr__(&self) -> String {
        format!("BatchSolution(size={})", self.size)
    }
}

#[pymethods]
impl Mpc {
    /// `Mpc(config=None)`: the gate MPC with the configuration's `[scenario]` and `[solver]`
    /// tables (defaults: the paper's). `config` is a TOML file path or a dict of tables.
    #[new]
    #[pyo3(signature = (config = None))]
    fn new(config: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let cfg = self::config(config)?;
        let (mpc, settings) = build(&cfg)?;
        let solver = mpc
            .solver(settings.clone())
            .map_err(|e| value_error(format!("config: {e}")))?;
        Ok(Self {
            config: cfg,
            mpc,
            settings,
            solver,
        })
    }

    /// Node spacing `dt` [s].
    #[getter]
    fn dt(&self) -> f64 {
        self.mpc.config().dt
    }

    /// Number of intervals `H`.
    #[getter]
    fn horizon(&self) -> usize {
        self.mpc.config().horizon
    }

    /// The largest traversal time `2T = 2·H·dt` [s].
    #[getter]
    fn max_traversal_time(&self) -> f64 {
        self.mpc.config().max_traversal_time()
    }

    /// The effective configuration as TOML text.
    #[getter]
    fn config_toml(&self) -> String {
        self.config.to_toml()
    }

    /// Whether the solver holds an iterate (the warm start of the next `warm=True` solve).
    #[getter]
    fn has_iterate(&self) -> bool {
        self.solver.has_iterate()
    }

    /// Solves the MPC from `quad` (10,) and `gate` (2,) for `t_tra` (High-MPC) or with
    /// `mode="standard"`. `warm=True` starts from the solver's current iterate (the last
    /// solution, after `shift`), falling back to a cold start when there is none.
    /// `sensitivities` (names among "t_tra", "alpha", "x0", "gate") adds the derivatives of
    /// the solution; a solve that did not converge then raises RuntimeError.
    #[pyo3(signature = (quad, gate, t_tra = None, mode = "high", warm = false, sensitivities = None))]
    #[allow(clippy::too_many_arguments)]
    fn solve(
        &mut self,
        py: Python<'_>,
        quad: &Bound<'_, PyAny>,
        gate: &Bound<'_, PyAny>,
        t_tra: Option<&Bound<'_, PyAny>>,
        mode: &str,
        warm: bool,
        sensitivities: Option<Vec<String>>,
    ) -> PyResult<Solution> {
        let names = sensitivities
            .unwrap_or_default()
            .iter()
            .map(|n| {
                n.parse::<SensitivityName>()
                    .map_err(|e| value_error(format!("sensitivities: {e}")))
            })
            .collect::<PyResult<Vec<_>>>()?;
        let quad = quad_state(quad)?;
        let gate = gate_state(gate)?;
        let mode = self::mode(mode)?;
        let t_tra = match t_tra.filter(|t| !t.is_none()) {
            Some(t) => Some(crate::convert::finite_f64(t, "t_tra")?),
            None => None,
        };
        let decision = checked_decision(&self.mpc, mode, t_tra)?;
        let start = if warm { Start::Warm } else { Start::Cold };
        let (mpc, solver) = (&mut self.mpc, &mut self.solver);
        let report = py
            .detach(|| {
                mpc.solve(
                    solver,
                    &quad,
                    &[gate],
                    0,
                    decision.weighting(mpc.config().alpha),
                    start,
                )
            })
            .map_err(|e| value_error(e.to_string()))?;
        let sensitivity = if names.is_empty() {
            py.None()
        } else {
            sensitivity_dict(py, &self.mpc, &mut self.solver, decision, &names)?
        };
        solution(py, &self.mpc, &self.solver, &report, sensitivity)
    }

    /// Shifts the held solution forward by `dt` seconds (linear interpolation between nodes,
    /// held past the horizon), as a closed loop does between two control steps; the next
    /// `solve(..., warm=True)` starts from it.
    fn shift(&mut self, dt: &Bound<'_, PyAny>) -> PyResult<()> {
        let dt = crate::convert::finite_f64(dt, "dt")?;
        if dt < 0.0 {
            return Err(value_error(format!("dt: is {dt}, expected seconds >= 0")));
        }
        self.solver.shift(dt / self.mpc.config().dt);
        Ok(())
    }

    /// Forgets the held solution: the next warm solve starts cold.
    fn reset(&mut self) {
        self.solver.reset();
    }

    /// Solves from one start for every traversal time of `t_tra` (shape (N,)), each solve cold,
    /// in parallel with the GIL released (`threads`: a pool of that many threads; default all
    /// cores). Results do not depend on the thread count. With `mode="standard"` the values of
    /// `t_tra` only set N.
    #[pyo3(signature = (quad, gate, t_tra, mode = "high", threads = None))]
    fn solve_batch(
        slf: &Bound<'_, Self>,
        quad: &Bound<'_, PyAny>,
        gate: &Bound<'_, PyAny>,
        t_tra: &Bound<'_, PyAny>,
        mode: &str,
        threads: Option<usize>,
    ) -> PyResult<BatchSolution> {
        let py = slf.py();
        let quad = quad_state(quad)?;
        let gate = gate_state(gate)?;
        let mode = self::mode(mode)?;
        let (shape, ts) = crate::convert::array_f64(t_tra, "t_tra")?;
        if shape.len() != 1 {
            return Err(value_error(format!(
                "t_tra: has shape {shape:?}, expected a 1-D array (N,)"
            )));
        }
        let (mpc, settings) = {
            let me = slf.borrow();
            (me.mpc.clone(), me.settings.clone())
        };
        let t_max = mpc.config().max_traversal_time();
        let mut decisions = Vec::with_capacity(ts.len());
        for (i, &t) in ts.iter().enumerate() {
            check_t_tra(t, t_max, &format!("t_tra[{i}]"))?;
            decisions.push(TrackDecision::of_mode(mode, t));
        }
        let results = py
            .detach(|| {
                with_threads(threads, || {
                    mpc.solve_batch(&settings, &quad, &[gate], 0, &decisions, None)
                })
            })
            .map_err(value_error)?
            .map_err(|e| value_error(e.to_string()))?;
        batch_solution(py, &mpc, &results)
    }

    fn __repr__(&self) -> String {
        format!(
            "Mpc(dt={}, horizon={}, tolerance={})",
            self.mpc.config().dt,
            self.mpc.config().horizon,
            self.settings.tolerance
        )
    }
}

fn batch_solution(
    py: Python<'_>,
    mpc: &TrackMpc,
    results: &[highmpc::task::track::BatchSolve],
) -> PyResult<BatchSolution> {
    let n = results.len();
    let h = mpc.config().horizon;
    let mut status = Vec::with_capacity(n);
    let mut success = Vec::with_capacity(n);
    let mut objective = Vec::with_capacity(n);
    let mut iterations = Vec::with_capacity(n);
    let mut solve_ms = Vec::with_capacity(n);
    let mut u0 = Vec::with_capacity(n * 4);
    let mut x = Vec::with_capacity(n * (h + 1) * 10);
    let mut u = Vec::with_capacity(n * h * 4);
    for (i, r) in results.iter().enumerate() {
        let report = r
            .report
            .as_ref()
            .map_err(|e| value_error(format!("solve {i}: {e}")))?;
        let it = r
            .iterate
            .as_ref()
            .ok_or_else(|| value_error(format!("solve {i}: no iterate")))?;
        status.push(report.status.as_str());
        success.push(report.status.is_success());
        objective.push(report.objective);
        iterations.push(report.iterations as i64);
        solve_ms.push(report.timing.total.as_secs_f64() * 1e3);
        u0.extend(it.u[0].iter().copied());
        x.extend(flatten(&it.x));
        u.extend(flatten(&it.u));
    }
    let np = py.import("numpy")?;
    Ok(BatchSolution {
        size: n,
        status: np
            .call_method1("array", (PyList::new(py, status)?,))?
            .unbind(),
        success: np
            .call_method1("array", (PyList::new(py, success)?,))?
            .unbind(),
        objective: to_numpy(py, &[n], objective)?.unbind(),
        iterations: PyArray1::from_vec(py, iterations).unbind(),
        solve_ms: to_numpy(py, &[n], solve_ms)?.unbind(),
        u0: to_numpy(py, &[n, 4], u0)?.unbind(),
        x: to_numpy(py, &[n, h + 1, 10], x)?.unbind(),
        u: to_numpy(py, &[n, h, 4], u)?.unbind(),
    })
}

/// Two numpy arrays (a quadrotor and a gate state).
pub(crate) type ArrayPair<'py> = (Bound<'py, PyArrayDyn<f64>>, Bound<'py, PyArrayDyn<f64>>);

/// A start as numpy arrays.
pub(crate) fn start_arrays<'py>(
    py: Python<'py>,
    quad: &State,
    gate: &GateState,
) -> PyResult<ArrayPair<'py>> {
    Ok((
        to_numpy(py, &[10], quad.iter().copied().collect())?,
        to_numpy(py, &[2], vec![gate[0], gate[1]])?,
    ))
}

/// Benchmark helper: the wall time [ms] of `TrackMpc::solve_batch` on the Rust side alone (no
/// argument conversion, no result arrays), for comparison with `Mpc.solve_batch`.
#[pyfunction]
#[pyo3(signature = (quad, gate, t_tra, threads = None))]
pub fn _native_batch_ms(
    py: Python<'_>,
    quad: &Bound<'_, PyAny>,
    gate: &Bound<'_, PyAny>,
    t_tra: &Bound<'_, PyAny>,
    threads: Option<usize>,
) -> PyResult<f64> {
    let quad = quad_state(quad)?;
    let gate = gate_state(gate)?;
    let (_, ts) = crate::convert::array_f64(t_tra, "t_tra")?;
    let (mpc, settings) = build(&Config::default())?;
    let decisions: Vec<TrackDecision> = ts
        .iter()
        .map(|&t| TrackDecision::of_mode(Mode::High, t))
        .collect();
    py.detach(|| {
        with_threads(threads, || {
            let t = std::time::Instant::now();
            let r = mpc.solve_batch(&settings, &quad, &[gate], 0, &decisions, None);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            r.map(|_| ms)
        })
    })
    .map_err(value_error)?
    .map_err(|e| value_error(e.to_string()))
}
