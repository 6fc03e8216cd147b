//! GCIVL, the action-free goal-conditioned IQL that the HIQL paper and QPHIL's table call
//! "GC-IQL" (reference §2.1: the HIQL repository's `IQL` run is its HIQL learner with
//! `use_waypoints = 0`; OGBench names the same algorithm GCIVL). A double `V(s, g)` learned
//! by expectile regression toward `r + gamma V_targ(s', g)` (no Q function, no actions in the
//! value), and a flat actor extracted by AWR with the advantage `V(s', g) - V(s, g)`.
//!
//! Named configurations, each named for its source:
//! - `gcivl`: OGBench's `impls/agents/gcivl.py` with its antmaze-navigate command (`alpha` 10):
//!   expectile 0.9, AWR temperature 10, value 512 x 3 GELU + LayerNorm, actor GELU 512 x 3 with
//!   the std fixed at 1, actor goals a uniform future state of the trajectory;
//! - `gcivl-paper`: the HIQL repository's AntMaze `IQL` command: expectile 0.9, AWR temperature
//!   3, the same value, actor ReLU 256 x 2 with a learned log-std, actor goals a uniform future
//!   state (w.p. 0.7) or a random dataset state (w.p. 0.3).

use std::collections::HashMap;

use candle_core::Tensor;
use serde::{Deserialize, Serialize};
use waymark_base::rng::{WaymarkRng, rng_from_seed};
use waymark_learn::agent::{BatchTensors, NamedConfig, checkpoint_tensors, gradient_step, load_checkpoint};
use waymark_learn::ivl::{IvlInputs, IvlLearner, IvlSettings};
use waymark_learn::nn::{Adam, AdamConfig, GaussianPolicyConfig, GoalValueConfig};
use waymark_learn::{Agent, AgentConfig, AgentContext, AgentError, GoalBatch, GoalSamplerConfig, Metrics, Preset, RecordingHooks, Rows};

/// GCIVL's settings; defaults are OGBench's (`gcivl`), [`GcivlConfig::paper`] the HIQL
/// repository's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GcivlConfig {
    /// The name runs and tables show (`gcivl`, `gcivl-paper`).
    #[serde(default = "gcivl_name")]
    pub name: String,
    /// `V(s, g)`: 512 x 3, two members, the goal read raw.
    pub value: GoalValueConfig,
    /// The actor `pi(a | s, g)` (OGBench: GELU 512 x 3, std 1; HIQL repository: ReLU 256 x 2,
    /// learned log-std).
    pub actor: GaussianPolicyConfig,
    /// One Adam over all parameters (lr 3e-4).
    pub optimizer: AdamConfig,
    /// Goal sampling; its `discount` is also the value's discount.
    pub sampler: GoalSamplerConfig,
    /// Expectile of the value regression (0.9 in both sources).
    pub expectile: f64,
    /// AWR inverse temperature `beta` of the actor (OGBench's `alpha` 10; HIQL's `IQL` run: 3).
    pub temperature: f64,
    /// Polyak rate of the target value (0.005).
    pub target_update_rate: f64,
}

impl Default for GcivlConfig {
    fn default() -> GcivlConfig {
        GcivlConfig {
            name: gcivl_name(),
            value: GoalValueConfig::default(),
            actor: GaussianPolicyConfig::ogbench(vec![512, 512, 512]),
            optimizer: AdamConfig::default(),
            sampler: GoalSamplerConfig::default(),
            expectile: 0.9,
            temperature: 10.0,
            target_update_rate: 0.005,
        }
    }
}

impl GcivlConfig {
    /// The HIQL repository's AntMaze `IQL` command.
    pub fn paper() -> GcivlConfig {
        GcivlConfig {
            name: "gcivl-paper".into(),
            actor: GaussianPolicyConfig::default(),
            sampler: GoalSamplerConfig { actor_p_trajgoal: 0.7, actor_p_randomgoal: 0.3, ..GoalSamplerConfig::default() },
            temperature: 3.0,
            ..GcivlConfig::default()
        }
    }
}

