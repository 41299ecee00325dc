//! The optimal-control layer: a multiple-shooting problem over a horizon.
//!
//! ```text
//! minimise   Σ_{k=0}^{H−1} (u_k − ū_k)ᵀ diag(Wu_k) (u_k − ū_k) + Σ_{k=1}^{H} (x_k − r_k)ᵀ diag(Wx_k) (x_k − r_k)
//!            [+ Σ_{k=0}^{H−1} ℓ_k(x_k, u_k) + ℓ_H(x_H)]
//! subject to x_0 = x_init,  x_{k+1} = F(x_k, u_k),  u_lo ≤ u_k ≤ u_hi,  x_lo ≤ x_k ≤ x_hi (k ≥ 1)
//! ```
//!
//! It knows nothing of gates: a task fills in references and weights (including any per-stage
//! scale such as High-MPC's `w_k`). The bracketed general cost is optional ([`Ocp::set_cost`],
//! module [`cost`]: full weight matrices, nonlinear residuals, any scalar cost with automatic
//! derivatives). Buffers are sized once by [`Ocp::new`]; references, weights,
//! bounds and the initial state are changed in place between solves.

pub mod cost;

pub use cost::{
    check_cost_derivatives, AutoDiffCost, Cost, CostCheck, CostDerivatives, QuadraticCost,
    Residual, ResidualCost,
};

use crate::model::DiscreteModel;
use cost::SharedCost;
use nalgebra::SVector;
use std::sync::Arc;

