//! Tracks of gates through the command line and the library: the search's contract, track
//! files, the evaluation's determinism, and a sliding gate.

use highmpc::config::Config;
use highmpc::experiments::track::{mirrored_start, track_search_at};
use highmpc::solver::{SolverSettings, Start};
use highmpc::task::track::{
    track_reward, Track, TrackGate, TrackMpc, TrackSearchSettings, TrackWeighting,
};
use highmpc::task::{FlightController, GateState, MpcConfig, Perturbation, RewardKind, State};
use std::path::Path;
use std::process::{Command, Stdio};

fn highmpc(args: &[&str], stdin: Option<&str>) -> std::process::Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_highmpc"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    if let Some(text) = stdin {
        use std::io::Write;
        child
            .stdin
            .take()
            .unwrap()
            .write_all(text.as_bytes())
            .unwrap();
    }
    child.wait_with_output().unwrap()
}

fn json(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn search_on_mg2_finds_the_better_maximum_and_reports_each_gate() {
    let v = json(&highmpc(&["search", "--track", "mg2", "--json"], None));
    let times: Vec<f64> = serde_json::from_value(v["traversal_times"].clone()).unwrap();
    assert_eq!(times.len(), 2);
    assert!(times.iter().all(|t| (0.0..=6.0).contains(t)), "{times:?}");
    assert!(
        times[0] < times[1],
        "gate A is met before gate B: {times:?}"
    );
    assert_eq!(v["gates"].as_array().unwrap().len(), 2);
    for (i, g) in v["gates"].as_array().unwrap().iter().enumerate() {
        assert_eq!(g["gate"].as_u64().unwrap(), i as u64);
        assert_eq!(g["t_tra"].as_f64().unwrap(), times[i]);
        assert!(g["yz_error_m"].as_f64().unwrap() >= 0.0);
    }
    let reward = v["reward"].as_f64().unwrap();
    // The reward is the plan's at the chosen times: re-solve cold and score it.
    let track = Track::mg2();
    let mut mpc = TrackMpc::new(&MpcConfig::default(), &track).unwrap();
    let (quad, gates) = mirrored_start(&track);
    let mut solver = mpc.solver(SolverSettings::default()).unwrap();
    let w = TrackWeighting::High {
        traversal_times: &times,
        alpha: mpc.config().alpha,
    };
    let r = mpc
        .solve(&mut solver, &quad, &gates, 0, w, Start::Cold)
        .unwrap();
    assert!(r.status.is_success());
    let again = track_reward(&mpc, solver.states(), &times, RewardKind::Paper);
    assert!((again - reward).abs() < 1e-3, "{again} vs {reward}");

    // Without the weight on the gate planes (the paper's weights alone) the mirrored start has
    // two maxima on one ridge, about -20.3 near (0.92, 1.90) s and -18.3 near (1.30, 2.27) s,
    // and single searches land on either; the multi-start search must find the better.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("mg2-plane0.toml");
    let text = Track {
        plane_weight: Some(0.0),
        ..track
    }
    .to_toml();
    std::fs::write(&file, text).unwrap();
    let v = json(&highmpc(
        &["search", "--track", file.to_str().unwrap(), "--json"],
        None,
    ));
    let reward = v["reward"].as_f64().unwrap();
    assert!(reward > -19.5, "reward {reward}");
}

#[test]
fn track_files_are_printed_checked_and_rejected_with_the_field() {
    let out = highmpc(&["track", "mg2"], None);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        Track::from_toml_str(&text, "printed").unwrap(),
        Track::mg2()
    );
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, text.replacen("length = 2.0", "length = -2.0", 1)).unwrap();
    let out = highmpc(&["track", "--check", bad.to_str().unwrap()], None);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("gate[0].length") && err.contains("-2"),
        "{err}"
    );
    let out = highmpc(&["search", "--track", bad.to_str().unwrap()], None);
    assert_eq!(out.status.code(), Some(2));
    let out = highmpc(&["eval", "--track", "no-such-track"], None);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown track"));
    // A start with the wrong number of gates names the field.
    let case = r#"{"quad": [-1, 0, 2, 1, 0, 0, 0, 0, 0, 0], "gates": [[1.5, 0]]}"#;
    let out = highmpc(&["search", "--track", "mg2", "--case", "-"], Some(case));
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("gates"));
    // A gate state of three numbers, a short quadrotor state: the field and the count.
    for (case, says) in [
        (
            r#"{"quad": [-1, 0, 2, 1, 0, 0, 0, 0, 0, 0], "gates": [[1.5, 0], [0, 0, 1]]}"#,
            "field `gates[1]`: has 3 numbers: expected 2",
        ),
        (
            r#"{"quad": [-1, 0, 2, 1], "gates": [[1.5, 0], [0, 0]]}"#,
            "field `quad`: has 4 numbers: expected 10",
        ),
    ] {
        let out = highmpc(&["search", "--track", "mg2", "--case", "-"], Some(case));
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says) && err.lines().count() == 1, "{err}");
    }
    // Errors in a track file are one line with its position; the name must be a file name.
    std::fs::write(
        &bad,
        text.replacen("\nkind = \"pendulum\"", "\nkind = \"spinning\"", 1),
    )
    .unwrap();
    let out = highmpc(&["track", "--check", bad.to_str().unwrap()], None);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        err.contains("line ") && err.contains("spinning") && err.lines().count() == 1,
        "{err}"
    );
    std::fs::write(&bad, text.replacen("name = \"mg2\"", "name = \"../x\"", 1)).unwrap();
    let out = highmpc(&["track", "--check", bad.to_str().unwrap()], None);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("`name` = \"../x\""));
    std::fs::write(
        &bad,
        text.replacen("plane_weight = 100.0", "plane_weight = -1.0", 1),
    )
    .unwrap();
    let out = highmpc(&["track", "--check", bad.to_str().unwrap()], None);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("plane_weight") && err.contains("-1"), "{err}");
}

