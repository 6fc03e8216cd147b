//! QRL, quasimetric RL (Wang et al., 2023) as OGBench's `impls/agents/qrl.py` writes it: the
//! goal-conditioned distance `d(s, g)` is an interval quasimetric embedding (IQE) of a learned
//! representation `phi`, so it obeys the triangle inequality by construction and need not be
//! symmetric. QRL pushes `d` of random pairs up (a softplus-shaped reward for spreading states
//! apart) under the constraint that one transition costs at most one step,
//! `E[relu(d(s, s') - 1)^2] <= eps`, enforced by a learned Lagrange multiplier `lambda`. The actor
//! is DDPG+BC through a latent dynamics model `phi(s') ~ phi(s) + f(phi(s), a)`, so the critic is
//! `Q(s, a, g) = -d(phi(s) + f(phi(s), a), phi(g))`.
//!
//! Defaults are OGBench's `qrl` config with its antmaze-navigate command (`--agent.alpha=0.003`):
//! IQE with components of 8, latent 512, `phi`, the dynamics model and the actor 512 x 3 (GELU,
//! LayerNorm but in the actor), the actor's std fixed at 1, `eps` 0.05, value goals random dataset
//! states, actor goals a uniform future state. OGBench's giant-maze command also sets discount
//! 0.995, which QRL never reads (its goals are random or uniform), so ultra and extreme take no
//! per-maze table. OGBench's variants with an MRN distance or an AWR actor are not here.

use std::collections::HashMap;

use candle_core::{Device, Tensor, Var};
use serde::{Deserialize, Serialize};
use waymark_base::rng::{WaymarkRng, rng_from_seed};
use waymark_learn::agent::{
    BatchTensors, NamedConfig, checkpoint_tensors, concat_rows, ddpg_bc_actor_loss, gradient_step, load_checkpoint, scalar_mean,
};
use waymark_learn::nn::losses::softplus;
use waymark_learn::nn::{Activation, Adam, AdamConfig, GaussianPolicy, GaussianPolicyConfig, Mlp, MlpSpec};
use waymark_learn::{Agent, AgentConfig, AgentContext, AgentError, GoalBatch, GoalSamplerConfig, Metrics, Preset, RecordingHooks, Rows};

/// QRL's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QrlConfig {
    /// Hidden widths of the representation `phi` (GELU + LayerNorm; OGBench: 512 x 3).
    pub value_hidden: Vec<usize>,
    /// Width of `phi`'s output, the IQE latent (512).
    pub latent_dim: usize,
    /// Latent dimensions per IQE component: `d` is a mix of the mean and the max over
    /// `latent_dim / dim_per_component` components (OGBench's `GCIQEValue`: 8).
    pub dim_per_component: usize,
    /// Hidden widths of the latent dynamics model `f(phi(s), a)` (OGBench: the value's widths).
    pub dynamics_hidden: Vec<usize>,
    /// The actor `pi(a | s, g)` (OGBench: GELU 512 x 3, `const_std`).
    pub actor: GaussianPolicyConfig,
    /// One Adam over all parameters, `lambda` and IQE's mixing weight included (lr 3e-4).
    pub optimizer: AdamConfig,
    /// Goal sampling: value goals random dataset states (the pairs QRL spreads apart), actor
    /// goals a uniform future state of the trajectory (OGBench's `qrl` config).
    pub sampler: GoalSamplerConfig,
    /// Margin of the one-step constraint `E[relu(d(s, s') - 1)^2] <= eps` (0.05).
    pub eps: f64,
    /// Weight of the behaviour-cloning term of the DDPG+BC actor loss (0.003).
    pub alpha: f64,
}

impl Default for QrlConfig {
    fn default() -> QrlConfig {
        QrlConfig {
            value_hidden: vec![512, 512, 512],
            latent_dim: 512,
            dim_per_component: 8,
            dynamics_hidden: vec![512, 512, 512],
            actor: GaussianPolicyConfig::ogbench(vec![512, 512, 512]),
            optimizer: AdamConfig::default(),
            sampler: GoalSamplerConfig {
                value_p_curgoal: 0.0,
                value_p_trajgoal: 0.0,
                value_p_randomgoal: 1.0,
                gc_negative: false,
                ..GoalSamplerConfig::default()
            },
            eps: 0.05,
            alpha: 0.003,
        }
    }
}

