//! GCBC, goal-conditioned behaviour cloning (Ghosh et al. 2019), as the HIQL paper runs it and
//! QPHIL's table reports it: HIQL's code with AWR temperature 0 and no subgoals (reference
//! §2.1), i.e. `max E[log pi(a | s, g)]` with `g` a uniformly drawn future state of the same
//! trajectory, a ReLU 256x2 Gaussian actor with a learned state-independent log-std, Adam 3e-4.

use std::collections::HashMap;

use candle_core::Tensor;
use serde::{Deserialize, Serialize};
use waymark_agents::agent::{concat_rows, group_tensors, load_groups};
use waymark_agents::nn::{Adam, AdamConfig, GaussianPolicy, GaussianPolicyConfig};
use waymark_agents::{Agent, AgentConfig, AgentContext, AgentError, GoalBatch, GoalSamplerConfig, Metrics, Preset};
use waymark_envs::rng::{rng_from_seed, WaymarkRng};

/// GCBC's settings; defaults are the HIQL repository's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GcbcConfig {
    /// The actor `pi(a | s, g)`.
    pub actor: GaussianPolicyConfig,
    pub optimizer: AdamConfig,
    /// Goal sampling: only the actor goals are used (uniform future state of the trajectory).
    pub sampler: GoalSamplerConfig,
}

impl Default for GcbcConfig {
    fn default() -> GcbcConfig {
        GcbcConfig {
            actor: GaussianPolicyConfig::default(),
            optimizer: AdamConfig::default(),
            sampler: GoalSamplerConfig {
                actor_p_curgoal: 0.0,
                actor_p_trajgoal: 1.0,
                actor_p_randomgoal: 0.0,
                actor_geom_sample: false,
                ..GoalSamplerConfig::default()
            },
        }
    }
}

#[typetag::serde(name = "gcbc")]
impl AgentConfig for GcbcConfig {
    fn name(&self) -> &'static str {
        "gcbc"
    }

    fn sampler(&self) -> GoalSamplerConfig {
        self.sampler.clone()
    }

    fn apply_preset(&mut self, preset: &Preset) {
        if let Some(hidden) = &preset.actor_hidden {
            self.actor.hidden = hidden.clone();
        }
    }

    fn build(&self, ctx: &AgentContext) -> Result<Box<dyn Agent>, AgentError> {
        let mut rng = rng_from_seed(ctx.seed);
        let actor = GaussianPolicy::new(self.actor.clone(), ctx.obs_dim + ctx.goal_dim, ctx.action_dim, &mut rng)?;
        let optimizer = Adam::new(self.optimizer.clone(), actor.params("actor"));
        Ok(Box::new(Gcbc { actor, optimizer }))
    }

    fn clone_box(&self) -> Box<dyn AgentConfig> {
        Box::new(self.clone())
    }
}

/// A trained or training GCBC agent.
pub struct Gcbc {
    actor: GaussianPolicy,
    optimizer: Adam,
}

/// GCBC's loss: `-mean(log pi(a | s, g))`.
pub fn bc_loss(actor: &GaussianPolicy, inputs: &Tensor, actions: &Tensor) -> Result<Tensor, AgentError> {
    Ok(actor.log_prob(inputs, actions)?.mean_all()?.neg()?)
}

impl Gcbc {
    fn loss(&self, batch: &GoalBatch) -> Result<Tensor, AgentError> {
        let inputs = concat_rows(&batch.observations, &batch.actor_goals, batch.size)?;
        let actions = waymark_agents::nn::tensor(batch.actions.clone(), (batch.size, self.actor.action_dim()))?;
        bc_loss(&self.actor, &inputs, &actions)
    }
}

impl Agent for Gcbc {
    fn update(&mut self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        let loss = self.loss(batch)?;
        let grads = loss.backward()?;
        let norms = self.optimizer.step(&grads)?;
        let mut metrics = vec![("actor/loss".to_string(), loss.to_scalar::<f32>()? as f64), ("actor/std".to_string(), self.actor.mean_std()?)];
        metrics.extend(norms.into_iter().map(|(group, norm)| (format!("{group}/grad_norm"), norm)));
        Ok(metrics)
    }

