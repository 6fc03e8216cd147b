//! waymark base: the two things every other crate needs and none should own.
//!
//! - [`rng`]: the one random generator, seeding and seed derivation (one seed tree per run),
//! - [`atomic`]: file writes that never leave a half-written file under the final name.

pub mod atomic;
pub mod rng;
