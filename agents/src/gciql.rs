//! GCIQL, OGBench's Q-based goal-conditioned IQL (reference §2.6): a value `V(s, g)` fitted by
//! expectile regression toward `min_i Q_targ_i(s, a, g)`, a double critic `Q(s, a, g)` fitted
//! toward `r + gamma V(s', g)`, and a DDPG+BC actor. This is not the "GC-IQL" of the HIQL paper
//! and QPHIL's table, which is action-free ([`crate::gcivl`]).
//!
//! Defaults are OGBench's `gciql` config: expectile 0.9, alpha 0.3, all networks 512 x 3, the
//! actor's std fixed at 1, actor goals a uniform future state of the trajectory.

use std::collections::HashMap;

use candle_core::{Tensor, Var};
use serde::{Deserialize, Serialize};
use waymark_base::rng::{WaymarkRng, rng_from_seed};
use waymark_learn::agent::{
    BatchTensors, NamedConfig, checkpoint_tensors, concat_rows, ddpg_bc_actor_loss, gradient_step, load_checkpoint, scalar_mean,
};
use waymark_learn::nn::goal_value::{mean_of, min_of, sum_of};
use waymark_learn::nn::losses::expectile_loss;
use waymark_learn::nn::{Activation, Adam, AdamConfig, GaussianPolicy, GaussianPolicyConfig, Mlp, MlpSpec, ValueEnsemble};
use waymark_learn::{Agent, AgentConfig, AgentContext, AgentError, GoalBatch, GoalSamplerConfig, Metrics, Preset, RecordingHooks, Rows};

/// GCIQL's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GciqlConfig {
    /// Hidden widths of `V(s, g)` (GELU + LayerNorm; OGBench: 512 x 3).
    pub value_hidden: Vec<usize>,
    /// Hidden widths of each critic `Q(s, a, g)` (GELU + LayerNorm; 512 x 3).
    pub critic_hidden: Vec<usize>,
    /// Critic ensemble members (2; the value regresses toward their minimum).
    pub critic_members: usize,
    /// The actor `pi(a | s, g)` (OGBench: GELU 512 x 3, `const_std`).
    pub actor: GaussianPolicyConfig,
    /// One Adam over all parameters (lr 3e-4).
    pub optimizer: AdamConfig,
    /// Goal sampling; its `discount` is also the critic's discount.
    pub sampler: GoalSamplerConfig,
    /// Expectile of the value regression (0.9).
    pub expectile: f64,
    /// Weight of the behaviour-cloning term of the DDPG+BC actor loss (0.3).
    pub alpha: f64,
    /// Polyak rate of the target critics (0.005).
    pub target_update_rate: f64,
}

impl Default for GciqlConfig {
    fn default() -> GciqlConfig {
        GciqlConfig {
            value_hidden: vec![512, 512, 512],
            critic_hidden: vec![512, 512, 512],
            critic_members: 2,
            actor: GaussianPolicyConfig::ogbench(vec![512, 512, 512]),
            optimizer: AdamConfig::default(),
            sampler: GoalSamplerConfig::default(),
            expectile: 0.9,
            alpha: 0.3,
            target_update_rate: 0.005,
        }
    }
}

inventory::submit! {
    NamedConfig {
        name: "gciql",
        summary: "OGBench's Q-based GC-IQL: expectile V toward min Q, double critic, DDPG+BC actor",
        make: || Box::new(GciqlConfig::default()),
    }
}

fn value_spec(input: usize, hidden: &[usize]) -> MlpSpec {
    MlpSpec { input, hidden: hidden.to_vec(), output: 1, activation: Activation::Gelu, layer_norm: true, output_init_scale: 1.0 }
}

#[typetag::serde(name = "gciql")]
impl AgentConfig for GciqlConfig {
    fn name(&self) -> &str {
        "gciql"
    }

    fn sampler(&self) -> GoalSamplerConfig {
        self.sampler.clone()
    }

    fn apply_preset(&mut self, preset: &Preset) {
        preset.set_sizes([&mut self.actor.hidden], [&mut self.value_hidden, &mut self.critic_hidden]);
    }

