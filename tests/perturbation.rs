//! Evaluation in a perturbed world: nominal settings change nothing, each perturbation changes
//! the flight, the draws are the same for every controller and for any thread count.

use highmpc::config::Config;
use highmpc::experiments::eval::{run_evaluation, ControllerReport, ControllerSpec, Evaluation};
use highmpc::experiments::progress::Silent;
use highmpc::solver::SolverSettings;
use highmpc::task::track::run_track_episode;
use highmpc::task::{FlightController, MpcConfig, Perturbation, SimConfig, StartDistribution};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The fixed test flight: standard MPC from one random start for 60 steps, in the world `p`
/// (`None`: the nominal world with the draws of seed 0); the true states.
fn fly(p: Option<(&Perturbation, u64)>) -> Vec<[f64; 10]> {
    let controller =
        FlightController::single_gate(&MpcConfig::default(), SolverSettings::default()).unwrap();
    let start = StartDistribution::default().sample(&mut ChaCha8Rng::seed_from_u64(4));
    let sim = SimConfig {
        steps: 60,
        ..SimConfig::default()
    };
    let policy = &mut highmpc::task::track::StandardPolicy;
    let nominal = Perturbation::default();
    let (p, seed) = p.unwrap_or((&nominal, 0));
    let start = (start.0, vec![start.1]);
    let ep = run_track_episode(controller, policy, start, &sim, p, seed);
    ep.trajectory.iter().map(|&q| q.into()).collect()
}

fn flight(p: &Perturbation, seed: u64) -> Vec<[f64; 10]> {
    fly(Some((p, seed)))
}

#[test]
fn nominal_values_are_nominal_and_each_perturbation_changes_the_flight() {
    let nominal = flight(&Perturbation::default(), 1);
    // The nominal world is one whatever its seed.
    assert_eq!(fly(None), nominal);
    // Nominal values written explicitly are nominal, whatever the seed.
    let mut p = Perturbation::default();
    for (k, v) in [
        ("thrust_scale", 1.0),
        ("delay", 0.0),
        ("drag", 0.0),
        ("wind", 0.0),
    ] {
        p.set(k, v).unwrap();
    }
    assert!(p.is_nominal());
    assert_eq!(flight(&p, 99), nominal);
    for (k, v) in [
        ("thrust_scale", 0.9),
        ("drag", 0.3),
        ("delay", 0.04),
        ("obs_noise_pos", 0.02),
        ("obs_noise_vel", 0.05),
        ("obs_noise_att", 0.02),
        ("gate_length_scale", 1.1),
        ("gate_damping_scale", 3.0),
        ("wind", 1.0),
    ] {
        let mut p = Perturbation::default();
        p.set(k, v).unwrap();
        let f = flight(&p, 1);
        if k.starts_with("gate") {
            // The real gate moves differently; the quadrotor only reacts through the gate it
            // is shown (the true gate state), so its flight changes too.
            assert_ne!(f, nominal, "{k}");
        } else {
            // The first recorded state is the start; the flight departs from it afterwards.
            assert_eq!(f[0], nominal[0], "{k}");
            assert_ne!(f, nominal, "{k}");
        }
        // Deterministic given the seed.
        assert_eq!(flight(&p, 1), f, "{k}");
    }
    // Random parts depend on the seed.
    let noisy = Perturbation {
        obs_noise_pos: 0.02,
        ..Default::default()
    };
    assert_ne!(flight(&noisy, 1), flight(&noisy, 2));
}

fn strip(r: &[ControllerReport]) -> Vec<serde_json::Value> {
    r.iter()
        .map(|c| {
            let mut v = serde_json::to_value(c).unwrap();
            for key in ["solve_ms", "step_ms", "policy_ms"] {
                v.as_object_mut().unwrap().remove(key);
            }
            v
        })
        .collect()
}

