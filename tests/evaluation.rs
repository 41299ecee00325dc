//! The evaluation path behind the headline pass rates: the same starts for every controller, the
//! pass test, the fallback on failed solves, the MLP controller and the summaries.

use highmpc::config::Config;
use highmpc::experiments::eval::{
    evaluation_starts, fly_and_record, fly_episode, perturbation_seed, run_evaluation, summarize,
    track_start, ControllerReport, ControllerSpec, Evaluation, FlightStart,
};
use highmpc::experiments::stats::{wilson_interval, Z95};
use highmpc::experiments::{ExperimentError, Silent};
use highmpc::learn::{train, Dataset, MlpPolicy, Sample, TrainSettings, OBS_DIM, SINGLE_TRACK};
use highmpc::solver::SolverSettings;
use highmpc::task::sim::{GATE_HALF_HEIGHT, GATE_HALF_WIDTH};
use highmpc::task::track::{Track, TrackEpisode, TrackMpc, TrackPolicy};
use highmpc::task::{observation, GateState, StartDistribution, State, TrackDecision};

/// The configuration of these tests (60 steps an episode) and its single-gate MPC.
fn setup() -> (Config, TrackMpc) {
    let mut cfg = Config::default();
    cfg.simulation.steps = 60;
    let mpc = TrackMpc::single_gate(&cfg.scenario.mpc).unwrap();
    (cfg, mpc)
}

/// One single-gate flight of `spec` from `start` in `cfg`'s world with the draws of `seed`, as
/// the evaluation flies it.
fn fly(
    cfg: &Config,
    spec: ControllerSpec,
    policy: Option<&MlpPolicy>,
    start: (State, GateState),
    seed: u64,
) -> Result<TrackEpisode, ExperimentError> {
    let evaluation = Evaluation::new(cfg, vec![spec], 1, 0);
    fly_episode(
        cfg,
        None,
        spec,
        &evaluation,
        policy,
        (start.0, vec![start.1]),
        seed,
    )
}

/// The single-gate evaluation of `spec` on `n` starts of `seed` (its report), and its episodes
/// flown again one by one from the documented starts and draws.
fn evaluate(
    cfg: &Config,
    spec: ControllerSpec,
    policy: Option<&MlpPolicy>,
    seed: u64,
    n: usize,
) -> (ControllerReport, Vec<TrackEpisode>) {
    let evaluation = Evaluation {
        jobs: Some(2),
        ..Evaluation::new(cfg, vec![spec], n, seed)
    };
    let report = run_evaluation(cfg, None, &evaluation, policy, &Silent).unwrap();
    let starts = evaluation_starts(&cfg.scenario.start, seed, n);
    let episodes = (starts.iter().enumerate())
        .map(|(i, &s)| fly(cfg, spec, policy, s, perturbation_seed(seed, i)).unwrap())
        .collect();
    (report.into_iter().next().unwrap(), episodes)
}

/// A policy trained briefly on synthetic labels: not a good one, but a real `MlpPolicy`.
fn some_policy() -> MlpPolicy {
    let mut d = Dataset::new(1);
    for i in 0..24 {
        let x = i as f64;
        let mut obs = [0f64; OBS_DIM];
        for (j, o) in obs.iter_mut().enumerate() {
            *o = ((x + 1.0) * (j as f64 + 1.0) * 0.37).sin();
        }
        d.push(Sample {
            obs: &obs,
            t_tra: &[0.8 + 0.05 * x],
            gates: 1,
            episode: (i / 4) as i64,
            origin: None,
        });
    }
    let settings = TrainSettings {
        epochs: 3,
        batch_size: 8,
        ..TrainSettings::default()
    };
    train(&d, SINGLE_TRACK, &settings, false, |_| {})
        .unwrap()
        .policy
}

#[test]
fn every_controller_flies_from_the_same_starts() {
    let (cfg, _) = setup();
    let starts = evaluation_starts(&cfg.scenario.start, 11, 4);
    let policy = some_policy();
    for spec in [
        ControllerSpec::Standard,
        ControllerSpec::Countdown(1.0),
        ControllerSpec::HighMlp,
    ] {
        let (report, episodes) = evaluate(&cfg, spec, Some(&policy), 11, 4);
        assert_eq!(report.episodes, 4);
        for (ep, start) in episodes.iter().zip(&starts) {
            assert_eq!(ep.trajectory[0], start.0, "{}", spec.name());
            assert_eq!(ep.gate_trajectory[0], [start.1], "{}", spec.name());
        }
    }
}

