//! How the simulated world differs from the MPC's model: thrust mismatch, drag, wind, actuation
//! delay, measurement noise and a different gate pendulum. Every entry is nominal by default, and
//! a nominal perturbation leaves the closed loop exactly as it is without one.

use super::mpc::{GateState, Input, State};
use super::track::TrackGate;
use crate::model::{ContinuousModel, Pendulum, Quadrotor};
use crate::param::{non_negative, positive, ParamError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::collections::VecDeque;

crate::schema! {
/// Differences between the plant and the MPC's model, and noise on what the controller measures
/// (the configuration's `[perturbation]` table; `highmpc eval --perturb KEY=VALUE`). The MPC
/// and the high-level policy never know them. Random parts are drawn per episode from the
/// evaluation's seed and the episode's index: the same draws for every controller.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Perturbation {
    /// The plant's collective thrust is this times the commanded one; finite, > 0 (1: nominal).
    pub thrust_scale: f64,
    /// Linear drag in the plant, `v̇ −= drag·v` \[1/s\]; finite, >= 0 (0: none).
    pub drag: f64,
    /// Actuation latency \[s\]: the input applied is the one commanded this long ago (hover
    /// before); a whole number of simulation steps (within 1e-9), finite, >= 0.
    pub delay: f64,
    /// Standard deviation of the Gaussian noise on each measured position component \[m\];
    /// finite, >= 0.
    pub obs_noise_pos: f64,
    /// Standard deviation of the noise on each measured velocity component \[m/s\]; finite,
    /// >= 0.
    pub obs_noise_vel: f64,
    /// Standard deviation of each component of a random rotation applied to the measured
    /// attitude \[rad\]; finite, >= 0.
    pub obs_noise_att: f64,
    /// Standard deviation of the noise on each measured gate state component: a pendulum's
    /// angle \[rad\] and rate \[rad/s\], a sliding gate's offset \[m\] and speed \[m/s\];
    /// finite, >= 0. Drawn from a stream of its own, so it leaves the quadrotor's draws as
    /// they are.
    pub obs_noise_gate: f64,
    /// The real gate's cord length is this times the predicted one (every pendulum gate of a
    /// track; a sliding gate is unchanged); finite, > 0.
    pub gate_length_scale: f64,
    /// The real gate's damping is this times the predicted one; finite, >= 0.
    pub gate_damping_scale: f64,
    /// A constant horizontal acceleration on the plant (force per unit mass) of this magnitude,
    /// its direction drawn per episode \[m/s²\]; finite, >= 0.
    pub wind: f64,
}
}

impl Default for Perturbation {
    fn default() -> Self {
        Self {
            thrust_scale: 1.0,
            drag: 0.0,
            delay: 0.0,
            obs_noise_pos: 0.0,
            obs_noise_vel: 0.0,
            obs_noise_att: 0.0,
            obs_noise_gate: 0.0,
            gate_length_scale: 1.0,
            gate_damping_scale: 1.0,
            wind: 0.0,
        }
    }
}

impl Perturbation {
    /// The entries that differ from the nominal world (`thrust_scale = 0.85, wind = 3`), or
    /// `nominal`.
    pub fn describe(&self) -> String {
        let table = toml::Table::try_from(self).unwrap_or_default();
        let nominal = toml::Table::try_from(Perturbation::default()).unwrap_or_default();
        let changed: Vec<String> = table
            .iter()
            .filter(|(k, v)| nominal.get(*k) != Some(*v))
            .map(|(k, v)| format!("{k} = {v}"))
            .collect();
        if changed.is_empty() {
            "nominal".into()
        } else {
            changed.join(", ")
        }
    }

    /// Whether every entry is nominal (the closed loop then runs exactly as without one).
    pub fn is_nominal(&self) -> bool {
        *self == Self::default()
    }

    /// Checks the ranges documented on the fields, the delay against the simulation `step`.
    pub fn validate(&self, step: f64) -> Result<(), ParamError> {
        positive("thrust_scale", self.thrust_scale)?;
        non_negative("drag", self.drag)?;
        non_negative("delay", self.delay)?;
        crate::param::whole_steps("delay", self.delay, step, "simulation")?;
        non_negative("obs_noise_pos", self.obs_noise_pos)?;
        non_negative("obs_noise_vel", self.obs_noise_vel)?;
        non_negative("obs_noise_att", self.obs_noise_att)?;
        non_negative("obs_noise_gate", self.obs_noise_gate)?;
        positive("gate_length_scale", self.gate_length_scale)?;
        non_negative("gate_damping_scale", self.gate_damping_scale)?;
        non_negative("wind", self.wind)
    }

