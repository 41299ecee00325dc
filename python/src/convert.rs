//! Translation between Python values and the core crate's types: numpy arrays to fixed-size
//! vectors (with shape and finiteness checks), Python dicts to TOML, errors to `ValueError`s.

use highmpc::config::Config;
use highmpc::task::{GateState, Mode, State};
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{PyArrayDyn, PyArrayMethods};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

/// A `ValueError` with `message`.
pub fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// `obj` as a float64 array (anything `numpy.asarray` takes): its shape and its values in
/// row-major order. The error names the argument.
pub fn array_f64(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", "float64")?;
    let arr = np
        .call_method("asarray", (obj,), Some(&kwargs))
        .map_err(|e| value_error(format!("{name}: expected an array of numbers ({e})")))?;
    let arr = arr
        .cast::<PyArrayDyn<f64>>()
        .map_err(|_| value_error(format!("{name}: expected an array of numbers")))?;
    let ro = arr
        .try_readonly()
        .map_err(|e| value_error(format!("{name}: cannot be read ({e})")))?;
    let view = ro.as_array();
    Ok((view.shape().to_vec(), view.iter().copied().collect()))
}

/// `obj` as a float64 array of exactly `shape`, every entry finite.
pub fn finite_array(obj: &Bound<'_, PyAny>, name: &str, shape: &[usize]) -> PyResult<Vec<f64>> {
    let (got, values) = array_f64(obj, name)?;
    if got != shape {
        return Err(value_error(format!(
            "{name}: has shape {got:?}, expected {shape:?}"
        )));
    }
    check_finite(&values, name)?;
    Ok(values)
}

/// An error naming the first non-finite entry of `values`.
pub fn check_finite(values: &[f64], name: &str) -> PyResult<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(value_error(format!(
            "{name}: element {i} is {}, expected a finite number",
            values[i]
        ))),
        None => Ok(()),
    }
}

/// A finite float, the error naming the argument.
pub fn finite_f64(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<f64> {
    let v: f64 = obj
        .extract()
        .map_err(|_| value_error(format!("{name}: expected a number")))?;
    if !v.is_finite() {
        return Err(value_error(format!(
            "{name}: is {v}, expected a finite number"
        )));
    }
    Ok(v)
}

/// The quadrotor state `[px py pz qw qx qy qz vx vy vz]`: shape `(10,)`, finite, the
/// quaternion non-zero and normalised (as a case file's is on reading).
pub fn quad_state(obj: &Bound<'_, PyAny>) -> PyResult<State> {
    let v = finite_array(obj, "quad", &[10])?;
    normalised(State::from_column_slice(&v))
}

/// A plant state for the closed loop: as [`quad_state`], but a quaternion of unit norm (to
/// 1e-12) is kept as it is, so that a state read back from a loop restarts it bit for bit.
pub fn plant_state(obj: &Bound<'_, PyAny>) -> PyResult<State> {
    let v = finite_array(obj, "quad", &[10])?;
    let quad = State::from_column_slice(&v);
    if (quad.fixed_rows::<4>(3).norm() - 1.0).abs() <= 1e-12 {
        return Ok(quad);
    }
    normalised(quad)
}

fn normalised(mut quad: State) -> PyResult<State> {
    // Scale by the largest component first: the norm of huge components would overflow.
    let scale = quad.fixed_rows::<4>(3).amax();
    if scale.is_nan() || scale <= 1e-9 {
        return Err(value_error(
            "quad: the quaternion (elements 3..7) is zero, expected a non-zero quaternion",
        ));
    }
    let q = quad.fixed_rows::<4>(3) / scale;
    let q = q / q.norm();
    quad.fixed_rows_mut::<4>(3).copy_from(&q);
    Ok(quad)
}

/// The gate state `(θ, θ̇)`: shape `(2,)`, finite.
pub fn gate_state(obj: &Bound<'_, PyAny>) -> PyResult<GateState> {
    let v = finite_array(obj, "gate", &[2])?;
    Ok(GateState::new(v[0], v[1]))
}

/// `"high"` or `"standard"`.
pub fn mode(name: &str) -> PyResult<Mode> {
    match name {
        "high" => Ok(Mode::High),
        "standard" => Ok(Mode::Standard),
        other => Err(value_error(format!(
            "mode: is {other:?}, expected \"high\" or \"standard\""
        ))),
    }
}

/// Checks a traversal time against `[0, t_max]`.
pub fn check_t_tra(t: f64, t_max: f64, name: &str) -> PyResult<()> {
    if t.is_finite() && (0.0..=t_max).contains(&t) {
        Ok(())
    } else {
        Err(value_error(format!(
            "{name}: is {t}, expected seconds in [0, {t_max}] (0 to 2T)"
        )))
    }
}

/// The configuration: `None` (defaults), a path to a TOML file (`str` or `os.PathLike`), or a
/// dict of the TOML file's tables. Errors (unknown keys, values out of range) are `ValueError`s
/// naming the key; an unreadable file is an `OSError`.
pub fn config(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Config> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Config::default());
    };
    if let Ok(dict) = obj.cast::<PyDict>() {
        let table = dict_to_toml(dict, "")?;
        let text = toml::to_string(&table)
            .map_err(|e| value_error(format!("config: cannot be written as TOML: {e}")))?;
        return Config::from_toml_str(&text).map_err(|e| value_error(format!("config: {e}")));
    }
    let py = obj.py();
    let path = py
        .import("os")?
        .call_method1("fspath", (obj,))
        .and_then(|p| p.extract::<String>())
        .map_err(|_| {
            value_error("config: expected None, a dict of tables, or the path of a TOML file")
        })?;
    Config::load(&path).map_err(|e| match e {
        highmpc::config::ConfigError::Read { .. } => PyOSError::new_err(format!("config: {e}")),
        _ => value_error(format!("config: {e}")),
    })
}