#[test]
fn the_configurations_track_table_is_what_track_chooses() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("config.toml");
    // The same solve from --track and from the configuration's [track] (by name, and a
    // track file's contents inline); --track overrides the table.
    let solve = |args: &[&str]| {
        // What was solved (`json` checks the exit), without the timings and the recorded
        // configuration.
        let j = json(&highmpc(args, None));
        [
            "track",
            "start",
            "traversal_times",
            "objective",
            "iterations",
            "x",
            "u",
        ]
        .map(|k| j[k].to_string())
    };
    let by_option = solve(&["solve", "--track", "mg2", "--json"]);
    let mut flagged = vec!["--config", cfg.to_str().unwrap(), "solve", "--json"];
    std::fs::write(&cfg, "[track]\nuse = \"mg2\"\n").unwrap();
    assert!(solve(&flagged) == by_option, "not the --track solve");
    let text = String::from_utf8(highmpc(&["track", "mg2"], None).stdout).unwrap();
    let inline = format!("[track]\n{}", text.replace("[[gate]]", "[[track.gate]]"));
    std::fs::write(&cfg, &inline).unwrap();
    assert!(solve(&flagged) == by_option, "not the --track solve");
    std::fs::write(&cfg, inline.replace("horizon = 75", "horizon = 60")).unwrap();
    assert!(
        solve(&flagged) != by_option,
        "the table's horizon is not used"
    );
    flagged.extend(["--track", "mg2"]);
    assert!(solve(&flagged) == by_option, "not the --track solve");
    // `--track single` is the single gate itself (the configuration's gate by the paper's
    // rules), as without --track, also over a [track] table.
    let single = solve(&["solve", "--json"]);
    assert!(single != by_option);
    assert!(solve(&["solve", "--track", "single", "--json"]) == single);
    let over_table = [
        "--config",
        cfg.to_str().unwrap(),
        "solve",
        "--track",
        "single",
        "--json",
    ];
    assert!(
        solve(&over_table) == single,
        "--track single did not override [track]"
    );
    // A bad table is refused by its key before anything runs.
    std::fs::write(&cfg, "[track]\nuse = \"no-such-track\"\n").unwrap();
    let out = highmpc(&["--config", cfg.to_str().unwrap(), "solve"], None);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("`track.use`"));
    // The map of the table's track, its axes the track's.
    std::fs::write(&cfg, "[track]\nuse = \"mg2\"\n").unwrap();
    let map = dir.path().join("map");
    let out = highmpc(
        &[
            "--config",
            cfg.to_str().unwrap(),
            "difficulty",
            "--episodes",
            "1",
            "--controller",
            "standard",
            "--axis",
            "track.gate[*].length=1.5",
            "--json",
            "--quiet",
            "--out",
            map.to_str().unwrap(),
        ],
        None,
    );
    let j = json(&out);
    assert_eq!(j["track"], "mg2");
    assert_eq!(j["axes"][0]["key"], "track.gate[*].length");
}

