//! Tracks of gates on the command line: `search --track`, `eval --track`, and `highmpc track`
//! (print a built-in track, or check a track file).

use super::progress::Terminal;
use super::{experiment_error, read_input, CliError, CliResult};
use highmpc::config::Config;
use highmpc::experiments::eval::ControllerSpec;
use highmpc::experiments::stats::{paired_comparisons, paired_markdown};
use highmpc::experiments::track::{
    mirrored_start, parse_track_start, run_track_evaluation, track_estimation,
    track_markdown_table, track_search_at, TrackEvaluation,
};
use highmpc::task::track::{Track, TrackSearchSettings};
use std::path::{Path, PathBuf};

/// A built-in track (`single`, `mg2`) or a track file; errors say which were tried.
pub fn load_track(name_or_path: &str) -> Result<Track, CliError> {
    Track::resolve(name_or_path).map_err(|e| CliError::input(format!("--track: {e}")))
}

pub fn flag_of(field: &str) -> Option<&'static str> {
    Some(match field {
        "episodes" => "--episodes",
        "jobs" => "--jobs",
        "search_every" => "--search-every",
        "controller" => "--controller",
        "gates" => "--case",
        "policy" => "--policy",
        "data" => "--data",
        "track" => "--track",
        "scale" => "--collect-episodes, --epochs or --episodes",
        _ => return None,
    })
}

/// `highmpc search --track T [--case FILE] [--seed S] [--json]`.
pub fn search(
    cfg: &Config,
    track: &str,
    case: Option<&Path>,
    seed: Option<u64>,
    json: bool,
) -> CliResult {
    let track = load_track(track)?;
    let start = match case {
        Some(path) => parse_track_start(&read_input(path)?, &track)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?,
        None => mirrored_start(&track),
    };
    let settings = TrackSearchSettings {
        seed: seed.unwrap_or(0),
        ..TrackSearchSettings::default()
    };
    let out = track_search_at(cfg, &track, &start, &settings)
        .map_err(|e| experiment_error(e, flag_of))?;
    if json {
        let json = serde_json::json!({
            "method": "wml",
            "track": track.name,
            "traversal_times": out.traversal_times,
            "reward": out.reward,
            "gates": out.gates,
            "heuristic_times": out.heuristic_times,
            "starts": out.search.starts,
            "best_start": out.search.best_start,
            "iterations": out.search.search.iterations.iter().map(|r| serde_json::json!({
                "mean_reward": r.mean_reward, "mu": r.mu, "sigma": r.sigma, "failures": r.failures,
            })).collect::<Vec<_>>(),
            "distinct_solves": out.solves,
            "wall_ms": out.wall_ms,
            "settings": settings,
            "start": {"quad": start.0.as_slice(), "gates": start.1.iter().map(|g| [g[0], g[1]]).collect::<Vec<_>>()},
            "config": cfg.to_toml(),
        });
        println!("{json}");
        return Ok(());
    }
    println!(
        "track {}: multi-start Algorithm 1 over {} traversal times, {} starts, {} MPC solves in {:.0} ms",
        track.name,
        out.traversal_times.len(),
        out.search.starts.len(),
        out.solves,
        out.wall_ms
    );
    for (i, s) in out.search.starts.iter().enumerate() {
        let r = s.reward.map_or("failed".into(), |r| format!("{r:.3}"));
        let best = s.best_sample.as_ref().map_or(String::new(), |(z, r)| {
            format!(", best sample {} ({r:.3})", fmt_times(z))
        });
        println!(
            "  start {i}: from {} to {} (reward {r}{best})",
            fmt_times(&s.mu0),
            fmt_times(&s.mu)
        );
    }
    println!(
        "traversal times* = {} s (reward {:.3}; heuristic {} s)",
        fmt_times(&out.traversal_times),
        out.reward,
        fmt_times(&out.heuristic_times)
    );
    for g in &out.gates {
        let miss = g
            .miss_at_crossing_m
            .map_or("no crossing".into(), |m| format!("{m:.3} m"));
        println!(
            "  gate {}: t = {:.3} s, y–z error {:.3} m, plan crosses at {miss} ({})",
            g.gate,
            g.t_tra,
            g.yz_error_m,
            if g.plan_passes { "inside" } else { "outside" }
        );
    }
    Ok(())
}