    /// Sets the entry `key` (a field's name) to `value`, as `--perturb KEY=VALUE` does.
    pub fn set(&mut self, key: &str, value: f64) -> Result<(), ParamError> {
        let slot = match key {
            "thrust_scale" => &mut self.thrust_scale,
            "drag" => &mut self.drag,
            "delay" => &mut self.delay,
            "obs_noise_pos" => &mut self.obs_noise_pos,
            "obs_noise_vel" => &mut self.obs_noise_vel,
            "obs_noise_att" => &mut self.obs_noise_att,
            "obs_noise_gate" => &mut self.obs_noise_gate,
            "gate_length_scale" => &mut self.gate_length_scale,
            "gate_damping_scale" => &mut self.gate_damping_scale,
            "wind" => &mut self.wind,
            _ => {
                let keys: Vec<&str> = <Self as crate::param::Schema>::FIELDS
                    .iter()
                    .map(|f| f.key)
                    .collect();
                let expected = format!("one of {}", keys.join(", "));
                return Err(ParamError::new("perturbation", key, &expected));
            }
        };
        *slot = value;
        Ok(())
    }

    /// The real gate of a predicted one: a pendulum's cord and damping scaled, a sliding gate
    /// as predicted.
    pub fn real_gate(&self, gate: &TrackGate) -> TrackGate {
        let mut real = *gate;
        if let TrackGate::Pendulum {
            length, damping, ..
        } = &mut real
        {
            *length *= self.gate_length_scale;
            *damping *= self.gate_damping_scale;
        }
        real
    }
}

