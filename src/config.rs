//! One TOML file holding every scenario, solver, search, collection, training and evaluation
//! parameter (defaults: SPEC's, taken from the settings structs' own [`Default`]s).
//!
//! * [`Config`]: the file, one section struct per table (`\[scenario\]`, `\[simulation\]`,
//!   `\[solver\]`, `\[search\]`, `\[collect\]`, `\[train\]`, `\[eval\]`). Every key is optional: a missing
//!   key keeps its default, an unknown key or a value of the wrong type is an error.
//! * Getters convert to the settings structs the engines use ([`Config::mpc_config`],
//!   [`Config::solver_settings`], …); the structs themselves are not changed.
//! * [`Config::from_toml_str`] and [`Config::load`] parse and then [`Config::validate`]; every
//!   [`ConfigError`] names the key's full path (`solver.tolerance`), the value and what is
//!   allowed, and parse errors also the line and column.
//! * [`Config::default_toml`] is the commented default file (`highmpc config` prints it);
//!   [`Config::to_toml`] the effective configuration, for recording with a run's output.

use crate::experiments::collect::CollectSettings;
use crate::learn::mlp::{LearnError, TrainSettings, MAX_BATCH_SIZE};
use crate::model::{ModelError, Pendulum, Quadrotor};
use crate::policy::{SearchError, SearchSettings};
use crate::solver::{SolveError, SolverSettings};
use crate::task::{
    GateState, MpcConfig, RewardKind, SimConfig, State, TeacherSettings, WeightTime,
};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// Why a configuration was rejected. Every message is one line.
#[derive(Clone, Debug, PartialEq)]
pub enum ConfigError {
    /// The file could not be read (or is not UTF-8).
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's (or the decoder's) message.
        message: String,
    },
    /// The text is not TOML, or does not fit the schema (unknown key, wrong type, wrong array
    /// length, unknown variant).
    Parse {
        /// Full path of the key concerned (`scenario.dt`, `solver`, `scenario.q_track\[3\]`), when
        /// it can be located.
        key: Option<String>,
        /// 1-based line and column of the error, when known.
        position: Option<(usize, usize)>,
        /// The TOML parser's message.
        message: String,
    },
    /// A value outside its allowed range.
    Invalid {
        /// Full path of the key (`solver.tolerance`, `scenario.input_lower\[0\]`).
        key: String,
        /// The rejected value, as TOML would write it.
        value: String,
        /// What is allowed.
        expected: String,
    },
    /// An error in a file: the file and the error.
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
            ConfigError::Invalid { key, .. } => Some(key),
            ConfigError::File { source, .. } => source.key(),
        }
    }

    fn invalid(
        key: impl Into<String>,
        value: impl Into<String>,
        expected: impl Into<String>,
    ) -> Self {
        ConfigError::Invalid {
            key: key.into(),
            value: value.into(),
            expected: expected.into(),
        }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::Read { path, message } => {
                write!(f, "{}: cannot read: {message}", path.display())
            }
            ConfigError::Parse {
                key,
                position,
                message,
            } => {
                if let Some((line, column)) = position {
                    write!(f, "line {line}, column {column}: ")?;
                }
                if let Some(key) = key {
                    write!(f, "`{key}`: ")?;
                }
                write!(f, "{message}")
            }
            ConfigError::Invalid {
                key,
                value,
                expected,
            } => write!(f, "`{key}` = {value}: expected {expected}"),
            ConfigError::File { path, source } => write!(f, "{}: {source}", path.display()),
        }
    }
}

impl std::error::Error for ConfigError {}

// ---------------------------------------------------------------------------------------------
// Sections
// ---------------------------------------------------------------------------------------------

/// The whole configuration file. Every table and key is optional.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// `\[scenario\]`: the gate MPC, the quadrotor, the gate and the random starts.
    pub scenario: ScenarioSection,
    /// `\[simulation\]`: the closed loop.
    pub simulation: SimulationSection,
    /// `\[solver\]`: the interior-point NMPC solver.
    pub solver: SolverSection,
    /// `\[search\]`: Algorithm 1 at one state (`highmpc search`).
    pub search: SearchSection,
    /// `\[collect\]`: Algorithm 2's data collection and its teacher.
    pub collect: CollectSection,
    /// `\[train\]`: fitting the MLP policy.
    pub train: TrainSection,
    /// `\[eval\]`: closed-loop evaluation.
    pub eval: EvalSection,
}

/// `\[scenario\]`: the parameters of [`MpcConfig`] plus the random-start ranges.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioSection {
    /// MPC node spacing `dt` \[s\].
    pub dt: f64,
    /// MPC intervals `H` (horizon `T = H·dt`).
    pub horizon: usize,
    /// RK4 sub-steps per MPC interval (also the gate prediction's).
    pub substeps: usize,
    /// Temporal spread `α` of the High-MPC weight \[1/s²\].
    pub alpha: f64,
    /// When node `k`'s weight is evaluated.
    pub weight_time: WeightTime,
    /// Input weight diagonal `Q_u`.
    pub q_input: [f64; 4],
    /// Tracking weight diagonal `Q_tr`.
    pub q_track: [f64; 10],
    /// Terminal weight diagonal `Q_g`.
    pub q_goal: [f64; 10],
    /// Goal hover state `x_g`.
    pub goal: [f64; 10],
    /// Input lower bounds `\[c wx wy wz\]`.
    pub input_lower: [f64; 4],
    /// Input upper bounds `\[c wx wy wz\]`.
    pub input_upper: [f64; 4],
    /// `\[scenario.quadrotor\]`.
    pub quadrotor: QuadrotorSection,
    /// `\[scenario.gate\]`: the gate's pendulum.
    pub gate: GateSection,
    /// `\[scenario.start\]`: the random-start distribution.
    pub start: StartRanges,
}

/// `\[scenario.quadrotor\]`: the parameters of [`Quadrotor`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuadrotorSection {
    /// Gravity \[m/s²\].
    pub gravity: f64,
}

/// `\[scenario.gate\]`: the parameters of the gate's [`Pendulum`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateSection {
    /// Pivot position \[m\].
    pub pivot: [f64; 3],
    /// Cord length `L` \[m\].
    pub length: f64,
    /// Bob mass `m` \[kg\].
    pub mass: f64,
    /// Damping `b` \[kg/s\].
    pub damping: f64,
    /// Gravity acting on the gate \[m/s²\].
    pub gravity: f64,
}

/// `\[scenario.start\]`: the random episode start of SPEC §4 (the simulator's own
/// distribution type, so the file and the simulator cannot disagree).
pub type StartRanges = crate::task::StartDistribution;

/// `\[simulation\]`: [`SimConfig`] without `record_plans` (a per-command choice).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulationSection {
    /// Control (simulation) step \[s\]; `scenario.dt / step` must be a positive integer.
    pub step: f64,
    /// RK4 sub-steps of the plant per step.
    pub substeps: usize,
    /// Steps per episode.
    pub steps: usize,
}

