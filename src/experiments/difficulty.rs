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
use super::eval::ONLINE_SEARCH_EVERY;
use super::eval::{run_evaluation, ControllerReport, ControllerSpec, Evaluation};
use super::eval::{Quantiles, EVALUATION_STREAM};
use super::progress::Progress;
use super::stats::{paired_comparisons, PairedComparison};
use super::tuning::{parse_speed_grid, TuningResult, TuningSettings, TUNING_STREAM};
use crate::config::{Config, ConfigError};
use crate::io::write_atomic;
use crate::learn::mlp::MlpPolicy;
use crate::param::fmt_f64;
use crate::plot::{margin_curves, MarginCurve, MarginPanel};
use crate::task::track::{TrackGate, TrackSearchSettings};
use crate::task::TeacherSettings;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;
use std::str::FromStr;

/// The margin, in points of pass rate, that counts as "the decision matters": a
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

/// The default axes of the configuration's task: on the single gate [`DEFAULT_AXES`]; on a
/// track (`[track]`) the gates' speed — every pendulum's cord length, or every sliding gate's
/// speed at 0.5, 1.5 and 2 times its own when they share one — the distance between the last
/// two gates (the last plane moved to 0.5, 0.75 and 1.25 times its gap from the one before)
/// and the largest collective thrust.
pub fn default_axes(cfg: &Config) -> Vec<Axis> {
    let Some(track) = &cfg.track else {
        return DEFAULT_AXES.iter().filter_map(|a| a.parse().ok()).collect();
    };
    let list = |v: &[f64]| v.iter().map(|x| fmt_f64(*x)).collect::<Vec<_>>().join(",");
    let mut axes = Vec::new();
    let gates = &track.gates;
    let speeds: Vec<f64> = (gates.iter())
        .filter_map(|g| match g {
            TrackGate::Linear { speed, .. } => Some(*speed),
            _ => None,
        })
        .collect();
    if gates.iter().all(|g| g.as_pendulum().is_some()) {
        axes.push("track.gate[*].length=1,1.5,3".to_string());
    } else if speeds.len() == gates.len() && speeds.iter().all(|s| *s == speeds[0] && *s > 0.0) {
        let s = speeds[0];
        axes.push(format!(
            "track.gate[*].speed={}",
            list(&[0.5 * s, 1.5 * s, 2.0 * s])
        ));
    }
    if let [.., before, last] = gates.as_slice() {
        let (x0, gap) = (before.plane(), last.plane() - before.plane());
        let key = match last {
            TrackGate::Pendulum { .. } => "pivot",
            TrackGate::Linear { .. } => "center",
        };
        let at = [0.5, 0.75, 1.25].map(|f| x0 + f * gap);
        axes.push(format!(
            "track.gate[{}].{key}[0]={}",
            gates.len() - 1,
            list(&at)
        ));
    }
    axes.push(DEFAULT_AXES[2].to_string());
    // An axis whose values overflow (a track of huge but finite numbers) is left out.
    axes.iter().filter_map(|a| a.parse().ok()).collect()
}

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
                           scenario. or perturbation. (on a track also track., the keys of \
                           `highmpc track`; KEY[I] for one entry of an array, KEY[*] for every \
                           entry) and each V a number, or ±V for the range [−V, V] of a [lo, hi] key";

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

/// One step of a key: a name, and an entry of the array it names (`[I]`) or every entry
/// (`[*]`).
#[derive(Clone, Copy)]
enum Entry {
    Whole,
    One(usize),
    Every,
}

/// The key's steps: `track.gate[*].pivot[0]` → (`track`, whole), (`gate`, every), (`pivot`, 0).
fn steps(key: &str) -> Result<Vec<(&str, Entry)>, ExperimentError> {
    let bad = || {
        ExperimentError::setting(
            "axis",
            key,
            "dotted names, each optionally NAME[I] (entry I, 0-based) or NAME[*] (every entry)",
        )
    };
    key.split('.')
        .map(|part| match part.split_once('[') {
            None if !part.is_empty() => Ok((part, Entry::Whole)),
            None => Err(bad()),
            Some((name, rest)) => match rest.strip_suffix(']').map(str::trim) {
                Some("*") => Ok((name, Entry::Every)),
                Some(i) => i.parse().map(|i| (name, Entry::One(i))).map_err(|_| bad()),
                None => Err(bad()),
            },
        })
        .collect()
}