fn dict_to_toml(dict: &Bound<'_, PyDict>, prefix: &str) -> PyResult<toml::Table> {
    let mut table = toml::Table::new();
    for (k, v) in dict.iter() {
        let key: String = k.extract().map_err(|_| {
            value_error(format!(
                "config: key {} of {} is not a string",
                k.repr().map(|r| r.to_string()).unwrap_or_default(),
                if prefix.is_empty() {
                    "the top level"
                } else {
                    prefix
                }
            ))
        })?;
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        table.insert(key, to_toml(&v, &path)?);
    }
    Ok(table)
}

fn to_toml(v: &Bound<'_, PyAny>, path: &str) -> PyResult<toml::Value> {
    let bad = || {
        value_error(format!(
            "config: {path}: is {}, expected a number, bool, string, list or dict",
            v.repr().map(|r| r.to_string()).unwrap_or_default()
        ))
    };
    if let Ok(d) = v.cast::<PyDict>() {
        return Ok(toml::Value::Table(dict_to_toml(d, path)?));
    }
    if v.is_instance_of::<PyBool>() || v.get_type().name()? == "bool_" {
        return Ok(toml::Value::Boolean(v.is_truthy()?));
    }
    if v.is_instance_of::<PyInt>() {
        return v
            .extract::<i64>()
            .map(toml::Value::Integer)
            .map_err(|_| value_error(format!("config: {path}: integer out of range")));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract::<f64>()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract::<String>()?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, item) in v.try_iter()?.enumerate() {
            out.push(to_toml(&item?, &format!("{path}[{i}]"))?);
        }
        return Ok(toml::Value::Array(out));
    }
    // numpy scalars and arrays: through their Python equivalents.
    if v.hasattr("tolist")? {
        let plain = v.call_method0("tolist")?;
        if !plain.is(v) && !plain.hasattr("tolist")? {
            return to_toml(&plain, path);
        }
    }
    Err(bad())
}

/// A float64 numpy array of `shape` holding `values` (row-major).
pub fn to_numpy<'py>(
    py: Python<'py>,
    shape: &[usize],
    values: Vec<f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let arr = ArrayD::from_shape_vec(IxDyn(shape), values)
        .map_err(|e| value_error(format!("internal shape error: {e}")))?;
    Ok(PyArrayDyn::from_owned_array(py, arr))
}

/// The values of fixed-size vectors, flattened.
pub fn flatten<const N: usize>(rows: &[nalgebra::SVector<f64, N>]) -> Vec<f64> {
    rows.iter().flat_map(|r| r.iter().copied()).collect()
}

/// Runs `f` in a rayon pool of `threads` threads (`None`: rayon's global pool, all cores).
pub fn with_threads<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> T + Send,
) -> Result<T, String> {
    match threads {
        None => Ok(f()),
        Some(0) => Err("threads: is 0, expected at least 1 (or None for all cores)".into()),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(|pool| pool.install(f))
            .map_err(|e| format!("threads: cannot start {n} threads: {e}")),
    }
}
