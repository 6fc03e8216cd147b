//! HIQL (Park et al. 2023), hierarchical implicit Q-learning, as its repository runs it on
//! AntMaze (reference §2.1-2.5), and HGCBC, the same hierarchy with advantage weighting off.
//!
//! One action-free value `V(s, g)` (double V, expectile 0.7) trains two policies by AWR:
//! - the high policy `pi_h(z | s, g)` proposes the subgoal `k` steps ahead, weighted by
//!   `V(s_{t+k}, g) - V(s, g)`. With the goal representation (`value.goal_rep`), `z` is
//!   `phi(s, s_{t+k})`, a 10-dim vector of length `sqrt(10)` that the value also reads its goals
//!   through; without it, `z` is the state offset `s_{t+k} - s`;
//! - the low policy `pi_l(a | s, z)` walks to the subgoal, weighted by
//!   `V(s', s_{t+k}) - V(s, s_{t+k})`; it reads `phi` with a stop-gradient.
//!
//! At inference the high policy is queried at every step, as the reference does.
//!
//! Named configurations, each named for its source:
//! - `hiql`: OGBench's `impls/agents/hiql.py` `get_config` with its antmaze-navigate command
//!   (`--agent.high_alpha=3.0 --agent.low_alpha=3.0`): AWR temperatures 3, GELU actors of
//!   512 x 3 with the std fixed at 1 (`const_std`), actor goals all from the trajectory;
//! - `hiql-paper`: the HIQL repository's AntMaze command (reference §2.1-2.2): temperatures 1,
//!   ReLU actors of 256 x 2 with a learned log-std, high-level goals random w.p. 0.3;
//! - `hiql-norep` and `hiql-norep-paper`: the same without the representation;
//! - `hgcbc`: the HIQL repository's HGCBC command (both temperatures 0, no representation, no
//!   random high-level goals). With both temperatures 0 and no representation the value has no
//!   use, so HGCBC does not train one.
//!
//! `hiql` is the default because at the CPU budgets here OGBench's settings reached goals where
//! the paper's did not (`docs/results/reference.md`).

use std::collections::HashMap;

use candle_core::{Tensor, Var};
use serde::{Deserialize, Serialize};
use waymark_base::rng::{WaymarkRng, rng_from_seed};
use waymark_learn::agent::{
    BatchTensors, HierarchyTensors, NamedConfig, checkpoint_tensors, gradient_step, load_checkpoint, rows_tensor, scalar_mean,
};
use waymark_learn::nn::goal_value::{ivl_value_loss, length_normalize};
use waymark_learn::nn::losses::awr_loss;
use waymark_learn::nn::{Adam, AdamConfig, GaussianPolicy, GaussianPolicyConfig, GoalRepConfig, GoalValue, GoalValueConfig};
use waymark_learn::{Agent, AgentConfig, AgentContext, AgentError, GoalBatch, GoalSamplerConfig, Metrics, Preset, RecordingHooks, Rows};

/// HIQL's settings; defaults are OGBench's (`hiql`), [`HiqlConfig::paper`] the HIQL repository's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HiqlConfig {
    /// The name runs and tables show (`hiql`, `hiql-norep`, `hgcbc`).
    pub name: String,
    /// `V(s, g)`: 512 x 3, two members, with the 10-dim goal representation (512 x 3) that the
    /// target value reads live (both sources).
    pub value: GoalValueConfig,
    /// The low policy `pi_l(a | s, z)` (OGBench: GELU 512 x 3, std 1; HIQL repository: ReLU
    /// 256 x 2, learned log-std).
    pub low_actor: GaussianPolicyConfig,
    /// The high policy `pi_h(z | s, g)` (raw goal input, no encoder; shaped as the low one).
    pub high_actor: GaussianPolicyConfig,
    /// One Adam over all parameters (lr 3e-4).
    pub optimizer: AdamConfig,
    /// Goal sampling: `subgoal_steps` is `k` (25; 50 on ultra, 100 on extreme), the actor goal
    /// probabilities give the high-level goals (random w.p. `actor_p_randomgoal`: 0 in OGBench,
    /// 0.3 in the HIQL repository), and `discount` is the value's discount.
    pub sampler: GoalSamplerConfig,
    /// Expectile of the value regression (0.7).
    pub expectile: f64,
    /// AWR inverse temperature of the low policy (OGBench's `low_alpha` 3; the HIQL
    /// repository's `temperature` 1; 0 turns weighting off).
    pub low_temperature: f64,
    /// AWR inverse temperature of the high policy (OGBench's `high_alpha` 3; HIQL repository 1).
    pub high_temperature: f64,
    /// Polyak rate of the target value (0.005).
    pub target_update_rate: f64,
}

