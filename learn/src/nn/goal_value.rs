//! The action-free goal-conditioned value `V(s, g)` of HIQL and GCIVL (reference §2.2, §2.3):
//! an ensemble of LayerNorm GELU MLPs with Polyak targets, optionally reading the goal through
//! HIQL's learned goal representation `phi(s, g)`, and its IVL loss.
//!
//! Both references average only the value MLPs into the target value; the target value reads
//! the goal through the live representation (the HIQL repository's `pretrain_update` averages
//! `networks_value` alone, OGBench's `target_update(network, 'value')` likewise, and both build
//! the target value around the same representation module). Averaging a target copy of the
//! representation too is kept as a setting, because runs before it existed trained that way.

use candle_core::{Tensor, Var};
use serde::{Deserialize, Serialize};
use waymark_base::rng::WaymarkRng;

use super::losses::expectile_loss;
use super::mlp::{Mlp, MlpSpec};
use super::value::{ValueEnsemble, polyak};
use super::{Activation, NnError};

/// HIQL's goal representation: `phi(s, g) = normalise(MLP(concat[s, g]))`, a LayerNorm GELU MLP
/// whose `dim` outputs are rescaled to length `sqrt(dim)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalRepConfig {
    /// Output dimension (HIQL: 10).
    pub dim: usize,
    /// Hidden widths (HIQL: the value net's, 512 x 3).
    pub hidden: Vec<usize>,
    /// Give the target value a Polyak-averaged copy of the representation. False in both
    /// references, whose target value reads the live one; a config written before this field
    /// existed trained with the averaged copy.
    #[serde(default = "averaged_copy")]
    pub polyak_target: bool,
}

impl Default for GoalRepConfig {
    fn default() -> GoalRepConfig {
        GoalRepConfig { dim: 10, hidden: vec![512, 512, 512], polyak_target: false }
    }
}

fn averaged_copy() -> bool {
    true
}

/// The value function's shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalValueConfig {
    /// Hidden widths (HIQL: 512 x 3, GELU, LayerNorm after each).
    pub hidden: Vec<usize>,
    /// Ensemble members (HIQL's double V: 2).
    pub members: usize,
    /// Read the goal through a learned representation (HIQL) or raw (GCIVL, HIQL w/o repr.).
    pub goal_rep: Option<GoalRepConfig>,
}

impl Default for GoalValueConfig {
    fn default() -> GoalValueConfig {
        GoalValueConfig { hidden: vec![512, 512, 512], members: 2, goal_rep: None }
    }
}

/// Rescales each row of `z` to length `sqrt(dim)` (HIQL's `LengthNormalize`).
pub fn length_normalize(z: &Tensor) -> Result<Tensor, NnError> {
    let dim = z.dim(1)? as f64;
    // The epsilon only guards an all-zero row; it is far below any trained representation's norm.
    let norm = (z.sqr()?.sum_keepdim(1)? + 1e-12)?.sqrt()?;
    Ok((z.broadcast_div(&norm)? * dim.sqrt())?)
}

/// A representation network and, with `polyak_target`, its averaged copy.
#[derive(Clone, Debug)]
struct GoalRep {
    online: Mlp,
    target: Option<Mlp>,
}

/// `V_i(s, g)` for `members` networks, online and target.
#[derive(Clone, Debug)]
pub struct GoalValue {
    values: ValueEnsemble,
    goal_rep: Option<GoalRep>,
}

/// Which copy of the networks a forward pass uses, and whether it is differentiable.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Pass {
    Online,
    Detached,
    Target,
}

impl GoalValue {
    pub fn new(config: &GoalValueConfig, obs_dim: usize, goal_dim: usize, rng: &mut WaymarkRng) -> Result<GoalValue, NnError> {
        let goal_rep = match &config.goal_rep {
            Some(rep) => {
                let spec = MlpSpec {
                    input: obs_dim + goal_dim,
                    hidden: rep.hidden.clone(),
                    output: rep.dim,
                    activation: Activation::Gelu,
                    layer_norm: true,
                    output_init_scale: 1.0,
                };
                let online = Mlp::new(spec.clone(), rng)?;
                let target = match rep.polyak_target {
                    true => Some(Mlp::from_params(spec, online.params().as_tensor().copy()?)?),
                    false => None,
                };
                Some(GoalRep { online, target })
            }
            None => None,
        };
        let goal_width = config.goal_rep.as_ref().map_or(goal_dim, |r| r.dim);
        let spec = MlpSpec {
            input: obs_dim + goal_width,
            hidden: config.hidden.clone(),
            output: 1,
            activation: Activation::Gelu,
            layer_norm: true,
            output_init_scale: 1.0,
        };
        Ok(GoalValue { values: ValueEnsemble::new(spec, config.members, rng)?, goal_rep })
    }

