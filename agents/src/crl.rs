//! CRL, contrastive RL (Eysenbach et al., 2022) as OGBench's `impls/agents/crl.py` writes it: a
//! critic `Q(s, a, g) = phi(s, a) . psi(g) / sqrt(d)` with two members, fitted by binary NCE (each
//! batch row's own future state is its positive, the other rows' goals its negatives), so `Q`
//! learns the log-ratio of reaching `g` after `(s, a)` to reaching it at random; and a DDPG+BC
//! actor on `min_i Q_i`. No target networks, no reward: the contrastive loss needs neither.
//!
//! Defaults are OGBench's `crl` config with its antmaze-navigate command (`--agent.alpha=0.1`):
//! every network 512 x 3 (GELU + LayerNorm for the critic's), latent 512, the actor's std fixed
//! at 1, value goals a geometric future state of the trajectory, actor goals a uniform one.
//! OGBench's AWR variant (`actor_loss='awr'`, with a second contrastive `V`) is not here.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor, Var};
use serde::{Deserialize, Serialize};
use waymark_base::rng::{WaymarkRng, rng_from_seed};
use waymark_learn::agent::{
    BatchTensors, NamedConfig, checkpoint_tensors, concat_rows, ddpg_bc_actor_loss, gradient_step, load_checkpoint, scalar_mean,
};
use waymark_learn::nn::goal_value::{mean_of, min_of};
use waymark_learn::nn::losses::softplus;
use waymark_learn::nn::{Activation, Adam, AdamConfig, GaussianPolicy, GaussianPolicyConfig, Mlp, MlpSpec};
use waymark_learn::{Agent, AgentConfig, AgentContext, AgentError, GoalBatch, GoalSamplerConfig, Metrics, Preset, Rows};

/// CRL's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CrlConfig {
    /// Hidden widths of each of `phi(s, a)` and `psi(g)` (GELU + LayerNorm; OGBench: 512 x 3).
    pub critic_hidden: Vec<usize>,
    /// Width `d` of the representations `phi` and `psi` (512).
    pub latent_dim: usize,
    /// Critic ensemble members (2; the actor maximises their minimum).
    pub critic_members: usize,
    /// The actor `pi(a | s, g)` (OGBench: GELU 512 x 3, `const_std`).
    pub actor: GaussianPolicyConfig,
    /// One Adam over all parameters (lr 3e-4).
    pub optimizer: AdamConfig,
    /// Goal sampling: value goals (the critic's positives) a geometric future state, actor goals
    /// a uniform future state; no current or random goals (OGBench's `crl` config). Its
    /// `discount` sets the geometric horizon.
    pub sampler: GoalSamplerConfig,
    /// Weight of the behaviour-cloning term of the DDPG+BC actor loss (0.1).
    pub alpha: f64,
}

impl Default for CrlConfig {
    fn default() -> CrlConfig {
        CrlConfig {
            critic_hidden: vec![512, 512, 512],
            latent_dim: 512,
            critic_members: 2,
            actor: GaussianPolicyConfig::ogbench(vec![512, 512, 512]),
            optimizer: AdamConfig::default(),
            sampler: GoalSamplerConfig {
                value_p_curgoal: 0.0,
                value_p_trajgoal: 1.0,
                value_p_randomgoal: 0.0,
                gc_negative: false,
                ..GoalSamplerConfig::default()
            },
            alpha: 0.1,
        }
    }
}

inventory::submit! {
    NamedConfig {
        name: "crl",
        summary: "OGBench's contrastive RL: bilinear critic phi(s, a) . psi(g) fitted by binary NCE, DDPG+BC actor",
        make: || Box::new(CrlConfig::default()),
    }
}

#[typetag::serde(name = "crl")]
impl AgentConfig for CrlConfig {
    fn name(&self) -> &str {
        "crl"
    }

    fn sampler(&self) -> GoalSamplerConfig {
        self.sampler.clone()
    }

    fn apply_preset(&mut self, preset: &Preset) {
        preset.set_sizes([&mut self.actor.hidden], [&mut self.critic_hidden]);
    }

