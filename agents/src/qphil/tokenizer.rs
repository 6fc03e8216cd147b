//! QPHIL's landmark tokenizer: a VQ-VAE over the robot's xy position with a temporal
//! contrastive loss (paper §3.2, appendix tables "VQ-VAE hyper-parameters").
//!
//! `phi(s)` is the index of the codebook entry nearest to the encoding `g(s)` of the state's
//! normalised position. Training minimises
//! `recon_coef L_recon + commit_coef L_commit + contrastive_coef L_contrastive` with
//! - [`reconstruction_loss`]: the decoder `f` maps the quantised encoding back to the (noisy,
//!   normalised) input position; the gradient passes the quantisation straight through to `g`;
//! - [`commitment_loss`]: `||g(s) - sg(z(phi(s)))||^2`, pulling encodings to their codes;
//! - [`triplet_loss`]: `max(|g(s_t) - g(s_t+k)| - |g(s_t) - g(s_t+k')| + margin, 0)` with
//!   `|k| <= window < |k'|` in the same trajectory.
//!
//! The paper's implementation uses `vector-quantize-pytorch` with its defaults; what those
//! defaults are, and where this tokenizer follows or leaves them:
//! - the codebook is not trained by gradient but by exponential moving averages of the
//!   encodings assigned to each code (the library's default, decay 0.8, Laplace-smoothed
//!   cluster sizes), so the paper's `beta` term of `L_commit` (the codebook's own pull) has no
//!   counterpart, as in the library;
//! - the codebook starts at the encodings of randomly drawn dataset states (the library draws
//!   it at random, which leaves codes far from every encoding, dead from the first step);
//! - dead codes (EMA cluster size below `dead_code_threshold`) are moved onto random encodings
//!   of the batch. The library's default threshold is 0 (never); with 24-96 landmarks a dead
//!   code is a lost landmark, so the default here is 1 (a code that an average batch of 16384
//!   assigns fewer than one state to);
//! - the triplet margin is the paper's equation's, 0 (PyTorch's `TripletMarginLoss` defaults
//!   to 1; on the two-arm corridor of the tests both margins separate the arms).

use candle_core::{D, Tensor};
use rand::RngExt;
use serde::{Deserialize, Serialize};
use waymark_base::rng::{WaymarkRng, standard_normal};
use waymark_datasets::Dataset;

use super::sequences::Token;
use waymark_learn::agent::{AgentError, Metrics, gradient_step};
use waymark_learn::nn::{Activation, Adam, AdamConfig, Mlp, MlpSpec, tensor};

/// The tokenizer's settings; defaults are the paper's medium-maze values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TokenizerConfig {
    /// Number of landmarks K (paper: 24 medium, 32 large, 48 ultra, 96 extreme, set by the
    /// per-maze settings). `None`: from the maze's free area, see
    /// [`TokenizerConfig::resolve_for_maze`].
    pub codebook_size: Option<usize>,
    /// Positions are divided by these per axis before encoding (paper's "norm coef": [90, 55]
    /// medium, [40, 30] large, [55, 40] ultra, [90, 50] extreme). `None`: from the maze's extent.
    pub norm_coef: Option<[f64; 2]>,
    /// Std (m) of the Gaussian noise added to training positions before normalising (2.0).
    pub position_noise: f64,
    /// Hidden widths of the encoder and of the decoder (2 layers of 16, ReLU).
    pub hidden: Vec<usize>,
    /// Dimension of encodings and codes (8).
    pub latent_dim: usize,
    /// Weight of the reconstruction loss (1e5).
    pub recon_coef: f64,
    /// Weight of the commitment loss (1e3).
    pub commit_coef: f64,
    /// Weight of the triplet contrastive loss (2e1); 0 gives the non-contrastive ablation.
    pub contrastive_coef: f64,
    /// Temporal window delta (steps) of positive pairs; negatives lie further apart (100).
    pub window: usize,
    /// Margin of the triplet loss (the paper's equation: 0).
    pub triplet_margin: f64,
    /// EMA decay of the codebook (vector-quantize-pytorch's default, 0.8).
    pub codebook_decay: f64,
    /// Codes whose EMA cluster size falls below this are moved onto batch encodings.
    pub dead_code_threshold: f64,
    /// States per batch (16384).
    pub batch_size: usize,
    /// Passes over the dataset's states (1000).
    pub epochs: usize,
    /// Adam on the encoder and decoder (lr 3e-4).
    pub optimizer: AdamConfig,
}

