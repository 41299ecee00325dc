//! Closed-loop evaluation of high-level controllers from the same random starts (SPEC §4).

use crate::learn::mlp::MlpPolicy;
use crate::solver::SolverSettings;
use crate::task::{
    observation, run_episode, CountdownPolicy, Decision, EpisodeResult, GateMpc, GateState,
    HighLevelPolicy, SimConfig, StandardPolicy, StartDistribution, State, TeacherPolicy,
    TeacherSettings,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::str::FromStr;

/// A high-level controller of the evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ControllerSpec {
    /// `high-mlp`: the MLP predicts `t_tra` every step.
    HighMlp,
    /// `high-search`: Algorithm 1 online at every step (the teacher).
    HighSearch,
    /// `standard`: `w_k = 1`.
    Standard,
    /// `countdown:T`: `t_tra = max(T − t, 0)`.
    Countdown(f64),
}

impl ControllerSpec {
    /// The name as written on the command line.
    pub fn name(&self) -> String {
        match self {
            ControllerSpec::HighMlp => "high-mlp".into(),
            ControllerSpec::HighSearch => "high-search".into(),
            ControllerSpec::Standard => "standard".into(),
            ControllerSpec::Countdown(t) => format!("countdown:{t}"),
        }
    }
}

impl FromStr for ControllerSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "high-mlp" => Ok(Self::HighMlp),
            "high-search" => Ok(Self::HighSearch),
            "standard" => Ok(Self::Standard),
            _ => match s.strip_prefix("countdown:") {
                Some(t) => match t.parse::<f64>() {
                    Ok(v) if v.is_finite() && (0.0..=4.0).contains(&v) => Ok(Self::Countdown(v)),
                    _ => Err(format!(
                        "controller `{s}`: countdown:T needs T in seconds within [0, 4]"
                    )),
                },
                None => Err(format!(
                    "controller `{s}`: expected high-mlp, high-search, standard or countdown:T"
                )),
            },
        }
    }
}

/// The MLP as a high-level policy: `t_tra = clip(MLP(o), 0, 2T)`.
pub struct MlpHighLevel<'a> {
    policy: &'a MlpPolicy,
    mpc: &'a GateMpc,
}

impl<'a> MlpHighLevel<'a> {
    /// Wraps a trained policy for the MPC `mpc`.
    pub fn new(policy: &'a MlpPolicy, mpc: &'a GateMpc) -> Self {
        Self { policy, mpc }
    }
}

impl HighLevelPolicy for MlpHighLevel<'_> {
    fn decide(&mut self, _t: f64, quad: &State, gate: &GateState) -> Decision {
        let o = observation(&self.mpc.config().pendulum, quad, gate);
        let t_max = self.mpc.config().max_traversal_time();
        let t = self.policy.predict(&o);
        Decision::High {
            traversal_time: if t.is_finite() {
                t.clamp(0.0, t_max)
            } else {
                t_max
            },
        }
    }
}

/// Median and 95th percentile (nearest rank); NaN for an empty sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Quantiles {
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
}

impl Quantiles {
    /// Quantiles of a sample (sorted in place).
    pub fn of(values: &mut [f64]) -> Self {
        if values.is_empty() {
            return Self {
                median: f64::NAN,
                p95: f64::NAN,
            };
        }
        values.sort_by(|a, b| a.total_cmp(b));
        let n = values.len();
        let median = if n % 2 == 1 {
            values[n / 2]
        } else {
            0.5 * (values[n / 2 - 1] + values[n / 2])
        };
        let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n);
        Self {
            median,
            p95: values[rank - 1],
        }
    }
}

/// One controller's statistics over the evaluation's episodes.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ControllerReport {
    /// Controller name.
    pub name: String,
    /// Episodes flown.
    pub episodes: usize,
    /// Fraction of episodes that passed through the gate opening.
    pub pass_rate: f64,
    /// Distance from the gate centre at the crossing \[m\] (episodes that crossed).
    pub miss_m: Quantiles,
    /// Episodes that never crossed the gate plane.
    pub no_crossing: usize,
    /// Crossing time \[s\].
    pub crossing_time_s: Quantiles,
    /// Final distance to the goal hover position \[m\].
    pub final_goal_distance_m: Quantiles,
    /// Fraction of applied input components at a bound (within 1e-6).
    pub at_bounds_fraction: f64,
    /// Steps whose MPC solve failed (fallback applied).
    pub failures: usize,
    /// MPC solve time per step \[ms\].
    pub solve_ms: Quantiles,
    /// Whole-step latency (policy + MPC) \[ms\].
    pub step_ms: Quantiles,
    /// Policy time per step \[ms\].
    pub policy_ms: Quantiles,
}

