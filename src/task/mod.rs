//! The swinging-gate task: the only layer that knows about the gate.

pub mod mpc;

pub use mpc::{GateMpc, GateState, Input, Mode, MpcConfig, MpcError, State, WeightTime};
