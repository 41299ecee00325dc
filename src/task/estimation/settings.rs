//! Which estimators the closed loop runs (the configuration's `[estimation]` table; `--estimate
//! gate|disturbance` and `--compensate-delay` on `eval` and `fly`).

use super::{DisturbanceSettings, GateEstimatorSettings};
use crate::param::{fmt_f64, non_negative, ParamError};

crate::schema! {
/// The estimators of the closed loop. Everything is off by default: the controller
/// then runs exactly as without this table.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimationSettings {
    /// Estimate every gate's state and parameters (a pendulum's cord length and damping, a
    /// sliding gate's speed and travel) from its measured angle or offset, and predict the
    /// gates with the estimates.
    pub gate: bool,
    /// Estimate the quadrotor's thrust scale and a constant external acceleration (wind) from
    /// its measured state, and give them to the MPC's model.
    pub disturbance: bool,
    /// Plan from the state predicted over the known actuation delay with the inputs already
    /// sent (and the gates predicted over it too).
    pub compensate_delay: bool,
    /// The known actuation delay the compensation assumes \[s\]; finite, >= 0, a whole number
    /// of simulation steps. Absent (the default): the simulated world's own delay
    /// (`perturbation.delay`), as if measured beforehand.
    pub delay: Option<f64>,
    /// The gate estimator's noise levels and priors.
    pub gate_estimator: GateEstimatorSettings,
    /// The disturbance estimator's noise levels and priors.
    pub disturbance_estimator: DisturbanceSettings,
}
}

impl EstimationSettings {
    /// Whether any part is switched on.
    pub fn any(&self) -> bool {
        self.gate || self.disturbance || self.compensate_delay
    }

    /// Checks the ranges documented on the fields, the delay against the control period
    /// `step` \[s\]. Errors name the field (`delay`, `gate_estimator.angle_noise`, ...).
    pub fn validate(&self, step: f64) -> Result<(), ParamError> {
        if let Some(delay) = self.delay {
            non_negative("delay", delay)?;
            crate::param::whole_steps("delay", delay, step, "simulation")?;
        }
        self.gate_estimator
            .validate()
            .map_err(|e| e.within("gate_estimator"))?;
        self.disturbance_estimator
            .validate()
            .map_err(|e| e.within("disturbance_estimator"))
    }

    /// The same settings with the delay known: `delay` if set, else `world_delay` (the
    /// simulated world's).
    pub fn with_known_delay(&self, world_delay: f64) -> Self {
        Self {
            delay: Some(self.delay.unwrap_or(world_delay)),
            ..*self
        }
    }

    /// A short description: `off`, or the parts switched on (`gate + disturbance + delay
    /// compensation (0.08 s)`).
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.gate {
            parts.push("gate".to_string());
        }
        if self.disturbance {
            parts.push("disturbance".to_string());
        }
        if self.compensate_delay {
            parts.push(match self.delay {
                Some(d) => format!("delay compensation ({} s)", fmt_f64(d)),
                None => "delay compensation (the world's delay)".to_string(),
            });
        }
        if parts.is_empty() {
            "off".into()
        } else {
            parts.join(" + ")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_off_and_errors_name_the_field() {
        let d = EstimationSettings::default();
        assert!(!d.any());
        assert_eq!(d.describe(), "off");
        d.validate(0.02).unwrap();
        let bad = EstimationSettings {
            delay: Some(0.03),
            ..d
        };
        let e = bad.validate(0.02).unwrap_err();
        assert_eq!(e.path, "delay");
        assert!(e.to_string().contains("whole number"), "{e}");
        let e = EstimationSettings {
            delay: Some(-0.02),
            ..d
        }
        .validate(0.02)
        .unwrap_err();
        assert_eq!(e.path, "delay");
        let mut bad = d;
        bad.gate_estimator.angle_noise = 0.0;
        assert_eq!(
            bad.validate(0.02).unwrap_err().path,
            "gate_estimator.angle_noise"
        );
        let mut bad = d;
        bad.disturbance_estimator.min_thrust_scale = -1.0;
        assert_eq!(
            bad.validate(0.02).unwrap_err().path,
            "disturbance_estimator.min_thrust_scale"
        );
        let on = EstimationSettings {
            gate: true,
            compensate_delay: true,
            ..d
        };
        assert_eq!(on.with_known_delay(0.08).delay, Some(0.08));
        let set = EstimationSettings {
            delay: Some(0.04),
            ..on
        };
        assert_eq!(set.with_known_delay(0.08).delay, Some(0.04));
        assert_eq!(
            on.with_known_delay(0.08).describe(),
            "gate + delay compensation (0.08 s)"
        );
    }
}
