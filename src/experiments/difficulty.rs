//! The difficulty map: where does the choice of the traversal time matter? A sweep over task
//! parameters — configuration keys under `scenario.` (the task itself: the MPC's model *and*
//! the simulated world change together, unlike [`super::robustness`], which perturbs only the
//! world) or `perturbation.` (the world alone) — one axis at a time around the configuration.
//! In every cell each controller flies the same evaluation starts; `heuristic:tuned` is tuned
//! again in that cell's task on its own tuning starts ([`super::tuning`], a stream disjoint
//! from the evaluation's); `high-mlp`, if flown, is the one policy given (trained on the
//! nominal task, never retrained per cell). Each cell reports pass rates with Wilson
//! intervals, the flight-quality figures of the evaluation report (final distance to the goal,
//! share of inputs at a bound, median miss) and the margin of every controller over the tuned
//! rule with a paired (exact McNemar) test.
//!
//! [`run_difficulty`] returns a [`DifficultyResult`] and writes `difficulty.json` (the result),
//! `difficulty.md` ([`markdown`]) and `difficulty.png/.svg` (the margin of `high-search` over the
//! tuned rule along each axis).

use super::error::{create_dir, write_err, ExperimentError};
use super::eval::{run_evaluation_with, ControllerReport, ControllerSpec, Evaluation};
use super::eval::{Quantiles, EVALUATION_STREAM};
use super::progress::Progress;
use super::stats::{paired_comparisons, PairedComparison};
use super::tuning::{parse_speed_grid, TuningResult, TuningSettings, TUNING_STREAM};
use crate::config::{Config, ConfigError};
use crate::io::write_atomic;
use crate::learn::mlp::MlpPolicy;
use crate::plot::{margin_curves, MarginCurve, MarginPanel};
use crate::task::TeacherSettings;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;
use std::str::FromStr;

/// The margin, in points of pass rate, that counts as "the decision matters" (issue 26): a
/// controller beats the tuned rule in a cell when it passes at least this many points more
/// *and* the two Wilson intervals are disjoint.
pub const DECISIVE_POINTS: f64 = 10.0;

/// The default axes: the gate's cord length (its swing period and speed), the swing amplitude
/// (the range of the start angle θ), the largest collective thrust and the distance to the gate
/// (the pivot's x; the starts stay at x ∈ \[−3, −1\] m). The configuration's own value is added
/// to each axis.
pub const DEFAULT_AXES: [&str; 4] = [
    "scenario.gate.length=1,1.5,3",
    "scenario.start.theta=±0.75,±1.5,±3",
    "scenario.input_upper[0]=12,14,16",
    "scenario.gate.pivot[0]=0.5,1,3",
];

/// One value along an axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum AxisValue {
    /// The key (a number, or one entry `KEY[I]` of an array) set to this value.
    Number(f64),
    /// A `[lo, hi]` range key set to `[−V, V]` (written `±V`).
    Symmetric(f64),
}

impl AxisValue {
    /// The value on the figure's x axis (`V` for `±V`).
    pub fn x(&self) -> f64 {
        match *self {
            AxisValue::Number(v) | AxisValue::Symmetric(v) => v,
        }
    }

    /// As written on the command line (`1.5`, `±2`).
    pub fn label(&self) -> String {
        match self {
            AxisValue::Number(v) => format!("{v}"),
            AxisValue::Symmetric(v) => format!("±{v}"),
        }
    }
}

/// One axis: a configuration key and its values.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// The key, as `highmpc config` names it (`scenario.gate.length`), optionally one entry of
    /// an array (`scenario.input_upper[0]`).
    pub key: String,
    /// The values, in order.
    pub values: Vec<AxisValue>,
}

const AXIS_SYNTAX: &str = "KEY=V1,V2,… with KEY a configuration key of `highmpc config` under \
                           scenario. or perturbation. (KEY[I] for one entry of an array) and each V \
                           a number, or ±V for the range [−V, V] of a [lo, hi] key";

impl FromStr for Axis {
    type Err = ExperimentError;

