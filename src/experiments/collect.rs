//! Algorithm 2's self-supervised data collection (docs/problem.md §6): random episodes, Algorithm 1 at
//! every step (the teacher), `(o_t, t_tra*)` recorded, the MPC's first input applied.
//!
//! Episodes are numbered globally; episode `e` depends only on `(seed, e)`, belongs to shard
//! `e mod K`, and a shard's episodes are written in chunks of a fixed size, one `.npz` per chunk,
//! atomically. So the data depend on the seed and the shard only (never on the thread count),
//! the shards of K machines are disjoint and their union is the single-machine run, and a run
//! resumed after an interruption skips the chunks already on disk and redoes the rest.
//!
//! The task is the single gate ([`CollectTask::SingleGate`]) or a track of gates
//! ([`CollectTask::Track`]); both are taught by [`TeacherPolicy`] with `[collect.teacher]`, on
//! a track with the multi-start cold search and a search every `search_every` steps;
//! [`collect_episode`] flies either on the shared closed loop, so one pipeline collects both.
//!
//! This module holds the settings and the episodes; [`super::collection`] runs a whole
//! (resumable) collection and writes its manifest.

use super::error::ExperimentError;
pub use super::flight::episode_seed;
use crate::config::{CollectTable, Config};
use crate::learn::dataset::{Dataset, Sample, SampleOrigin, GATE_DIM};
use crate::learn::track::track_observation;
use crate::policy::SearchMethod;
use crate::solver::{SolverSettings, StatusCounts};
use crate::task::mpc::{GateState, State};
use crate::task::perturbation::{Perturbation, Randomization};
use crate::task::track::{
    run_track_episode, Track, TrackDecision, TrackMpc, TrackPolicy, TrackSearchSettings,
};
use crate::task::{
    observation, FlightController, SimConfig, StartDistribution, TeacherPolicy, TeacherSettings,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Settings of a collection.
#[derive(Clone, Debug, PartialEq)]
pub struct CollectSettings {
    /// Samples of the whole (unsharded) run.
    pub samples: usize,
    /// Seed of the starts and of the searches.
    pub seed: u64,
    /// This run's shard `I` of `K` (`(0, 1)` for a single machine).
    pub shard: (usize, usize),
    /// Closed-loop settings (steps per episode).
    pub sim: SimConfig,
    /// Distribution of the episodes' starts.
    pub start: StartDistribution,
    /// Episodes per chunk file (fixed: part of what makes runs comparable).
    pub episodes_per_chunk: usize,
    /// The teacher (Algorithm 1 at every step).
    pub teacher: TeacherSettings,
    /// Settings of the closed loop's own MPC solves.
    pub loop_solver: SolverSettings,
    /// Every this many searched steps, the warm-started label is compared with a full cold
    /// restart of Algorithm 1 (0: never; the single gate only).
    pub check_every: usize,
    /// What is flown, and by which teacher.
    pub task: CollectTask,
    /// Domain randomisation (`--randomize KEY=LO:HI`): each episode's closed loop flies a
    /// world with these entries drawn ([`episode_world`]); the teacher still plans with the
    /// MPC's nominal model. Empty: the nominal world, the episodes exactly as without it.
    pub randomize: Randomization,
}

/// The task of a collection and its teacher.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum CollectTask {
    /// The paper's swinging gate: `samples` samples, [`TeacherPolicy`] with
    /// [`CollectSettings::teacher`] at every step.
    #[default]
    SingleGate,
    /// A track of gates with its teacher ([`TeacherPolicy`] multi-start): a number of episodes, each
    /// recording its steps with a gate ahead.
    Track(Box<TrackTeacher>),
}

/// A track collection's task: the track, its length and the track's teacher.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackTeacher {
    /// The track.
    pub track: Track,
    /// Episodes of the whole (unsharded) run (>= 3, for the split).
    pub episodes: usize,
    /// The teacher searches every this many steps (>= 1).
    pub search_every: usize,
    /// The teacher's cold multi-start search (its seed is the teacher's: the episode's, per
    /// step).
    pub search: TrackSearchSettings,
    /// How the teacher searches (Algorithm 1, or the gradient of the smooth reward).
    pub method: SearchMethod,
}