    /// The dimension of what the actors receive as a goal: the representation's, or the raw goal's.
    pub fn goal_rep_dim(&self) -> Option<usize> {
        self.goal_rep.as_ref().map(|r| r.online.spec().output)
    }

    fn rep(&self, pass: Pass, obs: &Tensor, goals: &Tensor) -> Result<Tensor, NnError> {
        let Some(rep) = &self.goal_rep else {
            return Ok(goals.clone());
        };
        let x = Tensor::cat(&[obs, goals], 1)?;
        let z = match pass {
            Pass::Online => rep.online.forward(&x)?,
            Pass::Target => rep.target.as_ref().unwrap_or(&rep.online).forward_detached(&x)?,
            Pass::Detached => rep.online.forward_detached(&x)?,
        };
        length_normalize(&z)
    }

    fn forward(&self, pass: Pass, obs: &Tensor, goals: &Tensor) -> Result<Vec<Tensor>, NnError> {
        let x = Tensor::cat(&[obs, &self.rep(pass, obs, goals)?], 1)?;
        match pass {
            Pass::Online => self.values.values(&x),
            Pass::Detached => self.values.values_detached(&x),
            Pass::Target => self.values.target_values(&x),
        }
    }

    /// Online `V_i(s, g)`, each `(batch)`, differentiable (through the representation too).
    pub fn values(&self, obs: &Tensor, goals: &Tensor) -> Result<Vec<Tensor>, NnError> {
        self.forward(Pass::Online, obs, goals)
    }

    /// Online values outside the graph (the actors' advantages).
    pub fn values_detached(&self, obs: &Tensor, goals: &Tensor) -> Result<Vec<Tensor>, NnError> {
        self.forward(Pass::Detached, obs, goals)
    }

    /// Target values (the IVL bootstrap and advantage).
    pub fn target_values(&self, obs: &Tensor, goals: &Tensor) -> Result<Vec<Tensor>, NnError> {
        self.forward(Pass::Target, obs, goals)
    }

    /// `phi(s, g)` outside the graph (HIQL's actors get the representation with a stop-gradient),
    /// or the raw goal when there is no representation.
    pub fn goal_rep_detached(&self, obs: &Tensor, goals: &Tensor) -> Result<Tensor, NnError> {
        self.rep(Pass::Detached, obs, goals)
    }

    /// Mean over members of the online values, outside the graph.
    pub fn mean_value_detached(&self, obs: &Tensor, goals: &Tensor) -> Result<Tensor, NnError> {
        mean_of(&self.values_detached(obs, goals)?)
    }

    /// Polyak-averages every target copy towards its online network.
    pub fn update_targets(&self, tau: f64) -> Result<(), NnError> {
        self.values.update_targets(tau)?;
        if let Some(GoalRep { online, target: Some(target) }) = &self.goal_rep {
            polyak(online, target, tau)?;
        }
        Ok(())
    }

    /// Trained parameter groups: `{prefix}.{i}` per member and `{prefix}.goal_rep`.
    pub fn params(&self, prefix: &str) -> Vec<(String, Var)> {
        let mut groups = self.values.params(prefix);
        if let Some(rep) = &self.goal_rep {
            groups.push((format!("{prefix}.goal_rep"), rep.online.params().clone()));
        }
        groups
    }

    /// Target parameter groups, for checkpoints.
    pub fn target_params(&self, prefix: &str) -> Vec<(String, Var)> {
        let mut groups = self.values.target_params(prefix);
        if let Some(GoalRep { target: Some(target), .. }) = &self.goal_rep {
            groups.push((format!("{prefix}.goal_rep"), target.params().clone()));
        }
        groups
    }
}

/// The element-wise sum of same-shaped tensors (the members of an ensemble, their losses).
pub fn sum_of(tensors: &[Tensor]) -> Result<Tensor, NnError> {
    let Some((first, rest)) = tensors.split_first() else {
        return Err(NnError::Shape("sum of no tensors".into()));
    };
    let mut sum = first.clone();
    for t in rest {
        sum = (sum + t)?;
    }
    Ok(sum)
}

/// The element-wise mean of same-shaped tensors.
pub fn mean_of(tensors: &[Tensor]) -> Result<Tensor, NnError> {
    Ok((sum_of(tensors)? / tensors.len() as f64)?)
}

/// The element-wise minimum of same-shaped tensors.
pub fn min_of(tensors: &[Tensor]) -> Result<Tensor, NnError> {
    let Some((first, rest)) = tensors.split_first() else {
        return Err(NnError::Shape("minimum of no tensors".into()));
    };
    let mut min = first.clone();
    for t in rest {
        min = min.minimum(t)?;
    }
    Ok(min)
}

