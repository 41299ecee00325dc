//! The difficulty map (`highmpc difficulty`) on a tiny grid: every cell flies every controller
//! from the same evaluation starts, the tuned rule is tuned again in each cell's task on starts
//! of its own stream, bad axes are errors naming the key (and leave no output behind), and the
//! results do not depend on the number of threads.
//!
//! The configuration is cheapened for speed (a short episode, a small online search): the
//! properties tested do not depend on it.

use highmpc::config::Config;
use highmpc::experiments::difficulty::{
    map_difficulty, run_difficulty, Axis, AxisValue, DifficultyResult, DifficultySweep,
};
use highmpc::experiments::eval::{
    evaluation_starts, run_evaluation, ControllerSpec, Evaluation, EVALUATION_STREAM,
};
use highmpc::experiments::tuning::{tune, tuning_starts, TuningSettings, TUNING_STREAM};
use highmpc::experiments::{ExperimentError, Silent};
use std::sync::OnceLock;

/// Equal, NaN included (a candidate V that never crossed has a NaN median miss): compared by
/// their Debug text, which writes every float exactly.
fn same<T: std::fmt::Debug>(a: &T, b: &T) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

fn cheap() -> Config {
    let mut cfg = Config::default();
    cfg.simulation.steps = 75;
    cfg.collect.teacher.samples = 2;
    cfg.collect.teacher.max_iterations = 2;
    cfg.validate().unwrap();
    cfg
}

fn sweep(jobs: usize) -> DifficultySweep {
    let mut s = DifficultySweep::new(2, 11);
    s.axes = vec!["scenario.gate.length=1.25".parse().unwrap()];
    s.jobs = Some(jobs);
    s.tuning = TuningSettings {
        grid: vec![2.0, 4.0],
        starts: 2,
        seed: 5,
    };
    s
}

/// The map with one thread, computed once for the tests that read it.
fn map() -> &'static DifficultyResult {
    static MAP: OnceLock<DifficultyResult> = OnceLock::new();
    MAP.get_or_init(|| map_difficulty(&cheap(), &sweep(1), None, None, &Silent).unwrap())
}

#[test]
fn every_cell_flies_every_controller_from_the_same_starts() {
    let r = map();
    let (cfg, s) = (cheap(), sweep(1));
    assert_eq!(
        r.controllers,
        ["high-search", "standard", "heuristic:tuned"]
    );
    assert_eq!(r.axes.len(), 1);
    let axis = &r.axes[0];
    // The configuration's own value joins the axis, in order of x, flown once (the nominal cell).
    let xs: Vec<f64> = axis.points.iter().map(|p| p.x).collect();
    assert_eq!(xs, [1.25, 2.0]);
    assert_eq!(axis.nominal_value, "2.0");
    assert!(axis.points[1].nominal && !axis.points[0].nominal);
    assert!(same(
        &axis.points[1].cell.controllers,
        &r.nominal.controllers
    ));
    for (point, c) in axis.points.iter().zip([
        s.axes[0].apply(&cfg, AxisValue::Number(1.25)).unwrap(),
        cfg.clone(),
    ]) {
        assert_eq!(c.scenario.mpc.pendulum.length, point.x);
        let cell = &point.cell;
        assert_eq!(cell.controllers.len(), 3);
        // Each controller flown alone from the evaluation's starts of this cell's task gives
        // the cell's figures start by start: the cell flew them all from the same starts.
        for (spec, got) in s.controllers.iter().zip(&cell.controllers) {
            let e = Evaluation {
                jobs: Some(1),
                tuning: s.tuning.clone(),
                ..Evaluation::new(&c, vec![*spec], s.episodes, s.seed)
            };
            let alone = run_evaluation(&c, None, &e, None, &Silent).unwrap();
            assert_eq!(got.name, spec.name());
            assert_eq!(got.episodes, s.episodes);
            assert_eq!(
                got.failed_episodes, alone[0].failed_episodes,
                "{}",
                got.name
            );
            assert!(same(&got.miss_m, &alone[0].miss_m), "{}", got.name);
            assert!(same(
                &got.final_goal_distance_m,
                &alone[0].final_goal_distance_m
            ));
            assert_eq!(got.passes, s.episodes - got.failed_episodes.len());
        }
        // The margins over the tuned rule are computed from the same starts.
        let m = cell.margin("high-search").unwrap();
        let (hs, rule) = (
            cell.controller("high-search").unwrap(),
            cell.controller("heuristic:tuned").unwrap(),
        );
        assert!((m.points - 100.0 * (hs.pass_rate - rule.pass_rate)).abs() < 1e-9);
        assert!(m.points_ci95[0] <= m.points && m.points <= m.points_ci95[1]);
        assert_eq!(m.paired.episodes, s.episodes);
        assert!(
            m.paired.only_first_passed + m.paired.only_second_passed
                >= hs.passes.abs_diff(rule.passes)
        );
        assert_eq!(m.decisive, m.disjoint && m.points >= 10.0);
    }
}

