//! The robustness sweep: each perturbation of the simulated world over a range of levels, every
//! controller from the same starts at every level, pass rates with their 95 % intervals, on the
//! single gate or on a track (its all-gates pass rate). Writes `robustness.json`, one figure per
//! perturbation and a `robustness.md` summary.

use super::error::{create_dir, write_err, ExperimentError};
use super::eval::{run_evaluation, ControllerReport, ControllerSpec, Evaluation};
use super::progress::Progress;
use super::tuning::TuningSettings;
use crate::config::Config;
use crate::io::write_atomic;
use crate::learn::mlp::MlpPolicy;
use crate::plot::{rate_curves, RateCurve};
use crate::task::estimation::EstimationSettings;
use crate::task::track::Track;
use crate::task::Perturbation;
use serde_json::json;
use std::fmt::Write as _;
use std::path::Path;

/// The default levels: nominal first, then four steps to clearly hard.
pub const DEFAULT_LEVELS: [(&str, [f64; 5], &str); 9] = [
    (
        "thrust_scale",
        [1.0, 0.95, 0.9, 0.85, 0.8],
        "plant thrust / commanded",
    ),
    ("drag", [0.0, 0.1, 0.2, 0.35, 0.5], "linear drag [1/s]"),
    (
        "delay",
        [0.0, 0.02, 0.04, 0.06, 0.08],
        "actuation delay [s]",
    ),
    (
        "obs_noise_pos",
        [0.0, 0.01, 0.02, 0.05, 0.1],
        "position noise σ [m]",
    ),
    (
        "obs_noise_vel",
        [0.0, 0.02, 0.05, 0.1, 0.2],
        "velocity noise σ [m/s]",
    ),
    (
        "obs_noise_att",
        [0.0, 0.01, 0.02, 0.05, 0.1],
        "attitude noise σ [rad]",
    ),
    (
        "gate_length_scale",
        [1.0, 1.05, 1.1, 1.2, 1.3],
        "real / predicted cord length",
    ),
    (
        "gate_damping_scale",
        [1.0, 2.0, 4.0, 8.0, 16.0],
        "real / predicted gate damping",
    ),
    ("wind", [0.0, 0.5, 1.0, 2.0, 3.0], "wind [m/s²]"),
];

/// One perturbation to sweep, at its default levels ([`DEFAULT_LEVELS`]) or at given ones:
/// `"delay".parse()`, `"wind=0,1.5,3".parse()`.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepAxis {
    /// The perturbation's key (one of [`DEFAULT_LEVELS`]).
    pub key: String,
    /// Its levels (`None`: the default ones).
    pub levels: Option<Vec<f64>>,
}

impl SweepAxis {
    /// `(key, levels, axis label)` as [`RobustnessSweep::levels`] holds them.
    pub fn levels(&self) -> (String, Vec<f64>, String) {
        let (key, levels, label) = DEFAULT_LEVELS
            .iter()
            .find(|(k, _, _)| *k == self.key)
            .map_or((self.key.as_str(), &[][..], ""), |(k, l, d)| (k, &l[..], d));
        let levels = self.levels.clone().unwrap_or_else(|| levels.to_vec());
        (key.to_string(), levels, label.to_string())
    }
}

impl std::str::FromStr for SweepAxis {
    type Err = String;
    /// `KEY` or `KEY=L1,L2,...`; the key must be one of [`DEFAULT_LEVELS`].
    fn from_str(s: &str) -> Result<Self, String> {
        let (key, levels) = match s.split_once('=') {
            Some((k, l)) => (k.trim(), Some(l)),
            None => (s.trim(), None),
        };
        let keys: Vec<&str> = DEFAULT_LEVELS.iter().map(|(k, _, _)| *k).collect();
        if !keys.contains(&key) {
            return Err(format!(
                "`{key}`: not a perturbation of the sweep; expected one of {}",
                keys.join(", ")
            ));
        }
        let levels = levels
            .map(|l| {
                let v: Result<Vec<f64>, _> =
                    l.split(',').map(|x| x.trim().parse::<f64>()).collect();
                match v {
                    Ok(v) if !v.is_empty() && v.iter().all(|x| x.is_finite()) => Ok(v),
                    _ => Err(format!(
                        "`{s}`: expected KEY=L1,L2,... with finite numbers, e.g. wind=0,1.5,3"
                    )),
                }
            })
            .transpose()?;
        Ok(SweepAxis {
            key: key.to_string(),
            levels,
        })
    }
}

