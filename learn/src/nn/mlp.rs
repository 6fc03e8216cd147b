//! The MLP every network is made of, as one fused candle op.
//!
//! A network is `hidden` layers of `Dense -> activation [-> LayerNorm]` followed by a linear
//! output layer, the layout of HIQL/OGBench's `MLP`/`LayerNormMLP` plus their output heads
//! (reference §2.2, §2.6). All its parameters live in one flat candle [`Var`]; the forward pass
//! is a [`CustomOp2`] `(x, params) -> y` whose backward pass returns the flat gradient (and the
//! gradient of `x` when `x` is part of the graph). The op keeps the activations it needs for
//! backward, so a step runs one gemm per layer and direction plus one elementwise pass per
//! layer, instead of candle's dozen ops (and allocations) per layer.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp2, Device, Layout, Shape, Storage, Tensor, Var};
use serde::{Deserialize, Serialize};
use waymark_base::rng::WaymarkRng;

use super::kernels::{self, Activation, HiddenCache, HiddenGrads, HiddenParams, HiddenSaved, Operand};
use super::{NnError, init};

/// The shape of an MLP.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpSpec {
    pub input: usize,
    /// Widths of the hidden layers.
    pub hidden: Vec<usize>,
    pub output: usize,
    pub activation: Activation,
    /// LayerNorm after each hidden activation (value and representation nets; not actors).
    pub layer_norm: bool,
    /// Variance-scaling factor of the output layer's init (1 for value nets, 0.01 for policy
    /// mean heads as in HIQL).
    pub output_init_scale: f64,
}

/// Offsets of one layer's parameters in the flat vector.
#[derive(Clone, Debug)]
struct LayerSlots {
    fan_in: usize,
    width: usize,
    weight: usize,
    bias: usize,
    /// `(gamma, beta)` offsets for hidden layers with LayerNorm.
    norm: Option<(usize, usize)>,
}

impl MlpSpec {
    fn layers(&self) -> Vec<LayerSlots> {
        let mut slots = Vec::new();
        let mut offset = 0;
        let mut fan_in = self.input;
        let widths = self.hidden.iter().copied().chain(std::iter::once(self.output));
        let last = self.hidden.len();
        for (index, width) in widths.enumerate() {
            let weight = offset;
            let bias = weight + fan_in * width;
            offset = bias + width;
            let norm = (self.layer_norm && index < last).then(|| {
                let gamma = offset;
                offset += 2 * width;
                (gamma, gamma + width)
            });
            slots.push(LayerSlots { fan_in, width, weight, bias, norm });
            fan_in = width;
        }
        slots
    }

    /// Number of parameters.
    pub fn num_params(&self) -> usize {
        let layers = self.layers();
        let last = layers.last().expect("an MLP has an output layer");
        last.bias + last.width
    }

    /// Named views of the flat vector, `("layer{i}.weight", offset, shape)`, for checkpoints
    /// that tools other than waymark can read.
    pub fn param_names(&self) -> Vec<(String, usize, Vec<usize>)> {
        let mut names = Vec::new();
        for (i, l) in self.layers().iter().enumerate() {
            names.push((format!("layer{i}.weight"), l.weight, vec![l.fan_in, l.width]));
            names.push((format!("layer{i}.bias"), l.bias, vec![l.width]));
            if let Some((gamma, beta)) = l.norm {
                names.push((format!("layer{i}.norm.scale"), gamma, vec![l.width]));
                names.push((format!("layer{i}.norm.bias"), beta, vec![l.width]));
            }
        }
        names
    }

    /// Fresh parameters: variance scaling (scale 1, fan_avg, uniform) for hidden weights,
    /// `output_init_scale` for the output layer, zero biases, LayerNorm scale 1 and bias 0.
    pub fn init_params(&self, rng: &mut WaymarkRng) -> Vec<f32> {
        let layers = self.layers();
        let mut params = vec![0.0f32; self.num_params()];
        for (i, l) in layers.iter().enumerate() {
            let scale = if i + 1 == layers.len() { self.output_init_scale } else { 1.0 };
            init::variance_scaling_uniform(&mut params[l.weight..l.bias], l.fan_in, l.width, scale, rng);
            if let Some((gamma, _)) = l.norm {
                params[gamma..gamma + l.width].fill(1.0);
            }
        }
        params
    }
}

/// An MLP: its spec, its flat parameter [`Var`], and the activation buffers its passes reuse.
#[derive(Clone, Debug)]
pub struct Mlp {
    spec: Arc<MlpSpec>,
    params: Var,
    pool: BufferPool,
}

