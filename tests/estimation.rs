//! The estimators in the closed loop (issue 27), with oracles: in a world the MPC does not know
//! (a longer gate cord, a weaker thrust, wind, an actuation delay), the controller with the
//! matching estimator flies the single gate as the nominal world's flight does where without it
//! it misses, and the estimates inside the controller converge to the truth.

use highmpc::solver::SolverSettings;
use highmpc::task::estimation::{DisturbanceEstimate, EstimationSettings, GateEstimate};
use highmpc::task::sim::{Crossing, SimConfig, StartDistribution};
use highmpc::task::track::{HeuristicPolicy, Track, TrackLoop};
use highmpc::task::{Case, FlightController, GateState, MpcConfig, Perturbation, State};

/// One flight of the single-gate track and what the controller knew when it crossed.
struct Flight {
    crossing: Option<Crossing>,
    trajectory: Vec<State>,
    /// The plan's initial state at each step (the MPC's `x_init`).
    plan_starts: Vec<State>,
    gate_at_crossing: Option<GateEstimate>,
    /// The gate estimate after each step.
    gate_estimates: Vec<Option<GateEstimate>>,
    disturbance_at_crossing: Option<DisturbanceEstimate>,
    failures: usize,
}

fn track() -> Track {
    Track::single_gate(&MpcConfig::default(), &StartDistribution::default())
}

/// Flies the fixed start (docs/problem.md §7) with the distance/speed rule at 4 m/s in the world
/// `p` (draws seeded by `seed`) with the estimators `estimation`.
fn fly(p: &Perturbation, estimation: &EstimationSettings, seed: u64) -> Flight {
    fly_track(&track(), p, estimation, seed)
}

/// [`fly`] on `track`.
fn fly_track(
    track: &Track,
    p: &Perturbation,
    estimation: &EstimationSettings,
    seed: u64,
) -> Flight {
    let track = track.clone();
    let sim = SimConfig {
        steps: ((track.duration / 0.02).round() as usize).max(1),
        ..SimConfig::default()
    };
    let controller =
        FlightController::for_track(&MpcConfig::default(), &track, SolverSettings::default())
            .unwrap()
            .with_period(sim.step)
            .with_estimation(&estimation.with_known_delay(p.delay))
            .unwrap();
    let case = Case::fixed_start();
    let mut lp =
        TrackLoop::new(controller, (case.quad, vec![case.gate]), sim.clone()).perturbed(p, seed);
    let mut policy = HeuristicPolicy { speed: 4.0 };
    let (mut trajectory, mut plan_starts) = (vec![lp.quad()], vec![]);
    let (mut gate_at_crossing, mut disturbance_at_crossing) = (None, None);
    let mut gate_estimates = Vec::with_capacity(sim.steps);
    for _ in 0..sim.steps {
        let before = lp.next_gate();
        lp.step_with(&mut policy);
        plan_starts.push(*lp.controller().mpc().ocp().initial_state());
        trajectory.push(lp.quad());
        gate_estimates.push(lp.controller().gate_estimate(0).copied());
        if before == 0 && lp.next_gate() == 1 {
            gate_at_crossing = lp.controller().gate_estimate(0).copied();
            disturbance_at_crossing = lp.controller().disturbance_estimate().copied();
        }
    }
    Flight {
        crossing: lp.crossings()[0],
        trajectory,
        plan_starts,
        gate_at_crossing,
        gate_estimates,
        disturbance_at_crossing,
        failures: lp.control_stats().failures,
    }
}

/// The largest distance between two flights' positions over their first `steps` steps \[m\].
fn deviation(a: &Flight, b: &Flight, steps: usize) -> f64 {
    a.trajectory
        .iter()
        .zip(&b.trajectory)
        .take(steps)
        .map(|(x, y)| (x.fixed_rows::<3>(0) - y.fixed_rows::<3>(0)).norm())
        .fold(0.0, f64::max)
}

fn on(gate: bool, disturbance: bool, compensate_delay: bool) -> EstimationSettings {
    EstimationSettings {
        gate,
        disturbance,
        compensate_delay,
        ..EstimationSettings::default()
    }
}

fn nominal() -> Flight {
    let f = fly(&Perturbation::default(), &EstimationSettings::default(), 0);
    assert!(
        f.crossing.is_some_and(|c| c.passed),
        "the nominal flight passes"
    );
    f
}

