//! `reproduce --track`: the track's whole pipeline with its own report — the search at the
//! mirrored start (one start against several, over seeds, with learning curves and the reward
//! landscape as a heat map), Algorithm 2's collection and training, the closed-loop evaluation
//! of `high-mlp`, `high-search`, `standard`, `heuristic` and `heuristic:tuned` from the same
//! random starts, and flights through every gate.

use super::error::{create_dir, ExperimentError};
use super::eval::{ControllerSpec, HEURISTIC_SPEED};
use super::figures::{track_flight, track_gates};
use super::progress::Progress;
use super::report::ControllerReport;
use super::stats::{paired_comparisons, paired_markdown};
use super::track::{
    collect_track, fly_track, mirrored_start, run_track_evaluation, track_sim, track_starts,
    TrackCollection, TrackEvaluation,
};
use super::tuning::TuningSettings;
use crate::config::Config;
use crate::plot::LearningCurve;
use crate::plot::{learning_curves, loss_curve, reward_heatmap, track_flights, Landscape};
use crate::policy::{search, SearchSettings};
use crate::task::mpc::{GateState, State};
use crate::task::perturbation::Perturbation;
use crate::task::reward::RewardKind;
use crate::task::track::{
    track_search, HeuristicPolicy, Track, TrackMpc, TrackRewardOracle, TrackSearchSettings,
};
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Iterations of the plain (one-start) 2-D Algorithm 1 the multi-start search is compared with.
pub const PLAIN_ITERATIONS: usize = 15;

pub use super::track::ONLINE_SEARCH_EVERY;

/// One search of a [`TrackSearchComparison`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackSearchRun {
    /// Its seed.
    pub seed: u64,
    /// The chosen traversal times \[s\].
    pub traversal_times: Vec<f64>,
    /// Their reward, scored by a cold solve (`None`: it failed).
    pub reward: Option<f64>,
    /// Distinct MPC solves.
    pub solves: usize,
    /// Wall time \[ms\].
    pub wall_ms: f64,
    /// The batch mean reward per iteration, one list per start.
    pub curves: Vec<Vec<f64>>,
}

/// The plain 2-D Algorithm 1 (one start, at the heuristic's times) against the multi-start track
/// search, at one start of the track, over seeds.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackSearchComparison {
    /// The heuristic's times (the starts are placed around them) \[s\].
    pub heuristic_times: Vec<f64>,
    /// Plain Algorithm 1: the multi-start settings' samples, β0 and initial spread,
    /// [`PLAIN_ITERATIONS`] iterations, from the heuristic.
    pub plain: Vec<TrackSearchRun>,
    /// The multi-start search with the given settings.
    pub multi_start: Vec<TrackSearchRun>,
}

/// Runs both searches at `start` for seeds `0..seeds` (each seed's searches in turn; each
/// search's samples in parallel).
pub fn compare_track_searches(
    cfg: &Config,
    track: &Track,
    start: &(State, Vec<GateState>),
    settings: &TrackSearchSettings,
    seeds: u64,
) -> Result<TrackSearchComparison, ExperimentError> {
    let mpc = TrackMpc::new(&cfg.scenario.mpc, track)?;
    let oracle = || {
        TrackRewardOracle::new(
            &mpc,
            cfg.solver.clone(),
            start.0,
            &start.1,
            0,
            RewardKind::Paper,
        )
    };
    let heuristic = HeuristicPolicy::default().times(&mpc, &start.0, &start.1, 0);
    let (mut plain, mut multi_start) = (Vec::new(), Vec::new());
    for seed in 0..seeds {
        let o = oracle();
        let plain_settings = SearchSettings {
            mu0: heuristic.clone(),
            seed,
            max_iterations: PLAIN_ITERATIONS,
            ..settings.search_settings(heuristic.len())
        };
        let t = Instant::now();
        let r = search(&o, &plain_settings)?;
        let wall_ms = t.elapsed().as_secs_f64() * 1e3;
        plain.push(TrackSearchRun {
            seed,
            reward: o.cold_rewards(std::slice::from_ref(&r.mu))[0],
            traversal_times: r.mu,
            solves: o.distinct_solves(),
            wall_ms,
            curves: vec![r.iterations.iter().map(|it| it.mean_reward).collect()],
        });
        let o = oracle();
        let multi_settings = TrackSearchSettings {
            seed,
            ..settings.clone()
        };
        let t = Instant::now();
        let r = track_search(&o, &multi_settings, &heuristic)?;
        multi_start.push(TrackSearchRun {
            seed,
            wall_ms: t.elapsed().as_secs_f64() * 1e3,
            traversal_times: r.mu,
            reward: Some(r.reward),
            solves: o.distinct_solves(),
            curves: r.starts.into_iter().map(|s| s.mean_rewards).collect(),
        });
    }
    Ok(TrackSearchComparison {
        heuristic_times: heuristic,
        plain,
        multi_start,
    })
}

