//! `highmpc collect`: Algorithm 2's data collection, parallel, sharded and resumable.

use super::progress::Terminal;
use super::{experiment_error, CliResult, MethodArg};
use highmpc::config::Config;
use highmpc::experiments::collect::{CollectSettings, TrackTeacher};
use highmpc::experiments::collection::run_collection;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct CollectArgs {
    /// Samples of the whole run (all shards together); each episode gives up to 150
    /// [default: 40 000, or `collect.samples`]. With --track: as many episodes as that many
    /// control steps fill (at least 3); an episode records its steps with a gate ahead.
    #[arg(long, value_parser = super::at_least_one)]
    pub samples: Option<usize>,
    /// Output folder: one `.npz` per chunk of episodes (`collect.episodes_per_chunk`; with
    /// --track named `track-NAME-seedS-shardIIIofKKK-chunkCCCCC.npz`) plus
    /// `manifest-seedS-shardIIIofKKK.json` (settings, chunks, solver statistics). Re-running the
    /// same command continues an interrupted run; a folder holding a run of other settings
    /// (another teacher, track, MPC, ...) is refused, naming the setting.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Seed of the random starts and of the teacher's searches (each episode and each step its
    /// own stream, on the single gate and on a track).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores). The data do not depend on it.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Produce only shard I of K (episodes e with e mod K = I), e.g. `--shard 3/8` for one task
    /// of a job array; the union of the K shards equals the single-machine run (`train --data
    /// DIR`, with or without --track, reads them all, in episode order).
    #[arg(long, default_value = "0/1", value_parser = parse_shard)]
    pub shard: (usize, usize),
    /// The teacher's search at every step: `wml` (Algorithm 1) or `gradient` (gradient ascent
    /// of the smooth reward through the MPC's sensitivities; the manifest then compares its
    /// labels with Algorithm 1's on the checked steps) [default:
    /// `collect.teacher.method`].
    #[arg(long, value_enum)]
    pub teacher: Option<MethodArg>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Collect on a track of gates (a built-in one, `mg2`, or a TOML track file) with the
    /// single gate's teacher (`[collect.teacher]`, its method --teacher, `gradient` searching
    /// all gates ahead through the sensitivities), whose cold search is the track's multi-start
    /// search around the heuristic's times and which continues warm at every step. The
    /// same resumable, sharded, chunked collection as the single gate's, with the single
    /// gate's format with m gates ahead (obs [n, 9·m], t_tra [n, m], gates [n]: the labels of
    /// gates that exist, episode, step, quad [n, 10], gate [n, 2·m]: each gate ahead's [θ, θ̇]);
    /// the manifest holds what the single gate's does (the label checks compare the first
    /// gate's time) and the episodes that passed every gate.
    #[arg(long, value_name = "NAME|FILE")]
    pub track: Option<String>,
    /// Episodes of a track collection (>= 3; all shards together) [default: 48].
    #[arg(long, conflicts_with = "samples")]
    pub episodes: Option<usize>,
    /// Domain randomisation (repeatable): each episode's closed loop flies a world whose entry
    /// KEY (as `eval --perturb`: thrust_scale, drag, delay [s], obs_noise_pos, obs_noise_vel,
    /// obs_noise_att, obs_noise_gate, gate_length_scale, gate_damping_scale, wind [m/s²]) is
    /// drawn uniformly in [LO, HI] (delay: uniformly among the whole simulation steps within
    /// the range), e.g. `--randomize delay=0:0.08 --randomize thrust_scale=0.8:1`. The draws
    /// come from the seed and the episode's index (not the jobs or shards; the starts and the
    /// teacher's searches are the nominal collection's); the teacher still plans with the
    /// MPC's nominal model. The ranges are in the manifest (a resumed run must give the same),
    /// each episode's draws in its chunks[].worlds. Given, it replaces the configuration's
    /// `[collect] randomize`; without either, every world is nominal.
    #[arg(long, value_name = "KEY=LO:HI")]
    pub randomize: Vec<highmpc::task::PerturbationRange>,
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

pub fn run(args: CollectArgs, cfg: &Config) -> CliResult {
    if let Some(track) = super::track::chosen_track(args.track.as_deref(), cfg)? {
        let episodes = match args.samples {
            Some(n) => TrackTeacher::episodes_for_samples(cfg, &track, n),
            None => args.episodes.unwrap_or(48),
        };
        let method = args.teacher.map_or(cfg.collect.teacher.method, Into::into);
        let teacher = TrackTeacher::new(track, episodes, method);
        let mut settings = CollectSettings::on_track(cfg, teacher, args.seed, args.shard);
        randomize(&mut settings, &args);
        return collect(cfg, &settings, &args);
    }
    if args.episodes.is_some() {
        return Err(super::CliError::input(
            "--episodes sets a track collection's length: it needs --track (the single gate \
             collects --samples)",
        ));
    }
    let mut settings = CollectSettings::from_config(cfg, args.samples, args.seed, args.shard);
    if let Some(t) = args.teacher {
        settings.teacher.method = t.into();
    }
    randomize(&mut settings, &args);
    collect(cfg, &settings, &args)
}

/// `--randomize`'s ranges, when given, replace the configuration's `[collect] randomize`
/// (checked with the settings: errors name the option, the key, the range and what is allowed).
fn randomize(settings: &mut CollectSettings, args: &CollectArgs) {
    if !args.randomize.is_empty() {
        settings.randomize = highmpc::task::Randomization {
            ranges: args.randomize.clone(),
        };
    }
}

/// Runs (or resumes) the collection into `--out` and prints its summary.
fn collect(cfg: &Config, settings: &CollectSettings, args: &CollectArgs) -> CliResult {
    let progress = Terminal::new(args.quiet);
    let r =
        run_collection(cfg, settings, &args.out, args.jobs, &progress).map_err(experiment_error)?;
    print!("{}", r.summary.text(&args.out));
    Ok(())
}
