//! Experiments: data collection (Algorithm 2), closed-loop evaluation of controllers.

pub mod collect;
pub mod eval;
