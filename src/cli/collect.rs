//! `highmpc collect`: Algorithm 2's data collection, parallel, sharded and resumable.

use super::progress::Progress;
use super::{CliError, CliResult};
use highmpc::config::Config;
use highmpc::experiments::collect::{collect_chunk, CollectSettings, EpisodeData};
use highmpc::learn::{write_atomically, Dataset};
use highmpc::task::GateMpc;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

#[derive(clap::Args)]
pub struct CollectArgs {
    /// Samples of the whole run (all shards together); each episode gives up to 150
    /// [default: 40 000, or `collect.samples`].
    #[arg(long)]
    pub samples: Option<usize>,
    /// Output folder: one `.npz` per chunk of episodes plus `manifest-*.json`. Re-running the
    /// same command continues an interrupted run.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Seed of the random starts and of the searches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores). The data do not depend on it.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Produce only shard I of K (episodes e with e mod K = I), e.g. `--shard 3/8` for one task
    /// of a job array; the union of the K shards equals the single-machine run.
    #[arg(long, default_value = "0/1", value_parser = parse_shard)]
    pub shard: (usize, usize),
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

/// Parses `I/K`.
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let err = || format!("`{s}`: expected I/K with integers 0 <= I < K, e.g. 0/4");
    let (i, k) = s.split_once('/').ok_or_else(err)?;
    let (i, k): (usize, usize) = (
        i.trim().parse().map_err(|_| err())?,
        k.trim().parse().map_err(|_| err())?,
    );
    if k == 0 || i >= k {
        return Err(err());
    }
    Ok((i, k))
}

/// Statistics of one chunk, kept in the manifest (also for chunks reused on resume).
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
struct ChunkStats {
    chunk: usize,
    file: String,
    episodes: Vec<usize>,
    samples: usize,
    passes: usize,
    loop_failures: usize,
    search_solves: usize,
    search_failures: usize,
    label_checks: Vec<(f64, f64)>,
    seconds: f64,
}

fn manifest_path(dir: &Path, s: &CollectSettings) -> PathBuf {
    dir.join(format!(
        "manifest-seed{}-shard{:03}of{:03}.json",
        s.seed, s.shard.0, s.shard.1
    ))
}

/// A chunk on disk is reused when it reads cleanly and holds exactly the expected episodes.
fn chunk_is_complete(path: &Path, settings: &CollectSettings, episodes: &[usize]) -> bool {
    let Ok(d) = Dataset::read_npz(path) else {
        return false;
    };
    let expected: usize = episodes.iter().map(|&e| settings.episode_len(e)).sum();
    if d.len() != expected {
        return false;
    }
    let mut seen: Vec<usize> = d.episode.iter().map(|&e| e as usize).collect();
    seen.dedup();
    seen == episodes
}

