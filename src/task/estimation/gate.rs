//! Online estimation of a moving gate from its measured motion only: the gate's state and the
//! parameters the MPC's prediction needs, with their uncertainty.
//!
//! - **Pendulum gate**, measured angle `θ`: an extended Kalman filter over
//!   `z = (θ, θ̇, a = g/L, c = b/m)` with `θ̈ = −a sin θ − c θ̇`. Why an EKF on `(a, c)`: the
//!   dynamics are linear in `a` and `c`, so the augmented model is only mildly nonlinear (through
//!   `sin θ` and the products `a sin θ`, `c θ̇`) and the EKF's linearisation is accurate; one
//!   predict/update costs a few 4×4 products (well under a microsecond), gives the covariance
//!   the MPC's user can read, and handles irregular sampling by integrating over the elapsed
//!   time. The frequency `√a` shows in the phase of the swing, so `a` becomes observable within
//!   about one swing; `c` shows in the decay of the amplitude and needs a few. A moving-horizon
//!   estimator would be more robust to a far-off prior but costs a small optimisation per step;
//!   recursive least squares on `θ̈` would need the measured angle differentiated twice, which
//!   noise ruins. `L = g/a` and `b = c·m` are reported with the covariance mapped through that
//!   change of variables.
//! - **Sliding gate**, measured offset `s`: a constant-velocity Kalman filter over `(s, ṡ)`
//!   (the speed is constant, a small random walk lets it follow slow changes) whose reversals at
//!   the ends of the travel are detected from the data, not predicted from a travel the filter
//!   does not know: a run of measurements on the reversal side of the prediction (each beyond
//!   `reversal_threshold` standard deviations of the innovation, `reversal_count` in a row) is
//!   held back and, when complete, taken as a reversal. The reversal point is the intersection
//!   of the line before it (the filter's) and the line after it (slope `−ṡ`, through the held
//!   measurements): its distance from the centre is one measurement of the travel. The travel is
//!   the inverse-variance mean of the reversals seen; before the first, the nominal travel (the
//!   prior), raised to the largest offset the filter has seen.

use super::super::mpc::GateState;
use super::super::track::TrackGate;
use crate::model::Pendulum;
use crate::param::{check, count, finite, non_negative, positive, ParamError};
use nalgebra::{Matrix2, Matrix4, Vector2, Vector4};

crate::schema! {
/// The gate estimator's noise levels and priors (the nominal gate supplies the prior means).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateEstimatorSettings {
    /// Standard deviation of the measured pendulum angle \[rad\]; finite, > 0.
    pub angle_noise: f64,
    /// Standard deviation of the measured slider offset \[m\]; finite, > 0.
    pub offset_noise: f64,
    /// Prior standard deviation of the pendulum's initial rate `θ̇` (its mean is 0)
    /// \[rad/s\]; finite, > 0.
    pub rate_prior: f64,
    /// Prior standard deviation of `a = g/L` relative to the nominal (0.5: ±50 %); finite, > 0.
    pub frequency_prior: f64,
    /// Prior standard deviation of `c = b/m` around the nominal \[1/s\]; finite, > 0.
    pub damping_prior: f64,
    /// Spectral density of a white angular acceleration the pendulum model does not know
    /// \[rad²/s³\]; finite, >= 0.
    pub angle_process_noise: f64,
    /// Spectral density of the random walk of `a = g/L` \[1/s⁵\]; finite, >= 0 (0: constant).
    pub frequency_process_noise: f64,
    /// Spectral density of the random walk of `c = b/m` \[1/s³\]; finite, >= 0 (0: constant).
    pub damping_process_noise: f64,
    /// Prior standard deviation of the slider's initial rate `ṡ` (its mean is 0, the direction
    /// being unknown) \[m/s\]; finite, > 0.
    pub speed_prior: f64,
    /// Spectral density of the random walk of the slider's rate \[m²/s³\]; finite, >= 0.
    pub speed_process_noise: f64,
    /// Prior standard deviation of the slider's travel relative to the nominal (0.5: ±50 %),
    /// reported until the first reversal; finite, > 0.
    pub travel_prior: f64,
    /// A measurement counts towards a reversal when its innovation lies this many standard
    /// deviations on the reversal side of the prediction; finite, > 0.
    pub reversal_threshold: f64,
    /// Measurements in a row beyond `reversal_threshold` that make a reversal; an integer in
    /// 1..=50.
    pub reversal_count: usize,
}
}