impl Default for TokenizerConfig {
    fn default() -> TokenizerConfig {
        TokenizerConfig {
            codebook_size: None,
            norm_coef: None,
            position_noise: 2.0,
            hidden: vec![16, 16],
            latent_dim: 8,
            recon_coef: 1e5,
            commit_coef: 1e3,
            contrastive_coef: 2e1,
            window: 100,
            triplet_margin: 0.0,
            codebook_decay: 0.8,
            dead_code_threshold: 1.0,
            batch_size: 16384,
            epochs: 1000,
            optimizer: AdamConfig::default(),
        }
    }
}

/// Landmarks per free cell for mazes without a codebook size: the paper's large, ultra and
/// extreme mazes have 0.70, 0.54 and 0.55 (32 / 46, 48 / 89, 96 / 176 free cells).
pub const LANDMARKS_PER_FREE_CELL: f64 = 0.55;
/// The fewest landmarks a scaled codebook gets (the paper's medium maze: 24 for 26 cells).
pub const MIN_LANDMARKS: usize = 24;
/// Normalisation per metre of maze extent for mazes without one: the paper's large, ultra and
/// extreme coefficients are 0.78-0.94 of their extents (medium's, 2.8 and 1.7, stand apart).
pub const NORM_PER_METRE: f64 = 0.85;

impl TokenizerConfig {
    /// Fills the per-maze fields left `None`: `K = max(24, round(0.55 x free cells))` and the
    /// normalisation `0.85 x` the maze's extent (m) per axis.
    pub fn resolve_for_maze(&mut self, free_cells: usize, extent: [f64; 2]) {
        self.codebook_size.get_or_insert(MIN_LANDMARKS.max((LANDMARKS_PER_FREE_CELL * free_cells as f64).round() as usize));
        self.norm_coef.get_or_insert([NORM_PER_METRE * extent[0], NORM_PER_METRE * extent[1]]);
    }

    /// The resolved codebook size and normalisation; an error names what is missing.
    pub fn resolved(&self) -> Result<(usize, [f64; 2]), String> {
        match (self.codebook_size, self.norm_coef) {
            (Some(k), Some(norm)) => Ok((k, norm)),
            _ => Err("the tokenizer's codebook_size and norm_coef are unset and no maze was given to derive them from".into()),
        }
    }

    /// Gradient steps for `states` dataset states: `epochs` passes at `batch_size`.
    pub fn train_steps(&self, states: usize) -> usize {
        (self.epochs * states).div_ceil(self.batch_size.max(1))
    }

    pub fn validate(&self) -> Result<(), String> {
        let (k, norm) = self.resolved()?;
        if k < 2 || self.latent_dim == 0 || self.batch_size == 0 {
            return Err("the tokenizer needs at least 2 codes, a latent dimension and a batch size".into());
        }
        if norm.iter().any(|c| !(c.is_finite() && *c > 0.0)) {
            return Err(format!("norm_coef must be positive, not {norm:?}"));
        }
        if !(0.0..1.0).contains(&self.codebook_decay) {
            return Err(format!("codebook_decay must lie in [0, 1), not {}", self.codebook_decay));
        }
        Ok(())
    }
}

/// One training batch: anchor, positive and negative positions (row-major xy), already noisy
/// and normalised.
#[derive(Clone, Debug, Default)]
pub struct TripletBatch {
    pub size: usize,
    pub anchors: Vec<f32>,
    pub positives: Vec<f32>,
    pub negatives: Vec<f32>,
}

