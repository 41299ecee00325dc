//! A track: several moving gates flown through in order, one traversal time per gate ahead
//! (the decision vector `z = (t_1, …, t_m)`), then a goal.
//!
//! A track is data ([`Track`], read from TOML like the configuration and validated field by
//! field). Each gate is a swinging pendulum (the single gate of the paper is the one-gate track,
//! [`Track::single_gate`]) or a gate sliding back and forth along a line in its plane. The MPC
//! of a track ([`TrackMpc`]) puts one weight bump per gate ahead into the cost the solver
//! already knows, through the blended reference of [`mpc`]; [`search`] runs Algorithm 1 over
//! the vector of traversal times; [`sim`] flies the track in closed loop.

pub mod mpc;
pub mod search;
pub mod sensitivity;
pub mod sim;
pub mod smooth_reward;

pub use mpc::{track_reward, BatchSolve, TrackMpc, TrackWeighting};
pub use search::{
    multi_start_search, track_search, MultiStartResult, StartRecord, TrackRewardOracle,
    TrackSearchSettings,
};
pub use sim::{
    run_track_episode, CountdownPolicy, GateCrossing, HeuristicPolicy, StandardPolicy,
    TrackDecision, TrackEpisode, TrackLoop, TrackPolicy,
};

use super::mpc::{GateState, MpcConfig, State};
use super::sim::StartDistribution;
use crate::model::Pendulum;
use crate::param::{each, finite, fmt_f64, non_negative, positive, ParamError};
use nalgebra::{Matrix2, SMatrix, Vector3};
use rand::Rng;

/// The mirror image of a quadrotor state in the plane `y = 0`: `y`, `v_y` and the
/// quaternion's `x` and `z` parts change sign (roll and yaw do, pitch does not).
pub fn mirror_quad(quad: &State) -> State {
    let mut m = *quad;
    for i in [1, 4, 6, 8] {
        m[i] = -m[i];
    }
    m
}

/// Most gates the MPC looks ahead to (the length of the decision vector).
pub const MAX_GATES_AHEAD: usize = 4;

/// One gate of a track.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TrackGate {
    /// A gate hanging from a damped pendulum swinging in the y–z plane: state `(θ, θ̇)`.
    Pendulum {
        /// Pivot `[x y z]` \[m\]; finite. The gate plane is `x = pivot[0]`.
        pivot: [f64; 3],
        /// Cord length \[m\]; finite, > 0.
        length: f64,
        /// Bob mass \[kg\]; finite, > 0.
        mass: f64,
        /// Damping \[kg/s\]; finite, >= 0.
        damping: f64,
        /// Gravity acting on the gate \[m/s²\]; finite, > 0.
        gravity: f64,
        /// Range `[lo, hi]` the initial angle is drawn from \[rad\].
        theta: [f64; 2],
        /// Range `[lo, hi]` the initial rate is drawn from \[rad/s\].
        theta_dot: [f64; 2],
    },
    /// An upright gate sliding along a line in its plane at a constant speed, reversing at
    /// the ends of its travel: state `(s, ṡ)`, the offset from `center` along `direction`.
    Linear {
        /// Centre of the travel `[x y z]` \[m\]; finite. The gate plane is `x = center[0]`.
        center: [f64; 3],
        /// Direction of motion `[dx dy dz]`, in the gate plane (`dx = 0`), not zero.
        direction: [f64; 3],
        /// Speed \[m/s\]; finite, >= 0.
        speed: f64,
        /// Half-length of the travel \[m\]: the gate reverses at `|s| = travel`; finite, > 0.
        travel: f64,
        /// Range `[lo, hi]` the initial offset `s` is drawn from, inside `[−travel, travel]`
        /// \[m\]; the initial direction of motion is drawn with equal odds.
        offset: [f64; 2],
    },
}

impl TrackGate {
    /// A pendulum gate from `pendulum` whose initial state is drawn from `theta`, `theta_dot`.
    pub fn pendulum(pendulum: &Pendulum, theta: [f64; 2], theta_dot: [f64; 2]) -> Self {
        TrackGate::Pendulum {
            pivot: pendulum.pivot,
            length: pendulum.length,
            mass: pendulum.mass,
            damping: pendulum.damping,
            gravity: pendulum.gravity,
            theta,
            theta_dot,
        }
    }