impl Default for GateEstimatorSettings {
    fn default() -> Self {
        Self {
            angle_noise: 0.01,
            offset_noise: 0.01,
            rate_prior: 2.0,
            frequency_prior: 0.5,
            damping_prior: 0.2,
            angle_process_noise: 1e-4,
            frequency_process_noise: 1e-4,
            damping_process_noise: 1e-6,
            speed_prior: 2.0,
            speed_process_noise: 1e-4,
            travel_prior: 0.5,
            reversal_threshold: 2.5,
            reversal_count: 3,
        }
    }
}

impl GateEstimatorSettings {
    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("angle_noise", self.angle_noise)?;
        positive("offset_noise", self.offset_noise)?;
        positive("rate_prior", self.rate_prior)?;
        positive("frequency_prior", self.frequency_prior)?;
        positive("damping_prior", self.damping_prior)?;
        non_negative("angle_process_noise", self.angle_process_noise)?;
        non_negative("frequency_process_noise", self.frequency_process_noise)?;
        non_negative("damping_process_noise", self.damping_process_noise)?;
        positive("speed_prior", self.speed_prior)?;
        non_negative("speed_process_noise", self.speed_process_noise)?;
        positive("travel_prior", self.travel_prior)?;
        positive("reversal_threshold", self.reversal_threshold)?;
        count("reversal_count", self.reversal_count as u64, 1, 50)
    }
}

/// What the estimator knows of the gate after a measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GateEstimate {
    /// Time of the latest measurement \[s\]; the state is the estimate at this time.
    pub time: f64,
    /// The gate's state: `(θ, θ̇)` \[rad, rad/s\] for a pendulum, `(s, ṡ)` \[m, m/s\] for a
    /// slider.
    pub state: GateState,
    /// The nominal gate with its parameters replaced by the estimates (a valid gate: feed it
    /// to the MPC's gate prediction).
    pub gate: TrackGate,
    /// The estimated parameters: `(length [m], damping [kg/s])` for a pendulum,
    /// `(speed [m/s], travel [m])` for a slider.
    pub parameters: [f64; 2],
    /// Covariance of `(state[0], state[1], parameters[0], parameters[1])`.
    pub covariance: Matrix4<f64>,
}

impl GateEstimate {
    /// Standard deviations of the state's two components.
    pub fn state_std(&self) -> [f64; 2] {
        [
            self.covariance[(0, 0)].sqrt(),
            self.covariance[(1, 1)].sqrt(),
        ]
    }

    /// Standard deviations of the two parameters.
    pub fn parameter_std(&self) -> [f64; 2] {
        [
            self.covariance[(2, 2)].sqrt(),
            self.covariance[(3, 3)].sqrt(),
        ]
    }

    /// The estimated gate's state at time `t` (>= [`Self::time`]), predicted with the estimated
    /// gate's own [`TrackGate::step`] in steps of at most `step` with `substeps` RK4 sub-steps.
    pub fn state_at(&self, t: f64, step: f64, substeps: usize) -> GateState {
        let mut s = self.state;
        let mut left = t - self.time;
        while left > 1e-12 {
            let h = left.min(step);
            s = self.gate.step(&s, h, substeps);
            left -= h;
        }
        s
    }
}

/// The longest RK4 sub-step of the pendulum filter's prediction \[s\].
const MAX_SUBSTEP: f64 = 0.01;

/// The EKF of a pendulum gate (see the module documentation).
#[derive(Clone, Debug)]
struct PendulumFilter {
    nominal: Pendulum,
    angle_var: f64,
    /// `(θ, θ̇, a, c)` and its covariance.
    z: Vector4<f64>,
    p: Matrix4<f64>,
}

impl PendulumFilter {
    fn new(nominal: Pendulum, settings: &GateEstimatorSettings, theta: f64) -> Self {
        let a = nominal.gravity / nominal.length;
        let c = nominal.damping / nominal.mass;
        let s = settings;
        Self {
            nominal,
            angle_var: s.angle_noise * s.angle_noise,
            z: Vector4::new(theta, 0.0, a, c),
            p: Matrix4::from_diagonal(&Vector4::new(
                s.angle_noise * s.angle_noise,
                s.rate_prior * s.rate_prior,
                (s.frequency_prior * a).powi(2),
                s.damping_prior * s.damping_prior,
            )),
        }
    }

