//! The waymark harness library: what the CLI commands call.
//!
//! - [`run`]: the run directory (run file with the full env spec, checkpoints, agent loading,
//!   the agent context) and the seed tree,
//! - [`train`]: the training loop, [`evaluate`]: episodes on the vector env under the shared
//!   protocol,
//! - [`matrix`]: benches of agents x envs x seeds (plan, shards, cells, table, the runner),
//! - [`report`]: the HTML report of a bench or run, [`record`]: rerun recordings,
//!   [`progress`]: progress bars and log lines, [`preempt`]: stopping cleanly on a scheduler's
//!   signal.

pub mod evaluate;
pub mod matrix;
pub mod preempt;
pub mod progress;
pub mod record;
pub mod report;
pub mod run;
pub mod train;