impl TrackTeacher {
    /// The teacher of a collection of `episodes` episodes on `track`: a search at every step,
    /// cold by the default multi-start search, by `method`.
    pub fn new(track: Track, episodes: usize, method: SearchMethod) -> Self {
        Self {
            track,
            episodes,
            search_every: 1,
            search: TrackSearchSettings::default(),
            method,
        }
    }

    /// The episodes a run of about `samples` samples flies on `track`: one per episode's worth
    /// of control steps, rounded up (at least 3, for the split). A track episode records the
    /// steps with a gate ahead, so the run records at most about `samples`.
    pub fn episodes_for_samples(cfg: &Config, track: &Track, samples: usize) -> usize {
        samples
            .div_ceil(super::flight::track_sim(cfg, track).steps)
            .max(3)
    }
}

impl Default for CollectSettings {
    /// The defaults of the configuration file's `[collect]` table.
    fn default() -> Self {
        let table = CollectTable::default();
        Self {
            samples: table.samples,
            seed: 0,
            shard: (0, 1),
            sim: SimConfig::default(),
            start: StartDistribution::default(),
            episodes_per_chunk: table.episodes_per_chunk,
            teacher: table.teacher,
            loop_solver: SolverSettings::default(),
            check_every: table.check_every,
            task: CollectTask::SingleGate,
            randomize: Randomization::default(),
        }
    }
}

impl CollectSettings {
    /// The data collection's settings from a configuration; `samples` (when given), `seed` and
    /// `shard` override the file.
    pub fn from_config(
        cfg: &Config,
        samples: Option<usize>,
        seed: u64,
        shard: (usize, usize),
    ) -> Self {
        Self {
            samples: samples.unwrap_or(cfg.collect.samples),
            seed,
            shard,
            sim: cfg.simulation.clone(),
            start: cfg.scenario.start,
            episodes_per_chunk: cfg.collect.episodes_per_chunk,
            teacher: TeacherSettings {
                seed,
                ..cfg.teacher_settings()
            },
            loop_solver: cfg.solver.clone(),
            check_every: cfg.collect.check_every,
            task: CollectTask::SingleGate,
            randomize: cfg.collect.randomization(),
        }
    }

    /// A track collection's settings: the configuration's (its `[collect]` chunking, solver and
    /// starts), the track's closed loop (`track.duration` of steps) and `teacher`.
    pub fn on_track(cfg: &Config, teacher: TrackTeacher, seed: u64, shard: (usize, usize)) -> Self {
        Self {
            sim: super::flight::track_sim(cfg, &teacher.track),
            task: CollectTask::Track(Box::new(teacher)),
            ..Self::from_config(cfg, None, seed, shard)
        }
    }

    /// The track's teacher of a track collection (`None`: the single gate).
    pub fn track(&self) -> Option<&TrackTeacher> {
        match &self.task {
            CollectTask::SingleGate => None,
            CollectTask::Track(t) => Some(t.as_ref()),
        }
    }

    /// Number of episodes of the whole run.
    pub fn episodes(&self) -> usize {
        match &self.task {
            CollectTask::SingleGate => self.samples.div_ceil(self.sim.steps.max(1)),
            CollectTask::Track(t) => t.episodes,
        }
    }

    /// The task's MPC with `cfg`'s weights (the single gate, or the track).
    pub fn mpc(&self, cfg: &Config) -> Result<TrackMpc, ExperimentError> {
        Ok(match self.track() {
            None => TrackMpc::single_gate(&cfg.scenario.mpc)?,
            Some(t) => TrackMpc::new(&cfg.scenario.mpc, &t.track)?,
        })
    }

    /// Gates ahead `m` of the samples.
    pub fn outputs(&self) -> usize {
        self.track().map_or(1, |t| t.track.gates_ahead)
    }

    /// The samples episode `e` records, when known before it is flown (the single gate's).
    pub fn expected_samples(&self, e: usize) -> Option<usize> {
        self.track().is_none().then(|| self.episode_len(e))
    }

    /// Samples recorded by episode `e` of the single gate (the last one may be shorter).
    pub fn episode_len(&self, e: usize) -> usize {
        let steps = self.sim.steps;
        steps.min(self.samples.saturating_sub(e * steps))
    }

