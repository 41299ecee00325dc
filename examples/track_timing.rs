//! # When does the quadrotor reach a gate it was told to meet at `t_i`?
//!
//! On a track, High-MPC's bump for gate `i` pulls the quadrotor to the gate's predicted state
//! around `t_i`. With the paper's weights (`scenario.q_track`, no weight on `x`) the bump pulls
//! the crossing's `y`, `z`, attitude and velocity, but *when* the gate plane is reached is left
//! to the goal at the end of the horizon. Every plan promises that pace, and every later plan,
//! its horizon moved on, puts it off: flown in closed loop, the planes are reached late. The
//! track's `plane_weight` (100 on `mg2`) weighs `x` in the bumps so that the planned crossing
//! time is the flown one.
//!
//! For the first evaluation starts of `mg2` (seed 0, as `highmpc eval --track mg2`) this
//! example takes the best decision `(t_A, t_B)` at the start (the plan's reward, the paper's
//! summed over the gates, on a 0.15 s grid), flies it counted down without re-deciding, and
//! prints, with and without the plane weight, when each plane was reached and whether the gate
//! was passed.
//!
//! Run with `cargo run --release --example track_timing [STARTS]` (default 20).

use highmpc::config::Config;
use highmpc::experiments::track::{track_sim, track_starts};
use highmpc::solver::Start;
use highmpc::task::track::{
    run_track_episode, track_reward, CountdownPolicy, Track, TrackMpc, TrackWeighting,
};
use highmpc::task::RewardKind;
use highmpc::task::{FlightController, Perturbation};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let starts: usize = match std::env::args().nth(1) {
        Some(s) => s
            .parse()
            .map_err(|_| format!("STARTS: expected an integer, got {s:?}"))?,
        None => 20,
    };
    let cfg = Config::default();
    let with = Track::mg2();
    let without = Track {
        plane_weight: None,
        ..with.clone()
    };
    let sim = track_sim(&cfg, &with);
    let grid: Vec<(f64, f64)> = (0..13)
        .flat_map(|i| {
            (0..9).map(move |j| {
                (
                    0.2 + 0.15 * i as f64,
                    0.2 + 0.15 * i as f64 + 0.3 + 0.15 * j as f64,
                )
            })
        })
        .collect();
    println!("start | plane weight | decided (t_A, t_B) | reached A, B [s] | passed A, B");
    let mut totals = [(0usize, 0.0f64, 0usize); 2];
    for (n, (quad, gates)) in track_starts(&cfg, &with, 0, starts).into_iter().enumerate() {
        for (v, track) in [&without, &with].into_iter().enumerate() {
            let mut mpc = TrackMpc::new(&cfg.scenario.mpc, track)?;
            let mut solver = mpc.solver(cfg.solver.clone())?;
            let mut best = (f64::NEG_INFINITY, [0.0; 2]);
            for &(a, b) in &grid {
                let times = [a, b];
                let w = TrackWeighting::High {
                    traversal_times: &times,
                    alpha: mpc.config().alpha,
                };
                let report = mpc.solve(&mut solver, &quad, &gates, 0, w, Start::Cold)?;
                if report.status.is_success() {
                    let r = track_reward(&mpc, solver.states(), &times, RewardKind::Paper);
                    if r > best.0 {
                        best = (r, times);
                    }
                }
            }
            let flown = run_track_episode(
                FlightController::new(mpc.clone(), cfg.solver.clone())?,
                &mut CountdownPolicy {
                    times: best.1.to_vec(),
                },
                (quad, gates.clone()),
                &sim,
                &Perturbation::default(),
                0,
            );
            let reached: Vec<String> = flown
                .crossings
                .iter()
                .map(|c| c.map_or("never".into(), |c| format!("{:.2}", c.time)))
                .collect();
            let passed: Vec<&str> = flown
                .crossings
                .iter()
                .map(|c| {
                    if c.is_some_and(|c| c.passed) {
                        "yes"
                    } else {
                        "no"
                    }
                })
                .collect();
            let late = flown
                .crossings
                .iter()
                .zip(best.1)
                .map(|(c, t)| c.map_or(sim.steps as f64 * sim.step, |c| c.time) - t)
                .sum::<f64>()
                / 2.0;
            totals[v].0 += usize::from(flown.all_passed());
            totals[v].1 += late;
            totals[v].2 += 1;
            println!(
                "{n:5} | {:12} | ({:.2}, {:.2}) | {} | {}",
                track.plane_weight.unwrap_or(cfg.scenario.mpc.q_track[0]),
                best.1[0],
                best.1[1],
                reached.join(", "),
                passed.join(", ")
            );
        }
    }
    for (label, (passed, late, count)) in ["without", "with"].iter().zip(totals) {
        println!(
            "{label} the plane weight: both gates passed {passed} of {count}; planes reached {:.2} s after the decided time on average",
            late / count as f64
        );
    }
    Ok(())
}