/// One batch of the IVL value loss, as tensors: `(batch, dim)` states and goals, `(batch)`
/// rewards and masks.
pub struct IvlBatch<'a> {
    pub observations: &'a Tensor,
    pub next_observations: &'a Tensor,
    pub goals: &'a Tensor,
    pub rewards: &'a Tensor,
    pub masks: &'a Tensor,
}

/// The IVL loss and the statistics worth logging.
pub struct IvlLoss {
    pub loss: Tensor,
    /// Mean online `V(s, g)`.
    pub value_mean: f64,
    /// Mean target advantage `q - V_targ(s, g)`.
    pub advantage_mean: f64,
}

/// HIQL's action-free IQL value loss (reference §2.3) for `value` on `batch`: see
/// [`ivl_loss_from_values`].
pub fn ivl_value_loss(value: &GoalValue, batch: &IvlBatch, discount: f64, expectile: f64) -> Result<IvlLoss, NnError> {
    let next = value.target_values(batch.next_observations, batch.goals)?;
    let current_target = value.target_values(batch.observations, batch.goals)?;
    let online = value.values(batch.observations, batch.goals)?;
    ivl_loss_from_values(&online, &current_target, &next, batch.rewards, batch.masks, discount, expectile)
}

/// The IVL loss from the members' values: with target values,
/// `q = r + gamma * mask * min_i V_targ_i(s', g)`, `adv = q - mean_i V_targ_i(s, g)`,
/// `q_i = r + gamma * mask * V_targ_i(s', g)`, loss `sum_i expectile(adv, q_i - V_i(s, g))`.
pub fn ivl_loss_from_values(
    online: &[Tensor],
    target: &[Tensor],
    target_next: &[Tensor],
    rewards: &Tensor,
    masks: &Tensor,
    discount: f64,
    expectile: f64,
) -> Result<IvlLoss, NnError> {
    let bootstrap = (masks * discount)?;
    let q = (rewards + (&bootstrap * min_of(target_next)?)?)?;
    let adv = (&q - mean_of(target)?)?;
    let terms = online
        .iter()
        .zip(target_next)
        .map(|(v, next_v)| expectile_loss(&adv, &((rewards + (&bootstrap * next_v)?)? - v)?, expectile))
        .collect::<Result<Vec<_>, NnError>>()?;
    let loss = sum_of(&terms)?;
    let value_mean = mean_of(online)?.detach().mean_all()?.to_scalar::<f32>()? as f64;
    let advantage_mean = adv.mean_all()?.to_scalar::<f32>()? as f64;
    Ok(IvlLoss { loss, value_mean, advantage_mean })
}

#[cfg(test)]
mod tests {
    use super::super::tensor;
    use super::*;
    use waymark_base::rng::rng_from_seed;

    #[test]
    fn length_normalize_gives_rows_of_length_sqrt_dim() {
        let z = tensor(vec![3.0, 4.0, 0.0, 0.0, 0.0, 0.5], (2, 3)).unwrap();
        let n = length_normalize(&z).unwrap().to_vec2::<f32>().unwrap();
        let s = 3f32.sqrt();
        let expected = [[0.6 * s, 0.8 * s, 0.0], [0.0, 0.0, s]];
        for (row, want) in n.iter().zip(expected) {
            for (a, b) in row.iter().zip(want) {
                assert!((a - b).abs() < 1e-6, "{n:?}");
            }
        }
    }

    /// A value net whose members are constant: the output bias is `c_i`, every weight 0.
    fn constant_value(online: [f32; 2], target: [f32; 2]) -> GoalValue {
        let config = GoalValueConfig { hidden: vec![2], members: 2, goal_rep: None };
        let value = GoalValue::new(&config, 1, 1, &mut rng_from_seed(0)).unwrap();
        let set = |groups: Vec<(String, Var)>, consts: [f32; 2]| {
            for ((_, var), c) in groups.iter().zip(consts) {
                let mut p = vec![0.0f32; var.elem_count()];
                *p.last_mut().unwrap() = c; // the output bias is the last parameter
                var.set(&tensor(p, var.elem_count()).unwrap()).unwrap();
            }
        };
        set(value.params("v"), online);
        set(value.target_params("v"), target);
        value
    }

