//! Algorithm 1: `highmpc.search` (the gate search at one start) and `highmpc.policy_search`
//! (the generic layer, on a reward function written in Python).

use crate::convert::{
    array_f64, check_finite, config, gate_state, quad_state, to_numpy, value_error, with_threads,
};
use highmpc::experiments::search::{gate_search, GateSearch};
use highmpc::policy::{
    search as policy_search_core, RewardOracle, SearchResult, SearchSettings, StopReason,
};
use highmpc::task::{Case, Mode, RewardKind};
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Mutex;

/// The result of `highmpc.search`.
#[pyclass(module = "highmpc._highmpc", name = "SearchResult", frozen, get_all)]
pub struct GateSearchResult {
    /// The learned traversal time [s]: the final mean μ.
    t_tra: f64,
    /// The final variance Σ [s²].
    sigma: f64,
    /// Per iteration: the mean batch reward, shape (K,).
    mean_reward: Py<PyArrayDyn<f64>>,
    /// Per iteration: the mean μ the samples were drawn from, shape (K,).
    mu: Py<PyArrayDyn<f64>>,
    /// Per iteration: the variance Σ the samples were drawn from, shape (K,).
    var: Py<PyArrayDyn<f64>>,
    /// Per iteration: the clipped samples, shape (K, N).
    samples: Py<PyArrayDyn<f64>>,
    /// Per iteration: the rewards, shape (K, N).
    rewards: Py<PyArrayDyn<f64>>,
    /// Per iteration: failed solves, shape (K,).
    failures: Py<PyArrayDyn<f64>>,
    /// Samples scored.
    solves: usize,
    /// MPC solves actually run (identical clipped samples share one).
    distinct_solves: usize,
    /// Newton iterations of all solves.
    newton_iterations: usize,
    /// Wall time of the search [s].
    wall_s: f64,
    /// Why the search stopped: "iteration_limit", "reward_tolerance" or "mean_converged".
    stop: String,
    /// How the plans at `t_tra` meet the gate: `{"high": {...}, "standard": {...}}`, each with
    /// `yz_error_m` and `at_bounds_fraction`.
    traversal: Py<PyDict>,
}

#[pymethods]
impl GateSearchResult {
    fn __repr__(&self) -> String {
        format!(
            "SearchResult(t_tra={}, solves={}, wall_s={:.3})",
            self.t_tra, self.solves, self.wall_s
        )
    }
}

fn stop_name(r: &SearchResult) -> String {
    match r.stop {
        StopReason::IterationLimit => "iteration_limit",
        StopReason::RewardTolerance => "reward_tolerance",
        StopReason::MeanConverged => "mean_converged",
    }
    .to_string()
}

/// Per-iteration history as flat arrays: (mean reward, samples, rewards, weights, failures).
/// (mean reward, samples, rewards, weights, failures), each flattened.
type History = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

fn history(r: &SearchResult) -> History {
    let it = &r.iterations;
    (
        it.iter().map(|i| i.mean_reward).collect(),
        it.iter()
            .flat_map(|i| i.samples.iter().flatten().copied())
            .collect(),
        it.iter().flat_map(|i| i.rewards.iter().copied()).collect(),
        it.iter().flat_map(|i| i.weights.iter().copied()).collect(),
        it.iter().map(|i| i.failures as f64).collect(),
    )
}

/// `highmpc.search`: Algorithm 1 at the start (`quad`, `gate`).
#[pyfunction]
#[pyo3(signature = (quad, gate, seed = None, samples = None, iterations = None, beta0 = None,
    mu0 = None, sigma0 = None, reward = None, config = None, threads = None))]
