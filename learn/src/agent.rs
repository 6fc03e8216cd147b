//! The agent plugin interface every learner implements.
//!
//! An agent is two things: an [`AgentConfig`], plain serde data tagged with the agent's name
//! (`{"type": "gcbc", ...}`) and registered through `typetag`, so a run file rebuilds any agent
//! and a crate adds an agent without editing a central list; and the [`Agent`] it builds, which
//! updates on batches, acts, and saves and restores its tensors.
//!
//! Some agents are one algorithm under different settings (HGCBC is HIQL with advantage
//! weighting off). Those settings are registered as [`NamedConfig`]s, from the crate that
//! defines the agent, and [`default_config`] finds them by name.

use std::collections::HashMap;

use candle_core::Tensor;
use waymark_base::rng::WaymarkRng;

use crate::nn::NnError;
use crate::nn::goal_value::IvlBatch;
use crate::preset::Preset;
use crate::sampler::{GoalBatch, GoalSamplerConfig};

/// Named scalar metrics of one update (`"actor/loss"`, `"actor/grad_norm"`, ...).
pub type Metrics = Vec<(String, f64)>;

/// Errors agents report.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Nn(#[from] NnError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error("{0}")]
    Invalid(String),
}

/// What an agent is built for: the data's dimensions, the maze, and the run's seed.
#[derive(Clone, Debug)]
pub struct AgentContext {
    pub obs_dim: usize,
    /// Goals are full observations (OGBench's `info["goal"]`), so this equals `obs_dim`.
    pub goal_dim: usize,
    pub action_dim: usize,
    /// Seed of the agent's weights (the training loop derives it from the run seed).
    pub seed: u64,
    /// The maze, for agents that size themselves by it (QPHIL's landmark count); `None` when
    /// unknown (toy data).
    pub maze: Option<MazeFacts>,
}

/// What of a goal observation a network reads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalInput {
    /// The whole goal observation (HIQL's and OGBench's code).
    #[default]
    Observation,
    /// Only the goal's xy position (the observation's first two values): D4RL's `target_goal`,
    /// the goal RvS-G conditions behaviour cloning on. The goal's joint angles and velocities
    /// say nothing about where to go, and the evaluation goal's (a settled ant) differ from the
    /// future states the policy trains on.
    Position,
}

impl GoalInput {
    /// How many values a goal of `goal_dim` becomes.
    pub fn width(self, goal_dim: usize) -> usize {
        match self {
            GoalInput::Observation => goal_dim,
            GoalInput::Position => goal_dim.min(2),
        }
    }

    /// The part of each goal row the network reads, [`GoalInput::width`] values per row.
    pub fn select<'a>(self, goals: Rows<'a>) -> std::borrow::Cow<'a, [f32]> {
        match self {
            GoalInput::Observation => goals.values().into(),
            GoalInput::Position => xy_of(goals.values(), goals.width()).into(),
        }
    }
}

/// The xy (first two values, at most) of each `width`-wide row of `rows`.
pub fn xy_of(rows: &[f32], width: usize) -> Vec<f32> {
    let keep = width.min(2);
    rows.chunks(width).flat_map(|r| &r[..keep]).copied().collect()
}

/// What an agent may know of its maze.
#[derive(Clone, Debug, PartialEq)]
pub struct MazeFacts {
    pub free_cells: usize,
    /// Width and height of the grid in metres (x, y).
    pub extent: [f64; 2],
}

/// Something an agent did in an episode, for recordings: when, of which kind (`"plan"`, the
/// entity it is drawn under), what (`"plan [3, 5, 9]"`), and world xy points to draw (a plan's
/// landmarks).
#[derive(Clone, Debug, PartialEq)]
pub struct AgentEvent {
    pub step: usize,
    pub kind: &'static str,
    pub label: String,
    pub points: Vec<[f32; 2]>,
}

/// An agent's settings; serialised with a `"type"` tag naming the agent.
#[typetag::serde(tag = "type")]
pub trait AgentConfig: std::fmt::Debug + Send + Sync {
    /// The name runs and tables show: the `"type"` tag, or the [`NamedConfig`] it was made as.
    fn name(&self) -> &str;
    /// How training batches are sampled.
    fn sampler(&self) -> GoalSamplerConfig;
    /// Applies a preset's network sizes (the preset's `None` fields keep the agent's values).
    fn apply_preset(&mut self, preset: &Preset);
    fn build(&self, ctx: &AgentContext) -> Result<Box<dyn Agent>, AgentError>;
    fn clone_box(&self) -> Box<dyn AgentConfig>;
}

