//! An encoder-decoder transformer over token sequences (Vaswani et al. 2017, as
//! `torch.nn.Transformer` builds it: post-norm layers, ReLU feed-forward, dropout on every
//! residual branch), composed of candle tensor ops.
//!
//! Each weight is its own [`Var`] (views of one flat `Var` would make every backward pass add a
//! zero-padded copy of the whole parameter vector per weight: that was most of a step). LayerNorm is written out in tensor ops: candle-nn's `LayerNorm::forward` has no
//! backward pass, so the layers under it would silently learn nothing (see
//! `notes/rust-crates-and-speed.md`). Weights are drawn from waymark's seeded RNG
//! (variance-scaling, fan_avg, uniform; torch uses Xavier-uniform for attention projections,
//! the same rule), and dropout masks too.
//!
//! Differences from torch's layers: dropout is not applied to the attention weights (only to
//! the branch outputs, the feed-forward hidden layer and the embeddings), and positions are
//! encoded by the fixed sinusoids of the original paper.

use candle_core::{D, DType, Device, Tensor, Var};
use rand::RngExt;
use serde::{Deserialize, Serialize};
use waymark_base::rng::WaymarkRng;

use super::{NnError, init};

/// The transformer's shape; defaults are QPHIL's planner (paper's "Transformer
/// hyper-parameters" table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TransformerConfig {
    /// Embedding (model) width (128).
    pub d_model: usize,
    /// Attention heads per layer (4).
    pub heads: usize,
    /// Hidden width of each feed-forward block (128).
    pub feed_forward: usize,
    /// Encoder layers (4).
    pub encoder_layers: usize,
    /// Decoder layers (4).
    pub decoder_layers: usize,
    /// Dropout probability while training (0.2).
    pub dropout: f64,
    /// Longest sequence the positional encoding covers (128).
    pub max_len: usize,
}

impl Default for TransformerConfig {
    fn default() -> TransformerConfig {
        TransformerConfig { d_model: 128, heads: 4, feed_forward: 128, encoder_layers: 4, decoder_layers: 4, dropout: 0.2, max_len: 128 }
    }
}

/// One weight: its index in the parameter list and its shape.
#[derive(Clone, Copy, Debug)]
struct Slot {
    index: usize,
    rows: usize,
    cols: usize,
}

#[derive(Clone, Debug)]
struct Linear {
    weight: Slot,
    bias: Slot,
}

#[derive(Clone, Debug)]
struct Norm {
    gamma: Slot,
    beta: Slot,
}

#[derive(Clone, Debug)]
struct Attention {
    query: Linear,
    key: Linear,
    value: Linear,
    out: Linear,
}

#[derive(Clone, Debug)]
struct FeedForward {
    hidden: Linear,
    out: Linear,
}

#[derive(Clone, Debug)]
struct EncoderLayer {
    attention: Attention,
    norm1: Norm,
    feed_forward: FeedForward,
    norm2: Norm,
}

#[derive(Clone, Debug)]
struct DecoderLayer {
    self_attention: Attention,
    norm1: Norm,
    cross_attention: Attention,
    norm2: Norm,
    feed_forward: FeedForward,
    norm3: Norm,
}

/// Lays out parameters and draws their initial values.
struct Builder<'a> {
    values: Vec<Vec<f32>>,
    shapes: Vec<(usize, usize)>,
    rng: &'a mut WaymarkRng,
}

impl Builder<'_> {
    fn slot(&mut self, rows: usize, cols: usize, fill: impl FnOnce(&mut [f32], &mut WaymarkRng)) -> Slot {
        let mut values = vec![0.0; rows * cols];
        fill(&mut values, self.rng);
        self.values.push(values);
        self.shapes.push((rows, cols));
        Slot { index: self.values.len() - 1, rows, cols }
    }

    fn linear(&mut self, fan_in: usize, fan_out: usize) -> Linear {
        let weight = self.slot(fan_in, fan_out, |w, rng| init::variance_scaling_uniform(w, fan_in, fan_out, 1.0, rng));
        let bias = self.slot(1, fan_out, |_, _| {});
        Linear { weight, bias }
    }

    fn norm(&mut self, width: usize) -> Norm {
        Norm { gamma: self.slot(1, width, |g, _| g.fill(1.0)), beta: self.slot(1, width, |_, _| {}) }
    }

    fn attention(&mut self, d: usize) -> Attention {
        Attention { query: self.linear(d, d), key: self.linear(d, d), value: self.linear(d, d), out: self.linear(d, d) }
    }

    fn feed_forward(&mut self, d: usize, hidden: usize) -> FeedForward {
        FeedForward { hidden: self.linear(d, hidden), out: self.linear(hidden, d) }
    }
}