inventory::submit! {
    NamedConfig {
        name: "qrl",
        summary: "OGBench's quasimetric RL: IQE distance d(s, g) spread over random pairs under a one-step constraint, DDPG+BC actor through a latent dynamics model",
        make: || Box::new(QrlConfig::default()),
    }
}

#[typetag::serde(name = "qrl")]
impl AgentConfig for QrlConfig {
    fn name(&self) -> &str {
        "qrl"
    }

    fn sampler(&self) -> GoalSamplerConfig {
        self.sampler.clone()
    }

    fn apply_preset(&mut self, preset: &Preset) {
        preset.set_sizes([&mut self.actor.hidden], [&mut self.value_hidden, &mut self.dynamics_hidden]);
    }

    fn build(&self, ctx: &AgentContext) -> Result<Box<dyn Agent>, AgentError> {
        if ctx.goal_dim != ctx.obs_dim {
            return Err(AgentError::Invalid(format!(
                "qrl embeds states and goals with one network, so goals must be full states ({} values), not {}",
                ctx.obs_dim, ctx.goal_dim
            )));
        }
        if !(1..=1 << 14).contains(&self.dim_per_component) || !self.latent_dim.is_multiple_of(self.dim_per_component) {
            return Err(AgentError::Invalid(format!(
                "latent_dim ({}) must be a multiple of dim_per_component ({}, at most 16384)",
                self.latent_dim, self.dim_per_component
            )));
        }
        let mut rng = rng_from_seed(ctx.seed);
        let spec = |input: usize, hidden: &[usize]| MlpSpec {
            input,
            hidden: hidden.to_vec(),
            output: self.latent_dim,
            activation: Activation::Gelu,
            layer_norm: true,
            output_init_scale: 1.0,
        };
        let phi = Mlp::new(spec(ctx.obs_dim, &self.value_hidden), &mut rng)?;
        let dynamics = Mlp::new(spec(self.latent_dim + ctx.action_dim, &self.dynamics_hidden), &mut rng)?;
        let actor = GaussianPolicy::new(self.actor.clone(), ctx.obs_dim + ctx.goal_dim, ctx.action_dim, &mut rng)?;
        // OGBench's `Param()` (IQE's mixing logit) and `LogParam()` (lambda) both start at 0.
        let scalar = || -> Result<Var, AgentError> { Ok(Var::zeros(1, candle_core::DType::F32, &Device::Cpu)?) };
        let distance = Iqe { phi, mix_logit: scalar()?, dim_per_component: self.dim_per_component };
        let log_lambda = scalar()?;
        let optimizer = Adam::new(self.optimizer.clone(), parameter_groups(&distance, &dynamics, &log_lambda, &actor));
        Ok(Box::new(Qrl { config: self.clone(), distance, dynamics, log_lambda, actor, optimizer }))
    }

    fn clone_box(&self) -> Box<dyn AgentConfig> {
        Box::new(self.clone())
    }
}

/// OGBench's `GCIQEValue`: `d(s, g) = iqe(phi(s), phi(g))`.
struct Iqe {
    phi: Mlp,
    /// IQE mixes each pair's components as `a * mean + (1 - a) * max` with `a = sigmoid(mix_logit)`.
    mix_logit: Var,
    dim_per_component: usize,
}

impl Iqe {
    /// The distance between latents, `(batch)`; `frozen` keeps the mixing weight out of the
    /// gradient (the actor's critic).
    fn between(&self, x: &Tensor, y: &Tensor, frozen: bool) -> Result<Tensor, AgentError> {
        let logit = if frozen { self.mix_logit.as_tensor().detach() } else { self.mix_logit.as_tensor().clone() };
        iqe_distance(x, y, &logit, self.dim_per_component)
    }
}

