//! # Your own robot: a cart-pole swing-up on the public API
//!
//! Everything a new robot needs, in one file (README, "Your own robot", walks through it):
//!
//! 1. **The model, written once**: [`CartPole`] implements [`AutoDiffModel`] (its `f` generic
//!    over the scalar); [`AutoDiff`] gives its exact Jacobians and Hessian, and
//!    [`check_continuous_derivatives`] confirms them against central differences, the first
//!    thing to run on a new model.
//! 2. **A cost the least-squares terms cannot say**: `1 − cos θ` (upright at θ = 0, hanging at
//!    θ = ±π) as an [`AutoDiffCost`], with a weight that rises at a chosen time `t_up`.
//! 3. **A guess start**: the cold guess (every state at the start, hanging) finds a poor local
//!    minimum; an interpolation from hanging to upright, solved with [`Start::Guess`], finds a
//!    better one.
//! 4. **The controller** in a 100-step closed loop at 50 Hz: warm solves, shifts, fallbacks.
//! 5. **Algorithm 1** tuning one decision variable of our choice, `t_up`: a Gaussian policy over
//!    it, each sample scored by one MPC solve (how soon and how cheaply the plan stands up).
//!
//! `cargo run --release --example cartpole_swingup` prints a summary; `-- --json` prints one
//! JSON object (`swung_up`, `final_theta`, `cold_iterations`, `warm_solve_ms_median`, ...).

use highmpc::control::Controller;
use highmpc::model::{
    check_continuous_derivatives, rk4_step, AdScalar, AutoDiff, AutoDiffModel, ContinuousModel, Rk4,
};
use highmpc::ocp::{AutoDiffCost, Ocp};
use highmpc::policy::{self, FnRewardOracle, SearchSettings};
use highmpc::solver::{Solver, SolverSettings, Start};
use nalgebra::SVector;
use std::time::Instant;

/// State `[x, θ, ẋ, θ̇]`: cart position, pole angle from upright, and their rates.
pub type State = SVector<f64, 4>;
/// Input `[F]`: the force on the cart \[N\].
pub type Input = SVector<f64, 1>;

/// MPC node spacing \[s\] and intervals: a 2.5 s horizon.
pub const DT: f64 = 0.05;
/// Intervals of the horizon.
pub const HORIZON: usize = 50;
/// The closed loop's control period \[s\] (50 Hz) and its length in steps.
pub const CONTROL_PERIOD: f64 = 0.02;
/// Control steps of the closed loop.
pub const STEPS: usize = 100;
/// Force limit \[N\].
pub const FORCE_LIMIT: f64 = 20.0;

/// A pole on a cart, point mass at the tip, no friction.
#[derive(Clone, Copy, Debug)]
pub struct CartPole {
    /// Cart mass \[kg\].
    pub cart_mass: f64,
    /// Pole (tip) mass \[kg\].
    pub pole_mass: f64,
    /// Pole length \[m\].
    pub length: f64,
    /// Gravity \[m/s²\].
    pub gravity: f64,
}

impl Default for CartPole {
    fn default() -> Self {
        Self {
            cart_mass: 1.0,
            pole_mass: 0.2,
            length: 0.5,
            gravity: 9.81,
        }
    }
}

impl AutoDiffModel<4, 1> for CartPole {
    fn f<T: AdScalar>(&self, x: &SVector<T, 4>, u: &SVector<T, 1>) -> SVector<T, 4> {
        let (theta, v, omega, force) = (x[1], x[2], x[3], u[0]);
        let (s, c) = (theta.sin(), theta.cos());
        let (mc, mp, l, g) = (self.cart_mass, self.pole_mass, self.length, self.gravity);
        let denom = s * s * mp + mc;
        let cart = (force - s * (omega * omega * l - c * g) * mp) / denom;
        let pole =
            (force * c - s * c * omega * omega * (mp * l) + s * ((mc + mp) * g)) / (denom * l);
        SVector::from([v, omega, cart, pole])
    }
}

/// The swing-up cost: `w_θ(t) (1 − cos θ)` with `w_θ` rising around `t_up`, small terms on the
/// cart and the rates, and a force penalty. Stage `k` is at `t_k = offset + k·dt`.
#[derive(Clone, Copy, Debug)]
pub struct SwingUpCost {
    /// When the pole should be up, from the episode start \[s\].
    pub up_time: f64,
    /// Time of the horizon's first node, from the episode start \[s\].
    pub offset: f64,
}

impl SwingUpCost {
    fn angle_weight(&self, t: f64) -> f64 {
        // A smooth step of 0.1 s width: little pull before t_up, full pull after.
        2.0 + 40.0 / (1.0 + (-(t - self.up_time) / 0.1).exp())
    }
}