/// The starts of an evaluation: `episodes` random starts from `seed` (the same for every
/// controller).
pub fn evaluation_starts(
    dist: &StartDistribution,
    seed: u64,
    episodes: usize,
) -> Vec<(State, GateState)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..episodes).map(|_| dist.sample(&mut rng)).collect()
}

/// How the closed loop runs: the simulation, the loop's MPC solver, and the teacher (for
/// `high-search`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClosedLoop {
    /// Simulation settings.
    pub sim: SimConfig,
    /// Settings of the loop's MPC solves.
    pub solver: SolverSettings,
    /// The teacher's settings (Algorithm 1 online).
    pub teacher: TeacherSettings,
}

/// Flies one controller from one start.
pub fn fly(
    mpc: &GateMpc,
    spec: ControllerSpec,
    policy: Option<&MlpPolicy>,
    setup: &ClosedLoop,
    start: (State, GateState),
) -> Result<EpisodeResult, String> {
    let (teacher, sim) = (&setup.teacher, &setup.sim);
    let mut local = mpc.clone();
    let mut solver = mpc
        .solver(setup.solver.clone())
        .map_err(|e| e.to_string())?;
    Ok(match spec {
        ControllerSpec::HighMlp => {
            let p = policy.ok_or("controller high-mlp needs --policy FILE")?;
            let mut hl = MlpHighLevel::new(p, mpc);
            run_episode(&mut local, &mut solver, &mut hl, start, sim)
        }
        ControllerSpec::HighSearch => {
            let mut hl = TeacherPolicy::new(mpc, teacher.clone());
            run_episode(&mut local, &mut solver, &mut hl, start, sim)
        }
        ControllerSpec::Standard => {
            run_episode(&mut local, &mut solver, &mut StandardPolicy, start, sim)
        }
        ControllerSpec::Countdown(t) => {
            let mut hl = CountdownPolicy {
                traversal_instant: t,
            };
            run_episode(&mut local, &mut solver, &mut hl, start, sim)
        }
    })
}

/// Evaluates one controller over `starts`, episodes in parallel on the current rayon pool.
pub fn evaluate(
    mpc: &GateMpc,
    spec: ControllerSpec,
    policy: Option<&MlpPolicy>,
    setup: &ClosedLoop,
    starts: &[(State, GateState)],
    on_episode: &(dyn Fn() + Sync),
) -> Result<(ControllerReport, Vec<EpisodeResult>), String> {
    let episodes: Vec<EpisodeResult> = starts
        .par_iter()
        .map(|s| {
            let r = fly(mpc, spec, policy, setup, *s);
            on_episode();
            r
        })
        .collect::<Result<_, _>>()?;
    Ok((summarize(mpc, spec, &episodes), episodes))
}

/// Statistics of a controller's episodes.
pub fn summarize(
    mpc: &GateMpc,
    spec: ControllerSpec,
    episodes: &[EpisodeResult],
) -> ControllerReport {
    let cfg = mpc.config();
    let mut miss = Vec::new();
    let mut crossing = Vec::new();
    let mut goal = Vec::new();
    let mut solve = Vec::new();
    let mut step = Vec::new();
    let mut policy_ms = Vec::new();
    let (mut passes, mut no_crossing, mut failures, mut at_bound, mut inputs) = (0, 0, 0, 0, 0);
    for ep in episodes {
        match ep.crossing {
            Some(c) => {
                miss.push(c.miss);
                crossing.push(c.time);
                passes += usize::from(c.passed);
            }
            None => no_crossing += 1,
        }
        let d = ((ep.final_quad[0] - cfg.goal[0]).powi(2)
            + (ep.final_quad[1] - cfg.goal[1]).powi(2)
            + (ep.final_quad[2] - cfg.goal[2]).powi(2))
        .sqrt();
        goal.push(d);
        failures += ep.failures;
        for s in &ep.steps {
            let ms = s.solve_time.as_secs_f64() * 1e3;
            let pm = s.policy_time.as_secs_f64() * 1e3;
            solve.push(ms);
            policy_ms.push(pm);
            step.push(ms + pm);
            for i in 0..4 {
                inputs += 1;
                if (s.input[i] - cfg.input_lower[i]).abs() <= 1e-6
                    || (s.input[i] - cfg.input_upper[i]).abs() <= 1e-6
                {
                    at_bound += 1;
                }
            }
        }
    }
    ControllerReport {
        name: spec.name(),
        episodes: episodes.len(),
        pass_rate: passes as f64 / episodes.len().max(1) as f64,
        miss_m: Quantiles::of(&mut miss),
        no_crossing,
        crossing_time_s: Quantiles::of(&mut crossing),
        final_goal_distance_m: Quantiles::of(&mut goal),
        at_bounds_fraction: at_bound as f64 / inputs.max(1) as f64,
        failures,
        solve_ms: Quantiles::of(&mut solve),
        step_ms: Quantiles::of(&mut step),
        policy_ms: Quantiles::of(&mut policy_ms),
    }
}
