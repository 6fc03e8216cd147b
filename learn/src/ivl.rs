//! The action-free goal-conditioned IQL learner: a double `V(s, g)` learned by expectile
//! regression toward `r + gamma V_targ(s', g)` (IVL, [`ivl_value_loss`]) and a Gaussian actor
//! extracted by AWR with the advantage `V(s', g) - V(s, g)`.
//!
//! It is GCIVL (the HIQL paper's "GC-IQL", `agents/src/gcivl.rs`) and both of QPHIL's
//! low-level policies (`pi_landmark` on landmark-relabelled goals, `pi_goal` on raw goals;
//! paper eq. `pigoal`), so it lives here once.

use candle_core::{Tensor, Var};
use waymark_base::rng::WaymarkRng;

use crate::agent::{AgentError, Metrics, Rows, concat_rows, scalar_mean};
use crate::nn::goal_value::{IvlBatch, ivl_value_loss};
use crate::nn::losses::awr_loss;
use crate::nn::{GaussianPolicy, GaussianPolicyConfig, GoalValue, GoalValueConfig};

/// The learner's loss settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IvlSettings {
    pub discount: f64,
    pub expectile: f64,
    /// AWR inverse temperature `beta`.
    pub temperature: f64,
}

/// One batch: the value's transitions and goals, the dataset actions, the actor's goals.
pub struct IvlInputs<'a> {
    pub value: IvlBatch<'a>,
    pub actions: &'a Tensor,
    pub actor_goals: &'a Tensor,
}

/// A value and an actor, trained together.
pub struct IvlLearner {
    pub value: GoalValue,
    pub actor: GaussianPolicy,
    /// Prefix of parameter-group and metric names (`""` for GCIVL, `"landmark."`, ...).
    prefix: String,
}

impl IvlLearner {
    pub fn new(
        value: &GoalValueConfig,
        actor: &GaussianPolicyConfig,
        (obs_dim, goal_dim, action_dim): (usize, usize, usize),
        prefix: &str,
        rng: &mut WaymarkRng,
    ) -> Result<IvlLearner, AgentError> {
        let value = GoalValue::new(value, obs_dim, goal_dim, rng)?;
        let actor = GaussianPolicy::new(actor.clone(), obs_dim + goal_dim, action_dim, rng)?;
        Ok(IvlLearner { value, actor, prefix: prefix.to_string() })
    }

    /// The trained parameters, for the optimiser.
    pub fn params(&self) -> Vec<(String, Var)> {
        let mut params = self.value.params(&format!("{}value", self.prefix));
        params.extend(self.actor.params(&format!("{}actor", self.prefix)));
        params
    }

    /// Every parameter a checkpoint holds (the optimiser's state aside): networks and targets.
    pub fn checkpoint_groups(&self) -> Vec<(String, Var)> {
        let mut groups = self.actor.params(&format!("{}actor", self.prefix));
        groups.extend(self.value.params(&format!("{}value", self.prefix)));
        groups.extend(self.value.target_params(&format!("{}value_target", self.prefix)));
        groups
    }

    /// The value's action-free double-V IQL loss, and its metrics.
    pub fn value_loss(&self, inputs: &IvlInputs<'_>, settings: IvlSettings) -> Result<(Tensor, Metrics), AgentError> {
        let value = ivl_value_loss(&self.value, &inputs.value, settings.discount, settings.expectile)?;
        let p = self.prefix.replace('.', "/");
        let metrics = vec![
            (format!("{p}value/loss"), scalar_mean(&value.loss)?),
            (format!("{p}value/mean"), value.value_mean),
            (format!("{p}value/advantage"), value.advantage_mean),
        ];
        Ok((value.loss, metrics))
    }

    /// The actor's AWR loss on `V(s', g) - V(s, g)`, and its metrics.
    pub fn actor_loss(&self, inputs: &IvlInputs<'_>, settings: IvlSettings) -> Result<(Tensor, Metrics), AgentError> {
        let (obs, next_obs, goals) = (inputs.value.observations, inputs.value.next_observations, inputs.actor_goals);
        let adv = (self.value.mean_value_detached(next_obs, goals)? - self.value.mean_value_detached(obs, goals)?)?;
        let log_prob = self.actor.log_prob(&Tensor::cat(&[obs, goals], 1)?, inputs.actions)?;
        let (loss, weights) = awr_loss(&log_prob, &adv, settings.temperature)?;
        let p = self.prefix.replace('.', "/");
        let metrics = vec![
            (format!("{p}actor/loss"), scalar_mean(&loss)?),
            (format!("{p}actor/advantage"), scalar_mean(&adv)?),
            (format!("{p}actor/awr_weight"), scalar_mean(&weights)?),
            // The unweighted log-likelihood of the data's actions (OGBench's `bc_log_prob`).
            (format!("{p}actor/bc_log_prob"), scalar_mean(&log_prob)?),
            (format!("{p}actor/std"), self.actor.mean_std()?),
        ];
        Ok((loss, metrics))
    }

    /// Value loss plus actor loss, and their metrics.
    pub fn loss(&self, inputs: &IvlInputs<'_>, settings: IvlSettings) -> Result<(Tensor, Metrics), AgentError> {
        let (value_loss, mut metrics) = self.value_loss(inputs, settings)?;
        let (actor_loss, actor_metrics) = self.actor_loss(inputs, settings)?;
        metrics.extend(actor_metrics);
        Ok(((value_loss + actor_loss)?, metrics))
    }

    pub fn act(&self, observations: Rows, goals: Rows, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, AgentError> {
        Ok(self.actor.act(&concat_rows(observations, goals)?, temperature, rng)?)
    }

    /// Mean `V(s, g)` per row.
    pub fn values(&self, observations: Rows, goals: Rows) -> Result<Vec<f32>, AgentError> {
        observations.check_pairs(&goals)?;
        let v = self.value.mean_value_detached(&observations.tensor()?, &goals.tensor()?)?;
        Ok(v.to_vec1::<f32>()?)
    }
}
