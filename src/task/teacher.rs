//! The teacher: Algorithm 1 run online (docs/problem.md §6), as a high-level policy of any
//! track. Data collection records its decisions; `eval` flies it as the `high-search` controller.

use super::mpc::{GateState, State};
use super::reward::{RewardKind, ALPHA_BOUNDS, ALPHA_SIGMA0};
use super::smooth_reward::{
    track_gradient_search, MpcGradientOracle, COLD_GRADIENT_EVALUATIONS, WARM_GRADIENT_EVALUATIONS,
};
use super::track::{
    track_search, HeuristicPolicy, TrackDecision, TrackMpc, TrackPolicy, TrackRewardOracle,
    TrackSearchSettings,
};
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
    /// `(t_tra, α)` (on a track the traversal times of the gates ahead, then α), searched from
    /// the MPC's α (cold) or the previous step's (warm), and the MPC weighs with the α decided.
    /// True or false (default false: the MPC's α).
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

impl TeacherSettings {
    /// The same settings for a track's teacher: its searches solve with the closed loop's
    /// solver settings `loop_solver`, as a track's search always has. The teacher's own
    /// iteration limit (30) was chosen for the single gate's 50 nodes; a track's horizon is
    /// longer (mg2: 75).
    pub fn for_track(self, loop_solver: &SolverSettings) -> Self {
        Self {
            solver: loop_solver.clone(),
            ..self
        }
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

/// Where a search starts when there is no previous decision to continue.
#[derive(Clone, Debug, PartialEq)]
pub enum ColdStart {
    /// Algorithm 1 from [`TeacherSettings::mu0`] and [`TeacherSettings::sigma0`] for every gate
    /// ahead (the paper's single gate; the gradient method's grid of starts).
    Mean,
    /// The multi-start track search ([`track_search`], or [`track_gradient_search`] with the
    /// gradient method) from its starts around the heuristic's times: a track's reward has
    /// several maxima in more than one dimension.
    MultiStart {
        /// The starts and the cold search's own settings (its seed is the teacher's, per step).
        search: TrackSearchSettings,
        /// The heuristic whose times the starts are placed around (and the fallback when
        /// every sample of a first search fails).
        heuristic: HeuristicPolicy,
    },
}

/// The last decision a search made, for the next step's warm start.
struct Previous {
    /// Its first gate.
    first: usize,
    /// Its traversal times, one per gate ahead from `first`.
    times: Vec<f64>,
    /// When it was made \[s\].
    t: f64,
    /// The plan nearest to it.
    plan: Option<Iterate<10, 4>>,
}

/// `high-search` and the data collection's teacher on every task: Algorithm 1 (or the
/// gradient method) run online. The first search (and any without a previous decision to
/// continue) starts cold ([`ColdStart`]); after it, every `every`-th step a warm search starts
/// from the last decision counted down by the time elapsed, its plan shifted
/// ([`TeacherSettings::warm`]), and in between the last decision is counted down. A crossed
/// gate's time is dropped and the others continue; past the gate (observation
/// `o_x ≥` [`TeacherSettings::past_gate`]) the search is skipped. The searches run on the MPC
/// the controller flies with at that step (its estimates, when it has estimators), with the
/// teacher's own solver settings.
pub struct TeacherPolicy {
    settings: TeacherSettings,
    cold: ColdStart,
    every: usize,
    previous: Option<Previous>,
    /// The α of the last decision (`search_alpha` only).
    previous_alpha: Option<f64>,
    step_index: u64,
    stats: TeacherStats,
    /// The gradient method's oracle, kept across steps for its workspaces.
    gradient: Option<MpcGradientOracle>,
}

/// What one search returned: the decision (times, then α when searched), the last batch's
/// scored (first time, reward) pairs and the plan nearest to the decision.
type Found = (Vec<f64>, Vec<(f64, f64)>, Option<Iterate<10, 4>>);

impl TeacherPolicy {
    /// The teacher of the paper's single gate: a cold search from the settings' mean, a search
    /// at every step.
    pub fn new(settings: TeacherSettings) -> Self {
        Self {
            settings,
            cold: ColdStart::Mean,
            every: 1,
            previous: None,
            previous_alpha: None,
            step_index: 0,
            stats: TeacherStats::default(),
            gradient: None,
        }
    }

    /// The same teacher with a track's cold start ([`ColdStart::MultiStart`] around the
    /// default heuristic's times; with `search_alpha` every start holds the MPC's α) and a
    /// search every `every` steps (at least 1). A track's teacher takes
    /// [`TeacherSettings::for_track`].
    pub fn with_multi_start(mut self, search: TrackSearchSettings, every: usize) -> Self {
        self.cold = ColdStart::MultiStart {
            search,
            heuristic: HeuristicPolicy::default(),
        };
        self.every = every.max(1);
        self
    }

    /// Costs so far.
    pub fn stats(&self) -> TeacherStats {
        self.stats
    }

    /// The cold search's α (`search_alpha` only): the MPC's, within the bounds.
    fn cold_alpha(&self, mpc: &TrackMpc) -> Option<f64> {
        let own = mpc.config().alpha.clamp(ALPHA_BOUNDS.0, ALPHA_BOUNDS.1);
        self.settings.search_alpha.then_some(own)
    }

    /// The time from the last decision to `t`. In a regular loop that is a whole number of
    /// control periods ([`TeacherSettings::step`]), taken as exactly that: `t − t₀` itself
    /// carries the rounding of both times.
    fn elapsed(&self, t: f64) -> f64 {
        let Some(p) = self.previous.as_ref() else {
            return 0.0;
        };
        let (dt, step) = (t - p.t, self.settings.step);
        let periods = (dt / step).round();
        if (dt - periods * step).abs() <= 1e-9 * step.max(dt.abs()) {
            periods * step
        } else {
            dt
        }
    }

    /// The last decision's times for the gates from `next` on, counted down to `t` (`None`: no
    /// decision, or not one for these `dim` gates).
    fn counted_down(&self, t: f64, next: usize, dim: usize) -> Option<Vec<f64>> {
        let p = self.previous.as_ref()?;
        let skip = next.checked_sub(p.first)?;
        let elapsed = self.elapsed(t);
        let left: Vec<f64> = p
            .times
            .iter()
            .skip(skip)
            .map(|v| (v - elapsed).max(0.0))
            .collect();
        (left.len() == dim).then_some(left)
    }

    /// The warm start from the last decision: its times counted down (clamped to `[0, 2T]`),
    /// then α, and its plan shifted by the time elapsed.
    fn warm_start(
        &self,
        mpc: &TrackMpc,
        t: f64,
        next: usize,
        dim: usize,
    ) -> Option<(Vec<f64>, Option<Iterate<10, 4>>)> {
        let p = self.previous.as_ref()?;
        let t_max = mpc.config().max_traversal_time();
        let times = self.counted_down(t, next, dim)?;
        let times = times.iter().map(|v| v.min(t_max)).collect();
        let plan = p.plan.clone().map(|mut it| {
            it.shift(self.elapsed(t) / mpc.config().dt);
            it
        });
        Some((self.with_alpha(mpc, times, true), plan))
    }

    /// The cold search's centre: the settings' mean for every gate ahead, or the heuristic's
    /// times.
    fn cold_times(
        &self,
        mpc: &TrackMpc,
        quad: &State,
        gates: &[GateState],
        next: usize,
        dim: usize,
    ) -> Vec<f64> {
        match &self.cold {
            ColdStart::Mean => vec![self.settings.mu0; dim],
            ColdStart::MultiStart { heuristic, .. } => heuristic.times(mpc, quad, gates, next),
        }
    }

    /// `times`, then (`search_alpha` only) α: the previous decision's when `warm` and there is
    /// one, else the MPC's.
    fn with_alpha(&self, mpc: &TrackMpc, mut times: Vec<f64>, warm: bool) -> Vec<f64> {
        // The previous α is kept within the bounds.
        let previous = if warm { self.previous_alpha } else { None };
        times.extend(self.cold_alpha(mpc).map(|own| previous.unwrap_or(own)));
        times
    }

    /// This step's seed of the searches (each step its own stream).
    fn step_seed(&self) -> u64 {
        self.settings
            .seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(self.step_index)
    }

    /// One search from `(quad, gates)` with gates `next..` ahead, warm when `warm` and there is
    /// a decision to continue; the decision (times, then α), or `None` when every sample failed.
    fn search_from(
        &mut self,
        mpc: &TrackMpc,
        t: f64,
        quad: &State,
        gates: &[GateState],
        next: usize,
        warm: bool,
    ) -> Option<Vec<f64>> {
        let dim = mpc.decision_dim(next);
        let from = if warm {
            self.warm_start(mpc, t, next, dim)
        } else {
            None
        };
        let found = match self.settings.method {
            SearchMethod::Wml => self.wml_search(mpc, quad, gates, next, from),
            SearchMethod::Gradient => {
                // At most the time elapsed (a step of the decision's own countdown); a first
                // decision at an unchanged time takes one control period.
                let elapsed = self.elapsed(t);
                let first_step = if elapsed > 0.0 {
                    elapsed
                } else {
                    self.settings.step
                };
                self.gradient_search(mpc, quad, gates, next, from, first_step)
            }
        };
        self.stats.searches += 1;
        let Some((z, scored, nearest)) = found else {
            self.stats.failed_searches += 1;
            return None;
        };
        if self.settings.search_alpha {
            if let Some(&alpha) = z.get(dim) {
                self.previous_alpha = Some(alpha.clamp(ALPHA_BOUNDS.0, ALPHA_BOUNDS.1));
            }
        }
        let mut times = z[..dim.min(z.len())].to_vec();
        self.conclude(mpc, t, next, &mut times, &scored, nearest);
        Some(times)
    }

    /// Algorithm 1: warm from `from` (a decision and its plan) or cold.
    fn wml_search(
        &mut self,
        mpc: &TrackMpc,
        quad: &State,
        gates: &[GateState],
        next: usize,
        from: Option<(Vec<f64>, Option<Iterate<10, 4>>)>,
    ) -> Option<Found> {
        let s = &self.settings;
        let mut oracle =
            TrackRewardOracle::new(mpc, s.solver.clone(), *quad, gates, next, s.reward);
        if self.settings.search_alpha {
            oracle = oracle.with_alpha(ALPHA_BOUNDS);
        }
        let dim = mpc.decision_dim(next);
        let seed = self.step_seed();
        // Algorithm 1 from one mean: the last decision's (with the warm variances and stopping
        // tolerance) or, cold, the settings'.
        let algorithm1 = |mu0: Vec<f64>, (times, alpha): (f64, f64), mu_tol: Option<f64>| {
            let mut variances = vec![times; dim];
            variances.push(alpha);
            let settings = SearchSettings {
                samples: s.samples,
                beta0: s.beta0,
                sigma0: crate::policy::diagonal(&variances[..mu0.len()]),
                mu0,
                max_iterations: s.max_iterations,
                reward_tol: Some(s.reward_tol),
                mu_tol,
                seed,
                ..SearchSettings::default()
            };
            search(&oracle, &settings).map(|r| (r.mu.clone(), last_batch(&r)))
        };
        let result = match (from, &self.cold) {
            (Some((mu0, plan)), _) => {
                if let Some(plan) = plan {
                    oracle.seed_warm_start(mu0.clone(), plan);
                }
                let variances = (s.warm_sigma0, s.warm_alpha_sigma0);
                algorithm1(mu0, variances, Some(s.warm_mu_tol))
            }
            (None, ColdStart::Mean) => {
                let mu0 = self.with_alpha(mpc, self.cold_times(mpc, quad, gates, next, dim), false);
                algorithm1(mu0, (s.sigma0, s.alpha_sigma0), None)
            }
            (None, ColdStart::MultiStart { search, heuristic }) => {
                let settings = TrackSearchSettings {
                    seed,
                    ..search.clone()
                };
                let heuristic = heuristic.times(mpc, quad, gates, next);
                let alpha = self.cold_alpha(mpc).map(|a| (a, s.alpha_sigma0));
                track_search(&oracle, &settings, &heuristic, alpha).map(|r| (r.mu, Vec::new()))
            }
        };
        let s = &mut self.stats;
        s.solves += oracle.distinct_solves();
        s.failures += oracle.failures();
        s.iterations += oracle.iterations();
        s.statuses.merge(&oracle.statuses());
        s.recovered += oracle.recovered();
        let (z, scored) = result.ok()?;
        let nearest = oracle.nearest_solution(&z).map(|(_, it)| it);
        Some((z, scored, nearest))
    }

    /// The gradient method: from `from` a few steps of ascent (the first at most
    /// `first_step`), cold a multi-start ascent (the grid of starts, or the track's starts).
    fn gradient_search(
        &mut self,
        mpc: &TrackMpc,
        quad: &State,
        gates: &[GateState],
        next: usize,
        from: Option<(Vec<f64>, Option<Iterate<10, 4>>)>,
        first_step: f64,
    ) -> Option<Found> {
        let alpha_bounds = self.settings.search_alpha.then_some(ALPHA_BOUNDS);
        let solver = &self.settings.solver;
        let oracle = match self.gradient.take() {
            Some(mut o) => {
                o.set_problem(mpc, *quad, gates, next);
                o
            }
            None => MpcGradientOracle::new(mpc, solver.clone(), *quad, gates, next, alpha_bounds),
        };
        let dim = mpc.decision_dim(next);
        let before = (oracle.solves(), oracle.failures(), oracle.iterations());
        let statuses_before = oracle.statuses();
        let recovered_before = oracle.recovered();
        let result = match (from, &self.cold) {
            (Some((z0, plan)), _) => {
                if let Some(plan) = plan {
                    oracle.seed_warm_start(z0.clone(), plan);
                }
                let settings = GradientSettings {
                    initial: z0[1..].to_vec(),
                    from: Some(z0),
                    first_step: Some(first_step),
                    max_evaluations: WARM_GRADIENT_EVALUATIONS,
                    ..GradientSettings::default()
                };
                gradient_search(&oracle, &settings)
            }
            (None, ColdStart::Mean) => {
                let z0 = self.with_alpha(mpc, self.cold_times(mpc, quad, gates, next, dim), false);
                let settings = GradientSettings {
                    initial: z0[1..].to_vec(),
                    ..GradientSettings::default()
                };
                gradient_search(&oracle, &settings)
            }
            (None, ColdStart::MultiStart { search, heuristic }) => {
                let heuristic = heuristic.times(mpc, quad, gates, next);
                let alpha = self.cold_alpha(mpc);
                let evaluations = COLD_GRADIENT_EVALUATIONS;
                track_gradient_search(&oracle, search, &heuristic, evaluations, alpha)
            }
        };
        let s = &mut self.stats;
        s.solves += oracle.solves() - before.0;
        s.failures += oracle.failures() - before.1;
        s.iterations += oracle.iterations() - before.2;
        s.statuses.merge(&oracle.statuses().since(&statuses_before));
        s.recovered += oracle.recovered() - recovered_before;
        let found = result.ok().map(|r| {
            let nearest = oracle.nearest_solution(&r.z).map(|(_, it)| it);
            let scored = r
                .records
                .iter()
                .filter_map(|c| c.reward.map(|v| (c.z[0], v)))
                .collect();
            (r.z, scored, nearest)
        });
        self.gradient = Some(oracle);
        found
    }

    /// Finishes a search at `times` whose last batch scored `scored` (first time, reward):
    /// when two decisions or more score all alike (every plan the same) the first time is the
    /// reference code's passing-node label instead. One decision alone says nothing of the
    /// reward's slope: a warm gradient search that starts on the bound `t_tra = 0` with its
    /// gradient pointing out stops after that one evaluation, and its label is that bound.
    /// Keeps the decision and its plan `nearest` for the next step's warm start.
    fn conclude(
        &mut self,
        mpc: &TrackMpc,
        t: f64,
        next: usize,
        times: &mut [f64],
        scored: &[(f64, f64)],
        nearest: Option<Iterate<10, 4>>,
    ) {
        let (lo, hi) = scored
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (_, r)| {
                (a.min(*r), b.max(*r))
            });
        let two_decisions = scored.iter().any(|(z, _)| *z != scored[0].0);
        if two_decisions && hi - lo <= 1e-12 {
            self.stats.equal_rewards += 1;
            if let (Some(it), Some(first)) = (&nearest, times.first_mut()) {
                *first = passing_label(mpc, next, it);
            }
        }
        self.previous = Some(Previous {
            first: next,
            times: times.to_vec(),
            t,
            plan: nearest,
        });
    }

    /// The teacher's search from a full (cold) restart at this state, with `method` (`None`:
    /// the teacher's own), for checking its labels: the first gate's time. The teacher's state
    /// and statistics are left as they were.
    pub fn cold_label(
        &mut self,
        mpc: &TrackMpc,
        t: f64,
        quad: &State,
        gates: &[GateState],
        next: usize,
        method: Option<SearchMethod>,
    ) -> Option<f64> {
        let saved = (self.previous.take(), self.previous_alpha, self.stats);
        let own = self.settings.method;
        self.settings.method = method.unwrap_or(own);
        let times = self.search_from(mpc, t, quad, gates, next, false);
        self.settings.method = own;
        (self.previous, self.previous_alpha, self.stats) = saved;
        times.and_then(|times| times.first().copied())
    }
}

/// The last batch's (first coordinate, reward) pairs of Algorithm 1.
fn last_batch(r: &crate::policy::SearchResult) -> Vec<(f64, f64)> {
    r.iterations.last().map_or(Vec::new(), |l| {
        l.samples
            .iter()
            .map(|z| z[0])
            .zip(l.rewards.iter().copied())
            .collect()
    })
}

/// The reference code's label when every plan is the same: the node after the one where the
/// plan reaches gate `next`'s plane.
fn passing_label(mpc: &TrackMpc, next: usize, it: &Iterate<10, 4>) -> f64 {
    let plane = mpc.track().gates[next].plane();
    let j_pass =
        it.x.iter()
            .position(|x| x[0] >= plane)
            .unwrap_or(it.x.len() - 1);
    (j_pass as f64 + 1.0) * mpc.config().dt
}

impl TrackPolicy for TeacherPolicy {
    fn decide(
        &mut self,
        mpc: &TrackMpc,
        t: f64,
        quad: &State,
        gates: &[GateState],
        next: usize,
    ) -> TrackDecision {
        let step = self.step_index;
        let Some(gate) = mpc.track().gates.get(next) else {
            self.step_index += 1;
            return TrackDecision::high(&[]);
        };
        let dim = mpc.decision_dim(next);
        let t_max = mpc.config().max_traversal_time();
        let past = quad[0] - gate.position(&gates[next])[0] >= self.settings.past_gate;
        let counted_down = self.counted_down(t, next, dim);
        let times = if past {
            self.previous = None;
            self.previous_alpha = None;
            vec![t_max; dim]
        } else if let (Some(times), false) = (&counted_down, step.is_multiple_of(self.every as u64))
        {
            times.clone()
        } else {
            let warm = self.settings.warm;
            match self.search_from(mpc, t, quad, gates, next, warm) {
                Some(t) => t,
                // Every sample failed: the previous decision counted down, or the cold
                // search's centre.
                None => {
                    counted_down.unwrap_or_else(|| self.cold_times(mpc, quad, gates, next, dim))
                }
            }
        };
        self.step_index += 1;
        let decision = TrackDecision::high(&times);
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

    /// Three steps of the teacher from the fixed start, each a step of `s.step` further on;
    /// the decisions and the teacher's costs.
    fn decisions(settings: &TeacherSettings, threads: usize) -> (Vec<TrackDecision>, TeacherStats) {
        let mpc = TrackMpc::single_gate(&MpcConfig::default()).unwrap();
        let case = Case::fixed_start();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut teacher = TeacherPolicy::new(settings.clone());
            let decided = (0..3)
                .map(|k| {
                    let t = k as f64 * settings.step;
                    teacher.decide(&mpc, t, &case.quad, &[case.gate], 0)
                })
                .collect();
            (decided, teacher.stats())
        })
    }

