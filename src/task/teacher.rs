//! The teacher: Algorithm 1 run online at every control step (docs/problem.md §6), as a high-level policy.
//! Data collection records its decisions; `eval` flies it as the `high-search` controller.

use super::mpc::{GateState, State};
use super::observation::observation;
use super::reward::{RewardKind, ALPHA_BOUNDS, ALPHA_SIGMA0};
use super::smooth_reward::MpcGradientOracle;
use super::track::{TrackDecision, TrackMpc, TrackPolicy, TrackRewardOracle};
use crate::policy::{gradient_search, search, GradientSettings, SearchMethod, SearchSettings};
use crate::solver::{Iterate, SolverSettings};

crate::schema! {
/// Settings of the teacher. Defaults follow the reference code's data collection (N = 15, at
/// most 15 iterations, stop when |mean reward| ≤ 0.001), plus a warm start from the previous step
/// ([`TeacherSettings::warm`]).
/// The configuration file's `[collect.teacher]` table (its step is `simulation.step`, its seed
/// the collection's; the file's parser gives a partial `solver` table the teacher's defaults,
/// serde alone would give it [`SolverSettings::default`]'s).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeacherSettings {
    /// Samples per iteration; an integer in 2..=1000000.
    pub samples: usize,
    /// Iteration limit; an integer in 1..=1000000.
    pub max_iterations: usize,
    /// Stop when |mean reward| ≤ this; finite, >= 0.
    pub reward_tol: f64,
    /// Weight temperature β0; finite, > 0.
    pub beta0: f64,
    /// Cold initial mean of t_tra \[s\]; in [0, 2T] (2T = 2·horizon·dt).
    pub mu0: f64,
    /// Cold initial variance of t_tra \[s²\]; finite, > 0.
    pub sigma0: f64,
    /// Start each step's search from the previous step's result (mean minus the elapsed time,
    /// variance [`TeacherSettings::warm_sigma0`]) and its plan; stop when μ moves less than
    /// [`TeacherSettings::warm_mu_tol`]. True or false.
    pub warm: bool,
    /// Variance of a warm-started search \[s²\]; finite, > 0.
    pub warm_sigma0: f64,
    /// Mean-change stopping tolerance of a warm-started search \[s\]; finite, > 0.
    pub warm_mu_tol: f64,
    /// Past the gate (observation `o_x ≥` this \[m\]) the search is skipped and `t_tra = 2T`
    /// is used; finite.
    pub past_gate: f64,
    /// Also decide the weight's spread α at every step, within \[1, 50\]: the decision is
    /// `(t_tra, α)`, searched from the MPC's α (cold) or the previous step's (warm), and the
    /// MPC weighs with the α decided. The single gate's teacher only (a track's online search
    /// decides the traversal times). True or false (default false: the MPC's α).
    pub search_alpha: bool,
    /// With `search_alpha`: variance of α in a cold search; finite, > 0.
    pub alpha_sigma0: f64,
    /// With `search_alpha`: variance of α in a warm-started search; finite, > 0.
    pub warm_alpha_sigma0: f64,
    /// Reward: "paper" or "reference" (Algorithm 1; the gradient method climbs the smooth
    /// reward).
    pub reward: RewardKind,
    /// How each step's decision is searched: "wml" (Algorithm 1) or "gradient" (gradient
    /// ascent of the smooth reward through the MPC's sensitivities: a multi-start search at the
    /// first step, then from the previous decision minus the elapsed time).
    pub method: SearchMethod,
    /// Settings of the search's MPC solves (the same keys as `[solver]`, missing keys taking
    /// these defaults): tolerance 1e-4 (the reward depends on planned positions, which this
    /// fixes to far better than a millimetre) and at most 30 iterations (a solve that needs
    /// more is scored as a failure rather than slowing the whole collection).
    pub solver: SolverSettings,
    /// Seed of the searches (each step's search gets its own stream).
    #[serde(skip)]
    pub seed: u64,
    /// Control step \[s\] (the warm mean moves back by this much each step).
    #[serde(skip)]
    pub step: f64,
}
}