    fn f(z: &Vector4<f64>) -> Vector4<f64> {
        Vector4::new(z[1], -z[2] * z[0].sin() - z[3] * z[1], 0.0, 0.0)
    }

    fn jac(z: &Vector4<f64>) -> Matrix4<f64> {
        let (sin, cos) = z[0].sin_cos();
        let mut j = Matrix4::zeros();
        j[(0, 1)] = 1.0;
        j[(1, 0)] = -z[2] * cos;
        j[(1, 1)] = -z[3];
        j[(1, 2)] = -sin;
        j[(1, 3)] = -z[1];
        j
    }

    /// Propagates the estimate over `dt` (RK4, its Jacobian stage by stage) and adds the
    /// process noise.
    fn predict(&mut self, dt: f64, s: &GateEstimatorSettings) {
        if dt <= 0.0 {
            return;
        }
        let n = (dt / MAX_SUBSTEP).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        let id = Matrix4::identity();
        let (mut z, mut phi) = (self.z, id);
        for _ in 0..n {
            let k1 = Self::f(&z);
            let j1 = Self::jac(&z);
            let z2 = z + k1 * (0.5 * h);
            let j2 = Self::jac(&z2) * (id + j1 * (0.5 * h));
            let k2 = Self::f(&z2);
            let z3 = z + k2 * (0.5 * h);
            let j3 = Self::jac(&z3) * (id + j2 * (0.5 * h));
            let k3 = Self::f(&z3);
            let z4 = z + k3 * h;
            let j4 = Self::jac(&z4) * (id + j3 * h);
            let k4 = Self::f(&z4);
            phi = (id + (j1 + j2 * 2.0 + j3 * 2.0 + j4) * (h / 6.0)) * phi;
            z += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        let q = s.angle_process_noise;
        let mut qm = Matrix4::zeros();
        qm[(0, 0)] = q * dt * dt * dt / 3.0;
        qm[(0, 1)] = q * dt * dt / 2.0;
        qm[(1, 0)] = qm[(0, 1)];
        qm[(1, 1)] = q * dt;
        qm[(2, 2)] = s.frequency_process_noise * dt;
        qm[(3, 3)] = s.damping_process_noise * dt;
        self.z = z;
        self.p = phi * self.p * phi.transpose() + qm;
    }

    fn update(&mut self, theta: f64) {
        // The angle is measured modulo 2π: take the innovation in (−π, π].
        let r = wrap_angle(theta - self.z[0]);
        let s = self.p[(0, 0)] + self.angle_var;
        let k = self.p.column(0) / s;
        self.z += k * r;
        // Joseph form: stays symmetric positive definite under rounding.
        let mut ikh = Matrix4::<f64>::identity();
        for i in 0..4 {
            ikh[(i, 0)] -= k[i];
        }
        self.p = ikh * self.p * ikh.transpose() + k * k.transpose() * self.angle_var;
        // A physical pendulum: a > 0, c >= 0 (the EKF knows no bounds).
        let a_min = 1e-3 * self.nominal.gravity / self.nominal.length;
        self.z[2] = self.z[2].max(a_min);
        self.z[3] = self.z[3].max(0.0);
    }

    fn estimate(&self, time: f64, nominal: &TrackGate) -> GateEstimate {
        let (a, c) = (self.z[2], self.z[3]);
        let length = self.nominal.gravity / a;
        let damping = c * self.nominal.mass;
        // (θ, θ̇, a, c) → (θ, θ̇, L = g/a, b = c m).
        let j = Matrix4::from_diagonal(&Vector4::new(
            1.0,
            1.0,
            -self.nominal.gravity / (a * a),
            self.nominal.mass,
        ));
        let gate = match *nominal {
            TrackGate::Pendulum {
                pivot,
                mass,
                gravity,
                theta,
                theta_dot,
                ..
            } => TrackGate::Pendulum {
                pivot,
                length,
                mass,
                damping,
                gravity,
                theta,
                theta_dot,
            },
            other => other,
        };
        GateEstimate {
            time,
            state: GateState::new(self.z[0], self.z[1]),
            gate,
            parameters: [length, damping],
            covariance: j * self.p * j.transpose(),
        }
    }
}

/// `x` in (−π, π].
fn wrap_angle(x: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let w = x - tau * (x / tau).round();
    if w <= -std::f64::consts::PI {
        w + tau
    } else {
        w
    }
}

/// The filter of a sliding gate (see the module documentation).
#[derive(Clone, Debug)]
struct SliderFilter {
    offset_var: f64,
    /// `(s, ṡ)` at `time` (the latest measurement used) and its covariance.
    x: Vector2<f64>,
    p: Matrix2<f64>,
    time: f64,
    /// Measurements on the reversal side of the prediction, held back: `(t, s)`.
    pending: Vec<(f64, f64)>,
    /// Travel: the prior (nominal) and its standard deviation, the largest `|s|` seen before
    /// the first reversal, the reversals' information `Σ 1/σᵢ²` and `Σ Tᵢ/σᵢ²`.
    travel_nominal: f64,
    travel_prior_std: f64,
    largest_offset: f64,
    travel_information: f64,
    travel_weighted_sum: f64,
    reversals: usize,
}

impl SliderFilter {
    fn new(travel: f64, settings: &GateEstimatorSettings, t: f64, offset: f64) -> Self {
        let var = settings.offset_noise * settings.offset_noise;
        Self {
            offset_var: var,
            x: Vector2::new(offset, 0.0),
            p: Matrix2::new(var, 0.0, 0.0, settings.speed_prior * settings.speed_prior),
            time: t,
            pending: Vec::with_capacity(settings.reversal_count),
            travel_nominal: travel,
            travel_prior_std: settings.travel_prior * travel,
            largest_offset: offset.abs(),
            travel_information: 0.0,
            travel_weighted_sum: 0.0,
            reversals: 0,
        }
    }