    /// The episodes of this shard, in order.
    pub fn shard_episodes(&self) -> Vec<usize> {
        let (i, k) = self.shard;
        (0..self.episodes()).filter(|e| e % k == i).collect()
    }

    /// The chunks of this shard: (chunk index, its episodes).
    pub fn chunks(&self) -> Vec<(usize, Vec<usize>)> {
        self.shard_episodes()
            .chunks(self.episodes_per_chunk.max(1))
            .enumerate()
            .map(|(c, e)| (c, e.to_vec()))
            .collect()
    }

    /// File of chunk `c` inside `dir` (on a track, prefixed `track-<name>-`).
    pub fn chunk_path(&self, dir: &Path, c: usize) -> PathBuf {
        let (i, k) = self.shard;
        let task = self
            .track()
            .map_or(String::new(), |t| format!("track-{}-", t.track.name));
        dir.join(format!(
            "{task}seed{}-shard{:03}of{:03}-chunk{:05}.npz",
            self.seed, i, k, c
        ))
    }

    /// Checks ranges; the error names the setting and what is allowed.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let (i, k) = self.shard;
        if k == 0 || i >= k {
            return Err(ExperimentError::setting(
                "shard",
                format!("{i}/{k}"),
                "I/K with 0 <= I < K",
            ));
        }
        if let Some(t) = self.track() {
            if t.episodes < 3 {
                return Err(ExperimentError::setting(
                    "episodes",
                    t.episodes,
                    "an integer >= 3 (training splits episodes into training, validation and test)",
                ));
            }
            if t.search_every == 0 {
                return Err(ExperimentError::setting(
                    "search_every",
                    0,
                    "an integer >= 1",
                ));
            }
        } else if self.samples == 0 {
            return Err(ExperimentError::setting("samples", 0, "an integer >= 1"));
        }
        if self.sim.steps == 0 {
            return Err(ExperimentError::setting(
                "steps",
                0,
                "steps per episode >= 1",
            ));
        }
        self.randomize
            .validate(self.sim.step)
            .map_err(randomize_error)?;
        Ok(())
    }
}

/// What one episode produced.
#[derive(Clone, Debug, Default)]
pub struct EpisodeData {
    /// The samples.
    pub data: Dataset,
    /// Closed-loop solves that failed (fallback input applied).
    pub loop_failures: usize,
    /// MPC solves inside the searches.
    pub search_solves: usize,
    /// Failed MPC solves inside the searches.
    pub search_failures: usize,
    /// The searches' distinct MPC solves by how they ended.
    pub search_statuses: StatusCounts,
    /// Search solves that failed and converged restarted cold with the default settings.
    pub search_recovered: usize,
    /// Searches run (steps before the gate; on a track: the teacher's searches).
    pub searches: usize,
    /// Searches whose rewards were all equal (labelled from the planned passing node).
    pub equal_reward_searches: usize,
    /// Searches in which every sample failed (the previous label kept).
    pub failed_searches: usize,
    /// The closed loop's solves by how they ended.
    pub loop_statuses: StatusCounts,
    /// Newton iterations of the searches' solves.
    pub search_iterations: usize,
    /// `(warm label, cold-restart label)` pairs of the checked steps.
    pub label_checks: Vec<(f64, f64)>,
    /// With the gradient teacher: `(label, Algorithm 1's cold label)` on the same checked steps.
    pub wml_checks: Vec<(f64, f64)>,
    /// Whether the episode passed the gate (on a track: every gate).
    pub passed: bool,
    /// With domain randomisation: the world the episode flew ([`episode_world`]).
    pub world: Option<Perturbation>,
}

/// The world of episode `e` of a collection: `None` without randomisation (the nominal
/// world, the episode flown exactly as without the option), else the drawn perturbation and
/// the seed of its plant's own draws (wind direction, noise). Both come from `(seed, e)` alone,
/// through streams no other part of the collection draws from: the starts and the searches
/// are those of the nominal collection, and the worlds do not depend on the jobs or shards.
pub fn episode_world(
    settings: &CollectSettings,
    e: usize,
) -> Result<Option<(Perturbation, u64)>, ExperimentError> {
    if settings.randomize.is_empty() {
        return Ok(None);
    }
    let seed = episode_seed(settings.seed ^ 0xD0AA_1A5E_ED00, e);
    let world = settings
        .randomize
        .draw(&Perturbation::default(), settings.sim.step, seed)
        .map_err(randomize_error)?;
    Ok(Some((world, episode_seed(seed, 1))))
}

