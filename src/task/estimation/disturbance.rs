//! Online estimation of the quadrotor's thrust scale `k` and constant external acceleration `d`
//! (wind) from its measured state and the inputs the plant applied.
//!
//! Given the attitude and the input, the motion is linear in `(k, d)`: over an interval with the
//! input held, `v₊ = v + k φᵥ + (d − g e_z) Δt` and `p₊ = p + v Δt + k φₚ + (d − g e_z) Δt²/2`,
//! where `φᵥ`, `φₚ` are the integrals of the thrust direction times `c`, computed by the same RK4
//! as the plant from the measured attitude and the body rates (the attitude kinematics do not
//! depend on `k` or `d`). So a *linear* Kalman filter over `(p, v, k, d)` (10 states), measuring
//! `p` and `v`, estimates them exactly in the linear-Gaussian sense: it weighs the position and
//! the velocity noise properly (differencing noisy velocities, as a least-squares fit on the
//! increments would, correlates consecutive residuals), and the random walks on `k` and `d`
//! are its forgetting: the estimates follow slow changes. A white acceleration on `v` covers
//! what the model leaves out (drag, the attitude's measurement noise in `φ`).

use super::super::mpc::{Input, State};
use crate::model::{rk4_step, ContinuousModel, Quadrotor};
use crate::param::{check, finite, non_negative, positive, ParamError};
use nalgebra::{Matrix4, SMatrix, SVector};

crate::schema! {
/// The disturbance estimator's noise levels and priors.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DisturbanceSettings {
    /// Standard deviation of each measured position component \[m\]; finite, > 0.
    pub position_noise: f64,
    /// Standard deviation of each measured velocity component \[m/s\]; finite, > 0.
    pub velocity_noise: f64,
    /// Standard deviation of each component of the measured attitude's error \[rad\]; finite,
    /// >= 0. It tilts the thrust direction the filter integrates: an acceleration error of
    /// about `k c σ` per step, added to the process noise.
    pub attitude_noise: f64,
    /// Spectral density of a white acceleration the model leaves out \[m²/s³\]; finite, >= 0.
    pub acceleration_process_noise: f64,
    /// Prior standard deviation of the thrust scale around the model's; finite, > 0.
    pub thrust_scale_prior: f64,
    /// Prior standard deviation of each component of the external acceleration around the
    /// model's \[m/s²\]; finite, > 0.
    pub acceleration_prior: f64,
    /// Spectral density of the thrust scale's random walk (its forgetting) \[1/s\]; finite,
    /// >= 0 (0: constant).
    pub thrust_scale_process_noise: f64,
    /// Spectral density of the external acceleration's random walk \[m²/s⁵\]; finite, >= 0.
    pub acceleration_random_walk: f64,
    /// Smallest thrust scale reported (keeps the model valid, `k > 0`); finite, > 0.
    pub min_thrust_scale: f64,
}
}

impl Default for DisturbanceSettings {
    fn default() -> Self {
        Self {
            position_noise: 0.02,
            velocity_noise: 0.05,
            attitude_noise: 0.02,
            acceleration_process_noise: 0.01,
            thrust_scale_prior: 0.2,
            acceleration_prior: 3.0,
            thrust_scale_process_noise: 1e-4,
            acceleration_random_walk: 1e-2,
            min_thrust_scale: 0.1,
        }
    }
}

impl DisturbanceSettings {
    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("position_noise", self.position_noise)?;
        positive("velocity_noise", self.velocity_noise)?;
        non_negative("attitude_noise", self.attitude_noise)?;
        non_negative(
            "acceleration_process_noise",
            self.acceleration_process_noise,
        )?;
        positive("thrust_scale_prior", self.thrust_scale_prior)?;
        positive("acceleration_prior", self.acceleration_prior)?;
        non_negative(
            "thrust_scale_process_noise",
            self.thrust_scale_process_noise,
        )?;
        non_negative("acceleration_random_walk", self.acceleration_random_walk)?;
        positive("min_thrust_scale", self.min_thrust_scale)
    }
}