/// Steps until the nominal flight crosses the gate (the part of the flight compared).
fn crossing_steps(f: &Flight) -> usize {
    (f.crossing.unwrap().time / 0.02).ceil() as usize
}

#[test]
fn gate_estimation_flies_the_longer_cord_through_the_opening() {
    let p = Perturbation {
        gate_length_scale: 1.3,
        obs_noise_gate: 0.01,
        ..Perturbation::default()
    };
    let without = fly(&p, &EstimationSettings::default(), 3);
    let with = fly(&p, &on(true, false, false), 3);
    let c0 = without.crossing.expect("reaches the gate plane");
    let c1 = with.crossing.expect("reaches the gate plane");
    assert!(!c0.passed, "without estimation it misses: {c0:?}");
    assert!(c1.passed, "with gate estimation it passes: {c1:?}");
    assert!(c1.miss < c0.miss, "{} vs {}", c1.miss, c0.miss);
    // The gate estimate: the real cord (1.3 × nominal) within 15 % when the gate is crossed
    // (1.3 s, less than half a swing of 3.2 s from a wrong prior: the EKF is still 13 % off
    // there, and over-confident, at 4σ) and within 3 % by the end of the flight (2.8 s).
    let truth = 1.3 * MpcConfig::default().pendulum.length;
    let e = with
        .gate_at_crossing
        .expect("an estimate when the gate was crossed");
    let length = e.parameters[0];
    assert!(
        (length - truth).abs() <= 0.15 * truth,
        "cord {length} vs {truth} (std {})",
        e.parameter_std()[0]
    );
    let last = with.gate_estimates.last().unwrap().unwrap().parameters[0];
    assert!(
        (last - truth).abs() <= 0.03 * truth,
        "cord {last} vs {truth}"
    );
    // Closer to the truth than the nominal cord the controller started from.
    assert!((length - truth).abs() < (2.0 - truth).abs());
    // Without the estimator the controller has no estimate.
    assert!(without.gate_at_crossing.is_none());
    // The oracle: the controller told the real gate (its MPC built on it; the world then
    // needs no cord scaling) crosses about where the estimating one does.
    let mut real = track();
    real.gates[0] = p.real_gate(&real.gates[0]);
    let knowing = Perturbation {
        gate_length_scale: 1.0,
        ..p
    };
    let oracle = fly_track(&real, &knowing, &EstimationSettings::default(), 3);
    let c = oracle.crossing.expect("reaches the gate plane");
    assert!(c.passed, "{c:?}");
    let offset = |a: &Crossing| (a.across - c.across).hypot(a.along - c.along);
    assert!(
        offset(&c1) < offset(&c0),
        "{} with vs {} without",
        offset(&c1),
        offset(&c0)
    );
}

#[test]
fn disturbance_estimation_finds_the_thrust_and_the_wind() {
    let reference = nominal();
    let p = Perturbation {
        thrust_scale: 0.85,
        wind: 3.0,
        ..Perturbation::default()
    };
    let without = fly(&p, &EstimationSettings::default(), 5);
    let with = fly(&p, &on(false, true, false), 5);
    assert_eq!(with.failures, 0);
    let e = with
        .disturbance_at_crossing
        .expect("an estimate when the gate was crossed");
    assert!(
        (e.thrust_scale - 0.85).abs() < 0.03,
        "thrust scale {}",
        e.thrust_scale
    );
    let wind = e.acceleration[0].hypot(e.acceleration[1]);
    assert!(
        (wind - 3.0).abs() < 0.3,
        "wind {wind}: {:?}",
        e.acceleration
    );
    assert!(e.acceleration[2].abs() < 0.3, "{:?}", e.acceleration);
    // The MPC predicts with the estimate (the plan's model is the estimated one).
    let c1 = with.crossing.expect("reaches the gate plane");
    assert!(c1.passed, "with disturbance estimation it passes: {c1:?}");
    let n = crossing_steps(&reference);
    let (d0, d1) = (
        deviation(&reference, &without, n),
        deviation(&reference, &with, n),
    );
    assert!(d1 < d0, "deviation from nominal {d1} with vs {d0} without");
    if let Some(c0) = without.crossing {
        assert!(c1.miss < c0.miss, "{} vs {}", c1.miss, c0.miss);
    }
}

