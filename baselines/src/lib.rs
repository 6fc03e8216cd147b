//! Baseline agents, one file each with its typed config; each registers itself with the
//! agent plugin interface (`waymark_agents::AgentConfig`) under its name, and its named
//! configurations with `waymark_agents::agent::NamedConfig`.
//!
//! - [`gcbc`]: goal-conditioned behaviour cloning,
//! - [`gcivl`]: action-free GC-IQL (the HIQL paper's and QPHIL's "GC-IQL"; OGBench's GCIVL),
//! - [`gciql`]: OGBench's Q-based GCIQL,
//! - [`hiql`]: HIQL with and without its goal representation, and HGCBC.

pub mod gcbc;
pub mod gciql;
pub mod gcivl;
pub mod hiql;

pub use gcbc::GcbcConfig;
pub use gciql::GciqlConfig;
pub use gcivl::GcivlConfig;
pub use hiql::HiqlConfig;