use super::track::smooth_reward::WARM_GRADIENT_EVALUATIONS;

impl TeacherSettings {
    /// Checks the ranges documented on the fields (the bounds of `mu0` depend on the MPC's
    /// horizon: the configuration's check).
    pub fn validate(&self) -> Result<(), crate::param::ParamError> {
        use crate::param::{count, finite, non_negative, positive, variance};
        count("samples", self.samples as u64, 2, 1_000_000)?;
        count("max_iterations", self.max_iterations as u64, 1, 1_000_000)?;
        non_negative("reward_tol", self.reward_tol)?;
        positive("beta0", self.beta0)?;
        finite("mu0", self.mu0)?;
        variance("sigma0", self.sigma0)?;
        variance("warm_sigma0", self.warm_sigma0)?;
        positive("warm_mu_tol", self.warm_mu_tol)?;
        finite("past_gate", self.past_gate)?;
        positive("alpha_sigma0", self.alpha_sigma0)?;
        positive("warm_alpha_sigma0", self.warm_alpha_sigma0)?;
        self.solver.validate().map_err(|e| e.within("solver"))
    }
}

impl Default for TeacherSettings {
    fn default() -> Self {
        Self {
            samples: 15,
            max_iterations: 15,
            reward_tol: 1e-3,
            beta0: 3.0,
            mu0: 0.5,
            sigma0: 100.0,
            warm: true,
            warm_sigma0: 0.04,
            warm_mu_tol: 0.005,
            past_gate: 0.2,
            search_alpha: false,
            alpha_sigma0: ALPHA_SIGMA0,
            warm_alpha_sigma0: 4.0,
            reward: RewardKind::Paper,
            method: SearchMethod::Wml,
            solver: SolverSettings::default()
                .with_tolerance(1e-4)
                .with_acceptable_tolerance(1e-3)
                .with_max_iterations(30),
            seed: 0,
            step: 0.02,
        }
    }
}

/// What the last decision cost.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TeacherStats {
    /// MPC solves of all searches so far.
    pub solves: usize,
    /// Samples whose MPC solve failed so far (scored with the worst reward of their batch).
    pub failures: usize,
    /// Newton iterations of those solves.
    pub iterations: usize,
    /// Searches run (steps before the gate).
    pub searches: usize,
    /// Searches that found all rewards equal (label from the planned passing node).
    pub equal_rewards: usize,
    /// Searches in which every sample failed (the previous decision was kept).
    pub failed_searches: usize,
    /// The searches' distinct MPC solves by how they ended (after the cold restart of a
    /// failed one).
    pub statuses: crate::solver::StatusCounts,
    /// Search solves that failed and converged when restarted cold with the default settings.
    pub recovered: usize,
}

/// Algorithm 1 at every step, as a high-level policy of the one-gate track ([`TrackPolicy`]).
pub struct TeacherPolicy {
    mpc: TrackMpc,
    settings: TeacherSettings,
    previous: Option<(f64, Iterate<10, 4>)>,
    /// The α of the last decision (`search_alpha` only).
    previous_alpha: Option<f64>,
    step_index: u64,
    stats: TeacherStats,
    /// The gradient method's oracle, kept across steps for its workspaces.
    gradient: Option<MpcGradientOracle>,
}

impl TeacherPolicy {
    /// A teacher over the one-gate MPC `mpc` (cloned).
    pub fn new(mpc: &TrackMpc, settings: TeacherSettings) -> Self {
        Self {
            mpc: mpc.clone(),
            settings,
            previous: None,
            previous_alpha: None,
            step_index: 0,
            stats: TeacherStats::default(),
            gradient: None,
        }
    }

    /// Costs so far.
    pub fn stats(&self) -> TeacherStats {
        self.stats
    }