/// A randomisation's error as the setting `randomize` (value `KEY=LO:HI`).
fn randomize_error(e: crate::param::ParamError) -> ExperimentError {
    let key = e.path.strip_prefix("randomize.").unwrap_or(&e.path);
    ExperimentError::setting("randomize", format!("{key}={}", e.value), e.expected)
}

/// The label of a teacher's decision: its traversal time (the teacher decides High-MPC only).
fn label(decision: &TrackDecision) -> f64 {
    decision.traversal_time().unwrap_or(f64::NAN)
}

/// Episode `e` of the single gate (in `world`, see [`episode_world`]).
fn gate_episode(
    mpc: &TrackMpc,
    settings: &CollectSettings,
    e: usize,
    world: Option<(Perturbation, u64)>,
) -> EpisodeData {
    let seed = episode_seed(settings.seed, e);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let start = settings.start.sample(&mut rng);
    let controller = match FlightController::single_gate(mpc.config(), settings.loop_solver.clone())
    {
        Ok(c) => c,
        Err(_) => return EpisodeData::default(),
    };
    let teacher_settings = TeacherSettings {
        seed,
        step: settings.sim.step,
        ..settings.teacher.clone()
    };
    let mut teacher = TeacherPolicy::new(teacher_settings);
    let sim = SimConfig {
        steps: settings.episode_len(e),
        ..settings.sim.clone()
    };
    let (nominal, start) = (Perturbation::default(), (start.0, vec![start.1]));
    let (p, plant_seed) = world.as_ref().map_or((&nominal, 0), |(p, s)| (p, *s));
    let result = run_track_episode(controller, &mut teacher, start, &sim, p, plant_seed);
    let pend = mpc.config().pendulum;
    let mut data = Dataset::new(1);
    let (mut label_checks, mut wml_checks) = (Vec::new(), Vec::new());
    let gradient = settings.teacher.method == SearchMethod::Gradient;
    for (i, s) in result.step_records().enumerate() {
        let o = observation(&pend, &s.quad, &s.gate);
        if o[0] < settings.teacher.past_gate && is_checked(settings, e, i) {
            if let Some(cold) = teacher.cold_label(mpc, s.t, &s.quad, &[s.gate], 0, None) {
                label_checks.push((label(&s.decision), cold));
            }
            if gradient {
                let wml =
                    teacher.cold_label(mpc, s.t, &s.quad, &[s.gate], 0, Some(SearchMethod::Wml));
                if let Some(wml) = wml {
                    wml_checks.push((label(&s.decision), wml));
                }
            }
        }
        data.push(Sample {
            obs: &o,
            t_tra: &[label(&s.decision)],
            gates: 1,
            episode: e as i64,
            origin: Some(SampleOrigin {
                step: i as i64,
                quad: s.quad.as_slice(),
                gate: &[s.gate[0], s.gate[1]],
            }),
        });
    }
    let stats = teacher.stats();
    let loop_statuses = result.statuses;
    EpisodeData {
        search_statuses: stats.statuses,
        search_recovered: stats.recovered,
        searches: stats.searches,
        equal_reward_searches: stats.equal_rewards,
        failed_searches: stats.failed_searches,
        loop_statuses,
        data,
        loop_failures: result.failures,
        search_solves: stats.solves,
        search_failures: stats.failures,
        search_iterations: stats.iterations,
        label_checks,
        wml_checks,
        passed: result.all_passed(),
        world: world.map(|(p, _)| p),
    }
}

/// Whether step `i` of episode `e` is a checked step: one searched step in `check_every` on
/// average, drawn from `(seed, e, i)` alone, so the choice does not depend on the shard layout
/// and every step of an episode is as likely to be checked as its first.
pub fn is_checked(settings: &CollectSettings, e: usize, i: usize) -> bool {
    let every = settings.check_every as u64;
    every > 0 && episode_seed(episode_seed(settings.seed, e) ^ 0xC0FF_EE00, i).is_multiple_of(every)
}

