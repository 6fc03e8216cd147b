//! QPHIL's plan generator `pi_plan` (paper §3.3, `L_plan`): a transformer that, given the goal
//! landmark and the landmarks visited so far, predicts the next landmark, or the end of the
//! plan.
//!
//! The encoder reads the goal token; the decoder reads the history `eta(tau_<=t)` and is
//! trained by teacher forcing. A training example is a cleaned sequence `w_0 .. w_n` cut at a
//! goal index `j` drawn uniformly from `1..=n` (any future landmark is a goal in `L_plan`):
//! input `w_0 .. w_j`, targets `w_1 .. w_j, EOS`, so the planner also learns to stop once the
//! goal landmark is the last one visited. The Markov ablation (`markov = true`) sees only the
//! current landmark: one input token `w_t`, target `w_{t+1}` or EOS when `t = j`.

use rand::RngExt;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use waymark_base::rng::WaymarkRng;

use super::sequences::Token;
use waymark_learn::agent::{AgentError, Metrics, gradient_step};
use waymark_learn::nn::transformer::{Mode, Transformer, TransformerConfig, cross_entropy, softmax_last};
use waymark_learn::nn::{Adam, AdamConfig};

/// The planner's settings; defaults are the paper's ("Transformer hyper-parameters").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    pub transformer: TransformerConfig,
    /// Adam, lr 1e-5.
    pub optimizer: AdamConfig,
    /// Sequences per batch (64).
    pub batch_size: usize,
    /// Passes over the training sequences without stitching (2500).
    pub epochs: usize,
    /// Passes when the sequences are stitched (250: there are many more of them).
    pub epochs_stitched: usize,
    /// Fraction of sequences held out for the validation loss (0.05: the paper's 0.95 split).
    pub validation_fraction: f64,
    /// Sampling temperature of plans (0.9); 0 takes the most likely token.
    pub temperature: f64,
    /// The Markov ablation: condition on the current landmark only, not the history.
    pub markov: bool,
}

impl Default for PlannerConfig {
    fn default() -> PlannerConfig {
        PlannerConfig {
            transformer: TransformerConfig::default(),
            optimizer: AdamConfig { lr: 1e-5, ..AdamConfig::default() },
            batch_size: 64,
            epochs: 2500,
            epochs_stitched: 250,
            validation_fraction: 0.05,
            temperature: 0.9,
            markov: false,
        }
    }
}

/// One teacher-forcing example.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanExample {
    pub goal: Token,
    pub input: Vec<Token>,
    pub targets: Vec<Token>,
}

/// The plan generator.
pub struct Planner {
    config: PlannerConfig,
    landmarks: usize,
    transformer: Transformer,
    optimizer: Adam,
}

/// `L_plan` on a batch: the mean cross-entropy of the next-token predictions.
pub fn plan_loss(planner: &Planner, examples: &[PlanExample], mode: &mut Mode<'_>) -> Result<(candle_core::Tensor, f64), AgentError> {
    let src: Vec<Vec<u32>> = examples.iter().map(|e| vec![e.goal]).collect();
    let tgt: Vec<Vec<u32>> = examples.iter().map(|e| e.input.clone()).collect();
    let logits = planner.transformer.forward(&src, &tgt, mode)?;
    let targets: Vec<Vec<Option<u32>>> = examples.iter().map(|e| e.targets.iter().map(|&t| Some(t)).collect()).collect();
    let loss = cross_entropy(&logits, &targets)?;
    // Next-token accuracy of the most likely token.
    let values: Vec<Vec<Vec<f32>>> = logits.detach().to_vec3()?;
    let (mut right, mut total) = (0usize, 0usize);
    for (row, e) in values.iter().zip(examples) {
        for (pos, &target) in e.targets.iter().enumerate() {
            total += 1;
            right += usize::from(argmax(&row[pos]) == target as usize);
        }
    }
    Ok((loss, right as f64 / total.max(1) as f64))
}

fn argmax(v: &[f32]) -> usize {
    v.iter().enumerate().fold((0, f32::NEG_INFINITY), |best, (i, &x)| if x > best.1 { (i, x) } else { best }).0
}

impl Planner {
    /// A planner over `landmarks` tokens (the vocabulary adds the end-of-plan token).
    pub fn new(config: PlannerConfig, landmarks: usize, rng: &mut WaymarkRng) -> Result<Planner, AgentError> {
        let transformer = Transformer::new(config.transformer.clone(), landmarks + 1, rng)?;
        let optimizer = Adam::new(config.optimizer.clone(), transformer.params("planner"));
        Ok(Planner { config, landmarks, transformer, optimizer })
    }

    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The end-of-plan token.
    pub fn eos(&self) -> Token {
        self.landmarks as Token
    }