/// Invalid problem data, found by [`Ocp::validate`].
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
pub enum OcpError {
    /// A value that must be finite is not.
    #[error("{field}[{index}] is {value}: expected a finite number")]
    NonFinite {
        /// Which field.
        field: &'static str,
        /// Node or interval index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A weight below zero.
    #[error("{field}[{index}] has a negative weight {value}: expected ≥ 0")]
    NegativeWeight {
        /// Which field.
        field: &'static str,
        /// Node or interval index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A lower bound above its upper bound, or a NaN bound.
    #[error("{field} component {component}: lower bound {lower} > upper bound {upper}")]
    BadBounds {
        /// Which bounds.
        field: &'static str,
        /// Component index.
        component: usize,
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
    /// A horizon of zero intervals.
    #[error("horizon must have at least one interval")]
    EmptyHorizon,
}

/// A multiple-shooting optimal-control problem with least-squares costs and box bounds.
#[derive(Clone, Debug)]
pub struct Ocp<M, const NX: usize, const NU: usize> {
    model: M,
    x_init: SVector<f64, NX>,
    state_weight: Vec<SVector<f64, NX>>,
    state_ref: Vec<SVector<f64, NX>>,
    input_weight: Vec<SVector<f64, NU>>,
    input_ref: Vec<SVector<f64, NU>>,
    input_lower: SVector<f64, NU>,
    input_upper: SVector<f64, NU>,
    state_lower: SVector<f64, NX>,
    state_upper: SVector<f64, NX>,
    cost: Option<SharedCost<NX, NU>>,
}

impl<M: DiscreteModel<NX, NU>, const NX: usize, const NU: usize> Ocp<M, NX, NU> {
    /// A problem of `horizon` intervals with zero weights, zero references and no bounds.
    pub fn new(model: M, horizon: usize) -> Result<Self, OcpError> {
        if horizon == 0 {
            return Err(OcpError::EmptyHorizon);
        }
        Ok(Self {
            model,
            x_init: SVector::zeros(),
            state_weight: vec![SVector::zeros(); horizon + 1],
            state_ref: vec![SVector::zeros(); horizon + 1],
            input_weight: vec![SVector::zeros(); horizon],
            input_ref: vec![SVector::zeros(); horizon],
            input_lower: SVector::repeat(f64::NEG_INFINITY),
            input_upper: SVector::repeat(f64::INFINITY),
            state_lower: SVector::repeat(f64::NEG_INFINITY),
            state_upper: SVector::repeat(f64::INFINITY),
            cost: None,
        })
    }

    /// The same problem data (initial state, references, weights, bounds) with another model,
    /// e.g. a model with automatic derivatives in place of a hand-written one.
    pub fn with_model<M2: DiscreteModel<NX, NU>>(&self, model: M2) -> Ocp<M2, NX, NU> {
        Ocp {
            model,
            x_init: self.x_init,
            state_weight: self.state_weight.clone(),
            state_ref: self.state_ref.clone(),
            input_weight: self.input_weight.clone(),
            input_ref: self.input_ref.clone(),
            input_lower: self.input_lower,
            input_upper: self.input_upper,
            state_lower: self.state_lower,
            state_upper: self.state_upper,
            cost: self.cost.clone(),
        }
    }

    /// Adds a general stage and terminal cost to the least-squares terms (replacing any
    /// earlier one). Clones of the problem share it.
    pub fn set_cost(&mut self, cost: impl Cost<NX, NU> + 'static) {
        self.cost = Some(SharedCost(Arc::new(cost)));
    }

    /// Removes the general cost: the least-squares terms alone.
    pub fn clear_cost(&mut self) {
        self.cost = None;
    }

    /// The general cost, if any.
    pub fn cost(&self) -> Option<&dyn Cost<NX, NU>> {
        self.cost.as_ref().map(|c| &*c.0)
    }

    /// Number of intervals `H`.
    pub fn horizon(&self) -> usize {
        self.input_ref.len()
    }

    /// The discrete model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The discrete model, to change its parameters between solves (e.g.
    /// [`QuadrotorRk4::set_quadrotor`](crate::model::QuadrotorRk4::set_quadrotor) with an online
    /// estimate); the horizon and the problem data stay as they are.
    pub fn model_mut(&mut self) -> &mut M {
        &mut self.model
    }

    /// The initial state `x_init`.
    pub fn initial_state(&self) -> &SVector<f64, NX> {
        &self.x_init
    }

    /// Sets the initial state.
    pub fn set_initial_state(&mut self, x: SVector<f64, NX>) {
        self.x_init = x;
    }

    /// State weights (diagonals) per node `0..=H`; node 0 is ignored (x₀ is fixed).
    pub fn state_weights(&self) -> &[SVector<f64, NX>] {
        &self.state_weight
    }

    /// Mutable state weights per node.
    pub fn state_weights_mut(&mut self) -> &mut [SVector<f64, NX>] {
        &mut self.state_weight
    }

    /// State references per node `0..=H`.
    pub fn state_refs(&self) -> &[SVector<f64, NX>] {
        &self.state_ref
    }

    /// Mutable state references per node.
    pub fn state_refs_mut(&mut self) -> &mut [SVector<f64, NX>] {
        &mut self.state_ref
    }

    /// Input weights (diagonals) per interval `0..H`.
    pub fn input_weights(&self) -> &[SVector<f64, NU>] {
        &self.input_weight
    }

    /// Mutable input weights per interval.
    pub fn input_weights_mut(&mut self) -> &mut [SVector<f64, NU>] {
        &mut self.input_weight
    }

    /// Input references per interval `0..H` (also the cold-start input guess).
    pub fn input_refs(&self) -> &[SVector<f64, NU>] {
        &self.input_ref
    }

    /// Mutable input references per interval.
    pub fn input_refs_mut(&mut self) -> &mut [SVector<f64, NU>] {
        &mut self.input_ref
    }

    /// Input bounds `(lower, upper)`, the same on every interval (±∞ for none).
    pub fn input_bounds(&self) -> (&SVector<f64, NU>, &SVector<f64, NU>) {
        (&self.input_lower, &self.input_upper)
    }

    /// Sets the input bounds.
    pub fn set_input_bounds(&mut self, lower: SVector<f64, NU>, upper: SVector<f64, NU>) {
        self.input_lower = lower;
        self.input_upper = upper;
    }

    /// State bounds `(lower, upper)` on nodes `1..=H` (±∞ for none).
    pub fn state_bounds(&self) -> (&SVector<f64, NX>, &SVector<f64, NX>) {
        (&self.state_lower, &self.state_upper)
    }

    /// Sets the state bounds.
    pub fn set_state_bounds(&mut self, lower: SVector<f64, NX>, upper: SVector<f64, NX>) {
        self.state_lower = lower;
        self.state_upper = upper;
    }

    /// The objective `J` at a trajectory (`x`: H+1 nodes, `u`: H inputs).
    pub fn objective(&self, x: &[SVector<f64, NX>], u: &[SVector<f64, NU>]) -> f64 {
        let mut j = 0.0;
        for k in 0..self.horizon() {
            let e = u[k] - self.input_ref[k];
            j += e.component_mul(&e).dot(&self.input_weight[k]);
            let e = x[k + 1] - self.state_ref[k + 1];
            j += e.component_mul(&e).dot(&self.state_weight[k + 1]);
        }
        if let Some(cost) = self.cost() {
            let h = self.horizon();
            for k in 0..h {
                j += cost.stage(k, &x[k], &u[k]);
            }
            j += cost.terminal(&x[h]);
        }
        j
    }

    /// Checks that every number is finite, weights are non-negative and bounds are ordered.
    pub fn validate(&self) -> Result<(), OcpError> {
        check_finite("x_init", 0, &self.x_init)?;
        for (k, w) in self.state_weight.iter().enumerate() {
            check_weight("state_weight", k, w)?;
        }
        for (k, r) in self.state_ref.iter().enumerate() {
            check_finite("state_ref", k, r)?;
        }
        for (k, w) in self.input_weight.iter().enumerate() {
            check_weight("input_weight", k, w)?;
        }
        for (k, r) in self.input_ref.iter().enumerate() {
            check_finite("input_ref", k, r)?;
        }
        check_bounds("input_bounds", &self.input_lower, &self.input_upper)?;
        check_bounds("state_bounds", &self.state_lower, &self.state_upper)?;
        Ok(())
    }
}

fn check_finite<const N: usize>(
    field: &'static str,
    index: usize,
    v: &SVector<f64, N>,
) -> Result<(), OcpError> {
    match v.iter().find(|x| !x.is_finite()) {
        Some(&value) => Err(OcpError::NonFinite {
            field,
            index,
            value,
        }),
        None => Ok(()),
    }
}

fn check_weight<const N: usize>(
    field: &'static str,
    index: usize,
    v: &SVector<f64, N>,
) -> Result<(), OcpError> {
    check_finite(field, index, v)?;
    match v.iter().find(|x| **x < 0.0) {
        Some(&value) => Err(OcpError::NegativeWeight {
            field,
            index,
            value,
        }),
        None => Ok(()),
    }
}

fn check_bounds<const N: usize>(
    field: &'static str,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
) -> Result<(), OcpError> {
    for i in 0..N {
        // Equal bounds would leave no interior for the barrier.
        if lo[i].is_nan() || hi[i].is_nan() || lo[i] >= hi[i] || lo[i] == f64::INFINITY {
            return Err(OcpError::BadBounds {
                field,
                component: i,
                lower: lo[i],
                upper: hi[i],
            });
        }
    }
    Ok(())
}