#[test]
fn the_pass_test_is_the_opening_at_the_interpolated_crossing() {
    let (cfg, mpc) = setup();
    let (_, episodes) = evaluate(&cfg, ControllerSpec::Standard, None, 5, 6);
    let plane = mpc.config().pendulum.pivot[0];
    let mut crossed = 0;
    for ep in &episodes {
        let Some(c) = ep.crossing() else { continue };
        crossed += 1;
        assert_eq!(
            c.passed,
            c.across.abs() <= GATE_HALF_WIDTH && c.along.abs() <= GATE_HALF_HEIGHT
        );
        assert!((c.miss - c.across.hypot(c.along)).abs() < 1e-12);
        assert_eq!(ep.all_passed(), c.passed);
        // The crossing lies in the step whose start is before the plane and whose end is past it.
        let step = cfg.simulation.step;
        let k = (c.time / step).floor() as usize;
        let (before, after) = (ep.trajectory[k][0], ep.trajectory[k + 1][0]);
        assert!(
            before < plane && after >= plane,
            "crossing at {} s: x {before} → {after}",
            c.time
        );
    }
    assert!(crossed > 0);
}

#[test]
fn failed_solves_fall_back_on_hover_and_are_counted() {
    let (mut cfg, mpc) = setup();
    // One Newton iteration never solves the gate problem: every step fails, with no plan ever.
    cfg.solver = SolverSettings::default().with_max_iterations(1);
    cfg.simulation.steps = 5;
    let start = evaluation_starts(&cfg.scenario.start, 2, 1)[0];
    let ep = fly(&cfg, ControllerSpec::Standard, None, start, 0).unwrap();
    assert_eq!(ep.failures, 5);
    let hover = mpc.config().quadrotor.hover_input();
    for s in ep.step_records() {
        assert!(!s.status.is_success());
        assert_eq!(s.input, hover);
    }
    let goal = cfg.scenario.mpc.goal_position();
    let report = summarize("standard".into(), mpc.config(), &goal, &[ep]);
    assert_eq!(report.failures, 5);
    assert_eq!(report.failures_by_status.values().sum::<usize>(), 5);
}

#[test]
fn the_mlp_controller_flies_the_clipped_prediction() {
    let (cfg, mpc) = setup();
    let policy = some_policy();
    let start = evaluation_starts(&cfg.scenario.start, 9, 1)[0];
    let ep = fly(&cfg, ControllerSpec::HighMlp, Some(&policy), start, 0).unwrap();
    let t_max = mpc.config().max_traversal_time();
    let pend = mpc.config().pendulum;
    for s in ep.step_records() {
        let want = policy.predict(&observation(&pend, &s.quad, &s.gate))[0].clamp(0.0, t_max);
        assert_eq!(s.decision, TrackDecision::high(&[want]));
    }
    // And the policy decides the same on its own.
    let track = Track::single_gate(mpc.config(), &StartDistribution::default());
    let tracked = TrackMpc::new(mpc.config(), &track).unwrap();
    let s = ep.step_records().nth(3).unwrap();
    let mut policy = policy;
    let own = policy.decide(&tracked, s.t, &s.quad, &[s.gate], 0);
    assert_eq!(own, s.decision);
}

#[test]
fn summaries_count_what_the_episodes_say() {
    let (cfg, _) = setup();
    let (report, episodes) = evaluate(&cfg, ControllerSpec::Countdown(1.0), None, 21, 8);
    let passes = episodes.iter().filter(|e| e.all_passed()).count();
    assert_eq!(report.episodes, 8);
    assert!((report.pass_rate - passes as f64 / 8.0).abs() < 1e-15);
    assert_eq!(report.pass_rate_ci95, wilson_interval(passes, 8, Z95));
    assert_eq!(
        report.failures,
        episodes.iter().map(|e| e.failures).sum::<usize>()
    );
    assert_eq!(
        report.recovered_by_cold_restart,
        episodes.iter().map(|e| e.recovered).sum::<usize>()
    );
    let last = report.pass_rate_by_tolerance.last().unwrap();
    assert!((last.1 - report.pass_rate).abs() < 1e-15);
    let failed: Vec<usize> = (0..8).filter(|&i| !episodes[i].all_passed()).collect();
    assert_eq!(report.failed_episodes, failed);
    assert_eq!(report.failed_episodes.len() + passes, 8);
}

