//! GCBC, goal-conditioned behaviour cloning (Ghosh et al. 2019): `max E[log pi(a | s, g)]` with
//! `g` a uniformly drawn future state of the same trajectory, Adam 3e-4.
//!
//! Named configurations, each named for its source:
//! - `gcbc`: OGBench's `impls/agents/gcbc.py` (its antmaze-navigate command uses the defaults):
//!   a GELU 512 x 3 Gaussian actor with the std fixed at 1;
//! - `gcbc-paper`: as the HIQL paper runs it and QPHIL's table reports it, HIQL's code with AWR
//!   temperature 0 and no subgoals (reference §2.1): a ReLU 256 x 2 actor with a learned
//!   state-independent log-std;
//! - `gcbc-xy`: `gcbc` on the goal's xy position only, as RvS-G conditions behaviour cloning
//!   on AntMaze.

use std::collections::HashMap;

use candle_core::Tensor;
use serde::{Deserialize, Serialize};
use waymark_base::rng::{WaymarkRng, rng_from_seed};
use waymark_learn::agent::{NamedConfig, checkpoint_tensors, concat_rows, gradient_step, load_checkpoint};
use waymark_learn::nn::{Adam, AdamConfig, GaussianPolicy, GaussianPolicyConfig};
use waymark_learn::{Agent, AgentConfig, AgentContext, AgentError, GoalBatch, GoalInput, GoalSamplerConfig, Metrics, Preset, Rows};

/// GCBC's settings; defaults are OGBench's (`gcbc`), [`GcbcConfig::paper`] the HIQL repository's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GcbcConfig {
    /// The name runs and tables show (`gcbc`, `gcbc-paper`, `gcbc-xy`).
    pub name: String,
    /// What of the goal observation the actor reads.
    pub goal_input: GoalInput,
    /// The actor `pi(a | s, g)` (OGBench: GELU 512 x 3, std 1; HIQL repository: ReLU 256 x 2,
    /// learned log-std).
    pub actor: GaussianPolicyConfig,
    /// Adam (lr 3e-4).
    pub optimizer: AdamConfig,
    /// Goal sampling: only the actor goals are used (uniform future state of the trajectory).
    pub sampler: GoalSamplerConfig,
}