/// Draws [`TripletBatch`]es from a dataset's trajectories.
pub struct TripletSampler<'a> {
    dataset: &'a Dataset,
    config: &'a TokenizerConfig,
    norm: [f64; 2],
    /// Trajectory `[start, end)` of every row.
    bounds: Vec<(u32, u32)>,
}

impl<'a> TripletSampler<'a> {
    /// Fails when no trajectory is longer than the window (no negatives exist).
    pub fn new(dataset: &'a Dataset, config: &'a TokenizerConfig) -> Result<TripletSampler<'a>, AgentError> {
        let mut bounds = vec![(0, 0); dataset.rows()];
        let mut longest = 0;
        for range in dataset.trajectories() {
            longest = longest.max(range.len());
            for b in &mut bounds[range.clone()] {
                *b = (range.start as u32, range.end as u32);
            }
        }
        if longest <= config.window + 1 {
            return Err(AgentError::Invalid(format!(
                "the tokenizer's contrastive window is {} steps but the longest trajectory has {longest} states: no state is that far from another",
                config.window
            )));
        }
        let (_, norm) = config.resolved().map_err(AgentError::Invalid)?;
        Ok(TripletSampler { dataset, config, norm, bounds })
    }

    /// The normalised position of row `i`, plus training noise.
    fn position(&self, i: usize, rng: &mut WaymarkRng, out: &mut Vec<f32>) {
        let obs = self.dataset.observations().row(i);
        for (&v, norm) in obs[..2].iter().zip(self.norm) {
            let noisy = f64::from(v) + self.config.position_noise * standard_normal(rng);
            out.push((noisy / norm) as f32);
        }
    }

    pub fn sample(&self, size: usize, rng: &mut WaymarkRng, batch: &mut TripletBatch) {
        batch.size = 0;
        for v in [&mut batch.anchors, &mut batch.positives, &mut batch.negatives] {
            v.clear();
        }
        let w = self.config.window;
        while batch.size < size {
            let i = rng.random_range(0..self.dataset.rows());
            let (start, end) = (self.bounds[i].0 as usize, self.bounds[i].1 as usize);
            // Negatives: |k'| > w, on either side that has room; skip rows without any.
            let (before, after) = (i.saturating_sub(start + w), end.saturating_sub(i + w + 1));
            if before + after == 0 {
                continue;
            }
            let positive = rng.random_range(i.saturating_sub(w).max(start)..(i + w + 1).min(end));
            let pick = rng.random_range(0..before + after);
            let negative = if pick < before { start + pick } else { i + w + 1 + (pick - before) };
            self.position(i, rng, &mut batch.anchors);
            self.position(positive, rng, &mut batch.positives);
            self.position(negative, rng, &mut batch.negatives);
            batch.size += 1;
        }
    }
}

/// The trained (or training) tokenizer.
pub struct Tokenizer {
    config: TokenizerConfig,
    /// The resolved codebook size and normalisation.
    k: usize,
    norm: [f64; 2],
    encoder: Mlp,
    decoder: Mlp,
    /// `(K, latent)` codes, and their EMA cluster sizes and encoding sums.
    codebook: Vec<f32>,
    cluster_size: Vec<f32>,
    embed_sum: Vec<f32>,
    optimizer: Adam,
}

/// `mean ||decoded - target||^2` per element (PyTorch's `mse_loss`).
pub fn reconstruction_loss(decoded: &Tensor, target: &Tensor) -> Result<Tensor, AgentError> {
    Ok(decoded.sub(target)?.sqr()?.mean_all()?)
}

/// `mean ||encoding - sg(code)||^2` per element.
pub fn commitment_loss(encodings: &Tensor, codes: &Tensor) -> Result<Tensor, AgentError> {
    Ok(encodings.sub(&codes.detach())?.sqr()?.mean_all()?)
}