impl Clone for Box<dyn AgentConfig> {
    fn clone(&self) -> Box<dyn AgentConfig> {
        self.clone_box()
    }
}

/// A named configuration of an agent, registered with `inventory::submit!` next to the agent.
pub struct NamedConfig {
    pub name: &'static str,
    /// One line for `waymark agents`.
    pub summary: &'static str,
    pub make: fn() -> Box<dyn AgentConfig>,
}

inventory::collect!(NamedConfig);

/// Every registered named configuration, sorted by name.
pub fn named_configs() -> Vec<&'static NamedConfig> {
    let mut all: Vec<&NamedConfig> = inventory::iter::<NamedConfig>.into_iter().collect();
    all.sort_by_key(|c| c.name);
    all
}

/// The config registered as `name`, e.g. `"gcbc"` or `"hgcbc"`. Unknown names list the
/// registered ones.
pub fn default_config(name: &str) -> Result<Box<dyn AgentConfig>, AgentError> {
    let all = named_configs();
    match all.iter().find(|c| c.name == name) {
        Some(config) => Ok((config.make)()),
        None => {
            let names: Vec<&str> = all.iter().map(|c| c.name).collect();
            Err(AgentError::Invalid(format!("unknown agent {name:?}; known agents: {}", names.join(", "))))
        }
    }
}

/// A config from JSON with a `"type"` tag; missing fields take their defaults, unknown fields
/// are errors.
pub fn config_from_json(value: serde_json::Value) -> Result<Box<dyn AgentConfig>, AgentError> {
    serde_json::from_value(value).map_err(|e| AgentError::Invalid(format!("agent config: {e}")))
}

/// `config` with `overrides` applied, each `PATH=VALUE` (`low_temperature=1`,
/// `sampler.actor_p_randomgoal=0.3`, `inference.replan=on_unplanned_landmark`): the value is
/// JSON, or else a string. Checked by the config's own deserialisation, so an unknown field or
/// a wrong type is an error that names the fields there are.
pub fn config_with_overrides(config: &dyn AgentConfig, overrides: &[String]) -> Result<Box<dyn AgentConfig>, AgentError> {
    let invalid = |spec: &str, why: String| AgentError::Invalid(format!("--set {spec}: {why}"));
    let mut value = serde_json::to_value(config).map_err(|e| AgentError::Invalid(e.to_string()))?;
    for spec in overrides {
        let (path, raw) = spec.split_once('=').ok_or_else(|| invalid(spec, "write PATH=VALUE, e.g. low_temperature=1".into()))?;
        if path == "type" {
            return Err(invalid(spec, "the agent type is fixed; choose another agent instead".into()));
        }
        let mut slot = &mut value;
        for key in path.split('.') {
            let fields = slot.as_object_mut().ok_or_else(|| invalid(spec, format!("`{key}` is inside a plain value, not a table")))?;
            let known = fields.keys().cloned().collect::<Vec<_>>().join(", ");
            slot = fields.get_mut(key).ok_or_else(|| invalid(spec, format!("no field `{key}` there; its fields are {known}")))?;
        }
        *slot = serde_json::from_str(raw).unwrap_or_else(|_| serde_json::Value::String(raw.to_string()));
    }
    config_from_json(value).map_err(|e| AgentError::Invalid(format!("--set {}: {e}", overrides.join(" --set "))))
}

/// The landmark of each drawn position, and every landmark's decoded xy.
pub type LandmarkMap = (Vec<u32>, Vec<[f32; 2]>);

/// Row-major rows of one width: a batch of observations or goals. Built checked, so every
/// consumer can rely on at least one row and a whole number of them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rows<'a> {
    values: &'a [f32],
    width: usize,
}

impl<'a> Rows<'a> {
    /// `values` as rows of `width`; an error unless they are one or more whole rows.
    pub fn new(values: &'a [f32], width: usize) -> Result<Rows<'a>, AgentError> {
        if width == 0 || values.is_empty() || !values.len().is_multiple_of(width) {
            return Err(AgentError::Invalid(format!("{} values are not one or more rows of {width}", values.len())));
        }
        Ok(Rows { values, width })
    }

    /// `values` split into `count` rows; an error unless that is possible.
    pub fn split(values: &'a [f32], count: usize) -> Result<Rows<'a>, AgentError> {
        if count == 0 || !values.len().is_multiple_of(count) {
            return Err(AgentError::Invalid(format!("cannot split {} values into {count} rows", values.len())));
        }
        Rows::new(values, values.len() / count)
    }

    pub fn count(&self) -> usize {
        self.values.len() / self.width
    }

    pub fn width(&self) -> usize {
        self.width
    }

    /// All rows, row-major.
    pub fn values(&self) -> &'a [f32] {
        self.values
    }

    pub fn row(&self, i: usize) -> &'a [f32] {
        &self.values[i * self.width..(i + 1) * self.width]
    }

