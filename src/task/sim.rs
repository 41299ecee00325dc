//! The closed loop of docs/problem.md §4: RK4 plant at 0.02 s, the MPC re-solved every step (warm-started
//! from its previous plan shifted by the elapsed time), pass detection at the gate plane.
//!
//! There is one loop: the track's [`TrackLoop`](super::track::sim::TrackLoop) (a plant and a
//! [`FlightController`](super::FlightController)), and one episode:
//! [`run_track_episode`](super::track::run_track_episode) and its
//! [`TrackEpisode`](super::track::TrackEpisode). The paper's single gate is its one-gate track
//! under the paper's rules
//! ([`FlightController::single_gate`](super::FlightController::single_gate)); this module holds
//! the closed loop's settings, the crossing and the single gate's starts (the per-step view of an
//! episode, [`StepRecord`](super::StepRecord), lives beside the episode).

use super::mpc::{GateState, State};
use rand::Rng;

crate::schema! {
/// Closed-loop settings (docs/problem.md §4 defaults; the configuration file's `[simulation]`
/// table, without `record_plans`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Control (simulation) step \[s\]; finite, > 0, and `scenario.dt / step` a positive
    /// integer (within 1e-9: the closed loop shifts the MPC plan by `dt / step` nodes).
    pub step: f64,
    /// RK4 sub-steps of the plant per step; an integer in 1..=8.
    pub substeps: usize,
    /// Steps per episode (episode length = `steps·step`); an integer in 1..=10000000.
    pub steps: usize,
    /// Record each step's planned trajectory (for animations; a per-command choice).
    #[serde(skip)]
    pub record_plans: bool,
}
}

impl SimConfig {
    /// Checks the ranges documented on the fields (the relation to the MPC's `dt` is the
    /// configuration's check).
    pub fn validate(&self) -> Result<(), crate::param::ParamError> {
        use crate::param::{count, positive};
        positive("step", self.step)?;
        count(
            "substeps",
            self.substeps as u64,
            1,
            crate::model::MAX_SUBSTEPS as u64,
        )?;
        count("steps", self.steps as u64, 1, 10_000_000)
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            step: 0.02,
            substeps: 4,
            steps: 150,
            record_plans: false,
        }
    }
}

/// A crossing of the gate plane.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Crossing {
    /// Time of the crossing, interpolated between steps \[s\].
    pub time: f64,
    /// Offset from the gate centre across the cord (the 1 m width) \[m\].
    pub across: f64,
    /// Offset along the cord (the 0.5 m height) \[m\].
    pub along: f64,
    /// Distance from the gate centre in the gate plane \[m\].
    pub miss: f64,
    /// Inside the opening.
    pub passed: bool,
}

/// The reward of one control step for a learner of the decision (the Gymnasium environments'):
/// while a gate is ahead, `−step · distance` to its centre (dense shaping: approach the gate);
/// at the step that crosses its plane, `pass` if through the opening, minus `miss_penalty ·
/// min(miss, miss_cap)`; with no gate ahead, 0. The best return passes every gate through its
/// centre.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct StepReward {
    /// Reward for flying through the opening at the crossing.
    pub pass: f64,
    /// Reward per metre of miss distance at the crossing (subtracted).
    pub miss_penalty: f64,
    /// The miss distance counted at most \[m\].
    pub miss_cap: f64,
}

impl Default for StepReward {
    fn default() -> Self {
        Self {
            pass: 10.0,
            miss_penalty: 2.0,
            miss_cap: 5.0,
        }
    }
}

impl StepReward {
    /// The reward of a step of `step` seconds: `crossing` is the gate crossed at this step (if
    /// any), `distance` the distance to the next gate's centre after it, `gate_ahead` whether a
    /// gate was ahead before it.
    pub fn of_step(
        &self,
        crossing: Option<&Crossing>,
        distance: f64,
        step: f64,
        gate_ahead: bool,
    ) -> f64 {
        match crossing {
            Some(c) => {
                let bonus = if c.passed { self.pass } else { 0.0 };
                bonus - self.miss_penalty * c.miss.min(self.miss_cap)
            }
            None if gate_ahead => -step * distance,
            None => 0.0,
        }
    }
}