    /// The state and covariance predicted from the accepted estimate to `t`.
    fn predicted(&self, t: f64, s: &GateEstimatorSettings) -> (Vector2<f64>, Matrix2<f64>) {
        let dt = t - self.time;
        if dt <= 0.0 {
            return (self.x, self.p);
        }
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        let q = s.speed_process_noise;
        let qm = Matrix2::new(
            q * dt * dt * dt / 3.0,
            q * dt * dt / 2.0,
            q * dt * dt / 2.0,
            q * dt,
        );
        (f * self.x, f * self.p * f.transpose() + qm)
    }

    /// A Kalman update with the measurement `z` at `t`.
    fn accept(&mut self, t: f64, z: f64, s: &GateEstimatorSettings) {
        let (x, p) = self.predicted(t, s);
        let sv = p[(0, 0)] + self.offset_var;
        let k = p.column(0) / sv;
        self.x = x + k * (z - x[0]);
        let ikh = Matrix2::new(1.0 - k[0], 0.0, -k[1], 1.0);
        self.p = ikh * p * ikh.transpose() + k * k.transpose() * self.offset_var;
        self.time = t;
        if self.reversals == 0 {
            self.largest_offset = self.largest_offset.max(self.x[0].abs());
        }
    }

    fn update(&mut self, t: f64, z: f64, s: &GateEstimatorSettings) {
        let (x, p) = self.predicted(t, s);
        let r = z - x[0];
        let sd = (p[(0, 0)] + self.offset_var).sqrt();
        // Only a rate known in sign can reverse.
        let moving = x[1].abs() > 3.0 * p[(1, 1)].sqrt();
        if moving && r * x[1].signum() < -s.reversal_threshold * sd {
            self.pending.push((t, z));
            if self.pending.len() >= s.reversal_count {
                self.reverse(s);
            }
            return;
        }
        // The run broke: the held measurements were noise, use them in order.
        for (tp, zp) in std::mem::take(&mut self.pending) {
            self.accept(tp, zp, s);
        }
        self.accept(t, z, s);
    }