#[allow(clippy::too_many_arguments)]
pub fn search(
    py: Python<'_>,
    quad: &Bound<'_, PyAny>,
    gate: &Bound<'_, PyAny>,
    seed: Option<u64>,
    samples: Option<usize>,
    iterations: Option<usize>,
    beta0: Option<f64>,
    mu0: Option<f64>,
    sigma0: Option<f64>,
    reward: Option<&str>,
    config: Option<&Bound<'_, PyAny>>,
    threads: Option<usize>,
) -> PyResult<GateSearchResult> {
    let quad = quad_state(quad)?;
    let gate = gate_state(gate)?;
    let cfg = self::config(config)?;
    let (mpc, _) = crate::mpc::build(&cfg)?;
    let defaults = cfg.search_settings();
    let reward = match reward {
        None => cfg.search.reward,
        Some("paper") => RewardKind::Paper,
        Some("reference") => RewardKind::Reference,
        Some(other) => {
            return Err(value_error(format!(
                "reward: is {other:?}, expected \"paper\" or \"reference\""
            )))
        }
    };
    let t_max = mpc.config().max_traversal_time();
    let mu0 = mu0.unwrap_or(defaults.mu0[0]);
    if !(mu0.is_finite() && (0.0..=t_max).contains(&mu0)) {
        return Err(value_error(format!(
            "mu0: is {mu0}, expected seconds in [0, {t_max}]"
        )));
    }
    let sigma0 = sigma0.unwrap_or(defaults.sigma0[0][0]);
    if !(sigma0.is_finite() && sigma0 > 0.0) {
        return Err(value_error(format!(
            "sigma0: is {sigma0}, expected a finite variance > 0"
        )));
    }
    let settings = SearchSettings {
        samples: samples.unwrap_or(defaults.samples),
        beta0: beta0.unwrap_or(defaults.beta0),
        mu0: vec![mu0],
        sigma0: vec![vec![sigma0]],
        max_iterations: iterations.unwrap_or(defaults.max_iterations),
        seed: seed.unwrap_or(defaults.seed),
        ..defaults
    };
    settings
        .validate(1)
        .map_err(|e| value_error(search_error(&e)))?;
    // The library's gate search, as `highmpc search` runs it (t_tra and mode of the case are
    // not used).
    let request = GateSearch {
        case: Case {
            quad,
            gate,
            t_tra: 0.0,
            mode: Mode::High,
        },
        settings: settings.clone(),
        reward,
        learn_alpha: false,
    };
    let out = py
        .detach(|| with_threads(threads, || gate_search(&cfg, &request)))
        .map_err(value_error)?
        .map_err(|e| value_error(e.to_string()))?;
    let r = &out.result;
    let k = r.iterations.len();
    let n = settings.samples;
    let (mean_reward, samples, rewards, _, failures) = history(r);
    let traversal = PyDict::new(py);
    for (name, m) in [
        ("high", out.traversal.high),
        ("standard", out.traversal.standard),
    ] {
        let d = PyDict::new(py);
        d.set_item("yz_error_m", m.yz_error_m)?;
        d.set_item("at_bounds_fraction", m.at_bounds_fraction)?;
        traversal.set_item(name, d)?;
    }
    Ok(GateSearchResult {
        t_tra: r.mu[0],
        sigma: r.sigma[0][0],
        mean_reward: to_numpy(py, &[k], mean_reward)?.unbind(),
        mu: to_numpy(py, &[k], r.iterations.iter().map(|i| i.mu[0]).collect())?.unbind(),
        var: to_numpy(
            py,
            &[k],
            r.iterations.iter().map(|i| i.sigma[0][0]).collect(),
        )?
        .unbind(),
        samples: to_numpy(py, &[k, n], samples)?.unbind(),
        rewards: to_numpy(py, &[k, n], rewards)?.unbind(),
        failures: to_numpy(py, &[k], failures)?.unbind(),
        solves: out.counts.scored,
        distinct_solves: out.counts.distinct,
        newton_iterations: out.counts.newton_iterations,
        wall_s: out.wall_ms / 1e3,
        stop: stop_name(r),
        traversal: traversal.unbind(),
    })
}

/// A search error in the words of the Python arguments.
fn search_error(e: &highmpc::policy::SearchError) -> String {
    use highmpc::policy::SearchError;
    match e {
        SearchError::InvalidSetting(e) => {
            let (value, expected) = (&e.value, &e.expected);
            let name = match e.path.as_str() {
                "max_iterations" => "iterations",
                "mu0" => "mean0",
                "sigma0" => "cov0",
                other => other,
            };
            format!("{name}: is {value}, expected {expected}")
        }
        other => other.to_string(),
    }
}

/// A reward oracle calling a Python function on each batch (with the GIL held only for the
/// call). The first exception the function raises is kept and re-raised by `policy_search`.
struct PyOracle {
    f: Py<PyAny>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    error: Mutex<Option<PyErr>>,
}