    pub fn iter(&self) -> std::slice::Chunks<'a, f32> {
        self.values.chunks(self.width)
    }

    /// The rows as a `(count, width)` tensor.
    pub fn tensor(&self) -> Result<Tensor, AgentError> {
        Ok(crate::nn::tensor(self.values.to_vec(), (self.count(), self.width))?)
    }

    /// An error unless `other` has as many rows (observations and their goals).
    pub fn check_pairs(&self, other: &Rows) -> Result<usize, AgentError> {
        if self.count() != other.count() {
            return Err(AgentError::Invalid(format!("{} observations but {} goals", self.count(), other.count())));
        }
        Ok(self.count())
    }
}

/// A learner: what training and evaluation need of it.
pub trait Agent: Send {
    /// Fits what needs the whole training dataset before the batch updates (QPHIL's tokenizer
    /// and planner) and returns metric rows `(stage, metrics)` for the log. `validation` is the
    /// dataset [`Agent::validate`]'s batches will come from (QPHIL indexes its rows). Called at the start
    /// of every training run, resumed ones included: an agent restored from a checkpoint only
    /// rebuilds what it derives from the data. Most agents need nothing. `progress` takes a
    /// line now and then ("tokenizer 200/1833 steps") for the person waiting.
    fn prepare(
        &mut self,
        _data: &waymark_datasets::Dataset,
        _validation: Option<&waymark_datasets::Dataset>,
        _seed: u64,
        _progress: &dyn Fn(&str),
    ) -> Result<Vec<(String, Metrics)>, AgentError> {
        Ok(Vec::new())
    }
    /// Whether a restored agent needs [`Agent::prepare`] on its training data before it can
    /// act: its inference, as configured, reads something it derives from the data and
    /// checkpoints do not hold (QPHIL's `inference.seen_steps_only`). Evaluation then reads the
    /// run's dataset first.
    fn needs_training_data(&self) -> bool {
        false
    }
    /// One gradient step on `batch`; returns the step's metrics.
    fn update(&mut self, batch: &GoalBatch) -> Result<Metrics, AgentError>;
    /// The training losses on `batch` without changing the agent (validation).
    fn validate(&self, batch: &GoalBatch) -> Result<Metrics, AgentError>;
    /// One action per observation and goal row; temperature 0 acts deterministically (the
    /// evaluation protocol), noise comes from `rng`.
    fn act(&self, observations: Rows, goals: Rows, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, AgentError>;
    /// A new evaluation episode begins in `slot` (agents with per-episode state forget the
    /// slot's last episode).
    fn start_episode(&mut self, _slot: usize) {}
    /// Actions for the episodes running in `slots`, one row each. Agents that keep a plan per
    /// episode (QPHIL) override this; the others act as [`Agent::act`].
    fn act_episodes(
        &mut self,
        _slots: &[usize],
        observations: Rows,
        goals: Rows,
        temperature: f64,
        rng: &mut WaymarkRng,
    ) -> Result<Vec<Vec<f32>>, AgentError> {
        self.act(observations, goals, temperature, rng)
    }
    /// Every tensor needed to continue training exactly: parameters, targets, optimiser state.
    fn state(&self) -> Result<Vec<(String, Tensor)>, AgentError>;
    /// Restores [`Agent::state`] output.
    fn load_state(&mut self, tensors: &HashMap<String, Tensor>) -> Result<(), AgentError>;
    /// What the agent can show in recordings beyond its actions; `None` for agents with
    /// nothing more (GCBC).
    fn recording(&self) -> Option<&dyn RecordingHooks> {
        None
    }
}

/// What recordings and evaluation reports draw of an agent beyond its actions. Every method
/// has a default meaning "the agent has none", so an agent implements what it has.
pub trait RecordingHooks {
    /// The value estimate `V(s, g)` per row.
    fn values(&self, _observations: Rows, _goals: Rows) -> Result<Option<Vec<f32>>, AgentError> {
        Ok(None)
    }
    /// What each episode in `slots` heads for now, at least its world xy (the first two
    /// values): HIQL's subgoal as a full state (a representation comes back as the nearby
    /// state that represents it best), QPHIL's landmark.
    fn subgoals(&self, _slots: &[usize], _observations: Rows, _goals: Rows) -> Result<Option<Vec<Vec<f32>>>, AgentError> {
        Ok(None)
    }
    /// What happened so far in the episode of `slot` (plans, landmarks reached).
    fn events(&self, _slot: usize) -> Vec<AgentEvent> {
        Vec::new()
    }
    /// For drawing landmark maps: the landmark of each world xy in `xy` (pairs) and the decoded
    /// position of every landmark.
    fn landmark_map(&self, _xy: &[f32]) -> Result<Option<LandmarkMap>, AgentError> {
        Ok(None)
    }
}

/// Rows `[a_i, b_i]`: the `concat[s, g]` input of goal-conditioned networks.
pub fn concat_rows(a: Rows, b: Rows) -> Result<Tensor, AgentError> {
    let rows = a.check_pairs(&b)?;
    let mut out = Vec::with_capacity(a.values().len() + b.values().len());
    for (ra, rb) in a.iter().zip(b.iter()) {
        out.extend_from_slice(ra);
        out.extend_from_slice(rb);
    }
    Ok(crate::nn::tensor(out, (rows, a.width() + b.width()))?)
}

/// The DDPG+BC actor loss of OGBench's GCIQL, CRL and QRL: `critic` scores the policy's mean action,
/// clipped to [-1, 1] (gradient into the actor only, through the action), plus `alpha` times
/// the behaviour-cloning log-likelihood of the data's `actions`; with its metrics.
pub fn ddpg_bc_actor_loss(
    actor: &crate::nn::GaussianPolicy,
    actor_input: &Tensor,
    actions: &Tensor,
    alpha: f64,
    critic: impl Fn(&Tensor) -> Result<Tensor, AgentError>,
) -> Result<(Tensor, Metrics), AgentError> {
    let mean = actor.mean(actor_input)?;
    let q_pi = critic(&mean.clamp(-1f32, 1f32)?)?;
    let log_prob = actor.log_prob_at(&mean, actions)?;
    let loss = crate::nn::losses::ddpg_bc_loss(&q_pi, &log_prob, alpha)?;
    let metrics = vec![
        ("actor/loss".to_string(), scalar_mean(&loss)?),
        ("actor/q_pi".to_string(), scalar_mean(&q_pi)?),
        ("actor/log_prob".to_string(), scalar_mean(&log_prob)?),
    ];
    Ok((loss, metrics))
}

/// One gradient step: backpropagates `loss`, applies `optimizer`, and returns each parameter
/// group's gradient norm as `{group}/grad_norm`.
pub fn gradient_step(optimizer: &mut crate::nn::Adam, loss: &Tensor) -> Result<Metrics, AgentError> {
    let norms = optimizer.step(&loss.backward()?)?;
    Ok(norms.into_iter().map(|(group, norm)| (format!("{group}/grad_norm"), norm)).collect())
}

/// A [`GoalBatch`] as tensors: `(batch, dim)` rows, `(batch)` rewards and masks.
pub struct BatchTensors {
    pub observations: Tensor,
    pub next_observations: Tensor,
    pub actions: Tensor,
    pub value_goals: Tensor,
    pub actor_goals: Tensor,
    pub rewards: Tensor,
    pub masks: Tensor,
    /// The subgoal fields, when the sampler drew them (`subgoal_steps`).
    pub hierarchy: Option<HierarchyTensors>,
}

/// HIQL's fields of a batch: `s_{t+k}`, the high-level goal and the subgoal target.
pub struct HierarchyTensors {
    pub low_actor_goals: Tensor,
    pub high_actor_goals: Tensor,
    pub high_actor_targets: Tensor,
}

impl BatchTensors {
    pub fn new(batch: &GoalBatch) -> Result<BatchTensors, AgentError> {
        let n = batch.size;
        let hierarchy = if batch.low_actor_goals.is_empty() {
            None
        } else {
            Some(HierarchyTensors {
                low_actor_goals: rows_tensor(&batch.low_actor_goals, n)?,
                high_actor_goals: rows_tensor(&batch.high_actor_goals, n)?,
                high_actor_targets: rows_tensor(&batch.high_actor_targets, n)?,
            })
        };
        Ok(BatchTensors {
            observations: rows_tensor(&batch.observations, n)?,
            next_observations: rows_tensor(&batch.next_observations, n)?,
            actions: rows_tensor(&batch.actions, n)?,
            value_goals: rows_tensor(&batch.value_goals, n)?,
            actor_goals: rows_tensor(&batch.actor_goals, n)?,
            rewards: crate::nn::tensor(batch.rewards.clone(), n)?,
            masks: crate::nn::tensor(batch.masks.clone(), n)?,
            hierarchy,
        })
    }