#[test]
fn the_track_evaluation_reports_every_gate_and_does_not_depend_on_threads() {
    let run = |jobs: &str| {
        let v = json(&highmpc(
            &[
                "eval",
                "--track",
                "mg2",
                "--episodes",
                "3",
                "--controller",
                "standard",
                "--controller",
                "heuristic",
                "--jobs",
                jobs,
                "--json",
                "--quiet",
            ],
            None,
        ));
        let mut controllers = v["controllers"].clone();
        for c in controllers.as_array_mut().unwrap() {
            for timing in ["solve_ms", "step_ms", "policy_ms"] {
                c.as_object_mut().unwrap().remove(timing);
            }
        }
        controllers
    };
    let one = run("1");
    assert_eq!(one, run("2"));
    let names: Vec<&str> = one
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["standard", "heuristic"]);
    // Without --controller, the tuned rule flies beside them (tuned on starts of its own).
    let defaults = highmpc::experiments::eval::default_controllers(false, true);
    let names: Vec<String> = defaults.iter().map(|c| c.name()).collect();
    assert_eq!(names, ["standard", "heuristic", "heuristic:tuned"]);
    for c in one.as_array().unwrap() {
        let gates = c["gates"].as_array().unwrap();
        assert_eq!(gates.len(), 2);
        let all = c["all_gates_passed"].as_u64().unwrap();
        for g in gates {
            assert!(all <= g["passes"].as_u64().unwrap());
        }
        let by_status: u64 = c["failures_by_status"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(by_status, c["failures"].as_u64().unwrap());
        let ci = c["pass_rate_ci95"].as_array().unwrap();
        let p = c["pass_rate"].as_f64().unwrap();
        assert!(ci[0].as_f64().unwrap() <= p && p <= ci[1].as_f64().unwrap());
    }
}

