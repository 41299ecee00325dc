//! One TOML file holding every scenario, solver, search, collection, training and evaluation
//! parameter (defaults: the problem of docs/problem.md, the settings structs' own [`Default`]s).
//!
//! * [`Config`]: the file. Its tables are the settings structs themselves ([`MpcConfig`] and
//!   [`StartDistribution`] in `[scenario]`, [`SimConfig`], [`SolverSettings`],
//!   [`TeacherSettings`] in `[collect.teacher]`, [`TrainSettings`]) or, where a struct holds
//!   more than configuration, a table struct here ([`SearchTable`], [`CollectTable`],
//!   [`EvalTable`]). Every key is optional: a missing key keeps its default, an unknown key or
//!   a value of the wrong type is an error.
//! * [`Config::from_toml_str`] and [`Config::load`] parse and then [`Config::validate`] (each
//!   struct's own `validate()` plus the relations between tables); every [`ConfigError`] names
//!   the key's full path (`solver.tolerance`), the value and what is allowed, and parse errors
//!   also the line and column.
//! * [`Config::default_toml`] is the commented default file (`highmpc config` prints it), its
//!   comments the fields' doc comments; [`Config::to_toml`] the effective configuration, for
//!   recording with a run's output.

use crate::learn::mlp::{LearnError, TrainSettings};
use crate::param::{self, check, count, fmt_f64, positive, Field, ParamError, Schema};
use crate::policy::SearchSettings;
use crate::solver::SolverSettings;
use crate::task::estimation::EstimationSettings;
use crate::task::track::{Track, TrackError};
use crate::task::TeacherSettings;
use crate::task::{MpcConfig, Perturbation, RewardKind, SimConfig, StartDistribution};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use toml::de::{DeTable, DeValue};

/// Why a configuration was rejected. Every message is one line.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read (or is not UTF-8).
    #[error("{}: cannot read: {message}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The system's (or the decoder's) message.
        message: String,
    },
    /// The text is not TOML, or does not fit the schema (unknown key, wrong type or length,
    /// unknown variant).
    #[error("{}{}{message}", position.map_or(String::new(), |(l, c)| format!("line {l}, column {c}: ")), key.as_ref().map_or(String::new(), |k| format!("`{k}`: ")))]
    Parse {
        /// The key's full path (`scenario.q_track\[3\]`); none for a syntax error.
        key: Option<String>,
        /// 1-based line and column.
        position: Option<(usize, usize)>,
        /// toml's message.
        message: String,
    },
    /// A value outside its allowed range (the key's full path, the value, what is allowed).
    #[error(transparent)]
    Invalid(ParamError),
    /// An error in a file: the file and the error.
    #[error("{}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The error inside it.
        source: Box<ConfigError>,
    },
}

impl ConfigError {
    /// The full path of the key concerned, if known.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Read { .. } => None,
            ConfigError::Parse { key, .. } => key.as_deref(),
            ConfigError::Invalid(e) => Some(&e.path),
            ConfigError::File { source, .. } => source.key(),
        }
    }
}

crate::schema! {
/// The whole configuration file. Every table and key is optional.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The gate MPC (docs/problem.md §1–3): time grid, cost, input bounds.
    pub scenario: Scenario,
    /// The closed loop (docs/problem.md §4): the MPC is re-solved every step, its first input
    /// held.
    pub simulation: SimConfig,
    /// The interior-point NMPC solver: the closed loop's solves (collection, evaluation) and
    /// those of solve, search and bench.
    pub solver: SolverSettings,
    /// Algorithm 1 at one state (highmpc search): z = t_tra ~ N(mu, sigma), clipped to
    /// \[0, 2T\].
    pub search: SearchTable,
    /// Algorithm 2's data collection (docs/problem.md §6): random episodes, the teacher at
    /// every step. The seed and the shard are command-line options; --samples overrides
    /// samples.
    pub collect: CollectTable,
    /// Fitting the MLP policy 9 -> 32 -> 32 -> 1 (Adam, MSE); the seed is a command-line
    /// option.
    #[serde(serialize_with = "without_seed")]
    pub train: TrainSettings,
    /// Closed-loop evaluation of controllers from the same random starts.
    pub eval: EvalTable,
    /// How the evaluation's simulated world differs from the MPC's model (thrust, drag, wind,
    /// delay, measurement noise, the real gate); nominal by default. highmpc eval --perturb
    /// KEY=VALUE overrides an entry.
    pub perturbation: Perturbation,
    /// The closed loop's estimators on a track: the gates' dynamics, the quadrotor's
    /// thrust scale and wind, the actuation delay; all off by default. eval and fly --track
    /// --estimate gate|disturbance and --compensate-delay switch them on.
    pub estimation: EstimationSettings,
    /// The track of gates that every command with a --track option flies when the option is
    /// not given (--track overrides it). Either a built-in track or a track file by name,
    /// `[track]` with the one key use = "mg2", or a whole track in the track file's format
    /// (highmpc track mg2 prints one): its keys under `[track]`, its gates as
    /// `[[track.gate]]`. Not set: the paper's single gate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track: Option<Track>,
}
}

crate::schema! {
/// `[scenario]`: the gate MPC's parameters and, in `[scenario.start]`, the random starts.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "MpcConfig")]
pub struct Scenario {
    /// The gate MPC.
    #[serde(flatten)]
    pub mpc: MpcConfig,
    /// Random episode start (docs/problem.md §4), each coordinate uniform on \[lo, hi); lo = hi
    /// fixes it. The quaternion is always normalise(U\[0,1\]^4).
    pub start: StartDistribution,
}
}