/// Buffers handed from one forward/backward pass to the next, so a training step neither
/// allocates nor zeroes its activations (that was 5-7 % of a step).
#[derive(Clone, Debug, Default)]
struct BufferPool(Arc<Mutex<Vec<Vec<f32>>>>);

/// The most buffers a pool keeps: a pass of the deepest MLP here holds about 20 at once. Passes
/// give back only what they took; the bound guards `take`'s scan should one ever not. (The
/// backward pass once gave back candle's output-gradient buffer too: the pool grew by one
/// buffer per pass, and QPHIL slowed from 154 to 53 steps/s over 50k updates.)
const MAX_POOLED: usize = 64;

impl BufferPool {
    /// A buffer of `len` values whose contents are unspecified (callers overwrite them).
    fn take(&self, len: usize) -> Vec<f32> {
        let mut free = self.0.lock().expect("buffer pool lock");
        // The smallest buffer that is long enough, else the longest one (grown below).
        let pick = (0..free.len())
            .filter(|&i| free[i].len() >= len)
            .min_by_key(|&i| free[i].len())
            .or_else(|| (0..free.len()).max_by_key(|&i| free[i].len()));
        let mut buffer = pick.map(|i| free.swap_remove(i)).unwrap_or_default();
        drop(free);
        if buffer.len() >= len {
            buffer.truncate(len);
        } else {
            buffer.resize(len, 0.0);
        }
        buffer
    }

    fn give(&self, buffers: impl IntoIterator<Item = Vec<f32>>) {
        let mut free = self.0.lock().expect("buffer pool lock");
        free.extend(buffers.into_iter().filter(|b| b.capacity() > 0));
        free.truncate(MAX_POOLED);
    }

    #[cfg(test)]
    fn len(&self) -> usize {
        self.0.lock().expect("buffer pool lock").len()
    }
}

impl Mlp {
    pub fn new(spec: MlpSpec, rng: &mut WaymarkRng) -> Result<Mlp, NnError> {
        let params = spec.init_params(rng);
        let n = params.len();
        Ok(Mlp { spec: Arc::new(spec), params: Var::from_tensor(&Tensor::from_vec(params, n, &Device::Cpu)?)?, pool: BufferPool::default() })
    }

    /// An MLP with the given flat parameters (a checkpoint, a target copy).
    pub fn from_params(spec: MlpSpec, params: Tensor) -> Result<Mlp, NnError> {
        if params.dims() != [spec.num_params()] {
            return Err(NnError::Shape(format!("MLP parameters must be ({}), got {:?}", spec.num_params(), params.dims())));
        }
        Ok(Mlp { spec: Arc::new(spec), params: Var::from_tensor(&params)?, pool: BufferPool::default() })
    }

    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// The flat parameter vector, for the optimiser and checkpoints.
    pub fn params(&self) -> &Var {
        &self.params
    }

    /// `y = mlp(x)` for `x` of shape `(batch, input)`, differentiable w.r.t. the parameters
    /// (and `x`).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, NnError> {
        self.check_input(x)?;
        let op = self.op(true);
        Ok(x.apply_op2(self.params.as_tensor(), op)?)
    }

    /// `y = mlp(x)` differentiable w.r.t. `x` only: the parameters are constants (a critic
    /// scoring an actor's actions).
    pub fn forward_frozen(&self, x: &Tensor) -> Result<Tensor, NnError> {
        self.check_input(x)?;
        let op = self.op(true);
        Ok(x.apply_op2(&self.params.as_tensor().detach(), op)?)
    }

    /// `y = mlp(x)` outside the autograd graph (targets, acting).
    pub fn forward_detached(&self, x: &Tensor) -> Result<Tensor, NnError> {
        self.check_input(x)?;
        let op = self.op(false);
        Ok(x.detach().apply_op2_no_bwd(&self.params.as_tensor().detach(), &op)?)
    }

    fn op(&self, keep: bool) -> MlpOp {
        MlpOp { spec: self.spec.clone(), layers: self.spec.layers(), saved: Mutex::new(None), keep, pool: self.pool.clone() }
    }

    fn check_input(&self, x: &Tensor) -> Result<(), NnError> {
        match x.dims() {
            [_, cols] if *cols == self.spec.input => Ok(()),
            dims => Err(NnError::Shape(format!("MLP input must be (batch, {}), got {dims:?}", self.spec.input))),
        }
    }
}

/// Activations the forward pass keeps for backward.
struct Saved {
    /// Input of each layer after the first, `rows x fan_in` (backward reads the batch itself
    /// from the op's argument).
    inputs: Vec<Vec<f32>>,
    /// Per hidden layer: `z`, `tanh` (GELU), `xhat` and `rstd` (LayerNorm).
    hidden: Vec<[Vec<f32>; 4]>,
    rows: usize,
}