/// Defines a solver table: the fields of [`SolverSettings`] (the time budget in milliseconds),
/// conversions both ways, and a [`Default`] from `$default` (so missing keys take it).
macro_rules! solver_section {
    ($(#[$doc:meta])* $name:ident, $default:expr) => {
        $(#[$doc])*
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            /// See [`SolverSettings::tolerance`].
            pub tolerance: f64,
            /// See [`SolverSettings::acceptable_tolerance`].
            pub acceptable_tolerance: f64,
            /// See [`SolverSettings::max_iterations`].
            pub max_iterations: usize,
            /// Wall-time budget per solve \[ms\]; absent: none ([`SolverSettings::time_budget`]).
            pub time_budget_ms: Option<f64>,
            /// See [`SolverSettings::mu_init`].
            pub mu_init: f64,
            /// See [`SolverSettings::mu_init_warm`].
            pub mu_init_warm: f64,
            /// See [`SolverSettings::kappa_epsilon`].
            pub kappa_epsilon: f64,
            /// See [`SolverSettings::kappa_mu`].
            pub kappa_mu: f64,
            /// See [`SolverSettings::theta_mu`].
            pub theta_mu: f64,
            /// See [`SolverSettings::tau_min`].
            pub tau_min: f64,
            /// See [`SolverSettings::armijo`].
            pub armijo: f64,
            /// See [`SolverSettings::max_backtracks`].
            pub max_backtracks: usize,
            /// See [`SolverSettings::regularization_init`].
            pub regularization_init: f64,
            /// See [`SolverSettings::regularization_max`].
            pub regularization_max: f64,
            /// See [`SolverSettings::second_order_correction`].
            pub second_order_correction: bool,
            /// See [`SolverSettings::rti_mu`].
            pub rti_mu: f64,
            /// See [`SolverSettings::rti_step`].
            pub rti_step: f64,
            /// See [`SolverSettings::corrector`].
            pub corrector: bool,
            /// See [`SolverSettings::corrector_threshold`].
            pub corrector_threshold: f64,
            /// See [`SolverSettings::verbose`].
            pub verbose: bool,
        }

        impl From<&SolverSettings> for $name {
            fn from(s: &SolverSettings) -> Self {
                Self {
                    tolerance: s.tolerance,
                    acceptable_tolerance: s.acceptable_tolerance,
                    max_iterations: s.max_iterations,
                    time_budget_ms: s.time_budget.map(|d| d.as_secs_f64() * 1e3),
                    mu_init: s.mu_init,
                    mu_init_warm: s.mu_init_warm,
                    kappa_epsilon: s.kappa_epsilon,
                    kappa_mu: s.kappa_mu,
                    theta_mu: s.theta_mu,
                    tau_min: s.tau_min,
                    armijo: s.armijo,
                    max_backtracks: s.max_backtracks,
                    regularization_init: s.regularization_init,
                    regularization_max: s.regularization_max,
                    second_order_correction: s.second_order_correction,
                    rti_mu: s.rti_mu,
                    rti_step: s.rti_step,
                    corrector: s.corrector,
                    corrector_threshold: s.corrector_threshold,
                    verbose: s.verbose,
                }
            }
        }

        impl Default for $name {
            fn default() -> Self {
                Self::from(&$default)
            }
        }

        impl $name {
            /// The table as [`SolverSettings`]. A time budget that is not a valid duration
            /// (only possible in an unvalidated configuration) becomes `None`.
            pub fn settings(&self) -> SolverSettings {
                SolverSettings {
                    tolerance: self.tolerance,
                    acceptable_tolerance: self.acceptable_tolerance,
                    max_iterations: self.max_iterations,
                    time_budget: self
                        .time_budget_ms
                        .and_then(|ms| Duration::try_from_secs_f64(ms / 1e3).ok()),
                    mu_init: self.mu_init,
                    mu_init_warm: self.mu_init_warm,
                    kappa_epsilon: self.kappa_epsilon,
                    kappa_mu: self.kappa_mu,
                    theta_mu: self.theta_mu,
                    tau_min: self.tau_min,
                    armijo: self.armijo,
                    max_backtracks: self.max_backtracks,
                    regularization_init: self.regularization_init,
                    regularization_max: self.regularization_max,
                    second_order_correction: self.second_order_correction,
                    rti_mu: self.rti_mu,
                    rti_step: self.rti_step,
                    corrector: self.corrector,
                    corrector_threshold: self.corrector_threshold,
                    verbose: self.verbose,
                }
            }
        }
    };
}

solver_section!(
    /// `\[solver\]`: the MPC solves of the closed loop and of `solve`, `search`, `bench`
    /// ([`SolverSettings`], defaults [`SolverSettings::default`]).
    SolverSection,
    SolverSettings::default()
);

solver_section!(
    /// `\[collect.teacher.solver\]`: the teacher's search solves (defaults: the teacher's,
    /// [`TeacherSettings::default`]`.solver`).
    TeacherSolverSection,
    TeacherSettings::default().solver
);

/// `\[search\]`: Algorithm 1 at one state over the 1-D decision `t_tra` ([`SearchSettings`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SearchSection {
    /// Samples per iteration `N`.
    pub samples: usize,
    /// Weight temperature `β₀`.
    pub beta0: f64,
    /// Initial mean `μ₀` of `t_tra` \[s\].
    pub mu0: f64,
    /// Initial variance `Σ₀` of `t_tra` \[s²\].
    pub sigma0: f64,
    /// Iterations `K` (the limit).
    pub iterations: usize,
    /// Reward scoring each planned trajectory.
    pub reward: RewardKind,
    /// Stop when `|mean batch reward| <= reward_tol`; absent: never.
    pub reward_tol: Option<f64>,
    /// Stop when the mean moves less than this \[s\]; absent: never.
    pub mu_tol: Option<f64>,
    /// Added to every updated variance \[s²\].
    pub covariance_floor: f64,
    /// Seed of the samples.
    pub seed: u64,
}

/// `\[collect\]`: Algorithm 2's data collection ([`CollectSettings`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CollectSection {
    /// Samples of the whole (unsharded) run.
    pub samples: usize,
    /// Episodes per chunk file.
    pub episodes_per_chunk: usize,
    /// Every this many searched steps, compare the label with a cold restart (0: never).
    pub check_every: usize,
    /// `\[collect.teacher\]`: Algorithm 1 at every step.
    pub teacher: TeacherSection,
}

/// `\[collect.teacher\]`: [`TeacherSettings`] (its step is `simulation.step`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeacherSection {
    /// Samples per iteration.
    pub samples: usize,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Stop when `|mean reward| <=` this.
    pub reward_tol: f64,
    /// Weight temperature `β₀`.
    pub beta0: f64,
    /// Cold initial mean of `t_tra` \[s\].
    pub mu0: f64,
    /// Cold initial variance of `t_tra` \[s²\].
    pub sigma0: f64,
    /// Warm-start each step's search from the previous step's result.
    pub warm: bool,
    /// Variance of a warm-started search \[s²\].
    pub warm_sigma0: f64,
    /// Mean-change stopping tolerance of a warm-started search \[s\].
    pub warm_mu_tol: f64,
    /// Past the gate (`o_x >=` this, \[m\]) the search is skipped and `t_tra = 2T` used.
    pub past_gate: f64,
    /// Reward.
    pub reward: RewardKind,
    /// `\[collect.teacher.solver\]`: the settings of the searches' MPC solves.
    pub solver: TeacherSolverSection,
}

/// `\[train\]`: [`TrainSettings`] without the seed (a command-line option).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSection {
    /// Passes over the training split.
    pub epochs: usize,
    /// Adam's step size.
    pub learning_rate: f64,
    /// Samples per mini-batch.
    pub batch_size: usize,
    /// Share of the samples held out for validation.
    pub validation_fraction: f64,
}

/// `\[eval\]`: closed-loop evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSection {
    /// Random starts per controller.
    pub episodes: usize,
    /// Seed of the starts.
    pub seed: u64,
}

// ---------------------------------------------------------------------------------------------
// Defaults: from the settings structs' own defaults, so the two cannot drift apart.
// ---------------------------------------------------------------------------------------------

impl From<&MpcConfig> for ScenarioSection {
    /// The scenario of an [`MpcConfig`], with the default start ranges.
    fn from(c: &MpcConfig) -> Self {
        Self {
            dt: c.dt,
            horizon: c.horizon,
            substeps: c.substeps,
            alpha: c.alpha,
            weight_time: c.weight_time,
            q_input: c.q_input,
            q_track: c.q_track,
            q_goal: c.q_goal,
            goal: c.goal,
            input_lower: c.input_lower,
            input_upper: c.input_upper,
            quadrotor: QuadrotorSection {
                gravity: c.quadrotor.gravity,
            },
            gate: GateSection {
                pivot: c.pendulum.pivot,
                length: c.pendulum.length,
                mass: c.pendulum.mass,
                damping: c.pendulum.damping,
                gravity: c.pendulum.gravity,
            },
            start: StartRanges::default(),
        }
    }
}

impl Default for ScenarioSection {
    fn default() -> Self {
        Self::from(&MpcConfig::default())
    }
}

impl Default for QuadrotorSection {
    fn default() -> Self {
        ScenarioSection::default().quadrotor
    }
}

impl Default for GateSection {
    fn default() -> Self {
        ScenarioSection::default().gate
    }
}

impl From<&SimConfig> for SimulationSection {
    fn from(c: &SimConfig) -> Self {
        Self {
            step: c.step,
            substeps: c.substeps,
            steps: c.steps,
        }
    }
}

impl Default for SimulationSection {
    fn default() -> Self {
        Self::from(&SimConfig::default())
    }
}

impl Default for SearchSection {
    /// [`SearchSettings::default`] (1-D) with the paper's reward.
    fn default() -> Self {
        let s = SearchSettings::default();
        Self {
            samples: s.samples,
            beta0: s.beta0,
            mu0: s.mu0.first().copied().unwrap_or(0.5),
            sigma0: s
                .sigma0
                .first()
                .and_then(|r| r.first())
                .copied()
                .unwrap_or(100.0),
            iterations: s.max_iterations,
            reward: RewardKind::Paper,
            reward_tol: s.reward_tol,
            mu_tol: s.mu_tol,
            covariance_floor: s.covariance_floor,
            seed: s.seed,
        }
    }
}

impl From<&TeacherSettings> for TeacherSection {
    fn from(t: &TeacherSettings) -> Self {
        Self {
            samples: t.samples,
            max_iterations: t.max_iterations,
            reward_tol: t.reward_tol,
            beta0: t.beta0,
            mu0: t.mu0,
            sigma0: t.sigma0,
            warm: t.warm,
            warm_sigma0: t.warm_sigma0,
            warm_mu_tol: t.warm_mu_tol,
            past_gate: t.past_gate,
            reward: t.reward,
            solver: TeacherSolverSection::from(&t.solver),
        }
    }
}

impl Default for TeacherSection {
    fn default() -> Self {
        Self::from(&TeacherSettings::default())
    }
}

