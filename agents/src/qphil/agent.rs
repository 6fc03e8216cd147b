//! The QPHIL agent: tokenizer, planner and the two low-level policies composed behind the
//! [`Agent`] interface (paper §3, Algorithm 1).
//!
//! Training runs in two phases. [`Agent::prepare`] fits what needs whole trajectories: the
//! tokenizer (`tokenizer.epochs` passes), the cleaned (and, with `stitching`, augmented) token
//! sequences, and the planner on them. The batch updates then train `pi_landmark` and
//! `pi_goal` together, one gradient step per batch:
//! - `pi_goal` is GCIVL on the batch's raw goals (the paper's GC-IQL, eq. `pigoal`);
//! - `pi_landmark` is the same learner on landmark-relabelled transitions: each row's target
//!   is the next different landmark of its trajectory w.p. `p_next_landmark` (0.8), else its
//!   own landmark; reward `0` when the row's state is in the target landmark, `-1` otherwise.
//!   With `landmarks_ahead = k > 1` (an ablation, not the paper's) the target is one of the
//!   next `k` landmarks, uniformly, so pi_landmark also learns to head for a plan that skips.
//!
//! How a landmark conditions `pi_landmark` and its value: by its decoded position, the world xy
//! the tokenizer's decoder gives its code. It names the landmark uniquely, means the same to
//! every network, and is what the recordings draw. (The codebook vector would do as well for
//! the networks; the paper does not say which it used.)
//!
//! Plans are sampled at the planner's temperature (0.9) whatever the action temperature, as in
//! the paper; the evaluation's temperature 0 applies to the low-level policies.

use std::collections::{BTreeMap, HashMap, HashSet};

use candle_core::{Tensor, Var};
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use waymark_base::rng::{WaymarkRng, rng_from_seed};
use waymark_datasets::Dataset;

use super::inference::{Control, InferenceConfig, PlanEvent, PlanFollower, best_plan, seen_step_plans};
use super::planner::{Planner, PlannerConfig};
use super::sequences::{Token, clean, stitch};
use super::tokenizer::{Tokenizer, TokenizerConfig, TripletBatch, TripletSampler, token_consistency};
use waymark_learn::agent::{AgentEvent, BatchTensors, LandmarkMap, NamedConfig, checkpoint_tensors, gradient_step, load_checkpoint, xy_of};
use waymark_learn::ivl::{IvlInputs, IvlLearner, IvlSettings};
use waymark_learn::nn::checkpoint::{counter_from, counter_tensor};
use waymark_learn::nn::goal_value::IvlBatch;
use waymark_learn::nn::{Adam, AdamConfig, GaussianPolicyConfig, GoalValueConfig, tensor};
use waymark_learn::{Agent, AgentConfig, AgentContext, AgentError, GoalBatch, GoalSamplerConfig, Metrics, Preset, RecordingHooks, Rows};

/// `pi_landmark` and its value (paper's "Low subgoal policy" table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LandmarkPolicyConfig {
    /// `V(s, landmark)`: 512 x 3, GELU + LayerNorm, two members.
    pub value: GoalValueConfig,
    /// The policy: ReLU 256 x 2, mean-head init scale 0.01, log-std in [-5, 2].
    pub actor: GaussianPolicyConfig,
    /// Expectile tau (0.9).
    pub expectile: f64,
    /// AWR inverse temperature beta (3).
    pub temperature: f64,
    /// Discount gamma (0.995).
    pub discount: f64,
    /// Probability that a row's target is the next landmark rather than its own (0.8).
    pub p_next_landmark: f64,
    /// How many landmarks ahead a target may lie: 1 (the paper) takes the next one; `k` draws
    /// one of the next `k` along the trajectory uniformly (issue 20's ablation, at most
    /// [`MAX_LANDMARKS_AHEAD`]).
    pub landmarks_ahead: usize,
}

/// The most landmarks ahead a target may lie (`landmarks_ahead`): the row table is this many
/// times the dataset's rows.
pub const MAX_LANDMARKS_AHEAD: usize = 8;

impl Default for LandmarkPolicyConfig {
    fn default() -> LandmarkPolicyConfig {
        LandmarkPolicyConfig {
            value: GoalValueConfig::default(),
            actor: GaussianPolicyConfig::default(),
            expectile: 0.9,
            temperature: 3.0,
            discount: 0.995,
            p_next_landmark: 0.8,
            landmarks_ahead: 1,
        }
    }
}

/// `pi_goal`: GC-IQL on raw goals; the discount is the sampler's. Defaults are the medium and
/// large mazes' (gamma, beta, tau) = (0.99, 3, 0.9); the per-maze settings give ultra and
/// extreme (0.995, 1, 0.7).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalPolicyConfig {
    pub value: GoalValueConfig,
    pub actor: GaussianPolicyConfig,
    pub expectile: f64,
    pub temperature: f64,
}

impl Default for GoalPolicyConfig {
    fn default() -> GoalPolicyConfig {
        GoalPolicyConfig { value: GoalValueConfig::default(), actor: GaussianPolicyConfig::default(), expectile: 0.9, temperature: 3.0 }
    }
}

