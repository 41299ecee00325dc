//! The evaluation path behind the headline pass rates: the same starts for every controller, the
//! pass test, the fallback on failed solves, the MLP controller and the summaries.

use highmpc::config::Config;
use highmpc::experiments::eval::{
    evaluate, evaluation_starts, fly, summarize, ClosedLoop, ControllerSpec, FlightStart,
    MlpHighLevel,
};
use highmpc::experiments::stats::{wilson_interval, Z95};
use highmpc::learn::{train, Dataset, MlpPolicy, Sample, TrainSettings, OBS_DIM};
use highmpc::solver::SolverSettings;
use highmpc::task::sim::{GATE_HALF_HEIGHT, GATE_HALF_WIDTH};
use highmpc::task::{observation, Decision, GateMpc, HighLevelPolicy};

fn setup() -> (Config, GateMpc, ClosedLoop) {
    let cfg = Config::default();
    let mpc = GateMpc::new(cfg.scenario.mpc.clone()).unwrap();
    let mut loop_ = ClosedLoop::from_config(&cfg);
    loop_.sim.steps = 60;
    (cfg, mpc, loop_)
}

/// A policy trained briefly on synthetic labels: not a good one, but a real `MlpPolicy`.
fn some_policy() -> MlpPolicy {
    let mut d = Dataset::new();
    for i in 0..24 {
        let x = i as f64;
        let mut obs = [0f32; OBS_DIM];
        for (j, o) in obs.iter_mut().enumerate() {
            *o = ((x + 1.0) * (j as f64 + 1.0) * 0.37).sin() as f32;
        }
        d.push(Sample {
            obs,
            t_tra: 0.8 + 0.05 * x as f32,
            episode: (i / 4) as i64,
            step: (i % 4) as i64,
            quad: [0.0; 10],
            gate: [0.0, 0.0],
        });
    }
    let settings = TrainSettings {
        epochs: 3,
        batch_size: 8,
        ..TrainSettings::default()
    };
    train(&d, &settings, |_| {}).unwrap().policy
}

#[test]
fn every_controller_flies_from_the_same_starts() {
    let (cfg, mpc, setup) = setup();
    let starts = evaluation_starts(&cfg.scenario.start, 11, 4);
    let policy = some_policy();
    for spec in [
        ControllerSpec::Standard,
        ControllerSpec::Countdown(1.0),
        ControllerSpec::HighMlp,
    ] {
        let (report, episodes) =
            evaluate(&mpc, spec, Some(&policy), &setup, &starts, 11, &|| {}).unwrap();
        assert_eq!(report.episodes, 4);
        for (ep, start) in episodes.iter().zip(&starts) {
            assert_eq!(ep.steps[0].quad, start.0, "{}", spec.name());
            assert_eq!(ep.steps[0].gate, start.1, "{}", spec.name());
        }
    }
}