    /// The longest traversal time, `2T`.
    pub fn max_traversal_time(&self) -> f64 {
        self.mpc.config().max_traversal_time()
    }

    /// Runs the search of `method` from `(quad, gate)` with the given start; returns `t_tra*`.
    fn search_from(&mut self, quad: &State, gate: &GateState, warm: bool) -> Option<f64> {
        match self.settings.method {
            SearchMethod::Wml => self.wml_search(quad, gate, warm),
            SearchMethod::Gradient => self.gradient_search(quad, gate, warm),
        }
    }

    /// The gradient method: multi-start ascent cold, else a few steps from the previous
    /// decision minus the elapsed time. All-equal rewards (no plan reaches the gate) take the
    /// passing-node label, as Algorithm 1's all-equal batches do ([`Self::conclude`]).
    fn gradient_search(&mut self, quad: &State, gate: &GateState, warm: bool) -> Option<f64> {
        let alpha_bounds = self.settings.search_alpha.then_some(ALPHA_BOUNDS);
        let mut oracle = self.gradient.take().unwrap_or_else(|| {
            let solver = self.settings.solver.clone();
            MpcGradientOracle::new(&self.mpc, solver, *quad, &[*gate], 0, alpha_bounds)
        });
        oracle.set_start(*quad, &[*gate], 0);
        let before = (oracle.solves(), oracle.failures(), oracle.iterations());
        let statuses_before = oracle.statuses();
        let recovered_before = oracle.recovered();
        let s = &self.settings;
        let settings = match (&self.previous, warm) {
            (Some((mu, it)), true) => {
                let mu0 = (mu - s.step).clamp(0.0, self.max_traversal_time());
                let mut it = it.clone();
                it.shift(s.step / self.mpc.config().dt);
                let from = self.with_alpha(mu0, true);
                oracle.seed_warm_start(from.clone(), it);
                GradientSettings {
                    from: Some(from),
                    first_step: Some(s.step),
                    max_evaluations: WARM_GRADIENT_EVALUATIONS,
                    ..GradientSettings::default()
                }
            }
            _ => GradientSettings {
                initial: self.with_alpha(0.0, false)[1..].to_vec(),
                ..GradientSettings::default()
            },
        };
        let result = gradient_search(&oracle, &settings);
        self.stats.solves += oracle.solves() - before.0;
        self.stats.failures += oracle.failures() - before.1;
        self.stats.iterations += oracle.iterations() - before.2;
        self.stats
            .statuses
            .merge(&oracle.statuses().since(&statuses_before));
        self.stats.recovered += oracle.recovered() - recovered_before;
        self.stats.searches += 1;
        let nearest = result
            .as_ref()
            .ok()
            .and_then(|r| oracle.nearest_solution(&r.z));
        self.gradient = Some(oracle);
        let Ok(result) = result else {
            self.stats.failed_searches += 1;
            return None;
        };
        self.keep_alpha(&result.z);
        let scored: Vec<(f64, f64)> = result
            .records
            .iter()
            .filter_map(|r| r.reward.map(|v| (r.z[0], v)))
            .collect();
        Some(self.conclude(result.z[0], &scored, nearest))
    }

