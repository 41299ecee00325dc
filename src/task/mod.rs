//! The swinging-gate task: the only layer that knows about the gate.

pub mod case;
pub mod mpc;
pub mod sim;

pub use case::{Case, CaseError};
pub use mpc::{GateMpc, GateState, Input, Mode, MpcConfig, MpcError, State, WeightTime};
pub use sim::{
    random_start, run_episode, CountdownPolicy, Crossing, Decision, EpisodeResult, HighLevelPolicy,
    SimConfig, StandardPolicy, StepRecord,
};