#[test]
fn a_sliding_gate_is_tracked_and_searched() {
    let track = Track {
        name: "slide".into(),
        horizon: 50,
        goal: [5.0, 0.0, 2.0],
        gates_ahead: 2,
        duration: 3.0,
        alpha: None,
        plane_weight: None,
        gates: vec![TrackGate::Linear {
            center: [2.0, 0.0, 2.0],
            direction: [0.0, 1.0, 0.0],
            speed: 0.8,
            travel: 1.0,
            offset: [-0.5, 0.5],
        }],
    };
    assert!(track.validate().is_ok());
    let start = (
        State::from([-1.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        vec![GateState::new(-0.5, 0.8)],
    );
    let out = track_search_at(
        &Config::default(),
        &track,
        &start,
        &TrackSearchSettings::default(),
    )
    .unwrap();
    assert_eq!(out.traversal_times.len(), 1);
    let g = out.gates[0];
    // The plan meets the sliding gate close to its centre.
    assert!(g.yz_error_m < 0.3, "{g:?}");
    assert!(g.plan_passes, "{g:?}");
}

/// A start whose cold solve fails at the iteration limit (the quadrotor nearly upside down):
/// the loop's first step converges from the righted-hover recovery guess instead of hovering
/// at the safe input (and starting cold again at every later step, as it did).
#[test]
fn an_upside_down_start_recovers_from_the_righted_guess() {
    use highmpc::experiments::track::{track_sim, track_start, track_starts};
    use highmpc::task::track::{TrackDecision, TrackLoop};
    use highmpc::task::upright_hover_guess;
    let cfg = Config::default();
    let track = Track::mg2();
    // Evaluation start 487 of seed 0: q ≈ (0.07, 0.95, 0.28, 0.06), falling at 1 m/s.
    let (quad, gates) = track_starts(&cfg, &track, 0, 488).pop().unwrap();
    // `fly --track mg2 --seed 0 --episode 487` draws the same start.
    assert_eq!(track_start(&cfg, &track, 0, 487), (quad, gates.clone()));
    let decision = TrackDecision::high(&[1.44, 2.2]);
    let mut mpc = TrackMpc::new(&cfg.scenario.mpc, &track).unwrap();
    let mut solver = mpc.solver(cfg.solver.clone()).unwrap();
    mpc.set_problem(&quad, &gates, 0, decision.weighting(mpc.config().alpha));
    let cold = solver.solve(mpc.ocp(), Start::Cold).unwrap();
    assert!(!cold.status.is_success(), "{:?}", cold.status);

    let guess = upright_hover_guess(&quad, mpc.config());
    assert_eq!(guess.len(), mpc.config().horizon + 1);
    assert_eq!(guess[0], quad);
    for x in &guess {
        let q = x.fixed_rows::<4>(3);
        assert!((q.norm() - 1.0).abs() < 1e-12);
        assert_eq!(x.fixed_rows::<3>(0), quad.fixed_rows::<3>(0));
    }
    let last = guess.last().unwrap();
    assert_eq!(last.fixed_rows::<4>(3).as_slice(), &[1.0, 0.0, 0.0, 0.0]);
    assert_eq!(last.fixed_rows::<3>(7).norm(), 0.0);
    // q and −q are one attitude: both right to the identity without passing through zero.
    let mut flipped = quad;
    flipped.fixed_rows_mut::<4>(3).neg_mut();
    assert_eq!(upright_hover_guess(&flipped, mpc.config()), guess);

    let controller = FlightController::new(mpc.clone(), cfg.solver.clone()).unwrap();
    let mut lp = TrackLoop::new(controller, (quad, gates), track_sim(&cfg, &track));
    let command = lp.step(&decision);
    assert!(command.status.is_success(), "{:?}", command.status);
    let stats = *lp.control_stats();
    assert_eq!((stats.recovered_by_guess, stats.failures), (1, 0));
    let mut solver = lp.controller().solver().clone();
    assert_eq!(command.input, solver.inputs()[0]);
    // Its plan is the problem's: the solution the recovery reached is a KKT point.
    let kkt = solver.kkt_residuals(lp.controller().mpc().ocp());
    assert!(kkt.scaled_error <= 1e-6, "{kkt:?}");

    // With 3 iterations a step every solve fails: each step is counted by how it ended.
    use highmpc::solver::SolveStatus;
    use highmpc::task::track::{run_track_episode, StandardPolicy};
    let starved = FlightController::new(
        mpc.clone(),
        SolverSettings::default().with_max_iterations(3),
    )
    .unwrap();
    let sim = highmpc::task::SimConfig {
        steps: 20,
        ..track_sim(&cfg, &track)
    };
    let (quad, gates) = track_starts(&cfg, &track, 0, 488).pop().unwrap();
    let flown = run_track_episode(
        starved,
        &mut StandardPolicy,
        (quad, gates),
        &sim,
        &Perturbation::default(),
        0,
    );
    assert_eq!(flown.statuses.total(), 20);
    assert_eq!(flown.statuses.failures(), flown.failures);
    assert_eq!(
        flown.statuses.get(SolveStatus::MaxIterations),
        flown.failures
    );
    assert!(flown.failures > 0);
}

/// mg2's bumps weigh the quadrotor's distance to each gate plane (`plane_weight`): flying fixed
/// traversal times counted down, the planes are reached within 0.2 s of the decided times.
/// With the paper's weights alone (no weight on `x`) the goal's pull sets when the planes are
/// reached, early or late by up to a second (0.41 s on average here).
#[test]
fn the_plane_weight_makes_the_flown_crossing_times_the_decided_ones() {
    use highmpc::experiments::track::{track_sim, track_starts};
    use highmpc::task::track::{run_track_episode, CountdownPolicy};
    let cfg = Config::default();
    let with = Track::mg2();
    let without = Track {
        plane_weight: None,
        ..with.clone()
    };
    let sim = track_sim(&cfg, &with);
    let (mut late_with, mut late_without): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    for (quad, gates) in track_starts(&cfg, &with, 0, 4) {
        for (track, late) in [(&with, &mut late_with), (&without, &mut late_without)] {
            let controller =
                FlightController::for_track(&cfg.scenario.mpc, track, cfg.solver.clone()).unwrap();
            let decided = [1.3, 2.5];
            let mut policy = CountdownPolicy {
                times: decided.to_vec(),
            };
            let flown = run_track_episode(
                controller,
                &mut policy,
                (quad, gates.clone()),
                &sim,
                &Perturbation::default(),
                0,
            );
            assert_eq!(flown.failures, 0);
            for (c, t) in flown.crossings.iter().zip(decided) {
                late.push(c.map_or(f64::INFINITY, |c| c.time - t));
            }
        }
    }
    assert!(
        late_with.iter().all(|d| d.abs() < 0.2),
        "with the plane weight: {late_with:?}"
    );
    let mean_without =
        late_without.iter().map(|d| d.abs()).sum::<f64>() / late_without.len() as f64;
    assert!(mean_without > 0.25, "without: {late_without:?}");
}

#[test]
fn the_mirror_image_of_a_flight_is_a_flight_and_its_observations_mirror() {
    // What training on mirror images relies on: on mg2 the mirrored start, flown with the
    // same decisions, gives the mirrored flight, and every observation is the original's
    // times MIRROR_SIGNS.
    use highmpc::experiments::track::{track_sim, track_starts};
    use highmpc::learn::track::{track_observation, MIRROR_SIGNS};
    use highmpc::task::track::{mirror_quad, run_track_episode, CountdownPolicy};
    let cfg = Config::default();
    let track = Track::mg2();
    assert!(track.mirror_symmetric(&cfg.scenario.mpc));
    let mut sim = track_sim(&cfg, &track);
    sim.steps = 80;
    for (quad, gates) in track_starts(&cfg, &track, 3, 2) {
        let mirrored_gates: Vec<GateState> = gates
            .iter()
            .zip(&track.gates)
            .map(|(s, g)| g.mirror_state(s).unwrap())
            .collect();
        let fly = |start: (State, Vec<GateState>)| {
            let controller =
                FlightController::for_track(&cfg.scenario.mpc, &track, cfg.solver.clone()).unwrap();
            let mut policy = CountdownPolicy {
                times: vec![1.2, 2.4],
            };
            let nominal = Perturbation::default();
            run_track_episode(controller, &mut policy, start, &sim, &nominal, 0)
        };
        let original = fly((quad, gates.clone()));
        let image = fly((mirror_quad(&quad), mirrored_gates));
        assert_eq!(original.failures + image.failures, 0);
        for (k, (a, b)) in original
            .trajectory
            .iter()
            .zip(&image.trajectory)
            .enumerate()
        {
            assert!(
                (mirror_quad(a) - b).amax() < 1e-8,
                "step {k}: {a:?} mirrored is not {b:?}"
            );
            let o = track_observation(
                &track.gates,
                &original.gate_trajectory[k],
                0,
                2,
                &track.goal,
                a,
            );
            let m = track_observation(
                &track.gates,
                &image.gate_trajectory[k],
                0,
                2,
                &track.goal,
                b,
            );
            for (i, (x, y)) in o.iter().zip(&m).enumerate() {
                // Roll and yaw differences may wrap by 2π together; compare on the circle.
                let d = x * MIRROR_SIGNS[i % 9] - y;
                let d = if i % 9 == 3 || i % 9 == 5 {
                    (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                        - std::f64::consts::PI
                } else {
                    d
                };
                assert!(d.abs() < 1e-8, "step {k}, observation {i}: {x} vs {y}");
            }
        }
    }
    // A track off the plane is not its own mirror image; nor is one with lopsided rate bounds.
    let mut shifted = track.clone();
    shifted.goal[1] = 0.5;
    assert!(!shifted.mirror_symmetric(&cfg.scenario.mpc));
    let mut lopsided = cfg.scenario.mpc.clone();
    lopsided.input_lower[3] = -5.0;
    assert!(!track.mirror_symmetric(&lopsided));
}

#[test]
fn the_track_sweep_flies_evals_starts_and_the_gate_estimator_recovers_a_longer_cord() {
    // `robustness --track` flies the starts and draws of `eval --track` with the same seed (its
    // nominal column is that evaluation), and in a world whose cords are 30 % longer than the
    // MPC predicts the rule misses every start unless the gates are estimated.
    let out = std::env::temp_dir().join(format!("highmpc-track-sweep-{}", std::process::id()));
    let common = [
        "--track",
        "mg2",
        "--controller",
        "heuristic",
        "--episodes",
        "4",
    ];
    let mut args = vec!["robustness", "--out", out.to_str().unwrap(), "--quiet"];
    args.extend(common);
    args.extend(["--sweep", "gate_length_scale=1,1.3", "--estimate", "gate"]);
    let run = highmpc(&args, None);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let sweep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("robustness.json")).unwrap())
            .unwrap();
    assert_eq!(sweep["track"], "mg2");
    assert_eq!(
        sweep["controllers"],
        serde_json::json!(["heuristic", "heuristic + estimation"])
    );
    let levels = sweep["perturbations"][0]["levels"].as_array().unwrap();
    let rate = |level: usize, c: usize| {
        levels[level]["controllers"][c]["pass_rate"]
            .as_f64()
            .unwrap()
    };
    let mut eval_args = vec!["eval", "--json", "--quiet"];
    eval_args.extend(common);
    let eval = json(&highmpc(&eval_args, None));
    let without_times = |v: &serde_json::Value| {
        let mut v = v.clone();
        for timing in ["solve_ms", "step_ms", "policy_ms"] {
            v.as_object_mut().unwrap().remove(timing);
        }
        v
    };
    assert_eq!(
        without_times(&levels[0]["controllers"][0]),
        without_times(&eval["controllers"][0])
    );
    assert_eq!(
        levels[0]["controllers"][0]["gates"]
            .as_array()
            .unwrap()
            .len(),
        2
    );
    assert_eq!(rate(1, 0), 0.0, "the longer cords without estimation");
    assert!(
        rate(1, 1) >= 0.75,
        "with the gate estimator: {}",
        rate(1, 1)
    );
    assert!(out.join("robustness_gate_length_scale.png").exists());
    // A controller of the single gate only is refused before anything is flown.
    let bad = highmpc(
        &[
            "robustness",
            "--out",
            out.join("bad").to_str().unwrap(),
            "--track",
            "mg2",
            "--controller",
            "countdown:1",
        ],
        None,
    );
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("--controller") && err.contains("countdown:1"),
        "{err}"
    );
    assert!(!out.join("bad").exists());
    // So is a perturbation named twice.
    let bad_out = out.join("bad");
    let twice = highmpc(
        &[
            "robustness",
            "--out",
            bad_out.to_str().unwrap(),
            "--controller",
            "standard",
            "--sweep",
            "delay",
            "--sweep",
            "delay=0,0.02",
        ],
        None,
    );
    let err = String::from_utf8_lossy(&twice.stderr);
    assert!(
        !twice.status.success() && err.contains("--sweep delay"),
        "{err}"
    );
    assert!(!bad_out.exists());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_track_collection_is_sharded_chunked_and_resumable() {
    // `collect --track` is the single gate's pipeline: chunks of episodes (one here) with a
    // manifest. The K shards, read as `train --track --data` reads a folder, are the
    // single-machine run's rows in its order (so they train to the same policy); a run
    // interrupted after its first chunk and resumed is the uninterrupted run; a folder of
    // another run is refused and left as it was.
    use highmpc::learn::Dataset;
    let root = std::env::temp_dir().join(format!("highmpc-track-shards-{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    let cfg = root.join("chunks.toml");
    std::fs::write(&cfg, "[collect]\nepisodes_per_chunk = 1\n").unwrap();
    let args = |out: &Path, shard: &str, teacher: &str| -> Vec<String> {
        let cfg = cfg.to_str().unwrap();
        let out = out.to_str().unwrap();
        [
            "--config",
            cfg,
            "collect",
            "--track",
            "mg2",
            "--episodes",
            "3",
            "--teacher",
            teacher,
            "--seed",
            "4",
            "--quiet",
            "--jobs",
            "1",
            "--shard",
            shard,
            "--out",
            out,
        ]
        .map(String::from)
        .to_vec()
    };
    let collect = |dir: &str, shard: &str| {
        let out = root.join(dir);
        let a = args(&out, shard, "gradient");
        let run = highmpc(&a.iter().map(String::as_str).collect::<Vec<_>>(), None);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        out
    };
    let read = |dir: &Path| {
        let d = Dataset::read_dir(dir).unwrap();
        assert_eq!(d.outputs, 2);
        d
    };
    let whole_dir = collect("whole", "0/1");
    let whole = read(&whole_dir);
    let manifest = |dir: &Path, shard: &str| -> serde_json::Value {
        let text = std::fs::read_to_string(dir.join(format!("manifest-seed4-{shard}.json")));
        serde_json::from_str(&text.unwrap()).unwrap()
    };
    let m = manifest(&whole_dir, "shard000of001");
    assert_eq!(
        (&m["track"], &m["episodes_shard"], &m["complete"]),
        (
            &serde_json::json!("mg2"),
            &serde_json::json!(3),
            &serde_json::json!(true)
        )
    );
    assert_eq!(m["samples_shard"], whole.len());
    assert_eq!(m["chunks"].as_array().unwrap().len(), 3);
    assert_eq!(m["data_settings"]["teacher"]["method"], "gradient");
    // The label checks (the first gate's time against a cold restart, and against Algorithm
    // 1's for the gradient teacher) are on a track too; the runs below check no step
    // (`check_every = 0`) and equal this one: the checks leave the data as they are.
    assert!(m["label_check"]["count"].as_u64().unwrap() > 0, "{m}");
    assert!(
        m["teacher_comparison"]["count"].as_u64().unwrap() > 0,
        "{m}"
    );
    std::fs::write(&cfg, "[collect]\nepisodes_per_chunk = 1\ncheck_every = 0\n").unwrap();
    collect("shards", "1/2");
    let shards = collect("shards", "0/2");
    assert!(!whole.is_empty());
    assert_eq!(read(&shards), whole);
    let first =
        Dataset::read_npz(&shards.join("track-mg2-seed4-shard000of002-chunk00000.npz")).unwrap();
    assert!(first.episode.iter().all(|e| *e == 0) && !first.is_empty());
    // Each row's origin: its step, the quadrotor and the two gates ahead (zeros for none).
    let origin = whole
        .origin
        .as_ref()
        .expect("a collection records the origin");
    assert_eq!(
        (origin.quad.len(), origin.gate.len()),
        (10 * whole.len(), 4 * whole.len())
    );
    assert!(origin.step.windows(2).any(|w| w[1] == w[0] + 1));
    for r in 0..whole.len() {
        if whole.gates[r] == 1 {
            assert_eq!(origin.gate[4 * r + 2..4 * r + 4], [0.0, 0.0]);
        }
    }
    // A writer's hidden temporary is not data; a run with a shard missing is refused by name.
    std::fs::write(
        shards.join(".track-mg2-seed4-shard001of002-chunk00000.npz.x.tmp.npz"),
        b"partial",
    )
    .unwrap();
    assert_eq!(read(&shards), whole);
    std::fs::remove_file(shards.join("track-mg2-seed4-shard001of002-chunk00000.npz")).unwrap();
    let err = Dataset::read_dir(&shards).unwrap_err().to_string();
    assert!(
        err.contains("track-mg2-seed4-shard001of002-chunk00000.npz") && err.contains("--shard 1/2"),
        "{err}"
    );

    // Interrupted once its first chunk (and the manifest naming it) is on disk, then resumed.
    let cut = root.join("cut");
    let a = args(&cut, "0/1", "gradient");
    let mut child = Command::new(env!("CARGO_BIN_EXE_highmpc"))
        .args(&a)
        .spawn()
        .unwrap();
    let chunks_done = || {
        std::fs::read_to_string(cut.join("manifest-seed4-shard000of001.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .map_or(0, |m| m["chunks"].as_array().map_or(0, Vec::len))
    };
    while chunks_done() == 0 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let m = manifest(&cut, "shard000of001");
    assert_eq!(
        (
            m["complete"].as_bool(),
            m["chunks"].as_array().unwrap().len()
        ),
        (Some(false), 1)
    );
    collect("cut", "0/1");
    assert_eq!(read(&cut), whole);
    let m = manifest(&cut, "shard000of001");
    assert_eq!(
        (&m["chunks_reused"], &m["complete"]),
        (&serde_json::json!(1), &serde_json::json!(true))
    );
    // The chunks as the whole run's, but for their times and the whole run's checks.
    let timeless = |m: &serde_json::Value| {
        let mut chunks = m["chunks"].clone();
        for c in chunks.as_array_mut().unwrap() {
            for key in ["seconds", "label_checks", "wml_checks"] {
                c.as_object_mut().unwrap().remove(key);
            }
        }
        chunks
    };
    assert_eq!(
        timeless(&m),
        timeless(&manifest(&whole_dir, "shard000of001"))
    );

    // Another teacher's run into this folder is refused, naming the setting; nothing changes.
    let before = std::fs::read(cut.join("manifest-seed4-shard000of001.json")).unwrap();
    let a = args(&cut, "0/1", "wml");
    let run = highmpc(&a.iter().map(String::as_str).collect::<Vec<_>>(), None);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        !run.status.success() && err.contains("data_settings.teacher.method"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(cut.join("manifest-seed4-shard000of001.json")).unwrap(),
        before
    );
    // So is the single gate's (another closed loop), and a bad number of episodes.
    let run = highmpc(
        &[
            "collect",
            "--samples",
            "10",
            "--seed",
            "4",
            "--quiet",
            "--out",
            cut.to_str().unwrap(),
        ],
        None,
    );
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        !run.status.success() && err.contains("data_settings."),
        "{err}"
    );
    let run = highmpc(
        &[
            "collect",
            "--track",
            "mg2",
            "--episodes",
            "2",
            "--out",
            cut.to_str().unwrap(),
        ],
        None,
    );
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        !run.status.success() && err.contains("--episodes 2: expected an integer >= 3"),
        "{err}"
    );
    assert_eq!(read(&cut), whole);
    let _ = std::fs::remove_dir_all(&root);
}