fn fmt_times(z: &[f64]) -> String {
    let items: Vec<String> = z.iter().map(|t| format!("{t:.3}")).collect();
    format!("({})", items.join(", "))
}

/// `highmpc eval --track T`: the options of `eval` that apply to a track.
pub fn eval(cfg: &Config, track: &str, args: &super::eval::EvalArgs) -> CliResult {
    let track = load_track(track)?;
    let policy = match &args.policy {
        Some(path) => Some(
            highmpc::learn::track::TrackMlp::load(path)
                .map_err(|e| CliError::input(e.to_string()))?,
        ),
        None => None,
    };
    let controllers = if args.controllers.is_empty() {
        let mut c = vec![
            ControllerSpec::Standard,
            ControllerSpec::Heuristic(highmpc::experiments::eval::HEURISTIC_SPEED),
        ];
        if policy.is_some() {
            c.insert(0, ControllerSpec::HighMlp);
        }
        c
    } else {
        args.controllers.clone()
    };
    let (episodes, seed) = (
        args.episodes.unwrap_or(cfg.eval.episodes),
        args.seed.unwrap_or(cfg.eval.seed),
    );
    let evaluation = TrackEvaluation {
        controllers,
        episodes,
        seed,
        jobs: args.jobs,
        search_every: args.search_every,
        search: TrackSearchSettings::default(),
        policy,
        perturbation: cfg.perturbation,
    };
    let reports = run_track_evaluation(cfg, &track, &evaluation, &Terminal::new(args.quiet))
        .map_err(|e| experiment_error(e, flag_of))?;
    let missed = reports
        .iter()
        .map(|r| (r.name.as_str(), r.failed_episodes.as_slice()));
    let paired = paired_comparisons(missed, episodes);
    if args.json {
        println!(
            "{}",
            serde_json::json!({"track": track.name, "controllers": reports, "paired": paired, "seed": seed, "episodes": episodes, "search_every": args.search_every, "perturbation": cfg.perturbation, "estimation": track_estimation(cfg, &cfg.perturbation), "config": cfg.to_toml()})
        );
    } else {
        println!(
            "track {}: {episodes} episodes, seed {seed}, world: {}, estimation: {}",
            track.name,
            describe_perturbation(&cfg.perturbation),
            track_estimation(cfg, &cfg.perturbation).describe()
        );
        print!("{}", track_markdown_table(&reports));
        print!("{}", paired_markdown(&paired));
    }
    Ok(())
}

/// The entries of a perturbation that are not nominal (`thrust_scale = 0.85, wind = 3`), or
/// `nominal`.
fn describe_perturbation(p: &highmpc::task::Perturbation) -> String {
    let table = toml::Table::try_from(p).unwrap_or_default();
    let nominal = toml::Table::try_from(highmpc::task::Perturbation::default()).unwrap_or_default();
    let changed: Vec<String> = table
        .iter()
        .filter(|(k, v)| nominal.get(*k) != Some(*v))
        .map(|(k, v)| format!("{k} = {v}"))
        .collect();
    if changed.is_empty() {
        "nominal".into()
    } else {
        changed.join(", ")
    }
}

#[derive(clap::Args)]
pub struct TrackArgs {
    /// A built-in track (`single`, `mg2`) to print as TOML, the start of a file of your own.
    #[arg(default_value = "mg2")]
    name: String,
    /// Check a track file instead (exit 0 and "ok", or the field, the value and what is
    /// allowed).
    #[arg(long, value_name = "FILE", conflicts_with = "name")]
    check: Option<PathBuf>,
}

