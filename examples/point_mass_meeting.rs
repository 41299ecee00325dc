//! # Bring your own model and decision variable: a point mass meeting a moving target
//!
//! The layers of `highmpc` know nothing of quadrotors or gates. This example reuses them on a
//! different small problem, without touching the gate code:
//!
//! 1. **model**: a planar point mass, state `[px, py, vx, vy]`, input `[ax, ay]`, implemented as
//!    a [`ContinuousModel<4, 2>`] with exact Jacobians and its contracted Hessian (zero: the
//!    dynamics are linear), discretised by [`Rk4`];
//! 2. **optimal control**: an [`Ocp`] over 3 s (60 nodes of 0.05 s) that must end at rest at a
//!    goal, with `|a| ≤ 3` on each axis, and that tracks a target moving on a circle with stage
//!    weights shaped as a Gaussian bump `exp(−α (t_k − t_meet)²)` around a meeting time
//!    `t_meet` (High-MPC's weight with `t_meet` in place of `t_tra`);
//! 3. **solver**: [`Solver`] solves it (interior point + Riccati recursion);
//! 4. **policy search**: a [`policy::RewardOracle`] maps `z = [t_meet]` to the reward
//!    `−‖p(t_meet) − target(t_meet)‖` (minus the miss distance at the meeting node), and
//!    [`policy::search`] (Algorithm 1) learns `t_meet`.
//!
//! Meeting the target pulls the mass off its way to the goal, and the acceleration bound limits
//! how far it can go: only some meeting times give a near miss (here two, when the target
//! crosses the mass's way near t = 1.0 s and t = 2.25 s). The example prints a coarse scan of the
//! miss distance over `t_meet`, the learning curve (N = 30, β0 = 3, μ0 = 1.5 s, Σ0 = 1 s², 25
//! iterations), and the learned meeting time with its miss distance.
//!
//! Run with `cargo run --release --example point_mass_meeting`.

use highmpc::model::{ContinuousModel, Rk4};
use highmpc::ocp::Ocp;
use highmpc::policy::{self, RewardOracle, SearchSettings};
use highmpc::solver::{Solver, SolverSettings, Start};
use nalgebra::{SMatrix, SVector, Vector2};

/// A planar point mass: `ṗ = v`, `v̇ = a`.
#[derive(Clone, Copy, Debug)]
struct PointMass;

impl ContinuousModel<4, 2> for PointMass {
    fn f(&self, x: &SVector<f64, 4>, u: &SVector<f64, 2>) -> SVector<f64, 4> {
        SVector::<f64, 4>::new(x[2], x[3], u[0], u[1])
    }

    fn jacobians(
        &self,
        _x: &SVector<f64, 4>,
        _u: &SVector<f64, 2>,
        fx: &mut SMatrix<f64, 4, 4>,
        fu: &mut SMatrix<f64, 4, 2>,
    ) {
        fx.fill(0.0);
        fx[(0, 2)] = 1.0;
        fx[(1, 3)] = 1.0;
        fu.fill(0.0);
        fu[(2, 0)] = 1.0;
        fu[(3, 1)] = 1.0;
    }

    fn contracted_hessian(
        &self,
        _x: &SVector<f64, 4>,
        _u: &SVector<f64, 2>,
        _y: &SVector<f64, 4>,
        hxx: &mut SMatrix<f64, 4, 4>,
        hxu: &mut SMatrix<f64, 4, 2>,
        huu: &mut SMatrix<f64, 2, 2>,
    ) {
        // Linear dynamics: every second derivative is zero.
        hxx.fill(0.0);
        hxu.fill(0.0);
        huu.fill(0.0);
    }
}

/// Node spacing [s].
const DT: f64 = 0.05;
/// Number of intervals (3 s).
const HORIZON: usize = 60;
/// Acceleration bound on each axis [m/s²].
const A_MAX: f64 = 3.0;
/// Temporal spread of the meeting weight [1/s²].
const ALPHA: f64 = 10.0;
/// Peak weight of the meeting cost [1/m²].
const TRACK_WEIGHT: f64 = 10.0;
/// Where the mass starts (at rest) and where it must end (at rest).
const START: [f64; 2] = [-2.0, 0.0];
const GOAL: [f64; 2] = [2.0, 0.0];

/// The target: radius 1 m around the origin, 2 rad/s counter-clockwise, starting at the top.
fn target(t: f64) -> Vector2<f64> {
    let phase = std::f64::consts::FRAC_PI_2 + 2.0 * t;
    Vector2::new(phase.cos(), phase.sin())
}

/// The meeting problem: builds the OCP for a meeting time and solves it.
struct Meeting {
    ocp: Ocp<Rk4<PointMass>, 4, 2>,
}