impl From<&CollectSettings> for CollectSection {
    fn from(c: &CollectSettings) -> Self {
        Self {
            samples: c.samples,
            episodes_per_chunk: c.episodes_per_chunk,
            check_every: c.check_every,
            teacher: TeacherSection::from(&c.teacher),
        }
    }
}

impl Default for CollectSection {
    fn default() -> Self {
        Self::from(&CollectSettings::default())
    }
}

impl From<&TrainSettings> for TrainSection {
    fn from(t: &TrainSettings) -> Self {
        Self {
            epochs: t.epochs,
            learning_rate: t.learning_rate,
            batch_size: t.batch_size,
            validation_fraction: t.validation_fraction,
        }
    }
}

impl Default for TrainSection {
    fn default() -> Self {
        Self::from(&TrainSettings::default())
    }
}

impl Default for EvalSection {
    fn default() -> Self {
        Self {
            episodes: 500,
            seed: 0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Getters
// ---------------------------------------------------------------------------------------------

impl Config {
    /// The gate MPC's parameters.
    pub fn mpc_config(&self) -> MpcConfig {
        let s = &self.scenario;
        MpcConfig {
            dt: s.dt,
            horizon: s.horizon,
            substeps: s.substeps,
            alpha: s.alpha,
            weight_time: s.weight_time,
            q_input: s.q_input,
            q_track: s.q_track,
            q_goal: s.q_goal,
            goal: s.goal,
            input_lower: s.input_lower,
            input_upper: s.input_upper,
            quadrotor: Quadrotor {
                gravity: s.quadrotor.gravity,
            },
            pendulum: Pendulum {
                pivot: s.gate.pivot,
                length: s.gate.length,
                mass: s.gate.mass,
                damping: s.gate.damping,
                gravity: s.gate.gravity,
            },
        }
    }

    /// The closed loop's settings (`record_plans` off).
    pub fn sim_config(&self) -> SimConfig {
        SimConfig {
            step: self.simulation.step,
            substeps: self.simulation.substeps,
            steps: self.simulation.steps,
            record_plans: false,
        }
    }

    /// The random-start distribution.
    pub fn start_distribution(&self) -> crate::task::StartDistribution {
        self.scenario.start
    }

    /// The random-start ranges as configured.
    pub fn start_ranges(&self) -> &StartRanges {
        &self.scenario.start
    }

    /// A random start from `\[scenario.start\]`.
    pub fn random_start(&self, rng: &mut impl Rng) -> (State, GateState) {
        self.scenario.start.sample(rng)
    }

    /// The longest traversal time `2T = 2·horizon·dt` \[s\] (the bound of `t_tra`).
    pub fn max_traversal_time(&self) -> f64 {
        2.0 * self.scenario.horizon as f64 * self.scenario.dt
    }

    /// The settings of the closed loop's (and single) MPC solves (`\[solver\]`).
    pub fn solver_settings(&self) -> SolverSettings {
        self.solver.settings()
    }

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

    /// The reward of `highmpc search` (`search.reward`).
    pub fn search_reward(&self) -> RewardKind {
        self.search.reward
    }

    /// The teacher (`\[collect.teacher\]`, its solves `\[collect.teacher.solver\]`, stepping by
    /// `simulation.step`; seed 0 — collection seeds it per episode).
    pub fn teacher_settings(&self) -> TeacherSettings {
        let t = &self.collect.teacher;
        TeacherSettings {
            samples: t.samples,
            max_iterations: t.max_iterations,
            reward_tol: t.reward_tol,
            beta0: t.beta0,
            mu0: t.mu0,
            sigma0: t.sigma0,
            warm: t.warm,
            warm_sigma0: t.warm_sigma0,
            warm_mu_tol: t.warm_mu_tol,
            past_gate: t.past_gate,
            reward: t.reward,
            solver: t.solver.settings(),
            seed: 0,
            step: self.simulation.step,
        }
    }

    /// The data collection's settings; the command line's `samples` (when given), `seed` and
    /// `shard` override the file.
    pub fn collect_settings(
        &self,
        samples: Option<usize>,
        seed: u64,
        shard: (usize, usize),
    ) -> CollectSettings {
        CollectSettings {
            samples: samples.unwrap_or(self.collect.samples),
            seed,
            shard,
            sim: self.sim_config(),
            start: self.start_distribution(),
            episodes_per_chunk: self.collect.episodes_per_chunk,
            teacher: TeacherSettings {
                seed,
                ..self.teacher_settings()
            },
            loop_solver: self.solver_settings(),
            check_every: self.collect.check_every,
        }
    }

    /// The training settings with the command line's `seed`.
    pub fn train_settings(&self, seed: u64) -> TrainSettings {
        TrainSettings {
            epochs: self.train.epochs,
            learning_rate: self.train.learning_rate,
            batch_size: self.train.batch_size,
            validation_fraction: self.train.validation_fraction,
            seed,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Parsing, loading, writing
// ---------------------------------------------------------------------------------------------

impl Config {
    /// Parses a TOML document and validates it. Missing tables and keys keep their defaults.
    pub fn from_toml_str(text: &str) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| parse_error(text, &e))?;
        config.validate()?;
        Ok(config)
    }

    /// Reads, parses and validates a file; errors name the file.
    pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| ConfigError::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let text = String::from_utf8(bytes).map_err(|e| ConfigError::Read {
            path: path.to_path_buf(),
            message: format!("not UTF-8 text: {}", e.utf8_error()),
        })?;
        Config::from_toml_str(&text).map_err(|e| ConfigError::File {
            path: path.to_path_buf(),
            source: Box::new(e),
        })
    }

    /// The effective configuration as TOML (every key, no comments): parses back to `self`.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot write the configuration: {e}\n"))
    }
}

/// A toml error as a [`ConfigError::Parse`]: its message, position and the key its span falls
/// in (located in the document parsed with recovery, so syntax errors get a key too).
fn parse_error(text: &str, e: &toml::de::Error) -> ConfigError {
    let span = e.span();
    let key = span.as_ref().and_then(|s| {
        let (doc, _) = toml::de::DeTable::parse_recoverable(text);
        key_at(doc.get_ref(), s.start, "").or_else(|| key_in_text(text, s.clone()))
    });
    ConfigError::Parse {
        key,
        position: span.map(|s| line_column(text, s.start)),
        message: e.message().trim().replace('\n', " "),
    }
}

/// Fallback for errors at a key the parsed document does not hold (a duplicate key or table):
/// the bare key at `span` under the last table header before its line (or, on a header line,
/// the header itself).
fn key_in_text(text: &str, span: std::ops::Range<usize>) -> Option<String> {
    let bare = |s: &str| {
        !s.is_empty()
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
    };
    let header_of = |line: &str| -> Option<String> {
        let inner = line.trim().strip_prefix('[')?;
        let inner = inner.trim_start_matches('[').split(']').next()?.trim();
        let inner: String = inner.chars().filter(|c| !c.is_whitespace()).collect();
        bare(&inner).then_some(inner)
    };
    let key = text.get(span.clone())?;
    if !bare(key) {
        return None;
    }
    let before = text.get(..span.start)?;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[line_start..]
        .find('\n')
        .map_or(text.len(), |i| line_start + i);
    if let Some(h) = header_of(&text[line_start..line_end]) {
        return Some(h);
    }
    let header = text[..line_start].lines().rev().find_map(header_of);
    Some(match header {
        Some(h) => join(&h, key),
        None => key.to_string(),
    })
}

fn contains(span: &std::ops::Range<usize>, pos: usize) -> bool {
    span.contains(&pos) || (span.start == span.end && span.start == pos)
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// The deepest key of `table` whose key or value span contains byte `pos`.
fn key_at(table: &toml::de::DeTable<'_>, pos: usize, prefix: &str) -> Option<String> {
    for (k, v) in table.iter() {
        let path = join(prefix, k.get_ref());
        if let Some(found) = value_key_at(v.get_ref(), pos, &path) {
            return Some(found);
        }
        if contains(&k.span(), pos) || contains(&v.span(), pos) {
            return Some(path);
        }
    }
    None
}

/// The deepest key inside `value` (at `path`) whose span contains byte `pos`.
fn value_key_at(value: &toml::de::DeValue<'_>, pos: usize, path: &str) -> Option<String> {
    match value {
        toml::de::DeValue::Table(t) => key_at(t, pos, path),
        toml::de::DeValue::Array(a) => a.iter().enumerate().find_map(|(i, item)| {
            let item_path = format!("{path}[{i}]");
            value_key_at(item.get_ref(), pos, &item_path)
                .or_else(|| contains(&item.span(), pos).then_some(item_path))
        }),
        _ => None,
    }
}

/// 1-based line and column (in characters) of byte `pos`.
fn line_column(text: &str, pos: usize) -> (usize, usize) {
    let bytes = &text.as_bytes()[..pos.min(text.len())];
    let line_start = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let line = bytes.iter().filter(|&&b| b == b'\n').count() + 1;
    let column = bytes[line_start..]
        .iter()
        .filter(|&&b| b & 0xC0 != 0x80)
        .count()
        + 1;
    (line, column)
}

// ---------------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------------

/// A float as TOML writes it (`nan`, `inf`, `-inf`, shortest round-trip digits otherwise).
fn fmt_f64(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        format!("{v:?}")
    }
}

fn fmt_array(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| fmt_f64(*x)).collect();
    format!("[{}]", items.join(", "))
}

/// Largest integer TOML can hold.
const TOML_INT_MAX: u64 = i64::MAX as u64;

fn check(ok: bool, key: &str, value: f64, expected: &str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::invalid(key, fmt_f64(value), expected))
    }
}

fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    check(v.is_finite(), key, v, "a finite number")
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    check(v.is_finite() && v > 0.0, key, v, "a finite number > 0")
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    check(v.is_finite() && v >= 0.0, key, v, "a finite number >= 0")
}

fn count(key: &str, v: usize, lo: usize, hi: usize) -> Result<(), ConfigError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            key,
            v.to_string(),
            format!("an integer in {lo}..={hi}"),
        ))
    }
}

fn seed(key: &str, v: u64) -> Result<(), ConfigError> {
    if v <= TOML_INT_MAX {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            key,
            v.to_string(),
            format!("an integer in 0..={TOML_INT_MAX}"),
        ))
    }
}

fn each(
    key: &str,
    v: &[f64],
    f: fn(&str, f64) -> Result<(), ConfigError>,
) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        f(&format!("{key}[{i}]"), *x)?;
    }
    Ok(())
}

/// The rules of a solver table at `prefix` (`solver`, `collect.teacher.solver`), given as
/// its settings and its time budget in milliseconds.
fn validate_solver(
    prefix: &str,
    s: &SolverSettings,
    time_budget_ms: Option<f64>,
) -> Result<(), ConfigError> {
    let key = |name: &str| format!("{prefix}.{name}");
    count(&key("max_iterations"), s.max_iterations, 1, 1_000_000)?;
    count(&key("max_backtracks"), s.max_backtracks, 1, 1_000)?;
    if let Some(ms) = time_budget_ms {
        check(
            ms.is_finite() && ms > 0.0 && ms <= 1e12,
            &key("time_budget_ms"),
            ms,
            "a finite number of milliseconds in (0, 1e12], or no key for no budget",
        )?;
    }
    positive(&key("corrector_threshold"), s.corrector_threshold)?;
    s.validate().map_err(|e| match e {
        SolveError::InvalidSetting {
            field,
            value,
            expected,
        } => {
            let expected = match expected {
                ">= tolerance" => format!(">= {} = {}", key("tolerance"), fmt_f64(s.tolerance)),
                "> regularization_init" => format!(
                    "> {} = {}",
                    key("regularization_init"),
                    fmt_f64(s.regularization_init)
                ),
                other => other.to_string(),
            };
            ConfigError::invalid(key(field), fmt_f64(value), expected)
        }
        other => ConfigError::invalid(prefix, "", other.to_string()),
    })
}

/// A model error as the key `prefix.name`.
fn model_error(prefix: &str, e: ModelError) -> ConfigError {
    match e {
        ModelError::InvalidParameter {
            name,
            value,
            expected,
        } => ConfigError::invalid(format!("{prefix}.{name}"), fmt_f64(value), expected),
    }
}

/// A search-settings error, its field mapped to a key by `map`; `value` formats the key's value.
fn search_error(
    e: SearchError,
    map: impl Fn(&str) -> String,
    value: impl Fn(&str) -> Option<String>,
) -> ConfigError {
    match e {
        SearchError::InvalidSetting {
            name,
            value: v,
            expected,
        } => ConfigError::invalid(map(name), value(name).unwrap_or(v), expected),
        other => ConfigError::invalid("search", "", other.to_string()),
    }
}