struct MlpOp {
    spec: Arc<MlpSpec>,
    layers: Vec<LayerSlots>,
    saved: Mutex<Option<Saved>>,
    /// Keep activations for a backward pass.
    keep: bool,
    pool: BufferPool,
}

/// The contiguous f32 values of a CPU tensor, borrowed for the duration of `f`.
fn with_values<R>(t: &Tensor, what: &str, f: impl FnOnce(&[f32]) -> candle_core::Result<R>) -> candle_core::Result<R> {
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        Storage::Cpu(cpu) => f(contiguous(cpu, layout, what)?),
        _ => candle_core::bail!("{what}: the fused MLP runs on the CPU only"),
    }
}

fn contiguous<'a>(storage: &'a CpuStorage, layout: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    let data = storage.as_slice::<f32>()?;
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("{what} must be contiguous"),
    }
}

impl MlpOp {
    fn hidden_params<'a>(&self, l: &LayerSlots, params: &'a [f32]) -> HiddenParams<'a> {
        HiddenParams {
            bias: &params[l.bias..l.bias + l.width],
            activation: self.spec.activation,
            layer_norm: l.norm.map(|(g, b)| (&params[g..g + l.width], &params[b..b + l.width])),
        }
    }
}

impl CustomOp2 for MlpOp {
    fn name(&self) -> &'static str {
        "waymark-mlp"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous(s1, l1, "MLP input")?;
        let params = contiguous(s2, l2, "MLP parameters")?;
        let rows = l1.dims()[0];
        let gelu = self.spec.activation == Activation::Gelu;
        let last = self.layers.len() - 1;
        let mut inputs: Vec<Vec<f32>> = Vec::with_capacity(last);
        let mut hidden = Vec::with_capacity(last);
        let mut output = Vec::new();
        for (index, l) in self.layers.iter().enumerate() {
            let input: &[f32] = if index == 0 { x } else { &inputs[index - 1] };
            // The output layer writes a fresh vector: candle keeps it as the op's result.
            let mut z = if index == last { vec![0.0f32; rows * l.width] } else { self.pool.take(rows * l.width) };
            let w = &params[l.weight..l.bias];
            kernels::matmul(&mut z, Operand::plain(input), Operand::plain(w), rows, l.fan_in, l.width, false);
            if index == last {
                kernels::add_bias(&mut z, &params[l.bias..l.bias + l.width]);
                output = z;
                break;
            }
            let mut tanh = if gelu { self.pool.take(rows * l.width) } else { Vec::new() };
            let (mut xhat, mut rstd) =
                if l.norm.is_some() { (self.pool.take(rows * l.width), self.pool.take(rows)) } else { (Vec::new(), Vec::new()) };
            let mut out = self.pool.take(rows * l.width);
            let saved = HiddenSaved { z: &mut z, tanh: &mut tanh, xhat: &mut xhat, rstd: &mut rstd };
            kernels::hidden_forward(self.hidden_params(l, params), l.width, saved, &mut out);
            hidden.push([z, tanh, xhat, rstd]);
            inputs.push(out);
        }
        if self.keep {
            *self.saved.lock().expect("MLP cache lock") = Some(Saved { inputs, hidden, rows });
        } else {
            self.pool.give(inputs.into_iter().chain(hidden.into_iter().flatten()));
        }
        Ok((CpuStorage::F32(output), Shape::from((rows, self.spec.output))))
    }

    fn bwd(&self, x: &Tensor, params: &Tensor, _res: &Tensor, grad_res: &Tensor) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let saved = self.saved.lock().expect("MLP cache lock").take();
        let Some(saved) = saved else { candle_core::bail!("MLP backward without a recorded forward pass") };
        let rows = saved.rows;
        // The output gradient arrives in candle's own buffer; copied into a pooled one (it is
        // rows x outputs, small), so every buffer this pass gives back came from the pool.
        let output_grad = grad_res.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let mut grad = self.pool.take(output_grad.len());
        grad.copy_from_slice(&output_grad);
        let mut dparams = vec![0.0f32; params.elem_count()];
        let want_dx = x.track_op();
        let mut dx = None;
        with_values(params, "MLP parameters", |param_values| {
            with_values(x, "MLP input", |batch| {
                for (index, l) in self.layers.iter().enumerate().rev() {
                    if index + 1 < self.layers.len() {
                        let [z, tanh, xhat, rstd] = &saved.hidden[index];
                        let end = l.bias + if l.norm.is_some() { 3 * l.width } else { l.width };
                        let (bias, norm) = dparams[l.bias..end].split_at_mut(l.width);
                        let (gamma, beta) = norm.split_at_mut(norm.len() / 2);
                        let grads = HiddenGrads { bias, gamma, beta };
                        let cache = HiddenCache { z, tanh, xhat, rstd };
                        kernels::hidden_backward(self.hidden_params(l, param_values), l.width, cache, &mut grad, grads);
                    } else {
                        kernels::column_sums(&grad, l.width, &mut dparams[l.bias..l.bias + l.width]);
                    }
                    let input: &[f32] = if index == 0 { batch } else { &saved.inputs[index - 1] };
                    // dW = input^T . grad
                    let dw = &mut dparams[l.weight..l.bias];
                    kernels::matmul(dw, Operand::transposed(input), Operand::plain(&grad), l.fan_in, rows, l.width, false);
                    if index == 0 && !want_dx {
                        break;
                    }
                    // d(input) = grad . W^T
                    let mut below = self.pool.take(rows * l.fan_in);
                    let w = &param_values[l.weight..l.bias];
                    kernels::matmul(&mut below, Operand::plain(&grad), Operand::transposed(w), rows, l.width, l.fan_in, false);
                    if index == 0 {
                        dx = Some(Tensor::from_slice(&below, (rows, l.fan_in), &Device::Cpu)?);
                    }
                    self.pool.give([std::mem::replace(&mut grad, below)]);
                }
                Ok(())
            })
        })?;
        self.pool.give(std::iter::once(grad).chain(saved.inputs).chain(saved.hidden.into_iter().flatten()));
        let n = dparams.len();
        Ok((dx, Some(Tensor::from_vec(dparams, n, &Device::Cpu)?)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_base::rng::rng_from_seed;

    fn spec(activation: Activation, layer_norm: bool) -> MlpSpec {
        MlpSpec { input: 5, hidden: vec![7, 6], output: 3, activation, layer_norm, output_init_scale: 1.0 }
    }

    /// The same MLP from candle's own (slow, differentiable) tensor ops.
    fn reference_forward(spec: &MlpSpec, params: &Tensor, x: &Tensor) -> Tensor {
        let layers = spec.layers();
        let mut h = x.clone();
        for (i, l) in layers.iter().enumerate() {
            let w = params.narrow(0, l.weight, l.fan_in * l.width).unwrap().reshape((l.fan_in, l.width)).unwrap();
            let b = params.narrow(0, l.bias, l.width).unwrap();
            h = h.matmul(&w).unwrap().broadcast_add(&b).unwrap();
            if i + 1 == layers.len() {
                break;
            }
            h = match spec.activation {
                Activation::Gelu => h.gelu().unwrap(),
                Activation::Relu => h.relu().unwrap(),
            };
            if let Some((gamma, beta)) = l.norm {
                let g = params.narrow(0, gamma, l.width).unwrap();
                let beta = params.narrow(0, beta, l.width).unwrap();
                let mean = h.mean_keepdim(1).unwrap();
                let xc = h.broadcast_sub(&mean).unwrap();
                let var = xc.sqr().unwrap().mean_keepdim(1).unwrap();
                let xn = xc.broadcast_div(&(var + kernels::LAYER_NORM_EPS as f64).unwrap().sqrt().unwrap()).unwrap();
                h = xn.broadcast_mul(&g).unwrap().broadcast_add(&beta).unwrap();
            }
        }
        h
    }

    fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
    }

    #[test]
    fn fused_forward_and_backward_match_candle_ops() {
        for (activation, layer_norm) in [(Activation::Gelu, true), (Activation::Relu, false), (Activation::Gelu, false), (Activation::Relu, true)] {
            let spec = spec(activation, layer_norm);
            let mut rng = rng_from_seed(3);
            let mlp = Mlp::new(spec.clone(), &mut rng).unwrap();
            // Perturb LayerNorm scales/biases away from (1, 0) so their gradients are exercised.
            let noisy: Vec<f32> = mlp.params().to_vec1::<f32>().unwrap().iter().enumerate().map(|(i, v)| v + 0.05 * ((i % 7) as f32 - 3.0)).collect();
            mlp.params().set(&Tensor::new(noisy, &Device::Cpu).unwrap()).unwrap();
            let xs: Vec<f32> = (0..40 * 5).map(|i| ((i * 37 % 23) as f32 - 11.0) / 5.0).collect();
            let x = Var::from_tensor(&Tensor::from_vec(xs, (40, 5), &Device::Cpu).unwrap()).unwrap();
            let target = Tensor::from_vec((0..40 * 3).map(|i| (i % 5) as f32 - 2.0).collect::<Vec<_>>(), (40, 3), &Device::Cpu).unwrap();

            let fused = mlp.forward(x.as_tensor()).unwrap();
            let reference = reference_forward(&spec, mlp.params().as_tensor(), x.as_tensor());
            assert!(max_abs_diff(&fused, &reference) < 1e-4, "{activation:?} LN={layer_norm}: forward differs");

            let loss = |y: &Tensor| (y - &target).unwrap().sqr().unwrap().mean_all().unwrap();
            let g_fused = loss(&fused).backward().unwrap();
            let g_ref = loss(&reference).backward().unwrap();
            for var in [mlp.params(), &x] {
                let a = g_fused.get(var).expect("fused gradient");
                let b = g_ref.get(var).expect("reference gradient");
                let scale = b.abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
                assert!(max_abs_diff(a, b) < 1e-4 * scale.max(1.0), "{activation:?} LN={layer_norm}: gradient differs");
            }
            // Every parameter group gets a gradient (the trap candle_nn::LayerNorm sets).
            let grad = g_fused.get(mlp.params()).unwrap().to_vec1::<f32>().unwrap();
            for (name, offset, shape) in spec.param_names() {
                let len: usize = shape.iter().product();
                assert!(grad[offset..offset + len].iter().any(|g| *g != 0.0), "{name} received no gradient");
            }
        }
    }

    #[test]
    fn reused_buffers_give_identical_results() {
        let mlp = Mlp::new(spec(Activation::Gelu, true), &mut rng_from_seed(4)).unwrap();
        let batch = |rows: usize, scale: f32| {
            Var::from_tensor(
                &Tensor::from_vec((0..rows * 5).map(|i| scale * ((i % 11) as f32 - 5.0)).collect::<Vec<_>>(), (rows, 5), &Device::Cpu).unwrap(),
            )
            .unwrap()
        };
        let step = |x: &Var| {
            let y = mlp.forward(x.as_tensor()).unwrap();
            let grads = y.sqr().unwrap().mean_all().unwrap().backward().unwrap();
            (y.to_vec2::<f32>().unwrap(), grads.get(mlp.params()).unwrap().to_vec1::<f32>().unwrap(), grads.get(x).unwrap().to_vec2::<f32>().unwrap())
        };
        let (a, b) = (batch(40, 0.3), batch(17, -0.7));
        let first = step(&a);
        step(&b);
        mlp.forward_detached(b.as_tensor()).unwrap();
        assert_eq!(step(&a), first, "a pass after other passes reads no stale buffer");
    }

    #[test]
    fn the_buffer_pool_stays_bounded_over_many_updates() {
        let mlp = Mlp::new(spec(Activation::Gelu, true), &mut rng_from_seed(5)).unwrap();
        let x = Tensor::from_vec((0..8 * 5).map(|i| (i % 7) as f32 - 3.0).collect::<Vec<_>>(), (8, 5), &Device::Cpu).unwrap();
        let mut sizes = Vec::new();
        for _ in 0..200 {
            mlp.forward(&x).unwrap().sqr().unwrap().mean_all().unwrap().backward().unwrap();
            sizes.push(mlp.pool.len());
        }
        // Passes give back only what they took. When backward gave back candle's output
        // gradient as well, the pool held one more buffer per pass (200 here).
        assert!(sizes.iter().all(|&n| n <= MAX_POOLED), "pool sizes {:?}", &sizes[sizes.len() - 5..]);
        assert_eq!(sizes[199], sizes[100], "the pool reaches a steady size");
    }

    #[test]
    fn detached_forward_equals_forward_and_init_is_seeded() {
        let spec = spec(Activation::Gelu, true);
        let a = Mlp::new(spec.clone(), &mut rng_from_seed(9)).unwrap();
        let b = Mlp::new(spec.clone(), &mut rng_from_seed(9)).unwrap();
        let c = Mlp::new(spec, &mut rng_from_seed(10)).unwrap();
        let pa = a.params().to_vec1::<f32>().unwrap();
        assert_eq!(pa, b.params().to_vec1::<f32>().unwrap());
        assert_ne!(pa, c.params().to_vec1::<f32>().unwrap());
        let x = Tensor::ones((4, 5), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert_eq!(max_abs_diff(&a.forward(&x).unwrap(), &a.forward_detached(&x).unwrap()), 0.0);
        let bad = Tensor::ones((4, 6), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(a.forward(&bad).unwrap_err().to_string().contains("(batch, 5)"));
    }
}
