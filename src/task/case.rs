//! A case: the start of one MPC solve (quadrotor state, gate state, traversal time, mode), as
//! read from the JSON of `highmpc solve --case`.

use super::mpc::{GateState, Mode, MpcConfig, State};
use super::track::TrackDecision;
use serde::Deserialize;

/// A bad case file: names the field and what was expected.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CaseError {
    /// The text is not JSON of the expected shape (unknown or missing field, wrong type): what
    /// is wrong and where, followed by what a case looks like.
    #[error("{0}; a case is a JSON object like {EXAMPLE}")]
    Json(String),
    /// A field has a wrong value.
    #[error("field `{field}`: {message}")]
    Field {
        /// The field.
        field: &'static str,
        /// What is wrong and what was expected.
        message: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCase {
    quad: Vec<f64>,
    gate: Vec<f64>,
    t_tra: Option<f64>,
    mode: Option<String>,
}

/// The start of a solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Case {
    /// Quadrotor state `\[p q v\]` (quaternion normalised on reading).
    pub quad: State,
    /// Gate state `(θ, θ̇)`.
    pub gate: GateState,
    /// Traversal time \[s\], in `\[0, 4\]`.
    pub t_tra: f64,
    /// High-MPC or standard MPC.
    pub mode: Mode,
}

/// What a case looks like, for error messages.
const EXAMPLE: &str = r#"{"quad": [px, py, pz, qw, qx, qy, qz, vx, vy, vz], "gate": [theta, theta_dot], "t_tra": 1.25, "mode": "high"}"#;

/// Says what is wrong with text that serde_json rejected, in words a user can act on.
fn json_error(e: serde_json::Error) -> CaseError {
    use serde_json::error::Category;
    let what = match e.classify() {
        Category::Syntax | Category::Eof => "not valid JSON",
        Category::Data => "not a valid case",
        Category::Io => "unreadable",
    };
    // serde_json's message ends in "at line L column C"; keep it, it says where.
    CaseError::Json(format!("{what}: {e}"))
}