/// A token-sequence transformer: `src` tokens -> encoder memory; `tgt` tokens + memory ->
/// next-token logits at every `tgt` position (causal).
#[derive(Clone, Debug)]
pub struct Transformer {
    config: TransformerConfig,
    vocab: usize,
    params: Vec<Var>,
    embedding: Slot,
    encoder: Vec<EncoderLayer>,
    decoder: Vec<DecoderLayer>,
    output: Linear,
    positions: Tensor,
}

/// Whether a forward pass trains (dropout on, drawn from the RNG) or evaluates.
pub enum Mode<'a> {
    Train(&'a mut WaymarkRng),
    Eval,
}

impl Transformer {
    pub fn new(config: TransformerConfig, vocab: usize, rng: &mut WaymarkRng) -> Result<Transformer, NnError> {
        let (d, ff) = (config.d_model, config.feed_forward);
        if d == 0 || config.heads == 0 || !d.is_multiple_of(config.heads) {
            return Err(NnError::Shape(format!("d_model {d} must be a positive multiple of heads {}", config.heads)));
        }
        let mut b = Builder { values: Vec::new(), shapes: Vec::new(), rng };
        // torch's nn.Embedding draws N(0, 1); the embeddings are scaled by sqrt(d) in forward.
        let embedding = b.slot(vocab, d, |w, rng| init::variance_scaling_uniform(w, d, d, 1.0, rng));
        let encoder = (0..config.encoder_layers)
            .map(|_| EncoderLayer { attention: b.attention(d), norm1: b.norm(d), feed_forward: b.feed_forward(d, ff), norm2: b.norm(d) })
            .collect();
        let decoder = (0..config.decoder_layers)
            .map(|_| DecoderLayer {
                self_attention: b.attention(d),
                norm1: b.norm(d),
                cross_attention: b.attention(d),
                norm2: b.norm(d),
                feed_forward: b.feed_forward(d, ff),
                norm3: b.norm(d),
            })
            .collect();
        let output = b.linear(d, vocab);
        let params = b
            .values
            .into_iter()
            .zip(b.shapes)
            .map(|(values, shape)| Var::from_tensor(&Tensor::from_vec(values, shape, &Device::Cpu)?))
            .collect::<candle_core::Result<Vec<Var>>>()?;
        let positions = sinusoids(config.max_len, d)?;
        Ok(Transformer { config, vocab, params, embedding, encoder, decoder, output, positions })
    }

    pub fn config(&self) -> &TransformerConfig {
        &self.config
    }

    pub fn vocab(&self) -> usize {
        self.vocab
    }

    /// Every weight, named `{prefix}.{index}` (for the optimiser and checkpoints).
    pub fn params(&self, prefix: &str) -> Vec<(String, Var)> {
        self.params.iter().enumerate().map(|(i, v)| (format!("{prefix}.{i}"), v.clone())).collect()
    }

    fn weight(&self, s: Slot) -> Result<Tensor, NnError> {
        debug_assert_eq!(self.params[s.index].dims(), [s.rows, s.cols]);
        Ok(self.params[s.index].as_tensor().clone())
    }

    /// `x W + b` for `x` of shape `(batch, len, in)`.
    fn linear(&self, l: &Linear, x: &Tensor) -> Result<Tensor, NnError> {
        let (b, t, fan_in) = x.dims3()?;
        let y = x.reshape((b * t, fan_in))?.matmul(&self.weight(l.weight)?)?.broadcast_add(&self.weight(l.bias)?)?;
        Ok(y.reshape((b, t, l.weight.cols))?)
    }