impl AutoDiffCost<4, 1> for SwingUpCost {
    fn stage<T: AdScalar>(&self, k: usize, x: &SVector<T, 4>, u: &SVector<T, 1>) -> T {
        let w = self.angle_weight(self.offset + k as f64 * DT);
        (-x[1].cos() + 1.0) * w
            + x[0] * x[0] * 0.5
            + x[2] * x[2] * 0.05
            + x[3] * x[3] * 0.01
            + u[0] * u[0] * 0.005
    }

    fn terminal<T: AdScalar>(&self, x: &SVector<T, 4>) -> T {
        (-x[1].cos() + 1.0) * 200.0 + x[0] * x[0] * 10.0 + x[2] * x[2] + x[3] * x[3]
    }
}

/// The problem from `x0` with the cost of `up_time`, the horizon starting at `offset`.
pub fn problem(x0: State, up_time: f64, offset: f64) -> Ocp<Rk4<AutoDiff<CartPole>>, 4, 1> {
    let model = Rk4::new(AutoDiff(CartPole::default()), DT, 2).expect("valid discretisation");
    let mut ocp = Ocp::new(model, HORIZON).expect("a non-empty horizon");
    ocp.set_initial_state(x0);
    ocp.set_input_bounds(SVector::from([-FORCE_LIMIT]), SVector::from([FORCE_LIMIT]));
    ocp.set_cost(AutoDiff(SwingUpCost { up_time, offset }));
    ocp
}

/// A guess from hanging to upright: the angle interpolated over the first `fraction` of the
/// horizon (the direction of the start's side), the cart still, no force.
pub fn interpolated_guess(x0: &State, fraction: f64) -> (Vec<State>, Vec<Input>) {
    let up_node = (fraction * HORIZON as f64).round().max(1.0);
    let xs = (0..=HORIZON)
        .map(|k| {
            let s = (k as f64 / up_node).min(1.0);
            SVector::from([0.0, x0[1] * (1.0 - s), 0.0, 0.0])
        })
        .collect();
    (xs, vec![SVector::zeros(); HORIZON])
}

/// The angle wrapped into `(−π, π]`.
pub fn wrap(theta: f64) -> f64 {
    let t = theta.rem_euclid(2.0 * std::f64::consts::PI);
    if t > std::f64::consts::PI {
        t - 2.0 * std::f64::consts::PI
    } else {
        t
    }
}

/// The reward of `t_up` for Algorithm 1: one solve from the hanging start with the guess,
/// scored by the plan's time away from upright and its force (higher is better). The trade-off:
/// a later `t_up` saves force until the plan can no longer stand up by about 0.95 s.
pub fn reward(x0: &State, up_time: f64) -> Option<f64> {
    let ocp = problem(*x0, up_time, 0.0);
    let mut solver = Solver::new(SolverSettings::default(), HORIZON).ok()?;
    let (gx, gu) = interpolated_guess(x0, 0.5);
    solver.set_guess(&gx, &gu);
    let r = solver.solve(&ocp, Start::Guess).ok()?;
    if !r.status.is_success() {
        return None;
    }
    let away: f64 = solver.states()[1..]
        .iter()
        .map(|x| (1.0 - x[1].cos()) * DT)
        .sum();
    let effort: f64 = solver.inputs().iter().map(|u| u[0] * u[0] * DT).sum();
    Some(-away - 1e-3 * effort)
}

/// Everything the example measures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Outcome {
    /// The derivative check of the AD model at a sample point: Jacobian relative error.
    pub derivative_check_jacobian_rel: f64,
    /// ... and the Hessian's.
    pub derivative_check_hessian_rel: f64,
    /// Iterations and objective of the cold solve (every state at the hanging start).
    pub cold_iterations: usize,
    /// Objective of the cold solve.
    pub cold_objective: f64,
    /// Iterations of the solve from the interpolated guess.
    pub guess_iterations: usize,
    /// Objective of the solve from the interpolated guess (lower than the cold one's).
    pub guess_objective: f64,
    /// The `t_up` Algorithm 1 learned \[s\].
    pub learned_up_time: f64,
    /// MPC solves Algorithm 1 used.
    pub search_solves: usize,
    /// Whether |θ| ≤ 0.1 rad over the closed loop's last second.
    pub swung_up: bool,
    /// θ at the end of the closed loop, wrapped into (−π, π] \[rad\].
    pub final_theta: f64,
    /// Cart position at the end \[m\].
    pub final_cart_position: f64,
    /// Median warm solve time of the closed loop \[ms\].
    pub warm_solve_ms_median: f64,
    /// Mean Newton iterations per closed-loop step.
    pub warm_iterations_mean: f64,
    /// Closed-loop steps whose solve failed (each fell back).
    pub failures: usize,
    /// Closed-loop steps.
    pub steps: usize,
}

