//! waymark agents: offline goal-conditioned learners and the pieces they share.
//!
//! - [`agent`]: the plugin interface ([`Agent`], [`AgentConfig`]) every learner implements,
//! - [`preset`]: training budgets as data (smoke, quick, paper),
//! - [`ivl`]: the action-free IQL learner (value + AWR actor) of GCIVL and QPHIL's policies,
//! - [`sampler`]: the OGBench/HIQL goal-conditioned batch sampler every agent trains from,
//! - [`nn`]: the learning core on candle (fused MLPs, Gaussian policies, value ensembles,
//!   Adam, losses, checkpoints),
//! - [`qphil`]: QPHIL's tokenizer, token sequences, planner and policies.

pub mod agent;
pub mod ivl;
pub mod nn;
pub mod preset;
pub mod qphil;
pub mod sampler;

pub use agent::{Agent, AgentConfig, AgentContext, AgentError, AgentEvent, GoalInput, MazeFacts, Metrics};
pub use preset::Preset;
pub use sampler::{GoalBatch, GoalSampler, GoalSamplerConfig};