    fn build(&self, ctx: &AgentContext) -> Result<Box<dyn Agent>, AgentError> {
        let mut rng = rng_from_seed(ctx.seed);
        let spec = |input: usize| MlpSpec {
            input,
            hidden: self.critic_hidden.clone(),
            output: self.latent_dim,
            activation: Activation::Gelu,
            layer_norm: true,
            output_init_scale: 1.0,
        };
        let mut members = |input: usize| (0..self.critic_members).map(|_| Mlp::new(spec(input), &mut rng)).collect::<Result<Vec<_>, _>>();
        let phi = members(ctx.obs_dim + ctx.action_dim)?;
        let psi = members(ctx.goal_dim)?;
        let actor = GaussianPolicy::new(self.actor.clone(), ctx.obs_dim + ctx.goal_dim, ctx.action_dim, &mut rng)?;
        let critic = BilinearCritic { phi, psi };
        let mut params = critic.params();
        params.extend(actor.params("actor"));
        let optimizer = Adam::new(self.optimizer.clone(), params);
        Ok(Box::new(Crl { config: self.clone(), critic, actor, optimizer }))
    }

    fn clone_box(&self) -> Box<dyn AgentConfig> {
        Box::new(self.clone())
    }
}

/// `Q_i(s, a, g) = phi_i(s, a) . psi_i(g) / sqrt(d)` for each member `i` (OGBench's
/// `GCBilinearValue`).
struct BilinearCritic {
    phi: Vec<Mlp>,
    psi: Vec<Mlp>,
}

impl BilinearCritic {
    fn params(&self) -> Vec<(String, Var)> {
        let named =
            |part: &str, nets: &[Mlp]| nets.iter().enumerate().map(|(i, m)| (format!("critic.{part}.{i}"), m.params().clone())).collect::<Vec<_>>();
        let mut groups = named("phi", &self.phi);
        groups.extend(named("psi", &self.psi));
        groups
    }
}

/// A CRL agent.
pub struct Crl {
    config: CrlConfig,
    critic: BilinearCritic,
    actor: GaussianPolicy,
    optimizer: Adam,
}

/// `phi psi^T / sqrt(d)`: row `i`, column `j` scores goal `j` for state-action `i`, `(batch, batch)`.
pub fn bilinear_logits(phi: &Tensor, psi: &Tensor) -> Result<Tensor, AgentError> {
    let d = phi.dim(1)? as f64;
    Ok((phi.matmul(&psi.t()?)? / d.sqrt())?)
}

/// Binary NCE over one member's logits: sigmoid cross-entropy with the identity as labels (each
/// row's own goal is its positive), averaged over all `batch^2` entries, as optax's
/// `sigmoid_binary_cross_entropy`: `max(x, 0) - x z + ln(1 + exp(-|x|))`.
pub fn contrastive_loss(logits: &Tensor) -> Result<Tensor, AgentError> {
    let n = logits.dim(0)?;
    let labels = Tensor::eye(n, DType::F32, &Device::Cpu)?;
    Ok((softplus(logits)? - (logits * labels)?)?.mean_all()?)
}

impl Crl {
    /// Every parameter a checkpoint holds (the optimiser's state aside).
    fn checkpoint_groups(&self) -> Vec<(String, Var)> {
        let mut groups = self.critic.params();
        groups.extend(self.actor.params("actor"));
        groups
    }

    /// The critic's binary NCE, summed over members as one mean over `(batch, batch, member)`,
    /// with OGBench's statistics of the mean logits.
    fn critic_loss(&self, t: &BatchTensors) -> Result<(Tensor, Metrics), AgentError> {
        let state_action = Tensor::cat(&[&t.observations, &t.actions], 1)?;
        let logits = self
            .critic
            .phi
            .iter()
            .zip(&self.critic.psi)
            .map(|(phi, psi)| bilinear_logits(&phi.forward(&state_action)?, &psi.forward(&t.value_goals)?))
            .collect::<Result<Vec<_>, _>>()?;
        let losses = logits.iter().map(contrastive_loss).collect::<Result<Vec<_>, _>>()?;
        let loss = mean_of(&losses)?;
        let mean_logits = mean_of(&logits)?.detach();
        let n = mean_logits.dim(0)?;
        let diagonal = mean_logits.to_vec2::<f32>()?;
        let positive: f64 = (0..n).map(|i| diagonal[i][i] as f64).sum::<f64>() / n as f64;
        let total: f64 = diagonal.iter().flatten().map(|&x| x as f64).sum();
        let negative = (total - positive * n as f64) / (n * n - n).max(1) as f64;
        let correct = diagonal.iter().enumerate().filter(|(i, row)| argmax(row) == *i).count();
        let binary_correct =
            diagonal.iter().enumerate().map(|(i, row)| row.iter().enumerate().filter(|&(j, &x)| (x > 0.0) == (i == j)).count()).sum::<usize>();
        let metrics = vec![
            ("critic/loss".to_string(), scalar_mean(&loss)?),
            ("critic/logits_pos".to_string(), positive),
            ("critic/logits_neg".to_string(), negative),
            ("critic/categorical_accuracy".to_string(), correct as f64 / n as f64),
            ("critic/binary_accuracy".to_string(), binary_correct as f64 / (n * n) as f64),
        ];
        Ok((loss, metrics))
    }