/// The reward of every `(t_1, t_2)` of the grid `xs × ys` at `start` (cold solves, in
/// parallel): `values[j][i]` at `(xs[i], ys[j])`, NaN where the solve failed.
pub fn reward_landscape(
    cfg: &Config,
    track: &Track,
    start: &(State, Vec<GateState>),
    xs: &[f64],
    ys: &[f64],
) -> Result<Vec<Vec<f64>>, ExperimentError> {
    let mpc = TrackMpc::new(&cfg.scenario.mpc, track)?;
    if track.gates_ahead != 2 {
        return Err(ExperimentError::setting(
            "track",
            format!("{} gates ahead", track.gates_ahead),
            "a track with two gates ahead for a landscape over (t_1, t_2)",
        ));
    }
    let oracle = TrackRewardOracle::new(
        &mpc,
        cfg.solver.clone(),
        start.0,
        &start.1,
        0,
        RewardKind::Paper,
    );
    let grid: Vec<Vec<f64>> = ys
        .iter()
        .flat_map(|&y| xs.iter().map(move |&x| vec![x, y]))
        .collect();
    let rewards = oracle.cold_rewards(&grid);
    Ok(rewards
        .chunks(xs.len().max(1))
        .map(|row| row.iter().map(|r| r.unwrap_or(f64::NAN)).collect())
        .collect())
}

/// The sizes of a track reproduction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrackScale {
    /// Episodes of the data collection (the teacher searches at every step).
    pub collect_episodes: usize,
    /// Training epochs.
    pub epochs: usize,
    /// Evaluation episodes of `high-mlp`, `standard` and `heuristic`.
    pub episodes: usize,
    /// Evaluation episodes of `high-search` (the online teacher: slow).
    pub search_episodes: usize,
    /// Seeds of the search comparison.
    pub search_seeds: u64,
    /// Cells per side of the reward landscape.
    pub grid: usize,
}

impl TrackScale {
    /// The full scale: 64 collection episodes, 1000 epochs, 500 evaluation episodes (20 for
    /// high-search), 5 search seeds, a 31 × 31 landscape.
    pub const FULL: TrackScale = TrackScale {
        collect_episodes: 64,
        epochs: 1000,
        episodes: 500,
        search_episodes: 20,
        search_seeds: 5,
        grid: 31,
    };

    /// The reduced scale: 12 collection episodes, 300 epochs, 100 evaluation episodes (4 for
    /// high-search), 3 search seeds, a 15 × 15 landscape.
    pub const QUICK: TrackScale = TrackScale {
        collect_episodes: 12,
        epochs: 300,
        episodes: 100,
        search_episodes: 4,
        search_seeds: 3,
        grid: 15,
    };
}