    /// The label of a finished search at `t_tra` whose last batch scored `scored` (decision,
    /// reward): when two decisions or more score all alike (every plan the same) the reference
    /// code's passing-node label instead. One decision alone says nothing of the reward's
    /// slope: a warm gradient search that starts on the bound `t_tra = 0` with its gradient
    /// pointing out stops after that one evaluation, and its label is that bound. Keeps the
    /// decision and the plan `nearest` to it for the next step's warm start.
    fn conclude(
        &mut self,
        mut t_tra: f64,
        scored: &[(f64, f64)],
        nearest: Option<(Vec<f64>, Iterate<10, 4>)>,
    ) -> f64 {
        let (lo, hi) = scored
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (_, r)| {
                (a.min(*r), b.max(*r))
            });
        let two_decisions = scored.iter().any(|(z, _)| *z != scored[0].0);
        if two_decisions && hi - lo <= 1e-12 {
            self.stats.equal_rewards += 1;
            if let Some((_, it)) = &nearest {
                t_tra = self.passing_label(it);
            }
        }
        if let Some((_, it)) = nearest {
            self.previous = Some((t_tra, it));
        }
        t_tra
    }

    /// The reference code's label when every plan is the same: the node after the one where
    /// the plan reaches the gate plane.
    fn passing_label(&self, it: &Iterate<10, 4>) -> f64 {
        let plane = self.mpc.track().gates[0].plane();
        let j_pass =
            it.x.iter()
                .position(|x| x[0] >= plane)
                .unwrap_or(it.x.len() - 1);
        (j_pass as f64 + 1.0) * self.mpc.config().dt
    }

    /// Algorithm 1 from `(quad, gate)` with the given start; returns `t_tra*`.
    fn wml_search(&mut self, quad: &State, gate: &GateState, warm: bool) -> Option<f64> {
        let s = &self.settings;
        let mut episode =
            TrackRewardOracle::new(&self.mpc, s.solver.clone(), *quad, &[*gate], 0, s.reward);
        if s.search_alpha {
            episode = episode.with_alpha(ALPHA_BOUNDS);
        }
        let (mu0, sigma0, mu_tol) = match (&self.previous, warm) {
            (Some((mu, it)), true) => {
                let mu0 = (mu - s.step).clamp(0.0, self.max_traversal_time());
                let mut it = it.clone();
                it.shift(s.step / self.mpc.config().dt);
                let mu0 = self.with_alpha(mu0, true);
                episode.seed_warm_start(mu0.clone(), it);
                let sigma0 = [s.warm_sigma0, s.warm_alpha_sigma0];
                (mu0, sigma0, Some(s.warm_mu_tol))
            }
            _ => (
                self.with_alpha(s.mu0, false),
                [s.sigma0, s.alpha_sigma0],
                None,
            ),
        };
        let s = &self.settings;
        let settings = SearchSettings {
            samples: s.samples,
            beta0: s.beta0,
            sigma0: crate::policy::diagonal(&sigma0[..mu0.len()]),
            mu0,
            max_iterations: s.max_iterations,
            reward_tol: Some(s.reward_tol),
            mu_tol,
            seed: s
                .seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(self.step_index),
            ..SearchSettings::default()
        };
        let result = search(&episode, &settings);
        self.stats.solves += episode.distinct_solves();
        self.stats.failures += episode.failures();
        self.stats.iterations += episode.iterations();
        self.stats.statuses.merge(&episode.statuses());
        self.stats.recovered += episode.recovered();
        self.stats.searches += 1;
        let result = match result {
            Ok(r) => r,
            Err(_) => {
                self.stats.failed_searches += 1;
                return None;
            }
        };
        self.keep_alpha(&result.mu);
        let nearest = episode.nearest_solution(&result.mu);
        let scored: Vec<(f64, f64)> = result.iterations.last().map_or(Vec::new(), |l| {
            l.samples
                .iter()
                .map(|z| z[0])
                .zip(l.rewards.iter().copied())
                .collect()
        });
        Some(self.conclude(result.mu[0], &scored, nearest))
    }

    /// The search's start `t_tra`, then (`search_alpha` only) α: the previous decision's when
    /// `warm` and there is one, else the MPC's.
    fn with_alpha(&self, t_tra: f64, warm: bool) -> Vec<f64> {
        if !self.settings.search_alpha {
            return vec![t_tra];
        }
        let own = self.mpc.config().alpha;
        let alpha = if warm { self.previous_alpha } else { None };
        vec![
            t_tra,
            alpha.unwrap_or(own).clamp(ALPHA_BOUNDS.0, ALPHA_BOUNDS.1),
        ]
    }

    /// Keeps a search's α (`search_alpha` only: the decision's second coordinate).
    fn keep_alpha(&mut self, z: &[f64]) {
        if let Some(&alpha) = z.get(1) {
            self.previous_alpha = Some(alpha.clamp(ALPHA_BOUNDS.0, ALPHA_BOUNDS.1));
        }
    }

    /// The teacher's search from a full (cold) restart at this state, with `method` (`None`:
    /// the teacher's own), for checking its labels; the teacher's state and statistics are
    /// left as they were.
    pub fn cold_label(
        &mut self,
        quad: &State,
        gate: &GateState,
        method: Option<SearchMethod>,
    ) -> Option<f64> {
        let saved = (self.previous.take(), self.previous_alpha);
        let (stats, own) = (self.stats, self.settings.method);
        self.settings.method = method.unwrap_or(own);
        let t = self.search_from(quad, gate, false);
        self.settings.method = own;
        (self.previous, self.previous_alpha) = saved;
        self.stats = stats;
        t
    }
}