    /// The value-goal transition the IVL loss reads.
    pub fn ivl(&self) -> IvlBatch<'_> {
        IvlBatch {
            observations: &self.observations,
            next_observations: &self.next_observations,
            goals: &self.value_goals,
            rewards: &self.rewards,
            masks: &self.masks,
        }
    }
}

/// A row-major batch field as a `(rows, len / rows)` tensor.
pub fn rows_tensor(values: &[f32], rows: usize) -> Result<Tensor, AgentError> {
    Rows::split(values, rows)?.tensor()
}

/// The mean of a tensor as an `f64`, for metrics.
pub fn scalar_mean(t: &Tensor) -> Result<f64, AgentError> {
    Ok(t.detach().mean_all()?.to_scalar::<f32>()? as f64)
}

/// Restores parameter groups by name from checkpoint tensors.
pub fn load_groups(groups: &[(String, candle_core::Var)], tensors: &HashMap<String, Tensor>) -> Result<(), AgentError> {
    for (name, var) in groups {
        let t = tensors.get(name).ok_or_else(|| AgentError::Invalid(format!("checkpoint has no tensor {name}")))?;
        if t.dims() != var.dims() {
            return Err(AgentError::Invalid(format!(
                "checkpoint tensor {name} has shape {:?} but the agent built here has {:?}: the checkpoint is of other network sizes or \
                 observation/action widths than this config and env; evaluate with the run's own preset and an env of the same robot",
                t.dims(),
                var.dims()
            )));
        }
        var.set(t)?;
    }
    Ok(())
}