#[test]
fn delay_compensation_plans_from_the_state_the_plant_will_be_in() {
    let reference = nominal();
    let p = Perturbation {
        delay: 0.08,
        ..Perturbation::default()
    };
    let without = fly(&p, &EstimationSettings::default(), 0);
    let with = fly(&p, &on(false, false, true), 0);
    // The oracle: without noise and with the nominal model, the state planned from at step k
    // is the true state at step k + 4 (the delay), to rounding.
    let n = 4;
    for k in 0..with.plan_starts.len().saturating_sub(n) {
        let err = (with.plan_starts[k] - with.trajectory[k + n]).amax();
        assert!(err < 1e-9, "step {k}: {err}");
    }
    // Without compensation the plan starts from the measured (old) state.
    assert_eq!(without.plan_starts[10], without.trajectory[10]);
    let c1 = with.crossing.expect("reaches the gate plane");
    assert!(c1.passed, "with compensation it passes: {c1:?}");
    let steps = crossing_steps(&reference);
    let (d0, d1) = (
        deviation(&reference, &without, steps),
        deviation(&reference, &with, steps),
    );
    assert!(d1 < d0, "deviation from nominal {d1} with vs {d0} without");
    if let Some(c0) = without.crossing {
        assert!(c1.miss <= c0.miss, "{} vs {}", c1.miss, c0.miss);
    }
}

/// The world of the four perturbations at once: cord 1.3×, thrust 0.85×, wind 3 m/s², a
/// 0.08 s delay.
fn all_four() -> Perturbation {
    Perturbation {
        gate_length_scale: 1.3,
        thrust_scale: 0.85,
        wind: 3.0,
        delay: 0.08,
        ..Perturbation::default()
    }
}

#[test]
fn every_estimator_together_in_the_world_of_all_four_perturbations() {
    let reference = nominal();
    let p = all_four();
    let without = fly(&p, &EstimationSettings::default(), 11);
    let with = fly(&p, &on(true, true, true), 11);
    let c1 = with.crossing.expect("reaches the gate plane");
    assert!(c1.passed, "with every estimator it passes: {c1:?}");
    assert!(
        without.crossing.is_none_or(|c| !c.passed),
        "without estimation it misses: {:?}",
        without.crossing
    );
    let truth = 1.3 * MpcConfig::default().pendulum.length;
    let length = with.gate_at_crossing.unwrap().parameters[0];
    assert!((length - truth).abs() <= 0.15 * truth, "cord {length}");
    let last = with.gate_estimates.last().unwrap().unwrap().parameters[0];
    assert!(
        (last - truth).abs() <= 0.05 * truth,
        "cord {last} at the end"
    );
    let k = with.disturbance_at_crossing.unwrap().thrust_scale;
    assert!((k - 0.85).abs() < 0.05, "thrust scale {k}");
    let n = crossing_steps(&reference);
    assert!(deviation(&reference, &with, n) < deviation(&reference, &without, n));
}

#[test]
fn all_off_is_the_controller_without_estimation_bit_for_bit_and_reset_restores_the_models() {
    let p = Perturbation {
        thrust_scale: 0.9,
        obs_noise_pos: 0.01,
        ..Perturbation::default()
    };
    let a = fly(&p, &EstimationSettings::default(), 2);
    // Settings for the estimators, all switched off: nothing changes.
    let mut off = EstimationSettings::default();
    off.gate_estimator.angle_noise = 0.5;
    off.delay = Some(0.04);
    let b = fly(&p, &off, 2);
    assert_eq!(a.trajectory, b.trajectory);
    assert_eq!(a.plan_starts, b.plan_starts);
    // A reset puts the nominal models back into the MPC.
    let track = track();
    let mut c =
        FlightController::for_track(&MpcConfig::default(), &track, SolverSettings::default())
            .unwrap()
            .with_period(0.02)
            .with_estimation(&on(true, true, false))
            .unwrap();
    let case = Case::fixed_start();
    let mut quad = case.quad;
    for k in 0..30 {
        let t = k as f64 * 0.02;
        let g = GateState::new(0.9 * (1.7 * t).cos(), 0.0);
        c.act(t, &quad, &[g], &mut HeuristicPolicy::default())
            .unwrap();
        quad[2] += 0.001;
    }
    assert_ne!(c.mpc().track().gates[0], track.gates[0]);
    c.reset();
    assert_eq!(c.mpc().track().gates[0], track.gates[0]);
    assert_eq!(*c.mpc().quadrotor(), MpcConfig::default().quadrotor);
    assert!(c.gate_estimate(0).is_none() && c.disturbance_estimate().is_none());
    // Compensation without a known delay or a period is refused, naming what is missing.
    let e = FlightController::for_track(&MpcConfig::default(), &track, SolverSettings::default())
        .unwrap()
        .with_period(0.02)
        .with_estimation(&on(false, false, true))
        .unwrap_err();
    assert_eq!(e.path, "delay");
    let e = FlightController::for_track(&MpcConfig::default(), &track, SolverSettings::default())
        .unwrap()
        .with_estimation(&on(false, false, true).with_known_delay(0.04))
        .unwrap_err();
    assert_eq!(e.path, "period");
}