    /// LayerNorm over the last dimension (eps 1e-5, torch's default).
    fn norm(&self, n: &Norm, x: &Tensor) -> Result<Tensor, NnError> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let centred = x.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        let normed = centred.broadcast_div(&(var + 1e-5)?.sqrt()?)?;
        let (gamma, beta) = (self.weight(n.gamma)?.flatten_all()?, self.weight(n.beta)?.flatten_all()?);
        Ok(normed.broadcast_mul(&gamma)?.broadcast_add(&beta)?)
    }

    fn dropout(&self, x: Tensor, mode: &mut Mode<'_>) -> Result<Tensor, NnError> {
        let p = self.config.dropout;
        match mode {
            Mode::Train(rng) if p > 0.0 => {
                let keep = 1.0 - p;
                let mask: Vec<f32> = (0..x.elem_count()).map(|_| if rng.random::<f64>() < keep { (1.0 / keep) as f32 } else { 0.0 }).collect();
                Ok(x.mul(&Tensor::from_vec(mask, x.shape(), &Device::Cpu)?)?)
            }
            _ => Ok(x),
        }
    }

    /// Multi-head attention of `queries` `(b, tq, d)` over `keys` `(b, tk, d)`; `mask` is
    /// added to the scores (`(tq, tk)` or `(b, 1, tq, tk)`, `-1e9` where attention is barred).
    fn attention(&self, a: &Attention, queries: &Tensor, keys: &Tensor, mask: Option<&Tensor>) -> Result<Tensor, NnError> {
        let (b, tq, d) = queries.dims3()?;
        let tk = keys.dim(1)?;
        let h = self.config.heads;
        let dh = d / h;
        let split = |x: Tensor, t: usize| -> candle_core::Result<Tensor> { x.reshape((b, t, h, dh))?.transpose(1, 2)?.contiguous() };
        let q = split(self.linear(&a.query, queries)?, tq)?;
        let k = split(self.linear(&a.key, keys)?, tk)?;
        let v = split(self.linear(&a.value, keys)?, tk)?;
        let mut scores = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? / (dh as f64).sqrt())?;
        if let Some(mask) = mask {
            scores = scores.broadcast_add(mask)?;
        }
        let weights = softmax_last(&scores)?;
        let context = weights.matmul(&v)?.transpose(1, 2)?.contiguous()?.reshape((b, tq, d))?;
        self.linear(&a.out, &context)
    }

    fn feed_forward(&self, f: &FeedForward, x: &Tensor, mode: &mut Mode<'_>) -> Result<Tensor, NnError> {
        let hidden = self.linear(&f.hidden, x)?.relu()?;
        let hidden = self.dropout(hidden, mode)?;
        self.linear(&f.out, &hidden)
    }

    /// Token embeddings (scaled by sqrt(d)) plus positions, with dropout.
    fn embed(&self, tokens: &[Vec<u32>], len: usize, mode: &mut Mode<'_>) -> Result<Tensor, NnError> {
        if len > self.config.max_len {
            return Err(NnError::Shape(format!("a sequence of {len} tokens is longer than max_len {}", self.config.max_len)));
        }
        let b = tokens.len();
        let ids: Vec<u32> = tokens.iter().flat_map(|row| (0..len).map(move |i| row.get(i).copied().unwrap_or(0))).collect();
        if let Some(bad) = ids.iter().find(|&&t| t as usize >= self.vocab) {
            return Err(NnError::Shape(format!("token {bad} is outside the vocabulary of {}", self.vocab)));
        }
        let ids = Tensor::from_vec(ids, b * len, &Device::Cpu)?;
        let table = self.weight(self.embedding)?;
        let d = self.config.d_model;
        let x = (table.index_select(&ids, 0)?.reshape((b, len, d))? * (d as f64).sqrt())?;
        let x = x.broadcast_add(&self.positions.narrow(0, 0, len)?)?;
        self.dropout(x, mode)
    }

    /// Next-token logits `(b, tgt_len, vocab)` for a batch of `src` and `tgt` sequences.
    /// Shorter rows are padded; `pad_mask` positions (`tgt` entries past a row's length) are
    /// barred as keys, and their outputs are meaningless (callers drop them from the loss).
    pub fn forward(&self, src: &[Vec<u32>], tgt: &[Vec<u32>], mode: &mut Mode<'_>) -> Result<Tensor, NnError> {
        if src.len() != tgt.len() || src.is_empty() {
            return Err(NnError::Shape(format!("{} source and {} target rows", src.len(), tgt.len())));
        }
        let src_len = src.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let tgt_len = tgt.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let src_pad = padding_mask(src, src_len)?;
        let tgt_mask = causal_mask(tgt_len)?.broadcast_add(&padding_mask(tgt, tgt_len)?)?;

        let mut memory = self.embed(src, src_len, mode)?;
        for layer in &self.encoder {
            let attended = self.attention(&layer.attention, &memory, &memory, Some(&src_pad))?;
            memory = self.norm(&layer.norm1, &(&memory + self.dropout(attended, mode)?)?)?;
            let fed = self.feed_forward(&layer.feed_forward, &memory, mode)?;
            memory = self.norm(&layer.norm2, &(&memory + self.dropout(fed, mode)?)?)?;
        }
        let mut x = self.embed(tgt, tgt_len, mode)?;
        for layer in &self.decoder {
            let attended = self.attention(&layer.self_attention, &x, &x, Some(&tgt_mask))?;
            x = self.norm(&layer.norm1, &(&x + self.dropout(attended, mode)?)?)?;
            let crossed = self.attention(&layer.cross_attention, &x, &memory, Some(&src_pad))?;
            x = self.norm(&layer.norm2, &(&x + self.dropout(crossed, mode)?)?)?;
            let fed = self.feed_forward(&layer.feed_forward, &x, mode)?;
            x = self.norm(&layer.norm3, &(&x + self.dropout(fed, mode)?)?)?;
        }
        self.linear(&self.output, &x)
    }
}

