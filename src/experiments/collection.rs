//! A whole collection run (docs/problem.md §6): the chunks of one shard, in parallel,
//! resumable, with its manifest (`manifest-seed<S>-shard<I>of<K>.json`) rewritten after every
//! chunk. The settings and the episodes are in [`super::collect`]; the same path collects the
//! single gate and a track.

use super::collect::{collect_chunk, CollectSettings, EpisodeData};
use super::error::{create_dir, write_err, ExperimentError};
use super::progress::Progress;
use super::stats::{nearest_rank, sort};
use crate::config::Config;
use crate::io::write_atomic;
use crate::learn::Dataset;
use crate::policy::SearchMethod;
use crate::solver::StatusCounts;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Statistics of one chunk, kept in the manifest (also for chunks reused on resume).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ChunkStats {
    /// Chunk index within the shard.
    pub chunk: usize,
    /// File name of the chunk's `.npz`.
    pub file: String,
    /// Global indices of its episodes.
    pub episodes: Vec<usize>,
    /// Samples in the chunk.
    pub samples: usize,
    /// Episodes that passed the gate.
    pub passes: usize,
    /// Closed-loop solves that failed.
    pub loop_failures: usize,
    /// MPC solves inside the searches.
    pub search_solves: usize,
    /// Failed MPC solves inside the searches.
    pub search_failures: usize,
    /// `(warm label, cold-restart label)` pairs of the checked steps.
    pub label_checks: Vec<(f64, f64)>,
    /// With the gradient teacher: `(label, Algorithm 1's cold label)` on the same steps.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub wml_checks: Vec<(f64, f64)>,
    /// Failed search solves by status (`max_iterations`, ...; empty in manifests written
    /// before it was kept).
    #[serde(default)]
    pub search_failures_by_status: BTreeMap<String, usize>,
    /// Failed closed-loop solves by status.
    #[serde(default)]
    pub loop_failures_by_status: BTreeMap<String, usize>,
    /// Search solves that failed and converged restarted cold with the default settings.
    #[serde(default)]
    pub search_recovered: usize,
    /// Searches run, searches with all rewards equal, searches with every sample failed.
    #[serde(default)]
    pub searches: [usize; 3],
    /// Newton iterations of the searches' solves (0 in manifests written before it was kept).
    #[serde(default)]
    pub search_iterations: usize,
    /// Wall time of the chunk \[s\] (0 for a chunk from an earlier run without statistics).
    pub seconds: f64,
    /// With domain randomisation: each episode's drawn world (the randomised entries), in the
    /// order of `episodes`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub worlds: Vec<BTreeMap<String, f64>>,
}

/// The manifest's path for a shard of a run in `dir`.
pub fn manifest_path(dir: &Path, s: &CollectSettings) -> PathBuf {
    dir.join(format!(
        "manifest-seed{}-shard{:03}of{:03}.json",
        s.seed, s.shard.0, s.shard.1
    ))
}

/// A chunk on disk is reused when it reads cleanly and holds exactly the expected episodes, as
/// many samples as they record (known beforehand on the single gate; on a track, as the
/// manifest's record of the chunk, `recorded`, says) with the task's gates ahead.
fn chunk_is_complete(
    path: &Path,
    settings: &CollectSettings,
    episodes: &[usize],
    recorded: Option<&ChunkStats>,
) -> bool {
    let Ok(d) = Dataset::read_npz(path) else {
        return false;
    };
    let expected: Option<usize> = episodes.iter().map(|&e| settings.expected_samples(e)).sum();
    let expected = expected.or(recorded.map(|r| r.samples));
    if d.outputs != settings.outputs() || Some(d.len()) != expected {
        return false;
    }
    let mut seen: Vec<usize> = d.episode.iter().map(|&e| e as usize).collect();
    seen.dedup();
    seen == episodes
}