/// Gate opening half-width across the cord \[m\].
pub const GATE_HALF_WIDTH: f64 = 0.5;
/// Gate opening half-height along the cord \[m\].
pub const GATE_HALF_HEIGHT: f64 = 0.25;

crate::schema! {
/// The distribution of random episode starts (docs/problem.md §4; the reference code's, the
/// default): uniform ranges `[lo, hi)` for position, velocity components and the gate state
/// (`lo = hi` fixes a coordinate), and `q = normalise(U\[0,1\]⁴)`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartDistribution {
    /// Quadrotor x position range `[lo, hi]` \[m\]; finite, lo <= hi.
    pub px: [f64; 2],
    /// Quadrotor y position range `[lo, hi]` \[m\]; finite, lo <= hi.
    pub py: [f64; 2],
    /// Quadrotor z position range `[lo, hi]` \[m\]; finite, lo <= hi.
    pub pz: [f64; 2],
    /// Range of each velocity component `[lo, hi]` \[m/s\]; finite, lo <= hi.
    pub velocity: [f64; 2],
    /// Gate angle `θ` range `[lo, hi]` \[rad\] (default ±0.8π); finite, lo <= hi.
    pub theta: [f64; 2],
    /// Gate rate `θ̇` range `[lo, hi]` \[rad/s\] (default ±0.1π); finite, lo <= hi.
    pub theta_dot: [f64; 2],
}
}

impl Default for StartDistribution {
    fn default() -> Self {
        use std::f64::consts::PI;
        Self {
            px: [-3.0, -1.0],
            py: [-2.0, 2.0],
            pz: [0.0, 2.5],
            velocity: [-1.0, 1.0],
            theta: [-0.8 * PI, 0.8 * PI],
            theta_dot: [-0.1 * PI, 0.1 * PI],
        }
    }
}

impl StartDistribution {
    /// Checks that every range is `[lo, hi]` of finite numbers with `lo <= hi`.
    pub fn validate(&self) -> Result<(), crate::param::ParamError> {
        let ranges = [
            self.px,
            self.py,
            self.pz,
            self.velocity,
            self.theta,
            self.theta_dot,
        ];
        for (field, [lo, hi]) in <Self as crate::param::Schema>::FIELDS.iter().zip(ranges) {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                let value = format!(
                    "[{}, {}]",
                    crate::param::fmt_f64(lo),
                    crate::param::fmt_f64(hi)
                );
                let expected = "a range [lo, hi] of finite numbers with lo <= hi";
                return Err(crate::param::ParamError::new(field.key, value, expected));
            }
        }
        Ok(())
    }

    /// Draws one start.
    pub fn sample(&self, rng: &mut impl Rng) -> (State, GateState) {
        // A fixed coordinate (lo >= hi) still consumes its draw, so fixing one coordinate
        // leaves the others' values unchanged.
        let mut draw = |r: [f64; 2]| {
            if r[1] > r[0] {
                rng.random_range(r[0]..r[1])
            } else {
                let _: f64 = rng.random_range(0.0..1.0);
                r[0]
            }
        };
        let mut x = State::zeros();
        x[0] = draw(self.px);
        x[1] = draw(self.py);
        x[2] = draw(self.pz);
        let mut q = [0.0; 4];
        for v in q.iter_mut() {
            *v = draw([0.0, 1.0]);
        }
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
        for i in 0..4 {
            x[3 + i] = q[i] / n;
        }
        for i in 0..3 {
            x[7 + i] = draw(self.velocity);
        }
        let gate = GateState::new(draw(self.theta), draw(self.theta_dot));
        (x, gate)
    }
}

/// A random start from docs/problem.md §4's distribution.
pub fn random_start(rng: &mut impl Rng) -> (State, GateState) {
    StartDistribution::default().sample(rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn a_fixed_start_coordinate_leaves_the_other_draws_unchanged() {
        let fixed = StartDistribution {
            theta: [0.25, 0.25],
            ..StartDistribution::default()
        };
        let mut a = ChaCha8Rng::seed_from_u64(5);
        let mut b = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..100 {
            let (qa, ga) = fixed.sample(&mut a);
            let (qb, gb) = random_start(&mut b);
            assert_eq!(qa, qb);
            assert_eq!((ga[0], ga[1]), (0.25, gb[1]));
        }
    }
}