    /// The pendulum of a pendulum gate.
    pub fn as_pendulum(&self) -> Option<Pendulum> {
        match *self {
            TrackGate::Pendulum {
                pivot,
                length,
                mass,
                damping,
                gravity,
                ..
            } => Some(Pendulum {
                pivot,
                length,
                mass,
                damping,
                gravity,
            }),
            TrackGate::Linear { .. } => None,
        }
    }

    /// The x coordinate of the gate plane.
    pub fn plane(&self) -> f64 {
        match self {
            TrackGate::Pendulum { pivot, .. } => pivot[0],
            TrackGate::Linear { center, .. } => center[0],
        }
    }

    fn unit_direction(direction: &[f64; 3]) -> Vector3<f64> {
        let d = Vector3::from(*direction);
        d / d.norm().max(1e-300)
    }

    /// One step of `dt` (RK4 with `substeps` sub-steps for a pendulum; exact for a slider).
    pub fn step(&self, s: &GateState, dt: f64, substeps: usize) -> GateState {
        match self {
            TrackGate::Pendulum { .. } => {
                self.as_pendulum().map_or(*s, |p| p.step(s, dt, substeps))
            }
            TrackGate::Linear { travel, .. } => {
                let (mut pos, mut rate) = (s[0] + s[1] * dt, s[1]);
                // Reflect at the ends (a step is far shorter than the travel).
                if pos > *travel {
                    pos = 2.0 * travel - pos;
                    rate = -rate.abs();
                } else if pos < -*travel {
                    pos = -2.0 * travel - pos;
                    rate = rate.abs();
                }
                GateState::new(pos, rate)
            }
        }
    }

    /// The Jacobian `∂ step(s) / ∂s` of [`TrackGate::step`] (a slider's reflection at the
    /// end of its travel flips the signs, as the step does).
    pub fn step_jacobian(&self, s: &GateState, dt: f64, substeps: usize) -> Matrix2<f64> {
        match self {
            TrackGate::Pendulum { .. } => self
                .as_pendulum()
                .map_or_else(Matrix2::identity, |p| p.step_jacobian(s, dt, substeps)),
            TrackGate::Linear { travel, .. } => {
                let pos = s[0] + s[1] * dt;
                let reflected = pos > *travel || pos < -*travel;
                if reflected {
                    let rate_sign = if s[1] >= 0.0 { 1.0 } else { -1.0 };
                    let sign = if pos > *travel { -1.0 } else { 1.0 };
                    Matrix2::new(-1.0, -dt, 0.0, sign * rate_sign)
                } else {
                    Matrix2::new(1.0, dt, 0.0, 1.0)
                }
            }
        }
    }

    /// `∂r/∂s` of the tracking reference `r = [p q v]` ([`TrackGate::reference`]).
    pub fn reference_jacobian(&self, s: &GateState) -> SMatrix<f64, 10, 2> {
        let mut jac = SMatrix::<f64, 10, 2>::zeros();
        match self {
            TrackGate::Pendulum { length, .. } => {
                let (sin, cos) = s[0].sin_cos();
                let (sin_half, cos_half) = (0.5 * s[0]).sin_cos();
                let (l, rate) = (*length, s[1]);
                jac[(1, 0)] = l * cos;
                jac[(2, 0)] = l * sin;
                jac[(3, 0)] = -0.5 * sin_half;
                jac[(4, 0)] = 0.5 * cos_half;
                jac[(8, 0)] = -l * rate * sin;
                jac[(9, 0)] = l * rate * cos;
                jac[(8, 1)] = l * cos;
                jac[(9, 1)] = l * sin;
            }
            TrackGate::Linear { direction, .. } => {
                let u = Self::unit_direction(direction);
                for i in 0..3 {
                    jac[(i, 0)] = u[i];
                    jac[(7 + i, 1)] = u[i];
                }
            }
        }
        jac
    }

    /// Position of the gate centre.
    pub fn position(&self, s: &GateState) -> Vector3<f64> {
        match self {
            TrackGate::Pendulum { .. } => self
                .as_pendulum()
                .map_or_else(Vector3::zeros, |p| p.position(s)),
            TrackGate::Linear {
                center, direction, ..
            } => Vector3::from(*center) + Self::unit_direction(direction) * s[0],
        }
    }