    /// `KEY=V1,V2,…`; the key is checked against a configuration by [`Axis::apply`].
    fn from_str(s: &str) -> Result<Self, ExperimentError> {
        let Some((key, values)) = s.split_once('=') else {
            return Err(ExperimentError::setting("axis", s, AXIS_SYNTAX));
        };
        let key = key.trim();
        if key.is_empty() || values.trim().is_empty() {
            return Err(ExperimentError::setting("axis", s, AXIS_SYNTAX));
        }
        let values = values
            .split(',')
            .map(|v| parse_value(v.trim()).ok_or(v.trim()))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|v| {
                ExperimentError::setting(
                    "axis",
                    format!("{key}={v}"),
                    "a finite number, or ±V (V >= 0) for the range [−V, V] of a [lo, hi] key",
                )
            })?;
        Ok(Axis {
            key: key.to_string(),
            values,
        })
    }
}

fn parse_value(v: &str) -> Option<AxisValue> {
    let symmetric = v.strip_prefix('±').or_else(|| v.strip_prefix("+-"));
    match symmetric {
        Some(x) => match x.trim().parse::<f64>() {
            Ok(x) if x.is_finite() && x >= 0.0 => Some(AxisValue::Symmetric(x)),
            _ => None,
        },
        None => match v.parse::<f64>() {
            Ok(x) if x.is_finite() => Some(AxisValue::Number(x)),
            _ => None,
        },
    }
}

/// The key's path and entry index: `a.b[2]` → (`a.b`, `Some(2)`).
fn split_index(key: &str) -> Result<(&str, Option<usize>), ExperimentError> {
    let Some(open) = key.find('[') else {
        return Ok((key, None));
    };
    let index = key[open + 1..]
        .strip_suffix(']')
        .and_then(|i| i.trim().parse::<usize>().ok());
    match index {
        Some(i) => Ok((&key[..open], Some(i))),
        None => Err(ExperimentError::setting(
            "axis",
            key,
            "KEY or KEY[I] with I an entry index (0-based)",
        )),
    }
}

impl Axis {
    /// `cfg` with the axis's key set to `value`, validated as a configuration file would be.
    /// Errors (setting `axis`) name the key and the value: an unknown key (with the keys of the
    /// table where it was looked for), a key that is not a number, an index out of range, or a
    /// value the configuration rejects (with what it allows).
    pub fn apply(&self, cfg: &Config, value: AxisValue) -> Result<Config, ExperimentError> {
        let (path, index) = split_index(&self.key)?;
        let bad = |expected: String| {
            ExperimentError::setting("axis", format!("{}={}", self.key, value.label()), expected)
        };
        if !(path.starts_with("scenario.") || path.starts_with("perturbation.")) {
            return Err(ExperimentError::setting(
                "axis",
                &self.key,
                "a task key under scenario. (the MPC's model and the world) or a world key \
                 under perturbation. (see `highmpc config`)",
            ));
        }
        let mut table = toml::Table::try_from(cfg).map_err(|e| bad(e.to_string()))?;
        let slot = lookup(&mut table, path).map_err(|known| unknown_key(&self.key, known))?;
        let slot = match (index, slot) {
            (None, s) => s,
            (Some(i), toml::Value::Array(a)) => {
                let n = a.len();
                a.get_mut(i).ok_or_else(|| {
                    ExperimentError::setting(
                        "axis",
                        &self.key,
                        format!("an entry index in 0..{n} (`{path}` has {n} entries)"),
                    )
                })?
            }
            (Some(_), _) => {
                return Err(ExperimentError::setting(
                    "axis",
                    &self.key,
                    format!("`{path}` is not an array: the key without [I]"),
                ))
            }
        };
        set(slot, value).map_err(|e| bad(format!("{e} (`{}`)", self.key)))?;
        let text = toml::to_string(&table).map_err(|e| bad(e.to_string()))?;
        Config::from_toml_str(&text).map_err(|e| match e {
            ConfigError::Invalid(p) if p.path.starts_with(path) => bad(format!(
                "{}{}",
                p.expected,
                p.bound
                    .map_or(String::new(), |b| format!(" {} = {}", b.0, b.1))
            )),
            other => bad(format!("a value the configuration accepts ({other})")),
        })
    }