    /// Takes the held run as a reversal: the travel from the reversal point, the filter
    /// restarted on the line after it.
    fn reverse(&mut self, s: &GateEstimatorSettings) {
        let (sa, va, ta) = (self.x[0], self.x[1], self.time);
        let m = self.pending.len() as f64;
        let mean_dt = self.pending.iter().map(|(t, _)| t - ta).sum::<f64>() / m;
        let mean_z = self.pending.iter().map(|(_, z)| z).sum::<f64>() / m;
        // After the reversal s = b − v_a (t − t_a); before it s = s_a + v_a (t − t_a).
        let b = mean_z + va * mean_dt;
        let point = 0.5 * (sa + b);
        // point = ½ s_a + ½ mean(z) + ½ v_a mean_dt: its variance.
        let j = Vector2::new(0.5, 0.5 * mean_dt);
        let var = (j.transpose() * self.p * j)[(0, 0)] + self.offset_var / (4.0 * m);
        let travel = point * va.signum();
        if travel > 0.0 && var > 0.0 {
            self.travel_information += 1.0 / var;
            self.travel_weighted_sum += travel / var;
            self.reversals += 1;
        }
        let (t_last, _) = self.pending[self.pending.len() - 1];
        let d_last = t_last - ta;
        // New state at t_last: s = mean(z) − v_a (d_last − mean_dt), ṡ = −v_a.
        let jn = Matrix2::new(0.0, -(d_last - mean_dt), 0.0, -1.0);
        let q = s.speed_process_noise * d_last.max(0.0);
        self.x = Vector2::new(mean_z - va * (d_last - mean_dt), -va);
        self.p = jn * self.p * jn.transpose() + Matrix2::new(self.offset_var / m, 0.0, 0.0, q);
        self.time = t_last;
        self.pending.clear();
    }

    fn travel(&self) -> (f64, f64) {
        if self.reversals == 0 {
            (
                self.travel_nominal.max(self.largest_offset),
                self.travel_prior_std,
            )
        } else {
            (
                self.travel_weighted_sum / self.travel_information,
                self.travel_information.recip().sqrt(),
            )
        }
    }

    fn estimate(&self, time: f64, nominal: &TrackGate, s: &GateEstimatorSettings) -> GateEstimate {
        let (mut x, p) = self.predicted(time, s);
        let (travel, travel_std) = self.travel();
        // Once the travel has been measured, the estimate reverses where the gate does, also
        // while the measurements of a reversal are still held back (the filter's line runs
        // on). The reflection flips both components: the covariance is unchanged.
        if self.reversals > 0 {
            if x[0] > travel {
                x = Vector2::new(2.0 * travel - x[0], -x[1].abs());
            } else if x[0] < -travel {
                x = Vector2::new(-2.0 * travel - x[0], x[1].abs());
            }
        }
        let sign = if x[1] < 0.0 { -1.0 } else { 1.0 };
        let speed = x[1].abs();
        let mut cov = Matrix4::zeros();
        // (s, ṡ, speed = |ṡ|, travel): the speed is the rate up to its sign.
        let j = nalgebra::Matrix3x2::new(1.0, 0.0, 0.0, 1.0, 0.0, sign);
        let c3 = j * p * j.transpose();
        cov.fixed_view_mut::<3, 3>(0, 0).copy_from(&c3);
        cov[(3, 3)] = travel_std * travel_std;
        let gate = match *nominal {
            TrackGate::Linear {
                center,
                direction,
                offset,
                ..
            } => TrackGate::Linear {
                center,
                direction,
                speed,
                travel,
                // Keep the gate valid: its start range inside the estimated travel.
                offset: [
                    offset[0].clamp(-travel, travel),
                    offset[1].clamp(-travel, travel),
                ],
            },
            other => other,
        };
        GateEstimate {
            time,
            state: x,
            gate,
            parameters: [speed, travel],
            covariance: cov,
        }
    }
}

#[derive(Clone, Debug)]
enum Filter {
    /// No measurement yet.
    Empty,
    Pendulum(PendulumFilter),
    Slider(SliderFilter),
}

/// The online estimator of one gate, of either kind: feed it the gate's measured motion (the
/// pendulum's angle `θ`, the slider's offset `s`) with the measurement's time, read the gate's
/// state, its estimated parameters and their covariance.
///
/// ```
/// use highmpc::task::estimation::{GateEstimator, GateEstimatorSettings};
/// use highmpc::task::track::TrackGate;
/// use highmpc::model::Pendulum;
///
/// let nominal = TrackGate::pendulum(&Pendulum::default(), [-1.0, 1.0], [0.0, 0.0]);
/// let mut est = GateEstimator::new(&nominal, &GateEstimatorSettings::default()).unwrap();
/// let e = est.update(0.0, 1.2).unwrap();
/// assert_eq!(e.state[0], 1.2);
/// assert!(est.update(-1.0, 1.2).is_err()); // time runs forward
/// ```
#[derive(Clone, Debug)]
pub struct GateEstimator {
    nominal: TrackGate,
    settings: GateEstimatorSettings,
    filter: Filter,
    last: Option<GateEstimate>,
}

impl GateEstimator {
    /// An estimator of a gate like `nominal` (its geometry, mass and gravity are taken as
    /// known; its cord length and damping, or its speed and travel, are the priors' means).
    /// Errors name the settings' or the gate's field.
    pub fn new(nominal: &TrackGate, settings: &GateEstimatorSettings) -> Result<Self, ParamError> {
        settings.validate()?;
        nominal.validate().map_err(|e| e.within("gate"))?;
        Ok(Self {
            nominal: *nominal,
            settings: *settings,
            filter: Filter::Empty,
            last: None,
        })
    }

