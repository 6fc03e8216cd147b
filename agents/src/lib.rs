//! waymark agents: every learner, one file (or, for QPHIL, one folder) each with its typed
//! config. Each registers itself with the plugin interface (`waymark_learn::AgentConfig`) under
//! its name, and its named configurations with `waymark_learn::agent::NamedConfig`, so linking
//! this crate is all a binary does to know them.
//!
//! - [`gcbc`]: goal-conditioned behaviour cloning,
//! - [`gcivl`]: action-free GC-IQL (the HIQL paper's and QPHIL's "GC-IQL"; OGBench's GCIVL),
//! - [`gciql`]: OGBench's Q-based GCIQL,
//! - [`crl`]: OGBench's contrastive RL,
//! - [`qrl`]: OGBench's quasimetric RL,
//! - [`hiql`]: HIQL with and without its goal representation, and HGCBC,
//! - [`qphil`]: QPHIL's tokenizer, token sequences, planner and policies.
//!
//! Adding an agent: copy `gcbc.rs` (the smallest), rename its config and agent types, register
//! its name with `typetag` and `inventory::submit!`, and add the module here; the tests in
//! `tests/agents.rs` iterate the registered configs, so they cover it without an edit.

pub mod crl;
pub mod gcbc;
pub mod gciql;
pub mod gcivl;
pub mod hiql;
pub mod qphil;
pub mod qrl;

pub use crl::CrlConfig;
pub use gcbc::GcbcConfig;
pub use gciql::GciqlConfig;
pub use gcivl::GcivlConfig;
pub use hiql::HiqlConfig;
pub use qphil::QphilConfig;
pub use qrl::QrlConfig;
