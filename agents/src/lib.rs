//! waymark agents: offline goal-conditioned learners and the pieces they share.
//!
//! - [`sampler`]: the OGBench/HIQL goal-conditioned batch sampler every agent trains from.

pub mod sampler;

pub use sampler::{GoalBatch, GoalSampler, GoalSamplerConfig};