#[test]
fn an_evaluation_episode_flies_again_from_its_index() {
    let (mut cfg, _) = setup();
    // A perturbed world: the wind's direction and the noise are drawn per episode, so flying
    // episode i again needs its draws as well as its start.
    cfg.perturbation.wind = 2.0;
    cfg.perturbation.obs_noise_pos = 0.02;
    cfg.simulation.steps = 30;
    let (seed, n) = (5, 4);
    let starts = evaluation_starts(&cfg.scenario.start, seed, n);
    let spec = ControllerSpec::Countdown(1.0);
    let (report, episodes) = evaluate(&cfg, spec, None, seed, n);
    let failed: Vec<usize> = (0..n).filter(|&i| !episodes[i].all_passed()).collect();
    assert_eq!(report.failed_episodes, failed);
    for (i, ep) in episodes.iter().enumerate() {
        let from = FlightStart::evaluation_episode(&cfg.scenario.start, seed, i);
        let start = (from.start.0, from.start.1[0]);
        assert_eq!(start, starts[i]);
        let again = fly(&cfg, spec, None, start, from.perturbation_seed).unwrap();
        assert_eq!(again.final_quad(), ep.final_quad(), "episode {i}");
        // Another episode's draws give another flight from the same start.
        let other = FlightStart::evaluation_episode(&cfg.scenario.start, seed, (i + 1) % n);
        let moved = fly(&cfg, spec, None, start, other.perturbation_seed).unwrap();
        assert!(
            (moved.final_quad() - ep.final_quad()).norm() > 1e-6,
            "episode {i}"
        );
    }
}

/// `fly` records the evaluation's episode on either task: the flight from the start and draws
/// of episode `i` of an evaluation of seed `s` (in a perturbed world), its figures, and a
/// summary that says what the episode did.
#[test]
fn a_recorded_flight_is_the_evaluations_episode_on_either_task() {
    let (mut cfg, _) = setup();
    cfg.perturbation.wind = 2.0;
    cfg.perturbation.obs_noise_pos = 0.02;
    // A short flight: the animation's frames (their colour quantisation) are the test's cost.
    cfg.simulation.steps = 4;
    let dir = tempfile::tempdir().unwrap();
    let spec = ControllerSpec::Standard;
    let evaluation = Evaluation::new(&cfg, vec![spec], 1, 0);
    let (seed, i) = (5, 2);
    let mg2 = Track::mg2();
    for track in [None, Some(&mg2)] {
        let from = match track {
            None => FlightStart::evaluation_episode(&cfg.scenario.start, seed, i),
            Some(t) => FlightStart::on_track(track_start(&cfg, t, seed, i), seed, i),
        };
        assert_eq!(from.perturbation_seed, perturbation_seed(seed, i));
        let flown = fly_episode(
            &cfg,
            track,
            spec,
            &evaluation,
            None,
            from.start.clone(),
            from.perturbation_seed,
        )
        .unwrap();
        let out = dir
            .path()
            .join(if track.is_some() { "track" } else { "single" });
        let rec = fly_and_record(&cfg, track, spec, None, from, &out, "f", "t").unwrap();
        assert_eq!(rec.episode.final_quad(), flown.final_quad());
        assert_eq!(rec.passed, flown.all_passed());
        let gates = flown.crossings.len();
        let passed = flown
            .crossings
            .iter()
            .flatten()
            .filter(|c| c.passed)
            .count();
        assert_eq!(rec.label, format!("standard ({passed}/{gates} gates)"));
        let text = std::fs::read_to_string(out.join("f_summary.json")).unwrap();
        let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(summary, rec.summary);
        assert_eq!(summary["controller"], "standard");
        assert_eq!(summary["perturbation"]["wind"], 2.0);
        let figures: &[&str] = match track {
            None => {
                assert_eq!(summary["passed"], flown.all_passed());
                let q = flown.final_quad();
                assert_eq!(
                    summary["final_position"],
                    serde_json::json!([q[0], q[1], q[2]])
                );
                &["f.gif", "f_panels.png", "f_panels.svg"]
            }
            Some(t) => {
                assert_eq!(summary["all_gates_passed"], flown.all_passed());
                assert_eq!(
                    summary["crossings"].as_array().unwrap().len(),
                    t.gates.len()
                );
                let trajectory = summary["trajectory"].as_array().unwrap();
                assert_eq!(trajectory.len(), flown.trajectory.len());
                let last = flown.final_quad().as_slice().to_vec();
                assert_eq!(trajectory.last().unwrap(), &serde_json::json!(last));
                &["f.png", "f.svg"]
            }
        };
        for f in figures {
            assert!(out.join(f).is_file(), "{f}");
        }
    }
}

