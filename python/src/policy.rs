//! `highmpc.Policy`: the trained MLP high-level policy (safetensors weights).

use crate::convert::{array_f64, to_numpy, value_error};
use highmpc::learn::mlp::{LearnError, MlpPolicy};
use highmpc::task::OBS_DIM;
use pyo3::exceptions::PyOSError;
use pyo3::prelude::*;

/// The MLP policy `t_tra = output_mean + output_std · net((o − input_mean) / input_std)` of
/// Algorithm 2 (9 → 32 → 32 → 1, ReLU, float32).
#[pyclass(module = "highmpc._highmpc", name = "Policy", frozen)]
pub struct Policy {
    pub(crate) inner: MlpPolicy,
}

#[pymethods]
impl Policy {
    /// Loads a policy file written by `highmpc train` (or exported from PyTorch with the same
    /// tensor names). A missing or unreadable file is an `OSError`, an invalid one a
    /// `ValueError` naming the tensor.
    #[staticmethod]
    fn load(path: &Bound<'_, PyAny>) -> PyResult<Self> {
        let py = path.py();
        let path: String = py
            .import("os")?
            .call_method1("fspath", (path,))
            .and_then(|p| p.extract())
            .map_err(|_| value_error("path: expected a str or os.PathLike"))?;
        let inner = py
            .detach(|| MlpPolicy::load_single_gate(std::path::Path::new(&path)))
            .map_err(|e| match e {
                LearnError::Io { .. } => PyOSError::new_err(e.to_string()),
                _ => value_error(e.to_string()),
            })?;
        Ok(Self { inner })
    }

    /// The traversal time [s] for an observation (9,) (a float) or a batch (n, 9) (an array
    /// (n,)); NaN for an observation with a non-finite entry. Not clipped to [0, 2T].
    fn predict(&self, py: Python<'_>, obs: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        let (shape, v) = array_f64(obs, "obs")?;
        // A single gate's policy (checked on load): one output per observation.
        match shape.as_slice() {
            [OBS_DIM] => Ok(self.inner.predict(&v)[0]
                .into_pyobject(py)?
                .into_any()
                .unbind()),
            [n, OBS_DIM] => {
                let mut out = vec![0.0; *n];
                for (o, y) in v.chunks_exact(OBS_DIM).zip(out.chunks_exact_mut(1)) {
                    self.inner.predict_into(o, y);
                }
                Ok(to_numpy(py, &[*n], out)?.into_any().unbind())
            }
            _ => Err(value_error(format!(
                "obs: has shape {shape:?}, expected ({OBS_DIM},) or (n, {OBS_DIM})"
            ))),
        }
    }

    /// Per-feature input mean, shape (9,).
    #[getter]
    fn input_mean(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let v = self
            .inner
            .input_mean()
            .iter()
            .map(|&x| f64::from(x))
            .collect();
        Ok(to_numpy(py, &[OBS_DIM], v)?.into_any().unbind())
    }

    /// Per-feature input standard deviation, shape (9,).
    #[getter]
    fn input_std(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let v = self
            .inner
            .input_std()
            .iter()
            .map(|&x| f64::from(x))
            .collect();
        Ok(to_numpy(py, &[OBS_DIM], v)?.into_any().unbind())
    }

    /// Output mean (s).
    #[getter]
    fn output_mean(&self) -> f64 {
        self.inner.output_mean()[0] as f64
    }

    /// Output standard deviation (s).
    #[getter]
    fn output_std(&self) -> f64 {
        self.inner.output_std()[0] as f64
    }

    fn __repr__(&self) -> String {
        "Policy(9 -> 32 -> 32 -> 1)".into()
    }
}

/// Writes the policy file `highmpc train` writes (see `highmpc::learn::policy_file`) from the
/// ten tensors by name, of any number `m` of gates ahead (`9·m` inputs, `m` outputs); the
/// file is written atomically. A tensor of the wrong shape, a non-finite value or a
/// non-positive deviation is a `ValueError` naming the tensor.
#[pyfunction]
#[pyo3(signature = (path, tensors, track = None))]
pub fn _save_policy(
    path: std::path::PathBuf,
    tensors: &Bound<'_, pyo3::types::PyDict>,
    track: Option<String>,
) -> PyResult<()> {
    use highmpc::learn::policy_file::{PolicyTensors, TRACK_KEY};
    let mut arrays = std::collections::HashMap::new();
    for name in highmpc::learn::policy_file::TENSOR_NAMES {
        let value = tensors
            .get_item(name)?
            .ok_or_else(|| value_error(format!("{name}: missing")))?;
        let (shape, v) = array_f64(&value, name)?;
        arrays.insert(
            name,
            (shape, v.iter().map(|&x| x as f32).collect::<Vec<f32>>()),
        );
    }
    let to_py = |e: highmpc::learn::policy_file::FileError| {
        value_error(match e.tensor {
            Some(t) => format!("{t}: {}", e.message),
            None => e.message,
        })
    };
    let p = PolicyTensors::from_named(
        |name| Ok(arrays.remove(name).unwrap_or_default()),
        Default::default(),
    )
    .map_err(to_py)?;
    // What the readers accept (32 hidden units, 9 inputs per gate ahead), so a file written
    // here always loads; its tensors and architecture are the policy's.
    let mut p = MlpPolicy::from_tensors(p, "").map_err(to_py)?.to_tensors();
    if let Some(track) = track {
        p.metadata.insert(TRACK_KEY.into(), track);
    }
    let bytes = p.encode().map_err(to_py)?;
    highmpc::io::write_atomic(&path, &bytes)
        .map_err(|e| PyOSError::new_err(format!("{}: cannot write: {e}", path.display())))
}
