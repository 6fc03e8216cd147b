//! Baseline agents, one file each with its typed config; each registers itself with the
//! agent plugin interface (`waymark_agents::AgentConfig`) under its name.
//!
//! - [`gcbc`]: goal-conditioned behaviour cloning.

pub mod gcbc;

pub use gcbc::GcbcConfig;