/// The MPC's keys only: `[scenario.start]` is read apart by [`Config`]'s parser (serde cannot
/// flatten a struct beside a sub-table and still deny unknown keys with their positions).
impl From<MpcConfig> for Scenario {
    fn from(mpc: MpcConfig) -> Self {
        Scenario {
            mpc,
            ..Default::default()
        }
    }
}

/// `[train]` without the seed (a command-line option), keys in the schema's order.
fn without_seed<S: serde::Serializer>(t: &TrainSettings, s: S) -> Result<S::Ok, S::Error> {
    use serde::ser::{Error, SerializeMap};
    let table = toml::Table::try_from(t).map_err(S::Error::custom)?;
    let mut map = s.serialize_map(None)?;
    for f in TrainSettings::FIELDS.iter().filter(|f| f.key != "seed") {
        map.serialize_entry(f.key, &table[f.key])?;
    }
    map.end()
}

crate::schema! {
/// `[search]`: Algorithm 1 at one state over the 1-D decision `t_tra` ([`SearchSettings`]
/// with scalar `mu0`, `sigma0`, and the reward).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SearchTable {
    /// Samples per iteration N; an integer in 2..=1000000.
    pub samples: usize,
    /// Weight temperature β0 (the worst sample weighs exp(-β0) of the best); finite, > 0.
    pub beta0: f64,
    /// Initial mean μ0 of t_tra \[s\]; in \[0, 2T\] (2T = 2·horizon·dt).
    pub mu0: f64,
    /// Initial variance Σ0 of t_tra \[s²\]; finite, > 0.
    pub sigma0: f64,
    /// Iterations K (the limit); an integer in 1..=1000000.
    pub iterations: usize,
    /// Reward of a planned trajectory: "paper" (docs/problem.md §5) or "reference" (the
    /// reference code's).
    pub reward: RewardKind,
    /// Stop when |mean batch reward| <= reward_tol; finite, >= 0. Absent (the default): never.
    pub reward_tol: Option<f64>,
    /// Stop when the mean moves less than mu_tol \[s\]; finite, > 0. Absent (the default):
    /// never.
    pub mu_tol: Option<f64>,
    /// Added to every updated variance to keep it positive \[s²\]; finite, > 0.
    pub covariance_floor: f64,
    /// Seed of the samples (the command line's --seed overrides it); an integer in
    /// 0..=2^63-1.
    pub seed: u64,
}
}

impl Default for SearchTable {
    /// [`SearchSettings::default`] (1-D) with the paper's reward.
    fn default() -> Self {
        let s = SearchSettings::default();
        Self {
            samples: s.samples,
            beta0: s.beta0,
            mu0: s.mu0[0],
            sigma0: s.sigma0[0][0],
            iterations: s.max_iterations,
            reward: RewardKind::Paper,
            reward_tol: s.reward_tol,
            mu_tol: s.mu_tol,
            covariance_floor: s.covariance_floor,
            seed: s.seed,
        }
    }
}

impl SearchTable {
    /// Checks the ranges documented on the fields (the bounds of `mu0` are [`Config`]'s check).
    pub fn validate(&self) -> Result<(), ParamError> {
        count("samples", self.samples as u64, 2, 1_000_000)?;
        positive("beta0", self.beta0)?;
        param::finite("mu0", self.mu0)?;
        param::variance("sigma0", self.sigma0)?;
        count("iterations", self.iterations as u64, 1, 1_000_000)?;
        self.reward_tol
            .map_or(Ok(()), |t| param::non_negative("reward_tol", t))?;
        self.mu_tol.map_or(Ok(()), |t| positive("mu_tol", t))?;
        positive("covariance_floor", self.covariance_floor)?;
        param::seed("seed", self.seed)
    }
}

crate::schema! {
/// `[collect]`: Algorithm 2's data collection (`experiments::collect::CollectSettings` without
/// what the command line sets).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CollectTable {
    /// Samples of the whole (unsharded) run; an integer in 1..=1000000000.
    pub samples: usize,
    /// Episodes per chunk file (part of what makes runs comparable); an integer in
    /// 1..=1000000.
    pub episodes_per_chunk: usize,
    /// Every this many searched steps, compare the label with a cold restart (0: never); an
    /// integer in 0..=1000000000.
    pub check_every: usize,
    /// Domain randomisation: ranges `KEY=LO:HI` of `[perturbation]` entries (`delay`,
    /// `thrust_scale`, `wind`, …), each drawn per episode for the episode's world (e.g.
    /// `["delay=0:0.08", "thrust_scale=0.8:1"]`); empty: every episode in the nominal world.
    /// `collect --randomize` replaces the list.
    pub randomize: Vec<String>,
    /// The teacher: Algorithm 1 at every control step (its solves: \[collect.teacher.solver\];
    /// its step: simulation.step). Also the high-search controller of evaluation.
    pub teacher: TeacherSettings,
}
}

impl Default for CollectTable {
    fn default() -> Self {
        Self {
            samples: 40_000,
            episodes_per_chunk: 8,
            check_every: 100,
            randomize: Vec::new(),
            teacher: TeacherSettings::default(),
        }
    }
}