    /// The nominal gate the estimator started from.
    pub fn nominal(&self) -> &TrackGate {
        &self.nominal
    }

    /// The settings.
    pub fn settings(&self) -> &GateEstimatorSettings {
        &self.settings
    }

    /// Takes the measurement at time `t` \[s\] (the pendulum's angle \[rad\] or the slider's
    /// offset \[m\]) and returns the estimate at `t`. Times may be spaced irregularly but must
    /// not decrease; the first measurement starts the filter. Errors (non-finite values, time
    /// running backward) leave the estimator as it was.
    pub fn update(&mut self, t: f64, measurement: f64) -> Result<GateEstimate, ParamError> {
        finite("t", t)?;
        finite("measurement", measurement)?;
        if let Some(last) = &self.last {
            check(
                t >= last.time,
                "t",
                t,
                "a time no earlier than the previous measurement's, t =",
            )
            .map_err(|e| e.bounded_by("previous t", last.time))?;
        }
        let s = &self.settings;
        let prev = self.last.map(|e| e.time);
        let running = match (&mut self.filter, prev) {
            (Filter::Pendulum(f), Some(t0)) => {
                f.predict(t - t0, s);
                f.update(measurement);
                true
            }
            (Filter::Slider(f), Some(_)) => {
                f.update(t, measurement, s);
                true
            }
            _ => false,
        };
        if !running {
            self.filter = match self.nominal {
                TrackGate::Pendulum { .. } => {
                    let p = self.nominal.as_pendulum().unwrap_or_default();
                    Filter::Pendulum(PendulumFilter::new(p, s, measurement))
                }
                TrackGate::Linear { travel, .. } => {
                    Filter::Slider(SliderFilter::new(travel, s, t, measurement))
                }
            };
        }
        let e = match &self.filter {
            Filter::Pendulum(f) => f.estimate(t, &self.nominal),
            Filter::Slider(f) => f.estimate(t, &self.nominal, s),
            Filter::Empty => unreachable!("the filter starts above"),
        };
        self.last = Some(e);
        Ok(e)
    }

    /// The latest estimate (`None` before the first measurement).
    pub fn estimate(&self) -> Option<&GateEstimate> {
        self.last.as_ref()
    }

    /// Forgets every measurement: the next one starts the filter again from the priors.
    pub fn reset(&mut self) {
        self.filter = Filter::Empty;
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    fn nominal_pendulum() -> TrackGate {
        TrackGate::pendulum(&Pendulum::default(), [-1.0, 1.0], [-0.3, 0.3])
    }

    fn nominal_slider() -> TrackGate {
        TrackGate::Linear {
            center: [2.0, 0.0, 2.0],
            direction: [0.0, 1.0, 0.0],
            speed: 1.0,
            travel: 1.0,
            offset: [-1.0, 1.0],
        }
    }

    /// Flies the true gate from `s0` with the model's own step over irregular steps in
    /// `[dt_lo, dt_hi]`, measures it with noise `sigma`, feeds the estimator; returns the
    /// estimates and the true states at the measurement times.
    fn run(
        truth: &TrackGate,
        nominal: &TrackGate,
        s0: GateState,
        sigma: f64,
        duration: f64,
        dt: [f64; 2],
        seed: u64,
    ) -> Vec<(GateEstimate, GateState)> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let settings = GateEstimatorSettings {
            angle_noise: sigma,
            offset_noise: sigma,
            ..Default::default()
        };
        let mut est = GateEstimator::new(nominal, &settings).unwrap();
        let (mut t, mut s) = (0.0, s0);
        let mut out = Vec::new();
        while t <= duration {
            let n: f64 = rng.sample(StandardNormal);
            out.push((est.update(t, s[0] + sigma * n).unwrap(), s));
            let h = dt[0] + (dt[1] - dt[0]) * rng.random_range(0.0..1.0);
            s = truth.step(&s, h, 4);
            t += h;
        }
        out
    }