/// The estimated disturbances after a measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DisturbanceEstimate {
    /// Time of the measurement \[s\].
    pub time: f64,
    /// Estimated thrust scale `k` (at least the settings' `min_thrust_scale`).
    pub thrust_scale: f64,
    /// Estimated external acceleration `d` \[m/s²\].
    pub acceleration: [f64; 3],
    /// Covariance of `(k, d_x, d_y, d_z)`.
    pub covariance: Matrix4<f64>,
    /// The model with the estimates: the nominal quadrotor with `thrust_scale` and
    /// `acceleration` replaced (valid: give it to the MPC, e.g. through
    /// [`QuadrotorRk4::set_quadrotor`](crate::model::QuadrotorRk4::set_quadrotor)).
    pub model: Quadrotor,
}

impl DisturbanceEstimate {
    /// Standard deviations of `(k, d_x, d_y, d_z)`.
    pub fn std(&self) -> [f64; 4] {
        [0, 1, 2, 3].map(|i| self.covariance[(i, i)].sqrt())
    }
}

/// Filter state: `(p, v, k, d)`.
const N: usize = 10;
/// The longest RK4 sub-step of the thrust integrals \[s\] (the simulation's 0.02 s / 4).
const MAX_SUBSTEP: f64 = 0.005;

/// The online estimator of the thrust scale and the external acceleration (see the module
/// documentation).
///
/// Call [`Self::update`] at every measurement with the input the plant applied since the
/// previous one (with an actuation delay, the delayed input, e.g. from
/// [`InputBuffer`](super::InputBuffer)).
#[derive(Clone, Debug)]
pub struct DisturbanceEstimator {
    nominal: Quadrotor,
    settings: DisturbanceSettings,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    last: Option<(f64, State)>,
    estimate: Option<DisturbanceEstimate>,
}

impl DisturbanceEstimator {
    /// An estimator around `nominal` (its gravity is known; its `thrust_scale` and
    /// `acceleration` are the priors' means). Errors name the field.
    pub fn new(nominal: &Quadrotor, settings: &DisturbanceSettings) -> Result<Self, ParamError> {
        settings.validate()?;
        nominal
            .validate()
            .map_err(|crate::model::ModelError::InvalidParameter(e)| e.within("quadrotor"))?;
        Ok(Self {
            nominal: *nominal,
            settings: *settings,
            x: SVector::zeros(),
            p: SMatrix::zeros(),
            last: None,
            estimate: None,
        })
    }

    /// The settings.
    pub fn settings(&self) -> &DisturbanceSettings {
        &self.settings
    }

    /// Takes the state measured at `t` \[s\] (position, attitude, velocity, as
    /// [`PerturbedPlant::measure`](super::super::PerturbedPlant::measure) gives it) and the input
    /// the plant applied from the previous measurement to `t` (ignored at the first), and
    /// returns the estimate. Times may be spaced irregularly but must not decrease. Errors
    /// (non-finite values, time running backward) leave the estimator as it was.
    pub fn update(
        &mut self,
        t: f64,
        measured: &State,
        applied: &Input,
    ) -> Result<DisturbanceEstimate, ParamError> {
        finite("t", t)?;
        // The field's name is formatted only on failure (this runs every control step).
        if let Some(i) = measured.iter().position(|v| !v.is_finite()) {
            finite(&format!("measured[{i}]"), measured[i])?;
        }
        if let Some(i) = applied.iter().position(|v| !v.is_finite()) {
            finite(&format!("applied[{i}]"), applied[i])?;
        }
        let s = self.settings;
        match self.last {
            None => self.start(measured),
            Some((t0, x0)) => {
                check(
                    t >= t0,
                    "t",
                    t,
                    "a time no earlier than the previous measurement's, t =",
                )
                .map_err(|e| e.bounded_by("previous t", t0))?;
                self.predict(t - t0, &x0, applied);
                self.correct(measured, &s);
            }
        }
        self.last = Some((t, *measured));
        let e = self.current(t);
        self.estimate = Some(e);
        Ok(e)
    }