/// `highmpc track`.
pub fn run(args: TrackArgs) -> CliResult {
    if let Some(path) = &args.check {
        let text = read_input(path)?;
        Track::from_toml_str(&text, &path.display().to_string())
            .map_err(|e| CliError::input(e.to_string()))?;
        println!("{}: ok", path.display());
        return Ok(());
    }
    let track = Track::builtin(&args.name).ok_or_else(|| {
        CliError::input(format!(
            "unknown built-in track `{}`: expected single or mg2",
            args.name
        ))
    })?;
    print!(
        "# highmpc track `{}`: `--track FILE` reads a file like this one. Gates are flown in\n\
         # order of their planes (x = pivot[0] or center[0]); kind = \"pendulum\" or \"linear\".\n\
         # plane_weight: the High-MPC bump's weight on x (the gate plane); absent: the x weight\n\
         # of the configuration's q_track (0 by default, as the paper weighs its one gate).\n{}",
        track.name,
        track.to_toml()
    );
    Ok(())
}

/// `highmpc collect --track T --out DIR`: the track's teacher from random starts, one `.npz`.
pub fn collect(cfg: &Config, track: &str, args: &super::collect::CollectArgs) -> CliResult {
    if args.samples.is_some() || args.shard != (0, 1) || args.teacher.is_some() {
        return Err(CliError::input(
            "--track collects whole episodes (--episodes) with the track's own teacher: \
             --samples, --shard and --teacher are for the single gate",
        ));
    }
    let track = load_track(track)?;
    let collection = highmpc::experiments::track::TrackCollection {
        episodes: args.episodes.unwrap_or(48),
        seed: args.seed,
        jobs: args.jobs,
        search_every: 1,
        search: TrackSearchSettings::default(),
    };
    std::fs::create_dir_all(&args.out)
        .map_err(|e| CliError::input(format!("{}: cannot create: {e}", args.out.display())))?;
    let data = highmpc::experiments::track::collect_track(
        cfg,
        &track,
        &collection,
        &Terminal::new(args.quiet),
    )
    .map_err(|e| experiment_error(e, flag_of))?;
    let path = args
        .out
        .join(format!("track-{}-seed{}.npz", track.name, args.seed));
    data.write_npz(&path)
        .map_err(|e| CliError::internal(e.to_string()))?;
    println!(
        "{} samples from {} episodes of track {} -> {}",
        data.len(),
        collection.episodes,
        track.name,
        path.display()
    );
    Ok(())
}

/// `highmpc train --track T --data DIR --out FILE.json`.
///
/// Every sample's mirror image in the plane `y = 0` joins the data when the track is its own
/// mirror image (`mg2` is) and `no_mirror` is not set.
pub fn train(
    cfg: &Config,
    track: &str,
    data: &Path,
    out: &Path,
    settings: &highmpc::learn::TrainSettings,
    no_mirror: bool,
    quiet: bool,
) -> CliResult {
    let track = load_track(track)?;
    let mirror = !no_mirror && track.mirror_symmetric(&cfg.scenario.mpc);
    let policy = highmpc::experiments::track::train_track_dir(
        data,
        &track,
        settings,
        mirror,
        out,
        &Terminal::new(quiet),
    )
    .map_err(|e| experiment_error(e, flag_of))?;
    if let Some(r) = &policy.record {
        let rmse: Vec<String> = r.test_rmse.iter().map(|v| format!("{v:.3}")).collect();
        let std: Vec<String> = r.test_label_std.iter().map(|v| format!("{v:.3}")).collect();
        println!(
            "track {}: {} training / {} validation / {} test samples ({} of them mirror images), \
             best epoch {}, test RMSE per gate [{}] s (label std [{}] s), {:.0} s -> {}",
            track.name,
            r.n_train,
            r.n_validation,
            r.n_test,
            r.mirror_images,
            r.best_epoch,
            rmse.join(", "),
            std.join(", "),
            r.seconds,
            out.display()
        );
    }
    Ok(())
}