/// What the chunks' data depend on besides the seed, the shard and their episodes: the MPC,
/// the starts, the closed loop, its solver and the teacher (recorded in the manifest; a resumed
/// run must match it).
fn data_settings(cfg: &Config, s: &CollectSettings) -> serde_json::Value {
    let mut data = json!({
        "scenario": cfg.scenario.mpc,
        "start": s.start,
        "simulation": s.sim,
        "loop_solver": s.loop_solver,
        "teacher": s.teacher,
        "episodes_per_chunk": s.episodes_per_chunk,
    });
    if !s.randomize.is_empty() {
        // Absent without randomisation: a nominal run's manifest is as it was.
        data["randomize"] = json!(s.randomize);
    }
    if let Some(t) = s.track() {
        // The track's teacher: the same settings with its method, solver and cold search.
        data["teacher"] = track_teacher_json(s, t);
        data["track"] = json!(t.track);
    }
    data
}

/// A track teacher's settings in the manifest.
fn track_teacher_json(s: &CollectSettings, t: &super::collect::TrackTeacher) -> serde_json::Value {
    let mut teacher = json!(super::collect::track_teacher_settings(s, t));
    teacher["search_every"] = json!(t.search_every);
    teacher["search"] = json!(t.search);
    teacher
}

/// The first place where `now` differs from `was`: its path under `path`, and both values.
fn first_difference(
    path: &str,
    was: &serde_json::Value,
    now: &serde_json::Value,
) -> Option<(String, String, String)> {
    use serde_json::Value;
    match (was, now) {
        (Value::Object(a), Value::Object(b)) => b
            .iter()
            .find_map(|(k, v)| {
                let sub = format!("{path}.{k}");
                match a.get(k) {
                    Some(w) => first_difference(&sub, w, v),
                    None => Some((sub, "(absent)".into(), v.to_string())),
                }
            })
            .or_else(|| {
                let k = a.keys().find(|k| !b.contains_key(*k))?;
                Some((format!("{path}.{k}"), a[k].to_string(), "(absent)".into()))
            }),
        (a, b) if a == b => None,
        (a, b) => Some((path.to_string(), a.to_string(), b.to_string())),
    }
}

/// The headline figures of a finished collection (all also in the manifest).
#[derive(Clone, Debug, PartialEq)]
pub struct CollectionSummary {
    /// Samples of this shard.
    pub samples: usize,
    /// Episodes of this shard.
    pub episodes: usize,
    /// Episodes that passed the gate under the teacher.
    pub passes: usize,
    /// Chunks reused from an earlier run.
    pub chunks_reused: usize,
    /// MPC solves inside the searches.
    pub search_solves: usize,
    /// Failed MPC solves inside the searches.
    pub search_failures: usize,
    /// Failed search solves by status.
    pub search_failures_by_status: BTreeMap<String, usize>,
    /// Failed closed-loop solves by status.
    pub loop_failures_by_status: BTreeMap<String, usize>,
    /// Search solves that failed and converged restarted cold with the default settings.
    pub search_recovered: usize,
    /// Label checks (warm label vs a cold restart).
    pub label_checks: usize,
    /// Median |warm − cold| of the label checks \[s\] (nearest rank).
    pub label_median_s: f64,
    /// 95th percentile of |warm − cold| \[s\].
    pub label_p95_s: f64,
    /// With the gradient teacher: its labels against Algorithm 1's cold labels on the checked
    /// steps: (count, median, p95 of |Δt_tra| \[s\]).
    pub wml_comparison: Option<(usize, f64, f64)>,
    /// Wall time of the run \[s\].
    pub wall_s: f64,
    /// Samples per second of the chunks collected by this run.
    pub samples_per_s: f64,
    /// The track of a track collection (`None`: the single gate).
    pub track: Option<String>,
    /// The randomised entries and their ranges (`None`: the nominal world).
    pub randomize: Option<String>,
}

/// The result of [`run_collection`].
#[derive(Clone, Debug, PartialEq)]
pub struct CollectionReport {
    /// The headline figures.
    pub summary: CollectionSummary,
    /// The manifest as written to [`CollectionReport::manifest_path`].
    pub manifest: serde_json::Value,
    /// Where the manifest is.
    pub manifest_path: PathBuf,
}