impl CollectTable {
    /// Checks the ranges documented on the fields, the teacher's included.
    pub fn validate(&self) -> Result<(), ParamError> {
        count("samples", self.samples as u64, 1, 1_000_000_000)?;
        let chunk = self.episodes_per_chunk as u64;
        count("episodes_per_chunk", chunk, 1, 1_000_000)?;
        count("check_every", self.check_every as u64, 0, 1_000_000_000)?;
        for range in &self.randomize {
            range
                .parse::<crate::task::PerturbationRange>()
                .map_err(|e| {
                    // The parse error begins with the entry itself, which the error names.
                    let why = e.strip_prefix(&format!("`{range}`: ")).unwrap_or(&e);
                    let why = why.strip_prefix("expected ").unwrap_or(why);
                    ParamError::new("randomize", range, why)
                })?;
        }
        self.teacher.validate().map_err(|e| e.within("teacher"))
    }

    /// `randomize` as ranges (its keys and ranges are checked by the configuration's
    /// [`Config::validate`] and the collection's). An entry that does not parse stays as a
    /// range of that name, which no check accepts: it is reported, never dropped.
    pub fn randomization(&self) -> crate::task::Randomization {
        let ranges = self.randomize.iter().map(|r| {
            r.parse()
                .unwrap_or_else(|_| crate::task::PerturbationRange {
                    key: r.clone(),
                    lo: f64::NAN,
                    hi: f64::NAN,
                })
        });
        crate::task::Randomization {
            ranges: ranges.collect(),
        }
    }
}

crate::schema! {
/// `[eval]`: closed-loop evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalTable {
    /// Random starts per controller; an integer in 1..=1000000000.
    pub episodes: usize,
    /// Seed of the starts; an integer in 0..=2^63-1.
    pub seed: u64,
}
}

impl Default for EvalTable {
    fn default() -> Self {
        Self {
            episodes: 500,
            seed: 0,
        }
    }
}

impl EvalTable {
    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> Result<(), ParamError> {
        count("episodes", self.episodes as u64, 1, 1_000_000_000)?;
        param::seed("seed", self.seed)
    }
}

impl Config {
    /// Algorithm 1's settings for the 1-D decision `t_tra` (`\[search\]`).
    pub fn search_settings(&self) -> SearchSettings {
        let s = &self.search;
        SearchSettings {
            samples: s.samples,
            beta0: s.beta0,
            mu0: vec![s.mu0],
            sigma0: vec![vec![s.sigma0]],
            max_iterations: s.iterations,
            reward_tol: s.reward_tol,
            mu_tol: s.mu_tol,
            covariance_floor: s.covariance_floor,
            seed: s.seed,
        }
    }

    /// The teacher (`\[collect.teacher\]`, its solves `\[collect.teacher.solver\]`, stepping by
    /// `simulation.step`; seed 0 — collection seeds it per episode).
    pub fn teacher_settings(&self) -> TeacherSettings {
        let step = self.simulation.step;
        TeacherSettings {
            seed: 0,
            step,
            ..self.collect.teacher.clone()
        }
    }

    /// The training settings with the command line's `seed`.
    pub fn train_settings(&self, seed: u64) -> TrainSettings {
        TrainSettings { seed, ..self.train }
    }

    /// Checks every key's range (each table's `validate()`, the ranges documented on the
    /// fields) and the relations between tables: `scenario.dt / simulation.step` a positive
    /// integer within 1e-9 (the closed loop shifts the MPC plan by `step/dt` nodes), the
    /// initial means of `t_tra` within `\[0, 2T\]`. Run by [`Config::from_toml_str`] and
    /// [`Config::load`]; call it again after changing a configuration in code.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.check().map_err(ConfigError::Invalid)
    }

    fn check(&self) -> Result<(), ParamError> {
        let (dt, step) = (self.scenario.mpc.dt, self.simulation.step);
        let t_max = self.scenario.mpc.max_traversal_time();
        let in_time = |name: &str, v: f64| {
            let expected = format!(
                "a traversal time in [0, {}] s (2·scenario.horizon·scenario.dt)",
                fmt_f64(t_max)
            );
            check(
                v.is_finite() && (0.0..=t_max).contains(&v),
                name,
                v,
                &expected,
            )
        };
        let within = |table: &'static str| move |e: ParamError| e.within(table);
        self.scenario.mpc.validate().map_err(within("scenario"))?;
        let start = self.scenario.start.validate();
        start.map_err(within("scenario.start"))?;
        self.simulation.validate().map_err(within("simulation"))?;
        let (ratio, whole) = (dt / step, (dt / step).round());
        let expected = format!(
            "a step that divides scenario.dt = {} into a whole number of steps (scenario.dt / \
             simulation.step = {} must be a positive integer within 1e-9)",
            fmt_f64(dt),
            fmt_f64(ratio)
        );
        let divides = ratio.is_finite() && whole >= 1.0 && (ratio - whole).abs() <= 1e-9;
        check(divides, "simulation.step", step, &expected)?;
        self.solver.validate().map_err(within("solver"))?;
        in_time("search.mu0", self.search.mu0)?;
        self.search.validate().map_err(within("search"))?;
        in_time("collect.teacher.mu0", self.collect.teacher.mu0)?;
        self.collect.validate().map_err(within("collect"))?;
        (self.collect.randomization())
            .validate(self.simulation.step)
            .map_err(within("collect"))?;
        if let Err(LearnError::Settings(e)) = self.train.validate() {
            return Err(e.within("train"));
        }
        self.eval.validate().map_err(within("eval"))?;
        let perturbation = self.perturbation.validate(step);
        perturbation.map_err(within("perturbation"))?;
        self.estimation
            .validate(step)
            .map_err(within("estimation"))?;
        match &self.track {
            Some(track) => track.validate().map_err(within("track")),
            None => Ok(()),
        }
    }

    /// Parses a TOML document and validates it. Missing tables and keys keep their defaults.
    pub fn from_toml_str(text: &str) -> Result<Config, ConfigError> {
        let config = parse(text)?;
        config.validate()?;
        Ok(config)
    }

    /// Reads, parses and validates a file; errors name the file.
    pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
        let path = path.as_ref();
        let read = |message: String| ConfigError::Read {
            path: path.to_path_buf(),
            message,
        };
        let bytes = std::fs::read(path).map_err(|e| read(e.to_string()))?;
        let text = String::from_utf8(bytes)
            .map_err(|e| read(format!("not UTF-8 text: {}", e.utf8_error())))?;
        Config::from_toml_str(&text).map_err(|e| ConfigError::File {
            path: path.to_path_buf(),
            source: Box::new(e),
        })
    }

    /// The effective configuration as TOML (every key, no comments): parses back to `self`.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot write the configuration: {e}\n"))
    }

    /// The default configuration file: every key with its default value and a comment (its
    /// field's doc comment: meaning, unit, allowed range). Parses back to exactly
    /// [`Config::default`].
    pub fn default_toml() -> String {
        let table = toml::Table::try_from(Config::default()).unwrap_or_default();
        let mut out = String::from(
            "# highmpc configuration (defaults: the problem of docs/problem.md). Every table and\n\
             # key is optional: a missing key keeps the default shown here; unknown keys are\n\
             # errors. `highmpc config` prints this file; `highmpc config --check FILE` validates\n\
             # one.\n",
        );
        write_table(&mut out, "", Config::FIELDS, &table);
        out
    }
}