/// The interval quasimetric of latents `x`, `y` of shape `(batch, latent)`: each group of
/// `dim_per_component` coordinates is a set of intervals `[x_i, y_i]` (empty where
/// `x_i >= y_i`), a component is the length of their union, and the distance mixes the mean and
/// the max over components with weight `sigmoid(mix_logit)`. Differentiable in `x`, `y` and
/// `mix_logit`: a union's length is a signed sum of interval ends whose signs only the order of
/// the ends decides, as OGBench's sort-based form differentiates it.
pub fn iqe_distance(x: &Tensor, y: &Tensor, mix_logit: &Tensor, dim_per_component: usize) -> Result<Tensor, AgentError> {
    let (rows, latent) = x.dims2()?;
    let values = |t: &Tensor| -> Result<Vec<f32>, AgentError> { Ok(t.detach().flatten_all()?.to_vec1::<f32>()?) };
    let (x_coef, y_coef) = interval_union_coefficients(&values(x)?, &values(y)?, dim_per_component);
    let x_coef = Tensor::from_vec(x_coef, (rows, latent), &Device::Cpu)?;
    let y_coef = Tensor::from_vec(y_coef, (rows, latent), &Device::Cpu)?;
    let components = ((x * x_coef)? + (y * y_coef)?)?.reshape((rows, latent / dim_per_component, dim_per_component))?.sum(2)?;
    let mix = (mix_logit.neg()?.exp()? + 1.0)?.recip()?;
    let mean = components.mean(1)?.broadcast_mul(&mix)?;
    let max = components.max(1)?.broadcast_mul(&(mix.neg()? + 1.0)?)?;
    Ok((mean + max)?)
}

/// The signs with which each interval end enters the length of its component's union, for
/// latents laid out row after row: the start of each maximal covered segment gets -1 and its end
/// +1; every other end, and both ends of an empty interval, 0. Returns `(x signs, y signs)`.
///
/// The same signs as OGBench's form, which sorts a component's `2 * dim` ends (a stable
/// `argsort`, so among equal values x ends come before y ends) and marks where the count of open
/// intervals leaves and returns to 0: an interval starting exactly where the segment ends extends
/// it, and of equal segment ends the last interval's takes the sign. A sweep over the non-empty
/// intervals by start does it without sorting the ends (the agent's hot loop).
pub fn interval_union_coefficients(x: &[f32], y: &[f32], dim: usize) -> (Vec<f32>, Vec<f32>) {
    let (mut x_coef, mut y_coef) = (vec![0f32; x.len()], vec![0f32; y.len()]);
    let mut starts: Vec<u64> = Vec::with_capacity(dim);
    for offset in (0..x.len()).step_by(dim) {
        let (xs, ys) = (&x[offset..offset + dim], &y[offset..offset + dim]);
        // Each non-empty interval's sort key: its start's order-preserving bits above its index.
        starts.clear();
        starts.extend((0..dim).filter(|&i| xs[i] < ys[i]).map(|i| (ordered_bits(xs[i]) << 16) | i as u64));
        starts.sort_unstable();
        // The open segment: the interval whose end is its end, and that end.
        let mut segment: Option<(usize, f32)> = None;
        for key in &starts {
            let i = (key & 0xffff) as usize;
            match segment {
                Some((last, end)) if xs[i] <= end => {
                    if ys[i] > end || (ys[i] == end && i > last) {
                        segment = Some((i, ys[i]));
                    }
                }
                _ => {
                    if let Some((last, _)) = segment {
                        y_coef[offset + last] = 1.0;
                    }
                    x_coef[offset + i] = -1.0;
                    segment = Some((i, ys[i]));
                }
            }
        }
        if let Some((last, _)) = segment {
            y_coef[offset + last] = 1.0;
        }
    }
    (x_coef, y_coef)
}

/// `v`'s bits as an unsigned integer in the order of the floats (-0 equal to 0, as the float
/// comparison of `argsort` has it).
fn ordered_bits(v: f32) -> u64 {
    let bits = (v + 0.0).to_bits();
    u64::from(if bits >> 31 == 1 { !bits } else { bits | 0x8000_0000 })
}

/// A QRL agent.
pub struct Qrl {
    config: QrlConfig,
    distance: Iqe,
    /// `f(phi(s), a)`: the predicted change of the latent over one transition.
    dynamics: Mlp,
    /// `ln lambda`, the Lagrange multiplier of the one-step constraint.
    log_lambda: Var,
    actor: GaussianPolicy,
    optimizer: Adam,
}