    /// The latest estimate (`None` before the first measurement).
    pub fn estimate(&self) -> Option<&DisturbanceEstimate> {
        self.estimate.as_ref()
    }

    /// Forgets every measurement: the next one starts again from the priors.
    pub fn reset(&mut self) {
        self.last = None;
        self.estimate = None;
    }

    fn start(&mut self, measured: &State) {
        let s = &self.settings;
        self.x.fill(0.0);
        self.p.fill(0.0);
        for i in 0..3 {
            self.x[i] = measured[i];
            self.x[3 + i] = measured[7 + i];
            self.x[7 + i] = self.nominal.acceleration[i];
            self.p[(i, i)] = s.position_noise * s.position_noise;
            self.p[(3 + i, 3 + i)] = s.velocity_noise * s.velocity_noise;
            self.p[(7 + i, 7 + i)] = s.acceleration_prior * s.acceleration_prior;
        }
        self.x[6] = self.nominal.thrust_scale;
        self.p[(6, 6)] = s.thrust_scale_prior * s.thrust_scale_prior;
    }

    /// The thrust integrals `(φₚ, φᵥ)` over `dt` from the measured attitude of `x0` under `u`:
    /// RK4 of the model with `k = 1`, no gravity, no external acceleration.
    fn thrust_integrals(&self, dt: f64, x0: &State, u: &Input) -> ([f64; 3], [f64; 3]) {
        let unit = Quadrotor {
            gravity: 0.0,
            thrust_scale: 1.0,
            acceleration: [0.0; 3],
        };
        let mut x = *x0;
        let n = x.fixed_rows::<4>(3).norm();
        if n > 0.0 {
            let q = x.fixed_rows::<4>(3) / n;
            x.fixed_rows_mut::<4>(3).copy_from(&q);
        }
        for i in 0..3 {
            x[i] = 0.0;
            x[7 + i] = 0.0;
        }
        let substeps = (dt / MAX_SUBSTEP).ceil().max(1.0) as usize;
        let next = rk4_step(|s| unit.f(s, u), &x, dt, substeps);
        ([next[0], next[1], next[2]], [next[7], next[8], next[9]])
    }

    fn predict(&mut self, dt: f64, x0: &State, u: &Input) {
        if dt <= 0.0 {
            return;
        }
        let (phi_p, phi_v) = self.thrust_integrals(dt, x0, u);
        let g = self.nominal.gravity;
        let mut f = SMatrix::<f64, N, N>::identity();
        for i in 0..3 {
            f[(i, 3 + i)] = dt;
            f[(i, 6)] = phi_p[i];
            f[(i, 7 + i)] = 0.5 * dt * dt;
            f[(3 + i, 6)] = phi_v[i];
            f[(3 + i, 7 + i)] = dt;
        }
        let mut x = f * self.x;
        x[2] -= 0.5 * g * dt * dt;
        x[5] -= g * dt;
        let s = &self.settings;
        let mut q = SMatrix::<f64, N, N>::zeros();
        let qa = s.acceleration_process_noise;
        for i in 0..3 {
            q[(i, i)] = qa * dt * dt * dt / 3.0;
            q[(i, 3 + i)] = qa * dt * dt / 2.0;
            q[(3 + i, i)] = qa * dt * dt / 2.0;
            q[(3 + i, 3 + i)] = qa * dt;
            q[(7 + i, 7 + i)] = s.acceleration_random_walk * dt;
        }
        q[(6, 6)] = s.thrust_scale_process_noise * dt;
        // The attitude's error tilts the whole step's thrust the same way: a fully correlated
        // velocity error `a = k c σ dt` and position error `a dt / 2` per component.
        let a = self.x[6].abs() * u[0].abs() * s.attitude_noise * dt;
        for i in 0..3 {
            q[(i, i)] += 0.25 * a * a * dt * dt;
            q[(i, 3 + i)] += 0.5 * a * a * dt;
            q[(3 + i, i)] += 0.5 * a * a * dt;
            q[(3 + i, 3 + i)] += a * a;
        }
        self.x = x;
        self.p = f * self.p * f.transpose() + q;
    }