/// Flies and records episode `e` of `settings`' task with its teacher: the one interface
/// through which a collection runs its episodes ([`collect_chunk`], chunk by chunk in
/// [`super::collection::run_collection`]).
pub fn collect_episode(
    cfg: &Config,
    settings: &CollectSettings,
    e: usize,
) -> Result<EpisodeData, ExperimentError> {
    match &settings.task {
        CollectTask::SingleGate => {
            let world = episode_world(settings, e)?;
            Ok(gate_episode(&settings.mpc(cfg)?, settings, e, world))
        }
        CollectTask::Track(t) => track_episode(cfg, settings, t, e),
    }
}

/// Episode `e` of a track: its teacher from start `e` of [`collection_starts`], recording
/// every step with a gate ahead.
fn track_episode(
    cfg: &Config,
    s: &CollectSettings,
    t: &TrackTeacher,
    e: usize,
) -> Result<EpisodeData, ExperimentError> {
    let controller =
        FlightController::for_track(&cfg.scenario.mpc, &t.track, s.loop_solver.clone())?;
    let settings = TeacherSettings {
        seed: episode_seed(s.seed, e),
        step: s.sim.step,
        ..track_teacher_settings(s, t)
    };
    let mut teacher =
        TeacherPolicy::new(settings).with_multi_start(t.search.clone(), t.search_every);
    let m = t.track.gates_ahead;
    let mut recorder = Recorder {
        teacher: &mut teacher,
        m,
        t_max: controller.mpc().config().max_traversal_time(),
        period: s.sim.step,
        episode: e as i64,
        data: Dataset::new(m),
        checked: |i| is_checked(s, e, i),
        wml_check: t.method == SearchMethod::Gradient,
        label_checks: Vec::new(),
        wml_checks: Vec::new(),
    };
    let start = collection_starts(cfg, &t.track, s.seed, e + 1).swap_remove(e);
    let world = episode_world(s, e)?;
    let (p, plant_seed) = world.unwrap_or((Perturbation::default(), 0));
    let ep = run_track_episode(controller, &mut recorder, start, &s.sim, &p, plant_seed);
    let data = std::mem::take(&mut recorder.data);
    let label_checks = std::mem::take(&mut recorder.label_checks);
    let wml_checks = std::mem::take(&mut recorder.wml_checks);
    let stats = teacher.stats();
    Ok(EpisodeData {
        data,
        loop_failures: ep.failures,
        loop_statuses: ep.statuses,
        search_solves: stats.solves,
        search_failures: stats.failures,
        search_iterations: stats.iterations,
        search_statuses: stats.statuses,
        search_recovered: stats.recovered,
        searches: stats.searches,
        equal_reward_searches: stats.equal_rewards,
        failed_searches: stats.failed_searches,
        label_checks,
        wml_checks,
        passed: ep.all_passed(),
        world: world.map(|(p, _)| p),
    })
}

/// The teacher settings of a track collection: the collection's `[collect.teacher]` with the
/// track's method and the closed loop's solver ([`TeacherSettings::for_track`]).
pub fn track_teacher_settings(s: &CollectSettings, t: &TrackTeacher) -> TeacherSettings {
    TeacherSettings {
        method: t.method,
        ..s.teacher.clone()
    }
    .for_track(&s.loop_solver)
}

/// The starts of a track collection (stream 0: never an evaluation start).
pub fn collection_starts(
    cfg: &Config,
    track: &Track,
    seed: u64,
    episodes: usize,
) -> Vec<(State, Vec<GateState>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(0);
    (0..episodes)
        .map(|_| track.sample_start(&cfg.scenario.start, &mut rng))
        .collect()
}

/// Records what a teacher decides at every step with a gate ahead: the observation of the
/// gates ahead and the times (a missing gate: `2T`), with the step and the states they came
/// from; at the checked steps also the first gate's time against a cold search's at the same
/// state (and Algorithm 1's, with `wml_check`), as the single gate's collection checks.
struct Recorder<'a, C: Fn(usize) -> bool> {
    teacher: &'a mut TeacherPolicy,
    m: usize,
    t_max: f64,
    /// The simulation's step (s): a decision's time over it is its step number.
    period: f64,
    episode: i64,
    data: Dataset,
    /// Whether step `i` is checked ([`is_checked`]).
    checked: C,
    wml_check: bool,
    label_checks: Vec<(f64, f64)>,
    wml_checks: Vec<(f64, f64)>,
}