    /// Velocity of the gate centre.
    pub fn velocity(&self, s: &GateState) -> Vector3<f64> {
        match self {
            TrackGate::Pendulum { .. } => self
                .as_pendulum()
                .map_or_else(Vector3::zeros, |p| p.velocity(s)),
            TrackGate::Linear { direction, .. } => Self::unit_direction(direction) * s[1],
        }
    }

    /// The state of this gate that is the mirror image of `s` in the plane `y = 0` (centre
    /// `y`, velocity `v_y` and roll change sign), or `None` when the gate's motion is not
    /// its own mirror image: a pendulum needs its pivot at `y = 0` (then `θ, θ̇ → −θ, −θ̇`); a
    /// slider its centre at `y = 0` and a direction along `z` (`s` kept) or along `y` (`s, ṡ →
    /// −s, −ṡ`).
    pub fn mirror_state(&self, s: &GateState) -> Option<GateState> {
        self.mirror_sign().map(|sign| s * sign)
    }

    /// The factor on the state that mirrors this gate in `y = 0` (see [`Self::mirror_state`]).
    fn mirror_sign(&self) -> Option<f64> {
        match self {
            TrackGate::Pendulum { pivot, .. } => (pivot[1] == 0.0).then_some(-1.0),
            TrackGate::Linear {
                center, direction, ..
            } => match (center[1] == 0.0, direction) {
                (false, _) => None,
                (true, [_, dy, _]) if *dy == 0.0 => Some(1.0),
                (true, [dx, _, dz]) if *dx == 0.0 && *dz == 0.0 => Some(-1.0),
                _ => None,
            },
        }
    }

    /// Roll of the opening about the x axis \[rad\] (the pendulum's angle; a slider is upright).
    pub fn roll(&self, s: &GateState) -> f64 {
        match self {
            TrackGate::Pendulum { .. } => s[0],
            TrackGate::Linear { .. } => 0.0,
        }
    }

    /// The tracking reference `[p q v]` of the gate in state `s`: its centre, attitude (a roll)
    /// and velocity.
    pub fn reference(&self, s: &GateState) -> State {
        let p = self.position(s);
        let v = self.velocity(s);
        let q = match self {
            TrackGate::Pendulum { .. } => self
                .as_pendulum()
                .map_or([1.0, 0.0, 0.0, 0.0], |pend| pend.quaternion(s)),
            TrackGate::Linear { .. } => [1.0, 0.0, 0.0, 0.0],
        };
        State::from([p[0], p[1], p[2], q[0], q[1], q[2], q[3], v[0], v[1], v[2]])
    }

    /// The quadrotor's offset from the gate centre in the gate frame: `(across, along)`.
    pub fn offset(&self, quad_position: &[f64; 3], s: &GateState) -> (f64, f64) {
        let c = self.position(s);
        let (sin, cos) = self.roll(s).sin_cos();
        let dy = quad_position[1] - c[1];
        let dz = quad_position[2] - c[2];
        (cos * dy + sin * dz, -sin * dy + cos * dz)
    }