impl Case {
    /// docs/problem.md §7's fixed start: hovering at (−1, 0, 2), gate released from θ = π/2, t_tra = 1.25.
    pub fn fixed_start() -> Self {
        Self {
            quad: State::from([-1.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            gate: GateState::new(std::f64::consts::FRAC_PI_2, 0.0),
            t_tra: 1.25,
            mode: Mode::High,
        }
    }

    /// Parses a case; `t_tra` and `mode` are required when `require_decision` is true, and
    /// default to the fixed start's otherwise.
    ///
    /// ```
    /// use highmpc::task::Case;
    /// let text = r#"{"quad": [-1,0,2,1,0,0,0,0,0,0], "gate": [1.57, 0], "t_tra": 1.2, "mode": "high"}"#;
    /// let case = Case::parse(text, true).unwrap();
    /// assert_eq!(case.t_tra, 1.2);
    /// let err = Case::parse(r#"{"quad": [0,0,0], "gate": [0,0]}"#, true).unwrap_err();
    /// assert!(err.to_string().contains("quad"));
    /// ```
    pub fn parse(text: &str, require_decision: bool) -> Result<Self, CaseError> {
        Self::parse_for(text, require_decision, &MpcConfig::default())
    }

    /// [`Case::parse`] for an MPC configuration: `t_tra` must lie in `\[0, 2T\]` of its horizon.
    pub fn parse_for(
        text: &str,
        require_decision: bool,
        config: &MpcConfig,
    ) -> Result<Self, CaseError> {
        let t_max = config.max_traversal_time();
        let raw: RawCase = serde_json::from_str(text).map_err(json_error)?;
        let field = |field: &'static str, message: String| CaseError::Field { field, message };
        let finite = |name: &'static str, v: &[f64]| -> Result<(), CaseError> {
            match v.iter().position(|x| !x.is_finite()) {
                Some(i) => Err(field(
                    name,
                    format!("element {i} is {}: expected a finite number", v[i]),
                )),
                None => Ok(()),
            }
        };
        if raw.quad.len() != 10 {
            return Err(field(
                "quad",
                format!(
                    "has {} numbers: expected 10 ([px py pz qw qx qy qz vx vy vz])",
                    raw.quad.len()
                ),
            ));
        }
        finite("quad", &raw.quad)?;
        let mut quad = State::from_column_slice(&raw.quad);
        // Scale by the largest component first: the norm of huge components would overflow.
        let scale = quad.fixed_rows::<4>(3).amax();
        if scale.is_nan() || scale <= 1e-9 {
            return Err(field(
                "quad",
                "quaternion (elements 3..7) is zero: expected a non-zero quaternion".into(),
            ));
        }
        let q = quad.fixed_rows::<4>(3) / scale;
        let q = q / q.norm();
        quad.fixed_rows_mut::<4>(3).copy_from(&q);
        if raw.gate.len() != 2 {
            return Err(field(
                "gate",
                format!(
                    "has {} numbers: expected 2 ([theta, theta_dot])",
                    raw.gate.len()
                ),
            ));
        }
        finite("gate", &raw.gate)?;
        let t_tra = match raw.t_tra {
            Some(t) => {
                if !(t.is_finite() && (0.0..=t_max).contains(&t)) {
                    return Err(field(
                        "t_tra",
                        format!("is {t}: expected seconds in [0, {t_max}] (0 to 2T)"),
                    ));
                }
                t
            }
            None if require_decision => {
                return Err(CaseError::Json(
                    "not a valid case: missing field `t_tra`".into(),
                ))
            }
            None => Self::fixed_start().t_tra,
        };
        let mode = match raw.mode.as_deref() {
            Some("high") => Mode::High,
            Some("standard") => Mode::Standard,
            Some(other) => {
                return Err(field(
                    "mode",
                    format!("is \"{other}\": expected \"high\" or \"standard\""),
                ))
            }
            None if require_decision => {
                return Err(CaseError::Json(
                    "not a valid case: missing field `mode`".into(),
                ))
            }
            None => Mode::High,
        };
        Ok(Self {
            quad,
            gate: GateState::new(raw.gate[0], raw.gate[1]),
            t_tra,
            mode,
        })
    }

    /// The case's decision: High-MPC at its traversal time, or standard MPC.
    pub fn decision(&self) -> TrackDecision {
        TrackDecision::of_mode(self.mode, self.t_tra)
    }

    /// The case as JSON (the format [`Case::parse`] reads).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "quad": self.quad.as_slice(),
            "gate": self.gate.as_slice(),
            "t_tra": self.t_tra,
            "mode": match self.mode { Mode::High => "high", Mode::Standard => "standard" },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects_with_the_field_named() {
        let ok = r#"{"quad":[-1,0,2,2,0,0,0,0,0,0],"gate":[1.57,0],"t_tra":1.25,"mode":"high"}"#;
        let c = Case::parse(ok, true).unwrap();
        assert!((c.quad[3] - 1.0).abs() < 1e-15, "quaternion normalised");
        let cases = [
            (
                r#"{"quad":[0,0,0,1,0,0,0,0,0],"gate":[0,0],"t_tra":1,"mode":"high"}"#,
                "quad",
            ),
            (
                r#"{"quad":[0,0,0,0,0,0,0,0,0,0],"gate":[0,0],"t_tra":1,"mode":"high"}"#,
                "quaternion",
            ),
            (
                r#"{"quad":[0,0,0,1,0,0,0,0,0,0],"gate":[0],"t_tra":1,"mode":"high"}"#,
                "gate",
            ),
            (
                r#"{"quad":[0,0,0,1,0,0,0,0,0,0],"gate":[0,0],"t_tra":5,"mode":"high"}"#,
                "t_tra",
            ),
            (
                r#"{"quad":[0,0,0,1,0,0,0,0,0,0],"gate":[0,0],"t_tra":1,"mode":"fast"}"#,
                "mode",
            ),
            (
                r#"{"quad":[0,0,0,1,0,0,0,0,0,0],"gate":[0,0],"t_tra":1,"mode":"high","x":1}"#,
                "unknown field `x`",
            ),
            (
                r#"{"quad":[0,0,0,1,0,0,0,0,0,0],"gate":[0,0],"mode":"high"}"#,
                "t_tra",
            ),
            (
                r#"{"quad":[0,0,0,1,0,0,0,0,0,0],"gate":[0,0],"t_tra":1e999,"mode":"high"}"#,
                "line",
            ),
            (
                "not json",
                "not valid JSON: expected ident at line 1 column 2",
            ),
            (r#"{"quad": 3}"#, "not a valid case: invalid type"),
            ("{}", "a case is a JSON object like {\"quad\""),
        ];
        for (text, needle) in cases {
            let e = Case::parse(text, true).unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
        // The bound of t_tra is the configured horizon's 2T.
        let long = MpcConfig {
            horizon: 100,
            ..MpcConfig::default()
        };
        let text = r#"{"quad":[0,0,0,1,0,0,0,0,0,0],"gate":[0,0],"t_tra":5,"mode":"high"}"#;
        assert!(Case::parse_for(text, true, &long).is_ok());
        let e = Case::parse(text, true).unwrap_err().to_string();
        assert!(e.contains("[0, 4]"), "{e}");
        // For the search, t_tra and mode may be absent.
        assert!(Case::parse(r#"{"quad":[0,0,0,1,0,0,0,0,0,0],"gate":[0,0]}"#, false).is_ok());
    }
}