impl PyOracle {
    fn call(&self, py: Python<'_>, samples: &[Vec<f64>]) -> PyResult<Vec<Option<f64>>> {
        let n = samples.len();
        let d = self.lower.len();
        let flat: Vec<f64> = samples.iter().flatten().copied().collect();
        let arr = to_numpy(py, &[n, d], flat)?;
        let out = self.f.bind(py).call1((arr,))?;
        let (shape, values) = array_f64(&out, "reward_fn's result")?;
        if shape != [n] && !(shape.len() == 2 && shape == [n, 1]) {
            return Err(value_error(format!(
                "reward_fn: returned shape {shape:?} for {n} samples, expected ({n},)"
            )));
        }
        Ok(values.into_iter().map(Some).collect())
    }
}

impl RewardOracle for PyOracle {
    fn dim(&self) -> usize {
        self.lower.len()
    }

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.lower.clone(), self.upper.clone())
    }

    fn rewards(&self, samples: &[Vec<f64>]) -> Vec<Option<f64>> {
        let failed = vec![None; samples.len()];
        let mut error = match self.error.lock() {
            Ok(e) => e,
            Err(_) => return failed,
        };
        if error.is_some() {
            return failed;
        }
        match Python::attach(|py| self.call(py, samples)) {
            Ok(r) => r,
            Err(e) => {
                *error = Some(e);
                failed
            }
        }
    }
}

/// The result of `highmpc.policy_search`.
#[pyclass(
    module = "highmpc._highmpc",
    name = "PolicySearchResult",
    frozen,
    get_all
)]
pub struct PolicySearchResult {
    /// The final mean μ, shape (d,).
    mean: Py<PyArrayDyn<f64>>,
    /// The final covariance Σ, shape (d, d).
    cov: Py<PyArrayDyn<f64>>,
    /// Per iteration: the mean batch reward, shape (K,).
    mean_reward: Py<PyArrayDyn<f64>>,
    /// Per iteration: the mean the samples were drawn from, shape (K, d).
    means: Py<PyArrayDyn<f64>>,
    /// Per iteration: the covariance the samples were drawn from, shape (K, d, d).
    covs: Py<PyArrayDyn<f64>>,
    /// Per iteration: the clipped samples, shape (K, N, d).
    samples: Py<PyArrayDyn<f64>>,
    /// Per iteration: the rewards (failed samples carry the batch's worst), shape (K, N).
    rewards: Py<PyArrayDyn<f64>>,
    /// Per iteration: the weights of the update, shape (K, N).
    weights: Py<PyArrayDyn<f64>>,
    /// Per iteration: samples whose reward was not finite, shape (K,).
    failures: Py<PyArrayDyn<f64>>,
    /// Reward evaluations in all.
    evaluations: usize,
    /// Why the search stopped: "iteration_limit", "reward_tolerance" or "mean_converged".
    stop: String,
}

#[pymethods]
impl PolicySearchResult {
    fn __repr__(&self, py: Python<'_>) -> String {
        let mean = self
            .mean
            .bind(py)
            .repr()
            .map(|r| r.to_string())
            .unwrap_or_default();
        format!(
            "PolicySearchResult(mean={mean}, evaluations={})",
            self.evaluations
        )
    }
}

/// A (d,) vector argument, `None` → `fill`.
fn vector(obj: Option<&Bound<'_, PyAny>>, name: &str, d: usize, fill: f64) -> PyResult<Vec<f64>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(vec![fill; d]);
    };
    let (shape, v) = array_f64(obj, name)?;
    if shape != [d] && !(shape.is_empty() && d == 1) {
        return Err(value_error(format!(
            "{name}: has shape {shape:?}, expected ({d},)"
        )));
    }
    if v.iter().any(|x| x.is_nan()) {
        return Err(value_error(format!("{name}: contains NaN")));
    }
    Ok(v)
}

/// `highmpc.policy_search`: Algorithm 1 on a reward function of the caller's.
#[pyfunction]
#[pyo3(signature = (reward_fn, mean0, cov0, lower = None, upper = None, samples = 30,
    iterations = 15, beta0 = 3.0, seed = 0, covariance_floor = 1e-6, reward_tol = None,
    mean_tol = None))]