/// Runs (or resumes) a collection; returns the shard's samples, written under `dir`.
pub fn run_collection(
    cfg: &Config,
    settings: &CollectSettings,
    dir: &Path,
    jobs: Option<usize>,
    quiet: bool,
) -> Result<serde_json::Value, CliError> {
    settings.validate().map_err(CliError::input)?;
    std::fs::create_dir_all(dir)
        .map_err(|e| CliError::input(format!("{}: cannot create: {e}", dir.display())))?;
    let mpc = GateMpc::new(cfg.mpc_config()).map_err(|e| CliError::internal(e.to_string()))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()
        .map_err(|e| CliError::internal(e.to_string()))?;
    let chunks = settings.chunks();
    let total: usize = settings
        .shard_episodes()
        .iter()
        .map(|&e| settings.episode_len(e))
        .sum();
    let mpath = manifest_path(dir, settings);
    // Statistics of chunks finished by an earlier (interrupted) run.
    let previous: Vec<ChunkStats> = std::fs::read_to_string(&mpath)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| serde_json::from_value(v["chunks"].clone()).ok())
        .unwrap_or_default();
    let progress = Progress::new("collect", "samples", total as u64, quiet);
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
        if chunk_is_complete(&path, settings, episodes) {
            let n: usize = episodes.iter().map(|&e| settings.episode_len(e)).sum();
            let s = previous
                .iter()
                .find(|s| s.chunk == *c && &s.episodes == episodes)
                .cloned()
                .unwrap_or(ChunkStats {
                    chunk: *c,
                    file,
                    episodes: episodes.clone(),
                    samples: n,
                    ..ChunkStats::default()
                });
            episodes_done.fetch_add(episodes.len(), Ordering::Relaxed);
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
                d.data.len() as u64,
                format!("{e} episodes, {f} solver failures"),
            );
        };
        let results = pool.install(|| collect_chunk(&mpc, settings, episodes, &on_episode));
        let mut data = Dataset::new();
        let mut cs = ChunkStats {
            chunk: *c,
            file,
            episodes: episodes.clone(),
            ..ChunkStats::default()
        };
        for r in &results {
            data.extend(&r.data);
            cs.passes += usize::from(r.passed);
            cs.loop_failures += r.loop_failures;
            cs.search_solves += r.search_solves;
            cs.search_failures += r.search_failures;
            cs.label_checks.extend_from_slice(&r.label_checks);
        }
        cs.samples = data.len();
        cs.seconds = t.elapsed().as_secs_f64();
        data.write_npz(&path)
            .map_err(|e| CliError::internal(e.to_string()))?;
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
    let manifest = write_manifest(
        &mpath,
        cfg,
        settings,
        &stats,
        reused,
        start.elapsed().as_secs_f64(),
        true,
    )?;
    Ok(manifest)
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
) -> Result<serde_json::Value, CliError> {
    let samples: usize = stats.iter().map(|s| s.samples).sum();
    let episodes: usize = stats.iter().map(|s| s.episodes.len()).sum();
    let mut diffs: Vec<f64> = stats
        .iter()
        .flat_map(|s| s.label_checks.iter().map(|(a, b)| (a - b).abs()))
        .collect();
    diffs.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| -> f64 {
        if diffs.is_empty() {
            f64::NAN
        } else {
            diffs[((p * diffs.len() as f64).ceil() as usize).clamp(1, diffs.len()) - 1]
        }
    };
    let within = |tol: f64| diffs.iter().filter(|d| **d <= tol).count();
    let collected_seconds: f64 = stats.iter().map(|s| s.seconds).sum();
    let collected_samples: usize = stats
        .iter()
        .filter(|s| s.seconds > 0.0)
        .map(|s| s.samples)
        .sum();
    let t = &settings.teacher;
    let manifest = json!({
        "highmpc_version": env!("CARGO_PKG_VERSION"),
        "complete": complete,
        "seed": settings.seed,
        "shard": [settings.shard.0, settings.shard.1],
        "samples_run": settings.samples,
        "samples_shard": samples,
        "episodes_shard": episodes,
        "passes": stats.iter().map(|s| s.passes).sum::<usize>(),
        "chunks_reused": reused,
        "settings": {
            "steps_per_episode": settings.sim.steps,
            "sim_step": settings.sim.step,
            "episodes_per_chunk": settings.episodes_per_chunk,
            "check_every": settings.check_every,
            "teacher": {
                "samples": t.samples, "max_iterations": t.max_iterations, "reward_tol": t.reward_tol,
                "beta0": t.beta0, "mu0": t.mu0, "sigma0": t.sigma0, "warm": t.warm,
                "warm_sigma0": t.warm_sigma0, "warm_mu_tol": t.warm_mu_tol,
                "past_gate": t.past_gate, "reward": t.reward,
                "solver_tolerance": t.solver.tolerance,
            },
        },
        "solver": {
            "loop_failures": stats.iter().map(|s| s.loop_failures).sum::<usize>(),
            "search_solves": stats.iter().map(|s| s.search_solves).sum::<usize>(),
            "search_failures": stats.iter().map(|s| s.search_failures).sum::<usize>(),
        },
        "label_check": {
            "what": "warm-started label vs a full cold restart of Algorithm 1 at the same state",
            "count": diffs.len(),
            "median_abs_diff_s": q(0.5),
            "p95_abs_diff_s": q(0.95),
            "max_abs_diff_s": diffs.last().copied().unwrap_or(f64::NAN),
            "within_0.02_s": within(0.02),
            "within_0.05_s": within(0.05),
        },
        "timing": {
            "wall_s": wall_s,
            "collected_s": collected_seconds,
            "samples_per_s": if collected_seconds > 0.0 { collected_samples as f64 / collected_seconds } else { f64::NAN },
        },
        "chunks": stats,
        "config": cfg.to_toml(),
    });
    let text =
        serde_json::to_string_pretty(&manifest).map_err(|e| CliError::internal(e.to_string()))?;
    write_atomically(path, text.as_bytes())
        .map_err(|e| CliError::internal(format!("{}: {e}", path.display())))?;
    Ok(manifest)
}

pub fn run(args: CollectArgs, cfg: &Config) -> CliResult {
    let settings = cfg.collect_settings(args.samples, args.seed, args.shard);
    if let Some(0) = args.jobs {
        return Err(CliError::input("--jobs 0: expected an integer >= 1"));
    }
    let m = run_collection(cfg, &settings, &args.out, args.jobs, args.quiet)?;
    println!(
        "collected {} samples ({} episodes, {} passed) into {} in {:.1} s; label check: median |warm − cold| = {:.4} s over {} steps",
        m["samples_shard"],
        m["episodes_shard"],
        m["passes"],
        args.out.display(),
        m["timing"]["wall_s"].as_f64().unwrap_or(f64::NAN),
        m["label_check"]["median_abs_diff_s"].as_f64().unwrap_or(f64::NAN),
        m["label_check"]["count"],
    );
    Ok(())
}