/// What to sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct RobustnessSweep {
    /// Perturbations and their levels (`(key, levels, axis label)`), each key once; a nominal
    /// level is flown once for all of them.
    pub levels: Vec<(String, Vec<f64>, String)>,
    /// The controllers, in report order.
    pub controllers: Vec<ControllerSpec>,
    /// Episodes per controller and level.
    pub episodes: usize,
    /// Seed of the starts and of the perturbations' draws.
    pub seed: u64,
    /// Worker threads (`None`: all cores).
    pub jobs: Option<usize>,
    /// How `heuristic:tuned` is tuned, again at every perturbation and level (in that world):
    /// [`TuningSettings::sweep`] by default, coarser than `eval`'s to keep the sweep's cost.
    pub tuning: TuningSettings,
    /// Also fly every controller with these estimators (its column named
    /// `NAME + estimation`, beside the one without); `None`: without only.
    pub estimation: Option<EstimationSettings>,
}

impl RobustnessSweep {
    /// The short sweep of a reproduction: nominal, the middle and the hardest default level of
    /// each perturbation.
    pub fn short(episodes: usize, seed: u64) -> Self {
        let mut s = Self::new(episodes, seed);
        for (_, levels, _) in s.levels.iter_mut() {
            *levels = vec![levels[0], levels[2], levels[4]];
        }
        s
    }

    /// The default sweep ([`DEFAULT_LEVELS`], `high-mlp`, `standard`, `countdown:1`,
    /// `heuristic:tuned` tuned per world by [`TuningSettings::sweep`]) with `episodes` per
    /// level.
    pub fn new(episodes: usize, seed: u64) -> Self {
        Self {
            levels: DEFAULT_LEVELS
                .iter()
                .map(|(k, l, d)| (k.to_string(), l.to_vec(), d.to_string()))
                .collect(),
            controllers: vec![
                ControllerSpec::HighMlp,
                ControllerSpec::Standard,
                ControllerSpec::Countdown(1.0),
                ControllerSpec::HeuristicTuned,
            ],
            episodes,
            seed,
            jobs: None,
            tuning: TuningSettings::sweep(),
            estimation: None,
        }
    }

    /// Keeps the default controllers that can fly: `high-mlp` only `with_policy`, `countdown:T`
    /// only on the single gate (`on_track` false).
    pub fn default_controllers_for(&mut self, with_policy: bool, on_track: bool) {
        self.controllers.retain(|c| match c {
            ControllerSpec::HighMlp => with_policy,
            ControllerSpec::Countdown(_) => !on_track,
            _ => true,
        });
    }

    /// The report columns: each controller, then (with estimation) each with its estimators.
    pub fn names(&self) -> Vec<String> {
        let plain = self.controllers.iter().map(|c| c.name());
        let estimated = self
            .estimation
            .iter()
            .flat_map(|_| self.controllers.iter().map(estimated_name));
        plain.chain(estimated).collect()
    }
}

/// The column of `spec` flown with the sweep's estimators.
fn estimated_name(spec: &ControllerSpec) -> String {
    format!("{} + estimation", spec.name())
}

/// The table cell of a controller's report: `pass % [lo, hi]`, with the tuned `V` when there
/// is one.
pub fn pass_cell(r: &ControllerReport) -> String {
    let [lo, hi] = r.pass_rate_ci95;
    format!(
        "{:.0} % [{:.0}, {:.0}]{}",
        100.0 * r.pass_rate,
        100.0 * lo,
        100.0 * hi,
        r.tuned_speed
            .map_or(String::new(), |v| format!(" (V = {v})"))
    )
}

/// One perturbation's results: the reports of every controller at every level.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SweepResult {
    /// The perturbation's key.
    pub key: String,
    /// The levels.
    pub levels: Vec<f64>,
    /// The axis label.
    pub label: String,
    /// `reports[level][controller]`.
    pub reports: Vec<Vec<ControllerReport>>,
}