/// The sinusoidal position table `(max_len, d)`.
fn sinusoids(max_len: usize, d: usize) -> Result<Tensor, NnError> {
    let mut table = vec![0f32; max_len * d];
    for pos in 0..max_len {
        for i in 0..d {
            let rate = 1.0 / 10000f64.powf((2 * (i / 2)) as f64 / d as f64);
            let angle = pos as f64 * rate;
            table[pos * d + i] = if i % 2 == 0 { angle.sin() } else { angle.cos() } as f32;
        }
    }
    Ok(Tensor::from_vec(table, (max_len, d), &Device::Cpu)?)
}

/// `-1e9` above the diagonal: position `i` attends to `0..=i`.
fn causal_mask(len: usize) -> Result<Tensor, NnError> {
    let values: Vec<f32> = (0..len * len).map(|k| if k % len > k / len { -1e9 } else { 0.0 }).collect();
    Ok(Tensor::from_vec(values, (len, len), &Device::Cpu)?)
}

/// `(b, 1, 1, len)`: `-1e9` at key positions past each row's length.
fn padding_mask(rows: &[Vec<u32>], len: usize) -> Result<Tensor, NnError> {
    let values: Vec<f32> = rows.iter().flat_map(|row| (0..len).map(move |i| if i < row.len().max(1) { 0.0 } else { -1e9 })).collect();
    Ok(Tensor::from_vec(values, (rows.len(), 1, 1, len), &Device::Cpu)?)
}

/// Softmax over the last dimension, from differentiable ops (the max is a constant shift).
pub fn softmax_last(x: &Tensor) -> Result<Tensor, NnError> {
    let shifted = x.broadcast_sub(&x.detach().max_keepdim(D::Minus1)?)?;
    let e = shifted.exp()?;
    Ok(e.broadcast_div(&e.sum_keepdim(D::Minus1)?)?)
}

/// Log-softmax over the last dimension.
pub fn log_softmax_last(x: &Tensor) -> Result<Tensor, NnError> {
    let shifted = x.broadcast_sub(&x.detach().max_keepdim(D::Minus1)?)?;
    Ok(shifted.broadcast_sub(&shifted.exp()?.sum_keepdim(D::Minus1)?.log()?)?)
}

