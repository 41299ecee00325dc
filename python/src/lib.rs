//! The `highmpc` Python package's native module `highmpc._highmpc`: PyO3 bindings of the
//! highmpc crate. This layer only translates (numpy arrays ↔ fixed-size vectors, errors →
//! `ValueError`s naming the argument or key, statuses → strings); every computation is the
//! core crate's. Long work runs with the GIL released.

mod controller;
mod convert;
mod estimation;
mod mpc;
mod policy;
mod search;
mod sim;

use pyo3::prelude::*;

/// The native module.
#[pymodule]
fn _highmpc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<mpc::Mpc>()?;
    m.add_class::<mpc::Solution>()?;
    m.add_class::<mpc::BatchSolution>()?;
    m.add_class::<search::GateSearchResult>()?;
    m.add_class::<search::PolicySearchResult>()?;
    m.add_class::<policy::Policy>()?;
    m.add_class::<sim::ClosedLoop>()?;
    m.add_class::<sim::TrackLoop>()?;
    m.add_class::<controller::Controller>()?;
    m.add_class::<controller::Command>()?;
    m.add_class::<estimation::GateEstimator>()?;
    m.add_class::<estimation::DisturbanceEstimator>()?;
    m.add_function(wrap_pyfunction!(search::search, m)?)?;
    m.add_function(wrap_pyfunction!(search::policy_search, m)?)?;
    m.add_function(wrap_pyfunction!(sim::fly, m)?)?;
    m.add_function(wrap_pyfunction!(policy::_save_policy, m)?)?;
    m.add_function(wrap_pyfunction!(controller::tune_heuristic, m)?)?;
    m.add_function(wrap_pyfunction!(controller::difficulty, m)?)?;
    m.add_function(wrap_pyfunction!(mpc::_native_batch_ms, m)?)?;
    m.add("OBS_DIM", highmpc::task::OBS_DIM)?;
    let reward = highmpc::task::StepReward::default();
    let step_reward = pyo3::types::PyDict::new(m.py());
    step_reward.set_item("pass", reward.pass)?;
    step_reward.set_item("miss_penalty", reward.miss_penalty)?;
    step_reward.set_item("miss_cap", reward.miss_cap)?;
    m.add("STEP_REWARD", step_reward)?;
    Ok(())
}
