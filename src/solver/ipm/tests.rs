//! The profile of [`Solver::set_profiling`]: it changes no iterate, and its parts account for
//! the solve's time without overlapping; the objective reused from the line search is the
//! returned iterate's.

use crate::model::rk4_step;
use crate::model::ContinuousModel;
use crate::solver::{Profile, SolveReport, Solver, SolverSettings, Start};
use crate::task::track::{TrackDecision, TrackMpc};
use crate::task::{Case, MpcConfig};
use std::time::Duration;

/// The fixed start's cold solve, then a few warm closed-loop solves: every report and the
/// final iterate's trajectories and multipliers.
fn run(profiling: bool) -> (Vec<SolveReport>, Vec<f64>) {
    let mut mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
    let mut solver: Solver<10, 4> = mpc.solver(SolverSettings::default()).unwrap();
    solver.set_profiling(profiling);
    assert_eq!(solver.profiling(), profiling);
    let case = Case::fixed_start();
    let (model, pendulum) = (mpc.config().quadrotor, mpc.config().pendulum);
    let (mut quad, mut gate) = (case.quad, case.gate);
    let mut reports = Vec::new();
    for i in 0..6 {
        let high = TrackDecision::high(&[case.t_tra - 0.02 * i as f64]);
        mpc.set_problem(&quad, &[gate], 0, high.weighting(mpc.config().alpha));
        let start = if i == 0 { Start::Cold } else { Start::Warm };
        let r = solver.solve(mpc.ocp(), start).unwrap();
        // The objective the line search kept is that of the returned iterate, bit for bit.
        let j = mpc.ocp().objective(solver.states(), solver.inputs());
        assert_eq!(r.objective.to_bits(), j.to_bits());
        reports.push(r);
        let u = solver.inputs()[0];
        quad = rk4_step(|x| model.f(x, &u), &quad, 0.02, 4);
        gate = pendulum.step(&gate, 0.02, 4);
        solver.shift(0.5);
    }
    let mut values = Vec::new();
    for v in solver.states().iter().chain(solver.multipliers()) {
        values.extend(v.iter());
    }
    for v in solver.inputs() {
        values.extend(v.iter());
    }
    (reports, values)
}

#[test]
fn profiling_changes_no_iterate() {
    let (off, x_off) = run(false);
    let (on, x_on) = run(true);
    assert_eq!(off.len(), on.len());
    for (a, b) in off.iter().zip(&on) {
        assert!(a.profile.is_none());
        assert!(b.profile.is_some());
        assert_eq!(a.status, b.status);
        assert_eq!(a.iterations, b.iterations);
        assert_eq!(a.objective.to_bits(), b.objective.to_bits());
        assert_eq!(a.kkt, b.kkt);
    }
    // Bit for bit: the clock reads sit between the arithmetic, never in it.
    assert_eq!(x_off.len(), x_on.len());
    for (a, b) in x_off.iter().zip(&x_on) {
        assert_eq!(a.to_bits(), b.to_bits());
    }
}

#[test]
fn profile_parts_do_not_overlap_and_sum_to_the_total() {
    let (reports, _) = run(true);
    let mut all = Profile::default();
    for r in &reports {
        let p = r.profile.unwrap();
        assert_eq!(p.total, r.timing.total);
        let timed: Duration = p.parts()[..6].iter().map(|(_, d)| *d).sum();
        // Overlapping (doubly counted) parts would exceed the solve's own clock.
        assert!(timed <= p.total, "{p:?}");
        assert_eq!(timed + p.other, p.total, "{p:?}");
        // The profile's clock brackets the report's coarse one.
        assert!(
            p.derivatives >= r.timing.derivatives,
            "{p:?} {:?}",
            r.timing
        );
        all.merge(&p);
    }
    // Every part that a solve with Newton iterations runs took some time.
    assert!(reports.iter().all(|r| r.iterations > 0));
    for (name, d) in all.parts() {
        assert!(d > Duration::ZERO, "{name} {all:?}");
    }
    let sum: Duration = all.parts().iter().map(|(_, d)| *d).sum();
    assert_eq!(sum, all.total);
}
