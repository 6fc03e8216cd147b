//! The waymark harness library: recordings, the benchmark matrix and the pieces the CLI commands share.

pub mod matrix;
pub mod record;