    /// The configuration's own value of the key (TOML text) and its x on the figure (the
    /// number; `hi` of a `[−hi, hi]` range), if it has one.
    pub fn nominal(&self, cfg: &Config) -> Result<(String, Option<f64>), ExperimentError> {
        let (path, index) = split_index(&self.key)?;
        let mut table = toml::Table::try_from(cfg)
            .map_err(|e| ExperimentError::setting("axis", &self.key, e.to_string()))?;
        let slot = lookup(&mut table, path).map_err(|known| unknown_key(&self.key, known))?;
        let slot = match (index, slot) {
            (Some(i), toml::Value::Array(a)) => a.get(i).cloned(),
            (None, s) => Some(s.clone()),
            _ => None,
        };
        let number = |v: &toml::Value| v.as_float().or(v.as_integer().map(|i| i as f64));
        Ok(match slot {
            Some(toml::Value::Array(a)) if a.len() == 2 => {
                let (lo, hi) = (number(&a[0]), number(&a[1]));
                let x = match (lo, hi) {
                    (Some(lo), Some(hi)) if lo == -hi => Some(hi),
                    _ => None,
                };
                (toml::Value::Array(a).to_string(), x)
            }
            Some(v) => (v.to_string(), number(&v)),
            None => (String::new(), None),
        })
    }
}

fn unknown_key(key: &str, known: String) -> ExperimentError {
    ExperimentError::setting(
        "axis",
        key,
        format!("a configuration key of `highmpc config` ({known})"),
    )
}

/// The value at a dotted path, or a description of the keys where the path stopped.
fn lookup<'a>(table: &'a mut toml::Table, path: &str) -> Result<&'a mut toml::Value, String> {
    let mut parts = path.split('.').peekable();
    let mut at = table;
    let mut walked = Vec::new();
    while let Some(part) = parts.next() {
        let here = if walked.is_empty() {
            "the file".to_string()
        } else {
            format!("[{}]", walked.join("."))
        };
        let known = |t: &toml::Table| {
            let keys: Vec<&str> = t.keys().map(String::as_str).collect();
            format!("no `{part}` in {here}, which has {}", keys.join(", "))
        };
        if !at.contains_key(part) {
            return Err(known(at));
        }
        let value = at.get_mut(part).expect("checked");
        walked.push(part);
        if parts.peek().is_none() {
            return Ok(value);
        }
        match value {
            toml::Value::Table(t) => at = t,
            _ => return Err(format!("`{}` is a value, not a table", walked.join("."))),
        }
    }
    Err("an empty key".into())
}

/// Sets a numeric slot (or a `[lo, hi]` pair for `±V`); the error says what the slot takes.
fn set(slot: &mut toml::Value, value: AxisValue) -> Result<(), String> {
    use toml::Value as V;
    let is_number = |v: &V| matches!(v, V::Float(_) | V::Integer(_));
    match (value, &*slot) {
        (AxisValue::Number(x), V::Float(_)) => *slot = V::Float(x),
        (AxisValue::Number(x), V::Integer(_)) => {
            if x.fract() != 0.0 || x.abs() > 2f64.powi(53) {
                return Err("an integer".into());
            }
            *slot = V::Integer(x as i64);
        }
        (AxisValue::Symmetric(x), V::Array(a)) if a.len() == 2 && a.iter().all(is_number) => {
            *slot = V::Array(vec![V::Float(-x), V::Float(x)]);
        }
        (AxisValue::Number(_), V::Array(a)) if a.len() == 2 && a.iter().all(is_number) => {
            return Err("±V for the range [−V, V], or KEY[I] for one end".into())
        }
        (AxisValue::Number(_), V::Array(a)) => {
            return Err(format!("KEY[I] for one of its {} entries", a.len()))
        }
        (AxisValue::Symmetric(_), _) => return Err("a number: ±V is for a [lo, hi] key".into()),
        (_, other) => {
            return Err(format!(
                "a key with a number value, not {}",
                other.type_str()
            ))
        }
    }
    Ok(())
}

/// What to map.
#[derive(Clone, Debug, PartialEq)]
pub struct DifficultySweep {
    /// The axes, each swept alone around the configuration.
    pub axes: Vec<Axis>,
    /// The controllers, in report order (the same starts for all in a cell).
    pub controllers: Vec<ControllerSpec>,
    /// Evaluation starts per cell (seed `seed`, [`EVALUATION_STREAM`]).
    pub episodes: usize,
    /// Seed of the evaluation starts and of the perturbation draws.
    pub seed: u64,
    /// Worker threads (`None`: all cores); the results do not depend on it.
    pub jobs: Option<usize>,
    /// How `heuristic:tuned` is tuned, again in every cell's task, on starts of
    /// [`TUNING_STREAM`] ([`TuningSettings::sweep`] by default).
    pub tuning: TuningSettings,
    /// Where the `high-mlp` policy came from (reported; e.g. its file).
    pub policy_label: Option<String>,
}