    /// The truth `horizon` ahead of a record, by the true gate's step.
    fn truth_ahead(truth: &TrackGate, s: GateState, horizon: f64) -> GateState {
        let mut s = s;
        for _ in 0..(horizon / 0.02).round() as usize {
            s = truth.step(&s, 0.02, 4);
        }
        s
    }

    /// The miss of the estimate's prediction `horizon` ahead against the truth.
    fn miss_ahead(truth: &TrackGate, record: &(GateEstimate, GateState), horizon: f64) -> f64 {
        let (e, s) = record;
        let ahead = e.state_at(e.time + horizon, 0.02, 4);
        let real = truth_ahead(truth, *s, horizon);
        (e.gate.position(&ahead) - truth.position(&real)).norm()
    }

    /// A cord 1.3 × and a damping 2 × the nominal the estimator starts from, the angle measured
    /// with σ = 0.01 rad at irregular intervals: L within 1 % from 3 s on, b within 10 % from
    /// 10 s on, both within 3 reported standard deviations at 12 s, the gate predicted 1 s ahead
    /// within 3 cm from 3 s on.
    #[test]
    fn pendulum_parameters_converge_from_a_wrong_prior() {
        let nominal = nominal_pendulum();
        let p = Pendulum {
            length: 1.3 * 2.0,
            damping: 2.0 * 0.1,
            ..Default::default()
        };
        let truth = TrackGate::pendulum(&p, [-1.0, 1.0], [-0.3, 0.3]);
        let cases = [
            (1, GateState::new(1.2, 0.3), [0.015, 0.025]),
            (2, GateState::new(-0.6, -0.8), [0.01, 0.1]),
        ];
        for (seed, s0, dt) in cases {
            let rec = run(&truth, &nominal, s0, 0.01, 12.0, dt, seed);
            let (mut worst_l, mut worst_b, mut worst_miss) = (0.0f64, 0.0f64, 0.0f64);
            for (i, r) in rec.iter().enumerate() {
                let (e, _) = r;
                if e.time >= 3.0 && e.time <= 11.0 {
                    worst_l = worst_l.max((e.parameters[0] - p.length).abs() / p.length);
                    if i % 10 == 0 {
                        worst_miss = worst_miss.max(miss_ahead(&truth, r, 1.0));
                    }
                }
                if e.time >= 10.0 {
                    worst_b = worst_b.max((e.parameters[1] - p.damping).abs() / p.damping);
                }
            }
            let (last, s_last) = rec[rec.len() - 1];
            let sd = last.parameter_std();
            eprintln!(
                "pendulum seed {seed}: worst rel err of L from 3 s {worst_l:.4}, of b from 10 s {worst_b:.4}, 1 s-ahead miss from 3 s {worst_miss:.4} m; at {:.2} s L {:.4} ± {:.4}, b {:.4} ± {:.4}, θ err {:.4}",
                last.time, last.parameters[0], sd[0], last.parameters[1], sd[1], last.state[0] - s_last[0]
            );
            assert!(worst_l < 0.01, "L: {worst_l}");
            assert!(worst_b < 0.1, "b: {worst_b}");
            assert!(worst_miss < 0.03, "miss {worst_miss}");
            assert!((last.parameters[0] - p.length).abs() < 3.0 * sd[0]);
            assert!((last.parameters[1] - p.damping).abs() < 3.0 * sd[1]);
            assert!((last.state[0] - s_last[0]).abs() < 0.01);
            assert!(last.gate.validate().is_ok());
        }
    }