    /// A teacher-forcing example from `sequence` (at least two tokens), its goal drawn from `rng`.
    pub fn example(&self, sequence: &[Token], rng: &mut WaymarkRng) -> PlanExample {
        let j = rng.random_range(1..sequence.len());
        let goal = sequence[j];
        let max_len = self.config.transformer.max_len;
        if self.config.markov {
            let t = rng.random_range(0..=j);
            let next = if t == j { self.eos() } else { sequence[t + 1] };
            return PlanExample { goal, input: vec![sequence[t]], targets: vec![next] };
        }
        // Histories longer than the model's window keep their last max_len tokens.
        let start = (j + 1).saturating_sub(max_len);
        let input = sequence[start..=j].to_vec();
        let mut targets = sequence[start + 1..=j].to_vec();
        targets.push(self.eos());
        PlanExample { goal, input, targets }
    }

    /// One gradient step on `examples`; returns loss and next-token accuracy.
    pub fn update(&mut self, examples: &[PlanExample], rng: &mut WaymarkRng) -> Result<Metrics, AgentError> {
        let (loss, accuracy) = plan_loss(self, examples, &mut Mode::Train(rng))?;
        let mut metrics = vec![("planner/loss".to_string(), f64::from(loss.to_scalar::<f32>()?)), ("planner/accuracy".to_string(), accuracy)];
        // One norm over all the weights, not one per weight.
        let norms = gradient_step(&mut self.optimizer, &loss)?;
        metrics.push(("planner/grad_norm".to_string(), norms.iter().map(|(_, n)| n * n).sum::<f64>().sqrt()));
        Ok(metrics)
    }

    /// Loss and accuracy without dropout or update.
    pub fn validate(&self, examples: &[PlanExample]) -> Result<Metrics, AgentError> {
        let (loss, accuracy) = plan_loss(self, examples, &mut Mode::Eval)?;
        Ok(vec![("planner/loss".to_string(), f64::from(loss.to_scalar::<f32>()?)), ("planner/accuracy".to_string(), accuracy)])
    }

    /// One epoch over `sequences` in a shuffled order; returns the epoch's mean metrics.
    pub fn train_epoch(&mut self, sequences: &[Vec<Token>], rng: &mut WaymarkRng) -> Result<Metrics, AgentError> {
        let mut order: Vec<usize> = (0..sequences.len()).collect();
        order.shuffle(rng);
        let mut sums: Vec<(String, f64)> = Vec::new();
        let mut batches = 0;
        for chunk in order.chunks(self.config.batch_size.max(1)) {
            let examples: Vec<PlanExample> = chunk.iter().map(|&i| self.example(&sequences[i], rng)).collect();
            let metrics = self.update(&examples, rng)?;
            if sums.is_empty() {
                sums = metrics.iter().map(|(k, _)| (k.clone(), 0.0)).collect();
            }
            for ((_, sum), (_, v)) in sums.iter_mut().zip(&metrics) {
                *sum += v;
            }
            batches += 1;
        }
        Ok(sums.into_iter().map(|(k, s)| (k, s / batches.max(1) as f64)).collect())
    }

    /// Plans for several episodes at once: for each goal landmark and history (at least one
    /// token), the landmarks to visit next, up to the end token (not included) or until the
    /// history reaches `max_len`. `temperature` 0 takes the most likely token.
    pub fn plan(&self, goals: &[Token], histories: &[Vec<Token>], temperature: f64, rng: &mut WaymarkRng) -> Result<Vec<Vec<Token>>, AgentError> {
        let max_len = self.config.transformer.max_len;
        let mut contexts: Vec<Vec<Token>> = histories
            .iter()
            .map(|h| if self.config.markov { h.last().map(|&t| vec![t]).unwrap_or_default() } else { h[h.len().saturating_sub(max_len)..].to_vec() })
            .collect();
        if contexts.iter().any(Vec::is_empty) {
            return Err(AgentError::Invalid("a plan needs at least the current landmark in its history".into()));
        }
        let mut plans: Vec<Vec<Token>> = vec![Vec::new(); goals.len()];
        let mut open: Vec<usize> = (0..goals.len()).collect();
        while !open.is_empty() {
            let src: Vec<Vec<u32>> = open.iter().map(|&i| vec![goals[i]]).collect();
            let tgt: Vec<Vec<u32>> = open.iter().map(|&i| contexts[i].clone()).collect();
            let logits = self.transformer.forward(&src, &tgt, &mut Mode::Eval)?;
            let probs: Vec<Vec<Vec<f32>>> = if temperature > 0.0 { softmax_last(&(logits / temperature)?)?.to_vec3()? } else { logits.to_vec3()? };
            let mut still_open = Vec::new();
            for (row, &i) in open.iter().enumerate() {
                let last = &probs[row][contexts[i].len() - 1];
                let next = if temperature > 0.0 { sample(last, rng) } else { argmax(last) } as Token;
                if next == self.eos() {
                    continue;
                }
                plans[i].push(next);
                if self.config.markov {
                    contexts[i] = vec![next];
                } else {
                    contexts[i].push(next);
                }
                let full = plans[i].len() + histories[i].len() >= max_len;
                if !full {
                    still_open.push(i);
                }
            }
            open = still_open;
        }
        Ok(plans)
    }