#[test]
fn perturbed_evaluation_does_not_depend_on_the_thread_count() {
    let mut cfg = Config::default();
    cfg.simulation.steps = 80;
    cfg.perturbation = Perturbation {
        thrust_scale: 0.9,
        delay: 0.02,
        obs_noise_pos: 0.02,
        obs_noise_att: 0.01,
        wind: 0.5,
        ..Default::default()
    };
    cfg.validate().unwrap();
    let run = |jobs| {
        let controllers = vec![ControllerSpec::Standard, ControllerSpec::Countdown(1.0)];
        let e = Evaluation {
            jobs: Some(jobs),
            ..Evaluation::new(&cfg, controllers, 6, 3)
        };
        strip(&run_evaluation(&cfg, None, &e, None, &Silent).unwrap())
    };
    let one = run(1);
    assert_eq!(one, run(2));
    // The intervals and the tolerance curve are there and consistent.
    for c in &one {
        let rate = c["pass_rate"].as_f64().unwrap();
        let ci = c["pass_rate_ci95"].as_array().unwrap();
        assert!(ci[0].as_f64().unwrap() <= rate && rate <= ci[1].as_f64().unwrap());
        let curve = c["pass_rate_by_tolerance"].as_array().unwrap();
        assert_eq!(curve.len(), 10);
        assert_eq!(curve[9][1].as_f64().unwrap(), rate);
        let rates: Vec<f64> = curve.iter().map(|p| p[1].as_f64().unwrap()).collect();
        assert!(rates.windows(2).all(|w| w[0] <= w[1]), "{rates:?}");
    }
}

#[test]
fn evaluation_starts_never_coincide_with_collection_starts() {
    use highmpc::experiments::collect::episode_seed;
    use highmpc::experiments::eval::evaluation_starts;
    let dist = StartDistribution::default();
    for seed in [0u64, 1, 7, 1_000_003] {
        let eval = evaluation_starts(&dist, seed, 300);
        for s in [0u64, 1, 7, 1_000_003] {
            for e in 0..300 {
                let collect = dist.sample(&mut ChaCha8Rng::seed_from_u64(episode_seed(s, e)));
                assert!(
                    !eval.contains(&collect),
                    "eval seed {seed}, collect seed {s}, episode {e}"
                );
            }
        }
    }
}

#[test]
fn the_sweep_flies_each_controller_with_and_without_the_estimators() {
    use highmpc::experiments::robustness::{run_robustness, RobustnessSweep};
    use highmpc::task::estimation::EstimationSettings;
    // The longer cord breaks the rule at 4 m/s (0 of the starts passed) unless the gate is
    // estimated; the estimated column is a second flight of the same starts.
    let sweep = RobustnessSweep {
        levels: vec![("gate_length_scale".into(), vec![1.0, 1.3], "cord".into())],
        controllers: vec![ControllerSpec::Heuristic(4.0)],
        episodes: 4,
        seed: 7,
        jobs: Some(2),
        estimation: Some(EstimationSettings {
            gate: true,
            ..EstimationSettings::default()
        }),
        ..RobustnessSweep::new(4, 7)
    };
    let out = std::env::temp_dir().join(format!("highmpc-sweep-{}", std::process::id()));
    let results = run_robustness(&Config::default(), &sweep, None, None, &out, &Silent).unwrap();
    let names: Vec<&str> = results[0].reports[1]
        .iter()
        .map(|r| r.name.as_str())
        .collect();
    assert_eq!(names, ["heuristic:4", "heuristic:4 + estimation"]);
    let longer = &results[0].reports[1];
    assert!(
        longer[1].pass_rate > longer[0].pass_rate,
        "{} vs {}",
        longer[1].pass_rate,
        longer[0].pass_rate
    );
    let json = std::fs::read_to_string(out.join("robustness.json")).unwrap();
    assert!(json.contains("\"heuristic:4 + estimation\""));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_paper_loop_of_eval_runs_the_estimators_it_is_given() {
    // `highmpc eval` without --track flies the paper's loop (the gate kept after its
    // crossing); its `[estimation]` reaches the controller: in a longer cord's world (that of
    // tests/estimation.rs), the same start misses without gate estimation and passes with it.
    use highmpc::experiments::eval::fly_episode;
    use highmpc::task::estimation::EstimationSettings;
    use highmpc::task::Case;
    let p = Perturbation {
        gate_length_scale: 1.3,
        obs_noise_gate: 0.01,
        ..Perturbation::default()
    };
    let case = Case::fixed_start();
    let flight = |estimation: EstimationSettings| {
        let cfg = Config {
            perturbation: p,
            estimation,
            ..Config::default()
        };
        let spec = ControllerSpec::Heuristic(4.0);
        let evaluation = Evaluation::new(&cfg, vec![spec], 1, 0);
        let start = (case.quad, vec![case.gate]);
        fly_episode(&cfg, None, spec, &evaluation, None, start, 3).unwrap()
    };
    let without = flight(EstimationSettings::default());
    let with = flight(EstimationSettings {
        gate: true,
        ..EstimationSettings::default()
    });
    let (c0, c1) = (without.crossing().unwrap(), with.crossing().unwrap());
    assert!(!c0.passed, "without estimation it misses: {c0:?}");
    assert!(c1.passed, "with gate estimation it passes: {c1:?}");
}