/// A checkpoint of parameter groups and the Adam that trains them, for [`Agent::state`]: each
/// group's tensor under its name, then the optimiser's moments and step.
pub fn checkpoint_tensors(groups: &[(String, candle_core::Var)], optimizer: &crate::nn::Adam) -> Result<Vec<(String, Tensor)>, AgentError> {
    let mut tensors: Vec<(String, Tensor)> = groups.iter().map(|(n, v)| (n.clone(), v.as_tensor().clone())).collect();
    tensors.extend(optimizer.state()?);
    Ok(tensors)
}

/// Restores what [`checkpoint_tensors`] wrote, for [`Agent::load_state`].
pub fn load_checkpoint(
    groups: &[(String, candle_core::Var)],
    optimizer: &mut crate::nn::Adam,
    tensors: &HashMap<String, Tensor>,
) -> Result<(), AgentError> {
    load_groups(groups, tensors)?;
    Ok(optimizer.load_state(tensors)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_one_or_more_whole_rows() {
        let values = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let rows = Rows::new(&values, 2).unwrap();
        assert_eq!((rows.count(), rows.row(2)), (3, &[5.0, 6.0][..]));
        assert_eq!(Rows::split(&values, 2).unwrap().width(), 3);
        for bad in [Rows::new(&values, 4), Rows::new(&values, 0), Rows::new(&[], 3), Rows::split(&values, 0), Rows::split(&values, 4)] {
            assert!(matches!(bad, Err(AgentError::Invalid(_))), "{bad:?}");
        }
        let goals = Rows::new(&values[..4], 2).unwrap();
        assert!(rows.check_pairs(&goals).unwrap_err().to_string().contains("3 observations but 2 goals"));
        assert!(concat_rows(rows, goals).is_err());
    }

    #[test]
    fn goal_input_keeps_whole_goals_or_their_xy() {
        let goals = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let rows = Rows::new(&goals, 3).unwrap();
        assert_eq!(GoalInput::Observation.select(rows).as_ref(), &goals);
        assert_eq!(GoalInput::Position.select(rows).as_ref(), &[1.0, 2.0, 4.0, 5.0]);
        assert_eq!((GoalInput::Observation.width(29), GoalInput::Position.width(29)), (29, 2));
    }
}