/// The values a key names in `at` (several with `[*]`), or why it names none: the keys of
/// the table where the path stopped, an entry out of range, a step into a value.
fn slots<'a>(
    at: &'a mut toml::Value,
    steps: &[(&str, Entry)],
    walked: &str,
) -> Result<Vec<&'a mut toml::Value>, ExperimentError> {
    let Some(((name, entry), rest)) = steps.split_first() else {
        return Ok(vec![at]);
    };
    let here = if walked.is_empty() {
        "the file".to_string()
    } else {
        format!("[{walked}]")
    };
    let toml::Value::Table(table) = at else {
        let e = format!("`{walked}` is a value, not a table");
        return Err(unknown_key(walked, e));
    };
    let keys: Vec<String> = table.keys().cloned().collect();
    let path = if walked.is_empty() {
        name.to_string()
    } else {
        format!("{walked}.{name}")
    };
    // Each entry's own path (`track.gate[1]`), so that an error deeper down names it.
    let entry_path = |i: usize| match entry {
        Entry::Whole => path.clone(),
        _ => format!("{path}[{i}]"),
    };
    let Some(value) = table.get_mut(*name) else {
        let known = format!("no `{name}` in {here}, which has {}", keys.join(", "));
        return Err(unknown_key(&path, known));
    };
    let chosen: Vec<&'a mut toml::Value> = match (entry, value) {
        (Entry::Whole, v) => vec![v],
        (Entry::One(i), toml::Value::Array(a)) => {
            let n = a.len();
            vec![a.get_mut(*i).ok_or_else(|| {
                ExperimentError::setting(
                    "axis",
                    format!("{path}[{i}]"),
                    format!("an entry index in 0..{n} (`{path}` has {n} entries)"),
                )
            })?]
        }
        (Entry::Every, toml::Value::Array(a)) if a.is_empty() => {
            return Err(ExperimentError::setting(
                "axis",
                format!("{path}[*]"),
                format!("an array with entries (`{path}` is empty)"),
            ))
        }
        (Entry::Every, toml::Value::Array(a)) => a.iter_mut().collect(),
        (_, _) => {
            return Err(ExperimentError::setting(
                "axis",
                &path,
                format!("`{path}` is not an array: the key without [I]"),
            ))
        }
    };
    let first = match entry {
        Entry::One(i) => *i,
        _ => 0,
    };
    let mut out = Vec::new();
    for (k, v) in chosen.into_iter().enumerate() {
        out.extend(slots(v, rest, &entry_path(first + k))?);
    }
    Ok(out)
}

impl Axis {
    /// `cfg` with the axis's key set to `value`, validated as a configuration file would be.
    /// Errors (setting `axis`) name the key and the value: an unknown key (with the keys of the
    /// table where it was looked for), a key that is not a number, an index out of range, or a
    /// value the configuration rejects (with what it allows).
    pub fn apply(&self, cfg: &Config, value: AxisValue) -> Result<Config, ExperimentError> {
        let steps = steps(&self.key)?;
        let bad = |expected: String| {
            ExperimentError::setting("axis", format!("{}={}", self.key, value.label()), expected)
        };
        self.check_key(cfg)?;
        let mut root =
            toml::Value::Table(toml::Table::try_from(cfg).map_err(|e| bad(e.to_string()))?);
        for slot in slots(&mut root, &steps, "")? {
            set(slot, value).map_err(|e| bad(format!("{e} (`{}`)", self.key)))?;
        }
        // The key's own error (its entries aside) is said as the range; another key's in full.
        let bare = |k: &str| {
            k.split('.')
                .map(|s| s.split('[').next().unwrap_or(s))
                .collect::<Vec<_>>()
                .join(".")
        };
        let text = toml::to_string(&root).map_err(|e| bad(e.to_string()))?;
        Config::from_toml_str(&text).map_err(|e| match e {
            ConfigError::Invalid(p) if bare(&p.path).starts_with(&bare(&self.key)) => bad(format!(
                "{}{}",
                p.expected,
                p.bound
                    .map_or(String::new(), |b| format!(" {} = {}", b.0, b.1))
            )),
            other => bad(format!("a value the configuration accepts ({other})")),
        })
    }