    fn validate(&self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        Ok(vec![("actor/loss".to_string(), self.loss(batch)?.to_scalar::<f32>()? as f64)])
    }

    fn act(&self, observations: &[f32], goals: &[f32], rows: usize, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, AgentError> {
        let inputs = concat_rows(observations, goals, rows)?;
        Ok(self.actor.act(&inputs, temperature, rng)?)
    }

    fn state(&self) -> Result<Vec<(String, Tensor)>, AgentError> {
        let mut tensors = group_tensors(&self.actor.params("actor"));
        tensors.extend(self.optimizer.state()?);
        Ok(tensors)
    }

    fn load_state(&mut self, tensors: &HashMap<String, Tensor>) -> Result<(), AgentError> {
        load_groups(&self.actor.params("actor"), tensors)?;
        Ok(self.optimizer.load_state(tensors)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_agents::GoalSampler;
    use waymark_datasets::dataset::ends_from_lengths;
    use waymark_datasets::{Dataset, DatasetParts, Matrix};

    /// Three trajectories on a circle whose action is a smooth function of the state.
    fn circle_data() -> Dataset {
        let lengths = [60, 80, 50];
        let rows: usize = lengths.iter().sum();
        let obs = (0..rows).flat_map(|i| [(0.1 * i as f32).sin(), (0.1 * i as f32).cos()]).collect();
        let actions = (0..rows).map(|i| 0.8 * (0.2 * i as f32).sin()).collect();
        let parts = DatasetParts {
            observations: Matrix::new(rows, 2, obs).unwrap(),
            actions: Matrix::new(rows, 1, actions).unwrap(),
            trajectory_end: ends_from_lengths(&lengths),
            ..DatasetParts::default()
        };
        Dataset::new(parts, None).unwrap()
    }

    #[test]
    fn config_round_trips_with_its_tag_and_rejects_unknown_fields() {
        let config = waymark_agents::agent::default_config("gcbc").unwrap();
        let json = serde_json::to_value(&config).unwrap();
        assert_eq!(json["type"], "gcbc");
        assert_eq!(json["actor"]["hidden"], serde_json::json!([256, 256]));
        let back = waymark_agents::agent::config_from_json(json).unwrap();
        assert_eq!(back.name(), "gcbc");
        let err = waymark_agents::agent::config_from_json(serde_json::json!({"type": "gcbc", "actr": {}})).unwrap_err();
        assert!(err.to_string().contains("actr"), "{err}");
        let err = waymark_agents::agent::default_config("gcbx").unwrap_err();
        assert!(err.to_string().contains("gcbc"), "{err}");
    }

    #[test]
    fn bc_loss_falls_and_state_round_trips() {
        let data = circle_data();
        let mut config = GcbcConfig::default();
        config.actor.hidden = vec![32, 32];
        config.optimizer.lr = 3e-3;
        let ctx = AgentContext { obs_dim: data.obs_dim(), goal_dim: data.obs_dim(), action_dim: data.action_dim(), seed: 0 };
        let mut agent = config.build(&ctx).unwrap();
        let sampler = GoalSampler::new(&data, config.sampler()).unwrap();
        let mut rng = rng_from_seed(1);
        let mut batch = GoalBatch::default();
        sampler.sample(128, &mut rng, &mut batch);
        let first = agent.validate(&batch).unwrap()[0].1;
        for _ in 0..200 {
            sampler.sample(128, &mut rng, &mut batch);
            agent.update(&batch).unwrap();
        }
        sampler.sample(128, &mut rng_from_seed(1), &mut batch);
        let last = agent.validate(&batch).unwrap()[0].1;
        assert!(last < first - 0.5, "BC loss {first} -> {last}");
        // A rebuilt agent with the saved state acts identically.
        let state: HashMap<String, Tensor> = agent.state().unwrap().into_iter().collect();
        let mut other = config.build(&AgentContext { seed: 99, ..ctx }).unwrap();
        other.load_state(&state).unwrap();
        let (obs, goals) = (&batch.observations[..data.obs_dim() * 4], &batch.actor_goals[..data.obs_dim() * 4]);
        let a = agent.act(obs, goals, 4, 0.0, &mut rng).unwrap();
        assert_eq!(a, other.act(obs, goals, 4, 0.0, &mut rng).unwrap());
    }
}
