//! What scores a plan (docs/problem.md §5): the reward's kind and what the decision holds. The
//! reward itself is [`crate::task::track::track_reward`], the episode
//! [`crate::task::track::TrackRewardOracle`].

/// Which reward scores a planned trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardKind {
    /// The paper's (**used**): `−Σ_j (|Δx| + |Δy| + |Δz|)` over nodes `j*−5 … j*+4`.
    Paper,
    /// The reference code's: `−‖ΔP‖_F` (Frobenius norm of position differences) over nodes
    /// `j*−10 … j*+4`.
    Reference,
}

impl crate::param::Schema for RewardKind {}

/// Bounds of the weight's spread α when it is decided with `t_tra`.
pub const ALPHA_BOUNDS: (f64, f64) = (1.0, 50.0);

/// Initial variance of α when it is decided with `t_tra` from scratch.
pub const ALPHA_SIGMA0: f64 = 100.0;

/// What the decision vector holds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DecisionKind {
    /// `z = (t_tra)`, bounded to `\[0, 2T\]`.
    TraversalTime,
    /// `z = (t_tra, α)`: traversal time and the temporal spread of the weight, `α ∈ bounds`.
    TraversalTimeAndSpread {
        /// Bounds of `α`.
        alpha_bounds: (f64, f64),
    },
}

impl DecisionKind {
    /// The bounds of α when the decision holds it.
    pub fn alpha_bounds(self) -> Option<(f64, f64)> {
        match self {
            DecisionKind::TraversalTime => None,
            DecisionKind::TraversalTimeAndSpread { alpha_bounds } => Some(alpha_bounds),
        }
    }
}