    /// Refuses a key the map does not move: only the task (`scenario.`, on a track also
    /// `track.`, but not the single gate's `scenario.gate.` and start angles) and the world
    /// (`perturbation.`).
    fn check_key(&self, cfg: &Config) -> Result<(), ExperimentError> {
        let (path, on_track) = (&self.key, cfg.track.is_some());
        let allowed = path.starts_with("scenario.")
            || path.starts_with("perturbation.")
            || (on_track && path.starts_with("track."));
        if !allowed {
            return Err(ExperimentError::setting(
                "axis",
                &self.key,
                if on_track {
                    "a task key under scenario. (the MPC's model and the world) or track. (the \
                     track's gates: track.gate[I].KEY, or track.gate[*].KEY for every gate), or a \
                     world key under perturbation. (see `highmpc config` and `highmpc track`)"
                } else {
                    "a task key under scenario. (the MPC's model and the world) or a world key \
                     under perturbation. (see `highmpc config`)"
                },
            ));
        }
        if on_track
            && (path.starts_with("scenario.gate.") || path.starts_with("scenario.start.theta"))
        {
            return Err(ExperimentError::setting(
                "axis",
                &self.key,
                "on a track the gates are the track's: track.gate[I].KEY (or track.gate[*].KEY)",
            ));
        }
        Ok(())
    }