/// `mean max(|a - p| - |a - n| + margin, 0)` with Euclidean distances (PyTorch's
/// `TripletMarginLoss`, eps 1e-6 inside the root).
pub fn triplet_loss(anchors: &Tensor, positives: &Tensor, negatives: &Tensor, margin: f64) -> Result<Tensor, AgentError> {
    let distance = |a: &Tensor, b: &Tensor| -> candle_core::Result<Tensor> { (a.sub(b)?.sqr()?.sum(D::Minus1)? + 1e-6)?.sqrt() };
    let gap = ((distance(anchors, positives)? - distance(anchors, negatives)?)? + margin)?;
    Ok(gap.relu()?.mean_all()?)
}

/// Index of the nearest code for each row of `encodings` (`rows x dim`).
fn nearest_codes(encodings: &[f32], codebook: &[f32], dim: usize) -> Vec<usize> {
    encodings
        .chunks(dim)
        .map(|e| {
            let d2 = |c: &[f32]| e.iter().zip(c).map(|(x, y)| (x - y) * (x - y)).sum::<f32>();
            let mut best = (0, f32::INFINITY);
            for (k, code) in codebook.chunks(dim).enumerate() {
                let d = d2(code);
                if d < best.1 {
                    best = (k, d);
                }
            }
            best.0
        })
        .collect()
}

impl Tokenizer {
    /// A tokenizer whose codes start at the encodings of `init_positions` (raw xy rows, at least
    /// `codebook_size` of them), the encoder and decoder from `rng`.
    pub fn new(config: TokenizerConfig, init_positions: &[f32], rng: &mut WaymarkRng) -> Result<Tokenizer, AgentError> {
        config.validate().map_err(AgentError::Invalid)?;
        let (k, norm) = config.resolved().map_err(AgentError::Invalid)?;
        let dim = config.latent_dim;
        let mlp = |input, output| MlpSpec {
            input,
            hidden: config.hidden.clone(),
            output,
            activation: Activation::Relu,
            layer_norm: false,
            output_init_scale: 1.0,
        };
        let encoder = Mlp::new(mlp(2, dim), rng)?;
        let decoder = Mlp::new(mlp(dim, 2), rng)?;
        let optimizer = Adam::new(
            config.optimizer.clone(),
            vec![("tokenizer.encoder".into(), encoder.params().clone()), ("tokenizer.decoder".into(), decoder.params().clone())],
        );
        let mut tokenizer = Tokenizer {
            config,
            k,
            norm,
            encoder,
            decoder,
            codebook: vec![0.0; k * dim],
            cluster_size: vec![1.0; k],
            embed_sum: vec![0.0; k * dim],
            optimizer,
        };
        let rows = init_positions.len() / 2;
        if rows < k {
            return Err(AgentError::Invalid(format!("the tokenizer needs at least {k} states to start its codebook, got {rows}")));
        }
        let picks: Vec<f32> = (0..k).flat_map(|_| init_positions[2 * rng.random_range(0..rows)..][..2].to_vec()).collect();
        tokenizer.codebook = tokenizer.encode(&picks)?;
        tokenizer.embed_sum.clone_from(&tokenizer.codebook);
        Ok(tokenizer)
    }

    pub fn config(&self) -> &TokenizerConfig {
        &self.config
    }

    /// Normalised positions (no noise) of raw xy rows.
    fn normalise(&self, xy: &[f32]) -> Vec<f32> {
        xy.chunks(2).flat_map(|p| [(f64::from(p[0]) / self.norm[0]) as f32, (f64::from(p[1]) / self.norm[1]) as f32]).collect()
    }

    /// Encodings `g(s)` of raw xy rows (outside the autograd graph).
    pub fn encode(&self, xy: &[f32]) -> Result<Vec<f32>, AgentError> {
        let rows = xy.len() / 2;
        let x = tensor(self.normalise(xy), (rows, 2))?;
        Ok(self.encoder.forward_detached(&x)?.flatten_all()?.to_vec1()?)
    }