impl DifficultySweep {
    /// [`DEFAULT_AXES`], `high-search`, `standard` and `heuristic:tuned` (with
    /// [`TuningSettings::sweep`]), `episodes` starts per cell from `seed`, all cores.
    pub fn new(episodes: usize, seed: u64) -> Self {
        Self {
            axes: DEFAULT_AXES
                .iter()
                .map(|a| a.parse().expect("the default axes parse"))
                .collect(),
            controllers: default_controllers(false),
            episodes,
            seed,
            jobs: None,
            tuning: TuningSettings::sweep(),
            policy_label: None,
        }
    }
}

/// The sweep's options as text (the command line's), the rest as [`DifficultySweep::new`]:
/// `axes` as `KEY=V1,V2,…` (none: [`DEFAULT_AXES`]), `controllers` by name (none:
/// [`default_controllers`]`(with_policy)`), the tuned rule's `grid` as `MIN:MAX:STEP` and its
/// tuning starts per candidate. Errors name the setting (`axis`, `controller`, `tuning.grid`).
pub struct SweepText<'a> {
    /// The axes.
    pub axes: &'a [String],
    /// The controllers.
    pub controllers: &'a [String],
    /// Whether a policy is given (then `high-mlp` is a default controller).
    pub with_policy: bool,
    /// The tuned rule's candidate speeds, `MIN:MAX:STEP` in m/s.
    pub grid: &'a str,
    /// The tuned rule's tuning starts per candidate.
    pub tuning_starts: usize,
}

impl SweepText<'_> {
    /// The sweep, with `episodes` starts per cell of `seed`.
    pub fn sweep(&self, episodes: usize, seed: u64) -> Result<DifficultySweep, ExperimentError> {
        let mut sweep = DifficultySweep::new(episodes, seed);
        if !self.axes.is_empty() {
            sweep.axes = self
                .axes
                .iter()
                .map(|a| a.parse())
                .collect::<Result<_, _>>()?;
        }
        sweep.controllers = if self.controllers.is_empty() {
            default_controllers(self.with_policy)
        } else {
            let parse = |c: &String| {
                c.parse::<ControllerSpec>().map_err(|e| {
                    let expected = e.expected.strip_prefix("expected ").unwrap_or(e.expected);
                    ExperimentError::setting("controller", e.input, expected)
                })
            };
            self.controllers
                .iter()
                .map(parse)
                .collect::<Result<_, _>>()?
        };
        sweep.tuning = TuningSettings {
            grid: parse_speed_grid(self.grid)?,
            starts: self.tuning_starts,
            ..TuningSettings::sweep()
        };
        Ok(sweep)
    }
}

/// The map's controllers: `high-search`, `standard`, `heuristic:tuned` and, with a policy,
/// `high-mlp`.
pub fn default_controllers(with_policy: bool) -> Vec<ControllerSpec> {
    let mut c = vec![
        ControllerSpec::HighSearch,
        ControllerSpec::Standard,
        ControllerSpec::HeuristicTuned,
    ];
    if with_policy {
        c.push(ControllerSpec::HighMlp);
    }
    c
}

/// One controller in one cell: its pass rate and the flight-quality figures of its report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ControllerCell {
    /// Controller name.
    pub name: String,
    /// Starts flown.
    pub episodes: usize,
    /// Starts passed.
    pub passes: usize,
    /// `passes / episodes`.
    pub pass_rate: f64,
    /// Wilson 95 % interval of the pass rate.
    pub pass_rate_ci95: [f64; 2],
    /// Final distance to the goal hover position \[m\].
    pub final_goal_distance_m: Quantiles,
    /// Share of the applied input components at a bound.
    pub at_bounds_fraction: f64,
    /// Distance from the gate centre at the crossing \[m\] (the starts that crossed).
    pub miss_m: Quantiles,
    /// Starts that never crossed the gate plane.
    pub no_crossing: usize,
    /// The starts missed, by index among the cell's evaluation starts.
    pub failed_episodes: Vec<usize>,
    /// `heuristic:tuned` only: the `V` \[m/s\] tuned in this cell.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tuned_speed: Option<f64>,
    /// `heuristic:tuned` only: the tuning in this cell.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tuning: Option<TuningResult>,
}

