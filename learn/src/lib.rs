//! waymark learn: the learning core every agent builds on (the agents themselves are in
//! `waymark-agents`).
//!
//! - [`agent`]: the plugin interface ([`Agent`], [`AgentConfig`]) every learner implements,
//! - [`preset`]: training budgets as data (smoke, quick, paper),
//! - [`ivl`]: the action-free IQL learner (value + AWR actor) of GCIVL and QPHIL's policies,
//! - [`sampler`]: the OGBench/HIQL goal-conditioned batch sampler every agent trains from,
//! - [`nn`]: the network building blocks on candle (fused MLPs, Gaussian policies, value
//!   ensembles, a transformer, Adam, losses, checkpoints).

pub mod agent;
pub mod ivl;
pub mod nn;
pub mod preset;
pub mod sampler;

pub use agent::{Agent, AgentConfig, AgentContext, AgentError, AgentEvent, GoalInput, MazeFacts, Metrics, RecordingHooks, Rows};
pub use preset::Preset;
pub use sampler::{GoalBatch, GoalSampler, GoalSamplerConfig};
