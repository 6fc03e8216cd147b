//! QPHIL's components (Canesse et al., "Navigation with QPHIL"), one module each:
//! - [`tokenizer`]: the VQ-VAE landmark tokenizer `phi` with its temporal contrastive loss,
//! - [`sequences`]: landmark token sequences for the planner: compression, Algorithm 2's
//!   clean-up, stitching augmentation,
//! - [`planner`]: the transformer plan generator `pi_plan` over landmark tokens,
//! - [`inference`]: Algorithm 1's state machine (which policy acts, when to plan again),
//! - [`agent`]: the QPHIL agent composing them with the two low-level IQL policies.
pub mod agent;
pub mod inference;
pub mod planner;
pub mod sequences;
pub mod tokenizer;

pub use agent::QphilConfig;