    fn build(&self, ctx: &AgentContext) -> Result<Box<dyn Agent>, AgentError> {
        let mut rng = rng_from_seed(ctx.seed);
        let value = Mlp::new(value_spec(ctx.obs_dim + ctx.goal_dim, &self.value_hidden), &mut rng)?;
        let critic_input = ctx.obs_dim + ctx.goal_dim + ctx.action_dim;
        let critic = ValueEnsemble::new(value_spec(critic_input, &self.critic_hidden), self.critic_members, &mut rng)?;
        let actor = GaussianPolicy::new(self.actor.clone(), ctx.obs_dim + ctx.goal_dim, ctx.action_dim, &mut rng)?;
        let mut params = vec![("value".to_string(), value.params().clone())];
        params.extend(critic.params("critic"));
        params.extend(actor.params("actor"));
        let optimizer = Adam::new(self.optimizer.clone(), params);
        Ok(Box::new(Gciql { config: self.clone(), value, critic, actor, optimizer }))
    }

    fn clone_box(&self) -> Box<dyn AgentConfig> {
        Box::new(self.clone())
    }
}

/// A GCIQL agent.
pub struct Gciql {
    config: GciqlConfig,
    /// `V(s, g)`, no target copy (OGBench).
    value: Mlp,
    /// `Q_i(s, a, g)` with Polyak targets.
    critic: ValueEnsemble,
    actor: GaussianPolicy,
    optimizer: Adam,
}

/// The value loss: `expectile(q - V(s, g))` with `q = min_i Q_targ_i(s, a, g)`.
pub fn gciql_value_loss(v: &Tensor, target_q: &Tensor, expectile: f64) -> Result<Tensor, AgentError> {
    let diff = (target_q - v)?;
    Ok(expectile_loss(&diff, &diff, expectile)?)
}

/// The critic loss: `sum_i mean((Q_i(s, a, g) - (r + gamma * mask * V(s', g)))^2)`.
pub fn gciql_critic_loss(q: &[Tensor], rewards: &Tensor, masks: &Tensor, next_v: &Tensor, discount: f64) -> Result<Tensor, AgentError> {
    let target = (rewards + ((masks * discount)? * next_v)?)?.detach();
    let terms = q.iter().map(|q_i| (q_i - &target)?.sqr()?.mean_all()).collect::<Result<Vec<_>, _>>()?;
    Ok(sum_of(&terms)?)
}

impl Gciql {
    /// Every parameter a checkpoint holds (the optimiser's state aside): networks and targets.
    fn checkpoint_groups(&self) -> Vec<(String, Var)> {
        let mut groups = vec![("value".to_string(), self.value.params().clone())];
        groups.extend(self.critic.params("critic"));
        groups.extend(self.critic.target_params("critic_target"));
        groups.extend(self.actor.params("actor"));
        groups
    }

    /// The value's expectile loss toward the target critics' min Q.
    fn value_loss(&self, state_goal: &Tensor, critic_input: &Tensor) -> Result<(Tensor, Metrics), AgentError> {
        let v = self.value.forward(state_goal)?.squeeze(1)?;
        let target_q = min_of(&self.critic.target_values(critic_input)?)?;
        let loss = gciql_value_loss(&v, &target_q, self.config.expectile)?;
        Ok((loss.clone(), vec![("value/loss".to_string(), scalar_mean(&loss)?), ("value/mean".to_string(), scalar_mean(&v)?)]))
    }

    /// The double critic's loss toward `r + gamma V(s')`.
    fn critic_loss(&self, t: &BatchTensors, critic_input: &Tensor) -> Result<(Tensor, Metrics), AgentError> {
        let next_v = self.value.forward_detached(&Tensor::cat(&[&t.next_observations, &t.value_goals], 1)?)?.squeeze(1)?;
        let q = self.critic.values(critic_input)?;
        let loss = gciql_critic_loss(&q, &t.rewards, &t.masks, &next_v, self.config.sampler.discount)?;
        Ok((loss.clone(), vec![("critic/loss".to_string(), scalar_mean(&loss)?), ("critic/q_mean".to_string(), scalar_mean(&mean_of(&q)?)?)]))
    }