/// Runs (or resumes) a collection of `settings`' shard into `dir` (created) with the MPC of
/// `cfg`, on `jobs` worker threads (`None`: all cores; the data do not depend on it). Chunks
/// already complete on disk are reused; the manifest is rewritten atomically after every chunk.
pub fn run_collection(
    cfg: &Config,
    settings: &CollectSettings,
    dir: &Path,
    jobs: Option<usize>,
    progress: &dyn Progress,
) -> Result<CollectionReport, ExperimentError> {
    if jobs == Some(0) {
        return Err(ExperimentError::setting("jobs", 0, "an integer >= 1"));
    }
    settings.validate()?;
    settings.mpc(cfg)?;
    create_dir(dir)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()?;
    let chunks = settings.chunks();
    // Progress in samples when they are known beforehand (the single gate), else in episodes.
    let shard_episodes = settings.shard_episodes();
    let samples: Option<usize> = shard_episodes
        .iter()
        .map(|&e| settings.expected_samples(e))
        .sum();
    let mpath = manifest_path(dir, settings);
    // Statistics of chunks finished by an earlier (interrupted) run, which must have used the
    // same settings (manifests written before `data_settings` existed are not checked).
    let earlier: Option<serde_json::Value> = std::fs::read_to_string(&mpath)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let data = data_settings(cfg, settings);
    if let Some(was) = earlier.as_ref().map(|v| &v["data_settings"]) {
        if let Some((key, was, now)) = (!was.is_null())
            .then(|| first_difference("data_settings", was, &data))
            .flatten()
        {
            return Err(ExperimentError::Resume {
                manifest: mpath,
                key,
                was,
                now,
            });
        }
    }
    let previous: Vec<ChunkStats> = earlier
        .and_then(|v| serde_json::from_value(v["chunks"].clone()).ok())
        .unwrap_or_default();
    match samples {
        Some(n) => progress.begin("collect", "samples", n as u64),
        None => progress.begin("collect", "episodes", shard_episodes.len() as u64),
    }

    let start = Instant::now();
    let mut stats: Vec<ChunkStats> = Vec::new();
    let mut reused = 0;
    let episodes_done = AtomicUsize::new(0);
    let failures = AtomicUsize::new(0);
    for (c, episodes) in &chunks {
        let path = settings.chunk_path(dir, *c);
        let file = path
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default();
        let recorded = previous
            .iter()
            .find(|s| s.chunk == *c && &s.episodes == episodes);
        if chunk_is_complete(&path, settings, episodes, recorded) {
            let n: Option<usize> = episodes.iter().map(|&e| settings.expected_samples(e)).sum();
            let s = recorded.cloned().unwrap_or(ChunkStats {
                chunk: *c,
                file,
                episodes: episodes.clone(),
                samples: n.unwrap_or_default(),
                ..ChunkStats::default()
            });
            episodes_done.fetch_add(episodes.len(), Ordering::Relaxed);
            let n = samples.map_or(episodes.len(), |_| s.samples);
            progress.advance(n as u64, "resumed");
            stats.push(s);
            reused += 1;
            continue;
        }
        let t = Instant::now();
        let on_episode = |d: &EpisodeData| {
            let e = episodes_done.fetch_add(1, Ordering::Relaxed) + 1;
            let f = failures.fetch_add(d.loop_failures + d.search_failures, Ordering::Relaxed)
                + d.loop_failures
                + d.search_failures;
            progress.advance(
                samples.map_or(1, |_| d.data.len()) as u64,
                &format!("{e} episodes, {f} solver failures"),
            );
        };
        let results = pool.install(|| collect_chunk(cfg, settings, episodes, &on_episode))?;
        let mut data = Dataset::new(settings.outputs());
        let mut cs = ChunkStats {
            chunk: *c,
            file,
            episodes: episodes.clone(),
            ..ChunkStats::default()
        };
        let (mut search_statuses, mut loop_statuses) =
            (StatusCounts::default(), StatusCounts::default());
        for r in &results {
            data.extend(&r.data);
            cs.passes += usize::from(r.passed);
            cs.loop_failures += r.loop_failures;
            cs.search_solves += r.search_solves;
            cs.search_failures += r.search_failures;
            cs.label_checks.extend_from_slice(&r.label_checks);
            cs.wml_checks.extend_from_slice(&r.wml_checks);
            cs.search_iterations += r.search_iterations;
            search_statuses.merge(&r.search_statuses);
            cs.search_recovered += r.search_recovered;
            cs.searches[0] += r.searches;
            cs.searches[1] += r.equal_reward_searches;
            cs.searches[2] += r.failed_searches;
            loop_statuses.merge(&r.loop_statuses);
            if let Some(w) = &r.world {
                cs.worlds.push(world_entries(settings, w));
            }
        }
        cs.search_failures_by_status = search_statuses.failures_by_status();
        cs.loop_failures_by_status = loop_statuses.failures_by_status();
        cs.samples = data.len();
        cs.seconds = t.elapsed().as_secs_f64();
        data.write_npz(&path).map_err(ExperimentError::WriteData)?;
        stats.push(cs);
        write_manifest(
            &mpath,
            cfg,
            settings,
            &stats,
            reused,
            start.elapsed().as_secs_f64(),
            false,
        )?;
    }
    progress.finish();
    let (manifest, summary) = write_manifest(
        &mpath,
        cfg,
        settings,
        &stats,
        reused,
        start.elapsed().as_secs_f64(),
        true,
    )?;
    Ok(CollectionReport {
        summary,
        manifest,
        manifest_path: mpath,
    })
}

