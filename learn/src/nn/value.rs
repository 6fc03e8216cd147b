//! Value ensembles with Polyak-averaged target copies (HIQL's double V, OGBench's critics).

use candle_core::{Tensor, Var};
use waymark_base::rng::WaymarkRng;

use super::NnError;
use super::mlp::{Mlp, MlpSpec};

/// `members` online networks and one target copy of each, updated by Polyak averaging.
#[derive(Clone, Debug)]
pub struct ValueEnsemble {
    online: Vec<Mlp>,
    target: Vec<Mlp>,
}

impl ValueEnsemble {
    /// `members` networks of shape `spec`, each initialised from `rng`; targets start as copies.
    pub fn new(spec: MlpSpec, members: usize, rng: &mut WaymarkRng) -> Result<ValueEnsemble, NnError> {
        let online = (0..members).map(|_| Mlp::new(spec.clone(), rng)).collect::<Result<Vec<_>, _>>()?;
        let target =
            online.iter().map(|m| Mlp::from_params(m.spec().clone(), m.params().as_tensor().copy()?)).collect::<Result<Vec<_>, NnError>>()?;
        Ok(ValueEnsemble { online, target })
    }

    /// Online values, one `(batch)` tensor per member, differentiable.
    pub fn values(&self, x: &Tensor) -> Result<Vec<Tensor>, NnError> {
        self.online.iter().map(|m| Ok(m.forward(x)?.squeeze(1)?)).collect()
    }

    /// Online values differentiable w.r.t. `x` only (DDPG-style actor losses).
    pub fn values_frozen(&self, x: &Tensor) -> Result<Vec<Tensor>, NnError> {
        self.online.iter().map(|m| Ok(m.forward_frozen(x)?.squeeze(1)?)).collect()
    }

    /// Online values outside the graph.
    pub fn values_detached(&self, x: &Tensor) -> Result<Vec<Tensor>, NnError> {
        self.online.iter().map(|m| Ok(m.forward_detached(x)?.squeeze(1)?)).collect()
    }

    /// Target values, outside the graph.
    pub fn target_values(&self, x: &Tensor) -> Result<Vec<Tensor>, NnError> {
        self.target.iter().map(|m| Ok(m.forward_detached(x)?.squeeze(1)?)).collect()
    }

    /// `target <- tau * online + (1 - tau) * target` (tau = 0.005 in HIQL/OGBench).
    pub fn update_targets(&self, tau: f64) -> Result<(), NnError> {
        for (online, target) in self.online.iter().zip(&self.target) {
            polyak(online, target, tau)?;
        }
        Ok(())
    }

    /// Parameter groups of the online networks, named `{prefix}.{i}`; targets are not trained.
    pub fn params(&self, prefix: &str) -> Vec<(String, Var)> {
        self.online.iter().enumerate().map(|(i, m)| (format!("{prefix}.{i}"), m.params().clone())).collect()
    }

    /// Parameter groups of the targets, for checkpoints.
    pub fn target_params(&self, prefix: &str) -> Vec<(String, Var)> {
        self.target.iter().enumerate().map(|(i, m)| (format!("{prefix}.{i}"), m.params().clone())).collect()
    }
}

/// `target <- tau * online + (1 - tau) * target`.
pub fn polyak(online: &Mlp, target: &Mlp, tau: f64) -> Result<(), NnError> {
    let mixed = ((online.params().as_tensor() * tau)? + (target.params().as_tensor() * (1.0 - tau))?)?;
    Ok(target.params().set(&mixed)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Activation;
    use waymark_base::rng::rng_from_seed;

    #[test]
    fn targets_start_equal_and_follow_by_polyak_averaging() {
        let spec = MlpSpec { input: 3, hidden: vec![4], output: 1, activation: Activation::Gelu, layer_norm: true, output_init_scale: 1.0 };
        let ensemble = ValueEnsemble::new(spec, 2, &mut rng_from_seed(0)).unwrap();
        let online0 = ensemble.online[0].params().to_vec1::<f32>().unwrap();
        assert_eq!(online0, ensemble.target[0].params().to_vec1::<f32>().unwrap());
        assert_ne!(online0, ensemble.online[1].params().to_vec1::<f32>().unwrap());
        // Move the online net by +1 everywhere; one update moves the target by tau.
        let shifted: Vec<f32> = online0.iter().map(|v| v + 1.0).collect();
        ensemble.online[0].params().set(&crate::nn::tensor(shifted, online0.len()).unwrap()).unwrap();
        ensemble.update_targets(0.005).unwrap();
        let target = ensemble.target[0].params().to_vec1::<f32>().unwrap();
        for (t, o) in target.iter().zip(&online0) {
            assert!((t - (o + 0.005)).abs() < 1e-6);
        }
    }
}
