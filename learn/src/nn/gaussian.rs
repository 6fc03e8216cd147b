//! The Gaussian policy of HIQL and OGBench (reference §2.2, §2.6): an MLP without LayerNorm
//! (ReLU in the HIQL repository, GELU in OGBench) whose output layer is the mean head (init
//! scale 0.01), a state-independent log-std clipped to [-5, 2], no tanh squashing.

use candle_core::{Tensor, Var};
use serde::{Deserialize, Serialize};
use waymark_base::rng::WaymarkRng;

use super::mlp::{Mlp, MlpSpec};
use super::{Activation, NnError};

const HALF_LOG_TWO_PI: f64 = 0.918_938_533_204_672_8;

/// Shape and head of a Gaussian policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaussianPolicyConfig {
    /// Hidden widths (HIQL's `actor_hidden_dims`: 256, 256).
    pub hidden: Vec<usize>,
    /// Hidden activation: ReLU (the HIQL repository's `Policy`) or GELU (OGBench's `GCActor`,
    /// flax's default). A config written before this field existed trained with ReLU.
    #[serde(default = "relu")]
    pub activation: Activation,
    /// Learn the log-std (HIQL repo, init 0) or fix it at 0 (OGBench's `const_std`).
    pub learned_log_std: bool,
    /// Lower clip of the log-std (HIQL: -5).
    pub log_std_min: f64,
    /// Upper clip of the log-std (HIQL: 2).
    pub log_std_max: f64,
    /// Variance-scaling factor of the mean head's init.
    pub mean_init_scale: f64,
}

impl Default for GaussianPolicyConfig {
    fn default() -> GaussianPolicyConfig {
        GaussianPolicyConfig {
            hidden: vec![256, 256],
            activation: Activation::Relu,
            learned_log_std: true,
            log_std_min: -5.0,
            log_std_max: 2.0,
            mean_init_scale: 0.01,
        }
    }
}

impl GaussianPolicyConfig {
    /// OGBench's `GCActor` head of this width: GELU, the std fixed at 1 (`const_std`).
    pub fn ogbench(hidden: Vec<usize>) -> GaussianPolicyConfig {
        GaussianPolicyConfig { hidden, activation: Activation::Gelu, learned_log_std: false, ..GaussianPolicyConfig::default() }
    }
}

fn relu() -> Activation {
    Activation::Relu
}

/// `pi(a | x) = N(mean(x), exp(log_std)^2)` per action dimension.
#[derive(Clone, Debug)]
pub struct GaussianPolicy {
    config: GaussianPolicyConfig,
    mean: Mlp,
    /// `None` when the log-std is fixed at 0.
    log_std: Option<Var>,
}

impl GaussianPolicy {
    pub fn new(config: GaussianPolicyConfig, input: usize, action_dim: usize, rng: &mut WaymarkRng) -> Result<GaussianPolicy, NnError> {
        let spec = MlpSpec {
            input,
            hidden: config.hidden.clone(),
            output: action_dim,
            activation: config.activation,
            layer_norm: false,
            output_init_scale: config.mean_init_scale,
        };
        let mean = Mlp::new(spec, rng)?;
        let log_std = if config.learned_log_std { Some(Var::from_tensor(&super::tensor(vec![0.0; action_dim], action_dim)?)?) } else { None };
        Ok(GaussianPolicy { config, mean, log_std })
    }

    pub fn action_dim(&self) -> usize {
        self.mean.spec().output
    }

    /// Parameter groups, named under `prefix`.
    pub fn params(&self, prefix: &str) -> Vec<(String, Var)> {
        let mut groups = vec![(format!("{prefix}.mean"), self.mean.params().clone())];
        if let Some(log_std) = &self.log_std {
            groups.push((format!("{prefix}.log_std"), log_std.clone()));
        }
        groups
    }

    /// The clipped log-std, shape `(action_dim)`.
    fn log_std(&self) -> Result<Tensor, NnError> {
        Ok(match &self.log_std {
            Some(v) => v.as_tensor().clamp(self.config.log_std_min as f32, self.config.log_std_max as f32)?,
            None => Tensor::zeros(self.action_dim(), candle_core::DType::F32, &candle_core::Device::Cpu)?,
        })
    }

    /// `log pi(actions | inputs)`, shape `(batch)`, differentiable.
    pub fn log_prob(&self, inputs: &Tensor, actions: &Tensor) -> Result<Tensor, NnError> {
        self.log_prob_at(&self.mean(inputs)?, actions)
    }

    /// The mean actions, `(batch, action_dim)`, differentiable.
    pub fn mean(&self, inputs: &Tensor) -> Result<Tensor, NnError> {
        self.mean.forward(inputs)
    }