impl Default for HiqlConfig {
    fn default() -> HiqlConfig {
        HiqlConfig {
            name: "hiql".into(),
            value: GoalValueConfig { goal_rep: Some(GoalRepConfig::default()), ..GoalValueConfig::default() },
            low_actor: GaussianPolicyConfig::ogbench(vec![512, 512, 512]),
            high_actor: GaussianPolicyConfig::ogbench(vec![512, 512, 512]),
            optimizer: AdamConfig::default(),
            sampler: GoalSamplerConfig { actor_p_trajgoal: 1.0, actor_p_randomgoal: 0.0, subgoal_steps: Some(25), ..GoalSamplerConfig::default() },
            expectile: 0.7,
            low_temperature: 3.0,
            high_temperature: 3.0,
            target_update_rate: 0.005,
        }
    }
}

impl HiqlConfig {
    /// The HIQL repository's AntMaze command: temperatures 1, ReLU 256 x 2 actors with a learned
    /// log-std, high-level goals random w.p. 0.3.
    pub fn paper() -> HiqlConfig {
        let mut config = HiqlConfig {
            name: "hiql-paper".into(),
            low_actor: GaussianPolicyConfig::default(),
            high_actor: GaussianPolicyConfig::default(),
            low_temperature: 1.0,
            high_temperature: 1.0,
            ..HiqlConfig::default()
        };
        config.sampler.actor_p_trajgoal = 0.7;
        config.sampler.actor_p_randomgoal = 0.3;
        config
    }

    /// `self` without the goal representation, named `name`: the value and the low policy read
    /// raw goals and the high policy predicts state offsets.
    pub fn without_representation(self, name: &str) -> HiqlConfig {
        let mut config = HiqlConfig { name: name.into(), ..self };
        config.value.goal_rep = None;
        config
    }

    /// HGCBC: the HIQL repository's hierarchy trained by plain behaviour cloning.
    pub fn hgcbc() -> HiqlConfig {
        let mut config = HiqlConfig { low_temperature: 0.0, high_temperature: 0.0, ..HiqlConfig::paper().without_representation("hgcbc") };
        config.sampler.actor_p_trajgoal = 1.0;
        config.sampler.actor_p_randomgoal = 0.0;
        config
    }

    /// Whether the value function feeds anything: an advantage weight or the representation.
    fn needs_value(&self) -> bool {
        self.low_temperature != 0.0 || self.high_temperature != 0.0 || self.value.goal_rep.is_some()
    }
}

inventory::submit! {
    NamedConfig { name: "hiql", summary: "HIQL with its 10-dim goal representation, OGBench's settings", make: || Box::new(HiqlConfig::default()) }
}
inventory::submit! {
    NamedConfig { name: "hiql-paper", summary: "HIQL with the HIQL repository's AntMaze settings", make: || Box::new(HiqlConfig::paper()) }
}
inventory::submit! {
    NamedConfig {
        name: "hiql-norep",
        summary: "HIQL without the goal representation (subgoals are states), OGBench's settings",
        make: || Box::new(HiqlConfig::default().without_representation("hiql-norep")),
    }
}
inventory::submit! {
    NamedConfig {
        name: "hiql-norep-paper",
        summary: "HIQL without the goal representation, the HIQL repository's settings",
        make: || Box::new(HiqlConfig::paper().without_representation("hiql-norep-paper")),
    }
}
inventory::submit! {
    NamedConfig { name: "hgcbc", summary: "HIQL's hierarchy with advantage weighting off (hierarchical GCBC)", make: || Box::new(HiqlConfig::hgcbc()) }
}

#[typetag::serde(name = "hiql")]
impl AgentConfig for HiqlConfig {
    fn name(&self) -> &str {
        &self.name
    }

    fn sampler(&self) -> GoalSamplerConfig {
        self.sampler.clone()
    }

    fn apply_preset(&mut self, preset: &Preset) {
        let values = std::iter::once(&mut self.value.hidden).chain(self.value.goal_rep.as_mut().map(|rep| &mut rep.hidden));
        preset.set_sizes([&mut self.low_actor.hidden, &mut self.high_actor.hidden], values);
    }