    /// `phi(s)` for raw xy rows.
    pub fn tokens(&self, xy: &[f32]) -> Result<Vec<Token>, AgentError> {
        let encodings = self.encode(xy)?;
        Ok(nearest_codes(&encodings, &self.codebook, self.config.latent_dim).into_iter().map(|k| k as Token).collect())
    }

    /// Number of landmarks K.
    pub fn codebook_size(&self) -> usize {
        self.k
    }

    /// The `(K, latent)` codebook, row-major.
    pub fn codebook(&self) -> &[f32] {
        &self.codebook
    }

    /// Each code decoded to a world xy: where the landmark sits on the map.
    pub fn landmark_positions(&self) -> Result<Vec<[f32; 2]>, AgentError> {
        let k = self.k;
        let codes = tensor(self.codebook.clone(), (k, self.config.latent_dim))?;
        let decoded: Vec<f32> = self.decoder.forward_detached(&codes)?.flatten_all()?.to_vec1()?;
        let [cx, cy] = self.norm;
        Ok(decoded.chunks(2).map(|p| [(f64::from(p[0]) * cx) as f32, (f64::from(p[1]) * cy) as f32]).collect())
    }

    /// One step: a gradient step on the encoder and decoder, then the codebook's EMA update and
    /// dead-code replacement.
    pub fn update(&mut self, batch: &TripletBatch, rng: &mut WaymarkRng) -> Result<Metrics, AgentError> {
        let (n, k, dim) = (batch.size, self.k, self.config.latent_dim);
        let all: Vec<f32> = [&batch.anchors, &batch.positives, &batch.negatives].into_iter().flatten().copied().collect();
        let encodings = self.encoder.forward(&tensor(all, (3 * n, 2))?)?;
        let anchors = encodings.narrow(0, 0, n)?;
        let anchor_values: Vec<f32> = anchors.detach().flatten_all()?.to_vec1()?;
        let assigned = nearest_codes(&anchor_values, &self.codebook, dim);
        let codes_host: Vec<f32> = assigned.iter().flat_map(|&c| self.codebook[c * dim..(c + 1) * dim].to_vec()).collect();
        let codes = tensor(codes_host, (n, dim))?;
        // Straight-through: the decoder reads the code, the gradient reaches the encoding.
        let quantised = (&anchors + codes.sub(&anchors.detach())?)?;
        let target = tensor(batch.anchors.clone(), (n, 2))?;
        let recon = reconstruction_loss(&self.decoder.forward(&quantised)?, &target)?;
        let commit = commitment_loss(&anchors, &codes)?;
        let contrastive = triplet_loss(&anchors, &encodings.narrow(0, n, n)?, &encodings.narrow(0, 2 * n, n)?, self.config.triplet_margin)?;
        let c = &self.config;
        let loss = ((recon.affine(c.recon_coef, 0.0)? + commit.affine(c.commit_coef, 0.0)?)? + contrastive.affine(c.contrastive_coef, 0.0)?)?;
        let mut metrics: Metrics = vec![
            ("tokenizer/loss".into(), f64::from(loss.to_scalar::<f32>()?)),
            ("tokenizer/recon".into(), f64::from(recon.to_scalar::<f32>()?)),
            ("tokenizer/commit".into(), f64::from(commit.to_scalar::<f32>()?)),
            ("tokenizer/contrastive".into(), f64::from(contrastive.to_scalar::<f32>()?)),
        ];
        metrics.extend(gradient_step(&mut self.optimizer, &loss)?);

        let mut counts = vec![0f32; k];
        let mut sums = vec![0f32; k * dim];
        for (row, &code) in assigned.iter().enumerate() {
            counts[code] += 1.0;
            for d in 0..dim {
                sums[code * dim + d] += anchor_values[row * dim + d];
            }
        }
        let used = counts.iter().filter(|&&c| c > 0.0).count();
        let entropy: f64 = counts.iter().filter(|&&c| c > 0.0).map(|&c| f64::from(c) / n as f64).map(|p| -p * p.ln()).sum();
        let replaced = self.ema_update(&counts, &sums, &anchor_values, rng);
        metrics.push(("tokenizer/codes_used".into(), used as f64));
        metrics.push(("tokenizer/perplexity".into(), entropy.exp()));
        metrics.push(("tokenizer/codes_replaced".into(), replaced as f64));
        Ok(metrics)
    }

