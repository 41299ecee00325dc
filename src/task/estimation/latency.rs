//! Latency compensation: with a known actuation delay of `n` control steps, the input planned
//! now acts only `n` steps later, and until then the plant applies the `n` inputs already sent.
//! The MPC should therefore plan from the state predicted over the delay with those inputs.
//!
//! [`InputBuffer`] keeps them exactly as
//! [`PerturbedPlant::actuate`](super::super::PerturbedPlant::actuate) does: it starts with `n`
//! copies of the hover input, and each input sent is pushed at the back while the oldest leaves
//! at the front (that oldest is what the plant applies at this step).

use super::super::mpc::{Input, State};
use crate::model::{rk4_step, ContinuousModel};
use crate::param::{check, non_negative, positive, ParamError};
use std::collections::VecDeque;

/// The inputs sent but not yet applied by a plant with a delay of `n` control steps.
///
/// ```
/// use highmpc::task::estimation::InputBuffer;
/// use highmpc::model::Quadrotor;
/// use nalgebra::SVector;
///
/// let q = Quadrotor::default();
/// let mut buffer = InputBuffer::new(2, q.hover_input());
/// let u = SVector::<f64, 4>::new(12.0, 0.0, 0.0, 0.0);
/// assert_eq!(buffer.push(u), q.hover_input()); // what the plant applies now
/// let x = SVector::<f64, 10>::from([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
/// // The state two steps ahead: one step of hover, then one of `u`.
/// let ahead = buffer.predict(&x, &q, 0.02, 4);
/// assert!(ahead[9] > 0.0);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct InputBuffer {
    pending: VecDeque<Input>,
    initial: Input,
}

impl InputBuffer {
    /// A buffer for a delay of `steps` control steps, filled with `initial` (the plant's
    /// input before the first command: the hover input, as in
    /// [`PerturbedPlant::new`](super::super::PerturbedPlant::new)).
    pub fn new(steps: usize, initial: Input) -> Self {
        Self {
            pending: std::iter::repeat_n(initial, steps).collect(),
            initial,
        }
    }

    /// A buffer for a delay of `delay` seconds with control steps of `step` seconds: the delay
    /// must be a whole number of steps (within 1e-9), as the plant's. Errors name the field.
    pub fn from_delay(delay: f64, step: f64, initial: Input) -> Result<Self, ParamError> {
        positive("step", step)?;
        non_negative("delay", delay)?;
        let steps = crate::param::whole_steps("delay", delay, step, "control")?;
        check(
            delay / step <= 1e6,
            "delay",
            delay,
            "at most 1e6 control steps",
        )?;
        Ok(Self::new(steps, initial))
    }

    /// The delay in control steps.
    pub fn steps(&self) -> usize {
        self.pending.len()
    }

    /// The inputs the plant will still apply, oldest (the next applied) first.
    pub fn pending(&self) -> impl Iterator<Item = &Input> + '_ {
        self.pending.iter()
    }

    /// Records the input sent now; returns the one the plant applies at this step (the oldest,
    /// or `commanded` itself without delay), as the plant's own delay line does.
    pub fn push(&mut self, commanded: Input) -> Input {
        self.pending.push_back(commanded);
        self.pending.pop_front().unwrap_or(commanded)
    }

    /// The state `steps()` control steps after `state`, under the inputs the plant will still
    /// apply, each held for `step` seconds and integrated like the plant (RK4 with `substeps`
    /// sub-steps of `model`'s `f`). Without delay, `state` itself.
    pub fn predict(
        &self,
        state: &State,
        model: &impl ContinuousModel<10, 4>,
        step: f64,
        substeps: usize,
    ) -> State {
        self.pending.iter().fold(*state, |x, u| {
            rk4_step(|s| model.f(s, u), &x, step, substeps.max(1))
        })
    }

    /// Back to `steps()` copies of the initial input (a new episode).
    pub fn reset(&mut self) {
        let n = self.pending.len();
        self.pending.clear();
        self.pending.extend(std::iter::repeat_n(self.initial, n));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Pendulum, Quadrotor};
    use crate::task::{Perturbation, PerturbedPlant};

    /// With the nominal model as the plant and a delay of n steps, the prediction made at step
    /// k from the true state equals the plant's state at step k + n (the plant's own delay line
    /// and integration), to rounding.
    #[test]
    fn prediction_over_the_delay_is_the_plants_future_state() {
        let quad = Quadrotor::default();
        for n in [0usize, 1, 2, 4] {
            let p = Perturbation {
                delay: 0.02 * n as f64,
                ..Default::default()
            };
            let mut plant = PerturbedPlant::new(p, quad, Pendulum::default(), 0.02, 1);
            let mut buffer = InputBuffer::from_delay(p.delay, 0.02, quad.hover_input()).unwrap();
            assert_eq!(buffer.steps(), n);
            let mut x = State::from([0.0, 0.5, 2.0, 1.0, 0.0, 0.0, 0.0, 0.3, -0.2, 0.1]);
            let (mut states, mut predictions) = (vec![x], vec![]);
            for k in 0..60 {
                predictions.push(buffer.predict(&x, &quad, 0.02, 4));
                let t = k as f64 * 0.02;
                let u = Input::new(
                    10.0 + 4.0 * (3.0 * t).sin(),
                    2.0 * (5.0 * t).cos(),
                    -1.5 * (2.0 * t).sin(),
                    0.5,
                );
                let applied = plant.actuate(u);
                assert_eq!(buffer.push(u), applied, "n {n} step {k}");
                x = rk4_step(|s| plant.f(s, &applied), &x, 0.02, 4);
                states.push(x);
            }
            for (k, pred) in predictions.iter().enumerate().take(60 - n) {
                let err = (pred - states[k + n]).amax();
                assert!(err < 1e-12, "n {n} step {k}: {err}");
            }
            // A prediction that ignores the buffer (planning from the measured state) is off.
            if n >= 2 {
                let err = (states[20] - states[20 + n]).amax();
                assert!(err > 1e-3, "n {n}: {err}");
            }
        }
    }

    #[test]
    fn the_delay_must_be_whole_steps_and_reset_refills() {
        let h = Quadrotor::default().hover_input();
        let e = InputBuffer::from_delay(0.03, 0.02, h).unwrap_err();
        assert_eq!(e.path, "delay");
        assert_eq!(
            InputBuffer::from_delay(0.0, 0.0, h).unwrap_err().path,
            "step"
        );
        assert_eq!(
            InputBuffer::from_delay(-0.02, 0.02, h).unwrap_err().path,
            "delay"
        );
        let mut b = InputBuffer::from_delay(0.06, 0.02, h).unwrap();
        assert_eq!(b.steps(), 3);
        b.push(h * 2.0);
        assert_eq!(b.pending().last(), Some(&(h * 2.0)));
        b.reset();
        assert!(b.pending().all(|u| *u == h) && b.steps() == 3);
    }
}