impl Default for GcbcConfig {
    fn default() -> GcbcConfig {
        GcbcConfig {
            name: "gcbc".into(),
            goal_input: GoalInput::Observation,
            actor: GaussianPolicyConfig::ogbench(vec![512, 512, 512]),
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

impl GcbcConfig {
    /// The HIQL repository's GCBC: a ReLU 256 x 2 actor with a learned log-std.
    pub fn paper() -> GcbcConfig {
        GcbcConfig { name: "gcbc-paper".into(), actor: GaussianPolicyConfig::default(), ..GcbcConfig::default() }
    }
}

inventory::submit! {
    NamedConfig { name: "gcbc", summary: "goal-conditioned behaviour cloning, OGBench's settings", make: || Box::new(GcbcConfig::default()) }
}

inventory::submit! {
    NamedConfig { name: "gcbc-paper", summary: "goal-conditioned behaviour cloning as the HIQL paper runs it (its code, temperature 0)", make: || Box::new(GcbcConfig::paper()) }
}

inventory::submit! {
    NamedConfig {
        name: "gcbc-xy",
        summary: "goal-conditioned behaviour cloning on the goal's xy position only (RvS-G's goal)",
        make: || Box::new(GcbcConfig { name: "gcbc-xy".into(), goal_input: GoalInput::Position, ..GcbcConfig::default() }),
    }
}

#[typetag::serde(name = "gcbc")]
impl AgentConfig for GcbcConfig {
    fn name(&self) -> &str {
        &self.name
    }

    fn sampler(&self) -> GoalSamplerConfig {
        self.sampler.clone()
    }

    fn apply_preset(&mut self, preset: &Preset) {
        preset.set_sizes([&mut self.actor.hidden], []);
    }

    fn build(&self, ctx: &AgentContext) -> Result<Box<dyn Agent>, AgentError> {
        let mut rng = rng_from_seed(ctx.seed);
        let actor = GaussianPolicy::new(self.actor.clone(), ctx.obs_dim + self.goal_input.width(ctx.goal_dim), ctx.action_dim, &mut rng)?;
        let optimizer = Adam::new(self.optimizer.clone(), actor.params("actor"));
        Ok(Box::new(Gcbc { actor, optimizer, goal_input: self.goal_input }))
    }

    fn clone_box(&self) -> Box<dyn AgentConfig> {
        Box::new(self.clone())
    }
}

/// A trained or training GCBC agent.
pub struct Gcbc {
    actor: GaussianPolicy,
    optimizer: Adam,
    goal_input: GoalInput,
}

/// GCBC's loss: `-mean(log pi(a | s, g))`.
pub fn bc_loss(actor: &GaussianPolicy, inputs: &Tensor, actions: &Tensor) -> Result<Tensor, AgentError> {
    Ok(actor.log_prob(inputs, actions)?.mean_all()?.neg()?)
}

impl Gcbc {
    fn loss(&self, batch: &GoalBatch) -> Result<Tensor, AgentError> {
        let goals = Rows::split(&batch.actor_goals, batch.size)?;
        let selected = self.goal_input.select(goals);
        let inputs = concat_rows(Rows::split(&batch.observations, batch.size)?, Rows::new(&selected, self.goal_input.width(goals.width()))?)?;
        let actions = waymark_learn::nn::tensor(batch.actions.clone(), (batch.size, self.actor.action_dim()))?;
        bc_loss(&self.actor, &inputs, &actions)
    }
}

impl Agent for Gcbc {
    fn update(&mut self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        let loss = self.loss(batch)?;
        let mut metrics = vec![("actor/loss".to_string(), loss.to_scalar::<f32>()? as f64)];
        metrics.extend(gradient_step(&mut self.optimizer, &loss)?);
        metrics.push(("actor/std".to_string(), self.actor.mean_std()?));
        Ok(metrics)
    }

    fn validate(&self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        Ok(vec![("actor/loss".to_string(), self.loss(batch)?.to_scalar::<f32>()? as f64)])
    }

    fn act(&self, observations: Rows, goals: Rows, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, AgentError> {
        let selected = self.goal_input.select(goals);
        let inputs = concat_rows(observations, Rows::new(&selected, self.goal_input.width(goals.width()))?)?;
        Ok(self.actor.act(&inputs, temperature, rng)?)
    }

    fn state(&self) -> Result<Vec<(String, Tensor)>, AgentError> {
        checkpoint_tensors(&self.actor.params("actor"), &self.optimizer)
    }

    fn load_state(&mut self, tensors: &HashMap<String, Tensor>) -> Result<(), AgentError> {
        load_checkpoint(&self.actor.params("actor"), &mut self.optimizer, tensors)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bc_loss_is_the_mean_negative_log_likelihood() {
        let mut rng = rng_from_seed(0);
        let actor = GaussianPolicy::new(GaussianPolicyConfig::default(), 2, 1, &mut rng).unwrap();
        let inputs = waymark_learn::nn::tensor(vec![0.0, 0.0, 0.0, 0.0], (2, 2)).unwrap();
        let mean = actor.mode(&inputs).unwrap().to_vec2::<f32>().unwrap();
        // std 1 at init: -log N(a) = 0.5 z^2 + 0.5 ln(2 pi) with z = 1 and 3.
        let actions = waymark_learn::nn::tensor(vec![mean[0][0] + 1.0, mean[1][0] - 3.0], (2, 1)).unwrap();
        let loss = bc_loss(&actor, &inputs, &actions).unwrap().to_scalar::<f32>().unwrap() as f64;
        let expected = (0.5 + 4.5) / 2.0 + 0.5 * std::f64::consts::TAU.ln();
        assert!((loss - expected).abs() < 1e-5, "{loss} vs {expected}");
    }
}