/// QPHIL's settings; defaults are the paper's medium-maze values, with stitching.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QphilConfig {
    /// The name runs and tables show (`qphil`, `qphil-noaug`, ...).
    pub name: String,
    pub tokenizer: TokenizerConfig,
    pub planner: PlannerConfig,
    /// Token-level stitching of the planner's sequences ("w/ aug." in the paper's tables).
    pub stitching: bool,
    /// At most this many stitched sequences per cleaned one.
    pub stitch_factor: f64,
    pub landmark: LandmarkPolicyConfig,
    pub goal: GoalPolicyConfig,
    /// Batches for `pi_goal` (GCIVL's goal sampling); `pi_landmark` reuses their rows.
    pub sampler: GoalSamplerConfig,
    /// One Adam over both low-level learners (lr 3e-4).
    pub optimizer: AdamConfig,
    /// Polyak rate of both target values (0.005).
    pub target_update_rate: f64,
    pub inference: InferenceConfig,
}

impl Default for QphilConfig {
    fn default() -> QphilConfig {
        QphilConfig {
            name: "qphil".into(),
            tokenizer: TokenizerConfig::default(),
            planner: PlannerConfig::default(),
            stitching: true,
            stitch_factor: 10.0,
            landmark: LandmarkPolicyConfig::default(),
            goal: GoalPolicyConfig::default(),
            sampler: GoalSamplerConfig { actor_p_trajgoal: 0.7, actor_p_randomgoal: 0.3, ..GoalSamplerConfig::default() },
            optimizer: AdamConfig::default(),
            target_update_rate: 0.005,
            inference: InferenceConfig::default(),
        }
    }
}

impl QphilConfig {
    fn named(name: &str, edit: impl FnOnce(&mut QphilConfig)) -> QphilConfig {
        let mut config = QphilConfig { name: name.into(), ..QphilConfig::default() };
        edit(&mut config);
        config
    }
}

inventory::submit! {
    NamedConfig { name: "qphil", summary: "QPHIL: landmark tokenizer, transformer planner, landmark and goal IQL policies, with stitching", make: || Box::new(QphilConfig::default()) }
}
inventory::submit! {
    NamedConfig { name: "qphil-noaug", summary: "QPHIL without the stitching augmentation (\"w/o aug.\")", make: || Box::new(QphilConfig::named("qphil-noaug", |c| c.stitching = false)) }
}
inventory::submit! {
    NamedConfig {
        name: "qphil-noncontrastive",
        summary: "QPHIL ablation: tokenizer without the contrastive loss, no stitching",
        make: || Box::new(QphilConfig::named("qphil-noncontrastive", |c| { c.stitching = false; c.tokenizer.contrastive_coef = 0.0; })),
    }
}
inventory::submit! {
    NamedConfig {
        name: "qphil-replan",
        summary: "QPHIL with the appendix's closed loop: best of 8 plans, a new plan on entering an unplanned landmark",
        make: || Box::new(QphilConfig::named("qphil-replan", |c| c.inference = InferenceConfig { replan: super::inference::Replan::OnUnplannedLandmark, plan_samples: 8, ..InferenceConfig::default() })),
    }
}
inventory::submit! {
    NamedConfig {
        name: "qphil-seen-steps",
        summary: "QPHIL with the shortest of 8 sampled plans that reaches the goal's landmark among those whose every step the data takes (issue 20)",
        make: || Box::new(QphilConfig::named("qphil-seen-steps", |c| c.inference = InferenceConfig { plan_samples: 8, seen_steps_only: true, ..InferenceConfig::default() })),
    }
}
inventory::submit! {
    NamedConfig { name: "qphil-markov", summary: "QPHIL ablation: the planner sees the current landmark only", make: || Box::new(QphilConfig::named("qphil-markov", |c| c.planner.markov = true)) }
}

#[typetag::serde(name = "qphil")]
impl AgentConfig for QphilConfig {
    fn name(&self) -> &str {
        &self.name
    }

    fn sampler(&self) -> GoalSamplerConfig {
        self.sampler.clone()
    }

    fn apply_preset(&mut self, preset: &Preset) {
        preset.set_sizes(
            [&mut self.landmark.actor.hidden, &mut self.goal.actor.hidden],
            [&mut self.landmark.value.hidden, &mut self.goal.value.hidden],
        );
    }

    fn build(&self, ctx: &AgentContext) -> Result<Box<dyn Agent>, AgentError> {
        Ok(Box::new(Qphil::new(self.clone(), ctx)?))
    }

    fn clone_box(&self) -> Box<dyn AgentConfig> {
        Box::new(self.clone())
    }
}

/// A QPHIL agent.
pub struct Qphil {
    config: QphilConfig,
    tokenizer: Tokenizer,
    planner: Planner,
    landmark: IvlLearner,
    goal: IvlLearner,
    optimizer: Adam,
    /// Tokenizer and planner are trained (or restored).
    prepared: bool,
    /// Decoded world xy of each landmark.
    landmark_xy: Vec<[f32; 2]>,
    /// The landmarks of the training and validation datasets' rows.
    train_rows: RowLandmarks,
    validation_rows: Option<RowLandmarks>,
    /// The steps between landmarks `pi_landmark` was trained on (for `inference.seen_steps_only`);
    /// `None` until `prepare` has read the training data.
    seen_steps: Option<HashSet<(Token, Token)>>,
    updates: u64,
    seed: u64,
    /// Per evaluation slot; ordered, so plans draw from the RNG in slot order.
    episodes: BTreeMap<usize, PlanFollower>,
}