/// Parses `KEY=VALUE` (e.g. `thrust_scale=0.9`, an option's text); the key is checked by
/// [`Perturbation::set`].
pub fn parse_assignment(s: &str) -> Result<(String, f64), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}`: expected KEY=VALUE, e.g. thrust_scale=0.9"))?;
    let v: f64 = v
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: the value `{v}` is not a number"))?;
    Ok((k.trim().to_string(), v))
}

/// One randomised entry of a world: the perturbation `key` (a field of [`Perturbation`]) drawn
/// uniformly in `[lo, hi]` (`collect --randomize KEY=LO:HI`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbationRange {
    /// The entry (`delay`, `thrust_scale`, `wind`, ...).
    pub key: String,
    /// The lowest value drawn.
    pub lo: f64,
    /// The highest value drawn.
    pub hi: f64,
}

impl std::str::FromStr for PerturbationRange {
    type Err = String;
    /// `KEY=LO:HI` (e.g. `delay=0:0.08`, `thrust_scale=0.8:1`); the key and the range are
    /// checked by [`Randomization::validate`].
    fn from_str(s: &str) -> Result<Self, String> {
        let expected = "expected KEY=LO:HI, e.g. thrust_scale=0.8:1";
        let (key, range) = s
            .split_once('=')
            .ok_or_else(|| format!("`{s}`: {expected}"))?;
        let (lo, hi) = range
            .split_once(':')
            .ok_or_else(|| format!("`{s}`: the range `{range}` has no `:`; {expected}"))?;
        let number = |v: &str| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("`{s}`: `{}` is not a finite number; {expected}", v.trim()))
        };
        Ok(Self {
            key: key.trim().to_string(),
            lo: number(lo)?,
            hi: number(hi)?,
        })
    }
}

/// Domain randomisation: the entries of a world drawn per episode, each uniformly in its range
/// and from a stream of its own (so an entry's draws do not depend on the others listed, nor
/// on their order); the entries not listed are nominal. Empty: the nominal world.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(transparent)]
pub struct Randomization {
    /// The ranges, each key once.
    pub ranges: Vec<PerturbationRange>,
}

impl Randomization {
    /// Whether nothing is randomised (every world nominal).
    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    /// The field index of `key` in [`Perturbation`] (its draws' stream), or the error naming
    /// the keys.
    fn stream(key: &str) -> Result<u64, ParamError> {
        // `Perturbation::set` names every key; its error lists them.
        Perturbation::default().set(key, 0.0)?;
        let fields = <Perturbation as crate::param::Schema>::FIELDS;
        Ok(fields.iter().position(|f| f.key == key).unwrap_or(0) as u64)
    }

    /// The whole simulation steps of a delay range: `(first, last)` with `lo <= first·step`
    /// and `last·step <= hi` (within 1e-9).
    fn delay_steps(r: &PerturbationRange, step: f64) -> (u64, u64) {
        let first = (r.lo / step - 1e-9).ceil().max(0.0) as u64;
        let last = (r.hi / step + 1e-9).floor().max(0.0) as u64;
        (first, last)
    }

    /// Checks every range: a known key, listed once, `lo <= hi`, both ends allowed for the
    /// entry ([`Perturbation::validate`]) and, for `delay`, at least one whole number of
    /// simulation `step`s within the range. An error's path is `randomize.KEY`, its value
    /// `LO:HI`.
    pub fn validate(&self, step: f64) -> Result<(), ParamError> {
        use crate::param::fmt_f64;
        for (i, r) in self.ranges.iter().enumerate() {
            let value = format!("{}:{}", fmt_f64(r.lo), fmt_f64(r.hi));
            let err = |expected: &str| {
                ParamError::new(format!("randomize.{}", r.key), value.clone(), expected)
            };
            Self::stream(&r.key).map_err(|e| err(&e.expected))?;
            if self.ranges[..i].iter().any(|o| o.key == r.key) {
                return Err(err("each key once (one KEY=LO:HI per entry)"));
            }
            if !(r.lo.is_finite() && r.hi.is_finite() && r.lo <= r.hi) {
                return Err(err("LO:HI with finite numbers LO <= HI"));
            }
            if r.key == "delay" {
                let (first, last) = Self::delay_steps(r, step);
                if r.lo < 0.0 || first > last {
                    return Err(err(&format!(
                        "a range of delays >= 0 [s] holding at least one whole number of \
                         simulation steps of {} s",
                        fmt_f64(step)
                    )));
                }
                continue;
            }
            for end in [r.lo, r.hi] {
                let mut p = Perturbation::default();
                p.set(&r.key, end)?;
                p.validate(step).map_err(|e| {
                    err(&format!("ends where {} is allowed ({})", r.key, e.expected))
                })?;
            }
        }
        Ok(())
    }

    /// The world of one episode: `base` with each listed entry drawn uniformly in its range
    /// (a delay: a whole number of simulation `step`s, uniform over those within the range),
    /// from `seed` alone. `validate` first; an unknown key is an error here too.
    pub fn draw(
        &self,
        base: &Perturbation,
        step: f64,
        seed: u64,
    ) -> Result<Perturbation, ParamError> {
        let mut p = *base;
        for r in &self.ranges {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(Self::stream(&r.key)?);
            let value = if r.key == "delay" {
                let (first, last) = Self::delay_steps(r, step);
                rng.random_range(first..=last.max(first)) as f64 * step
            } else {
                let u: f64 = rng.random();
                (r.lo + (r.hi - r.lo) * u).clamp(r.lo, r.hi)
            };
            p.set(&r.key, value)?;
        }
        Ok(p)
    }

    /// `delay=0:0.08, wind=0:3`, or `none`.
    pub fn describe(&self) -> String {
        if self.ranges.is_empty() {
            return "none".into();
        }
        let parts: Vec<String> = self
            .ranges
            .iter()
            .map(|r| format!("{}={}:{}", r.key, r.lo, r.hi))
            .collect();
        parts.join(", ")
    }
}

/// One episode's perturbed world: the plant's quadrotor and gate, the delay line, and the
/// episode's random draws (wind direction, measurement noise).
#[derive(Clone, Debug)]
pub struct PerturbedPlant {
    perturbation: Perturbation,
    quadrotor: Quadrotor,
    /// The real gate.
    pub pendulum: Pendulum,
    wind: [f64; 2],
    delay_line: VecDeque<Input>,
    rng: ChaCha8Rng,
    /// The gate measurement's noise, a stream apart from the quadrotor's.
    gate_rng: ChaCha8Rng,
}

impl PerturbedPlant {
    /// The plant of one episode: the MPC's `quadrotor` and `pendulum` as `perturbation` changes
    /// them, the random draws seeded by `seed`, a delay line of `delay / step` steps.
    pub fn new(
        perturbation: Perturbation,
        quadrotor: Quadrotor,
        pendulum: Pendulum,
        step: f64,
        seed: u64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let angle = rng.random_range(0.0..std::f64::consts::TAU);
        let delay_steps = (perturbation.delay / step).round() as usize;
        let pendulum = Pendulum {
            length: pendulum.length * perturbation.gate_length_scale,
            damping: pendulum.damping * perturbation.gate_damping_scale,
            ..pendulum
        };
        Self {
            perturbation,
            quadrotor,
            pendulum,
            wind: [
                perturbation.wind * angle.cos(),
                perturbation.wind * angle.sin(),
            ],
            delay_line: std::iter::repeat_n(quadrotor.hover_input(), delay_steps).collect(),
            rng,
            gate_rng: {
                let mut r = ChaCha8Rng::seed_from_u64(seed);
                r.set_stream(1);
                r
            },
        }
    }

    /// The perturbation of this world.
    pub fn perturbation(&self) -> &Perturbation {
        &self.perturbation
    }

    /// What the controller measures of a gate's true state `s`: Gaussian noise of
    /// `obs_noise_gate` on each component (none drawn when it is 0).
    pub fn measure_gate(&mut self, s: &GateState) -> GateState {
        let sigma = self.perturbation.obs_noise_gate;
        if sigma == 0.0 {
            return *s;
        }
        let a: f64 = self.gate_rng.sample(StandardNormal);
        let b: f64 = self.gate_rng.sample(StandardNormal);
        GateState::new(s[0] + sigma * a, s[1] + sigma * b)
    }

    /// The input the plant receives when `commanded` is sent now (the delay line's oldest).
    pub fn actuate(&mut self, commanded: Input) -> Input {
        self.delay_line.push_back(commanded);
        self.delay_line.pop_front().unwrap_or(commanded)
    }

    /// The plant's `ẋ` under input `u`: the model's with the thrust scaled, drag and wind.
    pub fn f(&self, x: &State, u: &Input) -> State {
        let p = &self.perturbation;
        let mut scaled = *u;
        scaled[0] *= p.thrust_scale;
        let mut dx = self.quadrotor.f(x, &scaled);
        for i in 0..3 {
            dx[7 + i] -= p.drag * x[7 + i];
        }
        dx[7] += self.wind[0];
        dx[8] += self.wind[1];
        dx
    }

    /// What the controller measures of the true state `x`: Gaussian noise on position and
    /// velocity, a random small rotation of the attitude (renormalised).
    pub fn measure(&mut self, x: &State) -> State {
        let p = self.perturbation;
        let mut normal = |sigma: f64| {
            let n: f64 = self.rng.sample(StandardNormal);
            sigma * n
        };
        let mut m = *x;
        for i in 0..3 {
            m[i] += normal(p.obs_noise_pos);
            m[7 + i] += normal(p.obs_noise_vel);
        }
        let d = [
            normal(p.obs_noise_att),
            normal(p.obs_noise_att),
            normal(p.obs_noise_att),
        ];
        let angle = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if angle > 0.0 {
            let (s, c) = (0.5 * angle).sin_cos();
            let r = [c, s * d[0] / angle, s * d[1] / angle, s * d[2] / angle];
            let q = [x[3], x[4], x[5], x[6]];
            // q ⊗ r (Hamilton product, scalar first).
            let prod = [
                q[0] * r[0] - q[1] * r[1] - q[2] * r[2] - q[3] * r[3],
                q[0] * r[1] + q[1] * r[0] + q[2] * r[3] - q[3] * r[2],
                q[0] * r[2] - q[1] * r[3] + q[2] * r[0] + q[3] * r[1],
                q[0] * r[3] + q[1] * r[2] - q[2] * r[1] + q[3] * r[0],
            ];
            let n = prod.iter().map(|v| v * v).sum::<f64>().sqrt();
            for i in 0..4 {
                m[3 + i] = prod[i] / n;
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_is_the_default_and_each_key_can_be_set_and_checked() {
        let mut p = Perturbation::default();
        assert!(p.is_nominal());
        assert!(p.validate(0.02).is_ok());
        p.set("delay", 0.04).unwrap();
        assert!(!p.is_nominal() && p.validate(0.02).is_ok());
        p.set("delay", 0.03).unwrap();
        assert_eq!(p.validate(0.02).unwrap_err().path, "delay");
        let e = p.set("gust", 1.0).unwrap_err();
        assert!(e.to_string().contains("thrust_scale") && e.to_string().contains("gust"));
        let mut p = Perturbation::default();
        p.set("thrust_scale", 0.0).unwrap();
        assert_eq!(p.validate(0.02).unwrap_err().path, "thrust_scale");
    }

    #[test]
    fn the_plant_applies_what_it_says() {
        let q = Quadrotor::default();
        let g = Pendulum::default();
        let x = State::from([0.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0, -2.0, 0.5]);
        let u = q.hover_input();
        // Nominal: the model itself, no delay, exact measurement.
        let mut plant = PerturbedPlant::new(Perturbation::default(), q, g, 0.02, 3);
        assert_eq!(plant.f(&x, &u), q.f(&x, &u));
        assert_eq!(plant.actuate(u * 2.0), u * 2.0);
        assert_eq!(plant.measure(&x), x);
        // Thrust, drag and wind change the acceleration by what they say.
        let p = Perturbation {
            thrust_scale: 0.9,
            drag: 0.5,
            wind: 1.5,
            delay: 0.04,
            gate_length_scale: 1.1,
            ..Default::default()
        };
        let mut plant = PerturbedPlant::new(p, q, g, 0.02, 3);
        let mut scaled = u;
        scaled[0] *= 0.9;
        let diff = plant.f(&x, &u) - q.f(&x, &scaled);
        assert!((diff[9] + 0.5 * 0.5).abs() < 1e-12);
        let horizontal = [diff[7] + 0.5 * 1.0, diff[8] - 0.5 * 2.0];
        assert!((horizontal[0].hypot(horizontal[1]) - 1.5).abs() < 1e-12);
        assert_eq!(plant.pendulum.length, 2.2);
        // Two steps of delay: hover twice, then the first command.
        let (a, b, c) = (u * 1.1, u * 1.2, u * 1.3);
        assert_eq!(
            [plant.actuate(a), plant.actuate(b), plant.actuate(c)],
            [u, u, a]
        );
        // Noise: unit quaternion, spread as asked.
        let p = Perturbation {
            obs_noise_pos: 0.1,
            obs_noise_att: 0.05,
            ..Default::default()
        };
        let mut plant = PerturbedPlant::new(p, q, g, 0.02, 9);
        let n = 4000;
        let mut sq = 0.0;
        for _ in 0..n {
            let m = plant.measure(&x);
            let qn: f64 = (3..7).map(|i| m[i] * m[i]).sum();
            assert!((qn - 1.0).abs() < 1e-12);
            sq += (m[0] - x[0]).powi(2);
            assert_eq!(m[7], x[7]);
        }
        assert!(((sq / n as f64).sqrt() - 0.1).abs() < 0.005);
    }

    #[test]
    fn randomised_worlds_are_in_range_per_seed_and_each_entry_on_its_own_stream() {
        let r = |s: &[&str]| Randomization {
            ranges: s.iter().map(|x| x.parse().unwrap()).collect(),
        };
        let all = r(&["delay=0:0.08", "thrust_scale=0.8:1", "wind=0:3"]);
        assert!(all.validate(0.02).is_ok());
        let base = Perturbation::default();
        let mut delays = [0usize; 5];
        for seed in 0..400 {
            let p = all.draw(&base, 0.02, seed).unwrap();
            assert!(p.validate(0.02).is_ok(), "{p:?}");
            assert!((0.8..=1.0).contains(&p.thrust_scale) && (0.0..=3.0).contains(&p.wind));
            delays[(p.delay / 0.02).round() as usize] += 1;
            // The same seed, the same world; the entries not listed nominal.
            assert_eq!(all.draw(&base, 0.02, seed).unwrap(), p);
            assert_eq!(
                (p.drag, p.gate_length_scale, p.obs_noise_pos),
                (0.0, 1.0, 0.0)
            );
            // An entry's draw does not depend on the others listed, nor on their order.
            let alone = r(&["thrust_scale=0.8:1"]).draw(&base, 0.02, seed).unwrap();
            assert_eq!(alone.thrust_scale, p.thrust_scale);
            let reversed = r(&["wind=0:3", "thrust_scale=0.8:1", "delay=0:0.08"]);
            assert_eq!(reversed.draw(&base, 0.02, seed).unwrap(), p);
        }
        // Every whole step of the delay's range drawn, about equally often (80 each).
        assert!(
            delays.iter().all(|&n| (50..=110).contains(&n)),
            "{delays:?}"
        );
        // A range inside one step: that step only.
        let one = r(&["delay=0.03:0.05"]);
        assert_eq!(one.draw(&base, 0.02, 5).unwrap().delay, 0.04);
        // Empty: the base world.
        assert_eq!(Randomization::default().draw(&base, 0.02, 1).unwrap(), base);
        // Errors at randomize.KEY with the range.
        let e = r(&["wind=2:1"]).validate(0.02).unwrap_err();
        assert_eq!(
            (e.path.as_str(), e.value.as_str()),
            ("randomize.wind", "2.0:1.0")
        );
        let e = r(&["drag=-1:1"]).validate(0.02).unwrap_err();
        assert!(e.expected.contains(">= 0"), "{e:?}");
        let e = r(&["delay=0.01:0.03"]).validate(0.02);
        assert!(e.is_ok());
        let e = r(&["delay=0.01:0.015"]).validate(0.02).unwrap_err();
        assert_eq!(e.path, "randomize.delay");
        let e = r(&["gust=0:1"]).validate(0.02).unwrap_err();
        assert!(
            e.path == "randomize.gust" && e.expected.contains("wind"),
            "{e:?}"
        );
        assert!(r(&["wind=0:1", "wind=0:2"]).validate(0.02).is_err());
    }
}
