//! Plain Adam (no weight decay: candle's `AdamW` defaults to 0.01, which would change the
//! algorithm) over named parameter groups, one flat [`Var`] each.

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use serde::{Deserialize, Serialize};

use super::NnError;
use super::kernels::{AdamStep, adam_update};

/// Adam's hyper-parameters; defaults are the reference's (lr 3e-4) and optax/PyTorch's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamConfig {
    /// Learning rate (HIQL, OGBench: 3e-4).
    pub lr: f64,
    /// Decay of the first-moment estimate (0.9).
    pub beta1: f64,
    /// Decay of the second-moment estimate (0.999).
    pub beta2: f64,
    /// Added to the root of the second moment (1e-8).
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> AdamConfig {
        AdamConfig { lr: 3e-4, beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }
}

struct Group {
    name: String,
    var: Var,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// Adam over parameter groups; [`Adam::step`] reports each group's gradient norm.
pub struct Adam {
    config: AdamConfig,
    step: u64,
    groups: Vec<Group>,
}

impl Adam {
    pub fn new(config: AdamConfig, params: Vec<(String, Var)>) -> Adam {
        let groups = params
            .into_iter()
            .map(|(name, var)| {
                let n = var.elem_count();
                Group { name, var, m: vec![0.0; n], v: vec![0.0; n] }
            })
            .collect();
        Adam { config, step: 0, groups }
    }

    /// Applies one update from `grads`. Every group must have a finite gradient; otherwise
    /// nothing is changed and the error names the group.
    pub fn step(&mut self, grads: &GradStore) -> Result<Vec<(String, f64)>, NnError> {
        let mut flat = Vec::with_capacity(self.groups.len());
        for g in &self.groups {
            let grad = grads.get(&g.var).ok_or_else(|| NnError::NoGradient(g.name.clone()))?;
            let values = grad.flatten_all()?.to_vec1::<f32>()?;
            if values.iter().any(|v| !v.is_finite()) {
                return Err(NnError::NonFinite { what: "gradient", group: g.name.clone() });
            }
            flat.push(values);
        }
        self.step += 1;
        let s = AdamStep {
            lr: self.config.lr as f32,
            beta1: self.config.beta1 as f32,
            beta2: self.config.beta2 as f32,
            eps: self.config.eps as f32,
            step: self.step,
        };
        let mut norms = Vec::with_capacity(self.groups.len());
        for (g, grad) in self.groups.iter_mut().zip(flat) {
            let mut params = g.var.flatten_all()?.to_vec1::<f32>()?;
            adam_update(s, &mut params, &grad, &mut g.m, &mut g.v);
            g.var.set(&Tensor::from_vec(params, g.var.shape(), g.var.device())?)?;
            norms.push((g.name.clone(), grad.iter().map(|v| (*v as f64) * (*v as f64)).sum::<f64>().sqrt()));
        }
        Ok(norms)
    }

    /// The moment estimates and step count, for checkpoints: `adam.<group>.m`, `.v`, `adam.step`.
    pub fn state(&self) -> Result<Vec<(String, Tensor)>, NnError> {
        let mut out = Vec::new();
        for g in &self.groups {
            out.push((format!("adam.{}.m", g.name), super::tensor(g.m.clone(), g.m.len())?));
            out.push((format!("adam.{}.v", g.name), super::tensor(g.v.clone(), g.v.len())?));
        }
        out.push(("adam.step".to_string(), super::checkpoint::counter_tensor(self.step)?));
        Ok(out)
    }

    /// Restores [`Adam::state`] output.
    pub fn load_state(&mut self, tensors: &std::collections::HashMap<String, Tensor>) -> Result<(), NnError> {
        let get = |key: &str, len: usize| -> Result<Vec<f32>, NnError> {
            let t = tensors.get(key).ok_or_else(|| NnError::Shape(format!("optimizer state {key} missing")))?;
            let v = t.flatten_all()?.to_vec1::<f32>()?;
            if v.len() != len {
                return Err(NnError::Shape(format!("optimizer state {key} has {} values, expected {len}", v.len())));
            }
            Ok(v)
        };
        for g in &mut self.groups {
            g.m = get(&format!("adam.{}.m", g.name), g.m.len())?;
            g.v = get(&format!("adam.{}.v", g.name), g.v.len())?;
        }
        let step = tensors.get("adam.step").ok_or_else(|| NnError::Shape("optimizer state adam.step missing".into()))?;
        self.step = super::checkpoint::counter_from("adam.step", step)?;
        Ok(())
    }
}