/// Separates the coins that pick how far ahead a target lies from those that pick whether it
/// is ahead.
const AHEAD_STREAM: u64 = 0xA4EA_D000_0000_0001;

/// A uniform number in [0, 1) from a counter (splitmix64), so the relabelling coins need no
/// RNG state in checkpoints: a resumed run draws the same coins.
fn coin(seed: u64, update: u64, row: usize) -> f64 {
    let mut z = seed ^ update.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (row as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// Per dataset row: its landmark and the next `ahead` landmarks of its trajectory
/// (`next[row * ahead + j]` is the one `j + 1` ahead).
#[derive(Clone, Debug, Default)]
struct RowLandmarks {
    own: Vec<Token>,
    next: Vec<Token>,
    ahead: usize,
}

impl RowLandmarks {
    /// The (landmark, target) pairs `pi_landmark` is trained on from these rows, less the
    /// target that is the row's own landmark: the changes of landmark the trajectories make
    /// (up to `ahead` at once).
    fn trained_steps(&self) -> HashSet<(Token, Token)> {
        let ahead = self.next.chunks(self.ahead.max(1));
        self.own.iter().zip(ahead).flat_map(|(&a, next)| next.iter().filter(move |&&b| b != a).map(move |&b| (a, b))).collect()
    }
}

/// For each row, the next `ahead` landmarks along its trajectory, each the landmark the
/// trajectory enters at its next change of landmark, row-major (`ahead` per row). Where the
/// trajectory changes landmark fewer times, the last one it reaches repeats (its own when it
/// never leaves it).
pub fn next_landmarks(tokens: &[Token], trajectories: impl IntoIterator<Item = std::ops::Range<usize>>, ahead: usize) -> Vec<Token> {
    let mut next = vec![0; tokens.len() * ahead];
    for range in trajectories {
        // The landmarks entered after row i, nearest first, kept `ahead` deep.
        let mut upcoming: std::collections::VecDeque<Token> = std::collections::VecDeque::with_capacity(ahead + 1);
        let end = range.end;
        for i in range.rev() {
            if i + 1 < end && tokens[i + 1] != tokens[i] {
                upcoming.push_front(tokens[i + 1]);
                upcoming.truncate(ahead);
            }
            for j in 0..ahead {
                next[i * ahead + j] = upcoming.get(j).or(upcoming.back()).copied().unwrap_or(tokens[i]);
            }
        }
    }
    next
}

fn xy_rows(data: &Dataset) -> Vec<f32> {
    xy_of(data.observations().data(), data.obs_dim())
}

fn prefixed(prefix: &str, tensors: Vec<(String, Tensor)>) -> Vec<(String, Tensor)> {
    tensors.into_iter().map(|(k, t)| (format!("{prefix}/{k}"), t)).collect()
}

fn unprefixed(prefix: &str, tensors: &HashMap<String, Tensor>) -> HashMap<String, Tensor> {
    let p = format!("{prefix}/");
    tensors.iter().filter_map(|(k, t)| k.strip_prefix(&p).map(|k| (k.to_string(), t.clone()))).collect()
}

impl Qphil {
    pub fn new(config: QphilConfig, ctx: &AgentContext) -> Result<Qphil, AgentError> {
        let mut config = config;
        if let Some(maze) = &ctx.maze {
            config.tokenizer.resolve_for_maze(maze.free_cells, maze.extent);
        }
        let (k, _) = config.tokenizer.resolved().map_err(AgentError::Invalid)?;
        let l = &config.landmark;
        if !(1..=MAX_LANDMARKS_AHEAD).contains(&l.landmarks_ahead) || !(0.0..=1.0).contains(&l.p_next_landmark) {
            return Err(AgentError::Invalid(format!(
                "landmark.landmarks_ahead must be 1 to {MAX_LANDMARKS_AHEAD} and landmark.p_next_landmark in [0, 1], not {} and {}",
                l.landmarks_ahead, l.p_next_landmark
            )));
        }
        let mut rng = rng_from_seed(ctx.seed);
        // Placeholder codes: `prepare` restarts the tokenizer from the data, `load_state` from a
        // checkpoint.
        let tokenizer = Tokenizer::new(config.tokenizer.clone(), &vec![0.0; 2 * k], &mut rng)?;
        let planner = Planner::new(config.planner.clone(), k, &mut rng)?;
        let landmark = IvlLearner::new(&config.landmark.value, &config.landmark.actor, (ctx.obs_dim, 2, ctx.action_dim), "landmark.", &mut rng)?;
        let goal = IvlLearner::new(&config.goal.value, &config.goal.actor, (ctx.obs_dim, ctx.goal_dim, ctx.action_dim), "goal.", &mut rng)?;
        let mut params = landmark.params();
        params.extend(goal.params());
        let optimizer = Adam::new(config.optimizer.clone(), params);
        let landmark_xy = tokenizer.landmark_positions()?;
        Ok(Qphil {
            config,
            tokenizer,
            planner,
            landmark,
            goal,
            optimizer,
            prepared: false,
            landmark_xy,
            train_rows: RowLandmarks::default(),
            validation_rows: None,
            seen_steps: None,
            updates: 0,
            seed: ctx.seed,
            episodes: BTreeMap::new(),
        })
    }

    pub fn tokenizer(&self) -> &Tokenizer {
        &self.tokenizer
    }

    pub fn planner(&self) -> &Planner {
        &self.planner
    }

    /// Decoded world xy of every landmark.
    pub fn landmark_positions(&self) -> &[[f32; 2]] {
        &self.landmark_xy
    }

    /// Trains the tokenizer on `data`; returns metric rows every twentieth of the run.
    fn fit_tokenizer(
        &mut self,
        data: &Dataset,
        xy: &[f32],
        rng: &mut WaymarkRng,
        progress: &dyn Fn(&str),
    ) -> Result<Vec<(String, Metrics)>, AgentError> {
        let config = self.config.tokenizer.clone();
        self.tokenizer = Tokenizer::new(config.clone(), xy, rng)?;
        let sampler = TripletSampler::new(data, &config)?;
        let steps = config.train_steps(data.rows()).max(1);
        let mut batch = TripletBatch::default();
        let mut rows = Vec::new();
        for step in 0..steps {
            sampler.sample(config.batch_size, rng, &mut batch);
            let mut metrics = self.tokenizer.update(&batch, rng)?;
            if (step + 1) % steps.div_ceil(20) == 0 || step + 1 == steps {
                progress(&format!("QPHIL tokenizer: {}/{steps} steps", step + 1));
                metrics.push(("tokenizer/step".into(), (step + 1) as f64));
                rows.push(("tokenizer".to_string(), metrics));
            }
        }
        Ok(rows)
    }

    /// Cleans (and stitches) the dataset's token sequences and trains the planner on them,
    /// holding out `validation_fraction` of the sequences.
    fn fit_planner(&mut self, data: &Dataset, rng: &mut WaymarkRng, progress: &dyn Fn(&str)) -> Result<Vec<(String, Metrics)>, AgentError> {
        let per_trajectory: Vec<&[Token]> = data.trajectories().map(|r| &self.train_rows.own[r]).collect();
        let (mut sequences, mut stats) = clean(per_trajectory);
        if sequences.is_empty() {
            return Err(AgentError::Invalid(
                "no trajectory visits two landmarks: the planner has nothing to learn (more data or more landmarks)".into(),
            ));
        }
        sequences.shuffle(rng);
        let held_out =
            if sequences.len() >= 2 { ((sequences.len() as f64 * self.config.planner.validation_fraction).round() as usize).max(1) } else { 0 };
        let validation: Vec<Vec<Token>> = sequences.drain(..held_out).collect();
        if self.config.stitching {
            let budget = (self.config.stitch_factor * sequences.len() as f64) as usize;
            stitch(&mut sequences, budget, rng, &mut stats);
        }
        let (consistency, spread) = token_consistency(&self.train_rows.own, data.trajectories(), self.tokenizer.codebook_size());
        let mut rows = vec![(
            "sequences".to_string(),
            vec![
                ("sequences/trajectories".into(), stats.trajectories as f64),
                ("sequences/unique".into(), stats.unique as f64),
                ("sequences/duplicates".into(), stats.duplicates as f64),
                ("sequences/too_short".into(), stats.too_short as f64),
                ("sequences/stitched".into(), stats.stitched as f64),
                ("sequences/stitch_crossings".into(), stats.stitch_crossings as f64),
                ("sequences/mean_length".into(), stats.mean_length),
                ("sequences/validation".into(), validation.len() as f64),
                ("tokens/kept_per_step".into(), consistency),
                ("tokens/size_spread".into(), spread),
            ],
        )];
        let epochs = if self.config.stitching { self.config.planner.epochs_stitched } else { self.config.planner.epochs };
        for epoch in 0..epochs {
            let mut metrics = self.planner.train_epoch(&sequences, rng)?;
            if (epoch + 1) % epochs.div_ceil(20).max(1) == 0 || epoch + 1 == epochs {
                if !validation.is_empty() {
                    let examples: Vec<_> = validation.iter().map(|s| self.planner.example(s, rng)).collect();
                    metrics.extend(self.planner.validate(&examples)?.into_iter().map(|(k, v)| (format!("{k}_val"), v)));
                }
                progress(&format!("QPHIL planner: {}/{epochs} epochs over {} sequences", epoch + 1, sequences.len()));
                metrics.push(("planner/epoch".into(), (epoch + 1) as f64));
                rows.push(("planner".to_string(), metrics));
            }
        }
        Ok(rows)
    }

    /// The landmarks of every row of `data`, whose positions are `xy`.
    fn row_landmarks(&self, data: &Dataset, xy: &[f32]) -> Result<RowLandmarks, AgentError> {
        let own = self.tokenizer.tokens(xy)?;
        let ahead = self.config.landmark.landmarks_ahead;
        let next = next_landmarks(&own, data.trajectories(), ahead);
        Ok(RowLandmarks { own, next, ahead })
    }

    /// The relabelled landmark transitions of `batch`, drawn from the dataset whose rows are
    /// `rows`: goal xy, rewards, masks.
    fn landmark_targets(&self, batch: &GoalBatch, rows: &RowLandmarks) -> Result<(Tensor, Tensor, Tensor), AgentError> {
        let mut goals = Vec::with_capacity(2 * batch.size);
        let (mut rewards, mut masks) = (Vec::with_capacity(batch.size), Vec::with_capacity(batch.size));
        for (k, &row) in batch.rows.iter().enumerate() {
            let row = row as usize;
            let own = *rows.own.get(row).ok_or_else(|| AgentError::Invalid(format!("batch row {row} is not a row of the prepared dataset")))?;
            let target = if coin(self.seed, self.updates, k) < self.config.landmark.p_next_landmark {
                // One landmark ahead takes no second coin, so its runs keep their bits.
                let j = if rows.ahead == 1 { 0 } else { (coin(self.seed ^ AHEAD_STREAM, self.updates, k) * rows.ahead as f64) as usize };
                rows.next[row * rows.ahead + j.min(rows.ahead - 1)]
            } else {
                own
            };
            goals.extend_from_slice(&self.landmark_xy[target as usize]);
            let success = f32::from(u8::from(own == target));
            rewards.push(success - 1.0);
            masks.push(1.0 - success);
        }
        Ok((tensor(goals, (batch.size, 2))?, tensor(rewards, batch.size)?, tensor(masks, batch.size)?))
    }

    fn loss(&self, batch: &GoalBatch, rows: &RowLandmarks) -> Result<(Tensor, Metrics), AgentError> {
        if !self.prepared || rows.own.is_empty() {
            return Err(AgentError::Invalid("QPHIL's tokenizer and planner are not prepared: call prepare on the data first".into()));
        }
        let t = BatchTensors::new(batch)?;
        let goal_settings =
            IvlSettings { discount: self.config.sampler.discount, expectile: self.config.goal.expectile, temperature: self.config.goal.temperature };
        let (goal_loss, mut metrics) =
            self.goal.loss(&IvlInputs { value: t.ivl(), actions: &t.actions, actor_goals: &t.actor_goals }, goal_settings)?;
        let (landmark_goals, rewards, masks) = self.landmark_targets(batch, rows)?;
        let value = IvlBatch {
            observations: &t.observations,
            next_observations: &t.next_observations,
            goals: &landmark_goals,
            rewards: &rewards,
            masks: &masks,
        };
        let c = &self.config.landmark;
        let landmark_settings = IvlSettings { discount: c.discount, expectile: c.expectile, temperature: c.temperature };
        let (landmark_loss, landmark_metrics) =
            self.landmark.loss(&IvlInputs { value, actions: &t.actions, actor_goals: &landmark_goals }, landmark_settings)?;
        metrics.extend(landmark_metrics);
        Ok(((goal_loss + landmark_loss)?, metrics))
    }

    /// Landmarks of observation rows (`obs_dim` wide).
    fn landmarks_of(&self, rows: &[f32], width: usize) -> Result<Vec<Token>, AgentError> {
        self.tokenizer.tokens(&xy_of(rows, width))
    }

    /// Plans for the followers that need one (best of `plan_samples`).
    fn plan_for(&self, followers: &mut [&mut PlanFollower], rng: &mut WaymarkRng) -> Result<(), AgentError> {
        let n = self.config.inference.plan_samples.max(1);
        let goals: Vec<Token> = followers.iter().flat_map(|f| std::iter::repeat_n(f.goal(), n)).collect();
        let histories: Vec<Vec<Token>> = followers.iter().flat_map(|f| std::iter::repeat_n(f.history().to_vec(), n)).collect();
        if goals.is_empty() {
            return Ok(());
        }
        let mut plans = self.planner.plan(&goals, &histories, self.config.planner.temperature, rng)?.into_iter();
        for f in followers.iter_mut() {
            let mut samples: Vec<Vec<Token>> = plans.by_ref().take(n).collect();
            if self.config.inference.seen_steps_only {
                let Some(seen) = &self.seen_steps else {
                    return Err(AgentError::Invalid(
                        "inference.seen_steps_only needs the training data's landmark changes: prepare the agent first".into(),
                    ));
                };
                let from = *f.history().last().expect("the history starts with the start landmark");
                samples = seen_step_plans(samples, from, seen);
            }
            f.set_plan(best_plan(samples, f.goal(), self.config.inference.fallback, &self.landmark_xy));
        }
        Ok(())
    }

    /// Actions for rows under the given controls: `pi_landmark` rows and `pi_goal` rows in one
    /// batch each.
    fn act_under(
        &self,
        controls: &[Control],
        observations: Rows,
        goals: Rows,
        temperature: f64,
        rng: &mut WaymarkRng,
    ) -> Result<Vec<Vec<f32>>, AgentError> {
        let rows = observations.check_pairs(&goals)?;
        let mut out: Vec<Option<Vec<f32>>> = vec![None; rows];
        let (mut lm_rows, mut lm_obs, mut lm_goals) = (Vec::new(), Vec::new(), Vec::new());
        let (mut g_rows, mut g_obs, mut g_goals) = (Vec::new(), Vec::new(), Vec::new());
        for (i, control) in controls.iter().enumerate() {
            let obs = observations.row(i);
            match control {
                Control::Landmark(t) => {
                    lm_rows.push(i);
                    lm_obs.extend_from_slice(obs);
                    lm_goals.extend_from_slice(&self.landmark_xy[*t as usize]);
                }
                Control::Goal => {
                    g_rows.push(i);
                    g_obs.extend_from_slice(obs);
                    g_goals.extend_from_slice(goals.row(i));
                }
            }
        }
        if !lm_rows.is_empty() {
            for (i, a) in
                lm_rows.iter().zip(self.landmark.act(Rows::new(&lm_obs, observations.width())?, Rows::new(&lm_goals, 2)?, temperature, rng)?)
            {
                out[*i] = Some(a);
            }
        }
        if !g_rows.is_empty() {
            for (i, a) in
                g_rows.iter().zip(self.goal.act(Rows::new(&g_obs, observations.width())?, Rows::new(&g_goals, goals.width())?, temperature, rng)?)
            {
                out[*i] = Some(a);
            }
        }
        Ok(out.into_iter().map(|a| a.expect("every row has a control")).collect())
    }

    fn checkpoint_groups(&self) -> Vec<(String, Var)> {
        let mut groups = self.landmark.checkpoint_groups();
        groups.extend(self.goal.checkpoint_groups());
        groups
    }
}

/// An episode's plan events as the recordings draw them, at the landmarks' decoded positions
/// `landmark_xy`. A plan that stops short of the goal's landmark gets a `plan_misses_goal`
/// event of its own: it leaves `pi_goal` the rest of the way, which in a large maze is the
/// failure to look for first.
fn recorded_events(plan_events: &[PlanEvent], goal: Token, landmark_xy: &[[f32; 2]]) -> Vec<AgentEvent> {
    let at = |t: &Token| landmark_xy[*t as usize];
    let mut events = Vec::new();
    for e in plan_events {
        match e {
            PlanEvent::Planned { step, plan, from } => {
                events.push(AgentEvent {
                    step: *step,
                    kind: "plan",
                    label: format!("plan {plan:?} to goal landmark {goal}"),
                    points: plan.iter().map(at).collect(),
                });
                let end = plan.last().unwrap_or(from);
                if *end != goal {
                    let label = format!("plan ends in landmark {end}, the goal is in landmark {goal}");
                    events.push(AgentEvent { step: *step, kind: "plan_misses_goal", label, points: vec![at(end)] });
                }
            }
            PlanEvent::Reached { step, landmark } => {
                events.push(AgentEvent { step: *step, kind: "reached", label: format!("reached landmark {landmark}"), points: vec![at(landmark)] })
            }
            PlanEvent::LeftPlan { step, landmark } => events.push(AgentEvent {
                step: *step,
                kind: "left_plan",
                label: format!("entered unplanned landmark {landmark}"),
                points: vec![at(landmark)],
            }),
            PlanEvent::SwitchedToGoal { step } => {
                events.push(AgentEvent { step: *step, kind: "pi_goal", label: "plan consumed: pi_goal".into(), points: Vec::new() })
            }
        }
    }
    events
}

impl Agent for Qphil {
    fn prepare(
        &mut self,
        data: &Dataset,
        validation: Option<&Dataset>,
        seed: u64,
        progress: &dyn Fn(&str),
    ) -> Result<Vec<(String, Metrics)>, AgentError> {
        let xy = xy_rows(data);
        let mut rng = rng_from_seed(seed);
        let mut rows = Vec::new();
        if !self.prepared {
            rows.extend(self.fit_tokenizer(data, &xy, &mut rng, progress)?);
        }
        self.train_rows = self.row_landmarks(data, &xy)?;
        self.validation_rows = validation.map(|v| self.row_landmarks(v, &xy_rows(v))).transpose()?;
        self.seen_steps = Some(self.train_rows.trained_steps());
        self.landmark_xy = self.tokenizer.landmark_positions()?;
        if !self.prepared {
            rows.extend(self.fit_planner(data, &mut rng, progress)?);
            self.prepared = true;
        }
        Ok(rows)
    }

    /// The data's landmark changes are rebuilt from the dataset, not checkpointed.
    fn needs_training_data(&self) -> bool {
        self.config.inference.seen_steps_only
    }

    fn update(&mut self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        let (loss, mut metrics) = self.loss(batch, &self.train_rows)?;
        self.landmark.value.update_targets(self.config.target_update_rate)?;
        self.goal.value.update_targets(self.config.target_update_rate)?;
        metrics.extend(gradient_step(&mut self.optimizer, &loss)?);
        self.updates += 1;
        Ok(metrics)
    }

    /// Validation batches come from the validation dataset given to `prepare`.
    fn validate(&self, batch: &GoalBatch) -> Result<Metrics, AgentError> {
        let rows = self
            .validation_rows
            .as_ref()
            .ok_or_else(|| AgentError::Invalid("QPHIL validates on the validation dataset given to prepare, and none was".into()))?;
        Ok(self.loss(batch, rows)?.1)
    }

    /// Without episode state: plan from each row's own landmark and act toward the plan's
    /// first landmark (or the goal).
    fn act(&self, observations: Rows, goals: Rows, temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<f32>>, AgentError> {
        observations.check_pairs(&goals)?;
        let starts = self.landmarks_of(observations.values(), observations.width())?;
        let ends = self.landmarks_of(goals.values(), goals.width())?;
        let mut followers: Vec<PlanFollower> =
            starts.iter().zip(&ends).map(|(&s, &g)| PlanFollower::new(s, g, self.config.inference.replan)).collect();
        self.plan_for(&mut followers.iter_mut().collect::<Vec<_>>(), rng)?;
        let controls: Vec<Control> = followers.iter().map(PlanFollower::control).collect();
        self.act_under(&controls, observations, goals, temperature, rng)
    }

    fn start_episode(&mut self, slot: usize) {
        self.episodes.remove(&slot);
    }

    fn act_episodes(
        &mut self,
        slots: &[usize],
        observations: Rows,
        goals: Rows,
        temperature: f64,
        rng: &mut WaymarkRng,
    ) -> Result<Vec<Vec<f32>>, AgentError> {
        if observations.check_pairs(&goals)? != slots.len() {
            return Err(AgentError::Invalid(format!("{} episodes but {} observations", slots.len(), observations.count())));
        }
        let current = self.landmarks_of(observations.values(), observations.width())?;
        for (k, &slot) in slots.iter().enumerate() {
            match self.episodes.entry(slot) {
                std::collections::btree_map::Entry::Occupied(mut follower) => follower.get_mut().observe(current[k]),
                std::collections::btree_map::Entry::Vacant(entry) => {
                    let goal = self.tokenizer.tokens(&xy_of(goals.row(k), goals.width()))?[0];
                    entry.insert(PlanFollower::new(current[k], goal, self.config.inference.replan));
                }
            }
        }
        // Plans draw from `rng` in slot order (the map is ordered), whatever order `slots` has.
        let mut episodes = std::mem::take(&mut self.episodes);
        let mut waiting: Vec<&mut PlanFollower> =
            episodes.iter_mut().filter(|(slot, f)| slots.contains(slot) && f.needs_plan()).map(|(_, f)| f).collect();
        let planned = self.plan_for(&mut waiting, rng);
        self.episodes = episodes;
        planned?;
        let controls: Vec<Control> = slots.iter().map(|s| self.episodes[s].control()).collect();
        self.act_under(&controls, observations, goals, temperature, rng)
    }

    fn recording(&self) -> Option<&dyn RecordingHooks> {
        Some(self)
    }

    fn state(&self) -> Result<Vec<(String, Tensor)>, AgentError> {
        let mut tensors = checkpoint_tensors(&self.checkpoint_groups(), &self.optimizer)?;
        tensors.extend(prefixed("qphil.tokenizer", self.tokenizer.state()?));
        tensors.extend(prefixed("qphil.planner", self.planner.state()?));
        tensors.push(("qphil.updates".into(), counter_tensor(self.updates)?));
        tensors.push(("qphil.prepared".into(), tensor(vec![f32::from(u8::from(self.prepared))], 1)?));
        Ok(tensors)
    }

    fn load_state(&mut self, tensors: &HashMap<String, Tensor>) -> Result<(), AgentError> {
        load_checkpoint(&self.checkpoint_groups(), &mut self.optimizer, tensors)?;
        // A missing part is named by its key in the checkpoint, prefix included.
        let parts = [("qphil.tokenizer", self.tokenizer.state()?), ("qphil.planner", self.planner.state()?)];
        if let Some((key, _)) = parts.into_iter().flat_map(|(prefix, part)| prefixed(prefix, part)).find(|(key, _)| !tensors.contains_key(key)) {
            return Err(AgentError::Invalid(format!("checkpoint has no tensor {key}")));
        }
        self.tokenizer.load_state(&unprefixed("qphil.tokenizer", tensors))?;
        self.planner.load_state(&unprefixed("qphil.planner", tensors))?;
        let get = |k: &str| tensors.get(k).ok_or_else(|| AgentError::Invalid(format!("checkpoint has no tensor {k}")));
        self.updates = counter_from("qphil.updates", get("qphil.updates")?)?;
        self.prepared = get("qphil.prepared")?.flatten_all()?.to_vec1::<f32>()?.first() == Some(&1.0);
        self.landmark_xy = self.tokenizer.landmark_positions()?;
        Ok(())
    }
}

impl RecordingHooks for Qphil {
    /// `pi_goal`'s value: the one that reads the goal itself.
    fn values(&self, observations: Rows, goals: Rows) -> Result<Option<Vec<f32>>, AgentError> {
        Ok(Some(self.goal.values(observations, goals)?))
    }

    /// The landmark each episode's plan heads for, or the goal once `pi_goal` acts.
    fn subgoals(&self, slots: &[usize], _observations: Rows, goals: Rows) -> Result<Option<Vec<Vec<f32>>>, AgentError> {
        Ok(Some(
            slots
                .iter()
                .enumerate()
                .map(|(k, slot)| match self.episodes.get(slot).map(PlanFollower::control) {
                    Some(Control::Landmark(t)) => self.landmark_xy[t as usize].to_vec(),
                    _ => goals.row(k)[..2].to_vec(),
                })
                .collect(),
        ))
    }

    fn events(&self, slot: usize) -> Vec<AgentEvent> {
        let Some(follower) = self.episodes.get(&slot) else {
            return Vec::new();
        };
        recorded_events(follower.events(), follower.goal(), &self.landmark_xy)
    }

    fn landmark_map(&self, xy: &[f32]) -> Result<Option<LandmarkMap>, AgentError> {
        Ok(Some((self.tokenizer.tokens(xy)?, self.landmark_xy.clone())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn next_landmarks_look_ahead_within_each_trajectory() {
        let tokens = [1, 1, 2, 2, 3, 5, 5, 6];
        assert_eq!(next_landmarks(&tokens, [0..5, 5..8], 1), vec![2, 2, 3, 3, 3, 6, 6, 6]);
        // Two ahead: the second change, or the last landmark reached when there is none.
        let tokens = [1, 2, 1, 3, 3, 4];
        let two = next_landmarks(&tokens, std::iter::once(0..6), 2);
        assert_eq!(two.chunks(2).collect::<Vec<_>>(), [[2, 1], [1, 3], [3, 4], [4, 4], [4, 4], [4, 4]]);
        assert_eq!(next_landmarks(&[7, 7], std::iter::once(0..2), 3), vec![7; 6]);
    }

    #[test]
    fn trained_steps_are_the_changes_of_landmark_within_each_trajectory() {
        let tokens = [1, 1, 2, 2, 3, 5, 5, 2];
        let rows = |ahead| RowLandmarks { own: tokens.to_vec(), next: next_landmarks(&tokens, [0..5, 5..8], ahead), ahead };
        // 3 -> 5 crosses from one trajectory into the next: no step either makes.
        let one: HashSet<(Token, Token)> = [(1, 2), (2, 3), (5, 2)].into_iter().collect();
        assert_eq!(rows(1).trained_steps(), one);
        // Two ahead, pi_landmark also trains toward the landmark after next.
        let two: HashSet<(Token, Token)> = [(1, 2), (1, 3), (2, 3), (5, 2)].into_iter().collect();
        assert_eq!(rows(2).trained_steps(), two);
    }

    #[test]
    fn named_variants_round_trip_and_take_the_maze_tables_of_their_type() {
        use waymark_learn::agent::{config_from_json, default_config};
        for name in ["qphil", "qphil-noaug", "qphil-noncontrastive", "qphil-markov", "qphil-replan", "qphil-seen-steps"] {
            let config = default_config(name).unwrap();
            let json = serde_json::to_value(&config).unwrap();
            assert_eq!(json["type"], "qphil");
            assert_eq!(config_from_json(json.clone()).unwrap().name(), name);
            let mut bad = json;
            bad["tokenizer"]["not_a_field"] = serde_json::json!(1);
            assert!(config_from_json(bad).unwrap_err().to_string().contains("not_a_field"), "{name}");
        }
        // [ultra.qphil] reaches a variant, which keeps its own settings.
        let (tuned, applied) = waymark_learn::preset::apply_maze_settings(default_config("qphil-noaug").unwrap(), "ultra").unwrap();
        assert!(applied);
        let json = serde_json::to_value(&tuned).unwrap();
        assert_eq!((json["name"].as_str(), json["stitching"].as_bool()), (Some("qphil-noaug"), Some(false)));
        assert_eq!(json["tokenizer"]["codebook_size"], 48);
        assert_eq!(json["goal"]["expectile"], 0.7);
    }

    #[test]
    fn plans_that_stop_short_of_the_goal_landmark_are_flagged() {
        let xy: Vec<[f32; 2]> = (0..6).map(|t| [t as f32, 0.0]).collect();
        let plan_events = [
            PlanEvent::Planned { step: 0, plan: vec![1, 2, 5], from: 0 },
            PlanEvent::Reached { step: 9, landmark: 1 },
            PlanEvent::Planned { step: 20, plan: vec![3], from: 1 },
            PlanEvent::Planned { step: 30, plan: vec![], from: 5 },
            PlanEvent::Planned { step: 40, plan: vec![], from: 4 },
        ];
        let events = recorded_events(&plan_events, 5, &xy);
        let misses: Vec<(usize, [f32; 2])> = events.iter().filter(|e| e.kind == "plan_misses_goal").map(|e| (e.step, e.points[0])).collect();
        // The plan ending at 3 and the empty plan from 4 miss; the others end in landmark 5.
        assert_eq!(misses, vec![(20, [3.0, 0.0]), (40, [4.0, 0.0])]);
        assert_eq!(events.iter().filter(|e| e.kind == "plan").count(), 4);
        assert_eq!(events[0].label, "plan [1, 2, 5] to goal landmark 5");
    }

    #[test]
    fn relabelling_coins_are_uniform_and_reproducible() {
        let draws: Vec<f64> = (0..10_000).map(|k| coin(7, 3, k)).collect();
        let below = draws.iter().filter(|&&u| u < 0.8).count() as f64 / draws.len() as f64;
        assert!((below - 0.8).abs() < 0.02, "{below}");
        assert_eq!(coin(7, 3, 5), draws[5]);
        assert_ne!(coin(7, 4, 5), draws[5]);
    }
}