/// The single-gate network is a high-level policy of the one-gate track: before the gate it
/// decides the clipped prediction of the single gate's observation, and once the gate is
/// behind it weighs no gate.
#[test]
fn the_single_gate_mlp_decides_alike_on_the_one_gate_track() {
    use highmpc::task::MpcConfig;
    use rand::SeedableRng;
    let config = MpcConfig::default();
    let track = Track::single_gate(&config, &StartDistribution::default());
    let tracked = TrackMpc::new(&config, &track).unwrap();
    let single = TrackMpc::single_gate(&config).unwrap();
    let mut policy = some_policy();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    for _ in 0..200 {
        let (quad, gate) = StartDistribution::default().sample(&mut rng);
        let t_max = single.config().max_traversal_time();
        let o = observation(&single.config().pendulum, &quad, &gate);
        let reference = policy.predict(&o)[0].clamp(0.0, t_max);
        let decided = policy.decide(&tracked, 0.3, &quad, &[gate], 0);
        assert_eq!(decided.traversal_times(), &[reference]);
        assert!(policy
            .decide(&tracked, 0.3, &quad, &[gate], 1)
            .traversal_times()
            .is_empty());
    }
}

// ---- heuristic:tuned (issue 26): the rule's V chosen on tuning starts of their own ----

mod tuned {
    use super::*;
    use highmpc::experiments::collect::episode_seed;
    use highmpc::experiments::tuning::{
        track_tuning_starts, tune_heuristic, tuning_perturbation_seed, tuning_starts, TuningResult,
        TuningSettings,
    };
    use highmpc::task::track::Track;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The configuration of a whole single-gate episode (the default 150 steps: the gate is
    /// crossed at about 1.4 s).
    fn full() -> Config {
        Config::default()
    }

    fn on(jobs: usize) -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new()
            .num_threads(jobs)
            .build()
            .unwrap()
    }

    /// Everything of a tuning, NaN-safe (the median miss is NaN without a crossing).
    fn bits(r: &TuningResult) -> (Vec<f64>, Vec<usize>, Vec<u64>, f64, u64) {
        let miss = r.median_miss_m.iter().map(|m| m.to_bits()).collect();
        (r.grid.clone(), r.passes.clone(), miss, r.speed, r.seed)
    }

    #[test]
    fn heuristic_tuned_parses_and_round_trips_its_name() {
        let spec: ControllerSpec = "heuristic:tuned".parse().unwrap();
        assert_eq!(spec, ControllerSpec::HeuristicTuned);
        assert_eq!(spec.name(), "heuristic:tuned");
        assert_eq!(spec.name().parse::<ControllerSpec>(), Ok(spec));
        // Not a speed, and a fixed speed is still one.
        assert!("heuristic:tune".parse::<ControllerSpec>().is_err());
        assert_eq!(
            "heuristic:3.75".parse::<ControllerSpec>(),
            Ok(ControllerSpec::Heuristic(3.75))
        );
        assert!(spec.validate(0.1).is_ok());
    }