    /// Draws an initial state (always two draws, so fixing one gate's range leaves the others'
    /// draws unchanged).
    pub fn sample(&self, rng: &mut impl Rng) -> GateState {
        let mut draw = |r: [f64; 2]| {
            let u: f64 = rng.random_range(0.0..1.0);
            r[0] + u * (r[1] - r[0])
        };
        match self {
            TrackGate::Pendulum {
                theta, theta_dot, ..
            } => GateState::new(draw(*theta), draw(*theta_dot)),
            TrackGate::Linear { speed, offset, .. } => {
                let s = draw(*offset);
                let sign = if draw([0.0, 1.0]) < 0.5 { -1.0 } else { 1.0 };
                GateState::new(s, sign * speed)
            }
        }
    }

    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> Result<(), ParamError> {
        let range = |name: &str, r: [f64; 2]| {
            if r[0].is_finite() && r[1].is_finite() && r[0] <= r[1] {
                Ok(())
            } else {
                let value = format!("[{}, {}]", fmt_f64(r[0]), fmt_f64(r[1]));
                Err(ParamError::new(
                    name,
                    value,
                    "a range [lo, hi] of finite numbers with lo <= hi",
                ))
            }
        };
        match *self {
            TrackGate::Pendulum {
                theta, theta_dot, ..
            } => {
                if let Some(p) = self.as_pendulum() {
                    p.validate().map_err(|e| match e {
                        crate::model::ModelError::InvalidParameter(e) => e,
                    })?;
                }
                range("theta", theta)?;
                range("theta_dot", theta_dot)
            }
            TrackGate::Linear {
                center,
                direction,
                speed,
                travel,
                offset,
            } => {
                each("center", &center, finite)?;
                each("direction", &direction, finite)?;
                let norm = Vector3::from(direction).norm();
                if norm == 0.0 || direction[0].abs() > 1e-9 * norm {
                    let items: Vec<String> = direction.iter().map(|v| fmt_f64(*v)).collect();
                    return Err(ParamError::new(
                        "direction",
                        format!("[{}]", items.join(", ")),
                        "a non-zero direction in the gate plane (its x component 0)",
                    ));
                }
                non_negative("speed", speed)?;
                positive("travel", travel)?;
                range("offset", offset)?;
                if offset[0] < -travel || offset[1] > travel {
                    let value = format!("[{}, {}]", fmt_f64(offset[0]), fmt_f64(offset[1]));
                    return Err(ParamError::new(
                        "offset",
                        value,
                        "a range inside [-travel, travel], travel =",
                    )
                    .bounded_by("travel", travel));
                }
                Ok(())
            }
        }
    }
}

fn default_gates_ahead() -> usize {
    2
}

fn default_duration() -> f64 {
    5.0
}

/// A track: gates flown through in order of their planes (increasing x), then the goal.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Track {
    /// A name for reports and output files: letters, digits, `-`, `_` and `.`.
    #[serde(default)]
    pub name: String,
    /// MPC intervals `H` of the track's horizon (the node spacing is the configuration's
    /// `scenario.dt`); an integer in 1..=10000.
    pub horizon: usize,
    /// Goal position `[x y z]` \[m\], reached at hover, level; finite.
    pub goal: [f64; 3],
    /// Gates the MPC weighs at once, the length `m` of the decision vector (default 2); an
    /// integer in 1..=4.
    #[serde(default = "default_gates_ahead")]
    pub gates_ahead: usize,
    /// Length of a closed-loop episode \[s\] (default 5); finite, > 0.
    #[serde(default = "default_duration")]
    pub duration: f64,
    /// Spread `α` of each gate's weight bump \[1/s²\] (default: the configuration's
    /// `scenario.alpha`); finite, >= 0. Gates close in time want narrower bumps than one gate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    /// Weight on the quadrotor's distance to the gate plane (`x`) in each High-MPC bump
    /// (default: the `x` weight of the configuration's `scenario.q_track`, 0 unless changed);
    /// finite, >= 0; `mg2` has 100, as `y` and `z`. With 0 only the crossing's `y`, `z`,
    /// attitude and velocity are pulled to the gate at `t_i`, and the time the plane is
    /// reached is left to the goal's pull: in closed loop the quadrotor then reaches it up to
    /// a second off the decided time (mostly late). Weighting `x` makes the decided crossing
    /// time the flown one. Standard MPC never uses it (it tracks the next gate at every node
    /// and would hold station on its plane).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plane_weight: Option<f64>,
    /// The gates, in the order they are flown through (their planes at increasing x); at
    /// least one.
    #[serde(rename = "gate")]
    pub gates: Vec<TrackGate>,
}

/// In the configuration file a track is one `[track]` table (its fields are the track file's,
/// documented by `highmpc track`), shown as not set by default.
impl crate::param::Schema for Track {}

/// A bad track: the file, the field, the value, what was expected.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TrackError {
    /// The file could not be read.
    #[error("cannot read the track file {path}: {message}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        message: String,
    },
    /// Not TOML of a track's shape (unknown key, wrong type, missing key).
    #[error("track {source_name}: {message}")]
    Parse {
        /// The file or built-in name.
        source_name: String,
        /// toml's message, on one line after the line and column.
        message: String,
    },
    /// A value outside its range.
    #[error("track {source_name}: {error}")]
    Invalid {
        /// The file or built-in name.
        source_name: String,
        /// The field, its value, what is allowed.
        error: ParamError,
    },
    /// Neither a built-in track nor a readable file.
    #[error("unknown track `{0}`: expected a built-in track (single, mg2) or a TOML track file")]
    Unknown(String),
}