    fn correct(&mut self, measured: &State, s: &DisturbanceSettings) {
        // Measured p, v: rows 0..3 and 3..6 of the filter state.
        let mut z = SVector::<f64, 6>::zeros();
        let mut r = SMatrix::<f64, 6, 6>::zeros();
        for i in 0..3 {
            z[i] = measured[i];
            z[3 + i] = measured[7 + i];
            r[(i, i)] = s.position_noise * s.position_noise;
            r[(3 + i, 3 + i)] = s.velocity_noise * s.velocity_noise;
        }
        let innovation = z - self.x.fixed_rows::<6>(0);
        let ph: SMatrix<f64, N, 6> = self.p.fixed_columns::<6>(0).into_owned();
        let sm: SMatrix<f64, 6, 6> = self.p.fixed_view::<6, 6>(0, 0) + r;
        let Some(chol) = sm.cholesky() else {
            return;
        };
        // K = P Hᵀ S⁻¹ (S symmetric): solve S Kᵀ = H P.
        let k: SMatrix<f64, N, 6> = chol.solve(&ph.transpose()).transpose();
        self.x += k * innovation;
        // P − K H P, symmetrised (a tenth of the Joseph form's cost; S is well conditioned by
        // the measurement noise, so rounding cannot make P indefinite).
        let p = self.p - k * ph.transpose();
        self.p = (p + p.transpose()) * 0.5;
    }