/// A track reproduction's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackReproduction {
    /// Output folder (created).
    pub out: PathBuf,
    /// The track (two gates ahead, for the landscape).
    pub track: Track,
    /// Reduced scale ([`TrackScale::QUICK`]) instead of [`TrackScale::FULL`].
    pub quick: bool,
    /// Worker threads (`None`: all cores).
    pub jobs: Option<usize>,
    /// Seed of collection, training and evaluation.
    pub seed: u64,
    /// Override of the collection episodes.
    pub collect_episodes: Option<usize>,
    /// Override of the training epochs.
    pub epochs: Option<usize>,
    /// Override of the evaluation episodes (also caps high-search's).
    pub episodes: Option<usize>,
    /// How the collection's teacher searches (Algorithm 1, or the gradient of the smooth
    /// reward through the sensitivities).
    pub teacher: crate::policy::SearchMethod,
    /// How the run was started, quoted in the report.
    pub invocation: String,
}

impl TrackReproduction {
    /// The scale after the overrides.
    pub fn scale(&self) -> TrackScale {
        let mut s = if self.quick {
            TrackScale::QUICK
        } else {
            TrackScale::FULL
        };
        if let Some(n) = self.collect_episodes {
            s.collect_episodes = n;
        }
        if let Some(n) = self.epochs {
            s.epochs = n;
        }
        if let Some(n) = self.episodes {
            s.episodes = n;
            s.search_episodes = s.search_episodes.min(n);
        }
        s
    }
}

/// The result of [`reproduce_track`].
#[derive(Clone, Debug)]
pub struct TrackReproductionOutcome {
    /// Where `report.md`, `results.json`, `config.toml`, `track.toml` and the figures are.
    pub out: PathBuf,
    /// The report (as written to `report.md`).
    pub report: String,
    /// The results (as written to `results.json`).
    pub results: serde_json::Value,
    /// The evaluation, one report per controller.
    pub evaluation: Vec<ControllerReport>,
    /// Wall time of the whole run \[s\].
    pub total_s: f64,
}

