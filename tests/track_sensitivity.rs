//! Sensitivities and the smooth reward's gradient on tracks of several gates, where the node's
//! weight and reference are blends of the gates' (two pendulums of MG2, a pendulum and a
//! slider), against central differences of re-solves at a tight tolerance (the command line's
//! `solve --track` is checked in tests/sensitivity.rs).

use highmpc::policy::GradientOracle;
use highmpc::solver::{SolveStatus, Solver, SolverSettings, Start};
use highmpc::task::track::{Track, TrackGate};
use highmpc::task::{
    GateState, MpcConfig, MpcGradientOracle, MpcParameter, State, TrackMpc, TrackWeighting,
};

fn settings() -> SolverSettings {
    SolverSettings::default()
        .with_tolerance(1e-10)
        .with_acceptable_tolerance(1e-10)
        .with_max_iterations(300)
}

/// MG2 with its second gate a slider moving along y.
fn pendulum_and_slider() -> Track {
    let mut track = Track::mg2();
    track.name = "pendulum-slider".into();
    track.gates[1] = TrackGate::Linear {
        center: [5.0, 0.0, 2.0],
        direction: [0.0, 1.0, 0.2],
        speed: 1.0,
        travel: 1.5,
        offset: [-1.0, 1.0],
    };
    track
}

/// One problem of a track: the start, the decision and the parameter moved.
struct Problem {
    config: MpcConfig,
    track: Track,
    quad: State,
    gates: Vec<GateState>,
    times: Vec<f64>,
    alpha: f64,
}

impl Problem {
    fn moved(&self, p: MpcParameter, h: f64) -> Problem {
        let mut q = Problem {
            config: self.config.clone(),
            track: self.track.clone(),
            quad: self.quad,
            gates: self.gates.clone(),
            times: self.times.clone(),
            alpha: self.alpha,
        };
        match p {
            MpcParameter::TraversalTime(i) => q.times[i] += h,
            MpcParameter::Alpha => q.alpha += h,
            MpcParameter::InitialState(i) => q.quad[i] += h,
            MpcParameter::GateAngle(i) => q.gates[i][0] += h,
            MpcParameter::GateRate(i) => q.gates[i][1] += h,
            MpcParameter::TrackWeight(i) => q.config.q_track[i] += h,
            MpcParameter::GoalWeight(i) => q.config.q_goal[i] += h,
            MpcParameter::InputWeight(i) => q.config.q_input[i] += h,
        }
        q
    }

    fn weighting(&self) -> TrackWeighting<'_> {
        TrackWeighting::High {
            traversal_times: &self.times,
            alpha: self.alpha,
        }
    }

    /// Solves (warm from `guess` when given); the MPC and its converged solver.
    fn solve(&self, guess: Option<&Solver<10, 4>>) -> (TrackMpc, Solver<10, 4>) {
        let mut mpc = TrackMpc::new(&self.config, &self.track).unwrap();
        let mut solver = mpc.solver(settings()).unwrap();
        let start = match guess.and_then(|g| g.iterate()) {
            Some(it) => {
                solver.set_iterate(&it);
                Start::Warm
            }
            None => Start::Cold,
        };
        let r = mpc
            .solve(
                &mut solver,
                &self.quad,
                &self.gates,
                0,
                self.weighting(),
                start,
            )
            .unwrap();
        assert_eq!(r.status, SolveStatus::Converged, "{}", self.track.name);
        (mpc, solver)
    }
}

fn problems() -> Vec<Problem> {
    let config = MpcConfig::default();
    let quad = State::from([-2.0, 0.5, 1.5, 1.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0]);
    vec![
        Problem {
            config: config.clone(),
            track: Track::mg2(),
            quad,
            gates: vec![GateState::new(1.2, 0.1), GateState::new(-0.9, 0.3)],
            times: vec![0.9, 1.9],
            alpha: 25.0,
        },
        Problem {
            config,
            track: pendulum_and_slider(),
            quad,
            // The slider reflects between nodes (a reflection on a node makes the velocity reference
            // a step in the offset).
            gates: vec![GateState::new(0.6, -0.2), GateState::new(0.33, 1.0)],
            times: vec![0.8, 1.7],
            alpha: 10.0,
        },
    ]
}

/// Every parameter's forward derivative of the solution against central differences.
#[test]
fn track_sensitivities_match_central_differences() {
    let parameters = [
        MpcParameter::TraversalTime(0),
        MpcParameter::TraversalTime(1),
        MpcParameter::Alpha,
        MpcParameter::GateAngle(0),
        MpcParameter::GateRate(0),
        MpcParameter::GateAngle(1),
        MpcParameter::GateRate(1),
        MpcParameter::TrackWeight(0),
        MpcParameter::TrackWeight(2),
        MpcParameter::InitialState(1),
    ];
    for problem in problems() {
        let (mpc, mut solver) = problem.solve(None);
        let (_, derivatives) = mpc
            .sensitivities(&mut solver, problem.weighting(), &parameters)
            .unwrap();
        for (&p, d) in parameters.iter().zip(&derivatives) {
            let h = match p {
                MpcParameter::TrackWeight(_) => 1e-3,
                _ => 1e-5,
            };
            let (_, plus) = problem.moved(p, h).solve(Some(&solver));
            let (_, minus) = problem.moved(p, -h).solve(Some(&solver));
            let scale = d.states.iter().map(|x| x.amax()).fold(1e-6, f64::max);
            let error = plus
                .states()
                .iter()
                .zip(minus.states())
                .zip(&d.states)
                .map(|((a, b), dx)| ((a - b) / (2.0 * h) - dx).amax())
                .fold(0.0, f64::max);
            assert!(
                error < 1e-4 * scale,
                "{}: {p:?}: error {error:.2e} against scale {scale:.2e}",
                problem.track.name
            );
        }
    }
}

/// A parameter the problem does not weigh is an error, not a number.
#[test]
fn a_gate_beyond_the_gates_weighed_is_not_a_parameter() {
    let problem = &problems()[0];
    let (mpc, mut solver) = problem.solve(None);
    for p in [MpcParameter::TraversalTime(2), MpcParameter::GateAngle(2)] {
        let e = mpc.sensitivities(&mut solver, problem.weighting(), &[p]);
        assert!(e.is_err(), "{p:?}");
    }
}

/// The gradient oracle's gradient in m = 2 dimensions (and with α) against central differences
/// of the smooth reward of re-solves.
#[test]
fn the_track_gradient_is_the_derivative_of_the_smooth_reward_of_resolves() {
    for problem in problems() {
        let mpc = TrackMpc::new(&problem.config, &problem.track).unwrap();
        let oracle = || {
            MpcGradientOracle::new(
                &mpc,
                settings(),
                problem.quad,
                &problem.gates,
                0,
                Some((1.0, 50.0)),
            )
        };
        let mut z = problem.times.clone();
        z.push(problem.alpha);
        let o = oracle();
        assert_eq!(o.dim(), 3);
        let (_, grad) = o
            .evaluate(std::slice::from_ref(&z))
            .pop()
            .flatten()
            .unwrap();
        for (i, h) in [(0, 1e-5), (1, 1e-5), (2, 1e-4)] {
            let value = |dz: f64| {
                let mut p = z.clone();
                p[i] += dz;
                oracle().evaluate(&[p]).pop().flatten().unwrap().0
            };
            let fd = (value(h) - value(-h)) / (2.0 * h);
            assert!(
                (fd - grad[i]).abs() < 1e-4 * grad[i].abs().max(1.0),
                "{}: coordinate {i}: {fd} vs {}",
                problem.track.name,
                grad[i]
            );
        }
    }
}