impl TrackPolicy for TeacherPolicy {
    /// The search runs on the teacher's own MPC (its gate the configuration's, not an
    /// estimate the controller's MPC may hold); `gates[0]` is the gate.
    fn decide(
        &mut self,
        _mpc: &TrackMpc,
        _t: f64,
        quad: &State,
        gates: &[GateState],
        _next: usize,
    ) -> TrackDecision {
        let gate = &gates[0];
        let o = observation(&self.mpc.config().pendulum, quad, gate);
        let t_max = self.max_traversal_time();
        let t_tra = if o[0] >= self.settings.past_gate {
            self.previous = None;
            self.previous_alpha = None;
            t_max
        } else {
            let warm = self.settings.warm;
            match self.search_from(quad, gate, warm) {
                Some(t) => t,
                // Every sample failed: keep the previous decision, counted down.
                None => self
                    .previous
                    .as_ref()
                    .map(|(mu, _)| (mu - self.settings.step).max(0.0))
                    .unwrap_or(self.settings.mu0),
            }
        };
        self.step_index += 1;
        let decision = TrackDecision::high(&[t_tra]);
        match self.previous_alpha {
            Some(alpha) => decision.with_alpha(alpha),
            None => decision,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::{Case, MpcConfig};

    /// Three steps of the teacher from the fixed start, each a step of `s.step` further on.
    fn decisions(settings: &TeacherSettings, threads: usize) -> Vec<TrackDecision> {
        let mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let case = Case::fixed_start();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut teacher = TeacherPolicy::new(&mpc, settings.clone());
            (0..3)
                .map(|k| {
                    let t = k as f64 * settings.step;
                    teacher.decide(&mpc, t, &case.quad, &[case.gate], 0)
                })
                .collect()
        })
    }

    /// With `search_alpha` every decision carries an α within the bounds, from either method,
    /// and the decisions do not depend on the thread count; without it there is none.
    #[test]
    fn the_teacher_decides_alpha_only_when_asked_and_within_its_bounds() {
        let fast = TeacherSettings {
            samples: 8,
            max_iterations: 4,
            ..TeacherSettings::default()
        };
        assert!(decisions(&fast, 1).iter().all(|d| d.alpha().is_none()));
        for method in [SearchMethod::Wml, SearchMethod::Gradient] {
            let s = TeacherSettings {
                search_alpha: true,
                method,
                ..fast.clone()
            };
            let one = decisions(&s, 1);
            for d in &one {
                let alpha = d.alpha().expect("an α decided");
                assert!(
                    (ALPHA_BOUNDS.0..=ALPHA_BOUNDS.1).contains(&alpha),
                    "{alpha}"
                );
                assert!(d.traversal_time().is_some_and(f64::is_finite));
            }
            assert_eq!(one, decisions(&s, 2), "{method:?}");
        }
    }
}