#[test]
fn the_tuned_rule_is_tuned_again_in_each_cell_on_starts_of_its_own() {
    let r = map();
    let (cfg, s) = (cheap(), sweep(1));
    assert_eq!(
        (r.tuning_stream, r.evaluation_stream),
        (TUNING_STREAM, EVALUATION_STREAM)
    );
    assert_ne!(TUNING_STREAM, EVALUATION_STREAM);
    let moved = s.axes[0].apply(&cfg, AxisValue::Number(1.25)).unwrap();
    for (c, cell) in [(&moved, &r.axes[0].points[0].cell), (&cfg, &r.nominal)] {
        let tuned = cell.controller("heuristic:tuned").unwrap();
        let tuning = tuned.tuning.as_ref().unwrap();
        // Exactly the tuning of this cell's task, and its V is the one flown.
        assert!(same(tuning, &tune(c, None, &s.tuning, Some(1)).unwrap()));
        assert_eq!(tuned.tuned_speed, Some(tuning.speed));
        assert_eq!(
            (tuning.stream, tuning.seed, tuning.starts),
            (TUNING_STREAM, 5, 2)
        );
        // Its starts are none of the evaluation's, even with the same seed.
        let eval = evaluation_starts(&c.scenario.start, s.seed, s.episodes);
        for seed in [s.tuning.seed, s.seed] {
            for t in tuning_starts(&c.scenario.start, seed, 2) {
                assert!(eval.iter().all(|e| e.0 != t.0 && e.1 != t.1));
            }
        }
    }
    // The two cells' tunings are different tunings (another task: other passes or misses).
    let a = r.axes[0].points[0]
        .cell
        .controller("heuristic:tuned")
        .unwrap();
    let b = r.nominal.controller("heuristic:tuned").unwrap();
    let (ta, tb) = (a.tuning.as_ref().unwrap(), b.tuning.as_ref().unwrap());
    assert!(ta.median_miss_m != tb.median_miss_m || ta.passes != tb.passes);
}

#[test]
fn the_results_do_not_depend_on_the_number_of_threads() {
    let two = map_difficulty(&cheap(), &sweep(2), None, None, &Silent).unwrap();
    let one = map();
    assert!(same(&two.nominal, &one.nominal));
    assert!(same(&two.axes, &one.axes));
    assert_eq!(two.decisive_cells, one.decisive_cells);
}

fn axis_error(cfg: &Config, text: &str) -> (String, String) {
    let r = text
        .parse::<Axis>()
        .and_then(|a| a.apply(cfg, a.values[0]).map(|_| ()));
    match r {
        Err(ExperimentError::Setting {
            field: "axis",
            value,
            expected,
        }) => (value, expected),
        other => panic!("{text}: unexpected {other:?}"),
    }
}

#[test]
fn bad_axes_are_errors_naming_the_key_and_leave_nothing_behind() {
    let cfg = cheap();
    let (v, e) = axis_error(&cfg, "scenario.gate.lenght=1");
    assert_eq!(v, "scenario.gate.lenght");
    assert!(e.contains("length") && e.contains("highmpc config"), "{e}");
    let (v, e) = axis_error(&cfg, "scenario.gate.length=-1");
    assert_eq!(v, "scenario.gate.length=-1");
    assert!(e.contains("> 0"), "{e}");
    let (v, _) = axis_error(&cfg, "scenario.gate.length=fast");
    assert_eq!(v, "scenario.gate.length=fast");
    let (v, e) = axis_error(&cfg, "solver.tolerance=1");
    assert_eq!(v, "solver.tolerance");
    assert!(
        e.contains("scenario.") && e.contains("perturbation."),
        "{e}"
    );
    let (v, e) = axis_error(&cfg, "scenario.input_upper[9]=3");
    assert_eq!(v, "scenario.input_upper[9]");
    assert!(e.contains("0..4"), "{e}");
    let (v, e) = axis_error(&cfg, "scenario.start.theta=1");
    assert_eq!(v, "scenario.start.theta=1");
    assert!(e.contains("±V"), "{e}");
    let (v, _) = axis_error(&cfg, "scenario.gate.length");
    assert_eq!(v, "scenario.gate.length");
    // A value the configuration rejects because of another key names both.
    let (_, e) = axis_error(&cfg, "scenario.input_upper[0]=1");
    assert!(e.contains("scenario.input_lower[0]"), "{e}");

    // The whole map checks every cell before it flies or writes anything.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map");
    let mut s = sweep(1);
    s.axes.push("scenario.gate.mass=1,-2".parse().unwrap());
    match run_difficulty(&cfg, &s, None, &out, &Silent) {
        Err(ExperimentError::Setting { value, .. }) => assert_eq!(value, "scenario.gate.mass=-2"),
        other => panic!("unexpected {other:?}"),
    }
    assert!(!out.exists());
    s.axes.pop();
    s.controllers.push(ControllerSpec::HighMlp);
    assert!(matches!(
        run_difficulty(&cfg, &s, None, &out, &Silent),
        Err(ExperimentError::PolicyRequired { .. })
    ));
    assert!(!out.exists());
}