impl Config {
    /// Checks every key's range and the relations between keys. Run by [`Config::from_toml_str`]
    /// and [`Config::load`]; call it again after changing a configuration in code.
    ///
    /// The rules (besides the types, checked by parsing): numbers finite; counts within the
    /// ranges below; weights, damping, `alpha` `>= 0`; times, lengths, masses, gravities,
    /// variances, tolerances `> 0`; `scenario.input_lower\[i\] < scenario.input_upper\[i\]`; start
    /// ranges `lo <= hi`; the goal quaternion of unit norm (±1e-6); `scenario.dt /
    /// simulation.step` a positive integer within 1e-9 (the closed loop shifts the MPC plan by
    /// `step/dt` nodes); initial means of `t_tra` within `\[0, 2T\]`; the solver's ranges of
    /// [`SolverSettings::validate`], the search's of [`SearchSettings::validate`], training's of
    /// [`TrainSettings::validate`]; seeds at most `i64::MAX` (TOML's integers).
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_scenario()?;
        self.validate_simulation()?;
        validate_solver(
            "solver",
            &self.solver_settings(),
            self.solver.time_budget_ms,
        )?;
        self.validate_search()?;
        self.validate_collect()?;
        self.validate_train()?;
        count("eval.episodes", self.eval.episodes, 1, 1_000_000_000)?;
        seed("eval.seed", self.eval.seed)?;
        Ok(())
    }

    fn validate_scenario(&self) -> Result<(), ConfigError> {
        let s = &self.scenario;
        positive("scenario.dt", s.dt)?;
        count("scenario.horizon", s.horizon, 1, 10_000)?;
        count("scenario.substeps", s.substeps, 1, 8)?;
        // Same rules as the integrator's own (names mapped to keys).
        Quadrotor {
            gravity: s.quadrotor.gravity,
        }
        .discretize(s.dt, s.substeps)
        .map_err(|e| model_error("scenario", e))?;
        non_negative("scenario.alpha", s.alpha)?;
        each("scenario.q_input", &s.q_input, non_negative)?;
        each("scenario.q_track", &s.q_track, non_negative)?;
        each("scenario.q_goal", &s.q_goal, non_negative)?;
        each("scenario.goal", &s.goal, finite)?;
        let qn = s.goal[3..7].iter().map(|v| v * v).sum::<f64>().sqrt();
        if (qn - 1.0).abs() > 1e-6 {
            return Err(ConfigError::invalid(
                "scenario.goal",
                fmt_array(&s.goal),
                format!(
                    "a unit quaternion in entries 3..=6 (its norm is {})",
                    fmt_f64(qn)
                ),
            ));
        }
        each("scenario.input_lower", &s.input_lower, finite)?;
        each("scenario.input_upper", &s.input_upper, finite)?;
        for i in 0..4 {
            let (lo, hi) = (s.input_lower[i], s.input_upper[i]);
            if lo >= hi {
                return Err(ConfigError::invalid(
                    format!("scenario.input_lower[{i}]"),
                    fmt_f64(lo),
                    format!("a bound below scenario.input_upper[{i}] = {}", fmt_f64(hi)),
                ));
            }
        }
        positive("scenario.quadrotor.gravity", s.quadrotor.gravity)?;
        each("scenario.gate.pivot", &s.gate.pivot, finite)?;
        self.mpc_config()
            .pendulum
            .validate()
            .map_err(|e| model_error("scenario.gate", e))?;
        let r = &s.start;
        for (name, [lo, hi]) in [
            ("px", r.px),
            ("py", r.py),
            ("pz", r.pz),
            ("velocity", r.velocity),
            ("theta", r.theta),
            ("theta_dot", r.theta_dot),
        ] {
            let key = format!("scenario.start.{name}");
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(ConfigError::invalid(
                    key,
                    fmt_array(&[lo, hi]),
                    "a range [lo, hi] of finite numbers with lo <= hi",
                ));
            }
        }
        Ok(())
    }

    fn validate_simulation(&self) -> Result<(), ConfigError> {
        let s = &self.simulation;
        positive("simulation.step", s.step)?;
        count("simulation.substeps", s.substeps, 1, 8)?;
        count("simulation.steps", s.steps, 1, 10_000_000)?;
        let dt = self.scenario.dt;
        let ratio = dt / s.step;
        let whole = ratio.round();
        if !(ratio.is_finite() && whole >= 1.0 && (ratio - whole).abs() <= 1e-9) {
            return Err(ConfigError::invalid(
                "simulation.step",
                fmt_f64(s.step),
                format!(
                    "a step that divides scenario.dt = {} into a whole number of steps \
                     (scenario.dt / simulation.step = {} must be a positive integer within 1e-9)",
                    fmt_f64(dt),
                    fmt_f64(ratio)
                ),
            ));
        }
        Ok(())
    }

    fn validate_search(&self) -> Result<(), ConfigError> {
        let s = &self.search;
        let t_max = self.max_traversal_time();
        count("search.samples", s.samples, 2, 1_000_000)?;
        positive("search.beta0", s.beta0)?;
        check(
            s.mu0.is_finite() && (0.0..=t_max).contains(&s.mu0),
            "search.mu0",
            s.mu0,
            &format!(
                "a traversal time in [0, {}] s (2·scenario.horizon·scenario.dt)",
                fmt_f64(t_max)
            ),
        )?;
        check(
            s.sigma0.is_finite() && s.sigma0 > 0.0,
            "search.sigma0",
            s.sigma0,
            "a finite variance > 0 [s²]",
        )?;
        count("search.iterations", s.iterations, 1, 1_000_000)?;
        if let Some(t) = s.reward_tol {
            non_negative("search.reward_tol", t)?;
        }
        if let Some(t) = s.mu_tol {
            positive("search.mu_tol", t)?;
        }
        positive("search.covariance_floor", s.covariance_floor)?;
        seed("search.seed", s.seed)?;
        self.search_settings().validate(1).map_err(|e| {
            search_error(
                e,
                |name| match name {
                    "max_iterations" => "search.iterations".into(),
                    other => format!("search.{other}"),
                },
                |name| match name {
                    "mu0" => Some(fmt_f64(s.mu0)),
                    "sigma0" => Some(fmt_f64(s.sigma0)),
                    _ => None,
                },
            )
        })
    }

    fn validate_collect(&self) -> Result<(), ConfigError> {
        let c = &self.collect;
        count("collect.samples", c.samples, 1, 1_000_000_000)?;
        count(
            "collect.episodes_per_chunk",
            c.episodes_per_chunk,
            1,
            1_000_000,
        )?;
        count("collect.check_every", c.check_every, 0, 1_000_000_000)?;
        let t = &c.teacher;
        let t_max = self.max_traversal_time();
        count("collect.teacher.samples", t.samples, 2, 1_000_000)?;
        count(
            "collect.teacher.max_iterations",
            t.max_iterations,
            1,
            1_000_000,
        )?;
        non_negative("collect.teacher.reward_tol", t.reward_tol)?;
        positive("collect.teacher.beta0", t.beta0)?;
        check(
            t.mu0.is_finite() && (0.0..=t_max).contains(&t.mu0),
            "collect.teacher.mu0",
            t.mu0,
            &format!(
                "a traversal time in [0, {}] s (2·scenario.horizon·scenario.dt)",
                fmt_f64(t_max)
            ),
        )?;
        check(
            t.sigma0.is_finite() && t.sigma0 > 0.0,
            "collect.teacher.sigma0",
            t.sigma0,
            "a finite variance > 0 [s²]",
        )?;
        check(
            t.warm_sigma0.is_finite() && t.warm_sigma0 > 0.0,
            "collect.teacher.warm_sigma0",
            t.warm_sigma0,
            "a finite variance > 0 [s²]",
        )?;
        positive("collect.teacher.warm_mu_tol", t.warm_mu_tol)?;
        finite("collect.teacher.past_gate", t.past_gate)?;
        validate_solver(
            "collect.teacher.solver",
            &t.solver.settings(),
            t.solver.time_budget_ms,
        )?;
        // The searches the teacher runs, cold and warm, checked like any search.
        let cold = SearchSettings {
            samples: t.samples,
            beta0: t.beta0,
            mu0: vec![t.mu0],
            sigma0: vec![vec![t.sigma0]],
            max_iterations: t.max_iterations,
            reward_tol: Some(t.reward_tol),
            mu_tol: None,
            ..SearchSettings::default()
        };
        let warm = SearchSettings {
            sigma0: vec![vec![t.warm_sigma0]],
            mu_tol: Some(t.warm_mu_tol),
            ..cold.clone()
        };
        for (settings, is_warm) in [(cold, false), (warm, true)] {
            settings.validate(1).map_err(|e| {
                search_error(
                    e,
                    |name| match (name, is_warm) {
                        ("sigma0", true) => "collect.teacher.warm_sigma0".into(),
                        ("mu_tol", _) => "collect.teacher.warm_mu_tol".into(),
                        (other, _) => format!("collect.teacher.{other}"),
                    },
                    |name| match (name, is_warm) {
                        ("mu0", _) => Some(fmt_f64(t.mu0)),
                        ("sigma0", false) => Some(fmt_f64(t.sigma0)),
                        ("sigma0", true) => Some(fmt_f64(t.warm_sigma0)),
                        _ => None,
                    },
                )
            })?;
        }
        Ok(())
    }

    fn validate_train(&self) -> Result<(), ConfigError> {
        let t = &self.train;
        count("train.epochs", t.epochs, 1, 1_000_000)?;
        check(
            t.learning_rate > 0.0 && t.learning_rate <= 1.0,
            "train.learning_rate",
            t.learning_rate,
            "a number in (0, 1]",
        )?;
        count("train.batch_size", t.batch_size, 1, MAX_BATCH_SIZE)?;
        check(
            t.validation_fraction > 0.0 && t.validation_fraction <= 0.5,
            "train.validation_fraction",
            t.validation_fraction,
            "a number in (0, 0.5]",
        )?;
        self.train_settings(0).validate().map_err(|e| match e {
            LearnError::Settings { field, message } => {
                let value = match field {
                    "epochs" => t.epochs.to_string(),
                    "learning_rate" => fmt_f64(t.learning_rate),
                    "batch_size" => t.batch_size.to_string(),
                    "validation_fraction" => fmt_f64(t.validation_fraction),
                    _ => String::new(),
                };
                ConfigError::invalid(format!("train.{field}"), value, message)
            }
            other => ConfigError::invalid("train", "", other.to_string()),
        })
    }
}

// ---------------------------------------------------------------------------------------------
// The commented default file
// ---------------------------------------------------------------------------------------------

/// One documented key: name, comment, and for an optional key without a default an example
/// value written commented out.
struct KeyDoc {
    key: &'static str,
    doc: &'static str,
    unset_example: Option<&'static str>,
}

const fn k(key: &'static str, doc: &'static str) -> KeyDoc {
    KeyDoc {
        key,
        doc,
        unset_example: None,
    }
}

const fn opt(key: &'static str, doc: &'static str, example: &'static str) -> KeyDoc {
    KeyDoc {
        key,
        doc,
        unset_example: Some(example),
    }
}

/// The keys of a solver table (`\[solver\]`, `\[collect.teacher.solver\]`).
const SOLVER_KEYS: &[KeyDoc] = &[
            k("tolerance", "KKT tolerance (scaled stationarity, defects, complementarity); finite, > 0."),
            k("acceptable_tolerance", "A solve stopped by a limit with a KKT error below this is 'acceptable'; finite, >= tolerance."),
            k("max_iterations", "Newton iteration limit per solve; integer in 1..=1000000."),
            opt("time_budget_ms", "Wall-time budget per solve [ms]; finite, in (0, 1e12]. Absent: no budget.", "20.0"),
            k("mu_init", "Initial barrier parameter on a cold start; finite, > 0."),
            k("mu_init_warm", "Initial barrier parameter on a warm start (raised to tolerance/10 if below); finite, > 0."),
            k("kappa_epsilon", "Barrier subproblem tolerance factor κ_ε; finite, > 0."),
            k("kappa_mu", "Linear barrier decrease factor κ_μ; in (0, 1)."),
            k("theta_mu", "Superlinear barrier decrease exponent θ_μ; in (1, 2)."),
            k("tau_min", "Lower limit of the fraction-to-boundary parameter τ; in (0, 1)."),
            k("armijo", "Armijo constant of the merit line search; in (0, 0.5)."),
            k("max_backtracks", "Backtracking halvings before the line search fails; integer in 1..=1000."),
            k("regularization_init", "First Hessian regularisation tried on wrong inertia; finite, > 0."),
            k("regularization_max", "Largest Hessian regularisation before giving up; finite, > regularization_init."),
            k("second_order_correction", "Try second-order corrections when the full step is rejected; true or false."),
            k("rti_mu", "Barrier parameter held during real-time iterations; finite, > 0."),
            k("rti_step", "Step length of a real-time iteration; in (0, 1]."),
            k("corrector", "Mehrotra's second-order corrector near the solution; true or false."),
            k("corrector_threshold", "Scaled KKT error below which the corrector is used; finite, > 0."),
            k("verbose", "Print one line per Newton iteration to standard error; true or false."),
];

