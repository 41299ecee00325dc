//! # highmpc
//!
//! Learning high-level policies for model predictive control (Song & Scaramuzza, IROS 2020):
//! a fast structure-exploiting NMPC, policy search over the MPC's decision variable, and the
//! swinging-gate quadrotor task.
//!
//! The problem is written down in the repository's `docs/problem.md`.
//!
//! Layers, each knowing nothing of the one above:
//! 1. [`model`]: continuous dynamics, RK4, exact first and second derivatives (by hand or
//!    automatic), and the derivative check to run first on a new model.
//! 2. [`ocp`]: a multiple-shooting optimal-control problem (least-squares and general costs, box
//!    bounds).
//! 3. [`solver`]: the interior-point Newton method with Riccati recursion.
//!    [`control`]: the closed-loop controller over any problem (warm solves, shifts, fallbacks).
//! 4. [`task`]: the swinging gate (references, the [`task::TrackWeighting`] of the nodes, the closed
//!    loop, rewards, the teacher).
//! 5. [`policy`]: Algorithm 1 over any [`policy::RewardOracle`] (it knows no MPC); [`learn`]:
//!    datasets and the MLP.
//! 6. [`plot`], [`config`]: figures; the configuration file, whose tables are the settings
//!    structs themselves, each validated into one [`param::ParamError`].
//! 7. [`experiments`]: every experiment as a function from settings to a result (searches,
//!    collection, training, evaluation, the reproduction pipeline, benchmarks), used by the
//!    `highmpc` command line and the Python package alike.
//!
//! [`io`] holds the atomic file writer every layer uses.
//!
//! Layers 1–5 without [`learn`] build without the default feature `full`
//! (`--no-default-features`); `full` adds [`learn`], [`plot`], [`config`], [`experiments`],
//! [`io`] and the `highmpc` command line.
//!
//! Solve docs/problem.md §7's fixed start with High-MPC at `t_tra = 1.25 s`:
//!
//! ```
//! use highmpc::solver::{SolveStatus, Start};
//! use highmpc::task::{Case, MpcConfig, TrackMpc, TrackWeighting};
//! use highmpc::solver::SolverSettings;
//!
//! // The paper's task is the one-gate track.
//! let mut mpc = TrackMpc::single_gate(&MpcConfig::default())?;
//! let mut solver = mpc.solver(SolverSettings::default())?;
//! let c = Case::fixed_start();
//! let high = TrackWeighting::High { traversal_times: &[1.25], alpha: mpc.config().alpha };
//! let report = mpc.solve(&mut solver, &c.quad, &[c.gate], 0, high, Start::Cold)?;
//! assert_eq!(report.status, SolveStatus::Converged);
//! assert!((report.objective - 626.5442).abs() < 1e-3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]
// Without `full`, the crate docs still name the modules it adds.
#![cfg_attr(not(feature = "full"), allow(rustdoc::broken_intra_doc_links))]
// Index loops read like the formulas in numerical kernels.
#![allow(clippy::needless_range_loop)]

#[cfg(feature = "full")]
pub mod config;
pub mod control;
#[cfg(feature = "full")]
pub mod experiments;
#[cfg(feature = "full")]
pub mod io;
#[cfg(feature = "full")]
pub mod learn;
pub mod model;
pub mod ocp;
pub mod param;
#[cfg(feature = "full")]
pub mod plot;
pub mod policy;
pub mod simd;
pub mod solver;
pub mod task;