/// Mean cross-entropy of `logits` `(b, t, vocab)` against `targets` (`None` = not counted).
pub fn cross_entropy(logits: &Tensor, targets: &[Vec<Option<u32>>]) -> Result<Tensor, NnError> {
    let (b, t, vocab) = logits.dims3()?;
    let mut picks = vec![0f32; b * t * vocab];
    let mut count = 0usize;
    for (r, row) in targets.iter().enumerate() {
        for (i, target) in row.iter().enumerate().take(t) {
            if let Some(k) = target {
                picks[(r * t + i) * vocab + *k as usize] = 1.0;
                count += 1;
            }
        }
    }
    if count == 0 {
        return Err(NnError::Shape("cross_entropy needs at least one target".into()));
    }
    let picks = Tensor::from_vec(picks, (b, t, vocab), &Device::Cpu)?.to_dtype(DType::F32)?;
    Ok((log_softmax_last(logits)?.mul(&picks)?.sum_all()? * (-1.0 / count as f64))?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_base::rng::rng_from_seed;

    fn small() -> TransformerConfig {
        TransformerConfig { d_model: 16, heads: 2, feed_forward: 16, encoder_layers: 1, decoder_layers: 1, dropout: 0.0, max_len: 8 }
    }

    #[test]
    fn decoder_outputs_do_not_see_later_tokens_or_padding() {
        let t = Transformer::new(small(), 6, &mut rng_from_seed(0)).unwrap();
        let at = |src: Vec<u32>, tgt: Vec<Vec<u32>>| -> Vec<Vec<Vec<f32>>> {
            t.forward(&vec![src; tgt.len()], &tgt, &mut Mode::Eval).unwrap().to_vec3().unwrap()
        };
        let out = at(vec![5], vec![vec![1, 2, 3], vec![1, 2, 4], vec![1, 2]]);
        // Positions 0 and 1 are the same whatever follows, or when nothing does.
        for row in &out[1..] {
            for (pos, (first, other)) in out[0].iter().zip(row).take(2).enumerate() {
                for (a, b) in first.iter().zip(other) {
                    assert!((a - b).abs() < 1e-5, "pos {pos}: {a} vs {b}");
                }
            }
        }
        assert!(out[0][2].iter().zip(&out[1][2]).any(|(a, b)| (a - b).abs() > 1e-4));
        // The source conditions the output.
        let other = at(vec![4], vec![vec![1, 2, 3]]);
        assert!(out[0][0].iter().zip(&other[0][0]).any(|(a, b)| (a - b).abs() > 1e-4));
    }

    #[test]
    fn cross_entropy_is_the_mean_negative_log_likelihood() {
        let logits = Tensor::from_vec(vec![0f32, 0.0, 0.0, 2f32.ln(), 0.0, 0.0], (1, 2, 3), &Device::Cpu).unwrap();
        let loss = cross_entropy(&logits, &[vec![Some(1), Some(0)]]).unwrap().to_scalar::<f32>().unwrap();
        let expected = (3f32.ln() + (4f32.ln() - 2f32.ln())) / 2.0;
        assert!((loss - expected).abs() < 1e-5, "{loss} vs {expected}");
    }

    #[test]
    fn every_weight_receives_a_gradient() {
        let t = Transformer::new(small(), 6, &mut rng_from_seed(0)).unwrap();
        // Two source tokens: over a single key, attention weights are 1 whatever the query and
        // key projections, which then get no gradient.
        let logits = t.forward(&[vec![5, 1], vec![4, 0]], &[vec![1, 2, 3], vec![2, 3]], &mut Mode::Train(&mut rng_from_seed(1))).unwrap();
        let loss = cross_entropy(&logits, &[vec![Some(2), Some(3), Some(0)], vec![Some(3), Some(1), None]]).unwrap();
        let grads = loss.backward().unwrap();
        for (name, var) in t.params("p") {
            let g: Vec<f32> = grads.get(&var).unwrap_or_else(|| panic!("{name} got no gradient")).flatten_all().unwrap().to_vec1().unwrap();
            assert!(g.iter().any(|v| v.abs() > 0.0), "{name} got a zero gradient");
        }
    }
}
