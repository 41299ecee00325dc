//! The swinging-gate task: the only layer that knows about the gate.

pub mod case;
pub mod controller;
pub mod episode;
pub mod estimation;
pub mod mpc;
pub mod observation;
pub mod perturbation;
pub mod reward;
pub mod sim;
pub mod teacher;
pub mod track;

pub use track::{sensitivity, smooth_reward};

pub use case::{Case, CaseError};
pub use controller::{Command, ControlError, FlightController};
pub use episode::{detect_crossing, gate_frame_offset};
pub use mpc::{
    upright_hover_guess, GateState, Input, Mode, MpcConfig, MpcError, State, WeightTime,
};
pub use observation::{euler_zyx, observation, OBS_DIM};
pub use perturbation::{Perturbation, PerturbationRange, PerturbedPlant, Randomization};
pub use reward::{DecisionKind, RewardKind};
pub use sensitivity::{MpcParameter, MpcSensitivityError, SensitivityName};
pub use sim::{random_start, Crossing, SimConfig, StartDistribution, StepReward};
pub use smooth_reward::{smooth_reward, MpcGradientOracle};
pub use teacher::{TeacherPolicy, TeacherSettings, TeacherStats};
pub use track::mpc::{traversal_metrics, TraversalMetrics};
pub use track::sim::StepRecord;
pub use track::{TrackDecision, TrackMpc, TrackWeighting};