impl Track {
    /// The one-gate track of `config` (the paper's problem): its pendulum, its goal and its
    /// horizon, the gate's initial state drawn from `start`'s `theta` and `theta_dot`.
    pub fn single_gate(config: &MpcConfig, start: &StartDistribution) -> Self {
        Self {
            name: "single".into(),
            horizon: config.horizon,
            goal: config.goal_position(),
            gates_ahead: 1,
            duration: 3.0,
            alpha: None,
            plane_weight: None,
            gates: vec![TrackGate::pendulum(
                &config.pendulum,
                start.theta,
                start.theta_dot,
            )],
        }
    }

    /// Track "MG2": gate A the paper's pendulum (pivot (2, 0, 3)), gate B a second one with
    /// pivot (5, 0, 3) and its own initial state, goal (8, 0, 2), horizon 3 s (75 nodes at
    /// 0.04 s), bumps of spread α = 25 (narrower than the single gate's 10: with 10 the bumps
    /// of two gates 0.6 s apart overlap, and the online search passed both gates from 4 of 6
    /// random starts against 5 of 6 with 25 or 50).
    pub fn mg2() -> Self {
        use std::f64::consts::PI;
        let a = Pendulum::default();
        let b = Pendulum {
            pivot: [5.0, 0.0, 3.0],
            ..a
        };
        let (theta, theta_dot) = ([-0.8 * PI, 0.8 * PI], [-0.1 * PI, 0.1 * PI]);
        Self {
            name: "mg2".into(),
            horizon: 75,
            goal: [8.0, 0.0, 2.0],
            gates_ahead: 2,
            duration: 5.0,
            alpha: Some(25.0),
            plane_weight: Some(100.0),
            gates: vec![
                TrackGate::pendulum(&a, theta, theta_dot),
                TrackGate::pendulum(&b, theta, theta_dot),
            ],
        }
    }