/// The fields of a table, the flattened ones' fields in their place.
fn fields_of(fields: &'static [Field]) -> Vec<&'static Field> {
    fields
        .iter()
        .flat_map(|f| {
            if f.flatten {
                fields_of(f.table)
            } else {
                vec![f]
            }
        })
        .collect()
}

/// `table` (at `path`) as commented TOML: its plain keys, then its sub-tables.
fn write_table(out: &mut String, path: &str, fields: &'static [Field], table: &toml::Table) {
    let fields = fields_of(fields);
    let comment = |out: &mut String, doc: &[&str]| {
        for line in doc {
            let line = line
                .replace("\\[", "[")
                .replace("\\]", "]")
                .replace("[`", "")
                .replace("`]", "");
            out.push_str(&format!("#{}\n", line.replace('`', "")));
        }
    };
    for f in fields.iter().filter(|f| f.table.is_empty()) {
        let line = match table.get(f.key) {
            Some(v) => format!("{} = {}\n", f.key, toml_value(v)),
            None if f.optional => format!("# {} is not set by default\n", f.key),
            None => continue,
        };
        comment(out, f.doc);
        out.push_str(&line);
    }
    for f in fields.iter().filter(|f| !f.table.is_empty()) {
        if let Some(sub) = table.get(f.key).and_then(toml::Value::as_table) {
            let path = join(path, f.key);
            out.push('\n');
            comment(out, f.doc);
            out.push_str(&format!("[{path}]\n"));
            write_table(out, &path, f.table, sub);
        }
    }
}

/// A value as inline TOML; floats in a form that reads well and parses back to the same bits.
fn toml_value(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(f) if f.is_finite() && !(1e-3..1e6).contains(&f.abs()) && *f != 0.0 => {
            format!("{f:e}")
        }
        toml::Value::Float(f) => fmt_f64(*f),
        toml::Value::Array(a) => {
            let items: Vec<String> = a.iter().map(toml_value).collect();
            format!("[{}]", items.join(", "))
        }
        other => other.to_string(),
    }
}

/// Parses `text` without the range checks: a [`ConfigError::Parse`] names the key path (from
/// `serde_path_to_error`; none for a syntax error) and the line and column (from toml's span).
/// Two tables are prepared first: `[scenario.start]` is taken out and read on its own, and a
/// `[collect.teacher.solver]` gets the teacher's defaults for the keys it leaves out.
fn parse(text: &str) -> Result<Config, ConfigError> {
    let teacher = toml::to_string(&TeacherSettings::default().solver).unwrap_or_default();
    let teacher = DeTable::parse(&teacher).map_err(|e| parse_error(text, None, &e))?;
    let mut root = DeTable::parse(text).map_err(|e| parse_error(text, None, &e))?;
    if let Some(solver) = table_at(root.get_mut(), &["collect", "teacher", "solver"]) {
        for (key, value) in teacher.into_inner() {
            if !solver.contains_key(key.get_ref().as_ref()) {
                solver.insert(key, value);
            }
        }
    }
    let start = table_at(root.get_mut(), &["scenario"]).and_then(|t| t.remove("start"));
    let track = root.get_mut().remove("track");
    let mut config: Config = read(text, toml::de::Deserializer::from(root), "")?;
    if let Some(start) = start {
        let start = toml::de::ValueDeserializer::from(start);
        config.scenario.start = read(text, start, "scenario.start")?;
    }
    if let Some(track) = track {
        config.track = Some(track_table(text, track)?);
    }
    Ok(config)
}