/// The randomised entries of a drawn world, by key.
fn world_entries(
    settings: &CollectSettings,
    world: &crate::task::Perturbation,
) -> BTreeMap<String, f64> {
    let table = toml::Table::try_from(world).unwrap_or_default();
    (settings.randomize.ranges.iter())
        .filter_map(|r| Some((r.key.clone(), table.get(&r.key)?.as_float()?)))
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn write_manifest(
    path: &Path,
    cfg: &Config,
    settings: &CollectSettings,
    stats: &[ChunkStats],
    reused: usize,
    wall_s: f64,
    complete: bool,
) -> Result<(serde_json::Value, CollectionSummary), ExperimentError> {
    let samples: usize = stats.iter().map(|s| s.samples).sum();
    let episodes: usize = stats.iter().map(|s| s.episodes.len()).sum();
    let mut diffs: Vec<f64> = stats
        .iter()
        .flat_map(|s| s.label_checks.iter().map(|(a, b)| (a - b).abs()))
        .collect();
    sort(&mut diffs);
    let within = |tol: f64| diffs.iter().filter(|d| **d <= tol).count();
    let mut wml_diffs: Vec<f64> = stats
        .iter()
        .flat_map(|s| s.wml_checks.iter().map(|(a, b)| (a - b).abs()))
        .collect();
    sort(&mut wml_diffs);
    let collected_seconds: f64 = stats.iter().map(|s| s.seconds).sum();
    let collected_samples: usize = stats
        .iter()
        .filter(|s| s.seconds > 0.0)
        .map(|s| s.samples)
        .sum();
    let summary = CollectionSummary {
        samples,
        episodes,
        passes: stats.iter().map(|s| s.passes).sum::<usize>(),
        chunks_reused: reused,
        search_solves: stats.iter().map(|s| s.search_solves).sum::<usize>(),
        search_failures: stats.iter().map(|s| s.search_failures).sum::<usize>(),
        search_failures_by_status: sum_maps(stats.iter().map(|s| &s.search_failures_by_status)),
        loop_failures_by_status: sum_maps(stats.iter().map(|s| &s.loop_failures_by_status)),
        search_recovered: stats.iter().map(|s| s.search_recovered).sum::<usize>(),
        label_checks: diffs.len(),
        label_median_s: nearest_rank(&diffs, 0.5),
        label_p95_s: nearest_rank(&diffs, 0.95),
        wml_comparison: (settings
            .track()
            .map_or(settings.teacher.method, |t| t.method)
            == SearchMethod::Gradient)
            .then(|| {
                (
                    wml_diffs.len(),
                    nearest_rank(&wml_diffs, 0.5),
                    nearest_rank(&wml_diffs, 0.95),
                )
            }),
        wall_s,
        samples_per_s: if collected_seconds > 0.0 {
            collected_samples as f64 / collected_seconds
        } else {
            f64::NAN
        },
        track: settings.track().map(|t| t.track.name.clone()),
        randomize: (!settings.randomize.is_empty()).then(|| settings.randomize.describe()),
    };
    let t = &settings.teacher;
    let mut manifest = json!({
        "highmpc_version": env!("CARGO_PKG_VERSION"),
        "complete": complete,
        "seed": settings.seed,
        "shard": [settings.shard.0, settings.shard.1],
        "samples_run": settings.samples,
        "samples_shard": summary.samples,
        "episodes_shard": summary.episodes,
        "passes": summary.passes,
        "chunks_reused": reused,
        "data_settings": data_settings(cfg, settings),
        "settings": {
            "steps_per_episode": settings.sim.steps,
            "sim_step": settings.sim.step,
            "episodes_per_chunk": settings.episodes_per_chunk,
            "check_every": settings.check_every,
            "teacher": {
                "samples": t.samples, "max_iterations": t.max_iterations, "reward_tol": t.reward_tol,
                "beta0": t.beta0, "mu0": t.mu0, "sigma0": t.sigma0, "warm": t.warm,
                "warm_sigma0": t.warm_sigma0, "warm_mu_tol": t.warm_mu_tol,
                "past_gate": t.past_gate, "reward": t.reward, "method": t.method.as_str(),
                "solver_tolerance": t.solver.tolerance,
            },
        },
        "solver": {
            "loop_failures": stats.iter().map(|s| s.loop_failures).sum::<usize>(),
            "search_solves": summary.search_solves,
            "search_failures": summary.search_failures,
            "search_failures_by_status": summary.search_failures_by_status,
            "loop_failures_by_status": summary.loop_failures_by_status,
            "search_recovered_by_cold_restart": summary.search_recovered,
            "searches": stats.iter().map(|s| s.searches[0]).sum::<usize>(),
            "equal_reward_searches": stats.iter().map(|s| s.searches[1]).sum::<usize>(),
            "failed_searches": stats.iter().map(|s| s.searches[2]).sum::<usize>(),
            "counted": "search_failures counts failed samples (a sample drawn twice counts twice); search_failures_by_status counts distinct solves that failed also when restarted cold with the default solver settings; search_recovered_by_cold_restart counts the solves that restart rescued (each also in search_solves); loop_failures_by_status counts control steps; searches counts searched steps (one per sample before the gate), equal_reward_searches those whose batch rewards were all equal (labelled from the planned passing node), failed_searches those with every sample failed (the previous label kept)",
            "search_newton_iterations": stats.iter().map(|s| s.search_iterations).sum::<usize>(),
            "search_solves_per_sample": summary.search_solves as f64 / summary.samples.max(1) as f64,
        },
        "label_check": {
            "what": "the label vs a full cold restart of the teacher's own search at the same state, on about one searched step in check_every (drawn from the seed, the episode and the step)",
            "count": summary.label_checks,
            "median_abs_diff_s": summary.label_median_s,
            "p95_abs_diff_s": summary.label_p95_s,
            "max_abs_diff_s": diffs.last().copied().unwrap_or(f64::NAN),
            "within_0.02_s": within(0.02),
            "within_0.05_s": within(0.05),
        },
        "teacher_comparison": summary.wml_comparison.map(|(count, median, p95)| json!({
            "what": "the gradient teacher's label vs a full cold Algorithm 1 search at the same state (the checked steps)",
            "count": count,
            "median_abs_diff_s": median,
            "p95_abs_diff_s": p95,
            "max_abs_diff_s": wml_diffs.last().copied().unwrap_or(f64::NAN),
        })),
        "timing": {
            "wall_s": wall_s,
            "collected_s": collected_seconds,
            "samples_per_s": summary.samples_per_s,
        },
        "chunks": stats,
        "config": cfg.to_toml(),
    });
    if !settings.randomize.is_empty() {
        manifest["randomize"] = json!({
            "what": "domain randomisation: each episode's closed loop flies a world with these entries drawn uniformly in [lo, hi] (delay: uniform over the whole simulation steps within the range), from the seed and the episode's index; the teacher plans with the MPC's nominal model; chunks[].worlds holds each episode's draws",
            "ranges": settings.randomize,
        });
    }
    if let Some(track) = settings.track() {
        on_track(&mut manifest, settings, track);
    }
    let text = serde_json::to_string_pretty(&manifest)?;
    write_atomic(path, text.as_bytes()).map_err(write_err(path))?;
    Ok((manifest, summary))
}

/// A track collection's manifest: the track, its episodes and its teacher (the label checks
/// compare the first gate's time).
fn on_track(
    manifest: &mut serde_json::Value,
    s: &CollectSettings,
    t: &super::collect::TrackTeacher,
) {
    let m = manifest.as_object_mut().expect("an object");
    m.remove("samples_run");
    m.insert("track".into(), json!(t.track.name));
    m.insert("gates_ahead".into(), json!(t.track.gates_ahead));
    m.insert("episodes_run".into(), json!(t.episodes));
    m["settings"]["teacher"] = track_teacher_json(s, t);
    m["solver"]["counted"] = json!("as on the single gate, a search per searched step (the multi-start search at the first, warm after); loop_failures and loop_failures_by_status count control steps; passes counts episodes that passed every gate; the label checks compare the first gate's time");
}

/// The sum of count maps, key by key.
fn sum_maps<'a>(
    maps: impl Iterator<Item = &'a BTreeMap<String, usize>>,
) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    for m in maps {
        for (k, v) in m {
            *out.entry(k.clone()).or_insert(0) += v;
        }
    }
    out
}