/// A quick timing (not an assertion): the estimators' cost per control step against the warm
/// solve of the same steps. `cargo test --release --test estimation -- --ignored --nocapture`.
#[test]
#[ignore]
fn estimator_cost_per_step() {
    use std::time::Instant;
    let track = track();
    let case = Case::fixed_start();
    let p = all_four();
    let sim = SimConfig::default();
    let all = on(true, true, true).with_known_delay(p.delay);
    for (name, est) in [("off", EstimationSettings::default()), ("all on", all)] {
        let controller =
            FlightController::for_track(&MpcConfig::default(), &track, SolverSettings::default())
                .unwrap()
                .with_period(sim.step)
                .with_estimation(&est)
                .unwrap();
        let mut lp =
            TrackLoop::new(controller, (case.quad, vec![case.gate]), sim.clone()).perturbed(&p, 1);
        let mut policy = HeuristicPolicy { speed: 4.0 };
        let (mut step_total, mut solve_total) = (0.0, 0.0);
        let steps = 140;
        for _ in 0..steps {
            let t0 = Instant::now();
            let c = lp.step_with(&mut policy);
            step_total += t0.elapsed().as_secs_f64();
            solve_total += c.solve_time.as_secs_f64();
        }
        eprintln!(
            "{name}: per step {:.1} µs, of which solve {:.1} µs, the rest {:.1} µs",
            1e6 * step_total / steps as f64,
            1e6 * solve_total / steps as f64,
            1e6 * (step_total - solve_total) / steps as f64
        );
    }
    // The estimators alone, on the measurements of one flight.
    let mut g = highmpc::task::estimation::GateEstimator::new(&track.gates[0], &Default::default())
        .unwrap();
    let mut d = highmpc::task::estimation::DisturbanceEstimator::new(
        &MpcConfig::default().quadrotor,
        &Default::default(),
    )
    .unwrap();
    let n = 10_000;
    let t0 = Instant::now();
    for k in 0..n {
        let t = k as f64 * 0.02;
        let _ = g.update(t, (1.9 * t).cos());
    }
    let gate_us = 1e6 * t0.elapsed().as_secs_f64() / n as f64;
    let hover = MpcConfig::default().quadrotor.hover_input();
    let t0 = Instant::now();
    for k in 0..n {
        let t = k as f64 * 0.02;
        let mut x = case.quad;
        x[0] = 0.1 * t;
        let _ = d.update(t, &x, &hover);
    }
    let dist_us = 1e6 * t0.elapsed().as_secs_f64() / n as f64;
    let b = highmpc::task::estimation::InputBuffer::from_delay(0.08, 0.02, hover).unwrap();
    let t0 = Instant::now();
    let mut acc = 0.0;
    for _ in 0..n {
        acc += b.predict(&case.quad, &MpcConfig::default().quadrotor, 0.02, 4)[2];
    }
    let predict_us = 1e6 * t0.elapsed().as_secs_f64() / n as f64;
    eprintln!(
        "gate EKF update {gate_us:.2} µs, disturbance update {dist_us:.2} µs, delay prediction \
         (4 steps) {predict_us:.2} µs ({acc:.0})"
    );
}
