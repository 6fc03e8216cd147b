//! One module per subcommand. Every command that reports results takes `--json` and then prints
//! exactly one JSON document on stdout.

pub mod agents;
pub mod bench;
pub mod collect;
pub mod dataset;
pub mod envs;
pub mod eval;
pub mod maze;
pub mod replay;
pub mod report;
pub mod rollout;
pub mod train;