#[test]
fn axes_set_the_task_or_the_world_and_nothing_else() {
    let cfg = Config::default();
    let a: Axis = "scenario.start.theta=±1.5".parse().unwrap();
    let c = a.apply(&cfg, a.values[0]).unwrap();
    assert_eq!(c.scenario.start.theta, [-1.5, 1.5]);
    assert_eq!(
        Config {
            scenario: cfg.scenario.clone(),
            ..c.clone()
        },
        cfg
    );
    assert_eq!(
        a.nominal(&cfg).unwrap().1,
        Some(cfg.scenario.start.theta[1])
    );
    let a: Axis = "scenario.input_upper[0]=14".parse().unwrap();
    let c = a.apply(&cfg, a.values[0]).unwrap();
    assert_eq!(c.scenario.mpc.input_upper[0], 14.0);
    assert_eq!(
        c.scenario.mpc.input_upper[1],
        cfg.scenario.mpc.input_upper[1]
    );
    // A world key moves the simulated world only: the MPC's model is the configuration's.
    let a: Axis = "perturbation.delay=0.04".parse().unwrap();
    let c = a.apply(&cfg, a.values[0]).unwrap();
    assert_eq!(c.perturbation.delay, 0.04);
    assert_eq!(c.scenario, cfg.scenario);
    // An integer key takes whole numbers.
    let a: Axis = "scenario.horizon=40".parse().unwrap();
    assert_eq!(a.apply(&cfg, a.values[0]).unwrap().scenario.mpc.horizon, 40);
}

#[test]
fn a_map_writes_its_json_table_and_figure() {
    let cfg = cheap();
    let mut s = sweep(1);
    s.controllers = vec![ControllerSpec::Standard, ControllerSpec::HeuristicTuned];
    s.episodes = 1;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map");
    let r = run_difficulty(&cfg, &s, None, &out, &Silent).unwrap();
    for f in [
        "difficulty.json",
        "difficulty.md",
        "difficulty.png",
        "difficulty.svg",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("difficulty.json")).unwrap())
            .unwrap();
    assert_eq!(json["axes"][0]["key"], "scenario.gate.length");
    assert_eq!(json["nominal"]["controllers"][1]["name"], "heuristic:tuned");
    let md = std::fs::read_to_string(out.join("difficulty.md")).unwrap();
    assert!(md.contains("| scenario.gate.length | 1.25 |"), "{md}");
    assert_eq!(
        r.decisive_cells.is_empty(),
        md.contains("No cell shows high-search")
    );
}

/// The default configuration with the `mg2` track as its `[track]`, cheapened.
fn on_mg2() -> Config {
    let mut cfg = cheap();
    cfg.track = highmpc::task::track::Track::builtin("mg2");
    cfg.validate().unwrap();
    cfg
}