impl ControllerCell {
    fn of(r: ControllerReport) -> Self {
        Self {
            passes: r.episodes - r.failed_episodes.len(),
            name: r.name,
            episodes: r.episodes,
            pass_rate: r.pass_rate,
            pass_rate_ci95: r.pass_rate_ci95,
            final_goal_distance_m: r.final_goal_distance_m,
            at_bounds_fraction: r.at_bounds_fraction,
            miss_m: r.miss_m,
            no_crossing: r.no_crossing,
            failed_episodes: r.failed_episodes,
            tuned_speed: r.tuned_speed,
            tuning: r.tuning,
        }
    }
}

/// A controller's margin over the tuned rule in one cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Margin {
    /// The controller.
    pub controller: String,
    /// The rule it is compared with (`heuristic:tuned`).
    pub over: String,
    /// `100 · (pass rate − the rule's)` \[points\].
    pub points: f64,
    /// Newcombe's hybrid score interval of the difference (from the two Wilson intervals, as if
    /// unpaired: conservative for paired starts) \[points\].
    pub points_ci95: [f64; 2],
    /// The controller's Wilson interval lies wholly above the rule's.
    pub disjoint: bool,
    /// `points >= DECISIVE_POINTS` and `disjoint`.
    pub decisive: bool,
    /// Start by start: who passed alone, and the exact McNemar p.
    pub paired: PairedComparison,
}

/// One task: every controller on the same starts, and the margins over the tuned rule.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Cell {
    /// The task, e.g. `scenario.gate.length=1` or `nominal`.
    pub label: String,
    /// Per controller, in the sweep's order.
    pub controllers: Vec<ControllerCell>,
    /// Every other controller against `heuristic:tuned` (empty without it).
    pub margins: Vec<Margin>,
}

impl Cell {
    /// The controller named `name`.
    pub fn controller(&self, name: &str) -> Option<&ControllerCell> {
        self.controllers.iter().find(|c| c.name == name)
    }

    /// The margin of `name` over the tuned rule.
    pub fn margin(&self, name: &str) -> Option<&Margin> {
        self.margins.iter().find(|m| m.controller == name)
    }
}

/// One value of an axis and its cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AxisPoint {
    /// The value as written (`1.5`, `±2`; the configuration's own as TOML).
    pub value: String,
    /// Its position on the figure's x axis.
    pub x: f64,
    /// The configuration's own value (the nominal cell, flown once).
    pub nominal: bool,
    /// The results.
    pub cell: Cell,
}

/// One axis's curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AxisResult {
    /// The key.
    pub key: String,
    /// The configuration's own value of it (TOML).
    pub nominal_value: String,
    /// By increasing x, the nominal one included.
    pub points: Vec<AxisPoint>,
}

/// The whole map.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DifficultyResult {
    /// Evaluation starts per cell.
    pub episodes: usize,
    /// Their seed (and the perturbation draws').
    pub seed: u64,
    /// Their ChaCha stream ([`EVALUATION_STREAM`]).
    pub evaluation_stream: u64,
    /// The controllers, in order.
    pub controllers: Vec<String>,
    /// The tuned rule's tuning, redone in every cell (its starts: [`TUNING_STREAM`]).
    pub tuning: TuningSettings,
    /// The tuning starts' ChaCha stream.
    pub tuning_stream: u64,
    /// `high-search`'s online Algorithm 1 (the configuration's `[collect.teacher]`, as `eval`
    /// flies it).
    pub high_search: TeacherSettings,
    /// `high-mlp`'s policy, if flown: trained on the nominal task, the same in every cell.
    pub high_mlp: Option<String>,
    /// The margin that counts ([`DECISIVE_POINTS`]).
    pub decisive_points: f64,
    /// The cells where `high-search` beats the tuned rule decisively (labels).
    pub decisive_cells: Vec<String>,
    /// The configuration's own task.
    pub nominal: Cell,
    /// Each axis.
    pub axes: Vec<AxisResult>,
    /// Wall time of the whole map \[s\] (the only figure that depends on the machine).
    pub wall_time_s: f64,
    /// The effective configuration (TOML) the axes moved from.
    pub config: String,
}

impl DifficultyResult {
    /// One line: the axes, the starts per cell and how many cells show `high-search` beating
    /// the tuned rule decisively.
    pub fn summary(&self) -> String {
        format!(
            "{} axes, {} starts per cell, {} cell(s) where high-search beats the tuned rule by \
             >= {} points with disjoint intervals",
            self.axes.len(),
            self.episodes,
            self.decisive_cells.len(),
            self.decisive_points
        )
    }
}