/// The `[track]` table: `use = "NAME|FILE"` alone names a built-in track or a track file (a
/// path from the working directory, as `--track FILE`); anything else is a whole track (errors
/// name `track.KEY`).
fn track_table(text: &str, table: toml::Spanned<DeValue<'_>>) -> Result<Track, ConfigError> {
    if let DeValue::Table(t) = table.get_ref() {
        if let Some(name) = t.get("use") {
            let at = param::line_column(text, name.span().start);
            let refuse = |message: String| ConfigError::Parse {
                key: Some("track.use".into()),
                position: Some(at),
                message,
            };
            if t.len() > 1 {
                return Err(refuse(
                    "`use` names a track alone; for a track of your own, give its keys and \
                     [[track.gate]] without `use`"
                        .into(),
                ));
            }
            let DeValue::String(name) = name.get_ref() else {
                return Err(refuse(format!(
                    "is {}, expected a string: a built-in track (single, mg2) or a track file",
                    name.get_ref().type_str()
                )));
            };
            return Track::resolve(name).map_err(|e| {
                let expected = match e {
                    TrackError::Unknown(_) => {
                        "a built-in track (single, mg2) or a track file".into()
                    }
                    e => format!("a readable, valid track file ({e})"),
                };
                ConfigError::Invalid(ParamError::new("track.use", name.as_ref(), &expected))
            });
        }
    }
    read(text, toml::de::ValueDeserializer::from(table), "track")
}

/// `T` from `de` (a table of `text` at the path `within`), a type error naming its key.
fn read<'de, T: Deserialize<'de>>(
    text: &str,
    de: impl serde::Deserializer<'de, Error = toml::de::Error>,
    within: &str,
) -> Result<T, ConfigError> {
    serde_path_to_error::deserialize(de).map_err(|e| {
        let key = join(within, &e.path().to_string());
        parse_error(text, (!key.is_empty()).then_some(key), e.inner())
    })
}

fn parse_error(text: &str, key: Option<String>, e: &toml::de::Error) -> ConfigError {
    ConfigError::Parse {
        key,
        position: e.span().map(|s| param::line_column(text, s.start)),
        message: e.message().trim().replace('\n', " "),
    }
}

/// The table at `path` in `table`, if every step is one.
fn table_at<'t, 'i>(table: &'t mut DeTable<'i>, path: &[&str]) -> Option<&'t mut DeTable<'i>> {
    path.iter()
        .try_fold(table, |t, key| match t.get_mut(*key)?.get_mut() {
            DeValue::Table(sub) => Some(sub),
            _ => None,
        })
}

