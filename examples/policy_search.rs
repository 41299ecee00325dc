//! # Algorithm 1: learning the traversal time by policy search
//!
//! High-MPC's decision variable, the traversal time `t_tra`, is hard to tune by hand. Algorithm 1
//! of the paper learns it: a Gaussian policy `N(μ, Σ)` over `t_tra` proposes N samples, each
//! sample is scored by solving the MPC with it and measuring how close the planned trajectory
//! passes to the gate's centre (the paper's reward, docs/problem.md §5), and the policy is refitted to the
//! samples weighted by `exp(β (R − max R))`.
//!
//! Here the episode is [`TrackRewardOracle`] on the one-gate track at docs/problem.md §7's fixed start and the search is
//! [`policy::search`] with the paper's settings ([`SearchSettings::default`]: N = 30 samples,
//! β0 = 3, μ0 = 0.5 s, Σ0 = 100 s², 15 iterations). It prints the learning curve (mean reward,
//! policy mean and standard deviation per iteration) and the learned `t_tra*` (≈ 1.22 s), with
//! how well the High-MPC plan at `t_tra*` meets the gate.
//!
//! Run with `cargo run --release --example policy_search`.

use highmpc::policy::{self, SearchSettings};
use highmpc::solver::{SolverSettings, Start};
use highmpc::task::track::TrackRewardOracle;
use highmpc::task::{
    traversal_metrics, Case, Mode, MpcConfig, RewardKind, TrackDecision, TrackMpc,
};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut mpc = TrackMpc::single_gate(&MpcConfig::default())?;
    let case = Case::fixed_start();
    let gates = [case.gate];
    let episode = TrackRewardOracle::new(
        &mpc,
        SolverSettings::default(),
        case.quad,
        &gates,
        0,
        RewardKind::Paper,
    );
    let settings = SearchSettings::default();
    println!(
        "Algorithm 1 at the fixed start: N = {} samples, β0 = {}, μ0 = {} s, Σ0 = {} s², {} iterations\n",
        settings.samples,
        settings.beta0,
        settings.mu0[0],
        settings.sigma0[0][0],
        settings.max_iterations
    );

    let start = Instant::now();
    let result = policy::search(&episode, &settings)?;
    let wall = start.elapsed();

    println!(
        "{:>4}  {:>12}  {:>10}  {:>10}  {:>8}",
        "iter", "mean reward", "μ [s]", "σ [s]", "failed"
    );
    for (i, it) in result.iterations.iter().enumerate() {
        println!(
            "{:>4}  {:>12.4}  {:>10.4}  {:>10.4}  {:>8}",
            i + 1,
            it.mean_reward,
            it.mu[0],
            it.sigma[0][0].sqrt(),
            it.failures
        );
    }
    let t_tra = result.mu[0];
    println!(
        "\nlearned t_tra* = {t_tra:.4} s (policy σ = {:.2e} s)",
        result.sigma[0][0].sqrt()
    );
    println!(
        "{} MPC solves ({} not converged) in {:.2} s",
        episode.solves(),
        episode.failures(),
        wall.as_secs_f64()
    );

    // How the High-MPC plan with the learned traversal time meets the gate.
    let mut solver = mpc.solver(SolverSettings::default())?;
    let report = mpc.solve(
        &mut solver,
        &case.quad,
        &[case.gate],
        0,
        TrackDecision::of_mode(Mode::High, t_tra).weighting(mpc.config().alpha),
        Start::Cold,
    )?;
    let m = traversal_metrics(&mpc, solver.states(), solver.inputs(), t_tra);
    println!(
        "High-MPC at t_tra*: {:?}, J = {:.3}; planned position is {:.3} m (y–z) from the gate centre at t_tra*",
        report.status, report.objective, m.yz_error_m
    );
    Ok(())
}