    /// The configuration's own value of the key (TOML text) and its x on the figure (the
    /// number; `hi` of a `[−hi, hi]` range), if it has one.
    pub fn nominal(&self, cfg: &Config) -> Result<(String, Option<f64>), ExperimentError> {
        self.check_key(cfg)?;
        let steps = steps(&self.key)?;
        let table = toml::Table::try_from(cfg)
            .map_err(|e| ExperimentError::setting("axis", &self.key, e.to_string()))?;
        let mut root = toml::Value::Table(table);
        let found = slots(&mut root, &steps, "")?;
        // With [*], the nominal value is the entries' common one; when they differ, all of
        // them (and no x on the figure).
        let slot = match found.split_first() {
            Some((first, others)) if others.iter().all(|o| *o == *first) => Some((*first).clone()),
            Some(_) => {
                let all: Vec<String> = found.iter().map(|v| v.to_string()).collect();
                return Ok((all.join(" / "), None));
            }
            None => None,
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
    /// On a track (the configuration's `[track]`), `high-search` searches every this many
    /// steps, its last choice counted down in between (as `eval --track` flies it).
    pub search_every: usize,
}

impl DifficultySweep {
    /// [`DEFAULT_AXES`], `high-search`, `standard` and `heuristic:tuned` (with
    /// [`TuningSettings::sweep`]), `episodes` starts per cell from `seed`, all cores.
    pub fn new(episodes: usize, seed: u64) -> Self {
        Self {
            axes: default_axes(&Config::default()),
            controllers: default_controllers(false),
            episodes,
            seed,
            jobs: None,
            tuning: TuningSettings::sweep(),
            policy_label: None,
            search_every: ONLINE_SEARCH_EVERY,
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
    /// The sweep of `cfg`'s task ([`default_axes`] when none are given), with `episodes`
    /// starts per cell of `seed`.
    pub fn sweep(
        &self,
        cfg: &Config,
        episodes: usize,
        seed: u64,
    ) -> Result<DifficultySweep, ExperimentError> {
        let mut sweep = DifficultySweep::new(episodes, seed);
        if self.axes.is_empty() {
            sweep.axes = default_axes(cfg);
        } else {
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
    /// flies it; on a track with the closed loop's solver settings).
    pub high_search: TeacherSettings,
    /// `high-mlp`'s policy, if flown: trained on the nominal task, the same in every cell.
    pub high_mlp: Option<String>,
    /// The track mapped (the configuration's `[track]`; none: the single gate). A start passes
    /// when it passes every gate.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub track: Option<String>,
    /// On a track, `high-search` searches every this many steps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub search_every: Option<usize>,
    /// On a track, `high-search`'s cold search (the track's multi-start search; its warm
    /// searches are `high_search`'s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub track_search: Option<TrackSearchSettings>,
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
    match (policy, &cfg.track) {
        (Some(p), Some(track)) => super::track::check_policy(p, track)?,
        (Some(p), None) if p.outputs() != 1 => {
            return Err(ExperimentError::setting(
                "policy",
                format!(
                    "a policy for {} gates ahead (track `{}`)",
                    p.outputs(),
                    p.track()
                ),
                "a single-gate policy (one gate ahead; a track's policy maps its track, --track)",
            ))
        }
        _ => {}
    }
    if cfg.track.is_some() {
        if let Some(c) =
            (sweep.controllers.iter()).find(|c| matches!(c, ControllerSpec::Countdown(_)))
        {
            return Err(ExperimentError::setting(
                "controller",
                c.name(),
                "a track controller: high-search, high-mlp, standard, heuristic[:V] or \
                 heuristic:tuned (countdown:T flies the single gate only)",
            ));
        }
        if sweep.search_every == 0 {
            return Err(ExperimentError::setting(
                "search_every",
                0,
                "an integer >= 1",
            ));
        }
    }
    // Every cell's configuration, before anything is flown.
    let mut plan = Vec::new();
    for axis in &sweep.axes {
        let (nominal_value, nominal_x) = axis.nominal(cfg)?;
        let mut points = Vec::new();
        for &v in &axis.values {
            let c = axis.apply(cfg, v)?;
            check_cell(cfg, &c, axis, v, sweep, policy)?;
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
        spec.validate(task_mpc(cfg).max_traversal_time())?;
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
            jobs: sweep.jobs,
            tuning: sweep.tuning.clone(),
            search_every: sweep.search_every,
            ..Evaluation::new(c, sweep.controllers.clone(), sweep.episodes, sweep.seed)
        };
        let reports = run_evaluation(c, c.track.as_ref(), &e, policy, progress)?;
        let cells = reports.into_iter().map(ControllerCell::of).collect();
        Ok(cell_of(label, cells))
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
        high_search: match cfg.track {
            Some(_) => cfg.teacher_settings().for_track(&cfg.solver),
            None => cfg.teacher_settings(),
        },
        high_mlp: sweep
            .controllers
            .contains(&ControllerSpec::HighMlp)
            .then(|| {
                format!(
                    "{}: trained on the nominal task, the same policy in every cell",
                    sweep.policy_label.as_deref().unwrap_or("the given policy")
                )
            }),
        track: cfg.track.as_ref().map(|t| t.name.clone()),
        search_every: cfg.track.as_ref().map(|_| sweep.search_every),
        track_search: cfg.track.as_ref().map(|_| TrackSearchSettings::default()),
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

/// The MPC settings the task flies: the configuration's, on a track with what the track sets
/// (horizon, goal, `α`, and the bump's weight on the gate plane).
fn task_mpc(cfg: &Config) -> crate::task::MpcConfig {
    match &cfg.track {
        None => cfg.scenario.mpc.clone(),
        Some(track) => {
            let mut m = track.mpc_config(&cfg.scenario.mpc);
            if let Some(w) = track.plane_weight {
                m.q_track[0] = w;
            }
            m
        }
    }
}

/// Checks a cell before anything is flown: the controllers' settings in its task and, on a
/// track, the policy against its track and that a `scenario.` key changes what the track flies
/// (the track sets the horizon, the goal, `α` and the plane weight itself).
fn check_cell(
    cfg: &Config,
    c: &Config,
    axis: &Axis,
    v: AxisValue,
    sweep: &DifficultySweep,
    policy: Option<&MlpPolicy>,
) -> Result<(), ExperimentError> {
    let mpc = task_mpc(c);
    for spec in &sweep.controllers {
        spec.validate(mpc.max_traversal_time())?;
    }
    let Some(track) = &c.track else {
        return Ok(());
    };
    if let Some(p) = policy {
        super::track::check_policy(p, track)?;
    }
    let moves_mpc = axis.key.starts_with("scenario.") && !axis.key.starts_with("scenario.start.");
    if moves_mpc && mpc == task_mpc(cfg) {
        return Err(ExperimentError::setting(
            "axis",
            format!("{}={}", axis.key, v.label()),
            "a key the track flies: on a track its own horizon, goal, alpha and plane_weight \
             replace the configuration's (track.horizon, track.goal, …)",
        ));
    }
    Ok(())
}

/// A cell from its evaluation's reports (in the sweep's order).
fn cell_of(label: &str, controllers: Vec<ControllerCell>) -> Cell {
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
        "# Difficulty map{}\n\n{} evaluation starts per cell (seed {}, ChaCha stream {}), the same for every controller in a cell; pass rates with Wilson 95 % intervals{}. heuristic:tuned is tuned again in every cell's task: {}. high-search: {}.{}\n\n",
        r.track.as_ref().map_or(String::new(), |t| format!(" of track `{t}`")),
        r.episodes,
        r.seed,
        r.evaluation_stream,
        if r.track.is_some() { " (a start passes when it passes every gate)" } else { "" },
        r.tuning.describe(),
        match r.search_every {
            Some(n) => format!(
                "the teacher online, as `eval --track` flies it: the track's multi-start search \
                 first, then a warm-started search every {n} steps (method \
                 `collect.teacher.method`; Algorithm 1 with {} samples, at most {} iterations), \
                 its last choice counted down in between",
                r.high_search.samples, r.high_search.max_iterations
            ),
            None => format!(
                "Algorithm 1 online at every step ({} samples, at most {} iterations, \
                 warm-started: the configuration's `[collect.teacher]`){}",
                r.high_search.samples,
                r.high_search.max_iterations,
                if r.high_search.search_alpha {
                    ", deciding the weight's spread α with t_tra"
                } else {
                    ""
                }
            ),
        },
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