/// Checks the sweep, flies every cell (nominal first, then each axis's values), and writes
/// `difficulty.json`, `difficulty.md` and `difficulty.png/.svg` into `out`. Every input is
/// checked before `out` is created: a bad sweep leaves nothing behind.
pub fn run_difficulty(
    cfg: &Config,
    sweep: &DifficultySweep,
    policy: Option<&MlpPolicy>,
    out: &Path,
    progress: &dyn Progress,
) -> Result<DifficultyResult, ExperimentError> {
    let result = map_difficulty(cfg, sweep, policy, Some(out), progress)?;
    Ok(result)
}

/// [`run_difficulty`] without writing anything when `out` is `None`.
pub fn map_difficulty(
    cfg: &Config,
    sweep: &DifficultySweep,
    policy: Option<&MlpPolicy>,
    out: Option<&Path>,
    progress: &dyn Progress,
) -> Result<DifficultyResult, ExperimentError> {
    let started = std::time::Instant::now();
    if sweep.episodes == 0 {
        return Err(ExperimentError::setting("episodes", 0, "an integer >= 1"));
    }
    if sweep.jobs == Some(0) {
        return Err(ExperimentError::setting("jobs", 0, "an integer >= 1"));
    }
    if sweep.controllers.is_empty() {
        return Err(ExperimentError::setting(
            "controller",
            "none",
            "at least one controller",
        ));
    }
    if sweep.controllers.contains(&ControllerSpec::HeuristicTuned) {
        sweep.tuning.validate()?;
    }
    if sweep.controllers.contains(&ControllerSpec::HighMlp) && policy.is_none() {
        return Err(ExperimentError::PolicyRequired {
            controller: ControllerSpec::HighMlp.name(),
        });
    }
    cfg.validate()
        .map_err(|e| ExperimentError::setting("config", e, "a valid configuration"))?;
    // Every cell's configuration, before anything is flown.
    let mut plan = Vec::new();
    for axis in &sweep.axes {
        let (nominal_value, nominal_x) = axis.nominal(cfg)?;
        let mut points = Vec::new();
        for &v in &axis.values {
            let c = axis.apply(cfg, v)?;
            for spec in &sweep.controllers {
                spec.validate(c.scenario.mpc.max_traversal_time())?;
            }
            points.push((v.label(), v.x(), c));
        }
        if let Some(x) = nominal_x {
            if !points.iter().any(|(_, _, c)| c == cfg) {
                points.push((nominal_value.clone(), x, cfg.clone()));
            }
        }
        points.sort_by(|a, b| a.1.total_cmp(&b.1));
        plan.push((axis.key.clone(), nominal_value, points));
    }
    for spec in &sweep.controllers {
        spec.validate(cfg.scenario.mpc.max_traversal_time())?;
    }
    if let Some(out) = out {
        create_dir(out)?;
    }
    let flown = plan
        .iter()
        .map(|(_, _, p)| p.iter().filter(|(_, _, c)| c != cfg).count())
        .sum::<usize>()
        + 1;
    let mut done = 0;
    let mut evaluate = |label: &str, c: &Config| -> Result<Cell, ExperimentError> {
        done += 1;
        progress.stage(&format!("[{done}/{flown}] difficulty: {label}"));
        let e = Evaluation {
            controllers: sweep.controllers.clone(),
            episodes: sweep.episodes,
            seed: sweep.seed,
            jobs: sweep.jobs,
        };
        let reports = run_evaluation_with(c, &e, &sweep.tuning, policy, progress)?;
        Ok(cell_of(label, reports))
    };
    let nominal = evaluate("nominal", cfg)?;
    let mut axes = Vec::new();
    for (key, nominal_value, points) in plan {
        let mut out_points = Vec::new();
        for (value, x, c) in points {
            let is_nominal = c == *cfg;
            let cell = if is_nominal {
                Cell {
                    label: format!("{key}={value} (nominal)"),
                    ..nominal.clone()
                }
            } else {
                evaluate(&format!("{key}={value}"), &c)?
            };
            out_points.push(AxisPoint {
                value,
                x,
                nominal: is_nominal,
                cell,
            });
        }
        axes.push(AxisResult {
            key,
            nominal_value,
            points: out_points,
        });
    }
    let high_search = ControllerSpec::HighSearch.name();
    let decisive_cells = std::iter::once(&nominal)
        .chain(axes.iter().flat_map(|a| a.points.iter().map(|p| &p.cell)))
        .filter(|c| c.margin(&high_search).is_some_and(|m| m.decisive))
        .map(|c| c.label.clone())
        .collect();
    let result = DifficultyResult {
        episodes: sweep.episodes,
        seed: sweep.seed,
        evaluation_stream: EVALUATION_STREAM,
        controllers: sweep.controllers.iter().map(|c| c.name()).collect(),
        tuning: sweep.tuning.clone(),
        tuning_stream: TUNING_STREAM,
        high_search: cfg.teacher_settings(),
        high_mlp: sweep
            .controllers
            .contains(&ControllerSpec::HighMlp)
            .then(|| {
                format!(
                    "{}: trained on the nominal task, the same policy in every cell",
                    sweep.policy_label.as_deref().unwrap_or("the given policy")
                )
            }),
        decisive_points: DECISIVE_POINTS,
        decisive_cells,
        nominal,
        axes,
        wall_time_s: started.elapsed().as_secs_f64(),
        config: cfg.to_toml(),
    };
    if let Some(out) = out {
        write_outputs(&result, out)?;
    }
    Ok(result)
}