    /// DDPG+BC: the critic scores the policy's mean action (gradient into the actor only).
    fn actor_loss(&self, t: &BatchTensors) -> Result<(Tensor, Metrics), AgentError> {
        let actor_input = Tensor::cat(&[&t.observations, &t.actor_goals], 1)?;
        ddpg_bc_actor_loss(&self.actor, &actor_input, &t.actions, self.config.alpha, |action| {
            Ok(min_of(&self.critic.values_frozen(&Tensor::cat(&[&actor_input, action], 1)?)?)?)
        })
    }

    /// The three losses summed, and their metrics.
    fn loss(&self, batch: &GoalBatch) -> Result<(Tensor, Metrics), AgentError> {
        let t = BatchTensors::new(batch)?;
        let state_goal = Tensor::cat(&[&t.observations, &t.value_goals], 1)?;
        let critic_input = Tensor::cat(&[&state_goal, &t.actions], 1)?;
        let (value_loss, mut metrics) = self.value_loss(&state_goal, &critic_input)?;
        let (critic_loss, critic_metrics) = self.critic_loss(&t, &critic_input)?;
        let (actor_loss, actor_metrics) = self.actor_loss(&t)?;
        metrics.extend(critic_metrics);
        metrics.extend(actor_metrics);
        Ok((((value_loss + critic_loss)? + actor_loss)?, metrics))
    }
}

impl Agent for Gciql {
    fn update(&mut self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        let (loss, mut metrics) = self.loss(batch)?;
        metrics.extend(gradient_step(&mut self.optimizer, &loss)?);
        // OGBench averages the target critics toward the updated parameters.
        self.critic.update_targets(self.config.target_update_rate)?;
        Ok(metrics)
    }

    fn validate(&self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        Ok(self.loss(batch)?.1)
    }

    fn act(&self, observations: Rows, goals: Rows, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, AgentError> {
        Ok(self.actor.act(&concat_rows(observations, goals)?, temperature, rng)?)
    }

    fn recording(&self) -> Option<&dyn RecordingHooks> {
        Some(self)
    }

    fn state(&self) -> Result<Vec<(String, Tensor)>, AgentError> {
        checkpoint_tensors(&self.checkpoint_groups(), &self.optimizer)
    }

    fn load_state(&mut self, tensors: &HashMap<String, Tensor>) -> Result<(), AgentError> {
        load_checkpoint(&self.checkpoint_groups(), &mut self.optimizer, tensors)
    }
}

impl RecordingHooks for Gciql {
    fn values(&self, observations: Rows, goals: Rows) -> Result<Option<Vec<f32>>, AgentError> {
        let input = concat_rows(observations, goals)?;
        Ok(Some(self.value.forward_detached(&input)?.squeeze(1)?.to_vec1::<f32>()?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_learn::nn::tensor;

    #[test]
    fn value_and_critic_losses_match_hand_computed_values() {
        // V = (-2, -3), min target Q = (-1, -5): diffs +1 (weight 0.9) and -2 (weight 0.1).
        let v = tensor(vec![-2.0, -3.0], 2).unwrap();
        let q = tensor(vec![-1.0, -5.0], 2).unwrap();
        let value = gciql_value_loss(&v, &q, 0.9).unwrap().to_scalar::<f32>().unwrap() as f64;
        assert!((value - (0.9 * 1.0 + 0.1 * 4.0) / 2.0).abs() < 1e-6, "{value}");
        // Targets r + 0.99 * mask * V(s'): row 0 -1 + 0.99 * -4 = -4.96; row 1 at its goal: 0.
        let rewards = tensor(vec![-1.0, 0.0], 2).unwrap();
        let masks = tensor(vec![1.0, 0.0], 2).unwrap();
        let next_v = tensor(vec![-4.0, -7.0], 2).unwrap();
        let q1 = tensor(vec![-5.0, 0.5], 2).unwrap();
        let q2 = tensor(vec![-4.0, -1.0], 2).unwrap();
        let critic = gciql_critic_loss(&[q1, q2], &rewards, &masks, &next_v, 0.99).unwrap().to_scalar::<f32>().unwrap() as f64;
        let expected = (0.04f64.powi(2) + 0.25) / 2.0 + (0.96f64.powi(2) + 1.0) / 2.0;
        assert!((critic - expected).abs() < 1e-5, "{critic} vs {expected}");
    }
}