    /// Sliders faster and with a longer travel than the nominal (the prior is passed before
    /// the first reversal), and slower with a shorter one (the gate reverses before the prior
    /// says), measured with σ = 1 cm at irregular intervals: the speed within 3 cm/s and the
    /// travel within 2 cm from 2.5 s on (after the first reversals), the offset within 3 cm, the
    /// gate predicted 1 s ahead within 5 cm from 3 s on.
    #[test]
    fn slider_speed_and_travel_converge() {
        let nominal = nominal_slider();
        let slider = |speed: f64, travel: f64| TrackGate::Linear {
            center: [2.0, 0.0, 2.0],
            direction: [0.0, 1.0, 0.0],
            speed,
            travel,
            offset: [-travel, travel],
        };
        let cases = [
            (3, slider(1.4, 1.3), GateState::new(0.2, 1.4)),
            (4, slider(1.4, 1.3), GateState::new(-1.0, -1.4)),
            (5, slider(0.6, 0.7), GateState::new(0.1, -0.6)),
        ];
        for (seed, truth, s0) in cases {
            let TrackGate::Linear { speed, travel, .. } = truth else {
                unreachable!()
            };
            let rec = run(&truth, &nominal, s0, 0.01, 8.0, [0.015, 0.025], seed);
            let mut worst = [0.0f64; 4];
            for (i, r) in rec.iter().enumerate() {
                let (e, s) = r;
                if e.time < 2.5 {
                    continue;
                }
                worst[0] = worst[0].max((e.parameters[0] - speed).abs());
                worst[1] = worst[1].max((e.parameters[1] - travel).abs());
                worst[2] = worst[2].max((e.state[0] - s[0]).abs());
                if e.time >= 3.0 && e.time <= 7.0 && i % 5 == 0 {
                    worst[3] = worst[3].max(miss_ahead(&truth, r, 1.0));
                }
            }
            let (last, _) = rec[rec.len() - 1];
            eprintln!(
                "slider seed {seed}: worst from 2.5 s |speed err| {:.4}, |travel err| {:.4}, |s err| {:.4}, 1 s-ahead miss from 3 s {:.4}; at 8 s speed {:.4} ± {:.4}, travel {:.4} ± {:.4}",
                worst[0], worst[1], worst[2], worst[3], last.parameters[0], last.parameter_std()[0], last.parameters[1], last.parameter_std()[1]
            );
            assert!(worst[0] < 0.03 && worst[1] < 0.02, "{worst:?}");
            assert!(worst[2] < 0.03 && worst[3] < 0.05, "{worst:?}");
            assert!(last.gate.validate().is_ok());
        }
    }

    #[test]
    fn bad_settings_and_measurements_are_rejected_naming_the_field() {
        let bad = GateEstimatorSettings {
            angle_noise: -1.0,
            ..Default::default()
        };
        let e = GateEstimator::new(&nominal_pendulum(), &bad).unwrap_err();
        assert_eq!(e.path, "angle_noise");
        let bad = GateEstimatorSettings {
            reversal_count: 0,
            ..Default::default()
        };
        assert_eq!(
            GateEstimator::new(&nominal_slider(), &bad)
                .unwrap_err()
                .path,
            "reversal_count"
        );
        let TrackGate::Linear { center, .. } = nominal_slider() else {
            unreachable!()
        };
        let bad_gate = TrackGate::Linear {
            center,
            direction: [0.0; 3],
            speed: 1.0,
            travel: 1.0,
            offset: [0.0, 0.0],
        };
        let e = GateEstimator::new(&bad_gate, &GateEstimatorSettings::default()).unwrap_err();
        assert_eq!(e.path, "gate.direction");
        for gate in [nominal_pendulum(), nominal_slider()] {
            let mut est = GateEstimator::new(&gate, &GateEstimatorSettings::default()).unwrap();
            assert!(est.estimate().is_none());
            est.update(1.0, 0.5).unwrap();
            assert_eq!(est.update(0.9, 0.5).unwrap_err().path, "t");
            assert_eq!(est.update(1.1, f64::NAN).unwrap_err().path, "measurement");
            assert_eq!(est.update(f64::INFINITY, 0.5).unwrap_err().path, "t");
            // Nothing changed: the same time again is accepted (a repeated measurement).
            let e = est.update(1.0, 0.5).unwrap();
            assert_eq!(e.time, 1.0);
            est.reset();
            assert!(est.estimate().is_none());
            assert_eq!(est.update(0.0, 0.25).unwrap().state[0], 0.25);
        }
    }
}