    #[test]
    fn ivl_loss_matches_the_hand_computed_double_v_target() {
        // Online V = (-2, -3), target V = (-4, -6) everywhere. Row 0: r = -1, mask 1; row 1 is
        // at its goal: r = 0, mask 0.
        let value = constant_value([-2.0, -3.0], [-4.0, -6.0]);
        let obs = tensor(vec![0.1, 0.2], (2, 1)).unwrap();
        let goals = tensor(vec![0.5, 0.2], (2, 1)).unwrap();
        let rewards = tensor(vec![-1.0, 0.0], 2).unwrap();
        let masks = tensor(vec![1.0, 0.0], 2).unwrap();
        let batch = IvlBatch { observations: &obs, next_observations: &obs, goals: &goals, rewards: &rewards, masks: &masks };
        let got = ivl_value_loss(&value, &batch, 0.9, 0.7).unwrap();
        // Row 0: q = -1 + 0.9 * min(-4, -6) = -6.4, adv = -6.4 - (-5) = -1.4 < 0 -> weight 0.3;
        //   q_1 = -1 + 0.9 * -4 = -4.6 (diff -2.6), q_2 = -1 + 0.9 * -6 = -6.4 (diff -3.4).
        // Row 1: q = 0, adv = 0 - (-5) = 5 >= 0 -> weight 0.7; q_i = 0, diffs 2 and 3.
        let member1 = (0.3 * 2.6f64.powi(2) + 0.7 * 4.0) / 2.0;
        let member2 = (0.3 * 3.4f64.powi(2) + 0.7 * 9.0) / 2.0;
        let loss = got.loss.to_scalar::<f32>().unwrap() as f64;
        assert!((loss - (member1 + member2)).abs() < 1e-5, "{loss} vs {}", member1 + member2);
        assert!((got.advantage_mean - (-1.4 + 5.0) / 2.0).abs() < 1e-5);
        assert!((got.value_mean - -2.5).abs() < 1e-6);
    }

    #[test]
    fn every_trained_group_gets_a_gradient_through_the_representation() {
        let config =
            GoalValueConfig { hidden: vec![8], members: 2, goal_rep: Some(GoalRepConfig { dim: 3, hidden: vec![8], ..GoalRepConfig::default() }) };
        let value = GoalValue::new(&config, 2, 2, &mut rng_from_seed(1)).unwrap();
        let obs = tensor(vec![0.1, 0.2, -0.3, 0.4], (2, 2)).unwrap();
        let goals = tensor(vec![1.0, -1.0, 0.5, 0.0], (2, 2)).unwrap();
        let v = value.values(&obs, &goals).unwrap();
        let grads = mean_of(&v).unwrap().sum_all().unwrap().backward().unwrap();
        for (name, var) in value.params("v") {
            let g = grads.get(var.as_tensor()).unwrap_or_else(|| panic!("{name} has no gradient"));
            assert!(g.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() > 0.0, "{name}");
        }
        let rep = value.goal_rep_detached(&obs, &goals).unwrap().to_vec2::<f32>().unwrap();
        for row in rep {
            assert!((row.iter().map(|x| x * x).sum::<f32>() - 3.0).abs() < 1e-4);
        }
    }

    #[test]
    fn the_target_value_reads_the_live_representation_unless_it_keeps_an_averaged_copy() {
        let obs = tensor(vec![0.1, 0.2, -0.3, 0.4], (2, 2)).unwrap();
        let goals = tensor(vec![1.0, -1.0, 0.5, 0.0], (2, 2)).unwrap();
        for polyak_target in [false, true] {
            let rep = GoalRepConfig { dim: 3, hidden: vec![8], polyak_target };
            let config = GoalValueConfig { hidden: vec![8], members: 2, goal_rep: Some(rep) };
            let value = GoalValue::new(&config, 2, 2, &mut rng_from_seed(4)).unwrap();
            let before = mean_of(&value.target_values(&obs, &goals).unwrap()).unwrap().to_vec1::<f32>().unwrap();
            // Move the online representation only; the value MLPs and their targets stay put.
            let (_, online_rep) = value.params("v").into_iter().find(|(name, _)| name == "v.goal_rep").unwrap();
            online_rep.set(&(online_rep.as_tensor() * 1.5).unwrap()).unwrap();
            let after = mean_of(&value.target_values(&obs, &goals).unwrap()).unwrap().to_vec1::<f32>().unwrap();
            let has_copy = value.target_params("v").iter().any(|(name, _)| name == "v.goal_rep");
            assert_eq!(has_copy, polyak_target);
            assert_eq!(before == after, polyak_target, "polyak_target {polyak_target}: {before:?} -> {after:?}");
        }
        // A config written before the setting existed keeps the averaged copy it trained with.
        let old: GoalRepConfig = serde_json::from_str(r#"{"dim": 10, "hidden": [512, 512, 512]}"#).unwrap();
        assert!(old.polyak_target);
        assert!(!GoalRepConfig::default().polyak_target);
    }
}