/// Runs the track's pipeline into `run.out`.
pub fn reproduce_track(
    cfg: &Config,
    run: &TrackReproduction,
    progress: &dyn Progress,
) -> Result<TrackReproductionOutcome, ExperimentError> {
    let t_all = Instant::now();
    let scale = run.scale();
    let track = &run.track;
    track
        .validate()
        .map_err(|error| crate::task::track::TrackError::Invalid {
            source_name: track.name.clone(),
            error,
        })?;
    if track.gates_ahead != 2 || track.gates.len() < 2 {
        return Err(ExperimentError::setting(
            "track",
            format!(
                "`{}` ({} gates, {} ahead)",
                track.name,
                track.gates.len(),
                track.gates_ahead
            ),
            "a track of at least two gates with gates_ahead = 2 (the report's landscape is over \
             (t_1, t_2))",
        ));
    }
    if scale.collect_episodes < 3 || scale.episodes == 0 || scale.epochs == 0 {
        return Err(ExperimentError::setting(
            "scale",
            format!(
                "{} collection episodes, {} epochs, {} evaluation episodes",
                scale.collect_episodes, scale.epochs, scale.episodes
            ),
            "at least 3 collection episodes, 1 epoch and 1 evaluation episode",
        ));
    }
    let out: &Path = &run.out;
    create_dir(out)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(run.jobs.unwrap_or(0))
        .build()?;
    let threads = pool.current_num_threads();
    let mut timings = serde_json::Map::new();
    let mut report = String::new();
    let _ = writeln!(report, "# highmpc track reproduction: `{}`\n", track.name);
    let _ = writeln!(
        report,
        "highmpc {} — `{}` — seed {} — {threads} threads{}\n",
        env!("CARGO_PKG_VERSION"),
        run.invocation,
        run.seed,
        if run.quick {
            " — **REDUCED SCALE**"
        } else {
            ""
        }
    );
    let _ = writeln!(
        report,
        "{} gates (planes at x = {}), goal ({:.1}, {:.1}, {:.1}), horizon H = {} nodes, α = {}; the track is \
         in `track.toml` (and in `config.toml`'s `[track]`). Scale: {} collection episodes, {} epochs, {} evaluation episodes ({} for \
         high-search), {} search seeds, a {g} × {g} landscape.\n",
        track.gates.len(),
        track
            .gates
            .iter()
            .map(|g| format!("{:.1}", g.plane()))
            .collect::<Vec<_>>()
            .join(", "),
        track.goal[0],
        track.goal[1],
        track.goal[2],
        track.horizon,
        track.mpc_config(&cfg.scenario.mpc).alpha,
        scale.collect_episodes,
        scale.epochs,
        scale.episodes,
        scale.search_episodes,
        scale.search_seeds,
        g = scale.grid,
    );
    let settings = TrackSearchSettings::default();
    let start = mirrored_start(track);

    // 1. The search at the mirrored start: one start against several.
    progress.stage("[1/5] the search at the mirrored start");
    let t = Instant::now();
    let comparison =
        pool.install(|| compare_track_searches(cfg, track, &start, &settings, scale.search_seeds))?;
    timings.insert("search_s".into(), json!(t.elapsed().as_secs_f64()));
    let best = comparison
        .multi_start
        .iter()
        .chain(&comparison.plain)
        .filter_map(|r| r.reward.map(|v| (v, r)))
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, r)| r.traversal_times.clone())
        .unwrap_or_else(|| comparison.heuristic_times.clone());
    let curve = |label: String, runs: &[&Vec<f64>]| {
        let n = runs.iter().map(|c| c.len()).max().unwrap_or(0);
        let (mut mean, mut std) = (Vec::new(), Vec::new());
        for i in 0..n {
            let v: Vec<f64> = runs.iter().filter_map(|c| c.get(i).copied()).collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            mean.push(m);
            std.push((v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt());
        }
        LearningCurve { label, mean, std }
    };
    let mut curves = vec![curve(
        format!("one start ({} it)", PLAIN_ITERATIONS),
        &comparison
            .plain
            .iter()
            .flat_map(|r| &r.curves)
            .collect::<Vec<_>>(),
    )];
    for (k, scale_k) in settings.start_scales.iter().enumerate() {
        let runs: Vec<&Vec<f64>> = comparison
            .multi_start
            .iter()
            .filter_map(|r| r.curves.get(k))
            .collect();
        curves.push(curve(format!("multi-start: {scale_k} × heuristic"), &runs));
    }
    learning_curves(&out.join("track_learning_curves"), &curves, None)?;
    let _ = writeln!(
        report,
        "## 1. Algorithm 1 over (t_1, t_2) at the mirrored start\n"
    );
    let _ = writeln!(
        report,
        "The mirrored start (hovering at (−1, 0, 2), the gates released from θ = π/2 and −π/2) is \
         the hard case: without a weight on the gate planes (`plane_weight = 0`, the \
         paper's weights) the reward has two maxima on one curved ridge; with it, see the \
         landscape below. Plain 2-D Algorithm 1 (N \
         {}, β0 {}, {PLAIN_ITERATIONS} iterations, from the heuristic's times {}) against the \
         multi-start search ({} starts at {:?} × the heuristic, {} iterations each, the best of \
         the final means and best samples rescored cold), seeds 0–{}. Rewards scored by a cold \
         solve.\n",
        settings.samples,
        settings.beta0,
        fmt_times(&comparison.heuristic_times),
        settings.start_scales.len(),
        settings.start_scales,
        settings.iterations,
        scale.search_seeds.saturating_sub(1),
    );
    let _ = writeln!(
        report,
        "| search | seed | traversal times [s] | reward | MPC solves | wall [ms] |\n|---|---|---|---|---|---|"
    );
    for (name, runs) in [
        ("one start", &comparison.plain),
        ("multi-start", &comparison.multi_start),
    ] {
        for r in runs {
            let _ = writeln!(
                report,
                "| {name} | {} | {} | {} | {} | {:.0} |",
                r.seed,
                fmt_times(&r.traversal_times),
                r.reward.map_or("failed".into(), |v| format!("{v:.3}")),
                r.solves,
                r.wall_ms
            );
        }
    }
    let _ = writeln!(
        report,
        "\n![learning curves](track_learning_curves.png)\n\nThe batch mean reward per iteration (mean ± std over seeds), per start.\n"
    );

    // 2. The landscape.
    progress.stage("[2/5] the reward landscape at the mirrored start");
    let t = Instant::now();
    let horizon_s = {
        let mpc = TrackMpc::new(&cfg.scenario.mpc, track)?;
        mpc.config().horizon as f64 * mpc.config().dt
    };
    let n = scale.grid.max(2);
    let axis = |lo: f64, hi: f64| -> Vec<f64> {
        (0..n)
            .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
            .collect()
    };
    // Around the ridge (MG2: t_1 ≈ 0.9–1.3 s, t_2 ≈ 1.8–2.3 s of a 3 s horizon).
    let (xs, ys) = (
        axis(0.15 * horizon_s, 0.65 * horizon_s),
        axis(0.35 * horizon_s, 1.0 * horizon_s),
    );
    let values = pool.install(|| reward_landscape(cfg, track, &start, &xs, &ys))?;
    let mut marks = vec![(
        "heuristic".to_string(),
        comparison.heuristic_times[0],
        comparison.heuristic_times[1],
    )];
    marks.push(("best".to_string(), best[0], best[1]));
    // A one-start search that ended elsewhere: the other maximum.
    if let Some(r) = comparison
        .plain
        .iter()
        .find(|r| (r.traversal_times[0] - best[0]).hypot(r.traversal_times[1] - best[1]) > 0.15)
    {
        marks.push((
            format!("one start, seed {}", r.seed),
            r.traversal_times[0],
            r.traversal_times[1],
        ));
    }
    let landscape = Landscape {
        title: format!("track {}: reward at the mirrored start", track.name),
        x_desc: "t_1 (gate 0) [s]".into(),
        y_desc: "t_2 (gate 1) [s]".into(),
        xs: xs.clone(),
        ys: ys.clone(),
        values: values.clone(),
        marks,
    };
    reward_heatmap(&out.join("track_landscape"), &landscape)?;
    let grid_best = values
        .iter()
        .enumerate()
        .flat_map(|(j, row)| row.iter().enumerate().map(move |(i, v)| (i, j, *v)))
        .filter(|c| c.2.is_finite())
        .max_by(|a, b| a.2.total_cmp(&b.2));
    timings.insert("landscape_s".into(), json!(t.elapsed().as_secs_f64()));
    let _ = writeln!(report, "## 2. The reward landscape\n");
    if let Some((i, j, v)) = grid_best {
        let _ = writeln!(
            report,
            "{n} × {n} cold solves over t_1 ∈ [{:.2}, {:.2}] s, t_2 ∈ [{:.2}, {:.2}] s: the grid's \
             best cell is ({:.3}, {:.3}) with reward {v:.3}; the best search found {} ({:.3}).\n",
            xs[0],
            xs[n - 1],
            ys[0],
            ys[n - 1],
            xs[i],
            ys[j],
            fmt_times(&best),
            comparison
                .multi_start
                .iter()
                .chain(&comparison.plain)
                .filter_map(|r| r.reward)
                .fold(f64::NEG_INFINITY, f64::max)
        );
    }
    let _ = writeln!(report, "![reward landscape](track_landscape.png)\n");

    // 3. Collection and training.
    progress.stage(&format!(
        "[3/5] data collection: {} episodes, the teacher searching at every step",
        scale.collect_episodes
    ));
    let t = Instant::now();
    let collection = TrackCollection {
        episodes: scale.collect_episodes,
        seed: run.seed,
        jobs: run.jobs,
        search_every: 1,
        search: settings.clone(),
        method: run.teacher,
        shard: (0, 1),
    };
    let data = collect_track(cfg, track, &collection, progress)?;
    let data_path = collection.file_in(&out.join("data"), track);
    create_dir(&out.join("data"))?;
    data.write_npz(&data_path)?;
    let collect_s = t.elapsed().as_secs_f64();
    timings.insert("collect_s".into(), json!(collect_s));
    progress.stage(&format!("[4/5] training: {} epochs", scale.epochs));
    let t = Instant::now();
    let train_settings = crate::learn::TrainSettings {
        epochs: scale.epochs,
        ..cfg.train_settings(run.seed)
    };
    progress.begin("train", "epochs", train_settings.epochs as u64);
    let mirror = track.mirror_symmetric(&cfg.scenario.mpc);
    let policy = crate::learn::train(&data, &track.name, &train_settings, mirror, |e| {
        progress.advance(1, &format!("validation MSE {:.4} s²", e.validation_mse));
    })?
    .policy;
    progress.finish();
    let policy_path = out.join("track_policy.safetensors");
    policy
        .save(&policy_path)
        .map_err(|e| ExperimentError::SavePolicy(Box::new(e)))?;
    let record = policy.track_record().cloned();
    if let Some(r) = &record {
        loss_curve(
            &out.join("track_loss_curve"),
            &r.train_mse,
            &r.validation_mse,
            Some(r.best_epoch),
        )?;
    }
    timings.insert("train_s".into(), json!(t.elapsed().as_secs_f64()));
    let _ = writeln!(report, "## 3. Algorithm 2 on the track\n");
    let _ =
        writeln!(
        report,
        "The teacher ({}: the multi-start search at the first step, then a warm 2-D search from \
         its last decision at every step) flew {} random episodes: {} samples (observation \
         relative to each of the 2 gates ahead, 18 inputs; labels t_1, t_2) in {collect_s:.0} s. \
         `data/{}`.\n",
        match run.teacher {
            crate::policy::SearchMethod::Wml => "Algorithm 1",
            crate::policy::SearchMethod::Gradient =>
                "gradient ascent of the smooth reward through the sensitivities",
        },
        scale.collect_episodes,
        data.len(),
        data_path.file_name().map_or(String::new(), |f| f.to_string_lossy().into_owned())
    );
    if let Some(r) = &record {
        let _ = writeln!(
            report,
            "MLP 18 → 32 → 32 → 2, {} epochs, {} training / {} validation / {} test samples (split \
             by episode), best epoch {}: test RMSE per gate [{}] s (the labels' std [{}] s), \
             {:.0} s. {}`track_policy.safetensors`.\n\n![loss curve](track_loss_curve.png)\n",
            scale.epochs,
            r.n_train,
            r.n_validation,
            r.n_test,
            r.best_epoch,
            join(&r.test_rmse, 3),
            join(&r.test_label_std, 3),
            r.seconds,
            if r.mirror_images > 0 {
                format!(
                    "The track is its own mirror image in the plane y = 0, so each of the {} \
                     flown samples' mirror images (Δy, roll, yaw and Δv_y negated, the same \
                     traversal times) joined the data in its sample's episode (the counts \
                     include them). ",
                    r.mirror_images
                )
            } else {
                String::new()
            }
        );
    }

    // 4. Evaluation.
    progress.stage(&format!(
        "[5/5] evaluation: {} episodes per controller, {} for high-search",
        scale.episodes, scale.search_episodes
    ));
    let t = Instant::now();
    let base = TrackEvaluation {
        controllers: vec![
            ControllerSpec::HighMlp,
            ControllerSpec::Standard,
            ControllerSpec::Heuristic(HEURISTIC_SPEED),
            ControllerSpec::HeuristicTuned,
        ],
        episodes: scale.episodes,
        seed: run.seed,
        jobs: run.jobs,
        search_every: 1,
        search: settings.clone(),
        method: run.teacher,
        policy: Some(policy.clone()),
        perturbation: Perturbation::default(),
        tuning: TuningSettings::default(),
    };
    let mut evaluation = run_track_evaluation(cfg, track, &base, progress)?;
    if scale.search_episodes > 0 {
        let online = TrackEvaluation {
            controllers: vec![ControllerSpec::HighSearch],
            episodes: scale.search_episodes,
            search_every: ONLINE_SEARCH_EVERY,
            ..base.clone()
        };
        evaluation.extend(run_track_evaluation(cfg, track, &online, progress)?);
    }
    timings.insert("evaluation_s".into(), json!(t.elapsed().as_secs_f64()));
    let _ = writeln!(report, "## 4. Closed-loop evaluation\n");
    let _ = writeln!(
        report,
        "From the same random starts (evaluation seed {}; high-search flies the first {}): \
         the all-gates pass rate with its Wilson 95 % interval, per gate the pass rate and the \
         median miss where its plane was crossed. `heuristic`: t_i = path length to gate i / \
         {HEURISTIC_SPEED} m/s; `heuristic:tuned`: the same rule with the V that passes most \
         often on 100 tuning starts of its own (1–8 m/s in steps of 0.25); `high-search`: the \
         teacher online, searching every \
         {ONLINE_SEARCH_EVERY} steps (its last decision counted down in between).\n",
        run.seed, scale.search_episodes
    );
    report += &super::report::markdown_table(&evaluation);
    report.push('\n');
    if let Some(line) = ordering_sentence(&evaluation) {
        let _ = writeln!(report, "{line}\n");
    }
    // Start by start, among the controllers that flew all the starts (not high-search's few).
    let paired = paired_comparisons(
        evaluation
            .iter()
            .filter(|r| r.episodes == scale.episodes)
            .map(|r| (r.name.as_str(), r.failed_episodes.as_slice())),
        scale.episodes,
    );
    let _ = writeln!(report, "{}", paired_markdown(&paired));

    // 5. Flights: the first evaluation start and the mirrored start.
    let sim = track_sim(cfg, track);
    let first = track_starts(cfg, track, run.seed, 1).remove(0);
    let mut flight_files = Vec::new();
    for (stem, title, s) in [
        ("track_flights", "the first evaluation start", first),
        (
            "track_flights_mirrored",
            "the mirrored start",
            start.clone(),
        ),
    ] {
        let mut flights = Vec::new();
        let mut gates = None;
        for spec in &base.controllers {
            // The tuned rule flies with the V its evaluation was tuned to.
            let tuned = evaluation.iter().find_map(|r| r.tuned_speed);
            let spec = &match (spec, tuned) {
                (ControllerSpec::HeuristicTuned, Some(v)) => ControllerSpec::Heuristic(v),
                _ => *spec,
            };
            let ep = fly_track(cfg, track, *spec, &base, s.clone(), 0)?;
            let passed = ep
                .crossings
                .iter()
                .filter(|c| c.is_some_and(|c| c.passed))
                .count();
            flights.push(track_flight(
                track,
                &ep,
                format!("{} ({passed}/{} gates)", spec.name(), track.gates.len()),
                sim.step,
            ));
            gates.get_or_insert_with(|| track_gates(track, &ep));
        }
        track_flights(
            &out.join(stem),
            &format!("track {}: flights from {title}", track.name),
            &flights,
            &gates.unwrap_or_default(),
        )?;
        flight_files.push(json!({"figure": format!("{stem}.png"), "start": title,
            "flights": flights.iter().map(|f| &f.label).collect::<Vec<_>>()}));
    }
    let _ = writeln!(
        report,
        "\n## 5. Flights\n\n![flights](track_flights.png)\n\n![flights from the mirrored start](track_flights_mirrored.png)\n\nSide and top views; the gates' centres over the flight dashed, each crossing a dot.\n"
    );
    let total_s = t_all.elapsed().as_secs_f64();
    timings.insert("total_s".into(), json!(total_s));
    let _ = writeln!(report, "## Timings [s]\n");
    for k in [
        "search_s",
        "landscape_s",
        "collect_s",
        "train_s",
        "evaluation_s",
        "total_s",
    ] {
        let v = timings.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
        let _ = writeln!(report, "- {}: {v:.1}", k.trim_end_matches("_s"));
    }
    let results = json!({
        "track": track.name,
        "seed": run.seed,
        "teacher": run.teacher.as_str(),
        "threads": threads,
        "quick": run.quick,
        "search": comparison,
        "landscape": {"t_1": xs, "t_2": ys, "reward": values},
        "collection": {"episodes": scale.collect_episodes, "samples": data.len(), "seconds": collect_s},
        "training": record,
        "evaluation": evaluation,
        "paired": paired,
        "high_search_every": ONLINE_SEARCH_EVERY,
        "flights": flight_files,
        "timings_s": timings,
    });
    let text = serde_json::to_string_pretty(&results)?;
    // The run's configuration holds its track, so `highmpc --config config.toml reproduce`
    // reruns it without another file.
    let recorded = Config {
        track: Some(track.clone()),
        ..cfg.clone()
    };
    let (cfg_toml, track_toml) = (recorded.to_toml(), track.to_toml());
    super::error::write_together(
        out,
        &[
            ("results.json", text.as_bytes()),
            ("config.toml", cfg_toml.as_bytes()),
            ("track.toml", track_toml.as_bytes()),
            ("report.md", report.as_bytes()),
        ],
    )?;
    Ok(TrackReproductionOutcome {
        out: out.to_path_buf(),
        report,
        results,
        evaluation,
        total_s,
    })
}

