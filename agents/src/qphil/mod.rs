//! QPHIL's components (Canesse et al., "Navigation with QPHIL"), one module each:
//! - [`tokenizer`]: the VQ-VAE landmark tokenizer `phi` with its temporal contrastive loss,
//! - [`sequences`]: landmark token sequences for the planner: compression, Algorithm 2's
//!   clean-up, stitching augmentation,
//! - [`planner`]: the transformer plan generator `pi_plan` over landmark tokens.
pub mod planner;
pub mod sequences;
pub mod tokenizer;
