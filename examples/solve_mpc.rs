//! # One MPC solve, High-MPC against standard MPC
//!
//! Builds the swinging-gate MPC of docs/problem.md §3 ([`TrackMpc`]: quadrotor model, RK4, H = 50 intervals of
//! 0.04 s), then solves docs/problem.md §7's fixed start ([`Case::fixed_start`]: hovering at (−1, 0, 2), the
//! gate released from θ = π/2, traversal time t_tra = 1.25 s) twice from a cold start:
//!
//! * **High-MPC**: the gate-tracking cost of node k is weighted by `w_k = exp(−α (t_k − t_tra)²)`,
//!   so the plan cares about the gate only around t_tra;
//! * **standard MPC**: `w_k = 1`, the plan tracks the moving gate at every node.
//!
//! For each it prints the solver's status, the objective J, the Newton iterations and the solve
//! time, then every 10th node of the plan: time, planned position, thrust, and where the gate's
//! centre is predicted to be at that time.
//!
//! Run with `cargo run --release --example solve_mpc`.

use highmpc::solver::{SolverSettings, Start};
use highmpc::task::{Case, Mode, MpcConfig, TrackDecision, TrackMpc};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut mpc = TrackMpc::single_gate(&MpcConfig::default())?;
    let mut solver = mpc.solver(SolverSettings::default())?;
    let case = Case::fixed_start();
    let dt = mpc.config().dt;
    let horizon = mpc.config().horizon;

    println!(
        "Fixed start: quadrotor at ({}, {}, {}) hovering, gate released from θ = {:.4} rad, t_tra = {} s",
        case.quad[0], case.quad[1], case.quad[2], case.gate[0], case.t_tra
    );
    println!(
        "Horizon: {horizon} intervals of {dt} s ({} s)\n",
        horizon as f64 * dt
    );

    for (mode, name) in [(Mode::High, "High-MPC"), (Mode::Standard, "standard MPC")] {
        let report = mpc.solve(
            &mut solver,
            &case.quad,
            &[case.gate],
            0,
            TrackDecision::of_mode(mode, case.t_tra).weighting(mpc.config().alpha),
            Start::Cold,
        )?;
        println!("== {name} ==");
        println!(
            "status {:?}, objective J = {:.5}, {} iterations, {:.2} ms",
            report.status,
            report.objective,
            report.iterations,
            report.timing.total.as_secs_f64() * 1e3
        );
        println!(
            "KKT residuals: stationarity {:.1e}, dynamics defects {:.1e}, complementarity {:.1e}",
            report.kkt.stationarity, report.kkt.defects, report.kkt.complementarity
        );
        println!(
            "{:>6}  {:>24}  {:>11}  {:>24}",
            "t [s]", "planned position [m]", "thrust [N/kg]", "gate centre [m]"
        );
        let (gate_model, prediction) = (&mpc.track().gates[0], mpc.prediction(0).unwrap_or(&[]));
        for k in (0..=horizon).step_by(10) {
            let x = solver.states()[k];
            let gate = gate_model.position(&prediction[k]);
            // There are H inputs for H + 1 nodes: the last node has none.
            let thrust = match solver.inputs().get(k) {
                Some(u) => format!("{:11.3}", u[0]),
                None => format!("{:>11}", "-"),
            };
            println!(
                "{:6.2}  ({:6.3}, {:6.3}, {:6.3})  {thrust}  ({:6.3}, {:6.3}, {:6.3})",
                k as f64 * dt,
                x[0],
                x[1],
                x[2],
                gate[0],
                gate[1],
                gate[2]
            );
        }
        println!();
    }
    Ok(())
}