/// Failed solves by status, as text.
fn failures(by: &BTreeMap<String, usize>) -> String {
    if by.is_empty() {
        "none".to_string()
    } else {
        by.iter()
            .map(|(k, v)| format!("{v} {k}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

impl CollectionSummary {
    /// The plain-text summary of `highmpc collect` (into folder `out`).
    pub fn text(&self, out: &std::path::Path) -> String {
        let (m, mut s) = (self, String::new());
        if let Some(r) = &m.randomize {
            push_line!(
                s,
                "domain randomisation: each episode's world drawn with {r} (its draws in the manifest's chunks[].worlds)"
            );
        }
        let check = match m.label_checks {
            0 => {
                "label check: no step checked (collect.check_every = 0, or no searched step drawn)"
                    .to_string()
            }
            n => format!(
                "label check: median |warm − cold| = {:.4} s over {n} steps",
                m.label_median_s
            ),
        };
        let (episodes, checked) = match &m.track {
            Some(track) => (
                format!(
                    "{} episodes of track {track}, {} passed every gate",
                    m.episodes, m.passes
                ),
                " (the first gate's time)",
            ),
            None => (format!("{} episodes, {} passed", m.episodes, m.passes), ""),
        };
        push_line!(
            s,
            "collected {} samples ({episodes}) into {} in {:.1} s; {check}{checked}",
            m.samples,
            out.display(),
            m.wall_s,
        );
        push_line!(
            s,
            "failed solves: searches {} (of {} solves; {} more recovered by a cold restart with the default settings), closed loop {} (control steps)",
            failures(&m.search_failures_by_status),
            m.search_solves,
            m.search_recovered,
            failures(&m.loop_failures_by_status),
        );
        if let Some((count, median, p95)) = m.wml_comparison {
            let against = match count {
                0 => ": no checked step to compare with Algorithm 1".to_string(),
                _ => format!(" vs Algorithm 1 on {count} checked steps: median |Δt_tra| = {median:.4} s, p95 {p95:.4} s"),
            };
            push_line!(
                s,
                "gradient teacher{against}; {:.1} search solves per sample, {:.1} samples/s",
                m.search_solves as f64 / m.samples.max(1) as f64,
                m.samples_per_s
            );
        }
        s
    }
}