/// Every table of the file, in order: its path, its comment, its keys.
const SECTIONS: &[(&str, &str, &[KeyDoc])] = &[
    (
        "scenario",
        "The gate MPC (SPEC §1–3): time grid, cost, input bounds.",
        &[
            k("dt", "MPC node spacing dt [s]; finite, > 0."),
            k("horizon", "MPC intervals H (horizon T = H·dt) [-]; integer in 1..=10000."),
            k("substeps", "RK4 sub-steps per MPC interval (also for the gate prediction); integer in 1..=8."),
            k("alpha", "Temporal spread α of the High-MPC weight w_k = exp(-α (t_k - t_tra)²) [1/s²]; finite, >= 0."),
            k("weight_time", "Time at which node k's weight is evaluated: \"node\" (t_k = k·dt, SPEC) or \"one_step_early\" ((k-1)·dt, reference code)."),
            k("q_input", "Input weight diagonal Q_u for [c wx wy wz]; 4 entries, finite, >= 0."),
            k("q_track", "Tracking weight diagonal Q_tr for [px py pz qw qx qy qz vx vy vz]; 10 entries, finite, >= 0."),
            k("q_goal", "Terminal weight diagonal Q_g for [px py pz qw qx qy qz vx vy vz]; 10 entries, finite, >= 0."),
            k("goal", "Goal hover state x_g = [px py pz qw qx qy qz vx vy vz] [m, -, m/s]; finite, unit quaternion."),
            k("input_lower", "Input lower bounds [c wx wy wz] [m/s², rad/s]; finite, each < its upper bound."),
            k("input_upper", "Input upper bounds [c wx wy wz] [m/s², rad/s]; finite."),
        ],
    ),
    (
        "scenario.quadrotor",
        "The quadrotor (SPEC §1).",
        &[k("gravity", "Gravity g acting on the quadrotor (hover thrust) [m/s²]; finite, > 0.")],
    ),
    (
        "scenario.gate",
        "The swinging gate, a damped pendulum swinging in the y-z plane (SPEC §2).",
        &[
            k("pivot", "Pivot position P = [x y z] [m]; finite. The gate plane is x = pivot[0]."),
            k("length", "Cord length L [m]; finite, > 0."),
            k("mass", "Bob mass m [kg]; finite, > 0."),
            k("damping", "Damping b [kg/s]; finite, >= 0."),
            k("gravity", "Gravity acting on the gate [m/s²]; finite, > 0."),
        ],
    ),
    (
        "scenario.start",
        "Random episode start (SPEC §4), each coordinate uniform on [lo, hi); lo = hi fixes it.\n\
         The quaternion is always normalise(U[0,1]^4).",
        &[
            k("px", "Quadrotor x position range [lo, hi] [m]; finite, lo <= hi."),
            k("py", "Quadrotor y position range [lo, hi] [m]; finite, lo <= hi."),
            k("pz", "Quadrotor z position range [lo, hi] [m]; finite, lo <= hi."),
            k("velocity", "Range of each velocity component [lo, hi] [m/s]; finite, lo <= hi."),
            k("theta", "Gate angle θ range [lo, hi] [rad] (default ±0.8π); finite, lo <= hi."),
            k("theta_dot", "Gate rate θ̇ range [lo, hi] [rad/s] (default ±0.1π); finite, lo <= hi."),
        ],
    ),
    (
        "simulation",
        "The closed loop (SPEC §4): the MPC is re-solved every step, its first input held.",
        &[
            k("step", "Control/simulation step [s]; finite, > 0, and scenario.dt / step a positive integer (within 1e-9)."),
            k("substeps", "RK4 sub-steps of the plant per step; integer in 1..=8."),
            k("steps", "Steps per episode (episode length = steps·step); integer in 1..=10000000."),
        ],
    ),
    (
        "solver",
        "The interior-point NMPC solver: the closed loop's solves (collection, evaluation) and\n\
         those of solve, search and bench.",
        SOLVER_KEYS,
    ),
    (
        "search",
        "Algorithm 1 at one state (highmpc search): z = t_tra ~ N(mu, sigma), clipped to [0, 2T].",
        &[
            k("samples", "Samples per iteration N; integer in 2..=1000000."),
            k("beta0", "Weight temperature β0 (the worst sample weighs exp(-β0) of the best); finite, > 0."),
            k("mu0", "Initial mean μ0 of t_tra [s]; in [0, 2T] (2T = 2·horizon·dt)."),
            k("sigma0", "Initial variance Σ0 of t_tra [s²]; finite, > 0."),
            k("iterations", "Iterations K (the limit); integer in 1..=1000000."),
            k("reward", "Reward of a planned trajectory: \"paper\" (SPEC §5) or \"reference\" (the reference code's)."),
            opt("reward_tol", "Stop when |mean batch reward| <= reward_tol; finite, >= 0. Absent: never.", "0.001"),
            opt("mu_tol", "Stop when the mean moves less than mu_tol [s]; finite, > 0. Absent: never.", "0.005"),
            k("covariance_floor", "Added to every updated variance to keep it positive [s²]; finite, > 0."),
            k("seed", "Seed of the samples (the command line's --seed overrides it); integer in 0..=2^63-1."),
        ],
    ),
    (
        "collect",
        "Algorithm 2's data collection (SPEC §6): random episodes, the teacher at every step.\n\
         The seed and the shard are command-line options; --samples overrides samples.",
        &[
            k("samples", "Samples of the whole (unsharded) run; integer in 1..=1000000000."),
            k("episodes_per_chunk", "Episodes per chunk file (part of what makes runs comparable); integer in 1..=1000000."),
            k("check_every", "Every this many searched steps, compare the label with a cold restart (0: never); integer >= 0."),
        ],
    ),
    (
        "collect.teacher",
        "The teacher: Algorithm 1 at every control step (its solves: [collect.teacher.solver]; its step:\n\
         simulation.step). Also the high-search controller of evaluation.",
        &[
            k("samples", "Samples per iteration; integer in 2..=1000000."),
            k("max_iterations", "Iteration limit; integer in 1..=1000000."),
            k("reward_tol", "Stop when |mean reward| <= this; finite, >= 0."),
            k("beta0", "Weight temperature β0; finite, > 0."),
            k("mu0", "Cold initial mean of t_tra [s]; in [0, 2T]."),
            k("sigma0", "Cold initial variance of t_tra [s²]; finite, > 0."),
            k("warm", "Start each step's search from the previous step's result and plan; true or false."),
            k("warm_sigma0", "Variance of a warm-started search [s²]; finite, > 0."),
            k("warm_mu_tol", "Stop a warm-started search when the mean moves less than this [s]; finite, > 0."),
            k("past_gate", "Past the gate (observation o_x >= this [m]) skip the search and use t_tra = 2T; finite."),
            k("reward", "Reward: \"paper\" or \"reference\"."),
        ],
    ),
    (
        "collect.teacher.solver",
        "The teacher's search solves: the same keys as [solver], missing keys taking the\n\
         teacher's defaults (looser tolerance and iteration limit than [solver]'s).",
        SOLVER_KEYS,
    ),
    (
        "train",
        "Fitting the MLP policy 9 -> 32 -> 32 -> 1 (Adam, MSE); the seed is a command-line option.",
        &[
            k("epochs", "Passes over the training split; integer in 1..=1000000."),
            k("learning_rate", "Adam's step size; in (0, 1]."),
            k("batch_size", "Samples per mini-batch; integer in 1..=512."),
            k("validation_fraction", "Share of the samples held out for validation and choosing the best epoch; in (0, 0.5]."),
        ],
    ),
    (
        "eval",
        "Closed-loop evaluation of controllers from the same random starts.",
        &[
            k("episodes", "Random starts per controller; integer in 1..=1000000000."),
            k("seed", "Seed of the starts; integer in 0..=2^63-1."),
        ],
    ),
];

/// A float in a form that reads well and parses back to the same bits.
fn toml_float(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && v != 0.0 && !(1e-3..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        fmt_f64(v)
    }
}

/// A value as inline TOML (floats through [`toml_float`]).
fn toml_value(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(f) => toml_float(*f),
        toml::Value::Array(a) => {
            let items: Vec<String> = a.iter().map(toml_value).collect();
            format!("[{}]", items.join(", "))
        }
        other => other.to_string(),
    }
}