    /// A built-in track by name (`single` is the default configuration's one-gate track).
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "mg2" => Some(Self::mg2()),
            "single" => Some(Self::single_gate(
                &MpcConfig::default(),
                &StartDistribution::default(),
            )),
            _ => None,
        }
    }

    /// A built-in name or the path of a TOML track file.
    pub fn resolve(name_or_path: &str) -> Result<Self, TrackError> {
        if let Some(track) = Self::builtin(name_or_path) {
            return Ok(track);
        }
        let path = std::path::Path::new(name_or_path);
        if !path.exists() {
            return Err(TrackError::Unknown(name_or_path.into()));
        }
        let text = std::fs::read_to_string(path).map_err(|e| TrackError::Read {
            path: name_or_path.into(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, name_or_path)
    }

    /// Parses and validates a TOML track (`source_name` names it in errors).
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, TrackError> {
        let track: Track = toml::from_str(text).map_err(|e| TrackError::Parse {
            source_name: source_name.into(),
            message: crate::param::toml_error_line(text, &e),
        })?;
        track.validate().map_err(|error| TrackError::Invalid {
            source_name: source_name.into(),
            error,
        })?;
        Ok(track)
    }

    /// The track as TOML (parses back to `self`).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot write the track: {e}\n"))
    }

    /// Checks every range (gate errors are named `gate[i].field`).
    pub fn validate(&self) -> Result<(), ParamError> {
        use crate::param::count;
        let name_ok = |c: char| c.is_ascii_alphanumeric() || "-_.".contains(c);
        if !self.name.chars().all(name_ok) {
            return Err(ParamError::new(
                "name",
                format!("{:?}", self.name),
                "letters, digits, `-`, `_` and `.` only (it names output files)",
            ));
        }
        count("horizon", self.horizon as u64, 1, 10_000)?;
        each("goal", &self.goal, finite)?;
        count(
            "gates_ahead",
            self.gates_ahead as u64,
            1,
            MAX_GATES_AHEAD as u64,
        )?;
        positive("duration", self.duration)?;
        if let Some(weight) = self.plane_weight {
            non_negative("plane_weight", weight)?;
        }
        if let Some(alpha) = self.alpha {
            non_negative("alpha", alpha)?;
        }
        if self.gates.is_empty() {
            return Err(ParamError::new("gate", "[]", "at least one [[gate]] table"));
        }
        for (i, gate) in self.gates.iter().enumerate() {
            gate.validate()
                .map_err(|e| e.within(&format!("gate[{i}]")))?;
        }
        for i in 1..self.gates.len() {
            let (before, here) = (self.gates[i - 1].plane(), self.gates[i].plane());
            if here <= before {
                return Err(ParamError::new(
                    format!("gate[{i}]"),
                    format!("a gate plane at x = {}", fmt_f64(here)),
                    "gates ordered by their planes, each beyond the one before, at x =",
                )
                .bounded_by(format!("gate[{}]", i - 1), before));
            }
        }
        Ok(())
    }

    /// The MPC configuration of this track: `base` with the track's horizon, goal and `α`.
    pub fn mpc_config(&self, base: &MpcConfig) -> MpcConfig {
        let mut config = base.clone();
        config.horizon = self.horizon;
        config.alpha = self.alpha.unwrap_or(base.alpha);
        config.goal[0..3].copy_from_slice(&self.goal);
        config
    }

    /// Whether this track, flown with `config`, is its own mirror image in the plane `y = 0`:
    /// the goal state (the track's position, the configuration's attitude and velocity) and
    /// every gate's motion are ([`TrackGate::mirror_state`]), and the body-rate bounds about
    /// `x` and `z` are symmetric; the quadrotor model and the diagonal weights always are.
    /// Then the mirror image of a flight is a flight ([`mirror_quad`]) and a decision's mirror
    /// image is the same decision, which is what lets training add the mirror image of every
    /// sample.
    pub fn mirror_symmetric(&self, config: &MpcConfig) -> bool {
        let goal = State::from(self.mpc_config(config).goal);
        mirror_quad(&goal) == goal
            && self.gates.iter().all(|g| g.mirror_sign().is_some())
            && config.input_lower[1] == -config.input_upper[1]
            && config.input_lower[3] == -config.input_upper[3]
    }

    /// Draws a start: the quadrotor from `start` (the same draws as the one-gate task's, the
    /// first gate's angle and rate in place of `start`'s), then each further gate's state.
    pub fn sample_start(
        &self,
        start: &StartDistribution,
        rng: &mut impl Rng,
    ) -> (State, Vec<GateState>) {
        let mut dist = *start;
        if let TrackGate::Pendulum {
            theta, theta_dot, ..
        } = self.gates[0]
        {
            dist.theta = theta;
            dist.theta_dot = theta_dot;
        }
        let (quad, first) = dist.sample(rng);
        let mut gates = Vec::with_capacity(self.gates.len());
        gates.push(match self.gates[0] {
            TrackGate::Pendulum { .. } => first,
            TrackGate::Linear { .. } => self.gates[0].sample(rng),
        });
        for gate in &self.gates[1..] {
            gates.push(gate.sample(rng));
        }
        (quad, gates)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn a_gate_mirror_state_is_its_mirror_image_or_none() {
        let mirror = |v: Vector3<f64>| Vector3::new(v[0], -v[1], v[2]);
        let slider = |center: [f64; 3], direction: [f64; 3]| TrackGate::Linear {
            center,
            direction,
            speed: 1.0,
            travel: 1.0,
            offset: [-0.5, 0.5],
        };
        let symmetric = [
            Track::mg2().gates[1],
            slider([4.0, 0.0, 2.0], [0.0, 0.0, 1.0]),
            slider([4.0, 0.0, 2.0], [0.0, -2.0, 0.0]),
        ];
        for gate in &symmetric {
            for s in [GateState::new(0.4, -0.7), GateState::new(-1.1, 0.3)] {
                let m = gate.mirror_state(&s).unwrap();
                assert!((gate.position(&m) - mirror(gate.position(&s))).amax() < 1e-12);
                assert!((gate.velocity(&m) - mirror(gate.velocity(&s))).amax() < 1e-12);
                assert_eq!(gate.roll(&m), -gate.roll(&s));
            }
        }
        let mut off = Track::mg2().gates[0];
        if let TrackGate::Pendulum { pivot, .. } = &mut off {
            pivot[1] = 0.2;
        }
        let s = GateState::new(0.1, 0.0);
        assert!(off.mirror_state(&s).is_none());
        assert!(slider([4.0, 0.0, 2.0], [0.0, 1.0, 1.0])
            .mirror_state(&s)
            .is_none());
        assert!(slider([4.0, 0.1, 2.0], [0.0, 0.0, 1.0])
            .mirror_state(&s)
            .is_none());
        // A quadrotor state mirrored twice is itself; roll and yaw flip, pitch stays.
        let q = State::from([1.0, 2.0, 3.0, 0.9, 0.1, 0.2, 0.3, 4.0, 5.0, 6.0]);
        assert_eq!(mirror_quad(&mirror_quad(&q)), q);
        assert_eq!(mirror_quad(&q)[5], 0.2);
        assert!(Track::mg2().mirror_symmetric(&MpcConfig::default()));
    }

    #[test]
    fn mg2_round_trips_through_toml_and_validates() {
        let track = Track::mg2();
        assert!(track.validate().is_ok());
        let text = track.to_toml();
        let back = Track::from_toml_str(&text, "mg2").unwrap();
        assert_eq!(back, track);
    }

    #[test]
    fn bad_tracks_name_the_field() {
        let mut track = Track::mg2();
        if let TrackGate::Pendulum { length, .. } = &mut track.gates[1] {
            *length = -1.0;
        }
        let e = track.validate().unwrap_err();
        assert_eq!(e.path, "gate[1].length");
        let mut track = Track::mg2();
        track.gates.swap(0, 1);
        assert_eq!(track.validate().unwrap_err().path, "gate[1]");
        let text =
            "horizon = 10\ngoal = [1, 0, 1]\n[[gate]]\nkind = \"linear\"\ncenter = [1, 0, 2]\n\
                    direction = [1, 0, 0]\nspeed = 1\ntravel = 1\noffset = [0, 0]\n";
        let e = Track::from_toml_str(text, "t.toml").unwrap_err();
        assert!(e.to_string().contains("gate[0].direction"), "{e}");
        let e = Track::from_toml_str("horizon = 10\ngoal = [1, 0, 1]\nspeed = 3\ngate = []", "t")
            .unwrap_err();
        assert!(e.to_string().contains("speed"), "{e}");
        assert!(matches!(
            Track::resolve("no-such-track"),
            Err(TrackError::Unknown(_))
        ));
    }

    #[test]
    fn the_one_gate_track_draws_the_single_gate_starts() {
        let track = Track::single_gate(&MpcConfig::default(), &StartDistribution::default());
        let mut a = ChaCha8Rng::seed_from_u64(3);
        let mut b = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..50 {
            let (quad, gates) = track.sample_start(&StartDistribution::default(), &mut a);
            let (q, g) = StartDistribution::default().sample(&mut b);
            assert_eq!((quad, gates[0]), (q, g));
        }
    }

    #[test]
    fn a_sliding_gate_stays_within_its_travel_and_keeps_its_speed() {
        let gate = TrackGate::Linear {
            center: [3.0, 0.0, 2.0],
            direction: [0.0, 2.0, 0.0],
            speed: 1.5,
            travel: 1.0,
            offset: [-0.5, 0.5],
        };
        assert!(gate.validate().is_ok());
        let mut s = GateState::new(0.2, 1.5);
        let mut reversals = 0;
        for _ in 0..500 {
            let next = gate.step(&s, 0.02, 4);
            assert!(next[0].abs() <= 1.0 + 1e-12);
            assert_eq!(next[1].abs(), 1.5);
            reversals += usize::from(next[1] != s[1]);
            s = next;
        }
        assert!(reversals >= 6, "{reversals}");
        let p = gate.position(&GateState::new(0.5, 1.5));
        assert!((p - Vector3::new(3.0, 0.5, 2.0)).norm() < 1e-15);
        assert_eq!(
            gate.offset(&[3.0, 0.7, 2.1], &GateState::new(0.5, 1.5)).0,
            0.7 - 0.5
        );
    }
}