/// A cell from its evaluation's reports (in the sweep's order).
fn cell_of(label: &str, reports: Vec<ControllerReport>) -> Cell {
    let controllers: Vec<ControllerCell> = reports.into_iter().map(ControllerCell::of).collect();
    let rule_name = ControllerSpec::HeuristicTuned.name();
    let margins = match controllers.iter().find(|c| c.name == rule_name) {
        Some(rule) => controllers
            .iter()
            .filter(|c| c.name != rule_name)
            .map(|c| margin(c, rule))
            .collect(),
        None => Vec::new(),
    };
    Cell {
        label: label.to_string(),
        controllers,
        margins,
    }
}

fn margin(c: &ControllerCell, rule: &ControllerCell) -> Margin {
    let (p1, [l1, u1]) = (c.pass_rate, c.pass_rate_ci95);
    let (p2, [l2, u2]) = (rule.pass_rate, rule.pass_rate_ci95);
    let d = p1 - p2;
    let lo = d - ((p1 - l1).powi(2) + (u2 - p2).powi(2)).sqrt();
    let hi = d + ((u1 - p1).powi(2) + (p2 - l2).powi(2)).sqrt();
    let points = 100.0 * d;
    let disjoint = l1 > u2;
    let paired = paired_comparisons(
        [
            (c.name.as_str(), c.failed_episodes.as_slice()),
            (rule.name.as_str(), rule.failed_episodes.as_slice()),
        ],
        c.episodes,
    )
    .remove(0);
    Margin {
        controller: c.name.clone(),
        over: rule.name.clone(),
        points,
        points_ci95: [100.0 * lo, 100.0 * hi],
        disjoint,
        decisive: disjoint && points >= DECISIVE_POINTS,
        paired,
    }
}

fn write_outputs(result: &DifficultyResult, out: &Path) -> Result<(), ExperimentError> {
    let text = serde_json::to_string_pretty(result)?;
    let path = out.join("difficulty.json");
    write_atomic(&path, text.as_bytes()).map_err(write_err(&path))?;
    let path = out.join("difficulty.md");
    write_atomic(&path, markdown(result).as_bytes()).map_err(write_err(&path))?;
    let panels: Vec<MarginPanel> = result
        .axes
        .iter()
        .map(|a| MarginPanel {
            title: a.key.clone(),
            curves: result
                .nominal
                .margins
                .iter()
                .map(|m| MarginCurve {
                    name: format!("{} − {}", m.controller, m.over),
                    points: a
                        .points
                        .iter()
                        .filter_map(|p| {
                            let m = p.cell.margin(&m.controller)?;
                            Some((p.x, m.points, m.points_ci95[0], m.points_ci95[1]))
                        })
                        .collect(),
                })
                .filter(|c| c.name.starts_with("high-"))
                .collect(),
        })
        .collect();
    let title = format!(
        "Margin over heuristic:tuned (pass-rate points, {} starts per cell, seed {})",
        result.episodes, result.seed
    );
    margin_curves(&out.join("difficulty"), &title, DECISIVE_POINTS, &panels)?;
    Ok(())
}