impl Meeting {
    fn new() -> Result<Self, Box<dyn std::error::Error>> {
        // RK4 is exact for a double integrator with a held input, so one sub-step is enough.
        let model = Rk4::new(PointMass, DT, 1)?;
        let mut ocp = Ocp::new(model, HORIZON)?;
        ocp.set_initial_state(SVector::<f64, 4>::new(START[0], START[1], 0.0, 0.0));
        ocp.set_input_bounds(SVector::repeat(-A_MAX), SVector::repeat(A_MAX));
        for w in ocp.input_weights_mut() {
            *w = SVector::repeat(0.1);
        }
        // The terminal node: at rest at the goal.
        ocp.state_refs_mut()[HORIZON] = SVector::<f64, 4>::new(GOAL[0], GOAL[1], 0.0, 0.0);
        ocp.state_weights_mut()[HORIZON] = SVector::<f64, 4>::new(100.0, 100.0, 10.0, 10.0);
        Ok(Self { ocp })
    }

    /// Meeting weights around `t_meet` on the intermediate nodes, then one cold solve. Returns
    /// the miss distance at the meeting node, or `None` if the solver did not converge.
    fn miss(&mut self, solver: &mut Solver<4, 2>, t_meet: f64) -> Option<f64> {
        for k in 1..HORIZON {
            let t = k as f64 * DT;
            let p = target(t);
            let w = TRACK_WEIGHT * (-ALPHA * (t - t_meet).powi(2)).exp();
            self.ocp.state_refs_mut()[k] = SVector::<f64, 4>::new(p[0], p[1], 0.0, 0.0);
            self.ocp.state_weights_mut()[k] = SVector::<f64, 4>::new(w, w, 0.0, 0.0);
        }
        let report = solver.solve(&self.ocp, Start::Cold).ok()?;
        if !report.status.is_success() {
            return None;
        }
        let j = meeting_node(t_meet);
        let x = solver.states()[j];
        Some((Vector2::new(x[0], x[1]) - target(j as f64 * DT)).norm())
    }
}

/// The node nearest to `t_meet`, inside the horizon.
fn meeting_node(t_meet: f64) -> usize {
    ((t_meet / DT).round().max(0.0) as usize).min(HORIZON)
}

/// Algorithm 1's episode: `z = [t_meet]` ↦ `−miss distance`.
struct MeetingEpisode;

impl RewardOracle for MeetingEpisode {
    fn dim(&self) -> usize {
        1
    }

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![0.0], vec![HORIZON as f64 * DT])
    }

    fn rewards(&self, samples: &[Vec<f64>]) -> Vec<Option<f64>> {
        // Each solve takes well under a millisecond: score the batch sequentially.
        let (Ok(mut meeting), Ok(mut solver)) = (
            Meeting::new(),
            Solver::<4, 2>::new(SolverSettings::default(), HORIZON),
        ) else {
            return vec![None; samples.len()];
        };
        samples
            .iter()
            .map(|z| meeting.miss(&mut solver, z[0]).map(|m| -m))
            .collect()
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut meeting = Meeting::new()?;
    let mut solver = Solver::<4, 2>::new(SolverSettings::default(), HORIZON)?;

    println!(
        "A point mass flies from ({}, {}) to ({}, {}) in {} s with |a| ≤ {A_MAX} m/s²,",
        START[0],
        START[1],
        GOAL[0],
        GOAL[1],
        HORIZON as f64 * DT
    );
    println!("and should meet a target circling the origin (radius 1 m, 2 rad/s) at t_meet.\n");
    println!("Miss distance against the meeting time (one MPC solve each):");
    let mut best = (f64::INFINITY, 0.0);
    for i in 0..=12 {
        let t_meet = 0.25 * i as f64;
        match meeting.miss(&mut solver, t_meet) {
            Some(m) => {
                println!("  t_meet = {t_meet:4.2} s   miss = {m:.3} m");
                if m < best.0 {
                    best = (m, t_meet);
                }
            }
            None => println!("  t_meet = {t_meet:4.2} s   (solver did not converge)"),
        }
    }

    let settings = SearchSettings {
        mu0: vec![1.5],
        sigma0: vec![vec![1.0]],
        max_iterations: 25,
        ..SearchSettings::default()
    };
    println!(
        "\nAlgorithm 1: N = {}, β0 = {}, μ0 = {} s, Σ0 = {} s², {} iterations",
        settings.samples,
        settings.beta0,
        settings.mu0[0],
        settings.sigma0[0][0],
        settings.max_iterations
    );
    let result = policy::search(&MeetingEpisode, &settings)?;
    for (i, it) in result.iterations.iter().enumerate() {
        println!(
            "  iteration {:2}: mean reward {:8.4}   μ = {:.4} s   σ = {:.4} s",
            i + 1,
            it.mean_reward,
            it.mu[0],
            it.sigma[0][0].sqrt()
        );
    }

    let t_meet = result.mu[0];
    let miss = meeting
        .miss(&mut solver, t_meet)
        .ok_or("the solve at the learned meeting time did not converge")?;
    let j = meeting_node(t_meet);
    let x = solver.states()[j];
    let p = target(j as f64 * DT);
    println!("\nlearned meeting time t_meet = {t_meet:.3} s (node {j})");
    println!(
        "mass at ({:.3}, {:.3}), target at ({:.3}, {:.3}): miss distance {miss:.4} m",
        x[0], x[1], p[0], p[1]
    );
    println!(
        "(best of the coarse scan: {:.3} m at t_meet = {:.2} s)",
        best.0, best.1
    );
    Ok(())
}
