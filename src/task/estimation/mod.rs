//! Estimation for a world the MPC does not know exactly: the gate's state and
//! parameters from its measured motion ([`GateEstimator`]), the quadrotor's thrust scale and
//! external acceleration from its measured state ([`DisturbanceEstimator`]), and the state
//! predicted over a known actuation delay ([`InputBuffer`]).
//!
//! Each part is independent and cheap (microseconds per control step); the closed loop feeds
//! them what it measures and hands their outputs to the MPC: the estimated gate to the gate
//! prediction, the estimated [`Quadrotor`](crate::model::Quadrotor) to the model
//! ([`QuadrotorRk4::set_quadrotor`](crate::model::QuadrotorRk4::set_quadrotor)), the predicted
//! state as the initial state.

pub mod disturbance;
pub mod gate;
pub mod latency;
pub mod settings;

pub use disturbance::{DisturbanceEstimate, DisturbanceEstimator, DisturbanceSettings};
pub use gate::{GateEstimate, GateEstimator, GateEstimatorSettings};
pub use latency::InputBuffer;
pub use settings::EstimationSettings;