#[allow(clippy::too_many_arguments)]
pub fn policy_search(
    py: Python<'_>,
    reward_fn: &Bound<'_, PyAny>,
    mean0: &Bound<'_, PyAny>,
    cov0: &Bound<'_, PyAny>,
    lower: Option<&Bound<'_, PyAny>>,
    upper: Option<&Bound<'_, PyAny>>,
    samples: usize,
    iterations: usize,
    beta0: f64,
    seed: u64,
    covariance_floor: f64,
    reward_tol: Option<f64>,
    mean_tol: Option<f64>,
) -> PyResult<PolicySearchResult> {
    if !reward_fn.is_callable() {
        return Err(value_error("reward_fn: expected a callable (N, d) -> (N,)"));
    }
    let (shape, mu0) = array_f64(mean0, "mean0")?;
    let d = match shape.as_slice() {
        [d] => *d,
        [] => 1,
        _ => {
            return Err(value_error(format!(
                "mean0: has shape {shape:?}, expected (d,)"
            )))
        }
    };
    if d == 0 {
        return Err(value_error("mean0: is empty, expected (d,) with d >= 1"));
    }
    check_finite(&mu0, "mean0")?;
    let (cshape, c) = array_f64(cov0, "cov0")?;
    let sigma0: Vec<Vec<f64>> = match cshape.as_slice() {
        [a, b] if *a == d && *b == d => c.chunks(d).map(|r| r.to_vec()).collect(),
        [] if d == 1 => vec![c],
        [a] if *a == d => (0..d)
            .map(|i| (0..d).map(|j| if i == j { c[i] } else { 0.0 }).collect())
            .collect(),
        _ => {
            return Err(value_error(format!(
                "cov0: has shape {cshape:?}, expected ({d}, {d}) (or ({d},) for a diagonal)"
            )))
        }
    };
    check_finite(&sigma0.concat(), "cov0")?;
    let lower = vector(lower, "lower", d, f64::NEG_INFINITY)?;
    let upper = vector(upper, "upper", d, f64::INFINITY)?;
    for j in 0..d {
        if lower[j] > upper[j] {
            return Err(value_error(format!(
                "lower, upper: lower[{j}] = {} > upper[{j}] = {}",
                lower[j], upper[j]
            )));
        }
    }
    let settings = SearchSettings {
        samples,
        beta0,
        mu0,
        sigma0,
        max_iterations: iterations,
        reward_tol,
        mu_tol: mean_tol,
        covariance_floor,
        seed,
    };
    settings
        .validate(d)
        .map_err(|e| value_error(search_error(&e)))?;
    let oracle = PyOracle {
        f: reward_fn.clone().unbind(),
        lower,
        upper,
        error: Mutex::new(None),
    };
    let result = py.detach(|| policy_search_core(&oracle, &settings));
    if let Some(e) = oracle.error.lock().ok().and_then(|mut e| e.take()) {
        return Err(e);
    }
    let r = result.map_err(|e| value_error(search_error(&e)))?;
    let k = r.iterations.len();
    let n = samples;
    let (mean_reward, samples, rewards, weights, failures) = history(&r);
    Ok(PolicySearchResult {
        mean: to_numpy(py, &[d], r.mu.clone())?.unbind(),
        cov: to_numpy(py, &[d, d], r.sigma.concat())?.unbind(),
        mean_reward: to_numpy(py, &[k], mean_reward)?.unbind(),
        means: to_numpy(
            py,
            &[k, d],
            r.iterations.iter().flat_map(|i| i.mu.clone()).collect(),
        )?
        .unbind(),
        covs: to_numpy(
            py,
            &[k, d, d],
            r.iterations.iter().flat_map(|i| i.sigma.concat()).collect(),
        )?
        .unbind(),
        samples: to_numpy(py, &[k, n, d], samples)?.unbind(),
        rewards: to_numpy(py, &[k, n], rewards)?.unbind(),
        weights: to_numpy(py, &[k, n], weights)?.unbind(),
        failures: to_numpy(py, &[k], failures)?.unbind(),
        evaluations: r.evaluations,
        stop: stop_name(&r),
    })
}