/// The name of a config written before configs had one.
fn gcivl_name() -> String {
    "gcivl".into()
}

inventory::submit! {
    NamedConfig {
        name: "gcivl",
        summary: "action-free goal-conditioned IQL with an AWR actor, OGBench's GCIVL settings",
        make: || Box::new(GcivlConfig::default()),
    }
}

inventory::submit! {
    NamedConfig {
        name: "gcivl-paper",
        summary: "GC-IQL as the HIQL paper and QPHIL's table run it (the HIQL repository's IQL command)",
        make: || Box::new(GcivlConfig::paper()),
    }
}

#[typetag::serde(name = "gcivl")]
impl AgentConfig for GcivlConfig {
    fn name(&self) -> &str {
        &self.name
    }

    fn sampler(&self) -> GoalSamplerConfig {
        self.sampler.clone()
    }

    fn apply_preset(&mut self, preset: &Preset) {
        preset.set_sizes([&mut self.actor.hidden], [&mut self.value.hidden]);
    }

    fn build(&self, ctx: &AgentContext) -> Result<Box<dyn Agent>, AgentError> {
        let mut rng = rng_from_seed(ctx.seed);
        let learner = IvlLearner::new(&self.value, &self.actor, (ctx.obs_dim, ctx.goal_dim, ctx.action_dim), "", &mut rng)?;
        let optimizer = Adam::new(self.optimizer.clone(), learner.params());
        Ok(Box::new(Gcivl { config: self.clone(), learner, optimizer }))
    }

    fn clone_box(&self) -> Box<dyn AgentConfig> {
        Box::new(self.clone())
    }
}

/// A GCIVL agent.
pub struct Gcivl {
    config: GcivlConfig,
    learner: IvlLearner,
    optimizer: Adam,
}

impl GcivlConfig {
    /// The learner's loss settings; the value's discount is the sampler's.
    pub fn settings(&self) -> IvlSettings {
        IvlSettings { discount: self.sampler.discount, expectile: self.expectile, temperature: self.temperature }
    }
}

impl Gcivl {
    fn loss(&self, batch: &GoalBatch) -> Result<(Tensor, Metrics), AgentError> {
        let t = BatchTensors::new(batch)?;
        let inputs = IvlInputs { value: t.ivl(), actions: &t.actions, actor_goals: &t.actor_goals };
        self.learner.loss(&inputs, self.config.settings())
    }
}

impl Agent for Gcivl {
    fn update(&mut self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        let (loss, mut metrics) = self.loss(batch)?;
        // The HIQL repository averages the target toward the pre-update parameters.
        self.learner.value.update_targets(self.config.target_update_rate)?;
        metrics.extend(gradient_step(&mut self.optimizer, &loss)?);
        Ok(metrics)
    }

    fn validate(&self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        Ok(self.loss(batch)?.1)
    }

    fn act(&self, observations: Rows, goals: Rows, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, AgentError> {
        self.learner.act(observations, goals, temperature, rng)
    }

    fn recording(&self) -> Option<&dyn RecordingHooks> {
        Some(self)
    }

    fn state(&self) -> Result<Vec<(String, Tensor)>, AgentError> {
        checkpoint_tensors(&self.learner.checkpoint_groups(), &self.optimizer)
    }

    fn load_state(&mut self, tensors: &HashMap<String, Tensor>) -> Result<(), AgentError> {
        load_checkpoint(&self.learner.checkpoint_groups(), &mut self.optimizer, tensors)
    }
}

impl RecordingHooks for Gcivl {
    fn values(&self, observations: Rows, goals: Rows) -> Result<Option<Vec<f32>>, AgentError> {
        Ok(Some(self.learner.values(observations, goals)?))
    }
}