    /// `log pi(actions)` for a Gaussian at `mean` (from [`GaussianPolicy::mean`]) with this
    /// policy's std.
    pub fn log_prob_at(&self, mean: &Tensor, actions: &Tensor) -> Result<Tensor, NnError> {
        let log_std = self.log_std()?;
        let z = (actions - mean)?.broadcast_div(&log_std.exp()?)?;
        let per_dim = (z.sqr()? * -0.5)?.broadcast_sub(&log_std)?;
        Ok((per_dim.sum(1)? - HALF_LOG_TWO_PI * self.action_dim() as f64)?)
    }

    /// Mean actions, `(batch, action_dim)`, outside the graph.
    pub fn mode(&self, inputs: &Tensor) -> Result<Tensor, NnError> {
        self.mean.forward_detached(inputs)
    }

    /// Draws `mean + temperature * std * N(0, 1)`, one row per input row, unclipped (HIQL's
    /// subgoals); temperature 0 gives the mean. Noise comes from `rng`.
    pub fn sample(&self, inputs: &Tensor, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, NnError> {
        let mean = self.mode(inputs)?.to_vec2::<f32>()?;
        if temperature == 0.0 {
            return Ok(mean);
        }
        let std: Vec<f32> = self.log_std()?.exp()?.to_vec1::<f32>()?;
        Ok(mean
            .into_iter()
            .map(|row| {
                let noisy = row.iter().zip(&std);
                noisy.map(|(m, s)| (*m as f64 + waymark_base::rng::standard_normal(rng) * temperature * *s as f64) as f32).collect()
            })
            .collect())
    }

    /// Actions: [`GaussianPolicy::sample`] clipped to [-1, 1]; temperature 0 gives the mean (the
    /// evaluation protocol).
    pub fn act(&self, inputs: &Tensor, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, NnError> {
        let mut rows = self.sample(inputs, temperature, rng)?;
        for a in rows.iter_mut().flatten() {
            *a = a.clamp(-1.0, 1.0);
        }
        Ok(rows)
    }

    /// Mean of the (clipped) std over action dimensions, for logging.
    pub fn mean_std(&self) -> Result<f64, NnError> {
        Ok(self.log_std()?.exp()?.mean_all()?.to_scalar::<f32>()? as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_base::rng::rng_from_seed;

    #[test]
    fn log_prob_is_the_gaussian_density_and_the_log_std_is_clipped() {
        let mut rng = rng_from_seed(1);
        let policy = GaussianPolicy::new(GaussianPolicyConfig::default(), 3, 2, &mut rng).unwrap();
        let x = super::super::tensor(vec![0.1, -0.2, 0.3], (1, 3)).unwrap();
        let mean = policy.mode(&x).unwrap().to_vec2::<f32>().unwrap()[0].clone();
        let a = super::super::tensor(vec![mean[0] + 1.0, mean[1] - 2.0], (1, 2)).unwrap();
        // std 1: log N = -0.5 * (1 + 4) - 2 * 0.5 ln(2 pi)
        let lp = policy.log_prob(&x, &a).unwrap().to_vec1::<f32>().unwrap()[0] as f64;
        assert!((lp - (-2.5 - 2.0 * HALF_LOG_TWO_PI)).abs() < 1e-5, "{lp}");
        policy.log_std.as_ref().unwrap().set(&super::super::tensor(vec![7.0, -9.0], 2).unwrap()).unwrap();
        assert_eq!(policy.log_std().unwrap().to_vec1::<f32>().unwrap(), vec![2.0, -5.0]);
        // The mean head starts small (init scale 0.01), and temperature 0 acts with the mean.
        assert!(mean.iter().all(|m| m.abs() < 0.1));
        let acted = policy.act(&x, 0.0, &mut rng).unwrap();
        assert_eq!(acted[0], mean.iter().map(|m| m.clamp(-1.0, 1.0)).collect::<Vec<_>>());
    }

    #[test]
    fn the_activation_is_a_setting_and_old_configs_keep_relu() {
        let old: GaussianPolicyConfig = serde_json::from_str(r#"{"hidden": [256, 256], "learned_log_std": true}"#).unwrap();
        assert_eq!(old.activation, Activation::Relu);
        let x = super::super::tensor(vec![0.3, -0.7, 0.2], (1, 3)).unwrap();
        let modes = [Activation::Relu, Activation::Gelu].map(|activation| {
            let config = GaussianPolicyConfig { activation, mean_init_scale: 1.0, ..GaussianPolicyConfig::default() };
            let policy = GaussianPolicy::new(config, 3, 2, &mut rng_from_seed(5)).unwrap();
            policy.mode(&x).unwrap().to_vec2::<f32>().unwrap()
        });
        // Same weights (same seed), different nonlinearity: different actions.
        assert_ne!(modes[0], modes[1]);
        let ogbench = GaussianPolicyConfig::ogbench(vec![512, 512, 512]);
        assert_eq!((ogbench.activation, ogbench.learned_log_std), (Activation::Gelu, false));
    }
}
