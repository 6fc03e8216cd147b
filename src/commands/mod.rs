//! One module per subcommand. Every command that reports results takes `--json` and then prints
//! exactly one JSON document on stdout.

pub mod collect;
pub mod dataset;
pub mod envs;
pub mod maze;
pub mod replay;
pub mod rollout;
