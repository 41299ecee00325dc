//! # highmpc
//!
//! Learning high-level policies for model predictive control (Song & Scaramuzza, IROS 2020):
//! a fast structure-exploiting NMPC, policy search over the MPC's decision variable, and the
//! swinging-gate quadrotor task.
//!
//! Layers, each knowing nothing of the one above:
//! 1. [`model`]: continuous dynamics, RK4, exact first and second derivatives.
//! 2. [`ocp`]: a multiple-shooting optimal-control problem (least-squares costs, box bounds).
//! 3. [`solver`]: the interior-point Newton method with Riccati recursion.
//! 4. [`task`]: the swinging gate (references, weights).
#![warn(missing_docs)]
// Index loops read like the formulas in numerical kernels.
#![allow(clippy::needless_range_loop)]

pub mod config;
pub mod experiments;
pub mod learn;
pub mod model;
pub mod ocp;
pub mod plot;
pub mod policy;
pub mod solver;
pub mod task;