#[test]
fn the_pass_test_is_the_opening_at_the_interpolated_crossing() {
    let (cfg, mpc, setup) = setup();
    let starts = evaluation_starts(&cfg.scenario.start, 5, 6);
    let (_, episodes) = evaluate(
        &mpc,
        ControllerSpec::Standard,
        None,
        &setup,
        &starts,
        5,
        &|| {},
    )
    .unwrap();
    let plane = mpc.config().pendulum.pivot[0];
    let mut crossed = 0;
    for ep in &episodes {
        let Some(c) = ep.crossing else { continue };
        crossed += 1;
        assert_eq!(
            c.passed,
            c.across.abs() <= GATE_HALF_WIDTH && c.along.abs() <= GATE_HALF_HEIGHT
        );
        assert!((c.miss - c.across.hypot(c.along)).abs() < 1e-12);
        assert_eq!(ep.passed(), c.passed);
        // The crossing lies in the step whose start is before the plane and whose end is past it.
        let step = setup.sim.step;
        let k = (c.time / step).floor() as usize;
        let before = ep.steps[k].quad[0];
        let after = ep.steps.get(k + 1).map_or(ep.final_quad[0], |s| s.quad[0]);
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
    let (cfg, mpc, mut setup) = setup();
    // One Newton iteration never solves the gate problem: every step fails, with no plan ever.
    setup.solver = SolverSettings::default().with_max_iterations(1);
    setup.sim.steps = 5;
    let start = evaluation_starts(&cfg.scenario.start, 2, 1)[0];
    let ep = fly(&mpc, ControllerSpec::Standard, None, &setup, start, 0).unwrap();
    assert_eq!(ep.failures, 5);
    let hover = mpc.config().quadrotor.hover_input();
    for s in &ep.steps {
        assert!(!s.status.is_success());
        assert_eq!(s.input, hover);
    }
    let report = summarize(&mpc, ControllerSpec::Standard, &[ep]);
    assert_eq!(report.failures, 5);
    assert_eq!(report.failures_by_status.values().sum::<usize>(), 5);
}

#[test]
fn the_mlp_controller_flies_the_clipped_prediction() {
    let (cfg, mpc, setup) = setup();
    let policy = some_policy();
    let start = evaluation_starts(&cfg.scenario.start, 9, 1)[0];
    let ep = fly(
        &mpc,
        ControllerSpec::HighMlp,
        Some(&policy),
        &setup,
        start,
        0,
    )
    .unwrap();
    let t_max = mpc.config().max_traversal_time();
    let pend = mpc.config().pendulum;
    for s in &ep.steps {
        let want = policy
            .predict(&observation(&pend, &s.quad, &s.gate))
            .clamp(0.0, t_max);
        assert_eq!(
            s.decision,
            Decision::High {
                traversal_time: want
            }
        );
    }
    // And the wrapper decides the same on its own.
    let mut hl = MlpHighLevel::new(&policy, &mpc);
    let s = &ep.steps[3];
    assert_eq!(hl.decide(s.t, &s.quad, &s.gate), s.decision);
}

#[test]
fn summaries_count_what_the_episodes_say() {
    let (cfg, mpc, setup) = setup();
    let starts = evaluation_starts(&cfg.scenario.start, 21, 8);
    let (report, episodes) = evaluate(
        &mpc,
        ControllerSpec::Countdown(1.0),
        None,
        &setup,
        &starts,
        21,
        &|| {},
    )
    .unwrap();
    let passes = episodes.iter().filter(|e| e.passed()).count();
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
    let failed: Vec<usize> = (0..8).filter(|&i| !episodes[i].passed()).collect();
    assert_eq!(report.failed_episodes, failed);
    assert_eq!(report.failed_episodes.len() + passes, 8);
}

#[test]
fn an_evaluation_episode_flies_again_from_its_index() {
    let (cfg, mpc, mut setup) = setup();
    // A perturbed world: the wind's direction and the noise are drawn per episode, so flying
    // episode i again needs its draws as well as its start.
    setup.perturbation.wind = 2.0;
    setup.perturbation.obs_noise_pos = 0.02;
    setup.sim.steps = 30;
    let (seed, n) = (5, 4);
    let starts = evaluation_starts(&cfg.scenario.start, seed, n);
    let spec = ControllerSpec::Countdown(1.0);
    let (_, episodes) = evaluate(&mpc, spec, None, &setup, &starts, seed, &|| {}).unwrap();
    for (i, ep) in episodes.iter().enumerate() {
        let from = FlightStart::evaluation_episode(&cfg.scenario.start, seed, i);
        assert_eq!(from.start, starts[i]);
        let again = fly(&mpc, spec, None, &setup, from.start, from.perturbation_seed).unwrap();
        assert_eq!(again.final_quad, ep.final_quad, "episode {i}");
        // Another episode's draws give another flight from the same start.
        let other = FlightStart::evaluation_episode(&cfg.scenario.start, seed, (i + 1) % n);
        let moved = fly(
            &mpc,
            spec,
            None,
            &setup,
            from.start,
            other.perturbation_seed,
        )
        .unwrap();
        assert!(
            (moved.final_quad - ep.final_quad).norm() > 1e-6,
            "episode {i}"
        );
    }
}

/// The single-gate network is a high-level policy of the one-gate track: before the gate it
/// decides what `high-mlp` decides on the single gate (the same observation, clipped alike),
/// and once the gate is behind it weighs no gate.
#[test]
fn the_single_gate_mlp_decides_alike_on_the_one_gate_track() {
    use highmpc::task::track::{Track, TrackMpc, TrackPolicy};
    use highmpc::task::{MpcConfig, StartDistribution};
    use rand::SeedableRng;
    let config = MpcConfig::default();
    let track = Track::single_gate(&config, &StartDistribution::default());
    let tracked = TrackMpc::new(&config, &track).unwrap();
    let single = GateMpc::new(config.clone()).unwrap();
    let mut policy = some_policy();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    for _ in 0..200 {
        let (quad, gate) = StartDistribution::default().sample(&mut rng);
        let reference = highmpc::experiments::eval::MlpHighLevel::new(&policy, &single)
            .decide(0.3, &quad, &gate);
        let decided = policy.decide(&tracked, 0.3, &quad, &[gate], 0);
        assert_eq!(
            decided.traversal_times(),
            &[reference.traversal_time().unwrap()]
        );
        assert!(policy
            .decide(&tracked, 0.3, &quad, &[gate], 1)
            .traversal_times()
            .is_empty());
    }
}