/// Every parameter of QRL's networks by checkpoint name: what Adam updates and checkpoints hold.
fn parameter_groups(distance: &Iqe, dynamics: &Mlp, log_lambda: &Var, actor: &GaussianPolicy) -> Vec<(String, Var)> {
    let mut groups = vec![
        ("value.phi".to_string(), distance.phi.params().clone()),
        ("value.mix_logit".to_string(), distance.mix_logit.clone()),
        ("lambda.log".to_string(), log_lambda.clone()),
        ("dynamics".to_string(), dynamics.params().clone()),
    ];
    groups.extend(actor.params("actor"));
    groups
}

impl Qrl {
    fn checkpoint_groups(&self) -> Vec<(String, Var)> {
        parameter_groups(&self.distance, &self.dynamics, &self.log_lambda, &self.actor)
    }

    /// QRL's value loss and its dual: `100 softplus(5 - d(s, g) / 100)` over random pairs (spread
    /// them, with a reward that flattens past 500 steps) plus `lambda` times the one-step
    /// violation `relu(d(s, s') - 1)^2`; `lambda` itself descends `lambda (eps - violation)`, so it
    /// grows while the constraint is broken. Returns the loss and `phi(s)`, `phi(s')` for the
    /// dynamics and actor losses.
    fn value_loss(&self, t: &BatchTensors) -> Result<(Tensor, Metrics, Tensor, Tensor), AgentError> {
        let phi = &self.distance.phi;
        let (state, next) = (phi.forward(&t.observations)?, phi.forward(&t.next_observations)?);
        let d_neg = self.distance.between(&state, &phi.forward(&t.value_goals)?, false)?;
        let d_pos = self.distance.between(&state, &next, false)?;
        let lambda = self.log_lambda.as_tensor().exp()?;
        let spread_loss = (softplus(&((&d_neg / -100.0)? + 5.0)?)? * 100.0)?.mean_all()?;
        let violation = (d_pos.clone() - 1.0)?.relu()?.sqr()?.mean_all()?;
        let value_loss = (&spread_loss + violation.broadcast_mul(&lambda.detach())?.sum_all()?)?;
        let lambda_loss = lambda.broadcast_mul(&(violation.detach().neg()? + self.config.eps)?)?.sum_all()?;
        let stats = |d: &Tensor| -> Result<[f64; 3], AgentError> {
            let v = d.detach().to_vec1::<f32>()?;
            let mean = v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64;
            let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x as f64), hi.max(x as f64)));
            Ok([mean, lo, hi])
        };
        let ([neg_mean, neg_min, neg_max], [pos_mean, pos_min, pos_max]) = (stats(&d_neg)?, stats(&d_pos)?);
        let metrics = vec![
            ("value/loss".to_string(), scalar_mean(&value_loss)?),
            ("value/lambda_loss".to_string(), scalar_mean(&lambda_loss)?),
            ("value/spread_loss".to_string(), scalar_mean(&spread_loss)?),
            ("value/d_neg_mean".to_string(), neg_mean),
            ("value/d_neg_min".to_string(), neg_min),
            ("value/d_neg_max".to_string(), neg_max),
            ("value/step_violation".to_string(), scalar_mean(&violation)?),
            ("value/d_pos_mean".to_string(), pos_mean),
            ("value/d_pos_min".to_string(), pos_min),
            ("value/d_pos_max".to_string(), pos_max),
            ("value/lambda".to_string(), scalar_mean(&lambda)?),
        ];
        Ok(((value_loss + lambda_loss)?, metrics, state, next))
    }

    /// The latent dynamics model: `phi(s) + f(phi(s), a)` should sit at distance 0 from
    /// `phi(s')` both ways (`d` is not symmetric); the gradient reaches `phi` too.
    fn dynamics_loss(&self, t: &BatchTensors, state: &Tensor, next: &Tensor) -> Result<(Tensor, Metrics), AgentError> {
        let predicted = (state + self.dynamics.forward(&Tensor::cat(&[state, &t.actions], 1)?)?)?;
        let both_ways = (self.distance.between(next, &predicted, false)? + self.distance.between(&predicted, next, false)?)?;
        let loss = (both_ways.mean_all()? / 2.0)?;
        Ok((loss.clone(), vec![("dynamics/loss".to_string(), scalar_mean(&loss)?)]))
    }

    /// DDPG+BC on `Q(s, a, g) = -d(phi(s) + f(phi(s), a), phi(g))` (gradient into the actor
    /// only, through the action); `state` is the value loss's `phi(s)`, detached here.
    fn actor_loss(&self, t: &BatchTensors, state: &Tensor) -> Result<(Tensor, Metrics), AgentError> {
        let actor_input = Tensor::cat(&[&t.observations, &t.actor_goals], 1)?;
        let (state, goal) = (state.detach(), self.distance.phi.forward_detached(&t.actor_goals)?);
        ddpg_bc_actor_loss(&self.actor, &actor_input, &t.actions, self.config.alpha, |action| {
            let predicted = (&state + self.dynamics.forward_frozen(&Tensor::cat(&[&state, action], 1)?)?)?;
            Ok(self.distance.between(&predicted, &goal, true)?.neg()?)
        })
    }

    /// The three losses summed, and their metrics.
    fn loss(&self, batch: &GoalBatch) -> Result<(Tensor, Metrics), AgentError> {
        let t = BatchTensors::new(batch)?;
        let (value_loss, mut metrics, state, next) = self.value_loss(&t)?;
        let (dynamics_loss, dynamics_metrics) = self.dynamics_loss(&t, &state, &next)?;
        let (actor_loss, actor_metrics) = self.actor_loss(&t, &state)?;
        metrics.extend(dynamics_metrics);
        metrics.extend(actor_metrics);
        Ok(((value_loss + dynamics_loss + actor_loss)?, metrics))
    }
}