    #[test]
    fn heuristic_tuned_is_not_flown_unresolved() {
        let (cfg, _) = super::setup();
        let start = evaluation_starts(&cfg.scenario.start, 1, 1)[0];
        match fly(&cfg, ControllerSpec::HeuristicTuned, None, start, 0) {
            Err(ExperimentError::Setting { field, value, .. }) => {
                assert_eq!((field, value.as_str()), ("controller", "heuristic:tuned"))
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn tuning_starts_never_coincide_with_evaluation_or_collection_starts() {
        let cfg = Config::default();
        let dist = &cfg.scenario.start;
        for seed in [0, 1, 11, 1_000_003] {
            let tuning = tuning_starts(dist, seed, 300);
            assert_eq!(tuning.len(), 300);
            // The same seed and the neighbouring seeds of the evaluation.
            for eval_seed in [seed, seed + 1, seed.saturating_sub(1)] {
                let eval = evaluation_starts(dist, eval_seed, 300);
                for t in &tuning {
                    assert!(
                        eval.iter().all(|e| e.0 != t.0 && e.1 != t.1),
                        "tuning seed {seed} shares a start with evaluation seed {eval_seed}"
                    );
                }
            }
            // Nor a collection's (episode e of collection seed s: stream 0 of its own key).
            for s in [seed, 0, 1] {
                for e in 0..300 {
                    let c = dist.sample(&mut ChaCha8Rng::seed_from_u64(episode_seed(s, e)));
                    assert!(
                        !tuning.contains(&c),
                        "tuning {seed}, collection {s}, episode {e}"
                    );
                }
            }
            // Reproducible: the same seed, the same starts.
            assert_eq!(tuning, tuning_starts(dist, seed, 300));
        }
        // And the track's tuning starts are not its evaluation's.
        let track = Track::mg2();
        let t = track_tuning_starts(&cfg, &track, 11, 50);
        let e = highmpc::experiments::track::track_starts(&cfg, &track, 11, 50);
        assert!(t.iter().all(|s| e.iter().all(|x| x.0 != s.0)));
    }

    #[test]
    fn tuning_is_reproducible_and_independent_of_the_thread_count() {
        let (mut cfg, _) = super::setup();
        cfg.simulation.steps = 60;
        cfg.perturbation.obs_noise_pos = 0.02;
        cfg.perturbation.wind = 0.5;
        let tuning = TuningSettings {
            grid: vec![2.0, 4.0],
            starts: 3,
            seed: 7,
        };
        let run = |jobs| on(jobs).install(|| tune_heuristic(&cfg, None, &tuning, &|| {}).unwrap());
        let one = run(1);
        assert_eq!(bits(&one), bits(&run(2)));
        assert_eq!(bits(&one), bits(&run(1)));
        assert_eq!(one.perturbation, cfg.perturbation);
        // Another seed is another set of starts.
        let other = TuningSettings { seed: 8, ..tuning };
        let starts7 = tuning_starts(&cfg.scenario.start, 7, 3);
        let starts8 = tuning_starts(&cfg.scenario.start, other.seed, 3);
        assert_ne!(starts7, starts8);
    }

    #[test]
    fn the_chosen_speed_passes_most_often_on_the_tuning_starts() {
        let cfg = full();
        let tuning = TuningSettings {
            grid: vec![1.5, 3.0, 5.0],
            starts: 6,
            seed: 3,
        };
        let r = on(2).install(|| tune_heuristic(&cfg, None, &tuning, &|| {}).unwrap());
        // Recounted here, one flight at a time, from the documented starts and draws, through
        // the single gate's flight (`fly_episode`, the paper's closed loop).
        let starts = tuning_starts(&cfg.scenario.start, 3, 6);
        let passes: Vec<usize> = tuning
            .grid
            .iter()
            .map(|&v| {
                (0..6)
                    .filter(|&i| {
                        let seed = tuning_perturbation_seed(3, i);
                        fly(&cfg, ControllerSpec::Heuristic(v), None, starts[i], seed)
                            .unwrap()
                            .all_passed()
                    })
                    .count()
            })
            .collect();
        assert_eq!(r.passes, passes);
        let best = *passes.iter().max().unwrap();
        let chosen = tuning.grid.iter().position(|&v| v == r.speed).unwrap();
        assert_eq!(passes[chosen], best, "{r:?}");
        // Among the ties, the smallest median miss.
        for (i, &p) in passes.iter().enumerate() {
            if p == best && i != chosen {
                assert!(
                    r.median_miss_m[chosen] <= r.median_miss_m[i] || r.median_miss_m[i].is_nan(),
                    "{r:?}"
                );
            }
        }
        assert_eq!(r.pass_rate, best as f64 / 6.0);
        assert_eq!((r.starts, r.seed, r.stream), (6, 3, 2));
    }

    #[test]
    fn an_absurd_speed_loses_to_a_sensible_one() {
        // At 100 m/s the rule asks to be at the gate now (t_tra ≈ 0.03 s) from metres away;
        // at 0.2 m/s it always asks for the end of the horizon. 4 m/s is the best.
        let cfg = full();
        let tuning = TuningSettings {
            grid: vec![0.2, 4.0, 100.0],
            starts: 6,
            seed: 5,
        };
        let r = on(2).install(|| tune_heuristic(&cfg, None, &tuning, &|| {}).unwrap());
        assert_eq!(r.speed, 4.0, "{r:?}");
        assert!(
            r.passes[1] > r.passes[0] && r.passes[1] > r.passes[2],
            "{r:?}"
        );
    }

    fn without_timings(r: &ControllerReport) -> serde_json::Value {
        let mut v = serde_json::to_value(r).unwrap();
        let o = v.as_object_mut().unwrap();
        for key in [
            "solve_ms",
            "step_ms",
            "policy_ms",
            "name",
            "tuned_speed",
            "tuning",
        ] {
            o.remove(key);
        }
        v
    }

    #[test]
    fn the_evaluation_flies_the_tuned_speed_and_reports_it() {
        let mut cfg = Config::default();
        cfg.perturbation.delay = 0.04;
        let tuning = TuningSettings {
            grid: vec![2.0, 4.0],
            starts: 3,
            seed: 1,
        };
        let e = Evaluation {
            jobs: Some(2),
            tuning: tuning.clone(),
            ..Evaluation::new(&cfg, vec![ControllerSpec::HeuristicTuned], 3, 9)
        };
        let reports = run_evaluation(&cfg, None, &e, None, &Silent).unwrap();
        let r = &reports[0];
        assert_eq!(r.name, "heuristic:tuned");
        let t = r.tuning.as_ref().unwrap();
        assert_eq!(r.tuned_speed, Some(t.speed));
        // Tuned in the evaluated world.
        assert_eq!(t.perturbation, cfg.perturbation);
        // Its statistics are those of heuristic:V* on the evaluation's starts.
        let fixed = Evaluation {
            controllers: vec![ControllerSpec::Heuristic(t.speed)],
            ..e.clone()
        };
        let plain = run_evaluation(&cfg, None, &fixed, None, &Silent).unwrap();
        assert_eq!(without_timings(r), without_timings(&plain[0]));
        assert_eq!(plain[0].tuned_speed, None);
        // The JSON and the table say which V it chose.
        let json = serde_json::to_value(r).unwrap();
        assert_eq!(json["tuned_speed"].as_f64(), Some(t.speed));
        assert_eq!(json["tuning"]["passes"].as_array().unwrap().len(), 2);
        let md = highmpc::experiments::eval::markdown_table(&reports);
        assert!(
            md.contains(&format!("| heuristic:tuned (V = {}) |", t.speed)),
            "{md}"
        );
        assert!(md.contains("Tuning of heuristic:tuned"), "{md}");
        // A bad grid is refused before anything flies, naming the field.
        let bad = TuningSettings {
            grid: vec![],
            ..tuning
        };
        let e = Evaluation { tuning: bad, ..e };
        match run_evaluation(&cfg, None, &e, None, &Silent) {
            Err(ExperimentError::Setting { field, .. }) => assert_eq!(field, "tuning.grid"),
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn the_track_tuning_is_reproducible_and_counts_all_gates() {
        let mut cfg = Config::default();
        cfg.simulation.steps = 60;
        let track = Track::mg2();
        let tuning = TuningSettings {
            grid: vec![3.0, 50.0],
            starts: 2,
            seed: 4,
        };
        let run = |jobs| {
            on(jobs).install(|| tune_heuristic(&cfg, Some(&track), &tuning, &|| {}).unwrap())
        };
        let one = run(1);
        assert_eq!(bits(&one), bits(&run(2)));
        assert_eq!(one.passes.len(), 2);
        assert!(one.passes.iter().all(|&n| n <= 2));
        assert!(tuning.grid.contains(&one.speed));
    }
}
