//! Algorithm 2's self-supervised data collection (docs/problem.md §6): random episodes, Algorithm 1 at
//! every step (the teacher), `(o_t, t_tra*)` recorded, the MPC's first input applied.
//!
//! Episodes are numbered globally; episode `e` depends only on `(seed, e)`, belongs to shard
//! `e mod K`, and a shard's episodes are written in chunks of a fixed size, one `.npz` per chunk,
//! atomically. So the data depend on the seed and the shard only (never on the thread count),
//! the shards of K machines are disjoint and their union is the single-machine run, and a run
//! resumed after an interruption skips the chunks already on disk and redoes the rest.
//!
//! This module holds the settings and the episodes; [`super::collection`] runs a whole
//! (resumable) collection and writes its manifest.

use super::error::ExperimentError;
use crate::config::{CollectTable, Config};
use crate::learn::dataset::{Dataset, Sample, SampleOrigin};
use crate::policy::SearchMethod;
use crate::solver::{SolverSettings, StatusCounts};
use crate::task::track::TrackMpc;
use crate::task::{
    observation, run_episode, Decision, FlightController, SimConfig, StartDistribution,
    TeacherPolicy, TeacherSettings,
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
    /// restart of Algorithm 1 (0: never).
    pub check_every: usize,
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
        }
    }

    /// Number of episodes of the whole run.
    pub fn episodes(&self) -> usize {
        self.samples.div_ceil(self.sim.steps.max(1))
    }

    /// Samples recorded by episode `e` (the last one may be shorter).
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

    /// File of chunk `c` inside `dir`.
    pub fn chunk_path(&self, dir: &Path, c: usize) -> PathBuf {
        let (i, k) = self.shard;
        dir.join(format!(
            "seed{}-shard{:03}of{:03}-chunk{:05}.npz",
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
        if self.samples == 0 {
            return Err(ExperimentError::setting("samples", 0, "an integer >= 1"));
        }
        if self.sim.steps == 0 {
            return Err(ExperimentError::setting(
                "steps",
                0,
                "steps per episode >= 1",
            ));
        }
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
    /// Searches run (steps before the gate).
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
    /// Whether the episode passed the gate.
    pub passed: bool,
}

/// Seed of episode `e`'s random start and searches.
pub fn episode_seed(seed: u64, e: usize) -> u64 {
    // SplitMix64 of (seed, e): distinct, well-mixed streams per episode.
    let mut z = seed ^ (e as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The label of a teacher's decision: its traversal time (the teacher decides High-MPC only).
fn label(decision: &Decision) -> f64 {
    decision.traversal_time().unwrap_or(f64::NAN)
}

/// Runs episode `e` of a collection.
pub fn collect_episode(mpc: &TrackMpc, settings: &CollectSettings, e: usize) -> EpisodeData {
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
    let mut teacher = TeacherPolicy::new(mpc, teacher_settings);
    let sim = SimConfig {
        steps: settings.episode_len(e),
        ..settings.sim.clone()
    };
    let result = run_episode(controller, &mut teacher, start, &sim);
    let pend = mpc.config().pendulum;
    let mut data = Dataset::new(1);
    let (mut label_checks, mut wml_checks) = (Vec::new(), Vec::new());
    let gradient = settings.teacher.method == SearchMethod::Gradient;
    for (i, s) in result.steps.iter().enumerate() {
        let o = observation(&pend, &s.quad, &s.gate);
        if o[0] < settings.teacher.past_gate && is_checked(settings, e, i) {
            if let Some(cold) = teacher.cold_label(&s.quad, &s.gate, None) {
                label_checks.push((label(&s.decision), cold));
            }
            if gradient {
                let wml = teacher.cold_label(&s.quad, &s.gate, Some(SearchMethod::Wml));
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
    let mut loop_statuses = StatusCounts::default();
    for s in &result.steps {
        loop_statuses.add(s.status);
    }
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
        passed: result.passed(),
    }
}

/// Whether step `i` of episode `e` is a checked step: one searched step in `check_every` on
/// average, drawn from `(seed, e, i)` alone, so the choice does not depend on the shard layout
/// and every step of an episode is as likely to be checked as its first.
pub fn is_checked(settings: &CollectSettings, e: usize, i: usize) -> bool {
    let every = settings.check_every as u64;
    every > 0 && episode_seed(episode_seed(settings.seed, e) ^ 0xC0FF_EE00, i).is_multiple_of(every)
}

/// Runs the episodes of one chunk in parallel (on the current rayon pool); `on_episode` is
/// called as each finishes. The result is in episode order whatever the thread count.
pub fn collect_chunk(
    mpc: &TrackMpc,
    settings: &CollectSettings,
    episodes: &[usize],
    on_episode: &(dyn Fn(&EpisodeData) + Sync),
) -> Vec<EpisodeData> {
    episodes
        .par_iter()
        .map(|&e| {
            let d = collect_episode(mpc, settings, e);
            on_episode(&d);
            d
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