impl Agent for Qrl {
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

impl RecordingHooks for Qrl {
    /// `V(s, g) = -d(s, g)`, in steps.
    fn values(&self, observations: Rows, goals: Rows) -> Result<Option<Vec<f32>>, AgentError> {
        observations.check_pairs(&goals)?;
        let phi = &self.distance.phi;
        let d = self.distance.between(&phi.forward_detached(&observations.tensor()?)?, &phi.forward_detached(&goals.tensor()?)?, true)?;
        Ok(Some(d.neg()?.to_vec1::<f32>()?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_learn::nn::tensor;

    /// `iqe_distance` of one row with every weight on the max (`mix_logit` very negative).
    fn union_lengths(x: Vec<f32>, y: Vec<f32>, dim: usize) -> Vec<f32> {
        let n = x.len();
        let (xc, yc) = interval_union_coefficients(&x, &y, dim);
        (0..n / dim).map(|c| (c * dim..(c + 1) * dim).map(|i| xc[i] * x[i] + yc[i] * y[i]).sum()).collect()
    }

    #[test]
    fn a_component_is_the_length_of_its_intervals_union() {
        // [0, 2] and [1, 3] overlap: union 3. [0, 1] and [2, 4]: disjoint, 1 + 2.
        assert_eq!(union_lengths(vec![0.0, 1.0, 0.0, 2.0], vec![2.0, 3.0, 1.0, 4.0], 2), vec![3.0, 3.0]);
        // A nested interval adds nothing; an empty one (x >= y) counts 0 whatever its ends.
        assert_eq!(union_lengths(vec![0.0, 1.0, 5.0], vec![4.0, 2.0, -1.0], 3), vec![4.0]);
        // Reversed ends: the quasimetric is not symmetric.
        assert_eq!(union_lengths(vec![2.0, 3.0], vec![0.0, 1.0], 2), vec![0.0]);
        // Touching intervals [0, 1], [1, 2] cover 2; equal ends tie-break without a gap.
        assert_eq!(union_lengths(vec![0.0, 1.0], vec![1.0, 2.0], 2), vec![2.0]);
        // Negative ends sort below positive ones: [-3, -1] and [-2.5, 2] cover [-3, 2].
        assert_eq!(union_lengths(vec![-3.0, -2.5], vec![-1.0, 2.0], 2), vec![5.0]);
    }

    /// OGBench's `GCIQEValue` form, transliterated: sort a component's ends (stably), count the
    /// intervals open along them (`cumsum` of -1 at a non-empty interval's x end, +1 at its y
    /// end) and mark where the count leaves and returns to 0.
    fn argsort_form(x: &[f32], y: &[f32], dim: usize) -> (Vec<f32>, Vec<f32>) {
        let mut coef = vec![0f32; 2 * x.len()];
        for offset in (0..x.len()).step_by(dim) {
            let ends: Vec<f32> = x[offset..offset + dim].iter().chain(&y[offset..offset + dim]).copied().collect();
            let mut order: Vec<usize> = (0..2 * dim).collect();
            order.sort_by(|&a, &b| ends[a].partial_cmp(&ends[b]).unwrap());
            let (mut count, mut previous) = (0, 0.0);
            for i in order {
                let valid = x[offset + i % dim] < y[offset + i % dim];
                count += if !valid {
                    0
                } else if i < dim {
                    -1
                } else {
                    1
                };
                let f = if count < 0 { -1.0 } else { 0.0 };
                let slot = if i < dim { offset + i } else { x.len() + offset + i - dim };
                coef[slot] = f - previous;
                previous = f;
            }
        }
        let y_coef = coef.split_off(x.len());
        (coef, y_coef)
    }

    #[test]
    fn the_sweep_gives_the_signs_of_ogbenchs_sorted_form() {
        // Ends on a coarse grid, so equal ends (touching and nested intervals, shared ends) are common.
        let mut rng = rng_from_seed(3);
        let mut draw = || (0..64 * 8).map(|_| f32::from(rand::RngExt::random_range(&mut rng, -4i8..=4)) / 2.0).collect::<Vec<f32>>();
        for _ in 0..20 {
            let (x, y) = (draw(), draw());
            assert_eq!(interval_union_coefficients(&x, &y, 8), argsort_form(&x, &y, 8));
        }
    }

    #[test]
    fn sort_keys_order_as_the_floats() {
        let floats = [f32::NEG_INFINITY, -3.0, -1e-30, -0.0, 0.0, 1e-30, 2.0, f32::INFINITY];
        let keys: Vec<u64> = floats.iter().map(|&v| ordered_bits(v)).collect();
        assert!(keys.windows(2).all(|w| w[0] <= w[1]), "{keys:?}");
        assert_eq!(ordered_bits(-0.0), ordered_bits(0.0));
    }

    #[test]
    fn the_distance_mixes_mean_and_max_and_differentiates_through_the_ends() {
        // One row, two components of 2: unions 3 and 1.
        let x = Var::from_tensor(&tensor(vec![0.0, 1.0, 0.0, 5.0], (1, 4)).unwrap()).unwrap();
        let y = tensor(vec![2.0, 3.0, 1.0, 4.0], (1, 4)).unwrap();
        let half = tensor(vec![0.0], 1).unwrap();
        let d = iqe_distance(x.as_tensor(), &y, &half, 2).unwrap();
        // a = 0.5: 0.5 * mean(3, 1) + 0.5 * max(3, 1) = 2.5.
        assert!((d.to_vec1::<f32>().unwrap()[0] - 2.5).abs() < 1e-6);
        // d/dx: the first component's union starts at x_0 (sign -1), weight 0.5 / 2 + 0.5; the
        // second's at x_2 (weight 0.5 / 2); x_1 is inside and x_3 is an empty interval's end.
        let grad = d.sum_all().unwrap().backward().unwrap().get(x.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(grad, vec![-0.75, 0.0, -0.25, 0.0]);
    }

    #[test]
    fn goals_must_be_full_states_and_components_must_tile_the_latent() {
        let ctx = AgentContext { obs_dim: 4, goal_dim: 2, action_dim: 1, seed: 0, maze: None };
        let err = QrlConfig::default().build(&ctx).err().unwrap().to_string();
        assert!(err.contains("full states"), "{err}");
        let ctx = AgentContext { goal_dim: 4, ..ctx };
        for dim_per_component in [0, 3] {
            let config = QrlConfig { dim_per_component, ..QrlConfig::default() };
            let err = config.build(&ctx).err().unwrap().to_string();
            assert!(err.contains("multiple of dim_per_component"), "{err}");
        }
    }
}