    fn current(&self, t: f64) -> DisturbanceEstimate {
        let k = self.x[6].max(self.settings.min_thrust_scale);
        let d = [self.x[7], self.x[8], self.x[9]];
        let cov = self.p.fixed_view::<4, 4>(6, 6).into_owned();
        DisturbanceEstimate {
            time: t,
            thrust_scale: k,
            acceleration: d,
            covariance: cov,
            model: Quadrotor {
                thrust_scale: k,
                acceleration: d,
                ..self.nominal
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Pendulum;
    use crate::task::{Perturbation, PerturbedPlant};

    /// Flies the perturbed plant (thrust 0.85 ×, wind, the perturbation's measurement noise)
    /// under a varied, bounded input sequence; returns the estimates.
    fn fly(
        thrust_scale: f64,
        wind: [f64; 3],
        noise: [f64; 3],
        duration: f64,
        seed: u64,
    ) -> Vec<DisturbanceEstimate> {
        let nominal = Quadrotor::default();
        let plant_model = Quadrotor {
            thrust_scale,
            acceleration: wind,
            ..nominal
        };
        // The measurement noise of the perturbation (the plant itself is `plant_model`).
        let p = Perturbation {
            obs_noise_pos: noise[0],
            obs_noise_vel: noise[1],
            obs_noise_att: noise[2],
            ..Default::default()
        };
        let mut sensor = PerturbedPlant::new(p, nominal, Pendulum::default(), 0.02, seed);
        let settings = DisturbanceSettings {
            position_noise: noise[0].max(1e-3),
            velocity_noise: noise[1].max(1e-3),
            attitude_noise: noise[2],
            ..Default::default()
        };
        let mut est = DisturbanceEstimator::new(&nominal, &settings).unwrap();
        let mut x = State::from([0.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let mut out = Vec::new();
        let mut u = nominal.hover_input();
        let (mut t, dt) = (0.0, 0.02);
        while t <= duration + 1e-9 {
            out.push(est.update(t, &sensor.measure(&x), &u).unwrap());
            // A wobbling input: thrust around hover, rates that tilt back and forth (a
            // quadrotor that keeps still would not separate k from d_z).
            let w = 2.0 * std::f64::consts::PI * t;
            u = Input::new(
                11.0 + 5.0 * (0.7 * w).sin(),
                1.5 * (0.9 * w).cos() - 0.5 * x[4],
                1.2 * (0.5 * w).sin() - 0.5 * x[5],
                0.0,
            );
            x = rk4_step(|s| plant_model.f(s, &u), &x, dt, 4);
            t += dt;
        }
        out
    }

    /// Thrust 0.85 × commanded and a wind of (2, −1.5, 0) m/s², measured with the
    /// perturbation sweep's middle and hardest noise levels: from the nominal prior (k = 1,
    /// d = 0) the estimates stay within the tolerance from the stated time on (checked at
    /// every step up to 5 s), and the error at 5 s is within 3 reported standard deviations.
    #[test]
    fn thrust_scale_and_wind_converge_under_measurement_noise() {
        let wind = [2.0, -1.5, 0.0];
        // (noise σ of position, velocity, attitude; seed; from time; tolerance on k, on d).
        let cases = [
            ([0.02, 0.05, 0.02], 5, 2.0, 0.02, 0.15),
            ([0.1, 0.2, 0.1], 6, 3.0, 0.05, 0.5),
        ];
        for (noise, seed, from, tol_k, tol_d) in cases {
            let est = fly(0.85, wind, noise, 5.0, seed);
            let mut worst = [0.0f64; 2];
            for e in est.iter().filter(|e| e.time >= from - 1e-9) {
                worst[0] = worst[0].max((e.thrust_scale - 0.85).abs());
                for i in 0..3 {
                    worst[1] = worst[1].max((e.acceleration[i] - wind[i]).abs());
                }
            }
            let last = est[est.len() - 1];
            eprintln!(
                "noise {noise:?}: from {from} s, worst |k − 0.85| {:.4}, |d − wind| {:.3}; at 5 s k {:.4} d {:?} std {:?}",
                worst[0], worst[1], last.thrust_scale, last.acceleration, last.std()
            );
            assert!(worst[0] < tol_k && worst[1] < tol_d, "{noise:?}: {worst:?}");
            let sd = last.std();
            assert!((last.thrust_scale - 0.85).abs() < 3.0 * sd[0]);
            for i in 0..3 {
                assert!((last.acceleration[i] - wind[i]).abs() < 3.0 * sd[1 + i]);
            }
            assert_eq!(last.model.thrust_scale, last.thrust_scale);
            assert!(last.model.validate().is_ok());
        }
    }

    /// A plant that is the model: the estimates stay at the nominal (no drift from noise).
    #[test]
    fn a_nominal_plant_gives_nominal_estimates() {
        let est = fly(1.0, [0.0; 3], [0.02, 0.05, 0.02], 4.0, 7);
        let e = est[est.len() - 1];
        assert!((e.thrust_scale - 1.0).abs() < 0.03, "{e:?}");
        assert!(e.acceleration.iter().all(|d| d.abs() < 0.3), "{e:?}");
    }

    #[test]
    fn bad_settings_and_measurements_are_rejected_naming_the_field() {
        let q = Quadrotor::default();
        let bad = DisturbanceSettings {
            velocity_noise: 0.0,
            ..Default::default()
        };
        let e = DisturbanceEstimator::new(&q, &bad).unwrap_err();
        assert_eq!(e.path, "velocity_noise");
        let bad_q = Quadrotor {
            thrust_scale: -1.0,
            ..q
        };
        let e = DisturbanceEstimator::new(&bad_q, &DisturbanceSettings::default()).unwrap_err();
        assert_eq!(e.path, "quadrotor.thrust_scale");
        let mut est = DisturbanceEstimator::new(&q, &DisturbanceSettings::default()).unwrap();
        let x = State::from([0.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let u = q.hover_input();
        est.update(1.0, &x, &u).unwrap();
        assert_eq!(est.update(0.5, &x, &u).unwrap_err().path, "t");
        let mut nan = x;
        nan[8] = f64::NAN;
        assert_eq!(est.update(2.0, &nan, &u).unwrap_err().path, "measured[8]");
        // The errors changed nothing; hovering where the model says keeps the prior.
        let e = est.update(1.02, &x, &u).unwrap();
        assert!((e.thrust_scale - 1.0).abs() < 1e-3 && e.time == 1.02);
        est.reset();
        assert!(est.estimate().is_none());
    }
}