/// Runs the whole example (`seed` for Algorithm 1).
pub fn run(seed: u64) -> Result<Outcome, Box<dyn std::error::Error>> {
    let cartpole = CartPole::default();
    let hanging: State = SVector::from([0.0, std::f64::consts::PI, 0.0, 0.0]);

    // 1. The derivative check, first.
    let check = check_continuous_derivatives(
        &AutoDiff(cartpole),
        &SVector::from([0.3, 2.0, -0.5, 1.5]),
        &SVector::from([4.0]),
        &SVector::from([1.0, -2.0, 0.5, 3.0]),
    );
    if check.jacobian_rel > 1e-6 || check.hessian_rel > 1e-4 {
        return Err(format!("the model's derivatives disagree with differences: {check}").into());
    }

    // 2.–3. Cold against guess, with the cost's weight rising at 1 s.
    let ocp = problem(hanging, 1.0, 0.0);
    let mut solver = Solver::new(SolverSettings::default(), HORIZON)?;
    let cold = solver.solve(&ocp, Start::Cold)?;
    let (gx, gu) = interpolated_guess(&hanging, 0.5);
    solver.set_guess(&gx, &gu);
    let guess = solver.solve(&ocp, Start::Guess)?;

    // 5. Algorithm 1 over t_up ∈ [0.3, 2.5] s.
    let oracle = FnRewardOracle::new(vec![0.3], vec![2.5], |z: &[f64]| reward(&hanging, z[0]));
    let settings = SearchSettings {
        samples: 16,
        mu0: vec![1.2],
        sigma0: vec![vec![0.25]],
        max_iterations: 8,
        seed,
        ..SearchSettings::default()
    };
    let result = policy::search(&oracle, &settings)?;
    let up_time = result.mu[0].clamp(0.3, 2.5);

    // 4. The closed loop with the learned t_up: the cost's clock moves with the loop.
    let mut controller = Controller::new(
        problem(hanging, up_time, 0.0),
        SolverSettings::default(),
        CONTROL_PERIOD / DT,
        SVector::zeros(),
    )?;
    controller.set_guess(&gx, &gu);
    let mut x = hanging;
    let mut times = Vec::with_capacity(STEPS);
    let mut thetas = Vec::with_capacity(STEPS);
    for i in 0..STEPS {
        let t = i as f64 * CONTROL_PERIOD;
        controller
            .ocp_mut()
            .set_cost(AutoDiff(SwingUpCost { up_time, offset: t }));
        let step = controller.control(&x);
        if i > 0 {
            times.push(step.solve_time.as_secs_f64() * 1e3);
        }
        x = rk4_step(
            |s| cartpole_f(&cartpole, s, &step.input),
            &x,
            CONTROL_PERIOD,
            4,
        );
        thetas.push(wrap(x[1]));
    }
    times.sort_by(f64::total_cmp);
    let last_second = (1.0 / CONTROL_PERIOD).round() as usize;
    let stats = *controller.stats();
    Ok(Outcome {
        derivative_check_jacobian_rel: check.jacobian_rel,
        derivative_check_hessian_rel: check.hessian_rel,
        cold_iterations: cold.iterations,
        cold_objective: cold.objective,
        guess_iterations: guess.iterations,
        guess_objective: guess.objective,
        learned_up_time: up_time,
        search_solves: result.evaluations,
        swung_up: thetas[STEPS - last_second..].iter().all(|t| t.abs() <= 0.1),
        final_theta: wrap(x[1]),
        final_cart_position: x[0],
        warm_solve_ms_median: times[times.len() / 2],
        warm_iterations_mean: stats.iterations as f64 / stats.steps as f64,
        failures: stats.failures,
        steps: stats.steps,
    })
}

/// The plant: the same cart-pole, simulated finer than the MPC sees it.
fn cartpole_f(model: &CartPole, x: &State, u: &Input) -> State {
    ContinuousModel::f(&AutoDiff(*model), x, u)
}

#[allow(dead_code)]
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let json = std::env::args().any(|a| a == "--json");
    let started = Instant::now();
    let out = run(0)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!("cart-pole swing-up (force ±{FORCE_LIMIT} N, {HORIZON} intervals of {DT} s)");
    println!(
        "derivative check of the AD model: Jacobians rel {:.1e}, Hessian rel {:.1e}",
        out.derivative_check_jacobian_rel, out.derivative_check_hessian_rel
    );
    println!(
        "cold start:  J = {:.1} in {} iterations (every state at the hanging start)",
        out.cold_objective, out.cold_iterations
    );
    println!(
        "guess start: J = {:.1} in {} iterations (hanging → upright interpolated)",
        out.guess_objective, out.guess_iterations
    );
    println!(
        "Algorithm 1: t_up* = {:.3} s from {} MPC solves",
        out.learned_up_time, out.search_solves
    );
    println!(
        "closed loop, {} steps at {:.0} Hz: swung up {}, final θ = {:.3} rad, cart at {:.2} m, {} failed solves",
        out.steps,
        1.0 / CONTROL_PERIOD,
        out.swung_up,
        out.final_theta,
        out.final_cart_position,
        out.failures
    );
    println!(
        "warm solves: median {:.3} ms, {:.1} iterations on average; {:.1} s in all",
        out.warm_solve_ms_median,
        out.warm_iterations_mean,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