fn rate(c: &ControllerCell) -> String {
    format!(
        "{:.0} % [{:.0}, {:.0}]{}",
        100.0 * c.pass_rate,
        100.0 * c.pass_rate_ci95[0],
        100.0 * c.pass_rate_ci95[1],
        c.tuned_speed
            .map_or(String::new(), |v| format!(" (V = {v})"))
    )
}

/// The map as Markdown: a table of pass rates and margins per cell, a table of the flight
/// figures, and the cells where `high-search` beats the tuned rule decisively (or that none
/// does).
pub fn markdown(r: &DifficultyResult) -> String {
    let mut md = format!(
        "# Difficulty map\n\n{} evaluation starts per cell (seed {}, ChaCha stream {}), the same for every controller in a cell; pass rates with Wilson 95 % intervals. heuristic:tuned is tuned again in every cell's task: {}. high-search: Algorithm 1 online at every step ({} samples, at most {} iterations, warm-started: the configuration's `[collect.teacher]`).{}\n\n",
        r.episodes,
        r.seed,
        r.evaluation_stream,
        r.tuning.describe(),
        r.high_search.samples,
        r.high_search.max_iterations,
        r.high_mlp
            .as_ref()
            .map_or(String::new(), |p| format!(" high-mlp: {p}."))
    );
    let cells: Vec<(&str, &str, &Cell)> = std::iter::once(("nominal", "", &r.nominal))
        .chain(r.axes.iter().flat_map(|a| {
            a.points
                .iter()
                .filter(|p| !p.nominal)
                .map(move |p| (a.key.as_str(), p.value.as_str(), &p.cell))
        }))
        .collect();
    let margins: Vec<String> = r
        .nominal
        .margins
        .iter()
        .map(|m| m.controller.clone())
        .filter(|n| n.starts_with("high-"))
        .collect();
    let _ = write!(md, "| axis | value | {} |", r.controllers.join(" | "));
    for m in &margins {
        let _ = write!(md, " {m} − tuned [points] | only {m} / only tuned (p) |");
    }
    let _ = writeln!(
        md,
        "\n|---|---|{}{}",
        "---|".repeat(r.controllers.len()),
        "---|---|".repeat(margins.len())
    );
    for (key, value, cell) in &cells {
        let rates: Vec<String> = cell.controllers.iter().map(rate).collect();
        let _ = write!(md, "| {key} | {value} | {} |", rates.join(" | "));
        for name in &margins {
            match cell.margin(name) {
                Some(m) => {
                    let _ = write!(
                        md,
                        " {}{:+.0} [{:+.0}, {:+.0}]{} | {} / {} ({:.2}) |",
                        if m.decisive { "**" } else { "" },
                        m.points,
                        m.points_ci95[0],
                        m.points_ci95[1],
                        if m.decisive { "**" } else { "" },
                        m.paired.only_first_passed,
                        m.paired.only_second_passed,
                        m.paired.p_value
                    );
                }
                None => md += " | |",
            }
        }
        md += "\n";
    }
    let _ = writeln!(
        md,
        "\nMargin: pass-rate points with Newcombe's 95 % interval of the difference (from the two Wilson intervals); p: exact McNemar, start by start.\n\n## Flight quality\n\n| axis | value | controller | final goal distance median [m] | inputs at a bound | miss median [m] | no crossing |\n|---|---|---|---|---|---|---|"
    );
    for (key, value, cell) in &cells {
        for c in &cell.controllers {
            let _ = writeln!(
                md,
                "| {key} | {value} | {} | {:.2} | {:.1} % | {:.3} | {} |",
                c.name,
                c.final_goal_distance_m.median,
                100.0 * c.at_bounds_fraction,
                c.miss_m.median,
                c.no_crossing
            );
        }
    }
    let _ = writeln!(
        md,
        "\n![margins](difficulty.png)\n\n## Where the decision matters\n"
    );
    if r.decisive_cells.is_empty() {
        let _ = writeln!(
            md,
            "No cell shows high-search beating the tuned rule by >= {} points with disjoint Wilson intervals.",
            r.decisive_points
        );
    } else {
        for c in &r.decisive_cells {
            let _ = writeln!(md, "- {c}");
        }
    }
    let _ = writeln!(md, "\nWall time: {:.0} s.", r.wall_time_s);
    md
}