impl Config {
    /// The default configuration file: every key with its default value and a comment (meaning,
    /// unit, allowed range). Parses back to exactly [`Config::default`].
    pub fn default_toml() -> String {
        let table = toml::Table::try_from(Config::default()).unwrap_or_default();
        let mut out = String::from(
            "# highmpc configuration (defaults: SPEC.md). Every table and key is optional: a\n\
             # missing key keeps the default shown here; unknown keys are errors.\n\
             # `highmpc config` prints this file; `highmpc config --check FILE` validates one.\n",
        );
        for (path, doc, keys) in SECTIONS {
            let section = path
                .split('.')
                .try_fold(&table, |t, p| t.get(p).and_then(toml::Value::as_table));
            out.push('\n');
            for line in doc.lines() {
                out.push_str(&format!("# {}\n", line.trim()));
            }
            out.push_str(&format!("[{path}]\n"));
            for key in *keys {
                for line in key.doc.lines() {
                    out.push_str(&format!("# {}\n", line.trim()));
                }
                match (section.and_then(|s| s.get(key.key)), key.unset_example) {
                    (Some(v), _) => out.push_str(&format!("{} = {}\n", key.key, toml_value(v))),
                    (None, Some(example)) => out.push_str(&format!("# {} = {example}\n", key.key)),
                    (None, None) => {}
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::random_start;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn parse(text: &str) -> Config {
        Config::from_toml_str(text).unwrap_or_else(|e| panic!("{text:?}: {e}"))
    }

    fn reject(text: &str) -> ConfigError {
        match Config::from_toml_str(text) {
            Ok(_) => panic!("accepted: {text:?}"),
            Err(e) => e,
        }
    }

    #[test]
    fn default_toml_parses_to_default() {
        let text = Config::default_toml();
        assert_eq!(parse(&text), Config::default());
        Config::default().validate().unwrap();
    }

    #[test]
    fn default_toml_documents_every_key() {
        // Every leaf of the serialised default has a documented entry, in its table.
        let table = toml::Table::try_from(Config::default()).unwrap();
        fn leaves(t: &toml::Table, prefix: &str, out: &mut Vec<String>) {
            for (k, v) in t {
                let p = join(prefix, k);
                match v.as_table() {
                    Some(sub) => leaves(sub, &p, out),
                    None => out.push(p),
                }
            }
        }
        let mut all = Vec::new();
        leaves(&table, "", &mut all);
        let documented: Vec<String> = SECTIONS
            .iter()
            .flat_map(|(s, _, keys)| keys.iter().map(move |k| format!("{s}.{}", k.key)))
            .collect();
        for key in &all {
            assert!(documented.contains(key), "undocumented key {key}");
        }
        // Every documented key is real: the optional ones parse with their example value.
        for (section, _, keys) in SECTIONS {
            for key in keys.iter() {
                if let Some(ex) = key.unset_example {
                    parse(&format!("[{section}]\n{} = {ex}\n", key.key));
                } else {
                    assert!(
                        all.contains(&format!("{section}.{}", key.key)),
                        "{section}.{}",
                        key.key
                    );
                }
            }
        }
        // Each key line is preceded by a comment.
        let text = Config::default_toml();
        let lines: Vec<&str> = text.lines().collect();
        for (i, l) in lines.iter().enumerate() {
            if l.contains(" = ") && !l.starts_with('#') {
                assert!(lines[i - 1].starts_with("# "), "no comment before {l}");
            }
        }
    }

    #[test]
    fn to_toml_round_trips() {
        let d = Config::default();
        assert_eq!(parse(&d.to_toml()), d);
        let mut c = Config::default();
        c.scenario.alpha = 1.0 / 3.0;
        c.scenario.weight_time = WeightTime::OneStepEarly;
        c.scenario.gate.damping = 1e-300;
        c.scenario.start.theta = [0.5, 0.5];
        c.solver.time_budget_ms = Some(12.5);
        c.solver.regularization_max = 1e300;
        c.solver.verbose = true;
        c.search.reward = RewardKind::Reference;
        c.search.reward_tol = Some(0.0);
        c.search.mu_tol = Some(1e-7);
        c.search.seed = i64::MAX as u64;
        c.collect.teacher.warm = false;
        c.eval.episodes = 7;
        c.validate().unwrap();
        let text = c.to_toml();
        assert_eq!(parse(&text), c, "{text}");
    }

    #[test]
    fn getters_equal_the_structs_defaults() {
        let c = Config::default();
        assert_eq!(c.mpc_config(), MpcConfig::default());
        assert_eq!(c.sim_config(), SimConfig::default());
        assert_eq!(c.solver_settings(), SolverSettings::default());
        assert_eq!(c.teacher_settings(), TeacherSettings::default());
        assert_eq!(c.train_settings(0), TrainSettings::default());
        assert_eq!(
            c.collect_settings(None, 0, (0, 1)),
            CollectSettings::default()
        );
        let s = c.search_settings();
        assert_eq!(s, SearchSettings::default());
        assert_eq!(
            (s.samples, s.beta0, s.mu0, s.sigma0, s.max_iterations),
            (30, 3.0, vec![0.5], vec![vec![100.0]], 15)
        );
        assert_eq!(c.search_reward(), RewardKind::Paper);
        assert_eq!((c.eval.episodes, c.eval.seed), (500, 0));
        assert_eq!(c.max_traversal_time(), 4.0);
        // Command-line values override the file.
        let cs = c.collect_settings(Some(10), 7, (1, 4));
        assert_eq!(
            (cs.samples, cs.seed, cs.shard, cs.teacher.seed),
            (10, 7, (1, 4), 7)
        );
        assert_eq!(c.train_settings(9).seed, 9);
    }

    #[test]
    fn default_start_ranges_draw_like_random_start() {
        let c = Config::default();
        let mut a = ChaCha8Rng::seed_from_u64(3);
        let mut b = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..1000 {
            assert_eq!(c.random_start(&mut a), random_start(&mut b));
        }
        // A fixed coordinate leaves the others' draws unchanged.
        let mut fixed = c.clone();
        fixed.scenario.start.theta = [0.25, 0.25];
        let mut a = ChaCha8Rng::seed_from_u64(5);
        let mut b = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..100 {
            let (qa, ga) = fixed.random_start(&mut a);
            let (qb, gb) = random_start(&mut b);
            assert_eq!(qa, qb);
            assert_eq!((ga[0], ga[1]), (0.25, gb[1]));
        }
    }

    #[test]
    fn partial_file_overrides_only_what_it_names() {
        let c = parse(
            "[solver]\ntolerance = 1e-8\ntime_budget_ms = 25\n\n[scenario.gate]\nlength = 2.5\n\
             [search]\nreward = \"reference\"\n[eval]\nepisodes = 20\n",
        );
        let mut expected = Config::default();
        expected.solver.tolerance = 1e-8;
        expected.solver.time_budget_ms = Some(25.0);
        expected.scenario.gate.length = 2.5;
        expected.search.reward = RewardKind::Reference;
        expected.eval.episodes = 20;
        assert_eq!(c, expected);
        assert_eq!(
            c.solver_settings().time_budget,
            Some(Duration::from_millis(25))
        );
        assert_eq!(c.mpc_config().pendulum.length, 2.5);
        // A partial teacher solver table keeps the teacher's (not [solver]'s) defaults.
        let t = parse("[collect.teacher.solver]\nverbose = true\n").teacher_settings();
        let mut expected = TeacherSettings::default();
        expected.solver.verbose = true;
        assert_eq!(t, expected);
        assert_ne!(t.solver.tolerance, SolverSettings::default().tolerance);
        assert_eq!(parse(""), Config::default());
        // Dotted keys and inline tables work too.
        assert_eq!(
            parse("scenario.gate.length = 2.5\n").scenario.gate.length,
            2.5
        );
        assert_eq!(parse("eval = { episodes = 3 }\n").eval.episodes, 3);
    }

    /// (document, key path the error must name, other text the message must contain).
    const BAD: &[(&str, &str, &[&str])] = &[
        // Schema errors: key path and line.
        (
            "[scenario]\ndt = 0.04\nfoo = 3\n",
            "scenario.foo",
            &["line 3", "unknown field"],
        ),
        ("[bogus]\n", "bogus", &["line 1", "unknown field"]),
        (
            "[scenario.gate]\nlenght = 2\n",
            "scenario.gate.lenght",
            &["line 2", "length"],
        ),
        (
            "[scenario]\ndt = \"fast\"\n",
            "scenario.dt",
            &["line 2", "invalid type"],
        ),
        (
            "[scenario]\nhorizon = 1.5\n",
            "scenario.horizon",
            &["line 2"],
        ),
        (
            "[scenario]\nhorizon = -1\n",
            "scenario.horizon",
            &["line 2"],
        ),
        (
            "[scenario]\nq_input = [1, 2, 3]\n",
            "scenario.q_input",
            &["line 2", "length"],
        ),
        (
            "\n[scenario]\nq_track = [0, 1, 2, 3, 4, 5, 6, 7, 8, \"x\"]\n",
            "scenario.q_track[9]",
            &["line 3"],
        ),
        (
            "[search]\nreward = \"best\"\n",
            "search.reward",
            &["line 2", "paper"],
        ),
        (
            "[scenario]\nweight_time = 1\n",
            "scenario.weight_time",
            &["line 2"],
        ),
        ("solver = 3\n", "solver", &["line 1"]),
        (
            "[solver]\nverbose = \"yes\"\n",
            "solver.verbose",
            &["line 2"],
        ),
        (
            "[eval]\nepisodes = 1\nepisodes = 2\n",
            "eval.episodes",
            &["line 3"],
        ),
        ("[eval]\nseed = 1\n[solver]\n[eval]\n", "eval", &["line 4"]),
        (
            "[scenario.gate]\nmass = 1\n[scenario.gate]\nmass = 2\n",
            "scenario.gate",
            &["line 3"],
        ),
        (
            "[simulation]\nstep = 0.02.5\n",
            "simulation.step",
            &["line 2"],
        ),
        // Range errors: key path, value, what is allowed.
        ("[scenario]\ndt = -0.04\n", "scenario.dt", &["-0.04", "> 0"]),
        ("[scenario]\ndt = 0\n", "scenario.dt", &["> 0"]),
        (
            "[scenario]\nhorizon = 0\n",
            "scenario.horizon",
            &["= 0", "1..=10000"],
        ),
        (
            "[scenario]\nsubsteps = 9\n",
            "scenario.substeps",
            &["1..=8"],
        ),
        (
            "[simulation]\nsubsteps = 0\n",
            "simulation.substeps",
            &["1..=8"],
        ),
        (
            "[simulation]\nsteps = 0\n",
            "simulation.steps",
            &["= 0", "1..=10000000"],
        ),
        (
            "[scenario]\ninput_lower = [21, -6, -6, -6]\n",
            "scenario.input_lower[0]",
            &["21", "input_upper[0] = 20"],
        ),
        (
            "[scenario]\ninput_upper = [20, 6, -7, 6]\n",
            "scenario.input_lower[2]",
            &["-6"],
        ),
        (
            "[scenario]\nalpha = nan\n",
            "scenario.alpha",
            &["nan", "finite"],
        ),
        ("[scenario]\nalpha = inf\n", "scenario.alpha", &["inf"]),
        ("[scenario]\nalpha = -1\n", "scenario.alpha", &[">= 0"]),
        (
            "[scenario]\nq_track = [0, 100, 100, 10, 10, 10, 10, 0, 10, -1]\n",
            "scenario.q_track[9]",
            &["-1", ">= 0"],
        ),
        (
            "[scenario]\ngoal = [4, 0, 2, 2, 0, 0, 0, 0, 0, 0]\n",
            "scenario.goal",
            &["unit quaternion"],
        ),
        (
            "[scenario]\ngoal = [4, 0, 2, 1, 0, 0, 0, 0, -inf, 0]\n",
            "scenario.goal[8]",
            &["-inf"],
        ),
        (
            "[scenario.gate]\nlength = 0\n",
            "scenario.gate.length",
            &["> 0"],
        ),
        (
            "[scenario.gate]\ndamping = -0.1\n",
            "scenario.gate.damping",
            &[">= 0"],
        ),
        (
            "[scenario.gate]\npivot = [nan, 0, 3]\n",
            "scenario.gate.pivot[0]",
            &["nan"],
        ),
        (
            "[scenario.quadrotor]\ngravity = -9.81\n",
            "scenario.quadrotor.gravity",
            &["> 0"],
        ),
        (
            "[scenario.start]\npx = [-1, -3]\n",
            "scenario.start.px",
            &["lo <= hi"],
        ),
        (
            "[scenario.start]\ntheta = [0, inf]\n",
            "scenario.start.theta",
            &["finite"],
        ),
        (
            "[simulation]\nstep = 0.03\n",
            "simulation.step",
            &["0.03", "whole number", "1.333"],
        ),
        ("[simulation]\nstep = 0.08\n", "simulation.step", &["0.5"]),
        ("[simulation]\nstep = -0.02\n", "simulation.step", &["> 0"]),
        (
            "[solver]\ntolerance = -1e-6\n",
            "solver.tolerance",
            &["-1e-6", "> 0"],
        ),
        (
            "[solver]\nacceptable_tolerance = 1e-9\n",
            "solver.acceptable_tolerance",
            &[">= solver.tolerance"],
        ),
        ("[solver]\nkappa_mu = 1.5\n", "solver.kappa_mu", &["(0, 1)"]),
        (
            "[solver]\ntime_budget_ms = 0\n",
            "solver.time_budget_ms",
            &["milliseconds"],
        ),
        (
            "[solver]\nmax_iterations = 0\n",
            "solver.max_iterations",
            &["1..="],
        ),
        (
            "[solver]\ncorrector_threshold = nan\n",
            "solver.corrector_threshold",
            &["nan"],
        ),
        (
            "[collect.teacher.solver]\ntolerance = 0\n",
            "collect.teacher.solver.tolerance",
            &["> 0"],
        ),
        (
            "[collect.teacher.solver]\nmax_iterations = 1.5\n",
            "collect.teacher.solver.max_iterations",
            &["line 2"],
        ),
        (
            "[search]\nsamples = 1\n",
            "search.samples",
            &["= 1", "2..="],
        ),
        ("[search]\nbeta0 = 0\n", "search.beta0", &["> 0"]),
        ("[search]\nsigma0 = -100\n", "search.sigma0", &["variance"]),
        ("[search]\nsigma0 = 0\n", "search.sigma0", &["variance"]),
        ("[search]\nmu0 = 5\n", "search.mu0", &["[0, 4.0]"]),
        ("[search]\niterations = 0\n", "search.iterations", &["1..="]),
        ("[search]\nmu_tol = 0\n", "search.mu_tol", &["> 0"]),
        (
            "[search]\nseed = 18446744073709551615\n",
            "search.seed",
            &["9223372036854775807"],
        ),
        ("[collect]\nsamples = 0\n", "collect.samples", &["1..="]),
        (
            "[collect]\nepisodes_per_chunk = 0\n",
            "collect.episodes_per_chunk",
            &["1..="],
        ),
        (
            "[collect.teacher]\nsamples = 1\n",
            "collect.teacher.samples",
            &["2..="],
        ),
        (
            "[collect.teacher]\nbeta0 = -3\n",
            "collect.teacher.beta0",
            &["> 0"],
        ),
        (
            "[collect.teacher]\nwarm_sigma0 = 0\n",
            "collect.teacher.warm_sigma0",
            &["variance"],
        ),
        (
            "[collect.teacher]\nwarm_mu_tol = 0\n",
            "collect.teacher.warm_mu_tol",
            &["> 0"],
        ),
        (
            "[collect.teacher]\npast_gate = nan\n",
            "collect.teacher.past_gate",
            &["finite"],
        ),
        ("[train]\nepochs = 0\n", "train.epochs", &["1..=1000000"]),
        (
            "[train]\nlearning_rate = 0\n",
            "train.learning_rate",
            &["(0, 1]"],
        ),
        (
            "[train]\nlearning_rate = 1.5\n",
            "train.learning_rate",
            &["(0, 1]"],
        ),
        (
            "[train]\nbatch_size = 513\n",
            "train.batch_size",
            &["1..=512"],
        ),
        (
            "[train]\nvalidation_fraction = 0.6\n",
            "train.validation_fraction",
            &["(0, 0.5]"],
        ),
        (
            "[train]\nvalidation_fraction = 0\n",
            "train.validation_fraction",
            &["(0, 0.5]"],
        ),
        ("[eval]\nepisodes = 0\n", "eval.episodes", &["1..="]),
    ];

    #[test]
    fn bad_input_is_rejected_naming_the_key() {
        for (text, key, needles) in BAD {
            let e = reject(text);
            let msg = e.to_string();
            assert_eq!(e.key(), Some(*key), "{text:?}: {msg}");
            assert!(msg.contains(&format!("`{key}`")), "{text:?}: {msg}");
            for n in needles.iter() {
                assert!(msg.contains(n), "{text:?}: {msg:?} lacks {n:?}");
            }
            assert!(!msg.contains('\n'), "multi-line message: {msg:?}");
        }
    }

    #[test]
    fn syntax_errors_give_the_line() {
        for (text, line) in [
            ("[scenario\n", 1),
            ("a = 1\n\nb = = 2\n", 3),
            ("[eval]\nepisodes = \n", 2),
        ] {
            let msg = reject(text).to_string();
            assert!(msg.contains(&format!("line {line}")), "{text:?}: {msg}");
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
        let binary = dir.join("binary.toml");
        std::fs::write(&binary, [0xff, 0xfe, 0x00, 0x41]).unwrap();
        assert!(Config::load(&binary)
            .unwrap_err()
            .to_string()
            .contains("UTF-8"));
        let missing = dir.join("missing.toml");
        assert!(Config::load(&missing)
            .unwrap_err()
            .to_string()
            .contains("cannot read"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn random_and_truncated_bytes_never_panic() {
        let text = Config::default_toml();
        let bytes = text.as_bytes();
        // Every truncation (lossy-decoded where a character is cut).
        for n in 0..=bytes.len() {
            let t = String::from_utf8_lossy(&bytes[..n]);
            let _ = Config::from_toml_str(&t);
        }
        // Random mutations of the default file and random strings over a TOML-ish alphabet.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let alphabet = b"[]{}=.,\"'#\n \t0123456789+-_eEinfatrscdol";
        for _ in 0..3000 {
            let mut b = bytes.to_vec();
            for _ in 0..rng.random_range(1..8) {
                let i = rng.random_range(0..b.len());
                match rng.random_range(0..3) {
                    0 => b[i] = rng.random(),
                    1 => {
                        b.remove(i);
                    }
                    _ => b.insert(i, alphabet[rng.random_range(0..alphabet.len())]),
                }
            }
            let _ = Config::from_toml_str(&String::from_utf8_lossy(&b));
            let len = rng.random_range(0..200);
            let s: Vec<u8> = (0..len)
                .map(|_| alphabet[rng.random_range(0..alphabet.len())])
                .collect();
            let _ = Config::from_toml_str(&String::from_utf8_lossy(&s));
            let raw: Vec<u8> = (0..len).map(|_| rng.random()).collect();
            let _ = Config::from_toml_str(&String::from_utf8_lossy(&raw));
        }
    }
}