    /// vector-quantize-pytorch's EMA codebook update with Laplace smoothing (eps 1e-5), then
    /// dead codes moved onto random batch encodings (cluster size reset to the threshold).
    /// Returns how many codes moved.
    fn ema_update(&mut self, counts: &[f32], sums: &[f32], encodings: &[f32], rng: &mut WaymarkRng) -> usize {
        let (k, dim) = (self.k, self.config.latent_dim);
        let decay = self.config.codebook_decay as f32;
        for (size, &count) in self.cluster_size.iter_mut().zip(counts) {
            *size = decay * *size + (1.0 - decay) * count;
        }
        for (sum, &batch_sum) in self.embed_sum.iter_mut().zip(sums) {
            *sum = decay * *sum + (1.0 - decay) * batch_sum;
        }
        let eps = 1e-5f32;
        let total: f32 = self.cluster_size.iter().sum();
        for c in 0..k {
            let smoothed = (self.cluster_size[c] + eps) / (total + k as f32 * eps) * total;
            for d in 0..dim {
                self.codebook[c * dim + d] = self.embed_sum[c * dim + d] / smoothed;
            }
        }
        let threshold = self.config.dead_code_threshold as f32;
        let rows = encodings.len() / dim;
        let mut replaced = 0;
        for c in 0..k {
            if self.cluster_size[c] < threshold && rows > 0 {
                let r = rng.random_range(0..rows);
                self.codebook[c * dim..(c + 1) * dim].copy_from_slice(&encodings[r * dim..(r + 1) * dim]);
                self.cluster_size[c] = threshold;
                for d in 0..dim {
                    self.embed_sum[c * dim + d] = self.codebook[c * dim + d] * threshold;
                }
                replaced += 1;
            }
        }
        replaced
    }

    /// Every tensor of the tokenizer, for checkpoints.
    pub fn state(&self) -> Result<Vec<(String, Tensor)>, AgentError> {
        let (k, dim) = (self.k, self.config.latent_dim);
        let mut tensors = vec![
            ("tokenizer.encoder".to_string(), self.encoder.params().as_tensor().clone()),
            ("tokenizer.decoder".to_string(), self.decoder.params().as_tensor().clone()),
            ("tokenizer.codebook".to_string(), tensor(self.codebook.clone(), (k, dim))?),
            ("tokenizer.cluster_size".to_string(), tensor(self.cluster_size.clone(), k)?),
            ("tokenizer.embed_sum".to_string(), tensor(self.embed_sum.clone(), (k, dim))?),
        ];
        tensors.extend(self.optimizer.state()?);
        Ok(tensors)
    }

    /// Restores [`Tokenizer::state`] output.
    pub fn load_state(&mut self, tensors: &std::collections::HashMap<String, Tensor>) -> Result<(), AgentError> {
        let groups =
            [("tokenizer.encoder".to_string(), self.encoder.params().clone()), ("tokenizer.decoder".to_string(), self.decoder.params().clone())];
        waymark_learn::agent::load_groups(&groups, tensors)?;
        let (k, dim) = (self.k, self.config.latent_dim);
        for (name, target, len) in [
            ("tokenizer.codebook", &mut self.codebook, k * dim),
            ("tokenizer.cluster_size", &mut self.cluster_size, k),
            ("tokenizer.embed_sum", &mut self.embed_sum, k * dim),
        ] {
            let t = tensors.get(name).ok_or_else(|| AgentError::Invalid(format!("checkpoint has no tensor {name}")))?;
            let values: Vec<f32> = t.flatten_all()?.to_vec1()?;
            if values.len() != len {
                return Err(AgentError::Invalid(format!("checkpoint tensor {name} has {} values, the tokenizer {len}", values.len())));
            }
            *target = values;
        }
        Ok(self.optimizer.load_state(tensors)?)
    }
}