/// Runs the sweep on the single gate (`track` `None`) or on `track`, with `cfg`'s world (its
/// own `[perturbation]` is replaced by each level), and writes `robustness.json`,
/// `robustness_<key>.png/.svg` and `robustness.md` into `out`; `high-mlp` flies `policy`.
pub fn run_robustness(
    cfg: &Config,
    sweep: &RobustnessSweep,
    track: Option<&Track>,
    policy: Option<&MlpPolicy>,
    out: &Path,
    progress: &dyn Progress,
) -> Result<Vec<SweepResult>, ExperimentError> {
    // Every input checked before the output folder is made: a bad sweep leaves nothing behind.
    let evaluation = |c: &Config| Evaluation {
        jobs: sweep.jobs,
        tuning: sweep.tuning.clone(),
        ..Evaluation::new(c, sweep.controllers.clone(), sweep.episodes, sweep.seed)
    };
    evaluation(cfg).validate(cfg, track, policy)?;
    // Every level's world, built and checked once before anything is flown.
    let mut worlds: Vec<Vec<Config>> = Vec::new();
    for (i, (key, levels, _)) in sweep.levels.iter().enumerate() {
        if sweep.levels[..i].iter().any(|(k, _, _)| k == key) {
            return Err(ExperimentError::setting(
                "sweep",
                key,
                "each perturbation once (give all its levels in one KEY=L1,L2,...)",
            ));
        }
        if levels.is_empty() {
            return Err(ExperimentError::setting("sweep", key, "at least one level"));
        }
        let mut row = Vec::new();
        for &level in levels {
            // A bad level is named as the sweep's (`--sweep KEY=LEVEL`), with the range's rule.
            let bad = |e: String| ExperimentError::setting("sweep", format!("{key}={level}"), e);
            let mut c = cfg.clone();
            c.perturbation = Perturbation::default();
            c.perturbation
                .set(key, level)
                .map_err(|e| bad(e.to_string()))?;
            c.validate().map_err(|e| bad(e.to_string()))?;
            row.push(c);
        }
        worlds.push(row);
    }
    create_dir(out)?;
    // Every controller in one world, as the task evaluates it.
    let fly = |c: &Config| -> Result<Vec<ControllerReport>, ExperimentError> {
        run_evaluation(c, track, &evaluation(c), policy, progress)
    };
    let evaluate =
        |c: &Config| -> Result<Vec<ControllerReport>, ExperimentError> {
            let mut reports = fly(c)?;
            if let Some(estimation) = &sweep.estimation {
                let c = Config {
                    estimation: *estimation,
                    ..c.clone()
                };
                let estimated = fly(&c)?;
                reports.extend(estimated.into_iter().zip(&sweep.controllers).map(
                    |(mut r, spec)| {
                        r.name = estimated_name(spec);
                        r
                    },
                ));
            }
            Ok(reports)
        };
    // The nominal world is flown once, for every perturbation whose levels include it.
    let mut nominal: Option<Vec<ControllerReport>> = None;
    let mut results = Vec::new();
    for ((key, levels, label), row) in sweep.levels.iter().zip(&worlds) {
        progress.stage(&format!("robustness: {key} at {levels:?}"));
        let mut reports = Vec::new();
        for c in row {
            reports.push(match (c.perturbation.is_nominal(), &nominal) {
                (true, Some(n)) => n.clone(),
                (true, None) => nominal.insert(evaluate(c)?).clone(),
                (false, _) => evaluate(c)?,
            });
        }
        results.push(SweepResult {
            key: key.clone(),
            levels: levels.clone(),
            label: label.clone(),
            reports,
        });
    }
    for r in &results {
        let curves: Vec<RateCurve> = (sweep.names().into_iter().enumerate())
            .map(|(c, name)| RateCurve {
                name,
                points: r
                    .levels
                    .iter()
                    .zip(&r.reports)
                    .map(|(l, rep)| {
                        let x = &rep[c];
                        let [lo, hi] = x.pass_rate_ci95;
                        (*l, x.pass_rate, lo, hi)
                    })
                    .collect(),
            })
            .collect();
        let title = match track {
            None => format!(
                "Pass rate under {} ({} episodes per level)",
                r.key, sweep.episodes
            ),
            Some(track) => format!(
                "Track {}: all gates passed under {} ({} episodes per level)",
                track.name, r.key, sweep.episodes
            ),
        };
        rate_curves(
            &out.join(format!("robustness_{}", r.key)),
            &title,
            &r.label,
            &curves,
        )?;
    }
    let mut json = json!({
        "episodes_per_level": sweep.episodes,
        "seed": sweep.seed,
        "controllers": sweep.names(),
        "tuning": sweep.tuning,
        "estimation": sweep.estimation,
        "perturbations": results.iter().map(|r| json!({
            "key": r.key,
            "label": r.label,
            "levels": r.levels.iter().zip(&r.reports).map(|(l, reps)| json!({
                "level": l,
                "controllers": reps,
            })).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "config": cfg.to_toml(),
    });
    if let Some(track) = track {
        json["track"] = json!(track.name);
    }
    let path = out.join("robustness.json");
    let text = serde_json::to_string_pretty(&json)?;
    write_atomic(&path, text.as_bytes()).map_err(write_err(&path))?;
    let md = summary_markdown(sweep, track, &results);
    let path = out.join("robustness.md");
    write_atomic(&path, md.as_bytes()).map_err(write_err(&path))?;
    Ok(results)
}

/// The sweep as Markdown: one table per perturbation (pass rate with its interval per
/// controller and level), and where the first controller is not the best. `track`: the track
/// flown (`None`: the single gate).
pub fn summary_markdown(
    sweep: &RobustnessSweep,
    track: Option<&Track>,
    results: &[SweepResult],
) -> String {
    let names = sweep.names();
    let mut md = format!(
        "# Robustness sweep\n\n{} episodes per controller and level, the same starts and the same perturbation draws for every controller (seed {}). Pass rates with Wilson 95 % intervals.\n\n",
        sweep.episodes, sweep.seed
    );
    if let Some(track) = track {
        let _ = writeln!(
            md,
            "Track {}: an episode passes when every gate is passed; every pendulum gate of the track gets the scaled cord and damping, a sliding gate is unchanged.\n",
            track.name
        );
    }
    if sweep.controllers.contains(&ControllerSpec::HeuristicTuned) {
        let _ = writeln!(
            md,
            "heuristic:tuned is tuned again in every world (perturbation and level): {}; the V it chose follows each of its cells.\n",
            sweep.tuning.describe()
        );
    }
    if let Some(e) = &sweep.estimation {
        let _ = writeln!(
            md,
            "The `+ estimation` columns fly the same controllers from the same starts with the estimators on ({}); with delay compensation, each world's delay is the known one.\n",
            e.describe()
        );
    }
    let mut not_better = Vec::new();
    for r in results {
        let _ = writeln!(md, "## {} ({})\n", r.key, r.label);
        let _ = writeln!(md, "| level | {} |", names.join(" | "));
        let _ = writeln!(md, "|---|{}", "---|".repeat(names.len()));
        for (l, reps) in r.levels.iter().zip(&r.reports) {
            let cells: Vec<String> = reps.iter().map(pass_cell).collect();
            let _ = writeln!(md, "| {l} | {} |", cells.join(" | "));
            if let Some((first, rest)) = reps.split_first() {
                for other in rest {
                    if other.pass_rate > first.pass_rate {
                        not_better.push(format!(
                            "{} = {l}: {} {:.0} % vs {} {:.0} %{}",
                            r.key,
                            other.name,
                            100.0 * other.pass_rate,
                            first.name,
                            100.0 * first.pass_rate,
                            if other.pass_rate_ci95[0] > first.pass_rate_ci95[1] {
                                " (the intervals do not overlap)"
                            } else {
                                " (within the intervals)"
                            }
                        ));
                    }
                }
            }
        }
        let _ = writeln!(md, "\n![{}](robustness_{}.png)\n", r.key, r.key);
    }
    let first = names.first().cloned().unwrap_or_default();
    let _ = writeln!(md, "## Where {first} is not the best\n");
    if not_better.is_empty() {
        let _ = writeln!(md, "Nowhere in this sweep.");
    } else {
        for line in not_better {
            let _ = writeln!(md, "- {line}");
        }
    }
    md
}
