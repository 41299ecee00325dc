//! The online estimators on their own: `highmpc.GateEstimator` (a gate's state and dynamics from
//! its measured angle or offset) and `highmpc.DisturbanceEstimator` (the thrust scale and a
//! constant external acceleration from the measured quadrotor state). The controllers run the
//! same estimators; these are for a flight stack of your own.

use crate::controller::{disturbance_estimate_dict, gate_estimate_dict};
use crate::convert::{config, value_error};
use highmpc::param::ParamError;
use highmpc::task::estimation::{DisturbanceEstimator as LibDisturbance, GateEstimator as LibGate};
use highmpc::task::track::{Track, TrackGate};
use highmpc::task::{Input, State};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn param_error(e: ParamError) -> PyErr {
    value_error(e.to_string())
}

/// `n` finite numbers from a sequence, or an error naming `name`.
fn vector<const N: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; N]> {
    let v: Vec<f64> = obj
        .extract()
        .map_err(|_| value_error(format!("{name}: expected a sequence of {N} numbers")))?;
    v.try_into().map_err(|v: Vec<f64>| {
        value_error(format!("{name}: has {} entries, expected {N}", v.len()))
    })
}

/// A gate's state and dynamics estimated online from its measured angle (pendulum) or offset
/// (slider): an EKF over `(θ, θ̇, g/L, b/m)` or the slider's filter, with covariance.
#[pyclass(module = "highmpc._highmpc", name = "GateEstimator")]
pub struct GateEstimator {
    inner: LibGate,
    pendulum: bool,
}

#[pymethods]
impl GateEstimator {
    /// `GateEstimator(track="single", gate=0, config=None)`: the estimator of gate `gate` of
    /// `track` (its nominal parameters the prior), with the configuration's
    /// `[estimation.gate_estimator]` settings.
    #[new]
    #[pyo3(signature = (track = "single", gate = 0, config = None))]
    fn new(track: &str, gate: usize, config: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let cfg = self::config(config)?;
        let track = Track::resolve(track).map_err(|e| value_error(format!("track: {e}")))?;
        let Some(g) = track.gates.get(gate) else {
            return Err(value_error(format!(
                "gate: is {gate}, expected a gate index in 0..{} (track {})",
                track.gates.len(),
                track.name
            )));
        };
        let inner = LibGate::new(g, &cfg.estimation.gate_estimator).map_err(param_error)?;
        Ok(Self {
            inner,
            pendulum: matches!(g, TrackGate::Pendulum { .. }),
        })
    }

    /// Takes the measurement at `t` [s] (the angle [rad] or the offset [m]) and returns the
    /// estimate (a dict as `Controller.gate_estimate`, with the 4×4 `covariance` of the state
    /// and the two parameters). Times must not decrease; a bad value raises and changes nothing.
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        measurement: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let e = self.inner.update(t, measurement).map_err(param_error)?;
        gate_estimate_dict(py, &e, self.pendulum)
    }

    /// The latest estimate, or None before the first measurement.
    #[getter]
    fn estimate<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.inner
            .estimate()
            .map(|e| gate_estimate_dict(py, e, self.pendulum))
            .transpose()
    }

    /// Forgets every measurement (back to the prior).
    fn reset(&mut self) {
        self.inner.reset();
    }
}

/// The quadrotor's thrust scale and a constant external acceleration (wind), estimated online
/// from its measured state and the inputs applied: a Kalman filter, with covariance.
#[pyclass(module = "highmpc._highmpc", name = "DisturbanceEstimator")]
pub struct DisturbanceEstimator {
    inner: LibDisturbance,
}

#[pymethods]
impl DisturbanceEstimator {
    /// `DisturbanceEstimator(config=None)`: the estimator around the configuration's quadrotor
    /// (`[scenario.quadrotor]`) with its `[estimation.disturbance_estimator]` settings.
    #[new]
    #[pyo3(signature = (config = None))]
    fn new(config: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let cfg = self::config(config)?;
        let inner = LibDisturbance::new(
            &cfg.scenario.mpc.quadrotor,
            &cfg.estimation.disturbance_estimator,
        )
        .map_err(param_error)?;
        Ok(Self { inner })
    }

    /// Takes the state `quad` (10,) `[p q v]` measured at `t` [s] and the input `applied` (4,)
    /// `[c ωx ωy ωz]` the plant applied since the previous measurement (ignored at the first),
    /// and returns the estimate: a dict of `time`, `thrust_scale`, `wind` (3,), `std` (4,) and
    /// the 4×4 `covariance` of `(k, d_x, d_y, d_z)`. Times must not decrease; a bad value
    /// raises and changes nothing.
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        quad: &Bound<'_, PyAny>,
        applied: &Bound<'_, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let quad = State::from(vector::<10>(quad, "quad")?);
        let applied = Input::from(vector::<4>(applied, "applied")?);
        let e = self.inner.update(t, &quad, &applied).map_err(param_error)?;
        disturbance_estimate_dict(py, &e)
    }

    /// The latest estimate, or None before the first measurement.
    #[getter]
    fn estimate<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.inner
            .estimate()
            .map(|e| disturbance_estimate_dict(py, e))
            .transpose()
    }

    /// Forgets every measurement (back to the priors).
    fn reset(&mut self) {
        self.inner.reset();
    }
}
