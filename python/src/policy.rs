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
            .detach(|| MlpPolicy::load(std::path::Path::new(&path)))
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
        match shape.as_slice() {
            [OBS_DIM] => {
                let o: [f64; OBS_DIM] = v.try_into().expect("shape checked");
                Ok(self
                    .inner
                    .predict(&o)
                    .into_pyobject(py)?
                    .into_any()
                    .unbind())
            }
            [n, OBS_DIM] => {
                let out: Vec<f64> = v
                    .chunks_exact(OBS_DIM)
                    .map(|c| self.inner.predict(c.try_into().expect("chunk of 9")))
                    .collect();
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
        let v = self.inner.input_mean().map(f64::from).to_vec();
        Ok(to_numpy(py, &[OBS_DIM], v)?.into_any().unbind())
    }

    /// Per-feature input standard deviation, shape (9,).
    #[getter]
    fn input_std(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let v = self.inner.input_std().map(f64::from).to_vec();
        Ok(to_numpy(py, &[OBS_DIM], v)?.into_any().unbind())
    }

    /// Output mean (s).
    #[getter]
    fn output_mean(&self) -> f64 {
        self.inner.output_normalisation().0 as f64
    }

    /// Output standard deviation (s).
    #[getter]
    fn output_std(&self) -> f64 {
        self.inner.output_normalisation().1 as f64
    }

    fn __repr__(&self) -> String {
        "Policy(9 -> 32 -> 32 -> 1)".into()
    }
}
