//! waymark agents: offline goal-conditioned learners and the pieces they share.
//!
//! - [`agent`]: the plugin interface ([`Agent`], [`AgentConfig`]) every learner implements,
//! - [`preset`]: training budgets as data (smoke, quick, paper),
//! - [`sampler`]: the OGBench/HIQL goal-conditioned batch sampler every agent trains from,
//! - [`nn`]: the learning core on candle (fused MLPs, Gaussian policies, value ensembles,
//!   Adam, losses, checkpoints),
//! - [`qphil`]: QPHIL's tokenizer, token sequences, planner and policies.

pub mod agent;
pub mod nn;
pub mod preset;
pub mod qphil;
pub mod sampler;

pub use agent::{Agent, AgentConfig, AgentContext, AgentError, Metrics};
pub use preset::Preset;
pub use sampler::{GoalBatch, GoalSampler, GoalSamplerConfig};