    /// DDPG+BC on `min_i Q_i(s, pi(s, g), g)` (gradient into the actor only).
    fn actor_loss(&self, t: &BatchTensors) -> Result<(Tensor, Metrics), AgentError> {
        let actor_input = Tensor::cat(&[&t.observations, &t.actor_goals], 1)?;
        let d = self.config.latent_dim as f64;
        ddpg_bc_actor_loss(&self.actor, &actor_input, &t.actions, self.config.alpha, |action| {
            let state_action = Tensor::cat(&[&t.observations, action], 1)?;
            let q = self
                .critic
                .phi
                .iter()
                .zip(&self.critic.psi)
                .map(|(phi, psi)| Ok(((phi.forward_frozen(&state_action)? * psi.forward_detached(&t.actor_goals)?)?.sum(1)? / d.sqrt())?))
                .collect::<Result<Vec<_>, AgentError>>()?;
            Ok(min_of(&q)?)
        })
    }

    /// Both losses summed, and their metrics.
    fn loss(&self, batch: &GoalBatch) -> Result<(Tensor, Metrics), AgentError> {
        let t = BatchTensors::new(batch)?;
        let (critic_loss, mut metrics) = self.critic_loss(&t)?;
        let (actor_loss, actor_metrics) = self.actor_loss(&t)?;
        metrics.extend(actor_metrics);
        Ok(((critic_loss + actor_loss)?, metrics))
    }
}

/// The index of the largest value (the first of equals, as numpy's `argmax`).
fn argmax(row: &[f32]) -> usize {
    row.iter().enumerate().fold(0, |best, (j, &x)| if x > row[best] { j } else { best })
}

impl Agent for Crl {
    fn update(&mut self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        let (loss, mut metrics) = self.loss(batch)?;
        metrics.extend(gradient_step(&mut self.optimizer, &loss)?);
        Ok(metrics)
    }

    fn validate(&self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        Ok(self.loss(batch)?.1)
    }

    fn act(&self, observations: Rows, goals: Rows, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, AgentError> {
        Ok(self.actor.act(&concat_rows(observations, goals)?, temperature, rng)?)
    }

    fn state(&self) -> Result<Vec<(String, Tensor)>, AgentError> {
        checkpoint_tensors(&self.checkpoint_groups(), &self.optimizer)
    }

    fn load_state(&mut self, tensors: &HashMap<String, Tensor>) -> Result<(), AgentError> {
        load_checkpoint(&self.checkpoint_groups(), &mut self.optimizer, tensors)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_learn::nn::tensor;

    #[test]
    fn contrastive_loss_matches_hand_computed_cross_entropy() {
        // phi = [[1, 0], [0, 2]], psi = [[2, 0], [0, 1]], d = 2: logits = [[2, 0], [0, 2]] / sqrt 2.
        let phi = Tensor::from_vec(vec![1f32, 0.0, 0.0, 2.0], (2, 2), &Device::Cpu).unwrap();
        let psi = Tensor::from_vec(vec![2f32, 0.0, 0.0, 1.0], (2, 2), &Device::Cpu).unwrap();
        let logits = bilinear_logits(&phi, &psi).unwrap();
        let x = 2.0 / 2f64.sqrt();
        assert_eq!(logits.to_vec2::<f32>().unwrap(), vec![vec![x as f32, 0.0], vec![0.0, x as f32]]);
        // Positives: -ln sigmoid(x); negatives at logit 0: ln 2.
        let expected = (2.0 * (1.0 + (-x).exp()).ln() + 2.0 * 2f64.ln()) / 4.0;
        let loss = contrastive_loss(&logits).unwrap().to_scalar::<f32>().unwrap() as f64;
        assert!((loss - expected).abs() < 1e-6, "{loss} vs {expected}");
        // A confident wrong score costs about its size: a negative at logit 20 adds 20 / 4.
        let wrong = tensor(vec![0.0, 20.0, 0.0, 0.0], 4).unwrap().reshape((2, 2)).unwrap();
        let loss = contrastive_loss(&wrong).unwrap().to_scalar::<f32>().unwrap() as f64;
        let expected = (2.0 * 2f64.ln() + 2f64.ln() + 20.0 + (1.0 + (-20f64).exp()).ln()) / 4.0;
        assert!((loss - expected).abs() < 1e-5, "{loss} vs {expected}");
    }

    #[test]
    fn argmax_takes_the_first_of_equals() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0]), 1);
        assert_eq!(argmax(&[-1.0]), 0);
    }
}