fn join(prefix: &str, key: &str) -> String {
    match (prefix, key) {
        (p, "." | "") => p.to_string(),
        ("", k) => k.to_string(),
        (p, k) if k.starts_with('[') => format!("{p}{k}"),
        (p, k) => format!("{p}.{k}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::WeightTime;
    use std::time::Duration;

    fn parse(text: &str) -> Config {
        Config::from_toml_str(text).unwrap_or_else(|e| panic!("{text:?}: {e}"))
    }

    fn reject(text: &str) -> ConfigError {
        Config::from_toml_str(text)
            .err()
            .unwrap_or_else(|| panic!("accepted: {text:?}"))
    }

    #[test]
    fn default_toml_parses_to_default_and_documents_every_key() {
        let text = Config::default_toml();
        assert_eq!(parse(&text), Config::default());
        Config::default().validate().unwrap();
        // Every leaf of the serialised default is written with its value, under its table,
        // after a comment; every optional key without a default is listed too.
        fn leaves(t: &toml::Table, prefix: &str, out: &mut Vec<(String, String)>) {
            for (k, v) in t {
                match v.as_table() {
                    Some(sub) => leaves(sub, &join(prefix, k), out),
                    None => out.push((prefix.to_string(), format!("{k} = {}", toml_value(v)))),
                }
            }
        }
        let mut all = Vec::new();
        leaves(
            &toml::Table::try_from(Config::default()).unwrap(),
            "",
            &mut all,
        );
        assert_eq!(all.len(), 136);
        let (mut section, mut seen, lines) = (String::new(), 0, text.lines().collect::<Vec<_>>());
        for (i, l) in lines.iter().enumerate() {
            if let Some(h) = l.strip_prefix('[') {
                section = h.trim_end_matches(']').to_string();
            } else if !l.starts_with('#') && !l.is_empty() {
                assert!(
                    all.contains(&(section.clone(), l.to_string())),
                    "{section}: {l}"
                );
                assert!(lines[i - 1].starts_with("# "), "no comment before {l}");
                seen += 1;
            }
        }
        assert_eq!(seen, all.len());
        for key in ["time_budget_ms", "reward_tol", "mu_tol", "delay"] {
            assert!(
                text.contains(&format!("# {key} is not set by default")),
                "{key}"
            );
        }
        let optional = "[solver]\ntime_budget_ms = 1\n[collect.teacher.solver]\ntime_budget_ms = \
                        2\n[search]\nreward_tol = 0.5\nmu_tol = 0.1\n";
        let c = parse(optional);
        assert_eq!(c.search.reward_tol, Some(0.5));
        assert_eq!(
            c.collect.teacher.solver.time_budget,
            Some(Duration::from_millis(2))
        );
    }

    #[test]
    fn to_toml_round_trips() {
        let d = Config::default();
        assert_eq!(parse(&d.to_toml()), d);
        let mut c = Config::default();
        c.scenario.mpc.alpha = 1.0 / 3.0;
        c.scenario.mpc.weight_time = WeightTime::OneStepEarly;
        c.scenario.mpc.pendulum.damping = 1e-300;
        c.scenario.start.theta = [0.5, 0.5];
        c.solver.time_budget = Some(Duration::from_micros(12_500));
        c.solver.regularization_max = 1e300;
        c.solver.verbose = true;
        c.search.reward = RewardKind::Reference;
        c.search.reward_tol = Some(0.0);
        c.search.mu_tol = Some(1e-7);
        c.search.seed = i64::MAX as u64;
        c.collect.teacher.warm = false;
        c.collect.teacher.solver.time_budget = Some(Duration::from_nanos(123_456_789));
        c.train.epochs = 3;
        c.eval.episodes = 7;
        c.validate().unwrap();
        let text = c.to_toml();
        assert_eq!(parse(&text), c, "{text}");
        assert!(text.contains("time_budget_ms = 12.5\n") && text.contains("= 123.456789\n"));
        // Tables and keys in the schema's order; no command-line-only field is written.
        let headers: Vec<&str> = text.lines().filter(|l| l.starts_with('[')).collect();
        assert_eq!(
            headers.join(" "),
            "[scenario] [scenario.quadrotor] [scenario.gate] \
            [scenario.start] [simulation] [solver] [search] [collect] [collect.teacher] \
            [collect.teacher.solver] [train] [eval] [perturbation] [estimation] \
            [estimation.gate_estimator] [estimation.disturbance_estimator]"
        );
        let train = "[train]\nepochs = 3\nlearning_rate = 0.0001\nbatch_size = 128\n\
                     validation_fraction = 0.1\ntest_fraction = 0.1\nsplit = \"episode\"\n\n";
        assert!(text.contains(train), "{text}");
        assert!(!text.contains("record_plans") && !text.contains("step = 0.02\nseed"));
    }

    #[test]
    fn getters_equal_the_structs_defaults() {
        let c = Config::default();
        assert_eq!(c.simulation, SimConfig::default());
        assert_eq!(c.teacher_settings(), TeacherSettings::default());
        assert_eq!(c.train_settings(0), TrainSettings::default());
        let s = c.search_settings();
        assert_eq!(s, SearchSettings::default());
        assert_eq!(
            (s.samples, s.beta0, s.mu0, s.sigma0, s.max_iterations),
            (30, 3.0, vec![0.5], vec![vec![100.0]], 15)
        );
        assert_eq!((c.eval.episodes, c.eval.seed), (500, 0));
        // Command-line values override the file.
        assert_eq!(c.train_settings(9).seed, 9);
        let mut p = parse("[simulation]\nstep = 0.01\n").teacher_settings();
        assert_eq!(p.step, 0.01);
        p.step = 0.02;
        assert_eq!(p, TeacherSettings::default());
    }

    #[test]
    fn partial_file_overrides_only_what_it_names() {
        let c = parse(
            "[solver]\ntolerance = 1e-8\ntime_budget_ms = 25\n\n[scenario.gate]\nlength = 2.5\n\
             [search]\nreward = \"reference\"\n[eval]\nepisodes = 20\n[train]\nepochs = 4\n",
        );
        let mut expected = Config::default();
        expected.solver.tolerance = 1e-8;
        expected.solver.time_budget = Some(Duration::from_millis(25));
        expected.scenario.mpc.pendulum.length = 2.5;
        expected.search.reward = RewardKind::Reference;
        expected.eval.episodes = 20;
        expected.train.epochs = 4;
        assert_eq!(c, expected);
        assert_eq!(c.scenario.mpc.pendulum.length, 2.5);
        // A partial teacher solver table keeps the teacher's (not [solver]'s) defaults.
        let t = parse("[collect.teacher.solver]\nverbose = true\n").teacher_settings();
        let mut expected = TeacherSettings::default();
        expected.solver.verbose = true;
        assert_eq!(t, expected);
        assert_ne!(t.solver.tolerance, SolverSettings::default().tolerance);
        assert_eq!(parse(""), Config::default());
        // Dotted keys and inline tables work too, `[scenario.start]` and the teacher's solver
        // table included.
        let dotted = parse("scenario.gate.length = 2.5\nscenario.start.px = [0, 0]\n");
        let inline = parse(
            "eval = { episodes = 3 }\nscenario = { start = { px = [0, 0] } }\n\
             collect = { teacher = { solver = { verbose = true } } }\n",
        );
        assert_eq!(dotted.scenario.mpc.pendulum.length, 2.5);
        assert_eq!(
            (dotted.scenario.start.px, inline.scenario.start.px),
            ([0.0; 2], [0.0; 2])
        );
        assert_eq!(
            (inline.eval.episodes, &inline.collect.teacher.solver),
            (3, &t.solver)
        );
    }

    /// `document | key path the error must name (`-`: none, a syntax error) | other text the
    /// message must contain | …`, one case a line (`\n` written `\n`).
    const BAD: &str = r#"
[scenario]\ndt = 0.04\nfoo = 3\n | scenario.foo | line 3 | unknown field
[bogus]\n | bogus | line 1 | unknown field
[scenario.gate]\nlenght = 2\n | scenario.gate.lenght | line 2 | length
[scenario.start]\nvelocty = [0, 1]\n | scenario.start.velocty | line 2 | unknown field
[[scenario.start]]\npx = [0, 1]\n | scenario.start[0] | line 1
[scenario]\ndt = "fast"\n | scenario.dt | line 2 | invalid type
[scenario]\nhorizon = 1.5\n | scenario.horizon | line 2
[scenario]\nhorizon = -1\n | scenario.horizon | line 2
[scenario]\nq_input = [1, 2, 3]\n | scenario.q_input | line 2 | length
\n[scenario]\nq_track = [0, 1, 2, 3, 4, 5, 6, 7, 8, "x"]\n | scenario.q_track[9] | line 3
[search]\nreward = "best"\n | search.reward | line 2 | paper
[scenario]\nweight_time = 1\n | scenario.weight_time | line 2
solver = 3\n | solver | line 1
[solver]\nverbose = "yes"\n | solver.verbose | line 2
[solver]\ntime_budget_ms = -1\n | solver.time_budget_ms | line 2 | milliseconds
[solver]\ntime_budget_ms = nan\n | solver.time_budget_ms | line 2 | milliseconds
[eval]\nepisodes = 1\nepisodes = 2\n | - | line 3 | duplicate
[eval]\nseed = 1\n[solver]\n[eval]\n | - | line 4
[scenario.gate]\nmass = 1\n[scenario.gate]\nmass = 2\n | - | line 3
[simulation]\nstep = 0.02.5\n | - | line 2
[scenario\n | - | line 1
a = 1\n\nb = = 2\n | - | line 3
[eval]\nepisodes = \n | - | line 2
[simulation]\nrecord_plans = true\n | simulation.record_plans | line 2 | unknown field
[train]\nseed = 3\n | train.seed | line 2 | unknown field
[collect.teacher]\nseed = 3\n | collect.teacher.seed | line 2 | unknown field
[collect.teacher]\nstep = 0.02\n | collect.teacher.step | line 2 | unknown field
[collect.teacher.solver]\ntolrance = 1\n | collect.teacher.solver.tolrance | line 2 | unknown
[collect.teacher.solver]\nmax_iterations = 1.5\n | collect.teacher.solver.max_iterations | line 2
[train]\nepochs = "many"\n | train.epochs | line 2
[scenario]\ndt = -0.04\n | scenario.dt | -0.04 | > 0
[scenario]\ndt = 0\n | scenario.dt | > 0
[scenario]\nhorizon = 0\n | scenario.horizon | = 0 | 1..=10000
[scenario]\nsubsteps = 9\n | scenario.substeps | 1..=8
[simulation]\nsubsteps = 0\n | simulation.substeps | 1..=8
[simulation]\nsteps = 0\n | simulation.steps | = 0 | 1..=10000000
[scenario]\ninput_lower = [21, -6, -6, -6]\n | scenario.input_lower[0] | 21 | scenario.input_upper[0] = 20
[scenario]\ninput_upper = [20, 6, -7, 6]\n | scenario.input_lower[2] | -6
[scenario]\nalpha = nan\n | scenario.alpha | nan | finite
[scenario]\nalpha = inf\n | scenario.alpha | inf
[scenario]\nalpha = -1\n | scenario.alpha | >= 0
[scenario]\nq_track = [0, 100, 100, 10, 10, 10, 10, 0, 10, -1]\n | scenario.q_track[9] | -1 | >= 0
[scenario]\ngoal = [4, 0, 2, 2, 0, 0, 0, 0, 0, 0]\n | scenario.goal | unit quaternion
[scenario]\ngoal = [4, 0, 2, 1, 0, 0, 0, 0, -inf, 0]\n | scenario.goal[8] | -inf
[scenario.gate]\nlength = 0\n | scenario.gate.length | > 0
[scenario.gate]\ndamping = -0.1\n | scenario.gate.damping | >= 0
[scenario.gate]\npivot = [nan, 0, 3]\n | scenario.gate.pivot[0] | nan
[scenario.quadrotor]\ngravity = -9.81\n | scenario.quadrotor.gravity | > 0
[scenario.start]\npx = [-1, -3]\n | scenario.start.px | lo <= hi
[scenario.start]\ntheta = [0, inf]\n | scenario.start.theta | finite
[simulation]\nstep = 0.03\n | simulation.step | 0.03 | whole number | 1.333
[simulation]\nstep = 0.08\n | simulation.step | 0.5
[simulation]\nstep = -0.02\n | simulation.step | > 0
[solver]\ntolerance = -1e-6\n | solver.tolerance | -1e-6 | > 0
[solver]\nacceptable_tolerance = 1e-9\n | solver.acceptable_tolerance | >= solver.tolerance = 1e-6
[solver]\nregularization_max = 1e-5\n | solver.regularization_max | > solver.regularization_init = 0.0001
[solver]\nkappa_mu = 1.5\n | solver.kappa_mu | (0, 1)
[solver]\ntime_budget_ms = 0\n | solver.time_budget_ms | milliseconds
[solver]\nmax_iterations = 0\n | solver.max_iterations | 1..=
[solver]\nmax_backtracks = 1001\n | solver.max_backtracks | 1..=1000
[solver]\ncorrector_threshold = nan\n | solver.corrector_threshold | nan
[collect.teacher.solver]\ntolerance = 0\n | collect.teacher.solver.tolerance | > 0
[collect.teacher.solver]\nacceptable_tolerance = 1e-5\n | collect.teacher.solver.acceptable_tolerance | >= collect.teacher.solver.tolerance = 0.0001
[search]\nsamples = 1\n | search.samples | = 1 | 2..=
[search]\nbeta0 = 0\n | search.beta0 | > 0
[search]\nsigma0 = -100\n | search.sigma0 | variance
[search]\nsigma0 = 0\n | search.sigma0 | variance
[search]\nmu0 = 5\n | search.mu0 | [0, 4.0]
[search]\niterations = 0\n | search.iterations | 1..=
[search]\nmu_tol = 0\n | search.mu_tol | > 0
[search]\nreward_tol = -1\n | search.reward_tol | >= 0
[search]\nseed = 18446744073709551615\n | search.seed | 9223372036854775807
[collect]\nsamples = 0\n | collect.samples | 1..=
[collect]\nepisodes_per_chunk = 0\n | collect.episodes_per_chunk | 1..=
[collect.teacher]\nsamples = 1\n | collect.teacher.samples | 2..=
[collect.teacher]\nbeta0 = -3\n | collect.teacher.beta0 | > 0
[collect.teacher]\nmu0 = -1\n | collect.teacher.mu0 | [0, 4.0]
[collect.teacher]\nwarm_sigma0 = 0\n | collect.teacher.warm_sigma0 | variance
[collect.teacher]\nwarm_mu_tol = 0\n | collect.teacher.warm_mu_tol | > 0
[collect.teacher]\npast_gate = nan\n | collect.teacher.past_gate | finite
[train]\nepochs = 0\n | train.epochs | 1..=1000000
[train]\nlearning_rate = 0\n | train.learning_rate | (0, 1]
[train]\nlearning_rate = 1.5\n | train.learning_rate | (0, 1]
[train]\nbatch_size = 513\n | train.batch_size | 1..=512
[train]\nvalidation_fraction = 0.6\n | train.validation_fraction | (0, 0.5]
[train]\nvalidation_fraction = 0\n | train.validation_fraction | (0, 0.5]
[eval]\nepisodes = 0\n | eval.episodes | 1..=
[estimation]\ngate = 1\n | estimation.gate | line 2 | invalid type
[estimation]\ndelay = 0.03\n | estimation.delay | 0.03 | whole number
[estimation]\ndelay = -0.02\n | estimation.delay | >= 0
[estimation.gate_estimator]\nangle_noise = 0\n | estimation.gate_estimator.angle_noise | > 0
[estimation.gate_estimator]\nreversal_count = 0\n | estimation.gate_estimator.reversal_count | 1..=50
[estimation.disturbance_estimator]\nthrust_scale_prior = -1\n | estimation.disturbance_estimator.thrust_scale_prior | > 0
[estimation.disturbance_estimator]\nbogus = 1\n | estimation.disturbance_estimator.bogus | line 2 | unknown field
"#;

    #[test]
    fn bad_input_is_rejected_naming_the_key() {
        for case in BAD.lines().filter(|l| !l.is_empty()) {
            let mut parts = case.split(" | ");
            let text = parts.next().unwrap().replace("\\n", "\n");
            let key = parts.next().unwrap();
            let (e, key) = (reject(&text), (key != "-").then_some(key));
            let msg = e.to_string();
            assert_eq!(e.key(), key, "{text:?}: {msg}");
            assert!(
                key.is_none_or(|k| msg.contains(&format!("`{k}`"))),
                "{text:?}: {msg}"
            );
            for n in parts {
                assert!(msg.contains(n), "{text:?}: {msg:?} lacks {n:?}");
            }
            assert!(!msg.contains('\n'), "multi-line message: {msg:?}");
        }
    }

    #[test]
    fn load_names_the_file() {
        let dir = std::env::temp_dir().join(format!("highmpc-config-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.toml");
        std::fs::write(&good, "[eval]\nseed = 4\n").unwrap();
        assert_eq!(Config::load(&good).unwrap().eval.seed, 4);
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "[solver]\ntolerance = 0\n").unwrap();
        let e = Config::load(&bad).unwrap_err();
        assert_eq!(e.key(), Some("solver.tolerance"));
        assert!(e.to_string().starts_with(&bad.display().to_string()), "{e}");
        let message = |file: &Path| Config::load(file).unwrap_err().to_string();
        let binary = dir.join("binary.toml");
        std::fs::write(&binary, [0xff, 0xfe, 0x00, 0x41]).unwrap();
        assert!(message(&binary).contains("UTF-8"));
        assert!(message(&dir.join("missing.toml")).contains("cannot read"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_track_table_names_a_track_or_holds_one() {
        let mg2 = Track::builtin("mg2").unwrap();
        assert_eq!(parse("[track]\nuse = \"mg2\"\n").track, Some(mg2.clone()));
        // A whole track under [track] (as `highmpc track` prints it), changed in one key:
        // the effective configuration holds it, and parses back to the same.
        let mut inline = String::from("[track]\n");
        for line in mg2.to_toml().lines() {
            inline += &format!("{}\n", line.replace("[[gate]]", "[[track.gate]]"));
        }
        let inline = inline.replace("horizon = 75", "horizon = 60");
        let cfg = parse(&inline);
        let track = cfg.track.clone().unwrap();
        assert_eq!((track.horizon, track.gates.len()), (60, 2));
        assert_eq!(track.gates, mg2.gates);
        assert_eq!(parse(&cfg.to_toml()), cfg);
        assert_eq!(Config::default().track, None);
        for (text, key) in [
            ("[track]\nuse = \"no-such-track\"\n", "track.use"),
            ("[track]\nuse = \"mg2\"\nhorizon = 60\n", "track.use"),
            ("[track]\nuse = 3\n", "track.use"),
            ("[track]\nhorizn = 3\n", "track.horizn"),
            (
                &inline.replace("horizon = 60", "horizon = 0"),
                "track.horizon",
            ),
            (
                &inline.replace("length = 2.0", "length = -1.0"),
                "track.gate[0].length",
            ),
        ] {
            let e = reject(text);
            assert_eq!(e.key(), Some(key), "{text}: {e}");
        }
    }
}