    fn build(&self, ctx: &AgentContext) -> Result<Box<dyn Agent>, AgentError> {
        if self.sampler.subgoal_steps.is_none() {
            return Err(AgentError::Invalid("HIQL needs sampler.subgoal_steps (k)".into()));
        }
        let mut rng = rng_from_seed(ctx.seed);
        let value = if self.needs_value() { Some(GoalValue::new(&self.value, ctx.obs_dim, ctx.goal_dim, &mut rng)?) } else { None };
        let subgoal_dim = value.as_ref().and_then(GoalValue::goal_rep_dim).unwrap_or(ctx.obs_dim);
        let low_actor = GaussianPolicy::new(self.low_actor.clone(), ctx.obs_dim + subgoal_dim, ctx.action_dim, &mut rng)?;
        let high_actor = GaussianPolicy::new(self.high_actor.clone(), ctx.obs_dim + ctx.goal_dim, subgoal_dim, &mut rng)?;
        let agent = Hiql { config: self.clone(), value, low_actor, high_actor, optimizer: Adam::new(self.optimizer.clone(), Vec::new()) };
        let optimizer = Adam::new(self.optimizer.clone(), agent.trained_groups());
        Ok(Box::new(Hiql { optimizer, ..agent }))
    }

    fn clone_box(&self) -> Box<dyn AgentConfig> {
        Box::new(self.clone())
    }
}

/// A HIQL (or HGCBC) agent.
pub struct Hiql {
    config: HiqlConfig,
    /// `None` for HGCBC without a representation, where nothing reads it.
    value: Option<GoalValue>,
    low_actor: GaussianPolicy,
    high_actor: GaussianPolicy,
    optimizer: Adam,
}

/// Half-width of the square searched for a representation's subgoal, per subgoal step. The
/// oracle walks the medium maze at 0.056 m per step (29 m in 518 steps,
/// `docs/results/oracle.md`), so the state `k` steps ahead is about `0.06 k` metres away. A
/// trained HIQL's best match for its proposals still lay on the edge of a `0.1 k` square now and
/// then (antmaze-medium, k = 25), so the search reaches further.
const SUBGOAL_SEARCH_METRES_PER_STEP: f32 = 0.16;

/// Points per side of each of the two search grids of [`decode_subgoal`]: the decoded point is
/// within `half_width / 16` of the best on a fine grid (0.25 m for k = 25).
const SUBGOAL_SEARCH_GRID: usize = 9;

/// Where a representation subgoal lies, for drawing: the state `s` moved in xy to the point whose
/// `phi(s, .)` is nearest (largest dot product) to each row's `z`, searched over a square of
/// `half_width` metres around `s` and then over a finer square around the best point. `z` is
/// what the high policy proposes, a direction in representation space, not a state; this
/// decodes it to the place the low policy is being sent to.
pub fn decode_subgoal(value: &GoalValue, observations: &[f32], z: &Tensor, half_width: f32) -> Result<Vec<Vec<f32>>, AgentError> {
    let rows = z.dim(0)?;
    let width = observations.len().checked_div(rows).unwrap_or(0);
    if width < 2 || width * rows != observations.len() {
        return Err(AgentError::Invalid(format!("cannot split {} values into {rows} observations with an xy", observations.len())));
    }
    let z = z.to_vec2::<f32>()?;
    let n = SUBGOAL_SEARCH_GRID;
    let mut centres = vec![[0.0f32; 2]; rows];
    let mut spacing = 2.0 * half_width / (n - 1) as f32;
    for _pass in 0..2 {
        let offsets = |c: [f32; 2]| {
            (0..n * n).map(move |j| {
                let (i, k) = ((j / n) as f32 - (n / 2) as f32, (j % n) as f32 - (n / 2) as f32);
                [c[0] + i * spacing, c[1] + k * spacing]
            })
        };
        let mut states = Vec::with_capacity(rows * n * n * width);
        let mut candidates = Vec::with_capacity(states.capacity());
        for (row, centre) in observations.chunks(width).zip(&centres) {
            for [dx, dy] in offsets(*centre) {
                states.extend_from_slice(row);
                candidates.extend_from_slice(row);
                let last = candidates.len() - width;
                candidates[last] += dx;
                candidates[last + 1] += dy;
            }
        }
        let reps = value.goal_rep_detached(&rows_tensor(&states, rows * n * n)?, &rows_tensor(&candidates, rows * n * n)?)?.to_vec2::<f32>()?;
        for (r, centre) in centres.iter_mut().enumerate() {
            let score = |j: usize| reps[r * n * n + j].iter().zip(&z[r]).map(|(a, b)| a * b).sum::<f32>();
            let best = (0..n * n).max_by(|&a, &b| score(a).total_cmp(&score(b))).expect("grid is not empty");
            *centre = offsets(*centre).nth(best).expect("best is on the grid");
        }
        spacing /= (n - 1) as f32 / 2.0;
    }
    Ok(observations
        .chunks(width)
        .zip(centres)
        .map(|(row, [dx, dy])| {
            let mut goal = row.to_vec();
            goal[0] += dx;
            goal[1] += dy;
            goal
        })
        .collect())
}