fn fmt_times(z: &[f64]) -> String {
    format!("({})", join(z, 3))
}

fn join(v: &[f64], digits: usize) -> String {
    v.iter()
        .map(|t| format!("{t:.digits$}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// How `high-mlp`'s all-gates pass rate compares with every other controller flown from as
/// many starts: above, below, or level (the Wilson intervals overlap).
fn ordering_sentence(reports: &[ControllerReport]) -> Option<String> {
    let mlp = reports.iter().find(|r| r.name == "high-mlp")?;
    let parts: Vec<String> = reports
        .iter()
        .filter(|r| r.name != mlp.name && r.episodes == mlp.episodes)
        .map(|r| {
            let (a, b) = (mlp.pass_rate_ci95, r.pass_rate_ci95);
            let verdict = if a[0] > b[1] {
                "above, the intervals disjoint"
            } else if a[1] < b[0] {
                "below, the intervals disjoint"
            } else {
                "level (the intervals overlap)"
            };
            format!("`{}`: {verdict}", r.name)
        })
        .collect();
    (!parts.is_empty()).then(|| format!("high-mlp against {}.", parts.join("; ")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(name: &str, episodes: usize, ci: [f64; 2]) -> ControllerReport {
        let none: &[crate::task::track::sim::TrackEpisode] = &[];
        let mut r = super::super::report::summarize(
            name.into(),
            &crate::task::MpcConfig::default(),
            &[0.0; 3],
            none,
        );
        r.episodes = episodes;
        r.pass_rate = 0.5 * (ci[0] + ci[1]);
        r.pass_rate_ci95 = ci;
        r
    }

    #[test]
    fn the_ordering_sentence_compares_intervals_from_as_many_starts() {
        let reports = [
            report("high-mlp", 500, [0.82, 0.88]),
            report("standard", 500, [0.49, 0.58]),
            report("heuristic", 500, [0.97, 0.99]),
            report("high-search", 20, [0.76, 0.99]),
        ];
        assert_eq!(
            ordering_sentence(&reports).unwrap(),
            "high-mlp against `standard`: above, the intervals disjoint; `heuristic`: below, \
             the intervals disjoint."
        );
        let level = [
            report("high-mlp", 500, [0.82, 0.88]),
            report("heuristic", 500, [0.87, 0.9]),
        ];
        assert!(ordering_sentence(&level).unwrap().contains("level"));
        assert_eq!(ordering_sentence(&reports[1..]), None);
    }
}