/// Temporal consistency of a tokenisation: the fraction of a trajectory's steps whose token
/// equals the previous step's, and the spread (std / mean) of the landmarks' sizes in states.
pub fn token_consistency(tokens: &[Token], trajectories: impl IntoIterator<Item = std::ops::Range<usize>>, codebook_size: usize) -> (f64, f64) {
    let (mut kept, mut steps) = (0usize, 0usize);
    for range in trajectories {
        for i in range.start + 1..range.end {
            steps += 1;
            kept += usize::from(tokens[i] == tokens[i - 1]);
        }
    }
    let mut sizes = vec![0f64; codebook_size];
    for &t in tokens {
        sizes[t as usize] += 1.0;
    }
    let mean = sizes.iter().sum::<f64>() / codebook_size as f64;
    let std = (sizes.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / codebook_size as f64).sqrt();
    (kept as f64 / steps.max(1) as f64, std / mean.max(f64::MIN_POSITIVE))
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_base::rng::rng_from_seed;

    fn t(v: Vec<f32>, shape: (usize, usize)) -> Tensor {
        tensor(v, shape).unwrap()
    }

    #[test]
    fn losses_match_hand_computed_values() {
        let a = t(vec![0.0, 0.0, 1.0, 1.0], (2, 2));
        let p = t(vec![3.0, 4.0, 1.0, 1.0], (2, 2));
        let n = t(vec![0.0, 1.0, 1.0, 3.0], (2, 2));
        // Row 0: |a-p| - |a-n| = 5 - 1 = 4; row 1: 0 - 2 = -2, so 0 with margin 0 and 1 with 3.
        let l0 = triplet_loss(&a, &p, &n, 0.0).unwrap().to_scalar::<f32>().unwrap();
        assert!((l0 - 2.0).abs() < 1e-3, "{l0}");
        let l3 = triplet_loss(&a, &p, &n, 3.0).unwrap().to_scalar::<f32>().unwrap();
        assert!((l3 - (7.0 + 1.0) / 2.0).abs() < 1e-3, "{l3}");
        let r = reconstruction_loss(&a, &p).unwrap().to_scalar::<f32>().unwrap();
        assert!((r - 25.0 / 4.0).abs() < 1e-6);
        let c = commitment_loss(&p, &a).unwrap().to_scalar::<f32>().unwrap();
        assert!((c - 25.0 / 4.0).abs() < 1e-6);
    }

    /// Out along y = 0 and back along y = 2: the arms are 2 m apart (a thin wall between
    /// them) but their states lie 2 x (200 - x / 0.05) steps apart in time.
    fn two_arm_corridor(trajectories: usize) -> Dataset {
        let mut obs = Vec::new();
        for k in 0..trajectories {
            let wobble = 0.01 * k as f32;
            obs.extend((0..200).flat_map(|t| [0.05 * t as f32, wobble]));
            obs.extend((0..200).flat_map(|t| [10.0 - 0.05 * t as f32, 2.0 + wobble]));
        }
        let rows = obs.len() / 2;
        let parts = waymark_datasets::DatasetParts {
            observations: waymark_datasets::Matrix::new(rows, 2, obs).unwrap(),
            actions: waymark_datasets::Matrix::new(rows, 1, vec![0.0; rows]).unwrap(),
            trajectory_end: waymark_datasets::dataset::ends_from_lengths(&vec![400; trajectories]),
            ..Default::default()
        };
        Dataset::new(parts, None).unwrap()
    }

    /// Trains on the corridor; returns (fraction of transitions keeping their token, fraction
    /// of state pairs more than 100 steps apart that share a token, size spread).
    fn corridor_tokens(contrastive_coef: f64) -> (f64, f64, f64) {
        let data = two_arm_corridor(8);
        let config = TokenizerConfig {
            codebook_size: Some(8),
            norm_coef: Some([45.0, 45.0]),
            position_noise: 0.0,
            contrastive_coef,
            window: 20,
            batch_size: 512,
            optimizer: AdamConfig { lr: 3e-3, ..AdamConfig::default() },
            ..TokenizerConfig::default()
        };
        let mut rng = rng_from_seed(0);
        let xy = data.observations().data().to_vec();
        let mut tokenizer = Tokenizer::new(config.clone(), &xy, &mut rng).unwrap();
        let sampler = TripletSampler::new(&data, &config).unwrap();
        let mut batch = TripletBatch::default();
        for _ in 0..1500 {
            sampler.sample(config.batch_size, &mut rng, &mut batch);
            tokenizer.update(&batch, &mut rng).unwrap();
        }
        let tokens = tokenizer.tokens(&xy).unwrap();
        let (keep, spread) = token_consistency(&tokens, data.trajectories(), tokenizer.codebook_size());
        let first = &tokens[..400];
        let (mut shared, mut pairs) = (0, 0);
        for i in 0..400 {
            for j in i + 101..400 {
                pairs += 1;
                shared += usize::from(first[i] == first[j]);
            }
        }
        (keep, shared as f64 / pairs as f64, spread)
    }

    #[test]
    fn the_contrastive_loss_separates_temporally_distant_states() {
        let (keep_plain, far_plain, spread_plain) = corridor_tokens(0.0);
        let (keep_contrastive, far_contrastive, spread_contrastive) = corridor_tokens(2e1);
        eprintln!(
            "plain: keep {keep_plain:.3} far-shared {far_plain:.3} spread {spread_plain:.2}; contrastive: keep {keep_contrastive:.3} far-shared {far_contrastive:.3} spread {spread_contrastive:.2}"
        );
        // Measured: plain keep 0.980, far-shared 0.042, spread 0.31; contrastive 0.982, 0.000,
        // 0.20. Without the loss some codes tile across the wall, covering both arms.
        assert!(far_plain > 0.02, "{far_plain}");
        assert!(far_contrastive < 0.25 * far_plain, "{far_contrastive} vs {far_plain}");
        assert!(keep_contrastive >= keep_plain - 0.005, "{keep_contrastive} vs {keep_plain}");
    }

    #[test]
    fn dead_codes_move_onto_batch_encodings() {
        let data = two_arm_corridor(2);
        let config =
            TokenizerConfig { codebook_size: Some(4), norm_coef: Some([45.0, 45.0]), window: 20, batch_size: 256, ..TokenizerConfig::default() };
        let mut rng = rng_from_seed(1);
        let xy = data.observations().data().to_vec();
        let mut tokenizer = Tokenizer::new(config.clone(), &xy, &mut rng).unwrap();
        // Code 3 far from every encoding, with no assignments on record: dead.
        tokenizer.codebook[24..32].fill(100.0);
        tokenizer.cluster_size[3] = 0.0;
        let mut batch = TripletBatch::default();
        TripletSampler::new(&data, &config).unwrap().sample(256, &mut rng, &mut batch);
        let metrics = tokenizer.update(&batch, &mut rng).unwrap();
        let replaced = metrics.iter().find(|(k, _)| k == "tokenizer/codes_replaced").unwrap().1;
        assert!(replaced >= 1.0, "{metrics:?}");
        assert!(tokenizer.codebook[24..32].iter().all(|v| v.abs() < 10.0), "{:?}", &tokenizer.codebook[24..32]);
        assert_eq!(tokenizer.cluster_size[3], 1.0);
    }

    #[test]
    fn nearest_codes_pick_the_closest_entry() {
        let codebook = [0.0, 0.0, 10.0, 0.0, 0.0, 10.0];
        assert_eq!(nearest_codes(&[9.0, 1.0, 1.0, 8.0, -1.0, -1.0], &codebook, 2), vec![1, 2, 0]);
    }
}