/// What the high policy is trained to output for reaching `targets` from `obs`.
fn subgoal_targets(value: Option<&GoalValue>, obs: &Tensor, targets: &Tensor) -> Result<Tensor, AgentError> {
    match value {
        Some(v) if v.goal_rep_dim().is_some() => Ok(v.goal_rep_detached(obs, targets)?),
        _ => Ok((targets - obs)?),
    }
}

/// `mean V(to, g) - mean V(from, g)` outside the graph, or zeros without a value.
fn advantage(value: Option<&GoalValue>, from: &Tensor, to: &Tensor, goals: &Tensor) -> Result<Tensor, AgentError> {
    match value {
        Some(v) => Ok((v.mean_value_detached(to, goals)? - v.mean_value_detached(from, goals)?)?),
        None => Ok(Tensor::zeros(from.dim(0)?, candle_core::DType::F32, from.device())?),
    }
}

impl Hiql {
    fn trained_groups(&self) -> Vec<(String, Var)> {
        let mut groups = self.value.as_ref().map(|v| v.params("value")).unwrap_or_default();
        groups.extend(self.low_actor.params("low_actor"));
        groups.extend(self.high_actor.params("high_actor"));
        groups
    }

    /// Every parameter a checkpoint holds (the optimiser's state aside): networks and targets.
    fn checkpoint_groups(&self) -> Vec<(String, Var)> {
        let mut groups = self.trained_groups();
        groups.extend(self.value.iter().flat_map(|v| v.target_params("value_target")));
        groups
    }

    /// The value's loss (HIQL's action-free double-V IQL, through the representation), or
    /// `None` for HGCBC, which has no value.
    fn value_loss(&self, t: &BatchTensors) -> Result<Option<(Tensor, Metrics)>, AgentError> {
        let Some(v) = &self.value else { return Ok(None) };
        let loss = ivl_value_loss(v, &t.ivl(), self.config.sampler.discount, self.config.expectile)?;
        let metrics = vec![
            ("value/loss".into(), scalar_mean(&loss.loss)?),
            ("value/mean".into(), loss.value_mean),
            ("value/advantage".into(), loss.advantage_mean),
        ];
        Ok(Some((loss.loss, metrics)))
    }

    /// The low policy's AWR loss: toward `s_{t+k}`, weighted by the one-step advantage for
    /// that subgoal.
    fn low_actor_loss(&self, t: &BatchTensors, h: &HierarchyTensors) -> Result<(Tensor, Metrics), AgentError> {
        let (obs, next_obs, goals) = (&t.observations, &t.next_observations, &h.low_actor_goals);
        let adv = advantage(self.value.as_ref(), obs, next_obs, goals)?;
        let input = Tensor::cat(&[obs, &self.low_goal_input(obs, goals)?], 1)?;
        let log_prob = self.low_actor.log_prob(&input, &t.actions)?;
        let (loss, weights) = awr_loss(&log_prob, &adv, self.config.low_temperature)?;
        let metrics = vec![
            ("low_actor/loss".into(), scalar_mean(&loss)?),
            ("low_actor/advantage".into(), scalar_mean(&adv)?),
            ("low_actor/awr_weight".into(), scalar_mean(&weights)?),
            ("low_actor/bc_log_prob".into(), scalar_mean(&log_prob)?),
            ("low_actor/std".into(), self.low_actor.mean_std()?),
        ];
        Ok((loss, metrics))
    }

    /// The high policy's AWR loss: the subgoal k steps ahead (its representation, or the state
    /// offset), weighted by how much nearer it brings the goal.
    fn high_actor_loss(&self, t: &BatchTensors, h: &HierarchyTensors) -> Result<(Tensor, Metrics), AgentError> {
        let (obs, targets, goals) = (&t.observations, &h.high_actor_targets, &h.high_actor_goals);
        let value = self.value.as_ref();
        let adv = advantage(value, obs, targets, goals)?;
        let input = Tensor::cat(&[obs, goals], 1)?;
        let log_prob = self.high_actor.log_prob(&input, &subgoal_targets(value, obs, targets)?)?;
        let (loss, weights) = awr_loss(&log_prob, &adv, self.config.high_temperature)?;
        let metrics = vec![
            ("high_actor/loss".into(), scalar_mean(&loss)?),
            ("high_actor/advantage".into(), scalar_mean(&adv)?),
            ("high_actor/awr_weight".into(), scalar_mean(&weights)?),
            ("high_actor/bc_log_prob".into(), scalar_mean(&log_prob)?),
            ("high_actor/std".into(), self.high_actor.mean_std()?),
        ];
        Ok((loss, metrics))
    }