    /// With `search_alpha` every decision carries an α within the bounds, from either method
    /// (the warm steps' searches succeed: the gradient method's warm start carries α), and the
    /// decisions do not depend on the thread count; without it there is none.
    #[test]
    fn the_teacher_decides_alpha_only_when_asked_and_within_its_bounds() {
        let fast = TeacherSettings {
            samples: 8,
            max_iterations: 4,
            ..TeacherSettings::default()
        };
        assert!(decisions(&fast, 1).0.iter().all(|d| d.alpha().is_none()));
        for method in [SearchMethod::Wml, SearchMethod::Gradient] {
            let s = TeacherSettings {
                search_alpha: true,
                method,
                ..fast.clone()
            };
            let (one, stats) = decisions(&s, 1);
            assert_eq!(
                (stats.searches, stats.failed_searches),
                (3, 0),
                "{method:?}"
            );
            for d in &one {
                let alpha = d.alpha().expect("an α decided");
                assert!(
                    (ALPHA_BOUNDS.0..=ALPHA_BOUNDS.1).contains(&alpha),
                    "{alpha}"
                );
                assert!(d.traversal_time().is_some_and(f64::is_finite));
            }
            assert_eq!(one, decisions(&s, 2).0, "{method:?}");
        }
    }

    /// Track mg2 at the benchmarks' start (hovering before the first gate, the pendulums at
    /// ±90°) and a small cold multi-start search.
    fn mg2_at_mirrored_start() -> (TrackMpc, State, [GateState; 2], TrackSearchSettings) {
        use crate::task::track::Track;
        let mpc = TrackMpc::new(&MpcConfig::default(), &Track::mg2()).unwrap();
        let quad = State::from([-1.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let half = std::f64::consts::FRAC_PI_2;
        let gates = [GateState::new(half, 0.0), GateState::new(-half, 0.0)];
        let cold = TrackSearchSettings {
            start_scales: vec![1.0],
            samples: 6,
            iterations: 2,
            ..TrackSearchSettings::default()
        };
        (mpc, quad, gates, cold)
    }

    /// On a track the teacher searches every `every` steps and counts its last decision down
    /// in between, by whole control periods in a regular loop and by the time itself
    /// otherwise; once a gate is crossed its time is dropped and the rest counted down.
    #[test]
    fn a_track_teacher_searches_every_few_steps_and_counts_down_in_between() {
        let (mpc, quad, gates, cold) = mg2_at_mirrored_start();
        let settings = TeacherSettings {
            samples: 6,
            max_iterations: 2,
            ..TeacherSettings::default()
        }
        .for_track(&SolverSettings::default());
        for method in [SearchMethod::Wml, SearchMethod::Gradient] {
            let s = TeacherSettings {
                method,
                ..settings.clone()
            };
            let h = s.step;
            let mut teacher = TeacherPolicy::new(s).with_multi_start(cold.clone(), 3);
            let at = |teacher: &mut TeacherPolicy, t: f64, next: usize| {
                teacher
                    .decide(&mpc, t, &quad, &gates, next)
                    .traversal_times()
                    .to_vec()
            };
            let first = at(&mut teacher, 0.0, 0);
            assert_eq!(first.len(), 2, "{method:?}: one time per gate ahead");
            let down =
                |z: &[f64], by: f64| -> Vec<f64> { z.iter().map(|v| (v - by).max(0.0)).collect() };
            // 1·h and 2·h later: the countdown by whole periods (2.0 * h, not 2h − 0).
            assert_eq!(at(&mut teacher, h, 0), down(&first, h), "{method:?}");
            assert_eq!(
                at(&mut teacher, 2.0 * h, 0),
                down(&first, 2.0 * h),
                "{method:?}"
            );
            // Step 3 searches again (warm).
            let third = at(&mut teacher, 3.0 * h, 0);
            assert_eq!(third.len(), 2);
            // Gate 0 crossed: its time dropped, the second counted down, off the period grid.
            let t = 3.0 * h + 0.37 * h;
            assert_eq!(
                at(&mut teacher, t, 1),
                vec![(third[1] - (t - 3.0 * h)).max(0.0)],
                "{method:?}"
            );
            let stats = teacher.stats();
            assert_eq!(stats.searches, 2, "{method:?}");
            assert!(stats.solves > 0);
        }
    }

    /// On a track `search_alpha` decides α after the traversal times, cold (every multi-start
    /// start at the MPC's α) and warm, with either method.
    #[test]
    fn a_track_teacher_decides_alpha_too() {
        let (mpc, quad, gates, cold) = mg2_at_mirrored_start();
        for method in [SearchMethod::Wml, SearchMethod::Gradient] {
            let s = TeacherSettings {
                samples: 6,
                max_iterations: 2,
                search_alpha: true,
                method,
                ..TeacherSettings::default()
            }
            .for_track(&SolverSettings::default());
            let h = s.step;
            let mut teacher = TeacherPolicy::new(s).with_multi_start(cold.clone(), 1);
            for k in 0..2 {
                let d = teacher.decide(&mpc, k as f64 * h, &quad, &gates, 0);
                assert_eq!(d.traversal_times().len(), 2, "{method:?}");
                let alpha = d.alpha().expect("an α decided");
                assert!(
                    (ALPHA_BOUNDS.0..=ALPHA_BOUNDS.1).contains(&alpha),
                    "{alpha}"
                );
            }
            let stats = teacher.stats();
            assert_eq!(
                (stats.searches, stats.failed_searches),
                (2, 0),
                "{method:?}"
            );
        }
    }
}
