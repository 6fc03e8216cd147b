//! The waymark harness library: recordings and the pieces the CLI commands share.

pub mod record;
