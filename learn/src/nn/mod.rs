//! Neural-network building blocks on candle, shared by every agent.
//!
//! - [`kernels`]: gemm and vectorised elementwise passes behind the fused layers,
//! - [`mlp`]: [`Mlp`], an MLP as one fused candle op with its own backward pass,
//! - [`init`]: variance-scaling init from our seeded RNG,
//! - [`adam`]: plain Adam over named parameter groups,
//! - [`gaussian`]: the Gaussian policy head (state-independent log-std),
//! - [`value`]: value ensembles with Polyak-averaged targets,
//! - [`goal_value`]: the action-free `V(s, g)` of HIQL and GCIVL, HIQL's goal representation,
//!   and the IVL value loss,
//! - [`losses`]: expectile regression and AWR weights,
//! - [`transformer`]: an encoder-decoder transformer over token sequences (QPHIL's planner),
//! - [`checkpoint`]: safetensors files written atomically.

pub mod adam;
pub mod checkpoint;
pub mod gaussian;
pub mod goal_value;
pub mod init;
pub mod kernels;
pub mod losses;
pub mod mlp;
pub mod transformer;
pub mod value;

pub use adam::{Adam, AdamConfig};
pub use gaussian::{GaussianPolicy, GaussianPolicyConfig};
pub use goal_value::{GoalRepConfig, GoalValue, GoalValueConfig};
pub use kernels::Activation;
pub use mlp::{Mlp, MlpSpec};
pub use value::ValueEnsemble;

/// Errors of the learning core.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error("shape: {0}")]
    Shape(String),
    #[error("non-finite {what} in {group} (the step is not applied; lower the learning rate or check the data)")]
    NonFinite { what: &'static str, group: String },
    #[error("parameter group {0} received no gradient")]
    NoGradient(String),
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: String, reason: String },
}

/// Shorthand for a CPU tensor from host data.
pub fn tensor(data: Vec<f32>, shape: impl Into<candle_core::Shape>) -> Result<candle_core::Tensor, NnError> {
    Ok(candle_core::Tensor::from_vec(data, shape, &candle_core::Device::Cpu)?)
}