#[test]
fn on_a_track_the_axes_move_its_gates() {
    let cfg = on_mg2();
    let track = |c: &Config| c.track.clone().unwrap();
    let length = |g: &highmpc::task::track::TrackGate| g.as_pendulum().unwrap().length;
    let a: Axis = "track.gate[*].length=1.5".parse().unwrap();
    let c = a.apply(&cfg, a.values[0]).unwrap();
    assert!(track(&c).gates.iter().all(|g| length(g) == 1.5));
    assert_eq!(a.nominal(&cfg).unwrap().1, Some(2.0));
    let a: Axis = "track.gate[1].pivot[0]=4".parse().unwrap();
    let c = a.apply(&cfg, a.values[0]).unwrap();
    let (before, after) = (track(&cfg), track(&c));
    assert_eq!(after.gates[0], before.gates[0]);
    assert_eq!(after.gates[1].plane(), 4.0);
    assert_eq!(
        Config {
            track: cfg.track.clone(),
            ..c.clone()
        },
        cfg
    );
    // The gates are the track's: the single gate's keys are refused on a track, the track's
    // without one, and an entry out of range is named.
    let (v, e) = axis_error(&cfg, "scenario.gate.length=1");
    assert!(
        v == "scenario.gate.length" && e.contains("track.gate[I]"),
        "{e}"
    );
    let (v, e) = axis_error(&cheap(), "track.gate[0].length=1");
    assert!(
        v == "track.gate[0].length" && e.contains("scenario."),
        "{e}"
    );
    let (v, e) = axis_error(&cfg, "track.gate[5].length=1");
    assert!(v == "track.gate[5]" && e.contains("0..2"), "{v}: {e}");
    let (v, _) = axis_error(&cfg, "track.gate[1].lenght=1");
    assert_eq!(v, "track.gate[1].lenght", "the entry is named");
    let (v, e) = axis_error(&cfg, "track.gate[*].length=-1");
    assert!(
        v == "track.gate[*].length=-1" && e.contains("> 0"),
        "{v}: {e}"
    );
    // The default axes of a track apply to it.
    let axes = highmpc::experiments::difficulty::default_axes(&cfg);
    let keys: Vec<&str> = axes.iter().map(|a| a.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "track.gate[*].length",
            "track.gate[1].pivot[0]",
            "scenario.input_upper[0]"
        ]
    );
    for a in &axes {
        for v in &a.values {
            a.apply(&cfg, *v).unwrap();
        }
    }
}

#[test]
fn a_track_map_flies_the_track_evaluation_in_every_cell() {
    let cfg = on_mg2();
    let mut s = DifficultySweep::new(3, 4);
    s.axes = vec!["track.gate[*].length=1.5".parse().unwrap()];
    s.controllers = vec![ControllerSpec::Standard, ControllerSpec::HeuristicTuned];
    s.tuning = TuningSettings {
        grid: vec![2.0, 4.0],
        starts: 2,
        seed: 5,
    };
    let r = map_difficulty(&cfg, &s, None, None, &Silent).unwrap();
    assert_eq!(r.track.as_deref(), Some("mg2"));
    // The nominal cell is `eval --track`'s report from the same starts and settings.
    let e = Evaluation {
        search_every: s.search_every,
        tuning: s.tuning.clone(),
        ..Evaluation::new(&cfg, s.controllers.clone(), 3, 4)
    };
    let reports = run_evaluation(&cfg, cfg.track.as_ref(), &e, None, &Silent).unwrap();
    for (cell, report) in r.nominal.controllers.iter().zip(&reports) {
        assert_eq!(cell.passes, report.all_gates_passed);
        assert_eq!(cell.failed_episodes, report.failed_episodes);
        assert_eq!(cell.tuned_speed, report.tuned_speed);
        assert!(same(&cell.miss_m, &report.miss_m));
    }
    assert_eq!(r.nominal.margins.len(), 1);
    assert_eq!(r.axes[0].points.len(), 2, "1.5 and the nominal 2");
    // And an axis's cell is the evaluation of the track it moved to.
    let moved = s.axes[0].apply(&cfg, s.axes[0].values[0]).unwrap();
    let reports = run_evaluation(&moved, moved.track.as_ref(), &e, None, &Silent).unwrap();
    let cell = &r.axes[0].points[0].cell;
    for (c, report) in cell.controllers.iter().zip(&reports) {
        assert_eq!(c.failed_episodes, report.failed_episodes);
        assert_eq!(c.tuned_speed, report.tuned_speed);
    }
    // A scenario key the track replaces (its own horizon) would map nothing: refused.
    let mut bad = s.clone();
    bad.axes = vec!["scenario.horizon=30".parse().unwrap()];
    assert!(matches!(
        map_difficulty(&cfg, &bad, None, None, &Silent),
        Err(ExperimentError::Setting { field: "axis", .. })
    ));
    // countdown:T flies the single gate only: refused before anything is flown.
    s.controllers.push(ControllerSpec::Countdown(1.0));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map");
    assert!(matches!(
        run_difficulty(&cfg, &s, None, &out, &Silent),
        Err(ExperimentError::Setting {
            field: "controller",
            ..
        })
    ));
    assert!(!out.exists());
}