/// `highmpc fly --track T --out DIR`: one flight along a track, as a figure and a summary.
pub fn fly(cfg: &Config, track: &str, args: &super::eval::FlyArgs) -> CliResult {
    use highmpc::experiments::track::{fly_track, track_start};
    use highmpc::experiments::track_reproduce::{track_flight, track_gates};
    let track = load_track(track)?;
    let policy = match &args.policy {
        Some(path) => Some(
            highmpc::learn::track::TrackMlp::load(path)
                .map_err(|e| CliError::input(e.to_string()))?,
        ),
        None => None,
    };
    let spec = args.controller.unwrap_or(if policy.is_some() {
        ControllerSpec::HighMlp
    } else {
        ControllerSpec::Standard
    });
    if spec == ControllerSpec::HighMlp && policy.is_none() {
        return Err(CliError::input(
            "controller high-mlp on a track needs --policy FILE.json (from `highmpc train --track`)",
        ));
    }
    let start = match (&args.case, args.seed) {
        (Some(path), _) => parse_track_start(&read_input(path)?, &track)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?,
        (None, Some(seed)) => track_start(cfg, &track, seed, args.episode.unwrap_or(0)),
        (None, None) => mirrored_start(&track),
    };
    let evaluation = TrackEvaluation {
        controllers: vec![spec],
        episodes: 1,
        seed: args.seed.unwrap_or(0),
        jobs: Some(1),
        search_every: 1,
        search: TrackSearchSettings::default(),
        policy,
        perturbation: cfg.perturbation,
    };
    if let Some(p) = &evaluation.policy {
        highmpc::experiments::track::check_policy(p, &track)
            .map_err(|e| experiment_error(e, flag_of))?;
    }
    // In a perturbed world, the draws of that evaluation episode (episode 0 without --seed).
    let draws =
        highmpc::experiments::eval::perturbation_seed(evaluation.seed, args.episode.unwrap_or(0));
    let episode = fly_track(cfg, &track, spec, &evaluation, start.clone(), draws)
        .map_err(|e| experiment_error(e, flag_of))?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| CliError::input(format!("{}: cannot create: {e}", args.out.display())))?;
    let stem = format!("track-flight-{}", spec.name().replace(':', "_"));
    let sim = highmpc::experiments::track::track_sim(cfg, &track);
    let passed = episode
        .crossings
        .iter()
        .filter(|c| c.is_some_and(|c| c.passed))
        .count();
    let label = format!("{} ({passed}/{} gates)", spec.name(), track.gates.len());
    let flight = track_flight(&track, &episode, label.clone(), sim.step);
    highmpc::plot::track_flights(
        &args.out.join(&stem),
        &format!("track {}: {label}", track.name),
        std::slice::from_ref(&flight),
        &track_gates(&track, &episode),
    )
    .map_err(|e| CliError::internal(e.to_string()))?;
    let summary = serde_json::json!({
        "track": track.name,
        "controller": spec.name(),
        "all_gates_passed": episode.all_passed(),
        "crossings": episode.crossings,
        "final_goal_distance_m": episode.goal_distance(&track.goal),
        "failures": episode.failures,
        "median_solve_ms": episode.median_solve_time.as_secs_f64() * 1e3,
        "decisions": episode.decisions,
        "trajectory": episode.trajectory.iter().map(|q| q.as_slice().to_vec()).collect::<Vec<_>>(),
        "inputs": episode.inputs.iter().map(|u| u.as_slice().to_vec()).collect::<Vec<_>>(),
        "start": {"quad": start.0.as_slice(), "gates": start.1.iter().map(|g| [g[0], g[1]]).collect::<Vec<_>>()},
        "perturbation": evaluation.perturbation,
        "estimation": track_estimation(cfg, &evaluation.perturbation),
    });
    let path = args.out.join(format!("{stem}_summary.json"));
    highmpc::io::write_atomic(&path, summary.to_string().as_bytes())
        .map_err(|e| CliError::internal(format!("{}: {e}", path.display())))?;
    println!(
        "{label}: {} — wrote {}/{stem}.png and {stem}_summary.json",
        if episode.all_passed() { "PASS" } else { "MISS" },
        args.out.display()
    );
    Ok(())
}