    /// Every tensor of the planner, for checkpoints.
    pub fn state(&self) -> Result<Vec<(String, candle_core::Tensor)>, AgentError> {
        waymark_learn::agent::checkpoint_tensors(&self.transformer.params("planner"), &self.optimizer)
    }

    pub fn load_state(&mut self, tensors: &std::collections::HashMap<String, candle_core::Tensor>) -> Result<(), AgentError> {
        waymark_learn::agent::load_checkpoint(&self.transformer.params("planner"), &mut self.optimizer, tensors)
    }
}

fn sample(probs: &[f32], rng: &mut WaymarkRng) -> usize {
    let u: f32 = rng.random::<f32>() * probs.iter().sum::<f32>();
    let mut acc = 0.0;
    for (i, &p) in probs.iter().enumerate() {
        acc += p;
        if u < acc {
            return i;
        }
    }
    probs.len() - 1
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_base::rng::rng_from_seed;

    /// Shortest paths between every pair of nodes of a small tree (unique paths):
    ///   0 - 1 - 2 - 3
    ///       |
    ///       4 - 5
    fn tree_paths() -> Vec<Vec<Token>> {
        let edges = [(0, 1), (1, 2), (2, 3), (1, 4), (4, 5)];
        let n = 6;
        let neighbours = |a: Token| {
            edges.iter().filter_map(move |&(x, y)| {
                if x == a {
                    Some(y)
                } else if y == a {
                    Some(x)
                } else {
                    None
                }
            })
        };
        let mut paths = Vec::new();
        for start in 0..n {
            // Depth-first from start; every reached node gives the path to it.
            let mut stack = vec![vec![start]];
            while let Some(path) = stack.pop() {
                let last = *path.last().unwrap();
                if path.len() > 1 {
                    paths.push(path.clone());
                }
                for next in neighbours(last) {
                    if !path.contains(&next) {
                        let mut longer = path.clone();
                        longer.push(next);
                        stack.push(longer);
                    }
                }
            }
        }
        paths
    }

    fn small() -> PlannerConfig {
        PlannerConfig {
            transformer: TransformerConfig {
                d_model: 32,
                heads: 2,
                feed_forward: 32,
                encoder_layers: 1,
                decoder_layers: 2,
                dropout: 0.0,
                max_len: 16,
            },
            optimizer: AdamConfig { lr: 3e-3, ..AdamConfig::default() },
            batch_size: 32,
            ..PlannerConfig::default()
        }
    }

    #[test]
    fn the_planner_learns_a_token_graph_perfectly() {
        let paths = tree_paths();
        assert_eq!(paths.len(), 30);
        let mut rng = rng_from_seed(0);
        let mut planner = Planner::new(small(), 6, &mut rng).unwrap();
        for _ in 0..150 {
            planner.train_epoch(&paths, &mut rng).unwrap();
        }
        // Every (goal, history) of every path: all next tokens right, EOS at the goal.
        let examples: Vec<PlanExample> = paths
            .iter()
            .map(|p| PlanExample { goal: *p.last().unwrap(), input: p.clone(), targets: p[1..].iter().copied().chain([6]).collect() })
            .collect();
        let metrics = planner.validate(&examples).unwrap();
        assert_eq!(metrics[1], ("planner/accuracy".to_string(), 1.0), "{metrics:?}");
        // Greedy plans from the start of every path are the path.
        let goals: Vec<Token> = paths.iter().map(|p| *p.last().unwrap()).collect();
        let starts: Vec<Vec<Token>> = paths.iter().map(|p| vec![p[0]]).collect();
        let plans = planner.plan(&goals, &starts, 0.0, &mut rng).unwrap();
        for (path, plan) in paths.iter().zip(&plans) {
            assert_eq!(&path[1..], plan.as_slice());
        }
    }

    #[test]
    fn examples_end_at_the_goal_with_the_end_token() {
        let planner = Planner::new(small(), 6, &mut rng_from_seed(0)).unwrap();
        let mut rng = rng_from_seed(3);
        for _ in 0..20 {
            let e = planner.example(&[0, 1, 2, 3], &mut rng);
            assert_eq!(e.input.len(), e.targets.len());
            assert_eq!(*e.input.last().unwrap(), e.goal);
            assert_eq!(*e.targets.last().unwrap(), 6);
            assert_eq!(&e.input[1..], &e.targets[..e.targets.len() - 1]);
        }
        let markov = Planner::new(PlannerConfig { markov: true, ..small() }, 6, &mut rng_from_seed(0)).unwrap();
        let e = markov.example(&[0, 1, 2, 3], &mut rng);
        assert_eq!(e.input.len(), 1);
    }
}