    /// The three losses summed, and their metrics.
    fn loss(&self, batch: &GoalBatch) -> Result<(Tensor, Metrics), AgentError> {
        let t = BatchTensors::new(batch)?;
        let Some(h) = &t.hierarchy else {
            return Err(AgentError::Invalid("HIQL's batches need subgoals (sampler.subgoal_steps)".into()));
        };
        let value = self.value_loss(&t)?;
        let (low_loss, low_metrics) = self.low_actor_loss(&t, h)?;
        let (high_loss, high_metrics) = self.high_actor_loss(&t, h)?;
        let mut metrics = Metrics::new();
        let actors = (low_loss + high_loss)?;
        let total = match value {
            Some((value_loss, value_metrics)) => {
                metrics.extend(value_metrics);
                (value_loss + actors)?
            }
            None => actors,
        };
        metrics.extend(low_metrics);
        metrics.extend(high_metrics);
        Ok((total, metrics))
    }

    /// The low policy's goal input for subgoal states: `phi(s, subgoal)` or the raw state.
    fn low_goal_input(&self, obs: &Tensor, subgoals: &Tensor) -> Result<Tensor, AgentError> {
        match &self.value {
            Some(v) => Ok(v.goal_rep_detached(obs, subgoals)?),
            None => Ok(subgoals.clone()),
        }
    }

    /// The high policy's output at `temperature`, unclipped: a representation (not yet
    /// renormalised) or a state offset.
    fn propose(&self, obs: &Tensor, goals: &Tensor, temperature: f64, rng: &mut WaymarkRng) -> Result<Tensor, AgentError> {
        let rows = obs.dim(0)?;
        let z = self.high_actor.sample(&Tensor::cat(&[obs, goals], 1)?, temperature, rng)?;
        rows_tensor(&z.concat(), rows)
    }
}

impl Agent for Hiql {
    fn update(&mut self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        let (loss, mut metrics) = self.loss(batch)?;
        if let Some(v) = &self.value {
            // The HIQL repository averages the target toward the pre-update parameters.
            v.update_targets(self.config.target_update_rate)?;
        }
        metrics.extend(gradient_step(&mut self.optimizer, &loss)?);
        Ok(metrics)
    }

    fn validate(&self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        Ok(self.loss(batch)?.1)
    }

    fn act(&self, observations: Rows, goals: Rows, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, AgentError> {
        observations.check_pairs(&goals)?;
        let obs = observations.tensor()?;
        let goals = goals.tensor()?;
        let z = self.propose(&obs, &goals, temperature, rng)?;
        let goal_input = match self.value.as_ref().and_then(GoalValue::goal_rep_dim) {
            Some(_) => length_normalize(&z)?,
            None => self.low_goal_input(&obs, &(&obs + &z)?)?,
        };
        Ok(self.low_actor.act(&Tensor::cat(&[&obs, &goal_input], 1)?, temperature, rng)?)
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

impl RecordingHooks for Hiql {
    fn values(&self, observations: Rows, goals: Rows) -> Result<Option<Vec<f32>>, AgentError> {
        let Some(v) = &self.value else {
            return Ok(None);
        };
        observations.check_pairs(&goals)?;
        Ok(Some(v.mean_value_detached(&observations.tensor()?, &goals.tensor()?)?.to_vec1::<f32>()?))
    }

    /// The subgoal state each row heads for; `slots` do not matter (HIQL keeps no episode
    /// state).
    fn subgoals(&self, _slots: &[usize], observations: Rows, goals: Rows) -> Result<Option<Vec<Vec<f32>>>, AgentError> {
        observations.check_pairs(&goals)?;
        let obs = observations.tensor()?;
        let z = self.propose(&obs, &goals.tensor()?, 0.0, &mut rng_from_seed(0))?;
        match &self.value {
            Some(v) if v.goal_rep_dim().is_some() => {
                let steps = self.config.sampler.subgoal_steps.unwrap_or(1) as f32;
                Ok(Some(decode_subgoal(v, observations.values(), &length_normalize(&z)?, steps * SUBGOAL_SEARCH_METRES_PER_STEP)?))
            }
            _ => Ok(Some((&obs + &z)?.to_vec2::<f32>()?)),
        }
    }
}