impl<C: Fn(usize) -> bool> TrackPolicy for Recorder<'_, C> {
    fn decide(
        &mut self,
        mpc: &TrackMpc,
        t: f64,
        quad: &State,
        gates: &[GateState],
        next: usize,
    ) -> TrackDecision {
        let decision = self.teacher.decide(mpc, t, quad, gates, next);
        let track = mpc.track();
        // The labels of the gates ahead that exist; a missing gate's slot is padding (2T).
        let ahead = decision
            .traversal_times()
            .len()
            .min(track.gates.len().saturating_sub(next))
            .min(self.m);
        if ahead > 0 {
            let step = (t / self.period).round() as i64;
            if (self.checked)(step as usize) {
                let warm = label(&decision);
                if let Some(cold) = self.teacher.cold_label(mpc, t, quad, gates, next, None) {
                    self.label_checks.push((warm, cold));
                }
                if self.wml_check {
                    let wml = Some(SearchMethod::Wml);
                    if let Some(cold) = self.teacher.cold_label(mpc, t, quad, gates, next, wml) {
                        self.wml_checks.push((warm, cold));
                    }
                }
            }
            let obs = track_observation(&track.gates, gates, next, self.m, &track.goal, quad);
            let mut labels: Vec<f64> = decision.traversal_times()[..ahead]
                .iter()
                .map(|v| v.clamp(0.0, self.t_max))
                .collect();
            labels.resize(self.m, self.t_max);
            // The states of the gates ahead (a missing gate: zeros, as its label is padding).
            let mut gate_states = vec![0.0; GATE_DIM * self.m];
            let ahead_states = gates.iter().skip(next);
            for (slot, s) in gate_states.chunks_exact_mut(GATE_DIM).zip(ahead_states) {
                slot.copy_from_slice(s.as_slice());
            }
            self.data.push(Sample {
                obs: &obs,
                t_tra: &labels,
                gates: ahead,
                episode: self.episode,
                origin: Some(SampleOrigin {
                    step,
                    quad: quad.as_slice(),
                    gate: &gate_states,
                }),
            });
        }
        decision
    }
}

/// Runs `episodes` in parallel (on the current rayon pool); `on_episode` is called as each
/// finishes. The result is in episode order whatever the thread count.
pub fn collect_chunk(
    cfg: &Config,
    settings: &CollectSettings,
    episodes: &[usize],
    on_episode: &(dyn Fn(&EpisodeData) + Sync),
) -> Result<Vec<EpisodeData>, ExperimentError> {
    episodes
        .par_iter()
        .map(|&e| {
            let d = collect_episode(cfg, settings, e)?;
            on_episode(&d);
            Ok(d)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_settings_are_the_default_configuration() {
        assert_eq!(
            CollectSettings::from_config(&Config::default(), None, 0, (0, 1)),
            CollectSettings::default()
        );
        // Command-line values override the file.
        let cs = CollectSettings::from_config(&Config::default(), Some(10), 7, (1, 4));
        assert_eq!(
            (cs.samples, cs.seed, cs.shard, cs.teacher.seed),
            (10, 7, (1, 4), 7)
        );
    }

    #[test]
    fn bad_settings_name_their_field() {
        let field = |s: CollectSettings| match s.validate() {
            Err(ExperimentError::Setting { field, .. }) => field,
            other => panic!("unexpected {other:?}"),
        };
        let d = CollectSettings::default();
        assert!(d.validate().is_ok());
        assert_eq!(
            field(CollectSettings {
                shard: (2, 2),
                ..d.clone()
            }),
            "shard"
        );
        assert_eq!(
            field(CollectSettings {
                shard: (0, 0),
                ..d.clone()
            }),
            "shard"
        );
        assert_eq!(
            field(CollectSettings {
                samples: 0,
                ..d.clone()
            }),
            "samples"
        );
        let e = CollectSettings { shard: (3, 2), ..d }
            .validate()
            .unwrap_err();
        assert_eq!(e.to_string(), "shard = 3/2: expected I/K with 0 <= I < K");
    }
}
