//! waymark agents: offline goal-conditioned learners and the pieces they share.
//!
//! - [`sampler`]: the OGBench/HIQL goal-conditioned batch sampler every agent trains from,
//! - [`nn`]: the learning core on candle (fused MLPs, Gaussian policies, value ensembles,
//!   Adam, losses, checkpoints).

pub mod nn;
pub mod sampler;

pub use sampler::{GoalBatch, GoalSampler, GoalSamplerConfig};
